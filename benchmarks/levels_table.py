"""Per-level table of phase 1 (issue 3) from protocol results.

Reads one or more ``benchmarks/protocol.py`` ``results.json`` files and writes, for every
degrader cell, each level's η, mean ground-truth return, mean reference-reward return,
actor sparsity (weight_sparsity) and Spearman(η, return), as JSON and Markdown.

    python benchmarks/levels_table.py benchmarks/results/quick/results.json \
        benchmarks/results/quick_airl300k/results.json --out benchmarks/results/degrader_levels
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def rows(results_path: Path):
    d = json.loads(results_path.read_text())
    airl = d["budgets"]["airl"]["total_timesteps"]
    for env_id, env in d["envs"].items():
        for cell, seeds in env["cells"].items():
            for seed, c in seeds.items():
                if c.get("status") != "ok":
                    continue
                yield {
                    "source": str(results_path), "env_id": env_id, "cell": cell, "seed": int(seed),
                    "airl_timesteps": airl, "rollouts_per_level": d["budgets"]["rollouts_per_level"],
                    "spearman_eta_true_return": c["monotonic"]["spearman_eta_true_return"],
                    "spearman_eta_reference_return": c["monotonic"]["spearman_eta_reference_return"],
                    "levels": [
                        {"eta": lv["eta"], "true_return_mean": lv["true_return_mean"],
                         "reference_return_mean": lv["reference_return_mean"],
                         "actor_sparsity": (lv.get("stats") or {}).get("actor_sparsity")}
                        for lv in c["levels"]
                    ],
                }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="+", type=Path)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/degrader_levels"))
    a = p.parse_args(argv)
    table = [r for path in a.results if path.is_file() for r in rows(path)]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.with_suffix(".json").write_text(json.dumps(table, indent=2))
    lines = ["# Phase 1 per degradation level (HalfCheetah-v4)", "",
             "From `benchmarks/protocol.py` runs; command: `python benchmarks/levels_table.py "
             + " ".join(str(x) for x in a.results) + "`.", "",
             "Spearman(η, ·) is over level means: −1 means performance falls monotonically with η.", ""]
    for r in table:
        lines += [f"## {r['cell']} — AIRL {r['airl_timesteps']:,} steps a run, {r['rollouts_per_level']} rollouts a level, seed {r['seed']}", "",
                  f"Spearman(η, true return) = {r['spearman_eta_true_return']:.2f}; "
                  f"Spearman(η, reference return) = {r['spearman_eta_reference_return']:.2f}", "",
                  "| η | mean true return | mean reference (g) return | actor sparsity |", "|---|---|---|---|"]
        for lv in r["levels"]:
            sp = "–" if lv["actor_sparsity"] is None else f"{100 * lv['actor_sparsity']:.1f} %"
            lines.append(f"| {lv['eta']:.2f} | {lv['true_return_mean']:.1f} | {lv['reference_return_mean']:.1f} | {sp} |")
        lines.append("")
    a.out.with_suffix(".md").write_text("\n".join(lines))
    print(f"wrote {a.out.with_suffix('.json')} and {a.out.with_suffix('.md')} ({len(table)} cells)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
