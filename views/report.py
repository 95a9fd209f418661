"""``workbench report``: an HTML document with the figures of the paper's Figs. 6 and 8–12.

One self-contained file (figures as inline PNG, no scripts, no network): the speed step (Fig. 6),
parameter convergence (Fig. 8), dynamic responses to the square wave (Fig. 9), the line (Fig. 10), the
circle (Fig. 11) and the disturbance (Fig. 12). Runs of the same experiment share a figure (PID
against adaptive); each figure has a caption with the numbers of its runs' summaries.
"""
from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.errors import InputError
from workbench.files import replace_atomically

__all__ = ["Figure", "report_figures", "write_report", "diagnosis_figures", "write_diagnosis_report", "register"]

MM, UM = 1e3, 1e6
PARAMETERS = ("a1", "a2", "b0", "b1")


@dataclass(frozen=True)
class Figure:
    """One figure of the report: the paper's figure it corresponds to, a title, PNG bytes, a caption."""

    paper: str
    title: str
    png: bytes
    caption: str


def _numbers(summary: dict, axis: str, keys: tuple) -> str:
    values = summary.get("axes", {}).get(axis, {})
    parts = []
    for key in keys:
        value = values.get(key)
        if value is None:
            continue
        parts.append(f"{key} {value:.3g}" if isinstance(value, float) else f"{key} {value}")
    return ", ".join(parts) or "no numbers"


def _png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(figure)
    return buffer.getvalue()


def _label(name: str, recording) -> str:
    return f"{name} ({recording.metadata.get('controller', 'recorded')})"


def _speed_step(runs) -> list:
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(10, 3.2), sharey=True)
    captions = []
    for name, recording in runs:
        for axis, plot in zip("xy", axes):
            channel = recording.channel(f"{axis}/position_loop")
            plot.plot(channel.t_s, channel[f"{axis}/vel"] * MM, label=f"{_label(name, recording)} velocity")
            plot.plot(channel.t_s, channel[f"{axis}/vel_ref"] * MM, "--", color="grey", label="reference")
            plot.set(title=f"{axis.upper()} axis", xlabel="t (s)", ylabel="velocity (mm/s)")
            captions.append(f"{name} {axis.upper()}: " + _numbers(recording.metadata.get("summary", {}), axis,
                                                                  ("rise_time_98_s", "velocity_overshoot_percent")))
    axes[0].legend(fontsize=7)
    return [Figure("Fig. 6", "Velocity step, PI speed loop", _png(figure), "; ".join(captions))]


def _parameters(runs) -> list:
    import matplotlib.pyplot as plt

    figures = []
    for name, recording in runs:
        if "x/adaptation" not in recording.channels:
            continue
        figure, axes = plt.subplots(2, 4, figsize=(12, 4.6), sharex=True)
        captions = []
        for row, axis in enumerate("xy"):
            channel = recording.channel(f"{axis}/adaptation")
            truth = recording.metadata.get("true_theta", {}).get(axis)
            for column, parameter in enumerate(PARAMETERS):
                plot = axes[row, column]
                plot.plot(channel.t_s, channel[f"{axis}/{parameter}"], label="θ̂")
                if truth is not None:
                    plot.axhline(truth[column], color="grey", linestyle="--", label="θ (plant)")
                plot.set_title(f"{axis.upper()} {parameter}", fontsize=9)
                plot.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
            converged = recording.metadata.get("summary", {}).get("axes", {}).get(axis, {}).get("converged_at_s")
            for plot in axes[row]:
                if converged is not None:
                    plot.axvline(converged, color="red", linewidth=0.8)
            captions.append(f"{axis.upper()}: eq. 17 holds at {converged if converged is not None else 'never'} s")
        axes[0, 0].legend(fontsize=7)
        for plot in axes[1]:
            plot.set_xlabel("t (s)")
        figures.append(Figure("Fig. 8", f"Parameter convergence, {_label(name, recording)}", _png(figure),
                              "; ".join(captions) + " (red line)."))
    return figures


