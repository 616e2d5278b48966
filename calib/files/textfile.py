"""Reading the user's text files (CSV, JSON) with one-line errors that name the file."""

from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
from pathlib import Path
from typing import Any

from calib.errors import InputError

# A plain decimal number: Python's float() also takes "0.08_5" (as 0.085) and digits of
# other scripts, which in a data file are typing errors, not numbers.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
# Data rows of a CSV are named by their line in the file: the header is line 1 and no
# empty row may stand between data rows (calib.observations.poses), so row j is line j + 2.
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


# What a text file may hold before it is refused instead of read (a file larger than this
# is no measurement campaign of a hexapod but a wrong file, and reading it whole could
# exhaust the memory): a CSV of about four million poses, a JSON far beyond any result.
MAX_TEXT_BYTES = 2**30
MAX_JSON_BYTES = 2**24
# Rows of a measurement CSV: twice the million poses the benchmarks identify (1.35 GB at
# 10^6); short rows within MAX_TEXT_BYTES could otherwise be forty million poses.
MAX_ROWS = 2_000_000
# Project JSON files nest five levels at most (a result's trace); deeper is not ours, and
# Python's parser recurses per level (a RecursionError, not a message, past about 1000).
MAX_JSON_DEPTH = 64


def exists(path: str | Path) -> bool:
    """Whether `path` names an entry (a sidecar, say). A name longer than the file system
    allows names none (Path.exists raises for it); an entry that cannot be looked at
    counts as there, so that reading it says why in one line."""
    try:
        os.stat(path)
    except OSError as exc:
        return exc.errno not in (errno.ENOENT, errno.ENOTDIR, errno.ENAMETOOLONG, errno.ELOOP)
    return True


def check_readable(path: str | Path, limit: int = MAX_TEXT_BYTES) -> None:
    """InputError naming `path` unless it is a regular file of at most `limit` bytes.

    Refused before reading: a device (/dev/zero never ends), a pipe (opening one waits for
    a writer), a socket, and a file larger than `limit` (the number is in the message).
    """
    path = Path(path)
    try:
        info = os.stat(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if stat.S_ISDIR(info.st_mode):
        raise InputError(f"{path}: cannot read (Is a directory)")
    if not stat.S_ISREG(info.st_mode):
        raise InputError(f"{path}: not a regular file (a device, pipe or socket); give a file")
    if info.st_size > limit:
        raise InputError(f"{path}: {info.st_size} bytes, more than the {limit} bytes allowed")


def read_bytes(path: str | Path, limit: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of the regular file `path` (check_readable), or InputError naming it."""
    check_readable(path, limit)
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)  # bounded: the file may have grown since the check
    except OSError as exc:
        raise InputError(f"{Path(path)}: cannot read ({exc.strerror})") from None
    if len(data) > limit:
        raise InputError(f"{Path(path)}: more than the {limit} bytes allowed")
    return data


def read_text(path: str | Path, limit: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of `path` (check_readable, universal newlines); unreadable or
    non-UTF-8 files raise InputError naming it."""
    path = Path(path)
    check_readable(path, limit)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read(limit + 1)  # bounded: the file may have grown since the check
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    if len(text) > limit:
        raise InputError(f"{path}: more than the {limit} bytes allowed")
    return text


def read_table_text(path: str | Path) -> str:
    """read_text of a measurement CSV, refused beyond MAX_ROWS data rows (the number in
    the message) before anything is parsed."""
    text = read_text(path)
    rows = text.count("\n", text.find("\n") + 1) + (not text.endswith("\n"))
    if rows > MAX_ROWS:
        raise InputError(f"{path}: {rows} rows, more than the {MAX_ROWS} poses allowed")
    return text


def read_json(path: str | Path) -> Any:
    """Parse a JSON file; empty, malformed or non-finite (NaN, Infinity) input, more than
    MAX_JSON_BYTES or nested deeper than MAX_JSON_DEPTH raises InputError."""
    # A UTF-8 byte-order mark (Windows editors write one) is not part of the JSON text.
    text = read_text(path, MAX_JSON_BYTES).removeprefix("\ufeff")
    if not text.strip():
        raise InputError(f"{path}: empty file")
    try:
        return loads_json(text)
    except ValueError as exc:
        raise InputError(f"{path}: invalid JSON ({exc})") from None


_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_JSON_BRACKET = re.compile(r"[\[\]{}]")


def check_json_depth(text: str) -> None:
    """ValueError when the JSON `text` nests deeper than MAX_JSON_DEPTH (before parsing:
    Python's parser recurses once per level)."""
    depth = deepest = 0
    for bracket in _JSON_BRACKET.findall(_JSON_STRING.sub("", text)):
        depth += 1 if bracket in "[{" else -1
        deepest = max(deepest, depth)
        if deepest > MAX_JSON_DEPTH:
            raise ValueError(f"nested deeper than {MAX_JSON_DEPTH} levels")


def loads_json(text: str) -> Any:
    """json.loads refusing duplicate keys, NaN and Infinity, and nesting deeper than
    MAX_JSON_DEPTH; every refusal is a ValueError."""
    check_json_depth(text)
    return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique)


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
