"""A process that streams a known signal into an MCAP file until it is killed (for the crash test).

Usage: streaming_writer.py OUT.mcap PROGRESS.txt SECONDS. After each block it appends the last log
time handed to the writer to PROGRESS.txt, so the test knows what the writer had been given.
"""
import sys
import time

import numpy as np

from loggers.mcap_writer import McapWriter

FIELDS = 12
RATES_HZ = {"x/current_loop": 10_000, "y/current_loop": 10_000, "x/position_loop": 1_000}
BLOCK_NS = 5_000_000


def expected_values(topic_index: int, sequence: np.ndarray) -> np.ndarray:
    """The values of messages ``sequence`` (N,) on topic number ``topic_index``: (N, FIELDS)."""
    columns = np.arange(FIELDS)
    return np.sin(0.001 * sequence[:, None] * (columns + 1) + topic_index) * 10.0 ** (columns - 4)


def main() -> None:
    path, progress_path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    writer = McapWriter(path)
    channels = []
    for topic, rate in RATES_HZ.items():
        axis = topic.split("/")[0]
        signals = [f"{axis}/s{k}" for k in range(FIELDS)]
        channels.append((writer.add_channel(topic, signals, dict.fromkeys(signals, "1")), 1_000_000_000 // rate))
    with open(progress_path, "w") as progress:
        for block in range(int(seconds * 1e9) // BLOCK_NS):
            for index, (channel, period_ns) in enumerate(channels):
                per_block = BLOCK_NS // period_ns
                sequence = np.arange(block * per_block, (block + 1) * per_block)
                writer.write_block(channel, sequence * period_ns, expected_values(index, sequence))
            progress.write(f"{(block + 1) * BLOCK_NS - 100_000}\n")
            progress.flush()
            time.sleep(0.001)
    writer.close()


if __name__ == "__main__":
    main()
