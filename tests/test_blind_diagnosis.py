"""The diagnosis run blind on the concealed cases (workbench.concealed): recall, false discoveries and
parameter errors against the issue's targets.

Runs only with ``WORKBENCH_BLIND=1`` (108 cases generated and diagnosed in about 4–5 min), e.g.
``WORKBENCH_BLIND=1 python -m pytest tests/test_blind_diagnosis.py -s``; ``.ci/run`` can run it as its
own step after the tests. ``WORKBENCH_BLIND_SEED=N`` draws the cases from seed N instead of 0 (another
draw of the same generator, to see that a result is not the draw's). Targets: of the effects whose share of the RMS force command is at least
5 %, at least 95 % found and named; no catalogue effect on any null case; magnitudes (Fc, Fs,
amplitude, F, k; dM and gain − 1 against --sim) within 10 %, periods within 3 %, delays within half a
sample, x0 within 10 % of the travel. An effect the recording cannot tell from the nominal model or another
catalogue term (the generator's least-squares check on the truth: a stand-in explains at least
:data:`~workbench.concealed.INDISTINCT_R2` of its force's power; a spring on a single sine, a load in one-way motion,
a delay beside a foreign axis's own lag) is found when the report names it or lists it as ambiguous, as the issue
asks of such terms; naming a stand-in for it without saying so is a miss.
Both figures are printed. A load beside a spring is counted as the spring's rest position,
a Coulomb friction beside a Stribeck friction as part of its levels (see :func:`_canonical`). On a generic (foreign) axis without --sim the force-like
parameters are compared in the units of the force command (the truth divided by the command gain),
since nothing in such a recording fixes the gain.
"""
import dataclasses
import os

import pytest
from tolerances import tolerance_error

from workbench.concealed import INDISTINCT_R2

pytestmark = pytest.mark.skipif(os.environ.get("WORKBENCH_BLIND") != "1",
                                reason="the blind diagnosis suite runs with WORKBENCH_BLIND=1")

COUNTED_SHARE = 0.05


def _parameter_errors(truth, reported, case):
    """[(parameter, error in units of its tolerance)]: ≤ 1 is within tolerance; missing counts as inf."""
    rows = []
    # on a foreign axis the force-like parameters are known only in the units of the force command
    for key, true in truth.command_units.items():
        value = reported.get(key)
        error = tolerance_error(key, float(value) if value is not None else 0.0, true, travel_m=case.travel_m,
                                period_s=case.period_s)
        if error is not None:
            rows.append((key, error if value is not None else float("inf")))
    return rows


@pytest.fixture(scope="module")
def results():
    diagnosis = pytest.importorskip("workbench.diagnosis")
    from workbench.concealed import blind, generate_cases

    rows = []
    for case in generate_cases(int(os.environ.get("WORKBENCH_BLIND_SEED", "0"))):
        # the --sim is the user's own simulation of the nominal model: its metadata (the model) stays
        report = diagnosis.diagnose(blind(case.recording), axis=case.axis, sim=case.sim_recording,
                                    train_fraction=0.6).report
        rows.append((case, report))
    return rows


def _canonical(truth):
    """The truth with the pairs no data tells apart made the one effect they are on any motion: a load beside a
    spring is the spring's rest position (F − k (x − x0) = −k (x − (x0 + F/k)); the spring keeps its share), a
    Coulomb friction beside a Stribeck friction is part of the Stribeck friction's levels (both Fc and Fs grow by
    its Fc; the larger share, which the sum of two forces opposing the motion exceeds)."""
    truth = list(truth)
    names = [effect.name for effect in truth]
    if {"load_force", "position_spring"} <= set(names):
        load = truth[names.index("load_force")]

        def moved(values, load_values):
            return values | {"x0_m": values["x0_m"] + load_values["F_N"] / values["k_N_per_m"]}
        truth = [dataclasses.replace(e, parameters=moved(e.parameters, load.parameters),
                                     command_units=moved(e.command_units, load.command_units))
                 if e.name == "position_spring" else e for e in truth if e.name != "load_force"]
    names = [effect.name for effect in truth]
    if {"coulomb_friction", "stribeck_friction"} <= set(names):
        coulomb = truth[names.index("coulomb_friction")]

        def raised(values, coulomb_values):
            return values | {"Fc_N": values["Fc_N"] + coulomb_values["Fc_N"], "Fs_N": values["Fs_N"] + coulomb_values["Fc_N"]}
        truth = [dataclasses.replace(e, parameters=raised(e.parameters, coulomb.parameters),
                                     command_units=raised(e.command_units, coulomb.command_units),
                                     share=max(e.share, coulomb.share))
                 if e.name == "stribeck_friction" else e for e in truth if e.name != "coulomb_friction"]
    return truth


