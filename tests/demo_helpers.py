"""Tiny demonstrations shared by the tests (no downloads)."""

from __future__ import annotations

from typing import List, Sequence

import gymnasium as gym
import numpy as np
from imitation.data.types import TrajectoryWithRew

ENV = "Pendulum-v1"


def make_demos(lengths: Sequence[int], seed: int = 0) -> List[TrajectoryWithRew]:
    """Random-action Pendulum episodes of the given lengths (distinct lengths let a test
    tell from a transition count which demos an AIRL run saw)."""
    env = gym.make(ENV)
    env.action_space.seed(seed)
    out = []
    for i, n in enumerate(lengths):
        obs = [env.reset(seed=seed + i)[0]]
        acts, rews = [], []
        for _ in range(n):
            a = env.action_space.sample()
            o, r, *_ = env.step(a)
            obs.append(o)
            acts.append(a)
            rews.append(r)
        out.append(TrajectoryWithRew(
            obs=np.asarray(obs, np.float32), acts=np.asarray(acts, np.float32), infos=None,
            terminal=False, rews=np.asarray(rews, np.float32),
        ))
    env.close()
    return out

