"""Tests that a run reviews in Foxglove after any seek: the device is there at 20 random
times of a plain run's and a render's file (Foxglove's seek rule: the latest message of
every topic before the time), and in a clip of the file; the sectioned rope's sections are
coloured by their logged tensions; the pulleys turn with their logged angles (quaternion
order included, against MuJoCo's xquat); the timeline is the run's creation time plus
simulated time (simulated time alone when reproducible)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bws_mj import cli, mcap as M
from bws_mj.params import load_params
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from bws_mj.signals import PULLEY_NAMES, ROPE_SECTION_NAMES

#: A shipped set that stays stable on turning pulleys (as tests/test_rope_log.py).
G = load_params("rate_2khz_delay_robust").replace({"review": {"geometry_period_s": 0.2}})
EFFECTS = {"rope": "sectioned", "pulley_inertia": True}


def _messages(path: Path) -> list[tuple[str, int, dict]]:
    """Returns [(topic, log time, message)] in log-time order (file order)."""
    return [(tp, t, m) for tp, t, m in M.iter_messages(path) if isinstance(m, dict)]


def _latest_before(msgs, t_ns: int) -> dict[str, dict]:
    """Foxglove's seek rule: the latest message of every topic at or before t_ns."""
    out: dict[str, dict] = {}
    for tp, t, m in msgs:
        if t > t_ns:
            break
        out[tp] = m
    return out


def _visual_bodies(path: Path) -> set[str]:
    """Returns the bodies of the attached MJCF that have a visual geom (their own oracle)."""
    import mujoco
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        xml = next(a.data for a in make_reader(f).iter_attachments() if a.name == "scene.xml")
    m = mujoco.MjModel.from_xml_string(xml.decode())
    out = set()
    for g in range(m.ngeom):
        rgba = m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g]
        if m.geom_group[g] <= 2 and rgba[3] > 0:
            out.add(m.body(m.geom_bodyid[g]).name or "world")
    return out


def _assert_device_there(state: dict[str, dict], bodies: set[str], where: str) -> None:
    geometry = state.get(M.TOPIC_SCENE)
    assert geometry is not None, f"{where}: no geometry"
    have = {e["frame_id"] for e in geometry["entities"] if e["id"].startswith("geoms/")}
    assert bodies <= have, f"{where}: missing {sorted(bodies - have)}"
    posed = {tf["child_frame_id"] for tf in state[M.TOPIC_TRANSFORMS]["transforms"]}
    assert bodies - {"world"} <= posed, f"{where}: not posed {sorted(bodies - posed)}"
    assert any(e["id"].startswith("tendon/rope") for e in state[M.TOPIC_TENDONS]["entities"])


@pytest.fixture(scope="module")
def sectioned(tmp_path_factory):
    """Returns (run.mcap, result) of a 0.7 s MuJoCo run of the sectioned rope on turning
    pulleys (sigmoid reference, 2 kHz, the 3D scene at 100 Hz)."""
    out = tmp_path_factory.mktemp("review") / "run"
    r = run_and_save(
        RunSpec.of(G, Scenario("sigmoid", "full", 0.7), "force-integral", plant="mujoco",
                   control_rate_hz=2000.0, plant_options=EFFECTS, viz_rate_hz=100.0),
        out=out, progress=False,
    )
    assert r.metrics["ended"] == "completed"
    return out / "run.mcap", r


def _seek_times(msgs, rng, n=20):
    t0, t1 = msgs[0][1], msgs[-1][1]
    return sorted(int(v) for v in rng.integers(t0, t1 + 1, n))


def test_the_device_survives_a_seek_to_20_random_times_of_a_run(sectioned):
    path, _ = sectioned
    msgs = _messages(path)
    bodies = _visual_bodies(path)
    assert {"frame", "trolley1", "trolley2", "rotor", "torso", "pulley_moving_wheel"} <= bodies
    first_tf = next(t for tp, t, _ in msgs if tp == M.TOPIC_TRANSFORMS)
    for t in _seek_times(msgs, np.random.default_rng(7)):
        _assert_device_there(_latest_before(msgs, max(t, first_tf)), bodies, f"seek to {t}")
    # The geometry comes again every review.geometry_period_s (0.2 s here), so a clip of the
    # file (messages from t on only, as `mcap filter --start` cuts) holds it as well.
    zero = M.read_info(path).log_time_zero_ns
    geom = [t - zero for tp, t, _ in msgs if tp == M.TOPIC_SCENE]
    assert np.allclose(geom, np.arange(0.0, 0.7, 0.2) * 1e9, atol=0.6e6)  # within a row
    start = zero + 310_000_000
    clip = [x for x in msgs if x[1] >= start]
    _assert_device_there(_latest_before(clip, start + 200_000_000), bodies, "clip")


