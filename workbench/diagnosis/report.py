"""The result of a diagnosis (:class:`Diagnosis`), its augmented model file, and the report's numbers made JSON-ready."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Diagnosis:
    """The result of :func:`diagnose`: ``report`` (JSON-compatible), the residuals before and after
    (``residuals``: name -> (t s, residual N) on the held-out rows and the training rows) and the
    augmented model (:meth:`model_toml`)."""

    report: dict
    axis: str
    nominal_axis: dict
    model_effects: tuple
    residuals: dict
    notes: tuple = ()
    generic_rate_hz: float | None = None

    def model_toml(self) -> str:
        """The augmented model file (docs/model-file.md): the nominal mass and viscous friction of the axis
        and every accepted effect (ambiguous terms as chosen, with a comment). A foreign axis (not this
        table) becomes a generic axis in the units of its force command (``command_gain = 1``) at its rate."""
        lines = ["# augmented model written by workbench diagnose (docs/diagnosis.md)"]
        lines += [f"# {note}" for note in self.notes]
        lines.append(f"[axes.{self.axis}]")
        if self.generic_rate_hz is not None:
            lines += ['kind = "generic"', f"mass_kg = {_toml_number(self.nominal_axis['moving_mass_kg'])}",
                      f"viscous_N_s_per_m = {_toml_number(self.nominal_axis['viscous_friction_N_s_per_m'])}",
                      "command_gain = 1.0", f"rate_hz = {_toml_number(self.generic_rate_hz)}"]
        for key, value in ({} if self.generic_rate_hz is not None else self.nominal_axis).items():
            lines.append(f"{key} = {_toml_number(value)}")
        for effect in self.model_effects:
            lines.append("")
            if effect.get("comment"):
                lines.append(f"# {effect['comment']}")
            lines.append("[[effects]]")
            lines.append(f'name = "{effect["id"]}"')
            lines.append(f'axis = "{self.axis}"')
            for key, value in effect["parameters"].items():
                lines.append(f"{key} = {_toml_number(value)}")
        return "\n".join(lines) + "\n"


def _toml_number(value: float) -> str:
    return repr(float(value))


def _nominal_report(info, coefficients, covariance, names, data, paired=False, sim_lag=None) -> tuple:
    """(the report's ``nominal``, the nominal axis's mass and viscous friction); ``sim_lag``, where the nominal
    lag was sized on the simulation's rows, its jerk coefficient (N·s³/m: the mass times the lag)."""
    errors = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    if paired:
        report = {"source": "simulation metadata; the simulation's own residual subtracted sample by sample",
                  "moving_mass_kg": info["mass"], "viscous_friction_N_s_per_m": info["viscous"],
                  "force_gain": info["gain"], "lag_s": None,
                  "effects": [{"id": n, "parameters": v} for n, v in info["effects"]], "period_s": data.period_s}
        return report, {"moving_mass_kg": info["mass"], "viscous_friction_N_s_per_m": info["viscous"]}
    lag_index = names.index("lag") if "lag" in names else None
    if info is None:
        mass, viscous = float(coefficients[0]), float(coefficients[1])
        lag = float(coefficients[lag_index] / mass) if lag_index is not None else None
        report = {"source": "refitted (mass and viscous friction in the units of the force command)",
                  "moving_mass_kg": mass, "viscous_friction_N_s_per_m": viscous, "lag_s": lag,
                  "ci95": {"moving_mass_kg": [mass - 1.96 * errors[0], mass + 1.96 * errors[0]],
                           "viscous_friction_N_s_per_m": [viscous - 1.96 * errors[1], viscous + 1.96 * errors[1]]},
                  "period_s": data.period_s}
        return report, {"moving_mass_kg": mass, "viscous_friction_N_s_per_m": viscous}
    lag = float((coefficients[lag_index] if lag_index is not None else sim_lag) / info["mass"])
    report = {"source": "simulation metadata", "moving_mass_kg": info["mass"],
              "viscous_friction_N_s_per_m": info["viscous"], "force_gain": info["gain"], "lag_s": lag,
              "effects": [{"id": n, "parameters": v} for n, v in info["effects"]], "period_s": data.period_s}
    return report, {"moving_mass_kg": info["mass"], "viscous_friction_N_s_per_m": info["viscous"]}


