"""Phase 3: snippet regression (and the ranking alternative) on synthetic data whose
degradation is known.

The synthetic world: states in R^3, true per-step reward r(s) = -||s|| (be near the
origin). A trajectory at level eta keeps its states at radius rho ~ 0.2 + 1.5 eta (plus
per-trajectory and per-step noise), so its true return falls with eta. The regression
only sees eta, the per-level reference returns and the fitted curve, never r itself.
"""

from __future__ import annotations

import random
from typing import Callable, List

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from imitation.data.types import TrajectoryWithRew
from scipy import stats

from s3rr_gym import (
    ConfigError,
    DegradationDataset,
    DegradedTrajectory,
    LearnedReward,
    RegressionConfig,
    S3RRError,
)
from s3rr_gym.curve import SigmoidCurve, fit_sigmoid
from s3rr_gym.regression import _flatten, draw_snippets, regress

OBS = gym.spaces.Box(-5.0, 5.0, (3,), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
T = 100
LEVELS = np.linspace(0.0, 1.0, 11)


def _state_traj(eta: float, rng: np.random.Generator) -> TrajectoryWithRew:
    rho = 0.2 + 1.5 * eta + rng.normal(0.0, 0.05)
    u = rng.normal(size=(T + 1, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    s = (rho * (1.0 + rng.normal(0.0, 0.1, (T + 1, 1))) * u).astype(np.float32)
    a = rng.uniform(-1.0, 1.0, (T, 1)).astype(np.float32)
    rews = -np.linalg.norm(s[1:], axis=1)  # r(s') on the state a step leads to
    return TrajectoryWithRew(obs=s, acts=a, infos=None, terminal=False, rews=rews.astype(np.float32))


def _action_traj(eta: float, rng: np.random.Generator) -> TrajectoryWithRew:
    # true reward r(s, a) = -|a - s[0]|: the best action copies the first state
    # coordinate; at level eta the action error has scale 0.05 + 0.9 eta
    s = rng.uniform(-1.0, 1.0, (T + 1, 3)).astype(np.float32)
    err = (0.05 + 0.9 * eta) * rng.uniform(-1.0, 1.0, (T, 1))
    a = np.clip(s[:-1, :1] + err, -1.0, 1.0).astype(np.float32)
    rews = -np.abs(a[:, 0] - s[:-1, 0])
    return TrajectoryWithRew(obs=s, acts=a, infos=None, terminal=False, rews=rews.astype(np.float32))


def _dataset(make: Callable, rng: np.random.Generator, per_level: int = 5) -> DegradationDataset:
    items = []
    for eta in LEVELS:
        for _ in range(per_level):
            t = make(float(eta), rng)
            # the reference reward here is the truth plus noise (an imperfect scorer)
            ref = float(np.sum(t.rews)) + rng.normal(0.0, 2.0)
            items.append(DegradedTrajectory(eta=float(eta), trajectory=t, reference_return=ref))
    return DegradationDataset(items)


def _held_out(make: Callable, seed: int, n: int = 60) -> List[TrajectoryWithRew]:
    rng = np.random.default_rng(seed)
    # levels off the training grid, and a little beyond it
    return [make(float(e), rng) for e in rng.uniform(-0.05, 1.05, n).clip(0.0, None)]


def _config(**kw) -> RegressionConfig:
    base = dict(
        hidden_sizes=(32, 32), ensemble_size=2, iterations=300, n_snippets=1000,
        snippet_min_length=10, snippet_max_length=T, learning_rate=3e-3, l2=1e-3, init_std=0.1,
        ranking_snippet_length=20,
    )
    base.update(kw)
    return RegressionConfig(**base)


def _new_reward(config, use_actions=False):
    return LearnedReward(
        OBS, ACT, hidden_sizes=config.hidden_sizes, ensemble_size=config.ensemble_size,
        use_actions=use_actions,
    )


def _fit(dataset, curve, config, seed=0, use_actions=False):
    reward = _new_reward(config, use_actions)
    res = regress(reward, dataset, curve, config, seed=seed)
    return reward, res


def _returns(reward, trajs):
    learned = np.array([reward.trajectory_return(t) for t in trajs])
    true = np.array([float(np.sum(t.rews)) for t in trajs])
    return learned, true


@pytest.fixture(scope="module")
def state_data():
    ds = _dataset(_state_traj, np.random.default_rng(0))
    curve = fit_sigmoid(*ds.level_means("reference"))
    return ds, curve, _held_out(_state_traj, seed=1)


def test_synthetic_degradation_is_what_we_think(state_data):
    ds, curve, held = state_data
    levels, true_means = ds.level_means("true")
    assert np.all(np.diff(true_means) < 0), "true return must fall with eta"
    assert not curve.degenerate
    assert np.all(np.diff(curve(levels)) < 0)


def test_regression_reward_correlates_with_truth_on_held_out(state_data):
    ds, curve, held = state_data
    reward, res = _fit(ds, curve, _config())
    learned, true = _returns(reward, held)
    r = stats.pearsonr(learned, true)[0]
    assert r > 0.95, f"held-out Pearson {r:.3f}"
    # it fits its own targets: validation MSE far below the variance of the targets
    flat = _flatten(reward, ds)
    s = draw_snippets(flat, curve, _config(), np.random.default_rng(0), horizon=T)
    for m in res.members:
        assert m["val_loss"] < 0.05 * np.var(s["target"])
        assert m["train_loss_last"] < m["train_loss_first"]
    # state-only: the learned reward ignores the action
    t = held[0]
    np.testing.assert_array_equal(
        reward.predict(t.obs[:-1], t.acts, t.obs[1:]), reward.predict(t.obs[:-1], -t.acts, t.obs[1:])
    )


def test_regression_follows_the_curve_not_the_data(state_data):
    # negative control: the same trajectories with a curve saying quality *rises* with
    # eta must give a reward that anti-correlates with the truth
    ds, curve, held = state_data
    flipped = SigmoidCurve(
        x0=1.0 - curve.x0, y0=curve.y0, c=curve.c, k=-curve.k, levels=curve.levels, means=curve.means,
        offset=curve.offset, scale=curve.scale,
    )
    reward, _ = _fit(ds, flipped, _config(iterations=150, ensemble_size=1))
    learned, true = _returns(reward, held)
    assert stats.pearsonr(learned, true)[0] < -0.9


def test_ranking_loss_learns_the_ordering(state_data):
    ds, curve, held = state_data
    reward, res = _fit(ds, curve, _config(loss="ranking", iterations=150, n_snippets=600))
    learned, true = _returns(reward, held)
    assert stats.spearmanr(learned, true)[0] > 0.95
    assert stats.pearsonr(learned, true)[0] > 0.9
    # per held-out level, the mean learned return falls with eta
    rng = np.random.default_rng(5)
    grid = [np.mean([reward.trajectory_return(_state_traj(e, rng)) for _ in range(3)]) for e in LEVELS[::2]]
    assert np.all(np.diff(grid) < 0)
    for m in res.members:
        # Bradley-Terry cross-entropy starts near ln 2 and ends well below it
        assert m["train_loss_last"] < 0.3 < m["train_loss_first"]


def test_action_reward_regression():
    ds = _dataset(_action_traj, np.random.default_rng(2))
    curve = fit_sigmoid(*ds.level_means("reference"))
    reward, _ = _fit(ds, curve, _config(use_actions=True), use_actions=True)
    assert reward.in_size == 4
    learned, true = _returns(reward, _held_out(_action_traj, seed=3))
    assert stats.pearsonr(learned, true)[0] > 0.95


def test_ranking_needs_pairs_far_enough_apart():
    rng = np.random.default_rng(0)
    items = [DegradedTrajectory(eta=e, trajectory=_state_traj(e, rng), reference_return=0.0) for e in (0.0, 0.1) * 3]
    ds = DegradationDataset(items)
    curve = fit_sigmoid([0.0, 0.1], [1.0, 0.0])
    with pytest.raises(ConfigError, match=r"\|delta eta\| >= 0.3") as info:
        _fit(ds, curve, _config(loss="ranking", iterations=2))
    assert isinstance(info.value, S3RRError)


def test_empty_dataset_raises():
    curve = fit_sigmoid([0.0, 1.0], [1.0, 0.0])
    with pytest.raises(ConfigError, match="empty"):
        _fit(DegradationDataset([]), curve, _config(iterations=2))


def _small(state_data):
    ds, curve, _ = state_data
    return ds, curve, _config(iterations=20, n_snippets=200, hidden_sizes=(8,))


def test_same_seed_same_weights_different_seed_different(state_data):
    ds, curve, cfg = _small(state_data)
    a, _ = _fit(ds, curve, cfg, seed=7)
    b, _ = _fit(ds, curve, cfg, seed=7)
    c, _ = _fit(ds, curve, cfg, seed=8)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(th.equal(sa[k], sb[k]) for k in sa)
    assert any(not th.equal(sa[k], sc[k]) for k in sa if k.startswith("members"))
    # ensemble members are trained from different seeds
    m0, m1 = (dict(m.state_dict()) for m in a.members)
    assert any(not th.equal(m0[k], m1[k]) for k in m0)


def test_global_rng_is_left_alone(state_data):
    ds, curve, cfg = _small(state_data)
    # (building a LearnedReward draws torch's default init from the global RNG, like any
    # nn.Linear; fit() guards that. regress() itself must not touch the global RNGs.)
    a, b = _new_reward(cfg), _new_reward(cfg)
    random.seed(1)
    np.random.seed(1)
    th.manual_seed(1)
    before = (random.getstate(), np.random.get_state()[1].copy(), th.get_rng_state().clone())
    regress(a, ds, curve, cfg, seed=3)
    assert random.getstate() == before[0]
    np.testing.assert_array_equal(np.random.get_state()[1], before[1])
    assert th.equal(th.get_rng_state(), before[2])
    # and the global state does not leak into the result
    random.seed(99)
    np.random.seed(99)
    th.manual_seed(99)
    regress(b, ds, curve, cfg, seed=3)
    assert all(th.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())


def test_input_standardisation_comes_from_the_dataset(state_data):
    ds, curve, cfg = _small(state_data)
    reward, _ = _fit(ds, curve, cfg)
    rows = np.concatenate([t.trajectory.obs[1:] for t in ds])  # state-only: r(s')
    np.testing.assert_allclose(reward.input_mean.numpy(), rows.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(reward.input_std.numpy(), rows.std(0, ddof=1), rtol=1e-3)
    plain, _ = _fit(ds, curve, _config(iterations=5, n_snippets=100, normalize_inputs=False))
    np.testing.assert_array_equal(plain.input_mean.numpy(), 0.0)
    np.testing.assert_array_equal(plain.input_std.numpy(), 1.0)


def test_result_statistics(state_data):
    ds, curve, cfg = _small(state_data)
    reward, res = _fit(ds, curve, cfg)
    assert res.reward is reward and not reward.training
    assert len(res.members) == cfg.ensemble_size
    assert all(m["iterations"] == cfg.iterations for m in res.members)
    assert res.flops > 0 and res.wall_s > 0 and res.gflops_per_s > 0


def test_snippets_follow_the_ssrr_recipe():
    # level picked uniformly even when levels hold different numbers of trajectories
    rng = np.random.default_rng(0)
    items = [DegradedTrajectory(eta=0.0, trajectory=_state_traj(0.0, rng), reference_return=0.0)]
    items += [DegradedTrajectory(eta=1.0, trajectory=_state_traj(1.0, rng), reference_return=0.0) for _ in range(9)]
    short = _state_traj(1.0, rng)
    short = TrajectoryWithRew(obs=short.obs[:31], acts=short.acts[:30], infos=None, terminal=False, rews=short.rews[:30])
    items.append(DegradedTrajectory(eta=1.0, trajectory=short, reference_return=0.0))
    ds = DegradationDataset(items)
    curve = fit_sigmoid([0.0, 1.0], [2.0, 0.0])
    cfg = _config(n_snippets=4000, snippet_min_length=10, snippet_max_length=60, target_scale=10.0)
    reward = LearnedReward(OBS, ACT, hidden_sizes=(4,), ensemble_size=1)
    flat = _flatten(reward, ds)
    s = draw_snippets(flat, curve, cfg, np.random.default_rng(1), horizon=T)
    etas = flat.etas[s["traj"]]
    assert np.mean(etas == 0.0) == pytest.approx(0.5, abs=0.03)
    lengths = flat.lengths[s["traj"]]
    assert np.all(s["length"] >= 10) and np.all(s["length"] <= np.minimum(59, lengths))
    assert np.all(s["start"] >= 0) and np.all(s["start"] + s["length"] <= lengths)
    # the short trajectory's snippets are cut to its 30 steps
    is_short = s["traj"] == len(items) - 1
    assert is_short.any() and s["length"][is_short].max() <= 30
    # target = sigma(eta) * L / T * 10 with sigma(0) = 1, sigma(1) = 0 (normalised)
    np.testing.assert_allclose(s["target"], curve(etas) * s["length"] / T * 10.0)
    np.testing.assert_allclose(s["target"][etas == 0.0], s["length"][etas == 0.0] / T * 10.0, rtol=1e-6)
