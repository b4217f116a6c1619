"""Parameter objects: defaults from Table 1, validation, TOML overrides, CLI errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bws_mj.errors import ParameterError
from bws_mj.params import DeviceParams, ParamSet, load_params
from tests.conftest import run_bws


def test_table1_defaults_and_a_vector():
    d = DeviceParams()
    assert d.rotor_inertia_kgm2 == 1.8e-4
    assert d.trolley2_mass_kg == 10.5
    assert d.r_m_per_rad == pytest.approx(0.005 / (2 * math.pi))
    a = d.a_vector()
    np.testing.assert_allclose(a, [1.8e-4, 10.5e-6, 5e-4, 300, 3e-4, 96800, 0.0968, 10.5])


def test_passive_frequency_is_99_4_hz():
    assert DeviceParams().passive_frequency_hz() == pytest.approx(99.4, abs=0.05)


def test_every_field_has_unit_and_source():
    for row in ParamSet.describe():
        assert row["unit"], row
        assert row["source"], row


@pytest.mark.parametrize(
    "section,key,value,needle",
    [
        ("device", "trolley2_mass_kg", -1.0, "must be > 0"),
        ("device", "spring_stiffness_n_per_m", 0.0, "must be > 0"),
        ("device", "screw_pitch_m", float("nan"), "finite"),
        ("device", "rope_stiffness_n_per_m", float("inf"), "finite"),
        ("gains", "k_da", "fast", "must be a number"),
        ("adaptation", "projection", 1.0, "true or false"),
        ("device", "mass", 1.0, "unknown key device.mass"),
        ("nosuch", "x", 1.0, "unknown section [nosuch]"),
    ],
)
def test_bad_values_name_the_field(section, key, value, needle):
    with pytest.raises(ParameterError, match=None) as exc:
        ParamSet().replace({section: {key: value}})
    assert needle in str(exc.value)


def test_toml_override_and_errors(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[device]\nspring_stiffness_n_per_m = 90000.0\n[gains]\nk_da = 0.5\n")
    p = load_params(f)
    assert p.device.spring_stiffness_n_per_m == 90000.0 and p.gains.k_da == 0.5
    assert p.device.trolley2_mass_kg == 10.5
    with pytest.raises(ParameterError, match="does not exist"):
        load_params(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[device\n")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_params(bad)


@pytest.mark.parametrize(
    "content,needle",
    [
        ("[device]\ntrolley2_mass_kg = -2.0\n", "device.trolley2_mass_kg must be > 0"),
        ("[device]\nscrew_pitch_m = nan\n", "device.screw_pitch_m must be a finite number"),
        ("[gains]\nk_dp = \"x\"\n", "gains.k_dp must be a number"),
        ("[device]\nfoo = 1\n", "unknown key device.foo"),
    ],
)
def test_cli_bad_params_exit_2_without_traceback(tmp_path, content, needle):
    f = tmp_path / "p.toml"
    f.write_text(content)
    r = run_bws("simulate", "--duration", "0.01", "--params", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr
    assert "Traceback" not in r.stderr


def test_cli_missing_params_file(tmp_path):
    r = run_bws("simulate", "--duration", "0.01", "--params", str(tmp_path / "x.toml"),
                "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr
