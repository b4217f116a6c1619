"""Every number once: the sections that hold the loop's compiled bounds, the defaults of the
command line and the design targets ([run], [design_targets]), the [suite] table of a
parameter file, and numbers the models take from their section (gravity, solref/solimp)."""

from __future__ import annotations

import pytest

from bws_mj.errors import ParameterError
from bws_mj.params import DEFAULTS, ParamSet, load_params
from bws_mj.plants.mujoco.model import ModelOptions, build_model
from controllers.fall_arrest import FallArrestController


def _write(tmp_path, text):
    path = tmp_path / "p.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(("section", "name", "value", "needle"), [
    ("run", "duration_s", 5.0, "--duration"),
    ("run", "log_rate_hz", 500.0, "--log-rate"),
    ("run", "diverge_force_n", 1.0e6, "compiled into the loop"),
    ("design_targets", "radius_target", 0.99, "design tools"),
])
def test_a_fixed_field_is_refused_naming_it_and_why(tmp_path, section, name, value, needle):
    with pytest.raises(ParameterError) as exc:
        load_params(_write(tmp_path, f"[{section}]\n{name} = {value!r}\n"))
    msg = str(exc.value)
    assert f"{section}.{name}" in msg and needle in msg and "cannot be set" in msg
    default = getattr(getattr(DEFAULTS, section), name)
    assert f"{default!r}" in msg
    # the default itself is accepted (a TOML written by bws params --toml reads back)
    assert load_params(_write(tmp_path, f"[{section}]\n{name} = {default!r}\n")) == ParamSet()


def test_every_section_round_trips_through_its_toml(tmp_path):
    p = load_params(_write(tmp_path, "[suite]\nforce_bound_fraction = 0.02\n"
                                     "[multibody]\nscrew_solref = [0.004, 1.0]\n"))
    assert p.suite.force_bound_fraction == 0.02 and p.multibody.screw_solref == (0.004, 1.0)
    text = p.to_toml()
    for section in ("[suite]", "[run]", "[design_targets]"):
        assert section in text
    assert load_params(_write(tmp_path, text)) == p


def test_the_model_takes_gravity_solref_and_the_torso_from_multibody():
    p = ParamSet().replace({"multibody": {
        "gravity_m_per_s2": 9.5, "screw_solref": (0.004, 0.9), "torso_com_below_m": 0.3,
        "torso_inertia_kgm2": (4.0, 4.0, 2.0)}})
    m = build_model(p, options=ModelOptions(compliant=True))
    assert tuple(m.opt.gravity) == (0.0, 0.0, -9.5)
    assert tuple(m.eq_solref[m.equality("ball_screw").id]) == (0.004, 0.9)
    torso = m.body("torso")
    assert torso.ipos[2] == -0.3 and tuple(torso.inertia) == (4.0, 4.0, 2.0)


def test_the_fall_arrest_weight_uses_the_models_gravity():
    p = ParamSet().replace({"multibody": {"gravity_m_per_s2": 9.0}})
    c = FallArrestController(p, 1.0 / 2000.0)
    assert c._weight_n == p.safety.patient_mass_kg * 9.0
