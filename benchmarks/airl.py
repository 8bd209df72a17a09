"""Stock imitation AIRL vs the fast AIRL round, side by side: throughput and quality.

Usage (one torch thread; results under ``benchmarks/results/airl.json``)::

    nice -n 5 python benchmarks/airl.py quality --variants stock --seeds 0 1 2 --steps 500000
    nice -n 5 python benchmarks/airl.py quality --variants ours --seeds 0 1 2 --steps 1000000
    nice -n 5 python benchmarks/airl.py throughput --variants stock ours --rounds 6

``quality`` trains each (variant, seed) on HalfCheetah-v4 with 10 demos from a short PPO
run (``benchmarks.common.ppo_demos``, cached) and evaluates the generator's true return
(stochastic policy, 5 episodes) every ``--eval-every`` steps and at the first round
boundary at or after 100k, 200k, 300k, 500k and 1M steps. Evaluation time is not counted
in the training wall time, and evaluation neither consumes the training's torch RNG nor
changes the policy's train/eval mode, so a run learns the same whatever the schedule.
The JSON is rewritten after every evaluation; finished (variant, seed) runs are kept
and skipped when the script is run again with the same ``--out`` (``--fresh`` restarts).

``throughput`` times ``--rounds`` AIRL rounds of each variant in turn (after one warm-up
round), alternating variants so that both see the same machine load. ``profile`` runs
``--rounds`` rounds of each variant under cProfile and reports the main costs in
microseconds per generator step. ``ppo_update`` times SB3's PPO update alone on one
fixed rollout, with implementation-only changes (Adam ``foreach`` / ``fused``, no
``torch.distributions`` validation; each must leave the parameters unchanged) and with
a larger minibatch.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import RESULTS, jsonable, machine_info, portable, ppo_demos, write_atomic  # noqa: E402
from s3rr_gym._compat import default_env_id  # noqa: E402
from s3rr_gym.config import AIRLConfig, PPOConfig  # noqa: E402
from s3rr_gym.demos.formats import load_npz  # noqa: E402
from s3rr_gym.phase1.airl import make_env_fn, train_airl  # noqa: E402
from s3rr_gym.phase1.rollouts import collect_episodes, policy_action_fn  # noqa: E402

MILESTONES = (100_000, 200_000, 300_000, 500_000, 1_000_000)

#: imitation's tuned seals-HalfCheetah settings (the package's AIRL defaults before the
#: fast round), spelled out so that "stock" does not move when the defaults do.
STOCK_PPO = dict(
    learning_rate=4.7248619386801587e-4, n_steps=1024, batch_size=64, n_epochs=5, gamma=0.95,
    gae_lambda=0.95, clip_range=0.1, ent_coef=0.0005544771755195421, vf_coef=0.11483689492120866,
    max_grad_norm=0.8, net_arch=(32, 32), log_std_init=0.0,
)
STOCK_AIRL = dict(
    n_envs=8, demo_batch_size=2048, gen_replay_buffer_capacity=None, n_disc_updates_per_round=16,
    disc_learning_rate=1e-3, reward_hid_sizes=(32,), potential_hid_sizes=(32, 32), normalize_reward=True,
)

#: name -> (AIRLConfig changes on top of STOCK_AIRL, PPOConfig changes on top of STOCK_PPO).
#: "ours" is the package's AIRLConfig() defaults.
VARIANTS: Dict[str, Any] = {
    "stock": (dict(fast_round=False, round_order="imitation"), {}),
    "fast_imitation": (dict(fast_round=True, round_order="imitation"), {}),
    "fast_algorithm1": (dict(fast_round=True, round_order="algorithm1"), {}),
    "ours": None,
    "ours_16envs": None,
    "ours_8envs": None,
}
#: Variants on top of the package's AIRLConfig() defaults (same overrides syntax as --set).
#: "ours" is AIRLConfig() itself. The runs named "ours" in results/airl.json were made
#: when the defaults had n_envs=8, n_steps=512 (commit 97b9e76); "ours_16envs" is
#: today's defaults; "ours_8envs" names the earlier ones.
DEFAULT_VARIANTS: Dict[str, Dict[str, Any]] = {
    "ours": {},
    "ours_16envs": {"n_envs": 16, "ppo.n_steps": 256},  # same round size, policy batch 16
    "ours_8envs": {"n_envs": 8, "ppo.n_steps": 512},
}


def variant_config(name: str, total_timesteps: int, extra: Dict[str, Any]) -> AIRLConfig:
    if name not in VARIANTS:
        raise SystemExit(f"unknown variant {name!r}; known: {sorted(VARIANTS)}")
    if VARIANTS[name] is None:
        base = AIRLConfig(total_timesteps=total_timesteps)
        extra = {**DEFAULT_VARIANTS[name], **extra}
    else:
        airl, ppo = VARIANTS[name]
        base = AIRLConfig(total_timesteps=total_timesteps, ppo=PPOConfig(**{**STOCK_PPO, **ppo}), **{**STOCK_AIRL, **airl})
    ppo_extra = {k[4:]: v for k, v in extra.items() if k.startswith("ppo.")}
    airl_extra = {k: v for k, v in extra.items() if not k.startswith("ppo.")}
    if ppo_extra:
        airl_extra["ppo"] = dataclasses.replace(base.ppo, **ppo_extra)
    return base.replace(**airl_extra) if airl_extra else base


def evaluate(policy, env_id: str, n_episodes: int, seed: int) -> List[float]:
    """True returns of ``n_episodes`` stochastic episodes; leaves RNG and mode alone."""
    rng_state = th.get_rng_state()
    training = policy.policy.training
    try:
        trajs = collect_episodes(policy_action_fn(policy), make_env_fn(env_id, {}), n_episodes, seed=seed)
    finally:
        th.set_rng_state(rng_state)
        policy.policy.set_training_mode(training)
    return [float(np.sum(t.rews)) for t in trajs]


def eval_steps(total: int, round_steps: int, every: int) -> List[int]:
    """Round boundaries at which to evaluate."""
    n_rounds = total // round_steps
    marks = set()
    for m in MILESTONES:
        r = -(-m // round_steps)
        if r <= n_rounds:
            marks.add(r)
    k = max(1, every // round_steps)
    marks.update(range(k, n_rounds + 1, k))
    marks.add(n_rounds)
    return sorted(r * round_steps for r in marks)


def run_quality(args, demos, meta, out: Dict[str, Any], path: Path) -> None:
    runs = out.setdefault("runs", {})
    extra = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    for name in args.variants:
        for seed in args.seeds:
            key = f"{name + args.tag}/seed{seed}"
            if runs.get(key, {}).get("done"):
                print(f"{key}: done, skipped", flush=True)
                continue
            quality_run(args, demos, meta, out, path, name, seed, variant_config(name, args.steps, extra))


def quality_run(args, demos, meta, out, path: Path, name: str, seed: int, config: AIRLConfig) -> None:
    """One (variant, seed) run, evaluated at the schedule's round boundaries."""
    label = name + args.tag
    key = f"{label}/seed{seed}"
    record: Dict[str, Any] = {
        "variant": label, "base_variant": name, "overrides": args.set, "seed": seed,
        "config": dataclasses.asdict(config), "curve": [], "done": False, "env_id": args.env,
    }
    out["runs"][key] = record
    marks = set(eval_steps(config.total_timesteps, config.round_timesteps, args.eval_every))
    holder: Dict[str, Any] = {}
    clock = {"eval_s": 0.0, "start": time.perf_counter()}

    def hook(learner):
        holder["learner"] = learner

    def on_round(done: int, n_rounds: int) -> None:
        steps = done * config.round_timesteps
        if steps not in marks:
            return
        t0 = time.perf_counter()
        train_s = t0 - clock["start"] - clock["eval_s"]
        rets = evaluate(holder["learner"], args.env, args.episodes, seed=20_000)
        clock["eval_s"] += time.perf_counter() - t0
        record["curve"].append({
            "steps": steps, "train_wall_s": train_s, "mean_return": float(np.mean(rets)), "returns": rets,
        })
        print(f"{key}: {steps:>8d} steps {train_s:7.1f} s  return {np.mean(rets):8.1f}", flush=True)
        summarise(out, meta)
        write_atomic(path, json.dumps(jsonable(out), indent=1))

    th.set_num_threads(1)
    run = train_airl(demos, args.env, config, seed=seed, learner_hook=hook, round_callback=on_round)
    record.update(done=True, stats=run.stats, eval_wall_s=clock["eval_s"])
    summarise(out, meta)
    write_atomic(path, json.dumps(jsonable(out), indent=1))


