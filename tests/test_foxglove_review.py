"""Tests that a run opens in Foxglove as a review: the device in 3D, the layout, sound files.

Runs saved by ``run_and_save`` (MuJoCo and lumped) and one short render: every message
of every channel is accepted by the channel's own schema, every foxglove.* message by the
official schema (the fixed copy in ``tests/fixtures/foxglove/``), the metrics declare each
field they carry, the file is in log-time order with data and summary CRCs, the scene
covers every visual geom of the compiled model, the frame tree is connected and holds every
frame_id used, and the layout, parameters and MJCF are attached.
"""

from __future__ import annotations

import itertools
import json
import struct
import zlib
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from bws_mj import cli, mcap as M
from bws_mj.params import ParamSet, load_params
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

PARAMS = ParamSet()
FIXTURES = Path(__file__).parent / "fixtures" / "foxglove"
OFFICIAL = {
    f"foxglove.{p.stem}": json.loads(p.read_text()) for p in FIXTURES.glob("*.json")
}


def _read(path: Path):
    """Returns (summary, [(topic, schema name, log time, message)] in file order, attachments)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [
            (ch.topic, sc.name if sc else "", m.log_time, json.loads(m.data))
            for sc, ch, m in reader.iter_messages(log_time_order=False)
        ]
        attachments = {a.name: a for a in reader.iter_attachments()}
    return summary, msgs, attachments


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Returns {name: run.mcap}: a MuJoCo (model-based) and a lumped (adaptive) run, 0.4 s."""
    root = tmp_path_factory.mktemp("review")
    out = {}
    for plant, ctl in (("mujoco", "model-based"), ("lumped", "adaptive")):
        r = run_and_save(
            RunSpec.of(PARAMS, Scenario("sigmoid", "full", 0.4), ctl, plant=plant,
                       viz_rate_hz=50.0),
            out=root / plant, progress=False,
        )
        assert r.metrics["ended"] == "completed"
        out[plant] = root / plant / "run.mcap"
    return out


@pytest.fixture(scope="module", params=["mujoco", "lumped"])
def run(request, runs):
    path = runs[request.param]
    return path, *_read(path)


def test_every_message_is_accepted_by_its_channels_schema(run):
    _, summary, msgs, _ = run
    validators = {
        ch.topic: jsonschema.Draft7Validator(json.loads(summary.schemas[ch.schema_id].data))
        for ch in summary.channels.values()
    }
    assert {M.TOPIC_SCENE, M.TOPIC_TRANSFORMS, M.TOPIC_METRICS} <= set(validators)
    for topic, _, t, msg in msgs:
        errors = [e.message for e in validators[topic].iter_errors(msg)]
        assert errors == [], (topic, t, errors[:3])


def test_every_foxglove_message_validates_against_the_official_schema(run):
    _, _, msgs, _ = run
    seen = set()
    for topic, name, t, msg in msgs:
        if name.startswith("foxglove."):
            seen.add(name)
            errors = [e.message for e in jsonschema.Draft7Validator(OFFICIAL[name]).iter_errors(msg)]
            assert errors == [], (topic, t, errors[:3])
    assert seen == {"foxglove.SceneUpdate", "foxglove.FrameTransforms", "foxglove.Log"}


def _declared(value, schema, path="$"):
    """Returns the keys of value (at every depth of objects) that schema does not declare."""
    out = []
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for k, v in value.items():
            if k not in props:
                out.append(f"{path}.{k}")
            else:
                out += _declared(v, props[k], f"{path}.{k}")
    return out


def test_the_metrics_and_series_declare_every_field_and_carry_no_null(run):
    _, summary, msgs, _ = run
    schemas = {ch.topic: json.loads(summary.schemas[ch.schema_id].data)
               for ch in summary.channels.values()}
    for topic, name, _, msg in msgs:
        if name.startswith("bws."):
            assert _declared(msg, schemas[topic]) == [], topic
            assert "null" not in json.dumps(msg), topic
    (metrics,) = [m for tp, _, _, m in msgs if tp == M.TOPIC_METRICS]
    # A 0.4 s run ends before the evaluation window: its window metrics are left out.
    assert metrics["window_empty"] is True and "max_force_error_N" not in metrics
    assert "left out" in schemas[M.TOPIC_METRICS]["properties"]["max_force_error_N"]["description"]


