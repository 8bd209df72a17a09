"""Evaluation: how well a learned reward's returns track the true returns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy import stats

from s3rr_gym.errors import S3RRError


@dataclass(frozen=True)
class Correlation:
    """Pearson and Spearman correlation of learned vs true trajectory returns.

    Attributes:
        pearson, spearman: the coefficients; NaN when either side is constant
            (a correlation is undefined there).
        n: number of trajectories.
        learned, true: the returns compared.
    """

    pearson: float
    spearman: float
    n: int
    learned: np.ndarray
    true: np.ndarray


def true_return(traj: Any) -> float:
    rews = getattr(traj, "rews", None)
    if rews is None:
        raise S3RRError("a trajectory without rewards (rews) has no true return to compare")
    return float(np.sum(rews))


def reward_correlation(reward: Any, trajectories: Sequence[Any]) -> Correlation:
    """Correlation between ``reward``'s return and the true return over trajectories.

    Args:
        reward: a :class:`~s3rr_gym.LearnedReward` (anything with
            ``trajectory_return(traj)``).
        trajectories: ``TrajectoryWithRew`` objects (true rewards in ``rews``).

    Returns:
        A :class:`Correlation`. When the learned or the true returns are all equal the
        coefficients are NaN (documented policy: no error, no fake number).

    Raises:
        S3RRError: fewer than 2 trajectories, or a trajectory without rewards.

    Example:
        >>> # reward_correlation(result.reward_net, held_out).pearson
    """
    trajs = list(trajectories)
    if len(trajs) < 2:
        raise S3RRError(f"a correlation needs at least 2 trajectories, got {len(trajs)}")
    true = np.array([true_return(t) for t in trajs])
    learned = np.array([reward.trajectory_return(t) for t in trajs], dtype=np.float64)
    if np.ptp(true) == 0 or np.ptp(learned) == 0:
        return Correlation(float("nan"), float("nan"), len(trajs), learned, true)
    return Correlation(
        float(stats.pearsonr(learned, true)[0]), float(stats.spearmanr(learned, true)[0]),
        len(trajs), learned, true,
    )
