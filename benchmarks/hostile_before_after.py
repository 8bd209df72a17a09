"""Count the outcomes of the hostile cases of issue 18 (``tests/hostile_cases.py``)
against a package tree: code executed / resource exhaustion / raw traceback / silent /
clear (or safe: a pickle ignored, nothing ran); and time opening a saved run.

The cases run in this process, except those that may allocate without bound
(:data:`ISOLATED`): each of those runs in its own process under a memory cap and a
time limit, so a case that exhausts memory is counted, not suffered.
The materials (a tiny fit with a checkpoint, its run folder, demos, an agent) are built
by the tree under test, so "before" measures the files that tree writes.

Usage (the committed ``benchmarks/results/hostile_{before,after}.json`` came from these)::

    git archive c7035d2 s3rr_gym | tar -x -C /tmp/before        # main before issue 18
    python benchmarks/hostile_before_after.py /tmp/before benchmarks/results/hostile_before.json --label c7035d2
    python benchmarks/hostile_before_after.py . benchmarks/results/hostile_after.json --label issue18

The case list, the helpers and the tests' tiny settings always come from this
checkout's ``tests/``; only ``s3rr_gym`` comes from the tree.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TESTS = HERE.parent / "tests"
LIMIT_S = 300
MEMORY_CAP = 6 << 30  # address space; torch + SB3 alone map ~3 GiB
#: Cases that may allocate without bound on an unfixed tree.
ISOLATED = ("reward-json-ensemble-10**9", "reward-json-obs-shape-10**12", "demos-npy-header-10**12")


def _paths(tree: Path) -> None:
    sys.path[:0] = [str(tree), str(TESTS)]


def _child(args: argparse.Namespace) -> None:
    import warnings

    warnings.simplefilter("ignore")
    _paths(Path(args.tree))
    import hostile_cases as H

    import s3rr_gym

    assert Path(s3rr_gym.__file__).resolve().is_relative_to(Path(args.tree).resolve()), s3rr_gym.__file__
    root = Path(args.materials)
    arguments = json.loads((root / "materials.json").read_text())["arguments"]
    m = H.Materials(root=root, run=root / "run", ckpt=root / "ckpt", demos=root / "demos.npz",
                    agent=root / "agents" / "agent.zip", arguments=arguments)
    case = next(c for c in H.CASES if c.id == args.case)
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))
    with tempfile.TemporaryDirectory() as tmp:
        out = H.classify(case, H.Ctx(Path(tmp), m))
    print("RESULT " + json.dumps(out))


def _summary(times):
    return {"median": round(statistics.median(times), 5), "min": round(min(times), 5), "repeats": len(times)}


def _time_open(H, run, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        H.open_run_fully(run)
        times.append(time.perf_counter() - t)
    return times


def _large_run(run: Path, out: Path) -> Path:
    """The tiny run's reward and curve with a dataset of 200 episodes x 1000 steps."""
    import numpy as np
    from imitation.data.types import TrajectoryWithRew

    from s3rr_gym.learner import S3RRResult
    from s3rr_gym.phase1.dataset import DegradationDataset, DegradedTrajectory
    from s3rr_gym.run_folder import save_run

    small = S3RRResult.load(run)
    rng = np.random.default_rng(0)
    items = [DegradedTrajectory(eta=i / 199, reference_return=float(-i), source="synthetic", trajectory=TrajectoryWithRew(
        obs=rng.standard_normal((1001, 3)).astype(np.float32), acts=rng.uniform(-2, 2, (1000, 1)).astype(np.float32),
        rews=rng.standard_normal(1000).astype(np.float32), infos=None, terminal=False)) for i in range(200)]
    result = S3RRResult(reward_net=small.reward_net, dataset=DegradationDataset(items), curve=small.curve,
                        diagnostics=small.diagnostics)
    save_run(result, out, plots=False)
    return out


def _run(cmd, timeout):
    env = {**os.environ, "PYTHONPATH": "", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("tree")
    p.add_argument("out", nargs="?")
    p.add_argument("--materials")
    p.add_argument("--case")
    p.add_argument("--only", nargs="*", help="case ids (default: all)")
    p.add_argument("--label", default=None, help="what the tree is, for the JSON (e.g. c7035d2)")
    p.add_argument("--time-only", action="store_true",
                   help="only time opening the tiny run and a larger one (200 episodes x 1000 steps)")
    args = p.parse_args()
    if args.materials:
        _child(args)
        return
    tree = Path(args.tree).resolve()
    me = [sys.executable, str(Path(__file__).resolve()), str(tree)]
    _paths(tree)
    import warnings

    warnings.simplefilter("ignore")
    import hostile_cases as H

    import s3rr_gym

    assert Path(s3rr_gym.__file__).resolve().is_relative_to(tree), s3rr_gym.__file__
    with tempfile.TemporaryDirectory() as tmp:
        mat = Path(tmp) / "m"
        m = H.build_materials(mat)
        (mat / "materials.json").write_text(json.dumps({"arguments": m.arguments}))
        H.open_run_fully(m.run)  # warm-up (imports)
        load = _time_open(H, m.run, 30)
        large = _large_run(m.run, Path(tmp) / "large")
        H.open_run_fully(large)
        load_large = _time_open(H, large, 10)
        if args.time_only:
            doc = {"tree": args.label or tree.name, "load_run_s": _summary(load), "load_large_run_s": _summary(load_large)}
            print(json.dumps(doc))
            if args.out:
                Path(args.out).write_text(json.dumps(doc, indent=1))
            return
        results = {}
        for case in H.CASES:
            if args.only and case.id not in args.only:
                continue
            t = time.time()
            if case.id in ISOLATED:
                try:
                    proc = _run(me + ["--materials", str(mat), "--case", case.id], LIMIT_S)
                    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
                    if lines:
                        out = json.loads(lines[-1][7:])
                    elif "MemoryError" in proc.stderr or proc.returncode in (-9, 137):
                        out = {"kind": "resource", "message": proc.stderr.strip()[-200:]}
                    else:
                        out = {"kind": "raw", "message": f"process exit {proc.returncode}: {proc.stderr.strip()[-200:]}"}
                except subprocess.TimeoutExpired:
                    out = {"kind": "resource", "message": f"still running after {LIMIT_S} s"}
            else:
                case_tmp = Path(tempfile.mkdtemp(dir=tmp))
                path_before = list(sys.path)
                out = H.classify(case, H.Ctx(case_tmp, m))
                sys.path[:] = path_before
                sys.modules.pop("s3rr_evilmod", None)
            out["wall_s"] = round(time.time() - t, 2)
            results[case.id] = out
            print(case.id, out["kind"], out["message"][:120], flush=True)
    counts: dict = {}
    for r in results.values():
        counts[r["kind"]] = counts.get(r["kind"], 0) + 1
    doc = {
        "tree": args.label or Path(args.tree).name, "cases": len(results), "counts": counts,
        "load_run_s": {**_summary(load), "what": "tests/hostile_cases.open_run_fully: read_run + reward + dataset + "
                                                 "curve + diagnostics of the tiny run (Pendulum-v1, 2 levels x 2 rollouts)"},
        "load_large_run_s": {**_summary(load_large), "what": "the same for the tiny run re-saved with 200 episodes "
                                                             "x 1000 steps in dataset.npz"},
        "results": results,
    }
    print(json.dumps(counts))
    if args.out:
        Path(args.out).write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
