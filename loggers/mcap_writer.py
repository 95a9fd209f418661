"""Write recordings to MCAP: protobuf channels, whole blocks of messages at once, chunks flushed by time.

The records other than messages (header, schemas, channels, chunk frames, indexes, metadata,
attachments, summary, footer) are built by the ``mcap`` library's record classes. The message records
inside the chunks, and their message indexes, are built as numpy structured arrays
(:mod:`loggers.message_layout`): the per-message ``Writer.add_message`` path is the bottleneck at
10 kHz (``benchmarks/bench_mcap.py`` measures both).

Message index records are left out: they are optional, uncompressed, and 16 bytes a message would
make the file a third larger; readers find the messages through the chunk indexes of the summary.

Crash safety: every chunk holds one channel's messages from one window of ``flush_interval_ns`` of
recorded time. A window is written, and handed to the operating system, as soon as any channel
records a message past its end, so when the writing process dies, every message older than the flush
interval is already in the file. The file is written under ``<path>.part`` and renamed on
:meth:`McapWriter.close`; after a crash, ``workbench recover`` salvages the ``.part`` file.
"""
from __future__ import annotations

import json
import os
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from loggers.message_layout import (EVENT_TOPIC, MESSAGE_RECORD_HEADER_BYTES, event_schema, expected_tag,
                                    loop_schema, message_record_dtype)
from workbench.errors import InputError

__all__ = ["McapWriter", "write_recording", "write_in_time_order", "software_version", "DEFAULT_FLUSH_INTERVAL_NS", "PART_SUFFIX",
           "SOFTWARE_METADATA"]

DEFAULT_FLUSH_INTERVAL_NS = 500_000_000
PART_SUFFIX = ".part"
#: windows that write_in_time_order feeds at once (their chunks are compressed in parallel)
WINDOWS_PER_STEP = 8
PROFILE = ""
SOFTWARE = "lsrm-motion-workbench"
SOFTWARE_METADATA = "software"


