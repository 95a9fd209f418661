"""Pole-placement design of RST controllers: a Sylvester-matrix Diophantine solver (eqs. 18-31).

Polynomials are in the forward shift q, as 1-D coefficient arrays with the highest power first
(numpy.polyval order). The control law is ``R(q) u = T(q) u_c − S(q) y`` with deg S, deg T ≤ deg R,
so the same arrays, padded to deg R + 1, are its coefficients in z⁻¹ (the paper's form).
All kernels are compiled with numba so the adaptive loop can redesign every sample.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = [
    "solve_diophantine",
    "RstDesign",
    "design_rst",
    "design_rst_from_theta",
    "design_problem",
    "GUARD_OK",
    "GUARD_NOT_FINITE",
    "GUARD_STATIC_GAIN",
    "GUARD_COMMON_FACTOR",
    "GUARD_UNSOLVABLE",
    "GUARD_UNSTABLE_MODEL",
    "GUARD_REASONS",
]

GUARD_OK = 0
GUARD_NOT_FINITE = 1
GUARD_STATIC_GAIN = 2
GUARD_COMMON_FACTOR = 3
GUARD_UNSOLVABLE = 4
GUARD_UNSTABLE_MODEL = 5
GUARD_REASONS = {
    GUARD_OK: "ok",
    GUARD_NOT_FINITE: "estimate not finite",
    GUARD_STATIC_GAIN: "B(1) near zero or of the wrong sign",
    GUARD_COMMON_FACTOR: "A and B have a near-common factor",
    GUARD_UNSOLVABLE: "Diophantine equation singular",
    GUARD_UNSTABLE_MODEL: "A has a root outside the unit circle",
}


@njit(cache=True)
def _add_shifted(target: np.ndarray, column: int, poly: np.ndarray, shift: int, matrix: np.ndarray) -> None:
    """Write ``poly · q^shift`` into ``matrix[:, column]`` (rows = coefficients of the target degree)."""
    top = target.shape[0] - 1
    degree = poly.shape[0] - 1
    for i in range(poly.shape[0]):
        power = degree - i + shift
        matrix[top - power, column] += poly[i]


@njit(cache=True)
def solve_diophantine(A: np.ndarray, B: np.ndarray, Ac: np.ndarray) -> tuple:
    """Minimal-degree solution of ``A R + B S = Ac`` with R monic.

    Parameters
    ----------
    A : (n+1,) monic, degree n. B : (m+1,), m < n. Ac : (D+1,) monic, D ≥ 2n − 1.

    Returns
    -------
    R : (D−n+1,) monic. S : (n,) degree n − 1.
    ``(R, S, ok)``: ``ok`` is False when the Sylvester matrix is singular (A, B not coprime).
    """
    n = A.shape[0] - 1
    D = Ac.shape[0] - 1
    r_degree = D - n
    unknowns = r_degree + n
    matrix = np.zeros((D + 1, unknowns))
    for k in range(r_degree):
        _add_shifted(Ac, k, A, r_degree - 1 - k, matrix)
    for j in range(n):
        _add_shifted(Ac, r_degree + j, B, n - 1 - j, matrix)
    rhs = Ac.copy()
    leading = np.zeros((D + 1, 1))
    _add_shifted(Ac, 0, A, r_degree, leading)
    rhs -= leading[:, 0]
    system = matrix[1:, :]
    R = np.zeros(r_degree + 1)
    R[0] = 1.0
    S = np.zeros(n)
    scale = np.max(np.abs(system))
    if not (scale > 0.0) or not np.isfinite(scale):
        return R, S, False
    singular = np.linalg.svd(system / scale)[1]
    if singular[-1] < 1e-13 * singular[0]:
        return R, S, False
    solution = np.linalg.solve(system, rhs[1:])
    R[1:] = solution[:r_degree]
    S[:] = solution[r_degree:]
    return R, S, True


@njit(cache=True)
def _polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(a.shape[0] + b.shape[0] - 1)
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            out[i + j] += a[i] * b[j]
    return out


@njit(cache=True)
def _pad_front(poly: np.ndarray, length: int) -> np.ndarray:
    out = np.zeros(length)
    out[length - poly.shape[0]:] = poly
    return out


@njit(cache=True)
def design_problem(A: np.ndarray, B: np.ndarray, Am: np.ndarray, A0: np.ndarray, integral: bool, cancel_zeros: bool):
    """Design ``R, S, T`` (each padded to deg R + 1) placing the closed-loop poles at A0·Am.

    No cancellation (default): ``A R + B S = A0 Am``, ``T = β A0 q^(deg R − deg A0)``,
    β = Am(1)/B(1). ``integral``: R = (q − 1) R'. ``cancel_zeros``: R = B⁺ R̄ with
    B = b0 B⁺, and ``A R̄ + b0 S = A0 Am``, β = Am(1)/b0.

    Returns ``(R, S, T, ok)``.
    """
    if cancel_zeros:
        b_lead = B[0]
        b_plus = B / b_lead
        b_minus = np.array([b_lead])
    else:
        b_plus = np.ones(1)
        b_minus = B
    fixed = np.ones(1)
    if integral:
        fixed = np.array([1.0, -1.0])
    A_fixed = _polymul(A, fixed)
    Ac = _polymul(A0, Am)
    R_free, S, ok = solve_diophantine(A_fixed, b_minus, Ac)
    R = _polymul(_polymul(fixed, R_free), b_plus)
    degree = R.shape[0] - 1
    T = np.zeros(degree + 1)
    static_gain = np.sum(b_minus)
    if static_gain == 0.0:
        return R, _pad_front(S, degree + 1), T, False
    T[: A0.shape[0]] = np.sum(Am) / static_gain * A0
    return R, _pad_front(S, degree + 1), T, ok


@njit(cache=True)
def design_rst_from_theta(theta: np.ndarray, Am: np.ndarray, A0: np.ndarray, integral: bool,
                          sign_reference: float, common_factor_floor: float, static_gain_floor: float,
                          max_pole_radius: float):
    """Guarded design from θ̂ = (a1, a2, b0, b1): ``(R, S, T, reason)``, reason a GUARD_* code.

    The design is refused (reason ≠ GUARD_OK) when θ̂ is not finite; when |B(1)| is below
    ``static_gain_floor``·(|b0| + |b1|) or B(1) has not the sign of ``sign_reference``; when
    the smallest singular value of the normalised Sylvester matrix of A and B is below
    ``common_factor_floor`` (a near-common factor: the design would be ill-conditioned);
    or when a root of A lies outside ``max_pole_radius`` (a positioning axis is a double
    integrator with damping, never open-loop unstable: such an estimate is a burst).
    """
    A = np.array([1.0, theta[0], theta[1]])
    B = np.array([theta[2], theta[3]])
    degree = A0.shape[0] - 1 + (Am.shape[0] - 1) - 2
    empty = np.zeros(degree + 1)
    for value in theta:
        if not np.isfinite(value):
            return empty, empty, empty, GUARD_NOT_FINITE
    static_gain = B[0] + B[1]
    wrong_sign = sign_reference != 0.0 and static_gain * sign_reference <= 0.0
    if abs(static_gain) <= static_gain_floor * (abs(B[0]) + abs(B[1])) or wrong_sign:
        return empty, empty, empty, GUARD_STATIC_GAIN
    if _coprimeness(A, B) < common_factor_floor:
        return empty, empty, empty, GUARD_COMMON_FACTOR
    if _quadratic_root_radius(theta[0], theta[1]) > max_pole_radius:
        return empty, empty, empty, GUARD_UNSTABLE_MODEL
    R, S, T, ok = design_problem(A, B, Am, A0, integral, False)
    if not ok:
        return empty, empty, empty, GUARD_UNSOLVABLE
    for value in np.concatenate((R, S, T)):
        if not np.isfinite(value):
            return empty, empty, empty, GUARD_NOT_FINITE
    return R, S, T, GUARD_OK


@njit(cache=True)
def _quadratic_root_radius(a1: float, a2: float) -> float:
    """Largest |root| of q² + a1 q + a2."""
    discriminant = a1 * a1 - 4.0 * a2
    if discriminant < 0.0:
        return np.sqrt(a2)
    root = np.sqrt(discriminant)
    return max(abs(-a1 + root), abs(-a1 - root)) / 2.0


@njit(cache=True)
def _coprimeness(A: np.ndarray, B: np.ndarray) -> float:
    """Smallest singular value of the Sylvester matrix of A and B, each scaled to unit norm (0: common root)."""
    a = A / np.sqrt(np.sum(A * A))
    b = B / np.sqrt(np.sum(B * B))
    n = a.shape[0] - 1
    m = b.shape[0] - 1
    size = n + m
    matrix = np.zeros((size, size))
    for row in range(m):
        matrix[row, row:row + n + 1] = a
    for row in range(n):
        matrix[m + row, row:row + m + 1] = b
    return np.linalg.svd(matrix)[1][-1]


@dataclass(frozen=True)
class RstDesign:
    """An RST controller ``R u = T u_c − S y`` (forward-shift coefficients, highest power first)."""

    R: np.ndarray
    S: np.ndarray
    T: np.ndarray

    def closed_loop_poles(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Roots of A R + B S for the plant B/A, as a sorted complex array."""
        characteristic = np.polyadd(np.polymul(A, self.R), np.polymul(B, self.S))
        return np.sort_complex(np.roots(characteristic))


