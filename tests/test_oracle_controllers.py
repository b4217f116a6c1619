"""The compiled control laws against a plain transcription of Eqs. (A1)-(A11), at inputs that
make every term visible.

At the paper's values r = 8e-4 m/rad hides the terms it multiplies (the a5 term of (A8) is
1e-10 of the torque there); here r, the a_i, the gains and the measurement are all O(1), so
flipping the sign of any one term, or reading any wrong slot, moves the outputs by O(1).
"""

from __future__ import annotations

import numpy as np
import pytest

from bws_mj.record import flat
from controllers import kernel, kernel_force_integral as kfi

LAWS = ("paper", "projection", "sigma", "e-mod", "dead-zone")


def _draw(rng, *, law=kernel.LAW_PAPER, adaptive=False, projection=False, a4_min=-10.0):
    a = rng.uniform(0.5, 2.0, 8)
    cfg = kernel.make_cfg(
        r=rng.uniform(0.5, 1.5), a=a, lambda_a=rng.uniform(0.5, 2), lambda_p=rng.uniform(0.5, 2),
        k_da=rng.uniform(0.5, 2), k_dp=rng.uniform(0.5, 2), dt=rng.uniform(0.05, 0.2),
        gamma=rng.uniform(0.5, 2.0, 8), adaptive=adaptive, projection=projection, a4_min=a4_min,
        law=law, box=(a - rng.uniform(0.0, 0.05, 8), a + rng.uniform(0.0, 0.05, 8)),
        prior=rng.uniform(0.5, 2.0, 8), sigma=rng.uniform(0.5, 2), nu=rng.uniform(0.5, 2),
        dead_zone=rng.uniform(0.5, 2),
    )
    state = kernel.STATE.new()
    state["theta_ad"][0] = rng.normal()
    state["theta_ad_dot_prev"][0] = rng.normal()
    state["initialised"][0] = 1.0
    state["a_hat"][0] = rng.uniform(0.5, 2.0, 8)
    return cfg, state, rng.normal(size=7), rng.normal(size=3)


def reference_step(cfg, state, meas, ref):
    """Returns (u, out, state after) of (A1)-(A11), written from the equations."""
    r, lam_a, lam_p = cfg["r"][0], cfg["lambda_a"][0], cfg["lambda_p"][0]
    kda, kdp, dt = cfg["k_da"][0], cfg["k_dp"][0], cfg["dt"][0]
    adaptive = cfg["adaptive"][0] != 0
    a = (state["a_hat"][0] if adaptive
         else cfg["a"][0]).copy()
    th_a, dth_a, th_p, dth_p, z, dz, ddz = meas
    e_p = ref[0] - th_p  # (A2)
    de_p = ref[1] - dth_p
    s_p = de_p + lam_p * e_p
    dv_p = ref[2] + lam_p * de_p  # (A4), v_p = theta_pd' + Lambda_p e_p
    # (A7)/(A9): the velocity set point of the active part.
    dth_ad = (a[1] / 2 * dv_p + a[4] / 2 * dth_p - a[5] * r * th_a + (a[6] / 2 + 2) * th_p
              + a[7] / 2 * ddz + a[3] / 2 * dz + a[5] / 2 * z + kdp * s_p) / (a[3] * r)
    first = state["initialised"][0] == 0
    prev = dth_ad if first else state["theta_ad_dot_prev"][0]
    ddth_ad = (dth_ad - prev) / dt
    th_ad = state["theta_ad"][0]
    e_a = th_ad - th_a  # (A1)
    de_a = dth_ad - dth_a
    s_a = de_a + lam_a * e_a
    dv_a = ddth_ad + lam_a * de_a  # (A3)
    u_pd = kda * s_a  # (A6)
    u_comp = (a[0] * dv_a + a[2] * dth_a + a[3] * r * (r * dth_a - dz / 2) - a[4] / 2 * r * dth_p
              + a[5] * r * (r * th_a - z / 2) - a[6] / 2 * r * th_p)  # (A8)/(A10)
    after = state.copy()
    if adaptive:
        w = r * s_a - s_p
        rho = np.array([dv_a * s_a, dv_p / 2 * s_p, dth_a * s_a, w * (r * dth_a - dz / 2),
                        -w * dth_p / 2, w * (r * th_a - z / 2), -w * th_p / 2, ddz / 2 * s_p])
        g = cfg["gamma"][0]
        a0 = cfg["prior"][0]
        law = int(cfg["law"][0])
        step = dt * g * rho
        if law == kernel.LAW_SIGMA:
            step = step - dt * cfg["sigma"][0] * (a - a0)
        elif law == kernel.LAW_EMOD:
            step = step - dt * cfg["nu"][0] * abs(s_p) * (a - a0)
        new = a + step
        if law == kernel.LAW_DEADZONE and abs(e_p) < cfg["dead_zone"][0]:
            new = a.copy()
        if law == kernel.LAW_PROJECTION:
            lo, hi = cfg["box_lo"][0], cfg["box_hi"][0]
            new = np.clip(new, lo, hi)
        if cfg["projection"][0] != 0 and new[3] < cfg["a4_min"][0]:
            new[3] = cfg["a4_min"][0]
        after["a_hat"][0] = new
    after["theta_ad"][0] = th_ad + dt * dth_ad
    after["theta_ad_dot_prev"][0] = dth_ad
    after["initialised"][0] = 1.0
    out = np.array([u_pd + u_comp, u_pd, u_comp, s_a, s_p, e_a, e_p, th_ad, dth_ad, ddth_ad])
    return u_pd + u_comp, out, after


