"""Helpers shared by the benchmark scripts: quick suboptimal demos, machine info, JSON.

Suboptimal demos come from SB3 PPO trained briefly on the true reward with rl-zoo's
HalfCheetah settings and VecNormalize (:func:`s3rr_gym.agents.train_ppo`; docs/design.md:
about 1,000 true return after about 30k steps, about 100 s on one core), then rolled out
stochastically for full episodes.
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
import sys
import time
from pathlib import Path
from typing import Any, Callable, Dict, Optional

import numpy as np

from s3rr_gym._compat import default_env_id
from s3rr_gym._util import atomic_write, jsonable  # noqa: F401  (jsonable: re-exported for the scripts)
from s3rr_gym.agents import plain_hyperparams, train_ppo
from s3rr_gym.demos.formats import load_npz, save_npz

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"

def demo_cache_path(env_id: str, timesteps: int, n_episodes: int, seed: int,
                    max_episode_steps: Optional[int] = None) -> Path:
    cap = "" if max_episode_steps is None else f"_cap{max_episode_steps}"
    return RESULTS / f"demos_{env_id}_ppo{timesteps}_n{n_episodes}_seed{seed}{cap}.npz"


def ppo_demos(
    env_id: str = default_env_id("HalfCheetah"),
    *,
    timesteps: int = 30_000,
    n_episodes: int = 10,
    seed: int = 0,
    max_episode_steps: Optional[int] = None,
    cache: Optional[Path] = None,
    verbose: bool = True,
):
    """Suboptimal demos: PPO on the true reward for ``timesteps`` steps
    (:func:`s3rr_gym.agents.train_ppo`, rl-zoo's settings), then ``n_episodes``
    stochastic rollouts (true rewards kept in ``rews``).

    Returns ``(demos, meta)``; ``meta`` holds the returns, the budget and the wall time.
    The result is cached in ``cache`` (default: ``benchmarks/results/demos_*.npz``) and
    read back from there when present.
    """
    path = Path(cache) if cache is not None else demo_cache_path(env_id, timesteps, n_episodes, seed, max_episode_steps)
    if path.is_file():
        demos = load_npz(path)
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
        meta["cache"] = str(path)
        meta["cached"] = True
        return demos, meta

    started = time.perf_counter()
    agent = train_ppo(env_id, timesteps, seed=seed, label="benchmark demos")
    demos = agent.rollouts(n_episodes, seed=10_000 + seed, max_episode_steps=max_episode_steps)
    returns = [float(np.sum(t.rews)) for t in demos]
    meta = {
        "env_id": env_id, "ppo_timesteps": timesteps, "n_episodes": n_episodes, "seed": seed,
        "max_episode_steps": max_episode_steps, "returns": returns, "mean_return": float(np.mean(returns)),
        "best_return": float(np.max(returns)), "lengths": [len(t) for t in demos],
        "train_wall_s": agent.wall_s, "wall_s": time.perf_counter() - started,
        "ppo": plain_hyperparams(agent.hyperparams),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    save_npz(tmp, demos, meta=np.array(json.dumps(jsonable(meta))))
    os.replace(tmp, path)
    if verbose:
        print(f"demos: PPO {timesteps} steps ({agent.wall_s:.0f} s), {n_episodes} episodes, "
              f"mean return {meta['mean_return']:.1f}, best {meta['best_return']:.1f} -> {path}", flush=True)
    meta["cache"] = str(path)
    meta["cached"] = False
    return demos, meta


def portable(text: str) -> str:
    """A recorded command without this machine's paths: the interpreter becomes ``python``
    and paths under the repository root become relative to it."""
    return text.replace(sys.executable, "python").replace(str(ROOT) + os.sep, "")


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
    """Write ``text`` to ``path`` whole or not at all (the package's
    :func:`s3rr_gym._util.atomic_write`: a kill never leaves half a file)."""
    atomic_write(Path(path), text.encode())


def write_doc(path: Path, doc: Any) -> None:
    """A results document as indented JSON (:func:`jsonable` first), written atomically."""
    write_atomic(path, json.dumps(jsonable(doc), indent=2))


def add_run(path: Path, key: str, row: Any, fresh: Dict[str, Any], summarise: Callable[[Dict[str, Any]], None]) -> None:
    """Add ``row`` under ``runs[key]`` of the results document at ``path`` (``fresh`` when there
    is none), let ``summarise`` update the document's summaries, and write it; under a file
    lock, so runs started side by side add to one file."""
    import fcntl
    import hashlib
    import tempfile

    digest = hashlib.sha1(str(Path(path).resolve()).encode()).hexdigest()[:12]
    with open(Path(tempfile.gettempdir()) / f"results-{digest}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        doc = json.loads(Path(path).read_text()) if Path(path).is_file() else fresh
        doc["runs"][key] = row
        summarise(doc)
        write_doc(path, doc)
