"""An agent's true return (and learned return) on the env, episode by episode."""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Union

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from s3rr_gym._compat import make_env
from s3rr_gym._validate import positive_int
from s3rr_gym.agents.acting import ActionFn, ObsNormalizer, action_fn
from s3rr_gym.agents.training import TrainedAgent
from s3rr_gym.reward import LearnedReward
from s3rr_gym.wrappers import LearnedRewardWrapper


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
    n_episodes = positive_int("n_episodes", n_episodes)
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
