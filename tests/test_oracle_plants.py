"""The plants' compiled steps against the equations they implement, on plain arrays.

The lumped plant on an O(1) device (r, masses and stiffnesses near 1, so that no term hides
behind r = 8e-4 m/rad), measured with the torso away from 0; the MuJoCo plant's kernels on
synthetic configuration and state records (records.CONFIG, records.STATE; no model needed),
each branch at inputs that decide it; the capstan slip over each pulley on its own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bws_mj.params.paper import DeviceParams
from bws_mj.plants import lumped
from bws_mj.plants.mujoco import kernels as K, records as R, rope_nodes as RN, rope_sections as RS

# -- the lumped plant -----------------------------------------------------------------------

DEV = DeviceParams(rotor_inertia_kgm2=1.3, trolley2_mass_kg=0.7, motor_damping_nms=0.4,
                   spring_damping_ns_per_m=0.9, spring_stiffness_n_per_m=1.7,
                   rope_stiffness_n_per_m=2.3, screw_pitch_m=2 * math.pi * 0.8)


def test_o1_device_is_what_the_tests_below_assume():
    assert DEV.r_m_per_rad == pytest.approx(0.8)


@pytest.mark.parametrize("seed", range(3))
def test_generalized_form_is_the_task_form_term_by_term(seed):
    """d/dt of the task coordinates of x (Eq. (15)) is Eq. (A5) at those coordinates, with the
    torso at z, z', z'' all nonzero: checks M, B, K, xi of (3)-(8), the state space and (A5)."""
    rng = np.random.default_rng(seed)
    x, u = rng.normal(size=4), rng.normal()
    z, dz, ddz = rng.normal(size=3)
    dx = lumped.rhs(0.0, x, u, z, DEV)
    kl = DEV.rope_stiffness_n_per_m
    want = np.array([dx[0], kl * (2 * dx[1] - dz), dx[2], kl * (2 * dx[3] - ddz)])
    got = lumped.rhs_task(0.0, lumped.to_task(x, z, dz, DEV), u, (z, dz, ddz), DEV)
    np.testing.assert_allclose(got[[0, 2]], want[[0, 2]], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[[1, 3]], want[[1, 3]], rtol=1e-12, atol=1e-12)


def test_to_task_is_eq_15():
    x = np.array([0.3, 0.2, -0.7, 0.4])
    kl = DEV.rope_stiffness_n_per_m
    np.testing.assert_allclose(lumped.to_task(x, 0.1, -0.5, DEV),
                               [0.3, kl * (0.4 - 0.1), -0.7, kl * (0.8 + 0.5)], rtol=1e-15)


def test_rhs_is_the_mass_damping_stiffness_form():
    """M q'' + B q' + K q + xi z = [u, 0], Eqs. (1)-(8), at a random state (z != 0)."""
    r, bs, ks, kl = 0.8, 0.9, 1.7, 2.3
    M = np.diag([1.3, 0.7])
    B = np.array([[0.4 + bs * r * r, -bs * r], [-bs * r, bs]])
    Kq = np.array([[ks * r * r, -ks * r], [-ks * r, ks + 4 * kl]])
    xi = np.array([0.0, -2 * kl])
    x, u, z = np.array([0.2, -0.3, 0.5, 0.1]), 0.6, 0.25
    dx = lumped.rhs(0.0, x, u, z, DEV)
    np.testing.assert_allclose(dx[:2], x[2:], rtol=1e-15)
    np.testing.assert_allclose(M @ dx[2:] + B @ x[2:] + Kq @ x[:2] + xi * z, [u, 0.0],
                               atol=1e-12)


def test_static_equilibrium_is_a_rest_point_with_the_torso_away_from_0():
    q = lumped.static_equilibrium(DEV, 0.7, z=0.3)
    np.testing.assert_allclose(lumped.rhs(0.0, np.r_[q, 0.0, 0.0], 0.7, 0.3, DEV), 0.0,
                               atol=1e-12)


def test_initial_state_starts_the_rope_at_zero_force_and_rate():
    zp0 = np.array([0.04, -0.3, 2.0])
    x = lumped.initial_state(zp0)
    xt = lumped.to_task(x, zp0[0], zp0[1], DEV)
    assert x[0] == 0.0 and x[2] == 0.0 and xt[1] == 0.0 and xt[3] == 0.0


