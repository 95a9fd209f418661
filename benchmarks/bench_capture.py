"""CPU use of ``workbench capture udp`` receiving 20 000 frames/s (two axes at 10 kHz) from the target emulator.

Run: ``python benchmarks/bench_capture.py [--duration S]`` (default 30 s). Goal (hardware-capture
issue): the capture process uses under 30 % of one core. The capture and the emulator run as child
processes over loopback; each one's CPU time (user + system) is read with ``os.times()`` around the
moment it is reaped, so the figure is the whole process: interpreter start, imports, socket, decoding,
compression, writing and closing the file. A second capture that receives nothing gives the fixed cost
of starting and stopping, to separate it from the cost per second of traffic.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "datasets" / "layouts" / "lsrm_current_loop.toml"
GOAL_PERCENT = 30.0


def _children_cpu_s() -> float:
    times = os.times()
    return times.children_user + times.children_system


def _start_capture(folder: Path, name: str):
    log = folder / f"{name}.log"
    with open(log, "w") as stream:
        process = subprocess.Popen([sys.executable, "-m", "workbench.cli", "capture", "udp", "--bind", "127.0.0.1:0",
                                    "--layout", str(LAYOUT), "-o", str(folder / f"{name}.mcap")],
                                   stdout=subprocess.DEVNULL, stderr=stream, cwd=ROOT)
    while True:
        match = re.search(r"listening on 127\.0\.0\.1:(\d+)", log.read_text())
        if match:
            return process, int(match.group(1)), log
        if process.poll() is not None:
            raise SystemExit(f"capture did not start: {log.read_text()}")
        time.sleep(0.05)


def _stop_capture(process) -> float:
    """SIGINT, reap, and return the process's CPU seconds."""
    before = _children_cpu_s()
    process.send_signal(signal.SIGINT)
    if process.wait() != 0:
        raise SystemExit("capture failed")
    return _children_cpu_s() - before


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="seconds of traffic (default 30)")
    duration = parser.parse_args().duration
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        idle, _, _ = _start_capture(folder, "idle")
        idle_cpu_s = _stop_capture(idle)

        capture, port, log = _start_capture(folder, "run")
        before = _children_cpu_s()
        started = time.monotonic()
        subprocess.run([sys.executable, "-m", "workbench.cli", "emulate-target", "--to", f"127.0.0.1:{port}",
                        "--layout", str(LAYOUT), "--simulate", "--duration", str(duration),
                        "--report-json", str(folder / "sent.json")], check=True, cwd=ROOT)
        traffic_s = time.monotonic() - started
        emulator_cpu_s = _children_cpu_s() - before
        capture_cpu_s = _stop_capture(capture)

        sys.path.insert(0, str(ROOT))
        import json

        from loggers.mcap_reader import read_recording

        sent = json.loads((folder / "sent.json").read_text())
        counts = read_recording(folder / "run.mcap").metadata["capture"]
    per_second = (capture_cpu_s - idle_cpu_s) / sent["duration_s"]
    rows = [
        (f"capture, whole process over {sent['duration_s']:.0f} s (goal < {GOAL_PERCENT:.0f} %)",
         f"{100 * capture_cpu_s / sent['duration_s']:6.1f} %", f"{capture_cpu_s:6.2f} s CPU"),
        ("capture, per second of traffic (start and stop removed)", f"{100 * per_second:6.1f} %",
         f"{idle_cpu_s:6.2f} s CPU to start and stop with no traffic"),
        ("emulator, whole process (simulation included)", f"{100 * emulator_cpu_s / traffic_s:6.1f} %",
         f"{emulator_cpu_s:6.2f} s CPU in {traffic_s:.1f} s"),
    ]
    width = max(len(row[0]) for row in rows)
    print(f"{'process at ' + format(sent['frames_per_s'], 'g') + ' frames/s':{width}}  {'% of one core':>13}  absolute")
    for name, percent, absolute in rows:
        print(f"{name:{width}}  {percent:>13}  {absolute}")
    print(f"frames sent {sent['frames']}, received {counts['received']}, written {counts['written']}, "
          f"lost {counts['lost']}, kernel socket drops {counts['socket_drops']}; socket buffer requested "
          f"{counts['socket_buffer_requested_bytes']} B, granted {counts['socket_buffer_granted_bytes']} B")


if __name__ == "__main__":
    main()
