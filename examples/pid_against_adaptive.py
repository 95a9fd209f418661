"""PID against adaptive control on the square wave: simulate both, record them, compare the
identifiers offline and open the two runs side by side in rerun.

Run: ``python examples/pid_against_adaptive.py [OUT_DIR]`` (default ``example-runs``), then
``rerun OUT_DIR/side-by-side.rrd``.
"""
import sys
from pathlib import Path

from loggers.mcap_reader import read_recording
from loggers.run_files import write_run
from replay.arx_data import arx_data
from replay.identifiers import parse_spec, run_identifier
from views.panels import run_panels
from views.rerun_view import save_rrd
from workbench.metrics import summarize
from workbench.simulation import SimulationSettings, simulate


def main(folder: Path) -> None:
    folder.mkdir(exist_ok=True)
    paths = []
    for controller in ("pid", "adaptive"):
        recording = simulate(SimulationSettings(experiment="square", controller=controller, duration_s=6.0))
        summary = summarize(recording)
        path = write_run(recording, summary, folder / f"square-{controller}.mcap", command=["examples/pid_against_adaptive.py"])
        print(f"{controller:8} static error X {summary['axes']['x']['steady_state_error_um']:.1f} µm -> {path}")
        paths.append(path)
    adaptive = read_recording(paths[1])
    data = arx_data(adaptive, "x")
    for spec in ("rls", "rls:rho=0.999,p0=1000", "batch"):
        run = run_identifier(parse_spec(spec), data)
        print(f"{spec:24} final θ̂ X = {run.theta[-1].round(6)}")
    view = folder / "side-by-side.rrd"
    save_rrd([run_panels(path.stem, read_recording(path)) for path in paths], view)
    print(f"open the comparison with: rerun {view}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("example-runs"))
