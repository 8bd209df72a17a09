"""Issue 4: the S3RR paper's Table 1 / Table 2 protocol, measured honestly.

For each env (one process pool, ``--jobs`` workers, one torch thread each):

1. **Suboptimal demos.** PPO (rl-zoo's HalfCheetah settings + VecNormalize) on the
   true reward, checkpointed; the checkpoint whose mean return is nearest the paper's
   demo mean (HalfCheetah 803, Ant 1298) rolls out ``n_demos`` stochastic demos of a
   full episode. Cached as ``.npz``.
2. **Held-out set** that no phase sees: rollouts of checkpoints of a *second* PPO run
   on the true reward (another seed; from its untrained start to better than the
   demos), a uniform-random policy, and policies trained to run backwards (worse than
   random), all scored with the true reward. Cached.
3. **Table 1.** For each degrader × seed: ``S3RRRewardLearner.fit``, then Pearson /
   Spearman of learned vs true return on the held-out set (the headline) and on the
   SSRR-style pool (demos + degradation data, labelled as such), and the same for
   AIRL's reference reward g (the baseline the regression should beat).
4. **Table 2.** PPO (or SAC) on the learned reward of the best cells; its true return
   against the demos' mean and best.

Results go to ``--out`` (default ``benchmarks/results/<profile>/``): ``results.json``
(rewritten after every finished task), ``results.md`` (our numbers beside the paper's),
``figures/`` (Figure-2 scatter and degradation curve of each cell, ``figure2_best.png``).
Fitted rewards and datasets go to ``--runs`` (``runs/protocol/<profile>``, not
committed); demos and held-out trajectories to ``--cache`` (``runs/protocol-cache``).

Profiles: ``toy`` (end-to-end check, a few minutes), ``quick`` (HalfCheetah-v4, one
seed, about 30 minutes on 2 cores), ``paper`` (HalfCheetah-v4 and Ant-v4, 5 seeds, the
paper's budgets; days of CPU, documented in benchmarks/README.md)::

    nice -n 10 python benchmarks/protocol.py --profile quick --jobs 2
    python benchmarks/protocol.py --profile toy --jobs 2 --out /tmp/s3rr-toy
    python benchmarks/protocol.py --profile quick --dry-run      # print the budgets only

Degraders are taken from ``s3rr_gym.degraders.available()`` by name; a cell whose
degrader (or option, such as ``noisy_airl``) is not installed is skipped and listed.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import hashlib
import inspect
import json
import math
import multiprocessing as mp
import os
import shlex
import shutil
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import RLZOO_HALFCHEETAH_POLICY, RLZOO_HALFCHEETAH_PPO  # noqa: E402
from benchmarks.common import machine_info as _common_machine_info  # noqa: E402
from benchmarks.common import write_atomic as _write_atomic  # noqa: E402
from s3rr_gym._util import jsonable  # noqa: E402

# --------------------------------------------------------------------------------------
# The paper's numbers (S3RR, Tables 1 and 2; v3 envs, mean ± std over 5 trials).

CELLS = ("demo_reduction", "model_capacity", "weight_sparsity", "noise_noisy_airl", "noise")
CELL_TITLES = {
    "demo_reduction": "S3RR demo_reduction",
    "model_capacity": "S3RR model_capacity",
    "weight_sparsity": "S3RR weight_sparsity",
    "noise_noisy_airl": "SSRR noise (Noisy-AIRL)",
    "noise": "SSRR noise (AIRL)",
}
PAPER_TABLE1 = {
    "HalfCheetah-v4": {
        "demo_reduction": (0.936, 0.048), "model_capacity": (0.977, 0.014), "weight_sparsity": (0.996, 0.001),
        "noise_noisy_airl": (0.941, 0.025), "noise": (0.917, 0.017),
    },
    "Ant-v4": {
        "demo_reduction": (0.941, 0.021), "model_capacity": (0.816, 0.109), "weight_sparsity": (0.741, 0.081),
        "noise_noisy_airl": (0.970, 0.006), "noise": (0.615, 0.024),
    },
}
PAPER_TABLE2 = {
    "HalfCheetah-v4": {
        "demos_mean": 803.38, "demos_best": 1246.22, "demo_reduction": 572.82, "model_capacity": 4968.29,
        "weight_sparsity": 8021.58, "noise_noisy_airl": 2853.0,
    },
    "Ant-v4": {
        "demos_mean": 1297.59, "demos_best": 1559.44, "demo_reduction": 955.94, "model_capacity": 943.91,
        "weight_sparsity": 951.52, "noise_noisy_airl": 3944.0,
    },
}


@dataclass(frozen=True)
class EnvSpec:
    """What the protocol needs to know about one env."""

    env_kwargs: Mapping[str, Any]
    """Passed to ``gym.make`` everywhere (Ant: no early termination, as [SSRR])."""
    demo_target: float
    """The paper's demo mean return; the demo checkpoint is the one nearest it."""
    backward_env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    """Env kwargs of the backward-running policy's training env."""
    backward_negate_info: Optional[str] = None
    """Or: train on r - 2 * info[key] (for envs without a forward-weight kwarg)."""
    model_capacity_width: int = 4
    """The paper's hidden width of the model_capacity degrader."""
    sac_kwargs: Mapping[str, Any] = field(default_factory=dict)
    """[SSRR] SAC settings for Table 2 in the paper profile."""


ENV_SPECS = {
    "HalfCheetah-v4": EnvSpec(
        env_kwargs={}, demo_target=803.38, backward_env_kwargs={"forward_reward_weight": -1.0},
        model_capacity_width=4,
    ),
    "Ant-v4": EnvSpec(
        env_kwargs={"terminate_when_unhealthy": False}, demo_target=1297.59,
        backward_negate_info="reward_forward", model_capacity_width=8,
        sac_kwargs={"gamma": 0.98, "tau": 0.01},
    ),
}

#: rl-zoo's PPO hyperparameters for HalfCheetah (with VecNormalize of obs and reward):
#: DESIGN.md measured a true return of about 1,000 after about 30k steps on this CPU.
RLZOO_PPO = RLZOO_HALFCHEETAH_PPO
RLZOO_PPO_POLICY = RLZOO_HALFCHEETAH_POLICY


# --------------------------------------------------------------------------------------
# Profiles: every budget of a run, printed and recorded with the results.


@dataclass(frozen=True)
class Profile:
    """All budgets of one protocol run (plain values, recorded in results.json)."""

    name: str
    envs: Tuple[str, ...]
    seeds: Tuple[int, ...]
    episode_steps: Optional[int]
    """Episode length cap (``None``: the env's own, 1000 for MuJoCo)."""
    # 1. demos
    n_demos: int
    teacher_seed: int
    teacher_max_steps: int
    teacher_checkpoint_every: int
    teacher_eval_episodes: int
    teacher_stop_factor: float
    """Stop the demo run once a checkpoint's mean return reaches factor × target."""
    # 2. held-out set
    heldout_seed: int
    heldout_steps: int
    heldout_checkpoints: int
    """Evenly spaced over the held-out run, including its untrained start (step 0)."""
    heldout_episodes: int
    random_episodes: int
    backward_steps: int
    backward_checkpoints: int
    backward_episodes: int
    # 3. fits
    airl: Mapping[str, Any]
    """Overrides of AIRLConfig (``ppo``: overrides of PPOConfig)."""
    rollouts_per_level: int
    regression: Mapping[str, Any]
    """Overrides of RegressionConfig."""
    noise_levels: Optional[Tuple[float, ...]]
    """ε levels of both noise cells (``None``: the package default)."""
    degrader_kwargs: Mapping[str, Mapping[str, Any]]
    """Extra constructor kwargs per cell."""
    cells: Tuple[str, ...]
    # 4. policy learning
    policy_algo: str
    policy_steps: Mapping[str, int]
    policy_cells: Any
    """An int k: the k cells of best held-out r (best seed each); or "all"."""
    policy_eval_episodes: int

    def to_dict(self) -> Dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))


