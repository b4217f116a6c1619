"""Returns the signals of a control period and its bookkeeping (metrics, log, divergence).

All signals of a period live in one float array ``sig`` laid out by :data:`SIGNALS`
(names from :mod:`bws_mj.signals`, in the named :data:`GROUPS`); compiled code reads it
by name through :data:`GROUP_AT` and :data:`SIGNAL_AT`, and the log columns are gathered
from it by name. A float layout, not a record: the log gathers its columns by slot
(:data:`LOG_SOURCE`), and a plant's sense writes its extras and its state through one
view. The metrics accumulator is a record (:data:`ACCUMULATOR`). The order of a period is
in :func:`bws_mj.loop.drivers.make_loop`.
"""

from __future__ import annotations

import math
from collections import namedtuple
from typing import Any

import numba
import numpy as np

from bws_mj.params import DEFAULTS
from bws_mj.record import Record, field, nested
from bws_mj.signals import (
    CONTROL_OUT,
    ESTIMATES,
    LOG_COLUMNS,
    MEASUREMENT,
    PLANT_EXTRAS,
    PLANT_STATE,
    REFERENCE,
    STATE_ROW_COLUMNS,
    TORSO,
    Layout,
)

TORSO_NEXT = ("torso_z_next_m", "torso_velocity_next_m_per_s", "torso_accel_next_m_per_s2")
#: The groups of a period's signals, by name, in the order :data:`SIGNALS` lays them out.
GROUPS = {
    "t": ("t_s",),
    "meas": MEASUREMENT,
    "ref": REFERENCE,
    "torso": TORSO,  # z_p(t): z, z', z''
    "torso_next": TORSO_NEXT,  # z_p(t + T)
    "extra": PLANT_EXTRAS,
    "plant_state": PLANT_STATE,  # right after the extras: a plant's sense writes both at once
    "force_error": ("force_error_N",),
    "out": CONTROL_OUT,
    "est": ESTIMATES,
    # not a signal: the run's row that log[0] holds: 0 for a log of the whole run, the
    # chunk's first row for a log of one chunk (rows stream out chunk by chunk in flat memory)
    "log_row0": ("log_row0",),
}
#: Every signal of one period, in one float array ``sig``: sig[SIGNALS.index(name)].
SIGNALS = Layout(tuple(GROUPS.values()))
N_SIG = SIGNALS.size
#: sig[GROUP_AT.meas]: where each group of :data:`GROUPS` starts (numba reads it as constants).
_GroupAt: Any = namedtuple("GroupAt", tuple(GROUPS))  # type: ignore[misc]  # names from GROUPS
GROUP_AT: Any = _GroupAt(*[SIGNALS.start(g) for g in GROUPS.values()])
#: sig[SIGNAL_AT.force_N]: where each signal is, by its name in :mod:`bws_mj.signals`.
_SignalAt: Any = namedtuple("SignalAt", SIGNALS.names)  # type: ignore[misc]  # names of SIGNALS
SIGNAL_AT: Any = _SignalAt(*range(N_SIG))
N_MEAS, N_EXTRA, N_OUT, N_EST = len(MEASUREMENT), len(PLANT_EXTRAS), len(CONTROL_OUT), len(
    ESTIMATES)
N_PSTATE = len(PLANT_STATE)

#: The log's columns gathered from ``sig``: STATE_ROW_COLUMNS[c] = SIGNALS.names[LOG_SOURCE[c]].
#: A log of N_COLS columns holds LOG_COLUMNS; one of N_STATE_COLS also the plant's state.
LOG_SOURCE = np.array([SIGNALS.index(c) for c in STATE_ROW_COLUMNS], dtype=np.int64)
N_COLS = len(LOG_COLUMNS)
N_STATE_COLS = len(STATE_ROW_COLUMNS)

