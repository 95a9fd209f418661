"""The rerun view: .rrd files rerun verifies, a headless render whose panels are not blank, bad input."""
import glob
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from independent_readers import RERUN  # noqa: E402
from loggers.run_files import write_run
from views.panels import run_panels
from views.rerun_view import save_rrd
from workbench.metrics import summarize
from workbench.recording import Channel, Recording
from workbench.simulation import SimulationSettings, simulate

RERUN_ENV = {**os.environ, "RERUN_ANALYTICS": "0"}
VULKAN_DRIVER = "mesa-vulkan-drivers"


def _run(*arguments, env=None):
    return subprocess.run([sys.executable, "-m", "workbench.cli", *arguments], capture_output=True, text=True,
                          timeout=600, env=env or RERUN_ENV)


def _verify(path: Path) -> None:
    result = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, env=RERUN_ENV, timeout=300)
    assert result.returncode == 0 and "verified without error" in result.stdout + result.stderr, result.stdout + result.stderr


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("runs")
    paths = []
    for controller in ("adaptive", "pid"):
        recording = simulate(SimulationSettings(experiment="circle", controller=controller, duration_s=3.0))
        path = folder / f"circle-{controller}.mcap"
        write_run(recording, summarize(recording), path, command=["test"])
        paths.append(path)
    return paths


def test_view_command_writes_an_rrd_that_rerun_verifies(two_runs, tmp_path):
    target = tmp_path / "both.rrd"
    result = _run("view", *map(str, two_runs), "--save", str(target))
    assert result.returncode == 0, result.stderr
    assert f"rerun {target}" in result.stdout
    _verify(target)
    assert [p.name for p in tmp_path.iterdir()] == ["both.rrd"]


