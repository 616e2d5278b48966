"""The output rule of every bench command.

1. Every output path is checked before any work (a bad path never costs a simulation).
2. An output that is an input of the command, or another output of it (the same file
   named twice, or one output's metadata sidecar), is refused.
3. Everything is written at the end, each file atomically (calib.atomic).

A bad path (empty, a directory, a missing or unwritable folder, a file system that takes
no files such as /proc) is a one-line InputError naming the option, never a traceback.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from calib.atomic import check_output_path
from calib.errors import InputError


@dataclass(frozen=True)
class Output:
    """One file a command writes: its path and the option that names it (for errors)."""

    option: str
    path: Path


def check_outputs(outputs: Sequence[Output], inputs: Iterable[str | os.PathLike[str]] = ()) -> None:
    """Raise InputError unless every output can be written and all are distinct files
    that are not inputs (compared after resolving links and `..`)."""
    for out in outputs:
        check_output_path(out.path, out.option)
        _probe(out)
    seen: dict[Path, Output] = {}
    for out in outputs:
        key = out.path.resolve()
        if key in seen:
            first = seen[key]
            raise InputError(
                f"{out.option} {out.path}: is also the {first.option} output ({first.path}); "
                "give each output its own file"
            )
        seen[key] = out
    for name in inputs:
        key = Path(name).resolve()
        if key in seen:
            out = seen[key]
            raise InputError(
                f"{out.option} {out.path}: is an input of this command; choose another file"
            )


def _probe(out: Output) -> None:
    """Create and remove a temporary file beside the output: write permission bits say
    nothing of read-only or pseudo file systems (/proc, /sys), and root passes them all."""
    folder = out.path.parent
    try:
        fd, name = tempfile.mkstemp(prefix=f".{out.path.name}.", suffix=".probe", dir=folder)
    except OSError as exc:
        raise InputError(f"{out.option} {out.path}: cannot write ({exc.strerror})") from None
    os.close(fd)
    Path(name).unlink(missing_ok=True)


def prepare_folder(text: str | os.PathLike[str], option: str) -> Path:
    """An output folder, created when missing (with its parents), before any work.

    Raises InputError (one line) for an empty name, an existing file, or a folder that
    cannot be created.
    """
    name = os.fspath(text)
    if not name.strip():
        raise InputError(f"{option}: empty path; give a folder")
    folder = Path(name)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{option} {name}: is a file, not a folder; give a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{option} {name}: cannot create the folder ({exc.strerror})") from None
    return folder
