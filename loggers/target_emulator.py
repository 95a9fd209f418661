"""``workbench emulate-target``: send a recording or a simulation as a real-time target's UDP frames.

Frame ``j`` of an axis carries sequence number ``first_seq + j`` (wrapping at the counter's width),
target time ``j`` control periods and the recording's values at that time (sample and hold; the
recording repeats when the duration is longer). Frames go out in small batches against a monotonic
clock, so the average rate is exact. Faults are injected on a plan drawn up front from a seeded
generator, which makes the counts exact and reproducible; ``--report-json`` writes them.
"""
from __future__ import annotations

import json
import socket
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from workbench.arguments import number
from workbench.errors import InputError

__all__ = ["FaultPlan", "plan_faults", "EmulatorReport", "emulate_target", "register"]

BATCH_S = 0.0005          # frames of half a millisecond go out together
CHUNK_FRAMES = 4096       # frames encoded at a time
MARGIN_PERIODS = 8        # the first and last periods carry no faults, so that every fault is observable

CLEAN, DROP, DUPLICATE, REORDER = 0, 1, 2, 3


@dataclass(frozen=True)
class FaultPlan:
    """What happens to each frame (``CLEAN``, ``DROP``, ``DUPLICATE``, ``REORDER``) and where garbage goes.

    Frames are numbered in sending order, ``period * routes + route``. A reordered frame is sent right
    after the next frame of its own axis, which is always sent cleanly; a duplicate right after its
    original; a garbage datagram (any length but the frame's) right before its frame.
    """

    faults: np.ndarray   # (frames,) int8
    garbage: np.ndarray  # (frames,) bool

    def counts(self) -> dict:
        return {"dropped": int(np.count_nonzero(self.faults == DROP)),
                "duplicated": int(np.count_nonzero(self.faults == DUPLICATE)),
                "reordered": int(np.count_nonzero(self.faults == REORDER)),
                "garbage": int(np.count_nonzero(self.garbage))}

    def sending_order(self, routes: int) -> np.ndarray:
        """Frame numbers in the order they are sent; ``-1 - n`` is a garbage datagram before frame ``n``."""
        frames = np.arange(self.faults.size, dtype=np.int64)
        sent = self.faults != DROP
        normal = sent & (self.faults != REORDER)
        reordered = frames[self.faults == REORDER]
        duplicated = frames[self.faults == DUPLICATE]
        garbage = frames[self.garbage]
        keys = np.concatenate([4 * frames[normal] + 1, 4 * duplicated + 2, 4 * (reordered + routes) + 3, 4 * garbage])
        items = np.concatenate([frames[normal], duplicated, reordered, -1 - garbage])
        return items[np.argsort(keys, kind="stable")]


def plan_faults(frames: int, routes: int, *, drop: float = 0.0, duplicate: float = 0.0, reorder: float = 0.0,
                garbage: float = 0.0, seed: int = 0) -> FaultPlan:
    """Draw each frame's fault with the given probabilities (at most one per frame).

    No faults in the first and last ``MARGIN_PERIODS`` periods: a frame lost at either end could not
    be told from one never sent.
    """
    rng = np.random.default_rng(seed)
    draw = rng.random(frames)
    faults = np.zeros(frames, dtype=np.int8)
    edges = np.cumsum([drop, duplicate, reorder])
    faults[draw < edges[0]] = DROP
    faults[(draw >= edges[0]) & (draw < edges[1])] = DUPLICATE
    faults[(draw >= edges[1]) & (draw < edges[2])] = REORDER
    margin = min(frames, MARGIN_PERIODS * routes)
    faults[:margin] = CLEAN
    faults[frames - margin:] = CLEAN
    successors = np.flatnonzero(faults == REORDER) + routes
    faults[successors] = CLEAN  # the frame a reordered one waits for goes out cleanly
    junk = rng.random(frames) < garbage
    junk[:margin] = False
    junk[frames - margin:] = False
    return FaultPlan(faults, junk)


