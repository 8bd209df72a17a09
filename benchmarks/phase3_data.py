"""The cached phase-3 dataset of ``benchmarks/regression.py`` (built once, not committed).

Builds, under ``runs/phase3-data/`` (gitignored):

* ``demos.npz``: 10 suboptimal HalfCheetah-v4 demos (``benchmarks.common.ppo_demos``,
  PPO 30k steps, seed 0);
* ``fit/``: a real noise-degrader fit at a modest AIRL budget
  (``S3RRRewardLearner(seed=0, airl_timesteps=300_000, regression_iterations=1)``),
  saved with ``S3RRResult.save`` -- its ``dataset.npz`` and ``curve.json`` are the
  phase-3 inputs;
* ``heldout.npz`` / ``backward.npz``: the held-out set of ``benchmarks/paper_protocol``'s
  quick profile (checkpoints of a second PPO run on the true reward, a uniform-random
  policy, and PPO runners trained to run backwards), built with its functions;
* ``g_heldout.json``: AIRL's reference reward g scored on the held-out set (the
  baseline the regression should beat; g itself is not saved by ``S3RRResult.save``).

    nice -n 5 python benchmarks/phase3_data.py            # ~10 min of one core
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import ppo_demos, write_atomic  # noqa: E402
from benchmarks.paper_protocol import data as protocol_data  # noqa: E402
from benchmarks.paper_protocol.profiles import QUICK  # noqa: E402

DATA = ROOT / "runs" / "phase3-data"
ENV = "HalfCheetah-v4"


def build_heldout(folder: Path) -> None:
    """The quick profile's held-out runs (``stage_heldout``) plus its backward runners
    (the second half of ``stage_demos``, without its teacher run)."""
    profile = QUICK
    task = {"profile": profile.to_dict(), "env_id": ENV, "heldout_path": str(folder / "heldout.npz")}
    if not (folder / "heldout.npz").is_file():
        protocol_data.stage_heldout(task)
    if (folder / "backward.npz").is_file():
        return
    protocol_data.backward_runners(ENV, profile, folder / "backward.npz")


def load_heldout(folder: Path = DATA):
    """(trajectories, labels) of the held-out set."""
    return protocol_data.load_heldout({"heldout_path": str(folder / "heldout.npz"),
                                       "backward_path": str(folder / "backward.npz")})


def build(folder: Path = DATA, airl_timesteps: int = 300_000) -> None:
    from s3rr_gym import S3RRRewardLearner

    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    demos, meta = ppo_demos(ENV, timesteps=30_000, n_episodes=10, seed=0, cache=folder / "demos.npz")
    print(f"demos: mean {meta['mean_return']:.1f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    build_heldout(folder)
    trajs, labels = load_heldout(folder)
    print(f"held-out: {len(trajs)} trajectories ({time.perf_counter() - t0:.0f} s)", flush=True)
    if not (folder / "fit" / "dataset.npz").is_file():
        result = S3RRRewardLearner(seed=0, airl_timesteps=airl_timesteps, regression_iterations=1,
                                   progress=False).fit(demos, ENV)
        result.save(folder / "fit", report=False)
        g = [float(result.reference_reward.trajectory_return(t)) for t in trajs]
        write_atomic(folder / "g_heldout.json", json.dumps({
            "labels": labels, "g_return": g, "true_return": [float(np.sum(t.rews)) for t in trajs],
            "airl_timesteps": airl_timesteps, "demo_mean": meta["mean_return"],
            "fit_timings": result.diagnostics["timings"],
        }, indent=2))
    print(f"done ({time.perf_counter() - t0:.0f} s) -> {folder}", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=DATA)
    ap.add_argument("--airl-timesteps", type=int, default=300_000)
    a = ap.parse_args()
    build(a.out, a.airl_timesteps)
