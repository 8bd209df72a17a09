"""Suboptimal demos from a partly trained SB3 agent or a checkpoint (s3rr_gym.demos)."""

from __future__ import annotations

import logging

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from s3rr_gym import ArtifactError, ConfigError, SpaceMismatchError, UnknownEnvironmentError
from s3rr_gym.agents import MUJOCO_PPO, detect_algo, load_agent, ppo_hyperparams, vecnormalize_path
from s3rr_gym.agents.training import _Checkpoints as _TargetReturn
from s3rr_gym.demos import make_demos, save_demos
from s3rr_gym.demos.formats import load_npz

TINY_PPO = {"n_steps": 64, "n_envs": 2, "batch_size": 64, "n_epochs": 1, "use_sde": False,
            "policy_kwargs": {"net_arch": [16]}}


def test_hyperparams_follow_rl_zoo():
    hp = ppo_hyperparams("HalfCheetah-v4")
    assert hp["normalize"] is True and hp["n_steps"] == MUJOCO_PPO["n_steps"]
    assert hp["policy_kwargs"]["log_std_init"] == -2
    assert ppo_hyperparams("Pendulum-v1")["gamma"] == 0.9
    assert ppo_hyperparams("MountainCarContinuous-v0") == {"normalize": False, "n_envs": 1}
    merged = ppo_hyperparams("HalfCheetah-v4", {"n_steps": 128, "policy_kwargs": {"net_arch": [8]}})
    assert merged["n_steps"] == 128
    assert merged["policy_kwargs"]["net_arch"] == [8] and merged["policy_kwargs"]["ortho_init"] is False
    with pytest.raises(UnknownEnvironmentError):
        ppo_hyperparams("NoSuchEnv-v9")


def test_target_callback_stops_at_the_target_and_keeps_the_closest_snapshot():
    returns = iter([-10.0, -5.0, 3.0, 8.0, 100.0])
    cb = _TargetReturn(lambda: next(returns), every=10, target=4.0, snapshot=lambda: cb.num_timesteps)
    steps = []
    for step in (0, 10, 20, 30):
        cb.num_timesteps = step
        steps.append(cb.check())
    # keeps going below the target, stops at the first evaluation at or above it
    assert steps == [True, True, True, False] and cb.reached
    gap, best_step, snap = cb.best
    assert (best_step, snap, gap) == (20, 20, 1.0)  # 3 is closer to 4 than 8 is


def test_untrained_policy_above_a_low_target_is_used_without_training():
    demos = make_demos("Pendulum-v1", target_return=-1e9, n_episodes=3, seed=0, hyperparams=TINY_PPO,
                       max_episode_steps=30, progress=False)
    info = demos.info
    assert info["reached"] is True and info["timesteps_trained"] == 0
    assert len(demos.trajectories) == 3 and info["episode_lengths"] == [30, 30, 30]
    assert info["return_mean"] == pytest.approx(float(np.mean(demos.returns)))
    # reproducible from the seed, different for another seed
    again = make_demos("Pendulum-v1", target_return=-1e9, n_episodes=3, seed=0, hyperparams=TINY_PPO,
                       max_episode_steps=30, progress=False)
    np.testing.assert_array_equal(again.trajectories[0].acts, demos.trajectories[0].acts)
    other = make_demos("Pendulum-v1", target_return=-1e9, n_episodes=3, seed=1, hyperparams=TINY_PPO,
                       max_episode_steps=30, progress=False)
    assert not np.array_equal(other.trajectories[0].acts, demos.trajectories[0].acts)


