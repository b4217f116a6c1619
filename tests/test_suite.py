"""Tests of the dm_control environment (bws_mj.suite) and the controllers as policies:
dm_env conformance, the same physics as the loop, specs, clipping, seeding, reset."""

from __future__ import annotations

import unittest

import numpy as np
import pytest
from dm_env import StepType, test_utils

from bws_mj import suite
from bws_mj.errors import ScenarioError
from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from bws_mj.signals import MEASUREMENT, REFERENCE
from controllers import as_policy, make_controller
from tests.conftest import run_bws

GAINS_2KHZ = load_params("rate_2khz")
RATE_HZ = 2000.0
LIMIT_NM = GAINS_2KHZ.multibody.servo_torque_limit_nm


def _episode(env, policy, *, record=lambda env: env.physics.rope_force()):
    """Returns the values of ``record`` at every period k = 0 .. n-1 and the last time step."""
    ts = env.reset()
    values = [record(env)]
    while True:
        ts = env.step(policy(ts))
        if ts.last():
            return np.array(values), ts
        values.append(record(env))


# ---- dm_env conformance on every task ----------------------------------------------------
class _Conformance(test_utils.EnvironmentTestMixin):
    task = "hold_force"

    def make_object_under_test(self):
        # 20 periods per episode: the action sequence below crosses two episode ends.
        return suite.load(self.task, params=GAINS_2KHZ, time_limit=0.01, random=0)

    def make_action_sequence(self):
        for i in range(50):
            yield np.array([0.5 * np.sin(i)])


class TestHoldForceConformance(_Conformance, unittest.TestCase):
    task = "hold_force"


class TestSigmoidProfileConformance(_Conformance, unittest.TestCase):
    task = "sigmoid_profile"


class TestLegsGiveWayConformance(_Conformance, unittest.TestCase):
    task = "legs_give_way"


def test_every_task_is_tested_for_conformance():
    tested = {c.task for c in (TestHoldForceConformance, TestSigmoidProfileConformance,
                               TestLegsGiveWayConformance)}
    assert tested == set(suite.TASKS)


# ---- the same physics as `bws simulate --plant mujoco` -------------------------------------
EQUALITY_CASES = [
    # (environment effects, the same effects as plant options of the loop, seed)
    ({"torque_limit": False}, {}, None),  # plain `bws simulate --plant mujoco`
    ({}, {"torque_limit": True}, None),  # the environment's default: the servo limit
    ({"torque_limit": False, "force_noise": True, "force_quantization": True,
      "measurement_delay": True}, {"force_noise": True, "force_quantization": True,
                                   "measurement_delay": True}, 11),
]


@pytest.mark.parametrize("env_effects,loop_effects,seed", EQUALITY_CASES,
                         ids=["unbounded", "servo-limit", "sensor-effects"])
def test_model_based_policy_reproduces_the_loop(env_effects, loop_effects, seed):
    env = suite.load("hold_force", params=GAINS_2KHZ, control_rate_hz=RATE_HZ, time_limit=2.0,
                     effects=env_effects, seed=seed)
    force, last = _episode(env, suite.controller_policy(env, "model-based"))
    opts = dict(loop_effects, **({"seed": seed} if seed is not None else {}))
    run = simulate(
        RunSpec.of(GAINS_2KHZ, Scenario("constant", "full", 2.0), "model-based", plant="mujoco",
                   control_rate_hz=RATE_HZ, log_rate_hz=RATE_HZ, plant_options=opts),
        progress=False,
    )
    assert run.metrics["ended"] == "completed" and last.discount == 1.0
    loop_force = run["force_N"]
    assert force.shape == loop_force.shape == (4000,)
    assert np.ptp(loop_force) > 100.0  # a real run, not a resting rope
    np.testing.assert_allclose(force, loop_force, rtol=0, atol=1e-9)
    # It is the same arithmetic: bit-equal, not only within 1e-9 N.
    np.testing.assert_array_equal(force, loop_force)


def test_the_environment_observes_what_the_loop_measured():
    env = suite.load("hold_force", params=GAINS_2KHZ, time_limit=0.5, effects={"force_noise": True},
                     seed=3, compensation="partial")
    seen, _ = _episode(env, suite.controller_policy(env),
                       record=lambda env: env.physics.measured_force())
    run = simulate(
        RunSpec.of(GAINS_2KHZ, Scenario("constant", "partial", 0.5), "model-based", plant="mujoco",
                   control_rate_hz=RATE_HZ, log_rate_hz=RATE_HZ,
                   plant_options={"force_noise": True, "torque_limit": True, "seed": 3}),
        progress=False,
    )
    np.testing.assert_array_equal(seen, run["force_measured_N"])


