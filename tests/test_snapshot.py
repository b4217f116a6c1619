"""A run's whole state in one snapshot (bws_mj.loop.snapshot, bws_mj.loop.stepping): save at t,
run on, restore, run the same stretch again: bit-identical rows, for the lumped plant, the
MuJoCo tendon rope with every effect, the sectioned rope with every rope effect and rope
mass, and every controller (model-based, adaptive, force-integral, lqg, cascade, the
fall-arrest supervisor). The stepping loop's rows are simulate's rows (an independent
driver of the same run), however the run is cut."""

from __future__ import annotations

import numpy as np
import pytest

from bws_mj.loop import RunSpec, simulate
from bws_mj.loop.snapshot import from_vector, restore_state, save_state, state_vector
from bws_mj.loop.stepping import ClosedLoop
from bws_mj.params import ParamSet, load_params
from bws_mj.scenarios import Scenario
from controllers.fall_arrest import FallArrestController

#: The tendon rope with every effect (friction, rope damping, torque limit, force noise and
#: quantization, measurement delay, the compliant patient on legs).
TENDON_ALL = {"friction": True, "rope_damping": True, "torque_limit": True,
              "force_noise": True, "force_quantization": True, "measurement_delay": True,
              "compliant": True, "seed": 3}
#: The sectioned rope with every rope effect and its mass (and the sensor's delay, noise).
SECTIONED_ALL = {"rope": "sectioned", "rope_law": "fibre", "pulley_inertia": True,
                 "bearing_friction": True, "capstan_slip": True, "length_stiffness": True,
                 "rope_mass": True, "permanent_elongation": True, "rope_damping": True,
                 "force_noise": True, "measurement_delay": True, "seed": 5}


def _round_trip(loop: ClosedLoop, save_s: float, run_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Returns (rows before the snapshot, rows after it): asserts that the stretch after the
    snapshot, run again after restoring it, is the same bits."""
    head = loop.run(save_s)
    snap = loop.snapshot()
    first = loop.run(run_s)
    loop.restore(snap)
    again = loop.run(run_s)
    assert first.shape == again.shape and first.shape[0] > 0
    assert np.isfinite(first).all()
    for c, name in enumerate(loop.columns):
        assert np.array_equal(first[:, c], again[:, c]), name
    return head, first


def _simulated(params: ParamSet, sc: Scenario, controller, **kw) -> np.ndarray:
    return simulate(RunSpec.of(params, sc, controller, **kw), progress=False).data


@pytest.mark.parametrize("gainset,controller", [
    ("rate_2khz", "model-based"), ("adaptive_2khz", "adaptive"),
    ("rate_1khz", "force-integral"), ("adaptive_1khz", "adaptive-force-integral"),
    ("lqg_1khz", "lqg"), ("cascade_1khz", "cascade")])
def test_lumped_round_trip_is_bit_identical_and_is_simulate(gainset, controller):
    p = load_params(gainset)
    sc = Scenario("constant", "partial", 0.3)
    loop = ClosedLoop(p, sc, controller)  # at the set's design rate
    head, rest = _round_trip(loop, 0.1, 0.2)
    whole = _simulated(p, sc, controller)
    assert np.array_equal(np.vstack([head, rest]), whole)


def test_mujoco_tendon_rope_with_every_effect():
    p = load_params("rate_2khz_delay_robust")
    sc = Scenario("constant", "partial", 0.3)
    kw = {"plant": "mujoco", "plant_options": TENDON_ALL, "control_rate_hz": 2000.0}
    loop = ClosedLoop(p, sc, "force-integral", **kw)
    head, rest = _round_trip(loop, 0.1, 0.2)
    assert np.array_equal(np.vstack([head, rest]), _simulated(p, sc, "force-integral", **kw))


def test_mujoco_adaptive_restores_into_a_loop_built_the_same_way():
    p = load_params("adaptive_2khz")
    sc = Scenario("constant", "partial", 0.2)
    kw = {"plant": "mujoco", "plant_options": TENDON_ALL, "control_rate_hz": 2000.0}
    a = ClosedLoop(p, sc, "adaptive-force-integral", **kw)
    a.run(0.1)
    snap = a.snapshot()
    rows_a = a.run(0.1)
    b = ClosedLoop(p, sc, "adaptive-force-integral", **kw)  # a new model, data and controller
    b.restore(snap)
    assert np.array_equal(b.run(0.1), rows_a)


def test_sectioned_rope_with_every_rope_effect_and_mass():
    p = load_params("rate_2khz_rope")
    sc = Scenario("constant", "partial", 0.15)
    kw = {"plant": "mujoco", "plant_options": SECTIONED_ALL, "control_rate_hz": 2000.0}
    loop = ClosedLoop(p, sc, "model-based", **kw)
    _, rest = _round_trip(loop, 0.05, 0.1)
    # the rope's own state moved (slip, highest tension, nodes): the snapshot carried it
    assert np.ptp(rest[:, loop.columns.index("rope_unstretched_length_m")]) > 0.0


def test_fall_arrest_supervisor_memory_is_in_the_snapshot():
    p = load_params("rate_2khz_delay_robust").replace({
        "multibody": {"fall_at_s": 0.25},
        "safety": {"gait_window_s": 0.1, "learn_delay_s": 0.05}})
    sc = Scenario("constant", "partial", 0.6)
    ctrl = FallArrestController(p, 5e-4, "force-integral")
    loop = ClosedLoop(p, sc, ctrl, plant="mujoco", control_rate_hz=2000.0,
                      plant_options={"compliant": True, "fall": True, "torque_limit": True})
    loop.run(0.2)  # learnt a gait window, not tripped yet
    assert ctrl.tripped_at_s is None and ctrl._bins
    snap = loop.snapshot()
    first = loop.run(0.4)
    tripped = ctrl.tripped_at_s
    assert tripped is not None  # the fall tripped the lock in the stretch
    loop.restore(snap)
    assert ctrl.tripped_at_s is None
    assert np.array_equal(loop.run(0.4), first)
    assert ctrl.tripped_at_s == tripped


def test_state_vector_round_trip_and_refusals():
    p = ParamSet()
    loop = ClosedLoop(p, Scenario("constant", "partial", 0.1), "model-based", plant="mujoco",
                      control_rate_hz=2000.0, plant_options={"measurement_delay": True})
    loop.run(0.02)
    saved = save_state(loop.plant)
    vec = state_vector(saved)
    back = from_vector(saved, vec)
    assert np.array_equal(state_vector(back), vec)
    assert back.attributes["_k"] == loop.plant.period_index
    with pytest.raises(ValueError, match="shape"):
        from_vector(saved, vec[:-1])
    lumped = ClosedLoop(p, Scenario("constant", "partial", 0.1), "model-based",
                        control_rate_hz=2000.0)
    with pytest.raises(ValueError, match="state field"):
        restore_state(lumped.plant, saved)


def test_a_loop_from_a_run_description_is_the_run_simulate_makes():
    """ClosedLoop.from_spec builds the run simulate runs from the same description: the
    same rows, bit for bit (the MuJoCo plant with noise and a seed; the rows of 0.2 s)."""
    gs = load_params("rate_2khz")
    spec = RunSpec.of(gs, Scenario("constant", "partial", 0.2), "model-based", plant="mujoco",
                      plant_options={"force_noise": True, "seed": 7})
    loop = ClosedLoop.from_spec(spec)
    rows = loop.run(0.2)
    ref = simulate(spec, progress=False)
    assert loop.columns == ref.columns
    assert np.array_equal(rows, ref.data)
