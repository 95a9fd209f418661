"""Multi-phase excitation (Table 2) and the force-to-current look-up table of one axis."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from workbench.electromagnetics import PHASE_COUNT, current_for_force, phase_angle, phase_force
from workbench.parameters import AxisParameters

__all__ = [
    "split_force",
    "ForceToCurrentTable",
    "build_force_to_current_table",
    "lookup_current",
    "phase_current_references",
    "ErrorStatistics",
    "LookupErrorReport",
    "CurrentLimitShortfallReport",
    "measure_lookup_error",
    "measure_current_limit_shortfall",
    "measure_inverse_error",
]


@njit(cache=True, inline="always")
def split_force(x: float, force: float, pitch: float, out: np.ndarray) -> None:
    """Split a total force command into the three phase force references (Table 2).

    Phase k can give a force of sign s where −s sin α_k > 0. The phases that can give the sign
    of ``force`` share it with weights √|sin α_k| normalised to sum to one; the others get 0.

    Parameters
    ----------
    x : position, m (any value: the rule has period ``pitch``).
    force : total force command, N.
    pitch : pole pitch p, m.
    out : shape (3,), filled with f_a, f_b, f_c in N.
    """
    total_weight = 0.0
    for phase in range(PHASE_COUNT):
        sine = math.sin(phase_angle(x, phase, pitch))
        if force != 0.0 and -force * sine > 0.0:
            out[phase] = math.sqrt(abs(sine))
            total_weight += out[phase]
        else:
            out[phase] = 0.0
    for phase in range(PHASE_COUNT):
        if out[phase] != 0.0:
            out[phase] = force * out[phase] / total_weight


@dataclass(frozen=True, eq=False)
class ForceToCurrentTable:
    """Phase-a current reference over one pole pitch and the force range.

    Attributes
    ----------
    currents : shape (size, size), A, read-only. Row i is the position x_i = i p / (size − 1),
        column j the force magnitude f_j = force_max (j / (size − 1))²; the entry is
        √(f_j / (c |sin α_a(x_i)|)), capped at ``current_limit_A``.
    pitch_m : pole pitch p, m.
    force_max_N : largest force magnitude of the grid, N.
    current_limit_A : cap of the entries, A.
    """

    currents: np.ndarray
    pitch_m: float
    force_max_N: float
    current_limit_A: float

    @property
    def size(self) -> int:
        """Grid points per dimension."""
        return self.currents.shape[0]

    @property
    def positions_m(self) -> np.ndarray:
        """Row positions, shape (size,), m."""
        return np.linspace(0.0, self.pitch_m, self.size)

    @property
    def forces_N(self) -> np.ndarray:
        """Column force magnitudes, shape (size,), N."""
        return self.force_max_N * np.linspace(0.0, 1.0, self.size) ** 2


def _exact_phase_a_current(axis: AxisParameters, positions: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """√(f / (c |sin α_a|)) on positions (m) × forces (N), shape (positions, forces), A; +inf where sin α_a = 0."""
    sine = np.abs(np.sin(phase_angle(positions, 0, axis.pole_pitch_m)))
    with np.errstate(divide="ignore", invalid="ignore"):
        exact = np.sqrt(forces[np.newaxis, :] / (axis.force_constant_N_per_A2 * sine[:, np.newaxis]))
    exact[:, forces == 0.0] = 0.0
    return exact


def build_force_to_current_table(axis: AxisParameters, *, size: int = 27) -> ForceToCurrentTable:
    """Tabulate the exact inverse force law of phase a, up to ``axis.force_limit_N``.

    Parameters
    ----------
    axis : the axis whose force law is inverted.
    size : grid points per dimension, ≥ 2 (the paper uses 27).
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 2:
        raise ValueError(f"size must be an integer >= 2, got {size!r}")
    pitch = axis.pole_pitch_m
    force_max = axis.force_limit_N
    positions = np.linspace(0.0, pitch, size)
    forces = force_max * np.linspace(0.0, 1.0, size) ** 2
    exact = _exact_phase_a_current(axis, positions, forces)
    # Where sin α_a = 0 the exact inverse is infinite; a capped node there would drive the fading
    # phase of the neighbouring cells to the current limit even for tiny forces. Such nodes take the
    # exact inverse a quarter of a grid spacing from the zero instead.
    singular = np.abs(np.sin(phase_angle(positions, 0, pitch))) < 1e-9
    if singular.any():
        quarter = np.array([positions[1] / 4])
        exact[singular, :] = _exact_phase_a_current(axis, quarter, forces)[0]
    currents = np.minimum(exact, axis.current_limit_A)
    currents.setflags(write=False)
    return ForceToCurrentTable(
        currents=currents, pitch_m=pitch, force_max_N=force_max, current_limit_A=axis.current_limit_A
    )


