"""Sweeps: the paper's RLS and the guarded pole-placement design over many recordings and settings, as one table.

A grid names values of the RLS keys ``rho`` and ``p0`` and of the design's desired closed-loop poles
``am1``, ``am2`` (Am = q² + am1 q + am2); every combination is one *setting*. For each recording, axis
and setting one row holds the final θ̂ = (a1, a2, b0, b1), the eq. 17 convergence time, the one-step
prediction NRMSE, the parameter error against the true θ when the recording knows it, and the guarded
design from the final θ̂ (guard code, largest closed-loop pole radius on a reference plant).

The RLS of many settings runs in one compiled kernel over the same rows (:func:`rls_sweep`), without
storing trajectories; it performs the operations of :func:`workbench.identification.rls_update_into`
in the same order, so its θ̂ equals the replay's ``rls`` identifier bit for bit. Work is cut into
tasks of (recording, axis, chunk of settings) and run in-process, in a local process pool, or on a
Dask cluster; rows are sorted by (recording, axis, setting), so every executor gives the same table.
"""
from __future__ import annotations

import itertools
import math
import os
import sys
import uuid
from dataclasses import dataclass

import numpy as np
from numba import njit

from replay.arx_data import ArxData, arx_data
from replay.identifiers import DEFAULT_THETA0, PAPER_P0, PAPER_RHO
from replay.sweep_ranking import RANK_METRICS, rank
from workbench.design import GUARD_OK, GUARD_REASONS, design_rst_from_theta
from workbench.errors import InputError
from workbench.parameters import AdaptiveSettings, default_controllers

__all__ = [
    "GRID_KEYS",
    "GridAxis",
    "parse_grid",
    "SweepData",
    "sweep_data",
    "RlsSweep",
    "rls_sweep",
    "SweepTask",
    "plan_tasks",
    "run_task",
    "sweep",
    "RANK_METRICS",
    "rank",
    "COLUMNS",
    "SETTING_KEYS",
]

#: the keys of a setting, in the order of the table's columns
SETTING_KEYS = ("rho", "p0", "am1", "am2")
#: eq. 17 defaults when the recording does not say how it was identified online
DEFAULT_THRESHOLD = AdaptiveSettings(am1=0.0, am2=0.0).convergence_threshold
DEFAULT_HOLD = AdaptiveSettings(am1=0.0, am2=0.0).convergence_hold_samples
#: settings per vectorised block of the kernel (its state stays in the first-level cache)
BLOCK = 128
#: a task holds at least this many settings, unless its recording has fewer
MIN_CHUNK = 32
#: below this many (row × setting) RLS steps in all, a sweep runs in-process
IN_PROCESS_STEPS = 5_000_000
#: guard thresholds of the online design (workbench.simulation's COMMON_FACTOR_FLOOR, STATIC_GAIN_FLOOR)
COMMON_FACTOR_FLOOR = 1e-3
STATIC_GAIN_FLOOR = 0.05


def _rho(value: float) -> bool:
    return 0.0 < value <= 1.0


def _positive(value: float) -> bool:
    return value > 0.0


def _finite(value: float) -> bool:
    return True


#: grid key -> (test, accepted values in words)
GRID_KEYS = {
    "rho": (_rho, "in (0, 1]"),
    "p0": (_positive, "> 0"),
    "am1": (_finite, "finite"),
    "am2": (_finite, "finite"),
}

#: the table's columns, in order
COLUMNS = ("recording", "axis", "setting", *SETTING_KEYS, "a1", "a2", "b0", "b1", "converged_at_s",
           "prediction_nrmse", "theta_error", "design_guard", "design_reason", "closed_loop_radius",
           "design_plant")


@dataclass(frozen=True)
class GridAxis:
    """One ``--grid`` option: ``key`` and its ``values`` (in the given order)."""

    text: str
    key: str
    values: tuple


