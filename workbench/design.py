"""Pole-placement design of RST controllers: a Sylvester-matrix Diophantine solver (eqs. 18-31).

Polynomials are in the forward shift q, as 1-D coefficient arrays with the highest power first
(numpy.polyval order). The control law is ``R(q) u = T(q) u_c − S(q) y`` with deg S, deg T ≤ deg R,
so the same arrays, padded to deg R + 1, are its coefficients in z⁻¹ (the paper's form).
All kernels are compiled with numba so the adaptive loop can redesign every sample.
"""
from __future__ import annotations

import math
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

#: Upper bound on the Jacobi sweeps of :func:`_singular_values` (a few suffice for these sizes).
_JACOBI_SWEEPS = 30
#: Least relative widening of the singular-value bounds for rounding, see :func:`_bound_margin`.
_BOUND_MARGIN = 1e-6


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
    # right-hand side: Ac minus the monic leading term q^r_degree · A of A R
    rhs = Ac[1:].copy()
    for i in range(1, n + 1):
        rhs[i - 1] -= A[i]
    system = matrix[1:, :]
    R = np.zeros(r_degree + 1)
    R[0] = 1.0
    S = np.zeros(n)
    scale = np.max(np.abs(system))
    if not (scale > 0.0) or not np.isfinite(scale):
        return R, S, False
    if _ill_conditioned(system / scale, 1e-13):
        return R, S, False
    solution = _solve(system, rhs)
    R[1:] = solution[:r_degree]
    S[:] = solution[r_degree:]
    return R, S, True


@njit(cache=True)
def _check_finite(matrix: np.ndarray) -> None:
    for value in matrix.flat:
        if not np.isfinite(value):
            raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")


@njit(cache=True)
def _singular_values(matrix: np.ndarray) -> np.ndarray:
    """Singular values of ``matrix`` (m, n), m ≥ n, largest first, by one-sided Jacobi (Hestenes).

    Overwrites ``matrix``: plane rotations make its columns orthogonal to rounding, and the
    singular values are then the column norms (accurate to rounding relative to the largest).
    For the few-by-few matrices of the designs this takes a handful of sweeps, far cheaper than a
    LAPACK call from compiled code. Non-finite entries raise LinAlgError (as numpy.linalg.svd does).
    """
    _check_finite(matrix)
    m, n = matrix.shape
    tolerance = m * 2.220446049250313e-16
    for _ in range(_JACOBI_SWEEPS):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(m):
                    alpha += matrix[i, p] * matrix[i, p]
                    beta += matrix[i, q] * matrix[i, q]
                    gamma += matrix[i, p] * matrix[i, q]
                if abs(gamma) <= tolerance * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                tangent = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cosine = 1.0 / math.sqrt(1.0 + tangent * tangent)
                sine = cosine * tangent
                for i in range(m):
                    column_p = matrix[i, p]
                    column_q = matrix[i, q]
                    matrix[i, p] = cosine * column_p - sine * column_q
                    matrix[i, q] = sine * column_p + cosine * column_q
        if not rotated:
            break
    values = np.empty(n)
    for j in range(n):
        total = 0.0
        for i in range(m):
            total += matrix[i, j] * matrix[i, j]
        value = math.sqrt(total)
        i = j  # insertion, largest first
        while i > 0 and values[i - 1] < value:
            values[i] = values[i - 1]
            i -= 1
        values[i] = value
    return values


@njit(cache=True, inline="always")
def _pivot_row(matrix: np.ndarray, column: int, rows: int) -> int:
    """Row in ``column .. rows−1`` with the largest |matrix[row, column]| (partial pivoting)."""
    pivot = column
    for row in range(column + 1, rows):
        if abs(matrix[row, column]) > abs(matrix[pivot, column]):
            pivot = row
    return pivot


@njit(cache=True)
def _inverse_frobenius_norm(matrix: np.ndarray) -> float:
    """‖M⁻¹‖_F of a square matrix, by Gauss-Jordan elimination with partial pivoting on a copy.

    +inf when a pivot vanishes (M singular); NaN when M is not finite.
    """
    n = matrix.shape[0]
    work = np.zeros((n, 2 * n))
    for i in range(n):
        for j in range(n):
            work[i, j] = matrix[i, j]
        work[i, n + i] = 1.0
    for column in range(n):
        pivot = _pivot_row(work, column, n)
        if work[pivot, column] == 0.0:
            return math.inf
        for j in range(2 * n):
            work[column, j], work[pivot, j] = work[pivot, j], work[column, j]
        scale = work[column, column]
        for j in range(column, 2 * n):
            work[column, j] /= scale
        for row in range(n):
            if row != column:
                factor = work[row, column]
                for j in range(column, 2 * n):
                    work[row, j] -= factor * work[column, j]
    total = 0.0
    for i in range(n):
        for j in range(n, 2 * n):
            total += work[i, j] * work[i, j]
    return math.sqrt(total)


@njit(cache=True)
def _frobenius_norm(matrix: np.ndarray) -> float:
    total = 0.0
    for value in matrix.flat:
        total += value * value
    return math.sqrt(total)


@njit(cache=True)
def _bound_margin(matrix: np.ndarray, inverse_norm: float) -> float:
    """Relative uncertainty of a computed ‖M⁻¹‖_F: ~n κ ε from the elimination, plus a floor."""
    condition = _frobenius_norm(matrix) * inverse_norm
    return _BOUND_MARGIN + 100.0 * matrix.shape[0] * condition * 2.220446049250313e-16


