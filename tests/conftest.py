"""Shared helpers of the test suite: tiny demos, tiny custom envs, a random reward, and
one small end-to-end fit shared by the whole session (so the e2e tests do not refit)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence

os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from imitation.data.types import TrajectoryWithRew

from s3rr_gym import (
    AIRLConfig,
    LearnedReward,
    PPOConfig,
    RegressionConfig,
    RolloutConfig,
    S3RRResult,
    S3RRRewardLearner,
)
from s3rr_gym.degraders.noise import NoiseDegrader

# The tests use tiny nets on a small, shared CPU: torch's intra-op threads only add
# contention there (measured: the same regression took 18 s with 2 threads under load,
# 1.3 s with 1). Results do not depend on the thread count.
th.set_num_threads(1)

# --------------------------------------------------------------------------------------
# Tiny custom envs, registered once for the session.


class DictObsEnv(gym.Env):
    """A Box-action env with a Dict observation space (unsupported by s3rr_gym)."""

    def __init__(self):
        self.observation_space = gym.spaces.Dict({"pos": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return {"pos": np.zeros(2, np.float32)}, {}

    def step(self, action):
        return {"pos": np.zeros(2, np.float32)}, 0.0, False, False, {}


class TupleObsEnv(gym.Env):
    """A Box-action env with a Tuple observation space (unsupported by s3rr_gym)."""

    def __init__(self):
        self.observation_space = gym.spaces.Tuple(
            (gym.spaces.Box(-1.0, 1.0, (2,), np.float32), gym.spaces.Box(-1.0, 1.0, (1,), np.float32))
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return (np.zeros(2, np.float32), np.zeros(1, np.float32)), {}

    def step(self, action):
        return (np.zeros(2, np.float32), np.zeros(1, np.float32)), 0.0, False, False, {}


class DiscreteActionEnv(gym.Env):
    """A Box-observation env with a Discrete action space (unsupported by s3rr_gym)."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, False, False, {}


class CountdownEnv(gym.Env):
    """Terminates after ``3 + seed % 4`` steps (so episodes of one batch differ in length).

    The observation is (steps left, last action[0]); the true reward is
    ``action[0] + 10 * t`` (t = step index), so rewards can be checked exactly. The
    action box is 2-d and asymmetric, to catch code that assumes [-1, 1].
    """

    def __init__(self):
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(
            np.array([-1.0, 2.0], np.float32), np.array([1.0, 5.0], np.float32), dtype=np.float32
        )
        self._left, self._t = 0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._left = 3 + (int(seed) % 4 if seed is not None else 0)
        self._t = 0
        return np.array([self._left, 0.0], np.float32), {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        reward = float(action[0]) + 10.0 * self._t
        self._left -= 1
        self._t += 1
        obs = np.array([self._left, action[0]], np.float32)
        return obs, reward, self._left <= 0, False, {}


TEST_ENVS = {
    "S3RRTestDictObs-v0": DictObsEnv,
    "S3RRTestTupleObs-v0": TupleObsEnv,
    "S3RRTestDiscreteAct-v0": DiscreteActionEnv,
    "S3RRTestCountdown-v0": CountdownEnv,
}
for _id, _cls in TEST_ENVS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_cls, max_episode_steps=50)


# --------------------------------------------------------------------------------------
# Demos and rewards.


def random_demos(
    env_id: str, n: int, *, seed: int, max_steps: Optional[int] = None, **env_kwargs: Any
) -> List[TrajectoryWithRew]:
    """``n`` episodes of uniform random actions (true rewards kept)."""
    env = gym.make(env_id, **env_kwargs)
    env.action_space.seed(seed)
    out = []
    for i in range(n):
        o, _ = env.reset(seed=seed + i)
        obs, acts, rews = [o], [], []
        terminal = False
        while True:
            a = env.action_space.sample()
            o, r, term, trunc, _ = env.step(a)
            obs.append(o)
            acts.append(a)
            rews.append(r)
            if term or trunc or (max_steps is not None and len(acts) >= max_steps):
                terminal = bool(term)
                break
        out.append(
            TrajectoryWithRew(
                obs=np.asarray(obs, np.float32), acts=np.asarray(acts, np.float32), infos=None,
                terminal=terminal, rews=np.asarray(rews, np.float32),
            )
        )
    env.close()
    return out


