"""What the data cannot tell apart: a term and a rival that explains as much, a lag and a delay, a spring and the mass
on a sine, the table's own ripple."""
from __future__ import annotations

import math

import numpy as np
from scipy import stats

from workbench.diagnosis.data import _filtered_noise_power
from workbench.diagnosis.regression import _fit, _hac_covariance, _rms
from workbench.diagnosis.terms import AMBIGUITY_SHARE, RIPPLE_SEARCH_SHARE, _Rows, _ripple_columns, _single_columns


#: a candidate whose tested columns the design already explains to this share (of their sum of squares) is not a
#: term: a variance inflation of 100, a tenfold interval (a spring's slope on a sine is the refitted mass)
COLLINEAR_SHARE = 0.99
#: without --sim, on a single-frequency sine (the jerk is −ω² v) the nominal lag (the jerk column) is fitted only
#: where the jerk's part apart from the acceleration and velocity is at least this many times the RMS of the position
#: noise's jerk: below, the lag's coefficient is the loop's answer to that noise, and a lag of 2.2 ms for 0.7 ms
#: took a Stribeck hump's share (vs 1.5×, Fs 26 % low). On the blind cases' sines the ratio is 0.2–2; on other motion
#: the lag is fitted whatever the ratio (multisines and triangles at 250 Hz show 1.4–3.8 and keep their lag better)
LAG_NOISE_RATIO = 4.0


def _ambiguities(rows, target, base, accepted, train, real, with_sim, mass_column) -> list:
    """Pairs (accepted term, other candidate) this data cannot tell apart: with the other accepted terms kept,
    the other candidate in the stead of the term's tested columns explains at least :data:`AMBIGUITY_SHARE` of
    the force error (on the rows ``train``) they explain, with a physical sign and the refitted mass (column ``mass_column`` of ``base``,
    or None) still positive. The dry friction's candidate is its sliding sign and the force it holds at rest (the
    held direction); beside an accepted friction, that held force alone."""
    if not accepted:
        return []
    # the spring is tried with its rest position at the mean position, as its candidate is built: a rest
    # position away from the mean is a constant, which is load_force by convention
    simple = _single_columns(rows, real.astype(float), float(np.mean(rows.x[train & real])))
    if not with_sim:  # mass and force gain are candidates only against --sim
        simple = {k: v for k, v in simple.items() if k not in ("mass_change", "force_gain")}
    positive = ("coulomb_friction", "position_spring")
    ids = {t.id for t in accepted}
    rivals = {k: v[:, None] for k, v in simple.items()}
    held = rows.held_move_direction * real
    held_alone = set()  # accepted ids whose rival is the force they hold at rest
    if np.any(held[train]):
        # at the stops the static friction holds whatever force the loop left, up to its breakaway: in one-
        # direction motion the sliding level and that held force make up a constant, as a load does, and a load
        # beside a friction is told from it only by the force held at rest, which the friction leaves open
        if "coulomb_friction" in ids:  # a Stribeck friction completes a Coulomb one
            rivals["coulomb_friction"], held_alone = held[:, None], {"coulomb_friction"}
        else:
            rivals["coulomb_friction"] = np.column_stack([simple["coulomb_friction"], held])
    y = target[train]
    out, seen = [], set()
    for index, term in enumerate(accepted):
        if term.id not in simple:
            continue
        # a term of several columns is judged on its tested ones, the rest kept (a spring's constant, the force
        # a friction holds at rest): the rival stands in for what the term alone adds
        tested = list(term.essential or range(term.columns.shape[1]))
        rest = [j for j in range(term.columns.shape[1]) if j not in tested]
        kept = np.column_stack([base] + [t.columns for j, t in enumerate(accepted) if j != index]
                               + [term.columns[:, rest]])[train]
        _, r0 = _fit(kept, y)
        _, rt = _fit(np.column_stack([kept, term.columns[train][:, tested]]), y)
        explained = float(r0 @ r0 - rt @ rt)
        if explained <= 0:
            continue
        for other, column in rivals.items():
            if other == term.id or (term.id, other) in seen or other in ids - held_alone:
                continue
            c, ro = _fit(np.column_stack([kept, column[train]]), y)
            # a friction's sliding level, the force it holds at rest and a spring's slope are positive: the loop
            # holds at a stop what it pushed against the friction, along the last motion
            if (other in positive and not c[-column.shape[1]] > 0) or (mass_column is not None and not c[mass_column] > 0):
                continue
            share = float(r0 @ r0 - ro @ ro) / explained
            if share >= AMBIGUITY_SHARE:
                seen |= {(other, term.id), (term.id, other)}
                out.append({"ids": [term.id, other], "chosen_for_fit": term.id, "explained_share": share,
                            "explanation": f"{other} in place of {term.id} explains {100 * min(share, 1):.0f} % of "
                                           "the force error it explains on this data (e.g. friction against a "
                                           "constant force in one-direction motion); a recording that "
                                           "exercises both is needed"})
    return out


