"""SSRR's noise injection: ε-greedy rollouts of one AIRL policy."""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence

import numpy as np
from imitation.data.types import Trajectory

from s3rr_gym.airl import AIRLRun
from s3rr_gym.degraders.base import DegradationContext, Degrader, LevelResult, LevelSpec
from s3rr_gym.errors import ConfigError

#: [SSRR] levels 0, 0.05, ..., 0.95 (the S3RR paper says 21 levels in [0, 1]).
DEFAULT_NOISE_LEVELS = tuple(round(0.05 * i, 2) for i in range(20))


class NoiseDegrader(Degrader):
    """One AIRL run on all demos; level η takes a uniform random action with
    probability η and otherwise samples the AIRL policy stochastically.

    Args:
        levels: the ε values, each in [0, 1] (default: 0, 0.05, ..., 0.95).

    Example:
        >>> NoiseDegrader(levels=(0.0, 0.5, 1.0)).levels([])[1].eta
        0.5
    """

    name = "noise"
    description = "SSRR noise injection: epsilon-greedy rollouts of one AIRL policy"

    def __init__(self, *, levels: Sequence[float] = DEFAULT_NOISE_LEVELS):
        levels = tuple(float(e) for e in levels)
        if len(levels) < 2 or len(set(levels)) != len(levels):
            raise ConfigError(f"noise levels must be at least 2 distinct values, got {levels!r}")
        if any(not 0.0 <= e <= 1.0 for e in levels):
            raise ConfigError(f"noise levels must lie in [0, 1], got {levels!r}")
        self._levels = tuple(sorted(levels))

    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        return [LevelSpec(eta=e, params={"epsilon": e, "index": i}) for i, e in enumerate(self._levels)]

    def prepare(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> AIRLRun:
        return self.train_airl(demos, ctx, "noise: AIRL", seed=ctx.level_seed(0, salt=1))

    def run_level(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, shared: Any
    ) -> LevelResult:
        seed = ctx.level_seed(int(spec.params["index"]))
        trajs = self.rollouts(shared, ctx, seed, epsilon=float(spec.params["epsilon"]))
        returns = [float(np.sum(t.rews)) for t in trajs]
        return LevelResult(spec, trajs, None, {"true_return_mean": float(np.mean(returns))})

    def config(self) -> Dict[str, Any]:
        return {"levels": list(self._levels)}
