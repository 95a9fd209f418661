"""The two-axis simulation: plant, current loops, position loop, identification and adaptation.

One compiled kernel runs every loop at its own rate (the physics brief §4, see docs/parameters.md): per axis, three PI current
loops at 10 kHz feeding RK4 steps of the plant, and the 1 kHz position loop with online RLS,
the eq. 17 convergence test and, under ``controller="adaptive"``, the guarded switch from PID
start-up to pole placement. :func:`simulate` wraps it and returns a :class:`Recording`.
"""
from __future__ import annotations

import math
import dataclasses
from dataclasses import asdict, dataclass, field

import numpy as np
from numba import njit

from workbench.controllers import current_pi_step, pid_step, rst_output, saturate, speed_pi_step
from workbench.design import GUARD_OK, GUARD_REASONS, design_rst_from_theta
from workbench.effects import Effect, pack_force_effects, plant_modifiers
from workbench.excitation import build_force_to_current_table, phase_current_references
from workbench.experiments import EXPERIMENTS, ExperimentSettings, build_reference, default_duration
from workbench.identification import ARX_GROUPS, arx_regressor, relative_change, rls_update_into, zoh_double_integrator
from workbench.parameters import ControllerSettings, TableParameters, default_controllers, default_table
from workbench.electromagnetics import phase_a_sin_cos
from workbench.plant import PC_PITCH, PLANT_CONSTANT_COUNT, constant_tuple, plant_step
from workbench.recording import Channel, Event, Recording

__all__ = ["SimulationSettings", "simulate", "run_from_metadata", "RUN_METADATA_KEYS", "POSITION_SIGNALS", "ADAPTATION_SIGNALS", "CURRENT_SIGNALS", "MODE_NAMES"]

AXES = ("x", "y")
MODE_NAMES = {0: "pid", 1: "adaptive", 2: "speed"}
MM_PER_M = 1000.0

#: 1 kHz position-loop signals per axis (channel ``axis/position_loop``): (quantity, unit).
POSITION_SIGNALS = (
    ("ref", "m"), ("pos", "m"), ("pos_true", "m"), ("vel", "m/s"), ("vel_true", "m/s"), ("vel_ref", "m/s"),
    ("force_cmd", "N"), ("force_unsat", "N"), ("force_true", "N"), ("disturbance", "N"),
    ("mode", "1"), ("saturated", "1"),
)
#: 1 kHz identifier and controller state per axis (channel ``axis/adaptation``), in the paper's mm scaling.
ADAPTATION_SIGNALS = (
    ("excited", "1"), ("converged", "1"), ("guard", "1"),
    ("a1", "1"), ("a2", "1"), ("b0", "mm/N"), ("b1", "mm/N"),
    ("p_00", "1"), ("p_01", "1"), ("p_02", "1"), ("p_03", "1"), ("p_11", "1"),
    ("p_12", "1"), ("p_13", "1"), ("p_22", "1"), ("p_23", "1"), ("p_33", "1"),
    ("pred_error", "mm"),
    ("r0", "1"), ("r1", "1"), ("r2", "1"), ("s0", "N/mm"), ("s1", "N/mm"), ("s2", "N/mm"),
    ("t0", "N/mm"), ("t1", "N/mm"), ("t2", "N/mm"),
)
#: 10 kHz signals per axis.
CURRENT_SIGNALS = (
    ("f_ref_a", "N"), ("f_ref_b", "N"), ("f_ref_c", "N"),
    ("i_ref_a", "A"), ("i_ref_b", "A"), ("i_ref_c", "A"),
    ("i_a", "A"), ("i_b", "A"), ("i_c", "A"),
    ("v_a", "V"), ("v_b", "V"), ("v_c", "V"),
)
_SLOW_SIGNALS = POSITION_SIGNALS + ADAPTATION_SIGNALS  # the kernel's rows of ``slow``, in this order
_SLOW = {name: index for index, (name, _) in enumerate(_SLOW_SIGNALS)}

