"""``workbench capture udp``: record the binary frames a real-time target sends each control period to MCAP.

Two threads. The receiver thread only drains the socket: ``recv_into`` into preallocated blocks of
frame-sized slots, handing each full block (or a partial one when the socket falls quiet or after
``FLUSH_S``) to the main thread through a queue. The main thread decodes whole blocks with numpy,
classifies every frame by its sequence number (lost, duplicated, reordered, late, malformed; see
``docs/capture.md``), scales the fields to SI and writes them through :class:`loggers.mcap_writer.McapWriter`.
None of the anomalies stops the capture; each is a ``gap`` event and the counts are the ``capture``
metadata. SIGINT and SIGTERM end the capture and close the file properly.
"""
from __future__ import annotations

import array
import math
import os
import queue
import select
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loggers.frame_layout import unwrap_counter
from workbench.arguments import number as number_argument
from workbench.errors import InputError
from workbench.files import check_outputs

__all__ = ["CaptureSettings", "CaptureCounts", "capture_udp", "register", "parse_address"]

DEFAULT_SOCKET_BUFFER_BYTES = 32 * 1024 * 1024
DEFAULT_REORDER_WINDOW = 1000
BLOCK_FRAMES = 1024
FLUSH_S = 0.02
DRAIN_PAUSE_S = 0.002  # 40 frames at 20 000 frames/s; the socket buffer holds far more
MAX_BLOCKS = 4096
STATUS_INTERVAL_S = 5.0


@dataclass(frozen=True)
class CaptureSettings:
    """What to capture: ``host``/``port`` to bind, the frame ``layout``, the ``output`` MCAP file.

    ``duration_s`` (None: until SIGINT/SIGTERM) counts from the moment the socket is bound.
    ``reorder_window`` is in frames of one axis: a frame that arrives later than that behind the
    newest one is ``late``, and a hole in the sequence is declared lost once the newest frame is that
    far past it.
    """

    host: str
    port: int
    layout: object
    output: Path
    duration_s: float | None = None
    socket_buffer_bytes: int = DEFAULT_SOCKET_BUFFER_BYTES
    reorder_window: int = DEFAULT_REORDER_WINDOW
    status_interval_s: float = STATUS_INTERVAL_S


@dataclass
class CaptureCounts:
    """Frame counts of one capture (definitions in ``docs/capture.md``)."""

    received: int = 0      # datagrams taken from the socket
    frames: int = 0        # datagrams of the frame size with a known route
    written: int = 0       # distinct frames written to the file
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    late: int = 0
    malformed: int = 0

    def line(self) -> str:
        return (f"{self.received} received, {self.written} written, {self.lost} lost, {self.duplicated} duplicated, "
                f"{self.reordered} reordered, {self.late} late, {self.malformed} malformed")


class _Block:
    """A preallocated buffer of ``capacity`` frame-sized slots and the datagram length of each."""

    __slots__ = ("data", "slots", "lengths", "count")

    def __init__(self, capacity: int, size: int) -> None:
        self.data = bytearray(capacity * size)
        view = memoryview(self.data)
        self.slots = [view[i * size:(i + 1) * size] for i in range(capacity)]
        self.lengths = array.array("q", bytes(8 * capacity))
        self.count = 0