@njit(cache=True, inline="always")
def lookup_current(
    x: float, force_magnitude: float, phase: int, pitch: float, force_max: float, currents: np.ndarray
) -> float:
    """Bilinear look-up of the current that gives ``force_magnitude`` in phase ``phase`` at ``x``.

    Phase k at x reads phase a's table at x − k p / 3 (mod p); the force axis is indexed by
    √(|force| / force_max) and clamps at ``force_max``.

    Parameters
    ----------
    x : position, m.
    force_magnitude : phase force magnitude, N.
    phase : 0, 1, 2 for a, b, c.
    pitch : pole pitch p, m.
    force_max : largest force of the table, N.
    currents : shape (size, size), A, from :class:`ForceToCurrentTable`.

    Returns
    -------
    Current reference, A; NaN if ``x`` is not finite or ``force_magnitude`` is NaN.
    """
    last = currents.shape[0] - 1
    turns = (x - phase * pitch / 3.0) / pitch
    row = (turns - np.floor(turns)) * last  # the position modulo p, in rows (np.floor keeps NaN)
    column = math.sqrt(min(abs(force_magnitude) / force_max, 1.0)) * last
    if not (row >= 0.0 and column >= 0.0):
        return math.nan
    i = min(int(row), last - 1)
    j = min(int(column), last - 1)
    u = row - i
    w = column - j
    return (1.0 - u) * ((1.0 - w) * currents[i, j] + w * currents[i, j + 1]) + u * (
        (1.0 - w) * currents[i + 1, j] + w * currents[i + 1, j + 1]
    )


@njit(cache=True, inline="always")
def phase_current_references(
    x: float,
    force: float,
    pitch: float,
    force_max: float,
    currents: np.ndarray,
    phase_forces_out: np.ndarray,
    currents_out: np.ndarray,
) -> None:
    """Excitation and linearisation of one current-loop period: force command to phase currents.

    Parameters
    ----------
    x : position, m.
    force : total force command, N.
    pitch : pole pitch p, m.
    force_max : largest force of the table, N.
    currents : shape (size, size), A, the phase-a table.
    phase_forces_out : shape (3,), filled with the phase force references, N.
    currents_out : shape (3,), filled with the phase current references, A.
    """
    split_force(x, force, pitch, phase_forces_out)
    for phase in range(PHASE_COUNT):
        if phase_forces_out[phase] == 0.0:
            currents_out[phase] = 0.0
        else:
            currents_out[phase] = lookup_current(x, phase_forces_out[phase], phase, pitch, force_max, currents)


@njit(cache=True)
def _capped_exact_force(
    x: float, phase_forces: np.ndarray, pitch: float, l_swing: float, current_limit: float
) -> float:
    """Total force, N, from the exact inverse's currents of ``phase_forces`` (3,), each capped at ``current_limit``."""
    produced = 0.0
    for phase in range(PHASE_COUNT):
        if phase_forces[phase] != 0.0:
            current = min(current_for_force(x, phase_forces[phase], phase, pitch, l_swing), current_limit)
            produced += phase_force(x, current, phase, pitch, l_swing)
    return produced


