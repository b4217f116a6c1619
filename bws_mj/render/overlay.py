"""Returns the overlay drawn on every frame: text panel, live force plot and warnings.

The panel (bottom left) shows time, set and actual rope force and torque; the plot (bottom
right) the set and actual rope force over the last :data:`PLOT_WINDOW_S`; warnings (top
right) flag a slack rope (``f <= params.safety.slack_force_n``), a fall (the torso more
than ``params.safety.fall_threshold_m`` below its gait path) and, on the last frame, a run
that diverged or was interrupted. The numbers here are presentation only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from bws_mj.params import SafetyParams

#: Width of the live force plot [s of simulation].
PLOT_WINDOW_S = 4.0
#: Panel font: the frame height holds this many lines of it, and it is at least
#: MIN_FONT_PX [px]; the plot's small font is SMALL_FONT_SCALE of it, at least
#: MIN_SMALL_FONT_PX [px].
FONT_LINES_PER_HEIGHT = 30
MIN_FONT_PX = 9
SMALL_FONT_SCALE = 0.8
MIN_SMALL_FONT_PX = 8
#: Plot box as a share of the frame's width and height.
PLOT_WIDTH_SHARE, PLOT_HEIGHT_SHARE = 0.36, 0.28
#: Head room of the plot's force axis over the largest force (and under a negative one).
PLOT_AXIS_MARGIN = 1.15
#: The force axis ends at this multiple of the set force, so that a diverging force does
#: not flatten the plot.
PLOT_CEILING_X_SET = 3.0
#: Colours (RGB) of the set and the actual rope force, in the panel and the plot alike.
SET_RGB = (120, 220, 255)
ACTUAL_RGB = (255, 220, 60)
#: Background (RGB) of a warning.
WARNING_RGB = (200, 20, 20)


def _font(size: int) -> Any:
    # Here, not at the top: Pillow: only for the overlay of a rendered video.
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType: fixed bitmap font
        return ImageFont.load_default()


class Overlay:
    """Returns the drawer of the text panel, live force plot and warnings on frames.

    ``data``/``columns``: the run's log; ``safety``: the run's slack and fall thresholds
    (``params.safety``); ``label``: one line naming the run. The plot's force axis is fixed
    over the run (from the logged set and actual forces).
    """

    def __init__(
        self,
        data: np.ndarray,
        columns: Sequence[str],
        width: int,
        height: int,
        *,
        safety: SafetyParams,
        label: str = "",
        ended: str = "completed",
        speed: float = 1.0,
    ) -> None:
        self.data = data
        self.slack_force_n = safety.slack_force_n
        self.fall_threshold_m = safety.fall_threshold_m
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
        s = max(MIN_FONT_PX, round(height / FONT_LINES_PER_HEIGHT))
        self.font = _font(s)
        self.small = _font(max(MIN_SMALL_FONT_PX, round(s * SMALL_FONT_SCALE)))
        self.line_h = int(s * 1.25)
        self.label_h = int(getattr(self.small, "size", 10) * 1.3)
        # Plot box (bottom right) and a force axis that holds the reference with margin.
        self.pw, self.ph = int(width * PLOT_WIDTH_SHARE), int(height * PLOT_HEIGHT_SHARE)
        self.px0 = width - self.pw - max(4, width // 80)
        self.py0 = height - self.ph - max(4, height // 60)
        finite = np.isfinite(self.f)
        ref_max = float(np.nanmax(self.fr)) if self.fr.size else 1.0
        f_hi = float(np.max(self.f[finite])) if finite.any() else ref_max
        f_lo = float(np.min(self.f[finite])) if finite.any() else 0.0
        ceiling = PLOT_CEILING_X_SET * max(ref_max, 1.0)
        self.y_hi = min(max(ref_max, f_hi) * PLOT_AXIS_MARGIN, ceiling)
        self.y_lo = max(min(0.0, f_lo * PLOT_AXIS_MARGIN), -ceiling)
        if self.y_hi - self.y_lo < 1.0:
            self.y_hi = self.y_lo + 1.0

    def draw(self, frame: np.ndarray, row: int, *, last: bool = False) -> None:
        """Draws the overlay for log row ``row`` onto ``frame`` (H, W, 3) uint8, in place."""
        # Here, not at the top: Pillow: only for the overlay of a rendered video.
        from PIL import Image, ImageDraw

        t, f, fr, u = self.t[row], self.f[row], self.fr[row], self.u[row]
        slack = bool(f <= self.slack_force_n)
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
        colors = [(255, 255, 255), SET_RGB, ACTUAL_RGB, (200, 200, 200)]
        for k, (text, c) in enumerate(zip(lines, colors)):
            d.text((pad, pad + k * self.line_h), text, font=self.font, fill=c)
        box[...] = np.asarray(im)
        # Warnings (top right, stacked).
        warnings = []
        if slack:
            warnings.append(f"ROPE SLACK  F = {f:.1f} N")
        if self.drop is not None and self.drop[row] > self.fall_threshold_m:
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
            d.rectangle([0, 0, patch.shape[1] - 1, patch.shape[0] - 1], fill=WARNING_RGB)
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
        # Here, not at the top: Pillow: only for the overlay of a rendered video.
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
        for vals, color in ((self.fr[sl], SET_RGB), (self.f[sl], ACTUAL_RGB)):
            pts = np.column_stack([xs, ys(vals)]).ravel().tolist()
            if len(pts) >= 4:
                d.line(pts, fill=color, width=max(1, ph // 90))
            elif len(pts) == 2:
                d.point(pts, fill=color)
        x = m
        for text, color in (
            (f"rope force [N], last {PLOT_WINDOW_S:g} s: ", (220, 220, 220)),
            ("set ", SET_RGB),
            ("actual", ACTUAL_RGB),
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
