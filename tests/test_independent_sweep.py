"""The diagnosis run on recordings of an axis it was not built beside (tests/cascade_axis.py: a cascade loop,
Karnopp friction, none of workbench's simulators or its concealed-case generator), drawn over rates of 250 Hz to
8 kHz, masses, drive gains, force lags, loop bandwidths, encoders and three kinds of motion (point-to-point moves
with rests, multisines, triangles), one catalogue effect or none per recording. The effect is not concealed: it
is sized as a share of the force command, and the loop moves the position by it as it will.

Runs only with ``WORKBENCH_INDEPENDENT=1`` (105 recordings in about 4 min), e.g.
``WORKBENCH_INDEPENDENT=1 python -m pytest tests/test_independent_sweep.py -s``; it prints what was found per
effect and motion, and asserts the targets of the blind suite (tests/test_blind_diagnosis.py). Parameters are
compared in the units of the force command (the truth over the drive's gain).
"""
import math
import os

import numpy as np
import pytest
from tolerances import STEP_TIME_S, tolerance_error

pytestmark = pytest.mark.skipif(os.environ.get("WORKBENCH_INDEPENDENT") != "1",
                                reason="the independent sweep runs with WORKBENCH_INDEPENDENT=1")

EFFECTS = (None, "coulomb_friction", "stribeck_friction", "load_force", "position_spring", "force_ripple",
           "step_disturbance")
SHARES = (0.05, 0.1, 0.2)
RECORDINGS = 105


def _draw(index: int):
    """(recording, effect id or None, truth in command units, kind of motion, rate Hz) of recording ``index``."""
    import cascade_axis

    rng = np.random.default_rng(index)
    rate = float(rng.choice((250.0, 800.0, 1000.0, 2500.0, 8000.0)))
    kind = str(rng.choice(("multisine", "moves", "triangle")))
    duration = float(rng.choice((12.0, 15.0, 20.0)))
    if kind == "multisine":
        reference = cascade_axis.multisine(rng.uniform(2e-3, 8e-3, 4), rng.uniform(0.3, 3.0, 4), rng.uniform(0, 2 * np.pi, 4),
                                           rate, duration)
    elif kind == "moves":
        count = int(duration / 0.9)
        reference = cascade_axis.moves(rng.uniform(-0.03, 0.03, count), float(rng.uniform(0.3, 0.6)),
                                       float(rng.uniform(0.1, 0.4)), rate)
    else:
        reference = cascade_axis.triangle(float(rng.uniform(0.01, 0.03)), float(rng.uniform(1.0, 3.0)), rate, duration)
    mass = float(np.exp(rng.uniform(np.log(0.3), np.log(30.0))))
    plant = dict(rate=rate, mass=mass, viscous=float(rng.uniform(1.0, 40.0) * math.sqrt(mass)),
                 gain=float(np.exp(rng.uniform(np.log(0.1), np.log(10.0)))), lag=float(rng.choice((0.0, 0.3e-3, 0.8e-3))),
                 bandwidth_hz=float(min(rng.uniform(5.0, 20.0), rate / 60)),
                 resolution=float(rng.choice((0.05e-6, 0.5e-6, 1e-6))), noise=float(rng.uniform(0.1e-6, 0.8e-6)),
                 seed=index)
    effect, share = EFFECTS[index % len(EFFECTS)], SHARES[index % len(SHARES)]
    nominal = cascade_axis.record(reference, **plant).channel("x/position_loop")
    force = plant["gain"] * math.sqrt(float(np.mean(np.square(nominal["x/force_cmd"]))))  # RMS drive force, N
    speed = math.sqrt(float(np.mean(np.square(np.gradient(reference, 1.0 / rate)))))
    g = plant["gain"]
    physics, truth = {}, {}
    if effect == "coulomb_friction":
        physics = {"coulomb": share * force}
        truth = {"Fc_N": share * force / g}
    elif effect == "stribeck_friction":
        fc = 0.6 * share * force
        physics = {"coulomb": fc, "static": fc * float(rng.uniform(1.5, 2.5)),
                   "stribeck_speed": float(rng.uniform(0.1, 0.3)) * speed}
        truth = {"Fc_N": fc / g, "Fs_N": physics["static"] / g}
    elif effect == "load_force":
        physics = {"load": float(rng.choice((-1.0, 1.0))) * share * force}
        truth = {"F_N": -physics["load"] / g}  # the recording's load_force is the force on the mover
    elif effect == "position_spring":
        rest = float(np.mean(reference) + rng.uniform(-0.3, 0.3) * np.ptp(reference))
        physics = {"spring": share * force / max(float(np.std(reference)), 1e-4), "rest": rest}
        truth = {"k_N_per_m": physics["spring"] / g, "x0_m": rest}
    elif effect == "force_ripple":
        physics = {"ripple": share * force * math.sqrt(2.0), "pitch": float(rng.uniform(1e-3, 6e-3)),
                   "phase": float(rng.uniform(0, 2 * np.pi))}
        truth = {"amplitude_N": physics["ripple"] / g, "period_m": physics["pitch"]}
    elif effect == "step_disturbance":
        physics = {"step": float(rng.choice((-1.0, 1.0))) * share * force / 0.7,
                   "step_time": float(rng.uniform(0.35, 0.65) * duration)}
        truth = {"F_N": -physics["step"] / g, "t_s": physics["step_time"]}
    return cascade_axis.record(reference, **plant, **physics), effect, truth, kind, rate, float(np.ptp(reference))


