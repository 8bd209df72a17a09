"""Phase 3: regress R_θ so that its sum over a snippet matches σ(η) ([SSRR]).

Two formulations of the same loss (``RegressionConfig.formulation``):

* ``"gather"`` (SSRR's): each step draws ``batch_size`` snippets from a fixed pool,
  gathers their transitions from one flat array of all transitions, evaluates them in
  one forward pass and sums them per snippet with ``index_add_``. A state covered by
  several snippets is evaluated once per snippet: at SSRR's defaults a step pushes
  ~17,600 rows (64 snippets × ~275 states) through the net.
* ``"prefix"``: a snippet's sum is a difference of prefix sums of per-state rewards,
  so each step evaluates a few whole trajectories once (``trajectories_per_batch`` ×
  ~1,000 rows), takes their cumulative sums, and reads the ``batch_size`` snippets
  drawn on those trajectories off them. Same loss and gradient for the same snippets
  (tested), a fraction of the work.

The loss is the snippet regression (SSRR), the Bradley-Terry ranking of snippet
pairs (T-REX), or their weighted sum; the demos can join as an extra level above
every degraded one (``use_demos``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch as th
from torch import nn

from s3rr_gym.config import RegressionConfig
from s3rr_gym.errors import ConfigError
from s3rr_gym.logs import current_metrics
from s3rr_gym.phase1.dataset import DegradationDataset
from s3rr_gym.phase2.curve import SigmoidCurve
from s3rr_gym.reward import LearnedReward

ProgressFn = Callable[[str, int, int], None]


@dataclass(frozen=True)
class RegressionResult:
    """The regressed ensemble and per-member statistics."""

    reward: LearnedReward
    members: Tuple[Mapping[str, Any], ...]
    wall_s: float
    flops: float

    @property
    def gflops_per_s(self) -> float:
        return self.flops / self.wall_s / 1e9 if self.wall_s > 0 else float("nan")


@dataclass
class _Flat:
    """All transitions' inputs in one tensor, with per-trajectory offsets.

    ``sigma`` (set by :func:`regress`) is each trajectory's curve value σ: σ(η) for
    degradation data, the demo target for demos (``None``: use the curve directly).
    """

    x: th.Tensor
    offsets: np.ndarray
    lengths: np.ndarray
    etas: np.ndarray
    is_demo: Optional[np.ndarray] = None
    sigma: Optional[np.ndarray] = None
    ended_early: Optional[np.ndarray] = None


def _flatten(
    reward: LearnedReward, dataset: DegradationDataset, demos: Sequence[Any] = (), demo_eta: float = -1.0
) -> _Flat:
    trajs = [d.trajectory for d in dataset] + list(demos)
    rows = [reward.trajectory_inputs(t) for t in trajs]
    lengths = np.array([len(r) for r in rows], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return _Flat(
        x=th.from_numpy(np.ascontiguousarray(np.concatenate(rows, axis=0), dtype=np.float32)),
        offsets=offsets, lengths=lengths,
        etas=np.array([d.eta for d in dataset] + [demo_eta] * len(demos), dtype=np.float64),
        is_demo=np.array([False] * len(dataset) + [True] * len(demos)),
        ended_early=np.array([bool(getattr(t, "terminal", False)) for t in trajs])
        & (lengths < int(lengths.max())),
    )


def _init_member(member: nn.Module, std: float, gen: th.Generator) -> None:
    for m in member.modules():
        if isinstance(m, nn.Linear):
            with th.no_grad():
                m.weight.normal_(0.0, std, generator=gen)
                m.bias.zero_()


def _gather(flat: _Flat, traj: np.ndarray, start: np.ndarray, length: np.ndarray) -> Tuple[th.Tensor, th.Tensor]:
    """Row indices of the snippets' transitions and each row's snippet id."""
    begin = flat.offsets[traj] + start
    seg = np.repeat(np.arange(len(length)), length)
    within = np.arange(int(length.sum())) - np.repeat(np.cumsum(length) - length, length)
    return th.from_numpy(np.repeat(begin, length) + within), th.from_numpy(seg)


def _snippet_sums(net: nn.Module, z: th.Tensor, rows: th.Tensor, seg: th.Tensor, n: int) -> th.Tensor:
    out = net(z.index_select(0, rows)).squeeze(-1)
    return th.zeros(n, dtype=out.dtype).index_add_(0, seg, out)


class _Prefix:
    """One forward pass over whole trajectories; snippet sums from prefix sums.

    The prefix sums are taken in float64: over a 1,000-state trajectory a float32
    cumulative sum would lose digits that a difference of two of them needs.
    """

    def __init__(self, net: nn.Module, z: th.Tensor, flat: _Flat, trajs: np.ndarray):
        trajs = np.unique(trajs)
        lengths = flat.lengths[trajs]
        rows = np.concatenate([np.arange(o, o + n) for o, n in zip(flat.offsets[trajs], lengths)])
        out = net(z.index_select(0, th.from_numpy(rows))).squeeze(-1)
        self.dtype = out.dtype
        self.cum = th.cat([out.new_zeros(1, dtype=th.float64), th.cumsum(out.double(), 0)])
        base = np.zeros(len(flat.lengths), dtype=np.int64)
        base[trajs] = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        self.base = base
        self.rows = len(rows)

    def sums(self, traj: np.ndarray, start: np.ndarray, length: np.ndarray) -> th.Tensor:
        b = th.from_numpy(self.base[traj] + start)
        e = th.from_numpy(self.base[traj] + start + length)
        return (self.cum[e] - self.cum[b]).to(self.dtype)


def _l2(net: nn.Module) -> th.Tensor:
    return sum((m.weight ** 2).sum() for m in net.modules() if isinstance(m, nn.Linear))


def _flops_per_row(reward: LearnedReward) -> float:
    sizes = [reward.in_size, *reward.hidden_sizes, 1]
    return 3.0 * 2.0 * sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))  # fwd + ~2x bwd


# -- sampling -------------------------------------------------------------------------


def _levels(flat: _Flat) -> Tuple[np.ndarray, List[np.ndarray]]:
    levels = np.unique(flat.etas)
    return levels, [np.flatnonzero(flat.etas == e) for e in levels]


def _pick_trajectories(flat: _Flat, n: int, rng: np.random.Generator) -> np.ndarray:
    """[SSRR]: a level uniformly, then a trajectory at it (``n`` times)."""
    levels, by_level = _levels(flat)
    li = rng.integers(0, len(levels), size=n)
    return np.array([by_level[i][rng.integers(0, len(by_level[i]))] for i in li], dtype=np.int64)


def _sigma(flat: _Flat, curve: SigmoidCurve, traj: np.ndarray) -> np.ndarray:
    if flat.sigma is not None:
        return flat.sigma[traj]
    return np.asarray(curve(flat.etas[traj]), dtype=np.float64)


def _windows(
    flat: _Flat, traj: np.ndarray, lo: int, hi: Optional[int], rng: np.random.Generator
) -> Tuple[np.ndarray, np.ndarray]:
    """(start, length) of one window per entry of ``traj``: L ∈ [lo, hi) (``hi=None``:
    L = lo), cut to the trajectory's length, start uniform."""
    n = len(traj)
    length = rng.integers(lo, hi, size=n) if hi is not None else np.full(n, lo, dtype=np.int64)
    length = np.minimum(length, flat.lengths[traj])
    start = (rng.random(n) * (flat.lengths[traj] - length + 1)).astype(np.int64)
    return start, length