def parse_grid(text: str) -> GridAxis:
    """``key=start:stop:count`` (``count`` evenly spaced values, ends included) or ``key=v1,v2,...``
    -> :class:`GridAxis`. An unknown key, a malformed value, ``count`` < 1, or a value out of range
    raises :class:`InputError` naming it and what is accepted."""
    key, equals, rest = text.strip().partition("=")
    key = key.strip()
    if not equals:
        raise InputError(f"--grid {text!r}: expected KEY=START:STOP:COUNT or KEY=V1,V2,... "
                         f"with KEY one of {', '.join(GRID_KEYS)}")
    if key not in GRID_KEYS:
        raise InputError(f"--grid {text!r}: unknown key {key!r}; accepted keys: {', '.join(GRID_KEYS)}")
    test, words = GRID_KEYS[key]

    def number(part: str) -> float:
        try:
            value = float(part)
        except ValueError:
            raise InputError(f"--grid {text!r}: {part.strip()!r} is not a number") from None
        if not (math.isfinite(value) and test(value)):
            raise InputError(f"--grid {text!r}: {key} must be finite and {words}, got {part.strip()!r}")
        return value

    if ":" in rest:
        parts = rest.split(":")
        if len(parts) != 3:
            raise InputError(f"--grid {text!r}: a range is START:STOP:COUNT, got {rest!r}")
        start, stop = number(parts[0]), number(parts[1])
        try:
            count = int(parts[2])
        except ValueError:
            raise InputError(f"--grid {text!r}: COUNT must be a whole number >= 1, got {parts[2].strip()!r}") from None
        if count < 1:
            raise InputError(f"--grid {text!r}: COUNT must be a whole number >= 1, got {count}")
        if count == 1 and start != stop:
            raise InputError(f"--grid {text!r}: COUNT 1 needs START == STOP; give a single value as {key}=VALUE")
        values = tuple(float(v) for v in np.linspace(start, stop, count))
    else:
        parts = [part for part in rest.split(",")]
        if not rest.strip() or any(not part.strip() for part in parts):
            raise InputError(f"--grid {text!r}: empty value in the list {rest!r}")
        values = tuple(number(part) for part in parts)
    return GridAxis(text=text.strip(), key=key, values=values)


@dataclass(frozen=True)
class SweepData:
    """What a task needs of one recording's axis: its ARX rows and the design context.

    ``name`` names the recording in the table; ``defaults`` the setting a key takes when the grid does
    not name it (the logged ρ, P(0), Am, else the paper's); ``integral`` and ``max_pole_radius`` as
    the online design; ``reference_theta`` (4,) the plant the designs are checked on (the true θ
    when known, else least squares over all rows) and ``reference_kind`` which one it is.
    """

    name: str
    data: ArxData
    defaults: dict
    threshold: float
    hold: int
    integral: bool
    max_pole_radius: float
    reference_theta: np.ndarray
    reference_kind: str


def sweep_data(name: str, recording, axis: str) -> SweepData:
    """The :class:`SweepData` of ``axis`` of ``recording``; :class:`InputError` when it lacks the signals."""
    data = arx_data(recording, axis)
    adaptive = recording.metadata.get("controllers", {}).get(f"adaptive_{axis}")
    fallback = getattr(default_controllers(), f"adaptive_{axis}")
    adaptive = adaptive if isinstance(adaptive, dict) else {}
    online = data.settings

    def number(key: str, default: float) -> float:
        value = adaptive.get(key, default)
        return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else float(default)

    defaults = {"rho": online.rho if online is not None else PAPER_RHO,
                "p0": online.p0 if online is not None else PAPER_P0,
                "am1": number("am1", fallback.am1), "am2": number("am2", fallback.am2)}
    if data.true_theta is not None:
        reference, kind = np.asarray(data.true_theta, float), "true"
    else:
        reference, kind = np.linalg.lstsq(data.regressors, data.outputs, rcond=None)[0], "least squares"
    return SweepData(name=name, data=data, defaults=defaults,
                     threshold=online.convergence_threshold if online is not None else DEFAULT_THRESHOLD,
                     hold=online.convergence_hold_samples if online is not None else DEFAULT_HOLD,
                     integral=bool(adaptive.get("integral_action", fallback.integral_action)),
                     max_pole_radius=number("max_pole_radius", fallback.max_pole_radius),
                     reference_theta=reference, reference_kind=kind)


