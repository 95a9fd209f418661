"""Compare identifier runs over one axis's ARX rows: convergence, estimates, prediction, simulation, residual tests.

The rows are split in time: the first ``train_fraction`` of them are the training part, the rest the
held-out part. Per identifier (:func:`compare_run`):

- **convergence** (eq. 17), exactly as the online code tests it (:mod:`workbench.simulation`): over
  the excited samples only, :func:`workbench.identification.relative_change` of θ̂(t) against
  θ̂(t−1) with :data:`~workbench.identification.ARX_GROUPS` counts one more sample when below the
  threshold ζ and resets the count otherwise; the first sample at which the count reaches the hold
  window is the convergence time. ζ, the hold window and the excitation flags come from the
  recording's settings, else the defaults :data:`DEFAULT_CONVERGENCE_THRESHOLD`,
  :data:`DEFAULT_CONVERGENCE_HOLD_SAMPLES` (the simulation's defaults) and
  :func:`replay.arx_data.excitation_flags` with its defaults;
- **final θ̂** at the last training row with 95 % intervals θ̂ ± 1.96 σ from the run's variances;
- **one-step prediction** of the held-out part with that θ̂ frozen: NRMSE = RMS(y − φᵀθ̂) / std(y),
  and the RMS in mm;
- **simulation fit** on the held-out part, MATLAB's ``compare`` formula
  ``100·(1 − ‖y − ŷ‖ / ‖y − mean(y)‖)``, ŷ the frozen ARX model driven by the logged force from the
  first two logged outputs of the held-out part;
- **whiteness** of the held-out residuals: Ljung–Box Q over :func:`residual_lags` lags (25 from
  1600 held-out rows on), χ²(lags) p-value. The residuals come from a model fitted on other rows, so no degrees of freedom are lost to
  the estimate, and on white noise the test rejects at its nominal level (``tests/test_replay.py``);
- **independence** of residual and input: the residuals regressed on the input at lags 1 … lags
  (the input of the same sample is left out: in closed loop it is computed from the same sample's
  output, so it cannot be independent of the residual); N·R² is χ²(rank) when the residuals are white
  and independent of the past input, whatever the input's own correlation (Ljung, *System
  Identification*, 2nd ed., sec. 16.6);
- **parameter error** ‖θ̂(t) − θ‖ over time, when the recording carries the true θ.

:func:`rank_entries` orders the identifiers by :data:`RANKING_RULE`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import stats

from replay.arx_data import PARAMETERS
from replay.identifiers import IdentifierRun, initial_theta
from workbench.errors import InputError
from workbench.identification import ARX_GROUPS, relative_change

__all__ = [
    "TestResult",
    "convergence_index",
    "ljung_box",
    "input_independence",
    "simulate_arx",
    "fit_percent",
    "split_rows",
    "residual_lags",
    "compare_run",
    "rank_entries",
    "online_equivalence",
    "DEFAULT_CONVERGENCE_THRESHOLD",
    "DEFAULT_CONVERGENCE_HOLD_SAMPLES",
    "RESIDUAL_LAGS",
    "SIGNIFICANCE",
    "RANKING_RULE",
    "MIN_HELD_OUT_ROWS",
]

#: ζ of eq. 17 when the recording does not say (the simulation's default)
DEFAULT_CONVERGENCE_THRESHOLD = 0.01
#: excited samples in a row that must satisfy eq. 17 when the recording does not say
DEFAULT_CONVERGENCE_HOLD_SAMPLES = 50
#: lags of the whiteness and independence tests; fewer (one per :data:`RESIDUALS_PER_LAG` held-out
#: rows, at least 5) on a short held-out part, where the χ² approximation would reject too often
RESIDUAL_LAGS = 25
RESIDUALS_PER_LAG = 64
#: relative eigenvalue below which a direction of the lagged inputs counts as collinear
GRAM_TOLERANCE = 1e-12
#: level of the residual tests
SIGNIFICANCE = 0.05
#: fewest rows of the training and of the held-out part
MIN_HELD_OUT_ROWS = 100
MIN_TRAINING_ROWS = 10
Z_95 = float(stats.norm.ppf(0.975))
#: at most this many points of the parameter-error series go into the report
ERROR_SERIES_POINTS = 1000

RANKING_RULE = ("by simulation fit % on the held-out part, highest first (a simulation that diverges "
                "ranks last); equal fits (within 0.1 %) by one-step prediction NRMSE, lowest first")


@dataclass(frozen=True)
class TestResult:
    """A χ² test: ``statistic``, degrees of freedom ``dof``, ``p_value``, and ``rejected`` at ``level``."""

    statistic: float
    dof: int
    p_value: float
    level: float

    @property
    def rejected(self) -> bool:
        return self.p_value < self.level

    def as_dict(self) -> dict:
        return {"statistic": _number(self.statistic), "dof": self.dof, "p_value": _number(self.p_value),
                "level": self.level, "rejected": bool(self.rejected)}


@njit(cache=True)
def _convergence_index(theta, theta0, excited, groups, threshold, hold):
    count = 0
    previous = theta0
    for t in range(theta.shape[0]):
        if excited[t]:
            if relative_change(theta[t], previous, groups) < threshold:
                count += 1
            else:
                count = 0
            if count >= hold:
                return t
        previous = theta[t]
    return -1


def convergence_index(theta: np.ndarray, theta0: np.ndarray, excited: np.ndarray, *, threshold: float,
                      hold: int) -> int | None:
    """Row at which eq. 17 has held over ``hold`` excited rows, as the online code tests it; None if never.

    Parameters
    ----------
    theta : (N, 4) θ̂(t) of each row.
    theta0 : (4,) θ̂ before the first row.
    excited : (N,) bool, the rows that count.
    threshold : ζ, the largest relative change per sample.
    hold : excited rows in a row below ζ.
    """
    index = _convergence_index(np.ascontiguousarray(theta, dtype=float), np.asarray(theta0, dtype=float),
                               np.asarray(excited, dtype=np.bool_), ARX_GROUPS, float(threshold), int(hold))
    return None if index < 0 else int(index)


def ljung_box(residuals: np.ndarray, *, lags: int = RESIDUAL_LAGS, level: float = SIGNIFICANCE) -> TestResult:
    """Ljung–Box test that ``residuals`` (n,) are white: Q = n(n+2) Σ_k r_k² / (n−k), k = 1 … lags, χ²(lags)."""
    e = np.asarray(residuals, dtype=float)
    n = e.size
    if not 1 <= lags < n:
        raise ValueError(f"lags must be in [1, {n - 1}] for {n} residuals, got {lags}")
    e = e - e.mean()
    denominator = float(e @ e)
    if denominator == 0.0:
        return TestResult(math.nan, lags, math.nan, level)
    r = np.array([float(e[k:] @ e[:-k]) for k in range(1, lags + 1)]) / denominator
    q = n * (n + 2) * float(np.sum(r ** 2 / (n - np.arange(1, lags + 1))))
    return TestResult(q, lags, float(stats.chi2.sf(q, lags)), level)


def input_independence(residuals: np.ndarray, inputs: np.ndarray, *, lags: int = RESIDUAL_LAGS,
                       level: float = SIGNIFICANCE) -> TestResult:
    """Test that ``residuals`` (n,) are independent of the past input: N·R² of e(t) on u(t−1) … u(t−lags).

    ``inputs`` (n + lags,) is the input from ``lags`` samples before the first residual on, so that
    ``inputs[lags + t − k]`` is u(t−k). Residuals and lagged inputs are centred; the statistic
    ``eᵀU(UᵀU)⁺Uᵀe / (eᵀe/n)`` is χ² with the rank of U as degrees of freedom.
    """
    e = np.asarray(residuals, dtype=float)
    u = np.asarray(inputs, dtype=float)
    n = e.size
    if u.size != n + lags:
        raise ValueError(f"inputs must have {n + lags} samples (residuals plus lags), got {u.size}")
    U = np.column_stack([u[lags - k: lags - k + n] for k in range(1, lags + 1)])
    U = U - U.mean(axis=0)
    e = e - e.mean()
    variance = float(e @ e) / n
    scale = np.sqrt(np.sum(U ** 2, axis=0))
    keep = scale > 0
    if variance == 0.0 or not np.any(keep):
        return TestResult(math.nan, 0, math.nan, level)
    U = U[:, keep] / scale[keep]
    # eᵀU(UᵀU)⁺Uᵀe through the eigenvalues of the small Gram matrix; directions whose eigenvalue is
    # below GRAM_TOLERANCE of the largest (lagged inputs that are nearly collinear) are left out
    eigenvalues, eigenvectors = np.linalg.eigh(U.T @ U)
    kept = eigenvalues > GRAM_TOLERANCE * eigenvalues[-1]
    projections = eigenvectors[:, kept].T @ (U.T @ e)
    statistic = float(np.sum(projections ** 2 / eigenvalues[kept])) / variance
    rank = int(np.count_nonzero(kept))
    return TestResult(statistic, rank, float(stats.chi2.sf(statistic, rank)), level)


@njit(cache=True)
def _simulate(theta, y0, y1, forces):
    a1, a2, b0, b1 = theta[0], theta[1], theta[2], theta[3]
    out = np.empty(forces.shape[0])
    out[0] = y0
    out[1] = y1
    for t in range(2, forces.shape[0]):
        out[t] = -a1 * out[t - 1] - a2 * out[t - 2] + b0 * forces[t - 1] + b1 * forces[t - 2]
        if not math.isfinite(out[t]) or abs(out[t]) > 1e100:
            out[t:] = math.inf
            break
    return out


def simulate_arx(theta: np.ndarray, outputs: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """ŷ (n,) of the ARX model θ driven by ``forces`` f(t) (n,), started from ``outputs[0]``, ``outputs[1]``.

    ``ŷ(t) = −a1 ŷ(t−1) − a2 ŷ(t−2) + b0 f(t−1) + b1 f(t−2)``; a diverging simulation is inf from there on.
    """
    return _simulate(np.asarray(theta, dtype=float), float(outputs[0]), float(outputs[1]),
                     np.ascontiguousarray(forces, dtype=float))


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """MATLAB ``compare``'s fit: 100·(1 − ‖y − ŷ‖ / ‖y − mean(y)‖); −inf when ŷ is not finite."""
    if not np.all(np.isfinite(y_hat)):
        return -math.inf
    spread = float(np.linalg.norm(y - np.mean(y)))
    if spread == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / spread)


