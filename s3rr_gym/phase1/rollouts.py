"""Full-episode rollouts of a (degraded) policy, batched over a few envs."""

from __future__ import annotations

from typing import Any, Callable, List, Optional

import gymnasium as gym
import numpy as np
from imitation.data.types import TrajectoryWithRew
from stable_baselines3.common.base_class import BaseAlgorithm

from s3rr_gym._validate import positive_int
from s3rr_gym.errors import ConfigError, SpaceMismatchError

ActionFn = Callable[[np.ndarray], np.ndarray]
"""Maps a batch of observations ``(n, *obs_shape)`` to actions ``(n, *act_shape)``."""


def _checked_obs(o: Any, shape: tuple, where: str) -> np.ndarray:
    """An observation as float32, refused unless it has the space's shape (numpy
    would broadcast a (1,) observation into a (3,) row silently)."""
    arr = np.asarray(o, dtype=np.float32)
    if arr.shape != shape:
        raise SpaceMismatchError(f"the env's {where}() returned an observation of shape {arr.shape}, but its "
                                 f"observation_space has shape {shape}; fix the env (or its space)")
    return arr


#: Salt of the warm-up's action stream (apart from the ε coin's and the random level's).
_WARMUP_SALT = 0x5741524D

#: The wrappers :class:`RandomWarmup` may step past: they change no observation, action or
#: reward (``gymnasium.make``'s own, and episode statistics). Any other wrapper is refused.
_PASS_THROUGH = tuple(c for c in (getattr(gym.wrappers, n, None) for n in (
    "TimeLimit", "OrderEnforcing", "PassiveEnvChecker", "RecordEpisodeStatistics", "EnvCompatibility",
    "StepAPICompatibility")) if isinstance(c, type))


class RandomWarmup(gym.Wrapper):
    """Starts every episode ``steps`` uniform-random actions after the env's reset state.

    ``reset(seed=s)`` resets the env with ``s`` and draws the warm-up's actions from
    ``np.random.default_rng([s, salt])`` (so a seeded rollout is reproducible); the
    returned observation is the one after the warm-up. The warm-up steps the base env
    (``env.unwrapped``), so the time limit and any order checks count from the episode's
    recorded start; wrappers other than ``gymnasium.make``'s own (time limit, order and
    env checks) and episode statistics would be skipped by that and are refused. When the env ends the episode during the warm-up it is reset
    again (up to ``max_tries`` times, then :class:`~s3rr_gym.errors.ConfigError`).

    Example:
        >>> import gymnasium as gym
        >>> env = RandomWarmup(gym.make("Pendulum-v1"), 5)
        >>> a, _ = env.reset(seed=0); b, _ = env.reset(seed=0)
        >>> bool((a == b).all()), bool((a == gym.make("Pendulum-v1").reset(seed=0)[0]).all())
        (True, False)
    """

    def __init__(self, env: gym.Env, steps: int, *, max_tries: int = 20):
        super().__init__(env)
        self.steps = positive_int("warmup_steps", steps)
        self.max_tries = positive_int("max_tries", max_tries)
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ConfigError(f"warmup_steps needs a Box action space, got {type(env.action_space).__name__}")
        inner = env
        while isinstance(inner, gym.Wrapper):
            if not isinstance(inner, _PASS_THROUGH):
                raise ConfigError(f"warmup_steps steps the base env and would skip the env's {type(inner).__name__} "
                                  f"(it passes only {', '.join(sorted(c.__name__ for c in _PASS_THROUGH))}); "
                                  "make the env without it or leave warmup_steps at 0")
            inner = inner.env
        if not (np.isfinite(env.action_space.low).all() and np.isfinite(env.action_space.high).all()):
            raise ConfigError("warmup_steps draws uniform actions and needs a bounded action space (finite low/high)")
        self._rng = np.random.default_rng([0, _WARMUP_SALT])

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = np.random.default_rng([int(seed), _WARMUP_SALT])
        space, base = self.env.action_space, self.env.unwrapped
        for _ in range(self.max_tries):
            ended = False
            for _ in range(self.steps):
                a = self._rng.uniform(space.low, space.high).astype(space.dtype)
                obs, _, term, trunc, info = base.step(a)
                if term or trunc:
                    ended = True
                    break
            if not ended:
                return obs, info
            obs, info = self.env.reset(options=options)
        raise ConfigError(f"warmup_steps={self.steps}: the env ended the episode during the random warm-up "
                          f"{self.max_tries} times in a row; use fewer warm-up steps")