@njit(cache=True)
def _table_and_exact_forces(
    positions: np.ndarray,
    forces: np.ndarray,
    pitch: float,
    l_swing: float,
    force_max: float,
    currents: np.ndarray,
    current_limit: float,
) -> np.ndarray:
    """Total force from the table's and from the exact inverse's phase currents, both capped.

    Returns shape (2, positions, forces), N: [0] from the currents of
    :func:`phase_current_references`, [1] from :func:`current_for_force` of the same phase force
    references; every current goes through min(i, ``current_limit``) before the exact force law.
    """
    produced = np.empty((2, positions.size, forces.size))
    phase_forces = np.empty(PHASE_COUNT)
    phase_currents = np.empty(PHASE_COUNT)
    for i in range(positions.size):
        x = positions[i]
        for j in range(forces.size):
            phase_current_references(x, forces[j], pitch, force_max, currents, phase_forces, phase_currents)
            from_table = 0.0
            for phase in range(PHASE_COUNT):
                from_table += phase_force(x, min(phase_currents[phase], current_limit), phase, pitch, l_swing)
            produced[0, i, j] = from_table
            produced[1, i, j] = _capped_exact_force(x, phase_forces, pitch, l_swing, current_limit)
    return produced


@njit(cache=True)
def _exact_forces(
    positions: np.ndarray, forces: np.ndarray, pitch: float, l_swing: float, current_limit: float
) -> np.ndarray:
    """Total force from the exact inverse's capped currents of the split commands, (positions, forces), N."""
    produced = np.empty((positions.size, forces.size))
    phase_forces = np.empty(PHASE_COUNT)
    for i in range(positions.size):
        for j in range(forces.size):
            split_force(positions[i], forces[j], pitch, phase_forces)
            produced[i, j] = _capped_exact_force(positions[i], phase_forces, pitch, l_swing, current_limit)
    return produced


@njit(cache=True)
def _feasible_force(positions: np.ndarray, pitch: float, force_constant: float, current_limit: float) -> np.ndarray:
    """Largest command magnitude the capped exact inverse meets at each position, per sign, N.

    Under the Table-2 split phase k takes the share w_k of the command and needs
    i_k² = |f| w_k / (c |sin α_k|), so the command is met while |f| ≤ c I² |sin α_k| / w_k for every
    active phase. Returns shape (positions, 2): column 0 for f > 0, column 1 for f < 0.
    """
    feasible = np.empty((positions.size, 2))
    shares = np.empty(PHASE_COUNT)
    for i in range(positions.size):
        for column in range(2):
            sign = 1.0 if column == 0 else -1.0
            split_force(positions[i], sign, pitch, shares)
            largest = math.inf
            for phase in range(PHASE_COUNT):
                if shares[phase] != 0.0:
                    sine = abs(math.sin(phase_angle(positions[i], phase, pitch)))
                    largest = min(largest, force_constant * current_limit**2 * sine / abs(shares[phase]))
            feasible[i, column] = largest
    return feasible


@njit(cache=True)
def _lookup_grid(
    positions: np.ndarray, forces: np.ndarray, pitch: float, force_max: float, currents: np.ndarray
) -> np.ndarray:
    """Phase-a table currents, shape (positions, forces), A."""
    looked_up = np.empty((positions.size, forces.size))
    for i in range(positions.size):
        for j in range(forces.size):
            looked_up[i, j] = lookup_current(positions[i], forces[j], 0, pitch, force_max, currents)
    return looked_up


@dataclass(frozen=True)
class ErrorStatistics:
    """Worst case and RMS of an error over a grid, and where the worst case is.

    Attributes
    ----------
    worst_percent : largest absolute error, % of full scale.
    rms_percent : root mean square error, % of full scale.
    worst_position_m : position of the worst case, m.
    worst_force_N : force (command or magnitude) of the worst case, N.
    """

    worst_percent: float
    rms_percent: float
    worst_position_m: float
    worst_force_N: float


def _statistics(errors_percent: np.ndarray, positions: np.ndarray, forces: np.ndarray) -> ErrorStatistics:
    i, j = np.unravel_index(np.argmax(np.abs(errors_percent)), errors_percent.shape)
    return ErrorStatistics(
        worst_percent=float(abs(errors_percent[i, j])),
        rms_percent=float(np.sqrt(np.mean(errors_percent**2))),
        worst_position_m=float(positions[i]),
        worst_force_N=float(forces[j]),
    )


