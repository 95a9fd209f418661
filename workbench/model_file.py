"""Plant-and-effects model files (TOML), read by ``workbench simulate --model`` (docs/model-file.md).

::

    [axes.x]                 # any AxisParameters field, SI units; unspecified fields keep defaults
    moving_mass_kg = 1.6
    viscous_friction_N_s_per_m = 12.0

    [[effects]]              # one table per effect, parameters as in the effect catalogue
    name = "coulomb_friction"
    axis = "x"
    Fc_N = 2.5

A generic axis (not this table, :mod:`workbench.generic_axis`) is one ``[axes.x]`` or ``[axes.y]`` table
with ``kind = "generic"`` and any :class:`~workbench.generic_axis.GenericAxis` field, and an optional
``[experiment]`` table (``name``, ``duration_s`` and any
:class:`~workbench.generic_axis.GenericExperiment` field)::

    [axes.x]
    kind = "generic"
    mass_kg = 3.0
    viscous_N_s_per_m = 20.0
    command_gain = 0.5
    force_lag_s = 0.5e-3
    rate_hz = 2000.0
    controller = "pid+ff"

    [experiment]
    name = "moves"
    duration_s = 12.0
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from workbench.effects import Effect
from workbench.generic_axis import GENERIC_EXPERIMENTS, GenericAxis, GenericExperiment
from workbench.parameters import AxisParameters, TableParameters, default_table

__all__ = ["read_model", "read_model_file", "ModelFile", "generic_model_toml"]

_AXIS_FIELDS = {f.name for f in dataclasses.fields(AxisParameters)} - {"name"}
_GENERIC_FIELDS = {f.name for f in dataclasses.fields(GenericAxis)}
_EXPERIMENT_FIELDS = {f.name for f in dataclasses.fields(GenericExperiment)}


@dataclass(frozen=True)
class ModelFile:
    """What a model file describes: the table (``generic`` None) or one generic axis.

    For a generic axis: ``generic`` the axis, ``generic_axis`` its name (x or y), ``experiment`` and
    ``duration_s`` from ``[experiment]`` (None where the file leaves them to the command line).
    """

    table: TableParameters | None
    effects: tuple
    generic: GenericAxis | None = None
    generic_axis: str = "x"
    experiment: str | None = None
    duration_s: float | None = None
    experiment_settings: GenericExperiment = GenericExperiment()


def read_model(path: Path) -> tuple[TableParameters, tuple[Effect, ...]]:
    """The table parameters and effects of the model file at ``path``; ValueError says what is wrong.

    A generic-axis file is refused here; :func:`read_model_file` reads both kinds."""
    model = read_model_file(path)
    if model.generic is not None:
        raise ValueError(f"--model: {path} describes a generic axis, not the table")
    return model.table, model.effects


def read_model_file(path: Path) -> ModelFile:
    """The model file at ``path``, table or generic axis; ValueError says what is wrong."""
    try:
        with open(path, "rb") as stream:
            document = tomllib.load(stream)
    except FileNotFoundError:
        raise ValueError(f"--model: no file {str(path)!r}") from None
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"--model: {path} is not valid TOML: {error}") from None
    axes = document.get("axes", {})
    if not isinstance(axes, dict):
        raise ValueError("--model: axes must be a table of axes.x / axes.y tables")
    generic = [name for name, values in axes.items() if isinstance(values, dict) and "kind" in values]
    if generic:
        return _read_generic(path, document, axes)
    unknown = set(document) - {"axes", "effects"}
    if unknown:
        raise ValueError(f"--model: unknown sections {sorted(unknown)}; accepted: axes, effects")
    table = default_table()
    for name, values in axes.items():
        if name not in ("x", "y") or not isinstance(values, dict):
            raise ValueError(f"--model: [axes.{name}] must be axes.x or axes.y tables")
        bad = set(values) - _AXIS_FIELDS
        if bad:
            raise ValueError(f"--model: [axes.{name}] has unknown fields {sorted(bad)}; accepted: {sorted(_AXIS_FIELDS)}")
        table = table.with_axis(dataclasses.replace(table.axis(name), **values))
    return ModelFile(table=table, effects=_effects(document))


def _effects(document: dict) -> tuple:
    effects = []
    entries = document.get("effects", [])
    if not isinstance(entries, list):
        raise ValueError("--model: effects must be [[effects]] tables")
    for entry in entries:
        entry = dict(entry)
        name = entry.pop("name", None)
        axis = entry.pop("axis", "x")
        effects.append(Effect(name, entry, axis))
    return tuple(effects)


def _read_generic(path, document: dict, axes: dict) -> ModelFile:
    unknown = set(document) - {"axes", "effects", "experiment"}
    if unknown:
        raise ValueError(f"--model: unknown sections {sorted(unknown)}; accepted for a generic axis: axes, effects, experiment")
    if len(axes) != 1:
        raise ValueError(f"--model: a generic model has exactly one axis table, got {sorted(axes)}")
    (name, values), = axes.items()
    if name not in ("x", "y") or not isinstance(values, dict):
        raise ValueError(f"--model: [axes.{name}] must be axes.x or axes.y")
    values = dict(values)
    kind = values.pop("kind")
    if kind != "generic":
        raise ValueError(f"--model: [axes.{name}] kind must be \"generic\" (or absent for the table), got {kind!r}")
    bad = set(values) - _GENERIC_FIELDS
    if bad:
        raise ValueError(f"--model: [axes.{name}] has unknown fields {sorted(bad)}; accepted: {sorted(_GENERIC_FIELDS)}")
    axis = GenericAxis(**values)
    experiment = dict(document.get("experiment", {}))
    experiment_name = experiment.pop("name", None)
    if experiment_name is not None and experiment_name not in GENERIC_EXPERIMENTS:
        raise ValueError(f"--model: [experiment] name must be one of {', '.join(GENERIC_EXPERIMENTS)}, got {experiment_name!r}")
    duration = experiment.pop("duration_s", None)
    if duration is not None and not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"--model: [experiment] duration_s must be a number of seconds > 0, got {duration!r}")
    bad = set(experiment) - _EXPERIMENT_FIELDS
    if bad:
        raise ValueError(f"--model: [experiment] has unknown fields {sorted(bad)}; accepted: name, duration_s, "
                         f"{', '.join(sorted(_EXPERIMENT_FIELDS))}")
    effects = _effects(document)
    foreign = [effect.name for effect in effects if effect.axis != name]
    if foreign:
        raise ValueError(f"--model: effects {foreign} act on another axis than the generic axis {name}")
    return ModelFile(table=None, effects=effects, generic=axis, generic_axis=name, experiment=experiment_name,
                     duration_s=None if duration is None else float(duration),
                     experiment_settings=GenericExperiment(**experiment))


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(float(value)) if isinstance(value, float) else repr(value)


def generic_model_toml(axis: GenericAxis, *, axis_name: str = "x", effects=(), experiment: str | None = None,
                       duration_s: float | None = None,
                       experiment_settings: GenericExperiment | None = None) -> str:
    """The model-file text of a generic axis (unset gains stay unset), its effects and experiment."""
    lines = [f"[axes.{axis_name}]", 'kind = "generic"']
    for key, value in dataclasses.asdict(axis).items():
        if value is not None:
            lines.append(f"{key} = {_toml_value(value)}")
    if experiment is not None or duration_s is not None or experiment_settings is not None:
        lines += ["", "[experiment]"]
        if experiment is not None:
            lines.append(f"name = {_toml_value(experiment)}")
        if duration_s is not None:
            lines.append(f"duration_s = {_toml_value(float(duration_s))}")
        for key, value in dataclasses.asdict(experiment_settings or GenericExperiment()).items():
            lines.append(f"{key} = {_toml_value(value)}")
    for effect in effects:
        lines += ["", "[[effects]]", f"name = {_toml_value(effect.name)}", f"axis = {_toml_value(effect.axis)}"]
        for key, value in effect.parameters.items():
            lines.append(f"{key} = {_toml_value(float(value))}")
    return "\n".join(lines) + "\n"