def software_version() -> str:
    """The installed version of this project."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(SOFTWARE)
    except PackageNotFoundError:
        return "unknown"


@dataclass
class _LoopChannel:
    """A registered fixed-layout channel and its messages waiting for their window to close."""

    channel_id: int
    topic: str
    signals: tuple
    record_dtype: np.dtype
    record_template: np.ndarray
    next_sequence: int = 0
    last_time_ns: int = -1
    pending: list = field(default_factory=list)  # (t_ns (n,), [signal (n,), ...]) blocks, oldest first


@dataclass
class _RawChannel:
    """A channel whose messages arrive encoded (events, or a channel copied from another file)."""

    channel_id: int
    next_sequence: int = 0
    pending: list = field(default_factory=list)  # (t_ns, bytes)


def part_path(path: Path) -> Path:
    """Where a file being written to ``path`` lives until it is complete."""
    return path.with_name(path.name + PART_SUFFIX)


class McapWriter:
    """Streams channels of float64 signals and events into one MCAP file.

    Parameters
    ----------
    path
        The finished file; until :meth:`close` the data goes to ``<path>.part``.
    flush_interval_ns
        Width of a chunk's window of recorded time, in ns; also the most recorded time that can be
        lost when the writer is killed.
    compression_level
        zstd level of the chunks (1: on these signals both smaller and faster than the default 3).
    """

    def __init__(self, path, *, flush_interval_ns: int = DEFAULT_FLUSH_INTERVAL_NS, compression_level: int = 1,
                 library: str = "") -> None:
        from mcap.records import Header
        from mcap.writer import LIBRARY_IDENTIFIER, MCAP0_MAGIC

        if not (isinstance(flush_interval_ns, int) and flush_interval_ns > 0):
            raise ValueError(f"flush_interval_ns must be a positive integer, got {flush_interval_ns!r}")
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise InputError(f"output folder {str(self.path.parent)!r} does not exist")
        if self.path.is_dir():
            raise InputError(f"output {str(self.path)!r} is a folder; give a file name such as run.mcap")
        self.part = part_path(self.path)
        self.flush_interval_ns = flush_interval_ns
        self._compression_level = compression_level
        self._pool = None
        self._stream = open(self.part, "wb")
        self._schemas = {}
        self._channels = {}
        self._loops = {}
        self._raws = {}
        self._event_channel_id = None
        self._event_class = None
        self._chunk_indexes = []
        self._metadata_indexes = []
        self._attachment_indexes = []
        self._message_counts = defaultdict(int)
        self._start_ns = None
        self._end_ns = 0
        self._latest_ns = -1
        self._closed = False
        self._stream.write(MCAP0_MAGIC)  # handed over with the header record below
        self._write_records([Header(profile=PROFILE, library=library or f"{SOFTWARE} {software_version()}, {LIBRARY_IDENTIFIER}")])
        self.add_metadata(SOFTWARE_METADATA, {"name": SOFTWARE, "version": software_version()})

    # registration --------------------------------------------------------------------------------
    def add_channel(self, topic: str, signals, units, *, metadata=None) -> int:
        """Register a channel of float64 ``signals`` (``axis/quantity`` names) on ``topic``; returns its id.

        ``units`` maps each signal to its unit; they go into the channel metadata as ``units`` (JSON,
        by quantity) with any extra ``metadata`` (str -> str).
        """
        signals = tuple(signals)
        if topic in {channel.topic for channel in self._channels.values()}:
            raise ValueError(f"topic {topic!r} is registered twice")
        missing = [signal for signal in signals if signal not in units]
        if missing:
            raise ValueError(f"topic {topic!r}: no unit for {', '.join(missing)}")
        schema = loop_schema(topic, signals)
        schema_id = self._add_schema(schema.name, schema.data)
        channel_metadata = {"units": json.dumps({quantity: units[signal] for quantity, signal in zip(schema.fields, signals)})}
        channel_metadata.update({str(key): str(value) for key, value in (metadata or {}).items()})
        channel_id = self._add_channel(topic, schema_id, channel_metadata)
        record_dtype = message_record_dtype(len(signals))
        template = np.zeros((), dtype=record_dtype)
        template["opcode"] = 0x05
        template["length"] = record_dtype.itemsize - 9
        template["channel_id"] = channel_id
        for number in range(1, len(signals) + 1):
            template[f"tag{number}"] = expected_tag(number)
        self._loops[channel_id] = _LoopChannel(channel_id, topic, signals, record_dtype, template)
        return channel_id

    def add_raw_channel(self, topic: str, *, message_encoding: str, schema_name: str, schema_encoding: str,
                        schema_data: bytes, metadata=None) -> int:
        """Register a channel whose messages are written already encoded (:meth:`write_raw`)."""
        if topic in {channel.topic for channel in self._channels.values()}:
            raise ValueError(f"topic {topic!r} is registered twice")
        schema_id = self._add_schema(schema_name, schema_data, encoding=schema_encoding) if schema_encoding else 0
        channel_id = self._add_channel(topic, schema_id, dict(metadata or {}), message_encoding=message_encoding)
        self._raws[channel_id] = _RawChannel(channel_id)
        return channel_id

    def write_raw(self, channel_id: int, t_ns: int, data: bytes) -> None:
        """Append one encoded message at log time ``t_ns``."""
        self._advance(self._queue_raw(channel_id, t_ns, data))

    def _queue_raw(self, channel_id: int, t_ns: int, data: bytes) -> int:
        if int(t_ns) < 0:
            raise ValueError(f"log times must be >= 0, got {t_ns}")
        self._raws[channel_id].pending.append((int(t_ns), bytes(data)))
        return int(t_ns)

    def _add_schema(self, name: str, data: bytes, *, encoding: str = "protobuf") -> int:
        from mcap.records import Schema

        schema_id = len(self._schemas) + 1
        record = Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._schemas[schema_id] = record
        self._write_records([record])
        return schema_id

    def _add_channel(self, topic: str, schema_id: int, metadata: dict, *, message_encoding: str = "protobuf") -> int:
        from mcap.records import Channel

        channel_id = len(self._channels) + 1
        record = Channel(id=channel_id, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                         metadata=metadata)
        self._channels[channel_id] = record
        self._write_records([record])
        return channel_id

    # data ------------------------------------------------------------------------------------------
    def write_block(self, channel_id: int, t_ns: np.ndarray, values) -> None:
        """Append N messages: ``t_ns`` (N,) integer log times in ns, non-decreasing; ``values`` (N, signals)
        float64, or one (N,) array per signal in the channel's order. The data are copied."""
        latest = self._queue_block(channel_id, t_ns, values)
        if latest is not None:
            self._advance(latest)

    def _queue_block(self, channel_id: int, t_ns: np.ndarray, values) -> int | None:
        """Validate and queue a block without writing anything; returns its last log time."""
        channel = self._loops.get(channel_id)
        if channel is None:
            raise ValueError(f"no loop channel with id {channel_id}")
        t_ns = np.asarray(t_ns)
        if t_ns.dtype.kind not in "iu" or t_ns.ndim != 1:
            raise TypeError(f"{channel.topic}: t_ns must be a 1-D integer array, got {t_ns.dtype} {t_ns.shape}")
        if isinstance(values, np.ndarray):
            if values.shape != (t_ns.size, len(channel.signals)):
                raise ValueError(f"{channel.topic}: values must have shape {(t_ns.size, len(channel.signals))}, "
                                 f"got {values.shape}")
            columns = [np.array(values[:, k], dtype=np.float64) for k in range(values.shape[1])]
        else:
            columns = [np.array(column, dtype=np.float64) for column in values]
            if len(columns) != len(channel.signals) or any(c.shape != t_ns.shape for c in columns):
                raise ValueError(f"{channel.topic}: give {len(channel.signals)} signals of shape {t_ns.shape}")
        if t_ns.size == 0:
            return None
        t_ns = t_ns.astype(np.int64)
        if t_ns[0] < max(channel.last_time_ns, 0) or np.any(np.diff(t_ns) < 0):
            raise ValueError(f"{channel.topic}: times must be >= 0 and non-decreasing")
        channel.last_time_ns = int(t_ns[-1])
        channel.pending.append((t_ns, columns))
        return channel.last_time_ns

    def write_event(self, t_ns: int, axis: str, kind: str, detail: str = "") -> None:
        """Record one event (mode switch, guard trip, gap) at ``t_ns`` on the ``events`` topic."""
        self._advance(self._queue_event(t_ns, axis, kind, detail))

    def _register_events(self) -> None:
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        schema = event_schema()
        pool = descriptor_pool.DescriptorPool()
        for proto in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(proto)
        self._event_class = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
        self._event_channel_id = self.add_raw_channel(EVENT_TOPIC, message_encoding="protobuf", schema_name=schema.name,
                                                      schema_encoding="protobuf", schema_data=schema.data)

    def _queue_event(self, t_ns: int, axis: str, kind: str, detail: str) -> int:
        if self._event_channel_id is None:
            self._register_events()
        message = self._event_class(axis=axis, kind=kind, detail=detail)
        return self._queue_raw(self._event_channel_id, t_ns, message.SerializeToString())

    def add_metadata(self, name: str, data, *, encode: bool = True) -> None:
        """A metadata record ``name``; each value is stored as JSON text (``encode=False``: ``data``
        is already str -> str, as read from a file)."""
        from mcap.records import Metadata, MetadataIndex

        encoded = {str(key): json.dumps(value) if encode else str(value) for key, value in data.items()}
        record = Metadata(name=name, metadata=encoded)
        offset = self._stream.tell()
        length = self._write_records([record])
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def add_attachment(self, name: str, media_type: str, data: bytes, *, log_time_ns: int = 0) -> None:
        """An attachment (for example the run configuration) stored whole in the file."""
        from mcap.records import Attachment, AttachmentIndex

        record = Attachment(log_time=log_time_ns, create_time=log_time_ns, name=name, media_type=media_type, data=data)
        offset = self._stream.tell()
        length = self._write_records([record])
        self._attachment_indexes.append(AttachmentIndex(offset=offset, length=length, log_time=log_time_ns,
                                                        create_time=log_time_ns, data_size=len(data), name=name,
                                                        media_type=media_type))

    # windows and chunks ----------------------------------------------------------------------------
    def _advance(self, t_ns: int) -> None:
        """Write every window that closed now that the recording reached ``t_ns``."""
        self._latest_ns = max(self._latest_ns, t_ns)
        self._write_closed((self._latest_ns // self.flush_interval_ns) * self.flush_interval_ns)

    def _write_closed(self, closed_before: int | None) -> None:
        """Write every pending message older than ``closed_before`` (all if None), one chunk a window
        and channel, in time order. Each chunk's records are built here while the previous ones are
        compressed in worker threads (zstd and zlib release the GIL)."""
        jobs = []
        for channel in self._loops.values():
            jobs += self._loop_chunks(channel, closed_before)
        for channel in self._raws.values():
            jobs += self._raw_chunks(channel, closed_before)
        if not jobs:
            return
        jobs.sort(key=lambda job: (int(job[1][0]) // self.flush_interval_ns, job[0].channel_id))
        pool = self._compression_pool()
        started = []
        for channel, t_ns, payload in jobs:
            records = self._loop_records(channel, t_ns, payload) if isinstance(channel, _LoopChannel) else payload
            started.append((channel.channel_id, records, t_ns, pool.submit(self._compress, records)))
        for channel_id, records, t_ns, compressing in started:
            compressed, crc = compressing.result()
            self._write_chunk(channel_id, records, compressed, crc, t_ns)

    def _compress(self, records) -> tuple:
        """``(zstd bytes, CRC-32)`` of a chunk's records; runs in a worker thread."""
        import zstandard

        return zstandard.ZstdCompressor(level=self._compression_level).compress(records), zlib.crc32(records)

    def _compression_pool(self):
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)))
        return self._pool

    def _loop_chunks(self, channel: _LoopChannel, closed_before: int | None) -> list:
        """``(channel, t_ns, columns)`` of each closed window of ``channel``, taken off pending."""
        if not channel.pending or (closed_before is not None and channel.pending[0][0][0] >= closed_before):
            return []
        if len(channel.pending) > 1:
            t_ns = np.concatenate([t for t, _ in channel.pending])
            columns = [np.concatenate(parts) for parts in zip(*(c for _, c in channel.pending))]
        else:
            t_ns, columns = channel.pending[0]
        end = t_ns.size if closed_before is None else int(np.searchsorted(t_ns, closed_before, side="left"))
        windows = t_ns[:end] // self.flush_interval_ns
        starts = np.flatnonzero(np.r_[True, windows[1:] != windows[:-1]])
        chunks = [(channel, t_ns[a:b], [c[a:b] for c in columns]) for a, b in zip(starts, np.r_[starts[1:], end])]
        channel.pending = [(t_ns[end:], [c[end:] for c in columns])] if end < t_ns.size else []
        return chunks

    def _loop_records(self, channel: _LoopChannel, t_ns: np.ndarray, columns: list) -> np.ndarray:
        """The MCAP message records of N messages, as one structured array."""
        count = t_ns.size
        records = np.empty(count, dtype=channel.record_dtype)
        records[...] = channel.record_template
        records["sequence"] = np.arange(channel.next_sequence, channel.next_sequence + count, dtype=np.uint64).astype(np.uint32)
        records["log_time"] = t_ns
        records["publish_time"] = t_ns
        for number, column in enumerate(columns, start=1):
            records[f"v{number}"] = column
        channel.next_sequence += count
        return records

    def _raw_chunks(self, channel: _RawChannel, closed_before: int | None) -> list:
        """``(channel, message records, t_ns)`` of each closed window of a raw channel."""
        import struct

        ready = sorted((item for item in channel.pending if closed_before is None or item[0] < closed_before),
                       key=lambda item: item[0])
        if not ready:
            return []
        channel.pending = [item for item in channel.pending if not (closed_before is None or item[0] < closed_before)]
        chunks, start = [], 0
        windows = [t // self.flush_interval_ns for t, _ in ready]
        for index in range(1, len(ready) + 1):
            if index == len(ready) or windows[index] != windows[start]:
                parts = []
                for t_ns, data in ready[start:index]:
                    parts.append(struct.pack("<BQHIQQ", 0x05, MESSAGE_RECORD_HEADER_BYTES - 9 + len(data),
                                             channel.channel_id, channel.next_sequence & 0xFFFFFFFF, t_ns, t_ns) + data)
                    channel.next_sequence += 1
                chunks.append((channel, np.array([t for t, _ in ready[start:index]], dtype=np.int64), b"".join(parts)))
                start = index
        return chunks

    def _write_chunk(self, channel_id: int, records, compressed: bytes, crc: int, t_ns: np.ndarray) -> None:
        """One chunk record of ``channel_id``'s message ``records`` (log times ``t_ns``): zstd
        ``compressed``, CRC-32 ``crc``."""
        from mcap.records import Chunk, ChunkIndex

        start, end = int(t_ns[0]), int(t_ns[-1])
        size = records.nbytes if isinstance(records, np.ndarray) else len(records)
        chunk = Chunk(compression="zstd", data=compressed, message_start_time=start, message_end_time=end,
                      uncompressed_crc=crc, uncompressed_size=size)
        chunk_offset = self._stream.tell()
        chunk_length = self._write_records([chunk])
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset, chunk_length=chunk_length,
            message_index_offsets={}, message_index_length=0, compression="zstd",
            compressed_size=len(compressed), uncompressed_size=size))
        self._message_counts[channel_id] += t_ns.size
        self._start_ns = start if self._start_ns is None else min(self._start_ns, start)
        self._end_ns = max(self._end_ns, end)

    def _write_records(self, records) -> int:
        """Serialize ``records`` with the mcap library, append them and hand them to the operating
        system (so a killed process leaves them in the file); returns the bytes written."""
        from mcap.data_stream import RecordBuilder

        builder = RecordBuilder()
        for record in records:
            record.write(builder)
        data = builder.end()
        self._stream.write(data)
        self._stream.flush()
        return len(data)

    # the end ---------------------------------------------------------------------------------------
    def close(self) -> Path:
        """Write what is pending, the summary and the footer; rename ``.part`` to the path; returns it."""
        from mcap.data_stream import RecordBuilder
        from mcap.opcode import Opcode
        from mcap.records import DataEnd, Footer, Statistics, SummaryOffset
        from mcap.writer import MCAP0_MAGIC
        import struct

        if self._closed:
            return self.path
        self._write_closed(None)
        if self._pool is not None:
            self._pool.shutdown()
        self._write_records([DataEnd(data_section_crc=0)])
        summary_start = self._stream.tell()
        builder = RecordBuilder()
        offsets = []
        statistics = Statistics(
            message_count=sum(self._message_counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_ns or 0, message_end_time=self._end_ns,
            channel_message_counts=dict(self._message_counts))
        for opcode, group in ((Opcode.SCHEMA, self._schemas.values()), (Opcode.CHANNEL, self._channels.values()),
                              (Opcode.STATISTICS, [statistics]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                              (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
                              (Opcode.METADATA_INDEX, self._metadata_indexes)):
            group_start = builder.count
            for record in group:
                record.write(builder)
            if builder.count > group_start:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                             group_length=builder.count - group_start))
        summary_offset_start = summary_start + builder.count
        for record in offsets:
            record.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        self._stream.write(summary)
        self._write_records([Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                    summary_crc=crc)])
        self._stream.write(MCAP0_MAGIC)
        self._stream.close()
        os.replace(self.part, self.path)
        self._closed = True
        return self.path

    def abort(self) -> None:
        """Stop and delete the ``.part`` file."""
        if not self._closed:
            if self._pool is not None:
                self._pool.shutdown(cancel_futures=True)
            self._stream.close()
            self.part.unlink(missing_ok=True)
            self._closed = True

    def __enter__(self) -> "McapWriter":
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


