"""The fine-tune procedure of the S3RR degraders: one base AIRL run, every level continues
it under its degradation (``procedure="finetune"``), and model capacity's pruning."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from demo_helpers import make_demos
from stable_baselines3 import PPO
from test_degraders import ENV, context, n_linear, tiny_airl, tiny_learner

from s3rr_gym import ConfigError, PPOConfig
from s3rr_gym.degraders import DemoReductionDegrader, ModelCapacityDegrader, WeightSparsityDegrader
from s3rr_gym.degraders.model_capacity import prune_actor
from s3rr_gym.phase1.airl import train_airl


def _policy(pi, vf=(6, 6), seed=0):
    th.manual_seed(seed)
    return PPO("MlpPolicy", gym.make(ENV), policy_kwargs=dict(net_arch=dict(pi=list(pi), vf=list(vf))),
               seed=seed, device="cpu").policy


def test_prune_actor_keeps_the_units_that_matter_and_copies_the_rest():
    old = _policy((6, 6), seed=1)
    with th.no_grad():  # units 1, 4 of layer 1 and 0, 5 of layer 2 feed nothing downstream
        lin = [m for m in old.mlp_extractor.policy_net if isinstance(m, th.nn.Linear)]
        lin[1].weight[:, [1, 4]] = 0.0
        old.action_net.weight[:, [0, 5]] = 0.0
    new = _policy((4, 4), seed=2)
    prune_actor(new, old)
    obs = th.as_tensor(np.random.default_rng(0).normal(size=(16, 3)), dtype=th.float32)
    with th.no_grad():
        # the pruned units carried nothing, so the pruned actor acts exactly as the old one
        assert th.allclose(new.get_distribution(obs).distribution.mean, old.get_distribution(obs).distribution.mean,
                           atol=1e-6)
        assert th.allclose(new.predict_values(obs), old.predict_values(obs))  # the critic is copied whole
        assert th.equal(new.log_std, old.log_std)
    with pytest.raises(ConfigError, match="widen"):
        prune_actor(_policy((8, 8)), old)
    with pytest.raises(ConfigError, match="layers"):
        prune_actor(_policy((4,)), old)


def test_train_airl_init_from_continues_the_given_run():
    demos = make_demos([20, 20])
    cfg = tiny_airl()
    base = train_airl(demos, ENV, cfg.replace(total_timesteps=4 * cfg.round_timesteps), seed=0)
    seen = {}

    def hook(learner):  # called after the copy, before any training
        seen.update({k: v.clone() for k, v in learner.policy.state_dict().items()})

    again = train_airl(demos, ENV, cfg, seed=3, init_from=base, total_timesteps=cfg.round_timesteps,
                       learner_hook=hook)
    assert seen.keys() == base.policy.policy.state_dict().keys()
    assert all(th.equal(seen[k], v) for k, v in base.policy.policy.state_dict().items())
    assert again.stats["timesteps"] == cfg.round_timesteps
    assert again.stats["continued_from_timesteps"] == 4 * cfg.round_timesteps
    fresh = train_airl(demos, ENV, cfg, seed=3, total_timesteps=cfg.round_timesteps)

    def distance(a, b):
        sa, sb = a.reward_net.state_dict(), b.reward_net.state_dict()
        return sum(float(th.norm(sa[k].float() - sb[k].float())) for k in sa)

    # one round of discriminator updates from the base weights stays near them
    assert distance(again, base) < distance(fresh, base)
    with pytest.raises(ConfigError, match="discriminator"):
        train_airl(demos, ENV, cfg, seed=0, init_from=base, reward_hid_sizes=(5,))


def test_finetune_levels_continue_one_base_run_scored_by_its_g():
    demos = make_demos([20, 20])
    deg = WeightSparsityDegrader(lambdas=(0.0, 50.0), procedure="finetune", finetune_timesteps=128, random_level=False)
    assert deg.has_shared_step and deg.config()["procedure"] == "finetune"
    ctx = context()
    base = deg.prepare(demos, ctx)
    results = [deg.run_level(s, demos, ctx, base) for s in deg.levels(demos)]
    assert all(r.airl.stats["continued_from_timesteps"] == base.stats["timesteps"] for r in results)
    top = next(r for r in results if r.spec.eta == 1.0)
    assert top.stats["actor_sparsity"] > next(r for r in results if r.spec.eta == 0.0).stats["actor_sparsity"]
    ref, source = deg.reference_reward(results, base)
    assert ref is base.reference_reward and "base" in source


def test_model_capacity_finetune_prunes_the_actor_only():
    demos = make_demos([20, 20])
    deg = ModelCapacityDegrader(widths=(8, 2), procedure="finetune", finetune_timesteps=128, random_level=False)
    ctx = context(tiny_airl(ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=1, net_arch=(8, 8))))
    base = deg.prepare(demos, ctx)
    for spec in deg.levels(demos):
        policy = deg.run_level(spec, demos, ctx, base).airl.policy.policy
        assert n_linear(policy.mlp_extractor.policy_net) == [spec.params["width"]] * 2
        assert n_linear(policy.mlp_extractor.value_net) == [8, 8]


@pytest.mark.parametrize("kwargs", [dict(procedure="fine"), dict(procedure="finetune", finetune_timesteps=0),
                                    dict(procedure="finetune", shared_discriminator=True)])
def test_bad_procedure_settings_are_refused(kwargs):
    with pytest.raises(ConfigError):
        WeightSparsityDegrader(**kwargs)


def test_demo_reduction_finetune_fit_end_to_end():
    result = tiny_learner().fit(make_demos([20, 20, 20]), ENV,
                                degrader=DemoReductionDegrader(counts=(1, 3), procedure="finetune",
                                                               finetune_timesteps=128, random_level=False,
                                                               cross_noise=False))
    assert result.dataset.levels == (0.0, 1.0)
    assert "base AIRL run" in result.diagnostics["reference_reward"]


def test_a_shared_cache_hands_noise_s_airl_run_to_the_finetune_base():
    from s3rr_gym.degraders import NoiseDegrader
    from s3rr_gym.degraders.auto import AutoDegrader

    demos = make_demos([20, 20])
    ctx = context()
    ws = WeightSparsityDegrader(lambdas=(0.0, 50.0), procedure="finetune", finetune_timesteps=128, random_level=False)
    noise = NoiseDegrader(levels=(0.0, 1.0))
    cache = {}
    first = noise.degrade(demos, ctx, shared_cache=cache)
    cached = ws.degrade(demos, ctx, shared_cache=cache)
    alone = ws.degrade(demos, ctx)
    assert first.run_info["shared_from_cache"] is False and cached.run_info["shared_from_cache"] is True
    assert "prepare" not in cached.run_info["ran"] and "prepare" in alone.run_info["ran"]
    # the cached run is the one the degrader trains by itself (same seed, same settings)
    sa, sb = cached.reference_reward.state_dict(), alone.reference_reward.state_dict()
    assert sa.keys() == sb.keys() and all(th.equal(sa[k], sb[k]) for k in sa)
    for la, lb in zip(cached.levels, alone.levels):
        assert all(np.array_equal(ta.obs, tb.obs) for ta, tb in zip(la.trajectories, lb.trajectories))
    # Noisy-AIRL's run is another run: it neither takes nor gives the base
    assert NoiseDegrader(noisy_airl=True).shared_step_key() is None
    assert WeightSparsityDegrader(procedure="scratch").shared_step_key() is None  # the paper's: no base run

    out = AutoDegrader([noise, ws]).degrade(demos, ctx)
    runs = out.run_info["candidates"]
    assert runs["noise"]["shared_from_cache"] is False
    assert runs["weight_sparsity"]["shared_from_cache"] is True


def test_the_s3rr_defaults_fine_tune_with_a_random_level():
    for deg in (DemoReductionDegrader(), ModelCapacityDegrader(), WeightSparsityDegrader()):
        assert deg.procedure == "finetune" and deg.has_shared_step
        specs = deg.levels(make_demos([20] * 10))
        assert specs[-1].eta == 1.0 and specs[-1].params.get("random_actions") is True
        assert max(s.eta for s in specs[:-1]) == pytest.approx(0.8)
        assert deg.config()["procedure"] == "finetune" and deg.config()["random_level"] is True
    assert [s.params["width"] for s in ModelCapacityDegrader().levels([])[:-1]] == [32, 16, 8, 4, 2]
    assert [s.params["l1"] for s in WeightSparsityDegrader().levels([])[:-1]] == [1.2, 1.0, 0.9, 0.6, 0.0]
    assert WeightSparsityDegrader(procedure="scratch").config()["lambdas"] == [0.9, 0.8, 0.7, 0.6, 0.5]


def test_finetune_levels_in_worker_processes_match_the_serial_fit():
    # the base run travels to the workers packed (no pickle) and each level continues it there
    from conftest import tiny_learner as session_learner

    demos = make_demos([20, 20])
    deg = WeightSparsityDegrader(lambdas=(0.0, 50.0), finetune_timesteps=128, random_level=False)
    serial = session_learner(0).fit(demos, ENV, degrader=deg)
    parallel = session_learner(0, n_jobs=2).fit(demos, ENV, degrader=deg)
    assert parallel.diagnostics["execution"]["executor"] == "process"
    assert [d.eta for d in parallel.dataset] == [d.eta for d in serial.dataset]
    for a, b in zip(parallel.dataset, serial.dataset):
        assert np.array_equal(a.trajectory.obs, b.trajectory.obs) and a.reference_return == b.reference_return


def test_a_composite_of_an_s3rr_degrader_and_noise_trains_the_base_run_once(monkeypatch):
    """CompositeDegrader([weight_sparsity, noise]): both start from the same base AIRL run,
    so it is trained once; the pooled data are each child's own levels, scored by one g."""
    from s3rr_gym.degraders import CompositeDegrader, NoiseDegrader
    from s3rr_gym.degraders.base import Degrader

    trained = []
    original = Degrader.train_airl

    def counting(self, demos, ctx, label, seed, **kwargs):
        trained.append((type(self).__name__, label, "init_from" in kwargs))
        return original(self, demos, ctx, label, seed, **kwargs)

    monkeypatch.setattr(Degrader, "train_airl", counting)
    demos = make_demos([20, 20])
    ctx = context()
    ws = WeightSparsityDegrader(lambdas=(0.0, 50.0), procedure="finetune", finetune_timesteps=128, random_level=False)
    noise = NoiseDegrader(levels=(0.0, 1.0))
    comp = CompositeDegrader([ws, noise])
    assert comp.airl_cost(demos, ctx) == pytest.approx(ws.airl_cost(demos, ctx))  # noise adds rollouts only
    out = comp.degrade(demos, ctx)
    fresh = [t for t in trained if not t[2]]  # runs from scratch (a level's continuation has init_from)
    assert len(fresh) == 1, trained
    assert len(trained) == 1 + 2  # the base run, then one continuation per weight_sparsity level
    sources = sorted({r.stats["source"] for r in out.levels})
    assert sources == ["noise", "weight_sparsity"]
    # the base run's g scores every level: the same reward as each child's alone
    alone = noise.degrade(demos, ctx)
    obs = np.random.default_rng(0).normal(size=(8, 3)).astype(np.float32)
    assert np.array_equal(out.reference_reward(obs), alone.reference_reward(obs))


