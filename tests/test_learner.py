"""End to end: fit on a small env with a tiny budget, train SB3 PPO on the learned
reward, determinism, and the caller's global RNG state."""

from __future__ import annotations

import dataclasses
import json
import random

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import TINY_ROLLOUTS, tiny_learner
from imitation.data.types import TrajectoryWithRew
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from s3rr_gym import (
    ConfigError,
    DegradationDataset,
    LearnedReward,
    LearnedRewardVecWrapper,
    LearnedRewardWrapper,
    RolloutConfig,
    S3RRResult,
)
from s3rr_gym.degraders.noise import NoiseDegrader
from s3rr_gym.phase2.curve import SigmoidCurve


def test_result_dataset(tiny_fit):
    result, levels = tiny_fit.result, tiny_fit.levels
    ds = result.dataset
    assert isinstance(result, S3RRResult) and isinstance(ds, DegradationDataset)
    assert ds.levels == tuple(levels)
    assert len(ds) == len(levels) * TINY_ROLLOUTS
    act_space = gym.make(tiny_fit.env_id).action_space
    for d in ds:
        assert len(ds.at(d.eta)) == TINY_ROLLOUTS
        assert d.source == "noise"
        t = d.trajectory
        assert isinstance(t, TrajectoryWithRew)
        # full episodes of the env's horizon (Pendulum: 200 steps)
        assert t.obs.shape == (201, 3) and t.acts.shape == (200, 1) and t.rews.shape == (200,)
        assert np.all(t.acts >= act_space.low) and np.all(t.acts <= act_space.high)
        assert d.true_return == pytest.approx(float(np.sum(t.rews, dtype=np.float64)), rel=1e-6)
        assert np.isfinite(d.reference_return)
        # the reference return is the initial AIRL reward's sum over the trajectory
        assert d.reference_return == pytest.approx(result.reference_reward.trajectory_return(t), rel=1e-6)
    # scored by g(s), not by the env's reward
    ref = np.array([d.reference_return for d in ds])
    true = np.array([d.true_return for d in ds])
    assert not np.allclose(ref, true, rtol=0.01)
    # different levels / rollouts are different episodes
    assert len({d.trajectory.obs[0].tobytes() for d in ds}) > 1


def test_result_curve(tiny_fit):
    result = tiny_fit.result
    curve = result.curve
    assert isinstance(curve, SigmoidCurve)
    levels, means = result.dataset.level_means("reference")
    np.testing.assert_allclose(curve.levels, levels)
    np.testing.assert_allclose(curve.means, means, rtol=1e-9)
    assert isinstance(curve.degenerate, bool)
    assert bool(curve.reason) == curve.degenerate
    assert result.diagnostics["curve"]["degenerate"] == curve.degenerate
    # normalised units: the fitted points span [0, 1]
    y = (np.asarray(curve.means) - curve.offset) / curve.scale
    assert y.min() == pytest.approx(0.0) and y.max() == pytest.approx(1.0)


def test_result_diagnostics(tiny_fit):
    result = tiny_fit.result
    diag = result.diagnostics
    timings = diag["timings"]
    for key in ("degradation_s", "curve_s", "regression_s", "total_s"):
        assert timings[key] > 0.0
    assert timings["total_s"] >= timings["degradation_s"] + timings["curve_s"] + timings["regression_s"]
    assert diag["env_id"] == tiny_fit.env_id and diag["degrader"] == "noise" and diag["seed"] == 0
    assert diag["degrader_config"]["levels"] == list(tiny_fit.levels)
    # the one shared AIRL run: 256 generator steps = 2 rounds of 64 steps x 2 envs
    assert diag["shared_airl"]["timesteps"] == 256 and diag["shared_airl"]["rounds"] == 2
    assert diag["shared_airl"]["n_demos"] == len(tiny_fit.demos)
    assert diag["shared_airl"]["demo_batch_size"] == 64
    per_level = diag["levels"]
    assert [lv["eta"] for lv in per_level] == list(tiny_fit.levels)
    for lv in per_level:
        at = result.dataset.at(lv["eta"])
        assert lv["reference_return_mean"] == pytest.approx(np.mean([d.reference_return for d in at]), rel=1e-6)
        assert lv["true_return_mean"] == pytest.approx(np.mean([d.true_return for d in at]), rel=1e-6)
        assert lv["params"]["epsilon"] == lv["eta"]
    members = diag["regression"]["members"]
    assert len(members) == 2 and all(m["iterations"] == 30 for m in members)
    assert diag["config"]["regression"]["iterations"] == 30
    json.dumps(diag, default=float)  # plain data


