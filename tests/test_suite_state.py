"""The dm_control physics copied and restored through the snapshot (bws_mj.state):
``Physics.copy()`` then the same actions on both give the same observations, and
``get_state``, 5 actions, ``set_state``, the same 5 actions give the same observations, bit
for bit, on the tendon rope and the sectioned rope (its mass, slip, delay and noise)."""

from __future__ import annotations

import numpy as np
import pytest

from bws_mj import suite
from bws_mj.errors import ScenarioError

SENSOR = {"force_noise": True, "measurement_delay": True, "force_quantization": True}
SECTIONED = {"rope": "sectioned", "pulley_inertia": True, "rope_mass": True,
             "rope_damping": True, "capstan_slip": True, "permanent_elongation": True, **SENSOR}
ACTIONS = [np.array([0.3 + 0.2 * i]) for i in range(5)]


def _flat(ts) -> np.ndarray:
    return np.concatenate([np.asarray(v).ravel() for v in ts.observation.values()])


def _warm_env(effects):
    """Returns an environment 20 periods into an episode under its default policy."""
    env = suite.load("hold_force", seed=4, effects=effects)
    policy = suite.controller_policy(env)
    ts = env.reset()
    for _ in range(20):
        ts = env.step(policy(ts))
    return env


def _physics_obs(physics) -> np.ndarray:
    return np.concatenate([physics.measurement(), physics.torso_motion(), [physics.rope_force(),
                           physics.time()]])


@pytest.mark.parametrize("effects", [SENSOR, SECTIONED], ids=["tendon", "sectioned"])
def test_get_state_set_state_restores_the_run(effects):
    env = _warm_env(effects)
    saved = env.physics.get_state()
    first = [_flat(env.step(a)) for a in ACTIONS]
    f_first = env.physics.rope_force()
    env.physics.set_state(saved)
    again = [_flat(env.step(a)) for a in ACTIONS]
    assert np.array_equal(np.array(first), np.array(again))
    assert env.physics.rope_force() == f_first
    # dm_control's own meaning of a state (MuJoCo's alone) is still there, and is not a run's
    assert env.physics.get_state(sig=1).size < saved.size


@pytest.mark.parametrize("share_model", [False, True])
@pytest.mark.parametrize("effects", [SENSOR, SECTIONED], ids=["tendon", "sectioned"])
def test_copy_then_the_same_actions_on_both(effects, share_model):
    env = _warm_env(effects)
    twin = env.physics.copy(share_model=share_model)
    assert twin.data.ptr is not env.physics.data.ptr
    assert (twin.model.ptr is env.physics.model.ptr) == share_model
    for a in ACTIONS:
        for ph in (env.physics, twin):
            ph.set_control(a)
            ph.step(ph.plant.substeps)
        assert np.array_equal(_physics_obs(env.physics), _physics_obs(twin))
    # independent: stepping the copy alone leaves the original where it was
    before = _physics_obs(env.physics)
    twin.set_control(ACTIONS[0])
    twin.step(twin.plant.substeps)
    assert np.array_equal(_physics_obs(env.physics), before)


def test_a_state_of_another_plant_is_refused():
    tendon = _warm_env({})
    sect = suite.load("hold_force", seed=4, effects=SECTIONED)
    sect.reset()
    with pytest.raises(ScenarioError, match="BWS physics state has shape"):
        sect.physics.set_state(tendon.physics.get_state())
