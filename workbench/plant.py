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


@njit(cache=True)
def plant_derivative(state: np.ndarray, voltages: np.ndarray, t: float, constants: np.ndarray,
                     effects: np.ndarray, out: np.ndarray, forces: np.ndarray) -> None:
    """d(state)/dt into ``out`` (5,); ``forces`` (2,) gets the electromagnetic and effect forces (N).

    ``V_k = R i_k + L_k(x) di_k/dt + i_k (dL_k/dx) v`` per phase (eq. 9, 47);
    ``M dv/dt = g·f − B v + f_effects`` with g the force gain (1 unless an effect sets it).
    """
    x = state[0]
    v = state[1]
    pitch = constants[PC_PITCH]
    angles = phase_sin_cos(x, pitch)
    electromagnetic = 0.0
    for k in range(PHASE_COUNT):
        current = max(state[2 + k], 0.0)
        inductance = inductance_from_angle(angles[PHASE_COUNT + k], constants[PC_L_MEAN], constants[PC_L_SWING])
        slope = inductance_slope_from_angle(angles[k], pitch, constants[PC_L_SWING])
        electromagnetic += 0.5 * current * current * slope
        di = (voltages[k] - constants[PC_RESISTANCE] * current - current * slope * v) / inductance
        if current <= 0.0 and di < 0.0:
            di = 0.0
        out[2 + k] = di
    produced = constants[PC_FORCE_GAIN] * electromagnetic
    saturation = constants[PC_FORCE_SATURATION]
    produced = min(max(produced, -saturation), saturation)
    drive = produced - constants[PC_FRICTION] * v
    disturbance = effect_force(effects, x, v, t, drive, constants[PC_MASS], STICK_TIME_S)
    out[0] = v
    out[1] = (drive + disturbance) / constants[PC_MASS]
    forces[0] = produced
    forces[1] = disturbance


@njit(cache=True)
def plant_step(state: np.ndarray, voltages: np.ndarray, t: float, h: float, constants: np.ndarray,
               effects: np.ndarray, forces: np.ndarray, workspace: np.ndarray) -> None:
    """Advance ``state`` in place by one classical RK4 step of ``h`` s; ``forces`` as at the step's start.

    ``workspace`` (6, 5) is scratch memory, so the step allocates nothing.
    """
    k1 = workspace[0]
    k2 = workspace[1]
    k3 = workspace[2]
    k4 = workspace[3]
    trial = workspace[4]
    scratch = workspace[5, :2]
    plant_derivative(state, voltages, t, constants, effects, k1, forces)
    for i in range(5):
        trial[i] = state[i] + 0.5 * h * k1[i]
    plant_derivative(trial, voltages, t + 0.5 * h, constants, effects, k2, scratch)
    for i in range(5):
        trial[i] = state[i] + 0.5 * h * k2[i]
    plant_derivative(trial, voltages, t + 0.5 * h, constants, effects, k3, scratch)
    for i in range(5):
        trial[i] = state[i] + h * k3[i]
    plant_derivative(trial, voltages, t + h, constants, effects, k4, scratch)
    for i in range(5):
        state[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    for k in range(PHASE_COUNT):
        if state[2 + k] < 0.0:
            state[2 + k] = 0.0