def collect_episodes(
    action_fn: ActionFn,
    env_fn: Callable[[], gym.Env],
    n_episodes: int,
    *,
    seed: int,
    max_episode_steps: Optional[int] = None,
) -> List[TrajectoryWithRew]:
    """Roll out ``n_episodes`` full episodes, one env each, stepping them together.

    Episodes end at the env's own termination or time limit (or ``max_episode_steps``);
    each env is reset once with ``seed + i``. Rewards are the env's true rewards.
    """
    envs = [env_fn() for _ in range(n_episodes)]
    try:
        shape = tuple(envs[0].observation_space.shape or ()) if envs else ()
        obs0 = [env.reset(seed=int(seed) + i)[0] for i, env in enumerate(envs)]
        obs = [[_checked_obs(o, shape, "reset")] for o in obs0]
        acts: List[list] = [[] for _ in envs]
        rews: List[list] = [[] for _ in envs]
        terminal = [False] * n_episodes
        active = list(range(n_episodes))
        while active:
            batch = np.stack([obs[i][-1] for i in active])
            actions = np.asarray(action_fn(batch))
            still = []
            for j, i in enumerate(active):
                a = actions[j]
                o, r, term, trunc, _ = envs[i].step(a)
                obs[i].append(_checked_obs(o, shape, "step"))
                acts[i].append(np.asarray(a, dtype=np.float32))
                rews[i].append(float(r))
                capped = max_episode_steps is not None and len(acts[i]) >= max_episode_steps
                if term or trunc or capped:
                    terminal[i] = bool(term)
                else:
                    still.append(i)
            active = still
    finally:
        for env in envs:
            env.close()
    return [
        TrajectoryWithRew(
            obs=np.stack(obs[i]), acts=np.stack(acts[i]), infos=None,
            terminal=terminal[i], rews=np.asarray(rews[i], dtype=np.float32),
        )
        for i in range(n_episodes)
    ]


def policy_action_fn(
    policy: BaseAlgorithm,
    *,
    epsilon: float = 0.0,
    action_space: Optional[gym.spaces.Box] = None,
    rng: Optional[np.random.Generator] = None,
    deterministic: bool = False,
) -> ActionFn:
    """Actions of an SB3 policy, ε-greedy: with probability ε a uniform random action.

    The policy is sampled stochastically unless ``deterministic``; ``rng`` draws the
    ε coin and the uniform actions (never the global RNG).
    """
    if epsilon > 0 and (action_space is None or rng is None):
        raise ValueError("epsilon > 0 needs the action_space and an rng")

    def act(obs: np.ndarray) -> np.ndarray:
        actions, _ = policy.predict(obs, deterministic=deterministic)
        actions = np.array(actions, dtype=np.float32, copy=True)
        if epsilon > 0:
            mask = rng.random(len(obs)) < epsilon
            if mask.any():
                low, high = action_space.low, action_space.high
                actions[mask] = rng.uniform(low, high, size=(int(mask.sum()),) + low.shape)
        return actions

    return act


def random_episodes(
    env_fn: Callable[[], gym.Env],
    n_episodes: int,
    *,
    seed: int,
    max_episode_steps: Optional[int] = None,
) -> List[TrajectoryWithRew]:
    """``n_episodes`` of uniform-random actions in the env's action box (the actions from
    ``np.random.default_rng(seed)``, the resets from ``seed + i``; true rewards)."""
    probe = env_fn()
    space = probe.action_space
    probe.close()
    rng = np.random.default_rng(seed)

    def act(obs: np.ndarray) -> np.ndarray:
        return rng.uniform(space.low, space.high, size=(len(obs),) + space.shape).astype(np.float32)

    return collect_episodes(act, env_fn, n_episodes, seed=seed, max_episode_steps=max_episode_steps)

