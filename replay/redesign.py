"""Offline controller redesign: pole placement from an identified θ̂, its predicted behaviour and re-simulation.

The design is the online one (:func:`workbench.design.design_rst_from_theta`, the same guard):
``A R + B S = A0 Am`` with ``A = q² + a1 q + a2``, ``B = b0 q + b1`` (positions in mm, forces in N),
R = (q − 1) R' with integral action, ``T = β A0`` with β = Am(1)/B(1). Polynomials are forward-shift
coefficient arrays, highest power first; padded to deg R + 1 they are the z⁻¹ coefficients the
recording logs as ``r0..r2``, ``s0..s2``, ``t0..t2``.

What a redesign reports (:class:`Redesign`): the closed-loop poles (the roots of A R + B S, which must
be the roots of A0·Am), the predicted unit step response of the loop on the identified model
(overshoot, 2 % settling time) and its rejection of a step load force at the plant input (peak
deviation, recovery to the ±5 µm band of :data:`workbench.metrics.DISTURBANCE_BAND_M`).
:func:`simulate_identified_loop` runs the identified model in closed loop over a logged reference, with
the force limit and the anti-windup form of the online controller; :func:`resimulate_table` reruns the
recorded experiment on the simulated table with the new Am and integral action for one axis.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from workbench.design import GUARD_OK, GUARD_REASONS, design_rst_from_theta
from workbench.errors import InputError
from workbench.metrics import DISTURBANCE_BAND_M, summarize
from workbench.recording import Channel, Recording

__all__ = [
    "PAPER_AM",
    "DesignSettings",
    "GuardSettings",
    "StepResponse",
    "LoadRejection",
    "Redesign",
    "Reproduction",
    "parse_observer",
    "online_observer",
    "logged_design_settings",
    "guard_settings",
    "check_am",
    "redesign",
    "logged_rst",
    "adopted_design_samples",
    "reproduce_online",
    "simulate_identified_loop",
    "axis_metrics",
    "simulation_inputs",
    "resimulate_table",
    "match_poles",
    "guard_reason",
    "MAX_OBSERVER_DEGREE",
    "LOGGED_RST_LENGTH",
]

MM_PER_M = 1000.0
#: Table 3 of the paper: (am1, am2) per axis.
PAPER_AM = {"x": (-1.93, 0.938), "y": (-1.935, 0.938)}
#: Guard thresholds of the online loop (workbench.simulation.COMMON_FACTOR_FLOOR, STATIC_GAIN_FLOOR).
COMMON_FACTOR_FLOOR = 1e-3
STATIC_GAIN_FLOOR = 0.05
#: Largest observer degree accepted (deg R = deg A0).
MAX_OBSERVER_DEGREE = 6
#: The recording logs R, S, T with three coefficients each (r0..r2): deg R ≤ 2.
LOGGED_RST_LENGTH = 3
#: Settling band of the predicted step response, fraction of the final value.
SETTLING_BAND = 0.02
POLYNOMIALS = ("r", "s", "t")


@dataclass(frozen=True)
class DesignSettings:
    """What a design asks for: Am = 1 + am1 z⁻¹ + am2 z⁻², integral action, observer A0 (forward shift,
    monic, highest power first) and where the numbers came from (``source``, ``observer_spec``)."""

    am1: float
    am2: float
    integral: bool
    A0: np.ndarray
    observer_spec: str = "online"
    source: str = "logged"

    @property
    def Am(self) -> np.ndarray:
        return np.array([1.0, self.am1, self.am2])

    @property
    def observer_is_online(self) -> bool:
        """A0 is the online loop's q^(1 + integral)."""
        return np.array_equal(self.A0, online_observer(self.integral))


@dataclass(frozen=True)
class GuardSettings:
    """The online guard's thresholds (see :func:`workbench.design.design_rst_from_theta`)."""

    enabled: bool = True
    max_pole_radius: float = 1.01

    def arguments(self) -> tuple:
        """``(sign_reference, common_factor_floor, static_gain_floor, max_pole_radius)`` as the online loop passes them."""
        if self.enabled:
            return 1.0, COMMON_FACTOR_FLOOR, STATIC_GAIN_FLOOR, self.max_pole_radius
        return 0.0, 0.0, -1.0, math.inf


@dataclass(frozen=True)
class StepResponse:
    """Unit step of the reference through the linear loop B T / (A R + B S): static gain, overshoot in %
    of the final value, 2 % settling time and peak time in s."""

    static_gain: float
    overshoot_percent: float
    settling_time_s: float
    peak_time_s: float


