"""Returns the MuJoCo scene that `bws render` draws, posed from logged rows.

The scene comes from the MJCF plant (``bws_mj.mujoco_plant.scene_model(params)`` and
``replay_pose(data, motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m)``). Until that
module exists, a small stand-in of the same mechanism is used (:data:`STANDIN_XML`): it
only serves drawing, it has no dynamics of its own.

Importing this module does not import mujoco (the render worker must choose the OpenGL
backend first); :func:`load_scene` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from bws_mj.params import ParamSet

#: Name of the rope tendon (coloured red while the rope is slack).
ROPE_TENDON = "rope"

#: A stand-in of the device (Figs. 2-4 of the paper), for drawing only: a rail at 2 m,
#: the servo and ball screw at x = 0, trolley 1 on the screw, springs to trolley 2 with
#: the moving pulley, a fixed pulley at x = 1.2 m and the rope down to the harness.
STANDIN_XML = """
<mujoco model="bws_standin">
  <visual><global offwidth="1920" offheight="1080"/><quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.72 0.74 0.77"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="6 6"/>
    <material name="frame" rgba="0.45 0.47 0.5 1"/>
    <material name="motor" rgba="0.1 0.1 0.12 1"/>
    <material name="screw" rgba="0.75 0.75 0.78 1" specular="0.8"/>
    <material name="trolley1" rgba="0.15 0.45 0.85 1"/>
    <material name="trolley2" rgba="0.95 0.55 0.1 1"/>
    <material name="pulley" rgba="0.3 0.3 0.32 1"/>
    <material name="torso" rgba="0.55 0.75 0.55 1"/>
    <material name="harness" rgba="0.85 0.2 0.6 1"/>
  </asset>
  <worldbody>
    <light name="key" pos="0.6 -2 3.5" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor"/>
    <geom name="rail" type="box" pos="0.6 0 2.08" size="0.8 0.04 0.02" material="frame"/>
    <geom name="post" type="box" pos="-0.2 0 1.04" size="0.04 0.04 1.04" material="frame"/>
    <camera name="side" pos="0.65 -3.4 1.15" xyaxes="1 0 0 0 0 1" fovy="42"/>
    <camera name="close" pos="0.6 -1.8 1.95" xyaxes="1 0 0 0 0 1" fovy="36"/>
    <body name="motor" pos="0 0 2">
      <joint name="motor" type="hinge" axis="1 0 0"/>
      <geom name="motor_can" type="cylinder" size="0.06 0.08" pos="-0.08 0 0" euler="0 90 0"
            material="motor"/>
      <geom name="screw" type="cylinder" size="0.012 0.3" pos="0.3 0 0" euler="0 90 0"
            material="screw"/>
      <geom name="screw_mark" type="box" size="0.3 0.004 0.016" pos="0.3 0 0" rgba="0.2 0.2 0.2 1"/>
    </body>
    <body name="trolley1" pos="0.3 0 2">
      <joint name="trolley1" type="slide" axis="1 0 0"/>
      <geom name="trolley1" type="box" size="0.05 0.06 0.05" material="trolley1"/>
      <site name="spring_a1" pos="0.05 -0.03 0"/><site name="spring_b1" pos="0.05 0.03 0"/>
    </body>
    <body name="trolley2" pos="0.75 0 2">
      <joint name="trolley2" type="slide" axis="1 0 0"/>
      <geom name="trolley2" type="box" size="0.06 0.07 0.05" material="trolley2"/>
      <site name="spring_a2" pos="-0.06 -0.03 0"/><site name="spring_b2" pos="-0.06 0.03 0"/>
      <geom name="pulley_moving" type="cylinder" size="0.05 0.01" pos="0 0 -0.1" euler="90 0 0"
            material="pulley"/>
      <site name="pm_side" pos="-0.08 0 -0.1"/>
    </body>
    <site name="anchor" pos="1.3 0 1.95" size="0.015"/>
    <site name="rope_mid" pos="1.2 0 1.85" size="0.004"/>
    <geom name="pulley_fixed" type="cylinder" size="0.05 0.01" pos="1.3 0 1.8" euler="90 0 0"
          material="pulley"/>
    <site name="pf_side" pos="1.36 0 1.86"/>
    <body name="torso" mocap="true" pos="1.35 0 1.05">
      <geom name="torso" type="capsule" size="0.15 0.22" material="torso"/>
      <geom name="harness" type="box" size="0.17 0.17 0.03" pos="0 0 0.12" material="harness"/>
      <site name="harness" pos="0 0 0.45" size="0.015"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="rope" width="0.006" rgba="0.9 0.85 0.2 1">
      <site site="anchor"/><geom geom="pulley_moving" sidesite="pm_side"/><site site="rope_mid"/>
      <geom geom="pulley_fixed" sidesite="pf_side"/><site site="harness"/>
    </spatial>
    <spatial name="spring_a" width="0.008" rgba="0.2 0.75 0.3 1">
      <site site="spring_a1"/><site site="spring_a2"/></spatial>
    <spatial name="spring_b" width="0.008" rgba="0.2 0.75 0.3 1">
      <site site="spring_b1"/><site site="spring_b2"/></spatial>
  </tendon>
