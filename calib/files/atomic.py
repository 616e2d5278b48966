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


# An output is written under a temporary name beside it (`.NAME.XXXXXXXX.tmp`, and the
# probe of check_output_path `.NAME.XXXXXXXX.probe`): at most this many bytes longer.
TEMPORARY_NAME_EXTRA = 16


def _limits(path: Path) -> tuple[int, int]:
    """(longest name, longest path) in bytes of the file system holding `path`'s nearest
    existing folder (255 and 4096 where it cannot say)."""
    for folder in path.parents:
        try:
            return os.pathconf(folder, "PC_NAME_MAX"), os.pathconf(folder, "PC_PATH_MAX")
        except (OSError, ValueError):
            continue  # a missing folder, or one whose own name is too long
    return 255, 4096


def _short(name: str) -> str:
    return name if len(name) <= 40 else f"{name[:24]}...{name[-12:]}"


def check_name_length(path: str | os.PathLike[str], what: str, extra: int = 0) -> None:
    """InputError (`what`: ...) when a name in `path`, or the path itself, is longer than the
    file system allows (its NAME_MAX and PATH_MAX, in bytes), `extra` bytes added to the
    last name (TEMPORARY_NAME_EXTRA for a file written atomically). Looks at the text
    only: a stat of such a path fails with "File name too long" rather than saying more.
    """
    full = Path(os.path.abspath(os.fspath(path)))
    name_max, path_max = _limits(full)
    parts = full.parts[1:]
    for k, part in enumerate(parts):
        size = len(os.fsencode(part))
        allowed = name_max - (extra if k == len(parts) - 1 else 0)
        if size > allowed:
            why = (
                f" ({name_max} less the {extra} of the temporary name an atomic write uses)"
                if allowed < name_max
                else ""
            )
            raise InputError(
                f"{what}: the name {_short(part)!r} is {size} bytes, longer than the "
                f"{allowed} this file system allows{why}; give a shorter name"
            )
    size = len(os.fsencode(str(full))) + extra
    if size >= path_max:
        raise InputError(
            f"{what}: the path is {size} bytes, longer than the {path_max - 1} this file "
            "system allows; give a shorter path"
        )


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
    check_name_length(text, option, TEMPORARY_NAME_EXTRA)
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
