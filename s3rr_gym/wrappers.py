"""Wrappers that replace an env's reward by a :class:`LearnedReward`.

The reward of a step is r(s') on the observation ``step`` returns ([SSRR]), or
r(s, a) for a reward that uses actions. The env's own reward is kept in
``info["original_reward"]``. Both wrappers use the reward's numpy snapshot, taken at
construction: call :meth:`refresh` after changing the reward's weights.
"""

from __future__ import annotations

from typing import Any, Optional, Tuple

import gymnasium as gym
import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from s3rr_gym.errors import (  # noqa: F401  (ResetNeeded: re-exported, its old home)
    ConfigError,
    EnvironmentMismatchError,
    ResetNeeded,
    UnsupportedRewardError,
)
from s3rr_gym.reward import LearnedReward
from s3rr_gym.trust import check_raw_observations


class RunningRewardScale(RunningMeanStd):
    """SB3's running mean / variance of the learned rewards (``RunningMeanStd``, counted
    from no sample at all) and the scale it gives them."""

    def __init__(self, epsilon: float = 1e-8):
        super().__init__(epsilon=0.0, shape=())  # SB3's default starts from a pseudo-count of 1e-4
        self.epsilon = epsilon

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).ravel()
        if len(x):
            super().update(x)

    def scale(self, x: np.ndarray) -> np.ndarray:
        # one sample has no spread (var 0): dividing by sqrt(epsilon) would blow the
        # first reward up 1e4-fold, so leave rewards unscaled until there are two
        var = self.var if self.count >= 2 else 1.0
        return np.asarray(x) / np.sqrt(var + self.epsilon)


def _check_reward(reward: Any) -> LearnedReward:
    if not isinstance(reward, LearnedReward):
        raise UnsupportedRewardError(
            f"reward must be a s3rr_gym LearnedReward (e.g. result.reward_net or "
            f"LearnedReward.load(path)), got {type(reward).__name__}"
        )
    return reward


def _check_flags(**flags: Any) -> None:
    for name, value in flags.items():
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"{name} must be True or False, got {value!r}")


def _setup(wrapper: Any, reward: Any, env: Any, *, normalize: Any, update_stats: Any, allow_env_mismatch: bool,
           allow_normalized_observations: bool) -> None:
    """What both wrappers check and set up before wrapping ``env`` with ``reward``."""
    wrapper.reward = _check_reward(reward)
    check_reward_matches_env(wrapper.reward, env, allow_env_mismatch=allow_env_mismatch)
    check_raw_observations(env, allow=allow_normalized_observations, what=type(wrapper).__name__)
    _check_flags(normalize=normalize, update_stats=update_stats)
    wrapper.normalize, wrapper.update_stats = normalize, update_stats
    wrapper.stats = RunningRewardScale()


def _snapshot(reward: LearnedReward):
    """The numpy predictor of finite weights (NaN weights would give NaN rewards)."""
    reward.check_finite("(refusing to wrap an env with it)")
    return reward.numpy_predictor()


def _env_id(env: Any) -> Optional[str]:
    """The registered id of a Gymnasium env or of the first env of a VecEnv (``None``
    for an env made without ``gymnasium.make``)."""
    spec = None
    if isinstance(env, VecEnv):
        try:
            spec = env.get_attr("spec", [0])[0]
        except Exception:  # a VecEnv that cannot forward attributes: no id to compare
            spec = None
    else:
        spec = getattr(env, "spec", None)
    env_id = getattr(spec, "id", None)
    return env_id if isinstance(env_id, str) else None


def _bounds_text(space: gym.spaces.Box) -> str:
    low, high = np.asarray(space.low), np.asarray(space.high)
    if low.size and np.all(low == low.flat[0]) and np.all(high == high.flat[0]):
        return f"[{low.flat[0]:g}, {high.flat[0]:g}]"
    return f"low={np.array2string(low, precision=3, threshold=8)} high={np.array2string(high, precision=3, threshold=8)}"