</mujoco>
"""


@dataclass
class Scene:
    """Returns a posable scene: model, data and a replay function.

    ``replay(motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m)`` sets the pose and
    runs mj_forward. ``source`` is "mjcf" (the MJCF plant's scene) or "stand-in".
    """

    model: Any
    data: Any
    replay: Callable[[float, float, float, float], None]
    source: str
    rope_id: int = -1
    rope_rgba: np.ndarray = field(default_factory=lambda: np.zeros(4))

    def camera_names(self) -> list[str]:
        """Returns the names of the model's cameras (unnamed ones as their index)."""
        import mujoco

        names = []
        for i in range(self.model.ncam):
            n = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, i)
            names.append(n if n else str(i))
        return names

    def body_transforms(self) -> list[dict[str, Any]]:
        """Returns the world pose of every named body (foxglove.FrameTransform fields).

        Translation [m], rotation as a unit quaternion {x, y, z, w} (MuJoCo stores w first).
        """
        import mujoco

        out = []
        for i in range(1, self.model.nbody):
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, i)
            if not name:
                continue
            p = self.data.xpos[i]
            q = self.data.xquat[i]
            out.append({
                "parent_frame_id": "world",
                "child_frame_id": name,
                "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
                "rotation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]), "w": float(q[0])},
            })
        return out


def _standin(params: ParamSet) -> tuple[Any, Any, Callable[[float, float, float, float], None]]:
    import mujoco

    model = mujoco.MjModel.from_xml_string(STANDIN_XML)
    data = mujoco.MjData(model)
    jm = model.joint("motor").qposadr[0]
    j1 = model.joint("trolley1").qposadr[0]
    j2 = model.joint("trolley2").qposadr[0]
    mocap = model.body("torso").mocapid[0]
    z0 = float(model.body("torso").pos[2])

    def replay(motor_angle_rad: float, trolley1_x_m: float, trolley2_x_m: float, torso_z_m: float) -> None:
        data.qpos[jm] = math.remainder(motor_angle_rad, 2.0 * math.pi)
        data.qpos[j1] = trolley1_x_m
        data.qpos[j2] = trolley2_x_m
        data.mocap_pos[mocap, 2] = z0 + torso_z_m
        mujoco.mj_forward(model, data)

    return model, data, replay


def load_scene(params: ParamSet, *, standin: bool = False) -> Scene:
    """Returns the scene of the MJCF plant for ``params`` (or the stand-in, see module doc)."""
    import mujoco

    model = data = replay = None
    source = "stand-in"
    if not standin:
        import importlib

        try:
            mujoco_plant = importlib.import_module("bws_mj.mujoco_plant")
        except ModuleNotFoundError as exc:
            if exc.name != "bws_mj.mujoco_plant":
                raise
            mujoco_plant = None
        if mujoco_plant is not None and hasattr(mujoco_plant, "scene_model"):
            model = mujoco_plant.scene_model(params)
            data = mujoco.MjData(model)
            pose = mujoco_plant.replay_pose

            def replay(a: float, x1: float, x2: float, z: float) -> None:
                pose(data, a, x1, x2, z)

            source = "mjcf"
    if model is None:
        model, data, replay = _standin(params)
    rope_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, ROPE_TENDON)
    rgba = model.tendon_rgba[rope_id].copy() if rope_id >= 0 else np.zeros(4)
    scene = Scene(model=model, data=data, replay=replay, source=source, rope_id=rope_id, rope_rgba=rgba)
    replay(0.0, 0.0, 0.0, 0.0)
    return scene