@pytest.mark.render
def test_the_device_survives_a_seek_to_20_random_times_of_a_render(tmp_path):
    import ctypes.util

    if ctypes.util.find_library("EGL") is None and ctypes.util.find_library("OSMesa") is None:
        pytest.skip("no OpenGL backend (libEGL or libOSMesa)")
    toml = tmp_path / "p.toml"
    toml.write_text("[review]\ngeometry_period_s = 0.25\n")
    out = tmp_path / "v.mp4"
    assert cli.main(["render", "--plant", "mujoco", "--duration", "0.6", "--width", "96",
                     "--height", "72", "--fps", "10", "--params", str(toml),
                     "--out", str(out)]) == 0
    from bws_mj.render.settings import sidecar_dir

    path = sidecar_dir(out) / "run.mcap"
    msgs = _messages(path)
    assert any(tp == M.TOPIC_VIDEO for tp, _, _ in msgs)
    bodies = _visual_bodies(path)
    first_tf = next(t for tp, t, _ in msgs if tp == M.TOPIC_TRANSFORMS)
    for t in _seek_times(msgs, np.random.default_rng(11)):
        state = _latest_before(msgs, max(t, first_tf))
        _assert_device_there(state, bodies, f"seek to {t}")
        assert M.TOPIC_CAMERA_INFO in state


