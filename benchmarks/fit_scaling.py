"""A fit's wall time against its work: levels, demos and env, the time split by phase.

Each cell is one ``S3RRRewardLearner().fit`` at the package's defaults (``AIRLConfig()``,
``RolloutConfig()``, ``RegressionConfig()``; ``--toy`` shrinks every budget to check the
script), on PPO demos (``benchmarks.common.ppo_demos``, cached), with one factor changed:

* levels: the ``noise`` degrader with 5, 10, 20 (its default count) or 40 ε levels
  evenly spaced in [0, 0.95], at 10 demos;
* demos: 1, 10 or 50 demo trajectories, at 20 levels;
* env: HalfCheetah-v4, Ant-v4, Walker2d-v4 at 20 levels and 10 demos.

``--design grid`` runs every combination instead. Per cell the JSON records the phase
timings of the fit's diagnostics (degradation = phase 1: AIRL + rollouts; curve;
regression), the wall and CPU time, the load average before and after, and the work
(levels, demo transitions, rollout transitions); the summary gives, per factor, the
time of each phase against the factor and the growth of each step (seconds per added
level / demo), so "at most linear" reads as a non-increasing marginal cost.

The output is resumable: cells already in ``--out`` are skipped, and the file is
rewritten after every cell, so a stopped run keeps what it finished::

    nice -n 10 python benchmarks/fit_scaling.py                     # hours on 2 cores
    python benchmarks/fit_scaling.py --only-levels 5 10 --envs HalfCheetah-v4 --factors levels
    python benchmarks/fit_scaling.py --toy --out /tmp/fit_scaling_toy.json   # minutes, timings meaningless
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import RESULTS, machine_info, ppo_demos, write_doc  # noqa: E402

LEVELS = (5, 10, 20, 40)
DEMOS = (1, 10, 50)
ENVS = ("HalfCheetah-v4", "Ant-v4", "Walker2d-v4")
BASE_LEVELS, BASE_DEMOS, BASE_ENV = 20, 10, "HalfCheetah-v4"


def cells(design: str, factors: Sequence[str], envs: Sequence[str], levels: Sequence[int],
          demos: Sequence[int]) -> List[Dict[str, Any]]:
    """The (env, levels, demos) cells to run, without repeats, in a stable order."""
    out: List[Dict[str, Any]] = []
    if design == "grid":
        out = [{"env": e, "levels": lv, "demos": d} for e, lv, d in itertools.product(envs, levels, demos)]
    else:  # one factor at a time around the base cell
        base_env = envs[0] if BASE_ENV not in envs else BASE_ENV
        if "levels" in factors:
            out += [{"env": base_env, "levels": lv, "demos": BASE_DEMOS} for lv in levels]
        if "demos" in factors:
            out += [{"env": base_env, "levels": BASE_LEVELS, "demos": d} for d in demos]
        if "env" in factors:
            out += [{"env": e, "levels": BASE_LEVELS, "demos": BASE_DEMOS} for e in envs]
    seen, unique = set(), []
    for c in out:
        key = cell_key(c)
        if key not in seen:
            seen.add(key)
            unique.append(c)
    return unique


def cell_key(c: Dict[str, Any]) -> str:
    return f"{c['env']}|levels={c['levels']}|demos={c['demos']}"


def noise_levels(n: int) -> List[float]:
    return [float(x) for x in np.linspace(0.0, 0.95, n)]


def learner_for(args: argparse.Namespace):
    from s3rr_gym import AIRLConfig, PPOConfig, RegressionConfig, RolloutConfig, S3RRRewardLearner

    if not args.toy:
        return S3RRRewardLearner(seed=args.seed, progress=False)
    return S3RRRewardLearner(
        seed=args.seed, progress=False,
        airl=AIRLConfig(total_timesteps=512, n_envs=2, demo_batch_size=256, ppo=PPOConfig(n_steps=128)),
        rollout=RolloutConfig(rollouts_per_level=1, max_episode_steps=50),
        regression=RegressionConfig(iterations=10, ensemble_size=1, n_snippets=100, snippet_min_length=5,
                                    snippet_max_length=40),
    )


def run_cell(c: Dict[str, Any], args: argparse.Namespace) -> Dict[str, Any]:
    from s3rr_gym.degraders.noise import NoiseDegrader

    demos, meta = ppo_demos(c["env"], timesteps=args.demo_timesteps, n_episodes=max(args.demos_pool, c["demos"]),
                            seed=args.seed, max_episode_steps=50 if args.toy else None)
    demos = list(demos)[:c["demos"]]
    learner = learner_for(args)
    load_before = list(os.getloadavg())
    cpu0, t0 = os.times(), time.perf_counter()
    result = learner.fit(demos, c["env"], degrader=NoiseDegrader(levels=noise_levels(c["levels"])))
    wall = time.perf_counter() - t0
    cpu1 = os.times()
    d = result.diagnostics
    return {
        **c,
        "status": "done",
        "timings": dict(d["timings"]),
        "wall_s": wall,
        "cpu_s": (cpu1.user + cpu1.system) - (cpu0.user + cpu0.system),
        "work": {"levels": c["levels"], "demo_trajectories": len(demos),
                 "demo_transitions": int(sum(len(t) for t in demos)),
                 "rollout_transitions": int(sum(len(x.trajectory) for x in result.dataset)),
                 "airl_timesteps": learner.airl.total_timesteps,
                 "regression_iterations": learner.regression.iterations,
                 "ensemble_size": learner.regression.ensemble_size},
        "demo_source": {"mean_return": meta.get("mean_return"), "ppo_timesteps": meta.get("ppo_timesteps")},
        "load_average_before": load_before,
        "load_average_after": list(os.getloadavg()),
    }


def summarize(done: Dict[str, Dict[str, Any]]) -> Dict[str, Any]:
    """Per factor: each phase's time against the factor and the marginal cost of each step."""
    out: Dict[str, Any] = {}
    rows = list(done.values())
    for factor, fixed in (("levels", ("env", "demos")), ("demos", ("env", "levels"))):
        groups: Dict[str, List[Dict[str, Any]]] = {}
        for r in rows:
            groups.setdefault("|".join(f"{k}={r[k]}" for k in fixed), []).append(r)
        series = {}
        for name, rs in groups.items():
            rs = sorted(rs, key=lambda r: r[factor])
            if len(rs) < 2:
                continue
            xs = [r[factor] for r in rs]
            entry = {factor: xs}
            for phase in ("degradation_s", "curve_s", "regression_s", "total_s"):
                ts = [r["timings"][phase] for r in rs]
                entry[phase] = ts
                entry[f"{phase}_per_added_{factor}"] = [(b - a) / (xb - xa) for a, b, xa, xb in
                                                        zip(ts, ts[1:], xs, xs[1:])]
            entry["total_ratio_last_to_first"] = rs[-1]["timings"]["total_s"] / rs[0]["timings"]["total_s"]
            entry["work_ratio_last_to_first"] = xs[-1] / xs[0]
            series[name] = entry
        out[factor] = series
    envs = {r["env"]: r["timings"] for r in rows if r["levels"] == BASE_LEVELS and r["demos"] == BASE_DEMOS}
    out["env"] = envs
    # one flat row per cell (env, levels, demos order): what docs tables quote by index
    out["rows"] = [
        {"env": r["env"], "levels": r["levels"], "demos": r["demos"], **{k: r["timings"][k] for k in
         ("degradation_s", "curve_s", "regression_s", "total_s")},
         "rollout_transitions": r["work"]["rollout_transitions"], "demo_transitions": r["work"]["demo_transitions"],
         "load_average_before": r["load_average_before"][0]}
        for r in sorted(rows, key=lambda r: (ENVS.index(r["env"]) if r["env"] in ENVS else 99, r["levels"], r["demos"]))
    ]
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--design", choices=("one-at-a-time", "grid"), default="one-at-a-time")
    p.add_argument("--factors", nargs="+", choices=("levels", "demos", "env"), default=["levels", "demos", "env"])
    p.add_argument("--envs", nargs="+", default=list(ENVS))
    p.add_argument("--only-levels", type=int, nargs="+", default=list(LEVELS), dest="levels")
    p.add_argument("--only-demos", type=int, nargs="+", default=list(DEMOS), dest="demos")
    p.add_argument("--demo-timesteps", type=int, default=30_000, help="PPO steps of the demonstrator (cached demos)")
    p.add_argument("--demos-pool", type=int, default=max(DEMOS),
                   help="demo episodes drawn (and cached) once per env; a cell takes the first N")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--toy", action="store_true", help="tiny budgets: checks the script, timings meaningless")
    p.add_argument("--max-cells", type=int, default=None, help="stop after this many new cells")
    p.add_argument("--out", type=Path, default=RESULTS / "fit_scaling.json")
    args = p.parse_args(argv)
    if args.toy:
        args.demo_timesteps, args.demos_pool = 1_024, 4
        args.demos = [d for d in args.demos if d <= 4] or [1]

    doc: Dict[str, Any] = {}
    if args.out.is_file():
        doc = json.loads(args.out.read_text())
        if bool(doc.get("toy")) != bool(args.toy):
            raise SystemExit(f"{args.out} holds a {'toy' if doc.get('toy') else 'real'} run; pass another --out")
    doc.setdefault("what", "fit wall time against levels, demos and env at the package's defaults, split by phase")
    doc.setdefault("cells", {})
    doc.update({"toy": bool(args.toy), "design": args.design, "machine": machine_info(),
                "command": " ".join(["python", "benchmarks/fit_scaling.py",
                                     *(argv if argv is not None else sys.argv[1:])])})
    todo = [c for c in cells(args.design, args.factors, args.envs, args.levels, args.demos)
            if doc["cells"].get(cell_key(c), {}).get("status") != "done"]
    print(f"{len(todo)} cell(s) to run -> {args.out}", flush=True)
    for i, c in enumerate(todo):
        if args.max_cells is not None and i >= args.max_cells:
            break
        print(f"cell {cell_key(c)} ...", flush=True)
        rec = run_cell(c, args)
        doc["cells"][cell_key(c)] = rec
        doc["summary"] = summarize({k: v for k, v in doc["cells"].items() if v.get("status") == "done"})
        doc["status"] = "partial"
        write_doc(args.out, doc)
        print(f"  {rec['wall_s']:.1f} s: " + ", ".join(f"{k} {v:.1f}" for k, v in rec["timings"].items()), flush=True)
    all_cells = cells(args.design, args.factors, args.envs, args.levels, args.demos)
    doc["status"] = "complete" if all(doc["cells"].get(cell_key(c), {}).get("status") == "done" for c in all_cells) \
        else "partial"
    doc["summary"] = summarize({k: v for k, v in doc["cells"].items() if v.get("status") == "done"})
    write_doc(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
