"""Refit phases 2 and 3 of finished protocol cells with other settings, phase 1 reused.

A protocol cell keeps its phase-1 checkpoint (``runs/protocol/<profile>/<env>/phase1/
s<seed>/<cell>``: the AIRL runs and every level's rollouts). Phases 2 and 3 are not part of
its fingerprint, so a fit with other ``RegressionConfig`` settings reuses phase 1 and takes
seconds. This script does that for each (env, cell, seed, variant) and scores the new
reward on the cell's held-out set, so phase-3 settings can be compared on the exact data
of a protocol run::

    python benchmarks/refit_phase3.py --profile standard --envs HalfCheetah-v4 Ant-v4 \\
        --cells noise noise_noisy_airl --seeds 0 1 \\
        --variants '{"standardised": {"normalize_inputs": true}, "raw": {"normalize_inputs": false}}' \\
        --out benchmarks/results/refit_phase3.json

A variant is a mapping of ``RegressionConfig`` fields laid over the regression settings the
cells were fitted with (the results folder's recorded budgets; the JSON's ``base_regression``); its key ``"curve"`` (a mapping of ``CurveConfig``
fields) changes phase 2 too, e.g. ``{"linear": {"curve": {"method": "linear"}}}``, and its key
``"degrader"`` (keyword arguments laid over the cell's degrader's) changes what runs after
phase 1, e.g. ``{"formula": {"degrader": {"cross_order": "formula"}}}``. Every row also says
whether the reward ranks the held-out trajectories that beat the demos' best above the demos
(``past_demos``, as ``reward_probe.py``); ``--save-runs DIR`` keeps each refit's run folder
(``DIR/<env>/<cell>/s<seed>/<variant>``) for ``table2_seed.py --reward-dir``. ``--random-level`` also refits every cell with what
``random_level=True`` adds to a multi-run degrader: the cell's levels squeezed to η × 0.8
and a level of uniform-random actions at η = 1 (``rollouts_per_level`` episodes), then
phases 2–3 on that dataset (variant name suffixed ``+random_level``)::

    python benchmarks/refit_phase3.py --envs HalfCheetah-v4 Ant-v4 \
        --cells weight_sparsity model_capacity demo_reduction \
        --variants '{"raw": {}}' --random-level --out benchmarks/results/refit_random_level.json
 The JSON is rewritten after every fit. The run
folders and caches are not committed: this runs where the protocol ran.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine_info, portable, write_doc  # noqa: E402
from benchmarks.paper_protocol.cells import build_degrader, fitted_profile, learner_for  # noqa: E402
from benchmarks.paper_protocol.data import load_heldout, load_trajectories  # noqa: E402
from benchmarks.paper_protocol.finished import past_demos  # noqa: E402
from benchmarks.paper_protocol.profiles import PROFILES, env_kwargs_for  # noqa: E402
from benchmarks.paper_protocol.runner import Protocol  # noqa: E402
from s3rr_gym import RegressionConfig, S3RRRewardLearner  # noqa: E402
from s3rr_gym._util import jsonable  # noqa: E402
from s3rr_gym.config import config_to_dict  # noqa: E402
from s3rr_gym.evaluation import reward_correlation  # noqa: E402


def with_random_level(result: Any, learner: S3RRRewardLearner, env_id: str, env_kwargs: Dict[str, Any],
                      demos: Sequence[Any], seed: int):
    """Phases 2-3 on ``result``'s dataset with its levels at η × 0.8 and uniform-random
    rollouts at η = 1, as ``random_level=True`` lays them out; (reward, curve)."""
    import gymnasium as gym

    from s3rr_gym import DegradationDataset, DegradedTrajectory
    from s3rr_gym.degraders.multi_run import RANDOM_LEVEL_SQUEEZE
    from s3rr_gym.phase1.rollouts import random_episodes

    rand = random_episodes(lambda: gym.make(env_id, **env_kwargs), learner.rollout.rollouts_per_level,
                           seed=seed + 7_000_000, max_episode_steps=learner.rollout.max_episode_steps)
    g = result.reference_reward
    items = [DegradedTrajectory(eta=d.eta * RANDOM_LEVEL_SQUEEZE, trajectory=d.trajectory,
                                reference_return=d.reference_return, source=d.source) for d in result.dataset]
    items += [DegradedTrajectory(eta=1.0, trajectory=t, reference_return=float(g.trajectory_return(t)), source="random")
              for t in rand]
    fit = learner.fit_reward(DegradationDataset(items), env_id, demos=demos, env_kwargs=env_kwargs)
    return fit.reward_net, fit.curve


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="standard", choices=sorted(PROFILES))
    ap.add_argument("--envs", nargs="+", required=True)
    ap.add_argument("--cells", nargs="+", required=True)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--variants", required=True, help="JSON {name: {RegressionConfig field: value}}")
    ap.add_argument("--results", help="the protocol's results folder (default benchmarks/results/<profile>)")
    ap.add_argument("--runs", help="its run folders (default runs/protocol/<profile>)")
    ap.add_argument("--cache", help="its demo cache (default runs/protocol-cache)")
    ap.add_argument("--random-level", action="store_true",
                    help="also refit with a uniform-random level at eta = 1 (random_level=True's data)")
    ap.add_argument("--save-runs", type=Path, help="keep each refit's run folder under this folder")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    profile = PROFILES[args.profile]
    variants: Dict[str, Dict[str, Any]] = json.loads(args.variants)
    proto = Protocol(profile, argparse.Namespace(out=args.results, runs=args.runs, cache=args.cache))
    recorded = json.loads((proto.out / "results.json").read_text())
    cells = recorded["cells"]
    fitted = fitted_profile(profile, recorded.get("budgets"))  # the settings its cells ran with
    doc: Dict[str, Any] = {
        "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]),
        "profile": args.profile, "variants": variants,
        "base_regression": jsonable(config_to_dict(learner_for(fitted, 0).regression)),
        "machine": machine_info(), "fits": [],
        "started": time.strftime("%F %T"),
    }
    for env_id, cell, seed in itertools.product(args.envs, args.cells, args.seeds):
        spec = cells.get(cell, {}).get(env_id)
        ckpt = Path(proto.cell_paths(env_id, cell, seed)["checkpoint_dir"])
        if spec is None or not ckpt.exists():
            print(f"{env_id} {cell} s{seed}: no such cell or checkpoint; skipped", flush=True)
            continue
        paths = proto.stage1_paths(env_id)
        demos, _ = load_trajectories(Path(paths["demos_path"]))
        held, _ = load_heldout(paths)
        base = learner_for(fitted, seed)
        # the phase-3 settings this cell was fitted with, where it recorded them (a partial
        # --resume can leave a folder's cells at other settings than its budgets)
        ran = recorded["envs"].get(env_id, {}).get("cells", {}).get(cell, {}).get(str(seed), {}).get("fit_config", {})
        base_regression = RegressionConfig(**ran["regression"]) if ran.get("regression") else base.regression
        for name, changes in variants.items():
            changes = dict(changes)
            curve_changes = changes.pop("curve", {})
            degrader_changes = changes.pop("degrader", {})
            regression = RegressionConfig(**{**config_to_dict(base_regression), **changes})
            curve = base.curve.replace(**curve_changes) if curve_changes else base.curve
            learner = S3RRRewardLearner(seed=seed, progress=False, airl=base.airl, rollout=base.rollout,
                                        curve=curve, regression=regression)
            t0 = time.perf_counter()
            result = learner.fit(demos, env_id, degrader=build_degrader(spec["degrader"], {**spec["kwargs"], **degrader_changes}),
                                 env_kwargs=env_kwargs_for(env_id, profile), checkpoint_dir=ckpt)
            corr = reward_correlation(result.reward_net, held)
            g = reward_correlation(result.reference_reward, held)
            row = {"env_id": env_id, "cell": cell, "seed": seed, "variant": name,
                   "base_regression": jsonable(config_to_dict(base_regression)),
                   "changes": {**changes, **({"curve": curve_changes} if curve_changes else {}),
                               **({"degrader": degrader_changes} if degrader_changes else {})},
                   "curve_method": result.curve.method,
                   "held_out_pearson": corr.pearson, "held_out_spearman": corr.spearman,
                   "g_held_out_pearson": g.pearson, "past_demos": past_demos(result.reward_net, demos, held),
                   "level_order": result.diagnostics.get("execution", {}).get("level_order"),
                   "wall_s": time.perf_counter() - t0}
            if args.save_runs:
                run_dir = args.save_runs / env_id / cell / f"s{seed}" / name
                result.save(run_dir, overwrite=True)
                row["run_dir"] = portable(str(run_dir))
            doc["fits"].append(row)
            print(f"{env_id} {cell} s{seed} {name}: held-out r={corr.pearson:.3f} rho={corr.spearman:.3f} "
                  f"(g {g.pearson:.3f}; past the demos {row['past_demos']['faster_share_above_demos']}; "
                  f"{row['wall_s']:.0f} s)", flush=True)
            write_doc(args.out, doc)
            if args.random_level:
                t0 = time.perf_counter()
                reward, curve = with_random_level(result, learner, env_id, env_kwargs_for(env_id, profile), demos, seed)
                rc = reward_correlation(reward, held)
                row = {**row, "variant": f"{name}+random_level", "held_out_pearson": rc.pearson,
                       "held_out_spearman": rc.spearman, "curve": curve.method, "wall_s": time.perf_counter() - t0}
                doc["fits"].append(row)
                print(f"{env_id} {cell} s{seed} {name}+random_level: held-out r={rc.pearson:.3f} "
                      f"rho={rc.spearman:.3f} ({curve.method} curve)", flush=True)
                write_doc(args.out, doc)
    doc["finished"] = time.strftime("%F %T")
    write_doc(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
