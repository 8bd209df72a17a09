"""Full-episode rollouts of a (degraded) policy, batched over a few envs."""

from __future__ import annotations

from typing import Any, Callable, List, Optional

import gymnasium as gym
import numpy as np
from imitation.data.types import TrajectoryWithRew
from stable_baselines3.common.base_class import BaseAlgorithm

from s3rr_gym.errors import SpaceMismatchError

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

