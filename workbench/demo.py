"""``workbench demo``: the paper's experiments under PID and adaptive control, beside the paper's numbers."""
from __future__ import annotations

import re

from tqdm import tqdm

from workbench.effects import Effect
from workbench.metrics import summarize
from workbench.simulation import SimulationSettings, simulate

__all__ = ["DEMO_RUNS", "run_demo", "run_name", "format_table"]

DISTURBANCE = Effect("step_disturbance", {"F_N": 15.0, "t_s": 4.4}, axis="x")

#: (label, settings, what the paper reports)
DEMO_RUNS = (
    ("square, adaptive", SimulationSettings(experiment="square", controller="adaptive"),
     "converges in 1.5-2 s; static error ±2 µm (X), ±2.5 µm (Y)"),
    ("square, PID", SimulationSettings(experiment="square", controller="pid"),
     "large overshoot and static error"),
    ("circle, adaptive", SimulationSettings(experiment="circle", controller="adaptive"), "tracks more precisely than PID"),
    ("circle, PID", SimulationSettings(experiment="circle", controller="pid"), ""),
    ("s-curve + 15 N, adaptive", SimulationSettings(experiment="s-curve", controller="adaptive", effects=(DISTURBANCE,)),
     "compensates the disturbance"),
    ("s-curve + 15 N, PID", SimulationSettings(experiment="s-curve", controller="pid", effects=(DISTURBANCE,)),
     "keeps large errors"),
    ("square + 15 N at 3.7 s, adaptive", SimulationSettings(experiment="square", controller="adaptive",
     effects=(Effect("step_disturbance", {"F_N": 15.0, "t_s": 3.7}, axis="x"),)), "compensates the disturbance"),
    ("square + 15 N at 3.7 s, PID", SimulationSettings(experiment="square", controller="pid",
     effects=(Effect("step_disturbance", {"F_N": 15.0, "t_s": 3.7}, axis="x"),)), "keeps large errors"),
    ("speed step", SimulationSettings(experiment="speed-step", controller="pid"), "0.15 s to the reference, no overshoot"),
)


def _number(value, digits=1):
    return "-" if value is None else f"{value:.{digits}f}"


def format_table(results: list) -> str:
    """The results table as aligned text, one row per run and axis."""
    header = f"{'run':34} {'axis':4} {'conv. s':>8} {'overshoot %':>11} {'static µm':>10} {'rms µm':>9} {'extra':>22}  paper"
    lines = [header, "-" * len(header)]
    for label, summary, paper in results:
        for axis, numbers in summary["axes"].items():
            extra = ""
            if "rise_time_98_s" in numbers:
                extra = f"98% {_number(numbers['rise_time_98_s'], 3)} s, os {_number(numbers['velocity_overshoot_percent'], 2)}%"
            elif "disturbance_recovery_s" in numbers:
                recovery = numbers["disturbance_recovery_s"]
                extra = "not recovered" if recovery is None else f"recovers in {recovery:.3f} s"
            lines.append(f"{label:34} {axis:4} {_number(numbers['converged_at_s'], 3):>8} "
                         f"{_number(numbers['overshoot_percent']):>11} {_number(numbers['steady_state_error_um']):>10} "
                         f"{_number(numbers['rms_error_um']):>9} {extra:>22}  {paper if axis == 'x' else ''}")
    return "\n".join(lines)


def run_name(label: str) -> str:
    """A file-name form of a run's label: ``"s-curve + 15 N, PID"`` -> ``"s-curve-15-n-pid"``."""
    return re.sub(r"[^a-z0-9.]+", "-", label.lower()).strip("-")


def run_demo(*, write=None) -> list:
    """Simulate every demo run, print the table, return ``[{"run", "summary", "paper"}]``.

    ``write(name, recording, summary)``, if given, is called for each run (the command line writes an
    MCAP file; this package does no I/O).
    """
    results = []
    for label, settings, paper in tqdm(DEMO_RUNS, desc="simulating", unit="run"):
        recording = simulate(settings)
        summary = summarize(recording)
        if write is not None:
            write(run_name(label), recording, summary)
        results.append((label, summary, paper))
    print(format_table(results))
    return [{"run": label, "summary": summary, "paper": paper} for label, summary, paper in results]
