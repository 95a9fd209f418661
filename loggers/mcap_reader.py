"""Read MCAP files into the workbench's :class:`~workbench.recording.Recording` or pandas DataFrames.

The file is walked record by record (:func:`scan`), every chunk's CRC is checked, and each channel's
messages are decoded with the schema stored in the file. Messages of only-double schemas written with
every field present (as :mod:`loggers.mcap_writer` writes them) are decoded a whole chunk at a time
through a numpy view; any other protobuf message goes through the protobuf library. A truncated or
corrupt file is refused with one line that points to ``workbench recover``.
"""
from __future__ import annotations

import json
import mmap
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from loggers.message_layout import (EVENT_SCHEMA_NAME, MESSAGE_RECORD_HEADER_BYTES, expected_tag, fixed_layout_of,
                                    message_record_dtype)
from workbench.errors import InputError
from workbench.recording import Channel, Event, Recording

__all__ = ["read_recording", "read_dataframes", "recording_from_scan", "scan", "channel_arrays", "channel_signals", "decode_events", "FileScan", "MAGIC", "RUN_METADATA",
           "SCAN_MODES"]

MAGIC = b"\x89MCAP0\r\n"
RUN_METADATA = "run"
_OPCODE_SCHEMA, _OPCODE_CHANNEL, _OPCODE_MESSAGE, _OPCODE_CHUNK = 0x03, 0x04, 0x05, 0x06
_OPCODE_METADATA, _OPCODE_ATTACHMENT, _OPCODE_DATA_END, _OPCODE_FOOTER = 0x0C, 0x09, 0x0F, 0x02
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")


@dataclass
class ChannelMessages:
    """One channel's messages as found: decoded blocks (``t_ns`` (N,), columns (k, N)) and raw messages."""

    channel_id: int
    topic: str
    schema_name: str
    schema_data: bytes
    message_encoding: str
    metadata: dict
    fields: tuple | None  # the fixed layout's quantities, None for other schemas
    blocks: list = field(default_factory=list)
    raw: list = field(default_factory=list)  # (log_time, payload bytes)

    @property
    def count(self) -> int:
        return sum(t.size for t, _ in self.blocks) + len(self.raw)


@dataclass
class FileScan:
    """What one pass over a file found: channels with their messages, metadata, attachments, problems.

    ``problems`` is empty for a complete, intact file; each entry says what is wrong and where.
    """

    channels: dict
    metadata: dict
    attachments: list
    problems: list
    chunk_count: int = 0
    complete: bool = False


def _read_string(data, offset: int):
    (length,) = struct.unpack_from("<I", data, offset)
    end = offset + 4 + length
    if end > len(data):
        raise ValueError("string runs past its record")
    return bytes(data[offset + 4:end]).decode("utf-8"), end


def _read_map(data, offset: int):
    (size,) = struct.unpack_from("<I", data, offset)
    offset += 4
    end = offset + size
    result = {}
    while offset < end:
        key, offset = _read_string(data, offset)
        value, offset = _read_string(data, offset)
        result[key] = value
    return result, offset


def _schema(body):
    schema_id, = struct.unpack_from("<H", body, 0)
    name, offset = _read_string(body, 2)
    encoding, offset = _read_string(body, offset)
    (length,) = struct.unpack_from("<I", body, offset)
    return schema_id, name, encoding, bytes(body[offset + 4:offset + 4 + length])


def _channel(body):
    channel_id, schema_id = struct.unpack_from("<HH", body, 0)
    topic, offset = _read_string(body, 4)
    encoding, offset = _read_string(body, offset)
    metadata, _ = _read_map(body, offset)
    return channel_id, schema_id, topic, encoding, metadata


