"""Helpers shared by the benchmark scripts: quick suboptimal demos, machine info, JSON.

Suboptimal demos come from SB3 PPO trained briefly on the true reward with rl-zoo's
HalfCheetah settings and VecNormalize (DESIGN.md: about 1,000 true return after about
30k steps, about 100 s on one core), then rolled out stochastically for full episodes.
They are cached as ``.npz`` so every benchmark of a machine reuses the same demos::

    from benchmarks.common import ppo_demos
    demos, meta = ppo_demos("HalfCheetah-v4", timesteps=30_000, n_episodes=10, seed=0)
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np

from s3rr_gym._util import jsonable  # noqa: E402,F401  (re-exported for the benchmark scripts)

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"

#: rl-baselines3-zoo's PPO settings for HalfCheetah (used with VecNormalize).
RLZOO_HALFCHEETAH_PPO: Dict[str, Any] = dict(
    n_steps=512, batch_size=64, gamma=0.98, learning_rate=2.0633e-05, ent_coef=0.000401762,
    clip_range=0.1, n_epochs=20, gae_lambda=0.92, max_grad_norm=0.8, vf_coef=0.58096,
)
RLZOO_HALFCHEETAH_POLICY: Dict[str, Any] = dict(
    log_std_init=-2.0, ortho_init=False, net_arch=dict(pi=[256, 256], vf=[256, 256])
)


def demo_cache_path(env_id: str, timesteps: int, n_episodes: int, seed: int,
                    max_episode_steps: Optional[int] = None) -> Path:
    cap = "" if max_episode_steps is None else f"_cap{max_episode_steps}"
    return RESULTS / f"demos_{env_id}_ppo{timesteps}_n{n_episodes}_seed{seed}{cap}.npz"


def ppo_demos(
    env_id: str = "HalfCheetah-v4",
    *,
    timesteps: int = 30_000,
    n_episodes: int = 10,
    seed: int = 0,
    max_episode_steps: Optional[int] = None,
    cache: Optional[Path] = None,
    verbose: bool = True,
):
    """Suboptimal demos: PPO on the true reward for ``timesteps`` steps, then
    ``n_episodes`` stochastic rollouts (true rewards kept in ``rews``).

    Returns ``(demos, meta)``; ``meta`` holds the returns, the budget and the wall time.
    The result is cached in ``cache`` (default: ``benchmarks/results/demos_*.npz``) and
    read back from there when present.
    """
    from imitation.data.types import TrajectoryWithRew

    path = Path(cache) if cache is not None else demo_cache_path(env_id, timesteps, n_episodes, seed, max_episode_steps)
    if path.is_file():
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            demos = [
                TrajectoryWithRew(obs=data[f"obs_{i}"], acts=data[f"acts_{i}"], infos=None,
                                  terminal=bool(data[f"terminal_{i}"]), rews=data[f"rews_{i}"])
                for i in range(meta["n_episodes"])
            ]
        meta["cache"] = str(path)
        meta["cached"] = True
        return demos, meta

    import torch as th
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from s3rr_gym.phase1.airl import make_env_fn
    from s3rr_gym.phase1.rollouts import collect_episodes

    started = time.perf_counter()
    venv = VecNormalize(make_vec_env(env_id, n_envs=1, seed=seed), gamma=RLZOO_HALFCHEETAH_PPO["gamma"])
    model = PPO(
        "MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
        policy_kwargs=dict(RLZOO_HALFCHEETAH_POLICY, activation_fn=th.nn.ReLU), **RLZOO_HALFCHEETAH_PPO,
    )
    model.learn(timesteps)
    train_s = time.perf_counter() - started
    mean, var, clip = venv.obs_rms.mean.copy(), venv.obs_rms.var.copy(), venv.clip_obs
    venv.close()

    def act(obs: np.ndarray) -> np.ndarray:  # the policy sees normalised observations
        norm = np.clip((obs - mean) / np.sqrt(var + 1e-8), -clip, clip).astype(np.float32)
        a, _ = model.predict(norm, deterministic=False)
        return a

    th.manual_seed(seed)
    demos = collect_episodes(act, make_env_fn(env_id, {}), n_episodes, seed=10_000 + seed,
                             max_episode_steps=max_episode_steps)
    returns = [float(np.sum(t.rews)) for t in demos]
    meta = {
        "env_id": env_id, "ppo_timesteps": timesteps, "n_episodes": n_episodes, "seed": seed,
        "max_episode_steps": max_episode_steps, "returns": returns, "mean_return": float(np.mean(returns)),
        "best_return": float(np.max(returns)), "lengths": [len(t) for t in demos],
        "train_wall_s": train_s, "wall_s": time.perf_counter() - started,
        "ppo": RLZOO_HALFCHEETAH_PPO, "policy": {k: str(v) for k, v in RLZOO_HALFCHEETAH_POLICY.items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: Dict[str, Any] = {"meta": np.array(json.dumps(meta))}
    for i, t in enumerate(demos):
        arrays.update({f"obs_{i}": t.obs, f"acts_{i}": t.acts, f"rews_{i}": t.rews,
                       f"terminal_{i}": np.array(t.terminal)})
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    if verbose:
        print(f"demos: PPO {timesteps} steps ({train_s:.0f} s), {n_episodes} episodes, "
              f"mean return {meta['mean_return']:.1f}, best {meta['best_return']:.1f} -> {path}", flush=True)
    meta["cache"] = str(path)
    meta["cached"] = False
    return demos, meta


def machine_info() -> Dict[str, Any]:
    """CPU, platform, package versions, torch threads and the git commit."""
    import torch as th

    versions = {}
    for pkg in ("s3rr-gym", "imitation", "stable-baselines3", "gymnasium", "mujoco", "torch", "numpy", "scipy"):
        try:
            versions[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            versions[pkg] = None
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True,
                                    text=True).stdout.strip())
    except OSError:
        commit, dirty = None, None
    return {
        "cpu_count": os.cpu_count(), "torch_threads": th.get_num_threads(), "platform": platform.platform(),
        "processor": platform.processor(), "python": platform.python_version(), "packages": versions,
        "git_commit": commit, "git_dirty": dirty,
    }


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file (a kill never leaves half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
