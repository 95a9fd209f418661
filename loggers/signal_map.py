"""Import maps: which source column or expression of source variables is which canonical signal, in which unit.

A map file is TOML (the format is in ``docs/import.md``)::

    [time]
    source = "t"
    unit = "s"

    [signals]
    "x/pos" = { source = "qm", unit = "m" }
    "x/force_cmd" = { source = "gtau * vir", unit = "N" }

A signal's value is ``scale * (source expression) + offset`` in ``unit``, converted to the canonical SI unit
of its quantity (:data:`UNIT_FACTORS` lists the conversions). Expressions are parsed with :mod:`ast` and
evaluated over numpy arrays; only names of source variables, numbers, ``+ - * / **``, unary signs,
parentheses and ``abs(...)`` are accepted. Every mistake is an :class:`~workbench.errors.InputError` that
names the map entry, what was given and what is accepted.
"""
from __future__ import annotations

import ast
import math
import operator
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.errors import InputError

__all__ = ["MapEntry", "SignalMap", "Expression", "UNIT_FACTORS", "TIME_UNITS",
           "canonical_units", "parse_expression", "evaluate", "parse_map", "read_map",
           "time_to_ns", "signal_values"]

#: Unit conversions: for each SI unit, the units accepted for it and the factor to the SI unit.
UNIT_FACTORS = {
    "m": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "nm": 1e-9},
    "m/s": {"m/s": 1.0, "mm/s": 1e-3, "um/s": 1e-6, "µm/s": 1e-6, "μm/s": 1e-6},
    "rad": {"rad": 1.0, "mrad": 1e-3, "deg": math.pi / 180.0},
    "N": {"N": 1.0, "mN": 1e-3, "kN": 1e3},
    "A": {"A": 1.0, "mA": 1e-3, "uA": 1e-6, "µA": 1e-6, "μA": 1e-6},
    "V": {"V": 1.0, "mV": 1e-3, "kV": 1e3},
}
#: Time units and their number of nanoseconds (integers, so integer time columns convert exactly).
TIME_UNITS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "µs": 1_000, "μs": 1_000, "ns": 1}

_SIGNAL_NAME = re.compile(r"[a-z][a-z0-9_]*/[a-z][a-z0-9_]*\Z")
_BACKTICK = re.compile(r"`([^`]*)`")
_TOP_KEYS = ("description", "source", "time", "signals")
_SOURCE_KEYS = ("struct",)
_ENTRY_KEYS = ("source", "scale", "offset", "unit")
_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos}
_FUNCTIONS = {"abs": np.abs}


def canonical_units() -> dict:
    """The canonical quantities and their units, ``{quantity: unit}`` (``pos`` → ``m``), from the simulation."""
    from workbench.simulation import ADAPTATION_SIGNALS, CURRENT_SIGNALS, POSITION_SIGNALS
    return dict(POSITION_SIGNALS + ADAPTATION_SIGNALS + CURRENT_SIGNALS)


@dataclass(frozen=True)
class Expression:
    """A checked source expression: its text, its syntax tree and the source variables it names."""

    text: str
    tree: ast.Expression
    names: tuple
    placeholders: dict

    @property
    def bare_name(self) -> str | None:
        """The variable's name when the expression is just one variable, else None."""
        body = self.tree.body
        if isinstance(body, ast.Name):
            return self.placeholders.get(body.id, body.id)
        return None


@dataclass(frozen=True)
class MapEntry:
    """One map entry: ``signal = scale * source + offset``, in ``unit`` before conversion to the canonical unit."""

    signal: str
    source: Expression
    scale: float = 1.0
    offset: float = 0.0
    unit: str = ""


@dataclass(frozen=True)
class SignalMap:
    """A parsed map file: the time entry, the signal entries, source options and the file's text."""

    time: MapEntry
    signals: tuple
    struct: str | None
    description: str
    text: str
    name: str

    def as_metadata(self) -> dict:
        """The map as plain JSON-compatible values (for ``Recording.metadata``)."""
        def entry(item: MapEntry) -> dict:
            return {"source": item.source.text, "scale": item.scale, "offset": item.offset, "unit": item.unit}
        return {"file": self.name, "description": self.description, "struct": self.struct,
                "time": entry(self.time), "signals": {item.signal: entry(item) for item in self.signals}}


