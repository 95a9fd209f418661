"""``workbench replay``: online equivalence, the comparison report, calibrated residual tests, bad input."""
import csv
import json
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from replay.comparison import fit_percent, input_independence, ljung_box, simulate_arx
from shared_data import EMPS
from workbench.cli import main

REPOSITORY_MAPS = Path(__file__).resolve().parents[1] / "datasets" / "maps"
ALL_SPECS = ["rls", "rls:rho=0.995,p0=100", "kalman", "ctrls", "window:n=1000", "batch"]
REPORT_FIELDS = {"spec", "kind", "settings", "rank", "convergence", "final_theta", "prediction", "simulation",
                 "whiteness", "independence", "parameter_error"}


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    """A 4 s adaptive square-wave recording, written by the command line as a user would."""
    path = tmp_path_factory.mktemp("square") / "run.mcap"
    result = subprocess.run([sys.executable, "-m", "workbench.cli", "simulate", "--experiment", "square",
                             "--controller", "adaptive", "--duration", "4", "-o", str(path)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return path


@pytest.fixture(scope="module")
def emps(tmp_path_factory):
    source = EMPS / "DATA_EMPS.mat"
    if not source.exists():
        pytest.skip(f"EMPS data not found at {source}")
    path = tmp_path_factory.mktemp("emps") / "emps.mcap"
    assert main(["import", str(source), "--map", str(REPOSITORY_MAPS / "emps.toml"), "-o", str(path)]) == 0
    return path


def _replay(recording, tmp_path, *arguments, specs=ALL_SPECS):
    out = tmp_path / "report.json"
    command = ["replay", str(recording), *arguments, "--json", str(out)]
    for spec in specs:
        command += ["--identifier", spec]
    assert main(command) == 0
    return json.loads(out.read_text())


def _entry(report, spec):
    return next(entry for entry in report["identifiers"] if entry["spec"] == spec)


# online equivalence ---------------------------------------------------------------------------------
@pytest.mark.parametrize("axis", ["x", "y"])
def test_replaying_the_online_rls_reproduces_the_logged_estimate(square, axis, tmp_path, capsys):
    from loggers.mcap_reader import read_recording

    trajectories = tmp_path / "theta.csv"
    report = _replay(square, tmp_path, "--axis", axis, "--trajectories", str(trajectories), specs=["rls"])
    assert "online equivalence (rls)" in capsys.readouterr().out
    equivalence = _entry(report, "rls")["online_equivalence"]
    assert equivalence["reproduced"] and equivalence["relative_difference"] <= 1e-9
    # independently: the CSV against the logged adaptation topic, read by the MCAP reader
    adaptation = read_recording(square).channels[f"{axis}/adaptation"]
    logged = np.column_stack([adaptation[f"{axis}/{p}"] for p in ("a1", "a2", "b0", "b1")])[2:]
    with trajectories.open() as stream:
        rows = list(csv.DictReader(stream))
    replayed = np.array([[float(row[p]) for p in ("a1", "a2", "b0", "b1")] for row in rows])
    assert replayed.shape == logged.shape
    assert np.max(np.abs(replayed - logged)) <= 1e-9 * np.max(np.abs(logged))
    assert [int(row["t_ns"]) for row in rows] == adaptation.t_ns[2:].tolist()


# comparison -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("axis", ["x", "y"])
def test_comparison_on_the_square_wave(square, axis, tmp_path, capsys):
    from loggers.mcap_reader import read_recording

    report = _replay(square, tmp_path, "--axis", axis)
    printed = capsys.readouterr().out
    entries = report["identifiers"]
    assert [entry["rank"] for entry in entries] == list(range(1, len(ALL_SPECS) + 1))
    assert {entry["spec"] for entry in entries} == set(ALL_SPECS)
    assert report["true_theta"] is not None and report["convergence_criterion"]["source"] == "recording"
    for entry in entries:
        assert REPORT_FIELDS <= set(entry)
        assert entry["spec"] in printed
        for value in entry["final_theta"].values():
            assert value["ci95_low"] <= value["value"] <= value["ci95_high"]
        assert 0 <= entry["whiteness"]["p_value"] <= 1 and 0 <= entry["independence"]["p_value"] <= 1
        error = entry["parameter_error"]
        assert len(error["t_s"]) == len(error["norm"]) > 100 and error["at_end_of_training"] >= 0
    fits = [entry["simulation"]["fit_percent"] for entry in entries]
    assert fits == sorted(fits, key=lambda fit: -np.inf if fit is None else fit, reverse=True)  # the ranking rule
    # eq. 17 computed as the online code does it: the logged convergence flag rises at the same sample
    adaptation = read_recording(square).channels[f"{axis}/adaptation"]
    online = adaptation.t_s[np.argmax(adaptation[f"{axis}/converged"] > 0)]
    assert _entry(report, "rls")["convergence"]["t_s"] == pytest.approx(online, abs=1e-12)
    # least squares over every row is an unbiased, consistent fit: better held-out prediction than the
    # paper's RLS, whose P winds up during every dwell, and a model that simulates the held-out part
    batch, paper = _entry(report, "batch"), _entry(report, "rls")
    assert batch["prediction"]["nrmse"] < paper["prediction"]["nrmse"]
    assert batch["simulation"]["fit_percent"] > 50
    assert batch["parameter_error"]["relative_at_end_of_training"] < 0.01


def test_comparison_on_the_emps_recording(emps, tmp_path, capsys):
    report = _replay(emps, tmp_path, specs=["rls", "rls:rho=0.999,p0=1000", "ctrls", "window:n=2000", "batch"])
    printed = capsys.readouterr().out
    assert "param err" not in printed  # the true parameters of a real machine are unknown
    assert report["online_settings"] is None and report["convergence_criterion"]["source"] == "defaults"
    assert report["period_s"] == pytest.approx(1e-3, rel=1e-4)
    for entry in report["identifiers"]:
        assert REPORT_FIELDS <= set(entry) and entry["parameter_error"] is None
        assert "online_equivalence" not in entry
    batch = _entry(report, "batch")
    # a double integrator with a small viscous pole: poles near 1, positive B(1)
    poles = sorted(real for real, _ in batch["simulation"]["poles"])
    assert 0.98 < poles[0] < 1.0 and abs(poles[1] - 1.0) < 1e-3
    final = batch["final_theta"]
    assert final["b0"]["value"] + final["b1"]["value"] > 0
    # measured 89.9 % on the 40 % held out; linear ARX with no friction model, so not near 100 %
    assert 70 < batch["simulation"]["fit_percent"] < 99
    assert batch["convergence"]["converged"]


# residual tests: calibration and power ----------------------------------------------------------------
def test_whiteness_and_independence_tests_reject_at_their_nominal_level_on_white_noise():
    generator = np.random.default_rng(7)
    draws, n, lags = 2000, 1600, 25  # 1600 held-out rows: the size from which the tests use 25 lags
    white_rejections = independence_rejections = 0
    noise = generator.standard_normal((draws, n))
    # a strongly correlated input (AR(1), pole 0.95), independent of the residuals
    from scipy.signal import lfilter
    inputs = lfilter([1.0], [1.0, -0.95], generator.standard_normal((draws, n + lags + 200)), axis=1)[:, 200:]
    for e, u in zip(noise, inputs):
        white_rejections += ljung_box(e, lags=lags).rejected
        independence_rejections += input_independence(e, u, lags=lags).rejected
    # binomial(2000, 0.05): 0.05 ± 3 standard deviations (0.0049 each); measured 5.3 % for Ljung-Box
    # at this size over 20 000 draws (it rejects 6.1 % at 400 rows and 25 lags, hence fewer lags there)
    assert 0.035 < white_rejections / draws < 0.065
    assert 0.035 < independence_rejections / draws < 0.065


def test_residual_tests_detect_coloured_residuals_and_dependence_on_the_input():
    generator = np.random.default_rng(8)
    n, lags = 1000, 25
    white = generator.standard_normal(n)
    coloured = white + 0.3 * np.r_[0.0, white[:-1]]
    assert ljung_box(coloured, lags=lags).p_value < 1e-6
    u = generator.standard_normal(n + lags)
    dependent = white + 0.3 * u[lags - 3: lags - 3 + n]  # e(t) depends on u(t−3)
    result = input_independence(dependent, u, lags=lags)
    assert result.dof == lags and result.p_value < 1e-6


def test_simulation_fit_is_100_percent_for_the_true_model_and_matches_the_formula():
    generator = np.random.default_rng(9)
    theta = np.array([-1.9, 0.905, 0.01, 0.008])
    f = generator.standard_normal(500)
    y = np.zeros(500)
    y[:2] = (0.3, 0.2)
    for t in range(2, 500):
        y[t] = -theta[0] * y[t - 1] - theta[1] * y[t - 2] + theta[2] * f[t - 1] + theta[3] * f[t - 2]
    assert fit_percent(y, simulate_arx(theta, y, f)) == pytest.approx(100.0, abs=1e-9)
    y_hat = y + 0.1 * generator.standard_normal(500)
    expected = 100 * (1 - np.linalg.norm(y - y_hat) / np.linalg.norm(y - y.mean()))
    assert fit_percent(y, y_hat) == pytest.approx(expected, rel=1e-12)
    assert fit_percent(y, simulate_arx(np.array([-5.0, 6.0, 0.0, 0.0]), y, f)) == -np.inf  # poles 2 and 3


# trajectories CSV -----------------------------------------------------------------------------------
def test_trajectories_csv_holds_every_identifier_with_its_variances(square, tmp_path, capsys):
    trajectories = tmp_path / "theta.csv"
    specs = ["rls", "window:n=1000", "batch"]
    report = _replay(square, tmp_path, "--trajectories", str(trajectories), specs=specs)
    with trajectories.open() as stream:
        reader = csv.DictReader(stream)
        rows = list(reader)
    assert reader.fieldnames == ["t_ns", "t_s", "identifier", "a1", "a2", "b0", "b1",
                                 "var_a1", "var_a2", "var_b0", "var_b1"]
    assert len(rows) == len(specs) * report["rows"]
    assert [row["identifier"] for row in rows[::report["rows"]]] == specs
    last = [row for row in rows if row["identifier"] == "batch"][-1]
    assert float(last["var_a1"]) > 0 and int(last["t_ns"]) / 1e9 == pytest.approx(float(last["t_s"]))


# convergence bounds of replay.bounds ----------------------------------------------------------------
def test_bounds_are_included_for_rls_and_a_failure_is_reported_not_fatal(square, tmp_path, capsys, monkeypatch):
    fake = types.ModuleType("replay.bounds")
    calls = []

    def convergence_report(data, *, rho, p0):
        calls.append((rho, p0))
        if rho != 0.99:
            raise RuntimeError("no windows")
        return {"persistent_excitation": True, "failing_intervals_s": [], "alpha": np.float64(1.5), "N": 300}
    fake.convergence_report = convergence_report
    monkeypatch.setitem(sys.modules, "replay.bounds", fake)
    report = _replay(square, tmp_path, specs=["rls", "rls:rho=0.995", "batch"])
    printed = capsys.readouterr().out
    assert _entry(report, "rls")["bounds"]["alpha"] == 1.5
    assert "RuntimeError: no windows" in _entry(report, "rls:rho=0.995")["bounds"]["error"]
    assert "bounds" not in _entry(report, "batch") and sorted(calls) == [(0.99, 20.0), (0.995, 20.0)]
    assert "bounds (rls): persistent excitation holds over windows of 300 rows (alpha 1.5)" in printed
    assert "bounds (rls:rho=0.995): not computed (RuntimeError: no windows)" in printed


# bad input ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("arguments, named", [
    (["--axis", "y", "--identifier", "rls"], "missing: y/pos, y/force_cmd"),
    (["--identifier", "rls:lambda=0.9"], "no key 'lambda'; accepted keys: rho, p0"),
    (["--identifier", "rls:rho=1.5"], "rho must be in (0, 1], got '1.5'"),
    (["--identifier", "window:n=2.5"], "n must be a whole number >= 8"),
    (["--identifier", "lms"], "unknown identifier 'lms'; accepted: rls, kalman, ctrls, window, batch"),
    (["--identifier", "batch", "--train-fraction", "1.2"], "--train-fraction must be a finite number > 0 and < 1"),
    (["--identifier", "batch", "--train-fraction", "0.999"], "each part needs at least"),
    (["--identifier", "batch", "--identifier", "batch"], "given twice"),
])
def test_bad_input_gives_one_line_exit_2_and_no_output(emps, arguments, named, tmp_path, capsys):
    out, trajectories = tmp_path / "report.json", tmp_path / "theta.csv"
    try:
        code = main(["replay", str(emps), *arguments, "--json", str(out), "--trajectories", str(trajectories)])
    except SystemExit as exit_:  # argparse's own errors (one line, exit 2) end the parser
        code = exit_.code
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1 and named in error[0], error
    assert list(tmp_path.iterdir()) == []


def test_missing_recording_and_output_folder_are_named(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.mcap"), "--identifier", "rls", "--json", str(tmp_path / "r.json")]) == 2
    assert "none.mcap: no such file" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "none.mcap"), "--identifier", "rls",
                 "--json", str(tmp_path / "no" / "r.json")]) == 2
    assert "--json: folder" in capsys.readouterr().err and list(tmp_path.iterdir()) == []


def test_the_command_line_shows_one_line_without_traceback(emps, tmp_path):
    out = tmp_path / "report.json"
    result = subprocess.run([sys.executable, "-m", "workbench.cli", "replay", str(emps), "--identifier", "rls:p0=-1",
                             "--json", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines() == [
        "workbench replay: error: --identifier 'rls:p0=-1': p0 must be > 0, got '-1'"]
    assert not out.exists()