def grid_settings(axes, defaults: dict) -> np.ndarray:
    """Every combination of the grid ``axes`` (:class:`GridAxis`), the other keys at ``defaults``:
    (S, 4) array of (ρ, P0, am1, am2), the last given axis varying fastest. A key given twice, or
    an Am with a root on or outside the unit circle, raises :class:`InputError`."""
    keys = [axis.key for axis in axes]
    repeated = sorted({key for key in keys if keys.count(key) > 1})
    if repeated:
        raise InputError(f"--grid: key {repeated[0]!r} given more than once; give all its values in one --grid")
    given = {axis.key: axis.values for axis in axes}
    columns = [given.get(key, (defaults[key],)) for key in SETTING_KEYS]
    settings = np.array(list(itertools.product(*columns)), dtype=float).reshape(-1, len(SETTING_KEYS))
    for am1, am2 in {(row[2], row[3]) for row in settings}:
        if _root_radius(am1, am2) >= 1.0:
            raise InputError(f"--grid: Am = q² + ({am1:g}) q + ({am2:g}) has a root on or outside the unit circle; "
                             "am1, am2 must place the desired poles inside it")
    return settings


def _root_radius(a1: float, a2: float) -> float:
    return float(np.max(np.abs(np.roots([1.0, a1, a2]))))


@dataclass(frozen=True)
class RlsSweep:
    """The RLS of S settings over the same rows: final θ̂ (S, 4), the row index at which eq. 17 first
    held for ``hold`` excited rows in a row (S,) (−1: never), and the sum of squared a-priori
    errors from row ``skip`` on (S,) in mm²."""

    theta: np.ndarray
    converged_index: np.ndarray
    error_sum_squares: np.ndarray


def rls_sweep(regressors: np.ndarray, outputs: np.ndarray, excited: np.ndarray, rho: np.ndarray, p0: np.ndarray,
              *, theta0: np.ndarray, threshold: float, hold: int, skip: int = 0) -> RlsSweep:
    """RLS with forgetting ρ_s from θ̂(0) = ``theta0``, P(0) = p0_s·I, for every setting s at once.

    Parameters
    ----------
    regressors : (N, 4) φ(t); outputs : (N,) s(t) in mm; excited : (N,) bool, rows counted by eq. 17.
    rho, p0 : (S,) forgetting factor in (0, 1] and initial covariance scale > 0 of each setting.
    theta0 : (4,) initial estimate. threshold : ζ of eq. 17; hold : excited rows in a row it must hold.
    skip : rows left out of the error sum (the start-up transient).
    """
    regressors = np.ascontiguousarray(regressors, dtype=float)
    outputs = np.ascontiguousarray(outputs, dtype=float)
    excited = np.ascontiguousarray(excited, dtype=np.bool_)
    rho = np.ascontiguousarray(rho, dtype=float).ravel()
    p0 = np.ascontiguousarray(p0, dtype=float).ravel()
    count = outputs.shape[0]
    if regressors.shape != (count, 4) or excited.shape != (count,):
        raise ValueError(f"regressors must be (N, 4) and outputs, excited (N,), got {regressors.shape}, "
                         f"{outputs.shape}, {excited.shape}")
    if rho.shape != p0.shape:
        raise ValueError(f"rho and p0 must have the same length, got {rho.shape} and {p0.shape}")
    if not (np.all(rho > 0.0) and np.all(rho <= 1.0) and np.all(p0 > 0.0) and np.all(np.isfinite(p0))):
        raise ValueError("every rho must be in (0, 1] and every p0 finite and > 0")
    if hold < 1 or not threshold > 0:
        raise ValueError(f"hold must be >= 1 and threshold > 0, got {hold!r} and {threshold!r}")
    theta = np.empty((rho.size, 4))
    converged = np.empty(rho.size, dtype=np.int64)
    squares = np.empty(rho.size)
    for start in range(0, rho.size, BLOCK):
        part = slice(start, start + BLOCK)
        _rls_block(regressors, outputs, excited, rho[part], p0[part], np.asarray(theta0, float), float(threshold),
                   int(hold), int(skip), theta[part], converged[part], squares[part])
    return RlsSweep(theta=theta, converged_index=converged, error_sum_squares=squares)


