"""The Diophantine solver against TEST-VECTORS.md, python-control and the paper's closed form (eqs. 26-28)."""
import numpy as np
import pytest

from workbench.design import GUARD_COMMON_FACTOR, GUARD_NOT_FINITE, GUARD_OK, GUARD_STATIC_GAIN, GUARD_UNSTABLE_MODEL, design_rst, design_rst_from_theta

H = 0.5  # G(s) = 1/(s(s+1)) under a zero-order hold, exact coefficients (TEST-VECTORS.md)
A = np.array([1.0, -(1 + np.exp(-H)), np.exp(-H)])
B = np.array([H - 1 + np.exp(-H), 1 - np.exp(-H) - H * np.exp(-H)])
_OMEGA_H, _ZETA = 1.0 * H, 0.7
AM = np.array([1.0, -2 * np.exp(-_ZETA * _OMEGA_H) * np.cos(_OMEGA_H * np.sqrt(1 - _ZETA**2)), np.exp(-2 * _ZETA * _OMEGA_H)])


def _poles_equal(actual, expected, tolerance=1e-5):
    actual = np.sort_complex(np.asarray(actual, complex))
    expected = np.sort_complex(np.asarray(expected, complex))
    assert actual.shape == expected.shape
    # match as multisets: greedy nearest neighbour
    remaining = list(expected)
    for root in actual:
        distances = [abs(root - other) for other in remaining]
        index = int(np.argmin(distances))
        assert distances[index] < tolerance, f"pole {root} not in {expected}"
        remaining.pop(index)


@pytest.mark.parametrize("options, R, S, T", [
    (dict(cancel_zeros=True), [1, 0.846742], [2.685158, -1.032054], [1.653104, 0]),
    (dict(), [1, 0.111105], [1.642216, -0.747070], [0.895146, 0]),
    (dict(integral=True), np.polymul([1, -1], [1, 0.509448]), [7.289951, -9.820329, 3.425524], [0.895146, 0, 0]),
    (dict(A0=[1, 0, 0]), [1, 0.286052, 0.148135], [0, 1.891201, -0.996055], None),
])
def test_reproduces_every_rst_design_of_the_test_vectors(options, R, S, T):
    design = design_rst(A, B, AM, **options)
    np.testing.assert_allclose(design.R, R, atol=1.5e-6)
    np.testing.assert_allclose(design.S, S, atol=1.5e-6)
    if T is not None:
        np.testing.assert_allclose(design.T, T, atol=1.5e-6)
    A0 = options.get("A0", [1.0, 0.0, 0.0] if options.get("integral") else ([1.0] if options.get("cancel_zeros") else [1.0, 0.0]))
    expected = np.concatenate([np.roots(AM), np.roots(A0) if len(A0) > 1 else []])
    if options.get("cancel_zeros"):
        expected = np.concatenate([expected, np.roots(B)])
    _poles_equal(design.closed_loop_poles(A, B), expected)


def test_process_and_poles_match_the_test_vectors():
    np.testing.assert_allclose(A, [1, -1.606531, 0.606531], atol=1e-6)
    np.testing.assert_allclose(B, [0.106531, 0.090204], atol=1e-6)
    np.testing.assert_allclose(AM, [1, -1.320479, 0.496585], atol=1e-6)


def test_static_gains_of_the_test_vectors():
    plain = design_rst(A, B, AM)
    load_gain = np.polyval(np.polymul(B, plain.R), 1) / np.polyval(np.polyadd(np.polymul(A, plain.R), np.polymul(B, plain.S)), 1)
    assert load_gain == pytest.approx(1.241256, abs=1e-5)
    reference_gain = np.polyval(np.polymul(B, plain.T), 1) / np.polyval(np.polyadd(np.polymul(A, plain.R), np.polymul(B, plain.S)), 1)
    assert reference_gain == pytest.approx(1.0)
    integral = design_rst(A, B, AM, integral=True)
    assert np.polyval(integral.R, 1) == pytest.approx(0.0, abs=1e-12)