def write_recording(recording, path, *, metadata_records=None, attachments=(),
                    flush_interval_ns: int = DEFAULT_FLUSH_INTERVAL_NS) -> Path:
    """Write a :class:`~workbench.recording.Recording` to ``path`` (through ``<path>.part``).

    Channels become topics, events the ``events`` topic, ``recording.metadata`` the metadata record
    ``run`` (one JSON value per key), ``metadata_records`` (name -> mapping) more metadata records;
    ``attachments`` are ``(name, media_type, data)``. Windows of recorded time are written in time
    order across channels, as a live recording would be.
    """
    with McapWriter(path, flush_interval_ns=flush_interval_ns) as writer:
        if recording.metadata:
            writer.add_metadata("run", recording.metadata)
        for name, record in (metadata_records or {}).items():
            writer.add_metadata(name, record)
        for name, media_type, data in attachments:
            writer.add_attachment(name, media_type, data)
        streams = []
        for channel in recording.channels.values():
            signals = list(channel.signals)
            channel_id = writer.add_channel(channel.name, signals, channel.units)
            streams.append(("block", channel_id, channel.t_ns, [channel.signals[s] for s in signals]))
        events = sorted(recording.events, key=lambda event: event.t_ns)
        streams.append(("event", None, np.array([e.t_ns for e in events], dtype=np.int64), events))
        write_in_time_order(writer, streams)
    return Path(path)


