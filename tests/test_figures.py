"""The figures of `bws reproduce` keep the rules of tests/figure_rules.py (every listed
series visible, every clipped axis noted with its range, every axis with a unit), and the
rules themselves catch a figure that breaks them. The summary quotes the figures' ranges.
"""

from __future__ import annotations

import pytest

from analysis.plotting import SERIES_STYLES, limit_y, pyplot, range_text
from bws_mj.loop import simulate
from bws_mj.params import ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import COMPENSATIONS, Scenario
from controllers import CONTROLLERS
from tests.figure_rules import figure_problems

#: Long enough for the start's transient to leave the force-error axis (about 1.5 s).
DURATION_S = 2.5


@pytest.fixture(scope="module")
def runs():
    params = ParamSet()
    sc = {v: Scenario("constant", v, DURATION_S, window_start_s=1.5) for v in COMPENSATIONS}
    return params, {(c, v): simulate(RunSpec.of(params, sc[v], c), progress=False)
                    for c in CONTROLLERS for v in COMPENSATIONS}


def test_reproduce_figures_keep_the_rules(runs):
    from analysis.reproduce import figures

    params, rr = runs
    plt = pyplot()
    figs = figures(rr, params)
    assert len(figs) == 6
    try:
        for name, fig in figs:
            assert figure_problems(fig) == [], name
        # The force-error axes leave out the start (300 N at t = 0): noted, with an inset.
        (fig8,) = [f for n, f in figs if n.startswith("fig08")]
        notes = [t.get_text() for t in fig8.axes[0].texts]
        assert any("300 N" in n for n in notes), notes
    finally:
        for _, fig in figs:
            plt.close(fig)


def test_the_rules_catch_a_hidden_series_a_silent_clip_and_a_missing_unit():
    plt = pyplot()
    fig, (a, b) = plt.subplots(2, 1)
    t = [0.0, 1.0, 2.0]
    a.plot(t, [0.0, 1.0, 2.0], color="tab:blue", label="one")
    a.plot(t, [0.0, 1.0, 2.001], color="tab:orange", label="two")  # on top of "one"
    a.legend()
    a.set_ylabel("F [N]")
    b.plot(t, [0.0, 50.0, 0.0])
    b.set_ylim(-1, 1)  # 50 left out, nothing says so
    b.set_ylabel("torque")
    b.set_xlabel("t [s]")
    problems = figure_problems(fig)
    assert any("coincide" in p for p in problems), problems
    assert any("outside the view" in p for p in problems), problems
    assert any("'torque' has no [unit]" in p for p in problems), problems
    plt.close(fig)
    # Styled and noted, the same figure passes.
    fig, (a, b) = plt.subplots(2, 1)
    a.plot(t, [0.0, 1.0, 2.0], color="tab:blue", label="one", **SERIES_STYLES[0])
    a.plot(t, [0.0, 1.0, 2.001], color="tab:orange", label="two", **SERIES_STYLES[1])
    a.legend()
    a.set_ylabel("F [N]")
    a.set_xlabel("t [s]")
    b.plot(t, [0.0, 50.0, 0.0])
    b.set_ylabel("M [N m]")
    b.set_xlabel("t [s]")
    note = limit_y(b, -1, 1, "N m")
    assert note is not None and range_text(0.0, 50.0, "N m") in note and "t = 1 s" in note
    assert figure_problems(fig) == []
    plt.close(fig)


def test_summary_quotes_the_estimates_range_and_a_signed_improvement(runs):
    from analysis.reproduce import evaluate_claims

    params, rr = runs
    claims = evaluate_claims(rr, params)
    (c3,) = [c for c in claims if "adaptive controller does better" in c["claim"]]
    mb = rr[("model-based", "none")].metrics["rms_force_error_N"]
    ad = rr[("adaptive", "none")].metrics["rms_force_error_N"]
    # Signed: negative where the adaptive controller does worse, never n/a for stable runs.
    assert c3["numbers"]["relative_rms_improvement"] == pytest.approx(1 - ad / mb, rel=1e-12)
    if c3["note"]:  # the claim does not hold: the note quotes Fig. 10's own ranges
        a6 = rr[("adaptive", "none")]["a_hat_6"]
        assert range_text(float(a6.min()), float(a6.max()), "N/m") in c3["note"]