# -- S3RR levels crossed with noise injection (cross_noise) --------------------------------
def test_cross_noise_plays_each_level_epsilon_greedy_as_sublevels_of_their_own():
    import tempfile

    from s3rr_gym.degraders.multi_run import crossed_eta

    demos = make_demos([20, 20])
    deg = WeightSparsityDegrader(lambdas=(0.0, 50.0), finetune_timesteps=128, cross_noise=(0.3, 0.9),
                                 cross_order="formula")
    plain = WeightSparsityDegrader(lambdas=(0.0, 50.0), finetune_timesteps=128, cross_noise=False)
    assert deg.config()["cross_noise"] == [0.3, 0.9] and "cross_noise" not in plain.config()  # old checkpoints match
    with tempfile.TemporaryDirectory() as ck:
        out = deg.degrade(demos, context(), checkpoint_dir=ck)
        again = deg.degrade(demos, context(), checkpoint_dir=ck)  # every unit, sublevels included, from disk
    alone = plain.degrade(demos, context())
    etas = [lv.spec.eta for lv in out.levels]
    # each trained level, then its two crossed copies; the random level is not crossed
    assert etas == pytest.approx([0.8, crossed_eta(0.8, 0.3), crossed_eta(0.8, 0.9), 0.0, 0.3, 0.9, 1.0])
    assert [lv.spec.eta for lv in again.levels] == etas and set(again.run_info["reused"]) >= {"level-000", "level-001"}
    for a, b in zip(out.levels, again.levels):
        assert all(np.array_equal(ta.obs, tb.obs) for ta, tb in zip(a.trajectories, b.trajectories))
    crossed = [lv for lv in out.levels if "epsilon" in lv.stats]
    assert [lv.stats["epsilon"] for lv in crossed] == [0.3, 0.9, 0.3, 0.9]
    assert all(lv.airl is None and lv.stats["crossed_from_eta"] in (0.0, 0.8) for lv in crossed)
    # the plain levels are the ones without crossing, bit for bit (the copies use seeds of their own)
    own = [lv for lv in out.levels if "epsilon" not in lv.stats]
    for a, b in zip(own, alone.levels):
        assert a.spec == b.spec and all(np.array_equal(ta.obs, tb.obs) for ta, tb in zip(a.trajectories, b.trajectories))
    ds = out.dataset("weight_sparsity")
    assert len(ds.levels) == 7 and len(ds) == sum(len(lv.trajectories) for lv in out.levels)