def test_result_reward_and_immutability(tiny_fit):
    result = tiny_fit.result
    reward = result.reward_net
    env = gym.make(tiny_fit.env_id)
    assert isinstance(reward, LearnedReward) and not reward.training
    assert reward.observation_space.shape == env.observation_space.shape
    assert reward.action_space.shape == env.action_space.shape
    assert reward.ensemble_size == 2 and reward.hidden_sizes == (16, 16) and not reward.use_actions
    assert reward.env_id == tiny_fit.env_id
    # the learned per-step reward varies with the state (else the checks of the PPO
    # tests below, which compare it on the right vs a wrong observation, are vacuous)
    x = np.concatenate([d.trajectory.obs for d in result.dataset])
    per_step = reward.predict(None, None, x)
    assert np.std(per_step) > 1e-3 * np.abs(per_step).mean()
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.curve = None  # type: ignore[misc]


def test_result_save_and_load(tiny_fit, tmp_path):
    result = tiny_fit.result
    folder = result.save(tmp_path / "run")
    for name in ("reward/reward.json", "reward/reward.safetensors", "curve.json", "diagnostics.json", "dataset.npz"):
        assert (folder / name).is_file(), name
    loaded = LearnedReward.load(folder)
    x = np.concatenate([d.trajectory.obs for d in result.dataset])
    np.testing.assert_array_equal(loaded.predict(x, None, x), result.reward_net.predict(x, None, x))
    assert SigmoidCurve.from_dict(json.loads((folder / "curve.json").read_text())) == result.curve
    with np.load(folder / "dataset.npz") as z:
        np.testing.assert_array_equal(z["eta"], [d.eta for d in result.dataset])
        np.testing.assert_allclose(z["reference_return"], [d.reference_return for d in result.dataset])
        np.testing.assert_array_equal(z["obs_0"], result.dataset[0].trajectory.obs)
    assert json.loads((folder / "diagnostics.json").read_text())["degrader"] == "noise"


# ------------------------------------------------------------------------------ SB3 PPO


def _pendulum_true_reward(prev_obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Pendulum-v1's reward from the observation before the step and the action."""
    th_ = np.arctan2(prev_obs[:, 1], prev_obs[:, 0])
    u = np.clip(action[:, 0], -2.0, 2.0)
    return -(th_ ** 2 + 0.1 * prev_obs[:, 2] ** 2 + 0.001 * u ** 2)


class _CheckRewards(BaseCallback):
    """Checks every reward PPO receives against reward.predict on the step's next
    observation (the terminal one at an auto-reset), and the true reward in info."""

    def __init__(self, reward: LearnedReward):
        super().__init__()
        self.reward = reward
        self.steps = self.resets = 0

    def _on_step(self) -> bool:
        loc = self.locals
        new_obs, rewards, dones, infos = loc["new_obs"], loc["rewards"], loc["dones"], loc["infos"]
        next_obs = np.array(new_obs, copy=True)
        for i in np.flatnonzero(dones):
            next_obs[i] = infos[i]["terminal_observation"]
            self.resets += 1
        # relative only: the learned rewards here are O(0.01), so an absolute slack
        # would hide a reward computed on the wrong observation
        np.testing.assert_allclose(rewards, self.reward.predict(None, None, next_obs), rtol=1e-5, atol=0)
        true = np.array([info["original_reward"] for info in infos])
        np.testing.assert_allclose(true, _pendulum_true_reward(self.model._last_obs, loc["clipped_actions"]), rtol=1e-4, atol=1e-5)
        self.steps += 1
        return True


def _ppo(env, seed=0):
    return PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=2, seed=seed, device="cpu",
               policy_kwargs=dict(net_arch=[16]), verbose=0)


def _trained(model, steps, callback):
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(steps, callback=callback)
    after = model.policy.state_dict()
    return any(not th.equal(before[k], after[k]) for k in before)


