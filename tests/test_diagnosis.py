"""``workbench diagnose``: EMPS against the published reference, this table against --sim, a hand-made foreign axis, bad input."""
import dataclasses
import json
import math

import numpy as np
import pytest

from workbench.diagnosis import diagnose
from workbench.effects import Effect
from workbench.errors import InputError
from workbench.recording import Channel, Recording
from workbench.simulation import SimulationSettings, simulate

from shared_data import EMPS, REPOSITORY  # noqa: E402

EMPS_MAP = REPOSITORY / "datasets" / "maps" / "emps.toml"
needs_emps = pytest.mark.skipif(not (EMPS / "DATA_EMPS.mat").is_file(), reason=f"EMPS data not in {EMPS}")
# published IDIM-LS values (Janot, Gautier & Brunot 2019; the data set's README)
PUBLISHED = {"M": 95.1089, "Fv": 203.5034, "Fc": 20.3935, "offset": -3.1648}


def _emps(tmp_path_factory, name):
    from loggers.mcap_reader import read_recording
    from workbench.cli import main

    folder = tmp_path_factory.mktemp("emps")
    out = folder / f"{name}.mcap"
    assert main(["import", str(EMPS / f"{name}.mat"), "--map", str(EMPS_MAP), "-o", str(out)]) == 0
    return out, read_recording(out)


@pytest.fixture(scope="module")
def emps(tmp_path_factory):
    return _emps(tmp_path_factory, "DATA_EMPS"), _emps(tmp_path_factory, "DATA_EMPS_PULSES")


@needs_emps
def test_emps_finds_coulomb_and_offset_within_5_percent_and_the_pulses_error_falls(emps, tmp_path, capsys):
    from workbench.cli import main

    (estimation_path, _), (pulses_path, _) = emps
    out = tmp_path / "emps.json"
    model = tmp_path / "emps.toml"
    assert main(["diagnose", str(estimation_path), "--validate", str(pulses_path), "--json", str(out),
                 "--model-out", str(model)]) == 0
    report = json.loads(out.read_text())
    effects = {e["id"]: e for e in report["effects"]}
    assert set(effects) == {"coulomb_friction", "load_force"}
    nominal = report["nominal"]
    assert nominal["moving_mass_kg"] == pytest.approx(PUBLISHED["M"], rel=0.05)
    assert nominal["viscous_friction_N_s_per_m"] == pytest.approx(PUBLISHED["Fv"], rel=0.05)
    assert effects["coulomb_friction"]["parameters"]["Fc_N"] == pytest.approx(PUBLISHED["Fc"], rel=0.05)
    # offset in the command = −load_force (M dv/dt = F − B v + f_effects)
    assert -effects["load_force"]["parameters"]["F_N"] == pytest.approx(PUBLISHED["offset"], rel=0.05)
    for effect in effects.values():
        for name, (low, high) in effect["ci95"].items():
            assert low < effect["parameters"][name] < high
    fit = report["fit"]
    assert fit["nominal"]["rel_force_error_test"] > 0.15
    assert fit["augmented"]["rel_force_error_test"] <= 0.065
    assert fit["augmented"]["test"] > fit["nominal"]["test"]
    from workbench.model_file import read_model_file
    parsed = read_model_file(model)  # a foreign axis: a generic axis in the units of the force command
    assert parsed.generic is not None and parsed.generic.command_gain == 1.0 and parsed.generic.rate_hz == pytest.approx(1000, rel=1e-3)
    assert parsed.generic.mass_kg == pytest.approx(nominal["moving_mass_kg"])
    assert {e.name for e in parsed.effects} == {"coulomb_friction", "load_force"}


@pytest.fixture(scope="module")
def circle_sim():
    return simulate(SimulationSettings(experiment="circle", controller="adaptive"))


def test_table_coulomb_friction_added_by_effect_is_found_against_sim(circle_sim, tmp_path):
    real = simulate(SimulationSettings(experiment="circle", controller="adaptive", position_noise_m=2e-7, seed=1,
                                       effects=(Effect("coulomb_friction", {"Fc_N": 3.0}),)))
    result = diagnose(real, sim=circle_sim)
    effects = {e["id"]: e for e in result.report["effects"]}
    assert set(effects) == {"coulomb_friction"}
    assert effects["coulomb_friction"]["parameters"]["Fc_N"] == pytest.approx(3.0, rel=0.1)
    fit = result.report["fit"]
    assert fit["augmented"]["test"] > fit["nominal"]["test"] + 20
    # the look-up table's ripple is in both recordings: not a finding
    assert not any(e["id"] == "force_ripple" for e in result.report["effects"])
    path = tmp_path / "model.toml"
    path.write_text(result.model_toml())
    from workbench.model_file import read_model
    table, model_effects = read_model(path)
    assert [e.name for e in model_effects] == ["coulomb_friction"]
    rerun = simulate(SimulationSettings(experiment="circle", controller="adaptive", effects=model_effects), table=table)
    assert np.isfinite(rerun.signal("x/force_cmd")).all()


def test_table_load_force_against_sim(circle_sim):
    real = simulate(SimulationSettings(experiment="circle", controller="adaptive", position_noise_m=2e-7, seed=1,
                                       effects=(Effect("load_force", {"F_N": 4.0}),)))
    effects = {e["id"]: e for e in diagnose(real, sim=circle_sim).report["effects"]}
    assert set(effects) == {"load_force"}
    assert effects["load_force"]["parameters"]["F_N"] == pytest.approx(4.0, rel=0.05)


@pytest.mark.parametrize("experiment, delay_s", [("s-curve", 2e-3), ("prbs", 1e-3), ("circle", 2e-3)])
def test_a_table_command_delay_is_found_against_sim(experiment, delay_s):
    """A delay of whole samples on the table under PID, against --sim of the same run without it. On the s-curve
    and the PRBS the delay changes the run, which is then not compared sample by sample: the nominal lag is the
    one sized on the simulation's rows, where refitted on the recording's its jerk column took the delay (both
    were missed); the circle's run is compared sample by sample. Within half a sample, the tolerance."""
    common = dict(experiment=experiment, controller="pid", duration_s=10.0, position_noise_m=3e-7, seed=2)
    sim = simulate(SimulationSettings(**common))
    real = simulate(SimulationSettings(**common, effects=(Effect("command_delay", {"delay_s": delay_s}),)))
    effects = {e["id"]: e["parameters"] for e in diagnose(real, sim=sim).report["effects"]}
    assert set(effects) == {"command_delay"}
    assert effects["command_delay"]["delay_s"] == pytest.approx(delay_s, abs=0.5e-3)


def test_table_null_case_reports_nothing(circle_sim):
    real = simulate(SimulationSettings(experiment="circle", controller="adaptive", position_noise_m=2e-7, seed=1))
    report = diagnose(real, sim=circle_sim).report
    assert report["effects"] == []
    assert report["unexplained"] == []
    assert "warning" not in report["comparison"]  # the same experiment


def test_a_sim_of_another_run_is_said_to_be_one(circle_sim, capsys):
    """A --sim whose position departs from the recording's by more than the recording's own spread (here another
    experiment; in the blind suite a --sim whose adaptive loop burst, seed 6 case 030) is no simulation of the
    recording's run: the report says so, and so does the command's summary."""
    from replay.diagnose_command import _summary

    real = simulate(SimulationSettings(experiment="square", controller="pid", position_noise_m=2e-7, seed=1))
    report = diagnose(real, sim=circle_sim).report
    comparison = report["comparison"]
    assert comparison["position_difference_rms_m"] > float(np.std(real.signal("x/pos")))
    assert "not a simulation of the same run" in comparison["warning"]
    _summary(report)
    assert "warning: the --sim's position departs" in capsys.readouterr().out


def test_a_sim_whose_loop_burst_is_said_to_be_no_simulation_of_the_run():
    """The 12 s adaptive circle bursts on X from about 7 s (the estimates drift under the one sine's poor excitation:
    ±6 mm, the force at its limit), and with a Coulomb friction of 0.3 N it does not. Its position departs from the
    recording's by less than the circle's spread, but its loop follows the reference 13 times worse: the report
    says the --sim is no simulation of the recording's run."""
    common = dict(experiment="circle", controller="adaptive", duration_s=12.0)
    sim = simulate(SimulationSettings(**common))
    real = simulate(SimulationSettings(**common, effects=(Effect("coulomb_friction", {"Fc_N": 0.3}),)))
    comparison = diagnose(real, sim=sim).report["comparison"]
    assert comparison["position_difference_rms_m"] < float(np.std(real.signal("x/pos")))
    errors = comparison["tracking_error_rms_m"]
    assert errors["sim"] > 3 * errors["recording"]
    assert "follows its reference" in comparison["warning"]


def test_a_recording_that_follows_its_reference_exactly_leaves_the_tracking_ratio_out():
    """A recording whose position is its reference (a synthetic one) has no tracking error to measure a --sim's
    against: both errors are given, and no warning is made of a ratio (it divided by zero)."""
    from workbench.diagnosis.locate import _compare

    t = np.arange(2000, dtype=np.int64) * 1_000_000
    x = 0.01 * np.sin(np.pi * t / 1e9)

    def run(position):
        signals = {"x/pos": position, "x/ref": x, "x/force_cmd": np.cos(np.pi * t / 1e9)}
        units = {"x/pos": "m", "x/ref": "m", "x/force_cmd": "N"}
        return Recording({"x/position_loop": Channel("x/position_loop", t, signals, units)})
    comparison = _compare(run(x), run(x + 1e-4 * np.sin(t / 1e8)), "x")
    assert comparison["tracking_error_rms_m"]["recording"] == 0.0 < comparison["tracking_error_rms_m"]["sim"]
    assert "warning" not in comparison


def test_a_recording_identical_to_its_sim_reports_nothing():
    """The generator's case 072 of seed 2: a table null case whose recording is its simulation, sample for
    sample. The paired residual is exactly zero; the correlations of `locate` are 0 rather than a division by
    zero (which stopped the blind suite on seed 2)."""
    from workbench.concealed import blind, build_case, case_specs

    spec = case_specs(2)[72]
    assert spec.name == "072-table-null"
    case = build_case(spec)
    report = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording).report
    assert report["effects"] == [] and report["unexplained"] == []
    assert report["locate"]["force"]["correlation_with_F"] == 0.0


def _foreign(seed=0, duration=20.0, rate=1000.0, Fc=1.5, noise=0.05):
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * rate)) / rate
    x = 0.05 * np.sin(2 * np.pi * 0.4 * t) + 0.02 * np.sin(2 * np.pi * 1.1 * t + 1.0)
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    M, B = 2.0, 5.0
    force = M * a + B * v + Fc * np.sign(v) + noise * rng.standard_normal(t.size)
    position = np.round((x + 1e-6 * rng.standard_normal(t.size)) / 1e-6) * 1e-6
    t_ns = np.round(t * 1e9).astype(np.int64)
    channel = Channel("x/position_loop", t_ns, {"x/pos": position, "x/force_cmd": force}, {"x/pos": "m", "x/force_cmd": "N"})
    return Recording({"x/position_loop": channel})


def test_foreign_mass_damper_with_coulomb_by_hand():
    report = diagnose(_foreign()).report
    effects = {e["id"]: e for e in report["effects"]}
    assert set(effects) == {"coulomb_friction"}
    assert effects["coulomb_friction"]["parameters"]["Fc_N"] == pytest.approx(1.5, rel=0.1)
    assert report["nominal"]["moving_mass_kg"] == pytest.approx(2.0, rel=0.05)
    assert report["nominal"]["viscous_friction_N_s_per_m"] == pytest.approx(5.0, rel=0.1)


def test_foreign_without_coulomb_reports_nothing():
    report = diagnose(_foreign(Fc=0.0)).report
    assert report["effects"] == []


def _recording(position, force, rate=1000.0):
    t_ns = np.round(np.arange(position.size) / rate * 1e9).astype(np.int64)
    signals = {"x/pos": position}
    units = {"x/pos": "m"}
    if force is not None:
        signals["x/force_cmd"] = force
        units["x/force_cmd"] = "N"
    return Recording({"x/position_loop": Channel("x/position_loop", t_ns, signals, units)})


