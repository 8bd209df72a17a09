"""Wall time of a fit at the package's defaults, per built-in degrader (issue 16's target:
a default fit of any built-in degrader on HalfCheetah finishes in <= 15 minutes on 2 cores).

Each degrader is one ``S3RRRewardLearner(seed=...).fit(demos, env, degrader=name)`` with
every setting at its default (AIRL, rollouts, curve, regression: 3 x 500 iterations today; the
committed default_fit_time*.json ran at the earlier 3 x 3,000),
in this process, one after the other; the JSON (``--out``) is rewritten after each fit,
so a killed run keeps the finished ones, and ``--resume`` skips them::

    python benchmarks/default_fit_time.py --demos-file runs/protocol-cache/HalfCheetah-v4/demos-b1b7f899cbfa.npz \\
        --degraders weight_sparsity model_capacity --out benchmarks/results/default_fit_time.json

Run two invocations side by side (one degrader each) to use both cores, as a user's
fit with ``n_jobs=1`` would leave the other core to another job.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine_info, portable, write_doc  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="HalfCheetah-v4")
    ap.add_argument("--demos-file", type=Path, required=True, help="demos .npz (s3rr-gym format)")
    ap.add_argument("--degraders", nargs="+", default=["noise", "weight_sparsity", "model_capacity", "demo_reduction"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--resume", action="store_true", help="keep the finished fits of --out")
    args = ap.parse_args(argv)

    from s3rr_gym import S3RRRewardLearner
    from s3rr_gym.demos.formats import load_npz

    demos = load_npz(args.demos_file)
    old = json.loads(args.out.read_text()) if args.resume and args.out.is_file() else {}
    results = {
        "what": "wall time of S3RRRewardLearner().fit at the package's defaults, per degrader",
        "command": portable(" ".join(shlex.quote(a) for a in [sys.executable, *sys.argv])),
        "env_id": args.env, "demos_file": portable(str(args.demos_file)), "seed": args.seed,
        "machine": machine_info(), "fits": dict(old.get("fits", {})),
    }
    for name in args.degraders:
        if name in results["fits"]:
            continue
        started = time.perf_counter()
        result = S3RRRewardLearner(seed=args.seed, progress=False).fit(demos, args.env, degrader=name)
        wall = time.perf_counter() - started
        diag = result.diagnostics
        results["fits"][name] = {
            "wall_s": wall, "wall_min": wall / 60.0, "timings": diag["timings"],
            "degrader_config": diag["degrader_config"],
            "levels": [{"eta": lv["eta"], "true_return_mean": lv["true_return_mean"]} for lv in diag["levels"]],
        }
        print(f"{name}: {wall:.0f} s ({diag['timings']})", flush=True)
        write_doc(args.out, results)
    write_doc(args.out, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
