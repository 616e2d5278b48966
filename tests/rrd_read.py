"""Reading a recording back in tests: one column of one entity, in logging order."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def rrd_column(path: Path, entity: str, name: str) -> list[Any]:
    """All values of column `name` of `entity` in the recording at `path`, in logging order."""
    from rerun.chunk import RrdReader

    values: list[Any] = []
    for chunk in RrdReader(path).stream().filter(content=entity):
        batch = chunk.to_record_batch()
        if name in batch.schema.names:
            values += batch.column(name).to_pylist()
    return values
