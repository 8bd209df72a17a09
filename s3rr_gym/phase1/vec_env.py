"""The generator's vectorised env for the fast AIRL round (:mod:`~s3rr_gym.phase1.airl_round`).

* :class:`LeanVecEnv` steps the same envs as SB3's ``DummyVecEnv``, with the same
  auto-reset and ``terminal_observation`` convention, without deep-copying every
  step's info dicts;
* :class:`RolloutRecorder` stores each step's observations, actions and dones, so that
  the discriminator labels a whole rollout in one batched call.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from s3rr_gym._compat import wrapper_attr
from s3rr_gym.errors import ConfigError


class LeanVecEnv(VecEnv):
    """Steps its envs one after another in this process, like SB3's ``DummyVecEnv``
    (same auto-reset, ``terminal_observation`` and ``TimeLimit.truncated`` infos, same
    dtypes, seeds from :meth:`seed` applied at the next reset), but hands out each
    step's info dicts as the envs returned them instead of deep-copying them (the
    deep copy was ~10 % of a fast AIRL step). Built from already-made envs, e.g. the
    ``envs`` of the ``DummyVecEnv`` imitation's ``make_vec_env`` returns.

    Args:
        envs: Gymnasium envs with one ``Box`` observation space.
    """

    def __init__(self, envs: Sequence[Any]):
        self.envs = list(envs)
        if not self.envs:
            raise ConfigError("LeanVecEnv needs at least one env")
        space = self.envs[0].observation_space
        if not isinstance(space, gym.spaces.Box):
            raise ConfigError(f"LeanVecEnv needs a Box observation space, got {space}")
        n = len(self.envs)
        self._next_seeds: List[Optional[int]] = [None] * n
        self._next_options: List[Dict[str, Any]] = [{} for _ in range(n)]
        self._actions: Optional[np.ndarray] = None
        super().__init__(n, space, self.envs[0].action_space)

    def seed(self, seed: Optional[int] = None) -> List[Optional[int]]:
        """Env ``i`` is reset with ``seed + i`` at the next :meth:`reset` (``None``:
        unseeded)."""
        self._next_seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        return list(self._next_seeds)

    def set_options(self, options: Any = None) -> None:
        """Options for the next :meth:`reset` (one dict for all envs, or one each)."""
        if options is None:
            options = {}
        self._next_options = list(options) if isinstance(options, (list, tuple)) else [dict(options) for _ in self.envs]

    def reset(self) -> np.ndarray:
        obs = np.empty((self.num_envs,) + self.observation_space.shape, self.observation_space.dtype)
        for i, env in enumerate(self.envs):
            kwargs: Dict[str, Any] = {}
            if self._next_seeds[i] is not None:
                kwargs["seed"] = self._next_seeds[i]
            if self._next_options[i]:
                kwargs["options"] = self._next_options[i]
            obs[i], self.reset_infos[i] = env.reset(**kwargs)
        self._next_seeds = [None] * self.num_envs
        self._next_options = [{} for _ in self.envs]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        n = self.num_envs
        obs = np.empty((n,) + self.observation_space.shape, self.observation_space.dtype)
        rews = np.zeros(n, dtype=np.float32)
        dones = np.zeros(n, dtype=bool)
        infos = []
        for i, env in enumerate(self.envs):
            o, r, terminated, truncated, info = env.step(self._actions[i])
            done = bool(terminated or truncated)
            info["TimeLimit.truncated"] = bool(truncated and not terminated)
            if done:
                info["terminal_observation"] = o
                o, self.reset_infos[i] = env.reset()
            obs[i], rews[i], dones[i] = o, r, done
            infos.append(info)
        return obs, rews, dones, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def _targets(self, indices: Any) -> List[Any]:
        if indices is None:
            return list(self.envs)
        if isinstance(indices, int):
            return [self.envs[indices]]
        return [self.envs[i] for i in indices]

    def get_attr(self, attr_name: str, indices: Any = None) -> List[Any]:
        # through the wrapper stack: gymnasium 1.x wrappers no longer forward attributes
        return [wrapper_attr(env, attr_name) for env in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for env in self._targets(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> List[Any]:
        return [wrapper_attr(env, method_name)(*method_args, **method_kwargs) for env in self._targets(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> List[bool]:
        return [is_wrapped(env, wrapper_class) for env in self._targets(indices)]


class RolloutRecorder(VecEnvWrapper):
    """Records every transition the generator takes and hands it a zero reward.

    Each step stores ``(obs, action, next_obs, done, true reward)``; ``next_obs`` is the
    terminal observation where an episode ended (the vec env has already reset). The
    action is the one passed to the env (SB3 clips it to the action box), as in
    imitation's buffering wrapper. The learned reward is added after the rollout by
    :class:`FastAIRL`, so PPO's buffer holds only SB3's own timeout bootstrap until then.
    """

    def __init__(self, venv: VecEnv):
        super().__init__(venv)
        self._last_obs: Optional[np.ndarray] = None
        self._actions: Optional[np.ndarray] = None
        self._rows: Dict[str, List[np.ndarray]] = {k: [] for k in ("obs", "acts", "next_obs", "dones", "rews")}

    def reset(self, **kwargs: Any) -> np.ndarray:
        obs = self.venv.reset(**kwargs)
        self._last_obs = np.array(obs, copy=True)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.array(actions, dtype=np.float32, copy=True)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rews, dones, infos = self.venv.step_wait()
        next_obs = np.array(obs, copy=True)
        for i in np.flatnonzero(dones):
            next_obs[i] = infos[i]["terminal_observation"]
        rows = self._rows
        rows["obs"].append(self._last_obs)
        rows["acts"].append(self._actions)
        rows["next_obs"].append(next_obs)
        rows["dones"].append(np.asarray(dones, dtype=bool))
        rows["rews"].append(np.asarray(rews, dtype=np.float64))
        self._last_obs = np.array(obs, copy=True)
        return obs, np.zeros_like(rews, dtype=np.float32), dones, infos

    def pending(self) -> int:
        """Steps (of ``num_envs`` transitions each) recorded since the last :meth:`pop`."""
        return len(self._rows["obs"])

    def pop(self) -> Dict[str, np.ndarray]:
        """The recorded steps as arrays of shape ``(steps, num_envs, ...)``; clears them."""
        if not self._rows["obs"]:
            raise RuntimeError("RolloutRecorder.pop: no transitions recorded since the last pop")
        out = {k: np.stack(v) for k, v in self._rows.items()}
        for v in self._rows.values():
            v.clear()
        return out
