"""``workbench replay``: rerun identifiers over a recording's logged signals and compare them (docs/replay.md)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from workbench.arguments import number
from workbench.errors import InputError
from workbench.files import check_outputs, replace_all_atomically

__all__ = ["register", "replay_report", "trajectory_table", "DEFAULT_TRAIN_FRACTION"]

DEFAULT_TRAIN_FRACTION = 0.6
TRAJECTORY_COLUMNS = ("t_ns", "t_s", "identifier", "a1", "a2", "b0", "b1", "var_a1", "var_a2", "var_b0", "var_b1")


def register(commands) -> None:
    """Add ``replay`` to the ``commands`` sub-parsers."""
    replay = commands.add_parser(
        "replay", help="rerun identifiers over a recording's logged signals and compare them",
        description="Rebuild the ARX regressors of one axis from the logged position and force command, run each "
                    "--identifier over them, and print a ranked comparison (convergence by eq. 17, final estimate "
                    "with 95 % intervals, one-step prediction and simulation fit on the held-out part, residual "
                    "whiteness and residual-input independence tests, parameter error where the recording knows "
                    "the true parameters). SPECs: rls[:rho=R,p0=P], kalman[:q=Q,r=R,p0=P], "
                    "ctrls[:rho=R,trace=T,p0=P], window[:n=N], batch (docs/replay.md).")
    replay.add_argument("file", type=Path, metavar="RUN.mcap", help="a recording with axis/pos and axis/force_cmd")
    replay.add_argument("--axis", choices=("x", "y"), default="x", help="axis to identify (default x)")
    replay.add_argument("--identifier", action="append", required=True, metavar="SPEC",
                        help="identifier to run, e.g. rls:rho=0.99,p0=20 (repeatable)")
    replay.add_argument("--json", type=Path, required=True, metavar="OUT.json", help="write the full report as JSON")
    replay.add_argument("--trajectories", type=Path, metavar="OUT.csv",
                        help="write θ̂(t) and its variances of every identifier as one CSV table")
    replay.add_argument("--train-fraction", type=number("--train-fraction", above=0, below=1), default=DEFAULT_TRAIN_FRACTION, metavar="F",
                        help="leading fraction of the rows the final estimate is taken from; the rest is held out "
                             f"(default {DEFAULT_TRAIN_FRACTION})")
    replay.set_defaults(run=_run_replay)


def replay_report(recording, *, axis: str, specs: list, train_fraction: float, source: str = "") -> tuple:
    """Run every SPEC text of ``specs`` over ``axis`` of ``recording``; returns ``(report, runs, data)``.

    ``report`` is JSON-compatible; its ``identifiers`` are in rank order. Raises :class:`InputError`
    for a bad SPEC, a recording without the signals, or a split that leaves a part too short.
    """
    from replay.arx_data import arx_data
    from replay.comparison import (RANKING_RULE, compare_run, convergence_settings, rank_entries,
                                   split_rows)
    from replay.identifiers import initial_theta, parse_spec, run_identifier

    parsed = [parse_spec(text) for text in specs]  # every SPEC is checked before anything runs
    names = [spec.text for spec in parsed]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise InputError(f"--identifier {repeated[0]!r} is given twice; each SPEC once")
    data = arx_data(recording, axis)
    training = split_rows(data.outputs.size, train_fraction)
    runs = [run_identifier(spec, data) for spec in parsed]
    entries = [compare_run(run, data, train_fraction=train_fraction) for run in runs]
    if _bounds_available():
        for run, entry in zip(runs, entries):
            if run.kind == "rls":
                entry["bounds"] = _bounds(data, run)
    settings = data.settings
    report = {
        "recording": source, "axis": axis, "rows": int(data.outputs.size), "period_s": data.period_s,
        "train_fraction": train_fraction, "training_rows": training, "held_out_rows": int(data.outputs.size - training),
        "held_out_from_s": float(data.t_s[training]),
        "online_settings": None if settings is None else {
            "rho": settings.rho, "p0": settings.p0, "theta0": [float(v) for v in settings.theta0],
            "convergence_threshold": settings.convergence_threshold,
            "convergence_hold_samples": settings.convergence_hold_samples,
            "excitation_floor_m": settings.excitation_floor_m, "excitation_window": settings.excitation_window},
        "theta0": [float(v) for v in initial_theta(data)],
        "convergence_criterion": convergence_settings(data),
        "excited_rows": int(np.count_nonzero(data.excited)),
        "true_theta": None if data.true_theta is None else [float(v) for v in data.true_theta],
        "logged_theta": data.logged_theta is not None,
        "ranking_rule": RANKING_RULE,
        "identifiers": rank_entries(entries),
    }
    return report, runs, data


def _bounds_available() -> bool:
    """Is there a :mod:`replay.bounds` (written separately) to ask for the convergence bounds?"""
    import importlib.util
    import sys

    if "replay.bounds" in sys.modules:
        return True
    try:
        return importlib.util.find_spec("replay.bounds") is not None
    except (ImportError, ValueError):
        return False


def _bounds(data, run) -> dict:
    """The convergence-bound report of :mod:`replay.bounds` for an rls run, or why there is none."""
    try:
        from replay.bounds import convergence_report

        return _plain(convergence_report(data, rho=run.settings["rho"], p0=run.settings["p0"]))
    except Exception as error:  # another module's failure must not lose the comparison
        return {"available": False, "error": f"{type(error).__name__}: {error}"}


def _plain(value):
    """``value`` with numpy scalars and arrays as Python numbers and lists, NaN and inf as None."""
    if isinstance(value, dict):
        return {str(key): _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(item) for item in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def trajectory_table(runs: list, data):
    """θ̂(t) and variances of every run as one pandas DataFrame with :data:`TRAJECTORY_COLUMNS`."""
    import pandas as pd

    frames = []
    for run in runs:
        frame = pd.DataFrame({"t_ns": data.t_ns, "t_s": data.t_s, "identifier": run.spec})
        for i, name in enumerate(("a1", "a2", "b0", "b1")):
            frame[name] = run.theta[:, i]
        for i, name in enumerate(("a1", "a2", "b0", "b1")):
            frame[f"var_{name}"] = run.variance[:, i]
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)[list(TRAJECTORY_COLUMNS)]


def _run_replay(arguments) -> int:
    from loggers.mcap_reader import read_recording


    check_outputs({"--json": arguments.json, "--trajectories": arguments.trajectories}, [arguments.file])
    from replay.identifiers import parse_spec
    for text in arguments.identifier:
        parse_spec(text)  # a bad SPEC is named before the file is read
    recording = read_recording(arguments.file)
    report, runs, data = replay_report(recording, axis=arguments.axis, specs=arguments.identifier,
                                       train_fraction=arguments.train_fraction, source=str(arguments.file))
    texts = [(arguments.json, json.dumps(report, indent=2, allow_nan=False) + "\n")]
    if arguments.trajectories is not None:
        texts.append((arguments.trajectories, trajectory_table(runs, data).to_csv(index=False)))
    replace_all_atomically([(path, lambda temporary, text=text: temporary.write_text(text)) for path, text in texts])
    print(_table(report))
    return 0


def _format(value, spec: str, missing: str = "-") -> str:
    return missing if value is None else format(value, spec)


def _fit(value) -> str:
    if value is None:
        return "diverged"
    return f"{value:.1f}" if value > -1e4 else f"{value:.1e}"


def _table(report: dict) -> str:
    known = report["true_theta"] is not None
    criterion = report["convergence_criterion"]
    lines = [f"{report['recording']} axis {report['axis']}: {report['rows']} rows at {1 / report['period_s']:.0f} Hz, "
             f"{report['training_rows']} training, {report['held_out_rows']} held out from {report['held_out_from_s']:.3f} s; "
             f"eq. 17 with zeta {criterion['threshold']:g} over {criterion['hold_samples']} excited samples "
             f"({criterion['source']})"]
    header = (f"{'rank':>4}  {'identifier':26} {'converged s':>11} {'sim fit %':>10} {'pred NRMSE':>10} "
              f"{'white p':>8} {'indep p':>8}" + (f" {'param err':>10}" if known else ""))
    lines += [header, "-" * len(header)]
    for entry in report["identifiers"]:
        convergence = entry["convergence"]["t_s"]
        line = (f"{entry['rank']:>4}  {entry['spec'][:26]:26} {_format(convergence, '.3f', 'never'):>11} "
                f"{_fit(entry['simulation']['fit_percent']):>10} {_format(entry['prediction']['nrmse'], '.3g'):>10} "
                f"{_format(entry['whiteness']['p_value'], '.2g'):>8} {_format(entry['independence']['p_value'], '.2g'):>8}")
        if known:
            line += f" {entry['parameter_error']['at_end_of_training']:>10.3g}"
        lines.append(line)
    lines.append(f"ranked {report['ranking_rule']}; p below 0.05 rejects white residuals / independence of "
                 "the past input" + ("; param err: |theta - true theta| at the end of training" if known else ""))
    lines.append(f"final estimate at {report['identifiers'][0]['final_theta_t_s']:.3f} s (end of training), 95 % intervals:")
    for entry in report["identifiers"]:
        parts = []
        for name, value in entry["final_theta"].items():
            half = None if value["std"] is None else 1.959963984540054 * value["std"]
            parts.append(f"{name} {value['value']:.6g}" + ("" if half is None else f" ± {half:.2g}"))
        lines.append(f"  {entry['spec'][:26]:26} " + ", ".join(parts))
    for entry in report["identifiers"]:
        equivalence = entry.get("online_equivalence")
        if equivalence is not None:
            lines.append(f"online equivalence ({entry['spec']}): replayed θ̂ differs from the logged θ̂ by at most "
                         f"{equivalence['max_abs_difference']:.3g} ({equivalence['relative_difference']:.3g} of its "
                         f"largest value): {'reproduced' if equivalence['reproduced'] else 'NOT reproduced'}")
        if "bounds" in entry:
            lines.append(f"bounds ({entry['spec']}): {_excitation_verdict(entry['bounds'])}")
    return "\n".join(lines)


def _excitation_verdict(bounds: dict) -> str:
    """The persistent-excitation verdict line of a :mod:`replay.bounds` report (or why there is none)."""
    if bounds.get("available") is False and "error" in bounds:
        return f"not computed ({bounds['error']})"
    verdict = bounds.get("persistent_excitation")
    if isinstance(verdict, dict):  # a nested verdict
        verdict = next((verdict[k] for k in ("verdict", "holds", "persistent") if k in verdict), None)
    if verdict is None:
        return "persistent excitation: (no verdict in the report)"
    window = f" over windows of {bounds['N']} rows" if bounds.get("N") is not None else ""
    if verdict is True:
        alpha = bounds.get("alpha")
        return f"persistent excitation holds{window}" + (f" (alpha {alpha:.3g})" if isinstance(alpha, float) else "")
    if verdict is False:
        failing = bounds.get("failing_intervals_s") or []
        shown = ", ".join(f"{a:.3f}-{b:.3f} s" for a, b in failing[:3]) + (", ..." if len(failing) > 3 else "")
        return f"persistent excitation fails{window} in {len(failing)} intervals" + (f": {shown}" if shown else "")
    return f"persistent excitation: {verdict}"
