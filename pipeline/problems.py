"""Validation results: stable reason codes and a report object, never a bare exception.

Every problem names the file, the row (1-based line of the file), the cycle where
known, the column and the rule, so that a user reading an ingest report knows
what to fix without opening a debugger.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import Enum


class Reason(str, Enum):
    """Stable reason codes. The values are what manifests and reports store."""

    EMPTY_FILE = "empty_file"
    NOT_TEXT = "not_text"
    UNKNOWN_LAYOUT = "unknown_layout"
    LINE_ENDINGS = "line_endings"
    WRONG_FIELD_COUNT = "wrong_field_count"
    NON_NUMERIC = "non_numeric"
    TRUNCATED_LAST_ROW = "truncated_last_row"
    MISSING_REQUIRED = "missing_required"
    NON_FINITE = "non_finite"
    INCOMPLETE_OBJECT = "incomplete_object"
    CYCLE_MISMATCH = "cycle_mismatch"
    CYCLE_ORDER = "cycle_order"
    COUNT_OUT_OF_RANGE = "count_out_of_range"
    OUT_OF_DOMAIN = "out_of_domain"
    IO_ERROR = "io_error"
    BAD_NAME = "bad_name"
    TOO_LARGE = "too_large"

    def __str__(self) -> str:  # so f-strings print the code
        return self.value


#: One line per code: the rule it stands for.
RULES: dict[Reason, str] = {
    Reason.EMPTY_FILE: "a game file holds at least one data row (a header line and blank lines are not rows)",
    Reason.NOT_TEXT: "a game file is uncompressed ASCII text",
    Reason.UNKNOWN_LAYOUT: "the first row has 371 (A), 369 (B) or 275 (C) fields",
    Reason.LINE_ENDINGS: "rows end with LF or CR LF (not a lone CR, as old Mac files do)",
    Reason.WRONG_FIELD_COUNT: "every row has the layout's field count",
    Reason.NON_NUMERIC: "every field is a number (or nan, in any case or sign, where a value may be unknown)",
    Reason.TRUNCATED_LAST_ROW: "the last row is complete",
    Reason.MISSING_REQUIRED: "the cycle and the accurate block are always present",
    Reason.NON_FINITE: "values are finite (no inf, and no NaN left after parsing: nan means NULL)",
    Reason.INCOMPLETE_OBJECT: "an object's x, y and pos_count are known or unknown together",
    Reason.CYCLE_MISMATCH: "the second cycle column equals the first",
    Reason.CYCLE_ORDER: "cycles strictly increase (no duplicate, no step back)",
    Reason.COUNT_OUT_OF_RANGE: "counts lie in their range",
    Reason.OUT_OF_DOMAIN: "values lie in their physical domain",
    Reason.IO_ERROR: "the file can be read",
    Reason.BAD_NAME: "a file name is valid UTF-8 (it is stored in the manifest), and a name of the AutoTest form YYYY-MM-DD-HH-MM-SS_<unum>_E<port>.csv holds a real date "
                     "and time, an observer unum 1..11 and a server port 1..65535",
    Reason.TOO_LARGE: "a game file is at most the size cap (pipeline.ingest.gamefile.MAX_FILE_BYTES, 100 MB; "
                      "a real game is about 10 MB)",
}


@dataclass(frozen=True)
class Problem:
    """One violated rule at one place in one file."""

    code: Reason
    file: str
    message: str
    row: int | None = None  # 1-based line number in the file
    cycle: int | None = None
    column: str | None = None  # canonical name, or "field <i>" before mapping
    column_index: int | None = None  # 0-based field index in the file
    value: str | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["code"] = self.code.value
        return d


def make_problem(code: Reason, file: str, detail: str, *, row: int | None = None, cycle: int | None = None,
                 column: str | None = None, column_index: int | None = None, value: object = None) -> Problem:
    """Build a problem whose message names file, row/cycle, column and rule."""
    where = [file]
    if row is not None:
        where.append(f"row {row}")
    if cycle is not None:
        where.append(f"cycle {cycle}")
    if column is not None:
        where.append(f"column {column}" + (f" (field {column_index})" if column_index is not None else ""))
    elif column_index is not None:
        where.append(f"field {column_index}")
    msg = f"{', '.join(where)}: [{code.value}] {detail} (rule: {RULES[code]})"
    return Problem(code, file, msg, row, cycle, column, column_index, None if value is None else str(value))


@dataclass
class Report:
    """The verdict on one file. ``ok`` when no problem was found."""

    file: str
    layout: str | None = None
    rows: int = 0
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def reason(self) -> Reason | None:
        """The first problem's code: the file's quarantine reason."""
        return self.problems[0].code if self.problems else None

    @property
    def codes(self) -> list[str]:
        return sorted({p.code.value for p in self.problems})

    def add(self, problem: Problem) -> None:
        self.problems.append(problem)

    def summary(self) -> str:
        if self.ok:
            return "valid"
        return "invalid: " + "; ".join(p.message for p in self.problems[:5]) + (
            f" (+{len(self.problems) - 5} more)" if len(self.problems) > 5 else "")

    def to_dict(self) -> dict:
        return {"file": self.file, "layout": self.layout, "rows": self.rows, "ok": self.ok,
                "problems": [p.to_dict() for p in self.problems]}