class _Decoder:
    """Collects schemas, channels and messages while records are walked."""

    def __init__(self) -> None:
        self.schemas = {}
        self.channels = {}
        self.metadata = {}
        self.attachments = []

    def record(self, opcode: int, body) -> None:
        if opcode == _OPCODE_SCHEMA:
            schema_id, name, encoding, data = _schema(body)
            self.schemas[schema_id] = (name, encoding, data)
        elif opcode == _OPCODE_CHANNEL:
            channel_id, schema_id, topic, encoding, metadata = _channel(body)
            if channel_id not in self.channels:
                name, schema_encoding, data = self.schemas.get(schema_id, ("", "", b""))
                fields = fixed_layout_of(name, data) if schema_encoding == "protobuf" and encoding == "protobuf" else None
                self.channels[channel_id] = ChannelMessages(channel_id, topic, name, data, encoding, metadata, fields)
        elif opcode == _OPCODE_MESSAGE:
            channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(body, 0)
            channel = self.channels.get(channel_id)
            if channel is None:
                raise ValueError(f"message on channel {channel_id}, which was never declared")
            channel.raw.append((log_time, bytes(body[_MESSAGE_HEAD.size:])))
        elif opcode == _OPCODE_METADATA:
            name, offset = _read_string(body, 0)
            self.metadata[name], _ = _read_map(body, offset)
        elif opcode == _OPCODE_ATTACHMENT:
            log_time, create_time = struct.unpack_from("<QQ", body, 0)
            name, offset = _read_string(body, 16)
            media_type, offset = _read_string(body, offset)
            (length,) = struct.unpack_from("<Q", body, offset)
            self.attachments.append((name, media_type, bytes(body[offset + 8:offset + 8 + length])))

    def chunk_records(self, records: bytes) -> None:
        """Every record of one decompressed chunk; a chunk of one fixed-layout channel in one numpy view."""
        if len(records) >= MESSAGE_RECORD_HEADER_BYTES:
            opcode, length = _RECORD_HEAD.unpack_from(records, 0)
            (channel_id,) = struct.unpack_from("<H", records, 9)
            channel = self.channels.get(channel_id)
            if opcode == _OPCODE_MESSAGE and channel is not None and channel.fields is not None:
                dtype = message_record_dtype(len(channel.fields))
                if length + 9 == dtype.itemsize and len(records) % dtype.itemsize == 0:
                    view = np.frombuffer(records, dtype=dtype)
                    if self._is_fixed_block(view, channel_id, dtype):
                        columns = np.empty((len(channel.fields), view.size))
                        for number in range(1, len(channel.fields) + 1):
                            columns[number - 1] = view[f"v{number}"]
                        channel.blocks.append((view["log_time"].astype(np.int64), columns))
                        return
        offset = 0
        while offset < len(records):
            if offset + 9 > len(records):
                raise ValueError("a record inside a chunk is cut off")
            opcode, length = _RECORD_HEAD.unpack_from(records, offset)
            end = offset + 9 + length
            if end > len(records):
                raise ValueError("a record inside a chunk runs past the chunk's end")
            self.record(opcode, memoryview(records)[offset + 9:end])
            offset = end

    def salvage_chunk(self, body) -> None:
        """The complete, well-formed message records at the start of a cut-off chunk record."""
        try:
            compression, _, _, _, at = _chunk_header(body)
        except Exception:  # noqa: BLE001 - the header itself is cut off: nothing to salvage
            return
        if compression == "zstd":
            records = _partial_zstd(body[at:])
        elif compression == "":
            records = bytes(body[at:])
        else:
            return
        offset = 0
        while offset + 9 <= len(records):
            opcode, length = _RECORD_HEAD.unpack_from(records, offset)
            end = offset + 9 + length
            if end > len(records) or opcode not in _KNOWN_OPCODES:
                break
            if opcode != _OPCODE_MESSAGE or self._well_formed(memoryview(records)[offset + 9:end]):
                self.record(opcode, memoryview(records)[offset + 9:end])
            offset = end

    def _well_formed(self, body) -> bool:
        if len(body) < _MESSAGE_HEAD.size:
            return False
        (channel_id,) = struct.unpack_from("<H", body, 0)
        channel = self.channels.get(channel_id)
        if channel is None or channel.fields is None:
            return channel is not None
        dtype = message_record_dtype(len(channel.fields))
        if len(body) + 9 != dtype.itemsize:
            return False
        padded = bytes(9) + bytes(body)
        view = np.frombuffer(padded, dtype=dtype)
        return all(view[f"tag{n}"][0] == expected_tag(n) for n in range(1, len(channel.fields) + 1))

    @staticmethod
    def _is_fixed_block(view, channel_id: int, dtype) -> bool:
        if not (np.all(view["opcode"] == _OPCODE_MESSAGE) and np.all(view["length"] == dtype.itemsize - 9)
                and np.all(view["channel_id"] == channel_id)):
            return False
        field_count = (len(dtype.names) - 6) // 2
        return all(np.all(view[f"tag{n}"] == expected_tag(n)) for n in range(1, field_count + 1))


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise InputError("this file has lz4-compressed chunks; install the lz4 package to read it") from None
        return lz4.frame.decompress(data)
    raise InputError(f"unknown chunk compression {compression!r}; accepted: zstd, lz4, none")


