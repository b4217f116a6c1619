"""Tests the events on a run's timeline and its running metrics (bws_mj.mcap.events): each
event at the instant its definition names (closed forms of made-up rows, and the crossings
of a real run's logged series), whatever the batches; the running metrics those of the rows
so far; the verdict from ``metrics["verdict"]``/``["reasons"]`` where present."""

from __future__ import annotations

import numpy as np
import pytest

from bws_mj import mcap as M
from bws_mj.mcap.events import ERROR, INFO, WARNING, RunEvents
from bws_mj.params import ParamSet
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from bws_mj.signals import LOG_COLUMNS

P = ParamSet()
DT = 1e-3


def _rows(n: int = 2500) -> np.ndarray:
    """Rows 1 ms apart: the rope slack on [0.2, 0.35) s, the torque at the servo limit on
    [0.5, 0.6) s, the torso falling at 1 m/s on (0.7, 0.8] s, a force error of sin(t)."""
    rows = np.zeros((n, len(LOG_COLUMNS)))
    c = {name: j for j, name in enumerate(LOG_COLUMNS)}
    t = np.arange(n) * DT
    rows[:, c["t_s"]] = t
    on = (t >= 0.2 - 1e-12) & (t < 0.35 - 1e-12)
    rows[:, c["force_N"]] = np.where(on, 0.0, 300.0)
    rows[:, c["torque_Nm"]] = np.where((t >= 0.5 - 1e-12) & (t < 0.6 - 1e-12),
                                       -P.multibody.servo_torque_limit_nm, 0.1)
    rows[:, c["torso_z_m"]] = -np.clip(t - 0.7, 0.0, 0.1)
    rows[:, c["force_error_N"]] = np.sin(7.0 * t)
    return rows


def _events(batches) -> list[tuple[str, float, int]]:
    ev = RunEvents(P, LOG_COLUMNS)
    out = []
    for b in batches:
        got, _ = ev.rows(b)
        out += [(e.kind, round(e.t_s, 9), e.level) for e in got]
    return out


def test_events_come_at_the_instants_their_definitions_name_whatever_the_batches():
    rows = _rows()
    whole = _events([rows])
    # The drop passes 0.07 m at the first row after t = 0.77 s; from t = 0.8 s it stays.
    first_over = 0.7 + 0.07
    t_fall = float(rows[np.flatnonzero(-rows[:, LOG_COLUMNS.index("torso_z_m")] > 0.07)[0], 0])
    assert t_fall == pytest.approx(first_over + DT, abs=1.5 * DT)
    assert whole == [
        ("slack_onset", 0.2, WARNING), ("slack_end", 0.35, INFO),
        ("torque_saturation_onset", 0.5, WARNING), ("torque_saturation_end", 0.6, INFO),
        ("fall_detected", round(t_fall, 9), ERROR), ("fall_arrested", 0.801, WARNING),
    ]
    rng = np.random.default_rng(3)
    for _ in range(5):
        cuts = np.sort(rng.choice(np.arange(1, len(rows)), size=12, replace=False))
        assert _events(np.split(rows, cuts)) == whole


def test_running_metrics_are_those_of_the_rows_so_far():
    rows = _rows()
    ev = RunEvents(P, LOG_COLUMNS)
    got = []
    for b in np.split(rows, [333, 1000, 1001, 1700]):
        got += ev.rows(b)[1]
    assert [round(m["t_s"], 9) for _, m in got] == [1.0, 2.0]
    e = rows[:, LOG_COLUMNS.index("force_error_N")]
    for _, m in got:
        upto = e[rows[:, 0] <= m["t_s"] + 1e-12]
        assert m["rows"] == upto.size
        assert m["max_abs_force_error_N"] == pytest.approx(np.max(np.abs(upto)), rel=1e-12)
        assert m["rms_force_error_N"] == pytest.approx(np.sqrt(np.mean(upto**2)), rel=1e-12)
        assert m["max_abs_torque_Nm"] == pytest.approx(P.multibody.servo_torque_limit_nm)
        assert m["slack_time_s"] == pytest.approx(0.15, abs=1.5 * DT)


