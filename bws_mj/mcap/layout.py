"""Returns the Foxglove layout of a run: every panel bws can fill, or those a file fills.

:func:`full_layout` is the shipped ``foxglove/bws-review.json``: the device in 3D, the
video of a render, the events, the running and the final metrics, and plots of the rope
force, force error, torque, motor angle, trolleys, torso, s_a, s_p, the sectioned rope's
section tensions (their title gives the 3D colour scale) and the adaptive estimates.
:func:`fit_layout` keeps only the panels whose topics a file holds and, in each plot, only
the paths whose fields its channels declare (a plot left with none goes); the panels'
arrangement is rebuilt from those left. :func:`file_fields` reads what a file holds
(:func:`bws_mj.mcap.read_info` and the channels' schemas). The format is Foxglove's
*Layouts > Import from file* (``configById``, ``layout``: a mosaic of splits).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bws_mj.mcap.schemas import (
    TOPIC_CAMERA_INFO,
    TOPIC_CONTROL,
    TOPIC_ERRORS,
    TOPIC_ESTIMATES,
    TOPIC_EVENTS,
    TOPIC_METRICS,
    TOPIC_REFERENCE,
    TOPIC_ROPE,
    TOPIC_RUNNING,
    TOPIC_SCENE,
    TOPIC_STATE,
    TOPIC_TENDONS,
    TOPIC_VIDEO,
)
from bws_mj.signals import ROPE_SECTION_NAMES

_CAMERA_3D = {
    "perspective": True, "distance": 4.5, "phi": 65, "thetaOffset": -35,
    "targetOffset": [0.6, 0, 1.2], "target": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
    "fovy": 45, "near": 0.01, "far": 5000,
}
_PUBLISH = {
    "type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point",
    "poseEstimateTopic": "/initialpose", "poseEstimateXDeviation": 0.5,
    "poseEstimateYDeviation": 0.5, "poseEstimateThetaDeviation": 0.26179939,
}
_GRID = {
    "visible": True, "layerId": "foxglove.Grid", "frameId": "world", "size": 10,
    "divisions": 20, "lineWidth": 1, "color": "#248effff", "position": [0, 0, 0],
    "rotation": [0, 0, 0], "order": 1, "label": "Grid", "instanceId": "grid",
}

#: Plot id -> (title, [(topic.field, label)]).
PLOTS: dict[str, tuple[str, list[tuple[str, str]]]] = {
    "force": ("Rope force vs set force [N]", [
        (f"{TOPIC_STATE}.force_N", "rope force F"),
        (f"{TOPIC_REFERENCE}.force_ref_N", "set force F_d"),
        (f"{TOPIC_STATE}.force_measured_N", "measured F")]),
    "error": ("Force error F - F_d [N]", [(f"{TOPIC_ERRORS}.force_error_N", "F - F_d")]),
    "torque": ("Motor torque [N m]", [
        (f"{TOPIC_CONTROL}.torque_Nm", "u"),
        (f"{TOPIC_CONTROL}.torque_pd_Nm", "PD part (A6)"),
        (f"{TOPIC_CONTROL}.torque_comp_Nm", "compensation (A8)/(A10)")]),
    "motor": ("Motor angle and reference [rad]", [
        (f"{TOPIC_STATE}.motor_angle_rad", "theta_a"),
        (f"{TOPIC_REFERENCE}.motor_angle_ref_rad", "theta_ad")]),
    "trolleys": ("Trolley positions [m]", [
        (f"{TOPIC_STATE}.trolley1_x_m", "trolley 1 x_1"),
        (f"{TOPIC_STATE}.trolley2_x_m", "trolley 2 x_w")]),
    "torso": ("Torso height [m]", [
        (f"{TOPIC_STATE}.torso_z_m", "torso z_p"),
        (f"{TOPIC_REFERENCE}.torso_z_ref_m", "gait path (101)")]),
    "s_a": ("Sliding variable s_a [rad/s] (A1)/(A3)", [(f"{TOPIC_ERRORS}.s_a_rad_per_s", "s_a")]),
    "s_p": ("Sliding variable s_p [N/s] (A2)/(A4)", [(f"{TOPIC_ERRORS}.s_p_N_per_s", "s_p")]),
    "tensions": ("Rope section tensions [N]", [
        (f"{TOPIC_ROPE}.rope_tension_{s}_N", s.replace("_", "-")) for s in ROPE_SECTION_NAMES]),
    "estimates": ("Adaptive estimates a_hat (A11)", [
        (f"{TOPIC_ESTIMATES}.a_hat_{i}", f"a_hat_{i}") for i in range(1, 9)]),
}


def _plot(title: str, paths: list[tuple[str, str]]) -> dict[str, Any]:
    return {
        "paths": [{"value": v, "enabled": True, "timestampMethod": "receiveTime", "label": lab}
                  for v, lab in paths],
        "title": title, "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
        "legendDisplay": "floating", "showPlotValuesInLegend": True, "isSynced": True,
        "xAxisVal": "timestamp", "sidebarDimension": 240,
    }


def _stack(ids: list[str], direction: str) -> Any:
    """Returns the mosaic of ids one after another (equal shares), None for none."""
    if not ids:
        return None
    if len(ids) == 1:
        return ids[0]
    return {"direction": direction, "first": ids[0], "second": _stack(ids[1:], direction),
            "splitPercentage": round(100.0 / len(ids), 1)}


def _arrange(panels: list[str]) -> Any:
    """Returns the mosaic of the panels: the 3D scene over the video, events and tables on
    the left, the plots in a column on the right."""
    left_top = [p for p in panels if p.startswith("3D!")]
    left_low = [p for p in panels if p.split("!")[0] in ("Image", "RosOut", "Table")]
    plots = [p for p in panels if p.startswith("Plot!")]
    low = _stack(left_low, "row")
    left: Any = left_top[0] if left_top else None
    if left is not None and low is not None:
        left = {"direction": "column", "first": left, "second": low, "splitPercentage": 60}
    elif low is not None:
        left = low
    right = _stack(plots, "column")
    if left is not None and right is not None:
        return {"direction": "row", "first": left, "second": right, "splitPercentage": 45}
    return left if left is not None else right


def full_layout(*, scale: str = "") -> dict[str, Any]:
    """Returns the layout of every panel bws can fill (the shipped bws-review.json).
    ``scale``: the 3D scene's colour scale of the rope's tension, added to the tensions
    plot's title."""
    three = {
        "cameraState": dict(_CAMERA_3D), "followMode": "follow-pose", "followTf": "world",
        "scene": {"enableStats": False, "transforms": {"showLabel": False, "axisScale": 0.3}},
        "transforms": {},
        "topics": {TOPIC_SCENE: {"visible": True}, TOPIC_TENDONS: {"visible": True},
                   TOPIC_CAMERA_INFO: {"visible": True}},
        "layers": {"grid": dict(_GRID)}, "publish": dict(_PUBLISH), "imageMode": {},
    }
    video = {
        "cameraState": {"distance": 20, "perspective": True, "phi": 60, "target": [0, 0, 0],
                        "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
                        "thetaOffset": 45, "fovy": 45, "near": 0.5, "far": 5000},
        "followMode": "follow-pose", "scene": {}, "transforms": {}, "topics": {}, "layers": {},
        "publish": dict(_PUBLISH),
        "imageMode": {"imageTopic": TOPIC_VIDEO, "calibrationTopic": TOPIC_CAMERA_INFO},
    }
    config: dict[str, Any] = {
        "3D!bws3d": three,
        "Image!video": video,
        "RosOut!events": {"searchTerms": [], "minLogLevel": 1, "topicToRender": TOPIC_EVENTS,
                          "nameFilter": {}},
        "Table!running": {"topicPath": TOPIC_RUNNING},
        "Table!metrics": {"topicPath": TOPIC_METRICS},
    }
    for key, (title, paths) in PLOTS.items():
        if key == "tensions" and scale:
            title = f"{title}; 3D colour: {scale}"
        config[f"Plot!{key}"] = _plot(title, paths)
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1}, "layout": _arrange(list(config))}


