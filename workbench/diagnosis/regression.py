"""Least squares with Newey–West (HAC) covariance for the correlated residuals of a closed loop, and the fit measures."""
from __future__ import annotations

import math

import numpy as np


def _lags(n: int) -> int:
    """Newey–West bandwidth: the usual 4(n/100)^(2/9), at least n^(1/3) (closed-loop residuals are long-correlated)."""
    return int(max(4 * (n / 100) ** (2 / 9), n ** (1 / 3)))


def _fit(X: np.ndarray, y: np.ndarray):
    coefficients, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coefficients, y - X @ coefficients


class _BesideFixed:
    """Least squares of ``y`` (N,) on a fixed design ``X`` (N, k) beside a few columns that change (a shape
    parameter searched on a grid): ``X``'s range is found once (an SVD, at the rank numpy's ``lstsq`` takes), so
    that each trial projects its columns off it, O(N·k·m), instead of fitting all k + m columns again."""

    def __init__(self, X: np.ndarray, y: np.ndarray) -> None:
        U, s, _ = np.linalg.svd(X, full_matrices=False)
        rank = int(np.count_nonzero(s > s[0] * max(X.shape) * np.finfo(float).eps)) if s.size and s[0] > 0 else 0
        self.basis = U[:, :rank]
        self.residual = y - self.basis @ (self.basis.T @ y)

    def ssr_with(self, columns: np.ndarray) -> float:
        """The residual sum of squares of ``y`` fitted by ``X`` and ``columns`` (N, m) together."""
        apart = columns - self.basis @ (self.basis.T @ columns)
        coefficients, *_ = np.linalg.lstsq(apart, self.residual, rcond=None)
        r = self.residual - apart @ coefficients
        return float(r @ r)


def _hac_covariance(X: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """Newey–West (Bartlett) covariance of the least-squares coefficients."""
    n = X.shape[0]
    L = _lags(n)
    u = X * residual[:, None]
    S = u.T @ u
    for lag in range(1, L + 1):
        G = u[lag:].T @ u[:-lag]
        S += (1 - lag / (L + 1)) * (G + G.T)
    bread = np.linalg.pinv(X.T @ X)
    return bread @ S @ bread


def _effective_samples(residual: np.ndarray) -> float:
    """n divided by the integrated autocorrelation time (Bartlett weights, Newey–West bandwidth)."""
    n = residual.size
    r = residual - residual.mean()
    variance = float(r @ r) / n
    if variance <= 0:
        return float(n)
    L = _lags(n)
    tau = 1.0 + 2 * sum((1 - k / (L + 1)) * float(r[k:] @ r[:-k]) / (n * variance) for k in range(1, L + 1))
    return float(n / max(tau, 1.0))


def _delta(function, coefficients: np.ndarray, covariance: np.ndarray) -> tuple:
    """Values and standard errors of ``function(coefficients)`` (a dict of floats) by the delta method."""
    values = function(coefficients)
    names = list(values)
    jacobian = np.zeros((len(names), coefficients.size))
    for j in range(coefficients.size):
        h = 1e-6 * max(1.0, abs(coefficients[j]))
        shifted = coefficients.copy()
        shifted[j] += h
        moved = function(shifted)
        jacobian[:, j] = [(moved[name] - values[name]) / h for name in names]
    variances = np.einsum("ij,jk,ik->i", jacobian, covariance, jacobian)
    return values, {name: math.sqrt(max(v, 0.0)) for name, v in zip(names, variances)}


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else 0.0


def _fit_percent(force: np.ndarray, predicted: np.ndarray) -> float:
    spread = np.linalg.norm(force - force.mean())
    return float(100 * (1 - np.linalg.norm(force - predicted) / spread)) if spread > 0 else float("nan")


def _relative_error(force: np.ndarray, predicted: np.ndarray) -> float:
    norm = np.linalg.norm(force)
    return float(np.linalg.norm(force - predicted) / norm) if norm > 0 else float("nan")
