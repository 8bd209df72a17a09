"""Training SB3 agents: PPO on the true reward with snapshots, evaluations and an early
stop (:func:`train_ppo`: the demonstrators, held-out sets, yardsticks), and PPO or SAC
on a learned reward (:func:`train_on_reward`).

Example:
    PPO on the true reward with snapshots, then demos from the snapshot closest to a
    target return (a budget of seconds here; the quickstart trains HalfCheetah-v4 the
    same way for tens of thousands of steps):

    >>> agent = train_ppo("Pendulum-v1", 256, hyperparams={"n_steps": 64, "batch_size": 64}, n_envs=2,
    ...                   checkpoint_every=128, eval_episodes=1, max_episode_steps=50)
    >>> demos = agent.rollouts(2, seed=1, snapshot=agent.closest(-200), max_episode_steps=50)
    >>> len(demos), len(demos[0]), "true reward" if demos[0].rews is not None else None
    (2, 50, 'true reward')
"""

from __future__ import annotations

import copy
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
import torch as th
from imitation.data.types import TrajectoryWithRew
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from s3rr_gym._compat import make_env, quiet_mujoco_compile
from s3rr_gym._validate import positive_int
from s3rr_gym.agents.acting import ActionFn, ObsNormalizer, action_fn, rollouts
from s3rr_gym.agents.files import save_agent
from s3rr_gym.agents.settings import check_env_id, plain_hyperparams, ppo_hyperparams, sac_hyperparams, sb3_kwargs
from s3rr_gym.errors import ConfigError
from s3rr_gym.logs import get_logger
from s3rr_gym.progress import ProgressFn, SB3ProgressCallback
from s3rr_gym.reward import LearnedReward
from s3rr_gym.wrappers import LearnedRewardVecWrapper, LearnedRewardWrapper

log = get_logger("agents")

PathLike = Union[str, os.PathLike]

@dataclass
class Snapshot:
    """The policy of a training run at one step (and its evaluation, when made).

    Attributes:
        timesteps: env steps trained when the snapshot was taken.
        policy_state: a copy of the policy's ``state_dict``.
        obs_mean, obs_var: the ``VecNormalize`` observation statistics then (``None``
            without normalisation).
        eval_returns: true returns of the evaluation episodes (empty: not evaluated).
    """

    timesteps: int
    policy_state: Dict[str, th.Tensor]
    obs_mean: Optional[np.ndarray] = None
    obs_var: Optional[np.ndarray] = None
    eval_returns: Tuple[float, ...] = ()

    @property
    def eval_mean(self) -> float:
        """Mean evaluation return (NaN when not evaluated)."""
        return float(np.mean(self.eval_returns)) if self.eval_returns else float("nan")


class _Checkpoints(BaseCallback):
    """Takes a snapshot at each scheduled step (after the PPO update that reached it);
    evaluates it when ``evaluate`` is given; stops once an evaluation reaches ``target``.

    The schedule is ``steps`` (absolute), else every ``every`` steps after the last
    check. ``check()`` takes one at the current ``num_timesteps`` and says whether to go
    on. ``best`` is (|gap to target|, step, snapshot) of the evaluation closest to the
    target.
    """

    def __init__(self, evaluate: Optional[Callable[[], Sequence[float]]], every: Optional[int],
                 target: Optional[float], snapshot: Callable[[], Any], *,
                 steps: Optional[Sequence[int]] = None, label: str = "ppo"):
        super().__init__(verbose=0)
        self.evaluate, self.every, self.target, self.snapshot = evaluate, every, target, snapshot
        self.pending = sorted({int(s) for s in steps}) if steps is not None else None
        self.label = label
        self.history: List[Dict[str, float]] = []
        self.snapshots: List[Any] = []
        self.best: Optional[Tuple[float, int, Any]] = None
        self.reached = False
        self._next = 0
        self._stop = False
        self._t0 = time.perf_counter()

    def check(self) -> bool:
        step = int(self.num_timesteps)
        snap = self.snapshot()
        self.snapshots.append(snap)
        go_on = True
        if self.evaluate is not None:
            returns = self.evaluate()
            mean = float(np.mean(returns))
            if isinstance(snap, Snapshot):
                snap.eval_returns = tuple(float(r) for r in returns)
            self.history.append({"timesteps": step, "mean_return": mean})
            if self.target is not None:
                gap = abs(mean - self.target)
                if self.best is None or gap < self.best[0]:
                    self.best = (gap, step, snap)
                if mean >= self.target:
                    self.reached = True
                    go_on = False
            log.info("%s: %d steps, evaluation return %.1f%s (%.0f s)", self.label, step, mean,
                     f" (target {self.target:.1f})" if self.target is not None else "",
                     time.perf_counter() - self._t0)
        if self.pending is None and self.every:
            self._next = step + int(self.every)
        return go_on

    def due(self) -> bool:
        step = int(self.num_timesteps)
        if self.pending is not None:
            hit = False
            while self.pending and step >= self.pending[0]:
                self.pending.pop(0)
                hit = True
            return hit
        return bool(self.every) and step >= self._next

    def _on_training_start(self) -> None:
        if self.pending is None and self.every:
            self._next = int(self.num_timesteps) + int(self.every)  # step 0 was checked before learn()

    def _on_rollout_start(self) -> None:
        # called after the previous rollout's update: the snapshot holds every step so far
        self.num_timesteps = int(self.model.num_timesteps)
        if not self._stop and self.due():
            self._stop = not self.check()

    def _on_step(self) -> bool:
        return not self._stop


