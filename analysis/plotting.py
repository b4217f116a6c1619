"""Returns figures written to PNG the one way the reports write them, and the helpers that
keep a figure honest about what it shows.

- :data:`SERIES_STYLES`: line styles for series drawn on the same axes, each distinct in
  colour and dash, the first widest and faint, so that series which coincide all show (a
  dashed line over a wide solid one);
- :func:`limit_y`: sets an axis' y range; where a line leaves it, writes a note on the axes
  with the range it reaches and when (``CLIP_NOTE_GID``), and optionally an inset with the
  whole range over that time (``INSET_GID``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: gid of the note that says which range an axis leaves out.
CLIP_NOTE_GID = "clipped-range"
#: gid of an inset that shows the range its parent axis leaves out.
INSET_GID = "clipped-range-inset"

#: Line styles of series that share an axis: the first wide and faint, then narrower ones,
#: each with its own dash, so that one drawn over another never hides it.
SERIES_STYLES: tuple[dict[str, Any], ...] = (
    {"ls": "-", "lw": 2.2, "alpha": 0.55},
    {"ls": "--", "lw": 1.0},
    {"ls": "-", "lw": 0.8},
    {"ls": "-.", "lw": 1.0},
    {"ls": ":", "lw": 1.4},
)


def pyplot() -> Any:
    """Returns ``matplotlib.pyplot`` on the Agg backend (files only, no display needed)."""
    # Here, not at the top: matplotlib: slow to import, only for figures.
    import matplotlib

    matplotlib.use("Agg")
    # Here, not at the top: matplotlib: slow to import, only for figures.
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Path, *, dpi: int = 100) -> Path:
    """Writes a matplotlib figure to ``path`` (tight layout), closes it, returns the path."""
    # Here, not at the top: matplotlib: slow to import, only for figures.
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def range_text(lo: float, hi: float, unit: str) -> str:
    """Returns "LO to HI UNIT" with 3 significant digits (the clip notes' and reports' form)."""
    return f"{lo:.3g} to {hi:.3g} {unit}".rstrip()


def _data(ax: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=float)
        y = np.asarray(line.get_ydata(), dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        out.append((x[ok], y[ok]))
    return out


def limit_y(ax: Any, lo: float, hi: float, unit: str, *, inset: bool = False,
            inset_at: tuple[float, float, float, float] = (0.58, 0.06, 0.4, 0.32)) -> str | None:
    """Sets the y range of ``ax`` to [lo, hi]; returns the note written, None if every line
    fits.

    Where a line leaves the range, a note on the axes says the range the lines reach and the
    time span outside (their x values); with ``inset`` an inset in the upper right draws the
    lines over that span with their whole range, at ``inset_at`` (x, y, width, height as
    fractions of the axes).
    """
    ax.set_ylim(lo, hi)
    data = _data(ax)
    outside = [(x[(y < lo) | (y > hi)], y) for x, y in data]
    t_out = np.concatenate([t for t, _ in outside]) if outside else np.array([])
    if t_out.size == 0:
        return None
    y_all = np.concatenate([y for _, y in data])
    t0, t1 = float(t_out.min()), float(t_out.max())
    when = f"at t = {t0:.3g} s" if t0 == t1 else f"for t = {t0:.3g}-{t1:.3g} s"
    note = (f"axis clipped to {range_text(lo, hi, unit)}: the lines reach "
            f"{range_text(float(y_all.min()), float(y_all.max()), unit)}, outside {when}")
    ax.text(0.01, 0.02, note, transform=ax.transAxes, fontsize=7, va="bottom", ha="left",
            gid=CLIP_NOTE_GID, bbox={"fc": "white", "ec": "0.7", "alpha": 0.85, "lw": 0.5})
    if inset:
        pad = 0.15 * (t1 - t0) + 1e-9
        ins = ax.inset_axes(inset_at)
        ins.set_gid(INSET_GID)
        ys = []
        for line, (x, y) in zip(ax.get_lines(), data):
            sel = (x >= t0 - pad) & (x <= t1 + pad)
            ins.plot(x[sel], y[sel], color=line.get_color(), ls=line.get_linestyle(),
                     lw=line.get_linewidth(), alpha=line.get_alpha())
            ys.append(y[sel])
        ins.set_xlim(t0 - pad, t1 + pad)
        yy = np.concatenate(ys)
        span = float(yy.max() - yy.min()) or 1.0
        ins.set_ylim(float(yy.min()) - 0.05 * span, float(yy.max()) + 0.05 * span)
        ins.set_title("whole range", fontsize=7, pad=2)
        ins.set_xlabel("t [s]", fontsize=7, labelpad=0)
        ins.set_ylabel(f"[{unit}]", fontsize=7, labelpad=1)
        ins.tick_params(labelsize=6)
        ins.grid(alpha=0.3)
    return note