def _responses(runs, paper: str, title: str, keys: tuple) -> list:
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(2, 2, figsize=(11, 5.2), sharex=True)
    captions = []
    for name, recording in runs:
        for column, axis in enumerate("xy"):
            channel = recording.channel(f"{axis}/position_loop")
            t = channel.t_s
            axes[0, column].plot(t, channel[f"{axis}/pos"] * MM, label=_label(name, recording))
            axes[1, column].plot(t, (channel[f"{axis}/ref"] - channel[f"{axis}/pos"]) * UM, label=_label(name, recording))
            captions.append(f"{name} {axis.upper()}: " + _numbers(recording.metadata.get("summary", {}), axis, keys))
    reference = runs[0][1]
    for column, axis in enumerate("xy"):
        channel = reference.channel(f"{axis}/position_loop")
        axes[0, column].plot(channel.t_s, channel[f"{axis}/ref"] * MM, "--", color="grey", label="reference")
        axes[0, column].set(title=f"{axis.upper()} axis", ylabel="position (mm)")
        axes[1, column].set(xlabel="t (s)", ylabel="error (µm)")
        axes[1, column].set_yscale("symlog", linthresh=10.0)
    axes[0, 0].legend(fontsize=7)
    return [Figure(paper, title, _png(figure), "; ".join(captions))]


def _xy(runs, paper: str, title: str) -> list:
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    captions = []
    reference = runs[0][1]
    x, y = reference.channel("x/position_loop"), reference.channel("y/position_loop")
    axes[0].plot(x["x/ref"] * MM, y["y/ref"] * MM, "--", color="grey", label="reference")
    for name, recording in runs:
        x, y = recording.channel("x/position_loop"), recording.channel("y/position_loop")
        axes[0].plot(x["x/pos"] * MM, y["y/pos"] * MM, label=_label(name, recording))
        late = x.t_s >= 3.0
        deviation = np.hypot(x["x/ref"] - x["x/pos"], y["y/ref"] - y["y/pos"]) * UM
        axes[1].plot(x.t_s, deviation, label=_label(name, recording))
        worst = float(np.max(deviation[late])) if late.any() else float("nan")
        captions.append(f"{name}: largest XY deviation after 3 s {worst:.0f} µm; "
                        + "; ".join(f"{a.upper()} " + _numbers(recording.metadata.get("summary", {}), a, ("rms_error_um",))
                                    for a in "xy"))
    axes[0].set(xlabel="x (mm)", ylabel="y (mm)", title="path")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[1].set(xlabel="t (s)", ylabel="|reference − position| (µm)", title="XY deviation", yscale="log")
    axes[0].legend(fontsize=7)
    return [Figure(paper, title, _png(figure), "; ".join(captions))]


def _disturbance(runs) -> list:
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
    captions = []
    for name, recording in runs:
        channel = recording.channel("x/position_loop")
        t = channel.t_s
        axes[0].plot(t, (channel["x/ref"] - channel["x/pos"]) * UM, label=_label(name, recording))
        axes[1].plot(t, channel["x/force_cmd"], label=_label(name, recording))
        axes[2].plot(t, channel["x/disturbance"], label=_label(name, recording))
        captions.append(f"{name} X: " + _numbers(recording.metadata.get("summary", {}), "x",
                                                   ("disturbance_recovery_s", "steady_state_error_um", "rms_error_um")))
    axes[0].set(ylabel="X error (µm)", yscale="symlog")
    axes[1].set(ylabel="force command (N)")
    axes[2].set(ylabel="disturbance (N)", xlabel="t (s)")
    axes[0].legend(fontsize=7)
    return [Figure("Fig. 12", "Load disturbance on X", _png(figure), "; ".join(captions))]


def report_figures(runs: list) -> list:
    """The figures for ``runs`` [(name, Recording)], grouped by experiment, in the paper's order."""
    import matplotlib

    matplotlib.use("Agg")
    by_experiment = {}
    for name, recording in runs:
        experiment = recording.metadata.get("experiment")
        disturbed = any(e.get("name") == "step_disturbance" for e in recording.metadata.get("effects", []))
        by_experiment.setdefault((experiment, disturbed), []).append((name, recording))
    figures = []
    if ("speed-step", False) in by_experiment:
        figures += _speed_step(by_experiment[("speed-step", False)])
    figures += _parameters([run for run in runs if run[1].metadata.get("controller") == "adaptive"])
    for disturbed in (False, True):
        if ("square", disturbed) in by_experiment:
            title = "Dynamic response to the square wave" + (", 15 N load step" if disturbed else "")
            figures += _responses(by_experiment[("square", disturbed)], "Fig. 9", title,
                                  ("steady_state_error_um", "overshoot_percent", "disturbance_recovery_s"))
    for experiment in ("line-square", "line-sine"):
        if (experiment, False) in by_experiment:
            figures += _xy(by_experiment[(experiment, False)], "Fig. 10", f"Line ({experiment})")
    if ("circle", False) in by_experiment:
        figures += _xy(by_experiment[("circle", False)], "Fig. 11", "Circle")
    if ("s-curve", True) in by_experiment:
        figures += _disturbance(by_experiment[("s-curve", True)])
    return figures


