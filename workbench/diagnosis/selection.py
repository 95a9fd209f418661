"""Forward selection of the candidate terms on held-out error, an information criterion, the interval and the force
share; profile intervals of shapes."""
from __future__ import annotations

import math

import numpy as np
from scipy import stats

from workbench.diagnosis.ambiguity import COLLINEAR_SHARE, _ambiguities
from workbench.diagnosis.regression import _BesideFixed, _effective_samples, _fit, _hac_covariance, _rms
from workbench.diagnosis.terms import Term, _candidates, _load_into_spring, _refine_ripple, _step_candidate


MAX_TERMS = 8
#: a Stribeck hump fitted apart on the rows slowing towards rest and on those speeding up from it: both above zero,
#: the smaller at least this share of the larger (the filter's rounding and the stick at a reversal part them by
#: tens of percent; a Coulomb friction's breakaway after a stick leaves a hump on the second half only)
HALVES_AGREE = 0.5


def _held_out_ssr(design: np.ndarray, target: np.ndarray, rows: np.ndarray, folds: list) -> float:
    """Sum over the held-out masks ``folds`` of the squared error on each, of a fit on ``rows`` outside it."""
    total = 0.0
    for fold in folds:
        c, _ = _fit(design[rows & ~fold], target[rows & ~fold])
        error = target[fold] - design[fold] @ c
        total += float(error @ error)
    return total


def _select(rows, target, base, train, folds, real, threshold, *, with_sim, only, step_rows=None, start=()) -> list:
    """Forward selection of catalogue terms after those of ``start``, each round followed by a backward check: a
    term that no longer passes the tests beside the terms chosen after it (a spring that stood in for a step) is
    dropped, and not offered again. The tests (see :mod:`workbench.diagnosis`): size, BIC (Wald form) and HAC on the
    rows ``train``, the held-out error on the masks ``folds`` (none: no held-out test)."""
    accepted: list = list(start)
    dropped: set = set()  # ids, and the periods of dropped ripples (other ripples stay candidates)
    for _ in range(MAX_TERMS):  # rounds of forward selection, ripple refinement and the backward check
        accepted = _forward(accepted, rows, target, base, train, folds, real, threshold, with_sim=with_sim,
                            only=only, step_rows=step_rows, dropped=dropped)
        side_band = None
        for index, term in enumerate(accepted):  # a step's time and a ripple's period again, beside the terms after it
            if term.id not in ("step_disturbance", "force_ripple"):
                continue
            others = np.column_stack([base] + [t.columns for j, t in enumerate(accepted) if j != index])
            if term.id == "step_disturbance":
                # its time placed again beside them: chosen before a spring or a load, it was placed on their force
                coefficients, _ = _fit(others[train], target[train])
                on = real.astype(float) if step_rows is None else real * step_rows
                accepted[index] = _step_candidate(rows, target - others @ coefficients, train & real, on) or term
            else:
                avoid = tuple(t.shape["period_m"] for j, t in enumerate(accepted) if j != index and t.id == "force_ripple")
                accepted[index], pinned = _refine_ripple(term, rows, others, target, train, real.astype(float), avoid)
                if pinned and side_band is None:
                    side_band = index
        failing = side_band if side_band is not None else _first_failing(accepted, base, target, train, folds, threshold)
        if failing is None:
            break
        term = accepted.pop(failing)
        dropped.add(term.shape["period_m"] if term.id == "force_ripple" else term.id)
    return _load_into_spring(accepted, rows, train, real)


