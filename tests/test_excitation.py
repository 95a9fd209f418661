"""Multi-phase excitation (Table 2) and the force-to-current look-up table."""
import math
import re
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from workbench.electromagnetics import phase_angle
from workbench.excitation import (
    build_force_to_current_table,
    lookup_current,
    measure_current_limit_shortfall,
    measure_inverse_error,
    measure_lookup_error,
    phase_current_references,
    split_force,
)
from workbench.parameters import x_axis, y_axis

pytestmark = pytest.mark.filterwarnings("error")

PITCH = 12e-3

# Table 2: per 2 mm segment of the pitch, the phases (0 = a, 1 = b, 2 = c) active for f > 0 and f < 0.
TABLE_2 = [
    ({1}, {0, 2}),
    ({1, 2}, {0}),
    ({2}, {0, 1}),
    ({0, 2}, {1}),
    ({0}, {1, 2}),
    ({0, 1}, {2}),
]

_TABLES = {"x": build_force_to_current_table(x_axis()), "y": build_force_to_current_table(y_axis())}


def split(x: float, force: float) -> np.ndarray:
    out = np.full(3, np.nan)
    split_force(x, force, PITCH, out)
    return out


def assert_valid_split(x: float, force: float, phase_forces: np.ndarray) -> None:
    for phase, phase_force_N in enumerate(phase_forces):
        if phase_force_N != 0.0:
            # f_k = −c i² sin α_k: a phase gives the sign opposite to sin α_k.
            assert np.sign(phase_force_N) == -np.sign(math.sin(phase_angle(x, phase, PITCH))), (x, force, phase)
            assert np.sign(phase_force_N) == np.sign(force), (x, force, phase)
    assert abs(phase_forces.sum() - force) <= 1e-12 * abs(force), (x, force, phase_forces)


def test_split_force_dense_grid_signs_and_sum() -> None:
    for x in np.linspace(-PITCH, 2 * PITCH, 3001):
        for force in (-250.0, -1.0, -1e-6, 1e-6, 1.0, 250.0):
            phase_forces = split(x, force)
            assert np.count_nonzero(phase_forces) in (1, 2), (x, force, phase_forces)
            assert_valid_split(x, force, phase_forces)


@settings(derandomize=True, max_examples=500, deadline=None)
@given(
    x=st.floats(-1.0, 1.0, allow_nan=False),
    force=st.floats(-1e4, 1e4, allow_nan=False).filter(lambda force: force != 0.0),
)
def test_split_force_property_signs_and_sum(x: float, force: float) -> None:
    assert_valid_split(x, force, split(x, force))


def test_zero_force_gives_zeros() -> None:
    for x in (0.0, 1e-3, 5.5e-3, -7e-3):
        np.testing.assert_array_equal(split(x, 0.0), np.zeros(3))


def test_first_segment_row_of_table_2() -> None:
    x = 1e-3
    np.testing.assert_array_equal(split(x, 10.0), [0.0, 10.0, 0.0])
    sin_alpha = math.sqrt(abs(math.sin(2 * math.pi * x / PITCH)))
    sin_gamma = math.sqrt(abs(math.sin(2 * math.pi * x / PITCH - 4 * math.pi / 3)))
    expected_a = -10.0 * sin_alpha / (sin_alpha + sin_gamma)
    expected_c = -10.0 * sin_gamma / (sin_alpha + sin_gamma)
    np.testing.assert_allclose(split(x, -10.0), [expected_a, 0.0, expected_c], rtol=1e-14)
    x = 0.4e-3
    sin_alpha = math.sqrt(abs(math.sin(2 * math.pi * x / PITCH)))
    sin_gamma = math.sqrt(abs(math.sin(2 * math.pi * x / PITCH - 4 * math.pi / 3)))
    np.testing.assert_allclose(
        split(x, -3.0), [-3.0 * sin_alpha / (sin_alpha + sin_gamma), 0.0, -3.0 * sin_gamma / (sin_alpha + sin_gamma)],
        rtol=1e-14,
    )


@pytest.mark.parametrize("segment", range(6))
def test_active_phases_in_every_segment(segment: int) -> None:
    positive, negative = TABLE_2[segment]
    for offset in (0.05e-3, 0.7e-3, 1.0e-3, 1.95e-3):
        for periods in (-2, 0, 1, 5):
            x = segment * 2e-3 + offset + periods * PITCH
            assert set(np.flatnonzero(split(x, 7.0))) == positive, (x, "f > 0")
            assert set(np.flatnonzero(split(x, -7.0))) == negative, (x, "f < 0")


