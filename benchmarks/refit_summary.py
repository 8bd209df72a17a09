"""Merge ``refit_phase3.py`` JSONs and summarise them per env and phase-3 setting.

``refit_phase3.py`` writes one JSON per invocation; a sweep over envs that need different
profiles (``standard`` for HalfCheetah-v4 and Ant-v4, ``standard_walker`` for Walker2d-v4)
or that ran side by side gives several. This script pools their fits, names each fit's
setting by its ``RegressionConfig`` changes (``ensemble_size`` x ``iterations``: "3x500"),
drops repeated fits of one (env, cell, seed, setting) (phase 3 is deterministic on one
machine: a repeat is the same reward), and writes per env and setting: held-out Pearson
over every cell and seed (mean, min), per cell (mean and sample std over seeds), how often the reward
beats AIRL's g on the same held-out set, the share of held-out trajectories past the demos'
best that the reward ranks above the demos (``past_demos``) and those runs' mean learned
return over the demos' (``past_demos_learned_ratio_mean``), and the mean fit wall time.
Beside each setting, ``vs`` gives the paired difference to ``--baseline`` on the cells and
seeds both hold (the default, ``1x500``, is how the ``standard_cross_order*`` cells ran;
refits of the ``standard_default*`` folders, fitted at the package's 3 x 500, need
``--baseline 3x500``)::

    python benchmarks/refit_summary.py runs/refit_default/sweep_*.json --baseline 1x500 \\
        --out benchmarks/results/refit_iterations.json

``--label '3x500 {"hidden_sizes": []}=linear'`` names a setting by a key without spaces (the
JSON keeps the mapping under ``labels``), so the docs can cite it.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import portable, write_doc  # noqa: E402
from benchmarks.paper_protocol.cells import fitted_profile, learner_for  # noqa: E402
from benchmarks.paper_protocol.profiles import PROFILES  # noqa: E402
from s3rr_gym import RegressionConfig  # noqa: E402
from s3rr_gym._util import jsonable  # noqa: E402
from s3rr_gym.config import config_to_dict  # noqa: E402

SIZE_KEYS = ("ensemble_size", "iterations")


def base_setting(doc: Mapping[str, Any]) -> Dict[str, Any]:
    """The phase-3 settings a refit JSON's variants were laid over, as JSON: what it recorded
    (``base_regression``; a fit's own wins, see ``pool``); for a refit written before it
    recorded them, the ``regression`` the cells of its ``--results`` folder were fitted with
    (that folder's budgets, as ``refit_phase3.py`` reads them now); no profile, the package's
    defaults. A refit that predates the record and whose folder is gone is refused: its
    profile's settings may have changed since."""
    if doc.get("base_regression") is not None:
        return doc["base_regression"]
    profile = doc.get("profile")
    if profile is None:
        return jsonable(config_to_dict(RegressionConfig()))
    if profile not in PROFILES:
        raise SystemExit(f"unknown profile {profile!r} in a refit JSON; known: {sorted(PROFILES)}")
    results = f"benchmarks/results/{profile}"  # refit_phase3's default
    argv = doc.get("command", "").split()  # its paths hold no spaces (relative to the repository)
    for i, arg in enumerate(argv):
        if arg.startswith("--results="):
            results = arg.split("=", 1)[1]
        elif arg == "--results" and i + 1 < len(argv):
            results = argv[i + 1]
    path = ROOT / results / "results.json"
    if not path.is_file():
        raise SystemExit(f"a refit JSON records no base_regression and its results folder {results} is gone: "
                         f"cannot tell which phase-3 settings its variants were laid over")
    budgets = json.loads(path.read_text()).get("budgets")
    regression = learner_for(fitted_profile(PROFILES[profile], budgets), 0).regression
    return jsonable(config_to_dict(regression))  # tuples as lists, as the JSON holds them


def setting_name(changes: Mapping[str, Any], base: Mapping[str, Any], variant: str = "") -> str:
    """``"<members>x<iterations>"`` of the resolved settings, e.g. ``"3x500"``, plus every other
    change that differs from ``base`` (JSON) and ``+random_level`` for ``--random-level`` rows."""
    merged = {**base, **json.loads(json.dumps(changes))}
    rest = {k: v for k, v in sorted(merged.items()) if k not in SIZE_KEYS and (k not in base or base[k] != v)}
    name = f"{merged['ensemble_size']}x{merged['iterations']}"
    name += " " + json.dumps(rest, sort_keys=True) if rest else ""
    return name + ("+random_level" if variant.endswith("+random_level") else "")


def pool(docs: List[Mapping[str, Any]]) -> List[Dict[str, Any]]:
    """Every fit once per (env, cell, seed, setting), first seen kept; a repeat that scores
    otherwise is refused (it would mean the inputs are not the same fit)."""
    seen: Dict[tuple, float] = {}
    rows = []
    for doc in docs:
        base = base_setting(doc) if any(fit.get("base_regression") is None for fit in doc["fits"]) else None
        for fit in doc["fits"]:
            mine = fit["base_regression"] if fit.get("base_regression") is not None else base
            key = (fit["env_id"], fit["cell"], fit["seed"], setting_name(fit["changes"], mine, fit.get("variant", "")))
            if key in seen:
                if abs(seen[key] - fit["held_out_pearson"]) > 1e-6:
                    raise SystemExit(f"{key}: two fits of one setting differ "
                                     f"({seen[key]:.6f} vs {fit['held_out_pearson']:.6f}); pool runs of one machine")
                continue
            seen[key] = fit["held_out_pearson"]
            rows.append({**fit, "setting": key[3]})
    return rows


def learned_ratio(past: Optional[Mapping[str, Any]]) -> Optional[float]:
    """The faster held-out runs' mean learned return over the demos' (``past_demos``), or
    None: it reads as "above 1: ranked above the demos" only over a positive, finite demo
    return and a finite faster-run return."""
    faster, demos = (past or {}).get("faster_learned_mean"), (past or {}).get("demos_learned_mean")
    if faster is None or demos is None or not (np.isfinite(faster) and np.isfinite(demos) and demos > 0):
        return None
    return faster / demos


def summarise(rows: List[Mapping[str, Any]], baseline: str) -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    index = {(r["env_id"], r["cell"], r["seed"], r["setting"]): r for r in rows}
    for env in sorted({r["env_id"] for r in rows}):
        out[env] = {}
        for setting in sorted({r["setting"] for r in rows if r["env_id"] == env}):
            mine = [r for r in rows if r["env_id"] == env and r["setting"] == setting]
            cells: Dict[str, List[float]] = {}
            for r in mine:
                cells.setdefault(r["cell"], []).append(r["held_out_pearson"])
            shares = [r["past_demos"]["faster_share_above_demos"] for r in mine
                      if (r.get("past_demos") or {}).get("faster_share_above_demos") is not None]
            ratios = [x for x in (learned_ratio(r.get("past_demos")) for r in mine) if x is not None]
            pearson = [r["held_out_pearson"] for r in mine]
            entry = {
                "n": len(mine), "held_out_pearson_mean": float(np.mean(pearson)),
                "held_out_pearson_min": float(np.min(pearson)),
                "cells": {c: {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1 else None,
                              "n": len(v)} for c, v in sorted(cells.items())},
                "beats_g": sum(r["held_out_pearson"] > r["g_held_out_pearson"] for r in mine),
                "past_demos_share_mean": float(np.mean(shares)) if shares else None,
                # the faster runs' mean learned return over the demos' (above 1: ranked above them)
                "past_demos_learned_ratio_mean": float(np.mean(ratios)) if ratios else None,
                "wall_s_mean": float(np.mean([r["wall_s"] for r in mine])),
            }
            pairs = [(r, index.get((env, r["cell"], r["seed"], baseline))) for r in mine]
            pairs = [(r, b) for r, b in pairs if b is not None]
            if setting != baseline and pairs:
                diffs = [r["held_out_pearson"] - b["held_out_pearson"] for r, b in pairs]
                entry["vs"] = {"baseline": baseline, "n": len(pairs), "pearson_diff_mean": float(np.mean(diffs)),
                               "better": sum(d > 0 for d in diffs)}
            out[env][setting] = entry
    return out


def label_map(pairs: List[str], settings: set) -> Dict[str, str]:
    """``SETTING=NAME`` pairs as a mapping; refused: a setting not pooled or named twice, a
    name that is not a plain key (letters, digits, ``_`` and ``-``: it goes into dotted
    marker paths) or that another setting already carries."""
    labels: Dict[str, str] = {}
    for pair in pairs:
        setting, sep, name = pair.rpartition("=")
        if not sep or setting not in settings:
            raise SystemExit(f"--label takes SETTING=NAME with a pooled setting, got {pair!r}; they are {sorted(settings)}")
        if not re.fullmatch(r"[\w-]+", name):
            raise SystemExit(f"--label {pair!r}: NAME must be letters, digits, _ or - (a key of the docs' markers)")
        if setting in labels:
            raise SystemExit(f"--label names {setting!r} twice")
        labels[setting] = name
    names = list(labels.values())
    taken = [n for n in names if names.count(n) > 1 or (n in settings and n not in labels)]
    if taken:
        raise SystemExit(f"--label {taken[0]!r} would merge two settings; give each its own name")
    return labels


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+", type=Path, help="refit_phase3.py JSONs")
    ap.add_argument("--baseline", default="1x500", help="the setting the others are paired with")
    ap.add_argument("--note", default=None, help="a line on how the inputs were made (kept in the JSON)")
    ap.add_argument("--label", action="append", default=[], metavar="SETTING=NAME",
                    help="name a setting NAME in the JSON (a key without spaces, for the docs' markers)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    docs = [json.loads(p.read_text()) for p in args.inputs]
    rows = pool(docs)
    labels = label_map(args.label, {r["setting"] for r in rows})
    rows = [{**r, "setting": labels.get(r["setting"], r["setting"])} for r in rows]
    args.baseline = labels.get(args.baseline, args.baseline)  # the old name or the new one
    if args.baseline not in {r["setting"] for r in rows}:
        raise SystemExit(f"--baseline {args.baseline!r} names no pooled setting; they are "
                         f"{sorted({r['setting'] for r in rows})}")
    doc = {
        "what": "refit_phase3.py fits pooled per (env, cell, seed, phase-3 setting); summary per env and setting",
        "commands": [portable(d.get("command", "")) for d in docs],
        "unfinished": [portable(str(p)) for p, d in zip(args.inputs, docs) if "finished" not in d],
        **({"note": args.note} if args.note else {}),
        **({"labels": labels} if labels else {}),
        "machine": docs[-1].get("machine"),
        "summary": summarise(rows, args.baseline),
        "fits": rows,
    }
    write_doc(args.out, doc)
    for env, settings in doc["summary"].items():
        for s, e in settings.items():
            vs = e.get("vs")
            print(f"{env:15s} {s:8s} n={e['n']:2d} pearson {e['held_out_pearson_mean']:.3f} (min {e['held_out_pearson_min']:.3f}) "
                  f"beats g {e['beats_g']}/{e['n']} past demos {e['past_demos_share_mean']}"
                  + (f" vs {vs['baseline']}: {vs['pearson_diff_mean']:+.3f} ({vs['better']}/{vs['n']} better)" if vs else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
