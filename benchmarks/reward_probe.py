"""Does a cell's learned reward rank behaviour *past the demos* above the demos?

Table 2 trains PPO on a learned reward; it can only beat the demonstrator if the reward
prefers faster-than-demo behaviour to the demos' own. Held-out Pearson alone does not
say so: a reward that scores random and backward episodes low and everything else alike
correlates well. This script scores, with each finished cell's reward, (a) the demos,
(b) the held-out trajectories whose true return is above the demos' best (PPO
checkpoints that run faster), and (c) the model_capacity cell's strongest level (a
nearly constant action: on Ant-v4 a policy that stands still), and records where each
lands::

    python benchmarks/reward_probe.py --results benchmarks/results/standard_finetune \\
        --envs HalfCheetah-v4 Ant-v4 Walker2d-v4 --out benchmarks/results/reward_probe.json

Run from the folder the protocol ran in (its run folders and caches are not committed).
It only evaluates saved rewards (seconds).

``--reward-dirs`` scores other saved rewards instead (e.g. the refits that
``refit_phase3.py --save-runs`` kept) against the demos and against episodes of the zero
action, which on Ant-v4 stands still: does a reward prefer standing to the demos' gait? ::

    python benchmarks/reward_probe.py --results benchmarks/results/standard_cross_order --envs Ant-v4 \\
        --reward-dirs runs/refit/Ant-v4/*/s*/* --out benchmarks/results/reward_probe_refit_ant.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine_info, portable, write_doc  # noqa: E402
from benchmarks.paper_protocol.finished import (  # noqa: E402
    add_run_arguments,
    open_run,
    past_demos,
    stage1_data,
    zero_action_episodes,
)
from benchmarks.paper_protocol.profiles import env_kwargs_for  # noqa: E402
from s3rr_gym.run_folder import read_run  # noqa: E402

CELLS = ("weight_sparsity", "model_capacity", "demo_reduction", "noise")


def true_return(t: Any) -> float:
    return float(np.sum(t.rews))


def zero_action_probe(args: argparse.Namespace, proto: Any, env_kwargs: Dict[str, Any], episodes: int = 5) -> int:
    """Each of ``--reward-dirs``' rewards on the demos and on ``episodes`` zero-action episodes."""
    if len(args.envs) != 1:
        raise SystemExit("--reward-dirs takes one env")
    env = args.envs[0]
    demos, _, _ = stage1_data(proto, env)
    still = zero_action_episodes(env, demos, episodes, env_kwargs)
    doc: Dict[str, Any] = {"command": portable(" ".join(["python", *sys.argv])), "machine": machine_info(),
                           "env_id": env, "demos_true_mean": float(np.mean([true_return(t) for t in demos])),
                           "zero_action_true_mean": float(np.mean([true_return(t) for t in still])),
                           "zero_action_episodes": episodes, "env_kwargs": env_kwargs, "rewards": {}}
    for d in sorted(p for p in args.reward_dirs if (p / "run.json").is_file()):
        reward = read_run(d).reward()
        dl = float(np.mean([reward.trajectory_return(t) for t in demos]))
        zl = float(np.mean([reward.trajectory_return(t) for t in still]))
        doc["rewards"][portable(str(d))] = {"demos_learned_mean": dl, "zero_action_learned_mean": zl,
                                            "zero_action_over_demos": zl / dl}
        print(f"{portable(str(d))}: demos {dl:.2f}, zero action {zl:.2f} ({zl / dl:.2f} of the demos')", flush=True)
    ratios = [v["zero_action_over_demos"] for v in doc["rewards"].values()]
    doc["summary"] = {"n_rewards": len(ratios), "zero_action_over_demos_min": float(np.min(ratios)),
                      "zero_action_over_demos_max": float(np.max(ratios))}
    write_doc(args.out, doc)
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_run_arguments(ap)
    ap.add_argument("--envs", nargs="+", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--reward-dirs", type=Path, nargs="+", help="score these run folders' rewards (one env)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    profile, proto, results = open_run(args)
    if args.reward_dirs:
        return zero_action_probe(args, proto, env_kwargs_for(args.envs[0], profile))
    doc: Dict[str, Any] = {"command": portable(" ".join(["python", *sys.argv])), "machine": machine_info(),
                           "started": time.strftime("%F %T"), "envs": {}, "summary": {}}
    for env in args.envs:
        cells = results["envs"][env]["cells"]
        demos, held, _ = stage1_data(proto, env)
        best = max(true_return(t) for t in demos)
        faster = [t for t in held if true_return(t) > best]
        env_doc: Dict[str, Any] = {"demos_true_mean": float(np.mean([true_return(t) for t in demos])),
                                   "demos_true_best": best, "n_faster_than_demos": len(faster),
                                   "faster_true_mean": float(np.mean([true_return(t) for t in faster])) if faster else None,
                                   "cells": {}}
        for cell in CELLS:
            for seed in args.seeds:
                res = cells.get(cell, {}).get(str(seed))
                mc = cells.get("model_capacity", {}).get(str(seed))
                if not res or res.get("status") != "ok" or not mc:
                    continue
                reward = read_run(Path(res["run_dir"])).reward()
                still = read_run(Path(mc["run_dir"])).dataset()
                top = max(e for e in still.levels if e < 1.0)  # the strongest trained level
                still_trajs = [d.trajectory for d in still.at(top)]
                past = past_demos(reward, demos, held)
                env_doc["cells"].setdefault(cell, {})[str(seed)] = {
                    **{k: past[k] for k in ("demos_learned_mean", "faster_learned_mean", "faster_share_above_demos")},
                    "strongest_mc_level": {"eta": top, "true_mean": float(np.mean([true_return(t) for t in still_trajs])),
                                           "learned_mean": float(np.mean([reward.trajectory_return(t) for t in still_trajs]))},
                    "held_out_pearson": res["correlation"]["held_out"]["pearson"],
                }
        shares = [v["faster_share_above_demos"] for c in env_doc["cells"].values() for v in c.values()
                  if v["faster_share_above_demos"] is not None]
        doc["summary"][env] = {"faster_share_above_demos_mean": float(np.mean(shares)) if shares else None,
                               "n_rewards": len(shares), "n_faster_than_demos": len(faster)}
        doc["envs"][env] = env_doc
        print(f"{env}: {len(faster)} held-out trajectories beat the demos' best ({best:.0f}); share of them each reward "
              f"ranks above the demos, mean over {len(shares)} rewards: "
              f"{doc['summary'][env]['faster_share_above_demos_mean']}", flush=True)
        write_doc(args.out, doc)
    doc["finished"] = time.strftime("%F %T")
    write_doc(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