# Controller constant vector (per axis), read by the kernel.
(CC_KP, CC_KI, CC_KD, CC_DERIVATIVE_FILTER, CC_KVP, CC_KVI, CC_VELOCITY_FILTER, CC_AM1, CC_AM2, CC_RHO,
 CC_P0, CC_ZETA, CC_HOLD, CC_EXCITATION_FLOOR, CC_EXCITATION_WINDOW, CC_INTEGRAL, CC_DECAY, CC_ADAPTIVE,
 CC_THETA0, CC_THETA1, CC_THETA2, CC_THETA3, CC_CURRENT_KP, CC_CURRENT_KI, CC_FORCE_LIMIT, CC_VOLTAGE_LIMIT,
 CC_COMMON_FACTOR_FLOOR, CC_STATIC_GAIN_FLOOR, CC_DELAY_TICKS, CC_RESOLUTION, CC_GUARD, CC_MAX_POLE_RADIUS,
 CC_SETPOINT_WEIGHT, CC_COUNT) = range(34)

#: Guard thresholds (dimensionless): see design.design_rst_from_theta.
COMMON_FACTOR_FLOOR = 1e-3
STATIC_GAIN_FLOOR = 0.05


@dataclass(frozen=True)
class SimulationSettings:
    """Everything that defines a run besides the plant and the controller gains."""

    experiment: str = "square"
    controller: str = "adaptive"
    duration_s: float | None = None
    effects: tuple = ()
    seed: int = 0
    position_noise_m: float = 0.0
    quantize: bool = True
    substeps: int = 4
    experiment_settings: ExperimentSettings = field(default_factory=ExperimentSettings)

    def __post_init__(self) -> None:
        if self.experiment not in EXPERIMENTS:
            raise ValueError(f"experiment must be one of {', '.join(EXPERIMENTS)}, got {self.experiment!r}")
        if self.controller not in ("pid", "adaptive"):
            raise ValueError(f"controller must be 'pid' or 'adaptive', got {self.controller!r}")
        if self.experiment == "speed-step" and self.controller != "pid":
            raise ValueError("controller: speed-step runs under the PI speed loop; use --controller pid")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration must be a finite number of seconds > 0, got {self.duration_s!r}")
        if not (math.isfinite(self.position_noise_m) and self.position_noise_m >= 0):
            raise ValueError(f"position noise must be >= 0 m, got {self.position_noise_m!r}")
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps!r}")
        for effect in self.effects:
            if not isinstance(effect, Effect):
                raise TypeError(f"effects must be Effect values, got {effect!r}")

    @property
    def duration(self) -> float:
        return self.duration_s if self.duration_s is not None else default_duration(self.experiment)


def _controller_constants(axis, gains: ControllerSettings, adaptive: bool, delay_s: float) -> np.ndarray:
    name = axis.name
    pid, speed, adapt = gains.pid(name), gains.speed(name), gains.adaptive(name)
    theta0 = zoh_double_integrator(adapt.mass_guess_kg, adapt.friction_guess_N_s_per_m, gains.position_period_s)
    omega, zeta = gains.current_loop_bandwidth_rad_s, gains.current_loop_damping
    c = np.zeros(CC_COUNT)
    c[CC_KP], c[CC_KI], c[CC_KD], c[CC_DERIVATIVE_FILTER] = pid.kp_N_per_m, pid.ki_N_per_m_s, pid.kd_N_s_per_m, pid.derivative_filter_s
    c[CC_KVP], c[CC_KVI], c[CC_VELOCITY_FILTER] = speed.kvp_N_s_per_m, speed.kvi_N_per_m, speed.velocity_filter_s
    c[CC_SETPOINT_WEIGHT] = speed.setpoint_weight
    c[CC_AM1], c[CC_AM2], c[CC_RHO], c[CC_P0] = adapt.am1, adapt.am2, adapt.rho, adapt.p0
    c[CC_ZETA], c[CC_HOLD] = adapt.convergence_threshold, adapt.convergence_hold_samples
    c[CC_EXCITATION_FLOOR], c[CC_EXCITATION_WINDOW] = adapt.excitation_floor_m * MM_PER_M, adapt.excitation_window
    c[CC_INTEGRAL], c[CC_DECAY], c[CC_ADAPTIVE] = float(adapt.integral_action), adapt.bumpless_decay, float(adaptive)
    c[CC_THETA0:CC_THETA3 + 1] = theta0
    c[CC_CURRENT_KP] = 2 * zeta * omega * axis.inductance_mean_H  # eq. 52, Kc = 1
    c[CC_CURRENT_KI] = omega**2 * axis.inductance_mean_H  # eq. 53
    c[CC_FORCE_LIMIT], c[CC_VOLTAGE_LIMIT] = axis.force_limit_N, axis.bus_voltage_V
    c[CC_COMMON_FACTOR_FLOOR], c[CC_STATIC_GAIN_FLOOR] = COMMON_FACTOR_FLOOR, STATIC_GAIN_FLOOR
    c[CC_DELAY_TICKS] = round(delay_s / gains.current_period_s)
    c[CC_RESOLUTION] = axis.encoder_resolution_m
    c[CC_GUARD], c[CC_MAX_POLE_RADIUS] = float(adapt.guard), adapt.max_pole_radius
    return c


