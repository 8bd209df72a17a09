"""The learned reward: the regressed ensemble (:mod:`~s3rr_gym.reward.ensemble`:
``LearnedReward``, predict, safe save / load) and its fast numpy copy for per-step use
(:mod:`~s3rr_gym.reward.predictor`)."""

from s3rr_gym.reward.ensemble import LearnedReward
from s3rr_gym.reward.predictor import NumpyRewardPredictor

__all__ = ["LearnedReward", "NumpyRewardPredictor"]
