"""benchmarks/held_out_groups.py: held-out Pearson per group, and mixtures of two rewards."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.held_out_groups import group_of, group_scores, mix_scores, summarise

LABELS = ["ppo@0", "ppo@100", "ppo@200", "random", "random", "backward@10", "backward@20"]
TRUE = [0.0, 500.0, 1000.0, -100.0, -120.0, -900.0, -1500.0]


def test_a_label_names_its_group():
    assert group_of("ppo@20480") == "ppo" and group_of("random") == "random"


def test_a_reward_that_floors_backward_runners_at_random_is_told_apart_from_one_that_ranks_them():
    floor = [1.0, 5.0, 10.0, 0.9, 1.1, 1.0, 1.05]  # the backward runners scored like random
    ranks = [0.0, 5.0, 10.0, -1.0, -1.2, -9.0, -15.0]  # a linear score of the true return
    f, r = group_scores(floor, TRUE, LABELS), group_scores(ranks, TRUE, LABELS)
    assert r["pearson"] == pytest.approx(1.0) and f["pearson"] < 0.8
    assert f["without"]["backward"] > 0.95  # without the backward runners the floor ranks well
    assert f["groups"]["backward"]["learned_mean"] > f["groups"]["random"]["learned_mean"]  # flat below
    assert r["groups"]["backward"]["learned_mean"] == pytest.approx(-12.0)
    assert f["groups"]["ppo"]["n"] == 3 and f["groups"]["random"]["n"] == 2
    assert f["groups"]["backward"]["true_mean"] == pytest.approx(-1200.0)
    with pytest.raises(ValueError, match="one entry per trajectory"):
        group_scores(floor[:-1], TRUE, LABELS)


def test_a_mixture_weighs_the_two_returns_and_reports_the_past_demos_ratio():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([4.0, 3.0, 2.0, 1.0])
    true = [1.0, 2.0, 3.0, 4.0]
    out = mix_scores(a, b, true, demos_a=[2.0], demos_b=[2.0], demos_true=[2.5], weights=[0.0, 0.25, 1.0])
    assert out["w0"]["pearson"] == pytest.approx(1.0) and out["w100"]["pearson"] == pytest.approx(-1.0)
    assert out["w0"]["past_demos_learned_ratio"] == pytest.approx(3.5 / 2.0)  # runs past 2.5: returns 3 and 4
    assert out["w25"]["past_demos_learned_ratio"] == pytest.approx((0.75 * 3.5 + 0.25 * 1.5) / 2.0)
    none = mix_scores(a, b, true, [2.0], [2.0], demos_true=[9.0], weights=[0.5])  # no run past the demos
    assert none["w50"]["past_demos_learned_ratio"] is None
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        mix_scores(a, b, true, [2.0], [2.0], [2.5], weights=[1.5])
    with pytest.raises(ValueError, match="repeat"):
        mix_scores(a, b, true, [2.0], [2.0], [2.5], weights=[0.25, 0.251])


def test_the_summary_averages_per_env_setting_and_cell():
    s1 = group_scores([0.0, 5.0, 10.0, -1.0, -1.2, -9.0, -15.0], TRUE, LABELS)
    s2 = group_scores([1.0, 5.0, 10.0, 0.9, 1.1, 1.0, 1.05], TRUE, LABELS)
    rows = [{"env_id": "E", "cell": "c", "seed": 0, "setting": "lin", "scores": s1},
            {"env_id": "E", "cell": "c", "seed": 1, "setting": "lin", "scores": s2}]
    out = summarise(rows)["E"]["settings"]["lin"]
    assert out["n"] == 2 and out["pearson_mean"] == pytest.approx((s1["pearson"] + s2["pearson"]) / 2)
    assert out["cells"]["c"]["without"]["backward"] == pytest.approx((1.0 + s2["without"]["backward"]) / 2)
    assert out["groups"]["backward"]["learned_mean"] == pytest.approx((-12.0 + 1.025) / 2)


def test_the_script_refuses_settings_its_fits_file_lacks(tmp_path):
    import json

    from benchmarks.held_out_groups import main

    fits = tmp_path / "fits.json"
    fits.write_text(json.dumps({"fits": [{"setting": "default", "env_id": "E", "cell": "c", "seed": 0}]}))
    args = ["--fits", str(fits), "--held-out", "E", "standard", "r", "x", "--out", str(tmp_path / "o.json")]
    with pytest.raises(SystemExit, match=r"no fits of setting\(s\) \['linear'\]"):
        main([*args, "--settings", "default", "linear"])
    with pytest.raises(SystemExit, match="must be among --settings"):
        main([*args, "--settings", "default", "--mix", "default", "linear"])
