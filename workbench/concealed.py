"""Recordings in which a catalogue effect is present but concealed, for blind tests of the diagnosis.

Each case is a short run (10–15 s) in which the closed loop absorbs the effect: its size is chosen from
the nominal run's force command (a target share of the RMS force command), and halved (up to six
times) until the RMS difference it makes in the true position (runs without quantisation) is
below the position noise; the truth says whether that was reached (``hidden``). It then shows in the
force command only. A ``command_delay`` is a whole number of samples (at least one: a shorter delay
belongs to the nominal model). A spec is drawn again (plant, experiment; up to :data:`_DRAWS` times)
when its effects could not be hidden at half their target share or more, and the best draw is kept. Cases vary the plant (mass, viscous friction, command gain, force lag), the controller
(PID, PID + feed-forward), the rate (500 Hz … 10 kHz), the axis (x, y) and the experiment, mix one to
three effects, and add physics outside the catalogue (a flexible mode, drifting friction); null cases
have no catalogue effect (some with the outside physics).

``mass_change`` and ``force_gain`` cannot be told from the nominal plant of a foreign axis, so they are
run on this table (:func:`workbench.simulation.simulate`) and come with ``sim_recording``, the same run
(same seed and experiment) without the effect, the ``--sim`` of the diagnosis; the experiment is drawn again
(up to ten times) until that nominal run holds its reference within 2 mm after the start-up (under the
adaptive controller a circle can burst: the guard's redesign leaves a loop that oscillates at the force
limit, and such a run is no working simulation of the experiment). The foreign axes' effects are run on the
table too, alone at two sizes, against ``--sim`` as well (a command delay there under PID: a whole sample under
the adaptive controller bursts in the run without noise its share is measured on). Every effect's share is
measured, not assumed: the RMS of the effect's own force along the run (in the units of the force
command; :func:`_direct_forces`; a delay's along the run without noise) over the RMS force command. (The difference of the force command
between runs with and without the effect is no measure: the quantised encoder makes the two runs' noise
responses part, and a 0.3 % load then "changes" the command by 70 %.) Each effect also says how much of its
force the nominal model or one other catalogue term explains on the run (``stand_in_r2``,
:func:`_stand_in_r2`): from :data:`INDISTINCT_R2` on, the experiment cannot tell the effect apart, whatever the
method (a spring on a single sine, a load in one-way motion).

:func:`generate_cases` returns :class:`ConcealedCase` values; :func:`blind` strips a recording of its
truth (true signals, effects, true values) before it is handed to a diagnosis.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from workbench.effects import FORCE_EFFECTS, FORCE_SCALED_PARAMETERS, Effect, force_along
from workbench.generic_axis import GenericAxis, GenericExperiment, GenericSettings, simulate_generic
from workbench.recording import Channel, Recording

__all__ = ["TruthEffect", "ConcealedCase", "CaseSpec", "case_specs", "build_case", "generate_cases", "blind",
           "TRUTH_SIGNALS", "GENERIC_EFFECTS", "TABLE_EFFECTS", "INDISTINCT_R2"]

#: Effects a foreign axis can show without a reference simulation; the table's runs add the other two.
GENERIC_EFFECTS = ("coulomb_friction", "stribeck_friction", "force_ripple", "load_force", "position_spring",
                   "step_disturbance", "command_delay")
TABLE_EFFECTS = ("mass_change", "force_gain")
#: Signals a real recording does not have; :func:`blind` removes them.
TRUTH_SIGNALS = ("pos_true", "vel_true", "force_true", "disturbance")
_BLIND_METADATA_DROPPED = ("effects", "true_values", "true_theta", "generic_axis", "position_noise_m", "table",
                           "controllers", "force_limit_N")
_TARGET_SHARES = (0.04, 0.08, 0.15, 0.3)
_MORE_SHARES = (0.1, 0.2)
_TABLE_SHARES = (0.08, 0.2)
_HIDE_ATTEMPTS = 6
_DRAWS = 3
#: the loop's start-up, s: a circle's reference starts at its radius, so the error is judged after it
_START_UP_S = 0.5
#: a delay's run without noise whose force command's RMS is this many times the run's has burst (a limit cycle)
_BURST_RATIO = 2.0
#: of the run's peak speed: slower, a sample is at rest (settling), where a friction holds any force up to its level
_MOVING_SHARE_OF_PEAK = 0.02
#: a stand-in that explains this fraction of an effect's force power or more cannot be told from it: the variance
#: inflation 1 / (1 − R²) is then 10 or more, the usual mark of severe collinearity
INDISTINCT_R2 = 0.9


@dataclass(frozen=True)
class TruthEffect:
    """One effect of a case: its parameters, its measured share of the RMS force command and the RMS
    difference it makes in the true position (m)."""

    name: str
    axis: str
    parameters: dict
    share: float
    position_rms_m: float
    hidden: bool
    #: the largest fraction of the power of the effect's force that the nominal model or one other catalogue term
    #: explains (:func:`_stand_in_r2`, on the run without noise): from :data:`INDISTINCT_R2` on no method can tell
    #: the effect from it
    stand_in_r2: float
    #: the force-like parameters (Fc_N, Fs_N, amplitude_N, F_N, k_N_per_m) divided by the axis's command
    #: gain: what a diagnosis in the units of the force command can recover on a foreign axis
    command_units: dict = dataclasses.field(default_factory=dict)


@dataclass(frozen=True)
class ConcealedCase:
    """A recording, its ``--sim`` reference (or None) and the truth."""

    name: str
    kind: str                 # "generic" or "table"
    axis: str
    recording: Recording
    sim_recording: Recording | None
    truth: tuple
    outside_physics: tuple    # names of the physics outside the catalogue in the recording
    position_noise_m: float
    travel_m: float
    period_s: float
    force_cmd_rms: float
    model_toml: str | None    # the generic axis as a model file (docs/model-file.md), None for the table
    description: dict

    @property
    def null(self) -> bool:
        return not self.truth

    def truth_json(self) -> dict:
        """The truth as plain JSON values (``truth.json`` of the generator script)."""
        return {"name": self.name, "kind": self.kind, "axis": self.axis, "null": self.null,
                "effects": [dataclasses.asdict(effect) for effect in self.truth],
                "outside_physics": list(self.outside_physics), "position_noise_m": self.position_noise_m,
                "travel_m": self.travel_m, "period_s": self.period_s, "force_cmd_rms": self.force_cmd_rms,
                "description": self.description}


@dataclass(frozen=True)
class CaseSpec:
    """How to build one case: the effects to conceal (names and target shares) and a seed."""

    name: str
    kind: str
    effects: tuple            # effect names
    target_shares: tuple
    seed: int
    outside: tuple = ()       # "flex_mode", "friction_drift" (generic only)
    axis: str = "x"


def blind(recording: Recording) -> Recording:
    """``recording`` without its truth: the true signals, the effects and true values in the metadata."""
    channels = {}
    for name, channel in recording.channels.items():
        keep = {key: values for key, values in channel.signals.items() if key.split("/", 1)[-1] not in TRUTH_SIGNALS}
        channels[name] = Channel(name, channel.t_ns, keep, {key: channel.units[key] for key in keep})
    metadata = {key: value for key, value in recording.metadata.items() if key not in _BLIND_METADATA_DROPPED}
    return Recording(channels=channels, events=recording.events, metadata=metadata)


def case_specs(seed: int = 0) -> list:
    """The standard case list: every catalogue effect alone at six sizes, mixes of two and three, 24 null
    cases (half of the generic ones with outside physics), and the foreign axes' effects alone on the table
    at two sizes (diagnosed against --sim, as the table's own two are)."""
    rng = np.random.default_rng(seed)
    specs = []
    index = 0

    def add(kind, effects, shares, outside=(), axis=None):
        nonlocal index
        name = f"{index:03d}-{kind}-" + ("+".join(effects) if effects else "null") + ("-outside" if outside else "")
        specs.append(CaseSpec(name, kind, tuple(effects), tuple(shares), seed * 100_000 + index, tuple(outside),
                              axis or ("x", "y")[index % 2]))
        index += 1

    outside_options = (("flex_mode",), ("friction_drift",), ("flex_mode", "friction_drift"))
    for effect in GENERIC_EFFECTS:
        for level, share in enumerate(_TARGET_SHARES):
            add("generic", (effect,), (share,), outside_options[level % 3] if level % 2 else ())
    for effect in TABLE_EFFECTS:
        for share in _TARGET_SHARES:
            add("table", (effect,), (share,))
    for number in range(12):
        size = 2 if number < 8 else 3
        chosen = tuple(rng.choice(GENERIC_EFFECTS, size=size, replace=False))
        shares = tuple(float(rng.choice(_TARGET_SHARES[1:])) for _ in chosen)
        add("generic", chosen, shares, outside_options[number % 3] if number % 2 else ())
    for number, (table_effect, other) in enumerate((("mass_change", "coulomb_friction"), ("force_gain", "force_ripple"),
                                                    ("mass_change", "load_force"), ("force_gain", "coulomb_friction"))):
        add("table", (table_effect, other), (0.15, 0.15))
    for number in range(20):
        add("generic", (), (), outside_options[number % 3] if number % 2 else ())
    for number in range(4):
        add("table", (), ())
    for level, share in enumerate(_MORE_SHARES):  # more sizes (appended: the cases above keep their seeds)
        for effect in GENERIC_EFFECTS:
            add("generic", (effect,), (share,), outside_options[level] if level % 2 else ())
        for effect in TABLE_EFFECTS:
            add("table", (effect,), (share,))
    for share in _TABLE_SHARES:  # the foreign axes' effects on the table too, against --sim (appended)
        for effect in GENERIC_EFFECTS:
            add("table", (effect,), (share,))
    return specs


def generate_cases(seed: int = 0, *, specs=None) -> list:
    """Every case of :func:`case_specs` (or of ``specs``), built."""
    return [build_case(spec) for spec in (case_specs(seed) if specs is None else specs)]


# ---------------------------------------------------------------------------------------------- generic


def _generic_plant(rng, outside: tuple):
    mass = float(np.exp(rng.uniform(np.log(0.5), np.log(20.0))))
    viscous = float(rng.uniform(2.0, 30.0) * math.sqrt(mass / 2.0))
    command_gain = float(np.exp(rng.uniform(np.log(0.2), np.log(5.0))))
    lag = float(rng.choice((0.0, 0.2e-3, 0.5e-3, 1e-3)))
    rate = float(rng.choice((500.0, 1000.0, 2000.0, 4000.0, 5000.0, 10_000.0)))
    controller = str(rng.choice(("pid", "pid+ff")))
    noise = float(rng.uniform(0.2e-6, 1.0e-6))
    resolution = float(rng.choice((0.1e-6, 0.5e-6, 1e-6)))
    fields = dict(mass_kg=mass, viscous_N_s_per_m=viscous, command_gain=command_gain, force_lag_s=lag, rate_hz=rate,
                  controller=controller, encoder_resolution_m=resolution, position_noise_m=noise)
    if "flex_mode" in outside:
        fields.update(flex_mass_kg=float(mass * rng.uniform(0.05, 0.2)), flex_frequency_hz=float(rng.uniform(60, 150)),
                      flex_damping_ratio=float(rng.uniform(0.02, 0.08)))
    if "friction_drift" in outside:
        fields.update(friction_drift=float(rng.choice((-1, 1)) * rng.uniform(0.2, 0.4)))
    return GenericAxis(**fields)


def _generic_experiment(rng) -> tuple:
    experiment = str(rng.choice(("moves", "moves", "moves-one-way", "prbs", "sine")))
    distance = float(rng.uniform(5e-3, 12e-3) if experiment == "moves-one-way" else rng.uniform(10e-3, 40e-3))
    settings = GenericExperiment(distance_m=distance, move_s=float(rng.uniform(0.2, 0.5)),
                                 dwell_s=float(rng.uniform(0.15, 0.4)),
                                 prbs_amplitude_m=float(rng.uniform(0.05e-3, 0.2e-3)),
                                 sine_frequency_hz=float(rng.uniform(0.5, 1.5)))
    duration = float(rng.choice((10.0, 12.0, 15.0)))
    return experiment, settings, duration


def _in_command_units(effect: Effect, command_gain: float) -> dict:
    return {key: (value / command_gain if key in FORCE_SCALED_PARAMETERS else value) for key, value in effect.parameters.items()}


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def _effect_for(name: str, share: float, axis: str, nominal: Channel, prefix: str, gain: float, period: float,
                duration: float, rng, force_rate_rms: float = 0.0) -> Effect:
    """The effect ``name`` sized for ``share`` of the nominal run's RMS force command (in N: × ``gain``);
    a delay from ``force_rate_rms``, the RMS rate of change of the force command without noise (N/s)."""
    force = _rms(nominal[f"{prefix}/force_cmd"]) * gain
    position = nominal[f"{prefix}/pos_true"]
    velocity = nominal[f"{prefix}/vel_true"]
    moving = max(float(np.mean(np.abs(velocity) > 1e-4)), 0.05)
    low, high = float(position.min()), float(position.max())
    travel = max(high - low, 1e-3)
    if name == "coulomb_friction":
        return Effect(name, {"Fc_N": share * force / math.sqrt(moving)}, axis)
    if name == "stribeck_friction":
        fc = 0.7 * share * force / math.sqrt(moving)
        return Effect(name, {"Fc_N": fc, "Fs_N": fc * float(rng.uniform(1.5, 2.5)),
                             "vs_m_s": float(rng.uniform(0.1, 0.3)) * max(_rms(velocity), 1e-3)}, axis)
    if name == "force_ripple":
        period_m = float(min(rng.uniform(1e-3, 8e-3), travel / 3))
        return Effect(name, {"period_m": period_m, "amplitude_N": share * force * math.sqrt(2.0),
                             "phase_rad": float(rng.uniform(0, 2 * math.pi))}, axis)
    if name == "load_force":
        return Effect(name, {"F_N": float(rng.choice((-1, 1))) * share * force}, axis)
    if name == "position_spring":
        x0 = low + float(rng.uniform(0.2, 0.8)) * travel
        return Effect(name, {"k_N_per_m": share * force / max(_rms(position - x0), 1e-4), "x0_m": x0}, axis)
    if name == "step_disturbance":
        fraction = float(rng.uniform(0.35, 0.65))
        return Effect(name, {"F_N": float(rng.choice((-1, 1))) * share * force / math.sqrt(1 - fraction),
                             "t_s": fraction * duration}, axis)
    if name == "command_delay":
        # F(t − d) − F(t) ≈ −d·dF/dt; whole samples: a shorter delay belongs to the nominal model (the hold's half sample)
        samples = max(round(share * _rms(nominal[f"{prefix}/force_cmd"]) / max(force_rate_rms, 1e-12) / period), 1)
        return Effect(name, {"delay_s": float(min(samples, 200)) * period}, axis)
    raise ValueError(f"no concealed form for effect {name!r}")


def _force_rate_rms(run, axis: str) -> float:
    """N/s: the RMS rate of change of the nominal run's force command without noise (a delay's size comes from it)."""
    silent = run([], quantized=False, noisy=False).channel(f"{axis}/position_loop")
    return _rms(np.gradient(silent[f"{axis}/force_cmd"], silent.t_s))


def _scaled(effect: Effect, factor: float, period: float) -> Effect:
    """``effect`` made smaller by ``factor`` (a delay stays a whole number of samples, at least one)."""
    keys = {"coulomb_friction": ("Fc_N",), "stribeck_friction": ("Fc_N", "Fs_N"), "force_ripple": ("amplitude_N",),
            "load_force": ("F_N",), "position_spring": ("k_N_per_m",), "step_disturbance": ("F_N",),
            "mass_change": ("dM_kg",)}
    parameters = dict(effect.parameters)
    if effect.name == "force_gain":
        parameters["gain"] = 1.0 + (parameters["gain"] - 1.0) * factor
    elif effect.name == "command_delay":
        parameters["delay_s"] = max(int(round(parameters["delay_s"] / period) * factor), 1) * period
    else:
        for key in keys[effect.name]:
            parameters[key] *= factor
    return Effect(effect.name, parameters, effect.axis)


_FRICTION = ("coulomb_friction", "stribeck_friction")


def _direct_forces(effects: list, channel: Channel, axis: str, command_gain: float) -> list:
    """Each effect's own force along the run, in the units of the force command (N / command gain), (N,) each.

    The force effects' forces (the friction from the simulator's recorded disturbance, which holds its stick
    phases); ``mass_change`` dM·a; ``force_gain`` (gain − 1) times the drive force; ``command_delay`` the
    drive force it shifts, F(t − delay) − F(t) (zero-order hold on the recording's grid).
    """
    t = channel.t_s - channel.t_s[0]
    x, v = channel[f"{axis}/pos_true"], channel[f"{axis}/vel_true"]
    command = channel[f"{axis}/force_cmd"]
    forces = []
    for effect in effects:
        p = effect.parameters
        if effect.name in _FRICTION:
            force = None  # below: what the disturbance holds besides the other force effects
        elif effect.name in FORCE_EFFECTS:
            force = force_along(effect.name, p, x, v, t, np.sign(v))
        elif effect.name == "mass_change":
            force = -p["dM_kg"] * np.gradient(v, t)
        elif effect.name == "force_gain":
            force = (p["gain"] - 1.0) * command_gain * command
        elif effect.name == "command_delay":
            period = float(np.median(np.diff(t)))
            source = np.clip(np.floor((t - p["delay_s"]) / period + 1e-9).astype(int), 0, t.size - 1)
            force = command_gain * (command[source] - command)
        else:
            raise ValueError(f"no direct force for effect {effect.name!r}")
        forces.append(force)
    frictions = [i for i, e in enumerate(effects) if e.name in _FRICTION]
    if frictions:
        others = sum((forces[i] for i, e in enumerate(effects) if e.name in FORCE_EFFECTS and e.name not in _FRICTION),
                     np.zeros_like(x))
        friction = channel[f"{axis}/disturbance"] - others
        levels = []
        for i in frictions:  # two frictions share the recorded friction in proportion to their sliding levels
            levels.append(np.abs(force_along(effects[i].name, effects[i].parameters, x, v, t, np.ones_like(v))))
        total = np.maximum(sum(levels), 1e-300)
        for i, level in zip(frictions, levels):
            forces[i] = friction * level / total
    return [force / command_gain for force in forces]


def _measure(run, effects: list, axis: str, full: Recording, command_gain: float) -> list:
    """(share, position RMS m) of each effect: the RMS of its own force along ``full`` over the RMS force
    command of ``full``, and the RMS difference it makes in the true position, both runs without
    quantisation (with it, two runs part at the first different encoder count and their difference says
    nothing about the effect). A delay's force is taken from a run without noise either: shifted, the
    loop's answer to the noise would be credited to the delay."""
    channel = full.channel(f"{axis}/position_loop")
    reference_rms = max(_rms(channel[f"{axis}/force_cmd"]), 1e-12)
    forces = _direct_forces(effects, channel, axis, command_gain)
    if any(e.name == "command_delay" for e in effects):
        silent = run(effects, quantized=False, noisy=False).channel(f"{axis}/position_loop")
        if not _rms(silent[f"{axis}/force_cmd"]) < _BURST_RATIO * reference_rms:
            # the delay's loop is so marginal that without the noise it bursts into a limit cycle at the force limit,
            # its force command many times the run's (blind seed 6 case 100 on the table: 234×, the position within
            # microns of the reference): the shift there is no measure of the run's
            raise _Unstable
        silent_forces = _direct_forces(effects, silent, axis, command_gain)
        forces = [s if e.name == "command_delay" else f for e, f, s in zip(effects, forces, silent_forces)]
    shares = [_rms(force) / reference_rms for force in forces]
    exact = run(effects, quantized=False).channel(f"{axis}/position_loop")[f"{axis}/pos_true"]
    positions = []
    for index in range(len(effects)):
        other = run(effects[:index] + effects[index + 1:], quantized=False)
        positions.append(_rms(exact - other.channel(f"{axis}/position_loop")[f"{axis}/pos_true"]))
    return list(zip(shares, positions))


def _stand_in_r2s(run, effects: list, axis: str, full: Recording, command_gain: float, against_sim: bool) -> list:
    """Each effect's :func:`_stand_in_r2` on the run without noise or quantisation (the true signals of the noisy
    run ``full`` hold the loop's answer to the noise, whose acceleration would swamp the mass's column), in the
    band the recording shows (:func:`_shown_band_hz`); ``against_sim``: the nominal model is the simulation's."""
    silent = run(effects, quantized=False, noisy=False).channel(f"{axis}/position_loop")
    forces = _direct_forces(effects, silent, axis, command_gain)
    command = silent[f"{axis}/force_cmd"]
    band = _shown_band_hz(command, full.channel(f"{axis}/position_loop")[f"{axis}/force_cmd"], silent.t_s)
    return [_stand_in_r2(e.name, force, silent, axis, against_sim, band) for e, force in zip(effects, forces)]


def _shown_band_hz(silent: np.ndarray, noisy: np.ndarray, t_s: np.ndarray) -> float | None:
    """Hz: the band a recording shows of its force command, up to the highest frequency at which the command
    outweighs the loop's answer to the noise and quantisation (``noisy`` − ``silent``, the force commands of the
    runs with and without them; Welch spectra in 1 Hz bins); None when that is the top bin."""
    from scipy.signal import welch

    rate = 1.0 / float(np.median(np.diff(t_s)))
    segment = min(silent.size, int(rate))
    frequencies, signal = welch(silent, fs=rate, nperseg=segment)
    _, noise = welch(noisy - silent, fs=rate, nperseg=segment)
    shown = np.nonzero(signal > noise)[0]
    if not shown.size or shown[-1] == frequencies.size - 1:
        return None
    return float(max(frequencies[shown[-1]], frequencies[1]))


def _stand_ins(channel: Channel, axis: str, against_sim: bool) -> tuple:
    """(the nominal model's columns, {catalogue term: its columns}) on the run's true signals, (N, k) each: on a
    foreign axis the refitted mass, viscous friction and lag (a, v and the force command's rate dF/dt: a lag τ
    takes τ·dF/dt from the force, as a delay does); against --sim none (the simulation's model is known), and a
    mass change (a), a force gain (F) and a command delay (dF/dt) are terms there."""
    t = channel.t_s - channel.t_s[0]
    x, v = channel[f"{axis}/pos_true"], channel[f"{axis}/vel_true"]
    a = np.gradient(v, t)
    command = channel[f"{axis}/force_cmd"]
    command_rate = np.gradient(command, t)
    ones = np.ones_like(x)
    terms = {"load_force": ones[:, None], "coulomb_friction": np.sign(v)[:, None],
             "position_spring": np.column_stack([x, ones])}
    if not against_sim:
        return np.column_stack([a, v, command_rate]), terms
    terms |= {"mass_change": a[:, None], "force_gain": command[:, None], "command_delay": command_rate[:, None]}
    return np.empty((x.size, 0)), terms


#: a term that holds ``name`` as a limit is no stand-in for it (a spring far off is a load)
_HOLDS_AS_LIMIT = {"load_force": ("position_spring",)}


def _stand_in_r2(name: str, force: np.ndarray, channel: Channel, axis: str, against_sim: bool,
                 band_hz: float | None = None) -> float:
    """The largest fraction of the power of the effect ``name``'s own force ``force`` (N,) that a stand-in
    explains: a least-squares fit by the nominal model's columns alone or with one other catalogue term's
    (:func:`_stand_ins`), where a friction is one of the two on the moving samples only (the rests count as
    explained); the force and every column low-passed at ``band_hz`` (zero phase) where given. A spring on a
    single sine is a mass and a load; a Coulomb friction in one-way motion a load; a delay on a foreign axis the
    nominal lag: each about 1."""
    nominal, terms = _stand_ins(channel, axis, against_sim)
    speed = np.abs(channel[f"{axis}/vel_true"])
    moving = speed > _MOVING_SHARE_OF_PEAK * speed.max()
    if band_hz is not None:
        from scipy.signal import butter, sosfiltfilt

        rate = 1.0 / float(np.median(np.diff(channel.t_s)))
        low_pass = butter(4, band_hz, fs=rate, output="sos")
        force = sosfiltfilt(low_pass, force)
        nominal = sosfiltfilt(low_pass, nominal, axis=0) if nominal.shape[1] else nominal
        terms = {key: sosfiltfilt(low_pass, columns, axis=0) for key, columns in terms.items()}
    power = float(np.sum(np.square(force)))
    least = power
    for other, columns in [(None, np.empty((force.size, 0)))] + list(terms.items()):
        if other == name or other in _HOLDS_AS_LIMIT.get(name, ()):
            continue
        rows = moving if {name, other} & set(_FRICTION) else np.ones_like(moving)
        design = np.column_stack([nominal, columns])[rows]
        residual = force[rows]
        if design.shape[1]:
            residual = residual - design @ np.linalg.lstsq(design, residual, rcond=None)[0]
        least = min(least, float(np.sum(np.square(residual))))
    return 1.0 - least / power if power > 0 else 0.0


def _holds(recording: Recording, axis: str, within_m: float) -> bool:
    """The loop kept the position error finite and, after its start-up (:data:`_START_UP_S`; a circle's
    reference starts at its radius, away from the table at rest), within ``within_m`` (m) of the reference."""
    channel = recording.channel(f"{axis}/position_loop")
    error = np.abs(channel[f"{axis}/ref"] - channel[f"{axis}/pos_true"])
    started = np.asarray(channel.t_s) >= channel.t_s[0] + _START_UP_S
    return bool(np.all(np.isfinite(error)) and np.max(error[started], initial=0.0) < within_m)


class _Unstable(Exception):
    """A draw whose loop diverges with its effects, however much they are shrunk."""


def _conceal(run, effects: list, axis: str, noise: float, command_gain: float, period: float) -> tuple:
    """Shrink every effect that shows in the position by more than ``noise`` (RMS), or all of them while
    the loop does not hold the reference, a few times at most; :class:`_Unstable` when the loop then still
    diverges (a delay of one sample can be too much for a loop of little phase margin)."""
    for _ in range(_HIDE_ATTEMPTS):
        full = run(effects)
        if not _holds(full, axis, 2e-3):  # within 2 mm: the loop holds the reference
            effects = [_scaled(e, 0.5, period) for e in effects]
            continue
        contributions = _measure(run, effects, axis, full, command_gain)
        loud = [i for i, (_, position) in enumerate(contributions) if position >= 0.9 * noise]
        if not loud:
            return effects, full, contributions
        effects = [_scaled(e, 0.5, period) if i in loud else e for i, e in enumerate(effects)]
    full = run(effects)
    if not _holds(full, axis, 1.0):  # far outside any travel here: the loop ran away
        raise _Unstable
    return effects, full, _measure(run, effects, axis, full, command_gain)


def _draw_generic(spec: CaseSpec, rng) -> ConcealedCase:
    from workbench.model_file import generic_model_toml

    axis_name = spec.axis
    for _ in range(10):  # a plant whose nominal loop is stable and does not saturate
        axis = _generic_plant(rng, spec.outside)
        experiment, experiment_settings, duration = _generic_experiment(rng)
        if experiment == "moves-one-way" and "position_spring" in spec.effects:
            experiment = "moves"

        def run(effects, quantized=True, noisy=True, axis=axis, experiment=experiment,
                experiment_settings=experiment_settings, duration=duration):
            plant = dataclasses.replace(axis, encoder_resolution_m=axis.encoder_resolution_m if quantized else 0.0,
                                        position_noise_m=axis.position_noise_m if noisy else 0.0)
            return simulate_generic(plant, GenericSettings(experiment=experiment, duration_s=duration, axis=axis_name,
                                                          effects=tuple(effects), seed=spec.seed,
                                                          experiment_settings=experiment_settings))
        nominal = run([])
        channel = nominal.channel(f"{axis_name}/position_loop")
        if _holds(nominal, axis_name, 2e-3):
            break
    else:
        raise RuntimeError(f"case {spec.name}: no stable plant drawn")
    prefix = axis_name
    force_rate_rms = _force_rate_rms(run, axis_name) if "command_delay" in spec.effects else 0.0
    effects = [_effect_for(name, share, axis_name, channel, prefix, axis.command_gain, axis.period_s, duration, rng,
                           force_rate_rms) for name, share in zip(spec.effects, spec.target_shares)]
    full, contributions = nominal, []
    if effects:
        effects, full, contributions = _conceal(run, effects, axis_name, axis.position_noise_m, axis.command_gain,
                                                axis.period_s)
        stand_in = _stand_in_r2s(run, effects, axis_name, full, axis.command_gain, against_sim=False)
        contributions = [(share, position, r2) for (share, position), r2 in zip(contributions, stand_in)]
    full_channel = full.channel(f"{axis_name}/position_loop")
    truth = tuple(TruthEffect(e.name, e.axis, dict(e.parameters), float(share), float(position),
                              bool(position < axis.position_noise_m), float(r2),
                              _in_command_units(e, axis.command_gain))
                  for e, (share, position, r2) in zip(effects, contributions))
    position = full_channel[f"{axis_name}/pos_true"]
    return ConcealedCase(
        name=spec.name, kind="generic", axis=axis_name, recording=full, sim_recording=None, truth=truth,
        outside_physics=spec.outside, position_noise_m=axis.position_noise_m,
        travel_m=float(position.max() - position.min()), period_s=axis.period_s,
        force_cmd_rms=_rms(full_channel[f"{axis_name}/force_cmd"]),
        model_toml=generic_model_toml(axis, axis_name=axis_name, effects=effects, experiment=experiment,
                                      duration_s=duration, experiment_settings=experiment_settings),
        description={"experiment": experiment, "duration_s": duration, "rate_hz": axis.rate_hz,
                     "controller": axis.controller, "mass_kg": axis.mass_kg,
                     "viscous_N_s_per_m": axis.viscous_N_s_per_m, "command_gain": axis.command_gain,
                     "force_lag_s": axis.force_lag_s, "flex_mass_kg": axis.flex_mass_kg,
                     "friction_drift": axis.friction_drift})


# ---------------------------------------------------------------------------------------------- table


def _draw_table(spec: CaseSpec, rng) -> ConcealedCase:
    from workbench.experiments import ExperimentSettings
    from workbench.parameters import default_table
    from workbench.simulation import SimulationSettings, simulate

    axis_name = spec.axis
    table = default_table()
    mass = table.axis(axis_name).moving_mass_kg
    for _ in range(10):  # an experiment whose nominal loop holds the reference: the --sim is a working run
        experiment = str(rng.choice(("circle", "s-curve", "prbs")))
        controller = str(rng.choice(("pid", "adaptive")))
        if "command_delay" in spec.effects:
            # a whole sample's delay under the adaptive controller, its poles placed for the plant without it, bursts
            # into a limit cycle in the run without noise its share is measured on (all three draws of seeds 0 and 1
            # case 107, by a first form of the check in _measure)
            controller = "pid"
        duration = float(rng.choice((10.0, 12.0)))
        noise = float(rng.uniform(0.3e-6, 1.0e-6))
        experiment_settings = ExperimentSettings(
            sine_amplitude_m=float(rng.uniform(5e-3, 15e-3)), sine_frequency_hz=float(rng.uniform(0.3, 0.8)),
            s_curve_distance_m=float(rng.uniform(5e-3, 20e-3)), s_curve_move_s=float(rng.uniform(0.5, 0.9)),
            s_curve_start_s=2.0, s_curve_startup_step=False, prbs_amplitude_m=float(rng.uniform(0.2e-3, 0.5e-3)))

        def run(effects, quantized=True, noisy=True, seed=spec.seed, experiment=experiment, controller=controller,
                duration=duration, noise=noise, experiment_settings=experiment_settings):
            return simulate(SimulationSettings(experiment=experiment, controller=controller, duration_s=duration,
                                               effects=tuple(effects), seed=seed, position_noise_m=noise if noisy else 0.0,
                                               quantize=quantized, experiment_settings=experiment_settings))
        nominal = run([])
        if _holds(nominal, axis_name, 2e-3):
            break
    else:
        raise RuntimeError(f"case {spec.name}: no experiment drawn whose nominal loop holds")
    channel = nominal.channel(f"{axis_name}/position_loop")
    force = _rms(channel[f"{axis_name}/force_cmd"])
    acceleration_force = mass * _rms(np.gradient(channel[f"{axis_name}/vel_true"], channel.t_s))
    force_rate_rms = _force_rate_rms(run, axis_name) if "command_delay" in spec.effects else 0.0
    effects = []
    for name, share in zip(spec.effects, spec.target_shares):
        if name == "mass_change":
            # dM·a is the force the extra mass asks for: share × the RMS force command
            dM = float(rng.choice((-1, 1))) * share * force / max(acceleration_force, 1e-9) * mass
            effects.append(Effect(name, {"dM_kg": dM}, axis_name))
        elif name == "force_gain":
            effects.append(Effect(name, {"gain": 1.0 + float(rng.choice((-1, 1))) * share}, axis_name))
        else:
            effects.append(_effect_for(name, share, axis_name, channel, axis_name, 1.0, 1e-3, duration, rng,
                                       force_rate_rms))
    for i, effect in enumerate(effects):  # a lighter table would not stay > 0
        if effect.name == "mass_change" and effect.value("dM_kg") < -0.5 * mass:
            effects[i] = Effect("mass_change", {"dM_kg": -0.5 * mass}, axis_name)
    sim = nominal
    full, contributions = nominal, []
    if effects:
        effects, full, contributions = _conceal(run, effects, axis_name, noise, 1.0, 1e-3)
        stand_in = _stand_in_r2s(run, effects, axis_name, full, 1.0, against_sim=True)
        contributions = [(share, position, r2) for (share, position), r2 in zip(contributions, stand_in)]
    elif spec.seed % 2:
        full = run([], seed=spec.seed + 50_000)  # a null whose noise differs from its --sim
    full_channel = full.channel(f"{axis_name}/position_loop")
    truth = tuple(TruthEffect(e.name, e.axis, dict(e.parameters), float(share), float(position), bool(position < noise),
                              float(r2), dict(e.parameters))
                  for e, (share, position, r2) in zip(effects, contributions))
    position = full_channel[f"{axis_name}/pos_true"]
    return ConcealedCase(
        name=spec.name, kind="table", axis=axis_name, recording=full, sim_recording=sim, truth=truth,
        outside_physics=(), position_noise_m=noise, travel_m=float(position.max() - position.min()), period_s=1e-3,
        force_cmd_rms=_rms(full_channel[f"{axis_name}/force_cmd"]), model_toml=None,
        description={"experiment": experiment, "controller": controller, "duration_s": duration, "rate_hz": 1000.0,
                     "sim_seed_differs": bool(not effects and spec.seed % 2)})


def _concealment(case: ConcealedCase, spec: CaseSpec) -> float:
    """How well a draw conceals its effects: the least share kept of its target (0 for an effect left visible)."""
    return min((effect.share / target if effect.hidden else 0.0) for effect, target in zip(case.truth, spec.target_shares))


def build_case(spec: CaseSpec) -> ConcealedCase:
    """The case ``spec`` describes (deterministic: the same spec gives the same case)."""
    if spec.kind not in ("generic", "table"):
        raise ValueError(f"case kind must be 'generic' or 'table', got {spec.kind!r}")
    draw = _draw_generic if spec.kind == "generic" else _draw_table
    rng = np.random.default_rng(spec.seed)
    best, best_score = None, -1.0
    for _ in range(_DRAWS if spec.effects else 1):
        try:
            case = draw(spec, rng)
        except _Unstable:
            continue
        score = _concealment(case, spec) if spec.effects else 1.0
        if score > best_score:
            best, best_score = case, score
        if best_score >= 0.5:
            break
    if best is None:
        raise RuntimeError(f"case {spec.name}: in {_DRAWS} draws the loop diverged with its effects")
    return best
