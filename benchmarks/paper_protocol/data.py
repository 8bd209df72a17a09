"""Stage 1: suboptimal demos and the held-out set, from PPO on the true reward.

* **Demos**: a PPO run (rl-zoo's settings, or the profile's ``ppo`` overrides for the env;
  :func:`s3rr_gym.agents.train_ppo`) evaluated
  at every checkpoint, stopped once a checkpoint reaches ``teacher_stop_factor`` × the
  paper's demo mean; the checkpoint nearest that mean rolls out the demos.
* **Held-out set**, which no phase sees: checkpoints of a second PPO run (from its
  untrained start), a uniform-random policy, and policies trained to run backwards
  (worse than random), all scored with the true reward.

Trajectories are cached as s3rr-gym ``.npz`` (``obs_i``, ``acts_i``, ``rews_i``,
``terminal_i`` and a ``labels`` array) with a JSON of metadata beside them.
"""

from __future__ import annotations

import functools
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Sequence, Tuple

import gymnasium as gym
import numpy as np

from benchmarks.common import write_doc
from benchmarks.paper_protocol.profiles import ENV_SPECS, Profile, env_kwargs_for
from s3rr_gym.agents import rollouts, train_ppo
from s3rr_gym.demos.formats import load_npz, save_npz

#: Bumped when the cache layout changes, so old caches are never misread.
CACHE_VERSION = 2