@pytest.mark.parametrize("case, words", [
    ("short", "too short"), ("no_force", "x/force_cmd"), ("constant", "nothing to learn from")])
def test_bad_input_says_what_the_data_lacks(case, words):
    n = 500 if case == "short" else 5000
    t = np.arange(n) / 1000.0
    position = np.zeros(n) if case == "constant" else 0.01 * np.sin(2 * np.pi * t)
    force = None if case == "no_force" else np.cos(2 * np.pi * t)
    with pytest.raises(InputError, match=words):
        diagnose(_recording(position, force))


def test_cli_bad_input_exit_2_and_no_output(tmp_path, capsys):
    from workbench.cli import main

    out = tmp_path / "out.json"
    assert main(["diagnose", str(tmp_path / "missing.mcap"), "--json", str(out)]) == 2
    assert "no file" in capsys.readouterr().err
    assert not out.exists()


def test_foreign_ripple_period_is_refined_to_one_term():
    recording = _foreign(Fc=0.0)
    channel = recording.channels["x/position_loop"]
    x = channel["x/pos"]
    force = channel["x/force_cmd"] - 0.4 * np.sin(2 * np.pi * x / 3.7e-3 + 0.3)
    rippled = Recording({"x/position_loop": Channel("x/position_loop", channel.t_ns, {"x/pos": x, "x/force_cmd": force},
                                                    {"x/pos": "m", "x/force_cmd": "N"})})
    effects = [e for e in diagnose(rippled).report["effects"] if e["id"] == "force_ripple"]
    assert len(effects) == 1  # no side bands taken for further ripples
    assert effects[0]["parameters"]["period_m"] == pytest.approx(3.7e-3, rel=0.01)
    assert effects[0]["parameters"]["amplitude_N"] == pytest.approx(0.4, rel=0.03)


def test_a_ripple_crossed_faster_than_the_filter_passes_keeps_its_amplitude():
    """A 1 mm ripple: on 55 % of the rows the motion crosses it faster than the 50 Hz filter passes, and the
    filtered force there holds none of it; the ripple's columns carry the filter's gain, so the amplitude is
    not pulled down (it was, when the columns held the ripple on every row)."""
    t, x = _two_sines()
    effects = [e for e in diagnose(_by_hand(x, 0.3 * np.sin(2 * np.pi * x / 1e-3))).report["effects"]]
    assert [e["id"] for e in effects] == ["force_ripple"]
    assert effects[0]["parameters"]["period_m"] == pytest.approx(1e-3, rel=0.01)
    assert effects[0]["parameters"]["amplitude_N"] == pytest.approx(0.3, rel=0.05)


def test_a_ripple_beside_a_spring_is_refined_once_the_spring_is_in():
    """Four periods in the travel and a spring: the ripple is chosen first, and its period, refined without the
    spring, was off enough to leave side bands taken for two more ripples. It is refined again beside the
    terms chosen after it, within the spectrum's resolution (period / travel) rather than ±5 %."""
    rate = 1000.0
    t = np.arange(int(15 * rate)) / rate
    x = 0.008 * np.sin(2 * np.pi * 0.4 * t) + 0.004 * np.sin(2 * np.pi * 1.1 * t + 1.0)  # a travel of about 22 mm
    period = np.ptp(x) / 4
    report = diagnose(_by_hand(x, 0.2 * np.sin(2 * np.pi * x / period + 0.5) + 30.0 * x)).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert sorted(e["id"] for e in report["effects"]) == ["force_ripple", "position_spring"]
    assert effects["force_ripple"]["period_m"] == pytest.approx(period, rel=0.01)
    assert effects["force_ripple"]["amplitude_N"] == pytest.approx(0.2, rel=0.05)
    assert effects["position_spring"]["k_N_per_m"] == pytest.approx(30.0, rel=0.05)


def test_foreign_load_on_a_sine_away_from_zero_is_not_taken_for_a_spring():
    # one sine about x = 20 mm: x − mean is collinear with a (mass), so only the spring's rest position,
    # a constant, could rival the load; by convention that constant is the load (docs/diagnosis.md, step 6)
    rng = np.random.default_rng(3)
    rate, duration = 1000.0, 12.0
    t = np.arange(int(duration * rate)) / rate
    x = 0.02 + 0.01 * np.sin(2 * np.pi * 0.8 * t)
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    force = 2.0 * a + 5.0 * v - 0.3 + 0.02 * rng.standard_normal(t.size)
    position = np.round((x + 1e-6 * rng.standard_normal(t.size)) / 1e-6) * 1e-6
    report = diagnose(_recording(position, force, rate)).report
    effects = {e["id"]: e for e in report["effects"]}
    # on one sine no lag is told from the viscous friction either
    assert [a["ids"] for a in report["ambiguous"]] == [["command_delay", "force_lag", "viscous_friction"],
                                                       ["position_spring", "moving_mass"]]
    assert set(effects) == {"load_force"}
    assert effects["load_force"]["parameters"]["F_N"] == pytest.approx(0.3, rel=0.05)


@pytest.mark.parametrize("k", [80.0, 400.0])
def test_foreign_spring_on_a_sine_is_ambiguous_with_the_mass(k):
    # x − x̄ = −a/ω² on one sine: the refitted mass takes the spring on as M − k/ω² (negative for 400 N/m)
    rate, f = 1000.0, 1.26
    t = np.arange(int(12 * rate)) / rate
    x = 0.005 + 0.019 * np.sin(2 * np.pi * f * t)
    report = diagnose(_by_hand(x, k * (x - 0.005))).report
    assert "position_spring" not in {e["id"] for e in report["effects"]}
    (entry,) = [a for a in report["ambiguous"] if a["ids"] == ["position_spring", "moving_mass"]]
    assert entry["mass_per_stiffness_kg_per_N_per_m"] == pytest.approx(1 / (2 * np.pi * f) ** 2, rel=0.01)
    mass = report["nominal"]["moving_mass_kg"]
    assert mass == pytest.approx(2.0 - k / (2 * np.pi * f) ** 2, abs=0.02)
    assert ("at least" in entry["explanation"]) == (mass <= 0)


def _by_hand(x, extra, rate=1000.0, seed=4, M=2.0, B=5.0):
    """A foreign recording of motion ``x`` (m) whose force command holds M a + B v + ``extra`` (N) and noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(x.size) / rate
    v = np.gradient(x, t)
    force = M * np.gradient(v, t) + B * v + extra + 0.02 * rng.standard_normal(t.size)
    position = np.round((x + 1e-6 * rng.standard_normal(t.size)) / 1e-6) * 1e-6
    return _recording(position, force, rate)


def _two_sines(rate=1000.0, duration=15.0, centre=0.0):
    t = np.arange(int(duration * rate)) / rate
    return t, centre + 0.03 * np.sin(2 * np.pi * 0.4 * t) + 0.01 * np.sin(2 * np.pi * 1.3 * t + 1.0)


def test_foreign_spring_with_its_rest_position_away_from_the_mean():
    t, x = _two_sines()
    k, x0 = 40.0, 0.012  # the command overcomes the spring: + k (x − x0)
    report = diagnose(_by_hand(x, k * (x - x0))).report
    effects = {e["id"]: e for e in report["effects"]}
    assert set(effects) == {"position_spring"}
    assert effects["position_spring"]["parameters"]["k_N_per_m"] == pytest.approx(k, rel=0.05)
    assert effects["position_spring"]["parameters"]["x0_m"] == pytest.approx(x0, abs=0.05 * np.ptp(x))


def test_foreign_load_beside_a_spring_is_its_rest_position():
    # k (x − x0) + F = k (x − (x0 − F/k)): no data tells a load beside a spring from its rest position, so a
    # load chosen before the spring (whose candidate is then the slope alone) becomes the spring's rest position
    from workbench.diagnosis import prepare
    from workbench.diagnosis.regression import _fit
    from workbench.diagnosis.terms import Term, _load_into_spring, _rows

    t, x = _two_sines()
    k, x0, load = 40.0, 0.012, 5.0
    data = prepare(_by_hand(x, k * (x - x0) + load))
    rows = _rows([data], data.cutoff_hz)
    real = np.ones(rows.t.size, bool)
    accepted = [Term("load_force", -np.ones((rows.t.size, 1)), lambda c, _: {"F_N": c[0]}, "", ""),
                Term("position_spring", rows.x[:, None], lambda c, _: {"k_N_per_m": c[0], "x0_m": 0.0}, "", "")]
    (spring,) = _load_into_spring(accepted, rows, real, real)
    design = np.column_stack([rows.a, rows.v, rows.jerk, spring.columns])
    c, _ = _fit(design, rows.force)
    values = spring.parameters(c[3:], {})
    assert values["k_N_per_m"] == pytest.approx(k, rel=0.02)
    assert values["x0_m"] == pytest.approx(x0 - load / k, abs=0.01 * np.ptp(x))
    report = diagnose(_by_hand(x, k * (x - x0) + load)).report  # and so the whole diagnosis reports one spring
    assert {e["id"] for e in report["effects"]} == {"position_spring"}


def test_foreign_step_beside_a_drifting_offset_is_found():
    t, x = _two_sines()
    drift = 0.02 * t  # outside the catalogue: an offset growing over the run (0.3 N in all)
    step = 0.5 * (t >= 4.0)  # a load of −0.5 N from t = 4 s: the command adds + 0.5 N
    report = diagnose(_by_hand(x, drift + step)).report
    effects = {e["id"]: e for e in report["effects"]}
    assert "step_disturbance" in effects
    assert effects["step_disturbance"]["parameters"]["t_s"] == pytest.approx(4.0, abs=0.05)
    # the drift is not in the model, but it is fitted beside the effects as a nuisance: the step's size is its own
    # (without the nuisance it took a share of the drift, up to 30 %)
    assert effects["step_disturbance"]["parameters"]["F_N"] == pytest.approx(-0.5, rel=0.02)
    assert any(entry["where"].startswith("time:") for entry in report["unexplained"])


def _generic_friction_run(controller, effect, rate_hz=2000.0):
    from workbench.generic_axis import GenericAxis, GenericSettings, simulate_generic
    axis = GenericAxis(mass_kg=5.0, viscous_N_s_per_m=20.0, force_lag_s=0.0005, rate_hz=rate_hz, controller=controller)
    return simulate_generic(axis, GenericSettings(experiment="moves", duration_s=12.0, seed=3, effects=(effect,)))


def test_the_force_a_friction_holds_at_the_stops_is_no_unexplained_peak():
    """A Coulomb friction alone on a generic axis under PID at 500 Hz (back-and-forth moves with dwells, no
    position noise). At each stop the friction holds whatever force the loop leaves, and that repeats with the
    moves: left in the residual it was reported as an unexplained narrow peak at 2.42 Hz (0.063 N RMS, "a
    resonance ... or an oscillation"). With a level and a ramp at each stop taken out first, nothing is left."""
    from workbench.generic_axis import GenericAxis, GenericSettings, simulate_generic
    axis = GenericAxis(mass_kg=4.0, viscous_N_s_per_m=15.0, command_gain=2.0, force_lag_s=0.3e-3, rate_hz=500.0,
                       controller="pid", position_noise_m=0.0)
    run = simulate_generic(axis, GenericSettings(experiment="moves", duration_s=15.0,
                                                 effects=(Effect("coulomb_friction", {"Fc_N": 0.8}),)))
    report = diagnose(run).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"coulomb_friction"}
    assert effects["coulomb_friction"]["Fc_N"] == pytest.approx(0.4, rel=0.02)  # 0.8 N over the command gain of 2
    assert report["unexplained"] == []


