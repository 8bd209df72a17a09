"""Issues 2 and 19 benchmark: what the learned reward costs per step and per training run.

Sections (``--sections``, all by default, in this order; the JSON is rewritten after each):

* ``batch1``: the batch-1 reward against its floor, timed as the thread's CPU time (the
  decision: on a shared machine wall time mostly measures the other jobs) and as wall time.
  Interleaved rounds of HalfCheetah-v4
  steps, each round one block per variant with the same actions: the raw env; the raw
  env plus the *floor* (one native call that streams as many float32 weights as the
  default reward has: one ``np.dot`` of a preallocated 256-vector with a preallocated
  ``(256, n / 256)`` matrix, the faster orientation here); ``LearnedRewardWrapper`` with the default reward (an ensemble of
  3 × 2×256); and the raw env plus the previous per-member kernel (one product per member
  and layer), kept here as the before; and the wrapper with its reward replaced by a
  constant (``wrapper_python_only``: the wrapper's own Python). Per round: overhead = wrapper − raw, floor =
  floor step − raw, ratio = overhead / floor; the median and quartiles over the rounds.
  The same three kernels are also timed alone in a hot loop (no env between calls).
* ``ppo``: what a user feels. SB3 PPO with its default settings (``PPO("MlpPolicy",
  env)``) trained a fixed number of steps on the raw env and on the learned-reward env,
  at 1 env (``LearnedRewardWrapper``) and at 8 envs (``make_vec_env`` +
  ``LearnedRewardVecWrapper``); the four runs of a repeat in a rotated order, the same
  seed for raw and learned; the ratio learned / raw per repeat, with its spread.
* ``wrappers``: per-step cost raw, through both wrappers (one 2x256 net and the ensemble
  of 3) at 1 and 8 envs, and through imitation's RewardVecEnvWrapper (issue 2).
* ``regression``: phase 3 at the default settings on a HalfCheetah-sized dataset, its
  GFLOP/s against a plain torch matrix product of the same shape.

    python benchmarks/overhead.py --out benchmarks/results/overhead.json   # ~10-15 min on 2 cores

Quote ratios from one run: the absolute numbers move with the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable, Dict

import gymnasium as gym
import numpy as np
import torch as th
from imitation.data.types import TrajectoryWithRew
from imitation.rewards.reward_wrapper import RewardVecEnvWrapper
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import s3rr_gym
from s3rr_gym import LearnedReward, LearnedRewardVecWrapper, LearnedRewardWrapper, RegressionConfig
from s3rr_gym._compat import default_env_id
from s3rr_gym.phase1.dataset import DegradationDataset, DegradedTrajectory
from s3rr_gym.phase2.curve import fit_sigmoid
from s3rr_gym.phase3.regression import regress

ENV = default_env_id("HalfCheetah")


def _reward(n_members: int, seed: int = 0) -> LearnedReward:
    env = gym.make(ENV)
    th.manual_seed(seed)
    r = LearnedReward(env.observation_space, env.action_space, hidden_sizes=(256, 256), ensemble_size=n_members)
    env.close()
    return r.eval()


def _time_gym(env: gym.Env, steps: int, actions: np.ndarray) -> float:
    env.reset(seed=0)
    t = time.perf_counter()
    for i in range(steps):
        _, _, term, trunc, _ = env.step(actions[i])
        if term or trunc:
            env.reset()
    return (time.perf_counter() - t) / steps


def _time_vec(venv, steps: int, actions: np.ndarray) -> float:
    venv.reset()
    n = venv.num_envs
    t = time.perf_counter()
    for i in range(steps):
        venv.step(actions[i % len(actions)][None].repeat(n, 0))
    return (time.perf_counter() - t) / steps / n  # per env step


def _median(fn, repeats: int) -> float:
    return statistics.median(fn() for _ in range(repeats))


def bench_wrappers(steps: int, repeats: int) -> dict:
    env0 = gym.make(ENV)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps,) + env0.action_space.shape).astype(np.float32)
    env0.close()
    one, three = _reward(1), _reward(3)
    out = {}
    out["raw_us"] = 1e6 * _median(lambda: _time_gym(gym.make(ENV), steps, actions), repeats)
    out["wrapper_1net_us"] = 1e6 * _median(lambda: _time_gym(LearnedRewardWrapper(gym.make(ENV), one), steps, actions), repeats)
    out["wrapper_ensemble3_us"] = 1e6 * _median(
        lambda: _time_gym(LearnedRewardWrapper(gym.make(ENV), three), steps, actions), repeats
    )
    def vec(n: int, wrap) -> float:
        vsteps = max(steps // n, 200)
        return 1e6 * _median(lambda: _time_vec(wrap(DummyVecEnv([lambda: gym.make(ENV)] * n)), vsteps, actions), repeats)

    for n in (1, 8):
        out[f"vec{n}_raw_us_per_env_step"] = vec(n, lambda v: v)
        for name, net in (("1net", one), ("ensemble3", three)):
            out[f"vec{n}_wrapper_{name}_us_per_env_step"] = vec(n, lambda v, net=net: LearnedRewardVecWrapper(v, net))

            def reward_fn(obs, acts, next_obs, dones, net=net):
                return net.predict(obs, acts, next_obs)

            out[f"vec{n}_imitation_{name}_us_per_env_step"] = vec(
                n, lambda v, fn=reward_fn: RewardVecEnvWrapper(v, fn)
            )
    raw = out["raw_us"]
    out["overhead_1net_pct"] = 100 * (out["wrapper_1net_us"] - raw) / raw
    out["overhead_ensemble3_pct"] = 100 * (out["wrapper_ensemble3_us"] - raw) / raw
    out["speedup_vs_imitation_1env_1net"] = out["vec1_imitation_1net_us_per_env_step"] / out["wrapper_1net_us"]
    out["speedup_vs_imitation_1env_ensemble3"] = out["vec1_imitation_ensemble3_us_per_env_step"] / out["wrapper_ensemble3_us"]
    out["targets"] = {
        "overhead_1net_pct<=15": out["overhead_1net_pct"] <= 15,
        "overhead_ensemble3_pct<=30": out["overhead_ensemble3_pct"] <= 30,
        "speedup_vs_imitation_1env>=4": min(out["speedup_vs_imitation_1env_1net"], out["speedup_vs_imitation_1env_ensemble3"]) >= 4,
    }
    return out


def _spread(values) -> dict:
    v = np.asarray(list(values), dtype=np.float64)
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "min": float(v.min()), "max": float(v.max()),
            "n": int(v.size)}


def _per_member_kernel(pred):
    """The previous batch-1 kernel (before issue 19), rebuilt from a predictor's weights
    as the before of the same run: the members' first layers fused, then one ``dot`` per
    member for each middle layer, biases folded through constant units, ReLU against a
    scalar 0."""
    first, stacked, w_last = pred._first1, [list(w) for w in pred._stacked1], pred._w_last1
    m_count = pred.n_members
    x1 = np.ones(first.shape[0], dtype=np.float32)
    hidden = [np.empty(m_count * (w + 1), dtype=np.float32) for w in pred.widths]
    widths = [w + 1 for w in pred.widths]
    zero = np.float32(0.0)

    def one(x):
        x1[:-1] = x
        h = hidden[0]
        np.dot(x1, first, out=h)
        np.maximum(h, zero, out=h)
        for li in range(1, len(hidden)):
            nxt, wi, wo = hidden[li], widths[li - 1], widths[li]
            for m, wm in enumerate(stacked[li - 1]):
                np.dot(h[m * wi:(m + 1) * wi], wm, out=nxt[m * wo:(m + 1) * wo])
            np.maximum(nxt, zero, out=nxt)
            h = nxt
        return float(np.dot(h, w_last))

    return one


def _kernel_parts(pred, x: np.ndarray) -> Dict[str, Callable[[], Any]]:
    """The batch-1 kernel's native calls one by one, on its own buffers (the default
    two hidden layers): where its time goes beside the floor's single call."""
    x1, first, (w_mid,), w_last = pred._x1, pred._first1, pred._stacked1, pred._w_last1
    h0, h1 = pred._h1
    v0, v1 = h0.reshape(pred.n_members, 1, -1), h1.reshape(pred.n_members, 1, -1)
    z0, z1 = np.zeros_like(h0), np.zeros_like(h1)
    x_in = x1[:-1]
    return {
        "python_call": lambda: None,
        "input_copy": lambda: x_in.__setitem__(Ellipsis, x),
        "first_layer_dot": lambda: np.dot(x1, first, out=h0),
        "relu_1": lambda: np.maximum(h0, z0, out=h0),
        "middle_layer_matmul": lambda: np.matmul(v0, w_mid, out=v1),
        "relu_2": lambda: np.maximum(h1, z1, out=h1),
        "last_layer_dot": lambda: float(np.dot(h1, w_last)),
    }


