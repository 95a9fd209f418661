"""``workbench info``, ``workbench export`` and ``workbench recover``: commands on recorded MCAP files."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from workbench.errors import InputError

__all__ = ["register", "describe", "export_tables", "EXPORT_FORMATS"]

EXPORT_FORMATS = ("csv", "parquet")
#: an interval longer than this many median periods is a gap in a channel's time base
GAP_FACTOR = 1.5


def register(commands) -> None:
    """Add ``info``, ``export`` and ``recover`` to the ``commands`` sub-parsers."""
    info = commands.add_parser("info", help="channels, counts, rates, duration and gaps of an MCAP file",
                               description="List the channels of an MCAP file with their message counts, rates, "
                                           "durations and gaps, and say plainly whether the file is complete.")
    info.add_argument("file", type=Path, metavar="FILE", help="an MCAP file")
    info.add_argument("--json", action="store_true", help="print the description as JSON")
    info.set_defaults(run=_run_info)

    export = commands.add_parser("export", help="write one flat table per channel (CSV or Parquet)",
                                 description="Write one table per channel of a recording, with columns t_ns, t_s "
                                             "and one per signal (axis/quantity), plus events.")
    export.add_argument("file", type=Path, metavar="RUN.mcap", help="a recording")
    export.add_argument("--format", choices=EXPORT_FORMATS, default="csv", help="table format (default csv)")
    export.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                        help="folder for the tables (created if missing; its parent must exist)")
    export.set_defaults(run=_run_export)

    recover = commands.add_parser("recover", help="salvage the complete messages of a truncated or damaged MCAP file",
                                  description="Write every complete, trustworthy message of a truncated or partly "
                                              "corrupt MCAP file (for example a capture's .part file) to a new file.")
    recover.add_argument("file", type=Path, metavar="BROKEN.mcap", help="the damaged file")
    recover.add_argument("-o", "--output", type=Path, required=True, metavar="FIXED.mcap", help="the new file")
    recover.set_defaults(run=_run_recover)


# info ----------------------------------------------------------------------------------------------
def describe(path) -> dict:
    """Channels (topic, messages, rate_hz, start_s, duration_s, gaps), events and damage of a file."""
    from loggers.mcap_reader import channel_arrays, decode_events, scan
    from loggers.message_layout import EVENT_SCHEMA_NAME

    found = scan(path, mode="report")
    channels = []
    gap_events = 0
    for channel in found.channels.values():
        if channel.schema_name == EVENT_SCHEMA_NAME:
            gap_events = sum(1 for event in decode_events(channel) if event.kind == "gap")
        t_ns = channel_arrays(channel)[0] if channel.fields is not None else \
            np.sort(np.array([t for t, _ in channel.raw], dtype=np.int64))
        entry = {"topic": channel.topic, "messages": int(t_ns.size), "rate_hz": None, "start_s": None,
                 "duration_s": None, "gaps": 0}
        if t_ns.size:
            entry["start_s"] = t_ns[0] / 1e9
            entry["duration_s"] = (int(t_ns[-1]) - int(t_ns[0])) / 1e9
        if t_ns.size > 2 and channel.schema_name != EVENT_SCHEMA_NAME:
            steps = np.diff(t_ns)
            period = float(np.median(steps))
            if period > 0:
                entry["rate_hz"] = 1e9 / period
                entry["gaps"] = int(np.count_nonzero(steps > GAP_FACTOR * period))
        channels.append(entry)
    return {"file": str(path), "complete": found.complete and not found.problems, "problems": found.problems,
            "chunks": found.chunk_count, "channels": channels, "gap_events": gap_events,
            "metadata": sorted(found.metadata), "attachments": [name for name, _, _ in found.attachments]}


def _run_info(arguments) -> int:
    description = describe(arguments.file)
    if arguments.json:
        print(json.dumps(description, indent=2))
        return 0
    print(f"{description['file']}: "
          + ("complete" if description["complete"] else "DAMAGED: " + "; ".join(description["problems"])
             + " (everything before the damage is listed; `workbench recover` salvages more)"))
    print(f"{'topic':24} {'messages':>10} {'rate Hz':>10} {'start s':>9} {'duration s':>11} {'gaps':>6}")
    for channel in description["channels"]:
        rate = "-" if channel["rate_hz"] is None else f"{channel['rate_hz']:.1f}"
        start = "-" if channel["start_s"] is None else f"{channel['start_s']:.4f}"
        duration = "-" if channel["duration_s"] is None else f"{channel['duration_s']:.4f}"
        print(f"{channel['topic']:24} {channel['messages']:>10} {rate:>10} {start:>9} {duration:>11} {channel['gaps']:>6}")
    print(f"gap events: {description['gap_events']}; chunks: {description['chunks']}; "
          f"metadata: {', '.join(description['metadata']) or '-'}; attachments: {', '.join(description['attachments']) or '-'}")
    return 0


# export --------------------------------------------------------------------------------------------
def table_name(topic: str) -> str:
    """The file stem of a channel's table: ``x/position_loop`` -> ``x_position_loop``."""
    return topic.replace("/", "_")


def export_tables(path, folder, *, table_format: str = "csv") -> list:
    """Write one table per channel of the recording at ``path`` into ``folder``; returns the files."""
    from loggers.mcap_reader import read_dataframes

    if table_format not in EXPORT_FORMATS:
        raise InputError(f"--format must be one of {', '.join(EXPORT_FORMATS)}, got {table_format!r}")
    folder = Path(folder)
    if not folder.resolve().parent.is_dir():
        raise InputError(f"--output: folder {str(folder.resolve().parent)!r} does not exist")
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--output: {str(folder)!r} is a file, not a folder")
    frames = read_dataframes(path)  # everything is read before anything is written
    folder.mkdir(exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=folder, prefix=".export-"))
    written = []
    try:
        for topic, frame in frames.items():
            name = f"{table_name(topic)}.{table_format}"
            if table_format == "csv":
                frame.to_csv(staging / name, index=False)
            else:
                frame.to_parquet(staging / name, index=False)
            written.append(name)
        for name in written:
            os.replace(staging / name, folder / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return [folder / name for name in written]


def _run_export(arguments) -> int:
    files = export_tables(arguments.file, arguments.output, table_format=arguments.format)
    print(f"wrote {len(files)} tables to {arguments.output}/: {', '.join(f.name for f in files)}")
    return 0


# recover -------------------------------------------------------------------------------------------
def _run_recover(arguments) -> int:
    from loggers.recovery import recover

    if arguments.output.resolve() == arguments.file.resolve():
        raise InputError("--output must be a new file, not the damaged one")
    report = recover(arguments.file, arguments.output)
    state = "no damage found" if not report.problems else "; ".join(report.problems)
    print(f"{arguments.file}: {state}")
    per_topic = ", ".join(f"{topic} {count}" for topic, count in report.messages.items()) or "no topic"
    print(f"kept {report.message_count} messages in {arguments.output}: {per_topic}")
    return 0
