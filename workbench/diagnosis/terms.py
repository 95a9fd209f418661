"""The candidate terms of the effect catalogue as regression columns, with their nonlinear shapes searched (ripple
period, Stribeck velocity, step time)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange
from scipy import optimize, stats

from workbench.diagnosis.regression import _BesideFixed, _effective_samples, _fit, _rms


#: a candidate that, in an accepted term's stead, explains this share of what the term explains cannot be told from it
AMBIGUITY_SHARE = 0.9
#: a row is in motion (a move, not a stop's creep or overshoot) where |v| is beyond this many velocity floors
MOVING_FLOORS = 5
#: the Stribeck velocity is searched up to this share of the median speed of motion
STRIBECK_SPEED_SHARE = 0.25
#: a Stribeck velocity is searched only where the hump, seen as the force is, keeps this share of its RMS away from
#: rests (shorter, the filter leaves a rounded trace whose size is no measure of the hump's)
HUMP_SEEN_SHARE = 0.5
MAX_RIPPLES = 4
#: a ripple is sought with at least this many periods in the travel (fewer cannot be told from a smooth
#: function of position: a spring, a load, the refitted mass on a sine)
MINIMUM_RIPPLE_PERIODS = 2.5
#: the spatial spectrum's resolution (period / travel) is taken as at least this share of the period: a ripple's
#: refinement within it of another's is that one's side band, and a look-up ripple is matched within it
RIPPLE_SEARCH_SHARE = 0.05
#: the first refinement grid reaches this share either side of the spectral peak, in steps of 1/400 of the period
RIPPLE_REFINE_SHARE = 0.25


@dataclass(frozen=True)
class Term:
    """One candidate: an effect id, its regressor columns (N, k) on the stacked rows, and how its
    coefficients become the effect's SI parameters (``parameters(coefficients, context) -> dict``)."""

    id: str
    columns: np.ndarray
    parameters: object
    where: str
    explanation: str
    shape: dict = field(default_factory=dict)
    #: columns that must pass the size and significance tests on their own (all of them when empty)
    essential: tuple = ()
    #: the accepted term this one completes into one effect (Stribeck's hump completes a Coulomb friction):
    #: the size test takes the two together, the other tests this term's own columns
    completes: str = ""
    #: (N, 2) a function of speed's one column split into the rows slowing towards rest and those speeding up
    #: from it: the friction acts alike on both, the breakaway after a stick (a transient) only on the second
    speeding_split: np.ndarray | None = None
    #: the shape parameter's values (of the one key of ``shape``) its profile interval is sought on, and the
    #: term's columns at any of them (value -> (N, k)): the shape is searched, so its interval is the profile's
    shape_grid: np.ndarray | None = None
    reshaped: object = None


def _sign(v: np.ndarray, floor: float) -> np.ndarray:
    """sign(v) with a linear zone of half-width ``floor`` (the velocity noise), for samples near rest."""
    return np.clip(v / floor, -1.0, 1.0) if floor > 0 else np.sign(v)


@dataclass(frozen=True)
class _Rows:
    """The stacked rows all terms are evaluated on (training, test and, with --sim, the simulation's rows)."""

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray
    force: np.ndarray
    velocity_floor: float
    #: the filter cut-off of the recording (Hz): a ripple shows only where the motion crosses it slower
    cutoff_hz: float
    #: at rest (|v| below the velocity floor), the direction of the last motion, else 0
    held_direction: np.ndarray | None = None
    #: the same, of the last move (|v| beyond :data:`MOVING_FLOORS` floors), not of a stop's overshoot back
    held_move_direction: np.ndarray | None = None
    #: (N,) int: 1, 2, … on the rows of each stop (|v| below the velocity floor for the filter's reach), 0 elsewhere
    stop_label: np.ndarray | None = None
    #: with --sim, the simulation model's force command on every row (N), which a force gain scales
    force_nominal: np.ndarray | None = None
    #: with --sim, the simulation model's moving mass (kg): the unit of a mass change's coefficient, which must stay > −1
    nominal_mass_kg: float | None = None
    #: the rows within the filter's reach of a rest (:func:`_near_rest`)
    near_rest: np.ndarray | None = None
    #: the Coulomb friction's column: sign(v) at the original rate seen as the force is, but sign(v) of the rows
    #: near a rest (there the static friction holds whatever the drive leaves)
    coulomb_sign: np.ndarray | None = None
    #: the parts' :class:`_FullRate`, for the Stribeck hump seen as the force is (:func:`_hump`, by vs in ``humps``)
    full_rates: tuple = ()
    humps: dict = field(default_factory=dict, repr=False, compare=False)
    #: the recording's sample period (s): a command delay's unit
    period_s: float | None = None


