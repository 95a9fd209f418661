"""``workbench import``: the real EMPS data bit for bit, CSV / v7.3 / ControlDesk sources, and every bad input
giving one line, exit code 2 and no output file."""
import hashlib
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from hypothesis import given, settings, strategies as st

from loggers.mcap_reader import read_recording
from loggers.signal_map import evaluate, parse_expression
from workbench.cli import main

sys.path.insert(0, str(Path(__file__).parent))
from independent_readers import assert_decoded_by_mcap_protobuf, rerun_check  # noqa: E402
from shared_data import EMPS, REPOSITORY  # noqa: E402

EMPS_MAP = REPOSITORY / "datasets" / "maps" / "emps.toml"
needs_emps = pytest.mark.skipif(not (EMPS / "DATA_EMPS.mat").is_file(), reason=f"EMPS data not in {EMPS}")


def _bits(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float64).view(np.uint64)


def _import(source, map_path, output, capsys):
    """Run the command in this process; returns (exit code, stdout, stderr lines)."""
    code = main(["import", str(source), "--map", str(map_path), "-o", str(output)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip().splitlines()


def _write_map(folder: Path, text: str, name: str = "map.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


# --- MATLAB v7.3 files as MATLAB writes them --------------------------------------------------------------

def _v73_header() -> bytes:
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Sat Dec 14 00:00:00 2024 HDF5 schema 1.00 ."
    return text.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM"


def _v73_numeric(parent, name: str, value) -> None:
    """A MATLAB array as v7.3 stores it: transposed (an N×1 column is an HDF5 (1, N) dataset)."""
    value = np.asarray(value)
    matrix = value.reshape(-1, 1) if value.ndim == 1 else np.atleast_2d(value)
    dataset = parent.create_dataset(name, data=matrix.T)
    matlab_class = {"f": "double" if value.dtype.itemsize == 8 else "single", "u": f"uint{value.dtype.itemsize * 8}",
                    "i": f"int{value.dtype.itemsize * 8}", "b": "logical"}[value.dtype.kind]
    dataset.attrs["MATLAB_class"] = np.bytes_(matlab_class)


def _v73_char(parent, name: str, text: str) -> None:
    dataset = parent.create_dataset(name, data=np.array([[ord(c)] for c in text], dtype=np.uint16))
    dataset.attrs["MATLAB_class"] = np.bytes_("char")
    dataset.attrs["MATLAB_int_decode"] = np.int32(2)


def _write_v73(path: Path, variables: dict, controldesk: dict | None = None) -> Path:
    """A v7.3 .mat file: 512-byte userblock with MATLAB's header, then HDF5.

    ``controldesk`` = {struct name: (time, [(name, data), ...])} adds ControlDesk structs: X is a 1×1
    struct (fields stored directly), Y a 1×k struct array (fields are references into ``#refs#``).
    """
    with h5py.File(path, "w", userblock_size=512) as handle:
        for name, value in variables.items():
            _v73_numeric(handle, name, value)
        references = handle.create_group("#refs#")
        for struct_name, (time, signals) in (controldesk or {}).items():
            group = handle.create_group(struct_name)
            group.attrs["MATLAB_class"] = np.bytes_("struct")
            x_part = group.create_group("X")
            x_part.attrs["MATLAB_class"] = np.bytes_("struct")
            _v73_numeric(x_part, "Data", np.asarray(time).reshape(1, -1))
            _v73_char(x_part, "Name", "Time")
            y_part = group.create_group("Y")
            y_part.attrs["MATLAB_class"] = np.bytes_("struct")
            name_references, data_references = [], []
            for index, (signal_name, data) in enumerate(signals):
                _v73_char(references, f"{struct_name}_n{index}", signal_name)
                _v73_numeric(references, f"{struct_name}_d{index}", np.asarray(data).reshape(1, -1))
                name_references.append(references[f"{struct_name}_n{index}"].ref)
                data_references.append(references[f"{struct_name}_d{index}"].ref)
            for field, items in (("Name", name_references), ("Data", data_references)):
                dataset = y_part.create_dataset(field, data=np.array(items, dtype=h5py.ref_dtype).reshape(-1, 1))
                dataset.attrs["MATLAB_class"] = np.bytes_("cell")
    with path.open("r+b") as stream:
        stream.write(_v73_header())
    return path


def _controldesk_v5(path: Path, time, signals: list, struct_name: str = "run1") -> Path:
    """A ControlDesk MAT export (v5): a struct whose X(1).Data is time and Y(k).Name / Y(k).Data the signals."""
    x_part = np.zeros((1, 1), dtype=[("Name", object), ("Type", object), ("Data", object)])
    x_part[0, 0] = ("Time", "Time", np.asarray(time).reshape(1, -1))
    y_part = np.zeros((1, len(signals)), dtype=[("Name", object), ("Type", object), ("Raster", object), ("Data", object)])
    for index, (name, data) in enumerate(signals):
        y_part[0, index] = (name, "Signal", "Host Service", np.asarray(data).reshape(1, -1))
    scipy.io.savemat(path, {struct_name: {"X": x_part, "Y": y_part, "Description": "capture"}})
    return path


# --- EMPS: the real data -------------------------------------------------------------------------------------

@needs_emps
@pytest.mark.parametrize("file_name", ["DATA_EMPS.mat", "DATA_EMPS_PULSES.mat"])
def test_emps_import_reproduces_the_mat_signals_bit_for_bit(file_name, tmp_path):
    source = EMPS / file_name
    output = tmp_path / "emps.mcap"
    result = subprocess.run([sys.executable, "-m", "workbench.cli", "import", str(source), "--map", str(EMPS_MAP),
                             "-o", str(output)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stderr == "" and sorted(p.name for p in tmp_path.iterdir()) == ["emps.mcap"]

    mat = scipy.io.loadmat(source)
    recording = read_recording(output)
    assert list(recording.channels) == ["x/position_loop"]
    channel = recording.channel("x/position_loop")
    assert channel.units == {"x/pos": "m", "x/ref": "m", "x/force_cmd": "N"}
    np.testing.assert_array_equal(channel.t_ns, np.rint(mat["t"][:, 0] * 1e9).astype(np.int64))
    assert channel.t_ns.dtype == np.int64 and np.all(np.abs(channel.t_s - mat["t"][:, 0]) <= 0.5e-9)
    assert np.array_equal(_bits(channel["x/pos"]), _bits(mat["qm"][:, 0]))
    assert np.array_equal(_bits(channel["x/ref"]), _bits(mat["qg"][:, 0]))
    assert np.array_equal(_bits(channel["x/force_cmd"]), _bits(mat["gtau"][0, 0] * mat["vir"][:, 0]))
    assert channel.t_ns.shape == (24841,)

    metadata = recording.metadata
    assert metadata["source"]["file"] == file_name
    assert metadata["source"]["sha256"] == hashlib.sha256(source.read_bytes()).hexdigest()
    assert metadata["map"]["signals"]["x/force_cmd"]["source"] == "gtau * vir"
    assert math.isclose(metadata["rate_hz"], 1000.0, rel_tol=1e-6)

    from mcap.reader import make_reader   # the mcap library, independent of our reader
    with output.open("rb") as stream:
        attachments = list(make_reader(stream).iter_attachments())
    assert [(a.name, a.media_type, bytes(a.data)) for a in attachments] == [
        ("emps.toml", "application/toml", EMPS_MAP.read_bytes())]
    rerun_check(output)
    assert_decoded_by_mcap_protobuf(output, recording)


# --- other sources built here -----------------------------------------------------------------------------

def test_csv_with_units_scale_and_offset(tmp_path, capsys):
    rows = ["# exported by the lab rig", "time_ms;pos_mm;i_A [mA];temp"]
    for k in range(6):
        rows.append(f"{0.5 * k};{0.1 * k - 0.25};{1000 + k};{20 + k}")
    source = tmp_path / "rig.csv"
    source.write_text("\n".join(rows) + "\n")
    map_path = _write_map(tmp_path, """
[time]
source = "time_ms"
unit = "ms"
offset = 1.5

[signals]
"x/pos" = { source = "pos_mm", unit = "mm" }
"x/force_cmd" = { source = "2 * `i_A [mA]`", scale = 0.5, offset = -1000, unit = "N" }
"x/temperature" = { source = "temp", unit = "degC" }
"y/i_a" = { source = "`i_A [mA]`", unit = "mA" }
""")
    code, out, err = _import(source, map_path, tmp_path / "out.mcap", capsys)
    assert code == 0 and err == [], err
    assert "6 samples at 2000 Hz" in out
    recording = read_recording(tmp_path / "out.mcap")
    assert set(recording.channels) == {"x/imported", "y/current_loop"}
    x_channel, y_channel = recording.channel("x/imported"), recording.channel("y/current_loop")
    np.testing.assert_array_equal(x_channel.t_ns, 1_500_000 + 500_000 * np.arange(6))
    np.testing.assert_array_equal(x_channel["x/pos"], np.array([0.1 * k - 0.25 for k in range(6)]) * 1e-3)
    np.testing.assert_array_equal(x_channel["x/force_cmd"], np.arange(6, dtype=float))
    np.testing.assert_array_equal(x_channel["x/temperature"], 20.0 + np.arange(6))
    np.testing.assert_array_equal(y_channel["y/i_a"], (1000.0 + np.arange(6)) * 1e-3)
    assert x_channel.units == {"x/pos": "m", "x/force_cmd": "N", "x/temperature": "degC"}
    assert y_channel.units == {"y/i_a": "A"}


def test_mat_v73_variables_are_read_transposed_with_scalars_broadcast(tmp_path, capsys):
    rng = np.random.default_rng(3)
    t = np.arange(200) * 1e-4
    qm, vir = rng.normal(size=200), rng.normal(size=200)
    source = _write_v73(tmp_path / "run.mat", {"t": t, "qm": qm, "vir": vir, "gtau": np.array([[35.15]]),
                                               "index": np.arange(200, dtype=np.int32)})
    with h5py.File(source, "r") as handle:
        assert handle["qm"].shape == (1, 200) and handle.userblock_size == 512
    assert source.read_bytes()[:10] == b"MATLAB 7.3"
    map_path = _write_map(tmp_path, """
time = "t"
[signals]
"x/pos" = "qm"
"x/force_cmd" = "gtau * vir"
"x/sample" = { source = "index", unit = "1" }
""")
    code, _, err = _import(source, map_path, tmp_path / "out.mcap", capsys)
    assert code == 0, err
    channel = read_recording(tmp_path / "out.mcap").channel("x/imported")
    assert np.array_equal(_bits(channel["x/pos"]), _bits(qm))
    assert np.array_equal(_bits(channel["x/force_cmd"]), _bits(35.15 * vir))
    np.testing.assert_array_equal(channel["x/sample"], np.arange(200.0))
    np.testing.assert_array_equal(channel.t_ns, 100_000 * np.arange(200))


_CONTROLDESK_MAP = """
[time]
source = "time"
[signals]
"x/pos" = { source = "qm", unit = "mm" }
"x/force_cmd" = { source = '`"Model Root"/"Drive"/"u"` * 2', unit = "N" }
"""


@pytest.mark.parametrize("version", ["v5", "v7.3"])
def test_controldesk_struct_layout(version, tmp_path, capsys):
    time = np.arange(50) * 1e-3
    qm, u = np.linspace(0, 20, 50), np.cos(np.arange(50.0)).astype(np.float32)
    signals = [('"Model Root"/"Encoder"/"qm"', qm), ('"Model Root"/"Drive"/"u"', u)]
    if version == "v5":
        source = _controldesk_v5(tmp_path / "capture.mat", time, signals)
    else:
        source = _write_v73(tmp_path / "capture.mat", {"unrelated": np.ones(3)}, {"run1": (time, signals)})
    code, _, err = _import(source, _write_map(tmp_path, _CONTROLDESK_MAP), tmp_path / "out.mcap", capsys)
    assert code == 0, err
    recording = read_recording(tmp_path / "out.mcap")
    channel = recording.channel("x/position_loop")
    np.testing.assert_array_equal(channel["x/pos"], qm * 1e-3)
    assert np.array_equal(_bits(channel["x/force_cmd"]), _bits(u.astype(np.float64) * 2))
    np.testing.assert_array_equal(channel.t_ns, np.rint(time * 1e9).astype(np.int64))
    assert recording.metadata["source"]["layout"] == "controldesk"
    assert recording.metadata["source"]["struct"] == "run1"


def test_a_map_chooses_one_of_several_controldesk_structs(tmp_path, capsys):
    source, _ = _two_controldesk_structs(tmp_path)
    map_path = _write_map(tmp_path, 'source = { struct = "run2" }\ntime = "Time"\n[signals]\n"x/pos" = "qm"\n')
    code, _, err = _import(source, map_path, tmp_path / "out.mcap", capsys)
    assert code == 0, err
    assert read_recording(tmp_path / "out.mcap").metadata["source"]["struct"] == "run2"


# --- properties ---------------------------------------------------------------------------------------------

finite_floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(finite_floats, finite_floats), min_size=2, max_size=40))
def test_csv_round_trip_is_bit_exact(tmp_path_factory, rows):
    folder = tmp_path_factory.mktemp("csv")
    source = folder / "data.csv"
    source.write_text("t,f\n" + "".join(f"{k * 1e-3!r},{value!r}\n" for k, (value, _) in enumerate(rows)))
    map_path = _write_map(folder, 'time = "t"\n[signals]\n"x/force_cmd" = "f"\n')
    assert main(["import", str(source), "--map", str(map_path), "-o", str(folder / "out.mcap")]) == 0
    channel = read_recording(folder / "out.mcap").channel("x/position_loop")
    assert np.array_equal(_bits(channel["x/force_cmd"]), _bits(np.array([value for value, _ in rows])))


_LITERALS = {"two": "2", "half": "0.5", "three": "3"}   # numbers, named so that Python's eval sees float64


def _expressions():
    leaves = st.sampled_from(["a", "b", "c"] + list(_LITERALS))
    return st.recursive(leaves, lambda inner: st.one_of(
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**"]), inner).map(lambda p: f"({p[0]} {p[1]} {p[2]})"),
        inner.map(lambda e: f"-{e}"), inner.map(lambda e: f"abs({e})")), max_leaves=8)


@settings(max_examples=200, deadline=None)
@given(_expressions())
def test_expressions_evaluate_as_numpy_does(text):
    variables = {"a": np.array([1.5, -2.0, 0.0]), "b": np.array([3.0, 0.25, -1.0]), "c": np.float64(35.15)}
    reference = dict(variables, **{name: np.float64(number) for name, number in _LITERALS.items()})
    with np.errstate(all="ignore"):
        expected = eval(text, {"__builtins__": {}, "abs": np.abs}, reference)
    for name, number in _LITERALS.items():
        text = text.replace(name, number)
    got = evaluate(parse_expression(text, where="test"), variables)
    assert np.array_equal(np.asarray(got), np.asarray(expected, dtype=np.float64), equal_nan=True)


# --- bad input ----------------------------------------------------------------------------------------------

_GOOD_CSV = "t,pos,force\n" + "".join(f"{k * 1e-3},{k * 1e-4},{k % 7 - 3.5}\n" for k in range(40))
_GOOD_MAP = 'time = "t"\n[signals]\n"x/pos" = "pos"\n"x/force_cmd" = { source = "force", unit = "N" }\n'


def _csv(text: str):
    def build(folder: Path):
        (folder / "data.csv").write_text(text)
        return folder / "data.csv", _write_map(folder, _GOOD_MAP)
    return build


def _csv_map(map_text: str):
    def build(folder: Path):
        (folder / "data.csv").write_text(_GOOD_CSV)
        return folder / "data.csv", _write_map(folder, map_text)
    return build


def _emps_damaged(damage):
    def build(folder: Path):
        data = bytearray((EMPS / "DATA_EMPS.mat").read_bytes())
        (folder / "DATA_EMPS.mat").write_bytes(damage(data))
        return folder / "DATA_EMPS.mat", EMPS_MAP
    return build


def _flip(*positions):
    def damage(data: bytearray) -> bytes:
        for position in positions:
            data[int(position * len(data)) if isinstance(position, float) else position] ^= 0x10
        return bytes(data)
    return damage


def _v73_damaged(damage):
    def build(folder: Path):
        source = _write_v73(folder / "run.mat", {"t": np.arange(100) * 1e-3, "pos": np.zeros(100)})
        source.write_bytes(damage(bytearray(source.read_bytes())))
        return source, _write_map(folder, 'time = "t"\n[signals]\n"x/pos" = "pos"\n')
    return build


def _csv_bytes(data: bytes):
    def build(folder: Path):
        (folder / "data.csv").write_bytes(data)
        return folder / "data.csv", _write_map(folder, _GOOD_MAP)
    return build


def _missing_mat_variable(folder: Path):
    return EMPS / "DATA_EMPS.mat", _write_map(folder, 'time = "t"\n[signals]\n"x/pos" = "qmm"\n')


def _two_controldesk_structs_map(map_head: str):
    def build(folder: Path):
        source = folder / "capture.mat"
        time, signals = np.arange(5) * 1e-3, [("qm", np.zeros(5))]
        _controldesk_v5(source, time, signals)
        contents = scipy.io.loadmat(source)
        scipy.io.savemat(source, {"run1": contents["run1"], "run2": contents["run1"]})
        return source, _write_map(folder, map_head + 'time = "time"\n[signals]\n"x/pos" = "qm"\n')
    return build


_two_controldesk_structs = _two_controldesk_structs_map("")


def _mat_v5(variables: dict):
    def build(folder: Path):
        scipy.io.savemat(folder / "run.mat", variables)
        return folder / "run.mat", EMPS_MAP
    return build


_n = np.arange(30) * 1e-3
_BAD_INPUTS = {
    "truncated v5 .mat": (_emps_damaged(lambda data: bytes(data[: len(data) * 3 // 5])), ["DATA_EMPS.mat", "truncated"]),
    "truncated v5 .mat header": (_emps_damaged(lambda data: bytes(data[:100])), ["DATA_EMPS.mat"]),
    "flipped bit early in a v5 .mat": (_emps_damaged(_flip(0.05)), ["DATA_EMPS.mat", "damaged"]),
    "flipped bit mid v5 .mat": (_emps_damaged(_flip(0.5)), ["DATA_EMPS.mat", "damaged"]),
    "flipped bit late in a v5 .mat": (_emps_damaged(_flip(0.97)), ["DATA_EMPS.mat", "damaged"]),
    "flipped bit in the v5 version tag": (_emps_damaged(_flip(126)), ["DATA_EMPS.mat"]),
    "truncated v7.3 .mat": (_v73_damaged(lambda data: bytes(data[: len(data) // 2])), ["run.mat", "v7.3"]),
    "flipped bit in the HDF5 signature": (_v73_damaged(_flip(513)), ["run.mat"]),
    "truncated CSV": (_csv(_GOOD_CSV[: _GOOD_CSV.index("\n0.02,") + 8]), ["data.csv", "line 22", "truncated"]),
    "flipped bit in a CSV number": (_csv(_GOOD_CSV.replace("0.039", "0.0y9")), ["data.csv", "line 41", "'t'", "0.0y9"]),
    "CSV not UTF-8": (_csv_bytes(_GOOD_CSV[:40].encode() + b"\xff\xfe" + _GOOD_CSV[40:].encode()), ["data.csv", "UTF-8"]),
    "map column that does not exist": (_csv_map('time = "t"\n[signals]\n"x/pos" = "pos_mm"\n'), ["'pos_mm'", "pos, t"]),
    "map variable that does not exist in a .mat": (_missing_mat_variable, ["'qmm'", "qm", "vir"]),
    "time column that does not exist": (_csv_map('time = "time"\n[signals]\n"x/pos" = "pos"\n'), ["time", "'time'"]),
    "NaN in CSV": (_csv(_GOOD_CSV.replace("\n0.005,0.0005,1.5", "\n0.005,nan,1.5")), ["x/pos", "NaN or inf", "sample 6"]),
    "inf in CSV": (_csv(_GOOD_CSV.replace(",1.5\n", ",inf\n", 1)), ["x/force_cmd", "NaN or inf"]),
    "NaN in time": (_csv(_GOOD_CSV.replace("\n0.003,", "\nnan,")), ["time", "NaN or inf"]),
    "NaN in a .mat": (_mat_v5({"t": _n, "qm": np.where(_n > 0.01, np.nan, _n), "qg": _n, "gtau": 2.0, "vir": _n}),
                      ["x/pos", "NaN or inf"]),
    "inf from an expression": (_mat_v5({"t": _n, "qm": _n, "qg": _n, "gtau": 2.0, "vir": np.full(30, 1e308)}),
                               ["x/force_cmd", "NaN or inf"]),
    "time going back": (_csv(_GOOD_CSV.replace("\n0.007,", "\n0.002,")), ["time", "strictly increasing", "sample 8"]),
    "time repeated": (_csv(_GOOD_CSV.replace("\n0.004,", "\n0.003,")), ["time", "strictly increasing"]),
    "negative time": (_csv(_GOOD_CSV.replace("\n0.0,", "\n-0.001,")), ["time", "offset"]),
    "one sample": (_csv("t,pos,force\n0,1,2\n"), ["time", "2 samples"]),
    "position in newtons": (_csv_map('time = "t"\n[signals]\n"x/pos" = { source = "pos", unit = "N" }\n'),
                            ["x/pos", "'N'", "'m'", "mm"]),
    "force in metres": (_csv_map('time = "t"\n[signals]\n"x/force_cmd" = { source = "force", unit = "m" }\n'),
                        ["x/force_cmd", "'m'", "'N'"]),
    "time in metres": (_csv_map('time = { source = "t", unit = "m" }\n[signals]\n"x/pos" = "pos"\n'), ["time", "'m'", "ms"]),
    "non-canonical signal without a unit": (_csv_map('time = "t"\n[signals]\n"x/temperature" = "pos"\n'),
                                            ["x/temperature", "unit"]),
    "function call in an expression": (_csv_map('time = "t"\n[signals]\n"x/pos" = "__import__(\'os\').getcwd()"\n'),
                                       ["x/pos", "abs(x)"]),
    "attribute in an expression": (_csv_map('time = "t"\n[signals]\n"x/pos" = "pos.real"\n'), ["x/pos", "Attribute"]),
    "comparison in an expression": (_csv_map('time = "t"\n[signals]\n"x/pos" = "pos > 0"\n'), ["x/pos", "Compare"]),
    "syntax error in an expression": (_csv_map('time = "t"\n[signals]\n"x/pos" = "pos *"\n'), ["x/pos", "not an expression"]),
    "a number where a series belongs": (_csv_map('time = "t"\n[signals]\n"x/pos" = "2.0"\n'), ["x/pos", "one number"]),
    "several ControlDesk structs": (_two_controldesk_structs, ["capture.mat", "run1, run2", "struct ="]),
    "ControlDesk struct that is not there": (_two_controldesk_structs_map('source = { struct = "run3" }\n'),
                                             ["'run3'", "run1, run2"]),
    "not TOML": (_csv_map('time = "t"\n[signals\n'), ["map.toml", "TOML"]),
    "misspelled key": (_csv_map('time = "t"\n[signals]\n"x/pos" = { source = "pos", scael = 2 }\n'), ["x/pos", "'scael'", "scale"]),
    "no time": (_csv_map('[signals]\n"x/pos" = "pos"\n'), ["time"]),
    "bad signal name": (_csv_map('time = "t"\n[signals]\n"X/Pos" = "pos"\n'), ["X/Pos", "axis/quantity"]),
    "scale not a number": (_csv_map('time = "t"\n[signals]\n"x/pos" = { source = "pos", scale = "2" }\n'), ["x/pos", "scale"]),
}


@needs_emps
@pytest.mark.parametrize("case", list(_BAD_INPUTS))
def test_bad_input_gives_one_line_exit_2_and_no_output(case, tmp_path, capsys):
    build, named = _BAD_INPUTS[case]
    inputs = tmp_path / "in"
    inputs.mkdir()
    outputs = tmp_path / "out"
    outputs.mkdir()
    source, map_path = build(inputs)
    code, out, err = _import(source, map_path, outputs / "out.mcap", capsys)
    assert code == 2, (out, err)
    assert len(err) == 1, err
    assert err[0].startswith("workbench import: error: ")
    for word in named:
        assert word in err[0], err[0]
    assert list(outputs.iterdir()) == []


def test_missing_files_and_folders_are_named(tmp_path, capsys):
    source, map_path = _csv(_GOOD_CSV)(tmp_path)
    for arguments, named in [((tmp_path / "nothing.csv", map_path, tmp_path / "o.mcap"), "nothing.csv"),
                             ((source, tmp_path / "nothing.toml", tmp_path / "o.mcap"), "nothing.toml"),
                             ((source, map_path, tmp_path / "no" / "o.mcap"), "-o"),
                             ((tmp_path / "map.toml", map_path, tmp_path / "o.mcap"), "unknown kind of file")]:
        code, _, err = _import(*arguments, capsys)
        assert code == 2 and len(err) == 1 and named in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.csv", "map.toml"]


def test_the_command_line_shows_one_line_without_traceback(tmp_path):
    source, map_path = _csv_map('time = "t"\n[signals]\n"x/pos" = { source = "pos", unit = "N" }\n')(tmp_path)
    output = tmp_path / "out.mcap"
    result = subprocess.run([sys.executable, "-m", "workbench.cli", "import", str(source), "--map", str(map_path),
                             "-o", str(output)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr, result.stderr
    assert "x/pos" in result.stderr and not output.exists() and not (tmp_path / "out.mcap.part").exists()


def test_importing_the_command_module_loads_no_file_library():
    code = ("import sys, loggers.lab_import, loggers.signal_map; "
            "print(sorted({'scipy', 'h5py', 'pandas', 'mcap'} & {m.split('.')[0] for m in sys.modules}))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPOSITORY)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
