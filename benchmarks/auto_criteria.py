"""How ``degrader="auto"``'s criteria score the cells of a finished protocol run, and
which candidate each weighting would have chosen (issue 12).

For every cell and seed of a ``results.json`` (``benchmarks/protocol.py``) this reads
the cell's saved degradation data (its run folder's ``dataset.npz``: trajectories, η,
the reference reward g's return of each) and the protocol's demos, scores it with
:func:`s3rr_gym.degraders.auto.score_candidate` (no ground truth: demo distances and g
returns only) and sets the scores beside the cell's held-out Pearson, which auto never
sees. Then, per env and seed, it says which cell the default weights and the old
g-only weights would choose among the given candidates, and how that choice's held-out
Pearson compares with the best candidate's::

    python benchmarks/auto_criteria.py benchmarks/results/standard/results.json \\
        --out benchmarks/results/auto_criteria.json

The run folders (``runs/protocol/<profile>``) and the demo cache are not committed;
this runs where the protocol ran.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Sequence

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import write_doc  # noqa: E402
from benchmarks.paper_protocol.data import load_trajectories  # noqa: E402
from s3rr_gym.degraders.auto import CRITERIA, DEFAULT_WEIGHTS, score_candidate  # noqa: E402
from s3rr_gym.degraders.base import LevelResult, LevelSpec  # noqa: E402
from s3rr_gym.run_folder import read_dataset  # noqa: E402

G_ONLY = {k: (1.0 if k in ("monotonicity", "concordance", "fit", "separation") else 0.0) for k in CRITERIA}
WEIGHTINGS = {"default (demo distance)": DEFAULT_WEIGHTS, "g only (the old default)": G_ONLY}


class StoredReturns:
    """A reference reward that answers with the g returns stored in the dataset."""

    def __init__(self, returns: Mapping[int, float]):
        self._returns = dict(returns)

    def trajectory_return(self, traj: Any) -> float:
        return self._returns[id(traj)]


def cell_levels(run_dir: Path):
    data = read_dataset(run_dir)
    by_eta: Dict[float, List[Any]] = {}
    stored: Dict[int, float] = {}
    for d in data:
        by_eta.setdefault(d.eta, []).append(d.trajectory)
        stored[id(d.trajectory)] = d.reference_return
    levels = [LevelResult(LevelSpec(eta=e, params={"index": i}), tuple(t), None, {})
              for i, (e, t) in enumerate(sorted(by_eta.items()))]
    return levels, StoredReturns(stored)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", help="a protocol results.json")
    ap.add_argument("--out", required=True, help="JSON to write")
    ap.add_argument("--candidates", nargs="+", help="cells auto may choose among (default: every method cell)")
    args = ap.parse_args(argv)
    res = json.loads(Path(args.results).read_text())
    cache = Path(res.get("cache") or ROOT / "runs" / "protocol-cache")
    out: Dict[str, Any] = {"results": args.results, "weightings": WEIGHTINGS, "envs": {}, "started": time.strftime("%F %T")}
    for env_id, env_res in res["envs"].items():
        demo_files = sorted((cache / env_id).glob("demos-*.npz"))
        demos_mean = env_res.get("demos", {}).get("mean")
        demos = None
        for f in demo_files:  # the cache file whose demos are this run's (same mean return)
            meta = json.loads(f.with_suffix(".json").read_text())
            if demos_mean is not None and abs(float(meta.get("mean", 1e18)) - float(demos_mean)) < 1e-6:
                demos = load_trajectories(f)[0]
        if demos is None:
            print(f"{env_id}: no cached demos with mean {demos_mean}; skipped", flush=True)
            continue
        rows: Dict[str, Dict[str, Any]] = {}
        for cell, seeds in env_res.get("cells", {}).items():
            if cell == "auto" or (args.candidates and cell not in args.candidates):
                continue
            for seed, r in seeds.items():
                run_dir = Path(r.get("run_dir", ""))
                if r.get("status") != "ok" or not (run_dir / "dataset.npz").exists():
                    continue
                levels, ref = cell_levels(run_dir)
                scores = {name: score_candidate(cell, levels, ref, "stored g", weights=w, demos=demos).to_dict()
                          for name, w in WEIGHTINGS.items()}
                rows.setdefault(seed, {})[cell] = {
                    "held_out_pearson": r["correlation"]["held_out"]["pearson"],
                    "criteria": scores["default (demo distance)"]["criteria"],
                    "level_distances": scores["default (demo distance)"]["level_distances"],
                    "scores": {name: s["score"] for name, s in scores.items()},
                }
                print(f"{env_id} {cell} s{seed}: held-out r={rows[seed][cell]['held_out_pearson']:.3f} "
                      + ", ".join(f"{k}={v:.2f}" for k, v in rows[seed][cell]["criteria"].items()), flush=True)
        choices = {}
        for seed, cells in rows.items():
            best = max(cells, key=lambda c: cells[c]["held_out_pearson"])
            choices[seed] = {"best_by_held_out": best, "best_held_out": cells[best]["held_out_pearson"]}
            for name in WEIGHTINGS:
                pick = max(cells, key=lambda c: cells[c]["scores"][name])
                choices[seed][name] = {"chosen": pick, "held_out": cells[pick]["held_out_pearson"],
                                       "minus_best": cells[pick]["held_out_pearson"] - cells[best]["held_out_pearson"]}
        out["envs"][env_id] = {"cells": rows, "choices": choices}
    out["finished"] = time.strftime("%F %T")
    write_doc(Path(args.out), out)
    for env_id, e in out["envs"].items():
        for seed, c in e["choices"].items():
            print(f"{env_id} seed {seed}: best {c['best_by_held_out']} ({c['best_held_out']:.3f}); "
                  + "; ".join(f"{n}: {c[n]['chosen']} ({c[n]['held_out']:.3f})" for n in WEIGHTINGS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