def write_in_time_order(writer: McapWriter, streams: list) -> None:
    """Feed ``streams`` to ``writer`` one flush window at a time, so chunks come in time order.

    Each stream is ``(kind, channel_id, t_ns (N,) int64 sorted, payload)``: kind ``"block"`` with
    payload one (N,) float64 array per signal, ``"raw"`` with N encoded messages, ``"event"`` with N events.
    """
    window = writer.flush_interval_ns
    positions = [0] * len(streams)
    while True:
        waiting = [int(t[i]) for (_, _, t, _), i in zip(streams, positions) if i < t.size]
        if not waiting:
            return
        # the next WINDOWS_PER_STEP windows from the first one holding a message, queued for every
        # stream before any is written: their chunks are compressed together and written in time order
        window_end = (min(waiting) // window + WINDOWS_PER_STEP) * window
        latest = 0
        for number, (kind, channel_id, t_ns, payload) in enumerate(streams):
            lo = positions[number]
            hi = int(np.searchsorted(t_ns, window_end, side="left"))
            if hi <= lo:
                continue
            positions[number] = hi
            latest = max(latest, int(t_ns[hi - 1]))
            if kind == "block":
                writer._queue_block(channel_id, t_ns[lo:hi], [column[lo:hi] for column in payload])
            elif kind == "raw":
                for index in range(lo, hi):
                    writer._queue_raw(channel_id, int(t_ns[index]), payload[index])
            else:
                for event in payload[lo:hi]:
                    writer._queue_event(event.t_ns, event.axis, event.kind, event.detail)
        writer._advance(latest)
