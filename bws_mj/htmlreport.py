"""Returns a report's Markdown as a self-contained HTML page (``report.html`` beside
``report.md``): the page a reviewer opens in a browser.

The Markdown that the reports write (:mod:`analysis.report`, ``bws sweep report``) is read
block by block: headings, paragraphs, bullet lists, fenced code, tables (``| a | b |``) and
figures (a line ``![caption](file)``); inline ``code``, ``**bold**`` and links. The page is
rendered by Jinja2 from the template ``bws_mj/templates/report.html.j2`` with autoescaping:
every text is escaped, and the only markup is the template's and that of the inline rules.
A figure (PNG, SVG, JPEG, GIF) or a video (MP4, WebM) that the Markdown names is embedded
as a ``data:`` URI, so the page makes no request outside itself: nothing is loaded from the
network or from other files (a video over :data:`MAX_VIDEO_BYTES` is named, not embedded).
"""

from __future__ import annotations

import base64
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bws_mj import __version__

#: Media types of the files a figure or video line may name.
IMAGE_TYPES = {".png": "image/png", ".svg": "image/svg+xml", ".jpg": "image/jpeg",
               ".jpeg": "image/jpeg", ".gif": "image/gif"}
VIDEO_TYPES = {".mp4": "video/mp4", ".webm": "video/webm"}
#: The largest video embedded in a page [bytes] (a longer one is named, not embedded).
MAX_VIDEO_BYTES = 64 * 1024 * 1024

_FIGURE = re.compile(r"^!\[(?P<alt>[^\]]*)\]\((?P<src>[^)\s]+)\)\s*$")
_HEADING = re.compile(r"^(?P<hashes>#{1,6})\s+(?P<text>.*?)\s*#*\s*$")
_BULLET = re.compile(r"^\s*[-*+]\s+(?P<text>.*)$")
_INLINE = re.compile(r"`(?P<code>[^`]+)`|\*\*(?P<bold>.+?)\*\*"
                     r"|\[(?P<ltext>[^\]]+)\]\((?P<href>[^)\s]+)\)")


@dataclass
class Block:
    """Returns one block of the page: its kind and what the template shows of it."""

    kind: str
    level: int = 0
    html: Any = ""
    text: str = ""
    items: list[Any] = field(default_factory=list)
    header: list[Any] = field(default_factory=list)
    rows: list[list[Any]] = field(default_factory=list)
    src: str = ""
    alt: str = ""
    name: str = ""


def inline(text: str) -> Any:
    """Returns the Markup of one line of Markdown text: escaped, with inline code, bold
    and links (a link keeps its target: nothing is loaded until it is followed)."""
    # Here, not at the top: jinja2/markupsafe: only for a report's HTML page.
    from markupsafe import Markup, escape

    out = []
    at = 0
    for m in _INLINE.finditer(text):
        out.append(escape(text[at : m.start()]))
        if m.group("code") is not None:
            out.append(Markup("<code>%s</code>") % m.group("code"))
        elif m.group("bold") is not None:
            out.append(Markup("<strong>%s</strong>") % inline(m.group("bold")))
        else:
            out.append(Markup('<a href="%s">%s</a>') % (m.group("href"), inline(m.group("ltext"))))
        at = m.end()
    out.append(escape(text[at:]))
    return Markup("").join(out)


def _cells(line: str) -> list[str]:
    """Returns the cells of a table line (``\\|`` is a | inside a cell)."""
    body = line.strip()
    body = body.removeprefix("|")
    if body.endswith("|") and not body.endswith("\\|"):
        body = body[:-1]
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", body)]


def _data_uri(path: Path, media: str) -> str:
    return f"data:{media};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _media(alt: str, src: str, folder: Path) -> Block:
    """Returns the figure or video block of ``![alt](src)``: the file embedded, or named as
    missing (a remote address is never loaded)."""
    name = Path(src).name
    ext = Path(src).suffix.lower()
    path = folder / src
    local = "://" not in src and not src.startswith("data:")
    if ext in VIDEO_TYPES:
        ok = local and path.is_file() and path.stat().st_size <= MAX_VIDEO_BYTES
        return Block("video", src=_data_uri(path, VIDEO_TYPES[ext]) if ok else "", alt=alt,
                     name=name)
    ok = local and ext in IMAGE_TYPES and path.is_file()
    return Block("image", src=_data_uri(path, IMAGE_TYPES[ext]) if ok else "", alt=alt or name,
                 name=name)