def summarise(out: Dict[str, Any], meta: Dict[str, Any]) -> None:
    """Per variant: return at the milestones per seed, and train time to the demos' mean."""
    target = meta["mean_return"]
    table: Dict[str, Any] = {}
    for rec in out.get("runs", {}).values():
        name = rec["variant"]
        row = table.setdefault(name, {"seeds": {}})
        curve = rec["curve"]
        at = {}
        for m in MILESTONES:
            pts = [p for p in curve if p["steps"] >= 0.99 * m]  # 1M = 244 rounds of 4,096 = 999,424
            if pts:
                at[str(m)] = round(pts[0]["mean_return"], 1)
        hit = next((p for p in curve if p["mean_return"] >= target), None)
        last = curve[-1] if curve else None
        row["seeds"][str(rec["seed"])] = {
            "return_at": at,
            "first_at_demo_mean": None if hit is None else {"steps": hit["steps"], "train_wall_s": round(hit["train_wall_s"], 1)},
            "train_steps_per_s": None if not last else round(last["steps"] / last["train_wall_s"], 1),
            "done": rec["done"],
        }
    out["summary"] = {"demo_mean_return": target, "variants": table}


def run_throughput(args, demos, meta, out: Dict[str, Any], path: Path) -> None:
    """Alternate variants, timing ``--rounds`` rounds each after a warm-up round."""
    th.set_num_threads(1)
    res = out.setdefault("throughput" + args.tag, {"rounds": args.rounds, "repeats": args.repeats, "variants": {}})
    for rep in range(args.repeats):
        for name in args.variants:
            config = variant_config(name, 8192, {})
            config = config.replace(total_timesteps=(args.rounds + 1) * config.round_timesteps)
            sps = timed_rounds(demos, args.env, config, seed=100 + rep)
            res["variants"].setdefault(name, []).append(sps)
            print(f"throughput {name} rep {rep}: {sps:.0f} generator steps/s", flush=True)
            res["median_steps_per_s"] = {k: float(np.median(v)) for k, v in res["variants"].items()}
            if "stock" in res["median_steps_per_s"]:
                res["speedup_vs_stock"] = {
                    k: v / res["median_steps_per_s"]["stock"] for k, v in res["median_steps_per_s"].items()
                }
            write_atomic(path, json.dumps(jsonable(out), indent=1))


