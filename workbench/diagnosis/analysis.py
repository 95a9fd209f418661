"""One diagnosis of an axis against its nominal model: the nominal model, the selection of terms, the parameters and
the fit before and after."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from workbench.diagnosis.ambiguity import (
    COLLINEAR_SHARE, _ambiguities, _lag_or_delay, _lag_seen, _lookup_ripples, _ripples_the_simulation_shows,
    _single_sine, _spring_or_mass)
from workbench.diagnosis.data import (
    KinematicData, MINIMUM_ROWS, _filtered, _mass_viscous_lag, _noise_cutoff, _read_axis, prepare)
from workbench.diagnosis.locate import _compare, _drift, _locate, _unexplained
from workbench.diagnosis.regression import _delta, _fit, _fit_percent, _hac_covariance, _lags, _relative_error, _rms
from workbench.diagnosis.report import Diagnosis, _clean, _model_parameters, _nominal_report
from workbench.diagnosis.selection import (
    _all_apart, _columns_of, _first_failing, _friction_in_the_load, _held_out_ssr, _large_enough, _select,
    _shape_interval, _shared_by_recording)
from workbench.diagnosis.terms import AMBIGUITY_SHARE, _rows, _sign, _stop_levels
from workbench.effects import FORCE_EFFECTS, FORCE_SCALED_PARAMETERS, force_along
from workbench.errors import InputError


#: a term (or an unexplained residual) is reported only when its RMS force is at least this share of the RMS force command
MINIMUM_FORCE_SHARE = 0.02
#: a --sim is compared sample by sample when its position agrees with the recording's to this share of the
#: recording's position spread (RMS): the same experiment, the effects concealed by the loop
PAIRED_POSITION_SHARE = 0.05
#: without --validate, terms are accepted on blocked cross-validation: the recording in this many contiguous
#: blocks, each held out in turn (a single split leaves a step near it, or after it, untestable)
VALIDATION_BLOCKS = 5
#: the comment on the augmented model's effects that come from the --sim's own model
_SIMULATION_MODEL = "from the simulation's model"
#: the candidate effects tested (ids of workbench.effects); mass_change and force_gain only against --sim
CANDIDATES = ("coulomb_friction", "stribeck_friction", "force_ripple", "load_force", "position_spring",
              "mass_change", "command_delay", "force_gain", "step_disturbance")


def _simulation_nominal(sim, axis: str) -> dict:
    """Mass, viscous friction, force gain and the force effects of ``axis`` from a simulation's metadata."""
    metadata = sim.metadata
    table = metadata.get("table", {})
    parameters = table.get(axis) if isinstance(table, dict) else None
    if not isinstance(parameters, dict) or "moving_mass_kg" not in parameters:
        raise InputError(f"--sim: the recording's metadata has no table parameters of axis {axis} "
                         "(a recording made by workbench simulate is needed)")
    mass = float(parameters["moving_mass_kg"])
    viscous = float(parameters.get("viscous_friction_N_s_per_m", 0.0))
    gain = 1.0
    effects = []
    for entry in metadata.get("effects", []) or []:
        if entry.get("axis", "x") != axis:
            continue
        name, values = entry.get("name"), dict(entry.get("parameters", {}))
        if name == "mass_change":
            mass += float(values.get("dM_kg", 0.0))
        elif name == "force_gain":
            gain *= float(values.get("gain", 1.0))
        else:
            effects.append((name, values))
    return {"mass": mass, "viscous": viscous, "gain": gain, "effects": effects,
            "pole_pitch_m": float(parameters.get("pole_pitch_m", 0.0)) or None}


def _known_effect_force(name: str, values: dict, data: KinematicData, floor: float) -> np.ndarray:
    """The force command share (N) of a known force effect: −f_effect (the command must overcome it)."""
    if name not in FORCE_EFFECTS:
        return np.zeros_like(data.x)  # command_delay: part of the nominal lag
    return -force_along(name, values, data.x, data.v, data.t, _sign(data.v, floor))


