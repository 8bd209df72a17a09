"""Table 2 (PPO on a learned reward) for one protocol cell and seed of your choosing.

The protocol trains Table 2 on each cell's best held-out seed only, with that seed as
PPO's seed, so two versions of a cell can end up compared on different rewards and PPO
seeds. This runs the protocol's own stage (``paper_protocol.cells.stage_policy``) on the
reward in a cell's run folder for the seed you name, so a rerun cell can be set beside
an earlier run's figure at the same reward seed and PPO seed::

    python benchmarks/table2_seed.py --results benchmarks/results/standard_cross_order \\
        --env Ant-v4 --cell model_capacity --seed 0 --out benchmarks/results/table2_seed.json

Each finished run is added to ``--out`` under ``<results>/<env>/<cell>/s<seed>``.
``--ppo-seed`` trains PPO with another seed on the same reward (key suffix ``/ppo<k>``), so
Table 2's spread over PPO seeds can be set beside the difference between two rewards.
``--reward-dir`` trains on a run folder that ``refit_phase3.py --save-runs`` kept instead of
the cell's own (key ``<reward-dir>``; the cell still gives the demos and held-out Pearson is
the refit's, read from ``--refit-json``). ``--true-reward`` trains the same PPO on the env's own
reward (key ``true_reward/<env>/ppo<k>``): Table 2's baseline at the same PPO seeds::

    python benchmarks/table2_seed.py --results benchmarks/results/standard_cross_order \\
        --env Ant-v4 --cell model_capacity --seed 0 --ppo-seed 1 \\
        --reward-dir runs/refit/Ant-v4/model_capacity/s0/formula --out benchmarks/results/table2_seed.json

Every run rewrites the file's ``summary``: per reward, its PPO seeds' true returns, their
mean, the share that reach the demos' best and the mean against the true-reward runs at the
same PPO seeds. ``--summarise --import-protocol <results> --env <env>`` adds the protocol's own
Table 2 runs of that results folder (each on its cell's best seed) and rewrites the summary::

    python benchmarks/table2_seed.py --summarise --import-protocol benchmarks/results/standard_cross_order \\
        --env Ant-v4 --out benchmarks/results/table2_seed.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import add_run, machine_info, portable, write_doc  # noqa: E402
from benchmarks.paper_protocol.cells import stage_policy  # noqa: E402
from benchmarks.paper_protocol.profiles import PROFILES  # noqa: E402


def _leaves(changes: Any) -> List[str]:
    """``key=value`` for every leaf of a refit's (nested) changes, sorted by key."""
    out: List[str] = []
    for k, v in sorted((changes or {}).items()):
        out += _leaves(v) if isinstance(v, dict) else [f"{k}={v}"]
    return out


def _ppo_seed(row: Dict[str, Any]) -> int:
    """The PPO seed of a run (older rows have only ``seed``, which was it)."""
    return int(row.get("ppo_seed", row["seed"]))


def _reward_seed(row: Dict[str, Any]) -> int:
    return int(row.get("reward_seed", row["seed"]))


def reward_label(row: Dict[str, Any]) -> str:
    """Which reward a run trained on: ``true_reward/<env>``, or ``<env>/<cell>/s<seed>`` and the
    refit's changes (a refit without changes reproduces the cell's own reward). Dots become
    ``_`` so the label can sit in a results marker's dotted key."""
    if row.get("reward") == "true":
        return f"true_reward/{row['env_id']}"
    changes = _leaves(row.get("refit_changes")) if row.get("reward_dir") else []
    label = "/".join([f"{row['env_id']}/{row['cell']}/s{_reward_seed(row)}", *changes])
    return label.replace(".", "_")