@pytest.mark.parametrize("axis", [x_axis(), y_axis()], ids=["x", "y"])
def test_table_entries_invert_the_force_law(axis) -> None:
    table = build_force_to_current_table(axis)
    assert table.currents.shape == (27, 27)
    assert table.force_max_N == axis.force_limit_N and table.current_limit_A == axis.current_limit_A
    np.testing.assert_allclose(table.positions_m, np.arange(27) * axis.pole_pitch_m / 26, rtol=1e-15)
    np.testing.assert_allclose(table.forces_N, axis.force_limit_N * (np.arange(27) / 26) ** 2, rtol=1e-15)
    positions, forces = np.meshgrid(table.positions_m, table.forces_N, indexing="ij")
    # Written out here, independent of the module: f_a = −(π LΔ i² / p) sin(2π x / p).
    # Nodes where sin α = 0 (0, p/2, p) hold the exact inverse a quarter of a grid spacing away.
    sines = np.sin(2 * math.pi * positions / axis.pole_pitch_m)
    singular = np.abs(sines) < 1e-9
    assert singular[:, 0].sum() == 3
    sines = np.where(singular, math.sin(2 * math.pi * (axis.pole_pitch_m / 26 / 4) / axis.pole_pitch_m), sines)
    produced = -math.pi * axis.inductance_swing_H * table.currents**2 / axis.pole_pitch_m * sines
    below_cap = table.currents < axis.current_limit_A
    assert below_cap.sum() > 27 * 27 / 2
    np.testing.assert_allclose(np.abs(produced[below_cap]), forces[below_cap], rtol=1e-12, atol=0.0)
    capped = ~below_cap
    np.testing.assert_array_equal(table.currents[capped], axis.current_limit_A)
    # Capped entries are where the exact inverse would exceed the limit.
    assert np.all(np.abs(produced[capped]) <= forces[capped] * (1 + 1e-12))
    with pytest.raises(ValueError):
        table.currents[0, 0] = 1.0


def test_table_size_is_validated() -> None:
    for size in (1, 0, -3, 2.5, True):
        with pytest.raises(ValueError, match="size"):
            build_force_to_current_table(x_axis(), size=size)
    assert build_force_to_current_table(x_axis(), size=2).currents.shape == (2, 2)


def test_lookup_hits_nodes_shifts_phases_and_clamps() -> None:
    axis = x_axis()
    table = build_force_to_current_table(axis)
    pitch, force_max, currents = axis.pole_pitch_m, table.force_max_N, table.currents
    for i in (1, 5, 12, 20):
        for j in (0, 3, 26):
            x, force = table.positions_m[i], table.forces_N[j]
            assert lookup_current(x, force, 0, pitch, force_max, currents) == pytest.approx(currents[i, j], rel=1e-12)
            for phase in (1, 2):
                shifted = lookup_current(x + phase * pitch / 3 - 3 * pitch, force, phase, pitch, force_max, currents)
                assert shifted == pytest.approx(currents[i, j], rel=1e-9)
    x = 3.3e-3
    assert lookup_current(x, 10 * force_max, 0, pitch, force_max, currents) == lookup_current(
        x, force_max, 0, pitch, force_max, currents
    )
    assert math.isnan(lookup_current(math.nan, 1.0, 0, pitch, force_max, currents))


@settings(derandomize=True, max_examples=300, deadline=None)
@given(
    x=st.floats(-1.0, 1.0, allow_nan=False),
    force=st.floats(-1e3, 1e3, allow_nan=False),
    phase=st.integers(0, 2),
)
def test_lookup_current_stays_within_the_cap(x: float, force: float, phase: int) -> None:
    table = _TABLES["y"]
    current = lookup_current(x, force, phase, table.pitch_m, table.force_max_N, table.currents)
    assert 0.0 <= current <= table.current_limit_A


