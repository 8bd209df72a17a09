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

from benchmarks.common import jsonable, portable, write_atomic
from benchmarks.common import machine_info as _common_machine_info
from benchmarks.paper_protocol.cells import (
    best_cells,
    build_degrader,
    degrader_for,
    expected_cost,
    fit_config,
    stage_cell,
    stage_policy,
)
from benchmarks.paper_protocol.data import CACHE_VERSION, load_meta, stage_demos, stage_heldout, summarise_heldout
from benchmarks.paper_protocol.estimate import estimate, print_estimate
from benchmarks.paper_protocol.profiles import METHODS, Profile, budget_key, env_kwargs_for, profile_record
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
        self.record_budgets = profile_record(profile)
        self.budget_key = results_key(self.record_budgets)
        self.started = time.time()
        self.results: Dict[str, Any] = {}
        self._fit_configs: Dict[int, Any] = {}

    def fitted_as_today(self, record: Mapping[str, Any], seed: int) -> bool:
        """Whether a finished cell's phases 2-3 ran with the settings the profile and the
        package resolve today (``fit_config``, one per seed)."""
        if seed not in self._fit_configs:
            self._fit_configs[seed] = fit_config(self.profile, seed)
        return jsonable(record.get("fit_config")) == self._fit_configs[seed]

    # -- paths ------------------------------------------------------------------------
    def stage1_paths(self, env_id: str) -> Dict[str, str]:
        p = self.profile
        demo_key = budget_key([CACHE_VERSION, env_id, env_kwargs_for(env_id, p), p.n_demos, p.teacher_seed, p.teacher_max_steps,
                         p.teacher_checkpoint_every, p.teacher_eval_episodes, p.teacher_stop_factor,
                         p.backward_steps, p.backward_checkpoints, p.backward_episodes, p.heldout_seed])
        held_key = budget_key([CACHE_VERSION, env_id, env_kwargs_for(env_id, p), p.heldout_seed, p.heldout_steps, p.heldout_checkpoints,
                         p.heldout_episodes, p.random_episodes, int(p.policy_steps.get(env_id, 0)),
                         p.policy_eval_episodes, p.episode_steps])
        if p.ppo_for(env_id):  # other PPO settings: other runs (appended, so older caches keep their names)
            demo_key = budget_key([demo_key, p.ppo_for(env_id)])
            held_key = budget_key([held_key, p.ppo_for(env_id)])
        d = self.cache / env_id
        return {"demos_path": str(d / f"demos-{demo_key}.npz"), "backward_path": str(d / f"backward-{demo_key}.npz"),
                "heldout_path": str(d / f"heldout-{held_key}.npz")}

    # -- results ----------------------------------------------------------------------
    def init_results(self, cells: Mapping[str, Mapping[str, Any]], skipped: List[Dict[str, str]]) -> None:
        path = self.out / "results.json"
        all_cells = cells
        if self.args.resume and path.exists():
            old = json.loads(path.read_text())
            if old.get("budget_key") != self.budget_key and results_key(old.get("budgets", {})) != self.budget_key:
                raise SystemExit(f"{path} was written with other budgets (budget_key {old.get('budget_key')} != "
                                 f"{self.budget_key}); use another --out or drop --resume")
            self.results = old
            self.results["resumed"] = self.results.get("resumed", 0) + 1
            merged: Dict[str, Dict[str, Any]] = {c: dict(v) for c, v in old.get("cells", {}).items()}
            for cell, per_env in cells.items():  # this run's cells and envs beside the earlier ones
                merged.setdefault(cell, {}).update(per_env)
            all_cells = merged
            skipped = [s for s in old.get("skipped", []) if s.get("env_id") not in self.profile.envs] + list(skipped)
            commands = list(old.get("commands", [old["command"]] if "command" in old else []))
        else:
            self.results = {"envs": {}}
            commands = []
        commands.append(portable(" ".join(shlex.quote(a) for a in [sys.executable, *sys.argv])))
        self.results["commands"] = commands
        self.results.update({
            "protocol": "S3RR Table 1 / Table 2 (issue 4)", "profile": self.profile.name,
            "command": portable(" ".join(shlex.quote(a) for a in [sys.executable, *sys.argv])),
            "budgets": self.record_budgets, "budget_key": self.budget_key, "jobs": self.args.jobs,
            "cells": all_cells, "skipped": skipped, "machine": machine_info(), "status": "partial",
            "estimate": estimate(self.profile, self.args.jobs, cells),
            "started": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started)),
        })
        for env_id in self.profile.envs:
            self.results["envs"].setdefault(env_id, {"cells": {}, "policy": {}})

    def save(self) -> None:
        self.results["wall_s"] = time.time() - self.started
        envs = self.results.get("envs", {}).values()
        self.results["progress"] = {
            "cells_ok": sum(1 for e in envs for s in e.get("cells", {}).values() for r in s.values()
                            if r.get("status") == "ok"),
            "cells_failed": sum(1 for e in envs for s in e.get("cells", {}).values() for r in s.values()
                                if r.get("status") != "ok"),
            "policies_ok": sum(1 for e in envs for r in e.get("policy", {}).values() if r.get("status") == "ok"),
        }
        # a --resume of some envs, cells or seeds keeps the others as they ran: name the finished
        # cells fitted at other phase-2/3 settings than the budgets say (the resume key leaves them out)
        self.results["stale_phase3"] = sorted(
            f"{env_id} {cell} s{seed}" for env_id, e in self.results.get("envs", {}).items()
            for cell, seeds in e.get("cells", {}).items() for seed, r in seeds.items()
            if r.get("status") == "ok" and not self.fitted_as_today(r, int(seed)))
        # paths under the repository (the default run and cache folders) are recorded relative to it,
        # as the scripts that read a finished run open them from the repository root
        write_atomic(self.out / "results.json", portable(json.dumps(jsonable(self.results), indent=2)))
        write_atomic(self.out / "results.md", portable(render_markdown(jsonable(self.results))))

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
        if self.args.dry_run:
            self.results = {"envs": {}}
            print_budgets(p, cells, skipped, self)
            print_estimate(estimate(p, self.args.jobs, cells))
            return 0
        self.init_results(cells, skipped)
        print_budgets(p, cells, skipped, self)
        print_estimate(self.results["estimate"])
        self.save()
        self._schedule(cells)
        self.finish()
        return 0

    def cell_paths(self, env_id: str, cell: str, seed: int) -> Dict[str, str]:
        """The run folder of a cell and its phase-1 checkpoint folder (``auto``'s links
        its candidates' folders by their degrader names)."""
        return {"run_dir": str(self.runs / env_id / f"{cell}-s{seed}"),
                "checkpoint_dir": str(self.runs / env_id / "phase1" / f"s{seed}" / cell)}

    def _schedule(self, cells: Mapping[str, Mapping[str, Any]]) -> None:
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=self.args.jobs, mp_context=ctx, initializer=_worker_init) as pool:
            try:
                self._drive(pool, cells)
            except BaseException as exc:  # Ctrl-C, SIGTERM (see protocol.py), a bug: keep what finished
                self.results["status"] = f"partial (stopped: {type(exc).__name__}{': ' + str(exc) if str(exc) else ''})"
                self.save()
                pool.shutdown(wait=False, cancel_futures=True)
                for child in mp.active_children():  # this run's workers, so the stop is prompt
                    child.terminate()
                raise

    def _drive(self, pool: cf.ProcessPoolExecutor, cells: Mapping[str, Mapping[str, Any]]) -> None:
        p = self.profile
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
        # per env: the cell tasks planned so far (cell, seed) -> the cells they wait for
        plan: Dict[str, Dict[Tuple[str, int], Tuple[str, ...]]] = {e: {} for e in p.envs}
        submitted: Dict[str, set] = {e: set() for e in p.envs}
        finished: Dict[str, set] = {e: set() for e in p.envs}
        phase: Dict[str, str] = {}
        policy_started: set = set()

        current_config: Dict[Tuple[str, str], Any] = {}

        def cell_ok(env_id: str, cell: str, seed: int) -> bool:
            """Finished, its run folder still there, and fitted with the degrader settings
            the package resolves today (a changed default reruns the cell)."""
            done = self.results["envs"][env_id]["cells"].get(cell, {}).get(str(seed), {})
            if done.get("status") != "ok" or not done.get("run_dir") or not in_repo(done["run_dir"]).exists():
                return False
            if (cell, env_id) not in current_config and cell in cells and env_id in cells[cell]:
                spec = cells[cell][env_id]
                current_config[(cell, env_id)] = jsonable(build_degrader(spec["degrader"], spec["kwargs"]).config())
            if jsonable(done.get("degrader_config")) != current_config.get((cell, env_id)):
                print(f"[{self._clock()}] cell {env_id} {cell} seed {seed}: its degrader settings changed "
                      f"since it ran; running it again", flush=True)
                return False
            if not self.fitted_as_today(done, seed):
                print(f"[{self._clock()}] cell {env_id} {cell} seed {seed}: its phase-2/3 settings changed "
                      f"since it ran; running it again (phase 1 from its checkpoint)", flush=True)
                return False
            return True

        def add_seed(env_id: str, seed: int, chosen: Sequence[str], auto_if_free: bool) -> None:
            for cell in chosen:
                plan[env_id][(cell, seed)] = ()
            spec = cells.get("auto", {}).get(env_id)
            if spec is None:
                return
            cands = tuple(c["cell"] for c in spec["kwargs"]["candidates"])
            if auto_if_free and not all(c in chosen or cell_ok(env_id, c, seed) for c in cands):
                return
            plan[env_id][("auto", seed)] = tuple(c for c in cands if c in cells and env_id in cells[c])

        def pump(env_id: str) -> None:
            """Submit every planned cell whose dependencies finished; advance the phase."""
            env_res = self.results["envs"][env_id]
            order = sorted(plan[env_id], key=lambda cs: (cs[1], -expected_cost(cs[0])))
            for cell, seed in order:
                key = (cell, seed)
                if key in submitted[env_id]:
                    continue
                deps = plan[env_id][key]
                if not all((d, seed) in finished[env_id] or (d, seed) not in plan[env_id] for d in deps):
                    continue
                submitted[env_id].add(key)
                if self.args.resume and cell_ok(env_id, cell, seed):
                    finished[env_id].add(key)
                    print(f"[{self._clock()}] resumed: cell {env_id} {cell} seed {seed} (already done)", flush=True)
                    continue
                spec = cells[cell][env_id]
                paths = self.cell_paths(env_id, cell, seed)
                task = {"kind": "cell", "env_id": env_id, "cell": cell, "seed": seed, "phase": phase[env_id],
                        "degrader": spec["degrader"], "degrader_kwargs": spec["kwargs"], **paths,
                        "fresh": not self.args.resume, "figures_dir": str(self.figures), **self.stage1_paths(env_id)}
                if cell == "auto":  # its candidates' own checkpoints: this run's cells, and (--resume) the finished
                    # cells of the results being resumed at today's settings (one stale link would retrain them all)
                    def as_today(cand: Mapping[str, Any], seed: int = seed) -> bool:
                        done = self.results["envs"][env_id]["cells"].get(cand["cell"], {}).get(str(seed), {})
                        return (done.get("status") == "ok" and jsonable(done.get("degrader_config"))
                                == jsonable(build_degrader(cand["degrader"], cand["kwargs"]).config()))

                    cands = [(c, self.cell_paths(env_id, c["cell"], seed)["checkpoint_dir"])
                             for c in spec["kwargs"]["candidates"]]
                    task["candidate_checkpoints"] = {
                        c["degrader"]: ck for c, ck in cands
                        if c["cell"] in deps or (self.args.resume and as_today(c) and Path(ck).is_dir())}
                submit("stage_cell", task, f"cell {env_id} {cell} seed {seed}")
            if any(k not in finished[env_id] for k in plan[env_id]):
                return
            if phase[env_id] == "first" and p.second_pass_seeds and p.second_pass_cells:
                phase[env_id] = "second"
                chosen = [c for c, _, _ in best_cells(env_res, p.second_pass_cells, among=METHODS)]
                env_res["second_pass"] = {"seeds": list(p.second_pass_seeds), "cells": chosen,
                                          "ranked_by": "mean held-out Pearson over the first pass"}
                print(f"[{self._clock()}] {env_id}: second pass (seeds {list(p.second_pass_seeds)}) for "
                      f"{chosen}", flush=True)
                for seed in p.second_pass_seeds:
                    add_seed(env_id, seed, chosen, auto_if_free=True)
                env_res["second_pass"]["auto"] = any(c == "auto" and s in p.second_pass_seeds
                                                     for c, s in plan[env_id])
                pump(env_id)
                return
            phase[env_id] = "done"
            maybe_start_policy(env_id)

        def maybe_start_cells(env_id: str) -> None:
            if stage1_done[env_id] != {"demos", "heldout"}:
                return
            env_res = self.results["envs"][env_id]
            env_res["demos"] = load_meta(Path(self.stage1_paths(env_id)["demos_path"]))
            env_res["held_out"] = summarise_heldout(self.stage1_paths(env_id))
            phase[env_id] = "first"
            methods = [c for c in cells if c != "auto" and env_id in cells[c]]
            for seed in p.seeds:
                add_seed(env_id, seed, methods, auto_if_free=False)
            pump(env_id)

        def maybe_start_policy(env_id: str) -> None:
            if env_id in policy_started or self.args.no_policy:
                return
            policy_started.add(env_id)
            env_res = self.results["envs"][env_id]
            for cell, seed, r in best_cells(env_res, p.policy_cells):
                if env_res["policy"].get(cell, {}).get("status") == "ok":
                    continue
                run = env_res["cells"][cell][str(seed)]
                task = {"kind": "policy", "env_id": env_id, "cell": cell, "seed": seed,
                        "run_dir": str(in_repo(run["run_dir"])),
                        "demos": {"mean": env_res["demos"]["mean"], "best": env_res["demos"]["best"]}}
                submit("stage_policy", task, f"policy {env_id} {cell} (seed {seed}, held-out r={r:.3f})")

        for env_id in p.envs:
            maybe_start_cells(env_id)
        self.save()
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
                    finished[env_id].add((res["cell"], int(res["seed"])))
                    pump(env_id)
                self.save()

    def record(self, res: Dict[str, Any]) -> None:
        env_res = self.results["envs"].setdefault(res["env_id"], {"cells": {}, "policy": {}})
        kind = res["kind"]
        if kind == "cell":
            if "figures" in res:  # relative to the results folder, which is committed
                res["figures"] = {k: os.path.relpath(v, self.out) for k, v in res["figures"].items()}
            env_res["cells"].setdefault(res["cell"], {})[str(res["seed"])] = res
            old = env_res.get("policy", {}).get(res["cell"])
            if old is not None and int(old.get("seed", -1)) == int(res["seed"]):
                del env_res["policy"][res["cell"]]  # trained on the reward this cell replaced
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


