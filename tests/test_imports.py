"""The package's import graph, read from the source with ``ast`` (nothing is imported).

Three rules keep the layout readable in one direction:

* no import cycle among the package's modules (module-level imports);
* no function-level import of the package's own modules, except in ``cli.py`` (which
  imports lazily so that ``s3rr-gym --help`` starts fast);
* no upward import: every module sits in a layer of :data:`LAYERS` and imports only
  from its own layer or the ones below (phase 1 <- degraders <- learner ...).

Run as a script (``python tests/test_imports.py [package_dir]``) to print the counts.
"""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Set, Tuple

PACKAGE = "s3rr_gym"
ROOT = Path(__file__).resolve().parent.parent / PACKAGE

#: Lowest layer first. A module belongs to the layer of its longest matching prefix.
#: A module may import from its own layer and the layers below it, never above.
LAYERS: Tuple[Tuple[str, ...], ...] = (
    # the base: errors, helpers and the argument checks import nothing of the package above them
    ("s3rr_gym.errors", "s3rr_gym._util", "s3rr_gym._validate", "s3rr_gym._compat", "s3rr_gym.trust",
     "s3rr_gym.sb3_io"),
    ("s3rr_gym.config", "s3rr_gym.logs", "s3rr_gym.progress"),
    # demos in: formats, conversion and checks (make_demos sits higher: it trains agents)
    ("s3rr_gym.demos",),
    # phase 2 is numbers in, numbers out (config + errors only): below the degraders,
    # so degrader="auto" can judge candidates with the curve phase 2 would fit
    ("s3rr_gym.phase2",),
    # phase 1's plumbing: AIRL, rollouts, units of work, executors, checkpoint, the dataset
    ("s3rr_gym.phase1",),
    # phase 1: the degraders and their registry
    ("s3rr_gym.degraders",),
    # the learned reward (phase 3's model), then phase 3 and what uses a reward
    ("s3rr_gym.reward",),
    ("s3rr_gym.phase3", "s3rr_gym.wrappers", "s3rr_gym.evaluation"),
    # agents (PPO / SAC around the fit), the run folder, demonstrators made with PPO
    ("s3rr_gym.run_folder", "s3rr_gym.agents", "s3rr_gym.demos.make"),
    # the phases in order
    ("s3rr_gym.learner",),
    ("s3rr_gym.quickstart",),
    # the front ends
    ("s3rr_gym.cli", "s3rr_gym.__main__", "s3rr_gym"),
)

#: Modules allowed function-level imports of the package (start-up speed of the CLI).
LAZY_ALLOWED = ("s3rr_gym.cli", "s3rr_gym.cli.commands", "s3rr_gym.cli.settings")


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def discover(root: Path = ROOT) -> Dict[str, Path]:
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


class Import:
    """One import statement of a package module: target module, line, function-level?"""

    def __init__(self, source: str, target: str, line: int, in_function: bool):
        self.source, self.target, self.line, self.in_function = source, target, line, in_function

    def __repr__(self) -> str:
        where = "function-level" if self.in_function else "module-level"
        return f"{self.source}:{self.line} -> {self.target} ({where})"


def _walk(node: ast.AST, in_function: bool = False) -> Iterator[Tuple[ast.AST, bool]]:
    for child in ast.iter_child_nodes(node):
        inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        yield child, in_function
        yield from _walk(child, inner)