def test_no_integrator_design_equals_state_feedback_from_python_control():
    """TEST-VECTORS row 4: equals place(A, B, roots(Am)) with a deadbeat observer."""
    control = pytest.importorskip("control")
    system = control.ss(control.tf(B, A, 1.0))
    gain = control.place(system.A, system.B, np.roots(AM))
    closed = np.linalg.eigvals(system.A - system.B @ gain)
    design = design_rst(A, B, AM, A0=[1, 0, 0])
    _poles_equal(design.closed_loop_poles(A, B), np.concatenate([closed, [0, 0]]))


def _paper_closed_form(a1, a2, b0, b1, am1, am2, a0):
    """Eqs. 26-28 (Åström & Wittenmark, Example 3.1): r1, s0, s1 for A0 = q + a0."""
    d = b1**2 - a1 * b0 * b1 + a2 * b0**2
    r1 = (a0 * am2 * b0**2 + (a2 - am2 - a0 * am1) * b0 * b1 + (a0 + am1 - a1) * b1**2) / d
    s0 = (b1 * (a0 * am1 - a2 - am1 * a1 + a1**2 + am2 - a1 * a0) + b0 * (am1 * a2 - a1 * a2 - a0 * am2 + a0 * a2)) / d
    s1 = (b1 * (a1 * a2 - am1 * a2 + a0 * am2 - a0 * a2) + b0 * (a2 * am2 - a2**2 - a0 * am2 * a1 + a0 * am1 * a2)) / d
    return r1, s0, s1


def test_general_solver_matches_the_papers_closed_form_on_random_coprime_plants():
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 200:
        a1, a2, b0, b1 = rng.uniform(-2, 2, 4)
        am1, am2, a0 = rng.uniform(-1, 1, 3)
        resultant = b1**2 - a1 * b0 * b1 + a2 * b0**2
        if abs(resultant) < 0.05:
            continue
        design = design_rst([1, a1, a2], [b0, b1], [1, am1, am2], A0=[1, a0])
        np.testing.assert_allclose([design.R[1], design.S[0], design.S[1]],
                                   _paper_closed_form(a1, a2, b0, b1, am1, am2, a0), rtol=1e-8, atol=1e-8)
        _poles_equal(design.closed_loop_poles(np.array([1, a1, a2]), np.array([b0, b1])),
                     np.concatenate([np.roots([1, am1, am2]), [-a0]]), tolerance=1e-6)
        checked += 1


def test_common_factor_is_refused():
    with pytest.raises(ValueError, match="common factor"):
        design_rst([1, -1.5, 0.5], [1, -1], AM)  # A = (q-1)(q-0.5), B = q-1


@pytest.mark.parametrize("theta, reason", [
    ([np.nan, 1.0, 1e-4, 1e-4], GUARD_NOT_FINITE),
    ([-2.0, 1.0, 1e-4, -1e-4 + 1e-9], GUARD_STATIC_GAIN),   # B(1) ≈ 0
    ([-2.0, 1.0, -1e-4, -1e-4], GUARD_STATIC_GAIN),         # B(1) of the wrong sign
    ([-1.9, 0.9, 1e-4, -0.9e-4 - 1e-4 * 0.5], GUARD_STATIC_GAIN),
    ([-1.5, 0.5, 1e-4, -0.5e-4 * 1.0001], GUARD_COMMON_FACTOR),  # B's zero at A's root 0.5
    ([-2.05, 1.05, 1e-4, 1e-4], GUARD_UNSTABLE_MODEL),
    ([-1.99, 0.99, 2e-4, 4e-4], GUARD_OK),
])
def test_guard_refuses_ill_conditioned_estimates(theta, reason):
    am = np.array([1.0, -1.93, 0.938])
    a0 = np.array([1.0, 0.0, 0.0])
    _, _, _, code = design_rst_from_theta(np.array(theta, float), am, a0, True, 1.0, 1e-3, 0.05, 1.01)
    assert code == reason
