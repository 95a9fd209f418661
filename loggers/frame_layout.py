"""The binary frame a real-time target sends each control period: read and check a layout file (TOML).

A layout file declares the frame's fields in order (name, type, unit, scale, offset), its byte order, its
control rate, the sequence-counter field and, when one frame carries one axis, the route field whose
value names the axis. Every other field is a signal: its canonical quantity (``i_a``) becomes the signal
``x/i_a`` on the topic ``x/current_loop``. The format is described in ``docs/capture.md``.
"""
from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.errors import InputError

__all__ = ["Field", "FrameLayout", "LoopChannel", "read_layout", "parse_layout", "FIELD_TYPES", "unwrap_counter"]

#: Layout type name -> numpy type code (without byte order).
FIELD_TYPES = {"u8": "u1", "i8": "i1", "u16": "u2", "i16": "i2", "u32": "u4", "i32": "i4", "u64": "u8", "i64": "i8",
               "f32": "f4", "f64": "f8"}
PADDING = "pad"
BYTE_ORDERS = {"little": "<", "big": ">"}
TIME_UNITS_NS = {"ns": 1, "us": 1_000, "ms": 1_000_000, "s": 1_000_000_000}
_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
_FRAME_KEYS = {"byte_order", "rate_hz", "sequence", "route", "routes", "axis", "time", "size_bytes"}
_FIELD_KEYS = {"name", "type", "unit", "scale", "offset", "signal", "loop", "bytes"}


@dataclass(frozen=True)
class Field:
    """One field of the frame. A signal field's SI value is ``raw * scale + offset`` in ``unit``.

    ``signal`` is the quantity (``i_a``) for a signal field and ``""`` for the sequence, route, time and
    padding fields; ``loop`` is the channel it belongs to (``current_loop``).
    """

    name: str
    type: str
    unit: str = ""
    scale: float = 1.0
    offset: float = 0.0
    signal: str = ""
    loop: str = ""
    bytes: int = 0


@dataclass(frozen=True)
class LoopChannel:
    """The signals of one axis and one loop, sampled at every ``divider``-th sequence number."""

    topic: str
    axis: str
    loop: str
    divider: int
    signals: tuple
    units: dict
    columns: tuple  # positions of the signals in FrameLayout.signal_fields


@dataclass(frozen=True)
class FrameLayout:
    """A checked layout: the frame's numpy dtype and how its fields become channels.

    ``routes`` maps a route field value to an axis; without a route field it is ``{None: axis}``.
    ``period_ns`` is the control period, the step of the sequence counter in target time.
    """

    name: str
    byte_order: str
    rate_hz: float
    period_ns: int
    sequence: str
    route: str | None
    routes: dict
    time: str | None
    fields: tuple
    loops: dict
    dtype: np.dtype

    @property
    def size(self) -> int:
        """Frame size in bytes."""
        return self.dtype.itemsize

    @property
    def signal_fields(self) -> tuple:
        return tuple(field for field in self.fields if field.signal)

    def field(self, name: str) -> Field:
        return next(field for field in self.fields if field.name == name)

    def counter_bits(self, name: str) -> int:
        """Width in bits of the integer field ``name`` (for unwrapping)."""
        return self.dtype[name].itemsize * 8

    def axes(self) -> tuple:
        return tuple(dict.fromkeys(self.routes.values()))

    def channels(self) -> tuple:
        """Every (axis, loop) channel the frames fill, axes in route order and loops in field order."""
        signal_fields = self.signal_fields
        result = []
        for axis in self.axes():
            for loop in dict.fromkeys(field.loop for field in signal_fields):
                columns = tuple(i for i, field in enumerate(signal_fields) if field.loop == loop)
                signals = tuple(f"{axis}/{signal_fields[i].signal}" for i in columns)
                units = {f"{axis}/{signal_fields[i].signal}": signal_fields[i].unit for i in columns}
                result.append(LoopChannel(f"{axis}/{loop}", axis, loop, self.loops.get(loop, 1), signals, units, columns))
        return tuple(result)

    def time_ns_of(self, raw: np.ndarray) -> np.ndarray:
        """Target time in integer ns from the (unwrapped) raw values of the time field."""
        field = self.field(self.time)
        unit_ns = TIME_UNITS_NS[field.unit]
        if self.dtype[self.time].kind in "iu" and float(field.scale).is_integer():
            return raw.astype(np.int64) * np.int64(int(field.scale) * unit_ns) + np.int64(round(field.offset * unit_ns))
        return np.rint((raw * field.scale + field.offset) * unit_ns).astype(np.int64)


