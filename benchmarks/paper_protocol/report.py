"""``results.md``: the protocol's numbers beside the paper's (Table 1, Table 2, details)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, List, Mapping, Optional, Sequence

from benchmarks.paper_protocol.cells import _stats
from benchmarks.paper_protocol.profiles import CELL_TITLES, CELLS, METHODS, PAPER_TABLE1, PAPER_TABLE2


def _f(x: Optional[float], nd: int = 3) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _ms(values: Sequence[Optional[float]], nd: int = 3) -> str:
    mean, std, n = _stats(values)
    if mean is None:
        return "–"
    return f"{mean:.{nd}f}" + (f" ± {std:.{nd}f}" if std is not None else "") + (f" (n={n})" if n > 1 else "")


#: Table 2's target (issue 12): PPO on the best learned reward vs the demos' best return.
TABLE2_TARGET = {"HalfCheetah-v4": 1.5}
#: Table 1's targets (issue 12): the best method's held-out Pearson.
TABLE1_TARGET = {"HalfCheetah-v4": 0.9, "Ant-v4": 0.8}


def _status_line(res: Mapping[str, Any]) -> List[str]:
    st = str(res.get("status"))
    prog = res.get("progress") or {}
    est = res.get("estimate") or {}
    airl = (res.get("budgets") or {}).get("airl_resolved") or {}
    budget = (f"budget key `{res.get('budget_key')}`, AIRL {airl.get('total_timesteps', '?')} steps a run, "
              f"{prog.get('cells_ok', 0)} cells and {prog.get('policies_ok', 0)} policies finished"
              + (f", {prog['cells_failed']} cells failed" if prog.get("cells_failed") else ""))
    if st == "done":
        line = f"Status: **done** ({budget})."
    else:
        line = (f"Status: **PARTIAL** ({st}; {budget}): the run was still going or was stopped; the tables hold "
                f"what finished. `--resume` with the same budgets reuses the finished cells (phase 3's settings "
                f"apart: a cell fitted at others runs phases 2-3 again from its phase-1 checkpoint).")
    out = [line]
    if est:
        out.append(f"Estimate before the run: {est['core_s'] / 60:.0f} core-min, {est['wall_s'] / 60:.0f} min wall on "
                   f"{est['jobs']} workers ({est['note']}); wall so far {res.get('wall_s', 0) / 60:.1f} min.")
    return out + [""]


def render_markdown(res: Mapping[str, Any]) -> str:
    b = res["budgets"]
    lines = [
        f"# S3RR protocol: profile `{res['profile']}` ({'done' if res.get('status') == 'done' else 'partial'})", "",
        *_status_line(res),
        ("Commands (in order; each `--resume` adds to the tables):" if len(res.get("commands", [])) > 1 else "Command:"), "",
        *[f"    {c}" for c in (res.get("commands") or [res["command"]])], "",
        f"Machine: {res['machine']['cpu_count']} CPUs, {res['machine']['platform']}, python {res['machine']['python']}; "
        + ", ".join(f"{k} {v}" for k, v in res["machine"]["packages"].items() if v) + "; "
        + f"git {str(res['machine'].get('git_commit'))[:10]}{' (dirty)' if res['machine'].get('git_dirty') else ''}; "
        + f"jobs {res.get('jobs')}; latest run started {res.get('started')}, wall {res.get('wall_s', 0) / 60:.1f} min"
        + " (each env's stage and cell wall times are in its tables).", "",
        "Budgets: "
        f"AIRL {b['airl'] or 'AIRLConfig() defaults'} ({(b.get('airl_resolved') or {}).get('total_timesteps', '?')} "
        f"steps a run), {b['rollouts_per_level']} rollouts a level, regression {b['regression'] or 'RegressionConfig() defaults'}, "
        f"noise levels {b['noise_levels'] or 'package default (0, 0.05, …, 0.95)'}, seeds {b['seeds']}, "
        f"episode cap {b['episode_steps'] or 'env default (1000)'}; demos: PPO ≤ {b['teacher_max_steps']} steps "
        f"(checkpoints every {b['teacher_checkpoint_every']}); held-out: PPO run of {b['heldout_steps']} steps, "
        f"{b['heldout_checkpoints']} checkpoints × {b['heldout_episodes']} episodes, {b['random_episodes']} random, "
        f"backward PPO {b['backward_steps']} steps × {b['backward_checkpoints']} checkpoints × "
        f"{b['backward_episodes']} episodes; policy: {b['policy_algo'].upper()} {b['policy_steps']} steps, "
        f"cells {b['policy_cells']}"
        + (f"; second pass: seeds {b['second_pass_seeds']} for the best {b['second_pass_cells']} methods"
           if b.get("second_pass_seeds") and b.get("second_pass_cells") else "") + ".", "",
    ]
    if res.get("stale_phase3"):
        lines += [f"*Fitted at other phase-2/3 settings than these budgets (kept by a `--resume` that did not "
                  f"rerun them): {', '.join(res['stale_phase3'])}.*", ""]
    for s in res.get("skipped", []):
        lines.append(f"*Skipped: {s['cell']} on {s['env_id']}: {s['reason']}.*")
    if res.get("skipped"):
        lines.append("")
    for env_id, env_res in res["envs"].items():
        lines += _env_markdown(env_id, env_res, res)
    return "\n".join(lines) + "\n"


def _ok_runs(env_res: Mapping[str, Any], cell: str) -> List[Mapping[str, Any]]:
    return [r for r in env_res.get("cells", {}).get(cell, {}).values() if r.get("status") == "ok"]


def _corr(env_res: Mapping[str, Any], cell: str, key: str, stat: str = "pearson") -> List[Optional[float]]:
    return [r["correlation"].get(key, {}).get(stat) for r in _ok_runs(env_res, cell)]


def _beats_g(env_res: Mapping[str, Any], cell: str) -> str:
    """Learned minus g held-out Pearson, per seed, and whether every seed beats g."""
    diffs = []
    for r in _ok_runs(env_res, cell):
        ours, g = r["correlation"].get("held_out", {}).get("pearson"), r["correlation"].get("g_held_out", {}).get("pearson")
        if ours is not None and g is not None and math.isfinite(ours) and math.isfinite(g):
            diffs.append(ours - g)
    if not diffs:
        return "–"
    verdict = "yes" if all(d > 0 for d in diffs) else ("no" if all(d <= 0 for d in diffs) else "mixed")
    return f"{verdict} ({', '.join(f'{d:+.3f}' for d in diffs)})"


def _auto_note(env_res: Mapping[str, Any]) -> List[str]:
    out = []
    for seed, r in sorted(env_res.get("cells", {}).get("auto", {}).items()):
        if r.get("status") != "ok":
            continue
        dec = r.get("auto") or {}
        reuse = r.get("auto_reuse") or {}
        cands = reuse.get("candidates") or {}
        used = "; ".join(f"{s}: {v['units_reused']} units reused, {v['units_ran']} ran" for s, v in cands.items())
        twin = env_res.get("cells", {}).get(dec.get("chosen", ""), {}).get(seed, {})
        same = ""
        if twin.get("status") == "ok":
            a, b = r["correlation"]["held_out"]["pearson"], twin["correlation"]["held_out"]["pearson"]
            same = (f"; its held-out Pearson {_f(a)} vs the {dec.get('chosen')} cell's {_f(b)}"
                    + (" (same data and seed: equal, as expected)" if a is not None and b is not None
                       and abs(a - b) < 1e-6 else ""))
        out.append(f"*auto, seed {seed}: chose **{dec.get('chosen', '?')}** ({dec.get('reason', '')}). "
                   f"{reuse.get('note', '')}{': ' + used if used else ''}{same}.*")
    return out + ([""] if out else [])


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
    sp = env_res.get("second_pass")
    if sp:
        out.append(f"Second pass (seeds {sp['seeds']}): {', '.join(sp['cells']) or 'none'} ({sp['ranked_by']})"
                   + ("; auto too (its candidates ran)" if sp.get("auto") else "") + ".")
    out += ["", "### Table 1: learned vs true return on the held-out set, AIRL g beside each, paper beside ours", "",
            f"Paper: {paper_env}, mean ± std over 5 trials, set not stated. Ours: mean ± std over seeds (n = seeds). "
            "g: AIRL's reference reward, the reward that scored the degradation data. \"beats g\": our held-out "
            "Pearson minus g's, per seed. Pool: the SSRR reference code's set (demos + the fit's own degradation "
            "data, optimistic). ρ(η, ·): Spearman of the level means against η (−1 = monotone).", "",
            "| cell | paper Pearson | **ours Pearson** | g Pearson | ours Spearman | g Spearman | beats g | "
            "pool Pearson (ours / g) | ρ(η, true) | ρ(η, g) | fit min |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in cols:
        runs = env_res.get("cells", {}).get(c, {})
        failed = [s for s, r in runs.items() if r.get("status") != "ok"]
        note = f" (failed: seed {', '.join(failed)})" if failed else ""
        mono = lambda key, c=c: _ms([r.get("monotonic", {}).get(key) for r in _ok_runs(env_res, c)], 2)  # noqa: E731
        out.append(
            f"| {CELL_TITLES[c]}{note} | "
            + (f"{paper1[c][0]:.3f} ± {paper1[c][1]:.3f}" if c in paper1 else "–") + " | "
            + f"**{_ms(_corr(env_res, c, 'held_out'))}** | {_ms(_corr(env_res, c, 'g_held_out'))} | "
            + f"{_ms(_corr(env_res, c, 'held_out', 'spearman'))} | {_ms(_corr(env_res, c, 'g_held_out', 'spearman'))} | "
            + f"{_beats_g(env_res, c)} | {_ms(_corr(env_res, c, 'pool_ssrr'))} / {_ms(_corr(env_res, c, 'g_pool_ssrr'))} | "
            + f"{mono('spearman_eta_true_return')} | {mono('spearman_eta_reference_return')} | "
            + _ms([r["timings"]["total_s"] / 60 for r in _ok_runs(env_res, c)], 1) + " |")
    out.append("")
    out += _auto_note(env_res)
    ranked = [(c, _stats(_corr(env_res, c, "held_out"))[0]) for c in cols if c in METHODS]
    ranked = [(c, m) for c, m in ranked if m is not None]
    if ranked:
        c, m = max(ranked, key=lambda cm: cm[1])
        beats = [c2 for c2 in cols if _beats_g(env_res, c2).startswith("yes")]
        target = TABLE1_TARGET.get(env_id)
        line = f"Best method by held-out Pearson: **{CELL_TITLES[c]} {m:.3f}**"
        if target is not None:
            line += (f" (target ≥ {target}: " + ("met" if m >= target else f"missed by {target - m:.3f}") + ")")
        line += f"; the learned reward beats g in every seed in {len(beats)} of {len(cols)} cells."
        out += [line, ""]
    out += _table2_markdown(env_id, env_res, res, cols)
    out += _details_markdown(env_res)
    best = env_res.get("figure2_best")
    if best:
        out += [f"Figure 2 (best cell, {CELL_TITLES[best['cell']]}, seed {best['seed']}): "
                f"`{Path(best['path']).name}`; every cell's scatter and degradation curve are in `figures/`.", ""]
    return out


def _table2_markdown(env_id: str, env_res: Mapping[str, Any], res: Mapping[str, Any], cols: Sequence[str]) -> List[str]:
    paper2 = PAPER_TABLE2.get(env_id, {})
    pol = env_res.get("policy", {})
    demos = env_res.get("demos")
    held = env_res.get("held_out") or {}
    steps = res["budgets"]["policy_steps"].get(env_id)
    algo = res["budgets"]["policy_algo"].upper()
    base = held.get("true_reward_ppo_eval")
    base_note = ""
    if base:
        base_mean = base["mean"]
        base_note = (f"PPO on the *true* reward (the held-out run, seed {base['seed']}, same settings) at step "
                     f"{base['step']}" + (f" (its checkpoint for {steps} steps)" if steps and base["step"] != steps else "")
                     + f": {base_mean:.0f} ± {base['std']:.0f} over {len(base['returns'])} deterministic episodes "
                     f"(Table 2's evaluation).")
    else:  # caches written before the deterministic baseline: the held-out run's stochastic curve
        curve = held.get("true_reward_ppo_curve") or []
        ref = [pt for pt in curve if steps is not None and pt["step"] <= steps]
        base_mean = ref[-1]["true_return"] if ref else None
        if ref:
            base_note = (f"PPO on the *true* reward (the held-out run) at step {ref[-1]['step']}: {base_mean:.0f} "
                         "(stochastic rollouts; older cache without the deterministic baseline).")
    out = [f"### Table 2: {algo} ({steps} steps) on the learned reward: true return", ""]
    if demos:
        out.append(f"Demos: mean {demos['mean']:.0f}, best {demos['best']:.0f}. " + base_note)
    out.append(f"Paper ({env_id.replace('-v4', '-v3')}, SAC 1M+): demos mean {paper2.get('demos_mean', '–')}, "
               f"best {paper2.get('demos_best', '–')}.")
    out += ["", "| cell (seed, held-out r) | true return | × demos' best | × demos' mean | × PPO on true reward "
            "(same steps) | paper (SAC), % of best demo |", "|---|---|---|---|---|---|"]
    rows = []
    for c in cols:
        r = pol.get(c)
        paper = f"{paper2[c]:.0f} ({100 * paper2[c] / paper2['demos_best']:.0f}%)" if c in paper2 else "–"
        if not r:
            if c in paper2:
                rows.append(f"| {CELL_TITLES[c]} | not run | | | | {paper} |")
            continue
        if r.get("status") != "ok":
            rows.append(f"| {CELL_TITLES[c]} (seed {r.get('seed')}) | failed: {str(r.get('error', ''))[:120]} | | | | {paper} |")
            continue
        m = r["eval_true_return_mean"]
        hr = env_res.get("cells", {}).get(c, {}).get(str(r["seed"]), {}).get("correlation", {}).get("held_out", {})
        rows.append(
            f"| {CELL_TITLES[c]} (seed {r['seed']}, r={_f(hr.get('pearson'))}) | {m:.0f} ± {r['eval_true_return_std']:.0f} | "
            f"{_ratio(m, demos['best'])} | {_ratio(m, demos['mean'])} | "
            + (f"{m / base_mean:.2f}× (of {base_mean:.0f})" if base_mean and base_mean > 0 else "–") + f" | {paper} |")
    out += rows + [""]
    ran = [(c, pol[c]) for c in cols if pol.get(c, {}).get("status") == "ok"]
    target = TABLE2_TARGET.get(env_id)
    if ran and demos and demos["best"] <= 0:
        out += ["The demos' best return is ≤ 0: the ratios to it are undefined.", ""]
    elif ran and demos:
        ranked = [(c, _stats(_corr(env_res, c, "held_out"))[0]) for c, _ in ran]
        top = max(ranked, key=lambda cm: -math.inf if cm[1] is None else cm[1])[0]
        ratio = pol[top]["eval_true_return_mean"] / demos["best"]
        best_c, best_r = max(ran, key=lambda cr: cr[1]["eval_true_return_mean"])
        line = (f"PPO on the best learned reward ({CELL_TITLES[top]}, best held-out r): "
                f"{pol[top]['eval_true_return_mean']:.0f} = **{ratio:.2f}× the demos' best** ({demos['best']:.0f})")
        if target is not None:
            line += (f"; target ≥ {target}×: " + ("**met**" if ratio >= target else
                     f"**missed** by {target - ratio:.2f}× ({target * demos['best'] - pol[top]['eval_true_return_mean']:.0f} "
                     "return short)"))
        if best_c != top:
            line += (f". Highest true return among Table 2's policies: {CELL_TITLES[best_c]} "
                     f"{best_r['eval_true_return_mean'] / demos['best']:.2f}× the demos' best")
        out += [line + ".", ""]
    elif target is not None:
        out += [f"Target ≥ {target}× the demos' best: not measured yet (no finished policy).", ""]
    return out


def _ratio(x: float, ref: float) -> str:
    return f"{x / ref:.2f}×" if ref > 0 else "– (reference ≤ 0)"


def _params(params: Mapping[str, Any]) -> str:
    parts = []
    for k, v in (params or {}).items():
        if isinstance(v, (list, tuple)) and len(v) > 4:
            parts.append(f"{k}: {len(v)} items")
        elif isinstance(v, float):
            parts.append(f"{k}: {v:.3g}")
        else:
            parts.append(f"{k}: {v}")
    return ", ".join(parts) or "–"


def _details_markdown(env_res: Mapping[str, Any]) -> List[str]:
    stage1 = env_res.get("stage1", {})
    out = []
    if stage1:
        out += ["Stage 1 wall time: " + ", ".join(f"{k} {v.get('wall_s', 0) / 60:.1f} min" for k, v in stage1.items())
                + ".", ""]
    out += ["### Per-level tables", ""]
    for cell in CELLS:
        for seed, r in sorted(env_res.get("cells", {}).get(cell, {}).items()):
            if r.get("status") != "ok":
                out += [f"**{CELL_TITLES[cell]}, seed {seed}**: failed: {str(r.get('error', ''))[:200]}", ""]
                continue
            curve = r.get("curve") or {}
            cv = (f"curve {curve.get('method', '?')}, r²={_f(curve.get('r2'), 2)}"
                  + (f" ({curve.get('reason')})" if curve.get("reason") else ""))
            mem = (r.get("regression") or {}).get("members") or [{}]
            loss = "; ".join(f"{_f(m.get('train_loss_first'), 2)} → {_f(m.get('train_loss_last'), 2)} "
                             f"(val {_f(m.get('val_loss'), 2)})" for m in mem)
            t = r.get("timings") or {}
            tm = ", ".join(f"{k[:-2]} {v / 60:.1f}" for k, v in t.items() if k.endswith("_s"))
            mono = r.get("monotonic") or {}
            out += [f"**{CELL_TITLES[cell]}, seed {seed}**: {cv}; regression loss {loss}; minutes: {tm}; "
                    f"ρ(η, true) {_f(mono.get('spearman_eta_true_return'), 2)}, ρ(η, g) "
                    f"{_f(mono.get('spearman_eta_reference_return'), 2)}.", "",
                    "| η | level | true return (mean) | g return (mean) |", "|---|---|---|---|"]
            for lv in r.get("levels", []):
                out.append(f"| {lv['eta']:.2f} | {_params(lv.get('params'))} | {_f(lv.get('true_return_mean'), 1)} | "
                           f"{_f(lv.get('reference_return_mean'), 1)} |")
            out.append("")
    return out
