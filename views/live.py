"""Live views: what a capture or a simulation records, streamed to a rerun viewer as it is written.

Without a display there is no viewer to stream to; the stream then goes to an .rrd file instead, and
the message says where.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from views.rerun_view import (MM_PER_M, RUN_COLORS, entity_root, live_blueprint, log_runs, open_stream, send_series,
                              view_layout)

__all__ = ["LiveViewer", "ViewingWriter", "show_recording", "start_stream"]

CURRENTS = ("i_ref_a", "i_ref_b", "i_ref_c", "i_a", "i_b", "i_c")


def start_stream(blueprint, fallback: Path, log):
    """A stream to a new viewer window, or to ``fallback`` (.rrd) without one; messages start ``view:``."""
    return open_stream(blueprint, fallback=fallback, log=lambda text: log(f"view: {text}"))


def show_recording(label: str, recording, *, fallback: Path, log=None) -> None:
    """Show a finished recording (``simulate --view``) in a viewer, or in ``fallback`` (.rrd)."""
    from views.panels import run_panels

    log = log or (lambda text: print(text, file=sys.stderr))
    runs = [run_panels(label, recording)]
    stream = start_stream(view_layout(runs).blueprint, fallback, log)
    log_runs(stream, runs)
    stream.flush()
    stream.disconnect()


class LiveViewer:
    """A rerun stream fed block by block: position and tracking error, force command, currents."""

    def __init__(self, axes, *, fallback: Path, log=None) -> None:
        log = log or (lambda text: print(text, file=sys.stderr))
        self._stream = start_stream(live_blueprint(axes), fallback, log)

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
