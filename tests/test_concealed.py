"""The concealed-effect generator: deterministic, the effect hidden in the position but seen in the force
command, the generic axis as a model file that ``workbench simulate --model`` runs."""
import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from workbench.concealed import GENERIC_EFFECTS, TRUTH_SIGNALS, blind, build_case, case_specs
from workbench.effects import EFFECT_PARAMETERS
from workbench.generic_axis import GenericAxis, GenericSettings, simulate_generic
from workbench.model_file import generic_model_toml, read_model_file


def _rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


def _spec(effect, level=2):
    """The single-effect case of ``effect`` at target-share level ``level`` (0.04, 0.08, 0.15, 0.3, 0.1, 0.2)."""
    return [s for s in case_specs(0) if s.effects == (effect,)][level]


def test_case_list_covers_every_effect_and_has_enough_nulls():
    specs = case_specs(0)
    effect_cases = [s for s in specs if s.effects]
    assert len(effect_cases) >= 50
    assert sum(1 for s in specs if not s.effects) >= 20
    assert {name for s in effect_cases for name in s.effects} == set(EFFECT_PARAMETERS)
    assert {s.axis for s in effect_cases} == {"x", "y"}
    assert any(len(s.effects) == 3 for s in specs) and any(s.outside and not s.effects for s in specs)
    assert all(s.kind == "table" for s in specs if {"mass_change", "force_gain"} & set(s.effects))
    # every effect alone on the table too, against its --sim
    assert {s.effects[0] for s in specs if s.kind == "table" and len(s.effects) == 1} == set(EFFECT_PARAMETERS)


def test_a_case_is_the_same_for_the_same_seed():
    spec = _spec("force_ripple")
    first, second = build_case(spec), build_case(spec)
    assert first.truth == second.truth
    for key, values in first.recording.channel(f"{first.axis}/position_loop").signals.items():
        np.testing.assert_array_equal(values, second.recording.signal(key))
    other = build_case(dataclasses.replace(spec, seed=spec.seed + 1))
    assert other.truth != first.truth


@pytest.mark.parametrize("effect", GENERIC_EFFECTS)
def test_the_effect_is_hidden_in_position_but_seen_in_the_force_command(effect):
    """Re-simulated independently from the case's model file: with and without the effect, same seed,
    without quantisation (the position); the share from the simulator's own record of the effect's force."""
    spec = _spec(effect)
    case = build_case(spec)
    model = read_model_file_text(case.model_toml)
    settings = GenericSettings(experiment=model.experiment, duration_s=model.duration_s, axis=model.generic_axis,
                               effects=model.effects, seed=spec.seed, experiment_settings=model.experiment_settings)
    a = case.axis
    with_effect = simulate_generic(model.generic, settings)
    np.testing.assert_array_equal(with_effect.signal(f"{a}/force_cmd"), case.recording.signal(f"{a}/force_cmd"))
    exact = dataclasses.replace(model.generic, encoder_resolution_m=0.0)
    position = _rms(simulate_generic(exact, settings).signal(f"{a}/pos_true")
                    - simulate_generic(exact, dataclasses.replace(settings, effects=())).signal(f"{a}/pos_true"))
    truth = case.truth[0]
    assert position == pytest.approx(truth.position_rms_m, rel=1e-9)
    assert truth.hidden == (position < case.position_noise_m)
    if effect == "command_delay":  # whole samples, at least one: a shorter delay is the nominal model's
        samples = truth.parameters["delay_s"] / case.period_s
        assert samples >= 1 and samples == pytest.approx(round(samples))
        return
    command = with_effect.signal(f"{a}/force_cmd")
    recorded = with_effect.signal(f"{a}/disturbance") / model.generic.command_gain
    assert truth.share == pytest.approx(_rms(recorded) / _rms(command), rel=1e-3)
    assert truth.share > 0.01  # seen in the force command


