"""Classify every fuzz case of tests/test_fuzz.py against a package tree: clear package error /
package error of another class or message / raw traceback / silent (accepted).

Usage (the committed benchmarks/results/fuzz_{before,after}.json came from these)::

    git archive 8a1791c s3rr_gym tests | tar -x -C /tmp/before    # main after the restructure
    python benchmarks/fuzz_before_after.py /tmp/before tests/test_fuzz.py before.json
    python benchmarks/fuzz_before_after.py . tests/test_fuzz.py after.json

Missing error classes / checks of the old tree are stubbed so the cases can run at all.
"""
import json
import re
import sys
import tempfile
import time
import types
import warnings
from pathlib import Path

root, fuzz, out = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
sys.path[:0] = [str(root), str(root / "tests")]
import s3rr_gym.errors as E  # noqa: E402  (from the tree under test)

for name in ("EnvironmentMismatchError", "DemoBoundsWarning", "NonFiniteWeightsError", "S3RRWarning"):
    if not hasattr(E, name):
        setattr(E, name, type(name, (Exception,), {}))
import s3rr_gym.config as C  # noqa: E402

if not hasattr(C, "check_device_available"):
    C.check_device_available = lambda d, name="device": None
src = fuzz.read_text()
mod = types.ModuleType("fuzz_cases")
mod.__file__ = str(fuzz)
exec(compile(src, str(fuzz), "exec"), mod.__dict__)
results = {}
warnings.simplefilter("ignore")
for case in mod.ALL_CASES:
    tmp = Path(tempfile.mkdtemp())
    ctx = mod.Ctx(tmp, mod.make_demos([30, 31]), str(tmp / "levels-started.txt"))
    t = time.time()
    try:
        case.run(ctx)
        kind, msg = "silent", ""
    except E.S3RRError as exc:
        kind = "clear" if isinstance(exc, case.error) and re.search(case.match, str(exc)) else "package-other"
        msg = f"{type(exc).__name__}: {str(exc)[:160]}"
    except Exception as exc:
        kind, msg = "raw", f"{type(exc).__name__}: {str(exc)[:160]}"
    results[case.id] = {"kind": kind, "message": msg, "wall_s": round(time.time() - t, 2)}
    Path(out).write_text(json.dumps(results, indent=1))
counts = {}
for r in results.values():
    counts[r["kind"]] = counts.get(r["kind"], 0) + 1
print(json.dumps(counts))