@dataclass(frozen=True)
class LoadRejection:
    """Position deviation after a step load force ``load_N`` added at the plant input (the
    ``step_disturbance`` convention): B R / (A R + B S). Deviations in µm; ``recovery_time_s`` is the
    time until the deviation stays within ±``band_um`` (None if it never does)."""

    load_N: float
    peak_deviation_um: float
    peak_time_s: float
    static_deviation_um: float
    recovery_time_s: float | None
    band_um: float


@dataclass(frozen=True)
class Redesign:
    """One design from θ̂ = (a1, a2, b0, b1) (mm/N scaling) and what it predicts.

    ``R``, ``S``, ``T`` forward shift, each deg R + 1 long; ``poles`` the roots of A R + B S and
    ``desired_poles`` the roots of A0·Am (both sorted complex arrays); ``pole_mismatch`` the largest
    distance between them after matching. ``guard`` is the GUARD_* code (the polynomials are zeros and
    the predictions None unless it is GUARD_OK).
    """

    theta: np.ndarray
    settings: DesignSettings
    period_s: float
    guard: int
    R: np.ndarray
    S: np.ndarray
    T: np.ndarray
    poles: np.ndarray | None
    desired_poles: np.ndarray
    pole_mismatch: float | None
    step: StepResponse | None
    load: LoadRejection | None

    @property
    def A(self) -> np.ndarray:
        return np.array([1.0, self.theta[0], self.theta[1]])

    @property
    def B(self) -> np.ndarray:
        return np.array([self.theta[2], self.theta[3]])

    @property
    def characteristic(self) -> np.ndarray:
        """A R + B S."""
        return np.polyadd(np.polymul(self.A, self.R), np.polymul(self.B, self.S))


@dataclass(frozen=True)
class Reproduction:
    """Designs the online controller adopted (samples where the logged R, S, T changed), redesigned from
    the θ̂ logged at the same sample: how many, the largest relative difference (max |new − logged|
    over max |logged| of that sample's nine coefficients), at which time, and how many the guard refused."""

    designs: int
    max_relative_error: float
    worst_time_s: float | None
    refused: int


# settings ------------------------------------------------------------------------------------------------
def online_observer(integral: bool) -> np.ndarray:
    """The online loop's A0: q² with integral action, q without (deg R = deg A0)."""
    return np.array([1.0, 0.0, 0.0]) if integral else np.array([1.0, 0.0])


def parse_observer(text: str, *, integral: bool) -> tuple:
    """``--observer`` -> ``(A0, spec)``.

    Accepted: ``online`` (q², or q without integral action: what the online loop uses);
    ``roots:z1,z2,...`` (real numbers or complex ``a+bj`` in conjugate pairs, each |z| < 1);
    ``poly:1,c1,...,cn`` (A0's coefficients in q, highest power first, monic, roots inside the unit
    circle). The degree must be at least 2 with integral action and 1 without (causality:
    deg S ≤ deg R = deg A0), and at most :data:`MAX_OBSERVER_DEGREE`.
    """
    minimum = 2 if integral else 1
    accepted = (f"accepted: 'online', 'roots:z1,z2,...' or 'poly:1,c1,...' with degree {minimum}..{MAX_OBSERVER_DEGREE} "
                f"({'with' if integral else 'without'} integral action) and every root inside the unit circle")
    spec = text.strip()
    if spec == "online":
        return online_observer(integral), spec
    kind, colon, rest = spec.partition(":")
    if not colon or kind not in ("roots", "poly"):
        raise InputError(f"--observer {text!r}: unknown form; {accepted}")
    items = [item.strip() for item in rest.split(",") if item.strip()]
    try:
        values = [complex(item.replace(" ", "")) for item in items]
    except ValueError:
        raise InputError(f"--observer {text!r}: every item must be a number (complex as a+bj); {accepted}") from None
    if not values or not all(math.isfinite(v.real) and math.isfinite(v.imag) for v in values):
        raise InputError(f"--observer {text!r}: needs finite numbers; {accepted}")
    if kind == "roots":
        roots = np.array(values)
        coefficients = np.poly(roots)
        if np.max(np.abs(coefficients.imag)) > 1e-12 * max(1.0, np.max(np.abs(coefficients.real))):
            raise InputError(f"--observer {text!r}: complex roots must come in conjugate pairs; {accepted}")
        A0 = np.real(coefficients).astype(float)
    else:
        if any(v.imag != 0.0 for v in values):
            raise InputError(f"--observer {text!r}: poly coefficients must be real; {accepted}")
        A0 = np.array([v.real for v in values])
        if A0[0] != 1.0:
            raise InputError(f"--observer {text!r}: A0 must be monic (first coefficient 1); {accepted}")
        roots = np.roots(A0) if A0.size > 1 else np.array([])
    degree = A0.size - 1
    if not minimum <= degree <= MAX_OBSERVER_DEGREE:
        raise InputError(f"--observer {text!r}: degree {degree}; {accepted}")
    if roots.size and np.max(np.abs(roots)) >= 1.0:
        raise InputError(f"--observer {text!r}: root of modulus {np.max(np.abs(roots)):.6g} is not inside the unit circle; {accepted}")
    return A0, spec


