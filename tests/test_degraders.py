"""The built-in S3RR degraders (demo_reduction, model_capacity, weight_sparsity) and the
composite: schedules and η, the work each level really does, reference rewards, and
end-to-end fits with a tiny budget on Pendulum-v1."""

from __future__ import annotations

from typing import List

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from demo_helpers import make_demos
from paper_procedure import DemoReductionDegrader, ModelCapacityDegrader, WeightSparsityDegrader
from torch import nn

from s3rr_gym import (
    AIRLConfig,
    ConfigError,
    PPOConfig,
    RegressionConfig,
    RolloutConfig,
    S3RRRewardLearner,
    UnknownDegraderError,
)
from s3rr_gym.degraders import (
    CompositeDegrader,
    DegradationContext,
    LevelSpec,
    NoiseDegrader,
    resolve,
)
from s3rr_gym.degraders.multi_run import DEFAULT_CROSS_NOISE, crossed_eta
from s3rr_gym.degraders.weight_sparsity import L1Adam, actor_sparsity, actor_weights

ENV = "Pendulum-v1"


def tiny_airl(**changes) -> AIRLConfig:
    kwargs = dict(
        total_timesteps=128, n_envs=2, demo_batch_size=32, n_disc_updates_per_round=1,
        ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=1, net_arch=(8,)),
        reward_hid_sizes=(8,), potential_hid_sizes=(8,),
    )
    kwargs.update(changes)
    return AIRLConfig(**kwargs)


ROLLOUT = RolloutConfig(rollouts_per_level=1, max_episode_steps=25)


def tiny_learner(**changes) -> S3RRRewardLearner:
    return S3RRRewardLearner(
        seed=0, progress=False, airl=changes.pop("airl", tiny_airl()), rollout=ROLLOUT,
        regression=RegressionConfig(
            hidden_sizes=(8,), ensemble_size=1, iterations=5, n_snippets=40,
            snippet_min_length=5, snippet_max_length=20,
        ),
        **changes,
    )


def context(airl: AIRLConfig = None, seed: int = 0) -> DegradationContext:
    return DegradationContext(env_id=ENV, env_kwargs={}, airl=airl or tiny_airl(), rollout=ROLLOUT, seed=seed)


def n_linear(module: nn.Module) -> List[int]:
    """Output widths of the ``nn.Linear`` layers of a module, in order."""
    return [m.out_features for m in module.modules() if isinstance(m, nn.Linear)]


# --------------------------------------------------------------------------------------
# demo_reduction


