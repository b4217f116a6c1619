"""The [design] of the gains: what each gain set was designed for, its rate as the default,
and the refusal of a controller it was not designed for (issue 10, item 4)."""

from __future__ import annotations

import json
import re
import tomllib

import numpy as np
import pytest

from analysis import gain_design as gd
from bws_mj import stability as st
from bws_mj.cli import main
from bws_mj.commands.common import RATE_FROM_OPTION, check_design
from bws_mj.errors import ParameterError
from bws_mj.loop import simulate
from bws_mj.params import DesignParams, ParamSet, load_params, shipped_gainsets
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers.registry import names

SHORT_S = "0.005"  # simulated seconds of the CLI runs: every check here is made before or at t = 0


def _gains_only_file(tmp_path, name="rate_2khz"):
    """Returns a user file holding the [gains] of a shipped set, without its [design]."""
    gains = gd.load_gainset(name).overrides["gains"]
    f = tmp_path / "gains_only.toml"
    f.write_text("[gains]\n" + "".join(f"{k} = {float(v)!r}\n" for k, v in gains.items()))
    return f


# --------------------------------------------------------------------------- the gain sets


@pytest.mark.parametrize("name", sorted(shipped_gainsets()))
def test_each_shipped_gain_set_states_its_design(name):
    raw = tomllib.loads(shipped_gainsets()[name].read_text(encoding="utf-8"))
    assert "design" in raw, f"{name}.toml has no [design] table"
    stated = raw["design"].get("controller", raw["design"].get("controllers"))
    assert stated and set(stated) <= set(names())
    assert raw["design"]["control_rate_hz"] > 0
    d = load_params(name).design
    assert list(d.controllers) == list(stated) and d.control_rate_hz == raw["design"]["control_rate_hz"]


@pytest.mark.parametrize("name", sorted(shipped_gainsets()))
def test_each_gain_set_is_stable_at_its_design_rate(name):
    # What the [design] claims, checked: the sampled loop of the design controller at the
    # design rate meets the radius target (and with a one-period delay where it says so).
    gs = gd.load_gainset(name)
    if gs.params.design.margins_met:  # designed by margins (bws design): judged by them
        from analysis.drive_design import rejudge

        ms, fails = rejudge(gs.params)
        assert not fails and all(m.stable for m in ms)
        return
    if gs.controller not in st.ANALYSABLE:  # the cascade: judged by margins (test_cascade.py)
        pytest.skip(f"{gs.controller} is not of the paper's structure")
    spec = gs.controller_spec()
    assert st.spectral_radius(gs.params, spec, gs.control_rate_hz) <= gd.RADIUS_TARGET
    if gs.robust_to_delay:
        rho = st.spectral_radius(gs.params, spec, gs.control_rate_hz, measurement_delay=True)
        assert rho <= gd.RADIUS_TARGET


def test_torque_bounds_of_the_gain_sets_are_the_servo_peak():
    # The TOML states the number (TOML has no references); this proves it is the servo's.
    bounded = [n for n in shipped_gainsets() if gd.load_gainset(n).torque_limit_nm > 0]
    assert bounded, "no gain set has a torque bound"
    for name in bounded:
        gs = gd.load_gainset(name)
        assert gs.controller in ("force-integral", "adaptive-force-integral")
        assert gs.torque_limit_nm == gs.params.multibody.servo_torque_limit_nm


def test_gain_sets_are_read_from_their_files_only():
    assert not hasattr(gd, "GAINSETS")
    assert sorted(gd.gainset_names()) == sorted(shipped_gainsets())
    assert gd.design_rates_hz() == sorted({gd.load_gainset(n).control_rate_hz for n in shipped_gainsets()})
    for name in gd.gainset_names():
        gs = gd.load_gainset(name)
        assert gs.lambda_i_per_s2 == gs.overrides.get("gains", {}).get("lambda_i_per_s2", 0.0)
        assert gs.controller == gs.params.design.controllers[0]
    with pytest.raises(ParameterError, match="valid: rate_1khz"):
        gd.load_gainset("rate_3khz")