def imports_of(name: str, path: Path, modules: Set[str]) -> List[Import]:
    """The imports of package modules made by module ``name`` (relative ones resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    out: List[Import] = []
    seen: Set[Tuple[str, int]] = set()
    for node, in_function in _walk(tree):
        targets: List[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                targets.append(sub if sub in modules else mod)
        for t in targets:
            if t == PACKAGE or t.startswith(PACKAGE + "."):
                # `import a.b.c` of a non-module attribute path: its longest module prefix
                while t not in modules and "." in t:
                    t = t.rsplit(".", 1)[0]
                if t != name and (t, node.lineno) not in seen:
                    seen.add((t, node.lineno))
                    out.append(Import(name, t, node.lineno, in_function))
    return out


def all_imports(root: Path = ROOT) -> List[Import]:
    mods = discover(root)
    names = set(mods)
    return [imp for name, path in mods.items() for imp in imports_of(name, path, names)]


def layer(module: str) -> Optional[int]:
    best: Optional[Tuple[int, int]] = None
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if module == p or (p != PACKAGE and module.startswith(p + ".")):
                if best is None or len(p) > best[1]:
                    best = (i, len(p))
    return None if best is None else best[0]


def cycles(edges: List[Tuple[str, str]]) -> List[List[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    graph: Dict[str, Set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    stack: List[str] = []
    on_stack: Set[str] = set()
    found: List[List[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def summary(root: Path = ROOT) -> Dict[str, object]:
    imps = all_imports(root)
    module_level = [(i.source, i.target) for i in imps if not i.in_function]
    every = [(i.source, i.target) for i in imps]
    unplaced = sorted({m for m in discover(root) if layer(m) is None})
    upward = [i for i in imps if layer(i.source) is not None and layer(i.target) is not None
              and layer(i.target) > layer(i.source)]
    lazy = [i for i in imps if i.in_function]
    return {
        "modules": len(discover(root)),
        "cycles_module_level": cycles(module_level),
        "cycles_all_imports": cycles(every),
        "upward_imports": [repr(i) for i in upward],
        "function_level_imports": len(lazy),
        "function_level_imports_outside_cli": [repr(i) for i in lazy if i.source not in LAZY_ALLOWED],
        "unplaced_modules": unplaced,
    }


# --------------------------------------------------------------------------------------
# The tests.


def test_the_checker_sees_the_package():
    imps = all_imports()
    assert len(discover()) > 20
    # a known edge, to prove the parser resolves `from s3rr_gym.x import y`
    assert any(i.source == "s3rr_gym.learner" and i.target == "s3rr_gym.config" for i in imps)


def test_the_checker_finds_a_cycle_and_an_upward_import(tmp_path):
    pkg = tmp_path / PACKAGE
    (pkg / "phase1").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "errors.py").write_text("from s3rr_gym.config import X\n")
    (pkg / "config.py").write_text("from s3rr_gym import errors\n")
    (pkg / "phase1" / "__init__.py").write_text("")
    (pkg / "phase1" / "degradation.py").write_text("def f():\n    from s3rr_gym.learner import L\n")
    (pkg / "learner.py").write_text("from .phase1 import degradation\n")
    s = summary(pkg)
    assert s["cycles_module_level"] == [["s3rr_gym.config", "s3rr_gym.errors"]]
    assert s["cycles_all_imports"] == [["s3rr_gym.config", "s3rr_gym.errors"],
                                       ["s3rr_gym.learner", "s3rr_gym.phase1.degradation"]]
    assert len(s["upward_imports"]) == 2  # errors -> config, phase1.degradation -> learner
    assert s["function_level_imports_outside_cli"] == ["s3rr_gym.phase1.degradation:2 -> s3rr_gym.learner (function-level)"]


def test_every_layer_names_a_real_module():
    """A stale entry (a module moved or renamed) would hide the layer it was meant to keep."""
    mods = discover()
    stale = [p for prefixes in LAYERS for p in prefixes
             if p not in mods and not any(m.startswith(p + ".") for m in mods)]
    assert stale == [], f"LAYERS names modules that do not exist: {stale}"


def test_every_module_has_a_layer():
    assert summary()["unplaced_modules"] == [], "add new modules to LAYERS in tests/test_imports.py"


def test_no_import_cycle():
    assert summary()["cycles_module_level"] == []


def test_no_function_level_import_of_the_package_outside_the_cli():
    assert summary()["function_level_imports_outside_cli"] == []


def test_no_upward_import():
    assert summary()["upward_imports"] == []


if __name__ == "__main__":
    root = Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else ROOT
    s = summary(root)
    counts = {
        "modules": s["modules"],
        "cycles_module_level": len(s["cycles_module_level"]),
        "cycles_all_imports": len(s["cycles_all_imports"]),
        "upward_imports": len(s["upward_imports"]),
        "function_level_imports": s["function_level_imports"],
        "function_level_imports_outside_cli": len(s["function_level_imports_outside_cli"]),
    }
    print(json.dumps({"counts": counts, **s}, indent=1))
