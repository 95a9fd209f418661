"""Catalogue of physics effects the plant can switch on, shared by the simulator and the diagnosis.

Each effect has an id and SI parameters. Force effects act on the mover along the axis (a positive
force pushes towards +x); the others modify the plant (mass, command path, force gain).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

__all__ = ["EFFECT_PARAMETERS", "Effect", "parse_effect", "PlantModifiers", "plant_modifiers", "pack_force_effects", "effect_force",
           "FORCE_EFFECTS", "FORCE_SCALED_PARAMETERS", "force_along"]

#: effect id -> (required parameter names, optional parameter names)
EFFECT_PARAMETERS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "coulomb_friction": (("Fc_N",), ()),
    "stribeck_friction": (("Fc_N", "Fs_N", "vs_m_s"), ()),
    "force_ripple": (("period_m", "amplitude_N"), ("phase_rad",)),
    "load_force": (("F_N",), ()),
    "position_spring": (("k_N_per_m",), ("x0_m",)),
    "mass_change": (("dM_kg",), ()),
    "command_delay": (("delay_s",), ()),
    "force_gain": (("gain",), ("saturation_N",)),
    "step_disturbance": (("F_N", "t_s"), ()),
}
#: the parameters that scale with force (N, N/m, kg): in units of a force command of gain g they are 1/g of these
FORCE_SCALED_PARAMETERS = ("Fc_N", "Fs_N", "amplitude_N", "F_N", "k_N_per_m", "dM_kg")

_FORCE_KINDS = {"coulomb_friction": 1, "stribeck_friction": 2, "force_ripple": 3, "load_force": 4,
                "position_spring": 5, "step_disturbance": 6}
#: the effects that are a force on the mover (the others modify the plant)
FORCE_EFFECTS = tuple(_FORCE_KINDS)
_NON_NEGATIVE = {"Fc_N", "Fs_N", "k_N_per_m", "delay_s", "t_s", "saturation_N"}
_POSITIVE = {"vs_m_s", "period_m", "gain"}


@dataclass(frozen=True)
class Effect:
    """One effect on one axis: ``Effect("coulomb_friction", {"Fc_N": 2.0}, axis="x")``."""

    name: str
    parameters: dict = field(default_factory=dict)
    axis: str = "x"

    def __post_init__(self) -> None:
        if self.name not in EFFECT_PARAMETERS:
            raise ValueError(f"unknown effect {self.name!r}; known effects: {', '.join(EFFECT_PARAMETERS)}")
        if self.axis not in ("x", "y"):
            raise ValueError(f"effect axis must be 'x' or 'y', got {self.axis!r}")
        required, optional = EFFECT_PARAMETERS[self.name]
        unknown = set(self.parameters) - set(required) - set(optional)
        missing = set(required) - set(self.parameters)
        if unknown or missing:
            accepted = ", ".join(required + tuple(f"[{name}]" for name in optional))
            raise ValueError(f"effect {self.name} takes parameters {accepted}; "
                             f"missing {sorted(missing)}, unknown {sorted(unknown)}")
        for key, value in self.parameters.items():
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"effect {self.name}: {key} must be a finite number, got {value!r}")
            if key in _NON_NEGATIVE and value < 0:
                raise ValueError(f"effect {self.name}: {key} must be >= 0, got {value!r}")
            if key in _POSITIVE and value <= 0:
                raise ValueError(f"effect {self.name}: {key} must be > 0, got {value!r}")
        if self.name == "stribeck_friction" and self.parameters["Fs_N"] < self.parameters["Fc_N"]:
            raise ValueError("effect stribeck_friction: Fs_N (static) must be >= Fc_N (Coulomb)")

    def value(self, key: str, default: float = 0.0) -> float:
        return float(self.parameters.get(key, default))


def parse_effect(text: str, *, axis: str = "x") -> Effect:
    """Parse ``NAME:param=value,...`` (the ``--effect`` syntax) into an :class:`Effect`."""
    name, _, rest = text.partition(":")
    parameters = {}
    for item in filter(None, (part.strip() for part in rest.split(","))):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"effect parameter {item!r} must be written key=value")
        try:
            parameters[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"effect {name}: {key.strip()} must be a number, got {value!r}") from None
    return Effect(name.strip(), parameters, axis)


@dataclass(frozen=True)
class PlantModifiers:
    """The non-force effects of one axis, folded together."""

    extra_mass_kg: float = 0.0
    command_delay_s: float = 0.0
    force_gain: float = 1.0
    force_saturation_N: float = math.inf


def plant_modifiers(effects, axis: str) -> PlantModifiers:
    """Fold the mass, delay and force-gain effects of ``axis`` (several add up or multiply)."""
    mass, delay, gain, saturation = 0.0, 0.0, 1.0, math.inf
    for effect in effects:
        if effect.axis != axis:
            continue
        if effect.name == "mass_change":
            mass += effect.value("dM_kg")
        elif effect.name == "command_delay":
            delay += effect.value("delay_s")
        elif effect.name == "force_gain":
            gain *= effect.value("gain")
            if "saturation_N" in effect.parameters:
                saturation = min(saturation, effect.value("saturation_N"))
    return PlantModifiers(mass, delay, gain, saturation)


def pack_force_effects(effects, axis: str) -> np.ndarray:
    """(n, 5) float array of the force effects of ``axis``: kind code then up to four parameters."""
    rows = []
    for effect in effects:
        if effect.axis != axis or effect.name not in _FORCE_KINDS:
            continue
        v = effect.value
        parameters = {
            "coulomb_friction": (v("Fc_N"), v("Fc_N"), 1.0, 0.0),
            "stribeck_friction": (v("Fc_N"), v("Fs_N"), v("vs_m_s"), 0.0),
            "force_ripple": (v("period_m"), v("amplitude_N"), v("phase_rad"), 0.0),
            "load_force": (v("F_N"), 0.0, 0.0, 0.0),
            "position_spring": (v("k_N_per_m"), v("x0_m"), 0.0, 0.0),
            "step_disturbance": (v("F_N"), v("t_s"), 0.0, 0.0),
        }[effect.name]
        rows.append((_FORCE_KINDS[effect.name],) + parameters)
    return np.array(rows, dtype=float).reshape(len(rows), 5)


@njit(cache=True)
def effect_force(effects: np.ndarray, x: float, v: float, t: float, drive_force: float,
                 mass: float, stick_time: float) -> float:
    """Sum of the force effects at position x (m), velocity v (m/s), time t (s), in N.

    ``drive_force`` is every other force on the mover. Friction is of the Karnopp kind: it
    opposes the motion with its sliding level, and at rest it holds the mover up to its static
    level; the stick zone is regularised by ``stick_time`` (the friction that would stop the
    mover within that time, capped at the friction level), which keeps explicit integration stable.
    """
    total = 0.0
    friction_limit = 0.0
    for row in range(effects.shape[0]):
        kind = int(effects[row, 0])
        a = effects[row, 1]
        b = effects[row, 2]
        c = effects[row, 3]
        if kind == 1:
            friction_limit += a
        elif kind == 2:
            friction_limit += a + (b - a) * math.exp(-(v / c) ** 2)
        elif kind == 3:
            total += b * math.sin(2.0 * math.pi * x / a + c)
        elif kind == 4:
            total += a
        elif kind == 5:
            total -= a * (x - b)
        elif kind == 6:
            if t >= b:
                total += a
    if friction_limit > 0.0:
        stopping = -(drive_force + total + mass * v / stick_time)
        total += min(max(stopping, -friction_limit), friction_limit)
    return total


def force_along(name: str, parameters: dict, x: np.ndarray, v: np.ndarray, t: np.ndarray,
                direction: np.ndarray) -> np.ndarray:
    """The force (N) the force effect ``name`` puts on the mover along a path, (N,) like ``x``: x (m),
    v (m/s), t (s since the run's start); friction opposes ``direction`` (sign(v), or a smoothed sign) at
    its sliding level (the stick phase depends on the other forces and is the simulator's, :func:`effect_force`)."""
    p = parameters
    if name == "coulomb_friction":
        return -p["Fc_N"] * direction
    if name == "stribeck_friction":
        return -(p["Fc_N"] + (p["Fs_N"] - p["Fc_N"]) * np.exp(-(v / p["vs_m_s"]) ** 2)) * direction
    if name == "force_ripple":
        return p["amplitude_N"] * np.sin(2 * np.pi * x / p["period_m"] + p.get("phase_rad", 0.0))
    if name == "load_force":
        return np.full_like(x, p["F_N"], dtype=float)
    if name == "position_spring":
        return -p["k_N_per_m"] * (x - p.get("x0_m", 0.0))
    if name == "step_disturbance":
        return p["F_N"] * (t >= p["t_s"])
    raise ValueError(f"{name!r} is not a force effect; force effects: {', '.join(FORCE_EFFECTS)}")