def timed_rounds(demos, env_id: str, config: AIRLConfig, *, seed: int) -> float:
    """Generator steps per second over all rounds but the first (setup and warm-up)."""
    times: List[float] = []
    last: Dict[str, Optional[float]] = {"t": None}

    def on_round(done: int, n_rounds: int) -> None:
        now = time.perf_counter()
        if last["t"] is not None:
            times.append(now - last["t"])
        last["t"] = now

    train_airl(demos, env_id, config, seed=seed, round_callback=on_round)
    return config.round_timesteps * len(times) / sum(times)


#: Functions whose cumulative time ``profile`` reports, per generator step.
PROFILED = {
    "ppo_update": ("stable_baselines3/ppo/ppo.py", "train"),
    "collect_rollouts": ("stable_baselines3/common/on_policy_algorithm.py", "collect_rollouts"),
    "env_step (DummyVecEnv.step_wait)": ("stable_baselines3/common/vec_env/dummy_vec_env.py", "step_wait"),
    "mujoco step (HalfCheetah.step)": ("gymnasium/envs/mujoco/half_cheetah_v4.py", "step"),
    "policy forward (ActorCriticPolicy.forward)": ("stable_baselines3/common/policies.py", "forward"),
    "reward net calls (predict_processed)": ("imitation/rewards/reward_nets.py", "predict_processed"),
    "batched labelling (FastAIRL.finish_rollout)": ("s3rr_gym/phase1/airl_round.py", "finish_rollout"),
    "discriminator updates (train_disc)": (None, "train_disc"),
    "DummyVecEnv info deepcopy": ("copy.py", "deepcopy"),
    "Adam steps (PPO + discriminator)": ("torch/optim/adam.py", "step"),
    "backward passes": ("torch/_tensor.py", "backward"),
}


