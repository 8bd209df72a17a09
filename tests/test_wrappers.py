"""LearnedRewardWrapper (Gymnasium) and LearnedRewardVecWrapper (SB3 VecEnv)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

from s3rr_gym import (
    LearnedReward,
    LearnedRewardVecWrapper,
    LearnedRewardWrapper,
    S3RRError,
    SpaceMismatchError,
    UnsupportedSpaceError,
)

ENV = "Pendulum-v1"
RTOL, ATOL = 1e-5, 1e-6  # the wrappers use a numpy float32 copy of the torch weights

# Generic checker warnings that are not about our wrapper (Pendulum's [-2, 2] action
# box, checking a wrapped env, gymnasium's own attribute-forwarding deprecation).
BENIGN = ("different from the unwrapped", "symmetric and normalized", "env.seed to get variables")


@pytest.fixture
def env():
    e = gym.make(ENV)
    yield e
    e.close()


@pytest.fixture(params=[False, True], ids=["state_only", "use_actions"])
def reward(request, env, reward_factory):
    return reward_factory(env.observation_space, env.action_space, env_id=ENV, use_actions=request.param, seed=3)


def _expected(reward: LearnedReward, prev_obs, action, obs) -> np.ndarray:
    return reward.predict(np.atleast_2d(prev_obs), np.atleast_2d(action), np.atleast_2d(obs))


def test_passes_gymnasium_and_sb3_env_checkers(env, reward):
    wrapped = LearnedRewardWrapper(env, reward)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(wrapped)  # includes the render check, which re-creates the env from its spec
        sb3_check_env(wrapped, warn=True)
    other = [str(w.message) for w in caught if not any(b in str(w.message) for b in BENIGN)]
    assert other == []


def test_spec_recreates_the_wrapper(env, reward):
    again = LearnedRewardWrapper(env, reward, normalize=True).spec.make()
    assert isinstance(again, LearnedRewardWrapper) and again.normalize
    x = np.random.default_rng(0).normal(size=(5, 3))
    a = np.zeros((5, 1))
    np.testing.assert_array_equal(again.reward.predict(x, a, x), reward.predict(x, a, x))


def test_reward_equals_predict_and_info_keeps_true_reward(reward, reward_factory):
    wrapped = LearnedRewardWrapper(gym.make(ENV), reward)
    twin = gym.make(ENV)  # same seed and actions: gives the true rewards independently
    rng = np.random.default_rng(0)
    obs, _ = wrapped.reset(seed=5)
    tobs, _ = twin.reset(seed=5)
    np.testing.assert_array_equal(obs, tobs)
    learned, on_prev = [], []
    for _t in range(60):
        action = rng.uniform(-2.0, 2.0, size=(1,)).astype(np.float32)
        nobs, r, term, trunc, info = wrapped.step(action)
        tnobs, tr, tterm, ttrunc, _ = twin.step(action)
        np.testing.assert_array_equal(nobs, tnobs)
        assert (term, trunc) == (tterm, ttrunc)
        assert isinstance(r, float)
        assert info["original_reward"] == tr
        assert r != tr
        exp = _expected(reward, obs, action, nobs)[0]
        assert r == pytest.approx(exp, rel=RTOL, abs=ATOL)
        learned.append(r)
        on_prev.append(_expected(reward, obs, action, obs)[0])
        obs = nobs
    if not reward.use_actions:
        # r(s') on the observation step returns, not on the one before it
        assert not np.allclose(learned, on_prev, rtol=1e-3)


def test_use_actions_reward_depends_on_the_action(env, reward_factory):
    reward = reward_factory(env.observation_space, env.action_space, env_id=ENV, use_actions=True, seed=1)
    rs = []
    for a in (-1.5, 1.5):
        wrapped = LearnedRewardWrapper(gym.make(ENV), reward)
        wrapped.reset(seed=0)
        rs.append(wrapped.step(np.array([a], np.float32))[1])
    assert rs[0] != pytest.approx(rs[1], rel=1e-3)


def test_step_before_reset_with_action_reward(reward_factory):
    base = gym.make("S3RRTestCountdown-v0").unwrapped  # an env that steps without a reset
    reward = reward_factory(base.observation_space, base.action_space, env_id="S3RRTestCountdown-v0", use_actions=True)
    wrapped = LearnedRewardWrapper(base, reward)
    with pytest.raises(S3RRError, match="before reset"):
        wrapped.step(np.array([0.0, 3.0], np.float32))


def _running_scaled(raw_batches, eps=1e-8):
    """raw / running std over every raw value seen so far, this batch included; with
    fewer than 2 values there is no spread to estimate and the reward is unscaled."""
    seen, out = [], []
    for batch in raw_batches:
        seen.extend(np.ravel(batch))
        var = np.var(seen) if len(seen) >= 2 else 1.0
        out.append(np.asarray(batch) / np.sqrt(var + eps))
    return out


def test_normalize_divides_by_running_std(env, reward_factory):
    reward = reward_factory(env.observation_space, env.action_space, env_id=ENV, seed=2)
    plain = LearnedRewardWrapper(gym.make(ENV), reward)
    norm = LearnedRewardWrapper(gym.make(ENV), reward, normalize=True)
    rng = np.random.default_rng(1)
    plain.reset(seed=0)
    norm.reset(seed=0)
    raws, scaled = [], []
    for _ in range(40):
        a = rng.uniform(-2, 2, (1,)).astype(np.float32)
        raws.append(plain.step(a)[1])
        scaled.append(norm.step(a)[1])
    np.testing.assert_allclose(scaled, np.ravel(_running_scaled(raws)), rtol=1e-5)
    assert norm.stats.count == 40
    assert norm.stats.var == pytest.approx(np.var(raws), rel=1e-6)
    # frozen statistics: update_stats=False leaves them alone
    frozen = LearnedRewardWrapper(gym.make(ENV), reward, normalize=True, update_stats=False)
    frozen.stats = norm.stats
    frozen.reset(seed=0)
    before = (frozen.stats.mean, frozen.stats.var, frozen.stats.count)
    r = frozen.step(np.zeros(1, np.float32))[1]
    assert (frozen.stats.mean, frozen.stats.var, frozen.stats.count) == before
    plain.reset(seed=0)
    raw = plain.step(np.zeros(1, np.float32))[1]
    assert r == pytest.approx(raw / np.sqrt(np.var(raws) + 1e-8), rel=1e-5)
    # info keeps the env's reward even when normalising
    _, _, _, _, info = norm.step(np.zeros(1, np.float32))
    assert "original_reward" in info


def test_refresh_takes_new_weights(env, reward_factory):
    reward = reward_factory(env.observation_space, env.action_space, env_id=ENV, seed=4)
    wrapped = LearnedRewardWrapper(gym.make(ENV), reward)
    wrapped.reset(seed=0)
    with th.no_grad():
        for m in reward.members:
            m[-1].bias.add_(1.0)
    obs, r_old, *_ = wrapped.step(np.zeros(1, np.float32))
    wrapped.refresh()
    obs2, r_new, *_ = wrapped.step(np.zeros(1, np.float32))
    assert r_old == pytest.approx(reward.predict(None, None, obs[None])[0] - 1.0, rel=RTOL, abs=1e-5)
    assert r_new == pytest.approx(reward.predict(None, None, obs2[None])[0], rel=RTOL, abs=ATOL)


# ------------------------------------------------------------------------------ VecEnv

LENGTHS = (4, 5, 7)  # different horizons, so auto-resets happen at different steps


def _venv(lengths=LENGTHS, seed=11):
    venv = DummyVecEnv([lambda k=k: gym.make(ENV, max_episode_steps=k) for k in lengths])
    venv.seed(seed)
    return venv


def test_vec_wrapper_across_auto_reset_equals_batched_predict(reward):
    venv = LearnedRewardVecWrapper(_venv(), reward)
    twin = _venv()
    rng = np.random.default_rng(0)
    obs = venv.reset()
    np.testing.assert_array_equal(obs, twin.reset())
    n_done = 0
    for _t in range(16):
        actions = rng.uniform(-2, 2, (len(LENGTHS), 1)).astype(np.float32)
        new_obs, r, dones, infos = venv.step(actions)
        tobs, trew, tdones, tinfos = twin.step(actions)
        np.testing.assert_array_equal(new_obs, tobs)
        np.testing.assert_array_equal(dones, tdones)
        assert r.shape == (len(LENGTHS),) and r.dtype == np.float32
        # the reward of a last step is on the terminal observation, not the reset one
        next_obs = new_obs.copy()
        for i in np.flatnonzero(dones):
            next_obs[i] = infos[i]["terminal_observation"]
            n_done += 1
            assert not np.allclose(next_obs[i], new_obs[i])
            if not reward.use_actions:
                wrong = _expected(reward, obs[i], actions[i], new_obs[i])[0]
                assert r[i] != pytest.approx(wrong, rel=1e-3)
        np.testing.assert_allclose(r, reward.predict(obs, actions, next_obs), rtol=RTOL, atol=ATOL)
        for i in range(len(LENGTHS)):
            assert infos[i]["original_reward"] == pytest.approx(float(trew[i]), rel=1e-6)
        obs = new_obs  # after an auto-reset, the previous obs of the next step is the reset obs
    assert n_done == sum(16 // k for k in LENGTHS)


def test_vec_wrapper_matches_single_env_wrapper(reward):
    # one env through both wrappers, over an episode boundary
    venv = LearnedRewardVecWrapper(_venv(lengths=(6,), seed=3), reward)
    single = LearnedRewardWrapper(gym.make(ENV, max_episode_steps=6), reward)
    venv.reset()
    single.reset(seed=3)
    rng = np.random.default_rng(2)
    for _ in range(6):
        a = rng.uniform(-2, 2, (1, 1)).astype(np.float32)
        _, rv, dv, _ = venv.step(a)
        _, rs, term, trunc, _ = single.step(a[0])
        assert float(rv[0]) == pytest.approx(rs, rel=RTOL, abs=ATOL)
    assert dv[0] and (term or trunc)


def test_vec_normalize(reward_factory):
    env = gym.make(ENV)
    reward = reward_factory(env.observation_space, env.action_space, env_id=ENV, seed=6)
    plain = LearnedRewardVecWrapper(_venv(), reward)
    norm = LearnedRewardVecWrapper(_venv(), reward, normalize=True)
    plain.reset()
    norm.reset()
    rng = np.random.default_rng(3)
    raws, scaled = [], []
    for _ in range(12):
        a = rng.uniform(-2, 2, (len(LENGTHS), 1)).astype(np.float32)
        raws.append(plain.step(a)[1])
        scaled.append(norm.step(a)[1])
    np.testing.assert_allclose(np.concatenate(scaled), np.concatenate(_running_scaled(raws)), rtol=1e-4)
    assert norm.stats.count == 12 * len(LENGTHS)


# ------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize("wrapper", ["gym", "vec"])
@pytest.mark.parametrize(
    "obs_shape, act_shape, match",
    [((4,), (1,), r"observations of shape \(4,\).*\(3,\)"), ((3,), (2,), r"actions of shape \(2,\).*\(1,\)")],
)
def test_space_mismatch(wrapper, obs_shape, act_shape, match, reward_factory):
    reward = reward_factory(gym.spaces.Box(-1, 1, obs_shape), gym.spaces.Box(-1, 1, act_shape))
    with pytest.raises(SpaceMismatchError, match=match) as info:
        if wrapper == "gym":
            LearnedRewardWrapper(gym.make(ENV), reward)
        else:
            LearnedRewardVecWrapper(_venv(), reward)
    assert isinstance(info.value, S3RRError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize("wrapper", ["gym", "vec"])
@pytest.mark.parametrize("bad", [None, "reward.pt", th.nn.Linear(3, 1), lambda obs: 0.0])
def test_non_learned_reward_is_a_type_error(wrapper, bad):
    with pytest.raises(TypeError, match="LearnedReward"):
        if wrapper == "gym":
            LearnedRewardWrapper(gym.make(ENV), bad)
        else:
            LearnedRewardVecWrapper(_venv(), bad)


@pytest.mark.parametrize("env_id, match", [("S3RRTestDictObs-v0", "Dict"), ("S3RRTestTupleObs-v0", "Tuple")])
def test_unsupported_env_spaces(env_id, match, reward_factory):
    reward = reward_factory(gym.spaces.Box(-1, 1, (2,)), gym.spaces.Box(-1, 1, (1,)))
    with pytest.raises(UnsupportedSpaceError, match=match) as info:
        LearnedRewardWrapper(gym.make(env_id), reward)
    assert isinstance(info.value, S3RRError) and isinstance(info.value, TypeError)
