"""The ``workbench import`` command: lab exports (CSV, MATLAB .mat v5 and v7.3, ControlDesk) to a recording in MCAP.

A source file is read into named variables (:func:`read_source`); a map file (:mod:`loggers.signal_map`,
``docs/import.md``) says which variable or expression of variables is which canonical signal, in which
unit, and which one is the time. :func:`import_lab_export` builds the :class:`~workbench.recording.Recording`:
one channel per axis, named after the loop its quantities belong to (``x/position_loop`` when every
signal of the axis is a position-loop quantity, ``x/current_loop`` for current-loop quantities,
``x/adaptation`` for identifier and controller state, else ``x/imported``), with the source file's name and sha256 and the map in the metadata.
"""
from __future__ import annotations

import csv
import hashlib
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.errors import InputError
from workbench.recording import Channel, Recording
from loggers.signal_map import SignalMap, read_map, signal_values, time_to_ns

__all__ = ["SourceTable", "ImportResult", "read_source", "build_recording", "import_lab_export", "register"]

ACCEPTED_SOURCES = ("CSV (.csv, .tsv, .txt: a header row of column names, then numbers), "
                    "MATLAB .mat (v4/v5/v7 via scipy, v7.3 via h5py; plain variables or a ControlDesk struct)")
CSV_SUFFIXES = (".csv", ".tsv", ".txt")
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
MAP_MEDIA_TYPE = "application/toml"
_MATLAB_NUMERIC = ("double", "single", "int8", "uint8", "int16", "uint16", "int32", "uint32",
                   "int64", "uint64", "logical")


@dataclass(frozen=True)
class SourceTable:
    """Variables read from a lab export, in the file's own numbers.

    ``variables`` maps a name to a 1-D series (N,) or a 0-d scalar; ``skipped`` maps the names of
    variables that cannot be used (text, cells, matrices) to the reason. ``format`` is ``csv``,
    ``mat-v5`` or ``mat-v7.3``; ``layout`` is ``columns``, ``variables`` or ``controldesk`` (then
    ``struct`` names the ControlDesk struct).
    """

    path: Path
    format: str
    layout: str
    variables: dict
    skipped: dict
    struct: str | None = None
    warnings: tuple = ()


@dataclass(frozen=True)
class ImportResult:
    """An imported recording and the attachments that go with it: (name, media type, data)."""

    recording: Recording
    attachments: tuple


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def _usable(array, name: str, variables: dict, skipped: dict) -> None:
    """Put ``array`` into ``variables`` as a series or scalar, or its reason into ``skipped``."""
    array = np.asarray(array)
    if array.dtype.kind not in "biuf":
        kind = "complex" if array.dtype.kind == "c" else f"not numeric ({array.dtype})"
        skipped[name] = f"is {kind}"
    elif array.size == 0:
        skipped[name] = "is empty"
    elif array.size == 1:
        variables[name] = array.reshape(())
    elif sum(length > 1 for length in array.shape) == 1:
        variables[name] = array.reshape(-1)
    else:
        skipped[name] = f"is a {'×'.join(map(str, array.shape))} matrix, not a series"


# --- CSV -------------------------------------------------------------------------------------------