def parse_expression(text: str, *, where: str) -> Expression:
    """Check a source expression; ``where`` names the map entry in error messages.

    A source variable whose name is not a Python identifier (``pos [mm]``) is written in backticks.
    """
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"{where}: source must be a non-empty expression string, got {text!r}")
    placeholders = {}

    def hide(match: re.Match) -> str:
        placeholder = f"_backtick_{len(placeholders)}"
        placeholders[placeholder] = match.group(1)
        return placeholder
    try:
        tree = ast.parse(_BACKTICK.sub(hide, text.strip()), mode="eval")
    except (SyntaxError, ValueError) as error:  # ValueError: a null character
        message = error.msg if isinstance(error, SyntaxError) else str(error)
        raise InputError(f"{where}: source {text!r} is not an expression ({message})") from None
    except (RecursionError, MemoryError):
        raise InputError(f"{where}: source {text[:40]!r}... is nested too deeply or too long") from None
    names = []
    functions = {id(node.func) for node in ast.walk(tree) if isinstance(node, ast.Call)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            if id(node) not in functions:
                names.append(placeholders.get(node.id, node.id))
        elif isinstance(node, ast.Call):
            if not (isinstance(node.func, ast.Name) and node.func.id in _FUNCTIONS
                    and len(node.args) == 1 and not node.keywords):
                raise InputError(f"{where}: source {text!r} calls something other than abs(x); "
                                 "accepted: variable names, numbers, + - * / **, unary -, parentheses, abs(x)")
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise InputError(f"{where}: source {text!r} holds {node.value!r}; only real numbers are accepted")
        elif not isinstance(node, (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Load)) \
                and type(node) not in _BINARY and type(node) not in _UNARY:
            raise InputError(f"{where}: source {text!r} uses {type(node).__name__}; accepted: variable names, "
                             "numbers, + - * / **, unary -, parentheses, abs(x)")
    return Expression(text=text, tree=tree, names=tuple(dict.fromkeys(names)), placeholders=placeholders)


def evaluate(expression: Expression, variables: dict):
    """Evaluate ``expression`` over ``variables`` (name → float64 array or float); numpy broadcasting applies.

    Floating-point exceptions are silent here: the caller checks that the result is finite.
    """
    missing = [name for name in expression.names if name not in variables]
    if missing:
        raise KeyError(missing[0])

    def value(node):
        if isinstance(node, ast.Expression):
            return value(node.body)
        if isinstance(node, ast.BinOp):
            return _BINARY[type(node.op)](value(node.left), value(node.right))
        if isinstance(node, ast.UnaryOp):
            return _UNARY[type(node.op)](value(node.operand))
        if isinstance(node, ast.Call):
            return _FUNCTIONS[node.func.id](value(node.args[0]))
        if isinstance(node, ast.Name):
            return np.asarray(variables[expression.placeholders.get(node.id, node.id)], dtype=np.float64)
        return np.float64(node.value)
    with np.errstate(all="ignore"):
        return value(expression.tree)


def _number(table: dict, key: str, default: float, where: str) -> float:
    number = table.get(key, default)
    if isinstance(number, bool) or not isinstance(number, (int, float)) or not math.isfinite(number):
        raise InputError(f"{where}: {key} must be a finite number, got {number!r}")
    return float(number)


def _entry(signal: str, value, where: str, default_unit: str | None) -> MapEntry:
    if isinstance(value, str):
        value = {"source": value}
    if not isinstance(value, dict):
        raise InputError(f"{where}: expected an expression string or a table with keys "
                         f"{', '.join(_ENTRY_KEYS)}, got {value!r}")
    unknown = sorted(set(value) - set(_ENTRY_KEYS))
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r}; accepted: {', '.join(_ENTRY_KEYS)}")
    if "source" not in value:
        raise InputError(f"{where}: needs a source expression (source = \"...\")")
    unit = value.get("unit", default_unit)
    if unit is None:
        raise InputError(f"{where}: not a canonical quantity, so it must declare its unit (unit = \"...\")")
    if not isinstance(unit, str) or not unit.strip():
        raise InputError(f"{where}: unit must be a non-empty string, got {unit!r}")
    return MapEntry(signal=signal, source=parse_expression(value["source"], where=where),
                    scale=_number(value, "scale", 1.0, where), offset=_number(value, "offset", 0.0, where),
                    unit=unit.strip())


