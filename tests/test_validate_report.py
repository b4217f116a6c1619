"""What `bws validate`'s report says, checked without its runs (stand-ins for the studies'
results; the lumped transfer function computed here):

- the frequency response is a Bode plot: the continuous lumped H(jw) (hundreds of points,
  phase unwrapped: no jump of 180 deg or more between neighbours) with the dwell points on
  it, every axis with a unit;
- the headline counts only checks, and names the table rows that diverged and the flags
  (an envelope outside its tolerance) beside them;
- the quick closed loop scores each plant over a window inside its horizon, and says
  "no compensation", not "none compensation";
- a MuJoCo warning names the run it comes from.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.validate.common import Check
from bws_mj.params import ParamSet
from bws_mj.runspec import RunSpec
from tests.figure_rules import figure_problems


class Value:
    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value


class Recorder:
    def __init__(self):
        self.figs = {}

    def save(self, fig, name):
        self.figs[name] = fig


def test_frequency_response_is_a_bode_plot_with_the_lumped_curve():
    from analysis.plotting import pyplot
    from analysis.validate.open_loop import (
        BODE_POINTS,
        OpenLoopPending,
        dwell_frequencies_hz,
        plot_open_loop,
        transfer_torque_to_force,
    )

    params = ParamSet()
    freqs = dwell_frequencies_hz(params, quick=True)
    h = transfer_torque_to_force(params, freqs)
    # MuJoCo stand-in: the lumped response, 2 % louder and 3 deg late.
    dwells = [Value((1.02 * abs(x), math.degrees(math.atan2(x.imag, x.real)) - 3.0)) for x in h]
    series = {"t_s": [0.0, 1.0], "lumped_force_N": [0.0, 1.0], "mujoco_force_N": [0.0, 1.0]}
    step = Value((Check("step", "m", 0.0, 1.0, "s"), series))
    _checks, info = OpenLoopPending(params, freqs, step, dwells, Value(step.value)).result()
    fr = info["frequency_response"]
    curve = fr["lumped_curve"]
    assert len(curve["freqs_hz"]) == BODE_POINTS
    assert curve["freqs_hz"][0] == pytest.approx(freqs[0]) and curve["freqs_hz"][-1] == \
        pytest.approx(freqs[-1])
    np.testing.assert_allclose(curve["mag_N_per_Nm"],
                               np.abs(transfer_torque_to_force(params, curve["freqs_hz"])))
    ph = np.array(curve["phase_deg"])
    assert np.max(np.abs(np.diff(ph))) < 90.0  # unwrapped: continuous through the resonance
    # The dwell points on the curve's branch; MuJoCo's 3 deg behind them.
    on_curve = np.interp(np.log(freqs), np.log(curve["freqs_hz"]), ph)
    assert np.max(np.abs(np.array(fr["lumped_phase_unwrapped_deg"]) - on_curve)) < 2.0
    np.testing.assert_allclose(np.array(fr["mujoco_phase_unwrapped_deg"]),
                               np.array(fr["lumped_phase_unwrapped_deg"]) - 3.0, atol=1e-9)
    assert fr["phase_difference_deg"] == pytest.approx([-3.0] * len(freqs))

    rec = Recorder()
    plot_open_loop(rec, info)
    fig = rec.figs["overlay_frequency_response.png"]
    try:
        mag_ax, ph_ax = fig.axes[:2]
        assert max(len(line.get_xdata()) for line in mag_ax.get_lines()) == BODE_POINTS
        (ph_line,) = [ln for ln in ph_ax.get_lines() if len(ln.get_xdata()) == BODE_POINTS]
        assert np.max(np.abs(np.diff(ph_line.get_ydata()))) < 90.0
        assert "unwrapped" in ph_ax.get_ylabel()
        assert figure_problems(fig) == []
    finally:
        pyplot().close("all")


def _sections():
    cell = {"peak_to_peak_m": 0.01, "stride_frequency_hz": 0.5, "lumped_max_force_error_N": 5.0,
            "mujoco_max_force_error_N": 4.0, "mujoco_stable": True, "mujoco_min_rope_force_N": 1.0,
            "relative_difference": 0.25, "within": False}
    bad = dict(cell, stride_frequency_hz=1.5, mujoco_stable=False, relative_difference=None,
               mujoco_max_force_error_N=None)
    from analysis.validate.envelope import envelope_flag

    env = {"name": "compliant patient", "cells": [cell, bad]}
    env["flag"] = envelope_flag(env["cells"], 0.1)
    stable = {"stable": True, "simulated_s": 0.3}
    effects = [{"effect": "rope slack (tension only)", "controller": "model-based",
                "mujoco": {"stable": False}},
               {"effect": "rope damping", "controller": "model-based", "mujoco": {"stable": True}}]
    return {"closed_loop": [{"scenario": "closed loop, x", "lumped": stable, "mujoco": stable}],
            "effects": effects, "envelopes": [env], "markdown": {}}


def test_envelope_flag_gives_the_cells_outside_and_their_range():
    from analysis.validate.envelope import envelope_flag

    flag = _sections()["envelopes"][0]["flag"]
    assert flag == ("the lumped prediction is outside the 10 % envelope in 1 of 2 cells "
                    "(relative differences 25-25 %); MuJoCo diverged in 1 of 2 cells")
    ok = {"relative_difference": 0.05, "within": True, "mujoco_stable": True}
    assert envelope_flag([ok, ok], 0.1) is None


def test_headline_counts_only_checks_and_names_the_rows_that_diverged(tmp_path):
    from analysis.validate.report import write_report

    checks = [Check("a", "m", 0.1, 1.0, "s"), Check("b", "m", 0.2, 1.0, "s")]
    report = write_report(tmp_path, checks, _sections())
    assert (report["n_checks"], report["n_failed"]) == (2, 0)
    assert report["diverged_rows"] == ["effects: rope slack (tension only), model-based",
                                       "envelope compliant patient: 1.0 cm, 1.5 Hz"]
    assert report["flags"] == ["envelope compliant patient: " + report["envelopes"][0]["flag"]]
    head = (tmp_path / "report.md").read_text(encoding="utf-8").splitlines()[2]
    assert head.startswith("2 of 2 checks pass. **2 row(s) of the tables below diverged**")
    assert "rope slack (tension only), model-based" in head and "**Flagged:**" in head


def test_quick_closed_loop_scores_a_window_inside_its_horizon_and_says_no_compensation():
    from analysis.validate.closed_loop import duration_s, submit_closed_loop

    class Store:
        def __init__(self):
            self.scenarios = []

        def submit(self, spec, **kw):
            self.scenarios.append(spec.scenario)
            return Value(None)

    params = ParamSet()
    for quick in (True, False):
        store = Store()
        pending = submit_closed_loop(params, params, lambda *a, **k: None, {}, quick=quick,
                                     rate_hz=2000.0, store=store)
        assert len(pending) == 12 and len(store.scenarios) == 24
        for sc in store.scenarios:
            w0, w1 = sc.evaluation_window(params)
            assert 0 <= w0 < w1 <= sc.duration_s == duration_s(quick=quick), (quick, w0, w1)
        labels = [label for _, label, _, _ in pending]
        assert not any("none compensation" in x for x in labels)
        assert sum("no compensation" in x for x in labels) == 4


def test_a_mujoco_warning_names_its_run(monkeypatch, capsys):
    from bws_mj import runlabel
    from bws_mj.loop import simulate
    from bws_mj.plants.mujoco.plant import _mujoco_warning
    from bws_mj.scenarios import Scenario

    with (runlabel.running("012_closed_constant_adaptive_none_mujoco"),
          runlabel.running("adaptive on mujoco, constant reference, no compensation, 0.3 s")):
        _mujoco_warning("Nan, Inf or huge value in QACC at DOF 0. Time = 0.0145.\n")
    err = capsys.readouterr().err.strip()
    assert err == ("MuJoCo warning in run 012_closed_constant_adaptive_none_mujoco; adaptive on "
                   "mujoco, constant reference, no compensation, 0.3 s: Nan, Inf or huge value "
                   "in QACC at DOF 0. Time = 0.0145.")
    assert runlabel.current() is None
    # Every run names itself while it runs.
    seen = []
    real = runlabel.running

    def spy(label):
        seen.append(label)
        return real(label)

    monkeypatch.setattr(runlabel, "running", spy)
    simulate(
        RunSpec.of(ParamSet(), Scenario("constant", "none", 0.01), "model-based"),
        progress=False,
    )
    assert seen == ["model-based on lumped, constant reference, no compensation, 0.01 s"]


def test_closed_loop_overlays_keep_the_figure_rules():
    from analysis.plotting import pyplot
    from analysis.validate.closed_loop import plot_closed_loop
    from bws_mj.loop import simulate
    from bws_mj.scenarios import Scenario

    params = ParamSet()
    runs = {}
    for ref in ("constant", "sigmoid"):
        for comp in ("full", "none"):
            r = simulate(
                RunSpec.of(params, Scenario(ref, comp, 0.2), "model-based", control_rate_hz=20e3),
                progress=False,
            )
            runs[(ref, "model-based", comp)] = (r, r)  # the two plants agree exactly here
    rec = Recorder()
    plot_closed_loop(rec, runs)
    try:
        assert len(rec.figs) == 2
        for name, fig in rec.figs.items():
            assert figure_problems(fig) == [], name
    finally:
        pyplot().close("all")
