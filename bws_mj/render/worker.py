"""Renders poses of the BWS scene offscreen in a process of its own (``bws render``).

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported, and
PyOpenGL from ``PYOPENGL_PLATFORM`` when ``OpenGL`` is. The ``bws`` process has imported
mujoco long before it knows ``--backend``, so the frames are drawn here, in a child
started as ``python -m bws_mj.render BACKEND`` (:mod:`bws_mj.render.__main__`) that sets
both variables before any import of mujoco. The parent
(:class:`bws_mj.render.client.RenderWorker`) speaks this protocol:

- stdin, one JSON line: ``{"params": {...}, "effects": {...}, "width": W, "height": H,
  "camera": NAME|null, "high_quality": bool}``;
- reply, one JSON line: ``{"ok": true, "backend": ..., "gl_renderer": ...}``
  or ``{"ok": false, "kind": "backend"|"setup", "error": "..."}``;
- then per frame, stdin: 6 float64 ``[cmd, motor_angle_rad, trolley1_x_m, trolley2_x_m,
  torso_z_m, rope_slack]`` (cmd 1 renders, 0 ends); reply: 1 float64 (seconds spent
  rendering) and H*W*3 bytes of RGB (rows top to bottom).

The replies go to the original stdout; everything else that writes to fd 1 (library
chatter) is sent to stderr so that it cannot corrupt the protocol.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

from bws_mj.params import ParamSet

BACKENDS = ("egl", "osmesa")
REQUEST_FLOATS = 6
#: RGBA of the rope while it is slack (carries no force).
SLACK_RGBA = (1.0, 0.1, 0.1, 1.0)


def _set_backend(backend: str) -> None:
    os.environ["MUJOCO_GL"] = backend
    os.environ["PYOPENGL_PLATFORM"] = backend


def _read_exact(fh, n: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        chunk = fh.read(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


def main(argv: list[str] | None = None) -> int:
    """Runs the worker loop; returns 0 at the end of the requests, 2 on a setup failure."""
    argv = sys.argv[1:] if argv is None else argv
    backend = argv[0] if argv else ""
    proto = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)  # stray prints of any library go to stderr, not into the protocol
    sys.stdout = sys.stderr

    def reply(obj: dict) -> None:
        proto.write((json.dumps(obj) + "\n").encode())

    if backend not in BACKENDS:
        reply({"ok": False, "kind": "setup", "error": f"unknown backend {backend!r}"})
        return 2
    _set_backend(backend)
    stdin = sys.stdin.buffer
    line = stdin.readline()
    if not line:
        return 2
    cfg = json.loads(line)
    made = _setup(cfg, reply)
    if made is None:
        return 2
    scene, renderer, gl_renderer = made
    handshaken = [False]
    try:
        _serve(cfg, scene, renderer, stdin, proto, reply, backend, gl_renderer, handshaken)
    except BrokenPipeError:
        return 0
    except Exception as exc:  # noqa: BLE001
        msg = f"{type(exc).__name__}: {exc}"
        if handshaken[0]:  # the parent reads frames now: it sees EOF and this line on stderr
            print(f"render worker: {msg}", file=sys.stderr)
        else:
            try:
                reply({"ok": False, "kind": "setup", "error": msg})
            except BrokenPipeError:
                pass
        return 2
    finally:
        renderer.close()  # OSMesa complains at exit without it
    return 0


def _setup(cfg: dict, reply: Any) -> tuple[Any, Any, str] | None:
    """Returns (scene, renderer, GL renderer's name) for the request ``cfg``; None after
    replying the failure (a backend's, or the scene's)."""
    width, height = int(cfg["width"]), int(cfg["height"])
    try:  # mujoco imports the backend's GL bindings now: a missing library fails here
        # Here, not at the top: it loads mujoco, which importing this module does not.
        import mujoco
    except Exception as exc:  # noqa: BLE001 - any failure here is the backend's
        reply({"ok": False, "kind": "backend", "error": f"{type(exc).__name__}: {exc}"})
        return None
    try:
        # Here, not at the top: importing bws_mj.render.scene loads this module (an import cycle).
        from bws_mj.render.scene import load_scene

        scene = load_scene(ParamSet().replace(cfg["params"]), effects=cfg.get("effects") or {})
    except Exception as exc:  # noqa: BLE001 - reported to the parent with its type
        reply({"ok": False, "kind": "setup", "error": f"{type(exc).__name__}: {exc}"})
        return None
    model = scene.model
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    if not cfg.get("high_quality", False):
        # Software GL pays for every sample: 4x multisampling about doubles the frame time.
        model.vis.quality.offsamples = 0
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
        gl_renderer = ""
        try:
            # Here, not at the top: PyOpenGL: only with a GL context.
            from OpenGL import GL

            gl_renderer = (GL.glGetString(GL.GL_RENDERER) or b"").decode(errors="replace")
        except Exception as exc:  # noqa: BLE001 - the name is informative only
            gl_renderer = f"unknown ({type(exc).__name__})"
    except Exception as exc:  # noqa: BLE001 - any failure to get a context is the backend's
        reply({"ok": False, "kind": "backend", "error": f"{type(exc).__name__}: {exc}"})
        return None
    return scene, renderer, gl_renderer


def _camera(cfg: dict, model: Any) -> object:
    """Returns the camera to draw: the scene's first for None, the free one, or by name."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    import mujoco

    cam_name = cfg.get("camera")
    if cam_name in (None, "") and model.ncam > 0:
        return 0
    if cam_name in (None, "", "free"):
        camera = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(model, camera)
        return camera
    return cam_name


def _serve(cfg: dict, scene: Any, renderer: Any, stdin: Any, proto: Any, reply: Any,
           backend: str, gl_renderer: str, handshaken: list[bool]) -> None:
    """Draws one frame up front (the handshake), then a frame per request until the end."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    import mujoco
    import numpy as np

    model, data = scene.model, scene.data
    if not cfg.get("high_quality", False):  # shadows and reflections draw the scene again
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    camera = _camera(cfg, model)
    # One frame up front: a bad camera fails here, inside the handshake.
    renderer.update_scene(data, camera=camera)
    renderer.render()
    reply({"ok": True, "backend": backend, "gl_renderer": gl_renderer})
    handshaken[0] = True
    req_bytes = 8 * REQUEST_FLOATS
    frame = np.empty((int(cfg["height"]), int(cfg["width"]), 3), dtype=np.uint8)
    rope_rgba = scene.rope_rgba.copy()
    while True:
        raw = _read_exact(stdin, req_bytes)
        if raw is None:
            break
        cmd, a, x1, x2, z, slack = np.frombuffer(raw, dtype=np.float64)
        if cmd == 0.0:
            break
        t0 = time.perf_counter()
        scene.replay(float(a), float(x1), float(x2), float(z))
        if scene.rope_id >= 0:
            model.tendon_rgba[scene.rope_id] = SLACK_RGBA if slack > 0.5 else rope_rgba
        renderer.update_scene(data, camera=camera)
        renderer.render(out=frame)
        dt = time.perf_counter() - t0
        proto.write(np.float64(dt).tobytes())
        proto.write(frame.data.cast("B"))
