"""Reading the user's text files (CSV, JSON) with one-line errors that name the file."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

from calib.errors import InputError

# A plain decimal number: Python's float() also takes "0.08_5" (as 0.085) and digits of
# other scripts, which in a data file are typing errors, not numbers.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
# Data rows of a CSV are named by their line in the file: the header is line 1 and no
# empty row may stand between data rows (calib.measurements), so row j is line j + 2.
FIRST_DATA_LINE = 2


def csv_line(row: int) -> int:
    """The 1-based file line of the 0-based data row `row` of a measurement CSV."""
    return int(row) + FIRST_DATA_LINE


def plain_number_text(text: str) -> bool:
    """Whether `text` is written as a plain decimal number (what numpy's parser reads)."""
    return _NUMBER.fullmatch(text) is not None


def parse_cell(path: Path, line: int, column: str, text: str) -> float:
    """The finite number in one CSV cell, or InputError naming file, line and column."""
    if _NON_FINITE.fullmatch(text):
        raise InputError(f"{path}: line {line}, column {column}: non-finite value {text!r}")
    if not plain_number_text(text):
        what = "empty cell" if not text else f"not a number: {text!r}"
        raise InputError(f"{path}: line {line}, column {column}: {what}")
    value = float(text)
    if not math.isfinite(value):
        raise InputError(f"{path}: line {line}, column {column}: {text!r} overflows")
    return value


def data_rows(path: Path, rows: list[list[str]]) -> list[tuple[int, list[str]]]:
    """(line, cells) of the rows after the header; empty rows at the end are dropped.

    An empty row (blank, or separators only) between data rows is refused: it holds no
    measurement, and skipping it would shift every later row's number from its line.
    """
    body = list(enumerate(rows[1:], start=FIRST_DATA_LINE))
    while body and not any(c.strip() for c in body[-1][1]):
        body.pop()
    for line, row in body:
        if not any(c.strip() for c in row):
            raise InputError(
                f"{path}: line {line}: empty row between data rows (delete it: rows are "
                "named by their line)"
            )
    return body


def read_text(path: str | Path) -> str:
    """The UTF-8 text of `path`; unreadable or non-UTF-8 files raise InputError naming it."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None


def read_json(path: str | Path) -> Any:
    """Parse a JSON file; empty, malformed or non-finite (NaN, Infinity) input raises InputError."""
    # A UTF-8 byte-order mark (Windows editors write one) is not part of the JSON text.
    text = read_text(path).removeprefix("\ufeff")
    if not text.strip():
        raise InputError(f"{path}: empty file")
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique)
    except ValueError as exc:
        raise InputError(f"{path}: invalid JSON ({exc})") from None


def _unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object whose keys are unique (json keeps the last of two silently)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} is not allowed")