def test_a_share_is_the_effects_own_force():
    """A load's share is its force over the RMS force command (in command units), not the difference of the
    commands of runs with and without it, which the quantised encoder makes part."""
    case = build_case(_spec("load_force", 0))
    effect = case.truth[0]
    load = abs(effect.command_units["F_N"])
    assert effect.share == pytest.approx(load / case.force_cmd_rms, rel=1e-9)


def test_table_cases_come_with_their_sim_and_hide_the_effect():
    case = build_case(_spec("mass_change", 3))
    a = case.axis
    assert case.sim_recording is not None and case.sim_recording.metadata["effects"] == []
    assert case.recording.metadata["effects"][0]["name"] == "mass_change"
    truth = case.truth[0]
    assert truth.hidden and truth.position_rms_m < case.position_noise_m
    channel = case.recording.channel(f"{a}/position_loop")
    acceleration = np.gradient(channel[f"{a}/vel_true"], channel.t_s)
    share = abs(truth.parameters["dM_kg"]) * _rms(acceleration) / _rms(channel[f"{a}/force_cmd"])
    assert truth.share == pytest.approx(share, rel=1e-9)
    assert truth.share > 0.02


def test_blind_strips_the_truth():
    case = build_case(_spec("load_force"))
    stripped = blind(case.recording)
    names = {key.split("/", 1)[1] for key in stripped.channel(f"{case.axis}/position_loop").signals}
    assert not names & set(TRUTH_SIGNALS) and {"pos", "force_cmd", "ref"} <= names
    assert "effects" not in stripped.metadata and "true_values" not in stripped.metadata
    assert "generic_axis" not in stripped.metadata


def read_model_file_text(text, tmp_path=None):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.toml"
        path.write_text(text)
        return read_model_file(path)


def test_generic_model_file_round_trip(tmp_path):
    axis = GenericAxis(mass_kg=3.5, viscous_N_s_per_m=12.0, command_gain=0.4, force_lag_s=0.5e-3, rate_hz=2000.0,
                       controller="pid+ff", kp=1e5, flex_mass_kg=0.2, friction_drift=-0.3)
    from workbench.effects import Effect
    effects = (Effect("coulomb_friction", {"Fc_N": 0.7}, "y"), Effect("command_delay", {"delay_s": 1e-3}, "y"))
    path = tmp_path / "generic.toml"
    path.write_text(generic_model_toml(axis, axis_name="y", effects=effects, experiment="sine", duration_s=3.0))
    model = read_model_file(path)
    assert model.generic == axis and model.effects == effects and model.generic_axis == "y"
    assert model.experiment == "sine" and model.duration_s == 3.0 and model.table is None


def _run(*arguments):
    return subprocess.run([sys.executable, "-m", "workbench.cli", *arguments], capture_output=True, text=True,
                          timeout=300)


def test_simulate_runs_a_generic_model(tmp_path):
    from loggers.mcap_reader import read_recording

    case = build_case(_spec("step_disturbance"))
    model = tmp_path / "generic.toml"
    model.write_text(case.model_toml)
    output = tmp_path / "run.mcap"
    result = _run("simulate", "--model", str(model), "--duration", "2", "-o", str(output))
    assert result.returncode == 0, result.stderr
    recording = read_recording(output)
    channel = recording.channel(f"{case.axis}/position_loop")
    assert recording.metadata["plant"] == "generic_axis"
    assert channel.t_ns.size == round(2.0 / case.period_s)
    assert recording.metadata["effects"] == [{"name": e.name, "axis": e.axis, "parameters": e.parameters}
                                             for e in case.truth]


def test_a_bad_generic_model_is_one_line_and_exit_2(tmp_path):
    model = tmp_path / "generic.toml"
    model.write_text('[axes.x]\nkind = "generic"\nmass = 2.0\n')
    result = _run("simulate", "--model", str(model))
    assert result.returncode == 2 and "mass" in result.stderr and len(result.stderr.strip().splitlines()) == 1
    model.write_text('[axes.x]\nkind = "generic"\nrate_hz = 100.0\n')
    result = _run("simulate", "--model", str(model))
    assert result.returncode == 2 and "rate_hz" in result.stderr


