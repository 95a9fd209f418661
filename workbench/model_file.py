"""Plant-and-effects model files (TOML), read by ``workbench simulate --model`` (docs/model-file.md).

::

    [axes.x]                 # any AxisParameters field, SI units; unspecified fields keep defaults
    moving_mass_kg = 1.6
    viscous_friction_N_s_per_m = 12.0

    [[effects]]              # one table per effect, parameters as in the effect catalogue
    name = "coulomb_friction"
    axis = "x"
    Fc_N = 2.5
"""
from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from workbench.effects import Effect
from workbench.parameters import AxisParameters, TableParameters, default_table

__all__ = ["read_model"]

_AXIS_FIELDS = {f.name for f in dataclasses.fields(AxisParameters)} - {"name"}


def read_model(path: Path) -> tuple[TableParameters, tuple[Effect, ...]]:
    """The table parameters and effects of the model file at ``path``; ValueError says what is wrong."""
    try:
        with open(path, "rb") as stream:
            document = tomllib.load(stream)
    except FileNotFoundError:
        raise ValueError(f"--model: no file {str(path)!r}") from None
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"--model: {path} is not valid TOML: {error}") from None
    unknown = set(document) - {"axes", "effects"}
    if unknown:
        raise ValueError(f"--model: unknown sections {sorted(unknown)}; accepted: axes, effects")
    table = default_table()
    for name, values in document.get("axes", {}).items():
        if name not in ("x", "y") or not isinstance(values, dict):
            raise ValueError(f"--model: [axes.{name}] must be axes.x or axes.y tables")
        bad = set(values) - _AXIS_FIELDS
        if bad:
            raise ValueError(f"--model: [axes.{name}] has unknown fields {sorted(bad)}; accepted: {sorted(_AXIS_FIELDS)}")
        table = table.with_axis(dataclasses.replace(table.axis(name), **values))
    effects = []
    for entry in document.get("effects", []):
        entry = dict(entry)
        name = entry.pop("name", None)
        axis = entry.pop("axis", "x")
        effects.append(Effect(name, entry, axis))
    return table, tuple(effects)
