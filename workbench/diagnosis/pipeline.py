"""The diagnosis as a user runs it: the analysis, then its check: by re-simulation against a ``--sim`` the simulator
can rebuild, at a lower filter cut-off without one."""
from __future__ import annotations

from workbench.diagnosis.analysis import _diagnosis
from workbench.diagnosis.cutoff_check import _checked_at_a_lower_cutoff
from workbench.diagnosis.re_simulation import _checked_by_re_simulation
from workbench.diagnosis.report import Diagnosis


def diagnose(recording, *, axis: str = "x", sim=None, train_fraction: float = 0.6, validate=None) -> Diagnosis:
    """Diagnose ``axis`` of ``recording`` against its nominal model (see :mod:`workbench.diagnosis`).

    Parameters
    ----------
    recording : the real (or foreign) :class:`~workbench.recording.Recording`, with ``axis/pos`` and
        ``axis/force_cmd`` (on one channel, or on two over the same run: see
        :func:`workbench.diagnosis.data._find_channel`).
    sim : a simulation of the same experiment (its metadata gives the nominal model), or None to refit
        mass and viscous friction in the units of the force command.
    train_fraction : leading fraction of ``recording`` that terms are fitted on; the rest is held out.
    validate : another recording of the same axis used as the held-out part instead (then the whole of
        ``recording`` is the training part).

    Raises :class:`InputError` when the data cannot support a diagnosis (too short, no force command,
    constant position) or an argument is out of range.

    Against a ``sim`` the simulator can rebuild (a ``workbench simulate`` recording), the reported parameters are
    checked by re-simulation (:func:`workbench.diagnosis.re_simulation._checked_by_re_simulation`); without a
    ``sim``, the intervals are widened by the shift a lower filter cut-off makes
    (:func:`workbench.diagnosis.cutoff_check._checked_at_a_lower_cutoff`).
    """
    diagnosis = _diagnosis(recording, axis=axis, sim=sim, train_fraction=train_fraction, validate=validate)
    if sim is not None:
        return _checked_by_re_simulation(diagnosis, recording, sim, axis, train_fraction)
    return _checked_at_a_lower_cutoff(diagnosis, recording, axis, train_fraction, validate)