@dataclass(frozen=True)
class EmulatorReport:
    """What was sent: ``frames`` distinct frames (all axes), ``datagrams`` in all, and each fault's count."""

    frames: int
    datagrams: int
    dropped: int
    duplicated: int
    reordered: int
    garbage: int
    rate_hz: float
    frames_per_s: float
    duration_s: float
    elapsed_s: float
    max_lag_s: float
    first_seq: int
    axes: tuple
    seed: int


class _FrameSource:
    """Encodes frames ``j`` of every axis from one cycle of the recording's values."""

    def __init__(self, layout, recording, rate_hz: float, first_seq: int) -> None:
        self.layout = layout
        self.first_seq = first_seq
        self.period_ns = round(1e9 / rate_hz)
        self.routes = list(layout.routes.items())
        self.cycle = self._cycle_length(recording)
        self.templates = [self._encode_cycle(recording, axis, value) for value, axis in self.routes]
        self.sequence_mask = (1 << layout.counter_bits(layout.sequence)) - 1

    def _channel(self, recording, axis: str, field):
        name = f"{axis}/{field.loop}"
        if name not in recording.channels or f"{axis}/{field.signal}" not in recording.channels[name].signals:
            raise InputError(f"the recording has no signal {axis}/{field.signal} on {name} (layout field {field.name!r})")
        return recording.channels[name]

    def _cycle_length(self, recording) -> int:
        end = 0
        for _, axis in self.routes:
            for field in self.layout.signal_fields:
                t_ns = self._channel(recording, axis, field).t_ns
                if t_ns.size:
                    step = int(t_ns[-1] - t_ns[-2]) if t_ns.size > 1 else self.period_ns
                    end = max(end, int(t_ns[-1] - t_ns[0]) + step)
        return max(1, end // self.period_ns)

    def _encode_cycle(self, recording, axis: str, route_value) -> np.ndarray:
        frames = np.zeros(self.cycle, dtype=self.layout.dtype)
        t_ns = np.arange(self.cycle, dtype=np.int64) * self.period_ns
        for field in self.layout.signal_fields:
            channel = self._channel(recording, axis, field)
            index = np.searchsorted(channel.t_ns - channel.t_ns[0], t_ns, side="right") - 1
            values = channel.signals[f"{axis}/{field.signal}"][index.clip(0, None)]
            frames[field.name] = _to_raw((values - field.offset) / field.scale, frames.dtype[field.name])
        if self.layout.route is not None:
            frames[self.layout.route] = route_value
        return frames

    def encode(self, start: int, stop: int) -> bytes:
        """Frames numbered ``start`` to ``stop - 1`` in sending order (period * routes + route), as bytes."""
        numbers = np.arange(start, stop, dtype=np.int64)
        routes = len(self.routes)
        period, route = np.divmod(numbers, routes)
        frames = np.empty(numbers.size, dtype=self.layout.dtype)
        for index, template in enumerate(self.templates):
            selected = route == index
            frames[selected] = template[period[selected] % self.cycle]
        tick = period + self.first_seq
        frames[self.layout.sequence] = (tick & self.sequence_mask).astype(np.uint64).astype(frames.dtype[self.layout.sequence])
        if self.layout.time is not None:
            field = self.layout.field(self.layout.time)
            from loggers.frame_layout import TIME_UNITS_NS

            target_ns = period.astype(np.float64) * self.period_ns
            raw = (target_ns / TIME_UNITS_NS[field.unit] - field.offset) / field.scale
            kind = frames.dtype[self.layout.time]
            if kind.kind in "iu":
                raw = np.rint(raw).astype(np.int64)
                if kind.itemsize < 8:  # the target's clock wraps like any counter of its width
                    raw = (raw & ((1 << (kind.itemsize * 8)) - 1)).astype(np.uint64)
            frames[self.layout.time] = raw.astype(kind)
        return frames.tobytes()


def _to_raw(values: np.ndarray, kind: np.dtype) -> np.ndarray:
    if kind.kind == "f":
        return values.astype(kind)
    information = np.iinfo(kind)
    return np.nan_to_num(np.rint(values), nan=0.0).clip(information.min, information.max).astype(kind)


def emulate_target(layout, recording, *, host: str, port: int, duration_s: float | None = None,
                   rate_hz: float | None = None, first_seq: int = 0, drop: float = 0.0, duplicate: float = 0.0,
                   reorder: float = 0.0, garbage: float = 0.0, seed: int = 0) -> EmulatorReport:
    """Send ``recording`` as ``layout`` frames to ``host:port`` at ``rate_hz`` frames per second of each axis."""
    from loggers.udp_capture import _resolve

    rate_hz = layout.rate_hz if rate_hz is None else rate_hz
    source = _FrameSource(layout, recording, rate_hz, first_seq)
    periods = source.cycle if duration_s is None else max(1, round(duration_s * rate_hz))
    routes = len(source.routes)
    total = periods * routes
    plan = plan_faults(total, routes, drop=drop, duplicate=duplicate, reorder=reorder, garbage=garbage, seed=seed)
    order = plan.sending_order(routes)
    frames_per_s = rate_hz * routes
    family, address = _resolve(host, port, option="--to", passive=False)
    rng = np.random.default_rng(seed + 1)
    size = layout.size
    datagrams = 0
    max_lag = 0.0
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 * 1024 * 1024)
        sendto = sock.sendto
        batch = max(1, round(frames_per_s * BATCH_S))
        started = time.monotonic()
        position = 0
        while position < order.size:
            # one chunk of the sending order and the frames it refers to
            end = min(order.size, position + CHUNK_FRAMES)
            items = order[position:end]
            numbers = np.where(items >= 0, items, -1 - items)
            low, high = int(numbers.min()), int(numbers.max()) + 1
            view = memoryview(source.encode(low, high))
            due = numbers / frames_per_s
            last_batch = -1
            for index, item in enumerate(items.tolist()):
                number = item if item >= 0 else -1 - item
                if number // batch != last_batch:  # a new batch: wait for its time
                    last_batch = number // batch
                    wait = started + float(due[index]) - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                    else:
                        max_lag = max(max_lag, -wait)
                if item >= 0:
                    offset = (item - low) * size
                    sendto(view[offset:offset + size], address)
                else:
                    sendto(_garbage(rng, size), address)
                datagrams += 1
            position = end
        elapsed = time.monotonic() - started
    counts = plan.counts()
    return EmulatorReport(frames=total, datagrams=datagrams, **counts, rate_hz=rate_hz, frames_per_s=frames_per_s,
                          duration_s=periods / rate_hz, elapsed_s=elapsed, max_lag_s=max_lag, first_seq=first_seq,
                          axes=tuple(axis for _, axis in source.routes), seed=seed)