def test_table_model_files_still_read_as_before(tmp_path):
    model = tmp_path / "table.toml"
    model.write_text('[axes.x]\nmoving_mass_kg = 1.6\n\n[[effects]]\nname = "load_force"\nF_N = 1.0\n')
    parsed = read_model_file(model)
    assert parsed.generic is None and parsed.table.x.moving_mass_kg == 1.6 and parsed.effects[0].name == "load_force"


def test_a_draw_whose_loop_cannot_hold_its_effect_is_drawn_again():
    """Seed 5's case 082: on one of its draws even a delay of one sample (5 kHz) leaves the loop unstable after
    every shrinking, and that run diverged (force command 1e171 N, an overflow). Such a draw is given up for the
    next (one that merely leaves the reference by more than 2 mm is kept, as before); the case built holds the
    reference, and its data are finite."""
    case = build_case(case_specs(5)[82])
    channel = case.recording.channel(f"{case.axis}/position_loop")
    assert np.all(np.isfinite(channel[f"{case.axis}/force_cmd"]))
    assert np.max(np.abs(channel[f"{case.axis}/ref"] - channel[f"{case.axis}/pos_true"])) < 2e-3
    assert [effect.name for effect in case.truth] == ["command_delay"]


def test_a_circle_holds_its_reference_once_started():
    """A circle's reference starts at its radius, away from the table at rest: the error of the first samples
    is the radius, and the loop is judged after its start-up (it held every such circle of seeds 0-7 that was
    not bursting)."""
    from workbench.concealed import _START_UP_S, _holds
    from workbench.simulation import SimulationSettings, simulate

    run = simulate(SimulationSettings(experiment="circle", controller="pid", duration_s=2.0, seed=1))
    loops = {a: run.channel(f"{a}/position_loop") for a in "xy"}
    # one axis starts a radius away
    assert any(np.max(np.abs(loop[f"{a}/ref"] - loop[f"{a}/pos_true"])[:5]) > 2e-3 for a, loop in loops.items())
    assert _START_UP_S < 2.0 and all(_holds(run, a, 2e-3) for a in "xy")


def test_a_table_case_whose_nominal_loop_does_not_hold_is_drawn_again():
    """Seed 3's case 035: its first experiment drawn, a circle under the adaptive controller, bursts on the
    nominal table after 8 s (the guard's redesign leaves a loop that oscillates at the force limit, 25 N RMS),
    so its --sim would not be a working run of the experiment. Another experiment is drawn; the case's --sim
    holds the reference within 2 mm after the start-up."""
    from workbench.concealed import _START_UP_S

    case = build_case(case_specs(3)[35])
    channel = case.sim_recording.channel(f"{case.axis}/position_loop")
    started = np.asarray(channel.t_s) >= _START_UP_S
    error = np.abs(channel[f"{case.axis}/ref"] - channel[f"{case.axis}/pos_true"])[started]
    assert np.max(error) < 2e-3


def test_a_delay_whose_run_without_noise_bursts_is_an_unstable_draw():
    """A delay's share is measured on its run without noise; where that run's force command is twice the run's
    RMS or more (a limit cycle at the force limit, as blind seed 6 case 100's on the table: 234×), the draw is
    unstable and drawn again, not measured there."""
    from workbench.concealed import _measure, _Unstable
    from workbench.effects import Effect
    from workbench.recording import Channel, Recording

    t_ns = np.arange(2000, dtype=np.int64) * 1_000_000
    t = t_ns / 1e9

    def recording(force_scale):
        signals = {"x/pos_true": 1e-3 * np.sin(t), "x/vel_true": 1e-3 * np.cos(t),
                   "x/force_cmd": force_scale * np.sin(3 * t), "x/ref": 1e-3 * np.sin(t)}
        channel = Channel("x/position_loop", t_ns, signals, {key: "" for key in signals})
        return Recording(channels={"x/position_loop": channel})

    delay = [Effect("command_delay", {"delay_s": 1e-3}, "x")]
    for silent_scale, bursts in ((1.5, False), (3.0, True)):
        def run(effects, quantized=True, noisy=True, silent_scale=silent_scale):
            return recording(1.0 if noisy else silent_scale)
        if bursts:
            with pytest.raises(_Unstable):
                _measure(run, delay, "x", recording(1.0), 1.0)
        else:
            ((share, _),) = _measure(run, delay, "x", recording(1.0), 1.0)
            assert share > 0


