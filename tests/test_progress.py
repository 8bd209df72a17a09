"""Progress reporting: readable when piped, live bars on a terminal, silent when disabled."""

from __future__ import annotations

import io

import pytest

from s3rr_gym.progress import Progress, SB3ProgressCallback, as_progress


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


def test_piped_output_is_plain_lines_at_ten_percent_steps():
    out = io.StringIO()
    p = Progress(stream=out)  # a StringIO is not a terminal: plain lines
    for i in range(1, 101):
        p("regression: member 1/1", i, 100)
    text = out.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    # the first report, then one line per 10 % step
    assert [ln.split()[3] for ln in lines] == [f"{i}/100" for i in (1, *range(10, 101, 10))]
    assert lines[-1].startswith("regression: member 1/1: 100/100 (100%)")
    assert "eta" in lines[1] and "eta" not in lines[-1]


def test_labels_are_independent_and_restart():
    out = io.StringIO()
    p = Progress(stream=out)
    p("a", 1, 2)
    p("b", 1, 1)
    p("a", 2, 2)
    p("a", 1, 3)  # a finished label that starts again reports from scratch
    assert [ln.split(":")[0] for ln in out.getvalue().splitlines()] == ["a", "b", "a", "a"]


def test_disabled_prints_nothing():
    out = FakeTTY()
    p = Progress(False, stream=out)
    for i in range(1, 11):
        p("x", i, 10)
    assert out.getvalue() == ""
    assert as_progress(False) is None and isinstance(as_progress(True), Progress)
    with pytest.raises(TypeError):
        as_progress("yes")


def test_terminal_gets_a_bar_then_one_summary_line():
    out = FakeTTY()
    with Progress(stream=out) as p:
        for i in range(1, 6):
            p("noise: AIRL", i, 5)
    text = out.getvalue()
    assert "\r" in text  # tqdm redraws in place on a terminal
    last = text.replace("\r", "\n").rstrip().splitlines()[-1]
    assert last.startswith("noise: AIRL: 5/5 (100%)")  # the bar is gone, the summary stays


def test_sb3_callback_reports_once_per_percent_and_closes_on_overshoot():
    calls = []
    cb = SB3ProgressCallback(lambda *a: calls.append(a), total_timesteps=1000, label="train")
    cb.num_timesteps = 0
    cb._on_training_start()
    for t in range(0, 1200, 5):  # SB3 may run past the budget to finish a rollout
        cb.num_timesteps = t
        cb._on_step()
    cb._on_training_end()
    # every 1 % of the budget, the end reported once and clamped to the budget
    assert calls == [("train", d, 1000) for d in range(10, 1001, 10)]


def test_sb3_callback_stopped_early_closes_at_the_steps_done():
    calls = []
    cb = SB3ProgressCallback(lambda *a: calls.append(a), total_timesteps=1000, label="train")
    cb._on_training_start()
    cb.num_timesteps = 300
    cb._on_step()
    cb._on_training_end()
    assert calls[-1] == ("train", 300, 300)