def test_the_stops_columns_are_a_level_and_a_ramp_on_each_stops_rows():
    """Each stop's two columns: its rows' weight (zero elsewhere, and on rows of weight zero), and that weight times
    the time from the stop's weighted mean time; in the order of the stops' numbers."""
    from types import SimpleNamespace

    from workbench.diagnosis.terms import _stop_levels

    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0.0, 50.0, 3000))
    label = np.repeat(np.where(np.arange(60) % 3, np.arange(60), 0), 50)  # stops 1, 2, 4, 5, 7, … of 50 rows
    on = (rng.random(t.size) < 0.9) * rng.choice([1.0, 2.0], t.size)
    levels = _stop_levels(SimpleNamespace(t=t, stop_label=label), on)
    numbers = [n for n in np.unique(label) if n > 0]
    assert levels.shape == (t.size, 2 * len(numbers))
    for column, number in enumerate(numbers):
        weight = np.where(label == number, on, 0.0)
        centre = np.sum(weight * t) / np.sum(weight)
        np.testing.assert_allclose(levels[:, column], weight)
        np.testing.assert_allclose(levels[:, len(numbers) + column], weight * (t - centre), atol=1e-12)


def test_a_small_stribeck_hump_names_the_friction_stribeck():
    """A hump of 0.8 Fc at vs = 6 mm/s moves about 2.5 % of the force command (on the true velocity) and less
    on the filtered rows; sized with the Coulomb level, the friction is named Stribeck (before: Coulomb, 13 %
    high)."""
    effect = Effect("stribeck_friction", {"Fc_N": 0.13, "Fs_N": 0.234, "vs_m_s": 0.006})
    report = diagnose(_generic_friction_run("pid+ff", effect)).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"stribeck_friction"}
    assert effects["stribeck_friction"]["Fc_N"] == pytest.approx(0.13, rel=0.1)
    assert effects["stribeck_friction"]["Fs_N"] == pytest.approx(0.234, rel=0.1)


def test_on_a_sine_the_lag_the_noise_makes_up_is_not_fitted_and_the_stribeck_hump_keeps_its_size():
    """On a single-frequency sine the jerk is −ω² v: its part apart from the acceleration and velocity is about the
    position noise's, and the lag fitted to it was the loop's answer to that noise (2.2 ms for 0.7 ms), which took
    a share of the Stribeck hump (vs 1.54×, Fs 26 % low). The lag is not fitted there (the hold's half sample is
    kept), and that is said."""
    from workbench.generic_axis import GenericAxis, GenericExperiment, GenericSettings, simulate_generic
    axis = GenericAxis(mass_kg=9.7, viscous_N_s_per_m=6.7, command_gain=2.94, force_lag_s=0.0002, rate_hz=1000.0,
                       controller="pid", encoder_resolution_m=0.5e-6, position_noise_m=0.3e-6)
    friction = Effect("stribeck_friction", {"Fc_N": 0.18, "Fs_N": 0.396, "vs_m_s": 0.0057})
    run = simulate_generic(axis, GenericSettings(experiment="sine", duration_s=15.0, seed=3, effects=(friction,),
                                                 experiment_settings=GenericExperiment(distance_m=0.02)))
    report = diagnose(run).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"stribeck_friction"}
    found = {key: value * axis.command_gain if key.endswith("_N") else value
             for key, value in effects["stribeck_friction"].items()}
    assert found["Fc_N"] == pytest.approx(0.18, rel=0.1)
    assert found["Fs_N"] == pytest.approx(0.396, rel=0.1)
    assert found["vs_m_s"] == pytest.approx(0.0057, rel=0.2)
    assert report["nominal"]["lag_s"] is None
    assert any("viscous_friction" in entry["ids"] and "command_delay" in entry["ids"] for entry in report["ambiguous"])


def test_the_force_held_at_rest_under_pid_is_no_stribeck_hump():
    """Under PID the integrator's friction compensation stays held at each stop; a hump reaching into the rest
    rows took it for a Stribeck friction."""
    report = diagnose(_generic_friction_run("pid", Effect("coulomb_friction", {"Fc_N": 0.14}), rate_hz=1000.0)).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"coulomb_friction"}
    assert effects["coulomb_friction"]["Fc_N"] == pytest.approx(0.14, rel=0.1)


def test_the_force_held_at_the_stops_is_no_spring():
    """Back and forth between 0 and 20 mm, the loop's friction compensation stays held at each end by the
    static friction: +F at one end, −F at the other, a spring centred between them unless the friction has
    a column for the force held at rest (before: a 8.7 N/m spring at 9.9 mm beside the friction)."""
    effect = Effect("stribeck_friction", {"Fc_N": 0.133, "Fs_N": 0.24, "vs_m_s": 0.0085})
    report = diagnose(_generic_friction_run("pid+ff", effect, rate_hz=1000.0)).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert "position_spring" not in effects
    assert set(effects) == {"stribeck_friction"}
    assert effects["stribeck_friction"]["Fc_N"] == pytest.approx(0.133, rel=0.1)


def test_stribeck_seen_through_the_dip_the_filter_leaves_at_sharp_reversals():
    """At a fast reversal the filtered force rounds the friction's step, which reads as a dip of the friction
    near rest; the Stribeck velocity is searched among humps (Fs > Fc) only, or the dip hides the hump
    (before: named Coulomb, Fc 7 % high)."""
    t, x = _two_sines(duration=20.0)
    v = np.gradient(x, t)
    fc, fs, vs = 1.0, 1.4, 0.008
    friction = (fc + (fs - fc) * np.exp(-(v / vs) ** 2)) * np.sign(v)
    effects = {e["id"]: e["parameters"] for e in diagnose(_by_hand(x, friction)).report["effects"]}
    assert set(effects) == {"stribeck_friction"}
    assert effects["stribeck_friction"]["Fc_N"] == pytest.approx(fc, rel=0.05)
    # the rounded reversal still pulls the hump's height down a little
    assert effects["stribeck_friction"]["Fs_N"] == pytest.approx(fs, rel=0.15)


@pytest.mark.parametrize("vs", [0.004, 0.008, 0.015])
def test_the_stribeck_velocity_is_searched_with_the_model_beside_the_hump(vs):
    """Each hump of the vs search is fitted beside the Coulomb level and the refitted mass and viscous friction.
    Fitted alone to their residual, it lost the share of the hump they had taken, and a narrower hump won:
    vs 15–36 % low and Fs 6–7 % high on these two sines."""
    t, x = _two_sines()
    v = np.gradient(x, t)
    fc, fs = 1.0, 1.6
    friction = (fc + (fs - fc) * np.exp(-(v / vs) ** 2)) * np.sign(v)
    effects = {e["id"]: e["parameters"] for e in diagnose(_by_hand(x, friction)).report["effects"]}
    assert set(effects) == {"stribeck_friction"}
    found = effects["stribeck_friction"]
    assert found["vs_m_s"] == pytest.approx(vs, rel=0.05)
    assert found["Fc_N"] == pytest.approx(fc, rel=0.02)
    assert found["Fs_N"] == pytest.approx(fs, rel=0.02)


@pytest.mark.parametrize("effect, truth", [
    ("stribeck_friction", {"Fc_N": 0.1, "Fs_N": 0.16, "vs_m_s": 0.008}),
    ("step_disturbance", {"F_N": 0.05, "t_s": 6.3}),
    ("force_ripple", {"period_m": 0.004, "amplitude_N": 0.05})])
def test_a_searched_shape_has_its_profile_interval_and_the_levels_are_known_no_better(effect, truth):
    """vs, a ripple's period and a step's time are searched, not fitted by least squares: their 95 % interval is the
    profile likelihood's (with the correlated residual's effective sample size), and the other parameters'
    intervals hold those at its ends. On ten noise draws each interval holds the truth at least nine times; before,
    the shapes had no interval and a Stribeck Fs, known only given vs, held it 7 times in 10."""
    t, x = _two_sines()
    v = np.gradient(x, t)
    extra = {"stribeck_friction": (0.1 + 0.06 * np.exp(-(v / 0.008) ** 2)) * np.sign(v),
             "step_disturbance": -0.05 * (t >= 6.3),
             "force_ripple": -0.05 * np.sin(2 * np.pi * x / 0.004 + 0.3)}[effect]
    held = dict.fromkeys(truth, 0)
    for seed in range(10):
        (entry,) = [e for e in diagnose(_by_hand(x, extra, seed=seed)).report["effects"] if e["id"] == effect]
        for key, true in truth.items():
            low, high = entry["ci95"][key]
            held[key] += low <= true <= high
    assert all(count >= 9 for count in held.values()), held


@pytest.mark.parametrize("share, at_top", [(0.1, False), (1.0, True)])
def test_a_stribeck_velocity_at_the_top_of_its_search_is_said(share, at_top):
    """vs is searched as a low-speed effect, up to a step beyond a quarter of the median speed. A hump as wide as
    the median speed is found there, at the top, with its levels off (Fc 1.50 for 1.0 on these two sines): the
    report says that vs lies at the top of its search. A hump of a tenth of the median speed is not so marked."""
    t, x = _two_sines()
    v = np.gradient(x, t)
    vs = share * float(np.median(np.abs(v)))
    friction = (1.0 + 0.6 * np.exp(-(v / vs) ** 2)) * np.sign(v)
    (entry,) = [e for e in diagnose(_by_hand(x, friction)).report["effects"] if e["id"] == "stribeck_friction"]
    assert ("vs lies at the top of its search" in entry["explanation"]) == at_top


def test_a_step_is_sized_as_a_change_of_level():
    """On a pure sine a spring is collinear with the refitted mass, which absorbs its slope; the constant
    its rest position leaves (0.01 N, too small to report as a load) went into the step (before: 20 % high)."""
    rate = 1000.0
    t = np.arange(int(12 * rate)) / rate
    x = 0.01 * (1 - np.cos(2 * np.pi * t))
    spring = 5.0 * (x - 0.008)
    report = diagnose(_by_hand(x, spring + 0.05 * (t >= 6.0), rate=rate)).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"step_disturbance"}
    assert effects["step_disturbance"]["F_N"] == pytest.approx(-0.05, rel=0.05)
    assert effects["step_disturbance"]["t_s"] == pytest.approx(6.0, abs=0.05)


def test_a_step_after_the_training_part_is_named_by_blocked_validation():
    """Terms are accepted on time blocks held out in turn, not on one split: a step after the split at 9 s is
    named and sized (a single held-out part could not have tested it)."""
    t, x = _two_sines()
    report = diagnose(_by_hand(x, 0.5 * (t >= 12.0)), train_fraction=0.6).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"step_disturbance"}
    assert effects["step_disturbance"]["t_s"] == pytest.approx(12.0, abs=0.05)
    assert effects["step_disturbance"]["F_N"] == pytest.approx(-0.5, rel=0.05)


@pytest.mark.parametrize("t_s", [0.4, 14.5])
def test_a_step_near_an_end_of_the_recording_is_placed(t_s):
    """The change-point scan reaches to within 1 % of the rows of each end; a step it finds pinned at the end of
    its scan is not placed there (it was, with the wrong size)."""
    t, x = _two_sines()
    effects = {e["id"]: e["parameters"] for e in diagnose(_by_hand(x, 0.5 * (t >= t_s))).report["effects"]}
    assert effects["step_disturbance"]["t_s"] == pytest.approx(t_s, abs=0.05)
    assert effects["step_disturbance"]["F_N"] == pytest.approx(-0.5, rel=0.05)


def test_a_second_step_is_reported_unexplained_where_it_happens():
    """The catalogue's step disturbance is one step: a second one is reported as unexplained, with its time and size."""
    t, x = _two_sines()
    report = diagnose(_by_hand(x, 0.5 * (t >= 4.0) + 0.4 * (t >= 11.0))).report
    assert "step_disturbance" in {e["id"] for e in report["effects"]}
    steps = [entry for entry in report["unexplained"] if entry["where"].startswith("time: a step")]
    assert len(steps) == 1
    assert steps[0]["t_s"] == pytest.approx(11.0, abs=0.05)
    assert steps[0]["command_step_N"] == pytest.approx(0.4, rel=0.1)


