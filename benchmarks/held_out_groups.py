"""Which held-out trajectories a saved refit reward ranks well, group by group.

A cell's held-out set pools groups of trajectories that no phase trains on: checkpoints of a
PPO run on the true reward (``ppo``), uniform-random actions (``random``) and runs trained to
go backwards (``backward``; on HalfCheetah-v4 far worse than random, on Ant-v4 and Walker2d-v4
not). Held-out Pearson over the whole set hides
which group a reward gets wrong. For every fit of a refit JSON that kept its run folder
(``refit_phase3.py --save-runs``, pooled by ``refit_summary.py``), this loads the saved reward,
scores it on its cell's held-out set and writes Pearson over the set and without each group,
and each group's mean true and learned return (where a reward's scale runs flat, a group far
apart in true return sits close to another in learned return). ``--mix A B --weights ...`` also scores
(1 − w) × A's learned return + w × B's (both regress the same targets, so their returns share
a scale): held-out Pearson and the learned ratio of the held-out runs past the demos' best
(their mean learned return over the demos', as ``refit_summary.py``)::

    python benchmarks/held_out_groups.py --fits benchmarks/results/refit_function_class.json \\
        --settings default linear --mix default linear --weights 0.25 0.5 0.75 \\
        --held-out HalfCheetah-v4 standard benchmarks/results/standard_default_hc runs/protocol/standard_default \\
        --held-out Ant-v4 standard benchmarks/results/standard_default runs/protocol/standard_default \\
        --held-out Walker2d-v4 standard_walker benchmarks/results/standard_default_walker runs/protocol/standard_default_walker \\
        --out benchmarks/results/held_out_groups.json

It runs where the refits ran (the run folders and the protocol's held-out sets are not
committed); it trains nothing, a few minutes on one core.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine_info, portable, write_doc  # noqa: E402
from benchmarks.refit_summary import learned_ratio  # noqa: E402


def group_of(label: str) -> str:
    """The group of a held-out label (``"ppo@20480"`` -> ``"ppo"``)."""
    return label.split("@")[0]


def weight_key(w: float) -> str:
    """A mixture's key: the weight in hundredths (``0.25`` -> ``"w25"``), no dot for a doc's
    dotted marker keys."""
    return f"w{round(100 * w)}"


def _pearson(a: np.ndarray, b: np.ndarray) -> Optional[float]:
    if len(a) < 2 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def group_scores(learned: Sequence[float], true: Sequence[float], labels: Sequence[str]) -> Dict[str, Any]:
    """Pearson over every trajectory and without each group; per group its size and its mean
    true and learned return."""
    learned_a, true_a = np.asarray(learned, dtype=float), np.asarray(true, dtype=float)
    groups = np.array([group_of(x) for x in labels])
    if not (len(learned_a) == len(true_a) == len(groups)):
        raise ValueError("learned, true and labels must have one entry per trajectory")
    names = sorted(set(groups.tolist()))
    out: Dict[str, Any] = {"pearson": _pearson(learned_a, true_a), "without": {}, "groups": {}}
    for g in names:
        keep = groups != g
        out["without"][g] = _pearson(learned_a[keep], true_a[keep])
        out["groups"][g] = {"n": int((~keep).sum()), "true_mean": float(true_a[~keep].mean()),
                            "learned_mean": float(learned_a[~keep].mean())}
    return out


def mix_scores(a: Sequence[float], b: Sequence[float], true: Sequence[float], demos_a: Sequence[float],
               demos_b: Sequence[float], demos_true: Sequence[float], weights: Sequence[float]) -> Dict[str, Any]:
    """For each weight w: held-out Pearson of (1 − w) a + w b and the learned ratio of the
    held-out runs past the demos' best (``learned_ratio``; None where it is not defined)."""
    a_, b_, t = (np.asarray(x, dtype=float) for x in (a, b, true))
    da, db = np.asarray(demos_a, dtype=float), np.asarray(demos_b, dtype=float)
    faster = t > max(demos_true)
    out: Dict[str, Any] = {}
    for w in weights:
        if not 0.0 <= w <= 1.0:
            raise ValueError(f"a mixture weight must lie in [0, 1], got {w}")
        if weight_key(w) in out:
            raise ValueError(f"mixture weights {sorted(weights)} repeat a weight in hundredths")
        mixed, demos = (1 - w) * a_ + w * b_, (1 - w) * da + w * db
        past = {"demos_learned_mean": float(demos.mean()),
                "faster_learned_mean": float(mixed[faster].mean()) if faster.any() else None}
        out[weight_key(w)] = {"weight": float(w), "pearson": _pearson(mixed, t), "past_demos_learned_ratio": learned_ratio(past)}
    return out