class _Receiver(threading.Thread):
    """Drains the socket into blocks and nothing else; full blocks go to ``full``, spent ones come back on ``free``."""

    def __init__(self, sock: socket.socket, frame_size: int) -> None:
        super().__init__(name="udp-receiver", daemon=True)
        self.sock = sock
        self.frame_size = frame_size
        # both are waited on with a timeout while SIGINT may land: a SimpleQueue.get whose deadline passes while a
        # signal interrupts it blocks for ever on CPython 3.11; Queue's does not
        self.full = queue.Queue()
        self.free = queue.Queue()
        self.allocated = 0
        self.error = None
        self.cpu_s = 0.0
        self._stop_requested = threading.Event()

    def stop(self) -> None:
        self._stop_requested.set()

    def _new_block(self) -> _Block:
        try:
            return self.free.get_nowait()
        except queue.Empty:
            pass
        while self.allocated >= MAX_BLOCKS:  # the main thread is far behind: wait for it rather than grow without bound
            try:
                return self.free.get(timeout=0.1)
            except queue.Empty:
                if self._stop_requested.is_set():
                    break  # the main thread now waits for this one and hands no block back: what is left needs more
        self.allocated += 1
        return _Block(BLOCK_FRAMES, self.frame_size)

    def run(self) -> None:
        try:
            self._drain()
        except BaseException as error:  # handed to the main thread, which reports it
            self.error = error
        finally:
            self.cpu_s = time.thread_time()

    def _drain(self) -> None:
        poller = select.poll()
        poller.register(self.sock.fileno(), select.POLLIN)
        block, count = self._new_block(), 0
        handed_at = time.monotonic()
        stop_requested = self._stop_requested.is_set
        sleep = time.sleep
        while not stop_requested():
            if poller.poll(10):
                filled, count = self._receive_available(block, count)
                if filled is not block:
                    block, handed_at = filled, time.monotonic()
                sleep(DRAIN_PAUSE_S)  # let a few datagrams gather: fewer wake-ups, same throughput
            if count and time.monotonic() - handed_at >= FLUSH_S:
                block.count = count
                self.full.put(block)
                block, count, handed_at = self._new_block(), 0, time.monotonic()
        block, count = self._receive_available(block, count)  # what the kernel still holds
        block.count = count
        self.full.put(block)

    def _receive_available(self, block, count: int):
        """Receive every datagram the kernel holds into ``block`` from slot ``count``, handing each
        full block to the main thread; returns the block being filled and its count."""
        recv_into, size = self.sock.recv_into, self.frame_size
        flags = getattr(socket, "MSG_TRUNC", 0)  # Linux: the datagram's true length, even when longer than a slot
        slots, lengths, capacity = block.slots, block.lengths, len(block.slots)
        while True:
            try:
                lengths[count] = recv_into(slots[count], size, flags)
            except BlockingIOError:
                return block, count
            count += 1
            if count == capacity:
                block.count = count
                self.full.put(block)
                block, count = self._new_block(), 0
                slots, lengths = block.slots, block.lengths


class _Route:
    """Sequence state of one route (axis): newest sequence number, holes, frames waiting to be written."""

    def __init__(self, axis: str) -> None:
        self.axis = axis
        self.first = None          # unwrapped sequence number of the first frame
        self.highest = None        # newest (largest) unwrapped sequence number seen
        self.sequence_state = None  # (raw, unwrapped) sequence number of the last frame to arrive
        self.time_state = None      # the same for the time field
        self.time_offset_ns = 0    # target time - sequence * period, from the newest frame
        self.missing = []          # holes [lo, hi] (inclusive), oldest first
        self.pending_ext = None    # accepted frames not yet written (a hole before them may still fill)
        self.pending_time = None
        self.pending_values = None
        self.last_written_ns = -1


