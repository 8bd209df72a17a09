"""s3rr_gym.agents: one PPO loop with snapshots / target, agents on a learned reward,
their evaluation on the true reward, and agent files."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from s3rr_gym import ArtifactError, ConfigError
from s3rr_gym.agents import (
    ObsNormalizer,
    evaluate_agent,
    load_agent,
    save_agent,
    train_on_reward,
    train_ppo,
)

ROOT = Path(__file__).resolve().parent.parent
ENV = "Pendulum-v1"
# 2 envs x 32 steps: one PPO update every 64 env steps
TINY = {"n_steps": 32, "n_envs": 2, "batch_size": 64, "n_epochs": 1, "use_sde": False,
        "policy_kwargs": {"net_arch": [16]}}


def _states_equal(a, b) -> bool:
    return all(th.equal(a[k], b[k]) for k in a)


def test_snapshots_follow_the_schedule_and_hold_the_updated_policy():
    agent = train_ppo(ENV, 192, seed=0, hyperparams={**TINY, "normalize": True}, checkpoint_every=64,
                      eval_episodes=1, max_episode_steps=20)
    assert [s.timesteps for s in agent.snapshots] == [0, 64, 128, 192] and agent.timesteps == 192
    assert [e["timesteps"] for e in agent.evaluations] == [0, 64, 128, 192]
    assert all(len(s.eval_returns) == 1 for s in agent.snapshots)
    # each snapshot is taken after the update that used its steps: all differ
    for a, b in zip(agent.snapshots, agent.snapshots[1:]):
        assert not _states_equal(a.policy_state, b.policy_state)
    assert _states_equal(agent.snapshots[-1].policy_state, agent.model.policy.state_dict())
    assert agent.reached is None  # no target
    # explicit steps, no evaluation; the stats of VecNormalize travel with each snapshot
    again = train_ppo(ENV, 128, seed=0, hyperparams={**TINY, "normalize": True}, checkpoint_steps=[0, 128])
    assert [s.timesteps for s in again.snapshots] == [0, 128] and not again.snapshots[0].eval_returns
    assert np.allclose(again.snapshots[0].obs_mean, 0) and not np.allclose(again.snapshots[1].obs_mean, 0)


def test_a_snapshot_acts_like_the_model_loaded_with_it():
    agent = train_ppo(ENV, 128, seed=1, hyperparams={**TINY, "normalize": True}, checkpoint_steps=[64, 128])
    first = agent.snapshots[0]
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 3)).astype(np.float32)
    act_first = agent.act(first, deterministic=True)(obs)
    act_last = agent.act(deterministic=True)(obs)
    assert not np.allclose(act_first, act_last)
    agent.use(first)
    np.testing.assert_allclose(agent.act(deterministic=True)(obs), act_first, rtol=1e-6, atol=1e-6)
    # the numpy normaliser is VecNormalize's own
    norm = ObsNormalizer(agent.vecnorm)
    np.testing.assert_allclose(norm(obs), agent.vecnorm.normalize_obs(obs), rtol=1e-5, atol=1e-6)


def test_stop_at_target_and_bad_arguments():
    agent = train_ppo(ENV, 10_000, seed=0, hyperparams=TINY, checkpoint_every=64, eval_episodes=1,
                      max_episode_steps=10, target_return=-1e9)
    assert agent.reached is True and agent.timesteps == 0 and len(agent.snapshots) == 1
    for kwargs, match in (({"target_return": 0.0}, "eval_episodes"), ({"checkpoint_every": 0}, "checkpoint_every"),
                          ({"n_envs": 0}, "n_envs"), ({"target_return": float("inf"), "eval_episodes": 1,
                                                       "checkpoint_every": 8}, "finite")):
        with pytest.raises(ConfigError, match=match):
            train_ppo(ENV, 64, hyperparams=TINY, **kwargs)
    with pytest.raises(ConfigError, match="algo"):
        train_on_reward(None, ENV, 64, algo="dqn")


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_train_on_a_learned_reward_and_evaluate_on_the_true_one(algo, reward_factory):
    env = gym.make(ENV)
    reward = reward_factory(env.observation_space, env.action_space, seed=3, env_id=ENV)
    hp = TINY if algo == "ppo" else {"learning_starts": 16, "batch_size": 16, "policy_kwargs": {"net_arch": [8]}}
    agent = train_on_reward(reward, ENV, 64, algo=algo, seed=0, hyperparams=hp, env_kwargs={"max_episode_steps": 15})
    assert agent.timesteps >= 64
    ev = evaluate_agent(agent, ENV, n_episodes=2, seed=7, env_kwargs={"max_episode_steps": 15}, reward=reward)
    act = agent.act(deterministic=True)
    for i, ep in enumerate(ev["episodes"]):  # replay on the raw env: same true and learned returns
        raw = gym.make(ENV, max_episode_steps=15)
        obs, _ = raw.reset(seed=7 + i)
        true, learned, done = 0.0, 0.0, False
        while not done:
            obs, r, term, trunc, _ = raw.step(act(obs[None])[0])
            true += float(r)
            learned += float(reward.predict(None, None, obs[None])[0])
            done = term or trunc
        assert ep["length"] == 15
        assert ep["true_return"] == pytest.approx(true, rel=1e-6)
        assert ep["learned_return"] == pytest.approx(learned, rel=1e-5)
    assert ev["true_return_mean"] == pytest.approx(np.mean([e["true_return"] for e in ev["episodes"]]))


def test_agent_files_refuse_overwrite_and_drop_stale_statistics(tmp_path):
    normed = train_ppo(ENV, 0, hyperparams={**TINY, "normalize": True})
    plain = train_ppo(ENV, 0, hyperparams=TINY)
    path = normed.save(tmp_path / "agent")
    assert path.name == "agent.zip" and (tmp_path / "agent.vecnormalize.npz").is_file()
    with pytest.raises(ArtifactError, match="overwrite=True"):
        plain.save(path)
    save_agent(plain.model, None, path, overwrite=True)
    assert not (tmp_path / "agent.vecnormalize.npz").exists()  # not the old agent's statistics
    model, vecnorm = load_agent(path)
    assert isinstance(model, PPO) and vecnorm is None
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


def _phase1_or_agents(path: Path) -> bool:
    return "agents" in path.parts or path.name.startswith("airl") or "phase1" in path.parts


def test_one_ppo_loop_in_the_package_and_the_benchmarks():
    """PPO on a true or learned reward is built in s3rr_gym/agents/ only (the four
    copies are gone; AIRL's generator is built by phase 1 with its own settings)."""
    # the overhead benchmark times SB3's own PPO at SB3's defaults: what a user without the
    # package's settings runs, on the raw env and on the learned-reward env
    allowed = {"benchmarks/overhead.py"}
    hits = []
    for folder in ("s3rr_gym", "benchmarks"):
        for path in (ROOT / folder).rglob("*.py"):
            text = "\n".join(ln for ln in path.read_text().splitlines() if ">>>" not in ln)
            if re.search(r"\bPPO\(\s*[\"']MlpPolicy", text) and not _phase1_or_agents(path):
                hits.append(str(path.relative_to(ROOT)))
    assert sorted(set(hits) - allowed) == []
