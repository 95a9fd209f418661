"""The simulated table: integration accuracy, determinism and the paper's reported behaviour."""
import numpy as np
import pytest

from workbench.metrics import summarize
from workbench.parameters import default_table, x_axis, y_axis
from workbench.simulation import SimulationSettings, simulate


@pytest.fixture(scope="module")
def adaptive_square():
    return simulate(SimulationSettings(experiment="square", controller="adaptive"))


@pytest.fixture(scope="module")
def pid_square():
    return simulate(SimulationSettings(experiment="square", controller="pid"))


@pytest.mark.parametrize("controller, duration", [("pid", 3.0), ("adaptive", 1.5)])
def test_halving_the_integration_step_moves_true_positions_below_0_05_um(controller, duration):
    """Quantisation and noise off. Under adaptive control only up to the first burst: there the guard's
    accept/refuse decision is discrete, and a nanometre can flip it (the closed loop, not the integrator)."""
    base = SimulationSettings(experiment="square", controller=controller, duration_s=duration, quantize=False)
    coarse = simulate(base)
    fine = simulate(SimulationSettings(experiment="square", controller=controller, duration_s=duration,
                                       quantize=False, substeps=2 * base.substeps))
    for axis in "xy":
        difference = np.max(np.abs(coarse.signal(f"{axis}/pos_true") - fine.signal(f"{axis}/pos_true")))
        assert difference < 0.05e-6, f"{axis}: halving the step moved the position by {difference * 1e6:.4f} µm"


def test_same_seed_gives_bit_identical_results():
    settings = SimulationSettings(experiment="prbs", controller="adaptive", duration_s=2.0, position_noise_m=0.2e-6, seed=5)
    first, second = simulate(settings), simulate(settings)
    for name, channel in first.channels.items():
        for key, values in channel.signals.items():
            assert np.array_equal(values, second.channel(name)[key], equal_nan=True), key
    other = simulate(SimulationSettings(experiment="prbs", controller="adaptive", duration_s=2.0,
                                        position_noise_m=0.2e-6, seed=6))
    assert not np.array_equal(first.signal("x/pos"), other.signal("x/pos"))


def test_identification_converges_within_2_5_s_under_pid(pid_square):
    summary = summarize(pid_square)
    for axis in "xy":
        assert summary["axes"][axis]["converged_at_s"] is not None
        assert summary["axes"][axis]["converged_at_s"] <= 2.5


def test_adaptive_square_wave_static_error_within_the_papers_bounds(adaptive_square):
    summary = summarize(adaptive_square)["axes"]
    assert summary["x"]["steady_state_error_um"] <= 2.0
    assert summary["y"]["steady_state_error_um"] <= 2.5
    for axis in "xy":
        assert summary[axis]["switched_to_adaptive_at_s"] is not None


def test_pid_has_clearly_larger_static_error_or_overshoot(adaptive_square, pid_square):
    adaptive, pid = summarize(adaptive_square)["axes"], summarize(pid_square)["axes"]
    for axis in "xy":
        larger_error = pid[axis]["steady_state_error_um"] >= 3 * max(adaptive[axis]["steady_state_error_um"], 1.0)
        larger_overshoot = pid[axis]["overshoot_percent"] >= adaptive[axis]["overshoot_percent"] + 10
        assert larger_error or larger_overshoot, (axis, pid[axis], adaptive[axis])


def test_every_square_step_saturates_the_force(pid_square):
    """A 20 mm step through the paper's poles asks for several times the force the axis can give."""
    summary = summarize(pid_square)["axes"]
    for axis in "xy":
        assert all(duration > 10.0 for duration in summary[axis]["saturation_ms_per_step"])
    assert x_axis().force_limit_N == pytest.approx(48.2, abs=0.1)
    assert y_axis().force_limit_N == pytest.approx(56.7, abs=0.1)


def test_commanded_force_is_bounded_and_currents_never_reverse(adaptive_square):
    for axis, limit in (("x", x_axis().force_limit_N), ("y", y_axis().force_limit_N)):
        assert np.max(np.abs(adaptive_square.signal(f"{axis}/force_cmd"))) <= limit
        for phase in "abc":
            assert np.min(adaptive_square.signal(f"{axis}/i_{phase}")) >= 0.0
            assert np.max(np.abs(adaptive_square.signal(f"{axis}/v_{phase}"))) <= 48.0


