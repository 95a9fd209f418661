"""Salvage a truncated or partly corrupt MCAP file into a complete one.

The damaged file is walked in salvage mode (:func:`loggers.mcap_reader.scan`): every chunk whose CRC
holds is kept whole, the complete messages at the start of a cut-off chunk are kept (a cut does not
change the bytes before it), a chunk that fails its CRC is dropped (its bytes cannot be trusted), and
after damage the walk resumes at the next record that parses. What was found is written to a new file
with its schemas, channels, metadata and attachments, plus a ``recovery`` metadata record that lists
the damage.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loggers.mcap_reader import channel_signals, scan
from workbench.errors import InputError
from loggers.mcap_writer import DEFAULT_FLUSH_INTERVAL_NS, SOFTWARE_METADATA, McapWriter, write_in_time_order

__all__ = ["recover", "RecoveryReport"]


@dataclass(frozen=True)
class RecoveryReport:
    """What a recovery kept: messages per topic, and the damage found (one line each)."""

    messages: dict
    problems: tuple

    @property
    def message_count(self) -> int:
        return sum(self.messages.values())


def recover(source, target, *, flush_interval_ns: int = DEFAULT_FLUSH_INTERVAL_NS) -> RecoveryReport:
    """Write every complete message of the MCAP file ``source`` that can be trusted to ``target``."""
    found = scan(source, mode="salvage")
    if not (found.channels or found.metadata or found.attachments):
        raise InputError(f"{source}: no MCAP record found in it, nothing to salvage (is it an MCAP file?)")
    messages = {}
    with McapWriter(target, flush_interval_ns=flush_interval_ns) as writer:
        for name, record in found.metadata.items():
            if name != SOFTWARE_METADATA:
                writer.add_metadata(name, record, encode=False)
        writer.add_metadata("recovery", {"source": Path(source).name, "problems": found.problems})
        for name, media_type, data in found.attachments:
            writer.add_attachment(name, media_type, data)
        streams = []
        for channel in found.channels.values():
            if channel.fields is not None:
                t_ns, signals, columns, units = channel_signals(channel)
                extra = {key: value for key, value in channel.metadata.items() if key != "units"}
                channel_id = writer.add_channel(channel.topic, signals, units, metadata=extra)
                streams.append(("block", channel_id, t_ns, list(columns)))
            else:
                channel_id = writer.add_raw_channel(
                    channel.topic, message_encoding=channel.message_encoding, schema_name=channel.schema_name,
                    schema_encoding="protobuf" if channel.schema_data else "", schema_data=channel.schema_data,
                    metadata=channel.metadata)
                raw = sorted(channel.raw, key=lambda item: item[0])
                streams.append(("raw", channel_id, np.array([t for t, _ in raw], dtype=np.int64), [p for _, p in raw]))
            messages[channel.topic] = streams[-1][2].size
        write_in_time_order(writer, streams)
    return RecoveryReport(messages=messages, problems=tuple(found.problems))

