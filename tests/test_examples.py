"""The examples the README points to run."""
import os
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_pid_against_adaptive_example_runs(tmp_path):
    result = subprocess.run([sys.executable, str(EXAMPLES / "pid_against_adaptive.py"), str(tmp_path / "runs")],
                            capture_output=True, text=True, timeout=600, env={**os.environ, "RERUN_ANALYTICS": "0"})
    assert result.returncode == 0, result.stderr
    assert "rerun " in result.stdout and (tmp_path / "runs" / "side-by-side.rrd").exists()
    assert sorted(p.name for p in (tmp_path / "runs").glob("*.mcap")) == ["square-adaptive.mcap", "square-pid.mcap"]
