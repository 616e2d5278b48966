"""The sweep's journal: finished trials, appended and fsynced, so a rerun resumes."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from bench.sweep.config import SweepConfig
from bench.sweep.records import TrialKey, TrialRecord
from calib.errors import InputError
from calib.files.atomic import atomic_write_text
from calib.files.textfile import check_json_depth, read_bytes

JOURNAL_VERSION = 1
# How to get past a journal that does not belong to this command.
_AFRESH = "; add --restart to discard it and start afresh, or choose another --out"


class Journal:
    """Append-only JSON lines beside the outputs: a header, then one line per trial.

    Each line is flushed and fsynced before the trial counts as done; a torn last line
    (a crash mid-write) is ignored on reading.
    """

    def __init__(self, path: Path, config: SweepConfig) -> None:
        self.path = path
        self.digest = config.digest()
        self.done: dict[TrialKey, TrialRecord] = {}
        lines = self._lines(path) if path.exists() else None
        if lines is not None and not self._unused(lines):
            self._read(lines, config)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            header = {"journal": JOURNAL_VERSION, "digest": self.digest, "config": config.to_dict()}
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(header) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
        self._fh = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close())

    def _lines(self, path: Path) -> list[str]:
        """The journal's lines; InputError (with the --restart hint) unless UTF-8 text."""
        try:
            return read_bytes(path).decode("utf-8").split("\n")
        except UnicodeDecodeError as exc:
            raise InputError(
                f"{path}: not a sweep journal (byte {exc.start} is not UTF-8 text){_AFRESH}"
            ) from None
        except InputError as exc:
            raise InputError(f"{exc}{_AFRESH}") from None

    def _unused(self, lines: list[str]) -> bool:
        """True for an empty file or a journal header without a finished trial (a sweep
        that failed or was stopped before its first): replacing it loses nothing, so it
        blocks no command. Anything else, a file that is not a journal included, is read
        (and refused when it is not this sweep's journal)."""
        if not "".join(lines).strip():
            return True
        if any(line.strip() for line in lines[1:]):
            return False
        self._header(lines[0])  # a file that is not a journal is not replaced silently
        return True

    def _header(self, line: str) -> dict[str, Any]:
        try:
            check_json_depth(line)
            header = json.loads(line)
        except ValueError:
            raise InputError(
                f"{self.path}: not a sweep journal (unreadable header){_AFRESH}"
            ) from None
        if not isinstance(header, dict) or header.get("journal") != JOURNAL_VERSION:
            raise InputError(
                f"{self.path}: not a sweep journal of version {JOURNAL_VERSION}{_AFRESH}"
            )
        return header

    def _read(self, lines: list[str], config: SweepConfig) -> None:
        header = self._header(lines[0])
        if header.get("digest") != self.digest:
            raise InputError(
                f"{self.path}: holds the finished trials of another sweep configuration (an "
                f"earlier or failed command){_AFRESH}"
            )
        valid = set(map(tuple, config.trial_keys()))
        names = set(config.estimators)
        body = lines[1:]
        for k, line in enumerate(body):
            if not line.strip():
                continue
            where = f"{self.path}: line {k + 2}"
            try:
                check_json_depth(line)
                record = json.loads(line)
            except ValueError:
                if all(not rest.strip() for rest in body[k + 1 :]):
                    break  # torn final line: that trial is simply redone
                raise InputError(f"{where}: corrupt journal record{_AFRESH}") from None
            try:
                trial = TrialRecord.from_json(record, where)
            except InputError as exc:
                raise InputError(f"{exc}{_AFRESH}") from None
            if trial.key not in valid:
                raise InputError(f"{where}: trial key {trial.key} not in this sweep{_AFRESH}")
            sizes = {len(t.error) for t in trial.estimators.values()}
            if set(trial.estimators) != names or sizes != {config.error_size}:
                raise InputError(
                    f"{where}: malformed journal record (estimators or parameter count "
                    f"not this sweep's){_AFRESH}"
                )
            self.done[trial.key] = trial
        # Drop a torn tail so later appends start on a fresh line.
        lines = [json.dumps(header), *(json.dumps(r.to_json()) for r in self.done.values())]
        text = "\n".join(lines) + "\n"
        atomic_write_text(self.path, text)

    def append(self, records: Iterable[TrialRecord]) -> None:
        """Write finished trials, then flush and fsync: only then do they count as done."""
        for record in records:
            self._fh.write(json.dumps(record.to_json()) + "\n")
            self.done[record.key] = record
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()
