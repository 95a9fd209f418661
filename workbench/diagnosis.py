"""Mismatch diagnosis: where a recording departs from its model, which catalogued physics explains it, and by how much.

The method (docs/diagnosis.md) is inverse dynamics on filtered, decimated data: the force command of
one axis is written as ``F = M·a + B·v + c_lag·jerk + Σ terms`` with every term linear in its
coefficients (nonlinear shape parameters — a ripple period, a Stribeck velocity, a step time — are
searched on a grid or by a spectrum, beside the other terms, and then held, with a profile-likelihood interval; the friction, a
function of the velocity that steps at a reversal, is evaluated at the original rate and filtered as the force is, away from
rests; on one sine, where the noise would make it up, the lag is not fitted; the reported parameters beside a
friction are sized where the static friction does not hold whatever force the loop leaves: away from the rests,
or beside a Stribeck hump with a free level and ramp at each stop). Candidates of the effect catalogue
(:mod:`workbench.effects`) are added by forward selection, and dropped again when a later term makes them
redundant; a term is accepted only when it lowers the held-out error (time blocks of the recording held out
in turn, or another recording), passes an information criterion (BIC's penalty with the effective number of
samples of the correlated residual, on its Newey–West (HAC) Wald statistic), is larger than its HAC 95 %
interval, and moves at least :data:`MINIMUM_FORCE_SHARE` of the RMS force.
Terms the data cannot tell apart (a friction and a load in one-direction motion, a spring and the refitted mass
on one sine) are reported as ambiguous, not named.
What remains is described as unexplained residual (frequency, position, velocity, time) in N.
With a ``--sim`` of the same run, the simulation's own residual is subtracted sample by sample when that
predicts the held-out force better than the fitted nominal lag; a chosen ripple's period is refined by
least squares. Against a ``--sim`` the simulator can rebuild, the reported parameters are corrected by the
shift the method makes on that run simulated again with them (:func:`_checked_by_re_simulation`).

Signs follow the plant, ``M dv/dt = g·F − B v + f_effects``: the force command is
``F = (M a + B v − f_effects)/g``, so a ``load_force`` F_N appears in the command as ``−F_N`` and a
Coulomb friction as ``+Fc·sign(v)``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize
from scipy import signal as sp_signal
from scipy import stats

from workbench.effects import FORCE_EFFECTS, FORCE_SCALED_PARAMETERS, force_along
from workbench.errors import InputError
from workbench.recording import Channel

__all__ = ["Diagnosis", "diagnose", "MINIMUM_FORCE_SHARE", "CANDIDATES", "KinematicData", "prepare"]

#: a term (or an unexplained residual) is reported only when its RMS force is at least this share of the RMS force command
MINIMUM_FORCE_SHARE = 0.02
#: a candidate that, in an accepted term's stead, explains this share of what the term explains cannot be told from it
AMBIGUITY_SHARE = 0.9
#: a candidate whose tested columns the design already explains to this share (of their sum of squares) is not a
#: term: a variance inflation of 100, a tenfold interval (a spring's slope on a sine is the refitted mass)
COLLINEAR_SHARE = 0.99
#: shortest recording, in samples of the decimated data, and in seconds
MINIMUM_ROWS = 200
MINIMUM_DURATION_S = 2.0
#: decimated rate aimed at, Hz (the filter cutoff is the decimated Nyquist frequency, or lower: below)
TARGET_RATE_HZ = 100.0
#: without --sim, the filter cutoff is lowered until the force of the position noise the loop answers, through the
#: nominal model (its acceleration times the mass, ...), is at most this share of the RMS force command: answered
#: with force, that noise is no independent error in the regressors but one correlated with the force, which
#: biases the refitted coefficients and shows as spurious terms (a Coulomb friction out of the viscous one on a
#: triangle)
NOISE_FORCE_SHARE = 0.01
#: the lowest filter cutoff the noise may call for, Hz
MINIMUM_CUTOFF_HZ = 5.0
#: without --sim, on a single-frequency sine (the jerk is −ω² v) the nominal lag (the jerk column) is fitted only
#: where the jerk's part apart from the acceleration and velocity is at least this many times the RMS of the position
#: noise's jerk: below, the lag's coefficient is the loop's answer to that noise, and a lag of 2.2 ms for 0.7 ms
#: took a Stribeck hump's share (vs 1.5×, Fs 26 % low). On the blind cases' sines the ratio is 0.2–2; on other motion
#: the lag is fitted whatever the ratio (multisines and triangles at 250 Hz show 1.4–3.8 and keep their lag better)
LAG_NOISE_RATIO = 4.0
#: samples trimmed at each end (filter transients), in s
EDGE_S = 0.05
#: a hole in the time stamps (samples lost in capture) is filled by linear interpolation; where it fills more
#: than this many samples, the rows within the filter's reach of it are left out (interpolated, a longer stretch
#: is no measurement)
MAXIMUM_FILLED_RUN = 2
MAX_TERMS = 8
#: a row is in motion (a move, not a stop's creep or overshoot) where |v| is beyond this many velocity floors
MOVING_FLOORS = 5
#: the Stribeck velocity is searched up to this share of the median speed of motion
STRIBECK_SPEED_SHARE = 0.25
#: a Stribeck velocity is searched only where the hump, seen as the force is, keeps this share of its RMS away from
#: rests (shorter, the filter leaves a rounded trace whose size is no measure of the hump's)
HUMP_SEEN_SHARE = 0.5
#: a Stribeck hump fitted apart on the rows slowing towards rest and on those speeding up from it: both above zero,
#: the smaller at least this share of the larger (the filter's rounding and the stick at a reversal part them by
#: tens of percent; a Coulomb friction's breakaway after a stick leaves a hump on the second half only)
HALVES_AGREE = 0.5
#: a narrow spectral peak of the final residual is reported from this frequency up (slower: the motion's own period)
MINIMUM_PEAK_HZ = 2.0
MAX_RIPPLES = 4
#: a ripple is sought with at least this many periods in the travel (fewer cannot be told from a smooth
#: function of position: a spring, a load, the refitted mass on a sine)
MINIMUM_RIPPLE_PERIODS = 2.5
#: a ripple's period is refined by least squares within this share of its spectral peak
RIPPLE_SEARCH_SHARE = 0.05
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


# --- data ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _FullRate:
    """A recording's velocity at its original rate and how its rows were made from it: what a function of the
    velocity needs to be seen as the filtered force command sees it (a friction's step at a reversal is a step
    in time, which the force's filter rounds)."""

    #: (samples,) m/s, of the position filtered at the rows' cut-off
    v: np.ndarray
    #: m/s, the half-width of the sign's linear zone: twice the RMS velocity noise (a sign of the velocity
    #: below it is the noise's; 0.5 % of the 99th-percentile speed, as at the rows, made a hand-made Coulomb
    #: friction's sign(v) a hump)
    floor: float
    b: np.ndarray
    a: np.ndarray
    decimation: int
    #: (decimated samples,) the decimated samples kept as rows
    keep: np.ndarray

    def as_the_force(self, values: np.ndarray) -> np.ndarray:
        """(rows,) ``values`` (one per original sample) filtered, decimated and cut as the force command is."""
        out = sp_signal.filtfilt(self.b, self.a, values)
        if self.decimation > 1:
            out = sp_signal.decimate(out, self.decimation, ftype="fir", zero_phase=True)
        return out[: self.keep.size][self.keep]


@dataclass(frozen=True)
class KinematicData:
    """One axis, filtered and decimated: rows at ``rate_hz``.

    ``t`` (N,) s since the recording's first sample (``start_s`` on its own clock), as the simulator counts
    time; ``x`` m, ``v`` m/s, ``a`` m/s², ``jerk`` m/s³ from a zero-phase 4th-order Butterworth
    of the position at ``cutoff_hz`` and central differences; ``force`` the force command (same filter);
    ``other`` (N, 2) the other axis's velocity and acceleration, or None; ``period_s`` the original
    sample period; ``noise_psd`` the one-sided spectral density (m²/Hz, white) of the position noise that the
    force command answers (:func:`_position_noise_psd`).
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray
    force: np.ndarray
    other: np.ndarray | None
    rate_hz: float
    cutoff_hz: float
    period_s: float
    decimation: int
    start_s: float
    noise_psd: float
    #: samples lost in capture and filled in by interpolation; rows left out near the longer holes
    filled_samples: int = 0
    rows_left_out: int = 0
    #: the channel the signals were read from (two joined: ``position channel+force channel``)
    channel: str = ""
    full_rate: _FullRate | None = field(default=None, repr=False, compare=False)


def _find_channel(recording, axis: str, what: str):
    """The channel with ``axis``/pos and ``axis``/force_cmd. Where they are on two channels (two topics, each on
    its own stamps), the position's channel over the span both cover, with the force command linearly
    interpolated onto its stamps (named ``position channel+force channel``)."""
    pos, force = f"{axis}/pos", f"{axis}/force_cmd"
    for channel in recording.channels.values():
        if pos in channel.signals and force in channel.signals:
            return channel
    with_pos = [c for c in recording.channels.values() if pos in c.signals and c.t_ns.size > 1]
    with_force = [c for c in recording.channels.values() if force in c.signals and c.t_ns.size > 1]
    if with_pos and with_force:
        position, command = with_pos[0], with_force[0]
        inside = (position.t_ns >= command.t_ns[0]) & (position.t_ns <= command.t_ns[-1])
        if np.count_nonzero(inside) < 20:
            raise InputError(f"{what}: {pos} (channel {position.name}) and {force} (channel {command.name}) share "
                             f"{np.count_nonzero(inside)} instants; the diagnosis needs them over the same run")
        signals = {key: np.asarray(values)[inside] for key, values in position.signals.items()}
        signals[force] = np.interp(position.t_ns[inside], command.t_ns, np.asarray(command[force], dtype=float))
        return Channel(f"{position.name}+{command.name}", position.t_ns[inside], signals,
                       {**{key: position.units[key] for key in position.signals}, force: command.units[force]})
    present = sorted({k for c in recording.channels.values() for k in c.signals if k.startswith(f"{axis}/")})
    missing = [k for k in (pos, force) if k not in present] or ["samples (a channel of one sample)"]
    raise InputError(f"{what}: the diagnosis needs {pos} and {force} at a known rate; missing "
                     f"{', '.join(missing)} (signals of axis {axis}: {', '.join(present) or 'none'})")


@dataclass(frozen=True)
class _AxisSamples:
    """One axis of a recording as read, checked and put on a uniform grid, before any filter: what
    :func:`prepare` filters at a cut-off (read once, filtered again when the cut-off is lowered)."""

    what: str
    channel: str
    #: (samples,) ns, on the grid of the median period
    t_ns: np.ndarray
    #: (samples,) m and command units; ``others`` the other axis's position (m), or none
    position: np.ndarray
    force: np.ndarray
    others: list
    #: (samples,) the grid samples filled in by interpolation (holes in the stamps)
    filled: np.ndarray
    period: float
    decimation: int
    #: one-sided densities (m²/Hz) of the position noise, all of it and the part the force answers
    noise_psd: float
    answered_psd: float


def prepare(recording, axis: str = "x", *, what: str = "recording", cutoff_hz: float | None = None) -> KinematicData:
    """Filter, differentiate and decimate ``axis`` of ``recording``, at the decimated Nyquist frequency or the
    lower ``cutoff_hz`` (Hz); InputError says what the data lacks."""
    return _filtered(_read_axis(recording, axis, what), cutoff_hz)


def _read_axis(recording, axis: str, what: str) -> _AxisSamples:
    """``axis`` of ``recording`` checked (InputError says what the data lacks) and on a uniform grid."""
    channel = _find_channel(recording, axis, what)
    t_ns = np.asarray(channel.t_ns)
    if t_ns.size < 20:
        raise InputError(f"{what}: {t_ns.size} samples is too short; the diagnosis needs at least "
                         f"{MINIMUM_DURATION_S:g} s and {MINIMUM_ROWS} rows at about {TARGET_RATE_HZ:g} Hz")
    steps = np.diff(t_ns)
    if np.any(steps <= 0):
        raise InputError(f"{what}: the time stamps of {channel.name} do not increase; a known rate is needed")
    period = float(np.median(steps)) / 1e9
    position = np.asarray(channel[f"{axis}/pos"], dtype=float)
    force = np.asarray(channel[f"{axis}/force_cmd"], dtype=float)
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(force))):
        raise InputError(f"{what}: {axis}/pos or {axis}/force_cmd holds NaN or inf")
    duration = (t_ns[-1] - t_ns[0]) / 1e9
    rate = 1.0 / period
    decimation = max(1, int(rate // TARGET_RATE_HZ))
    rows = t_ns.size // decimation
    if duration < MINIMUM_DURATION_S or rows < MINIMUM_ROWS:
        holes = " with holes in its time stamps" if _has_holes(t_ns, period) else ""
        raise InputError(f"{what}: {duration:.3g} s ({t_ns.size} samples{holes}) is too short; the diagnosis needs at "
                         f"least {MINIMUM_DURATION_S:g} s and {MINIMUM_ROWS} rows at about {TARGET_RATE_HZ:g} Hz")
    if np.ptp(position) <= 0 or np.ptp(force) <= 0:
        lacking = "the position is constant" if np.ptp(position) <= 0 else "the force command is constant"
        raise InputError(f"{what}: {lacking}; nothing to learn from (the axis must move under a varying force)")
    steps_x = np.abs(np.diff(position))
    resolution = float(np.min(steps_x[steps_x > 0])) if np.any(steps_x > 0) else 0.0
    if np.ptp(position) < 50 * max(resolution, 1e-12) or np.count_nonzero(steps_x) < 0.02 * steps_x.size:
        raise InputError(f"{what}: {axis}/pos barely moves ({np.ptp(position):.3g} m over {duration:.3g} s); "
                         "nothing to learn from (the axis must move)")
    others = []
    other_axis = {"x": "y", "y": "x"}.get(axis)
    if other_axis is not None:
        key = f"{other_axis}/pos"
        if key in channel.signals:
            others.append(np.asarray(channel[key], dtype=float))
        else:
            for c in recording.channels.values():
                if key in c.signals and np.array_equal(c.t_ns, t_ns):
                    others.append(np.asarray(c[key], dtype=float))
                    break
    t_ns, (position, force, *others), filled = _on_uniform_grid(t_ns, [position, force] + others, period)
    noise_psd, answered_psd = _position_noise_psd(position, force, rate)
    return _AxisSamples(what, channel.name, t_ns, position, force, others, filled, period, decimation, noise_psd,
                        answered_psd)


def _filtered(samples: _AxisSamples, cutoff_hz: float | None) -> KinematicData:
    """``samples`` filtered at the decimated Nyquist frequency or the lower ``cutoff_hz`` (Hz), differentiated
    and decimated."""
    what, t_ns, period, decimation, others = samples.what, samples.t_ns, samples.period, samples.decimation, samples.others
    rate = 1.0 / period
    cutoff = rate / (2 * decimation) if decimation > 1 else 0.2 * rate
    if cutoff_hz is not None:
        cutoff = min(cutoff, cutoff_hz)
    b, a = sp_signal.butter(4, min(cutoff / (rate / 2), 0.99))
    filtered = sp_signal.filtfilt(b, a, np.vstack([samples.position, samples.force] + others), axis=1)
    xf = filtered[0]
    v = np.gradient(xf, period)
    acc = np.gradient(v, period)
    jerk = np.gradient(acc, period)
    columns = [xf, v, acc, jerk, filtered[1]]
    if others:
        ov = np.gradient(filtered[2], period)
        columns += [ov, np.gradient(ov, period)]
    full = np.vstack(columns + [(t_ns - t_ns[0]) / 1e9])
    if decimation > 1:
        decimated = sp_signal.decimate(full[:-1], decimation, ftype="fir", zero_phase=True, axis=1)
        time = full[-1][::decimation][: decimated.shape[1]]
    else:
        decimated, time = full[:-1], full[-1]
    edge = max(1, int(round(EDGE_S * rate / decimation)))
    keep = np.zeros(decimated.shape[1], bool)
    keep[edge:decimated.shape[1] - edge] = True
    near = _near_long_holes(time, samples.filled, period, reach_s=2.0 / cutoff + decimation * period)
    keep &= ~near
    d = decimated[:, keep]
    filled = int(np.count_nonzero(samples.filled))
    if d.shape[1] < MINIMUM_ROWS:
        raise InputError(f"{what}: {d.shape[1]} rows are left once the holes in its time stamps are left out; the "
                         f"diagnosis needs at least {MINIMUM_ROWS} (lost samples: {filled})")
    if np.sqrt(np.mean(d[1] ** 2)) <= 0:
        raise InputError(f"{what}: the axis does not move; nothing to learn from")
    full_rate = _FullRate(v, 2 * _velocity_noise(samples.noise_psd, cutoff, rate), b, a, decimation, keep)
    return KinematicData(full_rate=full_rate, t=time[keep], x=d[0], v=d[1], a=d[2], jerk=d[3], force=d[4],
                         other=d[5:7].T.copy() if others else None, rate_hz=rate / decimation, cutoff_hz=cutoff,
                         period_s=period, decimation=decimation, start_s=t_ns[0] / 1e9,
                         noise_psd=samples.answered_psd, filled_samples=filled,
                         rows_left_out=int(np.count_nonzero(near)), channel=samples.channel)


def _has_holes(t_ns: np.ndarray, period: float) -> bool:
    """Whether the stamps (ns) step beyond 1.5 ``period`` s anywhere: samples lost in capture."""
    return bool(np.any(np.diff(t_ns) > 1.5 * period * 1e9))


def _on_uniform_grid(t_ns: np.ndarray, series: list, period: float) -> tuple:
    """``(grid t_ns, series on it, filled (N,) bool)``: where the stamps leave a hole (a step beyond 1.5
    ``period`` s: samples lost in capture), the series (each like ``t_ns``) linearly interpolated onto the grid of
    ``period`` from the first stamp; ``filled`` marks the grid samples farther than half a period from any stamp.
    Without a hole, the stamps and series as they are (a jitter of the stamps is not resampled)."""
    step = period * 1e9
    if not _has_holes(t_ns, period):
        return t_ns, series, np.zeros(t_ns.size, bool)
    grid = t_ns[0] + np.round(np.arange(int(round((t_ns[-1] - t_ns[0]) / step)) + 1) * step).astype(np.int64)
    after = np.clip(np.searchsorted(t_ns, grid), 1, t_ns.size - 1)
    nearest = np.minimum(np.abs(grid - t_ns[after - 1]), np.abs(t_ns[after] - grid))
    return grid, [np.interp(grid, t_ns, values) for values in series], nearest > 0.5 * step


def _near_long_holes(time: np.ndarray, filled: np.ndarray, period: float, reach_s: float) -> np.ndarray:
    """(rows,) the rows at ``time`` (s since the first grid sample) within ``reach_s`` of a run of more than
    :data:`MAXIMUM_FILLED_RUN` ``filled`` grid samples (of ``period`` s)."""
    near = np.zeros(time.size, bool)
    if not np.any(filled):
        return near
    edges = np.diff(np.r_[0, filled.astype(int), 0])
    for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if stop - start > MAXIMUM_FILLED_RUN:
            near |= (time > start * period - reach_s) & (time < (stop - 1) * period + reach_s)
    return near


def _position_noise_psd(position: np.ndarray, force: np.ndarray, rate: float) -> tuple:
    """``(whole, answered)`` one-sided spectral densities (m²/Hz) of the position's white noise (sensor noise,
    quantisation), all of it and the part the force command answers: over the upper band (a quarter of the rate
    to 0.45 of it), where the motion adds little, the median Welch density of the position's differences, undone
    by the difference's gain |2 sin(π f / rate)|²; answered, times the median coherence of position and force
    there (about 1 where a loop computes the command from the measured position, about 0 where the command does
    not see the sensor's noise), less the coherence that K averaged segments show between independent signals
    (1/K)."""
    steps, pushes = np.diff(position), np.diff(force)
    segment = min(1024, steps.size)
    f, pxx = sp_signal.welch(steps, fs=rate, nperseg=segment)
    _, coherence = sp_signal.coherence(steps, pushes, fs=rate, nperseg=segment)
    band = (f >= 0.25 * rate) & (f <= 0.45 * rate)
    if not np.any(band):
        return 0.0, 0.0
    segments = (steps.size - segment) // (segment // 2) + 1  # Welch's, half overlapping
    answered = max(0.0, (segments * float(np.median(coherence[band])) - 1) / max(segments - 1, 1))
    whole = float(np.median(pxx[band] / (2 * np.sin(np.pi * f[band] / rate)) ** 2))
    return whole, whole * answered


def _filtered_noise_power(psd: float, gain, cutoff_hz: float, rate: float) -> float:
    """The power of white position noise of one-sided density ``psd`` (m²/Hz) through ``gain`` (ω rad/s -> the
    power gain of what is made of the position) and the zero-phase Butterworth at ``cutoff_hz`` (power gain
    1 / (1 + (f/fc)^8)^2), up to half the ``rate`` (Hz)."""
    f = np.linspace(0.0, 0.5 * rate, 4000)
    return float(np.trapezoid(psd * gain(2 * np.pi * f) / (1 + (f / cutoff_hz) ** 8) ** 2, f))


def _velocity_noise(psd: float, cutoff_hz: float, rate: float) -> float:
    """RMS (m/s) of white position noise of density ``psd`` (m²/Hz) in the velocity of the filtered position."""
    return math.sqrt(_filtered_noise_power(psd, np.square, cutoff_hz, rate))


def _mass_viscous_lag(data: KinematicData) -> np.ndarray:
    """(3,) the force command's least-squares mass (kg), viscous friction (N·s/m) and lag coefficient (N·s³/m) on
    ``data``, in the units of the command."""
    coefficients, _ = _fit(np.column_stack([data.a, data.v, data.jerk]), data.force)
    return coefficients


def _noise_cutoff(data: KinematicData) -> float:
    """The filter cutoff (Hz, at most ``data``'s, at least :data:`MINIMUM_CUTOFF_HZ`) at which the position
    noise the force answers, through the mass–viscous–lag model fitted on ``data``, is
    :data:`NOISE_FORCE_SHARE` of the RMS force command: white noise of density ``data.noise_psd`` through the
    model, the differences and the zero-phase Butterworth (power gain 1 / (1 + (f/fc)^8)^2)."""
    mass, viscous, lag = _mass_viscous_lag(data)
    allowed = (NOISE_FORCE_SHARE * _rms(data.force)) ** 2

    def gain(omega):
        return (mass * omega**2) ** 2 + (viscous * omega - lag * omega**3) ** 2

    def noise_force(cutoff):  # its power, N²
        return _filtered_noise_power(data.noise_psd, gain, cutoff, 1.0 / data.period_s)
    if data.cutoff_hz <= MINIMUM_CUTOFF_HZ or noise_force(data.cutoff_hz) <= allowed:
        return data.cutoff_hz
    if noise_force(MINIMUM_CUTOFF_HZ) >= allowed:
        return MINIMUM_CUTOFF_HZ
    return float(optimize.brentq(lambda c: math.log(noise_force(c) / allowed), MINIMUM_CUTOFF_HZ, data.cutoff_hz))


# --- statistics ---------------------------------------------------------------------------------------------


def _lags(n: int) -> int:
    """Newey–West bandwidth: the usual 4(n/100)^(2/9), at least n^(1/3) (closed-loop residuals are long-correlated)."""
    return int(max(4 * (n / 100) ** (2 / 9), n ** (1 / 3)))


def _fit(X: np.ndarray, y: np.ndarray):
    coefficients, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coefficients, y - X @ coefficients


def _hac_covariance(X: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """Newey–West (Bartlett) covariance of the least-squares coefficients."""
    n = X.shape[0]
    L = _lags(n)
    u = X * residual[:, None]
    S = u.T @ u
    for lag in range(1, L + 1):
        G = u[lag:].T @ u[:-lag]
        S += (1 - lag / (L + 1)) * (G + G.T)
    bread = np.linalg.pinv(X.T @ X)
    return bread @ S @ bread


def _effective_samples(residual: np.ndarray) -> float:
    """n divided by the integrated autocorrelation time (Bartlett weights, Newey–West bandwidth)."""
    n = residual.size
    r = residual - residual.mean()
    variance = float(r @ r) / n
    if variance <= 0:
        return float(n)
    L = _lags(n)
    tau = 1.0 + 2 * sum((1 - k / (L + 1)) * float(r[k:] @ r[:-k]) / (n * variance) for k in range(1, L + 1))
    return float(n / max(tau, 1.0))


def _delta(function, coefficients: np.ndarray, covariance: np.ndarray) -> tuple:
    """Values and standard errors of ``function(coefficients)`` (a dict of floats) by the delta method."""
    values = function(coefficients)
    names = list(values)
    jacobian = np.zeros((len(names), coefficients.size))
    for j in range(coefficients.size):
        h = 1e-6 * max(1.0, abs(coefficients[j]))
        shifted = coefficients.copy()
        shifted[j] += h
        moved = function(shifted)
        jacobian[:, j] = [(moved[name] - values[name]) / h for name in names]
    variances = np.einsum("ij,jk,ik->i", jacobian, covariance, jacobian)
    return values, {name: math.sqrt(max(v, 0.0)) for name, v in zip(names, variances)}


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else 0.0


def _fit_percent(force: np.ndarray, predicted: np.ndarray) -> float:
    spread = np.linalg.norm(force - force.mean())
    return float(100 * (1 - np.linalg.norm(force - predicted) / spread)) if spread > 0 else float("nan")


def _relative_error(force: np.ndarray, predicted: np.ndarray) -> float:
    norm = np.linalg.norm(force)
    return float(np.linalg.norm(force - predicted) / norm) if norm > 0 else float("nan")


# --- candidate terms ----------------------------------------------------------------------------------------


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
                 held_move_direction=held_move, stop_label=stop_label)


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
    stops = (label[:, None] == np.unique(label[label > 0])[None, :]) * on[:, None]
    centre = (rows.t @ stops) / np.maximum(stops.sum(axis=0), 1.0)
    return np.column_stack([stops, stops * (rows.t[:, None] - centre[None, :])])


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
    chunk = 100
    power = np.empty(periods.size)
    speeds = np.abs(rows.v[moving])
    cutoff = rows.cutoff_hz
    for start in range(0, periods.size, chunk):
        block = periods[start:start + chunk, None]
        visible = speeds[None, :] < 0.4 * cutoff * block  # the ripple's time frequency passes the filter
        phase = np.exp(-2j * np.pi * x[None, :] / block) * visible
        power[start:start + chunk] = np.abs(phase @ r) ** 2 / np.maximum(visible.sum(axis=1), 1)
    for period in exclude:  # an accepted ripple, to the spectrum's resolution (period / travel)
        power[np.abs(np.log(periods / period)) < max(0.03, period / span)] = 0.0
    best = int(np.argmax(power))
    if power[best] <= 0 or best in (0, periods.size - 1):
        return None  # none, or pinned at an end of the search: no peak inside it
    # refine on a fine grid around the peak
    fine = np.linspace(periods[max(best - 2, 0)], periods[min(best + 2, periods.size - 1)], 60)
    visible = speeds[None, :] < 0.4 * cutoff * fine[:, None]
    fine_power = np.abs((np.exp(-2j * np.pi * x[None, :] / fine[:, None]) * visible) @ r) ** 2 / np.maximum(visible.sum(axis=1), 1)
    return float(fine[int(np.argmax(fine_power))]), float(np.median(power))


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
        terms.append(Term("command_delay", (rows.jerk * on)[:, None],
                          lambda c, context: {"delay_s": c[0] / context["mass"]},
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
    search within ±RIPPLE_SEARCH_SHARE of the spectral peak, or within the spectrum's resolution, period /
    travel, when that is wider; then around the best point), not to within that resolution of the periods
    ``avoid`` (the other ripples): an error of the period leaves side bands in the residual that would
    otherwise be taken for further ripples. ``pinned`` when the least error lies at the edge of another
    ripple's band, within the first grid's step: the ripple is that one's side band, not a ripple of its own."""
    period = term.shape["period_m"]
    x, v, X, y = rows.x[train], rows.v[train], design[train], target[train]
    weight = on[train][:, None]
    travel = max(float(np.ptp(x)), period)
    half = max(RIPPLE_SEARCH_SHARE, period / travel)

    def band(q):
        return max(0.03, 0.5 * q / travel)

    def error(p):
        if any(abs(math.log(p / q)) < band(q) for q in avoid):
            return math.inf
        trial = np.column_stack([X, _ripple_columns(x, v, p, rows.cutoff_hz) * weight])
        _, r = _fit(trial, y)
        return float(r @ r)
    step = half / 10
    for _ in range(3):
        grid = period * np.linspace(1 - half, 1 + half, 21)
        errors = [error(p) for p in grid]
        if np.isfinite(min(errors)):
            period = float(grid[int(np.argmin(errors))])
        half /= 10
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


# --- the diagnosis -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Diagnosis:
    """The result of :func:`diagnose`: ``report`` (JSON-compatible), the residuals before and after
    (``residuals``: name -> (t s, residual N) on the held-out rows and the training rows) and the
    augmented model (:meth:`model_toml`)."""

    report: dict
    axis: str
    nominal_axis: dict
    model_effects: tuple
    residuals: dict
    notes: tuple = ()
    generic_rate_hz: float | None = None

    def model_toml(self) -> str:
        """The augmented model file (docs/model-file.md): the nominal mass and viscous friction of the axis
        and every accepted effect (ambiguous terms as chosen, with a comment). A foreign axis (not this
        table) becomes a generic axis in the units of its force command (``command_gain = 1``) at its rate."""
        lines = ["# augmented model written by workbench diagnose (docs/diagnosis.md)"]
        lines += [f"# {note}" for note in self.notes]
        lines.append(f"[axes.{self.axis}]")
        if self.generic_rate_hz is not None:
            lines += ['kind = "generic"', f"mass_kg = {_toml_number(self.nominal_axis['moving_mass_kg'])}",
                      f"viscous_N_s_per_m = {_toml_number(self.nominal_axis['viscous_friction_N_s_per_m'])}",
                      "command_gain = 1.0", f"rate_hz = {_toml_number(self.generic_rate_hz)}"]
        for key, value in ({} if self.generic_rate_hz is not None else self.nominal_axis).items():
            lines.append(f"{key} = {_toml_number(value)}")
        for effect in self.model_effects:
            lines.append("")
            if effect.get("comment"):
                lines.append(f"# {effect['comment']}")
            lines.append("[[effects]]")
            lines.append(f'name = "{effect["id"]}"')
            lines.append(f'axis = "{self.axis}"')
            for key, value in effect["parameters"].items():
                lines.append(f"{key} = {_toml_number(value)}")
        return "\n".join(lines) + "\n"


def _toml_number(value: float) -> str:
    return repr(float(value))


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


def diagnose(recording, *, axis: str = "x", sim=None, train_fraction: float = 0.6, validate=None) -> Diagnosis:
    """Diagnose ``axis`` of ``recording`` against its nominal model (see the module docstring).

    Parameters
    ----------
    recording : the real (or foreign) :class:`~workbench.recording.Recording`, with ``axis/pos`` and
        ``axis/force_cmd`` (on one channel, or on two over the same run: see :func:`_find_channel`).
    sim : a simulation of the same experiment (its metadata gives the nominal model), or None to refit
        mass and viscous friction in the units of the force command.
    train_fraction : leading fraction of ``recording`` that terms are fitted on; the rest is held out.
    validate : another recording of the same axis used as the held-out part instead (then the whole of
        ``recording`` is the training part).

    Raises :class:`InputError` when the data cannot support a diagnosis (too short, no force command,
    constant position) or an argument is out of range.

    Against a ``sim`` the simulator can rebuild (a ``workbench simulate`` recording), the reported parameters are
    checked by re-simulation (:func:`_checked_by_re_simulation`).
    """
    diagnosis = _diagnosis(recording, axis=axis, sim=sim, train_fraction=train_fraction, validate=validate)
    return _checked_by_re_simulation(diagnosis, recording, sim, axis, train_fraction) if sim is not None else diagnosis


def _diagnosis(recording, *, axis: str, sim, train_fraction: float, validate, candidates=None) -> Diagnosis:
    """:func:`diagnose` without the check by re-simulation; ``candidates``, ids, those the selection offers (None:
    the whole catalogue)."""
    if not isinstance(axis, str):
        raise InputError(f"--axis must be a name like x or y, got {axis!r}")
    if not (isinstance(train_fraction, (int, float)) and 0.1 <= train_fraction <= 0.95):
        raise InputError(f"--train-fraction must be in [0.1, 0.95], got {train_fraction!r}")
    samples = _read_axis(recording, axis, "recording")
    real = _filtered(samples, None)
    nyquist_cutoff = real.cutoff_hz
    # refitted, the nominal coefficients take the bias of the noise the loop answers; against --sim they are the
    # simulation's, whose run answers its own noise alike
    cutoff = _noise_cutoff(real) if sim is None else real.cutoff_hz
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
    reference_rms = sim_design = sim_rows = None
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
        known = known + carried * is_real
        target = rows.force - known
        base = np.column_stack([base] + [t.columns * is_real[:, None] for t in shared if t.id == "force_ripple"])
        base_names += [f"shared_{t.id}" for t in shared if t.id == "force_ripple"]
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
    # passing beside the drift is taken only where its terms predict the held-out blocks better without the ramps
    # (beside them, the ramps fitted to what the terms left stood in for a second step)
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
            return _held_out_ssr(np.column_stack([base] + [t.columns for t in terms]), target, selection, folds)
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
    # Against --sim a friction is always sized away from the rests: sized with them, the blind suite's table
    # Coulomb frictions came out 10-14 % low (the stops' levels moved seven of eight away). A term that, so
    # sized, no longer moves the force that matters is no finding
    ids = {t.id for t in accepted}
    away = selection & ~rows.near_rest
    away_from_rests, stop_levels = False, np.zeros((rows.t.size, 0))
    if sim is not None and {"coulomb_friction", "stribeck_friction"} & ids:
        away_from_rests = True
    elif sim is None and "coulomb_friction" in ids:
        chosen = {group["chosen_for_fit"] for group in ambiguous}
        apart = [COLLINEAR_SHARE if term.id in chosen else AMBIGUITY_SHARE for term in accepted]
        terms = np.column_stack([base] + [t.columns for t in accepted] + [ramps])
        if "stribeck_friction" not in ids and _all_apart(terms[away], accepted, base.shape[1], apart):
            away_from_rests = True
        else:
            levels = _stop_levels(rows, is_real.astype(float))
            if _all_apart(np.column_stack([terms, levels])[selection], accepted, base.shape[1], apart):
                stop_levels = levels
    sizing = away if away_from_rests else selection
    if away_from_rests:
        kept = _large_enough(accepted, base, ramps, target, sizing, threshold)
        ambiguous = [group for group in ambiguous
                     if group["chosen_for_fit"] not in {t.id for t in accepted} - {t.id for t in kept}]
        accepted = kept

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
                                                   paired is not None)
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
    unexplained = _unexplained(rows, parameter_residual, real_rows, threshold, force_rms, real.rate_hz,
                               recording_rows > 0, reference_rms)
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


#: parameters (a level, a size; :func:`_size_of`) that a correction by re-simulation may not reverse nor grow by half
_SIZE_PARAMETERS = ("Fc_N", "Fs_N", "vs_m_s", "amplitude_N", "period_m", "F_N", "k_N_per_m", "dM_kg", "delay_s", "gain")
#: the parameters an effect's force scales with
_LEVELS = ("Fc_N", "Fs_N", "amplitude_N", "F_N", "k_N_per_m", "dM_kg", "delay_s", "gain")


def _size_of(key: str, value: float) -> float:
    """A parameter's size: gain − 1 for a gain, else the value."""
    return value - 1.0 if key == "gain" else value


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
    offered = {key[0] for key in found} | {e["id"] for e in diagnosis.model_effects  # and those chosen for the fit
                                           if e.get("comment") not in (None, _SIMULATION_MODEL)}
    offered |= {"coulomb_friction"} if "stribeck_friction" in offered else set()  # a hump completes a Coulomb level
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
                step = {k: values[k] - shown[k] for k in values}
                if "phase_rad" in step:
                    step["phase_rad"] = (step["phase_rad"] + math.pi) % (2 * math.pi) - math.pi
                moved_to = {k: theta[key][k] + step[k] for k in values}
                if all(0.0 <= _size_of(k, moved_to[k]) / _size_of(k, v) < 1.5
                       for k, v in values.items() if k in _SIZE_PARAMETERS):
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
        shift = {k: theta[key][k] - values[k] for k in values}
        entry["ci95"] = {k: [min(low, low + shift[k]), max(high, high + shift[k])]
                         for k, (low, high) in entry["ci95"].items()}
        entry["parameters"] = theta[key]
        entry["re_simulation"] = ({"found": values, "found_again_last": again_at[key]} if key in again_at else
                                  "not found again in the runs simulated with the augmented model without its "
                                  "correction reversing it or growing it by half: as found")
    method["re_simulation_check"] = (
        f"{steps} step(s) of the run simulated with the augmented model and diagnosed against --sim: each parameter "
        "moved by the shift found there (an effect's re_simulation says what was found again)" + (
            "; no longer reported, their size moving less than the minimum force share once checked: "
            + ", ".join(key[0] for key in dropped) if dropped else ""))
    report["effects"] = [entry for key, entry in entries.items() if key not in dropped]
    model = _model_at(diagnosis.model_effects, theta, dropped)
    return dataclasses.replace(diagnosis, report=report, model_effects=tuple(model))


def _model_at(model_effects: tuple, values: dict, dropped=()) -> list:
    """``model_effects`` with the parameters of its own effects (no comment: the reported ones, in order) set to
    ``values`` (``{(id, n): {name: value}}``, :func:`_by_occurrence`'s keys), those of ``dropped`` left out."""
    own = _by_occurrence([e for e in model_effects if "comment" not in e])
    key_of = {id(effect): key for key, effect in own.items()}
    model = []
    for effect in model_effects:
        key = key_of.get(id(effect))
        if key in dropped:
            continue
        if key in values:
            effect = effect | {"parameters": _model_parameters(effect["id"], values[key])}
        model.append(effect)
    return model


def _by_occurrence(effects: list) -> dict:
    """``{(id, n): effect}`` in order, n counting the effects of the same id before it (two ripples, say)."""
    keyed, counts = {}, {}
    for effect in effects:
        counts[effect["id"]] = counts.get(effect["id"], -1) + 1
        keyed[(effect["id"], counts[effect["id"]])] = effect
    return keyed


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


def _nominal_report(info, coefficients, covariance, names, data, paired=False) -> tuple:
    errors = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    if paired:
        report = {"source": "simulation metadata; the simulation's own residual subtracted sample by sample",
                  "moving_mass_kg": info["mass"], "viscous_friction_N_s_per_m": info["viscous"],
                  "force_gain": info["gain"], "lag_s": None,
                  "effects": [{"id": n, "parameters": v} for n, v in info["effects"]], "period_s": data.period_s}
        return report, {"moving_mass_kg": info["mass"], "viscous_friction_N_s_per_m": info["viscous"]}
    lag_index = names.index("lag") if "lag" in names else None
    if info is None:
        mass, viscous = float(coefficients[0]), float(coefficients[1])
        lag = float(coefficients[lag_index] / mass) if lag_index is not None else None
        report = {"source": "refitted (mass and viscous friction in the units of the force command)",
                  "moving_mass_kg": mass, "viscous_friction_N_s_per_m": viscous, "lag_s": lag,
                  "ci95": {"moving_mass_kg": [mass - 1.96 * errors[0], mass + 1.96 * errors[0]],
                           "viscous_friction_N_s_per_m": [viscous - 1.96 * errors[1], viscous + 1.96 * errors[1]]},
                  "period_s": data.period_s}
        return report, {"moving_mass_kg": mass, "viscous_friction_N_s_per_m": viscous}
    lag = float(coefficients[lag_index] / info["mass"])
    report = {"source": "simulation metadata", "moving_mass_kg": info["mass"],
              "viscous_friction_N_s_per_m": info["viscous"], "force_gain": info["gain"], "lag_s": lag,
              "effects": [{"id": n, "parameters": v} for n, v in info["effects"]], "period_s": data.period_s}
    return report, {"moving_mass_kg": info["mass"], "viscous_friction_N_s_per_m": info["viscous"]}


def _model_parameters(name: str, values: dict) -> dict:
    """Parameters as the simulator accepts them (signs folded into the phase, bounds respected)."""
    values = dict(values)
    if name == "force_ripple" and values["amplitude_N"] < 0:
        values["amplitude_N"] = -values["amplitude_N"]
        values["phase_rad"] += math.pi
    if name in ("coulomb_friction", "stribeck_friction"):
        values["Fc_N"] = max(values["Fc_N"], 0.0)
    if name == "stribeck_friction":
        values["Fs_N"] = max(values["Fs_N"], values["Fc_N"])
    if name == "position_spring":
        values["k_N_per_m"] = max(values["k_N_per_m"], 0.0)
    if name == "command_delay":
        values["delay_s"] = max(values["delay_s"], 0.0)
    if name == "step_disturbance":
        values["t_s"] = max(values["t_s"], 0.0)
    if name == "force_gain":
        values["gain"] = max(values["gain"], 1e-6)
    return values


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
    dropped, and not offered again. The tests (see the module docstring): size, BIC (Wald form) and HAC on the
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
    ``ramps``, has an RMS there below ``threshold`` (N): the first such term dropped, again until none is (a term
    another completes is sized with it)."""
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
            if _rms(design[:, sized] @ c[sized]) < threshold:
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
    """Signs the simulator's catalogue can represent (friction opposes motion, Fs ≥ Fc, k ≥ 0, delay ≥ 0, a mass
    that stays positive, a gain > 0)."""
    if term.id in ("mass_change", "force_gain"):  # relative changes of the simulation's mass and force
        return 1.0 + coefficients[0] > 0
    if term.id == "coulomb_friction":
        return coefficients[0] > 0
    if term.id == "stribeck_friction":
        return coefficients[-1] > 0
    if term.id == "position_spring":
        return coefficients[0] > 0
    if term.id == "command_delay":
        return coefficients[0] > 0
    return True


def _shape_interval(term: Term, design: np.ndarray, own: np.ndarray, target: np.ndarray, rows: np.ndarray) -> tuple:
    """``(low, high)``: the 95 % profile interval of ``term``'s shape parameter, the term's columns ``own`` of
    ``design`` made at each value of its grid and the design refitted on ``rows``: the values whose error stays
    within exp(χ²₁(0.95) / n_eff) of the least (the likelihood ratio with the effective sample size of the
    correlated residual), out to the first grid value beyond (or the grid's end)."""
    value = next(iter(term.shape.values()))
    grid = np.unique(np.r_[term.shape_grid, value])
    y = target[rows]
    errors = np.empty(grid.size)
    for i, candidate in enumerate(grid):
        trial = design.copy()
        trial[:, own] = term.reshaped(candidate)
        _, r = _fit(trial[rows], y)
        errors[i] = float(r @ r)
    _, residual = _fit(design[rows], y)
    best = int(np.argmin(errors))
    within = errors <= errors[best] * math.exp(stats.chi2.ppf(0.95, 1) / _effective_samples(residual))
    low, high = best, best
    while low > 0 and within[low - 1]:
        low -= 1
    while high < grid.size - 1 and within[high + 1]:
        high += 1
    return float(grid[max(low - 1, 0)]), float(grid[min(high + 1, grid.size - 1)])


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
    return comparison


def _clean(value):
    """JSON-compatible: numpy scalars to floats, NaN to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
