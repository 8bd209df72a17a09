"""Issue 4: the S3RR paper's Table 1 / Table 2 protocol, measured honestly.

For each env (one process pool, ``--jobs`` workers, one torch thread each):

1. **Suboptimal demos.** PPO (rl-zoo's HalfCheetah settings + VecNormalize) on the
   true reward, checkpointed; the checkpoint whose mean return is nearest the paper's
   demo mean (HalfCheetah 803, Ant 1298) rolls out ``n_demos`` stochastic demos of a
   full episode. Cached as ``.npz``.
2. **Held-out set** that no phase sees: rollouts of checkpoints of a *second* PPO run
   on the true reward (another seed; from its untrained start to better than the
   demos), a uniform-random policy, and policies trained to run backwards (worse than
   random), all scored with the true reward. Cached.
3. **Table 1.** For each degrader × seed: ``S3RRRewardLearner.fit``, then Pearson /
   Spearman of learned vs true return on the held-out set (the headline) and on the
   SSRR-style pool (demos + degradation data, labelled as such), and the same for
   AIRL's reference reward g (the baseline the regression should beat).
4. **Table 2.** PPO (or SAC) on the learned reward of the best cells; its true return
   against the demos' mean and best.

Results go to ``--out`` (default ``benchmarks/results/<profile>/``): ``results.json``
(rewritten after every finished task), ``results.md`` (our numbers beside the paper's),
``figures/`` (Figure-2 scatter and degradation curve of each cell, ``figure2_best.png``).
Fitted rewards and datasets go to ``--runs`` (``runs/protocol/<profile>``, not
committed); demos and held-out trajectories to ``--cache`` (``runs/protocol-cache``).

Profiles: ``toy`` (end-to-end check, a few minutes), ``quick`` (HalfCheetah-v4, one
seed, about 30 minutes on 2 cores), ``paper`` (HalfCheetah-v4 and Ant-v4, 5 seeds, the
paper's budgets; days of CPU, documented in benchmarks/README.md)::

    nice -n 10 python benchmarks/protocol.py --profile quick --jobs 2
    python benchmarks/protocol.py --profile toy --jobs 2 --out /tmp/s3rr-toy
    python benchmarks/protocol.py --profile quick --dry-run      # print the budgets only

The code is split by concern in ``benchmarks/paper_protocol/`` (profiles, data,
cells, runner, report); this file is the command line.

Degraders are taken from ``s3rr_gym.degraders.available()`` by name; a cell whose
degrader (or option, such as ``noisy_airl``) is not installed is skipped and listed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import sys
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.paper_protocol.profiles import CELLS, ENV_SPECS, PROFILES  # noqa: E402
from benchmarks.paper_protocol.runner import Protocol  # noqa: E402


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="worker processes (one torch thread each)")
    ap.add_argument("--envs", nargs="+", help="override the profile's envs")
    ap.add_argument("--seeds", nargs="+", type=int, help="override the profile's seeds")
    ap.add_argument("--cells", nargs="+", choices=CELLS, help="run only these cells")
    ap.add_argument("--out", help="results folder (default benchmarks/results/<profile>)")
    ap.add_argument("--runs", help="fitted rewards (default runs/protocol/<profile>)")
    ap.add_argument("--cache", help="demos and held-out trajectories (default runs/protocol-cache)")
    ap.add_argument("--resume", action="store_true", help="keep finished cells of an earlier run with the same budgets")
    ap.add_argument("--no-policy", action="store_true", help="skip Table 2 (policy learning)")
    ap.add_argument("--airl-timesteps", type=int, help="override the profile's AIRL steps per run")
    ap.add_argument("--regression-iterations", type=int, help="override the profile's regression iterations")
    ap.add_argument("--dry-run", action="store_true", help="print the budgets and the cells, run nothing")
    return ap.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    profile = PROFILES[args.profile]
    changes: Dict[str, Any] = {}
    if args.envs:
        unknown = [e for e in args.envs if e not in ENV_SPECS]
        if unknown:
            raise SystemExit(f"unknown env(s) {unknown}; the protocol knows {sorted(ENV_SPECS)}")
        changes["envs"] = tuple(args.envs)
    if args.seeds:
        changes["seeds"] = tuple(args.seeds)
    if args.cells:
        changes["cells"] = tuple(c for c in CELLS if c in args.cells)
    if args.airl_timesteps:
        changes["airl"] = {**profile.airl, "total_timesteps": args.airl_timesteps}
    if args.regression_iterations:
        changes["regression"] = {**profile.regression, "iterations": args.regression_iterations}
    if changes:
        profile = dataclasses.replace(profile, **changes)
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {args.jobs}")
    def stop(signum, frame):  # a kill (SIGTERM) leaves results.json / results.md marked partial
        raise SystemExit(128 + signum)

    if not args.dry_run:
        signal.signal(signal.SIGTERM, stop)
    return Protocol(profile, args).run()


if __name__ == "__main__":
    sys.exit(main())
