"""Returns the pieces of the 3D scene's Foxglove messages: frame transforms, scene entities
with every field the official schemas require, colours and poses as Foxglove spells them,
and the picker of a JSON template's arguments (:mod:`bws_mj.mcap.scene3d` builds the
device's messages from them, :mod:`bws_mj.mcap.scene_instants` their templates)."""

from __future__ import annotations

import operator
from collections.abc import Mapping, Sequence
from typing import Any

#: Topic-unique entity ids.
GEOMETRY_PREFIX = "geoms/"
TENDON_PREFIX = "tendon/"
LABEL_PREFIX = "labels/"
#: Foxglove's root frame: MuJoCo's world body.
WORLD_FRAME = "world"

ZERO_DURATION = {"sec": 0, "nsec": 0}
IDENTITY_POSE = {
    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}
WHITE = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}


def color(rgba: Any) -> dict[str, float]:
    """Returns the foxglove.Color of r, g, b, a."""
    r, g, b, a = (float(v) for v in rgba)
    return {"r": r, "g": g, "b": b, "a": a}


def pose(pos: Any, quat_wxyz: Any) -> dict[str, Any]:
    """Returns the foxglove.Pose of a position and a MuJoCo quaternion (w, x, y, z)."""
    return {
        "position": {"x": float(pos[0]), "y": float(pos[1]), "z": float(pos[2])},
        "orientation": {
            "x": float(quat_wxyz[1]),
            "y": float(quat_wxyz[2]),
            "z": float(quat_wxyz[3]),
            "w": float(quat_wxyz[0]),
        },
    }


def pick(holes: tuple[int, ...]) -> Any:
    """Returns f(tokens) -> the tuple of tokens[h] for h in holes (a template's arguments)."""
    if len(holes) == 1:
        h = holes[0]
        return lambda toks: (toks[h],)
    return operator.itemgetter(*holes) if holes else (lambda toks: ())


def frame_transform(stamp: Mapping[str, Any], frame: str, xyz: Sequence[Any],
                    quat_xyzw: Sequence[Any]) -> dict[str, Any]:
    """Returns the foxglove.FrameTransform of ``frame`` in the world frame."""
    return {
        "timestamp": dict(stamp),
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": frame,
        "translation": dict(zip("xyz", xyz)),
        "rotation": dict(zip("xyzw", quat_xyzw)),
    }


def entity(stamp: Mapping[str, int], frame_id: str, entity_id: str, **prims: Any) -> dict:
    """Returns a foxglove.SceneEntity with every field the official schema requires."""
    out: dict[str, Any] = {
        "timestamp": dict(stamp),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": dict(ZERO_DURATION),  # 0: until replaced
        "frame_locked": bool(prims.pop("frame_locked", False)),
        "metadata": [],
    }
    for k in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        out[k] = prims.pop(k, [])
    if prims:
        raise TypeError(f"unknown primitives {sorted(prims)}")
    return out