def draw_snippets(
    flat: _Flat, curve: SigmoidCurve, config: RegressionConfig, rng: np.random.Generator, horizon: int,
    *, traj: Optional[np.ndarray] = None, n: Optional[int] = None,
) -> Dict[str, np.ndarray]:
    """[SSRR] snippets: a level uniformly, a trajectory at it, L ∈ [min, max), a start.

    target = σ(η) · L / T · target_scale. Snippets longer than their trajectory are
    cut to its length. ``traj`` gives each snippet's trajectory instead (the prefix
    formulation draws its snippets on the few trajectories of a step).
    """
    if traj is None:
        traj = _pick_trajectories(flat, config.n_snippets if n is None else n, rng)
    start, length = _windows(flat, traj, config.snippet_min_length, config.snippet_max_length, rng)
    target = _sigma(flat, curve, traj) * length / horizon * config.target_scale
    return {"traj": traj, "start": start, "length": length, "target": target}


def _ranking_pairs(flat: _Flat, config: RegressionConfig, rng: np.random.Generator, n: Optional[int] = None,
                   pool: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
    """Pairs of ``ranking_snippet_length`` snippets from trajectories at least
    ``ranking_min_eta_gap`` apart in η; label 1 when the second is the better one.

    Trajectories are uniform over the dataset, or over the trajectory pairs ``pool``
    (``(P, 2)``) when given.
    """
    etas = flat.etas
    n = config.n_snippets if n is None else n
    if pool is not None:
        k = rng.integers(0, len(pool), size=n)
        ii, jj = pool[k, 0], pool[k, 1]
    else:
        ii, jj = _far_pairs(flat, config, rng, n, uniform_levels=False)
    L = config.ranking_snippet_length
    sa, la = _windows(flat, ii, L, None, rng)
    sb, lb = _windows(flat, jj, L, None, rng)
    label = (etas[jj] < etas[ii]).astype(np.int64)  # 1: the second snippet is better
    return {"a": ii, "sa": sa, "la": la, "b": jj, "sb": sb, "lb": lb, "label": label}


def _far_pairs(flat: _Flat, config: RegressionConfig, rng: np.random.Generator, n: int,
               *, uniform_levels: bool) -> Tuple[np.ndarray, np.ndarray]:
    """``n`` trajectory pairs with |Δη| ≥ the gap (trajectories uniform, or levels
    uniform then a trajectory at each)."""
    etas = flat.etas
    ii = np.empty(n, dtype=np.int64)
    jj = np.empty(n, dtype=np.int64)
    count = 0
    for _ in range(100):
        if uniform_levels:
            a, b = _pick_trajectories(flat, 4 * n, rng), _pick_trajectories(flat, 4 * n, rng)
        else:
            a = rng.integers(0, len(etas), size=4 * n)
            b = rng.integers(0, len(etas), size=4 * n)
        ok = np.abs(etas[a] - etas[b]) >= config.ranking_min_eta_gap
        a, b = a[ok], b[ok]
        take = min(n - count, len(a))
        ii[count:count + take], jj[count:count + take] = a[:take], b[:take]
        count += take
        if count == n:
            break
    if count < n:
        levels = etas if flat.is_demo is None else etas[~flat.is_demo]
        raise ConfigError(
            f"ranking loss needs trajectory pairs with |delta eta| >= {config.ranking_min_eta_gap}; "
            f"the dataset's levels {sorted(set(levels.tolist()))} have none"
        )
    return ii, jj


def _subset(d: Dict[str, np.ndarray], idx: np.ndarray) -> Dict[str, np.ndarray]:
    return {k: v[idx] for k, v in d.items()}


# -- losses -------------------------------------------------------------------------
# A "batch" is {"reg": snippets, "rank": pairs} (either may be absent); the sums come
# from gathering the snippets' rows or from prefix sums of whole trajectories.


def _batch_trajectories(batch: Mapping[str, Dict[str, np.ndarray]]) -> np.ndarray:
    parts = []
    if "reg" in batch:
        parts.append(batch["reg"]["traj"])
    if "rank" in batch:
        parts += [batch["rank"]["a"], batch["rank"]["b"]]
    return np.concatenate(parts)


def _batch_loss(
    net: nn.Module, z: th.Tensor, flat: _Flat, batch: Mapping[str, Dict[str, np.ndarray]],
    config: RegressionConfig, *, prefix: bool,
) -> Tuple[th.Tensor, int]:
    """The configured loss of one batch and the rows it pushed through the net."""
    if prefix:
        p = _Prefix(net, z, flat, _batch_trajectories(batch))
        sums, rows = p.sums, p.rows
    else:
        counted = [0]

        def sums(traj, start, length):
            r, seg = _gather(flat, traj, start, length)
            counted[0] += len(r)
            return _snippet_sums(net, z, r, seg, len(traj))

        rows = None
    terms = []
    if "reg" in batch:
        s = batch["reg"]
        pred = sums(s["traj"], s["start"], s["length"])
        reg = th.mean((pred - th.from_numpy(s["target"]).to(pred.dtype)) ** 2)
        terms.append(reg)
    if "rank" in batch:
        s = batch["rank"]
        logits = th.stack([sums(s["a"], s["sa"], s["la"]), sums(s["b"], s["sb"], s["lb"])], 1)
        rank = nn.functional.cross_entropy(logits, th.from_numpy(s["label"]))
        terms.append(rank if config.loss == "ranking" else config.ranking_weight * rank)
    loss = terms[0] if len(terms) == 1 else terms[0] + terms[1]
    return loss, (counted[0] if rows is None else rows)


def _regression_loss(net, z, flat, s, idx) -> th.Tensor:
    """SSRR's loss of the snippets ``s[idx]`` by gathering (kept for callers and tests)."""
    rows, seg = _gather(flat, s["traj"][idx], s["start"][idx], s["length"][idx])
    pred = _snippet_sums(net, z, rows, seg, len(idx))
    return th.mean((pred - th.from_numpy(s["target"][idx]).to(pred.dtype)) ** 2)


def _uses(config: RegressionConfig) -> Tuple[bool, bool]:
    return config.loss in ("regression", "both"), config.loss in ("ranking", "both")


class _GatherSampler:
    """SSRR's recipe: a fixed pool of ``n_snippets`` snippets (and/or pairs), 80/20
    split; each step draws ``batch_size`` of the training share."""

    def __init__(self, flat, curve, config, rng, horizon):
        use_reg, use_rank = _uses(config)
        self.pools: Dict[str, Dict[str, np.ndarray]] = {}
        if use_reg:
            self.pools["reg"] = draw_snippets(flat, curve, config, rng, horizon)
        if use_rank:
            self.pools["rank"] = _ranking_pairs(flat, config, rng)
        perm = rng.permutation(config.n_snippets)
        n_val = int(round(config.validation_fraction * config.n_snippets))
        self.val_idx, self.train_idx = perm[:n_val], perm[n_val:]
        self.config = config

    def batch(self, rng: np.random.Generator) -> Dict[str, Dict[str, np.ndarray]]:
        idx = self.train_idx[rng.integers(0, len(self.train_idx), size=self.config.batch_size)]
        return {k: _subset(v, idx) for k, v in self.pools.items()}

    def validation(self) -> List[Dict[str, Dict[str, np.ndarray]]]:
        if not len(self.val_idx):
            return []
        chunks = np.array_split(self.val_idx, max(1, len(self.val_idx) // 256))
        return [{k: _subset(v, c) for k, v in self.pools.items()} for c in chunks]


class _PrefixSampler:
    """Each step: ``trajectories_per_batch`` trajectories (a level uniformly, then a
    trajectory at it; for the ranking loss, pairs of them |Δη| ≥ the gap apart) and
    ``batch_size`` fresh snippets (and/or pairs) on them. Validation: a fixed set of
    ``validation_fraction × n_snippets`` snippets over the whole dataset."""

    def __init__(self, flat, curve, config, rng, horizon):
        self.flat, self.curve, self.config, self.horizon = flat, curve, config, horizon
        self.use_reg, self.use_rank = _uses(config)
        n_val = int(round(config.validation_fraction * config.n_snippets))
        self.val: Dict[str, Dict[str, np.ndarray]] = {}
        if n_val:
            if self.use_reg:
                self.val["reg"] = draw_snippets(flat, curve, config, rng, horizon, n=n_val)
            if self.use_rank:
                self.val["rank"] = _ranking_pairs(flat, config, rng, n=n_val)
        if self.use_rank:
            _far_pairs(flat, config, rng, 1, uniform_levels=True)  # fail early without pairs

    def batch(self, rng: np.random.Generator) -> Dict[str, Dict[str, np.ndarray]]:
        cfg, k, out = self.config, self.config.trajectories_per_batch, {}
        if self.use_rank:
            a, b = _far_pairs(self.flat, cfg, rng, max(1, k // 2), uniform_levels=True)
            out["rank"] = _ranking_pairs(self.flat, cfg, rng, n=cfg.batch_size, pool=np.stack([a, b], 1))
            pool = np.concatenate([a, b])  # "both": the regression shares the pass
        else:
            pool = _pick_trajectories(self.flat, k, rng)
        if self.use_reg:
            traj = pool[rng.integers(0, len(pool), size=cfg.batch_size)]
            out["reg"] = draw_snippets(self.flat, self.curve, cfg, rng, self.horizon, traj=traj)
        return out

    def validation(self) -> List[Dict[str, Dict[str, np.ndarray]]]:
        return [self.val] if self.val else []


# -- subnormal floats --------------------------------------------------------------------


def denormals_flushed() -> bool:
    """Whether this thread flushes subnormal float32 results to zero (FTZ/DAZ)."""
    tiny = th.tensor([1e-30], dtype=th.float32)
    return bool((tiny * th.tensor([1e-10], dtype=th.float32))[0] == 0)


class flush_denormals:
    """Context manager: ``torch.set_flush_denormal(True)`` inside, the caller's
    setting restored on exit (a no-op where the CPU does not support it)."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled

    def __enter__(self) -> "flush_denormals":
        self.old = denormals_flushed()
        if self.enabled and not self.old:
            th.set_flush_denormal(True)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.enabled and not self.old:
            th.set_flush_denormal(False)


#: Magnitude below which a weight or an Adam moment is set to zero after each step.
#: Units that are dead for the whole dataset get no gradient from the loss, only the
#: L2 term's 2·l2·W; Adam divides it by a second moment that still remembers earlier,
#: larger gradients, so their weights decay exponentially -- through the tiny normal
#: floats (whose products with activations and gradients are subnormal) into the
#: subnormal range itself. A float32 product involving a subnormal is far slower on
#: x86 (``benchmarks/results/regression.json``), and ``torch.set_flush_denormal`` only reaches the calling thread, not torch's
#: intra-op workers. Below 1e-20 a weight is far under float32's resolution of any
#: sum it enters (live weights are > 1e-6), so zeroing it changes no output.
TINY = 1e-20


def _zero_tiny_(net: nn.Module, opt: th.optim.Optimizer) -> None:
    with th.no_grad():
        for p in net.parameters():
            tensors = [p] + [v for v in opt.state.get(p, {}).values() if th.is_tensor(v) and v.shape == p.shape]
            for t in tensors:
                t.masked_fill_(t.abs() < TINY, 0.0)


# -- the regression -------------------------------------------------------------------


def _demo_setup(flat: _Flat, curve: SigmoidCurve, config: RegressionConfig) -> Dict[str, Any]:
    """Per-trajectory σ, the demos' at ``max σ(levels) + demo_margin · (max − min)``."""
    deg = ~flat.is_demo
    sigma = np.asarray(curve(flat.etas), dtype=np.float64)
    info: Dict[str, Any] = {"n_demos": int(flat.is_demo.sum())}
    if flat.is_demo.any():
        level_sigma = np.asarray(curve(np.unique(flat.etas[deg])), dtype=np.float64)
        hi, lo = float(level_sigma.max()), float(level_sigma.min())
        target = hi + config.demo_margin * (hi - lo)
        sigma[flat.is_demo] = target
        info.update(demo_sigma=target, demo_eta=float(flat.etas[flat.is_demo][0]))
    offset = survival_offset(flat.ended_early, config)
    info["survival_offset"] = offset
    flat.sigma = sigma + offset
    return info


def survival_offset(ended_early: Optional[np.ndarray], config: RegressionConfig) -> float:
    """What is added to every trajectory's σ target (per step): ``config.survival_offset``,
    or with ``None`` 1.0 when some trajectory ended by termination before the longest one
    (the body fell) and 0 otherwise. With a positive offset every step of every level earns
    a positive target, so the learned reward pays for staying alive and an episode that
    ends early sums to less than one that runs on at the same level; episodes of one
    length (HalfCheetah) are unchanged (0)."""
    if config.survival_offset is not None:
        return float(config.survival_offset)
    return 1.0 if ended_early is not None and bool(np.any(ended_early)) else 0.0


def regress(
    reward: LearnedReward,
    dataset: DegradationDataset,
    curve: SigmoidCurve,
    config: RegressionConfig,
    *,
    seed: int,
    progress: Optional[ProgressFn] = None,
    demos: Optional[Sequence[Any]] = None,
    torch_threads: Optional[int] = None,
) -> RegressionResult:
    """Train every member of ``reward`` in place and return it with statistics.

    ``reward``'s input standardisation is set from the dataset (and the demos, when
    they join) when ``config.normalize_inputs``. Randomness comes from ``seed`` only
    (explicit ``numpy`` and ``torch`` generators); the global RNGs are not touched.

    Args:
        reward: the ensemble to train (its members are re-initialised).
        dataset: the degradation data with their η.
        curve: the fitted degradation curve σ(η).
        config: the phase's settings.
        seed: the only source of randomness.
        progress: ``progress(label, done, total)`` every 50 steps.
        demos: the user's demos (imitation ``Trajectory`` objects). They join the
            regression as an extra level above every degraded one when
            ``config.use_demos``; otherwise they are ignored.
        torch_threads: ``torch.set_num_threads`` during the regression (the caller's
            setting is restored); ``None``: the deprecated ``config.torch_threads``,
            else torch's setting as it is.
    """
    if len(dataset) == 0:
        raise ConfigError("the degradation dataset is empty")
    started = time.perf_counter()
    old_threads = th.get_num_threads()
    threads = torch_threads if torch_threads is not None else config.torch_threads  # the latter deprecated
    if threads is not None:
        th.set_num_threads(int(threads))
    try:
        with flush_denormals(config.flush_denormal):
            return _regress(reward, dataset, curve, config, seed, progress,
                            list(demos) if (demos is not None and config.use_demos) else [], started)
    finally:
        th.set_num_threads(old_threads)


def _regress(reward, dataset, curve, config, seed, progress, demos, started) -> RegressionResult:
    levels = np.array(dataset.levels, dtype=np.float64)
    # the demos' η only orders them for the ranking loss: below every level by more than
    # the gap, so every (demo, level) pair qualifies whatever the rounding
    demo_eta = float(levels.min()) - max(2.0 * config.ranking_min_eta_gap, 0.1)
    flat = _flatten(reward, dataset, demos, demo_eta)
    demo_info = _demo_setup(flat, curve, config)
    if config.normalize_inputs:
        rows = flat.x
        if config.normalize_by == "demos" and flat.is_demo is not None and flat.is_demo.any():
            rows = flat.x[th.from_numpy(np.repeat(flat.is_demo, flat.lengths))]
        mean = rows.mean(0)
        std = rows.std(0)
        if config.normalize_by == "demos":  # a dimension the demos hold (nearly) constant: a relative floor
            floor = max(1e-6, 1e-2 * float(std.mean()))
            std = th.clamp(std, min=floor)
        else:
            std = th.where(std > 1e-6, std, th.ones_like(std))
        reward.input_mean.copy_(mean)
        reward.input_std.copy_(std)
    z = ((flat.x - reward.input_mean) / reward.input_std).contiguous()
    horizon = config.horizon or int(flat.lengths.max())
    seeds = np.random.SeedSequence(seed).spawn(reward.ensemble_size)
    prefix = config.formulation == "prefix"
    metrics = current_metrics()  # TensorBoard scalars when the fit asked for them
    members = []
    total_flops = 0.0
    row_flops = _flops_per_row(reward)
    for mi, (net, ss) in enumerate(zip(reward.members, seeds)):
        rng = np.random.default_rng(ss)
        gen = th.Generator().manual_seed(int(ss.generate_state(1)[0]))
        _init_member(net, config.init_std, gen)
        sampler = (_PrefixSampler if prefix else _GatherSampler)(flat, curve, config, rng, horizon)
        opt = th.optim.Adam(net.parameters(), lr=config.learning_rate)
        net.train()
        losses = []
        rows_total = 0
        t0 = time.perf_counter()
        for it in range(config.iterations):
            loss, rows = _batch_loss(net, z, flat, sampler.batch(rng), config, prefix=prefix)
            rows_total += rows
            total = loss + config.l2 * _l2(net) if config.l2 > 0 else loss
            opt.zero_grad(set_to_none=True)
            total.backward()
            opt.step()
            if config.flush_denormal:
                _zero_tiny_(net, opt)
            losses.append(loss.item())
            if metrics is not None and ((it + 1) % 50 == 0 or it + 1 == config.iterations):
                metrics.scalar(f"regression/member_{mi}/train_loss", float(np.mean(losses[-50:])), it + 1)
            if progress is not None and ((it + 1) % 50 == 0 or it + 1 == config.iterations):
                progress(f"regression: member {mi + 1}/{reward.ensemble_size}", it + 1, config.iterations)
        wall = time.perf_counter() - t0
        net.eval()
        val_loss = float("nan")
        val = sampler.validation()
        if val:
            with th.no_grad():
                val_loss = float(np.mean([float(_batch_loss(net, z, flat, v, config, prefix=prefix)[0]) for v in val]))
        if metrics is not None and np.isfinite(val_loss):
            metrics.scalar(f"regression/member_{mi}/val_loss", val_loss, config.iterations)
        flops = row_flops * rows_total
        total_flops += flops
        tail = losses[-max(1, len(losses) // 10):]
        members.append({
            "train_loss_first": losses[0], "train_loss_last": float(np.mean(tail)),
            "val_loss": val_loss, "wall_s": wall, "iterations": config.iterations,
            "rows_per_iteration": rows_total / max(1, config.iterations),
            "gflops_per_s": flops / wall / 1e9 if wall > 0 else float("nan"),
            **demo_info,
        })
    reward.eval()
    return RegressionResult(reward, tuple(members), time.perf_counter() - started, total_flops)