def _lookup_ripples(rows, target, base, accepted, on, pitch) -> list:
    """Ripples (on the rows ``on``) this table's own force-to-current look-up could make: at a harmonic of its
    phase period (``pitch`` / 3, m) within the spectrum's resolution, and fitted as well (to
    :data:`AMBIGUITY_SHARE` of what the ripple explains) by the same ripple scaled with the force command's
    magnitude, as the look-up's error is (its interpolation and current limit): the simulation shows the
    look-up's ripple only at its own force level."""
    out = []
    travel = float(np.ptp(rows.x[on]))
    for index, term in enumerate(accepted):
        if term.id != "force_ripple":
            continue
        period = term.shape["period_m"]
        harmonic = max(1, round(pitch / 3 / period))
        if abs(pitch / 3 / harmonic - period) > max(RIPPLE_SEARCH_SHARE * period, period**2 / travel):
            continue
        kept = np.column_stack([base] + [t.columns for j, t in enumerate(accepted) if j != index])[on]
        _, r0 = _fit(kept, target[on])
        _, rt = _fit(np.column_stack([kept, term.columns[on]]), target[on])
        magnitude = np.abs(rows.force[on]) / max(_rms(rows.force[on]), 1e-12)
        _, rs = _fit(np.column_stack([kept, term.columns[on] * magnitude[:, None]]), target[on])
        explained = float(r0 @ r0 - rt @ rt)
        share = float(r0 @ r0 - rs @ rs) / explained if explained > 0 else 0.0
        if share >= AMBIGUITY_SHARE:
            out.append({"ids": ["force_ripple", "lookup_ripple"], "chosen_for_fit": "force_ripple",
                        "explained_share": share, "period_m": period,
                        "explanation": f"a ripple of period {period * 1e3:.4g} mm, the phase period's harmonic "
                                       f"{harmonic} (pole pitch {pitch * 1e3:.4g} mm / 3), is fitted "
                                       f"{100 * min(share, 1):.0f} % as well scaled with the force command: the "
                                       "table's own look-up error, which the simulation shows only at its own "
                                       "force level, cannot be told from a ripple of other cause here"})
    return out


def _ripples_the_simulation_shows(rows, target, base, accepted, on, sim_design, sim_rows, ambiguous) -> list:
    """Accepted ripples (fitted on the rows ``on``) that the simulation shows too: significant (HAC, 95 %) at the
    same period on its rows ``sim_rows`` beside its model and shared terms (``sim_design``), and not told apart
    from the recording's (the difference of the two sin/cos pairs within its 95 % HAC region). On a short travel
    the table's look-up error is a smooth force along the few periods it spans, which ripples of any period there
    fit; its size and phase differ between runs of another force or noise (a PRBS of ±0.33 mm showed 0.16–0.25 N
    at every period from 0.21 to 0.46 mm in both runs). Ripples already in ``ambiguous`` are skipped."""
    out = []
    critical = stats.chi2.ppf(0.95, 2)
    for index, term in enumerate(accepted):
        period = term.shape.get("period_m")
        if term.id != "force_ripple" or any(group.get("period_m") == period for group in ambiguous):
            continue
        kept = np.column_stack([base] + [t.columns for j, t in enumerate(accepted) if j != index])[on]
        own = np.column_stack([kept, term.columns[on]])
        c_real, r_real = _fit(own, target[on])
        cov_real = _hac_covariance(own, r_real)[-2:, -2:]
        ripple = -_ripple_columns(rows.x[sim_rows], rows.v[sim_rows], period, rows.cutoff_hz)
        theirs = np.column_stack([sim_design[sim_rows], ripple])
        c_sim, r_sim = _fit(theirs, target[sim_rows])
        cov_sim = _hac_covariance(theirs, r_sim)[-2:, -2:]
        difference = c_real[-2:] - c_sim[-2:]
        try:
            shown = float(c_sim[-2:] @ np.linalg.solve(cov_sim, c_sim[-2:])) > critical
            apart = float(difference @ np.linalg.solve(cov_real + cov_sim, difference)) > critical
        except np.linalg.LinAlgError:
            continue
        if shown and not apart:
            amplitude = float(np.hypot(*c_sim[-2:]))
            out.append({"ids": ["force_ripple", "lookup_ripple"], "chosen_for_fit": "force_ripple",
                        "period_m": period, "simulation_amplitude_N": amplitude,
                        "explanation": f"the simulation shows a ripple of period {period * 1e3:.4g} mm too "
                                       f"({amplitude:.3g} N, against {float(np.hypot(*c_real[-2:])):.3g} N here), "
                                       "not told apart from this one: the table's own look-up error, which "
                                       "differs between runs, cannot be told from a ripple of other cause here"})
    return out


