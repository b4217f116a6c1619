"""The named records of the compiled arrays (bws_mj.record): every field documented, every
field written from the quantity its name says, and the live state a snapshot can restore."""

from __future__ import annotations

import numpy as np
import pytest

from bws_mj.loop import period
from bws_mj.params import ADAPTATION_LAWS, ParamSet
from bws_mj.plants import lumped
from bws_mj.record import Record, field, flat, nested
from controllers import (
    kernel,
    kernel_cascade,
    kernel_force_integral,
    kernel_lqg,
    make_controller,
    registry,
)

RECORDS = [kernel.CONFIG, kernel.STATE, kernel_force_integral.CONFIG,
           kernel_force_integral.STATE, kernel_lqg.CONFIG, kernel_lqg.STATE,
           kernel_cascade.CONFIG, kernel_cascade.STATE, lumped.STATE, lumped.CONFIG,
           lumped.PLANT, period.FIGURES, period.SETTINGS, period.ACCUMULATOR]
KERNEL_CONTROLLERS = ("model-based", "adaptive", "force-integral", "adaptive-force-integral",
                      "lqg", "cascade")


@pytest.mark.parametrize("rec", RECORDS, ids=lambda r: r.title)
def test_every_field_has_a_unit_and_a_meaning_and_one_float_slot_each(rec):
    assert rec.dtype.names == rec.names
    for f in rec.fields:
        assert f.unit.strip() and len(f.meaning.split()) >= 2, f.name
    # float64 fields without padding: the flat view covers the record slot for slot
    assert rec.dtype.itemsize == 8 * rec.size
    slots = [s for name in rec.names for s in rec.slots(name)]
    assert slots == list(range(rec.size))
    a = rec.new()
    flat(a)[:] = np.arange(rec.size)
    for name in rec.names:  # a field's slots are where its values live
        sub = a[name][0]
        vals = flat(sub) if rec[name].record is not None else np.ravel(sub)
        assert list(vals) == list(rec.slots(name)), name


def test_a_record_refuses_a_repeated_name_and_names_the_valid_ones():
    with pytest.raises(ValueError, match="repeated"):
        Record("r", (field("a", "s", "one a"), field("a", "s", "two a")))
    inner = Record("i", (field("b", "N", "a force"),))
    outer = Record("o", (nested("in", inner, "the inner one"), field("c", "m", "a length", 3)))
    assert outer.size == 4 and list(outer.slots("c")) == [1, 2, 3]
    with pytest.raises(KeyError, match="valid: in, c"):
        outer["x"]


def test_the_paper_kernels_configuration_holds_what_its_names_say():
    p = ParamSet().replace({"adaptation": {"law": "sigma", "sigma_per_s": 0.3}})
    dt = 1e-4
    c = make_controller("adaptive", p, dt)
    cfg = c.cfg[0]
    g, ad, dev = p.gains, p.adaptation, p.device
    assert cfg["r"] == dev.r_m_per_rad and cfg["dt"] == dt
    assert (cfg["lambda_a"], cfg["lambda_p"], cfg["k_da"], cfg["k_dp"]) == (
        g.lambda_a, g.lambda_p, g.k_da, g.k_dp)
    np.testing.assert_array_equal(cfg["a"], dev.a_vector())
    np.testing.assert_array_equal(cfg["gamma"], ad.gamma())
    np.testing.assert_array_equal(cfg["prior"], c.initial_estimates())
    assert cfg["adaptive"] == 1.0 and cfg["law"] == ADAPTATION_LAWS.index("sigma")
    assert cfg["sigma"] == 0.3 and cfg["a4_min"] == ad.a4_min_ns_per_m
    np.testing.assert_array_equal(c.state["a_hat"][0], c.initial_estimates())
    fi = make_controller("force-integral", p, dt, lambda_i_per_s2=7.0, torque_limit_nm=3.0)
    assert fi.cfg["lambda_i"][0] == 7.0 and fi.cfg["u_max"][0] == 3.0
    for name in kernel.CONFIG.names:  # the paper's fields, as the paper kernel has them
        ref = make_controller("model-based", p, dt).cfg[name]
        np.testing.assert_array_equal(fi.cfg[name], ref, err_msg=name)


