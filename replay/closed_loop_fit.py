"""The position fit of a closed-loop re-simulation, nominal model against the model a diagnosis augmented.

Only for recordings of this table whose run the simulator can rebuild (a simulation's ``run`` metadata:
experiment, controller, plant, controllers, seed): the nominal run is the simulation given as ``--sim``
(or the recording's own settings without any effect), the augmented run adds the effects the diagnosis
accepted. Fit % = 100·(1 − ‖x − x̂‖/‖x − mean x‖) of the encoder position over the held-out part.
"""
from __future__ import annotations

import numpy as np

from workbench.errors import InputError

__all__ = ["closed_loop_fit", "position_fit_percent"]

def position_fit_percent(measured: np.ndarray, simulated: np.ndarray) -> float:
    """100·(1 − ‖x − x̂‖/‖x − mean x‖); NaN when x does not vary."""
    spread = np.linalg.norm(measured - np.mean(measured))
    return float(100.0 * (1.0 - np.linalg.norm(measured - simulated) / spread)) if spread > 0 else float("nan")


def closed_loop_fit(report: dict, recording, sim=None, *, axis: str, train_fraction: float) -> dict:
    """``{"nominal_position_fit_pct", "augmented_position_fit_pct", "test_from_s"}``, or ``{"skipped": why}``."""
    import dataclasses

    from workbench.effects import Effect
    from workbench.simulation import RUN_METADATA_KEYS, run_from_metadata, simulate

    source = sim if sim is not None else recording
    missing = [key for key in RUN_METADATA_KEYS if key not in source.metadata]
    if missing:
        return {"skipped": f"not a recording of this table the simulator can rebuild (its run metadata lacks "
                           f"{', '.join(missing[:3])}{'…' if len(missing) > 3 else ''})"}
    try:
        settings, table, controllers = run_from_metadata(source.metadata)
        base = settings.effects if sim is not None else ()  # the simulation's own model, or none
        found = tuple(Effect(e["id"], dict(e["parameters"]), axis=axis) for e in report["effects"])

        def rerun(effects):
            return simulate(dataclasses.replace(settings, effects=effects), table=table, controllers=controllers)
        nominal = sim if sim is not None else rerun(base)
        augmented = rerun(base + found)
    except (InputError, KeyError, TypeError, ValueError) as error:
        return {"skipped": f"the run could not be rebuilt ({error})"}
    measured = recording.signal(f"{axis}/pos")
    start = int(measured.size * train_fraction)
    result = {"test_from_s": float(recording.channel(f"{axis}/position_loop").t_s[start])}
    for label, run in (("nominal", nominal), ("augmented", augmented)):
        simulated = run.signal(f"{axis}/pos")
        if simulated.size != measured.size:
            return {"skipped": f"the {label} re-simulation has {simulated.size} samples, the recording {measured.size}"}
        result[f"{label}_position_fit_pct"] = position_fit_percent(measured[start:], simulated[start:])
    result["augmented_effects"] = [effect.name for effect in found]
    return result

