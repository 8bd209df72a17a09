"""Demonstrations in: whatever the user passes, as imitation trajectories checked against the env.

Demos are converted and validated once, at the boundary (:func:`as_trajectories`,
:func:`validate_demos`); everything after works on imitation ``Trajectory`` objects.
"""

from __future__ import annotations

import os
import warnings
from typing import Any, List, Sequence, Tuple

import gymnasium as gym
import numpy as np
from imitation.data.types import Trajectory

from s3rr_gym.demos.formats import DemoLike, load_demos, trajectories_from_items
from s3rr_gym.errors import (
    ConfigError,
    DemoBoundsWarning,
    InvalidDemonstrationsError,
    SpaceMismatchError,
    UnsupportedSpaceError,
)

__all__ = ["DemoLike", "as_trajectories", "check_box_space", "check_demo_bounds", "validate_demos"]


def check_box_space(space: gym.Space, what: str) -> gym.spaces.Box:
    """Return ``space`` if it is a flat-able ``Box``; raise otherwise."""
    if isinstance(space, (gym.spaces.Dict, gym.spaces.Tuple)):
        raise UnsupportedSpaceError(
            f"{what} space {space} is a {type(space).__name__}; s3rr_gym supports Box "
            "spaces only (flatten the env with gymnasium.wrappers.FlattenObservation)"
        )
    if not isinstance(space, gym.spaces.Box):
        raise UnsupportedSpaceError(
            f"{what} space {space} is a {type(space).__name__}; s3rr_gym supports Box "
            "spaces only"
        )
    return space


def as_trajectories(demos: Any) -> List[Trajectory]:
    """Convert demos to a list of imitation ``Trajectory`` objects.

    Accepts a sequence of ``Trajectory`` / ``TrajectoryWithRew``, or of mappings with
    ``obs`` (T+1 rows), ``acts`` (T rows) and optional ``rews`` (T values); or a path
    to a demonstrations file / a Minari dataset (read by :func:`s3rr_gym.demos.formats.load_demos`).

    Raises:
        InvalidDemonstrationsError: empty input, unknown item type, bad lengths.

    Example:
        >>> import numpy as np
        >>> trajs = as_trajectories([{"obs": np.zeros((3, 2)), "acts": np.zeros((2, 1))}])
        >>> len(trajs[0])
        2
    """
    if demos is None:
        raise InvalidDemonstrationsError("demos is None; pass a non-empty sequence of trajectories")
    if isinstance(demos, (str, os.PathLike)) or type(demos).__module__.startswith("minari"):
        return load_demos(demos)  # files and Minari datasets (see demo_io)
    return trajectories_from_items(demos)


BOUNDS_CHOICES = ("warn", "error", "ignore")


def _outside(arr: np.ndarray, space: gym.spaces.Box) -> Tuple[int, float]:
    """(values outside the space's bounds, largest distance outside)."""
    low = np.broadcast_to(np.asarray(space.low, dtype=np.float64), arr.shape[1:])
    high = np.broadcast_to(np.asarray(space.high, dtype=np.float64), arr.shape[1:])
    a = arr.astype(np.float64, copy=False)
    excess = np.maximum(low - a, 0.0) + np.maximum(a - high, 0.0)
    return int(np.count_nonzero(excess)), float(excess.max(initial=0.0))


