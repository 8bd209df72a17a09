"""Stage 2, one Table-1 cell (degrader × seed: a fit and its correlations), and stage 3,
a Table-2 policy trained on a cell's learned reward."""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from scipy import stats

from benchmarks.paper_protocol.data import load_heldout, load_trajectories
from benchmarks.paper_protocol.profiles import (
    AUTO_CANDIDATE_CELLS,
    CELL_TITLES,
    ENV_SPECS,
    METHODS,
    Profile,
    env_kwargs_for,
)
from s3rr_gym import AIRLConfig, PPOConfig, RegressionConfig, RolloutConfig, S3RRRewardLearner
from s3rr_gym._util import jsonable
from s3rr_gym.agents import evaluate_agent, plain_hyperparams, train_on_reward, train_ppo
from s3rr_gym.config import config_to_dict
from s3rr_gym.degraders import get
from s3rr_gym.errors import CheckpointMismatchError
from s3rr_gym.evaluation import reward_correlation
from s3rr_gym.evaluation.plots import plot_degradation_curve, plot_return_scatter
from s3rr_gym.run_folder import open_reward


# -- stage 2 -----------------------------------------------------------------------------------
def degrader_for(cell: str, env_id: str, profile: Profile, available: Sequence[str]) -> Tuple[Optional[str], Dict[str, Any], str]:
    """(registry name, kwargs, reason-if-unavailable) of a cell.

    ``auto``'s kwargs are ``{"candidates": [{"cell", "degrader", "kwargs"}, ...]}``: its
    candidates built exactly as their own cells (so their phase-1 checkpoints match)."""
    if cell == "auto":
        if "auto" not in available:
            return None, {}, f"degrader 'auto' is not registered (available: {', '.join(available)})"
        cands = []
        for c in AUTO_CANDIDATE_CELLS:
            name, kwargs, why = degrader_for(c, env_id, profile, available)
            if name is None:
                return None, {}, f"auto's candidate {c}: {why}"
            cands.append({"cell": c, "degrader": name, "kwargs": kwargs})
        return "auto", {"candidates": cands, **profile.degrader_kwargs.get(cell, {})}, ""
    name = "noise" if cell.startswith("noise") else cell
    if cell == "weight_sparsity_shared":
        name = "weight_sparsity"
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
    if cell == "weight_sparsity_shared":
        params = inspect.signature(type(get(name))).parameters
        if "shared_discriminator" not in params:
            return None, {}, "WeightSparsityDegrader has no shared_discriminator option yet"
        kwargs["shared_discriminator"] = True
    if cell == "model_capacity" and "layers" in profile.degrader_kwargs.get(cell, {}):
        # the paper's layer schedule: its width per env (4 HalfCheetah, 8 Ant); the
        # package's default width schedule is the same for every env
        kwargs["width"] = ENV_SPECS[env_id].model_capacity_width
    kwargs.update(profile.degrader_kwargs.get(cell, {}))
    return name, kwargs, ""


def build_degrader(name: str, kwargs: Mapping[str, Any]):
    """The degrader of a cell from :func:`degrader_for`'s (name, kwargs)."""
    if name == "auto":
        kwargs = dict(kwargs)
        cands = [get(c["degrader"], **c["kwargs"]) for c in kwargs.pop("candidates")]
        return get("auto", candidates=cands, **kwargs)
    return get(name, **kwargs)


def _auto_checkpoints(root: Path, candidates: Mapping[str, str]) -> None:
    """A fresh phase-1 folder for ``auto`` whose ``<source>`` entries link to the
    candidate cells' own checkpoint folders (AutoDegrader runs each candidate in
    ``checkpoint_dir/<source>``), so a matching fingerprint reuses their runs."""
    if root.is_symlink() or root.is_file():
        root.unlink()
    elif root.exists():
        shutil.rmtree(root)
    root.mkdir(parents=True)
    for source, path in candidates.items():
        if path and Path(path).is_dir():
            os.symlink(os.path.abspath(path), root / source, target_is_directory=True)


def _candidate_reuse(diag: Mapping[str, Any], linked: Mapping[str, str], note: str) -> Dict[str, Any]:
    """Per candidate: did ``auto`` reuse the standalone cell's phase-1 units?"""
    info = ((diag.get("execution") or {}).get("candidates")) or {}
    out: Dict[str, Any] = {}
    for source, run in info.items():
        reused, ran = list(run.get("reused") or []), list(run.get("ran") or [])
        out[source] = {
            "linked_to": linked.get(source), "units_reused": len(reused), "units_ran": len(ran),
            "reused_all": bool(reused) and not ran,
        }
    return {"candidates": out, "note": note,
            "all_reused": bool(out) and all(v["reused_all"] for v in out.values())}