def _diagnosis(recording, *, axis: str, sim, train_fraction: float, validate, candidates=None,
               cutoff_share: float = 1.0) -> Diagnosis:
    """:func:`diagnose` without its checks; ``candidates``, ids, those the selection offers (None: the whole
    catalogue); ``cutoff_share`` times the filter cut-off the data call for is the one used."""
    if not isinstance(axis, str):
        raise InputError(f"--axis must be a name like x or y, got {axis!r}")
    if not (isinstance(train_fraction, (int, float)) and 0.1 <= train_fraction <= 0.95):
        raise InputError(f"--train-fraction must be in [0.1, 0.95], got {train_fraction!r}")
    samples = _read_axis(recording, axis, "recording")
    real = _filtered(samples, None)
    nyquist_cutoff = real.cutoff_hz
    # refitted, the nominal coefficients take the bias of the noise the loop answers; against --sim they are the
    # simulation's, whose run answers its own noise alike
    cutoff = cutoff_share * (_noise_cutoff(real) if sim is None else real.cutoff_hz)
    if cutoff < real.cutoff_hz:
        real = _filtered(samples, cutoff)
    held = prepare(validate, axis, what="--validate", cutoff_hz=cutoff) if validate is not None else None
    # a command that pushes against the position's direction (an encoder counting the other way) refits a negative
    # mass and a negative viscous friction, and every friction and spring with the wrong sign: it is diagnosed
    # reversed (its units are −command); a negative mass alone is a spring on a sine (_spring_or_mass)
    direction = -1.0 if sim is None and np.all(_mass_viscous_lag(real)[:2] < 0) else 1.0
    if direction < 0:
        real = dataclasses.replace(real, force=-real.force)
        held = dataclasses.replace(held, force=-held.force) if held is not None else None
    if held is not None:
        parts = [real, held]
        train = np.r_[np.ones(real.t.size, bool), np.zeros(held.t.size, bool)]
    else:
        split = int(round(train_fraction * real.t.size))
        if split < MINIMUM_ROWS // 2 or real.t.size - split < MINIMUM_ROWS // 4:
            raise InputError(f"recording: {real.t.size} rows split at {train_fraction:g} leaves too few rows to "
                             "train or to test; use a longer recording or --validate")
        parts = [real]
        train = np.arange(real.t.size) < split
    test = ~train
    is_real = np.ones(train.size, bool)
    nominal_info = None
    sim_data = None
    paired = None
    if sim is not None:
        nominal_info = _simulation_nominal(sim, axis)
        sim_data = prepare(sim, axis, what="--sim", cutoff_hz=cutoff)
        paired = _paired_residual(real, sim_data, nominal_info, train) if held is None else None
        if paired is None:
            parts.append(sim_data)
            train = np.r_[train, np.ones(sim_data.t.size, bool)]
            test = np.r_[test, np.zeros(sim_data.t.size, bool)]
            is_real = np.r_[is_real, np.zeros(sim_data.t.size, bool)]
    rows = _rows(parts, real.cutoff_hz)
    recording_rows = np.zeros(train.size)
    recording_rows[:real.t.size] = 1.0  # a step disturbance belongs to the run it happened in
    force_rms = _rms(rows.force[train & is_real])
    threshold = MINIMUM_FORCE_SHARE * force_rms

    # nominal model: known part (with --sim) and free base columns
    if paired is not None:
        # the simulation of the same experiment, sample by sample: its own residual against the model (lag,
        # sampling, the look-up table, the loop's answer to the noise) is subtracted; no nominal column is left
        known = _nominal_known(nominal_info, real, rows.velocity_floor) + paired
        base = np.zeros((rows.t.size, 0))
        base_names = []
    elif nominal_info is not None:
        known = np.concatenate([_nominal_known(nominal_info, p, rows.velocity_floor) for p in parts])
        base = rows.jerk[:, None]  # the sub-sample lag (zero-order hold, current loop) belongs to the nominal
        base_names = ["lag"]
    else:
        known = np.zeros(rows.t.size)
        base = np.column_stack([rows.a, rows.v, rows.jerk])
        base_names = ["mass", "viscous", "lag"]
        if _single_sine(rows, train & is_real) and not _lag_seen(rows, train & is_real, samples.noise_psd,
                                                                    real.cutoff_hz, 1.0 / real.period_s):
            # the hold's half sample, there on any sampled loop, stays in the mass's column (a drive's own lag beyond
            # it then acts as viscous friction, and on a Stribeck hump: by hand 1 ms more made Fs 35 % high)
            base = np.column_stack([rows.a + 0.5 * real.period_s * rows.jerk, rows.v])
            base_names = ["mass", "viscous"]
    target = rows.force - known
    base_fit, _ = _fit(base[train], target[train])
    mass_estimate = nominal_info["mass"] if nominal_info is not None else float(base_fit[0])
    if nominal_info is not None:
        rows = dataclasses.replace(rows, force_nominal=known, nominal_mass_kg=nominal_info["mass"])

    # with --sim: what the simulation itself shows against its model is shared, not a finding
    shared = []
    reference_rms = sim_design = sim_rows = sim_lag = None
    if sim is not None and paired is None:
        sim_rows = ~is_real & train
        shared = _select(rows, target, base, sim_rows, [], np.ones_like(train), threshold,
                         with_sim=True, only=("force_ripple", "mass_change", "force_gain", "coulomb_friction",
                                              "stribeck_friction", "load_force", "position_spring"))
        shared = _shared_by_recording(shared, base, target, sim_rows, is_real & train)
        # the shared terms are sized on the simulation's rows and carried to the recording's as known force, and the
        # recording's own terms are then chosen on its rows alone (the simulation's residual, another run's, can be
        # far larger and would swamp their tests); but a shared ripple (the table's look-up error) is sized in the
        # recording on its own: the table's error depends on the force asked of it, and so differs between runs
        sim_design = np.column_stack([base] + [t.columns for t in shared])
        sim_fit, sim_residual = _fit(sim_design[sim_rows], target[sim_rows])
        reference_rms = _rms(sim_residual)
        widths = [t.columns.shape[1] for t in shared]
        carried = np.zeros(rows.t.size)
        for term, coefficients in zip(shared, np.split(sim_fit[base.shape[1]:], np.cumsum(widths)[:-1])):
            if term.id != "force_ripple":
                carried += term.columns @ coefficients
        # so is the nominal sub-sample lag (the hold's half sample, the current loop): refitted on the recording's
        # rows, its free jerk column would take any command delay, which is the recording's lag beyond it
        sim_lag = float(sim_fit[0])  # the base is the jerk column alone here
        carried += rows.jerk * sim_lag
        known = known + carried * is_real
        target = rows.force - known
        base = np.column_stack([np.zeros((rows.t.size, 0))]
                               + [t.columns * is_real[:, None] for t in shared if t.id == "force_ripple"])
        base_names = [f"shared_{t.id}" for t in shared if t.id == "force_ripple"]
        train = train & is_real

    nominal_train_fit, _ = _fit(base[train], target[train])
    nominal_prediction = known + base @ nominal_train_fit
    if held is None:
        # terms are chosen on all the recording's rows, each of VALIDATION_BLOCKS time blocks held out in turn;
        # the split at train_fraction is kept for the reported fit numbers
        selection, folds = train | test, []
        for block in np.array_split(np.arange(real.t.size), VALIDATION_BLOCKS):
            fold = np.zeros(train.size, bool)
            fold[block] = True
            folds.append(fold)
    else:
        selection, folds = train, [test]
    accepted = _select(rows, target, base, selection, folds, is_real, threshold, with_sim=sim is not None,
                       only=candidates, step_rows=recording_rows)
    # a significant drift of the residual (outside the catalogue: reported as unexplained when it is large enough
    # to matter) would bias the effects' sizes, however small, and hides the smaller ones in its correlated
    # residual: it is fitted beside them as an unreported nuisance, a term that then fails the tests (one that
    # stood in for the drift) is dropped, and more terms are offered beside it; but a choice that drops a term
    # passing beside the drift is taken only where its terms predict the held-out blocks better, judged both with
    # the ramps fitted beside them and without (the product of the two squared errors, the log-likelihoods of the
    # two added): the ramps are a guess at physics outside the catalogue. Beside them alone, a load and the ramps
    # stood in for two steps better than the one step with the ramps (a test's second step at 11 s of 15 s); without
    # them, a load that took a share of the drift predicted better than the step it had stood in for (seed 3 case
    # 021: 0.143 against 0.166, where beside the ramps the step's error is 0.0002 against the load's 0.030)
    own = selection & (recording_rows > 0)
    design = np.column_stack([base] + [t.columns for t in accepted])
    coefficients, _ = _fit(design[selection], target[selection])
    drift = _drift(rows.t[own], rows.v[own], (target - design @ coefficients)[own], rows.velocity_floor, 0.0)
    ramps = np.zeros((rows.t.size, 0))
    if drift is not None:
        ramps = np.zeros((rows.t.size, 3))
        ramps[own] = drift[2]
        with_ramps = np.column_stack([base, ramps])
        while (failing := _first_failing(accepted, with_ramps, target, selection, folds, threshold)) is not None:
            accepted.pop(failing)
        more = _select(rows, target, with_ramps, selection, folds, is_real, threshold, with_sim=sim is not None,
                       only=candidates, step_rows=recording_rows, start=accepted)
        def held_out(terms):
            return math.prod(_held_out_ssr(np.column_stack([nuisance] + [t.columns for t in terms]), target, selection,
                                           folds) for nuisance in (base, with_ramps))
        if {t.id for t in accepted} <= {t.id for t in more} or held_out(more) < held_out(accepted):
            accepted = more
    accepted = _friction_in_the_load(rows, target, np.column_stack([base, ramps]), accepted, selection, folds,
                                     is_real, threshold, with_sim=sim is not None, step_rows=recording_rows)
    # ambiguity between accepted terms and the candidates they can be mistaken for
    ambiguous = _ambiguities(rows, target, base, accepted, selection, is_real, sim is not None,
                             0 if nominal_info is None else None)
    if nominal_info is not None and nominal_info.get("pole_pitch_m"):
        ambiguous += _lookup_ripples(rows, target, base, accepted, selection & is_real, nominal_info["pole_pitch_m"])
    if sim is not None and paired is None:
        ambiguous += _ripples_the_simulation_shows(rows, target, base, accepted, selection & is_real, sim_design,
                                                   sim_rows, ambiguous)

    # a load that the ambiguity puts in the stead of an accepted friction is that friction's level, not a second
    # constant beside it: the friction holds it alone
    ids = {t.id for t in accepted}
    for group in ambiguous:
        if group["ids"] == ["load_force", "coulomb_friction"] and "coulomb_friction" in ids and "load_force" in ids:
            accepted = [t for t in accepted if t.id != "load_force"]
            group["chosen_for_fit"] = "coulomb_friction"

    # the reported parameters are sized where the static friction does not hold whatever force the loop leaves: a
    # Coulomb friction's levels (and every term's with them) on the rows away from the rests, beyond the filter's
    # reach of one, where the friction is its sliding level; a Stribeck friction's hump lives in the approach and
    # the departure, so beside it only the stops get a free level and ramp each. Without --sim, unless a term the
    # report names would then be told only at the rests (less than 1 − AMBIGUITY_SHARE of it apart from the rest: a
    # load beside the friction in one-direction motion), or one it chose for the fit unknown (COLLINEAR_SHARE).
    # Against --sim a Coulomb friction is always sized away from the rests: sized with them, the blind suite's table
    # Coulomb frictions came out 10-14 % low (the stops' levels moved seven of eight away). A term that, away from
    # the rests, no longer moves the force that matters is no finding; a Stribeck friction that is, against --sim
    # too, is then sized with the stops' levels
    ids = {t.id for t in accepted}
    away = selection & ~rows.near_rest
    away_from_rests, stop_levels = False, np.zeros((rows.t.size, 0))
    # each stop's free level and ramp, beside a friction: for its sizing and for what is left unexplained
    levels = _stop_levels(rows, is_real.astype(float)) if {"coulomb_friction", "stribeck_friction"} & ids else None
    if sim is not None and {"coulomb_friction", "stribeck_friction"} & ids:
        away_from_rests = True
    elif sim is None and "coulomb_friction" in ids:
        apart = _apart_shares(accepted, ambiguous)
        terms = np.column_stack([base] + [t.columns for t in accepted] + [ramps])
        if "stribeck_friction" not in ids and _all_apart(terms[away], accepted, base.shape[1], apart):
            away_from_rests = True
        elif _all_apart(np.column_stack([terms, levels])[selection], accepted, base.shape[1], apart):
            stop_levels = levels
    sizing = away if away_from_rests else selection
    if away_from_rests:
        kept = _large_enough(accepted, base, ramps, target, sizing, threshold)
        ambiguous = [group for group in ambiguous
                     if group["chosen_for_fit"] not in {t.id for t in accepted} - {t.id for t in kept}]
        accepted = kept
        if sim is not None and "stribeck_friction" in {t.id for t in accepted}:
            terms = np.column_stack([base] + [t.columns for t in accepted] + [ramps, levels])
            if _all_apart(terms[selection], accepted, base.shape[1], _apart_shares(accepted, ambiguous)):
                sizing, stop_levels = selection, levels

    # final fits: selection numbers on training rows; reported parameters from all rows of the recording
    design = np.column_stack([base] + [t.columns for t in accepted]) if accepted else base
    train_coefficients, _ = _fit(design[train], target[train])
    augmented_prediction = known + design @ train_coefficients
    design_fit = np.column_stack([design, ramps, stop_levels])
    c, all_residual = _fit(design_fit[sizing], target[sizing])
    covariance = _hac_covariance(design_fit[sizing], all_residual)[:design.shape[1], :design.shape[1]]
    all_coefficients = c[:design.shape[1]]
    parameter_residual = target - design @ all_coefficients
    split_points = np.cumsum([base.shape[1]] + [t.columns.shape[1] for t in accepted])
    ids = [t.id for t in accepted]
    if "step_disturbance" in ids and not {"load_force", "position_spring"} & set(ids):
        # a step is a change of level: its size (and only its size) is taken from a fit with the level before it
        # free, unless a load or a spring with its rest position holds that level; the level itself is a load
        # too small to report (and in one-direction motion it would take a share of the Coulomb friction)
        position = ids.index("step_disturbance")
        step = np.arange(split_points[position], split_points[position + 1])
        levelled = np.column_stack([design_fit, -recording_rows])[sizing]
        c, r = _fit(levelled, target[sizing])
        all_coefficients[step] = c[step]
        covariance[np.ix_(step, step)] = _hac_covariance(levelled, r)[np.ix_(step, step)]
    blocks = np.split(all_coefficients, split_points[:-1])
    # the terms' coefficients by id (a term another completes is one of a kind): the term they complete may have
    # moved in the list since the candidate was built, when a term before it was dropped
    context = {"by_id": {term.id: block for term, block in zip(accepted, blocks[1:])}, "mass": mass_estimate}
    nominal_coefficients = blocks[0]
    base_cov = covariance[:base.shape[1], :base.shape[1]]
    nominal_report, nominal_axis = _nominal_report(nominal_info, nominal_coefficients, base_cov, base_names, real,
                                                   paired is not None, sim_lag)
    nominal_report["command_direction"] = direction
    if direction < 0:
        nominal_report["source"] += "; the command reversed (−force_cmd): it pushes against the position's direction"
    if nominal_info is None:
        context["mass"] = float(nominal_coefficients[0])
        ambiguous += _lag_or_delay(nominal_report, real.period_s)
        if "position_spring" not in ids:
            ambiguous += _spring_or_mass(rows, selection & is_real, nominal_report["moving_mass_kg"])
    effects, model_effects = [], []
    for index, term in enumerate(accepted):
        start, stop = split_points[index], split_points[index + 1]
        # a term that completes another is reported as the one effect they make (Stribeck: the whole friction),
        # its intervals from the covariance of both (Fs = Fc + the hump)
        completed = _columns_of(term.completes, accepted, base.shape[1])
        whole = np.r_[completed, np.arange(start, stop)]
        # beside a force gain g the command is the force over g: a force-like coefficient, in units of the command,
        # is g times smaller than the force the simulator's effect applies to the mechanics (its interval with g's)
        gain = _columns_of("force_gain", accepted, base.shape[1]) if term.id != "force_gain" else np.arange(0)

        def function(c, term=term, completed=completed.size, gained=gain.size):
            local = dict(context)
            if completed:
                local["by_id"] = context["by_id"] | {term.completes: c[:completed]}
            g = 1.0 / (1.0 + c[-1]) if gained else 1.0
            own = c[completed:c.size - gained]
            return {k: float(v) * (g if k in FORCE_SCALED_PARAMETERS else 1.0) for k, v in term.parameters(own, local).items()}
        used = np.r_[whole, gain]
        values, errors = _delta(function, all_coefficients[used], covariance[np.ix_(used, used)])
        ci = {k: [values[k] - 1.96 * errors[k], values[k] + 1.96 * errors[k]] for k in values
              if errors[k] > 0 and k not in term.shape}
        if term.reshaped is not None:
            # the shape was searched: its interval is the profile's, and the other parameters' intervals hold
            # those at its ends (beside a shape, the levels are known no better than the shape)
            own = np.arange(start, stop)
            levelled_step = term.id == "step_disturbance" and not {"load_force", "position_spring"} & set(ids)
            fitted = np.column_stack([design_fit, -recording_rows]) if levelled_step else design_fit
            key = next(iter(term.shape))
            ends = _shape_interval(term, fitted, own, target, sizing)
            # searched on all the selection's rows without the stops' levels, the shape's value can lie beside the
            # profile's least on the rows and design the parameters are sized with
            ci[key] = [min(*ends, values[key]), max(*ends, values[key])]
            for end in ends:
                moved = fitted.copy()
                moved[:, own] = term.reshaped(end)
                c_end, r_end = _fit(moved[sizing], target[sizing])
                cov_end = _hac_covariance(moved[sizing], r_end)
                at_end, errors_end = _delta(function, c_end[used], cov_end[np.ix_(used, used)])
                for k in ci:
                    if k != key and errors_end[k] > 0:
                        ci[k] = [min(ci[k][0], at_end[k] - 1.96 * errors_end[k]),
                                 max(ci[k][1], at_end[k] + 1.96 * errors_end[k])]
        contribution = design[sizing][:, whole] @ all_coefficients[whole]
        entry = {"id": term.id, "parameters": values, "ci95": ci, "where": term.where,
                 "explanation": f"{term.explanation}; RMS {_rms(contribution):.3g} N "
                                f"({100 * _rms(contribution) / force_rms:.3g} % of the RMS force command)",
                 "rms_N": _rms(contribution)}
        if any(term.id in group["ids"] and group.get("period_m", term.shape.get("period_m")) == term.shape.get("period_m")
               for group in ambiguous):  # a ripple's entry names its period
            model_effects.append({"id": term.id, "parameters": _model_parameters(term.id, values),
                                  "comment": "ambiguous on this data (see the report); chosen for the fit"})
            continue
        effects.append(entry)
        model_effects.append({"id": term.id, "parameters": _model_parameters(term.id, values)})
    # stribeck supersedes coulomb
    if any(e["id"] == "stribeck_friction" for e in model_effects):
        model_effects = [e for e in model_effects if e["id"] != "coulomb_friction"]
        effects = [e for e in effects if e["id"] != "coulomb_friction"]
    if nominal_info is not None:
        model_effects = [{"id": n, "parameters": v, "comment": _SIMULATION_MODEL}
                         for n, v in nominal_info["effects"]] + model_effects

    real_rows = is_real
    left = parameter_residual
    if {"coulomb_friction", "stribeck_friction"} & set(ids):
        # at a stop the friction holds whatever force the loop leaves: a level and a ramp there are no physics left
        # out (they repeat with the moves, a narrow peak at their rate beside a plain Coulomb friction)
        _, left = _fit(levels, parameter_residual)
    unexplained = _unexplained(rows, left, real_rows, threshold, force_rms, real.rate_hz, recording_rows > 0,
                               reference_rms)
    locate = _locate(rows, rows.force - nominal_prediction, real_rows, nominal_info, force_rms, real, accepted,
                     recording_rows > 0)
    fit = {}
    for label, prediction in (("nominal", nominal_prediction), ("augmented", augmented_prediction)):
        tr, te = train & real_rows, test & real_rows
        fit[label] = {"train": _fit_percent(rows.force[tr], prediction[tr]),
                      "test": _fit_percent(rows.force[te], prediction[te]),
                      "rel_force_error_train": _relative_error(rows.force[tr], prediction[tr]),
                      "rel_force_error_test": _relative_error(rows.force[te], prediction[te])}
    report = {
        "axis": axis,
        "nominal": nominal_report,
        "effects": [{k: v for k, v in e.items() if k != "rms_N"} | {"rms_N": e["rms_N"]} for e in effects],
        "ambiguous": ambiguous,
        "unexplained": unexplained,
        "fit": fit,
        "locate": locate,
        "shared_with_sim": [{"id": t.id, **{k: v for k, v in t.shape.items()}} for t in shared],
        "method": {"rate_hz": real.rate_hz, "cutoff_hz": real.cutoff_hz, "decimation": real.decimation,
                   "nyquist_cutoff_hz": nyquist_cutoff,
                   "filled_samples": real.filled_samples, "rows_left_out_near_holes": real.rows_left_out,
                   "channel": real.channel,
                   "answered_position_noise_m_per_sqrt_hz": math.sqrt(real.noise_psd),
                   "times": "s since the recording's first sample (as the simulator counts them)",
                   "recording_start_s": real.start_s,
                   "filter": "4th-order Butterworth, zero-phase; central differences; FIR decimation",
                   "train_rows": int(np.count_nonzero(train & real_rows)),
                   "test_rows": int(np.count_nonzero(test & real_rows)),
                   "test": "--validate recording" if held is not None else f"last {1 - train_fraction:.0%} of the recording",
                   "minimum_force_share": MINIMUM_FORCE_SHARE, "force_rms_N": force_rms,
                   "hac_lags": _lags(int(np.count_nonzero(selection)))},
    }
    if sim is not None:
        report["comparison"] = _compare(recording, sim, axis)
    residuals = {}  # on each recording's own clock, to sit beside its signals
    for label, prediction in (("nominal", nominal_prediction), ("augmented", augmented_prediction)):
        own = real_rows & ~test if held is not None else real_rows
        residuals[label] = (rows.t[own] + real.start_s, direction * (rows.force - prediction)[own])
        if held is not None:
            residuals[f"{label}_validate"] = (rows.t[test] + held.start_s, direction * (rows.force - prediction)[test])
    notes = ()
    if nominal_info is None:
        notes = ("mass and viscous friction refitted in the units of the force command (a command gain is folded in)",)
    if direction < 0:
        notes += ("the force command pushes against the position's direction: this model is in units of the "
                  "reversed command (−force_cmd)",)
    foreign = nominal_info is None and "table" not in recording.metadata
    return Diagnosis(report=_clean(report), axis=axis, nominal_axis=nominal_axis, model_effects=tuple(model_effects),
                     generic_rate_hz=1.0 / real.period_s if foreign else None,
                     residuals=residuals, notes=notes)