def test_cross_noise_fit_end_to_end_and_bad_values_are_refused():
    demos = make_demos([20, 20, 20])
    result = tiny_learner().fit(demos, ENV, degrader=DemoReductionDegrader(
        counts=(1, 3), finetune_timesteps=128, random_level=False, cross_noise=True, cross_order="formula"))
    # two levels; the one at eta = 0 gets three crossed copies, the one at eta = 1 none (eta cannot grow)
    assert len(result.dataset.levels) == 2 + 3
    rows = result.diagnostics["levels"]
    assert sorted(r["stats"].get("epsilon", 0.0) for r in rows) == [0.0, 0.0, 0.3, 0.55, 0.9]
    for bad in ((0.0, 0.5), (1.0,), (0.5, 0.5), "0.5", (True,)):
        with pytest.raises(ConfigError, match="cross_noise"):
            ModelCapacityDegrader(cross_noise=bad)
    with pytest.raises(ConfigError, match="crossed with epsilon=0.25 has eta 0.4"):
        WeightSparsityDegrader(cross_noise=(0.25,)).levels([])  # 1 - 0.8 * 0.75 = 0.4: another level's eta


def test_default_cross_noise_leaves_out_a_copy_at_another_levels_eta():
    from s3rr_gym.degraders.multi_run import DEFAULT_CROSS_NOISE

    assert ModelCapacityDegrader().cross_noise == DemoReductionDegrader().cross_noise == DEFAULT_CROSS_NOISE
    assert WeightSparsityDegrader().cross_noise == DEFAULT_CROSS_NOISE
    assert ModelCapacityDegrader().cross_order == "auto"
    demos = make_demos([20] * 11)
    # eta = (11 - n) / 10: 0, 0.9, 1; the eta = 0 level crossed at 0.9 would land on the 0.9 level
    specs = DemoReductionDegrader(counts=(1, 2, 11), random_level=False).levels(demos)
    assert [s.eta for s in specs] == pytest.approx([0.0, 0.9, 1.0])
    assert specs[0].params["cross_skipped"] == [0.9] and "cross_skipped" not in specs[1].params
    with pytest.raises(ConfigError, match="crossed with epsilon=0.9 has eta 0.9"):  # given as a list: refused
        DemoReductionDegrader(counts=(1, 2, 11), random_level=False, cross_noise=[0.3, 0.55, 0.9]).levels(demos)
    assert len(DemoReductionDegrader(counts=(1, 3, 6, 10)).levels(make_demos([3] * 10))) == 5  # the paper's counts
    result = tiny_learner().fit(demos, ENV, degrader=DemoReductionDegrader(
        counts=(1, 2, 11), random_level=False, finetune_timesteps=128, cross_order="formula"))
    rows = result.diagnostics["levels"]
    assert sorted(r["stats"].get("epsilon", 0.0) for r in rows) == [0.0, 0.0, 0.0, 0.3, 0.3, 0.55, 0.55, 0.9]
    assert [r["params"].get("cross_skipped") for r in rows if r["eta"] == 0.0] == [[0.9]]
    assert len(result.dataset.levels) == 8


