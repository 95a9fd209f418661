"""MCAP files: bit-exact round trips, and readers we did not write (mcap + mcap-protobuf-support, rerun)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))
from independent_readers import assert_decoded_by_mcap_protobuf, rerun_check  # noqa: E402
from loggers.mcap_reader import read_dataframes, read_recording
from loggers.mcap_writer import McapWriter, software_version, write_recording
from workbench.recording import Channel, Event, Recording
from workbench.simulation import SimulationSettings, simulate

RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent))
RERUN_ENV = {**os.environ, "RERUN_ANALYTICS": "0"}


@pytest.fixture(scope="module")
def simulated():
    return simulate(SimulationSettings(experiment="square", controller="adaptive", duration_s=1.2))


@pytest.fixture(scope="module")
def simulated_file(simulated, tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "run.mcap"
    write_recording(simulated, path, attachments=[("run-config.json", "application/json", b'{"seed": 0}')])
    return path


def _bits(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float64).view(np.uint64)


def assert_same_recording(expected: Recording, actual: Recording) -> None:
    assert list(actual.channels) == list(expected.channels)
    for name, channel in expected.channels.items():
        back = actual.channel(name)
        assert back.t_ns.dtype == np.int64 and np.array_equal(back.t_ns, channel.t_ns)
        assert list(back.signals) == list(channel.signals) and back.units == channel.units
        for key, values in channel.signals.items():
            assert np.array_equal(_bits(back.signals[key]), _bits(values)), key
    assert actual.events == tuple(sorted(expected.events, key=lambda event: event.t_ns))


def test_simulation_round_trip_is_bit_exact(simulated, simulated_file):
    back = read_recording(simulated_file)
    assert_same_recording(simulated, back)
    software = back.metadata.pop("software")
    assert back.metadata == simulated.metadata
    assert software == {"name": "lsrm-motion-workbench", "version": software_version()} and software["version"][0].isdigit()


def test_dataframes_have_integer_time_and_axis_quantity_columns(simulated, simulated_file):
    frames = read_dataframes(simulated_file)
    current = frames["x/current_loop"]
    assert current["t_ns"].dtype == np.int64
    assert list(current.columns[:4]) == ["t_ns", "t_s", "x/f_ref_a", "x/f_ref_b"]
    assert np.array_equal(current["x/i_a"].to_numpy(), simulated.signal("x/i_a"))
    assert len(frames["events"]) == len(simulated.events)


signal_names = st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True), min_size=1, max_size=40, unique=True)


@st.composite
def recordings(draw):
    channels = {}
    for axis in draw(st.lists(st.sampled_from(["x", "y", "z"]), min_size=1, max_size=3, unique=True)):
        count = draw(st.integers(0, 3000))
        period_ns = draw(st.integers(1, 10**9))
        start_ns = draw(st.integers(0, 10**12))
        names = [f"{axis}/{name}" for name in draw(signal_names)]
        bits = draw(st.integers(0, 2**32 - 1))
        generator = np.random.default_rng(bits)
        signals = {}
        for name in names:
            # arbitrary float64 bit patterns: NaN payloads, infinities, signed zeros, subnormals
            signals[name] = generator.integers(0, 2**64, size=count, dtype=np.uint64).view(np.float64)
        units = {name: draw(st.sampled_from(["m", "N", "A", "1", "mm/N"])) for name in names}
        t_ns = start_ns + np.arange(count, dtype=np.int64) * period_ns
        channels[f"{axis}/loop"] = Channel(f"{axis}/loop", t_ns, signals, units)
    events = tuple(Event(t_ns=draw(st.integers(0, 10**12)), axis="x", kind=draw(st.sampled_from(["gap", "mode_switch"])),
                         detail=draw(st.text(max_size=20))) for _ in range(draw(st.integers(0, 5))))
    return Recording(channels=channels, events=events, metadata={"seed": draw(st.integers(0, 99))})


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(recording=recordings())
def test_round_trip_of_random_signals_rates_and_lengths(recording, tmp_path):
    path = tmp_path / "random.mcap"
    write_recording(recording, path)
    back = read_recording(path)
    assert_same_recording(recording, back)
    frames = read_dataframes(path)
    for name, channel in recording.channels.items():
        assert np.array_equal(frames[name]["t_ns"].to_numpy(), channel.t_ns)
        for key, values in channel.signals.items():
            assert np.array_equal(_bits(frames[name][key].to_numpy()), _bits(values))


def test_independent_reader_decodes_with_the_schemas_in_the_file(simulated, simulated_file):
    from mcap.reader import make_reader

    assert_decoded_by_mcap_protobuf(simulated_file, simulated)
    with open(simulated_file, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary.statistics.message_count == sum(c.t_ns.size for c in simulated.channels.values()) + len(simulated.events)
        units = {channel.topic: channel.metadata.get("units") for channel in summary.channels.values()}
        assert '"i_a": "A"' in units["x/current_loop"]
        assert [m.name for m in reader.iter_metadata()] == ["software", "run"]
        assert [a.name for a in reader.iter_attachments()] == ["run-config.json"]


@pytest.mark.skipif(RERUN is None, reason="the rerun CLI comes with rerun-sdk")
def test_rerun_checks_the_file_and_converts_plottable_fields(simulated, simulated_file, tmp_path):
    report = rerun_check(simulated_file)
    assert all(topic in report for topic in simulated.channels)
    converted = tmp_path / "run.rrd"
    subprocess.run([RERUN, "mcap", "convert", str(simulated_file), "-o", str(converted)], check=True,
                   capture_output=True, env=RERUN_ENV, timeout=300)
    import rerun as rr

    server = rr.server.Server(datasets={"run": [str(converted)]})
    try:
        dataset = rr.catalog.CatalogClient(server.url()).get_dataset("run")
        tables = {topic: dataset.filter_contents(f"/{topic}").reader(index="message_log_time").to_arrow_table()
                  for topic in ("x/position_loop", "x/adaptation", "y/current_loop")}
    finally:
        server.shutdown()
    for topic, keys in (("x/position_loop", ("x/pos", "x/ref", "x/force_cmd")), ("x/adaptation", ("x/a1", "x/p_33", "x/t2")),
                        ("y/current_loop", ("y/i_a", "y/v_c"))):
        table = tables[topic]
        column = next(name for name in table.column_names if name.endswith(":message"))
        messages = table.column(column).combine_chunks().flatten()  # one message per row
        assert table.num_rows == simulated.channel(topic).t_ns.size
        for key in keys:
            field = messages.field(key.split("/")[1])
            assert str(field.type) == "double"
            assert np.array_equal(field.to_numpy(), simulated.signal(key)), key


def test_chunks_close_every_flush_interval_of_recorded_time(tmp_path):
    path = tmp_path / "stream.mcap"
    writer = McapWriter(path, flush_interval_ns=500_000_000)
    channel = writer.add_channel("x/position_loop", ["x/pos"], {"x/pos": "m"})
    sizes = []
    for block in range(8):  # 8 blocks of 0.25 s at 1 kHz
        t_ns = (block * 250 + np.arange(250, dtype=np.int64)) * 1_000_000
        writer.write_block(channel, t_ns, np.zeros((250, 1)))
        sizes.append(writer.part.stat().st_size)
    writer.close()
    # a window is written as soon as a later one starts: after blocks 2, 4, 6 (0.5 s, 1.0 s, 1.5 s)
    grew = [later > earlier for earlier, later in zip(sizes, sizes[1:])]
    assert grew == [False, True, False, True, False, True, False]
    assert not writer.part.exists() and path.exists()


def test_writer_refuses_time_going_back_and_missing_units(tmp_path):
    with pytest.raises(ValueError, match="no unit"):
        with McapWriter(tmp_path / "a.mcap") as writer:
            writer.add_channel("x/loop", ["x/pos"], {})
    writer = McapWriter(tmp_path / "b.mcap")
    channel = writer.add_channel("x/loop", ["x/pos"], {"x/pos": "m"})
    writer.write_block(channel, np.array([5, 6]), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="non-decreasing"):
        writer.write_block(channel, np.array([4]), np.zeros((1, 1)))
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def _json_mcap(path, topic, messages, t_ns, *, encoding="json", metadata=None):
    """An MCAP file written by the mcap library (not ours): ``messages`` (dicts) as JSON on ``topic``."""
    import json

    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema(name="Axis", encoding="jsonschema", data=b'{"type": "object"}')
        channel = writer.register_channel(topic=topic, message_encoding=encoding, schema_id=schema,
                                          metadata=metadata or {})
        for t, message in zip(t_ns, messages):
            writer.add_message(channel, log_time=int(t), publish_time=int(t), data=json.dumps(message).encode())
        writer.finish()


def test_json_messages_of_another_writer_are_read_as_signals(tmp_path):
    t_ns = 1_700_000_000_000_000_000 + np.arange(50, dtype=np.int64) * 1_000_000
    position = np.linspace(0.0, 0.01, 50)
    messages = [{"pos": p, "force_cmd": -2.0 * p, "saturated": False, "label": "run", "y": {"pos": 3 * p}}
                for p in position]
    _json_mcap(tmp_path / "flat.mcap", "/x/state", messages, t_ns, metadata={"units": '{"pos": "m"}'})
    channel = read_recording(tmp_path / "flat.mcap").channels["/x/state"]
    assert np.array_equal(channel.t_ns, t_ns)
    # a leading "/" of the topic is no axis; nested keys are axis/quantity; text is no signal
    assert set(channel.signals) == {"x/pos", "x/force_cmd", "x/saturated", "y/pos"}
    assert np.array_equal(channel["x/pos"], position) and np.array_equal(channel["y/pos"], 3 * position)
    assert np.array_equal(channel["x/saturated"], np.zeros(50))
    assert channel.units["x/pos"] == "m" and channel.units["x/force_cmd"] == ""


def test_a_topic_in_an_encoding_not_read_is_named_in_the_metadata(tmp_path):
    _json_mcap(tmp_path / "cdr.mcap", "/x/state", [{"pos": 1.0}] * 3, [1, 2, 3], encoding="cdr")
    recording = read_recording(tmp_path / "cdr.mcap")
    assert recording.channels == {} and recording.metadata["skipped_topics"] == ["/x/state (cdr encoding)"]


def test_a_message_that_is_not_json_is_refused_with_its_topic(tmp_path):
    from mcap.writer import Writer

    from workbench.errors import InputError

    with open(tmp_path / "bad.mcap", "wb") as stream:
        writer = Writer(stream)
        writer.start()
        channel = writer.register_channel(topic="x/state", message_encoding="json", schema_id=0)
        writer.add_message(channel, log_time=1, publish_time=1, data=b"{not json")
        writer.finish()
    with pytest.raises(InputError, match="topic x/state: message 0 is not valid JSON"):
        read_recording(tmp_path / "bad.mcap")
