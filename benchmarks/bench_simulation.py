"""Speed of the simulator: the two-axis adaptive square wave against real time and against solve_ivp.

Run: ``python benchmarks/bench_simulation.py``. Prints a table of ratios with the absolute figures.
Goal (issue 2): the simulation runs at least 100x faster than real time on one core.
The baseline integrates the same plant (``workbench.plant.plant_derivative``, both axes) with
``scipy.integrate.solve_ivp`` over one simulated second, tick by tick, driven by the phase voltages
the simulation recorded: the plant alone, without any controller.
"""
from __future__ import annotations

import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from workbench.effects import pack_force_effects
from workbench.parameters import default_table
from workbench.plant import plant_derivative
from workbench.simulation import SimulationSettings, _plant_constants, simulate
from workbench.effects import plant_modifiers

SIMULATED_S = 9.0
REPEATS = 9


def _time_simulation() -> tuple[float, float]:
    """(fastest, median) wall time of REPEATS warm runs, s. Wall time on this VM wanders by up to 2x
    between runs; the fastest run is the machine's capability, the median what a user sees."""
    settings = SimulationSettings(experiment="square", controller="adaptive", duration_s=SIMULATED_S)
    simulate(SimulationSettings(experiment="square", controller="adaptive", duration_s=0.01))  # compile
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        simulate(settings)
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def _time_solve_ivp(seconds: float = 1.0) -> float:
    recording = simulate(SimulationSettings(experiment="square", controller="adaptive", duration_s=seconds, quantize=False))
    table = default_table()
    start = time.perf_counter()
    for axis in (table.x, table.y):
        constants = _plant_constants(axis, plant_modifiers((), axis.name))
        effects = pack_force_effects((), axis.name)
        channel = recording.channel(f"{axis.name}/current_loop")
        voltages = np.vstack([channel[f"{axis.name}/v_{phase}"] for phase in "abc"]).T.copy()
        t = channel.t_s
        tick = t[1] - t[0]
        derivative = np.zeros(5)
        forces = np.zeros(2)

        def rhs(time_s, state, applied):
            plant_derivative(state, applied, time_s, constants, effects, derivative, forces)
            return derivative.copy()

        state = np.zeros(5)
        for index in range(len(t)):
            solution = solve_ivp(rhs, (t[index], t[index] + tick), state, args=(voltages[index],),
                                 method="RK45", rtol=1e-9, atol=1e-12)
            state = solution.y[:, -1]
    return time.perf_counter() - start


def main() -> None:
    fastest_s, median_s = _time_simulation()
    solve_ivp_s = _time_solve_ivp(1.0)
    per_second = median_s / SIMULATED_S
    rows = [
        ("simulation vs real time, fastest run (goal >= 100x)", f"{SIMULATED_S / fastest_s:8.1f}x",
         f"{fastest_s * 1e3:8.1f} ms for {SIMULATED_S:.0f} s simulated"),
        ("simulation vs real time, median run", f"{SIMULATED_S / median_s:8.1f}x",
         f"{median_s * 1e3:8.1f} ms for {SIMULATED_S:.0f} s simulated"),
        ("simulation (median) vs solve_ivp plant only", f"{solve_ivp_s / per_second:8.1f}x",
         f"{solve_ivp_s:8.2f} s for 1 s simulated by solve_ivp (RK45, rtol 1e-9)"),
    ]
    width = max(len(row[0]) for row in rows)
    print(f"{'comparison':{width}}  {'ratio':>9}  absolute")
    for name, ratio, absolute in rows:
        print(f"{name:{width}}  {ratio:>9}  {absolute}")


if __name__ == "__main__":
    main()
