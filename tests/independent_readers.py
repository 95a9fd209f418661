"""Checks of a file by readers this project did not write: ``rerun mcap check`` and ``mcap`` with
``mcap-protobuf-support``, which decodes every message with the schemas stored in the file."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent))


def rerun_check(path: Path, *, has_messages: bool = True) -> str:
    """Run ``rerun mcap check``; fail on a non-zero exit, a topic that is not ``ok``, or (with
    ``has_messages``) no topic listed; returns its output."""
    assert RERUN is not None, "the rerun command comes with rerun-sdk, a dependency"
    result = subprocess.run([RERUN, "mcap", "check", str(path)], capture_output=True, text=True, timeout=300,
                            env={**os.environ, "RERUN_ANALYTICS": "0"})
    assert result.returncode == 0, result.stdout + result.stderr
    rows = [line.split() for line in result.stdout.splitlines() if line.strip().split()[:1] in (["ok"], ["error"], ["warn"])]
    assert (rows or not has_messages) and all(row[0] == "ok" for row in rows), result.stdout
    return result.stdout


def assert_decoded_by_mcap_protobuf(path: Path, recording) -> None:
    """Every message decodes with the file's own schemas and equals ``recording`` (our reader's view)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    decoded = {name: [] for name in recording.channels}
    times = {name: [] for name in recording.channels}
    events = 0
    with open(path, "rb") as stream:
        for _, channel, message, proto in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "events":
                events += 1
                continue
            decoded[channel.topic].append(proto)
            times[channel.topic].append(message.log_time)
    assert events == len(recording.events)
    for name, channel in recording.channels.items():
        order = np.argsort(np.array(times[name], dtype=np.int64), kind="stable")
        assert np.array_equal(np.array(times[name], dtype=np.int64)[order], channel.t_ns), name
        for key, values in channel.signals.items():
            quantity = key.split("/", 1)[1]
            got = np.array([getattr(decoded[name][i], quantity) for i in order])
            assert np.array_equal(got.view(np.uint64), np.asarray(values).view(np.uint64)), key
