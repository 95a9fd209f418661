"""The ``workbench`` command line: ``simulate`` and ``demo`` here; each module in ``COMMAND_MODULES`` adds one more.

A command module has ``register(commands)``: it adds its parser to the ``commands`` sub-parsers and sets
``run`` (``arguments -> exit code``) as a default. A user's mistake is raised as
:class:`workbench.errors.InputError` and printed as one line with exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from workbench.arguments import number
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


def _build_parser() -> argparse.ArgumentParser:
    from workbench.experiments import EXPERIMENTS

    parser = _Parser(prog="workbench", description="Simulate, record, replay, view and diagnose positioning tables; the first is the LSRM X-Y table of Pan, Cheung & Zou (2012).")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    simulate = commands.add_parser("simulate", help="simulate one of the paper's experiments",
                                   description="Simulate one experiment on both axes and print its summary.")
    simulate.add_argument("--experiment", choices=EXPERIMENTS, default="square", help="reference (default: square)")
    simulate.add_argument("--controller", choices=("pid", "adaptive"), default="adaptive",
                          help="position controller; adaptive starts under PID and switches after identification (default)")
    simulate.add_argument("--duration", type=number("--duration", above=0), metavar="S",
                          help="simulated seconds (default: per experiment)")
    simulate.add_argument("--disturbance-force", type=number("--disturbance-force"), metavar="N",
                          help="step load force on X, in N (shorthand for --effect step_disturbance)")
    simulate.add_argument("--disturbance-at", type=number("--disturbance-at"), metavar="S",
                          help="time the disturbance force switches on, in s (default 4.4)")
    simulate.add_argument("--effect", action="append", default=[], metavar="NAME:param=value,...",
                          help="switch on a physics effect (repeatable, one effect each)")
    simulate.add_argument("--axis", choices=("x", "y"), default="x", help="axis the --effect options act on (default x)")
    simulate.add_argument("--model", type=Path, metavar="MODEL.toml", help="plant-and-effects file (docs/model-file.md)")
    simulate.add_argument("--noise", type=number("--noise"), default=0.0, metavar="M",
                          help="white position measurement noise, standard deviation in m (default 0)")
    simulate.add_argument("--rho", type=number("--rho"), metavar="RHO",
                          help="RLS forgetting factor of both axes, in (0, 1] (default 0.99)")
    simulate.add_argument("--seed", type=number("--seed", kind=int, at_least=0), default=0, help="random seed (noise, PRBS); same seed, same result")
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
    from workbench.model_file import read_model_file
    from workbench.simulation import SimulationSettings

    effects = []
    table = None
    if arguments.model is not None:
        model = read_model_file(arguments.model)
        if model.generic is not None:
            return _generic_settings(arguments, model)
        table = model.table
        effects.extend(model.effects)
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


#: The table's experiments as the generic axis runs them (a generic model's [experiment] name wins).
_GENERIC_EXPERIMENT_OF = {"square": "moves", "line-square": "moves", "s-curve": "moves", "circle": "sine",
                          "line-sine": "sine", "prbs": "prbs"}


def _generic_settings(arguments, model):
    """``(GenericSettings, GenericAxis, None)`` of a generic model file and the command line."""
    import dataclasses

    from workbench.effects import parse_effect
    from workbench.generic_axis import GenericSettings

    name = model.generic_axis
    if arguments.disturbance_force is not None or arguments.disturbance_at is not None:
        raise InputError("--disturbance-force acts on the table's X axis; for a generic model use "
                         "--effect step_disturbance:F_N=...,t_s=...")
    if arguments.rho is not None:
        raise InputError("--rho sets the table's identifier; a generic model runs a PID without one")
    if arguments.controller != "adaptive":  # adaptive is the default, so only an explicit pid is seen here
        raise InputError("--controller: a generic model's controller is its axis field controller (pid or pid+ff)")
    if arguments.axis != name and arguments.effect:
        raise InputError(f"--axis {arguments.axis}: the generic model's axis is {name}")
    experiment = model.experiment
    if experiment is None:
        if arguments.experiment not in _GENERIC_EXPERIMENT_OF:
            raise InputError(f"--experiment {arguments.experiment} has no generic-axis form; generic experiments: "
                             "moves, moves-one-way, prbs, sine (set [experiment] name in the model file)")
        experiment = _GENERIC_EXPERIMENT_OF[arguments.experiment]
    effects = list(model.effects) + [parse_effect(text, axis=name) for text in arguments.effect]
    duration = arguments.duration if arguments.duration is not None else (model.duration_s or 12.0)
    axis = model.generic
    if arguments.noise:
        if arguments.noise < 0:
            raise InputError(f"--noise must be >= 0 m, got {arguments.noise!r}")
        axis = dataclasses.replace(axis, position_noise_m=arguments.noise)
    settings = GenericSettings(experiment=experiment, duration_s=duration, axis=name, effects=tuple(effects),
                               seed=arguments.seed, experiment_settings=model.experiment_settings)
    return settings, axis, None


def _generic_summary(recording, axis: str) -> dict:
    """The summary of a generic-axis run: tracking error from the encoder position, force command RMS."""
    import numpy as np

    channel = recording.channel(f"{axis}/position_loop")
    error = channel[f"{axis}/ref"] - channel[f"{axis}/pos"]
    command = channel[f"{axis}/force_cmd"]
    return {"experiment": recording.metadata["experiment"], "controller": recording.metadata["controller"],
            "plant": "generic_axis", "rate_hz": recording.metadata["rate_hz"],
            "axes": {axis: {"rms_error_um": float(np.sqrt(np.mean(error**2)) * 1e6),
                            "max_error_um": float(np.max(np.abs(error)) * 1e6),
                            "force_cmd_rms": float(np.sqrt(np.mean(command**2))),
                            "saturated_fraction": float(np.mean(channel[f"{axis}/saturated"]))}}}


def _run_simulate(arguments) -> int:
    from workbench.generic_axis import GenericSettings, simulate_generic
    from workbench.metrics import summarize
    from workbench.simulation import simulate

    settings, table, controllers = _simulation_settings(arguments)
    _check_outputs(arguments)
    if isinstance(settings, GenericSettings):
        if arguments.view:
            raise InputError("--view shows the table's two axes; a generic model's run can be viewed from its -o file")
        recording = simulate_generic(table, settings)
        summary = _generic_summary(recording, settings.axis)
    else:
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


def _check_outputs(arguments) -> None:
    """Refuse, before any work, output paths whose folder is missing, that are folders, or that are inputs."""
    from workbench.files import check_outputs

    outputs = {"--summary-json": arguments.summary_json}
    if arguments.command == "simulate":
        outputs["--output"] = arguments.output
    check_outputs(outputs, [getattr(arguments, "model", None)])


def _run_demo(arguments) -> int:
    from workbench.demo import run_demo

    _check_outputs(arguments)

    folder = arguments.output
    kept = []

    def write(name, recording, summary):
        from loggers.run_files import write_run

        write_run(recording, summary, folder / f"{name}.mcap", command=["workbench", *arguments.argv])
        kept.append((name, recording, summary))
    if not arguments.no_files:
        if not folder.resolve().parent.is_dir():
            raise InputError(f"--output: folder {str(folder.resolve().parent)!r} does not exist")
        folder.mkdir(exist_ok=True)
    results = run_demo(write=None if arguments.no_files else write)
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
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as error:
        print(f"workbench {arguments.command}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as error:
        print(f"workbench {arguments.command}: error: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