@njit(cache=True, inline="always")
def _measure(x: float, noise: float, resolution: float, quantize: bool) -> float:
    """Encoder reading in m: true position plus noise, quantised to the resolution."""
    reading = x + noise
    if quantize:
        return math.floor(reading / resolution + 0.5) * resolution
    return reading


@njit(cache=True)
def _kernel(count: int, ticks_per_period: int, period: float, substeps: int, plant_constants: np.ndarray,
            controller_constants: np.ndarray, effects_x: np.ndarray, effects_y: np.ndarray,
            tables: np.ndarray, reference: np.ndarray, velocity_reference: np.ndarray, speed_loop: bool,
            noise: np.ndarray, quantize: bool, slow: np.ndarray, fast: np.ndarray) -> None:
    """Run both axes for ``count`` position-loop periods, writing signals into ``slow`` and ``fast``.

    slow: (2, len(_SLOW_SIGNALS), count); fast: (2, len(CURRENT_SIGNALS), count·ticks_per_period).
    """
    tick = period / ticks_per_period
    states = np.zeros((2, 5))
    theta = np.zeros((2, 4))
    covariance = np.zeros((2, 4, 4))
    theta_previous = np.zeros(4)
    phi = np.zeros(4)
    P_phi = np.zeros(4)                  # RLS scratch
    positions_mm = np.zeros((2, 3))      # y(t), y(t-1), y(t-2) in mm (newest first)
    references_mm = np.zeros((2, 3))
    own_outputs = np.zeros((2, 3))       # RST's own saturated outputs w(t-i), N
    applied = np.zeros((2, 3))           # applied force commands f(t-i), N
    commands = np.zeros((2, count))      # applied force command history for the command delay
    excitation = np.zeros((2, 64))
    excitation_sum = np.zeros(2)
    hold_count = np.zeros(2, dtype=np.int64)
    converged = np.zeros(2, dtype=np.bool_)
    mode = np.zeros(2, dtype=np.int64)
    offset = np.zeros(2)
    R = np.zeros((2, 3))
    S = np.zeros((2, 3))
    T = np.zeros((2, 3))
    pid_state = np.zeros((2, 1))
    speed_state = np.zeros((2, 1))
    current_state = np.zeros((2, 3))
    velocity = np.zeros(2)
    previous_position = np.zeros(2)
    phase_forces = np.zeros((2, 3))      # the excitation's phase force and current references
    currents_ref = np.zeros((2, 3))
    last_inputs = np.full((2, 2), np.nan)  # (encoder, command) they were computed from
    voltages = np.zeros((2, 3))
    models = np.zeros((2, 3))            # Am, the desired closed-loop poles
    observers = np.zeros((2, 3))         # A0 = q² (integral action) or q, as its first 3 or 2 entries
    for a in range(2):
        c = controller_constants[a]
        models[a, 0], models[a, 1], models[a, 2] = 1.0, c[CC_AM1], c[CC_AM2]
        observers[a, 0] = 1.0
        theta[a] = c[CC_THETA0:CC_THETA3 + 1]
        for i in range(4):
            covariance[a, i, i] = c[CC_P0]
        if speed_loop:
            mode[a] = 2
    for k in range(count):
        t = k * period
        for a in range(2):
            position, prediction_error, excited, pid_output = _measure_identify_pid(
                a, k, ticks_per_period, period, quantize, controller_constants, states, noise, reference,
                velocity, previous_position, positions_mm, references_mm, applied, theta, theta_previous,
                covariance, phi, P_phi, excitation, excitation_sum, hold_count, converged, mode, pid_state)
            guard = GUARD_OK
            if mode[a] != 2 and controller_constants[a, CC_ADAPTIVE] > 0.0 and converged[a] and excited:
                trusted = hold_count[a] >= controller_constants[a, CC_HOLD]
                guard = _redesign(a, pid_output, trusted, controller_constants, theta, models, observers, R, S, T,
                                  mode, own_outputs, applied, offset, references_mm, positions_mm)
            _command_and_record(a, k, period, position, prediction_error, excited, pid_output, guard,
                                controller_constants, states, reference, velocity_reference, velocity, speed_state,
                                R, S, T, mode, own_outputs, offset, references_mm, positions_mm, applied, commands,
                                theta, covariance, converged, slow)
        # current loops and plant, ticks_per_period ticks
        _current_loops_and_plant(k, t, ticks_per_period, tick, substeps, plant_constants, controller_constants,
                                 effects_x, effects_y, tables, commands, noise, quantize, states,
                                 current_state, phase_forces, currents_ref, last_inputs, voltages, fast, slow)