def check_am(am1: float, am2: float) -> None:
    """Raise InputError unless Am = 1 + am1 z⁻¹ + am2 z⁻² is finite with both roots inside the unit circle
    (|am2| < 1 and |am1| < 1 + am2)."""
    if not (math.isfinite(am1) and math.isfinite(am2)):
        raise InputError(f"--am1/--am2 must be finite numbers, got {am1!r}, {am2!r}")
    if not (abs(am2) < 1.0 and abs(am1) < 1.0 + am2):
        radius = float(np.max(np.abs(np.roots([1.0, am1, am2]))))
        raise InputError(f"--am1 {am1!r} --am2 {am2!r}: Am = 1 + am1 z^-1 + am2 z^-2 has a root of modulus {radius:.6g}; "
                         f"accepted: both roots inside the unit circle, i.e. |am2| < 1 and |am1| < 1 + am2 "
                         f"(the paper's Table 3: X -1.93, 0.938; Y -1.935, 0.938)")


def _adaptive_metadata(metadata: dict, axis: str) -> dict | None:
    adaptive = metadata.get("controllers", {}).get(f"adaptive_{axis}") if isinstance(metadata.get("controllers"), dict) else None
    return adaptive if isinstance(adaptive, dict) else None


def logged_design_settings(metadata: dict, axis: str) -> DesignSettings:
    """The online design settings of ``axis`` from the recording's metadata (controllers.adaptive_<axis>),
    or the paper's Table 3 Am with integral action when the recording does not say."""
    adaptive = _adaptive_metadata(metadata, axis)
    try:
        am1, am2 = float(adaptive["am1"]), float(adaptive["am2"])
        integral = bool(adaptive.get("integral_action", True))
        source = "logged"
    except (TypeError, KeyError, ValueError):
        (am1, am2), integral, source = PAPER_AM[axis], True, "paper Table 3"
    return DesignSettings(am1=am1, am2=am2, integral=integral, A0=online_observer(integral), source=source)


def guard_settings(metadata: dict, axis: str) -> GuardSettings:
    """The online guard of ``axis`` (enabled, max_pole_radius) from the metadata, else the defaults."""
    adaptive = _adaptive_metadata(metadata, axis) or {}
    try:
        return GuardSettings(enabled=bool(adaptive.get("guard", True)),
                             max_pole_radius=float(adaptive.get("max_pole_radius", 1.01)))
    except (TypeError, ValueError):
        return GuardSettings()


# design and prediction -------------------------------------------------------------------------------------
def match_poles(poles: np.ndarray, reference: np.ndarray) -> float:
    """Largest distance between two equally long sets of complex numbers, under the best one-to-one matching."""
    from scipy.optimize import linear_sum_assignment

    distance = np.abs(np.asarray(poles)[:, None] - np.asarray(reference)[None, :])
    rows, columns = linear_sum_assignment(distance)
    return float(distance[rows, columns].max()) if rows.size else 0.0


def _response(numerator: np.ndarray, denominator: np.ndarray, count: int) -> np.ndarray:
    """Response of N(q)/D(q) (deg N ≤ deg D) to a unit step applied at sample 0."""
    from scipy.signal import lfilter

    b = np.zeros(denominator.size)
    b[denominator.size - numerator.size:] = numerator
    return lfilter(b, denominator, np.ones(count))


def _horizon(poles: np.ndarray) -> int:
    """Samples for a response to decay to 1e-6 of its slowest mode (at least 2000, at most 200 000)."""
    radius = float(np.max(np.abs(poles))) if poles.size else 0.0
    if radius <= 0.0:
        return 2000
    if radius >= 1.0:
        return 200_000
    return int(min(200_000, max(2000, math.ceil(math.log(1e-6) / math.log(radius)) * 2)))


