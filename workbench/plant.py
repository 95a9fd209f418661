"""The plant of one axis: three phase circuits and the mechanics, integrated by RK4 (PHYSICS.md §2-3).

State (5,): position x (m), velocity v (m/s), phase currents i_a, i_b, i_c (A). Input: the three
phase voltages (V), held over the step. Each phase has its own asymmetric bridge, so
|V_k| ≤ V_dc (the current loop clips it) and the current cannot reverse (i_k ≥ 0).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from workbench.effects import effect_force
from workbench.electromagnetics import PHASE_COUNT, inductance_from_angle, inductance_slope_from_angle, phase_sin_cos

__all__ = ["plant_derivative", "plant_step", "STICK_TIME_S", "PLANT_CONSTANT_COUNT"]

#: Regularisation of the stick zone of friction (see effects.effect_force), in s.
STICK_TIME_S = 1e-4

# Indices into the per-axis constant vector the compiled plant reads.
PC_MASS, PC_FRICTION, PC_PITCH, PC_L_MEAN, PC_L_SWING, PC_RESISTANCE, PC_FORCE_GAIN, PC_FORCE_SATURATION = range(8)
PLANT_CONSTANT_COUNT = 8


@njit(cache=True, inline="always")
def _phase_circuit(current: float, voltage: float, sin_alpha: float, cos_alpha: float, v: float,
                   pitch: float, l_mean: float, l_swing: float, resistance: float) -> tuple:
    """(di_k/dt, f_k) of one phase: ``V_k = R i_k + L_k(x) di_k/dt + i_k (dL_k/dx) v`` (eq. 9, 47).

    ``current`` is the phase current state; a negative value (an RK4 trial) counts as 0, and a
    current at 0 cannot be driven below it.
    """
    current = max(current, 0.0)
    inductance = inductance_from_angle(cos_alpha, l_mean, l_swing)
    slope = inductance_slope_from_angle(sin_alpha, pitch, l_swing)
    di = (voltage - resistance * current - current * slope * v) / inductance
    if current <= 0.0 and di < 0.0:
        di = 0.0
    return di, 0.5 * current * current * slope


@njit(cache=True, inline="always")
def _derivative(x: float, v: float, i_a: float, i_b: float, i_c: float, voltages: np.ndarray, t: float,
                constants: np.ndarray, effects: np.ndarray) -> tuple:
    """d(state)/dt of the state (x, v, i_a, i_b, i_c) as scalars: ``(dx, dv, di_a, di_b, di_c, f, f_effects)``.

    ``M dv/dt = g·f − B v + f_effects`` with g the force gain (1 unless an effect sets it) and
    f the sum of the phase forces, clipped at the force saturation.
    """
    pitch = constants[PC_PITCH]
    l_mean = constants[PC_L_MEAN]
    l_swing = constants[PC_L_SWING]
    resistance = constants[PC_RESISTANCE]
    sin_a, sin_b, sin_c, cos_a, cos_b, cos_c = phase_sin_cos(x, pitch)
    di_a, f_a = _phase_circuit(i_a, voltages[0], sin_a, cos_a, v, pitch, l_mean, l_swing, resistance)
    di_b, f_b = _phase_circuit(i_b, voltages[1], sin_b, cos_b, v, pitch, l_mean, l_swing, resistance)
    di_c, f_c = _phase_circuit(i_c, voltages[2], sin_c, cos_c, v, pitch, l_mean, l_swing, resistance)
    produced = constants[PC_FORCE_GAIN] * (f_a + f_b + f_c)
    saturation = constants[PC_FORCE_SATURATION]
    produced = min(max(produced, -saturation), saturation)
    drive = produced - constants[PC_FRICTION] * v
    disturbance = 0.0
    if effects.shape[0] > 0:
        disturbance = effect_force(effects, x, v, t, drive, constants[PC_MASS], STICK_TIME_S)
    return v, (drive + disturbance) / constants[PC_MASS], di_a, di_b, di_c, produced, disturbance


@njit(cache=True, inline="always")
def plant_derivative(state: np.ndarray, voltages: np.ndarray, t: float, constants: np.ndarray,
                     effects: np.ndarray, out: np.ndarray, forces: np.ndarray) -> None:
    """d(state)/dt into ``out`` (5,); ``forces`` (2,) gets the electromagnetic and effect forces (N).

    ``V_k = R i_k + L_k(x) di_k/dt + i_k (dL_k/dx) v`` per phase (eq. 9, 47);
    ``M dv/dt = g·f − B v + f_effects`` with g the force gain (1 unless an effect sets it).
    """
    d = _derivative(state[0], state[1], state[2], state[3], state[4], voltages, t, constants, effects)
    for i in range(5):
        out[i] = d[i]
    forces[0] = d[5]
    forces[1] = d[6]


@njit(cache=True, inline="always")
def plant_step(state: np.ndarray, voltages: np.ndarray, t: float, h: float, constants: np.ndarray,
               effects: np.ndarray, forces: np.ndarray) -> None:
    """Advance ``state`` in place by one classical RK4 step of ``h`` s; ``forces`` as at the step's start.

    The stages are kept in scalars, so the step allocates nothing.
    """
    x, v, i_a, i_b, i_c = state[0], state[1], state[2], state[3], state[4]
    half = 0.5 * h
    k1 = _derivative(x, v, i_a, i_b, i_c, voltages, t, constants, effects)
    k2 = _derivative(x + half * k1[0], v + half * k1[1], i_a + half * k1[2], i_b + half * k1[3],
                     i_c + half * k1[4], voltages, t + half, constants, effects)
    k3 = _derivative(x + half * k2[0], v + half * k2[1], i_a + half * k2[2], i_b + half * k2[3],
                     i_c + half * k2[4], voltages, t + half, constants, effects)
    k4 = _derivative(x + h * k3[0], v + h * k3[1], i_a + h * k3[2], i_b + h * k3[3],
                     i_c + h * k3[4], voltages, t + h, constants, effects)
    sixth = h / 6.0
    for i in range(5):
        state[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    for k in range(PHASE_COUNT):
        if state[2 + k] < 0.0:
            state[2 + k] = 0.0
    forces[0] = k1[5]
    forces[1] = k1[6]
