"""The file commands: simulate -o, demo's folder, info, export, recover; bad files give one line."""
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from loggers.mcap_reader import read_recording
from loggers.mcap_writer import write_recording
from workbench.simulation import SimulationSettings, simulate


def _run(*arguments, cwd=None):
    return subprocess.run([sys.executable, "-m", "workbench.cli", *arguments], capture_output=True, text=True,
                          timeout=900, cwd=cwd)


def _assert_one_line_error(result, named):
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert named in lines[0], lines[0]


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("simulated")
    target = folder / "run.mcap"
    result = _run("simulate", "--experiment", "square", "--controller", "adaptive", "--duration", "3.2",
                  "--summary-json", str(folder / "summary.json"), "-o", str(target))
    assert result.returncode == 0, result.stderr
    return target


def test_simulate_writes_signals_summary_and_configuration(run_file):
    from mcap.reader import make_reader

    recording = read_recording(run_file)
    summary = json.loads((run_file.parent / "summary.json").read_text())
    assert recording.metadata["summary"] == summary
    assert recording.metadata["experiment"] == "square" and recording.metadata["seed"] == 0
    assert set(recording.channels) == {f"{axis}/{loop}" for axis in "xy" for loop in ("position_loop", "adaptation", "current_loop")}
    for key in ("x/ref", "x/pos", "x/vel", "x/force_cmd", "x/f_ref_a", "x/i_ref_b", "x/i_c", "x/v_a", "x/disturbance",
                "x/mode", "x/a1", "x/p_33", "x/pred_error", "x/r0", "x/s2", "x/t0", "x/converged", "x/force_true"):
        assert recording.signal(key).size > 0
    assert any(event.kind == "mode_switch" for event in recording.events)
    with open(run_file, "rb") as stream:
        attachment = next(make_reader(stream).iter_attachments())
    configuration = json.loads(attachment.data)
    assert attachment.name == "run-config.json" and configuration["command"][:2] == ["workbench", "simulate"]
    assert configuration["table"]["x"]["moving_mass_kg"] == 1.5


def test_info_lists_channels_rates_and_says_complete(run_file):
    result = _run("info", str(run_file), "--json")
    assert result.returncode == 0, result.stderr
    description = json.loads(result.stdout)
    assert description["complete"] and not description["problems"]
    channels = {channel["topic"]: channel for channel in description["channels"]}
    assert channels["x/current_loop"]["messages"] == 32000 and channels["x/current_loop"]["rate_hz"] == pytest.approx(10_000)
    assert channels["y/position_loop"]["messages"] == 3200 and channels["y/position_loop"]["gaps"] == 0
    assert channels["x/position_loop"]["duration_s"] == pytest.approx(3.199)


