"""Phase 3: regress R_θ so that its sum over a snippet matches σ(η) ([SSRR]).

The snippets of a batch are gathered from one flat array of all transitions and
evaluated in a single forward pass, then summed per snippet with ``index_add_``: the
work is a few large matrix products, which runs near the machine's matmul rate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, Mapping, Optional, Tuple

import numpy as np
import torch as th
from torch import nn

from s3rr_gym.config import RegressionConfig
from s3rr_gym.curve import SigmoidCurve
from s3rr_gym.data import DegradationDataset
from s3rr_gym.errors import ConfigError
from s3rr_gym.logs import current_metrics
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
    """All transitions' inputs in one tensor, with per-trajectory offsets."""

    x: th.Tensor
    offsets: np.ndarray
    lengths: np.ndarray
    etas: np.ndarray


def _flatten(reward: LearnedReward, dataset: DegradationDataset) -> _Flat:
    rows = [reward.trajectory_inputs(d.trajectory) for d in dataset]
    lengths = np.array([len(r) for r in rows], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return _Flat(
        x=th.from_numpy(np.ascontiguousarray(np.concatenate(rows, axis=0), dtype=np.float32)),
        offsets=offsets, lengths=lengths,
        etas=np.array([d.eta for d in dataset], dtype=np.float64),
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


def _l2(net: nn.Module) -> th.Tensor:
    return sum((m.weight ** 2).sum() for m in net.modules() if isinstance(m, nn.Linear))


def _flops_per_row(reward: LearnedReward) -> float:
    sizes = [reward.in_size, *reward.hidden_sizes, 1]
    return 3.0 * 2.0 * sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))  # fwd + ~2x bwd


def draw_snippets(
    flat: _Flat, curve: SigmoidCurve, config: RegressionConfig, rng: np.random.Generator, horizon: int
) -> Dict[str, np.ndarray]:
    """[SSRR] snippets: a level uniformly, a trajectory at it, L ∈ [min, max), a start.

    target = σ(η) · L / T · target_scale. Snippets longer than their trajectory are
    cut to its length.
    """
    levels = np.unique(flat.etas)
    by_level = [np.flatnonzero(flat.etas == e) for e in levels]
    n = config.n_snippets
    li = rng.integers(0, len(levels), size=n)
    traj = np.array([by_level[i][rng.integers(0, len(by_level[i]))] for i in li])
    length = rng.integers(config.snippet_min_length, config.snippet_max_length, size=n)
    length = np.minimum(length, flat.lengths[traj])
    start = (rng.random(n) * (flat.lengths[traj] - length + 1)).astype(np.int64)
    sigma = np.asarray(curve(flat.etas[traj]), dtype=np.float64)
    target = sigma * length / horizon * config.target_scale
    return {"traj": traj, "start": start, "length": length, "target": target}


def _ranking_pairs(flat: _Flat, config: RegressionConfig, rng: np.random.Generator) -> Dict[str, np.ndarray]:
    etas = flat.etas
    n = config.n_snippets
    ii = np.empty(n, dtype=np.int64)
    jj = np.empty(n, dtype=np.int64)
    count = 0
    for _ in range(100):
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
        raise ConfigError(
            f"ranking loss needs trajectory pairs with |delta eta| >= {config.ranking_min_eta_gap}; "
            f"the dataset's levels {sorted(set(etas.tolist()))} have none"
        )
    L = config.ranking_snippet_length
    la = np.minimum(L, flat.lengths[ii])
    lb = np.minimum(L, flat.lengths[jj])
    sa = (rng.random(n) * (flat.lengths[ii] - la + 1)).astype(np.int64)
    sb = (rng.random(n) * (flat.lengths[jj] - lb + 1)).astype(np.int64)
    label = (etas[jj] < etas[ii]).astype(np.int64)  # 1: the second snippet is better
    return {"a": ii, "sa": sa, "la": la, "b": jj, "sb": sb, "lb": lb, "label": label}


def _subset(d: Dict[str, np.ndarray], idx: np.ndarray) -> Dict[str, np.ndarray]:
    return {k: v[idx] for k, v in d.items()}


def _regression_loss(net, z, flat, s, idx) -> th.Tensor:
    rows, seg = _gather(flat, s["traj"][idx], s["start"][idx], s["length"][idx])
    pred = _snippet_sums(net, z, rows, seg, len(idx))
    return th.mean((pred - th.from_numpy(s["target"][idx]).to(pred.dtype)) ** 2)