def test_measurement_and_extras_with_the_torso_away_from_0():
    """The lumped sensor: F = k_l (2 x_w - z), F' = k_l (2 x_w' - z'), with z, z' != 0."""
    pl = lumped.LumpedPlant(DEV, 0.01)
    pl.x = np.array([0.3, 0.2, -0.7, 0.4])
    zp = np.array([0.1, -0.5, 3.0])
    kl, r = DEV.rope_stiffness_n_per_m, DEV.r_m_per_rad
    meas = pl.measure(zp)
    np.testing.assert_allclose(meas, [0.3, -0.7, kl * (0.4 - 0.1), kl * (0.8 + 0.5)], rtol=1e-15)
    np.testing.assert_allclose(pl.extras(), [0.1, r * 0.3, 0.2, kl * (0.4 - 0.1)], rtol=1e-15)


def test_compiled_advance_is_lumped_step_and_the_exact_discretization():
    T = 0.05
    pl = lumped.LumpedPlant(DEV, T)
    x = np.array([0.3, 0.2, -0.7, 0.4])
    pl.x = x
    d = pl.disc
    ref = x.copy()
    lumped.lumped_step(d.Phi, d.Gu, d.Gz, d.Gs, ref, 0.6, 0.1, 0.3)
    pl.advance(0.6, 0.1, 0.3)
    np.testing.assert_array_equal(pl.x, ref)
    # x' = A x + Bu u + Bz z with z linear from 0.1 to 0.3 over T, by one matrix exponential
    # of the state with a constant w1 = 1 and a ramp w2 = s (w2' = w1).
    import scipy.linalg

    A, Bu, Bz = lumped.state_space(DEV)
    aug = np.zeros((6, 6))
    aug[:4, :4] = A
    aug[:4, 4] = Bu * 0.6 + Bz * 0.1
    aug[:4, 5] = Bz * (0.2 / T)
    aug[5, 4] = 1.0
    exact = (scipy.linalg.expm(aug * T) @ np.r_[x, 1.0, 0.0])[:4]
    np.testing.assert_allclose(pl.x, exact, rtol=1e-10, atol=1e-12)


def test_kernels_are_refused_for_a_subclass_that_redefines_a_step():
    class Odd(lumped.LumpedPlant):
        def measure(self, zp):
            return super().measure(zp)

    assert lumped.LumpedPlant(DEV, 0.01).kernels() is not None
    assert Odd(DEV, 0.01).kernels() is None


# -- the MuJoCo plant's kernels on synthetic arrays ---------------------------------------

def _config(**fields):
    """Returns a configuration record with the fields given by path ("rope.lu": [...])."""
    pc = R.new(R.CONFIG)[0]
    pc["kl"], pc["l0"], pc["torque_limit"], pc["r"] = 2.0, 1.0, np.inf, 0.5
    pc["adr"]["rope"], pc["adr"]["q_motor"], pc["adr"]["v_motor"] = 1, 2, 3
    adr = pc["adr"]
    adr["q_x1"], adr["q_xw"], adr["q_torso"], adr["v_torso"], adr["mocap_z"] = 4, 5, 6, 6, 2
    pc["adr"]["act_servo"], pc["adr"]["act_damp"], pc["adr"]["act_leg"] = 0, -1, -1
    pc["fall_t"] = -1.0
    for path, v in fields.items():
        *outer, last = path.split("__")
        rec = pc
        for o in outer:
            rec = rec[o]
        rec[last] = v
    return pc


def _state():
    """Returns a zeroed state record (records.STATE)."""
    return R.new(R.STATE)[0]


def _copy(rec):
    """Returns a copy of a record (its own memory)."""
    return np.array([rec], dtype=rec.dtype)[0]


#: The plant's scratch (records.W_ROWS x W_COLS): not state, any values in between.
WORK = np.zeros((R.W_ROWS, R.W_COLS))


def _arrays():
    qpos = np.array([0.0, 0.0, 0.9, 0.0, 0.11, 0.22, 0.33, 0.0])
    qvel = np.array([0.0, 0.0, 0.0, -0.6, 0.0, 0.0, 0.44, 0.0])
    ten_length = np.array([0.0, 1.25, 0.0])
    ten_velocity = np.array([0.0, 0.3, 0.0])
    return qpos, qvel, ten_length, ten_velocity


@pytest.mark.parametrize("slack", [0.0, 1.0])
def test_rope_tension_taut_slack_and_never_pushing(slack):
    pc = _config(bl=0.5, slack=slack)
    assert K.rope_tension(pc, 1.25, 0.3) == pytest.approx((2.0 * 0.25 + 0.5 * 0.3, 2.0 * 0.3))
    f, df = K.rope_tension(pc, 0.75, 0.3)  # shorter than L0
    if slack:
        assert (f, df) == (0.0, 0.0)
    else:
        assert (f, df) == pytest.approx((-0.5 + 0.15, 0.6))  # a spring both ways
    f, df = K.rope_tension(pc, 1.25, -2.0)  # taut, but the damping would make it push
    assert f == (0.0 if slack else pytest.approx(0.5 - 1.0)) and df == pytest.approx(-4.0)


