"""benchmarks/refit_summary.py: refits pooled per (env, cell, seed, setting) and summarised."""

from __future__ import annotations

import json

import pytest

from benchmarks.refit_summary import main, pool, setting_name, summarise


def _fit(env, cell, seed, changes, pearson, g=0.5, share=0.5, wall=1.0):
    return {"env_id": env, "cell": cell, "seed": seed, "changes": changes, "held_out_pearson": pearson,
            "g_held_out_pearson": g, "past_demos": {"faster_share_above_demos": share}, "wall_s": wall}


def test_a_setting_is_named_by_members_and_iterations_over_the_profiles():
    assert setting_name({}) == "1x500"
    assert setting_name({"ensemble_size": 3, "iterations": 3000}) == "3x3000"
    assert setting_name({"iterations": 250, "use_demos": False}) == '1x250 {"use_demos": false}'


def test_repeats_are_kept_once_and_a_disagreeing_repeat_is_refused():
    a = {"fits": [_fit("A", "mc", 0, {}, 0.9), _fit("A", "mc", 0, {"ensemble_size": 3}, 0.8)]}
    b = {"fits": [_fit("A", "mc", 0, {"ensemble_size": 1, "iterations": 500}, 0.9)]}  # the same setting as {}
    rows = pool([a, b])
    assert [r["setting"] for r in rows] == ["1x500", "3x500"]
    with pytest.raises(SystemExit, match="differ"):
        pool([a, {"fits": [_fit("A", "mc", 0, {}, 0.7)]}])


def test_summary_pairs_each_setting_with_the_baseline_on_shared_cells():
    rows = pool([{"fits": [
        _fit("A", "mc", 0, {}, 0.90, g=0.95), _fit("A", "mc", 1, {}, 0.80),
        _fit("A", "mc", 0, {"iterations": 3000}, 0.70, share=0.0),
        _fit("A", "ws", 0, {"iterations": 3000}, 0.60),  # no baseline fit: not paired
    ]}])
    s = summarise(rows, "1x500")["A"]
    assert s["1x500"]["n"] == 2 and s["1x500"]["held_out_pearson_mean"] == pytest.approx(0.85)
    assert s["1x500"]["beats_g"] == 1 and "vs" not in s["1x500"]
    long = s["1x3000"]
    assert long["cells"] == {"mc": {"mean": 0.7, "std": None, "n": 1}, "ws": {"mean": 0.6, "std": None, "n": 1}}
    assert s["1x500"]["cells"]["mc"]["std"] == pytest.approx(0.0707107, rel=1e-5)
    assert long["vs"] == {"baseline": "1x500", "n": 1, "pearson_diff_mean": pytest.approx(-0.2), "better": 0}
    assert long["past_demos_share_mean"] == pytest.approx(0.25)


def test_the_command_writes_the_pooled_json(tmp_path, capsys):
    src = tmp_path / "a.json"
    src.write_text(json.dumps({"command": "refit_phase3.py --out a.json", "fits": [_fit("A", "mc", 0, {}, 0.9)]}))
    out = tmp_path / "s.json"
    assert main([str(src), "--note", "test", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["note"] == "test" and doc["unfinished"] == [str(src)] and len(doc["fits"]) == 1
    assert "1x500" in capsys.readouterr().out
