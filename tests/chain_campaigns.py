"""Command-line runs on PUS / RSS campaigns of the bench, for the chain tests: a main
(bench's or calib's) on argv with its output captured, and a noise-free `bench measure`
campaign of either kind."""

from __future__ import annotations

import io
from pathlib import Path

from bench.cli import main as bench_main


def run_main(main: object, *argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), out, err)  # type: ignore[operator]
    return code, out.getvalue(), err.getvalue()


def measure_chain(tmp_path: Path, kind: str, *extra: str) -> Path:
    csv = tmp_path / "m.csv"
    code, _, err = run_main(
        bench_main, "measure", "--architecture", kind, "--out", str(csv), "--poses", "40",
        "--seed", "5", "--noise-pos", "0", "--noise-rot", "0", "--noise-enc", "0", *extra,
    )  # fmt: skip
    assert code == 0, err
    return csv
