"""``degrader="auto"``: run several candidate degraders and keep the one whose levels
step away from the demonstrator as η grows, without ground truth.

The S3RR paper finds no degrader best everywhere (weight sparsity wins on HalfCheetah,
noise on Ant), and a user cannot check a choice against true returns. What phase 2
needs of a degrader is that its levels *span* the demonstrator's behaviour down to
poor behaviour, in η's order: then the curve's targets say something. A degrader whose
levels all behave alike (``demo_reduction`` with the fast AIRL round: one demo imitates
as well as ten) gives targets that rank near-identical trajectories, and its learned
reward carries next to nothing (held-out Pearson in ``benchmarks/results/standard/results.md``).

How far a level is from the demonstrator can be measured without ground truth: the
distance of its states to the demos' states. Each trajectory's *demo distance* is the
mean, over its states, of the distance to the nearest demo state, in the demos'
standardised observation space (:func:`demo_distances`). Two criteria in [0, 1] come
from it and make the default score:

* ``distance_order``: max(0, 2p − 1), p = the share of pairs of trajectories from
  different levels whose demo distances are ordered as η says (higher η, farther),
  each pair weighted by |Δη| (ties count ½);
* ``distance_span``: 1 − d̄(lowest η level) / d̄(top η level), clipped to [0, 1]: how
  much farther from the demos the worst level is than the best one.

Four more criteria use the candidate's reference reward g (the reward that scores its
levels in phase 2) and are reported for every candidate, but weigh 0 by default:

* ``monotonicity``: max(0, −ρ), ρ = Spearman(η, level mean g return);
* ``concordance``: as ``distance_order`` on the g returns (lower η, higher g);
* ``fit``: the r² (clipped to [0, 1]) of the phase-2 curve on the g-scored level means;
* ``separation``: the between-level share of the variance of the g returns (η²).

A crossed S3RR candidate whose ``cross_order`` handed its η out in g's order scores
``monotonicity`` and ``concordance`` near 1 by construction, so these criteria favour
it; every criterion scores a candidate at the η its own ``order_levels`` gave (in pool
mode, ordered by its own reference reward, which is the chosen one's when they share
the base AIRL run, as the defaults do).

They were the default score until they were measured on the standard profile
(HalfCheetah-v4, the fast round): there g ordered demo_reduction's near-identical
policies almost perfectly (its η = 0 run's g prefers its own gait) and inverted plain
AIRL's noise levels, so auto chose demo_reduction, whose held-out Pearson is far below
noise's. The demo-distance criteria instead pick a noise cell in each env and seed of
that run, the best cell or close to it, where the g criteria picked weight_sparsity with
a shared discriminator on HalfCheetah-v4 seed 0, far below the best. Every candidate's
criteria and the choice of either score, per env and seed, are in
``benchmarks/results/auto_criteria.json`` (``python benchmarks/auto_criteria.py
benchmarks/results/standard/results.json --out benchmarks/results/auto_criteria.json``),
the held-out Pearson of each cell in ``benchmarks/results/standard/results.md``. A
limitation to know:
a policy that stands still can sit close to slow demos in state space, so a collapsed
level can look nearer the demos than its return deserves.

The score is the weighted mean of the criteria (``weights``; the default gives the two
distance criteria weight 1, the rest 0). ``mode="select"`` keeps the best candidate's
levels and reference reward; ``mode="pool"`` keeps every candidate scoring at least
``pool_fraction`` of the best, all scored by the best candidate's reference reward.
Every candidate's criteria, score and the decision are in the output's
``shared_stats["auto"]`` (the learner's ``diagnostics["shared_airl"]["auto"]``).

Default candidates: every installed degrader (the built-ins and plugins), in the
registry's order, within a cost limit of :data:`DEFAULT_COST_LIMIT` AIRL runs (each
candidate's :meth:`~s3rr_gym.degraders.Degrader.airl_cost`). Phase 1 is AIRL-bound:
noise trains 1 AIRL run; the S3RR degraders' fine-tune procedure continues *that same*
run (``shared_step_key``), so beside noise each costs its levels' fine-tuning only
(5 × 0.25 runs); the paper's procedure costs a run per level. Candidates that would pass
the limit are skipped and listed in the decision with their cost.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from imitation.data.types import Trajectory

from s3rr_gym.config import CurveConfig
from s3rr_gym.degraders.base import (
    DegradationContext,
    DegradationOutput,
    Degrader,
    LevelResult,
    LevelSpec,
)
from s3rr_gym.degraders.composite import CompositeDegrader
from s3rr_gym.degraders.registry import available, resolve
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.levels import flatten_levels
from s3rr_gym.phase2.curve import fit_curve, level_spearman

#: The criteria of a candidate's score, in the order they are reported.
CRITERIA = ("distance_order", "distance_span", "monotonicity", "concordance", "fit", "separation")
#: The default weight of each criterion: the demo-distance ones (see the module docstring).
DEFAULT_WEIGHTS = {"distance_order": 1.0, "distance_span": 1.0, "monotonicity": 0.0, "concordance": 0.0,
                   "fit": 0.0, "separation": 0.0}
#: Caps of :func:`demo_distances` (a random subsample beyond them, fixed seed).
MAX_DEMO_STATES = 5000
MAX_STATES_PER_TRAJECTORY = 500
#: Default candidates: every installed degrader (built-ins and plugins) but ``auto``, in the
#: registry's order, within :data:`DEFAULT_COST_LIMIT`.
DEFAULT_CANDIDATES = "installed"
#: The default cost limit, in AIRL runs of ``AIRLConfig.total_timesteps`` (a candidate's
#: :meth:`~s3rr_gym.degraders.Degrader.airl_cost`; a shared step that several candidates
#: name alike is paid once): 6 = what noise plus the paper's demo_reduction (five fresh
#: runs) cost, the previous default. The fine-tune S3RR degraders cost 1.25 runs each
#: beside noise's base run, so the four built-ins fit with one more run to spare.
DEFAULT_COST_LIMIT = 6.0
#: With ``candidates="installed"``: the built-ins first, cheapest first (noise pays the
#: AIRL run the fine-tune degraders continue), then plugins in the registry's order.
INSTALLED_ORDER = ("noise", "weight_sparsity", "model_capacity", "demo_reduction")
MODES = ("select", "pool")


@dataclass(frozen=True)
class CandidateScore:
    """How well one candidate's reference reward orders its levels (no ground truth).

    Attributes:
        source: the candidate's label (its name, ``name[i]`` when two share a name).
        score: the weighted mean of ``criteria``, in [0, 1].
        criteria: each criterion of :data:`CRITERIA`, in [0, 1].
        level_spearman: Spearman ρ(η, level mean) (−1 = the means fall with η).
        concordance: the |Δη|-weighted share of cross-level trajectory pairs ordered as η.
        curve_method, curve_r2, curve_reason: the phase-2 curve fitted to its level means.
        separation: the between-level share of the variance of trajectory returns.
        levels, level_means: η and mean reference return of each level.
        level_distances: each level's mean demo distance (NaN without demos).
        n_trajectories: trajectories scored.
        reference: which reward scored them (the candidate's ``reference_source``).
    """

    source: str
    score: float
    criteria: Mapping[str, float]
    level_spearman: float
    concordance: float
    curve_method: str
    curve_r2: float
    curve_reason: str
    separation: float
    levels: Tuple[float, ...]
    level_means: Tuple[float, ...]
    n_trajectories: int
    reference: str
    level_distances: Tuple[float, ...] = ()

    def to_dict(self) -> Dict[str, Any]:
        """Plain data (for diagnostics)."""
        return {
            "source": self.source, "score": self.score, "criteria": dict(self.criteria),
            "level_spearman": self.level_spearman, "concordance": self.concordance,
            "curve": {"method": self.curve_method, "r2": self.curve_r2, "reason": self.curve_reason},
            "separation": self.separation, "levels": list(self.levels),
            "level_means": list(self.level_means), "level_distances": list(self.level_distances),
            "n_trajectories": self.n_trajectories, "reference": self.reference,
        }


def _finite_or(value: float, default: float) -> float:
    return float(value) if math.isfinite(value) else default


def weighted_concordance(etas: np.ndarray, returns: np.ndarray) -> float:
    """The |Δη|-weighted share of trajectory pairs from different levels whose returns
    are ordered as η says (lower η, higher return); ties count ½. NaN with one level."""
    etas, returns = np.asarray(etas, dtype=np.float64), np.asarray(returns, dtype=np.float64)
    i, j = np.triu_indices(len(etas), k=1)
    d_eta = etas[j] - etas[i]
    keep = d_eta != 0.0
    if not np.any(keep):
        return float("nan")
    w = np.abs(d_eta[keep])
    agree = np.sign(d_eta[keep]) * np.sign(returns[i][keep] - returns[j][keep])  # +1: as η says
    return float(np.sum(w * (agree > 0) + 0.5 * w * (agree == 0)) / np.sum(w))


def between_level_share(etas: np.ndarray, returns: np.ndarray) -> float:
    """η² = SS_between / SS_total of the returns grouped by level (NaN when all equal)."""
    etas, returns = np.asarray(etas, dtype=np.float64), np.asarray(returns, dtype=np.float64)
    total = float(np.sum((returns - returns.mean()) ** 2))
    if total <= 0.0:
        return float("nan")
    between = sum(
        float(np.sum(etas == e)) * (float(returns[etas == e].mean()) - float(returns.mean())) ** 2
        for e in np.unique(etas)
    )
    return min(1.0, between / total)


def demo_distances(
    demos: Sequence[Trajectory],
    trajectories: Sequence[Trajectory],
    *,
    max_demo_states: int = MAX_DEMO_STATES,
    max_states: int = MAX_STATES_PER_TRAJECTORY,
    seed: int = 0,
) -> np.ndarray:
    """Each trajectory's mean distance from its states to the nearest demo state.

    Observations are standardised by the demos' per-dimension mean and standard
    deviation (a dimension the demos hold constant gets a small floor, so it counts but
    cannot dominate). At most ``max_demo_states`` demo states and ``max_states`` states
    of a trajectory are used (a seeded random subsample), which keeps a 20-level fit's
    scoring to about a second. Empty ``demos`` give NaN distances.

    Example:
        >>> from imitation.data.types import Trajectory
        >>> demo = Trajectory(obs=np.zeros((4, 2)), acts=np.zeros((3, 1)), infos=None, terminal=True)
        >>> near = Trajectory(obs=np.full((4, 2), 0.1), acts=np.zeros((3, 1)), infos=None, terminal=True)
        >>> far = Trajectory(obs=np.full((4, 2), 5.0), acts=np.zeros((3, 1)), infos=None, terminal=True)
        >>> d = demo_distances([demo], [near, far])
        >>> bool(d[0] < d[1])
        True
    """
    from scipy.spatial import cKDTree  # scipy is a dependency; imported here for start-up time

    if not trajectories:
        return np.zeros(0)
    if not demos:
        return np.full(len(trajectories), np.nan)
    rng = np.random.default_rng(seed)
    ref = np.concatenate([np.asarray(t.obs, dtype=np.float64).reshape(len(t.obs), -1) for t in demos])
    mu, sd = ref.mean(axis=0), ref.std(axis=0)
    sd = np.maximum(sd, 1e-3 * float(sd.mean()) + 1e-8)
    if len(ref) > max_demo_states:
        ref = ref[rng.choice(len(ref), max_demo_states, replace=False)]
    tree = cKDTree((ref - mu) / sd)
    out = np.empty(len(trajectories))
    for i, t in enumerate(trajectories):
        obs = np.asarray(t.obs, dtype=np.float64).reshape(len(t.obs), -1)
        if obs.shape[1] != ref.shape[1]:
            raise ConfigError(f"a trajectory has {obs.shape[1]} observation dims, the demos {ref.shape[1]}")
        if len(obs) > max_states:
            obs = obs[rng.choice(len(obs), max_states, replace=False)]
        out[i] = float(tree.query((obs - mu) / sd, k=1)[0].mean())
    return out


def distance_span(etas: np.ndarray, distances: np.ndarray) -> float:
    """1 − d̄₀ / d̄₁ (clipped to [0, 1]): d̄₀ the mean demo distance of the lowest-η
    level, d̄₁ that of the top-η level; 0 when the top level is no farther. NaN with one
    level or a non-finite distance."""
    etas, distances = np.asarray(etas, dtype=np.float64), np.asarray(distances, dtype=np.float64)
    lv = np.unique(etas)
    if len(lv) < 2 or not np.all(np.isfinite(distances)):
        return float("nan")
    low, top = float(distances[etas == lv[0]].mean()), float(distances[etas == lv[-1]].mean())
    if top <= 0.0 or top <= low:
        return 0.0
    return float(min(1.0, max(0.0, 1.0 - low / top)))


def score_candidate(
    source: str,
    levels: Sequence[LevelResult],
    reference: Any,
    reference_source: str = "",
    *,
    weights: Optional[Mapping[str, float]] = None,
    curve: Optional[CurveConfig] = None,
    demos: Sequence[Trajectory] = (),
) -> CandidateScore:
    """Score one candidate's levels: their demo distances (needs ``demos``) and their
    returns under ``reference`` (a ``ReferenceReward``).

    Raises:
        ConfigError: the candidate produced no trajectories.
    """
    weights = _check_weights(weights)
    etas, returns, trajs = [], [], []
    for level in levels:
        for traj in level.trajectories:
            etas.append(level.spec.eta)
            returns.append(float(reference.trajectory_return(traj)))
            trajs.append(traj)
    if not etas:
        raise ConfigError(f"candidate {source!r} produced no trajectories to score")
    e, r = np.asarray(etas), np.asarray(returns)
    dist = demo_distances(demos, trajs)
    lv = np.unique(e)
    means = np.array([r[e == x].mean() for x in lv])
    rho = level_spearman(lv, means) if len(lv) > 1 else float("nan")
    conc = weighted_concordance(e, r)
    sep = between_level_share(e, r)
    if len(lv) > 1:
        fitted = fit_curve(lv, means, curve or CurveConfig())
        method, r2, reason = fitted.method, fitted.r2, fitted.reason
    else:
        method, r2, reason = "none", float("nan"), "one level: no curve"
    level_dist = tuple(float(dist[e == x].mean()) for x in lv)
    crit = {
        "distance_order": max(0.0, 2.0 * _finite_or(weighted_concordance(e, -dist), 0.5) - 1.0)
        if np.all(np.isfinite(dist)) else 0.0,
        "distance_span": _finite_or(distance_span(e, dist), 0.0),
        "monotonicity": max(0.0, -_finite_or(rho, 0.0)),
        "concordance": max(0.0, 2.0 * _finite_or(conc, 0.5) - 1.0),
        "fit": min(1.0, max(0.0, _finite_or(r2, 0.0))),
        "separation": _finite_or(sep, 0.0),
    }
    total = sum(weights.values())
    score = sum(weights[k] * crit[k] for k in CRITERIA) / total
    return CandidateScore(
        source=source, score=float(score), criteria=crit, level_spearman=rho, concordance=conc,
        curve_method=method, curve_r2=float(r2), curve_reason=reason, separation=sep,
        levels=tuple(float(x) for x in lv), level_means=tuple(float(m) for m in means),
        n_trajectories=len(etas), reference=reference_source, level_distances=level_dist,
    )


def _check_weights(weights: Optional[Mapping[str, float]]) -> Dict[str, float]:
    if weights is None:
        return dict(DEFAULT_WEIGHTS)
    if not isinstance(weights, Mapping):
        raise ConfigError(f"weights must be a mapping of {', '.join(CRITERIA)} to numbers, got {weights!r}")
    unknown = sorted(set(weights) - set(CRITERIA))
    if unknown:
        raise ConfigError(f"unknown weight(s) {unknown!r}; valid: {', '.join(CRITERIA)}")
    out = {k: 0.0 for k in CRITERIA}
    for k, v in weights.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ConfigError(f"weight {k!r} must be a finite number >= 0, got {v!r}")
        out[k] = float(v)
    if sum(out.values()) <= 0.0:
        raise ConfigError(f"at least one weight must be > 0, got {dict(weights)!r}")
    return out


class AutoDegrader(CompositeDegrader):
    """Runs candidate degraders and keeps the one whose levels its reference reward
    orders best (see the module docstring for the criteria and the default).

    Args:
        candidates: ``"installed"`` (default: every registered degrader but ``auto``,
            plugins included) or registered names / :class:`Degrader` instances (a list
            inside the list becomes a composite candidate).
        cost_limit: the most AIRL runs (units of ``AIRLConfig.total_timesteps``) the
            candidates may cost together; a candidate that would pass it is skipped and
            listed in the decision (``None``: no limit). Default :data:`DEFAULT_COST_LIMIT`.
        mode: ``"select"`` (keep the best candidate) or ``"pool"`` (keep every
            candidate scoring at least ``pool_fraction`` of the best, all scored by the
            best candidate's reference reward).
        weights: weight of each criterion of :data:`CRITERIA` (missing ones are 0;
            default :data:`DEFAULT_WEIGHTS`: the two demo-distance criteria).
        curve: the phase-2 settings of the ``fit`` criterion (default ``CurveConfig()``).
        pool_fraction: in ``"pool"`` mode, the share of the best score a candidate needs.

    Example:
        >>> auto = AutoDegrader(["noise", "demo_reduction"])
        >>> auto.sources
        ('noise', 'demo_reduction')
        >>> {"noise", "weight_sparsity"} <= set(AutoDegrader().sources)  # every installed one
        True
    """

    name = "auto"
    description = ("runs candidate degraders (default: every installed one within a cost limit) and keeps the "
                   "one whose levels step away from the demos as eta grows (no ground truth)")

    def __init__(
        self,
        candidates: Sequence[Union[str, Degrader, Sequence[Any]]] = DEFAULT_CANDIDATES,
        *,
        mode: str = "select",
        weights: Optional[Mapping[str, float]] = None,
        curve: Optional[CurveConfig] = None,
        pool_fraction: float = 0.8,
        cost_limit: Optional[float] = DEFAULT_COST_LIMIT,
    ):
        if isinstance(candidates, str) and candidates == "installed":
            names = [n for n in available() if n != self.name]
            candidates = [n for n in INSTALLED_ORDER if n in names] + [n for n in names if n not in INSTALLED_ORDER]
        if isinstance(candidates, (str, Degrader)):
            raise ConfigError("AutoDegrader takes a list of candidate degraders or 'installed', got a single one")
        if cost_limit is not None and (isinstance(cost_limit, bool) or not isinstance(cost_limit, (int, float))
                                       or not 0 < cost_limit < math.inf):
            raise ConfigError(f"cost_limit must be a finite number > 0 or None, got {cost_limit!r}")
        self._cost_limit = None if cost_limit is None else float(cost_limit)
        resolved: List[Degrader] = []
        for c in candidates:
            d = resolve(c)
            if isinstance(d, AutoDegrader):
                raise ConfigError("an AutoDegrader cannot be a candidate of another AutoDegrader")
            resolved.append(d)
        if not resolved:
            raise ConfigError("AutoDegrader needs at least one candidate degrader")
        if mode not in MODES:
            raise ConfigError(f"mode must be one of {', '.join(repr(m) for m in MODES)}, got {mode!r}")
        if curve is not None and not isinstance(curve, CurveConfig):
            raise ConfigError(f"curve must be a CurveConfig, got {type(curve).__name__}")
        if isinstance(pool_fraction, bool) or not isinstance(pool_fraction, (int, float)) or not 0.0 < pool_fraction <= 1.0:
            raise ConfigError(f"pool_fraction must be a number in (0, 1], got {pool_fraction!r}")
        super().__init__(resolved)  # the composite's level layout: {"child", "source", "spec"}
        self._mode = mode
        self._weights = _check_weights(weights)
        self._curve = curve or CurveConfig()
        self._pool_fraction = float(pool_fraction)
        self._demos: Sequence[Trajectory] = ()  # what levels() last saw: the demo distances need them

    @property
    def candidates(self) -> Tuple[Degrader, ...]:
        """The candidate degraders, in order."""
        return self.children

    # prepare and run_level are the composite's: the candidates' levels, in order
    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        """The candidates' levels, in order (the demos are kept for the demo distances
        of :meth:`reference_reward`, the base class's path)."""
        self._demos = tuple(demos)
        return super().levels(demos)

    def __getstate__(self) -> Dict[str, Any]:
        state = dict(self.__dict__)
        state["_demos"] = ()  # a worker that runs a unit does not need them
        return state

    def reference_reward(self, results: Sequence[LevelResult], shared: Any) -> Tuple[Any, str]:
        """The best candidate's reference reward, chosen from all candidates' levels."""
        per = self._split(results, shared)
        decision = self.select([(s, lv, ref, src) for s, (lv, ref, src) in per.items()], demos=self._demos)
        ref, src = per[decision["chosen"]][1:]
        return ref, f"auto -> {decision['chosen']}: {src}"

    def _split(self, results: Sequence[LevelResult], shared: Any) -> Dict[str, Tuple[List[LevelResult], Any, str]]:
        own: Dict[int, List[LevelResult]] = {i: [] for i in range(len(self._children))}
        for r in results:
            i, spec = self._child_spec(r.spec)
            own[i].append(dataclasses.replace(r, spec=spec))
        out = {}
        for i, cand in enumerate(self._children):
            ref, src = cand.reference_reward(own[i], shared[i])
            out[self._sources[i]] = (own[i], ref, src)
        return out

    def config(self) -> Dict[str, Any]:
        return self._auto_config(lambda c: c.config())

    def fingerprint_config(self) -> Dict[str, Any]:
        return self._auto_config(lambda c: c.fingerprint_config())

    def _auto_config(self, child_config: Any) -> Dict[str, Any]:
        return {
            "candidates": [
                {"name": c.name, "source": s, "config": child_config(c)} for c, s in zip(self._children, self._sources)
            ],
            "mode": self._mode, "weights": dict(self._weights), "pool_fraction": self._pool_fraction,
            "cost_limit": self._cost_limit,
            "curve": {f: getattr(self._curve, f) for f in ("method", "normalize", "min_r2", "max_spearman")},
        }

    def within_cost(
        self, demos: Sequence[Trajectory], ctx: DegradationContext
    ) -> Tuple[List[Tuple[Degrader, str]], List[Dict[str, Any]], Dict[str, float]]:
        """The candidates run, in order, while their AIRL cost (a shared step that an
        earlier kept candidate names alike paid once) stays within the cost limit; the
        ones skipped with their cost; every candidate's cost. The first candidate always
        runs."""
        kept: List[Tuple[Degrader, str]] = []
        skipped: List[Dict[str, Any]] = []
        paid: set = set()
        total = 0.0
        costs: Dict[str, float] = {}
        for cand, source in zip(self._children, self._sources):
            cost = cand.airl_cost(list(demos), ctx)
            cost = 1.0 if cost is None else float(cost)
            key = cand.shared_step_key() if cand.has_shared_step else None
            if key is not None and key in paid:
                cost = max(0.0, cost - 1.0)
            costs[source] = cost
            if kept and self._cost_limit is not None and total + cost > self._cost_limit + 1e-9:
                skipped.append({"source": source, "cost": cost})
                continue
            kept.append((cand, source))
            total += cost
            if key is not None:
                paid.add(key)
        return kept, skipped, costs

    # -- selection ----------------------------------------------------------------------
    def select(
        self, candidates: Sequence[Tuple[str, Sequence[LevelResult], Any, str]], *, demos: Sequence[Trajectory] = ()
    ) -> Dict[str, Any]:
        """Score ``(source, levels, reference_reward, reference_source)`` of each
        candidate (the demo distances against ``demos``) and decide; returns the plain
        record stored in ``shared_stats["auto"]``."""
        scores = [
            score_candidate(src, flatten_levels(lv), ref, rsrc, weights=self._weights, curve=self._curve, demos=demos)
            for src, lv, ref, rsrc in candidates
        ]
        best = max(range(len(scores)), key=lambda i: (scores[i].score, -i))  # ties: the earlier
        chosen = scores[best]
        if self._mode == "pool":
            bar = self._pool_fraction * chosen.score
            kept = [s.source for s in scores if s.score > 0.0 and s.score >= bar] or [chosen.source]
        else:
            kept = [chosen.source]
        others = sorted((s for s in scores if s.source != chosen.source), key=lambda s: -s.score)
        crit = ", ".join(f"{k} {chosen.criteria[k]:.2f}" for k in CRITERIA if self._weights[k] > 0)
        why = f"{chosen.source} scored {chosen.score:.3f} ({crit})"
        if others:
            why += "; next " + ", ".join(f"{s.source} {s.score:.3f}" for s in others)
        if not demos and any(self._weights[k] > 0 for k in ("distance_order", "distance_span")):
            why += "; no demos were given, so the demo-distance criteria scored 0"
        if self._mode == "pool":
            why += f"; pooled (score >= {self._pool_fraction:g} x best): {', '.join(kept)}"
        return {
            "mode": self._mode, "chosen": chosen.source, "kept": kept, "reason": why,
            "weights": dict(self._weights), "candidates": [s.to_dict() for s in scores],
        }

    def degrade(
        self,
        demos: Sequence[Trajectory],
        ctx: DegradationContext,
        *,
        executor: Any = None,
        checkpoint_dir: Any = None,
        shared_cache: Any = None,
    ) -> DegradationOutput:
        """Run each candidate through its own ``degrade`` (checkpoints in
        ``checkpoint_dir/<source>``; candidates whose shared step is the same, such as
        noise's AIRL run and the S3RR fine-tune procedure's base run, train it once),
        score them and keep the chosen levels.

        The output's levels carry the candidate's own :class:`LevelSpec` and
        ``stats["source"]``; ``shared_stats`` holds the chosen candidate's shared stats
        (e.g. noise's AIRL run) and ``"auto"``, the scores and the decision;
        ``run_info["candidates"]`` each candidate's run info.
        """
        outputs: Dict[str, DegradationOutput] = {}
        shared_cache: Dict[str, Any] = {}  # candidates with the same shared step train it once
        kept, skipped, costs = self.within_cost(demos, ctx)
        for cand, source in kept:
            sub = None if checkpoint_dir is None else os.path.join(os.fspath(checkpoint_dir), source)
            outputs[source] = cand.degrade(demos, ctx, executor=executor, checkpoint_dir=sub,
                                           shared_cache=shared_cache)
        decision = self.select([
            (s, out.levels, out.reference_reward, out.reference_source) for s, out in outputs.items()
        ], demos=demos)
        decision["costs"] = costs
        decision["skipped"] = skipped
        if skipped:
            decision["reason"] += "; skipped over the cost limit: " + ", ".join(
                f"{k['source']} ({k['cost']:g} runs)" for k in skipped)
        chosen = outputs[decision["chosen"]]
        levels = tuple(
            dataclasses.replace(lv, stats={**dict(lv.stats or {}), "source": s})
            for s in decision["kept"]
            for lv in outputs[s].levels  # flat: DegradationOutput lists sublevels beside their level
        )
        source = f"auto -> {decision['chosen']}: {chosen.reference_source}"
        return DegradationOutput(
            levels=levels, reference_reward=chosen.reference_reward, reference_source=source,
            shared_stats={**dict(chosen.shared_stats), "auto": decision},
            run_info={**dict(chosen.run_info), "candidates": {s: dict(o.run_info) for s, o in outputs.items()}},
        )


__all__ = [
    "CRITERIA", "DEFAULT_CANDIDATES", "DEFAULT_WEIGHTS", "MODES", "AutoDegrader", "CandidateScore",
    "between_level_share", "demo_distances", "distance_span", "score_candidate", "weighted_concordance",
]
