"""RL agents around the fit: PPO on the true reward (demos, held-out sets), an agent on a
learned reward, their evaluation on the true reward, and saving / loading them.

Everything that trains or runs a Stable-Baselines3 agent goes through here, so the demos
(:mod:`s3rr_gym.demos`), the quickstart, the ``s3rr-gym train`` command and the
benchmarks share one set of settings and one training loop:

* :data:`MUJOCO_PPO` / :data:`PENDULUM_PPO` and :func:`ppo_hyperparams`: rl-zoo's tuned
  PPO settings (with ``VecNormalize`` for MuJoCo); :func:`sac_hyperparams` for SAC;
* :func:`train_ppo`: PPO on the true reward (or a learned one), with policy snapshots
  every N steps (or at given steps), each optionally evaluated on the true reward, and
  an optional stop once an evaluation reaches a target return;
* :func:`train_on_reward`: PPO or SAC on a :class:`~s3rr_gym.reward.LearnedReward`;
* :func:`evaluate_agent`: true (and learned) return of an agent, episode by episode;
* :class:`ObsNormalizer` and :func:`action_fn`: act on raw observations with an agent
  trained on ``VecNormalize``'d ones;
* :func:`save_agent` / :func:`load_agent`: the ``.zip`` plus ``<name>.policy.json`` and
  the ``VecNormalize`` statistics as ``<name>.vecnormalize.npz`` beside it, loaded
  without unpickling (:mod:`s3rr_gym.sb3_io`); rl-zoo's pickled layout only with
  ``trust_pickle=True``.

Example:
    >>> ppo_hyperparams("HalfCheetah-v4")["normalize"], ppo_hyperparams("Pendulum-v1")["n_envs"]
    (True, 4)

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
import json
import os
import pickle
import tempfile
import time
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Type, Union

import gymnasium as gym
import numpy as np
import torch as th
from imitation.data.types import TrajectoryWithRew
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from s3rr_gym import sb3_io
from s3rr_gym._compat import make_env, quiet_mujoco_compile
from s3rr_gym._util import jsonable
from s3rr_gym.errors import (
    ArtifactError,
    ConfigError,
    OutputExistsError,
    S3RRError,
    SpaceMismatchError,
    UnknownEnvironmentError,
)
from s3rr_gym.logs import get_logger
from s3rr_gym.phase1.rollouts import collect_episodes
from s3rr_gym.progress import ProgressFn, SB3ProgressCallback
from s3rr_gym.reward import LearnedReward
from s3rr_gym.wrappers import LearnedRewardVecWrapper, LearnedRewardWrapper

log = get_logger("agents")

PathLike = Union[str, os.PathLike]
ActionFn = Callable[[np.ndarray], np.ndarray]

ALGOS: Dict[str, Type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3, "a2c": A2C}

# -- settings ------------------------------------------------------------------------------
#: rl-zoo's tuned PPO settings for HalfCheetah (hyperparams/ppo.yml), used for every
#: MuJoCo env: with VecNormalize it reaches the demos' returns quickly (the quickstart's
#: demonstrator, ``benchmarks/results/quickstart_seeds.json``), a quick source of
#: suboptimal demos.
MUJOCO_PPO: Mapping[str, Any] = {
    "normalize": True, "n_envs": 1, "n_steps": 512, "batch_size": 64, "gamma": 0.98,
    "learning_rate": 2.0633e-05, "ent_coef": 0.000401762, "clip_range": 0.1, "n_epochs": 20,
    "gae_lambda": 0.92, "max_grad_norm": 0.8, "vf_coef": 0.58096,
    "policy_kwargs": {"log_std_init": -2, "ortho_init": False, "activation_fn": "relu",
                      "net_arch": {"pi": [256, 256], "vf": [256, 256]}},
}

#: rl-zoo's tuned PPO settings for Pendulum-v1.
PENDULUM_PPO: Mapping[str, Any] = {
    "normalize": False, "n_envs": 4, "n_steps": 1024, "gae_lambda": 0.95, "gamma": 0.9,
    "n_epochs": 10, "ent_coef": 0.0, "learning_rate": 1e-3, "clip_range": 0.2,
    "use_sde": True, "sde_sample_freq": 4,
}

_ACTIVATIONS = {"relu": th.nn.ReLU, "tanh": th.nn.Tanh, "elu": th.nn.ELU, "leaky_relu": th.nn.LeakyReLU}
_RL_ZOO_ONLY = ("normalize", "n_envs")


def _check_env_id(env_id: str) -> str:
    if not isinstance(env_id, str):
        raise UnknownEnvironmentError(f"env_id must be a string, got {type(env_id).__name__}")
    try:
        return str(gym.spec(env_id).entry_point)
    except gym.error.Error as exc:
        raise UnknownEnvironmentError(f"cannot make env {env_id!r}: {exc}") from exc


def _merge(hp: Dict[str, Any], overrides: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    for k, v in dict(overrides or {}).items():
        if k == "policy_kwargs" and isinstance(v, Mapping):
            hp["policy_kwargs"] = {**hp.get("policy_kwargs", {}), **v}
        else:
            hp[k] = v
    return hp


def ppo_hyperparams(env_id: str, overrides: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """rl-zoo-like PPO settings for ``env_id`` (plus ``normalize`` and ``n_envs``).

    MuJoCo envs get :data:`MUJOCO_PPO`, ``Pendulum-v1`` :data:`PENDULUM_PPO`, anything
    else SB3's PPO defaults without normalisation. ``overrides`` replace single keys
    (``policy_kwargs`` is merged).

    Raises:
        UnknownEnvironmentError: ``env_id`` is not registered.

    Example:
        >>> ppo_hyperparams("Pendulum-v1", {"n_steps": 64})["n_steps"]
        64
    """
    entry = _check_env_id(env_id)
    if "mujoco" in entry:
        hp = copy.deepcopy(dict(MUJOCO_PPO))
    elif env_id.startswith("Pendulum-"):
        hp = copy.deepcopy(dict(PENDULUM_PPO))
    else:
        hp = {"normalize": False, "n_envs": 1}
    return _merge(hp, overrides)


def sac_hyperparams(timesteps: int, overrides: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """SB3's SAC defaults with rl-zoo's MuJoCo warm-up of 10k random steps, capped at a
    tenth of a short budget; ``overrides`` replace single keys.

    Example:
        >>> sac_hyperparams(1_000)["learning_starts"], sac_hyperparams(10**6)["learning_starts"]
        (100, 10000)
    """
    hp: Dict[str, Any] = {"learning_starts": min(10_000, max(100, int(timesteps) // 10))}
    return _merge(hp, overrides)


def sb3_kwargs(hp: Mapping[str, Any]) -> Dict[str, Any]:
    """SB3 constructor keywords from rl-zoo-style settings (drops ``normalize`` and
    ``n_envs``; an ``activation_fn`` name becomes the torch class).

    Raises:
        ConfigError: an unknown activation name.

    Example:
        >>> sb3_kwargs({"normalize": True, "n_steps": 8, "policy_kwargs": {"activation_fn": "tanh"}})
        {'n_steps': 8, 'policy_kwargs': {'activation_fn': <class 'torch.nn.modules.activation.Tanh'>}}
    """
    kwargs = {k: v for k, v in hp.items() if k not in _RL_ZOO_ONLY}
    pk = dict(kwargs.get("policy_kwargs") or {})
    act = pk.get("activation_fn")
    if isinstance(act, str):
        if act.lower() not in _ACTIVATIONS:
            raise ConfigError(f"activation_fn {act!r} is unknown; choose from {sorted(_ACTIVATIONS)}")
        pk["activation_fn"] = _ACTIVATIONS[act.lower()]
    if pk:
        kwargs["policy_kwargs"] = pk
    return kwargs


def plain_hyperparams(hp: Mapping[str, Any]) -> Dict[str, Any]:
    """``hp`` with callables (activation classes, schedules) as strings, for JSON."""
    def plain(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return str(v) if callable(v) else v

    return plain(hp)


# -- acting on raw observations ------------------------------------------------------------
class ObsNormalizer:
    """The observation normalisation of a ``VecNormalize`` snapshot, in numpy: lets an
    agent trained on normalised observations act on raw ones (``None``: identity).

    Args:
        vecnorm: a ``VecNormalize`` (its ``obs_rms``, ``clip_obs`` and ``epsilon`` are
            copied, so later training does not change this normaliser), or ``None``.

    Example:
        >>> ObsNormalizer(None)(np.ones(3)).tolist()
        [1.0, 1.0, 1.0]
        >>> ObsNormalizer.from_stats(np.ones(2), np.full(2, 4.0))(np.array([3.0, -1.0])).round(3).tolist()
        [1.0, -1.0]
    """

    def __init__(self, vecnorm: Optional[VecNormalize]):
        self.active = vecnorm is not None and bool(vecnorm.norm_obs)
        if self.active:
            self.mean = np.array(vecnorm.obs_rms.mean, dtype=np.float64)
            self.var = np.array(vecnorm.obs_rms.var, dtype=np.float64)
            self.clip, self.eps = float(vecnorm.clip_obs), float(vecnorm.epsilon)

    @classmethod
    def from_stats(cls, mean: Any, var: Any, *, clip: float = 10.0, eps: float = 1e-8) -> "ObsNormalizer":
        """A normaliser from saved statistics (VecNormalize's defaults for clip and eps)."""
        norm = cls(None)
        norm.active = True
        norm.mean, norm.var = np.array(mean, dtype=np.float64), np.array(var, dtype=np.float64)
        norm.clip, norm.eps = float(clip), float(eps)
        return norm

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if not self.active:
            return obs
        z = (np.asarray(obs, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.eps)
        return np.clip(z, -self.clip, self.clip).astype(np.float32)


def action_fn(model: Any, normalizer: Optional[ObsNormalizer] = None, *,
              deterministic: bool = False) -> ActionFn:
    """Batched actions of an SB3 agent (or policy) on raw observations, normalised first
    when the agent was trained on ``VecNormalize``'d ones."""
    norm = normalizer or ObsNormalizer(None)

    def act(obs: np.ndarray) -> np.ndarray:
        actions, _ = model.predict(norm(obs), deterministic=deterministic)
        return np.asarray(actions, dtype=np.float32)

    return act


def rollouts(act: ActionFn, env_id: str, n_episodes: int, *, seed: int,
             env_kwargs: Optional[Mapping[str, Any]] = None, max_episode_steps: Optional[int] = None,
             fork_torch_rng: bool = True) -> List[TrajectoryWithRew]:
    """``n_episodes`` full episodes of ``act`` on the true reward (env ``i`` reset with
    ``seed + i``).

    With ``fork_torch_rng`` torch's RNG (which samples a stochastic SB3 policy) is seeded
    from ``seed`` inside a fork, so the episodes depend on ``seed`` only and the
    caller's RNG state is left as it was. Without it they draw from torch's global
    stream, which SB3 seeded: what the evaluations inside :func:`train_ppo` do, so they
    do not reset the stream training continues from.
    """
    kwargs = dict(env_kwargs or {})
    env_fn = lambda: make_env(env_id, **kwargs)  # noqa: E731
    if not fork_torch_rng:
        return collect_episodes(act, env_fn, int(n_episodes), seed=int(seed), max_episode_steps=max_episode_steps)
    with th.random.fork_rng(devices=[]):
        th.manual_seed(int(seed))
        return collect_episodes(act, env_fn, int(n_episodes), seed=int(seed), max_episode_steps=max_episode_steps)


# -- training ------------------------------------------------------------------------------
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


def _positive_int(value: Any, name: str, *, allow_zero: bool = False) -> int:
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} int, got {value!r}")
    return int(value)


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
    timesteps = _positive_int(timesteps, "timesteps", allow_zero=True)
    eval_episodes = _positive_int(eval_episodes, "eval_episodes", allow_zero=True)
    if checkpoint_every is not None:
        checkpoint_every = _positive_int(checkpoint_every, "checkpoint_every")
    if target_return is not None:
        if not np.isfinite(float(target_return)):
            raise ConfigError(f"target_return must be a finite number, got {target_return!r}")
        if eval_episodes == 0 or (checkpoint_every is None and checkpoint_steps is None):
            raise ConfigError("target_return needs eval_episodes > 0 and checkpoint_every or checkpoint_steps")
    hp = ppo_hyperparams(env_id, hyperparams)
    n = _positive_int(n_envs if n_envs is not None else int(hp.get("n_envs", 1)), "n_envs")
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
    timesteps = _positive_int(timesteps, "timesteps")
    if n_envs is not None:
        n_envs = _positive_int(n_envs, "n_envs")
        if algo == "sac" and n_envs != 1:
            raise ConfigError(f"n_envs applies to PPO only (SAC trains on one env), got n_envs={n_envs}")
    env_kwargs = dict(env_kwargs or {})
    log.info("training %s on a learned reward for %d steps (env %s)", algo.upper(), timesteps, env_id)
    if algo == "ppo":
        return train_ppo(env_id, timesteps, seed=seed, hyperparams=hyperparams, env_kwargs=env_kwargs,
                         reward=reward, normalize_reward=normalize_reward, n_envs=n_envs, progress=progress,
                         label="train: ppo on the learned reward", tensorboard_log=tensorboard_log,
                         allow_env_mismatch=allow_env_mismatch)
    _check_env_id(env_id)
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


# -- evaluation ------------------------------------------------------------------------------
def evaluate_agent(
    agent: Union[TrainedAgent, BaseAlgorithm, ActionFn],
    env_id: str,
    *,
    n_episodes: int = 5,
    seed: int = 0,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    reward: Optional[LearnedReward] = None,
    deterministic: bool = True,
    normalizer: Optional[ObsNormalizer] = None,
    allow_env_mismatch: bool = False,
) -> Dict[str, Any]:
    """True return (and, with ``reward``, learned return) of an agent, episode by episode.

    Episode ``i`` starts from ``env.reset(seed=seed + i)``; the true return sums the
    env's own reward (``info["original_reward"]`` under the learned-reward wrapper).

    Args:
        agent: a :class:`TrainedAgent` (its normaliser is used), an SB3 agent, or an
            action function on raw observations.
        env_id, env_kwargs: the env.
        n_episodes: episodes to run.
        seed: seed of the first episode.
        reward: also sum this learned reward.
        deterministic: the mean action (SB3 agents only).
        normalizer: observation normaliser of a bare SB3 agent.
        allow_env_mismatch: sum a ``reward`` learned on another env (same shapes).

    Returns:
        ``{"episodes": [{"true_return", "learned_return", "length"}, ...],
        "true_return_mean", "true_return_std", "learned_return_mean", "n_episodes",
        "seed", "deterministic"}`` (learned entries ``None`` without ``reward``).

    Raises:
        ConfigError: ``n_episodes`` < 1.
        EnvironmentMismatchError: ``reward`` was learned on another env and
            ``allow_env_mismatch`` is False.
    """
    n_episodes = _positive_int(n_episodes, "n_episodes")
    if isinstance(agent, TrainedAgent):
        act = agent.act(deterministic=deterministic)
    elif isinstance(agent, BaseAlgorithm):
        act = action_fn(agent, normalizer, deterministic=deterministic)
    else:
        act = agent
    kwargs = dict(env_kwargs or {})
    episodes = []
    for i in range(n_episodes):
        env = make_env(env_id, **kwargs)
        if reward is not None:
            try:
                env = LearnedRewardWrapper(env, reward, allow_env_mismatch=allow_env_mismatch)
            except BaseException:
                env.close()
                raise
        try:
            obs, _ = env.reset(seed=int(seed) + i)
            true_ret, learned_ret, steps, done = 0.0, 0.0, 0, False
            while not done:
                obs, r, term, trunc, info = env.step(act(np.asarray(obs)[None])[0])
                true_ret += float(info["original_reward"]) if reward is not None else float(r)
                learned_ret += float(r)
                steps += 1
                done = term or trunc
        finally:
            env.close()
        episodes.append({"true_return": true_ret, "learned_return": learned_ret if reward is not None else None,
                         "length": steps})
    true = np.array([e["true_return"] for e in episodes])
    return {
        "episodes": episodes, "n_episodes": n_episodes, "seed": int(seed), "deterministic": bool(deterministic),
        "true_return_mean": float(true.mean()), "true_return_std": float(true.std()),
        "learned_return_mean": (float(np.mean([e["learned_return"] for e in episodes]))
                                if reward is not None else None),
    }


def check_agent_spaces(model: BaseAlgorithm, env_id: str, env_kwargs: Optional[Mapping[str, Any]] = None,
                       *, where: Any = "the agent") -> None:
    """Raise :class:`SpaceMismatchError` unless ``model`` fits the env's spaces."""
    env = make_env(env_id, **dict(env_kwargs or {}))
    try:
        for what, mine, theirs in (("observation", env.observation_space, model.observation_space),
                                   ("action", env.action_space, model.action_space)):
            if getattr(mine, "shape", None) != getattr(theirs, "shape", None):
                raise SpaceMismatchError(
                    f"{where} expects {what}s of shape {theirs.shape} but the env's "
                    f"{what} space has shape {mine.shape}"
                )
    finally:
        env.close()


# -- files -----------------------------------------------------------------------------------
_POLICY_MODULES = {
    "stable_baselines3.sac.policies": "sac",
    "stable_baselines3.td3.policies": "td3",
    "stable_baselines3.common.policies": "ppo",
    "stable_baselines3.ppo.policies": "ppo",
}


def agent_files(path: PathLike) -> Tuple[Path, Path, Path]:
    """(agent ``.zip``, ``<name>.vecnormalize.npz``, ``<name>.eval.json``) of ``path``
    (``.zip`` appended when missing)."""
    out = Path(path)
    if out.suffix != ".zip":
        out = out.with_name(out.name + ".zip")
    stem = out.name[:-4]
    return out, out.with_name(stem + ".vecnormalize.npz"), out.with_name(stem + ".eval.json")


def _settings_file(agent: Path) -> Path:
    """``<name>.policy.json``: the algorithm and policy settings as plain JSON, so the
    zip loads without unpickling (:mod:`s3rr_gym.sb3_io`)."""
    return agent.with_name(agent.name[:-4] + ".policy.json") if agent.name.endswith(".zip") else \
        agent.with_name(agent.name + ".policy.json")


def _read_zip(path: PathLike) -> bytes:
    p = Path(path)
    if not p.is_file():
        raise ArtifactError(f"no agent checkpoint at {p}")
    if p.stat().st_size > sb3_io.MAX_ZIP_BYTES:
        raise ArtifactError(f"{p} is {p.stat().st_size:,} bytes: more than an SB3 agent (refused)")
    return p.read_bytes()


def detect_algo(path: PathLike) -> str:
    """The algorithm of an SB3 ``.zip`` from its policy class (PPO for A2C files too:
    they share the policy, which is all a rollout needs).

    Raises:
        ArtifactError: a missing, damaged or foreign file, an unknown policy class.
    """
    data = sb3_io.read_zip_data(_read_zip(path), str(path))
    module = str((data.get("policy_class") or {}).get("__module__", ""))
    if module not in _POLICY_MODULES:
        raise ArtifactError(
            f"cannot tell the algorithm of {path} (policy module {module[:80] or 'unknown'!r}); "
            f"pass algo= one of {sorted(ALGOS)}"
        )
    return _POLICY_MODULES[module]


def vecnormalize_path(agent: PathLike, *, trust_pickle: bool = False) -> Optional[Path]:
    """The VecNormalize statistics saved with an agent, if any: ``<name>.vecnormalize.npz``
    beside it (what s3rr-gym writes); with ``trust_pickle`` also SB3 / rl-zoo pickles
    (``<name>.vecnormalize.pkl``, ``vecnormalize.pkl`` beside it or in ``<name>/``)."""
    p = Path(agent)
    stem = p.name[:-4] if p.name.endswith(".zip") else p.name
    cands = [p.with_name(stem + ".vecnormalize.npz")]
    if trust_pickle:
        cands += [p.with_name(stem + ".vecnormalize.pkl"), p.parent / "vecnormalize.pkl",
                  p.parent / stem / "vecnormalize.pkl"]
    for cand in cands:
        if cand.is_file():
            return cand
    return None


def _pickled_vecnormalize(agent: Path) -> Optional[Path]:
    stem = agent.name[:-4] if agent.name.endswith(".zip") else agent.name
    for cand in (agent.with_name(stem + ".vecnormalize.pkl"), agent.parent / "vecnormalize.pkl",
                 agent.parent / stem / "vecnormalize.pkl"):
        if cand.is_file():
            return cand
    return None


def load_agent(path: PathLike, *, algo: Optional[str] = None, observation_space: Optional[gym.Space] = None,
               action_space: Optional[gym.Space] = None, trust_pickle: bool = False,
               ) -> Tuple[BaseAlgorithm, Optional[Any]]:
    """Load an SB3 agent (and its VecNormalize statistics, when saved beside it).

    Nothing is unpickled by default (:mod:`s3rr_gym.sb3_io`): the policy settings come
    from ``<name>.policy.json`` (written by :func:`save_agent`) or from the zip's own
    JSON, the spaces from the arguments (the env's), the statistics from
    ``<name>.vecnormalize.npz``. An agent saved elsewhere whose settings exist only
    pickled (rl-zoo's, with a ``vecnormalize.pkl``) needs ``trust_pickle=True``: use it
    only for files you made or trust.

    Raises:
        ArtifactError: missing, damaged or foreign file, or one that needs
            ``trust_pickle`` (the message says so).
        ConfigError: an unknown ``algo``.
    """
    path = Path(path)
    blob = _read_zip(path)
    name = (algo or detect_algo(path)).lower()
    if name not in ALGOS:
        raise ConfigError(f"unknown algo {algo!r}; choose from {sorted(ALGOS)}")
    policy_kwargs: Any = sb3_io._MISSING
    schedules = None
    settings = _settings_file(path)
    if settings.is_file() and not trust_pickle:
        try:
            doc = json.loads(settings.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ArtifactError(f"{settings} is damaged: not valid JSON ({exc})") from exc
        if not isinstance(doc, dict):
            raise ArtifactError(f"{settings} must hold a JSON object")
        if doc.get("policy_kwargs") is not None:
            policy_kwargs = sb3_io.kwargs_from_plain(doc["policy_kwargs"], str(settings))
        schedules = doc.get("schedules") if isinstance(doc.get("schedules"), dict) else None
    model = sb3_io.load_model(blob, ALGOS[name], where=str(path), observation_space=observation_space,
                              action_space=action_space, policy_kwargs=policy_kwargs, schedules=schedules,
                              trust_pickle=trust_pickle)
    vecnorm = None
    stats = vecnormalize_path(path, trust_pickle=trust_pickle)
    if stats is None and not trust_pickle and _pickled_vecnormalize(path) is not None:
        raise ArtifactError(
            f"{_pickled_vecnormalize(path)} lies beside {path}: VecNormalize statistics stored as a pickle, which "
            "s3rr_gym does not unpickle; if you trust the file pass trust_pickle=True (--trust-pickle), or save "
            "the statistics as <name>.vecnormalize.npz (obs_mean, obs_var)")
    if stats is not None:
        vecnorm = _read_vecnormalize(stats)
        log.info("using observation normalisation from %s", stats)
    return model, vecnorm


class SavedNormalization:
    """VecNormalize's statistics without its env (what ``.vecnormalize.npz`` holds):
    ``obs_rms`` / ``ret_rms`` (SB3 ``RunningMeanStd``), ``clip_obs``, ``clip_reward``,
    ``epsilon``, ``gamma``, ``norm_obs``, ``norm_reward``."""

    def __init__(self, **fields: Any):
        self.__dict__.update(fields)


_VECNORM_SCALARS = ("clip_obs", "clip_reward", "epsilon", "gamma")


def _write_vecnormalize(vecnorm: Any, path: Path) -> None:
    arrays = {
        "obs_mean": np.asarray(vecnorm.obs_rms.mean, np.float64), "obs_var": np.asarray(vecnorm.obs_rms.var, np.float64),
        "obs_count": np.float64(vecnorm.obs_rms.count), "ret_mean": np.asarray(vecnorm.ret_rms.mean, np.float64),
        "ret_var": np.asarray(vecnorm.ret_rms.var, np.float64), "ret_count": np.float64(vecnorm.ret_rms.count),
        "norm_obs": np.bool_(vecnorm.norm_obs), "norm_reward": np.bool_(vecnorm.norm_reward),
        **{k: np.float64(getattr(vecnorm, k)) for k in _VECNORM_SCALARS},
    }
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _read_vecnormalize(path: Path) -> Any:
    """The statistics of ``path``: an ``.npz`` (no pickle), or, only where the caller
    opted in with ``trust_pickle``, SB3's own pickle."""
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    if path.suffix == ".pkl":  # reached only with trust_pickle
        try:
            with open(path, "rb") as f:
                obj = pickle.load(f)
        except Exception as exc:
            raise ArtifactError(f"cannot read VecNormalize statistics {path}: {exc}") from exc
        if not isinstance(obj, VecNormalize):
            raise ArtifactError(f"{path}: expected a VecNormalize object, got {type(obj).__name__}")
        return obj
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise ArtifactError(f"{path} is damaged: not a readable .npz ({type(exc).__name__}: {exc})") from exc
    try:
        mean, var = np.asarray(a["obs_mean"], np.float64), np.asarray(a["obs_var"], np.float64)
        fields: Dict[str, Any] = {k: float(a[k]) for k in _VECNORM_SCALARS if k in a}
        fields.setdefault("clip_obs", 10.0), fields.setdefault("clip_reward", 10.0)
        fields.setdefault("epsilon", 1e-8), fields.setdefault("gamma", 0.99)
        obs_rms = RunningMeanStd(shape=mean.shape)
        obs_rms.mean, obs_rms.var, obs_rms.count = mean, var, float(a.get("obs_count", 1.0))
        ret_rms = RunningMeanStd(shape=())
        if "ret_mean" in a:
            ret_rms.mean, ret_rms.var = np.asarray(a["ret_mean"], np.float64), np.asarray(a["ret_var"], np.float64)
            ret_rms.count = float(a["ret_count"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{path} is not VecNormalize statistics (needs obs_mean, obs_var): {exc}") from exc
    if mean.shape != var.shape or not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)) \
            or not all(np.isfinite(v) for v in fields.values()):
        raise ArtifactError(f"{path}: the statistics must be finite, obs_var >= 0 and of one shape "
                            f"(obs_mean {mean.shape}, obs_var {var.shape})")
    return SavedNormalization(obs_rms=obs_rms, ret_rms=ret_rms, norm_obs=bool(a.get("norm_obs", True)),
                              norm_reward=bool(a.get("norm_reward", False)), **fields)


def check_output_folder(path: PathLike) -> Path:
    """Raise :class:`ConfigError` when the folder that would hold the file ``path``
    cannot exist because one of its parents is a file (checked before the work, so a
    long run never ends in ``File exists``); returns ``path``."""
    out = Path(path)
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{out} lies under {parent}, which is a file; choose another path")
            break
    return out


def check_agent_target(path: PathLike, *, overwrite: bool, hint: str = "pass overwrite=True") -> Path:
    """The ``.zip`` path :func:`save_agent` would write; raises :class:`OutputExistsError`
    when it (or its statistics / evaluation file) exists and ``overwrite`` is False, and
    :class:`ConfigError` when its folder lies under a file. Call it before training so a
    long run never ends in a refusal."""
    out, stats, evaluation = agent_files(check_output_folder(path))
    if not overwrite:
        for p in (out, stats, evaluation):
            if p.exists():
                raise OutputExistsError(f"{p} already exists; {hint} to replace it, or choose another path")
    return out


def _replace_file(path: Path, write: Callable[[Path], None]) -> None:
    """Write through a temporary file beside ``path`` and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.tmp-", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_agent(model: BaseAlgorithm, vecnorm: Optional[VecNormalize], path: PathLike, *,
               overwrite: bool = False) -> Path:
    """Save ``model`` as ``path`` (``.zip``), its algorithm and policy settings as
    ``<name>.policy.json`` and its VecNormalize statistics as ``<name>.vecnormalize.npz``
    beside it (so :func:`load_agent` unpickles nothing), each file through a temporary
    one and a rename.

    Raises:
        OutputExistsError: a file exists and ``overwrite`` is False.
    """
    out = check_agent_target(path, overwrite=overwrite)
    _, stats, _ = agent_files(out)
    try:
        plain_kwargs = sb3_io.plain_kwargs(dict(model.policy_kwargs))
    except S3RRError as exc:  # a class outside the table: loading it back will need trust_pickle
        log.warning("%s: %s; loading this agent will need trust_pickle=True", out, exc)
        plain_kwargs = None
    try:
        algorithm = sb3_io.algorithm_name(model)
    except S3RRError:
        algorithm = None
    settings = {
        "algorithm": algorithm,
        "policy_kwargs": plain_kwargs,
        "schedules": {k: float(getattr(model, k)(1.0)) for k in ("lr_schedule", "clip_range")
                      if callable(getattr(model, k, None))},
    }
    _replace_file(out, lambda p: model.save(str(p)))
    _replace_file(_settings_file(out), lambda p: p.write_text(json.dumps(settings, indent=2)))
    if vecnorm is not None:
        _replace_file(stats, lambda p: _write_vecnormalize(vecnorm, p))
    elif stats.exists():  # overwrite: statistics of an earlier agent must not stay beside this one
        stats.unlink()
    return out


def write_json(path: PathLike, data: Any, *, overwrite: bool = True) -> Path:
    """Write JSON (NaN / inf as ``null``) through a temporary file and a rename."""
    out = Path(path)
    if out.exists() and not overwrite:
        raise OutputExistsError(f"{out} already exists; pass overwrite=True to replace it")
    text = json.dumps(jsonable(data), indent=2)
    _replace_file(out, lambda p: p.write_text(text))
    return out
