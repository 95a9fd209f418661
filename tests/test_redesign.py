"""Offline controller redesign: it reproduces the online designs, its poles and predictions agree with
python-control, its loop simulation with the linear closed loop, and the command refuses bad input cleanly."""
import json
import subprocess
import sys

import control
import numpy as np
import pytest

from loggers.mcap_reader import read_recording
from loggers.mcap_writer import write_recording
from loggers.run_files import write_run
from replay.redesign import (DesignSettings, GuardSettings, adopted_design_samples, guard_settings,
                             logged_design_settings, logged_rst, online_observer, parse_observer, redesign,
                             reproduce_online, simulate_identified_loop)
from workbench.cli import main
from workbench.errors import InputError
from workbench.metrics import summarize
from workbench.recording import Channel, Recording
from workbench.simulation import SimulationSettings, simulate

PERIOD = 1e-3
#: Åström & Wittenmark's DC motor (TEST-VECTORS.md), h = 0.5: θ and the desired Am.
MOTOR_THETA = np.array([-1.606531, 0.606531, 0.106531, 0.090204])
MOTOR_AM = (-1.320479, 0.496585)


@pytest.fixture(scope="module")
def square():
    """The paper's adaptive square wave (9 s, both axes) in memory and as an MCAP file."""
    return simulate(SimulationSettings(experiment="square", controller="adaptive"))


@pytest.fixture(scope="module")
def square_file(square, tmp_path_factory):
    path = tmp_path_factory.mktemp("redesign") / "square.mcap"
    write_run(square, summarize(square), path, command=["test"])
    return path


def _motor_settings(integral, A0=None):
    return DesignSettings(am1=MOTOR_AM[0], am2=MOTOR_AM[1], integral=integral,
                          A0=online_observer(integral) if A0 is None else A0)


# reproduction of the online controller -------------------------------------------------------------------
@pytest.mark.parametrize("axis", ["x", "y"])
def test_redesign_with_the_papers_am_reproduces_every_online_design(square, square_file, axis):
    for recording in (square, read_recording(square_file)):
        settings = logged_design_settings(recording.metadata, axis)
        assert settings.source == "logged" and (settings.am1, settings.am2) == ((-1.93, 0.938) if axis == "x" else (-1.935, 0.938))
        found = reproduce_online(recording, axis, settings, guard=guard_settings(recording.metadata, axis))
        assert found.designs > 10 and found.refused == 0
        assert found.max_relative_error <= 1e-9


def test_another_am_does_not_reproduce_the_online_designs(square):
    settings = DesignSettings(am1=-1.8727, am2=0.8804, integral=True, A0=online_observer(True))
    found = reproduce_online(square, "x", settings)
    assert found.max_relative_error > 1e-3


# the design against independent references ---------------------------------------------------------------
@pytest.mark.parametrize("axis", ["x", "y"])
def test_closed_loop_poles_are_the_roots_of_a0_am_and_agree_with_python_control(square, axis):
    t_ns, theta, rst = logged_rst(square, axis)
    k = adopted_design_samples(rst)[-1]
    settings = logged_design_settings(square.metadata, axis)
    design = redesign(theta[k], settings, period_s=PERIOD)
    A, B = design.A, design.B
    # python-control: y = G u, u = -K y (+ T u_c / R): poles of feedback(G, K)
    loop = control.feedback(control.tf(B, A, PERIOD), control.tf(design.S, design.R, PERIOD))
    reference_poles = np.sort_complex(control.poles(loop))
    desired = np.sort_complex(np.roots(np.polymul(settings.A0, settings.Am)))
    # the double observer root at 0 is only determined to ~sqrt(eps) by any root finder
    for poles in (design.poles, reference_poles):
        assert poles.size == desired.size == 4
        assert np.max(np.abs(np.sort_complex(poles) - desired)) < 1e-6
    assert np.max(np.abs(design.characteristic - np.polymul(settings.A0, settings.Am))) < 1e-12


@pytest.mark.parametrize("axis", ["x", "y"])
def test_step_and_load_predictions_agree_with_python_control(square, axis):
    t_ns, theta, rst = logged_rst(square, axis)
    design = redesign(theta[adopted_design_samples(rst)[-1]], logged_design_settings(square.metadata, axis),
                      period_s=PERIOD, load_N=15.0)
    characteristic = design.characteristic
    reference = control.tf(np.polymul(design.B, design.T), characteristic, PERIOD)
    info = control.step_info(reference, SettlingTimeThreshold=0.02)
    assert design.step.static_gain == pytest.approx(1.0, abs=1e-9)
    assert design.step.overshoot_percent == pytest.approx(info["Overshoot"], rel=1e-9)
    assert design.step.settling_time_s == pytest.approx(info["SettlingTime"], abs=1.01 * PERIOD)
    load = control.tf(np.polymul(design.B, design.R) * 15.0, characteristic, PERIOD)
    _, deviation_mm = control.step_response(load, T=np.arange(2000) * PERIOD)
    peak = np.argmax(np.abs(deviation_mm))
    assert design.load.peak_deviation_um == pytest.approx(deviation_mm[peak] * 1e3, rel=1e-9)
    assert abs(design.load.static_deviation_um) < 1e-6  # integral action
    assert 0 < design.load.recovery_time_s < 0.5


