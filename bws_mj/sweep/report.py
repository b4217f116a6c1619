"""Returns the plots of a campaign's table, written to DIR/report/.

- one list/grid axis: the metric against the axis, the median over the draws with the
  10-90 % band (the spread); points that did not end stable marked as red crosses;
- two list/grid axes: a heat map of the median metric per cell, cells with a point that
  did not end stable hatched (the stable region is the rest);
- more: the metric against each list/grid axis, median and band over all the others;
- random axes: the CDF of the metric (one curve per grid cell, up to 8), and a sensitivity
  ranking: Spearman's rank correlation of each random axis with the metric over the stable
  points (scipy.stats.spearmanr), also in ``sensitivity.csv``; and the metric against each
  random axis, the points that did not end stable marked.

``summary.md`` lists the counts, the ranking and the files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bws_mj.htmlreport import write_html
from bws_mj.sweep.spec import Axis, SpecError, _parse_axis, column_of
from bws_mj.sweep.table import campaign_info, column_unit, load_table

MAX_CDF_CURVES = 8


def _axes(info: dict[str, Any]) -> list[Axis]:
    return [_parse_axis(i, a) for i, a in enumerate(info.get("spec", {}).get("axis", []))]


def _with_unit(column: str) -> str:
    """Returns the column's name with its unit, ``name [unit]`` (the name alone without one)."""
    unit = column_unit(column)
    return f"{column} [{unit}]" if unit else column


def _axis_text(a: Axis) -> str:
    """Returns the axis as a plot labels it: each column with its unit."""
    return " + ".join(_with_unit(column_of(n)) for n in a.names)


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool)
               for v in values if v is not None)


@dataclass
class _Campaign:
    """A campaign's table as the report reads it: the columns (``table``), the metric and
    its values per point (``y``, NaN where missing), which points ended stable, and the
    list/grid and random axes."""

    table: dict[str, list[Any]]
    metric: str
    y: np.ndarray
    stable: np.ndarray
    grid: list[Axis]
    rand: list[Axis]

    @property
    def n(self) -> int:
        return len(self.table.get("point", []))

    def label_of(self, a: Axis, i: int) -> Any:
        """Returns point i's value of axis a ("v1/v2" for a zipped axis)."""
        vals = [self.table[column_of(name)][i] for name in a.names]
        return vals[0] if len(vals) == 1 else "/".join(map(str, vals))

    def cells_of(self, a: Axis) -> list[Any]:
        return [self.label_of(a, i) for i in range(self.n)]


@dataclass
class _Figures:
    """Saves the report's figures into ``rdir``; ``written``: the files, in order."""

    rdir: Path
    plt: Any
    written: list[Path] = field(default_factory=list)

    def save(self, fig: Any, name: str) -> None:
        path = self.rdir / name
        fig.savefig(path, dpi=110)  # laid out as drawn ("constrained"): nothing cut off
        self.plt.close(fig)
        self.written.append(path)


def write_report(out: Path, *, metric: str | None = None) -> list[Path]:
    """Writes the campaign's plots and summary.md under DIR/report/; returns the files."""
    # Here, not at the top: matplotlib: slow to import, only for figures.
    import matplotlib

    matplotlib.use("Agg")
    # Here, not at the top: matplotlib: slow to import, only for figures.
    import matplotlib.pyplot as plt

    out = Path(out)
    info = campaign_info(out)
    table = load_table(out).to_pydict()
    metric = metric or info.get("metric") or "rms_force_error_N"
    if metric not in table:
        numeric = [c for c, v in table.items() if c not in ("point", "seed") and _numeric(v)
                   and any(x is not None for x in v)]
        raise SpecError(f"metric {metric!r} is not a column of {out}/results.parquet; valid: "
                        f"{', '.join(numeric)}")
    rdir = out / "report"
    rdir.mkdir(exist_ok=True)
    axes = _axes(info)
    camp = _Campaign(
        table, metric,
        y=np.array([np.nan if v is None else float(v) for v in table[metric]], dtype=float),
        stable=np.array([bool(v) for v in table["stable"]], dtype=bool),
        grid=[a for a in axes if not a.random], rand=[a for a in axes if a.random])
    figs = _Figures(rdir, plt)
    lines = _summary_head(info, camp)
    grid = camp.grid
    if len(grid) == 1:
        _line(camp, figs, grid[0], f"line_{_slug(grid[0].label)}.png")
    elif len(grid) == 2:
        _heatmap(camp, figs, matplotlib.patches.Rectangle)
    else:
        for a in grid:
            _line(camp, figs, a, f"line_{_slug(a.label)}.png")
    if camp.rand:
        lines += _random_axes(camp, figs)
    written = figs.written
    figures = [p for p in written if p.suffix == ".png"]
    if figures:
        lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures] + [""]
    lines += ["## Files", ""] + [f"- `{p.name}`" for p in written]
    md = rdir / "summary.md"
    md.write_text("\n".join(lines) + "\n", encoding="utf-8")
    written.append(write_html(md))  # summary.html: the page, its figures embedded
    written.append(md)
    return written


