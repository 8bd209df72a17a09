"""Phase 1: degraders, and the registry that finds them by name."""

from s3rr_gym.degraders.base import (
    ActionTransform,
    DegradationContext,
    DegradationOutput,
    Degrader,
    LevelResult,
    LevelSpec,
)
from s3rr_gym.degraders.registry import (
    BUILTINS,
    COMPOSITE,
    DegraderRegistry,
    available,
    describe,
    get,
    load_reference,
    resolve,
)

__all__ = [
    "ActionTransform", "AutoDegrader", "CompositeDegrader", "DegradationContext", "DegradationOutput", "Degrader",
    "DegraderRegistry", "DemoReductionDegrader", "LevelResult", "LevelSpec", "ModelCapacityDegrader",
    "NoiseDegrader", "WeightSparsityDegrader", "available", "describe", "get", "resolve",
]

# The built-in degrader classes load on first access, through the registry's own
# references, so importing the package imports none of them.
_LAZY = {ref.rsplit(":", 1)[1]: ref for ref in (*BUILTINS.values(), COMPOSITE)}


def __getattr__(name: str):
    if name in _LAZY:
        return load_reference(_LAZY[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