def design_rst(
    A, B, Am, *, A0=None, integral: bool = False, cancel_zeros: bool = False
) -> RstDesign:
    """Pole placement for the plant B(q)/A(q); see :func:`design_problem`.

    ``A0`` defaults to q^k with the smallest causal k (Åström & Wittenmark):
    k = 2 deg A − deg Am − deg B⁺ − 1, plus one with integral action.
    Raises ValueError when A is not monic, deg B ≥ deg A, or A and B are not coprime.
    """
    A = np.asarray(A, dtype=float)
    B = np.trim_zeros(np.asarray(B, dtype=float), "f")
    Am = np.asarray(Am, dtype=float)
    if A.ndim != 1 or A.shape[0] < 2 or A[0] != 1.0:
        raise ValueError(f"A must be a monic polynomial of degree >= 1 (highest power first), got {A!r}")
    if B.shape[0] == 0 or B.shape[0] >= A.shape[0]:
        raise ValueError(f"B must be nonzero with degree below deg A = {A.shape[0] - 1}, got {B!r}")
    if Am.ndim != 1 or Am[0] != 1.0:
        raise ValueError(f"Am must be monic (highest power first), got {Am!r}")
    if A0 is None:
        degree = 2 * (A.shape[0] - 1) - (Am.shape[0] - 1) - (B.shape[0] - 1 if cancel_zeros else 0) - 1
        degree += 1 if integral else 0
        A0 = np.zeros(max(degree, 0) + 1)
        A0[0] = 1.0
    A0 = np.asarray(A0, dtype=float)
    R, S, T, ok = design_problem(A, B, Am, A0, integral, cancel_zeros)
    if not ok:
        raise ValueError("A and B have a common factor: the Diophantine equation has no unique solution")
    return RstDesign(R=R, S=S, T=T)
