"""The output rule of every bench command.

1. Every output path is checked before any work (a bad path never costs a simulation).
2. An output that is an input of the command, or another output of it (the same file
   named twice, or one output's metadata sidecar), is refused.
3. Everything is written at the end, each file atomically (calib.files.atomic); a missing
   output folder is only checked at first (check_folder) and made when the command
   writes (make_folder), so a refused or failed command leaves no empty folder.

A bad path (empty, a directory, a missing or unwritable folder, a file system that takes
no files such as /proc) is a one-line InputError naming the option, never a traceback.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from calib.errors import InputError
from calib.files.atomic import check_folder_creatable, check_name_length, check_output_path


@dataclass(frozen=True)
class Output:
    """One file a command writes: its path and the option that names it (for errors)."""

    option: str
    path: Path


def check_outputs(
    outputs: Sequence[Output],
    inputs: Iterable[str | os.PathLike[str]] = (),
    new_folders: Iterable[Path] = (),
) -> None:
    """Raise InputError unless every output can be written and all are distinct files
    that are not inputs (compared after resolving links and `..`).

    Outputs inside `new_folders` (missing folders that check_folder found creatable) are
    not probed one by one: their folder does not exist yet and nothing is created here.
    """
    pending = {Path(f) for f in new_folders}
    for out in outputs:
        if out.path.parent not in pending:
            check_output_path(out.path, out.option)  # probes the folder by a temporary file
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


def check_folder(text: str | os.PathLike[str], option: str) -> Path:
    """An output folder that exists or can be created, checked before any work; creates
    nothing (make_folder does, when the command writes).

    Raises InputError (one line, naming `option`) for an empty name, an existing file or
    a path under one, or a missing folder whose nearest existing parent takes no new
    folder (tried by creating and removing one: permission bits say nothing of /proc or
    of root).
    """
    name = os.fspath(text)
    if not name.strip():
        raise InputError(f"{option}: empty path; give a folder")
    check_name_length(name, option)
    folder = Path(name)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{option} {name}: is a file, not a folder; give a folder")
    if folder.is_dir():
        return folder
    check_folder_creatable(folder, f"{option} {name}")
    return folder


def make_folder(folder: Path) -> list[Path]:
    """Create `folder` with its missing parents; return those created, innermost first
    (for remove_folders when the command then fails)."""
    missing = [f for f in (folder, *folder.parents) if not f.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    return missing


def remove_folders(created: Iterable[Path]) -> None:
    """Remove the folders make_folder created, innermost first, those still empty only."""
    for folder in created:
        with contextlib.suppress(OSError):
            folder.rmdir()
