"""Phase 2: the degradation-performance curve σ(η) = c / (1 + exp(−k(η − x0))) + y0."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit

from s3rr_gym.config import CurveConfig
from s3rr_gym.errors import ConfigError


def sigmoid(eta: Any, x0: float, y0: float, c: float, k: float) -> np.ndarray:
    """σ(η) = c / (1 + exp(−k (η − x0))) + y0, overflow-safe."""
    z = np.clip(-k * (np.asarray(eta, dtype=np.float64) - x0), -500.0, 500.0)
    return c / (1.0 + np.exp(z)) + y0


@dataclass(frozen=True)
class SigmoidCurve:
    """A fitted degradation curve.

    ``__call__`` gives σ(η) in the fitted units (normalised to [0, 1] when the config
    says so); ``raw(η)`` maps back to returns. When the least-squares fit fails the
    curve falls back to linear interpolation of the points and says so.

    Attributes:
        x0, y0, c, k: the sigmoid's parameters.
        levels, means: the points fitted (η and mean reference return per level).
        offset, scale: normalisation, y_fit = (mean − offset) / scale.
        degenerate: True when the fit is unusable as a sigmoid on [0, 1].
        reason: why it is degenerate ("" otherwise).
        rmse, r2: fit quality in fitted units.

    Example:
        >>> eta = np.linspace(0, 1, 11)
        >>> curve = fit_sigmoid(eta, sigmoid(eta, 0.5, 0.0, 1.0, -8.0), CurveConfig(normalize=False))
        >>> round(curve.x0, 3), curve.degenerate
        (0.5, False)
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

    def __call__(self, eta: Any) -> np.ndarray:
        if self.fallback:
            y = (np.asarray(self.means) - self.offset) / self.scale
            return np.interp(np.asarray(eta, dtype=np.float64), self.levels, y)
        return sigmoid(eta, self.x0, self.y0, self.c, self.k)

    def raw(self, eta: Any) -> np.ndarray:
        """σ(η) in the units of the fitted returns."""
        return self(eta) * self.scale + self.offset

    def to_dict(self) -> Dict[str, Any]:
        return {
            "x0": self.x0, "y0": self.y0, "c": self.c, "k": self.k,
            "levels": list(self.levels), "means": list(self.means),
            "offset": self.offset, "scale": self.scale, "degenerate": self.degenerate,
            "reason": self.reason, "rmse": self.rmse, "r2": self.r2, "fallback": self.fallback,
        }

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "SigmoidCurve":
        d = dict(d)
        d["levels"], d["means"] = tuple(d["levels"]), tuple(d["means"])
        return cls(**d)


def fit_sigmoid(
    levels: Sequence[float], means: Sequence[float], config: Optional[CurveConfig] = None
) -> SigmoidCurve:
    """Least-squares fit of σ to per-level mean returns ([SSRR] procedure).

    Means are min-max normalised first (``config.normalize``), and the fit starts from
    (median η, median y, 1, −1), unbounded. A fit is flagged ``degenerate`` when it
    fails, has non-finite parameters, or puts its inflection x0 outside [0, 1].

    Raises:
        ConfigError: fewer than 2 levels, mismatched lengths or non-finite values.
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
    order = np.argsort(x)
    x, y_raw = x[order], y_raw[order]
    offset, scale = 0.0, 1.0
    if config.normalize:
        lo, hi = float(y_raw.min()), float(y_raw.max())
        offset, scale = lo, (hi - lo) if hi > lo else 1.0
    y = (y_raw - offset) / scale
    common: Dict[str, Any] = dict(
        levels=tuple(float(v) for v in x), means=tuple(float(v) for v in y_raw),
        offset=offset, scale=scale,
    )
    if np.ptp(y_raw) == 0.0:
        return SigmoidCurve(
            x0=0.5, y0=float(y[0]), c=0.0, k=0.0, degenerate=True, fallback=True,
            reason="all levels have the same mean return: nothing to fit", rmse=0.0, **common,
        )
    p0 = [float(np.median(x)), float(np.median(y)), 1.0, -1.0]
    if len(x) < 4:
        return SigmoidCurve(
            *p0, degenerate=True, fallback=True, rmse=0.0,
            reason=f"{len(x)} levels cannot determine 4 sigmoid parameters; using linear "
            "interpolation", **common,
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            params, _ = curve_fit(sigmoid, x, y, p0=p0, maxfev=config.max_evaluations)
    except (RuntimeError, ValueError) as exc:
        return SigmoidCurve(
            *p0, degenerate=True, fallback=True, rmse=0.0,
            reason=f"least squares failed ({exc}); using linear interpolation", **common,
        )
    x0, y0, c, k = (float(p) for p in params)
    pred = sigmoid(x, x0, y0, c, k)
    rmse = float(np.sqrt(np.mean((pred - y) ** 2)))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum((pred - y) ** 2)) / ss_tot if ss_tot > 0 else float("nan")
    reasons = []
    if not all(np.isfinite(p) for p in (x0, y0, c, k)):
        reasons.append("non-finite parameters")
    elif not 0.0 <= x0 <= 1.0:
        reasons.append(f"inflection x0={x0:.3g} lies outside [0, 1]")
    return SigmoidCurve(
        x0, y0, c, k, degenerate=bool(reasons), reason="; ".join(reasons),
        rmse=rmse, r2=r2, **common,
    )