@njit(cache=True, error_model="numpy")
def _rls_row(phi, outputs, rho, state, errors, t):
    """One row t for every setting of a block: the arithmetic of rls_update_into, in its order.

    ``state`` (14, S): θ̂ (rows 0-3) and the upper triangle of P (rows 4-13: P00 P01 P02 P03 P11 P12
    P13 P22 P23 P33); ``errors`` (S,) receives the a-priori errors. Written over settings so that it
    vectorises; ``error_model="numpy"`` keeps division-by-zero checks out of the loop.
    """
    f0, f1, f2, f3 = phi[t, 0], phi[t, 1], phi[t, 2], phi[t, 3]
    y = outputs[t]
    for s in range(rho.shape[0]):
        r = rho[s]
        a0, a1, a2, a3 = state[0, s], state[1, s], state[2, s], state[3, s]
        q00, q01, q02, q03 = state[4, s], state[5, s], state[6, s], state[7, s]
        q11, q12, q13 = state[8, s], state[9, s], state[10, s]
        q22, q23, q33 = state[11, s], state[12, s], state[13, s]
        k0 = 0.0 + q00 * f0 + q01 * f1 + q02 * f2 + q03 * f3
        k1 = 0.0 + q01 * f0 + q11 * f1 + q12 * f2 + q13 * f3
        k2 = 0.0 + q02 * f0 + q12 * f1 + q22 * f2 + q23 * f3
        k3 = 0.0 + q03 * f0 + q13 * f1 + q23 * f2 + q33 * f3
        denominator = r + f0 * k0 + f1 * k1 + f2 * k2 + f3 * k3
        error = y - f0 * a0 - f1 * a1 - f2 * a2 - f3 * a3
        errors[s] = error
        state[0, s] = a0 + k0 / denominator * error
        state[1, s] = a1 + k1 / denominator * error
        state[2, s] = a2 + k2 / denominator * error
        state[3, s] = a3 + k3 / denominator * error
        state[4, s] = (q00 - k0 * k0 / denominator) / r
        state[5, s] = (q01 - k0 * k1 / denominator) / r
        state[6, s] = (q02 - k0 * k2 / denominator) / r
        state[7, s] = (q03 - k0 * k3 / denominator) / r
        state[8, s] = (q11 - k1 * k1 / denominator) / r
        state[9, s] = (q12 - k1 * k2 / denominator) / r
        state[10, s] = (q13 - k1 * k3 / denominator) / r
        state[11, s] = (q22 - k2 * k2 / denominator) / r
        state[12, s] = (q23 - k2 * k3 / denominator) / r
        state[13, s] = (q33 - k3 * k3 / denominator) / r


@njit(cache=True, error_model="numpy")
def _rls_block(phi, outputs, excited, rho, p0, theta0, threshold, hold, skip, theta_out, converged_out, squares_out):
    """Every row for one block of settings; eq. 17 as the online identifier tests it (relative_change
    with ARX_GROUPS on excited rows: a hold counter reset by a larger change)."""
    count = rho.shape[0]
    state = np.zeros((14, count))
    previous = np.empty((4, count))
    errors = np.empty(count)
    squares = np.zeros(count)
    held = np.zeros(count, dtype=np.int64)
    converged = np.full(count, -1, dtype=np.int64)
    for s in range(count):
        for i in range(4):
            state[i, s] = theta0[i]
        state[4, s] = state[8, s] = state[11, s] = state[13, s] = p0[s]
    for t in range(outputs.shape[0]):
        if excited[t]:
            previous[:, :] = state[:4, :]
        _rls_row(phi, outputs, rho, state, errors, t)
        if t >= skip:
            for s in range(count):
                squares[s] += errors[s] * errors[s]
        if excited[t]:
            for s in range(count):
                if converged[s] >= 0:
                    continue
                scale_a = max(abs(previous[0, s]), abs(previous[1, s]))
                scale_b = max(abs(previous[2, s]), abs(previous[3, s]))
                if scale_a == 0.0 or scale_b == 0.0:
                    change = math.inf
                else:
                    change = max(max(abs(state[0, s] - previous[0, s]), abs(state[1, s] - previous[1, s])) / scale_a,
                                 max(abs(state[2, s] - previous[2, s]), abs(state[3, s] - previous[3, s])) / scale_b)
                if change < threshold:
                    held[s] += 1
                    if held[s] >= hold:
                        converged[s] = t
                else:
                    held[s] = 0
    for s in range(count):
        for i in range(4):
            theta_out[s, i] = state[i, s]
        converged_out[s] = converged[s]
        squares_out[s] = squares[s]


