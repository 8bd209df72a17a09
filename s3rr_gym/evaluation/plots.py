"""PNG plots of a fit: the S3RR paper's Figure 2 scatter and the degradation curve.

Needs matplotlib (``pip install 's3rr-gym[plots]'``). Figures are drawn on
``matplotlib.figure.Figure`` objects with the Agg canvas, never through ``pyplot``, so
plotting neither needs a display nor touches pyplot's global state or backend.

With ``result`` of :meth:`s3rr_gym.S3RRRewardLearner.fit`, the two figures are
``plot_return_scatter(result.reward_net, "scatter.png", demos=demos,
dataset=result.dataset, held_out=held_out)`` and ``plot_degradation_curve(result.dataset,
result.curve, "curve.png")``; each function carries a small runnable example.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np

from s3rr_gym.errors import EvaluationError
from s3rr_gym.evaluation.correlation import RewardLike, affine_to_range, reward_correlation

PathLike = Union[str, os.PathLike]

#: Colours of the scatter's groups (the paper: red demos, blue degradation data, green
#: unseen "test" trajectories).
DEMO_COLOR = "#d62728"
DATASET_COLOR = "#1f77b4"
HELD_OUT_COLOR = "#2ca02c"
#: Colours of the degradation curve: reference-reward returns, the fit, true returns.
REFERENCE_COLOR = "#1f77b4"
FIT_COLOR = "#000000"
TRUE_COLOR = "#ff7f0e"

DPI = 110
#: Opacity of the scatter's points (overlaps stay visible).
SCATTER_ALPHA = 0.85


def _figure(size: Tuple[float, float]):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "s3rr_gym.evaluation.plots needs matplotlib: pip install 's3rr-gym[plots]'"
        ) from exc
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: PathLike) -> Path:
    out = Path(path)
    if out.suffix.lower() != ".png":
        raise EvaluationError(f"plots are written as PNG; give a path ending in .png, got {str(out)!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=DPI)
    return out


def _fmt(r: float) -> str:
    return "n/a" if not np.isfinite(r) else f"{r:.3f}"


def plot_return_scatter(
    reward: RewardLike,
    path: PathLike,
    *,
    demos: Optional[Sequence[Any]] = None,
    dataset: Optional[Sequence[Any]] = None,
    held_out: Optional[Sequence[Any]] = None,
    title: Optional[str] = None,
) -> Path:
    """The paper's Figure 2: true return vs learned return, one point a trajectory.

    Learned returns of all plotted points are mapped with one affine map onto the range
    of their true returns (a learned reward is defined up to such a map; r is
    unchanged), so the dashed identity line is perfect correlation. Demos are red,
    degradation data blue, held-out trajectories green; each legend entry gives the
    group's Pearson r and size, and the title line the pooled r of every point shown.

    Args:
        reward: anything :func:`~s3rr_gym.reward_correlation` accepts.
        path: output file, ``.png``; parent folders are created.
        demos: the demos given to AIRL (``TrajectoryWithRew``).
        dataset: the degradation data (a :class:`~s3rr_gym.DegradationDataset` or
            trajectories).
        held_out: trajectories no phase has seen.
        title: figure title.

    Returns:
        The path written.

    Raises:
        EvaluationError: no group given, fewer than 2 points in all, trajectories
            without true rewards, a path that does not end in ``.png``.

    Example:
        >>> import gymnasium as gym
        >>> from imitation.data.types import TrajectoryWithRew
        >>> from s3rr_gym.reward import LearnedReward
        >>> rng = np.random.default_rng(0)
        >>> box = gym.spaces.Box(-1.0, 1.0, (2,))
        >>> def traj():
        ...     return TrajectoryWithRew(obs=rng.normal(size=(6, 2)).astype(np.float32),
        ...                              acts=rng.normal(size=(5, 2)).astype(np.float32), infos=None,
        ...                              terminal=True, rews=rng.normal(size=5).astype(np.float32))
        >>> reward = LearnedReward(box, box, hidden_sizes=(4,))
        >>> plot_return_scatter(reward, "fig2.png", demos=[traj() for _ in range(4)],
        ...                     held_out=[traj() for _ in range(3)]).name
        'fig2.png'
    """
    groups: List[Tuple[str, str, Sequence[Any]]] = [
        (label, color, list(trajs))
        for label, color, trajs in (
            ("demos", DEMO_COLOR, demos), ("degradation data", DATASET_COLOR, dataset),
            ("held-out", HELD_OUT_COLOR, held_out),
        )
        if trajs is not None and len(trajs) > 0
    ]
    if not groups:
        raise EvaluationError("plot_return_scatter needs at least one of demos, dataset, held_out")
    everything = [t for _, _, trajs in groups for t in trajs]
    pooled = reward_correlation(reward, everything)  # validates and computes all returns
    learned_all = affine_to_range(pooled.learned, pooled.true)
    fig = _figure((6.0, 5.2))
    ax = fig.add_subplot(1, 1, 1)
    start = 0
    for label, color, trajs in groups:
        n = len(trajs)
        true, learned = pooled.true[start:start + n], learned_all[start:start + n]
        start += n
        r = reward_correlation(reward, trajs).pearson if n >= 2 else float("nan")
        ax.scatter(true, learned, s=28, c=color, alpha=SCATTER_ALPHA, edgecolors="none",
                   label=f"{label} (n={n}, r={_fmt(r)})")
    lo, hi = float(pooled.true.min()), float(pooled.true.max())
    pad = 0.05 * (hi - lo or 1.0)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], ls="--", c="0.4", lw=1.2, label="perfect correlation")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel("ground-truth return")
    ax.set_ylabel("learned return (affinely normalised to the true range)")
    head = title or "Learned vs ground-truth return"
    ax.set_title(f"{head}\npooled over all points: r={_fmt(pooled.pearson)}, n={pooled.n}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    fig.tight_layout()
    return _save(fig, path)


def plot_degradation_curve(dataset: Sequence[Any], curve: Any, path: PathLike, *, title: Optional[str] = None) -> Path:
    """η vs reference-reward return, with the fitted sigmoid and the true return.

    Left axis: every trajectory's reference-reward (AIRL g) return, the per-level
    means, and the fitted curve ``curve.raw(η)`` (dotted when the fit fell back to
    linear interpolation; the legend flags a degenerate fit and says why). Right axis:
    the true returns and their per-level means, so one sees whether the reference
    reward ranks the levels the way the true reward does.

    Args:
        dataset: a :class:`~s3rr_gym.DegradationDataset` (items with ``eta``,
            ``reference_return``, ``true_return``).
        curve: the fitted :class:`~s3rr_gym.phase2.curve.SigmoidCurve`.
        path: output file, ``.png``.
        title: figure title.

    Returns:
        The path written.

    Raises:
        EvaluationError: an empty dataset, or a path that does not end in ``.png``.

    Example:
        >>> from imitation.data.types import TrajectoryWithRew
        >>> from s3rr_gym.phase2.curve import fit_sigmoid
        >>> from s3rr_gym.phase1.dataset import DegradationDataset, DegradedTrajectory
        >>> t = TrajectoryWithRew(obs=np.zeros((3, 1), np.float32), acts=np.zeros((2, 1), np.float32),
        ...                       infos=None, terminal=True, rews=np.zeros(2, np.float32))
        >>> data = DegradationDataset([DegradedTrajectory(eta=e, trajectory=t, reference_return=100 * (1 - e))
        ...                            for e in (0.0, 0.25, 0.5, 0.75, 1.0)])
        >>> curve = fit_sigmoid(*data.level_means("reference"))
        >>> plot_degradation_curve(data, curve, "curve.png").name
        'curve.png'
    """
    items = list(dataset)
    if not items:
        raise EvaluationError("plot_degradation_curve needs a non-empty degradation dataset")
    eta = np.array([d.eta for d in items], dtype=np.float64)
    ref = np.array([d.reference_return for d in items], dtype=np.float64)
    true = np.array([d.true_return for d in items], dtype=np.float64)
    levels = np.unique(eta)
    ref_means = np.array([ref[eta == e].mean() for e in levels])
    true_means = np.array([true[eta == e].mean() for e in levels])

    fig = _figure((7.0, 4.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.scatter(eta, ref, s=12, c=REFERENCE_COLOR, alpha=0.35, edgecolors="none", label="reference return (each)")
    ax.plot(levels, ref_means, "o", c=REFERENCE_COLOR, ms=6, label="reference return (level mean)")
    grid = np.linspace(0.0, 1.0, 201)
    fallback = bool(getattr(curve, "fallback", False))
    label = "fitted sigmoid" if not fallback else "fallback: linear interpolation"
    if getattr(curve, "degenerate", False):
        label += f" [degenerate: {getattr(curve, 'reason', '')}]"
    ax.plot(grid, np.asarray(curve.raw(grid), dtype=np.float64), ls=":" if fallback else "-",
            c=FIT_COLOR, lw=1.6, label=label)
    ax.set_xlabel("degradation level η (0 = best)")
    ax.set_ylabel("reference-reward (AIRL g) return", color=REFERENCE_COLOR)
    ax.set_xlim(-0.03, 1.03)
    ax.grid(True, alpha=0.3)

    ax2 = ax.twinx()
    ax2.scatter(eta, true, s=12, c=TRUE_COLOR, marker="x", alpha=0.45, label="true return (each)")
    ax2.plot(levels, true_means, "s--", c=TRUE_COLOR, ms=5, lw=1.0, label="true return (level mean)")
    ax2.set_ylabel("ground-truth return", color=TRUE_COLOR)

    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="best", fontsize=7, framealpha=0.9)
    ax.set_title(title or "Degradation-performance curve", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


__all__ = [
    "DATASET_COLOR", "DEMO_COLOR", "FIT_COLOR", "HELD_OUT_COLOR", "REFERENCE_COLOR", "TRUE_COLOR",
    "SCATTER_ALPHA", "plot_degradation_curve", "plot_return_scatter",
]
