"""``workbench view``: one or more recordings in the rerun viewer, side by side and overlaid."""
from __future__ import annotations

import os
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


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def _run_view(arguments) -> int:
    if arguments.save is not None and arguments.save.suffix != ".rrd":
        raise InputError(f"--save: give a file ending in .rrd, got {str(arguments.save)!r}")
    runs = load_runs(arguments.files)
    fallback = arguments.files[0].with_suffix(".rrd")
    if arguments.spawn:
        if _has_display():
            import rerun as rr

            from views.rerun_view import log_runs, view_layout

            stream = rr.RecordingStream("lsrm-motion-workbench")
            try:
                stream.spawn(default_blueprint=view_layout(runs).blueprint)
            except Exception as error:  # noqa: BLE001 - any failure to start the viewer falls back to a file
                print(f"workbench view: the viewer did not start ({error}); saving instead", file=sys.stderr)
            else:
                log_runs(stream, runs)
                stream.flush()
                return 0
        else:
            print("workbench view: no display to open a viewer on (DISPLAY/WAYLAND_DISPLAY unset); saving instead",
                  file=sys.stderr)
    if arguments.serve_web:
        return _serve_web(runs)
    path = arguments.save or fallback
    write_rrd(runs, path)
    print(f"wrote {path}; open it with: rerun {path}")
    return 0


def _serve_web(runs: list) -> int:
    import time

    import rerun as rr

    from views.rerun_view import log_runs, view_layout

    stream = rr.RecordingStream("lsrm-motion-workbench")
    address = stream.serve_grpc(default_blueprint=view_layout(runs).blueprint)
    log_runs(stream, runs)
    rr.serve_web_viewer(connect_to=address, open_browser=False)
    print(f"serving the view: open http://localhost:9090/?url={address} (Ctrl-C ends)")
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        return 0