def test_phase_current_references_is_split_then_lookup() -> None:
    axis = x_axis()
    table = _TABLES["x"]
    phase_forces, currents = np.empty(3), np.empty(3)
    for x in np.linspace(-PITCH, PITCH, 97):
        for force in (-40.0, -3.0, 0.0, 2.0, 45.0):
            phase_current_references(
                x, force, axis.pole_pitch_m, table.force_max_N, table.currents, phase_forces, currents
            )
            np.testing.assert_array_equal(phase_forces, split(x, force))
            for phase in range(3):
                expected = 0.0 if phase_forces[phase] == 0.0 else lookup_current(
                    x, phase_forces[phase], phase, axis.pole_pitch_m, table.force_max_N, table.currents
                )
                assert currents[phase] == expected


def describe(name: str, report) -> str:
    lines = [f"{name} axis, % of {report.full_scale_N:.2f} N"]
    for label, statistics in (
        ("everywhere", report.everywhere),
        (f"beyond {report.boundary_margin_m * 1e3:.2f} mm of a boundary", report.away_from_boundaries),
    ):
        lines.append(
            f"{label}: worst {statistics.worst_percent:.3f} at x = {statistics.worst_position_m * 1e3:.3f} mm, "
            f"f = {statistics.worst_force_N:.2f} N, RMS {statistics.rms_percent:.3f}"
        )
    return "; ".join(lines)


def capped_force_by_hand(axis, x: float, force: float, table_currents: np.ndarray | None) -> float:
    """Total force of the split command's phase currents, table or exact inverse, capped, by hand."""
    pitch, c, limit = axis.pole_pitch_m, math.pi * axis.inductance_swing_H / axis.pole_pitch_m, axis.current_limit_A
    total = 0.0
    for phase, phase_force_N in enumerate(split(x, force)):
        if phase_force_N == 0.0:
            continue
        sine = math.sin(2 * math.pi * x / pitch - 2 * math.pi * phase / 3)
        if table_currents is None:
            current = math.sqrt(abs(phase_force_N) / (c * abs(sine)))
        else:
            current = lookup_current(x, phase_force_N, phase, pitch, axis.force_limit_N, table_currents)
        total += -c * min(current, limit) ** 2 * sine
    return total


@pytest.mark.parametrize("name, axis", [("x", x_axis()), ("y", y_axis())])
def test_lookup_error_of_the_27_by_27_table(name: str, axis) -> None:
    # The table against the exact inverse, both through the 5 A limit (the limit's own cost is
    # the shortfall below). Measured: worst 4.35 % at 0.72 mm from a boundary, |f| = 0.98 force_max
    # (the fading phase reads a cell next to a node capped at 5 A), RMS 0.97 % beyond 0.25 mm,
    # 1.10 % with the band, on commands uniform in √|f|.
    report = measure_lookup_error(axis, _TABLES[name])
    away = report.away_from_boundaries
    message = describe(name, report)
    assert away.worst_percent < 5.0, message
    assert away.rms_percent < 1.0, message
    assert report.everywhere.worst_percent >= away.worst_percent, message  # a superset of points
    # The worst case again, by hand with the force law written out.
    x, force = away.worst_position_m, away.worst_force_N
    by_hand = capped_force_by_hand(axis, x, force, _TABLES[name].currents) - capped_force_by_hand(axis, x, force, None)
    assert 100 * abs(by_hand) / report.full_scale_N == pytest.approx(away.worst_percent, rel=1e-9), message


@pytest.mark.parametrize("name, axis", [("x", x_axis()), ("y", y_axis())])
def test_current_limit_shortfall_is_reported(name: str, axis) -> None:
    report = measure_current_limit_shortfall(axis)
    message = describe(name, report) + f"; feasible up to {report.feasible_command_fraction:.4f} force_max"
    assert report.full_scale_N == axis.force_limit_N, message
    for statistics in (report.everywhere, report.away_from_boundaries):
        assert 0.0 <= statistics.rms_percent <= statistics.worst_percent < 100.0, message
    # Reported, not bounded: at full command the limit costs more than the table (about 14 %).
    assert report.away_from_boundaries.worst_percent > 5.0, message
    # At 0.25 mm from a boundary the fading phase has |sin| = s_f = sin(2π d / p), its partner
    # s_p = sin(π/3 − 2π d / p); phase k needs |f| w_k / (c |sin_k|) ≤ I², w ∝ √|sin|, so the
    # command is met up to √s_f (√s_f + √s_p) c I², and force_max = c I² sin(π/3).
    angle = 2 * math.pi * report.boundary_margin_m / axis.pole_pitch_m
    expected = math.sqrt(math.sin(angle)) * (math.sqrt(math.sin(angle)) + math.sqrt(math.sin(math.pi / 3 - angle)))
    assert report.feasible_command_fraction == pytest.approx(expected / math.sin(math.pi / 3), rel=1e-9), message
    # Small commands, and any command up to the feasible fraction, are met beyond the margin.
    for fraction in (0.3, report.feasible_command_fraction):
        small = measure_current_limit_shortfall(axis, command_fraction=fraction)
        assert small.away_from_boundaries.worst_percent < 1e-10, describe(f"{name} at {fraction:.3f}", small)
        assert small.everywhere.worst_percent > 0.0, describe(f"{name} at {fraction:.3f}", small)
    above = measure_current_limit_shortfall(axis, command_fraction=1.02 * report.feasible_command_fraction)
    assert above.away_from_boundaries.worst_percent > 1e-6, describe(f"{name} above", above)