def test_an_accepted_step_is_not_reported_again_as_unexplained():
    """A step just before the split: the training part barely sizes it, and the training fit's error on the
    held-out rows read as a second, unexplained step."""
    t, x = _two_sines()
    report = diagnose(_by_hand(x, 0.5 * (t >= 8.6)), train_fraction=0.6).report
    assert "step_disturbance" in {e["id"] for e in report["effects"]}
    assert not [entry for entry in report["unexplained"] if entry["where"].startswith("time: a step")]


def test_step_time_counts_from_the_recordings_first_sample(tmp_path):
    """A recording whose clock starts far from zero (a device or wall clock): the step's t_s is counted from
    its first sample, as the simulator counts it, in the report and in the model file."""
    t, x = _two_sines()
    recording = _by_hand(x, 0.5 * (t >= 4.0))
    start_ns = 1_765_000_000 * 10**9  # a wall clock
    channel = recording.channels["x/position_loop"]
    shifted = Recording({channel.name: Channel(channel.name, channel.t_ns + start_ns, channel.signals, channel.units)})
    result = diagnose(shifted)
    effects = {e["id"]: e for e in result.report["effects"]}
    assert effects["step_disturbance"]["parameters"]["t_s"] == pytest.approx(4.0, abs=0.05)
    path = tmp_path / "model.toml"
    path.write_text(result.model_toml())
    from workbench.model_file import read_model_file
    step = next(e for e in read_model_file(path).effects if e.name == "step_disturbance")
    assert step.parameters["t_s"] == pytest.approx(4.0, abs=0.05)
    # the residuals keep the recording's own clock, to sit beside its signals in a view
    t_residual, _ = result.residuals["nominal"]
    assert t_residual[0] > start_ns / 1e9


def test_coulomb_in_one_direction_motion_is_ambiguous_with_a_load():
    rate = 1000.0
    t = np.arange(int(12 * rate)) / rate
    v = 0.01 * (2 + np.sin(2 * np.pi * 0.37 * t) + 0.5 * np.sin(2 * np.pi * 1.1 * t + 1))  # always forward
    x = np.cumsum(v) / rate
    report = diagnose(_by_hand(x, 0.4 * np.ones_like(t))).report
    assert report["effects"] == []
    assert [sorted(entry["ids"]) for entry in report["ambiguous"]] == [["coulomb_friction", "load_force"]]


def test_a_step_in_one_direction_motion_leaves_the_friction_whole_in_the_model(tmp_path):
    """The step's free level is collinear with the Coulomb column when the motion never reverses; it is used
    for the step's size only, so the model keeps all of the friction (it had half, the rest in an unreported level)."""
    rate = 1000.0
    t = np.arange(int(12 * rate)) / rate
    v = 0.01 * (2 + np.sin(2 * np.pi * 0.37 * t) + 0.5 * np.sin(2 * np.pi * 1.1 * t + 1))  # always forward
    x = np.cumsum(v) / rate
    result = diagnose(_by_hand(x, 0.4 + 0.3 * (t >= 4.0)))
    effects = {e["id"]: e["parameters"] for e in result.report["effects"]}
    assert effects["step_disturbance"]["F_N"] == pytest.approx(-0.3, rel=0.05)
    # a spring (the position grows steadily) stood in for the step until the step came in; it is dropped then
    assert "position_spring" not in effects
    model = {e["id"]: e["parameters"] for e in result.model_effects}
    level = model.get("coulomb_friction", {}).get("Fc_N", 0.0) - model.get("load_force", {}).get("F_N", 0.0)
    assert level == pytest.approx(0.4, rel=0.05)


def test_a_foreign_delay_is_reported_as_lag_or_delay_not_as_an_effect():
    """On a foreign axis a delay and the drive's own lag act alike: the delay is named as ambiguous with it."""
    rate, delay = 1000.0, 0.004
    t, x = _two_sines(rate)
    x = x + 0.0005 * np.sin(2 * np.pi * 7.0 * t)  # content where a delay shows
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    late = lambda signal: np.interp(t + delay, t, signal)  # noqa: E731  (the drive applies the command d late)
    rng = np.random.default_rng(5)
    force = 2.0 * late(a) + 5.0 * late(v) + 0.02 * rng.standard_normal(t.size)
    position = np.round((x + 1e-6 * rng.standard_normal(t.size)) / 1e-6) * 1e-6
    report = diagnose(_recording(position, force, rate)).report
    assert report["effects"] == []
    entries = [entry for entry in report["ambiguous"] if "command_delay" in entry["ids"]]
    assert len(entries) == 1 and entries[0]["lag_s"] == pytest.approx(delay, abs=0.5 / rate)
    plain = diagnose(_by_hand(x, np.zeros_like(t))).report  # no delay: nothing beyond the hold's half sample
    assert not [entry for entry in plain["ambiguous"] if "command_delay" in entry["ids"]]


def test_a_column_the_nominal_model_already_holds_is_not_a_term():
    """On a sine the position is the acceleration scaled: a spring's slope there is mostly the refitted mass.
    Where the motion departs a little from a sine, the slope can still pass the other tests, on whatever it fits
    (on seed 1 of the blind suite it came out at 81 N/m and took a load's place); it is not accepted. On two
    sines of like size the same spring is."""
    from workbench.diagnosis.selection import _baseline, _trial
    from workbench.diagnosis.terms import Term

    for second, accepted in ((0.0001, False), (0.004, True)):  # the design holds 99.7 % and 45 % of the slope
        t = np.arange(6000) / 500.0
        x = 0.01 * np.sin(2 * np.pi * 1.2 * t) + second * np.sin(2 * np.pi * 3.1 * t)
        v = np.gradient(x, t)
        a = np.gradient(v, t)
        design = np.column_stack([a, v])
        target = 2.0 * a + 5.0 * v + 30.0 * x + 0.01 * np.random.default_rng(1).standard_normal(t.size)
        spring = Term("position_spring", x[:, None], lambda c, _: {"k_N_per_m": c[0]}, "", "")
        train = np.ones(t.size, bool)
        folds = [np.arange(t.size) // 1200 == k for k in range(5)]
        result = _trial(spring, design, [], 2, target, train, folds, 0.01, _baseline(design, target, train, folds))
        assert (result is not None) == accepted, second


def test_the_tables_look_up_ripple_at_another_force_level_is_not_a_finding():
    """The generator's null case 075 of seed 2: the run's loop answers its noise (another seed than its --sim's)
    with four times the simulation's force. The look-up table's error at that force level leaves a ripple at
    the phase period (pole pitch / 3) in the recording only; fitted as well scaled with the force command, it
    is reported as ambiguous with the look-up's ripple, not as a force ripple."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(2)[75])
    assert case.name == "075-table-null"
    report = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording).report
    assert "force_ripple" not in {e["id"] for e in report["effects"]}
    (entry,) = [a for a in report["ambiguous"] if a["ids"] == ["force_ripple", "lookup_ripple"]]
    assert entry["period_m"] == pytest.approx(0.012 / 3, rel=0.1)


def test_a_term_that_stood_in_for_a_drift_is_dropped():
    """The generator's case 001 of seed 1: a Coulomb friction beside a viscous friction that drifts by a quarter
    over the run. A spring (k about 0.07 N/m, its interval across zero, its rest position 30 mm out of a 20 mm
    travel) passed the selection on the drift; with the drift fitted beside the effects it fails, and is dropped."""
    from workbench.concealed import blind, build_case, case_specs

    spec = case_specs(1)[1]
    assert spec.name == "001-generic-coulomb_friction-outside" and spec.outside == ("friction_drift",)
    case = build_case(spec)
    report = diagnose(blind(case.recording), axis=case.axis, train_fraction=0.6).report
    assert [e["id"] for e in report["effects"]] == ["coulomb_friction"]
    assert any(entry["where"].endswith("slow drift") for entry in report["unexplained"])


def test_a_stribeck_hump_beside_a_drifting_friction_is_chosen_beside_the_drift():
    """The generator's case 005 of seed 3: a Stribeck friction (Fs 1.8 Fc) beside a viscous friction that drifts
    over the run. The drift's correlated residual left the hump's Wald statistic at 3.9 against 4.9, and the
    friction was named Coulomb; with the drift fitted as a nuisance, more terms are offered beside it, and the
    hump is named, with Fc 9.5 % and Fs 2.0 % high."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(3)[5])
    (truth,) = case.truth
    assert case.name == "005-generic-stribeck_friction-outside" and case.outside_physics == ("friction_drift",)
    report = diagnose(blind(case.recording), axis=case.axis, train_fraction=0.6).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"stribeck_friction"}
    (entry,) = report["effects"]
    for name in ("Fc_N", "Fs_N"):
        assert effects["stribeck_friction"][name] == pytest.approx(truth.command_units[name], rel=0.1)
        # Fc is the Coulomb column's, Fs that and the hump's: both have their interval (Fc had none)
        low, high = entry["ci95"][name]
        assert low < entry["parameters"][name] < high
    assert any(entry["where"].endswith("slow drift") for entry in report["unexplained"])


def test_a_load_beside_a_drifting_friction_in_one_direction_motion_is_named():
    """The generator's case 088 of seed 5: a load (5 % of the force command) in one-direction moves beside a
    friction that drifts over the run. The spring that had taken the load as its rest position stood in for the
    drift and was dropped beside it, the load with it; a ripple that passed beside the drift without the load then
    stayed, since a choice dropping it was not taken, though beside the load it fails. That choice is taken now
    too where its terms predict the held-out blocks better (the drift's ramps fitted beside them): the load is
    named."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(5)[88])
    (truth,) = case.truth
    assert case.name == "088-generic-load_force-outside" and case.outside_physics == ("friction_drift",)
    effects = {e["id"]: e["parameters"] for e in diagnose(blind(case.recording), axis=case.axis).report["effects"]}
    assert set(effects) == {"load_force"}
    assert effects["load_force"]["F_N"] == pytest.approx(truth.command_units["F_N"], rel=0.1)


def test_a_step_beside_a_drifting_friction_is_not_taken_for_a_load():
    """The generator's case 021 of seed 3: a step (8 % of the force command at 5.37 s of 15 s) beside a viscous
    friction that drifts and a flexible mode. Without the drift the selection took a load (the step's mean over the
    run); beside the drift's ramps the step replaced it. The choice between the two had been made on held-out
    blocks without the ramps, where the load, taking a share of the drift, predicted better: the step was lost.
    Judged with the ramps beside both, the step is named, within 1 % and 10 ms."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(3)[21])
    (truth,) = case.truth
    assert case.name == "021-generic-step_disturbance-outside" and "friction_drift" in case.outside_physics
    report = diagnose(blind(case.recording), axis=case.axis, train_fraction=0.6).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"step_disturbance"}
    assert effects["step_disturbance"]["F_N"] == pytest.approx(truth.command_units["F_N"], rel=0.01)
    assert effects["step_disturbance"]["t_s"] == pytest.approx(truth.command_units["t_s"], abs=0.01)
    assert any(entry["where"].endswith("slow drift") for entry in report["unexplained"])


