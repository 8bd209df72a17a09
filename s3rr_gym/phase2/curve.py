"""Phase 2: the degradation-performance curve σ(η) = c / (1 + exp(−k(η − x0))) + y0.

The curve turns the per-level mean reference return into the regression target of
every level. S3RR's degraders order the levels by construction (η = 0 is the best
policy, η = 1 the most degraded), but the reference reward g that scores them is noisy:
a free fit can come out increasing, put its inflection outside [0, 1] or go flat, and
the targets then carry less of the η ordering than the degrader guaranteed.

:func:`fit_curve` (the default ``CurveConfig.method="sigmoid"``) therefore fits

1. the sigmoid **constrained to be non-increasing in η with its inflection x0 in
   [0, 1]** (bounded least squares: c ≥ 0, −``max_steepness`` ≤ k ≤ 0, 0 ≤ x0 ≤ 1;
   a grid over (x0, k), each solved exactly for (y0, c), refined by ``least_squares``);
2. and uses it when it fits: r² ≥ ``min_r2``, the level means are monotone
   (Spearman ρ(η, mean) ≤ ``max_spearman``) and every level's target lies below the
   previous level's by at least ``min_gap`` of the range (a near-step fit would give
   whole groups of levels the same target);
3. otherwise an **isotonic** (non-increasing) curve: the pool-adjacent-violators fit
   of the means, linear between the centres of its pooled blocks (so no two levels get
   the same target); when the means hold no decreasing trend at all (a single pooled
   block, or blocks spanning less than ``min_range`` of the means' range), a
   **linear** curve in η spanning the data's range (the degrader's ordering alone);
4. a **flat** curve only when every level has the same mean.

``curve.method`` says which curve is used and ``curve.reason`` why the sigmoid was not
(``""`` when it was). ``CurveConfig(method="sigmoid_unconstrained")`` is the [SSRR]
paper's free fit, kept as it was (flagged degenerate when x0 leaves [0, 1], linear
interpolation of the points when least squares fails); ``method="isotonic"`` always
uses the isotonic curve; ``method="linear"`` always the linear one (targets fall evenly
with η from the highest level mean to the lowest: the degrader's order alone, g setting
only the range).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit, isotonic_regression, least_squares
from scipy.stats import spearmanr

from s3rr_gym.config import CurveConfig
from s3rr_gym.errors import ConfigError

#: ``curve.method`` values: the curve that ``__call__`` evaluates.
CURVE_METHODS = ("sigmoid", "sigmoid_unconstrained", "isotonic", "linear", "interpolation", "flat")

# Multi-start grid of the constrained fit: inflections x0 (steepnesses come from the config).
_GRID_X0 = np.linspace(0.0, 1.0, 21)


def sigmoid(eta: Any, x0: float, y0: float, c: float, k: float) -> np.ndarray:
    """σ(η) = c / (1 + exp(−k (η − x0))) + y0, overflow-safe."""
    z = np.clip(-k * (np.asarray(eta, dtype=np.float64) - x0), -500.0, 500.0)
    return c / (1.0 + np.exp(z)) + y0


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


@dataclass(frozen=True)
class SigmoidCurve:
    """A fitted degradation curve (a sigmoid, or the monotone curve that replaced it).

    ``__call__`` gives the curve at η in the fitted units (normalised to [0, 1] when the
    config says so); ``raw(η)`` maps back to returns. ``method`` says which curve is
    evaluated: ``"sigmoid"`` (the constrained fit), ``"sigmoid_unconstrained"`` (the
    [SSRR] free fit), ``"isotonic"`` / ``"linear"`` (piecewise linear through
    ``knot_levels`` / ``knot_values``, extended linearly beyond the end knots),
    ``"interpolation"`` (linear interpolation of the points, the free fit's fallback) or
    ``"flat"``.

    Attributes:
        x0, y0, c, k: the sigmoid's parameters (of the rejected sigmoid, or the initial
            guess, when ``fallback``).
        levels, means: the points fitted (η and mean reference return per level).
        offset, scale: normalisation, y_fit = (mean − offset) / scale.
        degenerate: True when the sigmoid is unusable on these points.
        reason: why (``""`` otherwise).
        rmse, r2: quality of the curve used, in fitted units, at the levels.
        fallback: True when the curve is not a sigmoid.
        method: the curve evaluated (see above).
        spearman: Spearman ρ(η, level mean); −1 = the means fall monotonically with η
            (NaN when every mean is the same).
        monotone: ρ ≤ ``CurveConfig.max_spearman``.
        knot_levels, knot_values: the knots of a piecewise-linear curve (fitted units).

    Example:
        >>> eta = np.linspace(0, 1, 11)
        >>> curve = fit_sigmoid(eta, sigmoid(eta, 0.5, 0.0, 1.0, -8.0), CurveConfig(normalize=False))
        >>> round(curve.x0, 3), curve.degenerate, curve.method
        (0.5, False, 'sigmoid')
    """

    x0: float
    y0: float
    c: float
    k: float
    levels: Tuple[float, ...]
    means: Tuple[float, ...]
    offset: float = 0.0
    scale: float = 1.0
    degenerate: bool = False
    reason: str = ""
    rmse: float = float("nan")
    r2: float = float("nan")
    fallback: bool = False
    method: str = "sigmoid"
    spearman: float = float("nan")
    monotone: bool = False
    knot_levels: Tuple[float, ...] = ()
    knot_values: Tuple[float, ...] = ()

    def __call__(self, eta: Any) -> np.ndarray:
        x = np.asarray(eta, dtype=np.float64)
        if self.method in ("sigmoid", "sigmoid_unconstrained") and not self.fallback:
            return sigmoid(x, self.x0, self.y0, self.c, self.k)
        if self.method == "interpolation" or not self.knot_levels:
            # the free fit's fallback (and curves saved before knots existed)
            y = (np.asarray(self.means) - self.offset) / self.scale
            return np.interp(x, self.levels, y)
        return _piecewise_linear(x, np.asarray(self.knot_levels), np.asarray(self.knot_values))

    def raw(self, eta: Any) -> np.ndarray:
        """The curve in the units of the fitted returns."""
        return self(eta) * self.scale + self.offset

    def __eq__(self, other: object) -> bool:  # NaN-tolerant (r2 / spearman of flat data)
        if not isinstance(other, SigmoidCurve):
            return NotImplemented
        a, b = self.to_dict(), other.to_dict()
        return a.keys() == b.keys() and all(_same(a[key], b[key]) for key in a)

    def to_dict(self) -> Dict[str, Any]:
        """Plain, JSON-able fields (``from_dict`` reads them back)."""
        return {
            "x0": self.x0, "y0": self.y0, "c": self.c, "k": self.k,
            "levels": list(self.levels), "means": list(self.means),
            "offset": self.offset, "scale": self.scale, "degenerate": self.degenerate,
            "reason": self.reason, "rmse": self.rmse, "r2": self.r2, "fallback": self.fallback,
            "method": self.method, "spearman": self.spearman, "monotone": self.monotone,
            "knot_levels": list(self.knot_levels), "knot_values": list(self.knot_values),
        }

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "SigmoidCurve":
        """The curve ``to_dict`` wrote (also reads dicts written before ``method``)."""
        d = dict(d)
        for key in ("levels", "means", "knot_levels", "knot_values"):
            d[key] = tuple(float(v) for v in d.get(key, ()))
        if "method" not in d:  # written by the free fit of version <= 0.1
            d["method"] = "interpolation" if d.get("fallback") else "sigmoid_unconstrained"
        return cls(**d)


def _piecewise_linear(x: np.ndarray, kx: np.ndarray, ky: np.ndarray) -> np.ndarray:
    """Linear through the knots, extended linearly beyond the end knots."""
    if len(kx) == 1:
        return np.full(np.shape(x), float(ky[0]))
    y = np.interp(x, kx, ky)
    lo_slope = (ky[1] - ky[0]) / (kx[1] - kx[0])
    hi_slope = (ky[-1] - ky[-2]) / (kx[-1] - kx[-2])
    y = np.where(x < kx[0], ky[0] + lo_slope * (x - kx[0]), y)
    return np.where(x > kx[-1], ky[-1] + hi_slope * (x - kx[-1]), y)


def _quality(pred: np.ndarray, y: np.ndarray) -> Tuple[float, float]:
    rmse = float(np.sqrt(np.mean((pred - y) ** 2)))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum((pred - y) ** 2)) / ss_tot if ss_tot > 0 else float("nan")
    return rmse, r2


def level_spearman(levels: Sequence[float], means: Sequence[float]) -> float:
    """Spearman ρ(η, level mean): −1 when the means fall monotonically with η, NaN
    when either is constant."""
    x, y = np.asarray(levels, dtype=np.float64), np.asarray(means, dtype=np.float64)
    if len(x) < 2 or np.ptp(x) == 0.0 or np.ptp(y) == 0.0:
        return float("nan")
    return float(spearmanr(x, y).statistic)


def isotonic_knots(levels: np.ndarray, y: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Knots of the isotonic curve: the non-increasing pool-adjacent-violators fit of
    ``y`` over sorted ``levels``, ties pooled too, one knot per pooled block at the
    block's mean η and value (strictly decreasing values)."""
    fit = isotonic_regression(y, increasing=False)
    blocks: List[List[int]] = []  # [start, end) of each pooled block
    for s, e in zip(fit.blocks[:-1], fit.blocks[1:]):
        if blocks and math.isclose(float(fit.x[blocks[-1][0]]), float(fit.x[s]), rel_tol=1e-12, abs_tol=1e-12):
            blocks[-1][1] = int(e)  # pool equal neighbours, so the knots strictly decrease
        else:
            blocks.append([int(s), int(e)])
    kx = [float(np.mean(levels[s:e])) for s, e in blocks]
    ky = [float(np.mean(y[s:e])) for s, e in blocks]
    return np.asarray(kx), np.asarray(ky)