TOY = Profile(
    name="toy", envs=("HalfCheetah-v4",), seeds=(0,), episode_steps=100,
    n_demos=10, teacher_seed=1000, teacher_max_steps=2048, teacher_checkpoint_every=1024,
    teacher_eval_episodes=2, teacher_stop_factor=1.3,
    heldout_seed=2000, heldout_steps=2048, heldout_checkpoints=3, heldout_episodes=2, random_episodes=2,
    backward_steps=1024, backward_checkpoints=1, backward_episodes=2,
    airl=dict(total_timesteps=1280, n_envs=2, demo_batch_size=128, n_disc_updates_per_round=2,
              reward_hid_sizes=(16,), potential_hid_sizes=(16,),
              ppo=dict(n_steps=128, batch_size=64, n_epochs=1, net_arch=(16, 16))),
    rollouts_per_level=2,
    regression=dict(hidden_sizes=(16, 16), ensemble_size=1, iterations=20, n_snippets=200,
                    snippet_min_length=10, snippet_max_length=60),
    noise_levels=(0.0, 0.33, 0.66, 1.0), degrader_kwargs={}, cells=CELLS,
    policy_algo="ppo", policy_steps={"HalfCheetah-v4": 1024, "Ant-v4": 1024}, policy_cells=2,
    policy_eval_episodes=2,
)

QUICK = Profile(
    name="quick", envs=("HalfCheetah-v4",), seeds=(0,), episode_steps=None,
    n_demos=10, teacher_seed=1000, teacher_max_steps=100_000, teacher_checkpoint_every=5_000,
    teacher_eval_episodes=3, teacher_stop_factor=1.3,
    heldout_seed=2000, heldout_steps=100_000, heldout_checkpoints=11, heldout_episodes=2, random_episodes=4,
    backward_steps=30_000, backward_checkpoints=2, backward_episodes=3,
    # 15 AIRL rounds of 8 envs x 1024 steps (about 110 s each at DESIGN's 1,100 steps/s)
    airl=dict(total_timesteps=122_880),
    rollouts_per_level=5,
    # SSRR's net and loss; 400 iterations of one member instead of 3000 x 3
    regression=dict(hidden_sizes=(256, 256), ensemble_size=1, iterations=400),
    noise_levels=None, degrader_kwargs={}, cells=CELLS,
    policy_algo="ppo", policy_steps={"HalfCheetah-v4": 60_000, "Ant-v4": 60_000}, policy_cells=2,
    policy_eval_episodes=5,
)

PAPER = Profile(
    name="paper", envs=("HalfCheetah-v4", "Ant-v4"), seeds=(0, 1, 2, 3, 4), episode_steps=None,
    n_demos=10, teacher_seed=1000, teacher_max_steps=1_000_000, teacher_checkpoint_every=10_000,
    teacher_eval_episodes=5, teacher_stop_factor=1.3,
    heldout_seed=2000, heldout_steps=1_000_000, heldout_checkpoints=21, heldout_episodes=3, random_episodes=5,
    backward_steps=300_000, backward_checkpoints=3, backward_episodes=3,
    airl=dict(total_timesteps=1_000_000),
    rollouts_per_level=5,
    regression=dict(),  # SSRR defaults: 2x256, ensemble of 3, 3000 iterations, 5000 snippets
    noise_levels=tuple(round(0.05 * i, 2) for i in range(21)),  # the S3RR paper: 21 levels in [0, 1]
    degrader_kwargs={}, cells=CELLS,
    policy_algo="sac", policy_steps={"HalfCheetah-v4": 1_000_000, "Ant-v4": 2_000_000}, policy_cells="all",
    policy_eval_episodes=10,
)

PROFILES = {p.name: p for p in (TOY, QUICK, PAPER)}


# --------------------------------------------------------------------------------------
# Small helpers.