def test_accessors_read_the_plant_state_by_name():
    env = suite.load("legs_give_way", params=GAINS_2KHZ, time_limit=0.05, seed=0)
    ts = env.reset()
    policy = suite.controller_policy(env)
    for _ in range(40):
        ts = env.step(policy(ts))
        ph = env.physics
        extra = ph.plant.extras()
        assert ph.rope_force() == extra[3]
        assert ph.torso_height() == extra[0]
        np.testing.assert_array_equal(ph.trolley_positions(), extra[1:3])
        assert ph.motor_angle() == ph.measurement()[0]
        assert ph.motor_velocity() == ph.measurement()[1]
        assert ph.measured_force() == ts.observation["force_measured_N"][0]
        assert ph.time() == ph.period_index * (1.0 / RATE_HZ)  # the loop's t = k dt


def test_gear_screw_accessors_give_the_motor_angle():
    env = suite.load("hold_force", params=GAINS_2KHZ, time_limit=0.01, effects={"screw": "gear"})
    env.reset()
    for _ in range(10):
        env.step([1.0])
    np.testing.assert_allclose(env.physics.motor_angle(), env.physics.measurement()[0], rtol=1e-15)
    assert env.physics.motor_angle() > 0.0


def test_one_step_is_one_control_period_of_the_plants_substeps():
    env = suite.load("hold_force", params=GAINS_2KHZ, control_rate_hz=RATE_HZ)
    assert env.physics.plant.substeps == 10  # 50 us steps at 2 kHz (multibody.max_timestep_s)
    assert env.control_timestep() == pytest.approx(1 / RATE_HZ, rel=1e-12)
    env.reset()
    with pytest.raises(ScenarioError, match="10 physics steps"):
        env.physics.step(1)
    env = suite.load("hold_force", params=GAINS_2KHZ, substeps=4)
    assert env.physics.timestep() == pytest.approx(1 / RATE_HZ / 4, rel=1e-12)


def test_episode_length_is_the_time_limit_in_periods():
    for task, limit in (("hold_force", 20.0), ("sigmoid_profile", 20.0), ("legs_give_way", 8.0)):
        assert getattr(GAINS_2KHZ.suite, suite.TASKS[task].time_limit_field) == limit
    env = suite.load("sigmoid_profile", params=GAINS_2KHZ, time_limit=0.0235)
    ts, n = env.reset(), 0
    while not ts.last():
        ts, n = env.step([0.0]), n + 1
    assert n == 47 and env.physics.period_index == 47 and ts.discount == 1.0


# ---- specs, actions ------------------------------------------------------------------------
@pytest.mark.parametrize("compensation,torso", [
    ("full", ("torso_z_seen_m", "torso_velocity_seen_m_per_s", "torso_accel_seen_m_per_s2")),
    ("partial", ("torso_z_seen_m",)),
    ("none", ()),
])
def test_observation_spec_matches_the_compensation_variant(compensation, torso):
    env = suite.load("hold_force", params=GAINS_2KHZ, compensation=compensation)
    spec = env.observation_spec()
    assert tuple(spec) == MEASUREMENT[:4] + torso + REFERENCE
    ts = env.reset()
    assert tuple(ts.observation) == tuple(spec)
    for name, s in spec.items():
        s.validate(ts.observation[name])
    assert ts.observation["force_ref_N"][0] == GAINS_2KHZ.reference.constant_force_n


def test_action_spec_is_the_servo_limit_and_the_loop_default_is_unbounded():
    spec = suite.load("hold_force", params=GAINS_2KHZ).action_spec()
    assert spec.shape == (1,) and spec.name == "torque_Nm"
    assert spec.minimum[0] == -LIMIT_NM and spec.maximum[0] == LIMIT_NM == 3.8
    free = suite.load("hold_force", params=GAINS_2KHZ,
                      effects={"torque_limit": False}).action_spec()
    assert free.maximum[0] >= 1e10


def test_an_action_beyond_the_spec_is_clipped_to_it():
    def after(action):
        env = suite.load("hold_force", params=GAINS_2KHZ, time_limit=0.1)
        env.reset()
        for _ in range(5):
            ts = env.step(action)
        return np.concatenate(list(ts.observation.values())), env.physics.control()

    at_limit, u = after(np.array([LIMIT_NM]))
    beyond, u_beyond = after(np.array([100.0]))
    np.testing.assert_array_equal(at_limit, beyond)
    assert u[0] == u_beyond[0] == LIMIT_NM
    below, _ = after(np.array([-100.0]))
    np.testing.assert_array_equal(below, after(np.array([-LIMIT_NM]))[0])
    assert not np.array_equal(below, at_limit)
    inside, _ = after(np.array([1.0]))
    assert not np.array_equal(inside, at_limit)


