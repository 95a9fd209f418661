"""The paper's convergence bounds (eqs. 36–43) and the classic asymptotic error, from a log.

For the ARX rows of one axis (:class:`replay.arx_data.ArxData`, y in mm, f in N, the paper's scaling)
:func:`convergence_report` estimates the quantities of Theorem 2 and evaluates

    eq. 43:  E‖θ̂(t) − θ‖² ≤ 2 α⁻² ρ^{2(t−N+1)} (1−ρ)² ‖P0⁻¹‖² M0 + 2 n (1−ρ) σ_v² / (α ρ^{N−1})

(the time-invariant form: θ constant, so eq. 42's w(t) term vanishes and its constants 3 become 2),
beside the classic asymptotic value ``(1−ρ)/(1+ρ) σ_v² tr(R_φ⁻¹)`` and, when the true θ is known,
the measured ‖θ̂(t) − θ‖² of the RLS replay. The strong persistent-excitation condition (eq. 36),
``α I ≤ (1/N) Σ_{window} φφᵀ ≤ β I`` for every window of N rows, is checked over sliding windows; where
it fails the report names the intervals and gives no number for the bound.

:func:`monte_carlo` runs the same over many simulated ``prbs`` seeds, for the expectation.
See docs/replay.md, "Convergence bounds", for the choices (N, thresholds, M0, σ_v², the true θ).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "convergence_report",
    "window_eigenvalues",
    "failing_intervals",
    "paper_bound",
    "asymptotic_error",
    "effective_theta",
    "monte_carlo",
    "MonteCarloResult",
    "RELATIVE_FLOOR",
    "ABSOLUTE_FLOOR",
    "MAX_POINTS",
]

#: a window fails eq. 36 when its smallest eigenvalue is below this fraction of the typical excited
#: value (the 95th percentile of the smallest eigenvalue over all windows of the log) ...
RELATIVE_FLOOR = 1e-2
#: ... or below σ_v² (information in the weakest direction no larger than the noise), or below this
#: absolute floor (mm² and N², mixed as in φ), whichever is largest.
ABSOLUTE_FLOOR = 1e-9
#: at most this many points in the bound and measured-error series of a report
MAX_POINTS = 500
#: windows longer than this many forgetting time constants 1/(1−ρ) are not tried: ρ^{N−1} kills the bound
MAX_MEMORIES = 3.0
N_PARAMETERS = 4
EXCITATION_PERCENTILE = 95.0
SCAN_WINDOWS = 1000


def running_information(regressors: np.ndarray) -> np.ndarray:
    """(T + 1, n, n) running sums of φφᵀ from 0, in extended precision (see :func:`window_eigenvalues`)."""
    phi = np.asarray(regressors, dtype=float)
    outer = np.einsum("ti,tj->tij", phi, phi).astype(np.longdouble)
    return np.concatenate([np.zeros((1,) + outer.shape[1:], dtype=np.longdouble), np.cumsum(outer, axis=0)])


def window_eigenvalues(regressors: np.ndarray, window: int, *, stride: int = 1,
                       sums: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Smallest and largest eigenvalue of ``(1/N) Σ φφᵀ`` over the windows of ``window`` rows.

    Parameters
    ----------
    regressors : (T, n) φ(t), one row per sample.
    window : N, the window length in rows, 1 ≤ N ≤ T.
    stride : evaluate every ``stride``-th window only (a quick scan); 1 gives every window.
    sums : :func:`running_information` of ``regressors``, when already at hand.

    Returns
    -------
    (K,) smallest and (K,) largest eigenvalues, K = ⌈(T − N + 1)/stride⌉; entry k is the window of
    rows k·stride … k·stride + N − 1. Running sums are kept in extended precision: positions of 20 mm give φφᵀ entries
    near 400, and float64 sums over thousands of rows would lose the small eigenvalues (~1e−10).
    """
    phi = np.asarray(regressors, dtype=float)
    count, n = phi.shape
    if not 1 <= window <= count:
        raise ValueError(f"window must be in 1 … {count} rows, got {window!r}")
    if sums is None:
        sums = running_information(phi)
    windows = ((sums[window::stride] - sums[:-window:stride]) / window).astype(float)
    values = np.linalg.eigvalsh(windows)
    return values[:, 0], values[:, -1]


