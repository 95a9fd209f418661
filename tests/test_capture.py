"""Hardware capture over UDP: the target emulator sends, ``workbench capture udp`` records, the file is checked.

The emulator and the capture run as separate processes over loopback, as they would against a real
target. Counts in the file are compared with the faults the emulator reports it injected.
"""
import collections
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

sys.path.insert(0, str(Path(__file__).parent))
from independent_readers import rerun_check  # noqa: E402
from loggers.frame_layout import parse_layout, read_layout, unwrap_counter
from loggers.target_emulator import CLEAN, DROP, DUPLICATE, REORDER, plan_faults
from workbench.errors import InputError

LAYOUT = Path(__file__).resolve().parents[1] / "datasets" / "layouts" / "lsrm_current_loop.toml"
COUNTS = ("received", "written", "lost", "duplicated", "reordered", "late", "malformed")

#: Every signal in float64, a 16-bit sequence counter that wraps and a 32-bit microsecond clock.
EXACT_LAYOUT = """
[frame]
rate_hz = 10000
sequence = "seq"
route = "axis"
time = "t_us"
byte_order = "big"

[frame.routes]
3 = "x"
7 = "y"

[loops]
position_loop = 10

[[field]]
name = "t_us"
type = "u32"
unit = "us"

[[field]]
name = "seq"
type = "u16"

[[field]]
name = "axis"
type = "i8"

[[field]]
name = "i_a"
type = "f64"

[[field]]
name = "v_b"
type = "f64"

[[field]]
name = "pos"
type = "f64"

[[field]]
name = "force_cmd"
type = "f64"
"""


def _workbench(*arguments, timeout=120):
    return subprocess.run([sys.executable, "-m", "workbench.cli", *arguments], capture_output=True, text=True,
                          timeout=timeout)


@contextlib.contextmanager
def _capture(tmp_path, output, *extra, layout=LAYOUT):
    """A running ``capture udp`` on a free port: yields (process, port, log path); always reaped."""
    log = tmp_path / "capture.log"
    with open(log, "w") as stream:
        process = subprocess.Popen([sys.executable, "-m", "workbench.cli", "capture", "udp", "--bind", "127.0.0.1:0",
                                    "--layout", str(layout), "-o", str(output), *extra],
                                   stdout=subprocess.DEVNULL, stderr=stream,
                                   env={**os.environ, "PYTHONFAULTHANDLER": "1"})  # SIGABRT prints every thread's stack
    try:
        deadline = time.monotonic() + 120
        while True:
            match = re.search(r"listening on 127\.0\.0\.1:(\d+)", log.read_text())
            if match:
                break
            if process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"capture did not start: {log.read_text()}")
            time.sleep(0.05)
        yield process, int(match.group(1)), log
    finally:
        if process.poll() is None:
            process.kill()
        process.wait()


def _emulate(port, *arguments, layout=LAYOUT, report=None):
    extra = ["--report-json", str(report)] if report is not None else []
    result = _workbench("emulate-target", "--to", f"127.0.0.1:{port}", "--layout", str(layout), *arguments, *extra)
    assert result.returncode == 0, result.stderr
    return json.loads(report.read_text()) if report is not None else None


def _stop(process, log, number=signal.SIGINT):
    """Send ``number`` and expect a clean exit; a capture still running after 120 s is aborted and its
    threads' stacks (faulthandler) are shown with its log."""
    process.send_signal(number)
    try:
        code = process.wait(timeout=120)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGABRT)
        process.wait(timeout=30)
        pytest.fail(f"capture still running 120 s after signal {number}:\n{log.read_text()}")
    assert code == 0, log.read_text()


def _read(path):
    from loggers.mcap_reader import read_recording

    return read_recording(path)


