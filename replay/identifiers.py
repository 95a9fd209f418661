"""Identifiers a replay can run over ARX rows, chosen by a SPEC such as ``rls:rho=0.99,p0=20``.

| kind | keys (default) | what |
|---|---|---|
| ``rls`` | ``rho`` (logged, else 0.99), ``p0`` (logged, else 20) | the paper's RLS with forgetting (the online code) |
| ``kalman`` | ``q`` (1e-8), ``r`` (1e-6), ``p0`` (logged, else 20) | random-walk Kalman filter (filterpy): θ(t+1) = θ(t) + w, Q = q·I, R = r (mm²) |
| ``ctrls`` | ``rho`` (0.99), ``trace`` (4·p0), ``p0`` | constant-trace RLS: P rescaled to a fixed trace after each step, so it stays bounded without excitation |
| ``window`` | ``n`` (500) | sliding-window least squares over the last n rows |
| ``batch`` | none | least squares over all rows so far, covariance σ²(ΦᵀΦ)⁻¹ |

Every identifier starts from the logged θ̂(0) when the recording has one, else from (−2, 1, 0, 0) (a
double integrator of unknown gain). A run gives θ̂(t) (N, 4), the variance of each parameter (N, 4)
and the a-priori one-step prediction errors (N,) in mm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from workbench.errors import InputError
from workbench.identification import rls_batch, rls_update_into

__all__ = ["IdentifierSpec", "IdentifierRun", "parse_spec", "run_identifier", "initial_theta", "KINDS", "DEFAULT_THETA0"]

DEFAULT_THETA0 = np.array([-2.0, 1.0, 0.0, 0.0])
PAPER_RHO, PAPER_P0 = 0.99, 20.0


def _rho(value: float) -> bool:
    return 0.0 < value <= 1.0


def _positive(value: float) -> bool:
    return value > 0.0


#: kind -> {key: (test, accepted values as words)}
KINDS = {
    "rls": {"rho": (_rho, "in (0, 1]"), "p0": (_positive, "> 0")},
    "kalman": {"q": (_positive, "> 0"), "r": (_positive, "> 0"), "p0": (_positive, "> 0")},
    "ctrls": {"rho": (_rho, "in (0, 1]"), "trace": (_positive, "> 0"), "p0": (_positive, "> 0")},
    "window": {"n": (lambda value: value >= 8 and float(value).is_integer(), "a whole number >= 8")},
    "batch": {},
}


@dataclass(frozen=True)
class IdentifierSpec:
    """A parsed SPEC: ``kind`` and its given ``parameters`` (defaults are filled in at run time)."""

    text: str
    kind: str
    parameters: dict


@dataclass(frozen=True)
class IdentifierRun:
    """θ̂(t) (N, 4), parameter variances (N, 4) and a-priori prediction errors (N,) in mm of one SPEC;
    ``settings`` are the parameters it ran with, defaults included."""

    spec: str
    kind: str
    settings: dict
    theta: np.ndarray
    variance: np.ndarray
    errors: np.ndarray


def parse_spec(text: str) -> IdentifierSpec:
    """``kind[:key=value,...]`` -> :class:`IdentifierSpec`; an unknown kind or key, or a value out of
    range, raises :class:`InputError` naming it and what is accepted."""
    kind, _, rest = text.strip().partition(":")
    if kind not in KINDS:
        raise InputError(f"--identifier {text!r}: unknown identifier {kind!r}; accepted: {', '.join(KINDS)}")
    accepted = KINDS[kind]
    parameters = {}
    for item in filter(None, (part.strip() for part in rest.split(","))):
        key, equals, value = item.partition("=")
        if key not in accepted:
            keys = ", ".join(accepted) or "none"
            raise InputError(f"--identifier {text!r}: {kind} has no key {key!r}; accepted keys: {keys}")
        try:
            number = float(value) if equals else math.nan
        except ValueError:
            number = math.nan
        test, words = accepted[key]
        if not (math.isfinite(number) and test(number)):
            raise InputError(f"--identifier {text!r}: {key} must be {words}, got {value!r}")
        parameters[key] = number
    return IdentifierSpec(text=text.strip(), kind=kind, parameters=parameters)


def initial_theta(data) -> np.ndarray:
    """θ̂(0) (4,) every identifier starts from: the logged one, else :data:`DEFAULT_THETA0`."""
    return np.array(data.settings.theta0 if data.settings is not None else DEFAULT_THETA0, dtype=float)


def run_identifier(spec: IdentifierSpec, data) -> IdentifierRun:
    """Run ``spec`` over the rows of ``data`` (:class:`replay.arx_data.ArxData`)."""
    online = data.settings
    theta0 = initial_theta(data)
    p0_default = online.p0 if online is not None else PAPER_P0
    given = spec.parameters
    phi, y = data.regressors, data.outputs
    if spec.kind == "rls":
        settings = {"rho": given.get("rho", online.rho if online is not None else PAPER_RHO),
                    "p0": given.get("p0", p0_default)}
        run = rls_batch(phi, y, rho=settings["rho"], theta0=theta0, P0=settings["p0"] * np.eye(4))
        theta, errors = run.theta, run.errors
        variance = _noise_variance(errors) * np.diagonal(run.P, axis1=1, axis2=2)
    elif spec.kind == "ctrls":
        p0 = given.get("p0", p0_default)
        settings = {"rho": given.get("rho", PAPER_RHO), "trace": given.get("trace", 4.0 * p0), "p0": p0}
        theta, diagonal, errors = _constant_trace_rls(phi, y, settings["rho"], settings["trace"],
                                                      np.array(theta0, float), p0 * np.eye(4))
        variance = _noise_variance(errors) * diagonal
    elif spec.kind == "kalman":
        settings = {"q": given.get("q", 1e-8), "r": given.get("r", 1e-6), "p0": given.get("p0", p0_default)}
        theta, variance, errors = _kalman(phi, y, settings, theta0)
    elif spec.kind == "window":
        settings = {"n": int(given.get("n", 500))}
        theta, variance, errors = _least_squares(phi, y, theta0, window=settings["n"])
    else:
        settings = {}
        theta, variance, errors = _least_squares(phi, y, theta0, window=None)
    return IdentifierRun(spec=spec.text, kind=spec.kind, settings=settings, theta=theta, variance=variance, errors=errors)


def _noise_variance(errors: np.ndarray) -> float:
    """σ_v² from the a-priori errors, past the first 1 % of rows (the start-up transient)."""
    return float(np.mean(errors[errors.size // 100:] ** 2))


@njit(cache=True)
def _constant_trace_rls(regressors, outputs, rho, trace, theta, P):
    count = regressors.shape[0]
    thetas = np.empty((count, 4))
    diagonal = np.empty((count, 4))
    errors = np.empty(count)
    scratch = np.empty(4)
    for t in range(count):
        errors[t] = rls_update_into(theta, P, regressors[t], outputs[t], rho, scratch)
        scale = trace / (P[0, 0] + P[1, 1] + P[2, 2] + P[3, 3])
        for i in range(4):
            for j in range(4):
                P[i, j] *= scale
        thetas[t] = theta
        for i in range(4):
            diagonal[t, i] = P[i, i]
    return thetas, diagonal, errors


def _kalman(phi: np.ndarray, y: np.ndarray, settings: dict, theta0: np.ndarray):
    """Random-walk parameter model stepped with filterpy's KalmanFilter, one row at a time."""
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=4, dim_z=1)
    kf.x = np.array(theta0, float).reshape(4, 1)
    kf.P = settings["p0"] * np.eye(4)
    kf.F = np.eye(4)
    kf.Q = settings["q"] * np.eye(4)
    kf.R = np.array([[settings["r"]]])
    count = y.size
    theta, variance, errors = np.empty((count, 4)), np.empty((count, 4)), np.empty(count)
    for t in range(count):
        kf.predict()
        H = phi[t].reshape(1, 4)
        errors[t] = y[t] - (H @ kf.x)[0, 0]
        kf.update(np.array([[y[t]]]), H=H)
        theta[t] = kf.x[:, 0]
        variance[t] = np.diag(kf.P)
    return theta, variance, errors