def test_ppo_trains_on_the_gym_wrapper(tiny_fit):
    reward = tiny_fit.result.reward_net
    env = LearnedRewardWrapper(gym.make(tiny_fit.env_id), reward)
    model = _ppo(env)
    cb = _CheckRewards(reward)
    assert _trained(model, 256, cb)
    assert model.num_timesteps >= 256 and cb.steps == model.num_timesteps
    assert cb.resets == 1  # one Pendulum episode boundary (200 steps) inside 256 steps


def test_ppo_trains_on_the_vec_wrapper(tiny_fit):
    reward = tiny_fit.result.reward_net
    venv = make_vec_env(tiny_fit.env_id, n_envs=2, seed=0, env_kwargs={"max_episode_steps": 50})
    model = _ppo(LearnedRewardVecWrapper(venv, reward))
    cb = _CheckRewards(reward)
    assert _trained(model, 256, cb)
    assert model.num_timesteps >= 256
    assert cb.resets == 2 * (cb.steps // 50)  # auto-resets of both envs were checked


def test_halfcheetah_end_to_end(demo_factory):
    # a MuJoCo env: the same path with 17-d observations and 6-d actions
    demos = demo_factory("HalfCheetah-v4", 2, seed=0, max_steps=100)
    learner = tiny_learner(0, rollout=RolloutConfig(rollouts_per_level=2, max_episode_steps=100))
    result = learner.fit(demos, "HalfCheetah-v4", degrader=NoiseDegrader(levels=(0.0, 0.33, 0.66, 1.0)))
    assert result.dataset.levels == (0.0, 0.33, 0.66, 1.0)
    assert all(d.trajectory.obs.shape == (101, 17) and d.trajectory.acts.shape == (100, 6) for d in result.dataset)
    reward = result.reward_net
    assert reward.observation_space.shape == (17,) and reward.action_space.shape == (6,)
    env = LearnedRewardWrapper(gym.make("HalfCheetah-v4"), reward)
    env.reset(seed=0)
    env.action_space.seed(0)
    obs, r, _, _, info = env.step(env.action_space.sample())
    # float32 both ways, summed in another order: a reward near 0 differs in its last bits
    # (1.5e-5 relative at 1e-3 was seen), so the tolerance has an absolute floor
    assert r == pytest.approx(reward.predict(None, None, obs[None])[0], rel=1e-5, abs=1e-6)
    assert "original_reward" in info
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs=dict(net_arch=[16]))
    model.learn(128)
    assert model.num_timesteps >= 128


# ------------------------------------------------------------------------------ determinism


def _global_state():
    return random.getstate(), np.random.get_state()[1].copy(), th.get_rng_state().clone()


def _same_state(a, b) -> bool:
    return a[0] == b[0] and np.array_equal(a[1], b[1]) and th.equal(a[2], b[2])


@pytest.fixture(scope="module")
def refit(tiny_fit):
    """Fits with seed 0 again (under another global RNG state) and with seed 1,
    recording the global RNG states around each."""
    out = {}
    for name, seed, global_seed in (("same", tiny_fit.seed, 1234), ("other", tiny_fit.seed + 1, 1234)):
        random.seed(global_seed)
        np.random.seed(global_seed)
        th.manual_seed(global_seed)
        before = _global_state()
        result = tiny_learner(seed).fit(tiny_fit.demos, tiny_fit.env_id, degrader=NoiseDegrader(levels=tiny_fit.levels))
        out[name] = (result, before, _global_state())
    return out


def test_same_seed_gives_identical_weights(tiny_fit, refit):
    a, b = tiny_fit.result, refit["same"][0]
    sa, sb = a.reward_net.state_dict(), b.reward_net.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert th.equal(sa[k], sb[k]), k
    np.testing.assert_array_equal([d.reference_return for d in a.dataset], [d.reference_return for d in b.dataset])
    for da, db in zip(a.dataset, b.dataset):
        np.testing.assert_array_equal(da.trajectory.obs, db.trajectory.obs)
        np.testing.assert_array_equal(da.trajectory.acts, db.trajectory.acts)
    assert a.curve == b.curve


def test_different_seed_gives_different_weights(tiny_fit, refit):
    sa, sc = tiny_fit.result.reward_net.state_dict(), refit["other"][0].reward_net.state_dict()
    assert any(not th.equal(sa[k], sc[k]) for k in sa if k.startswith("members"))
    oa = [d.trajectory.obs for d in tiny_fit.result.dataset]
    oc = [d.trajectory.obs for d in refit["other"][0].dataset]
    assert not all(np.array_equal(x, y) for x, y in zip(oa, oc))