def _friction_in_the_load(rows, target, base, accepted, selection, folds, real, threshold, *, with_sim,
                          step_rows) -> list:
    """``accepted`` with a load that cannot be told from a Coulomb friction (one constant in one-direction motion)
    made that friction, where a Stribeck hump then passes the tests beside it: a force higher near rest than when
    sliding is friction, which a constant load does not make. Else ``accepted`` as it is."""
    ids = {t.id for t in accepted}
    if "load_force" not in ids or ids & {"coulomb_friction", "stribeck_friction"}:
        return accepted
    pairs = _ambiguities(rows, target, base, accepted, selection, real, with_sim, None)
    if not any(group["ids"] == ["load_force", "coulomb_friction"] for group in pairs):
        return accepted
    others = [t for t in accepted if t.id != "load_force"]
    # at the stops the loop holds the force it pushed against the friction: the friction's column is the load's
    # there (the held direction), and the sliding sign where the axis moves
    column = np.where(rows.held_direction != 0, rows.held_direction, rows.coulomb_sign) * real
    coulomb = Term("coulomb_friction", column[:, None], lambda c, _: {"Fc_N": c[0]},
                   "velocity: a force opposing the motion, held by the loop at the stops",
                   "a force of constant size opposing the motion (dry friction); in one-direction motion its level "
                   "cannot be told from a constant load")
    swapped = _select(rows, target, base, selection, folds, real, threshold, with_sim=with_sim,
                      only=("stribeck_friction",), step_rows=step_rows, start=others + [coulomb])
    return swapped if "stribeck_friction" in {t.id for t in swapped} else accepted


def _shared_by_recording(shared: list, base: np.ndarray, target: np.ndarray, sim_rows: np.ndarray,
                         real_rows: np.ndarray) -> list:
    """The terms of ``shared`` (found on the simulation's rows) that the recording shares: a term other than a
    ripple is dropped, the worst first, while leaving it out lowers the squared error on ``real_rows`` of the
    fit on ``sim_rows`` (a simulation whose loop answered its sensor noise with far more force than the recording's
    showed a mass change of -51 % against its own model, one that the recording's run did not make)."""
    kept = list(shared)

    def real_error(terms):
        design = np.column_stack([base] + [t.columns for t in terms if t.id != "force_ripple"])
        coefficients, _ = _fit(design[sim_rows], target[sim_rows])
        residual = (target - design @ coefficients)[real_rows]
        return float(residual @ residual)
    while True:
        now = real_error(kept)
        without = [(real_error(kept[:i] + kept[i + 1:]), i) for i, t in enumerate(kept) if t.id != "force_ripple"]
        if not without or min(without)[0] >= now:
            return kept
        kept.pop(min(without)[1])


def _first_failing(accepted, base, target, train, folds, threshold) -> int | None:
    """Index of the first accepted term (not one another completes) that fails the tests beside all the others
    and ``base``, or None."""
    for index, term in enumerate(accepted):
        if any(other.completes == term.id for other in accepted):
            continue
        others = accepted[:index] + accepted[index + 1:]
        without = np.column_stack([base] + [t.columns for t in others])
        now = _baseline(without, target, train, folds)
        if _trial(term, without, others, base.shape[1], target, train, folds, threshold, now) is None:
            return index
    return None


def _forward(accepted, rows, target, base, train, folds, real, threshold, *, with_sim, only, step_rows,
             dropped) -> list:
    """``accepted`` with the best passing candidate added, round after round, until none passes."""
    accepted = list(accepted)
    design = np.column_stack([base] + [t.columns for t in accepted])
    coefficients, _ = _fit(design[train], target[train])
    full_residual = target - design @ coefficients
    while len(accepted) < MAX_TERMS:
        # the searched candidates (a ripple's spectrum, a step's scan) are not built where they are not offered
        unoffered = () if only is None else tuple(c for c in ("force_ripple", "step_disturbance") if c not in only)
        candidates = _candidates(rows, full_residual, train, accepted, with_sim=with_sim, real=real, design=design,
                                 step_rows=step_rows, dropped=tuple(dropped) + unoffered)
        candidates = [c for c in candidates if (only is None or c.id in only) and c.id not in dropped]
        now = _baseline(design, target, train, folds)
        trials = [(term, _trial(term, design, accepted, base.shape[1], target, train, folds, threshold, now))
                  for term in candidates]
        trials = [(result, term) for term, result in trials if result is not None]
        if not trials:
            break
        (_, trial, coefficients, _), term = min(trials, key=lambda pair: pair[0][0])
        if term.id == "force_ripple":
            avoid = tuple(t.shape["period_m"] for t in accepted if t.id == "force_ripple")
            refined, pinned = _refine_ripple(term, rows, design, target, train, real.astype(float), avoid)
            if pinned:  # a side band of an accepted ripple: neither period is offered again
                dropped.update((term.shape["period_m"], refined.shape["period_m"]))
                continue
            term = refined
            trial = np.column_stack([design, term.columns])
            coefficients, _ = _fit(trial[train], target[train])
        full_residual = target - trial @ coefficients
        design = trial
        accepted.append(term)
    return accepted