def test_the_file_is_in_log_time_order_with_disjoint_chunks(run):
    _, summary, msgs, _ = run
    times = [t for _, _, t, _ in msgs]
    assert times == sorted(times)
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    for a, b in itertools.pairwise(chunks):
        assert a.message_end_time <= b.message_start_time


def test_data_and_summary_crcs_are_written_and_right(run):
    from mcap.records import DataEnd, Footer
    from mcap.stream_reader import StreamReader

    path = run[0]
    data = path.read_bytes()
    with open(path, "rb") as fh:
        recs = list(StreamReader(fh, emit_chunks=True, validate_crcs=True).records)
    (end,) = [r for r in recs if isinstance(r, DataEnd)]
    (footer,) = [r for r in recs if isinstance(r, Footer)]
    assert end.data_section_crc != 0 and footer.summary_crc != 0
    # DataEnd: opcode 0x0f, length 4, the CRC-32 of every byte before it.
    at = data.rindex(b"\x0f" + struct.pack("<Q", 4) + struct.pack("<I", end.data_section_crc))
    assert zlib.crc32(data[:at]) == end.data_section_crc
    start = footer.summary_start
    assert zlib.crc32(data[start : len(data) - 8 - 4]) == footer.summary_crc  # to the CRC


def _scene_model():
    from bws_mj.plants.mujoco.plant import scene_model

    return scene_model(PARAMS)


def test_the_scene_holds_every_visual_geom_frame_locked_to_its_body(run):
    import mujoco

    _, _, msgs, _ = run
    model = _scene_model()
    geometry = next(m for tp, _, _, m in msgs if tp == M.TOPIC_SCENE)  # the first: at t = 0
    ents = {e["frame_id"]: e for e in geometry["entities"] if e["id"].startswith("geoms/")}
    G = mujoco.mjtGeom
    want: dict[str, dict[str, int]] = {}
    for g in range(model.ngeom):
        body = model.body(model.geom_bodyid[g]).name or "world"
        n = want.setdefault(body, {"cubes": 0, "spheres": 0, "cylinders": 0})
        kind = int(model.geom_type[g])
        if kind in (G.mjGEOM_BOX, G.mjGEOM_PLANE):
            n["cubes"] += 1
        elif kind in (G.mjGEOM_SPHERE, G.mjGEOM_ELLIPSOID):
            n["spheres"] += 1
        elif kind == G.mjGEOM_CYLINDER:
            n["cylinders"] += 1
        elif kind == G.mjGEOM_CAPSULE:  # a cylinder and two spheres
            n["cylinders"] += 1
            n["spheres"] += 2
        else:  # pragma: no cover - the model has no meshes
            pytest.fail(f"geom {g} of type {kind} is not drawn")
    assert {b: {k: len(e[k]) for k in want[b]} for b, e in ents.items()} == want
    assert all(e["frame_locked"] for e in ents.values())
    # Colours are the materials' (the trunk's blue, not the geom default grey).
    trunk = model.geom("torso_trunk")
    rgba = model.mat_rgba[trunk.matid[0]]
    cyl = ents["torso"]["cylinders"]
    assert any(np.allclose([c["color"][k] for k in "rgba"], rgba) for c in cyl)


def test_rope_and_springs_are_line_strips_that_move_and_the_rope_is_grey_when_slack(run):
    _, _, msgs, _ = run
    ropes = [e["lines"][0] for tp, _, _, m in msgs if tp == M.TOPIC_TENDONS
             for e in m["entities"] if e["id"] == "tendon/rope"]
    springs = [e for tp, _, _, m in msgs if tp == M.TOPIC_TENDONS
               for e in m["entities"] if e["id"].startswith("tendon/spring")]
    assert len(ropes) >= 0.4 * 50 and springs
    assert all(r["type"] == 0 and len(r["points"]) >= 2 for r in ropes)  # LINE_STRIP
    pts = np.array([[p["z"] for p in r["points"]] for r in ropes])
    assert np.ptp(pts, axis=0).max() > 1e-4  # the torso end moves with the sigmoid motion
    from bws_mj.mcap.scene3d import DeviceScene

    scene = DeviceScene(PARAMS)
    slack = PARAMS.safety.slack_force_n
    assert scene.rope_rgba(slack) == scene.rope_rgba(float("nan")) == (0.55, 0.55, 0.55, 1.0)
    low, high = scene.rope_rgba(slack + 1.0), scene.rope_rgba(PARAMS.review.tension_red_n)
    assert low[1] > 0.8 and high[1] < 0.1 and high[0] > 0.8  # yellow when taut, red at the limit
    assert scene.rope_rgba(1e4) == high