def _offered_again(diagnosis: Diagnosis) -> set:
    """The candidates a check diagnoses again with: the reported effects, those chosen for the fit of an ambiguity,
    and a Coulomb level beside a Stribeck hump (which completes one)."""
    offered = {entry["id"] for entry in diagnosis.report["effects"]}
    offered |= {e["id"] for e in diagnosis.model_effects if e.get("comment") not in (None, _SIMULATION_MODEL)}
    return offered | ({"coulomb_friction"} if "stribeck_friction" in offered else set())


def _nominal_known(info: dict, data: KinematicData, floor: float) -> np.ndarray:
    model = info["mass"] * data.a + info["viscous"] * data.v
    for name, values in info["effects"]:
        model = model + _known_effect_force(name, values, data, floor)
    return model / info["gain"]


def _paired_residual(real: KinematicData, sim: KinematicData, info: dict, train: np.ndarray) -> np.ndarray | None:
    """The simulation's own residual against its model at the recording's rows, when the two are the same
    experiment — the same rate, the simulation covering the recording's rows, positions that agree to
    :data:`PAIRED_POSITION_SHARE` of the recording's position spread (RMS) — and when subtracting it
    predicts the recording's held-out force better than the fitted nominal lag does (it does not when the
    two runs differ in their noise); else None."""
    if abs(sim.rate_hz - real.rate_hz) > 1e-6 * real.rate_hz or sim.t[0] > real.t[0] + 0.5 / real.rate_hz \
            or sim.t[-1] < real.t[-1] - 0.5 / real.rate_hz:
        return None
    position = np.interp(real.t, sim.t, sim.x)
    if _rms(real.x - position) > PAIRED_POSITION_SHARE * float(np.std(real.x)):
        return None
    floor = 0.005 * float(np.percentile(np.abs(sim.v), 99))
    own = sim.force - _nominal_known(info, sim, floor)
    paired = np.interp(real.t, sim.t, own)
    # the alternative: the nominal lag fitted on the training rows of both runs
    residual = real.force - _nominal_known(info, real, floor)
    lag, _ = _fit(np.r_[real.jerk[train], sim.jerk][:, None], np.r_[residual[train], own])
    held_out = ~train
    if not _rms((residual - paired)[held_out]) < _rms((residual - lag[0] * real.jerk)[held_out]):
        return None
    return paired


def _apart_shares(accepted: list, ambiguous: list) -> list:
    """The share of each accepted term's tested columns another design may explain before the term is unknown
    there (:func:`_all_apart`): :data:`COLLINEAR_SHARE` for a term chosen for the fit in an ambiguity, else
    :data:`AMBIGUITY_SHARE`."""
    chosen = {group["chosen_for_fit"] for group in ambiguous}
    return [COLLINEAR_SHARE if term.id in chosen else AMBIGUITY_SHARE for term in accepted]