def run_profile(args, demos, meta, out: Dict[str, Any], path: Path) -> None:
    """cProfile ``--rounds`` rounds of each variant; per-step microseconds of the main
    costs (profiler overhead inflates Python-heavy parts; compare within a variant)."""
    import cProfile
    import pstats

    th.set_num_threads(1)
    res = out.setdefault("profile", {})
    for name in args.variants:
        config = variant_config(name, 8192, {})
        config = config.replace(total_timesteps=args.rounds * config.round_timesteps)
        prof = cProfile.Profile()
        prof.enable()
        train_airl(demos, args.env, config, seed=200)
        prof.disable()
        stats = pstats.Stats(prof).stats
        total = {}
        for label, (file_end, func) in PROFILED.items():
            best = 0.0
            for (file, _, fname), (_, _, _, cum, _) in stats.items():
                if fname == func and (file_end is None or file.endswith(file_end)):
                    best = max(best, cum) if file_end is not None else best + cum
            total[label] = best
        if total["discriminator updates (train_disc)"]:
            # train_disc of a subclass calls the parent's: keep the outermost only
            total["discriminator updates (train_disc)"] = max(
                cum for (file, _, fname), (_, _, _, cum, _) in stats.items() if fname == "train_disc"
            )
        n = config.total_timesteps
        res[name] = {
            "rounds": args.rounds, "steps": n,
            "us_per_step": {k: round(v / n * 1e6, 1) for k, v in total.items()},
        }
        print(name, json.dumps(res[name]["us_per_step"]), flush=True)
        write_atomic(path, json.dumps(jsonable(out), indent=1))


def run_ppo_update(args, demos, meta, out: Dict[str, Any], path: Path) -> None:
    """PPO's update alone, on one fixed rollout: time per generator step of SB3's
    ``PPO.train`` with implementation-only changes (which must leave the parameters
    unchanged) and with a larger minibatch (which changes the learning)."""
    import copy

    from imitation.policies.base import NormalizeFeaturesExtractor
    from imitation.util import networks
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    th.set_num_threads(1)
    venv = make_vec_env(args.env, n_envs=8, seed=0)
    ppo = dict(STOCK_PPO)
    arch = list(ppo.pop("net_arch"))
    log_std = ppo.pop("log_std_init")

    def make(batch_size: int, optimizer_kwargs: Optional[Dict[str, Any]]) -> Any:
        pk = dict(net_arch=arch, features_extractor_class=NormalizeFeaturesExtractor, log_std_init=log_std,
                  features_extractor_kwargs=dict(normalize_class=networks.RunningNorm), optimizer_kwargs=optimizer_kwargs)
        kw = {**ppo, "batch_size": batch_size}
        model = PPO("MlpPolicy", venv, policy_kwargs=pk, seed=0, device="cpu", verbose=0, **kw)
        model.set_logger(configure(None, []))
        return model

    source = make(64, None)
    source.learn(8192)  # one rollout to update on
    state = copy.deepcopy(source.policy.state_dict())
    eps = {"eps": 1e-5}  # SB3's Adam eps when optimizer_kwargs is None
    cases = {
        "sb3 default (batch 64)": (64, None, True),
        "Adam foreach=True": (64, {**eps, "foreach": True}, True),
        "Adam fused=True": (64, {**eps, "fused": True}, True),
        "torch.distributions validation off": (64, None, False),
        "batch 256 (changes the learning)": (256, None, True),
    }
    res = out.setdefault("ppo_update", {"steps_per_update": 8192, "repeats": args.repeats, "cases": {}})
    ref = None
    validate = th.distributions.Distribution._validate_args
    for label, (batch, opt_kwargs, validation) in cases.items():
        model = make(batch, opt_kwargs)
        model.rollout_buffer = source.rollout_buffer
        times = []
        for _ in range(args.repeats):
            model.policy.load_state_dict(state)
            model.policy.optimizer = model.policy.optimizer_class(model.policy.parameters(), lr=ppo["learning_rate"], **model.policy.optimizer_kwargs)
            th.manual_seed(0)
            th.distributions.Distribution.set_default_validate_args(validation)
            try:
                t0 = time.perf_counter()
                model.train()
                times.append(time.perf_counter() - t0)
            finally:
                th.distributions.Distribution.set_default_validate_args(validate)
        params = [p.detach().clone() for p in model.policy.parameters()]
        if ref is None:
            ref = params
        diff = max(float((a - b).abs().max()) for a, b in zip(params, ref))
        res["cases"][label] = {"us_per_step": round(float(np.median(times)) / 8192 * 1e6, 1), "max_param_diff_vs_default": diff}
        print(label, res["cases"][label], flush=True)
        write_atomic(path, json.dumps(jsonable(out), indent=1))
    venv.close()


