"""Demonstrations: making them, loading and saving them, converting and checking them.

* :mod:`~s3rr_gym.demos.formats`: demos in memory (imitation trajectories, mappings
  with ``obs`` / ``acts``), ``.npz`` files, imitation's saved folders and Minari
  datasets in; s3rr-gym ``.npz`` out (:func:`load_demos`, :func:`save_npz`); nothing is
  unpickled;
* :mod:`~s3rr_gym.demos.convert`: :func:`as_trajectories` (any of those to imitation
  ``Trajectory`` objects) and :func:`validate_demos` (shapes, finiteness and bounds
  against the env), what ``fit`` runs once, at the boundary;
* :mod:`~s3rr_gym.demos.make`: :func:`make_demos`, suboptimal demos from SB3 PPO
  stopped near a target return (or from a checkpoint you have), and
  :func:`save_demos`. It trains agents (:mod:`s3rr_gym.agents`), so it loads on first
  use: ``import s3rr_gym.demos`` stays light for the phases that only read demos.

Example:
    >>> from s3rr_gym.demos import as_trajectories
    >>> import numpy as np
    >>> trajs = as_trajectories([{"obs": np.zeros((3, 2)), "acts": np.zeros((2, 1))}])
    >>> len(trajs[0])
    2
"""

import importlib
from typing import Any

from s3rr_gym.demos.convert import DemoLike, as_trajectories, check_demo_bounds, validate_demos
from s3rr_gym.demos.formats import load_demos, load_npz, recorded_env_id, save_npz

#: Names of :mod:`s3rr_gym.demos.make`, loaded on first access.
_MAKE = ("DemoSet", "check_demos_target", "demos_path", "make_demos", "save_demos")

__all__ = [
    "DemoLike", "DemoSet", "as_trajectories", "check_demo_bounds", "check_demos_target", "demos_path",
    "load_demos", "load_npz", "make_demos", "recorded_env_id", "save_demos", "save_npz", "validate_demos",
]


def __getattr__(name: str) -> Any:
    if name in _MAKE:
        return getattr(importlib.import_module("s3rr_gym.demos.make"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