def _residuals(p: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return sigmoid(x, *p) - y


def _sigmoid_jacobian(p: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """d sigmoid / d (x0, y0, c, k)."""
    x0, _, c, k = p
    s = sigmoid(x, x0, 0.0, 1.0, k)
    ds = s * (1.0 - s)
    return np.stack([-c * k * ds, np.ones_like(x), s, c * (x - x0) * ds], axis=1)


def _constrained_sigmoid(
    x: np.ndarray, y: np.ndarray, config: CurveConfig
) -> Tuple[np.ndarray, float]:
    """The least-squares sigmoid with c ≥ 0, −max_steepness ≤ k ≤ 0, 0 ≤ x0 ≤ 1.

    Given (x0, k) the model is linear in (y0, c), so a grid over (x0, k) is solved
    exactly for (y0, c ≥ 0) and the best grid points are refined by bounded
    ``least_squares``. Returns (params, sum of squared errors).
    """
    kmax = float(config.max_steepness)
    gx0, gs = np.meshgrid(_GRID_X0, np.geomspace(min(0.5, kmax), kmax, 16), indexing="ij")
    gx0, gk = gx0.ravel(), -gs.ravel()
    basis = sigmoid(x[None, :], gx0[:, None], 0.0, 1.0, gk[:, None])  # (grid, levels)
    centred = basis - basis.mean(axis=1, keepdims=True)
    var = np.mean(centred ** 2, axis=1)
    cov = centred @ (y - y.mean()) / len(y)
    c = np.where(var > 1e-15, cov / np.maximum(var, 1e-15), 0.0).clip(min=0.0)
    y0 = np.mean(y[None, :] - c[:, None] * basis, axis=1)
    sse = np.sum((y0[:, None] + c[:, None] * basis - y[None, :]) ** 2, axis=1)
    order = np.argsort(sse, kind="stable")
    best = [(float(sse[i]), (float(gx0[i]), float(y0[i]), float(c[i]), float(gk[i]))) for i in order[:4]]
    lo = [0.0, -np.inf, 0.0, -kmax]
    hi = [1.0, np.inf, np.inf, 0.0]
    winner = best[0]
    for _, p0 in best:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                res = least_squares(
                    _residuals, np.clip(p0, lo, hi), jac=_sigmoid_jacobian, bounds=(lo, hi),
                    method="trf", max_nfev=config.max_evaluations, x_scale="jac", args=(x, y),
                )
        except (ValueError, np.linalg.LinAlgError):
            continue
        sse = float(np.sum(res.fun ** 2))
        if np.all(np.isfinite(res.x)) and sse < winner[0]:
            winner = (sse, tuple(float(v) for v in res.x))
    return np.asarray(winner[1]), winner[0]


def fit_curve(
    levels: Sequence[float], means: Sequence[float], config: Optional[CurveConfig] = None
) -> SigmoidCurve:
    """Fit the degradation curve to per-level mean returns (see the module docstring).

    Means are min-max normalised first (``config.normalize``). ``config.method``
    picks the procedure: ``"sigmoid"`` (constrained, monotone fallback; the default),
    ``"sigmoid_unconstrained"`` ([SSRR]: unbounded least squares from (median η,
    median y, 1, −1), flagged ``degenerate`` when it fails, has non-finite parameters
    or puts x0 outside [0, 1]) or ``"isotonic"``.

    Raises:
        ConfigError: fewer than 2 levels, mismatched lengths or non-finite values.

    Example:
        >>> eta = np.linspace(0, 1, 6)
        >>> bumpy = fit_curve(eta, [5.0, 9.0, 1.0, 4.0, 0.0, 3.0])  # noisy g-scored means
        >>> bumpy.method, round(bumpy.spearman, 2), bool(np.all(np.diff(bumpy(eta)) < 0))
        ('isotonic', -0.66, True)
    """
    config = config or CurveConfig()
    x = np.asarray(levels, dtype=np.float64)
    y_raw = np.asarray(means, dtype=np.float64)
    if x.shape != y_raw.shape or x.ndim != 1 or len(x) < 2:
        raise ConfigError(
            f"need matching 1-d levels and means with at least 2 points, got shapes "
            f"{x.shape} and {y_raw.shape}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y_raw))):
        raise ConfigError("levels and means must be finite")
    order = np.argsort(x, kind="stable")
    x, y_raw = x[order], y_raw[order]
    offset, scale = 0.0, 1.0
    if config.normalize:
        lo, hi = float(y_raw.min()), float(y_raw.max())
        offset, scale = lo, (hi - lo) if hi > lo else 1.0
    y = (y_raw - offset) / scale
    rho = level_spearman(x, y_raw)
    common: Dict[str, Any] = dict(
        levels=tuple(float(v) for v in x), means=tuple(float(v) for v in y_raw),
        offset=offset, scale=scale, spearman=rho,
        monotone=bool(np.isfinite(rho) and rho <= config.max_spearman + 1e-9),
    )
    if np.ptp(y_raw) <= 1e-12 * max(1.0, float(np.max(np.abs(y_raw)))):
        return SigmoidCurve(
            x0=0.5, y0=float(y[0]), c=0.0, k=0.0, degenerate=True, fallback=True, method="flat",
            reason="all levels have the same mean return: nothing to fit, the curve is flat",
            rmse=0.0, knot_levels=(float(np.mean(x)),), knot_values=(float(np.mean(y)),), **common,
        )
    if config.method == "sigmoid_unconstrained":
        return _fit_unconstrained(x, y, config, common)
    if config.method == "isotonic":
        return _monotone(x, y, (float(np.median(x)), float(np.median(y)), 1.0, -1.0), "", common, config)
    if config.method == "linear":  # the degrader's order alone; g sets only the range
        kx, ky = np.array([x[0], x[-1]]), np.array([float(y.max()), float(y.min())])
        rmse, r2 = _quality(_piecewise_linear(x, kx, ky), y)
        return SigmoidCurve(
            float(np.median(x)), float(np.median(y)), 1.0, -1.0, method="linear", rmse=rmse, r2=r2,
            knot_levels=tuple(float(v) for v in kx), knot_values=tuple(float(v) for v in ky), **common,
        )

    p0 = (float(np.median(x)), float(np.median(y)), 1.0, -1.0)
    if len(x) < 4:
        return _monotone(
            x, y, p0, f"{len(x)} levels cannot determine 4 sigmoid parameters", common, config
        )
    params, _ = _constrained_sigmoid(x, y, config)
    x0, y0, c, k = (float(p) for p in params)
    pred = sigmoid(x, x0, y0, c, k)
    rmse, r2 = _quality(pred, y)
    reasons = []
    if not common["monotone"]:
        reasons.append(
            f"level means are not monotone in eta (Spearman rho={rho:.2f} > {config.max_spearman:g})"
        )
    gaps = -np.diff(pred) / np.ptp(y)
    if np.ptp(pred) <= 1e-6 * np.ptp(y):
        reasons.append("the best non-increasing sigmoid is flat over the levels")
    elif gaps.min() < config.min_gap:
        i = int(np.argmin(gaps))
        reasons.append(
            f"the constrained sigmoid (k={k:.3g}) gives neighbouring levels eta={x[i]:g} and "
            f"{x[i + 1]:g} the same target (drop {max(float(gaps[i]), 0.0) + 0.0:.2g} of the range < min_gap={config.min_gap:g})"
        )
    elif not r2 >= config.min_r2:
        reasons.append(f"constrained sigmoid fits poorly (r2={r2:.2f} < {config.min_r2:g})")
    if reasons:
        return _monotone(x, y, (x0, y0, c, k), "; ".join(reasons), common, config)
    return SigmoidCurve(x0, y0, c, k, rmse=rmse, r2=r2, method="sigmoid", **common)


def _monotone(
    x: np.ndarray, y: np.ndarray, params: Tuple[float, float, float, float], why: str,
    common: Dict[str, Any], config: CurveConfig,
) -> SigmoidCurve:
    """The isotonic curve, or the linear one when the means hold (almost) no decreasing
    trend: a single pooled block, or blocks spanning less than ``min_range`` of the range."""
    kx, ky = isotonic_knots(x, y)
    method = "isotonic"
    kept = float(ky.max() - ky.min()) / float(np.ptp(y)) if len(kx) > 1 else 0.0
    if len(kx) < 2 or kept < config.min_range:
        method = "linear"
        trend = ("the isotonic fit is one block" if len(kx) < 2 else
                 f"the isotonic fit keeps {kept:.2f} of the range < min_range={config.min_range:g}")
        kx, ky = np.array([x[0], x[-1]]), np.array([float(y.max()), float(y.min())])
        why = "; ".join(filter(None, [
            why, f"the means hold no decreasing trend ({trend}): targets fall linearly with eta "
            "over the data's range",
        ]))
    elif why:
        why = f"{why}; using the isotonic (non-increasing) curve"
    pred = _piecewise_linear(x, kx, ky)
    rmse, r2 = _quality(pred, y)
    return SigmoidCurve(
        *params, degenerate=bool(why), reason=why, fallback=True, method=method, rmse=rmse, r2=r2,
        knot_levels=tuple(float(v) for v in kx), knot_values=tuple(float(v) for v in ky), **common,
    )


def _fit_unconstrained(
    x: np.ndarray, y: np.ndarray, config: CurveConfig, common: Dict[str, Any]
) -> SigmoidCurve:
    """The [SSRR] free fit, as the paper's reference code does it."""
    p0 = [float(np.median(x)), float(np.median(y)), 1.0, -1.0]
    interp: Dict[str, Any] = dict(degenerate=True, fallback=True, rmse=0.0, method="interpolation")
    if len(x) < 4:
        return SigmoidCurve(
            *p0, reason=f"{len(x)} levels cannot determine 4 sigmoid parameters; using linear "
            "interpolation", **interp, **common,
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            params, _ = curve_fit(sigmoid, x, y, p0=p0, maxfev=config.max_evaluations)
    except (RuntimeError, ValueError) as exc:
        return SigmoidCurve(
            *p0, reason=f"least squares failed ({exc}); using linear interpolation", **interp, **common,
        )
    x0, y0, c, k = (float(p) for p in params)
    rmse, r2 = _quality(sigmoid(x, x0, y0, c, k), y)
    reasons = []
    if not all(np.isfinite(p) for p in (x0, y0, c, k)):
        reasons.append("non-finite parameters")
    elif not 0.0 <= x0 <= 1.0:
        reasons.append(f"inflection x0={x0:.3g} lies outside [0, 1]")
    return SigmoidCurve(
        x0, y0, c, k, degenerate=bool(reasons), reason="; ".join(reasons),
        rmse=rmse, r2=r2, method="sigmoid_unconstrained", **common,
    )


def fit_sigmoid(
    levels: Sequence[float], means: Sequence[float], config: Optional[CurveConfig] = None
) -> SigmoidCurve:
    """Phase 2's fit; the same as :func:`fit_curve` (the name of versions ≤ 0.1).

    Raises:
        ConfigError: fewer than 2 levels, mismatched lengths or non-finite values.
    """
    return fit_curve(levels, means, config)


__all__ = [
    "CURVE_METHODS", "SigmoidCurve", "fit_curve", "fit_sigmoid", "isotonic_knots",
    "level_spearman", "sigmoid",
]
