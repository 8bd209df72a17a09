"""SSRR's noise injection: ε-greedy rollouts of one AIRL policy."""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence

import numpy as np
from imitation.data.types import Trajectory

from s3rr_gym.degraders.base import AIRL_BASE_KEY, AIRL_SALT, DegradationContext, Degrader, LevelResult, LevelSpec
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.airl import AIRLRun
from s3rr_gym.phase1.noisy_airl import SSRR_NOISY_EPSILONS, NoisyAIRL, check_epsilons

#: [SSRR] levels 0, 0.05, ..., 0.95 (the S3RR paper says 21 levels in [0, 1]).
DEFAULT_NOISE_LEVELS = tuple(round(0.05 * i, 2) for i in range(20))


class NoiseDegrader(Degrader):
    """One AIRL run on all demos; level η takes a uniform random action with
    probability η and otherwise samples the AIRL policy stochastically.

    Args:
        levels: the ε values, each in [0, 1] (default: 0, 0.05, ..., 0.95).
        noisy_airl: train the AIRL run as SSRR's Noisy-AIRL
            (:class:`s3rr_gym.phase1.noisy_airl.NoisyAIRL`): generator env i acts ε-greedy
            with ``noisy_epsilons[i]`` and the discriminator's policy term is
            importance-weighted. The run then uses ``len(noisy_epsilons)`` generator
            envs, whatever ``AIRLConfig.n_envs`` says (recorded in the AIRL stats).
        noisy_epsilons: ε of each generator env (SSRR: 0 ×5, 0.05, …, 0.25).

    Example:
        >>> NoiseDegrader(levels=(0.0, 0.5, 1.0)).levels([])[1].eta
        0.5
    """

    name = "noise"
    description = "SSRR noise injection: epsilon-greedy rollouts of one AIRL policy"

    def __init__(
        self,
        *,
        levels: Sequence[float] = DEFAULT_NOISE_LEVELS,
        noisy_airl: bool = False,
        noisy_epsilons: Sequence[float] = SSRR_NOISY_EPSILONS,
    ):
        if not isinstance(noisy_airl, bool):
            raise ConfigError(f"noisy_airl must be a bool, got {noisy_airl!r}")
        self._noisy_airl = noisy_airl
        self._noisy_epsilons = check_epsilons(noisy_epsilons)
        accepted = "a list of at least 2 distinct numbers in [0, 1], e.g. [0.0, 0.25, 0.5, 0.75, 1.0]"
        if isinstance(levels, (str, bytes, Mapping)) or not isinstance(levels, Iterable):
            raise ConfigError(f"noise levels must be {accepted}; got {levels!r}")
        levels = tuple(levels)
        if any(isinstance(e, (bool, np.bool_)) or not isinstance(e, numbers.Real) for e in levels):
            raise ConfigError(f"noise levels must be {accepted}; got {levels!r}")
        levels = tuple(float(e) for e in levels)
        if len(levels) < 2 or len(set(levels)) != len(levels):
            raise ConfigError(f"noise levels must be at least 2 distinct values, got {levels!r}")
        if any(not 0.0 <= e <= 1.0 for e in levels):
            raise ConfigError(f"noise levels must lie in [0, 1] (nan refused), got {levels!r}")
        self._levels = tuple(sorted(levels))

    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        return [LevelSpec(eta=e, params={"epsilon": e, "index": i}) for i, e in enumerate(self._levels)]

    def prepare(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> AIRLRun:
        seed = ctx.level_seed(0, salt=AIRL_SALT)
        if not self._noisy_airl:
            return self.train_airl(demos, ctx, "noise: AIRL", seed=seed)
        # Noisy-AIRL needs exactly one generator env per epsilon.
        eps = self._noisy_epsilons
        ctx = dataclasses.replace(ctx, airl=ctx.airl.replace(n_envs=len(eps)))
        run = self.train_airl(
            demos, ctx, "noise: Noisy-AIRL", seed=seed, trainer_cls=NoisyAIRL,
            trainer_kwargs={"noise_epsilons": eps, "noise_seed": seed},
        )
        stats = {**run.stats, "noisy_airl": True, "noisy_epsilons": list(eps), "n_envs": len(eps)}
        return dataclasses.replace(run, stats=stats)

    def airl_cost(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> Optional[float]:
        return 1.0  # its one AIRL run

    def shared_step_key(self) -> Optional[str]:
        # plain AIRL's run is the S3RR fine-tune procedure's base run (same seed salt)
        return None if self._noisy_airl else AIRL_BASE_KEY

    def run_level(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, shared: Any
    ) -> LevelResult:
        seed = ctx.level_seed(int(spec.params["index"]))
        trajs = self.rollouts(shared, ctx, seed, epsilon=float(spec.params["epsilon"]))
        returns = [float(np.sum(t.rews)) for t in trajs]
        return LevelResult(spec, trajs, None, {"true_return_mean": float(np.mean(returns))})

    def config(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {"levels": list(self._levels), "noisy_airl": self._noisy_airl}
        if self._noisy_airl:
            out["noisy_epsilons"] = list(self._noisy_epsilons)
        return out
