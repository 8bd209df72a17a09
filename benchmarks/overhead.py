"""Issue 2 benchmark: per-step cost of the reward wrappers and phase-3 throughput.

Times a HalfCheetah-v4 step raw, through LearnedRewardWrapper (one 2x256 net and the
default ensemble of 3), through LearnedRewardVecWrapper with 1 and 8 envs, and through
imitation's RewardVecEnvWrapper with the same network; then times phase 3 (the
regression) at the default settings on a HalfCheetah-sized dataset and compares its
GFLOP/s with a plain torch matrix product of the same shape.

    python benchmarks/overhead.py --out benchmarks/results/overhead.json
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

import gymnasium as gym
import numpy as np
import torch as th
from imitation.data.types import TrajectoryWithRew
from imitation.rewards.reward_wrapper import RewardVecEnvWrapper
from stable_baselines3.common.vec_env import DummyVecEnv

import s3rr_gym
from s3rr_gym import LearnedReward, LearnedRewardVecWrapper, LearnedRewardWrapper, RegressionConfig
from s3rr_gym._compat import default_env_id
from s3rr_gym.curve import fit_sigmoid
from s3rr_gym.data import DegradationDataset, DegradedTrajectory
from s3rr_gym.regression import regress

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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=5000, help="env steps per timing")
    p.add_argument("--repeats", type=int, default=5, help="timings per measurement (median reported)")
    p.add_argument("--regression-iterations", type=int, default=300)
    p.add_argument("--out", default="benchmarks/results/overhead.json")
    a = p.parse_args(argv)
    result = {
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
                    "torch": th.__version__, "numpy": np.__version__, "s3rr_gym": s3rr_gym.__version__},
        "env": ENV,
    }
    result["wrappers"] = bench_wrappers(a.steps, a.repeats)
    print(json.dumps(result["wrappers"], indent=2))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=2))
    result["regression"] = bench_regression(a.regression_iterations)
    print(json.dumps(result["regression"], indent=2))
    Path(a.out).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
