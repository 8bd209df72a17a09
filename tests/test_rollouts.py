"""Full-episode rollouts and epsilon-greedy policy actions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats
from stable_baselines3 import PPO

from s3rr_gym.phase1.rollouts import collect_episodes, policy_action_fn

PENDULUM = "Pendulum-v1"
COUNTDOWN = "S3RRTestCountdown-v0"  # terminates after 3 + seed % 4 steps (see conftest)


def _env_fn(env_id, **kw):
    return lambda: gym.make(env_id, **kw)


def _sine_actions(obs: np.ndarray) -> np.ndarray:
    """A deterministic function of the observation, so a replay can recompute it."""
    return np.clip(np.sin(obs[:, :1] * 3.0) * 2.0, -2.0, 2.0).astype(np.float32)


def _replay(env_id, seed, acts):
    env = gym.make(env_id)
    obs = [env.reset(seed=seed)[0]]
    rews = []
    for a in acts:
        o, r, *_ = env.step(a)
        obs.append(o)
        rews.append(r)
    return np.array(obs, np.float32), np.array(rews, np.float32)


def test_full_pendulum_episodes_with_true_rewards():
    trajs = collect_episodes(_sine_actions, _env_fn(PENDULUM), 3, seed=20)
    assert len(trajs) == 3
    for i, t in enumerate(trajs):
        # the env's own time limit: 200 steps, truncated, not terminal
        assert t.obs.shape == (201, 3) and t.acts.shape == (200, 1) and t.rews.shape == (200,)
        assert t.obs.dtype == np.float32 and t.acts.dtype == np.float32
        assert not t.terminal
        # each env is reset with seed + i; actions are the policy's on the stored obs
        np.testing.assert_array_equal(t.acts, _sine_actions(t.obs[:-1]))
        obs, rews = _replay(PENDULUM, 20 + i, t.acts)
        np.testing.assert_array_equal(t.obs, obs)
        np.testing.assert_allclose(t.rews, rews, rtol=1e-6)
    # different seeds, different episodes
    assert not np.allclose(trajs[0].obs[0], trajs[1].obs[0])


def test_max_episode_steps_caps_episodes():
    trajs = collect_episodes(_sine_actions, _env_fn(PENDULUM), 2, seed=0, max_episode_steps=17)
    assert [len(t) for t in trajs] == [17, 17]
    assert all(t.obs.shape == (18, 3) for t in trajs)


def test_episodes_of_different_lengths_end_at_termination():
    # seeds 5..8 give 3 + seed % 4 = 4, 5, 6, 3 steps; the batch steps them together
    seen = []

    def act(obs):
        seen.append(len(obs))
        return np.tile(np.array([[0.5, 3.0]], np.float32), (len(obs), 1))

    trajs = collect_episodes(act, _env_fn(COUNTDOWN), 4, seed=5)
    assert [len(t) for t in trajs] == [4, 5, 6, 3]
    assert all(t.terminal for t in trajs)
    # the batch shrinks as episodes end
    assert seen == [4, 4, 4, 3, 2, 1]
    for t in trajs:
        np.testing.assert_allclose(t.rews, 0.5 + 10.0 * np.arange(len(t)))
        assert t.obs[-1, 0] == 0.0  # steps left at the end


@pytest.fixture(scope="module")
def countdown_policy():
    env = gym.make(COUNTDOWN)
    return PPO("MlpPolicy", env, seed=0, n_steps=64, batch_size=32, device="cpu",
               policy_kwargs=dict(net_arch=[8]))


def _obs(n, seed=0):
    return np.random.default_rng(seed).uniform(-5, 5, (n, 2)).astype(np.float32)


def test_epsilon_one_gives_uniform_actions_in_the_box(countdown_policy):
    space = countdown_policy.action_space
    act = policy_action_fn(countdown_policy, epsilon=1.0, action_space=space, rng=np.random.default_rng(0))
    obs = _obs(4000)
    a = act(obs)
    assert a.shape == (4000, 2) and a.dtype == np.float32
    assert np.all(a >= space.low) and np.all(a <= space.high)
    for d in range(2):
        lo, hi = space.low[d], space.high[d]
        # uniform on [lo, hi] per dimension (Kolmogorov-Smirnov), spanning the box
        assert stats.kstest(a[:, d], "uniform", args=(lo, hi - lo)).pvalue > 1e-3
        assert a[:, d].min() < lo + 0.01 * (hi - lo) and a[:, d].max() > hi - 0.01 * (hi - lo)
    # and independent of the policy: not its (deterministic) output
    det = countdown_policy.predict(obs, deterministic=True)[0]
    assert not np.any(np.all(np.isclose(a, det), axis=1))


def test_epsilon_is_the_share_of_random_actions(countdown_policy):
    space = countdown_policy.action_space
    obs = _obs(4000, seed=1)
    det = countdown_policy.predict(obs, deterministic=True)[0]
    act = policy_action_fn(countdown_policy, epsilon=0.3, action_space=space,
                           rng=np.random.default_rng(1), deterministic=True)
    a = act(obs)
    replaced = ~np.all(a == det.astype(np.float32), axis=1)
    assert replaced.mean() == pytest.approx(0.3, abs=0.03)
    # deterministic, epsilon 0: exactly the policy
    greedy = policy_action_fn(countdown_policy, deterministic=True)
    np.testing.assert_array_equal(greedy(obs), det.astype(np.float32))


def test_same_rng_same_actions_and_global_rng_untouched(countdown_policy):
    space = countdown_policy.action_space
    obs = _obs(200, seed=2)
    np.random.seed(0)
    before = np.random.get_state()[1].copy()
    a = policy_action_fn(countdown_policy, epsilon=1.0, action_space=space, rng=np.random.default_rng(7))(obs)
    b = policy_action_fn(countdown_policy, epsilon=1.0, action_space=space, rng=np.random.default_rng(7))(obs)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.random.get_state()[1], before)


def test_epsilon_without_rng_or_space_is_refused(countdown_policy):
    with pytest.raises(ValueError, match="action_space and an rng"):
        policy_action_fn(countdown_policy, epsilon=0.5, action_space=countdown_policy.action_space)
    with pytest.raises(ValueError, match="action_space and an rng"):
        policy_action_fn(countdown_policy, epsilon=0.5, rng=np.random.default_rng(0))


def test_epsilon_greedy_rollouts(countdown_policy):
    space = countdown_policy.action_space
    act = policy_action_fn(countdown_policy, epsilon=1.0, action_space=space, rng=np.random.default_rng(3))
    trajs = collect_episodes(act, _env_fn(COUNTDOWN), 3, seed=0)
    assert [len(t) for t in trajs] == [3, 4, 5]
    for t in trajs:
        assert np.all(t.acts >= space.low) and np.all(t.acts <= space.high)
        np.testing.assert_allclose(t.rews, t.acts[:, 0] + 10.0 * np.arange(len(t)), rtol=1e-6)