def _summary_head(info: dict[str, Any], camp: _Campaign) -> list[str]:
    """Returns the head of summary.md: the counts of points, stable ones and verdicts."""
    n, stable = camp.n, camp.stable
    verdicts = [str(v) for v in camp.table.get("verdict", [])]
    counted = (f" Verdicts: {verdicts.count('ok')} ok, {verdicts.count('degraded')} degraded, "
               f"{verdicts.count('failed')} failed (the verdict and reasons columns)."
               if verdicts else "")
    return [f"# Campaign {info.get('name')}", "",
            (f"{n} of {info.get('points')} points in the table; {int(stable.sum())} stable "
             f"(bounded), {n - int(stable.sum())} not.{counted} Metric: `{camp.metric}` (median "
             "over the draws where a grid cell holds several)."), ""]


def _line(camp: _Campaign, figs: _Figures, a: Axis, name: str) -> None:
    """Plots the metric against axis a: median and 10-90 % band of the stable points of
    each value, the values with a point not stable marked."""
    y, stable = camp.y, camp.stable
    xs = camp.cells_of(a)
    keys = list(dict.fromkeys(xs))
    numeric = _numeric(keys)
    if numeric:
        keys = sorted(keys)
    pos = {k: (float(k) if numeric else j) for j, k in enumerate(keys)}
    med, lo, hi, bad = [], [], [], []
    for k in keys:
        sel = np.array([x == k for x in xs])
        v = y[sel & stable & np.isfinite(y)]
        med.append(np.median(v) if v.size else np.nan)
        lo.append(np.percentile(v, 10) if v.size else np.nan)
        hi.append(np.percentile(v, 90) if v.size else np.nan)
        bad.append(int((sel & ~stable).sum()))
    fig, ax = figs.plt.subplots(layout="constrained", figsize=(6.4, 4))
    xp = [pos[k] for k in keys]
    ax.plot(xp, med, "o-", label="median (stable points)")
    ax.fill_between(xp, lo, hi, alpha=0.25, label="10-90 %")
    unst = [(pos[k], b) for k, b in zip(keys, bad) if b]
    if unst:
        finite = [h for h in hi if np.isfinite(h)]
        top = max(finite) if finite else 1.0
        ax.plot([u[0] for u in unst], [top] * len(unst), "rx", ms=9, label="not stable")
    if not numeric:
        ax.set_xticks(range(len(keys)), [str(k) for k in keys], rotation=20)
    elif len(keys) > 2 and min(keys) > 0 and max(keys) / min(keys) > 50:
        ax.set_xscale("log")
    ax.set_xlabel(_axis_text(a))
    ax.set_ylabel(_with_unit(camp.metric))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    figs.save(fig, name)


def _heatmap(camp: _Campaign, figs: _Figures, rectangle: Any) -> None:
    """Plots the median metric per cell of the two grid axes, a cell with a point not
    stable hatched (``rectangle``: matplotlib.patches.Rectangle)."""
    a, b = camp.grid
    y, stable = camp.y, camp.stable
    xa, xb = camp.cells_of(a), camp.cells_of(b)
    ka, kb = list(dict.fromkeys(xa)), list(dict.fromkeys(xb))
    if _numeric(ka):
        ka = sorted(ka)
    if _numeric(kb):
        kb = sorted(kb)
    z = np.full((len(kb), len(ka)), np.nan)
    unst = np.zeros_like(z, dtype=bool)
    for i in range(camp.n):
        r, c = kb.index(xb[i]), ka.index(xa[i])
        unst[r, c] |= not stable[i]
    for r, vb in enumerate(kb):
        for c, va in enumerate(ka):
            sel = (np.array([p == va and q == vb for p, q in zip(xa, xb)]) & stable
                   & np.isfinite(y))
            if sel.any():
                z[r, c] = np.median(y[sel])
    # Room for the tick labels, the axis labels and the colour bar however few the cells.
    fig, ax = figs.plt.subplots(layout="constrained",
                                figsize=(max(4.8, 2.6 + 0.9 * len(ka)),
                                         max(3.2, 1.6 + 0.55 * len(kb))))
    im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
    fig.colorbar(im, ax=ax, label=_with_unit(camp.metric))
    for r in range(len(kb)):
        for c in range(len(ka)):
            if unst[r, c]:
                ax.add_patch(rectangle((c - 0.5, r - 0.5), 1, 1, fill=False,
                                       hatch="xx", edgecolor="red", lw=0))
            elif np.isfinite(z[r, c]):
                # dark text on the bright end of viridis
                light = float(np.asarray(im.norm(z[r, c]))) > 0.6
                ax.text(c, r, f"{z[r, c]:.3g}", ha="center", va="center", fontsize=7,
                        color="k" if light else "w")
    ax.set_xticks(range(len(ka)), [_short(k) for k in ka], rotation=30, fontsize=8)
    ax.set_yticks(range(len(kb)), [_short(k) for k in kb], fontsize=8)
    ax.set_xlabel(_axis_text(a))
    ax.set_ylabel(_axis_text(b))
    ax.set_title("median; red hatch: a point not stable", fontsize=9)
    figs.save(fig, f"heatmap_{_slug(a.label)}_{_slug(b.label)}.png")