#: a window or running sum whose normal matrix, scaled to a unit diagonal, is worse conditioned than
#: this does not determine θ̂: the last determined estimate is held (θ̂(0) before the first)
CONDITION_LIMIT = 1e12


def _least_squares(phi: np.ndarray, y: np.ndarray, theta0: np.ndarray, *, window: int | None):
    """Least squares over all rows so far (``window`` None) or the last ``window`` rows, at every row,
    with variances σ²·diag((ΦᵀΦ)⁻¹), σ² the residual sum over the rows less four.

    The normal equations are formed from sums of φφᵀ, φy and y²: running sums for all rows; for a
    window, each window's sum directly (``np.convolve``), since the difference of two running sums
    loses the digits a window of nearly collinear rows needs. A row whose normal matrix (scaled to a
    unit diagonal) is worse conditioned than :data:`CONDITION_LIMIT`, or that has fewer than 9 rows,
    holds the last determined θ̂ and its variances (θ̂(0) and NaN before the first).
    """
    count = y.size
    # solved for θ − θ_ref with θ_ref = (−2, 1, 0, 0), the double integrator, and the output
    # z = y − φᵀθ_ref (the second difference of s): the same least-squares problem, but the residual
    # Σz² − (θ − θ_ref)ᵀΣφz no longer cancels positions of tens of millimetres down to micrometres
    z = y - phi @ DEFAULT_THETA0
    outer = np.einsum("ti,tj->tij", phi, phi).reshape(count, 16)
    cross = phi * z[:, None]
    squares = z ** 2
    if window is None:
        sums = [np.cumsum(a, axis=0) for a in (outer, cross, squares)]
    else:
        ones = np.ones(window)

        def windowed(a):
            if a.ndim == 1:
                return np.convolve(a, ones)[:count]
            return np.column_stack([np.convolve(a[:, i], ones)[:count] for i in range(a.shape[1])])
        sums = [windowed(a) for a in (outer, cross, squares)]
    normal = sums[0].reshape(count, 4, 4)
    rows = np.minimum(np.arange(1, count + 1), window or count)
    diagonal = np.einsum("tii->ti", normal)
    usable = (rows > 8) & np.all(diagonal > 0, axis=1)
    scale = np.zeros_like(diagonal)
    scale[usable] = 1.0 / np.sqrt(diagonal[usable])
    scaled = normal * scale[:, :, None] * scale[:, None, :]
    condition = np.full(count, np.inf)
    condition[usable] = np.linalg.cond(scaled[usable])
    usable &= condition < CONDITION_LIMIT
    theta = np.tile(np.asarray(theta0, float), (count, 1))
    variance = np.full((count, 4), np.nan)
    if np.any(usable):
        inverse = np.linalg.inv(scaled[usable]) * scale[usable][:, :, None] * scale[usable][:, None, :]
        solved = np.einsum("tij,tj->ti", inverse, sums[1][usable])
        residual = sums[2][usable] - np.einsum("ti,ti->t", solved, sums[1][usable])  # Σ(y − φᵀθ)² at the LS solution
        sigma2 = np.maximum(residual, 0.0) / np.maximum(rows[usable] - 4, 1)
        theta[usable] = DEFAULT_THETA0 + solved
        variance[usable] = sigma2[:, None] * np.diagonal(inverse, axis1=1, axis2=2)
        # hold the last determined row over the undetermined ones
        last = np.maximum.accumulate(np.where(usable, np.arange(count), -1))
        held = (last >= 0) & ~usable
        theta[held] = theta[last[held]]
        variance[held] = variance[last[held]]
    previous = np.vstack([np.asarray(theta0, float)[None, :], theta[:-1]])
    errors = y - np.einsum("ti,ti->t", phi, previous)
    return theta, variance, errors