@pytest.mark.parametrize("action,match", [([np.nan], "finite"), ([1.0, 2.0], "shape")])
def test_a_malformed_action_is_refused(action, match):
    env = suite.load("hold_force", params=GAINS_2KHZ)
    env.reset()
    with pytest.raises(ScenarioError, match=match):
        env.step(np.array(action))


# ---- seeding, divergence, reset -----------------------------------------------------------
def _noisy(random, seed=None):
    env = suite.load("hold_force", params=GAINS_2KHZ, time_limit=0.05, random=random, seed=seed,
                     effects={"force_noise": True})
    seen, _ = _episode(env, suite.controller_policy(env),
                       record=lambda env: env.physics.measured_force())
    return seen, env


def test_the_same_random_seed_gives_the_same_episode():
    a, env_a = _noisy(5)
    b, env_b = _noisy(5)
    c, env_c = _noisy(6)
    np.testing.assert_array_equal(a, b)
    assert env_a.physics.noise_seed() == env_b.physics.noise_seed() != env_c.physics.noise_seed()
    assert not np.array_equal(a, c)
    # A fixed seed is the same noise whatever `random` says (bws simulate --seed).
    np.testing.assert_array_equal(_noisy(5, seed=9)[0], _noisy(6, seed=9)[0])


def test_reset_after_a_diverged_episode_starts_clean():
    # Table 1 gains need ~220 kHz: at 2 kHz the paper's loop diverges within milliseconds.
    table1 = ParamSet()
    effects = {"torque_limit": False, "force_noise": True, "measurement_delay": True}

    def make():
        return suite.load("hold_force", params=table1, control_rate_hz=RATE_HZ, time_limit=1.0,
                          seed=2, effects=effects)

    env = make()
    policy = suite.controller_policy(env)
    first, last = _episode(env, policy, record=lambda env: env.physics.measurement())
    assert last.step_type == StepType.LAST and last.discount == 0.0  # diverged, not timed out
    assert env.physics.invalid_state() is not None  # MuJoCo complained on the way
    # It ends where the loop ends the same run: the period whose divergence test fails.
    run = simulate(
        RunSpec.of(table1, Scenario("constant", "full", 1.0), "model-based", plant="mujoco",
                   control_rate_hz=RATE_HZ, log_rate_hz=RATE_HZ,
                   plant_options={**effects, "seed": 2}),
        progress=False,
    )
    assert run.metrics["ended"] == "diverged"
    assert env.physics.period_index == run.metrics["control_steps"] - 1 < 100
    again, _ = _episode(env, policy, record=lambda env: env.physics.measurement())
    assert env.physics.period_index == run.metrics["control_steps"] - 1
    np.testing.assert_array_equal(again, first)
    fresh = make()
    np.testing.assert_array_equal(
        _episode(fresh, suite.controller_policy(fresh),
                 record=lambda e: e.physics.measurement())[0], first)
    # After the reset the state is clean: a stable set-up on the same environment object
    # would not inherit the flag (it is cleared at every reset).
    env.reset()
    assert env.physics.invalid_state() is None and env.physics.period_index == 0


# ---- reward ------------------------------------------------------------------------------
class _FakePhysics:
    def __init__(self, force_n, t=10.0, zp=0.0, z=0.0):
        self.f, self.t, self.zp, self.z = force_n, t, zp, z

    def time(self):
        return self.t

    def rope_force(self):
        return self.f

    def torso_motion(self):
        return np.array([self.zp, 0.0, 0.0])

    def torso_height(self):
        return self.z


def test_reward_is_the_tolerance_of_the_force_error():
    env = suite.load("hold_force", params=GAINS_2KHZ)
    task = env.task
    f = GAINS_2KHZ.reference.constant_force_n
    assert task.get_reward(_FakePhysics(f)) == 1.0
    assert task.get_reward(_FakePhysics(f * 1.0099)) == 1.0  # within 1 %
    assert task.get_reward(_FakePhysics(f * 0.99 - 1.0)) < 1.0
    assert task.get_reward(_FakePhysics(f * 1.11)) == pytest.approx(0.1, rel=1e-9)  # 1 % + 10 %
    assert task.get_reward(_FakePhysics(f * 0.89)) == pytest.approx(0.1, rel=1e-9)
    assert task.get_reward(_FakePhysics(f * 1.05)) > task.get_reward(_FakePhysics(f * 1.08))