def _step_response(B, T, characteristic, poles, period_s) -> StepResponse:
    numerator = np.polymul(B, T)
    count = _horizon(poles)
    y = _response(numerator, characteristic, count)
    final = float(np.polyval(numerator, 1.0) / np.polyval(characteristic, 1.0))
    overshoot = max(0.0, float(np.max((y - final) / final))) * 100.0 if final != 0.0 else math.nan
    outside = np.flatnonzero(np.abs(y - final) > SETTLING_BAND * abs(final))
    settling = (outside[-1] + 1) * period_s if outside.size else 0.0
    return StepResponse(static_gain=final, overshoot_percent=overshoot, settling_time_s=float(settling),
                        peak_time_s=float(np.argmax(y * np.sign(final)) * period_s))


def _load_rejection(B, R, characteristic, poles, period_s, load_N) -> LoadRejection:
    numerator = np.polymul(B, R) * load_N  # mm per step of load_N N
    count = _horizon(poles)
    deviation_um = _response(numerator, characteristic, count) * 1e3
    peak = int(np.argmax(np.abs(deviation_um)))
    static_um = float(np.polyval(numerator, 1.0) / np.polyval(characteristic, 1.0)) * 1e3
    band_um = DISTURBANCE_BAND_M * 1e6
    outside = np.flatnonzero(np.abs(deviation_um) > band_um)
    if abs(static_um) > band_um:
        recovery = None
    else:
        recovery = float((outside[-1] + 1) * period_s) if outside.size else 0.0
    return LoadRejection(load_N=float(load_N), peak_deviation_um=float(deviation_um[peak]), peak_time_s=peak * period_s,
                         static_deviation_um=static_um, recovery_time_s=recovery, band_um=band_um)


def redesign(theta, settings: DesignSettings, *, period_s: float, guard: GuardSettings = GuardSettings(),
             load_N: float = 15.0) -> Redesign:
    """Design R, S, T from θ̂ (4,) as the online loop does and predict its step and load responses."""
    theta = np.asarray(theta, dtype=float).copy()
    R, S, T, code = design_rst_from_theta(theta, settings.Am, np.asarray(settings.A0, dtype=float), settings.integral,
                                          *guard.arguments())
    desired = np.sort_complex(np.roots(np.polymul(settings.A0, settings.Am)))
    result = dict(theta=theta, settings=settings, period_s=period_s, guard=int(code), R=np.asarray(R), S=np.asarray(S),
                  T=np.asarray(T), desired_poles=desired)
    if code != GUARD_OK:
        return Redesign(poles=None, pole_mismatch=None, step=None, load=None, **result)
    A = np.array([1.0, theta[0], theta[1]])
    B = np.array([theta[2], theta[3]])
    characteristic = np.polyadd(np.polymul(A, R), np.polymul(B, S))
    poles = np.sort_complex(np.roots(characteristic))
    return Redesign(poles=poles, pole_mismatch=match_poles(poles, desired),
                    step=_step_response(B, T, characteristic, poles, period_s),
                    load=_load_rejection(B, R, characteristic, poles, period_s, load_N), **result)


# the online designs ------------------------------------------------------------------------------------------
def logged_rst(recording: Recording, axis: str) -> tuple | None:
    """``(t_ns (N,), theta (N, 4), rst (N, 9))`` from ``axis/adaptation`` (r0..r2, s0..s2, t0..t2), or None
    when the recording does not log them."""
    channel = recording.channels.get(f"{axis}/adaptation")
    names = [f"{axis}/{p}" for p in ("a1", "a2", "b0", "b1")]
    coefficients = [f"{axis}/{p}{i}" for p in POLYNOMIALS for i in range(LOGGED_RST_LENGTH)]
    if channel is None or not all(name in channel.signals for name in names + coefficients):
        return None
    theta = np.column_stack([channel[name] for name in names])
    rst = np.column_stack([channel[name] for name in coefficients])
    return channel.t_ns, theta, rst


def adopted_design_samples(rst: np.ndarray) -> np.ndarray:
    """Samples at which the logged R, S, T changed to a non-zero design (the online loop adopted one)."""
    changed = np.flatnonzero(np.any(np.diff(rst, axis=0) != 0.0, axis=1)) + 1
    return changed[np.any(rst[changed] != 0.0, axis=1)]


