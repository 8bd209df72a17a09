"""``results.md``: the protocol's numbers beside the paper's (Table 1, Table 2, details)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, List, Mapping, Optional, Sequence

from benchmarks.paper_protocol.cells import _stats
from benchmarks.paper_protocol.profiles import CELL_TITLES, CELLS, PAPER_TABLE1, PAPER_TABLE2


def _f(x: Optional[float], nd: int = 3) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _ms(values: Sequence[Optional[float]], nd: int = 3) -> str:
    mean, std, n = _stats(values)
    if mean is None:
        return "–"
    return f"{mean:.{nd}f}" + (f" ± {std:.{nd}f}" if std is not None else "") + (f" (n={n})" if n > 1 else "")


def render_markdown(res: Mapping[str, Any]) -> str:
    b = res["budgets"]
    lines = [
        f"# S3RR protocol: profile `{res['profile']}` ({res.get('status')})", "",
        "Command:", "", f"    {res['command']}", "",
        f"Machine: {res['machine']['cpu_count']} CPUs, {res['machine']['platform']}, python {res['machine']['python']}; "
        + ", ".join(f"{k} {v}" for k, v in res["machine"]["packages"].items() if v) + "; "
        + f"git {str(res['machine'].get('git_commit'))[:10]}{' (dirty)' if res['machine'].get('git_dirty') else ''}; "
        + f"jobs {res.get('jobs')}; started {res.get('started')}, wall {res.get('wall_s', 0) / 60:.1f} min.", "",
        "Budgets: "
        f"AIRL {b['airl']}, {b['rollouts_per_level']} rollouts a level, regression {b['regression'] or 'SSRR defaults'}, "
        f"noise levels {b['noise_levels'] or 'package default (0, 0.05, …, 0.95)'}, seeds {b['seeds']}, "
        f"episode cap {b['episode_steps'] or 'env default (1000)'}; demos: PPO ≤ {b['teacher_max_steps']} steps "
        f"(checkpoints every {b['teacher_checkpoint_every']}); held-out: PPO run of {b['heldout_steps']} steps, "
        f"{b['heldout_checkpoints']} checkpoints × {b['heldout_episodes']} episodes, {b['random_episodes']} random, "
        f"backward PPO {b['backward_steps']} steps × {b['backward_checkpoints']} checkpoints × "
        f"{b['backward_episodes']} episodes; policy: {b['policy_algo'].upper()} {b['policy_steps']} steps, "
        f"cells {b['policy_cells']}.", "",
    ]
    for s in res.get("skipped", []):
        lines.append(f"*Skipped: {s['cell']} on {s['env_id']}: {s['reason']}.*")
    if res.get("skipped"):
        lines.append("")
    for env_id, env_res in res["envs"].items():
        lines += _env_markdown(env_id, env_res, res)
    return "\n".join(lines) + "\n"


def _env_markdown(env_id: str, env_res: Mapping[str, Any], res: Mapping[str, Any]) -> List[str]:
    cols = [c for c in CELLS if c in res.get("cells", {})]
    paper1 = PAPER_TABLE1.get(env_id, {})
    paper_env = env_id.replace("-v4", "-v3")
    out = [f"## {env_id}", ""]
    demos = env_res.get("demos")
    if demos:
        out.append(f"Demos: {demos['n']} of {demos['length'][0]} steps from the PPO checkpoint at step "
                   f"{demos['checkpoint_step']} (target mean {demos['target_mean']:.0f}): mean "
                   f"{demos['mean']:.1f}, best {demos['best']:.1f}.")
    held = env_res.get("held_out")
    if held:
        groups = ", ".join(f"{k} {v['n']} ({v['min']:.0f} … {v['max']:.0f})" for k, v in held["groups"].items())
        out.append(f"Held-out set (no phase sees it): {held['n']} trajectories, true return "
                   f"{held['true_return_min']:.0f} … {held['true_return_max']:.0f}: {groups}.")
    out += ["", "### Table 1: Pearson r of learned vs true return", ""]
    head = "| | " + " | ".join(CELL_TITLES[c] for c in cols) + " |"
    out += [head, "|---|" + "---|" * len(cols)]

    def row(name: str, fn) -> str:
        return f"| {name} | " + " | ".join(fn(c) for c in cols) + " |"

    def per_seed(c: str, key: str, stat: str = "pearson") -> List[Optional[float]]:
        return [r["correlation"].get(key, {}).get(stat) for r in env_res.get("cells", {}).get(c, {}).values()
                if r.get("status") == "ok"]

    def status(c: str) -> str:
        runs = env_res.get("cells", {}).get(c, {})
        failed = [s for s, r in runs.items() if r.get("status") != "ok"]
        return f" (failed: seed {', '.join(failed)})" if failed else ""

    out.append(row(f"paper ({paper_env}, 5 trials; set not stated)",
                   lambda c: f"{paper1[c][0]:.3f} ± {paper1[c][1]:.3f}" if c in paper1 else "–"))
    out.append(row("**ours: held-out** (headline)", lambda c: "**" + _ms(per_seed(c, "held_out")) + "**" + status(c)))
    out.append(row("ours: held-out, Spearman", lambda c: _ms(per_seed(c, "held_out", "spearman"))))
    out.append(row("ours: SSRR pool (demos + degradation data)", lambda c: _ms(per_seed(c, "pool_ssrr"))))
    out.append(row("AIRL g (reference reward): held-out", lambda c: _ms(per_seed(c, "g_held_out"))))
    out.append(row("AIRL g: SSRR pool", lambda c: _ms(per_seed(c, "g_pool_ssrr"))))

    def mono(c: str) -> str:
        vals = [r.get("monotonic", {}).get("spearman_eta_true_return") for r in env_res.get("cells", {}).get(c, {}).values()
                if r.get("status") == "ok"]
        return _ms(vals, 2)

    out.append(row("Spearman(η, level mean true return) (−1 = monotone)", mono))
    out.append(row("fit wall time (min)", lambda c: _ms(
        [r["timings"]["total_s"] / 60 for r in env_res.get("cells", {}).get(c, {}).values() if r.get("status") == "ok"], 1)))
    out.append("")

    paper2 = PAPER_TABLE2.get(env_id, {})
    pol = env_res.get("policy", {})
    if pol or paper2:
        out += ["### Table 2: true return of a policy trained on the learned reward", ""]
        out += ["| | demos mean | demos best | " + " | ".join(CELL_TITLES[c] for c in cols) + " |",
                "|---|---|---|" + "---|" * len(cols)]
        pct = lambda v: f"{v:.0f} ({100 * v / paper2['demos_best']:.0f}%)"  # noqa: E731
        out.append(f"| paper ({paper_env}, SAC) | {paper2.get('demos_mean', '–')} | {paper2.get('demos_best', '–')} | "
                   + " | ".join(pct(paper2[c]) if c in paper2 else "–" for c in cols) + " |")

        def ours(c: str) -> str:
            r = pol.get(c)
            if not r:
                return "not run"
            if r.get("status") != "ok":
                return "failed"
            return f"{r['eval_true_return_mean']:.0f} ± {r['eval_true_return_std']:.0f} ({r['pct_of_demo_best']:.0f}%)"

        dm = f"{demos['mean']:.0f}" if demos else "–"
        db = f"{demos['best']:.0f}" if demos else "–"
        steps = res["budgets"]["policy_steps"].get(env_id)
        out.append(f"| ours ({res['budgets']['policy_algo'].upper()} {steps} steps) | {dm} | {db} | "
                   + " | ".join(ours(c) for c in cols) + " |")
        curve = (held or {}).get("true_reward_ppo_curve") or []
        ref = [pt for pt in curve if steps is not None and pt["step"] <= steps]
        if ref:
            pt = ref[-1]
            out += ["", f"For scale: the held-out PPO run on the *true* reward (same settings) had a true return of "
                        f"{pt['true_return']:.0f} at step {pt['step']}."]
        out.append("")
    out += _details_markdown(env_res)
    best = env_res.get("figure2_best")
    if best:
        out += [f"Figure 2 (best cell, {CELL_TITLES[best['cell']]}, seed {best['seed']}): "
                f"`{Path(best['path']).name}`; every cell's scatter and degradation curve are in `figures/`.", ""]
    return out


def _details_markdown(env_res: Mapping[str, Any]) -> List[str]:
    stage1 = env_res.get("stage1", {})
    out = []
    if stage1:
        out += ["Stage 1 wall time: " + ", ".join(f"{k} {v.get('wall_s', 0) / 60:.1f} min" for k, v in stage1.items())
                + ".", ""]
    rows = []
    for cell in CELLS:
        for seed, r in sorted(env_res.get("cells", {}).get(cell, {}).items()):
            if r.get("status") != "ok":
                rows.append(f"| {cell} | {seed} | failed: {r.get('error', '')[:200]} | | | |")
                continue
            lv = ", ".join(f"{lvl['eta']:.2f}: {_f(lvl['true_return_mean'], 0)} ({_f(lvl['reference_return_mean'], 1)})"
                           for lvl in r.get("levels", []))
            curve = r.get("curve") or {}
            cv = f"r²={_f(curve.get('r2'), 2)}" + (f", degenerate: {curve.get('reason')}" if curve.get("degenerate") else "")
            mem = (r.get("regression") or {}).get("members") or [{}]
            loss = "; ".join(f"{_f(m.get('train_loss_first'), 2)} → {_f(m.get('train_loss_last'), 2)} "
                             f"(val {_f(m.get('val_loss'), 2)})" for m in mem)
            t = r.get("timings") or {}
            tm = ", ".join(f"{k[:-2]} {v / 60:.1f}" for k, v in t.items() if k.endswith("_s"))
            rows.append(f"| {cell} | {seed} | {lv} | {cv} | {loss} | {tm} |")
    if rows:
        out += ["Per cell: η: level-mean true return (level-mean reference-reward return); the sigmoid fit; the "
                "regression loss (first → last, validation); wall times in minutes.", "",
                "| cell | seed | levels | curve | regression loss | minutes |", "|---|---|---|---|---|---|", *rows, ""]
    return out
