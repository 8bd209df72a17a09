"""How long a profile takes: per-task costs from measured per-step speeds, and the wall
time of the runner's schedule on ``--jobs`` workers (printed by ``--dry-run`` and
recorded in ``results.json``).

The speeds (:class:`Costs`) are one core's, measured on this project's 2-core machine
with both cores busy:

* AIRL with the fast round (the default, ``AIRLConfig.fast_round``): about 4,000
  generator steps/s on HalfCheetah-v4 (60 s a core per 250k); imitation's stock round
  about 1,000 (``benchmarks/results/quick``: 5 weight_sparsity runs of 122,880 steps in
  613 s);
* SAC about 30 steps/s (docs/design.md section 3);
* PPO with rl-zoo's settings (20 epochs of 64-sample minibatches per 512 steps): about
  320 steps/s (``quick``: 60k steps on a learned reward in 184-189 s, the 100k held-out
  run with its rollouts in 351 s);
* rollouts of a policy: about 2,000 env steps/s (``quick``: noise's 100 episodes of
  1,000 steps took the ~50 s of its phase 1 that AIRL did not);
* phase 3: about 0.22 s an iteration of one 2×256 member (``quick``: 400 iterations in
  86-95 s), scaled by the hidden width for other nets;
* Ant-v4 simulates about 1.3× slower than HalfCheetah-v4 (AIRL, PPO and rollouts).

The demo run is costed at its full ``teacher_max_steps`` (it usually stops earlier:
HalfCheetah reaches 1.3× the demo target after ~50k steps), and the second pass at its
dearest choice (the two methods with the most AIRL runs, ``auto`` not free): an upper
bound. The schedule is simulated as the runner drives it: first-in first-out on the
workers, cells once their env's demos and held-out set exist, ``auto`` after its
candidates, the second pass after the first, Table 2 last.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from benchmarks.paper_protocol.cells import AIRL_RUNS, expected_cost
from benchmarks.paper_protocol.profiles import METHODS, Profile, resolved_airl
from s3rr_gym.config import RegressionConfig


@dataclass(frozen=True)
class Costs:
    """One core's measured speeds (see the module docstring for where each comes from)."""

    airl_fast_steps_per_s: float = 4000.0
    """AIRL generator steps a second with the fast round, HalfCheetah-v4."""
    airl_stock_steps_per_s: float = 1000.0
    """AIRL generator steps a second with imitation's stock round."""
    ppo_steps_per_s: float = 320.0
    """PPO (rl-zoo settings) env steps a second, HalfCheetah-v4."""
    sac_steps_per_s: float = 30.0
    """SAC env steps a second (docs/design.md section 3)."""
    rollout_steps_per_s: float = 2000.0
    """Env steps a second of a policy's rollouts."""
    regression_s_per_iteration: float = 0.22
    """Phase-3 seconds an iteration of one 2×256 ensemble member."""
    cell_overhead_s: float = 20.0
    """Per cell: scoring the held-out set and the pool, figures, saving."""
    env_factor: Mapping[str, float] = field(default_factory=lambda: {"Ant-v4": 1.3})
    """How much slower than HalfCheetah-v4 an env simulates."""


def _levels(cell: str, profile: Profile) -> int:
    if cell.startswith("noise"):
        return len(profile.noise_levels) if profile.noise_levels is not None else 20
    return {"demo_reduction": 4}.get(cell, 5)


def task_costs(profile: Profile, costs: Costs = Costs()) -> Dict[str, Any]:
    """Seconds of one core for every kind of task, per env (plus the speeds used)."""
    airl = resolved_airl(profile)
    fast = bool(airl.get("fast_round", False))
    airl_rate = costs.airl_fast_steps_per_s if fast else costs.airl_stock_steps_per_s
    ep = profile.episode_steps or 1000
    reg = dict(profile.regression)
    hidden = tuple(reg.get("hidden_sizes", (256, 256)))
    per_it = costs.regression_s_per_iteration * max(0.05, sum(hidden) / 512.0)
    default = RegressionConfig()
    reg_s = (per_it * int(reg.get("ensemble_size", default.ensemble_size))
             * int(reg.get("iterations", default.iterations)))
    out: Dict[str, Any] = {"airl_steps": airl["total_timesteps"], "fast_round": fast,
                           "airl_steps_per_s": airl_rate, "regression_s": reg_s, "envs": {}}
    for env_id in profile.envs:
        f = costs.env_factor.get(env_id, 1.0)
        ppo = lambda steps, f=f: f * steps / costs.ppo_steps_per_s  # noqa: E731
        roll = lambda episodes, f=f: f * episodes * ep / costs.rollout_steps_per_s  # noqa: E731
        n_ckpt = profile.teacher_max_steps // profile.teacher_checkpoint_every + 1
        demos = (ppo(profile.teacher_max_steps) + roll(n_ckpt * profile.teacher_eval_episodes + profile.n_demos)
                 + ppo(profile.backward_steps) + roll(profile.backward_checkpoints * profile.backward_episodes))
        heldout = ppo(profile.heldout_steps) + roll(
            profile.heldout_checkpoints * profile.heldout_episodes + profile.random_episodes + profile.policy_eval_episodes)
        airl_s = f * airl["total_timesteps"] / airl_rate
        cells = {}
        for cell in profile.cells:
            if cell == "auto":
                cells[cell] = reg_s + costs.cell_overhead_s
            else:
                cells[cell] = (AIRL_RUNS.get(cell, 5) * airl_s + roll(_levels(cell, profile) * profile.rollouts_per_level)
                               + reg_s + costs.cell_overhead_s)
        steps = int(profile.policy_steps.get(env_id, 0))
        rate = costs.sac_steps_per_s if profile.policy_algo == "sac" else costs.ppo_steps_per_s
        policy = f * steps / rate * 1.05 + roll(profile.policy_eval_episodes)  # 5%: the learned reward's pass
        out["envs"][env_id] = {"demos": demos, "heldout": heldout, "airl_run": airl_s, "cells": cells, "policy": policy}
    return out