def summarise(doc: Dict[str, Any]) -> Dict[str, Any]:
    """Per reward: its PPO seeds' true returns, their mean, min and max, the share that reach
    the demos' best, and the mean against the true-reward baseline's mean over the same PPO
    seeds (where it ran them). A label names a reward within one results folder per env, so a
    file that mixes two folders' cells of one env is refused."""
    groups: Dict[str, Dict[int, Dict[str, Any]]] = {}
    folders: Dict[str, set] = {}
    for row in doc["runs"].values():
        groups.setdefault(reward_label(row), {})[_ppo_seed(row)] = row
        folders.setdefault(row["env_id"], set()).add(row.get("results"))
    mixed = {env: sorted(map(str, f)) for env, f in folders.items() if len(f) > 1}
    if mixed:
        raise ValueError(f"runs of one env from several results folders {mixed}; use one --out per folder")
    out: Dict[str, Any] = {}
    for label, runs in sorted(groups.items()):
        seeds = sorted(runs)
        vals = [float(runs[k]["eval_true_return_mean"]) for k in seeds]
        base = groups.get(f"true_reward/{runs[seeds[0]]['env_id']}", {})
        same = [k for k in seeds if k in base]
        rec: Dict[str, Any] = {"ppo_seeds": seeds, "returns": vals, "mean": float(np.mean(vals)),
                               "min": float(np.min(vals)), "max": float(np.max(vals)),
                               "held_out_pearson": runs[seeds[0]].get("held_out_pearson"),
                               "share_at_demo_best": float(np.mean([runs[k]["pct_of_demo_best"] >= 100.0 for k in seeds]))}
        if same and not label.startswith("true_reward/"):
            b = float(np.mean([base[k]["eval_true_return_mean"] for k in same]))
            m = float(np.mean([runs[k]["eval_true_return_mean"] for k in same]))
            rec["vs_true_reward"] = {"ppo_seeds": same, "mean": m, "true_reward_mean": b, "ratio": m / b}
        base_label = "/".join(label.split("/")[:3])  # <env>/<cell>/s<seed>: the cell's own reward
        if base_label != label and base_label in groups:  # a refit's reward beside its cell's own
            mine, theirs = runs, groups[base_label]
            paired = [k for k in seeds if k in theirs]
            diffs = [mine[k]["eval_true_return_mean"] - theirs[k]["eval_true_return_mean"] for k in paired]
            rec["vs_cell_reward"] = {"ppo_seeds": paired, "wins": int(sum(x > 0 for x in diffs)),
                                     "mean_difference": float(np.mean(diffs)) if diffs else None}
        out[label] = rec
    return out