@pytest.mark.parametrize("gear", [0.0, 1.0])
def test_measurement_reads_the_motor_and_the_rope(gear):
    pc = _config(gear=gear, cz=-1.0)
    pst = _state()
    qpos, qvel, tl, tv = _arrays()
    out = np.zeros(4)
    zp = np.array([0.0, 0.2, 0.0])
    K.plant_measure(pc, pst, WORK, qpos, qvel, tl, tv, zp, 0, out)
    scale = 0.5 if gear else 1.0  # a gear screw's joint is trolley 1: theta = x / r
    rate = 0.3 + (-1.0) * 0.2  # L' + dL/dz z'
    np.testing.assert_allclose(out, [0.9 / scale, -0.6 / scale, 2.0 * 0.25, 2.0 * rate],
                               rtol=1e-15)


def test_measurement_noise_quantization_and_one_period_delay():
    qpos, qvel, tl, tv = _arrays()
    zp = np.zeros(3)
    pc = _config(noise_std=0.3, seed=7)
    out = np.zeros(4)
    K.plant_measure(pc, _state(), WORK, qpos, qvel, tl, tv, zp, 5, out)
    assert out[2] == pytest.approx(0.5 + 0.3 * K.gauss(7, 5), rel=1e-15)
    pc = _config(quantum=0.2)
    tl2 = tl.copy()
    for length, want in ((1.27, 0.6), (1.24, 0.4), (1.2, 0.4)):  # F = 0.54, 0.48, 0.4
        tl2[1] = length
        K.plant_measure(pc, _state(), WORK, qpos, qvel, tl2, tv, zp, 0, out)
        assert out[2] == pytest.approx(want, abs=1e-12)
    pc = _config(delay=1.0)
    pst = _state()
    K.plant_measure(pc, pst, WORK, qpos, qvel, tl, tv, zp, 0, out)
    first = out.copy()
    np.testing.assert_allclose(first, [0.9, -0.6, 0.5, 0.6])  # nothing held yet: the current one
    tl2[1], q2 = 1.5, qpos.copy()
    q2[2] = 1.4
    K.plant_measure(pc, pst, WORK, q2, qvel, tl2, tv, zp, 1, out)
    np.testing.assert_array_equal(out, first)  # the previous period's
    K.plant_measure(pc, pst, WORK, q2, qvel, tl2, tv, zp, 2, out)
    np.testing.assert_allclose(out, [1.4, -0.6, 1.0, 0.6])


def test_forces_clip_the_torque_both_ways():
    qpos, qvel, tl, tv = _arrays()
    pc = _config(torque_limit=0.8)
    ctrl = np.zeros(4)
    for u, want in ((0.5, 0.5), (2.0, 0.8), (-2.0, -0.8), (-0.3, -0.3)):
        K.plant_forces(pc, _state(), WORK, qpos, qvel, tl, tv, ctrl, u, 0.0, 0.0, 0.0, 0.0)
        assert ctrl[0] == want