def blocks(markdown: str, folder: Path) -> list[Block]:
    """Returns the blocks of a report's Markdown (figures read from ``folder``)."""
    lines = markdown.splitlines()
    out: list[Block] = []
    para: list[str] = []

    def end_paragraph() -> None:
        if para:
            out.append(Block("paragraph", html=inline(" ".join(s.strip() for s in para))))
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            end_paragraph()
            i += 1
            continue
        if line.lstrip().startswith("```"):
            end_paragraph()
            j = i + 1
            while j < len(lines) and not lines[j].lstrip().startswith("```"):
                j += 1
            out.append(Block("code", text="\n".join(lines[i + 1 : j])))
            i = j + 1
            continue
        fig = _FIGURE.match(line.strip())
        if fig:
            end_paragraph()
            out.append(_media(fig.group("alt"), fig.group("src"), folder))
            i += 1
            continue
        head = _HEADING.match(line)
        if head:
            end_paragraph()
            out.append(Block("heading", level=len(head.group("hashes")),
                             html=inline(head.group("text")), text=head.group("text")))
            i += 1
            continue
        if line.lstrip().startswith("|"):
            end_paragraph()
            j = i
            while j < len(lines) and lines[j].lstrip().startswith("|"):
                j += 1
            rows = [_cells(s) for s in lines[i:j]]
            rule = len(rows) > 1 and all(re.fullmatch(r":?-{2,}:?", c) or not c for c in rows[1])
            header, body = (rows[0], rows[2:]) if rule else ([], rows)
            out.append(Block("table", header=[inline(c) for c in header],
                             rows=[[inline(c) for c in r] for r in body]))
            i = j
            continue
        if _BULLET.match(line):
            end_paragraph()
            items = []
            while i < len(lines) and lines[i].strip():
                m = _BULLET.match(lines[i])
                if m:
                    items.append(m.group("text"))
                elif items:  # a continuation line of the item before
                    items[-1] += " " + lines[i].strip()
                i += 1
            out.append(Block("list", items=[inline(t) for t in items]))
            continue
        para.append(line)
        i += 1
    end_paragraph()
    return out


def render(markdown: str, folder: Path, *, source: str = "") -> str:
    """Returns the HTML page of a report's Markdown (figures and videos from ``folder``)."""
    # Here, not at the top: jinja2: only for a report's HTML page.
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("bws_mj", "templates"),
                             autoescape=True, undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True)
    bl = blocks(markdown, folder)
    title = next((b.text.replace("`", "").replace("**", "") for b in bl if b.kind == "heading"),
                 source or "bws report")
    return env.get_template("report.html.j2").render(
        blocks=bl, title=title, version=__version__, source=source or "bws report")


def unlinked_media(markdown: str, folder: Path) -> list[Path]:
    """Returns the figures and videos in ``folder`` (not below it) that the Markdown does
    not show: a report's figures are the files beside it."""
    shown = {Path(m.group("src")).name for line in markdown.splitlines()
             if (m := _FIGURE.match(line.strip()))}
    kinds = set(IMAGE_TYPES) | set(VIDEO_TYPES)
    return sorted(p for p in Path(folder).iterdir()
                  if p.is_file() and p.suffix.lower() in kinds and p.name not in shown)


def write_html(md_path: Path) -> Path:
    """Writes the page of ``md_path`` (a report's Markdown) beside it, same stem, .html, with
    the figures and videos beside it that the Markdown does not show appended (section
    "Figures"); returns its path."""
    md_path = Path(md_path)
    text = md_path.read_text(encoding="utf-8")
    extra = unlinked_media(text, md_path.parent)
    if extra:
        text += "\n## Figures\n\n" + "\n\n".join(f"![{p.stem}]({p.name})" for p in extra) + "\n"
    html = render(text, md_path.parent, source=md_path.name)
    out = md_path.with_suffix(".html")
    out.write_text(html, encoding="utf-8")
    return out
