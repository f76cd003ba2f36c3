"""What the printable pages share: the page itself (head, style sheet, A4 print rules,
heading), tables of labelled rows, figures, and the wording of dates, ranges and the
patient's profile.

Both the session report (:mod:`rehab_app.report`) and the progress report
(:mod:`rehab_app.progress_report`) are a :class:`Page`: a title and a sequence of HTML
sections, one of which may be :class:`Figures`. A page is rendered once and then either
written beside its figures (``<img src='report-position.png'>``, :meth:`Page.write`) or
rendered as one file with the figures inlined as ``data:`` URIs (:meth:`Page.html`), to
be downloaded or mailed on its own. No page needs another resource (no script, no link).

Every text from a record goes through :func:`escape`.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as _dt
import html
import math
import pathlib
import string
from collections.abc import Sequence
from html.parser import HTMLParser
from typing import Any, TypeGuard

from rehab_app.exoskeleton import JOINT_NAMES
from rehab_app.files import atomic_write_bytes, atomic_write_text
from rehab_app.patients import Patient

PAGE_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2rem auto;max-width:60rem;
color:#202124;padding:0 1rem;line-height:1.45}
h1{font-size:1.6rem;margin-bottom:.2rem} h2{font-size:1.2rem;margin-top:2rem}
.status{display:inline-block;padding:.15rem .6rem;border-radius:1rem;color:#fff;font-weight:600}
.notice{border-left:4px solid;padding:.5rem 1rem;margin:1rem 0;background:#f8f9fa}
table{border-collapse:collapse;margin:.5rem 0} th,td{padding:.3rem .7rem;text-align:left;
border-bottom:1px solid #e0e0e0;vertical-align:top} table.metrics td{text-align:right}
figure{margin:1.5rem 0} figure img{width:100%;max-width:100%;height:auto;
border:1px solid #e0e0e0} figcaption{color:#5f6368;font-size:.9rem}
h3{font-size:1.05rem;margin-top:1.5rem} .note{white-space:pre-wrap;overflow-wrap:anywhere}
table.clinical th[scope=row]{width:12rem;max-width:40%} td.num{text-align:right}
td,th{overflow-wrap:break-word} .muted{color:#5f6368} ul.stops{margin:0;padding-left:1.2rem}
@page{size:A4 portrait;margin:15mm}
@media print{
body{margin:0;padding:0;max-width:none;font-size:10pt;line-height:1.3}
h1{font-size:15pt} h2{font-size:12pt;margin-top:1.2rem} h3{font-size:10.5pt}
h1,h2,h3{break-after:avoid;page-break-after:avoid}
table{width:100%} th,td{padding:.15rem .4rem}
tr,figure,img,.notice{break-inside:avoid;page-break-inside:avoid}
thead{display:table-header-group}
figure{margin:.8rem 0} figure img{border:0}
.status{-webkit-print-color-adjust:exact;print-color-adjust:exact;border:1px solid #202124}
.appendix{break-before:page;page-break-before:always}
}
"""
"""The pages' style: screen, and print on A4 portrait with 15 mm margins, no table row or
figure split across pages, nothing wider than the page."""

STATUS_TEXT = {
    "completed": "Completed",
    "stopped": "Stopped",
    "fault": "Fault",
    "incomplete": "Incomplete (interrupted)",
}
"""A run's outcome (``metrics.json``'s ``status``) in words."""

_PAGE = string.Template(
    "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
    "<meta name='viewport' content='width=device-width, initial-scale=1'>"
    "<title>$title</title><style>$css</style></head><body>"
    "<h1>$title</h1>$body</body></html>\n"
)


def escape(value: Any) -> str:
    """``value`` as HTML text (quotes too: it may go into an attribute)."""
    return html.escape(str(value), quote=True)


def finite(value: Any) -> TypeGuard[float]:
    """Whether ``value`` is a finite number (not a bool, not text)."""
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def number(value: Any, digits: int = 3) -> str:
    """``value`` with ``digits`` decimals, ``–`` if it is not a finite number."""
    return f"{value:.{digits}f}" if finite(value) else "–"


