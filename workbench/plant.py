"""The plant of one axis: three phase circuits and the mechanics, integrated by RK4 (the physics brief §2-3, see docs/parameters.md).

State (5,): position x (m), velocity v (m/s), phase currents i_a, i_b, i_c (A). Input: the three
phase voltages (V), held over the step. Each phase has its own asymmetric bridge, so
|V_k| ≤ V_dc (the current loop clips it) and the current cannot reverse (i_k ≥ 0).

The equations live in :func:`_derivative`, written on scalars and tuples so that the compiled
RK4 step keeps its stages in registers (no arrays, hence no allocation or reference counting);
:func:`plant_derivative` is the same function on arrays.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from workbench.effects import effect_force
from workbench.electromagnetics import (inductance_from_angle, inductance_slope_from_angle, phase_a_sin_cos,
                                       phase_sin_cos_from_a, rotate_angle)

__all__ = ["plant_derivative", "plant_step", "constant_tuple", "STICK_TIME_S", "PLANT_CONSTANT_COUNT"]

#: Regularisation of the stick zone of friction (see effects.effect_force), in s.
STICK_TIME_S = 1e-4

# Indices into the per-axis constant vector the compiled plant reads.
PC_MASS, PC_FRICTION, PC_PITCH, PC_L_MEAN, PC_L_SWING, PC_RESISTANCE, PC_FORCE_GAIN, PC_FORCE_SATURATION = range(8)
PLANT_CONSTANT_COUNT = 8


@njit(cache=True, inline="always")
def constant_tuple(constants: np.ndarray) -> tuple:
    """The per-axis constant vector (PLANT_CONSTANT_COUNT,) as the tuple :func:`plant_step` takes."""
    return (constants[PC_MASS], constants[PC_FRICTION], constants[PC_PITCH], constants[PC_L_MEAN],
            constants[PC_L_SWING], constants[PC_RESISTANCE], constants[PC_FORCE_GAIN],
            constants[PC_FORCE_SATURATION])


@njit(cache=True, inline="always")
def _phase_circuit(current: float, voltage: float, sin_alpha: float, cos_alpha: float, v: float,
                   pitch: float, l_mean: float, l_swing: float, resistance: float) -> tuple:
    """(di_k/dt, f_k) of one phase: ``V_k = R i_k + L_k(x) di_k/dt + i_k (dL_k/dx) v`` (eq. 9, 47).

    ``current`` is the phase current state; a negative value (an RK4 trial) counts as 0, and a
    current at 0 cannot be driven below it. ``f_k = ½ i_k² dL_k/dx``.
    """
    current = max(current, 0.0)
    inductance = inductance_from_angle(cos_alpha, l_mean, l_swing)
    slope = inductance_slope_from_angle(sin_alpha, pitch, l_swing)
    di = (voltage - resistance * current - current * slope * v) / inductance
    if current <= 0.0 and di < 0.0:
        di = 0.0
    return di, 0.5 * current * current * slope


@njit(cache=True, inline="always")
def _derivative(state: tuple, angle: tuple, voltages: tuple, t: float, constants: tuple,
                effects: np.ndarray) -> tuple:
    """``(d(state)/dt, f, f_effects)`` of ``state`` = (x, v, i_a, i_b, i_c) under ``voltages`` (3 V).

    ``angle`` is (sin α_a, cos α_a) at x. ``M dv/dt = g·f − B v + f_effects`` with g the force gain
    (1 unless an effect sets it) and f the sum of the phase forces, clipped at the force saturation;
    ``constants`` as :func:`constant_tuple`.
    """
    x, v, i_a, i_b, i_c = state
    mass, friction, pitch, l_mean, l_swing, resistance, force_gain, saturation = constants
    sin_a, sin_b, sin_c, cos_a, cos_b, cos_c = phase_sin_cos_from_a(angle[0], angle[1])
    di_a, f_a = _phase_circuit(i_a, voltages[0], sin_a, cos_a, v, pitch, l_mean, l_swing, resistance)
    di_b, f_b = _phase_circuit(i_b, voltages[1], sin_b, cos_b, v, pitch, l_mean, l_swing, resistance)
    di_c, f_c = _phase_circuit(i_c, voltages[2], sin_c, cos_c, v, pitch, l_mean, l_swing, resistance)
    produced = force_gain * (f_a + f_b + f_c)
    produced = min(max(produced, -saturation), saturation)
    drive = produced - friction * v
    disturbance = 0.0
    if effects.shape[0] > 0:
        disturbance = effect_force(effects, x, v, t, drive, mass, STICK_TIME_S)
    # 1 / mass is a constant of the step: a multiplication keeps the division off the velocity chain
    return (v, (drive + disturbance) * (1.0 / mass), di_a, di_b, di_c), produced, disturbance


@njit(cache=True)
def plant_derivative(state: np.ndarray, voltages: np.ndarray, t: float, constants: np.ndarray,
                     effects: np.ndarray, out: np.ndarray, forces: np.ndarray) -> None:
    """d(state)/dt into ``out`` (5,); ``forces`` (2,) gets the electromagnetic and effect forces (N).

    ``V_k = R i_k + L_k(x) di_k/dt + i_k (dL_k/dx) v`` per phase (eq. 9, 47);
    ``M dv/dt = g·f − B v + f_effects`` with g the force gain (1 unless an effect sets it).
    """
    derivative, produced, disturbance = _derivative(
        (state[0], state[1], state[2], state[3], state[4]), phase_a_sin_cos(state[0], constants[PC_PITCH]),
        (voltages[0], voltages[1], voltages[2]), t, constant_tuple(constants), effects)
    for i in range(5):
        out[i] = derivative[i]
    forces[0] = produced
    forces[1] = disturbance


@njit(cache=True, inline="always")
def _trial(state: tuple, step: float, slope: tuple) -> tuple:
    """``state + step · slope`` for 5-tuples."""
    return (state[0] + step * slope[0], state[1] + step * slope[1], state[2] + step * slope[2],
            state[3] + step * slope[3], state[4] + step * slope[4])


@njit(cache=True, inline="always")
def _not_negative(current: float) -> float:
    """A phase current after a step: the bridge cannot reverse it."""
    return 0.0 if current < 0.0 else current


@njit(cache=True, inline="always")
def plant_step(state: tuple, angle: tuple, voltages: tuple, t: float, h: float, constants: tuple,
               effects: np.ndarray) -> tuple:
    """One classical RK4 step of ``h`` s from ``state`` (x, v, i_a, i_b, i_c) under ``voltages`` (3 V).

    ``angle`` is (sin α_a, cos α_a) at x (:func:`~workbench.electromagnetics.phase_a_sin_cos`); each
    stage, and the step itself, turns it by 2π/p times its move (:func:`rotate_angle`), so the
    step calls no trigonometric function. Returns ``(state, angle, f, f_effects)`` after the step,
    the forces (N) at its start; the currents are clipped at 0. ``constants`` as :func:`constant_tuple`.
    """
    half = 0.5 * h
    wavenumber = 2.0 * math.pi / constants[PC_PITCH]
    sin_a, cos_a = angle
    k1, produced, disturbance = _derivative(state, angle, voltages, t, constants, effects)
    k2 = _derivative(_trial(state, half, k1), rotate_angle(sin_a, cos_a, wavenumber * (half * k1[0])),
                     voltages, t + half, constants, effects)[0]
    k3 = _derivative(_trial(state, half, k2), rotate_angle(sin_a, cos_a, wavenumber * (half * k2[0])),
                     voltages, t + half, constants, effects)[0]
    k4 = _derivative(_trial(state, h, k3), rotate_angle(sin_a, cos_a, wavenumber * (h * k3[0])),
                     voltages, t + h, constants, effects)[0]
    sixth = h / 6.0
    move = sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    x = state[0] + move
    v = state[1] + sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    i_a = state[2] + sixth * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    i_b = state[3] + sixth * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    i_c = state[4] + sixth * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
    return ((x, v, _not_negative(i_a), _not_negative(i_b), _not_negative(i_c)),
            rotate_angle(sin_a, cos_a, wavenumber * move), produced, disturbance)
