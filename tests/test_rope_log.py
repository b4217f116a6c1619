"""The sectioned rope's state in the time series and the MCAP (issue 16, item 5): each
section's tension (drum to harness), each pulley's angle and speed, the rope's unstretched
length; logged only for the sectioned rope, so the tendon rope's columns stay as they were."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from bws_mj.loop import BASE_COLUMNS, LOG_COLUMNS, simulate
from bws_mj.mcap import read_timeseries as read_mcap
from bws_mj.params import load_params
from bws_mj.plants.mujoco.model import PULLEYS, ROPE_SECTIONS
from bws_mj.plants.mujoco.plant import MujocoPlant
from bws_mj.results import read_timeseries
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from bws_mj.signals import (
    PLANT_STATE,
    PULLEY_NAMES,
    ROPE_SECTION_NAMES,
    STATE_ROW_COLUMNS,
    log_columns,
)

#: A shipped set that stays stable on turning pulleys (docs/rope_model.md, "Sectioned rope").
G = load_params("rate_2khz_delay_robust")
CTL = "force-integral"
RATE = 2000.0
SC = Scenario("sigmoid", "full", 0.3)
PULLEY_OPTS = {"rope": "sectioned", "pulley_inertia": True}
TENSIONS = tuple(f"rope_tension_{s}_N" for s in ROPE_SECTIONS)


class PythonPath:
    """A sectioned MujocoPlant without kernels (the loop's Python driver), whose extras are
    put together here from the plant's own accessors, not by the compiled rope_state."""

    name = "mujoco"

    def __init__(self, plant: MujocoPlant):
        self.plant = plant
        self.log_signals = plant.log_signals
        m = plant.model
        self.hinges = [(m.jnt_qposadr[m.joint(h).id], m.jnt_dofadr[m.joint(h).id])
                       for _, _, h, _ in PULLEYS]

    def reset(self, zp0):
        self.plant.reset(zp0)

    def measure(self, zp):
        return self.plant.measure(zp)

    def advance(self, u, z0, z1):
        self.plant.advance(u, z0, z1)

    def extras(self):
        pl, d = self.plant, self.plant.data
        pulleys = [v for q, dof in self.hinges for v in (d.qpos[q], d.qvel[dof])]
        return np.array([*pl.extras()[:4], *pl.section_tensions_n(), *pulleys, pl.config[0]["l0"]])


def test_names_match_the_model_and_the_tendon_rope_logs_nothing_new():
    assert ROPE_SECTION_NAMES == ROPE_SECTIONS
    assert tuple(f"pulley_{p}" for p in PULLEY_NAMES) == tuple(g for g, *_ in PULLEYS)
    assert STATE_ROW_COLUMNS == LOG_COLUMNS + PLANT_STATE
    assert log_columns(False) == BASE_COLUMNS and log_columns(True) == LOG_COLUMNS
    assert MujocoPlant.log_signals_for() == ()
    assert MujocoPlant.log_signals_for(rope="sectioned", seed=3) == TENSIONS + ("rope_unstretched_length_m",)
    assert MujocoPlant.log_signals_for(rope="sectioned", capstan_slip=True) == PLANT_STATE
    with pytest.raises(KeyError, match="unknown plant signal"):
        log_columns(False, ("rope_tension_N",))
    for plant in ("mujoco", "lumped"):
        r = simulate(
            RunSpec.of(G, Scenario("constant", "none", 0.01), CTL, plant=plant,
                       control_rate_hz=RATE),
            progress=False,
        )
        assert r.columns == BASE_COLUMNS and r.data.shape[1] == len(BASE_COLUMNS)


def test_compiled_rope_columns_equal_the_plants_own_state():
    runs = [simulate(RunSpec.of(G, SC, CTL, plant=pl, control_rate_hz=RATE), progress=False)
            for pl in (MujocoPlant(G, 1 / RATE, **PULLEY_OPTS),
                       PythonPath(MujocoPlant(G, 1 / RATE, **PULLEY_OPTS)))]
    fast, slow = runs
    assert fast.metrics["ended"] == slow.metrics["ended"] == "completed"
    assert fast.columns == slow.columns == BASE_COLUMNS + PLANT_STATE
    n = len(BASE_COLUMNS)
    np.testing.assert_array_equal(fast.data[:, :n + 7], slow.data[:, :n + 7])
    np.testing.assert_allclose(fast.data[:, n + 7], slow.data[:, n + 7], rtol=1e-14)
    np.testing.assert_array_equal(fast["rope_tension_fixed_harness_N"], fast["force_N"])
    # The pulleys turn and the sections' tensions differ (pulley inertia between them).
    assert np.ptp(fast["pulley_fixed_angle_rad"]) > 1e-3
    assert np.max(np.abs(fast["rope_tension_drum_moving_N"] - fast["force_N"])) > 0.01
    # No slip, no permanent elongation: the unstretched length is L0 throughout.
    l0 = MujocoPlant(G, 1 / RATE, **PULLEY_OPTS).config[0]["l0"]
    np.testing.assert_allclose(fast["rope_unstretched_length_m"], l0, rtol=1e-14)


def test_unstretched_length_grows_with_permanent_elongation():
    pl = MujocoPlant(G, 1 / RATE, rope="sectioned", permanent_elongation=True)
    r = simulate(RunSpec.of(G, SC, CTL, plant=pl, control_rate_hz=RATE), progress=False)
    assert r.columns == BASE_COLUMNS + TENSIONS + ("rope_unstretched_length_m",)
    lu = r["rope_unstretched_length_m"]
    assert lu[0] == pytest.approx(pl.config[0]["l0"], rel=1e-15)
    assert np.all(np.diff(lu) >= 0.0) and lu[-1] > lu[0]
    pc, ps = pl.config[0], pl.state[0]  # the last row is the last period's state before its advance
    want = sum(pc["rope"]["lu"][i] * (1.0 + pc["rope"]["perm"] * ps["t_hist"][i]) for i in range(3))
    assert lu[-1] == pytest.approx(want, rel=1e-6)
    t = r["rope_tension_drum_moving_N"]
    np.testing.assert_array_equal(t, r["rope_tension_moving_fixed_N"])  # massless pulleys
    np.testing.assert_array_equal(t, r["force_N"])


def test_csv_and_mcap_carry_the_rope_state(tmp_path):
    r = run_and_save(
        RunSpec.of(load_params("adaptive_2khz"), SC, "adaptive-force-integral", plant="mujoco",
                   control_rate_hz=RATE, plant_options=dict(PULLEY_OPTS), viz_rate_hz=50.0),
        out=tmp_path / "run", progress=False,
    )
    assert r.metrics["ended"] == "completed"
    assert r.columns == LOG_COLUMNS + PLANT_STATE
    csv = read_timeseries(tmp_path / "run" / "timeseries.csv")
    assert tuple(csv) == r.columns
    back = read_mcap(tmp_path / "run" / "run.mcap")
    assert back.columns == r.columns
    np.testing.assert_array_equal(back.data, r.data)
    from mcap.reader import make_reader

    with open(tmp_path / "run" / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {ch.topic: json.loads(summary.schemas[ch.schema_id].data)
                   for ch in summary.channels.values()}
        rope = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/bws/rope"])]
    schema = schemas["/bws/rope"]
    assert schema["title"] == "bws.Rope"
    assert set(schema["properties"]) == {"timestamp", *PLANT_STATE}
    for c in PLANT_STATE:
        assert "[" in schema["properties"][c]["description"]  # a unit
    assert len(rope) == r.data.shape[0]
    check = jsonschema.Draft7Validator(schema)
    for msg in rope:
        assert set(msg) == {"timestamp", *PLANT_STATE}  # every field there, none null
        assert list(check.iter_errors(msg)) == []


def test_tendon_run_files_have_no_rope_channel(tmp_path):
    r = run_and_save(
        RunSpec.of(G, Scenario("constant", "none", 0.05), CTL, plant="mujoco", control_rate_hz=RATE,
                   viz_rate_hz=50.0),
        out=tmp_path / "run", progress=False,
    )
    assert tuple(read_timeseries(tmp_path / "run" / "timeseries.csv")) == BASE_COLUMNS == r.columns
    from mcap.reader import make_reader

    with open(tmp_path / "run" / "run.mcap", "rb") as f:
        topics = {ch.topic for ch in make_reader(f).get_summary().channels.values()}
    assert "/bws/rope" not in topics and "/bws/state" in topics
