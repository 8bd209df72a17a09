"""The package's docstring examples run as tests (``doctest``), so they stay correct.

Every example runs here, on small inputs (a fit of a few seconds on Pendulum-v1 where
one is needed); none is commented out, and only the one that needs a Ray cluster is
skipped (:data:`SKIP_ALLOWED`).
"""

from __future__ import annotations

import doctest
import importlib
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "s3rr_gym"
MODULES = sorted(
    ".".join(p.relative_to(ROOT.parent).with_suffix("").parts).removesuffix(".__init__")
    for p in ROOT.rglob("*.py")
    if p.name != "__main__.py"
)


#: The only examples allowed ``# doctest: +SKIP``: (module file, why).
SKIP_ALLOWED = {"phase1/executors.py": "connects to a running Ray cluster (ray_address='auto')"}


def test_no_example_is_commented_out_or_skipped():
    commented, skipped = [], []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if line.lstrip().startswith(">>> #"):
                commented.append(f"{rel}:{i}")
            if "doctest: +SKIP" in line and rel not in SKIP_ALLOWED:
                skipped.append(f"{rel}:{i}")
    assert commented == [], f"commented-out examples (make them run on a small budget): {commented}"
    assert skipped == [], f"skipped examples: {skipped}"


def test_there_are_examples_to_run():
    finder = doctest.DocTestFinder()
    n = sum(len(t.examples) for m in MODULES for t in finder.find(importlib.import_module(m)))
    assert n >= 60


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # examples that write files write them here
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for test in finder.find(module, name, globs=vars(module).copy()):
            test.globs = {**vars(module)}
            runner.run(test)
    failed, attempted = runner.summarize(verbose=False)
    assert failed == 0, f"{failed} of {attempted} examples of {name} failed (see the output above)"
