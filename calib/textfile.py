"""Reading the user's text files (CSV, JSON) with one-line errors that name the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from calib.errors import InputError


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
    text = read_text(path)
    if not text.strip():
        raise InputError(f"{path}: empty file")
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except ValueError as exc:
        raise InputError(f"{path}: invalid JSON ({exc})") from None


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} is not allowed")