@dataclass
class TrainedAgent:
    """An SB3 agent, its ``VecNormalize`` (if any), its snapshots and how it was made.

    Attributes:
        model: the SB3 agent (its final weights, or those of :meth:`use`).
        vecnorm: the training env's ``VecNormalize`` (closed env; statistics only).
        env_id, env_kwargs: the true-reward env the agent acts in.
        hyperparams: the rl-zoo-style settings it was trained with.
        snapshots: policy snapshots, in step order (empty without a schedule).
        reached: whether an evaluation reached ``target_return`` (``None``: no target).
        timesteps: env steps trained.
        wall_s: training wall time, evaluations included.
    """

    model: BaseAlgorithm
    vecnorm: Optional[VecNormalize]
    env_id: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    snapshots: List[Snapshot] = field(default_factory=list)
    reached: Optional[bool] = None
    timesteps: int = 0
    wall_s: float = 0.0
    evaluations: List[Dict[str, float]] = field(default_factory=list)

    def normalizer(self, snapshot: Optional[Snapshot] = None) -> ObsNormalizer:
        """The observation normaliser of ``snapshot`` (default: the final statistics)."""
        if snapshot is not None:
            if snapshot.obs_mean is None:
                return ObsNormalizer(None)
            clip = float(self.vecnorm.clip_obs) if self.vecnorm is not None else 10.0
            eps = float(self.vecnorm.epsilon) if self.vecnorm is not None else 1e-8
            return ObsNormalizer.from_stats(snapshot.obs_mean, snapshot.obs_var, clip=clip, eps=eps)
        return ObsNormalizer(self.vecnorm)

    def act(self, snapshot: Optional[Snapshot] = None, *, deterministic: bool = False) -> ActionFn:
        """Actions on raw observations of the final policy or of ``snapshot`` (a private
        copy of the policy, so several snapshots can act side by side)."""
        if snapshot is None:
            return action_fn(self.model, self.normalizer(), deterministic=deterministic)
        policy = _fresh_policy(self.model)
        policy.load_state_dict(snapshot.policy_state)
        return action_fn(policy, self.normalizer(snapshot), deterministic=deterministic)

    def use(self, snapshot: Snapshot) -> None:
        """Load ``snapshot`` into :attr:`model` and :attr:`vecnorm` (e.g. before saving)."""
        self.model.policy.load_state_dict(snapshot.policy_state)
        if self.vecnorm is not None and snapshot.obs_mean is not None:
            self.vecnorm.obs_rms.mean = np.array(snapshot.obs_mean)
            self.vecnorm.obs_rms.var = np.array(snapshot.obs_var)

    def closest(self, target: float) -> Snapshot:
        """The evaluated snapshot whose mean return is closest to ``target``."""
        evaluated = [s for s in self.snapshots if s.eval_returns]
        if not evaluated:
            raise ConfigError("no evaluated snapshot: train with eval_episodes > 0 and a checkpoint schedule")
        return min(evaluated, key=lambda s: abs(s.eval_mean - float(target)))

    def rollouts(self, n_episodes: int, *, seed: int, snapshot: Optional[Snapshot] = None,
                 deterministic: bool = False, max_episode_steps: Optional[int] = None,
                 env_kwargs: Optional[Mapping[str, Any]] = None) -> List[TrajectoryWithRew]:
        """Episodes of the final policy (or ``snapshot``) on the true reward."""
        kwargs = self.env_kwargs if env_kwargs is None else env_kwargs
        return rollouts(self.act(snapshot, deterministic=deterministic), self.env_id, n_episodes,
                        seed=seed, env_kwargs=kwargs, max_episode_steps=max_episode_steps)

    def save(self, path: PathLike, *, overwrite: bool = False) -> Path:
        """:func:`save_agent` of :attr:`model` and :attr:`vecnorm`."""
        return save_agent(self.model, self.vecnorm, path, overwrite=overwrite)