# -- cross_order: the crossed levels' eta by the reference reward, where it can be trusted ---
def _scored_level(eta, g, *, src=None, eps=0.0, random=False):
    """A level of two 3-step episodes whose states are all ``g`` (so g(s) = s[0] scores it 3g)."""
    from imitation.data.types import TrajectoryWithRew

    from s3rr_gym.degraders import LevelResult, LevelSpec

    traj = TrajectoryWithRew(obs=np.full((4, 1), g, dtype=np.float32), acts=np.zeros((3, 1), dtype=np.float32),
                             infos=None, terminal=False, rews=np.zeros(3, dtype=np.float32))
    stats = {"random_actions": True} if random else {}
    if src is not None:
        stats.update(crossed_from_eta=src, epsilon=eps)
    return LevelResult(LevelSpec(eta, {"random_actions": True} if random else {}), (traj, traj), None, stats)


def _first_state(obs):
    return np.asarray(obs, dtype=np.float64)[:, 0]


def test_cross_order_hands_eta_out_by_the_reference_where_it_agrees_with_the_construction():
    from s3rr_gym.degraders.multi_run import construction_agreement

    def levels(g0, gx0, g1, gx1, grnd):  # two trained levels, each crossed at 0.5, and the random level
        return [_scored_level(0.0, g0), _scored_level(0.5, gx0, src=0.0, eps=0.5), _scored_level(0.4, g1),
                _scored_level(0.7, gx1, src=0.4, eps=0.5), _scored_level(1.0, grnd, random=True)]

    deg = ModelCapacityDegrader(cross_noise=(0.5,))
    assert deg.cross_order == "auto"
    # g agrees with every pair the construction orders; the eta = 0 level's noisy copy beats the
    # eta = 0.4 level (a pair the construction leaves open), so the two swap their eta
    agreeing = levels(10.0, 7.0, 6.0, 1.0, 0.0)
    assert construction_agreement(agreeing, [30.0, 21.0, 18.0, 3.0, 0.0]) == 1.0
    out, info = deg.order_levels(agreeing, _first_state)
    assert [lv.spec.eta for lv in out] == [0.0, 0.4, 0.5, 0.7, 1.0]
    assert [lv.stats.get("eta_by_construction") for lv in out] == [None, 0.5, 0.4, None, None]
    assert info["used"] == "reference" and info["agreement"] == 1.0 and info["moved"] == 2
    assert [lv.trajectories for lv in out] == [lv.trajectories for lv in agreeing]  # same data, same order
    # g ordering the construction backwards cannot place the crossed copies: they are left out
    backwards = levels(0.0, 1.0, 3.0, 6.0, 10.0)
    out, info = deg.order_levels(backwards, _first_state)
    assert [lv.spec.eta for lv in out] == [0.0, 0.4, 1.0] and info["used"] == "own" and info["left_out"] == 2
    assert out == (backwards[0], backwards[2], backwards[4])
    assert info["agreement"] == 0.0 and "left out" in info["reason"]
    # forced either way
    out, info = ModelCapacityDegrader(cross_noise=(0.5,), cross_order="reference").order_levels(backwards, _first_state)
    assert [lv.spec.eta for lv in out] == [1.0, 0.7, 0.5, 0.4, 0.0] and info["used"] == "reference"
    flat = levels(2.0, 2.0, 2.0, 2.0, 2.0)  # equal g: the built order stands
    out, _ = ModelCapacityDegrader(cross_noise=(0.5,), cross_order="reference").order_levels(flat, _first_state)
    assert out == tuple(flat)
    out, info = ModelCapacityDegrader(cross_noise=(0.5,), cross_order="formula").order_levels(agreeing, _first_state)
    assert [lv.spec.eta for lv in out] == [0.0, 0.5, 0.4, 0.7, 1.0] and info["used"] == "formula"
    # without crossing there is nothing to order
    assert WeightSparsityDegrader(cross_noise=False).order_levels(agreeing, _first_state) == (tuple(agreeing), {})
    # a composite has each child order its own levels, scored by the one reference reward
    import dataclasses

    from s3rr_gym.degraders import CompositeDegrader

    comp = CompositeDegrader(["noise", ModelCapacityDegrader(cross_noise=(0.5,))])
    tagged = [dataclasses.replace(lv, stats={**lv.stats, "source": src})
              for src, group in (("noise", agreeing[:2]), ("model_capacity", backwards)) for lv in group]
    out, info = comp.order_levels(tagged, _first_state)
    assert out == tuple(tagged[:2]) + (tagged[2], tagged[4], tagged[6]) and set(info) == {"model_capacity"}