def write_report(runs: list, path) -> Path:
    """Write the HTML report of ``runs`` [(name, Recording)] to ``path`` (through a temporary name)."""
    if not Path(path).resolve().parent.is_dir():
        raise InputError(f"-o: folder {str(Path(path).resolve().parent)!r} does not exist")
    figures = report_figures(runs)
    if not figures:
        raise InputError("none of the recordings is one of the paper's experiments (speed-step, square, line-square, "
                         "line-sine, circle, s-curve with a disturbance, or an adaptive run); no figure to draw")
    return _write_html(path, "LSRM X-Y table: the paper's experiments",
                       f"Runs: {', '.join(name for name, _ in runs)}.", figures)


def diagnosis_figures(residuals: dict, axis: str) -> list:
    """Force residuals before (nominal) and after (augmented) a diagnosis: over time, their spectrum and
    their distribution; ``residuals`` is name -> (t s, residual N)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (over_time, spectrum) = plt.subplots(2, 1, figsize=(10, 6))
    captions = []
    for name, (t_s, residual) in residuals.items():
        t_s, residual = np.asarray(t_s), np.asarray(residual)
        over_time.plot(t_s, residual, linewidth=0.7, label=name)
        if residual.size > 8:
            period = float(np.median(np.diff(t_s)))
            power = np.abs(np.fft.rfft(residual - residual.mean())) ** 2
            frequency = np.fft.rfftfreq(residual.size, period)
            spectrum.semilogy(frequency[1:], power[1:] + 1e-30, linewidth=0.7, label=name)
        captions.append(f"{name}: RMS {float(np.sqrt(np.mean(residual ** 2))):.3g} N")
    over_time.set(xlabel="t (s)", ylabel=f"{axis.upper()} force residual (N)", title="residual of the force command")
    spectrum.set(xlabel="frequency (Hz)", ylabel="power", title="residual spectrum")
    over_time.legend(fontsize=7)
    return [Figure("diagnosis", f"Force residuals before and after, {axis.upper()} axis", _png(figure), "; ".join(captions))]


def write_diagnosis_report(residuals: dict, axis: str, path, *, summary: str = "") -> Path:
    """The HTML page of a diagnosis' residual figures."""
    return _write_html(path, f"Diagnosis of the {axis.upper()} axis", summary, diagnosis_figures(residuals, axis))


def _write_html(path, title: str, introduction: str, figures: list) -> Path:
    """One offline HTML file: ``title``, a paragraph, and ``figures`` with captions (inline PNG)."""
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
             "figure{margin:2em 0}img{max-width:100%}figcaption{font-size:0.9em;color:#444}</style></head><body>",
             f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape(introduction)}</p>"]
    for figure in figures:
        encoded = base64.b64encode(figure.png).decode("ascii")
        parts.append(f"<figure><h2>{html.escape(figure.paper)}: {html.escape(figure.title)}</h2>"
                     f'<img alt="{html.escape(figure.title)}" src="data:image/png;base64,{encoded}">'
                     f"<figcaption>{html.escape(figure.caption)}</figcaption></figure>")
    parts.append("</body></html>")
    text = "\n".join(parts)
    return replace_atomically(path, lambda temporary: temporary.write_text(text, encoding="utf-8"), option="-o")


def register(commands) -> None:
    """Add ``report`` to the ``commands`` sub-parsers."""
    report = commands.add_parser("report", help="an HTML report with the paper's figures (Figs. 6, 8-12)",
                                 description="Draw the figures that correspond to the paper's Figs. 6 and 8-12 from "
                                             "recordings, each with a caption of numbers, into one offline HTML file.")
    report.add_argument("files", type=Path, nargs="+", metavar="RUN.mcap", help="recordings (MCAP)")
    report.add_argument("-o", "--output", type=Path, required=True, metavar="report.html", help="the HTML file")
    report.set_defaults(run=_run_report)


def _run_report(arguments) -> int:
    from loggers.mcap_reader import read_recording
    from views.view_command import run_labels

    from workbench.files import check_outputs

    check_outputs({"-o": arguments.output}, arguments.files)
    runs = [(label, read_recording(path)) for label, path in zip(run_labels(arguments.files), arguments.files)]
    path = write_report(runs, arguments.output)
    print(f"wrote {path}; open it in a browser (it needs no network)")
    return 0