def read_layout(path) -> FrameLayout:
    """Read and check the layout file at ``path``; every mistake is an :class:`InputError` naming it."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"--layout: file {str(path)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"--layout: cannot read {str(path)!r}: {error}") from None
    return parse_layout(text, name=path.name)


def parse_layout(text: str, *, name: str = "layout") -> FrameLayout:
    """Parse and check the TOML ``text`` of a layout file."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise InputError(f"layout {name}: not valid TOML: {error}") from None
    where = f"layout {name}"
    unknown = set(document) - {"frame", "loops", "field"}
    if unknown:
        raise InputError(f"{where}: unknown table {sorted(unknown)[0]!r}; a layout has [frame], [loops] and [[field]]")
    frame = _table(document, "frame", where)
    unknown = set(frame) - _FRAME_KEYS
    if unknown:
        raise InputError(f"{where}: [frame] has an unknown key {sorted(unknown)[0]!r}; known: {', '.join(sorted(_FRAME_KEYS))}")
    byte_order = frame.get("byte_order", "little")
    if byte_order not in BYTE_ORDERS:
        raise InputError(f"{where}: [frame] byte_order must be 'little' or 'big', got {byte_order!r}")
    rate_hz = frame.get("rate_hz")
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"{where}: [frame] rate_hz (frames per second of each axis) must be a number > 0, got {rate_hz!r}")
    period_ns = round(1e9 / rate_hz)
    if abs(period_ns - 1e9 / rate_hz) > 1e-3 or period_ns < 1:
        raise InputError(f"{where}: [frame] rate_hz {rate_hz!r} does not give a whole number of ns per period")

    raw_fields = document.get("field")
    if not isinstance(raw_fields, list) or not raw_fields:
        raise InputError(f"{where}: no [[field]] entries; declare the frame's fields in order")
    fields = []
    seen = set()
    for number, entry in enumerate(raw_fields, start=1):
        fields.append(_parse_field(entry, number, where, seen))
    names = {field.name: field for field in fields}

    sequence = frame.get("sequence")
    if sequence is None:
        raise InputError(f"{where}: [frame] has no sequence field; name the frame's sequence counter with sequence = \"...\"")
    _integer_field(names, sequence, "sequence", where)
    route = frame.get("route")
    time = frame.get("time")
    special = {sequence}
    if route is not None:
        _integer_field(names, route, "route", where)
        if route in special:
            raise InputError(f"{where}: [frame] route {route!r} is also the sequence field")
        special.add(route)
        routes = _routes(frame.get("routes"), where)
        if "axis" in frame:
            raise InputError(f"{where}: [frame] has both route and axis; axis is for frames without a route field")
    else:
        if "routes" in frame:
            raise InputError(f"{where}: [frame] has routes but no route field")
        axis = frame.get("axis", "x")
        if not isinstance(axis, str) or not _NAME.match(axis):
            raise InputError(f"{where}: [frame] axis must be a lower-case name such as 'x', got {axis!r}")
        routes = {None: axis}
    if time is not None:
        if time not in names or names[time].type == PADDING:
            raise InputError(f"{where}: [frame] time {time!r} is not one of the fields")
        if time in special:
            raise InputError(f"{where}: [frame] time {time!r} is also the sequence or route field")
        if names[time].unit not in TIME_UNITS_NS:
            raise InputError(f"{where}: time field {time!r} needs unit = one of {', '.join(TIME_UNITS_NS)}, got {names[time].unit!r}")
        special.add(time)

    canonical = _canonical_signals()
    resolved = []
    for field in fields:
        if field.type == PADDING or field.name in special:
            if field.name in special and (field.signal or field.loop):
                raise InputError(f"{where}: field {field.name!r} is the {_role(field.name, sequence, route)} field "
                                 "and cannot also be a signal")
            resolved.append(field)
            continue
        resolved.append(_resolve_signal(field, canonical, where))
    signal_names = [field.signal for field in resolved if field.signal]
    doubled = next((s for s in signal_names if signal_names.count(s) > 1), None)
    if doubled is not None:
        raise InputError(f"{where}: two fields are the signal {doubled!r}")
    if not signal_names:
        raise InputError(f"{where}: the frame has no signal fields")

    loops = _loops(document.get("loops", {}), {field.loop for field in resolved if field.signal}, where)
    dtype = _dtype(resolved, BYTE_ORDERS[byte_order])
    size = frame.get("size_bytes")
    if size is not None and size != dtype.itemsize:
        raise InputError(f"{where}: [frame] size_bytes is {size!r} but the fields add up to {dtype.itemsize} bytes")
    return FrameLayout(name=name, byte_order=byte_order, rate_hz=float(rate_hz), period_ns=period_ns,
                       sequence=sequence, route=route, routes=routes, time=time, fields=tuple(resolved),
                       loops=loops, dtype=dtype)