def summarise_cells(doc: Dict[str, Any]) -> Dict[str, Any]:
    """Per ``<env>/<cell>``: every run on one of the cell's own rewards (any reward seed, any
    PPO seed; a refit counts only when it changes nothing, i.e. reproduces the cell's
    reward), their mean, min and max, the share that reach the demos' best, the mean over
    the demos' best, and the mean against the true-reward runs at the same PPO seeds (each
    run beside the baseline run of its PPO seed)."""
    base = {(r["env_id"], _ppo_seed(r)): r for r in doc["runs"].values() if r.get("reward") == "true"}
    cells: Dict[str, List[Dict[str, Any]]] = {}
    for row in doc["runs"].values():
        if row.get("reward") != "true" and reward_label(row).count("/") == 2:  # refits that change nothing count
            cells.setdefault(f"{row['env_id']}/{row['cell']}", []).append(row)
    out: Dict[str, Any] = {}
    for name, rows in sorted(cells.items()):
        rows = sorted(rows, key=lambda r: (_reward_seed(r), _ppo_seed(r)))
        vals = [float(r["eval_true_return_mean"]) for r in rows]
        rec: Dict[str, Any] = {
            "runs": [{"reward_seed": _reward_seed(r), "ppo_seed": _ppo_seed(r), "return": v} for r, v in zip(rows, vals)],
            "n": len(vals), "mean": float(np.mean(vals)), "min": float(np.min(vals)), "max": float(np.max(vals)),
            "share_at_demo_best": float(np.mean([r["pct_of_demo_best"] >= 100.0 for r in rows])),
            "mean_over_demo_best": float(np.mean([r["pct_of_demo_best"] for r in rows])) / 100.0}
        keys = [(r["env_id"], _ppo_seed(r)) for r in rows]
        paired = [(v, base[k]["eval_true_return_mean"]) for k, v in zip(keys, vals) if k in base]
        if paired:
            m, b = float(np.mean([p[0] for p in paired])), float(np.mean([p[1] for p in paired]))
            rec["vs_true_reward"] = {"n": len(paired), "mean": m, "true_reward_mean": b, "ratio": m / b}
        out[name] = rec
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, help="a protocol results folder (its results.json)")
    ap.add_argument("--env")
    ap.add_argument("--cell")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--ppo-seed", type=int, help="PPO's seed (default: the cell's seed, as the protocol)")
    ap.add_argument("--reward-dir", type=Path, help="a refit's run folder to train on instead of the cell's")
    ap.add_argument("--true-reward", action="store_true", help="train on the env's true reward (the baseline)")
    ap.add_argument("--refit-json", type=Path, help="the refit_phase3.py JSON that made --reward-dir")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--summarise", action="store_true", help="only rewrite --out's per-reward summary")
    ap.add_argument("--import-protocol", type=Path, metavar="RESULTS",
                    help="with --summarise: add the Table 2 runs a protocol results folder holds for --env")
    args = ap.parse_args(argv)
    if args.import_protocol and not (args.summarise and args.env):
        ap.error("--import-protocol goes with --summarise and --env")
    if args.reward_dir and not args.refit_json:
        ap.error("--reward-dir needs --refit-json (the refit's changes name the reward in the summary)")
    if not args.summarise and None in (args.results, args.env, args.cell, args.seed):
        ap.error("a run needs --results, --env, --cell and --seed (or pass --summarise)")
    if args.summarise:
        doc = json.loads(args.out.read_text())
        if args.import_protocol:
            res = json.loads((args.import_protocol / "results.json").read_text())
            for cell, pol in res["envs"][args.env].get("policy", {}).items():
                if pol.get("status") != "ok":
                    continue
                run = res["envs"][args.env]["cells"][cell][str(pol["seed"])]
                key = f"{portable(str(args.import_protocol))}/{args.env}/{cell}/s{pol['seed']}"
                doc["runs"].setdefault(key, {**pol, "held_out_pearson": run["correlation"]["held_out"]["pearson"],
                                             "level_order": run.get("level_order"), "reward_seed": pol["seed"],
                                             "ppo_seed": pol["seed"], "results": portable(str(args.import_protocol)),
                                             "imported_from": f"{key} (the protocol's Table 2)"})
        doc["summary"], doc["cell_summary"] = summarise(doc), summarise_cells(doc)
        write_doc(args.out, doc)
        for label, rec in doc["summary"].items():
            print(f"{label}: PPO seeds {rec['ppo_seeds']} -> {[round(v) for v in rec['returns']]}, mean {rec['mean']:.0f}")
        return 0
    import torch as th

    th.set_num_threads(1)  # as the protocol's workers
    res = json.loads((args.results / "results.json").read_text())
    cell = res["envs"][args.env]["cells"][args.cell][str(args.seed)]
    profile = PROFILES[res["profile"]]
    ppo_seed = args.seed if args.ppo_seed is None else args.ppo_seed
    run_dir = None if args.true_reward else str(args.reward_dir) if args.reward_dir else cell["run_dir"]
    task = {"env_id": args.env, "cell": args.cell, "seed": ppo_seed, "run_dir": run_dir,
            "demos": res["envs"][args.env]["demos"], "profile": profile.to_dict()}
    started = time.perf_counter()
    out = stage_policy(task)
    if args.true_reward:
        key, facts = f"true_reward/{args.env}", {"reward": "true"}
    elif args.reward_dir:
        key = portable(str(args.reward_dir))
        refit = [r for r in json.loads(args.refit_json.read_text())["fits"] if r.get("run_dir") == key] \
            if args.refit_json else []
        facts = {"reward_dir": key, "held_out_pearson": refit[-1]["held_out_pearson"] if refit else None,
                 "past_demos": refit[-1].get("past_demos") if refit else None,
                 "level_order": refit[-1].get("level_order") if refit else None,
                 "refit_changes": refit[-1].get("changes") if refit else None}
    else:
        key = f"{portable(str(args.results))}/{args.env}/{args.cell}/s{args.seed}"
        facts = {"held_out_pearson": cell["correlation"]["held_out"]["pearson"],
                 "level_order": cell.get("level_order"), "degrader_config": cell.get("degrader_config")}
    if ppo_seed != args.seed or args.true_reward:
        key += f"/ppo{ppo_seed}"
    row = {**out, **facts, "reward_seed": args.seed, "ppo_seed": ppo_seed, "results": portable(str(args.results)),
           "command": portable(" ".join(["python", *sys.argv])), "machine": machine_info(),
           "total_wall_s": time.perf_counter() - started}
    add_run(args.out, key, row, {"what": __doc__.splitlines()[0], "runs": {}},
            lambda doc: doc.update(summary=summarise(doc), cell_summary=summarise_cells(doc)))
    print(f"{key}: true return {out['eval_true_return_mean']:.0f} ({out['pct_of_demo_best']:.0f}% of the demos' best)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