def test_table1_design_rate_and_its_source_are_what_stability_computes(params):
    d = params.design
    assert d.controllers == ("model-based", "adaptive")
    assert st.default_control_rate_hz(params) == d.control_rate_hz
    source = ParamSet.describe()
    row = next(r for r in source if (r["section"], r["name"]) == ("design", "control_rate_hz"))
    stated = [float(x) * 1e3 for x in re.findall(r"([\d.]+) kHz", row["source"])]
    computed = [st.minimum_stable_rate_hz(params, c) for c in d.controllers]
    np.testing.assert_allclose(stated, computed, atol=50.0)  # to the 0.1 kHz printed
    assert d.control_rate_hz >= 2 * max(computed)


# --------------------------------------------------------------------------- parameter files


def test_a_file_with_gains_and_no_design_states_none(tmp_path):
    p = load_params(_gains_only_file(tmp_path))
    assert p.design == DesignParams.not_stated()
    assert p.design.allows("adaptive") and p.design.allows("force-integral")
    only_torso = tmp_path / "torso.toml"
    only_torso.write_text("[torso]\namplitude_m = 0.01\n")
    assert load_params(only_torso).design == ParamSet().design  # Table 1 gains: Table 1 design
    own = tmp_path / "own.toml"
    own.write_text("[gains]\nk_da = 0.5\n[design]\ncontrol_rate_hz = 1.0e6\n")
    assert load_params(own).design == DesignParams(controllers=(), control_rate_hz=1.0e6)


@pytest.mark.parametrize("design,expected", [
    ('controller = ["model-based"]', ("model-based",)),
    ('controllers = ["model-based", "adaptive"]', ("model-based", "adaptive")),
    ('controller = "adaptive"', ("adaptive",)),
])
def test_design_controller_spellings(tmp_path, design, expected):
    f = tmp_path / "d.toml"
    f.write_text(f"[design]\n{design}\n")
    assert load_params(f).design.controllers == expected


@pytest.mark.parametrize("design,needle", [
    ('controller = ["a"]\ncontrollers = ["b"]', "both controller and controllers"),
    ("controller = [1]", "design.controllers must be a list of names"),
    ('controller = ["adaptive", "adaptive"]', "names one entry twice"),
    ("control_rate_hz = -1.0", "design.control_rate_hz must be >= 0"),
    ("rate = 1.0", "unknown key design.rate"),
])
def test_bad_design_tables_name_the_field(tmp_path, design, needle):
    f = tmp_path / "d.toml"
    f.write_text(f"[design]\n{design}\n")
    with pytest.raises(ParameterError) as exc:
        load_params(f)
    assert needle in str(exc.value)


def test_design_round_trips_through_dict_and_toml(tmp_path, capsys):
    for name in gd.gainset_names():
        p = load_params(name)
        assert ParamSet().replace(p.to_dict()) == p
        assert main(["params", "--params", name, "--toml"]) == 0
        f = tmp_path / f"{name}.toml"
        f.write_text(capsys.readouterr().out)
        assert load_params(f) == p


def test_bws_params_shows_the_design(capsys):
    assert main(["params", "--params", "rate_2khz"]) == 0
    out = capsys.readouterr().out
    d = load_params("rate_2khz").design
    assert f"| design | controllers | {', '.join(d.controllers)} |" in out
    assert f"| design | control_rate_hz | {d.control_rate_hz:g} |" in out


# --------------------------------------------------------------------------- runs


