"""The issue's tolerances on a diagnosed parameter, shared by the blind suite and the independent sweep.

Magnitudes (Fc, Fs, amplitude, F, k, dM) within 10 % of the truth, gain − 1 within 10 % of its own, periods
within 3 %, delays within half a sample, a rest position x0 within 10 % of the travel. A step's time is not
among the issue's targets; the sweep holds it to 0.05 s (:data:`STEP_TIME_S`).
"""

MAGNITUDES = ("Fc_N", "Fs_N", "amplitude_N", "F_N", "k_N_per_m", "dM_kg")
#: s, the independent sweep's own tolerance on a step's time
STEP_TIME_S = 0.05


def tolerance_error(key: str, value: float, true: float, *, travel_m: float, period_s: float) -> float | None:
    """The error of ``value`` against ``true`` in units of the tolerance on ``key`` (≤ 1 is within), or None for
    a parameter the issue sets no target for (vs, a phase, a step's time, a saturation); ``travel_m`` the
    recording's travel (m), ``period_s`` its sample period (s)."""
    if key in MAGNITUDES:
        return abs(value - true) / (0.1 * abs(true))
    if key == "gain":
        return abs(value - true) / (0.1 * abs(true - 1.0))
    if key == "period_m":
        return abs(value - true) / (0.03 * true)
    if key == "delay_s":
        return abs(value - true) / (0.5 * period_s)
    if key == "x0_m":
        return abs(value - true) / (0.1 * travel_m)
    return None