def test_thirty_seconds_at_20000_frames_per_second_lose_nothing(tmp_path):
    """Two axes at 10 kHz over loopback for 30 s: every frame arrives and is written once (idle machine)."""
    output = tmp_path / "run.mcap"
    with _capture(tmp_path, output) as (process, port, log):
        sent = _emulate(port, "--simulate", "--duration", "30", report=tmp_path / "sent.json")
        _stop(process, log)
    capture = _read(output).metadata["capture"]
    assert sent["frames"] == 600_000 and sent["frames_per_s"] == 20_000
    assert {name: capture[name] for name in COUNTS} == {
        "received": 600_000, "written": 600_000, "lost": 0, "duplicated": 0, "reordered": 0, "late": 0, "malformed": 0}
    assert capture["socket_buffer_granted_bytes"] > 0
    recording = _read(output)
    for axis in ("x", "y"):
        assert recording.channel(f"{axis}/current_loop").t_ns.size == 300_000
        assert recording.channel(f"{axis}/position_loop").t_ns.size == 30_000
    assert not [event for event in recording.events if event.kind == "gap"]
    assert "granted" in log.read_text()


def test_injected_faults_are_counted_exactly(tmp_path):
    output = tmp_path / "faults.mcap"
    with _capture(tmp_path, output) as (process, port, log):
        sent = _emulate(port, "--simulate", "--duration", "3", "--rate-hz", "2500", "--drop", "0.02",
                        "--duplicate", "0.02", "--reorder", "0.02", "--garbage", "0.02", "--seed", "7",
                        report=tmp_path / "sent.json")
        _stop(process, log, signal.SIGTERM)
    recording = _read(output)
    capture = recording.metadata["capture"]
    assert min(sent["dropped"], sent["duplicated"], sent["reordered"], sent["garbage"]) > 100
    assert capture["received"] == sent["datagrams"]
    assert capture["lost"] == sent["dropped"]
    assert capture["duplicated"] == sent["duplicated"]
    assert capture["reordered"] == sent["reordered"]
    assert capture["malformed"] == sent["garbage"]
    assert capture["late"] == 0
    assert capture["written"] == sent["frames"] - sent["dropped"]
    # one gap event per anomaly; a lost event covers a run of consecutive lost frames
    gaps = [event.detail for event in recording.events if event.kind == "gap"]
    kinds = collections.Counter(detail.split()[0] for detail in gaps)
    assert kinds["duplicate"] == sent["duplicated"]
    assert kinds["reordered"] == sent["reordered"]
    assert kinds["malformed"] == sent["garbage"]
    assert sum(int(re.match(r"lost (\d+) frame", detail).group(1)) for detail in gaps if detail.startswith("lost")) == sent["dropped"]
    # what was written is in order, once each, with holes exactly where frames were dropped
    for axis in ("x", "y"):
        t_ns = recording.channel(f"{axis}/current_loop").t_ns
        assert np.all(np.diff(t_ns) > 0)
    assert sum(recording.channel(f"{axis}/current_loop").t_ns.size for axis in ("x", "y")) == capture["written"]
    rerun_check(output)  # events in time order too