_P = "periods"
#: The figures the run accumulates at every period: those of the metrics, then those of the
#: verdict (:mod:`bws_mj.loop.verdict`). "window": t in the evaluation window; "after": t at
#: or after the verdict's start (``SETTINGS.start``).
FIGURES = Record("metrics accumulator figures", (
    field("max_err", "N", "max |F - F_d| in the window (F the true rope force)"),
    field("sumsq", "N^2", "sum of (F - F_d)^2 in the window"),
    field("n", _P, "periods in the window"),
    field("min_force", "N", "min rope force after MIN_FORCE_AFTER_S (inf: none yet)"),
    field("max_u", "N m", "max |commanded torque| over the run"),
    field("max_u_window", "N m", "max |commanded torque| in the window"),
    field("max_err_all", "N", "max |F - F_d| over the run"),
    field("n_after", _P, "periods after the start"),
    field("sat_after", _P, "periods after the start with the torque at its limit"),
    field("sat_window", _P, "periods in the window with the torque at its limit"),
    field("est_after", _P, "periods after the start with an estimate on its bound"),
    field("est_window", _P, "periods in the window with an estimate on its bound"),
    field("slack_n", _P, "periods after the start with the rope slack"),
    field("slack_run", _P, "the slack stretch going on (periods)"),
    field("slack_longest", _P, "the longest slack stretch (periods)"),
))
#: The verdict's settings, which the run writes before its first period
#: (:func:`new_accumulator`): no driver needs to know them.
SETTINGS = Record("metrics accumulator settings", (
    field("u_limit", "N m", "the torque limit (inf: none)"),
    field("start", "s", "the time from which slack and saturation count"),
    field("slack_force", "N", "the rope force at or below which the rope is slack"),
    field("has_bounds", "flag", "1: the estimates have bounds (est_lo, est_hi)"),
    field("est_lo", "units of a_i", "the estimates' low bounds (-inf: none)", len(ESTIMATES)),
    field("est_hi", "units of a_i", "the estimates' high bounds (inf: none)", len(ESTIMATES)),
))
#: The metrics accumulator ``acc`` (1,): the figures apart from the settings.
ACCUMULATOR = Record("metrics accumulator", (
    nested("run", FIGURES, "the figures accumulated over the run"),
    nested("settings", SETTINGS, "the verdict's settings (read-only to the loop)"),
))

#: A run whose rope force or motor angle exceeds these is taken as diverged; the minimum
#: rope force is taken after MIN_FORCE_AFTER_S [s]. Compile-time constants of the kernels,
#: from their one source [run] (a parameter file may not change them).
DIVERGE_FORCE_N = DEFAULTS.run.diverge_force_n
DIVERGE_ANGLE_RAD = DEFAULTS.run.diverge_angle_rad
MIN_FORCE_AFTER_S = DEFAULTS.run.min_force_after_s


def new_signals() -> np.ndarray:
    """Returns a zeroed signal array (N_SIG,)."""
    return np.zeros(N_SIG)


def new_accumulator(torque_limit_nm: float = np.inf, start_s: float = np.inf,
                    slack_force_n: float = -np.inf,
                    estimate_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Returns the metrics accumulator of a run at its start, a record (1,) of
    :data:`ACCUMULATOR`, with the verdict's settings: the torque limit [N m], the time [s]
    from which slack and saturation count, the rope force [N] at or below which the rope is
    slack, and the estimates' bounds (low, high), shape (8,) each (None: the estimates have
    none). The defaults count nothing."""
    acc = ACCUMULATOR.new()
    run, cfg = acc[0]["run"], acc[0]["settings"]
    run["min_force"] = np.inf
    cfg["u_limit"] = torque_limit_nm
    cfg["start"] = start_s
    cfg["slack_force"] = slack_force_n
    if estimate_bounds is not None:
        cfg["has_bounds"] = 1.0
        cfg["est_lo"] = estimate_bounds[0]
        cfg["est_hi"] = estimate_bounds[1]
    return acc


@numba.njit(cache=True)
def _on_bound(est, cfg):  # pragma: no cover - compiled
    """Returns whether any estimate sits on its bound (within 1e-9 of it, relative); ``cfg``
    the accumulator's settings (:data:`SETTINGS`)."""
    for i in range(N_EST):
        lo = cfg.est_lo[i]
        hi = cfg.est_hi[i]
        if math.isfinite(lo) and est[i] - lo <= 1e-9 * max(abs(lo), 1e-300):
            return True
        if math.isfinite(hi) and hi - est[i] <= 1e-9 * max(abs(hi), 1e-300):
            return True
    return False


