"""A third-party degrader found by name through the entry point of its own package
(``examples/plugin_degrader``; CI runs ``pip install ./examples/plugin_degrader``)."""

from __future__ import annotations

import numpy as np
import pytest
from demo_helpers import make_demos

import s3rr_gym.degraders as degraders
from s3rr_gym import AIRLConfig, PPOConfig, RegressionConfig, RolloutConfig, S3RRRewardLearner

plugin = pytest.importorskip(
    "s3rr_plugin_example",
    reason="the example plugin is not installed; run `pip install ./examples/plugin_degrader`",
)


def _demos(n: int, length: int):
    return make_demos([length] * n)


def test_the_plugin_is_registered_through_its_entry_point():
    assert "action_scale" in degraders.available()
    assert degraders.describe()["action_scale"].startswith("example plugin")
    assert isinstance(degraders.get("action_scale"), plugin.ActionScaleDegrader)


def test_fit_with_the_plugin_by_name():
    learner = S3RRRewardLearner(
        seed=0, progress=False,
        airl=AIRLConfig(
            total_timesteps=128, n_envs=2, demo_batch_size=32, n_disc_updates_per_round=1,
            ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=1, net_arch=(8,)),
            reward_hid_sizes=(8,), potential_hid_sizes=(8,),
        ),
        rollout=RolloutConfig(rollouts_per_level=2, max_episode_steps=20),
        regression=RegressionConfig(hidden_sizes=(8,), ensemble_size=1, iterations=5, n_snippets=40,
                                    snippet_min_length=5, snippet_max_length=20),
    )
    result = learner.fit(_demos(2, 20), "Pendulum-v1", degrader="action_scale")
    assert result.diagnostics["degrader"] == "action_scale"
    assert result.dataset.levels == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert {d.source for d in result.dataset} == {"action_scale"}
    # the plugin really ran: at eta = 1 every action is the box centre (0 for Pendulum),
    # at eta = 0 the stochastic AIRL policy acts
    assert all(np.all(d.trajectory.acts == 0.0) for d in result.dataset.at(1.0))
    assert any(np.any(d.trajectory.acts != 0.0) for d in result.dataset.at(0.0))