def _baseline(design: np.ndarray, target: np.ndarray, train: np.ndarray, folds: list) -> tuple:
    """What a candidate is measured against: (effective samples, held-out error) of ``design``."""
    _, residual = _fit(design[train], target[train])
    held_out = _held_out_ssr(design, target, train, folds) if folds else 0.0
    return _effective_samples(residual), held_out


def _trial(term, design, accepted, base_width, target, train, folds, threshold, now) -> tuple | None:
    """``term`` added to ``design`` (the base and the ``accepted`` terms' columns): (score, design, coefficients,
    training residual) when it passes the size, BIC (Wald form), HAC, sign and held-out tests against ``now`` (see
    :func:`_baseline`), else None. The score is the held-out error (without folds, the training error)."""
    n_eff, held_out_now = now
    trial = np.column_stack([design, term.columns])
    c, r = _fit(trial[train], target[train])
    if not np.all(np.isfinite(c)):
        return None
    k = term.columns.shape[1]
    tested = np.array(term.essential or range(k)) + (trial.shape[1] - k)
    sized = np.r_[_columns_of(term.completes, accepted, base_width), tested]
    if _rms(trial[train][:, sized] @ c[sized]) < threshold:
        return None
    # columns the design already holds (a spring's slope on a sine is the refitted mass) cannot be told from it
    if not _kept_apart(design[train], trial[train][:, tested], COLLINEAR_SHARE):
        return None
    cov = _hac_covariance(trial[train], r)[np.ix_(tested, tested)]
    try:
        wald = float(c[tested] @ np.linalg.solve(cov, c[tested]))
    except np.linalg.LinAlgError:
        return None
    if not wald > max(stats.chi2.ppf(0.95, tested.size), tested.size * np.log(n_eff)) or not _physical(term, c[-k:]):
        return None
    if term.speeding_split is not None:
        # a function of speed acts slowing down and speeding up: both halves' coefficients above zero, the smaller
        # at least HALVES_AGREE of the larger (a breakaway after a stick is a transient of the second half only)
        halves, _ = _fit(np.column_stack([design, term.speeding_split])[train], target[train])
        if not (np.all(halves[-2:] > 0) and np.min(halves[-2:]) >= HALVES_AGREE * np.max(halves[-2:])):
            return None
    score = _held_out_ssr(trial, target, train, folds) if folds else float(r @ r)
    if folds and not score < held_out_now * (1 - 1e-3):
        return None
    if term.essential:
        # the essential columns must earn their place beside the others alone (a spring's slope beside its
        # constant, which alone is a load): their Wald statistic above, and the held-out error against the term
        # without them
        rest = [j for j in range(k) if j not in term.essential]
        nested = np.column_stack([design, term.columns[:, rest]])
        if folds and not score < _held_out_ssr(nested, target, train, folds) * (1 - 1e-3):
            return None
    return score, trial, c, r


def _large_enough(accepted: list, base: np.ndarray, ramps: np.ndarray, target: np.ndarray, rows: np.ndarray,
                  threshold: float) -> list:
    """``accepted`` without the terms whose force, fitted on the rows ``rows`` beside ``base``, the others and
    ``ramps``, has an RMS there below ``threshold`` (N), or whose coefficients so fitted are no longer physical (a
    Stribeck hump fallen below the sliding level: blind seed 4's table Coulomb friction 094): the first such term
    dropped, again until none is (a term another completes is sized with it)."""
    accepted = list(accepted)
    while accepted:
        design = np.column_stack([base] + [t.columns for t in accepted] + [ramps])[rows]
        c, _ = _fit(design, target[rows])
        small = None
        start = base.shape[1]
        for index, term in enumerate(accepted):
            own = np.arange(start, start + term.columns.shape[1])
            start += term.columns.shape[1]
            if any(other.completes == term.id for other in accepted):
                continue
            sized = np.r_[_columns_of(term.completes, accepted, base.shape[1]), own]
            if _rms(design[:, sized] @ c[sized]) < threshold or not _physical(term, c[own]):
                small = index
                break
        if small is None:
            break
        accepted.pop(small)
    return accepted


