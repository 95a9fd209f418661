"""A generic single axis (not this table): mass–damper, command gain, force lag, PID at a chosen rate.

The plant is ``M a = g_eff·F − B(t) v + f_effects + f_flex`` with

- ``F`` the drive force: ``τ dF/dt = k_u·u(t − delay) − F`` (a first-order current/force loop of time
  constant ``force_lag_s``; none when it is 0), ``u`` the controller's command and ``k_u`` the
  command gain (N per command unit);
- ``g_eff`` and a saturation from the catalogue's ``force_gain`` effect, the catalogue's
  ``mass_change`` added to M, ``command_delay`` the delay above (:func:`workbench.effects.plant_modifiers`);
- ``f_effects`` the catalogue's force effects (:func:`workbench.effects.effect_force`, the same code and
  parameter names as the table);
- physics outside the catalogue: a lightly damped flexible mode (a second mass on a spring–damper,
  ``f_flex = −k₂(x − x₂) − c₂(v − v₂)``) and viscous friction that drifts linearly over the run,
  ``B(t) = B (1 + drift · t / duration)``.

The position loop runs at ``rate_hz``: encoder reading (white noise, then quantisation), a filtered
difference for the velocity, a PID ``u = kp e + ki ∫e + kd ê'`` (ê' the error's filtered difference) with conditional integration
and optional feed-forward ``kv v_ref + ka a_ref``. Unset gains are designed from the nominal plant:
``M s³ + (B + k_u kd) s² + k_u kp s + k_u ki = M (s + ω)³``. The plant is integrated with RK4 substeps
of at most 50 µs, the command held over each; the run is deterministic by seed.
:func:`simulate_generic` returns a :class:`~workbench.recording.Recording` with one channel,
``axis/position_loop``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from numba import njit

from workbench.effects import Effect, effect_force, pack_force_effects, plant_modifiers
from workbench.recording import Channel, Recording

__all__ = ["GenericAxis", "GenericExperiment", "GenericSettings", "GENERIC_EXPERIMENTS", "GENERIC_SIGNALS",
           "CONTROLLERS", "simulate_generic", "generic_reference"]

GENERIC_EXPERIMENTS = ("moves", "moves-one-way", "prbs", "sine")
CONTROLLERS = ("pid", "pid+ff")

#: Position-loop signals (channel ``axis/position_loop``): (quantity, unit). ``force_cmd`` is in command
#: units, declared N (a command gain of 1 makes it the force); ``force_true`` is the drive force g_eff·F.
GENERIC_SIGNALS = (
    ("ref", "m"), ("pos", "m"), ("vel", "m/s"), ("vel_ref", "m/s"), ("acc_ref", "m/s^2"),
    ("force_cmd", "N"), ("force_unsat", "N"), ("saturated", "1"),
    ("pos_true", "m"), ("vel_true", "m/s"), ("force_true", "N"), ("disturbance", "N"),
)
_STICK_TIME_S = 1e-4
_MAX_SUBSTEP_S = 50e-6


@dataclass(frozen=True)
class GenericAxis:
    """One foreign axis and its position loop (SI; commands in command units, ``k_u`` N each).

    Gains left as ``None`` are designed from the nominal plant (see the module docstring) for the
    closed-loop bandwidth ``bandwidth_hz`` (``None``: ``min(40 Hz, rate/25, 0.0212/(1.5 T + τ))``, with
    T the period, τ the force lag) and a velocity filter of ``max(T, 1/(2π·5·bandwidth))``. Feed-forward
    gains left as ``None`` are, under ``controller="pid+ff"``, the nominal ``B/k_u`` and ``M/k_u``.
    """

    mass_kg: float = 2.0
    viscous_N_s_per_m: float = 10.0
    command_gain: float = 1.0
    force_lag_s: float = 0.0
    command_limit: float = math.inf
    rate_hz: float = 1000.0
    controller: str = "pid"
    bandwidth_hz: float | None = None
    kp: float | None = None
    ki: float | None = None
    kd: float | None = None
    velocity_feedforward: float | None = None
    acceleration_feedforward: float | None = None
    velocity_filter_s: float | None = None
    encoder_resolution_m: float = 0.5e-6
    position_noise_m: float = 0.2e-6
    flex_mass_kg: float = 0.0
    flex_frequency_hz: float = 40.0
    flex_damping_ratio: float = 0.02
    friction_drift: float = 0.0

    def __post_init__(self) -> None:
        positive = ("mass_kg", "command_gain", "rate_hz", "flex_frequency_hz")
        non_negative = ("viscous_N_s_per_m", "force_lag_s", "encoder_resolution_m", "position_noise_m",
                        "flex_mass_kg", "flex_damping_ratio")
        for name in positive + non_negative + ("friction_drift",):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"generic axis: {name} must be a finite number, got {value!r}")
            if name in positive and value <= 0:
                raise ValueError(f"generic axis: {name} must be > 0, got {value!r}")
            if name in non_negative and value < 0:
                raise ValueError(f"generic axis: {name} must be >= 0, got {value!r}")
        if not isinstance(self.command_limit, (int, float)) or not self.command_limit > 0:
            raise ValueError(f"generic axis: command_limit must be > 0 (inf for none), got {self.command_limit!r}")
        if not 500.0 <= self.rate_hz <= 10_000.0:
            raise ValueError(f"generic axis: rate_hz must be in [500, 10000], got {self.rate_hz!r}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"generic axis: controller must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        if self.friction_drift <= -1.0:
            raise ValueError(f"generic axis: friction_drift must be > -1, got {self.friction_drift!r}")
        for name in ("bandwidth_hz", "kp", "ki", "kd", "velocity_feedforward", "acceleration_feedforward",
                     "velocity_filter_s"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value) or value < 0):
                raise ValueError(f"generic axis: {name} must be a finite number >= 0 or unset, got {value!r}")
        if self.bandwidth_hz is not None and self.bandwidth_hz <= 0:
            raise ValueError(f"generic axis: bandwidth_hz must be > 0, got {self.bandwidth_hz!r}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def resolved(self) -> "GenericAxis":
        """This axis with every unset gain, feed-forward and filter designed (see the class docstring)."""
        design_mass = self.mass_kg + self.flex_mass_kg
        bandwidth = self.bandwidth_hz
        if bandwidth is None:
            # about a third of the crossover the loop's lags allow: 1.5 periods (hold and computation),
            # the force lag and a velocity filter at five times the bandwidth
            bandwidth = min(40.0, self.rate_hz / 25.0, 0.0212 / (1.5 * self.period_s + self.force_lag_s))
        omega = 2 * math.pi * bandwidth
        g = self.command_gain
        kp = 3 * design_mass * omega**2 / g if self.kp is None else self.kp
        ki = design_mass * omega**3 / g if self.ki is None else self.ki
        kd = max(3 * design_mass * omega - self.viscous_N_s_per_m, 0.0) / g if self.kd is None else self.kd
        feedforward = self.controller == "pid+ff"
        kv = (self.viscous_N_s_per_m / g if feedforward else 0.0) if self.velocity_feedforward is None \
            else self.velocity_feedforward
        ka = (design_mass / g if feedforward else 0.0) if self.acceleration_feedforward is None \
            else self.acceleration_feedforward
        velocity_filter = (max(self.period_s, 1.0 / (2 * math.pi * 5 * bandwidth)) if self.velocity_filter_s is None
                           else self.velocity_filter_s)
        return replace(self, bandwidth_hz=bandwidth, kp=kp, ki=ki, kd=kd, velocity_feedforward=kv,
                       acceleration_feedforward=ka, velocity_filter_s=velocity_filter)


@dataclass(frozen=True)
class GenericExperiment:
    """Shape of the generic references (SI).

    ``moves``: jerk-limited back-and-forth moves 0 → distance → 0 … with dwells, the move times
    cycling through ``move_s`` × (1, 2.5, 0.6) so several speeds occur; ``moves-one-way``: the same moves
    always in +x (a staircase); ``prbs``: ``moves`` plus a ±``prbs_amplitude_m`` pseudo-random binary
    sequence held ``prbs_hold_s``, each switch smoothed over half a hold; ``sine``: ``distance/2 (1 − cos 2π f t)``.
    """

    distance_m: float = 20e-3
    move_s: float = 0.4
    dwell_s: float = 0.25
    prbs_amplitude_m: float = 0.1e-3
    prbs_hold_s: float = 20e-3
    sine_frequency_hz: float = 1.0


@dataclass(frozen=True)
class GenericSettings:
    """Everything that defines a run of the generic axis besides the axis itself."""

    experiment: str = "moves"
    duration_s: float = 12.0
    axis: str = "x"
    effects: tuple = ()
    seed: int = 0
    experiment_settings: GenericExperiment = field(default_factory=GenericExperiment)

    def __post_init__(self) -> None:
        if self.experiment not in GENERIC_EXPERIMENTS:
            raise ValueError(f"experiment must be one of {', '.join(GENERIC_EXPERIMENTS)}, got {self.experiment!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration must be a finite number of seconds > 0, got {self.duration_s!r}")
        if self.axis not in ("x", "y"):
            raise ValueError(f"axis must be 'x' or 'y', got {self.axis!r}")
        for effect in self.effects:
            if not isinstance(effect, Effect):
                raise TypeError(f"effects must be Effect values, got {effect!r}")


def _minimum_jerk(fraction: np.ndarray) -> tuple:
    """Position, d/dτ and d²/dτ² of the unit move 10τ³ − 15τ⁴ + 6τ⁵ on τ in [0, 1]."""
    s = np.clip(fraction, 0.0, 1.0)
    inside = (fraction > 0.0) & (fraction < 1.0)
    position = s**3 * (10 - 15 * s + 6 * s**2)
    velocity = np.where(inside, 30 * s**2 * (1 - s) ** 2, 0.0)
    acceleration = np.where(inside, 60 * s * (1 - s) * (1 - 2 * s), 0.0)
    return position, velocity, acceleration


def generic_reference(experiment: str, *, count: int, period_s: float, seed: int = 0,
                      settings: GenericExperiment = GenericExperiment()) -> tuple:
    """``(position m, velocity m/s, acceleration m/s²)`` references, each (count,)."""
    if experiment not in GENERIC_EXPERIMENTS:
        raise ValueError(f"unknown experiment {experiment!r}; known: {', '.join(GENERIC_EXPERIMENTS)}")
    t = np.arange(count) * period_s
    position, velocity, acceleration = np.zeros(count), np.zeros(count), np.zeros(count)
    if experiment == "sine":
        omega = 2 * np.pi * settings.sine_frequency_hz
        half = settings.distance_m / 2
        return half * (1 - np.cos(omega * t)), half * omega * np.sin(omega * t), half * omega**2 * np.cos(omega * t)
    start, level, direction, index = settings.dwell_s, 0.0, 1.0, 0
    factors = (1.0, 2.5, 0.6)
    while start < t[-1]:
        move = settings.move_s * factors[index % len(factors)]
        step = direction * settings.distance_m
        p, v, a = _minimum_jerk((t - start) / move)
        active = t >= start
        position = np.where(active, level + step * p, position)
        velocity = np.where(active, step * v / move, velocity)
        acceleration = np.where(active, step * a / move**2, acceleration)
        level += step
        if experiment != "moves-one-way":
            direction = -direction
        start += move + settings.dwell_s
        index += 1
    if experiment == "prbs":
        hold = max(1, round(settings.prbs_hold_s / period_s))
        generator = np.random.default_rng(seed + 7919)
        levels = generator.integers(0, 2, size=count // hold + 1) * 2.0 - 1.0
        steps = settings.prbs_amplitude_m * np.repeat(levels, hold)[:count]
        # each switch smoothed by two moving averages of half a hold (a trapezoid in velocity)
        width = max(1, hold // 2)
        kernel = np.ones(width) / width
        smooth = np.convolve(np.convolve(np.concatenate((np.full(2 * width, steps[0]), steps)), kernel, "full"),
                             kernel, "full")[2 * width:2 * width + count]
        position = position + smooth
        velocity = velocity + np.gradient(smooth, period_s)
        acceleration = acceleration + np.gradient(np.gradient(smooth, period_s), period_s)
    return position, velocity, acceleration


@njit(cache=True, inline="always")
def _derivative(x, v, force, x2, v2, command, t, mass, viscous, lag, command_gain, gain, saturation,
                flex_mass, flex_k, flex_c, effects):
    """(dx, dv, dF, dx2, dv2, drive force, effect force) of the generic plant."""
    produced = min(max(gain * force, -saturation), saturation)
    flex = 0.0
    if flex_mass > 0.0:
        flex = -flex_k * (x - x2) - flex_c * (v - v2)
    drive = produced - viscous * v + flex
    disturbance = 0.0
    if effects.shape[0] > 0:
        disturbance = effect_force(effects, x, v, t, drive, mass, _STICK_TIME_S)
    if lag > 0.0:
        dforce = (command_gain * command - force) / lag
    else:
        dforce = 0.0
    dv2 = 0.0
    if flex_mass > 0.0:
        dv2 = -flex / flex_mass
    return v, (drive + disturbance) / mass, dforce, v2, dv2, produced, disturbance


@njit(cache=True)
def _generic_kernel(count, period, substeps, plant, control, effects, reference, velocity_reference,
                    acceleration_reference, noise, out):
    """Run ``count`` position-loop periods; ``out`` (len(GENERIC_SIGNALS), count) gets the signals.

    plant: mass, viscous, lag, command_gain, gain, saturation, flex_mass, flex_k, flex_c, delay, drift, duration.
    control: kp, ki, kd, kv, ka, velocity_filter, limit, resolution.
    """
    mass, viscous0, lag, command_gain, gain, saturation = plant[0], plant[1], plant[2], plant[3], plant[4], plant[5]
    flex_mass, flex_k, flex_c, delay, drift, duration = plant[6], plant[7], plant[8], plant[9], plant[10], plant[11]
    kp, ki, kd, kv, ka, velocity_filter, limit, resolution = (control[0], control[1], control[2], control[3],
                                                               control[4], control[5], control[6], control[7])
    h = period / substeps
    x = v = force = x2 = v2 = 0.0
    integral = 0.0
    velocity = 0.0
    reference_velocity = 0.0
    previous = 0.0
    commands = np.zeros(count)
    filter_gain = period / (velocity_filter + period)
    for k in range(count):
        t = k * period
        reading = x + noise[k]
        if resolution > 0.0:
            reading = math.floor(reading / resolution + 0.5) * resolution
        if k > 0:
            velocity += filter_gain * ((reading - previous) / period - velocity)
            # the reference through the same filter, so the D term is the filtered derivative of the error
            reference_velocity += filter_gain * ((reference[k] - reference[k - 1]) / period - reference_velocity)
        previous = reading
        error = reference[k] - reading
        # feed-forward of the reference half a period ahead: the mean force over the held period
        following = k + 1 if k + 1 < count else k
        feedforward = (kv * (velocity_reference[k] + velocity_reference[following])
                       + ka * (acceleration_reference[k] + acceleration_reference[following])) * 0.5
        unclipped = kp * error + ki * integral + kd * (reference_velocity - velocity) + feedforward
        clipped = abs(unclipped) > limit
        if not (clipped and error * unclipped > 0.0):
            integral += error * period
        command = min(max(unclipped, -limit), limit)
        commands[k] = command
        out[0, k] = reference[k]
        out[1, k] = reading
        out[2, k] = velocity
        out[3, k] = velocity_reference[k]
        out[4, k] = acceleration_reference[k]
        out[5, k] = command
        out[6, k] = unclipped
        out[7, k] = 1.0 if clipped else 0.0
        out[8, k] = x
        out[9, k] = v
        produced_sum = 0.0
        disturbance_sum = 0.0
        for sub in range(substeps):
            t_sub = t + sub * h
            # the command in force at t_sub − delay (zero-order hold on the period grid)
            source = int(math.floor((t_sub - delay) / period + 1e-9))
            u = commands[source] if source >= 0 else 0.0
            if lag <= 0.0:
                force = command_gain * u
            viscous = viscous0 * (1.0 + drift * t_sub / duration)
            k1x, k1v, k1f, k1x2, k1v2, f1, d1 = _derivative(x, v, force, x2, v2, u, t_sub, mass, viscous, lag,
                                                            command_gain, gain, saturation, flex_mass, flex_k,
                                                            flex_c, effects)
            th = t_sub + 0.5 * h
            k2x, k2v, k2f, k2x2, k2v2, f2, d2 = _derivative(x + 0.5 * h * k1x, v + 0.5 * h * k1v,
                                                            force + 0.5 * h * k1f, x2 + 0.5 * h * k1x2,
                                                            v2 + 0.5 * h * k1v2, u, th, mass, viscous, lag,
                                                            command_gain, gain, saturation, flex_mass, flex_k,
                                                            flex_c, effects)
            k3x, k3v, k3f, k3x2, k3v2, f3, d3 = _derivative(x + 0.5 * h * k2x, v + 0.5 * h * k2v,
                                                            force + 0.5 * h * k2f, x2 + 0.5 * h * k2x2,
                                                            v2 + 0.5 * h * k2v2, u, th, mass, viscous, lag,
                                                            command_gain, gain, saturation, flex_mass, flex_k,
                                                            flex_c, effects)
            k4x, k4v, k4f, k4x2, k4v2, f4, d4 = _derivative(x + h * k3x, v + h * k3v, force + h * k3f,
                                                            x2 + h * k3x2, v2 + h * k3v2, u, t_sub + h, mass,
                                                            viscous, lag, command_gain, gain, saturation,
                                                            flex_mass, flex_k, flex_c, effects)
            x += h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
            v += h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
            force += h / 6.0 * (k1f + 2 * k2f + 2 * k3f + k4f)
            x2 += h / 6.0 * (k1x2 + 2 * k2x2 + 2 * k3x2 + k4x2)
            v2 += h / 6.0 * (k1v2 + 2 * k2v2 + 2 * k3v2 + k4v2)
            produced_sum += (f1 + 2 * f2 + 2 * f3 + f4) / 6.0
            disturbance_sum += (d1 + 2 * d2 + 2 * d3 + d4) / 6.0
        out[10, k] = produced_sum / substeps
        out[11, k] = disturbance_sum / substeps


def _substeps(axis: GenericAxis) -> int:
    limit = _MAX_SUBSTEP_S
    if axis.force_lag_s > 0:
        limit = min(limit, axis.force_lag_s / 2)
    return max(4, math.ceil(axis.period_s / limit - 1e-9))


def simulate_generic(axis: GenericAxis = GenericAxis(), settings: GenericSettings = GenericSettings()) -> Recording:
    """Run ``settings.experiment`` on ``axis`` and return its recording (channel ``{axis}/position_loop``)."""
    axis = axis.resolved()
    period = axis.period_s
    count = int(round(settings.duration_s / period))
    if count < 2:
        raise ValueError(f"duration {settings.duration_s} s is shorter than two periods of {period} s")
    name = settings.axis
    modifiers = plant_modifiers(settings.effects, name)
    mass = axis.mass_kg + modifiers.extra_mass_kg
    if mass <= 0:
        raise ValueError(f"mass_change: the axis mass {axis.mass_kg} kg plus dM_kg {modifiers.extra_mass_kg} must stay > 0")
    flex_k = flex_c = 0.0
    if axis.flex_mass_kg > 0:
        omega = 2 * math.pi * axis.flex_frequency_hz
        flex_k = axis.flex_mass_kg * omega**2
        flex_c = 2 * axis.flex_damping_ratio * math.sqrt(flex_k * axis.flex_mass_kg)
    plant = np.array([mass, axis.viscous_N_s_per_m, axis.force_lag_s, axis.command_gain, modifiers.force_gain,
                      modifiers.force_saturation_N, axis.flex_mass_kg, flex_k, flex_c, modifiers.command_delay_s,
                      axis.friction_drift, settings.duration_s])
    control = np.array([axis.kp, axis.ki, axis.kd, axis.velocity_feedforward, axis.acceleration_feedforward,
                        axis.velocity_filter_s, axis.command_limit, axis.encoder_resolution_m])
    reference, velocity_reference, acceleration_reference = generic_reference(
        settings.experiment, count=count, period_s=period, seed=settings.seed, settings=settings.experiment_settings)
    generator = np.random.default_rng(settings.seed)
    noise = generator.normal(0.0, 1.0, size=count) * axis.position_noise_m
    out = np.empty((len(GENERIC_SIGNALS), count))
    substeps = _substeps(axis)
    _generic_kernel(count, period, substeps, plant, control, pack_force_effects(settings.effects, name),
                    reference, velocity_reference, acceleration_reference, noise, out)
    period_ns = round(period * 1e9)
    if abs(period_ns - period * 1e9) > 1e-6:
        raise ValueError(f"rate_hz {axis.rate_hz} does not give a whole number of nanoseconds per period")
    t_ns = np.arange(count, dtype=np.int64) * period_ns
    channel = Channel(f"{name}/position_loop", t_ns,
                      {f"{name}/{quantity}": out[i] for i, (quantity, _) in enumerate(GENERIC_SIGNALS)},
                      {f"{name}/{quantity}": unit for quantity, unit in GENERIC_SIGNALS})
    metadata = {
        "plant": "generic_axis",
        "experiment": settings.experiment,
        "controller": axis.controller,
        "axis": name,
        "duration_s": settings.duration_s,
        "seed": settings.seed,
        "rate_hz": axis.rate_hz,
        "substeps": substeps,
        "generic_axis": {key: (None if value is None else value) for key, value in asdict(axis).items()},
        "experiment_settings": asdict(settings.experiment_settings),
        "effects": [{"name": e.name, "axis": e.axis, "parameters": dict(e.parameters)} for e in settings.effects],
        "true_values": {
            "mass_kg": mass,
            "viscous_N_s_per_m": axis.viscous_N_s_per_m,
            "command_gain": axis.command_gain * modifiers.force_gain,
            "force_lag_s": axis.force_lag_s,
            "command_delay_s": modifiers.command_delay_s,
            "force_saturation_N": modifiers.force_saturation_N if math.isfinite(modifiers.force_saturation_N) else None,
            "flex_mass_kg": axis.flex_mass_kg,
            "friction_drift": axis.friction_drift,
        },
    }
    if not math.isfinite(axis.command_limit):
        metadata["generic_axis"]["command_limit"] = None
    return Recording(channels={channel.name: channel}, events=(), metadata=metadata)