def _kernel(cfg, state, meas, ref, step=kernel.control_step):
    out = np.zeros(kernel.OUT_SIZE)
    st = state.copy()
    u = step(cfg, st, 0.0, meas, ref, out)
    return u, out, st


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("adaptive", [False, True])
def test_control_step_is_A1_to_A10_term_by_term(seed, adaptive):
    rng = np.random.default_rng(seed)
    cfg, state, meas, ref = _draw(rng, adaptive=adaptive)
    u, out, st = _kernel(cfg, state, meas, ref)
    u_ref, out_ref, st_ref = reference_step(cfg, state, meas, ref)
    np.testing.assert_allclose(out, out_ref, rtol=1e-12, atol=1e-12)
    assert u == pytest.approx(u_ref, rel=1e-12)
    np.testing.assert_allclose(flat(st), flat(st_ref), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("i", range(7))
def test_each_measured_signal_moves_the_torque_as_the_equations_say(i):
    """One signal at a time (the others 0): the torque's change is that signal's terms alone."""
    rng = np.random.default_rng(10 + i)
    cfg, state, _, ref = _draw(rng)
    meas = np.zeros(7)
    meas[i] = 1.7
    u, out, _ = _kernel(cfg, state, meas, ref)
    u0, _, _ = _kernel(cfg, state, np.zeros(7), ref)
    u_ref, out_ref, _ = reference_step(cfg, state, meas, ref)
    u0_ref, _, _ = reference_step(cfg, state, np.zeros(7), ref)
    assert abs(u_ref - u0_ref) > 0.05  # the signal's terms are visible here
    assert u - u0 == pytest.approx(u_ref - u0_ref, rel=1e-10)
    np.testing.assert_allclose(out, out_ref, rtol=1e-12, atol=1e-12)


def test_the_a5_term_has_the_sign_of_A8():
    """theta_p' alone: (A7) gives theta_ad' = a5 theta_p' / (2 a4 r) + K_Dp s_p / (a4 r) and
    (A8) subtracts a5 r theta_p' / 2 from the compensation."""
    rng = np.random.default_rng(3)
    cfg, state, _, _ = _draw(rng)
    r, a4, a5 = cfg["r"][0], cfg["a"][0, 3], cfg["a"][0, 4]
    state["theta_ad"][0] = 0.0
    meas = np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    ref = np.array([0.0, 2.0, 0.0])  # e_p' = 0: s_p = 0, v_p' = 0
    _, out, _ = _kernel(cfg, state, meas, ref)
    assert out[8] == pytest.approx(a5 * 2.0 / (2 * a4 * r), rel=1e-12)
    a1, lam_a, dt = cfg["a"][0, 0], cfg["lambda_a"][0], cfg["dt"][0]
    dth_ad = out[8]
    dv_a = (dth_ad - state["theta_ad_dot_prev"][0]) / dt + lam_a * dth_ad
    assert out[2] == pytest.approx(a1 * dv_a - 0.5 * a5 * r * 2.0, rel=1e-12)


def test_first_step_takes_no_acceleration_and_starts_the_flag():
    rng = np.random.default_rng(5)
    cfg, state, meas, ref = _draw(rng)
    state["initialised"][0] = 0.0
    state["theta_ad_dot_prev"][0] = 123.0
    _, out, st = _kernel(cfg, state, meas, ref)
    assert out[9] == 0.0 and st["initialised"][0] == 1.0
    _, out_ref, st_ref = reference_step(cfg, state, meas, ref)
    np.testing.assert_allclose(out, out_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(flat(st), flat(st_ref), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("seed", range(3))
def test_every_adaptation_law_one_step(law, seed):
    rng = np.random.default_rng(100 + seed)
    code = LAWS.index(law)
    cfg, state, meas, ref = _draw(rng, law=code, adaptive=True)
    if law == "dead-zone" and seed == 0:
        ref[0] = meas[2] + 0.5 * cfg["dead_zone"][0]  # |e_p| inside the dead zone: no step
    if law == "dead-zone" and seed == 1:
        ref[0] = meas[2] + 1.5 * cfg["dead_zone"][0]  # outside: the paper's step
    _, _, st = _kernel(cfg, state, meas, ref)
    _, _, st_ref = reference_step(cfg, state, meas, ref)
    moved = st_ref["a_hat"][0] - state["a_hat"][0]
    if not (law == "dead-zone" and seed == 0):
        assert np.all(np.abs(moved) > 1e-6)  # every estimate moves: each rate is visible
    np.testing.assert_allclose(flat(st), flat(st_ref), rtol=1e-12, atol=1e-12)


def test_projection_law_clips_into_the_box_and_the_floor_holds_a4():
    rng = np.random.default_rng(7)
    cfg, state, meas, ref = _draw(rng, law=kernel.LAW_PROJECTION, adaptive=True)
    cfg["gamma"][0] = 50.0  # steps far beyond the box
    _, _, st = _kernel(cfg, state, meas, ref)
    ahat = st["a_hat"][0]
    lo, hi = cfg["box_lo"][0], cfg["box_hi"][0]
    assert np.all((ahat == lo) | (ahat == hi))
    for law in (kernel.LAW_PAPER, kernel.LAW_SIGMA):
        cfg, state, meas, ref = _draw(rng, law=law, adaptive=True, projection=True, a4_min=5.0)
        _, _, st = _kernel(cfg, state, meas, ref)
        assert st["a_hat"][0, 3] == 5.0  # a_hat_4 starts below 2 < 5: held at the floor
        cfg["projection"][0] = 0.0
        _, _, st = _kernel(cfg, state, meas, ref)
        assert st["a_hat"][0, 3] < 5.0
        # a_hat_4 above the floor (a_hat_5 below it): the floor leaves it as the law moves it
        cfg["projection"][0] = 1.0
        state["a_hat"][0, 3], state["a_hat"][0, 4] = 10.0, 0.1
        _, _, st = _kernel(cfg, state, meas, ref)
        _, _, st_ref = reference_step(cfg, state, meas, ref)
        assert 5.0 < st["a_hat"][0, 3] == pytest.approx(st_ref["a_hat"][0, 3], rel=1e-12)


def test_increments_are_dt_gamma_rho():
    rng = np.random.default_rng(11)
    g, v = rng.uniform(0.5, 2, 8), rng.normal(size=13)
    dt, r, s_a, s_p, dv_a, dv_p, th_a, dth_a, th_p, dth_p, z, dz, ddz = v
    w = r * s_a - s_p
    rho = np.array([dv_a * s_a, dv_p * s_p / 2, dth_a * s_a, w * (r * dth_a - dz / 2),
                    -w * dth_p / 2, w * (r * th_a - z / 2), -w * th_p / 2, ddz * s_p / 2])
    got = kernel.increments(g, dt, r, s_a, s_p, dv_a, dv_p, th_a, dth_a, th_p, dth_p, z, dz, ddz)
    np.testing.assert_allclose(got, dt * g * rho, rtol=1e-12)


def test_make_cfg_puts_every_field_in_its_slot():
    a, g = np.arange(1.0, 9.0), np.arange(11.0, 19.0)
    lo, hi, prior = a - 0.5, a + 0.5, a * 3
    cfg = kernel.make_cfg(r=0.1, a=a, lambda_a=0.2, lambda_p=0.3, k_da=0.4, k_dp=0.5, dt=0.6,
                          gamma=g, adaptive=True, projection=True, a4_min=0.7, law=3,
                          box=(lo, hi), prior=prior, sigma=0.8, nu=0.9, dead_zone=1.1)
    c = cfg[0]
    assert (c["r"], c["lambda_a"], c["lambda_p"], c["k_da"], c["k_dp"], c["dt"]) == (
        0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    assert (c["adaptive"], c["projection"], c["a4_min"], c["law"]) == (1.0, 1.0, 0.7, 3)
    assert (c["sigma"], c["nu"], c["dead_zone"]) == (0.8, 0.9, 1.1)
    for name, want in (("a", a), ("gamma", g), ("box_lo", lo), ("box_hi", hi), ("prior", prior)):
        np.testing.assert_array_equal(c[name], want)
    # every field is written: no slot of the record is left at its zero
    assert set(kernel.CONFIG.names) == set(cfg.dtype.names) and np.all(flat(cfg) != 0.0)
    plain = kernel.make_cfg(r=0.1, a=a, lambda_a=0.2, lambda_p=0.3, k_da=0.4, k_dp=0.5, dt=0.6,
                            gamma=g, adaptive=False, projection=False, a4_min=0.7)
    assert plain["adaptive"][0] == 0.0 and plain["projection"][0] == 0.0 and plain["law"][0] == 0
    np.testing.assert_array_equal(plain["prior"][0], a)  # the prior is a by default
    assert np.all(plain["box_lo"][0] == -np.inf)
    assert np.all(plain["box_hi"][0] == np.inf)


# -- the force-integral law -------------------------------------------------------------------

def _fi_cfg(rng, li, umax, adaptive=False):
    cfg, state, meas, ref = _draw(rng, adaptive=adaptive)
    big = kfi.CONFIG.new()
    for name in kernel.CONFIG.names:
        big[name] = cfg[name]
    big["lambda_i"][0] = li
    big["u_max"][0] = umax
    st = kfi.STATE.new()
    for name in kernel.STATE.names:
        st[name] = state[name]
    st["force_integral"][0] = rng.normal()
    return big, st, meas, ref


@pytest.mark.parametrize("adaptive", [False, True])
def test_force_integral_is_the_paper_law_on_the_shifted_reference(adaptive):
    rng = np.random.default_rng(21)
    cfg, st, meas, ref = _fi_cfg(rng, li=0.8, umax=0.0, adaptive=adaptive)
    c, s = cfg[0], st[0]
    li, lp, dt, integral = c["lambda_i"], c["lambda_p"], c["dt"], s["force_integral"]
    e_p = ref[0] - meas[2]
    shifted = np.array([ref[0] + li / lp * integral, ref[1], ref[2] + li * e_p])
    u, out, after = _kernel(cfg, st, meas, ref, step=kfi.control_step_fi)
    u_ref, out_ref, st_ref = reference_step(cfg, st, meas, shifted)  # the paper's fields
    out_ref[6] = e_p  # out[6] is the true force error
    assert u == pytest.approx(u_ref, rel=1e-12)
    np.testing.assert_allclose(out, out_ref, rtol=1e-12, atol=1e-12)
    for name in kernel.STATE.names:
        np.testing.assert_allclose(after[name], st_ref[name], rtol=1e-12, atol=1e-12)
    assert after["force_integral"][0] == pytest.approx(integral + dt * e_p, rel=1e-12)
    # s_p = e_p' + Lambda_p e_p + Lambda_i I, as the module says
    assert out[4] == pytest.approx(ref[1] - meas[3] + lp * e_p + li * integral, rel=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("adaptive", [False, True])
def test_force_integral_torque_bound_clips_and_holds_its_states(sign, adaptive):
    rng = np.random.default_rng(31)
    cfg, st, meas, ref = _fi_cfg(rng, li=0.8, umax=0.0, adaptive=adaptive)
    free, _, after_free = _kernel(cfg, st, meas, ref, step=kfi.control_step_fi)
    if np.sign(free) != sign:
        meas, ref = -meas, -ref
        st["force_integral"][0] = -st["force_integral"][0]
        free, _, after_free = _kernel(cfg, st, meas, ref, step=kfi.control_step_fi)
    assert np.sign(free) == sign
    # The torque is linear in the signals and the states it integrates: scaled to |u| = 0.8,
    # so that the clip's sign must come from u's sign, not from |u| > 1.
    c = 0.8 / abs(free)
    meas, ref = c * meas, c * ref
    for name in ("theta_ad", "theta_ad_dot_prev", "force_integral"):
        st[name] *= c
    free, _, after_free = _kernel(cfg, st, meas, ref, step=kfi.control_step_fi)
    assert free == pytest.approx(0.8 * sign, rel=1e-9)
    cfg["u_max"][0] = 0.5 * abs(free)  # bound active
    u, out, after = _kernel(cfg, st, meas, ref, step=kfi.control_step_fi)
    assert u == sign * 0.5 * abs(free) and out[0] == u
    assert after["theta_ad"][0] == st["theta_ad"][0]
    assert after["force_integral"][0] == st["force_integral"][0]
    np.testing.assert_array_equal(after["a_hat"][0],
                                  st["a_hat"][0])
    cfg["u_max"][0] = 2.0 * abs(free)  # bound inactive: the free step exactly
    u, _, after = _kernel(cfg, st, meas, ref, step=kfi.control_step_fi)
    assert u == free
    np.testing.assert_array_equal(flat(after), flat(after_free))
    if adaptive:  # the free step does adapt: the held estimates above are the bound's doing
        assert not np.array_equal(after_free["a_hat"][0],
                                  st["a_hat"][0])
