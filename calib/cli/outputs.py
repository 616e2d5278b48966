"""The output rule of calib's command line: check every output path before any work."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from calib.errors import InputError
from calib.files.atomic import check_output_path
from calib.observations.poses import metadata_path


def check_outputs(out: str, inputs: Sequence[str]) -> None:
    """Refuse a bad output path, a sidecar's name (`*.meta.json`: it would stand in for the
    metadata of a CSV beside it), or an input (or an input's metadata sidecar)."""
    check_output_path(out)
    check_not_sidecar(out)
    target = Path(out).resolve()
    for name in inputs:
        for path in (Path(name), metadata_path(name)):
            if path.resolve() == target:
                raise InputError(
                    f"--out {out}: is an input of this command ({path}); choose another"
                )


def check_not_sidecar(out: str | Path) -> None:
    """Refuse an output named like a measurement or plan sidecar (`NAME.meta.json`)."""
    if str(out).endswith(".meta.json"):
        raise InputError(
            f"--out {out}: is named like the metadata sidecar of {Path(str(out)[:-10] + '.csv')}"
            "; choose another name"
        )
