"""Phase 1: degraders, and the registry that finds them by name."""

from s3rr_gym.degraders.base import (
    DegradationContext,
    DegradationOutput,
    Degrader,
    LevelResult,
    LevelSpec,
)
from s3rr_gym.degraders.registry import DegraderRegistry, available, describe, get, resolve

__all__ = [
    "DegradationContext", "DegradationOutput", "Degrader", "DegraderRegistry",
    "LevelResult", "LevelSpec", "available", "describe", "get", "resolve",
]