def test_cross_order_is_checked_recorded_and_resumes_a_checkpoint_of_another_order():
    import tempfile

    from s3rr_gym.degraders import CompositeDegrader

    for bad in ("g", "", None, 1):
        with pytest.raises(ConfigError, match="cross_order must be one of"):
            ModelCapacityDegrader(cross_order=bad)
    with pytest.raises(ConfigError, match="needs cross_noise"):
        WeightSparsityDegrader(cross_noise=False, cross_order="reference")
    assert ModelCapacityDegrader().config()["cross_order"] == "auto"
    assert "cross_order" not in ModelCapacityDegrader().fingerprint_config()
    assert "cross_order" not in WeightSparsityDegrader(cross_noise=False).config()  # off: absent, as cross_noise
    comp = CompositeDegrader(["noise", "model_capacity"])
    assert comp.config()["children"][1]["config"]["cross_order"] == "auto"
    assert "cross_order" not in comp.fingerprint_config()["children"][1]["config"]
    demos = make_demos([20, 20])
    kw = dict(lambdas=(0.0, 50.0), finetune_timesteps=128, cross_noise=(0.3, 0.9))
    with tempfile.TemporaryDirectory() as ck:
        formula = WeightSparsityDegrader(cross_order="formula", **kw).degrade(demos, context(), checkpoint_dir=ck)
        forced = WeightSparsityDegrader(cross_order="reference", **kw).degrade(demos, context(), checkpoint_dir=ck)
    assert forced.run_info["ran"] == [] and forced.run_info["level_order"]["used"] == "reference"
    assert formula.run_info["level_order"]["used"] == "formula"
    assert sorted(lv.spec.eta for lv in forced.levels) == sorted(lv.spec.eta for lv in formula.levels)
    g = [float(np.mean(r)) for r in forced.reference_returns()]
    by_eta = [g[i] for i in np.argsort([lv.spec.eta for lv in forced.levels], kind="stable")]
    assert by_eta == sorted(by_eta, reverse=True)  # the reference's order, best at eta 0


