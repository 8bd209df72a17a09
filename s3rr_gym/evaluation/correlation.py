"""Evaluation: how well a learned reward's returns track the true returns.

The measure is the correlation, over a set of trajectories, between each trajectory's
return under the learned reward and its ground-truth return (the env's reward, kept in
``rews``). Which set matters: SSRR pooled its own training trajectories (the demos
and the degradation data) into it, which flatters the number; a held-out set of a wide
range of quality (checkpoints of an RL run on the true reward, a random policy, a
policy that runs backwards) says whether the reward extrapolates. Always state which
set a number is on.

Policy for degenerate inputs:

* fewer than 2 trajectories, a trajectory without true rewards, or a non-finite
  return: :class:`~s3rr_gym.errors.EvaluationError` (a ``ValueError``);
* all learned returns equal, or all true returns equal: the coefficients are NaN (a
  correlation is undefined there; no error, and no made-up number). ``n`` and the
  returns are still reported.

Plots of these returns are in :mod:`s3rr_gym.evaluation.plots` (needs matplotlib).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, Sequence, Union

import numpy as np
from scipy import stats

from s3rr_gym.errors import EvaluationError, UnsupportedRewardError

RewardLike = Union[Any, Callable[[Any], float]]
"""Anything with ``trajectory_return(traj) -> float`` (a :class:`~s3rr_gym.LearnedReward`,
AIRL's reference reward g), or a plain callable ``f(traj) -> float``."""


@dataclass(frozen=True)
class Correlation:
    """Pearson and Spearman correlation of learned vs true trajectory returns.

    Attributes:
        pearson: Pearson r; NaN when either side is constant.
        spearman: Spearman rank correlation; NaN when either side is constant.
        n: number of trajectories.
        learned: the learned returns, in input order.
        true: the true returns, in input order.

    Example:
        >>> c = Correlation(1.0, 1.0, 2, np.array([0.0, 1.0]), np.array([3.0, 5.0]))
        >>> c.to_dict()["n"]
        2
    """

    pearson: float
    spearman: float
    n: int
    learned: np.ndarray
    true: np.ndarray

    def to_dict(self, *, returns: bool = False) -> Dict[str, Any]:
        """A JSON-ready dict (NaN stays ``float('nan')``); ``returns`` adds both arrays."""
        out: Dict[str, Any] = {"pearson": self.pearson, "spearman": self.spearman, "n": self.n}
        if returns:
            out["learned"] = [float(v) for v in self.learned]
            out["true"] = [float(v) for v in self.true]
        return out


def _unwrap(item: Any) -> Any:
    """A :class:`~s3rr_gym.DegradedTrajectory` stands for its trajectory."""
    inner = getattr(item, "trajectory", None)
    return inner if inner is not None and hasattr(inner, "obs") else item


def true_return(traj: Any) -> float:
    """The ground-truth return ``sum(traj.rews)`` of a trajectory.

    Raises:
        EvaluationError: the trajectory has no ``rews`` (a plain ``Trajectory``).
    """
    rews = getattr(_unwrap(traj), "rews", None)
    if rews is None:
        raise EvaluationError(
            f"a {type(traj).__name__} without rewards (rews) has no true return to compare; "
            "pass imitation TrajectoryWithRew objects"
        )
    return float(np.sum(rews))


def return_fn(reward: RewardLike) -> Callable[[Any], float]:
    """The trajectory → return function of ``reward``.

    Raises:
        UnsupportedRewardError: ``reward`` has no ``trajectory_return`` and is not callable.
    """
    method = getattr(reward, "trajectory_return", None)
    if callable(method):
        return method
    if callable(reward):
        return reward
    raise UnsupportedRewardError(
        f"reward must have a trajectory_return(traj) method (a LearnedReward, AIRL's "
        f"reference reward) or be a callable traj -> float, got {type(reward).__name__}"
    )


def trajectory_returns(reward: RewardLike, trajectories: Sequence[Any]) -> np.ndarray:
    """``reward``'s return of each trajectory, float64, in order.

    Raises:
        UnsupportedRewardError: see :func:`return_fn`.
        EvaluationError: a return is not a finite number.
    """
    fn = return_fn(reward)
    out = np.empty(len(trajectories), dtype=np.float64)
    for i, t in enumerate(trajectories):
        value = np.asarray(fn(_unwrap(t)), dtype=np.float64)
        if value.size != 1 or not np.isfinite(value).all():
            raise EvaluationError(f"the reward's return of trajectory {i} is {value!r}, not a finite number")
        out[i] = float(value.reshape(()))
    return out


def reward_correlation(reward: RewardLike, trajectories: Sequence[Any]) -> Correlation:
    """Correlation between ``reward``'s return and the true return over trajectories.

    Args:
        reward: a :class:`~s3rr_gym.LearnedReward`, AIRL's reference reward (anything
            with ``trajectory_return(traj)``), or a callable ``f(traj) -> float``.
        trajectories: ``TrajectoryWithRew`` objects (true rewards in ``rews``) or
            :class:`~s3rr_gym.DegradedTrajectory` items.

    Returns:
        A :class:`Correlation`. When the learned or the true returns are all equal the
        coefficients are NaN (documented policy: no error, no fake number).

    Raises:
        EvaluationError: fewer than 2 trajectories, a trajectory without rewards, or
            a non-finite return.
        UnsupportedRewardError: ``reward`` is not usable (see :func:`return_fn`).

    Example:
        >>> import numpy as np
        >>> from imitation.data.types import TrajectoryWithRew
        >>> trajs = [TrajectoryWithRew(obs=np.zeros((3, 1)), acts=np.zeros((2, 1)), infos=None,
        ...                            terminal=True, rews=np.full(2, float(k))) for k in range(4)]
        >>> c = reward_correlation(lambda t: -float(np.sum(t.rews)), trajs)
        >>> round(c.pearson, 6), c.n
        (-1.0, 4)
    """
    trajs = list(trajectories)
    if len(trajs) < 2:
        raise EvaluationError(f"a correlation needs at least 2 trajectories, got {len(trajs)}")
    true = np.array([true_return(t) for t in trajs], dtype=np.float64)
    if not np.isfinite(true).all():
        bad = int(np.flatnonzero(~np.isfinite(true))[0])
        raise EvaluationError(f"the true return of trajectory {bad} is {true[bad]!r}, not a finite number")
    learned = trajectory_returns(reward, trajs)
    if np.ptp(true) == 0 or np.ptp(learned) == 0:
        return Correlation(float("nan"), float("nan"), len(trajs), learned, true)
    return Correlation(
        float(stats.pearsonr(learned, true)[0]), float(stats.spearmanr(learned, true)[0]),
        len(trajs), learned, true,
    )


def affine_to_range(values: Any, target: Any) -> np.ndarray:
    """Map ``values`` affinely so their [min, max] becomes ``target``'s [min, max].

    This is how Figure 2 of the S3RR paper puts learned returns on the true returns'
    scale (a learned reward is only defined up to a positive affine map, which
    leaves Pearson r unchanged). Constant ``values`` map to the middle of the range.

    Raises:
        EvaluationError: empty or non-finite input.

    Example:
        >>> affine_to_range([0.0, 1.0, 2.0], [10.0, 30.0]).tolist()
        [10.0, 20.0, 30.0]
    """
    v = np.asarray(values, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if v.size == 0 or t.size == 0:
        raise EvaluationError("affine_to_range needs non-empty values and target")
    if not (np.isfinite(v).all() and np.isfinite(t).all()):
        raise EvaluationError("affine_to_range needs finite values and target")
    lo, hi = float(t.min()), float(t.max())
    span = float(np.ptp(v))
    if span == 0.0:
        return np.full(v.shape, 0.5 * (lo + hi))
    return lo + (v - float(v.min())) / span * (hi - lo)
