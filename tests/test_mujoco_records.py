"""The MuJoCo plant's named records (bws_mj.plants.mujoco.records) and the MuJoCo driver's:
every field documented and read by the compiled steps, each name tied to its field (the flat
view of the state, the addresses against the model's own name lookups), and the plant's
state arrays the live ones."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import numpy as np
import pytest

from bws_mj.loop import mujoco_driver as MD
from bws_mj.params import ParamSet
from bws_mj.plants.mujoco import kernels, records as R, rope_nodes, rope_sections
from bws_mj.plants.mujoco.model_rope import PULLEYS, ROPE_SECTION_ACTUATORS, ROPE_SPANS
from bws_mj.plants.mujoco.plant import MujocoPlant

COMPILED = "\n".join(inspect.getsource(m) for m in (kernels, rope_sections, rope_nodes, MD))


def _leaves(dtype: np.dtype) -> list[str]:
    return [p for p in R.fields(dtype) if not _field(dtype, p).names]


def _field(dtype: np.dtype, path: str) -> np.dtype:
    return R.field_dtype(dtype, path)


@pytest.mark.parametrize("dtype", [R.CONFIG, R.STATE], ids=["config", "state"])
def test_every_field_is_documented_and_read_by_the_compiled_steps(dtype):
    for path in R.fields(dtype):
        assert R.DOCS.get(path, "").strip(), f"{path} has no entry in records.DOCS"
    for path in _leaves(dtype):
        var = "pc" if dtype == R.CONFIG else "ps"
        assert re.search(rf"\b{var}\.{re.escape(path)}\b", COMPILED), f"nothing reads {path}"


def test_every_doc_names_a_field():
    names = set(R.fields(R.CONFIG)) | set(R.fields(R.STATE))
    assert set(R.DOCS) == names


def test_the_drivers_records_are_documented_and_read_by_its_callback():
    src = inspect.getsource(MD.make_callback_body)
    for dtype, var in ((MD.RUN, "run"), (MD.PLACE, "at")):
        for name in dtype.names:
            assert MD.DOCS.get(name, "").strip(), f"{name} has no entry in mujoco_driver.DOCS"
            assert re.search(rf"\b{var}\.{name}\b", src), f"the callback never reads {name}"
    assert set(MD.DOCS) == set(MD.RUN.names) | set(MD.PLACE.names)


def test_the_flat_view_puts_each_element_of_the_state_where_flat_index_says():
    """Each state element set through flat() at flat_index(path, idx) is that field's element
    and no other: the sampled-loop map perturbs the state by these indices."""
    state = R.new(R.STATE)
    flat = R.flat(state)
    seen = set()
    for path in _leaves(R.STATE):
        shape = _field(R.STATE, path).shape
        for idx in np.ndindex(*shape) if shape else [()]:
            i = R.flat_index(path, idx)
            assert i not in seen
            seen.add(i)
            flat[:] = 0.0
            flat[i] = 1.0
            rec = state[0]
            for part in path.split("."):
                rec = rec[part]
            assert rec[idx] == 1.0 if shape else rec == 1.0, path
            assert flat.sum() == 1.0
        assert R.flat_slots(path)[0] == R.flat_index(path)
    assert seen == set(range(flat.size))  # every float is one field's, each once


@pytest.mark.parametrize("opts", [{"compliant": True, "rope_damping": True},
                                  {"rope": "sectioned", "pulley_inertia": True}],
                         ids=["tendon", "sectioned"])
def test_each_address_is_the_models_own(opts):
    pl = MujocoPlant(ParamSet(), 1 / 2000, seed=5, **opts)
    m, pc = pl.model, pl.config[0]
    adr = pc["adr"]
    assert adr["q_xw"] == m.jnt_qposadr[m.joint("xw").id]
    assert adr["q_x1"] == m.jnt_qposadr[m.joint("x1").id]
    assert adr["q_motor"] == m.jnt_qposadr[m.joint("motor").id]
    assert adr["v_motor"] == m.jnt_dofadr[m.joint("motor").id]
    assert adr["rope"] == m.tendon("rope").id
    assert adr["act_servo"] == m.actuator("servo").id
    assert pc["seed"] == 5 and pc["substeps"] == pl.substeps
    if opts.get("rope") == "sectioned":
        assert pc["rope"]["on"] == 1.0 and pc["rope"]["h"] == pl.timestep_s
        assert list(adr["span"]) == [m.tendon(s).id for s in ROPE_SPANS]
        assert list(adr["act_section"]) == [m.actuator(a).id for a in ROPE_SECTION_ACTUATORS]
        for i, (_, _, hinge, motor) in enumerate(PULLEYS):
            assert adr["q_pulley"][i] == m.jnt_qposadr[m.joint(hinge).id]
            assert adr["v_pulley"][i] == m.jnt_dofadr[m.joint(hinge).id]
            assert adr["act_pulley"][i] == m.actuator(motor).id
        assert adr["act_damp"] == -1
    else:
        assert adr["q_torso"] == m.jnt_qposadr[m.joint("torso_z").id]
        assert adr["act_leg"] == m.actuator("leg").id
        assert adr["act_damp"] == m.actuator("rope_damper").id
        assert pc["rope"]["on"] == 0.0 and pc["rope"]["nseg"] == 1


def test_state_arrays_are_the_live_state_not_config_or_scratch():
    pl = MujocoPlant(ParamSet(), 1 / 2000, rope="sectioned", measurement_delay=True)
    arrays = pl.state_arrays()
    assert set(arrays) == {"state"} and arrays["state"] is pl.state
    pl.measure(np.zeros(3))
    assert arrays["state"][0]["held"] == 1.0  # the delay's held measurement is in it


def test_no_star_import_or_re_export_in_the_plant():
    """The plant's modules import what they use, by name: no ``import *``, no ``X as X``."""
    folder = Path(kernels.__file__).parent
    for path in [*folder.glob("*.py"), Path(MD.__file__)]:
        text = path.read_text()
        assert "import *" not in text, path.name
        assert not re.search(r"\b(\w+) as \1\b", text), path.name
