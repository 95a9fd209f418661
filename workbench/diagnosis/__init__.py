"""Mismatch diagnosis: where a recording departs from its model, which catalogued physics explains it, and by how much.

The method (docs/diagnosis.md) is inverse dynamics on filtered, decimated data: the force command of
one axis is written as ``F = M·a + B·v + c_lag·jerk + Σ terms`` with every term linear in its
coefficients (nonlinear shape parameters — a ripple period, a Stribeck velocity, a step time — are
searched on a grid or by a spectrum, beside the other terms, and then held, with a profile-likelihood interval; the friction, a
function of the velocity that steps at a reversal, is evaluated at the original rate and filtered as the force is, away from
rests; on one sine, where the noise would make it up, the lag is not fitted; the reported parameters beside a
friction are sized where the static friction does not hold whatever force the loop leaves: away from the rests,
or beside a Stribeck hump with a free level and ramp at each stop). Candidates of the effect catalogue
(:mod:`workbench.effects`) are added by forward selection, and dropped again when a later term makes them
redundant; a term is accepted only when it lowers the held-out error (time blocks of the recording held out
in turn, or another recording), passes an information criterion (BIC's penalty with the effective number of
samples of the correlated residual, on its Newey–West (HAC) Wald statistic), is larger than its HAC 95 %
interval, and moves at least :data:`MINIMUM_FORCE_SHARE` of the RMS force.
Terms the data cannot tell apart (a friction and a load in one-direction motion, a spring and the refitted mass
on one sine) are reported as ambiguous, not named.
What remains is described as unexplained residual (frequency, position, velocity, time) in N.
With a ``--sim`` of the same run, the simulation's own residual is subtracted sample by sample when that
predicts the held-out force better than the fitted nominal lag; a chosen ripple's period is refined by
least squares. Against a ``--sim`` the simulator can rebuild, the reported parameters are corrected by the
shift the method makes on that run simulated again with them (:mod:`workbench.diagnosis.re_simulation`); without
a ``--sim``, the intervals are widened by the shift a lower filter cut-off makes
(:mod:`workbench.diagnosis.cutoff_check`).

Signs follow the plant, ``M dv/dt = g·F − B v + f_effects``: the force command is
``F = (M a + B v − f_effects)/g``, so a ``load_force`` F_N appears in the command as ``−F_N`` and a
Coulomb friction as ``+Fc·sign(v)``.

The package, in the order its modules build on each other: :mod:`~workbench.diagnosis.regression` (least
squares, HAC covariance), :mod:`~workbench.diagnosis.data` (an axis made ready), :mod:`~workbench.diagnosis.terms`
(the candidates), :mod:`~workbench.diagnosis.ambiguity`, :mod:`~workbench.diagnosis.selection`,
:mod:`~workbench.diagnosis.report` (the result), :mod:`~workbench.diagnosis.locate` (where a residual lives, what
is unexplained), :mod:`~workbench.diagnosis.analysis` (one diagnosis), its checks
:mod:`~workbench.diagnosis.re_simulation` and :mod:`~workbench.diagnosis.cutoff_check`, and
:mod:`~workbench.diagnosis.pipeline` (:func:`diagnose`: the analysis, then a check).
"""
from workbench.diagnosis.analysis import CANDIDATES
from workbench.diagnosis.analysis import MINIMUM_FORCE_SHARE
from workbench.diagnosis.data import MAXIMUM_FILLED_RUN
from workbench.diagnosis.data import KinematicData
from workbench.diagnosis.data import prepare
from workbench.diagnosis.pipeline import diagnose
from workbench.diagnosis.report import Diagnosis

__all__ = ["Diagnosis", "diagnose", "MINIMUM_FORCE_SHARE", "CANDIDATES", "MAXIMUM_FILLED_RUN", "KinematicData",
           "prepare"]
