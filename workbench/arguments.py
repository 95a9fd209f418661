"""Argument types of the command line: numbers that say, in one line, what was wrong and what is accepted."""
from __future__ import annotations

import argparse
import math

__all__ = ["number"]


def number(option: str, *, kind=float, above: float | None = None, at_least: float | None = None,
           below: float | None = None, at_most: float | None = None):
    """An argparse ``type`` for ``option``: a finite ``kind`` (float or int) with optional bounds,
    ``above`` and ``below`` (exclusive), ``at_least`` and ``at_most`` (inclusive)."""
    accepted = ["a whole number" if kind is int else "a finite number"]
    if above is not None:
        accepted.append(f"> {above:g}")
    if at_least is not None:
        accepted.append(f">= {at_least:g}")
    if below is not None:
        accepted.append(f"< {below:g}")
    if at_most is not None:
        accepted.append(f"<= {at_most:g}")
    words = " ".join(accepted[:1]) + ("" if len(accepted) == 1 else " " + " and ".join(accepted[1:]))

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be {words}, got {text!r}") from None
        if not math.isfinite(value) or (above is not None and not value > above) \
                or (at_least is not None and not value >= at_least) or (below is not None and not value < below) \
                or (at_most is not None and not value <= at_most):
            raise argparse.ArgumentTypeError(f"{option} must be {words}, got {text!r}")
        return value
    return parse
