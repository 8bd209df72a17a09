"""The default quickstart over several seeds, one after another.

Each seed runs ``examples/quickstart.py --seed S`` as its own process (under
``nice -n 5``), and ``benchmarks/results/quickstart_seeds.json`` is rewritten after every
seed (``"status": "partial"`` until the last one), so a run that is stopped still leaves
the finished seeds. Each budget writes its own file unless ``--out`` says otherwise:
``quickstart_seeds_5min.json`` (the default budget), ``quickstart_seeds.json`` (``--full``:
the fit at the package's defaults, the quickstart's default before issue 19),
``quickstart_seeds_tiny.json``::

    nohup python benchmarks/quickstart_seeds.py &          # seeds 0 1 2, default (5-minute) budget
    nohup python benchmarks/quickstart_seeds.py --full &   # the package's defaults (the old default)
    python benchmarks/quickstart_seeds.py --tiny --env Pendulum-v1 --out /tmp/qs.json   # smoke

Per seed it records the held-out Pearson / Spearman (the quickstart's held-out set:
checkpoints of the demonstrator's own PPO run, random actions, new episodes of the demos'
checkpoint) and on that set plus both final agents' evaluation episodes, the pooled
SSRR-style Pearson (demos + degradation data), the true return of
PPO on the learned reward and of PPO on the true reward (same settings, seed, steps and
evaluation episodes), their ratio, the demos' mean and best, and the wall time; the
summary gives mean ± std (ddof 1) over the finished seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from benchmarks.common import RESULTS, machine_info, portable, write_doc  # noqa: E402
from s3rr_gym._compat import default_env_id  # noqa: E402

SUMMARY_KEYS = ("held_out_pearson", "held_out_spearman", "held_out_with_agents_pearson",
                "held_out_with_agents_spearman", "pooled_pearson", "learned_reward_agent_true_return",
                "true_reward_agent_true_return", "ratio_learned_to_true_reward", "demo_return_mean",
                "demo_return_best", "wall_s")


def cpu_model() -> Optional[str]:
    """The CPU's model name (Linux ``/proc/cpuinfo``), or ``None``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def seed_record(seed: int, report: Mapping[str, Any], wall_s: float, command: Sequence[str]) -> Dict[str, Any]:
    """The numbers of one seed, from the quickstart's ``quickstart.json``."""
    agents = report["agents"]
    return {
        "seed": seed,
        "held_out_pearson": report["held_out"]["pearson"],
        "held_out_spearman": report["held_out"]["spearman"],
        "held_out_n": report["held_out"]["n"],
        "held_out_true_return_range": [report["held_out"]["true_return_min"], report["held_out"]["true_return_max"]],
        "held_out_with_agents_pearson": report["held_out_with_agents"]["pearson"],
        "held_out_with_agents_spearman": report["held_out_with_agents"]["spearman"],
        "held_out_with_agents_n": report["held_out_with_agents"]["n"],
        "held_out_with_agents_true_return_range": [report["held_out_with_agents"]["true_return_min"],
                                                   report["held_out_with_agents"]["true_return_max"]],
        "pooled_pearson": report["pooled_ssrr_style"]["pearson"],
        "learned_reward_agent_true_return": agents["learned_reward"]["true_return_mean"],
        "learned_reward_agent_true_return_std": agents["learned_reward"]["true_return_std"],
        "true_reward_agent_true_return": agents["true_reward"]["true_return_mean"],
        "true_reward_agent_true_return_std": agents["true_reward"]["true_return_std"],
        "ratio_learned_to_true_reward": agents["ratio_learned_to_true_reward"],
        "demo_return_mean": report["demo_return_mean"],
        "demo_return_best": report["demo_return_best"],
        "curve_degenerate": report["curve_degenerate"],
        "wall_s": wall_s,
        "quickstart_wall_s": report["wall_s"],
        "fit_timings": report["timings"],
        "command": portable(shlex.join(command)),
        "report": report,
    }


def summarize(records: Sequence[Mapping[str, Any]]) -> Dict[str, Any]:
    """Mean, std (ddof 1; 0 for one seed) and the values of each headline number."""
    out: Dict[str, Any] = {"n_seeds": len(records)}
    for key in SUMMARY_KEYS:
        vals = [r[key] for r in records if r.get(key) is not None]
        if not vals:
            out[key] = None
            continue
        arr = np.asarray(vals, dtype=float)
        out[key] = {"mean": float(arr.mean()), "std": float(arr.std(ddof=1)) if len(arr) > 1 else 0.0,
                    "values": [float(v) for v in arr], "n": len(arr)}
    return out