def _rows(parts: list, cutoff_hz: float) -> _Rows:
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    v = cat("v")
    floor = 0.005 * float(np.percentile(np.abs(v), 99))
    held = np.concatenate([_held_direction(p.v, floor) for p in parts])
    held_move = np.concatenate([_held_direction(p.v, floor, MOVING_FLOORS * floor) for p in parts])
    near = np.concatenate([_near_rest(p.v, floor, p.rate_hz, cutoff_hz) for p in parts])
    labels = [_stop_labels(p.v, floor, _filter_reach(p.rate_hz, cutoff_hz)) for p in parts]
    offsets = np.cumsum([0] + [int(label.max()) for label in labels[:-1]])  # each part's stops numbered on
    stop_label = np.concatenate([np.where(label > 0, label + offset, 0) for label, offset in zip(labels, offsets)])
    seen = np.concatenate([p.full_rate.as_the_force(_sign(p.full_rate.v, p.full_rate.floor)) for p in parts])
    return _Rows(cat("t"), cat("x"), v, cat("a"), cat("jerk"), cat("force"), floor, cutoff_hz, held, near_rest=near,
                 coulomb_sign=np.where(near, _sign(v, floor), seen), full_rates=tuple(p.full_rate for p in parts),
                 held_move_direction=held_move, stop_label=stop_label, period_s=parts[0].period_s)