SCAN_MODES = ("strict", "report", "salvage")
_KNOWN_OPCODES = set(range(0x01, 0x11))
_RESYNC_OPCODES = (_OPCODE_CHUNK, _OPCODE_METADATA, _OPCODE_ATTACHMENT, _OPCODE_SCHEMA, _OPCODE_CHANNEL)


def _open(path: Path):
    try:
        with open(path, "rb") as stream:
            size = stream.seek(0, 2)
            data = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not an MCAP file") from None
    except PermissionError:
        raise InputError(f"{path}: not readable (permission denied)") from None
    return data


def _chunk_header(body):
    """``(compression, uncompressed_size, crc, compressed_size, data offset)`` of a chunk record's body."""
    _, _, uncompressed_size, crc = struct.unpack_from("<QQQI", body, 0)
    compression, at = _read_string(body, 28)
    (compressed_size,) = struct.unpack_from("<Q", body, at)
    return compression, uncompressed_size, crc, compressed_size, at + 8


def _chunk_parts(body):
    """``(compression, uncompressed_size, crc, compressed bytes)`` of a chunk record's body."""
    compression, uncompressed_size, crc, compressed_size, at = _chunk_header(body)
    compressed = body[at:at + compressed_size]
    if len(compressed) != compressed_size:
        raise ValueError("its data runs past the record")
    return compression, uncompressed_size, crc, compressed


def _partial_zstd(compressed) -> bytes:
    """Whatever a cut-off zstd stream decodes to before it ends or breaks."""
    import zstandard

    decompressor = zstandard.ZstdDecompressor().decompressobj()
    output = []
    step = 1 << 16
    for start in range(0, len(compressed), step):
        try:
            output.append(decompressor.decompress(bytes(compressed[start:start + step])))
        except zstandard.ZstdError:
            break
    return b"".join(output)


def _resync(data, offset: int) -> int:
    """The next offset after ``offset`` where a record that parses begins, or the file's end."""
    candidates = [data.find(bytes([opcode]), offset + 1) for opcode in _RESYNC_OPCODES]
    while True:
        candidates = [c for c in candidates if c != -1]
        if not candidates:
            return len(data)
        at = min(candidates)
        if at + 9 <= len(data):
            opcode, length = _RECORD_HEAD.unpack_from(data, at)
            if at + 9 + length <= len(data) and _parses(opcode, memoryview(data)[at + 9:at + 9 + length]):
                return at
        candidates = [data.find(bytes([data[c]]), c + 1) if c == at else c for c in candidates]


