"""Recordings in the rerun viewer: every rerun call of the project is in this module (rerun 0.41).

Each run is logged under its own entity root (``/run0``, ``/run1``, ...), column by column with
``send_columns`` on one ``time`` timeline (integer nanoseconds, as durations). The blueprint lays out,
per axis, position, tracking error, force command, phase currents (MinMax aggregation, so 10 kHz
signals do not alias when zoomed out), the identified parameters with ±2σ and the parameter error
with the paper's bound; then per run its XY path (reference and actual, +Y up, equal scales) and a
text panel with its metadata and summary. Every run is overlaid in the same time-series plots.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np

from views.panels import PARAMETERS, RunPanels

__all__ = ["ViewLayout", "log_runs", "view_layout", "live_blueprint", "save_rrd", "has_display", "open_stream", "serve_web",
           "send_series", "entity_root", "TIMELINE", "PANEL_NAMES", "RUN_COLORS", "APPLICATION_ID"]

APPLICATION_ID = "lsrm-motion-workbench"

TIMELINE = "time"
MM_PER_M = 1e3
XY_POINTS = 20_000
RUN_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75))
#: the time-series panels of each axis: (entity leaf, title)
PANEL_NAMES = (("position", "position (mm)"), ("error_um", "tracking error (µm)"), ("force_cmd", "force command (N)"),
               ("currents", "phase currents (A)"), ("theta_a", "a1, a2 ±2σ"), ("theta_b", "b0, b1 ±2σ (mm/N)"),
               ("parameter_error", "‖θ̂ − θ‖² and the bound"))


def entity_root(index: int) -> str:
    """The entity root of the ``index``-th run."""
    return f"run{index}"


def _time(t_ns: np.ndarray):
    import rerun as rr

    return [rr.TimeColumn(TIMELINE, duration=np.asarray(t_ns, dtype=np.int64).astype("timedelta64[ns]"))]


def _shade(color, factor: float):
    return tuple(int(c + (255 - c) * factor) for c in color)


def send_series(stream, path: str, t_ns: np.ndarray, columns: list, names: list, colors: list, *, minmax: bool = False) -> None:
    """Several scalar series on one entity, sent as columns (one call, no per-sample logging)."""
    import rerun as rr

    values = np.column_stack(columns).astype(np.float64)
    policy = rr.components.AggregationPolicy.MinMax if minmax else None
    stream.log(path, rr.SeriesLines(names=names, colors=colors, aggregation_policy=policy), static=True)
    stream.send_columns(path, indexes=_time(t_ns),
                        columns=rr.Scalars.columns(scalars=values.reshape(-1)).partition(np.full(len(t_ns), len(columns))))


def _log_axis(stream, root: str, label: str, color, panels) -> None:
    a = panels.axis
    base = f"/{root}/{a}"
    send_series(stream, f"{base}/position", panels.t_ns, [panels.ref * MM_PER_M, panels.pos * MM_PER_M],
            [f"{label} ref", f"{label} pos"], [_shade(color, 0.55), color])
    send_series(stream, f"{base}/error_um", panels.t_ns, [panels.error_um], [f"{label} error"], [color])
    send_series(stream, f"{base}/force_cmd", panels.t_ns, [panels.force_cmd], [f"{label} force"], [color])
    if panels.currents:
        names = list(panels.currents)
        colors = [_shade(color, 0.6) if name.startswith("i_ref") else color for name in names]
        send_series(stream, f"{base}/currents", panels.current_t_ns, [panels.currents[n] for n in names],
                [f"{label} {n}" for n in names], colors, minmax=True)
    if panels.theta is not None:
        for leaf, indexes in (("theta_a", (0, 1)), ("theta_b", (2, 3))):
            columns, names, colors = [], [], []
            for i in indexes:
                band = 2.0 * panels.sigma[:, i]
                columns += [panels.theta[:, i], panels.theta[:, i] - band, panels.theta[:, i] + band]
                names += [f"{label} {PARAMETERS[i]}", f"{label} {PARAMETERS[i]} −2σ", f"{label} {PARAMETERS[i]} +2σ"]
                colors += [color, _shade(color, 0.6), _shade(color, 0.6)]
            send_series(stream, f"{base}/{leaf}", panels.theta_t_ns, columns, names, colors)
    if panels.parameter_error is not None:
        send_series(stream, f"{base}/parameter_error/measured", panels.theta_t_ns, [panels.parameter_error],
                [f"{label} ‖θ̂ − θ‖²"], [color])
        _log_bound(stream, f"{base}/parameter_error", label, color, panels)


def _log_bound(stream, path: str, label: str, color, panels) -> None:
    """The paper's bound where persistent excitation holds, its asymptotic value, and a marker over
    the intervals where excitation fails (no bound is drawn there)."""
    report = panels.bound
    if not report:
        return
    t0, t1 = int(panels.theta_t_ns[0]), int(panels.theta_t_ns[-1])
    bound = report.get("bound") or {}
    if bound.get("t_s"):
        t_ns = np.round(np.asarray(bound["t_s"]) * 1e9).astype(np.int64)
        send_series(stream, f"{path}/bound", t_ns, [np.asarray(bound["value"], dtype=float)], [f"{label} bound (eq. 42)"],
                [(120, 120, 120)])
    if report.get("asymptotic") is not None:
        send_series(stream, f"{path}/asymptotic", np.array([t0, t1]), [np.full(2, float(report["asymptotic"]))],
                [f"{label} asymptotic (1−ρ)/(1+ρ)σ²tr(R⁻¹)"], [(160, 160, 160)])
    intervals = report.get("failing_intervals_s") or []
    if intervals:
        level = float(np.nanmax(panels.parameter_error)) if panels.parameter_error.size else 1.0
        times, values = [], []
        for start, end in intervals:
            times += [round(start * 1e9), round(end * 1e9), round(end * 1e9) + 1]
            values += [level, level, np.nan]
        send_series(stream, f"{path}/pe_fails", np.array(times, dtype=np.int64), [np.array(values)],
                [f"{label} no persistent excitation"], [(214, 39, 40)])


def _log_xy(stream, root: str, color, run: RunPanels) -> None:
    import rerun as rr

    x, y = run.axes["x"], run.axes["y"]
    step = max(1, x.t_ns.size // XY_POINTS)
    for leaf, xs, ys, shade, radius in (("reference", x.ref, y.ref, 0.6, 0.05), ("actual", x.pos, y.pos, 0.0, 0.03)):
        points = np.column_stack([xs[::step] * MM_PER_M, -ys[::step] * MM_PER_M])  # +Y up on the screen
        stream.log(f"/{root}/xy/{leaf}", rr.LineStrips2D([points], colors=[_shade(color, shade)], radii=radius,
                                                         labels=[f"{run.label} {leaf}"]), static=True)


def log_runs(stream, runs: list) -> None:
    """Log every run of ``runs`` (:class:`RunPanels`) to the rerun ``stream``."""
    import rerun as rr

    for index, run in enumerate(runs):
        root, color = entity_root(index), RUN_COLORS[index % len(RUN_COLORS)]
        for panels in run.axes.values():
            _log_axis(stream, root, run.label, color, panels)
        if {"x", "y"} <= set(run.axes):
            _log_xy(stream, root, color, run)
        stream.log(f"/{root}/summary", rr.TextDocument(run.text, media_type=rr.MediaType.MARKDOWN), static=True)


@dataclass(frozen=True)
class ViewLayout:
    """The blueprint and its views (each with ``name`` and ``id``), in layout order."""

    blueprint: object
    views: tuple


def view_layout(runs: list) -> ViewLayout:
    """The layout: a column of time-series panels per axis (all runs overlaid), then per run its XY
    path and its text panel."""
    import rerun.blueprint as rrb

    axes = [axis for axis in ("x", "y") if any(axis in run.axes for run in runs)]
    roots = [entity_root(index) for index in range(len(runs))]
    columns, every_view = [], []
    for axis in axes:
        views = []
        for leaf, title in PANEL_NAMES:
            contents = [f"/{root}/{axis}/{leaf}/**" for root in roots]
            if leaf == "currents" and not any(run.axes.get(axis) and run.axes[axis].currents for run in runs):
                continue
            if leaf.startswith("theta") and not any(run.axes.get(axis) and run.axes[axis].theta is not None for run in runs):
                continue
            if leaf == "parameter_error" and not any(run.axes.get(axis) and run.axes[axis].parameter_error is not None
                                                     for run in runs):
                continue
            views.append(rrb.TimeSeriesView(name=f"{axis.upper()} {title}", contents=contents))
        columns.append(rrb.Vertical(*views, name=f"{axis.upper()} axis"))
        every_view += views
    side = []
    for root, run in zip(roots, runs):
        panes = []
        if {"x", "y"} <= set(run.axes):
            panes.append(rrb.Spatial2DView(name=f"XY path: {run.label} (mm, +Y up)", contents=[f"/{root}/xy/**"]))
        panes.append(rrb.TextDocumentView(name=f"{run.label}: metadata and summary", contents=[f"/{root}/summary"]))
        side.append(rrb.Vertical(*panes, name=run.label))
        every_view += panes
    if len(side) == 1:
        columns.append(side[0])
    elif len(side) <= 3:
        columns.append(rrb.Horizontal(*side))
    else:  # more runs than fit side by side: one tab each
        columns.append(rrb.Tabs(*side))
    return ViewLayout(rrb.Blueprint(rrb.Horizontal(*columns), collapse_panels=True), tuple(every_view))


def live_blueprint(axes):
    """The layout of a live view: per axis position, tracking error, force command, phase currents."""
    import rerun.blueprint as rrb

    root = entity_root(0)
    columns = []
    for axis in axes:
        views = [rrb.TimeSeriesView(name=f"{axis.upper()} {title}", contents=[f"/{root}/{axis}/{leaf}/**"])
                 for leaf, title in PANEL_NAMES[:4]]
        columns.append(rrb.Vertical(*views, name=f"{axis.upper()} axis"))
    return rrb.Blueprint(rrb.Horizontal(*columns), collapse_panels=True)


def has_display() -> bool:
    """Can a native viewer window open here?"""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def open_stream(blueprint, *, fallback, log):
    """A recording stream to a spawned viewer, or to the .rrd file ``fallback`` when there is no display
    or the viewer does not start (``log`` says so and where)."""
    import rerun as rr

    stream = rr.RecordingStream(APPLICATION_ID)
    if not has_display():
        log(f"no display (DISPLAY/WAYLAND_DISPLAY unset); writing {fallback} instead (open it with: rerun {fallback})")
    else:
        try:
            stream.spawn(default_blueprint=blueprint)
            return stream
        except Exception as error:  # noqa: BLE001 - a viewer that does not start falls back to a file
            log(f"the viewer did not start ({error}); writing {fallback} instead (open it with: rerun {fallback})")
    stream.save(str(fallback), default_blueprint=blueprint)
    return stream


def serve_web(runs: list, log) -> None:
    """Serve the view of ``runs`` to a web viewer until Ctrl-C."""
    import time

    import rerun as rr

    stream = rr.RecordingStream(APPLICATION_ID)
    address = stream.serve_grpc(default_blueprint=view_layout(runs).blueprint)
    log_runs(stream, runs)
    rr.serve_web_viewer(connect_to=address, open_browser=False)
    log(f"serving the view at {address} through the web viewer on http://localhost:9090 (Ctrl-C ends)")
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        return


def save_rrd(runs: list, path, *, application_id: str = APPLICATION_ID) -> ViewLayout:
    """Write ``runs`` with their blueprint to the .rrd file ``path``; returns the layout."""
    import rerun as rr

    layout = view_layout(runs)
    stream = rr.RecordingStream(application_id)
    stream.save(str(path), default_blueprint=layout.blueprint)
    log_runs(stream, runs)
    stream.flush()
    stream.disconnect()
    return layout


def show_residuals(residuals: dict, axis: str, *, fallback, log) -> None:
    """The force residuals of a diagnosis (``name -> (t s, residual N)``: nominal and augmented, and on a
    --validate recording) as time series, in a spawned viewer or, without one, in the .rrd ``fallback``."""
    import rerun.blueprint as rrb

    names = list(residuals)
    views = [rrb.TimeSeriesView(name=f"{axis.upper()} force residual, {name} (N)", contents=[f"/diagnosis/{name}/**"])
             for name in names]
    blueprint = rrb.Blueprint(rrb.Vertical(*views), collapse_panels=True)
    stream = open_stream(blueprint, fallback=fallback, log=log)
    for index, name in enumerate(names):
        t_s, residual = residuals[name]
        t_ns = np.round(np.asarray(t_s) * 1e9).astype(np.int64)
        send_series(stream, f"diagnosis/{name}/residual", t_ns, [np.asarray(residual)], [f"{name} residual"],
                    [RUN_COLORS[index % len(RUN_COLORS)]])
    stream.flush()
