"""The ``workbench`` command line: ``simulate`` and ``demo`` here; each module in ``COMMAND_MODULES`` adds one more.

A command module has ``register(commands)``: it adds its parser to the ``commands`` sub-parsers and sets
``run`` (``arguments -> exit code``) as a default. A user's mistake is raised as
:class:`workbench.errors.InputError` and printed as one line with exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from pathlib import Path

from workbench.errors import InputError
from workbench.files import replace_atomically

__all__ = ["main"]

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


#: Modules that each add one subcommand (see the module docstring).
COMMAND_MODULES = (
    "views.view_command",
    "views.report",
    "loggers.file_commands",
    "loggers.lab_import",
    "loggers.udp_capture",
    "loggers.target_emulator",
    "replay.redesign_command",
    "replay.replay_command",
    "replay.sweep_command",
    "replay.diagnose_command",
)


def _positive_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number > 0, got {text!r}")
        return value
    return parse


def _finite_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return value
    return parse


def _build_parser() -> argparse.ArgumentParser:
    from workbench.experiments import EXPERIMENTS

    parser = _Parser(prog="workbench", description="Simulate and study the LSRM X-Y table of Pan, Cheung & Zou (2012).")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    simulate = commands.add_parser("simulate", help="simulate one of the paper's experiments",
                                   description="Simulate one experiment on both axes and print its summary.")
    simulate.add_argument("--experiment", choices=EXPERIMENTS, default="square", help="reference (default: square)")
    simulate.add_argument("--controller", choices=("pid", "adaptive"), default="adaptive",
                          help="position controller; adaptive starts under PID and switches after identification (default)")
    simulate.add_argument("--duration", type=_positive_float("--duration"), metavar="S",
                          help="simulated seconds (default: per experiment)")
    simulate.add_argument("--disturbance-force", type=_finite_float("--disturbance-force"), metavar="N",
                          help="step load force on X, in N (shorthand for --effect step_disturbance)")
    simulate.add_argument("--disturbance-at", type=_finite_float("--disturbance-at"), metavar="S",
                          help="time the disturbance force switches on, in s (default 4.4)")
    simulate.add_argument("--effect", action="append", default=[], metavar="NAME:param=value,...",
                          help="switch on a physics effect (repeatable, one effect each)")
    simulate.add_argument("--axis", choices=("x", "y"), default="x", help="axis the --effect options act on (default x)")
    simulate.add_argument("--model", type=Path, metavar="MODEL.toml", help="plant-and-effects file (docs/model-file.md)")
    simulate.add_argument("--noise", type=_finite_float("--noise"), default=0.0, metavar="M",
                          help="white position measurement noise, standard deviation in m (default 0)")
    simulate.add_argument("--rho", type=_finite_float("--rho"), metavar="RHO",
                          help="RLS forgetting factor of both axes, in (0, 1] (default 0.99)")
    simulate.add_argument("--seed", type=int, default=0, help="random seed (noise, PRBS); same seed, same result")
    simulate.add_argument("--summary-json", type=Path, metavar="FILE", help="write the summary numbers as JSON")
    simulate.add_argument("-o", "--output", type=Path, metavar="RUN.mcap",
                          help="write every loop signal, the events, the summary and the configuration to an MCAP file")
    simulate.add_argument("--view", action="store_true",
                          help="show the run in a rerun viewer (in RUN.rrd, or run.rrd, when there is no display)")

    demo = commands.add_parser("demo", help="simulate the paper's experiments and print the results table",
                               description="Run the paper's experiments under PID and adaptive control and print "
                                           "the results beside the paper's numbers.")
    demo.add_argument("--summary-json", type=Path, metavar="FILE", help="write every run's summary as JSON")
    demo.add_argument("-o", "--output", type=Path, default=Path("demo-runs"), metavar="DIR",
                      help="folder for one MCAP recording per run (default: demo-runs; created if missing)")
    demo.add_argument("--no-files", action="store_true", help="print the table only, write no recordings")
    simulate.set_defaults(run=_run_simulate)
    demo.set_defaults(run=_run_demo)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(commands)
    return parser


def _write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder, then rename."""
    replace_atomically(path, lambda temporary: temporary.write_text(text), option="--summary-json")


