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
    "CompositeDegrader", "DegradationContext", "DegradationOutput", "Degrader", "DegraderRegistry",
    "DemoReductionDegrader", "LevelResult", "LevelSpec", "ModelCapacityDegrader", "NoiseDegrader",
    "WeightSparsityDegrader", "available", "describe", "get", "resolve",
]

# The built-in degrader classes load on first access (the registry loads them by
# entry point anyway), so importing the package imports none of them.
_LAZY = {
    "CompositeDegrader": "s3rr_gym.degraders.composite",
    "DemoReductionDegrader": "s3rr_gym.degraders.demo_reduction",
    "ModelCapacityDegrader": "s3rr_gym.degraders.model_capacity",
    "NoiseDegrader": "s3rr_gym.degraders.noise",
    "WeightSparsityDegrader": "s3rr_gym.degraders.weight_sparsity",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
