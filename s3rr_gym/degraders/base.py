"""Phase 1: the degrader interface.

A degrader turns (demos, env, AIRL settings) into degraded policies, one per level
η ∈ [0, 1], and one reference reward that scores every rollout. Each level is a unit
of work described by a plain, JSON-able :class:`LevelSpec`, so levels can be run on
their own (in parallel, resumed from a checkpoint); the plain data types live in
:mod:`s3rr_gym.phase1.levels` and are re-exported here.

A new degrader is one file with one subclass. This one (level η shrinks the shared
AIRL policy's actions towards zero) runs as written:

    >>> import numpy as np
    >>> from s3rr_gym.degraders import Degrader, LevelResult, LevelSpec
    >>> class ShrinkDegrader(Degrader):
    ...     name = "shrink"
    ...     description = "one line for `s3rr-gym degraders`"
    ...
    ...     def levels(self, demos):
    ...         return [LevelSpec(eta=e, params={"index": i}) for i, e in enumerate((0.0, 0.5, 1.0))]
    ...
    ...     def prepare(self, demos, ctx):  # work shared by every level: one AIRL run
    ...         return self.train_airl(demos, ctx, "shrink: AIRL", seed=ctx.level_seed(0, salt=1))
    ...
    ...     def run_level(self, spec, demos, ctx, shared):
    ...         scale = 1.0 - spec.eta
    ...         trajs = self.rollouts(shared, ctx, ctx.level_seed(spec.params["index"]),
    ...                               action_transform=lambda acts, rng: scale * acts)
    ...         return LevelResult(spec, trajs, None, {"scale": scale})

Run it on two random Pendulum demos with a tiny AIRL budget (a real fit passes the
class, an instance or its registered name to ``S3RRRewardLearner.fit``):

    >>> from s3rr_gym import AIRLConfig, PPOConfig, RolloutConfig, as_trajectories
    >>> from s3rr_gym.degraders import DegradationContext
    >>> rng = np.random.default_rng(0)
    >>> demos = as_trajectories([{"obs": rng.normal(size=(21, 3)), "acts": rng.uniform(-2, 2, (20, 1))}
    ...                          for _ in range(2)])
    >>> airl = AIRLConfig(total_timesteps=128, n_envs=2, demo_batch_size=32, n_disc_updates_per_round=1,
    ...                   ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=1, net_arch=(8,)),
    ...                   reward_hid_sizes=(8,), potential_hid_sizes=(8,))
    >>> ctx = DegradationContext(env_id="Pendulum-v1", env_kwargs={}, airl=airl, seed=0,
    ...                          rollout=RolloutConfig(rollouts_per_level=2, max_episode_steps=20))
    >>> out = ShrinkDegrader().degrade(demos, ctx)
    >>> [lv.spec.eta for lv in out.levels], out.reference_source
    ([0.0, 0.5, 1.0], 'shared AIRL run')
    >>> bool(np.all(out.levels[2].trajectories[0].acts == 0.0))
    True

To make it available by name, declare it as an entry point of your package (group
``s3rr_gym.degraders``, see ``examples/plugin_degrader``); a plugin cannot replace a
built-in name (see :mod:`s3rr_gym.degraders.registry`).
"""

from __future__ import annotations

import abc
import os
from typing import Any, Callable, ClassVar, Dict, List, MutableMapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch as th
from imitation.data.types import Trajectory, TrajectoryWithRew

from s3rr_gym._util import ProgressFn
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.airl import AIRLRun, ReferenceReward, train_airl
from s3rr_gym.phase1.degradation import run_degradation
from s3rr_gym.phase1.executors import Executor
from s3rr_gym.phase1.levels import DegradationContext, DegradationOutput, LevelResult, LevelSpec
from s3rr_gym.phase1.rollouts import collect_episodes, policy_action_fn

__all__ = [
    "ActionTransform", "DegradationContext", "DegradationOutput", "Degrader", "LevelResult", "LevelSpec",
    "ProgressFn",
]

ActionTransform = Callable[[np.ndarray, np.random.Generator], np.ndarray]
"""``transform(actions, rng) -> actions``: how a level changes a batch of the policy's
actions ``(n, *act_shape)`` before they are played (``rng`` is the level's own)."""


#: Salt of the seed of the one AIRL run on every demo (noise's; the S3RR fine-tune base).
AIRL_SALT = 1
#: :meth:`Degrader.shared_step_key` of that run.
AIRL_BASE_KEY = "airl:all-demos"