def _fresh_policy(model: BaseAlgorithm) -> Any:
    """A new policy of ``model``'s class and settings (as SB3 builds it; a deepcopy fails
    on gSDE policies), made without touching torch's global RNG."""
    kwargs = dict(model.policy_kwargs)
    if getattr(model, "use_sde", False):
        kwargs["use_sde"] = True
    with th.random.fork_rng(devices=[]):
        policy = model.policy_class(model.observation_space, model.action_space, model.lr_schedule, **kwargs)
    return policy.to(model.device).eval()


def _make_venv(env_id: str, hp: Mapping[str, Any], *, n_envs: int, seed: int, env_kwargs: Mapping[str, Any],
               wrapper: Optional[Callable[[gym.Env], gym.Env]], reward: Optional[LearnedReward],
               normalize_reward: bool, allow_env_mismatch: bool = False) -> Tuple[VecEnv, Optional[VecNormalize]]:
    # Monitor (added by make_vec_env) sits innermost: its episode returns are the true ones
    with quiet_mujoco_compile():  # DummyVecEnv makes its envs here
        venv: VecEnv = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=dict(env_kwargs),
                                    wrapper_class=wrapper)
    if reward is not None:
        try:
            venv = LearnedRewardVecWrapper(venv, reward, normalize=normalize_reward,
                                           allow_env_mismatch=allow_env_mismatch)
        except BaseException:
            venv.close()
            raise
    vecnorm = None
    if hp.get("normalize"):  # rl-zoo's VecNormalize, outside: a learned reward sees raw observations
        vecnorm = VecNormalize(venv, gamma=float(hp.get("gamma", 0.99)))
        venv = vecnorm
    return venv, vecnorm


