"""Diagnosis speed: the EMPS recording (goal 5 s) and 60 s two-axis simulated recordings (goal 10 s), one of them
checked by re-simulation against its --sim, the foreign one at a lower cut-off (the issue's goal holds for the
whole diagnosis, its checks included), and the foreign one read from a file, as the workbench writes it and as
another writer's JSON messages, side by side; and two fast paths against the form each had (the baseline): the
ripple's spatial spectrum, compiled against numpy's per-period exponentials, and a shape's trials beside a fixed
design (the ripple's period refined on its grid), projected off the design's range against a fit of the whole
design at each trial; prints tables."""
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from shared_data import EMPS, REPOSITORY  # noqa: E402


def _write_json(recording, path) -> None:
    """``recording``'s position-loop channels as JSON messages, written by the mcap library."""
    import json

    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        for name, channel in recording.channels.items():
            if not name.endswith("position_loop"):
                continue
            topic = writer.register_channel(topic=name, message_encoding="json", schema_id=0)
            keys = [key.split("/", 1)[1] for key in channel.signals]
            for t, values in zip(channel.t_ns, zip(*channel.signals.values())):
                writer.add_message(topic, log_time=int(t), publish_time=int(t),
                                   data=json.dumps(dict(zip(keys, map(float, values)))).encode())
        writer.finish()


def _spectrum_numpy(x, r, speed, periods, passed):
    """The baseline: :func:`workbench.diagnosis.terms._spectrum` as numpy's exponentials, 100 periods at a time."""
    import numpy as np

    power = np.empty(periods.size)
    for start in range(0, periods.size, 100):
        block = periods[start:start + 100, None]
        visible = speed[None, :] < passed * block
        phase = np.exp(-2j * np.pi * x[None, :] / block) * visible
        power[start:start + 100] = np.abs(phase @ r) ** 2 / np.maximum(visible.sum(axis=1), 1)
    return power


def _spectrum_rows() -> list:
    """(name, numpy s, compiled s, largest difference over the largest power) of one spectrum: 800 periods
    over 60 000 samples, as a 60 s run at 1 kHz gives."""
    import numpy as np

    from workbench.diagnosis.terms import _spectrum

    rng = np.random.default_rng(1)
    x, r = np.cumsum(rng.normal(size=60_000)) * 1e-5, rng.normal(size=60_000)
    speed, periods = np.abs(rng.normal(size=60_000)) * 0.05, np.geomspace(1e-4, 1e-2, 800)
    _spectrum(x, r, speed, periods[:2], 20.0)  # compiled
    start = time.perf_counter()
    baseline = _spectrum_numpy(x, r, speed, periods, 20.0)
    middle = time.perf_counter()
    fast = _spectrum(x, r, speed, periods, 20.0)
    end = time.perf_counter()
    return [("spatial spectrum, 800 periods x 60 000", middle - start, end - middle,
             float(np.max(np.abs(fast - baseline)) / np.max(baseline)))]


def _beside_fixed_rows() -> list:
    """(name, refit s, projected s, largest relative difference of the error) of 243 ripple periods tried beside a
    fixed 12-column design on 12 000 rows (a 60 s two-axis run's stacked rows at 100 Hz), as the refinement does."""
    import numpy as np

    from workbench.diagnosis.regression import _BesideFixed, _fit
    from workbench.diagnosis.terms import _ripple_columns

    rng = np.random.default_rng(2)
    rows = 12_000
    x, v = np.cumsum(rng.normal(size=rows)) * 1e-4, rng.normal(size=rows) * 0.05
    design, target = rng.normal(size=(rows, 12)), rng.normal(size=rows)
    periods = 4e-3 * np.linspace(0.75, 1.25, 243)
    start = time.perf_counter()
    baseline = [float(r @ r) for r in (_fit(np.column_stack([design, _ripple_columns(x, v, p, 20.0)]), target)[1]
                                       for p in periods)]
    middle = time.perf_counter()
    beside = _BesideFixed(design, target)
    fast = [beside.ssr_with(_ripple_columns(x, v, p, 20.0)) for p in periods]
    end = time.perf_counter()
    return [("shape trials beside a fixed design, 243", middle - start, end - middle,
             float(np.max(np.abs(np.subtract(fast, baseline)) / np.array(baseline))))]


