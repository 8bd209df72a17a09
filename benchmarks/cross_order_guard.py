"""Does ``cross_order="auto"``'s guard tell, without ground truth, where g's order of the
crossed S3RR levels can be trusted?

``cross_order="auto"`` (the default of the crossed degraders) hands the crossed levels' η
out in the order of their mean reference (g) return only where g agrees with the order the
levels have by construction (less degradation and less noise ranks higher) on at least
``CROSS_ORDER_MIN_AGREEMENT`` of the ordered pairs. This script reads the level tables that
``benchmarks/degradation_design.py`` stored for every crossed design (``<cell>:x_noise``,
``x_noise_gorder``, ``x_noise_auto``), computes that agreement with the package's own
``construction_agreement`` and sets it beside the held-out Pearson each order gave, where
it was measured. No fit runs: it takes seconds.

The threshold was set on the ``cross_noise_*`` files (this machine's runs); the other
files are an earlier machine's runs of the same protocol with other demos, which the
threshold never saw.

    python benchmarks/cross_order_guard.py --out benchmarks/results/cross_order_guard.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from s3rr_gym.degraders import LevelResult, LevelSpec  # noqa: E402
from s3rr_gym.degraders.multi_run import CROSS_ORDER_MIN_AGREEMENT, construction_agreement  # noqa: E402

DESIGNS = ROOT / "benchmarks" / "results" / "degradation_design"
#: file -> what its cells are (the first three set the threshold)
FILES = {
    "cross_noise_Ant-v4.json": "this machine (threshold set here)",
    "cross_noise_HalfCheetah-v4.json": "this machine (threshold set here)",
    "cross_noise_Walker2d-v4.json": "this machine, stronger demonstrator (threshold set here)",
    "Ant-v4.json": "earlier machine, other demos",
    "HalfCheetah-v4.json": "earlier machine, other demos",
    "Walker2d-v4.json": "earlier machine, rl-zoo demonstrator",
}


def agreement_of(rows: List[Dict[str, Any]]) -> Optional[float]:
    """The agreement of a formula-ordered level table (``x_noise``'s rows)."""
    levels, means = [], []
    for r in rows:
        if r.get("from") is None:
            random = r["eta"] == 1.0  # the random-action level: every stored cell ran random_level=True
            levels.append(LevelResult(LevelSpec(r["eta"], {"random_actions": True} if random else {}), (), None,
                                      {"random_actions": True} if random else {}))
        else:
            levels.append(LevelResult(LevelSpec(r["eta"]), (), None,
                                      {"crossed_from_eta": r["from"], "epsilon": r["epsilon"]}))
        means.append(r["reference_return_mean"])
    return construction_agreement(levels, means)


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    cells: List[Dict[str, Any]] = []
    for name, what in FILES.items():
        doc = json.loads((DESIGNS / name).read_text())
        by: Dict[tuple, Dict[str, Any]] = {}
        for fit in doc["fits"]:
            cell, _, kind = fit["design"].partition(":")
            if kind in ("x_noise", "x_noise_gorder", "x_noise_auto", "own"):
                by.setdefault((cell, fit["seed"]), {})[kind] = fit
        for (cell, seed), fits in sorted(by.items()):
            auto = fits.get("x_noise_auto")
            if auto is not None and auto.get("level_order"):
                agree = auto["level_order"]["agreement"]  # the package's own record
            elif "x_noise" in fits:
                agree = agreement_of(fits["x_noise"]["levels"])
            else:
                continue
            # the formula's Pearson: an x_noise refit, else (a crossed cell) the cell itself
            any_fit = fits.get("x_noise") or fits.get("x_noise_auto") or fits.get("x_noise_gorder")
            # the own levels alone: an <cell>:own refit, else (an uncrossed cell, the earlier machine's) the cell
            own = fits["own"]["held_out_pearson"] if "own" in fits else (
                None if name.startswith("cross_noise_") else any_fit["cell_held_out_pearson"])
            formula = fits["x_noise"]["held_out_pearson"] if "x_noise" in fits else (
                any_fit["cell_held_out_pearson"] if name.startswith("cross_noise_") else None)
            cells.append({
                "file": name, "data": what, "env_id": doc["env_id"], "cell": cell, "seed": seed,
                "agreement": agree, "uses_g_order": agree is not None and agree >= CROSS_ORDER_MIN_AGREEMENT,
                "pearson": {"formula": formula, "own": own,
                            # x_noise_gorder's, else x_noise_auto's where it took g's order (the same fit)
                            "g_order": fits["x_noise_gorder"]["held_out_pearson"] if "x_noise_gorder" in fits else (
                                auto["held_out_pearson"] if auto is not None and (auto.get("level_order") or {})
                                .get("used") == "reference" else None),
                            "auto": auto["held_out_pearson"] if auto is not None else None,
                            "noise": any_fit["noise_held_out_pearson"]},
            })
    summary: Dict[str, Any] = {}
    for name in FILES:
        rows = [c for c in cells if c["file"] == name]
        if not rows:
            continue
        agree = [c["agreement"] for c in rows]
        entry: Dict[str, Any] = {"n_cells": len(rows), "agreement_min": min(agree), "agreement_max": max(agree),
                                 "uses_g_order": sum(c["uses_g_order"] for c in rows)}
        for order in ("formula", "g_order", "auto", "own"):
            vals = [c["pearson"][order] for c in rows if c["pearson"][order] is not None]
            if len(vals) == len(rows):
                entry[f"{order}_pearson_mean"] = float(np.mean(vals))
        pairs = [(c["pearson"]["own"], c["pearson"]["formula"]) for c in rows
                 if c["pearson"]["own"] is not None and c["pearson"]["formula"] is not None]
        if pairs:  # where g is not trusted auto falls back to the own levels, not to the formula
            entry["own_above_formula"] = sum(o > f for o, f in pairs)
            entry["own_vs_formula_cells"] = len(pairs)
        summary[Path(name).stem] = entry  # no dot: the docs' result markers are dotted key paths
    passing = [c["agreement"] for c in cells if c["uses_g_order"]]
    failing = [c["agreement"] for c in cells if not c["uses_g_order"]]
    doc = {
        "what": "cross_order='auto''s agreement of g with the crossed levels' order by construction, per stored design",
        "command": "python benchmarks/cross_order_guard.py --out " + str(args.out.resolve().relative_to(ROOT))
        if args.out.resolve().is_relative_to(ROOT) else "python benchmarks/cross_order_guard.py",
        "min_agreement": CROSS_ORDER_MIN_AGREEMENT,
        "gap": {"lowest_passing": min(passing, default=None), "highest_failing": max(failing, default=None)},
        "summary": summary, "cells": cells,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    for name, s in summary.items():
        print(f"{name:34s} {s['n_cells']:2d} cells  agreement {s['agreement_min']:.2f}..{s['agreement_max']:.2f}  "
              f"g's order in {s['uses_g_order']}", flush=True)
    print(f"lowest passing {doc['gap']['lowest_passing']}, highest failing {doc['gap']['highest_failing']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
