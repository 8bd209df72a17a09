"""benchmarks/refit_summary.py: refits pooled per (env, cell, seed, setting) and summarised."""

from __future__ import annotations

import json

import pytest

from benchmarks.refit_summary import base_setting, label_map, main, pool, setting_name, summarise
from s3rr_gym import RegressionConfig


def _fit(env, cell, seed, changes, pearson, g=0.5, share=0.5, wall=1.0):
    return {"env_id": env, "cell": cell, "seed": seed, "changes": changes, "held_out_pearson": pearson,
            "g_held_out_pearson": g, "past_demos": {"faster_share_above_demos": share}, "wall_s": wall}


STD = "standard"
# a refit of the committed standard_cross_order cells (fitted at 1 member x 500 iterations)
CROSS = "refit_phase3.py --profile standard --results benchmarks/results/standard_cross_order --out x.json"


def _doc(*fits, profile=STD):
    return {"profile": profile, "command": CROSS, "fits": list(fits)}


def test_a_setting_is_named_by_members_and_iterations_over_what_its_cells_ran():
    std = base_setting(_doc())  # the results folder's recorded budgets, not the profile of today
    assert std["ensemble_size"] == 1 and std["iterations"] == 500
    assert setting_name({}, std) == "1x500"
    assert setting_name({"ensemble_size": 3, "iterations": 3000}, std) == "3x3000"
    assert setting_name({"iterations": 250, "use_demos": False}, std) == '1x250 {"use_demos": false}'
    assert setting_name({"normalize_inputs": False}, std) == "1x500"  # the same as the base: no change
    assert setting_name({}, std, "raw+random_level") == "1x500+random_level"
    assert base_setting({"profile": "standard", "command": CROSS.replace("--results ", "--results=")}) == std
    default = f"{RegressionConfig().ensemble_size}x{RegressionConfig().iterations}"
    assert setting_name({}, base_setting({})) == default
    with pytest.raises(SystemExit, match="is gone"):  # an old refit whose folder is gone: refused
        base_setting({"profile": "standard", "command": "refit_phase3.py --results no/such"})
    recorded = dict(std, ensemble_size=5)  # what refit_phase3 records now wins over everything
    assert setting_name({}, base_setting({**_doc(), "base_regression": recorded})) == "5x500"
    with pytest.raises(SystemExit, match="unknown profile"):
        base_setting({"profile": "nope"})
    # a fit's own base_regression (refit_phase3 records the cell's settings) wins over its doc's
    own = dict(_fit("A", "mc", 0, {}, 0.9), base_regression=dict(std, ensemble_size=3))
    assert [r["setting"] for r in pool([_doc(own, _fit("A", "mc", 0, {}, 0.8))])] == ["3x500", "1x500"]


def test_repeats_are_kept_once_and_a_disagreeing_repeat_is_refused():
    a = _doc(_fit("A", "mc", 0, {}, 0.9), _fit("A", "mc", 0, {"ensemble_size": 3}, 0.8))
    b = _doc(_fit("A", "mc", 0, {"ensemble_size": 1, "iterations": 500}, 0.9))  # the same setting as {}
    rows = pool([a, b])
    assert [r["setting"] for r in rows] == ["1x500", "3x500"]
    with pytest.raises(SystemExit, match="differ"):
        pool([a, _doc(_fit("A", "mc", 0, {}, 0.7))])
    random = dict(_fit("A", "mc", 0, {}, 0.4), variant="raw+random_level")  # refit_phase3 --random-level
    assert [r["setting"] for r in pool([a, _doc(random)])] == ["1x500", "3x500", "1x500+random_level"]