def _read_csv(path: Path) -> SourceTable:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise InputError(f"{path.name}: not UTF-8 text (byte {error.object[error.start]:#04x} at offset {error.start}); "
                         "a CSV source is UTF-8 text, a header row of column names, then numbers") from None
    lines = [(number, line) for number, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"{path.name}: no header row; a CSV source starts with a row of column names")
    header = lines[0][1]
    delimiter = "\t" if "\t" in header else ";" if ";" in header and "," not in header else ","
    names = [name.strip() for name in next(csv.reader([header], delimiter=delimiter))]
    if any(not name for name in names):
        raise InputError(f"{path.name}: the header row has an empty column name: {header!r}")
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise InputError(f"{path.name}: column {duplicates[0]!r} appears more than once in the header")
    rows = lines[1:]
    if not rows:
        raise InputError(f"{path.name}: no data rows after the header")
    for number, row in rows:
        fields = row.count(delimiter) + 1
        if fields != len(names):
            raise InputError(f"{path.name}: line {number} has {fields} fields, the header has {len(names)} "
                             "(a truncated or damaged file?)")
    try:
        table = np.loadtxt([row for _, row in rows], delimiter=delimiter, dtype=np.float64, ndmin=2,
                           comments=None, quotechar='"')
    except ValueError as error:
        found = re.search(r"could not convert string (.*) to float64 at row (\d+), column (\d+)", str(error))
        if found is None:
            raise InputError(f"{path.name}: {_one_line(error)}") from None
        value, row, column = found.group(1), int(found.group(2)), int(found.group(3))
        raise InputError(f"{path.name}: line {rows[row][0]}, column {names[column - 1]!r}: {value} is not a number "
                         "(a damaged file?)") from None
    variables, skipped = {}, {}
    for index, name in enumerate(names):
        variables[name] = table[:, index].copy()
    return SourceTable(path=path, format="csv", layout="columns", variables=variables, skipped=skipped)


# --- MATLAB v4/v5/v7 (scipy) -------------------------------------------------------------------------

def _v5_text(value) -> str:
    value = np.asarray(value)
    if value.size == 0:
        return ""
    if value.dtype.kind in "US":
        return "".join(str(item) for item in value.reshape(-1))
    raise ValueError(f"expected text, found {value.dtype}")


def _v5_elements(value) -> list:
    """The elements of a scipy struct array as dicts field → value."""
    return [{field: element[field] for field in value.dtype.names} for element in np.asarray(value).reshape(-1, order="F")]


def _is_controldesk_v5(value) -> bool:
    value = np.asarray(value)
    if value.dtype.names is None or value.size != 1 or not {"X", "Y"} <= set(value.dtype.names):
        return False
    element = value.reshape(-1)[0]
    x_part, y_part = np.asarray(element["X"]), np.asarray(element["Y"])
    return (x_part.dtype.names is not None and "Data" in x_part.dtype.names
            and y_part.dtype.names is not None and {"Name", "Data"} <= set(y_part.dtype.names))


def _controldesk_v5(value) -> tuple:
    element = np.asarray(value).reshape(-1)[0]
    x_parts = _v5_elements(element["X"])
    if not x_parts:
        raise ValueError("X is empty; expected X(1).Data to be the time")
    time_name = _v5_text(x_parts[0]["Name"]) if "Name" in x_parts[0] else ""
    signals = [(_v5_text(part["Name"]), part["Data"]) for part in _v5_elements(element["Y"])]
    return x_parts[0]["Data"], time_name, signals


def _read_mat_v5(path: Path, struct: str | None) -> SourceTable:
    import scipy.io

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        contents = scipy.io.loadmat(path, squeeze_me=False, struct_as_record=True, chars_as_strings=True)
    names = [name for name in contents if not name.startswith("__")]
    controldesk = [name for name in names if _is_controldesk_v5(contents[name])]
    chosen = _choose_struct(path, controldesk, struct)
    variables, skipped = {}, {}
    if chosen is not None:
        _controldesk_variables(*_controldesk_v5(contents[chosen]), variables, skipped)
    else:
        for name in names:
            value = contents[name]
            if isinstance(value, np.ndarray) and value.dtype.names is not None:
                skipped[name] = "is a struct"
            else:
                _usable(value, name, variables, skipped)
    return SourceTable(path=path, format="mat-v5", layout="variables" if chosen is None else "controldesk",
                       variables=variables, skipped=skipped, struct=chosen,
                       warnings=tuple(" ".join(str(item.message).split()) for item in caught))


# --- MATLAB v7.3 (HDF5, h5py) -------------------------------------------------------------------------