def test_covariance_winds_up_at_rest_and_the_guard_keeps_the_loop_safe(adaptive_square):
    """Plain RLS (ρ = 0.99) winds P up while the axis rests; the estimate bursts at the next step."""
    channel = adaptive_square.channel("x/adaptation")
    t = channel.t_s
    trace = channel["x/p_00"] + channel["x/p_11"] + channel["x/p_22"] + channel["x/p_33"]
    dwell_start, dwell_end = np.searchsorted(t, [1.7, 2.999])
    assert trace[dwell_end] > 1e3 * trace[dwell_start], "P did not wind up during the dwell"
    a1 = channel["x/a1"]
    a2 = channel["x/a2"]
    radius = np.abs(np.array([np.roots([1, p, q]) for p, q in zip(a1, a2)])).max(axis=1)
    after_step = (t >= 3.0) & (t < 3.1)
    assert radius[after_step].max() > 1.01, "no burst after the dwell"
    guard = channel["x/guard"]
    assert np.any(guard[after_step] != 0), "the guard did not trip during the burst"
    # the controller in use never came from a refused estimate: R, S, T are frozen while it trips
    tripped = np.flatnonzero(guard != 0)
    for name in ("x/r1", "x/s0", "x/t0"):
        assert np.all(channel[name][tripped] == channel[name][tripped - 1])
    summary = summarize(adaptive_square)["axes"]["x"]
    assert summary["steady_state_error_um"] <= 2.0


def test_velocity_step_reaches_98_percent_in_0_15_s_without_overshoot():
    summary = summarize(simulate(SimulationSettings(experiment="speed-step", controller="pid")))["axes"]
    for axis in "xy":
        assert summary[axis]["rise_time_98_s"] == pytest.approx(0.15, abs=0.03), summary[axis]
        assert summary[axis]["velocity_overshoot_percent"] < 1.0, summary[axis]


def test_the_15_N_disturbance_on_the_s_curve_is_compensated_by_adaptive_control_only():
    """Adaptive: back within ±5 µm for good within 0.5 s (the paper); PID: never within the dwell."""
    from workbench.effects import Effect
    disturbance = (Effect("step_disturbance", {"F_N": 15.0, "t_s": 4.4}),)
    pid = summarize(simulate(SimulationSettings(experiment="s-curve", controller="pid", effects=disturbance)))
    adaptive = summarize(simulate(SimulationSettings(experiment="s-curve", controller="adaptive", effects=disturbance)))
    assert pid["axes"]["x"]["disturbance_recovery_s"] is None
    assert adaptive["axes"]["x"]["disturbance_recovery_s"] <= 0.5


def test_15_N_cannot_be_held_just_past_a_segment_boundary():
    """Why the S-curve dwells at 21 mm, not 20 mm: right after the boundary at 20 mm even the exact
    inverse, with the 5 A limit, falls short of −15 N, so no controller holds 15 N there (a ±11 µm
    limit cycle across the boundary); 1 mm from every boundary the force is there."""
    from workbench.excitation import _table_and_exact_forces, build_force_to_current_table

    axis = default_table().x
    table = build_force_to_current_table(axis)
    positions = np.array([20.01e-3, 20.05e-3, 20.09e-3, 21.0e-3, 19.0e-3])
    produced = _table_and_exact_forces(positions, np.array([-15.0]), axis.pole_pitch_m, axis.inductance_swing_H,
                                       table.force_max_N, np.asarray(table.currents), axis.current_limit_A)[1, :, 0]
    assert np.all(produced[:3] > -14.95), produced
    assert np.allclose(produced[3:], -15.0, atol=1e-9), produced


def test_a_run_with_its_own_reference_shapes_is_rebuilt_from_its_file(tmp_path):
    """The closed-loop re-simulation of a diagnosis rebuilds the run from the recording's metadata: a reference
    shape that is not the default (another s-curve) must come back from the MCAP file, not the default's."""
    from loggers.mcap_reader import read_recording
    from loggers.mcap_writer import write_recording
    from workbench.experiments import ExperimentSettings
    from workbench.simulation import run_from_metadata

    shape = ExperimentSettings(s_curve_distance_m=8e-3, s_curve_move_s=0.7, s_curve_start_s=1.0,
                               s_curve_startup_step=False)
    settings = SimulationSettings(experiment="s-curve", controller="pid", duration_s=3.0, seed=4, experiment_settings=shape)
    write_recording(simulate(settings), tmp_path / "run.mcap")
    rebuilt, table, controllers = run_from_metadata(read_recording(tmp_path / "run.mcap").metadata)
    assert rebuilt.experiment_settings == shape
    again = simulate(rebuilt, table=table, controllers=controllers)
    np.testing.assert_array_equal(again.signal("x/force_cmd"), simulate(settings).signal("x/force_cmd"))
