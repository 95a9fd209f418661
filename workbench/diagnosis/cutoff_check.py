"""The check at a lower cut-off: without ``--sim``, each reported interval is widened by the shift its parameter
makes when the diagnosis is run again with the filter's cut-off half an octave lower."""
from __future__ import annotations

from workbench.diagnosis.analysis import _diagnosis, _offered_again
from workbench.diagnosis.report import (
    _LEVELS, _SIZE_PARAMETERS, Diagnosis, _by_occurrence, _difference, _joined_with_shift, _size_of, _with_effects)
from workbench.errors import InputError

#: the check's filter cut-off, as a share of the diagnosis's own: half an octave lower
CHECK_CUTOFF_SHARE = 2**-0.5


def _checked_at_a_lower_cutoff(diagnosis: Diagnosis, recording, axis: str, train_fraction: float,
                               validate) -> Diagnosis:
    """``diagnosis`` of ``recording`` with each reported interval joined with itself moved by the shift found at
    :data:`CHECK_CUTOFF_SHARE` times the filter cut-off.

    The inverse dynamics sees the force and the motion through one low-pass filter: a friction's step at a reversal,
    a Stribeck hump and the position noise the loop answers are rounded or let through by it, and the estimates take
    a bias that the HAC interval, which holds the residual's scatter only, does not show (on the blind cases the
    truth lay outside 12 % of those intervals; see docs/diagnosis.md, step 12). The recording is diagnosed again at
    the lower cut-off with the reported effects alone as candidates; where an effect is found again with no level
    reversed, its interval becomes the union of the interval and the interval moved by the shift, so it holds both
    estimates. The parameters stay as found. An effect whose every level's interval, so widened, holds zero (gain − 1
    for a gain) is no longer reported, nor in the model: it is no larger than its interval. The report's
    ``method.cutoff_check`` and each effect's ``at_lower_cutoff`` say what was done."""
    report = diagnosis.report
    method = report["method"]
    if not report["effects"]:
        method["cutoff_check"] = "none: no effect reported"
        return diagnosis
    try:
        again = _diagnosis(recording, axis=axis, sim=None, train_fraction=train_fraction, validate=validate,
                           candidates=tuple(_offered_again(diagnosis)), cutoff_share=CHECK_CUTOFF_SHARE)
    except InputError as error:
        method["cutoff_check"] = f"skipped: the recording could not be diagnosed at the lower cut-off ({error})"
        return diagnosis
    seen = _by_occurrence(again.report["effects"])
    widened, dropped = 0, []
    entries = _by_occurrence(report["effects"])
    for key, entry in entries.items():
        values = entry["parameters"]
        shown = seen.get(key, {}).get("parameters")
        if shown is None or set(shown) != set(values) or any(
                _size_of(k, shown[k]) * _size_of(k, v) <= 0 for k, v in values.items() if k in _SIZE_PARAMETERS):
            entry["at_lower_cutoff"] = "not found again, or found with a level reversed: the interval as found"
            continue
        entry["ci95"] = _joined_with_shift(entry["ci95"], _difference(shown, values))
        entry["at_lower_cutoff"] = shown
        widened += 1
        levels = [_size_of(k, low) * _size_of(k, high) for k, (low, high) in entry["ci95"].items() if k in _LEVELS]
        if levels and all(product <= 0 for product in levels):
            dropped.append(key)
    method["cutoff_check"] = (
        f"{widened} of {len(report['effects'])} effect(s) found again at a filter cut-off of "
        f"{again.report['method']['cutoff_hz']:.3g} Hz (against {method['cutoff_hz']:.3g} Hz): their intervals "
        "hold the estimates at both (an effect's at_lower_cutoff gives the one there)" + (
            "; the others, not found again there (or with a level reversed), keep their intervals as found"
            if widened < len(entries) else "") + (
            "; no longer reported, their levels' intervals so widened holding zero: "
            + ", ".join(key[0] for key in dropped) if dropped else ""))
    return _with_effects(diagnosis, entries, {}, dropped)
