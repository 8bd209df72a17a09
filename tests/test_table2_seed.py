"""benchmarks/table2_seed.py's summaries: per reward and per cell, beside the true reward."""

from __future__ import annotations

import pytest

from benchmarks.table2_seed import summarise, summarise_cells


def _row(env, cell, reward_seed, ppo_seed, ret, best=1000.0, **extra):
    return {"env_id": env, "cell": cell, "seed": ppo_seed, "reward_seed": reward_seed, "ppo_seed": ppo_seed,
            "eval_true_return_mean": ret, "pct_of_demo_best": 100.0 * ret / best, "results": f"r/{env}", **extra}


def _doc():
    runs = {
        "t0": _row("A", "noise", 0, 0, 2000.0, reward="true"),
        "t1": _row("A", "noise", 1, 1, 1000.0, reward="true"),
        "tb": _row("B", "noise", 0, 0, 9000.0, reward="true"),  # another env's baseline at the same PPO seed
        "a00": _row("A", "mc", 0, 0, 1500.0),
        "a01": _row("A", "mc", 0, 1, 500.0),
        "a11": _row("A", "mc", 1, 1, 900.0),
        "a22": _row("A", "mc", 2, 2, 1200.0),  # no baseline at PPO seed 2
        "refit": _row("A", "mc", 0, 0, 3000.0, reward_dir="runs/refit/x", refit_changes={"cross_order": "formula"}),
        "same": _row("A", "mc", 2, 1, 700.0, reward_dir="runs/refit/y", refit_changes={}),  # reproduces s2's reward
    }
    return {"runs": runs}


def test_cell_summary_pools_the_cells_own_rewards_against_the_baseline_of_each_runs_ppo_seed():
    cells = summarise_cells(_doc())
    rec = cells["A/mc"]
    assert rec["n"] == 5  # the formula refit is left out, the one that changes nothing counts
    assert rec["mean"] == pytest.approx((1500 + 500 + 900 + 1200 + 700) / 5)
    assert rec["share_at_demo_best"] == pytest.approx(0.4)
    assert rec["mean_over_demo_best"] == pytest.approx(rec["mean"] / 1000.0)
    vs = rec["vs_true_reward"]  # env A's baseline only, and only where its PPO seed ran
    assert vs["n"] == 4
    assert vs["true_reward_mean"] == pytest.approx((2000 + 1000 + 1000 + 1000) / 4)
    assert vs["ratio"] == pytest.approx(((1500 + 500 + 900 + 700) / 4) / ((2000 + 1000 + 1000 + 1000) / 4))
    assert "A/noise" not in cells and "B/noise" not in cells  # baselines are not cells


def test_reward_summary_pairs_a_refit_with_its_cells_own_reward():
    summary = summarise(_doc())
    own = summary["A/mc/s0"]
    assert own["ppo_seeds"] == [0, 1] and own["vs_true_reward"]["ratio"] == pytest.approx(1000 / 1500)
    refit = summary["A/mc/s0/cross_order=formula"]
    assert refit["vs_cell_reward"] == {"ppo_seeds": [0], "wins": 1, "mean_difference": pytest.approx(1500.0)}


def test_reward_summary_refuses_one_env_from_two_results_folders():
    doc = _doc()
    doc["runs"]["other"] = {**_row("A", "ws", 0, 0, 100.0), "results": "r/elsewhere"}
    with pytest.raises(ValueError, match="several results folders"):
        summarise(doc)