def _random_axes(camp: _Campaign, figs: _Figures) -> list[str]:
    """Plots the CDF of the metric per grid cell (all, with more than MAX_CDF_CURVES
    cells), the sensitivity ranking (also sensitivity.csv) and the metric against each
    random axis; returns the summary's section of the ranking."""
    n = camp.n
    cell_key = ["|".join(str(camp.label_of(a, i)) for a in camp.grid) for i in range(n)]
    cells = list(dict.fromkeys(cell_key))
    groups = cells if len(cells) <= MAX_CDF_CURVES else ["all"]
    _cdf(camp, figs, groups, cell_key)
    rows = _spearman_rows(camp, groups, cell_key)
    path = figs.rdir / "sensitivity.csv"
    path.write_text("cell,axis,spearman_rho,n_stable\n" + "".join(
        f"{c},{a},{rho:.6g},{k}\n" for c, a, rho, k in rows), encoding="utf-8")
    figs.written.append(path)
    lines = ["## Sensitivity (Spearman rank correlation with the metric, stable points)", "",
             "| cell | axis | rho | n |", "|---|---|---|---|"]
    lines += [f"| {c} | {a} | {rho:+.3f} | {k} |" for c, a, rho, k in rows]
    lines.append("")
    fig, ax = figs.plt.subplots(layout="constrained", figsize=(6.4, 0.6 + 0.35 * len(rows)))
    ax.barh([f"{a} [{c}]" if len(groups) > 1 else a for c, a, _, _ in rows][::-1],
            [abs(r[2]) if math.isfinite(r[2]) else 0 for r in rows][::-1])
    ax.set_xlabel(f"|Spearman rho| with {camp.metric}")
    figs.save(fig, "sensitivity.png")
    for a in camp.rand:
        _scatter(camp, figs, a)
    return lines


def _cdf(camp: _Campaign, figs: _Figures, groups: list[str], cell_key: list[str]) -> None:
    y, stable, n = camp.y, camp.stable, camp.n
    fig, ax = figs.plt.subplots(layout="constrained", figsize=(6.4, 4))
    for g in groups:
        sel = np.ones(n, bool) if g == "all" else np.array([k == g for k in cell_key])
        v = np.sort(y[sel & stable & np.isfinite(y)])
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / sel.sum(), where="post", label=g or "all")
    ax.set_xlabel(_with_unit(camp.metric))
    ax.set_ylabel("fraction of points (unstable ones never reach 1)")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    figs.save(fig, f"cdf_{_slug(camp.metric)}.png")


def _spearman_rows(camp: _Campaign, groups: list[str], cell_key: list[str]
                   ) -> list[tuple[str, str, float, int]]:
    """Returns (cell, axis, Spearman's rho, stable points) per cell and random axis, by
    cell and then the largest |rho| first."""
    # Here, not at the top: scipy.stats/signal: slow to import, only for this computation.
    from scipy.stats import spearmanr

    y, n = camp.y, camp.n
    rows = []
    for g in groups:
        sel = (np.ones(n, bool) if g == "all" else np.array([k == g for k in cell_key]))
        sel &= camp.stable & np.isfinite(y)
        for a in camp.rand:
            x = np.array(camp.table[column_of(a.names[0])], dtype=float)
            rho = spearmanr(x[sel], y[sel]).statistic if sel.sum() > 2 else math.nan
            rows.append((g or "all", a.label, float(rho), int(sel.sum())))
    rows.sort(key=lambda r: (r[0], -abs(r[2]) if math.isfinite(r[2]) else 0))
    return rows


def _scatter(camp: _Campaign, figs: _Figures, a: Axis) -> None:
    y, stable = camp.y, camp.stable
    x = np.array(camp.table[column_of(a.names[0])], dtype=float)
    fig, ax = figs.plt.subplots(layout="constrained", figsize=(6.4, 4))
    ok = stable & np.isfinite(y)
    ax.plot(x[ok], y[ok], ".", alpha=0.5, label="stable")
    if (~stable).any():
        top = np.nanmax(y[ok]) if ok.any() else 1.0
        ax.plot(x[~stable], np.full((~stable).sum(), top), "rx", label="not stable")
    ax.set_xlabel(_axis_text(a))
    ax.set_ylabel(_with_unit(camp.metric))
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    figs.save(fig, f"scatter_{_slug(a.label)}.png")


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(text))


def _short(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)