def test_unreached_target_uses_the_closest_snapshot_and_warns(caplog, tmp_path):
    with caplog.at_level(logging.WARNING, logger="s3rr_gym"):
        demos = make_demos("Pendulum-v1", target_return=1e6, n_episodes=2, seed=0, hyperparams=TINY_PPO,
                           max_timesteps=256, eval_every=128, eval_episodes=1, max_episode_steps=30,
                           progress=False)
    info = demos.info
    assert info["reached"] is False
    evals = info["evaluations"]
    assert [e["timesteps"] for e in evals] == [0, 128, 256]
    best = max(evals, key=lambda e: e["mean_return"])  # closest to an unreachable high target
    assert info["chosen_timesteps"] == best["timesteps"]
    assert any("not reached" in r.message for r in caplog.records)
    out = save_demos(tmp_path / "d.npz", demos)
    back = load_npz(out)
    np.testing.assert_array_equal(back[1].rews, demos.trajectories[1].rews)
    with np.load(out) as f:
        np.testing.assert_allclose(f["returns"], demos.returns)
        assert '"reached": false' in str(f["info_json"])


def test_checkpoint_with_vecnormalize_acts_like_sb3(tmp_path):
    """An agent trained on VecNormalize'd observations, saved and rolled out from its
    checkpoint, acts on raw observations exactly as SB3's own VecNormalize would feed it."""
    hp = {**TINY_PPO, "normalize": True}
    make_demos("Pendulum-v1", target_return=1e6, n_episodes=1, seed=0, hyperparams=hp, max_timesteps=128,
               eval_every=10_000, eval_episodes=1, max_episode_steps=20, progress=False,
               save_agent=tmp_path / "agent.zip")
    stats = vecnormalize_path(tmp_path / "agent.zip")
    assert stats is not None and stats.name == "agent.vecnormalize.npz"
    demos = make_demos("Pendulum-v1", checkpoint=tmp_path / "agent.zip", n_episodes=2, seed=3,
                       deterministic=True, max_episode_steps=20, progress=False)
    assert demos.info["source"] == "checkpoint" and demos.info["algo"] == "ppo"
    model = PPO.load(tmp_path / "agent.zip", device="cpu")
    vn = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), training=False)
    with np.load(stats, allow_pickle=False) as z:  # the statistics as plain arrays, no pickle
        vn.obs_rms.mean, vn.obs_rms.var = z["obs_mean"], z["obs_var"]
        vn.clip_obs, vn.epsilon = float(z["clip_obs"]), float(z["epsilon"])
    assert not np.allclose(vn.obs_rms.mean, 0.0)  # real statistics, so the check below means something
    traj = demos.trajectories[0]
    expected, _ = model.predict(vn.normalize_obs(traj.obs[:-1]), deterministic=True)
    np.testing.assert_allclose(traj.acts, expected, rtol=1e-5, atol=1e-6)


def test_detect_algo_and_bad_checkpoints(tmp_path):
    th.manual_seed(0)
    sac = SAC("MlpPolicy", "Pendulum-v1", buffer_size=10, policy_kwargs={"net_arch": [8]}, device="cpu")
    sac.save(tmp_path / "sac.zip")
    assert detect_algo(tmp_path / "sac.zip") == "sac"
    model, vecnorm = load_agent(tmp_path / "sac.zip")
    assert isinstance(model, SAC) and vecnorm is None
    (tmp_path / "broken.zip").write_bytes(b"PK not really")
    with pytest.raises(ArtifactError, match="broken.zip"):
        make_demos("Pendulum-v1", checkpoint=tmp_path / "broken.zip", progress=False)
    with pytest.raises(ArtifactError, match="no agent checkpoint"):
        make_demos("Pendulum-v1", checkpoint=tmp_path / "absent.zip", progress=False)
    with pytest.raises(SpaceMismatchError, match="shape"):  # a Pendulum agent on a 2-d env
        make_demos("MountainCarContinuous-v0", checkpoint=tmp_path / "sac.zip", progress=False)


@pytest.mark.parametrize("kwargs, match", [
    ({}, "target_return"),
    ({"target_return": 0.0, "n_episodes": 0}, "n_episodes"),
    ({"target_return": float("nan")}, "finite"),
    ({"target_return": 0.0, "max_timesteps": -5}, "max_timesteps"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        make_demos("Pendulum-v1", progress=False, **kwargs)
