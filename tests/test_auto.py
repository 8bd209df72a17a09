"""``degrader="auto"``: choosing among candidate degraders without ground truth.

The candidates are small real degraders built here: each level rolls out a fixed
swing-up controller on Pendulum-v1 with ε-greedy action noise (true returns fall with
ε), scored by a real state-only reward net g(s) = −(θ² + 0.1 θ̇²). The "shuffled"
candidate runs the same levels with its η labels permuted, so its levels are distinct
behaviours whose η says nothing about their quality.
"""

from __future__ import annotations

from typing import Any, Dict, List, Sequence

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from demo_helpers import make_demos
from imitation.data.types import Trajectory
from imitation.rewards.reward_nets import RewardNet
from scipy.stats import spearmanr

from s3rr_gym import AIRLConfig, ConfigError, RegressionConfig, RolloutConfig, S3RRRewardLearner
from s3rr_gym.degraders import DegradationContext, Degrader, LevelResult, LevelSpec, WeightSparsityDegrader
from s3rr_gym.degraders.auto import (
    CRITERIA,
    DEFAULT_WEIGHTS,
    AutoDegrader,
    between_level_share,
    demo_distances,
    distance_span,
    score_candidate,
    weighted_concordance,
)
from s3rr_gym.degraders.registry import available as available_degraders
from s3rr_gym.degraders.registry import get as get_degrader
from s3rr_gym.phase1.airl import ReferenceReward
from s3rr_gym.phase1.rollouts import collect_episodes

ENV = "Pendulum-v1"
ETAS = (0.0, 0.25, 0.5, 0.75, 1.0)
# ε of each η for the shuffled candidate: Spearman(η, ε) = −0.3, so η does not order quality
SHUFFLED_EPS = (0.5, 1.0, 0.0, 0.75, 0.25)


class UprightReward(RewardNet):
    """g(s) = −(θ² + 0.1 θ̇²) from Pendulum's observation (cos θ, sin θ, θ̇)."""

    def forward(self, state, action, next_state, done):
        theta = th.atan2(state[:, 1], state[:, 0])
        return -(theta ** 2 + 0.1 * state[:, 2] ** 2)


def swing_up(obs: np.ndarray) -> np.ndarray:
    """Energy pumping, then a PD catch near the top (true return about −230 from rest)."""
    c, s, w = obs[:, 0], obs[:, 1], obs[:, 2]
    energy = 0.5 * w ** 2 + 15.0 * (c - 1.0)
    pump = np.where(energy < 0.0, 2.0 * np.sign(w + 1e-6), -np.sign(w))
    u = np.where(c > 0.85, -(8.0 * np.arctan2(s, c) + 1.5 * w), pump)
    return np.clip(u, -2.0, 2.0)[:, None].astype(np.float32)


class ActionNoise(Degrader):
    """Level η: the swing-up controller, a uniform random action with probability ε = η."""

    name = "action_noise"
    description = "test: a fixed controller with epsilon-greedy action noise"
    epsilons = ETAS

    def levels(self, demos: Sequence[Any]) -> List[LevelSpec]:
        return [LevelSpec(eta=e, params={"epsilon": float(x), "index": i})
                for i, (e, x) in enumerate(zip(ETAS, self.epsilons))]

    def run_level(self, spec: LevelSpec, demos, ctx: DegradationContext, shared) -> LevelResult:
        rng = np.random.default_rng(ctx.level_seed(int(spec.params["index"])))
        eps = float(spec.params["epsilon"])
        low, high = -2.0, 2.0

        def act(obs):
            a = swing_up(obs)
            mask = rng.random(len(obs)) < eps
            a[mask] = rng.uniform(low, high, size=(int(mask.sum()), 1))
            return a

        trajs = collect_episodes(act, ctx.env_fn(), ctx.rollout.rollouts_per_level, seed=1000)
        return LevelResult(spec, tuple(trajs), None, {"epsilon": eps})

    def reference_reward(self, results, shared):
        env = gym.make(ENV)
        net = UprightReward(env.observation_space, env.action_space)
        env.close()
        return ReferenceReward(net), "upright state cost"

    def config(self) -> Dict[str, Any]:
        return {"epsilons": list(self.epsilons)}


class ShuffledActionNoise(ActionNoise):
    name = "shuffled_noise"
    epsilons = SHUFFLED_EPS


