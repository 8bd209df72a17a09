"""Issue 11/12 benchmark of phase 3: formulations, subnormal floats, demos, losses.

On ONE cached dataset (``benchmarks/phase3_data.py``: 10 suboptimal HalfCheetah-v4
demos, a noise-degrader fit at 300k AIRL steps, a held-out set of PPO checkpoints +
random + backward runners), each run regresses one ensemble member from scratch and
records its wall time, its GFLOP/s over the run and per 50-iteration window (a
100-iteration timing from initialisation cannot see a slowdown that sets in later),
its validation loss, and the Pearson / Spearman of learned vs true return on the
held-out set (AIRL's own g beside it). Stages:

* ``denormal``: where subnormal floats arise -- a census of parameters, gradients,
  Adam's moments and activations every 100 iterations of today's phase 3 (wall-clock
  rate; the machine was shared);
* ``formulation``: SSRR's gather (with the fix) and the prefix-sum formulation at 1, 2
  and 4 trajectories a step; ``noflush``: prefix at 2 without the fix, 3,000 iterations
  (the collapse in CPU time, and weights with subnormals for the numpy predictor's
  check); ``collapsed``: one gather step through those weights vs the same weights
  flushed (with the noflush run's onset this estimates today's full 3,000 iterations,
  which would take ~50 CPU-minutes to run);
* ``demos``: the demos as an extra level at ``demo_margin`` 0 and 0.5; ``extra``: margin
  1, ranking without L2, both with demos at 0.5; ``loss``: ranking / both, with and
  without demos; ``default``: phase 3 with 3 members and the demos, at ``--iterations``
  (3,000 by default: the package default when it ran; the default is 500 now).

Timings are CPU seconds of the process (one torch thread), which a shared machine
disturbs far less than wall time; both are recorded. Results go to ``--out`` (default
``benchmarks/results/regression.json``), rewritten after every run (with a partial
record every 250 iterations), plus a ``summary``. The committed JSON came from::

    nice -n 5 python benchmarks/phase3_data.py                 # once, ~10 min
    nice -n 5 python benchmarks/regression.py --stages denormal --census-iterations 1500
    nice -n 5 python benchmarks/regression.py --stages formulation noflush demos loss
    nice -n 5 python benchmarks/regression.py --stages collapsed extra default
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

import numpy as np
import torch as th
from scipy import stats

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine_info, write_doc  # noqa: E402
from benchmarks.phase3_data import DATA, load_heldout  # noqa: E402
from s3rr_gym import LearnedReward, RegressionConfig  # noqa: E402
from s3rr_gym.phase1.dataset import DegradationDataset, DegradedTrajectory  # noqa: E402
from s3rr_gym.phase2.curve import SigmoidCurve  # noqa: E402
from s3rr_gym.phase3.regression import (  # noqa: E402
    _batch_loss,
    _demo_setup,
    _flatten,
    _flops_per_row,
    _GatherSampler,
    _init_member,
    _l2,
    _zero_tiny_,
    regress,
)

ENV = "HalfCheetah-v4"
OUT = ROOT / "benchmarks" / "results" / "regression.json"


def load_data(folder: Path = DATA) -> Dict[str, Any]:
    from imitation.data.types import TrajectoryWithRew

    fit = folder / "fit"
    with np.load(fit / "dataset.npz", allow_pickle=False) as z:
        eta, ref = z["eta"], z["reference_return"]
        items = [
            DegradedTrajectory(
                eta=float(eta[i]), reference_return=float(ref[i]), source=str(z["source"][i]),
                trajectory=TrajectoryWithRew(obs=z[f"obs_{i}"], acts=z[f"acts_{i}"], infos=None, terminal=False,
                                             rews=z[f"rews_{i}"]),
            )
            for i in range(len(eta))
        ]
    with np.load(folder / "demos.npz", allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        demos = [TrajectoryWithRew(obs=z[f"obs_{i}"], acts=z[f"acts_{i}"], infos=None, terminal=False,
                                   rews=z[f"rews_{i}"]) for i in range(meta["n_episodes"])]
    held, labels = load_heldout(folder)
    g = json.loads((folder / "g_heldout.json").read_text())
    return {
        "dataset": DegradationDataset(items), "curve": SigmoidCurve.from_dict(json.loads((fit / "curve.json").read_text())),
        "demos": demos, "heldout": held, "labels": labels, "g": g, "demo_meta": meta,
    }


def _spaces():
    import gymnasium as gym

    env = gym.make(ENV)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def correlations(reward: Any, trajs, true: np.ndarray) -> Dict[str, float]:
    learned = np.array([reward.trajectory_return(t) for t in trajs])
    return {"pearson": float(stats.pearsonr(learned, true)[0]), "spearman": float(stats.spearmanr(learned, true)[0])}


class Bench:
    def __init__(self, out: Path, data: Mapping[str, Any]):
        self.out, self.data = out, data
        self.obs_space, self.act_space = _spaces()
        self.true = np.array([float(np.sum(t.rews)) for t in data["heldout"]])
        self.results: Dict[str, Any] = json.loads(out.read_text()) if out.is_file() else {}
        g = data["g"]
        ds = data["dataset"]
        self.results.update({
            "machine": machine_info(),
            "data": {
                "folder": str(DATA), "trajectories": len(ds), "levels": len(ds.levels),
                "transitions": int(sum(len(d.trajectory) for d in ds)),
                "demos": {"n": len(data["demos"]), "mean_return": data["demo_meta"]["mean_return"]},
                "true_return_by_level": dict(zip(map(str, ds.level_means("true")[0]), ds.level_means("true")[1])),
                "heldout": {"n": len(self.true), "true_min": float(self.true.min()), "true_max": float(self.true.max())},
                "airl_g_heldout": {
                    "pearson": float(stats.pearsonr(g["g_return"], g["true_return"])[0]),
                    "spearman": float(stats.spearmanr(g["g_return"], g["true_return"])[0]),
                },
                "curve": data["curve"].to_dict(),
            },
        })
        self.results.setdefault("runs", {})
        self.save()

    def save(self) -> None:
        write_doc(self.out, self.results)

    def run(self, name: str, seed: int, *, demos: bool = False, **overrides: Any) -> Dict[str, Any]:
        key = f"{name}/seed{seed}"
        if key in self.results["runs"] and "heldout" in self.results["runs"][key]:
            return self.results["runs"][key]
        cfg = RegressionConfig(**{"ensemble_size": 1, "torch_threads": 1, **overrides})
        reward = LearnedReward(self.obs_space, self.act_space, hidden_sizes=cfg.hidden_sizes,
                               ensemble_size=cfg.ensemble_size, env_id=ENV, negative_slope=cfg.negative_slope)
        stamps: List[float] = []
        cpu_stamps: List[float] = []

        def progress(label: str, done: int, total: int) -> None:
            stamps.append(time.perf_counter())
            cpu_stamps.append(time.process_time())
            if done % 250 == 0:  # partial record: a killed run still leaves its rate so far
                self.results["runs"][key + "/partial"] = {
                    "iterations_done": done, "wall_s": stamps[-1] - t_start, "cpu_s": cpu_stamps[-1] - cpu0,
                    "wall_stamps": [t - t_start for t in stamps], "cpu_stamps": [c - cpu0 for c in cpu_stamps],
                }
                self.save()

        th.set_flush_denormal(False)  # every run starts from IEEE behaviour (the default)
        cpu0, t_start = time.process_time(), time.perf_counter()
        res = regress(reward, self.data["dataset"], self.data["curve"], cfg, seed=seed, progress=progress,
                      demos=self.data["demos"] if demos else None)
        m = res.members[0]
        per_iter_flops = res.flops / cfg.iterations / cfg.ensemble_size
        gaps = np.diff(stamps) if len(stamps) > 1 else np.array([])
        cpu_s = time.process_time() - cpu0
        window = [per_iter_flops * 50 / d / 1e9 for d in gaps]  # GFLOP/s per 50 iterations
        cpu_window = [per_iter_flops * 50 / d / 1e9 for d in np.diff(cpu_stamps)] if len(cpu_stamps) > 1 else []
        rec = {
            "name": name, "seed": seed, "config": {k: v for k, v in overrides.items()}, "demos": demos,
            "wall_s": res.wall_s, "member_wall_s": m["wall_s"], "gflops_per_s": res.gflops_per_s,
            "rows_per_iteration": m["rows_per_iteration"], "tflop": res.flops / 1e12,
            "gflops_first_200": float(np.mean(window[:3])) if window else None,
            "gflops_last_500": float(np.mean(window[-10:])) if window else None,
            "gflops_windows": window, "cpu_s": cpu_s, "gflops_per_cpu_s": res.flops / cpu_s / 1e9,
            "cpu_gflops_first_200": float(np.mean(cpu_window[:3])) if cpu_window else None,
            "cpu_gflops_last_500": float(np.mean(cpu_window[-10:])) if cpu_window else None,
            "cpu_gflops_windows": cpu_window, "val_loss": m["val_loss"], "train_loss_last": m["train_loss_last"],
            "heldout": correlations(reward, self.data["heldout"], self.true),
            "demos_learned_mean": float(np.mean([reward.trajectory_return(t) for t in self.data["demos"]])),
            "top_level_learned_mean": float(np.mean([reward.trajectory_return(d.trajectory)
                                                     for d in self.data["dataset"].at(0.0)])),
        }
        rec["subnormal_at_end"] = {n: _subnormal(p) for n, p in reward.named_parameters() if _subnormal(p)}
        if not cfg.flush_denormal:
            x = np.concatenate([reward.trajectory_inputs(d.trajectory) for d in self.data["dataset"][:5]])
            rec["predictor"] = predictor_check(reward, x)
            reward.save(self.out.parent / "regression_runs" / key.replace("/", "_"))  # gitignored
        self.results["runs"][key] = rec
        self.results["runs"].pop(key + "/partial", None)
        self.save()
        h = rec["heldout"]
        print(f"{key}: {res.wall_s:.1f} s wall, {cpu_s:.1f} s CPU, {rec['gflops_per_cpu_s']:.1f} GFLOP/CPU-s "
              f"(first 200 it {rec['cpu_gflops_first_200']:.1f}, last 500 {rec['cpu_gflops_last_500']:.1f}), held-out "
              f"r {h['pearson']:.3f} / rho {h['spearman']:.3f}", flush=True)
        return rec


# -- where subnormal floats arise ------------------------------------------------------


def _subnormal(t: th.Tensor) -> int:
    t = t.detach()
    return int(((t != 0) & (t.abs() < th.finfo(t.dtype).tiny)).sum())


def census(bench: Bench, iterations: int, every: int, seed: int = 0, fix: bool = False) -> Dict[str, Any]:
    """Today's phase 3 (gather, SSRR defaults, no flush) instrumented: every ``every``
    iterations, the number of subnormal entries in each tensor family, and the rate of
    the iterations since the last census. ``fix``: with the fix (tiny weights and
    moments zeroed after each step, FTZ on)."""
    data = bench.data
    cfg = RegressionConfig(ensemble_size=1, torch_threads=1, flush_denormal=fix, iterations=iterations)
    th.set_num_threads(1)
    th.set_flush_denormal(fix)
    reward = LearnedReward(bench.obs_space, bench.act_space, hidden_sizes=cfg.hidden_sizes, ensemble_size=1)
    flat = _flatten(reward, data["dataset"])
    _demo_setup(flat, data["curve"], cfg)
    mean, std = flat.x.mean(0), flat.x.std(0)
    z = ((flat.x - mean) / th.where(std > 1e-6, std, th.ones_like(std))).contiguous()
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    net = reward.members[0]
    _init_member(net, cfg.init_std, th.Generator().manual_seed(seed))
    sampler = _GatherSampler(flat, data["curve"], cfg, rng, int(flat.lengths.max()))
    opt = th.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    acts: Dict[str, List[int]] = {}
    watching = [False]

    def hook(name):
        def fwd(mod, inp, out):
            if watching[0]:
                acts.setdefault(f"activation/{name}", [0, 0])
                acts[f"activation/{name}"][0] += _subnormal(out)
                acts[f"activation/{name}"][1] += out.numel()
                out.register_hook(lambda g: _count_grad(name, g))
        return fwd

    def _count_grad(name, g):
        acts.setdefault(f"backprop/{name}", [0, 0])
        acts[f"backprop/{name}"][0] += _subnormal(g)
        acts[f"backprop/{name}"][1] += g.numel()

    for i, mod in enumerate(net):
        mod.register_forward_hook(hook(f"{i}.{type(mod).__name__}"))
    row_flops = _flops_per_row(reward)
    rows, t_last, records = 0, time.perf_counter(), []
    for it in range(1, iterations + 1):
        watching[0] = it % every == 0
        if watching[0]:
            acts.clear()
        loss, r = _batch_loss(net, z, flat, sampler.batch(rng), cfg, prefix=False)
        rows += r
        total = loss + cfg.l2 * _l2(net)
        opt.zero_grad(set_to_none=True)
        total.backward()
        if watching[0]:
            dt = time.perf_counter() - t_last
            rec: Dict[str, Any] = {"iteration": it, "gflops_per_s": row_flops * rows / dt / 1e9, "loss": loss.item()}
            for pname, p in net.named_parameters():
                st = opt.state.get(p, {})
                rec[f"param/{pname}"] = [_subnormal(p), p.numel()]
                rec[f"grad/{pname}"] = [_subnormal(p.grad), p.numel()]
                if st:
                    rec[f"adam_exp_avg/{pname}"] = [_subnormal(st["exp_avg"]), p.numel()]
                    rec[f"adam_exp_avg_sq/{pname}"] = [_subnormal(st["exp_avg_sq"]), p.numel()]
                    rec[f"adam_exp_avg_sq_min_nonzero/{pname}"] = float(
                        st["exp_avg_sq"][st["exp_avg_sq"] > 0].min()) if (st["exp_avg_sq"] > 0).any() else None
                rec[f"param_abs_min_nonzero/{pname}"] = float(p.detach().abs()[p.detach() != 0].min())
            rec.update({k: list(v) for k, v in acts.items()})
            records.append(rec)
            nz = {k: v for k, v in rec.items() if isinstance(v, list) and v[0] > 0}
            print(f"census it {it}: {rec['gflops_per_s']:.1f} GFLOP/s; subnormal: {nz}", flush=True)
            opt.step()
            if fix:
                _zero_tiny_(net, opt)
            rows, t_last = 0, time.perf_counter()
        else:
            opt.step()
            if fix:
                _zero_tiny_(net, opt)
        loss.item()
    th.set_flush_denormal(False)
    return {"iterations": iterations, "every": every, "fix": fix, "records": records,
            "predictor": predictor_check(reward, flat.x.numpy())}


def predictor_check(reward: LearnedReward, x: np.ndarray) -> Dict[str, Any]:
    """The wrappers' numpy predictor on the trained weights: subnormal entries in its
    arrays and activations, and its batch / single-row time as built and with tiny
    entries zeroed (numpy has no flush-to-zero mode)."""
    import s3rr_gym.reward.predictor as reward_module
    from s3rr_gym.reward.predictor import NumpyRewardPredictor

    x = np.ascontiguousarray(x[:4096], dtype=np.float32)
    out: Dict[str, Any] = {}
    tiny = reward_module._TINY
    for label, flush in (("as_trained", False), ("tiny_zeroed", True)):
        reward_module._TINY = tiny if flush else 0.0  # 0: the predictor keeps every weight as trained
        try:
            pred = NumpyRewardPredictor(reward)
        finally:
            reward_module._TINY = tiny
        arrays = {"w0": pred.w0, "b0": pred.b0, "w_last": pred.w_last}
        for i, layer in enumerate(pred.middle):
            for m, (w, b) in enumerate(layer):
                arrays[f"middle{i}.{m}.w"], arrays[f"middle{i}.{m}.b"] = w, b
        sub = {k: int(((a != 0) & (np.abs(a) < np.finfo(np.float32).tiny)).sum()) for k, a in arrays.items()}
        h = np.maximum(x @ pred.w0 + pred.b0, 0)
        sub_h = int(((h != 0) & (np.abs(h) < np.finfo(np.float32).tiny)).sum())
        pred(x)
        t = time.perf_counter()
        for _ in range(5):
            pred(x)
        batch_ms = (time.perf_counter() - t) / 5 * 1e3
        t = time.perf_counter()
        for row in x[:2000]:
            pred.single(row)
        single_us = (time.perf_counter() - t) / 2000 * 1e6
        out[label] = {"subnormal_entries": sub, "subnormal_hidden1": sub_h, "batch4096_ms": batch_ms,
                      "single_us": single_us}
    return out


def collapsed_step(bench: Bench, saved: Path, steps: int = 6) -> Dict[str, Any]:
    """The cost of today's gather step once the slowdown has set in: one SSRR batch
    (64 snippets) forward + backward through weights trained 3,000 iterations without
    the fix (they hold subnormals), against the same weights with tiny entries zeroed;
    FTZ off in both (today's code never set it)."""
    reward = LearnedReward.load(saved)
    net = reward.members[0]
    cfg = RegressionConfig(ensemble_size=1, formulation="gather")
    flat = _flatten(reward, bench.data["dataset"])
    _demo_setup(flat, bench.data["curve"], cfg)
    z = ((flat.x - reward.input_mean) / reward.input_std).contiguous()
    sampler = _GatherSampler(flat, bench.data["curve"], cfg, np.random.default_rng(0), int(flat.lengths.max()))
    rng = np.random.default_rng(1)
    batches = [sampler.batch(rng) for _ in range(steps)]
    th.set_num_threads(1)
    th.set_flush_denormal(False)
    out: Dict[str, Any] = {"subnormal_weights": {n: _subnormal(p) for n, p in net.named_parameters()}}
    for label in ("as_trained", "tiny_zeroed"):
        if label == "tiny_zeroed":
            with th.no_grad():
                for p in net.parameters():
                    p.masked_fill_(p.abs() < 1e-20, 0.0)
        times = []
        for b in batches:
            t = time.process_time()
            loss, rows = _batch_loss(net, z, flat, b, cfg, prefix=False)
            (loss + cfg.l2 * _l2(net)).backward()
            net.zero_grad(set_to_none=True)
            times.append(time.process_time() - t)
        out[label] = {"cpu_s_per_step": float(np.median(times)), "rows": rows}
    out["slowdown"] = out["as_trained"]["cpu_s_per_step"] / out["tiny_zeroed"]["cpu_s_per_step"]
    print(f"collapsed gather step: {out}", flush=True)
    return out


def summarise(results: Mapping[str, Any]) -> Dict[str, Any]:
    """Per variant: held-out Pearson / Spearman (mean and per seed), CPU seconds per
    member, GFLOP per CPU-second; and today's phase 3 estimated over 3,000 iterations."""
    by: Dict[str, List[Mapping[str, Any]]] = {}
    for key, rec in results.get("runs", {}).items():
        if "heldout" in rec and "first_process" not in key:
            by.setdefault(rec["name"], []).append(rec)
    out: Dict[str, Any] = {}
    for name, recs in sorted(by.items()):
        p = [r["heldout"]["pearson"] for r in recs]
        sp = [r["heldout"]["spearman"] for r in recs]

        def mean(v):  # None: a constant reward (no correlation defined)
            v = [x for x in v if x is not None and np.isfinite(x)]
            return float(np.mean(v)) if v else None

        out[name] = {
            "seeds": [r["seed"] for r in recs], "pearson": p, "spearman": sp,
            "pearson_mean": mean(p), "spearman_mean": mean(sp),
            "cpu_s_per_member": float(np.mean([r["cpu_s"] / r.get("config", {}).get("ensemble_size", 1) for r in recs])),
            "gflops_per_cpu_s": float(np.mean([r["gflops_per_cpu_s"] for r in recs])),
            "cpu_gflops_first_200": float(np.mean([r["cpu_gflops_first_200"] for r in recs])),
            "cpu_gflops_last_500": float(np.mean([r["cpu_gflops_last_500"] for r in recs])),
            "rows_per_iteration": float(np.mean([r["rows_per_iteration"] for r in recs])),
        }
    summary: Dict[str, Any] = {"variants": out}
    noflush = results.get("runs", {}).get("prefix_k2_noflush/seed0")
    coll = results.get("collapsed")
    if noflush and coll and "gather_flush" in out:
        w = np.array(noflush["cpu_gflops_windows"])
        onset = int(np.argmax(w < 0.5 * np.median(w[:10]))) * 50 + 50  # first window at < half the rate
        its = noflush["config"].get("iterations", 3000)
        base = out["gather_flush"]["cpu_s_per_member"]
        est = base * (onset / its + (1 - onset / its) * coll["slowdown"])
        summary["today_estimate"] = {
            "how": "gather_flush CPU s x (onset/3000 + (1 - onset/3000) x collapsed slowdown); onset from the "
                   "no-flush prefix run's CPU-time windows, slowdown from the collapsed gather step",
            "onset_iteration": onset, "collapsed_slowdown": coll["slowdown"], "cpu_s_per_member": est,
        }
    return summary


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stages", nargs="+", default=["denormal", "formulation", "demos", "loss"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--iterations", type=int, default=3000, help="iterations of every run (SSRR: 3000)")
    ap.add_argument("--census-iterations", type=int, default=1500)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--formulation", default="prefix", help="formulation of the demos and loss stages")
    ap.add_argument("--k", type=int, default=1, help="trajectories_per_batch of the demos and loss stages")
    ap.add_argument("--margin", type=float, default=0.0, help="demo_margin of the loss stage's demo runs")
    a = ap.parse_args(argv)
    bench = Bench(a.out, load_data())
    its = a.iterations
    print(f"data: {bench.results['data']['trajectories']} trajectories; AIRL g on held-out "
          f"{bench.results['data']['airl_g_heldout']}", flush=True)
    for stage in a.stages:
        if stage == "denormal":
            if "census" not in bench.results:
                bench.results["census"] = census(bench, a.census_iterations, every=100)
                bench.save()
        elif stage == "formulation":
            # today's code (gather, no flush) collapses after ~1,400 iterations (see the
            # census); the flushed gather computes the same function at its full rate, so
            # it stands in for today's held-out correlation (same seeds, same snippets)
            for seed in a.seeds:
                bench.run("gather_flush", seed, formulation="gather", flush_denormal=True, iterations=its)
            for k in (1, 2, 4):
                for seed in a.seeds:
                    bench.run(f"prefix_k{k}", seed, formulation="prefix", trajectories_per_batch=k, iterations=its)
        elif stage == "demos":
            f = dict(formulation=a.formulation, trajectories_per_batch=a.k, iterations=its)
            for margin in (0.0, 0.5):
                for seed in a.seeds:
                    bench.run(f"{a.formulation}_k{a.k}_demos_margin{margin}", seed, demos=True, use_demos=True,
                              demo_margin=margin, **f)
        elif stage == "loss":
            f = dict(formulation=a.formulation, trajectories_per_batch=a.k, iterations=its)
            for loss in ("ranking", "both"):
                for demos in (False, True):
                    for seed in a.seeds:
                        bench.run(f"{a.formulation}_k{a.k}_{loss}" + ("_demos" if demos else ""), seed, demos=demos,
                                  use_demos=demos, demo_margin=a.margin, loss=loss, **f)
        elif stage == "extra":
            f = dict(formulation="prefix", trajectories_per_batch=1, iterations=its)
            for seed in a.seeds:
                bench.run("prefix_k1_demos_margin1.0", seed, demos=True, use_demos=True, demo_margin=1.0, **f)
            for seed in a.seeds:  # ranking at SSRR's L2 (0.1) collapses to a constant; without it:
                bench.run("prefix_k1_ranking_l2_0", seed, loss="ranking", l2=0.0, **f)
                bench.run("prefix_k1_ranking_l2_0_demos", seed, demos=True, use_demos=True, loss="ranking", l2=0.0, **f)
                bench.run("prefix_k1_both_demos_margin0.5", seed, demos=True, use_demos=True, demo_margin=0.5,
                          loss="both", **f)
        elif stage == "default":
            # 3 members and the demos at --iterations (the committed run: 3,000, the package default
            # then; RegressionConfig().iterations is 500 now)
            d = RegressionConfig()
            bench.run("default_3_members", a.seeds[0], demos=True, ensemble_size=d.ensemble_size, iterations=its)
        elif stage == "noflush":
            # the same decay without the fix, on the cheap formulation: the rate over a long
            # run, and trained weights with subnormals for the numpy predictor's check
            bench.run("prefix_k2_noflush", a.seeds[0], formulation="prefix", trajectories_per_batch=2,
                      flush_denormal=False, iterations=its)
        elif stage == "collapsed":
            if "collapsed" not in bench.results:
                bench.results["collapsed"] = collapsed_step(bench, a.out.parent / "regression_runs" / "prefix_k2_noflush_seed0")
                bench.save()
        elif stage == "today":
            bench.run("today_gather_noflush", a.seeds[0], formulation="gather", flush_denormal=False, iterations=its)
        else:
            raise SystemExit(f"unknown stage {stage!r}")
    bench.results["summary"] = summarise(bench.results)
    bench.save()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