def _garbage(rng: np.random.Generator, size: int) -> bytes:
    """Random bytes of any length from 1 to twice the frame size, except the frame size."""
    length = int(rng.integers(1, 2 * size))
    if length >= size:
        length += 1
    return rng.bytes(length)


# the command line ----------------------------------------------------------------------------------
def register(commands) -> None:
    """Add ``emulate-target`` to the ``workbench`` sub-parsers ``commands``."""
    from workbench.experiments import EXPERIMENTS

    emulate = commands.add_parser(
        "emulate-target", help="send a recording or a simulation as a target's UDP frames",
        description="Act as a real-time target: send a recording, or a simulation of one experiment, as one UDP "
                    "frame per axis per control period at the real rate, with optional injected faults "
                    "(lost, duplicated, reordered frames and garbage datagrams).")
    emulate.add_argument("--to", required=True, metavar="HOST:PORT", help="where the capture listens")
    emulate.add_argument("--layout", required=True, type=Path, metavar="LAYOUT.toml", help="the frame layout (docs/capture.md)")
    source = emulate.add_mutually_exclusive_group(required=True)
    source.add_argument("--recording", type=Path, metavar="RUN.mcap", help="send this recording")
    source.add_argument("--simulate", action="store_true", help="send a simulation of --experiment")
    emulate.add_argument("--experiment", choices=EXPERIMENTS, help="with --simulate (default: square)")
    emulate.add_argument("--controller", choices=("pid", "adaptive"), help="with --simulate (default: adaptive)")
    emulate.add_argument("--duration", type=number("--duration", above=0), metavar="S",
                         help="seconds to send; the recording repeats (default: its length)")
    emulate.add_argument("--rate-hz", type=number("--rate-hz", above=0), metavar="HZ",
                         help="frames per second of each axis (default: the layout's rate_hz)")
    emulate.add_argument("--first-seq", type=number("--first-seq", kind=int, at_least=0), default=0, metavar="N",
                         help="sequence number of the first frame (default 0)")
    for name, what in (("drop", "not sent"), ("duplicate", "sent twice"), ("reorder", "sent after the next one"),
                       ("garbage", "preceded by a garbage datagram")):
        emulate.add_argument(f"--{name}", type=number(f"--{name}", at_least=0, below=1), default=0.0, metavar="P",
                             help=f"probability that a frame is {what} (default 0)")
    emulate.add_argument("--seed", type=number("--seed", kind=int, at_least=0), default=0, help="seed of the fault plan (default 0)")
    emulate.add_argument("--report-json", type=Path, metavar="FILE", help="write what was sent and injected as JSON")
    emulate.set_defaults(run=_run_emulate)


