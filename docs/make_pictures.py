"""Make the README's pictures from the recordings themselves, as the viewer shows them.

    .venv/bin/python docs/make_pictures.py            # from the repository root

1. Records the default run (`python -m bench run`), a run with the tracker in its own
   frame (`python -m bench run --frame tracker`), a noise sweep (`python -m bench
   sweep`, the analytic scene so that it takes seconds), a PUS and an RSS run (`python -m
   bench run --architecture pus|rss`) and the report of the real
   hexapod of examples/jugglebot (`calib identify --model 48 --frame tracker --noise
   estimate`, then `bench report` with its held-out day) into a temporary folder.
2. Refuses a recording whose default layout has a view that would be empty at first
   sight (bench.recording.readback.layout_problems).
3. Screenshots each with `../shared/tools/rrd-shot` (the project's Rerun web viewer in
   headless Chromium; `apt-get install -y chromium` if it is missing) into
   docs/pictures/run.png, tracker.png, sweep.png, pus_run.png, rss_run.png and
   jugglebot.png, then re-encodes each
   as a 256-colour PNG with Pillow when it is installed (a third of the size, the same to the eye).

The headless viewer draws in software and takes its time to load a recording, so each
screenshot waits `--wait` seconds (default 240; more on a busy machine): the whole
takes about a quarter of an hour.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "pictures"
RRD_SHOT = ROOT.parent / "shared" / "tools" / "rrd-shot"
# The sweep of the README's "Rehearsing a calibration", fewer trials and the analytic
# scene: the picture is about the layout, the figures come out the same to a few %.
JUGGLEBOT = ROOT / "examples" / "jugglebot"
SWEEP_ARGS = [
    "--noise-pos-range", "1e-6", "1e-4", "5", "--trials", "50", "--poses", "30,60",
    "--simulator", "analytic",
]  # fmt: skip


def _run(command: list[str]) -> None:
    """Run from the repository root (rrd-shot needs it); its output only if it fails."""
    print("+", " ".join(command), flush=True)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        sys.stderr.write(done.stdout + done.stderr)
        raise SystemExit(f"failed ({done.returncode}): {' '.join(command)}")


def _check(path: Path) -> None:
    """Stop before the screenshot when a view would be empty at the default cursor."""
    sys.path.insert(0, str(ROOT))
    from bench.recording.readback import layout_problems

    problems = layout_problems(path)
    if problems:
        raise SystemExit(f"{path}: " + "; ".join(problems))


def _shrink(picture: Path) -> None:
    """Re-encode as a 256-colour PNG when Pillow is there: the viewer's flat colours
    survive, the file is a third of the size (the README carries it)."""
    try:
        from PIL import Image
    except ImportError:
        return
    with Image.open(picture) as image:
        small = image.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    small.save(picture, optimize=True)


def _jugglebot(python: str, tmp: Path) -> Path:
    """The README's "A real machine": identify, then the report with the held-out day."""
    nominal, result = JUGGLEBOT / "nominal.json", tmp / "jugglebot.result.json"
    _run([python, "-m", "calib", "identify", "--nominal", str(nominal), "--measurements",
          str(JUGGLEBOT / "calib.csv"), "--out", str(result), "--model", "48", "--frame",
          "tracker", "--noise", "estimate"])  # fmt: skip
    report = tmp / "jugglebot.rrd"
    _run([python, "-m", "bench", "report", "--nominal", str(nominal), "--result", str(result),
          "--measurements", str(JUGGLEBOT / "calib.csv"), "--held-out",
          str(JUGGLEBOT / "valid.csv"), "--save", str(report)])  # fmt: skip
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wait", type=float, default=240.0, help="seconds per screenshot")
    parser.add_argument("--rrd-shot", type=Path, default=RRD_SHOT, help="the screenshot tool")
    parser.add_argument("--out", type=Path, default=OUT, help="where the PNGs go")
    args = parser.parse_args(argv)
    python = str(ROOT / ".venv" / "bin" / "python")
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="hexbench-pictures-") as tmp:
        run, tracker = Path(tmp) / "run" / "run.rrd", Path(tmp) / "tracker" / "run.rrd"
        sweep = Path(tmp) / "sweep"
        chains = {kind: Path(tmp) / kind / "run.rrd" for kind in ("pus", "rss")}
        for folder in (run.parent, tracker.parent, *(c.parent for c in chains.values())):
            folder.mkdir()
        _run([python, "-m", "bench", "run", "--save", str(run)])
        _run([python, "-m", "bench", "run", "--frame", "tracker", "--save", str(tracker)])
        _run([python, "-m", "bench", "sweep", "--out", str(sweep), *SWEEP_ARGS])
        for kind, recording in chains.items():
            _run([python, "-m", "bench", "run", "--architecture", kind, "--save", str(recording)])
        report = _jugglebot(python, Path(tmp))
        recordings = (("run", run), ("tracker", tracker), ("sweep", sweep / "sweep.rrd"),
                      ("pus_run", chains["pus"]), ("rss_run", chains["rss"]),
                      ("jugglebot", report))  # fmt: skip
        for _, recording in recordings:
            _check(recording)
        for name, recording in recordings:
            picture = args.out / f"{name}.png"
            _run([str(args.rrd_shot), str(recording), str(picture), f"{args.wait:g}"])
            _shrink(picture)
            print(f"wrote {picture.relative_to(ROOT) if picture.is_relative_to(ROOT) else picture}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
