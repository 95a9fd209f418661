"""Sweeps: the many-settings RLS kernel against the replay's rls, eq. 17 and the design against the
online run, local against a Dask LocalCluster, and the command's table, summary and bad input."""
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings as hypothesis_settings, strategies as st

from loggers.mcap_writer import write_recording
from replay import sweep as sweep_module
from replay.arx_data import arx_data
from replay.identifiers import parse_spec, run_identifier
from replay.sweep import (COLUMNS, parse_grid, rank, rls_sweep, sweep, sweep_data)
from workbench.cli import main
from workbench.design import design_rst
from workbench.errors import InputError
from workbench.metrics import summarize
from workbench.recording import Channel, Recording
from workbench.simulation import SimulationSettings, simulate


@pytest.fixture(scope="module")
def square():
    return simulate(SimulationSettings(experiment="square", controller="adaptive", duration_s=3.0, position_noise_m=2e-7))


@pytest.fixture(scope="module")
def prbs():
    return simulate(SimulationSettings(experiment="prbs", controller="pid", duration_s=3.0, position_noise_m=2e-7, seed=3))


@pytest.fixture(scope="module")
def files(tmp_path_factory, square, prbs):
    folder = tmp_path_factory.mktemp("runs")
    paths = [folder / "square.mcap", folder / "prbs.mcap"]
    for recording, path in zip((square, prbs), paths):
        write_recording(recording, path)
    return paths


GRID = ("rho=0.97:0.999:4", "p0=1,20,1000")


def _grid():
    return [parse_grid(text) for text in GRID]


@pytest.mark.parametrize("axis", ["x", "y"])
def test_kernel_gives_the_replay_rls_estimate_and_errors(prbs, axis):
    data = arx_data(prbs, axis)
    rho = np.array([0.95, 0.97, 0.99, 0.995, 0.999, 1.0, 0.99, 0.9])
    p0 = np.array([1.0, 20.0, 20.0, 1000.0, 3.0, 20.0, 1e5, 0.5])
    skip = data.outputs.size // 100
    result = rls_sweep(data.regressors, data.outputs, data.excited, rho, p0, theta0=data.settings.theta0,
                       threshold=0.01, hold=50, skip=skip)
    for s in range(rho.size):
        run = run_identifier(parse_spec(f"rls:rho={float(rho[s])!r},p0={float(p0[s])!r}"), data)
        scale = np.max(np.abs(run.theta[-1]))
        assert np.max(np.abs(result.theta[s] - run.theta[-1])) <= 1e-12 * scale
        assert result.error_sum_squares[s] == pytest.approx(np.sum(run.errors[skip:] ** 2), rel=1e-12)
    # every setting is computed on its own: a block of one gives the same numbers as the block of all
    alone = rls_sweep(data.regressors, data.outputs, data.excited, rho[3:4], p0[3:4], theta0=data.settings.theta0,
                      threshold=0.01, hold=50, skip=skip)
    assert np.array_equal(alone.theta[0], result.theta[3])


@pytest.mark.parametrize("axis", ["x", "y"])
def test_logged_settings_converge_when_the_online_identifier_did_and_design_as_online(square, axis):
    """The sweep's eq. 17 on the logged settings (ρ 0.99) reproduces the online convergence time (same
    rows, same test); a design's closed-loop poles are those of design_rst on the true plant. (The
    final ρ 0.99 estimate of this short closed-loop run is refused by the guard: A has a root beyond
    1.01; the ρ 0.999 one is not.)"""
    data = sweep_data("square", square, axis)
    table = sweep([data], [parse_grid("rho=0.99,0.999")], workers=1)
    assert len(table) == 2 and list(table["p0"]) == [20.0, 20.0]
    logged, slow = table.iloc[0], table.iloc[1]
    assert logged["converged_at_s"] == pytest.approx(summarize(square)["axes"][axis]["converged_at_s"], abs=1e-12)
    assert logged["design_guard"] != 0 and math.isnan(logged["closed_loop_radius"])
    assert slow["design_reason"] == "ok" and slow["design_plant"] == "true"
    theta = slow[["a1", "a2", "b0", "b1"]].to_numpy(float)
    design = design_rst([1.0, theta[0], theta[1]], [theta[2], theta[3]], [1.0, slow["am1"], slow["am2"]],
                        A0=[1.0, 0.0, 0.0], integral=True)
    true = data.reference_theta
    poles = design.closed_loop_poles(np.array([1.0, true[0], true[1]]), np.array([true[2], true[3]]))
    assert slow["closed_loop_radius"] == pytest.approx(np.max(np.abs(poles)), rel=1e-9)