def _kept_apart(others: np.ndarray, own: np.ndarray, share: float) -> bool:
    """Whether the columns ``own`` keep more than 1 − ``share`` of their square sum apart from (not fitted by) the
    columns ``others``."""
    _, apart = _fit(others, own)
    return float(np.sum(apart**2)) > (1 - share) * float(np.sum(own**2))


def _all_apart(design: np.ndarray, accepted: list, offset: int, shares: list) -> bool:
    """Whether every accepted term's tested columns keep more than 1 − its share in ``shares`` of their square sum
    apart from the other columns of ``design`` (the base of ``offset`` columns, the terms' columns in order, more)."""
    start = offset
    for term, share in zip(accepted, shares):
        k = term.columns.shape[1]
        tested = start + np.array(term.essential or range(k))
        if not _kept_apart(np.delete(design, np.arange(start, start + k), axis=1), design[:, tested], share):
            return False
        start += k
    return True


def _columns_of(term_id: str, accepted: list, offset: int) -> np.ndarray:
    """Indices of the columns of the accepted term ``term_id`` in the design (base of ``offset`` columns,
    then the accepted terms' columns in order); empty when there is none."""
    start = offset
    for term in accepted:
        if term.id == term_id:
            return np.arange(start, start + term.columns.shape[1])
        start += term.columns.shape[1]
    return np.arange(0)


def _physical(term: Term, coefficients: np.ndarray) -> bool:
    """Signs the simulator's catalogue can represent (friction opposes motion, Fs ≥ Fc, k ≥ 0, a mass that stays
    positive, a gain > 0), and a delay of half a sample or more (the hold's half sample and shorter lags are the
    nominal model's)."""
    if term.id in ("mass_change", "force_gain"):  # relative changes of the simulation's mass and force
        return 1.0 + coefficients[0] > 0
    if term.id == "coulomb_friction":
        return coefficients[0] > 0
    if term.id == "stribeck_friction":
        return coefficients[-1] > 0
    if term.id == "position_spring":
        return coefficients[0] > 0
    if term.id == "command_delay":  # in samples: shorter than half a sample, a delay belongs to the nominal model
        return coefficients[0] >= 0.5
    return True


def _shape_interval(term: Term, design: np.ndarray, own: np.ndarray, target: np.ndarray, rows: np.ndarray) -> tuple:
    """``(low, high)``: the 95 % profile interval of ``term``'s shape parameter, the term's columns ``own`` of
    ``design`` made at each value of its grid and the design refitted on ``rows``: the values whose error stays
    within exp(χ²₁(0.95) / n_eff) of the least (the likelihood ratio with the effective sample size of the
    correlated residual), out to the first grid value beyond (or the grid's end)."""
    value = next(iter(term.shape.values()))
    grid = np.unique(np.r_[term.shape_grid, value])
    y = target[rows]
    beside = _BesideFixed(np.delete(design, own, axis=1)[rows], y)
    errors = np.array([beside.ssr_with(term.reshaped(candidate)[rows]) for candidate in grid])
    _, residual = _fit(design[rows], y)
    best = int(np.argmin(errors))
    within = errors <= errors[best] * math.exp(stats.chi2.ppf(0.95, 1) / _effective_samples(residual))
    low, high = best, best
    while low > 0 and within[low - 1]:
        low -= 1
    while high < grid.size - 1 and within[high + 1]:
        high += 1
    return float(grid[max(low - 1, 0)]), float(grid[min(high + 1, grid.size - 1)])