def _matlab_class(item) -> str | None:
    value = item.attrs.get("MATLAB_class")
    if value is None:
        return None
    return value.decode() if isinstance(value, bytes) else str(value)


def _h5_value(handle, item):
    """A v7.3 dataset as MATLAB sees it: transposed back; text for char arrays."""
    data = item[()]
    if item.attrs.get("MATLAB_empty", 0):
        return np.zeros((0,))
    if _matlab_class(item) == "char":
        return "".join(chr(code) for code in np.asarray(data).T.reshape(-1))
    return np.asarray(data).T


def _h5_struct_elements(handle, group) -> list:
    """The elements of a v7.3 struct (a group) as dicts field → dataset: one for 1×1, k for a 1×k array."""
    import h5py

    fields = dict(group.items())
    references = {name: item for name, item in fields.items()
                  if isinstance(item, h5py.Dataset) and item.dtype == h5py.ref_dtype}
    if not references:
        return [fields]
    counts = {item.size for item in references.values()}
    if len(counts) != 1:
        raise ValueError(f"struct {group.name} has fields of different lengths")
    elements = [{} for _ in range(counts.pop())]
    for name, item in references.items():
        for index, reference in enumerate(np.asarray(item[()]).T.reshape(-1)):
            elements[index][name] = handle[reference]
    return elements


def _is_controldesk_h5(item) -> bool:
    import h5py

    if not (isinstance(item, h5py.Group) and _matlab_class(item) == "struct"):
        return False
    x_part, y_part = item.get("X"), item.get("Y")
    return (isinstance(x_part, h5py.Group) and "Data" in x_part
            and isinstance(y_part, h5py.Group) and "Name" in y_part and "Data" in y_part)


def _controldesk_h5(handle, group) -> tuple:
    x_parts = _h5_struct_elements(handle, group["X"])
    if not x_parts:
        raise ValueError("X is empty; expected X(1).Data to be the time")
    time_name = _h5_value(handle, x_parts[0]["Name"]) if "Name" in x_parts[0] else ""
    signals = []
    for part in _h5_struct_elements(handle, group["Y"]):
        name = _h5_value(handle, part["Name"])
        if not isinstance(name, str):
            raise ValueError(f"a Y(k).Name in {group.name} is not text")
        signals.append((name, _h5_value(handle, part["Data"])))
    return _h5_value(handle, x_parts[0]["Data"]), time_name if isinstance(time_name, str) else "", signals


