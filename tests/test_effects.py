"""The catalogue's force laws: the path form (workbench.effects.force_along, used by the diagnosis and the
concealed cases) against the simulator's compiled per-sample law (effect_force)."""
import numpy as np
import pytest

from workbench.effects import FORCE_EFFECTS, Effect, effect_force, force_along, pack_force_effects

EFFECTS = [Effect("force_ripple", {"period_m": 3e-3, "amplitude_N": 0.7, "phase_rad": 0.4}),
           Effect("load_force", {"F_N": -1.2}),
           Effect("position_spring", {"k_N_per_m": 250.0, "x0_m": 4e-3}),
           Effect("step_disturbance", {"F_N": 2.0, "t_s": 0.5}),
           Effect("coulomb_friction", {"Fc_N": 0.8}),
           Effect("stribeck_friction", {"Fc_N": 0.8, "Fs_N": 1.5, "vs_m_s": 0.01})]


@pytest.mark.parametrize("effect", EFFECTS, ids=lambda e: e.name)
def test_force_along_a_path_is_the_simulators_law(effect):
    rng = np.random.default_rng(1)
    x, v, t = rng.uniform(-0.02, 0.02, 200), rng.uniform(0.005, 0.05, 200) * rng.choice((-1, 1), 200), rng.uniform(0, 1, 200)
    packed = pack_force_effects([effect], "x")
    # a large drive force keeps the friction sliding (the stick phase is the simulator's own)
    simulator = [effect_force(packed, xi, vi, ti, 1e6 * np.sign(vi), 1.0, 1e-3) for xi, vi, ti in zip(x, v, t)]
    np.testing.assert_allclose(force_along(effect.name, effect.parameters, x, v, t, np.sign(v)), simulator,
                               rtol=1e-12, atol=1e-12)


def test_force_along_names_the_force_effects_when_given_another():
    assert set(FORCE_EFFECTS) == {e.name for e in EFFECTS}
    with pytest.raises(ValueError, match="not a force effect"):
        force_along("mass_change", {"dM_kg": 1.0}, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
