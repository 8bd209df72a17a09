"""Acting on raw observations with an agent trained on ``VecNormalize``'d ones, and full
episodes of any action function on the true reward.

Example:
    >>> ObsNormalizer(None)(np.ones(3)).tolist()
    [1.0, 1.0, 1.0]
"""

from __future__ import annotations

from typing import Any, Callable, List, Mapping, Optional

import numpy as np
import torch as th
from imitation.data.types import TrajectoryWithRew
from stable_baselines3.common.vec_env import VecNormalize

from s3rr_gym._compat import make_env
from s3rr_gym.phase1.rollouts import collect_episodes

#: An action function: a batch of raw observations in, a batch of actions out.
ActionFn = Callable[[np.ndarray], np.ndarray]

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