def failing_intervals(t_s: np.ndarray, failing: np.ndarray, window: int) -> list[list[float]]:
    """Merged ``[start_s, end_s]`` spans of the windows flagged in ``failing`` (T − N + 1,) bool.

    A window k covers the rows k … k + N − 1 of ``t_s`` (T,); overlapping or touching spans merge.
    """
    intervals: list[list[float]] = []
    starts = np.flatnonzero(failing)
    if starts.size == 0:
        return intervals
    breaks = np.flatnonzero(np.diff(starts) > 1)
    first = np.r_[starts[0], starts[breaks + 1]]
    last = np.r_[starts[breaks], starts[-1]] + window - 1
    for a, b in zip(first, last):
        intervals.append([float(t_s[a]), float(t_s[min(b, t_s.size - 1)])])
    return intervals


def paper_bound(samples: np.ndarray, *, alpha: float, N: int, rho: float, p0: float, M0: float,
                sigma_v2: float, n: int = N_PARAMETERS) -> np.ndarray:
    """Eq. 43 at ``samples`` t (number of rows processed, ≥ 1), P0 = p0·I so ‖P0⁻¹‖ = 1/p0."""
    t = np.asarray(samples, dtype=float)
    transient = 2.0 / alpha**2 * rho ** (2.0 * (t - N + 1)) * (1.0 - rho) ** 2 / p0**2 * M0
    steady = 2.0 * n * (1.0 - rho) * sigma_v2 / (alpha * rho ** (N - 1))
    return transient + steady


def asymptotic_error(regressors: np.ndarray, *, rho: float, sigma_v2: float) -> float:
    """``(1−ρ)/(1+ρ) σ_v² tr(R_φ⁻¹)``, R_φ = (1/T) Σ φφᵀ over the rows given."""
    phi = np.asarray(regressors, dtype=float)
    R = phi.T @ phi / phi.shape[0]
    return float((1.0 - rho) / (1.0 + rho) * sigma_v2 * np.trace(np.linalg.inv(R)))


def _candidate_windows(count: int, rho: float) -> np.ndarray:
    longest = count // 4
    if rho < 1.0:
        longest = min(longest, int(round(MAX_MEMORIES / (1.0 - rho))))
    longest = max(longest, N_PARAMETERS)
    return np.unique(np.round(np.geomspace(N_PARAMETERS, longest, 14)).astype(int))