def test_test_vector_designs_with_and_without_integral_action():
    """TEST-VECTORS.md: the DC motor, no cancellation; A0 = q (load gain 1.241256) and, with integral
    action, A0 = q² (R = (q − 1)(q + 0.509448), S = 7.289951 q² − 9.820329 q + 3.425524)."""
    guard = GuardSettings(max_pole_radius=1.01)
    plain = redesign(MOTOR_THETA, _motor_settings(False), period_s=0.5, guard=guard, load_N=1.0)
    assert np.allclose(plain.R, [1, 0.111105], atol=2e-6) and np.allclose(plain.S, [1.642216, -0.747070], atol=2e-6)
    assert np.allclose(plain.T, [0.895146, 0], atol=2e-6)
    assert plain.load.static_deviation_um == pytest.approx(1.241256e3, rel=1e-5)
    integral = redesign(MOTOR_THETA, _motor_settings(True), period_s=0.5, guard=guard, load_N=1.0)
    assert np.allclose(integral.R, np.polymul([1, -1], [1, 0.509448]), atol=2e-6)
    assert np.allclose(integral.S, [7.289951, -9.820329, 3.425524], atol=2e-5)
    assert abs(integral.load.static_deviation_um) < 1e-6


# the loop simulation on the identified model ------------------------------------------------------------------
@pytest.mark.parametrize("observer", ["online", "roots:0.5,0.5", "roots:0.3+0.2j,0.3-0.2j,0.1"])
def test_unsaturated_loop_simulation_is_the_linear_closed_loop(observer):
    A0, spec = parse_observer(observer, integral=True)
    design = redesign(MOTOR_THETA, _motor_settings(True, A0), period_s=0.5, guard=GuardSettings())
    reference = np.repeat([0.0, 1e-3, -2e-3, 0.5e-3], 40)
    position, force, saturated = simulate_identified_loop(design, reference, force_limit_N=None)
    linear = control.forced_response(control.tf(np.polymul(design.B, design.T), design.characteristic, 0.5),
                                     U=reference * 1e3).outputs
    assert np.max(np.abs(position * 1e3 - linear)) < 1e-9 and not saturated.any()


def test_saturated_loop_with_the_online_observer_is_the_online_anti_windup_form():
    """A0 = q^d: v = T u_c − S y − (R − q^d) w with w the saturated own output (controllers.rst_output)."""
    from workbench.controllers import rst_output

    design = redesign(MOTOR_THETA, _motor_settings(True), period_s=0.5)
    reference = np.repeat([0.0, 10e-3, 0.0], 30)
    position, force, saturated = simulate_identified_loop(design, reference, force_limit_N=2.0)
    assert saturated.any()
    y, w, uc = np.zeros(3), np.zeros(3), np.zeros(3)
    for t in range(reference.size):
        y = np.r_[position[t] * 1e3, y[:2]]
        uc = np.r_[reference[t] * 1e3, uc[:2]]
        value = rst_output(design.R, design.S, design.T, uc, y, w)
        assert min(max(value, -2.0), 2.0) == pytest.approx(force[t], abs=1e-9)
        w = np.r_[0.0, min(max(value, -2.0), 2.0), w[1]]


@pytest.mark.parametrize("text, integral, named", [
    ("roots:1.2,0", True, "not inside the unit circle"), ("roots:0.5", True, "degree 1"),
    ("poly:2,1", False, "monic"), ("roots:0.2+0.1j,0.3", True, "conjugate pairs"), ("zeros:0,0", True, "unknown form"),
    ("roots:a,b", True, "must be a number"),
])
def test_bad_observers_name_what_is_accepted(text, integral, named):
    with pytest.raises(InputError, match="accepted") as error:
        parse_observer(text, integral=integral)
    assert named in str(error.value)


# the command ------------------------------------------------------------------------------------------------
def _redesign(*arguments):
    return main(["redesign", *map(str, arguments)])


