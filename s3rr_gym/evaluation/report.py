"""The run folder's ``report.json`` and plots: what a fit did, readable without code.

:meth:`S3RRResult.save` writes the artifacts (``reward/``, ``dataset.npz``,
``curve.json``, ``diagnostics.json``) and then calls :func:`write_report`, which adds

* ``report.json``: env, degrader, seed, per-level returns (reference, true and
  learned), the curve fit and whether it is degenerate, correlations of the learned
  return with the true return on the data the reward was fitted on (optimistic: say
  so when quoting it) and, when given, on the demos, timings, and the file list;
* ``plots/degradation_curve.png`` and ``plots/return_scatter.png`` (learned vs true
  return; needs matplotlib, skipped with a warning without it).

Example (a fit of seconds, :meth:`~s3rr_gym.learner.S3RRRewardLearner.tiny`, on random
Pendulum-v1 episodes as demos):
    >>> import gymnasium as gym
    >>> from s3rr_gym.learner import S3RRRewardLearner
    >>> from s3rr_gym.phase1.rollouts import random_episodes
    >>> demos = random_episodes(lambda: gym.make("Pendulum-v1"), 3, seed=1)
    >>> result = S3RRRewardLearner.tiny(seed=1).fit(demos, "Pendulum-v1", degrader="noise")
    >>> path = result.save("runs/x")  # report.json and plots/ included
    >>> -1.0 <= read_report(path)["correlation"]["degradation_data"]["pearson"] <= 1.0
    True
    >>> read_report("no/such/run")  # a folder without a report
    {}
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Protocol, Sequence, Union

import numpy as np

from s3rr_gym._util import jsonable, package_version
from s3rr_gym.config import config_to_dict
from s3rr_gym.degraders.base import Degrader
from s3rr_gym.errors import S3RRError
from s3rr_gym.evaluation.correlation import reward_correlation
from s3rr_gym.evaluation.plots import plot_degradation_curve, plot_return_scatter
from s3rr_gym.logs import get_logger
from s3rr_gym.phase1.dataset import DegradationDataset
from s3rr_gym.phase1.levels import DegradationOutput
from s3rr_gym.phase2.curve import SigmoidCurve
from s3rr_gym.phase3.regression import RegressionResult
from s3rr_gym.reward import LearnedReward

log = get_logger("report")

REPORT_FILE = "report.json"
PLOTS_DIR = "plots"
CURVE_PLOT = "degradation_curve.png"
SCATTER_PLOT = "return_scatter.png"


class FitResult(Protocol):
    """What a report reads from a fit (an :class:`~s3rr_gym.S3RRResult`)."""

    reward_net: LearnedReward
    dataset: DegradationDataset
    curve: SigmoidCurve
    diagnostics: Mapping[str, Any]


def fit_diagnostics(
    *,
    env_id: str,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    degrader: Degrader,
    output: DegradationOutput,
    curve: SigmoidCurve,
    regression: RegressionResult,
    seed: int,
    timings: Mapping[str, float],
    configs: Mapping[str, Any],
) -> Dict[str, Any]:
    """The ``diagnostics`` of a fit: what ran, how long each phase took, per-level
    returns, the curve's fit quality (``curve``: its ``method``, r², RMSE, Spearman ρ of
    the level means and whether they are monotone), ``degrader_selection`` (what
    ``degrader="auto"`` decided, else ``None``), the regression's statistics and the
    settings (``configs``: phase name -> its config dataclass)."""
    return {
        "env_id": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "degrader": degrader.name,
        "degrader_config": degrader.config(),
        "reference_reward": output.reference_source,
        "seed": seed,
        "timings": dict(timings),
        "shared_airl": dict(output.shared_stats),
        "execution": dict(output.run_info),
        "levels": output.level_diagnostics(degrader.name),
        "curve": {
            "method": curve.method, "degenerate": curve.degenerate, "reason": curve.reason,
            "rmse": curve.rmse, "r2": curve.r2, "spearman": curve.spearman, "monotone": curve.monotone,
        },
        # degrader="auto": the candidates' scores and the chosen one (None for other degraders)
        "degrader_selection": dict(output.shared_stats).get("auto"),
        "regression": {
            "members": list(regression.members), "wall_s": regression.wall_s,
            "gflops_per_s": regression.gflops_per_s,
        },
        "config": {name: config_to_dict(cfg) for name, cfg in configs.items()},
    }


def _corr(reward: Any, trajs: Sequence[Any], note: str) -> Optional[Dict[str, Any]]:
    try:
        c = reward_correlation(reward, trajs)
    except S3RRError as exc:  # too few trajectories, no rewards: report why
        return {"pearson": None, "spearman": None, "n": len(trajs), "note": f"not computed: {exc}"}
    return {"pearson": c.pearson, "spearman": c.spearman, "n": c.n, "note": note}


def build_report(result: FitResult, *, demos: Optional[Sequence[Any]] = None,
                 extra: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """The content of ``report.json`` for an :class:`~s3rr_gym.S3RRResult`."""
    diag = dict(result.diagnostics or {})
    reward, dataset = result.reward_net, result.dataset
    trajs = [d.trajectory for d in dataset]
    learned = np.array([reward.trajectory_return(t) for t in trajs], dtype=np.float64)
    etas = np.array([d.eta for d in dataset], dtype=np.float64)
    ref = np.array([d.reference_return for d in dataset], dtype=np.float64)
    true = np.array([d.true_return for d in dataset], dtype=np.float64)
    levels = []
    for e in dataset.levels:
        m = etas == e
        levels.append({
            "eta": e, "n": int(m.sum()), "reference_return_mean": float(ref[m].mean()),
            "true_return_mean": float(true[m].mean()), "learned_return_mean": float(learned[m].mean()),
        })
    ref_vs_true = None
    if len(true) >= 2 and np.ptp(true) > 0 and np.ptp(ref) > 0:
        ref_vs_true = float(np.corrcoef(ref, true)[0, 1])
    curve = result.curve
    report: Dict[str, Any] = {
        "package_version": package_version(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "env_id": diag.get("env_id", reward.env_id),
        "degrader": diag.get("degrader"),
        "degrader_config": diag.get("degrader_config"),
        "seed": diag.get("seed"),
        "reference_reward": diag.get("reference_reward"),
        "n_trajectories": len(dataset),
        "levels": levels,
        "curve": {
            "x0": curve.x0, "y0": curve.y0, "c": curve.c, "k": curve.k, "r2": curve.r2,
            "rmse": curve.rmse, "degenerate": curve.degenerate, "reason": curve.reason,
            "fallback": curve.fallback,
        },
        "correlation": {
            "degradation_data": _corr(
                reward, trajs,
                "learned vs true return on the degradation data the reward was fitted on "
                "(optimistic; use `s3rr-gym evaluate --trajectories` for held-out data)",
            ),
            "reference_vs_true_pearson": ref_vs_true,
        },
        "timings": diag.get("timings"),
        "reward": {
            "ensemble_size": reward.ensemble_size, "hidden_sizes": list(reward.hidden_sizes),
            "use_actions": reward.use_actions,
            "negative_slope": getattr(reward, "negative_slope", 0.0),
        },
    }
    if demos is not None:
        demo_list = list(demos)
        with_rews = [t for t in demo_list if getattr(t, "rews", None) is not None]
        returns = [float(np.sum(t.rews)) for t in with_rews]
        report["demos"] = {
            "n": len(demo_list),
            "true_return_mean": float(np.mean(returns)) if returns else None,
            "true_return_max": float(np.max(returns)) if returns else None,
        }
        if len(with_rews) >= 2:
            report["correlation"]["demos"] = _corr(reward, with_rews, "learned vs true return on the demos")
    if extra:
        report.update(dict(extra))
    return report


def write_plots(
    result: FitResult, folder: Union[str, Path], *, demos: Optional[Sequence[Any]] = None
) -> Dict[str, str]:
    """Write the degradation curve and the return scatter into ``folder/plots``.

    Returns ``{name: relative path}`` of what was written; empty (with a warning in
    the log) when matplotlib is missing or a plot cannot be drawn.
    """
    folder = Path(folder)
    out: Dict[str, str] = {}
    diag = result.diagnostics or {}
    name = f"{diag.get('env_id', '')} · {diag.get('degrader', '')}".strip(" ·")
    jobs = [
        ("degradation_curve", CURVE_PLOT,
         lambda p: plot_degradation_curve(result.dataset, result.curve, p,
                                          title=f"Degradation curve: {name}")),
        ("return_scatter", SCATTER_PLOT,
         lambda p: plot_return_scatter(
             result.reward_net, p, dataset=result.dataset,
             demos=[t for t in (demos or []) if getattr(t, "rews", None) is not None] or None,
             title=f"Learned vs true return: {name}")),
    ]
    for key, file, draw in jobs:
        try:
            draw(folder / PLOTS_DIR / file)
        except ImportError as exc:
            log.warning("no plots: %s", exc)
            return out
        except Exception as exc:  # a plot must never lose a finished fit
            log.warning("could not draw %s: %s: %s", file, type(exc).__name__, exc)
            continue
        out[key] = f"{PLOTS_DIR}/{file}"
    return out


def write_report(result: FitResult, folder: Union[str, Path], *, demos: Optional[Sequence[Any]] = None,
                 extra: Optional[Mapping[str, Any]] = None, plots: bool = True) -> Path:
    """Write ``report.json`` (and the plots) into a saved run folder; returns its path."""
    folder = Path(folder)
    report = build_report(result, demos=demos, extra=extra)
    files = {name: name for name in ("reward", "dataset.npz", "curve.json", "diagnostics.json")
             if (folder / name).exists()}
    files.update(write_plots(result, folder, demos=demos) if plots else {})
    report["files"] = files
    path = folder / REPORT_FILE
    path.write_text(json.dumps(jsonable(report), indent=2))
    return path


def read_report(folder: Union[str, Path]) -> Dict[str, Any]:
    """``report.json`` of a run folder (empty dict when absent or unreadable)."""
    path = Path(folder) / REPORT_FILE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