def controller_demos(n: int = 3):
    """The demonstrator: the swing-up controller without noise (from other start states
    than the levels' rollouts)."""
    return collect_episodes(swing_up, lambda: gym.make(ENV), n, seed=500)


DEMOS = controller_demos()


def context(rollouts: int = 4, seed: int = 0) -> DegradationContext:
    return DegradationContext(env_id=ENV, env_kwargs={}, airl=AIRLConfig(),
                              rollout=RolloutConfig(rollouts_per_level=rollouts), seed=seed)


@pytest.fixture(scope="module")
def picked():
    auto = AutoDegrader([ShuffledActionNoise(), ActionNoise()])  # the informative one second
    return auto, auto.degrade(DEMOS, context())


def _by_source(decision):
    return {c["source"]: c for c in decision["candidates"]}


def test_auto_picks_the_informative_degrader(picked):
    auto, out = picked
    decision = out.shared_stats["auto"]
    assert decision["chosen"] == "action_noise" and decision["kept"] == ["action_noise"]
    scores = _by_source(decision)
    good, bad = scores["action_noise"], scores["shuffled_noise"]
    assert good["score"] > bad["score"] + 0.3
    # the informative levels step away from the demos as eta grows, the shuffled do not
    assert spearmanr(good["levels"], good["level_distances"]).statistic == pytest.approx(1.0)
    assert spearmanr(bad["levels"], bad["level_distances"]).statistic < 0.5
    assert good["criteria"]["distance_order"] > 0.5 > bad["criteria"]["distance_order"]
    assert good["criteria"]["distance_span"] > bad["criteria"]["distance_span"]
    # the reference-reward criteria are reported (weight 0): the shuffled levels are
    # distinct behaviours (separated) but not ordered by eta
    assert good["level_spearman"] == pytest.approx(-1.0) and bad["level_spearman"] > -0.5
    assert good["criteria"]["concordance"] > 0.5 > bad["criteria"]["concordance"]
    assert bad["separation"] > 0.5
    assert good["curve"]["method"] in ("sigmoid", "isotonic") and bad["curve"]["method"] != "sigmoid"
    assert set(good["criteria"]) == set(CRITERIA)
    assert "action_noise scored" in decision["reason"] and "shuffled_noise" in decision["reason"]
    # the kept levels are the chosen candidate's own, scored by its own reference
    assert [lv.spec.eta for lv in out.levels] == list(ETAS)
    assert all(lv.spec.params["epsilon"] == lv.spec.eta for lv in out.levels)
    assert all(lv.stats["source"] == "action_noise" for lv in out.levels)
    assert out.reference_source == "auto -> action_noise: upright state cost"
    assert set(out.run_info["candidates"]) == {"action_noise", "shuffled_noise"}


def test_scores_are_those_of_the_ground_truth_ordering(picked):
    # sanity of the synthetic case against the ground truth that auto never saw: true
    # returns fall with eta for the informative candidate only
    _, out = picked
    true = [np.mean([t.rews.sum() for t in lv.trajectories]) for lv in out.levels]
    assert spearmanr(ETAS, true).statistic == pytest.approx(-1.0)
    shuffled = ShuffledActionNoise()
    levels = [shuffled.run_level(s, [], context(), None) for s in shuffled.levels([])]
    true_shuffled = [np.mean([t.rews.sum() for t in lv.trajectories]) for lv in levels]
    assert spearmanr(ETAS, true_shuffled).statistic > 0.0
    ref, _ = shuffled.reference_reward(levels, None)
    again = score_candidate("shuffled_noise", levels, ref, demos=DEMOS)
    assert again.score == pytest.approx(_by_source(out.shared_stats["auto"])["shuffled_noise"]["score"])


def test_auto_in_the_learner_records_its_choice():
    learner = S3RRRewardLearner(
        seed=0, progress=False, rollout=RolloutConfig(rollouts_per_level=3),
        regression=RegressionConfig(hidden_sizes=(16,), ensemble_size=1, iterations=20, n_snippets=100,
                                    snippet_min_length=10, snippet_max_length=60),
    )
    result = learner.fit(DEMOS, ENV, degrader=AutoDegrader([ShuffledActionNoise(), ActionNoise()]))
    diag = result.diagnostics
    assert diag["degrader"] == "auto"
    assert diag["shared_airl"]["auto"]["chosen"] == "action_noise"
    assert {d.source for d in result.dataset} == {"action_noise"}
    assert result.dataset.levels == ETAS
    assert [c["source"] for c in diag["degrader_config"]["candidates"]] == ["shuffled_noise", "action_noise"]
    # phase 2 on the chosen levels keeps their order
    assert np.all(np.diff(result.curve(np.array(ETAS))) < 0)