def _read_mat_v73(path: Path, struct: str | None) -> SourceTable:
    import h5py

    variables, skipped = {}, {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with h5py.File(path, "r") as handle:
            names = [name for name in handle if not name.startswith("#")]
            controldesk = [name for name in names if _is_controldesk_h5(handle[name])]
            chosen = _choose_struct(path, controldesk, struct)
            if chosen is not None:
                _controldesk_variables(*_controldesk_h5(handle, handle[chosen]), variables, skipped)
            else:
                for name in names:
                    item = handle[name]
                    matlab_class = _matlab_class(item)
                    if not isinstance(item, h5py.Dataset):
                        skipped[name] = f"is a MATLAB {matlab_class or 'HDF5'} group, not an array"
                    elif matlab_class not in _MATLAB_NUMERIC + (None,):
                        skipped[name] = f"is MATLAB {matlab_class}"
                    else:
                        _usable(_h5_value(handle, item), name, variables, skipped)
    return SourceTable(path=path, format="mat-v7.3", layout="variables" if chosen is None else "controldesk",
                       variables=variables, skipped=skipped, struct=chosen,
                       warnings=tuple(" ".join(str(item.message).split()) for item in caught))


# --- ControlDesk layout (both .mat versions) -------------------------------------------------------------

def _choose_struct(path: Path, candidates: list, struct: str | None) -> str | None:
    if struct is not None:
        if struct not in candidates:
            raise InputError(f"{path.name}: the map asks for ControlDesk struct {struct!r}; the file has "
                             f"{', '.join(candidates) if candidates else 'none'} (a struct with X(1).Data and Y(k).Name/Data)")
        return struct
    if len(candidates) > 1:
        raise InputError(f"{path.name}: holds several ControlDesk structs ({', '.join(candidates)}); "
                         "choose one with [source] struct = \"...\" in the map")
    return candidates[0] if candidates else None


def _short_name(name: str) -> str:
    """The last part of a ControlDesk signal path: ``"Model Root"/"Controller"/"qm"`` → ``qm``."""
    parts = [part.strip().strip('"').strip() for part in re.split(r"[/\\]", name)]
    parts = [part for part in parts if part]
    return parts[-1] if parts else name


def _controldesk_variables(time, time_name: str, signals: list, variables: dict, skipped: dict) -> None:
    """Variables of a ControlDesk struct: ``time`` (and X(1).Name) for X(1).Data, each Y(k) by its Name.

    A Y(k) is also reachable by the last part of its Name when that part is unique.
    """
    _usable(time, "time", variables, skipped)
    if time_name and time_name != "time" and "time" in variables:
        variables[time_name] = variables["time"]
    full_names = [name for name, _ in signals]
    short_names = [_short_name(name) for name in full_names]
    for (name, data), short in zip(signals, short_names):
        if full_names.count(name) > 1:
            skipped[name] = f"names {full_names.count(name)} signals in Y"
            continue
        _usable(data, name, variables, skipped)
        if short != name and short_names.count(short) == 1 and short not in full_names and name in variables:
            variables.setdefault(short, variables[name])


# --- reading any source ------------------------------------------------------------------------------------

def read_source(path: Path, *, struct: str | None = None) -> SourceTable:
    """Read a lab export into variables; the kind of file is found from its first bytes and its suffix.

    Parameters
    ----------
    path
        The source file.
    struct
        For a .mat file holding several ControlDesk structs, the one to read.

    Raises
    ------
    InputError
        For a missing, unreadable, truncated or damaged file, naming the file and what is accepted.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"SRC: no file {str(path)!r}")
    try:
        with path.open("rb") as stream:
            start = stream.read(520)
    except OSError as error:
        raise InputError(f"SRC: cannot read {str(path)!r} ({_one_line(error)})") from None
    suffix = path.suffix.lower()
    if start.startswith(b"MATLAB 7.3") or HDF5_SIGNATURE in (start[:8], start[512:520]):
        kind, reader = "MATLAB v7.3 (HDF5)", lambda: _read_mat_v73(path, struct)
    elif start.startswith(b"MATLAB 5.0") or suffix == ".mat":
        kind, reader = "MATLAB v5", lambda: _read_mat_v5(path, struct)
    elif suffix in CSV_SUFFIXES:
        if struct is not None:
            raise InputError(f"{path.name}: the map asks for ControlDesk struct {struct!r}, but the source is CSV")
        kind, reader = "CSV", lambda: _read_csv(path)
    else:
        raise InputError(f"{path.name}: unknown kind of file; accepted: {ACCEPTED_SOURCES}")
    try:
        return reader()
    except InputError:
        raise
    except Exception as error:  # any reader failure (MemoryError included) on a damaged file is the file's fault
        raise InputError(f"{path.name}: not a readable {kind} file, truncated or damaged? ({_one_line(error)})") from None


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _channel_name(axis: str, quantities: list) -> str:
    from workbench.simulation import ADAPTATION_SIGNALS, CURRENT_SIGNALS, POSITION_SIGNALS

    if all(quantity in dict(POSITION_SIGNALS) for quantity in quantities):
        return f"{axis}/position_loop"
    if all(quantity in dict(CURRENT_SIGNALS) for quantity in quantities):
        return f"{axis}/current_loop"
    if all(quantity in dict(ADAPTATION_SIGNALS) for quantity in quantities):
        return f"{axis}/adaptation"
    return f"{axis}/imported"


def build_recording(table: SourceTable, signal_map: SignalMap) -> Recording:
    """The recording of ``table`` under ``signal_map``: one channel per axis on the map's time."""
    source_name = table.path.name
    t_ns = time_to_ns(signal_map, table.variables, source_name=source_name, skipped=table.skipped)
    by_axis = {}
    for entry in signal_map.signals:
        values, unit = signal_values(entry, table.variables, map_name=signal_map.name, source_name=source_name,
                                     t_ns=t_ns, skipped=table.skipped)
        by_axis.setdefault(entry.signal.split("/")[0], {})[entry.signal] = (values, unit)
    channels = {}
    for axis, signals in by_axis.items():
        name = _channel_name(axis, [signal.split("/")[1] for signal in signals])
        channels[name] = Channel(name, t_ns, {key: values for key, (values, _) in signals.items()},
                                 {key: unit for key, (_, unit) in signals.items()})
    steps = np.diff(t_ns)
    period_ns = int(np.median(steps))
    metadata = {
        "kind": "import",
        "source": {"file": source_name, "sha256": _sha256(table.path), "format": table.format,
                   "layout": table.layout, "struct": table.struct, "warnings": list(table.warnings)},
        "map": signal_map.as_metadata(),
        "map_sha256": hashlib.sha256(signal_map.text.encode("utf-8")).hexdigest(),
        "samples": int(t_ns.shape[0]),
        "sample_period_ns": period_ns,
        "sample_period_min_ns": int(steps.min()),
        "sample_period_max_ns": int(steps.max()),
        "rate_hz": (t_ns.shape[0] - 1) * 1e9 / float(t_ns[-1] - t_ns[0]),
    }
    return Recording(channels=channels, events=(), metadata=metadata)


def import_lab_export(source: Path, map_path: Path) -> ImportResult:
    """Read ``source`` under the map file ``map_path``; the map's text goes along as an attachment."""
    signal_map = read_map(map_path)
    table = read_source(source, struct=signal_map.struct)
    recording = build_recording(table, signal_map)
    return ImportResult(recording=recording,
                        attachments=((signal_map.name, MAP_MEDIA_TYPE, signal_map.text.encode("utf-8")),))


def _run_import(arguments) -> int:
    from loggers.mcap_writer import write_recording

    from workbench.files import check_outputs

    output = Path(arguments.output)
    check_outputs({"-o": output}, [arguments.source, arguments.map])
    result = import_lab_export(Path(arguments.source), Path(arguments.map))
    write_recording(result.recording, output, attachments=result.attachments)
    metadata = result.recording.metadata
    channels = ", ".join(f"{name} ({', '.join(channel.signals)})" for name, channel in result.recording.channels.items())
    print(f"imported {metadata['samples']} samples at {metadata['rate_hz']:.6g} Hz from {metadata['source']['file']} "
          f"into {output}: {channels}")
    return 0


def register(commands) -> None:
    """Add ``workbench import SRC --map MAP.toml -o OUT.mcap`` to the command line's sub-parsers."""
    command = commands.add_parser(
        "import", help="import a lab export (CSV, MATLAB .mat, ControlDesk) into an MCAP recording",
        description="Read a lab export (CSV; MATLAB .mat v5 or v7.3; the ControlDesk struct layout) and write "
                    "the signals the map file names, in canonical names and SI units, to an MCAP file. "
                    "The map format is in docs/import.md.")
    command.add_argument("source", type=Path, metavar="SRC", help="the lab export (.csv, .tsv, .txt, .mat)")
    command.add_argument("--map", type=Path, required=True, metavar="MAP.toml",
                         help="which source variable or expression is which signal (datasets/maps/ has examples)")
    command.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.mcap", help="the MCAP file to write")
    command.set_defaults(run=_run_import)