def fit_config(profile: Profile, seed: int) -> Dict[str, Any]:
    """Phases 2 and 3's settings of a cell as the package resolves them today (a changed
    package default reruns the cell on ``--resume``)."""
    learner = learner_for(profile, seed)
    return jsonable({"curve": config_to_dict(learner.curve), "regression": config_to_dict(learner.regression)})


def learner_for(profile: Profile, seed: int):
    airl = dict(profile.airl)
    ppo = PPOConfig(**airl.pop("ppo", {}))
    return S3RRRewardLearner(
        seed=seed, progress=False,
        airl=AIRLConfig(ppo=ppo, **airl),
        rollout=RolloutConfig(rollouts_per_level=profile.rollouts_per_level, max_episode_steps=profile.episode_steps),
        regression=RegressionConfig(**profile.regression),
    )


def fitted_profile(profile: Profile, budgets: Optional[Mapping[str, Any]]) -> Profile:
    """``profile`` with the phase-3 ``regression`` a results folder's cells were fitted with
    (``budgets``: its results.json's ``budgets``; the profile's own when they record none).
    A folder keeps the budgets it ran with, so refitting its cells lays changes over those
    and not over whatever the profile says today."""
    if not budgets or "regression" not in budgets:
        return profile
    return dataclasses.replace(profile, regression=dict(budgets["regression"]))


def _spearman(x: Sequence[float], y: Sequence[float]) -> Optional[float]:
    if len(x) < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(stats.spearmanr(x, y)[0])


def stage_cell(task: Mapping[str, Any]) -> Dict[str, Any]:
    profile = Profile(**task["profile"])
    env_id, cell, seed = task["env_id"], task["cell"], int(task["seed"])
    started = time.perf_counter()
    demos, _ = load_trajectories(Path(task["demos_path"]))
    held, held_labels = load_heldout(task)
    env_kwargs = env_kwargs_for(env_id, profile)
    ckpt = task.get("checkpoint_dir")
    if ckpt and task.get("fresh") and task["degrader"] != "auto" and Path(ckpt).exists():
        shutil.rmtree(ckpt)  # not --resume: this run's phase 1 starts from nothing
    reuse = None

    def fit():
        degrader = build_degrader(task["degrader"], task["degrader_kwargs"])
        return learner_for(profile, seed).fit(demos, env_id, degrader=degrader, env_kwargs=env_kwargs,
                                              checkpoint_dir=ckpt)

    if task["degrader"] == "auto" and ckpt:
        linked = dict(task.get("candidate_checkpoints") or {})
        _auto_checkpoints(Path(ckpt), linked)
        try:
            result = fit()
            note = "candidates' phase-1 runs taken from their own cells' checkpoints"
        except CheckpointMismatchError as exc:  # their fingerprints differ: train the candidates afresh
            _auto_checkpoints(Path(ckpt), {})
            note = f"could not reuse the candidate cells' runs ({exc}); trained them again"
            result = fit()
        reuse = _candidate_reuse(result.diagnostics, linked, note)
    else:
        try:
            result = fit()
        except CheckpointMismatchError as exc:  # the protocol's own cache, of other settings: start it over
            print(f"  [{env_id} {cell} s{seed}] phase-1 checkpoint of other settings replaced ({str(exc)[:160]}...)",
                  flush=True)
            shutil.rmtree(ckpt)
            result = fit()
    run_dir = Path(task["run_dir"])
    result.save(run_dir, overwrite=True)  # the protocol's own folder: a rerun replaces it whole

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
    # cross_noise's sublevels carry crossed_from_eta (a noise level's params hold an epsilon too)
    # the eta each level had before cross_order handed them out again by g (absent: it kept its own)
    built = [(lv.get("stats") or {}).get("eta_by_construction", lv["eta"]) for lv in levels]
    own = [(eta, lv) for eta, lv in zip(built, levels) if "crossed_from_eta" not in (lv.get("stats") or {})]
    diag = result.diagnostics
    return {
        "kind": "cell", "status": "ok", "env_id": env_id, "cell": cell, "seed": seed,
        "degrader": diag.get("degrader"), "degrader_config": diag.get("degrader_config"),
        "fit_config": fit_config(profile, seed),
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
            # the degrader's own levels alone, without cross_noise's sublevels (equal to the above when off)
            "spearman_eta_true_return_own": _spearman(
                [eta for eta, _ in own], [lv["true_return_mean"] for _, lv in own]),
            # every level at the eta it was built with (cross_order="formula"; equal to the first when unmoved)
            "spearman_eta_true_return_construction": _spearman(built, [lv["true_return_mean"] for lv in levels]),
        },
        "level_order": (diag.get("execution") or {}).get("level_order"),
        "curve": {**dict(diag.get("curve") or {}),
                  **{k: getattr(result.curve, k) for k in ("method", "spearman", "monotone") if hasattr(result.curve, k)}},
        "timings": diag.get("timings"), "regression": diag.get("regression"),
        "shared_airl": diag.get("shared_airl"),
        "auto": (diag.get("shared_airl") or {}).get("auto"), "auto_reuse": reuse,
        "phase1_checkpoint": ckpt,
        "run_dir": str(run_dir),
        "figures": {"scatter": str(scatter), "curve": str(curve_png)},
        "wall_s": time.perf_counter() - started,
    }


