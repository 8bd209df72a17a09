"""How the number and diversity of degradation trajectories move the learned reward.

Issue 16 asks how levels x rollouts move held-out correlation at equal cost, and
whether S3RR levels crossed with noise injection (a second axis) give data that spans
down to random behaviour. This script answers both on the phase-1 data the protocol
already trained: it loads each finished cell's level policies from its phase-1
checkpoint (no AIRL is retrained), rolls them out again under the design being
measured, fits phases 2-3 with the protocol's learner (``S3RRRewardLearner.fit_reward``)
and scores the reward on the env's held-out set. Every design of one env and seed is
scored by the same reference reward (the base AIRL run's g, shared by the fine-tuned
S3RR cells and noise) and regressed with the same phase-3 budget, so they differ only
in their trajectories.

Designs (rollout cost = episodes played; phase 3 costs the same in every design):

* ``<s3rr>``: the cell as it ran (5 levels + a random-action level, 5 rollouts each);
  quoted from the protocol's results, not refitted.
* ``<s3rr>:own``: the cell's own levels alone (for a cell run with ``cross_noise``, the
  model_capacity and demo_reduction default, its levels without the crossed sublevels; for
  a cell without, the cell as it ran, refitted). Every other design starts from these.
* ``<s3rr>:rollouts20``: the same level policies, 20 rollouts each (120 episodes).
* ``<s3rr>:x_noise``: the cell's data plus every level's policy played epsilon-greedy at
  epsilon 0.3, 0.55 and 0.9, 5 rollouts each (105 episodes); the crossed level's eta is
  ``1 - (1 - eta_level)(1 - epsilon)``. These are exactly the sublevels the degrader's
  ``cross_noise=True`` adds (same epsilons, eta, rollout seeds), from the cell's own level
  policies, so the design costs the cell's AIRL runs plus 75 episodes.
* ``<s3rr>:x_noise_gorder``: the same levels, their etas handed out again in the order of
  each level's mean reference (g) return (best g at eta 0): eta calibrated by g, no ground
  truth (the package's ``cross_order="reference"``); ``x_noise`` is ``cross_order="formula"``.
* ``<s3rr>:x_noise_auto``: ``x_noise_gorder`` where g agrees with the levels' order by
  construction on at least 0.75 of the ordered pairs, else the own levels (the package's
  default, ``cross_order="auto"``; the fit records the agreement under ``level_order``).
* ``<s3rr>:wide_starts``: the cell's data plus 15 episodes a level started from 10 x the
  env's reset noise (120 episodes, as ``rollouts20``: the same levels, more varied starts).
* ``<cell>:wide_only`` (noise too): each level's episodes, as many as the cell's, all from
  those starts, with the cell's own rollout seeds: what the cell gives with
  ``RolloutConfig(env_kwargs={"reset_noise_scale": 10 x the env's})`` (the cell's cost exactly);
  ``<cell>:wide3_only`` the same at 3 x the env's reset noise; ``<cell>:warmup<k>_only`` the
  same with every episode started after k uniform-random actions instead
  (``RolloutConfig(warmup_steps=k)``: varied starts on any env with bounded actions).
* ``noise``: the noise cell as it ran (20 levels x 5 rollouts); quoted.
* ``noise:5x20`` / ``noise:10x10``: the base policy at 5 or 10 epsilons spread evenly
  over noise's [0, 0.95], 20 or 10 rollouts each (100 episodes, as the cell).

Run from the folder the protocol ran in (its run folders and caches are not committed)::

    python benchmarks/degradation_design.py --results benchmarks/results/standard_finetune \\
        --env HalfCheetah-v4 --seeds 0 1 2 --out benchmarks/results/degradation_design_hc.json

The JSON is rewritten after every fit and ``--resume`` keeps what it holds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np
from scipy import stats

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine_info, portable, write_doc  # noqa: E402
from benchmarks.paper_protocol.cells import learner_for  # noqa: E402
from benchmarks.paper_protocol.finished import (  # noqa: E402
    add_run_arguments,
    open_run,
    policy_on_reward,
    resume_doc,
    stage1_data,
)
from benchmarks.paper_protocol.profiles import env_kwargs_for  # noqa: E402
from s3rr_gym import AIRLConfig, RolloutConfig, S3RRRewardLearner, get_degrader  # noqa: E402
from s3rr_gym.config import CurveConfig, config_to_dict  # noqa: E402
from s3rr_gym.degraders.auto import score_candidate  # noqa: E402
from s3rr_gym.degraders.multi_run import DEFAULT_CROSS_NOISE  # noqa: E402
from s3rr_gym.degraders.noise import NoiseDegrader  # noqa: E402
from s3rr_gym.evaluation import reward_correlation  # noqa: E402
from s3rr_gym.phase1.airl import AIRLRun  # noqa: E402
from s3rr_gym.phase1.checkpoint import Checkpoint  # noqa: E402
from s3rr_gym.phase1.degradation import _inner  # noqa: E402
from s3rr_gym.phase1.levels import (  # noqa: E402
    DegradationContext,
    DegradationOutput,
    LevelResult,
    LevelSpec,
    flatten_levels,
)
from s3rr_gym.phase1.rollouts import random_episodes  # noqa: E402
from s3rr_gym.phase1.serialize import unpack  # noqa: E402
from s3rr_gym.run_folder import read_run  # noqa: E402

S3RR = ("weight_sparsity", "model_capacity", "demo_reduction")
WARMUP = re.compile(r"warmup(\d+)_only")
CROSS_EPSILONS = DEFAULT_CROSS_NOISE
#: the crossed designs and the cross_order each hands the package's degrader
CROSS_DESIGNS = {"x_noise": "formula", "x_noise_gorder": "reference", "x_noise_auto": "auto"}
_ROLLER = NoiseDegrader()  # Degrader.rollouts: the package's own epsilon-greedy rollout loop


def load_phase1(path: Path) -> Tuple[Optional[AIRLRun], List[LevelResult]]:
    """A finished phase-1 checkpoint's shared step (the base AIRL run) and levels."""
    manifest = json.loads((path / "manifest.json").read_text())
    ck = Checkpoint(path, manifest["arguments"])
    base = unpack(_inner(ck.load("prepare"))) if ck.has("prepare") else None
    keys = sorted(k for k in ck.keys() if k.startswith("level-"))
    return base, [unpack(_inner(ck.load(k))) for k in keys]