def _channel(x, v, force_cmd):
    from workbench.recording import Channel
    t_ns = np.arange(x.size, dtype=np.int64) * 1_000_000
    signals = {"x/pos_true": x, "x/vel_true": v, "x/force_cmd": force_cmd}
    return Channel("x/position_loop", t_ns, signals, {key: "" for key in signals})


def _moves(move_times, one_way=False):
    """(x, v) at 1 kHz: 20 mm minimum-jerk moves of the given durations (s), each followed by 0.5 s at rest, back
    and forth (or all forwards)."""
    from workbench.generic_axis import _minimum_jerk

    xs, vs, level, direction = [], [], 0.0, 1.0
    for move in move_times:
        shape, rate, _ = _minimum_jerk(np.arange(int(move * 1000)) / (move * 1000))
        step = direction * 0.02
        xs += [level + step * shape, np.full(500, level + step)]
        vs += [step * rate / move, np.zeros(500)]
        level += step
        direction = direction if one_way else -direction
    return np.concatenate(xs), np.concatenate(vs)


def test_a_stand_in_explains_what_the_motion_cannot_tell_apart():
    """On a single sine a spring is a mass and a load; on moves between two positions it is not. In one-way
    motion a Coulomb friction is a load (its rests aside); back and forth at several speeds it is not. On a
    foreign axis a delay is the nominal lag; against --sim (the lag known) it is itself."""
    from workbench.concealed import INDISTINCT_R2, _stand_in_r2

    t = np.arange(10_000) / 1000.0
    omega = 2 * np.pi * 0.7
    sine = 0.01 * np.sin(omega * t), 0.01 * omega * np.cos(omega * t)
    moves = _moves([1.0, 0.4, 0.7] * 3)
    stairs = _moves([1.0, 0.4, 0.7] * 3, one_way=True)

    def command(v):
        return 2.0 * np.gradient(v, 1e-3) + 10.0 * v

    def r2(name, force, motion, against_sim=False):
        return _stand_in_r2(name, force, _channel(*motion, command(motion[1])), "x", against_sim)

    def spring(x):
        return -50.0 * (x - 0.004)

    assert r2("position_spring", spring(sine[0]), sine) > 0.999
    assert r2("position_spring", spring(moves[0]), moves) < INDISTINCT_R2
    assert r2("coulomb_friction", -0.5 * np.sign(stairs[1]), stairs) > 0.999
    assert r2("coulomb_friction", -0.5 * np.sign(moves[1]), moves) < INDISTINCT_R2
    drive = command(moves[1])  # a delay of three samples: F(t − d) − F(t)
    delayed = np.r_[np.full(3, drive[0]), drive[:-3]] - drive
    assert r2("command_delay", delayed, moves) > 0.99
    assert r2("command_delay", delayed, moves, against_sim=True) < INDISTINCT_R2


def test_the_band_a_recording_shows_ends_where_the_noise_outweighs_the_command():
    """The highest frequency at which the command stands above the loop's answer to the noise: a 40 Hz line
    above a noise floor that outweighs the command elsewhere above 3 Hz; None without noise."""
    from workbench.concealed import _shown_band_hz

    t = np.arange(10_000) / 1000.0
    silent = np.sin(2 * np.pi * 3 * t) + 0.1 * np.sin(2 * np.pi * 40 * t)
    noise = 0.01 * np.random.default_rng(0).normal(size=t.size)
    assert _shown_band_hz(silent, silent + noise, t) == pytest.approx(40.0, abs=2.5)  # the window's main lobe
    assert _shown_band_hz(silent, silent, t) is None
