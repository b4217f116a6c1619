"""Rope presets ([rope] preset, --rope-preset): published values, closed forms, the table1
default unchanged, the sheave's inertia, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bws_mj.cli import main
from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet, RopeParams, load_params
from bws_mj.params.multibody import preset_rows
from bws_mj.params.ropes import PRESET_FIELDS, ROPE_PRESETS

REAL = [p for p in ROPE_PRESETS if p != "table1"]


def test_table1_preset_is_the_default_rope():
    assert ParamSet().rope.preset == "table1"
    assert ParamSet().replace({"rope": {"preset": "table1"}}) == ParamSet()
    assert RopeParams.from_preset("table1") == RopeParams()


@pytest.mark.parametrize("name, mbs", [
    ("polyester-6mm", 308e6 * 0.006 ** 2), ("polyester-8mm", 308e6 * 0.008 ** 2),
    ("polyester-10mm", 308e6 * 0.010 ** 2),
    ("hmpe-6mm", 651e6 * 0.006 ** 3 + 580e6 * 0.006 ** 2),
    ("hmpe-8mm", 651e6 * 0.008 ** 3 + 580e6 * 0.008 ** 2),
])
def test_real_presets_keep_the_published_mbs_and_its_fibre_law(name, mbs):
    rope = RopeParams.from_preset(name)
    assert rope.mbs_n == pytest.approx(mbs, rel=1e-12)
    a, b = rope.fibre_ab()
    # The linear law's EA is the fibre law at the 300 N set force, with the real MBS.
    assert rope.axial_stiffness_n == pytest.approx(a + b * 300.0, rel=1e-12)
    assert a == pytest.approx(rope.fibre_alpha * mbs)
    # With a real MBS the mean tension matters for polyester: B T / A at 300 N is 2-9 %
    # (table1's scaled MBS: 0.49 %); HMPE's high alpha keeps it at 0.7-1.3 %.
    share = b * 300.0 / a
    assert (0.02 < share < 0.1) if name.startswith("polyester") else (0.007 < share < 0.014)
    t1 = RopeParams()
    a1, b1 = t1.fibre_ab()
    assert b1 * 300.0 / a1 == pytest.approx(0.0049, abs=5e-5)


def test_polyester_6mm_is_17x_softer_than_table1():
    rope = RopeParams.from_preset("polyester-6mm")
    table1_ea = 1.0e6 * 2.4785  # k_l L0
    assert table1_ea / rope.axial_stiffness_n == pytest.approx(17.6, abs=0.1)
    # MoorPy's mass per d^2: 679 kg/m/m^2 x (6 mm)^2.
    assert rope.linear_density_kg_m() == pytest.approx(679.0 * 0.006 ** 2, rel=1e-12)
    assert RopeParams.from_preset("hmpe-6mm").linear_density_kg_m() == pytest.approx(
        496.0 * 0.006 ** 2, rel=1e-12)


def test_every_preset_value_has_a_source():
    for name in ROPE_PRESETS:
        rows = preset_rows(name)
        assert set(rows) == set(PRESET_FIELDS)
        assert all(src.strip() for _, src in rows.values()), name


def test_a_preset_then_the_tables_other_keys(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[rope]\npreset = "polyester-8mm"\ncapstan_mu = 0.2\n')
    rope = load_params(f).rope
    assert rope.preset == "polyester-8mm" and rope.capstan_mu == 0.2
    assert rope.mbs_n == pytest.approx(308e6 * 0.008 ** 2)


def test_solid_disc_and_sheave_inertia():
    rope = RopeParams()
    m, i = rope.pulley_mass_inertia(0.04, 0.012)
    assert m == pytest.approx(2700 * math.pi * 0.04 ** 2 * 0.024)
    assert i == pytest.approx(0.5 * m * 0.04 ** 2)
    # A sheave whose web is as wide as the rim and with (almost) no groove is an annulus.
    ann = RopeParams(pulley_shape="sheave", sheave_web_width_m=0.024,
                     sheave_groove_width_factor=1e-9)
    ma, ia = ann.pulley_mass_inertia(0.04, 0.012)
    rb = ann.sheave_bore_radius_m
    m_ref = 2700 * math.pi * (0.04 ** 2 - rb ** 2) * 0.024
    assert ma == pytest.approx(m_ref, rel=1e-6)
    assert ia == pytest.approx(0.5 * m_ref * (0.04 ** 2 + rb ** 2), rel=1e-6)
    for name in REAL:  # the real sheave: the solid disc bounds it, 0.5-0.8x
        ms, is_ = RopeParams.from_preset(name).pulley_mass_inertia(0.04, 0.012)
        assert 0.5 < is_ / i < 0.8 and ms < m


def test_sheave_that_does_not_fit_is_refused():
    rope = RopeParams.from_preset("polyester-10mm")
    with pytest.raises(ParameterError, match="does not fit a pulley of radius 15 mm"):
        rope.pulley_mass_inertia(0.015, 0.012)


def test_damping_ratio_gives_that_ratio_on_the_trolley2_mode():
    dev = ParamSet().device
    rope = RopeParams.from_preset("polyester-6mm")
    l0 = 2.4785
    k = rope.axial_stiffness_n / l0
    c = rope.damping_time_s(rope.axial_stiffness_n, l0, dev) * k
    # m_w x'' + 4 c x' + (k_s + 4 k) x = 0: the roots' damping ratio.
    roots = np.roots([dev.trolley2_mass_kg, 4.0 * c, dev.spring_stiffness_n_per_m + 4.0 * k])
    zeta = -roots[0].real / abs(roots[0])
    assert zeta == pytest.approx(rope.damping_ratio, rel=1e-9)


def test_unknown_preset_exits_2(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[rope]\npreset = "nylon-6mm"\n')
    code = main(["simulate", "--params", str(f), "--duration", "0.01",
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "rope.preset 'nylon-6mm' is not a rope preset" in err
    assert "polyester-6mm" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_rope_preset_needs_the_sectioned_rope(tmp_path, capsys):
    code = main(["simulate", "--rope-preset", "hmpe-6mm", "--duration", "0.01",
                 "--out", str(tmp_path / "o")])
    assert code == 2 and "--plant mujoco --rope sectioned" in capsys.readouterr().err
    code = main(["simulate", "--plant", "mujoco", "--rope-preset", "hmpe-6mm", "--duration",
                 "0.01", "--params", "rate_5khz", "--out", str(tmp_path / "o")])
    assert code == 2 and "add --rope sectioned" in capsys.readouterr().err


def test_a_preset_changes_the_sectioned_rope(tmp_path):
    """The plant's rope and pulleys follow the preset: EA (k_l L0 for table1, the rope's own
    dynamic EA otherwise) and the wheels' inertia (the solid disc, or the sheave's)."""
    from bws_mj.plants.mujoco.plant import MujocoPlant

    p = load_params("rate_5khz")
    poly_p = p.replace({"rope": {"preset": "polyester-6mm"}})
    base = MujocoPlant(p, 2e-4, rope="sectioned", pulley_inertia=True)
    poly = MujocoPlant(poly_p, 2e-4, rope="sectioned", pulley_inertia=True)
    assert base.config[0]["rope"]["ea"] == pytest.approx(1.0e6 * base.config[0]["l0"], rel=1e-12)
    assert poly.config[0]["rope"]["ea"] == pytest.approx(poly_p.rope.axial_stiffness_n, rel=1e-12)
    for plant, rope in ((base, p.rope), (poly, poly_p.rope)):
        wheel = plant.model.body("pulley_moving_wheel").id
        assert plant.model.body_inertia[wheel, 1] == pytest.approx(
            rope.pulley_mass_inertia(0.04, 0.012)[1], rel=1e-6)


def test_rope_study_runs_each_preset_at_both_pulley_inertias(tmp_path, capsys):
    import json

    out = tmp_path / "study"
    code = main(["study", "rope", "--presets", "polyester-6mm", "--gainsets", "rate_5khz_rope",
                 "--duration", "0.2", "--serial", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    data = json.loads((out / "rope.json").read_text())
    rows = data["rows"]
    assert [r["pulley_inertia_of_disc"] for r in rows] == [0.5, 1.0]
    assert all(r["preset"] == "polyester-6mm" and r["ended"] == "completed" for r in rows)
    assert "| rate_5khz_rope | model-based | polyester-6mm | 0.5 |" in (out / "rope.md").read_text()
    code = main(["study", "rope", "--presets", "nylon-6mm", "--out", str(tmp_path / "bad")])
    err = capsys.readouterr().err
    assert code == 2 and "unknown preset(s) nylon-6mm" in err and "polyester-6mm" in err