def panel_topics(panel: str, config: Mapping[str, Any]) -> list[str]:
    """Returns the topics a panel needs (a plot: those of its paths)."""
    kind = panel.split("!")[0]
    if kind == "3D":
        return [TOPIC_SCENE]
    if kind == "Image":
        return [config["imageMode"]["imageTopic"]]
    if kind == "RosOut":
        return [config["topicToRender"]]
    if kind == "Table":
        return [config["topicPath"]]
    if kind == "Plot":
        return sorted({p["value"].rsplit(".", 1)[0] for p in config["paths"]})
    return []


def fit_layout(fields: Mapping[str, set[str]], *, scale: str = "") -> dict[str, Any]:
    """Returns :func:`full_layout` with only what a file holds: ``fields`` maps each topic
    that has messages to the fields its schema declares. A panel whose topic is missing
    goes; a plot keeps the paths whose field its topic declares (none left: it goes); the
    3D panel lists only the topics held; the video goes with its topic."""
    full = full_layout(scale=scale)
    config: dict[str, Any] = {}
    for panel, cfg in full["configById"].items():
        cfg = copy.deepcopy(cfg)
        kind = panel.split("!")[0]
        if kind == "Plot":
            cfg["paths"] = [p for p in cfg["paths"]
                            if p["value"].rsplit(".", 1)[1]
                            in fields.get(p["value"].rsplit(".", 1)[0], set())]
            if not cfg["paths"]:
                continue
        elif not all(t in fields for t in panel_topics(panel, cfg)):
            continue
        if kind == "3D":
            cfg["topics"] = {t: v for t, v in cfg["topics"].items() if t in fields}
        config[panel] = cfg
    return {**full, "configById": config, "layout": _arrange(list(config))}


def file_fields(path: str | Path) -> dict[str, set[str]]:
    """Returns {topic: fields its schema declares} of the channels of an MCAP file that hold
    messages (a truncated file: what its complete chunks hold)."""
    # Here, not at the top: importing bws_mj.mcap.reader loads this module (an import cycle).
    from mcap.reader import make_reader

    from bws_mj.mcap.reader import read_info

    info = read_info(path, recover=True)
    held = {c.topic for c in info.channels if c.message_count > 0}
    if info.complete:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        schemas: Mapping[int, Any] = summary.schemas if summary is not None else {}
        channels = list(summary.channels.values()) if summary is not None else []
    else:  # what the complete chunks hold
        # Here, not at the top: importing bws_mj.mcap.reader loads this module (an import cycle).
        from bws_mj.mcap.reader import _scan

        sc = _scan(Path(path))
        schemas, channels = sc.schemas, list(sc.channels.values())
    out: dict[str, set[str]] = {}
    for ch in channels:
        if ch.topic in held:
            schema = schemas.get(ch.schema_id)
            props = json.loads(schema.data).get("properties", {}) if schema is not None else {}
            out[ch.topic] = set(props)
    return out


def layout_json(layout: Mapping[str, Any]) -> str:
    """Returns the layout as the text of a layout file (indented JSON, a final newline)."""
    return json.dumps(layout, indent=2) + "\n"
