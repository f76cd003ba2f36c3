"""What both benchmarks share: the machine description, targets, tables and output files."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import pathlib
from collections.abc import Sequence
from typing import Any

from rehab_app.files import atomic_write_bytes, atomic_write_text, dumps_json


@dataclasses.dataclass(frozen=True)
class Target:
    """A measured figure next to the figure it should reach.

    Attributes:
        name: What is measured.
        measured: The measured value as text (with its unit).
        goal: The target as text (``"≥ 1.2×"``).
        passed: Whether the target is reached; ``None`` if it could not be measured.
        note: How it was measured, when that matters to read it.
    """

    name: str
    measured: str
    goal: str
    passed: bool | None
    note: str = ""

    @property
    def verdict(self) -> str:
        return {True: "PASS", False: "MISS", None: "n/a"}[self.passed]

    def as_json(self) -> dict[str, Any]:
        return {"name": self.name, "measured": self.measured, "goal": self.goal,
                "result": self.verdict, "note": self.note}


def targets_table(targets: Sequence[Target]) -> str:
    return markdown_table(
        ["target", "measured", "goal", "result", "note"],
        [[t.name, t.measured, t.goal, t.verdict, t.note] for t in targets],
    )


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table (``|`` in cells escaped)."""

    def cell(value: Any) -> str:
        return str(value).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(cell(h) for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def csv_text(rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """``rows`` as CSV with a header: ``columns`` (others left out), or every key of the
    rows in first-seen order; a missing or ``None`` value is an empty cell."""
    if columns is None:
        columns = list(dict.fromkeys(key for row in rows for key in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), restval="",
                            extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def fmt(value: float | None, digits: int = 3) -> str:
    """A number with ``digits`` significant digits, ``–`` for missing or NaN."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}g}"


def jsonable(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None`` (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


def write_outputs(
    out_dir: pathlib.Path, stem: str, markdown: str, data: dict[str, Any]
) -> list[pathlib.Path]:
    """Write ``<stem>.md`` and ``<stem>.json`` atomically into ``out_dir``; return the paths."""
    out_dir = pathlib.Path(out_dir)
    md_path, json_path = out_dir / f"{stem}.md", out_dir / f"{stem}.json"
    atomic_write_text(md_path, markdown)
    atomic_write_text(json_path, dumps_json(jsonable(data)))
    return [md_path, json_path]


def save_figure(fig, path: pathlib.Path, dpi: int = 110) -> pathlib.Path:
    """Render a matplotlib ``Figure`` to PNG and write it atomically."""
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    atomic_write_bytes(path, buffer.getvalue())
    return path