def row_table(rows: Sequence[tuple[str, str]], css_class: str | None = None) -> str:
    """A table of ``(label, HTML)`` rows, the label a row header (escaped here)."""
    body = "".join(f"<tr><th scope='row'>{escape(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return f"<table class='{css_class}'>{body}</table>" if css_class else f"<table>{body}</table>"


@dataclasses.dataclass(frozen=True)
class Figure:
    """A figure of a page: its PNG file name (beside the page), caption and bytes."""

    file: str
    caption: str
    png: bytes

    def img(self, inline: bool) -> str:
        """The start of its ``<img>`` element: the file's name, or ``inline`` its bytes."""
        src = ("data:image/png;base64," + base64.b64encode(self.png).decode("ascii") if inline
               else self.file)
        return f"<img src='{escape(src)}'"

    def html(self, inline: bool) -> str:
        return (f"<figure>{self.img(inline)} alt='{escape(self.caption)}'>"
                f"<figcaption>{escape(self.caption)}</figcaption></figure>")


@dataclasses.dataclass(frozen=True)
class Figures:
    """A page's figures, in order; ``empty`` (HTML) is shown when there are none."""

    items: tuple[Figure, ...]
    empty: str

    def html(self, inline: bool) -> str:
        return "".join(f.html(inline) for f in self.items) or self.empty


@dataclasses.dataclass(frozen=True)
class Page:
    """A printable page: its ``title`` (the heading too) and ``sections`` (HTML, or the
    figures), with ``extra_css`` after :data:`PAGE_CSS`."""

    title: str
    sections: tuple[str | Figures, ...]
    extra_css: str = ""

    @property
    def figures(self) -> tuple[Figure, ...]:
        return tuple(f for s in self.sections if isinstance(s, Figures) for f in s.items)

    def html(self, inline: bool = True) -> str:
        """The page; ``inline``: its figures inside it (one file), else linked by name."""
        body = "".join(s if isinstance(s, str) else s.html(inline) for s in self.sections)
        return _PAGE.substitute(title=escape(self.title), css=PAGE_CSS + self.extra_css,
                                body=body)

    def write(self, path: pathlib.Path) -> pathlib.Path:
        """Write the figures beside ``path``, then the page linking them (each atomically);
        returns ``path``."""
        for figure in self.figures:
            atomic_write_bytes(path.parent / figure.file, figure.png)
        atomic_write_text(path, self.html(inline=False))
        return path


class _LinkedImages(HTMLParser):
    """The ``src`` of every ``<img>`` of a page that links a file (not a ``data:`` URI)."""

    def __init__(self) -> None:
        super().__init__()
        self.files: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        src = dict(attrs).get("src") if tag == "img" else None
        # Figures beside the page only: a plain PNG file name, no folder.
        if (src and src.endswith(".png") and pathlib.PurePath(src).name == src
                and "/" not in src and "\\" not in src and src not in self.files):
            self.files.append(src)


def self_contained_html(page_path: pathlib.Path | str) -> str:
    """A page written by :meth:`Page.write`, read back with the figures it links inlined
    (for a page on disk; a :class:`Page` at hand renders this itself, ``html(inline=True)``).

    Raises:
        OSError: the page or one of its figures cannot be read.
    """
    path = pathlib.Path(page_path)
    text = path.read_text(encoding="utf-8")
    images = _LinkedImages()
    images.feed(text)
    for file in images.files:
        figure = Figure(file, "", (path.parent / file).read_bytes())
        text = text.replace(figure.img(inline=False), figure.img(inline=True))
    return text


def png(fig, dpi: int = 100) -> bytes:
    """A matplotlib ``Figure`` as PNG bytes."""
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


# -- wording both pages share ----------------------------------------------------------------


def when_text(started_at: Any) -> str:
    """An ISO time stamp as ``YYYY-MM-DD HH:MM`` (the text as recorded if not one)."""
    if not isinstance(started_at, str) or not started_at:
        return "–"
    try:
        when = _dt.datetime.fromisoformat(started_at)
    except ValueError:
        return started_at
    return f"{when:%Y-%m-%d %H:%M}"


def range_text(lo: Any, hi: Any) -> str:
    """An achieved range ``min–max°`` (``–`` if unknown)."""
    if not (finite(lo) and finite(hi)):
        return "–"
    return f"{lo:.1f}–{hi:.1f}°"


def patient_rows(patient: Patient) -> list[tuple[str, str]]:
    """The record's profile as (label, text) rows (plain text: escape it)."""
    rows = []
    if patient.birth_year is not None:
        rows.append(("Born", str(patient.birth_year)))
    rows += [("Sex", patient.sex), ("Height", f"{patient.height_m:.2f} m"),
             ("Mass", f"{patient.mass_kg:g} kg"), ("Affected side", patient.affected_side),
             ("Diagnosis", patient.diagnosis or "–")]
    for joint in JOINT_NAMES:
        rom = patient.rom(joint)
        rows.append((f"Measured range, {joint}", rom.text() if rom is not None
                     else "not measured"))
    return rows


__all__ = [
    "PAGE_CSS",
    "STATUS_TEXT",
    "Figure",
    "Figures",
    "Page",
    "escape",
    "finite",
    "number",
    "patient_rows",
    "png",
    "range_text",
    "row_table",
    "self_contained_html",
    "when_text",
]