class _Decoder:
    """Classifies and decodes blocks of frames; writes channels, gap events and counts through ``writer``."""

    def __init__(self, layout, writer, *, reorder_window: int) -> None:
        self.layout = layout
        self.writer = writer
        self.window = reorder_window
        self.counts = CaptureCounts()
        self.per_axis = {axis: CaptureCounts() for axis in layout.axes()}
        self.size = layout.size
        self.signal_fields = layout.signal_fields
        self.scales = np.array([field.scale for field in self.signal_fields])
        self.offsets = np.array([field.offset for field in self.signal_fields])
        self.trivial_scaling = bool(np.all(self.scales == 1.0) and np.all(self.offsets == 0.0))
        self.sequence_bits = layout.counter_bits(layout.sequence)
        self.time_bits = layout.counter_bits(layout.time) if layout.time and layout.dtype[layout.time].kind in "iu" else 0
        self.routes = {value: _Route(axis) for value, axis in layout.routes.items()}
        self.route_values = np.array(sorted(value for value in layout.routes if value is not None), dtype=np.int64)
        self.channels = {}
        for channel in layout.channels():
            channel_id = writer.add_channel(channel.topic, channel.signals, channel.units,
                                            metadata={"source": "udp capture", "layout": layout.name,
                                                      "divider": str(channel.divider)})
            self.channels.setdefault(channel.axis, []).append((channel_id, channel))
        self.last_time_ns = 0
        self.receiver_cpu_s = 0.0
        self.events = []  # (t_ns, axis, kind, detail) not yet handed to the writer

    def _event(self, t_ns: int, axis: str, kind: str, detail: str) -> None:
        self.events.append((t_ns, axis, kind, detail))

    # one block -------------------------------------------------------------------------------------
    def process(self, block: _Block) -> None:
        count = block.count
        if count == 0:
            return
        self.counts.received += count
        lengths = np.frombuffer(block.lengths, dtype=np.int64, count=count)
        frames = np.frombuffer(block.data, dtype=self.layout.dtype, count=count)
        good = lengths == self.size
        if not good.all():
            for length in lengths[~good].tolist():
                self._malformed(f"malformed frame of {length} bytes (a frame has {self.size})")
            frames = frames[good]
        if self.layout.route is None:
            self._process_route(self.routes[None], frames)
            self._write_ready()
            return
        values = frames[self.layout.route].astype(np.int64)
        position = np.searchsorted(self.route_values, values).clip(0, self.route_values.size - 1)
        known = self.route_values[position] == values
        if not known.all():
            for value in values[~known].tolist():
                self._malformed(f"undecodable frame: {self.layout.route} = {value} is not a route of the layout")
            frames, values, position = frames[known], values[known], position[known]
        if self.route_values.size == 1:
            self._process_route(self.routes[int(self.route_values[0])], frames)
        else:
            for index, value in enumerate(self.route_values.tolist()):
                selected = frames[position == index]
                if selected.size:
                    self._process_route(self.routes[value], selected)
        self._write_ready()

    def _malformed(self, detail: str) -> None:
        self.counts.malformed += 1
        self._event(self.last_time_ns, "", "gap", detail)

    def _process_route(self, route: _Route, frames: np.ndarray) -> None:
        counts = self.per_axis[route.axis]
        self.counts.frames += frames.size
        counts.received += frames.size
        counts.frames += frames.size
        raw = frames[self.layout.sequence]
        sequence = self._unwrap_sequence(route, raw)
        accepted, reordered = self._classify(route, sequence)
        if not accepted.all():
            frames, sequence = frames[accepted], sequence[accepted]
        if sequence.size:
            t_ns = self._times(route, frames, sequence)
            values = self._values(frames)
            self._queue(route, sequence, t_ns, values, sort=reordered)
        self._expire_holes(route)

    def _unwrap_sequence(self, route: _Route, raw: np.ndarray) -> np.ndarray:
        sequence, route.sequence_state = unwrap_counter(raw, self.sequence_bits, route.sequence_state)
        return sequence

    def _times(self, route: _Route, frames: np.ndarray, sequence: np.ndarray) -> np.ndarray:
        period = self.layout.period_ns
        if self.layout.time is None:
            return sequence * np.int64(period)
        raw = frames[self.layout.time]
        if self.time_bits:
            raw, route.time_state = unwrap_counter(raw, self.time_bits, route.time_state)
        t_ns = self.layout.time_ns_of(raw)
        route.time_offset_ns = int(t_ns[-1]) - int(sequence[-1]) * period
        return t_ns

    def _values(self, frames: np.ndarray) -> np.ndarray:
        values = np.empty((frames.size, len(self.signal_fields)))
        for column, field in enumerate(self.signal_fields):
            values[:, column] = frames[field.name]
        if not self.trivial_scaling:
            values *= self.scales
            values += self.offsets
        return values

    def _event_time(self, route: _Route, sequence: int) -> int:
        return max(sequence * self.layout.period_ns + route.time_offset_ns, 0)

    def _classify(self, route: _Route, sequence: np.ndarray) -> tuple[np.ndarray, bool]:
        """Which frames to keep (in order of arrival), and whether any arrived out of order."""
        highest = route.highest
        if highest is not None and int(sequence[0]) == highest + 1 and (
                sequence.size == 1 or bool(np.all(np.diff(sequence) == 1))):
            route.highest = int(sequence[-1])
            return np.ones(sequence.size, dtype=bool), False
        counts = self.per_axis[route.axis]
        accepted = np.ones(sequence.size, dtype=bool)
        reordered = False
        for index, number in enumerate(sequence.tolist()):
            if highest is None:
                route.first = route.highest = highest = number
            elif number > highest:
                if number > highest + 1:
                    route.missing.append([highest + 1, number - 1])
                route.highest = highest = number
                if route.missing and route.missing[0][1] <= highest - self.window:
                    self._expire_holes(route)  # at once, so that no class depends on where a block ends
            elif self._fill_hole(route, number):
                reordered = True
                self.counts.reordered += 1
                counts.reordered += 1
                self._event(self._event_time(route, number), route.axis, "gap", f"reordered seq {number}")
            elif number <= highest - self.window or number < route.first:
                accepted[index] = False
                self.counts.late += 1
                counts.late += 1
                self._event(self._event_time(route, number), route.axis, "gap",
                                        f"late seq {number}: older than the reorder window or the first frame, dropped")
            else:
                accepted[index] = False
                self.counts.duplicated += 1
                counts.duplicated += 1
                self._event(self._event_time(route, number), route.axis, "gap", f"duplicate seq {number}")
        return accepted, reordered

    @staticmethod
    def _fill_hole(route: _Route, number: int) -> bool:
        for index, (lo, hi) in enumerate(route.missing):
            if lo <= number <= hi:
                replacement = [interval for interval in ([lo, number - 1], [number + 1, hi]) if interval[0] <= interval[1]]
                route.missing[index:index + 1] = replacement
                return True
        return False

    def _expire_holes(self, route: _Route, *, everything: bool = False) -> None:
        """Declare lost the holes the reorder window has passed (all of them at the end)."""
        while route.missing and (everything or route.missing[0][1] <= route.highest - self.window):
            lo, hi = route.missing.pop(0)
            count = hi - lo + 1
            self.counts.lost += count
            self.per_axis[route.axis].lost += count
            text = f"lost {count} frame{'s' if count > 1 else ''} (seq {lo}-{hi})" if count > 1 else f"lost 1 frame (seq {lo})"
            self._event(self._event_time(route, lo), route.axis, "gap", text)

    def _queue(self, route: _Route, sequence, t_ns, values, *, sort: bool) -> None:
        if route.pending_ext is not None:
            sequence = np.concatenate([route.pending_ext, sequence])
            t_ns = np.concatenate([route.pending_time, t_ns])
            values = np.concatenate([route.pending_values, values])
        if sort:
            order = np.argsort(sequence, kind="stable")
            sequence, t_ns, values = sequence[order], t_ns[order], values[order]
        route.pending_ext, route.pending_time, route.pending_values = sequence, t_ns, values

    def _bound_ns(self, route: _Route) -> int:
        """Target time before which no new frame or event (but a late one) can still come for ``route``:
        that of its oldest hole, or of the frame a reorder window behind its newest."""
        oldest = route.highest - self.window + 1
        if route.missing:
            oldest = min(oldest, route.missing[0][0])
        return oldest * self.layout.period_ns + route.time_offset_ns

    def _write_ready(self, *, everything: bool = False) -> None:
        """Write the pending frames and events older than every axis's bound (all of them at the end).

        Events that may still come (lost, reordered, duplicated frames) are never older than the bound,
        so holding frames and events back to it hands the writer everything in time order, and its
        chunks of events stay ordered. An axis more than two reorder windows behind the newest is taken
        as silent and holds no one back.
        """
        started = [route for route in self.routes.values() if route.highest is not None]
        newest = {id(route): route.highest * self.layout.period_ns + route.time_offset_ns for route in started}
        silent_before = max(newest.values(), default=0) - 2 * self.window * self.layout.period_ns
        bounds = [self._bound_ns(route) for route in started if newest[id(route)] >= silent_before]
        common = min(bounds) if bounds else None
        for route in started:
            limit = None if everything else min(self._bound_ns(route), common if common is not None else math.inf)
            self._write_route(route, limit)
        if self.events:
            if everything or common is None:
                ready = sorted(self.events)
            else:
                ready = sorted(event for event in self.events if event[0] < common)
            if ready:
                self.events = [] if len(ready) == len(self.events) else [e for e in self.events if e[0] >= common]
                for event in ready:
                    self.writer.write_event(*event)

    def _write_route(self, route: _Route, limit_ns) -> None:
        if route.pending_ext is None:
            return
        sequence = route.pending_ext
        end = sequence.size if limit_ns is None else int(np.searchsorted(route.pending_time, limit_ns))
        if end == 0:
            return
        t_ns, values = route.pending_time[:end], route.pending_values[:end]
        if end == sequence.size:
            route.pending_ext = route.pending_time = route.pending_values = None
        else:
            route.pending_ext, route.pending_time, route.pending_values = (
                sequence[end:], route.pending_time[end:], route.pending_values[end:])
        sequence = sequence[:end]
        if self.layout.time is not None:  # a target clock that steps back is held, never written backwards
            t_ns = np.maximum.accumulate(np.maximum(t_ns, route.last_written_ns))
        route.last_written_ns = int(t_ns[-1])
        self.last_time_ns = max(self.last_time_ns, route.last_written_ns)
        for channel_id, channel in self.channels[route.axis]:
            if channel.divider == 1:
                self.writer.write_block(channel_id, t_ns, values[:, channel.columns])
            else:
                sampled = sequence % channel.divider == 0
                self.writer.write_block(channel_id, t_ns[sampled], values[sampled][:, channel.columns])
        self.counts.written += end
        self.per_axis[route.axis].written += end

    def finish(self) -> None:
        """End of the capture: every hole left is lost; everything pending is written."""
        for route in self.routes.values():
            self._expire_holes(route, everything=True)
        self._write_ready(everything=True)