def test_reward_penalises_slack_rope_and_the_fall():
    fall = suite.load("legs_give_way", params=GAINS_2KHZ).task
    slack = suite.load("sigmoid_profile", params=GAINS_2KHZ).task
    # The sigmoid starts at F0 = 20 N: a slack rope near it earns nothing.
    f0 = slack.reference_at(0.0)[0]
    assert slack.get_reward(_FakePhysics(f0 * 1.2, t=0.0)) > 0.0
    assert slack.get_reward(_FakePhysics(0.5, t=0.0)) == 0.0
    f = GAINS_2KHZ.reference.constant_force_n
    assert fall.get_reward(_FakePhysics(f, zp=0.01, z=0.005)) == 1.0  # 5 mm below: free
    assert fall.get_reward(_FakePhysics(f, zp=0.0, z=-0.08)) == pytest.approx(0.1, rel=1e-9)
    assert fall.get_reward(_FakePhysics(f, zp=0.0, z=0.05)) == 1.0  # above the path: no drop


def test_the_paper_controller_earns_reward_where_it_holds_the_force():
    env = suite.load("sigmoid_profile", params=GAINS_2KHZ, time_limit=8.0)
    ts, total, n = env.reset(), 0.0, 0
    policy = suite.controller_policy(env)
    while not ts.last():
        ts = env.step(policy(ts))
        if env.physics.time() > 6.5:  # supported at 300 N
            total, n = total + ts.reward, n + 1
    assert total / n > 0.99
    # Without torque the rope only passes the set force as the torso moves it.
    zero = suite.load("sigmoid_profile", params=GAINS_2KHZ, time_limit=8.0)
    ts, rewards = zero.reset(), []
    while not ts.last():
        ts = zero.step([0.0])
        rewards.append(ts.reward)
    assert np.mean(rewards) < 0.01


# ---- the policy adapter --------------------------------------------------------------------
def test_as_policy_steps_the_controller_on_the_observation_and_resets_on_first():
    env = suite.load("hold_force", params=GAINS_2KHZ, compensation="partial")
    ctl = make_controller("model-based", GAINS_2KHZ, 1 / RATE_HZ)
    policy = as_policy(ctl)
    ts = env.reset()
    u1 = policy(ts)
    ts2 = env.step(u1)
    policy(ts2)
    again = policy(env.reset())  # FIRST: the controller starts over
    np.testing.assert_array_equal(again, u1)
    ref = make_controller("model-based", GAINS_2KHZ, 1 / RATE_HZ)
    meas = np.zeros(7)
    meas[:4] = env.physics.measurement()
    meas[4] = ts.observation["torso_z_seen_m"][0]
    assert ref.step(0.0, meas, ts.observation["force_ref_N"].tolist() + [0.0, 0.0]) == u1[0]


def test_as_policy_refuses_what_it_cannot_use():
    with pytest.raises(ScenarioError, match="params and period_s"):
        as_policy("model-based")
    with pytest.raises(ScenarioError, match="unknown controller"):
        as_policy("nope", GAINS_2KHZ, 1 / RATE_HZ)
    policy = as_policy("model-based", GAINS_2KHZ, 1 / RATE_HZ)

    class _Step:
        def __init__(self):
            self.observation = {"motor_angle_rad": np.zeros(1)}

        def first(self):
            return True

    with pytest.raises(ScenarioError, match="lacks"):
        policy(_Step())


# ---- bad input ---------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,match", [
    ({"task": "walk"}, "unknown task"),
    ({"compensation": "some"}, "unknown compensation"),
    ({"control_rate_hz": 0.0}, "control rate"),
    ({"time_limit": -1.0}, "time limit"),
    ({"rope": "chain"}, "unknown rope"),
    ({"effects": {"wind": True}}, "unknown MuJoCo plant option"),
    ({"effects": {"seed": 3}}, "load"),
    ({"environment_kwargs": {"n_sub_steps": 3}}, "n_sub_steps"),
    ({"task": "legs_give_way", "effects": {"fall": False}}, "fall"),
    ({"rope": "two-sided", "effects": {"rope_slack": True}}, "contradicts"),
    ({"params": "no_such_gainset"}, "does not exist"),
])
def test_bad_arguments_are_refused_with_what_is_valid(kwargs, match):
    from bws_mj.errors import BwsError

    kwargs = {"task": "hold_force", **kwargs}
    with pytest.raises(BwsError, match=match):
        suite.load(kwargs.pop("task"), **kwargs)


def test_viewer_without_display_exits_2_and_points_to_render():
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = run_bws("viewer", "--task", "hold_force", "--controller", "model-based", env=env,
                timeout=120)
    assert r.returncode == 2, r.stderr
    assert "no display" in r.stderr and "bws render" in r.stderr
    assert "Traceback" not in r.stderr
    r = run_bws("viewer", "--task", "nope", env=env, timeout=120)
    assert r.returncode == 2 and "invalid choice" in r.stderr