def _key(obj: Any) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def env_kwargs_for(env_id: str, profile: Profile, extra: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    # The episode cap (profile.episode_steps) is not an env kwarg: imitation's
    # make_vec_env passes max_episode_steps itself, so gym.make would get it twice.
    kwargs = dict(ENV_SPECS[env_id].env_kwargs)
    kwargs.update(extra or {})
    return kwargs


def machine_info() -> Dict[str, Any]:
    import importlib.metadata as md

    info = _common_machine_info()
    try:
        info["packages"]["matplotlib"] = md.version("matplotlib")
    except md.PackageNotFoundError:
        info["packages"]["matplotlib"] = None
    return info


# --------------------------------------------------------------------------------------
# Trajectory caches.


def save_trajectories(path: Path, trajs: Sequence[Any], labels: Sequence[str], meta: Mapping[str, Any]) -> None:
    arrays: Dict[str, np.ndarray] = {"labels": np.array(list(labels)), "terminal": np.array([t.terminal for t in trajs])}
    for i, t in enumerate(trajs):
        arrays[f"obs_{i}"], arrays[f"acts_{i}"], arrays[f"rews_{i}"] = t.obs, t.acts, t.rews
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    _write_atomic(path.with_suffix(".json"), json.dumps(jsonable(meta), indent=2))


def load_trajectories(path: Path) -> Tuple[List[Any], List[str]]:
    from imitation.data.types import TrajectoryWithRew

    with np.load(path, allow_pickle=False) as z:
        labels = [str(s) for s in z["labels"]]
        trajs = [
            TrajectoryWithRew(obs=z[f"obs_{i}"], acts=z[f"acts_{i}"], infos=None, terminal=bool(z["terminal"][i]),
                              rews=z[f"rews_{i}"])
            for i in range(len(labels))
        ]
    return trajs, labels


def load_meta(path: Path) -> Dict[str, Any]:
    return json.loads(path.with_suffix(".json").read_text())


# --------------------------------------------------------------------------------------
# Stage 1: PPO on the true reward with checkpoints; demos; held-out set.


class NegateInfoTerm(gym.Wrapper):
    """Train-time reward r − 2·info[key]: turns a forward-progress term backwards."""

    def __init__(self, env: gym.Env, key: str):
        super().__init__(env)
        self.key = key

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, float(r) - 2.0 * float(info[self.key]), term, trunc, info


@dataclass
class Snapshot:
    step: int
    params: Dict[str, Any]
    obs_mean: np.ndarray
    obs_var: np.ndarray
    eval_returns: List[float] = field(default_factory=list)

    @property
    def eval_mean(self) -> float:
        return float(np.mean(self.eval_returns)) if self.eval_returns else float("nan")


def _normalised_action_fn(model: Any, mean: Optional[np.ndarray], var: Optional[np.ndarray], *, deterministic: bool):
    def act(obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if mean is not None:
            x = np.clip((x - mean) / np.sqrt(var + 1e-8), -10.0, 10.0).astype(np.float32)
        actions, _ = model.policy.predict(x, deterministic=deterministic)
        return actions

    return act


def rollout_snapshot(model: Any, snap: Snapshot, env_fn, n: int, *, seed: int, max_steps: Optional[int],
                     deterministic: bool = False):
    import torch as th

    from s3rr_gym.phase1.rollouts import collect_episodes

    model.policy.load_state_dict(snap.params)
    th.manual_seed(seed)
    act = _normalised_action_fn(model, snap.obs_mean, snap.obs_var, deterministic=deterministic)
    return collect_episodes(act, env_fn, n, seed=seed, max_episode_steps=max_steps)


def train_ppo_with_checkpoints(
    env_id: str, profile: Profile, *, seed: int, steps: int, checkpoint_steps: Sequence[int], eval_episodes: int,
    train_env_kwargs: Optional[Mapping[str, Any]] = None, wrapper: Optional[Tuple[type, Dict[str, Any]]] = None,
    stop_at: Optional[float] = None, label: str = "ppo",
):
    """PPO (rl-zoo HalfCheetah settings) on the true reward (or a variant), keeping
    policy snapshots at ``checkpoint_steps``; each is evaluated on the *true* env."""
    import torch as th
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from s3rr_gym.phase1.airl import make_env_fn

    true_fn = make_env_fn(env_id, env_kwargs_for(env_id, profile))
    venv = make_vec_env(
        env_id, n_envs=1, seed=seed, env_kwargs=env_kwargs_for(env_id, profile, train_env_kwargs),
        wrapper_class=wrapper[0] if wrapper else None, wrapper_kwargs=wrapper[1] if wrapper else None,
    )
    venv = VecNormalize(venv, gamma=RLZOO_PPO["gamma"])
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
                policy_kwargs=dict(RLZOO_PPO_POLICY, activation_fn=th.nn.ReLU), **RLZOO_PPO)
    pending = sorted(set(int(s) for s in checkpoint_steps))
    snaps: List[Snapshot] = []
    t0 = time.perf_counter()

    def snapshot(step: int) -> Snapshot:
        snap = Snapshot(step, {k: v.detach().clone() for k, v in model.policy.state_dict().items()},
                        venv.obs_rms.mean.copy(), venv.obs_rms.var.copy())
        if eval_episodes > 0:
            trajs = rollout_snapshot(model, snap, true_fn, eval_episodes, seed=7_000_000 + step,
                                     max_steps=profile.episode_steps)
            snap.eval_returns = [float(np.sum(t.rews)) for t in trajs]
        snaps.append(snap)
        ret = f"true return {snap.eval_mean:.1f}" if snap.eval_returns else "snapshot"
        print(f"  [{label}] step {step}: {ret} ({time.perf_counter() - t0:.0f} s)", flush=True)
        return snap

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            while pending and self.num_timesteps >= pending[0]:
                snap = snapshot(pending.pop(0))
                if stop_at is not None and snap.eval_mean >= stop_at:
                    return False
            return True

    if pending and pending[0] == 0:
        pending.pop(0)
        snapshot(0)
    if steps > 0:
        model.learn(steps, callback=Checkpoints())
    while pending and pending[0] <= model.num_timesteps:  # the last step of a run
        snapshot(pending.pop(0))
    venv.close()
    return model, snaps, true_fn, time.perf_counter() - t0


def stage_demos(task: Mapping[str, Any]) -> Dict[str, Any]:
    """Demo checkpoint + demos, and the backward-running policies (part of held-out)."""
    profile = Profile(**task["profile"])
    env_id, spec = task["env_id"], ENV_SPECS[task["env_id"]]
    started = time.perf_counter()
    every = profile.teacher_checkpoint_every
    model, snaps, true_fn, wall = train_ppo_with_checkpoints(
        env_id, profile, seed=profile.teacher_seed, steps=profile.teacher_max_steps,
        checkpoint_steps=range(every, profile.teacher_max_steps + 1, every), eval_episodes=profile.teacher_eval_episodes,
        stop_at=profile.teacher_stop_factor * spec.demo_target, label=f"{env_id} demo run",
    )
    best = min(snaps, key=lambda s: abs(s.eval_mean - spec.demo_target))
    demos = rollout_snapshot(model, best, true_fn, profile.n_demos, seed=1_000_000, max_steps=profile.episode_steps)
    returns = [float(np.sum(t.rews)) for t in demos]
    meta = {
        "env_id": env_id, "target_mean": spec.demo_target, "checkpoint_step": best.step,
        "checkpoint_eval_mean": best.eval_mean, "demo_returns": returns, "mean": float(np.mean(returns)),
        "best": float(np.max(returns)), "n": len(demos), "length": [len(t) for t in demos],
        "curve": [{"step": s.step, "true_return": s.eval_mean} for s in snaps], "train_wall_s": wall,
    }
    save_trajectories(Path(task["demos_path"]), demos, ["demo"] * len(demos), meta)

    # worse than random: trained to run backwards, scored with the true reward
    b = profile.backward_steps
    ckpts = [int(round(b * (i + 1) / profile.backward_checkpoints)) for i in range(profile.backward_checkpoints)]
    wrapper = (NegateInfoTerm, {"key": spec.backward_negate_info}) if spec.backward_negate_info else None
    bmodel, bsnaps, _, bwall = train_ppo_with_checkpoints(
        env_id, profile, seed=profile.heldout_seed + 1, steps=b, checkpoint_steps=ckpts, eval_episodes=0,
        train_env_kwargs=spec.backward_env_kwargs, wrapper=wrapper, label=f"{env_id} backward run",
    )
    trajs, labels = [], []
    for snap in bsnaps:
        got = rollout_snapshot(bmodel, snap, true_fn, profile.backward_episodes, seed=3_000_000 + snap.step,
                               max_steps=profile.episode_steps)
        trajs += got
        labels += [f"backward@{snap.step}"] * len(got)
    save_trajectories(Path(task["backward_path"]), trajs, labels, {
        "env_id": env_id, "steps": b, "checkpoints": ckpts, "train_wall_s": bwall,
        "true_returns": [float(np.sum(t.rews)) for t in trajs], "labels": labels,
    })
    print(f"  [{env_id}] demos: checkpoint {best.step}, mean {meta['mean']:.1f}, best {meta['best']:.1f}; "
          f"backward returns {np.round([float(np.sum(t.rews)) for t in trajs], 1).tolist()}", flush=True)
    return {"kind": "demos", "env_id": env_id, "status": "ok", "demos": meta, "wall_s": time.perf_counter() - started}


def stage_heldout(task: Mapping[str, Any]) -> Dict[str, Any]:
    """Checkpoints of a second true-reward PPO run, and a uniform-random policy."""
    from s3rr_gym.phase1.rollouts import collect_episodes

    profile = Profile(**task["profile"])
    env_id = task["env_id"]
    started = time.perf_counter()
    k = profile.heldout_checkpoints
    ckpts = [int(round(profile.heldout_steps * i / max(k - 1, 1))) for i in range(k)]
    model, snaps, true_fn, wall = train_ppo_with_checkpoints(
        env_id, profile, seed=profile.heldout_seed, steps=profile.heldout_steps, checkpoint_steps=ckpts,
        eval_episodes=0, label=f"{env_id} held-out run",
    )
    trajs, labels, curve = [], [], []
    for snap in snaps:
        got = rollout_snapshot(model, snap, true_fn, profile.heldout_episodes, seed=4_000_000 + snap.step,
                               max_steps=profile.episode_steps)
        trajs += got
        labels += [f"ppo@{snap.step}"] * len(got)
        curve.append({"step": snap.step, "true_return": float(np.mean([np.sum(t.rews) for t in got]))})
    probe = true_fn()
    space = probe.action_space
    probe.close()
    rng = np.random.default_rng(profile.heldout_seed)
    rand = collect_episodes(
        lambda obs: rng.uniform(space.low, space.high, size=(len(obs),) + space.shape).astype(np.float32),
        true_fn, profile.random_episodes, seed=5_000_000, max_episode_steps=profile.episode_steps,
    )
    trajs += rand
    labels += ["random"] * len(rand)
    save_trajectories(Path(task["heldout_path"]), trajs, labels, {
        "env_id": env_id, "steps": profile.heldout_steps, "checkpoints": ckpts, "curve": curve,
        "train_wall_s": wall, "true_returns": [float(np.sum(t.rews)) for t in trajs], "labels": labels,
    })
    print(f"  [{env_id}] held-out run: {[(c['step'], round(c['true_return'])) for c in curve]}", flush=True)
    return {"kind": "heldout", "env_id": env_id, "status": "ok", "curve": curve, "wall_s": time.perf_counter() - started}


def load_heldout(task: Mapping[str, Any]) -> Tuple[List[Any], List[str]]:
    a, la = load_trajectories(Path(task["heldout_path"]))
    b, lb = load_trajectories(Path(task["backward_path"]))
    return a + b, la + lb


# --------------------------------------------------------------------------------------
# Stage 2: one Table-1 cell (degrader x seed).


def degrader_for(cell: str, env_id: str, profile: Profile, available: Sequence[str]) -> Tuple[Optional[str], Dict[str, Any], str]:
    """(registry name, kwargs, reason-if-unavailable) of a cell."""
    from s3rr_gym.degraders import get

    name = "noise" if cell.startswith("noise") else cell
    if name not in available:
        return None, {}, f"degrader {name!r} is not registered (available: {', '.join(available)})"
    kwargs: Dict[str, Any] = {}
    if name == "noise" and profile.noise_levels is not None:
        kwargs["levels"] = tuple(profile.noise_levels)
    if cell == "noise_noisy_airl":
        params = inspect.signature(type(get("noise"))).parameters
        if "noisy_airl" not in params:
            return None, {}, "NoiseDegrader has no noisy_airl option yet"
        kwargs["noisy_airl"] = True
    if cell == "model_capacity":
        params = inspect.signature(type(get(name))).parameters
        if "width" in params:
            kwargs["width"] = ENV_SPECS[env_id].model_capacity_width
    kwargs.update(profile.degrader_kwargs.get(cell, {}))
    return name, kwargs, ""


def learner_for(profile: Profile, seed: int):
    from s3rr_gym import AIRLConfig, PPOConfig, RegressionConfig, RolloutConfig, S3RRRewardLearner

    airl = dict(profile.airl)
    ppo = PPOConfig(**airl.pop("ppo", {}))
    return S3RRRewardLearner(
        seed=seed, progress=False,
        airl=AIRLConfig(ppo=ppo, **airl),
        rollout=RolloutConfig(rollouts_per_level=profile.rollouts_per_level, max_episode_steps=profile.episode_steps),
        regression=RegressionConfig(**profile.regression),
    )


def _spearman(x: Sequence[float], y: Sequence[float]) -> Optional[float]:
    from scipy import stats

    if len(x) < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(stats.spearmanr(x, y)[0])


def stage_cell(task: Mapping[str, Any]) -> Dict[str, Any]:
    from s3rr_gym.degraders.registry import get
    from s3rr_gym.evaluation import reward_correlation
    from s3rr_gym.evaluation.plots import plot_degradation_curve, plot_return_scatter

    profile = Profile(**task["profile"])
    env_id, cell, seed = task["env_id"], task["cell"], int(task["seed"])
    started = time.perf_counter()
    demos, _ = load_trajectories(Path(task["demos_path"]))
    held, held_labels = load_heldout(task)
    degrader = get(task["degrader"], **task["degrader_kwargs"])
    result = learner_for(profile, seed).fit(demos, env_id, degrader=degrader, env_kwargs=env_kwargs_for(env_id, profile))
    run_dir = Path(task["run_dir"])
    result.save(run_dir)

    pool = list(demos) + [d.trajectory for d in result.dataset]
    corr = {
        "held_out": reward_correlation(result.reward_net, held),
        "pool_ssrr": reward_correlation(result.reward_net, pool),
    }
    g = getattr(result, "reference_reward", None)
    if g is not None:
        corr["g_held_out"] = reward_correlation(g, held)
        corr["g_pool_ssrr"] = reward_correlation(g, pool)
    fig_dir = Path(task["figures_dir"])
    stem = f"{env_id}_{cell}_s{seed}"
    title = f"{env_id} {CELL_TITLES[cell]}, seed {seed}"
    scatter = plot_return_scatter(result.reward_net, fig_dir / f"scatter_{stem}.png", demos=demos,
                                  dataset=result.dataset, held_out=held, title=title)
    curve_png = plot_degradation_curve(result.dataset, result.curve, fig_dir / f"curve_{stem}.png", title=title)
    levels = [
        {k: lv.get(k) for k in ("eta", "params", "true_return_mean", "reference_return_mean", "stats")}
        for lv in result.diagnostics.get("levels", [])
    ]
    etas = [lv["eta"] for lv in levels]
    diag = result.diagnostics
    return {
        "kind": "cell", "status": "ok", "env_id": env_id, "cell": cell, "seed": seed,
        "degrader": diag.get("degrader"), "degrader_config": diag.get("degrader_config"),
        "reference_reward": diag.get("reference_reward"),
        "correlation": {k: c.to_dict() for k, c in corr.items()},
        "held_out_returns": {
            "labels": held_labels, "true": corr["held_out"].true, "learned": corr["held_out"].learned,
            "g": corr["g_held_out"].learned if "g_held_out" in corr else None,
        },
        "levels": levels,
        "monotonic": {
            "spearman_eta_true_return": _spearman(etas, [lv["true_return_mean"] for lv in levels]),
            "spearman_eta_reference_return": _spearman(etas, [lv["reference_return_mean"] for lv in levels]),
        },
        "curve": diag.get("curve"), "timings": diag.get("timings"), "regression": diag.get("regression"),
        "shared_airl": diag.get("shared_airl"),
        "run_dir": str(run_dir),
        "figures": {"scatter": str(scatter), "curve": str(curve_png)},
        "wall_s": time.perf_counter() - started,
    }


# --------------------------------------------------------------------------------------
# Stage 3: policy learning on a learned reward (Table 2).


def stage_policy(task: Mapping[str, Any]) -> Dict[str, Any]:
    import torch as th
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from s3rr_gym import LearnedReward, LearnedRewardVecWrapper
    from s3rr_gym.phase1.airl import make_env_fn
    from s3rr_gym.phase1.rollouts import collect_episodes

    profile = Profile(**task["profile"])
    env_id, seed = task["env_id"], int(task["seed"])
    started = time.perf_counter()
    reward = LearnedReward.load(task["run_dir"])
    kwargs = env_kwargs_for(env_id, profile)
    # Monitor sits inside the wrapper, so its episode returns are the true ones.
    venv = LearnedRewardVecWrapper(make_vec_env(env_id, n_envs=1, seed=10_000 + seed, env_kwargs=kwargs), reward)
    steps = int(profile.policy_steps[env_id])
    if profile.policy_algo == "ppo":
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=RLZOO_PPO["gamma"])
        model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
                    policy_kwargs=dict(RLZOO_PPO_POLICY, activation_fn=th.nn.ReLU), **RLZOO_PPO)
        settings = {"algo": "ppo", **RLZOO_PPO, "policy": str(RLZOO_PPO_POLICY), "vecnormalize": "obs+reward"}
    elif profile.policy_algo == "sac":
        sac = dict(ENV_SPECS[env_id].sac_kwargs)
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=sac.get("gamma", 0.99))
        model = SAC("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
                    policy_kwargs=dict(net_arch=[256, 256]), learning_starts=min(10_000, steps // 10), **sac)
        settings = {"algo": "sac", **sac, "net_arch": [256, 256], "vecnormalize": "reward"}
    else:
        raise ValueError(f"policy_algo must be 'ppo' or 'sac', got {profile.policy_algo!r}")
    model.learn(steps)
    train_true = [float(ep["r"]) for ep in model.ep_info_buffer]
    mean = venv.obs_rms.mean.copy() if venv.norm_obs else None
    var = venv.obs_rms.var.copy() if venv.norm_obs else None
    th.manual_seed(seed)
    evals = collect_episodes(_normalised_action_fn(model, mean, var, deterministic=True),
                             make_env_fn(env_id, kwargs), profile.policy_eval_episodes, seed=6_000_000,
                             max_episode_steps=profile.episode_steps)
    returns = [float(np.sum(t.rews)) for t in evals]
    venv.close()
    demos = task["demos"]
    m = float(np.mean(returns))
    return {
        "kind": "policy", "status": "ok", "env_id": env_id, "cell": task["cell"], "seed": seed, "steps": steps,
        "settings": settings, "eval_true_returns": returns, "eval_true_return_mean": m,
        "eval_true_return_std": float(np.std(returns)),
        "train_true_return_last_episodes": float(np.mean(train_true[-10:])) if train_true else None,
        "pct_of_demo_best": 100.0 * m / demos["best"], "pct_of_demo_mean": 100.0 * m / demos["mean"],
        "wall_s": time.perf_counter() - started,
    }


# --------------------------------------------------------------------------------------
# Running the stages: a process pool driven by dependencies.


def _worker_init() -> None:
    import warnings

    import torch as th

    os.environ.setdefault("MPLBACKEND", "Agg")
    th.set_num_threads(1)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=UserWarning)


def _run(fn_name: str, task: Mapping[str, Any]) -> Dict[str, Any]:
    try:
        return globals()[fn_name](task)
    except Exception as exc:  # a failed cell is recorded; the protocol goes on
        return {"kind": task.get("kind"), "status": "failed", "env_id": task.get("env_id"), "cell": task.get("cell"),
                "seed": task.get("seed"), "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


def _stats(values: Sequence[Optional[float]]) -> Tuple[Optional[float], Optional[float], int]:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return None, None, 0
    return float(np.mean(v)), (float(np.std(v, ddof=1)) if len(v) > 1 else None), len(v)


def best_cells(env_res: Mapping[str, Any], k: Any) -> List[Tuple[str, int, float]]:
    """(cell, best seed, its held-out r) for the ``k`` cells of best mean held-out r."""
    ranked = []
    for cell, seeds in env_res.get("cells", {}).items():
        ok = [(int(s), float(r["correlation"]["held_out"]["pearson"])) for s, r in seeds.items()
              if r.get("status") == "ok" and r["correlation"]["held_out"]["pearson"] is not None
              and math.isfinite(r["correlation"]["held_out"]["pearson"])]
        if ok:
            mean = float(np.mean([p for _, p in ok]))
            seed, p = max(ok, key=lambda sp: sp[1])
            ranked.append((mean, cell, seed, p))
    ranked.sort(reverse=True)
    chosen = ranked if k == "all" else ranked[: int(k)]
    return [(cell, seed, p) for _, cell, seed, p in chosen]


class Protocol:
    def __init__(self, profile: Profile, args: argparse.Namespace):
        self.profile, self.args = profile, args
        self.out = Path(args.out or ROOT / "benchmarks" / "results" / profile.name)
        self.runs = Path(args.runs or ROOT / "runs" / "protocol" / profile.name)
        self.cache = Path(args.cache or ROOT / "runs" / "protocol-cache")
        self.figures = self.out / "figures"
        self.budget_key = _key(profile.to_dict())
        self.started = time.time()
        self.results: Dict[str, Any] = {}

    # -- paths ------------------------------------------------------------------------
    def stage1_paths(self, env_id: str) -> Dict[str, str]:
        p = self.profile
        demo_key = _key([env_id, env_kwargs_for(env_id, p), p.n_demos, p.teacher_seed, p.teacher_max_steps,
                         p.teacher_checkpoint_every, p.teacher_eval_episodes, p.teacher_stop_factor,
                         p.backward_steps, p.backward_checkpoints, p.backward_episodes, p.heldout_seed])
        held_key = _key([env_id, env_kwargs_for(env_id, p), p.heldout_seed, p.heldout_steps, p.heldout_checkpoints,
                         p.heldout_episodes, p.random_episodes])
        d = self.cache / env_id
        return {"demos_path": str(d / f"demos-{demo_key}.npz"), "backward_path": str(d / f"backward-{demo_key}.npz"),
                "heldout_path": str(d / f"heldout-{held_key}.npz")}

    # -- results ----------------------------------------------------------------------
    def init_results(self, cells: Mapping[str, Mapping[str, Any]], skipped: List[Dict[str, str]]) -> None:
        path = self.out / "results.json"
        if self.args.resume and path.exists():
            old = json.loads(path.read_text())
            if old.get("budget_key") != self.budget_key:
                raise SystemExit(f"{path} was written with other budgets (budget_key {old.get('budget_key')} != "
                                 f"{self.budget_key}); use another --out or drop --resume")
            self.results = old
            self.results["resumed"] = self.results.get("resumed", 0) + 1
        else:
            self.results = {"envs": {}}
        self.results.update({
            "protocol": "S3RR Table 1 / Table 2 (issue 4)", "profile": self.profile.name,
            "command": " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]),
            "budgets": self.profile.to_dict(), "budget_key": self.budget_key, "jobs": self.args.jobs,
            "cells": cells, "skipped": skipped, "machine": machine_info(), "status": "running",
            "started": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started)),
        })
        for env_id in self.profile.envs:
            self.results["envs"].setdefault(env_id, {"cells": {}, "policy": {}})

    def save(self) -> None:
        self.results["wall_s"] = time.time() - self.started
        _write_atomic(self.out / "results.json", json.dumps(jsonable(self.results), indent=2))
        _write_atomic(self.out / "results.md", render_markdown(jsonable(self.results)))

    # -- the schedule -----------------------------------------------------------------
    def run(self) -> int:
        from s3rr_gym.degraders import available

        avail = available()
        p = self.profile
        cells, skipped = {}, []
        for cell in p.cells:
            for env_id in p.envs:
                name, kwargs, why = degrader_for(cell, env_id, p, avail)
                if name is None:
                    skipped.append({"cell": cell, "env_id": env_id, "reason": why})
                else:
                    cells.setdefault(cell, {})[env_id] = {"degrader": name, "kwargs": kwargs}
        self.init_results(cells, skipped)
        print_budgets(p, cells, skipped, self)
        if self.args.dry_run:
            return 0
        self.save()
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=self.args.jobs, mp_context=ctx, initializer=_worker_init) as pool:
            running: Dict[cf.Future, Tuple[str, str, float]] = {}

            def submit(fn: str, task: Dict[str, Any], label: str) -> None:
                task = dict(task, profile=p.to_dict())
                running[pool.submit(_run, fn, task)] = (fn, label, time.time())
                print(f"[{self._clock()}] start {label}", flush=True)

            stage1_done: Dict[str, set] = {e: set() for e in p.envs}
            for env_id in p.envs:
                paths = self.stage1_paths(env_id)
                for kind, fn, key in (("heldout", "stage_heldout", "heldout_path"), ("demos", "stage_demos", "demos_path")):
                    if Path(paths[key]).exists() and (kind == "heldout" or Path(paths["backward_path"]).exists()):
                        stage1_done[env_id].add(kind)
                        print(f"[{self._clock()}] cached {kind} for {env_id}: {paths[key]}", flush=True)
                    else:
                        submit(fn, {"kind": kind, "env_id": env_id, **paths}, f"{kind} {env_id}")
            cells_left: Dict[str, int] = {}
            policy_started: set = set()

            def maybe_start_cells(env_id: str) -> None:
                if stage1_done[env_id] != {"demos", "heldout"}:
                    return
                env_res = self.results["envs"][env_id]
                env_res["demos"] = load_meta(Path(self.stage1_paths(env_id)["demos_path"]))
                env_res["held_out"] = summarise_heldout(self.stage1_paths(env_id))
                order = sorted((c for c in cells if env_id in cells[c]), key=lambda c: -expected_cost(c))
                n = 0
                for seed in p.seeds:
                    for cell in order:
                        done = env_res["cells"].get(cell, {}).get(str(seed), {})
                        if done.get("status") == "ok" and Path(done.get("run_dir", "")).exists():
                            continue
                        spec = cells[cell][env_id]
                        task = {"kind": "cell", "env_id": env_id, "cell": cell, "seed": seed,
                                "degrader": spec["degrader"], "degrader_kwargs": spec["kwargs"],
                                "run_dir": str(self.runs / env_id / f"{cell}-s{seed}"),
                                "figures_dir": str(self.figures), **self.stage1_paths(env_id)}
                        submit("stage_cell", task, f"cell {env_id} {cell} seed {seed}")
                        n += 1
                cells_left[env_id] = n
                if n == 0:
                    maybe_start_policy(env_id)

            def maybe_start_policy(env_id: str) -> None:
                if cells_left.get(env_id, 1) > 0 or env_id in policy_started or self.args.no_policy:
                    return
                policy_started.add(env_id)
                env_res = self.results["envs"][env_id]
                for cell, seed, r in best_cells(env_res, p.policy_cells):
                    if env_res["policy"].get(cell, {}).get("status") == "ok":
                        continue
                    run = env_res["cells"][cell][str(seed)]
                    task = {"kind": "policy", "env_id": env_id, "cell": cell, "seed": seed, "run_dir": run["run_dir"],
                            "demos": {"mean": env_res["demos"]["mean"], "best": env_res["demos"]["best"]}}
                    submit("stage_policy", task, f"policy {env_id} {cell} (seed {seed}, held-out r={r:.3f})")

            for env_id in p.envs:
                maybe_start_cells(env_id)
            last_beat = time.time()
            while running:
                done, _ = cf.wait(list(running), timeout=60, return_when=cf.FIRST_COMPLETED)
                if not done or time.time() - last_beat > 120:
                    last_beat = time.time()
                    print(f"[{self._clock()}] running: " + "; ".join(
                        f"{label} ({time.time() - t:.0f} s)" for _, label, t in running.values()), flush=True)
                for fut in done:
                    fn, label, t = running.pop(fut)
                    res = fut.result()
                    res["label"] = label
                    self.record(res)
                    status = res["status"] if res["status"] == "ok" else f"FAILED: {res.get('error')}"
                    took = f"{res['wall_s']:.0f} s" if "wall_s" in res else f"{time.time() - t:.0f} s with queueing"
                    print(f"[{self._clock()}] done {label} in {took}: {status}{self._brief(res)}", flush=True)
                    env_id = res["env_id"]
                    if res["kind"] in ("demos", "heldout"):
                        if res["status"] == "ok":
                            stage1_done[env_id].add(res["kind"])
                            maybe_start_cells(env_id)
                    elif res["kind"] == "cell":
                        cells_left[env_id] -= 1
                        maybe_start_policy(env_id)
                    self.save()
        self.finish()
        return 0

    def record(self, res: Dict[str, Any]) -> None:
        env_res = self.results["envs"].setdefault(res["env_id"], {"cells": {}, "policy": {}})
        kind = res["kind"]
        if kind == "cell":
            if "figures" in res:  # relative to the results folder, which is committed
                res["figures"] = {k: os.path.relpath(v, self.out) for k, v in res["figures"].items()}
            env_res["cells"].setdefault(res["cell"], {})[str(res["seed"])] = res
        elif kind == "policy":
            env_res["policy"][res["cell"]] = res
        else:
            env_res.setdefault("stage1", {})[kind] = res

    def finish(self) -> None:
        for env_id, env_res in self.results["envs"].items():
            best = best_cells(env_res, 1)
            if best:
                cell, seed, _ = best[0]
                src = self.out / env_res["cells"][cell][str(seed)]["figures"]["scatter"]
                if src.exists():
                    dst = self.figures / f"figure2_best_{env_id}.png"
                    shutil.copyfile(src, dst)
                    env_res["figure2_best"] = {"cell": cell, "seed": seed, "path": os.path.relpath(dst, self.out)}
        self.results["status"] = "done"
        self.results["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
        self.save()
        print(f"[{self._clock()}] finished in {time.time() - self.started:.0f} s; results in {self.out}", flush=True)

    def _clock(self) -> str:
        s = int(time.time() - self.started)
        return f"{s // 60:3d}:{s % 60:02d}"

    @staticmethod
    def _brief(res: Mapping[str, Any]) -> str:
        if res.get("status") != "ok":
            return ""
        if res["kind"] == "cell":
            c = res["correlation"]
            g = c.get("g_held_out", {}).get("pearson")
            return (f" | held-out r={_f(c['held_out']['pearson'])}, pool r={_f(c['pool_ssrr']['pearson'])}, "
                    f"g held-out r={_f(g)}")
        if res["kind"] == "policy":
            return f" | true return {res['eval_true_return_mean']:.1f} ({res['pct_of_demo_best']:.0f}% of best demo)"
        return ""


def expected_cost(cell: str) -> float:
    """Rough relative cost (AIRL runs) for longest-first scheduling."""
    return {"weight_sparsity": 5.5, "model_capacity": 5.0, "demo_reduction": 4.2, "noise_noisy_airl": 1.6,
            "noise": 1.5}.get(cell, 3.0)


def summarise_heldout(paths: Mapping[str, str]) -> Dict[str, Any]:
    trajs, labels = load_heldout(paths)
    returns = [float(np.sum(t.rews)) for t in trajs]
    groups: Dict[str, List[float]] = {}
    for lab, r in zip(labels, returns):
        groups.setdefault(lab.split("@")[0], []).append(r)
    meta = load_meta(Path(paths["heldout_path"]))
    return {
        "n": len(trajs), "true_return_min": min(returns), "true_return_max": max(returns),
        "groups": {k: {"n": len(v), "min": min(v), "max": max(v), "mean": float(np.mean(v))} for k, v in groups.items()},
        "true_reward_ppo_curve": meta.get("curve"),
    }


def print_budgets(p: Profile, cells: Mapping[str, Any], skipped: Sequence[Mapping[str, str]], proto: Protocol) -> None:
    print(f"S3RR protocol, profile {p.name!r} (budget key {proto.budget_key}); results -> {proto.out}")
    print(json.dumps(p.to_dict(), indent=None, default=str))
    for cell, per_env in cells.items():
        for env_id, spec in per_env.items():
            print(f"  cell {cell:17s} {env_id}: degrader {spec['degrader']!r} kwargs {spec['kwargs']}")
    for s in skipped:
        print(f"  SKIPPED {s['cell']} on {s['env_id']}: {s['reason']}")
    print(f"  jobs={proto.args.jobs}, cpu_count={os.cpu_count()}", flush=True)


# --------------------------------------------------------------------------------------
# The Markdown report.


def _f(x: Optional[float], nd: int = 3) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _ms(values: Sequence[Optional[float]], nd: int = 3) -> str:
    mean, std, n = _stats(values)
    if mean is None:
        return "–"
    return f"{mean:.{nd}f}" + (f" ± {std:.{nd}f}" if std is not None else "") + (f" (n={n})" if n > 1 else "")


def render_markdown(res: Mapping[str, Any]) -> str:
    b = res["budgets"]
    lines = [
        f"# S3RR protocol: profile `{res['profile']}` ({res.get('status')})", "",
        "Command:", "", f"    {res['command']}", "",
        f"Machine: {res['machine']['cpu_count']} CPUs, {res['machine']['platform']}, python {res['machine']['python']}; "
        + ", ".join(f"{k} {v}" for k, v in res["machine"]["packages"].items() if v) + "; "
        + f"git {str(res['machine'].get('git_commit'))[:10]}{' (dirty)' if res['machine'].get('git_dirty') else ''}; "
        + f"jobs {res.get('jobs')}; started {res.get('started')}, wall {res.get('wall_s', 0) / 60:.1f} min.", "",
        "Budgets: "
        f"AIRL {b['airl']}, {b['rollouts_per_level']} rollouts a level, regression {b['regression'] or 'SSRR defaults'}, "
        f"noise levels {b['noise_levels'] or 'package default (0, 0.05, …, 0.95)'}, seeds {b['seeds']}, "
        f"episode cap {b['episode_steps'] or 'env default (1000)'}; demos: PPO ≤ {b['teacher_max_steps']} steps "
        f"(checkpoints every {b['teacher_checkpoint_every']}); held-out: PPO run of {b['heldout_steps']} steps, "
        f"{b['heldout_checkpoints']} checkpoints × {b['heldout_episodes']} episodes, {b['random_episodes']} random, "
        f"backward PPO {b['backward_steps']} steps × {b['backward_checkpoints']} checkpoints × "
        f"{b['backward_episodes']} episodes; policy: {b['policy_algo'].upper()} {b['policy_steps']} steps, "
        f"cells {b['policy_cells']}.", "",
    ]
    for s in res.get("skipped", []):
        lines.append(f"*Skipped: {s['cell']} on {s['env_id']}: {s['reason']}.*")
    if res.get("skipped"):
        lines.append("")
    for env_id, env_res in res["envs"].items():
        lines += _env_markdown(env_id, env_res, res)
    return "\n".join(lines) + "\n"


def _env_markdown(env_id: str, env_res: Mapping[str, Any], res: Mapping[str, Any]) -> List[str]:
    cols = [c for c in CELLS if c in res.get("cells", {})]
    paper1 = PAPER_TABLE1.get(env_id, {})
    paper_env = env_id.replace("-v4", "-v3")
    out = [f"## {env_id}", ""]
    demos = env_res.get("demos")
    if demos:
        out.append(f"Demos: {demos['n']} of {demos['length'][0]} steps from the PPO checkpoint at step "
                   f"{demos['checkpoint_step']} (target mean {demos['target_mean']:.0f}): mean "
                   f"{demos['mean']:.1f}, best {demos['best']:.1f}.")
    held = env_res.get("held_out")
    if held:
        groups = ", ".join(f"{k} {v['n']} ({v['min']:.0f} … {v['max']:.0f})" for k, v in held["groups"].items())
        out.append(f"Held-out set (no phase sees it): {held['n']} trajectories, true return "
                   f"{held['true_return_min']:.0f} … {held['true_return_max']:.0f}: {groups}.")
    out += ["", "### Table 1: Pearson r of learned vs true return", ""]
    head = "| | " + " | ".join(CELL_TITLES[c] for c in cols) + " |"
    out += [head, "|---|" + "---|" * len(cols)]

    def row(name: str, fn) -> str:
        return f"| {name} | " + " | ".join(fn(c) for c in cols) + " |"

    def per_seed(c: str, key: str, stat: str = "pearson") -> List[Optional[float]]:
        return [r["correlation"].get(key, {}).get(stat) for r in env_res.get("cells", {}).get(c, {}).values()
                if r.get("status") == "ok"]

    def status(c: str) -> str:
        runs = env_res.get("cells", {}).get(c, {})
        failed = [s for s, r in runs.items() if r.get("status") != "ok"]
        return f" (failed: seed {', '.join(failed)})" if failed else ""

    out.append(row(f"paper ({paper_env}, 5 trials; set not stated)",
                   lambda c: f"{paper1[c][0]:.3f} ± {paper1[c][1]:.3f}" if c in paper1 else "–"))
    out.append(row("**ours: held-out** (headline)", lambda c: "**" + _ms(per_seed(c, "held_out")) + "**" + status(c)))
    out.append(row("ours: held-out, Spearman", lambda c: _ms(per_seed(c, "held_out", "spearman"))))
    out.append(row("ours: SSRR pool (demos + degradation data)", lambda c: _ms(per_seed(c, "pool_ssrr"))))
    out.append(row("AIRL g (reference reward): held-out", lambda c: _ms(per_seed(c, "g_held_out"))))
    out.append(row("AIRL g: SSRR pool", lambda c: _ms(per_seed(c, "g_pool_ssrr"))))

    def mono(c: str) -> str:
        vals = [r.get("monotonic", {}).get("spearman_eta_true_return") for r in env_res.get("cells", {}).get(c, {}).values()
                if r.get("status") == "ok"]
        return _ms(vals, 2)

    out.append(row("Spearman(η, level mean true return) (−1 = monotone)", mono))
    out.append(row("fit wall time (min)", lambda c: _ms(
        [r["timings"]["total_s"] / 60 for r in env_res.get("cells", {}).get(c, {}).values() if r.get("status") == "ok"], 1)))
    out.append("")

    paper2 = PAPER_TABLE2.get(env_id, {})
    pol = env_res.get("policy", {})
    if pol or paper2:
        out += ["### Table 2: true return of a policy trained on the learned reward", ""]
        out += ["| | demos mean | demos best | " + " | ".join(CELL_TITLES[c] for c in cols) + " |",
                "|---|---|---|" + "---|" * len(cols)]
        pct = lambda v: f"{v:.0f} ({100 * v / paper2['demos_best']:.0f}%)"  # noqa: E731
        out.append(f"| paper ({paper_env}, SAC) | {paper2.get('demos_mean', '–')} | {paper2.get('demos_best', '–')} | "
                   + " | ".join(pct(paper2[c]) if c in paper2 else "–" for c in cols) + " |")

        def ours(c: str) -> str:
            r = pol.get(c)
            if not r:
                return "not run"
            if r.get("status") != "ok":
                return "failed"
            return f"{r['eval_true_return_mean']:.0f} ± {r['eval_true_return_std']:.0f} ({r['pct_of_demo_best']:.0f}%)"

        dm = f"{demos['mean']:.0f}" if demos else "–"
        db = f"{demos['best']:.0f}" if demos else "–"
        steps = res["budgets"]["policy_steps"].get(env_id)
        out.append(f"| ours ({res['budgets']['policy_algo'].upper()} {steps} steps) | {dm} | {db} | "
                   + " | ".join(ours(c) for c in cols) + " |")
        curve = (held or {}).get("true_reward_ppo_curve") or []
        ref = [pt for pt in curve if steps is not None and pt["step"] <= steps]
        if ref:
            pt = ref[-1]
            out += ["", f"For scale: the held-out PPO run on the *true* reward (same settings) had a true return of "
                        f"{pt['true_return']:.0f} at step {pt['step']}."]
        out.append("")
    out += _details_markdown(env_res)
    best = env_res.get("figure2_best")
    if best:
        out += [f"Figure 2 (best cell, {CELL_TITLES[best['cell']]}, seed {best['seed']}): "
                f"`{Path(best['path']).name}`; every cell's scatter and degradation curve are in `figures/`.", ""]
    return out


def _details_markdown(env_res: Mapping[str, Any]) -> List[str]:
    stage1 = env_res.get("stage1", {})
    out = []
    if stage1:
        out += ["Stage 1 wall time: " + ", ".join(f"{k} {v.get('wall_s', 0) / 60:.1f} min" for k, v in stage1.items())
                + ".", ""]
    rows = []
    for cell in CELLS:
        for seed, r in sorted(env_res.get("cells", {}).get(cell, {}).items()):
            if r.get("status") != "ok":
                rows.append(f"| {cell} | {seed} | failed: {r.get('error', '')[:200]} | | | |")
                continue
            lv = ", ".join(f"{lvl['eta']:.2f}: {_f(lvl['true_return_mean'], 0)} ({_f(lvl['reference_return_mean'], 1)})"
                           for lvl in r.get("levels", []))
            curve = r.get("curve") or {}
            cv = f"r²={_f(curve.get('r2'), 2)}" + (f", degenerate: {curve.get('reason')}" if curve.get("degenerate") else "")
            mem = (r.get("regression") or {}).get("members") or [{}]
            loss = "; ".join(f"{_f(m.get('train_loss_first'), 2)} → {_f(m.get('train_loss_last'), 2)} "
                             f"(val {_f(m.get('val_loss'), 2)})" for m in mem)
            t = r.get("timings") or {}
            tm = ", ".join(f"{k[:-2]} {v / 60:.1f}" for k, v in t.items() if k.endswith("_s"))
            rows.append(f"| {cell} | {seed} | {lv} | {cv} | {loss} | {tm} |")
    if rows:
        out += ["Per cell: η: level-mean true return (level-mean reference-reward return); the sigmoid fit; the "
                "regression loss (first → last, validation); wall times in minutes.", "",
                "| cell | seed | levels | curve | regression loss | minutes |", "|---|---|---|---|---|---|", *rows, ""]
    return out


# --------------------------------------------------------------------------------------


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="worker processes (one torch thread each)")
    ap.add_argument("--envs", nargs="+", help="override the profile's envs")
    ap.add_argument("--seeds", nargs="+", type=int, help="override the profile's seeds")
    ap.add_argument("--cells", nargs="+", choices=CELLS, help="run only these cells")
    ap.add_argument("--out", help="results folder (default benchmarks/results/<profile>)")
    ap.add_argument("--runs", help="fitted rewards (default runs/protocol/<profile>)")
    ap.add_argument("--cache", help="demos and held-out trajectories (default runs/protocol-cache)")
    ap.add_argument("--resume", action="store_true", help="keep finished cells of an earlier run with the same budgets")
    ap.add_argument("--no-policy", action="store_true", help="skip Table 2 (policy learning)")
    ap.add_argument("--airl-timesteps", type=int, help="override the profile's AIRL steps per run")
    ap.add_argument("--regression-iterations", type=int, help="override the profile's regression iterations")
    ap.add_argument("--dry-run", action="store_true", help="print the budgets and the cells, run nothing")
    return ap.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    profile = PROFILES[args.profile]
    changes: Dict[str, Any] = {}
    if args.envs:
        unknown = [e for e in args.envs if e not in ENV_SPECS]
        if unknown:
            raise SystemExit(f"unknown env(s) {unknown}; the protocol knows {sorted(ENV_SPECS)}")
        changes["envs"] = tuple(args.envs)
    if args.seeds:
        changes["seeds"] = tuple(args.seeds)
    if args.cells:
        changes["cells"] = tuple(c for c in CELLS if c in args.cells)
    if args.airl_timesteps:
        changes["airl"] = {**profile.airl, "total_timesteps": args.airl_timesteps}
    if args.regression_iterations:
        changes["regression"] = {**profile.regression, "iterations": args.regression_iterations}
    if changes:
        profile = dataclasses.replace(profile, **changes)
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {args.jobs}")
    return Protocol(profile, args).run()


if __name__ == "__main__":
    sys.exit(main())
