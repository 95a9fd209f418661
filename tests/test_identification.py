"""RLS with forgetting against filterpy's fading-memory Kalman filter (TEST-VECTORS.md)."""
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from workbench.identification import (ARX_GROUPS, arx_regressor, relative_change, rls_batch, rls_update,
                                      zoh_double_integrator)

THETA_TRUE = np.array([-1.606531, 0.606531, 0.106531, 0.090204])


def _excited_arx_data(count, seed, noise=0.05):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=count)
    y = np.zeros(count)
    phi = np.zeros((count, 4))
    for t in range(2, count):
        phi[t] = (-y[t - 1], -y[t - 2], u[t - 1], u[t - 2])
        y[t] = phi[t] @ THETA_TRUE + noise * rng.normal()
    return phi[2:], y[2:]


def test_rls_equals_filterpy_fading_memory_kalman_filter():
    rho, p0 = 0.99, 20.0
    phi, y = _excited_arx_data(3000, seed=1)
    trajectory = rls_batch(phi, y, rho=rho, theta0=np.zeros(4), P0=p0 * np.eye(4))
    kf = KalmanFilter(dim_x=4, dim_z=1)
    kf.x = np.zeros((4, 1))
    kf.P = p0 * np.eye(4)
    kf.F = np.eye(4)
    kf.Q = np.zeros((4, 4))
    kf.R = np.eye(1)
    kf.alpha = 1 / np.sqrt(rho)
    worst_theta = worst_P = 0.0
    for t in range(len(y)):
        kf.predict()
        kf.update(np.array([[y[t]]]), H=phi[t].reshape(1, 4))
        worst_theta = max(worst_theta, np.max(np.abs(kf.x[:, 0] - trajectory.theta[t])) / np.max(np.abs(kf.x)))
        worst_P = max(worst_P, np.max(np.abs(kf.P - trajectory.P[t])) / np.max(np.abs(kf.P)))
    assert worst_theta <= 1e-10, f"theta differs from filterpy by {worst_theta:.2e} of its largest element"
    assert worst_P <= 1e-10, f"P differs from filterpy by {worst_P:.2e} of its largest element"


def test_rls_steady_state_error_matches_the_asymptotic_value():
    """TEST-VECTORS: E||θ̂ − θ||² ≈ 6.4e−4 over 200 runs; (1−ρ)/(1+ρ) σ² tr(R_φ⁻¹) ≈ 6.6e−4."""
    errors = []
    for seed in range(200):
        phi, y = _excited_arx_data(3000, seed=100 + seed)
        trajectory = rls_batch(phi, y, rho=0.99, theta0=np.zeros(4), P0=20 * np.eye(4))
        errors.append(np.sum((trajectory.theta[-1] - THETA_TRUE) ** 2))
    assert np.mean(errors) == pytest.approx(6.4e-4, rel=0.2)


def test_rls_update_keeps_P_symmetric_positive_definite():
    phi, y = _excited_arx_data(500, seed=3)
    theta, P = np.zeros(4), 20 * np.eye(4)
    for t in range(len(y)):
        rls_update(theta, P, phi[t], y[t], 0.99)
        assert np.array_equal(P, P.T)
        assert np.all(np.linalg.eigvalsh(P) > 0)


def test_rls_holds_its_estimate_when_P_has_lost_its_definiteness():
    """A run without noise at rest winds P up by 1/ρ a step until rounding leaves φᵀPφ ≤ −ρ (a table run under
    the adaptive controller without noise divided by zero there): the step is skipped, not divided by zero."""
    theta, P = np.array([1.0, 2.0, 3.0, 4.0]), -np.eye(4)
    phi = np.array([1.0, 0.0, 0.0, 0.0])  # φᵀPφ = −1 = −ρ
    error = rls_update(theta, P, phi, 5.0, 1.0)
    assert error == 4.0
    np.testing.assert_array_equal(theta, [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(P, -np.eye(4))


def test_causal_regressor_convention():
    """s(t) = −a1 s(t−1) − a2 s(t−2) + b0 f(t−1) + b1 f(t−2): φ(t) holds only the past."""
    out = np.zeros(4)
    arx_regressor(2.0, 3.0, 5.0, 7.0, out)
    assert out.tolist() == [-2.0, -3.0, 5.0, 7.0]
    theta = zoh_double_integrator(1.0, 0.0, 0.001)
    # a unit force pulse at t−1 moves a resting mass by b0 at t: ZOH of K/(M s²) gives K T²/(2M)
    assert theta[2] == pytest.approx(1000 * 1e-6 / 2)


def test_zoh_model_matches_python_control():
    control = pytest.importorskip("control")
    mass, friction, period = 1.5, 10.0, 1e-3
    discrete = control.c2d(control.tf([1000.0], [mass, friction, 0.0]), period, "zoh")
    numerator = np.ravel(discrete.num[0][0])
    denominator = np.ravel(discrete.den[0][0])
    numerator, denominator = numerator / denominator[0], denominator / denominator[0]
    theta = zoh_double_integrator(mass, friction, period)
    np.testing.assert_allclose(theta[:2], denominator[1:], rtol=1e-9)
    np.testing.assert_allclose(theta[2:], numerator[-2:], rtol=1e-7)


def test_relative_change_scales_by_the_polynomial():
    old = np.array([-2.0, 1.0, 1e-6, 1e-3])
    new = np.array([-2.0, 1.0, 2e-6, 1e-3])
    # b0 doubles, but against the size of B that is a 0.1 % change
    assert relative_change(new, old, ARX_GROUPS) == pytest.approx(1e-3)
    assert relative_change(old, np.zeros(4), ARX_GROUPS) == np.inf


def test_rls_batch_rejects_bad_shapes_and_rho():
    with pytest.raises(ValueError, match="regressors"):
        rls_batch(np.zeros(4), np.zeros(4), rho=0.99, theta0=np.zeros(4), P0=np.eye(4))
    with pytest.raises(ValueError, match="rho"):
        rls_batch(np.zeros((3, 4)), np.zeros(3), rho=1.5, theta0=np.zeros(4), P0=np.eye(4))
