"""The check by re-simulation: the reported parameters corrected for the shift the method itself makes, found on the
run simulated with them."""
from __future__ import annotations

import dataclasses
import math

from workbench.diagnosis.analysis import MINIMUM_FORCE_SHARE, _SIMULATION_MODEL, _diagnosis, _offered_again
from workbench.diagnosis.data import _read_axis
from workbench.diagnosis.regression import _rms
from workbench.diagnosis.report import (
    _LEVELS, _SIZE_PARAMETERS, Diagnosis, _by_occurrence, _difference, _joined_with_shift, _model_at, _size_of,
    _with_effects)
from workbench.errors import InputError

#: steps of the check by re-simulation, each a simulation and a diagnosis of it
RE_SIMULATION_STEPS = 3


def _checked_by_re_simulation(diagnosis: Diagnosis, recording, sim, axis: str, train_fraction: float) -> Diagnosis:
    """``diagnosis`` of ``recording`` with each reported parameter corrected for the shift the method itself makes.

    Indirect inference: the values θ are sought whose run the method diagnoses as the recording's values p. The
    run of ``sim`` (its seed, experiment, shapes, controller and model) is simulated with the augmented model's
    effects at θ (first θ = p) and diagnosed against ``sim`` as the recording was, the model's own effects alone as
    candidates; where an effect is found again at g, θ moves by p − g (at most :data:`RE_SIMULATION_STEPS` steps,
    ending after one that moves every parameter by less than a quarter of its interval's half-width). The
    loop answers an effect through the table's current loops and look-up table, which the inverse dynamics does
    not model: a mass change came out 2–25 % small. A step is taken only where its run's force command is closer
    to the recording's than the simulation's is (else the augmented model does not make the recording's run, and
    a shift found on it says nothing of the recording); an effect not found again keeps the θ it has, and so does
    one whose θ would reverse a level (or gain − 1) or grow it by half or more (no small bias: the method is not
    near linear there). An effect whose force at θ falls below :data:`MINIMUM_FORCE_SHARE` of the RMS force
    command is no longer reported: the method makes it up, finding it at its size in runs that have far less. The
    interval is the found one joined with the found one moved by θ − p (it holds both values). ``sim`` recordings
    the simulator cannot rebuild leave the diagnosis as it is; the report's ``method.re_simulation_check`` and each
    effect's ``re_simulation`` say what was done."""
    from workbench.effects import Effect
    from workbench.simulation import RUN_METADATA_KEYS, run_from_metadata, simulate

    report = diagnosis.report
    method = report["method"]
    missing = [key for key in RUN_METADATA_KEYS if key not in sim.metadata]
    if not report["effects"] or missing:
        method["re_simulation_check"] = (
            "none: no effect reported" if not report["effects"]
            else f"skipped: --sim is no run the simulator can rebuild (its metadata lacks {missing[0]})")
        return diagnosis
    entries = _by_occurrence(report["effects"])
    found = {key: dict(entry["parameters"]) for key, entry in entries.items()}
    intervals = {key: dict(entry["ci95"]) for key, entry in entries.items()}
    theta, again_at, steps = dict(found), {}, 0
    offered = _offered_again(diagnosis)
    try:
        settings, table, controllers = run_from_metadata(sim.metadata)
        measured = _read_axis(recording, axis, "recording").force
        nominal_error = _rms(measured - _read_axis(sim, axis, "--sim").force)
        for _ in range(RE_SIMULATION_STEPS):
            added = tuple(Effect(e["id"], dict(e["parameters"]), axis=axis)
                          for e in _model_at(diagnosis.model_effects, theta) if e.get("comment") != _SIMULATION_MODEL)
            rerun = simulate(dataclasses.replace(settings, effects=settings.effects + added), table=table,
                             controllers=controllers)
            force = _read_axis(rerun, axis, "re-simulation").force
            if force.size != measured.size or not _rms(measured - force) < nominal_error:
                break
            seen = _by_occurrence(_diagnosis(rerun, axis=axis, sim=sim, train_fraction=train_fraction, validate=None,
                                             candidates=tuple(offered)).report["effects"])
            moved, settled = False, True
            for key, values in found.items():
                shown = seen.get(key, {}).get("parameters")
                if shown is None or set(shown) != set(values):
                    continue
                step = _difference(values, shown)
                moved_to = {k: theta[key][k] + step[k] for k in values}
                # nor a Stribeck hump (Fs − Fc) reversed: a level too, and the friction no Stribeck friction then
                if (all(0.0 <= _size_of(k, moved_to[k]) / _size_of(k, v) < 1.5
                        for k, v in values.items() if k in _SIZE_PARAMETERS)
                        and not moved_to.get("Fs_N", math.inf) < moved_to.get("Fc_N", 0.0)):
                    theta[key], again_at[key], moved = moved_to, shown, True
                    # settled: the step moves each parameter by less than a quarter of its interval's half-width
                    settled &= all(abs(step[k]) < 0.125 * (high - low) for k, (low, high) in intervals[key].items())
            if not moved:
                break
            steps += 1
            if settled:
                break
    except (InputError, KeyError, TypeError, ValueError) as error:
        method["re_simulation_check"] = f"skipped: the run could not be simulated again ({error})"
        return diagnosis
    if not steps:
        method["re_simulation_check"] = (
            "not applied: no effect was found again in the run simulated with the augmented model against --sim "
            "without its correction reversing it or growing it by half, or that run's force command was no closer "
            "to the recording's than the simulation's")
        return diagnosis
    threshold = MINIMUM_FORCE_SHARE * method["force_rms_N"]
    dropped = []
    for key, entry in entries.items():
        values = found[key]
        shares = [_size_of(k, theta[key][k]) / _size_of(k, v) for k, v in values.items() if k in _LEVELS]
        if shares and entry["rms_N"] * min(shares) < threshold:
            dropped.append(key)  # the method makes it up: at its size it is no finding
            continue
        entry["ci95"] = _joined_with_shift(entry["ci95"], {k: theta[key][k] - values[k] for k in values})
        entry["parameters"] = theta[key]
        entry["re_simulation"] = ({"found": values, "found_again_last": again_at[key]} if key in again_at else
                                  "not found again in the runs simulated with the augmented model without its "
                                  "correction reversing it or growing it by half: as found")
    method["re_simulation_check"] = (
        f"{steps} step(s) of the run simulated with the augmented model and diagnosed against --sim: each parameter "
        "moved by the shift found there (an effect's re_simulation says what was found again)" + (
            "; no longer reported, their size moving less than the minimum force share once checked: "
            + ", ".join(key[0] for key in dropped) if dropped else ""))
    return _with_effects(diagnosis, entries, theta, dropped)