def _simulation_settings(arguments):
    from workbench.effects import Effect, parse_effect
    from workbench.model_file import read_model
    from workbench.simulation import SimulationSettings

    effects = []
    table = None
    if arguments.model is not None:
        table, model_effects = read_model(arguments.model)
        effects.extend(model_effects)
    effects.extend(parse_effect(text, axis=arguments.axis) for text in arguments.effect)
    if arguments.disturbance_force is not None:
        at = 4.4 if arguments.disturbance_at is None else arguments.disturbance_at
        effects.append(Effect("step_disturbance", {"F_N": arguments.disturbance_force, "t_s": at}, axis="x"))
    elif arguments.disturbance_at is not None:
        raise InputError("--disturbance-at needs --disturbance-force")
    controllers = None
    if arguments.rho is not None:
        if not 0.0 < arguments.rho <= 1.0:
            raise InputError(f"--rho must be in (0, 1], got {arguments.rho!r}")
        import dataclasses

        from workbench.parameters import default_controllers
        controllers = default_controllers()
        controllers = dataclasses.replace(
            controllers, adaptive_x=dataclasses.replace(controllers.adaptive_x, rho=arguments.rho),
            adaptive_y=dataclasses.replace(controllers.adaptive_y, rho=arguments.rho))
    settings = SimulationSettings(experiment=arguments.experiment, controller=arguments.controller,
                                  duration_s=arguments.duration, effects=tuple(effects), seed=arguments.seed,
                                  position_noise_m=arguments.noise)
    return settings, table, controllers


def _run_simulate(arguments) -> int:
    from workbench.metrics import summarize
    from workbench.simulation import simulate

    settings, table, controllers = _simulation_settings(arguments)
    if arguments.output is not None and not arguments.output.resolve().parent.is_dir():
        raise InputError(f"--output: folder {str(arguments.output.resolve().parent)!r} does not exist")
    recording = simulate(settings, table=table, controllers=controllers)
    summary = summarize(recording)
    text = json.dumps(summary, indent=2)
    if arguments.output is not None:
        from loggers.run_files import write_run

        write_run(recording, summary, arguments.output, command=["workbench", *arguments.argv])
    if arguments.summary_json is not None:
        _write_atomically(arguments.summary_json, text + "\n")
    if arguments.view:
        from views.live import show_recording
        from workbench.recording import Recording

        fallback = arguments.output.with_suffix(".rrd") if arguments.output is not None else Path("run.rrd")
        show_recording(settings.experiment, Recording(recording.channels, recording.events,
                                                      {**recording.metadata, "summary": summary}), fallback=fallback)
    print(text)
    return 0


def _run_demo(arguments) -> int:
    from workbench.demo import run_demo

    write = None
    if not arguments.no_files:
        from loggers.run_files import write_run

        folder = arguments.output
        if not folder.resolve().parent.is_dir():
            raise InputError(f"--output: folder {str(folder.resolve().parent)!r} does not exist")
        folder.mkdir(exist_ok=True)

        def write(name, recording, summary):
            write_run(recording, summary, folder / f"{name}.mcap", command=["workbench", *arguments.argv])
    kept = []
    if write is not None:
        write_file = write

        def write(name, recording, summary):
            write_file(name, recording, summary)
            kept.append((name, recording, summary))
    results = run_demo(write=write)
    if kept:
        _demo_views(folder, kept)
    if arguments.summary_json is not None:
        _write_atomically(arguments.summary_json, json.dumps(results, indent=2) + "\n")
    return 0


def _demo_views(folder: Path, runs: list) -> None:
    """The .rrd view and the HTML report of the demo's runs, and how to open them."""
    from views.panels import run_panels
    from views.report import write_report
    from views.view_command import write_rrd
    from workbench.recording import Recording

    recordings = [(name, Recording(r.channels, r.events, {**r.metadata, "summary": s})) for name, r, s in runs]
    view = folder / "demo.rrd"
    write_rrd([run_panels(name, recording) for name, recording in recordings], view)
    report = write_report(recordings, folder / "report.html")
    print(f"recordings: {folder}/ ({len(runs)} MCAP files)")
    print(f"view:       rerun {view}")
    print(f"report:     {report} (open it in a browser)")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``workbench`` command; returns the exit code."""
    parser = _build_parser()
    arguments = parser.parse_args(argv)
    arguments.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return arguments.run(arguments)
    except (ValueError, TypeError) as error:
        print(f"workbench {arguments.command}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as error:
        print(f"workbench {arguments.command}: error: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