def test_demo_reduction_default_schedule_counts_transitions():
    demos = make_demos([100] * 10)
    specs = DemoReductionDegrader().levels(demos)
    assert [s.params["transitions"] for s in specs] == [1000, 300, 100, 30, 10]
    # log-spaced between every transition (1000) and the fewest (10)
    assert [s.eta for s in specs] == pytest.approx([0.0, np.log(1000 / 300) / np.log(100), 0.5,
                                                    np.log(1000 / 30) / np.log(100), 1.0])
    # every level walks one permutation of the demos (seeded by subset_seed, default 0)
    # in its order, taking whole demos and a prefix of the last one it needs
    perm = [int(j) for j in np.random.default_rng(0).permutation(10)]
    assert perm != sorted(perm)  # the order below is the permutation's, not the demos'
    for s in specs:
        n = s.params["transitions"]
        k = -(-n // 100)  # ceil: demos of 100 transitions each
        assert s.params["demo_indices"] == perm[:k]
        assert s.params["lengths"] == [100] * (k - 1) + [n - 100 * (k - 1)]
    # fewer transitions than a level: that level is left out
    assert [s.params["transitions"] for s in DemoReductionDegrader().levels(make_demos([50, 40]))] == [90, 30, 10]


def test_demo_reduction_paper_schedule_follows_the_formula():
    specs = DemoReductionDegrader(counts=(1, 3, 6, 10)).levels(make_demos([3] * 10))
    counts = [s.params["n_demos"] for s in specs]
    assert counts == [10, 6, 3, 1]
    # eta = (N - n) / (N - 1) with N = 10: 0, 4/9, 7/9, 1 (the paper rounds to 0.44, 0.78)
    assert [s.eta for s in specs] == pytest.approx([0.0, 4 / 9, 7 / 9, 1.0])
    for s in specs:
        idx = s.params["demo_indices"]
        assert len(idx) == s.params["n_demos"] == len(set(idx)) and all(0 <= j < 10 for j in idx)
    # nested subsets: a smaller level never holds a demo a larger one lacks
    sets = [set(s.params["demo_indices"]) for s in specs]
    assert all(small <= big for big, small in zip(sets, sets[1:]))


def test_demo_reduction_subsets_depend_only_on_the_subset_seed():
    demos = make_demos([3] * 10)
    def pick(seed):
        return [s.params["demo_indices"] for s in DemoReductionDegrader(subset_seed=seed).levels(demos)]

    assert pick(3) == pick(3)
    assert any(pick(3)[i] != pick(4)[i] for i in (0, 1, 2, 3))


def test_demo_reduction_refuses_too_few_demos_before_any_work():
    deg = DemoReductionDegrader(counts=(1, 3, 6, 10))
    with pytest.raises(ConfigError, match=r"needs 10 demos but 4 were given"):
        deg.levels(make_demos([3] * 4))
    with pytest.raises(ConfigError, match="needs more than 10 demo transitions"):
        tiny_learner().fit(make_demos([3] * 3), ENV, degrader=DemoReductionDegrader())
    with pytest.raises(ConfigError, match="not both"):
        DemoReductionDegrader(counts=(1, 2), transitions=(10, 20))


@pytest.mark.parametrize("counts", [(3,), (2, 2), (0, 2), (1.5, 3), "abc"])
def test_demo_reduction_rejects_bad_schedules(counts):
    with pytest.raises(ConfigError):
        DemoReductionDegrader(counts=counts)


def test_demo_reduction_fit_trains_each_level_on_exactly_its_demos():
    lengths = [11, 13, 17, 19]  # every subset has its own transition count
    demos = make_demos(lengths)
    deg = DemoReductionDegrader(counts=(1, 2, 4), subset_seed=1)
    result = tiny_learner().fit(demos, ENV, degrader=deg)
    levels = result.diagnostics["levels"]
    assert [lv["eta"] for lv in levels] == pytest.approx([0.0, 2 / 3, 1.0])
    for lv in levels:
        idx = lv["params"]["demo_indices"]
        assert lv["airl"]["n_demos"] == lv["params"]["n_demos"] == len(idx)
        assert lv["airl"]["demo_transitions"] == sum(lengths[j] for j in idx)
    assert result.dataset.levels == pytest.approx((0.0, 2 / 3, 1.0))
    assert {d.source for d in result.dataset} == {"demo_reduction"}
    assert "eta=0" in result.diagnostics["reference_reward"]


# --------------------------------------------------------------------------------------
# model_capacity


def test_model_capacity_default_schedule_narrows_two_layers():
    specs = ModelCapacityDegrader().levels([])
    assert [(s.params["width"], round(s.eta, 2)) for s in specs] == [(32, 0.0), (8, 0.4), (4, 0.6), (2, 0.8), (1, 1.0)]
    assert all(s.params["hidden_sizes"] == [s.params["width"]] * 2 for s in specs)


def test_model_capacity_paper_schedule():
    specs = ModelCapacityDegrader(layers=(1, 2, 3, 4, 5), width=4).levels([])
    assert [(s.params["layers"], s.eta) for s in specs] == [(5, 0.0), (4, 0.25), (3, 0.5), (2, 0.75), (1, 1.0)]
    assert all(s.params["hidden_sizes"] == [4] * s.params["layers"] for s in specs)
    assert ModelCapacityDegrader(layers=(1, 2)).config()["width"] == 4  # the paper's HalfCheetah width


@pytest.mark.parametrize("kwargs", [dict(layers=(2,)), dict(layers=(0, 1)), dict(layers=(1, 2), width=0),
                                    dict(layers=(1, 2), width=2.5), dict(width=8),
                                    dict(layers=(1, 2), widths=(1, 2))])
def test_model_capacity_rejects_bad_settings(kwargs):
    with pytest.raises(ConfigError):
        ModelCapacityDegrader(**kwargs)


def test_model_capacity_builds_networks_of_the_counted_depth_and_scores_with_the_deepest():
    demos = make_demos([20, 20])
    deg = ModelCapacityDegrader(layers=(1, 3), width=5)
    ctx = context()
    results = [deg.run_level(s, demos, ctx, deg.prepare(demos, ctx)) for s in deg.levels(demos)]
    for r in results:
        L, run = r.spec.params["layers"], r.airl
        policy = run.policy.policy
        assert n_linear(policy.mlp_extractor.policy_net) == [5] * L  # pi
        assert n_linear(policy.mlp_extractor.value_net) == [5] * L  # vf
        shaped = run.reward_net.base  # NormalizedRewardNet -> BasicShapedRewardNet
        assert n_linear(shaped.base) == [5] * L + [1]  # g(s)
        assert n_linear(shaped.potential) == [5] * L + [1]  # h(s)
        assert run.stats["n_demos"] == 2
    ref, source = deg.reference_reward(results, None)
    deepest = next(r for r in results if r.spec.eta == 0.0)
    assert ref is deepest.airl.reference_reward and "eta=0" in source

    # reference override: a callable, and a fixed ReferenceReward
    shallow = next(r for r in results if r.spec.eta == 1.0).airl.reference_reward
    pick = ModelCapacityDegrader(layers=(1, 3), width=5, reference=lambda rs: (shallow, "shallowest"))
    assert pick.reference_reward(results, None) == (shallow, "shallowest")
    fixed = ModelCapacityDegrader(layers=(1, 3), reference=shallow)
    assert fixed.reference_reward(results, None)[0] is shallow
    with pytest.raises(ConfigError):
        ModelCapacityDegrader(reference="highest_eta")


def test_model_capacity_fit_yields_its_levels():
    result = tiny_learner().fit(make_demos([20, 20]), ENV, degrader=ModelCapacityDegrader(layers=(1, 2, 3)))
    levels = result.diagnostics["levels"]
    assert [(lv["params"]["layers"], lv["eta"]) for lv in levels] == [(3, 0.0), (2, 0.5), (1, 1.0)]
    assert result.dataset.levels == (0.0, 0.5, 1.0)
    assert len(result.dataset) == 3 * ROLLOUT.rollouts_per_level


# --------------------------------------------------------------------------------------
# weight_sparsity


def test_weight_sparsity_schedules():
    paper = WeightSparsityDegrader(lambdas="paper").levels([])
    assert [(s.params["l1"], s.eta) for s in paper] == [
        (100.0, 1.0), (10.0, 0.75), (1.0, 0.5), (0.1, 0.25), (0.01, 0.0)
    ]
    stock = WeightSparsityDegrader(lambdas="calibrated_stock").levels([])
    lams = [s.params["l1"] for s in stock]
    # calibrated to the measured useful range under Adam with the stock round (0.003 .. 0.3),
    # about geometric
    assert max(lams) == pytest.approx(0.3) and min(lams) == pytest.approx(0.003)
    ratios = np.array(lams[:-1]) / np.array(lams[1:])
    assert np.all((ratios > 2.5) & (ratios < 4.0))
    # "calibrated_x5" keeps the stock round's total shrinkage (lr * lambda per optimiser
    # step) for the fast round's 4.9x fewer PPO optimiser steps
    x5 = WeightSparsityDegrader(lambdas="calibrated_x5").levels([])
    assert [s.params["l1"] for s in x5] == pytest.approx([5 * lam for lam in lams])
    # the default spans the measured step of the fast round: no effect at 0.5, a zeroed
    # actor at 0.9
    default = WeightSparsityDegrader().levels([])
    assert [s.params["l1"] for s in default] == pytest.approx([0.9, 0.8, 0.7, 0.6, 0.5])
    assert [s.eta for s in default] == [1.0, 0.75, 0.5, 0.25, 0.0]
    assert all(s.params["penalty"] == "proximal" for s in default)
    with pytest.raises(ConfigError, match="unknown lambda schedule"):
        WeightSparsityDegrader(lambdas="tiny")
    with pytest.raises(ConfigError):
        WeightSparsityDegrader(lambdas=(1.0, -1.0))
    with pytest.raises(ConfigError):
        WeightSparsityDegrader(penalty="l2")


def test_l1adam_proximal_step_soft_thresholds_only_the_chosen_parameters():
    w = nn.Parameter(th.tensor([0.5, -0.5, 1e-5, 0.05, -0.3]))
    other = nn.Parameter(th.tensor([0.5, 1e-5]))
    opt = L1Adam([w, other], lr=0.1, l1=1.0)
    with pytest.raises(RuntimeError, match="set_l1_params"):
        opt.step()
    opt.set_l1_params([w])
    w.grad, other.grad = th.zeros(5), th.zeros(2)  # Adam moves nothing on a zero gradient
    opt.step()
    # threshold lr * l1 = 0.1: sign(w) * max(|w| - 0.1, 0)
    assert w.detach().numpy() == pytest.approx([0.4, -0.4, 0.0, 0.0, -0.2])
    assert other.detach().numpy() == pytest.approx([0.5, 1e-5])
    opt.param_groups[0]["lr"] = 0.2  # SB3's schedule changes lr in place; the threshold follows
    opt.step()
    assert w.detach().numpy() == pytest.approx([0.2, -0.2, 0.0, 0.0, 0.0], abs=1e-6)  # float32


def test_l1adam_subgradient_mode_adds_lambda_sign_before_adam():
    w = nn.Parameter(th.tensor([0.5, -0.5]))
    opt = L1Adam([w], lr=0.1, l1=3.0, penalty="subgradient")
    opt.set_l1_params([w])
    w.grad = th.zeros(2)
    opt.step()
    # Adam's first step on gradient g = 3 sign(w) is lr * g / |g| = 0.1 sign(w)
    assert w.detach().numpy() == pytest.approx([0.4, -0.4], abs=1e-6)


def test_larger_lambda_gives_a_sparser_actor_and_leaves_the_critic_alone():
    # 2 rounds x 2 minibatches x 5 epochs = 20 Adam steps; with lambda = 300 the
    # proximal threshold removes lr * 300 = 0.14 a step, 2.8 in all: more than any
    # initial actor weight (orthogonal init, gain <= sqrt 2), and Adam can regrow a
    # zeroed weight by at most about lr = 4.7e-4 < 1e-3 a step. With lambda = 1e-4 the
    # threshold totals 1e-6: only weights born near zero count.
    airl = tiny_airl(total_timesteps=256, ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=5, net_arch=(8,)))
    demos = make_demos([20, 20])
    deg = WeightSparsityDegrader(lambdas=(300.0, 1e-4))
    ctx = context(airl)
    res = {r.spec.params["l1"]: r for r in (deg.run_level(s, demos, ctx, None) for s in deg.levels(demos))}
    big, small = res[300.0], res[1e-4]
    assert big.stats["actor_sparsity"] >= 0.9
    assert small.stats["actor_sparsity"] <= 0.2
    # the stat is what it says: the fraction of actor weights with |w| < 1e-3
    flat = th.cat([w.detach().reshape(-1) for w in actor_weights(big.airl.policy.policy)])
    assert big.stats["actor_sparsity"] == pytest.approx(float((flat.abs() < 1e-3).double().mean()))
    assert big.stats["actor_weights"] == 3 * 8 + 8 * 1  # Pendulum: obs 3 -> 8 -> action 1
    # the critic is not penalised
    critic = [m.weight for m in big.airl.policy.policy.mlp_extractor.value_net.modules() if isinstance(m, nn.Linear)]
    assert float((th.cat([c.detach().reshape(-1) for c in critic]).abs() < 1e-3).double().mean()) < 0.2
    assert actor_sparsity(small.airl.policy.policy)["actor_sparsity"] == pytest.approx(small.stats["actor_sparsity"])


