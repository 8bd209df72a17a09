"""Progress reporting for the long phases (AIRL rounds, levels, rollouts, regression, RL).

Every phase reports through one callable, ``progress(label, done, total)``. The
:class:`Progress` reporter turns those calls into

* live ``tqdm`` bars on a terminal (one per label; a finished bar is replaced by one
  summary line, so a long fit leaves a short, readable log on screen);
* plain lines when stderr is piped to a file: one at each 10 % step and one at the
  end of each label, never a carriage return, so ``2> fit.log`` stays greppable;
* nothing at all with ``enabled=False`` (``progress=False`` / ``--quiet``).

:class:`SB3ProgressCallback` feeds an SB3 ``learn`` call into the same reporter.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any, Dict, Optional

from stable_baselines3.common.callbacks import BaseCallback

from s3rr_gym._util import ProgressFn

__all__ = ["Progress", "ProgressFn", "SB3ProgressCallback", "as_progress"]


def _fmt_seconds(s: float) -> str:
    s = max(0.0, float(s))
    if s < 60:
        return f"{s:.1f}s"
    m, sec = divmod(int(round(s)), 60)
    if m < 60:
        return f"{m}m{sec:02d}s"
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m"


class Progress:
    """A ``progress(label, done, total)`` reporter on stderr.

    Args:
        enabled: ``False`` prints nothing.
        stream: where to write (default ``sys.stderr``, looked up at each call so
            pytest's capture and redirections are honoured).
        live: force live bars (``True``) or plain lines (``False``); ``None`` picks
            live bars only when the stream is a terminal.
        step_percent: plain-line mode prints when a label crosses a multiple of this.

    Example:
        >>> import io
        >>> out = io.StringIO()
        >>> p = Progress(stream=out, live=False)
        >>> for i in range(1, 5):
        ...     p("regression", i, 4)
        >>> "\\r" in out.getvalue(), out.getvalue().splitlines()[-1].startswith("regression: 4/4 (100%)")
        (False, True)
    """

    def __init__(
        self,
        enabled: bool = True,
        *,
        stream: Optional[IO[str]] = None,
        live: Optional[bool] = None,
        step_percent: int = 10,
    ):
        self.enabled = bool(enabled)
        self._stream = stream
        self._live = live
        self.step_percent = max(1, int(step_percent))
        self._bars: Dict[str, Any] = {}
        self._started: Dict[str, float] = {}
        self._step: Dict[str, int] = {}
        self._done: Dict[str, int] = {}
        self._first: Dict[str, int] = {}
        self._origin: Dict[str, float] = {}
        self._last_event = time.perf_counter()

    # -- plumbing -------------------------------------------------------------------
    @property
    def stream(self) -> IO[str]:
        return self._stream if self._stream is not None else sys.stderr

    @property
    def live(self) -> bool:
        if self._live is not None:
            return self._live
        isatty = getattr(self.stream, "isatty", None)
        try:
            return bool(isatty and isatty())
        except ValueError:  # a closed stream
            return False

    def __call__(self, label: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        total = max(int(total), 1)
        done = min(max(int(done), 0), total)
        now = time.perf_counter()
        if label not in self._started or done < self._done.get(label, 0):
            self._close_bar(label, summary=False)  # a label that starts over
            self._started[label] = now
            self._first[label] = done
            self._origin[label] = self._last_event
            self._step.pop(label, None)
        self._done[label] = done
        self._last_event = now
        if self.live:
            self._live_update(label, done, total)
        else:
            self._line_update(label, done, total, now)
        if done >= total:
            self._forget(label)

    # -- plain lines (piped) --------------------------------------------------------------
    def _line_update(self, label: str, done: int, total: int, now: float) -> None:
        pct = 100 * done // total
        step = pct // self.step_percent
        if step == self._step.get(label, -1) and done < total:
            return
        self._step[label] = step
        text = f"{label}: {done}/{total} ({pct}%)"
        per_unit = self._seconds_per_unit(label, done, now)
        if per_unit is not None:
            text += f" {_fmt_seconds(per_unit * done)}"
            if done < total:
                text += f", eta {_fmt_seconds(per_unit * (total - done))}"
        self.stream.write(text + "\n")
        self.stream.flush()

    # -- live bars (terminal) -----------------------------------------------------------
    def _live_update(self, label: str, done: int, total: int) -> None:
        from tqdm.auto import tqdm

        bar = self._bars.get(label)
        if bar is None or bar.total != total:
            self._close_bar(label, summary=False)
            bar = tqdm(total=total, desc=label, file=self.stream, leave=False, dynamic_ncols=True)
            self._bars[label] = bar
        bar.update(done - bar.n)
        if done >= total:
            self._close_bar(label, summary=True)

    def _close_bar(self, label: str, *, summary: bool) -> None:
        bar = self._bars.pop(label, None)
        if bar is None:
            return
        n, total = int(bar.n), int(bar.total or 0)
        bar.close()
        if summary:
            from tqdm.auto import tqdm

            per_unit = self._seconds_per_unit(label, n, time.perf_counter())
            took = f" {_fmt_seconds(per_unit * n)}" if per_unit is not None else ""
            tqdm.write(f"{label}: {n}/{total} (100%){took}", file=self.stream)

    def _seconds_per_unit(self, label: str, done: int, now: float) -> Optional[float]:
        # Callers report after each unit, never at 0, so the first report's units took
        # an unknown time: extrapolate from the rate since then. A label reported once
        # (e.g. 1/1) is timed from this reporter's previous report.
        first, start = self._first.get(label, 0), self._started.get(label, now)
        if done > first and now > start:
            return (now - start) / (done - first)
        if done > 0 and done == first and label in self._origin:
            return (start - self._origin[label]) / done
        return None

    def _forget(self, label: str) -> None:
        for d in (self._started, self._step, self._done, self._first, self._origin):
            d.pop(label, None)

    def close(self) -> None:
        """Close any bar still open (an interrupted phase)."""
        for label in list(self._bars):
            self._close_bar(label, summary=False)

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def as_progress(progress: object) -> Optional[ProgressFn]:
    """``True``/``False``/a callable → a reporter (or ``None`` for silence)."""
    if progress is None or progress is False:
        return None
    if progress is True:
        return Progress(True)
    if callable(progress):
        return progress  # type: ignore[return-value]
    raise TypeError(
        f"progress must be a bool or a callable(label, done, total), got {type(progress).__name__}"
    )


class SB3ProgressCallback(BaseCallback):
    """Reports an SB3 ``learn`` call's timesteps to a :class:`Progress` reporter.

    SB3's own ``progress_bar=True`` draws a rich/tqdm bar that fills a log file with
    redraws when piped; this callback goes through :class:`Progress` instead.

    Args:
        progress: a ``progress(label, done, total)`` callable.
        total_timesteps: the ``learn`` budget.
        label: the line's label.
        every: report at most once per this many env steps (default: 1 % of the budget).

    Example:
        >>> from stable_baselines3 import PPO
        >>> lines = []
        >>> model = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64, n_epochs=1, seed=0)
        >>> _ = model.learn(64, callback=SB3ProgressCallback(lambda *a: lines.append(a), 64, "train: ppo"))
        >>> lines[-1]
        ('train: ppo', 64, 64)
    """

    def __init__(self, progress: ProgressFn, total_timesteps: int, label: str = "train",
                 every: Optional[int] = None):
        super().__init__(verbose=0)
        self.progress, self.total, self.label = progress, int(total_timesteps), label
        self.every = max(1, int(every) if every else self.total // 100)
        self._start = 0
        self._last = 0
        self._closed = False

    def _on_training_start(self) -> None:
        self._start = self.num_timesteps
        self._last = 0
        self._closed = False

    def _on_step(self) -> bool:
        done = self.num_timesteps - self._start
        if not self._closed and (done - self._last >= self.every or done >= self.total):
            self._last = done
            self._closed = done >= self.total  # SB3 may overshoot the budget by a rollout
            self.progress(self.label, min(done, self.total), self.total)
        return True

    def _on_training_end(self) -> None:
        if not self._closed:
            done = self.num_timesteps - self._start
            # a run stopped early (e.g. a target reached) closes its line at the steps done
            self.progress(self.label, done, max(done, 1) if done < self.total else self.total)
            self._closed = True
