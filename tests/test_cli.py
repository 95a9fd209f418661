"""The command line: results, help, and one clear line with exit code 2 for a user's mistake."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


def _run(*arguments):
    return subprocess.run([sys.executable, "-m", "workbench.cli", *arguments], capture_output=True, text=True, timeout=600)


def test_simulate_writes_the_summary_json(tmp_path):
    target = tmp_path / "summary.json"
    result = _run("simulate", "--experiment", "square", "--controller", "pid", "--duration", "4", "--summary-json", str(target))
    assert result.returncode == 0, result.stderr
    summary = json.loads(target.read_text())
    for axis in ("x", "y"):
        assert set(summary["axes"][axis]) >= {"converged_at_s", "overshoot_percent", "steady_state_error_um", "rms_error_um"}
    assert list(tmp_path.iterdir()) == [target]


@pytest.mark.parametrize("arguments, named", [
    (["simulate", "--experiment", "triangle"], "--experiment"),
    (["simulate", "--duration", "-1"], "--duration"),
    (["simulate", "--duration", "0"], "--duration"),
    (["simulate", "--rho", "1.5"], "--rho"),
    (["simulate", "--rho", "0"], "--rho"),
    (["simulate", "--effect", "magic:x=1"], "unknown effect"),
    (["simulate", "--effect", "coulomb_friction:Fc_N=-1"], "Fc_N"),
    (["simulate", "--effect", "coulomb_friction:Fx=1"], "Fc_N"),
    (["simulate", "--effect", "mass_change:dM_kg=-5"], "mass"),
    (["simulate", "--experiment", "speed-step", "--controller", "adaptive"], "speed-step"),
])
def test_bad_input_gives_one_line_and_exit_code_2(arguments, named, tmp_path):
    target = tmp_path / "summary.json"
    result = _run(*arguments, "--summary-json", str(target))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert named in lines[0]
    assert not target.exists() and list(tmp_path.iterdir()) == []


def test_negative_mass_in_a_model_file_is_refused(tmp_path):
    model = tmp_path / "model.toml"
    model.write_text("[axes.x]\nmoving_mass_kg = -1.0\n")
    result = _run("simulate", "--model", str(model))
    assert result.returncode == 2 and "moving_mass_kg" in result.stderr and "Traceback" not in result.stderr


def test_model_file_effects_reach_the_simulation(tmp_path):
    model = tmp_path / "model.toml"
    model.write_text('[axes.x]\nmoving_mass_kg = 2.0\n\n[[effects]]\nname = "load_force"\naxis = "x"\nF_N = 3.0\n')
    from workbench.cli import _build_parser, _simulation_settings
    settings, table, _ = _simulation_settings(_build_parser().parse_args(["simulate", "--model", str(model)]))
    assert table.x.moving_mass_kg == 2.0
    assert [(e.name, e.axis, e.parameters) for e in settings.effects] == [("load_force", "x", {"F_N": 3.0})]


@pytest.mark.parametrize("command", [[], ["simulate"], ["demo"], ["info"], ["export"], ["recover"], ["import"], ["capture"],
                                     ["capture", "udp"], ["emulate-target"], ["view"], ["report"],
                                     ["replay"], ["redesign"], ["sweep"], ["diagnose"]])
def test_help_on_every_command(command):
    result = _run(*command, "--help")
    assert result.returncode == 0 and "usage" in result.stdout


def test_workbench_imports_no_io_library():
    code = ("import sys, workbench.simulation, workbench.cli, workbench.diagnosis, workbench.concealed, "
            "workbench.generic_axis, workbench.metrics, workbench.design; "
            "print([m for m in ('mcap', 'rerun', 'pandas', 'h5py', 'google.protobuf') if m in sys.modules])")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.stdout.strip() == "[]", result.stderr


def test_every_package_of_the_source_tree_is_in_the_distribution():
    import tomllib
    root = Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {".".join(init.parent.relative_to(root).parts) for top in listed if "." not in top
               for init in (root / top).rglob("__init__.py")}
    assert on_disk == listed


def test_demo_prints_the_results_table(tmp_path):
    target = tmp_path / "demo.json"
    folder = tmp_path / "runs"
    result = _run("demo", "--summary-json", str(target), "-o", str(folder))
    assert result.returncode == 0, result.stderr
    assert "square, adaptive" in result.stdout and "speed step" in result.stdout
    runs = json.loads(target.read_text())
    assert {run["run"] for run in runs} >= {"square, adaptive", "square, PID", "speed step"}
    from loggers.mcap_reader import read_recording
    from workbench.demo import run_name

    files = sorted(folder.iterdir())
    assert [f.name for f in files] == sorted([f"{run_name(run['run'])}.mcap" for run in runs] + ["demo.rrd", "report.html"])
    assert f"rerun {folder / 'demo.rrd'}" in result.stdout and "report.html" in result.stdout
    rerun = Path(sys.executable).parent / "rerun"
    verify = subprocess.run([str(rerun), "rrd", "verify", str(folder / "demo.rrd")], capture_output=True, text=True,
                            timeout=300, env={**os.environ, "RERUN_ANALYTICS": "0"})
    assert verify.returncode == 0, verify.stdout + verify.stderr
    square = read_recording(folder / "square-adaptive.mcap")
    assert square.metadata["summary"] == next(run["summary"] for run in runs if run["run"] == "square, adaptive")