@pytest.mark.parametrize("slack", [0.0, 1.0])
def test_forces_rope_damping_only_while_taut_and_never_pushing(slack):
    qpos, qvel, tl, tv = _arrays()
    pc = _config(bl=0.5, slack=slack, adr__act_damp=1, cz=-1.0)
    ctrl = np.zeros(4)
    K.plant_forces(pc, _state(), WORK, qpos, qvel, tl, tv, ctrl, 0.0, 0.0, 0.2, 0.0, 0.0)
    assert ctrl[1] == pytest.approx(-0.5 * (0.3 - 0.2))  # taut: -b_l L'
    tv2 = tv.copy()
    tv2[1] = -3.0  # b_l L' = -1.5 would outpull the elastic 0.5 N
    K.plant_forces(pc, _state(), WORK, qpos, qvel, tl, tv2, ctrl, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert ctrl[1] == pytest.approx(0.5 if slack else 1.5)
    tl2 = tl.copy()
    tl2[1] = 0.9  # shorter than L0
    K.plant_forces(pc, _state(), WORK, qpos, qvel, tl2, tv, ctrl, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert ctrl[1] == (0.0 if slack else pytest.approx(-0.5 * 0.3))


def test_forces_leg_force_and_the_fall():
    qpos, qvel, tl, tv = _arrays()
    pc = _config(adr__act_leg=2, torso_mass=3.0, g=9.0, f_nom=5.0, k_leg=7.0, b_leg=0.5,
               fall_t=1.0, fall_dur=0.5, fall_frac=0.2)
    ctrl = np.zeros(4)
    zc, zd, zdd = 0.5, -0.1, 2.0
    leg = 3.0 * (9.0 + zdd) - 5.0 + 7.0 * (zc - 0.33) + 0.5 * (zd - 0.44)
    for t, factor in ((0.5, 1.0), (1.0, 1.0), (1.25, 1.0 - 0.5 * 0.8), (3.0, 0.2)):
        K.plant_forces(pc, _state(), WORK, qpos, qvel, tl, tv, ctrl, 0.0, zc, zd, zdd, t)
        assert ctrl[2] == pytest.approx(leg * factor, rel=1e-12), t
    pc["fall_t"] = -1.0  # no fall
    K.plant_forces(pc, _state(), WORK, qpos, qvel, tl, tv, ctrl, 0.0, zc, zd, zdd, 3.0)
    assert ctrl[2] == pytest.approx(leg, rel=1e-12)


@pytest.mark.parametrize("compliant", [0.0, 1.0])
def test_extras_read_the_torso_trolleys_and_rope(compliant):
    qpos, qvel, tl, tv = _arrays()
    pc = _config(compliant=compliant, z_nom=0.125)
    mocap = np.array([0.0, 0.0, 0.625])
    extra = np.zeros(4)
    K.plant_extras(pc, _state(), qpos, qvel, mocap, tl, tv, np.zeros(3), extra)
    np.testing.assert_allclose(extra, [0.33 if compliant else 0.5, 0.11, 0.22, 0.5])


# -- the capstan slip over each pulley ------------------------------------------------------

EA = 1000.0


def _rope(stretch, cap_m, cap_f):
    """A sectioned rope of 1 m sections, no rope mass, pulleys on hinges at angle 0, each
    section stretched as given (T_i = EA stretch_i); returns (config, state, the arrays)."""
    pc = _config(rope__on=1.0, rope__pulleys=1.0, rope__nseg=1, rope__ea=EA, rope__lu=1.0,
               rope__radius=0.05, adr__span=[0, 1, 2], adr__q_pulley=[0, 1],
               adr__v_pulley=[0, 1], rope__capstan=[cap_m, cap_f], slack=1.0)
    tl = 1.0 + np.asarray(stretch, float)
    return pc, _state(), np.zeros(8), np.zeros(8), tl, np.zeros(3)


def _tensions(pc, pst, qpos, qvel, tl, tv):
    tens, rates = np.zeros(3), np.zeros(3)
    RS.section_tensions(pc, pst, qpos, qvel, tl, tv, 0.0, tens, rates)
    return tens


def test_sections_carry_their_own_tension_on_turning_pulleys():
    pc, pst, qpos, qvel, tl, tv = _rope([0.01, 0.05, 0.03], 0.0, 0.0)
    np.testing.assert_allclose(_tensions(pc, pst, qpos, qvel, tl, tv), [10.0, 50.0, 30.0])
    qpos[0], qpos[1] = 0.1, 0.2  # each pulley passes r theta from one side to the next
    np.testing.assert_allclose(_tensions(pc, pst, qpos, qvel, tl, tv),
                               EA * np.array([0.01 + 0.005, 0.05 - 0.005 + 0.01, 0.03 - 0.01]))


@pytest.mark.parametrize("j", [0, 1])
@pytest.mark.parametrize("towards", ["harness", "drum"])
def test_each_pulley_slips_until_the_capstan_limit(j, towards):
    """Pulley j alone may slip (j = 0 the moving one, between sections 0 and 1; j = 1 the
    fixed one, between 1 and 2): the ratio of its sides' tensions ends at E = exp(mu theta),
    the other pulley's slip stays 0, and the rope slipped is what that takes."""
    E = 2.0
    lo, hi = 0.01, 0.05
    stretch = [lo, lo, lo]
    a, b = j, j + 1
    if towards == "harness":
        stretch[b] = hi
    else:
        stretch[a] = hi
    pc, pst, qpos, qvel, tl, tv = _rope(stretch, E if j == 0 else 0.0, E if j == 1 else 0.0)
    RS.capstan_slip(pc, pst, WORK, qpos, qvel, tl, tv, 0.0)
    tens = _tensions(pc, pst, qpos, qvel, tl, tv)
    ta, tb = tens[a], tens[b]
    if towards == "harness":
        assert tb == pytest.approx(E * ta, rel=1e-12)
        d = (EA * hi - E * EA * lo) / (EA + E * EA)  # T_b - k d = E (T_a + k d)
    else:
        assert ta == pytest.approx(E * tb, rel=1e-12)
        d = -(EA * hi - E * EA * lo) / (EA + E * EA)
    assert pst["slip"][j] == pytest.approx(d, rel=1e-12)
    assert pst["slip"][1 - j] == 0.0


@pytest.mark.parametrize("j", [0, 1])
def test_a_pulley_within_its_limit_does_not_slip(j):
    pc, pst, qpos, qvel, tl, tv = _rope([0.01, 0.015, 0.02], 2.0 if j == 0 else 0.0,
                                        2.0 if j == 1 else 0.0)
    RS.capstan_slip(pc, pst, WORK, qpos, qvel, tl, tv, 0.0)
    assert pst["slip"][0] == 0.0 and pst["slip"][1] == 0.0


@pytest.mark.parametrize("j", [0, 1])
def test_a_slack_side_grips_nothing(j):
    """Side a slack (stretch -0.02): the slip first takes up its slack, then T_b = E T_a;
    with b barely taut, b just goes slack."""
    E = 2.0
    a, b = j, j + 1
    stretch = [0.01, 0.01, 0.01]
    stretch[a], stretch[b] = -0.02, 0.05
    pc, pst, qpos, qvel, tl, tv = _rope(stretch, E if j == 0 else 0.0, E if j == 1 else 0.0)
    RS.capstan_slip(pc, pst, WORK, qpos, qvel, tl, tv, 0.0)
    d0 = 0.02
    d = d0 + (EA * 0.05 - EA * d0) / (EA + E * EA)
    assert pst["slip"][j] == pytest.approx(d, rel=1e-12)
    tens = _tensions(pc, pst, qpos, qvel, tl, tv)
    assert tens[b] == pytest.approx(E * tens[a], rel=1e-12)
    stretch[b] = 0.01  # b's 10 N taken up before a's slack is
    pc, pst, qpos, qvel, tl, tv = _rope(stretch, E if j == 0 else 0.0, E if j == 1 else 0.0)
    RS.capstan_slip(pc, pst, WORK, qpos, qvel, tl, tv, 0.0)
    assert pst["slip"][j] == pytest.approx(0.01, rel=1e-12)
    assert _tensions(pc, pst, qpos, qvel, tl, tv)[b] == pytest.approx(0.0, abs=1e-9)


def test_both_pulleys_at_once_end_within_their_limits():
    """One call makes a few sweeps over both pulleys (they share section 1); a physics step
    calls it once, so the steps of a held rope carry it to both limits."""
    pc, pst, qpos, qvel, tl, tv = _rope([0.01, 0.03, 0.09], 1.5, 1.5)
    RS.capstan_slip(pc, pst, WORK, qpos, qvel, tl, tv, 0.0)
    t0, t1, t2 = _tensions(pc, pst, qpos, qvel, tl, tv)
    assert pst["slip"][0] > 0.0 and pst["slip"][1] > 0.0
    assert t1 / t0 < 3.0 and t2 / t1 < 3.0  # from 3 and 3
    for _ in range(30):
        RS.capstan_slip(pc, pst, WORK, qpos, qvel, tl, tv, 0.0)
    t0, t1, t2 = _tensions(pc, pst, qpos, qvel, tl, tv)
    assert t1 == pytest.approx(1.5 * t0, rel=1e-9) and t2 == pytest.approx(1.5 * t1, rel=1e-9)
    # slip moves rope between sections, never makes or takes any
    assert RS._unstretched_total(pc, pst, qpos) == pytest.approx(3.0, rel=1e-15)


def test_unstretched_total_counts_permanent_elongation_per_section():
    pc, pst, qpos, *_ = _rope([0.01, 0.01, 0.01], 0.0, 0.0)
    pc["rope"]["lu"][0], pc["rope"]["lu"][1], pc["rope"]["lu"][2] = 1.0, 2.0, 4.0
    pc["rope"]["perm"] = 0.01
    pst["t_hist"][0], pst["t_hist"][1], pst["t_hist"][2] = 1.0, 2.0, 3.0
    pst["slip"][0], pst["slip"][1] = 0.1, 0.2
    qpos[0], qpos[1] = 1.0, 2.0  # feeds r theta = 0.05, 0.1
    sm, sf = 0.05 + 0.1, 0.1 + 0.2
    want = (1.0 - sm) * 1.01 + (2.0 + sm - sf) * 1.02 + (4.0 + sf) * 1.03
    assert RS._unstretched_total(pc, pst, qpos) == pytest.approx(want, rel=1e-14)


def test_sectioned_forces_pull_each_run_and_turn_each_pulley():
    """plant_forces with the sectioned rope: each run's tendon motor pulls with its section's
    tension (a positive motor force lengthens), each pulley's hinge motor turns with
    r (T_harness side - T_drum side)."""
    pc, pst, qpos, qvel, tl, tv = _rope([0.01, 0.05, 0.03], 0.0, 0.0)
    pc["adr"]["act_section"][0], pc["adr"]["act_section"][1], pc["adr"]["act_section"][2] = 1, 2, 3
    pc["adr"]["act_pulley"][0], pc["adr"]["act_pulley"][1] = 4, 5
    ctrl = np.zeros(6)
    K.plant_forces(pc, pst, WORK, qpos, qvel, tl, tv, ctrl, 0.25, 0.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(ctrl, [0.25, -10.0, -50.0, -30.0, 0.05 * (50.0 - 10.0),
                                      0.05 * (30.0 - 50.0)], rtol=1e-12)


def test_sectioned_forces_advance_each_mean_and_highest_tension():
    """The fibre law's mean tension per section: T_mean += (h / tau) (T - T_mean), and the
    highest mean tension seen, per section."""
    pc, pst, qpos, qvel, tl, tv = _rope([0.01, 0.05, 0.03], 0.0, 0.0)
    pc["rope"]["fibre"], pc["rope"]["fa"], pc["rope"]["fb"] = 1.0, EA, 0.0  # EA = A + B T_mean = EA
    pc["rope"]["h"], pc["rope"]["tau_mean"] = 0.01, 0.04
    pst["t_mean"] = [20.0, 20.0, 20.0]
    pst["t_hist"] = [15.0, 40.0, 25.0]
    K.plant_forces(pc, pst, WORK, qpos, qvel, tl, tv, np.zeros(6), 0.0, 0.0, 0.0, 0.0, 0.0)
    want = 20.0 + 0.25 * (np.array([10.0, 50.0, 30.0]) - 20.0)
    np.testing.assert_allclose(pst["t_mean"], want, rtol=1e-12)
    np.testing.assert_allclose(pst["t_hist"], np.maximum(want, [15, 40, 25]))
    # Permanent elongation alone needs the means too; neither law on: they stay.
    for fibre, perm, moves in ((0.0, 1e-6, True), (0.0, 0.0, False)):
        pc["rope"]["fibre"], pc["rope"]["perm"] = fibre, perm
        pst["t_mean"] = 20.0
        K.plant_forces(pc, pst, WORK, qpos, qvel, tl, tv, np.zeros(6), 0.0, 0.0, 0.0, 0.0, 0.0)
        assert np.any(pst["t_mean"] != 20.0) == moves


def test_sectioned_measurement_and_state_are_the_harness_sections():
    pc, pst, qpos, qvel, tl, tv = _rope([0.01, 0.05, 0.03], 0.0, 0.0)
    tv[:] = [0.1, -0.2, 0.3]
    qpos[0], qpos[1], qvel[0], qvel[1] = 0.1, 0.2, 2.0, -3.0
    out = np.zeros(4)
    K.plant_measure(pc, pst, WORK, qpos, qvel, tl, tv, np.zeros(3), 0, out)
    t2 = EA * (0.03 - 0.05 * 0.2)  # the fixed pulley's feed r theta enters section 2
    assert out[2] == pytest.approx(t2, rel=1e-12)
    assert out[3] == pytest.approx(EA * (0.3 - 0.05 * -3.0), rel=1e-12)  # and its rate
    extra = np.zeros(4 + K.N_ROPE_STATE)
    K.plant_extras(pc, pst, qpos, qvel, np.zeros(3), tl, tv, np.zeros(3), extra)
    tens = _tensions(pc, pst, qpos, qvel, tl, tv)
    np.testing.assert_allclose(extra[3:7], [t2, *tens], rtol=1e-12)
    np.testing.assert_allclose(extra[7:11], [0.1, 2.0, 0.2, -3.0])
    assert extra[11] == pytest.approx(RS._unstretched_total(pc, pst, qpos), rel=1e-15)


def test_sectioned_forces_with_massless_pulleys_and_one_capstan():
    """Massless pulleys (no hinges): one tension along the rope, EA / sum(L_i) times the
    summed stretch, on every run and no pulley motor; with one pulley's capstan alone on,
    the step slips that pulley before it applies the tensions."""
    pc, pst, qpos, qvel, tl, tv = _rope([0.01, 0.05, 0.03], 0.0, 0.0)
    pc["rope"]["pulleys"] = 0.0
    pc["adr"]["act_section"][0], pc["adr"]["act_section"][1], pc["adr"]["act_section"][2] = 1, 2, 3
    pc["adr"]["act_pulley"][0], pc["adr"]["act_pulley"][1] = 4, 5
    ctrl = np.zeros(6)
    K.plant_forces(pc, pst, WORK, qpos, qvel, tl, tv, ctrl, 0.0, 0.0, 0.0, 0.0, 0.0)
    t = EA / 3.0 * 0.09
    np.testing.assert_allclose(ctrl, [0.0, -t, -t, -t, 0.0, 0.0], rtol=1e-12)
    for j in (0, 1):
        stretch = [0.01, 0.01, 0.01]
        stretch[j + 1] = 0.05  # the harness side of pulley j pulls 5 times its drum side
        pc, pst, qpos, qvel, tl, tv = _rope(stretch, 2.0 if j == 0 else 0.0,
                                            2.0 if j == 1 else 0.0)
        K.plant_forces(pc, pst, WORK, qpos, qvel, tl, tv, ctrl, 0.0, 0.0, 0.0, 0.0, 0.0)
        assert pst["slip"][j] > 0.0 and pst["slip"][1 - j] == 0.0


@pytest.mark.parametrize("pulleys", [0.0, 1.0])
def test_rope_force_with_rope_mass_is_the_harness_segment(pulleys):
    """Two segments a section, the nodes at the middle of each run: the harness segment
    carries the section's tension; F' is the harness section's stiffness times its ends'
    rate (turning pulleys) or the whole rope's, EA / sum(L_i), times all runs' rates."""
    s = np.array([0.01, 0.02, 0.04])
    pc, pst, qpos, qvel, tl, tv = _rope(s, 0.0, 0.0)
    pc["rope"]["nseg"], pc["rope"]["pulleys"], pc["cz"] = 2.0, pulleys, -1.0
    for i in range(3):
        pst["rope"]["node_x"][i, 0] = tl[i] / 2  # node 0 of section i
    tv[:] = [0.1, -0.2, 0.3]
    qvel[1] = -3.0
    zd = 0.05
    f, df = K.rope_force(pc, pst, qpos, qvel, tl, tv, zd)
    assert f == pytest.approx(EA * s[2], rel=1e-9)
    segt, segr, segk, sege = (np.zeros(6) for _ in range(4))
    RS._all_segments(pc, pst, qpos, qvel, tl, tv, zd, 1.0, segt, segr, segk, sege)
    np.testing.assert_allclose(sege, np.repeat(s / 2, 2), rtol=1e-9)  # each half its share
    np.testing.assert_allclose(segk, 2 * EA, rtol=1e-12)  # EA over half a section
    if pulleys:
        assert df == pytest.approx(EA * (0.3 - zd - 0.05 * -3.0), rel=1e-12)
    else:
        assert df == pytest.approx(EA / 3.0 * (0.1 - 0.2 + 0.3 - zd), rel=1e-12)
    tl[2] = 1.0 - 0.01  # the harness run slack: no force, no rate
    pst["rope"]["node_x"][2, 0] = tl[2] / 2
    f, df = K.rope_force(pc, pst, qpos, qvel, tl, tv, zd)
    assert f == 0.0 and df == 0.0


def test_section_rates_count_the_pulleys_feed_rates():
    """Each section's elastic rate: EA / L times its run's rate, plus the rope the pulley at
    its harness end passes on, less what the one at its drum end passes in."""
    pc, pst, qpos, qvel, tl, tv = _rope([0.01, 0.05, 0.03], 0.0, 0.0)
    tv[:] = [0.1, -0.2, 0.3]
    qvel[0], qvel[1] = 2.0, -3.0
    vm, vf = 0.05 * 2.0, 0.05 * -3.0
    tens, rates = np.zeros(3), np.zeros(3)
    RS.section_tensions(pc, pst, qpos, qvel, tl, tv, 0.0, tens, rates)
    np.testing.assert_allclose(rates, EA * np.array([0.1 + vm, -0.2 - vm + vf, 0.3 - vf]),
                               rtol=1e-12)


def test_permanent_elongation_lengthens_each_section_by_its_highest_mean_tension():
    """L_i (1 + eps_p T_hist,i): the section's stretch less its permanent elongation (the
    stiffness stays EA / L_i while the length-dependent stiffness is off)."""
    pc, pst, qpos, qvel, tl, tv = _rope([0.03, 0.05, 0.04], 0.0, 0.0)
    pc["rope"]["perm"] = 1e-4
    pst["t_hist"] = [10.0, 20.0, 30.0]
    want = EA * (np.array([0.03, 0.05, 0.04]) - 1e-4 * np.array([10.0, 20.0, 30.0]))
    np.testing.assert_allclose(_tensions(pc, pst, qpos, qvel, tl, tv), want, rtol=1e-12)


def test_rope_mass_with_massless_pulleys_joins_the_segments_at_each_pulley():
    """Two segments a section, pulleys without hinges: the two segments beside a pulley carry
    one tension, their series stiffness times their summed stretch (and rate)."""
    s = np.array([0.01, 0.02, 0.04])
    pc, pst, qpos, qvel, tl, tv = _rope(s, 0.0, 0.0)
    pc["rope"]["nseg"], pc["rope"]["pulleys"] = 2.0, 0.0
    for i in range(3):
        pst["rope"]["node_x"][i, 0] = tl[i] / 2
    pst["rope"]["end_rates"] = [0.1, -0.2, 0.3]  # the ends' rates with rope mass
    pst["rope"]["node_v"][1, 0], pst["rope"]["node_v"][2, 0] = 0.05, 0.07  # the nodes' speeds
    segt, segr, segk, sege = (np.zeros(6) for _ in range(4))
    RS._all_segments(pc, pst, qpos, qvel, tl, tv, 0.0, 1.0, segt, segr, segk, sege)
    k = 2 * EA  # half a section; two in series: EA
    t01, t12 = EA * (s[0] + s[1]) / 2, EA * (s[1] + s[2]) / 2
    np.testing.assert_allclose(segt, [k * s[0] / 2, t01, t01, t12, t12, k * s[2] / 2],
                               rtol=1e-9)
    # Pulley 0: section 0's moving end (0.1) and section 1's from its moving end to its node
    # (-(0.05 + 0.2)); pulley 1: section 1's node to its fixed end (0.05), section 2's fixed
    # end to its node (0.07).
    assert segr[1] == segr[2] == pytest.approx(EA * (0.1 - 0.25), rel=1e-9)
    assert segr[3] == segr[4] == pytest.approx(EA * (0.05 + 0.07), rel=1e-9)


def test_a_frictionless_pulley_slips_to_equal_tensions():
    """mu = 0: E = exp(0) = 1, the rope slips until both sides carry one tension."""
    for j in (0, 1):
        stretch = [0.01, 0.01, 0.01]
        stretch[j + 1] = 0.03
        pc, pst, qpos, qvel, tl, tv = _rope(stretch, 1.0 if j == 0 else 0.0,
                                            1.0 if j == 1 else 0.0)
        RS.capstan_slip(pc, pst, WORK, qpos, qvel, tl, tv, 0.0)
        tens = _tensions(pc, pst, qpos, qvel, tl, tv)
        assert tens[j] == pytest.approx(tens[j + 1], rel=1e-12) == 20.0
        assert pst["slip"][j] == pytest.approx(0.01, rel=1e-12)


def test_a_slack_side_takes_up_its_slack_then_grips():
    """b's tension just over what a's slack takes up (0.5 N over k_b d0): a first takes up
    its slack, then T_b = E T_a."""
    E = 2.0
    pc, pst, qpos, qvel, tl, tv = _rope([-0.02, 0.0205, 0.01], E, 0.0)
    RS.capstan_slip(pc, pst, WORK, qpos, qvel, tl, tv, 0.0)
    assert pst["slip"][0] == pytest.approx(0.02 + 0.5 / (EA + E * EA), rel=1e-12)


def test_a_measurement_with_rope_mass_first_moves_the_nodes_on():
    """With rope mass the nodes lag the bodies' step until the next measurement or forces:
    the measured force is the harness segment's after the nodes caught up (the same as
    catching them up by hand, then reading the force), not before."""
    s = np.array([0.01, 0.02, 0.04])
    pc, pst, qpos, qvel, tl, tv = _rope(s, 0.0, 0.0)
    pc["rope"]["nseg"], pc["rope"]["pulleys"] = 2.0, 0.0  # massless pulleys
    pc["rope"]["h"], pc["rope"]["rsub"], pc["rope"]["rho_a"] = 1e-3, 1.0, 0.05
    for i in range(3):
        pst["rope"]["node_x"][i, 0] = (tl[i] - 0.004) / 2
        pst["rope"]["ends"][i] = tl[i] - 0.004  # where the ends were: 4 mm shorter
    pst["rope"]["due"] = 1.0
    by_hand = _copy(pst)
    RN.rope_nodes_catch_up(pc, by_hand, WORK, qpos, qvel, tl, tv, 0.0)
    moved = by_hand["rope"]["node_x"] != pst["rope"]["node_x"]
    assert moved.any()
    want = K.rope_force(pc, by_hand, qpos, qvel, tl, tv, 0.0)
    stale = K.rope_force(pc, _copy(pst), qpos, qvel, tl, tv, 0.0)
    out = np.zeros(4)
    K.plant_measure(pc, pst, WORK, qpos, qvel, tl, tv, np.zeros(3), 0, out)
    assert (out[2], out[3]) == want and out[2] != stale[0]