def make_reward(
    observation_space: gym.Space,
    action_space: gym.Space,
    *,
    use_actions: bool = False,
    seed: int = 0,
    hidden_sizes: Sequence[int] = (16, 16),
    ensemble_size: int = 2,
    std: float = 0.5,
    env_id: Optional[str] = "test",
) -> LearnedReward:
    """A LearnedReward with random, non-trivial weights and input standardisation, so
    its output changes visibly with every input (a zero-initialised net would make
    equality tests vacuous)."""
    reward = LearnedReward(
        observation_space, action_space, hidden_sizes=hidden_sizes, ensemble_size=ensemble_size,
        use_actions=use_actions, env_id=env_id,
    )
    gen = th.Generator().manual_seed(seed)
    with th.no_grad():
        for p in reward.members.parameters():
            p.copy_(th.randn(p.shape, generator=gen) * std)
        reward.input_mean.copy_(th.randn(reward.in_size, generator=gen) * 0.1)
        reward.input_std.copy_(0.5 + th.rand(reward.in_size, generator=gen))
    return reward.eval()


@pytest.fixture
def reward_factory() -> Callable[..., LearnedReward]:
    return make_reward


@pytest.fixture
def demo_factory() -> Callable[..., List[TrajectoryWithRew]]:
    return random_demos


# --------------------------------------------------------------------------------------
# One tiny fit for the whole session.

TINY_ENV = "Pendulum-v1"
TINY_LEVELS = (0.0, 0.33, 0.66, 1.0)
TINY_ROLLOUTS = 2


def tiny_learner(seed: int, **overrides: Any) -> S3RRRewardLearner:
    """A learner with a budget of a few seconds on Pendulum-v1."""
    kwargs: dict = dict(
        seed=seed,
        progress=False,
        airl=AIRLConfig(
            total_timesteps=256, n_envs=2, demo_batch_size=64, n_disc_updates_per_round=2,
            ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=1, net_arch=(16, 16)),
            reward_hid_sizes=(16,), potential_hid_sizes=(16,),
        ),
        rollout=RolloutConfig(rollouts_per_level=TINY_ROLLOUTS),
        regression=RegressionConfig(
            hidden_sizes=(16, 16), ensemble_size=2, iterations=30, n_snippets=200,
            snippet_min_length=10, snippet_max_length=60,
            # larger init and step than SSRR's (0.001, 1e-4): in 30 iterations the
            # reward must vary with the state, or reward checks downstream are vacuous
            init_std=0.1, learning_rate=3e-3, l2=1e-3,
        ),
    )
    kwargs.update(overrides)
    return S3RRRewardLearner(**kwargs)


@dataclass(frozen=True)
class TinyFit:
    result: S3RRResult
    demos: List[TrajectoryWithRew]
    env_id: str
    levels: Sequence[float]
    seed: int


@pytest.fixture(scope="session")
def tiny_demos() -> List[TrajectoryWithRew]:
    return random_demos(TINY_ENV, 2, seed=100)


@pytest.fixture(scope="session")
def tiny_fit(tiny_demos) -> TinyFit:
    """``fit`` on Pendulum-v1 with the noise degrader at 4 levels (seed 0)."""
    result = tiny_learner(0).fit(tiny_demos, TINY_ENV, degrader=NoiseDegrader(levels=TINY_LEVELS))
    return TinyFit(result=result, demos=tiny_demos, env_id=TINY_ENV, levels=TINY_LEVELS, seed=0)
