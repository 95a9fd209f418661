"""One axis of a recording made ready for inverse dynamics: read, put on a uniform grid, filtered, decimated; the
position noise."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, signal as sp_signal

from workbench.diagnosis.regression import _fit, _rms
from workbench.errors import InputError
from workbench.recording import Channel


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
#: samples trimmed at each end (filter transients), in s
EDGE_S = 0.05
#: a hole in the time stamps (samples lost in capture) is filled by linear interpolation; where it fills more
#: than this many samples, the rows within the filter's reach of it are left out (interpolated, a longer stretch
#: is no measurement)
MAXIMUM_FILLED_RUN = 2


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
    skipped = recording.metadata.get("skipped_topics") or []
    unread = (f"; topics not read: {', '.join(skipped)} (messages are read in protobuf or JSON encoding)"
              if skipped else "")
    raise InputError(f"{what}: the diagnosis needs {pos} and {force} at a known rate; missing "
                     f"{', '.join(missing)} (signals of axis {axis}: {', '.join(present) or 'none'}){unread}")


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


def _to_si(channel: Channel, signal: str, si_unit: str, what: str) -> float:
    """The factor that takes ``signal`` from the unit its channel declares to ``si_unit`` (m: a position must be
    a length, undeclared taken as m; N: a force command in mN or kN is converted, one in other units, a drive's
    V or %, is diagnosed in its own units)."""
    from loggers.signal_map import UNIT_FACTORS

    unit = str(channel.units.get(signal, "") or si_unit)
    factors = UNIT_FACTORS[si_unit]
    if unit in factors:
        return factors[unit]
    if si_unit == "N":
        return 1.0
    raise InputError(f"{what}: {signal} is in {unit!r}; the diagnosis needs a length ({', '.join(factors)})")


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
    position = np.asarray(channel[f"{axis}/pos"], dtype=float) * _to_si(channel, f"{axis}/pos", "m", what)
    force = np.asarray(channel[f"{axis}/force_cmd"], dtype=float) * _to_si(channel, f"{axis}/force_cmd", "N", what)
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
            others.append(np.asarray(channel[key], dtype=float) * _to_si(channel, key, "m", what))
        else:
            for c in recording.channels.values():
                if key in c.signals and np.array_equal(c.t_ns, t_ns):
                    others.append(np.asarray(c[key], dtype=float) * _to_si(c, key, "m", what))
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