def test_weight_sparsity_fit_yields_its_levels_with_sparsity():
    result = tiny_learner().fit(make_demos([20, 20]), ENV, degrader=WeightSparsityDegrader())
    levels = result.diagnostics["levels"]
    assert [(lv["params"]["l1"], lv["eta"]) for lv in levels] == [
        (0.5, 0.0), (0.6, 0.25), (0.7, 0.5), (0.8, 0.75), (0.9, 1.0)
    ]
    assert all(0.0 <= lv["stats"]["actor_sparsity"] <= 1.0 for lv in levels)
    assert result.dataset.levels == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert result.diagnostics["degrader_config"]["schedule"] == "calibrated"


# --------------------------------------------------------------------------------------
# composite


def test_fit_with_a_list_pools_levels_and_keeps_each_source():
    demos = make_demos([12] * 10)
    from s3rr_gym.degraders import DemoReductionDegrader as PackageDemoReduction  # its defaults, not the paper's

    # cross_order="formula": every crossed copy at its formula eta (the default may leave them out, as here)
    result = tiny_learner().fit(demos, ENV, degrader=["noise", PackageDemoReduction(cross_order="formula")])
    by_source = {}
    for d in result.dataset:
        by_source.setdefault(d.source, []).append(d.eta)
    assert set(by_source) == {"noise", "demo_reduction"}
    assert sorted(by_source["noise"]) == pytest.approx([round(0.05 * i, 2) for i in range(20)])
    # the default transition schedule on 120 transitions: 120, 100, 30, 10, log-spaced, at
    # eta x 0.8 below the default random level at eta = 1; each trained level also played
    # epsilon-greedy at the default cross_noise (0.3, 0.55, 0.9)
    own = [0.0, 0.8 * np.log(120 / 100) / np.log(12), 0.8 * np.log(120 / 30) / np.log(12), 0.8]
    crossed = [crossed_eta(eta, eps) for eta in own for eps in DEFAULT_CROSS_NOISE]
    assert sorted(by_source["demo_reduction"]) == pytest.approx(sorted(own + crossed + [1.0]))
    # one reference reward (the first child's) scores every trajectory
    assert result.diagnostics["reference_reward"].startswith("noise:")
    assert result.diagnostics["degrader"] == "composite"
    assert [c["name"] for c in result.diagnostics["degrader_config"]["children"]] == ["noise", "demo_reduction"]
    sources = {lv["source"] for lv in result.diagnostics["levels"]}
    assert sources == {"noise", "demo_reduction"}


