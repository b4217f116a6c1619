"""The sampled closed-loop map linearised on the snapshot's state (bws_mj.loop.sampled_map):
on the lumped plant it is the exact ZOH map of bws_mj.stability (two formulations); on the
sectioned rope its radius does not move with the step (the steps scaled to each entry) and
is the growth rate of the plant's own dynamics iterated from a small perturbation (power
iteration on the nonlinear period, no finite differences); counters and flags are no state."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.gain_design import load_gainset
from bws_mj import stability as st
from bws_mj.loop.sampled_map import CHECK_RATIO, at_rest, sampled_map
from bws_mj.plants.lumped import LumpedPlant

PULLEYS = {"rope": "sectioned", "pulley_inertia": True}


@pytest.mark.parametrize("name", ["rate_2khz", "rate_1khz", "adaptive_2khz"])
def test_lumped_map_from_the_state_is_the_exact_map(name):
    gs = load_gainset(name)
    rate = gs.control_rate_hz
    ctrl, extra = st._frozen_controller(gs.controller_spec(), gs.params, 1.0 / rate, None)
    st._load_controller_state(ctrl, extra, np.zeros(2 + len(extra)))
    sm = sampled_map(at_rest(LumpedPlant(gs.params.device, 1.0 / rate), ctrl), 1e-6)
    exact = np.linalg.eigvals(st.sampled_map(gs.params, gs.controller_spec(), rate))
    assert sm.J.shape == (st.N_Z + len(extra),) * 2
    assert sm.radius == pytest.approx(np.max(np.abs(exact)), abs=1e-9)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(sm.J)), np.sort_complex(exact),
                       atol=1e-8)


def test_sectioned_rope_radius_is_resolved_and_is_the_dynamics_growth():
    """rate_2khz on turning pulleys: one step for every entry read 1.2816 / 1.2491 at 1e-8 /
    1e-7; the scaled steps give one radius at both sizes, and the period itself, iterated
    from a perturbation, grows by that factor per period."""
    gs = load_gainset("rate_2khz")
    sm = st.mujoco_state_map(gs.params, gs.controller_spec(), 2000.0, PULLEYS)
    m = sampled_map(sm, st.MUJOCO_PERTURBATION)
    c = m.conditioning
    assert c["check_step"] == pytest.approx(st.MUJOCO_PERTURBATION / CHECK_RATIO)
    assert c["radius_spread"] < 1e-4 and c["eigenvalue_condition"] < 100.0
    assert m.radius > 1.0  # the set loses stability there (its runs diverge)
    rng = np.random.default_rng(0)
    x, y = sm.x0 + 1e-4 * m.steps * rng.standard_normal(len(sm.x0)), sm.x0.copy()
    norms = []
    for _ in range(60):
        x, y = sm.period(x), sm.period(y)
        norms.append(np.linalg.norm((x - y) / m.steps))
    k = np.arange(20, 60)
    growth = np.exp(np.polyfit(k, np.log(norms[20:]), 1)[0])
    assert growth == pytest.approx(m.radius, abs=2e-3)


def test_counters_flags_and_frozen_estimates_are_no_state():
    gs = load_gainset("adaptive_2khz")
    m = st.mujoco_map(gs.params, gs.controller_spec(), 2000.0, {"measurement_delay": True},
                      check=False)
    from bws_mj.plants.mujoco import records as R

    state = [int(lab.split("[")[1][:-1]) for lab in m.labels if lab.startswith("plant.state")]
    assert state == R.flat_slots("prev")  # the held measurement only
    ctrl = [lab for lab in m.labels if lab.startswith("controller.")]
    assert ctrl[:2] == ["controller.state[0]", "controller.state[1]"]  # theta_ad and its rate
    assert len(ctrl) == 3  # and the force integral; a_hat (frozen) and the flag are not state


class _Records:
    """A state held in a record array (numpy structured dtype, shape (1,)), as the plants'
    and controllers' state records: x (1) and v (3), one period x' = x/2 + v_0, v' = 0.9 v."""

    def __init__(self):
        self.rec = np.zeros(1, dtype=[("x", np.float64), ("v", np.float64, (3,))])
        self.rec["v"] = 1.0

    def state_arrays(self):
        return {"rec": self.rec}

    def step(self):
        r = self.rec[0]
        r["x"] = 0.5 * r["x"] + r["v"][0]
        r["v"] = 0.9 * r["v"]


def test_record_arrays_are_state_too():
    from bws_mj.loop.sampled_map import StateMap
    from bws_mj.state import from_vector, restore_state, save_state, state_vector

    obj, other = _Records(), _Records()
    saved = save_state(obj)
    obj.step()
    restore_state(obj, saved)
    assert np.array_equal(obj.rec, other.rec)
    vec = state_vector(saved)
    assert vec.tolist() == [0.0, 1.0, 1.0, 1.0]
    assert np.array_equal(from_vector(saved, vec).arrays["rec"], saved.arrays["rec"])
    sm = StateMap(obj, _Records(), lambda p, c: p.step())
    m = sampled_map(sm, 1e-6, check=False)
    assert len(m.labels) == 4  # the other object's state is held: no state of the map
    assert m.radius == pytest.approx(0.9, abs=1e-9)
