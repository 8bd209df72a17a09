"""Speed-up of parallel degradation levels: one fit with ``n_jobs=1``, then the same fit
with ``n_jobs=N``, in one run, on the same demos and seed.

Times a ``weight_sparsity`` fit (5 levels, one AIRL run each, a small fixed budget) both
ways and writes JSON: wall times of the whole fit and of phase 1 (the levels), the
speed-up T1 / TN and the parallel efficiency speed-up / N, the bound that the number of
levels allows (5 equal levels on 2 workers take 3 rounds: at most 5 / 3 = 1.67x), the
per-level wall times, whether both fits gave the identical reward (they must: same
seed), the budgets, the machine and its load average before and after.

Phase 2 and 3 (the sigmoid fit and the regression) run in the parent in both fits, so
the whole-fit speed-up is below the phase-1 one; the regression budget is kept small.

Usage::

    # the measurement (about 4 minutes on 2 idle cores; do not run it on a loaded machine)
    nice -n 10 python benchmarks/parallel_speedup.py
    # an end-to-end check at a toy budget (about a minute; timings meaningless)
    python benchmarks/parallel_speedup.py --toy --out /tmp/parallel_speedup_toy.json

Options: ``--degrader`` (any registered name; default ``weight_sparsity``), ``--jobs``,
``--airl-timesteps``, ``--n-envs``, ``--n-steps``, ``--rollouts``, ``--env``,
``--demos {ppo,random}`` (PPO demos are cached under ``benchmarks/results/``; the
timing barely depends on their quality).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import jsonable, machine_info, ppo_demos, write_doc  # noqa: E402
from s3rr_gym._compat import default_env_id  # noqa: E402


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default=default_env_id("HalfCheetah"), help="Gymnasium env id (default HalfCheetah-v5 on gymnasium >= 1.0, else -v4)")
    p.add_argument("--degrader", default="weight_sparsity", help="registered degrader (default weight_sparsity)")
    p.add_argument("--jobs", type=int, default=2, help="n_jobs of the parallel fit (default 2)")
    p.add_argument("--airl-timesteps", type=int, default=20_000, help="generator steps of every AIRL run")
    p.add_argument("--n-envs", type=int, default=4, help="AIRL generator envs")
    p.add_argument("--n-steps", type=int, default=256, help="PPO n_steps per env (a round is n_steps * n_envs)")
    p.add_argument("--rollouts", type=int, default=2, help="full-episode rollouts per level")
    p.add_argument("--max-episode-steps", type=int, default=None, help="episode cap (default: the env's)")
    p.add_argument("--regression-iterations", type=int, default=50, help="phase-3 iterations (kept small)")
    p.add_argument("--demos", choices=("ppo", "random"), default="ppo",
                   help="PPO demos (cached, about 100 s the first time) or random-action demos")
    p.add_argument("--n-demos", type=int, default=10, help="number of demos")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--toy", action="store_true",
                   help="a toy budget to check the script end to end (Pendulum-v1, random demos, 1 round)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "parallel_speedup.json")
    args = p.parse_args(argv)
    if args.toy:
        args.env, args.demos, args.n_demos = "Pendulum-v1", "random", 2
        args.airl_timesteps, args.n_envs, args.n_steps = 256, 2, 64
        args.rollouts, args.regression_iterations = 2, 20
    return args


def random_demos(env_id: str, n: int, seed: int):
    """Uniform-random episodes (the timing does not depend on the demos' quality)."""
    import gymnasium as gym

    from s3rr_gym.agents import rollouts

    space = gym.make(env_id).action_space
    rng = np.random.default_rng(seed)
    act = lambda obs: rng.uniform(space.low, space.high, size=(len(obs),) + space.shape).astype(np.float32)  # noqa: E731
    return rollouts(act, env_id, n, seed=seed)


def learner_for(args: argparse.Namespace, n_jobs: int):
    from s3rr_gym import AIRLConfig, PPOConfig, RegressionConfig, RolloutConfig, S3RRRewardLearner

    return S3RRRewardLearner(
        seed=args.seed, progress=False, n_jobs=n_jobs,
        airl=AIRLConfig(
            total_timesteps=args.airl_timesteps, n_envs=args.n_envs,
            demo_batch_size=min(2048, args.n_steps * args.n_envs),
            ppo=PPOConfig(n_steps=args.n_steps),
        ),
        rollout=RolloutConfig(rollouts_per_level=args.rollouts, max_episode_steps=args.max_episode_steps),
        regression=RegressionConfig(iterations=args.regression_iterations, ensemble_size=1, n_snippets=500),
    )


def timed_fit(args: argparse.Namespace, demos, n_jobs: int) -> Dict[str, Any]:
    learner = learner_for(args, n_jobs)
    load_before = os.getloadavg()
    started = time.perf_counter()
    result = learner.fit(demos, args.env, degrader=args.degrader)
    wall = time.perf_counter() - started
    d = result.diagnostics
    return {
        "n_jobs": n_jobs,
        "wall_s": wall,
        "phase1_s": d["timings"]["degradation_s"],
        "regression_s": d["timings"]["regression_s"],
        "execution": d["execution"],
        "levels": [
            {"eta": lv["eta"], "true_return_mean": lv["true_return_mean"],
             "airl_wall_s": (lv["airl"] or {}).get("wall_s")}
            for lv in d["levels"]
        ],
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "_reward": result.reward_net,
    }


def main(argv: Optional[Sequence[str]] = None) -> Dict[str, Any]:
    args = parse_args(argv)
    import torch as th

    from s3rr_gym.degraders import available, get

    if args.degrader not in available():
        raise SystemExit(f"degrader {args.degrader!r} is not registered; available: {', '.join(available())}")
    if args.demos == "ppo":
        demos, demo_meta = ppo_demos(args.env, n_episodes=args.n_demos, seed=args.seed)
    else:
        demos, demo_meta = random_demos(args.env, args.n_demos, args.seed), {"kind": "random", "n": args.n_demos}
    n_levels = len(get(args.degrader).levels(demos))

    runs = []
    for n_jobs in (1, args.jobs):
        print(f"fit with n_jobs={n_jobs} ...", flush=True)
        runs.append(timed_fit(args, demos, n_jobs))
        print(f"  {runs[-1]['wall_s']:.1f} s (phase 1 {runs[-1]['phase1_s']:.1f} s)", flush=True)
    serial, parallel = runs
    r1, r2 = serial.pop("_reward"), parallel.pop("_reward")
    identical = all(th.equal(a, b) for a, b in zip(r1.state_dict().values(), r2.state_dict().values()))

    speedup = serial["wall_s"] / parallel["wall_s"]
    speedup_p1 = serial["phase1_s"] / parallel["phase1_s"]
    bound = n_levels / math.ceil(n_levels / args.jobs)
    report = {
        "what": f"{args.degrader} fit, n_jobs=1 vs n_jobs={args.jobs}, same demos and seed",
        "command": " ".join([os.path.relpath(sys.argv[0], ROOT)] + list(argv if argv is not None else sys.argv[1:])),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "toy": bool(args.toy),
        "speedup": speedup,
        "parallel_efficiency": speedup / args.jobs,
        "phase1_speedup": speedup_p1,
        "phase1_parallel_efficiency": speedup_p1 / args.jobs,
        "levels_bound_speedup": bound,
        "phase1_fraction_of_bound": speedup_p1 / bound,
        "levels_bound_note": f"{n_levels} equal levels on {args.jobs} workers need "
                             f"{math.ceil(n_levels / args.jobs)} rounds: at most {bound:.2f}x",
        "identical_reward": identical,
        "budgets": {
            "env": args.env, "degrader": args.degrader, "levels": n_levels, "airl_timesteps": args.airl_timesteps,
            "n_envs": args.n_envs, "ppo_n_steps": args.n_steps, "rollouts_per_level": args.rollouts,
            "max_episode_steps": args.max_episode_steps, "regression_iterations": args.regression_iterations,
            "demos": jsonable({k: v for k, v in demo_meta.items() if k not in ("returns", "lengths")}),
            "seed": args.seed,
        },
        "runs": jsonable(runs),
        "machine": machine_info(),
    }
    write_doc(args.out, report)
    print(f"speed-up {speedup:.2f}x (phase 1 {speedup_p1:.2f}x, bound {bound:.2f}x), efficiency "
          f"{speedup / args.jobs:.2f}, identical reward: {identical} -> {args.out}")
    return report


if __name__ == "__main__":  # required: n_jobs > 1 starts workers with 'spawn'
    main()
