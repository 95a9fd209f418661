"""The one data type every part of the workbench passes around: a recording of channels.

A channel is a table of 1-D signals on its own time base (integer nanoseconds), for example the
1 kHz position loop of X (``x/position_loop``), its identifier and controller state
(``x/adaptation``) or its 10 kHz current loops (``x/current_loop``).
Signals are named ``axis/quantity`` and declare their unit once, in ``units``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Channel", "Event", "Recording"]


@dataclass(frozen=True)
class Channel:
    """Signals sampled together: ``t_ns`` (N,) int64 and each signal (N,)."""

    name: str
    t_ns: np.ndarray
    signals: dict
    units: dict

    def __post_init__(self) -> None:
        if self.t_ns.dtype != np.int64 or self.t_ns.ndim != 1:
            raise TypeError(f"channel {self.name}: t_ns must be a 1-D int64 array")
        for key, values in self.signals.items():
            if values.shape != self.t_ns.shape:
                raise ValueError(f"channel {self.name}: {key} has shape {values.shape}, time has {self.t_ns.shape}")
            if key not in self.units:
                raise ValueError(f"channel {self.name}: {key} declares no unit")

    @property
    def t_s(self) -> np.ndarray:
        """Time in seconds, derived from ``t_ns``."""
        return self.t_ns / 1e9

    def __getitem__(self, key: str) -> np.ndarray:
        return self.signals[key]


@dataclass(frozen=True)
class Event:
    """Something that happened once: a mode switch, a guard trip, a gap."""

    t_ns: int
    axis: str
    kind: str
    detail: str = ""


@dataclass(frozen=True)
class Recording:
    """Channels by name, the events, and run metadata (plain JSON-compatible values)."""

    channels: dict
    events: tuple = ()
    metadata: dict = field(default_factory=dict)

    def channel(self, name: str) -> Channel:
        if name not in self.channels:
            raise KeyError(f"no channel {name!r}; the recording has {', '.join(self.channels)}")
        return self.channels[name]

    def signal(self, key: str) -> np.ndarray:
        """The signal called ``key`` (``x/pos``), from whichever channel holds it."""
        for channel in self.channels.values():
            if key in channel.signals:
                return channel.signals[key]
        raise KeyError(f"no signal {key!r} in this recording")
