"""Running the stages: a process pool driven by their dependencies; ``results.json``
rewritten after every finished task (so a kill keeps what was done, and ``--resume``
goes on from it)."""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import logging
import multiprocessing as mp
import os
import shlex
import shutil
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Sequence, Tuple

from benchmarks.common import jsonable, write_atomic
from benchmarks.common import machine_info as _common_machine_info
from benchmarks.paper_protocol.cells import best_cells, degrader_for, expected_cost, stage_cell, stage_policy
from benchmarks.paper_protocol.data import CACHE_VERSION, load_meta, stage_demos, stage_heldout, summarise_heldout
from benchmarks.paper_protocol.profiles import Profile, budget_key, env_kwargs_for
from benchmarks.paper_protocol.report import _f, render_markdown
from s3rr_gym.degraders import available
from s3rr_gym.logs import configure_logging

ROOT = Path(__file__).resolve().parent.parent.parent


def machine_info() -> Dict[str, Any]:
    import importlib.metadata as md

    info = _common_machine_info()
    try:
        info["packages"]["matplotlib"] = md.version("matplotlib")
    except md.PackageNotFoundError:
        info["packages"]["matplotlib"] = None
    return info


def _worker_init() -> None:
    import warnings

    import torch as th

    os.environ.setdefault("MPLBACKEND", "Agg")
    th.set_num_threads(1)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=UserWarning)
    configure_logging(logging.INFO)  # the PPO runs' evaluation lines


#: The stages a worker runs, by name (the name crosses the process boundary).
STAGES: Dict[str, Callable[[Mapping[str, Any]], Dict[str, Any]]] = {
    "stage_demos": stage_demos, "stage_heldout": stage_heldout, "stage_cell": stage_cell,
    "stage_policy": stage_policy,
}


def _run(fn_name: str, task: Mapping[str, Any]) -> Dict[str, Any]:
    try:
        return STAGES[fn_name](task)
    except Exception as exc:  # a failed cell is recorded; the protocol goes on
        return {"kind": task.get("kind"), "status": "failed", "env_id": task.get("env_id"), "cell": task.get("cell"),
                "seed": task.get("seed"), "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


class Protocol:
    def __init__(self, profile: Profile, args: argparse.Namespace):
        self.profile, self.args = profile, args
        self.out = Path(args.out or ROOT / "benchmarks" / "results" / profile.name)
        self.runs = Path(args.runs or ROOT / "runs" / "protocol" / profile.name)
        self.cache = Path(args.cache or ROOT / "runs" / "protocol-cache")
        self.figures = self.out / "figures"
        self.budget_key = budget_key(profile.to_dict())
        self.started = time.time()
        self.results: Dict[str, Any] = {}

    # -- paths ------------------------------------------------------------------------
    def stage1_paths(self, env_id: str) -> Dict[str, str]:
        p = self.profile
        demo_key = budget_key([CACHE_VERSION, env_id, env_kwargs_for(env_id, p), p.n_demos, p.teacher_seed, p.teacher_max_steps,
                         p.teacher_checkpoint_every, p.teacher_eval_episodes, p.teacher_stop_factor,
                         p.backward_steps, p.backward_checkpoints, p.backward_episodes, p.heldout_seed])
        held_key = budget_key([CACHE_VERSION, env_id, env_kwargs_for(env_id, p), p.heldout_seed, p.heldout_steps, p.heldout_checkpoints,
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
        write_atomic(self.out / "results.json", json.dumps(jsonable(self.results), indent=2))
        write_atomic(self.out / "results.md", render_markdown(jsonable(self.results)))

    # -- the schedule -----------------------------------------------------------------
    def run(self) -> int:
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


def print_budgets(p: Profile, cells: Mapping[str, Any], skipped: Sequence[Mapping[str, str]], proto: Protocol) -> None:
    print(f"S3RR protocol, profile {p.name!r} (budget key {proto.budget_key}); results -> {proto.out}")
    print(json.dumps(p.to_dict(), indent=None, default=str))
    for cell, per_env in cells.items():
        for env_id, spec in per_env.items():
            print(f"  cell {cell:17s} {env_id}: degrader {spec['degrader']!r} kwargs {spec['kwargs']}")
    for s in skipped:
        print(f"  SKIPPED {s['cell']} on {s['env_id']}: {s['reason']}")
    print(f"  jobs={proto.args.jobs}, cpu_count={os.cpu_count()}", flush=True)