def unwrap_counter(raw: np.ndarray, bits: int, state: tuple | None) -> tuple[np.ndarray, tuple]:
    """Extend a wrapping ``bits``-bit counter to int64, in arrival order.

    Each value is placed at the signed difference (modulo ``2**bits``, within half the range) from the
    one before it. ``state`` is ``(raw, unwrapped)`` of the last value of the block before, or None:
    then the first value is taken as it is (read as unsigned). Returns the unwrapped values and the
    state for the next block.
    """
    raw = raw.astype(np.uint64)  # signed counters wrap into the same residues
    if raw.size == 0:
        return np.empty(0, dtype=np.int64), state
    mask = (1 << bits) - 1
    if state is None:
        first = int(raw[0]) & mask
        state = (int(raw[0]), first - (1 << 64) if first >= 1 << 63 else first)
    before = np.empty_like(raw)
    before[0] = np.uint64(state[0])
    before[1:] = raw[:-1]
    difference = (raw - before).view(np.int64)  # modulo 2**64
    if bits < 64:
        half = np.int64(1 << (bits - 1))
        difference = ((difference + half) & np.int64(mask)) - half
    unwrapped = np.int64(state[1]) + np.cumsum(difference)
    return unwrapped, (int(raw[-1]), int(unwrapped[-1]))


def _table(document: dict, key: str, where: str) -> dict:
    value = document.get(key)
    if not isinstance(value, dict):
        raise InputError(f"{where}: no [{key}] table")
    return value


def _role(name: str, sequence: str, route: str | None) -> str:
    return "sequence" if name == sequence else "route" if name == route else "time"


def _parse_field(entry, number: int, where: str, seen: set) -> Field:
    if not isinstance(entry, dict):
        raise InputError(f"{where}: [[field]] number {number} is not a table")
    name = entry.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise InputError(f"{where}: [[field]] number {number} needs name = a lower-case identifier, got {name!r}")
    label = f"{where}: field {name!r}"
    unknown = set(entry) - _FIELD_KEYS
    if unknown:
        raise InputError(f"{label} has an unknown key {sorted(unknown)[0]!r}; known: {', '.join(sorted(_FIELD_KEYS))}")
    if name in seen:
        raise InputError(f"{where}: duplicate field {name!r}")
    seen.add(name)
    kind = entry.get("type")
    if kind == PADDING:
        size = entry.get("bytes")
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise InputError(f"{label}: padding needs bytes = a whole number >= 1, got {size!r}")
        if set(entry) - {"name", "type", "bytes"}:
            raise InputError(f"{label}: padding takes only name, type and bytes")
        return Field(name=name, type=PADDING, bytes=size)
    if kind not in FIELD_TYPES:
        raise InputError(f"{label}: unknown type {kind!r}; known: {', '.join(FIELD_TYPES)}, {PADDING}")
    if "bytes" in entry:
        raise InputError(f"{label}: bytes is only for type = \"{PADDING}\"")
    numbers = {}
    for key, default in (("scale", 1.0), ("offset", 0.0)):
        value = entry.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{label}: {key} must be a finite number, got {value!r}")
        numbers[key] = float(value)
    if numbers["scale"] == 0:
        raise InputError(f"{label}: scale must not be 0")
    strings = {}
    for key in ("unit", "signal", "loop"):
        value = entry.get(key, "")
        if not isinstance(value, str):
            raise InputError(f"{label}: {key} must be a string, got {value!r}")
        strings[key] = value
    for key in ("signal", "loop"):
        if strings[key] and not _NAME.match(strings[key]):
            raise InputError(f"{label}: {key} must be a lower-case identifier, got {strings[key]!r}")
    return Field(name=name, type=kind, unit=strings["unit"], scale=numbers["scale"], offset=numbers["offset"],
                 signal=strings["signal"], loop=strings["loop"])