def test_the_design_rate_is_the_default_of_a_run(tmp_path):
    p = load_params("rate_2khz")
    assert st.default_control_rate_hz(p) != p.design.control_rate_hz  # the old default was wrong
    r = simulate(RunSpec.of(p, Scenario("constant", "full", 0.01), "model-based"), progress=False)
    assert r.metrics["control_rate_hz"] == p.design.control_rate_hz
    out = tmp_path / "run"
    assert main(["simulate", "--params", "rate_2khz", "--duration", SHORT_S, "--no-mcap",
                 "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["control_rate_hz"] == p.design.control_rate_hz
    assert "design rate" in m["control_rate_source"] and "rate_2khz" in m["control_rate_source"]
    assert m["design_overridden"] is False
    assert m["parameters"]["design"]["controllers"] == list(p.design.controllers)
    given = tmp_path / "given"
    assert main(["simulate", "--params", "rate_2khz", "--control-rate", "4000", "--duration", SHORT_S,
                 "--no-mcap", "--out", str(given)]) == 0
    m = json.loads((given / "metrics.json").read_text())
    assert m["control_rate_hz"] == 4000.0 and m["control_rate_source"] == RATE_FROM_OPTION


def test_a_file_without_design_runs_at_the_computed_rate(tmp_path):
    f = _gains_only_file(tmp_path)
    out = tmp_path / "run"
    assert main(["simulate", "--params", str(f), "--duration", SHORT_S, "--no-mcap", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["control_rate_hz"] == st.default_control_rate_hz(load_params(f))
    assert m["control_rate_source"].startswith("computed from the gains")


@pytest.mark.parametrize("argv", [
    ["simulate", "--controller", "adaptive", "--params", "rate_2khz"],
    ["simulate", "--controller", "force-integral", "--params", "rate_2khz", "--plant", "mujoco"],
    ["stability", "--controller", "adaptive", "--params", "rate_2khz"],
    ["stability", "--controller", "model-based", "--gainset", "rate_2khz", "--adaptive-safety"],
    ["safety", "--controller", "adaptive"],  # its default parameters are rate_2khz
    ["validate", "--quick", "--params", "rate_2khz"],  # runs both of the paper's controllers
    ["reproduce", "--params", "rate_2khz"],
    ["render", "--controller", "adaptive", "--params", "rate_2khz"],
])
def test_a_controller_the_gains_were_not_designed_for_is_refused(tmp_path, capsys, argv):
    out = tmp_path / ("v.mp4" if argv[0] == "render" else "out")
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    d = load_params("rate_2khz").design
    assert "gain set 'rate_2khz'" in err and "--force" in err, err
    assert f"designed for --controller {' or '.join(d.controllers)} at {d.control_rate_hz:g} Hz" in err
    assert "Traceback" not in err
    assert not out.exists() and not (tmp_path / "v.d").exists()  # refused before any work


def test_force_runs_it_anyway_and_says_so(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--controller", "adaptive", "--params", "rate_2khz", "--force",
               "--duration", SHORT_S, "--no-mcap", "--out", str(out)])
    assert rc == 0
    assert "--force" in capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert m["design_overridden"] is True and m["controller"] == "adaptive"
    assert m["control_rate_hz"] == load_params("rate_2khz").design.control_rate_hz


def test_stability_uses_the_design_rate_and_default_controller(tmp_path, capsys):
    assert main(["stability", "--params", "rate_2khz", "--json", "--lyapunov-duration", "0.05",
                 "--no-plots", "--out", str(tmp_path)]) == 0
    rep = json.loads(capsys.readouterr().out)
    d = load_params("rate_2khz").design
    assert rep["control_rate_hz"] == d.control_rate_hz and "design rate" in rep["control_rate_source"]
    assert rep["controller"] == d.controllers[0]
    # The Lyapunov runs are made only for the controllers the gains were designed for.
    assert {k.split("/")[0] for k in rep["lyapunov"]} == set(d.controllers)
    assert rep["lyapunov_skipped"] == ["adaptive"]


def test_unknown_design_controller_is_an_error(tmp_path, capsys):
    f = tmp_path / "d.toml"
    f.write_text('[design]\ncontroller = ["pid"]\n')
    assert main(["simulate", "--params", str(f), "--duration", SHORT_S, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "pid" in err and f"valid: {', '.join(names())}" in err


def test_check_design_is_the_one_rule():
    p = load_params("rate_2khz")
    assert check_design(p, ("model-based",), name="x") is False
    assert check_design(p, ("model-based", "adaptive"), name="x", force=True) is True
    with pytest.raises(ParameterError, match="not for adaptive"):
        check_design(p, ("model-based", "adaptive"), name="x")
    free = p.replace({"design": {"controllers": []}})
    assert all(check_design(free, (c,), name="x") is False for c in names())


@pytest.mark.parametrize("name", sorted(shipped_gainsets()))
def test_every_gain_set_runs_stable_with_each_controller_it_names_at_its_default_rate(name):
    # The default rate of a run comes from the same [design] that the radius check above
    # judges; a run of each design controller without a rate must complete (lumped, 2 s).
    params = load_params(name)
    for controller in params.design.controllers:
        run = simulate(
            RunSpec.of(params, Scenario("constant", "partial", 2.0), controller),
            progress=False,
        )
        assert run.metrics["control_rate_hz"] == params.design.control_rate_hz
        assert run.metrics["stable"] and run.metrics["ended"] == "completed", (name, controller)
