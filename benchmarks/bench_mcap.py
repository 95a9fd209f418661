"""MCAP speed and size: our block writer and reader against the mcap library's per-message path.

Run: ``python benchmarks/bench_mcap.py [--samples N]``. Prints one table: writing and reading rates
(a sample is one message of 12 float64 fields, a 10 kHz current-loop channel) with the baseline
measured in the same run beside them, and the file size of a simulated run against zstd-compressing
its raw arrays.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from loggers.mcap_reader import read_dataframes
from loggers.mcap_writer import write_recording
from loggers.message_layout import loop_schema
from workbench.recording import Channel, Recording

FIELDS = 12
BASELINE_SAMPLES = 100_000


def synthetic_recording(samples: int) -> Recording:
    """One 10 kHz channel of ``samples`` messages with FIELDS smooth, noisy float64 signals."""
    generator = np.random.default_rng(0)
    t_ns = np.arange(samples, dtype=np.int64) * 100_000
    phase = np.arange(samples) * 2e-4
    signals = {f"x/s{k}": np.sin(phase * (k + 1)) + 1e-3 * generator.standard_normal(samples) for k in range(FIELDS)}
    return Recording({"x/current_loop": Channel("x/current_loop", t_ns, signals, dict.fromkeys(signals, "A"))})


def _fastest(function, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def baseline_write(recording: Recording, path: Path) -> None:
    """The plain path: one protobuf message built and serialized, then ``Writer.add_message``, per sample."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.writer import Writer

    channel = recording.channel("x/current_loop")
    schema = loop_schema(channel.name, list(channel.signals))
    pool = descriptor_pool.DescriptorPool()
    for proto in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(proto)
    message_class = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    values = np.column_stack(list(channel.signals.values())).tolist()
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema_id = writer.register_schema(schema.name, "protobuf", schema.data)
        channel_id = writer.register_channel(channel.name, "protobuf", schema_id)
        for t_ns, row in zip(channel.t_ns.tolist(), values):
            message = message_class(**dict(zip(schema.fields, row)))
            writer.add_message(channel_id, log_time=t_ns, publish_time=t_ns, data=message.SerializeToString())
        writer.finish()


def baseline_read(path: Path) -> None:
    """The plain path: ``mcap`` reader with the protobuf decoder, one message at a time, into a DataFrame."""
    import pandas as pd
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    rows, times = [], []
    with open(path, "rb") as stream:
        for _, _, message, proto in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            times.append(message.log_time)
            rows.append([getattr(proto, f"s{k}") for k in range(FIELDS)])
    pd.DataFrame(rows, columns=[f"x/s{k}" for k in range(FIELDS)]).assign(t_ns=np.array(times, dtype=np.int64))


def raw_zstd_bytes(recording: Recording) -> int:
    """Bytes of zstd (level 3, its default) over every channel's raw arrays (time and signals)."""
    import zstandard

    raw = b"".join(c.t_ns.tobytes() + b"".join(np.ascontiguousarray(v).tobytes() for v in c.signals.values())
                   for c in recording.channels.values())
    return len(zstandard.ZstdCompressor(level=3).compress(raw))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1_000_000, help="messages written and read (default 1e6)")
    arguments = parser.parse_args()
    from workbench.simulation import SimulationSettings, simulate

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        big = synthetic_recording(arguments.samples)
        small = synthetic_recording(BASELINE_SAMPLES)
        ours_path, baseline_path = folder / "ours.mcap", folder / "baseline.mcap"
        ours_write = _fastest(lambda: write_recording(big, ours_path), 3)
        baseline_write_s = _fastest(lambda: baseline_write(small, baseline_path), 1)
        ours_read = _fastest(lambda: read_dataframes(ours_path), 3)
        baseline_read_s = _fastest(lambda: baseline_read(baseline_path), 1)
        run = simulate(SimulationSettings(experiment="square", controller="adaptive"))
        run_path = folder / "square.mcap"
        write_recording(run, run_path)
        run_bytes = os.path.getsize(run_path)
        raw_bytes = raw_zstd_bytes(run)
        synthetic_ratio = os.path.getsize(ours_path) / raw_zstd_bytes(big)

    write_rate, base_write_rate = arguments.samples / ours_write, BASELINE_SAMPLES / baseline_write_s
    read_rate, base_read_rate = arguments.samples / ours_read, BASELINE_SAMPLES / baseline_read_s
    rows = [
        ("write, samples/s (12 float64 fields)", f"{write_rate:,.0f}", f"{base_write_rate:,.0f}",
         f"{write_rate / base_write_rate:.1f}x", ">= 1,000,000/s and >= 10x"),
        ("read into DataFrames, samples/s", f"{read_rate:,.0f}", f"{base_read_rate:,.0f}",
         f"{read_rate / base_read_rate:.1f}x", ">= 2,000,000/s"),
        ("file size, simulated square run (9 s)", f"{run_bytes / 1e6:.2f} MB", f"{raw_bytes / 1e6:.2f} MB (zstd raw)",
         f"{run_bytes / raw_bytes:.2f}x", "<= 1.3x"),
        ("file size, synthetic channel", "", "", f"{synthetic_ratio:.2f}x", "<= 1.3x"),
    ]
    print(f"{arguments.samples:,} samples ours, {BASELINE_SAMPLES:,} baseline (mcap Writer.add_message / "
          "reader with protobuf decoder, per message); fastest of 3 (ours) and 1 (baseline)")
    header = ("measure", "ours", "baseline", "ratio", "goal")
    widths = [max(len(str(row[i])) for row in rows + [header]) for i in range(5)]
    for row in [header, tuple("-" * w for w in widths)] + rows:
        print("  ".join(str(cell).ljust(width) for cell, width in zip(row, widths)))


if __name__ == "__main__":
    main()
