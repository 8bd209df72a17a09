"""The protocol's standard profile: its schedule estimate, auto's candidates, and the
report's Table 1 / Table 2 / partial marker (pure functions; nothing is trained)."""

from __future__ import annotations

import dataclasses

from benchmarks.paper_protocol.cells import best_cells, build_degrader, degrader_for
from benchmarks.paper_protocol.estimate import Costs, estimate, simulate
from benchmarks.paper_protocol.profiles import PROFILES, STANDARD, profile_record
from benchmarks.paper_protocol.report import render_markdown
from s3rr_gym import RegressionConfig
from s3rr_gym.degraders import available


def _cell(pearson, g, seed=0, chosen=None):
    corr = {"held_out": {"pearson": pearson, "spearman": pearson - 0.01},
            "g_held_out": {"pearson": g, "spearman": g - 0.01},
            "pool_ssrr": {"pearson": 0.5}, "g_pool_ssrr": {"pearson": 0.4}}
    return {"kind": "cell", "status": "ok", "seed": seed, "correlation": corr, "run_dir": "/nonexistent",
            "levels": [{"eta": 0.0, "params": {"demo_indices": list(range(10))}, "true_return_mean": 800.0,
                        "reference_return_mean": -3.0},
                       {"eta": 1.0, "params": {"epsilon": 1.0}, "true_return_mean": -300.0,
                        "reference_return_mean": -9.0}],
            "monotonic": {"spearman_eta_true_return": -1.0, "spearman_eta_reference_return": -1.0},
            "curve": {"method": "isotonic", "r2": 0.4, "reason": "r2 below min_r2"},
            "timings": {"total_s": 120.0}, "auto": {"chosen": chosen, "reason": "scored best"} if chosen else None}


def _results(status="partial"):
    env = {
        "demos": {"n": 10, "length": [1000], "checkpoint_step": 30000, "target_mean": 803.0, "mean": 800.0,
                  "best": 1000.0},
        "held_out": {"n": 3, "true_return_min": -500.0, "true_return_max": 2000.0, "groups": {},
                     "true_reward_ppo_eval": {"step": 200000, "mean": 2500.0, "std": 10.0, "returns": [2500.0] * 5,
                                              "seed": 2000}},
        "cells": {"noise": {"0": _cell(0.95, 0.90)}, "demo_reduction": {"0": _cell(0.70, 0.80)},
                  "auto": {"0": _cell(0.95, 0.90, chosen="noise")}},
        "policy": {"noise": {"status": "ok", "seed": 0, "eval_true_return_mean": 1200.0, "eval_true_return_std": 5.0}},
    }
    budgets = profile_record(STANDARD)
    return {"profile": "standard", "status": status, "command": "x", "budgets": budgets, "budget_key": "k",
            "machine": {"cpu_count": 2, "platform": "p", "python": "3", "packages": {}}, "jobs": 2,
            "cells": {"noise": {}, "demo_reduction": {}, "auto": {}}, "envs": {"HalfCheetah-v4": env},
            "progress": {"cells_ok": 3, "policies_ok": 1}}


def test_standard_profile_covers_three_envs_three_seeds_and_table2_for_every_cell():
    assert STANDARD.envs == ("HalfCheetah-v4", "Ant-v4", "Walker2d-v4") and STANDARD.seeds == (0, 1, 2)
    assert STANDARD.policy_cells == "all" and set(STANDARD.policy_steps) == set(STANDARD.envs)
    fast = Costs(airl_stock_steps_per_s=Costs().airl_fast_steps_per_s)  # the fast round's speed either way
    p = dataclasses.replace(STANDARD, airl={"total_timesteps": 245_760})
    est = estimate(p, 2, costs=fast)
    assert 0.5 * est["core_s"] <= est["wall_s"] <= est["core_s"]  # 2 workers: between ideal and serial
    assert est["rows"][0]["env"] == "HalfCheetah-v4" and {r["env"] for r in est["rows"]} == set(STANDARD.envs)
    # one worker takes the whole core time
    wall1, _ = simulate(p, 1, fast)
    assert abs(wall1 - est["core_s"]) < 1.0


def test_auto_cell_builds_candidates_like_their_own_cells():
    avail = available()
    name, kwargs, why = degrader_for("auto", "HalfCheetah-v4", PROFILES["toy"], avail)
    assert name == "auto", why
    auto = build_degrader(name, kwargs)
    for cand, spec in zip(auto.candidates, kwargs["candidates"]):
        own_name, own_kwargs, _ = degrader_for(spec["cell"], "HalfCheetah-v4", PROFILES["toy"], avail)
        assert cand.config() == build_degrader(own_name, own_kwargs).config()  # same phase-1 fingerprint


def test_best_cells_ranks_methods_not_auto():
    env = _results()["envs"]["HalfCheetah-v4"]
    assert [c for c, _, _ in best_cells(env, 2)] == ["noise", "demo_reduction"]