def _pad(polynomial: np.ndarray, length: int) -> np.ndarray:
    out = np.zeros(length)
    out[:polynomial.size] = polynomial  # z⁻¹ coefficients: the forward-shift ones, padded at the end
    return out


def reproduce_online(recording: Recording, axis: str, settings: DesignSettings, *,
                     guard: GuardSettings = GuardSettings()) -> Reproduction | None:
    """Redesign every design the online controller adopted from the θ̂ logged at that sample.

    None when the recording does not log θ̂ and R, S, T, or when deg R > 2 (the log holds three
    coefficients). With the logged Am, A0 and integral action the difference is rounding only.
    """
    logged = logged_rst(recording, axis)
    if logged is None or settings.A0.size > LOGGED_RST_LENGTH:
        return None
    t_ns, theta, rst = logged
    worst, worst_time, refused = 0.0, None, 0
    samples = adopted_design_samples(rst)
    Am, A0 = settings.Am, np.asarray(settings.A0, dtype=float)
    arguments = guard.arguments()
    for k in samples:
        R, S, T, code = design_rst_from_theta(theta[k].copy(), Am, A0, settings.integral, *arguments)
        if code != GUARD_OK:
            refused += 1
            continue
        new = np.concatenate([_pad(R, LOGGED_RST_LENGTH), _pad(S, LOGGED_RST_LENGTH), _pad(T, LOGGED_RST_LENGTH)])
        scale = np.max(np.abs(rst[k]))
        error = float(np.max(np.abs(new - rst[k])) / scale)
        if error > worst or worst_time is None:
            worst, worst_time = max(worst, error), float(t_ns[k] / 1e9)
    return Reproduction(designs=int(samples.size), max_relative_error=worst, worst_time_s=worst_time, refused=refused)


# re-simulation on the identified model ----------------------------------------------------------------------
def simulate_identified_loop(design: Redesign, reference_m: np.ndarray, *, force_limit_N: float | None = None,
                             load_N: np.ndarray | None = None) -> tuple:
    """The identified model B/A in closed loop with ``design`` over ``reference_m`` (N,).

    Deviation form (the model starts at rest at the first reference value):
    ``y(t) = −a1 y(t−1) − a2 y(t−2) + b0 (u + d)(t−1) + b1 (u + d)(t−2)`` in mm and N, d the load force
    (N,) added at the plant input. The controller is the online one in anti-windup form,
    ``A0 v = T u_c − S y + (A0 − R) u`` with ``u = sat(v)`` at ±``force_limit_N``; for A0 = q^d this is
    the kernel's ``v = T u_c − S y − (R − q^d) u``. Returns ``(position_m, force_N, saturated)``, each (N,).
    """
    if design.guard != GUARD_OK:
        raise ValueError("the design was refused by the guard: nothing to simulate")
    count = reference_m.size
    length = design.R.size
    A0 = np.zeros(length)
    A0[:design.settings.A0.size] = design.settings.A0
    R, S, T = design.R, design.S, design.T
    a1, a2, b0, b1 = design.theta
    limit = math.inf if force_limit_N is None else float(force_limit_N)
    start = reference_m[0] * MM_PER_M
    uc = reference_m * MM_PER_M - start
    d = np.zeros(count) if load_N is None else np.asarray(load_N, dtype=float)
    y = np.zeros(count)
    u = np.zeros(count)
    v = np.zeros(count)
    saturated = np.zeros(count)
    for t in range(count):
        if t >= 1:
            y[t] = -a1 * y[t - 1] + b0 * (u[t - 1] + d[t - 1])
        if t >= 2:
            y[t] += -a2 * y[t - 2] + b1 * (u[t - 2] + d[t - 2])
        value = 0.0
        for i in range(length):
            if t - i < 0:
                break
            value += T[i] * uc[t - i] - S[i] * y[t - i]
            if i > 0:
                value += (A0[i] - R[i]) * u[t - i] - A0[i] * v[t - i]
        v[t] = value
        u[t] = min(max(value, -limit), limit)
        saturated[t] = 1.0 if abs(value) > limit else 0.0
    return (y + start) / MM_PER_M, u, saturated


