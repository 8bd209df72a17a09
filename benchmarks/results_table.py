"""Print docs/results.md's per-env table of a protocol results folder, every number marked.

The rows are generated from ``benchmarks/results/<folder>/results.json`` with the
``<!-- results: FILE#KEY -->`` markers that ``tests/test_numbers.py`` checks, so a table
is pasted, never retyped::

    python benchmarks/results_table.py standard_finetune Ant-v4
    python benchmarks/results_table.py standard_finetune_walker2d Walker2d-v4
    python benchmarks/results_table.py --pools pool_cells_ant.json    # benchmarks/pool_cells.py's output
    python benchmarks/results_table.py --fit-scaling fit_scaling.json  # benchmarks/fit_scaling.py's
    python benchmarks/results_table.py --designs degradation_design/HalfCheetah-v4.json  # degradation_design.py's

A cell or seed that is missing (a run still going) prints as ``n/a``; the line under the
table gives PPO on the true reward and the demos' best when the folder has them.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"

CELLS = (("weight_sparsity", "S3RR weight_sparsity"), ("model_capacity", "S3RR model_capacity"),
         ("demo_reduction", "S3RR demo_reduction"), ("noise", "SSRR noise (AIRL)"), ("auto", "`auto`"))
HEADER = ("| cell | held-out Pearson, seeds 0 / 1 / 2 | AIRL's g | ρ(η, true return) of the levels | "
          "Table 2: PPO 200k on the learned reward | fit wall time, s |\n|---|---|---|---|---|---|")


def get(tree: Any, path: str) -> Any:
    for key in path.split("."):
        if isinstance(tree, list):
            tree = tree[int(key)] if key.isdigit() and int(key) < len(tree) else None
        elif isinstance(tree, dict):
            tree = tree.get(key)
        else:
            return None
        if tree is None:
            return None
    return tree


def quote(data: Any, file: str, path: str, fmt: str) -> str:
    value = get(data, path)
    if not isinstance(value, (int, float)):
        return "n/a"
    text = fmt.format(value).replace("-", "−")
    return f"{text} <!-- results: {file}#{path} -->"


def seeds(data: Any, file: str, base: str, leaf: str, fmt: str, n: Sequence[int]) -> str:
    return " / ".join(quote(data, file, f"{base}.{s}.{leaf}", fmt) for s in n)


def table(folder: str, env: str, n: Sequence[int] = (0, 1, 2)) -> str:
    file = f"{folder}/results.json"
    data = json.loads((RESULTS / file).read_text())
    lines = [HEADER]
    for cell, label in CELLS:
        base = f"envs.{env}.cells.{cell}"
        if get(data, base) is None:
            continue
        if cell == "auto":
            chosen = sorted({str(get(data, f"{base}.{s}.auto.chosen") or "?") for s in n
                             if get(data, f"{base}.{s}") is not None})
            label = f"`auto` (chose {', '.join(chosen)} in every seed)" if len(chosen) == 1 else \
                f"`auto` (chose {', '.join(chosen)})"
        policy = get(data, f"envs.{env}.policy.{cell}")
        ppo = "its choice's" if cell == "auto" else "not run"
        if isinstance(policy, dict) and "eval_true_return_mean" in policy:
            ppo = quote(data, file, f"envs.{env}.policy.{cell}.eval_true_return_mean", "{:,.0f}")
            if policy.get("seed") is not None:
                ppo += f" (seed {policy['seed']})"
        lines.append(" | ".join([
            f"| {label}",
            seeds(data, file, base, "correlation.held_out.pearson", "{:.3f}", n),
            seeds(data, file, base, "correlation.g_held_out.pearson", "{:.3f}", n),
            seeds(data, file, base, "monotonic.spearman_eta_true_return", "{:.2f}", n),
            ppo,
            seeds(data, file, base, "timings.total_s", "{:,.0f}", n) + " |",
        ]))
    foot = []
    true_ppo = quote(data, file, f"envs.{env}.held_out.true_reward_ppo_eval.mean", "{:,.0f}")
    if true_ppo != "n/a":
        foot.append(f"PPO on the true reward at the same steps: {true_ppo}")
    best = quote(data, file, f"envs.{env}.demos.best", "{:,.0f}")
    if best != "n/a":
        foot.append(f"the demos' best: {best}")
    return "\n".join(lines) + ("\n\n" + "; ".join(foot) + "." if foot else "")


def pools_table(file: str) -> str:
    """The pooled cells of ``benchmarks/pool_cells.py`` (its ``summary``): per pool, the
    pooled data's held-out Pearson over seeds and each member's alone (means)."""
    data = json.loads((RESULTS / file).read_text())
    lines = ["| pool | held-out Pearson, pooled: mean ± std (seeds) | each member alone (mean) | AIRL's g (mean) |",
             "|---|---|---|---|"]
    for pool, row in data["summary"].items():
        k = f"summary.{pool}"
        seeds = " / ".join(quote(data, file, f"{k}.held_out_pearson.values.{i}", "{:.3f}")
                           for i in range(len(row["held_out_pearson"]["values"])))
        members = " / ".join(f"{c} {quote(data, file, f'{k}.members_mean.{c}', '{:.3f}')}" for c in row["members_mean"])
        lines.append(f"| {pool} | {quote(data, file, f'{k}.held_out_pearson.mean', '{:.3f}')} ± "
                     f"{quote(data, file, f'{k}.held_out_pearson.std', '{:.3f}')} ({seeds}) | {members} | "
                     f"{quote(data, file, f'{k}.g_mean', '{:.3f}')} |")
    return "\n".join(lines)


def fit_scaling_table(file: str) -> str:
    """``benchmarks/fit_scaling.py``'s cells (its ``summary.rows``): a fit's wall time
    split by phase against its levels, demos and env."""
    data = json.loads((RESULTS / file).read_text())
    lines = ["| env | levels | demos | phase 1 (AIRL + rollouts), s | phase 2, s | phase 3, s | total, s |",
             "|---|---|---|---|---|---|---|"]
    for i, row in enumerate(data["summary"]["rows"]):
        k = f"summary.rows.{i}"
        lines.append(f"| {row['env']} | {row['levels']} | {row['demos']} | "
                     + " | ".join(quote(data, file, f"{k}.{ph}", "{:.0f}" if ph != "curve_s" else "{:.2f}")
                                  for ph in ("degradation_s", "curve_s", "regression_s", "total_s")) + " |")
    return "\n".join(lines)


DESIGN_LABELS = {"x_noise": "crossed with noise (ε 0.3 / 0.55 / 0.9)", "rollouts20": "20 rollouts a level",
                 "wide_starts": "+ 15 rollouts a level from 10× reset noise",
                 "wide_only": "its rollouts all from 10× reset noise",
                 "wide3_only": "its rollouts all from 3× reset noise",
                 "5x20": "5 levels × 20 rollouts", "10x10": "10 levels × 10 rollouts"}


def design_table(files: Sequence[str]) -> str:
    """``benchmarks/degradation_design.py``'s designs (its ``summary``), one block per env
    file: each design's held-out Pearson over seeds beside its cell's as the protocol ran
    it, and its levels' ρ(η, true return)."""
    lines = ["| env | cell | design | episodes | held-out Pearson: design, mean (seeds) | the cell as it ran, mean "
             "| ρ(η, true), mean / worst seed |", "|---|---|---|---|---|---|---|"]
    for file in files:
        data = json.loads((RESULTS / file).read_text())
        for design, row in data["summary"].items():
            k = f"summary.{design}"
            cell, kind = design.split(":")
            vals = " / ".join(quote(data, file, f"{k}.held_out_pearson.values.{i}", "{:.3f}")
                              for i in range(len(row["held_out_pearson"]["values"])))
            warm = re.fullmatch(r"warmup(\d+)_only", kind)
            label = f"its rollouts all after {warm.group(1)} random actions" if warm else DESIGN_LABELS.get(kind, kind)
            lines.append(f"| {data['env_id']} | {cell} | {label} | {row['episodes_played']} | "
                         f"{quote(data, file, f'{k}.held_out_pearson.mean', '{:.3f}')} ({vals}) | "
                         f"{quote(data, file, f'{k}.cell_held_out_pearson_mean', '{:.3f}')} | "
                         f"{quote(data, file, f'{k}.spearman_eta_true_return.mean', '{:.2f}')} / "
                         f"{quote(data, file, f'{k}.spearman_eta_true_return.max', '{:.2f}')} |")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", help="a results folder under benchmarks/results (e.g. standard_finetune)")
    ap.add_argument("env", nargs="?")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--pools", help="a pool_cells JSON under benchmarks/results instead")
    ap.add_argument("--fit-scaling", help="a fit_scaling JSON under benchmarks/results instead")
    ap.add_argument("--designs", nargs="+", help="degradation_design JSONs under benchmarks/results instead")
    a = ap.parse_args(argv)
    if a.designs:
        print(design_table(a.designs))
    elif a.fit_scaling:
        print(fit_scaling_table(a.fit_scaling))
    elif a.pools:
        print(pools_table(a.pools))
    elif a.folder and a.env:
        print(table(a.folder, a.env, a.seeds))
    else:
        ap.error("give FOLDER ENV, or --pools FILE")
    return 0


if __name__ == "__main__":
    sys.exit(main())
