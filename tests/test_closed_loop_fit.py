"""Diagnosis step 5 on this table: a closed-loop re-simulation with the diagnosed effect fits the position better."""
import json
import re
import subprocess
import sys

import numpy as np

from replay.closed_loop_fit import closed_loop_fit, position_fit_percent
from workbench.recording import Channel, Recording


def _workbench(*arguments):
    return subprocess.run([sys.executable, "-m", "workbench.cli", *arguments], capture_output=True, text=True, timeout=600)


def test_the_augmented_model_re_simulates_the_position_better(tmp_path):
    common = ["--experiment", "circle", "--controller", "adaptive", "--duration", "6", "--noise", "2e-7"]
    real, sim = tmp_path / "real.mcap", tmp_path / "sim.mcap"
    assert _workbench("simulate", *common, "--effect", "coulomb_friction:Fc_N=3", "-o", str(real)).returncode == 0
    assert _workbench("simulate", *common, "-o", str(sim)).returncode == 0
    result = _workbench("diagnose", str(real), "--sim", str(sim), "--json", str(tmp_path / "d.json"),
                        "--report", str(tmp_path / "d.html"))
    assert result.returncode == 0, result.stderr
    closed = json.loads((tmp_path / "d.json").read_text())["fit"]["closed_loop"]
    assert closed["augmented_effects"] == ["coulomb_friction"]
    assert closed["augmented_position_fit_pct"] > closed["nominal_position_fit_pct"] + 1.0
    assert closed["augmented_position_fit_pct"] > 99.0
    assert "closed-loop re-simulation" in result.stdout
    assert re.search(r"parameters checked by re-simulation: [123] step\(s\) of the run simulated", result.stdout)
    page = (tmp_path / "d.html").read_text()
    assert "Force residuals before and after" in page and "data:image/png;base64," in page and "<script" not in page


def test_a_foreign_recording_is_not_re_simulated():
    t_ns = np.arange(1000, dtype=np.int64) * 1_000_000
    signals = {"x/pos": np.sin(t_ns / 1e9), "x/force_cmd": np.cos(t_ns / 1e9)}
    recording = Recording({"x/position_loop": Channel("x/position_loop", t_ns, signals, {k: "m" for k in signals})})
    assert "skipped" in closed_loop_fit({"effects": []}, recording, axis="x", train_fraction=0.6)


def test_position_fit_formula():
    x = np.array([0.0, 1.0, 2.0, 3.0])
    assert position_fit_percent(x, x) == 100.0
    assert position_fit_percent(x, np.full(4, x.mean())) == 0.0


def test_a_foreign_axis_model_file_is_a_generic_axis_the_simulator_runs(tmp_path):
    from workbench.diagnosis import diagnose
    from workbench.effects import Effect
    from workbench.generic_axis import GenericAxis, GenericSettings, simulate_generic
    from workbench.model_file import read_model_file
    from workbench.recording import Recording

    axis = GenericAxis(mass_kg=3.0, viscous_N_s_per_m=20.0, command_gain=2.0, rate_hz=1000.0, position_noise_m=0.2e-6)
    run = simulate_generic(axis, GenericSettings(experiment="moves", duration_s=12.0,
                                                 effects=(Effect("coulomb_friction", {"Fc_N": 4.0}, axis="x"),)))
    blind = Recording(run.channels, run.events, {})  # a foreign recording: no metadata
    model_text = diagnose(blind, axis="x").model_toml()
    model = tmp_path / "model.toml"
    model.write_text(model_text)
    parsed = read_model_file(model)
    assert parsed.generic is not None and parsed.generic.command_gain == 1.0 and parsed.generic.rate_hz == 1000.0
    assert "coulomb_friction" in [effect.name for effect in parsed.effects]
    result = _workbench("simulate", "--model", str(model), "--duration", "2", "-o", str(tmp_path / "again.mcap"))
    assert result.returncode == 0, result.stderr
