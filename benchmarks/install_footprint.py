"""Install footprint of s3rr-gym's installs (docs/install.md): packages, venv size, wall time.

For each install, from this checkout, in a fresh virtual environment (under a temporary folder),
with the package caches off (``pip --no-cache-dir``, ``uv --no-cache``: every wheel but torch's is
downloaded, as on a fresh machine):

* ``stable``: ``pip install torch==2.13.0`` then ``pip install -e .`` (gymnasium 0.29, SB3 2.2.1);
* ``modern``: ``pip install torch==2.13.0 uv`` then ``uv pip install --override overrides.txt -e .``
  (today's stack: gymnasium 1.x, SB3 2.9, numpy 2);
* ``lean``: as modern with ``overrides-lean.txt`` (imitation's dependencies that s3rr-gym never
  imports dropped).

Then checks the install runs the package: imports every s3rr_gym module, fits a reward on
Pendulum-v1 with a seconds-long budget (imitation's AIRL, noise levels, the sigmoid curve,
phase 3), saves and loads the run and trains PPO on the learned reward. Writes
``benchmarks/results/install_footprint.json``::

    PYTHONPATH=. .venv/bin/python benchmarks/install_footprint.py   # all three, ~5-10 min
    python benchmarks/install_footprint.py --installs lean
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import RESULTS, machine_info, write_atomic  # noqa: E402

TORCH = "torch==2.13.0"
INSTALLS: Dict[str, Dict[str, Any]] = {
    "stable": {"first": ["pip", "install", "--no-cache-dir", TORCH],
               "then": ["pip", "install", "--no-cache-dir", "-e", "."]},
    "modern": {"first": ["pip", "install", "--no-cache-dir", TORCH, "uv"],
               "then": ["uv", "pip", "install", "--no-cache", "--override", "overrides.txt", "-e", "."]},
    "lean": {"first": ["pip", "install", "--no-cache-dir", TORCH, "uv"],
             "then": ["uv", "pip", "install", "--no-cache", "--override", "overrides-lean.txt", "-e", "."]},
}
VERSIONS = ("torch", "numpy", "gymnasium", "stable_baselines3", "mujoco", "imitation", "tensorboard", "datasets",
            "optuna", "sacred", "seals", "scikit-learn", "huggingface-sb3", "pandas", "pyarrow")
SMOKE = """
import importlib, pkgutil, tempfile, s3rr_gym
mods = [m.name for m in pkgutil.walk_packages(s3rr_gym.__path__, "s3rr_gym.")]
for m in mods:
    importlib.import_module(m)
print("imported", len(mods) + 1, "modules")
import gymnasium as gym
import numpy as np
from imitation.data.types import TrajectoryWithRew
from s3rr_gym import AIRLConfig, LearnedReward, PPOConfig, RegressionConfig, RolloutConfig, S3RRRewardLearner
from s3rr_gym.agents import train_on_reward
env = gym.make("Pendulum-v1", max_episode_steps=50)
rng = np.random.default_rng(0)
demos = []
for k in range(2):
    obs, _ = env.reset(seed=k)
    o, a, r = [obs], [], []
    for _ in range(50):
        act = env.action_space.sample()
        obs, rew, term, trunc, _ = env.step(act)
        o.append(obs); a.append(act); r.append(rew)
    demos.append(TrajectoryWithRew(obs=np.array(o), acts=np.array(a), infos=None, terminal=False,
                                   rews=np.array(r, dtype=np.float32)))
learner = S3RRRewardLearner(
    seed=0, progress=False,
    airl=AIRLConfig(total_timesteps=256, n_envs=2, demo_batch_size=64, n_disc_updates_per_round=2,
                    ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=1, net_arch=(16, 16)),
                    reward_hid_sizes=(16,), potential_hid_sizes=(16,)),
    rollout=RolloutConfig(rollouts_per_level=2),
    regression=RegressionConfig(hidden_sizes=(16, 16), ensemble_size=2, iterations=30, n_snippets=200,
                                snippet_min_length=10, snippet_max_length=40))
