"""Tests that the 3D scene a RunLogger builds in a thread of its own from open() on
(scene=True) gives the very file of a logger handed the scene built first, and that a
scene that cannot be built is a clear error, recorded in a file that still closes readably."""

from __future__ import annotations

import numpy as np
import pytest

from bws_mj import mcap as M
from bws_mj.errors import McapError
from bws_mj.mcap import scene3d
from bws_mj.params import ParamSet
from bws_mj.scenarios import Scenario
from bws_mj.signals import LOG_COLUMNS

PARAMS = ParamSet()
SHORT = Scenario("constant", "full", 0.5)


def _rows(n: int, t0: float = 0.0) -> np.ndarray:
    """Returns n rows 1 ms apart from t0 [s], with a pose that moves (the scene draws it)."""
    rows = np.zeros((n, len(LOG_COLUMNS)))
    t = t0 + np.arange(n) * 1e-3
    rows[:, 0] = t
    for j, c in enumerate(LOG_COLUMNS[1:], start=1):
        rows[:, j] = np.sin(t * (j + 1)) * (0.02 if c.endswith("_m") else 1.0)
    rows[:, LOG_COLUMNS.index("force_N")] = 300.0 + 50.0 * np.sin(7.0 * t)
    rows[:, LOG_COLUMNS.index("force_ref_N")] = 300.0
    return rows


def _log(path, scene, batches, *, render: bool = False) -> None:
    with M.RunLogger(path, params=PARAMS, scenario=SHORT, controller="model-based",
                     plant="lumped", argv=["bws", "test"], scene=scene, run_id="r1",
                     hold_rows=render) as lg:
        if render:
            lg.log_camera("free", width=64, height=48)
        for rows in batches:
            lg.on_rows(rows)
        if render:
            lg.log_video_frame(0.1, b"\x00\x00\x00\x01frame")
        lg.finish({"ended": "completed", "simulated_s": float(batches[-1][-1, 0])})


@pytest.mark.parametrize("render", [False, True], ids=["simulate", "render"])
def test_scene_built_in_its_thread_gives_the_file_of_one_built_first(tmp_path, monkeypatch,
                                                                     render):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")  # no wall times in the metadata
    monkeypatch.setattr(M.writer, "FLUSH_INTERVAL_S", 1e9)  # chunks not by wall time
    batches = [_rows(250), _rows(250, 0.25)]
    _log(tmp_path / "first.mcap", scene3d.DeviceScene(PARAMS), batches, render=render)
    _log(tmp_path / "thread.mcap", True, batches, render=render)
    first = (tmp_path / "first.mcap").read_bytes()
    assert (tmp_path / "thread.mcap").read_bytes() == first
    info = M.read_info(tmp_path / "thread.mcap")
    assert info.channel(M.TOPIC_TRANSFORMS).message_count >= 30
    assert "scene.xml" in {a.name for a in _attachments(tmp_path / "thread.mcap")}


