"""Returns the MuJoCo scene that `bws render` draws, posed from logged rows.

The scene is the MJCF plant's (``bws_mj.plants.mujoco.plant.scene_model(params, **effects)``),
posed by its ``replay_pose(data, motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m)``,
so the video shows the very model that ran (with any plant, the lumped one included).

Importing this module does not import mujoco (the render worker must choose the OpenGL
backend first); :func:`load_scene` does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bws_mj.params import ParamSet

#: Name of the rope tendon (coloured red while the rope is slack).
ROPE_TENDON = "rope"


@dataclass
class Scene:
    """Returns a posable scene: model, data and a replay function.

    ``replay(motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m)`` sets the pose and
    runs mj_forward.
    """

    model: Any
    data: Any
    replay: Callable[[float, float, float, float], None]
    rope_id: int = -1
    rope_rgba: np.ndarray = field(default_factory=lambda: np.zeros(4))

    def camera_names(self) -> list[str]:
        """Returns the names of the model's cameras (unnamed ones as their index)."""
        # Here, not at the top: it loads mujoco, which importing this module does not.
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
        # Here, not at the top: it loads mujoco, which importing this module does not.
        import mujoco

        out = []
        for i in range(1, self.model.nbody):
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, i)
            if not name:
                continue
            p = self.data.xpos[i]
            q = self.data.xquat[i]
            out.append(
                {
                    "parent_frame_id": "world",
                    "child_frame_id": name,
                    "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
                    "rotation": {
                        "x": float(q[1]),
                        "y": float(q[2]),
                        "z": float(q[3]),
                        "w": float(q[0]),
                    },
                }
            )
        return out


def load_scene(params: ParamSet, *, effects: dict[str, Any] | None = None) -> Scene:
    """Returns the scene of the MJCF plant for ``params``, at the pose of t = 0.

    ``effects``: the MuJoCo plant's options (``--compliant-patient`` etc.); those that are
    not model options of the scene (seed, substeps) are left out.
    """
    # Here, not at the top: it loads mujoco, which importing this module does not.
    import mujoco

    from bws_mj.plants.mujoco import plant as mujoco_plant

    eff = {k: v for k, v in (effects or {}).items() if k in mujoco_plant.EFFECTS}
    model = mujoco_plant.scene_model(params, **eff)
    data = mujoco.MjData(model)

    def replay(
        motor_angle_rad: float, trolley1_x_m: float, trolley2_x_m: float, torso_z_m: float
    ) -> None:
        mujoco_plant.replay_pose(data, motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m)

    rope_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, ROPE_TENDON)
    rgba = model.tendon_rgba[rope_id].copy() if rope_id >= 0 else np.zeros(4)
    scene = Scene(model=model, data=data, replay=replay, rope_id=rope_id, rope_rgba=rgba)
    replay(0.0, 0.0, 0.0, 0.0)
    return scene
