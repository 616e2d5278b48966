"""Per-pose logging into a Rerun recording: columns (`send_columns`) against the `rr.log` loop.

    python benchmarks/bench_logging.py [--sizes 1000,10000,100000] [--baseline-max 100000]
                                       [--repeat K]

What `bench run` logs for every pose, on the poses of a run (random poses about home,
the tracker reading each in its own frame): the platform's transform, the six legs as
line strips with colours and labels, the tracker reading (a point, its frame and axes),
on the `pose` and `sim_time` timelines; and, for a laser tracker with three reflectors,
each pose's points. Ours: bench.recording.Recorder.log_poses and log_point_readings,
which send each entity's rows for the whole batch in one `send_columns` call. Baseline,
in the same run on the same poses: bench.recording.rows, the per-pose `rr.log` loop the
Recorder used before, logging the same rows (tests/recording/test_columns.py checks they
are the same). Each time covers the call and the flush of the file sink (the rows are
written when it returns); the recording is opened and closed outside it. Target:
<= 50 us per pose.

Runs in the default environment; BLAS pools pinned to one thread as the bench's entry
points pin them (the Recorder solves each pose's leg lengths with numpy). Every figure
is the best of K repeats (the machine is shared; the fastest repeat is the least
disturbed).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.linalg  # noqa: F401  (loaded before the pools are pinned: it has its own)

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.recording import Recorder
from bench.recording.rows import log_point_readings_by_row, log_poses_by_row
from calib.mechanism.design import default_design
from calib.mechanism.rotations import rpy_to_matrix
from calib.threads import pin_blas_threads

TARGET_US = 50.0
MEASURED = "world/tracker_frame/true/measured"
POINTS = "world/tracker_frame/true/points"


def _poses(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """n poses about home (+-40 mm, +-0.1 rad), readings 10 um off, three reflectors."""
    rng = np.random.default_rng(seed)
    p = np.array([0.0, 0.0, 0.55]) + rng.uniform(-0.04, 0.04, (n, 3))
    R = rpy_to_matrix(rng.uniform(-0.1, 0.1, (n, 3)))
    return {
        "p": p,
        "R": R,
        "t": np.cumsum(rng.uniform(0.05, 0.2, n)),
        "mp": p + rng.normal(0.0, 1e-5, (n, 3)),
        "points": p[:, None, :] + rng.normal(0.0, 0.1, (n, 3, 3)),
    }


def _time(log: Callable[[Recorder], None], folder: Path) -> float:
    """Seconds for `log` and the flush of the file sink, in a fresh recording."""
    with Recorder(folder / "bench.rrd") as rec:
        start = time.perf_counter()
        log(rec)
        rec._rec.flush()
        seconds = time.perf_counter() - start
        rec.close()
    return seconds


def _cases(d: dict[str, np.ndarray]) -> dict[str, tuple[Callable[[Recorder], None], ...]]:
    """Per kind of content, (columns, per-pose loop) logging the same rows."""
    design = default_design()
    args = (0, design, d["p"], d["R"], d["t"], d["mp"], d["R"])
    return {
        "pose tracker": (
            lambda rec: rec.log_poses(*args, measured_entity=MEASURED),
            lambda rec: log_poses_by_row(rec, *args, measured_entity=MEASURED),
        ),
        "3 reflectors": (
            lambda rec: rec.log_point_readings(0, d["points"], d["t"], POINTS),
            lambda rec: log_point_readings_by_row(rec, 0, d["points"], d["t"], POINTS),
        ),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,10000,100000", help="poses, comma-separated")
    parser.add_argument(
        "--baseline-max",
        type=int,
        default=100000,
        help="largest size the per-pose loop is timed at (1-4 ms a pose: minutes at 1e5)",
    )
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    pin_blas_threads()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"per-pose logging into an .rrd, best of {args.repeat} (baseline: the rr.log loop, "
          f"same rows; target <= {TARGET_US:g} us/pose)")  # fmt: skip
    header = f"{'content':<14}{'poses':>8}{'columns s':>11}{'us/pose':>9}"
    print(header + f"{'loop s':>10}{'us/pose':>9}{'loop/columns':>14}  target")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # Warm-up: rerun converts some components through modules it imports on first use.
        for calls in _cases(_poses(10)).values():
            for call in calls:
                _time(call, folder)
        for n in sizes:
            data = _poses(n)
            for kind, (columns, loop) in _cases(data).items():
                ours = min(_time(columns, folder) for _ in range(args.repeat))
                row = f"{kind:<14}{n:>8}{ours:>11.3f}{ours / n * 1e6:>9.1f}"
                if n <= args.baseline_max:
                    # The loop is slow at large sizes: its best of fewer repeats there.
                    k = args.repeat if n <= 10000 else 1
                    base = min(_time(loop, folder) for _ in range(k))
                    row += f"{base:>10.3f}{base / n * 1e6:>9.1f}{base / ours:>14.1f}"
                else:
                    row += f"{'-':>10}{'-':>9}{'-':>14}"
                verdict = "met" if ours / n * 1e6 <= TARGET_US else "MISSED"
                print(f"{row}  {verdict}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
