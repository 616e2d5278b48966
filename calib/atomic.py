"""Atomic file output: write to a temporary file in the same folder, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from calib.errors import InputError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path`, on error it is removed.

    A crash therefore never leaves a half-written file under the final name. The folder
    must exist (a mistyped path is an error, not a new folder tree); the file gets the
    permissions of an ordinary new file (0666 less the umask), not mkstemp's 0600.
    """
    # Through a symbolic link to its target: replacing the link would leave the target stale.
    final = Path(path).resolve() if Path(path).is_symlink() else Path(path)
    if final.exists() and not final.is_file():
        raise InputError(f"{path}: exists and is not a regular file; cannot replace it")
    if not final.parent.is_dir():
        raise InputError(f"{final}: cannot write, folder {final.parent} does not exist")
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    except OSError as exc:
        raise InputError(f"{final}: cannot write ({exc.strerror})") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def check_output_path(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """Raise InputError (one line) unless `path` can be written as a file; checked before
    any work so that a bad output never costs a computation or leaves a partial result.

    Refused: an empty name, an existing directory or other non-regular file (a device such
    as /dev/null, a pipe: the atomic rename would replace it), a missing or unwritable
    folder (tried by creating and removing a file there: permission bits do not tell, e.g.
    for root or in /proc). A symbolic link is written through to its target.
    """
    text = os.fspath(path)
    if not text.strip():
        raise InputError(f"{option}: empty path; give a file name")
    final = Path(text)
    if final.is_dir():
        raise InputError(f"{option} {text}: is a directory; give a file name inside it")
    if final.exists() and not final.is_file():
        raise InputError(
            f"{option} {text}: exists and is not a regular file (a device or pipe); give a file"
        )
    final = final.resolve() if final.is_symlink() else final
    folder = final.parent
    if not folder.is_dir():
        raise InputError(f"{option} {text}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK) or (
        final.exists() and not os.access(final, os.W_OK)
    ):
        raise InputError(f"{option} {text}: not writable")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".probe", dir=folder)
    except OSError as exc:
        raise InputError(f"{option} {text}: cannot write in {folder} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)
    return final


def check_folder_creatable(folder: Path, what: str) -> None:
    """Raise InputError (`what`: ...) unless the missing `folder` can be created: its nearest
    existing parent is a folder that takes a new one (tried by creating and removing a
    folder there: permission bits say nothing of /proc or of root). Creates nothing."""
    parent = next(p for p in folder.absolute().parents if p.exists())  # "/" at the latest
    if not parent.is_dir():
        raise InputError(f"{what}: {parent} is a file, not a folder; give a folder")
    try:
        probe = tempfile.mkdtemp(prefix=".probe.", dir=parent)
    except OSError as exc:
        raise InputError(
            f"{what}: cannot create the folder in {parent} ({exc.strerror or exc})"
        ) from None
    os.rmdir(probe)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write `text` to `path` atomically (UTF-8)."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
