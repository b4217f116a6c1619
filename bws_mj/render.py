"""Returns offscreen videos of closed-loop runs on the multibody scene (``bws render``).

Pipeline (one run):

1. the scenario runs (normally on the MuJoCo plant) through :func:`bws_mj.loop.simulate`,
   logged at ``max(log rate, fps / speed)`` so that every video frame has a row;
2. frame i shows simulation time ``i * speed / fps``: the logged row nearest to it (so
   the error is at most half a log period, and does not accumulate);
3. each row's pose (motor angle, trolley positions, torso height) is replayed on the
   scene and drawn by a render worker process (:mod:`bws_mj.render_worker`) that chose
   its OpenGL backend before importing mujoco; the parent keeps one frame in flight so
   that drawing (worker) and overlay plus encoding (parent) overlap on two cores;
4. an overlay adds time, set and actual rope force, torque, a live force plot, and
   warnings for a slack rope (also drawn red in 3D) and a fall;
5. frames are encoded as H.264 (libx264, yuv420p, no B-frames, ``+faststart``) into the
   MP4, and, with MCAP on, also logged as foxglove.CompressedVideo (Annex B, key frames
   carry SPS/PPS) with the bodies' poses as foxglove.FrameTransforms.

Side files go to ``FILE.d/`` next to ``FILE.mp4`` (``metrics.json`` with a ``render``
section, ``timeseries.csv``, ``run.mcap``).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Self, cast

import numpy as np

from bws_mj.errors import BackendError, BwsError
from bws_mj.params import ParamSet
from bws_mj.render_worker import BACKENDS, REQUEST_FLOATS

#: Rope force [N] at or below which the rope is drawn and flagged as slack.
SLACK_FORCE_N = 1.0
#: Drop of the torso below its gait path [m] flagged as a fall (Andago's default
#: fall limit of 7 cm, PAPER_NOTES.md).
FALL_DROP_M = 0.07
#: Width of the live force plot [s of simulation].
PLOT_WINDOW_S = 4.0
#: Key frame interval of the video [s of video] (seeking in players and Foxglove).
KEYFRAME_INTERVAL_S = 2.0
MIN_SIZE_PX, MAX_SIZE_PX = 16, 4096
MAX_FPS = 240.0
#: How long the worker may take to start and draw its first frame [s].
WORKER_START_TIMEOUT_S = 120.0
#: The message that tells how to get a backend.
INSTALL_HINT = (
    "install one: software EGL `apt-get install -y libegl1 libgl1-mesa-dri` (Mesa), "
    "OSMesa `apt-get install -y libosmesa6`; with a GPU, its driver's EGL is used"
)

POSE_COLUMNS = ("motor_angle_rad", "trolley1_x_m", "trolley2_x_m", "torso_z_m")


@dataclass(frozen=True)
class RenderSettings:
    """Returns validated video settings.

    ``width``/``height`` [px] (even, for yuv420p), ``fps`` [frames per s of video],
    ``speed`` (simulated s per s of video), ``camera`` (a camera of the scene, "free", or
    None for the scene's first camera), ``backend`` ("egl", "osmesa", or None: egl, then
    osmesa), ``high_quality`` (shadows, reflections and 4x multisampling: about 10x
    slower in software GL), ``crf``/``preset`` of libx264.
    """

    width: int = 1280
    height: int = 720
    fps: float = 30.0
    speed: float = 1.0
    camera: str | None = None
    backend: str | None = None
    high_quality: bool = False
    crf: int = 23
    preset: str = "veryfast"

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise BwsError(f"--{name} must be an integer number of pixels, got {v!r}")
            if not MIN_SIZE_PX <= v <= MAX_SIZE_PX:
                raise BwsError(
                    f"--{name} must be between {MIN_SIZE_PX} and {MAX_SIZE_PX} px, got {v}"
                )
            if v % 2:
                raise BwsError(
                    f"--{name} must be even (H.264 in yuv420p halves the colour resolution), "
                    f"got {v}; use {v - 1} or {v + 1}"
                )
        if not (math.isfinite(self.fps) and 0 < self.fps <= MAX_FPS):
            raise BwsError(f"--fps must be a number in (0, {MAX_FPS:g}], got {self.fps!r}")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise BwsError(f"--speed must be a finite number > 0, got {self.speed!r}")
        if self.backend is not None and self.backend not in BACKENDS:
            raise BwsError(f"unknown --backend {self.backend!r}; valid: {', '.join(BACKENDS)}")
        if not 0 <= self.crf <= 51:
            raise BwsError(f"crf must be in 0..51, got {self.crf}")

    @property
    def frame_rate(self) -> Fraction:
        """Returns fps as an exact fraction (the video's time base is 1/fps)."""
        return Fraction(self.fps).limit_denominator(1001)

    @property
    def frame_period_sim_s(self) -> float:
        """Returns the simulated time between two frames [s]: speed / fps."""
        return self.speed / float(self.frame_rate)


def sidecar_dir(out_mp4: Path) -> Path:
    """Returns the folder of a video's side files: ``DIR/NAME.d`` for ``DIR/NAME.mp4``."""
    out_mp4 = Path(out_mp4)
    return out_mp4.with_name(out_mp4.stem + ".d")


def check_out_path(out_mp4: Path) -> Path:
    """Returns ``out_mp4`` after checking that it names an .mp4 file that can be written."""
    out_mp4 = Path(out_mp4)
    if out_mp4.suffix.lower() != ".mp4":
        raise BwsError(f"--out must name an .mp4 file, got {str(out_mp4)!r}")
    if out_mp4.is_dir():
        raise BwsError(f"--out {str(out_mp4)!r} is a directory; expected FILE.mp4")
    try:
        out_mp4.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BwsError(
            f"cannot create the folder of --out {str(out_mp4)!r}: {exc.strerror}"
        ) from None
    return out_mp4


def frame_rows(t_s: np.ndarray, settings: RenderSettings) -> np.ndarray:
    """Returns, for each video frame, the index of the logged row it shows.

    Frame i shows simulated time i * speed / fps; it takes the row nearest to that time.
    There are floor(t_last * fps / speed) + 1 frames, t_last the last row's time [s], so a
    run of D simulated seconds logged up to D - dt gives D * fps / speed frames.
    """
    t_s = np.asarray(t_s, dtype=float)
    if t_s.size == 0:
        return np.zeros(0, dtype=np.int64)
    period = settings.frame_period_sim_s
    n = math.floor(t_s[-1] / period + 1e-6) + 1
    target = np.arange(n) * period
    j = np.searchsorted(t_s, target)
    j = np.clip(j, 1, t_s.size - 1) if t_s.size > 1 else np.zeros(n, dtype=np.int64)
    if t_s.size > 1:
        left_closer = (target - t_s[j - 1]) <= (t_s[j] - target)
        j = np.where(left_closer, j - 1, j)
    return j.astype(np.int64)


# ---------------------------------------------------------------------------------------
# Render worker (the OpenGL side)


class RenderWorker:
    """Returns a handle on a render worker process (see :mod:`bws_mj.render_worker`).

    Use as a context manager; :meth:`request` sends a pose, :meth:`receive` reads the next
    frame (H, W, 3) uint8. Requests are answered in order, so several may be in flight.
    """

    def __init__(
        self,
        params: ParamSet,
        settings: RenderSettings,
        backend: str,
        *,
        effects: dict[str, Any] | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.params = params
        self.effects = dict(effects or {})
        self.settings = settings
        self.backend = backend
        self.env = env
        self.info: dict[str, Any] = {}
        self.proc: subprocess.Popen[bytes] | None = None
        self._stderr: Any = None
        self._t_launch = 0.0
        self._frame_bytes = settings.width * settings.height * 3

    def start(self) -> dict[str, Any]:
        """Starts the worker and waits for its first frame; returns its handshake.

        Raises BackendError when the backend gives no context, BwsError on other failures.
        """
        self.launch()
        return self.wait_ready()

    def launch(self) -> None:
        """Starts the worker process and sends its set-up, without waiting for it."""
        env = dict(os.environ if self.env is None else self.env)
        env["MUJOCO_GL"] = self.backend
        env["PYOPENGL_PLATFORM"] = self.backend
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - closed by close()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bws_mj.render_worker", self.backend],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            env=env,
        )
        cfg = {
            "params": self.params.to_dict(),
            "effects": self.effects,
            "width": self.settings.width,
            "height": self.settings.height,
            "camera": self.settings.camera,
            "high_quality": self.settings.high_quality,
        }
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write((json.dumps(cfg) + "\n").encode())
            self.proc.stdin.flush()
        except BrokenPipeError:
            pass
        self._t_launch = time.perf_counter()

    def wait_ready(self) -> dict[str, Any]:
        """Waits for the launched worker's handshake (its first frame drawn); returns it."""
        assert self.proc is not None and self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], WORKER_START_TIMEOUT_S)
        line = self.proc.stdout.readline() if ready else b""
        try:
            reply = json.loads(line) if line else None
        except json.JSONDecodeError:
            reply = None
        if not reply or not reply.get("ok"):
            kind = (reply or {}).get("kind", "backend")
            err = (reply or {}).get("error") or self._stderr_tail() or "no reply"
            self.close()
            if kind == "backend":
                raise BackendError(f"{self.backend}: {err}")
            raise BwsError(f"render worker ({self.backend}) failed to start: {err}")
        self.info = dict(reply, start_s=time.perf_counter() - self._t_launch)
        return self.info

    def request(self, pose: Sequence[float], slack: bool) -> None:
        """Sends one pose [motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m]."""
        assert self.proc is not None and self.proc.stdin is not None
        msg = np.array([1.0, *pose, 1.0 if slack else 0.0], dtype=np.float64)
        assert msg.size == REQUEST_FLOATS
        try:
            self.proc.stdin.write(msg.tobytes())
            self.proc.stdin.flush()
        except BrokenPipeError:
            raise self._died() from None

    def receive(self, out: np.ndarray) -> float:
        """Reads the next frame into ``out`` (H, W, 3) uint8; returns its drawing time [s]."""
        assert self.proc is not None and self.proc.stdout is not None
        stdout = cast(io.BufferedReader, self.proc.stdout)
        head = stdout.read(8)
        if len(head) != 8:
            raise self._died()
        view = out.data.cast("B")
        got = 0
        while got < self._frame_bytes:
            n = stdout.readinto(view[got:])
            if not n:
                raise self._died()
            got += n
        return float(np.frombuffer(head, dtype=np.float64)[0])

    def close(self) -> None:
        """Ends the worker (idempotent), also one still busy answering requests."""
        proc, self.proc = self.proc, None
        if proc is not None:
            with contextlib.suppress(BrokenPipeError, OSError, ValueError):
                assert proc.stdin is not None
                proc.stdin.write(np.zeros(REQUEST_FLOATS).tobytes())
                proc.stdin.close()
            if proc.stdout is not None:
                proc.stdout.close()  # a worker blocked writing a frame gets EPIPE and ends
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def __enter__(self) -> Self:
        if self.proc is None:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _stderr_tail(self, n: int = 600) -> str:
        if self._stderr is None:
            return ""
        if self.proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=2)
        self._stderr.seek(0)
        text = self._stderr.read().decode(errors="replace").strip()
        return text[-n:]

    def _died(self) -> BwsError:
        tail = self._stderr_tail()
        return BwsError(f"the render worker ({self.backend}) stopped: {tail or 'no message'}")