def _run_emulate(arguments) -> int:
    from loggers.frame_layout import read_layout
    from loggers.udp_capture import parse_address

    host, port = parse_address(arguments.to, option="--to")
    if port == 0:
        raise InputError("--to: port must be 1-65535, got 0")
    layout = read_layout(arguments.layout)
    if arguments.drop + arguments.duplicate + arguments.reorder >= 1.0:
        raise InputError("--drop, --duplicate and --reorder must add up to less than 1")
    from workbench.files import check_outputs

    check_outputs({"--report-json": arguments.report_json}, [arguments.recording, arguments.layout])
    if arguments.recording is not None and (arguments.experiment or arguments.controller):
        raise InputError("--experiment and --controller go with --simulate; a --recording is sent as it was recorded")
    if arguments.recording is not None:
        from loggers.mcap_reader import read_recording

        if not arguments.recording.is_file():
            raise InputError(f"--recording: file {str(arguments.recording)!r} does not exist")
        recording = read_recording(arguments.recording)
    else:
        from workbench.simulation import SimulationSettings, simulate

        recording = simulate(SimulationSettings(experiment=arguments.experiment or "square",
                                                controller=arguments.controller or "adaptive"))
    report = emulate_target(layout, recording, host=host, port=port, duration_s=arguments.duration,
                            rate_hz=arguments.rate_hz, first_seq=arguments.first_seq, drop=arguments.drop,
                            duplicate=arguments.duplicate, reorder=arguments.reorder, garbage=arguments.garbage,
                            seed=arguments.seed)
    text = json.dumps(asdict(report), indent=2)
    if arguments.report_json is not None:
        from workbench.files import replace_atomically

        replace_atomically(arguments.report_json, lambda temporary: temporary.write_text(text + "\n"),
                           option="--report-json")
    print(f"emulate-target: sent {report.frames} frames ({report.datagrams} datagrams) in {report.elapsed_s:.2f} s "
          f"at {report.frames_per_s:g} frames/s; injected {report.dropped} dropped, {report.duplicated} duplicated, "
          f"{report.reordered} reordered, {report.garbage} garbage; behind schedule at most {report.max_lag_s * 1e3:.1f} ms",
          file=sys.stderr)
    return 0