@njit(cache=True)
def _designs(theta, am1, am2, integral, max_pole_radius, reference, guards, radii):
    """Guarded design from each final θ̂ (as online: A0 = q² with integral action, else q; sign of
    B(1) positive), and the largest closed-loop pole radius of it on the ``reference`` plant."""
    A0 = np.zeros(3 if integral else 2)
    A0[0] = 1.0
    A = np.array([1.0, reference[0], reference[1]])
    B = np.array([reference[2], reference[3]])
    for s in range(theta.shape[0]):
        Am = np.array([1.0, am1[s], am2[s]])
        R, S, T, reason = design_rst_from_theta(theta[s], Am, A0, integral, 1.0, COMMON_FACTOR_FLOOR,
                                                STATIC_GAIN_FLOOR, max_pole_radius)
        guards[s] = reason
        radii[s] = np.nan
        if reason != GUARD_OK:
            continue
        size = A.shape[0] + R.shape[0] - 1
        characteristic = np.zeros(size)
        for i in range(A.shape[0]):
            for j in range(R.shape[0]):
                characteristic[i + j] += A[i] * R[j]
        offset = size - (B.shape[0] + S.shape[0] - 1)
        for i in range(B.shape[0]):
            for j in range(S.shape[0]):
                characteristic[offset + i + j] += B[i] * S[j]
        first = 0
        while first < size - 1 and characteristic[first] == 0.0:
            first += 1
        roots = np.roots(characteristic[first:].astype(np.complex128))
        radius = 0.0
        for root in roots:
            radius = max(radius, abs(root))
        radii[s] = radius


@dataclass(frozen=True)
class SweepTask:
    """One unit of work: settings ``first`` .. ``first + len(settings)`` (S, 4) of ``data`` (index
    ``order`` among the sweep's recording axes)."""

    order: int
    first: int
    settings: np.ndarray


def plan_tasks(datas, axes, *, workers: int) -> tuple:
    """Cut the sweep into tasks: ``(settings per data (list of (S, 4)), tasks)``, about four tasks
    per worker in all, each of at least :data:`MIN_CHUNK` settings."""
    grids = [grid_settings(axes, data.defaults) for data in datas]
    chunks_per_data = max(1, math.ceil(4 * workers / max(len(datas), 1)))
    tasks = []
    for order, settings in enumerate(grids):
        size = max(MIN_CHUNK, math.ceil(settings.shape[0] / chunks_per_data))
        for first in range(0, settings.shape[0], size):
            tasks.append(SweepTask(order=order, first=first, settings=settings[first:first + size]))
    return grids, tasks


def run_task(data: SweepData, task: SweepTask) -> dict:
    """Run one task: the table's columns (without ``recording``, ``axis``) for its settings."""
    rows = data.data
    settings = task.settings
    theta0 = rows.settings.theta0 if rows.settings is not None else DEFAULT_THETA0
    skip = rows.outputs.size // 100
    result = rls_sweep(rows.regressors, rows.outputs, rows.excited, settings[:, 0], settings[:, 1],
                       theta0=theta0, threshold=data.threshold, hold=data.hold, skip=skip)
    scored = rows.outputs[skip:]
    spread = float(np.std(scored))
    nrmse = np.sqrt(result.error_sum_squares / scored.size) / spread if spread > 0 else np.full(settings.shape[0], np.inf)
    index = result.converged_index
    converged_at = np.where(index >= 0, rows.t_ns[np.maximum(index, 0)] / 1e9, np.nan)
    if rows.true_theta is not None:
        true = np.asarray(rows.true_theta, float)
        scale = np.array([max(abs(true[0]), abs(true[1]))] * 2 + [max(abs(true[2]), abs(true[3]))] * 2)
        theta_error = np.max(np.abs(result.theta - true) / scale, axis=1)
    else:
        theta_error = np.full(settings.shape[0], np.nan)
    guards = np.empty(settings.shape[0], dtype=np.int64)
    radii = np.empty(settings.shape[0])
    _designs(result.theta, np.ascontiguousarray(settings[:, 2]), np.ascontiguousarray(settings[:, 3]),
             data.integral, data.max_pole_radius, np.asarray(data.reference_theta, float), guards, radii)
    return {"setting": np.arange(task.first, task.first + settings.shape[0]),
            **{key: settings[:, i] for i, key in enumerate(SETTING_KEYS)},
            **{name: result.theta[:, i] for i, name in enumerate(("a1", "a2", "b0", "b1"))},
            "converged_at_s": converged_at, "prediction_nrmse": nrmse, "theta_error": theta_error,
            "design_guard": guards, "closed_loop_radius": radii}


