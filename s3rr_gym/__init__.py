"""s3rr_gym: learn a reward from suboptimal demonstrations (S3RR / SSRR) and train
any Stable-Baselines3 agent on it through a Gymnasium wrapper.

Example:
    >>> from s3rr_gym import S3RRRewardLearner, LearnedRewardWrapper, LearnedReward
"""

from s3rr_gym._util import package_version
from s3rr_gym.config import AIRLConfig, CurveConfig, PPOConfig, RegressionConfig, RolloutConfig
from s3rr_gym.data import DegradationDataset, DegradedTrajectory, as_trajectories
from s3rr_gym.errors import (
    ArtifactError,
    CheckpointMismatchError,
    ConfigError,
    EvaluationError,
    InvalidDemonstrationsError,
    MissingDependencyError,
    OutputExistsError,
    ParallelExecutionError,
    S3RRError,
    SerializationError,
    SpaceMismatchError,
    UnknownDegraderError,
    UnknownEnvironmentError,
    UnsupportedRewardError,
    UnsupportedSpaceError,
)
from s3rr_gym.evaluation import Correlation, reward_correlation
from s3rr_gym.learner import S3RRResult, S3RRRewardLearner
from s3rr_gym.reward import LearnedReward
from s3rr_gym.wrappers import LearnedRewardVecWrapper, LearnedRewardWrapper

__version__ = package_version()

__all__ = [
    "AIRLConfig", "ArtifactError", "ConfigError", "Correlation", "CurveConfig",
    "DegradationDataset", "DegradedTrajectory", "InvalidDemonstrationsError",
    "LearnedReward", "LearnedRewardVecWrapper", "LearnedRewardWrapper", "PPOConfig",
    "RegressionConfig", "RolloutConfig", "S3RRError", "S3RRResult", "S3RRRewardLearner",
    "SpaceMismatchError", "UnknownDegraderError", "UnknownEnvironmentError",
    "UnsupportedSpaceError", "as_trajectories", "reward_correlation", "__version__",
    "CheckpointMismatchError", "EvaluationError", "UnsupportedRewardError", "MissingDependencyError",
    "OutputExistsError", "ParallelExecutionError", "SerializationError",
]