def _parses(opcode: int, body) -> bool:
    try:
        if opcode == _OPCODE_CHUNK:
            compression, size, crc, compressed = _chunk_parts(body)
            return crc != 0 and zlib.crc32(_decompress(compression, compressed, size)) == crc
        if opcode == _OPCODE_SCHEMA:
            _schema(body)
        elif opcode == _OPCODE_CHANNEL:
            _channel(body)
        elif opcode == _OPCODE_METADATA:
            _, at = _read_string(body, 0)
            _, at = _read_map(body, at)
            return at == len(body)
        elif opcode == _OPCODE_ATTACHMENT:
            _, at = _read_string(body, 16)
            _, at = _read_string(body, at)
        return True
    except Exception:  # noqa: BLE001 - anything that does not parse is not a record start
        return False


def scan(path, *, mode: str = "strict") -> FileScan:
    """Walk every record of the MCAP file at ``path``.

    ``mode``: ``"strict"`` raises :class:`InputError` at the first damage; ``"report"`` stops there
    and says where in ``problems`` (``workbench info``); ``"salvage"`` goes on (``workbench
    recover``): it keeps the complete messages of a cut-off chunk, drops a chunk whose CRC fails, and
    resumes at the next record that parses.
    """
    if mode not in SCAN_MODES:
        raise ValueError(f"mode must be one of {SCAN_MODES}, got {mode!r}")
    path = Path(path)
    data = _open(path)
    if bytes(data[:8]) != MAGIC:
        if mode != "salvage" or len(data) < 8:
            raise InputError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
    decoder = _Decoder()
    problems = []
    chunk_count = 0
    complete = False
    offset = 8
    while offset < len(data):
        damaged = None
        opcode, length = _RECORD_HEAD.unpack_from(data, offset) if offset + 9 <= len(data) else (None, 0)
        end = offset + 9 + length
        if opcode is None:
            damaged = f"truncated: the file ends inside a record header at byte {offset}"
        elif opcode not in _KNOWN_OPCODES:
            damaged = f"corrupt: unknown record opcode 0x{opcode:02x} at byte {offset}"
        elif end > len(data):
            damaged = (f"truncated: a record (opcode 0x{opcode:02x}) at byte {offset} needs {length} bytes, "
                       f"the file ends {len(data) - offset - 9} bytes after its header")
            if mode == "salvage" and opcode == _OPCODE_CHUNK:
                decoder.salvage_chunk(memoryview(data)[offset + 9:])
        else:
            body = memoryview(data)[offset + 9:end]
            try:
                if opcode == _OPCODE_CHUNK:
                    compression, size, crc, compressed = _chunk_parts(body)
                    records = _decompress(compression, compressed, size)
                    if crc != 0 and zlib.crc32(records) != crc:
                        raise ValueError("its CRC does not match")
                    decoder.chunk_records(records)
                    chunk_count += 1
                elif opcode == _OPCODE_FOOTER:
                    complete = bytes(data[end:end + 8]) == MAGIC and end + 8 == len(data)
                    if not complete:
                        problems.append("the footer is not followed by the closing magic bytes")
                    break
                else:
                    decoder.record(opcode, body)
            except InputError:
                raise
            except Exception as error:  # noqa: BLE001 - any failure to parse is damage at this offset
                damaged = f"corrupt: record (opcode 0x{opcode:02x}) at byte {offset}: {error}"
        if damaged is None:
            offset = end
            continue
        problems.append(damaged)
        if mode != "salvage":
            break
        offset = _resync(data, offset)
    else:
        if not complete:
            problems.append("truncated: the file ends without a footer")
    if mode == "strict" and problems:
        raise InputError(f"{path}: {problems[0]}; `workbench recover` salvages the complete messages")
    return FileScan(decoder.channels, decoder.metadata, decoder.attachments, problems, chunk_count, complete)


def _message_class(schema_name: str, schema_data: bytes):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for proto in files.file:
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


_NUMERIC_FIELD_TYPES = {1, 2, 3, 4, 5, 6, 7, 8, 13, 15, 16, 17, 18}  # floats, ints, bool (not strings/bytes/messages)