def test_report_states_partial_table1_and_the_table2_ratio():
    md = render_markdown(_results())
    assert "PARTIAL" in md and "`--resume`" in md
    assert "| SSRR noise (AIRL) | 0.917 ± 0.017 | **0.950** | 0.900 | 0.940 | 0.890 | yes (+0.050)" in md
    assert "no (-0.100)" in md  # demo_reduction does not beat g
    assert "1.20× the demos' best" in md and "missed** by 0.30×" in md
    assert "0.48× (of 2500)" in md  # vs PPO on the true reward at the same steps
    assert "### Per-level tables" in md and "demo_indices: 10 items" in md
    assert "chose **noise**" in md
    done = render_markdown(_results("done"))
    assert "Status: **done**" in done and "PARTIAL" not in done


def test_profile_ppo_overrides_are_recorded_only_when_set_and_name_their_own_caches(tmp_path):
    import argparse

    from benchmarks.paper_protocol.profiles import Profile
    from benchmarks.paper_protocol.runner import Protocol, results_key

    assert "ppo" not in STANDARD.to_dict()  # the committed standard results keep their key
    assert Profile(**STANDARD.to_dict()).to_dict() == STANDARD.to_dict()
    fast = dataclasses.replace(STANDARD, ppo={"Walker2d-v4": {"learning_rate": 3e-4}})
    assert fast.to_dict()["ppo"] == {"Walker2d-v4": {"learning_rate": 3e-4}}
    assert Profile(**fast.to_dict()).ppo_for("Walker2d-v4") == {"learning_rate": 3e-4}
    assert fast.ppo_for("Walker2d-v4") == {"learning_rate": 3e-4} and fast.ppo_for("Ant-v4") is None
    assert results_key(profile_record(fast)) != results_key(profile_record(STANDARD))
    args = argparse.Namespace(out=str(tmp_path), runs=None, cache=str(tmp_path / "cache"))
    plain, other = Protocol(STANDARD, args), Protocol(fast, args)
    assert plain.stage1_paths("Ant-v4") == other.stage1_paths("Ant-v4")
    a, b = plain.stage1_paths("Walker2d-v4"), other.stage1_paths("Walker2d-v4")
    assert all(a[k] != b[k] for k in a)


def test_phase3_settings_are_not_part_of_the_resume_key_but_rerun_a_cell():
    """A results folder fitted at other phase-3 settings resumes (its cells rerun phases 2-3
    from their phase-1 checkpoints, ``cell_ok``), and refits lay their variants over the
    settings a folder's cells ran with, not over the profile of today."""
    from benchmarks.paper_protocol.cells import fit_config, fitted_profile, learner_for
    from benchmarks.paper_protocol.runner import results_key

    one = dataclasses.replace(STANDARD, regression={"hidden_sizes": (256, 256), "ensemble_size": 1, "iterations": 500})
    assert results_key(profile_record(one)) == results_key(profile_record(STANDARD))
    assert fit_config(one, 0) != fit_config(STANDARD, 0)
    assert learner_for(STANDARD, 0).regression == RegressionConfig()  # the profile runs the package's defaults
    budgets = profile_record(one)  # what a folder fitted at 1 x 500 recorded
    assert learner_for(fitted_profile(STANDARD, budgets), 0).regression.ensemble_size == 1
    assert fitted_profile(STANDARD, None) is STANDARD and fitted_profile(STANDARD, {}) is STANDARD


def test_save_names_the_cells_a_partial_resume_left_at_other_phase3_settings(tmp_path):
    import argparse

    from benchmarks.paper_protocol.cells import fit_config
    from benchmarks.paper_protocol.runner import Protocol

    proto = Protocol(STANDARD, argparse.Namespace(out=str(tmp_path), runs=None, cache=str(tmp_path / "c")))
    proto.results = _results()
    cells = proto.results["envs"]["HalfCheetah-v4"]["cells"]
    cells["noise"]["0"]["fit_config"] = fit_config(STANDARD, 0)  # rerun at today's settings
    one = dataclasses.replace(STANDARD, regression={"ensemble_size": 1})
    cells["demo_reduction"]["0"]["fit_config"] = fit_config(one, 0)  # kept from an earlier run
    proto.save()
    assert "HalfCheetah-v4 demo_reduction s0" in proto.results["stale_phase3"]
    assert "HalfCheetah-v4 noise s0" not in proto.results["stale_phase3"]
    assert "other phase-2/3 settings than these budgets" in (tmp_path / "results.md").read_text()


def test_past_demos_counts_faster_trajectories_the_reward_ranks_above_the_demos():
    import types

    import numpy as np

    from benchmarks.paper_protocol.finished import past_demos

    def traj(true_return, learned):
        return types.SimpleNamespace(rews=np.array([true_return / 2, true_return / 2]), learned=learned)

    reward = types.SimpleNamespace(trajectory_return=lambda t: t.learned)
    demos = [traj(90.0, 5.0), traj(100.0, 7.0)]  # best 100, learned mean 6
    held = [traj(50.0, 1.0), traj(150.0, 8.0), traj(200.0, 4.0), traj(120.0, 6.5)]
    got = past_demos(reward, demos, held)
    assert got["n_faster_than_demos"] == 3  # 150, 200, 120 beat the demos' best
    assert got["faster_share_above_demos"] == 2 / 3  # 8 and 6.5 beat 6; 4 does not
    assert got["demos_learned_mean"] == 6.0
    assert past_demos(reward, demos, held[:1])["faster_share_above_demos"] is None
