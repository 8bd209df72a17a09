"""Table 2 (PPO on a learned reward) for one protocol cell and seed of your choosing.

The protocol trains Table 2 on each cell's best held-out seed only, with that seed as
PPO's seed, so two versions of a cell can end up compared on different rewards and PPO
seeds. This runs the protocol's own stage (``paper_protocol.cells.stage_policy``) on the
reward in a cell's run folder for the seed you name, so a rerun cell can be set beside
an earlier run's figure at the same reward seed and PPO seed::

    python benchmarks/table2_seed.py --results benchmarks/results/standard_cross_order \\
        --env Ant-v4 --cell model_capacity --seed 0 --out benchmarks/results/table2_seed.json

Each finished run is added to ``--out`` under ``<results>/<env>/<cell>/s<seed>``.
"""

from __future__ import annotations

import argparse
import json
import sys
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
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    import torch as th

    th.set_num_threads(1)  # as the protocol's workers
    res = json.loads((args.results / "results.json").read_text())
    cell = res["envs"][args.env]["cells"][args.cell][str(args.seed)]
    profile = PROFILES[res["profile"]]
    task = {"env_id": args.env, "cell": args.cell, "seed": args.seed, "run_dir": cell["run_dir"],
            "demos": res["envs"][args.env]["demos"], "profile": profile.to_dict()}
    started = time.perf_counter()
    out = stage_policy(task)
    doc = json.loads(args.out.read_text()) if args.out.is_file() else {"what": __doc__.splitlines()[0], "runs": {}}
    key = f"{portable(str(args.results))}/{args.env}/{args.cell}/s{args.seed}"
    doc["runs"][key] = {**out, "held_out_pearson": cell["correlation"]["held_out"]["pearson"],
                        "level_order": cell.get("level_order"), "degrader_config": cell.get("degrader_config"),
                        "command": portable(" ".join(["python", *sys.argv])), "machine": machine_info(),
                        "total_wall_s": time.perf_counter() - started}
    write_doc(args.out, doc)
    print(f"{key}: true return {out['eval_true_return_mean']:.0f} ({out['pct_of_demo_best']:.0f}% of the demos' best)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
