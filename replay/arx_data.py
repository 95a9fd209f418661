"""The identification data of one axis, rebuilt from a recording's logged signals.

The online identifier of the simulation (and the paper) fits the causal ARX model
``s(t) = −a1 s(t−1) − a2 s(t−2) + b0 f(t−1) + b1 f(t−2) + e(t)`` with s the encoder position in mm
and f the applied force command in N, from the third sample on (:mod:`workbench.identification`).
The same rows are rebuilt here from ``axis/pos`` and ``axis/force_cmd``, so a replay sees exactly
what the online identifier saw. The online settings (ρ, P(0), θ̂(0), eq. 17) come from the
recording's metadata when it has them (simulations).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.errors import InputError
from workbench.identification import zoh_double_integrator

__all__ = ["ArxData", "OnlineSettings", "arx_data", "REQUIRED_SIGNALS", "MM_PER_M"]

MM_PER_M = 1000.0
#: signals an identification replay needs, per axis
REQUIRED_SIGNALS = ("pos", "force_cmd")
PARAMETERS = ("a1", "a2", "b0", "b1")


@dataclass(frozen=True)
class OnlineSettings:
    """The online identifier's settings: ρ, P(0) = p0·I, θ̂(0) (4,), and eq. 17 (ζ, hold window,
    excitation floor in m per sample RMS over ``excitation_window`` samples)."""

    rho: float
    p0: float
    theta0: np.ndarray
    convergence_threshold: float
    convergence_hold_samples: int
    excitation_floor_m: float
    excitation_window: int


@dataclass(frozen=True)
class ArxData:
    """ARX regression rows of one axis.

    ``t_ns`` (N,) time of each row's output; ``regressors`` (N, 4) φ(t) = (−s(t−1), −s(t−2), f(t−1),
    f(t−2)); ``outputs`` (N,) s(t) in mm; ``forces`` (N,) f(t) in N; ``excited`` (N,) bool, the
    samples that count towards eq. 17. ``settings`` is None when the recording does not say how it
    was identified online; ``logged_theta`` (N, 4) the online θ̂(t) when logged; ``true_theta`` (4,)
    when known (simulations); ``period_s`` the sample period.
    """

    axis: str
    t_ns: np.ndarray
    regressors: np.ndarray
    outputs: np.ndarray
    forces: np.ndarray
    excited: np.ndarray
    period_s: float
    settings: OnlineSettings | None
    logged_theta: np.ndarray | None
    true_theta: np.ndarray | None

    @property
    def t_s(self) -> np.ndarray:
        return self.t_ns / 1e9


def _online_settings(metadata: dict, axis: str, period_s: float) -> OnlineSettings | None:
    adaptive = metadata.get("controllers", {}).get(f"adaptive_{axis}")
    if not isinstance(adaptive, dict):
        return None
    try:
        theta0 = zoh_double_integrator(adaptive["mass_guess_kg"], adaptive["friction_guess_N_s_per_m"], period_s)
        return OnlineSettings(rho=float(adaptive["rho"]), p0=float(adaptive["p0"]), theta0=theta0,
                              convergence_threshold=float(adaptive["convergence_threshold"]),
                              convergence_hold_samples=int(adaptive["convergence_hold_samples"]),
                              excitation_floor_m=float(adaptive["excitation_floor_m"]),
                              excitation_window=int(adaptive["excitation_window"]))
    except (KeyError, TypeError, ValueError):
        return None


def excitation_flags(position_m: np.ndarray, floor_m: float, window: int) -> np.ndarray:
    """Per sample: is the RMS of the position increments over the last ``window`` samples above
    ``floor_m``? (N,) bool; the first two samples never are."""
    increments = np.r_[0.0, np.diff(position_m * MM_PER_M)] ** 2
    sums = np.convolve(increments, np.ones(window))[: increments.size]
    excited = np.sqrt(np.maximum(sums, 0.0) / window) > floor_m * MM_PER_M
    excited[:2] = False
    return excited


def arx_data(recording, axis: str) -> ArxData:
    """The ARX rows of ``axis`` (``"x"`` or ``"y"``) of ``recording``.

    Raises :class:`InputError` naming the missing signals when the recording lacks what
    identification needs.
    """
    keys = [f"{axis}/{name}" for name in REQUIRED_SIGNALS]
    channel = next((c for c in recording.channels.values() if all(k in c.signals for k in keys)), None)
    if channel is None:
        present = sorted({key for c in recording.channels.values() for key in c.signals if key.startswith(f"{axis}/")})
        missing = [k for k in keys if k not in present]
        raise InputError(f"the recording has no channel with {' and '.join(keys)} (missing: {', '.join(missing) or 'on one channel'}); "
                         f"identification replay needs them on one time base. Signals of axis {axis}: "
                         f"{', '.join(present) or 'none'}")
    if channel.t_ns.size < 10:
        raise InputError(f"{channel.name} has {channel.t_ns.size} samples; identification needs at least 10")
    position = np.asarray(channel[f"{axis}/pos"], dtype=float)
    force = np.asarray(channel[f"{axis}/force_cmd"], dtype=float)
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(force))):
        raise InputError(f"{axis}/pos or {axis}/force_cmd holds NaN or inf; identification needs finite signals")
    period_s = float(np.median(np.diff(channel.t_ns))) / 1e9
    y = position * MM_PER_M
    regressors = np.column_stack([-y[1:-1], -y[:-2], force[1:-1], force[:-2]])
    settings = _online_settings(recording.metadata, axis, period_s)
    if settings is not None:
        excited = excitation_flags(position, settings.excitation_floor_m, settings.excitation_window)
    else:
        excited = excitation_flags(position, 1e-6, 20)
    logged = None
    adaptation = recording.channels.get(f"{axis}/adaptation")
    if adaptation is not None and all(f"{axis}/{p}" in adaptation.signals for p in PARAMETERS) \
            and np.array_equal(adaptation.t_ns, channel.t_ns):
        logged = np.column_stack([adaptation[f"{axis}/{p}"] for p in PARAMETERS])[2:]
    true_theta = recording.metadata.get("true_theta", {}).get(axis)
    return ArxData(axis=axis, t_ns=channel.t_ns[2:], regressors=np.ascontiguousarray(regressors), outputs=y[2:].copy(),
                   forces=force[2:].copy(), excited=excited[2:], period_s=period_s, settings=settings,
                   logged_theta=logged, true_theta=None if true_theta is None else np.asarray(true_theta, dtype=float))