def _near_rest(v: np.ndarray, floor: float, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """(N,) the rows (at ``rate_hz``) within the filter's reach, 2 / ``cutoff_hz`` s, of a rest: |v| below
    ``floor`` (m/s) for that long."""
    reach = _filter_reach(rate_hz, cutoff_hz)
    still = (np.abs(v) < floor).astype(float)
    rest = np.convolve(still, np.ones(reach), "same") >= reach - 0.5
    return np.convolve(rest.astype(float), np.ones(2 * reach + 1), "same") > 0


def _hump(rows: _Rows, vs: float) -> tuple:
    """``(column, seen share)``: the Stribeck hump exp(−(v/vs)²)·sign(v) (vs m/s) on the rows, seen as the force
    is away from rests and zero at rest; and the RMS of the hump so seen over that of the hump at the original
    rate (a hump shorter than the filter passes is seen only as its rounded trace)."""
    if vs not in rows.humps:
        at_rows = np.exp(-(rows.v / vs) ** 2) * (np.abs(rows.v) >= rows.velocity_floor) * _sign(rows.v, rows.velocity_floor)
        humps = [np.exp(-(f.v / vs) ** 2) * _sign(f.v, f.floor) for f in rows.full_rates]
        seen = np.concatenate([f.as_the_force(hump) for f, hump in zip(rows.full_rates, humps)])
        whole = _rms(np.concatenate(humps))
        rows.humps[vs] = np.where(rows.near_rest, at_rows, seen), (_rms(seen) / whole if whole > 0 else 0.0)
    return rows.humps[vs]


def _held_direction(v: np.ndarray, floor: float, beyond: float | None = None) -> np.ndarray:
    """(N,) at the rows at rest (|v| < floor), the sign of the last velocity beyond ``beyond`` (m/s; the floor by
    default) (0 before any motion); 0 where the axis moves."""
    moving = np.abs(v) >= floor
    last = np.maximum.accumulate(np.where(np.abs(v) >= (floor if beyond is None else beyond), np.arange(v.size), -1))
    direction = np.where(last >= 0, np.sign(v[np.maximum(last, 0)]), 0.0)
    return np.where(moving, 0.0, direction)


def _filter_reach(rate_hz: float, cutoff_hz: float) -> int:
    """The filter's reach, 2 / ``cutoff_hz`` s, in samples at ``rate_hz`` (at least one)."""
    return max(1, int(round(2.0 * rate_hz / cutoff_hz)))


def _stop_labels(v: np.ndarray, floor: float, reach: int) -> np.ndarray:
    """(N,) int: 1, 2, … on the rows of each stop (|v| below ``floor``, m/s, for at least ``reach`` samples),
    0 elsewhere."""
    still = np.r_[False, np.abs(v) < floor, False]
    edges = np.flatnonzero(np.diff(still.astype(int)))
    labels = np.zeros(v.size, int)
    for number, (start, end) in enumerate((s, e) for s, e in edges.reshape(-1, 2) if e - s >= reach):
        labels[start:end] = number + 1
    return labels


def _stop_levels(rows: _Rows, on: np.ndarray) -> np.ndarray:
    """(N, 2 stops) a free level and a free ramp in time at each stop on the rows ``on`` (at rest the static
    friction holds whatever force the loop's integrator leaves, and that keeps changing)."""
    label = np.where(on != 0, rows.stop_label, 0)
    at = np.flatnonzero(label > 0)
    numbers, stop = np.unique(label[at], return_inverse=True)  # each stop row's column, 0 … stops − 1
    weight, t = on[at], rows.t[at]
    # filled row by row: the stops are disjoint, so a comparison of every row with every stop was most of the
    # time a long recording took to build them (2.6 s of a 300 s run's 10.8 s diagnosis)
    count = numbers.size
    centre = np.bincount(stop, weight * t, count) / np.maximum(np.bincount(stop, weight, count), 1.0)
    levels = np.zeros((rows.t.size, 2 * count))
    levels[at, stop] = weight
    levels[at, count + stop] = weight * (t - centre[stop])
    return levels


def _spatial_period(rows: _Rows, residual: np.ndarray, mask: np.ndarray, exclude: list) -> tuple | None:
    """The period (m) of the strongest sinusoid of ``residual`` against position (least-squares spectrum
    over moving samples), or None. Periods the filter does not pass (gain ½) on at least a third of the moving
    samples are skipped: such a ripple is seen only at the slowest rows, where anything else near rest fits it."""
    moving = mask & (np.abs(rows.v) > MOVING_FLOORS * rows.velocity_floor)
    if np.count_nonzero(moving) < 50:
        return None
    x, r = rows.x[moving], residual[moving] - residual[moving].mean()
    span = float(np.ptp(x))
    speed = np.abs(rows.v[moving])
    shortest = max(2.5 * float(np.percentile(speed, 10)) / rows.cutoff_hz, float(np.percentile(speed, 100 / 3)) / rows.cutoff_hz,
                   span / 100, 1e-5)
    if span < MINIMUM_RIPPLE_PERIODS * shortest:
        return None
    periods = np.geomspace(shortest, span / MINIMUM_RIPPLE_PERIODS, 800)
    cutoff = rows.cutoff_hz
    power = _spectrum(x, r, speed, periods, 0.4 * cutoff)
    for period in exclude:  # an accepted ripple, to the spectrum's resolution (period / travel)
        power[np.abs(np.log(periods / period)) < max(0.03, period / span)] = 0.0
    best = int(np.argmax(power))
    if power[best] <= 0 or best in (0, periods.size - 1):
        return None  # none, or pinned at an end of the search: no peak inside it
    # refine on a fine grid around the peak
    fine = np.linspace(periods[max(best - 2, 0)], periods[min(best + 2, periods.size - 1)], 60)
    fine_power = _spectrum(x, r, speed, fine, 0.4 * cutoff)
    return float(fine[int(np.argmax(fine_power))]), float(np.median(power))


@njit(cache=True, parallel=True)
def _spectrum(x: np.ndarray, r: np.ndarray, speed: np.ndarray, periods: np.ndarray, passed: float) -> np.ndarray:
    """(P,) the least-squares power of ``r`` (N,) at each spatial period of ``periods`` (P,) m against the position
    ``x`` (N,) m: |Σ r e^(−2πi x/p)|² over the samples whose ripple frequency the filter passes (``speed`` (N,)
    m/s below ``passed`` Hz × p), over their count. Compiled: the per-period exponentials of numpy were most of
    a 60 s two-axis diagnosis (benchmarks/bench_diagnosis.py)."""
    power = np.empty(periods.size)
    for j in prange(periods.size):
        limit = passed * periods[j]
        wavenumber = 2.0 * math.pi / periods[j]
        real = imaginary = 0.0
        count = 0
        for i in range(x.size):
            if speed[i] < limit:
                real += r[i] * math.cos(wavenumber * x[i])
                imaginary += r[i] * math.sin(wavenumber * x[i])
                count += 1
        power[j] = (real * real + imaginary * imaginary) / max(count, 1)
    return power


def _single_columns(rows: _Rows, on: np.ndarray, centre: float) -> dict:
    """The one-column candidates, id -> (N,): what :func:`_candidates` builds them from and what the ambiguity
    check puts in an accepted term's place (``on`` the real rows; the spring's slope about ``centre``, m)."""
    columns = {"coulomb_friction": rows.coulomb_sign * on, "load_force": -on,
               "position_spring": (rows.x - centre) * on, "mass_change": rows.a * on}
    if rows.force_nominal is not None:
        columns["force_gain"] = rows.force_nominal * on
    return columns


def _candidates(rows: _Rows, residual: np.ndarray, train: np.ndarray, accepted: list, *, with_sim: bool,
                real: np.ndarray, design: np.ndarray, step_rows: np.ndarray | None = None, dropped: tuple = ()) -> list:
    """The terms to try next, given the current residual of ``design`` (the base and accepted terms' columns);
    none of the ``dropped`` ones (ids, and ripples by period)."""
    names = [term.id for term in accepted]
    floor = rows.velocity_floor
    on = real.astype(float)  # candidate terms act on the real rows only (zero on the simulation's)
    centre = float(np.mean(rows.x[train & real]))
    single = _single_columns(rows, on, centre)
    terms = []
    if "coulomb_friction" not in names and "stribeck_friction" not in names:
        # at the stops the static friction keeps the force the loop pushed last (an integrator's friction
        # compensation): its own column, where the data tell it from a constant load, or it reads as a spring
        # or a load at the stops (in one-direction motion the held force is one more constant)
        columns = single["coulomb_friction"][:, None]
        mask = train & real
        held = rows.held_direction * on
        if np.any(held[mask]):
            # told from a load: with the sliding sign, the held direction must not make up a constant
            _, r = _fit(np.column_stack([single["coulomb_friction"], held])[mask], on[mask])
            if float(r @ r) > (1 - AMBIGUITY_SHARE) * float(on[mask] @ on[mask]):
                columns = np.column_stack([columns, held])
        terms.append(Term("coulomb_friction", columns, lambda c, _: {"Fc_N": c[0]},
                          "velocity: a step of the force at every reversal",
                          "a force of constant size opposing the motion (dry friction)", essential=(0,)))
    if "coulomb_friction" in names and "stribeck_friction" not in names:
        # a Stribeck effect lives at low speed: vs is searched below STRIBECK_SPEED_SHARE of the median speed of
        # motion (a friction-speed curve bent at operating speeds is outside the catalogue: it stays unexplained)
        moving = np.abs(rows.v[train & real])
        moving = moving[moving > MOVING_FLOORS * floor]
        best = None
        if moving.size > 20:
            top = STRIBECK_SPEED_SHARE * float(np.median(moving))
            # the hump is a friction of sliding: zero at rest, where the static friction holds whatever force the
            # loop left (an integrator's friction compensation), which a hump reaching into the rest rows would take
            grid = np.geomspace(max(3 * floor, 1e-6), max(top, 4 * floor), 16)
            ratio = grid[1] / grid[0]
            highest = 0.0  # the largest vs tried
            design_train, residual_train = design[train], residual[train]
            for _ in range(2):  # the grid, then a finer one around its best point
                for vs in grid:
                    hump, seen = _hump(rows, vs)
                    if seen < HUMP_SEEN_SHARE:
                        continue  # too short for the filter: its size would be a guess from a rounded trace
                    highest = max(highest, vs)
                    column = (hump * on)[:, None]
                    # fitted with the design beside it (the Coulomb level, the refitted mass and viscous friction),
                    # through its part apart from the design: fitted alone to the residual, the hump's share those
                    # had already taken was lost, and a narrower hump won (vs 26 % low, Fs 7 % high by hand)
                    _, apart = _fit(design_train, column[train])
                    c, r = _fit(apart, residual_train)
                    ssr = float(r @ r)
                    # only a hump above the sliding level (Fs > Fc) is physical: a dip near rest is the filter's
                    # smoothing of a reversal, not friction
                    if c[0] > 0 and (best is None or ssr < best[0]):
                        best = (ssr, vs, column)
                if best is None:
                    break
                grid = best[1] * np.geomspace(1 / ratio, ratio, 11)
        if best is not None:
            _, vs, column = best
            speeding = (rows.v * rows.a > 0)[:, None]
            explanation = "friction that is higher near rest than when sliding (Stribeck)"
            if vs >= highest:
                explanation += (f"; vs lies at the top of its search ({STRIBECK_SPEED_SHARE:.0%} of the median speed, "
                                "and a step beyond): the friction may fall on into operating speeds, which this "
                                "low-speed hump does not hold, so its levels may be off")

            def parameters(c, context, vs=vs):
                fc = context["by_id"]["coulomb_friction"][0]
                return {"Fc_N": fc, "Fs_N": fc + c[0], "vs_m_s": vs}
            terms.append(Term("stribeck_friction", column, parameters,
                              f"velocity: low speeds, |v| below about {3 * vs:.3g} m/s", explanation, {"vs_m_s": vs},
                              completes="coulomb_friction",
                              speeding_split=np.column_stack([column * ~speeding, column * speeding]),
                              shape_grid=vs * np.geomspace(0.25, 4.0, 49),
                              reshaped=lambda value: (_hump(rows, value)[0] * on)[:, None]))
    if "load_force" not in names and "position_spring" not in names:
        terms.append(Term("load_force", single["load_force"][:, None], lambda c, _: {"F_N": c[0]},
                          "everywhere: a constant offset of the force command",
                          "a constant force on the mover (gravity on an incline, cable drag, a drive offset)"))
    if "position_spring" not in names:
        if "load_force" in names:
            terms.append(Term("position_spring", (rows.x * on)[:, None],
                              lambda c, _: {"k_N_per_m": c[0], "x0_m": 0.0},
                              "position: a force growing linearly with x",
                              "a spring to the frame (cable carrier); the accepted load becomes its rest position"))
        else:
            terms.append(_spring_term(single, centre))
    ripples = [term.shape["period_m"] for term in accepted if term.id == "force_ripple"]
    if len(ripples) < MAX_RIPPLES and "force_ripple" not in dropped:
        found = _spatial_period(rows, residual, train & real, ripples + [p for p in dropped if isinstance(p, float)])
        if found is not None:
            terms.append(_ripple_term(rows, found[0], on))
    if with_sim and "mass_change" not in names:
        # in units of the simulation's mass, as the force gain is in units of its force: each must stay > −1
        mass = rows.nominal_mass_kg
        terms.append(Term("mass_change", single["mass_change"][:, None] * mass,
                          lambda c, _, mass=mass: {"dM_kg": c[0] * mass},
                          "acceleration: the force command scales with a",
                          "the moving mass differs from the simulation's (a payload)"))
    if with_sim and "command_delay" not in names:
        # in samples of the recording (the jerk term times the simulation's mass and the period): a delay shorter than
        # half a sample rounds to none, the sub-sample lag another run of the nominal model shows (:func:`_physical`)
        unit = rows.nominal_mass_kg * rows.period_s
        terms.append(Term("command_delay", (rows.jerk * on * unit)[:, None],
                          lambda c, _, period=rows.period_s: {"delay_s": c[0] * period},
                          "time: the force leads the motion (jerk term)",
                          "a transport delay or lag between the command and the force, beyond the nominal sub-sample lag"))
    if with_sim and "force_gain" not in names:
        terms.append(Term("force_gain", single["force_gain"][:, None],
                          lambda c, _: {"gain": 1.0 / (1.0 + c[0])},
                          "force magnitude: the command scales with the whole model force",
                          "the drive gives a different force per command than the model (force constant)"))
    if "step_disturbance" not in names and "step_disturbance" not in dropped:
        step = _step_candidate(rows, residual, train & real, on if step_rows is None else on * step_rows)
        if step is not None:
            terms.append(step)
    return terms


def _spring_term(single: dict, centre: float) -> Term:
    """The spring with its rest position, from :func:`_single_columns` about ``centre`` (m):
    k (x − x0) = k (x − c) − k (x0 − c), the slope about c and a constant, which gives the rest position; the
    slope alone must pass the tests (else it is a load)."""
    return Term("position_spring", np.column_stack([single["position_spring"], single["load_force"]]),
                lambda c, _, centre=centre: {"k_N_per_m": c[0], "x0_m": centre + c[1] / c[0]},
                "position: a force growing linearly with x",
                "a spring to the frame (cable carrier) with its rest position; a constant force beside it "
                "cannot be told from that rest position and is part of it", essential=(0,))


def _load_into_spring(accepted: list, rows: _Rows, train: np.ndarray, real: np.ndarray) -> list:
    """``accepted`` with a load beside a spring made the spring's rest position: F − k (x − x0) is
    −k (x − (x0 + F/k)) on any motion, so the two are one spring (the same columns, the same fit)."""
    ids = [term.id for term in accepted]
    if not {"load_force", "position_spring"} <= set(ids):
        return accepted
    centre = float(np.mean(rows.x[train & real]))
    spring = _spring_term(_single_columns(rows, real.astype(float), centre), centre)
    return [spring if term.id == "position_spring" else term for term in accepted if term.id != "load_force"]


def _ripple_columns(x: np.ndarray, v: np.ndarray, period: float, cutoff_hz: float) -> np.ndarray:
    """(N, 2) sin and cos of 2π x / period (m), each row scaled by the gain the force's zero-phase Butterworth
    filter has at the ripple's time frequency |v| / period: a ripple crossed faster than the filter passes is
    not in the filtered force, and a column that kept it there would pull the amplitude down."""
    angle = 2 * np.pi * x / period
    gain = 1.0 / (1.0 + (np.abs(v) / (period * cutoff_hz)) ** 8)
    return np.column_stack([np.sin(angle), np.cos(angle)]) * gain[:, None]


def _ripple_term(rows: _Rows, period: float, on: np.ndarray) -> Term:
    columns = -_ripple_columns(rows.x, rows.v, period, rows.cutoff_hz) * on[:, None]
    # its profile is sought within the spectrum's resolution, twice the period over the travel (at least 2 %)
    reach = max(0.02, 2 * period / max(float(np.ptp(rows.x[on > 0])), period))

    def parameters(c, _):
        return {"period_m": period, "amplitude_N": float(math.hypot(c[0], c[1])),
                "phase_rad": float(math.atan2(c[1], c[0]))}
    return Term("force_ripple", columns, parameters,
                f"position: period {period * 1e3:.4g} mm (spatial spectrum of the residual, refined by least squares)",
                "a force that repeats with position (cogging, magnet or screw pitch, a look-up table's error)",
                {"period_m": period},
                shape_grid=period * (1 + reach * np.linspace(-1, 1, 81)),
                reshaped=lambda value: -_ripple_columns(rows.x, rows.v, value, rows.cutoff_hz) * on[:, None])


def _refine_ripple(term: Term, rows: _Rows, design: np.ndarray, target: np.ndarray, train: np.ndarray,
                   on: np.ndarray, avoid: tuple = ()) -> tuple:
    """``(term, pinned)``: the ripple's period moved to the least training error of the whole design (a local
    search within ±RIPPLE_REFINE_SHARE of the spectral peak, or within the spectrum's resolution, period /
    travel, when that is wider; then around the best point), not to within half that resolution (3 % at
    least) of the periods ``avoid`` (the other ripples), nor beyond them: an error of the period leaves side
    bands in the residual that would otherwise be taken for further ripples. ``pinned`` when the least error
    lies at the edge of another ripple's band, within a tenth of the resolution: the ripple is that one's side
    band, not a ripple of its own."""
    period = term.shape["period_m"]
    x, v, X, y = rows.x[train], rows.v[train], design[train], target[train]
    weight = on[train][:, None]
    travel = max(float(np.ptp(x)), period)
    half = max(RIPPLE_SEARCH_SHARE, period / travel)

    def band(q):
        return max(0.03, 0.5 * q / travel)

    start = period
    beside = _BesideFixed(X, y)

    def error(p):
        # nor across another ripple's period: the wide first grid would leap its band to the far side
        if any(abs(math.log(p / q)) < band(q) or (p - q) * (start - q) < 0 for q in avoid):
            return math.inf
        return beside.ssr_with(_ripple_columns(x, v, p, rows.cutoff_hz) * weight)
    step = half / 10
    # the error is a comb in the period where the ripple is seen only in places apart (a sine's two ends: the number
    # of periods between them is what the data fix), with teeth far narrower than the spectrum's resolution and a
    # peak that can lie several teeth off: the first grid reaches RIPPLE_REFINE_SHARE either side in steps of 1/400
    # of the period, then finer grids about its least (seed 5 case 046: the peak 21 % off, the least 0.6 % wide;
    # searched within 9 % in steps of 0.9 %, two side bands 7 % off had stood in for the ripple)
    wide = max(half, RIPPLE_REFINE_SHARE)
    for points, reach in ((int(round(800 * wide)) + 1, wide), (21, 1 / 400), (21, 1 / 4000)):
        grid = period * np.linspace(1 - reach, 1 + reach, points)
        errors = [error(p) for p in grid]
        if np.isfinite(min(errors)):
            period = float(grid[int(np.argmin(errors))])
    pinned = any(abs(math.log(period / q)) < band(q) + step for q in avoid)
    return _ripple_term(rows, period, on), pinned


def _change_point(t: np.ndarray, v: np.ndarray, residual: np.ndarray, floor: float) -> tuple | None:
    """``(t_s, size N)`` of the strongest step of ``residual``'s mean over ``t`` (s, rows in time order) once a
    function of velocity (m/s) is removed, when the step still stands out (99 %, the supremum's critical value over
    the scanned times) with ramps in time of an offset, of the friction level and of the viscous friction fitted
    beside it (drift); else None."""
    if t.size < 40:
        return None
    # what a function of velocity explains is not a step in time (friction that depends on speed)
    _, _, _, bins = _binned(v, residual, 12)
    indicator = np.zeros((t.size, bins.max() + 1))
    indicator[np.arange(t.size), bins] = 1.0
    _, r = _fit(indicator, residual)
    n = r.size
    tail = np.cumsum(r[::-1])[::-1]  # sum from k to the end
    k = np.arange(n)
    after = n - k
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = tail**2 * n / (np.maximum(k, 1) * np.maximum(after, 1))
    margin = max(10, n // 100)
    gain[:margin] = 0
    gain[-margin:] = 0
    best = int(np.argmax(gain))
    if gain[best] <= 0 or best in (margin, n - margin - 1):
        return None  # none, or pinned at the end of the scan: a step too near an end to be placed
    joint = np.column_stack([_drift_columns(t, v, floor), (t >= t[best]).astype(float) - (t >= t[best]).mean()])
    c, rj = _fit(joint, r)
    # least-squares variance scaled by the residual's autocorrelation time (n over the effective samples): a
    # Newey–West estimate is biased low for a step with few rows on one side (99 % of its statistic, on white
    # noise, at about 35 instead of about 13)
    bread = np.linalg.pinv(joint.T @ joint)[-1, -1]
    variance = bread * float(rj @ rj) / max(n - joint.shape[1], 1) * n / _effective_samples(rj)
    # the time is the best of all those scanned: the statistic is their supremum, not one χ²(1) draw
    if not (variance > 0 and c[-1] ** 2 / variance > _sup_wald_critical(margin / n, 0.99)):
        return None
    return float(t[best]), float(c[-1])


def _sup_wald_critical(trim: float, level: float) -> float:
    """The ``level`` point of the supremum over break fractions in [trim, 1 − trim] of one break's Wald
    statistic under no break (a standardised Brownian bridge squared), from the tail approximation
    P(sup > c) ≈ √(c/2π) e^(−c/2) [(1 − 1/c) ln λ + 4/c], λ = (1 − trim)² / trim² (Estrella 2003)."""
    log_ratio = 2 * math.log((1 - trim) / trim)

    def excess(c):
        return math.sqrt(c / (2 * math.pi)) * math.exp(-c / 2) * ((1 - 1 / c) * log_ratio + 4 / c) - (1 - level)
    return float(optimize.brentq(excess, stats.chi2.ppf(level, 1), 100.0))


def _step_candidate(rows: _Rows, residual: np.ndarray, mask: np.ndarray, on: np.ndarray) -> Term | None:
    """A step of the force at an unknown time (:func:`_change_point` on the rows of ``mask`` from the first motion),
    or None."""
    index = np.flatnonzero(mask)
    # from the first motion on: before it no force the motion needs has acted yet, so a step there is the
    # motion's own (a friction, or a load the static friction held at the start), not one in time
    moving = np.flatnonzero(np.abs(rows.v[index]) > MOVING_FLOORS * rows.velocity_floor)
    index = index[moving[0]:] if moving.size else index[:0]
    found = _change_point(rows.t[index], rows.v[index], residual[index], rows.velocity_floor)
    if found is None:
        return None
    t_s = found[0]
    column = (-(rows.t >= t_s).astype(float)) * on
    return Term("step_disturbance", column[:, None], lambda c, _: {"F_N": c[0], "t_s": t_s},
                f"time: from t = {t_s:.3f} s", "a force that switches on at one instant (a load picked up, a collision)",
                {"t_s": t_s}, shape_grid=np.r_[t_s + np.linspace(-1.0, 1.0, 201), np.linspace(*rows.t[index][[0, -1]], 101)],
                reshaped=lambda value: (-(rows.t >= value).astype(float) * on)[:, None])


def _binned(values: np.ndarray, residual: np.ndarray, bins: int) -> tuple:
    edges = np.quantile(values, np.linspace(0, 1, bins + 1))
    edges = np.unique(edges)
    index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, edges.size - 2)
    counts = np.bincount(index, minlength=edges.size - 1)
    sums = np.bincount(index, weights=residual, minlength=edges.size - 1)
    means = np.where(counts > 0, sums / np.maximum(counts, 1), 0.0)
    return edges, means, counts, index


def _drift_columns(t: np.ndarray, v: np.ndarray, floor: float) -> np.ndarray:
    """(N, 3) ramps in time (s, centred) of an offset, of the friction level (sign v) and of the viscous friction."""
    centred = t - t.mean()
    return np.column_stack([centred, centred * _sign(v, floor), centred * v])