def test_composite_levels_reference_choice_and_duplicate_names():
    demos = make_demos([15, 15])
    comp = CompositeDegrader(
        [NoiseDegrader(levels=(0.0, 1.0)), ModelCapacityDegrader(layers=(1, 2))], reference=1
    )
    specs = comp.levels(demos)
    assert [(s.params["source"], s.eta) for s in specs] == [
        ("noise", 0.0), ("noise", 1.0), ("model_capacity", 0.0), ("model_capacity", 1.0)
    ]
    ctx = context()
    out = comp.degrade(demos, ctx)
    assert [r.stats["source"] for r in out.levels] == ["noise", "noise", "model_capacity", "model_capacity"]
    capacity0 = next(r for r in out.levels if r.stats["source"] == "model_capacity" and r.spec.eta == 0.0)
    assert out.reference_reward is capacity0.airl.reference_reward
    assert out.reference_source.startswith("model_capacity:")
    twin = CompositeDegrader([NoiseDegrader(levels=(0.0, 1.0)), NoiseDegrader(levels=(0.0, 0.5))])
    assert twin.sources == ("noise[0]", "noise[1]")
    with pytest.raises(ConfigError):
        CompositeDegrader(["noise"], reference=3)
    with pytest.raises(ConfigError):
        CompositeDegrader([])
    with pytest.raises(UnknownDegraderError, match="available"):
        CompositeDegrader(["noise", "no_such_degrader"])


