"""Physical and control parameters of the X-Y table, in SI, with every default in one place.

Numbers from the seed paper (Table 1) are marked *paper*; the rest are choices (the physics brief §1
and §10), made once here and documented in ``docs/parameters.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

__all__ = [
    "AxisParameters",
    "TableParameters",
    "PidGains",
    "SpeedLoopGains",
    "AdaptiveSettings",
    "ControllerSettings",
    "x_axis",
    "y_axis",
    "default_table",
    "default_controllers",
]


@dataclass(frozen=True)
class AxisParameters:
    """One LSRM axis: electromagnetics, mechanics, drive limits and sensing (SI units).

    Attributes
    ----------
    name : axis name, ``"x"`` or ``"y"``.
    moving_mass_kg : mass the axis accelerates; Y carries X, so Y's includes X's (paper).
    viscous_friction_N_s_per_m : B in M dv/dt = f - B v - f_l.
    pole_pitch_m : p, 12 mm (paper).
    inductance_mean_H : L_ls + L0, mean of aligned and unaligned inductance.
    inductance_swing_H : LΔ, half the aligned-to-unaligned change.
    phase_resistance_ohm : R of one phase winding.
    bus_voltage_V : DC bus; each asymmetric bridge applies a voltage in [-V_dc, +V_dc].
    current_limit_A : largest phase current reference.
    encoder_resolution_m : 0.5 µm (paper).
    travel_m : mechanical travel (paper); not enforced by the plant.
    """

    name: str
    moving_mass_kg: float
    viscous_friction_N_s_per_m: float
    inductance_mean_H: float
    inductance_swing_H: float
    pole_pitch_m: float = 12e-3
    phase_resistance_ohm: float = 1.0
    bus_voltage_V: float = 48.0
    current_limit_A: float = 5.0
    encoder_resolution_m: float = 0.5e-6
    travel_m: float = 0.12

    def __post_init__(self) -> None:
        positive = {
            "moving_mass_kg": self.moving_mass_kg,
            "inductance_swing_H": self.inductance_swing_H,
            "pole_pitch_m": self.pole_pitch_m,
            "phase_resistance_ohm": self.phase_resistance_ohm,
            "bus_voltage_V": self.bus_voltage_V,
            "current_limit_A": self.current_limit_A,
            "encoder_resolution_m": self.encoder_resolution_m,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{self.name}-axis {name} must be a finite number > 0, got {value!r}")
        if not self.viscous_friction_N_s_per_m >= 0:
            raise ValueError(
                f"{self.name}-axis viscous_friction_N_s_per_m must be >= 0, got {self.viscous_friction_N_s_per_m!r}"
            )
        if not self.inductance_mean_H > self.inductance_swing_H:
            raise ValueError(
                f"{self.name}-axis inductance_mean_H must exceed inductance_swing_H "
                f"(the unaligned inductance must stay positive), got {self.inductance_mean_H!r}"
            )

    @property
    def force_constant_N_per_A2(self) -> float:
        """c in |f_k| = c i_k² |sin α_k|: π LΔ / p, in N/A²."""
        return math.pi * self.inductance_swing_H / self.pole_pitch_m

    @property
    def force_limit_N(self) -> float:
        """Largest total force command, in N.

        One phase at the current limit at the worst point of its Table-2 segment, where
        |sin α| = sin 60°: c · i_max² · sin 60°. Everywhere on the pitch some phase can give it.
        """
        return self.force_constant_N_per_A2 * self.current_limit_A**2 * math.sin(math.pi / 3)


def x_axis() -> AxisParameters:
    """The X axis: 1.5 kg mover, 25/8 mH aligned/unaligned inductance."""
    return AxisParameters(
        name="x",
        moving_mass_kg=1.5,
        viscous_friction_N_s_per_m=10.0,
        inductance_mean_H=16.5e-3,
        inductance_swing_H=8.5e-3,
        travel_m=0.12,
    )


def y_axis() -> AxisParameters:
    """The Y axis: 2.8 kg platform carrying the 1.5 kg X axis, 34/14 mH inductance."""
    return AxisParameters(
        name="y",
        moving_mass_kg=4.3,
        viscous_friction_N_s_per_m=15.0,
        inductance_mean_H=24e-3,
        inductance_swing_H=10e-3,
        travel_m=0.17,
    )


@dataclass(frozen=True)
class TableParameters:
    """Both axes and the sensing shared by them."""

    x: AxisParameters = field(default_factory=x_axis)
    y: AxisParameters = field(default_factory=y_axis)
    position_noise_m: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position_noise_m) and self.position_noise_m >= 0):
            raise ValueError(f"position_noise_m must be >= 0, got {self.position_noise_m!r}")

    def axis(self, name: str) -> AxisParameters:
        """The axis called ``name`` (``"x"`` or ``"y"``)."""
        if name not in ("x", "y"):
            raise ValueError(f"axis must be 'x' or 'y', got {name!r}")
        return self.x if name == "x" else self.y

    def with_axis(self, axis: AxisParameters) -> "TableParameters":
        """A copy with ``axis`` replacing the axis of the same name."""
        return replace(self, **{axis.name: axis})


def default_table() -> TableParameters:
    """The paper's table with this project's defaults for what the paper does not give."""
    return TableParameters()


@dataclass(frozen=True)
class PidGains:
    """Discrete PID of the position loop: force = Kp e + Ki ∫e + Kd de/dt (SI: N/m, N/(m s), N s/m).

    The derivative acts on the measured position through a first-order filter of time constant
    ``derivative_filter_s``; the integrator is clamped while the force command saturates
    (conditional integration).
    """

    kp_N_per_m: float
    ki_N_per_m_s: float
    kd_N_s_per_m: float
    derivative_filter_s: float = 0.5e-3


@dataclass(frozen=True)
class SpeedLoopGains:
    """PI speed loop: force = Kvp (b v_ref − v) + Kvi ∫(v_ref − v) (N s/m, N/m); b = 0 is the I-P form.

    Defaults place both closed-loop poles at −ω with ω = 5.83 / 0.15 s (98 % of a critically damped
    step in 0.15 s): Kvp = 2 M ω − B, Kvi = M ω².
    """

    kvp_N_s_per_m: float
    kvi_N_per_m: float
    setpoint_weight: float = 0.0
    velocity_filter_s: float = 2e-3


@dataclass(frozen=True)
class AdaptiveSettings:
    """Online identification and adaptive pole placement for one axis (paper's mm scaling).

    Attributes
    ----------
    am1, am2 : desired closed-loop poles Am = 1 + am1 z⁻¹ + am2 z⁻² (paper Table 3).
    rho : RLS forgetting factor, in (0, 1].
    p0 : P(0) = p0 · I, for positions in mm and forces in N.
    mass_guess_kg, friction_guess_N_s_per_m : rough model whose ZOH discretisation is θ̂(0).
    convergence_threshold : ζ of eq. 17, largest relative change of any parameter per sample.
    convergence_hold_samples : excited samples in a row that must satisfy eq. 17.
    excitation_floor_m : RMS position increment per sample over ``excitation_window``
        above which the axis counts as excited.
    excitation_window : samples in the excitation measure.
    integral_action : R = (1 - z⁻¹) R' (eqs. 29-31).
    bumpless_decay : per-sample decay of the offset that keeps the force continuous at the switch.
    guard : refuse designs from ill-conditioned estimates (switch off only to show why it is there).
    max_pole_radius : the guard refuses estimates whose A has a root beyond this radius.
    """

    am1: float
    am2: float
    rho: float = 0.99
    p0: float = 20.0
    mass_guess_kg: float = 3.0
    friction_guess_N_s_per_m: float = 10.0
    convergence_threshold: float = 0.01
    convergence_hold_samples: int = 50
    excitation_floor_m: float = 1e-6
    excitation_window: int = 20
    integral_action: bool = True
    bumpless_decay: float = 0.98
    guard: bool = True
    max_pole_radius: float = 1.01

    def __post_init__(self) -> None:
        if not (0.0 < self.rho <= 1.0):
            raise ValueError(f"rho must be in (0, 1], got {self.rho!r}")
        if not self.p0 > 0:
            raise ValueError(f"p0 must be > 0, got {self.p0!r}")
        if not self.mass_guess_kg > 0:
            raise ValueError(f"mass_guess_kg must be > 0, got {self.mass_guess_kg!r}")
        if not self.convergence_threshold > 0:
            raise ValueError(f"convergence_threshold must be > 0, got {self.convergence_threshold!r}")
        if self.convergence_hold_samples < 1 or self.excitation_window < 1:
            raise ValueError("convergence_hold_samples and excitation_window must be >= 1")
        if not (0.0 <= self.bumpless_decay < 1.0):
            raise ValueError(f"bumpless_decay must be in [0, 1), got {self.bumpless_decay!r}")


@dataclass(frozen=True)
class ControllerSettings:
    """Gains of every loop of both axes. The PID is tuned once for all experiments."""

    pid_x: PidGains = PidGains(kp_N_per_m=2.0e4, ki_N_per_m_s=2.0e4, kd_N_s_per_m=150.0)
    pid_y: PidGains = PidGains(kp_N_per_m=5.0e4, ki_N_per_m_s=5.0e4, kd_N_s_per_m=500.0)
    speed_x: SpeedLoopGains = SpeedLoopGains(kvp_N_s_per_m=106.6, kvi_N_per_m=2267.0)
    speed_y: SpeedLoopGains = SpeedLoopGains(kvp_N_s_per_m=319.3, kvi_N_per_m=6499.0)
    adaptive_x: AdaptiveSettings = AdaptiveSettings(am1=-1.93, am2=0.938, mass_guess_kg=3.0)
    adaptive_y: AdaptiveSettings = AdaptiveSettings(am1=-1.935, am2=0.938, mass_guess_kg=8.0)
    current_loop_bandwidth_rad_s: float = 2 * math.pi * 1000.0
    current_loop_damping: float = 0.7
    position_period_s: float = 1e-3
    current_period_s: float = 1e-4

    def pid(self, axis: str) -> PidGains:
        return self.pid_x if axis == "x" else self.pid_y

    def speed(self, axis: str) -> SpeedLoopGains:
        return self.speed_x if axis == "x" else self.speed_y

    def adaptive(self, axis: str) -> AdaptiveSettings:
        return self.adaptive_x if axis == "x" else self.adaptive_y


def default_controllers() -> ControllerSettings:
    """The controller settings every experiment uses unless told otherwise."""
    return ControllerSettings()
