"""Replay's foundation: the ARX rows rebuilt from a log, and identifier SPECs."""
import numpy as np
import pytest

from replay.arx_data import arx_data
from replay.identifiers import parse_spec, run_identifier
from workbench.errors import InputError
from workbench.recording import Channel, Recording
from workbench.simulation import SimulationSettings, simulate


@pytest.fixture(scope="module")
def square():
    return simulate(SimulationSettings(experiment="square", controller="adaptive", duration_s=4.0, position_noise_m=2e-7))


@pytest.mark.parametrize("axis", ["x", "y"])
def test_replayed_online_rls_reproduces_the_logged_estimate(square, axis):
    data = arx_data(square, axis)
    run = run_identifier(parse_spec("rls"), data)
    assert run.settings == {"rho": 0.99, "p0": 20.0}
    scale = np.max(np.abs(data.logged_theta))
    assert np.max(np.abs(run.theta - data.logged_theta)) <= 1e-9 * scale


def test_other_settings_give_another_estimate(square):
    data = arx_data(square, "x")
    other = run_identifier(parse_spec("rls:rho=0.995,p0=100"), data)
    assert other.settings == {"rho": 0.995, "p0": 100.0}
    assert np.max(np.abs(other.theta - data.logged_theta)) > 1e-6


@pytest.mark.parametrize("spec", ["kalman", "ctrls", "window:n=400", "batch"])
def test_every_identifier_gives_finite_trajectories_of_the_right_shape(square, spec):
    data = arx_data(square, "y")
    run = run_identifier(parse_spec(spec), data)
    assert run.theta.shape == (data.outputs.size, 4) and run.variance.shape == run.theta.shape
    assert np.all(np.isfinite(run.theta)) and np.all(np.isfinite(run.errors))


def test_batch_least_squares_matches_numpy_lstsq(square):
    data = arx_data(square, "x")
    run = run_identifier(parse_spec("batch"), data)
    expected, *_ = np.linalg.lstsq(data.regressors, data.outputs, rcond=None)
    assert np.allclose(run.theta[-1], expected, rtol=1e-6, atol=0)


@pytest.mark.parametrize("text, named", [
    ("lms", "unknown identifier 'lms'"), ("rls:rho=1.5", "rho must be in (0, 1]"), ("rls:lambda=0.9", "no key 'lambda'"),
    ("window:n=3", "n must be a whole number >= 8"), ("kalman:q=-1", "q must be > 0"), ("rls:rho", "rho must be"),
])
def test_bad_specs_name_the_key_and_what_is_accepted(text, named):
    with pytest.raises(InputError, match="accepted|must be") as error:
        parse_spec(text)
    assert named in str(error.value)


def test_a_recording_without_the_signals_says_which_are_missing():
    t_ns = np.arange(100, dtype=np.int64) * 1_000_000
    recording = Recording({"x/loop": Channel("x/loop", t_ns, {"x/pos": np.zeros(100)}, {"x/pos": "m"})})
    with pytest.raises(InputError, match="missing: x/force_cmd"):
        arx_data(recording, "x")
