"""bws design: bad input (exit 2 naming the field), an accepted lqg design usable as
--params, a design that cannot meet the margins (exit 3, no gainset.toml), other devices."""

from __future__ import annotations

import json

import pytest

from analysis import drive_design as dd, loop_margins as lm
from bws_mj.params import ParamSet, load_params
from tests.cli_inprocess import bws

BASE = ("design", "--controller", "lqg")


@pytest.mark.parametrize("flags,needle", [
    (["--control-rate", "0"], "--control-rate"),
    (["--control-rate", "nan"], "--control-rate"),
    (["--control-rate", "inf"], "--control-rate"),
    (["--control-rate", "2e6"], "--control-rate"),
    (["--control-rate", "1000", "--delay-periods", "1.5"], "--delay-periods"),
    (["--control-rate", "1000", "--delay-periods", "-1"], "--delay-periods"),
    (["--control-rate", "1000", "--torque-limit", "-2"], "--torque-limit"),
    (["--control-rate", "1000", "--min-gain-margin", "-1"], "design.min_gain_margin_db"),
    (["--control-rate", "1000", "--min-phase-margin", "-5"], "design.min_phase_margin_deg"),
])
def test_bad_input_exits_2_naming_the_field(tmp_path, capsys, flags, needle):
    out = tmp_path / "d"
    code, _, err = bws(capsys, *BASE, *flags, "--out", str(out))
    assert code == 2, err
    assert needle in err and "Traceback" not in err
    assert not out.exists()


def test_a_params_file_that_fails_its_checks_exits_2(tmp_path, capsys):
    bad = tmp_path / "my.toml"
    bad.write_text("[device]\nspring_stiffness_n_per_m = -5.0\n", encoding="utf-8")
    code, _, err = bws(capsys, *BASE, "--control-rate", "1000", "--params", str(bad),
                       "--out", str(tmp_path / "d"))
    assert code == 2 and "device.spring_stiffness_n_per_m" in err


def test_an_lqg_design_is_accepted_and_usable_as_params(tmp_path, capsys):
    out = tmp_path / "d"
    code, _text, err = bws(capsys, *BASE, "--control-rate", "1000", "--no-plots",
                          "--out", str(out))
    assert code == 0, err
    p = load_params(out / "gainset.toml")
    d = p.design
    assert d.controllers == ("lqg",) and d.control_rate_hz == 1000.0 and d.delay_periods == 1
    assert d.margins_met and (d.rope_scale_low, d.rope_scale_high) == (0.5, 2.0)
    assert d.gain_margin_db >= 6 and d.phase_margin_deg >= 30
    assert d.delay_margin_periods >= 1 and d.modulus_margin >= 0.4 and d.radius < 1
    rep = json.loads((out / "design.json").read_text())
    assert rep["margins_met"] and len(rep["margins"]) == 5
    assert rep["simulated"]["max_force_error_n"] <= 3.0  # the 1 kHz lumped target
    assert p.lqg.torque_limit_nm == ParamSet().multibody.servo_torque_limit_nm
    # the margins recorded are the margins of the set as it loads
    lin = dd.lqg_linear(p, 1000.0)
    ms = lm.margins_over_rope(p, lin, 1000.0, 1, lm.MarginTargets.of(p))
    assert lm.worst(ms)["phase_margin_deg"] == pytest.approx(d.phase_margin_deg, rel=1e-9)
    assert "ACCEPTED" in (out / "design.md").read_text()


def test_the_paper_structure_at_1khz_with_delay_exits_3(tmp_path, capsys):
    out = tmp_path / "d"
    code, _, err = bws(capsys, "design", "--controller", "model-based", "--control-rate", "1000",
                       "--no-plots", "--no-simulate", "--out", str(out))
    assert code == 3, err
    assert "not met" in err
    assert not (out / "gainset.toml").exists()
    text = (out / "not_accepted.toml").read_text()
    assert "NOT ACCEPTED" in text
    assert load_params(out / "not_accepted.toml").design.margins_met is False
    assert "NOT ACCEPTED" in (out / "design.md").read_text()


DEVICES = {
    "springs 0.5x": {"spring_stiffness_n_per_m": 48400.0},
    "springs 2x": {"spring_stiffness_n_per_m": 193600.0},
    "trolley 2x": {"trolley2_mass_kg": 21.0},
    "pitch 10 mm": {"screw_pitch_m": 0.01},
}


@pytest.mark.parametrize("device", list(DEVICES))
def test_another_device_gets_a_design_that_meets_its_margins(device):
    p = ParamSet().replace({"device": DEVICES[device]})
    spec = dd.DesignSpec(1000.0, 1, 3.8, 0.0, 0.0, lm.MarginTargets.of(p))
    d = dd.make_design(p, "lqg", spec)
    assert d.met, d.failures
    assert d.predicted["max_estimate_n"] <= 3.0
    assert d.params.device == p.device  # designed on that device, and it says so


def test_a_cascade_design_is_accepted_and_is_the_shipped_set(tmp_path, capsys):
    out = tmp_path / "d"
    code, _text, err = bws(capsys, "design", "--controller", "cascade", "--control-rate", "1000",
                          "--delay-periods", "1", "--no-plots", "--out", str(out))
    assert code == 0, err
    p = load_params(out / "gainset.toml")
    d = p.design
    assert d.controllers == ("cascade",) and d.control_rate_hz == 1000.0 and d.delay_periods == 1
    assert d.margins_met and d.gain_margin_db >= 6 and d.phase_margin_deg >= 30
    assert d.delay_margin_periods >= 1 and d.modulus_margin >= 0.4 and d.radius < 1
    rep = json.loads((out / "design.json").read_text())
    assert rep["simulated"]["max_force_error_n"] <= 3.0  # the 1 kHz lumped target
    # rejudge (the linear map of the set as it loads) finds the margins the set records
    ms, fails = dd.rejudge(p)
    assert not fails
    assert lm.worst(ms)["modulus_margin"] == pytest.approx(d.modulus_margin, rel=1e-9)
    # the shipped cascade_1khz is this command's output
    shipped = load_params("cascade_1khz")
    assert shipped.cascade == p.cascade
    for k in ("margins_met", "gain_margin_db", "phase_margin_deg", "delay_margin_periods",
              "modulus_margin", "radius", "delay_periods", "control_rate_hz"):
        assert getattr(shipped.design, k) == pytest.approx(getattr(d, k), rel=1e-9), k
