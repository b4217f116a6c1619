"""Returns offscreen videos of closed-loop runs on the multibody scene (``bws render``).

Pipeline (one run, :func:`render_scenario`):

1. the scenario runs (normally on the MuJoCo plant) through :func:`bws_mj.runner.run_and_save`,
   logged at ``max(log rate, fps / speed)`` so that every video frame has a row;
2. frame i shows simulation time ``i * speed / fps``: the logged row nearest to it
   (:mod:`bws_mj.render.frames`);
3. each row's pose (motor angle, trolley positions, torso height) is replayed on the
   scene and drawn by a render worker process (:mod:`bws_mj.render.worker`, started by
   :mod:`bws_mj.render.client`) that chose its OpenGL backend before importing mujoco; the
   parent keeps one frame in flight so that drawing (worker) and overlay plus encoding
   (parent) overlap on two cores;
4. an overlay (:mod:`bws_mj.render.overlay`) adds time, set and actual rope force, torque,
   a live force plot, and warnings for a slack rope (also drawn red in 3D) and a fall, at
   the run's ``params.safety`` thresholds;
5. frames are encoded as H.264 (:mod:`bws_mj.render.video`: libx264, yuv420p, no B-frames,
   ``+faststart``) into the MP4, and, with MCAP on, also logged as foxglove.CompressedVideo
   (Annex B, key frames carry SPS/PPS) in the frame of the render camera, which the MCAP's
   3D scene holds with its foxglove.CameraCalibration; the logger holds the rows back until
   the frames of their time are written, so that the file is in log-time order.

Side files go to ``FILE.d/`` next to ``FILE.mp4`` (``metrics.json`` with a ``render``
section, ``timeseries.csv``, ``run.mcap``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import signal
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bws_mj.errors import BwsError
from bws_mj.interrupts import RECEIVED
from bws_mj.mcap.provenance import source_date_epoch
from bws_mj.render.client import RenderWorker, WorkerLauncher
from bws_mj.render.frames import POSE_COLUMNS, frame_rows, log_poses
from bws_mj.render.overlay import Overlay
from bws_mj.render.settings import RenderSettings, check_out_path, sidecar_dir
from bws_mj.render.video import EncodedFrame, Mp4Writer
from bws_mj.runspec import RunSpec


@contextlib.contextmanager
def _deferred_interrupts() -> Iterator[dict[str, bool]]:
    """Yields a flag set by SIGINT or SIGTERM, so that the frame loop stops between frames.

    A second signal raises KeyboardInterrupt at once (for a worker that does not answer).
    """
    state = {"stop": False}

    def on_signal(signum: int, frame: Any) -> None:
        if state["stop"]:
            raise KeyboardInterrupt
        state["stop"] = True
        RECEIVED.append(signum)  # for the exit code (bws_mj.interrupts.exit_code)

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread: signals stay as they are
            pass
    try:
        yield state
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


#: The render statistics that are wall times (left out of reproducible outputs).
_WALL_STATS = ("worker_start_s", "render_wall_s", "frames_per_s", "draw_s", "wait_s",
               "overlay_s", "encode_s", "mcap_s", "simulation_wall_s")


def _reproducible_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """Returns the render statistics to record: as they are, or where outputs are
    reproducible (SOURCE_DATE_EPOCH, --deterministic) without wall times and with the
    video's and side folder's names instead of their paths (the same bytes wherever the
    files are written)."""
    if source_date_epoch() is None:
        return stats
    out = {k: v for k, v in stats.items() if k not in _WALL_STATS}
    for k in ("video", "sidecar_dir"):
        if isinstance(out.get(k), str):
            out[k] = Path(out[k]).name
    return out


def render_video(
    result: Any,
    out_mp4: Path,
    settings: RenderSettings,
    worker: RenderWorker,
    *,
    scene: Any = None,
    logger: Any = None,
    label: str = "",
) -> dict[str, Any]:
    """Writes the MP4 of a run (``result``: a :class:`bws_mj.loop.RunResult`); returns statistics.

    With ``logger`` (a RunLogger) each frame also goes to MCAP as video, in the frame of the
    camera drawn (``scene``, a :class:`bws_mj.render.scene.Scene`, names it where
    ``settings.camera`` is None); the logger's 3D scene gives the body transforms. The statistics
    (frames, sizes, rates, time shares [s]) go into metrics.json's ``render`` section.
    A rope force at or below ``result.params.safety.slack_force_n`` is drawn slack.
    An interrupt (SIGINT, SIGTERM) stops at the current frame and keeps a playable file.
    """
    data, cols = result.data, result.columns
    rows = frame_rows(data[:, 0], settings) if len(data) else np.zeros(0, dtype=np.int64)
    poses = log_poses(data, cols) if len(data) else np.zeros((0, len(POSE_COLUMNS)))
    force = data[:, list(cols).index("force_N")] if len(data) else np.zeros(0)
    safety = result.params.safety
    overlay = (
        Overlay(data, cols, settings.width, settings.height, safety=safety, label=label,
                ended=result.metrics.get("ended", "completed"), speed=settings.speed)
        if len(data)
        else None
    )
    log_video = logger is not None and hasattr(logger, "log_video_frame")
    frame_id = _video_frame_id(settings, scene, logger, log_video)
    t_frame = data[rows, 0] if len(rows) else np.zeros(0)
    times = {"draw_s": 0.0, "wait_s": 0.0, "overlay_s": 0.0, "encode_s": 0.0, "mcap_s": 0.0}
    wall0 = time.perf_counter()

    def emit(frames: list[EncodedFrame]) -> None:
        if not log_video:
            return
        t0 = time.perf_counter()
        for ef in frames:
            logger.log_video_frame(
                float(t_frame[ef.index]), ef.data, frame_id=frame_id, format="h264"
            )
        times["mcap_s"] += time.perf_counter() - t0

    def ask(i: int) -> None:
        j = rows[i]
        worker.request(poses[j], bool(force[j] <= safety.slack_force_n))

    writer = Mp4Writer(out_mp4, settings.width, settings.height, settings.frame_rate,
                       crf=settings.crf, preset=settings.preset)
    try:
        video_ended = _draw_frames(len(rows), rows, settings, worker, overlay, writer, ask, emit,
                                   times)
    finally:
        writer.close()
    return _video_stats(out_mp4, settings, worker, writer.frames_written, rows, t_frame,
                        time.perf_counter() - wall0, times, video_ended, log_video,
                        force <= safety.slack_force_n)


def _video_stats(out_mp4: Path, settings: RenderSettings, worker: RenderWorker, done: int,
                 rows: np.ndarray, t_frame: np.ndarray, wall: float, times: dict[str, float],
                 video_ended: str, log_video: bool, slack: np.ndarray) -> dict[str, Any]:
    """Returns the video's statistics (metrics.json's ``render``)."""
    n = len(rows)
    return {
        "video": str(out_mp4),
        "ended": video_ended,
        "frames": int(done),
        "frames_planned": int(n),
        "width_px": settings.width,
        "height_px": settings.height,
        "fps": float(settings.frame_rate),
        "speed": settings.speed,
        "video_duration_s": done / float(settings.frame_rate),
        "max_frame_time_error_s": (
            float(np.max(np.abs(t_frame - np.arange(n) * settings.frame_period_sim_s)))
            if n
            else 0.0
        ),
        "camera": settings.camera,
        "backend": worker.backend,
        "gl_renderer": worker.info.get("gl_renderer", ""),
        "worker_start_s": worker.info.get("start_s"),
        "high_quality": settings.high_quality,
        "render_wall_s": wall,
        "frames_per_s": done / wall if wall > 0 else None,
        **{k: v for k, v in times.items()},
        "mcap_video": bool(log_video),
        "slack_frames": int(np.sum(slack[rows[:done]])) if done else 0,
    }


def _video_frame_id(settings: RenderSettings, scene: Any, logger: Any, log_video: bool) -> str:
    """Returns the frame the MCAP video is in: the camera as a frame of the 3D scene with its
    calibration, so that the video overlays it (the one the worker draws: the scene's first
    camera for None, the free one where the scene has none: bws_mj.render.worker)."""
    cam = settings.camera
    if cam is None and scene is not None:
        cam = scene.camera_names()[0] if scene.camera_names() else "free"
    if log_video and cam is not None and getattr(logger, "scene", None) is not None:
        return logger.log_camera(cam, width=settings.width, height=settings.height)
    return settings.camera or "camera"


def _draw_frames(n: int, rows: np.ndarray, settings: RenderSettings, worker: RenderWorker,
                 overlay: Any, writer: Mp4Writer, ask: Any, emit: Any,
                 times: dict[str, float]) -> str:
    """Draws, overlays and encodes the n frames (one drawn while the previous is encoded);
    returns how the video ended ("interrupted" where a signal stopped it)."""
    h, w = settings.height, settings.width
    bufs = [np.empty((h, w, 3), dtype=np.uint8) for _ in range(2)]
    video_ended = "completed"
    with _deferred_interrupts() as signals:
        try:
            in_flight = 0
            for i in range(min(2, n)):  # one frame drawn while the previous is encoded
                ask(i)
                in_flight += 1
            for i in range(n):
                if signals["stop"]:
                    video_ended = "interrupted"
                    break
                buf = bufs[i % 2]
                t0 = time.perf_counter()
                times["draw_s"] += worker.receive(buf)
                in_flight -= 1
                t1 = time.perf_counter()
                times["wait_s"] += t1 - t0
                if i + 2 < n:
                    ask(i + 2)
                    in_flight += 1
                assert overlay is not None
                overlay.draw(buf, int(rows[i]), last=(i == n - 1))
                t2 = time.perf_counter()
                times["overlay_s"] += t2 - t1
                encoded = writer.write(buf)
                t3 = time.perf_counter()
                times["encode_s"] += t3 - t2
                emit(encoded)
            while in_flight:  # drain answers to requests made ahead
                worker.receive(bufs[0])
                in_flight -= 1
        except KeyboardInterrupt:
            video_ended = "interrupted"
        t0 = time.perf_counter()
        emit(writer.close())
        times["encode_s"] += time.perf_counter() - t0
    return video_ended


def render_scenario(
    spec: RunSpec,
    *,
    out_mp4: Path,
    settings: RenderSettings,
    argv: Sequence[str] | None = None,
    progress: bool | None = None,
    worker_env: dict[str, str] | None = None,
    overwrite: bool = False,
) -> tuple[Any, dict[str, Any]]:
    """Runs the run ``spec`` describes and writes FILE.mp4 and
    FILE.d/{metrics.json,timeseries.csv,run.mcap,manifest.json}.

    Returns (RunResult, render statistics). The worker starts (and the backend is checked)
    before the simulation, so a missing backend fails at once (BackendError, exit 2) and
    leaves no files. FILE.d is written whole (:func:`bws_mj.runner.run_and_save`); an
    existing FILE.mp4 or non-empty FILE.d is refused unless ``overwrite``. The rows are
    logged at least once per frame (the description's log rate is raised to the frame rate
    where it is lower).
    """
    # Here, not at the top: bws --help imports this module (the run records).
    from bws_mj.rundir import check_out
    from bws_mj.runner import run_and_save  # the records floor's runner imports this package

    out_mp4 = check_out_path(out_mp4)
    if out_mp4.exists() and not overwrite:
        raise BwsError(f"--out {str(out_mp4)!r} exists (an older render); valid: a new file, or "
                       "pass --overwrite to replace it and its side files")
    side = check_out(sidecar_dir(out_mp4), overwrite=overwrite, option="the side folder of --out")
    if importlib.util.find_spec("mujoco") is None:
        raise BwsError("bws render needs MuJoCo (the mujoco package), which is missing")
    scene, worker = _scene_and_worker(spec, settings, worker_env)
    # The video is written beside FILE.mp4 and renamed into place with FILE.d: a render that
    # failed leaves no FILE.mp4 (one that was interrupted keeps its frames up to the stop).
    part_mp4 = out_mp4.with_name(f"{out_mp4.stem}.partial-{os.getpid()}.mp4")
    spec = spec.with_(log_rate_hz=max(float(spec.log_rate_hz), 1.0 / settings.frame_period_sim_s))
    sc = spec.scenario
    label = f"{spec.controller_name} | {spec.plant_name} | {sc.reference}/{sc.compensation}"
    stats: dict[str, Any] = {}

    def _render(result: Any, logger: Any) -> None:
        stats.update(render_video(result, part_mp4, settings, worker, scene=scene, logger=logger,
                                  label=f"{label} | {result.metrics['control_rate_hz']:g} Hz"))
        stats["video"] = str(out_mp4)
        stats["simulation_wall_s"] = result.metrics.get("wall_time_s")
        stats["sidecar_dir"] = str(side)
        result.metrics["render"] = _reproducible_stats(stats)

    try:
        with worker:
            result = run_and_save(spec, out=side, argv=argv, progress=progress, after_run=_render,
                                  hold_rows=True, overwrite=overwrite,
                                  keep_data=True)  # the video is drawn from the rows after the run
    except BaseException:
        part_mp4.unlink(missing_ok=True)
        raise
    if part_mp4.exists():
        part_mp4.replace(out_mp4)
    else:  # no frame was drawn: an older FILE.mp4 (--overwrite) is not this run's
        out_mp4.unlink(missing_ok=True)
    return result, stats


def _scene_and_worker(spec: RunSpec, settings: RenderSettings,
                      worker_env: dict[str, str] | None) -> tuple[Any, Any]:
    """Returns this process's scene and the started render worker; the worker starts while
    this process builds its own copy of the scene (an unknown camera is refused, exit 2)."""
    from bws_mj.render.scene import load_scene  # MuJoCo: after the worker chose its GL backend

    effects = spec.run_plant_options() if spec.plant == "mujoco" else {}
    launcher = WorkerLauncher(spec.params, settings, effects=effects, env=worker_env)
    try:
        scene = load_scene(spec.params, effects=effects)
        cams = scene.camera_names()
        if settings.camera not in (None, "free") and settings.camera not in cams:
            raise BwsError(
                f"unknown --camera {settings.camera!r}; valid: {', '.join(cams + ['free'])}"
            )
        return scene, launcher.wait()
    finally:
        launcher.close()