result = learner.fit(demos, "Pendulum-v1", degrader="noise", env_kwargs={"max_episode_steps": 50})
with tempfile.TemporaryDirectory() as tmp:
    result.save(tmp + "/run")
    reward = LearnedReward.load(tmp + "/run")
train_on_reward(reward, "Pendulum-v1", 64, hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1})
print("tiny fit, save, load and PPO on the learned reward: ok")
"""


def _size(path: Path) -> int:
    total = 0
    for dirpath, _, files in os.walk(path):
        for f in files:
            p = Path(dirpath) / f
            if not p.is_symlink():
                total += p.stat().st_size
    return total


def _run(cmd: List[str], env: Dict[str, str]) -> float:
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return time.perf_counter() - start


def measure(name: str, work: Path) -> Dict[str, Any]:
    venv = work / name
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    env = {**os.environ, "VIRTUAL_ENV": str(venv), "PATH": f"{venv / 'bin'}{os.pathsep}{os.environ['PATH']}",
           "PIP_DISABLE_PIP_VERSION_CHECK": "1", "MPLBACKEND": "Agg"}
    spec = INSTALLS[name]
    torch_s = _run(spec["first"], env)
    rest_s = _run(spec["then"], env)
    py = str(venv / "bin" / "python")
    listing = json.loads(subprocess.run(
        [py, "-c", "import json, importlib.metadata as md; print(json.dumps(sorted({d.metadata['Name'].lower() "
                   "for d in md.distributions()})))"], capture_output=True, text=True, check=True).stdout)
    versions = json.loads(subprocess.run(
        [py, "-c", "import json, importlib.metadata as md\nout = {}\nfor n in %r:\n    try: out[n] = md.version(n)\n"
                   "    except md.PackageNotFoundError: out[n] = None\nprint(json.dumps(out))" % (VERSIONS,)],
        capture_output=True, text=True, check=True).stdout)
    start = time.perf_counter()
    smoke = subprocess.run([py, "-c", SMOKE], cwd=work, env=env, capture_output=True, text=True)
    smoke_s = time.perf_counter() - start
    out = {
        "install": " && ".join(" ".join(c) for c in (spec["first"], spec["then"])),
        "packages": len(listing), "package_names": listing,
        "venv_bytes": _size(venv), "venv_gb": round(_size(venv) / 1e9, 3),
        "install_seconds": {"torch_step": round(torch_s, 1), "package_step": round(rest_s, 1),
                            "total": round(torch_s + rest_s, 1)},
        "versions": versions,
        "runs_package": smoke.returncode == 0, "smoke_seconds": round(smoke_s, 1),
        "smoke_tail": (smoke.stdout + smoke.stderr).replace(str(ROOT) + os.sep, "").replace(str(work), "<tmp>")[-1500:],
    }
    print(f"{name}: {out['packages']} packages, {out['venv_gb']} GB, install {out['install_seconds']['total']} s "
          f"(torch step {out['install_seconds']['torch_step']} s), runs the package: {out['runs_package']}", flush=True)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--installs", nargs="+", default=list(INSTALLS), choices=list(INSTALLS))
    p.add_argument("--out", default=str(RESULTS / "install_footprint.json"))
    args = p.parse_args(argv)
    results: Dict[str, Any] = {}
    out = Path(args.out)
    if out.exists():
        results = json.loads(out.read_text()).get("installs", {})
    with tempfile.TemporaryDirectory(prefix="s3rr-footprint-") as tmp:
        for name in args.installs:
            results[name] = measure(name, Path(tmp))
    base = results.get("modern", {}).get("package_names")
    for name in ("lean",):
        if base and name in results:
            results[name]["dropped_vs_modern"] = sorted(set(base) - set(results[name]["package_names"]))
    write_atomic(out, json.dumps({
        "what": "fresh venv per install, package caches off; torch from this machine's disk "
                "(the CPU build); counts include pip/setuptools and s3rr-gym itself",
        "machine": machine_info(), "installs": results,
    }, indent=2) + "\n")
    print(f"wrote {out}")
    return 0 if all(r["runs_package"] for r in results.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
