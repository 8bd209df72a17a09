"""One discriminator shared by the K generators of a multi-run degrader
(``shared_discriminator=True``), and the recalibration options of the S3RR degraders
(``demo_reduction(transitions=...)``, ``model_capacity(widths=...)``). Tiny real AIRL
runs on Pendulum-v1."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from demo_helpers import make_demos
from paper_procedure import DemoReductionDegrader, ModelCapacityDegrader, WeightSparsityDegrader
from test_degraders import ENV, context, tiny_airl, tiny_learner

from s3rr_gym import ConfigError
from s3rr_gym.degraders.multi_run import MultiRunDegrader
from s3rr_gym.phase1.airl import Generator, train_airl_shared
from s3rr_gym.phase1.serialize import pack, unpack


def airl(**changes):
    return tiny_airl(n_disc_updates_per_round=4, **changes)


def test_train_airl_shared_trains_k_generators_against_one_discriminator():
    demos = make_demos([40, 40])
    runs = train_airl_shared(demos, ENV, airl(total_timesteps=256), [Generator(), Generator(policy_net_arch=[4])],
                             seed=3)
    assert len(runs) == 2
    assert runs[0].reward_net is runs[1].reward_net  # one discriminator
    assert runs[0].reference_reward is runs[1].reference_reward
    assert runs[0].policy is not runs[1].policy
    # each generator is built as its Generator says and trained for the whole budget
    assert [m.out_features for m in runs[1].policy.policy.mlp_extractor.policy_net if hasattr(m, "out_features")] == [4]
    assert all(r.policy.num_timesteps == 256 for r in runs)
    # "split": the config's 4 updates a round are spread over the 2 generators
    shared = [r.stats["shared_discriminator"] for r in runs]
    assert shared == [{"generators": 2, "index": i, "disc_updates": "split", "disc_updates_per_round": 4}
                      for i in range(2)]


def test_split_does_fewer_discriminator_updates_than_each():
    demos = make_demos([40, 40])
    gens = [Generator(), Generator(), Generator()]
    split = train_airl_shared(demos, ENV, airl(), gens, seed=0, disc_updates="split")
    each = train_airl_shared(demos, ENV, airl(), gens, seed=0, disc_updates="each")
    assert split[0].stats["shared_discriminator"]["disc_updates_per_round"] == 6  # ceil(4 / 3) = 2 each
    assert each[0].stats["shared_discriminator"]["disc_updates_per_round"] == 12


def test_the_same_seed_gives_the_same_runs():
    demos = make_demos([40, 40])
    a = train_airl_shared(demos, ENV, airl(), [Generator(), Generator()], seed=1)
    b = train_airl_shared(demos, ENV, airl(), [Generator(), Generator()], seed=1)
    for x, y in zip(a, b):
        for p, q in zip(x.policy.policy.parameters(), y.policy.policy.parameters()):
            assert th.equal(p, q)
    obs = np.asarray(demos[0].obs, dtype=np.float32)
    assert np.array_equal(a[0].reference_reward(obs), b[0].reference_reward(obs))
    # the control: another seed gives other runs (else the equalities above prove nothing)
    c = train_airl_shared(demos, ENV, airl(), [Generator(), Generator()], seed=2)
    for x, z in zip(a, c):
        assert not all(th.equal(p, q) for p, q in zip(x.policy.policy.parameters(), z.policy.policy.parameters()))
    assert not np.array_equal(a[0].reference_reward(obs), c[0].reference_reward(obs))


@pytest.mark.parametrize("kwargs, match", [
    ({"generators": []}, "at least one Generator"),
    ({"disc_updates": "some"}, "'split' or 'each'"),
    ({"config": "stock"}, "fast round only"),
])
def test_train_airl_shared_refuses_bad_arguments(kwargs, match):
    config = airl(fast_round=False) if kwargs.pop("config", None) else airl()
    gens = kwargs.pop("generators", [Generator()])
    with pytest.raises(ConfigError, match=match):
        train_airl_shared(make_demos([40]), ENV, config, gens, seed=0, **kwargs)


def test_weight_sparsity_with_a_shared_discriminator_fits_and_checkpoints(tmp_path):
    deg = WeightSparsityDegrader(lambdas=(0.0, 1.0), shared_discriminator=True)
    assert deg.has_shared_step and not WeightSparsityDegrader().has_shared_step
    assert deg.config()["shared_discriminator"] is True and deg.config()["disc_updates"] == "split"
    assert "shared_discriminator" not in WeightSparsityDegrader().config()  # earlier fingerprints unchanged
    demos = make_demos([40, 40])
    out = deg.degrade(demos, context(airl()), checkpoint_dir=tmp_path)
    assert len(out.levels) == 2
    # every level's run has the one discriminator (equal weights: checkpointed runs are
    # rebuilt one by one, so they are equal copies, not one object)
    first, second = (dict(lv.airl.reward_net.state_dict()) for lv in out.levels)
    assert first.keys() == second.keys() and all(th.equal(first[k], second[k]) for k in first)
    assert "shared discriminator of 2 generators" in out.reference_source
    # each level's generator had its own lambda: the penalised actor is sparser
    sparsity = {lv.spec.params["l1"]: lv.stats["actor_sparsity"] for lv in out.levels}
    assert sparsity[1.0] > sparsity[0.0]
    again = deg.degrade(demos, context(airl()), checkpoint_dir=tmp_path)
    assert again.run_info["ran"] == [] and "prepare" in again.run_info["reused"]
    assert [lv.stats["true_return_mean"] for lv in again.levels] == [lv.stats["true_return_mean"] for lv in out.levels]


def test_a_shared_step_packs_and_unpacks():
    runs = tuple(train_airl_shared(make_demos([40]), ENV, airl(), [Generator(), Generator()], seed=0))
    back = unpack(pack(runs))
    assert isinstance(back, tuple) and len(back) == 2
    obs = np.asarray(make_demos([5])[0].obs, dtype=np.float32)
    assert np.allclose(back[0].reference_reward(obs), runs[0].reference_reward(obs), atol=1e-6)


def test_model_capacity_shares_the_generators_sizes_only():
    deg = ModelCapacityDegrader(widths=(8, 2), shared_discriminator=True, disc_updates="each")
    result = tiny_learner(airl=airl()).fit(make_demos([40, 40]), ENV, degrader=deg)
    levels = result.diagnostics["levels"]
    assert [lv["params"]["width"] for lv in levels] == [8, 2]
    assert result.diagnostics["degrader_config"]["disc_updates"] == "each"


def test_levels_on_other_demos_cannot_share_a_discriminator():
    class SharedDemoReduction(DemoReductionDegrader):
        def __init__(self):
            super().__init__(counts=(1, 2))
            MultiRunDegrader.__init__(self, shared_discriminator=True)

    with pytest.raises(ConfigError, match="other demos than the rest"):
        SharedDemoReduction().prepare(make_demos([40, 40]), context(airl()))


@pytest.mark.parametrize("kwargs, match", [
    ({"shared_discriminator": 1}, "must be a bool"),
    ({"disc_updates": "half"}, "'split' or 'each'"),
])
def test_bad_shared_options(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        WeightSparsityDegrader(**kwargs)


# -- the recalibration schedules ------------------------------------------------------
def test_demo_reduction_by_transitions():
    demos = make_demos([40, 40, 40])
    deg = DemoReductionDegrader(transitions=(100, 30, 3))
    specs = deg.levels(demos)
    assert [s.params["transitions"] for s in specs] == [100, 30, 3]
    assert [round(s.eta, 3) for s in specs] == [0.0, round(np.log(100 / 30) / np.log(100 / 3), 3), 1.0]
    assert [sum(s.params["lengths"]) for s in specs] == [100, 30, 3]
    assert specs[0].params["lengths"] == [40, 40, 20]  # whole demos while they fit, then a prefix
    # nested: a smaller level's demos are a prefix of a larger level's
    assert specs[1].params["demo_indices"][0] == specs[0].params["demo_indices"][0]
    level_demos, _ = deg.level_airl(specs[2], demos, context())
    assert [len(t) for t in level_demos] == [3] and not level_demos[0].terminal
    j = specs[2].params["demo_indices"][0]
    assert np.array_equal(level_demos[0].obs, demos[j].obs[:4])
    assert deg.config()["transitions"] == [3, 30, 100]
    with pytest.raises(ConfigError, match="needs 1000 demo transitions"):
        DemoReductionDegrader(transitions=(1000, 10)).levels(demos)
    for bad in ((10,), (10, 10), (0, 5), "abc"):
        with pytest.raises(ConfigError, match="transitions"):
            DemoReductionDegrader(transitions=bad)


def test_model_capacity_by_width():
    deg = ModelCapacityDegrader(widths=(1, 8, 64), depth=3)
    specs = deg.levels([])
    assert [s.params["hidden_sizes"] for s in specs] == [[64] * 3, [8] * 3, [1] * 3]
    assert [round(s.eta, 3) for s in specs] == [0.0, 0.5, 1.0]  # log-spaced
    assert deg.config() == {"widths": [1, 8, 64], "depth": 3, "reference": "lowest_eta"}
    for kwargs in ({"widths": (4,)}, {"widths": (0, 4)}, {"depth": 0}):
        with pytest.raises(ConfigError):
            ModelCapacityDegrader(**kwargs)


# -- the random level ------------------------------------------------------------------
def test_random_level_adds_uniform_random_rollouts_at_eta_one():
    deg = WeightSparsityDegrader(lambdas=(0.0, 1.0), random_level=True)
    specs = deg.levels([])
    assert [(s.eta, s.params.get("random_actions", False)) for s in specs] == [(0.8, False), (0.0, False), (1.0, True)]
    assert deg.config()["random_level"] is True and "random_level" not in WeightSparsityDegrader().config()
    result = tiny_learner(airl=airl()).fit(make_demos([40, 40]), ENV, degrader=deg)
    levels = {round(lv["eta"], 2): lv for lv in result.diagnostics["levels"]}
    assert set(levels) == {0.0, 0.8, 1.0}
    assert levels[1.0]["stats"]["random_actions"] is True and levels[1.0]["airl"] is None
    random_trajs = [d.trajectory for d in result.dataset if d.eta == 1.0]
    acts = np.concatenate([t.acts for t in random_trajs])
    assert len(random_trajs) == 1 and np.all(np.abs(acts) <= 2.0) and acts.std() > 0.5  # Pendulum's box is [-2, 2]
    # the reference reward is still the eta = 0 AIRL run's
    assert "eta=0" in result.diagnostics["reference_reward"]


def test_random_level_with_a_shared_discriminator_and_the_other_degraders():
    deg = WeightSparsityDegrader(lambdas=(0.0, 1.0), shared_discriminator=True, random_level=True)
    out = deg.degrade(make_demos([40, 40]), context(airl()))
    assert [lv.spec.params.get("random_actions", False) for lv in out.levels] == [False, False, True]
    assert out.levels[2].airl is None and all(lv.airl is not None for lv in out.levels[:2])
    mc = ModelCapacityDegrader(widths=(8, 2), random_level=True).levels([])
    assert [round(s.eta, 2) for s in mc] == [0.0, 0.8, 1.0]
    dr = DemoReductionDegrader(counts=(1, 2), random_level=True).levels(make_demos([5, 5]))
    assert [s.params.get("n_demos") for s in dr] == [2, 1, None] and dr[-1].eta == 1.0
    with pytest.raises(ConfigError, match="random_level must be a bool"):
        ModelCapacityDegrader(random_level="yes")
