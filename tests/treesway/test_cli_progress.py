"""The progress bar: drawn on a terminal with frames and ETA, silent when piped or quiet."""

import io

import pytest

from treesway.progress import ProgressBar, format_duration


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_bar_on_a_terminal_shows_frames_rate_and_eta():
    stream, clock = FakeTerminal(), Clock()
    bar = ProgressBar(100, stream=stream, clock=clock, interval=0.0, width=10)
    clock.now += 2.0
    bar(25)
    text = stream.getvalue()
    assert text.startswith("\rsimulating [##........]  25/100 frames")
    assert "12.5/s" in text and "ETA 0:06" in text  # 75 frames left at 12.5 frames/s
    clock.now += 6.0
    bar(100)
    bar.close()
    assert "done in 0:08" in stream.getvalue() and stream.getvalue().endswith("\n")


def test_bar_is_silent_when_piped_or_disabled():
    piped = io.StringIO()  # not a terminal
    bar = ProgressBar(10, stream=piped)
    bar(5)
    bar.close()
    assert piped.getvalue() == ""
    term = FakeTerminal()
    bar = ProgressBar(10, stream=term, enabled=False)
    bar(10)
    bar.close()
    assert term.getvalue() == ""


def test_bar_redraws_at_most_every_interval_but_always_at_the_end():
    stream, clock = FakeTerminal(), Clock()
    bar = ProgressBar(1000, stream=stream, clock=clock, interval=1.0)
    for i in range(1, 1000):
        clock.now += 0.001
        bar(i)
    draws_before_end = stream.getvalue().count("\r")
    bar(1000)
    assert draws_before_end == 1  # the first call, then nothing for under a second
    assert stream.getvalue().count("\r") == 2


def test_bar_takes_a_new_total_and_clamps():
    stream = FakeTerminal()
    bar = ProgressBar(10, stream=stream, interval=0.0)
    bar(3, 20)
    assert bar.total == 20 and " 3/20" in stream.getvalue()
    bar(50)
    assert bar.done == 20


def test_bad_total():
    with pytest.raises(ValueError, match="total"):
        ProgressBar(0)


@pytest.mark.parametrize("seconds, text", [(0, "0:00"), (75.2, "1:15"), (3725, "1:02:05"), (float("inf"), "--:--"),
                                           (float("nan"), "--:--")])
def test_format_duration(seconds, text):
    assert format_duration(seconds) == text