def quickstart_command(seed: int, run_dir: Path, args: argparse.Namespace) -> List[str]:
    cmd = ["nice", "-n", str(args.nice), sys.executable, str(ROOT / "examples" / "quickstart.py"),
           "--env", args.env, "--degrader", args.degrader, "--seed", str(seed),
           "-o", str(run_dir), "--overwrite", "--quiet"]
    return cmd + (["--tiny"] if args.tiny else []) + (["--full"] if args.full else [])


#: The results file of each budget (``--out`` overrides it).
OUT_FILES = {"default": "quickstart_seeds_5min.json", "full": "quickstart_seeds.json",
             "tiny": "quickstart_seeds_tiny.json"}


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--env", default=default_env_id("HalfCheetah"))
    ap.add_argument("--degrader", default="noise")
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--tiny", action="store_true", help="the quickstart's smoke budget (a check of this script)")
    size.add_argument("--full", action="store_true", help="the fit at the package's defaults (--full)")
    ap.add_argument("--nice", type=int, default=5, help="niceness of each quickstart process")
    ap.add_argument("--out", type=Path, default=None, help="default: benchmarks/results/" + OUT_FILES["default"]
                    + " (the default budget), " + OUT_FILES["full"] + " (--full), " + OUT_FILES["tiny"] + " (--tiny)")
    ap.add_argument("--runs", type=Path, default=None,
                    help="keep the run folders here (default: a temporary folder)")
    args = ap.parse_args(argv)
    budget = "tiny" if args.tiny else "full" if args.full else "default"
    if args.out is None:
        args.out = RESULTS / OUT_FILES[budget]

    runs = args.runs if args.runs is not None else Path(tempfile.mkdtemp(prefix="s3rr-quickstart-seeds-"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    doc: Dict[str, Any] = {
        "what": f"the quickstart (s3rr_gym.quickstart), budget {budget!r}, one process per seed, in sequence",
        "budget": budget,
        "command": portable(shlex.join([sys.executable] + sys.argv if argv is None
                                       else ["benchmarks/quickstart_seeds.py", *argv])),
        "env_id": args.env, "degrader": args.degrader, "tiny": args.tiny, "seeds": list(args.seeds),
        "machine": {**machine_info(), "cpu_model": cpu_model(), "load_average_at_start": list(os.getloadavg())},
        "runs": "a temporary folder" if args.runs is None else portable(str(runs)),
        "status": "partial", "per_seed": [], "failed": [],
        "started": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    for seed in args.seeds:
        run_dir = runs / f"seed{seed}"
        cmd = quickstart_command(seed, run_dir, args)
        print(f"seed {seed}: {shlex.join(cmd)}", flush=True)
        t = time.perf_counter()
        proc = subprocess.run(cmd, cwd=str(ROOT), env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            doc["failed"].append({"seed": seed, "returncode": proc.returncode, "wall_s": wall,
                                  "stderr_tail": proc.stderr[-3000:], "command": portable(shlex.join(cmd))})
            print(f"seed {seed}: failed ({proc.returncode})\n{proc.stderr[-3000:]}", flush=True)
        else:
            report = json.loads((run_dir / "quickstart.json").read_text())
            rec = seed_record(seed, report, wall, cmd)
            doc["per_seed"].append(rec)
            print(f"seed {seed}: {wall:.0f} s, held-out Pearson {rec['held_out_pearson']:.3f}, "
                  f"learned-reward agent {rec['learned_reward_agent_true_return']:.0f}, "
                  f"true-reward agent {rec['true_reward_agent_true_return']:.0f}, "
                  f"demos {rec['demo_return_mean']:.0f} / {rec['demo_return_best']:.0f}", flush=True)
        doc["summary"] = summarize(doc["per_seed"])
        doc["load_average_now"] = list(os.getloadavg())
        write_doc(args.out, doc)
    doc["status"] = "complete" if not doc["failed"] else "complete with failures"
    doc["finished"] = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    write_doc(args.out, doc)
    print(json.dumps(doc["summary"], indent=2))
    return 0 if not doc["failed"] else 1


if __name__ == "__main__":
    sys.exit(main())
