"""Recursive least squares with forgetting (eqs. 13-17, 34-35) as pure updates over explicit state.

Model (causal ARX, one sample of delay, the ZOH discretisation of eq. 44):
``s(t) = −a1 s(t−1) − a2 s(t−2) + b0 f(t−1) + b1 f(t−2) + e(t)``, θ = (a1, a2, b0, b1),
φ(t) = (−s(t−1), −s(t−2), f(t−1), f(t−2)). The paper identifies with s in mm and f in N.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = [
    "rls_update",
    "rls_update_into",
    "relative_change",
    "ARX_GROUPS",
    "arx_regressor",
    "zoh_double_integrator",
    "RlsTrajectory",
    "rls_batch",
]


@njit(cache=True)
def rls_update(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, y: float, rho: float) -> float:
    """One RLS step with forgetting factor ρ, in place; returns the a-priori prediction error.

    ``e = y − φᵀθ``, ``K = Pφ / (ρ + φᵀPφ)``, ``θ ← θ + K e``, ``P ← (P − K φᵀ P) / ρ``.

    Parameters
    ----------
    theta : (n,) estimate θ̂(t−1), overwritten by θ̂(t).
    P : (n, n) covariance P(t−1), overwritten by P(t) (kept symmetric).
    phi : (n,) regressor φ(t).
    y : measured output s(t).
    rho : forgetting factor in (0, 1].
    """
    return rls_update_into(theta, P, phi, y, rho, np.empty(theta.shape[0]))


@njit(cache=True)
def rls_update_into(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, y: float, rho: float,
                    P_phi: np.ndarray) -> float:
    """:func:`rls_update` with its scratch vector Pφ (n,) given, so that it allocates nothing."""
    n = theta.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += P[i, j] * phi[j]
        P_phi[i] = acc
    denominator = rho
    error = y
    for i in range(n):
        denominator += phi[i] * P_phi[i]
        error -= phi[i] * theta[i]
    if not denominator > 0.0:
        # P has lost its definiteness: long without excitation (a run without noise at rest) it winds up by 1/ρ a
        # step until rounding leaves φᵀPφ ≤ −ρ; the estimate is held rather than divided by zero
        return error
    for i in range(n):
        theta[i] += P_phi[i] / denominator * error
    for i in range(n):
        for j in range(i, n):
            value = (P[i, j] - P_phi[i] * P_phi[j] / denominator) / rho
            P[i, j] = value
            P[j, i] = value
    return error


@njit(cache=True)
def relative_change(theta_new: np.ndarray, theta_old: np.ndarray, groups: np.ndarray) -> float:
    """Largest relative change of a parameter in one sample (eq. 17), robust to near-zero parameters.

    Each change |θ̂_i(t) − θ̂_i(t−1)| is divided by the largest |θ̂_j(t−1)| of the polynomial it
    belongs to (``groups`` (n,) ints: 0 for A, 1 for B), not by its own |θ̂_i(t−1)|: with the
    current-loop lag b0 of the ZOH model is near zero and its own relative change means nothing.
    Returns inf if a whole polynomial is zero.
    """
    largest = 0.0
    for i in range(theta_new.shape[0]):
        scale = 0.0
        for j in range(theta_old.shape[0]):
            if groups[j] == groups[i]:
                scale = max(scale, abs(theta_old[j]))
        if scale == 0.0:
            return math.inf
        largest = max(largest, abs(theta_new[i] - theta_old[i]) / scale)
    return largest


#: Polynomial of each ARX parameter (a1, a2 in A; b0, b1 in B), for :func:`relative_change`.
ARX_GROUPS = np.array([0, 0, 1, 1])


@njit(cache=True)
def arx_regressor(s_1: float, s_2: float, f_1: float, f_2: float, out: np.ndarray) -> None:
    """Fill ``out`` with φ(t) = (−s(t−1), −s(t−2), f(t−1), f(t−2))."""
    out[0] = -s_1
    out[1] = -s_2
    out[2] = f_1
    out[3] = f_2


def zoh_double_integrator(
    mass_kg: float, friction_N_s_per_m: float, period_s: float, *, gain: float = 1000.0
) -> np.ndarray:
    """θ = (a1, a2, b0, b1) of the ZOH discretisation of K / (M s² + B s) (eq. 44).

    ``gain`` K = 1000 turns metres into millimetres, so θ relates force in N to position in mm.
    """
    if mass_kg <= 0 or period_s <= 0 or friction_N_s_per_m < 0:
        raise ValueError(
            "mass_kg and period_s must be > 0 and friction_N_s_per_m >= 0, got "
            f"{mass_kg!r}, {period_s!r}, {friction_N_s_per_m!r}"
        )
    if friction_N_s_per_m == 0.0:
        b0 = gain * period_s**2 / (2 * mass_kg)
        return np.array([-2.0, 1.0, b0, b0])
    pole = math.exp(-friction_N_s_per_m * period_s / mass_kg)
    k = gain / friction_N_s_per_m
    tau = mass_kg / friction_N_s_per_m
    b0 = k * (period_s - tau * (1 - pole))
    b1 = k * (tau * (1 - pole) - period_s * pole)
    return np.array([-(1 + pole), pole, b0, b1])


@dataclass(frozen=True)
class RlsTrajectory:
    """θ̂(t), P(t) and a-priori errors of an RLS run: shapes (N, n), (N, n, n), (N,)."""

    theta: np.ndarray
    P: np.ndarray
    errors: np.ndarray


def rls_batch(
    regressors: np.ndarray, outputs: np.ndarray, *, rho: float, theta0: np.ndarray, P0: np.ndarray
) -> RlsTrajectory:
    """Run :func:`rls_update` over ``regressors`` (N, n) and ``outputs`` (N,); the same code as online."""
    regressors = np.ascontiguousarray(regressors, dtype=float)
    outputs = np.ascontiguousarray(outputs, dtype=float)
    if regressors.ndim != 2 or outputs.shape != (regressors.shape[0],):
        raise ValueError(
            f"regressors must be (N, n) and outputs (N,), got {regressors.shape} and {outputs.shape}"
        )
    if not (0.0 < rho <= 1.0):
        raise ValueError(f"rho must be in (0, 1], got {rho!r}")
    return RlsTrajectory(*_rls_loop(regressors, outputs, rho, np.array(theta0, float), np.array(P0, float)))


@njit(cache=True)
def _rls_loop(regressors, outputs, rho, theta, P):
    count, n = regressors.shape
    thetas = np.empty((count, n))
    covariances = np.empty((count, n, n))
    errors = np.empty(count)
    for t in range(count):
        errors[t] = rls_update(theta, P, regressors[t], outputs[t], rho)
        thetas[t] = theta
        covariances[t] = P
    return thetas, covariances, errors
