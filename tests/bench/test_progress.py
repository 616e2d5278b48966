"""The console progress indicator: what it writes on a pipe and on a terminal."""

from __future__ import annotations

import io

import pytest

from bench.common.progress import NullProgress, Progress, ProgressLike


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_pipe_writes_one_line_per_tenth_and_a_final_line() -> None:
    out = io.StringIO()
    clock = _Clock()
    progress = Progress(out, interactive=False, clock=clock)
    progress.start("measuring", 50)
    for _ in range(50):
        progress.advance()
    clock.now = 1.25
    progress.finish("ok")
    lines = out.getvalue().splitlines()
    # 0/50, then 5/50 .. 45/50 at each tenth, then the final line.
    assert lines[0] == "measuring: 0/50"
    assert lines[1:-1] == [f"measuring: {5 * k}/50" for k in range(1, 10)]
    assert lines[-1] == "measuring: 50/50 done in 1.25 s ok"
    assert "\r" not in out.getvalue()


def test_terminal_redraws_in_place() -> None:
    out = io.StringIO()
    progress = Progress(out, interactive=True, clock=_Clock())
    progress.start("settling", 4)
    progress.advance(2)
    progress.finish()
    text = out.getvalue()
    assert text.count("\n") == 1
    assert "[############------------] 2/4  50%" in text
    assert text.endswith("settling: 4/4 done in 0.00 s\x1b[K\n")


def test_advance_is_clamped_and_ignored_when_idle() -> None:
    out = io.StringIO()
    progress = Progress(out, interactive=False, clock=_Clock())
    progress.advance()
    assert out.getvalue() == ""
    progress.start("x", 2)
    progress.advance(5)
    progress.finish()
    assert out.getvalue().splitlines()[-1] == "x: 2/2 done in 0.00 s"


def test_negative_total_is_rejected() -> None:
    with pytest.raises(ValueError, match="total"):
        Progress(io.StringIO()).start("x", -1)


def test_null_progress_writes_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    # What library calls without a console get: the protocol's calls, and no output.
    progress: ProgressLike = NullProgress()
    progress.start("x", 3)
    progress.advance()
    progress.finish("done")
    captured = capsys.readouterr()
    assert (captured.out, captured.err) == ("", "")
