"""A sweep's output folder, written so that nothing is lost and read back only once checked.

``sweep.json`` names the plan (a digest of every run's complete session,
:func:`rehab_app.sweeps.plan_digest`) and says whether the sweep finished; ``sweep.csv``
gets each batch's rows appended as they arrive, flushed to the disk, and is rewritten in
run order at the end. ``resume`` reads the rows already there, checks the plan is the same,
and runs only the others: a sweep killed at any moment continues where it stopped, and no
row is written twice.

A kept row is trusted only if it is one the sweep could have written (:func:`row_problem`):
its run id once in the file and in the plan, its swept values the plan's for that run, its
status one a run ends with, its numbers finite or empty (the writer leaves a metric empty
where the run has none: a fault before the steady state, an engine error). A row that is
not is dropped, its run run again, and said (:attr:`SweepFolder.refused`).
"""

from __future__ import annotations

import csv
import io
import math
import os
import pathlib
import re
from collections.abc import Sequence
from typing import Any

from rehab_app.errors import InvalidInputError

ROW_STATUSES = ("completed", "stopped", "fault", "error")
"""What a sweep's row says of its run (``error``: the engine failed, a bug to report)."""


def row_problem(row: dict[str, Any], labels: dict[str, Any] | None) -> str | None:
    """Why ``row`` (as read from ``sweep.csv``) is not one the sweep writes for the run of
    ``labels`` (its planned swept values; ``None``: its run id is not in the plan), or
    ``None`` if it is."""
    if labels is None:
        return "its run id is not one of this sweep's runs"
    for column, planned in labels.items():
        if column in row and row[column] != ("" if planned is None else str(planned)):
            return (f"{column} is {str(row[column])[:40]!r}, the plan says "
                    f"{'' if planned is None else str(planned)!r}")
    for column, value in row.items():
        if column in labels or column == "fault_reason":
            continue
        if column == "status":
            if value not in ROW_STATUSES:
                return f"status {str(value)[:40]!r} is not one of {', '.join(ROW_STATUSES)}"
        elif column == "warnings":
            if not (isinstance(value, str) and value.isascii() and value.isdigit()):
                return f"warnings {str(value)[:40]!r} is not a count"
        elif value != "" and not _finite(value):
            return f"{column} {str(value)[:40]!r} is not a finite number (or empty)"
    return None


_FLOAT = re.compile(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?", re.ASCII)
"""A number as the writer writes it (``repr`` of a finite float, or an integer)."""


def _finite(text: Any) -> bool:
    return isinstance(text, str) and bool(_FLOAT.fullmatch(text)) \
        and math.isfinite(float(text))


def _run_id(text: Any) -> int | None:
    return int(text) if isinstance(text, str) and text.isascii() and text.isdigit() else None


class SweepFolder:
    """``sweep.csv`` written row by row, and ``sweep.json`` (see the module docstring).

    Attributes:
        done: The rows kept, by run id.
        refused: What ``resume`` dropped from ``sweep.csv``: one line per row, naming its
            run id (or line) and why; those runs run again.
    """

    def __init__(self, out: pathlib.Path, columns: Sequence[str], digest: str,
                 resume: bool, plan: Sequence[dict[str, Any]] | None = None) -> None:
        """``plan``: every run's swept values, by run id (what a kept row must match);
        ``None`` checks only the run ids' form and the values."""
        self.out = pathlib.Path(out)
        self.csv_path = self.out / "sweep.csv"
        self.json_path = self.out / "sweep.json"
        self.columns = list(columns)
        self.digest = digest
        self.plan = plan
        self.done: dict[int, dict[str, str]] = {}
        self.refused: list[str] = []
        self.out.mkdir(parents=True, exist_ok=True)
        if resume:
            self._read_existing()
        elif self.csv_path.exists() or self.json_path.exists():
            raise InvalidInputError.single(
                "--out", str(self.out),
                "a folder without a sweep (or --resume to continue the one there)")
        self._write_header_if_new()

    def _labels(self, run: int | None) -> dict[str, Any] | None:
        if run is None:
            return None
        if self.plan is None:
            return {}
        return self.plan[run] if run < len(self.plan) else None

    def _read_existing(self) -> None:
        from rehab_app.files import read_json_file

        if not self.json_path.exists():
            raise InvalidInputError.single("--resume", str(self.out),
                                           "a folder with a sweep.json to continue")
        info = read_json_file(self.json_path)
        if not isinstance(info, dict) or info.get("plan") != self.digest:
            raise InvalidInputError.single(
                "--resume", str(self.out),
                "the same sweep: this folder's was made with other arguments or files")
        if not self.csv_path.exists():
            return
        text = self.csv_path.read_text(encoding="utf-8")
        complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
        reader = csv.DictReader(io.StringIO(complete))
        if reader.fieldnames != self.columns:
            raise InvalidInputError.single("--resume", str(self.csv_path),
                                           "the columns of this sweep")
        rows: dict[int, list[dict[str, str]]] = {}
        for line, row in enumerate(reader, start=2):
            run = _run_id(row.get("run"))
            why = ("it has more or fewer values than columns" if None in row.keys()
                   or None in row.values() else row_problem(row, self._labels(run)))
            if why is not None or run is None:
                again = (f", run {run} runs again" if run is not None
                         and self._labels(run) is not None else "")
                self.refused.append(f"line {line} (run {str(row.get('run'))[:20]!r}): {why}: "
                                    f"dropped{again}")
                continue
            rows.setdefault(run, []).append(row)
        for run, kept in sorted(rows.items()):
            if len(kept) > 1:
                self.refused.append(f"run {run}: {len(kept)} rows (a run has one): dropped, "
                                    f"run {run} runs again")
            else:
                self.done[run] = kept[0]
        if complete != text or self.refused:  # a half-written last line, or refused rows
            self._rewrite(list(self.done.values()))

    def _rewrite(self, rows: Sequence[dict[str, Any]]) -> None:
        from rehab_app.files import atomic_write_text

        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=self.columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        atomic_write_text(self.csv_path, buffer.getvalue())

    def _write_header_if_new(self) -> None:
        if not self.csv_path.exists():
            self._rewrite([])

    def write_info(self, **info: Any) -> None:
        from rehab_app.files import write_json

        write_json(self.json_path, {"plan": self.digest, **info})

    def append(self, rows: Sequence[dict[str, Any]]) -> None:
        """Append the rows not written yet, in one write, and flush them to the disk."""
        fresh = [r for r in rows if int(r["run"]) not in self.done]
        if not fresh:
            return
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=self.columns, lineterminator="\n",
                                extrasaction="ignore")
        writer.writerows(fresh)
        with open(self.csv_path, "a", encoding="utf-8", newline="") as f:
            f.write(buffer.getvalue())
            f.flush()
            os.fsync(f.fileno())
        for row in fresh:
            self.done[int(row["run"])] = row

    def finish(self) -> list[dict[str, str]]:
        """Rewrite ``sweep.csv`` in run order (atomically); its rows as read back."""
        text = self.csv_path.read_text(encoding="utf-8")
        rows = sorted(csv.DictReader(io.StringIO(text)), key=lambda r: int(r["run"]))
        self._rewrite(rows)
        return rows


__all__ = ["ROW_STATUSES", "SweepFolder", "row_problem"]
