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
from s3rr_gym.phase2.curve import SigmoidCurve, fit_sigmoid
from s3rr_gym.phase3.regression import _flatten, draw_snippets, regress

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


def test_input_standardisation_comes_from_the_dataset_or_the_demos(state_data):
    ds, curve, cfg = _small(state_data)
    reward, _ = _fit(ds, curve, _config(iterations=20, n_snippets=200, hidden_sizes=(8,), normalize_inputs=True))
    rows = np.concatenate([t.trajectory.obs[1:] for t in ds])  # state-only: r(s')
    np.testing.assert_allclose(reward.input_mean.numpy(), rows.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(reward.input_std.numpy(), rows.std(0, ddof=1), rtol=1e-3)
    plain, _ = _fit(ds, curve, _config(iterations=5, n_snippets=100))  # the default: raw inputs
    assert RegressionConfig().normalize_inputs is False
    np.testing.assert_array_equal(plain.input_mean.numpy(), 0.0)
    np.testing.assert_array_equal(plain.input_std.numpy(), 1.0)
    # normalize_by="demos": the demos' rows only
    demos = [d.trajectory for d in ds][:2]
    by_demos = _config(iterations=5, n_snippets=100, normalize_inputs=True, normalize_by="demos")
    net = _new_reward(by_demos)
    regress(net, ds, curve, by_demos, seed=0, demos=demos)
    demo_rows = np.concatenate([t.obs[1:] for t in demos])
    np.testing.assert_allclose(net.input_mean.numpy(), demo_rows.mean(0), rtol=1e-4, atol=1e-5)
    with pytest.raises(ConfigError, match="needs use_demos=True"):
        RegressionConfig(normalize_inputs=True, normalize_by="demos", use_demos=False)
    with pytest.raises(ConfigError, match="'dataset' or 'demos'"):
        RegressionConfig(normalize_by="levels")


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


# -- the prefix-sum formulation, the combined loss, the demos, subnormal floats -------

from s3rr_gym.phase3.regression import (  # noqa: E402
    _batch_loss,
    _demo_setup,
    _ranking_pairs,
    denormals_flushed,
    flush_denormals,
)


def _same_snippets_batch(flat, curve, cfg, rng):
    return {
        "reg": draw_snippets(flat, curve, cfg, rng, horizon=T, n=64),
        "rank": _ranking_pairs(flat, cfg, rng, n=64),
    }


@pytest.mark.parametrize("loss", ["regression", "ranking", "both"])
def test_prefix_and_gather_give_the_same_loss_and_gradients(state_data, loss):
    ds, curve, _ = state_data
    cfg = _config(loss=loss, ranking_weight=0.7)
    reward = _new_reward(cfg)
    flat = _flatten(reward, ds)
    _demo_setup(flat, curve, cfg)
    z = ((flat.x - flat.x.mean(0)) / flat.x.std(0)).contiguous()
    batch = _same_snippets_batch(flat, curve, cfg, np.random.default_rng(3))
    batch = {k: v for k, v in batch.items() if (k == "reg") != (loss == "ranking") or loss == "both"}
    net = reward.members[0]
    out = {}
    for prefix in (False, True):
        net.zero_grad(set_to_none=True)
        value, rows = _batch_loss(net, z, flat, batch, cfg, prefix=prefix)
        value.backward()
        out[prefix] = (value.item(), [p.grad.clone() for p in net.parameters()], rows)
    assert out[True][0] == pytest.approx(out[False][0], rel=1e-5)
    for g_prefix, g_gather in zip(out[True][1], out[False][1]):
        th.testing.assert_close(g_prefix, g_gather, rtol=1e-4, atol=1e-6)
    # each state of a trajectory the batch touches goes through the net once
    used = np.unique(np.concatenate([v[k] for v in batch.values() for k in ("traj", "a", "b") if k in v]))
    assert out[True][2] == flat.lengths[used].sum()
    assert out[False][2] == sum(int(v[k].sum()) for v in batch.values() for k in ("length", "la", "lb") if k in v)


@pytest.mark.parametrize("loss", ["regression", "ranking", "both"])
def test_prefix_formulation_learns_the_reward(state_data, loss):
    ds, curve, held = state_data
    reward, res = _fit(ds, curve, _config(formulation="prefix", loss=loss, trajectories_per_batch=4))
    learned, true = _returns(reward, held)
    assert stats.pearsonr(learned, true)[0] > 0.95
    assert stats.spearmanr(learned, true)[0] > 0.95
    for m in res.members:
        assert m["train_loss_last"] < m["train_loss_first"]
        assert m["rows_per_iteration"] <= 4 * T  # whole trajectories, not 64 snippets
        assert np.isfinite(m["val_loss"])


def test_combined_loss_is_the_weighted_sum(state_data):
    ds, curve, _ = state_data
    reward = _new_reward(_config())
    flat = _flatten(reward, ds)
    batch = _same_snippets_batch(flat, curve, _config(), np.random.default_rng(4))
    z = flat.x
    net = reward.members[0]
    with th.no_grad():
        reg = float(_batch_loss(net, z, flat, {"reg": batch["reg"]}, _config(), prefix=True)[0])
        rank = float(_batch_loss(net, z, flat, {"rank": batch["rank"]}, _config(loss="ranking"), prefix=True)[0])
        both = float(_batch_loss(net, z, flat, batch, _config(loss="both", ranking_weight=2.5), prefix=True)[0])
    assert both == pytest.approx(reg + 2.5 * rank, rel=1e-6)


def _far_demo(rng, n=5):
    # "demos" whose states sit in a corner of their own, far from the origin: by the
    # truth they are bad, so a reward learned from the degradation data alone ranks
    # them below the eta = 0 level
    out = []
    for _ in range(n):
        s = (np.array([3.0, 0.0, 0.0]) + rng.normal(0.0, 0.1, (T + 1, 3))).astype(np.float32)
        a = rng.uniform(-1.0, 1.0, (T, 1)).astype(np.float32)
        out.append(TrajectoryWithRew(obs=s, acts=a, infos=None, terminal=False,
                                     rews=(-np.linalg.norm(s[1:], axis=1)).astype(np.float32)))
    return out


def test_demos_join_as_the_top_level(state_data):
    ds, curve, _ = state_data
    demos = _far_demo(np.random.default_rng(11))
    cfg = _config(formulation="prefix", use_demos=True, demo_margin=0.2, iterations=400)
    best = [d.trajectory for d in ds.at(0.0)]

    without, res0 = _fit(ds, curve, cfg.__class__(**{**cfg.__dict__, "use_demos": False}))
    with_demos = _new_reward(cfg)
    res1 = regress(with_demos, ds, curve, cfg, seed=0, demos=demos)
    assert res0.members[0]["n_demos"] == 0 and res1.members[0]["n_demos"] == 5
    sig = np.asarray(curve(np.array(ds.levels)))
    assert res1.members[0]["demo_sigma"] == pytest.approx(sig.max() + 0.2 * (sig.max() - sig.min()))
    assert res1.members[0]["demo_eta"] < min(ds.levels)

    def mean_return(reward, trajs):
        return np.mean([reward.trajectory_return(t) for t in trajs])

    assert mean_return(without, demos) < mean_return(without, best)
    assert mean_return(with_demos, demos) > mean_return(with_demos, best)
    # with standardisation on, the demos' states enter it too
    on = {**cfg.__dict__, "normalize_inputs": True}
    std_with, std_without = _new_reward(cfg), _new_reward(cfg)
    regress(std_with, ds, curve, cfg.__class__(**on), seed=0, demos=demos)
    regress(std_without, ds, curve, cfg.__class__(**{**on, "use_demos": False}), seed=0, demos=demos)
    assert not th.allclose(std_with.input_mean, std_without.input_mean)
    # use_demos=False ignores demos passed in
    ignored = _new_reward(cfg)
    regress(ignored, ds, curve, cfg.__class__(**{**cfg.__dict__, "use_demos": False}), seed=0, demos=demos)
    assert all(th.equal(v, without.state_dict()[k]) for k, v in ignored.state_dict().items())


@pytest.mark.parametrize("formulation", ["gather", "prefix"])
def test_demos_with_ranking_rank_above_every_level(state_data, formulation):
    ds, curve, _ = state_data
    demos = _far_demo(np.random.default_rng(12))
    cfg = _config(formulation=formulation, loss="ranking", use_demos=True, iterations=200, n_snippets=600)
    reward = _new_reward(cfg)
    regress(reward, ds, curve, cfg, seed=0, demos=demos)
    top = np.mean([reward.trajectory_return(d.trajectory) for d in ds.at(0.0)])
    assert np.mean([reward.trajectory_return(t) for t in demos]) > top


def test_flush_denormal_is_scoped_to_the_regression(state_data):
    ds, curve, cfg = _small(state_data)
    seen = []
    for caller in (False, True):
        th.set_flush_denormal(caller)
        try:
            if not th.set_flush_denormal(caller) and caller:
                pytest.skip("this CPU cannot flush subnormal floats")
            assert denormals_flushed() is caller
            regress(_new_reward(cfg), ds, curve, cfg, seed=0, progress=lambda *a: seen.append(denormals_flushed()))
            assert denormals_flushed() is caller  # the caller's setting is back
            with flush_denormals(False):
                assert denormals_flushed() is caller
        finally:
            th.set_flush_denormal(False)
    assert seen and all(seen)  # flushed during the regression, whatever the caller had
    assert (th.tensor([1e-30]) * th.tensor([1e-10]))[0] > 0  # and back to IEEE here


@pytest.mark.parametrize("field, value, match", [
    ("loss", "mse", "'regression', 'ranking', 'both'"),
    ("formulation", "cumsum", "'gather', 'prefix'"),
    ("trajectories_per_batch", 0, "trajectories_per_batch"),
    ("ranking_weight", -1.0, "ranking_weight"),
    ("demo_margin", -0.1, "demo_margin"),
    ("use_demos", "yes", "use_demos"),
    ("flush_denormal", 1, "flush_denormal"),
])
def test_new_settings_are_validated(field, value, match):
    with pytest.raises(ConfigError, match=match):
        RegressionConfig(**{field: value})


def test_tiny_weights_and_moments_are_zeroed_and_nothing_else():
    from s3rr_gym.phase3.regression import TINY, _zero_tiny_

    net = th.nn.Sequential(th.nn.Linear(3, 4), th.nn.ReLU(), th.nn.Linear(4, 1))
    opt = th.optim.Adam(net.parameters(), lr=1e-3)
    net(th.ones(2, 3)).sum().backward()
    opt.step()
    w = net[0].weight
    with th.no_grad():
        w[0, 0], w[0, 1], w[0, 2] = 1e-39, -1e-25, 1e-19  # subnormal, tiny, kept
        opt.state[w]["exp_avg"][1, 0] = 1e-40
    before = {k: v.clone() for k, v in net.state_dict().items()}
    _zero_tiny_(net, opt)
    assert w[0, 0] == 0 and w[0, 1] == 0 and float(w[0, 2].detach()) == pytest.approx(1e-19)
    assert opt.state[w]["exp_avg"][1, 0] == 0
    after = net.state_dict()
    for k, v in before.items():
        keep = v.abs() >= TINY
        assert th.equal(after[k][keep], v[keep])
    assert opt.state[w]["step"] > 0  # Adam's step count is left alone


def test_dead_units_weights_decay_into_subnormals_unless_flushed(state_data):
    # the cause of phase 3's slowdown, in miniature: a wide net with many units dead for
    # the whole dataset; L2 + Adam decays their weights exponentially
    ds, curve, _ = state_data
    cfg = _config(hidden_sizes=(64, 64), ensemble_size=1, iterations=800, learning_rate=1e-3, l2=0.1,
                  init_std=0.001, n_snippets=200, formulation="prefix", trajectories_per_batch=1)
    tiny = {}
    rewards = {}
    for flush in (False, True):
        reward, _ = _fit(ds, curve, RegressionConfig(**{**cfg.__dict__, "flush_denormal": flush}))
        tiny[flush] = sum(int(((p != 0) & (p.abs() < 1e-20)).sum()) for p in reward.parameters())
        rewards[flush] = reward
    assert tiny[False] > 0 and tiny[True] == 0
    # and flushing them changes no reward
    t = ds[0].trajectory
    np.testing.assert_allclose(rewards[True].predict(t.obs[:-1], t.acts, t.obs[1:]),
                               rewards[False].predict(t.obs[:-1], t.acts, t.obs[1:]), rtol=1e-5, atol=1e-7)


def test_numpy_predictor_zeroes_subnormal_weights():
    from s3rr_gym.reward.predictor import NumpyRewardPredictor

    reward = LearnedReward(OBS, ACT, hidden_sizes=(8, 8), ensemble_size=2)
    with th.no_grad():
        for net in reward.members:
            net[2].weight[:3] = 1e-39  # as an unflushed regression leaves dead units' weights
    pred = NumpyRewardPredictor(reward)
    for layer in pred.middle:
        for w, _ in layer:
            assert not np.any((w != 0) & (np.abs(w) < np.finfo(np.float32).tiny))
    x = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    with th.no_grad():
        np.testing.assert_allclose(pred(x), reward(th.from_numpy(x)).numpy(), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(pred.single(x[0]), float(reward(th.from_numpy(x[:1]))[0]), rtol=1e-5, atol=1e-6)


def test_gather_formulation_still_learns(state_data):
    # SSRR's own formulation stays available (formulation="gather")
    ds, curve, held = state_data
    reward, res = _fit(ds, curve, _config(formulation="gather"))
    learned, true = _returns(reward, held)
    assert stats.pearsonr(learned, true)[0] > 0.95
    assert all(m["rows_per_iteration"] > T for m in res.members)  # 64 snippets' states, gathered