def _scan_stride(window: int, count: int) -> int:
    """Stride of the quick scan over candidate windows: a tenth of the window, and at most about
    SCAN_WINDOWS windows per log (the chosen N is then evaluated over every window)."""
    return max(1, window // 10, -(-(count - window + 1) // SCAN_WINDOWS))


def _batch_least_squares(phi: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    theta = np.linalg.lstsq(phi, y, rcond=None)[0]
    return theta, y - phi @ theta


def _autocorrelation(residuals: np.ndarray, lags: int) -> list[float]:
    centred = residuals - residuals.mean()
    power = float(centred @ centred)
    if power == 0.0:
        return [0.0] * lags
    return [float(centred[k:] @ centred[:-k] / power) for k in range(1, lags + 1)]


def _downsample(count: int) -> np.ndarray:
    return np.unique(np.round(np.linspace(0, count - 1, min(count, MAX_POINTS))).astype(int))


def _excitation(regressors: np.ndarray, rho: float, sigma_v2: float):
    """Choose N and test eq. 36: returns (N, alpha_min, beta_max, threshold, lambda_min, passes).

    N maximises α(N) ρ^{N−1} (the steady term of eq. 43 falls with it) among the candidate windows
    that pass; when none passes, the longest candidate is used to name the failing intervals. A quick
    scan (every tenth window) ranks the candidates; each is confirmed over every window before use.
    """
    count = regressors.shape[0]

    def threshold_of(low: np.ndarray) -> float:
        return max(RELATIVE_FLOOR * float(np.percentile(low, EXCITATION_PERCENTILE)), sigma_v2, ABSOLUTE_FLOOR)

    ranked = []
    sums = running_information(regressors)
    candidates = [int(N) for N in _candidate_windows(count, rho)]
    for N in candidates:
        low, _ = window_eigenvalues(regressors, N, stride=_scan_stride(N, count), sums=sums)
        if low.min() >= threshold_of(low):
            ranked.append((float(low.min()) * rho ** (N - 1), N))
    for _, N in sorted(ranked, reverse=True):
        low, high = window_eigenvalues(regressors, N, sums=sums)
        threshold = threshold_of(low)
        if low.min() >= threshold:
            return N, float(low.min()), float(high.max()), threshold, low, True
    N = candidates[-1]
    low, high = window_eigenvalues(regressors, N, sums=sums)
    threshold = threshold_of(low)
    return N, float(low.min()), float(high.max()), threshold, low, bool(low.min() >= threshold)


def convergence_report(data, *, rho: float, p0: float, true_theta: np.ndarray | None = None) -> dict:
    """The paper's convergence bounds for the ARX rows ``data`` (:class:`~replay.arx_data.ArxData`).

    Parameters
    ----------
    data : the rows of one axis; ``data.true_theta`` (4,) when known (simulations).
    rho : forgetting factor ρ of the RLS being judged, 0 < ρ < 1 for the bound.
    p0 : P(0) = p0·I.
    true_theta : the θ to measure against instead of ``data.true_theta`` (for instance the effective
        ARX parameters of :func:`effective_theta`); None uses ``data.true_theta``.

    Returns
    -------
    JSON-compatible dict. ``persistent_excitation`` and ``failing_intervals_s`` ([[t0, t1], …], s, the
    spans of the windows of N rows that fail eq. 36); ``alpha``, ``beta`` (mm² and N², as φφᵀ), ``N``
    (rows), ``sigma_v2`` (mm², batch least-squares residual variance), ``M0`` (‖θ̂(0) − θ‖²);
    ``bound`` {``t_s``, ``value``} (eq. 43, ≤ 500 points) and ``asymptotic`` (the classic value), both
    None when excitation fails; ``measured_error`` {``t_s``, ``value``} of the RLS replay (None
    without a true θ); ``premises`` (residual whiteness, eq. 40) and ``notes`` (sentences).
    """
    if not (0.0 < rho <= 1.0) or not math.isfinite(rho):
        raise ValueError(f"rho must be in (0, 1], got {rho!r}")
    if not (p0 > 0.0) or not math.isfinite(p0):
        raise ValueError(f"p0 must be > 0, got {p0!r}")
    from workbench.identification import rls_batch
    from replay.identifiers import DEFAULT_THETA0

    phi = np.asarray(data.regressors, dtype=float)
    y = np.asarray(data.outputs, dtype=float)
    t_s = np.asarray(data.t_ns, dtype=np.int64) / 1e9
    count = y.size
    theta0 = np.asarray(data.settings.theta0 if data.settings is not None else DEFAULT_THETA0, dtype=float)
    reference = true_theta if true_theta is not None else data.true_theta
    notes: list[str] = []

    theta_ls, residuals = _batch_least_squares(phi, y)
    sigma_v2 = float(residuals @ residuals / max(count - N_PARAMETERS, 1))
    lags = _autocorrelation(residuals, 2)
    band = 1.96 / math.sqrt(count)
    white = all(abs(r) <= max(band, 0.1) for r in lags)
    if not white:
        notes.append(f"the least-squares residuals are not white (lag-1, lag-2 autocorrelation {lags[0]:.2f}, "
                     f"{lags[1]:.2f}): premise eq. 40 fails, so the noise terms of eq. 43 and the asymptotic "
                     "value are approximations (encoder noise enters the ARX rows as A(q)·n, coloured and "
                     "correlated with φ)")
    theta_for_m0 = np.asarray(reference, dtype=float) if reference is not None else theta_ls
    M0 = float(np.sum((theta0 - theta_for_m0) ** 2))

    N, alpha, beta, threshold, low, passes = _excitation(phi, rho, sigma_v2)
    failing = failing_intervals(t_s, low < threshold, N)
    points = _downsample(count)
    bound = asymptotic = None
    alpha_out = None
    if not passes:
        notes.append(f"the log does not satisfy the strong persistent-excitation condition (eq. 36): over "
                     f"windows of N = {N} rows the smallest eigenvalue of (1/N)Σφφᵀ falls below {threshold:.3g} "
                     f"in {len(failing)} interval(s); eq. 43 gives no bound for this log")
    elif rho == 1.0:
        notes.append("ρ = 1: eqs. 37–43 need 0 < ρ < 1; no bound and no asymptotic value")
    else:
        alpha_out = alpha
        value = paper_bound(points + 1, alpha=alpha, N=N, rho=rho, p0=p0, M0=M0, sigma_v2=sigma_v2)
        bound = {"t_s": t_s[points].tolist(), "value": value.tolist()}
        asymptotic = asymptotic_error(phi, rho=rho, sigma_v2=sigma_v2)

    measured = None
    if reference is not None:
        run = rls_batch(phi, y, rho=rho, theta0=theta0, P0=p0 * np.eye(N_PARAMETERS))
        error = np.sum((run.theta - np.asarray(reference, dtype=float)) ** 2, axis=1)
        measured = {"t_s": t_s[points].tolist(), "value": error[points].tolist()}
        bias = float(np.sum((theta_ls - reference) ** 2))
        notes.append(f"‖θ_LS − θ_true‖² = {bias:.3g}: the batch least-squares ARX parameters of this log differ "
                     "from the given true θ by this much; a measured error near it is model mismatch, not noise")
    return {
        "axis": str(data.axis),
        "rho": float(rho),
        "p0": float(p0),
        "persistent_excitation": bool(passes),
        "failing_intervals_s": failing,
        "excitation_threshold": float(threshold),
        "alpha": alpha_out,
        "beta": float(beta),
        "N": int(N),
        "sigma_v2": sigma_v2,
        "M0": M0,
        "bound": bound,
        "asymptotic": asymptotic,
        "measured_error": measured,
        "theta_least_squares": theta_ls.tolist(),
        "premises": {"residual_autocorrelation": lags, "white_band": band, "white": bool(white)},
        "notes": notes,
    }


# ---------------------------------------------------------------------------------------------
# Monte Carlo over simulated seeds


@dataclass(frozen=True)
class MonteCarloResult:
    """Eq. 43 and the asymptotic value against the mean-square error over ``seeds`` runs.

    ``t_s`` (T,) row times; ``mean_square_error`` (T,) mean over seeds of ‖θ̂(t) − θ‖²; ``bound`` (T,)
    eq. 43 with α the smallest over all seeds' windows (so it holds for every seed), β the largest,
    σ_v² the mean of the seeds' estimates, M0 the mean ‖θ̂(0) − θ‖²; ``asymptotic`` with R_φ pooled over
    seeds; ``steady_error`` the mean of ``mean_square_error`` from ``steady_from_s`` on.
    """

    seeds: int
    axis: str
    regressors: str
    rho: float
    p0: float
    theta: np.ndarray
    t_s: np.ndarray
    mean_square_error: np.ndarray
    bound: np.ndarray
    asymptotic: float
    steady_error: float
    steady_from_s: float
    alpha: float
    beta: float
    N: int
    sigma_v2: float
    M0: float
    residual_autocorrelation: tuple

    @property
    def asymptotic_ratio(self) -> float:
        """Asymptotic value over the measured steady mean-square error."""
        return self.asymptotic / self.steady_error


def _prbs_settings(duration_s: float, seed: int, position_noise_m: float, quantize: bool, experiment_settings):
    from workbench.experiments import ExperimentSettings
    from workbench.simulation import SimulationSettings

    return SimulationSettings(experiment="prbs", controller="pid", duration_s=duration_s, seed=seed,
                              position_noise_m=position_noise_m, quantize=quantize,
                              experiment_settings=experiment_settings or ExperimentSettings())


def _rows(recording, axis: str, regressors: str):
    """ArxData of ``axis``; ``regressors="true_position"`` builds φ from the logged true position
    (``axis/pos_true``) while the output stays the encoder reading: the paper's model (33) with white v."""
    import dataclasses

    from replay.arx_data import MM_PER_M, arx_data

    data = arx_data(recording, axis)
    if regressors == "encoder":
        return data
    channel = recording.channels[f"{axis}/position_loop"]
    s = np.asarray(channel[f"{axis}/pos_true"], dtype=float) * MM_PER_M
    phi = data.regressors.copy()
    phi[:, 0], phi[:, 1] = -s[1:-1], -s[:-2]
    return dataclasses.replace(data, regressors=phi)


def effective_theta(axis: str = "x", *, duration_s: float = 10.0, seed: int = 10_000, experiment_settings=None) -> np.ndarray:
    """ARX θ that least squares converges to on this simulator: batch LS over a long ``prbs`` run
    under PID without noise or quantisation (the closed loop, the current loops and the force
    linearisation make it differ from the nominal ZOH model of the recording's ``true_theta``)."""
    from workbench.simulation import simulate

    recording = simulate(_prbs_settings(duration_s, seed, 0.0, False, experiment_settings))
    data = _rows(recording, axis, "encoder")
    return _batch_least_squares(data.regressors, data.outputs)[0]


def monte_carlo(seeds: int, *, axis: str = "x", duration_s: float = 3.0, position_noise_m: float = 2e-6,
                rho: float = 0.99, p0: float = 20.0, regressors: str = "true_position", quantize: bool = True,
                theta: np.ndarray | None = None, steady_from_s: float = 0.5, experiment_settings=None) -> MonteCarloResult:
    """Eq. 43 and the asymptotic value against the Monte Carlo mean-square error on ``prbs`` runs.

    Parameters
    ----------
    seeds : number of runs (seeds 0 … seeds − 1), each ``duration_s`` of the ``prbs`` experiment
        under PID with white position noise ``position_noise_m`` (m).
    axis : ``"x"`` or ``"y"``.
    rho, p0 : the RLS replayed over each run (θ̂(0) from the recording's online settings).
    regressors : ``"true_position"`` (φ from the noise-free position, output from the encoder: the
        premises of eq. 40 hold) or ``"encoder"`` (the rows the online identifier saw).
    theta : θ to measure against; None uses :func:`effective_theta`.
    steady_from_s : the steady part of the error starts here.
    """
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds!r}")
    if regressors not in ("true_position", "encoder"):
        raise ValueError(f"regressors must be 'true_position' or 'encoder', got {regressors!r}")
    if not 0.0 < rho < 1.0:
        raise ValueError(f"rho must be in (0, 1) for the bound, got {rho!r}")
    from workbench.identification import rls_batch
    from workbench.simulation import simulate

    reference = effective_theta(axis, experiment_settings=experiment_settings) if theta is None else np.asarray(theta, float)
    errors, sigmas, initial, datasets = [], [], [], []
    information = np.zeros((N_PARAMETERS, N_PARAMETERS))
    rows = 0
    lags = np.zeros(2)
    for seed in range(seeds):
        recording = simulate(_prbs_settings(duration_s, seed, position_noise_m, quantize, experiment_settings))
        data = _rows(recording, axis, regressors)
        phi, y = data.regressors, data.outputs
        run = rls_batch(phi, y, rho=rho, theta0=data.settings.theta0, P0=p0 * np.eye(N_PARAMETERS))
        errors.append(np.sum((run.theta - reference) ** 2, axis=1))
        _, residuals = _batch_least_squares(phi, y)
        sigmas.append(residuals @ residuals / (y.size - N_PARAMETERS))
        lags += _autocorrelation(residuals, 2)
        initial.append(np.sum((data.settings.theta0 - reference) ** 2))
        information += phi.T @ phi
        rows += y.size
        datasets.append(phi)
    sigma_v2 = float(np.mean(sigmas))
    M0 = float(np.mean(initial))
    t_s = np.asarray(data.t_ns, dtype=np.int64) / 1e9
    best = None
    for N in _candidate_windows(t_s.size, rho):
        alpha = min(float(window_eigenvalues(phi, int(N), stride=_scan_stride(int(N), phi.shape[0]))[0].min()) for phi in datasets)
        score = alpha * rho ** (N - 1)
        if best is None or score > best[0]:
            best = (score, int(N))
    N = best[1]
    extremes = [window_eigenvalues(phi, N) for phi in datasets]  # every window of the chosen N
    alpha = min(float(low.min()) for low, _ in extremes)
    beta = max(float(high.max()) for _, high in extremes)
    if alpha <= 0.0:
        raise ValueError(f"the {seeds} runs are not persistently excited (α = {alpha:.3g}); no bound")
    mean_square = np.mean(errors, axis=0)
    bound = paper_bound(np.arange(1, t_s.size + 1), alpha=alpha, N=N, rho=rho, p0=p0, M0=M0, sigma_v2=sigma_v2)
    R = information / rows
    asymptotic = float((1.0 - rho) / (1.0 + rho) * sigma_v2 * np.trace(np.linalg.inv(R)))
    steady = float(mean_square[t_s >= steady_from_s].mean())
    return MonteCarloResult(seeds=seeds, axis=axis, regressors=regressors, rho=rho, p0=p0, theta=reference, t_s=t_s,
                            mean_square_error=mean_square, bound=bound, asymptotic=asymptotic, steady_error=steady,
                            steady_from_s=steady_from_s, alpha=alpha, beta=beta, N=N, sigma_v2=sigma_v2, M0=M0,
                            residual_autocorrelation=tuple(float(v) for v in lags / seeds))