def main() -> None:
    from loggers.mcap_reader import read_recording
    from loggers.mcap_writer import write_recording
    from workbench.cli import main as cli
    from workbench.diagnosis import diagnose
    from workbench.effects import Effect
    from workbench.simulation import SimulationSettings, simulate

    rows = []
    if (EMPS / "DATA_EMPS.mat").is_file():
        with tempfile.TemporaryDirectory() as folder:
            out = Path(folder) / "emps.mcap"
            cli(["import", str(EMPS / "DATA_EMPS.mat"), "--map", str(REPOSITORY / "datasets/maps/emps.toml"), "-o", str(out)])
            recording = read_recording(out)
        diagnose(recording)  # warm
        start = time.perf_counter()
        diagnose(recording)
        rows.append(("EMPS (24.8 s, 1 kHz)", time.perf_counter() - start, 5.0))
    sim = simulate(SimulationSettings(experiment="prbs", controller="pid", duration_s=60.0))
    real = simulate(SimulationSettings(experiment="prbs", controller="pid", duration_s=60.0,
                                       effects=(Effect("coulomb_friction", {"Fc_N": 2.0}),)))
    start = time.perf_counter()
    diagnose(real, sim=sim)
    rows.append(("60 s two-axis simulation, --sim", time.perf_counter() - start, 10.0))
    start = time.perf_counter()
    foreign = diagnose(real).report
    rows.append(("60 s two-axis simulation, foreign", time.perf_counter() - start, 10.0))
    # the same recording read from a file and diagnosed: as the workbench writes it (protobuf), and as another
    # writer's JSON messages (the mcap library's), its position-loop topics only
    with tempfile.TemporaryDirectory() as folder:
        ours, theirs = Path(folder) / "protobuf.mcap", Path(folder) / "json.mcap"
        write_recording(real, ours)
        _write_json(real, theirs)
        for name, path in (("protobuf", ours), ("JSON", theirs)):
            start = time.perf_counter()
            diagnose(read_recording(path))
            rows.append((f"60 s two-axis, read ({name}) + foreign", time.perf_counter() - start, 10.0))
    # a circle, where the friction is found and the check by re-simulation is applied (a second diagnosis)
    sim = simulate(SimulationSettings(experiment="circle", controller="pid", duration_s=60.0))
    real = simulate(SimulationSettings(experiment="circle", controller="pid", duration_s=60.0,
                                       effects=(Effect("coulomb_friction", {"Fc_N": 3.0}),)))
    start = time.perf_counter()
    checked = diagnose(real, sim=sim).report
    rows.append(("60 s two-axis circle, --sim, re-simulated", time.perf_counter() - start, 10.0))
    print(f"foreign: {foreign['method']['cutoff_check']}")
    print(f"circle: {checked['method']['re_simulation_check']}")
    print(f"{'case':40s} {'time s':>8s} {'goal s':>8s} {'goal/time':>10s}")
    for name, seconds, goal in rows:
        print(f"{name:40s} {seconds:8.2f} {goal:8.1f} {goal / seconds:10.1f}")
    print(f"\n{'fast path':40s} {'before s':>8s} {'ours s':>8s} {'speed-up':>10s} {'difference':>11s}")
    for name, baseline, fast, difference in _spectrum_rows() + _beside_fixed_rows():
        print(f"{name:40s} {baseline:8.3f} {fast:8.3f} {baseline / fast:10.1f} {difference:11.1e}")


if __name__ == "__main__":
    main()