def channel_arrays(channel: ChannelMessages):
    """``(t_ns (N,) int64, quantities, columns (k, N) float64)`` of a channel, in log-time order."""
    times = [t for t, _ in channel.blocks]
    values = [v for _, v in channel.blocks]
    quantities = channel.fields
    if channel.raw and channel.message_encoding == "json":
        quantities, decoded = _json_columns(channel)
        times.append(np.array([t for t, _ in channel.raw], dtype=np.int64))
        values.append(decoded)
    elif channel.raw:
        message_class = _message_class(channel.schema_name, channel.schema_data)
        if quantities is None:
            quantities = tuple(f.name for f in message_class.DESCRIPTOR.fields
                               if f.type in _NUMERIC_FIELD_TYPES and not _is_repeated(f))
        decoded = np.empty((len(quantities), len(channel.raw)))
        for row, (_, payload) in enumerate(channel.raw):
            message = message_class.FromString(payload)
            decoded[:, row] = [float(getattr(message, name)) for name in quantities]
        times.append(np.array([t for t, _ in channel.raw], dtype=np.int64))
        values.append(decoded)
    if quantities is None:
        quantities = ()
    if not times:
        return np.empty(0, dtype=np.int64), quantities, np.empty((len(quantities), 0))
    t_ns = np.concatenate(times)
    columns = np.concatenate(values, axis=1)
    if np.any(np.diff(t_ns) < 0):
        order = np.argsort(t_ns, kind="stable")
        t_ns, columns = t_ns[order], columns[:, order]
    return t_ns, quantities, columns


def _json_columns(channel: ChannelMessages) -> tuple:
    """``(quantities, columns (k, N) float64)`` of a JSON-encoded channel: the numbers (and booleans) of every
    message, nested objects' keys joined by ``/`` (``{"x": {"pos": 0.1}}`` is ``x/pos``); only the keys of the
    first message that every message holds as a number are quantities (text, arrays and keys some messages lack
    are not). The messages are parsed as one JSON array (one call, not one per message)."""
    payloads = [payload for _, payload in channel.raw]
    try:
        messages = json.loads(b"[" + b",".join(payloads) + b"]")
    except ValueError:
        messages = None
    if messages is None or len(messages) != len(payloads):  # find the message at fault
        for index, payload in enumerate(payloads):
            try:
                json.loads(payload)
            except ValueError as error:
                raise InputError(f"topic {channel.topic}: message {index} is not valid JSON ({error})") from None
        raise InputError(f"topic {channel.topic}: a message holds more than one JSON value")
    for index, message in enumerate(messages):
        if not isinstance(message, dict):
            raise InputError(f"topic {channel.topic}: message {index} is a JSON {type(message).__name__}; "
                             "a JSON object of named numbers is needed")
    quantities, columns = [], []
    for path in _number_paths(messages[0]):
        try:
            column = np.array(_at(messages, path), dtype=float)
        except (KeyError, TypeError, ValueError):  # missing in a message, or not a number there
            continue
        if column.ndim == 1:
            quantities.append("/".join(path))
            columns.append(column)
    return tuple(quantities), np.array(columns, dtype=float).reshape(len(quantities), len(messages))


def _number_paths(message: dict, prefix: tuple = ()) -> list:
    """The key paths (tuples) of a JSON object's numbers and booleans, nested objects walked."""
    paths = []
    for key, value in message.items():
        if isinstance(value, dict):
            paths += _number_paths(value, prefix + (key,))
        elif isinstance(value, (int, float)):  # bool is an int
            paths.append(prefix + (key,))
    return paths


def _at(messages: list, path: tuple) -> list:
    """The value at the key ``path`` of each message (KeyError where one lacks it, TypeError for text)."""
    values = []
    for message in messages:
        for key in path:
            message = message[key]
        values.append(message)
    if any(isinstance(value, str) for value in values):
        raise TypeError(f"text at {'/'.join(path)}")
    return values


