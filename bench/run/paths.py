"""The files one run writes (`python -m bench run`), all named from the recording's stem."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from bench.common.outputs import Output, check_folder, check_outputs, make_folder
from calib.files.atomic import TEMPORARY_NAME_EXTRA, check_name_length
from calib.observations.poses import metadata_path


@dataclass(frozen=True)
class RunPaths:
    """Where a run writes (README table): beside `recording`, with its stem.

    Attributes:
        recording: the `.rrd`.
        measurements: the measurement CSV (its sidecar: metadata_path of it).
        nominal, result: the nominal geometry and the identification result JSON.
        summary: the summary JSON (by default `<stem>.summary.json`).
        plan: the plan made in the run (`<stem>.plan.csv` and its sidecar), or None.
    """

    recording: Path
    measurements: Path
    nominal: Path
    result: Path
    summary: Path
    plan: Path | None = None

    @classmethod
    def beside(cls, recording: Path, summary: Path | None = None, plan: bool = False) -> RunPaths:
        """The paths of a run saved as `recording` (`summary` None: beside it)."""
        stem = recording.with_suffix("")

        def sibling(suffix: str) -> Path:
            return stem.with_name(stem.name + suffix)

        return cls(
            recording=recording,
            measurements=sibling(".csv"),
            nominal=sibling(".nominal.json"),
            result=sibling(".result.json"),
            summary=sibling(".summary.json") if summary is None else summary,
            plan=sibling(".plan.csv") if plan else None,
        )

    def items(self) -> Iterator[tuple[str, Path]]:
        """(kind, path) of each file written, in the order of the README table."""
        yield "measurements", self.measurements
        yield "nominal", self.nominal
        yield "result", self.result
        yield "recording", self.recording
        yield "summary", self.summary
        if self.plan is not None:
            yield "plan", self.plan

    def to_dict(self) -> dict[str, str]:
        """kind -> path (the summary's "files")."""
        return {kind: str(path) for kind, path in self.items()}

    def outputs(self) -> list[Output]:
        """Every file written, sidecars included, with the option that names it."""
        save = "--save"
        out = [
            Output(save, self.recording),
            Output(f"{save} (measurements)", self.measurements),
            Output(f"{save} (measurement metadata)", metadata_path(self.measurements)),
            Output(f"{save} (nominal geometry)", self.nominal),
            Output(f"{save} (result)", self.result),
            Output("--summary", self.summary),
        ]
        if self.plan is not None:
            out += [
                Output(f"{save} (plan)", self.plan),
                Output(f"{save} (plan metadata)", metadata_path(self.plan)),
            ]
        return out

    def check(self, inputs: tuple[Path, ...] = ()) -> None:
        """The output rule (bench.common.outputs), before any work.

        The recording's folder may be missing (`recordings/` on a first run): it is then
        checked to be creatable, and made only when the run writes (make_folder). Any
        other folder must exist (a mistyped --summary is an error, not a new tree).
        """
        for out in self.outputs():  # before any look at the folder: a stat fails on them
            check_name_length(out.path, out.option, TEMPORARY_NAME_EXTRA)
        folder = self.recording.parent
        new = () if folder.is_dir() else (check_folder(folder, "--save"),)
        check_outputs(self.outputs(), inputs, new)

    def make_folder(self) -> list[Path]:
        """Create the recording's folder if missing; the folders created (innermost first)."""
        return make_folder(self.recording.parent)