def check_reward_matches_env(
    reward: LearnedReward,
    env: Any,
    *,
    allow_env_mismatch: bool = False,
) -> None:
    """Check that ``reward`` was learned on ``env``: shapes always; the env id and the
    observation/action bounds unless ``allow_env_mismatch``.

    A reward learned on HalfCheetah-v4 has the same shapes as Walker2d-v4, so a shape
    check alone would let it through; the id and the bounds tell such envs apart. A
    reward without a recorded env id (built by hand) or an env made without
    ``gymnasium.make`` skips the id comparison.

    Args:
        reward: the learned reward.
        env: a Gymnasium env or an SB3 ``VecEnv``.
        allow_env_mismatch: use the reward on another env deliberately (a transfer
            experiment); shapes must still match.

    Raises:
        SpaceMismatchError: the shapes differ (always).
        EnvironmentMismatchError: the env id or the bounds differ.
        ConfigError: ``allow_env_mismatch`` is not a bool.
    """
    if not isinstance(allow_env_mismatch, (bool, np.bool_)):
        raise ConfigError(f"allow_env_mismatch must be True or False, got {allow_env_mismatch!r}")
    reward.check_spaces(env.observation_space, env.action_space)
    if allow_env_mismatch:
        return
    fix = "pass allow_env_mismatch=True to use it on another env on purpose (a transfer)"
    env_id = _env_id(env)
    if reward.env_id is not None and env_id is not None and reward.env_id != env_id:
        raise EnvironmentMismatchError(
            f"the reward was learned on {reward.env_id!r} but the env is {env_id!r}; wrap a "
            f"{reward.env_id} env, or {fix}"
        )
    where = f"{reward.env_id!r}" if reward.env_id else "its env"
    for name, ours, theirs in (
        ("observation", reward.observation_space, env.observation_space),
        ("action", reward.action_space, env.action_space),
    ):
        if not (np.array_equal(np.asarray(ours.low, np.float64), np.asarray(theirs.low, np.float64))
                and np.array_equal(np.asarray(ours.high, np.float64), np.asarray(theirs.high, np.float64))):
            raise EnvironmentMismatchError(
                f"the reward's {name} bounds {_bounds_text(ours)} (learned on {where}) differ from "
                f"the env's {_bounds_text(theirs)}"
                + (f" ({env_id})" if env_id else "") + f"; {fix}"
            )


class LearnedRewardWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace a Gymnasium env's reward by a learned reward.

    Args:
        env: the env; its spaces must match the reward's.
        reward: a :class:`LearnedReward`.
        normalize: divide the learned reward by its running std (updated while
            stepping; set ``update_stats=False`` to freeze, e.g. for evaluation).
        update_stats: update the running statistics when ``normalize``.
        allow_env_mismatch: use a reward learned on another env (same shapes) on
            purpose; by default the env id and the bounds must match the reward's
            (:func:`check_reward_matches_env`).
        allow_normalized_observations: wrap an observation normaliser
            (``NormalizeObservation``, ``VecNormalize``) on purpose; refused by
            default, since the reward was fitted on raw observations (put the
            normaliser outside this wrapper).

    Example:
        >>> from s3rr_gym.reward import LearnedReward
        >>> base = gym.make("Pendulum-v1")
        >>> env = LearnedRewardWrapper(base, LearnedReward(base.observation_space, base.action_space))
        >>> _ = env.reset(seed=0)
        >>> obs, r, terminated, truncated, info = env.step(env.action_space.sample())
        >>> isinstance(r, float)
        True
        >>> from stable_baselines3 import SAC
        >>> SAC("MlpPolicy", env, learning_starts=0, batch_size=8, seed=0).learn(16)  # any SB3 agent
        <stable_baselines3.sac.sac.SAC object at ...>
    """

    def __init__(
        self, env: gym.Env, reward: LearnedReward, *, normalize: bool = False, update_stats: bool = True,
        allow_env_mismatch: bool = False, allow_normalized_observations: bool = False,
    ):
        # recorded so that env.spec (and gymnasium's check_env) can re-create the wrapper
        gym.utils.RecordConstructorArgs.__init__(
            self, reward=reward, normalize=normalize, update_stats=update_stats,
            allow_env_mismatch=allow_env_mismatch, allow_normalized_observations=allow_normalized_observations,
        )
        gym.Wrapper.__init__(self, env)
        _setup(self, reward, env, normalize=normalize, update_stats=update_stats,
               allow_env_mismatch=allow_env_mismatch, allow_normalized_observations=allow_normalized_observations)
        self._last_obs: Optional[np.ndarray] = None
        self._obs_dim = self.reward.obs_dim
        self.refresh()

    def refresh(self) -> None:
        """Re-snapshot the reward's weights.

        Raises:
            NonFiniteWeightsError: the weights hold NaN or inf.
        """
        self._predict = _snapshot(self.reward)
        self._reward_of_obs = self._predict.batch1()  # the per-step kernel, bound once
        self._use_actions = self.reward.use_actions

    def reset(self, **kwargs: Any) -> Tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        self._last_obs = obs
        return obs, info

    def step(self, action: Any):
        if self._use_actions:
            if self._last_obs is None:
                raise ResetNeeded("LearnedRewardWrapper.step() called before reset()")
            obs, true_reward, terminated, truncated, info = self.env.step(action)
            r = float(self._predict(self._predict.inputs(self._last_obs, action, obs))[0])
        else:
            obs, true_reward, terminated, truncated, info = self.env.step(action)
            # the hot path: the observation straight into the batch-1 kernel
            r = self._reward_of_obs(obs)
        self._last_obs = obs
        if self.normalize:
            if self.update_stats:
                self.stats.update(np.array([r]))
            r = float(self.stats.scale(r))
        info["original_reward"] = true_reward
        return obs, r, terminated, truncated, info


class LearnedRewardVecWrapper(VecEnvWrapper):
    """Replace an SB3 ``VecEnv``'s rewards by a learned reward, batched over envs.

    At an auto-reset SB3 returns the next episode's first observation; the reward of
    the last step is computed on ``info["terminal_observation"]`` instead. The env's
    rewards are kept in ``info["original_reward"]``.

    Args:
        venv: the vectorised env.
        reward: a :class:`LearnedReward`.
        normalize, update_stats, allow_env_mismatch, allow_normalized_observations: as in
            :class:`LearnedRewardWrapper`.

    Example:
        >>> from stable_baselines3.common.env_util import make_vec_env
        >>> from s3rr_gym.reward import LearnedReward
        >>> venv = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
        >>> venv = LearnedRewardVecWrapper(venv, LearnedReward(venv.observation_space, venv.action_space))
        >>> _ = venv.reset()
        >>> obs, rewards, dones, infos = venv.step(np.stack([venv.action_space.sample()] * 2))
        >>> rewards.shape
        (2,)
        >>> from stable_baselines3 import PPO
        >>> PPO("MlpPolicy", venv, n_steps=32, batch_size=32, seed=0).learn(64)  # any SB3 agent
        <stable_baselines3.ppo.ppo.PPO object at ...>
    """

    def __init__(
        self, venv: VecEnv, reward: LearnedReward, *, normalize: bool = False, update_stats: bool = True,
        allow_env_mismatch: bool = False, allow_normalized_observations: bool = False,
    ):
        if isinstance(venv, gym.vector.VectorEnv):
            # gymnasium's vector envs have other step/reset signatures and autoreset rules
            # (1.x: the reset happens on the step after the episode's end); wrapping each
            # sub-env handles both conventions
            raise ConfigError(
                f"LearnedRewardVecWrapper wraps an SB3 VecEnv, got gymnasium's {type(venv).__name__}; "
                "wrap each sub-env with LearnedRewardWrapper instead, e.g. gymnasium.vector.SyncVectorEnv("
                "[lambda: LearnedRewardWrapper(gymnasium.make(env_id), reward)] * n)"
            )
        super().__init__(venv)
        _setup(self, reward, venv, normalize=normalize, update_stats=update_stats,
               allow_env_mismatch=allow_env_mismatch, allow_normalized_observations=allow_normalized_observations)
        self._predict = _snapshot(self.reward)
        self._last_obs: Optional[np.ndarray] = None
        self._actions: Optional[np.ndarray] = None

    def refresh(self) -> None:
        """Re-snapshot the reward's weights.

        Raises:
            NonFiniteWeightsError: the weights hold NaN or inf.
        """
        self._predict = _snapshot(self.reward)

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self._last_obs = obs
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, true_rewards, dones, infos = self.venv.step_wait()
        next_obs = np.array(obs, dtype=np.float32, copy=True)
        for i, done in enumerate(dones):
            if done and "terminal_observation" in infos[i]:
                next_obs[i] = infos[i]["terminal_observation"]
        prev = self._last_obs if self._last_obs is not None else next_obs
        r = self._predict.predict(prev, self._actions, next_obs)
        if self.normalize:
            if self.update_stats:
                self.stats.update(r)
            r = self.stats.scale(r)
        for i, info in enumerate(infos):
            info["original_reward"] = float(true_rewards[i])
        self._last_obs = obs
        return obs, r.astype(np.float32), dones, infos


def rl_zoo_wrapper(
    env: gym.Env, reward_path: str, normalize: bool = False, allow_env_mismatch: bool = False
) -> LearnedRewardWrapper:
    """A :class:`LearnedRewardWrapper` built from a saved reward, for rl-zoo's
    ``env_wrapper`` setting (rl-zoo calls ``wrapper(env, **kwargs)`` on each env)::

        HalfCheetah-v4:
          env_wrapper:
            - s3rr_gym.wrappers.rl_zoo_wrapper:
                reward_path: runs/cheetah

    rl-zoo puts its ``Monitor`` inside this wrapper, so its logged episode returns are
    the env's true returns while the agent learns from the learned reward.

    Args:
        env: the env rl-zoo made.
        reward_path: a run folder or a saved reward folder (``LearnedReward.load``).
        normalize: divide the learned reward by its running std.
        allow_env_mismatch: as in :class:`LearnedRewardWrapper`.

    Example:
        >>> from s3rr_gym.reward import LearnedReward
        >>> base = gym.make("Pendulum-v1")
        >>> path = LearnedReward(base.observation_space, base.action_space).save("reward")
        >>> type(rl_zoo_wrapper(base, reward_path=path)).__name__
        'LearnedRewardWrapper'
    """
    return LearnedRewardWrapper(
        env, LearnedReward.load(reward_path), normalize=normalize, allow_env_mismatch=allow_env_mismatch
    )
