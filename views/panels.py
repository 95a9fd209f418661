"""What the views show, computed from a recording (no rerun here): per axis the tracking signals,
the phase currents, the identified parameters with ±2σ and, where θ is known, the parameter error
with the paper's bound from the replay engine."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.errors import InputError

__all__ = ["AxisPanels", "RunPanels", "run_panels", "PARAMETERS", "CURRENT_SERIES"]

PARAMETERS = ("a1", "a2", "b0", "b1")
CURRENT_SERIES = ("i_ref_a", "i_ref_b", "i_ref_c", "i_a", "i_b", "i_c")
UM_PER_M = 1e6


@dataclass(frozen=True)
class AxisPanels:
    """One axis: position loop ``t_ns`` (N,), ``ref``, ``pos``, ``error_um``, ``force_cmd``; the
    current loop ``current_t_ns`` (M,) and ``currents`` {name: (M,)} (empty when not recorded);
    ``theta_t_ns`` (K,), ``theta`` (K, 4), ``sigma`` (K, 4) standard deviations (None when the
    recording cannot be identified); ``parameter_error`` (K,) ‖θ̂ − θ‖² and ``bound`` (the replay
    engine's convergence report) when the true θ is known."""

    axis: str
    t_ns: np.ndarray
    ref: np.ndarray
    pos: np.ndarray
    error_um: np.ndarray
    force_cmd: np.ndarray
    current_t_ns: np.ndarray
    currents: dict
    theta_t_ns: np.ndarray | None
    theta: np.ndarray | None
    sigma: np.ndarray | None
    parameter_error: np.ndarray | None
    bound: dict | None


@dataclass(frozen=True)
class RunPanels:
    """A run's label, its axes, and the text of its metadata and summary (markdown)."""

    label: str
    axes: dict
    text: str


def _axis_panels(recording, axis: str) -> AxisPanels | None:
    keys = [f"{axis}/{name}" for name in ("ref", "pos", "force_cmd")]
    channel = next((c for c in recording.channels.values() if all(k in c.signals for k in keys)), None)
    if channel is None:
        return None
    ref, pos = channel[f"{axis}/ref"], channel[f"{axis}/pos"]
    current = next((c for c in recording.channels.values() if f"{axis}/i_a" in c.signals), None)
    currents = {} if current is None else {name: current[f"{axis}/{name}"] for name in CURRENT_SERIES
                                           if f"{axis}/{name}" in current.signals}
    theta_t_ns = theta = sigma = parameter_error = bound = None
    try:
        from replay.arx_data import arx_data
        from replay.identifiers import parse_spec, run_identifier

        data = arx_data(recording, axis)
    except InputError:
        data = None
    if data is not None:
        run = run_identifier(parse_spec("rls"), data)
        theta_t_ns, theta = data.t_ns, run.theta
        sigma = np.sqrt(np.maximum(run.variance, 0.0))
        if data.true_theta is not None:
            parameter_error = np.sum((theta - data.true_theta) ** 2, axis=1)
            bound = _bound(data, run.settings)
    return AxisPanels(axis, channel.t_ns, ref, pos, (ref - pos) * UM_PER_M, channel[f"{axis}/force_cmd"],
                      np.empty(0, np.int64) if current is None else current.t_ns, currents,
                      theta_t_ns, theta, sigma, parameter_error, bound)


def _bound(data, settings: dict) -> dict | None:
    """The replay engine's convergence report for the RLS settings, or None if it is not available."""
    try:
        from replay.bounds import convergence_report
    except ImportError:
        return None
    return convergence_report(data, rho=settings["rho"], p0=settings["p0"])


def _text(label: str, recording) -> str:
    metadata = recording.metadata
    lines = [f"# {label}", ""]
    for key in ("experiment", "controller", "duration_s", "seed", "position_noise_m"):
        if key in metadata:
            lines.append(f"- **{key}**: {metadata[key]}")
    for effect in metadata.get("effects", []):
        lines.append(f"- **effect**: {effect.get('name')} on {effect.get('axis')} {effect.get('parameters')}")
    if "source" in metadata:
        lines.append(f"- **source**: {metadata['source']}")
    summary = metadata.get("summary", {})
    for axis, numbers in summary.get("axes", {}).items():
        lines += ["", f"## {axis.upper()} axis", "", "| quantity | value |", "|---|---|"]
        lines += [f"| {key} | {value} |" for key, value in numbers.items()]
    software = metadata.get("software", {})
    if software:
        lines += ["", f"written by {software.get('name')} {software.get('version')}"]
    return "\n".join(lines)


def run_panels(label: str, recording) -> RunPanels:
    """The panels of one run; :class:`InputError` if it has no axis with ref, pos and force_cmd."""
    axes = {axis: panels for axis in ("x", "y") if (panels := _axis_panels(recording, axis)) is not None}
    if not axes:
        raise InputError(f"{label}: the recording has no axis with ref, pos and force_cmd signals "
                         "(x/ref, x/pos, x/force_cmd or the same for y); nothing to view")
    return RunPanels(label, axes, _text(label, recording))