# -- caches ------------------------------------------------------------------------------------
def save_trajectories(path: Path, trajs: Sequence[Any], labels: Sequence[str], meta: Mapping[str, Any]) -> None:
    """Write trajectories (true rewards, terminal flags) and their labels, atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.tmp-", suffix=".npz")
    os.close(fd)
    try:
        save_npz(tmp, trajs, labels=np.array(list(labels)))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    write_doc(path.with_suffix(".json"), meta)


def load_trajectories(path: Path) -> Tuple[List[Any], List[str]]:
    """(trajectories, labels) of a cache written by :func:`save_trajectories`."""
    trajs = load_npz(path)
    with np.load(path, allow_pickle=False) as z:
        labels = [str(s) for s in z["labels"]]
    return trajs, labels


def load_meta(path: Path) -> Dict[str, Any]:
    return json.loads(path.with_suffix(".json").read_text())


# -- PPO on the true reward -------------------------------------------------------------------
class NegateInfoTerm(gym.Wrapper):
    """Train-time reward r − 2·info[key]: turns a forward-progress term backwards."""

    def __init__(self, env: gym.Env, key: str):
        super().__init__(env)
        self.key = key

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, float(r) - 2.0 * float(info[self.key]), term, trunc, info


def _curve(agent: Any) -> List[Dict[str, float]]:
    return [{"step": s.timesteps, "true_return": s.eval_mean} for s in agent.snapshots if s.eval_returns]


def backward_runners(env_id: str, profile: Profile, path: Path) -> List[Any]:
    """Worse than random: PPO trained to run backwards (``ENV_SPECS``' backward reward), its
    checkpoints rolled out and scored with the true reward; saved to ``path``."""
    spec, kwargs = ENV_SPECS[env_id], env_kwargs_for(env_id, profile)
    b = profile.backward_steps
    ckpts = [int(round(b * (i + 1) / profile.backward_checkpoints)) for i in range(profile.backward_checkpoints)]
    wrapper = functools.partial(NegateInfoTerm, key=spec.backward_negate_info) if spec.backward_negate_info else None
    backward = train_ppo(
        env_id, b, seed=profile.heldout_seed + 1, env_kwargs=kwargs, hyperparams=profile.ppo_for(env_id), train_env_kwargs=spec.backward_env_kwargs,
        wrapper=wrapper, checkpoint_steps=ckpts, label=f"{env_id} backward run",
    )
    trajs, labels = [], []
    for snap in backward.snapshots:
        got = backward.rollouts(profile.backward_episodes, seed=3_000_000 + snap.timesteps, snapshot=snap,
                                max_episode_steps=profile.episode_steps)
        trajs += got
        labels += [f"backward@{snap.timesteps}"] * len(got)
    save_trajectories(path, trajs, labels, {
        "env_id": env_id, "steps": b, "checkpoints": ckpts, "train_wall_s": backward.wall_s,
        "true_returns": [float(np.sum(t.rews)) for t in trajs], "labels": labels,
    })
    return trajs


def stage_demos(task: Mapping[str, Any]) -> Dict[str, Any]:
    """Demo checkpoint + demos, and the backward-running policies (part of held-out)."""
    profile = Profile(**task["profile"])
    env_id, spec = task["env_id"], ENV_SPECS[task["env_id"]]
    started = time.perf_counter()
    every, kwargs = profile.teacher_checkpoint_every, env_kwargs_for(env_id, profile)
    teacher = train_ppo(
        env_id, profile.teacher_max_steps, seed=profile.teacher_seed, env_kwargs=kwargs,
        hyperparams=profile.ppo_for(env_id),
        checkpoint_steps=range(every, profile.teacher_max_steps + 1, every),
        eval_episodes=profile.teacher_eval_episodes, eval_seed=7_000_000,
        target_return=profile.teacher_stop_factor * spec.demo_target, max_episode_steps=profile.episode_steps,
        label=f"{env_id} demo run",
    )
    best = teacher.closest(spec.demo_target)
    demos = teacher.rollouts(profile.n_demos, seed=1_000_000, snapshot=best, max_episode_steps=profile.episode_steps)
    returns = [float(np.sum(t.rews)) for t in demos]
    meta = {
        "env_id": env_id, "target_mean": spec.demo_target, "checkpoint_step": best.timesteps,
        "checkpoint_eval_mean": best.eval_mean, "demo_returns": returns, "mean": float(np.mean(returns)),
        "best": float(np.max(returns)), "n": len(demos), "length": [len(t) for t in demos],
        "curve": _curve(teacher), "train_wall_s": teacher.wall_s,
    }
    save_trajectories(Path(task["demos_path"]), demos, ["demo"] * len(demos), meta)

    trajs = backward_runners(env_id, profile, Path(task["backward_path"]))
    print(f"  [{env_id}] demo run {[(c['step'], round(c['true_return'])) for c in meta['curve']]}; demos: "
          f"checkpoint {best.timesteps}, mean {meta['mean']:.1f}, best {meta['best']:.1f}; backward returns "
          f"{np.round([float(np.sum(t.rews)) for t in trajs], 1).tolist()}", flush=True)
    return {"kind": "demos", "env_id": env_id, "status": "ok", "demos": meta, "wall_s": time.perf_counter() - started}


def stage_heldout(task: Mapping[str, Any]) -> Dict[str, Any]:
    """Checkpoints of a second true-reward PPO run, and a uniform-random policy."""
    profile = Profile(**task["profile"])
    env_id = task["env_id"]
    started = time.perf_counter()
    kwargs = env_kwargs_for(env_id, profile)
    k = profile.heldout_checkpoints
    ckpts = [int(round(profile.heldout_steps * i / max(k - 1, 1))) for i in range(k)]
    run = train_ppo(env_id, profile.heldout_steps, seed=profile.heldout_seed, env_kwargs=kwargs,
                    hyperparams=profile.ppo_for(env_id),
                    checkpoint_steps=ckpts, label=f"{env_id} held-out run")
    trajs, labels, curve = [], [], []
    for snap in run.snapshots:
        got = run.rollouts(profile.heldout_episodes, seed=4_000_000 + snap.timesteps, snapshot=snap,
                           max_episode_steps=profile.episode_steps)
        trajs += got
        labels += [f"ppo@{snap.timesteps}"] * len(got)
        curve.append({"step": snap.timesteps, "true_return": float(np.mean([np.sum(t.rews) for t in got]))})
    probe = gym.make(env_id, **kwargs)
    space = probe.action_space
    probe.close()
    rng = np.random.default_rng(profile.heldout_seed)
    rand = rollouts(lambda obs: rng.uniform(space.low, space.high, size=(len(obs),) + space.shape).astype(np.float32),
                    env_id, profile.random_episodes, seed=5_000_000, env_kwargs=kwargs,
                    max_episode_steps=profile.episode_steps)
    trajs += rand
    labels += ["random"] * len(rand)
    # Table 2's baseline: PPO on the *true* reward at the policy's step count (the snapshot
    # nearest it, the later one on a tie: SB3 overshoots a budget by part of a rollout, so
    # "the latest not past it" was a whole checkpoint short), evaluated as Table 2 evaluates
    # its policies
    target = int(profile.policy_steps.get(env_id, 0))
    snap = min(reversed(run.snapshots), key=lambda s: abs(s.timesteps - target))
    cap = {"max_episode_steps": profile.episode_steps} if profile.episode_steps else {}
    ev = rollouts(run.act(snap, deterministic=True), env_id, profile.policy_eval_episodes, seed=6_000_000,
                  env_kwargs=kwargs, **cap)
    ev_returns = [float(np.sum(t.rews)) for t in ev]
    baseline = {"step": snap.timesteps, "target_steps": target, "returns": ev_returns,
                "mean": float(np.mean(ev_returns)), "std": float(np.std(ev_returns)),
                "deterministic": True, "seed": profile.heldout_seed, "eval_seed": 6_000_000}
    save_trajectories(Path(task["heldout_path"]), trajs, labels, {
        "env_id": env_id, "steps": profile.heldout_steps, "checkpoints": ckpts, "curve": curve,
        "true_reward_ppo_eval": baseline,
        "train_wall_s": run.wall_s, "true_returns": [float(np.sum(t.rews)) for t in trajs], "labels": labels,
    })
    print(f"  [{env_id}] held-out run: {[(c['step'], round(c['true_return'])) for c in curve]}", flush=True)
    return {"kind": "heldout", "env_id": env_id, "status": "ok", "curve": curve, "wall_s": time.perf_counter() - started}


def load_heldout(task: Mapping[str, Any]) -> Tuple[List[Any], List[str]]:
    a, la = load_trajectories(Path(task["heldout_path"]))
    b, lb = load_trajectories(Path(task["backward_path"]))
    return a + b, la + lb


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
        "true_reward_ppo_eval": meta.get("true_reward_ppo_eval"),
    }