class Degrader(abc.ABC):
    """Base class of all degraders (see the module docstring for a runnable template).

    Subclasses implement :meth:`levels` and :meth:`run_level`, and optionally
    :meth:`prepare` (work shared by the levels), :meth:`reference_reward` and
    :meth:`config`; :meth:`train_airl` and :meth:`rollouts` are helpers for them.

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

    @property
    def has_shared_step(self) -> bool:
        """Whether this degrader overrides :meth:`prepare` (then it runs as a unit of
        work of its own, before the levels, and is checkpointed like them)."""
        return type(self).prepare is not Degrader.prepare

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

    def fingerprint_config(self) -> Dict[str, Any]:
        """The part of :meth:`config` that changes what phase 1's units of work compute
        (it keys the checkpoint, :func:`s3rr_gym.phase1.checkpoint.fit_arguments`);
        default: all of it. A setting that only :meth:`order_levels` reads is left out,
        so a checkpoint resumes under another value of it."""
        return self.config()

    def order_levels(
        self, levels: Sequence[LevelResult], reference: ReferenceReward,
        means: Optional[Sequence[float]] = None,
    ) -> Tuple[Tuple[LevelResult, ...], Dict[str, Any]]:
        """Phase 1's last step, once ``reference`` scores every level: the levels (flat,
        in order; some may be left out) with the η that phases 2-3 see, and a plain record of what was done
        (``{}``: nothing; it lands in the fit's ``diagnostics["execution"]["level_order"]``).
        ``means``: each level's mean reference return, when the caller scored them (a
        composite). Default: the levels as they are."""
        return tuple(levels), {}

    def airl_cost(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> Optional[float]:
        """AIRL generator steps this degrader trains, in units of
        ``ctx.airl.total_timesteps``, its shared step included (``degrader="auto"``
        keeps its candidates within a cost limit with it); ``None``: unknown (auto
        counts one run)."""
        return None

    def shared_step_key(self) -> Optional[str]:
        """A name for what :meth:`prepare` computes when another degrader's shared step,
        given the same demos and context, computes exactly the same (``"airl:all-demos"``:
        one AIRL run on every demo at the config's settings from the context's seed), so
        a fit that runs several degraders trains it once; ``None`` (default): not shared."""
        return None

    # -- helpers for subclasses -------------------------------------------------
    def train_airl(
        self, demos: Sequence[Trajectory], ctx: DegradationContext, label: str, seed: int, **kwargs: Any
    ) -> AIRLRun:
        """:func:`s3rr_gym.phase1.airl.train_airl` with the context's env and config,
        reporting progress as ``label``; ``kwargs`` go to ``train_airl`` (e.g.
        ``trainer_cls``, ``reward_hid_sizes``)."""
        cb = None
        if ctx.progress is not None:
            cb = lambda done, total: ctx.progress(label, done, total)  # noqa: E731
        return train_airl(
            demos, ctx.env_id, ctx.airl, seed=seed, env_kwargs=ctx.env_kwargs,
            round_callback=cb, **kwargs,
        )

    def rollouts(
        self,
        run: AIRLRun,
        ctx: DegradationContext,
        seed: int,
        *,
        epsilon: float = 0.0,
        action_transform: Optional[ActionTransform] = None,
    ) -> Tuple[TrajectoryWithRew, ...]:
        """``ctx.rollout.rollouts_per_level`` stochastic episodes of ``run``'s policy.

        Args:
            run: the AIRL run whose policy acts.
            ctx: the degradation context (env, rollout settings).
            seed: the level's seed (episodes, the ε coin, ``action_transform``'s rng).
            epsilon: with this probability an action is uniform random (ε-greedy).
            action_transform: ``fn(actions, rng) -> actions`` applied to each batch of
                (ε-greedy) actions before they are played, e.g. a level that scales or
                perturbs actions; a plugin needs no rollout loop of its own.
        """
        env_fn = ctx.rollout_env_fn()
        probe = env_fn()
        space = probe.action_space
        probe.close()
        rng = np.random.default_rng(seed)
        th.manual_seed(seed)
        act = policy_action_fn(run.policy, epsilon=epsilon, action_space=space, rng=rng)
        if action_transform is not None:
            policy_act = act

            def act(obs: np.ndarray) -> np.ndarray:
                return np.asarray(action_transform(policy_act(obs), rng), dtype=np.float32)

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
        executor: Optional[Executor] = None,
        checkpoint_dir: Union[str, os.PathLike, None] = None,
        shared_cache: Optional[MutableMapping[str, Any]] = None,
    ) -> DegradationOutput:
        """Run :meth:`prepare` (if overridden) and every level as units of work, then
        pick the reference reward.

        Each unit gets plain inputs and returns plain outputs (see
        :mod:`s3rr_gym.phase1.serialize`), so the same code runs in this process
        (``executor=None``), in worker processes or on Ray
        (:mod:`s3rr_gym.phase1.executors`), and finished units can be checkpointed to
        ``checkpoint_dir`` (:mod:`s3rr_gym.phase1.checkpoint`) and reused by a restarted
        fit (:func:`s3rr_gym.phase1.degradation.run_degradation` does the work). Levels come back in
        ``levels()`` order whatever order they finished in. Subclasses implement
        ``shared_cache`` is :func:`~s3rr_gym.phase1.degradation.run_degradation`'s (several
        degraders of one fit sharing a shared step, see :meth:`shared_step_key`).
        ``levels`` / ``prepare`` / ``run_level`` / ``reference_reward`` / ``config``,
        not this method.
        """
        return run_degradation(self, demos, ctx, executor=executor, checkpoint_dir=checkpoint_dir,
                               shared_cache=shared_cache)