def _second_pass_choice(profile: Profile) -> List[str]:
    """The dearest second pass: the methods with the most AIRL runs."""
    methods = [c for c in profile.cells if c in METHODS]
    return sorted(methods, key=lambda c: -AIRL_RUNS.get(c, 5))[: profile.second_pass_cells]


def simulate(profile: Profile, jobs: int, costs: Costs = Costs(),
             cells: Optional[Mapping[str, Any]] = None) -> Tuple[float, List[Dict[str, Any]]]:
    """Wall seconds of the runner's schedule on ``jobs`` workers, and each task's
    (label, start, end); ``cells`` (the runnable cells) defaults to the profile's."""
    tc = task_costs(profile, costs)
    runnable = list(cells) if cells is not None else list(profile.cells)
    queue: List[Tuple[str, str, float]] = []  # FIFO of (env, label, seconds)
    for env_id in profile.envs:
        queue += [(env_id, f"heldout {env_id}", tc["envs"][env_id]["heldout"]),
                  (env_id, f"demos {env_id}", tc["envs"][env_id]["demos"])]
    state = {e: {"stage1": 0, "pending": set(), "waiting_auto": [], "phase": "stage1"} for e in profile.envs}
    running: List[Tuple[float, int, str, str]] = []
    timeline: List[Dict[str, Any]] = []
    now, seq, free = 0.0, 0, jobs

    def enqueue_cells(env_id: str, seeds: Sequence[int], chosen: Sequence[str], auto: bool) -> None:
        st = state[env_id]
        for seed in seeds:
            for cell in sorted(chosen, key=lambda c: -expected_cost(c)):
                queue.append((env_id, f"cell {env_id} {cell} s{seed}", tc["envs"][env_id]["cells"][cell]))
                st["pending"].add(f"cell {env_id} {cell} s{seed}")
            if auto and "auto" in runnable:
                st["pending"].add(f"cell {env_id} auto s{seed}")
                st["waiting_auto"].append(seed)

    def on_done(env_id: str, label: str) -> None:
        st = state[env_id]
        if label.startswith(("heldout", "demos")):
            st["stage1"] += 1
            if st["stage1"] == 2:
                st["phase"] = "first"
                enqueue_cells(env_id, profile.seeds, [c for c in runnable if c != "auto"], True)
            return
        st["pending"].discard(label)
        if label.startswith("cell"):
            waiting = [lab for lab in st["pending"] if " auto " not in lab]
            for seed in list(st["waiting_auto"]):
                if not any(lab.endswith(f" s{seed}") for lab in waiting):
                    st["waiting_auto"].remove(seed)
                    queue.append((env_id, f"cell {env_id} auto s{seed}", tc["envs"][env_id]["cells"].get("auto", 0.0)))
            if st["pending"]:
                return
            if st["phase"] == "first" and profile.second_pass_seeds and profile.second_pass_cells:
                st["phase"] = "second"
                enqueue_cells(env_id, profile.second_pass_seeds,
                              [c for c in _second_pass_choice(profile) if c in runnable], False)
                return
            st["phase"] = "policy"
            k = profile.policy_cells if profile.policy_cells != "all" else len(METHODS)
            for i in range(int(k)):
                queue.append((env_id, f"policy {env_id} #{i + 1}", tc["envs"][env_id]["policy"]))

    while queue or running:
        while free and queue:
            env_id, label, secs = queue.pop(0)
            heapq.heappush(running, (now + secs, seq, env_id, label))
            timeline.append({"label": label, "start_s": now, "end_s": now + secs})
            seq += 1
            free -= 1
        end, _, env_id, label = heapq.heappop(running)
        now, free = end, free + 1
        on_done(env_id, label)
    return now, timeline