def test_summary_pairs_each_setting_with_the_baseline_on_shared_cells():
    none = dict(_fit("A", "mc", 2, {"iterations": 3000}, 0.50), past_demos=None)  # no run past the demos
    rows = pool([_doc(
        _fit("A", "mc", 0, {}, 0.90, g=0.95), _fit("A", "mc", 1, {}, 0.80),
        _fit("A", "mc", 0, {"iterations": 3000}, 0.70, share=0.0),
        _fit("A", "ws", 0, {"iterations": 3000}, 0.60),  # no baseline fit: not paired
        none,
    )])
    s = summarise(rows, "1x500")["A"]
    assert s["1x500"]["n"] == 2 and s["1x500"]["held_out_pearson_mean"] == pytest.approx(0.85)
    assert s["1x500"]["beats_g"] == 1 and "vs" not in s["1x500"]
    long = s["1x3000"]
    assert long["cells"]["ws"] == {"mean": 0.6, "std": None, "n": 1}
    assert long["cells"]["mc"]["mean"] == pytest.approx(0.6) and long["n"] == 3
    assert s["1x500"]["cells"]["mc"]["std"] == pytest.approx(0.0707107, rel=1e-5)
    assert long["vs"] == {"baseline": "1x500", "n": 1, "pearson_diff_mean": pytest.approx(-0.2), "better": 0}
    assert long["past_demos_share_mean"] == pytest.approx(0.25)
    assert long["past_demos_learned_ratio_mean"] is None  # the fits above record no learned returns
    ratio = dict(_fit("A", "mc", 0, {}, 0.9), past_demos={"faster_share_above_demos": 0.5,
                                                         "demos_learned_mean": 2.0, "faster_learned_mean": 3.0})
    low = dict(ratio, seed=1, past_demos=dict(ratio["past_demos"], faster_learned_mean=1.0))
    assert summarise(pool([_doc(ratio, low)]), "1x500")["A"]["1x500"]["past_demos_learned_ratio_mean"] == 1.0


def test_the_command_writes_the_pooled_json(tmp_path, capsys):
    src = tmp_path / "a.json"
    src.write_text(json.dumps({"command": "refit_phase3.py --out a.json", **_doc(_fit("A", "mc", 0, {}, 0.9))}))
    out = tmp_path / "s.json"
    assert main([str(src), "--note", "test", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["note"] == "test" and doc["unfinished"] == [str(src)] and len(doc["fits"]) == 1
    assert "1x500" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="names no pooled setting"):
        main([str(src), "--baseline", "3x50", "--out", str(out)])
    assert main([str(src), "--label", "1x500=base", "--baseline", "base", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["labels"] == {"1x500": "base"} and list(doc["summary"]["A"]) == ["base"]
    assert doc["fits"][0]["setting"] == "base"
    with pytest.raises(SystemExit, match="SETTING=NAME"):
        main([str(src), "--label", "3x9=x", "--out", str(out)])
    assert main([str(src), "--label", "1x500=base", "--baseline", "1x500", "--out", str(out)]) == 0  # old name


def test_labels_are_plain_keys_and_never_merge_two_settings():
    settings = {"1x500", "3x500", '3x500 {"hidden_sizes": []}'}
    assert label_map(['3x500 {"hidden_sizes": []}=linear'], settings) == {'3x500 {"hidden_sizes": []}': "linear"}
    for pairs, match in [(["1x500=a", "3x500=a"], "merge"), (["1x500=3x500"], "merge"),
                         (["1x500=a.b"], "letters"), (["1x500="], "letters"), (["1x500=a", "1x500=b"], "twice"),
                         (["nope"], "SETTING=NAME")]:
        with pytest.raises(SystemExit, match=match):
            label_map(pairs, settings)
    assert label_map(["1x500=3x500", "3x500=long"], settings) == {"1x500": "3x500", "3x500": "long"}  # a swap is fine


def test_the_learned_ratio_needs_a_positive_finite_demo_return():
    def fit(seed, demos, faster):
        return dict(_fit("A", "mc", seed, {}, 0.9), past_demos={
            "faster_share_above_demos": 0.5, "demos_learned_mean": demos, "faster_learned_mean": faster})
    rows = pool([_doc(fit(0, 2.0, 1.0), fit(1, -2.0, 1.0), fit(2, 0.0, 1.0), fit(3, float("nan"), 1.0),
                      fit(4, 2.0, float("nan")))])
    assert summarise(rows, "1x500")["A"]["1x500"]["past_demos_learned_ratio_mean"] == 0.5