def _error(key, value, true, travel, rate):
    """The error of ``value`` in units of its tolerance (≤ 1 is within): the issue's, and a step's time within
    :data:`tolerances.STEP_TIME_S`."""
    if key == "t_s":
        return abs(value - true) / STEP_TIME_S
    return tolerance_error(key, value, true, travel_m=travel, period_s=1.0 / rate)


@pytest.fixture(scope="module")
def results():
    from workbench.diagnosis import diagnose

    rows = []
    for index in range(RECORDINGS):
        recording, effect, truth, kind, rate, travel = _draw(index)
        report = diagnose(recording).report
        rows.append((index, effect, truth, kind, rate, travel, report))
    return rows


def test_independent_sweep(results):
    counted, found, null_false, nulls, checks, failures, beside = {}, {}, 0, 0, 0, 0, 0
    covered = intervals = 0  # checked parameters whose truth lies within the reported 95 % interval
    lines = [f"{'#':>3s} {'effect':18s} {'motion':10s} {'rate':>6s} reported / parameter errors (× tolerance; * the "
             "truth outside the reported 95 % interval)"]
    for index, effect, truth, kind, rate, travel, report in results:
        reported = {e["id"]: e["parameters"] for e in report["effects"]}
        reported_ci = {e["id"]: e.get("ci95", {}) for e in report["effects"]}
        notes = []
        if effect is None:
            nulls += 1
            null_false += bool(reported)
        else:
            counted[(effect, kind)] = counted.get((effect, kind), 0) + 1
            beside += len(set(reported) - {effect})
            if effect in reported:
                found[(effect, kind)] = found.get((effect, kind), 0) + 1
                for key, true in truth.items():
                    error = _error(key, reported[effect][key], true, travel, rate)
                    checks += 1
                    failures += not error <= 1.0
                    outside = ""
                    if key in reported_ci[effect]:
                        low, high = reported_ci[effect][key]
                        intervals += 1
                        covered += low <= true <= high
                        outside = "" if low <= true <= high else "*"
                    notes.append(f"{key} {error:.2f}{outside}")
        lines.append(f"{index:3d} {str(effect):18s} {kind:10s} {rate:6g} {','.join(reported) or '-'} {' '.join(notes)}")
    lines.append("")
    for effect in EFFECTS[1:]:
        per_kind = ", ".join(f"{kind} {found.get((effect, kind), 0)}/{counted[(effect, kind)]}"
                             for kind in ("moves", "multisine", "triangle") if (effect, kind) in counted)
        lines.append(f"{effect:18s} found {sum(found.get((effect, k), 0) for k in ('moves', 'multisine', 'triangle'))}"
                     f"/{sum(counted.get((effect, k), 0) for k in ('moves', 'multisine', 'triangle'))} ({per_kind})")
    total, hits = sum(counted.values()), sum(found.values())
    lines.append(f"recall {hits}/{total} = {hits / total:.3f}; null recordings with an effect: {null_false}/{nulls}; "
                 f"parameters within tolerance: {checks - failures}/{checks}; effects reported beside the truth: {beside}; "
                 f"truth within the reported 95 % interval: {covered}/{intervals}")
    text = "\n".join(lines)
    print("\n" + text)
    assert null_false == 0, text
    assert hits / total >= 0.95, text
    assert failures == 0, text
