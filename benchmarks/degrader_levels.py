"""Phase 1 of each degrader: does performance fall monotonically with η?

For every degrader given, runs its phase 1 only (``degrader.degrade``: the AIRL
run(s) and the rollouts of every level) on suboptimal demos, scores every rollout
with the degrader's reference reward, and records per level: the mean ground-truth
return, the mean reference-reward return, the actor's sparsity (weight_sparsity),
AIRL wall times; per degrader: Spearman(η, true return) and Spearman(η, reference
return), over the level means and over all trajectories (−1: performance falls
monotonically with η). Budgets and machine info go with the numbers.

The JSON (``--out``) and a Markdown table beside it (``.md``) are rewritten after
every degrader, so a killed run keeps what it finished.

Demos: PPO on the true reward with rl-zoo's HalfCheetah settings (``--demo-timesteps``,
docs/design.md: ≈ 1,000 true return after 30k steps), ``--demos`` stochastic episodes, cached
under ``benchmarks/results/`` (see ``benchmarks/common.py``).

``--demos-file`` takes demos from a ``.npz`` instead (e.g. a protocol profile's cached
demos, so a recalibration sees the demos the protocol uses); ``--degrader-kwargs`` sets
any degrader's arguments; a ``LABEL=NAME`` entry of ``--degraders`` runs degrader NAME
under its own label (two schedules of one degrader in one file);
``--checkpoint-dir`` keeps each finished AIRL run, so a killed sweep resumes.
Every level also gets its demo distance (``s3rr_gym.degraders.auto.demo_distances``,
what ``degrader="auto"`` scores) beside its true return.

Usage::

    # recalibrating the S3RR degraders on the standard profile's HalfCheetah demos
    nice python benchmarks/degrader_levels.py --demos-file runs/protocol-cache/HalfCheetah-v4/demos-b1b7f899cbfa.npz \
        --degraders ws=weight_sparsity --degrader-kwargs '{"ws": {"lambdas": [1.3, 1.1, 0.9, 0.7]}}' \
        --checkpoint-dir runs/calibrate --out benchmarks/results/calibrate/weight_sparsity.json

    # the measurement (hours on 2 cores: 4 + 5 + 5 AIRL runs of 300k steps, + noise)
    nice -n 10 python benchmarks/degrader_levels.py --env HalfCheetah-v4 --airl-timesteps 300000 \\
        --rollouts 5 --degraders noise,demo_reduction,model_capacity,weight_sparsity
    # an end-to-end check at a toy budget (about two minutes)
    python benchmarks/degrader_levels.py --toy --out /tmp/degrader_levels_toy.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import jsonable, machine_info, ppo_demos, write_atomic, write_doc  # noqa: E402
from s3rr_gym._compat import default_env_id  # noqa: E402

DEFAULT_DEGRADERS = "noise,demo_reduction,model_capacity,weight_sparsity"
#: ``--degraders`` names besides the registered ones.
ALIASES = {"noise_noisy_airl": ("noise", {"noisy_airl": True})}


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default=default_env_id("HalfCheetah"), help="Gymnasium env id (default HalfCheetah-v5 on gymnasium >= 1.0, else -v4)")
    p.add_argument("--airl-timesteps", type=int, default=None, help="generator steps of every AIRL run (default: AIRLConfig's)")
    p.add_argument("--rollouts", type=int, default=5, help="rollouts per level")
    p.add_argument("--degraders", default=DEFAULT_DEGRADERS,
                   help=f"comma-separated registered names (or noise_noisy_airl); default {DEFAULT_DEGRADERS}")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "degrader_levels.json")
    p.add_argument("--seed", type=int, default=0, help="seed of every degrader's context")
    p.add_argument("--n-envs", type=int, default=None, help="AIRL generator envs (default: AIRLConfig's)")
    p.add_argument("--demos-file", type=Path, default=None, help="demos .npz (instead of training a PPO demonstrator)")
    p.add_argument("--degrader-kwargs", default="{}", help="JSON: {label or name: {keyword: value}}")
    p.add_argument("--checkpoint-dir", type=Path, default=None, help="phase-1 checkpoints (a killed sweep resumes)")
    p.add_argument("--ppo-n-steps", type=int, default=None, help="PPO steps per env per round (default: PPOConfig's)")
    p.add_argument("--demo-timesteps", type=int, default=30_000, help="PPO steps of the demonstrator")
    p.add_argument("--demos", type=int, default=10, help="number of demos")
    p.add_argument("--demo-seed", type=int, default=0)
    p.add_argument("--max-episode-steps", type=int, default=None, help="episode cap (default: the env's)")
    p.add_argument("--noise-levels", default=None, help="comma-separated ε levels of noise (default: SSRR's 20)")
    p.add_argument("--width", type=int, default=None, help="model_capacity width (default 4)")
    p.add_argument("--weight-sparsity-schedule", default="calibrated", choices=("calibrated", "paper"))
    p.add_argument("--torch-threads", type=int, default=None, help="torch.set_num_threads")
    p.add_argument("--toy", action="store_true",
                   help="tiny budget for an end-to-end check (overrides the budget flags)")
    args = p.parse_args(argv)
    if args.toy:
        args.airl_timesteps, args.rollouts, args.n_envs, args.ppo_n_steps = 1024, 1, 2, 256
        args.demo_timesteps, args.max_episode_steps = 1024, 60
        args.noise_levels = args.noise_levels or "0,0.5,1"
    return args


def build_degrader(name: str, args: argparse.Namespace):
    from s3rr_gym.degraders import get

    label, _, registered = name.partition("=")
    base, kwargs = ALIASES.get(registered or label, (registered or label, {}))
    kwargs = dict(kwargs)
    extra = json.loads(args.degrader_kwargs).get(label, {})
    if base == "noise" and args.noise_levels:
        kwargs["levels"] = tuple(float(e) for e in args.noise_levels.split(","))
    if base == "model_capacity" and args.width is not None:
        kwargs["width"] = args.width
    if base == "weight_sparsity":
        kwargs["lambdas"] = args.weight_sparsity_schedule
    kwargs.update(extra)
    return get(base, **kwargs), kwargs


def spearman(x: Sequence[float], y: Sequence[float]) -> Optional[float]:
    from scipy.stats import spearmanr

    if len(x) < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(spearmanr(x, y)[0])


def run_degrader(name: str, demos, args: argparse.Namespace) -> Dict[str, Any]:
    from s3rr_gym import AIRLConfig, PPOConfig, RolloutConfig
    from s3rr_gym.degraders import DegradationContext
    from s3rr_gym.degraders.auto import demo_distances

    deg, kwargs = build_degrader(name, args)
    ppo = PPOConfig() if args.ppo_n_steps is None else PPOConfig(n_steps=args.ppo_n_steps)
    changes = {k: v for k, v in (("total_timesteps", args.airl_timesteps), ("n_envs", args.n_envs)) if v is not None}
    airl = AIRLConfig(ppo=ppo, **changes)
    rollout = RolloutConfig(rollouts_per_level=args.rollouts, max_episode_steps=args.max_episode_steps)
    last: Dict[str, int] = {}

    def progress(label: str, done: int, total: int) -> None:
        tenth = int(10 * done / max(total, 1))
        if last.get(label) != tenth:
            last[label] = tenth
            print(f"  [{name}] {label}: {done}/{total}", flush=True)

    ctx = DegradationContext(env_id=args.env, env_kwargs={}, airl=airl, rollout=rollout, seed=args.seed,
                             progress=progress)
    started = time.perf_counter()
    ckpt = None if args.checkpoint_dir is None else args.checkpoint_dir / name.partition("=")[0]
    out = deg.degrade(demos, ctx, checkpoint_dir=ckpt)
    degrade_s = time.perf_counter() - started
    ref = out.reference_reward
    levels: List[Dict[str, Any]] = []
    etas_t, true_t, ref_t = [], [], []
    for lv in sorted(out.levels, key=lambda r: r.spec.eta):
        true = [float(np.sum(t.rews)) for t in lv.trajectories]
        dist = demo_distances(demos, lv.trajectories)
        refr = [float(ref.trajectory_return(t)) for t in lv.trajectories]
        etas_t += [lv.spec.eta] * len(true)
        true_t += true
        ref_t += refr
        stats = dict(lv.stats or {})
        row = {
            "eta": lv.spec.eta, "params": dict(lv.spec.params),
            "true_return_mean": float(np.mean(true)), "true_return_std": float(np.std(true)),
            "reference_return_mean": float(np.mean(refr)), "reference_return_std": float(np.std(refr)),
            "true_returns": true, "reference_returns": refr,
            "episode_lengths": [len(t) for t in lv.trajectories],
            "demo_distance_mean": float(np.mean(dist)),
        }
        if "actor_sparsity" in stats:
            row["actor_sparsity"] = stats["actor_sparsity"]
            row["actor_l1_norm"] = stats.get("actor_l1_norm")
        if lv.airl is not None:
            row["airl"] = {k: lv.airl.stats.get(k) for k in ("wall_s", "timesteps", "n_demos", "demo_transitions", "final_disc")}
        levels.append(row)
    eta_l = [r["eta"] for r in levels]
    res = {
        "status": "ok",
        "degrader": deg.name, "kwargs": {k: v for k, v in kwargs.items()}, "config": deg.config(),
        "reference_reward": out.reference_source,
        "levels": levels,
        "spearman_eta_true_levels": spearman(eta_l, [r["true_return_mean"] for r in levels]),
        "spearman_eta_reference_levels": spearman(eta_l, [r["reference_return_mean"] for r in levels]),
        "spearman_eta_true_trajectories": spearman(etas_t, true_t),
        "spearman_eta_reference_trajectories": spearman(etas_t, ref_t),
        "spearman_eta_demo_distance_levels": spearman(eta_l, [r["demo_distance_mean"] for r in levels]),
        "demo_reference_return_mean": float(np.mean([ref.trajectory_return(d) for d in demos])),
        "shared_airl": {k: v for k, v in dict(out.shared_stats).items() if k != "final_disc"},
        "wall_s": degrade_s,
    }
    return res


def fmt(x: Any, digits: int = 1) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def markdown(results: Dict[str, Any]) -> str:
    b = results["budget"]
    d = results["demos"]
    lines = [
        f"# Degrader levels on {b['env']} (phase 1 only)", "",
        f"AIRL {b['airl_timesteps']:,} generator steps a run ({b['n_envs']} envs), {b['rollouts']} rollouts a level, "
        f"seed {b['seed']}; demos: {d['n_episodes']} episodes of PPO after {d['ppo_timesteps']:,} steps "
        f"(true return mean {fmt(d['mean_return'])}, best {fmt(d['best_return'])}). "
        f"Spearman −1 = return falls monotonically with η. Machine: {results['machine']['cpu_count']} CPUs, "
        f"{results['machine']['platform']}.", "",
        "| degrader | η | level | true return | reference return | demo distance | actor sparsity | AIRL wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results["degraders"].items():
        if r.get("status") != "ok":
            lines.append(f"| {name} | – | {r.get('status')}: {r.get('error', '')[:60]} | | | | | |")
            continue
        for lv in r["levels"]:
            p = lv["params"]
            label = ", ".join(f"{k}={v}" for k, v in p.items() if k not in ("index", "demo_indices", "hidden_sizes"))
            wall = (lv.get("airl") or {}).get("wall_s")
            lines.append(
                f"| {name} | {lv['eta']:.2f} | {label} | {fmt(lv['true_return_mean'])} ± {fmt(lv['true_return_std'])} | "
                f"{fmt(lv['reference_return_mean'], 2)} ± {fmt(lv['reference_return_std'], 2)} | "
                f"{fmt(lv.get('demo_distance_mean'), 2)} | {fmt(lv.get('actor_sparsity'), 3)} | {fmt(wall, 0)} |"
            )
    lines += ["", "| degrader | Spearman(η, true) levels / trajectories | Spearman(η, reference) levels / trajectories "
              "| reference reward | wall s |", "|---|---|---|---|---|"]
    for name, r in results["degraders"].items():
        if r.get("status") != "ok":
            continue
        lines.append(
            f"| {name} | {fmt(r['spearman_eta_true_levels'], 2)} / {fmt(r['spearman_eta_true_trajectories'], 2)} | "
            f"{fmt(r['spearman_eta_reference_levels'], 2)} / {fmt(r['spearman_eta_reference_trajectories'], 2)} | "
            f"{r['reference_reward']} | {fmt(r['wall_s'], 0)} |"
        )
    return "\n".join(lines) + "\n"


def save(results: Dict[str, Any], out: Path) -> None:
    write_doc(out, results)
    write_atomic(out.with_suffix(".md"), markdown(jsonable(results)))


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    from s3rr_gym import AIRLConfig

    args.airl_timesteps = args.airl_timesteps or AIRLConfig().total_timesteps
    args.n_envs = args.n_envs or AIRLConfig().n_envs
    if args.torch_threads is not None:
        import torch as th

        th.set_num_threads(args.torch_threads)
    names = [n.strip() for n in args.degraders.split(",") if n.strip()]
    from s3rr_gym.degraders import available

    unknown = [n for n in names if (n.partition("=")[2] or n) not in available() and (n.partition("=")[2] or n) not in ALIASES]
    if unknown:
        print(f"unknown degrader(s) {unknown}; available: {', '.join(available())}, {', '.join(ALIASES)}",
              file=sys.stderr)
        return 2
    started = time.perf_counter()
    if args.demos_file is not None:
        from s3rr_gym.demos.formats import load_npz

        demos = load_npz(args.demos_file)
        returns = [float(np.sum(d.rews)) for d in demos if getattr(d, "rews", None) is not None]
        demo_meta = {"file": str(args.demos_file), "n_episodes": len(demos), "ppo_timesteps": 0,
                     "mean_return": float(np.mean(returns)) if returns else None,
                     "best_return": float(np.max(returns)) if returns else None}
    else:
        demos, demo_meta = ppo_demos(args.env, timesteps=args.demo_timesteps, n_episodes=args.demos, seed=args.demo_seed,
                                     max_episode_steps=args.max_episode_steps)
    results: Dict[str, Any] = {
        "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]),
        "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "budget": {
            "env": args.env, "airl_timesteps": args.airl_timesteps, "rollouts": args.rollouts, "n_envs": args.n_envs,
            "ppo_n_steps": args.ppo_n_steps, "seed": args.seed, "max_episode_steps": args.max_episode_steps,
            "toy": args.toy, "torch_threads": args.torch_threads,
        },
        "demos": {k: v for k, v in demo_meta.items() if k not in ("ppo", "policy")},
        "machine": machine_info(),
        "degraders": {},
    }
    save(results, args.out)
    for name in names:
        print(f"{name}: phase 1 on {args.env} ...", flush=True)
        try:
            results["degraders"][name] = run_degrader(name, demos, args)
            r = results["degraders"][name]
            print(f"{name}: {r['wall_s']:.0f} s; Spearman(eta, true) {fmt(r['spearman_eta_true_levels'], 2)}, "
                  f"(eta, reference) {fmt(r['spearman_eta_reference_levels'], 2)}", flush=True)
        except Exception as exc:  # keep going: one broken degrader must not lose the others
            results["degraders"][name] = {"status": "error", "error": f"{type(exc).__name__}: {exc}",
                                          "traceback": traceback.format_exc()}
            print(f"{name}: failed: {exc}", file=sys.stderr, flush=True)
        results["wall_s"] = time.perf_counter() - started
        save(results, args.out)
    results["finished"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    save(results, args.out)
    print(f"wrote {args.out} and {args.out.with_suffix('.md')}")
    return 0 if all(r.get("status") == "ok" for r in results["degraders"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