@dataclass(frozen=True)
class LookupErrorReport:
    """A total-force error over one pole pitch and the command range, in % of full scale.

    Attributes
    ----------
    everywhere : over one pitch and every force command of the grid in [−force_max, force_max].
    away_from_boundaries : the same without positions closer than ``boundary_margin_m`` to a
        Table-2 segment boundary (a multiple of p / 6).
    boundary_margin_m : half-width of the excluded band, m.
    full_scale_N : force the percentages refer to (force_max), N.
    """

    everywhere: ErrorStatistics
    away_from_boundaries: ErrorStatistics
    boundary_margin_m: float
    full_scale_N: float


@dataclass(frozen=True)
class CurrentLimitShortfallReport(LookupErrorReport):
    """Force the capped exact inverse produces against the command: what the current limit costs.

    Attributes
    ----------
    feasible_command_fraction : largest |f| / force_max, at most 1, that the capped exact inverse
        meets at every grid position beyond ``boundary_margin_m`` of a boundary, for both signs.
    """

    feasible_command_fraction: float


def _check_matching(axis: AxisParameters, table: ForceToCurrentTable, positions: int, forces: int) -> None:
    if table.pitch_m != axis.pole_pitch_m:
        raise ValueError(f"table.pitch_m must equal axis.pole_pitch_m = {axis.pole_pitch_m!r}, got {table.pitch_m!r}")
    _check_grid(positions, forces)