def test_command_with_the_papers_am_reproduces_and_resimulates_the_logged_run(square_file, tmp_path, capsys):
    out, new = tmp_path / "x.json", tmp_path / "x.mcap"
    assert _redesign(square_file, "--json", out, "-o", new) == 0
    report = json.loads(out.read_text())
    assert report["design_settings"]["same_as_online"] and report["design_time_rule"] == "last-design"
    assert report["online_reproduction"]["max_relative_error"] <= 1e-9
    assert report["logged_controller_at_design_time"]["relative_difference"] <= 1e-9
    assert report["pole_mismatch"] < 1e-6
    rows = report["resimulation"]
    # the same Am on the same table is the same run
    assert rows["table"] == rows["logged"] and rows["notes"]["table"]["reference_matches_log"]
    assert rows["identified_model"]["overshoot_percent"] == pytest.approx(rows["logged"]["overshoot_percent"], abs=3.0)
    rerun = read_recording(new)
    assert rerun.metadata["redesign"]["am1"] == -1.93 and "summary" in rerun.metadata
    assert "online designs reproduced" in capsys.readouterr().out


def test_command_with_another_am_changes_the_prediction_and_the_rerun(square_file, tmp_path):
    out = tmp_path / "x.json"
    assert _redesign(square_file, "--am1", -1.8727, "--am2", 0.8804, "--json", out) == 0
    report = json.loads(out.read_text())
    assert report["online_reproduction"] is None and not report["design_settings"]["same_as_online"]
    assert report["step_response"]["overshoot_percent"] < 10.0
    rows = report["resimulation"]
    assert rows["table"]["overshoot_percent"] < 10.0 < rows["logged"]["overshoot_percent"]
    assert list(tmp_path.iterdir()) == [out]


def test_a_custom_observer_skips_the_table_and_refuses_an_output(square_file, tmp_path, capsys):
    out = tmp_path / "x.json"
    assert _redesign(square_file, "--observer", "roots:0.5,0.5", "--json", out) == 0
    report = json.loads(out.read_text())
    assert report["resimulation"]["table"] is None and "--observer" in report["resimulation"]["notes"]["table"]["skipped"]
    out.unlink()
    assert _redesign(square_file, "--observer", "roots:0.5,0.5", "--json", out, "-o", tmp_path / "n.mcap") == 2
    assert "--observer online" in capsys.readouterr().err and list(tmp_path.iterdir()) == []


def test_a_recording_without_the_needed_signals_names_them(tmp_path, capsys):
    t_ns = np.arange(200, dtype=np.int64) * 1_000_000
    source = tmp_path / "thin.mcap"
    write_recording(Recording({"x/position_loop": Channel("x/position_loop", t_ns, {"x/pos": np.zeros(200)},
                                                          {"x/pos": "m"})}), source)
    out, new = tmp_path / "r.json", tmp_path / "r.mcap"
    assert _redesign(source, "--json", out, "-o", new) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "x/ref" in error[0] and "x/force_cmd" in error[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thin.mcap"]


@pytest.mark.parametrize("arguments, named", [
    (["--am2", "1.2"], "--am2"), (["--am1", "-2.5"], "unit circle"), (["--am1", "abc"], "--am1"),
    (["--observer", "roots:1.5,0"], "--observer"), (["--no-integral", "--observer", "poly:1,0.2,0.1,0.1,0.1,0.1,0.1,0.1"], "degree 7"),
    (["--at", "99"], "--at"), (["--at", "soon"], "last-design"), (["--identifier", "lms"], "--identifier"),
    (["--load-step", "0"], "--load-step"), (["--load-step", "nan"], "--load-step"), (["--axis", "z"], "--axis"),
    (["--at", "end"], "refused by the design guard"),
])
def test_bad_option_values_give_one_line_exit_2_and_no_output(square_file, tmp_path, capsys, arguments, named):
    out, new = tmp_path / "r.json", tmp_path / "r.mcap"
    assert _exit_code(square_file, *arguments, "--json", out, "-o", new) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and named in error[0] and "Traceback" not in error[0]
    assert list(tmp_path.iterdir()) == []


def _exit_code(*arguments):
    """The exit code of ``workbench redesign``, whether argparse exits or the command returns."""
    try:
        return _redesign(*arguments)
    except SystemExit as stop:
        return stop.code


def test_the_installed_command_prints_no_traceback(square_file, tmp_path):
    out = tmp_path / "r.json"
    result = subprocess.run([sys.executable, "-m", "workbench.cli", "redesign", str(square_file), "--am1", "-1.0",
                             "--am2", "-0.5", "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "--am1 -1.0 --am2 -0.5" in result.stderr and "accepted" in result.stderr and not out.exists()
