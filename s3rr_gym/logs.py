"""Logging: Python ``logging`` for messages, SB3's logger for TensorBoard scalars.

* Messages go to the ``"s3rr_gym"`` logger (``logging.getLogger("s3rr_gym")``); the
  package adds no handler, so applications decide what is shown. The console script
  calls :func:`configure_logging`.
* Scalars (AIRL discriminator / generator stats, regression losses, per-level returns)
  go to TensorBoard only when asked: ``S3RRRewardLearner(tensorboard_log="runs/x/tb")``
  or ``s3rr-gym fit ... --tensorboard``. A fit opens a :class:`MetricsLog` for its
  duration; the phases find it with :func:`current_metrics`, so degraders (plugins
  included) need no extra argument. It is held in a :mod:`contextvars` variable:
  levels run in other processes do not see it and log nothing to TensorBoard.

TensorBoard itself (``pip install tensorboard``, the ``tensorboard`` extra) writes
the event files; ``tensorboard --logdir runs/x/tb`` shows them.
"""

from __future__ import annotations

import contextvars
import logging
import threading
from pathlib import Path
from typing import IO, Any, Mapping, Optional, Union

from s3rr_gym.errors import MissingDependencyError

LOGGER_NAME = "s3rr_gym"

_CURRENT: "contextvars.ContextVar[Optional[MetricsLog]]" = contextvars.ContextVar(
    "s3rr_gym_metrics", default=None
)


def get_logger(name: Optional[str] = None) -> logging.Logger:
    """The package logger, or its child ``s3rr_gym.<name>``."""
    return logging.getLogger(LOGGER_NAME if not name else f"{LOGGER_NAME}.{name}")


def configure_logging(
    level: Union[int, str] = logging.INFO, stream: Optional[IO[str]] = None
) -> logging.Handler:
    """Send the package's messages to ``stream`` (stderr) as ``s3rr-gym: message``.

    Replaces a handler added by an earlier call, so calling it twice does not
    duplicate lines. Returns the handler.
    """
    logger = get_logger()
    for h in list(logger.handlers):
        if getattr(h, "_s3rr_gym", False):
            logger.removeHandler(h)
    handler = logging.StreamHandler(stream)
    handler._s3rr_gym = True  # type: ignore[attr-defined]
    handler.setFormatter(logging.Formatter("s3rr-gym: %(message)s"))
    logger.addHandler(handler)
    logger.setLevel(level)
    return handler


def tensorboard_available() -> bool:
    """Whether the ``tensorboard`` package (needed to write event files) is installed."""
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError:
        return False
    return True


class MetricsLog:
    """TensorBoard scalars of one fit, written through SB3's logger.

    Args:
        folder: the TensorBoard log folder (created). AIRL runs get sub-folders
            ``airl_00``, ``airl_01``, ... (imitation's own logger writes there), the
            rest goes to ``folder/s3rr``.

    Raises:
        MissingDependencyError: the ``tensorboard`` package is not installed.

    Example:
        >>> if tensorboard_available():  # the optional dependency
        ...     with MetricsLog("runs/x/tb") as m:
        ...         m.scalar("regression/loss", 0.5, step=10)
    """

    def __init__(self, folder: Union[str, Path]):
        if not tensorboard_available():
            raise MissingDependencyError(
                "TensorBoard logging needs the tensorboard package: "
                "pip install tensorboard (or s3rr-gym[tensorboard])"
            )
        from stable_baselines3.common.logger import configure

        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._logger = configure(str(self.folder / "s3rr"), ["tensorboard"])
        self._lock = threading.Lock()
        self._runs = 0
        self._token: Optional[contextvars.Token] = None

    def scalar(self, key: str, value: float, step: int) -> None:
        """Write one scalar at ``step``."""
        self.scalars({key: value}, step)

    def scalars(self, values: Mapping[str, float], step: int) -> None:
        """Write several scalars at the same ``step``."""
        with self._lock:
            for k, v in values.items():
                self._logger.record(k, float(v))
            self._logger.dump(int(step))

    def new_run_folder(self, prefix: str = "airl") -> Path:
        """A fresh sub-folder for one AIRL run's own logger."""
        with self._lock:
            path = self.folder / f"{prefix}_{self._runs:02d}"
            self._runs += 1
        path.mkdir(parents=True, exist_ok=True)
        return path

    def log_dataset(self, dataset: Any) -> None:
        """Per-level mean returns of a :class:`~s3rr_gym.DegradationDataset`, one
        TensorBoard step per level in ascending η (``levels/eta`` holds the η)."""
        levels, ref = dataset.level_means("reference")
        _, true = dataset.level_means("true")
        for i, (eta, r, t) in enumerate(zip(levels, ref, true)):
            self.scalars(
                {"levels/eta": eta, "levels/reference_return_mean": r, "levels/true_return_mean": t}, i
            )

    # -- activation -------------------------------------------------------------------
    def activate(self) -> "MetricsLog":
        """Make this the log that :func:`current_metrics` returns (until :meth:`close`)."""
        self._token = _CURRENT.set(self)
        get_logger().info("TensorBoard logs: %s (view with: tensorboard --logdir %s)",
                          self.folder, self.folder)
        return self

    def close(self) -> None:
        """Flush and close the writers; deactivate."""
        if self._token is not None:
            try:
                _CURRENT.reset(self._token)
            except ValueError:  # closed from another context
                _CURRENT.set(None)
            self._token = None
        self._logger.close()

    def __enter__(self) -> "MetricsLog":
        return self.activate()

    def __exit__(self, *exc: object) -> None:
        self.close()


def current_metrics() -> Optional[MetricsLog]:
    """The :class:`MetricsLog` of the fit running in this context, if any."""
    return _CURRENT.get()


def open_metrics(folder: Optional[Union[str, Path]]) -> Optional[MetricsLog]:
    """An active :class:`MetricsLog` on ``folder``, or ``None`` when ``folder`` is None."""
    if folder is None:
        return None
    return MetricsLog(folder).activate()
