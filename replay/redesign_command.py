"""``workbench redesign``: a pole-placement design from a recording's identified model, its predictions and re-runs."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from workbench.arguments import number
from workbench.errors import InputError
from workbench.files import check_outputs, replace_atomically

__all__ = ["register", "redesign_report", "AT_CHOICES"]

#: ``--at`` words besides a time in seconds.
AT_CHOICES = ("last-design", "last-excited", "end")
#: Signals of the axis a redesign needs, on one time base.
REQUIRED = ("ref", "pos", "force_cmd")


def register(commands) -> None:
    """Add ``redesign`` to the ``commands`` sub-parsers."""
    parser = commands.add_parser(
        "redesign", help="design R, S, T from a recording's identified model and predict and re-run the loop",
        description="Pole placement (A R + B S = A0 Am, T = beta A0, as the online loop designs) from the parameters "
                    "identified from a recording; reports the closed-loop poles, the predicted step response and "
                    "load-disturbance rejection, and re-simulates the loop on the identified model and on the "
                    "simulated table beside the logged behaviour. See docs/replay.md, section Redesign.")
    parser.add_argument("file", type=Path, metavar="RUN.mcap", help="a recording (simulated, captured or imported)")
    parser.add_argument("--axis", choices=("x", "y"), default="x", help="axis to redesign (default x)")
    parser.add_argument("--identifier", default="rls", metavar="SPEC",
                        help="identifier replayed over the log (default rls: the logged online settings)")
    parser.add_argument("--at", default=None, metavar="S|last-design|last-excited|end",
                        help="time of the estimate used, in s, or last-design (the last design the online controller "
                             "adopted; the default when the log has one), last-excited (the last sample the axis "
                             "moved; the default otherwise) or end")
    parser.add_argument("--am1", type=number("--am1"), metavar="A",
                        help="Am = 1 + am1 z^-1 + am2 z^-2 (default: the logged setting, else the paper's Table 3)")
    parser.add_argument("--am2", type=number("--am2"), metavar="B", help="see --am1")
    parser.add_argument("--observer", default="online", metavar="SPEC",
                        help="A0: online (q^2, or q without integral action; default), roots:z1,z2,... or poly:1,c1,...")
    parser.add_argument("--integral", action=argparse.BooleanOptionalAction, default=None,
                        help="integral action R = (q - 1) R' (default: the logged setting)")
    parser.add_argument("--load-step", type=number("--load-step"), default=15.0, metavar="N",
                        help="step load force at the plant input for the rejection prediction, N (default 15)")
    parser.add_argument("--json", type=Path, required=True, metavar="OUT.json", help="write the report as JSON")
    parser.add_argument("-o", "--output", type=Path, metavar="NEW.mcap",
                        help="write the table re-simulation as a new recording")
    parser.set_defaults(run=_run)


def _required_channel(recording, axis: str):
    keys = [f"{axis}/{name}" for name in REQUIRED]
    channel = next((c for c in recording.channels.values() if all(k in c.signals for k in keys)), None)
    if channel is None:
        present = sorted({k for c in recording.channels.values() for k in c.signals})
        missing = [k for k in keys if k not in present] or ["(they are on different channels)"]
        raise InputError(f"the recording lacks {', '.join(missing)}; redesign needs {', '.join(keys)} on one channel "
                         f"(reference, encoder position, force command). Signals of axis {axis}: "
                         f"{', '.join(k for k in present if k.startswith(axis + '/')) or 'none'}")
    return channel


def _at_row(text: str | None, data, logged) -> tuple:
    """``(row of the identifier run, rule)`` for ``--at``."""
    import numpy as np

    from replay.redesign import adopted_design_samples

    first, last = float(data.t_s[0]), float(data.t_s[-1])
    accepted = f"accepted: {', '.join(repr(c) for c in AT_CHOICES)}, or a time in s from {first:g} to {last:g}"
    adopted = adopted_design_samples(logged[2]) if logged is not None else np.array([], dtype=int)
    excited = np.flatnonzero(data.excited)
    if text is None:
        text = "last-design" if adopted.size else "last-excited" if excited.size else "end"
    if text == "end":
        return data.t_ns.size - 1, "end"
    if text == "last-excited":
        if not excited.size:
            raise InputError(f"--at last-excited: the axis never moves enough to excite the identifier; "
                             f"{accepted.replace(repr('last-excited') + ', ', '')}")
        return int(excited[-1]), "last-excited"
    if text == "last-design":
        if not adopted.size:
            raise InputError(f"--at last-design: the recording logs no design the online controller adopted; "
                             f"{accepted.replace(repr('last-design') + ', ', '')}")
        t_ns = int(logged[0][adopted[-1]])
        return int(np.searchsorted(data.t_ns, t_ns, side="right")) - 1, "last-design"
    try:
        seconds = float(text)
    except ValueError:
        raise InputError(f"--at {text!r}: {accepted}") from None
    if not (math.isfinite(seconds) and first <= seconds <= last):
        raise InputError(f"--at {text!r}: outside the log; {accepted}")
    return int(np.searchsorted(data.t_s, seconds, side="right")) - 1, "time"


def _complex_list(values) -> list:
    return [[float(z.real), float(z.imag)] for z in values]


def _theta_dict(theta) -> dict:
    return {name: float(value) for name, value in zip(("a1", "a2", "b0", "b1"), theta)}


def _load_profile(metadata: dict, axis: str, t_s):
    """Step and constant load forces the recorded run applied to ``axis`` (N,), from its effects."""
    import numpy as np

    load = np.zeros(t_s.size)
    names = []
    for effect in metadata.get("effects", []) or []:
        if not isinstance(effect, dict) or effect.get("axis") != axis:
            continue
        parameters = effect.get("parameters", {})
        if effect.get("name") == "step_disturbance":
            load += np.where(t_s >= float(parameters["t_s"]), float(parameters["F_N"]), 0.0)
            names.append(f"step_disturbance {parameters['F_N']} N at {parameters['t_s']} s")
        elif effect.get("name") == "load_force":
            load += float(parameters["F_N"])
            names.append(f"load_force {parameters['F_N']} N")
    return load, names


def redesign_report(arguments) -> tuple:
    """Everything ``redesign`` reports, and the table re-simulation: ``(report dict, recording or None)``.

    Reads and computes only; writes nothing. Raises InputError for a user's mistake.
    """
    import numpy as np

    from loggers.mcap_reader import read_recording
    from replay import redesign as rd
    from replay.arx_data import arx_data
    from replay.identifiers import parse_spec, run_identifier
    from workbench.design import GUARD_OK

    spec = parse_spec(arguments.identifier)
    if arguments.load_step == 0.0:
        raise InputError("--load-step must be a non-zero force in N, got 0")
    if not arguments.file.is_file():
        raise InputError(f"{str(arguments.file)!r}: no such file")
    recording = read_recording(arguments.file)
    axis = arguments.axis
    channel = _required_channel(recording, axis)
    metadata = recording.metadata

    logged_settings = rd.logged_design_settings(metadata, axis)
    am1 = logged_settings.am1 if arguments.am1 is None else arguments.am1
    am2 = logged_settings.am2 if arguments.am2 is None else arguments.am2
    rd.check_am(am1, am2)
    integral = logged_settings.integral if arguments.integral is None else arguments.integral
    A0, observer_spec = rd.parse_observer(arguments.observer, integral=integral)
    given = arguments.am1 is not None or arguments.am2 is not None or arguments.integral is not None
    settings = rd.DesignSettings(am1=am1, am2=am2, integral=integral, A0=A0, observer_spec=observer_spec,
                                 source="options" if given else logged_settings.source)
    guard = rd.guard_settings(metadata, axis)

    data = arx_data(recording, axis)
    run = run_identifier(spec, data)
    logged = rd.logged_rst(recording, axis)
    row, rule = _at_row(arguments.at, data, logged)
    theta = run.theta[row]
    t_ns = int(data.t_ns[row])
    design = rd.redesign(theta, settings, period_s=data.period_s, guard=guard, load_N=arguments.load_step)
    if design.guard != GUARD_OK:
        raise InputError(f"the {spec.text} estimate at t = {t_ns / 1e9:g} s ({rule}; {', '.join(f'{k} {v:.6g}' for k, v in _theta_dict(theta).items())}) "
                         f"is refused by the design guard: {rd.guard_reason(design.guard)}; accepted: an estimate the "
                         f"guard passes, e.g. --at last-design (the online controller's last design) or --at last-excited (the axis's last move)")
    same_as_online = (logged_settings.source == "logged" and am1 == logged_settings.am1 and am2 == logged_settings.am2
                      and integral == logged_settings.integral and settings.observer_is_online)

    # the logged controller at the design time, and every design the online loop adopted
    logged_at = None
    reproduction = None
    if logged is not None:
        index = int(np.searchsorted(logged[0], t_ns))
        if index < logged[0].size and logged[0][index] == t_ns:
            rst = logged[2][index]
            logged_at = {"theta": _theta_dict(logged[1][index]),
                         "R": rst[0:3].tolist(), "S": rst[3:6].tolist(), "T": rst[6:9].tolist()}
            if same_as_online and np.any(rst != 0.0):
                new = np.concatenate([np.pad(p, (0, 3 - p.size)) for p in (design.R, design.S, design.T)])
                logged_at["relative_difference"] = float(np.max(np.abs(new - rst)) / np.max(np.abs(rst)))
        if same_as_online:
            found = rd.reproduce_online(recording, axis, settings, guard=guard)
            if found is not None and found.designs:
                reproduction = {"designs": found.designs, "refused": found.refused,
                                "max_relative_error": found.max_relative_error,
                                "worst_time_s": None if found.worst_time_s is None else float(found.worst_time_s)}

    characteristic = design.characteristic
    target = np.polymul(settings.A0, settings.Am)
    report = {
        "source": str(arguments.file),
        "axis": axis,
        "identifier": {"spec": spec.text, "settings": run.settings},
        "design_time_s": t_ns / 1e9,
        "design_time_rule": rule,
        "theta": _theta_dict(theta),
        "design_settings": {"am1": am1, "am2": am2, "integral": integral, "observer": observer_spec,
                            "A0": settings.A0.tolist(), "from": settings.source,
                            "same_as_online": same_as_online},
        "R": design.R.tolist(), "S": design.S.tolist(), "T": design.T.tolist(),
        "closed_loop_poles": _complex_list(design.poles),
        "desired_poles": _complex_list(design.desired_poles),
        "pole_mismatch": design.pole_mismatch,
        "characteristic_mismatch": float(np.max(np.abs(characteristic - target))),
        "step_response": {"static_gain": design.step.static_gain, "overshoot_percent": design.step.overshoot_percent,
                          "settling_time_2pc_s": design.step.settling_time_s, "peak_time_s": design.step.peak_time_s},
        "load_disturbance": {"load_N": design.load.load_N, "peak_deviation_um": design.load.peak_deviation_um,
                             "peak_time_s": design.load.peak_time_s,
                             "static_deviation_um": design.load.static_deviation_um,
                             "recovery_time_s": design.load.recovery_time_s, "band_um": design.load.band_um},
        "logged_controller_at_design_time": logged_at,
        "online_reproduction": reproduction,
    }

    # re-simulation: the identified model, the simulated table, beside the logged run
    t_s = channel.t_s
    reference = np.asarray(channel[f"{axis}/ref"], dtype=float)
    saturated = channel.signals.get(f"{axis}/saturated")
    limit = (metadata.get("force_limit_N") or {}).get(axis) if isinstance(metadata.get("force_limit_N"), dict) else None
    load, load_names = _load_profile(metadata, axis, t_s)
    position, _, model_saturated = rd.simulate_identified_loop(design, reference, force_limit_N=limit, load_N=load)
    logged_saturated = np.zeros(t_s.size) if saturated is None else np.asarray(saturated, dtype=float)
    comparison = {
        "logged": rd.axis_metrics(metadata, axis, channel.t_ns, reference, channel[f"{axis}/pos"], logged_saturated),
        "identified_model": rd.axis_metrics(metadata, axis, channel.t_ns, reference, position, model_saturated),
        "table": None,
    }
    notes = {"identified_model": {"force_limit_N": limit, "loads": load_names,
                                  "form": "deviation from the first reference value; RST from t = 0, anti-windup"}}
    table_recording = None
    try:
        table_recording = rd.resimulate_table(metadata, axis, settings,
                                              note={"source": str(arguments.file), "identifier": spec.text,
                                                    "design_time_s": t_ns / 1e9})
    except InputError as error:
        if arguments.output is not None:
            raise InputError(f"-o: {error}") from None
        notes["table"] = {"skipped": str(error)}
    if table_recording is not None:
        table_channel = table_recording.channel(f"{axis}/position_loop")
        comparison["table"] = rd.axis_metrics(metadata, axis, table_channel.t_ns, table_channel[f"{axis}/ref"],
                                              table_channel[f"{axis}/pos"], table_channel[f"{axis}/saturated"])
        same_reference = table_channel.t_ns.size == channel.t_ns.size and bool(
            np.array_equal(table_channel[f"{axis}/ref"], reference))
        final = table_recording.channel(f"{axis}/adaptation")
        notes["table"] = {"reference_matches_log": same_reference,
                          "final_R": [float(final[f"{axis}/r{i}"][-1]) for i in range(3)],
                          "final_S": [float(final[f"{axis}/s{i}"][-1]) for i in range(3)],
                          "final_T": [float(final[f"{axis}/t{i}"][-1]) for i in range(3)]}
    report["resimulation"] = {**comparison, "notes": notes}
    report["output"] = None if arguments.output is None else str(arguments.output)
    return report, table_recording


def _clean(value):
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _format(value, digits: int = 4) -> str:
    return "-" if value is None else f"{value:.{digits}g}"


def _pole_text(re: float, im: float) -> str:
    """A pole for the screen, to 5 digits; parts below 1e-6 (rounding of the multiple observer roots) as 0."""
    re, im = (0.0 if abs(re) < 1e-6 else re), (0.0 if abs(im) < 1e-6 else im)
    return f"{re:.5g}{im:+.5g}j" if im else f"{re:.5g}"


def _print_report(report: dict) -> None:
    design = report["design_settings"]
    print(f"redesign of {report['axis']} from {report['source']}: {report['identifier']['spec']} estimate at "
          f"{report['design_time_s']:g} s ({report['design_time_rule']}); Am = 1 {design['am1']:+g} z^-1 "
          f"{design['am2']:+g} z^-2 ({design['from']}), A0 {design['observer']}, "
          f"{'with' if design['integral'] else 'without'} integral action")
    print("R " + " ".join(f"{v:.6g}" for v in report["R"]) + "; S " + " ".join(f"{v:.6g}" for v in report["S"])
          + "; T " + " ".join(f"{v:.6g}" for v in report["T"]))
    poles = ", ".join(_pole_text(re, im) for re, im in report["closed_loop_poles"])
    print(f"closed-loop poles {poles} (largest distance to the roots of A0 Am {_format(report['pole_mismatch'], 2)})")
    step, load = report["step_response"], report["load_disturbance"]
    print(f"step: overshoot {_format(step['overshoot_percent'])} %, 2 % settling {_format(step['settling_time_2pc_s'])} s; "
          f"{load['load_N']:g} N load step: peak {_format(load['peak_deviation_um'])} um at {_format(load['peak_time_s'])} s, "
          f"back within +-{load['band_um']:g} um after {_format(load['recovery_time_s'])} s")
    reproduction = report["online_reproduction"]
    if reproduction is not None:
        print(f"online designs reproduced: {reproduction['designs']}, largest relative difference "
              f"{reproduction['max_relative_error']:.3g}")
    rows = report["resimulation"]
    print(f"{'':18}{'rms um':>12}{'steady um':>12}{'overshoot %':>13}")
    for name in ("logged", "identified_model", "table"):
        numbers = rows[name]
        if numbers is None:
            print(f"{name:18}{'(skipped: ' + rows['notes']['table']['skipped'] + ')'}")
            continue
        print(f"{name:18}{_format(numbers['rms_error_um'], 6):>12}{_format(numbers['steady_state_error_um']):>12}"
              f"{_format(numbers['overshoot_percent']):>13}")


def _run(arguments) -> int:

    check_outputs({"--json": arguments.json, "-o": arguments.output}, [arguments.file])
    report, table_recording = redesign_report(arguments)
    report = _clean(report)
    text = json.dumps(report, indent=2, allow_nan=False) + "\n"
    written = None
    if arguments.output is not None:
        from loggers.run_files import write_run
        from workbench.metrics import summarize

        written = write_run(table_recording, _clean(summarize(table_recording)), arguments.output,
                            command=["workbench", *getattr(arguments, "argv", [])])
    try:
        replace_atomically(arguments.json, lambda temporary: temporary.write_text(text), option="--json")
    except BaseException:
        if written is not None:
            Path(written).unlink(missing_ok=True)
        raise
    _print_report(report)
    return 0
