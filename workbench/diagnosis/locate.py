"""Where a residual lives: in time, position, velocity, frequency and against the other axis; what stays unexplained;
two recordings compared."""
from __future__ import annotations

import math

import numpy as np
from scipy import signal as sp_signal, stats

from workbench.diagnosis.data import _find_channel
from workbench.diagnosis.regression import _effective_samples, _fit, _hac_covariance, _rms
from workbench.diagnosis.terms import _binned, _change_point, _drift_columns, _spatial_period


#: a narrow spectral peak of the final residual is reported from this frequency up (slower: the motion's own period)
MINIMUM_PEAK_HZ = 2.0
#: a --sim whose loop follows its reference this many times worse (RMS error after :data:`START_UP_S`) than the
#: recording's is no simulation of the recording's run: its loop burst or hunts at the force limit
SIM_TRACKING_FACTOR = 3.0
#: the loops' start-up, s: a circle's reference starts at its radius, away from the table at rest
START_UP_S = 0.5


def _drift(t: np.ndarray, v: np.ndarray, residual: np.ndarray, floor: float, threshold: float) -> tuple | None:
    """``(coefficients (3,), contribution (N,) N, columns (N, 3))`` of the drift of ``residual`` over ``t`` (rows
    in time order) when it stands out of its HAC interval (99 %) and moves at least ``threshold`` N RMS, else None."""
    columns = _drift_columns(t, v, floor)
    design = np.column_stack([np.ones_like(t), columns])
    c, r = _fit(design, residual)
    cov = _hac_covariance(design, r)[1:, 1:]
    try:
        wald = float(c[1:] @ np.linalg.solve(cov, c[1:]))
    except np.linalg.LinAlgError:
        return None
    contribution = columns @ c[1:]
    if _rms(contribution) >= threshold and wald > stats.chi2.ppf(0.99, 3):
        return c[1:], contribution, columns
    return None


