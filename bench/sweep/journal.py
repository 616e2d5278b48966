"""The sweep's journal: finished trials, appended and fsynced, so a rerun resumes."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from bench.sweep.config import SweepConfig
from calib.atomic import atomic_write_text
from calib.errors import InputError

JOURNAL_VERSION = 1


class Journal:
    """Append-only JSON lines beside the outputs: a header, then one line per trial.

    Each line is flushed and fsynced before the trial counts as done; a torn last line
    (a crash mid-write) is ignored on reading.
    """

    def __init__(self, path: Path, config: SweepConfig) -> None:
        self.path = path
        self.digest = config.digest()
        self.done: dict[tuple[int, ...], dict[str, Any]] = {}
        if path.exists():
            self._read(config)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            header = {"journal": JOURNAL_VERSION, "digest": self.digest, "config": config.to_dict()}
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(header) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
        self._fh = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close())

    def _read(self, config: SweepConfig) -> None:
        lines = self.path.read_text(encoding="utf-8").split("\n")
        try:
            header = json.loads(lines[0])
        except ValueError:
            raise InputError(f"{self.path}: not a sweep journal (unreadable header)") from None
        if not isinstance(header, dict) or header.get("journal") != JOURNAL_VERSION:
            raise InputError(f"{self.path}: not a sweep journal of version {JOURNAL_VERSION}")
        if header.get("digest") != self.digest:
            raise InputError(
                f"{self.path}: journal of another sweep configuration; use a new output "
                "folder or delete the journal to start over"
            )
        valid = set(map(tuple, config.trial_keys()))
        body = lines[1:]
        for k, line in enumerate(body):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except ValueError:
                if all(not rest.strip() for rest in body[k + 1 :]):
                    break  # torn final line: that trial is simply redone
                raise InputError(f"{self.path}: line {k + 2}: corrupt journal record") from None
            key = tuple(record["key"])
            if key not in valid:
                raise InputError(f"{self.path}: line {k + 2}: trial key {key} not in this sweep")
            self.done[key] = record
        # Drop a torn tail so later appends start on a fresh line.
        text = "\n".join(json.dumps(r) for r in [header, *self.done.values()]) + "\n"
        atomic_write_text(self.path, text)

    def append(self, records: Iterable[dict[str, Any]]) -> None:
        for record in records:
            self._fh.write(json.dumps(record) + "\n")
            self.done[tuple(record["key"])] = record
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()