def bench_batch1(steps: int, rounds: int, hot_calls: int) -> dict:
    """The batch-1 reward's overhead against its floor (see the module docstring)."""
    reward = _reward(3)
    pred = reward.numpy_predictor()
    kernel, before = pred.batch1(), _per_member_kernel(pred)
    n_weights = int(sum(p.numel() for p in reward.members.parameters()))
    # the floor: vector @ (256, n / 256) matrix, the faster orientation of the two here
    # (the other, matrix @ vector, is timed alone in the hot loop as floor_matrix_vector)
    floor_w = np.random.default_rng(1).standard_normal((256, (n_weights + 255) // 256)).astype(np.float32)
    floor_v = np.random.default_rng(2).standard_normal(256).astype(np.float32)
    floor_y = np.empty(floor_w.shape[1], dtype=np.float32)
    floor_wt = np.ascontiguousarray(floor_w.T)

    def floor(_obs=None):
        np.dot(floor_v, floor_w, out=floor_y)

    def floor_matrix_vector(_obs=None):
        np.dot(floor_wt, floor_v, out=floor_y)

    env0 = gym.make(ENV)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps,) + env0.action_space.shape).astype(np.float32)
    env0.close()
    x = np.random.default_rng(3).standard_normal(reward.obs_dim)
    check = float(reward.predict(None, None, x[None])[0])
    if abs(kernel(x) - check) > 1e-5 * (1 + abs(check)) or abs(before(x) - check) > 1e-5 * (1 + abs(check)):
        raise RuntimeError("the kernels disagree with the torch ensemble")

    def block(env, fn):
        def run():
            env.reset(seed=0)
            c, t = time.thread_time(), time.perf_counter()
            for i in range(steps):
                obs, _, term, trunc, _ = env.step(actions[i])
                if fn is not None:
                    fn(obs)
                if term or trunc:
                    env.reset()
            return (time.perf_counter() - t) / steps, (time.thread_time() - c) / steps
        return run

    python_only = LearnedRewardWrapper(gym.make(ENV), reward)
    python_only._reward_of_obs = lambda obs: 0.0  # the wrapper's own Python, no reward maths
    variants = {"raw": block(gym.make(ENV), None), "floor": block(gym.make(ENV), floor),
                "wrapper": block(LearnedRewardWrapper(gym.make(ENV), reward), None),
                "before_per_member": block(gym.make(ENV), before),
                "wrapper_python_only": block(python_only, None)}
    times = {k: [] for k in variants}
    cpu = {k: [] for k in variants}
    order = list(variants)
    for r in range(rounds):
        for k in order[r % len(order):] + order[:r % len(order)]:
            w, c = variants[k]()
            times[k].append(1e6 * w)
            cpu[k].append(1e6 * c)

    def hot(fn):
        c, t = time.thread_time(), time.perf_counter()
        for _ in range(hot_calls):
            fn(x)
        return 1e6 * (time.perf_counter() - t) / hot_calls, 1e6 * (time.thread_time() - c) / hot_calls

    hot_times = {"floor": [], "floor_matrix_vector": [], "kernel": [], "before_per_member": []}
    hot_cpu = {k: [] for k in hot_times}
    for _ in range(rounds):
        for k, fn in (("floor", floor), ("floor_matrix_vector", floor_matrix_vector), ("kernel", kernel),
                      ("before_per_member", before)):
            w, c = hot(fn)
            hot_times[k].append(w)
            hot_cpu[k].append(c)

    parts = _kernel_parts(pred, x) if len(pred.widths) == 2 else {}
    part_cpu: Dict[str, list] = {k: [] for k in parts}
    for _ in range(rounds):
        for k, fn in parts.items():
            c = time.thread_time()
            for _ in range(hot_calls):
                fn()
            part_cpu[k].append(1e6 * (time.thread_time() - c) / hot_calls)

    def compare(t: Dict[str, list], h: Dict[str, list]) -> dict:
        raw, fl, wr, bf, py = (np.array(t[k]) for k in ("raw", "floor", "wrapper", "before_per_member",
                                                         "wrapper_python_only"))
        return {
            "step_us": {k: _spread(v) for k, v in t.items()},
            "overhead_us": {"wrapper": _spread(wr - raw), "floor": _spread(fl - raw),
                            "before_per_member": _spread(bf - raw), "wrapper_python_only": _spread(py - raw)},
            "ratio_wrapper_overhead_to_floor": _spread((wr - raw) / (fl - raw)),
            "ratio_of_median_overheads": float(np.median(wr - raw) / np.median(fl - raw)),
            "ratio_before_overhead_to_floor": _spread((bf - raw) / (fl - raw)),
            "ratio_of_median_overheads_before": float(np.median(bf - raw) / np.median(fl - raw)),
            "wrapper_step_to_raw_step": _spread(wr / raw),
            "hot_loop_us": {k: _spread(v) for k, v in h.items()},
            "hot_ratio_kernel_to_floor": _spread(np.array(h["kernel"]) / np.array(h["floor"])),
            "hot_ratio_before_to_floor": _spread(np.array(h["before_per_member"]) / np.array(h["floor"])),
        }

    by_cpu, by_wall = compare(cpu, hot_cpu), compare(times, hot_times)
    return {
        "what": "HalfCheetah-v4 steps; the default reward (3 members x 2x256); per round one block of each "
                "variant, rotated order; us per step, as the timing thread's CPU time (cpu: what an idle "
                "machine would show; the decision) and as wall time (wall: includes the waits of a loaded machine)",
        "steps_per_block": steps, "rounds": rounds, "hot_calls": hot_calls, "reward_weights": n_weights,
        "reward_weights_mib": n_weights * 4 / 2**20,
        "floor_what": f"one np.dot of a preallocated 256-vector with a preallocated (256, {floor_w.shape[1]}) "
                      "float32 matrix into a preallocated output: the reward's weights streamed once plus one "
                      "native call",
        "cpu": by_cpu, "wall": by_wall,
        "kernel_parts_hot_cpu_us": {
            "what": "each native call of the batch-1 kernel alone in a hot loop (thread CPU time, median over "
                    "rounds): the kernel is these six calls in one Python function; the floor is one call",
            **{k: float(np.median(v)) for k, v in part_cpu.items()},
            "sum_of_calls": float(sum(np.median(v) for k, v in part_cpu.items() if k != "python_call")),
            "floor": float(np.median(hot_cpu["floor"])), "kernel": float(np.median(hot_cpu["kernel"])),
        },
        "target": "wrapper overhead <= 1.5x the floor's (per-round median ratio, CPU time)",
        "target_met": bool(by_cpu["ratio_wrapper_overhead_to_floor"]["median"] <= 1.5),
    }