def test_error_reports_are_consistent() -> None:
    axis = x_axis()
    report = measure_lookup_error(axis, _TABLES["x"], positions=241, forces=41)
    shortfall = measure_current_limit_shortfall(axis, positions=241, forces=41)
    for item in (report, shortfall):
        for statistics in (item.everywhere, item.away_from_boundaries):
            assert 0.0 <= statistics.rms_percent <= statistics.worst_percent
            assert 0.0 <= statistics.worst_position_m <= axis.pole_pitch_m
            assert abs(statistics.worst_force_N) <= item.full_scale_N
        assert item.away_from_boundaries.worst_percent <= item.everywhere.worst_percent
    # A finer table of the same kind inverts better: the metric measures the table.
    fine_table = measure_lookup_error(axis, build_force_to_current_table(axis, size=121), positions=241, forces=41)
    assert fine_table.away_from_boundaries.rms_percent < report.away_from_boundaries.rms_percent / 2
    coarse = measure_inverse_error(axis, build_force_to_current_table(axis, size=14))
    fine = measure_inverse_error(axis, _TABLES["x"])
    assert 0.0 < fine.rms_percent < coarse.rms_percent
    assert fine.worst_percent <= 100.0
    with pytest.raises(ValueError, match="pitch_m"):
        measure_lookup_error(axis, build_force_to_current_table(replace(axis, pole_pitch_m=10e-3)))
    with pytest.raises(ValueError, match="boundary_margin_m"):
        measure_lookup_error(axis, _TABLES["x"], boundary_margin_m=1e-3)
    with pytest.raises(ValueError, match="boundary_margin_m"):
        measure_current_limit_shortfall(axis, boundary_margin_m=-1e-3)
    with pytest.raises(ValueError, match="positions"):
        measure_inverse_error(axis, _TABLES["x"], positions=1)
    with pytest.raises(ValueError, match="positions"):
        measure_lookup_error(axis, _TABLES["x"], positions=3)
    with pytest.raises(ValueError, match="forces"):
        measure_current_limit_shortfall(axis, forces=2.5)
    for fraction in (0.0, 1.5, math.nan):
        with pytest.raises(ValueError, match="command_fraction"):
            measure_current_limit_shortfall(axis, command_fraction=fraction)


_ALLOCATIONS = re.compile(r"NRT_(MemInfo_alloc|MemInfo_new|Allocate|MemInfo_varsize)")


def test_current_path_is_allocation_free() -> None:
    # Called 30 000 times per simulated second per axis from the simulation kernel. Compiled
    # afresh (cached code cannot be inspected); the CPython wrappers are left out.
    table = _TABLES["x"]
    for function, arguments in (
        (lookup_current, (1e-3, 3.0, 1, PITCH, table.force_max_N, table.currents)),
        (phase_current_references, (1e-3, -3.0, PITCH, table.force_max_N, table.currents, np.empty(3), np.empty(3))),
    ):
        fresh = njit(cache=False)(function.py_func)
        assert fresh(*arguments) == function(*arguments)
        (ir,) = fresh.inspect_llvm().values()
        bodies = re.findall(r"^define[^\n]*@\"?([\w.$]+)[^\n]*\{(.*?)^\}", ir, flags=re.S | re.M)
        wrappers = ("_ZN7cpython", "cfunc")
        native = [body for name, body in bodies if "excitation" in name and not name.startswith(wrappers)]
        assert native, function.__name__
        for body in native:
            assert not _ALLOCATIONS.search(body), function.__name__