def train_ppo(
    env_id: str,
    timesteps: int,
    *,
    seed: int = 0,
    hyperparams: Optional[Mapping[str, Any]] = None,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    train_env_kwargs: Optional[Mapping[str, Any]] = None,
    wrapper: Optional[Callable[[gym.Env], gym.Env]] = None,
    reward: Optional[LearnedReward] = None,
    normalize_reward: bool = False,
    allow_env_mismatch: bool = False,
    n_envs: Optional[int] = None,
    checkpoint_every: Optional[int] = None,
    checkpoint_steps: Optional[Sequence[int]] = None,
    eval_episodes: int = 0,
    eval_seed: Optional[int] = None,
    eval_deterministic: bool = False,
    target_return: Optional[float] = None,
    max_episode_steps: Optional[int] = None,
    progress: Optional[ProgressFn] = None,
    label: str = "ppo",
    tensorboard_log: Optional[str] = None,
) -> TrainedAgent:
    """SB3 PPO with rl-zoo's settings, with optional snapshots, evaluations and an early stop.

    Args:
        env_id: a registered Gymnasium id.
        timesteps: the training budget in env steps (0: no training, the untrained
            policy's snapshot only).
        seed: seeds the envs and PPO.
        hyperparams: overrides of :func:`ppo_hyperparams` (``n_envs``, ``normalize``
            and any SB3 PPO keyword).
        env_kwargs: ``gymnasium.make`` keywords of the env the agent is evaluated in
            (and trained in, with ``train_env_kwargs`` on top).
        train_env_kwargs: extra keywords for the training env only (e.g. a reward
            variant: ``{"forward_reward_weight": -1}`` trains a backward runner).
        wrapper: wraps each training env (after SB3's ``Monitor``), e.g. a reward change.
        reward: train on this learned reward instead of the env's
            (:class:`~s3rr_gym.wrappers.LearnedRewardVecWrapper`; ``VecNormalize``
            goes outside it so the reward sees raw observations).
        normalize_reward: scale the learned reward by its running std.
        allow_env_mismatch: train on a ``reward`` learned on another env (same
            shapes) on purpose; see :func:`~s3rr_gym.wrappers.check_reward_matches_env`.
        n_envs: training envs (default: the settings' ``n_envs``).
        checkpoint_every: take a snapshot every this many steps (and at step 0).
        checkpoint_steps: or at these steps (``0`` included: before training).
        eval_episodes: true-reward episodes that evaluate each snapshot (0: none).
        eval_seed: seed of every evaluation (the same start states for each
            snapshot); default derived from ``seed``.
        eval_deterministic: evaluate the mean action instead of sampling.
        target_return: stop at the first evaluation whose mean reaches it (needs
            ``eval_episodes`` and a schedule); the final policy is evaluated too
            when the budget runs out first.
        max_episode_steps: cap on evaluation episode length.
        progress: a ``progress(label, done, total)`` callable.
        label: names the run in log lines and progress.
        tensorboard_log: SB3's TensorBoard folder.

    Returns:
        A :class:`TrainedAgent` (final weights; pick a snapshot with
        :meth:`TrainedAgent.closest` / :meth:`TrainedAgent.use`).

    Raises:
        ConfigError: bad budgets or PPO settings.
        UnknownEnvironmentError: unknown ``env_id``.
    """
    timesteps = positive_int("timesteps", timesteps, allow_zero=True)
    eval_episodes = positive_int("eval_episodes", eval_episodes, allow_zero=True)
    if checkpoint_every is not None:
        checkpoint_every = positive_int("checkpoint_every", checkpoint_every)
    if target_return is not None:
        if not np.isfinite(float(target_return)):
            raise ConfigError(f"target_return must be a finite number, got {target_return!r}")
        if eval_episodes == 0 or (checkpoint_every is None and checkpoint_steps is None):
            raise ConfigError("target_return needs eval_episodes > 0 and checkpoint_every or checkpoint_steps")
    hp = ppo_hyperparams(env_id, hyperparams)
    n = positive_int("n_envs", n_envs if n_envs is not None else int(hp.get("n_envs", 1)))
    env_kwargs = dict(env_kwargs or {})
    started = time.perf_counter()
    venv, vecnorm = _make_venv(env_id, hp, n_envs=n, seed=seed,
                               env_kwargs={**env_kwargs, **dict(train_env_kwargs or {})},
                               wrapper=wrapper, reward=reward, normalize_reward=normalize_reward,
                               allow_env_mismatch=allow_env_mismatch)
    try:
        model = PPO("MlpPolicy", venv, seed=seed, verbose=0, device="cpu", tensorboard_log=tensorboard_log,
                    **sb3_kwargs(hp))
    except (TypeError, ValueError, AssertionError) as exc:  # SB3 checks some settings with assert
        venv.close()
        raise ConfigError(f"bad PPO hyperparameters {plain_hyperparams(hp)}: {exc}") from exc
    if eval_seed is None:
        eval_seed = int(np.random.SeedSequence(seed).generate_state(2)[1]) % 2**31

    def snapshot() -> Snapshot:
        return Snapshot(
            int(model.num_timesteps), copy.deepcopy(model.policy.state_dict()),
            None if vecnorm is None else np.array(vecnorm.obs_rms.mean),
            None if vecnorm is None else np.array(vecnorm.obs_rms.var),
        )

    def evaluate() -> List[float]:
        act = action_fn(model, ObsNormalizer(vecnorm), deterministic=eval_deterministic)
        trajs = rollouts(act, env_id, eval_episodes, seed=eval_seed, env_kwargs=env_kwargs,
                         max_episode_steps=max_episode_steps, fork_torch_rng=False)
        return [float(np.sum(t.rews)) for t in trajs]

    schedule = checkpoint_every is not None or checkpoint_steps is not None
    steps = None if checkpoint_steps is None else list(checkpoint_steps)
    cb = _Checkpoints(evaluate if eval_episodes and schedule else None, checkpoint_every, target_return,
                      snapshot, steps=steps, label=label)
    cb.num_timesteps = 0
    go_on = True
    if schedule and (steps is None or 0 in steps):  # the untrained policy may already be good enough
        cb.due()
        go_on = cb.check()
    callbacks: List[BaseCallback] = [cb]
    if progress is not None:
        callbacks.append(SB3ProgressCallback(progress, max(timesteps, 1), f"{label}: PPO"))
    try:
        if go_on and timesteps > 0:
            model.learn(timesteps, callback=callbacks)
            cb.num_timesteps = model.num_timesteps
            last = cb.snapshots[-1].timesteps if cb.snapshots else -1
            if schedule and not cb.reached and last < model.num_timesteps and (steps is None or cb.due()):
                cb.check()  # the final policy too
    finally:
        venv.close()
    return TrainedAgent(
        model=model, vecnorm=vecnorm, env_id=env_id, env_kwargs=env_kwargs, hyperparams=hp,
        snapshots=list(cb.snapshots), reached=cb.reached if target_return is not None else None,
        timesteps=int(model.num_timesteps), wall_s=time.perf_counter() - started, evaluations=list(cb.history),
    )