def _run_indexed(data, task, index):
    return index, run_task(data, task)


def sweep(datas, axes=(), *, workers: int | None = None, scheduler=None, progress: bool = False):
    """Run the grid ``axes`` (:class:`GridAxis`) over every :class:`SweepData` in ``datas``.

    ``workers`` local processes (default: the CPU count; 1 or a small sweep runs in-process);
    ``scheduler`` a ``dask.distributed.Client`` or a scheduler address runs the same tasks on that
    cluster instead. ``progress`` shows a tqdm bar on stderr. Returns a pandas DataFrame with
    :data:`COLUMNS`, sorted by (recording, axis, setting) as given.
    """
    import pandas as pd

    datas = list(datas)
    if not datas:
        raise InputError("a sweep needs at least one recording")
    workers = max(1, int(workers or os.cpu_count() or 1))
    grids, tasks = plan_tasks(datas, axes, workers=workers)
    total = sum(grid.shape[0] for grid in grids)
    bar = None
    if progress:
        from tqdm import tqdm
        bar_options = dict(total=total, unit="setting", file=sys.stderr, mininterval=0.2, desc="sweep")
    results = [None] * len(tasks)

    def finished(index, columns):
        results[index] = columns
        if bar is not None:
            bar.update(tasks[index].settings.shape[0])

    steps = sum(grid.shape[0] * data.data.outputs.size for grid, data in zip(grids, datas))
    if scheduler is not None:
        def start() -> None:  # the bar appears once the scheduler answers
            nonlocal bar
            bar = tqdm(**bar_options) if progress else None
        _run_on_dask(scheduler, datas, tasks, finished, start=start)
    elif workers == 1 or steps < IN_PROCESS_STEPS or len(tasks) == 1:
        bar = tqdm(**bar_options) if progress else None
        for index, task in enumerate(tasks):
            finished(index, run_task(datas[task.order], task))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # fork: workers start at once with the modules (and compiled kernels) already loaded
        context = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else None)
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context) as pool:
            futures = [pool.submit(_run_indexed, datas[task.order], task, index) for index, task in enumerate(tasks)]
            bar = tqdm(**bar_options) if progress else None
            for future in as_completed(futures):
                finished(*future.result())
    if bar is not None:
        bar.close()
    return _table(datas, tasks, results, pd)


def _run_on_dask(scheduler, datas, tasks, finished, *, start=lambda: None) -> None:
    from dask.distributed import Client, as_completed

    client = scheduler if isinstance(scheduler, Client) else None
    own = client is None
    if own:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as error:
            raise InputError(f"--scheduler {scheduler!r}: cannot connect to a Dask scheduler there ({error})") from None
    start()
    try:
        tag = uuid.uuid4().hex
        # random keys: with hashed ones the same data scattered by a second client took the first client's key,
        # and once (a CI run, 2026-12-24) the second client's tasks then waited for ever, as if the key were
        # released under them
        scattered = [client.scatter(data, hash=False) for data in datas]
        futures = [client.submit(_run_indexed, scattered[task.order], task, index, key=f"sweep-{tag}-{index}", pure=False)
                   for index, task in enumerate(tasks)]
        for future in as_completed(futures):
            finished(*future.result())
    finally:
        if own:
            client.close()


def _table(datas, tasks, results, pd):
    parts = []
    for task, columns in zip(tasks, results):
        data = datas[task.order]
        count = task.settings.shape[0]
        frame = pd.DataFrame({"recording": [data.name] * count, "axis": [data.data.axis] * count, **columns})
        frame["order"] = task.order
        frame["design_reason"] = [GUARD_REASONS[int(code)] for code in frame["design_guard"]]
        frame["design_plant"] = data.reference_kind
        parts.append(frame)
    table = pd.concat(parts, ignore_index=True).sort_values(["order", "setting"], kind="stable")
    return table.drop(columns="order").reset_index(drop=True)[list(COLUMNS)]