@pytest.mark.parametrize("metrics,level,text", [
    ({"ended": "completed", "verdict": "degraded", "reasons": ["rms force error 3.2 N > 3 N"]},
     WARNING, "verdict: degraded (rms force error 3.2 N > 3 N)"),
    ({"ended": "completed", "verdict": "ok", "reasons": []}, INFO, "verdict: ok"),
    ({"ended": "completed"}, INFO, "run ended: completed"),  # no verdict: how it ended
    ({"ended": "interrupted", "message": "interrupted"}, WARNING,
     "run ended: interrupted (interrupted)"),
])
def test_the_verdict_event_takes_the_metrics_verdict_where_there_is_one(metrics, level, text):
    (ev,) = RunEvents(P, LOG_COLUMNS).end_events(metrics, 1.5)
    assert (ev.kind, ev.level, ev.message, ev.t_s) == ("verdict", level, text, 1.5)


def test_a_diverged_run_logs_its_divergence_at_its_end(tmp_path):
    path = tmp_path / "d.mcap"
    with M.RunLogger(path, params=P, scenario=Scenario("constant", "full", 1.0),
                     controller="model-based", plant="lumped", argv=[]) as lg:
        lg.on_rows(_rows(400))
        lg.finish({"ended": "diverged", "stable": False, "simulated_s": 0.399,
                   "message": "|F| > 1e5 N", "verdict": "failed", "reasons": ["diverged"]})
    zero = M.read_info(path).log_time_zero_ns
    logs = [(t - zero, m) for _, t, m in M.iter_messages(path, topics=[M.TOPIC_EVENTS])]
    div = [(t, m) for t, m in logs if m["file"] == "divergence"]
    assert [t for t, _ in div] == [399_000_000] and div[0][1]["level"] == ERROR
    assert "|F| > 1e5 N" in div[0][1]["message"]
    assert logs[-1][1]["message"] == "verdict: failed (diverged)"


def test_a_run_logs_its_events_at_the_crossings_of_its_logged_series(tmp_path):
    """A lumped run from a slack rope (constant 300 N from 0 N): the slack onset and end and
    the torque saturation at the rows where the read-back series cross; running metrics at
    each second and at the end; every Log message valid against the official schema."""
    import json
    from pathlib import Path

    import jsonschema

    r = run_and_save(
        RunSpec.of(P, Scenario("constant", "full", 1.1), "model-based", plant="lumped"),
        out=tmp_path / "r", progress=False,
    )
    path = tmp_path / "r" / "run.mcap"
    ts = M.read_timeseries(path)
    t, f, u = ts.column("t_s"), ts.column("force_N"), np.abs(ts.column("torque_Nm"))
    zero = M.read_info(path).log_time_zero_ns
    logs = [((ns - zero) / 1e9, m) for _, ns, m in M.iter_messages(path, topics=[M.TOPIC_EVENTS])]
    official = json.loads((Path(__file__).parent / "fixtures/foxglove/Log.json").read_text())
    for _, m in logs:
        assert not list(jsonschema.Draft7Validator(official).iter_errors(m))

    def edges(flag):
        prev = np.concatenate([[False], flag[:-1]])
        return t[flag & ~prev].tolist(), t[~flag & prev].tolist()

    def at(kind):
        return [s for s, m in logs if m["file"] == kind]

    slack_on, slack_off = edges(~(f > P.safety.slack_force_n))
    assert slack_on and at("slack_onset") == pytest.approx(slack_on, abs=1e-9)
    assert at("slack_end") == pytest.approx(slack_off, abs=1e-9)
    sat_on, sat_off = edges(u >= P.review.saturation_fraction * P.multibody.servo_torque_limit_nm)
    assert at("torque_saturation_onset") == pytest.approx(sat_on, abs=1e-9)
    assert at("torque_saturation_end") == pytest.approx(sat_off, abs=1e-9)
    assert at("verdict") == pytest.approx([r.metrics["simulated_s"]])
    running = [m for _, _, m in M.iter_messages(path, topics=[M.TOPIC_RUNNING])]
    assert [round(m["t_s"], 6) for m in running] == [1.0, round(r.metrics["simulated_s"], 6)]
    e = ts.column("force_error_N")
    assert running[-1]["max_abs_force_error_N"] == pytest.approx(np.max(np.abs(e)))
    assert running[-1]["rms_force_error_N"] == pytest.approx(np.sqrt(np.mean(e**2)))