def test_resolve_turns_a_list_into_a_composite():
    comp = resolve(["noise", ModelCapacityDegrader(layers=(1, 2))])
    assert isinstance(comp, CompositeDegrader)
    assert [type(c) for c in comp.children] == [NoiseDegrader, ModelCapacityDegrader]
    with pytest.raises(UnknownDegraderError):
        resolve([["noise"]])
    joined = resolve("weight_sparsity+noise")  # the same from one string (the CLI's --degrader)
    assert isinstance(joined, CompositeDegrader) and joined.sources == ("weight_sparsity", "noise")
    assert [c.name for c in joined.children] == ["weight_sparsity", "noise"]
    for bad in ("noise+", "+noise", "noise++weight_sparsity"):
        with pytest.raises(UnknownDegraderError, match="join registered names"):
            resolve(bad)
    with pytest.raises(UnknownDegraderError):
        resolve("noise+no_such_degrader")


def test_level_specs_are_plain_json():
    import json

    demos = make_demos([5] * 10)
    for deg in (DemoReductionDegrader(), ModelCapacityDegrader(), WeightSparsityDegrader(),
                CompositeDegrader(["noise", "demo_reduction"])):
        for s in deg.levels(demos):
            assert json.loads(json.dumps(dict(s.params))) == dict(s.params)
            assert isinstance(s, LevelSpec)
        json.dumps(deg.config())