def test_pool_mode_keeps_the_informative_candidates_only():
    auto = AutoDegrader([ActionNoise(), ShuffledActionNoise(), ActionNoise()], mode="pool")
    out = auto.degrade(DEMOS, context(rollouts=2, seed=1))
    decision = out.shared_stats["auto"]
    assert decision["kept"] == ["action_noise[0]", "action_noise[2]"]
    assert decision["chosen"] in decision["kept"] and "pooled" in decision["reason"]
    assert len(out.levels) == 2 * len(ETAS)
    assert {lv.stats["source"] for lv in out.levels} == {"action_noise[0]", "action_noise[2]"}


def test_the_degrader_interface_path_chooses_the_same(tmp_path):
    # AutoDegrader is also a plain Degrader: run through the base class's degrade (one
    # pooled set of units), its reference_reward hook makes the same choice
    auto = AutoDegrader([ShuffledActionNoise(), ActionNoise()])
    out = Degrader.degrade(auto, DEMOS, context(rollouts=2))
    assert len(out.levels) == 2 * len(ETAS)
    assert out.reference_source == "auto -> action_noise: upright state cost"
    # checkpoints: one folder per candidate, reused by a second run
    first = auto.degrade(DEMOS, context(rollouts=2), checkpoint_dir=tmp_path)
    assert {p.name for p in tmp_path.iterdir()} == {"action_noise", "shuffled_noise"}
    second = auto.degrade(DEMOS, context(rollouts=2), checkpoint_dir=tmp_path)
    for source in ("action_noise", "shuffled_noise"):
        assert second.run_info["candidates"][source]["ran"] == []
        assert len(second.run_info["candidates"][source]["reused"]) == len(ETAS)
    assert second.shared_stats["auto"] == first.shared_stats["auto"]


def test_weighted_concordance_and_between_level_share():
    etas = np.repeat([0.0, 0.5, 1.0], 2)
    assert weighted_concordance(etas, -etas) == pytest.approx(1.0)
    assert weighted_concordance(etas, etas) == pytest.approx(0.0)
    assert weighted_concordance(etas, np.zeros(6)) == pytest.approx(0.5)
    assert np.isnan(weighted_concordance(np.zeros(3), np.arange(3.0)))
    # pairs (0, .5) wrong, (0, 1) wrong, (.5, 1) right; the wide pair weighs twice a
    # narrow one: 0.5 / (0.5 + 1 + 0.5), not the unweighted 1/3
    assert weighted_concordance([0.0, 0.5, 1.0], [1.0, 3.0, 2.0]) == pytest.approx(0.25)
    assert between_level_share(etas, -etas) == pytest.approx(1.0)
    assert between_level_share(etas, np.array([1.0, -1.0] * 3)) == pytest.approx(0.0)
    assert np.isnan(between_level_share(etas, np.ones(6)))


def test_demo_distances_and_span():
    demos = controller_demos(2)
    near = demos[:1]
    noisy = ActionNoise().run_level(LevelSpec(eta=1.0, params={"epsilon": 1.0, "index": 0}), DEMOS, context(2), None)
    d_near = demo_distances(demos, near)
    d_far = demo_distances(demos, noisy.trajectories)
    assert d_near[0] < 0.05 < d_far.min()  # a demo itself sits on the demos
    assert np.all(np.isnan(demo_distances([], near)))
    assert demo_distances(demos, []).shape == (0,)
    # deterministic (a seeded subsample), and the subsample caps change little
    assert np.array_equal(demo_distances(demos, noisy.trajectories), d_far)
    capped = demo_distances(demos, noisy.trajectories, max_demo_states=100, max_states=50)
    assert np.all(capped > 0.5 * d_far)
    with pytest.raises(ConfigError, match="observation dims"):
        demo_distances(demos, [Trajectory(obs=np.zeros((3, 5)), acts=np.zeros((2, 1)), infos=None, terminal=True)])
    etas = np.repeat([0.0, 0.5, 1.0], 2)
    assert distance_span(etas, np.array([1.0, 1.0, 2.0, 2.0, 4.0, 4.0])) == pytest.approx(0.75)
    assert distance_span(etas, np.array([4.0, 4.0, 2.0, 2.0, 1.0, 1.0])) == 0.0  # farther at low eta
    assert np.isnan(distance_span(np.zeros(3), np.ones(3)))
    assert np.isnan(distance_span(etas, np.full(6, np.nan)))


