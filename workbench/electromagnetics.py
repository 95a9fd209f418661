"""Phase inductance, its slope and the phase force law of one LSRM axis (the physics brief §2, see docs/parameters.md).

Positions in m, currents in A, inductances in H, forces in N. Phase k (0, 1, 2 for a, b, c)
of an axis with pole pitch p has ``α_k = 2π x / p − 2π k / 3``; 0 m is phase a aligned.
``L_k = L_mean + LΔ cos α_k``, ``dL_k/dx = −(2π LΔ/p) sin α_k``, ``f_k = ½ i_k² dL_k/dx``.
All functions are compiled with numba; the plant evaluates sin α_a and cos α_a once per RK4 step,
moves them to its stages with :func:`rotate_angle`, takes the three phases from
:func:`phase_sin_cos_from_a` and uses the ``*_from_angle`` forms; the rest of the code the scalar forms.
"""
from __future__ import annotations

import math

from numba import njit

__all__ = [
    "PHASE_COUNT",
    "phase_angle",
    "phase_a_sin_cos",
    "phase_sin_cos_from_a",
    "rotate_angle",
    "SERIES_ANGLE_LIMIT",
    "inductance_from_angle",
    "inductance_slope_from_angle",
    "inductance",
    "inductance_slope",
    "phase_force",
    "current_for_force",
]

PHASE_COUNT = 3
_SIN_SHIFT = math.sin(2.0 * math.pi / 3.0)
_COS_SHIFT = math.cos(2.0 * math.pi / 3.0)


@njit(cache=True, inline="always")
def phase_angle(x: float, phase: int, pitch: float) -> float:
    """Electrical angle α_k of phase ``phase`` (0, 1, 2) at position ``x``, in rad."""
    return 2.0 * math.pi * x / pitch - 2.0 * math.pi * phase / 3.0


@njit(cache=True, inline="always")
def phase_a_sin_cos(x: float, pitch: float) -> tuple:
    """(sin α_a, cos α_a) at x."""
    alpha = 2.0 * math.pi * x / pitch
    return math.sin(alpha), math.cos(alpha)


@njit(cache=True, inline="always")
def phase_sin_cos_from_a(sin_a: float, cos_a: float) -> tuple:
    """(sin α_a, sin α_b, sin α_c, cos α_a, cos α_b, cos α_c) from phase a's, by rotating −2π/3 twice."""
    sin_b = sin_a * _COS_SHIFT - cos_a * _SIN_SHIFT
    cos_b = cos_a * _COS_SHIFT + sin_a * _SIN_SHIFT
    sin_c = sin_b * _COS_SHIFT - cos_b * _SIN_SHIFT
    cos_c = cos_b * _COS_SHIFT + sin_b * _SIN_SHIFT
    return sin_a, sin_b, sin_c, cos_a, cos_b, cos_c


#: Largest |δ| (rad) for which :func:`rotate_angle` uses its series; beyond, it calls sin and cos.
SERIES_ANGLE_LIMIT = 0.05
# Taylor coefficients of sin δ = δ (1 + S1 δ² + … + S4 δ⁸) and cos δ = 1 + C1 δ² + … + C4 δ⁸.
_S1, _S2, _S3, _S4 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0
_C1, _C2, _C3, _C4 = -1.0 / 2.0, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0


@njit(cache=True, inline="always")
def rotate_angle(sin_alpha: float, cos_alpha: float, delta: float) -> tuple:
    """(sin(α + δ), cos(α + δ)) from sin α and cos α, by the angle-addition theorem.

    For |δ| ≤ SERIES_ANGLE_LIMIT, sin δ and cos δ come from their Taylor series, whose first
    neglected terms (|δ|¹¹/11!, δ¹⁰/10!) stay below 3e-20: the result equals a direct evaluation
    up to rounding, without calling the maths library. The plant moves the angle of its RK4 stages
    this way (a stage moves the mover by micrometres, |δ| ~ 1e-3 rad).
    """
    if abs(delta) <= SERIES_ANGLE_LIMIT:
        z = delta * delta
        z2 = z * z
        sin_delta = delta + delta * z * ((_S1 + z * _S2) + z2 * (_S3 + z * _S4))
        cos_delta = 1.0 + z * ((_C1 + z * _C2) + z2 * (_C3 + z * _C4))
    else:
        sin_delta = math.sin(delta)
        cos_delta = math.cos(delta)
    return sin_alpha * cos_delta + cos_alpha * sin_delta, cos_alpha * cos_delta - sin_alpha * sin_delta


@njit(cache=True, inline="always")
def inductance_from_angle(cos_alpha: float, l_mean: float, l_swing: float) -> float:
    """L_k = L_mean + LΔ cos α_k, in H (eq. 3)."""
    return l_mean + l_swing * cos_alpha


@njit(cache=True, inline="always")
def inductance_slope_from_angle(sin_alpha: float, pitch: float, l_swing: float) -> float:
    """dL_k/dx = −(2π LΔ / p) sin α_k, in H/m."""
    return -2.0 * math.pi * l_swing / pitch * sin_alpha


@njit(cache=True)
def inductance(x: float, phase: int, pitch: float, l_mean: float, l_swing: float) -> float:
    """L_k(x) in H."""
    return inductance_from_angle(math.cos(phase_angle(x, phase, pitch)), l_mean, l_swing)


@njit(cache=True)
def inductance_slope(x: float, phase: int, pitch: float, l_swing: float) -> float:
    """dL_k/dx at x, in H/m."""
    return inductance_slope_from_angle(math.sin(phase_angle(x, phase, pitch)), pitch, l_swing)


@njit(cache=True)
def phase_force(x: float, current: float, phase: int, pitch: float, l_swing: float) -> float:
    """f_k = ½ i² dL_k/dx = −(π LΔ i² / p) sin α_k, in N: quadratic in current, pulls towards alignment."""
    return 0.5 * current * current * inductance_slope(x, phase, pitch, l_swing)


@njit(cache=True)
def current_for_force(x: float, force: float, phase: int, pitch: float, l_swing: float) -> float:
    """Exact inverse of :func:`phase_force`: the current giving ``force``, in A.

    Returns +inf where the phase gives no force (sin α_k = 0) and NaN where it cannot give a
    force of this sign.
    """
    slope = inductance_slope(x, phase, pitch, l_swing)
    if force == 0.0:
        return 0.0
    if slope == 0.0:
        return math.inf
    ratio = 2.0 * force / slope
    if ratio < 0.0:
        return math.nan
    return math.sqrt(ratio)