def test_a_ripple_seen_only_at_a_sines_ends_is_found_at_its_period():
    """The generator's case 046 of seed 5: a ripple (14 % of the force command, period 1.68 mm) beside a step and a
    spring on a single sine, seen only near the stroke's two ends, where the motion is slow enough for the filter.
    The error against the period is then a comb (the number of periods between the ends is what the data fix)
    whose least is 0.6 % wide, and the spectral peak lay 21 % off. Refined within 9 % of it in steps of 0.9 %, two
    side bands (1.81 and 1.58 mm) stood in for the ripple; within 25 % in steps of 0.25 %, the one ripple is
    found, within 3 % of its period and 10 % of its amplitude."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(5)[46])
    assert case.name == "046-generic-force_ripple+step_disturbance+position_spring"
    truth = {effect.name: effect.command_units for effect in case.truth}["force_ripple"]
    report = diagnose(blind(case.recording), axis=case.axis, train_fraction=0.6).report
    ripples = [e["parameters"] for e in report["effects"] if e["id"] == "force_ripple"]
    assert len(ripples) == 1
    assert ripples[0]["period_m"] == pytest.approx(truth["period_m"], rel=0.03)
    assert ripples[0]["amplitude_N"] == pytest.approx(truth["amplitude_N"], rel=0.1)


def test_a_friction_beside_a_force_gain_is_reported_in_newtons_of_force():
    """The generator's case 051 of seed 2: a table whose drive gives 0.925 of the commanded force, and a Coulomb
    friction. The command is the force over the gain, so the friction's coefficient is in units of the command;
    reported as it was (17.6 % high, about 1/g² of the truth), and written so into the model file, the
    simulator would have applied it to the mechanics as a force. Times the gain, it is within 10 %."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(2)[51])
    truth = {effect.name: effect.parameters for effect in case.truth}
    assert set(truth) == {"force_gain", "coulomb_friction"} and case.sim_recording is not None
    diagnosis = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6)
    effects = {e["id"]: e["parameters"] for e in diagnosis.report["effects"]}
    assert effects["force_gain"]["gain"] - 1 == pytest.approx(truth["force_gain"]["gain"] - 1, rel=0.1)
    assert effects["coulomb_friction"]["Fc_N"] == pytest.approx(truth["coulomb_friction"]["Fc_N"], rel=0.1)
    assert f"Fc_N = {effects['coulomb_friction']['Fc_N']!r}" in diagnosis.model_toml()


def test_against_the_simulation_a_friction_is_sized_away_from_the_rests():
    """The generator's case 051 of seed 3: a table with a force gain of 1.15 and a Coulomb friction, on s-curves
    with dwells, against --sim. At rest the static friction holds whatever force the loop leaves, and sized with
    those rows too (most of this run's), Fc came out 14 % low and the gain 8 % low in gain − 1. Sized on the rows
    away from the rests (beyond the filter's reach of one), both are within 10 %."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(3)[51])
    truth = {effect.name: effect.parameters for effect in case.truth}
    assert set(truth) == {"force_gain", "coulomb_friction"} and case.description["experiment"] == "s-curve"
    report = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert effects["force_gain"]["gain"] - 1 == pytest.approx(truth["force_gain"]["gain"] - 1, rel=0.1)
    assert effects["coulomb_friction"]["Fc_N"] == pytest.approx(truth["coulomb_friction"]["Fc_N"], rel=0.1)


def test_against_the_simulation_a_term_too_small_once_sized_away_from_the_rests_is_no_finding():
    """The generator's case 048 of seed 7: a table with a mass change and a Coulomb friction on s-curves with
    dwells, against --sim. A step of the force was accepted on all the rows; sized away from the rests with the
    friction, it moved 0.000137 N, against a Coulomb friction of 0.016 N, and was still reported. It is dropped
    before the final fits: the two true effects alone, within 10 %."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(7)[48])
    truth = {effect.name: effect.parameters for effect in case.truth}
    assert set(truth) == {"mass_change", "coulomb_friction"} and case.description["experiment"] == "s-curve"
    report = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"mass_change", "coulomb_friction"}
    assert effects["mass_change"]["dM_kg"] == pytest.approx(truth["mass_change"]["dM_kg"], rel=0.1)
    assert effects["coulomb_friction"]["Fc_N"] == pytest.approx(truth["coulomb_friction"]["Fc_N"], rel=0.1)


def test_against_the_simulation_the_parameters_are_corrected_by_re_simulation():
    """The generator's cases 048 of seed 3 (a mass change and a Coulomb friction on a circle) and 029 of seed 0 (a
    mass change on s-curves), against --sim. The inverse dynamics gave a mass change 24 % and 2 % small (the
    table's current loops and look-up table answer the extra mass, which it does not model), the truth outside
    the 95 % interval in both. The run simulated again with the effects found, diagnosed alike, shows that shift,
    and it is subtracted: both within 10 % (0:029 within 1 %), the truth inside the interval of 0:029."""
    from workbench.concealed import blind, build_case, case_specs

    for seed, index, within in ((3, 48, 0.1), (0, 29, 0.01)):
        case = build_case(case_specs(seed)[index])
        truth = {effect.name: effect.parameters for effect in case.truth}
        diagnosis = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6)
        report = diagnosis.report
        effects = {e["id"]: e for e in report["effects"]}
        assert set(effects) == set(truth)
        change = effects["mass_change"]
        assert "found_again_last" in change["re_simulation"]
        assert change["parameters"]["dM_kg"] == pytest.approx(truth["mass_change"]["dM_kg"], rel=within)
        assert f"dM_kg = {float(change['parameters']['dM_kg'])!r}" in diagnosis.model_toml()  # the model has it too
        assert "simulated with the augmented model" in report["method"]["re_simulation_check"]
    low, high = change["ci95"]["dM_kg"]
    assert low <= truth["mass_change"]["dM_kg"] <= high


def test_an_effect_the_check_by_re_simulation_finds_made_up_is_no_finding():
    """The generator's case 083 of seed 2: a mass change alone on s-curves, against --sim. A force gain (1.039) and
    a Coulomb friction (0.005 N) were accepted beside it; in the runs simulated with them the method finds them
    again at nearly their found sizes, so the steps drive both towards none (gain 1.003, 0.0005 N). Their force
    is then under the minimum share, and they are no longer reported: the mass change alone, within 10 %."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(2)[83])
    truth = {effect.name: effect.parameters for effect in case.truth}
    assert set(truth) == {"mass_change"}
    diagnosis = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6)
    effects = {e["id"]: e["parameters"] for e in diagnosis.report["effects"]}
    assert set(effects) == {"mass_change"}
    assert effects["mass_change"]["dM_kg"] == pytest.approx(truth["mass_change"]["dM_kg"], rel=0.1)
    assert "no longer reported" in diagnosis.report["method"]["re_simulation_check"]
    assert "force_gain" not in diagnosis.model_toml() and "coulomb_friction" not in diagnosis.model_toml()


def test_the_check_by_re_simulation_changes_nothing_where_the_model_does_not_make_the_run(circle_sim):
    """A step of the check is taken only where the run simulated with the augmented model has a force command
    closer to the recording's than the simulation's is: else the model does not make the recording's run, and a
    shift found on it says nothing. A table load's diagnosis with the load made five times as large (a model that
    does not make the run) is left as it is, the check not applied; as found, it is checked."""
    import copy

    from workbench.diagnosis.analysis import _diagnosis
    from workbench.diagnosis.re_simulation import _checked_by_re_simulation

    real = simulate(SimulationSettings(experiment="circle", controller="adaptive", position_noise_m=2e-7, seed=1,
                                       effects=(Effect("load_force", {"F_N": 4.0}),)))
    found = _diagnosis(real, axis="x", sim=circle_sim, train_fraction=0.6, validate=None)
    assert [e["id"] for e in found.report["effects"]] == ["load_force"]
    report = copy.deepcopy(found.report)
    report["effects"][0]["parameters"]["F_N"] *= 5
    wrong = dataclasses.replace(found, report=report, model_effects=tuple(
        e | {"parameters": {"F_N": 5 * e["parameters"]["F_N"]}} if e["id"] == "load_force" else e
        for e in found.model_effects))
    checked = _checked_by_re_simulation(wrong, real, circle_sim, "x", 0.6).report
    assert checked["method"]["re_simulation_check"].startswith("not applied")
    assert checked["effects"][0]["parameters"] == report["effects"][0]["parameters"]
    as_found = _checked_by_re_simulation(found, real, circle_sim, "x", 0.6).report
    assert as_found["method"]["re_simulation_check"][0].isdigit()


def test_without_the_simulation_the_intervals_hold_the_estimates_at_a_lower_cutoff():
    """The generator's cases 039 of seed 5 (a Coulomb friction beside a spring, the friction drifting) and 076 of
    seed 2 (a Coulomb friction), diagnosed without --sim: the HAC interval of Fc missed the truth (Fc 3.6 % and
    4.9 % off), since the filter biases the estimate by more than its scatter. Diagnosed again at a cut-off half an
    octave lower, Fc moves; the interval joined with itself moved by that shift holds the truth, and the
    parameters stay as found."""
    from workbench.concealed import blind, build_case, case_specs
    from workbench.diagnosis.analysis import _diagnosis

    for seed, index in ((5, 39), (2, 76)):
        case = build_case(case_specs(seed)[index])
        true = {effect.name: effect.command_units for effect in case.truth}["coulomb_friction"]["Fc_N"]
        recording = blind(case.recording)
        found = {e["id"]: e for e in _diagnosis(recording, axis=case.axis, sim=None, train_fraction=0.6,
                                                 validate=None).report["effects"]}["coulomb_friction"]
        report = diagnose(recording, axis=case.axis, train_fraction=0.6).report
        checked = {e["id"]: e for e in report["effects"]}["coulomb_friction"]
        low, high = found["ci95"]["Fc_N"]
        assert not low <= true <= high
        low, high = checked["ci95"]["Fc_N"]
        assert low <= true <= high
        assert low <= checked["at_lower_cutoff"]["Fc_N"] <= high and low <= checked["parameters"]["Fc_N"] <= high
        assert checked["parameters"] == found["parameters"]
        assert "found again at a filter cut-off" in report["method"]["cutoff_check"]


def test_an_effect_not_found_at_the_lower_cutoff_keeps_its_interval_and_is_said_to(monkeypatch):
    """Where the diagnosis at the lower cut-off does not find an effect again (here made so: it finds nothing),
    the effect stays as found, its interval too, and the check says which did not widen (it had said "0 of 1
    found again: their intervals hold the estimates at both")."""
    import workbench.diagnosis.cutoff_check as cutoff_check
    from workbench.diagnosis.analysis import _diagnosis

    run = _generic_friction_run("pid", Effect("coulomb_friction", {"Fc_N": 2.0}))
    found = _diagnosis(run, axis="x", sim=None, train_fraction=0.6, validate=None)

    def at_the_lower_cutoff(*args, **kwargs):
        again = _diagnosis(*args, **kwargs)
        again.report["effects"] = []
        return again
    monkeypatch.setattr(cutoff_check, "_diagnosis", at_the_lower_cutoff)
    checked = diagnose(run, axis="x", train_fraction=0.6).report
    assert checked["effects"][0]["ci95"] == found.report["effects"][0]["ci95"]
    assert checked["effects"][0]["at_lower_cutoff"].startswith("not found again")
    assert checked["method"]["cutoff_check"].startswith("0 of 1 effect(s) found again")
    assert "the others, not found again there (or with a level reversed), keep their intervals as found" in (
        checked["method"]["cutoff_check"])


def test_an_effect_whose_interval_the_lower_cutoff_widens_across_zero_is_no_finding(monkeypatch):
    """Where the estimate at the lower cut-off lies near zero (here made so: the Coulomb level found there a
    thousandth of the recording's, beside an unchanged load), the widened interval of the level holds zero: the
    effect is no larger than its interval, so it is no longer reported nor in the model; the load stays, its
    interval as found."""
    import dataclasses

    import workbench.diagnosis.cutoff_check as cutoff_check
    from workbench.diagnosis.analysis import _diagnosis

    run = _generic_friction_run("pid", Effect("coulomb_friction", {"Fc_N": 2.0}))
    run = dataclasses.replace(run, channels={name: dataclasses.replace(
        channel, signals={key: (values + 1.5 if key == "x/force_cmd" else values)
                          for key, values in channel.signals.items()}) for name, channel in run.channels.items()})
    found = _diagnosis(run, axis="x", sim=None, train_fraction=0.6, validate=None)
    assert {e["id"] for e in found.report["effects"]} == {"coulomb_friction", "load_force"}

    def at_the_lower_cutoff(*args, **kwargs):
        again = _diagnosis(*args, **{**kwargs, "cutoff_share": 1.0})
        for entry in again.report["effects"]:
            if entry["id"] == "coulomb_friction":
                entry["parameters"] = {"Fc_N": 1e-3 * entry["parameters"]["Fc_N"]}
        return again
    monkeypatch.setattr(cutoff_check, "_diagnosis", at_the_lower_cutoff)
    checked = diagnose(run, axis="x", train_fraction=0.6)
    assert [e["id"] for e in checked.report["effects"]] == ["load_force"]
    load = checked.report["effects"][0]
    found_load = {e["id"]: e for e in found.report["effects"]}["load_force"]
    assert load["ci95"]["F_N"] == pytest.approx(found_load["ci95"]["F_N"])
    assert "no longer reported" in checked.report["method"]["cutoff_check"]
    assert "coulomb_friction" not in checked.model_toml() and "load_force" in checked.model_toml()


def test_a_coulomb_friction_is_sized_away_from_the_rests():
    """The generator's case 085 of seed 2: a Coulomb friction in one-direction moves with dwells, beside a
    friction that drifts. At the rests the static friction holds whatever force the loop leaves; sized with a
    free level at each stop, the approach and the departure still in, Fc came out 5.7 % low with the truth
    outside its interval. Sized on the rows away from the rests, within 1 % and inside it."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(2)[85])
    assert case.name == "085-generic-coulomb_friction-outside" and case.description["experiment"] == "moves-one-way"
    report = diagnose(blind(case.recording), axis=case.axis, train_fraction=0.6).report
    (effect,) = report["effects"]
    truth = case.truth[0].command_units["Fc_N"]
    assert effect["id"] == "coulomb_friction"
    assert effect["parameters"]["Fc_N"] == pytest.approx(truth, rel=0.01)
    low, high = effect["ci95"]["Fc_N"]
    assert low <= truth <= high


def test_a_spring_pulled_from_far_is_a_spring_not_a_load():
    """A spring whose rest position lies far outside the travel (0.5 m away, 20 mm travel) is mostly a constant
    force; the ambiguity check judges a term of several columns on its tested ones (the slope), the rest kept,
    so a load, which the constant already is, does not rival it."""
    t, x = _two_sines()
    report = diagnose(_by_hand(x, 20.0 * (x + 0.5))).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert report["ambiguous"] == [] and set(effects) == {"position_spring"}
    assert effects["position_spring"]["k_N_per_m"] == pytest.approx(20.0, rel=0.02)
    assert effects["position_spring"]["x0_m"] == pytest.approx(-0.5, rel=0.02)


def test_a_step_time_searched_over_the_run_is_tested_at_the_supremums_critical_value():
    """The step's time is the best of all scanned, so its statistic is their supremum. On residuals with no step
    (300 draws each of white noise and of an AR(1) with ρ = 0.6) the 99 % χ²(1) point with a Newey–West variance
    took a step 39 % and 51 % of the time; the supremum's critical value with the least-squares variance scaled
    by the autocorrelation time, 0.7 % and 4 %. A step of half the noise's RMS at 4 s of 10 s still stands out."""
    from workbench.diagnosis.terms import _change_point, _sup_wald_critical

    assert _sup_wald_critical(0.01, 0.99) == pytest.approx(14.4, abs=0.1)  # a χ²(1) point would be 6.63
    rng = np.random.default_rng(7)
    n = 1000
    t = np.arange(n) / 100.0
    v = 0.01 * np.sin(2 * np.pi * 0.3 * t)
    for rho in (0.0, 0.6):
        false = 0
        for _ in range(300):
            e = rng.standard_normal(n)
            for k in range(1, n):
                e[k] += rho * e[k - 1]
            false += _change_point(t, v, e, 1e-4) is not None
        assert false <= 18, (rho, false)  # 6 %
    e = rng.standard_normal(n) + 0.5 * (t >= 4.0)
    found = _change_point(t, v, e, 1e-4)
    assert found is not None and found[0] == pytest.approx(4.0, abs=0.3)


def test_a_mass_change_that_leaves_no_mass_or_a_gain_that_reverses_the_force_is_not_physical():
    """Against --sim, a force gain and a mass change nearly collinear can pair up in opposite directions (blind
    seed 4 case 083 gave a gain of 0.40 beside dM = −4.5 kg of a 4.3 kg axis); the simulator's catalogue has
    neither a mass ≤ 0 nor a gain ≤ 0."""
    from workbench.diagnosis.selection import _physical
    from workbench.diagnosis.terms import Term

    column = np.zeros((10, 1))
    mass = Term("mass_change", column, lambda c, _: {"dM_kg": 4.3 * c[0]}, "", "")  # in units of the 4.3 kg
    assert _physical(mass, np.array([-4.0 / 4.3])) and not _physical(mass, np.array([-4.5 / 4.3]))
    gain = Term("force_gain", column, lambda c, _: {"gain": 1.0 / (1.0 + c[0])}, "", "")
    assert _physical(gain, np.array([1.5])) and not _physical(gain, np.array([-1.2]))


def test_a_mass_change_the_simulation_shows_against_its_own_model_is_not_shared_when_the_run_lacks_it():
    """The generator's case 083 of seed 4 (a true mass change of −0.32 kg): the simulation's loop answered its
    sensor noise with 7× the recording's force and showed a mass change of −51 % against its own model. Kept as
    shared, it swamped the recording's own; sized on the simulation it raises the recording's error, so it is
    not shared, and the recording's mass change is found on the recording's rows with its sign."""
    from workbench.concealed import blind, build_case, case_specs

    spec = case_specs(4)[83]
    assert spec.name == "083-table-mass_change"
    case = build_case(spec)
    (truth,) = case.truth
    report = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6).report
    effects = {e["id"]: e for e in report["effects"]}
    assert set(effects) == {"mass_change"}
    low, high = effects["mass_change"]["ci95"]["dM_kg"]
    assert high < 0.0 and truth.parameters["dM_kg"] < 0.0
    assert effects["mass_change"]["parameters"]["dM_kg"] == pytest.approx(truth.parameters["dM_kg"], rel=0.5)
    assert "mass_change" not in {entry["id"] for entry in report["shared_with_sim"]}


