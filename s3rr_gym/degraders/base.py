"""Phase 1: the degrader interface.

A degrader turns (demos, env, AIRL settings) into degraded policies, one per level
η ∈ [0, 1], and one reference reward that scores every rollout. Each level is a unit
of work described by a plain, JSON-able :class:`LevelSpec`, so levels can be run on
their own (in parallel, resumed from a checkpoint).

A new degrader is a short subclass::

    class MyDegrader(Degrader):
        name = "mine"
        description = "one line for `s3rr-gym degraders`"

        def levels(self, demos):
            return [LevelSpec(eta=1.0, params={...}), LevelSpec(eta=0.0, params={...})]

        def run_level(self, spec, demos, ctx, shared):
            run = self.train_airl(demos, ctx, spec, ...)   # or reuse `shared`
            return LevelResult(spec, self.rollouts(run.policy, ctx, spec), run, {...})
"""

from __future__ import annotations

import abc
import json
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch as th
from imitation.data.types import Trajectory, TrajectoryWithRew

from s3rr_gym.airl import AIRLRun, ReferenceReward, make_env_fn, train_airl
from s3rr_gym.config import AIRLConfig, RolloutConfig
from s3rr_gym.errors import ConfigError
from s3rr_gym.rollouts import collect_episodes, policy_action_fn

ProgressFn = Callable[[str, int, int], None]
"""``progress(label, done, total)``: reports progress of the running unit of work."""


@dataclass(frozen=True)
class LevelSpec:
    """One degradation level: η and the plain parameters that define it."""

    eta: float
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (isinstance(self.eta, (int, float)) and 0.0 <= float(self.eta) <= 1.0):
            raise ConfigError(f"eta must be in [0, 1], got {self.eta!r}")
        object.__setattr__(self, "eta", float(self.eta))
        try:
            json.dumps(dict(self.params))
        except TypeError as exc:
            raise ConfigError(f"LevelSpec params must be JSON-able, got {self.params!r}") from exc


@dataclass(frozen=True)
class LevelResult:
    """What one level produced: rollouts (true rewards), its AIRL run if any, stats."""

    spec: LevelSpec
    trajectories: Tuple[TrajectoryWithRew, ...]
    airl: Optional[AIRLRun] = None
    stats: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DegradationContext:
    """Everything a degrader needs besides the demos."""

    env_id: str
    env_kwargs: Mapping[str, Any]
    airl: AIRLConfig
    rollout: RolloutConfig
    seed: int
    progress: Optional[ProgressFn] = None

    def env_fn(self):
        return make_env_fn(self.env_id, self.env_kwargs)

    def level_seed(self, index: int, salt: int = 0) -> int:
        """A seed for level ``index`` that does not depend on run order."""
        return int(np.random.SeedSequence([self.seed, salt, index]).generate_state(1)[0])


@dataclass(frozen=True)
class DegradationOutput:
    """The levels (in ``levels()`` order) and the reference reward that scores all of them.

    ``run_info`` says how phase 1 ran: the executor, which units of work ran and which
    were reused from a checkpoint, and each unit's wall time.
    """

    levels: Tuple[LevelResult, ...]
    reference_reward: ReferenceReward
    reference_source: str
    shared_stats: Mapping[str, Any] = field(default_factory=dict)
    run_info: Mapping[str, Any] = field(default_factory=dict)


class Degrader(abc.ABC):
    """Base class of all degraders (see the module docstring for a template).

    Example:
        >>> from s3rr_gym.degraders import get
        >>> noise = get("noise")
        >>> [round(s.eta, 2) for s in noise.levels([])][:3]
        [0.0, 0.05, 0.1]
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""

    @abc.abstractmethod
    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        """The levels to run, as plain specs."""

    def prepare(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> Any:
        """Work shared by all levels (e.g. the single AIRL run of ``noise``)."""
        return None

    @abc.abstractmethod
    def run_level(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, shared: Any
    ) -> LevelResult:
        """Produce one level's rollouts (and its AIRL run, if it trains one)."""

    def reference_reward(
        self, results: Sequence[LevelResult], shared: Any
    ) -> Tuple[ReferenceReward, str]:
        """The reward scoring every level; default: g(s) of the lowest-η level's AIRL."""
        if isinstance(shared, AIRLRun):
            return shared.reference_reward, "shared AIRL run"
        with_airl = [r for r in results if r.airl is not None]
        if not with_airl:
            raise ConfigError(f"degrader {self.name!r} produced no AIRL run to score with")
        best = min(with_airl, key=lambda r: r.spec.eta)
        return best.airl.reference_reward, f"AIRL run of level eta={best.spec.eta:g}"

    def config(self) -> Dict[str, Any]:
        """Plain settings that identify this degrader (for manifests and checkpoints)."""
        return {}

    # -- helpers for subclasses -------------------------------------------------
    def train_airl(
        self, demos: Sequence[Trajectory], ctx: DegradationContext, label: str, seed: int, **kwargs: Any
    ) -> AIRLRun:
        """``airl.train_airl`` with the context's env and config, reporting progress."""
        cb = None
        if ctx.progress is not None:
            cb = lambda done, total: ctx.progress(label, done, total)  # noqa: E731
        return train_airl(
            demos, ctx.env_id, ctx.airl, seed=seed, env_kwargs=ctx.env_kwargs,
            round_callback=cb, **kwargs,
        )

    def rollouts(
        self, run: AIRLRun, ctx: DegradationContext, seed: int, *, epsilon: float = 0.0
    ) -> Tuple[TrajectoryWithRew, ...]:
        """``ctx.rollout.rollouts_per_level`` stochastic episodes, ε-greedy."""
        env_fn = ctx.env_fn()
        probe = env_fn()
        space = probe.action_space
        probe.close()
        rng = np.random.default_rng(seed)
        th.manual_seed(seed)
        act = policy_action_fn(run.policy, epsilon=epsilon, action_space=space, rng=rng)
        return tuple(
            collect_episodes(
                act, env_fn, ctx.rollout.rollouts_per_level, seed=seed,
                max_episode_steps=ctx.rollout.max_episode_steps,
            )
        )

    def degrade(
        self,
        demos: Sequence[Trajectory],
        ctx: DegradationContext,
        *,
        executor: Any = None,
        checkpoint_dir: Any = None,
    ) -> DegradationOutput:
        """Run :meth:`prepare` (if overridden) and every level as units of work, then
        pick the reference reward.

        Each unit gets plain inputs and returns plain outputs (see
        :mod:`s3rr_gym.checkpoint`), so the same code runs in this process
        (``executor=None``), in worker processes or on Ray
        (:mod:`s3rr_gym.executors`), and finished units can be checkpointed to
        ``checkpoint_dir`` and reused by a restarted fit. Levels come back in
        ``levels()`` order whatever order they finished in. Subclasses implement
        ``levels`` / ``prepare`` / ``run_level`` / ``reference_reward`` / ``config``,
        not this method.
        """
        from s3rr_gym.executors import run_degradation

        return run_degradation(self, demos, ctx, executor=executor, checkpoint_dir=checkpoint_dir)