def test_spawn_without_a_display_falls_back_to_a_file(two_runs):
    env = {key: value for key, value in RERUN_ENV.items() if key not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = _run("view", str(two_runs[0]), "--spawn", env=env)
    assert result.returncode == 0, result.stderr
    fallback = two_runs[0].with_suffix(".rrd")
    assert "no display" in result.stderr and f"writing {fallback} instead" in result.stderr
    assert fallback.exists() and f"rerun {fallback}" in result.stderr
    _verify(fallback)


def test_bad_files_give_one_line(tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    empty = tmp_path / "empty.mcap"
    t_ns = np.arange(50, dtype=np.int64) * 1_000_000
    from loggers.mcap_writer import write_recording
    write_recording(Recording({"z/loop": Channel("z/loop", t_ns, {"z/temp": np.zeros(50)}, {"z/temp": "degC"})}), empty)
    for path, named in ((text, "not an MCAP file"), (empty, "no axis with ref, pos and force_cmd"),
                        (tmp_path / "missing.mcap", "no such file")):
        result = _run("view", str(path), "--save", str(tmp_path / "out.rrd"))
        assert result.returncode == 2, result.stdout + result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and named in lines[0] and "Traceback" not in result.stderr
    assert not (tmp_path / "out.rrd").exists()


def test_python_api_compares_runs_side_by_side(two_runs, tmp_path):
    from loggers.mcap_reader import read_recording

    runs = [run_panels(path.stem, read_recording(path)) for path in two_runs]
    layout = save_rrd(runs, tmp_path / "api.rrd")
    names = [view.name for view in layout.views]
    assert "X position (mm)" in str(names) and sum("XY path" in str(n) for n in names) == 2
    _verify(tmp_path / "api.rrd")


def _vulkan_available() -> bool:
    return bool(glob.glob("/usr/share/vulkan/icd.d/lvp_icd*.json"))


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _not_blank(png: Path) -> float:
    """The share of pixels that differ clearly from the image's most common colour."""
    from PIL import Image

    pixels = np.asarray(Image.open(png).convert("RGB")).reshape(-1, 3).astype(int)
    colours, counts = np.unique(pixels, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    return float(np.mean(np.abs(pixels - background).sum(axis=1) > 60))


def test_headless_viewer_renders_every_panel(two_runs, tmp_path):
    if not _vulkan_available():
        message = f"no software Vulkan driver: install Debian's {VULKAN_DRIVER} (apt-get install -y {VULKAN_DRIVER})"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    from rerun.experimental import ViewerClient

    from loggers.mcap_reader import read_recording

    runs = [run_panels(path.stem, read_recording(path)) for path in two_runs]
    rrd = tmp_path / "view.rrd"
    layout = save_rrd(runs, rrd)
    viewer = ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True,
                                executable_path=str(Path(sys.executable).parent / "rerun"))
    try:
        viewer.open(str(rrd))
        time.sleep(6)
        whole = tmp_path / "whole.png"
        viewer.save_screenshot(str(whole))
        assert _not_blank(whole) > 0.02
        blank = []
        for index, view in enumerate(layout.views):
            shot = tmp_path / f"view{index}.png"
            viewer.save_screenshot(str(shot), view_id=view.id)
            if not shot.exists() or _not_blank(shot) < 0.005:
                blank.append(str(view.name))
        assert not blank, f"blank panels: {blank}"
    finally:
        viewer.quit()


def test_report_has_the_papers_figures_not_blank_and_offline(tmp_path):
    import base64
    import re

    from views.report import write_report
    from workbench.demo import DISTURBANCE

    runs = []
    for name, settings in (("speed", SimulationSettings(experiment="speed-step", controller="pid")),
                           ("square-adaptive", SimulationSettings(experiment="square", controller="adaptive", duration_s=4)),
                           ("square-pid", SimulationSettings(experiment="square", controller="pid", duration_s=4)),
                           ("line", SimulationSettings(experiment="line-sine", controller="pid", duration_s=4)),
                           ("circle", SimulationSettings(experiment="circle", controller="pid", duration_s=4)),
                           ("s-curve", SimulationSettings(experiment="s-curve", controller="adaptive", effects=(DISTURBANCE,)))):
        recording = simulate(settings)
        runs.append((name, Recording(recording.channels, recording.events,
                                     {**recording.metadata, "summary": summarize(recording)})))
    path = write_report(runs, tmp_path / "report.html")
    text = path.read_text()
    papers = re.findall(r"<h2>(Fig\. \d+):", text)
    assert set(papers) == {"Fig. 6", "Fig. 8", "Fig. 9", "Fig. 10", "Fig. 11", "Fig. 12"}
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", text)
    assert len(captions) == len(papers) and all(re.search(r"\d", caption) for caption in captions)
    assert "rise_time_98_s 0.149" in text and "disturbance_recovery_s" in text
    assert not re.search(r"(src|href)=\"(?!data:)", text) and "<script" not in text  # nothing to fetch
    for index, encoded in enumerate(re.findall(r"base64,([A-Za-z0-9+/=]+)", text)):
        png = tmp_path / f"figure{index}.png"
        png.write_bytes(base64.b64decode(encoded))
        assert _not_blank(png) > 0.01, papers[index]
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".html"] == ["report.html"]


def test_report_command_refuses_recordings_it_cannot_draw(tmp_path):
    from loggers.mcap_writer import write_recording

    t_ns = np.arange(50, dtype=np.int64) * 1_000_000
    write_recording(Recording({"x/loop": Channel("x/loop", t_ns, {"x/pos": np.zeros(50)}, {"x/pos": "m"})}),
                    tmp_path / "other.mcap")
    result = _run("report", str(tmp_path / "other.mcap"), "-o", str(tmp_path / "report.html"))
    assert result.returncode == 2 and "no figure to draw" in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "report.html").exists()


def test_simulate_view_without_a_display_saves_the_view(tmp_path):
    env = {key: value for key, value in RERUN_ENV.items() if key not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = _run("simulate", "--duration", "1.5", "--view", "-o", str(tmp_path / "run.mcap"), env=env)
    assert result.returncode == 0, result.stderr
    assert "no display" in result.stderr and f"rerun {tmp_path / 'run.rrd'}" in result.stderr
    _verify(tmp_path / "run.rrd")
