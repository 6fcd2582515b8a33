"""The progress bar: silent off a terminal, correct text when drawn."""

from __future__ import annotations

import io

from isolator_tmm.progress import ProgressBar


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_not_drawn_when_stream_is_no_tty() -> None:
    stream = io.StringIO()
    with ProgressBar(10, "run", stream=stream) as bar:
        bar.update(5)
        bar.update(5)
    assert stream.getvalue() == ""
    assert bar.count == 10


def test_forced_bar_ends_at_full_count_with_one_newline() -> None:
    stream = io.StringIO()
    with ProgressBar(200, "simulate", stream=stream, force=True, min_interval=0.0) as bar:
        for _ in range(2):
            bar.update(100)
    text = stream.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1
    last = text.rstrip("\n").split("\r")[-1]
    assert last.startswith("simulate [" + "#" * 30 + "] 100%")


def test_drawn_on_a_tty_and_update_advances() -> None:
    stream = _Tty()
    bar = ProgressBar(4, stream=stream, width=4, min_interval=0.0)
    bar.update()
    assert stream.getvalue().split("\r")[-1].startswith("[#...]  25%")
    bar.close()
    bar.close()  # a second close draws nothing more
    assert stream.getvalue().count("\n") == 1


def test_redraws_are_throttled() -> None:
    stream = io.StringIO()
    bar = ProgressBar(1000, stream=stream, force=True, min_interval=3600.0)
    for _ in range(1000):
        bar.update()
    assert stream.getvalue().count("\r") == 1  # only the first update drew


def test_count_is_capped_and_zero_total_is_safe() -> None:
    bar = ProgressBar(3, stream=io.StringIO())
    bar.update(10)
    assert bar.count == 3
    empty = ProgressBar(0, stream=io.StringIO())
    empty.update()
    assert "100%" in empty.render(0.0)