# The position loop of one axis in one period, in three parts around the guarded design (which
# allocates its polynomials): the other two are compiled without reference counting, like
# _current_loops_and_plant, so the kernel's loop body creates no array views of its own.

@njit(cache=True, _nrt=False)
def _measure_identify_pid(a, k, ticks_per_period, period, quantize, controller_constants, states, noise, reference,
                          velocity, previous_position, positions_mm, references_mm, applied, theta, theta_previous,
                          covariance, phi, P_phi, excitation, excitation_sum, hold_count, converged, mode,
                          pid_state) -> tuple:
    """Encoder reading, velocity estimate, RLS step, excitation and eq. 17 tests, and the PID output
    (0 unless in PID mode). Returns ``(position m, prediction error mm, excited, pid_output N)``."""
    c = controller_constants[a]
    position = _measure(states[a, 0], noise[a, k * ticks_per_period], c[CC_RESOLUTION], quantize)
    # velocity estimate: filtered encoder difference
    if k > 0:
        raw = (position - previous_position[a]) / period
        gain = period / (c[CC_VELOCITY_FILTER] + period)
        velocity[a] += gain * (raw - velocity[a])
    previous_position[a] = position
    y = position * MM_PER_M
    positions_mm[a, 2] = positions_mm[a, 1]
    positions_mm[a, 1] = positions_mm[a, 0]
    positions_mm[a, 0] = y
    references_mm[a, 2] = references_mm[a, 1]
    references_mm[a, 1] = references_mm[a, 0]
    references_mm[a, 0] = reference[a, k] * MM_PER_M
    # identification: phi(t) = (-y(t-1), -y(t-2), f(t-1), f(t-2))
    prediction_error = 0.0
    if k >= 2:
        arx_regressor(positions_mm[a, 1], positions_mm[a, 2], applied[a, 1], applied[a, 2], phi)
        for i in range(4):
            theta_previous[i] = theta[a, i]
        prediction_error = rls_update_into(theta[a], covariance[a], phi, y, c[CC_RHO], P_phi)
    window = int(c[CC_EXCITATION_WINDOW])
    increment = (positions_mm[a, 0] - positions_mm[a, 1]) ** 2 if k >= 1 else 0.0
    slot = k % window
    excitation_sum[a] += increment - excitation[a, slot]
    excitation[a, slot] = increment
    excited = k >= 2 and math.sqrt(max(excitation_sum[a], 0.0) / window) > c[CC_EXCITATION_FLOOR]
    if excited:
        if relative_change(theta[a], theta_previous, ARX_GROUPS) < c[CC_ZETA]:
            hold_count[a] += 1
        else:
            hold_count[a] = 0
        if hold_count[a] >= c[CC_HOLD]:
            converged[a] = True
    pid_output = 0.0
    if mode[a] == 0:
        pid_output = pid_step(reference[a, k] - position, velocity[a], pid_state[a], c[CC_KP], c[CC_KI], c[CC_KD],
                              period, c[CC_FORCE_LIMIT])
    return position, prediction_error, excited, pid_output