@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_closes_the_file_properly(tmp_path, number):
    from mcap.reader import make_reader

    output = tmp_path / "stopped.mcap"
    with _capture(tmp_path, output) as (process, port, log):
        _emulate(port, "--simulate", "--duration", "1")
        _stop(process, log, number)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["capture.log", "stopped.mcap"]
    with open(output, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    assert _read(output).metadata["capture"]["written"] == 20_000
    rerun_check(output)


def test_decoded_values_equal_the_sent_ones(tmp_path):
    """float64 fields, big-endian, a 16-bit counter that wraps 6 frames in and a microsecond time field."""
    from workbench.simulation import SimulationSettings, simulate

    layout = tmp_path / "exact.toml"
    layout.write_text(EXACT_LAYOUT)
    output = tmp_path / "exact.mcap"
    with _capture(tmp_path, output, layout=layout) as (process, port, log):
        _emulate(port, "--simulate", "--duration", "0.5", "--first-seq", "65530", layout=layout)
        _stop(process, log)
    captured = _read(output)
    sent = simulate(SimulationSettings(experiment="square", controller="adaptive"))
    assert captured.metadata["capture"]["lost"] == 0
    for axis in ("x", "y"):
        fast, fast_sent = captured.channel(f"{axis}/current_loop"), sent.channel(f"{axis}/current_loop")
        assert fast.t_ns.size == 5000
        np.testing.assert_array_equal(fast.t_ns, fast_sent.t_ns[:5000])
        for quantity in ("i_a", "v_b"):
            np.testing.assert_array_equal(fast[f"{axis}/{quantity}"], fast_sent[f"{axis}/{quantity}"][:5000])
        slow, slow_sent = captured.channel(f"{axis}/position_loop"), sent.channel(f"{axis}/position_loop")
        assert slow.t_ns.size == 500
        np.testing.assert_array_equal(slow.t_ns, slow_sent.t_ns[:500])
        for quantity in ("pos", "force_cmd"):
            np.testing.assert_array_equal(slow[f"{axis}/{quantity}"], slow_sent[f"{axis}/{quantity}"][:500])
        assert fast.units[f"{axis}/i_a"] == "A" and slow.units[f"{axis}/pos"] == "m"


def test_the_example_layout_scales_to_si(tmp_path):
    """The example layout's f32 currents and 1 nm position counts, compared with what they encode."""
    from workbench.simulation import SimulationSettings, simulate

    output = tmp_path / "scaled.mcap"
    with _capture(tmp_path, output) as (process, port, log):
        _emulate(port, "--simulate", "--duration", "0.2")
        _stop(process, log)
    captured = _read(output)
    sent = simulate(SimulationSettings(experiment="square", controller="adaptive"))
    i_a = sent.signal("x/i_a")[:2000]
    np.testing.assert_array_equal(captured.signal("x/i_a"), i_a.astype(np.float32).astype(np.float64))
    pos = sent.signal("y/pos")[:200]
    np.testing.assert_allclose(captured.signal("y/pos"), np.rint(pos / 1e-9) * 1e-9, rtol=0, atol=1e-15)


# bad input ------------------------------------------------------------------------------------------
GOOD = LAYOUT.read_text()


@pytest.mark.parametrize("text, named", [
    (GOOD.replace('type = "f32"', 'type = "float"', 1), "unknown type 'float'"),
    (GOOD.replace('name = "i_b"', 'name = "i_a"', 1), "duplicate field 'i_a'"),
    (GOOD.replace('sequence = "seq"', "", 1), "no sequence field"),
    (GOOD.replace("size_bytes = 60", "size_bytes = 64", 1), "size_bytes is 64 but the fields add up to 60"),
    (GOOD.replace('sequence = "seq"', 'sequence = "vel"', 1), "integer type"),
    (GOOD.replace('name = "vel"', 'name = "speed"', 1), "'speed' is not a canonical signal name"),
    (GOOD.replace('unit = "V"', 'unit = "mV"', 1), "'v_a' is in 'V'"),
    (GOOD.replace("rate_hz = 10000", "rate_hz = 0", 1), "rate_hz"),
    (GOOD.replace("[frame]", "[frame", 1), "not valid TOML"),
    (GOOD.replace('0 = "x"', '0 = "y"', 1), "axis 'y' appears twice"),
])
def test_a_bad_layout_gives_one_line_and_no_file(tmp_path, text, named):
    layout = tmp_path / "bad.toml"
    layout.write_text(text)
    output = tmp_path / "out.mcap"
    result = _workbench("capture", "udp", "--bind", "127.0.0.1:0", "--layout", str(layout), "-o", str(output))
    _assert_one_line(result, named)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["bad.toml"]


@pytest.mark.parametrize("arguments, named", [
    (["--bind", "127.0.0.1"], "--bind must be HOST:PORT"),
    (["--bind", "127.0.0.1:70000"], "--bind: port must be 0-65535"),
    (["--bind", "127.0.0.1:http"], "--bind: port must be a whole number"),
    (["-o", "missing/out.mcap"], "does not exist"),
    (["--layout", "missing.toml"], "--layout: file"),
    (["--duration", "-1"], "--duration"),
])
def test_bad_capture_arguments_give_one_line_and_no_file(tmp_path, arguments, named):
    options = {"--bind": "127.0.0.1:0", "--layout": str(LAYOUT), "-o": str(tmp_path / "out.mcap")}
    for option, value in zip(arguments[::2], arguments[1::2]):
        options[option] = value if option != "-o" else str(tmp_path / value)
    result = _workbench("capture", "udp", *[part for pair in options.items() for part in pair])
    _assert_one_line(result, named)
    assert list(tmp_path.iterdir()) == []


def test_a_port_in_use_gives_one_line(tmp_path):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        result = _workbench("capture", "udp", "--bind", f"127.0.0.1:{port}", "--layout", str(LAYOUT),
                            "-o", str(tmp_path / "out.mcap"))
    _assert_one_line(result, "cannot bind")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("arguments, named", [
    (["--drop", "1.5"], "--drop"),
    (["--drop", "0.5", "--duplicate", "0.5"], "add up to less than 1"),
    (["--to", "127.0.0.1:0"], "--to"),
    (["--recording", "missing.mcap"], "--recording"),
    (["--rate-hz", "0"], "--rate-hz"),
])
def test_bad_emulator_arguments_give_one_line(tmp_path, arguments, named):
    options = {"--to": "127.0.0.1:9", "--layout": str(LAYOUT)}
    options.update(zip(arguments[::2], arguments[1::2]))
    source = [] if "--recording" in options else ["--simulate"]
    result = _workbench("emulate-target", *[part for pair in options.items() for part in pair], *source,
                        "--report-json", str(tmp_path / "report.json"))
    _assert_one_line(result, named)
    assert list(tmp_path.iterdir()) == []


def _assert_one_line(result, named):
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert named in lines[0], lines[0]


# the layout and the pieces --------------------------------------------------------------------------
def test_the_example_layout():
    layout = read_layout(LAYOUT)
    assert layout.size == 60 and layout.period_ns == 100_000 and layout.routes == {0: "x", 1: "y"}
    channels = {channel.topic: channel for channel in layout.channels()}
    assert set(channels) == {"x/current_loop", "x/position_loop", "y/current_loop", "y/position_loop"}
    assert channels["y/current_loop"].signals[3] == "y/i_a" and channels["y/current_loop"].units["y/i_a"] == "A"
    assert channels["x/position_loop"].divider == 10 and channels["x/current_loop"].divider == 1
    assert layout.dtype["pos"] == np.dtype("<i4") and layout.dtype.fields["i_ref_a"][1] == 8  # after 2 padding bytes
    assert layout.field("pos").scale == 1e-9


def test_a_layout_without_route_uses_its_axis():
    layout = parse_layout('[frame]\nrate_hz = 1000\nsequence = "n"\naxis = "y"\n'
                          '[[field]]\nname = "n"\ntype = "u64"\n'
                          '[[field]]\nname = "ticks"\ntype = "i32"\nunit = "1"\nloop = "encoder"\nscale = 0.5\n')
    assert layout.routes == {None: "y"} and layout.period_ns == 1_000_000
    (channel,) = layout.channels()
    assert channel.topic == "y/encoder" and channel.signals == ("y/ticks",) and channel.units == {"y/ticks": "1"}


@pytest.mark.parametrize("text, named", [
    ('[frame]\nrate_hz = 3\nsequence = "n"\n[[field]]\nname = "n"\ntype = "u8"\n[[field]]\nname = "i_a"\ntype = "f32"\n',
     "whole number of ns"),
    ('[frame]\nrate_hz = 10\nsequence = "n"\n[[field]]\nname = "n"\ntype = "u8"\n', "no signal fields"),
    ('[frame]\nrate_hz = 10\nsequence = "n"\ncolour = 1\n[[field]]\nname = "n"\ntype = "u8"\n', "unknown key 'colour'"),
    ('[frame]\nrate_hz = 10\nsequence = "n"\ntime = "t"\n[[field]]\nname = "n"\ntype = "u8"\n'
     '[[field]]\nname = "t"\ntype = "u32"\nunit = "A"\n[[field]]\nname = "i_a"\ntype = "f32"\n', "needs unit"),
    ('[frame]\nrate_hz = 10\nsequence = "n"\n[[field]]\nname = "n"\ntype = "u8"\nscale = 2\n'
     '[[field]]\nname = "i_a"\ntype = "f32"\n', "takes no scale"),
])
def test_layout_mistakes_are_named(text, named):
    with pytest.raises(InputError, match=re.escape(named)):
        parse_layout(text)


@settings(max_examples=200, deadline=None)
@given(bits=st.sampled_from([8, 16, 32, 64]), start=st.integers(0, 2**40),
       steps=st.lists(st.integers(-20, 20), min_size=1, max_size=60), split=st.integers(0, 60))
def test_unwrapping_a_counter_recovers_its_true_value(bits, start, steps, split):
    true = start + np.cumsum(np.array(steps, dtype=np.int64))
    raw = (true.astype(np.uint64) & np.uint64((1 << bits) - 1)) if bits < 64 else true.astype(np.uint64)
    first, state = unwrap_counter(raw[:split], bits, (int(start) & ((1 << bits) - 1), int(start)))
    second, _ = unwrap_counter(raw[split:], bits, state)
    np.testing.assert_array_equal(np.concatenate([first, second]), true)


@settings(max_examples=50, deadline=None)
@given(frames=st.integers(40, 400), routes=st.integers(1, 3), seed=st.integers(0, 2**16),
       p=st.floats(0.0, 0.3))
def test_the_fault_plan_sends_what_it_reports(frames, routes, seed, p):
    frames -= frames % routes
    plan = plan_faults(frames, routes, drop=p, duplicate=p, reorder=p, garbage=p, seed=seed)
    order = plan.sending_order(routes)
    sent = collections.Counter(order[order >= 0].tolist())
    for number in range(frames):
        expected = {CLEAN: 1, DROP: 0, DUPLICATE: 2, REORDER: 1}[int(plan.faults[number])]
        assert sent[number] == expected
    assert np.count_nonzero(order < 0) == plan.counts()["garbage"]
    # a reordered frame comes right after the next frame of its own route, which goes out cleanly
    position = {number: index for index, number in enumerate(order.tolist()) if number >= 0}
    for number in np.flatnonzero(plan.faults == REORDER).tolist():
        assert plan.faults[number + routes] == CLEAN and position[number] == position[number + routes] + 1


def test_a_recording_file_is_sent_as_it_was_recorded(tmp_path):
    """--recording: a simulation written to MCAP, sent, captured: the same float64 values and times."""
    from loggers.mcap_writer import write_recording
    from workbench.simulation import SimulationSettings, simulate

    layout = tmp_path / "exact.toml"
    layout.write_text(EXACT_LAYOUT)
    source = simulate(SimulationSettings(experiment="speed-step", controller="pid", duration_s=0.3))
    write_recording(source, tmp_path / "source.mcap")
    output = tmp_path / "captured.mcap"
    with _capture(tmp_path, output, layout=layout) as (process, port, log):
        _emulate(port, "--recording", str(tmp_path / "source.mcap"), layout=layout)
        _stop(process, log)
    captured = _read(output)
    for name in ("x/i_a", "y/v_b", "x/pos", "y/force_cmd"):
        np.testing.assert_array_equal(captured.signal(name), source.signal(name))
    np.testing.assert_array_equal(captured.channel("y/position_loop").t_ns, source.channel("y/position_loop").t_ns)


class _FakeWriter:
    """Collects what the decoder writes (the real writer is exercised by the subprocess tests)."""

    def __init__(self):
        self.topics, self.blocks, self.events = [], collections.defaultdict(list), []

    def add_channel(self, topic, signals, units, *, metadata=None):
        self.topics.append(topic)
        return len(self.topics) - 1

    def write_block(self, channel_id, t_ns, values):
        assert np.all(np.diff(t_ns) >= 0)
        self.blocks[self.topics[channel_id]].append((t_ns.copy(), values.copy()))

    def write_event(self, t_ns, axis, kind, detail=""):
        self.events.append((t_ns, axis, kind, detail))


def _block(layout, datagrams):
    from loggers.udp_capture import _Block

    block = _Block(len(datagrams), layout.size)
    for index, datagram in enumerate(datagrams):
        block.slots[index][:min(len(datagram), layout.size)] = datagram[:layout.size]
        block.lengths[index] = len(datagram)
    block.count = len(datagrams)
    return block


def test_a_signal_as_the_wait_for_a_block_runs_out_does_not_hang_the_capture():
    """The main loop's wait for a block, interrupted by a signal whose handling outlasts the wait's timeout,
    still returns (CPython 3.11's SimpleQueue.get then blocks for ever: a CI run hung on it at SIGINT)."""
    program = """
import queue, signal, socket, time
from loggers.udp_capture import _Receiver
receiver = _Receiver(socket.socket(socket.AF_INET, socket.SOCK_DGRAM), 60)
signal.signal(signal.SIGALRM, lambda number, frame: time.sleep(0.2))
signal.setitimer(signal.ITIMER_REAL, 0.05)
try:
    receiver.full.get(timeout=0.1)
except queue.Empty:
    print("empty")
"""
    result = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=60,
                            cwd=Path(__file__).resolve().parents[1])
    assert result.stdout.strip() == "empty", result.stderr