def test_rollout_env_kwargs_change_the_rollouts_only_and_old_fingerprints_stay():
    """RolloutConfig.env_kwargs: gymnasium.make arguments for the degraded policies' rollouts
    (e.g. more varied starts); AIRL trains without them, and a fit without them keeps the
    phase-1 fingerprint it had before the setting existed."""
    import dataclasses

    from s3rr_gym.phase1.checkpoint import fit_arguments

    demos = make_demos([20, 20])
    noise = NoiseDegrader(levels=(0.0, 1.0))
    plain = noise.degrade(demos, context())
    varied_ctx = dataclasses.replace(context(), rollout=ROLLOUT.replace(env_kwargs={"g": 2.0}))
    varied = noise.degrade(demos, varied_ctx)
    obs = np.random.default_rng(0).normal(size=(8, 3)).astype(np.float32)
    assert np.array_equal(plain.reference_reward(obs), varied.reference_reward(obs))  # the same AIRL run
    assert not np.array_equal(plain.levels[0].trajectories[0].obs, varied.levels[0].trajectories[0].obs)
    args = fit_arguments(noise, demos, context(), noise.levels(demos))
    assert set(args["rollout"]) == {"rollouts_per_level", "max_episode_steps"}  # as before the setting
    assert fit_arguments(noise, demos, varied_ctx, noise.levels(demos))["rollout"]["env_kwargs"] == {"g": 2.0}
    assert hash(ROLLOUT.replace(env_kwargs={"g": 2.0})) == hash(ROLLOUT.replace(env_kwargs={"g": 2.0}))
    with pytest.raises(ConfigError, match="RolloutConfig.env_kwargs"):
        RolloutConfig(env_kwargs=[("g", 2.0)])


