"""Replay speed: the RLS replay against stepping filterpy's KalmanFilter, and a 1 000-setting sweep.

Run: ``python benchmarks/bench_replay.py [--duration S] [--workers N]``. A 60 s, 1 kHz PRBS run under
PID (position noise 0.2 µm) is simulated, written to MCAP and read back; its X rows are the data.
Prints one table: the replay's ``rls`` identifier (:func:`replay.identifiers.run_identifier`) against
filterpy's fading-memory KalmanFilter (α = 1/√ρ, F = I, Q = 0, R = 1, H = φᵀ: the same recursion,
tests/test_identification.py) stepped row by row over the same rows, with the largest θ̂(t)
difference; and :func:`replay.sweep.sweep` of 1 000 (ρ, P0) settings against the same settings run
one by one through ``run_identifier`` with the same table columns computed from each trajectory.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from loggers.mcap_reader import read_recording
from loggers.mcap_writer import write_recording
from replay.identifiers import parse_spec, run_identifier
from replay.sweep import parse_grid, rls_sweep, sweep, sweep_data
from workbench.identification import ARX_GROUPS, relative_change
from workbench.simulation import SimulationSettings, simulate

RHO, P0 = 0.99, 20.0
#: 50 forgetting factors × 20 initial covariances (log-spaced) = 1 000 settings
GRID = ("rho=0.95:0.999:50", "p0=" + ",".join(f"{value:.6g}" for value in np.geomspace(1.0, 1000.0, 20)))


def _fastest(function, repeats: int) -> tuple:
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def filterpy_theta(data, rho: float, p0: float) -> np.ndarray:
    """θ̂(t) (N, 4) of filterpy's KalmanFilter with fading memory, stepped over every row."""
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=4, dim_z=1)
    kf.x = np.array(data.settings.theta0, float).reshape(4, 1)
    kf.P = p0 * np.eye(4)
    kf.F = np.eye(4)
    kf.Q = np.zeros((4, 4))
    kf.R = np.eye(1)
    kf.alpha = 1.0 / np.sqrt(rho)
    theta = np.empty((data.outputs.size, 4))
    for t in range(data.outputs.size):
        kf.predict()
        kf.update(np.array([[data.outputs[t]]]), H=data.regressors[t].reshape(1, 4))
        theta[t] = kf.x[:, 0]
    return theta


def one_by_one(data, settings) -> list:
    """The baseline sweep: ``run_identifier`` per setting, then the table's identification columns
    (final θ̂, eq. 17 time, NRMSE) from its trajectory with numpy."""
    skip = data.outputs.size // 100
    spread = np.std(data.outputs[skip:])
    rows = []
    for rho, p0 in settings:
        run = run_identifier(parse_spec(f"rls:rho={rho!r},p0={p0!r}"), data)
        previous = np.vstack([data.settings.theta0, run.theta[:-1]])
        held, converged = 0, None
        for t in np.flatnonzero(data.excited):
            if relative_change(run.theta[t], previous[t], ARX_GROUPS) < data.settings.convergence_threshold:
                held += 1
                if held >= data.settings.convergence_hold_samples:
                    converged = data.t_s[t]
                    break
            else:
                held = 0
        nrmse = np.sqrt(np.mean(run.errors[skip:] ** 2)) / spread
        rows.append((run.theta[-1], converged, nrmse))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    parser.add_argument("--workers", type=int, default=os.cpu_count(), help="sweep processes (default: CPU count)")
    arguments = parser.parse_args()

    recording = simulate(SimulationSettings(experiment="prbs", controller="pid", duration_s=arguments.duration,
                                            position_noise_m=2e-7))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "prbs.mcap"
        write_recording(recording, path)
        read_s, recording = _fastest(lambda: read_recording(path), 1)
    prepared = sweep_data(str(path.name), recording, "x")
    data = prepared.data
    rows = data.outputs.size

    spec = parse_spec(f"rls:rho={RHO},p0={P0}")
    replay_s, run = _fastest(lambda: run_identifier(spec, data), 5)
    filterpy_s, kalman = _fastest(lambda: filterpy_theta(data, RHO, P0), 1)
    difference = float(np.max(np.abs(run.theta - kalman)) / np.max(np.abs(kalman)))
    kernel_s, final = _fastest(lambda: rls_sweep(data.regressors, data.outputs, data.excited, np.array([RHO]),
                                                 np.array([P0]), theta0=data.settings.theta0, threshold=0.01,
                                                 hold=50), 5)
    final_difference = float(np.max(np.abs(final.theta[0] - kalman[-1])) / np.max(np.abs(kalman[-1])))

    axes = [parse_grid(text) for text in GRID]
    sweep([prepared], [parse_grid("rho=0.99,0.999"), parse_grid("p0=1,20")],
          workers=arguments.workers)  # load the compiled kernels
    sweep_s, table = _fastest(lambda: sweep([prepared], axes, workers=arguments.workers), 3)
    settings = table[["rho", "p0"]].to_numpy(float).tolist()
    baseline_s, baseline = _fastest(lambda: one_by_one(data, settings), 1)
    theta_gap = max(float(np.max(np.abs(theta - table.loc[i, ["a1", "a2", "b0", "b1"]].to_numpy(float))))
                    for i, (theta, _, _) in enumerate(baseline))
    both = [prepared, sweep_data(str(path.name), recording, "y")]
    both_s, _ = _fastest(lambda: sweep(both, axes, workers=arguments.workers), 3)

    replay_rate, filterpy_rate = rows / replay_s, rows / filterpy_s
    count = len(settings)
    lines = [
        ("RLS replay, rows/s (rls identifier vs filterpy KalmanFilter)", f"{replay_rate:,.0f}",
         f"{filterpy_rate:,.0f}", f"{replay_rate / filterpy_rate:.0f}x", ">= 100x, same theta to 1e-9",
         f"max |dtheta|/max|theta| {difference:.1e}"),
        ("sweep kernel, one setting (final theta only), rows/s", f"{rows / kernel_s:,.0f}", f"{filterpy_rate:,.0f}",
         f"{rows / kernel_s / filterpy_rate:.0f}x", ">= 100x, same theta to 1e-9",
         f"final |dtheta|/max|theta| {final_difference:.1e}"),
        (f"sweep {count} (rho, p0) settings, one axis, s", f"{sweep_s:.2f}", f"{baseline_s:.2f}",
         f"{baseline_s / sweep_s:.1f}x", "<= 2 s", f"max |dtheta| vs one by one {theta_gap:.1e}"),
        (f"sweep {count} settings, both axes, s", f"{both_s:.2f}", "", "", "", ""),
    ]
    print(f"{arguments.duration:g} s PRBS under PID at 1 kHz ({rows:,} rows per axis; reading the MCAP file "
          f"{read_s:.2f} s, not counted); {arguments.workers} sweep workers on {os.cpu_count()} CPUs; fastest of "
          "5 (replay), 3 (sweep) and 1 (filterpy, one-by-one baseline)")
    header = ("measure", "ours", "baseline", "ratio", "goal", "check")
    widths = [max(len(str(line[i])) for line in lines + [header]) for i in range(len(header))]
    for line in [header, tuple("-" * width for width in widths)] + lines:
        print("  ".join(str(cell).ljust(width) for cell, width in zip(line, widths)).rstrip())


if __name__ == "__main__":
    main()