@njit(cache=True)
def _redesign(a, pid_output, trusted, controller_constants, theta, models, observers, R, S, T, mode, own_outputs,
              applied, offset, references_mm, positions_mm) -> int:
    """Guarded pole placement from θ̂ of axis ``a``; returns the guard code.

    The new R, S, T reach the loop only when the guard passes and ``trusted`` (eq. 17 holds now, over
    the hold window: right after a dwell the estimate bursts or is still stale, and is not used even
    when it passes the guard). The first accepted design switches from PID to RST (bumpless: the
    offset takes up the difference)."""
    c = controller_constants[a]
    integral = c[CC_INTEGRAL] > 0.0
    am = models[a]
    a0 = observers[a, :3 if integral else 2]
    if c[CC_GUARD] > 0.0:
        new_R, new_S, new_T, guard = design_rst_from_theta(
            theta[a], am, a0, integral, 1.0, c[CC_COMMON_FACTOR_FLOOR],
            c[CC_STATIC_GAIN_FLOOR], c[CC_MAX_POLE_RADIUS])
    else:
        new_R, new_S, new_T, guard = design_rst_from_theta(
            theta[a], am, a0, integral, 0.0, 0.0, -1.0, math.inf)
    if guard == GUARD_OK and trusted:
        degree = new_R.shape[0]
        R[a, :degree] = new_R
        S[a, :degree] = new_S
        T[a, :degree] = new_T
        if mode[a] == 0:
            mode[a] = 1
            own_outputs[a, 1:] = applied[a, 1:]
            offset[a] = pid_output - rst_output(R[a], S[a], T[a], references_mm[a], positions_mm[a], own_outputs[a])
    return guard


@njit(cache=True, _nrt=False)
def _command_and_record(a, k, period, position, prediction_error, excited, pid_output, guard, controller_constants,
                        states, reference, velocity_reference, velocity, speed_state, R, S, T, mode, own_outputs,
                        offset, references_mm, positions_mm, applied, commands, theta, covariance, converged,
                        slow) -> None:
    """The force command of the mode in force (speed PI, PID or RST), saturated, and the period's signals."""
    c = controller_constants[a]
    limit = c[CC_FORCE_LIMIT]
    if mode[a] == 2:
        unclipped = speed_pi_step(velocity_reference[a, k], velocity[a], speed_state[a], c[CC_KVP],
                                  c[CC_KVI], c[CC_SETPOINT_WEIGHT], period, limit)
        command = unclipped
    else:
        if mode[a] == 1:
            unclipped = rst_output(R[a], S[a], T[a], references_mm[a], positions_mm[a], own_outputs[a])
            own = saturate(unclipped, limit)
            own_outputs[a, 2] = own_outputs[a, 1]
            own_outputs[a, 1] = own
            unclipped += offset[a]
            offset[a] *= c[CC_DECAY]
        else:
            unclipped = pid_output
        command = saturate(unclipped, limit)
    applied[a, 2] = applied[a, 1]
    applied[a, 1] = command
    commands[a, k] = command
    out = slow[a]
    out[0, k] = reference[a, k]
    out[1, k] = position
    out[2, k] = states[a, 0]
    out[3, k] = velocity[a]
    out[4, k] = states[a, 1]
    out[5, k] = velocity_reference[a, k]
    out[6, k] = command
    out[7, k] = unclipped
    out[10, k] = mode[a]
    out[11, k] = 1.0 if abs(unclipped) > limit else 0.0
    out[12, k] = 1.0 if excited else 0.0
    out[13, k] = 1.0 if converged[a] else 0.0
    out[14, k] = guard
    for i in range(4):
        out[15 + i, k] = theta[a, i]
    index = 19
    for i in range(4):
        for j in range(i, 4):
            out[index, k] = covariance[a, i, j]
            index += 1
    out[29, k] = prediction_error
    for i in range(3):
        out[30 + i, k] = R[a, i]
        out[33 + i, k] = S[a, i]
        out[36 + i, k] = T[a, i]