class _EndsEarly(gym.Env):
    """A 1-d env whose episode ends after ``lengths[k]`` steps on its k-th reset."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, lengths):
        self.lengths, self.resets, self.t = list(lengths), 0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.n, self.resets, self.t = self.lengths[min(self.resets, len(self.lengths) - 1)], self.resets + 1, 0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        return np.array([float(self.t)], np.float32), 1.0, self.t >= self.n, False, {}


def test_rollout_warmup_varies_the_starts_keeps_the_time_limit_and_old_fingerprints():
    """RolloutConfig.warmup_steps: random actions before each recorded episode (varied starts
    on any env); the rollouts change, AIRL does not, the env's time limit counts from the
    recorded start, and a fit without it keeps its phase-1 fingerprint."""
    import dataclasses

    from s3rr_gym.phase1.checkpoint import fit_arguments
    from s3rr_gym.phase1.rollouts import RandomWarmup

    demos = make_demos([20, 20])
    noise = NoiseDegrader(levels=(0.0, 1.0))
    plain = noise.degrade(demos, context())
    warm_ctx = dataclasses.replace(context(), rollout=ROLLOUT.replace(warmup_steps=10))
    warm = noise.degrade(demos, warm_ctx)
    again = noise.degrade(demos, warm_ctx)
    obs = np.random.default_rng(0).normal(size=(8, 3)).astype(np.float32)
    assert np.array_equal(plain.reference_reward(obs), warm.reference_reward(obs))  # the same AIRL run
    for lv_plain, lv_warm, lv_again in zip(plain.levels, warm.levels, again.levels):
        assert not np.array_equal(lv_plain.trajectories[0].obs[0], lv_warm.trajectories[0].obs[0])
        assert np.array_equal(lv_warm.trajectories[0].obs, lv_again.trajectories[0].obs)  # seeded
        assert len(lv_warm.trajectories[0]) == len(lv_plain.trajectories[0]) == 25
    assert "warmup_steps" not in fit_arguments(noise, demos, context(), noise.levels(demos))["rollout"]
    assert fit_arguments(noise, demos, warm_ctx, noise.levels(demos))["rollout"]["warmup_steps"] == 10
    assert hash(ROLLOUT.replace(warmup_steps=10)) != hash(ROLLOUT)
    # the time limit counts from the recorded start: Pendulum's 200 steps after a 50-step warm-up
    env = RandomWarmup(gym.make(ENV), 50)
    env.reset(seed=3)
    steps, done = 0, False
    while not done:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        steps, done = steps + 1, term or trunc
    assert steps == 200
    # an episode that ends during the warm-up is drawn again; one that always does is refused
    ends = RandomWarmup(gym.wrappers.TimeLimit(_EndsEarly([2, 3, 50]), 100), 5)
    first, _ = ends.reset(seed=0)
    assert first[0] == 5.0 and ends.unwrapped.resets == 3
    with pytest.raises(ConfigError, match="fewer warm-up steps"):
        RandomWarmup(_EndsEarly([2]), 5, max_tries=3).reset(seed=0)
    with pytest.raises(ConfigError, match="TransformObservation|ObservationWrapper|skip"):
        RandomWarmup(gym.wrappers.ClipAction(gym.make(ENV)), 5)
    unbounded = _EndsEarly([50])
    unbounded.action_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    with pytest.raises(ConfigError, match="bounded action space"):
        RandomWarmup(unbounded, 5)
    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigError, match="warmup_steps"):
            RolloutConfig(warmup_steps=bad)


def test_a_rollout_setting_the_env_cannot_take_fails_before_airl_trains(monkeypatch):
    """S3RRRewardLearner.fit makes and resets the rollouts' env once when RolloutConfig
    changes it, so warmup_steps on an env whose episodes end during the warm-up (or an
    env_kwargs gymnasium.make refuses) fails before phase 1, with the setting named."""
    from s3rr_gym.learner import _check_rollout_env

    gym.register("S3RRTestEndsAtTwo-v0", entry_point=lambda: _EndsEarly([2]), max_episode_steps=50)
    try:
        _check_rollout_env("S3RRTestEndsAtTwo-v0", {}, tiny_airl(), ROLLOUT, 0)  # no rollout setting: nothing made
        _check_rollout_env(ENV, {}, tiny_airl(), ROLLOUT.replace(warmup_steps=5), 0)  # Pendulum takes it
        with pytest.raises(ConfigError, match="warmup_steps=5.*fewer warm-up steps"):
            _check_rollout_env("S3RRTestEndsAtTwo-v0", {}, tiny_airl(), ROLLOUT.replace(warmup_steps=5), 0)
        from imitation.data.types import TrajectoryWithRew

        demos = [TrajectoryWithRew(obs=np.arange(3, dtype=np.float32)[:, None], acts=np.zeros((2, 1), np.float32),
                                   infos=None, terminal=True, rews=np.ones(2, np.float32)) for _ in range(2)]
        learner = tiny_learner()
        learner.rollout = ROLLOUT.replace(warmup_steps=5)

        def no_airl(*args, **kwargs):
            raise AssertionError("AIRL trained before the rollout settings were checked")

        monkeypatch.setattr("s3rr_gym.degraders.base.train_airl", no_airl)
        with pytest.raises(ConfigError, match="fewer warm-up steps"):
            learner.fit(demos, "S3RRTestEndsAtTwo-v0", degrader=NoiseDegrader(levels=(0.0, 1.0)))
    finally:
        gym.registry.pop("S3RRTestEndsAtTwo-v0", None)