def channel_signals(channel: ChannelMessages):
    """``(t_ns (N,), signal names, columns (k, N), {signal: unit})`` of a channel: its fields named
    ``axis/quantity`` after the topic's first part (a leading ``/`` left out; a JSON key that already reads
    ``axis/quantity`` is kept), units from the channel metadata (``""`` if none)."""
    t_ns, quantities, columns = channel_arrays(channel)
    axis = channel.topic.lstrip("/").split("/", 1)[0]
    try:
        units = json.loads(channel.metadata.get("units", "{}"))
    except ValueError:
        units = {}
    names = [quantity if "/" in quantity else f"{axis}/{quantity}" for quantity in quantities]
    return t_ns, names, columns, {name: str(units.get(q, "")) for name, q in zip(names, quantities)}


def _is_repeated(field_descriptor) -> bool:
    return getattr(field_descriptor, "is_repeated", None) or field_descriptor.label == 3


def decode_events(channel: ChannelMessages) -> list:
    """The :class:`Event` list of an ``events`` channel, in time order."""
    message_class = _message_class(channel.schema_name, channel.schema_data)
    events = [Event(t_ns=int(t), axis=m.axis, kind=m.kind, detail=m.detail)
              for t, m in ((t, message_class.FromString(p)) for t, p in channel.raw)]
    return sorted(events, key=lambda event: event.t_ns)


def _decode_metadata(records: dict) -> dict:
    def value(text: str):
        try:
            return json.loads(text)
        except ValueError:
            return text

    metadata = {key: value(text) for key, text in records.get(RUN_METADATA, {}).items()}
    for name, record in records.items():
        if name != RUN_METADATA:
            metadata[name] = {key: value(text) for key, text in record.items()}
    return metadata


def recording_from_scan(found: FileScan) -> Recording:
    """The :class:`Recording` of a scanned file: topics become channels, ``events`` the events."""
    channels, events, skipped = {}, [], []
    for channel in found.channels.values():
        if channel.schema_name == EVENT_SCHEMA_NAME:
            events.extend(decode_events(channel))
            continue
        if channel.message_encoding != "json" and (channel.message_encoding != "protobuf" or not channel.schema_data):
            skipped.append(f"{channel.topic} ({channel.message_encoding or 'no'} encoding)")
            continue
        t_ns, names, columns, units = channel_signals(channel)
        channels[channel.topic] = Channel(channel.topic, t_ns, dict(zip(names, columns)), units)
    metadata = _decode_metadata(found.metadata)
    if skipped:
        metadata["skipped_topics"] = skipped
    return Recording(channels=channels, events=tuple(sorted(events, key=lambda e: e.t_ns)), metadata=metadata)


def read_recording(path) -> Recording:
    """The recording in the MCAP file at ``path``; a damaged file raises :class:`InputError`."""
    return recording_from_scan(scan(path))


def read_dataframes(path) -> dict:
    """One pandas DataFrame per channel (columns ``t_ns``, ``t_s``, then ``axis/quantity``), and
    ``events`` (``t_ns``, ``t_s``, ``axis``, ``kind``, ``detail``)."""
    import pandas as pd

    recording = read_recording(path)
    frames = {}
    for name, channel in recording.channels.items():
        columns = {"t_ns": channel.t_ns, "t_s": channel.t_s}
        columns.update(channel.signals)
        frames[name] = pd.DataFrame(columns, copy=False)
    t_ns = np.array([event.t_ns for event in recording.events], dtype=np.int64)
    frames["events"] = pd.DataFrame({"t_ns": t_ns, "t_s": t_ns / 1e9,
                                     "axis": [e.axis for e in recording.events],
                                     "kind": [e.kind for e in recording.events],
                                     "detail": [e.detail for e in recording.events]})
    return frames
