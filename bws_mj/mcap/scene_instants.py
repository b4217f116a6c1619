"""Returns the 3D scene's messages of many instants at once: the logger's path.

:class:`InstantsEncoder` gives, per instant, the JSON of the foxglove.FrameTransforms and of
the tendons' foxglove.SceneUpdate that :meth:`bws_mj.mcap.scene3d.DeviceScene.transforms`
and :meth:`~bws_mj.mcap.scene3d.DeviceScene.tendon_lines` give, written from templates
(:func:`bws_mj.mcap.encoding.json_template`) filled with the numbers of all instants
formatted in one call: no dict per message. It poses the scene's model (kinematics only),
instant by instant; the templates and the tendons drawn at each wrapping are kept.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson

from bws_mj.mcap.encoding import float_tokens, hole, json_template
from bws_mj.mcap.scene_entities import frame_transform, pick

#: The drawn tendons at one wrapping: ((tendon, wrap points), ...).
Layout = tuple[tuple[int, int], ...]


@dataclass
class _Posed:
    """The instants posed: the bodies' world positions (m, bodies, 3) and quaternions
    (m, bodies, 4; w x y z), whether each instant is shown, and per instant the drawn
    tendons' wrap points (flat x y z) and their layout."""

    pos: np.ndarray
    quat: np.ndarray
    shown: np.ndarray
    pts: list[np.ndarray]
    layouts: list[Layout]