def test_the_lqg_and_cascade_configurations_hold_their_design():
    c = make_controller("lqg", ParamSet(), 1e-3)
    d, cfg = c.design, c.cfg[0]
    n = d.delay_periods
    assert cfg["delay_periods"] == n and cfg["dt"] == d.period_s and cfg["kq"] == d.Kq
    for name, want in (("phi", d.Phi), ("gam", d.Gam), ("pw", d.Pw), ("sd", d.Sd),
                       ("lw", d.Lw), ("lx", d.Lx), ("gv", d.Gv), ("kx", d.Kx[:4])):
        np.testing.assert_array_equal(cfg[name], want, err_msg=name)
    np.testing.assert_array_equal(cfg["kd"][:n], d.Kx[4:])
    assert not np.any(cfg["kd"][n:])
    cfg = kernel_cascade.make_cfg(dt=0.1, kv=0.2, kp=0.3, ki=0.4, k_f=5.0, r=0.25,
                                  filter_pole=0.6, notch=(1.0, 2.0, 3.0, 4.0, 5.0), umax=0.7,
                                  inertia=0.8, accel_pole=0.9)[0]
    assert (cfg["dt"], cfg["kv"], cfg["kp"], cfg["ki"]) == (0.1, 0.2, 0.3, 0.4)
    assert (cfg["inv_kf"], cfg["inv_2r"], cfg["two_r"]) == (0.2, 2.0, 0.5)
    assert list(cfg["notch_b"]) == [1.0, 2.0, 3.0] and list(cfg["notch_a"]) == [4.0, 5.0]
    assert (cfg["filter_pole"], cfg["u_max"], cfg["inertia"], cfg["accel_pole"]) == (
        0.6, 0.7, 0.8, 0.9)


def test_the_lumped_plants_record_holds_its_discretization_and_its_live_state():
    p = ParamSet()
    plant = lumped.LumpedPlant(p.device, 1e-4)
    cfg = plant.kernels().args[0]["cfg"]
    d = plant.disc
    assert cfg["k_l"] == p.device.rope_stiffness_n_per_m and cfg["r"] == p.device.r_m_per_rad
    for name, want in (("phi", d.Phi), ("gu", d.Gu), ("gz", d.Gz), ("gs", d.Gs)):
        np.testing.assert_array_equal(cfg[name], want, err_msg=name)
    plant.reset(np.array([0.01, 0.02, 0.0]))
    live = plant.state_arrays()["state"]
    np.testing.assert_array_equal(live["x"][0], plant.x)
    assert live["torso_z"][0] == 0.01
    live["x"][0, 1] = 0.123  # the state arrays are the live state, not copies
    assert plant.x[1] == 0.123 and plant.measure(np.zeros(3))[2] == pytest.approx(
        2 * 0.123 * p.device.rope_stiffness_n_per_m)


def _steps(ctrl, n, rng_seed):
    rng = np.random.default_rng(rng_seed)
    us = []
    for k in range(n):
        meas = np.array([1e-3, 0.01, 290.0, 5.0, 1e-3, 0.01, 0.1]) + 1e-3 * rng.normal(size=7)
        us.append(ctrl.step(k * ctrl.period_s, meas, np.array([300.0, 0.0, 0.0])))
    return np.array(us)


@pytest.mark.parametrize("name", KERNEL_CONTROLLERS)
def test_restoring_the_state_arrays_replays_the_controller_bit_for_bit(name):
    assert set(KERNEL_CONTROLLERS) <= set(registry.names())
    ctrl = make_controller(name, ParamSet(), 1e-3)
    _steps(ctrl, 20, 1)  # somewhere past the start
    live = ctrl.state_arrays()
    assert live and all(a is ctrl.state for a in live.values())
    saved = {k: a.copy() for k, a in live.items()}
    first = _steps(ctrl, 30, 2)
    for k, a in ctrl.state_arrays().items():
        a[...] = saved[k]
    again = _steps(ctrl, 30, 2)
    np.testing.assert_array_equal(first, again)
    fresh = make_controller(name, ParamSet(), 1e-3)  # the state is all it carries
    fresh.state_arrays()["state"][...] = saved["state"]
    np.testing.assert_array_equal(_steps(fresh, 30, 2), first)
