"""Ranking a sweep's table (:func:`replay.sweep.sweep`) by one metric: table work only, so the command
line can offer the metrics without loading the sweep's compiled kernel."""
from __future__ import annotations

from workbench.errors import InputError

__all__ = ["RANK_METRICS", "rank"]

#: metrics a summary can rank by (smaller is better)
RANK_METRICS = ("prediction_nrmse", "theta_error", "converged_at_s")


def rank(table, *, by: str = "prediction_nrmse", top: int = 5, keys=("rho", "p0")):
    """The ``top`` settings of each (recording, axis) by ``by`` (smaller first; ties by setting), and,
    when the table holds more than one (recording, axis), the values of ``keys`` ranked by the mean
    of ``by`` over all of them (with how many rows each mean is over)."""
    if by not in RANK_METRICS:
        raise InputError(f"--rank-by {by!r}: accepted: {', '.join(RANK_METRICS)}")
    keys = list(dict.fromkeys(keys))
    ranked = table.sort_values([by, "setting"], kind="stable", na_position="last")
    per_axis = ranked.groupby(["recording", "axis"], sort=False, group_keys=False).head(top)
    order = {pair: i for i, pair in enumerate(dict.fromkeys(zip(table["recording"], table["axis"])))}
    per_axis = per_axis.assign(_group=[order[pair] for pair in zip(per_axis["recording"], per_axis["axis"])])
    per_axis = per_axis.sort_values(["_group", by, "setting"], kind="stable", na_position="last").drop(columns="_group")
    overall = None
    if len(order) > 1:
        overall = (table.groupby(keys, sort=True)[by].agg(["mean", "count"]).reset_index()
                   .rename(columns={"mean": f"mean_{by}", "count": "rows"})
                   .sort_values([f"mean_{by}", *keys], kind="stable", na_position="last").head(top))
    return per_axis.reset_index(drop=True), overall