def test_sections_are_coloured_by_their_logged_tensions_at_three_instants(sectioned):
    path, r = sectioned
    zero = M.read_info(path).log_time_zero_ns
    lines = [(t - zero, m) for tp, t, m in _messages(path) if tp == M.TOPIC_TENDONS]
    t_s = r.column("t_s")
    slack, red = G.safety.slack_force_n, G.review.tension_red_n
    grey = np.array([0.55, 0.55, 0.55, 1.0])
    yellow, full = np.array([1.0, 0.85, 0.1, 1.0]), np.array([0.85, 0.0, 0.0, 1.0])
    seen = []
    for ns, m in (lines[5], lines[len(lines) // 2], lines[-1]):
        row = int(np.argmin(np.abs(t_s - ns / 1e9)))
        assert abs(t_s[row] - ns / 1e9) < 1e-9
        ents = {e["id"]: e for e in m["entities"]}
        assert "tendon/rope" not in ents  # the sections are drawn, not the whole path
        for s in ROPE_SECTION_NAMES:
            tension = r.column(f"rope_tension_{s}_N")[row]
            want = grey if not tension > slack else (
                yellow + min(max((tension - slack) / (red - slack), 0.0), 1.0) * (full - yellow))
            got = [ents[f"tendon/rope_{s}"]["lines"][0]["color"][k] for k in "rgba"]
            np.testing.assert_allclose(got, want, atol=1e-12)
            seen.append(tension)
        label = ents["labels/harness"]["texts"][0]["text"]
        assert f"{r.column('force_N')[row]:.1f} N" in label
        assert f"{1e3 * r.column('torso_z_m')[row]:+.1f} mm" in label
    assert len({round(v, 3) for v in seen}) > 3  # tensions (and colours) that differ


def test_pulleys_turn_with_their_logged_angles_as_mujoco_poses_them(sectioned):
    import mujoco

    from bws_mj.plants.mujoco.plant import scene_model

    path, r = sectioned
    zero = M.read_info(path).log_time_zero_ns
    model = scene_model(G, **EFFECTS)
    data = mujoco.MjData(model)
    t_s = r.column("t_s")
    tfs = [(t - zero, m) for tp, t, m in _messages(path) if tp == M.TOPIC_TRANSFORMS]
    turned = 0.0
    for ns, m in tfs[::7]:
        row = int(np.argmin(np.abs(t_s - ns / 1e9)))
        poses = {tf["child_frame_id"]: tf for tf in m["transforms"]}
        for p in PULLEY_NAMES:
            a = float(r.column(f"pulley_{p}_angle_rad")[row])
            q = poses[f"pulley_{p}_wheel"]["rotation"]
            # The wheels' parents (trolley 2, the frame) do not rotate: a turn about y.
            np.testing.assert_allclose([q["x"], q["y"], q["z"], q["w"]],
                                       [0.0, math.sin(a / 2), 0.0, math.cos(a / 2)], atol=1e-12)
            data.qpos[model.jnt_qposadr[model.joint(f"pulley_{p}_turn").id]] = a
            turned = max(turned, abs(a))
        mujoco.mj_kinematics(model, data)
        for p in PULLEY_NAMES:
            q = poses[f"pulley_{p}_wheel"]["rotation"]
            w, x, y, z = data.xquat[model.body(f"pulley_{p}_wheel").id]
            np.testing.assert_allclose([q["w"], q["x"], q["y"], q["z"]], [w, x, y, z],
                                       atol=1e-12)
    assert turned > 1e-3  # the pulleys did turn


def test_the_timeline_is_creation_time_plus_simulated_time(sectioned, tmp_path, monkeypatch):
    path, _r = sectioned
    info = M.read_info(path)
    zero = info.log_time_zero_ns
    from datetime import datetime

    created = datetime.fromisoformat(info.metadata["bws.run"]["created_utc"]).timestamp()
    assert abs(zero / 1e9 - created) < 2.0 and zero > 1.6e18  # a real date, not 1970
    assert info.start_ns == zero and info.simulated_s(info.end_ns) == pytest.approx(0.7)
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    p2 = tmp_path / "r.mcap"
    with M.RunLogger(p2, params=G, scenario=Scenario("constant", "full", 0.1),
                     controller="model-based", plant="lumped", argv=[]) as lg:
        lg.on_rows(np.zeros((1, len(lg.row_columns))))
        lg.finish({"ended": "completed", "simulated_s": 0.0})
    assert M.read_info(p2).log_time_zero_ns == 0 and M.read_info(p2).start_ns == 0


# -- the layout fitted to a run ----------------------------------------------------------------
def _panels(node):
    return [node] if isinstance(node, str) else _panels(node["first"]) + _panels(node["second"])


def _check_fitted(layout: dict, msgs) -> None:
    """Every panel's topic has messages and every plot path's field is in one of them."""
    from bws_mj.mcap.layout import panel_topics

    seen: dict[str, set[str]] = {}
    for tp, _, m in msgs:
        seen.setdefault(tp, set()).update(m)
    assert sorted(_panels(layout["layout"])) == sorted(layout["configById"])
    for panel, cfg in layout["configById"].items():
        for topic in panel_topics(panel, cfg):
            assert topic in seen, (panel, topic)
        for p in cfg.get("paths", []):
            topic, field = p["value"].rsplit(".", 1)
            assert field in seen[topic], (panel, p["value"])
        for topic in cfg.get("topics", {}):
            assert topic in seen, (panel, topic)


def test_bws_layout_fits_the_layout_to_a_sectioned_run(sectioned, tmp_path, capsys):
    path, _ = sectioned
    out = tmp_path / "fit.json"
    assert cli.main(["layout", str(path.parent), "--out", str(out)]) == 0
    layout = json.loads(out.read_text())
    panels = set(layout["configById"])
    assert {"3D!bws3d", "RosOut!events", "Table!metrics", "Table!running", "Plot!trolleys",
            "Plot!torso", "Plot!s_a", "Plot!s_p", "Plot!tensions"} <= panels
    assert "Plot!estimates" not in panels and "Image!video" not in panels  # not adaptive
    assert "yellow -> red at 600 N" in layout["configById"]["Plot!tensions"]["title"]
    _check_fitted(layout, _messages(path))
    attached = _attached_layout(path)
    assert set(attached["configById"]) == panels  # what the writer knew at open is what it holds


def _attached_layout(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        att = next(a for a in make_reader(f).iter_attachments() if a.name == "bws-review.json")
    return json.loads(att.data)


def test_the_fitted_layout_of_a_lumped_adaptive_run_has_its_estimates_and_no_tensions(tmp_path):
    from bws_mj.params import ParamSet

    r = run_and_save(
        RunSpec.of(ParamSet(), Scenario("constant", "full", 0.3), "adaptive", plant="lumped"),
        out=tmp_path / "a", progress=False,
    )
    assert r.metrics["ended"] == "completed"
    path = tmp_path / "a" / "run.mcap"
    assert cli.main(["layout", str(path), "--out", str(tmp_path / "l.json")]) == 0
    layout = json.loads((tmp_path / "l.json").read_text())
    assert "Plot!estimates" in layout["configById"] and "Plot!tensions" not in layout["configById"]
    _check_fitted(layout, _messages(path))
    assert _attached_layout(path) == layout


def test_the_shipped_layout_is_every_panel():
    from bws_mj.mcap.layout import full_layout
    from bws_mj.mcap.scene3d import tension_scale_text
    from bws_mj.params import ParamSet

    shipped = json.loads(M.layout_text())
    assert shipped == full_layout(scale=tension_scale_text(ParamSet()))
    assert sorted(_panels(shipped["layout"])) == sorted(shipped["configById"])


@pytest.mark.parametrize("what", ["missing", "empty-dir", "not-mcap"])
def test_bws_layout_refuses_a_bad_run_with_exit_2(tmp_path, capsys, what):
    run = {"missing": tmp_path / "nope.mcap", "empty-dir": tmp_path,
           "not-mcap": tmp_path / "x.mcap"}[what]
    if what == "not-mcap":
        run.write_text("not an MCAP file")
    assert cli.main(["layout", str(run), "--out", str(tmp_path / "l.json")]) == 2
    err = capsys.readouterr().err
    assert "valid" in err and "Traceback" not in err
    assert not (tmp_path / "l.json").exists()
