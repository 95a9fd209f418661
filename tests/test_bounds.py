"""The paper's convergence bounds (eqs. 36–43) against measured errors, and the persistent-excitation test."""
import json

import numpy as np
import pytest

from replay.arx_data import arx_data
from replay.bounds import (MAX_POINTS, convergence_report, effective_theta, failing_intervals, monte_carlo,
                           paper_bound, window_eigenvalues)
from workbench.simulation import SimulationSettings, simulate

SEEDS = 100


def test_window_eigenvalues_equal_a_direct_computation_even_with_large_offsets():
    generator = np.random.default_rng(1)
    phi = generator.normal(size=(600, 4)) * [1e-3, 1e-3, 10.0, 10.0] + [-20.0, -20.0, 0.0, 0.0]
    low, high = window_eigenvalues(phi, 50)
    assert low.shape == high.shape == (551,)
    for k in (0, 123, 550):
        values = np.linalg.eigvalsh(phi[k:k + 50].T @ phi[k:k + 50] / 50)
        assert low[k] == pytest.approx(values[0], rel=1e-6) and high[k] == pytest.approx(values[-1], rel=1e-12)
    strided, _ = window_eigenvalues(phi, 50, stride=7)
    np.testing.assert_allclose(strided, low[::7], rtol=1e-9)


def test_failing_windows_merge_into_the_spans_they_cover():
    t = np.arange(20) * 0.1
    failing = np.zeros(20 - 5 + 1, bool)
    failing[[0, 1, 2, 9]] = True
    assert failing_intervals(t, failing, 5) == [[0.0, pytest.approx(0.6)], [pytest.approx(0.9), pytest.approx(1.3)]]
    assert failing_intervals(t, np.zeros(16, bool), 5) == []


def test_paper_bound_is_eq_43_written_out():
    alpha, N, rho, p0, M0, sigma2 = 2e-4, 150, 0.99, 20.0, 1e-4, 4e-6
    t = 300
    by_hand = (2 / alpha**2 * rho ** (2 * (t - N + 1)) * (1 - rho) ** 2 * (1 / p0) ** 2 * M0
               + 2 * 4 * (1 - rho) * sigma2 / (alpha * rho ** (N - 1)))
    assert paper_bound(np.array([t]), alpha=alpha, N=N, rho=rho, p0=p0, M0=M0, sigma_v2=sigma2)[0] == pytest.approx(by_hand)


@pytest.fixture(scope="module")
def prbs_monte_carlo():
    # φ from the noise-free position, output from the encoder with 2 µm white noise: the premises of
    # eq. 40 (v white, independent of φ) hold; see docs/replay.md, "Convergence bounds".
    return monte_carlo(SEEDS, axis="x", duration_s=3.0, position_noise_m=2e-6, rho=0.99, p0=20.0,
                       regressors="true_position")


def test_on_prbs_the_paper_bound_lies_above_the_monte_carlo_mean_square_error(prbs_monte_carlo):
    result = prbs_monte_carlo
    assert result.seeds >= 100
    assert result.alpha > 0 and result.beta >= result.alpha and result.N >= 4
    assert np.all(result.mean_square_error < result.bound)


def test_on_prbs_the_asymptotic_value_is_within_20_percent_of_the_steady_error(prbs_monte_carlo):
    result = prbs_monte_carlo
    assert abs(result.residual_autocorrelation[0]) < 0.1  # v white: the premise holds
    assert abs(result.asymptotic / result.steady_error - 1.0) < 0.2


def test_with_the_encoder_rows_the_noise_is_coloured_and_the_bound_still_holds():
    # the online identifier's rows: encoder noise n enters as A(q)·n, coloured (lag-1 near −2/3) and
    # correlated with φ; eq. 43 is loose enough to hold all the same
    result = monte_carlo(30, axis="x", duration_s=3.0, position_noise_m=2e-6, regressors="encoder")
    assert result.residual_autocorrelation[0] < -0.3
    assert np.all(result.mean_square_error < result.bound)


def test_effective_theta_differs_from_the_nominal_zoh_model():
    recording = simulate(SimulationSettings(experiment="prbs", controller="pid", duration_s=0.1))
    nominal = np.asarray(recording.metadata["true_theta"]["x"])
    effective = effective_theta("x")
    assert effective[0] + effective[1] == pytest.approx(-1.0, abs=1e-3)  # a1 + a2 ≈ −1: the pole at 1 stays
    assert effective[2] + effective[3] == pytest.approx(nominal[2] + nominal[3], rel=0.05)  # about the same gain
    assert effective[2] < 0.6 * nominal[2]  # the current-loop lag moves weight from b0 to b1


def test_a_prbs_report_holds_its_bound_and_is_json():
    recording = simulate(SimulationSettings(experiment="prbs", controller="pid", duration_s=3.0, position_noise_m=2e-6, seed=7))
    data = arx_data(recording, "x")
    report = convergence_report(data, rho=0.99, p0=20.0, true_theta=effective_theta("x"))
    json.dumps(report)
    assert report["persistent_excitation"] and report["failing_intervals_s"] == []
    assert report["alpha"] > 0 and report["asymptotic"] > 0
    assert 0 < len(report["bound"]["t_s"]) <= MAX_POINTS
    assert report["measured_error"]["t_s"] == report["bound"]["t_s"]
    assert np.all(np.array(report["measured_error"]["value"]) < np.array(report["bound"]["value"]))
    assert not report["premises"]["white"]  # encoder rows: the report says the noise is coloured


@pytest.fixture(scope="module")
def square():
    return simulate(SimulationSettings(experiment="square", controller="adaptive", position_noise_m=2e-7, seed=0))


@pytest.mark.parametrize("axis", ["x", "y"])
def test_on_the_square_wave_excitation_fails_between_steps_and_no_bound_is_given(square, axis):
    report = convergence_report(arx_data(square, axis), rho=0.99, p0=20.0)
    json.dumps(report)
    assert report["persistent_excitation"] is False
    assert report["alpha"] is None and report["bound"] is None and report["asymptotic"] is None
    assert any("persistent-excitation" in note for note in report["notes"])
    steps = square.metadata["step_times_s"]  # 0, 1.5, 3.0, 4.5, 6.0, 7.5
    end = float(arx_data(square, axis).t_s[-1])
    intervals = report["failing_intervals_s"]
    assert len(intervals) == len(steps)
    for k, (start, stop) in enumerate(intervals):
        following = steps[k + 1] if k + 1 < len(steps) else end
        assert steps[k] < start < steps[k] + 0.3  # the dwell starts once the step has settled ...
        assert following - 0.01 <= stop <= following + 0.1  # ... and lasts until the next step moves the axis


def test_bad_settings_are_refused_by_name():
    data = arx_data(simulate(SimulationSettings(experiment="prbs", controller="pid", duration_s=0.5)), "x")
    with pytest.raises(ValueError, match="rho"):
        convergence_report(data, rho=1.5, p0=20.0)
    with pytest.raises(ValueError, match="p0"):
        convergence_report(data, rho=0.99, p0=0.0)
    with pytest.raises(ValueError, match="regressors"):
        monte_carlo(1, regressors="velocity")