@numba.njit(cache=True)
def views(sig):  # pragma: no cover - compiled
    """Returns the views (zp, zp1, ref, meas, meas4, extra) of ``sig`` that a period writes;
    ``extra`` holds PLANT_EXTRAS then PLANT_STATE (a plant writes the state it has).

    Drivers take them once per chunk: slicing at every period would cost more than the
    period's arithmetic.
    """
    at = GROUP_AT
    meas = sig[at.meas : at.meas + N_MEAS]
    return (sig[at.torso : at.torso + 3], sig[at.torso_next : at.torso_next + 3],
            sig[at.ref : at.ref + 3], meas, meas[0:4],
            sig[at.extra : at.extra + N_EXTRA + N_PSTATE])


@numba.njit(cache=True)
def bookkeep(k, t, sig, out, est, log, log_every, acc, win0, win1):  # pragma: no cover
    """Updates the metrics accumulator ``acc`` (:data:`ACCUMULATOR`), writes the run's log
    row k // log_every if due, at log[k // log_every - sig[GROUP_AT.log_row0]] (its first
    log.shape[1] columns of STATE_ROW_COLUMNS: N_COLS or N_STATE_COLS); returns True if the
    run has diverged (non-finite, or beyond DIVERGE_FORCE_N / DIVERGE_ANGLE_RAD).

    Metrics and ``force_N`` use the true force; ``force_measured_N`` is what the controller saw.
    """
    f = sig[SIGNAL_AT.force_N]  # the true rope force: metrics score it
    u = out[0]
    err = f - sig[SIGNAL_AT.force_ref_N]
    aerr = abs(err)
    au = abs(u)
    m = acc[0].run
    cfg = acc[0].settings
    sat = au >= cfg.u_limit * (1.0 - 1e-9)
    bound = cfg.has_bounds != 0.0 and _on_bound(est, cfg)
    if t >= win0 and t <= win1:
        if aerr > m.max_err:
            m.max_err = aerr
        m.sumsq += err * err
        m.n += 1.0
        if au > m.max_u_window:
            m.max_u_window = au
        if sat:
            m.sat_window += 1.0
        if bound:
            m.est_window += 1.0
    if t >= cfg.start:
        m.n_after += 1.0
        if sat:
            m.sat_after += 1.0
        if bound:
            m.est_after += 1.0
        if f <= cfg.slack_force:
            m.slack_n += 1.0
            m.slack_run += 1.0
            if m.slack_run > m.slack_longest:
                m.slack_longest = m.slack_run
        else:
            m.slack_run = 0.0
    if t > MIN_FORCE_AFTER_S and f < m.min_force:
        m.min_force = f
    if au > m.max_u:
        m.max_u = au
    if aerr > m.max_err_all:
        m.max_err_all = aerr
    if k % log_every == 0:
        row = k // log_every - int(sig[GROUP_AT.log_row0])
        if 0 <= row < log.shape[0]:
            sig[SIGNAL_AT.t_s] = t
            sig[SIGNAL_AT.force_error_N] = err
            for i in range(N_OUT):
                sig[GROUP_AT.out + i] = out[i]
            for i in range(N_EST):
                sig[GROUP_AT.est + i] = est[i]
            L = log[row]
            for c in range(L.shape[0]):
                L[c] = sig[LOG_SOURCE[c]]
    fs = sig[SIGNAL_AT.force_measured_N]
    th = sig[SIGNAL_AT.motor_angle_rad]
    if not (math.isfinite(f) and math.isfinite(fs) and math.isfinite(u) and math.isfinite(th)):
        return True
    return abs(f) > DIVERGE_FORCE_N or abs(th) > DIVERGE_ANGLE_RAD