def parse_map(text: str, *, name: str = "map") -> SignalMap:
    """Parse and check a map file's text; ``name`` (the file name) starts every error message."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise InputError(f"map {name}: not valid TOML ({error})") from None
    unknown = sorted(set(document) - set(_TOP_KEYS))
    if unknown:
        raise InputError(f"map {name}: unknown key {unknown[0]!r}; accepted: {', '.join(_TOP_KEYS)}")
    description = document.get("description", "")
    if not isinstance(description, str):
        raise InputError(f"map {name}: description must be a string, got {description!r}")
    source = document.get("source", {})
    if not isinstance(source, dict):
        raise InputError(f"map {name}: [source] must be a table, got {source!r}")
    unknown = sorted(set(source) - set(_SOURCE_KEYS))
    if unknown:
        raise InputError(f"map {name}: unknown key source.{unknown[0]}; accepted: {', '.join(_SOURCE_KEYS)}")
    struct = source.get("struct")
    if struct is not None and not (isinstance(struct, str) and struct):
        raise InputError(f"map {name}: source.struct must be a variable name, got {struct!r}")
    if "time" not in document:
        raise InputError(f"map {name}: needs a time entry ([time] source = \"...\", unit = \"s\"); "
                         "the time column gives the sample rate")
    time = _entry("time", document["time"], f"map {name}: time", "s")
    if time.unit not in TIME_UNITS:
        raise InputError(f"map {name}: time is in {time.unit!r}; accepted time units: {', '.join(TIME_UNITS)}")
    signals = document.get("signals")
    if not isinstance(signals, dict) or not signals:
        raise InputError(f"map {name}: needs a [signals] table with at least one \"axis/quantity\" entry")
    canonical = canonical_units()
    entries = []
    for signal, value in signals.items():
        where = f"map {name}: {signal}"
        if not _SIGNAL_NAME.match(signal):
            raise InputError(f"{where}: signal names are \"axis/quantity\" in lower case (x/pos), got {signal!r}")
        quantity = signal.split("/")[1]
        entry = _entry(signal, value, where, canonical.get(quantity))
        if quantity in canonical:
            _canonical_factor(entry.unit, canonical[quantity], where, signal)
        entries.append(entry)
    return SignalMap(time=time, signals=tuple(entries), struct=struct, description=description,
                     text=text, name=name)


def read_map(path: Path) -> SignalMap:
    """Read and check a map file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"--map: no file {str(path)!r}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"--map: cannot read {str(path)!r} as UTF-8 text ({error})") from None
    return parse_map(text, name=path.name)


def _accepted_units(unit: str) -> list:
    for factors in UNIT_FACTORS.values():
        if unit in factors:
            return list(factors)
    return [unit]


def _canonical_factor(given: str, canonical: str, where: str, signal: str) -> float:
    """The factor from ``given`` to ``canonical``; an error when they measure different things."""
    if given == canonical:
        return 1.0
    for factors in UNIT_FACTORS.values():
        if given in factors and canonical in factors:
            return factors[given] / factors[canonical]
    raise InputError(f"{where}: unit {given!r} does not fit; {signal} is in {canonical!r} "
                     f"(accepted: {', '.join(_accepted_units(canonical))})")


def _si_unit(given: str) -> tuple:
    """The SI unit and factor for a non-canonical signal's unit (unknown units are kept as they are)."""
    for si_unit, factors in UNIT_FACTORS.items():
        if given in factors:
            return si_unit, factors[given]
    return given, 1.0


def _checked_series(values, entry: MapEntry, where: str, length: int | None, time_s=None) -> np.ndarray:
    values = np.asarray(values)
    if values.ndim == 0:
        raise InputError(f"{where}: source {entry.source.text!r} gives one number, expected one value per sample")
    if values.ndim != 1:
        raise InputError(f"{where}: source {entry.source.text!r} gives shape {values.shape}, expected one series")
    if length is not None and values.shape[0] != length:
        raise InputError(f"{where}: source {entry.source.text!r} has {values.shape[0]} samples, the time has {length}")
    bad = ~np.isfinite(values)
    if bad.any():
        first = int(np.argmax(bad))
        at = f" (t = {time_s[first]:.9g} s)" if time_s is not None else ""
        raise InputError(f"{where}: {int(bad.sum())} of {values.shape[0]} samples are NaN or inf, "
                         f"the first is sample {first + 1}{at}")
    return values