# the socket ----------------------------------------------------------------------------------------
def parse_address(text: str, *, option: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for IPv6) -> (host, port); a mistake is an InputError naming ``option``."""
    host, colon, port_text = text.rpartition(":")
    if not colon or not host:
        raise InputError(f"{option} must be HOST:PORT such as 127.0.0.1:9870, got {text!r}")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        raise InputError(f"{option}: port must be a whole number 0-65535, got {port_text!r}") from None
    if not 0 <= port <= 65535:
        raise InputError(f"{option}: port must be 0-65535, got {port}")
    return host, port


def _resolve(host: str, port: int, *, option: str, passive: bool):
    try:
        family, _, _, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM,
                                                      flags=socket.AI_PASSIVE if passive else 0)[0]
    except socket.gaierror as error:
        raise InputError(f"{option}: cannot resolve host {host!r}: {error.strerror}") from None
    return family, address


def open_socket(host: str, port: int, requested_bytes: int) -> tuple[socket.socket, int, bool]:
    """A bound, non-blocking UDP socket with a receive buffer as large as the kernel grants.

    Returns the socket, the granted size in bytes (``getsockopt``; Linux reports twice what it
    accepted, the other half being its bookkeeping) and whether the limit could be forced past
    ``net.core.rmem_max`` (SO_RCVBUFFORCE, needs CAP_NET_ADMIN).
    """
    family, address = _resolve(host, port, option="--bind", passive=True)
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        forced = False
        force = getattr(socket, "SO_RCVBUFFORCE", None)
        if force is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, force, requested_bytes)
                forced = True
            except OSError:
                pass
        if not forced:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, requested_bytes)
        granted = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        try:
            sock.bind(address)
        except OSError as error:
            raise InputError(f"--bind: cannot bind {host}:{port}: {error.strerror}") from None
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock, granted, forced


def socket_drops(sock: socket.socket) -> int | None:
    """Datagrams the kernel dropped for this socket because its buffer was full (Linux /proc/net/udp*)."""
    inode = str(os.fstat(sock.fileno()).st_ino)
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table) as stream:
                next(stream)
                for line in stream:
                    parts = line.split()
                    if len(parts) >= 13 and parts[9] == inode:
                        return int(parts[-1])
        except OSError:
            continue
    return None


# the capture ---------------------------------------------------------------------------------------
def capture_udp(settings: CaptureSettings, *, log=None, wrap_writer=None) -> CaptureCounts:
    """Capture until ``settings.duration_s`` has passed or SIGINT/SIGTERM arrives; returns the counts.

    ``wrap_writer(writer) -> writer``, if given, wraps the MCAP writer (``--view`` shows what is written).
    """
    from loggers.mcap_writer import McapWriter

    log = log or (lambda text: print(text, file=sys.stderr, flush=True))
    layout = settings.layout
    output = Path(settings.output)
    check_outputs({"-o": output})
    sock, granted, forced = open_socket(settings.host, settings.port, settings.socket_buffer_bytes)
    stop = threading.Event()
    previous_handlers = {}

    def request_stop(number, frame):
        stop.set()

    try:
        bound_host, bound_port = sock.getsockname()[:2]
        listening = (f"capture: listening on {bound_host}:{bound_port} for {layout.size}-byte frames ({layout.name}); "
            f"socket buffer requested {settings.socket_buffer_bytes} B, granted {granted} B"
            + ("" if forced or granted >= settings.socket_buffer_bytes else " (raise net.core.rmem_max for more)"))
        writer = McapWriter(output)
        if wrap_writer is not None:
            writer = wrap_writer(writer)
        with writer:
            decoder = _Decoder(layout, writer, reorder_window=settings.reorder_window)
            for number in (signal.SIGINT, signal.SIGTERM):  # before the line that tells a caller it may send
                previous_handlers[number] = signal.signal(number, request_stop)
            log(listening)
            started_wall = time.time()
            counts = _run(settings, sock, decoder, stop, log)
            drops = socket_drops(sock)
            writer.add_metadata("capture", {
                "source": "udp", "bind": f"{bound_host}:{bound_port}", "layout": layout.name,
                "frame_bytes": layout.size, "rate_hz": layout.rate_hz, "axes": list(layout.axes()),
                **{name: getattr(counts, name) for name in CaptureCounts.__dataclass_fields__},
                "per_axis": {axis: vars(axis_counts) for axis, axis_counts in decoder.per_axis.items()},
                "reorder_window_frames": settings.reorder_window,
                "socket_buffer_requested_bytes": settings.socket_buffer_bytes,
                "socket_buffer_granted_bytes": granted, "socket_buffer_forced": forced,
                "socket_drops": -1 if drops is None else drops,
                "started_unix_s": started_wall, "wall_s": time.time() - started_wall,
                "cpu_s": _cpu_seconds(), "receiver_thread_cpu_s": decoder.receiver_cpu_s,
            })
        log(f"capture: {counts.line()}; kernel socket drops {drops if drops is not None else 'unknown'}; wrote {output}")
        return counts
    finally:
        for number, handler in previous_handlers.items():
            signal.signal(number, handler)
        sock.close()


def _cpu_seconds() -> float:
    times = os.times()
    return times.user + times.system


def _run(settings: CaptureSettings, sock, decoder: _Decoder, stop: threading.Event, log) -> CaptureCounts:
    sys.setswitchinterval(0.001)  # the receiver thread gets the interpreter back within 1 ms
    receiver = _Receiver(sock, settings.layout.size)
    receiver.start()
    started = time.monotonic()
    deadline = None if settings.duration_s is None else started + settings.duration_s
    next_status = started + settings.status_interval_s if settings.status_interval_s > 0 else math.inf
    try:
        while not stop.is_set():
            try:
                block = receiver.full.get(timeout=0.1)
            except queue.Empty:
                block = None
            if block is not None:
                decoder.process(block)
                receiver.free.put(block)
            if receiver.error is not None:
                raise receiver.error
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            if now >= next_status:
                log(f"capture: {now - started:7.1f} s, {decoder.counts.line()}")
                next_status += settings.status_interval_s
    finally:
        receiver.stop()
        receiver.join()
    while True:
        try:
            block = receiver.full.get_nowait()
        except queue.Empty:
            break
        decoder.process(block)
    if receiver.error is not None:
        raise receiver.error
    decoder.finish()
    decoder.receiver_cpu_s = receiver.cpu_s
    return decoder.counts


# the command line ----------------------------------------------------------------------------------
def register(commands) -> None:
    """Add ``capture`` with its ``udp`` sub-command to the ``workbench`` sub-parsers ``commands``."""
    capture = commands.add_parser("capture", help="record a real-time target's frames to MCAP",
                                  description="Record the frames a real-time target sends to an MCAP file.")
    sources = capture.add_subparsers(dest="source", required=True, parser_class=type(capture), metavar="SOURCE")
    udp = sources.add_parser("udp", help="receive one UDP datagram per frame",
                             description="Receive the binary frame a real-time target sends each control period "
                                         "over UDP, count lost, duplicated, reordered and malformed frames as gap "
                                         "events and write the signals, scaled to SI, to MCAP. SIGINT or SIGTERM "
                                         "ends the capture and closes the file.")
    udp.add_argument("--bind", required=True, metavar="HOST:PORT", help="address to listen on (port 0: any free port)")
    udp.add_argument("--layout", required=True, type=Path, metavar="LAYOUT.toml", help="the frame layout (docs/capture.md)")
    udp.add_argument("-o", "--output", required=True, type=Path, metavar="OUT.mcap", help="the MCAP file to write")
    udp.add_argument("--duration", type=number_argument("--duration", above=0), metavar="S",
                     help="stop after S seconds (default: at SIGINT or SIGTERM)")
    udp.add_argument("--socket-buffer", type=number_argument("--socket-buffer", kind=int, above=0), default=DEFAULT_SOCKET_BUFFER_BYTES,
                     metavar="BYTES", help=f"receive buffer to ask the kernel for (default {DEFAULT_SOCKET_BUFFER_BYTES})")
    udp.add_argument("--reorder-window", type=number_argument("--reorder-window", kind=int, above=0), default=DEFAULT_REORDER_WINDOW,
                     metavar="FRAMES", help=f"frames of one axis a late frame may trail by (default {DEFAULT_REORDER_WINDOW})")
    udp.add_argument("--status-interval", type=number_argument("--status-interval", above=0), default=STATUS_INTERVAL_S,
                     metavar="S", help=f"seconds between status lines on stderr (default {STATUS_INTERVAL_S:g})")
    udp.add_argument("--view", action="store_true",
                     help="stream what is recorded to a rerun viewer (to OUT.rrd when there is no display)")
    udp.set_defaults(run=_run_capture)


def _run_capture(arguments) -> int:
    from loggers.frame_layout import read_layout

    host, port = parse_address(arguments.bind, option="--bind")
    layout = read_layout(arguments.layout)
    settings = CaptureSettings(host=host, port=port, layout=layout, output=arguments.output,
                               duration_s=arguments.duration, socket_buffer_bytes=arguments.socket_buffer,
                               reorder_window=arguments.reorder_window, status_interval_s=arguments.status_interval)
    def viewing(writer):
        from views.live import LiveViewer, ViewingWriter  # the command line sits on top of views

        return ViewingWriter(writer, LiveViewer(layout.axes(), fallback=Path(arguments.output).with_suffix(".rrd")))
    capture_udp(settings, wrap_writer=viewing if arguments.view else None)
    return 0