def main(argv: Optional[List[str]] = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("part", choices=["quality", "throughput", "profile", "ppo_update"])
    p.add_argument("--variants", nargs="+", default=["stock", "ours"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--eval-every", type=int, default=49_152)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--env", default=default_env_id("HalfCheetah"))
    p.add_argument("--demo-env", default=None, help="env of the demo PPO run (default: --env)")
    p.add_argument("--demo-timesteps", type=int, default=30_000)
    p.add_argument("--demos", help="train on these demos (an s3rr-gym .npz, e.g. a protocol cache's) instead")
    p.add_argument("--set", nargs="*", default=[], help="config overrides key=json, ppo.key=json")
    p.add_argument("--tag", default="", help="suffix of the run names (for --set variants)")
    p.add_argument("--rounds", type=int, default=6)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--out", default=str(RESULTS / "airl.json"))
    p.add_argument("--fresh", action="store_true")
    args = p.parse_args(argv)
    th.set_num_threads(1)
    if args.demos:  # e.g. a protocol cache's demos (s3rr-gym .npz), instead of the short PPO run's
        demos = load_npz(args.demos)
        if not all(getattr(t, "rews", None) is not None for t in demos):
            raise SystemExit(f"--demos {args.demos}: the demos carry no rewards (their returns are reported)")
        returns = [float(np.sum(t.rews)) for t in demos]
        meta = {"env_id": args.env, "ppo_timesteps": None, "n_episodes": len(demos), "returns": returns,
                "mean_return": float(np.mean(returns)), "best_return": float(np.max(returns)),
                "file": portable(str(args.demos)), "lengths": [len(t) for t in demos]}
    else:
        demos, meta = ppo_demos(args.env, timesteps=args.demo_timesteps, n_episodes=10, seed=0)
    path = Path(args.out)
    out: Dict[str, Any] = {}
    if path.is_file() and not args.fresh:
        out = json.loads(path.read_text())
    out.setdefault("commands", []).append(" ".join(["python", "benchmarks/airl.py", *(argv or sys.argv[1:])]))
    out["machine"] = machine_info()
    out["demos"] = {k: meta[k] for k in ("env_id", "ppo_timesteps", "n_episodes", "returns", "mean_return", "best_return",
                                         "file", "lengths") if k in meta}
    if args.part == "quality":
        run_quality(args, demos, meta, out, path)
    elif args.part == "throughput":
        run_throughput(args, demos, meta, out, path)
    elif args.part == "profile":
        run_profile(args, demos, meta, out, path)
    else:
        run_ppo_update(args, demos, meta, out, path)
    write_atomic(path, json.dumps(jsonable(out), indent=1))


if __name__ == "__main__":
    main()
