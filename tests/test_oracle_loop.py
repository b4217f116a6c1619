"""The loop's bookkeeping (bws_mj.loop.period): the metrics' accumulator, the log rows and
the divergence test, one period at a time on plain arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bws_mj.loop import period as P
from bws_mj.record import flat


def _sig(force=300.0, seen=300.0, angle=0.0, ref=310.0):
    sig = P.new_signals()
    at = P.SIGNAL_AT
    sig[at.force_N], sig[at.force_measured_N], sig[at.motor_angle_rad] = force, seen, angle
    sig[at.force_ref_N] = ref
    return sig


def _keep(k, t, sig, u=0.0, acc=None, log=None, log_every=1, win=(0.0, 1.0), est=None):
    out = np.zeros(P.N_OUT)
    out[0] = u
    acc = P.new_accumulator() if acc is None else acc
    log = np.zeros((4, P.N_COLS)) if log is None else log
    est = np.zeros(P.N_EST) if est is None else est
    return P.bookkeep(k, t, sig, out, est, log, log_every, acc, win[0], win[1]), acc, log


def test_new_accumulator_starts_the_minimum_at_infinity():
    acc = P.new_accumulator()
    assert acc.shape == (1,) and acc.dtype == P.ACCUMULATOR.dtype
    run, cfg = acc[0]["run"], acc[0]["settings"]
    assert run["min_force"] == np.inf
    # The verdict's settings by default count nothing: no torque limit, no start, no slack.
    assert cfg["u_limit"] == np.inf and cfg["start"] == np.inf
    assert cfg["slack_force"] == -np.inf
    assert np.count_nonzero(flat(acc)) == 4  # every accumulated figure starts at 0


def test_new_accumulator_holds_the_verdicts_settings():
    lo, hi = np.arange(P.N_EST, dtype=float), np.arange(P.N_EST, dtype=float) + 10.0
    acc = P.new_accumulator(3.8, 0.1, 1.0, (lo, hi))
    cfg = acc[0]["settings"]
    assert (cfg["u_limit"], cfg["start"], cfg["slack_force"]) == (3.8, 0.1, 1.0)
    assert cfg["has_bounds"] == 1.0
    assert list(cfg["est_lo"]) == list(lo)
    assert list(cfg["est_hi"]) == list(hi)


@pytest.mark.parametrize(("force", "seen", "angle", "u"), [
    (0.99e5, 0.0, 0.0, 0.0), (-0.99e5, 0.0, 0.0, 0.0), (0.0, 0.0, 0.99e6, 0.0),
    (0.0, 0.0, -0.99e6, 0.0), (0.0, 1e9, 0.0, 1e9)])
def test_within_the_thresholds_is_no_divergence(force, seen, angle, u):
    assert not _keep(0, 0.0, _sig(force, seen, angle), u=u)[0]


@pytest.mark.parametrize(("force", "angle"), [(1.01e5, 0.0), (-1.01e5, 0.0), (0.0, 1.01e6),
                                              (0.0, -1.01e6), (1.01e5, 1.01e6)])
def test_either_threshold_alone_is_divergence(force, angle):
    """The force beyond DIVERGE_FORCE_N with the angle fine, or the angle beyond
    DIVERGE_ANGLE_RAD with the force fine: each alone ends the run."""
    assert _keep(0, 0.0, _sig(force, 0.0, angle))[0]


@pytest.mark.parametrize("which", ["force", "seen", "angle", "u"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_any_non_finite_signal_is_divergence(which, bad):
    sig = _sig()
    u = 0.0
    if which == "u":
        u = bad
    else:
        at = P.SIGNAL_AT
        slot = {"force": at.force_N, "seen": at.force_measured_N, "angle": at.motor_angle_rad}
        sig[slot[which]] = bad
    assert _keep(0, 0.0, sig, u=u)[0]


def test_metrics_accumulate_inside_the_window_only():
    acc = P.new_accumulator()
    log = np.zeros((100, P.N_COLS))
    rows = [(0, 0.0, 300.0, 1.0), (1, 0.04, 305.0, -7.0), (2, 0.1, 290.0, 2.0),
            (3, 0.2, 320.0, -3.0), (4, 0.3, 250.0, 9.0), (5, 0.5, 330.0, 0.5)]
    for k, t, f, u in rows:
        _keep(k, t, _sig(force=f, ref=300.0), u=u, acc=acc, log=log, win=(0.1, 0.3))
    inside = [(f - 300.0, u) for _, t, f, u in rows if 0.1 <= t <= 0.3]  # both ends count
    assert len(inside) == 3
    assert acc[0]["run"]["n"] == 3
    assert acc[0]["run"]["sumsq"] == pytest.approx(sum(e * e for e, _ in inside))
    assert acc[0]["run"]["max_err"] == 50.0  # |250 - 300| at t = 0.3
    assert acc[0]["run"]["max_u_window"] == 9.0
    assert acc[0]["run"]["max_u"] == 9.0 and acc[0]["run"]["max_err_all"] == 50.0
    # the minimum force only after MIN_FORCE_AFTER_S: 290 at 0.1, not... 250 at 0.3
    assert acc[0]["run"]["min_force"] == 250.0


def test_whole_run_maxima_and_the_minimum_force_ignore_the_window():
    acc = P.new_accumulator()
    log = np.zeros((100, P.N_COLS))
    for k, t, f, u in [(0, 0.01, 100.0, -20.0), (1, 0.06, 200.0, 5.0), (2, 0.9, 280.0, 1.0),
                       (3, 0.95, 900.0, 2.0)]:
        _keep(k, t, _sig(force=f, ref=300.0), u=u, acc=acc, log=log, win=(0.5, 0.92))
    assert acc[0]["run"]["min_force"] == 200.0  # 100 N at t = 0.01 < 0.05 s is the rope's start
    assert acc[0]["run"]["max_u"] == 20.0 and acc[0]["run"]["max_err_all"] == 600.0
    run = acc[0]["run"]
    assert run["max_u_window"] == 1.0 and run["max_err"] == 20.0 and run["n"] == 1


def test_log_rows_are_written_every_log_every_periods_at_their_place():
    log = np.full((3, P.N_STATE_COLS), -1.0)
    acc = P.new_accumulator()
    est = np.arange(P.N_EST, dtype=float) + 0.5
    for k in range(9):
        sig = _sig(force=300.0 + k, ref=300.0)
        sig[P.GROUP_AT.log_row0] = 1.0  # this log holds the run's rows 1, 2, 3
        _keep(k, 0.001 * k, sig, u=10.0 + k, acc=acc, log=log, log_every=3, est=est)
    # rows k // 3 - 1 for k = 3, 6 (k = 0 is row 0, before this log; k = 9 is not run)
    assert np.all(log[2] == -1.0)
    names = P.SIGNALS.names
    for row, k in ((0, 3), (1, 6)):
        got = dict(zip([names[i] for i in P.LOG_SOURCE[: log.shape[1]]], log[row]))
        assert got["t_s"] == pytest.approx(0.001 * k)
        assert got["force_N"] == 300.0 + k
        assert got["force_error_N"] == k
        assert got[P.CONTROL_OUT[0]] == 10.0 + k
        assert [got[e] for e in P.ESTIMATES] == list(est)


def test_a_log_of_the_run_columns_only_takes_the_first_n_cols():
    log = np.full((1, P.N_COLS), -1.0)
    _keep(0, 0.0, _sig(), log=log)
    assert not np.any(log == -1.0) and P.N_COLS < P.N_STATE_COLS


def test_views_are_the_named_slices_of_the_signals():
    sig = np.arange(P.N_SIG, dtype=float)
    zp, zp1, ref, meas, meas4, extra = P.views(sig)
    at = P.GROUP_AT
    assert zp[0] == at.torso and zp1[0] == at.torso_next and ref[0] == at.ref
    assert meas[0] == at.meas
    assert (len(zp), len(zp1), len(ref), len(meas), len(meas4)) == (3, 3, 3, P.N_MEAS, 4)
    assert extra[0] == P.GROUP_AT.extra and len(extra) == P.N_EXTRA + P.N_PSTATE
    zp[1] = -5.0  # views, not copies
    assert sig[P.GROUP_AT.torso + 1] == -5.0


def test_rows_past_the_end_of_a_chunks_log_are_not_written():
    """A chunk's log holds log.shape[0] rows: a due row past them (or before them) is left
    out, whatever the number of columns (here more columns than rows)."""
    log = np.full((2, P.N_STATE_COLS), -1.0)
    assert log.shape[1] > 3
    for k in (0, 1, 2, 3):  # rows 0 .. 3 of the run; this log holds rows 1 and 2
        sig = _sig(force=300.0 + k, ref=300.0)
        sig[P.GROUP_AT.log_row0] = 1.0
        _keep(k, 0.001 * k, sig, log=log)
    names = [P.SIGNALS.names[i] for i in P.LOG_SOURCE[: log.shape[1]]]
    assert [dict(zip(names, r))["force_N"] for r in log] == [301.0, 302.0]


def test_the_signal_names_are_their_slots_in_the_layout():
    """GROUP_AT and SIGNAL_AT come from the names of the layout: each group starts at its
    first signal's slot, and every signal is found at its own name."""
    for group, names in P.GROUPS.items():
        start = getattr(P.GROUP_AT, group)
        assert P.SIGNALS.names[start : start + len(names)] == names, group
    assert list(P.GROUP_AT) == sorted(P.GROUP_AT)  # the groups in the layout's order
    for name in P.SIGNALS.names:
        assert P.SIGNALS.names[getattr(P.SIGNAL_AT, name)] == name
    assert P.GROUP_AT.plant_state == P.GROUP_AT.extra + P.N_EXTRA  # one view writes both
