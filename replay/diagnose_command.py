"""``workbench diagnose``: where a recording departs from its model and which catalogued physics explains it (docs/diagnosis.md)."""
from __future__ import annotations

import json
from pathlib import Path

from workbench.arguments import number
from workbench.errors import InputError

__all__ = ["register"]


def register(commands) -> None:
    """Add ``diagnose`` to the ``commands`` sub-parsers."""
    diagnose = commands.add_parser(
        "diagnose", help="locate and name the physics a recording has and its model lacks",
        description="Inverse dynamics of one axis (force command = M a + B v + effects) against a nominal model: "
                    "the simulation's (--sim) or mass and viscous friction refitted; candidate effects of the "
                    "catalogue are accepted only when they improve the held-out fit and an information criterion, "
                    "exceed their Newey-West 95 % interval and move at least 2 % of the RMS force. Then checked: "
                    "against a --sim that workbench simulate made, each parameter corrected by the shift the "
                    "method makes on the run simulated again with it; without --sim, each interval widened by the "
                    "shift a lower filter cut-off makes. Writes the report as JSON and, with --model-out, an "
                    "augmented model file for workbench simulate --model (docs/diagnosis.md).")
    diagnose.add_argument("file", type=Path, metavar="REAL.mcap", help="recording with axis/pos and axis/force_cmd")
    diagnose.add_argument("--sim", type=Path, metavar="SIM.mcap", help="simulation of the same experiment (its model is the nominal)")
    diagnose.add_argument("--axis", default="x", help="axis to diagnose (default x)")
    split = diagnose.add_mutually_exclusive_group()
    split.add_argument("--train-fraction", type=number("--train-fraction", at_least=0.1, at_most=0.95), default=0.6, metavar="F",
                       help="leading fraction fitted on; the rest is held out (default 0.6)")
    split.add_argument("--validate", type=Path, metavar="OTHER.mcap", help="another recording held out as a whole")
    diagnose.add_argument("--json", type=Path, required=True, metavar="OUT.json", help="write the report as JSON")
    diagnose.add_argument("--model-out", type=Path, metavar="MODEL.toml", help="write the augmented model file")
    diagnose.add_argument("--report", type=Path, metavar="OUT.html",
                          help="write an HTML page with figures of the force residuals before and after")
    diagnose.add_argument("--view", action="store_true",
                          help="show the force residuals before and after in rerun (an .rrd beside OUT.json without a display)")
    diagnose.set_defaults(run=_run)


def _read(path: Path, option: str):
    from loggers.mcap_reader import read_recording

    if not path.is_file():
        raise InputError(f"{option}: no file {str(path)!r}")
    return read_recording(path)


def _run(arguments) -> int:
    from workbench.diagnosis import diagnose
    from workbench.files import replace_atomically

    from workbench.files import check_outputs

    check_outputs({"--json": arguments.json, "--model-out": arguments.model_out, "--report": arguments.report},
                  [arguments.file, arguments.sim, arguments.validate])
    recording = _read(arguments.file, "REAL.mcap")
    sim = _read(arguments.sim, "--sim") if arguments.sim is not None else None
    validate = _read(arguments.validate, "--validate") if arguments.validate is not None else None
    result = diagnose(recording, axis=arguments.axis, sim=sim, train_fraction=arguments.train_fraction,
                      validate=validate)
    report = {"recording": str(arguments.file), **result.report}
    from replay.closed_loop_fit import closed_loop_fit

    report["fit"]["closed_loop"] = closed_loop_fit(report, recording, sim, axis=arguments.axis,
                                                   train_fraction=arguments.train_fraction)
    text = json.dumps(report, indent=2) + "\n"
    replace_atomically(arguments.json, lambda temporary: temporary.write_text(text), option="--json")
    if arguments.model_out is not None:
        model = result.model_toml()
        replace_atomically(arguments.model_out, lambda temporary: temporary.write_text(model), option="--model-out")
    if arguments.report is not None:
        from views.report import write_diagnosis_report

        fit = report["fit"]
        write_diagnosis_report(result.residuals, arguments.axis, arguments.report,
                               summary=f"{arguments.file}: held-out relative force error "
                                       f"{100 * fit['nominal']['rel_force_error_test']:.2f} % nominal, "
                                       f"{100 * fit['augmented']['rel_force_error_test']:.2f} % augmented; effects: "
                                       + (", ".join(e["id"] for e in report["effects"]) or "none"))
    if arguments.view:
        from views.rerun_view import show_residuals

        show_residuals(result.residuals, arguments.axis, fallback=arguments.json.with_suffix(".rrd"), log=print)
    _summary(report)
    return 0


def _summary(report: dict) -> None:
    from workbench.diagnosis import MAXIMUM_FILLED_RUN

    fit = report["fit"]
    print(f"axis {report['axis']}: relative force error on the held-out part "
          f"{100 * fit['nominal']['rel_force_error_test']:.2f} % (nominal) -> "
          f"{100 * fit['augmented']['rel_force_error_test']:.2f} % (augmented)")
    closed = fit.get("closed_loop", {})
    if "nominal_position_fit_pct" in closed:
        print(f"  closed-loop re-simulation, position fit on the held-out part: {closed['nominal_position_fit_pct']:.2f} % "
              f"(nominal) -> {closed['augmented_position_fit_pct']:.2f} % (augmented)")
    if "warning" in report.get("comparison", {}):
        print(f"  warning: {report['comparison']['warning']}")
    method = report["method"]
    if "re_simulation_check" in method:
        print(f"  parameters checked by re-simulation: {method['re_simulation_check']}")
    if "cutoff_check" in method:
        print(f"  intervals checked at a lower cut-off: {method['cutoff_check']}")
    if method["filled_samples"]:
        print(f"  note: {method['filled_samples']} samples lost in capture (holes in the time stamps) filled in by "
              f"interpolation; {method['rows_left_out_near_holes']} rows near the holes of more than "
              f"{MAXIMUM_FILLED_RUN} samples left out")
    if method["cutoff_hz"] < method["nyquist_cutoff_hz"]:
        print(f"  note: filter cut-off lowered from {method['nyquist_cutoff_hz']:.3g} to {method['cutoff_hz']:.3g} Hz: "
              f"the force command answers position noise of {method['answered_position_noise_m_per_sqrt_hz']:.2g} "
              "m/√Hz, which would bias the refitted model above it")
    for effect in report["effects"]:
        values = ", ".join(f"{k}={v:.4g}" for k, v in effect["parameters"].items())
        print(f"  effect {effect['id']}: {values} ({effect['where']})")
    for entry in report["ambiguous"]:
        print(f"  ambiguous: {' / '.join(entry['ids'])}")
    for entry in report["unexplained"]:
        print(f"  unexplained: {entry['rms_N']:.3g} N RMS, {entry['where']}")
    if not report["effects"] and not report["unexplained"]:
        print("  nothing found beyond the nominal model")
