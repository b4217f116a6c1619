"""Returns the device in 3D as Foxglove messages, built from the compiled MuJoCo scene model.

:class:`DeviceScene` turns ``mjcf/scene.xml`` patched from the run's parameters (the very
model a MuJoCo run steps; the same one gives a lumped run its picture; compiled with its
textures a few pixels a side, :func:`bws_mj.plants.mujoco.model.geometry_model`) into:

- one ``foxglove.SceneUpdate`` of the geometry (:meth:`DeviceScene.geometry`): every
  visual geom (groups 0-2, alpha > 0) as its primitive, with its material's or its own
  colour, in an entity per body whose ``frame_id`` is the body's name and that is
  ``frame_locked``, so it moves with the body's frame. Box -> cube, sphere and ellipsoid ->
  sphere, cylinder -> cylinder, capsule -> cylinder + two spheres, plane -> a thin cube of
  its size; other types (mesh, hfield, sdf) are left out: this model has none.
  It also holds a legend of the rope's colours. The pulleys of ``--pulley-inertia`` (and
  the effects that imply it) are wheel bodies with a spoke, posed at their logged angles
  (massless pulleys log no angle: they are drawn still).
- per shown instant (:meth:`DeviceScene.pose`), from one logged row (motor angle, trolley
  positions, torso height: ``bws_mj.plants.mujoco.plant.replay_pose``, the pose ``bws render``
  draws; and the sectioned rope's pulley angles; kinematics only, never mj_forward, which
  would run the control callback of a MuJoCo run in progress): a ``foxglove.FrameTransforms``
  with the world pose of every body and pulley wheel, and a ``foxglove.SceneUpdate`` of the
  tendons as line strips along their wrap points, the rope (each section of the sectioned
  rope) coloured by its tension (:meth:`DeviceScene.tension_rgbas`: grey at or below
  ``safety.slack_force_n``, yellow to red at ``review.tension_red_n``), and a label at the
  harness with the rope force and the torso height.

Foxglove's frames: the root is ``world`` (MuJoCo's world body); a body's frame is its name
(an unnamed body ``body<i>``); a render camera is ``camera_<name>`` in the optical
convention of ``foxglove.CameraCalibration`` (+z forward, +y down), see :meth:`camera`.

The model is built on first use; importing this module does not import mujoco.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bws_mj.errors import McapError
from bws_mj.mcap.scene_entities import (
    GEOMETRY_PREFIX,
    IDENTITY_POSE,
    LABEL_PREFIX,
    TENDON_PREFIX,
    WHITE,
    WORLD_FRAME,
    color as fox_color,
    entity,
    frame_transform,
    pose as fox_pose,
)
from bws_mj.mcap.scene_instants import InstantsEncoder
from bws_mj.signals import PULLEY_NAMES

ROPE_TENDON = "rope"
#: ``--camera`` of MuJoCo's default free camera (the render of a model without cameras).
FREE_CAMERA = "free"

SLACK_RGBA = (0.55, 0.55, 0.55, 1.0)  # rope (section) at or below safety.slack_force_n
LOW_RGBA = np.array([1.0, 0.85, 0.1, 1.0])  # just taut: yellow
HIGH_RGBA = np.array([0.85, 0.0, 0.0, 1.0])  # at review.tension_red_n and above: red


def tension_scale_text(params: Any) -> str:
    """Returns the 3D scene's colour scale of the rope's tension in words."""
    return (f"grey <= {params.safety.slack_force_n:g} N (slack), yellow -> red at "
            f"{params.review.tension_red_n:g} N")


class DeviceScene:
    """Returns the Foxglove picture of the device for ``params`` (and the MuJoCo effects).

    ``effects``: the MuJoCo plant's options (``--compliant-patient`` ...); those that are no
    model options (seed, substeps) are ignored.
    """

    def __init__(self, params: Any, *, effects: Mapping[str, Any] | None = None):
        # Here, not at the top: it loads mujoco, numba, scipy and numpy, which importing
        # this module does not.
        import mujoco

        from bws_mj.plants.mujoco import plant as mujoco_plant
        from bws_mj.plants.mujoco.model import geometry_model

        self._mujoco = mujoco
        self._plant = mujoco_plant
        self.params = params
        self.effects = {k: v for k, v in (effects or {}).items() if k in mujoco_plant.EFFECTS}
        # One spec gives the model and the MJCF attached (one compile less than two calls);
        # the model without its textures' pixels (Foxglove gets no textures; they are 90 %
        # of a compile of the scene): bws_mj.plants.mujoco.model.geometry_model.
        spec = mujoco_plant.scene_spec(params, **self.effects)
        self.model = geometry_model(spec)
        self._xml: str | None = None
        self._spec: Any = spec
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.slack_force_n = float(params.safety.slack_force_n)
        self.body_frames = [WORLD_FRAME] + [
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}"
            for i in range(1, m.nbody)
        ]
        self.tendons = [
            (t, mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TENDON, t) or f"tendon{t}")
            for t in range(m.ntendon)
        ]
        self.rope_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, ROPE_TENDON)
        # Here, not at the top: it loads mujoco, which importing this module does not.
        from bws_mj.plants.mujoco.model import ROPE_SPANS

        names = {name: t for t, name in self.tendons}
        #: The sectioned rope's section tendons, drum to harness (empty: one rope tendon).
        self.section_ids = [names[n] for n in ROPE_SPANS if n in names]
        if len(self.section_ids) != len(ROPE_SPANS):
            self.section_ids = []
        #: The tendons coloured by a tension, in the order of the tensions given.
        self.colored = list(self.section_ids) if self.section_ids else [self.rope_id]
        #: Not drawn: the whole rope's path where its sections are drawn.
        self._hidden = {self.rope_id} if self.section_ids else set()
        self.tension_red_n = float(params.review.tension_red_n)
        #: The qpos address of each pulley's hinge (PULLEY_NAMES order), -1 for a massless
        #: pulley (no wheel body: it logs no angle).
        self.wheel_qpos = [
            int(m.jnt_qposadr[j]) if j >= 0 else -1
            for j in (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"pulley_{p}_turn")
                      for p in PULLEY_NAMES)]
        #: The logger's path: many instants at once, from templates (:meth:`instants`).
        self._instants = InstantsEncoder(self)
        self.pose(0.0, 0.0, 0.0, 0.0)

    # -- static ---------------------------------------------------------------------
    def visual_geoms(self) -> list[int]:
        """Returns the ids of the geoms the scene shows (groups 0-2 with alpha > 0)."""
        m = self.model
        return [g for g in range(m.ngeom) if m.geom_group[g] <= 2 and self._rgba(g)[3] > 0]

    def _rgba(self, g: int) -> np.ndarray:
        m = self.model
        mat = int(m.geom_matid[g])
        return m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g]

    def _primitives(self, g: int) -> dict[str, list[dict[str, Any]]]:
        """Returns the primitives of geom g in its body's frame (sizes as Foxglove's: full)."""
        G = self._mujoco.mjtGeom
        m = self.model
        kind, size = int(m.geom_type[g]), m.geom_size[g]
        pos, quat = m.geom_pos[g], m.geom_quat[g]
        color = fox_color(self._rgba(g))
        pose = fox_pose(pos, quat)

        def cube(sx: float, sy: float, sz: float) -> dict:
            return {"pose": pose, "size": {"x": sx, "y": sy, "z": sz}, "color": color}

        def cyl(d: float, h: float) -> dict:
            return {
                "pose": pose,
                "size": {"x": d, "y": d, "z": h},
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": color,
            }

        if kind == G.mjGEOM_BOX:
            return {"cubes": [cube(*(2.0 * float(v) for v in size))]}
        if kind == G.mjGEOM_PLANE:  # size 0: infinite, drawn 20 m
            sx, sy = (2.0 * float(v) if v > 0 else 20.0 for v in size[:2])
            return {"cubes": [cube(sx, sy, 1e-3)]}
        if kind == G.mjGEOM_SPHERE:
            d = 2.0 * float(size[0])
            return {"spheres": [{"pose": pose, "size": {"x": d, "y": d, "z": d}, "color": color}]}
        if kind == G.mjGEOM_ELLIPSOID:
            sx, sy, sz = (2.0 * float(v) for v in size)
            return {"spheres": [{"pose": pose, "size": {"x": sx, "y": sy, "z": sz},
                                 "color": color}]}
        if kind == G.mjGEOM_CYLINDER:
            return {"cylinders": [cyl(2.0 * float(size[0]), 2.0 * float(size[1]))]}
        if kind == G.mjGEOM_CAPSULE:
            r, half = float(size[0]), float(size[1])
            axis = np.zeros(3)
            self._mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, half]), quat)
            caps = [
                {"pose": fox_pose(pos + s * axis, quat), "size": dict.fromkeys("xyz", 2 * r),
                 "color": color}
                for s in (1.0, -1.0)
            ]
            return {"cylinders": [cyl(2 * r, 2 * half)], "spheres": caps}
        return {}

    def geometry(self, stamp: Mapping[str, int]) -> dict[str, Any]:
        """Returns the foxglove.SceneUpdate of every visual geom, one entity per body."""
        by_body: dict[int, dict[str, list]] = {}
        for g in self.visual_geoms():
            prims = by_body.setdefault(int(self.model.geom_bodyid[g]), {})
            for k, v in self._primitives(g).items():
                prims.setdefault(k, []).extend(v)
        ents = [
            entity(stamp, self.body_frames[b], GEOMETRY_PREFIX + self.body_frames[b],
                   frame_locked=True, **prims)
            for b, prims in sorted(by_body.items())
        ]
        ents.append(self.legend(stamp))
        return {"deletions": [], "entities": ents}

    def legend(self, stamp: Mapping[str, int]) -> dict[str, Any]:
        """Returns the entity of the rope's colour scale: a text over the frame and a bar of
        cubes from slack (grey) through yellow to red at review.tension_red_n."""
        z = float(np.max(self.data.xpos[:, 2])) + 0.45  # over the device at rest
        steps = 6
        cubes = [{"pose": {"position": {"x": -0.3 + 0.12 * i, "y": 0.0, "z": z},
                           "orientation": dict(IDENTITY_POSE["orientation"])},
                  "size": {"x": 0.1, "y": 0.02, "z": 0.04},
                  "color": fox_color(SLACK_RGBA if i == 0 else self.tension_rgbas(
                      np.array([self.slack_force_n + (self.tension_red_n - self.slack_force_n)
                                * (i - 1) / (steps - 2)]))[0])}
                 for i in range(steps)]
        text = {"pose": {"position": {"x": 0.0, "y": 0.0, "z": z + 0.1},
                         "orientation": dict(IDENTITY_POSE["orientation"])},
                "billboard": True, "font_size": 14.0, "scale_invariant": True, "color": WHITE,
                "text": self.scale_text()}
        return entity(stamp, WORLD_FRAME, LABEL_PREFIX + "rope_scale", cubes=cubes, texts=[text])

    def scale_text(self) -> str:
        """Returns the rope's colour scale in words (the legend's and the layout's)."""
        return tension_scale_text(self.params)

    # -- per instant --------------------------------------------------------------------
    def pose(
        self, motor_angle_rad: float, trolley1_x_m: float, trolley2_x_m: float, torso_z_m: float,
        pulley_angles: Sequence[float] | None = None,
    ) -> bool:
        """Poses the model at a logged instant (kinematics only); returns whether all is finite.

        ``pulley_angles`` [rad]: the sectioned rope's pulleys (signals.PULLEY_NAMES order)."""
        vals = (motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m)
        angles = np.zeros(len(self.wheel_qpos)) if pulley_angles is None else np.asarray(
            pulley_angles, dtype=float)
        if not all(math.isfinite(v) for v in vals) or not np.all(np.isfinite(angles)):
            return False
        for adr, a in zip(self.wheel_qpos, angles.tolist()):
            if adr >= 0:
                self.data.qpos[adr] = a
        # Kinematics only (replay_pose): the picture needs no dynamics.
        self._plant.replay_pose(self.data, *vals, kinematics_only=True)
        return True

    def transforms(self, stamp: Mapping[str, int]) -> list[dict[str, Any]]:
        """Returns the world pose of every body but the world (foxglove.FrameTransform)."""
        d = self.data
        return [
            frame_transform(stamp, frame, (px, py, pz), (qx, qy, qz, qw))
            for frame, (px, py, pz), (qw, qx, qy, qz) in zip(
                self.body_frames[1:], d.xpos[1:].tolist(), d.xquat[1:].tolist()
            )
        ]

    def rope_rgba(self, force_n: float, force_ref_n: float = float("nan")) -> tuple[float, ...]:
        """Returns the colour of a rope (section) at tension force_n [N] (:meth:`tension_rgbas`;
        ``force_ref_n`` is not used: the scale is fixed, review.tension_red_n)."""
        return tuple(float(v) for v in self.tension_rgbas(np.array([force_n]))[0])

    def tension_rgbas(self, force_n: np.ndarray) -> np.ndarray:
        """Returns the colours (..., 4) of tensions force_n [N] (any shape): grey at or below
        safety.slack_force_n (or not finite), else yellow to red at review.tension_red_n
        (linear in the tension; red above)."""
        f = np.asarray(force_n, dtype=float)
        span = max(self.tension_red_n - self.slack_force_n, 1e-9)
        with np.errstate(invalid="ignore"):
            s = np.clip((f - self.slack_force_n) / span, 0.0, 1.0)
            slack = ~(f > self.slack_force_n)
        out = (1 - s)[..., None] * LOW_RGBA + s[..., None] * HIGH_RGBA
        out[slack] = SLACK_RGBA
        return out

    def drawn_tendons(self) -> list[tuple[int, str, int, int]]:
        """Returns (tendon, name, first wrap point, wrap points) of the tendons with a path
        at the current pose (a fixed tendon, a joint coupling, has none to draw)."""
        d = self.data
        out = []
        for t, name in self.tendons:
            adr, num = int(d.ten_wrapadr[t]), int(d.ten_wrapnum[t])
            if num >= 2 and t not in self._hidden:
                out.append((t, name, adr, num))
        return out

    def tendon_entity(self, stamp: Mapping[str, Any], t: int, name: str, pts: list[dict],
                       rgba: Any) -> dict[str, Any]:
        m = self.model
        line = {
            "type": 0,  # LINE_STRIP
            "pose": IDENTITY_POSE,
            "thickness": 2.0 * float(m.tendon_width[t]),
            "scale_invariant": False,
            "points": pts,
            "color": rgba if isinstance(rgba, dict) else fox_color(rgba),
            "colors": [],
            "indices": [],
        }
        return entity(stamp, WORLD_FRAME, TENDON_PREFIX + name, lines=[line])

    def label_text(self, force_n: float, torso_z_m: float) -> str:
        """Returns the harness label: the rope force [N] and the torso height [mm]."""
        f = f"{force_n:.1f} N" if math.isfinite(force_n) else "n/a"
        return f"harness: F = {f}, torso z = {1e3 * torso_z_m:+.1f} mm"

    def label_entity(self, stamp: Mapping[str, Any], text: Any) -> dict[str, Any]:
        label = {"pose": {"position": {"x": 0.12, "y": 0.0, "z": 0.05},
                          "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                 "billboard": True, "font_size": 12.0, "scale_invariant": True,
                 "color": WHITE, "text": text}
        return entity(stamp, "torso", LABEL_PREFIX + "harness", frame_locked=True,
                      texts=[label])

    def tendon_lines(
        self, stamp: Mapping[str, int], *, force_n: float, force_ref_n: float = float("nan"),
        tensions: Sequence[float] | None = None, torso_z_m: float | None = None,
    ) -> dict[str, Any]:
        """Returns the foxglove.SceneUpdate of the tendons (rope or its sections, springs) as
        line strips, and the harness label (where ``torso_z_m`` is given).

        The rope is coloured by ``force_n``, the sectioned rope's sections by ``tensions``
        [N] (drum to harness; None, or a scene without sections: each by force_n)."""
        m, d = self.model, self.data
        pts_all = d.wrap_xpos.reshape(-1, 3)
        tens = ([force_n] * len(self.colored) if tensions is None or not self.section_ids
                else list(tensions))
        rgba = dict(zip(self.colored, self.tension_rgbas(np.array(tens, dtype=float))))
        ents = []
        for t, name, adr, num in self.drawn_tendons():
            pts = [{"x": x, "y": y, "z": z} for x, y, z in pts_all[adr : adr + num].tolist()]
            ents.append(self.tendon_entity(stamp, t, name, pts, rgba.get(t, m.tendon_rgba[t])))
        if torso_z_m is not None:
            ents.append(self.label_entity(stamp, self.label_text(force_n, torso_z_m)))
        return {"deletions": [], "entities": ents}

    # -- many instants at once (the logger's path) ------------------------------------------
    def instants(
        self, ns: Sequence[int], poses: np.ndarray, force_n: np.ndarray,
        force_ref_n: np.ndarray | None = None, extra: Sequence[Mapping[str, Any]] = (), *,
        pulley_angles: np.ndarray | None = None, tensions: np.ndarray | None = None,
    ) -> list[tuple[bytes, bytes] | None]:
        """Returns, per instant, the JSON of its foxglove.FrameTransforms and of its tendons'
        foxglove.SceneUpdate: what ``transforms`` (plus the frames ``extra``, static ones such
        as a render camera's, stamped at the instant) and ``tendon_lines`` (with the harness
        label) give, posed at ``poses[i]`` (motor angle, trolley 1 and 2, torso height) and
        ``pulley_angles[i]`` [rad] (the sectioned rope's; None: 0), coloured by
        ``force_n[i]`` and ``tensions[i]`` [N] (the sections'; None: force_n), at log time
        ``ns[i]`` [ns]; None for an instant whose pose or numbers are not finite (a
        diverged run). ``force_ref_n`` is not used (the colour scale is fixed).

        The same messages, written from templates (:func:`bws_mj.mcap.encoding.json_template`)
        filled with the numbers of all instants formatted in one call: no dict per message
        (:class:`bws_mj.mcap.scene_instants.InstantsEncoder`).
        """
        return self._instants.instants(ns, poses, force_n, extra, pulley_angles=pulley_angles,
                                       tensions=tensions)

    def kinematics_replayer(self) -> Any:
        """Returns f(motor angle, trolley 1, trolley 2, torso z) that poses the model
        (kinematics only: ``bws_mj.plants.mujoco.plant.pose_replayer``)."""
        return self._plant.pose_replayer(self.data, kinematics_only=True)

    # -- camera ---------------------------------------------------------------------------
    def camera(
        self, name: str, stamp: Mapping[str, int], *, width: int, height: int
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Returns (transform, foxglove.CameraCalibration) of the camera ``bws render`` draws
        as ``--camera name``: an MJCF camera of the scene, or ``"free"`` (MuJoCo's default
        free camera, :func:`mujoco.mjv_defaultFreeCamera`, as the render worker sets it up).

        Both come from the OpenGL camera that MuJoCo's renderer projects with
        (:func:`mujoco.mjv_updateCamera` at the current pose, both eyes averaged as
        mjr_render averages them without stereo): the frame ``camera_<name>`` is
        its optical frame (+z along the view, +x right, +y down), the intrinsics the pinhole
        of its frustum on width x height pixels (the frustum's left and right set to the
        image's aspect, as mjr_render sets them: square pixels), in Foxglove's pixel
        coordinates (origin at the top-left corner of the top-left pixel).
        """
        mj = self._mujoco
        m, d = self.model, self.data
        cam = mj.MjvCamera()
        if name == FREE_CAMERA:
            mj.mjv_defaultFreeCamera(m, cam)
        else:
            cam.type = mj.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = m.camera(name).id
        scn = mj.MjvScene(m, maxgeom=1)
        mj.mjv_updateCamera(m, d, cam, scn)
        # Without stereo, mjr_render draws with the average of the two eyes (ipd apart).
        gl = mj.mjv_averageCamera(scn.camera[0], scn.camera[1])
        if gl.orthographic or int(gl.projection) != 0 or np.any(np.asarray(gl.distortion) != 0):
            raise McapError(f"camera {name!r}: only a perspective camera without lens "
                            "distortion has a foxglove.CameraCalibration here")
        fwd = np.asarray(gl.forward, dtype=float)
        up = np.asarray(gl.up, dtype=float)
        fwd /= np.linalg.norm(fwd)
        up = up - fwd * float(up @ fwd)
        up /= np.linalg.norm(up)
        mat = np.column_stack([np.cross(fwd, up), -up, fwd])  # optical x, y, z in the world
        q = np.zeros(4)
        mj.mju_mat2Quat(q, mat.reshape(-1))
        frame = f"camera_{name}"
        p = np.asarray(gl.pos, dtype=float)
        tf = {
            "timestamp": dict(stamp),
            "parent_frame_id": WORLD_FRAME,
            "child_frame_id": frame,
            "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
            "rotation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]), "w": float(q[0])},
        }
        near, top, bottom = float(gl.frustum_near), float(gl.frustum_top), float(gl.frustum_bottom)
        f = height * near / (top - bottom)
        cx = width / 2.0 - f * float(gl.frustum_center) / near
        cy = height * top / (top - bottom)
        calib = {
            "timestamp": dict(stamp),
            "frame_id": frame,
            "width": int(width),
            "height": int(height),
            "distortion_model": "plumb_bob",
            "D": [0.0, 0.0, 0.0, 0.0, 0.0],
            "K": [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
            "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "P": [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        }
        return tf, calib

    def mjcf_xml(self) -> str:
        """Returns the MJCF of the scene model (the compiled one's source, patched)."""
        if self._xml is None:
            self._xml, self._spec = self._spec.to_xml(), None
        return self._xml
