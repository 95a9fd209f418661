"""The loops' controllers as compiled ``*_step`` functions over explicit state arrays.

Every controller saturates its output and has anti-windup:
- PI current loop (10 kHz, eqs. 50-53): integrator frozen while the voltage is clipped and the error
  would drive it further.
- PID position loop and PI speed loop (1 kHz): conditional integration, the same rule.
- RST position loop: the anti-windup form of Åström & Wittenmark (ch. 11) with the observer
  polynomial A0 = q^d: ``u(t) = Σ T_i u_c(t−i) − Σ S_i y(t−i) − Σ_{i≥1} R_i w(t−i)``, where w are the
  controller's own past outputs after saturation, so the integrator in R never winds up.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["current_pi_step", "pid_step", "speed_pi_step", "rst_output", "saturate"]


@njit(cache=True, inline="always")
def saturate(value: float, limit: float) -> float:
    """Clip ``value`` to [−limit, limit]."""
    return min(max(value, -limit), limit)


@njit(cache=True, inline="always")
def _integrate_conditionally(integral: float, error: float, period: float, output_unclipped: float,
                             limit: float) -> float:
    """Integrate ``error`` unless the output is clipped and the error would push it further out."""
    clipped = abs(output_unclipped) > limit
    if clipped and error * output_unclipped > 0.0:
        return integral
    return integral + error * period


@njit(cache=True, inline="always")
def current_pi_step(reference: float, current: float, state: np.ndarray, phase: int, kp: float,
                    ki: float, period: float, voltage_limit: float) -> float:
    """Phase voltage in V from the PI current loop; ``state[phase]`` is its integral of error (A s)."""
    error = reference - current
    unclipped = kp * error + ki * state[phase]
    state[phase] = _integrate_conditionally(state[phase], error, period, unclipped, voltage_limit)
    return saturate(unclipped, voltage_limit)


@njit(cache=True, inline="always")
def pid_step(error: float, velocity: float, state: np.ndarray, kp: float, ki: float, kd: float,
             period: float, force_limit: float) -> float:
    """PID force in N before saturation: ``Kp e + Ki ∫e − Kd v`` (derivative on the measured velocity).

    ``state[0]`` is ∫e (m s); ``velocity`` the filtered velocity estimate (m/s). The caller
    saturates the result at ``force_limit``; the integrator already knows it.
    """
    unclipped = kp * error + ki * state[0] - kd * velocity
    state[0] = _integrate_conditionally(state[0], error, period, unclipped, force_limit)
    return unclipped


@njit(cache=True, inline="always")
def speed_pi_step(reference: float, velocity: float, state: np.ndarray, kp: float, ki: float,
                  setpoint_weight: float, period: float, force_limit: float) -> float:
    """PI speed-loop force in N before saturation: ``Kp (b r − v) + Ki ∫(r − v)``, velocities in m/s.

    ``setpoint_weight`` b = 0 is the I-P form: the reference acts through the integrator only, so a
    step gives no overshoot while the proportional term still rejects force ripple. ``state[0]`` is ∫e (m).
    """
    error = reference - velocity
    unclipped = kp * (setpoint_weight * reference - velocity) + ki * state[0]
    state[0] = _integrate_conditionally(state[0], error, period, unclipped, force_limit)
    return unclipped


@njit(cache=True, inline="always")
def rst_output(R: np.ndarray, S: np.ndarray, T: np.ndarray, reference_history: np.ndarray,
               output_history: np.ndarray, own_output_history: np.ndarray) -> float:
    """Unsaturated RST output u(t) in the anti-windup form with A0 = q^d.

    Histories (d+1,) hold the newest first: ``reference_history[i]`` = u_c(t−i),
    ``output_history[i]`` = y(t−i), ``own_output_history[i]`` = w(t−i) (index 0 unused).
    """
    u = 0.0
    for i in range(R.shape[0]):
        u += T[i] * reference_history[i] - S[i] * output_history[i]
        if i > 0:
            u -= R[i] * own_output_history[i]
    if not math.isfinite(u):
        return 0.0
    return u