def test_sweep_table_has_every_combination_sorted(square, prbs):
    datas = [sweep_data("square", square, "x"), sweep_data("prbs", prbs, "y")]
    table = sweep(datas, _grid(), workers=1)
    assert tuple(table.columns) == COLUMNS
    assert len(table) == 2 * 12
    assert list(table["setting"]) == list(range(12)) * 2
    assert list(table["recording"]) == ["square"] * 12 + ["prbs"] * 12
    assert np.allclose(sorted(set(table["rho"])), np.linspace(0.97, 0.999, 4))
    assert set(table["p0"]) == {1.0, 20.0, 1000.0}
    assert np.all(np.isfinite(table["prediction_nrmse"])) and np.all(table["prediction_nrmse"] > 0)
    per_axis, overall = rank(table, by="prediction_nrmse", top=3)
    assert len(per_axis) == 6 and len(overall) == 3
    best = table[table["recording"] == "square"]["prediction_nrmse"].min()
    assert per_axis.iloc[0]["prediction_nrmse"] == best


def test_local_processes_and_a_dask_local_cluster_give_identical_tables(square, prbs, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")
    datas = [sweep_data(name, recording, axis) for name, recording in (("square", square), ("prbs", prbs))
             for axis in ("x", "y")]
    axes = _grid()
    in_process = sweep(datas, axes, workers=1)
    monkeypatch.setattr(sweep_module, "IN_PROCESS_STEPS", 0)  # make even this small sweep use the process pool
    pool = sweep(datas, axes, workers=2)
    pd.testing.assert_frame_equal(pool, in_process, check_exact=True)
    # no dashboard (its port may be taken: a warning), worker logs at CRITICAL only
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as cluster, distributed.Client(cluster) as client:
        on_cluster = sweep(datas, axes, workers=2, scheduler=client)
        by_address = sweep(datas[:1], axes, scheduler=cluster.scheduler_address)
    pd.testing.assert_frame_equal(on_cluster, in_process, check_exact=True)
    pd.testing.assert_frame_equal(by_address, in_process.iloc[:12], check_exact=True)


@given(start=st.floats(0.5, 1.0), stop=st.floats(0.5, 1.0), count=st.integers(2, 50))
@hypothesis_settings(max_examples=50, deadline=None)
def test_a_range_has_count_values_from_start_to_stop(start, stop, count):
    grid = parse_grid(f"rho={start!r}:{stop!r}:{count}")
    assert len(grid.values) == count
    assert grid.values[0] == start and grid.values[-1] == pytest.approx(stop, abs=1e-15)


def test_a_list_keeps_its_order_and_a_single_value_is_one_setting():
    assert parse_grid("p0=1000, 1,20").values == (1000.0, 1.0, 20.0)
    assert parse_grid("am1=-1.9").values == (-1.9,)
    assert parse_grid("rho=0.99:0.99:1").values == (0.99,)


@pytest.mark.parametrize("text, named", [
    ("lambda=0.9", "unknown key 'lambda'"), ("rho", "expected KEY="), ("rho=0.9:1.0:0", "COUNT must be"),
    ("rho=0.9:1.0:2.5", "COUNT must be"), ("rho=0.9:1.0", "START:STOP:COUNT"), ("rho=1.5", "rho must be"),
    ("rho=0:0.9:3", "rho must be"), ("p0=-1,2", "p0 must be"), ("p0=1,,2", "empty value"), ("p0=abc", "not a number"),
    ("am1=nan", "am1 must be"), ("rho=0.9:0.99:1", "COUNT 1 needs"), ("p0=", "empty value"),
])
def test_bad_grids_name_what_is_wrong(text, named):
    with pytest.raises(InputError) as error:
        parse_grid(text)
    assert named in str(error.value)


def test_the_command_writes_the_table_and_prints_the_ranking(files, tmp_path, capsys, square, prbs):
    parquet, csv = tmp_path / "results.parquet", tmp_path / "results.csv"
    arguments = ["sweep", *map(str, files), "--grid", GRID[0], "--grid", GRID[1], "--no-progress"]
    assert main([*arguments, "-o", str(parquet)]) == 0
    printed = capsys.readouterr().out
    assert "best prediction_nrmse per recording axis (12 settings each" in printed
    assert "best mean prediction_nrmse over all recording axes" in printed
    assert main([*arguments, "-o", str(csv), "--axis", "x", "--rank-by", "theta_error", "--workers", "1"]) == 0
    table = pd.read_parquet(parquet)
    assert tuple(table.columns) == COLUMNS and len(table) == 2 * 2 * 12
    expected = sweep([sweep_data(str(path), recording, axis) for path, recording in zip(files, (square, prbs))
                      for axis in ("x", "y")], _grid(), workers=1)
    pd.testing.assert_frame_equal(table, expected, check_exact=True)
    from_csv = pd.read_csv(csv)
    assert len(from_csv) == 2 * 12 and set(from_csv["axis"]) == {"x"}
    assert np.allclose(from_csv["a1"], expected[expected["axis"] == "x"]["a1"], rtol=1e-15, atol=0)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["results.csv", "results.parquet"]


def test_the_progress_bar_goes_to_stderr(files, tmp_path, capsys):
    assert main(["sweep", str(files[1]), "--grid", "rho=0.98,0.99", "--axis", "y"]) == 0
    captured = capsys.readouterr()
    assert "sweep" in captured.err and "2/2" in captured.err
    assert "sweep:" not in captured.out


def _no_force_file(folder):
    t_ns = np.arange(100, dtype=np.int64) * 1_000_000
    recording = Recording({"x/loop": Channel("x/loop", t_ns, {"x/pos": np.zeros(100)}, {"x/pos": "m"})})
    path = folder / "no_force.mcap"
    write_recording(recording, path)
    return path


@pytest.mark.parametrize("extra, named", [
    (["--grid", "gain=1"], "unknown key 'gain'"),
    (["--grid", "rho=0.9:0.99:0"], "COUNT must be"),
    (["--grid", "rho=1.01"], "rho must be"),
    (["--grid", "rho=0.9", "--grid", "rho=0.95"], "more than once"),
    (["--grid", "am1=0", "--grid", "am2=1.5"], "unit circle"),
    (["--top", "0"], "--top"),
    (["--workers", "0"], "--workers"),
    (["MISSING"], "no such file"),
    (["NO_FORCE"], "missing: x/force_cmd"),
    (["NO_FORCE", "--axis", "y"], "y/pos and y/force_cmd"),
])
def test_bad_input_is_one_line_exit_2_and_leaves_no_output(files, tmp_path, capsys, extra, named):
    output = tmp_path / "out" / "results.parquet"
    output.parent.mkdir()
    extra = [str(tmp_path / "missing.mcap") if item == "MISSING" else
             str(_no_force_file(tmp_path)) if item == "NO_FORCE" else item for item in extra]
    assert main(["sweep", str(files[0]), *extra, "-o", str(output), "--no-progress"]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and named in error and "Traceback" not in error, error
    assert list(output.parent.iterdir()) == []


def test_an_output_of_another_kind_or_in_a_missing_folder_is_refused(files, tmp_path, capsys):
    assert main(["sweep", str(files[0]), "-o", str(tmp_path / "results.json")]) == 2
    assert ".parquet or .csv" in capsys.readouterr().err
    assert main(["sweep", str(files[0]), "-o", str(tmp_path / "no" / "results.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_kernel_refuses_bad_arguments():
    phi, y, excited = np.zeros((10, 4)), np.zeros(10), np.zeros(10, bool)
    with pytest.raises(ValueError, match="rho"):
        rls_sweep(phi, y, excited, np.array([1.5]), np.array([1.0]), theta0=np.zeros(4), threshold=0.01, hold=5)
    with pytest.raises(ValueError, match="regressors"):
        rls_sweep(phi[:, :3], y, excited, np.array([0.9]), np.array([1.0]), theta0=np.zeros(4), threshold=0.01, hold=5)