@njit(cache=True)
def _smallest_singular_value_below(matrix: np.ndarray, floor: float) -> bool:
    """σ_min(M) < ``floor`` for a square M (n, n).

    The bounds 1/‖M⁻¹‖_F ≤ σ_min ≤ √n/‖M⁻¹‖_F settle it unless ``floor`` lies between them (widened
    by the rounding uncertainty of the computed inverse, :func:`_bound_margin`); only then is the
    Jacobi SVD needed. Same answer, a fraction of
    the cost: the guard runs every sample while the adaptive loop is converged.
    """
    inverse_norm = _inverse_frobenius_norm(matrix)
    margin = _bound_margin(matrix, inverse_norm)
    lower = 1.0 / inverse_norm
    if lower * (1.0 - margin) >= floor:
        return False
    if math.sqrt(matrix.shape[0]) * lower * (1.0 + margin) < floor:
        return True
    return _singular_values(matrix.copy())[-1] < floor


@njit(cache=True)
def _ill_conditioned(matrix: np.ndarray, ratio: float) -> bool:
    """σ_min(M) < ``ratio`` · σ_max(M) for a square M (n, n).

    With κ_F = ‖M‖_F ‖M⁻¹‖_F, the 2-norm condition number κ = σ_max/σ_min obeys κ_F/n ≤ κ ≤ κ_F;
    as in :func:`_smallest_singular_value_below`, the Jacobi SVD decides only between the bounds.
    """
    inverse_norm = _inverse_frobenius_norm(matrix)
    margin = _bound_margin(matrix, inverse_norm)
    inverse_condition = 1.0 / (_frobenius_norm(matrix) * inverse_norm)
    if inverse_condition * (1.0 - margin) >= ratio:
        return False
    if matrix.shape[0] * inverse_condition * (1.0 + margin) < ratio:
        return True
    singular = _singular_values(matrix.copy())
    return singular[-1] < ratio * singular[0]


@njit(cache=True)
def _solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x with ``matrix x = rhs`` (square), by Gaussian elimination with partial pivoting, in place.

    Overwrites ``matrix`` and ``rhs`` and returns ``rhs`` holding x. Raises LinAlgError on an
    exactly singular matrix (the callers check the conditioning first).
    """
    n = rhs.shape[0]
    for column in range(n):
        pivot = _pivot_row(matrix, column, n)
        if matrix[pivot, column] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        if pivot != column:
            for j in range(n):
                matrix[column, j], matrix[pivot, j] = matrix[pivot, j], matrix[column, j]
            rhs[column], rhs[pivot] = rhs[pivot], rhs[column]
        for row in range(column + 1, n):
            factor = matrix[row, column] / matrix[column, column]
            for j in range(column + 1, n):
                matrix[row, j] -= factor * matrix[column, j]
            rhs[row] -= factor * rhs[column]
    for row in range(n - 1, -1, -1):
        total = rhs[row]
        for j in range(row + 1, n):
            total -= matrix[row, j] * rhs[j]
        rhs[row] = total / matrix[row, row]
    return rhs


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
    for value in theta:
        if not np.isfinite(value):
            return _refused(degree, GUARD_NOT_FINITE)
    static_gain = B[0] + B[1]
    wrong_sign = sign_reference != 0.0 and static_gain * sign_reference <= 0.0
    if abs(static_gain) <= static_gain_floor * (abs(B[0]) + abs(B[1])) or wrong_sign:
        return _refused(degree, GUARD_STATIC_GAIN)
    if _near_common_factor(A, B, common_factor_floor):
        return _refused(degree, GUARD_COMMON_FACTOR)
    if _quadratic_root_radius(theta[0], theta[1]) > max_pole_radius:
        return _refused(degree, GUARD_UNSTABLE_MODEL)
    R, S, T, ok = design_problem(A, B, Am, A0, integral, False)
    if not ok:
        return _refused(degree, GUARD_UNSOLVABLE)
    for polynomial in (R, S, T):
        for value in polynomial:
            if not np.isfinite(value):
                return _refused(degree, GUARD_NOT_FINITE)
    return R, S, T, GUARD_OK


@njit(cache=True)
def _refused(degree: int, reason: int) -> tuple:
    """The (R, S, T, reason) of a refused design: zero polynomials of degree ``degree``."""
    empty = np.zeros(degree + 1)
    return empty, empty, empty, reason


@njit(cache=True)
def _quadratic_root_radius(a1: float, a2: float) -> float:
    """Largest |root| of q² + a1 q + a2."""
    discriminant = a1 * a1 - 4.0 * a2
    if discriminant < 0.0:
        return np.sqrt(a2)
    root = np.sqrt(discriminant)
    return max(abs(-a1 + root), abs(-a1 - root)) / 2.0


@njit(cache=True)
def _near_common_factor(A: np.ndarray, B: np.ndarray, floor: float) -> bool:
    """Whether the smallest singular value of the Sylvester matrix of A and B, each scaled to unit
    norm, is below ``floor`` (it is 0 when they share a root)."""
    n = A.shape[0] - 1
    m = B.shape[0] - 1
    size = n + m
    norm_a = np.sqrt(np.sum(A * A))
    norm_b = np.sqrt(np.sum(B * B))
    matrix = np.zeros((size, size))
    for row in range(m):
        for i in range(n + 1):
            matrix[row, row + i] = A[i] / norm_a
    for row in range(n):
        for i in range(m + 1):
            matrix[m + row, row + i] = B[i] / norm_b
    _check_finite(matrix)
    return _smallest_singular_value_below(matrix, floor)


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