# metrics, side by side ------------------------------------------------------------------------------------------
def axis_metrics(metadata: dict, axis: str, t_ns: np.ndarray, reference_m: np.ndarray, position_m: np.ndarray,
                 saturated: np.ndarray) -> dict:
    """:func:`workbench.metrics.summarize` numbers of one axis from its reference, position and saturation flags
    (the same definitions for the logged run, the identified-model loop and the table re-simulation):
    ``rms_error_um``, ``steady_state_error_um``, ``overshoot_percent``, ``max_saturation_ms_per_step``,
    ``disturbance_recovery_s`` (None when the run has no step disturbance on the axis)."""
    channels = {}
    effects = [dict(e) for e in metadata.get("effects", []) if isinstance(e, dict) and e.get("axis") == axis]
    for name in ("x", "y"):
        signals = {f"{name}/ref": np.asarray(reference_m, float), f"{name}/pos": np.asarray(position_m, float),
                   f"{name}/saturated": np.asarray(saturated, float)}
        channels[f"{name}/position_loop"] = Channel(f"{name}/position_loop", t_ns, signals, {k: "1" for k in signals})
        channels[f"{name}/adaptation"] = Channel(f"{name}/adaptation", t_ns, {f"{name}/converged": np.ones(t_ns.size)},
                                                 {f"{name}/converged": "1"})
    meta = {"experiment": metadata.get("experiment", "unknown"), "controller": metadata.get("controller", "unknown"),
            "step_times_s": list(metadata.get("step_times_s", [])),
            "effects": [dict(e, axis=name) for e in effects for name in ("x", "y")]}
    summary = summarize(Recording(channels=channels, metadata=meta))["axes"][axis]
    saturation = summary.get("saturation_ms_per_step")
    return {"rms_error_um": summary["rms_error_um"], "steady_state_error_um": summary["steady_state_error_um"],
            "overshoot_percent": summary["overshoot_percent"],
            "max_saturation_ms_per_step": max(saturation) if saturation else None,
            "disturbance_recovery_s": summary.get("disturbance_recovery_s")}


# re-simulation on the simulated table -------------------------------------------------------------------------
def simulation_inputs(metadata: dict, axis: str, settings: DesignSettings) -> tuple:
    """``(SimulationSettings, TableParameters, ControllerSettings)`` that rerun the recorded simulation with
    ``settings``' Am and integral action on ``axis`` under the adaptive controller.

    Raises InputError naming the metadata the recording lacks (it is not a simulation of this workbench),
    or why the run cannot be rerun adaptively.
    """
    from workbench.simulation import RUN_METADATA_KEYS, run_from_metadata

    missing = [key for key in RUN_METADATA_KEYS if key not in metadata]
    if missing:
        raise InputError(f"re-simulating the table needs the run metadata of a simulation; the recording lacks "
                         f"{', '.join(missing)}")
    if metadata["experiment"] == "speed-step":
        raise InputError("re-simulating the table: the speed-step experiment runs under the PI speed loop, "
                         "not the position controller a redesign changes")
    try:
        simulation, table, controllers = run_from_metadata(metadata)
        adaptive = dataclasses.replace(controllers.adaptive(axis), am1=settings.am1, am2=settings.am2,
                                       integral_action=settings.integral)
        controllers = dataclasses.replace(controllers, **{f"adaptive_{axis}": adaptive})
        simulation = dataclasses.replace(simulation, controller="adaptive")
    except (TypeError, KeyError, ValueError) as error:
        raise InputError(f"re-simulating the table: the recording's run metadata cannot be rebuilt ({error})") from None
    return simulation, table, controllers


def resimulate_table(metadata: dict, axis: str, settings: DesignSettings, *, note: dict | None = None) -> Recording:
    """The recorded simulation rerun with ``settings``' Am and integral action on ``axis`` (the online loop then
    designs R, S, T from its own θ̂ with them); its metadata gains ``redesign`` (``note``)."""
    from workbench.simulation import simulate

    if not settings.observer_is_online:
        raise InputError(f"--observer {settings.observer_spec!r}: the simulated table's adaptive loop uses only the "
                         f"online observer (q² with integral action, q without); re-simulating the table needs --observer online")
    simulation, table, controllers = simulation_inputs(metadata, axis, settings)
    recording = simulate(simulation, table=table, controllers=controllers)
    extra = {"redesign": dict(note or {}, axis=axis, am1=settings.am1, am2=settings.am2, integral=settings.integral)}
    return Recording(channels=recording.channels, events=recording.events, metadata={**recording.metadata, **extra})


def guard_reason(code: int) -> str:
    """The words of a GUARD_* code."""
    return GUARD_REASONS.get(int(code), f"guard code {code}")