def _mean(values: List[Optional[float]]) -> Optional[float]:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def summarise(rows: List[Mapping[str, Any]]) -> Dict[str, Any]:
    """Per env and setting: the mean over its fits of every score, and per cell the mean
    Pearson with and without the backward runners; per env the mixtures' means."""
    out: Dict[str, Any] = {}
    for env in sorted({r["env_id"] for r in rows}):
        out[env] = {"settings": {}}
        for setting in sorted({r["setting"] for r in rows if r["env_id"] == env}):
            mine = [r for r in rows if r["env_id"] == env and r["setting"] == setting]
            groups = sorted({g for r in mine for g in r["scores"]["groups"]})
            s: Dict[str, Any] = {"n": len(mine), "pearson_mean": _mean([r["scores"]["pearson"] for r in mine]),
                                 "without": {g: _mean([r["scores"]["without"].get(g) for r in mine]) for g in groups},
                                 "groups": {}, "cells": {}}
            for g in groups:
                rs = [r["scores"]["groups"][g] for r in mine if g in r["scores"]["groups"]]
                s["groups"][g] = {k: _mean([x.get(k) for x in rs]) for k in ("true_mean", "learned_mean")}
            for cell in sorted({r["cell"] for r in mine}):
                cs = [r for r in mine if r["cell"] == cell]
                s["cells"][cell] = {"n": len(cs), "pearson_mean": _mean([r["scores"]["pearson"] for r in cs]),
                                    "without": {g: _mean([r["scores"]["without"].get(g) for r in cs]) for g in groups}}
            out[env]["settings"][setting] = s
        mixes = [r for r in rows if r["env_id"] == env and r.get("mix")]
        if mixes:
            weights = list(mixes[0]["mix"])
            out[env]["mix"] = {w: {"n": len(mixes), "weight": mixes[0]["mix"][w]["weight"],
                                   "pearson_mean": _mean([r["mix"][w]["pearson"] for r in mixes]),
                                   "pearson_min": min((r["mix"][w]["pearson"] for r in mixes
                                                       if r["mix"][w]["pearson"] is not None), default=None),
                                   "past_demos_learned_ratio_mean": _mean([r["mix"][w]["past_demos_learned_ratio"] for r in mixes])}
                               for w in weights}
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fits", type=Path, required=True, help="a refit JSON whose fits kept run_dir")
    ap.add_argument("--settings", nargs="+", required=True, help="the settings (refit_summary labels) to score")
    ap.add_argument("--held-out", nargs=4, action="append", required=True,
                    metavar=("ENV", "PROFILE", "RESULTS", "RUNS"), help="where an env's held-out set lies")
    ap.add_argument("--mix", nargs=2, metavar=("A", "B"), help="also score mixtures of these two settings")
    ap.add_argument("--weights", nargs="+", type=float, default=[0.25, 0.5, 0.75])
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)

    from benchmarks.paper_protocol.data import load_heldout, load_trajectories
    from benchmarks.paper_protocol.profiles import PROFILES
    from benchmarks.paper_protocol.runner import Protocol
    from s3rr_gym import LearnedReward
    from s3rr_gym.evaluation.correlation import trajectory_returns, true_return

    if args.mix and not set(args.mix) <= set(args.settings):
        raise SystemExit(f"--mix {' '.join(args.mix)}: both settings must be among --settings")
    fits = json.loads(args.fits.read_text())["fits"]
    wanted = set(args.settings)
    missing = wanted - {f.get("setting") for f in fits}
    if missing:
        raise SystemExit(f"{args.fits}: no fits of setting(s) {sorted(missing)}")
    sources = {}
    for env, profile, results, runs in args.held_out:
        if profile not in PROFILES:
            raise SystemExit(f"--held-out {env}: unknown profile {profile!r}")
        paths = Protocol(PROFILES[profile], argparse.Namespace(out=results, runs=runs, cache=None)).stage1_paths(env)
        held, labels = load_heldout(paths)
        demos, _ = load_trajectories(Path(paths["demos_path"]))
        sources[env] = (held, labels, demos, [true_return(t) for t in held], [true_return(t) for t in demos])
    doc: Dict[str, Any] = {
        "command": portable(" ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])])),
        "what": "saved refit rewards scored per group of their cell's held-out set (ppo checkpoints, random, "
                "backward runners); mixtures of two settings' learned returns",
        "fits_file": portable(str(args.fits)), "machine": machine_info(), "rows": [],
        "started": time.strftime("%F %T"),
    }
    by_cell: Dict[Any, Dict[str, Any]] = {}
    for f in fits:
        if f.get("setting") in wanted and f["env_id"] in sources and f.get("run_dir"):
            by_cell.setdefault((f["env_id"], f["cell"], f["seed"]), {})[f["setting"]] = f
    for (env, cell, seed), settings in sorted(by_cell.items()):
        held, labels, demos, true, demos_true = sources[env]
        learned, demo_learned = {}, {}
        for name, f in settings.items():
            reward = LearnedReward.load(ROOT / f["run_dir"])
            learned[name] = trajectory_returns(reward, held)
            demo_learned[name] = trajectory_returns(reward, demos)
        for name in sorted(set(settings) & set(args.settings)):
            scores = group_scores(learned[name], true, labels)
            recorded = settings[name]["held_out_pearson"]
            if scores["pearson"] is None or recorded is None or not np.isclose(scores["pearson"], recorded, atol=1e-6):
                raise SystemExit(f"{settings[name]['run_dir']}: scores {scores['pearson']} here, {recorded} when "
                                 "it was fitted: not the same reward or held-out set")
            row = {"env_id": env, "cell": cell, "seed": seed, "setting": name, "scores": scores}
            if args.mix and name == args.mix[0] and args.mix[1] in learned:  # on the first setting's row
                a, b = args.mix
                row["mix"] = mix_scores(learned[a], learned[b], true, demo_learned[a], demo_learned[b],
                                        demos_true, args.weights)
                row["mix_of"] = [a, b]
            doc["rows"].append(row)
            print(f"{env} {cell} s{seed} {name}: r={scores['pearson']:.3f}, without backward "
                  f"{scores['without'].get('backward', float('nan')):.3f}", flush=True)
        doc["summary"] = summarise(doc["rows"])
        write_doc(args.out, doc)
    doc["finished"] = time.strftime("%F %T")
    doc["summary"] = summarise(doc["rows"])
    write_doc(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