def _unexplained(rows, residual, mask, threshold, force_rms, rate, recording, reference_rms=None) -> list:
    """What the final ``residual`` (N,) of the model's parameter fit still holds on the rows of ``mask``, by
    frequency, position, velocity and time, in N. Time is looked at on the rows of ``recording`` (the
    recording's own, in time order; a --validate recording has its own clock): a drift, and a step."""
    r = residual[mask]
    t, x, v = rows.t[mask], rows.x[mask], rows.v[mask]
    own = recording[mask]
    out = []
    n_eff = _effective_samples(r)
    # frequency: the strongest narrow peak of the residual spectrum
    if r.size > 64:
        f, pxx = sp_signal.welch(r - r.mean(), fs=rate, nperseg=min(512, r.size // 4))
        df = f[1] - f[0]
        low = max(1, int(np.searchsorted(f, MINIMUM_PEAK_HZ)))
        peak = int(np.argmax(pxx[low:])) + low
        band = (f > 0.8 * f[peak] - df) & (f < 1.2 * f[peak] + df)
        band_rms = math.sqrt(float(np.sum(pxx[band]) * df))
        if band_rms >= threshold and pxx[peak] > 10 * np.median(pxx[1:]):
            out.append({"where": f"frequency: {f[peak]:.3g} Hz", "frequency_hz": float(f[peak]), "rms_N": band_rms,
                        "explanation": "a narrow peak of the residual spectrum: a resonance (flexible load, lightly "
                                       "damped mode) or an oscillation no catalogue term explains"})
    # time: drift of an offset, of the friction level or of the viscous friction
    t_own, v_own = t[own], v[own]
    drift = _drift(t_own, v_own, r[own], rows.velocity_floor, threshold)
    if drift is not None:
        c, contribution, columns = drift
        kind = ["an offset", "the friction level", "the viscous friction"][int(np.argmax(np.abs(c) * columns.std(axis=0)))]
        out.append({"where": f"time: {t_own[0]:.3f}–{t_own[-1]:.3f} s, slow drift", "rms_N": _rms(contribution),
                    "explanation": f"the residual changes steadily over the run, mostly with {kind}: "
                                   "friction or a load that drifts (not a catalogue effect)"})
        r = r.copy()
        r[own] -= contribution
    # time: a step that no accepted step disturbance explains (one that failed the selection's tests)
    step = _change_point(t_own, v_own, residual[mask][own], rows.velocity_floor)
    if step is not None:
        after = float(np.mean(t_own >= step[0]))
        size = abs(step[1]) * math.sqrt(after * (1 - after))
        if size >= threshold:
            out.append({"where": f"time: a step at {step[0]:.3f} s", "t_s": step[0], "command_step_N": step[1],
                        "rms_N": size,
                        "explanation": "the residual's level changes at one instant, and no step disturbance in the "
                                       "model explains it (a step that failed the selection's tests: too small "
                                       "against the noise, or too near an end of the recording to be validated)"})
    # position and velocity: binned means that stand out of their noise
    for name, values, unit, scale in (("position", x, "mm", 1e3), ("velocity", v, "m/s", 1.0)):
        edges, means, counts, index = _binned(values, r - r.mean(), 30)
        if edges.size < 3:
            continue
        weights = counts / counts.sum()
        structure = math.sqrt(float(np.sum(weights * means**2)))
        noise = _rms(r) / math.sqrt(max(n_eff / (edges.size - 1), 1.0))
        if structure >= max(threshold, 3 * noise):
            worst = int(np.argmax(np.abs(means)))
            out.append({"where": f"{name}: {edges[worst] * scale:.4g}–{edges[worst + 1] * scale:.4g} {unit} "
                                 f"(largest of {edges.size - 1} bins, {means[worst]:+.3g} N)",
                        "rms_N": structure,
                        "explanation": f"the residual depends on {name} in a way no catalogue term fits"})
    remaining = _rms(r)
    # broadband: large against the force and, with --sim, clearly larger than the simulation's own residual
    if not out and remaining >= 0.1 * force_rms and (reference_rms is None or remaining > 1.25 * reference_rms):
        out.append({"where": "broadband: not localised in frequency, position, velocity or time", "rms_N": remaining,
                    "explanation": "residual force the model does not explain (noise, unmodelled dynamics)"})
    return out


def _locate(rows, residual, mask, info, force_rms, data, accepted, recording) -> dict:
    """Where the nominal model's residual lives: the strongest signatures, with numbers (in time on the rows of
    ``recording``, the recording's own: a --validate recording has its own clock)."""
    r, x, v, F = residual[mask], rows.x[mask], rows.v[mask], rows.force[mask]
    out = {"residual_rms_N": _rms(r), "force_rms_N": force_rms}
    r_own, t_own = residual[recording], rows.t[recording]
    window = max(1.0, (t_own[-1] - t_own[0]) / 20)
    starts = np.arange(t_own[0], t_own[-1], window)
    rms = [(_rms(r_own[(t_own >= s) & (t_own < s + window)]), s) for s in starts]
    rms.sort(reverse=True)
    out["time"] = [{"from_s": float(s), "to_s": float(s + window), "rms_N": float(value)} for value, s in rms[:3]]
    reversal = np.abs(v) < 0.05 * np.percentile(np.abs(v), 95)
    fast = np.abs(v) > 0.5 * np.percentile(np.abs(v), 95)
    out["velocity"] = {"near_reversal_mean_abs_N": float(np.mean(np.abs(r[reversal]))) if reversal.any() else None,
                       "moving_positive_mean_N": float(np.mean(r[v > 0])) if np.any(v > 0) else None,
                       "moving_negative_mean_N": float(np.mean(r[v < 0])) if np.any(v < 0) else None,
                       "fast_rms_N": _rms(r[fast]),
                       "correlation_with_sign_v": _correlation(r, np.sign(v))}
    out["force"] = {"correlation_with_F": _correlation(r, F), "correlation_with_abs_F": _correlation(r, np.abs(F))}
    periods = [term.shape["period_m"] for term in accepted if term.id == "force_ripple"]
    pitch = info.get("pole_pitch_m") if info else None
    folds = []
    for period in ([pitch] if pitch else []) + periods:
        phase = np.mod(x, period) / period
        edges, means, counts, _ = _binned(phase, r - r.mean(), 24)
        folds.append({"period_m": float(period), "peak_to_peak_N": float(np.ptp(means))})
    found = _spatial_period(rows, residual, mask, [])
    out["position"] = {"folded": folds, "spectrum_peak_period_m": found[0] if found else None}
    if data.other is not None and rows.t.size == mask.size:
        other = data.other
        m = min(other.shape[0], r.size)
        out["other_axis"] = {"correlation_with_velocity": _correlation(r[:m], other[:m, 0]),
                             "correlation_with_acceleration": _correlation(r[:m], other[:m, 1])}
    return out


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of ``a`` and ``b``; 0 where either is constant (a residual of exactly zero)."""
    return float(np.corrcoef(a, b)[0, 1]) if np.std(a) > 0 and np.std(b) > 0 else 0.0


def _compare(recording, sim, axis) -> dict:
    """The two recordings of the same experiment side by side: force command and position differences."""
    a, b = _find_channel(recording, axis, "recording"), _find_channel(sim, axis, "--sim")
    t = (a.t_ns - a.t_ns[0]) / 1e9  # each from its first sample: the same experiment on two clocks
    tb = (b.t_ns - b.t_ns[0]) / 1e9
    inside = (t >= tb[0]) & (t <= tb[-1])
    if np.count_nonzero(inside) < 10:
        return {"overlap_s": 0.0}
    fa, xa = np.asarray(a[f"{axis}/force_cmd"], float)[inside], np.asarray(a[f"{axis}/pos"], float)[inside]
    fb = np.interp(t[inside], tb, np.asarray(b[f"{axis}/force_cmd"], float))
    xb = np.interp(t[inside], tb, np.asarray(b[f"{axis}/pos"], float))
    comparison = {"overlap_s": float(t[inside][-1] - t[inside][0]), "force_difference_rms_N": _rms(fa - fb),
                  "force_difference_mean_N": float(np.mean(fa - fb)), "position_difference_rms_m": _rms(xa - xb),
                  "position_difference_max_m": float(np.max(np.abs(xa - xb)))}
    spread = float(np.std(xa))
    if comparison["position_difference_rms_m"] > spread:
        # a --sim whose loop burst, or another experiment: what the simulation shows is no model of this run
        comparison["warning"] = (
            f"the --sim's position departs from the recording's by {comparison['position_difference_rms_m']:.3g} m "
            f"RMS, more than the recording's own spread ({spread:.3g} m): not a simulation of the same run (another "
            "experiment, or a loop that burst), so what it shares with the recording is sized on a different run")
    errors = {name: _tracking_error(channel, axis) for name, channel in (("recording", a), ("sim", b))}
    if None not in errors.values():
        comparison["tracking_error_rms_m"] = errors
        if "warning" not in comparison and errors["sim"] > SIM_TRACKING_FACTOR * errors["recording"] > 0:
            comparison["warning"] = (
                f"the --sim's loop follows its reference {errors['sim'] / errors['recording']:.3g} times worse than the "
                f"recording's ({errors['sim']:.3g} m RMS against {errors['recording']:.3g} m after {START_UP_S:g} s): "
                "not a simulation of the same run (a loop that burst or hunts at its force limit), so what it shares "
                "with the recording is sized on a different run")
    return comparison


def _tracking_error(channel, axis: str) -> float | None:
    """The RMS (m) of the reference minus the position after :data:`START_UP_S`, or None without a reference."""
    if f"{axis}/ref" not in channel.signals:
        return None
    started = channel.t_ns >= channel.t_ns[0] + int(START_UP_S * 1e9)
    error = np.asarray(channel[f"{axis}/ref"], float) - np.asarray(channel[f"{axis}/pos"], float)
    return _rms(error[started]) if np.any(started) else None
