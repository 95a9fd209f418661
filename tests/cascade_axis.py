"""An axis under a cascade loop, written apart from workbench's simulators, for the diagnosis to be tried on a
recording it was not built beside: a P position loop around a PI velocity loop (the velocity a first-order
filtered difference of the measured position), a zero-order-held command at the loop's rate, a first-order
force lag, viscous and Karnopp dry friction (Coulomb, or Stribeck with its static level as the breakaway), and
on the mover a constant load, a spring, a ripple of position and a step in time; an encoder that quantises and
adds white noise. Forces in N, positions in m, times in s.
"""
import math

import numba
import numpy as np
from scipy import signal

from workbench.recording import Channel, Recording


@numba.njit
def _run(reference, rate, substeps, mass, viscous, gain, lag, kp, kv, ti, coulomb, static, stribeck_speed, load,
         spring, rest, ripple, pitch, phase, step, step_time, resolution, noise, seed):
    np.random.seed(seed)
    period = 1.0 / rate
    h = period / substeps
    x, v, force, integral, velocity = reference[0], 0.0, 0.0, 0.0, 0.0
    previous = reference[0]
    smoothing = period / (period + 1.0 / (2 * math.pi * rate / 10))
    breakaway = static if stribeck_speed > 0 else coulomb
    position, command = np.empty(reference.size), np.empty(reference.size)
    for i in range(reference.size):
        measured = x + noise * np.random.randn()
        if resolution > 0:
            measured = np.round(measured / resolution) * resolution
        position[i] = measured
        velocity += smoothing * ((measured - previous) / period - velocity)
        previous = measured
        error = kp * (reference[i] - measured) - velocity
        integral += error * period / ti
        command[i] = kv * (error + integral)
        for _ in range(substeps):
            force += (gain * command[i] - force) * h / lag if lag > 0 else gain * command[i] - force
            drive = force - load - spring * (x - rest) - ripple * math.sin(2 * math.pi * x / pitch + phase) - viscous * v
            if i * period >= step_time:
                drive -= step
            if v == 0.0 and abs(drive) <= breakaway:
                continue  # stuck: the friction holds the drive
            level = coulomb
            if stribeck_speed > 0:
                level += (static - coulomb) * math.exp(-(v / stribeck_speed) ** 2)
            friction = level * (np.sign(v) if v != 0.0 else np.sign(drive))
            moved = v + (drive - friction) * h / mass
            if breakaway > 0 and v != 0.0 and moved * v < 0:
                moved = 0.0  # friction stops the mover at rest
            x += 0.5 * (v + moved) * h
            v = moved
    return position, command


def triangle(amplitude_m, period_s, rate, duration_s, corner_hz=5.0):
    """A triangle of ``amplitude_m`` and ``period_s`` at ``rate`` (Hz), its corners rounded by a 2nd-order
    Butterworth at ``corner_hz``: constant-speed passes and quick reversals."""
    t = np.arange(int(duration_s * rate)) / rate
    wave = amplitude_m * (2 * np.abs(2 * ((t / period_s) % 1) - 1) - 1)
    b, a = signal.butter(2, corner_hz / (rate / 2))
    return signal.filtfilt(b, a, wave)


def moves(targets_m, move_s, dwell_s, rate):
    """Point-to-point moves through ``targets_m`` from 0, each a cosine blend of ``move_s`` followed by a rest of
    ``dwell_s``, at ``rate`` (Hz)."""
    blend = 0.5 - 0.5 * np.cos(np.pi * np.arange(int(move_s * rate)) / int(move_s * rate))
    pieces, start = [], 0.0
    for target in targets_m:
        pieces += [start + (target - start) * blend, np.full(int(dwell_s * rate), target)]
        start = target
    return np.concatenate(pieces)


def multisine(amplitudes_m, frequencies_hz, phases_rad, rate, duration_s):
    """A sum of sines at ``rate`` (Hz): reversals without rests."""
    t = np.arange(int(duration_s * rate)) / rate
    return sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in zip(amplitudes_m, frequencies_hz, phases_rad))


def record(reference, *, rate, mass, viscous, gain=1.0, lag=0.0, bandwidth_hz=10.0, coulomb=0.0, static=0.0,
           stribeck_speed=0.0, load=0.0, spring=0.0, rest=0.0, ripple=0.0, pitch=1.0, phase=0.0, step=0.0,
           step_time=math.inf, resolution=1e-6, noise=0.5e-6, seed=0, axis="x"):
    """A recording of ``axis``/pos and ``axis``/force_cmd (command units: the force over ``gain``) of the axis
    following ``reference`` (one sample per loop period) at ``rate`` (Hz): a Stribeck friction when
    ``stribeck_speed`` > 0 (m/s; ``static`` its level at rest), a spring of ``spring`` N/m about ``rest``, a ripple
    of ``ripple`` N and ``pitch``, a ``step`` from ``step_time``; the encoder's ``resolution`` and ``noise`` (RMS)."""
    omega = 2 * math.pi * bandwidth_hz
    kp, kv, ti = omega, 4 * omega * mass / gain, 4 / omega
    substeps = max(1, int(20_000 // rate))
    position, command = _run(np.asarray(reference, float), rate, substeps, mass, viscous, gain, lag, kp, kv, ti,
                             coulomb, static, stribeck_speed, load, spring, rest, ripple, pitch, phase, step,
                             step_time, resolution, noise, seed)
    t_ns = np.round(np.arange(position.size) / rate * 1e9).astype(np.int64)
    signals = {f"{axis}/pos": position, f"{axis}/force_cmd": command}
    channel = Channel(f"{axis}/position_loop", t_ns, signals, {f"{axis}/pos": "m", f"{axis}/force_cmd": "N"})
    return Recording({channel.name: channel})