def _check_grid(positions: int, forces: int) -> None:
    for name, value in (("positions", positions), ("forces", forces)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {value!r}")


def _command_grid(
    pitch: float, force_max: float, positions: int, forces: int, boundary_margin_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions uniform over [0, p], commands uniform in ±√|f| over [−force_max, force_max].

    Returns the position grid (m), the command grid (N) and the mask of positions at least
    ``boundary_margin_m`` (to rounding) from a multiple of p / 6.
    """
    if not 0.0 <= boundary_margin_m < pitch / 12.0:
        raise ValueError(f"boundary_margin_m must be in [0, {pitch / 12.0!r}) m, got {boundary_margin_m!r}")
    position_grid = np.linspace(0.0, pitch, positions)
    root = np.linspace(-1.0, 1.0, forces)
    force_grid = force_max * root * np.abs(root)
    segment = pitch / 6.0
    distance = np.abs(position_grid - segment * np.round(position_grid / segment))
    away = distance >= boundary_margin_m - 1e-12 * pitch
    if not away.any():
        raise ValueError(f"positions = {positions!r} leaves no grid position beyond boundary_margin_m")
    return position_grid, force_grid, away


def measure_lookup_error(
    axis: AxisParameters,
    table: ForceToCurrentTable,
    *,
    positions: int = 1201,
    forces: int = 201,
    boundary_margin_m: float = 0.25e-3,
) -> LookupErrorReport:
    """The table's inverse error against the exact inverse, as total force, % of force_max.

    Each command goes through the Table-2 split; the table's currents
    (:func:`phase_current_references`) and the exact inverse's currents
    (:func:`~workbench.electromagnetics.current_for_force`) of the same phase force references
    both pass through the drive limit min(i, ``axis.current_limit_A``), and the error is the
    difference of their total forces under the exact force law. The current limit's own cost,
    the capped exact inverse against the command, is :func:`measure_current_limit_shortfall`.

    The grid is ``positions`` points uniform over [0, p] and ``forces`` commands uniform in
    ±√|f| over [−force_max, force_max] (f = force_max s |s|, s uniform in [−1, 1]): the current
    goes as √f, so this samples the current range uniformly, like the table's force axis.

    Parameters
    ----------
    axis : the axis, for its pitch, LΔ and current limit.
    table : its look-up table; ``table.force_max_N`` is the command range and the full scale.
    positions, forces : grid points, integers ≥ 2 each.
    boundary_margin_m : half-width of the band around segment boundaries left out of
        ``away_from_boundaries``, m, in [0, p / 12).
    """
    _check_matching(axis, table, positions, forces)
    pitch = axis.pole_pitch_m
    position_grid, force_grid, away = _command_grid(pitch, table.force_max_N, positions, forces, boundary_margin_m)
    produced = _table_and_exact_forces(
        position_grid, force_grid, pitch, axis.inductance_swing_H, table.force_max_N, table.currents,
        axis.current_limit_A,
    )
    errors_percent = 100.0 / table.force_max_N * (produced[0] - produced[1])
    return LookupErrorReport(
        everywhere=_statistics(errors_percent, position_grid, force_grid),
        away_from_boundaries=_statistics(errors_percent[away], position_grid[away], force_grid),
        boundary_margin_m=boundary_margin_m,
        full_scale_N=table.force_max_N,
    )


def measure_current_limit_shortfall(
    axis: AxisParameters,
    *,
    positions: int = 1201,
    forces: int = 201,
    boundary_margin_m: float = 0.25e-3,
    command_fraction: float = 1.0,
) -> CurrentLimitShortfallReport:
    """Total force of the capped exact inverse against the command, % of ``axis.force_limit_N``.

    Each command goes through the Table-2 split, each phase force reference through the exact
    inverse and the drive limit min(i, ``axis.current_limit_A``), and the total force under the
    exact force law is compared with the command. Near a segment boundary the fading phase's
    exact current grows as |sin α|^(−1/4) and the limit cuts it: this is the force the limit
    costs under the Table-2 split, whatever the table. Same grid as :func:`measure_lookup_error`.

    Parameters
    ----------
    axis : the axis, for its pitch, LΔ, current limit and force_max (``force_limit_N``).
    positions, forces : grid points, integers ≥ 2 each.
    boundary_margin_m : half-width of the band around segment boundaries left out of
        ``away_from_boundaries`` and of the feasible fraction, m, in [0, p / 12).
    command_fraction : commands span ±``command_fraction`` · force_max, in (0, 1]; the full
        scale stays force_max.
    """
    _check_grid(positions, forces)
    if not 0.0 < command_fraction <= 1.0:
        raise ValueError(f"command_fraction must be in (0, 1], got {command_fraction!r}")
    pitch = axis.pole_pitch_m
    force_max = axis.force_limit_N
    position_grid, force_grid, away = _command_grid(
        pitch, command_fraction * force_max, positions, forces, boundary_margin_m
    )
    produced = _exact_forces(position_grid, force_grid, pitch, axis.inductance_swing_H, axis.current_limit_A)
    errors_percent = 100.0 / force_max * (produced - force_grid[np.newaxis, :])
    feasible = _feasible_force(position_grid[away], pitch, axis.force_constant_N_per_A2, axis.current_limit_A)
    return CurrentLimitShortfallReport(
        everywhere=_statistics(errors_percent, position_grid, force_grid),
        away_from_boundaries=_statistics(errors_percent[away], position_grid[away], force_grid),
        boundary_margin_m=boundary_margin_m,
        full_scale_N=force_max,
        feasible_command_fraction=float(min(feasible.min() / force_max, 1.0)),
    )


def measure_inverse_error(
    axis: AxisParameters, table: ForceToCurrentTable, *, positions: int = 1201, forces: int = 201
) -> ErrorStatistics:
    """Look-up current of phase a against the exact inverse (capped like the table), % of the cap.

    Parameters
    ----------
    axis : the axis, for its force constant.
    table : its look-up table.
    positions, forces : uniform grid points over [0, p] and [0, force_max], ≥ 2 each.
    """
    _check_matching(axis, table, positions, forces)
    position_grid = np.linspace(0.0, axis.pole_pitch_m, positions)
    force_grid = np.linspace(0.0, table.force_max_N, forces)
    exact = _exact_phase_a_current(axis, position_grid, force_grid)
    exact = np.minimum(exact, table.current_limit_A)
    looked_up = _lookup_grid(position_grid, force_grid, axis.pole_pitch_m, table.force_max_N, table.currents)
    return _statistics(100.0 / table.current_limit_A * (looked_up - exact), position_grid, force_grid)