def _ranking_loss(net, z, flat, s, idx) -> th.Tensor:
    ra, sega = _gather(flat, s["a"][idx], s["sa"][idx], s["la"][idx])
    rb, segb = _gather(flat, s["b"][idx], s["sb"][idx], s["lb"][idx])
    logits = th.stack([_snippet_sums(net, z, ra, sega, len(idx)), _snippet_sums(net, z, rb, segb, len(idx))], 1)
    return nn.functional.cross_entropy(logits, th.from_numpy(s["label"][idx]))


def _rows_per_item(s: Dict[str, np.ndarray]) -> float:
    if "length" in s:
        return float(np.mean(s["length"]))
    return float(np.mean(s["la"] + s["lb"]))


def regress(
    reward: LearnedReward,
    dataset: DegradationDataset,
    curve: SigmoidCurve,
    config: RegressionConfig,
    *,
    seed: int,
    progress: Optional[ProgressFn] = None,
) -> RegressionResult:
    """Train every member of ``reward`` in place and return it with statistics.

    ``reward``'s input standardisation is set from the dataset when
    ``config.normalize_inputs``. Randomness comes from ``seed`` only (explicit
    ``numpy`` and ``torch`` generators); the global RNGs are not touched.
    """
    if len(dataset) == 0:
        raise ConfigError("the degradation dataset is empty")
    started = time.perf_counter()
    old_threads = th.get_num_threads()
    if config.torch_threads is not None:
        th.set_num_threads(config.torch_threads)
    try:
        flat = _flatten(reward, dataset)
        if config.normalize_inputs:
            mean = flat.x.mean(0)
            std = flat.x.std(0)
            std = th.where(std > 1e-6, std, th.ones_like(std))
            reward.input_mean.copy_(mean)
            reward.input_std.copy_(std)
        z = ((flat.x - reward.input_mean) / reward.input_std).contiguous()
        horizon = config.horizon or int(flat.lengths.max())
        seeds = np.random.SeedSequence(seed).spawn(reward.ensemble_size)
        loss_fn = _regression_loss if config.loss == "regression" else _ranking_loss
        metrics = current_metrics()  # TensorBoard scalars when the fit asked for them
        members = []
        total_flops = 0.0
        row_flops = _flops_per_row(reward)
        for mi, (net, ss) in enumerate(zip(reward.members, seeds)):
            rng = np.random.default_rng(ss)
            gen = th.Generator().manual_seed(int(ss.generate_state(1)[0]))
            _init_member(net, config.init_std, gen)
            snippets = (
                draw_snippets(flat, curve, config, rng, horizon)
                if config.loss == "regression" else _ranking_pairs(flat, config, rng)
            )
            perm = rng.permutation(config.n_snippets)
            n_val = int(round(config.validation_fraction * config.n_snippets))
            val_idx, train_idx = perm[:n_val], perm[n_val:]
            opt = th.optim.Adam(net.parameters(), lr=config.learning_rate)
            net.train()
            losses = []
            t0 = time.perf_counter()
            for it in range(config.iterations):
                idx = train_idx[rng.integers(0, len(train_idx), size=config.batch_size)]
                loss = loss_fn(net, z, flat, snippets, idx)
                total = loss + config.l2 * _l2(net) if config.l2 > 0 else loss
                opt.zero_grad(set_to_none=True)
                total.backward()
                opt.step()
                losses.append(loss.item())
                if metrics is not None and ((it + 1) % 50 == 0 or it + 1 == config.iterations):
                    metrics.scalar(f"regression/member_{mi}/train_loss", float(np.mean(losses[-50:])), it + 1)
                if progress is not None and ((it + 1) % 50 == 0 or it + 1 == config.iterations):
                    progress(f"regression: member {mi + 1}/{reward.ensemble_size}", it + 1, config.iterations)
            wall = time.perf_counter() - t0
            net.eval()
            val_loss = float("nan")
            if len(val_idx):
                with th.no_grad():
                    chunks = np.array_split(val_idx, max(1, len(val_idx) // 256))
                    val_loss = float(np.mean([float(loss_fn(net, z, flat, snippets, c)) for c in chunks]))
            if metrics is not None and np.isfinite(val_loss):
                metrics.scalar(f"regression/member_{mi}/val_loss", val_loss, config.iterations)
            flops = row_flops * _rows_per_item(snippets) * config.batch_size * config.iterations
            total_flops += flops
            tail = losses[-max(1, len(losses) // 10):]
            members.append({
                "train_loss_first": losses[0], "train_loss_last": float(np.mean(tail)),
                "val_loss": val_loss, "wall_s": wall, "iterations": config.iterations,
                "gflops_per_s": flops / wall / 1e9 if wall > 0 else float("nan"),
            })
    finally:
        th.set_num_threads(old_threads)
    reward.eval()
    return RegressionResult(reward, tuple(members), time.perf_counter() - started, total_flops)