def _integer_field(names: dict, name, role: str, where: str) -> None:
    if not isinstance(name, str) or name not in names:
        raise InputError(f"{where}: [frame] {role} {name!r} is not one of the fields ({', '.join(names)})")
    if names[name].type == PADDING or FIELD_TYPES[names[name].type][0] not in "iu":
        raise InputError(f"{where}: the {role} field {name!r} must have an integer type, got {names[name].type!r}")
    if names[name].scale != 1.0 or names[name].offset != 0.0:
        raise InputError(f"{where}: the {role} field {name!r} takes no scale or offset")


def _routes(table, where: str) -> dict:
    if not isinstance(table, dict) or not table:
        raise InputError(f"{where}: [frame.routes] must map each route value to an axis, e.g. 0 = \"x\"")
    routes = {}
    for key, axis in table.items():
        try:
            value = int(key)
        except ValueError:
            raise InputError(f"{where}: [frame.routes] key {key!r} is not a whole number") from None
        if not isinstance(axis, str) or not _NAME.match(axis):
            raise InputError(f"{where}: [frame.routes] {key} must name an axis such as 'x', got {axis!r}")
        if axis in routes.values():
            raise InputError(f"{where}: [frame.routes] axis {axis!r} appears twice")
        routes[value] = axis
    return routes


def _canonical_signals() -> dict:
    """Canonical quantity -> (loop, SI unit), from the simulator's signal tables."""
    from workbench.simulation import CURRENT_SIGNALS, POSITION_SIGNALS

    signals = {quantity: ("position_loop", unit) for quantity, unit in POSITION_SIGNALS}
    signals.update({quantity: ("current_loop", unit) for quantity, unit in CURRENT_SIGNALS})
    return signals


def _resolve_signal(field: Field, canonical: dict, where: str) -> Field:
    """The field as a signal: its quantity, loop and SI unit, checked against the canonical names."""
    quantity = field.signal or field.name
    label = f"{where}: field {field.name!r}"
    if quantity in canonical:
        loop, unit = canonical[quantity]
        if field.loop and field.loop != loop:
            raise InputError(f"{label}: {quantity!r} belongs to the {loop}, not the {field.loop}")
        if field.unit and field.unit != unit:
            raise InputError(f"{label}: {quantity!r} is in {unit!r} after scaling, got unit = {field.unit!r}")
        return Field(name=field.name, type=field.type, unit=unit, scale=field.scale, offset=field.offset,
                     signal=quantity, loop=loop)
    if not field.loop or not field.unit:
        raise InputError(f"{label}: {quantity!r} is not a canonical signal name; give loop = \"...\" and unit = \"...\" "
                         "for a signal of your own")
    return Field(name=field.name, type=field.type, unit=field.unit, scale=field.scale, offset=field.offset,
                 signal=quantity, loop=field.loop)


def _loops(table, used: set, where: str) -> dict:
    if not isinstance(table, dict):
        raise InputError(f"{where}: [loops] must map loop names to frames per sample")
    loops = {}
    for loop, divider in table.items():
        if loop not in used:
            raise InputError(f"{where}: [loops] names {loop!r}, which no field belongs to")
        if isinstance(divider, bool) or not isinstance(divider, int) or divider < 1:
            raise InputError(f"{where}: [loops] {loop} must be a whole number of frames per sample >= 1, got {divider!r}")
        loops[loop] = divider
    return {loop: loops.get(loop, 1) for loop in sorted(used)}


def _dtype(fields: list, order: str) -> np.dtype:
    names, formats, offsets = [], [], []
    position = 0
    for field in fields:
        if field.type == PADDING:
            position += field.bytes
            continue
        kind = np.dtype(order + FIELD_TYPES[field.type])
        names.append(field.name)
        formats.append(kind)
        offsets.append(position)
        position += kind.itemsize
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": position})
