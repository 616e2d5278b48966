"""A small console progress indicator writing to an injected text stream.

On a terminal it redraws one line in place (carriage return); on a pipe or file it writes
a line at each tenth of the work, so logs stay short. Library code receives a `Progress`
(or `NullProgress`) and never prints itself.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol, TextIO

_BAR_WIDTH = 24


class ProgressLike(Protocol):
    """What library code may call: start a task, advance it, finish it."""

    def start(self, label: str, total: int) -> None: ...

    def advance(self, count: int = 1) -> None: ...

    def finish(self, message: str = "") -> None: ...


class NullProgress:
    """Reports nothing (tests, library use)."""

    def start(self, label: str, total: int) -> None:
        """Begin a task of `total` units."""

    def advance(self, count: int = 1) -> None:
        """`count` more units are done."""

    def finish(self, message: str = "") -> None:
        """The task is done."""


class Progress:
    """Progress of one task at a time on `stream`.

    Args:
        stream: where to write (e.g. sys.stderr, so stdout stays clean for results).
        interactive: redraw in place; by default when `stream` is a terminal.
        clock: seconds, monotonic (injectable for tests).
    """

    def __init__(
        self,
        stream: TextIO,
        *,
        interactive: bool | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self._stream = stream
        isatty = getattr(stream, "isatty", None)
        self._interactive = bool(isatty()) if interactive is None and isatty else bool(interactive)
        self._clock = clock
        self._label = ""
        self._total = 0
        self._done = 0
        self._started = 0.0
        self._last_decile = -1
        self._active = False

    def start(self, label: str, total: int) -> None:
        """Begin a task of `total` (>= 0) units."""
        if total < 0:
            raise ValueError(f"progress total must be >= 0, got {total}")
        self._label, self._total, self._done = label, total, 0
        self._started = self._clock()
        self._last_decile = -1
        self._active = True
        self._draw()

    def advance(self, count: int = 1) -> None:
        """`count` more units are done (clamped to the total)."""
        if not self._active:
            return
        self._done = min(self._total, self._done + count)
        self._draw()

    def finish(self, message: str = "") -> None:
        """The task is done: the final line with the elapsed time, and `message` if given."""
        if not self._active:
            return
        self._done = self._total
        elapsed = self._clock() - self._started
        tail = f" {message}" if message else ""
        line = f"{self._label}: {self._total}/{self._total} done in {elapsed:.2f} s{tail}"
        if self._interactive:
            self._stream.write("\r" + line + "\x1b[K\n")
        else:
            self._stream.write(line + "\n")
        self._stream.flush()
        self._active = False

    def _draw(self) -> None:
        fraction = self._done / self._total if self._total else 1.0
        if self._interactive:
            filled = round(fraction * _BAR_WIDTH)
            bar = "#" * filled + "-" * (_BAR_WIDTH - filled)
            self._stream.write(
                f"\r{self._label}: [{bar}] {self._done}/{self._total} {100 * fraction:3.0f}%\x1b[K"
            )
            self._stream.flush()
            return
        decile = int(10 * fraction)
        if decile > self._last_decile and self._done < self._total:
            self._last_decile = decile
            self._stream.write(f"{self._label}: {self._done}/{self._total}\n")
            self._stream.flush()