def residual_lags(count: int) -> int:
    """Lags of the residual tests for ``count`` held-out rows: 25, fewer below 1600 rows (at least 5)."""
    return int(min(RESIDUAL_LAGS, max(5, count // RESIDUALS_PER_LAG)))


def split_rows(count: int, train_fraction: float) -> int:
    """Rows of the training part: ⌊F·count⌋; raises :class:`InputError` unless both parts are long enough."""
    if not (math.isfinite(train_fraction) and 0.0 < train_fraction < 1.0):
        raise InputError(f"--train-fraction must be in (0, 1), got {train_fraction!r}")
    training = int(math.floor(train_fraction * count))
    if training < max(MIN_TRAINING_ROWS, RESIDUAL_LAGS) or count - training < MIN_HELD_OUT_ROWS:
        raise InputError(f"--train-fraction {train_fraction!r} splits {count} rows into {training} training and "
                         f"{count - training} held-out rows; each part needs at least "
                         f"{max(MIN_TRAINING_ROWS, RESIDUAL_LAGS)} and {MIN_HELD_OUT_ROWS} rows")
    return training


def convergence_settings(data) -> dict:
    """ζ, hold window and where they came from (``recording`` or ``defaults``), and the excited rows."""
    if data.settings is not None:
        return {"threshold": data.settings.convergence_threshold,
                "hold_samples": data.settings.convergence_hold_samples, "source": "recording"}
    return {"threshold": DEFAULT_CONVERGENCE_THRESHOLD, "hold_samples": DEFAULT_CONVERGENCE_HOLD_SAMPLES,
            "source": "defaults"}


def online_equivalence(run: IdentifierRun, data) -> dict | None:
    """Largest |θ̂_replay − θ̂_logged| absolutely and relative to the largest |θ̂_logged|, for an ``rls``
    run with the logged ρ and P(0) over a recording that logged θ̂; None otherwise."""
    if run.kind != "rls" or data.logged_theta is None or data.settings is None:
        return None
    if run.settings["rho"] != data.settings.rho or run.settings["p0"] != data.settings.p0:
        return None
    difference = float(np.max(np.abs(run.theta - data.logged_theta)))
    scale = float(np.max(np.abs(data.logged_theta)))
    return {"max_abs_difference": difference, "largest_logged_value": scale,
            "relative_difference": difference / scale if scale > 0 else math.nan,
            "reproduced": bool(difference <= 1e-9 * scale)}


def compare_run(run: IdentifierRun, data, *, train_fraction: float) -> dict:
    """The comparison report of one run (JSON-compatible; NaN and inf are null)."""
    count = data.outputs.size
    training = split_rows(count, train_fraction)
    criterion = convergence_settings(data)
    theta0 = initial_theta(data)
    index = convergence_index(run.theta, theta0, data.excited, threshold=criterion["threshold"],
                              hold=criterion["hold_samples"])
    entry = {"spec": run.spec, "kind": run.kind, "settings": dict(run.settings)}
    entry["convergence"] = {"converged": index is not None, "row": index,
                            "t_s": None if index is None else float(data.t_s[index]),
                            "within_training": index is not None and index < training}
    theta = run.theta[training - 1]
    deviation = np.sqrt(run.variance[training - 1])
    entry["final_theta"] = {
        name: {"value": float(theta[i]), "std": _number(deviation[i]),
               "ci95_low": _number(theta[i] - Z_95 * deviation[i]), "ci95_high": _number(theta[i] + Z_95 * deviation[i])}
        for i, name in enumerate(PARAMETERS)}
    entry["final_theta_t_s"] = float(data.t_s[training - 1])

    y = data.outputs[training:]
    residuals = y - data.regressors[training:] @ theta
    spread = float(np.std(y))
    rms = float(np.sqrt(np.mean(residuals ** 2)))
    adaptive = run.errors[training:]
    entry["prediction"] = {"nrmse": _number(rms / spread if spread > 0 else math.nan), "rms_mm": rms,
                           "adaptive_rms_mm": float(np.sqrt(np.mean(adaptive ** 2)))}
    with np.errstate(all="ignore"):
        simulated = simulate_arx(theta, y, data.forces[training:])
        fit = fit_percent(y, simulated)
    entry["simulation"] = {"fit_percent": _number(fit), "diverged": bool(not np.all(np.isfinite(simulated))),
                           "poles": [_complex(p) for p in np.roots([1.0, theta[0], theta[1]])]}
    lags = residual_lags(y.size)
    entry["whiteness"] = {"test": "Ljung-Box", **ljung_box(residuals, lags=lags).as_dict()}
    inputs = data.forces[training - lags:]
    entry["independence"] = {"test": "residual on input at lags 1.." + str(lags) + ", N R^2",
                             **input_independence(residuals, inputs, lags=lags).as_dict()}
    entry["parameter_error"] = None if data.true_theta is None else _parameter_error(run.theta, data, training)
    equivalence = online_equivalence(run, data)
    if equivalence is not None:
        entry["online_equivalence"] = equivalence
    return entry


def _parameter_error(theta: np.ndarray, data, training: int) -> dict:
    truth = np.asarray(data.true_theta, dtype=float)
    norm = np.linalg.norm(theta - truth, axis=1)
    step = max(1, math.ceil(norm.size / ERROR_SERIES_POINTS))
    return {"true_theta": dict(zip(PARAMETERS, map(float, truth))),
            "at_end_of_training": float(norm[training - 1]), "final": float(norm[-1]),
            "relative_at_end_of_training": float(norm[training - 1] / np.linalg.norm(truth)),
            "per_parameter_at_end_of_training": dict(zip(PARAMETERS, map(float, theta[training - 1] - truth))),
            "series_every_rows": step, "t_s": [float(t) for t in data.t_s[::step]],
            "norm": [float(v) for v in norm[::step]]}


def rank_entries(entries: list) -> list:
    """Set ``rank`` (1 best) in each entry by :data:`RANKING_RULE`; returns the entries in rank order."""
    def key(entry):
        fit = entry["simulation"]["fit_percent"]
        nrmse = entry["prediction"]["nrmse"]
        return (math.inf if fit is None else -round(fit, 1), math.inf if nrmse is None else nrmse)

    ordered = sorted(entries, key=key)
    for position, entry in enumerate(ordered, start=1):
        entry["rank"] = position
    return ordered


def _number(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _complex(value) -> list:
    return [float(np.real(value)), float(np.imag(value))]