def test_without_demos_the_distance_criteria_score_zero_and_say_so():
    out = AutoDegrader([ShuffledActionNoise(), ActionNoise()]).degrade([], context(rollouts=2))
    decision = out.shared_stats["auto"]
    assert all(c["score"] == 0.0 for c in decision["candidates"])
    assert "no demos were given" in decision["reason"]
    # the reference-reward criteria can still choose, when a user weighs them
    by_g = AutoDegrader([ShuffledActionNoise(), ActionNoise()],
                        weights={"monotonicity": 1, "concordance": 1, "fit": 1, "separation": 1})
    assert by_g.degrade([], context(rollouts=2)).shared_stats["auto"]["chosen"] == "action_noise"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"candidates": "noise"}, "list of candidate"),
        ({"candidates": []}, "at least one"),
        ({"candidates": ["nope"]}, "unknown degrader"),
        ({"candidates": [AutoDegrader(["noise"])]}, "cannot be a candidate"),
        ({"mode": "vote"}, "'select', 'pool'"),
        ({"weights": {"fit": 1.0, "luck": 1.0}}, "luck"),
        ({"weights": {"fit": -1.0}}, "-1.0"),
        ({"weights": {"fit": 0.0}}, "at least one weight"),
        ({"pool_fraction": 0.0}, "pool_fraction"),
        ({"curve": {"method": "isotonic"}}, "CurveConfig"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises((ConfigError, ValueError), match=match) as info:
        AutoDegrader(**kwargs)
    assert isinstance(info.value, ValueError)


def test_defaults_and_registry_name():
    from s3rr_gym.degraders import available

    auto = AutoDegrader()
    # every installed degrader but auto: the built-ins first, then plugins
    assert auto.sources[:4] == ("noise", "weight_sparsity", "model_capacity", "demo_reduction")
    assert set(auto.sources) == set(available()) - {"auto"}
    cfg = auto.config()
    # the documented defaults, written out (not read back from the constant)
    assert cfg["mode"] == "select"
    assert cfg["weights"] == {"distance_order": 1.0, "distance_span": 1.0, "monotonicity": 0.0,
                              "concordance": 0.0, "fit": 0.0, "separation": 0.0}
    assert cfg["weights"] is not DEFAULT_WEIGHTS  # a copy: the caller cannot change the default
    # the registry name: the entry point "auto" builds this class, with the same defaults
    from_registry = get_degrader("auto")
    assert type(from_registry) is AutoDegrader and from_registry.config() == cfg
    assert "auto" in available_degraders()
    assert [lv.params["source"] for lv in auto.levels(make_demos([20] * 10))][:1] == ["noise"]


def test_candidates_stay_within_the_cost_limit_and_the_skipped_are_listed():
    from s3rr_gym import AIRLConfig, RolloutConfig
    from s3rr_gym.degraders import DegradationContext

    demos = make_demos([20] * 10)
    ctx = DegradationContext(env_id="Pendulum-v1", env_kwargs={}, airl=AIRLConfig(), rollout=RolloutConfig(), seed=0)
    auto = AutoDegrader(["noise", "weight_sparsity", "model_capacity", "demo_reduction"])
    kept, skipped, costs = auto.within_cost(demos, ctx)
    # noise pays the base run; each fine-tune candidate adds its levels x 0.25 runs (demo_reduction
    # has 4 levels on 200 transitions: all, 100, 30, 10)
    assert [s for _, s in kept] == ["noise", "weight_sparsity", "model_capacity", "demo_reduction"] and not skipped
    assert costs == {"noise": 1.0, "weight_sparsity": 1.25, "model_capacity": 1.25, "demo_reduction": 1.0}
    # the paper's procedure: a fresh run per level, so a limit of 6 keeps noise + one S3RR degrader
    paper = AutoDegrader(["noise", WeightSparsityDegrader(procedure="scratch"), "model_capacity"], cost_limit=6.0)
    kept, skipped, _ = paper.within_cost(demos, ctx)
    assert [s for _, s in kept] == ["noise", "weight_sparsity"]
    assert skipped == [{"source": "model_capacity", "cost": 1.25}]
    with pytest.raises(ConfigError, match="cost_limit"):
        AutoDegrader(cost_limit=0)