def _model_parameters(name: str, values: dict) -> dict:
    """Parameters as the simulator accepts them (signs folded into the phase, bounds respected)."""
    values = dict(values)
    if name == "force_ripple" and values["amplitude_N"] < 0:
        values["amplitude_N"] = -values["amplitude_N"]
        values["phase_rad"] += math.pi
    if name in ("coulomb_friction", "stribeck_friction"):
        values["Fc_N"] = max(values["Fc_N"], 0.0)
    if name == "stribeck_friction":
        values["Fs_N"] = max(values["Fs_N"], values["Fc_N"])
    if name == "position_spring":
        values["k_N_per_m"] = max(values["k_N_per_m"], 0.0)
    if name == "command_delay":
        values["delay_s"] = max(values["delay_s"], 0.0)
    if name == "step_disturbance":
        values["t_s"] = max(values["t_s"], 0.0)
    if name == "force_gain":
        values["gain"] = max(values["gain"], 1e-6)
    return values


def _clean(value):
    """JSON-compatible: numpy scalars to floats, NaN to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


#: the parameters an effect's force scales with
_LEVELS = ("Fc_N", "Fs_N", "amplitude_N", "F_N", "k_N_per_m", "dM_kg", "delay_s", "gain")
#: parameters that are a level or a size (:func:`_size_of`): a check may not reverse them
_SIZE_PARAMETERS = ("Fc_N", "Fs_N", "vs_m_s", "amplitude_N", "period_m", "F_N", "k_N_per_m", "dM_kg", "delay_s", "gain")


def _size_of(key: str, value: float) -> float:
    """A parameter's size: gain − 1 for a gain, else the value."""
    return value - 1.0 if key == "gain" else value


def _by_occurrence(effects: list) -> dict:
    """``{(id, n): effect}`` in order, n counting the effects of the same id before it (two ripples, say)."""
    keyed, counts = {}, {}
    for effect in effects:
        counts[effect["id"]] = counts.get(effect["id"], -1) + 1
        keyed[(effect["id"], counts[effect["id"]])] = effect
    return keyed


def _model_at(model_effects: tuple, values: dict, dropped=()) -> list:
    """``model_effects`` with the parameters of its own effects (no comment: the reported ones, in order) set to
    ``values`` (``{(id, n): {name: value}}``, :func:`_by_occurrence`'s keys), those of ``dropped`` left out."""
    own = _by_occurrence([e for e in model_effects if "comment" not in e])
    key_of = {id(effect): key for key, effect in own.items()}
    model = []
    for effect in model_effects:
        key = key_of.get(id(effect))
        if key in dropped:
            continue
        if key in values:
            effect = effect | {"parameters": _model_parameters(effect["id"], values[key])}
        model.append(effect)
    return model


def _difference(values: dict, other: dict) -> dict:
    """``values`` − ``other`` for each parameter of ``values``, a phase's difference wrapped into [−π, π)."""
    difference = {k: values[k] - other[k] for k in values}
    if "phase_rad" in difference:
        difference["phase_rad"] = (difference["phase_rad"] + math.pi) % (2 * math.pi) - math.pi
    return difference


def _joined_with_shift(intervals: dict, shift: dict) -> dict:
    """``intervals`` (``{name: [low, high]}``) each joined with itself moved by ``shift[name]``: they hold both."""
    return {k: [min(low, low + shift[k]), max(high, high + shift[k])] for k, (low, high) in intervals.items()}


def _with_effects(diagnosis: Diagnosis, entries: dict, values: dict, dropped: list) -> Diagnosis:
    """``diagnosis`` reporting the effects ``entries`` (:func:`_by_occurrence`'s keys) but those ``dropped``, its
    model's own effects set to ``values`` (:func:`_model_at`) and without those ``dropped``."""
    diagnosis.report["effects"] = [entry for key, entry in entries.items() if key not in dropped]
    return dataclasses.replace(diagnosis, report=diagnosis.report,
                               model_effects=tuple(_model_at(diagnosis.model_effects, values, dropped)))