def in_repo(path: str) -> Path:
    """A path results.json recorded: absolute as it was, or relative to the repository root
    (``save`` records paths under the repository that way), whatever the working directory."""
    p = Path(path)
    return p if p.is_absolute() else ROOT / p


def results_key(record: Mapping[str, Any]) -> str:
    """The key a results folder is resumed under: every budget but the envs, the cells and
    phase 3's ``regression`` (results are kept per env and per cell, so a run of other envs
    or cells with the same budgets adds to the same tables; a cell fitted with other phase-2/3
    settings than today's is rerun from its phase-1 checkpoint, see ``cell_ok``)."""
    return budget_key({k: v for k, v in record.items() if k not in ("envs", "cells", "regression")})


def print_budgets(p: Profile, cells: Mapping[str, Any], skipped: Sequence[Mapping[str, str]], proto: Protocol) -> None:
    print(f"S3RR protocol, profile {p.name!r} (budget key {proto.budget_key}); results -> {proto.out}")
    print(json.dumps(p.to_dict(), indent=None, default=str))
    airl = proto.record_budgets["airl_resolved"]
    print(f"  AIRL per run (AIRLConfig with the profile's overrides {dict(p.airl) or '{}'}): "
          f"{airl['total_timesteps']} steps, n_envs {airl['n_envs']}, PPO n_steps {airl['ppo']['n_steps']}, "
          f"batch {airl['ppo']['batch_size']}, fast round {airl.get('fast_round', 'n/a (not in this package)')}")
    for cell, per_env in cells.items():
        for env_id, spec in per_env.items():
            print(f"  cell {cell:17s} {env_id}: degrader {spec['degrader']!r} kwargs {spec['kwargs']}")
    for s in skipped:
        print(f"  SKIPPED {s['cell']} on {s['env_id']}: {s['reason']}")
    print(f"  jobs={proto.args.jobs}, cpu_count={os.cpu_count()}", flush=True)