def test_info_says_plainly_when_a_file_is_truncated(run_file, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run_file.read_bytes()[: run_file.stat().st_size // 2])
    result = _run("info", str(cut))
    assert result.returncode == 0
    assert "DAMAGED: truncated" in result.stdout.splitlines()[0]


def test_info_counts_time_gaps(tmp_path):
    from workbench.recording import Channel, Recording

    t_ns = np.r_[np.arange(100), np.arange(150, 200), np.arange(300, 310)].astype(np.int64) * 1_000_000
    recording = Recording({"x/loop": Channel("x/loop", t_ns, {"x/pos": np.zeros(t_ns.size)}, {"x/pos": "m"})})
    write_recording(recording, tmp_path / "gaps.mcap")
    description = json.loads(_run("info", str(tmp_path / "gaps.mcap"), "--json").stdout)
    assert description["channels"][0]["gaps"] == 2 and description["channels"][0]["rate_hz"] == pytest.approx(1000)


@pytest.mark.parametrize("table_format", ["csv", "parquet"])
def test_export_writes_one_flat_table_per_channel(run_file, tmp_path, table_format):
    folder = tmp_path / "tables"
    result = _run("export", str(run_file), "--format", table_format, "-o", str(folder))
    assert result.returncode == 0, result.stderr
    tables = [f"{axis}_{loop}" for axis in "xy" for loop in ("position_loop", "adaptation", "current_loop")] + ["events"]
    assert sorted(p.name for p in folder.iterdir()) == sorted(f"{name}.{table_format}" for name in tables)
    reader = pd.read_csv if table_format == "csv" else pd.read_parquet
    table = reader(folder / f"x_current_loop.{table_format}")
    recording = read_recording(run_file)
    assert list(table.columns[:3]) == ["t_ns", "t_s", "x/f_ref_a"] and table["t_ns"].dtype == np.int64
    assert np.array_equal(table["t_ns"].to_numpy(), recording.channel("x/current_loop").t_ns)
    for key in ("x/i_a", "x/v_b", "x/f_ref_c"):
        assert np.array_equal(table[key].to_numpy(), recording.signal(key)), key  # CSV keeps every digit
    position = reader(folder / f"x_position_loop.{table_format}")
    assert {"x/pos", "x/ref", "x/force_cmd"} <= set(position.columns)


def test_bad_files_give_one_line_and_no_output(run_file, tmp_path):
    data = run_file.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 3])
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x10
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    (tmp_path / "text.mcap").write_text("not an mcap file\n")
    for name, named in (("cut.mcap", "truncated"), ("flipped.mcap", "corrupt"), ("text.mcap", "not an MCAP file"),
                        ("missing.mcap", "no such file")):
        out = tmp_path / f"out-{name}"
        _assert_one_line_error(_run("export", str(tmp_path / name), "-o", str(out)), named)
        assert not out.exists()
    _assert_one_line_error(_run("export", str(run_file), "-o", str(tmp_path / "no" / "dir")), "does not exist")
    _assert_one_line_error(_run("export", str(run_file), "--format", "xlsx", "-o", str(tmp_path / "t")), "--format")
    _assert_one_line_error(_run("recover", str(run_file), "-o", str(run_file)), "new file")
    _assert_one_line_error(_run("simulate", "--duration", "1", "-o", str(tmp_path / "no" / "run.mcap")), "does not exist")
    assert not list((tmp_path).glob("**/*.part"))


def test_recover_command_reports_what_it_kept(run_file, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run_file.read_bytes()[: int(run_file.stat().st_size * 0.6)])
    result = _run("recover", str(cut), "-o", str(tmp_path / "fixed.mcap"))
    assert result.returncode == 0, result.stderr
    assert "truncated" in result.stdout and "kept" in result.stdout
    fixed = read_recording(tmp_path / "fixed.mcap")
    whole = read_recording(run_file)
    for name, channel in fixed.channels.items():
        size = channel.t_ns.size
        assert 0 < size <= whole.channel(name).t_ns.size
        for key, values in channel.signals.items():
            assert np.array_equal(values, whole.channel(name).signals[key][:size]), key


def test_simulation_files_are_deterministic(tmp_path):
    recording = simulate(SimulationSettings(experiment="square", controller="pid", duration_s=0.6))
    write_recording(recording, tmp_path / "a.mcap")
    write_recording(recording, tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_no_command_writes_over_its_input_or_salvages_a_non_mcap_file(run_file, tmp_path):
    copy = tmp_path / "run.mcap"
    copy.write_bytes(run_file.read_bytes())
    before = copy.read_bytes()
    _assert_one_line_error(_run("diagnose", str(copy), "--json", str(copy)), "is one of the input files")
    _assert_one_line_error(_run("report", str(copy), "-o", str(copy)), "is one of the input files")
    assert copy.read_bytes() == before
    text = tmp_path / "notes.txt"
    text.write_text("not a recording\n" * 100)
    _assert_one_line_error(_run("recover", str(text), "-o", str(tmp_path / "fixed.mcap")), "nothing to salvage")
    _assert_one_line_error(_run("simulate", "--duration", "1", "-o", str(tmp_path / "s.mcap"), "--summary-json",
                                str(tmp_path / "no" / "s.json")), "does not exist")
    _assert_one_line_error(_run("simulate", "--duration", "1", "--summary-json", str(tmp_path)), "is a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "run.mcap"]