def _attachments(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return list(make_reader(f).iter_attachments())


def test_scene_property_waits_for_the_thread(tmp_path):
    with M.RunLogger(tmp_path / "s.mcap", params=PARAMS, scenario=SHORT, controller="model-based",
                     plant="lumped", argv=[], scene=True) as lg:
        assert isinstance(lg.scene, scene3d.DeviceScene)
        lg.finish({"ended": "completed", "simulated_s": 0.0})
    assert M.read_info(tmp_path / "s.mcap").channel(M.TOPIC_SCENE).message_count == 1


class _Broken(scene3d.DeviceScene):
    def __init__(self, *a, **k):
        raise ValueError("no such mesh")


def test_a_scene_that_cannot_be_built_is_a_clear_error_in_a_readable_file(tmp_path,
                                                                          monkeypatch):
    monkeypatch.setattr(scene3d, "DeviceScene", _Broken)
    path = tmp_path / "broken.mcap"
    lg = M.RunLogger(path, params=PARAMS, scenario=SHORT, controller="model-based",
                     plant="lumped", argv=[], scene=True)
    with pytest.raises(McapError, match="3D scene .* could not be built: ValueError: no such"), lg:
        lg.on_rows(_rows(10))
    info = M.read_info(path)
    assert info.complete and info.ended == "error"
    assert "could not be built" in info.metadata["bws.end"]["message"]
    assert M.TOPIC_SCENE not in {c.topic for c in info.channels}


def test_a_scene_error_is_raised_when_nothing_was_written_after_open(tmp_path, monkeypatch):
    monkeypatch.setattr(scene3d, "DeviceScene", _Broken)
    path = tmp_path / "broken.mcap"
    with pytest.raises(McapError, match="could not be built"), M.RunLogger(
            path, params=PARAMS, scenario=SHORT, controller="model-based", plant="lumped",
            argv=[], scene=True):
        pass
    info = M.read_info(path)
    assert info.complete and info.ended == "error"


@pytest.mark.parametrize("effects", [{}, {"rope": "sectioned", "rope_mass": True,
                                          "compliant": True}], ids=["tendon", "sectioned"])
def test_geometry_model_is_the_scene_model_but_for_texture_pixels(effects):
    import mujoco

    from bws_mj.plants.mujoco import plant
    from bws_mj.plants.mujoco.model import GEOMETRY_TEXTURE_PX, geometry_model

    spec = plant.scene_spec(PARAMS, **effects)
    full, geo = spec.compile(), geometry_model(spec)
    assert full.ntex == geo.ntex > 0 and set(geo.tex_width) == {GEOMETRY_TEXTURE_PX}
    for name in ("body_pos", "body_quat", "body_mass", "body_inertia", "geom_type", "geom_size",
                 "geom_pos", "geom_quat", "geom_rgba", "geom_matid", "geom_group", "mat_rgba",
                 "site_pos", "cam_pos", "cam_quat", "cam_fovy", "tendon_lengthspring",
                 "tendon_width", "tendon_rgba", "wrap_type", "wrap_objid", "qpos0",
                 "jnt_qposadr"):
        np.testing.assert_array_equal(getattr(geo, name), getattr(full, name), err_msg=name)
    assert geo.stat.extent == full.stat.extent
    np.testing.assert_array_equal(geo.stat.center, full.stat.center)
    dg, df = mujoco.MjData(geo), mujoco.MjData(full)
    for d, m in ((dg, geo), (df, full)):
        plant.replay_pose(d, 1.3, 0.02, -0.03, 0.01, kinematics_only=True)
    for name in ("xpos", "xquat", "wrap_xpos", "ten_length", "cam_xpos", "cam_xmat"):
        np.testing.assert_array_equal(getattr(dg, name), getattr(df, name), err_msg=name)
    assert spec.to_xml() == plant.scene_xml(PARAMS, **effects)  # the spec keeps its textures


def test_mujoco_compiled_in_another_thread_leaves_a_mujoco_run_unchanged():
    """MuJoCo calls the process-global control callback from every compile and mj_forward,
    in any thread; the run's callback must ignore them (the logger's scene compiles while
    a run steps)."""
    import threading

    from bws_mj.loop import simulate
    from bws_mj.params import load_params
    from bws_mj.plants.mujoco import plant
    from bws_mj.runspec import RunSpec

    params = load_params("rate_1khz")
    sc = Scenario("constant", "full", 2.0)
    spec = RunSpec.of(params, sc, "force-integral", plant="mujoco", control_rate_hz=1000.0,
                      log_rate_hz=1000.0)
    alone = simulate(spec, progress=False).data
    stop = threading.Event()
    compiles = [0]

    def compile_meanwhile() -> None:
        while not stop.is_set():
            spec = plant.scene_spec(params)  # compiles (L0), and mj_forward
            spec.compile()
            compiles[0] += 1

    th = threading.Thread(target=compile_meanwhile)
    th.start()
    try:
        while compiles[0] == 0:  # compiling already when the run starts
            stop.wait(0.001)
        before = compiles[0]
        beside = simulate(spec, progress=False).data
        during = compiles[0] - before
    finally:
        stop.set()
        th.join()
    assert during >= 2
    np.testing.assert_array_equal(beside, alone)