class WorkerLauncher:
    """Returns a launch of render workers: the first backend starts at once, :meth:`wait`
    returns the first that works (egl, then osmesa; or only ``settings.backend``).

    :meth:`wait` raises BackendError naming every backend tried, why each failed and how to
    install one. :meth:`close` ends a worker that was launched but not waited for.
    """

    def __init__(
        self,
        params: ParamSet,
        settings: RenderSettings,
        *,
        effects: dict[str, Any] | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.backends = [settings.backend] if settings.backend else list(BACKENDS)
        self._make = lambda b: RenderWorker(params, settings, b, effects=effects, env=env)
        self._first: RenderWorker | None = self._make(self.backends[0])
        self._first.launch()

    def wait(self) -> RenderWorker:
        errors = []
        for k, backend in enumerate(self.backends):
            if k == 0:
                w, self._first = self._first, None
                assert w is not None
            else:
                w = self._make(backend)
                w.launch()
            try:
                w.wait_ready()
                return w
            except BackendError as exc:
                errors.append(str(exc))
        raise BackendError(
            f"no OpenGL backend for offscreen rendering works (tried {', '.join(self.backends)}): "
            + "; ".join(errors)
            + f". To render, {INSTALL_HINT}"
        )

    def close(self) -> None:
        if self._first is not None:
            self._first.close()
            self._first = None


def open_worker(
    params: ParamSet,
    settings: RenderSettings,
    *,
    effects: dict[str, Any] | None = None,
    env: dict[str, str] | None = None,
) -> RenderWorker:
    """Returns a started worker on ``settings.backend``, or on the first of egl, osmesa that works.

    Raises BackendError naming every backend tried, why each failed and how to install one.
    """
    return WorkerLauncher(params, settings, effects=effects, env=env).wait()


# ---------------------------------------------------------------------------------------
# Overlay


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType: fixed bitmap font
        return ImageFont.load_default()


class Overlay:
    """Returns the drawer of the text panel, live force plot and warnings on frames.

    ``data``/``columns``: the run's log; ``label``: one line naming the run. The plot's
    force axis is fixed over the run (from the logged set and actual forces).
    """

    def __init__(
        self,
        data: np.ndarray,
        columns: Sequence[str],
        width: int,
        height: int,
        *,
        label: str = "",
        ended: str = "completed",
        speed: float = 1.0,
    ) -> None:
        self.data = data
        self.col = {c: i for i, c in enumerate(columns)}
        self.width, self.height = width, height
        self.label = label
        self.ended = ended
        self.speed = speed
        self.t = data[:, self.col["t_s"]]
        self.f = data[:, self.col["force_N"]]
        self.fr = data[:, self.col["force_ref_N"]]
        self.u = data[:, self.col["torque_Nm"]]
        fz = self.col.get("torso_z_m")
        fzr = self.col.get("torso_z_ref_m")
        self.drop = (data[:, fzr] - data[:, fz]) if fz is not None and fzr is not None else None
        s = max(9, round(height / 30))
        self.font = _font(s)
        self.small = _font(max(8, round(s * 0.8)))
        self.line_h = int(s * 1.25)
        self.label_h = int(getattr(self.small, "size", 10) * 1.3)
        # Plot box (bottom right) and a force axis that holds the reference with margin.
        self.pw, self.ph = int(width * 0.36), int(height * 0.28)
        self.px0 = width - self.pw - max(4, width // 80)
        self.py0 = height - self.ph - max(4, height // 60)
        finite = np.isfinite(self.f)
        ref_max = float(np.nanmax(self.fr)) if self.fr.size else 1.0
        f_hi = float(np.max(self.f[finite])) if finite.any() else ref_max
        f_lo = float(np.min(self.f[finite])) if finite.any() else 0.0
        ceiling = 3.0 * max(ref_max, 1.0)  # a diverging force would flatten the plot
        self.y_hi = min(max(ref_max, f_hi) * 1.15, ceiling)
        self.y_lo = max(min(0.0, f_lo * 1.15), -ceiling)
        if self.y_hi - self.y_lo < 1.0:
            self.y_hi = self.y_lo + 1.0

    def draw(self, frame: np.ndarray, row: int, *, last: bool = False) -> None:
        """Draws the overlay for log row ``row`` onto ``frame`` (H, W, 3) uint8, in place."""
        from PIL import Image, ImageDraw

        t, f, fr, u = self.t[row], self.f[row], self.fr[row], self.u[row]
        slack = bool(f <= SLACK_FORCE_N)
        pad = max(3, self.width // 160)
        # Text panel (bottom left, above the label: the mechanism is at the top of the
        # scene cameras): darken, then write.
        lines = [
            f"t  {t:8.3f} s" + (f"   x{self.speed:g}" if self.speed != 1.0 else ""),
            f"F set {fr:8.1f} N",
            f"F     {f:8.1f} N",
            f"torque {u:7.3f} N m",
        ]
        tw = min(self.width // 2, int(self.font.getlength("torque -00.000 N m  x0.25")) + 2 * pad)
        th = self.line_h * len(lines) + 2 * pad
        y_label = self.height - self.label_h - pad
        y0 = max(0, y_label - th - pad)
        box = frame[y0 : y0 + th, pad : pad + tw]
        box //= 3
        im = Image.fromarray(box)
        d = ImageDraw.Draw(im)
        colors = [(255, 255, 255), (120, 220, 255), (255, 220, 60), (200, 200, 200)]
        for k, (text, c) in enumerate(zip(lines, colors)):
            d.text((pad, pad + k * self.line_h), text, font=self.font, fill=c)
        box[...] = np.asarray(im)
        # Warnings (top right, stacked).
        warnings = []
        if slack:
            warnings.append(f"ROPE SLACK  F = {f:.1f} N")
        if self.drop is not None and self.drop[row] > FALL_DROP_M:
            warnings.append(f"FALL  torso {100 * self.drop[row]:.1f} cm below its path")
        if last and self.ended == "diverged":
            warnings.append(f"DIVERGED at t = {t:.3f} s")
        elif last and self.ended == "interrupted":
            warnings.append(f"INTERRUPTED at t = {t:.3f} s")
        y = pad
        for text in warnings:
            w = int(self.font.getlength(text)) + 2 * pad
            x = self.width - w - pad
            patch = frame[y : y + self.line_h + pad, max(0, x) : x + w]
            im = Image.fromarray(patch)
            d = ImageDraw.Draw(im)
            d.rectangle([0, 0, patch.shape[1] - 1, patch.shape[0] - 1], fill=(200, 20, 20))
            d.text((pad, pad // 2), text, font=self.font, fill=(255, 255, 255))
            patch[...] = np.asarray(im)
            y += self.line_h + 2 * pad
        self._plot(frame, row)
        if self.label:
            lh = self.label_h
            w = min(self.px0 - 2 * pad, int(self.small.getlength(self.label)) + 2 * pad)
            patch = frame[self.height - lh - pad : self.height - pad, pad : pad + w]
            patch //= 2
            im = Image.fromarray(patch)
            ImageDraw.Draw(im).text((pad, 0), self.label, font=self.small, fill=(230, 230, 230))
            patch[...] = np.asarray(im)

    def _plot(self, frame: np.ndarray, row: int) -> None:
        from PIL import Image, ImageDraw

        x0, y0, pw, ph = self.px0, self.py0, self.pw, self.ph
        patch = frame[y0 : y0 + ph, x0 : x0 + pw]
        patch //= 3
        im = Image.fromarray(patch)
        d = ImageDraw.Draw(im)
        d.rectangle([0, 0, pw - 1, ph - 1], outline=(150, 150, 150))
        m = max(2, ph // 40)
        top, bot = m + int(getattr(self.small, "size", 10) * 1.2), ph - m
        t1 = self.t[row]
        t0 = t1 - PLOT_WINDOW_S
        i0 = int(np.searchsorted(self.t, t0))
        step = max(1, (row + 1 - i0) // pw)
        sl = slice(i0, row + 1, step)
        ts = self.t[sl]
        xs = (ts - t0) / PLOT_WINDOW_S * (pw - 1)
        lo, hi = self.y_lo, self.y_hi

        def ys(v: np.ndarray) -> np.ndarray:
            v = np.clip(np.nan_to_num(v, nan=lo), lo, hi)
            return bot - (v - lo) / (hi - lo) * (bot - top)

        y_zero = float(ys(np.array([0.0]))[0])
        d.line([(0, y_zero), (pw - 1, y_zero)], fill=(90, 90, 90))
        for vals, color in ((self.fr[sl], (120, 220, 255)), (self.f[sl], (255, 220, 60))):
            pts = np.column_stack([xs, ys(vals)]).ravel().tolist()
            if len(pts) >= 4:
                d.line(pts, fill=color, width=max(1, ph // 90))
            elif len(pts) == 2:
                d.point(pts, fill=color)
        x = m
        for text, color in (
            (f"rope force [N], last {PLOT_WINDOW_S:g} s: ", (220, 220, 220)),
            ("set ", (120, 220, 255)),
            ("actual", (255, 220, 60)),
        ):
            d.text((x, m), text, font=self.small, fill=color)
            x += int(self.small.getlength(text))
        for v, y in ((hi, top), (0.0, y_zero - self.label_h)):
            if v == 0.0 and not top + self.label_h <= y:
                continue
            text = f"{v:.0f}"
            d.text(
                (pw - m - self.small.getlength(text), y),
                text,
                font=self.small,
                fill=(160, 160, 160),
            )
        patch[...] = np.asarray(im)


# ---------------------------------------------------------------------------------------
# Encoder


@dataclass
class EncodedFrame:
    """Returns one encoded video frame: index, Annex-B H.264 bytes, key frame or not."""

    index: int
    data: bytes
    keyframe: bool


class Mp4Writer:
    """Returns an H.264 MP4 writer (PyAV, libx264, yuv420p, no B-frames, +faststart).

    :meth:`write` takes frames (H, W, 3) uint8 RGB in order and returns the frames the
    encoder has finished, as Annex-B bytes with SPS/PPS in front of every key frame (the
    form foxglove.CompressedVideo wants). Use as a context manager: leaving it flushes the
    encoder and closes the file, which is then playable whatever happened.
    """

    def __init__(
        self,
        path: Path,
        width: int,
        height: int,
        rate: Fraction,
        *,
        crf: int = 23,
        preset: str = "veryfast",
        keyframe_interval_s: float = KEYFRAME_INTERVAL_S,
    ) -> None:
        import av

        self.path = Path(path)
        self.container = av.open(str(self.path), mode="w", options={"movflags": "+faststart"})
        self.stream = self.container.add_stream("libx264", rate=rate)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = "yuv420p"
        cc = self.stream.codec_context
        cc.max_b_frames = 0
        cc.gop_size = max(1, round(float(rate) * keyframe_interval_s))
        self.stream.options = {"crf": str(crf), "preset": preset, "bf": "0"}
        self.frames_written = 0
        self._headers: bytes | None = None
        self._closed = False

    def write(self, rgb: np.ndarray) -> list[EncodedFrame]:
        """Encodes one frame; returns the frames the encoder has completed so far."""
        import av

        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self.frames_written
        self.frames_written += 1
        return self._mux(self.stream.encode(frame))

    def close(self) -> list[EncodedFrame]:
        """Flushes the encoder and closes the file; returns the last frames (idempotent)."""
        if self._closed:
            return []
        self._closed = True
        try:
            out = self._mux(self.stream.encode(None))
        finally:
            self.container.close()
        return out

    def _mux(self, packets: Sequence[Any]) -> list[EncodedFrame]:
        out = []
        for p in packets:
            data = bytes(p)
            if p.is_keyframe:
                if self._headers is None:
                    ed = self.stream.codec_context.extradata or b""
                    self._headers = ed if ed[:3] == b"\0\0\1" or ed[:4] == b"\0\0\0\1" else b""
                data = self._headers + data
            out.append(EncodedFrame(int(p.pts), data, bool(p.is_keyframe)))
            self.container.mux(p)
        return out

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------
# Whole runs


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


def _poses(data: np.ndarray, columns: Sequence[str]) -> np.ndarray:
    """Returns (n, 4) poses from the log, each non-finite value replaced by the last finite one."""
    idx = [list(columns).index(c) for c in POSE_COLUMNS]
    poses = data[:, idx].copy()
    for k in range(4):
        col = poses[:, k]
        bad = ~np.isfinite(col)
        if bad.any():
            good = np.where(~bad, np.arange(col.size), 0)
            np.maximum.accumulate(good, out=good)
            col[:] = np.where(bad, col[good], col)
            col[~np.isfinite(col)] = 0.0
    return poses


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

    With ``logger`` (a RunLogger) each frame also goes to MCAP as video and, with
    ``scene`` (a :class:`bws_mj.render_scene.Scene`), as body transforms. The statistics
    (frames, sizes, rates, time shares [s]) go into metrics.json's ``render`` section.
    An interrupt (SIGINT, SIGTERM) stops at the current frame and keeps a playable file.
    """
    data, cols = result.data, result.columns
    rows = frame_rows(data[:, 0], settings) if len(data) else np.zeros(0, dtype=np.int64)
    poses = _poses(data, cols) if len(data) else np.zeros((0, 4))
    force = data[:, list(cols).index("force_N")] if len(data) else np.zeros(0)
    ended = result.metrics.get("ended", "completed")
    overlay = (
        Overlay(
            data,
            cols,
            settings.width,
            settings.height,
            label=label,
            ended=ended,
            speed=settings.speed,
        )
        if len(data)
        else None
    )
    log_video = logger is not None and hasattr(logger, "log_video_frame")
    log_tf = logger is not None and scene is not None and hasattr(logger, "log_frame_transforms")
    frame_id = settings.camera or "camera"
    t_frame = data[rows, 0] if len(rows) else np.zeros(0)
    h, w = settings.height, settings.width
    bufs = [np.empty((h, w, 3), dtype=np.uint8) for _ in range(2)]
    times = {"draw_s": 0.0, "wait_s": 0.0, "overlay_s": 0.0, "encode_s": 0.0, "mcap_s": 0.0}
    n = len(rows)
    video_ended = "completed"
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
        worker.request(poses[j], bool(force[j] <= SLACK_FORCE_N))

    writer = Mp4Writer(out_mp4, w, h, settings.frame_rate, crf=settings.crf, preset=settings.preset)
    try:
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
                    if log_tf:
                        t4 = time.perf_counter()
                        scene.replay(*poses[rows[i]])
                        logger.log_frame_transforms(float(t_frame[i]), scene.body_transforms())
                        times["mcap_s"] += time.perf_counter() - t4
                while in_flight:  # drain answers to requests made ahead
                    worker.receive(bufs[0])
                    in_flight -= 1
            except KeyboardInterrupt:
                video_ended = "interrupted"
            t0 = time.perf_counter()
            emit(writer.close())
            times["encode_s"] += time.perf_counter() - t0
    finally:
        writer.close()
    done = writer.frames_written
    wall = time.perf_counter() - wall0
    stats: dict[str, Any] = {
        "video": str(out_mp4),
        "ended": video_ended,
        "frames": int(done),
        "frames_planned": int(n),
        "width_px": w,
        "height_px": h,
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
        "slack_frames": int(np.sum(force[rows[:done]] <= SLACK_FORCE_N)) if done else 0,
    }
    return stats


def render_scenario(
    params: ParamSet,
    scenario: Any,
    controller: str,
    *,
    out_mp4: Path,
    settings: RenderSettings,
    plant: str = "mujoco",
    control_rate_hz: float | None = None,
    log_rate_hz: float = 1000.0,
    plant_options: dict[str, Any] | None = None,
    seed: int = 0,
    mcap: bool = True,
    argv: Sequence[str] | None = None,
    progress: bool | None = None,
    worker_env: dict[str, str] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Runs the scenario and writes FILE.mp4 and FILE.d/{metrics.json,timeseries.csv,run.mcap}.

    Returns (RunResult, render statistics). The worker starts (and the backend is checked)
    before the simulation, so a missing backend fails at once (BackendError, exit 2) and
    leaves no files.
    """
    import importlib.util

    from bws_mj.render_scene import load_scene
    from bws_mj.results import prepare_out_dir
    from bws_mj.runner import run_and_save

    out_mp4 = check_out_path(out_mp4)
    if importlib.util.find_spec("bws_mj.mujoco_plant") is None:
        raise BwsError("bws render needs the MuJoCo model (bws_mj.mujoco_plant), which is missing")
    opts = dict(plant_options or {})
    if plant == "mujoco":
        opts.setdefault("seed", seed)
    effects = opts if plant == "mujoco" else {}
    launcher = WorkerLauncher(params, settings, effects=effects, env=worker_env)
    try:  # the worker starts while this process builds its own copy of the scene
        scene = load_scene(params, effects=effects)
        cams = scene.camera_names()
        if settings.camera not in (None, "free") and settings.camera not in cams:
            raise BwsError(
                f"unknown --camera {settings.camera!r}; valid: {', '.join(cams + ['free'])}"
            )
        worker = launcher.wait()
    finally:
        launcher.close()
    try:
        side = prepare_out_dir(sidecar_dir(out_mp4))
    except BwsError:
        worker.close()
        raise
    log_rate = max(float(log_rate_hz), 1.0 / settings.frame_period_sim_s)
    label = f"{controller} | {plant} | {scenario.reference}/{scenario.compensation}"
    stats: dict[str, Any] = {}

    def _render(result, logger) -> None:
        stats.update(render_video(
            result, out_mp4, settings, worker, scene=scene, logger=logger,
            label=f"{label} | {result.metrics['control_rate_hz']:g} Hz",
        ))
        stats["simulation_wall_s"] = result.metrics.get("wall_time_s")
        stats["sidecar_dir"] = str(side)
        result.metrics["render"] = stats

    with worker:
        result = run_and_save(
            params, scenario, controller, plant=plant, control_rate_hz=control_rate_hz,
            log_rate_hz=log_rate, out=side, mcap=mcap, plant_options=opts, argv=argv,
            progress=progress, after_run=_render,
        )
    return result, stats