def level_table(out: DegradationOutput) -> List[Dict[str, Any]]:
    rows = []
    for lv, refs in sorted(zip(out.levels, out.reference_returns()), key=lambda p: p[0].spec.eta):
        rows.append({"eta": lv.spec.eta, "epsilon": lv.stats.get("epsilon", 0.0), "from": lv.stats.get("from", lv.stats.get("crossed_from_eta")),
                     "true_return_mean": float(np.mean([np.sum(t.rews) for t in lv.trajectories])),
                     "reference_return_mean": float(np.mean(refs)),
                     "episode_length_mean": float(np.mean([len(t) for t in lv.trajectories])),
                     "n": len(lv.trajectories)})
    return rows


def spearman_eta_true(rows: Sequence[Dict[str, Any]]) -> Optional[float]:
    eta = [r["eta"] for r in rows]
    true = [r["true_return_mean"] for r in rows]
    if np.ptp(eta) == 0 or np.ptp(true) == 0:
        return None
    return float(stats.spearmanr(eta, true)[0])


def summary(fits: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
    """Per design, over its seeds: held-out Pearson (with the cell's own as it ran, and
    noise's), and the levels' rho(eta, true return)."""
    out: Dict[str, Any] = {}
    for design in dict.fromkeys(f["design"] for f in fits):
        rows = sorted((f for f in fits if f["design"] == design), key=lambda f: f["seed"])
        vals = [f["held_out_pearson"] for f in rows]
        rhos = [f["spearman_eta_true_return"] for f in rows if f["spearman_eta_true_return"] is not None]
        out[design] = {
            "seeds": [f["seed"] for f in rows], "n": len(rows),
            "held_out_pearson": {"mean": float(np.mean(vals)),
                                 "std": float(np.std(vals, ddof=1)) if len(vals) > 1 else None, "values": vals},
            "cell_held_out_pearson_mean": float(np.mean([f["cell_held_out_pearson"] for f in rows])),
            "noise_held_out_pearson_mean": float(np.mean([f["noise_held_out_pearson"] for f in rows])),
            "spearman_eta_true_return": {"mean": float(np.mean(rhos)) if rhos else None,
                                         "max": float(np.max(rhos)) if rhos else None, "values": rhos},
            "episodes_played": rows[0]["episodes_played"], "n_levels": rows[0]["n_levels"],
        }
    return out


def auto_choices(fits: Sequence[Dict[str, Any]], cells: Dict[str, Any]) -> Dict[str, Any]:
    """Per seed: what auto chose among the protocol's candidates (its stored scores), and
    what it would choose with the scored designs as candidates too, with their held-out
    Pearson (the cells' as they ran, the designs' from this file)."""
    out: Dict[str, Any] = {}
    for seed in sorted({f["seed"] for f in fits}):
        auto = cells.get("auto", {}).get(str(seed), {}).get("auto")
        if not auto:
            continue
        pearson = {c["source"]: cells[c["source"]][str(seed)]["correlation"]["held_out"]["pearson"]
                   for c in auto["candidates"] if str(seed) in cells.get(c["source"], {})}
        scores = {c["source"]: c["score"] for c in auto["candidates"]}
        for f in fits:
            if f["seed"] == seed and "auto_score" in f:
                scores[f["design"]] = f["auto_score"]["score"]
                pearson[f["design"]] = f["held_out_pearson"]
        with_designs = max(scores, key=lambda k: scores[k])
        out[str(seed)] = {"protocol_choice": auto["chosen"], "protocol_choice_pearson": pearson.get(auto["chosen"]),
                          "with_designs_choice": with_designs, "with_designs_pearson": pearson.get(with_designs),
                          "best": max(pearson, key=lambda k: pearson[k]), "best_pearson": max(pearson.values()),
                          "scores": scores, "pearson": pearson}
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_run_arguments(ap)
    ap.add_argument("--env", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--designs", nargs="+",
                    default=[f"{c}:{d}" for c in S3RR for d in ("x_noise", "rollouts20")] + ["noise:5x20", "noise:10x10"])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--resume", action="store_true", help="keep the fits already in --out")
    ap.add_argument("--save-rewards", type=Path, help="write each fit's reward to DIR/<env>_<cell>_<design>_s<seed>")
    ap.add_argument("--policy", nargs="+", default=[], metavar="DESIGN",
                    help="Table 2 for these designs: PPO on the reward of each one's best held-out seed, as the "
                         "protocol's stage 3 (needs --save-rewards; a fit made without it is fitted again)")
    ap.add_argument("--auto-score", action="store_true",
                    help="score the stored fits' levels as degrader='auto' would (rebuilding them), and say what auto "
                         "would choose with each design as a candidate beside the protocol's")
    ap.add_argument("--package-fit", nargs="+", default=[], metavar="DESIGN",
                    help="check a <cell>:x_noise, <cell>:wide_only or <cell>:warmup<k>_only design end to end: fit "
                         "it with the package's own get_degrader(cell, cross_noise=True) or RolloutConfig(env_kwargs="
                         "..., warmup_steps=...) from "
                         "scratch (phase 1 retrained, first --seeds seed) and compare with the design's fit")
    ap.add_argument("--torch-threads", type=int, default=1, help="torch threads (one per job, as the protocol's workers)")
    args = ap.parse_args(argv)
    if args.policy and not args.save_rewards:
        ap.error("--policy needs --save-rewards")
    import torch as th

    th.set_num_threads(args.torch_threads)
    profile, proto, results = open_run(args)
    env_res = results["envs"][args.env]
    cells = env_res["cells"]
    demos, held, _ = stage1_data(proto, args.env)
    env_kwargs = env_kwargs_for(args.env, profile)
    command = portable(" ".join(["python", *sys.argv]))
    doc: Dict[str, Any] = {"command": command, "env_id": args.env, "profile": args.profile,
                           "budget": {"reuses": f"{portable(str(proto.out))}/results.json phase-1 checkpoints",
                                      "cross_epsilons": list(CROSS_EPSILONS),
                                      "regression": "the profile's (learner_for)"},
                           "machine": machine_info(), "fits": [], "started": time.strftime("%F %T")}
    doc = resume_doc(ap, args, doc)
    done = {(f["seed"], f["design"]) for f in doc["fits"]}

    loaded: Dict[Tuple[int, str], Tuple[Optional[AIRLRun], List[LevelResult]]] = {}

    def phase1(seed: int, cell: str) -> Tuple[Optional[AIRLRun], List[LevelResult]]:
        if (seed, cell) not in loaded:
            loaded[(seed, cell)] = load_phase1(Path(cells[cell][str(seed)]["phase1_checkpoint"]))
        return loaded[(seed, cell)]

    def own_levels(levels: Sequence[LevelResult]) -> List[LevelResult]:
        """A cell's levels without cross_noise's sublevels (model_capacity's and demo_reduction's
        default): every design but as_ran starts from them; x_noise gives the sublevels back."""
        return [dataclasses.replace(lv, sublevels=()) for lv in levels]

    def reward_dir(seed: int, design: str) -> Path:
        return args.save_rewards / f"{args.env}_{design.replace(':', '_')}_s{seed}"

    def reset_noise_scale(factor: float) -> float:
        """``factor`` x the env's own ``reset_noise_scale`` (a MuJoCo locomotion argument)."""
        probe = gym.make(args.env, **env_kwargs)
        try:
            return factor * float(probe.unwrapped._reset_noise_scale)
        finally:
            probe.close()

    level_order: Dict[Tuple[int, str], Dict[str, Any]] = {}  # what order_levels did, per crossed design

    def build_design(seed: int, design: str) -> Tuple[AIRLRun, List[LevelResult]]:
        """One design's levels, rolled out from the cell's phase-1 policies."""
        base_learner = learner_for(profile, seed)
        ctx = DegradationContext(env_id=args.env, env_kwargs=env_kwargs, airl=AIRLConfig(),
                                 rollout=base_learner.rollout, seed=seed)
        cell, kind = design.split(":")
        base, ran = phase1(seed, cell)
        if base is None:
            raise SystemExit(f"{cell} s{seed}: no base AIRL run in its checkpoint (not the fine-tune procedure)")
        levels = own_levels(ran)
        new: List[LevelResult] = []
        if kind == "as_ran":  # the cell's levels as it ran, sublevels too (to check auto_score against auto's cell)
            new = list(flatten_levels(ran))
        elif kind == "own":  # its own levels alone: a cell run with cross_noise, without its sublevels
            new = list(levels)
        elif kind in CROSS_DESIGNS:  # the sublevels cross_noise adds, from the package's own method
            crosser = get_degrader(cell, cross_noise=CROSS_EPSILONS, cross_order=CROSS_DESIGNS[kind])
            new = list(levels)
            for lv in levels:
                if lv.airl is not None:  # the random-action level is already the bad end
                    new.extend(crosser.crossed_levels(lv.spec, lv.airl, ctx))
            # x_noise_gorder: the same etas handed out in the order of the levels' mean g return; x_noise_auto:
            # that where g agrees with the levels' order by construction (the package's order_levels, its default)
            ordered, info = crosser.order_levels(new, base.reference_reward)
            new = list(ordered)
            level_order[(seed, design)] = info
        elif kind in ("wide_starts", "wide_only", "wide3_only") or WARMUP.fullmatch(kind):
            # wide_starts: the cell's data plus 15 episodes a level from 10x the env's reset noise;
            # wide_only (wide3_only: 3x): each level's episodes (as many as the cell's) all from those starts;
            # warmup<k>_only: the same, each episode started after k random actions (any env)
            warm = WARMUP.fullmatch(kind)
            steps = int(warm.group(1)) if warm else 0
            scale = None if warm else reset_noise_scale(3.0 if kind == "wide3_only" else 10.0)
            varied = {"warmup_steps": steps} if warm else {"reset_noise_scale": scale}
            kind = "wide_only" if kind == "wide3_only" or warm else kind
            n_new = 15 if kind == "wide_starts" else None
            for lv in levels:
                n = n_new or len(lv.trajectories)
                # RolloutConfig.env_kwargs / warmup_steps: the package's own ways to vary the rollouts' starts
                wctx = DegradationContext(env_id=args.env, env_kwargs=env_kwargs, airl=AIRLConfig(), seed=seed,
                                          rollout=RolloutConfig(rollouts_per_level=n,
                                                                max_episode_steps=profile.episode_steps,
                                                                env_kwargs={} if warm else {"reset_noise_scale": scale},
                                                                warmup_steps=steps))
                # wide_only: the cell's own rollout seeds, so it is the package's fit with that setting
                s = ctx.level_seed(int(lv.spec.params["index"]), salt=400 if kind == "wide_starts" else 0)
                eps = float(lv.spec.params.get("epsilon", 0.0)) if cell == "noise" else 0.0
                if lv.airl is None and cell != "noise":
                    trajs = tuple(random_episodes(wctx.rollout_env_fn(), n, seed=s,
                                                  max_episode_steps=profile.episode_steps))
                else:
                    trajs = _ROLLER.rollouts(base if cell == "noise" else lv.airl, wctx, s, epsilon=eps)
                kept = tuple(lv.trajectories) if kind == "wide_starts" else ()
                new.append(LevelResult(lv.spec, kept + trajs, None, {"from": lv.spec.eta, **varied}))
        elif kind == "rollouts20":
            rctx = DegradationContext(env_id=args.env, env_kwargs=env_kwargs, airl=AIRLConfig(), seed=seed,
                                      rollout=RolloutConfig(rollouts_per_level=20,
                                                            max_episode_steps=profile.episode_steps))
            for lv in levels:
                s = ctx.level_seed(int(lv.spec.params["index"]), salt=200)
                if lv.airl is None:
                    trajs = tuple(random_episodes(ctx.env_fn(), 20, seed=s, max_episode_steps=profile.episode_steps))
                else:
                    trajs = _ROLLER.rollouts(lv.airl, rctx, s)
                new.append(LevelResult(lv.spec, trajs, None, {"from": lv.spec.eta}))
        elif kind in ("5x20", "10x10"):
            n_lv, n_ro = (5, 20) if kind == "5x20" else (10, 10)
            rctx = DegradationContext(env_id=args.env, env_kwargs=env_kwargs, airl=AIRLConfig(), seed=seed,
                                      rollout=RolloutConfig(rollouts_per_level=n_ro,
                                                            max_episode_steps=profile.episode_steps))
            for i, eps in enumerate(np.linspace(0.0, 0.95, n_lv)):
                trajs = _ROLLER.rollouts(base, rctx, ctx.level_seed(i, salt=300 + n_lv), epsilon=float(eps))
                new.append(LevelResult(LevelSpec(eta=float(eps)), trajs, None, {"epsilon": float(eps)}))
        else:
            raise SystemExit(f"unknown design {design!r}")
        etas = [lv.spec.eta for lv in new]
        if len(set(etas)) != len(etas):
            raise SystemExit(f"{design}: two levels share an eta: {sorted(etas)}")
        return base, new

    def auto_score(design: str, base: AIRLRun, new: Sequence[LevelResult]) -> Dict[str, Any]:
        """What degrader="auto" would score this design's levels (its default criteria)."""
        sc = score_candidate(design, new, base.reference_reward, demos=demos, curve=CurveConfig())
        return {"score": sc.score, "criteria": dict(sc.criteria)}

    def fit_design(seed: int, design: str) -> Optional[Dict[str, Any]]:
        """Build one design's data from the cell's phase-1 policies, fit phases 2-3, score it."""
        cell = design.split(":")[0]
        if cells.get(cell, {}).get(str(seed), {}).get("status") != "ok":
            print(f"{args.env} s{seed} {design}: the cell is not finished; skipped", flush=True)
            return None
        base_learner = learner_for(profile, seed)
        t0 = time.perf_counter()
        base, new = build_design(seed, design)
        out = DegradationOutput(tuple(new), base.reference_reward, "the base AIRL run")
        dataset = out.dataset(design)
        t_roll = time.perf_counter() - t0
        learner = S3RRRewardLearner(seed=seed, progress=False, curve=base_learner.curve,
                                    regression=base_learner.regression)
        fit = learner.fit_reward(dataset, args.env, demos=demos, env_kwargs=env_kwargs)
        if args.save_rewards:
            fit.reward_net.save(reward_dir(seed, design))
        corr = reward_correlation(fit.reward_net, held)
        rows = level_table(out)
        cell_res = cells[cell][str(seed)]
        return {"seed": seed, "design": design, "cell": cell, "n_trajectories": len(dataset),
                "n_levels": len(rows), "episodes_played": sum(len(lv.trajectories) for lv in new),
                "curve_method": fit.curve.method,
                "held_out_pearson": corr.pearson, "held_out_spearman": corr.spearman,
                "cell_held_out_pearson": cell_res["correlation"]["held_out"]["pearson"],
                "noise_held_out_pearson": cells["noise"][str(seed)]["correlation"]["held_out"]["pearson"],
                "g_held_out_pearson": cell_res["correlation"]["g_held_out"]["pearson"],
                "spearman_eta_true_return": spearman_eta_true(rows),
                "cell_spearman_eta_true_return": cell_res["monotonic"]["spearman_eta_true_return"],
                "regression": config_to_dict(base_learner.regression), "auto_score": auto_score(design, base, new),
                "level_order": level_order.get((seed, design)),
                "rollout_s": t_roll, "wall_s": time.perf_counter() - t0, "levels": rows}

    for seed in args.seeds:
        for design in args.designs:
            if (seed, design) in done:
                continue
            row = fit_design(seed, design)
            if row is None:
                continue
            doc["fits"].append(row)
            doc["summary"] = summary(doc["fits"])
            write_doc(args.out, doc)
            rho = row["spearman_eta_true_return"]
            print(f"{args.env} s{seed} {design}: held-out r={row['held_out_pearson']:.3f} (cell "
                  f"{row['cell_held_out_pearson']:.3f}, noise {row['noise_held_out_pearson']:.3f}); rho(eta,true)="
                  f"{'n/a' if rho is None else f'{rho:.2f}'}; {row['n_trajectories']} trajectories; "
                  f"{row['wall_s']:.0f} s", flush=True)

    if args.auto_score:  # fits made before the score was recorded: rebuild their levels (same seeds) and score
        for row in doc["fits"]:
            if "auto_score" not in row and row["seed"] in args.seeds and row["design"] in args.designs:
                base, new = build_design(row["seed"], row["design"])
                if [r["true_return_mean"] for r in level_table(DegradationOutput(tuple(new), base.reference_reward, ""))] \
                        != [r["true_return_mean"] for r in row["levels"]]:
                    raise SystemExit(f"{row['design']} s{row['seed']}: the rebuilt levels differ from the stored fit's")
                row["auto_score"] = auto_score(row["design"], base, new)
                print(f"{args.env} s{row['seed']} {row['design']}: auto's score {row['auto_score']['score']:.3f}", flush=True)
                write_doc(args.out, doc)
    doc["auto"] = auto_choices(doc["fits"], cells)

    for design in args.package_fit:  # the same design through the package's own fit, phase 1 trained afresh
        cell, kind = design.split(":")
        if kind not in (*CROSS_DESIGNS, "wide_only") and not WARMUP.fullmatch(kind):
            raise SystemExit(f"--package-fit takes <cell>:x_noise[_gorder|_auto], <cell>:wide_only or "
                             f"<cell>:warmup<k>_only designs, got {design!r}")
        crossed = kind in CROSS_DESIGNS
        seed = args.seeds[0]
        key = f"{design}:s{seed}"
        if key in doc.get("package_fit", {}):
            continue
        stored = next((f for f in doc["fits"] if f["seed"] == seed and f["design"] == design), None)
        if stored is None:
            raise SystemExit(f"--package-fit {design}: fit the design for seed {seed} first")
        t0 = time.perf_counter()
        kwargs = dict(profile.degrader_kwargs.get(cell, {}))
        learner = learner_for(profile, seed)
        kwargs["cross_noise"] = crossed  # the other designs vary a cell's own levels
        if crossed:
            kwargs["cross_order"] = CROSS_DESIGNS[kind]  # the design's order of the crossed levels
        if WARMUP.fullmatch(kind):  # every rollout after k random actions, through RolloutConfig.warmup_steps
            learner.rollout = learner.rollout.replace(warmup_steps=int(WARMUP.fullmatch(kind).group(1)))
        elif not crossed:  # the rollouts from 10x the env's reset noise, through RolloutConfig.env_kwargs
            scale = reset_noise_scale(10.0)
            learner.rollout = learner.rollout.replace(env_kwargs={"reset_noise_scale": scale})
        result = learner.fit(demos, args.env, degrader=get_degrader(cell, **kwargs), env_kwargs=env_kwargs)
        corr = reward_correlation(result.reward_net, held)
        cell_run = read_run(Path(cells[cell][str(seed)]["run_dir"])).dataset()
        plain = {round(lv.eta, 9) for lv in cell_run}
        mine = [d for d in result.dataset if round(d.eta, 9) in plain]  # the formula's eta: x_noise only
        same_plain = None if kind != "x_noise" else len(mine) == len(cell_run) and all(
            np.array_equal(a.trajectory.obs, b.trajectory.obs) for a, b in zip(mine, cell_run))
        doc.setdefault("package_fit", {})[key] = {
            "held_out_pearson": corr.pearson, "design_held_out_pearson": stored["held_out_pearson"],
            "same_as_design": corr.pearson == stored["held_out_pearson"],
            "plain_levels_equal_the_cells": same_plain, "n_levels": len(result.dataset.levels),
            "wall_s": time.perf_counter() - t0, "timings": result.diagnostics.get("timings"),
        }
        print(f"{args.env} s{seed} {design} through S3RRRewardLearner.fit: held-out r={corr.pearson:.6f} "
              f"(the design's {stored['held_out_pearson']:.6f}); plain levels as the cell's: {same_plain}; "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        write_doc(args.out, doc)

    if args.policy:
        th.set_num_threads(1)  # as the protocol's workers train Table 2 (one torch thread each)
        doc.setdefault("policy", {})
        for design in args.policy:
            rows = [f for f in doc["fits"] if f["design"] == design]
            if not rows or design in doc["policy"]:
                continue
            best = max(rows, key=lambda f: f["held_out_pearson"])
            if not reward_dir(best["seed"], design).is_dir():  # fitted before --save-rewards: fit it again
                again = fit_design(best["seed"], design)
                if again is None or again["held_out_pearson"] != best["held_out_pearson"]:
                    raise SystemExit(f"{design} s{best['seed']}: the refit does not reproduce the stored fit "
                                     f"({None if again is None else again['held_out_pearson']} != "
                                     f"{best['held_out_pearson']}); run its fit again without --resume")
            rec = policy_on_reward(profile, args.env, best["seed"], design, reward_dir(best["seed"], design),
                                   env_res["demos"])
            rec["true_reward_ppo"] = env_res["held_out"]["true_reward_ppo_eval"]["mean"]
            rec["cell_policy"] = env_res.get("policy", {}).get(design.split(":")[0], {}).get("eval_true_return_mean")
            doc["policy"][design] = rec
            print(f"{args.env} {design} (seed {best['seed']}): PPO {rec['steps']} steps -> true return "
                  f"{rec['eval_true_return_mean']:.0f} ({rec['pct_of_demo_best']:.0f}% of the demos' best; the cell's "
                  f"own reward {rec['cell_policy']}; {rec['wall_s']:.0f} s)", flush=True)
            write_doc(args.out, doc)
    doc["summary"] = summary(doc["fits"])
    doc["finished"] = time.strftime("%F %T")
    write_doc(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
