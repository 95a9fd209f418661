"""The one exception type for a user's mistake: bad arguments, bad input files, bad map or layout files.

The command line reports it as one line naming what was wrong and what is accepted, with exit code 2.
"""
from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """A user's mistake in the arguments or an input file; the message says what is accepted."""