def test_a_receiver_with_every_block_in_flight_still_ends_at_a_stop(monkeypatch):
    """A main thread far behind leaves the receiver waiting for a spent block; once the capture stops, the main
    thread hands none back, and the receiver takes new blocks for what the kernel still holds rather than wait."""
    import socket

    from loggers import udp_capture

    monkeypatch.setattr(udp_capture, "MAX_BLOCKS", 2)
    monkeypatch.setattr(udp_capture, "BLOCK_FRAMES", 64)
    receiving = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiving.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    receiving.bind(("127.0.0.1", 0))
    receiving.setblocking(False)
    sending = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for number in range(400):
            sending.sendto(number.to_bytes(60, "little"), receiving.getsockname())
        receiver = udp_capture._Receiver(receiving, 60)
        receiver.start()
        deadline = time.monotonic() + 30
        while receiver.full.qsize() < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)  # now waiting for a block the main thread does not return
        receiver.stop()
        receiver.join(timeout=30)
        assert not receiver.is_alive()
        blocks = [receiver.full.get_nowait() for _ in range(receiver.full.qsize())]
        assert sum(block.count for block in blocks) == 400
    finally:
        sending.close()
        receiving.close()


def test_the_decoder_classifies_by_the_documented_rules():
    from loggers.udp_capture import _Decoder

    layout = read_layout(LAYOUT)
    writer = _FakeWriter()
    decoder = _Decoder(layout, writer, reorder_window=5)

    def frame(seq, axis=0, i_a=0.0):
        value = np.zeros((), dtype=layout.dtype)
        value["seq"], value["axis"], value["i_a"] = seq, axis, i_a
        return value.tobytes()

    arrivals = [10, 11, 13, 12, 12, 14, 16, 30, 17, 15, 9, 31]
    decoder.process(_block(layout, [frame(n, i_a=n) for n in arrivals[:5]] + [b"\x00" * 7, frame(1, axis=4)]))
    decoder.process(_block(layout, [frame(n, i_a=n) for n in arrivals[5:]] + [frame(0, axis=1)]))
    decoder.finish()
    counts = decoder.counts
    # 12 and 17 fill holes (reordered), the second 12 is a duplicate; 15 is lost once 30 is more than the
    # window past it, so when it comes it is late, as is 9 (older than the first frame); 18-29 are lost at the end
    assert (counts.reordered, counts.duplicated, counts.late, counts.malformed) == (2, 1, 2, 2)
    assert counts.lost == 1 + 12 and counts.received == 15 and counts.written == 10
    t_ns, values = (np.concatenate(parts) for parts in zip(*writer.blocks["x/current_loop"]))
    np.testing.assert_array_equal(t_ns, np.array([10, 11, 12, 13, 14, 16, 17, 30, 31]) * 100_000)
    np.testing.assert_array_equal(values[:, 3], [10, 11, 12, 13, 14, 16, 17, 30, 31])
    assert [t for t, _ in writer.blocks["x/position_loop"]][0][0] == 1_000_000  # seq 10: a multiple of 10
    details = [detail for _, _, _, detail in writer.events]
    assert "reordered seq 12" in details and "duplicate seq 12" in details and "lost 1 frame (seq 15)" in details
    assert "lost 12 frames (seq 18-29)" in details
    assert any(detail.startswith("malformed frame of 7 bytes") for detail in details)
    assert any(detail.startswith("undecodable frame: axis = 4") for detail in details)
    assert decoder.per_axis["y"].written == 1


def test_capture_view_streams_to_an_rrd_without_a_display(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("RERUN_ANALYTICS", "0")
    output = tmp_path / "live.mcap"
    with _capture(tmp_path, output, "--view") as (process, port, log):
        _emulate(port, "--simulate", "--experiment", "square", "--duration", "1")
        _stop(process, log)
    assert "no display" in log.read_text() and f"rerun {output.with_suffix('.rrd')}" in log.read_text()
    result = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(output.with_suffix(".rrd"))],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert _read(output).channel("x/current_loop").t_ns.size == 10_000
