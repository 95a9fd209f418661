"""``workbench view``: one or more recordings in the rerun viewer, side by side and overlaid."""
from __future__ import annotations

import sys
from pathlib import Path

from workbench.errors import InputError
from workbench.files import replace_atomically

__all__ = ["register", "load_runs", "write_rrd", "run_labels"]


def register(commands) -> None:
    """Add ``view`` to the ``commands`` sub-parsers."""
    view = commands.add_parser(
        "view", help="show recordings in the rerun viewer (time series, XY paths, bounds)",
        description="Build a rerun recording with a layout of time series, identified parameters with the "
                    "paper's bound, XY paths and the run's metadata; several runs are overlaid on one time axis.")
    view.add_argument("files", type=Path, nargs="+", metavar="RUN.mcap", help="recordings (MCAP)")
    where = view.add_mutually_exclusive_group()
    where.add_argument("--save", type=Path, metavar="OUT.rrd", help="write an .rrd file (default: RUN.rrd beside the first run)")
    where.add_argument("--spawn", action="store_true", help="open a native rerun viewer (falls back to --save without a display)")
    where.add_argument("--serve-web", action="store_true", help="serve a web viewer until Ctrl-C and print its address")
    view.set_defaults(run=_run_view)


def run_labels(paths: list) -> list:
    """A short, unique label per file: its stem, with a number when stems repeat."""
    stems = [Path(path).stem for path in paths]
    return [stem if stems.count(stem) == 1 else f"{stem}#{index + 1}" for index, stem in enumerate(stems)]


def load_runs(paths: list) -> list:
    """:class:`views.panels.RunPanels` of each MCAP file (a bad file raises :class:`InputError`)."""
    from loggers.mcap_reader import read_recording
    from views.panels import run_panels

    return [run_panels(label, read_recording(path)) for label, path in zip(run_labels(paths), paths)]


def write_rrd(runs: list, path: Path):
    """Write the view to ``path`` through a temporary name; returns its :class:`ViewLayout`."""
    from views.rerun_view import save_rrd

    layouts = []
    replace_atomically(path, lambda temporary: layouts.append(save_rrd(runs, temporary)), option="--save")
    return layouts[0]


def _run_view(arguments) -> int:
    if arguments.save is not None and arguments.save.suffix != ".rrd":
        raise InputError(f"--save: give a file ending in .rrd, got {str(arguments.save)!r}")
    runs = load_runs(arguments.files)
    if arguments.serve_web:
        from views.rerun_view import serve_web

        serve_web(runs, log=lambda text: print(f"workbench view: {text}"))
        return 0
    if arguments.spawn:
        from views.live import start_stream
        from views.rerun_view import log_runs, view_layout

        stream = start_stream(view_layout(runs).blueprint, arguments.files[0].with_suffix(".rrd"),
                              lambda text: print(f"workbench {text}", file=sys.stderr))
        log_runs(stream, runs)
        stream.flush()
        stream.disconnect()
        return 0
    path = arguments.save or arguments.files[0].with_suffix(".rrd")
    write_rrd(runs, path)
    print(f"wrote {path}; open it with: rerun {path}")
    return 0
