"""Summary numbers of a run, all from the measured (encoder) position: the ``--summary-json`` content.

Step references (square, line-square): the settled part of a half period runs from
``SETTLE_AFTER_S`` after a switch to the next switch, over the switches from ``EVALUATE_FROM_S`` on;
``steady_state_error_um`` is the largest |reference − position| over the settled parts and
``overshoot_percent`` the largest overshoot beyond the new level in % of the step. Other references:
``steady_state_error_um`` is the largest error after ``EVALUATE_FROM_S`` and ``overshoot_percent`` is None.
``rms_error_um`` is the RMS error over t ≥ ``EVALUATE_FROM_S``.
"""
from __future__ import annotations

import math

import numpy as np

from workbench.recording import Recording

__all__ = ["summarize", "SETTLE_AFTER_S", "EVALUATE_FROM_S", "DISTURBANCE_BAND_M"]

SETTLE_AFTER_S = 0.6
EVALUATE_FROM_S = 3.0
DISTURBANCE_BAND_M = 5e-6
VELOCITY_WINDOW_S = 10e-3


def _none_if_nan(value: float):
    return None if value is None or not math.isfinite(value) else float(value)


def _step_metrics(t, reference, position, saturated, steps):
    errors, overshoots, saturation_ms = [], [], []
    for index, start in enumerate(steps):
        end = steps[index + 1] if index + 1 < len(steps) else t[-1] + 1e-9
        window = (t >= start) & (t < end)
        if window.any():
            saturation_ms.append(float(saturated[window].sum() * (t[1] - t[0]) * 1e3))
        if start < EVALUATE_FROM_S - 1e-9:
            continue
        settled = (t >= start + SETTLE_AFTER_S) & (t < end)
        if settled.any():
            errors.append(np.max(np.abs(reference[settled] - position[settled])))
        before = reference[max(np.searchsorted(t, start) - 1, 0)]
        level = reference[np.searchsorted(t, start)]
        step = level - before
        if window.any() and step != 0:
            beyond = (position[window] - level) * np.sign(step)
            overshoots.append(max(0.0, float(beyond.max())) / abs(step) * 100.0)
    return (max(errors) if errors else math.nan, max(overshoots) if overshoots else math.nan, saturation_ms)


def summarize(recording: Recording) -> dict:
    """The run's summary: ``{"experiment", "controller", "axes": {"x": {...}, "y": {...}}}``."""
    meta = recording.metadata
    steps = [s for s in meta.get("step_times_s", [])]
    step_reference = meta["experiment"] in ("square", "line-square")
    axes = {}
    for axis in ("x", "y"):
        channel = recording.channel(f"{axis}/position_loop")
        t = channel.t_s
        reference = channel[f"{axis}/ref"]
        position = channel[f"{axis}/pos"]
        error = reference - position
        late = t >= EVALUATE_FROM_S
        converged = np.flatnonzero(recording.signal(f"{axis}/converged") > 0)
        summary = {
            "converged_at_s": float(t[converged[0]]) if converged.size else None,
            "rms_error_um": _none_if_nan(np.sqrt(np.mean(error[late] ** 2)) * 1e6 if late.any() else math.nan),
        }
        if step_reference:
            steady, overshoot, saturation = _step_metrics(t, reference, position, channel[f"{axis}/saturated"], steps)
            summary["steady_state_error_um"] = _none_if_nan(steady * 1e6)
            summary["overshoot_percent"] = _none_if_nan(overshoot)
            summary["saturation_ms_per_step"] = saturation
        else:
            summary["steady_state_error_um"] = _none_if_nan(np.max(np.abs(error[late])) * 1e6 if late.any() else math.nan)
            summary["overshoot_percent"] = None
        switches = [e.t_ns / 1e9 for e in recording.events if e.axis == axis and e.kind == "mode_switch"]
        summary["switched_to_adaptive_at_s"] = switches[0] if switches else None
        summary["guard_trips"] = sum(1 for e in recording.events if e.axis == axis and e.kind == "guard_trip")
        if meta["experiment"] == "speed-step":
            summary.update(_speed_step_metrics(t, channel[f"{axis}/vel_ref"], position))
        disturbance = [e for e in meta.get("effects", []) if e["name"] == "step_disturbance" and e["axis"] == axis]
        if disturbance:
            onset = disturbance[0]["parameters"]["t_s"]
            later_steps = [step for step in steps if step > onset]
            summary["disturbance_recovery_s"] = _recovery_time(t, error, onset, later_steps[0] if later_steps else math.inf)
        axes[axis] = summary
    return {"experiment": meta["experiment"], "controller": meta["controller"], "axes": axes}


def _speed_step_metrics(t, velocity_reference, position) -> dict:
    """Time to 98 % of the velocity step and overshoot, from a 10 ms central difference of the encoder."""
    half = max(1, round(VELOCITY_WINDOW_S / (t[1] - t[0]) / 2))
    velocity = np.full_like(position, np.nan)
    velocity[half:-half] = (position[2 * half:] - position[:-2 * half]) / (t[2 * half:] - t[:-2 * half])
    target = velocity_reference[-1]
    reached = np.flatnonzero(velocity >= 0.98 * target)
    return {
        "velocity_reference_m_s": float(target),
        "rise_time_98_s": float(t[reached[0]]) if reached.size else None,
        "velocity_overshoot_percent": float(max(0.0, np.nanmax(velocity) / target - 1.0) * 100.0),
    }


def _recovery_time(t, error, onset_s, until_s):
    """Seconds after ``onset_s`` until |error| stays within DISTURBANCE_BAND_M up to ``until_s``
    (the next reference step, or the end); None if it never does."""
    window = (t >= onset_s) & (t < until_s)
    outside = np.flatnonzero(window & (np.abs(error) > DISTURBANCE_BAND_M))
    if outside.size == 0:
        return 0.0
    if outside[-1] == np.flatnonzero(window)[-1]:
        return None
    return float(t[outside[-1] + 1] - onset_s)
