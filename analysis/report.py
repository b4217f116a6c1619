"""Returns the files of a report written the one way every report writes them.

``bws reproduce`` (summary), ``bws validate`` (report), ``bws stability``, ``bws safety``
and the studies each write STEM.json (:func:`bws_mj.results.write_json`: non-finite
floats become null), STEM.md (:func:`write_report`, :func:`markdown`) and STEM.html (the
markdown as a self-contained page, :mod:`bws_mj.htmlreport`), markdown tables
built from rows (:func:`table`), and PNG figures collected in the order they are written
(:class:`Figures`, :func:`analysis.plotting.save_figure`) and linked from the markdown
(:func:`figure_links`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from analysis.plotting import save_figure
from bws_mj.htmlreport import write_html
from bws_mj.mcap.provenance import reproducible_data
from bws_mj.results import write_json


def na(value: float | None, spec: str = ".3g", unit: str = "") -> str:
    """Returns ``value`` formatted by ``spec`` with ``unit`` appended, or "n/a" for None."""
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def verdict_cell(metrics: Mapping[str, Any], *, reasons: bool = True) -> str:
    """Returns a run's verdict for a report's table: "ok", "degraded: ..." or "**failed**: ..."
    with the reasons (bws_mj.loop.verdict); a run that diverged says so whatever else."""
    verdict = str(metrics.get("verdict", "unknown"))
    word = "**failed**" if verdict == "failed" else verdict
    if metrics.get("stable") is False and verdict == "failed":
        word = "**failed** (diverged)"
    why = metrics.get("reasons") or []
    if reasons and why:
        word += ": " + "; ".join(str(r) for r in why)
    return word.replace("|", "\\|")


def table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    """Returns the lines of a markdown table: the header, its rule, then one line per row.

    Each cell is written with ``str``; a cell holding ``|`` must escape it (``\\|``).
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines


def figure_links(paths: Iterable[Path]) -> list[str]:
    """Returns one markdown image line per figure, ``![stem](file name)``."""
    return [f"![{p.stem}]({p.name})" for p in paths]


def markdown(lines: Iterable[str]) -> str:
    """Returns the lines as one markdown text that ends with a newline."""
    return "\n".join(lines) + "\n"


def write_report(out: Path, stem: str, data: Mapping[str, Any], text: str) -> None:
    """Writes ``out/STEM.json`` (``data``), ``out/STEM.md`` (the markdown ``text``, see
    :func:`markdown`) and ``out/STEM.html``, the page of the markdown with its figures
    embedded (:func:`bws_mj.htmlreport.write_html`)."""
    write_json(out / f"{stem}.json", reproducible_data(data))
    (out / f"{stem}.md").write_text(text, encoding="utf-8")
    write_html(out / f"{stem}.md")


class Figures:
    """Returns the figures of one report: each saved as ``out/NAME`` and its path kept in order."""

    def __init__(self, out: Path, *, dpi: int = 100) -> None:
        self.out = Path(out)
        self.dpi = dpi
        #: The paths written so far, in order.
        self.paths: list[Path] = []

    def save(self, fig: Any, name: str) -> Path:
        """Writes ``fig`` to ``out/NAME`` (tight layout), closes it; returns the path."""
        path = save_figure(fig, self.out / name, dpi=self.dpi)
        self.paths.append(path)
        return path
