"""A tiny, dependency-free progress bar for long runs, drawn on stderr.

It draws only where a person is watching (stderr is a TTY) unless forced, so logs, pipes
and CI output stay clean. Redraws are throttled, because a simulation may report tens of
thousands of steps and each write to a terminal costs more than a step.
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import TextIO


class ProgressBar:
    """A one-line text progress bar: ``label [#####.....]  42%  1.3 s``.

    Parameters
    ----------
    total : int
        Number of units of work (e.g. time steps) that make 100 %.
    label : str
        Text in front of the bar.
    stream : TextIO, optional
        Where to draw; stderr (looked up at construction) when None.
    force : bool
        Draw even when the stream is not a TTY.
    width : int
        Number of characters of the bar itself.
    min_interval : float, s
        Least wall-clock time between two redraws; the final state is always drawn.

    Notes
    -----
    ``update(n)`` advances by n units (like tqdm), it does not set the position.
    Usable as a context manager; leaving the block closes the bar.
    """

    def __init__(self, total: int, label: str = "", *, stream: TextIO | None = None,
                 force: bool = False, width: int = 30, min_interval: float = 0.1) -> None:
        self.total = max(int(total), 0)
        self.label = label
        self.count = 0
        self._stream = sys.stderr if stream is None else stream
        self._width = width
        self._min_interval = min_interval
        self._start = time.monotonic()
        self._last_draw = -float("inf")
        self._closed = False
        self.enabled = force or _is_tty(self._stream)

    def update(self, n: int = 1) -> None:
        """Advance by n units of work and redraw if enough time has passed."""
        self.count = min(self.count + n, self.total) if self.total else self.count + n
        now = time.monotonic()
        if self.enabled and now - self._last_draw >= self._min_interval:
            self._draw(now)

    def close(self) -> None:
        """Draw the final state and end the line; further calls do nothing."""
        if self._closed:
            return
        self._closed = True
        if self.enabled:
            self._draw(time.monotonic())
            self._stream.write("\n")
            self._stream.flush()

    def render(self, elapsed: float) -> str:
        """The bar's text for the current count after elapsed seconds of wall time."""
        fraction = self.count / self.total if self.total else 1.0
        filled = int(round(fraction * self._width))
        bar = "#" * filled + "." * (self._width - filled)
        prefix = f"{self.label} " if self.label else ""
        return f"{prefix}[{bar}] {fraction * 100.0:3.0f}%  {elapsed:.1f} s"

    def _draw(self, now: float) -> None:
        self._last_draw = now
        # \r returns to the line start so each redraw overwrites the previous one
        self._stream.write("\r" + self.render(now - self._start))
        self._stream.flush()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _is_tty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or file-less stream
        return False