def estimate(profile: Profile, jobs: int, cells: Optional[Mapping[str, Any]] = None,
             costs: Costs = Costs()) -> Dict[str, Any]:
    """The budget table and the wall-time estimate of ``profile`` on ``jobs`` workers."""
    tc = task_costs(profile, costs)
    runnable = list(cells) if cells is not None else list(profile.cells)
    rows = []
    for env_id, e in tc["envs"].items():
        rows.append({"env": env_id, "stage": "demos + backward runners (PPO)", "tasks": 1, "core_s": e["demos"]})
        rows.append({"env": env_id, "stage": "held-out run + true-reward baseline (PPO)", "tasks": 1,
                     "core_s": e["heldout"]})
        first = [c for c in runnable if c in e["cells"]]
        n_airl = sum(AIRL_RUNS.get(c, 5) for c in first) * len(profile.seeds)
        rows.append({"env": env_id, "stage": f"Table 1, seeds {list(profile.seeds)}: {len(first)} cells, "
                     f"{n_airl} AIRL runs", "tasks": len(first) * len(profile.seeds),
                     "core_s": sum(e["cells"][c] for c in first) * len(profile.seeds)})
        if profile.second_pass_seeds and profile.second_pass_cells:
            sec = [c for c in _second_pass_choice(profile) if c in runnable]
            n = len(profile.second_pass_seeds)
            rows.append({"env": env_id, "stage": f"second pass, seeds {list(profile.second_pass_seeds)}: best "
                         f"{profile.second_pass_cells} methods (dearest case: {', '.join(sec)}; "
                         f"{sum(AIRL_RUNS.get(c, 5) for c in sec) * n} AIRL runs)",
                         "tasks": len(sec) * n, "core_s": sum(e["cells"][c] for c in sec) * n})
        k = profile.policy_cells if profile.policy_cells != "all" else len(METHODS)
        rows.append({"env": env_id, "stage": f"Table 2: {profile.policy_algo.upper()} "
                     f"{profile.policy_steps.get(env_id)} steps × {k}", "tasks": int(k),
                     "core_s": e["policy"] * int(k)})
    wall, _ = simulate(profile, jobs, costs, cells)
    core = sum(r["core_s"] for r in rows)
    return {
        "rows": rows, "core_s": core, "wall_s": wall, "jobs": jobs,
        "per_task_s": {env: {"demos": e["demos"], "heldout": e["heldout"], "airl_run": e["airl_run"],
                             "policy": e["policy"], **{f"cell {c}": v for c, v in e["cells"].items()}}
                       for env, e in tc["envs"].items()},
        "assumptions": {"airl_steps_per_run": tc["airl_steps"], "fast_round": tc["fast_round"],
                        "airl_steps_per_s": tc["airl_steps_per_s"], "regression_s_per_cell": tc["regression_s"],
                        **{k: v for k, v in costs.__dict__.items() if k != "env_factor"},
                        "env_factor": dict(costs.env_factor)},
        "note": "upper bound: demo runs at their full step budget, the dearest second pass",
        "target_wall_s": profile.target_wall_s,
    }


def print_estimate(est: Mapping[str, Any]) -> None:
    """The budget table and the estimate, as ``--dry-run`` prints them."""
    a = est["assumptions"]
    print(f"Estimate ({est['note']}); AIRL {a['airl_steps_per_run']} steps a run at {a['airl_steps_per_s']:.0f} "
          f"steps/s/core ({'fast round' if a['fast_round'] else 'stock imitation round'}), PPO "
          f"{a['ppo_steps_per_s']:.0f} steps/s, rollouts {a['rollout_steps_per_s']:.0f} steps/s, regression "
          f"{a['regression_s_per_cell']:.0f} s a cell, env factors {a['env_factor']}:")
    print(f"  {'env':15s} {'stage':95s} {'tasks':>5s} {'core-min':>9s}")
    for r in est["rows"]:
        print(f"  {r['env']:15s} {r['stage']:95s} {r['tasks']:5d} {r['core_s'] / 60:9.1f}")
    print(f"  total {est['core_s'] / 60:.1f} core-min = {est['core_s'] / 3600:.2f} core-h; simulated schedule on "
          f"{est['jobs']} worker(s): {est['wall_s'] / 60:.1f} min wall ({est['wall_s'] / 3600:.2f} h)", flush=True)
    target = est.get("target_wall_s")
    if target:
        verdict = "within" if est["wall_s"] <= target else "WARNING: over"
        print(f"  {verdict} the profile's target of {target / 3600:.2f} h"
              + ("" if a["fast_round"] else " (this package runs imitation's stock AIRL round; the profile is sized "
                 "for the fast round and its AIRLConfig defaults)"), flush=True)
