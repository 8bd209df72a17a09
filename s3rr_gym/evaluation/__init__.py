"""Evaluation of a learned reward: correlation with the true return
(:mod:`~s3rr_gym.evaluation.correlation`), plots (:mod:`~s3rr_gym.evaluation.plots`,
needs matplotlib) and a run folder's ``report.json`` (:mod:`~s3rr_gym.evaluation.report`)."""

from s3rr_gym.evaluation.correlation import (
    Correlation,
    RewardLike,
    affine_to_range,
    return_fn,
    reward_correlation,
    trajectory_returns,
    true_return,
)

__all__ = [
    "Correlation", "RewardLike", "affine_to_range", "return_fn", "reward_correlation", "trajectory_returns",
    "true_return",
]
