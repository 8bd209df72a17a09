"""rl-zoo3 for real: ``python -m rl_zoo3.train`` trains PPO on a learned reward through its
``env_wrapper`` hyperparameter (s3rr_gym.wrappers.rl_zoo_wrapper), as the example's YAML does.

Slow (rl-zoo's start-up and a short PPO run): run by CI's modern lane as its own step
(``pytest -m slow tests/test_rl_zoo.py``). rl-zoo3 2.9 needs today's stack (docs/install.md);
without rl_zoo3 installed the test is skipped, unless S3RR_REQUIRE_RL_ZOO=1 (set by CI), which
turns the missing package into a failure.
"""

from __future__ import annotations

import importlib.util
import os
import sys

import gymnasium as gym
import numpy as np
import pytest
import yaml

from s3rr_gym import wrappers
from s3rr_gym.reward import LearnedReward

pytestmark = pytest.mark.slow


def _require_rl_zoo():
    if importlib.util.find_spec("rl_zoo3") is None:
        if os.environ.get("S3RR_REQUIRE_RL_ZOO", "") not in ("", "0"):
            pytest.fail("rl_zoo3 is not installed but S3RR_REQUIRE_RL_ZOO is set")
        pytest.skip("rl_zoo3 is not installed (pip install -e '.[zoo]', today's stack: docs/install.md)")


def test_rl_zoo_trains_ppo_on_a_learned_reward(tmp_path, monkeypatch):
    _require_rl_zoo()
    from rl_zoo3.train import train

    base = gym.make("Pendulum-v1")
    reward = LearnedReward(base.observation_space, base.action_space, env_id="Pendulum-v1",
                            hidden_sizes=(16,), ensemble_size=1)
    reward_path = reward.save(tmp_path / "reward")
    n_steps = 256
    conf = tmp_path / "hyperparams.yml"
    conf.write_text(yaml.safe_dump({"Pendulum-v1": {
        "n_timesteps": n_steps, "policy": "MlpPolicy", "n_envs": 1, "n_steps": 128, "batch_size": 64,
        "n_epochs": 1, "policy_kwargs": "dict(net_arch=[16])",
        "env_wrapper": [{"s3rr_gym.wrappers.rl_zoo_wrapper": {"reward_path": str(reward_path)}}],
    }}))

    # count the steps taken through the learned reward (rl-zoo imports the wrapper by its
    # dotted path, i.e. this very module), and check the reward the agent sees is the learned one
    seen = {"steps": 0, "differs": 0}
    step = wrappers.LearnedRewardWrapper.step

    def counting_step(self, action):
        out = step(self, action)
        seen["steps"] += 1
        seen["differs"] += int(not np.isclose(out[1], out[4]["original_reward"]))
        return out

    monkeypatch.setattr(wrappers.LearnedRewardWrapper, "step", counting_step)
    log = tmp_path / "logs"
    monkeypatch.setattr(sys, "argv", [
        "rl_zoo3.train", "--algo", "ppo", "--env", "Pendulum-v1", "-conf", str(conf), "-f", str(log),
        "--seed", "0", "--eval-freq", "-1", "--device", "cpu", "--verbose", "0", "--log-interval", "-1",
    ])
    train()

    assert seen["steps"] >= n_steps, seen
    assert seen["differs"] > 0.9 * seen["steps"], seen  # the agent learned from the learned reward
    models = list(log.glob("ppo/Pendulum-v1_*/Pendulum-v1.zip"))
    assert models, sorted(str(p.relative_to(log)) for p in log.rglob("*"))
    saved_conf = next(log.glob("ppo/Pendulum-v1_*/Pendulum-v1/config.yml")).read_text()
    assert "s3rr_gym.wrappers.rl_zoo_wrapper" in saved_conf