class InstantsEncoder:
    """Returns the messages of instants of ``scene`` (:meth:`instants`), from templates."""

    def __init__(self, scene: Any):  # a bws_mj.mcap.scene3d.DeviceScene (which imports this)
        self.scene = scene
        self._templates: dict[Any, tuple[bytes, Any]] = {}
        #: (wrap addresses, wrap counts) -> (the drawn tendons' layout, their points' rows)
        self._gather: dict[tuple[int, ...], tuple[Layout, np.ndarray]] = {}

    def instants(
        self, ns: Sequence[int], poses: np.ndarray, force_n: np.ndarray,
        extra: Sequence[Mapping[str, Any]] = (), *,
        pulley_angles: np.ndarray | None = None, tensions: np.ndarray | None = None,
    ) -> list[tuple[bytes, bytes] | None]:
        """Returns, per instant, (FrameTransforms JSON, tendons' SceneUpdate JSON), None
        where it is not shown: :meth:`bws_mj.mcap.scene3d.DeviceScene.instants`."""
        m = len(ns)
        if m == 0:
            return []
        poses = np.asarray(poses, dtype=float)
        posed = self._pose_all(poses, pulley_angles)
        tf_vals = self._tf_values(posed, extra)
        posed.shown &= np.all(np.isfinite(tf_vals), axis=1)
        f = np.asarray(force_n, dtype=float).reshape(m)
        line_vals = self._line_values(posed, f, tensions)
        return self._encode(ns, posed, tf_vals, line_vals, extra,
                            labels=(f.tolist(), poses[:, 3].tolist()))

    def _pose_all(self, poses: np.ndarray, pulley_angles: np.ndarray | None) -> _Posed:
        """Poses the model at each instant (kinematics only) and reads its bodies and the
        drawn tendons' wrap points; an instant whose pose is not finite is not shown."""
        sc = self.scene
        d = sc.data
        m = poses.shape[0]
        nb = len(sc.body_frames) - 1
        posed = _Posed(np.zeros((m, nb + 1, 3)), np.zeros((m, nb + 1, 4)),
                       np.zeros(m, dtype=bool), [], [])
        nw = len(sc.wheel_qpos)
        angles = (np.zeros((m, nw)) if pulley_angles is None or nw == 0
                  else np.asarray(pulley_angles, dtype=float).reshape(m, nw))
        finite = (np.all(np.isfinite(poses), axis=1) & np.all(np.isfinite(angles), axis=1)).tolist()
        real = [(j, adr) for j, adr in enumerate(sc.wheel_qpos) if adr >= 0]
        qpos = d.qpos
        replay = sc.kinematics_replayer()
        wrap = d.wrap_xpos.reshape(-1, 3)
        xpos, xquat, wrapadr, wrapnum = d.xpos, d.xquat, d.ten_wrapadr, d.ten_wrapnum  # views
        gather = self._gather
        angle_rows = angles.tolist()
        for i, pose in enumerate(poses.tolist()):
            if not finite[i]:
                posed.pts.append(np.zeros(0))
                posed.layouts.append(())
                continue
            for j, adr in real:
                qpos[adr] = angle_rows[i][j]
            # Kinematics only (replay_pose): the picture needs no dynamics.
            replay(*pose)
            posed.shown[i] = True
            posed.pos[i] = xpos
            posed.quat[i] = xquat
            key = (*wrapadr.tolist(), *wrapnum.tolist())
            hit = gather.get(key)
            if hit is None:  # the tendons drawn at this wrapping, and their points' rows
                drawn = sc.drawn_tendons()
                idx = np.array([a for _, _, adr, num in drawn for a in range(adr, adr + num)],
                               dtype=np.int64)
                hit = gather[key] = (tuple((t, num) for t, _, _, num in drawn), idx)
            posed.layouts.append(hit[0])
            posed.pts.append(wrap[hit[1]].ravel())
        return posed

    @staticmethod
    def _tf_values(posed: _Posed, extra: Sequence[Mapping[str, Any]]) -> np.ndarray:
        """Returns (m, 7 per frame) the transforms' numbers: each body's translation and
        rotation x y z w, then those of the frames ``extra`` (the same at every instant)."""
        m, nb = posed.pos.shape[0], posed.pos.shape[1] - 1
        ex = [[*(float(tf["translation"][k]) for k in "xyz"),
               *(float(tf["rotation"][k]) for k in "xyzw")] for tf in extra]
        tf_vals = np.concatenate(
            [posed.pos[:, 1:], posed.quat[:, 1:, [1, 2, 3, 0]]], axis=2).reshape(m, 7 * nb)
        if ex:
            tf_vals = np.hstack([tf_vals, np.tile(np.ravel(ex), (m, 1))])
        return tf_vals

    def _line_values(self, posed: _Posed, f: np.ndarray,
                     tensions: np.ndarray | None) -> list[np.ndarray]:
        """Returns per instant the numbers of its tendons' SceneUpdate: the wrap points,
        then r g b a of each coloured tendon (by ``tensions``, or by the rope force f)."""
        sc = self.scene
        m, nc = f.shape[0], len(sc.colored)
        tens = (np.repeat(f[:, None], nc, axis=1) if tensions is None or not sc.section_ids
                else np.asarray(tensions, dtype=float).reshape(m, nc))
        rgba = sc.tension_rgbas(tens).reshape(m, 4 * nc)
        return [np.concatenate([p, c]) for p, c in zip(posed.pts, rgba)]

    def _encode(self, ns: Sequence[int], posed: _Posed, tf_vals: np.ndarray,
                line_vals: list[np.ndarray], extra: Sequence[Mapping[str, Any]], *,
                labels: tuple[list[float], list[float]]) -> list[tuple[bytes, bytes] | None]:
        """Returns the instants' JSON from the templates, None for one not shown (a number
        not finite); ``labels``: the rope force [N] and torso height [m] of each."""
        m = len(line_vals)
        shown = posed.shown
        lens = np.fromiter(map(len, line_vals), dtype=np.int64, count=m)  # >= 4: the colour
        offs = np.zeros(m, dtype=np.int64)
        np.cumsum(lens[:-1], out=offs[1:])
        flat = np.concatenate(line_vals)
        shown &= np.logical_and.reduceat(np.isfinite(flat), offs)  # all of each instant's
        tf_tmpl, tf_holes = self.tf_template(tuple(str(tf["child_frame_id"]) for tf in extra))
        pick_tf = pick(tf_holes)
        tf_vals[~shown] = 0.0
        tf_toks = float_tokens(tf_vals)
        flat[np.repeat(~shown, lens)] = 0.0
        line_toks = float_tokens(flat)
        fl, z = labels
        w = tf_vals.shape[1]
        out: list[tuple[bytes, bytes] | None] = []
        at = 0
        for i in range(m):
            n_line = len(line_vals[i])
            lt, at = line_toks[at : at + n_line], at + n_line
            if not shown[i]:
                out.append(None)
                continue
            sec, nsec = divmod(int(ns[i]), 1_000_000_000)
            st = [b"%d" % sec, b"%d" % nsec]
            toks = st + tf_toks[i * w : (i + 1) * w]
            ln_tmpl, pick_ln = self.lines_template(posed.layouts[i])
            ltoks = st + lt
            ltoks.append(orjson.dumps(self.scene.label_text(fl[i], z[i])))
            out.append((tf_tmpl % pick_tf(toks), ln_tmpl % pick_ln(ltoks)))
        return out

    def tf_template(self, extra: tuple[str, ...]) -> tuple[bytes, tuple[int, ...]]:
        """Returns the template of a FrameTransforms of the bodies and the frames extra:
        holes 0, 1: sec, nsec; then 7 per frame (translation x y z, rotation x y z w)."""
        key = ("tf", extra)
        hit = self._templates.get(key)
        if hit is None:
            st = {"sec": hole(0), "nsec": hole(1)}
            frames = self.scene.body_frames[1:] + list(extra)
            tfs = [frame_transform(st, f, [hole(2 + 7 * j + c) for c in range(3)],
                                   [hole(5 + 7 * j + c) for c in range(4)])
                   for j, f in enumerate(frames)]
            hit = self._templates[key] = json_template({"transforms": tfs})
        return hit

    def lines_template(self, layout: Layout) -> tuple[bytes, Any]:
        """Returns the template of the tendons' SceneUpdate for a layout ((tendon, wrap
        points), ...) and f(tokens) -> its arguments (:func:`pick`): holes 0, 1: sec, nsec;
        then each tendon's points x y z in turn; then r g b a of each coloured tendon (the
        rope, or the sections: ``colored``); then the harness label's text."""
        key = ("lines", layout)
        hit = self._templates.get(key)
        if hit is None:
            sc = self.scene
            st = {"sec": hole(0), "nsec": hole(1)}
            names = dict(sc.tendons)
            h = 2
            ents = []
            n_pts = sum(num for _, num in layout)
            base = 2 + 3 * n_pts
            colors = {t: {c: hole(base + 4 * k + j) for j, c in enumerate("rgba")}
                      for k, t in enumerate(sc.colored)}
            for t, num in layout:
                pts = []
                for _ in range(num):
                    pts.append({"x": hole(h), "y": hole(h + 1), "z": hole(h + 2)})
                    h += 3
                rgba = colors.get(t, sc.model.tendon_rgba[t])
                ents.append(sc.tendon_entity(st, t, names[t], pts, rgba))
            ents.append(sc.label_entity(st, hole(base + 4 * len(sc.colored))))
            tmpl, holes = json_template({"deletions": [], "entities": ents})
            hit = self._templates[key] = (tmpl, pick(holes))
        return hit
