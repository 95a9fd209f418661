"""Building the rerun view: a 60 s two-axis recording (1 kHz and 10 kHz channels) to an .rrd.

Run: ``python benchmarks/bench_view.py [--duration S]``. Ours logs whole columns (``send_columns``);
the baseline logs the same position-loop rows one ``rr.log`` call per sample, timed on a slice and
scaled per row.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from views.panels import run_panels
from views.rerun_view import save_rrd
from workbench.simulation import SimulationSettings, simulate

BASELINE_ROWS = 5_000


def baseline_rows_per_s(panels, path: Path) -> float:
    """Rows per second of one ``rr.log`` per sample (position and reference of one axis)."""
    import rerun as rr

    stream = rr.RecordingStream("baseline")
    stream.save(str(path))
    start = time.perf_counter()
    for t_ns, ref, pos in zip(panels.t_ns[:BASELINE_ROWS].tolist(), panels.ref.tolist(), panels.pos.tolist()):
        stream.set_time("time", duration=np.timedelta64(t_ns, "ns"))
        stream.log("/x/position", rr.Scalars([ref, pos]))
    stream.flush()
    elapsed = time.perf_counter() - start
    stream.disconnect()
    return BASELINE_ROWS / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    arguments = parser.parse_args()
    recording = simulate(SimulationSettings(experiment="square", controller="adaptive", duration_s=arguments.duration))
    rows = sum(channel.t_ns.size for channel in recording.channels.values())
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        runs = [run_panels("square", recording)]
        panels_s = time.perf_counter() - start
        save_rrd(runs, Path(folder) / "view.rrd")
        total_s = time.perf_counter() - start
        size = (Path(folder) / "view.rrd").stat().st_size
        baseline = baseline_rows_per_s(runs[0].axes["x"], Path(folder) / "baseline.rrd")
    ours = rows / total_s
    print(f"{arguments.duration:g} s two-axis recording: {rows:,} rows over 1 kHz and 10 kHz channels; .rrd {size / 1e6:.1f} MB")
    print(f"{'measure':44} {'ours':>14} {'baseline':>16} {'ratio':>7}  goal")
    print(f"{'recording -> .rrd, wall time':44} {total_s:>12.2f} s {'':>16} {'':>7}  <= 3 s")
    print(f"{'  of which replay (θ̂ ±2σ, bound)':44} {panels_s:>12.2f} s")
    print(f"{'rows per second':44} {ours:>14,.0f} {baseline:>16,.0f} {ours / baseline:>6.0f}x  (baseline: rr.log per sample)")


if __name__ == "__main__":
    main()