# -- stage 3 -----------------------------------------------------------------------------------
def stage_policy(task: Mapping[str, Any]) -> Dict[str, Any]:
    """PPO (rl-zoo settings or the profile's ``ppo`` for the env, + VecNormalize) or SAC on a cell's learned reward; its true
    return over ``policy_eval_episodes`` against the demos'."""
    profile = Profile(**task["profile"])
    env_id, seed = task["env_id"], int(task["seed"])
    started = time.perf_counter()
    reward = open_reward(task["run_dir"])[0] if task.get("run_dir") else None  # None: the env's true reward
    kwargs = env_kwargs_for(env_id, profile)
    steps = int(profile.policy_steps[env_id])
    if reward is None and profile.policy_algo != "ppo":
        raise ValueError("a true-reward baseline (no run_dir) is PPO only")
    if profile.policy_algo == "ppo":
        hp = profile.ppo_for(env_id)
        ppo = {"seed": seed, "env_kwargs": kwargs, "hyperparams": hp, "n_envs": int((hp or {}).get("n_envs", 1))}
        agent = (train_on_reward(reward, env_id, steps, algo="ppo", **ppo) if reward is not None
                 else train_ppo(env_id, steps, label=f"{env_id} true-reward baseline", **ppo))
        settings = {"algo": "ppo", **plain_hyperparams(agent.hyperparams), "vecnormalize": "obs+reward"}
    elif profile.policy_algo == "sac":
        hp = {**dict(ENV_SPECS[env_id].sac_kwargs), "policy_kwargs": {"net_arch": [256, 256]},
              "learning_starts": min(10_000, steps // 10)}
        agent = train_on_reward(reward, env_id, steps, algo="sac", seed=seed, env_kwargs=kwargs, hyperparams=hp,
                                normalize_reward=True)
        settings = {"algo": "sac", **plain_hyperparams(agent.hyperparams), "reward_normalised": True}
    else:
        raise ValueError(f"policy_algo must be 'ppo' or 'sac', got {profile.policy_algo!r}")
    # Monitor sits inside the learned-reward wrapper: its episode returns are the true ones
    train_true = [float(ep["r"]) for ep in agent.model.ep_info_buffer]
    cap = {"max_episode_steps": profile.episode_steps} if profile.episode_steps else {}
    ev = evaluate_agent(agent, env_id, n_episodes=profile.policy_eval_episodes, seed=6_000_000,
                        env_kwargs={**kwargs, **cap}, deterministic=True)
    returns = [e["true_return"] for e in ev["episodes"]]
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


# -- choosing cells ----------------------------------------------------------------------------
#: AIRL runs of each cell's phase 1 (noise: one shared run; the others one a level);
#: ``auto`` reuses its candidates' runs.
# The S3RR cells run the fine-tune procedure: a base run plus 5 levels of a quarter run each
# (Degrader.airl_cost); weight_sparsity_shared keeps the paper's procedure.
AIRL_RUNS = {"weight_sparsity": 2.25, "weight_sparsity_shared": 5, "model_capacity": 2.25, "demo_reduction": 2.25,
             "noise_noisy_airl": 1, "noise": 1, "auto": 0}


def expected_cost(cell: str) -> float:
    """Rough relative cost (AIRL runs) for longest-first scheduling."""
    return {"weight_sparsity": 2.6, "weight_sparsity_shared": 5.0, "model_capacity": 2.6, "demo_reduction": 2.6,
            "noise_noisy_airl": 1.6, "noise": 1.5, "auto": 0.5}.get(cell, 3.0)


def _stats(values: Sequence[Optional[float]]) -> Tuple[Optional[float], Optional[float], int]:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return None, None, 0
    return float(np.mean(v)), (float(np.std(v, ddof=1)) if len(v) > 1 else None), len(v)


def best_cells(env_res: Mapping[str, Any], k: Any, among: Sequence[str] = METHODS) -> List[Tuple[str, int, float]]:
    """(cell, best seed, its held-out r) for the ``k`` cells of best mean held-out r,
    among ``among`` (default the five methods: ``auto`` in select mode keeps one of its
    candidates' data and so, up to the regression's determinism, its reward)."""
    ranked = []
    for cell, seeds in env_res.get("cells", {}).items():
        if cell not in among:
            continue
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
