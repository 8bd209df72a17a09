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

    python benchmarks/table2_seed.py --results benchmarks/results/standard_cross_order \
        --env Ant-v4 --cell model_capacity --seed 0 --ppo-seed 1 \
        --reward-dir runs/refit/Ant-v4/model_capacity/s0/formula --out benchmarks/results/table2_seed.json
"""

from __future__ import annotations

import argparse
import fcntl
import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine_info, portable, write_doc  # noqa: E402
from benchmarks.paper_protocol.cells import stage_policy  # noqa: E402
from benchmarks.paper_protocol.profiles import PROFILES  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, required=True, help="a protocol results folder (its results.json)")
    ap.add_argument("--env", required=True)
    ap.add_argument("--cell", required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--ppo-seed", type=int, help="PPO's seed (default: the cell's seed, as the protocol)")
    ap.add_argument("--reward-dir", type=Path, help="a refit's run folder to train on instead of the cell's")
    ap.add_argument("--true-reward", action="store_true", help="train on the env's true reward (the baseline)")
    ap.add_argument("--refit-json", type=Path, help="the refit_phase3.py JSON that made --reward-dir")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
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
    row = {**out, **facts, "reward_seed": args.seed, "ppo_seed": ppo_seed,
           "command": portable(" ".join(["python", *sys.argv])), "machine": machine_info(),
           "total_wall_s": time.perf_counter() - started}
    lock_path = Path(tempfile.gettempdir()) / f"table2_seed-{hashlib.sha1(str(args.out.resolve()).encode()).hexdigest()[:12]}.lock"
    with open(lock_path, "w") as lock:  # runs started side by side add to one file
        fcntl.flock(lock, fcntl.LOCK_EX)
        doc = json.loads(args.out.read_text()) if args.out.is_file() else {"what": __doc__.splitlines()[0], "runs": {}}
        doc["runs"][key] = row
        write_doc(args.out, doc)
    print(f"{key}: true return {out['eval_true_return_mean']:.0f} ({out['pct_of_demo_best']:.0f}% of the demos' best)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