def check_demo_bounds(
    demos: Sequence[Trajectory],
    observation_space: gym.spaces.Box,
    action_space: gym.spaces.Box,
    *,
    bounds: str = "warn",
    env_id: str = "the env",
) -> None:
    """Compare the demos' observations and actions with the env's ``Box`` bounds.

    Demos outside the bounds are **warned about**, not refused, by default: bounds of
    real envs are loose promises (MuJoCo observation spaces are unbounded; demos from
    Gaussian policies or other pipelines often keep unclipped actions slightly outside
    [-1, 1], which the env clips), so refusing them would reject good data. Values far
    outside usually mean another env or other units, so the warning gives, per array,
    the fraction of values outside and the largest distance outside. Pass
    ``bounds="error"`` to refuse such demos, ``"ignore"`` to skip the check.

    Raises:
        InvalidDemonstrationsError: with ``bounds="error"``, any value outside.
        ConfigError: ``bounds`` is not one of ``"warn"``, ``"error"``, ``"ignore"``.

    Example:
        >>> import numpy as np, gymnasium as gym
        >>> box = gym.spaces.Box(-1, 1, (2,))
        >>> check_demo_bounds(as_trajectories([{"obs": np.zeros((3, 2)), "acts": np.zeros((2, 2))}]), box, box)
    """
    if bounds not in BOUNDS_CHOICES:
        raise ConfigError(
            f"the demo bounds option (bounds= / fit's demo_bounds=) must be one of "
            f"{', '.join(map(repr, BOUNDS_CHOICES))}, got {bounds!r}"
        )
    if bounds == "ignore" or not demos:
        return
    problems = []
    for name, space, key in (("observations", observation_space, "obs"), ("actions", action_space, "acts")):
        if not np.any(np.isfinite(space.low)) and not np.any(np.isfinite(space.high)):
            continue  # unbounded (e.g. MuJoCo observations): nothing to compare
        arr = np.concatenate([np.asarray(getattr(t, key)) for t in demos])
        n_out, worst = _outside(arr, space)
        if n_out:
            problems.append(
                f"{n_out / arr.size:.1%} of the demo {name} ({n_out:,} of {arr.size:,} values) "
                f"lie outside {env_id}'s {name[:-1]} bounds [{np.min(space.low):g}, "
                f"{np.max(space.high):g}], by up to {worst:.3g}"
            )
    if not problems:
        return
    msg = "; ".join(problems) + (
        ". Check that the demos were recorded on this env (and its env_kwargs) in the same units"
    )
    if bounds == "error":
        raise InvalidDemonstrationsError(msg)
    warnings.warn(msg + " (bounds='ignore' silences this check)", DemoBoundsWarning, stacklevel=3)


def validate_demos(
    demos: Sequence[Trajectory],
    observation_space: gym.Space,
    action_space: gym.Space,
    *,
    bounds: str = "warn",
    env_id: str = "the env",
) -> None:
    """Check that demos match the env's spaces and hold only finite numbers, and
    compare them with the env's bounds (:func:`check_demo_bounds`; a warning by default).

    Raises:
        UnsupportedSpaceError: the env has a non-Box space.
        SpaceMismatchError: an observation or action has the wrong shape.
        InvalidDemonstrationsError: NaN or inf in the demos (or, with
            ``bounds="error"``, values outside the env's bounds).
    """
    obs_space = check_box_space(observation_space, "observation")
    act_space = check_box_space(action_space, "action")
    if bounds not in BOUNDS_CHOICES:
        raise ConfigError(
            f"the demo bounds option (bounds= / fit's demo_bounds=) must be one of "
            f"{', '.join(map(repr, BOUNDS_CHOICES))}, got {bounds!r}"
        )
    for i, traj in enumerate(demos):
        obs, acts = np.asarray(traj.obs), np.asarray(traj.acts)
        if obs.shape[1:] != obs_space.shape:
            raise SpaceMismatchError(
                f"demo {i}: observations have shape {obs.shape[1:]} but the env's "
                f"observation space has shape {obs_space.shape}"
            )
        if acts.shape[1:] != act_space.shape:
            raise SpaceMismatchError(
                f"demo {i}: actions have shape {acts.shape[1:]} but the env's action "
                f"space has shape {act_space.shape}"
            )
        for name, arr in (("obs", obs), ("acts", acts)):
            if not np.all(np.isfinite(arr)):
                bad = int(np.sum(~np.isfinite(arr)))
                raise InvalidDemonstrationsError(
                    f"demo {i}: {name} holds {bad} NaN/inf value(s)"
                )
        rews = getattr(traj, "rews", None)
        if rews is not None and not np.all(np.isfinite(rews)):
            raise InvalidDemonstrationsError(f"demo {i}: rews holds NaN/inf value(s)")
    check_demo_bounds(demos, obs_space, act_space, bounds=bounds, env_id=env_id)