class _SubDegrader:
    """A degrader without AIRL whose levels return what the test asks for as sublevels."""

    @staticmethod
    def make(sub):
        from s3rr_gym.degraders import Degrader, LevelResult, LevelSpec
        from s3rr_gym.phase1.rollouts import random_episodes

        class Sub(Degrader):
            name = "sub"

            def levels(self, demos):
                return [LevelSpec(eta=0.0, params={"index": 0}), LevelSpec(eta=0.5, params={"index": 1})]

            def run_level(self, spec, demos, ctx, shared):
                trajs = tuple(random_episodes(ctx.env_fn(), 1, seed=int(spec.params["index"]), max_episode_steps=5))
                return LevelResult(spec, trajs, None, {}, sublevels=sub(spec, trajs))

            def reference_reward(self, results, shared):
                from s3rr_gym.phase1.airl import ReferenceReward

                return ReferenceReward(th.nn.Linear(3, 1)), "a fixed net"

        return Sub()


def test_sublevels_that_are_not_levels_or_repeat_an_eta_are_refused_before_they_are_stored(tmp_path):
    from s3rr_gym.degraders import LevelResult, LevelSpec
    from s3rr_gym.phase1.levels import DegradationOutput, flatten_levels

    ok = _SubDegrader.make(lambda spec, trajs: (LevelResult(LevelSpec(eta=spec.eta + 0.25), trajs),))
    out = ok.degrade([], context())
    assert [lv.spec.eta for lv in out.levels] == [0.0, 0.25, 0.5, 0.75] and not any(lv.sublevels for lv in out.levels)
    # a DegradationOutput built by hand from nested levels lists them too
    nested = (LevelResult(LevelSpec(0.0), out.levels[0].trajectories, sublevels=(out.levels[1],)),)
    assert [lv.spec.eta for lv in DegradationOutput(nested, out.reference_reward, "x").levels] == [0.0, 0.25]
    assert flatten_levels(out.levels) == out.levels
    bad = _SubDegrader.make(lambda spec, trajs: ({"eta": 0.3},))
    with pytest.raises(ConfigError, match="sublevels that are not a tuple of LevelResult"):
        bad.degrade([], context(), checkpoint_dir=tmp_path / "ck")
    assert not [p for p in (tmp_path / "ck" / "units").iterdir() if p.name.startswith("level-")]  # nothing stored
    same = _SubDegrader.make(lambda spec, trajs: (LevelResult(LevelSpec(eta=0.5 - spec.eta), trajs),))
    with pytest.raises(ConfigError, match="have the same eta"):
        same.degrade([], context())  # level 0's sublevel sits at 0.5, level 1's own eta
