"""Crash safety: a killed writer loses at most the flush interval; recover beats rerun's --recover."""
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from loggers.mcap_reader import read_recording, scan
from loggers.mcap_writer import DEFAULT_FLUSH_INTERVAL_NS, write_recording
from loggers.recovery import recover
from workbench.errors import InputError
from workbench.simulation import SimulationSettings, simulate

PROGRAM = Path(__file__).parent / "programs" / "streaming_writer.py"
sys.path.insert(0, str(PROGRAM.parent))
from independent_readers import rerun_check  # noqa: E402
from streaming_writer import RATES_HZ, expected_values  # noqa: E402

RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent))
RERUN_ENV = {**os.environ, "RERUN_ANALYTICS": "0"}
KILLS = 10


def _kill_while_writing(tmp_path: Path, delay_s: float):
    target = tmp_path / "stream.mcap"
    progress = tmp_path / "progress.txt"
    process = subprocess.Popen([sys.executable, str(PROGRAM), str(target), str(progress), "30"],
                               env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
    deadline = time.monotonic() + 60
    while not (progress.exists() and progress.stat().st_size) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(delay_s)
    process.send_signal(signal.SIGKILL)
    process.wait()
    lines = progress.read_text().split()
    return Path(f"{target}.part"), int(lines[-1]) if lines else -1


def test_a_killed_writer_loses_at_most_the_flush_interval(tmp_path):
    generator = random.Random(20261214)
    for kill in range(KILLS):
        folder = tmp_path / f"kill{kill}"
        folder.mkdir()
        part, handed_ns = _kill_while_writing(folder, generator.uniform(0.05, 2.5))
        assert part.exists() and handed_ns > 0
        fixed = folder / "fixed.mcap"
        report = recover(part, fixed)
        assert report.problems, "a killed writer leaves no footer"
        recovered = read_recording(fixed)
        for index, (topic, rate) in enumerate(RATES_HZ.items()):
            period_ns = 1_000_000_000 // rate
            channel = recovered.channel(topic)
            sequence = np.arange(channel.t_ns.size)
            # every message kept is exactly what was sent, in order, with nothing missing before it
            assert np.array_equal(channel.t_ns, sequence * period_ns)
            expected = expected_values(index, sequence)
            for k, key in enumerate(channel.signals):
                assert np.array_equal(channel.signals[key], expected[:, k])
            # ... and every message older than the flush interval is there
            must_have = (handed_ns - DEFAULT_FLUSH_INTERVAL_NS) // period_ns + 1
            assert channel.t_ns.size >= must_have, (kill, topic, channel.t_ns.size, must_have)
        rerun_check(fixed, has_messages=report.message_count > 0)


def _rerun_recovered_messages(path: Path) -> int:
    result = subprocess.run([RERUN, "mcap", "info", "--recover", str(path)], capture_output=True, text=True,
                            env=RERUN_ENV, timeout=300)
    match = re.search(r"^\s*Messages\s+(\d+)", result.stdout, flags=re.MULTILINE)
    return int(match.group(1)) if match else 0


@pytest.fixture(scope="module")
def recording():
    return simulate(SimulationSettings(experiment="square", controller="pid", duration_s=2.0))


def _library_file(recording, path: Path) -> int:
    """The recording written message by message with the mcap library (message indexes and all)."""
    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("raw", "", b"")
        count = 0
        for name, channel in recording.channels.items():
            channel_id = writer.register_channel(name, "raw", schema)
            values = np.column_stack(list(channel.signals.values()))
            for t_ns, row in zip(channel.t_ns.tolist(), values):
                writer.add_message(channel_id, log_time=t_ns, publish_time=t_ns, data=row.tobytes())
                count += 1
        writer.finish()
    return count


@pytest.mark.skipif(RERUN is None, reason="the rerun CLI comes with rerun-sdk")
@pytest.mark.parametrize("writer", ["ours", "mcap library"])
def test_recover_keeps_more_than_rerun_recover(recording, tmp_path, writer):
    whole = tmp_path / "whole.mcap"
    if writer == "ours":
        write_recording(recording, whole)
        total = sum(c.t_ns.size for c in recording.channels.values()) + len(recording.events)
    else:
        total = _library_file(recording, whole)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    kept = []
    for fraction in np.linspace(0.2, 0.9, 8):
        cut.write_bytes(data[:int(len(data) * fraction)])
        kept.append((recover(cut, tmp_path / "fixed.mcap").message_count, _rerun_recovered_messages(cut)))
    print(writer, "messages kept (ours, rerun --recover) of", total, ":", kept)
    assert all(theirs <= ours < total for ours, theirs in kept), kept
    assert sum(ours > theirs for ours, theirs in kept) >= len(kept) // 2, kept


def test_flipped_bits_lose_only_the_damaged_chunk(recording, tmp_path):
    whole = tmp_path / "whole.mcap"
    write_recording(recording, whole)
    total = sum(c.t_ns.size for c in recording.channels.values()) + len(recording.events)
    data = bytearray(whole.read_bytes())
    generator = np.random.default_rng(3)
    for position in generator.integers(len(data) // 4, len(data) // 2, size=3):
        data[position] ^= 1 << int(generator.integers(0, 8))
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(InputError, match="recover"):
        read_recording(damaged)
    report = recover(damaged, tmp_path / "fixed.mcap")
    assert report.problems
    found = scan(tmp_path / "fixed.mcap")
    assert found.complete
    kept = read_recording(tmp_path / "fixed.mcap")
    # at most three chunks (one per flipped bit) are dropped: each holds at most 0.5 s of one channel
    dropped = total - report.message_count
    assert 0 < dropped <= 3 * 5000
    for name, channel in kept.channels.items():
        original = recording.channel(name)
        rows = np.searchsorted(original.t_ns, channel.t_ns)
        assert np.array_equal(original.t_ns[rows], channel.t_ns)
        for key, values in channel.signals.items():
            assert np.array_equal(values, original.signals[key][rows])