def _evaluate(entry: MapEntry, variables: dict, where: str, source_name: str, skipped: dict):
    try:
        return evaluate(entry.source, variables)
    except KeyError as error:
        missing = error.args[0]
        if missing in skipped:
            raise InputError(f"{where}: variable {missing!r} of {source_name} {skipped[missing]}; "
                             "accepted: real numeric series or scalars") from None
        raise InputError(f"{where}: {source_name} has no variable {missing!r}; it has: "
                         f"{', '.join(sorted(variables)) or 'nothing usable'}") from None
    except (ValueError, TypeError, OverflowError, RecursionError, MemoryError) as error:
        raise InputError(f"{where}: source {entry.source.text[:80]!r} cannot be evaluated "
                         f"({type(error).__name__}: {' '.join(str(error).split())})") from None


def time_to_ns(signal_map: SignalMap, variables: dict, *, source_name: str, skipped: dict | None = None) -> np.ndarray:
    """The time entry as strictly increasing, non-negative int64 nanoseconds (``round(t * 1e9)`` for seconds).

    An integer time column without scale or offset converts exactly, in integer arithmetic.
    """
    entry = signal_map.time
    where = f"map {signal_map.name}: time"
    ns_per_unit = TIME_UNITS[entry.unit]
    raw = _evaluate(entry, variables, where, source_name, skipped or {})
    bare = entry.source.bare_name
    integer = bare is not None and np.issubdtype(np.asarray(variables[bare]).dtype, np.integer)
    if integer and entry.scale == 1.0 and entry.offset == 0.0:
        values = _checked_series(np.asarray(variables[bare]), entry, where, None).astype(np.int64)
        limit = np.iinfo(np.int64).max // ns_per_unit
        if values.size and np.abs(values).max() > limit:
            raise InputError(f"{where}: times beyond ±{limit} {entry.unit} do not fit int64 nanoseconds")
        t_ns = values * np.int64(ns_per_unit)
    else:
        values = _checked_series(np.asarray(raw, dtype=np.float64), entry, where, None)
        with np.errstate(all="ignore"):
            if entry.scale != 1.0:
                values = values * entry.scale
            if entry.offset != 0.0:
                values = values + entry.offset
            nanoseconds = np.rint(values * float(ns_per_unit))
        if values.size and not np.all(np.abs(nanoseconds) < 2.0 ** 63):
            raise InputError(f"{where}: times beyond ±292 years do not fit int64 nanoseconds")
        t_ns = nanoseconds.astype(np.int64)
    if t_ns.size < 2:
        raise InputError(f"{where}: needs at least 2 samples to give a rate, got {t_ns.size}")
    if t_ns[0] < 0:
        raise InputError(f"{where}: starts at {t_ns[0] / 1e9:.9g} s; times must be >= 0 "
                         "(shift them with offset = ... in the time entry)")
    steps = np.diff(t_ns)
    if not np.all(steps > 0):
        first = int(np.argmax(steps <= 0)) + 1
        raise InputError(f"{where}: not strictly increasing at nanosecond resolution: sample {first + 1} "
                         f"(t = {t_ns[first] / 1e9:.9g} s) follows t = {t_ns[first - 1] / 1e9:.9g} s")
    return t_ns


def signal_values(entry: MapEntry, variables: dict, *, map_name: str, source_name: str,
                  t_ns: np.ndarray, skipped: dict | None = None) -> tuple:
    """One signal as (float64 values in the canonical or SI unit, that unit).

    Scale, offset and unit conversion are applied only when they change something, so a plain variable
    is imported bit for bit.
    """
    where = f"map {map_name}: {entry.signal}"
    canonical = canonical_units().get(entry.signal.split("/")[1])
    if canonical is None:
        unit, factor = _si_unit(entry.unit)
    else:
        unit, factor = canonical, _canonical_factor(entry.unit, canonical, where, entry.signal)
    values = np.asarray(_evaluate(entry, variables, where, source_name, skipped or {}), dtype=np.float64)
    time_s = t_ns / 1e9
    _checked_series(values, entry, where, t_ns.shape[0], time_s)
    with np.errstate(all="ignore"):
        if entry.scale != 1.0:
            values = values * entry.scale
        if entry.offset != 0.0:
            values = values + entry.offset
        if factor != 1.0:
            values = values * factor
    values = _checked_series(values, entry, where, t_ns.shape[0], time_s)
    return np.ascontiguousarray(values, dtype=np.float64), unit
