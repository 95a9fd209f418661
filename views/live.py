"""Live views: what a capture or a simulation records, streamed to a rerun viewer as it is written.

Without a display there is no viewer to stream to; the stream then goes to an .rrd file instead, and
the message says where.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from views.rerun_view import MM_PER_M, RUN_COLORS, entity_root, send_series

__all__ = ["LiveViewer", "ViewingWriter", "has_display", "show_recording"]

CURRENTS = ("i_ref_a", "i_ref_b", "i_ref_c", "i_a", "i_b", "i_c")


def has_display() -> bool:
    """Can a native viewer window open here?"""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def _start(stream, blueprint, fallback: Path, log) -> None:
    if has_display():
        try:
            stream.spawn(default_blueprint=blueprint)
            return
        except Exception as error:  # noqa: BLE001 - a viewer that does not start falls back to a file
            log(f"view: the viewer did not start ({error}); streaming to {fallback} instead (open it with: rerun {fallback})")
    else:
        log(f"view: no display (DISPLAY/WAYLAND_DISPLAY unset); streaming to {fallback} instead (open it with: rerun {fallback})")
    stream.save(str(fallback), default_blueprint=blueprint)


def show_recording(label: str, recording, *, fallback: Path, log=None) -> None:
    """Show a finished recording (``simulate --view``) in a viewer, or in ``fallback`` (.rrd)."""
    import rerun as rr

    from views.panels import run_panels
    from views.rerun_view import log_runs, view_layout

    log = log or (lambda text: print(text, file=sys.stderr))
    runs = [run_panels(label, recording)]
    stream = rr.RecordingStream("lsrm-motion-workbench")
    _start(stream, view_layout(runs).blueprint, fallback, log)
    log_runs(stream, runs)
    stream.flush()


class LiveViewer:
    """A rerun stream fed block by block: position and tracking error, force command, currents."""

    def __init__(self, axes, *, fallback: Path, log=None) -> None:
        import rerun as rr
        import rerun.blueprint as rrb

        log = log or (lambda text: print(text, file=sys.stderr))
        root = entity_root(0)
        self._stream = rr.RecordingStream("lsrm-motion-workbench")
        columns = []
        for axis in axes:
            views = [rrb.TimeSeriesView(name=f"{axis.upper()} {title}", contents=[f"/{root}/{axis}/{leaf}/**"])
                     for leaf, title in (("position", "position (mm)"), ("error_um", "tracking error (µm)"),
                                         ("force_cmd", "force command (N)"), ("currents", "phase currents (A)"))]
            columns.append(rrb.Vertical(*views, name=f"{axis.upper()} axis"))
        blueprint = rrb.Blueprint(rrb.Horizontal(*columns), collapse_panels=True)
        _start(self._stream, blueprint, fallback, log)

    def send(self, topic: str, signals, t_ns: np.ndarray, values: np.ndarray) -> None:
        """Show one block of ``topic``: ``values`` (N, signals) at ``t_ns`` (N,)."""
        axis = topic.split("/", 1)[0]
        columns = {name.split("/", 1)[1]: values[:, index] for index, name in enumerate(signals)}
        base, color = f"/{entity_root(0)}/{axis}", RUN_COLORS[0]
        if "ref" in columns and "pos" in columns:
            send_series(self._stream, f"{base}/position", t_ns, [columns["ref"] * MM_PER_M, columns["pos"] * MM_PER_M],
                        ["ref", "pos"], [(150, 180, 210), color])
            send_series(self._stream, f"{base}/error_um", t_ns, [(columns["ref"] - columns["pos"]) * 1e6], ["error"], [color])
        if "force_cmd" in columns:
            send_series(self._stream, f"{base}/force_cmd", t_ns, [columns["force_cmd"]], ["force"], [color])
        currents = [name for name in CURRENTS if name in columns]
        if currents:
            send_series(self._stream, f"{base}/currents", t_ns, [columns[name] for name in currents], currents,
                        [(150, 180, 210) if name.startswith("i_ref") else color for name in currents], minmax=True)

    def close(self) -> None:
        self._stream.flush()
        self._stream.disconnect()


class ViewingWriter:
    """An :class:`~loggers.mcap_writer.McapWriter` that also shows every block in a :class:`LiveViewer`."""

    def __init__(self, writer, viewer: LiveViewer) -> None:
        self._writer = writer
        self._viewer = viewer
        self._channels = {}

    def add_channel(self, topic: str, signals, units, *, metadata=None) -> int:
        channel_id = self._writer.add_channel(topic, signals, units, metadata=metadata)
        self._channels[channel_id] = (topic, list(signals))
        return channel_id

    def write_block(self, channel_id: int, t_ns, values) -> None:
        self._writer.write_block(channel_id, t_ns, values)
        topic, signals = self._channels[channel_id]
        self._viewer.send(topic, signals, np.asarray(t_ns), np.asarray(values))

    def __getattr__(self, name):
        return getattr(self._writer, name)

    def __enter__(self) -> "ViewingWriter":
        return self

    def __exit__(self, kind, value, traceback) -> None:
        try:
            self._writer.__exit__(kind, value, traceback)
        finally:
            self._viewer.close()
