"""The verdict of a run (bws_mj.loop.verdict): a failed run never reads as fine.

Oracles: the figures the verdict reads are recounted from the run's own time series (a
second formulation), and the thresholds are moved across a figure to flip its check.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bws_mj import cli
from bws_mj.loop import simulate
from bws_mj.loop.verdict import error_budget_n, verdict_line
from bws_mj.params import VerdictParams, load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

HOSTILE = ["--plant", "mujoco", "--params", "rate_2khz", "--controller", "model-based",
           "--compensation", "full", "--torque-limit", "--no-mcap"]


def test_the_12_7_kn_run_fails_with_its_reasons_and_exit_3(tmp_path, capsys):
    """The issue's run (the paper's model-based law on a torque-limited MuJoCo servo): the
    rope goes slack and the servo sits at its limit; 0.3 s shows both."""
    code = cli.main(["simulate", *HOSTILE, "--duration", "0.3", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 3
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["stable"] is True and m["verdict"] == "failed"
    checks = {c["check"]: c for c in m["verdict_checks"]}
    assert checks["rope_slack"]["level"] == "failed" and checks["rope_slack"]["value"] > 0.05
    assert checks["torque_at_limit"]["level"] == "failed"
    assert m["torque_at_limit_share"] > 0.9
    line = [ln for ln in err.splitlines() if "verdict failed" in ln]
    assert len(line) == 1 and "rope slack" in line[0] and "3.8 N m limit" in line[0]
    assert m["reasons"] == [c["text"] for c in m["verdict_checks"]]


def test_a_healthy_run_is_ok_and_exits_0(tmp_path, capsys):
    code = cli.main(["simulate", "--params", "rate_2khz", "--duration", "5.2", "--no-mcap",
                     "--out", str(tmp_path / "o")])
    out, err = capsys.readouterr()
    assert code == 0 and "verdict" not in err
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["verdict"] == "ok" and m["reasons"] == [] and m["verdict_not_judged"] == []
    assert "verdict ok" in out


def test_the_figures_agree_with_the_time_series():
    """Slack stretch, slack total and the torque share recounted from the logged rows (the
    log at the control rate: one row per period)."""
    p = load_params("rate_1khz")
    r = simulate(
        RunSpec.of(p, Scenario("sigmoid", "none", 3.0), "force-integral", log_rate_hz=1000.0),
        progress=False,
    )
    m = r.metrics
    t, f, u = r["t_s"], r["force_N"], r["torque_Nm"]
    after = t >= p.verdict.start_s
    slack = (f <= p.safety.slack_force_n) & after
    longest = run = 0
    for s in slack:
        run = run + 1 if s else 0
        longest = max(longest, run)
    dt = 1.0 / m["control_rate_hz"]
    assert m["rope_slack_total_s"] == pytest.approx(slack.sum() * dt)
    assert m["rope_slack_longest_s"] == pytest.approx(longest * dt)
    assert m["rope_slack_longest_s"] > p.verdict.slack_max_s  # no compensation at 20 N: slack
    assert m["window_empty"]  # the sigmoid settles after 6.3 s: shares are taken from start_s
    s0, s1 = m["verdict_span_s"]
    assert (s0, s1) == (p.verdict.start_s, 3.0)
    span = (t >= s0) & (t <= s1)
    share = np.mean(np.abs(u[span]) >= 3.8 * (1 - 1e-9))
    assert m["torque_at_limit_share"] == pytest.approx(share)
    assert m["verdict"] == "failed"
    assert {c["check"] for c in m["verdict_checks"]} == {"rope_slack"}
    assert m["verdict_not_judged"] and "evaluation window" in m["verdict_not_judged"][0]


@pytest.mark.parametrize("budget,verdict", [(1000.0, "ok"), (1.0, "degraded")])
def test_the_error_budget_decides_degraded(budget, verdict):
    p = load_params("rate_2khz").replace({"verdict": {"error_budget_n": budget,
                                                      "error_budget_fraction": 1e-4}})
    r = simulate(
        RunSpec.of(p, Scenario("constant", "partial", 0.6, window_start_s=0.2), "model-based"),
        progress=False,
    )
    m = r.metrics
    assert 1.0 < m["max_force_error_N"] < 100.0  # partial compensation: a few N
    assert m["error_budget_N"] == pytest.approx(max(budget, 1e-4 * 300.0))
    assert m["verdict"] == verdict, m["reasons"]


def test_a_diverged_run_is_failed(tmp_path, capsys):
    code = cli.main(["simulate", "--params", "rate_2khz", "--controller", "adaptive", "--force",
                     "--duration", "1", "--no-mcap", "--out", str(tmp_path / "o")])
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert code == 3 and m["stable"] is False and m["verdict"] == "failed"
    assert m["verdict_checks"][0]["check"] == "divergence"
    assert "verdict failed: diverged at" in capsys.readouterr().err


def test_estimates_pinned_on_their_bound_make_the_run_degraded():
    """A projection box so tight that a_hat sits on it: the share is counted, the run degraded."""
    p = load_params("adaptive_2khz")
    tight = p.replace({"adaptation": {"box_low_ratio": 1.0, "box_high_ratio": 1.0,
                                      "initial_estimate_ratio": 1.0, "law": "projection"},
                       "design": p.to_dict()["design"]})
    m = simulate(
        RunSpec.of(tight, Scenario("constant", "partial", 0.5), "adaptive-force-integral"),
        progress=False,
    ).metrics
    assert m["estimates_on_bound_share"] == pytest.approx(1.0)
    assert m["verdict"] == "degraded"
    assert [c["check"] for c in m["verdict_checks"]] == ["estimates_on_bound"]


def test_thresholds_live_in_the_param_set_with_their_reasons():
    rows = [r for r in load_params(None).describe() if r["section"] == "verdict"]
    assert {r["name"] for r in rows} >= {"error_budget_n", "error_budget_fraction",
                                         "slack_max_s", "torque_share_failed", "start_s"}
    assert all(r["unit"] and len(r["source"]) > 40 for r in rows)
    v = VerdictParams()
    assert v.error_budget_n == 15.0 and v.error_budget_fraction == 0.072  # the field's figures
    assert error_budget_n(load_params(None), "constant") == pytest.approx(0.072 * 300.0)
    with pytest.raises(Exception, match="torque_share_failed"):
        VerdictParams(torque_share_failed=0.001)


def test_the_verdict_line_names_every_reason():
    m = {"verdict": "failed", "reasons": ["a 1 N", "b 2 s"], "verdict_not_judged": ["c"]}
    assert verdict_line(m) == "verdict failed: a 1 N; b 2 s (not judged: c)"