def bench_ppo(steps_1env: int, steps_8env: int, repeats: int, seed: int = 0) -> dict:
    """SB3 PPO (default settings) on the raw env vs the learned-reward env, 1 and 8 envs."""
    reward = _reward(3)

    def run(n_envs: int, learned: bool) -> dict:
        if n_envs == 1:
            env = gym.make(ENV)
            env = LearnedRewardWrapper(env, reward) if learned else env
            steps = steps_1env
        else:
            env = make_vec_env(ENV, n_envs=n_envs, seed=seed)
            env = LearnedRewardVecWrapper(env, reward) if learned else env
            steps = steps_8env
        model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
        c0, t = os.times(), time.perf_counter()
        model.learn(steps)
        wall = time.perf_counter() - t
        c1 = os.times()
        env.close()
        return {"wall_s": wall, "cpu_s": (c1.user + c1.system) - (c0.user + c0.system),
                "timesteps": int(model.num_timesteps)}

    variants = [("1env_raw", 1, False), ("1env_learned", 1, True), ("8env_raw", 8, False), ("8env_learned", 8, True)]
    runs = {name: [] for name, _, _ in variants}
    for r in range(repeats):
        for name, n, learned in variants[r % 4:] + variants[:r % 4]:
            runs[name].append(run(n, learned))
            print(f"  ppo repeat {r} {name}: {runs[name][-1]['wall_s']:.1f} s wall, "
                  f"{runs[name][-1]['cpu_s']:.1f} CPU-s", flush=True)
    out = {
        "what": "SB3 PPO('MlpPolicy', env) with SB3's default settings, learn(timesteps) wall time; raw env vs "
                "LearnedRewardWrapper (1 env) / make_vec_env + LearnedRewardVecWrapper (8 envs), default reward "
                "(3 x 2x256); per repeat the four runs in a rotated order",
        "repeats": repeats, "seed": seed, "torch_threads": th.get_num_threads(), "runs": runs,
    }
    for n in ("1env", "8env"):
        for unit in ("wall_s", "cpu_s"):
            ratios = [a[unit] / b[unit] for a, b in zip(runs[f"{n}_learned"], runs[f"{n}_raw"])]
            tag = "" if unit == "wall_s" else "_cpu"
            out[f"ratio_{n}{tag}"] = {**_spread(ratios), "values": ratios}
            out[f"{unit}_{n}_raw"] = _spread(x[unit] for x in runs[f"{n}_raw"])
            out[f"{unit}_{n}_learned"] = _spread(x[unit] for x in runs[f"{n}_learned"])
    out["target"] = ("learned / raw <= 1.05 at 1 env and at 8 envs (median over repeats; ratio_*: wall time, "
                     "ratio_*_cpu: the process's CPU time, which a loaded machine disturbs less)")
    out["target_met_wall"] = bool(out["ratio_1env"]["median"] <= 1.05 and out["ratio_8env"]["median"] <= 1.05)
    out["target_met_cpu"] = bool(out["ratio_1env_cpu"]["median"] <= 1.05 and out["ratio_8env_cpu"]["median"] <= 1.05)
    return out