def test_a_hump_that_falls_below_the_sliding_level_once_sized_is_no_stribeck_friction():
    """The generator's case 094 of seed 4: a Coulomb friction on the table's s-curve against --sim. Its hump passed
    the selection on all the rows, but sized away from the rests it fell below the sliding level (Fs 0.01842 for
    Fc 0.01862), and a Stribeck friction was reported; a term whose coefficients are no longer physical once sized
    is dropped, and the friction is a Coulomb friction."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(4)[94])
    assert case.name == "094-table-coulomb_friction"
    report = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"coulomb_friction"}
    assert effects["coulomb_friction"]["Fc_N"] == pytest.approx(case.truth[0].parameters["Fc_N"], rel=0.1)


def test_a_table_stribeck_friction_against_sim_is_sized_with_its_approach_to_the_rests():
    """The generator's case 102 of seed 7: a Stribeck friction on the table's s-curves against --sim (vs 1.2 mm/s).
    Its hump lives in the approach to a stop and the departure from it: sized away from the rests, as a Coulomb
    friction is against --sim, Fs came out 11 % low (the truth outside its interval); sized with a free level and
    ramp at each stop, as without --sim, it is within 1 %."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(7)[102])
    assert case.name == "102-table-stribeck_friction" and case.description["experiment"] == "s-curve"
    report = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6).report
    (entry,) = report["effects"]
    assert entry["id"] == "stribeck_friction"
    truth = case.truth[0].parameters
    for name in ("Fc_N", "Fs_N"):
        assert entry["parameters"][name] == pytest.approx(truth[name], rel=0.1)
        low, high = entry["ci95"][name]
        assert low < truth[name] < high