def test_transforms_come_at_the_viz_rate_for_every_moving_body(run):
    _, _, msgs, _ = run
    tfs = [(t, m["transforms"]) for tp, _, t, m in msgs if tp == M.TOPIC_TRANSFORMS]
    assert len(tfs) == 20  # 0.4 s at 50 Hz: instants 0 ... 19
    assert np.allclose(np.diff([t for t, _ in tfs]), 20e6, atol=1.1e6)  # within a row (1 ms)
    moving = {"rotor", "trolley1", "trolley2", "torso"}
    assert moving <= {tf["child_frame_id"] for tf in tfs[0][1]}


def _tree(msgs):
    parent = {}
    for tp, _, _, m in msgs:
        if tp == M.TOPIC_TRANSFORMS:
            for tf in m["transforms"]:
                parent[tf["child_frame_id"]] = tf["parent_frame_id"]
    return parent


def _frame_ids(msgs):
    used = set()
    for tp, name, _, m in msgs:
        if tp in (M.TOPIC_SCENE, M.TOPIC_TENDONS):
            used |= {e["frame_id"] for e in m["entities"]}
        elif name in ("foxglove.CompressedVideo", "foxglove.CameraCalibration"):
            used.add(m["frame_id"])
    return used


def test_the_frame_tree_is_connected_and_holds_every_frame_id_used(run):
    _, _, msgs, _ = run
    parent = _tree(msgs)
    for frame in parent:  # every frame reaches the root, world
        seen = set()
        while frame != "world":
            assert frame not in seen, f"cycle at {frame}"
            seen.add(frame)
            frame = parent[frame]
    assert _frame_ids(msgs) <= set(parent) | {"world"}


def test_layout_parameters_and_mjcf_are_attached(run):
    import mujoco

    path, _, _, attachments = run
    assert set(attachments) == {"bws-review.json", "parameters.toml", "scene.xml"}
    attached = json.loads(attachments["bws-review.json"].data)  # fitted to the run's channels
    full = json.loads(M.layout_text())
    assert set(attached["configById"]) <= set(full["configById"])
    assert sorted(_layout_panels(attached["layout"])) == sorted(attached["configById"])
    toml = path.parent / "p.toml"
    toml.write_bytes(attachments["parameters.toml"].data)
    assert load_params(toml).to_dict() == PARAMS.to_dict()
    model = mujoco.MjModel.from_xml_string(attachments["scene.xml"].data.decode())
    assert model.ngeom == _scene_model().ngeom and model.nbody == _scene_model().nbody


# -- the layout -----------------------------------------------------------------------------
def _layout_panels(node):
    if isinstance(node, str):
        return [node]
    return _layout_panels(node["first"]) + _layout_panels(node["second"])


def test_the_layout_shows_every_panel_and_plots_only_fields_that_bws_writes():
    layout = json.loads(M.layout_text())
    panels = _layout_panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    kinds = {p.split("!")[0] for p in panels}
    assert {"3D", "Plot", "Image", "Table"} <= kinds
    fields = {c.topic: set(c.schema()["properties"]) for c in M.ALL_SERIES_CHANNELS}
    paths = [p["value"] for k, cfg in layout["configById"].items() if k.startswith("Plot!")
             for p in cfg["paths"]]
    for value in paths:
        topic, field = value.rsplit(".", 1)
        assert field in fields.get(topic, ()), value
    wanted = {"/bws/state.force_N", "/bws/reference.force_ref_N", "/bws/errors.force_error_N",
              "/bws/control.torque_Nm", "/bws/state.motor_angle_rad",
              "/bws/reference.motor_angle_ref_rad", "/bws/estimates.a_hat_1"}
    assert wanted <= set(paths)
    image = next(c for k, c in layout["configById"].items() if k.startswith("Image!"))
    assert image["imageMode"]["imageTopic"] == M.TOPIC_VIDEO
    assert image["imageMode"]["calibrationTopic"] == M.TOPIC_CAMERA_INFO
    tables = {c["topicPath"] for k, c in layout["configById"].items() if k.startswith("Table!")}
    assert tables == {M.TOPIC_METRICS, M.TOPIC_RUNNING}
    three = next(c for k, c in layout["configById"].items() if k.startswith("3D!"))
    assert M.TOPIC_SCENE in three["topics"]