def _synthetic_dataset(n_levels: int, per_level: int, horizon: int, seed: int = 0) -> DegradationDataset:
    env = gym.make(ENV)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    rng = np.random.default_rng(seed)
    items = []
    for li in range(n_levels):
        eta = li / (n_levels - 1)
        for _ in range(per_level):
            obs = rng.normal(size=(horizon + 1, obs_dim)).astype(np.float32) + eta
            traj = TrajectoryWithRew(
                obs=obs, acts=rng.uniform(-1, 1, (horizon, act_dim)).astype(np.float32), infos=None,
                terminal=False, rews=np.full(horizon, 1.0 - eta, dtype=np.float32),
            )
            items.append(DegradedTrajectory(eta=eta, trajectory=traj, reference_return=float(horizon * (1 - eta))))
    return DegradationDataset(items)


def _matmul_gflops(rows: int, seconds: float = 3.0) -> float:
    a, w = th.randn(rows, 256), th.randn(256, 256)
    for _ in range(3):
        a @ w
    n, t = 0, time.perf_counter()
    while time.perf_counter() - t < seconds:
        a @ w
        n += 1
    return 2 * rows * 256 * 256 * n / (time.perf_counter() - t) / 1e9


def bench_regression(iterations: int) -> dict:
    ds = _synthetic_dataset(20, 5, 1000)
    levels, means = ds.level_means("reference")
    curve = fit_sigmoid(levels, means)
    cfg = RegressionConfig(iterations=iterations, ensemble_size=1)
    env = gym.make(ENV)
    reward = LearnedReward(env.observation_space, env.action_space, ensemble_size=1)
    env.close()
    t = time.perf_counter()
    res = regress(reward, ds, curve, cfg, seed=0)
    wall = time.perf_counter() - t
    default = RegressionConfig()
    flops_per_iter = res.flops / iterations
    member_tflop_default = flops_per_iter * default.iterations / 1e12
    mean_rows = (default.snippet_min_length + default.snippet_max_length - 1) / 2 * default.batch_size
    return {
        "iterations_timed": iterations,
        "wall_s": wall,
        "gflops_per_s": res.gflops_per_s,
        "torch_matmul_gflops_per_s": _matmul_gflops(int(mean_rows)),
        "tflop_per_member_at_defaults": member_tflop_default,
        "projected_member_s_at_defaults": wall / iterations * default.iterations,
        "projected_ensemble_s_at_defaults": wall / iterations * default.iterations * default.ensemble_size,
        "torch_threads": th.get_num_threads(),
    }


