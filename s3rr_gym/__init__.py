"""s3rr_gym: learn a reward from suboptimal demonstrations (S3RR / SSRR) and train
any Stable-Baselines3 agent on it through a Gymnasium wrapper.

The top level holds what a user needs: the learner and its result, the learned reward
and its wrappers, the configs, the degrader registry and the :mod:`s3rr_gym.errors`
module (every error class of the package, one base class). Everything else lives in
its own module (``s3rr_gym.demos``, ``s3rr_gym.phase1``, ``s3rr_gym.evaluation``,
``s3rr_gym.degraders``, ...); the names that used to be exported here still import from here, but are not in
``__all__``.

Example:
    >>> from s3rr_gym import S3RRRewardLearner, LearnedRewardWrapper, errors
    >>> "noise" in available_degraders()
    True
    >>> issubclass(errors.ConfigError, errors.S3RRError)
    True
"""

# Also importable from here, though not in __all__ (earlier top-level names): the
# data, evaluation and error names below; their homes are s3rr_gym.demos.convert,
# s3rr_gym.phase1.dataset, s3rr_gym.evaluation and s3rr_gym.errors.
from s3rr_gym import errors
from s3rr_gym._util import package_version
from s3rr_gym.config import AIRLConfig, CurveConfig, PPOConfig, RegressionConfig, RolloutConfig
from s3rr_gym.degraders.registry import available as available_degraders
from s3rr_gym.degraders.registry import get as get_degrader
from s3rr_gym.demos.convert import as_trajectories  # noqa: F401
from s3rr_gym.errors import (  # noqa: F401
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
from s3rr_gym.evaluation import Correlation, reward_correlation  # noqa: F401
from s3rr_gym.learner import S3RRResult, S3RRRewardLearner
from s3rr_gym.phase1.dataset import DegradationDataset, DegradedTrajectory  # noqa: F401
from s3rr_gym.reward import LearnedReward
from s3rr_gym.wrappers import LearnedRewardVecWrapper, LearnedRewardWrapper

__version__ = package_version()

__all__ = [
    # the learner and its result
    "S3RRRewardLearner", "S3RRResult",
    # the learned reward and the wrappers that hand it to an agent
    "LearnedReward", "LearnedRewardWrapper", "LearnedRewardVecWrapper",
    # the configs
    "AIRLConfig", "PPOConfig", "RolloutConfig", "CurveConfig", "RegressionConfig",
    # the degrader registry
    "get_degrader", "available_degraders",
    # every error class: s3rr_gym.errors
    "errors",
    "__version__",
]