def test_bws_layout_writes_the_shipped_layout(tmp_path, capsys):
    out = tmp_path / "review.json"
    assert cli.main(["layout", "--out", str(out)]) == 0
    assert out.read_text() == M.layout_text()
    assert json.loads(out.read_text()) == json.loads(
        (Path(__file__).parents[1] / "foxglove" / "bws-review.json").read_text()
    )


@pytest.mark.parametrize("where", ["dir", "no-parent"])
def test_bws_layout_refuses_a_bad_out_with_exit_2(tmp_path, capsys, where):
    out = tmp_path if where == "dir" else tmp_path / "missing" / "x.json"
    assert cli.main(["layout", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "valid:" in err and "Traceback" not in err


@pytest.mark.parametrize("bad", ["0", "-5", "nan", "fast"])
def test_a_bad_viz_rate_is_refused_with_exit_2(tmp_path, capsys, bad):
    with pytest.raises(SystemExit) as e:
        cli.main(["simulate", "--viz-rate", bad, "--out", str(tmp_path / "x")])
    assert e.value.code == 2
    assert "--viz-rate" in capsys.readouterr().err


# -- a render ---------------------------------------------------------------------------------
@pytest.mark.render
@pytest.mark.parametrize("camera,frame", [(None, "camera_side"), ("free", "camera_free"),
                                          ("overview", "camera_overview")])
def test_a_render_is_in_log_time_order_and_its_camera_overlays_the_scene(tmp_path, camera, frame):
    import ctypes.util

    if ctypes.util.find_library("EGL") is None and ctypes.util.find_library("OSMesa") is None:
        pytest.skip("no OpenGL backend (libEGL or libOSMesa)")
    out = tmp_path / "v.mp4"
    code = cli.main(["render", "--plant", "mujoco", "--duration", "0.5", "--width", "160",
                     "--height", "120", "--fps", "10", "--out", str(out)]
                    + ([] if camera is None else ["--camera", camera]))
    assert code == 0
    from bws_mj.render.settings import sidecar_dir

    summary, msgs, _ = _read(sidecar_dir(out) / "run.mcap")
    times = [t for _, _, t, _ in msgs]
    assert times == sorted(times)  # video, scene and series interleaved
    topics = [tp for tp, _, _, _ in msgs]
    first_video = topics.index(M.TOPIC_VIDEO)
    assert M.TOPIC_STATE in topics[first_video:]  # rows after the first frame, not all before
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    for a, b in itertools.pairwise(chunks):
        assert a.message_end_time <= b.message_start_time
    (calib,) = [m for tp, _, _, m in msgs if tp == M.TOPIC_CAMERA_INFO]
    video = [m for tp, _, _, m in msgs if tp == M.TOPIC_VIDEO]
    assert {v["frame_id"] for v in video} == {calib["frame_id"]} == {frame}
    assert (calib["width"], calib["height"]) == (160, 120)
    for _, name, _, m in msgs:
        if name.startswith("foxglove."):
            assert not list(jsonschema.Draft7Validator(OFFICIAL[name]).iter_errors(m)), name
    parent = _tree(msgs)
    assert _frame_ids(msgs) <= set(parent) | {"world"}
    (metrics,) = [m for tp, _, _, m in msgs if tp == M.TOPIC_METRICS]
    assert "render" in metrics and _declared(metrics, M.METRICS_SCHEMA) == []
    assert "null" not in json.dumps(metrics)


def test_the_3d_scene_does_not_change_a_mujoco_run(tmp_path):
    """The writer poses its scene (from its thread) while the run steps: it must never call
    mj_forward, which would run the run's process-global control callback on the scene."""
    params = load_params("rate_1khz")
    scenario = Scenario("sigmoid", "full", 1.0)
    runs = [
        run_and_save(
            RunSpec.of(params, scenario, "force-integral", plant="mujoco", control_rate_hz=1000.0,
                       mcap=mcap, viz_rate_hz=200.0),
            out=tmp_path / str(mcap), progress=False,
        )
        for mcap in (False, True)
    ]
    np.testing.assert_array_equal(runs[0].data, runs[1].data)
    assert runs[1].metrics["ended"] == "completed"