@njit(cache=True, _nrt=False, error_model="numpy")
def _current_loops_and_plant(k: int, t: float, ticks_per_period: int, tick: float, substeps: int, plant_constants: np.ndarray,
                             controller_constants: np.ndarray, effects_x: np.ndarray, effects_y: np.ndarray,
                             tables: np.ndarray, commands: np.ndarray, noise: np.ndarray, quantize: bool,
                             states: np.ndarray, current_state: np.ndarray, phase_forces: np.ndarray,
                             currents_ref: np.ndarray, last_inputs: np.ndarray, voltages: np.ndarray, fast: np.ndarray,
                             slow: np.ndarray) -> None:
    """The ``ticks_per_period`` current-loop ticks of position-loop period ``k`` (from ``t`` s).

    Per tick and axis: the delayed force command, the excitation and linearisation, the three PI
    current loops; then ``substeps`` RK4 steps of both plants under the held voltages, the x and y
    steps side by side (they are independent, so the CPU overlaps them). The plant state stays in
    tuples for the whole period; the phase angle (sin α_a, cos α_a) is evaluated once per tick and
    carried through its steps (see :func:`~workbench.plant.plant_step`).

    Compiled without reference counting (``_nrt=False``, which also forbids any allocation here):
    the atomic reference counts of array views otherwise took a third of the run time. Division
    by zero cannot occur with valid parameters, so ``error_model="numpy"`` only drops its checks.
    """
    h = tick / substeps
    constants_x = constant_tuple(plant_constants[0])
    constants_y = constant_tuple(plant_constants[1])
    state_x = (states[0, 0], states[0, 1], states[0, 2], states[0, 3], states[0, 4])
    state_y = (states[1, 0], states[1, 1], states[1, 2], states[1, 3], states[1, 4])
    produced_x = produced_y = disturbance_x = disturbance_y = 0.0
    for j in range(ticks_per_period):
        g = k * ticks_per_period + j
        t_tick = t + j * tick
        for a in range(2):
            c = controller_constants[a]
            state = state_x if a == 0 else state_y
            # the command of tick g − delay, i.e. of period (g − delay) // ticks_per_period
            lag_periods, lag_ticks = divmod(int(c[CC_DELAY_TICKS]), ticks_per_period)
            source = k - lag_periods - (1 if j < lag_ticks else 0)
            command = commands[a, source] if source >= 0 else 0.0
            encoder = _measure(state[0], noise[a, g], c[CC_RESOLUTION], quantize)
            forces_ref = phase_forces[a]
            currents = currents_ref[a]
            # a pure function of (encoder, command): at rest the encoder reading stays put for many ticks
            if not (encoder == last_inputs[a, 0] and command == last_inputs[a, 1]):
                phase_current_references(encoder, command, plant_constants[a, PC_PITCH], c[CC_FORCE_LIMIT],
                                         tables[a], forces_ref, currents)
                last_inputs[a, 0] = encoder
                last_inputs[a, 1] = command
            for p in range(3):
                voltages[a, p] = current_pi_step(currents[p], state[2 + p], current_state[a], p,
                                                 c[CC_CURRENT_KP], c[CC_CURRENT_KI], tick, c[CC_VOLTAGE_LIMIT])
            out = fast[a]
            for p in range(3):
                out[p, g] = forces_ref[p]
                out[3 + p, g] = currents[p]
                out[6 + p, g] = state[2 + p]
                out[9 + p, g] = voltages[a, p]
        voltages_x = (voltages[0, 0], voltages[0, 1], voltages[0, 2])
        voltages_y = (voltages[1, 0], voltages[1, 1], voltages[1, 2])
        # the phase angle is evaluated afresh every tick and carried through its steps
        angle_x = phase_a_sin_cos(state_x[0], constants_x[PC_PITCH])
        angle_y = phase_a_sin_cos(state_y[0], constants_y[PC_PITCH])
        for sub in range(substeps):
            t_sub = t_tick + sub * h
            state_x, angle_x, f_x, d_x = plant_step(state_x, angle_x, voltages_x, t_sub, h, constants_x, effects_x)
            state_y, angle_y, f_y, d_y = plant_step(state_y, angle_y, voltages_y, t_sub, h, constants_y, effects_y)
            produced_x += f_x
            produced_y += f_y
            disturbance_x += d_x
            disturbance_y += d_y
    for i in range(5):
        states[0, i] = state_x[i]
        states[1, i] = state_y[i]
    samples = ticks_per_period * substeps
    slow[0, 8, k] = produced_x / samples
    slow[1, 8, k] = produced_y / samples
    slow[0, 9, k] = disturbance_x / samples
    slow[1, 9, k] = disturbance_y / samples