SECTIONS = ("batch1", "ppo", "wrappers", "regression")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    p.add_argument("--steps", type=int, default=5000, help="env steps per timing (wrappers)")
    p.add_argument("--repeats", type=int, default=5, help="timings per measurement (wrappers; median reported)")
    p.add_argument("--batch1-steps", type=int, default=1000, help="env steps per block (batch1)")
    p.add_argument("--batch1-rounds", type=int, default=30, help="interleaved rounds (batch1)")
    p.add_argument("--hot-calls", type=int, default=300, help="kernel calls per hot-loop timing (batch1)")
    p.add_argument("--ppo-steps-1env", type=int, default=10_240, help="PPO timesteps at 1 env (5 rollouts of 2,048)")
    p.add_argument("--ppo-steps-8env", type=int, default=16_384,
                   help="PPO timesteps at 8 envs (1 rollout of 8 x 2,048)")
    p.add_argument("--ppo-repeats", type=int, default=3)
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads (1: a steadier timing on a shared machine; recorded)")
    p.add_argument("--regression-iterations", type=int, default=300)
    p.add_argument("--conditions", default="",
                   help="how the machine was run for these sections (recorded in section_runs), "
                        "e.g. 'background jobs paused'")
    p.add_argument("--out", default="benchmarks/results/overhead.json")
    p.add_argument("--merge", action="store_true",
                   help="keep the other sections already in --out (each section records its own command and time)")
    a = p.parse_args(argv)
    th.set_num_threads(a.torch_threads)
    result = {
        "command": " ".join(["python", "benchmarks/" + Path(sys.argv[0]).name, *sys.argv[1:]]),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
                    "torch": th.__version__, "numpy": np.__version__, "s3rr_gym": s3rr_gym.__version__,
                    "load_average_at_start": list(os.getloadavg())},
        "env": ENV, "torch_threads": a.torch_threads,
    }
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if a.merge and out.is_file():
        old = json.loads(out.read_text())
        kept = {k: old[k] for k in SECTIONS if k in old and k not in a.sections}
        runs = old.get("section_runs", {})
        result = {**old, **result, **kept, "section_runs": runs}
        result["section_wall_s"] = {k: v for k, v in old.get("section_wall_s", {}).items() if k in kept}
    result.setdefault("section_runs", {})
    for section in a.sections:
        t = time.perf_counter()
        if section == "batch1":
            result["batch1"] = bench_batch1(a.batch1_steps, a.batch1_rounds, a.hot_calls)
        elif section == "ppo":
            result["ppo"] = bench_ppo(a.ppo_steps_1env, a.ppo_steps_8env, a.ppo_repeats)
        elif section == "wrappers":
            result["wrappers"] = bench_wrappers(a.steps, a.repeats)
        else:
            result["regression"] = bench_regression(a.regression_iterations)
        result.setdefault("section_wall_s", {})[section] = time.perf_counter() - t
        result["section_runs"][section] = {"command": result["command"],
                                           "finished": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                                           "load_average": list(os.getloadavg()),
                                           **({"conditions": a.conditions} if a.conditions else {})}
        result["machine"]["load_average_now"] = list(os.getloadavg())
        print(json.dumps({section: result[section]}, indent=2)[:4000], flush=True)
        out.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
