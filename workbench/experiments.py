"""The paper's experiments as named, parameterised references for both axes (the physics brief §8, §10, see docs/parameters.md)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["EXPERIMENTS", "ExperimentSettings", "Reference", "build_reference", "default_duration"]

EXPERIMENTS = ("square", "line-square", "circle", "line-sine", "s-curve", "speed-step", "prbs")

_DEFAULT_DURATION_S = {"square": 9.0, "line-square": 9.0, "circle": 6.0, "line-sine": 6.0,
                       "s-curve": 6.0, "speed-step": 1.0, "prbs": 10.0}


@dataclass(frozen=True)
class ExperimentSettings:
    """Shape of every reference (SI). Defaults are this project's documented choices."""

    square_step_m: float = 20e-3
    square_half_period_s: float = 1.5
    square_symmetric: bool = False
    sine_amplitude_m: float = 10e-3
    sine_frequency_hz: float = 0.5
    #: 21 mm, not 20: just past the segment boundary at 20 mm the 5 A limit caps the force below the
    #: 15 N disturbance (docs/parameters.md), and no controller can hold it there
    s_curve_distance_m: float = 21e-3
    s_curve_move_s: float = 0.5
    s_curve_start_s: float = 3.5
    s_curve_startup_step: bool = True
    s_curve_dwell_s: float = 1.0
    speed_step_m_s: float = 50e-3
    prbs_amplitude_m: float = 0.5e-3
    prbs_hold_s: float = 20e-3


@dataclass(frozen=True)
class Reference:
    """Per-axis references on the position-loop grid: positions (2, N) in m, velocities (2, N) in m/s.

    ``loop`` is ``"position"`` or ``"speed"`` (the velocity step runs under the PI speed loop).
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    loop: str
    step_times_s: tuple


def default_duration(experiment: str) -> float:
    """Default duration of ``experiment`` in s."""
    return _DEFAULT_DURATION_S[experiment]


def _square(t: np.ndarray, s: ExperimentSettings) -> np.ndarray:
    high = (np.floor(t / s.square_half_period_s + 1e-9) % 2) == 0
    low = -s.square_step_m if s.square_symmetric else 0.0
    return np.where(high, s.square_step_m, low)


def _jerk_limited_unit_move(fraction: np.ndarray) -> np.ndarray:
    """Third-order move from 0 to 1 over ``fraction`` in [0, 1].

    Jerk +j, −j, −j, +j over four equal quarters: acceleration is a triangle up then down,
    velocity a smooth bell, position an S. Integrated on a fine grid and interpolated.
    """
    grid = np.linspace(0.0, 1.0, 4001)
    jerk = np.where((grid < 0.25) | (grid >= 0.75), 1.0, -1.0)
    acceleration = np.concatenate(([0.0], np.cumsum((jerk[1:] + jerk[:-1]) / 2 * np.diff(grid))))
    velocity = np.concatenate(([0.0], np.cumsum((acceleration[1:] + acceleration[:-1]) / 2 * np.diff(grid))))
    position = np.concatenate(([0.0], np.cumsum((velocity[1:] + velocity[:-1]) / 2 * np.diff(grid))))
    return np.interp(np.clip(fraction, 0.0, 1.0), grid, position / position[-1])


def _s_curve(t: np.ndarray, s: ExperimentSettings) -> tuple[np.ndarray, list]:
    period = s.s_curve_move_s + s.s_curve_dwell_s
    position = np.zeros_like(t)
    starts = []
    start, level, direction = s.s_curve_start_s, 0.0, 1.0
    while start < t[-1] + period:
        starts.append(start)
        position = np.where(t >= start, level + direction * s.s_curve_distance_m *
                            _jerk_limited_unit_move((t - start) / s.s_curve_move_s), position)
        level += direction * s.s_curve_distance_m
        direction = -direction
        start += period
    return position, starts


def _prbs(count: int, hold: int, seed: int) -> np.ndarray:
    """±1 pseudo-random binary sequence, each level held ``hold`` samples, from ``seed``."""
    generator = np.random.default_rng(seed)
    levels = generator.integers(0, 2, size=count // hold + 1) * 2.0 - 1.0
    return np.repeat(levels, hold)[:count]


def build_reference(experiment: str, *, count: int, period_s: float, seed: int = 0,
                    settings: ExperimentSettings = ExperimentSettings()) -> Reference:
    """References of ``experiment`` for ``count`` position-loop periods of ``period_s``."""
    if experiment not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {experiment!r}; known: {', '.join(EXPERIMENTS)}")
    t = np.arange(count) * period_s
    zeros = np.zeros(count)
    omega = 2 * np.pi * settings.sine_frequency_hz
    steps: tuple = ()
    if experiment in ("square", "line-square"):
        x = y = _square(t, settings)
        steps = tuple(np.arange(0.0, t[-1] + 1e-12, settings.square_half_period_s))
    elif experiment == "circle":
        x = settings.sine_amplitude_m * np.sin(omega * t)
        y = settings.sine_amplitude_m * np.cos(omega * t)
    elif experiment == "line-sine":
        x = settings.sine_amplitude_m * np.sin(omega * t)
        y = -x
    elif experiment == "s-curve":
        x, starts = _s_curve(t, settings)
        if settings.s_curve_startup_step:
            # identification start-up: one square-wave period before the S-curve, as in the nominal state
            startup = t < 2 * settings.square_half_period_s
            x = np.where(startup, _square(t, settings), x)
        y = x
        steps = tuple(starts)
    elif experiment == "prbs":
        hold = max(1, round(settings.prbs_hold_s / period_s))
        x = settings.prbs_amplitude_m * _prbs(count, hold, seed)
        y = settings.prbs_amplitude_m * _prbs(count, hold, seed + 1)
    else:  # speed-step
        velocity = np.full(count, settings.speed_step_m_s)
        return Reference(np.vstack([zeros, zeros]), np.vstack([velocity, velocity]), "speed", (0.0,))
    return Reference(np.vstack([x, y]), np.vstack([zeros, zeros]), "position", steps)