def _plant_constants(axis, modifiers) -> np.ndarray:
    constants = np.zeros(PLANT_CONSTANT_COUNT)
    constants[:] = (axis.moving_mass_kg + modifiers.extra_mass_kg, axis.viscous_friction_N_s_per_m,
                    axis.pole_pitch_m, axis.inductance_mean_H, axis.inductance_swing_H,
                    axis.phase_resistance_ohm, modifiers.force_gain, modifiers.force_saturation_N)
    return constants


def simulate(settings: SimulationSettings = SimulationSettings(), *, table: TableParameters | None = None,
             controllers: ControllerSettings | None = None) -> Recording:
    """Simulate ``settings.experiment`` on both axes and return the recording of every loop signal."""
    table = table or default_table()
    controllers = controllers or default_controllers()
    period = controllers.position_period_s
    ticks = round(period / controllers.current_period_s)
    count = int(round(settings.duration / period))
    reference = build_reference(settings.experiment, count=count, period_s=period, seed=settings.seed,
                                settings=settings.experiment_settings)
    axes = (table.x, table.y)
    modifiers = [plant_modifiers(settings.effects, axis.name) for axis in axes]
    for axis, m in zip(axes, modifiers):
        if axis.moving_mass_kg + m.extra_mass_kg <= 0:
            raise ValueError(f"mass_change: the {axis.name} axis mass {axis.moving_mass_kg} kg plus "
                             f"dM_kg {m.extra_mass_kg} must stay > 0")
    plant_constants = np.array([_plant_constants(axis, m) for axis, m in zip(axes, modifiers)])
    adaptive = settings.controller == "adaptive"
    controller_constants = np.array([_controller_constants(axis, controllers, adaptive, m.command_delay_s)
                                     for axis, m in zip(axes, modifiers)])
    lookup = [build_force_to_current_table(axis) for axis in axes]
    tables = np.array([np.asarray(item.currents) for item in lookup])
    if settings.position_noise_m > 0.0:
        generator = np.random.default_rng(settings.seed)
        noise = generator.normal(0.0, 1.0, size=(2, count * ticks)) * settings.position_noise_m
    else:
        noise = np.zeros((2, count * ticks))
    # the kernel writes every entry of both
    slow = np.empty((2, len(_SLOW_SIGNALS), count))
    fast = np.empty((2, len(CURRENT_SIGNALS), count * ticks))
    _kernel(count, ticks, period, settings.substeps, plant_constants, controller_constants,
            pack_force_effects(settings.effects, "x"), pack_force_effects(settings.effects, "y"),
            tables, reference.position_m, reference.velocity_m_s, reference.loop == "speed", noise,
            settings.quantize, slow, fast)
    return _recording(settings, table, controllers, reference, slow, fast, period, ticks, modifiers)