def test_fit_leaves_the_global_rng_state_alone(refit):
    for name, (_, before, after) in refit.items():
        assert _same_state(before, after), name


# ------------------------------------------------------------------------------ settings


def test_learner_shortcuts_and_bad_settings():
    learner = tiny_learner(0, airl_timesteps=512, rollouts_per_level=3, regression_iterations=7)
    assert learner.airl.total_timesteps == 512 and learner.airl.n_envs == 2  # the rest kept
    assert learner.rollout.rollouts_per_level == 3 and learner.regression.iterations == 7
    assert learner.regression.hidden_sizes == (16, 16)
    for bad in ("0", 1.5, True, None):
        with pytest.raises(ConfigError, match="seed must be an int"):
            tiny_learner(bad)
    with pytest.raises(ConfigError, match="less than one AIRL round"):
        tiny_learner(0, airl_timesteps=100)  # one round is 64 steps x 2 envs


def test_use_demos_passes_the_demos_to_phase_3(tiny_fit):
    base = tiny_learner(0)
    learner = tiny_learner(0, regression=dataclasses.replace(base.regression, use_demos=True, demo_margin=0.25))
    result = learner.fit(tiny_fit.demos, tiny_fit.env_id, degrader=NoiseDegrader(levels=tiny_fit.levels))
    members = result.diagnostics["regression"]["members"]
    assert [m["n_demos"] for m in members] == [len(tiny_fit.demos)] * len(members)
    assert members[0]["demo_eta"] < min(tiny_fit.levels)
    # use_demos=False leaves them out
    off = tiny_learner(0, regression=dataclasses.replace(base.regression, use_demos=False))
    result = off.fit(tiny_fit.demos, tiny_fit.env_id, degrader=NoiseDegrader(levels=tiny_fit.levels))
    assert all(m["n_demos"] == 0 for m in result.diagnostics["regression"]["members"])


# ------------------------------------------------------------------------------ phases 2-3 alone


def test_fit_reward_on_a_fits_dataset_gives_the_fits_reward(tiny_fit):
    """fit_reward is fit's own phases 2-3: the same dataset, settings and seed give the
    same weights and curve, and a changed phase-3 setting gives another reward."""
    learner = tiny_learner(tiny_fit.seed)
    again = learner.fit_reward(tiny_fit.result.dataset, tiny_fit.env_id, demos=tiny_fit.demos)
    sa, sb = tiny_fit.result.reward_net.state_dict(), again.reward_net.state_dict()
    assert sa.keys() == sb.keys() and all(th.equal(sa[k], sb[k]) for k in sa)
    assert again.curve == tiny_fit.result.curve
    assert set(again.timings) == {"curve_s", "regression_s"}
    longer = tiny_learner(tiny_fit.seed, regression_iterations=learner.regression.iterations + 5)
    other = longer.fit_reward(tiny_fit.result.dataset, tiny_fit.env_id, demos=tiny_fit.demos).reward_net.state_dict()
    assert any(not th.equal(sa[k], other[k]) for k in sa if k.startswith("members"))


def test_fit_reward_refuses_what_it_cannot_use(tiny_fit):
    learner = tiny_learner(0)
    with pytest.raises(ConfigError, match="dataset must be a DegradationDataset, got list"):
        learner.fit_reward(list(tiny_fit.result.dataset), tiny_fit.env_id, demos=tiny_fit.demos)
    assert learner.regression.use_demos
    with pytest.raises(ConfigError, match="needs the demos"):
        learner.fit_reward(tiny_fit.result.dataset, tiny_fit.env_id)


def test_fit_reward_checks_the_dataset_against_the_env(tiny_fit):
    from s3rr_gym import SpaceMismatchError
    from s3rr_gym.phase1.dataset import DegradedTrajectory

    d = tiny_fit.result.dataset[0]
    wide = dataclasses.replace(d.trajectory, obs=np.hstack([d.trajectory.obs, d.trajectory.obs]))
    bad = DegradationDataset([DegradedTrajectory(eta=d.eta, trajectory=wide, reference_return=d.reference_return)])
    with pytest.raises(SpaceMismatchError, match=r"dataset trajectory 0 \(eta=.*do not fit the env's spaces"):
        tiny_learner(0).fit_reward(bad, tiny_fit.env_id, demos=tiny_fit.demos)
