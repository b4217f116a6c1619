"""Returns the attachments of a run's MCAP file: the Foxglove layout (the shipped one,
:func:`layout_text`, and the one fitted to the file's channels, :func:`fitted_layout`)
and the files a run attaches (:func:`attachment_files`: layout, parameters as TOML, the
scene's MJCF)."""

from __future__ import annotations

from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from bws_mj.mcap import schemas as sc
from bws_mj.mcap.layout import fit_layout, layout_json
from bws_mj.mcap.scene3d import tension_scale_text

#: Name of the layout attachment (and of the shipped file foxglove/bws-review.json).
LAYOUT_NAME = "bws-review.json"


def layout_text() -> str:
    """Returns the shipped Foxglove layout (foxglove/bws-review.json, package data)."""
    try:  # installed: foxglove/ ships as the package bws_mj.foxglove
        path: Any = resources.files("bws_mj.foxglove").joinpath(LAYOUT_NAME)
    except ModuleNotFoundError:  # a source checkout on sys.path: foxglove/ beside bws_mj/
        path = Path(__file__).resolve().parents[2] / "foxglove" / LAYOUT_NAME
    return path.read_text(encoding="utf-8")


def fitted_layout(columns: Sequence[str], params: Any, *, scene: bool, render: bool) -> str:
    """Returns the Foxglove layout fitted to a file's channels (those known at open: the
    series of the logged ``columns``, metrics, events; with the ``scene`` its topics; for
    a ``render`` with the scene, the video), as the attachment bws-review.json holds it."""
    fields = {ch.topic: set(ch.schema()["properties"]) for ch in sc.channels_for(columns)}
    fields[sc.TOPIC_METRICS] = set(sc.METRICS_SCHEMA["properties"])
    fields[sc.TOPIC_EVENTS] = set(sc.LOG_SCHEMA["properties"])
    fields[sc.TOPIC_RUNNING] = set(sc.RUNNING_METRICS_SCHEMA["properties"])
    if scene:
        for topic in (sc.TOPIC_SCENE, sc.TOPIC_TENDONS):
            fields[topic] = set(sc.SCENE_UPDATE_SCHEMA["properties"])
        fields[sc.TOPIC_TRANSFORMS] = set(sc.FRAME_TRANSFORMS_SCHEMA["properties"])
        if render:
            fields[sc.TOPIC_VIDEO] = set(sc.COMPRESSED_VIDEO_SCHEMA["properties"])
            fields[sc.TOPIC_CAMERA_INFO] = set(sc.CAMERA_CALIBRATION_SCHEMA["properties"])
    try:
        scale = tension_scale_text(params)
    except AttributeError:  # parameters without [review] (a plain mapping)
        scale = ""
    return layout_json(fit_layout(fields, scale=scale))


def attachment_files(params: Any, layout: str, scene: Any) -> list[tuple[str, str, str]]:
    """Returns (name, media type, text) of the files a run attaches: the ``layout``, the
    parameters (TOML, where they have it) and, with a ``scene``, its MJCF."""
    files = [(LAYOUT_NAME, "application/json", layout)]
    if hasattr(params, "to_toml"):
        files.append(("parameters.toml", "application/toml", params.to_toml()))
    if scene is not None:
        files.append(("scene.xml", "application/xml", scene.mjcf_xml()))
    return files