def _recording(settings, table, controllers, reference, slow, fast, period, ticks, modifiers) -> Recording:
    period_ns = round(period * 1e9)
    tick_ns = period_ns // ticks
    count = slow.shape[2]
    slow_time = np.arange(count, dtype=np.int64) * period_ns
    fast_time = np.arange(count * ticks, dtype=np.int64) * tick_ns
    channels = {}
    events = []
    for a, axis in enumerate(AXES):
        for loop, signals in (("position_loop", POSITION_SIGNALS), ("adaptation", ADAPTATION_SIGNALS)):
            channels[f"{axis}/{loop}"] = Channel(
                f"{axis}/{loop}", slow_time, {f"{axis}/{name}": slow[a, _SLOW[name]] for name, _ in signals},
                {f"{axis}/{name}": unit for name, unit in signals})
        channels[f"{axis}/current_loop"] = Channel(
            f"{axis}/current_loop", fast_time,
            {f"{axis}/{name}": fast[a, i] for i, (name, _) in enumerate(CURRENT_SIGNALS)},
            {f"{axis}/{name}": unit for name, unit in CURRENT_SIGNALS})
        events.extend(_events(axis, slow_time, slow[a]))
    true_theta = {}
    for axis, m in zip((table.x, table.y), modifiers):
        true_theta[axis.name] = zoh_double_integrator(axis.moving_mass_kg + m.extra_mass_kg,
                                                      axis.viscous_friction_N_s_per_m, period).tolist()
    metadata = {
        "experiment": settings.experiment,
        "controller": settings.controller,
        "duration_s": settings.duration,
        "seed": settings.seed,
        "position_noise_m": settings.position_noise_m,
        "quantize": settings.quantize,
        "substeps": settings.substeps,
        "experiment_settings": asdict(settings.experiment_settings),
        "effects": [{"name": e.name, "axis": e.axis, "parameters": dict(e.parameters)} for e in settings.effects],
        "table": asdict(table),
        "controllers": asdict(controllers),
        "force_limit_N": {axis.name: axis.force_limit_N for axis in (table.x, table.y)},
        "true_theta": true_theta,
        "step_times_s": [float(t) for t in reference.step_times_s],
    }
    events.sort(key=lambda event: event.t_ns)
    return Recording(channels=channels, events=tuple(events), metadata=metadata)


#: the ``run`` metadata keys from which :func:`run_from_metadata` rebuilds a simulated run
RUN_METADATA_KEYS = ("experiment", "controller", "duration_s", "seed", "position_noise_m", "quantize", "substeps",
                     "effects", "table", "controllers")


def _from_asdict(cls, value: dict):
    """A frozen dataclass from its ``asdict`` form, nested dataclass fields included."""
    defaults = cls()
    arguments = {}
    for f in dataclasses.fields(cls):
        if f.name in value:
            current = getattr(defaults, f.name)
            item = value[f.name]
            arguments[f.name] = type(current)(**item) if dataclasses.is_dataclass(current) else item
    return cls(**arguments)


def run_from_metadata(metadata: dict) -> tuple:
    """``(SimulationSettings, TableParameters, ControllerSettings)`` of the run a recording's metadata
    describes, the inverse of what :func:`simulate` records (a recording without ``experiment_settings``, made
    before they were recorded, has the default reference shapes).

    Raises KeyError, TypeError or ValueError when the metadata is not a simulation's.
    """
    effects = tuple(Effect(e["name"], dict(e["parameters"]), axis=e["axis"]) for e in metadata["effects"])
    settings = SimulationSettings(experiment=metadata["experiment"], controller=metadata["controller"],
                                  duration_s=float(metadata["duration_s"]), effects=effects, seed=int(metadata["seed"]),
                                  position_noise_m=float(metadata["position_noise_m"]),
                                  quantize=bool(metadata["quantize"]), substeps=int(metadata["substeps"]),
                                  experiment_settings=_from_asdict(ExperimentSettings,
                                                                   metadata.get("experiment_settings", {})))
    return (settings, _from_asdict(TableParameters, metadata["table"]),
            _from_asdict(ControllerSettings, metadata["controllers"]))


def _events(axis: str, time_ns: np.ndarray, signals: np.ndarray) -> list:
    events = []
    mode = signals[_SLOW["mode"]]
    for index in np.flatnonzero(np.diff(mode) != 0) + 1:
        events.append(Event(int(time_ns[index]), axis, "mode_switch",
                            f"{MODE_NAMES[int(mode[index - 1])]} -> {MODE_NAMES[int(mode[index])]}"))
    converged = signals[_SLOW["converged"]]
    first = np.flatnonzero(converged > 0)
    if first.size:
        events.append(Event(int(time_ns[first[0]]), axis, "converged", "eq. 17 held"))
    guard = signals[_SLOW["guard"]].astype(int)
    starts = np.flatnonzero((guard != 0) & (np.concatenate(([0], guard[:-1])) != guard))
    for index in starts:
        events.append(Event(int(time_ns[index]), axis, "guard_trip", GUARD_REASONS[int(guard[index])]))
    return events