def _position_on_acceleration(rows: _Rows, on: np.ndarray) -> tuple:
    """``(coefficients (2,), share)``: the position about its mean on the rows ``on`` fitted to the acceleration and
    velocity, and the share of its sum of squares they explain (1 on a single-frequency sine: x − x̄ = −a/ω²)."""
    slope = rows.x[on] - np.mean(rows.x[on])
    c, apart = _fit(np.column_stack([rows.a[on], rows.v[on]]), slope)
    return c, 1.0 - float(apart @ apart) / float(slope @ slope)


def _single_sine(rows: _Rows, on: np.ndarray) -> bool:
    """Whether the position on the rows ``on`` is at least :data:`COLLINEAR_SHARE` collinear with the acceleration
    and velocity (a single-frequency sine, on which the jerk is −ω² v)."""
    return _position_on_acceleration(rows, on)[1] >= COLLINEAR_SHARE


def _lag_seen(rows: _Rows, on: np.ndarray, noise_psd: float, cutoff_hz: float, rate_hz: float) -> bool:
    """Whether the jerk's part apart from the acceleration and velocity on the rows ``on`` is at least
    :data:`LAG_NOISE_RATIO` times the RMS jerk of white position noise of density ``noise_psd`` (m²/Hz) through
    the filter at ``cutoff_hz`` (the recording's rate ``rate_hz``): the nominal lag is then told by the data."""
    _, apart = _fit(np.column_stack([rows.a[on], rows.v[on]]), rows.jerk[on])
    noise = math.sqrt(_filtered_noise_power(noise_psd, lambda omega: omega**6, cutoff_hz, rate_hz))
    return _rms(apart) >= LAG_NOISE_RATIO * noise


def _lag_or_delay(nominal: dict, period_s: float) -> list:
    """On a foreign axis the nominal lag (the jerk column over the mass) holds a command delay and the drive's
    own force lag alike: below the diagnosis's cut-off a first-order lag and a delay act the same. Beyond the
    hold's half sample plus one sample it is reported here, as ambiguous, and stays nominal."""
    mass, lag = nominal["moving_mass_kg"], nominal["lag_s"]
    if lag is None:
        return [{"ids": ["command_delay", "force_lag", "viscous_friction"], "chosen_for_fit": "viscous_friction",
                 "explanation": "the jerk is collinear with the velocity on this motion (a single-frequency sine: "
                                "−ω² v) to within the position noise's jerk, so no lag is fitted (the hold's half sample "
                                "is kept): any further delay of the command or lag of the drive acts as viscous "
                                "friction here, and the refitted viscous friction holds it; a recording with other "
                                "motion is needed"}]
    if not (mass > 0 and lag > 1.5 * period_s):
        return []
    return [{"ids": ["command_delay", "force_lag"], "chosen_for_fit": "force_lag", "lag_s": lag,
             "explanation": f"the force follows the command {lag * 1e3:.3g} ms ({lag / period_s:.3g} samples) late: "
                            "a transport delay (command_delay) or the drive's force/current loop lag; they act "
                            "alike at the frequencies diagnosed, so it stays in the nominal model (lag_s)"}]


def _spring_or_mass(rows: _Rows, on: np.ndarray, mass: float) -> list:
    """On a foreign axis the refitted mass (``mass``, kg) takes on any spring whose slope the motion makes
    collinear with the acceleration (a single-frequency sine: x − x̄ = −a/ω²); on the rows ``on`` beyond
    :data:`COLLINEAR_SHARE` that is reported here, as ambiguous (candidates so collinear are refused), with the
    mass a spring acts as. Only a refitted mass ≤ 0 bounds the spring, from below."""
    c, share = _position_on_acceleration(rows, on)
    if share < COLLINEAR_SHARE or not c[0] < 0:
        return []
    bound = f"; the refitted mass is ≤ 0, so a spring of at least {mass / c[0]:.3g} N/m is present" if mass <= 0 else ""
    return [{"ids": ["position_spring", "moving_mass"], "chosen_for_fit": "moving_mass", "explained_share": share,
             "mass_per_stiffness_kg_per_N_per_m": float(-c[0]),
             "explanation": f"the position is {100 * share:.2f} % collinear with the acceleration on this motion "
                            f"(a single-frequency sine): a spring of k N/m acts as a mass {-c[0]:.3g}·k kg lower, "
                            "so the refitted mass holds any spring, and a load_force reported beside it may be a "
                            f"spring's force at the mean position{bound}; a recording with other motion is needed"}]