def test_a_ripple_the_simulation_shows_too_on_a_short_travel_is_not_a_finding():
    """The generator's null case 075 of seed 5: a PRBS of ±0.33 mm whose run and --sim differ in their noise. The
    table's look-up error is a smooth force along that travel, which both runs show at every period from 0.21 to
    0.46 mm. With the nominal lag refitted on the recording's rows, a ripple at 0.2 mm was accepted there, and
    reported as ambiguous with the look-up's ripple the simulation shows at its period; with the lag sized on the
    simulation's rows it is not. No effect is reported, and no ripple."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(5)[75])
    assert case.name == "075-table-null" and case.description["experiment"] == "prbs"
    report = diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording, train_fraction=0.6).report
    assert report["effects"] == []
    assert not [a for a in report["ambiguous"] if "force_ripple" in a["ids"]]


def test_a_ripple_refined_against_the_edge_of_another_ripples_band_is_its_side_band():
    """A ripple's period is refined by least squares, but not to within the spectrum's resolution of another
    ripple's: a candidate whose least error lies at the edge of that band is the other's side band (an error of
    the other's period or size leaves one), not a ripple of its own, and says so; a ripple of its own is not."""
    from workbench.diagnosis import prepare
    from workbench.diagnosis.terms import _refine_ripple, _ripple_term, _rows

    t, x = _two_sines()
    period, own_period = 5e-3, 3.5e-3
    data = prepare(_by_hand(x, 0.5 * np.sin(2 * np.pi * x / period) + 0.3 * np.sin(2 * np.pi * x / own_period)))
    rows = _rows([data], data.cutoff_hz)
    on = np.ones(rows.t.size)
    design = np.column_stack([rows.a, rows.v, rows.jerk])
    near = _ripple_term(rows, 0.95 * period, on)
    refined, pinned = _refine_ripple(near, rows, design, rows.force, on.astype(bool), on, avoid=(period,))
    assert pinned and refined.shape["period_m"] < period
    apart = _ripple_term(rows, 0.97 * own_period, on)
    refined, pinned = _refine_ripple(apart, rows, design, rows.force, on.astype(bool), on, avoid=(period,))
    assert not pinned and refined.shape["period_m"] == pytest.approx(own_period, rel=0.005)


def test_a_stribeck_hump_on_moves_is_named_by_its_robust_wald_statistic():
    """The generator's case 077 of seed 0: a Stribeck friction (Fs 1.63 Fc, 5 % of the force command) on point-to-
    point moves with their rests. The rows at rest make the residual long-correlated (n_eff 183 of 1490 rows):
    BIC in its likelihood form refused the hump, whose HAC Wald statistic is 409, and named the friction Coulomb.
    In its Wald form (HAC Wald > ln n_eff) the hump is named, with Fc and Fs within 10 %; slowing towards rest
    and speeding up from it, its two halves are not told apart."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(0)[77])
    (truth,) = case.truth
    assert case.name == "077-generic-stribeck_friction" and case.description["experiment"] == "moves"
    effects = {e["id"]: e["parameters"] for e in diagnose(blind(case.recording), axis=case.axis).report["effects"]}
    assert set(effects) == {"stribeck_friction"}
    for name in ("Fc_N", "Fs_N"):
        assert effects["stribeck_friction"][name] == pytest.approx(truth.command_units[name], rel=0.1)


def _noisy_cascade_triangle(**effects):
    """A triangle under a stiff cascade loop (tests/cascade_axis.py, written apart from workbench's simulators)
    at 2.5 kHz with a 0.65 µm noisy, 1 µm encoder: the command answers the noise, which at the default 50 Hz
    cut-off made a Coulomb friction of 7 % out of the viscous one (near-collinear on constant-speed passes)."""
    import cascade_axis

    reference = cascade_axis.triangle(0.02, 2.9, 2500.0, 12.0)
    return cascade_axis.record(reference, rate=2500.0, mass=10.0, viscous=7.0, gain=0.125, lag=0.8e-3,
                               bandwidth_hz=10.0, resolution=1e-6, noise=0.65e-6, seed=1, **effects)


def test_the_noise_a_stiff_loop_answers_is_filtered_out_before_it_reads_as_friction(capsys):
    from replay.diagnose_command import _summary

    report = diagnose(_noisy_cascade_triangle()).report
    assert report["effects"] == []
    assert report["method"]["cutoff_hz"] < 40 and report["method"]["nyquist_cutoff_hz"] == 50.0
    _summary(report)  # the command says so
    assert "note: filter cut-off lowered from 50 to" in capsys.readouterr().out
    # the noise the command answers: 0.65 µm white at 2.5 kHz and the encoder's 1 µm steps (1/√12)
    density = math.sqrt((0.65e-6**2 + 1e-12 / 12) / 1250)
    assert report["method"]["answered_position_noise_m_per_sqrt_hz"] == pytest.approx(density, rel=0.1)
    assert report["nominal"]["moving_mass_kg"] == pytest.approx(10.0 / 0.125, rel=0.02)
    assert report["nominal"]["viscous_friction_N_s_per_m"] == pytest.approx(7.0 / 0.125, rel=0.05)


@pytest.mark.parametrize("effect, name, key, truth", [
    ({"load": 0.1}, "load_force", "F_N", -0.1 / 0.125),  # the command overcomes the load: −F
    pytest.param({"coulomb": 0.05}, "coulomb_friction", "Fc_N", 0.05 / 0.125, marks=pytest.mark.xfail(
        strict=True, reason="Fc 0.495 for 0.4: the noise the loop answers at the lowered 27.5 Hz cut-off still takes "
                            "6 % off the viscous friction, which the near-collinear Coulomb column (a triangle) "
                            "takes up (without the noise: 0.377); the sign at the rows gave 0.365 only because its "
                            "own error (0.276 without the noise) cancelled the noise's (docs/diagnosis.md, Limits)"))])
def test_an_effect_under_a_noisy_stiff_loop_is_found_alone_and_sized(effect, name, key, truth):
    effects = {e["id"]: e["parameters"] for e in diagnose(_noisy_cascade_triangle(**effect)).report["effects"]}
    assert set(effects) == {name}
    assert effects[name][key] == pytest.approx(truth, rel=0.1)


def test_noise_the_command_does_not_answer_leaves_the_cutoff():
    t, x = _two_sines()
    report = diagnose(_by_hand(x, 0.0)).report
    assert report["method"]["cutoff_hz"] == report["method"]["nyquist_cutoff_hz"] == 50.0
    # 1 µm noise and 1 µm steps at 1 kHz: 4.6e-8 m/√Hz, which the command (a function of the true motion) ignores
    assert report["method"]["answered_position_noise_m_per_sqrt_hz"] < 0.1 * math.sqrt((1e-12 + 1e-12 / 12) / 500)


#: point-to-point moves with rests (11.2 s), the reference of the cascade axis's tests
_MOVES = ([0.02, -0.01, 0.025, 0.0, 0.03, -0.015, 0.01, 0.0] * 2, 0.4, 0.3)


def _cascade_moves(rate=1000.0, gain=2.0, **effects):
    """``(recording, reference)``: the moves of :data:`_MOVES` under the cascade loop of tests/cascade_axis.py, a
    3 kg axis whose drive gives ``gain`` N per unit of command, with ``effects`` (cascade_axis.record's)."""
    import cascade_axis

    reference = cascade_axis.moves(*_MOVES, rate)
    return cascade_axis.record(reference, rate=rate, mass=3.0, viscous=20.0, gain=gain, lag=0.3e-3, bandwidth_hz=15.0,
                               resolution=0.5e-6, noise=0.3e-6, seed=2, **effects), reference


@pytest.mark.parametrize("rate", [1000.0, 8000.0])
@pytest.mark.parametrize("effect, name, truth", [
    ({}, None, {}),
    ({"coulomb": 0.4}, "coulomb_friction", {"Fc_N": 0.2}),
    ({"load": -0.5}, "load_force", {"F_N": 0.25}),
    ({"spring": 40.0, "rest": 0.005}, "position_spring", {"k_N_per_m": 20.0, "x0_m": 0.005}),
    ({"ripple": 0.3, "pitch": 3e-3, "phase": 1.0}, "force_ripple", {"amplitude_N": 0.15, "period_m": 3e-3}),
    ({"step": 0.6, "step_time": 5.3}, "step_disturbance", {"F_N": -0.3, "t_s": 5.3})])
def test_each_effect_under_an_independent_cascade_loop_is_found_alone_and_sized(rate, effect, name, truth):
    """Point-to-point moves with rests under the cascade loop of tests/cascade_axis.py (a drive of gain 2: the
    truth in units of the command is half the force), diagnosed without --sim: the effect alone, within the
    issue's tolerances (magnitudes 10 %, a period 3 %, a rest position 10 % of the travel)."""
    recording, reference = _cascade_moves(rate, **effect)
    report = diagnose(recording).report
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == ({name} if name else set())
    for key, value in truth.items():
        tolerance = {"period_m": 0.03 * value, "x0_m": 0.1 * np.ptp(reference), "t_s": 0.05}.get(key, 0.1 * abs(value))
        assert effects[name][key] == pytest.approx(value, abs=tolerance)
    assert report["nominal"]["moving_mass_kg"] == pytest.approx(3.0 / 2.0, rel=0.05)


@pytest.mark.parametrize("friction, name, truth", [
    ({"coulomb": 0.3, "static": 0.6, "stribeck_speed": 0.015}, "stribeck_friction", {"Fc_N": 0.15, "Fs_N": 0.3}),
    ({"coulomb": 0.3}, "coulomb_friction", {"Fc_N": 0.15})])
def test_friction_at_reversals_without_rests_is_named_and_sized(friction, name, truth):
    """A multisine (reversals without rests) under the cascade loop of tests/cascade_axis.py, Karnopp friction
    of a drive of gain 2: seen as the force is, a Stribeck friction is named (at the rows its hump's halves,
    slowing and speeding, had differed and it was named Coulomb) and a Coulomb friction is not named Stribeck,
    each within 10 %."""
    import cascade_axis

    reference = cascade_axis.multisine([4e-3, 3e-3, 5e-3, 2e-3], [0.4, 1.1, 2.3, 0.7], [0, 1, 2, 3], 1000.0, 15.0)
    recording = cascade_axis.record(reference, rate=1000.0, mass=2.0, viscous=15.0, gain=2.0, lag=0.3e-3,
                                    bandwidth_hz=10.0, resolution=0.5e-6, noise=0.3e-6, seed=3, **friction)
    effects = {e["id"]: e["parameters"] for e in diagnose(recording).report["effects"]}
    assert set(effects) == {name}
    for key, value in truth.items():
        assert effects[name][key] == pytest.approx(value, rel=0.1)


def test_a_step_chosen_before_a_spring_is_placed_again_beside_it():
    """A spring and a step of about the same share (15 % of the force) on moves under the cascade loop of
    tests/cascade_axis.py: the step, chosen first, had been placed on the spring's force (at 6.44 s, its size
    44 % low, the spring's rest position 2.8 mm off); placed again beside the spring, both within the issue's
    tolerances."""
    import cascade_axis

    reference = cascade_axis.moves(np.random.default_rng(5).uniform(-0.03, 0.03, 16), 0.5, 0.3, 1000.0)
    recording = cascade_axis.record(reference, rate=1000.0, mass=2.0, viscous=15.0, gain=1.5, lag=0.3e-3,
                                    bandwidth_hz=10.0, spring=7.5, rest=0.005, step=0.11, step_time=7.0)
    effects = {e["id"]: e["parameters"] for e in diagnose(recording).report["effects"]}
    assert set(effects) == {"position_spring", "step_disturbance"}
    assert effects["step_disturbance"]["t_s"] == pytest.approx(7.0, abs=0.05)
    assert effects["step_disturbance"]["F_N"] == pytest.approx(-0.11 / 1.5, rel=0.1)
    assert effects["position_spring"]["k_N_per_m"] == pytest.approx(7.5 / 1.5, rel=0.1)
    assert effects["position_spring"]["x0_m"] == pytest.approx(0.005, abs=0.1 * np.ptp(reference))


@pytest.mark.parametrize("effect", [{"coulomb": 0.4}, {"load": 0.4}, {"coulomb": 0.4, "load": 0.3}])
def test_a_friction_and_a_load_in_one_direction_motion_are_reported_ambiguous(effect):
    """Moves all in +x (unequal steps) under the cascade loop of tests/cascade_axis.py: a friction's sliding level
    and a load make the same force in motion, and at the stops the static friction holds whatever force the loop
    left, so nothing tells them apart (the issue's own example). Before, the split was guessed: a Coulomb friction
    of 0.2 (in command units) alone came out a friction of 0.107 and a load of 0.097, with no word of doubt."""
    import cascade_axis

    reference = cascade_axis.moves(np.cumsum(np.random.default_rng(1).uniform(0.003, 0.009, 14)), 0.4, 0.3, 1000.0)
    recording = cascade_axis.record(reference, rate=1000.0, mass=3.0, viscous=20.0, gain=2.0, lag=0.3e-3,
                                    bandwidth_hz=15.0, resolution=0.5e-6, noise=0.3e-6, seed=2, **effect)
    report = diagnose(recording).report
    assert not {"coulomb_friction", "load_force"} & {e["id"] for e in report["effects"]}
    assert ["load_force", "coulomb_friction"] in [group["ids"] for group in report["ambiguous"]]


def test_a_force_that_comes_with_the_first_motion_is_no_step():
    """The generator's case 007 of seed 6: a Stribeck friction in one-direction motion under PID with feed-forward,
    from a rest where no force is held. The force the motion needs comes with the first motion and stays, held at
    every stop by the static friction: a step at the first motion fitted it, and a step of −0.32 at 0.22 s was
    reported. Scanned from the first motion on, no step is; the level is a load or a friction's, which one-direction
    motion does not tell apart."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(6)[7])
    assert case.name == "007-generic-stribeck_friction-outside" and case.description["experiment"] == "moves-one-way"
    report = diagnose(blind(case.recording), axis=case.axis).report
    assert "step_disturbance" not in {e["id"] for e in report["effects"]}
    assert {"load_force", "coulomb_friction"} in [set(group["ids"]) for group in report["ambiguous"]]


def test_a_stops_overshoot_leaves_a_one_direction_friction_ambiguous_with_a_load():
    """The generator's case 005 of seed 4: a one-way Stribeck friction (5 % of the force command) beside a friction
    that drifts, whose stops overshoot back past the velocity floor. Taken from that overshoot, the direction held
    at some stops was −1 among the +1, so the force held at rest no longer made up a constant with the sliding
    level, and the friction was named a load. Taken from the last move (beyond five floors), it does: the load
    and a friction's level are reported ambiguous, as one-direction motion leaves them."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(4)[5])
    assert case.name == "005-generic-stribeck_friction-outside" and case.description["experiment"] == "moves-one-way"
    report = diagnose(blind(case.recording), axis=case.axis).report
    assert "load_force" not in {e["id"] for e in report["effects"]}
    assert {"load_force", "coulomb_friction"} in [set(group["ids"]) for group in report["ambiguous"]]


def test_a_friction_is_sized_on_the_motion_with_a_free_level_at_each_stop():
    """The generator's case 005 of seed 1: a Stribeck friction in back-and-forth moves with dwells under PID,
    beside a viscous friction that drifts by a third. At each stop the static friction holds whatever force the
    loop's integrator leaves, and that keeps changing; sized with the force held there one level per direction,
    Fc came out 19.6 % high. With a free level and ramp at each stop in the final fit, Fc and Fs are within 10 %."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(1)[5])
    assert case.name == "005-generic-stribeck_friction-outside" and case.description["experiment"] == "moves"
    report = diagnose(blind(case.recording), axis=case.axis, train_fraction=0.6).report
    effects = {e["id"]: e for e in report["effects"]}
    assert set(effects) == {"stribeck_friction"}
    truth = case.truth[0].command_units
    for key in ("Fc_N", "Fs_N"):
        assert effects["stribeck_friction"]["parameters"][key] == pytest.approx(truth[key], rel=0.1), key
    low, high = effects["stribeck_friction"]["ci95"]["vs_m_s"]
    assert low <= effects["stribeck_friction"]["parameters"]["vs_m_s"] <= high


def _one_way_stribeck_within_10_percent(seed: int, index: int, name: str):
    """The diagnosis of the generator's case ``index`` of ``seed`` (``name``, a Stribeck friction alone in
    one-direction moves), checked to name that friction alone with Fc and Fs within 10 % (command units)."""
    from workbench.concealed import blind, build_case, case_specs

    case = build_case(case_specs(seed)[index])
    assert case.name == name and case.description["experiment"] == "moves-one-way"
    result = diagnose(blind(case.recording), axis=case.axis, train_fraction=0.6)
    effects = {e["id"]: e["parameters"] for e in result.report["effects"]}
    assert set(effects) == {"stribeck_friction"}
    truth = case.truth[0].command_units
    for key in ("Fc_N", "Fs_N"):
        assert effects["stribeck_friction"][key] == pytest.approx(truth[key], rel=0.1), key
    return result


def test_a_load_in_the_stead_of_a_one_direction_friction_is_left_to_the_friction():
    """The generator's case 077 of seed 1: a Stribeck friction in one-direction moves. A load is accepted beside
    it and reported ambiguous with the friction (both make one constant there), and the split between the two
    rested on the force at the stops: Fc came out 28 % low, Fs 17 % low. The load is the friction's level, not a
    second constant beside it: left to the friction, Fc and Fs are within 10 %, and the ambiguity is still said."""
    result = _one_way_stribeck_within_10_percent(1, 77, "077-generic-stribeck_friction")
    groups = [group for group in result.report["ambiguous"] if group["ids"] == ["load_force", "coulomb_friction"]]
    assert len(groups) == 1 and groups[0]["chosen_for_fit"] == "coulomb_friction"
    assert "load_force" not in {e["id"] for e in result.model_effects}


def test_a_load_with_a_stribeck_hump_beside_it_in_one_direction_motion_is_a_friction():
    """The generator's case 007 of seed 6: a Stribeck friction (Fs 1.8 Fc) in one-direction moves, beside a lightly
    damped mode. Its sliding level and a constant load are one constant there, so a load was chosen for the fit
    and nothing was named. The hump near rest is friction, which a load does not make: tried in the load's
    stead, the friction and its hump pass, and the level is still said to be ambiguous with a load."""
    result = _one_way_stribeck_within_10_percent(6, 7, "007-generic-stribeck_friction-outside")
    assert any(set(group["ids"]) == {"load_force", "coulomb_friction"} for group in result.report["ambiguous"])
    assert result.report["fit"]["augmented"]["test"] > result.report["fit"]["nominal"]["test"] + 15


def _with_holes(recording, lost):
    """``recording`` without the samples where ``lost`` (bool, one per sample) is set: packets lost in capture."""
    channel = recording.channel("x/position_loop")
    kept = ~lost
    signals = {key: np.asarray(values)[kept] for key, values in channel.signals.items()}
    return Recording({channel.name: Channel(channel.name, channel.t_ns[kept], signals, channel.units)})


def test_samples_lost_in_capture_are_filled_and_long_holes_left_out(capsys):
    """Holes in the stamps (1 % of the samples lost at random, and outages of 200 and 10 samples): read as if the
    samples were evenly spaced, they made the refitted mass 35 % low and a false ripple of a null run. Filled in by
    interpolation, with the rows near the long holes left out, the diagnosis is that of the whole recording."""
    whole, reference = _cascade_moves(coulomb=0.4)
    lost = np.random.default_rng(0).random(reference.size) < 0.01
    lost[3000:3200] = lost[7000:7010] = True
    report = diagnose(_with_holes(whole, lost)).report
    assert report["method"]["filled_samples"] == np.count_nonzero(lost)
    assert report["method"]["rows_left_out_near_holes"] > 20  # about 0.2 s and the filter's reach, both holes
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"coulomb_friction"}
    assert effects["coulomb_friction"]["Fc_N"] == pytest.approx(0.2, rel=0.1)
    assert report["nominal"]["moving_mass_kg"] == pytest.approx(1.5, rel=0.02)
    from replay.diagnose_command import _summary

    _summary(report)  # the command says so
    assert f"note: {np.count_nonzero(lost)} samples lost in capture" in capsys.readouterr().out


def test_holes_that_leave_too_few_rows_are_refused():
    import cascade_axis

    reference = cascade_axis.moves([0.02, 0.0] * 3 + [0.02], 0.4, 0.3, 1000.0)  # 4.9 s
    whole = cascade_axis.record(reference, rate=1000.0, mass=3.0, viscous=20.0, gain=2.0, seed=2)
    lost = np.zeros(reference.size, bool)
    lost[1900:4700] = True  # 2100 samples left, 210 rows; 190 once the rows near the hole are left out
    with pytest.raises(InputError, match="rows are left once the holes in its time stamps are left out"):
        diagnose(_with_holes(whole, lost))
    lost[1500:4700] = True
    with pytest.raises(InputError, match=r"1700 samples with holes in its time stamps\) is too short"):
        diagnose(_with_holes(whole, lost))


def test_a_command_that_pushes_against_the_positions_direction_is_diagnosed_reversed():
    """A drive whose positive command pushes towards negative positions (an encoder that counts the other way):
    the refitted mass came out −1.5 kg, the Coulomb friction's column had to be negative to fit, and it was refused
    as unphysical (a false ripple was found in its stead). Reversed, the diagnosis is that of the same axis with
    the encoder the right way round."""
    reversed_ = diagnose(_cascade_moves(gain=-2.0, coulomb=0.4)[0])
    upright = diagnose(_cascade_moves(gain=2.0, coulomb=0.4)[0]).report
    report = reversed_.report
    assert report["nominal"]["command_direction"] == -1.0 and upright["nominal"]["command_direction"] == 1.0
    assert report["nominal"]["moving_mass_kg"] == pytest.approx(upright["nominal"]["moving_mass_kg"], rel=1e-6)
    assert [e["id"] for e in report["effects"]] == ["coulomb_friction"]
    assert report["effects"][0]["parameters"]["Fc_N"] == pytest.approx(0.2, rel=0.1)
    assert "units of the reversed command" in reversed_.model_toml()


def test_position_and_command_on_two_topics_are_joined_on_the_positions_stamps():
    """A recording from another tool: the encoder's position and the drive's command on two channels with stamps
    of their own (the command's 0.4 ms later and at half the rate). The command is interpolated onto the
    position's stamps, and the diagnosis is that of the one-channel recording."""
    whole, _ = _cascade_moves(coulomb=0.4)
    channel = whole.channel("x/position_loop")
    encoder = Channel("encoder", channel.t_ns, {"x/pos": channel["x/pos"]}, {"x/pos": "m"})
    command = Channel("drive", channel.t_ns[::2] + 400_000, {"x/force_cmd": channel["x/force_cmd"][::2]},
                      {"x/force_cmd": "N"})
    report = diagnose(Recording({"encoder": encoder, "drive": command})).report
    assert report["method"]["channel"] == "encoder+drive"
    effects = {e["id"]: e["parameters"] for e in report["effects"]}
    assert set(effects) == {"coulomb_friction"}
    assert effects["coulomb_friction"]["Fc_N"] == pytest.approx(0.2, rel=0.1)
    assert report["nominal"]["moving_mass_kg"] == pytest.approx(1.5, rel=0.05)
    apart = Channel("drive", channel.t_ns + 10**11, {"x/force_cmd": channel["x/force_cmd"]}, {"x/force_cmd": "N"})
    with pytest.raises(InputError, match="share 0 instants"):
        diagnose(Recording({"encoder": encoder, "drive": apart}))


def _as_json_mcap(recording, path, *, position_scale=1.0, units=None):
    """``recording``'s channels written by the mcap library (not ours) as JSON messages on topics ``/axis/...``,
    the positions times ``position_scale``, with the channel metadata ``units`` (JSON text) when given."""
    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        for name, channel in recording.channels.items():
            topic = writer.register_channel(topic=f"/{name}", message_encoding="json", schema_id=0,
                                            metadata={"units": units} if units else {})
            columns = {key.split("/", 1)[1]: np.asarray(values, float) * (position_scale if key.endswith("/pos") else 1)
                       for key, values in channel.signals.items()}
            for row, t in enumerate(channel.t_ns):
                message = {key: float(values[row]) for key, values in columns.items()}
                writer.add_message(topic, log_time=int(t), publish_time=int(t), data=json.dumps(message).encode())
        writer.finish()


def test_a_json_recording_of_another_writer_is_diagnosed_in_its_declared_units(tmp_path, capsys):
    """Point-to-point moves under the cascade loop with a Coulomb friction, written as JSON by the mcap library: in
    m, and in mm with the unit declared, the same friction (0.2 in units of the command); a position in a unit
    that is no length is refused."""
    from workbench.cli import main

    recording, _ = _cascade_moves(coulomb=0.4)
    found, masses = {}, {}
    for name, scale, units in (("m", 1.0, None), ("mm", 1e3, '{"pos": "mm"}')):
        _as_json_mcap(recording, tmp_path / f"{name}.mcap", position_scale=scale, units=units)
        assert main(["diagnose", str(tmp_path / f"{name}.mcap"), "--json", str(tmp_path / f"{name}.json")]) == 0
        report = json.loads((tmp_path / f"{name}.json").read_text())
        found[name] = {e["id"]: e["parameters"] for e in report["effects"]}
        masses[name] = report["nominal"]["moving_mass_kg"]
    assert set(found["m"]) == set(found["mm"]) == {"coulomb_friction"}
    assert masses["mm"] == pytest.approx(masses["m"], rel=1e-6) and masses["m"] == pytest.approx(1.5, rel=0.05)
    assert found["mm"]["coulomb_friction"]["Fc_N"] == pytest.approx(found["m"]["coulomb_friction"]["Fc_N"], rel=1e-6)
    assert found["m"]["coulomb_friction"]["Fc_N"] == pytest.approx(0.2, rel=0.1)
    _as_json_mcap(recording, tmp_path / "deg.mcap", units='{"pos": "deg"}')
    capsys.readouterr()
    assert main(["diagnose", str(tmp_path / "deg.mcap"), "--json", str(tmp_path / "deg.json")]) == 2
    assert "x/pos is in 'deg'; the diagnosis needs a length" in capsys.readouterr().err
    assert not (tmp_path / "deg.json").exists()


def test_the_compiled_spatial_spectrum_is_the_least_squares_one():
    """The ripple's spectrum against numpy's complex exponentials: the samples whose ripple frequency the
    filter passes, |Σ r e^(−2πi x/p)|² over their count."""
    from workbench.diagnosis.terms import _spectrum

    rng = np.random.default_rng(4)
    x, r, speed = np.cumsum(rng.normal(size=3000)) * 1e-5, rng.normal(size=3000), np.abs(rng.normal(size=3000)) * 0.05
    periods = np.geomspace(1e-4, 1e-2, 50)
    visible = speed[None, :] < 20.0 * periods[:, None]
    expected = np.abs((np.exp(-2j * np.pi * x[None, :] / periods[:, None]) * visible) @ r) ** 2 / visible.sum(axis=1)
    np.testing.assert_allclose(_spectrum(x, r, speed, periods, 20.0), expected, rtol=1e-10)


@pytest.mark.parametrize("deficient", [False, True])
def test_a_trial_beside_a_fixed_design_has_the_error_of_the_whole_fit(deficient):
    """The error of a shape's trial columns beside a fixed design, projected off its range, equals that of
    numpy's least squares over all the columns, also where the design's columns are dependent and where a trial
    column nearly lies in their range."""
    from workbench.diagnosis.regression import _BesideFixed

    rng = np.random.default_rng(5)
    design = rng.normal(size=(2000, 8)) * np.geomspace(1e-3, 1e3, 8)
    if deficient:
        design[:, -1] = 2 * design[:, 0] - design[:, 1]
    target = rng.normal(size=2000)
    beside = _BesideFixed(design, target)
    for trial in (rng.normal(size=(2000, 2)), np.column_stack([design[:, 2] + 1e-4 * rng.normal(size=2000),
                                                               rng.normal(size=2000)])):
        whole = np.column_stack([design, trial])
        residual = target - whole @ np.linalg.lstsq(whole, target, rcond=None)[0]
        assert beside.ssr_with(trial) == pytest.approx(float(residual @ residual), rel=1e-9)
