"""The plain data of a degradation, and what the phase-1 driver needs from a degrader.

A degrader turns (demos, env, AIRL settings) into degraded policies, one per level
η ∈ [0, 1], and one reference reward that scores every rollout. Each level is a unit
of work described by a plain, JSON-able :class:`LevelSpec`; it returns a
:class:`LevelResult`; the driver collects them into a :class:`DegradationOutput`,
which turns into the :class:`~s3rr_gym.phase1.dataset.DegradationDataset` of phase 2 and 3.

The interface a degrader implements is :class:`LevelWork` (a typing protocol);
:class:`s3rr_gym.degraders.Degrader` is its base class, with helpers.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional, Protocol, Sequence, Tuple

import gymnasium as gym
import numpy as np
from imitation.data.types import Trajectory, TrajectoryWithRew

from s3rr_gym._util import ProgressFn
from s3rr_gym.config import AIRLConfig, RolloutConfig
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.airl import AIRLRun, ReferenceReward, make_env_fn
from s3rr_gym.phase1.dataset import DegradationDataset, DegradedTrajectory
from s3rr_gym.phase1.rollouts import RandomWarmup


@dataclass(frozen=True)
class LevelSpec:
    """One degradation level: η and the plain parameters that define it.

    Example:
        >>> LevelSpec(eta=0.5, params={"epsilon": 0.5})
        LevelSpec(eta=0.5, params={'epsilon': 0.5})
    """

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
    """What one level produced: rollouts (true rewards), its AIRL run if any, stats.

    ``sublevels``: more levels the same unit of work made from this level's policy, each
    with its own η (e.g. the policy crossed with noise injection, ``cross_noise=``); the
    phase-1 driver lists them after their level (:func:`flatten_levels`), so phases 2-3
    see them as levels of their own.
    """

    spec: LevelSpec
    trajectories: Tuple[TrajectoryWithRew, ...]
    airl: Optional[AIRLRun] = None
    stats: Mapping[str, Any] = field(default_factory=dict)
    sublevels: Tuple["LevelResult", ...] = ()


def flatten_levels(results: Sequence[LevelResult]) -> Tuple[LevelResult, ...]:
    """Every level with its :attr:`LevelResult.sublevels` right after it, none nested.

    Example:
        >>> a = LevelResult(LevelSpec(0.5), (), sublevels=(LevelResult(LevelSpec(0.7), ()),))
        >>> [r.spec.eta for r in flatten_levels([LevelResult(LevelSpec(0.0), ()), a])]
        [0.0, 0.5, 0.7]
    """
    out: List[LevelResult] = []
    for r in results:
        out.append(dataclasses.replace(r, sublevels=()) if r.sublevels else r)
        out.extend(flatten_levels(r.sublevels))
    return tuple(out)


@dataclass(frozen=True)
class DegradationContext:
    """Everything a degrader needs besides the demos.

    Example:
        >>> from s3rr_gym.config import AIRLConfig, RolloutConfig
        >>> ctx = DegradationContext(env_id="Pendulum-v1", env_kwargs={}, airl=AIRLConfig(),
        ...                          rollout=RolloutConfig(), seed=0)
        >>> ctx.level_seed(3) == ctx.level_seed(3) != ctx.level_seed(4)
        True
    """

    env_id: str
    env_kwargs: Mapping[str, Any]
    airl: AIRLConfig
    rollout: RolloutConfig
    seed: int
    progress: Optional[ProgressFn] = None

    def env_fn(self) -> Callable[[], gym.Env]:
        return make_env_fn(self.env_id, self.env_kwargs)

    def rollout_env_fn(self) -> Callable[[], gym.Env]:
        """The env of the degraded policies' rollouts: the fit's ``env_kwargs`` with
        :attr:`RolloutConfig.env_kwargs <s3rr_gym.config.RolloutConfig.env_kwargs>` over them,
        and :attr:`RolloutConfig.warmup_steps <s3rr_gym.config.RolloutConfig.warmup_steps>`
        random actions before each episode (:class:`~s3rr_gym.phase1.rollouts.RandomWarmup`)."""
        make = make_env_fn(self.env_id, {**dict(self.env_kwargs), **dict(self.rollout.env_kwargs)})
        steps = int(self.rollout.warmup_steps)
        if not steps:
            return make
        return lambda: RandomWarmup(make(), steps)

    def level_seed(self, index: int, salt: int = 0) -> int:
        """A seed for level ``index`` that does not depend on run order."""
        return int(np.random.SeedSequence([self.seed, salt, index]).generate_state(1)[0])


@dataclass(frozen=True)
class DegradationOutput:
    """The levels (in ``levels()`` order, each level's sublevels right after it:
    :func:`flatten_levels`, applied on construction) and the reference reward that scores
    all of them.

    ``run_info`` says how phase 1 ran: the executor, which units of work ran and which
    were reused from a checkpoint, and each unit's wall time.
    """

    levels: Tuple[LevelResult, ...]
    reference_reward: ReferenceReward
    reference_source: str
    shared_stats: Mapping[str, Any] = field(default_factory=dict)
    run_info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if any(lv.sublevels for lv in self.levels):  # nested levels would be skipped by every method below
            object.__setattr__(self, "levels", flatten_levels(self.levels))

    def reference_returns(self) -> List[np.ndarray]:
        """Per level (in ``levels`` order), each rollout's reference return Σ_t g(s_t).

        Episodes of different lengths (tasks that end when the body falls): a rollout that
        ended by termination before the longest rollout is padded to that length with the
        lowest per-step g seen in any rollout (an absorbing fallen state), so an episode
        that falls early never scores above one that runs on with the same states.
        """
        trajs = [t for lv in self.levels for t in lv.trajectories]
        per_step = [self.reference_reward(np.asarray(t.obs)[:-1]) for t in trajs]
        longest = max((len(t) for t in trajs), default=0)
        floor = min((float(g.min()) for g in per_step if len(g)), default=0.0)
        out = [float(g.sum()) + (longest - len(t)) * floor if t.terminal and len(t) < longest else float(g.sum())
               for t, g in zip(trajs, per_step)]
        sizes = np.cumsum([0] + [len(lv.trajectories) for lv in self.levels])
        return [np.asarray(out[a:b], dtype=np.float64) for a, b in zip(sizes[:-1], sizes[1:])]

    def reference_return_means(self) -> List[float]:
        """Per level (in ``levels`` order), the mean of :meth:`reference_returns`
        (``-inf`` for a level without rollouts, so it ranks last)."""
        return [float(np.mean(r)) if len(r) else float("-inf") for r in self.reference_returns()]

    def dataset(self, default_source: str) -> DegradationDataset:
        """Every rollout with its level's η and its reference return
        (:meth:`reference_returns`), in level order.

        A trajectory's source is its level's ``stats["source"]`` (a composite's child),
        else ``default_source`` (the degrader's name).
        """
        return DegradationDataset([
            DegradedTrajectory(
                eta=level.spec.eta, trajectory=traj, reference_return=float(ref),
                source=level.stats.get("source", default_source) if level.stats else default_source,
            )
            for level, refs in zip(self.levels, self.reference_returns())
            for traj, ref in zip(level.trajectories, refs)
        ])

    def level_diagnostics(self, default_source: str) -> List[Dict[str, Any]]:
        """Per level, by η: its params, source, mean reference and true return, AIRL stats."""
        refs = dict(zip(map(id, self.levels), self.reference_returns()))
        return [
            {
                "eta": lv.spec.eta, "params": dict(lv.spec.params),
                "source": lv.stats.get("source", default_source),
                "reference_return_mean": float(np.mean(refs[id(lv)])),
                "episode_length_mean": float(np.mean([len(t) for t in lv.trajectories])),
                "true_return_mean": float(np.mean([np.sum(t.rews) for t in lv.trajectories])),
                "airl": dict(lv.airl.stats) if lv.airl is not None else None,
                "stats": dict(lv.stats),
            }
            for lv in sorted(self.levels, key=lambda r: r.spec.eta)
        ]


class LevelWork(Protocol):
    """What the phase-1 driver needs from a degrader (:class:`s3rr_gym.degraders.Degrader`
    implements it; see there for the meaning of each method)."""

    name: str

    @property
    def has_shared_step(self) -> bool:
        """Whether :meth:`prepare` does work shared by the levels (a unit of its own)."""

    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]: ...

    def prepare(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> Any: ...

    def run_level(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, shared: Any
    ) -> LevelResult: ...

    def reference_reward(
        self, results: Sequence[LevelResult], shared: Any
    ) -> Tuple[ReferenceReward, str]: ...

    def config(self) -> Dict[str, Any]: ...
