"""reward_correlation and affine_to_range on cases with a known answer."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from imitation.data.types import Trajectory, TrajectoryWithRew

from s3rr_gym import DegradedTrajectory, reward_correlation
from s3rr_gym.errors import EvaluationError, S3RRError, UnsupportedRewardError
from s3rr_gym.evaluation import affine_to_range, true_return


def traj(total: float, *, length: int = 4, marker: float = 0.0) -> TrajectoryWithRew:
    """A trajectory whose true return is ``total`` (spread unevenly over its steps) and
    whose observations all equal ``marker`` (so a reward can read a value off them)."""
    w = np.arange(1, length + 1, dtype=np.float64)
    rews = (total * w / w.sum()).astype(np.float32)
    return TrajectoryWithRew(
        obs=np.full((length + 1, 2), marker, np.float32), acts=np.zeros((length, 1), np.float32),
        infos=None, terminal=True, rews=rews,
    )


def by_marker(t) -> float:
    """A 'learned return' read off the observations, independent of the rewards."""
    return float(t.obs[0, 0])


def trajs_with(true_returns, learned_returns):
    return [traj(tr, marker=lr) for tr, lr in zip(true_returns, learned_returns)]


TRUE = [-250.0, 10.0, 400.0, 1200.0, 3000.0]


def test_perfectly_linear_is_one():
    c = reward_correlation(by_marker, trajs_with(TRUE, [0.01 * v - 7.0 for v in TRUE]))
    assert c.pearson == pytest.approx(1.0, abs=1e-6)
    assert c.spearman == pytest.approx(1.0)
    assert c.n == len(TRUE)
    np.testing.assert_allclose(c.true, TRUE, rtol=1e-5)


def test_reversed_is_minus_one():
    c = reward_correlation(by_marker, trajs_with(TRUE, [-3.0 * v + 2.0 for v in TRUE]))
    assert c.pearson == pytest.approx(-1.0, abs=1e-6)
    assert c.spearman == pytest.approx(-1.0)


def test_hand_computed_case():
    # x = 1,2,3,4; y = 1,3,2,4: deviations give sum xy = 4, sum x^2 = sum y^2 = 5, r = 0.8;
    # the values are their own ranks, so Spearman is 0.8 too.
    c = reward_correlation(by_marker, trajs_with([1.0, 3.0, 2.0, 4.0], [1.0, 2.0, 3.0, 4.0]))
    assert c.pearson == pytest.approx(0.8, abs=1e-6)
    assert c.spearman == pytest.approx(0.8)


def test_monotone_but_nonlinear_spearman_is_one_pearson_below():
    learned = [math.exp(v / 300.0) for v in TRUE]
    c = reward_correlation(by_marker, trajs_with(TRUE, learned))
    assert c.spearman == pytest.approx(1.0)
    assert c.pearson < 0.95


@pytest.mark.parametrize("which", ["learned", "true"])
def test_constant_side_gives_nan(which):
    true = [5.0] * 4 if which == "true" else [1.0, 2.0, 3.0, 4.0]
    learned = [7.0] * 4 if which == "learned" else [1.0, 2.0, 3.0, 4.0]
    c = reward_correlation(by_marker, trajs_with(true, learned))
    assert math.isnan(c.pearson) and math.isnan(c.spearman)
    assert c.n == 4
    assert c.learned.shape == (4,) and c.true.shape == (4,)


@pytest.mark.parametrize("n", [0, 1])
def test_fewer_than_two_trajectories_is_an_error(n):
    with pytest.raises(EvaluationError, match="at least 2") as info:
        reward_correlation(by_marker, trajs_with(TRUE[:n], TRUE[:n]))
    assert isinstance(info.value, ValueError) and isinstance(info.value, S3RRError)


def test_trajectory_without_rewards_is_an_error():
    plain = Trajectory(obs=np.zeros((3, 2), np.float32), acts=np.zeros((2, 1), np.float32), infos=None, terminal=True)
    with pytest.raises(EvaluationError, match="without rewards"):
        reward_correlation(by_marker, [traj(1.0), plain])


def test_non_finite_learned_return_is_an_error():
    with pytest.raises(EvaluationError, match="trajectory 1"):
        reward_correlation(by_marker, trajs_with([1.0, 2.0, 3.0], [0.0, float("nan"), 1.0]))


def test_unusable_reward_is_a_type_error():
    with pytest.raises(UnsupportedRewardError) as info:
        reward_correlation(42, trajs_with(TRUE, TRUE))
    assert isinstance(info.value, TypeError)


def test_learned_reward_object_and_degraded_items(reward_factory):
    """A LearnedReward is scored through trajectory_return; DegradedTrajectory items
    stand for their trajectories."""
    obs_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    reward = reward_factory(obs_space, act_space, seed=3)
    rng = np.random.default_rng(0)
    trajs = [
        TrajectoryWithRew(obs=rng.normal(size=(6, 2)).astype(np.float32), acts=np.zeros((5, 1), np.float32),
                          infos=None, terminal=True, rews=rng.normal(size=5).astype(np.float32))
        for _ in range(6)
    ]
    c = reward_correlation(reward, trajs)
    np.testing.assert_allclose(c.learned, [reward.trajectory_return(t) for t in trajs])
    # r(s') on the next observations: the sum of predict over each trajectory
    np.testing.assert_allclose(
        c.learned, [reward.predict(t.obs[:-1], t.acts, t.obs[1:]).sum() for t in trajs], rtol=1e-5
    )
    items = [DegradedTrajectory(eta=0.1 * i, trajectory=t, reference_return=0.0) for i, t in enumerate(trajs)]
    c2 = reward_correlation(reward, items)
    assert c2.pearson == pytest.approx(c.pearson)
    assert true_return(items[0]) == pytest.approx(float(np.sum(trajs[0].rews)))


def test_reference_reward_like_object_is_used_through_trajectory_return():
    class G:
        def __call__(self, obs):  # per-state scores: must not be mistaken for traj -> float
            raise AssertionError("trajectory_return must be preferred over __call__")

        def trajectory_return(self, t):
            return -by_marker(t)

    c = reward_correlation(G(), trajs_with(TRUE, TRUE))
    assert c.pearson == pytest.approx(-1.0, abs=1e-6)


def test_to_dict():
    c = reward_correlation(by_marker, trajs_with(TRUE, TRUE))
    d = c.to_dict()
    assert set(d) == {"pearson", "spearman", "n"} and d["n"] == len(TRUE)
    assert len(c.to_dict(returns=True)["learned"]) == len(TRUE)


def test_affine_to_range():
    out = affine_to_range([-1.0, 0.0, 3.0], [100.0, 500.0, 200.0])
    np.testing.assert_allclose(out, [100.0, 200.0, 500.0])
    np.testing.assert_allclose(affine_to_range([2.0, 2.0], [0.0, 10.0]), [5.0, 5.0])
    with pytest.raises(EvaluationError):
        affine_to_range([], [1.0])
    with pytest.raises(EvaluationError):
        affine_to_range([1.0, float("inf")], [0.0, 1.0])