def _summary(results):
    counted = found = ambiguous = ambiguous_found = 0
    covered = intervals = 0  # checked parameters whose truth lies within the reported 95 % interval
    null_cases = null_false = other_false = 0
    parameter_checks = parameter_failures = 0
    lines = [f"{'case':58s} {'truth (share %)':44s} reported / parameter errors (× tolerance; * the truth outside "
             "the reported 95 % interval)"]
    per_effect = {}
    for case, report in results:
        reported = {entry["id"]: entry.get("parameters", {}) for entry in report.get("effects", [])}
        reported_ci = {entry["id"]: entry.get("ci95", {}) for entry in report.get("effects", [])}
        true_names = {effect.name for effect in case.truth}
        named_ambiguous = {name for entry in report.get("ambiguous", []) for name in entry["ids"]}
        if case.null:
            null_cases += 1
            null_false += bool(reported)
        else:
            other_false += len(set(reported) - true_names)
        notes = []
        for effect in _canonical(case.truth):
            if effect.share < COUNTED_SHARE:
                continue
            counted += 1
            stats = per_effect.setdefault(effect.name, [0, 0, 0, 0])
            stats[0] += 1
            if effect.name in reported:
                found += 1
                stats[1] += 1
                for key, error in _parameter_errors(effect, reported[effect.name], case):
                    parameter_checks += 1
                    stats[2] += 1
                    failed = not error <= 1.0
                    parameter_failures += failed
                    stats[3] += failed
                    outside = ""
                    if key in reported_ci[effect.name]:
                        low, high = reported_ci[effect.name][key]
                        intervals += 1
                        inside = low <= effect.command_units[key] <= high
                        covered += inside
                        outside = "" if inside else "*"
                    notes.append(f"{key} {error:.2f}{outside}")
            elif effect.name in named_ambiguous and effect.stand_in_r2 >= INDISTINCT_R2:
                # the generator's check on the truth says the data cannot tell it, and the report says so too
                found += 1
                ambiguous_found += 1
                stats[1] += 1
                notes.append(f"{effect.name} ambiguous, as the truth is (stand-in R² {effect.stand_in_r2:.3f})")
            elif effect.name in named_ambiguous:  # a miss: the truth keeps enough to be told apart
                ambiguous += 1
                notes.append(f"{effect.name} ambiguous (stand-in R² {effect.stand_in_r2:.3f})")
        truth_text = ", ".join(f"{e.name} {100 * e.share:.1f}" for e in case.truth) or "null"
        lines.append(f"{case.name:58s} {truth_text:44s} {','.join(reported) or '-'} {' '.join(notes)}")
    lines.append("")
    lines.append(f"{'effect':20s} {'counted':>8s} {'found':>6s} {'recall':>7s} {'params':>7s} {'in tol':>7s}")
    for name, (n, hit, checks, failures) in sorted(per_effect.items()):
        lines.append(f"{name:20s} {n:8d} {hit:6d} {hit / n:7.2f} {checks:7d} {checks - failures:7d}")
    recall = found / counted if counted else float("nan")
    lines.append(f"recall {found}/{counted} = {recall:.3f} (effects with share >= {COUNTED_SHARE:.0%}; "
                 f"{ambiguous_found} of them reported ambiguous where the truth cannot be told apart; named: "
                 f"{found - ambiguous_found}/{counted} = {(found - ambiguous_found) / max(counted, 1):.3f}); "
                 f"null cases with a catalogue effect reported: {null_false}/{null_cases}; "
                 f"effects reported beside the truth in effect cases: {other_false}; "
                 f"parameters within tolerance: {parameter_checks - parameter_failures}/{parameter_checks}; "
                 f"misses reported as ambiguous: {ambiguous}/{counted - found}; "
                 f"truth within the reported 95 % interval: {covered}/{intervals}")
    return "\n".join(lines), recall, null_false, null_cases, parameter_failures, counted


def test_blind_diagnosis_meets_the_targets(results):
    text, recall, null_false, null_cases, parameter_failures, counted = _summary(results)
    print("\n" + text)
    assert len(results) - null_cases >= 50 and null_cases >= 20
    assert counted >= 40
    assert recall >= 0.95, text
    assert null_false == 0, text
    assert parameter_failures == 0, text
