"""The package's error classes.

Every error class of the package lives here and subclasses :class:`S3RRError`, the
one base class, and a built-in one (``ValueError`` / ``TypeError`` for bad input,
``RuntimeError`` / ``ImportError`` / ``FileExistsError`` where that is what happened),
so callers can catch either. The warnings subclass :class:`S3RRWarning`.

Example:
    >>> from s3rr_gym import errors
    >>> issubclass(errors.ConfigError, (errors.S3RRError, ValueError))
    True
"""

from __future__ import annotations


class S3RRError(Exception):
    """Base class of every error raised by ``s3rr_gym``."""


class InvalidDemonstrationsError(S3RRError, ValueError):
    """Demonstrations are empty, malformed, non-finite or do not match the env."""


class SpaceMismatchError(S3RRError, ValueError):
    """Observation / action spaces do not match (reward vs env, demos vs env)."""


class UnsupportedSpaceError(S3RRError, TypeError):
    """A space the package does not support (e.g. ``Dict`` or ``Tuple``)."""


class UnknownEnvironmentError(S3RRError, ValueError):
    """``gymnasium.make`` does not know the env id."""


class UnknownDegraderError(S3RRError, ValueError):
    """No degrader is registered under the requested name."""


class ConfigError(S3RRError, ValueError):
    """A configuration value is out of range or of the wrong kind."""


class ArtifactError(S3RRError, ValueError):
    """A saved artifact is missing, corrupted, tampered with or of another version."""


class OutputExistsError(ArtifactError, FileExistsError):
    """An output file or run folder already exists and ``overwrite`` was not given
    (``--overwrite`` on the command line, ``overwrite=True`` in Python), or it exists
    and is something the package never replaces (a file, a folder that is not a run).
    Raised before any work starts. Also a ``FileExistsError`` (and, through
    :class:`ArtifactError`, a ``ValueError``)."""


class EvaluationError(S3RRError, ValueError):
    """Trajectories or returns that cannot be evaluated (too few, no true rewards, NaN)."""


class UnsupportedRewardError(S3RRError, TypeError):
    """A reward of the wrong kind: not a LearnedReward for the wrappers, neither a
    callable nor an object with ``trajectory_return`` for the evaluation."""


class CheckpointMismatchError(ArtifactError):
    """A checkpoint directory belongs to a fit with other arguments (demos, env,
    degrader settings, AIRL / rollout settings, seed or package version)."""


class SerializationError(S3RRError, TypeError):
    """A unit of work returned something that cannot be made plain (tensors, arrays,
    JSON, SB3 zips) to cross a process boundary or be checkpointed."""


class ParallelExecutionError(S3RRError, RuntimeError):
    """Levels could not be run by the chosen executor (a worker died, a misuse of
    process-based parallelism such as a missing ``if __name__ == "__main__":`` guard)."""


class MissingDependencyError(S3RRError, ImportError):
    """An optional dependency is not installed (e.g. ``pip install 's3rr-gym[ray]'``)."""


class EnvironmentMismatchError(SpaceMismatchError):
    """A reward (or trajectories) made for one env used with another, e.g. a
    HalfCheetah-v4 reward wrapped around Walker2d-v4 (same shapes, other physics)."""


class NonFiniteWeightsError(S3RRError, ValueError):
    """A reward net's weights or normalisation statistics hold NaN or inf (e.g. a
    regression that diverged); such a reward would predict NaN everywhere."""


class ResetNeeded(S3RRError, RuntimeError):
    """A learned-reward wrapper was stepped before it was reset (also importable from
    :mod:`s3rr_gym.wrappers`, where it was defined before)."""


class S3RRWarning(UserWarning):
    """Base class of the package's warnings."""


class DemoBoundsWarning(S3RRWarning):
    """Demonstrations lie (partly) outside the env's observation or action bounds."""


__all__ = [
    "ArtifactError", "CheckpointMismatchError", "ConfigError", "DemoBoundsWarning", "EnvironmentMismatchError",
    "EvaluationError", "InvalidDemonstrationsError", "MissingDependencyError", "NonFiniteWeightsError",
    "OutputExistsError", "ParallelExecutionError", "ResetNeeded", "S3RRError", "S3RRWarning", "SerializationError",
    "SpaceMismatchError", "UnknownDegraderError", "UnknownEnvironmentError", "UnsupportedRewardError",
    "UnsupportedSpaceError",
]
