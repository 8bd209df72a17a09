"""Phases 2-3 on the pooled phase-1 data of protocol cells that share one base AIRL run.

The fine-tuned S3RR degraders continue the base run that is also the noise degrader's
run (same seed salt), so their trajectories and noise's are scored by one g and can be
pooled: what ``CompositeDegrader([s3rr, "noise"])`` would hand phase 2, at the cost of
noise's rollouts only (the shared base run is trained once). This script reads the run
folders of finished cells, pools their datasets, fits the curve and regresses a reward
with the protocol's (or the given) phase-3 settings, and scores it on the env's held-out
set, so the pooled data can be compared with each cell alone on the same held-out
trajectories::

    python benchmarks/pool_cells.py --results benchmarks/results/standard_finetune \\
        --env Ant-v4 --seeds 0 1 2 --pools '{"mc+noise": ["model_capacity", "noise"]}' \\
        --out benchmarks/results/pool_cells_ant.json

The JSON is rewritten after every fit; run folders and caches are the protocol run's
(not committed), so it runs where the protocol ran.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import jsonable, machine_info, portable, write_doc  # noqa: E402
from benchmarks.paper_protocol.cells import learner_for  # noqa: E402
from benchmarks.paper_protocol.finished import (  # noqa: E402
    add_run_arguments,
    open_run,
    policy_on_reward,
    resume_doc,
    stage1_data,
)
from benchmarks.paper_protocol.profiles import env_kwargs_for  # noqa: E402
from s3rr_gym import RegressionConfig, S3RRRewardLearner  # noqa: E402
from s3rr_gym.config import config_to_dict  # noqa: E402
from s3rr_gym.evaluation import reward_correlation  # noqa: E402
from s3rr_gym.phase1.dataset import DegradationDataset  # noqa: E402
from s3rr_gym.run_folder import read_run  # noqa: E402


def summary(fits: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
    """Per pool, over its seeds: the pooled held-out Pearson, each member's alone and g's."""
    out: Dict[str, Any] = {}
    for pool in dict.fromkeys(f["pool"] for f in fits):
        rows = [f for f in fits if f["pool"] == pool]
        pooled = [f["held_out_pearson"] for f in rows]
        out[pool] = {
            "seeds": [f["seed"] for f in rows], "n": len(rows),
            "held_out_pearson": {"mean": float(np.mean(pooled)), "std": float(np.std(pooled)), "values": pooled},
            "members_mean": {c: float(np.mean([f["members_held_out_pearson"][c] for f in rows]))
                             for c in rows[0]["members_held_out_pearson"]},
            "g_mean": float(np.mean([f["g_held_out_pearson"] for f in rows])),
        }
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_run_arguments(ap)
    ap.add_argument("--env", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--pools", required=True, help='JSON: {"name": ["cell", "cell", ...]}')
    ap.add_argument("--regression", default="{}", help="JSON: RegressionConfig changes over the profile's")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--save-rewards", type=Path, help="write each pooled reward to DIR/<env>_<pool>_s<seed>")
    ap.add_argument("--policy", action="store_true",
                    help="Table 2 for each pool: PPO on the reward of its best held-out seed, as the protocol's "
                         "stage 3 (needs --save-rewards)")
    ap.add_argument("--resume", action="store_true", help="keep the fits and policies already in --out")
    args = ap.parse_args(argv)
    if args.policy and not args.save_rewards:
        ap.error("--policy needs --save-rewards")
    pools: Dict[str, Sequence[str]] = json.loads(args.pools)
    profile, proto, results = open_run(args)
    cells = results["envs"][args.env]["cells"]
    demos, held, _ = stage1_data(proto, args.env)
    doc: Dict[str, Any] = {"command": portable(" ".join(["python", *sys.argv])), "env_id": args.env,
                           "pools": pools, "machine": machine_info(), "fits": [], "started": time.strftime("%F %T")}
    doc = resume_doc(ap, args, doc, replace=("pools", "command"))

    def regression_for(seed: int) -> RegressionConfig:
        """The profile's phase-3 settings with --regression's changes."""
        return RegressionConfig(**{**config_to_dict(learner_for(profile, seed).regression), **json.loads(args.regression)})

    def reward_dir(seed: int, pool: str) -> Path:
        return args.save_rewards / f"{args.env}_{pool}_s{seed}"

    def reusable(f: Dict[str, Any]) -> bool:
        """A fit of an earlier run is kept when its settings are today's and its reward
        is where --save-rewards needs it."""
        saved = not args.save_rewards or reward_dir(f["seed"], f["pool"]).is_dir()
        return jsonable(f.get("regression")) == jsonable(config_to_dict(regression_for(f["seed"]))) and saved

    doc["fits"] = [f for f in doc["fits"] if reusable(f)]
    done = {(f["seed"], f["pool"]) for f in doc["fits"]}
    for seed in args.seeds:
        base = learner_for(profile, seed)
        regression = regression_for(seed)
        for name, members in pools.items():
            if (seed, name) in done:
                continue
            runs = [cells.get(c, {}).get(str(seed)) for c in members]
            if any(r is None or r.get("status") != "ok" for r in runs):
                print(f"{args.env} s{seed} {name}: a member cell is not finished; skipped", flush=True)
                continue
            items = [d for r in runs for d in read_run(Path(r["run_dir"])).dataset()]
            dataset = DegradationDataset(items)
            t0 = time.perf_counter()
            learner = S3RRRewardLearner(seed=seed, progress=False, curve=base.curve, regression=regression)
            fit = learner.fit_reward(dataset, args.env, demos=demos, env_kwargs=env_kwargs_for(args.env, profile))
            reward, curve = fit.reward_net, fit.curve
            if args.save_rewards:
                fit.reward_net.save(reward_dir(seed, name))
            corr = reward_correlation(reward, held)
            row = {"seed": seed, "pool": name, "cells": list(members), "n_trajectories": len(dataset),
                   "n_levels": len(dataset.levels), "curve_method": curve.method,
                   "held_out_pearson": corr.pearson, "held_out_spearman": corr.spearman,
                   "members_held_out_pearson": {c: r["correlation"]["held_out"]["pearson"] for c, r in zip(members, runs)},
                   "g_held_out_pearson": runs[0]["correlation"]["g_held_out"]["pearson"],
                   "regression": config_to_dict(regression), "wall_s": time.perf_counter() - t0}
            doc["fits"].append(row)
            doc["summary"] = summary(doc["fits"])
            print(f"{args.env} s{seed} {name}: held-out r={corr.pearson:.3f} (members "
                  f"{', '.join(f'{c} {v:.3f}' for c, v in row['members_held_out_pearson'].items())}; "
                  f"{curve.method} curve; {row['wall_s']:.0f} s)", flush=True)
            write_doc(args.out, doc)
    if args.policy:
        import torch as th

        th.set_num_threads(1)  # as the protocol's workers train Table 2 (one torch thread each)
        demo_stats = results["envs"][args.env]["demos"]
        doc.setdefault("policy", {})
        for name in pools:
            rows = [f for f in doc["fits"] if f["pool"] == name]
            if not rows or name in doc["policy"]:
                continue
            best = max(rows, key=lambda f: f["held_out_pearson"])
            rec = policy_on_reward(profile, args.env, best["seed"], name, reward_dir(best["seed"], name), demo_stats)
            doc["policy"][name] = rec
            print(f"{args.env} {name} (seed {best['seed']}): PPO {rec['steps']} steps on the pooled reward -> true "
                  f"return {rec['eval_true_return_mean']:.0f} ({rec['pct_of_demo_best']:.0f}% of the demos' best; "
                  f"{rec['wall_s']:.0f} s)", flush=True)
            write_doc(args.out, doc)
    doc["finished"] = time.strftime("%F %T")
    write_doc(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