def train_on_reward(
    reward: LearnedReward,
    env_id: str,
    timesteps: int,
    *,
    algo: str = "ppo",
    seed: int = 0,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    hyperparams: Optional[Mapping[str, Any]] = None,
    n_envs: Optional[int] = None,
    normalize_reward: bool = False,
    progress: Optional[ProgressFn] = None,
    tensorboard_log: Optional[str] = None,
    allow_env_mismatch: bool = False,
) -> TrainedAgent:
    """Train PPO (rl-zoo settings, :func:`train_ppo`) or SAC (:func:`sac_hyperparams`)
    on a learned reward; the env's true reward stays in ``info["original_reward"]``.

    ``n_envs`` (PPO's training envs; default the rl-zoo settings') must be a positive
    int; SAC trains on one env, so it takes only ``None`` or 1. ``allow_env_mismatch``
    lets a reward learned on another env (same shapes) be used on purpose.

    Raises:
        ConfigError: an unknown ``algo``, bad budgets or settings (``n_envs`` < 1, or
            ``n_envs`` > 1 with SAC).
        SpaceMismatchError: the reward does not fit the env's spaces.
        EnvironmentMismatchError: the reward was learned on another env (or other
            bounds) and ``allow_env_mismatch`` is False.
    """
    if algo not in ("ppo", "sac"):
        raise ConfigError(f"algo must be 'ppo' or 'sac', got {algo!r}")
    timesteps = positive_int("timesteps", timesteps)
    if n_envs is not None:
        n_envs = positive_int("n_envs", n_envs)
        if algo == "sac" and n_envs != 1:
            raise ConfigError(f"n_envs applies to PPO only (SAC trains on one env), got n_envs={n_envs}")
    env_kwargs = dict(env_kwargs or {})
    log.info("training %s on a learned reward for %d steps (env %s)", algo.upper(), timesteps, env_id)
    if algo == "ppo":
        return train_ppo(env_id, timesteps, seed=seed, hyperparams=hyperparams, env_kwargs=env_kwargs,
                         reward=reward, normalize_reward=normalize_reward, n_envs=n_envs, progress=progress,
                         label="train: ppo on the learned reward", tensorboard_log=tensorboard_log,
                         allow_env_mismatch=allow_env_mismatch)
    check_env_id(env_id)
    hp = sac_hyperparams(timesteps, hyperparams)
    started = time.perf_counter()
    # Monitor inside the wrapper (SB3 then adds none outside): episode returns in
    # model.ep_info_buffer are the true ones, as with train_ppo's make_vec_env
    base = Monitor(make_env(env_id, **env_kwargs))
    try:
        env = LearnedRewardWrapper(base, reward, normalize=normalize_reward, allow_env_mismatch=allow_env_mismatch)
    except BaseException:
        base.close()
        raise
    try:
        model = SAC("MlpPolicy", env, seed=seed, verbose=0, device="cpu", tensorboard_log=tensorboard_log,
                    **sb3_kwargs(hp))
    except (TypeError, ValueError, AssertionError) as exc:  # SB3 checks some settings with assert
        env.close()
        raise ConfigError(f"bad SAC hyperparameters {plain_hyperparams(hp)}: {exc}") from exc
    callback = None if progress is None else SB3ProgressCallback(progress, timesteps,
                                                                 "train: sac on the learned reward")
    try:
        model.learn(timesteps, callback=callback)
    finally:
        env.close()
    return TrainedAgent(model=model, vecnorm=None, env_id=env_id, env_kwargs=env_kwargs, hyperparams=hp,
                        timesteps=int(model.num_timesteps), wall_s=time.perf_counter() - started)
