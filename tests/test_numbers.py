"""One place for measured numbers: ``benchmarks/results``.

* In the package, a docstring paragraph or comment block that reports a measurement
  (``measured``, ``took``, ``held-out Pearson``, µs, steps/s, ...) together with a
  number must cite the ``benchmarks/results/`` file the number came from; numbers that
  are not in a results file go (the prose may stay).
* In README.md and docs/*.md, every number quoted from a results file is marked
  ``<!-- results: FILE#KEY.PATH -->`` right after it (FILE relative to
  benchmarks/results, KEY.PATH dotted keys / list indices into its JSON). The test reads
  the value there and checks that the quoted number is that value at the quoted
  precision (``0.86`` matches 0.8615; ``1,124 s`` matches 1124.0; a trailing ``%`` or
  ``×`` is part of the quote, not of the value). A marker that names a missing file or
  key fails too, so a renamed result cannot leave a stale quote behind.
"""

from __future__ import annotations

import ast
import io
import json
import re
import tokenize
from pathlib import Path
from typing import Iterator, List, Tuple

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "s3rr_gym"
RESULTS = REPO / "benchmarks" / "results"
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

MEASUREMENT = re.compile(
    r"\b(measured|took|takes about|held-out pearson|pearson [-−]?\d|wall time|cpu-s|gflop|steps/s)\b|µs"
    r"|(?:\babout|≈) \d[\d,.]* ?(?:minutes|min|seconds|s|hours)\b",
    re.IGNORECASE,
)
# a number that reads as a measurement: decimals, thousands separators, or a unit
NUMBER = re.compile(r"[-−]?\d+(?:[.,]\d+)+|\d+\s*(?:µs|ms|%|×|x\b|\s?s\b|\s?min\b|minutes|seconds|hours)")
CITATION = "benchmarks/results/"


def _docstring_paragraphs(tree: ast.AST) -> Iterator[Tuple[int, str]]:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = getattr(node, "body", [])
        else:
            continue
        # the docstring, and the attribute docstrings after annotated assignments
        for i, stmt in enumerate(body):
            if (isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant)
                    and isinstance(stmt.value.value, str)
                    and (i == 0 or isinstance(body[i - 1], (ast.AnnAssign, ast.Assign)))):
                for para in re.split(r"\n\s*\n", stmt.value.value):
                    yield stmt.lineno, para


def _comment_blocks(source: str) -> Iterator[Tuple[int, str]]:
    block: List[str] = []
    start, last = 0, -2
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type != tokenize.COMMENT:
            continue
        line = tok.start[0]
        if line != last + 1 and block:
            yield start, "\n".join(block)
            block = []
        if not block:
            start = line
        block.append(tok.string.lstrip("#:").strip())
        last = line
    if block:
        yield start, "\n".join(block)


def uncited_measurements(root: Path = PACKAGE) -> List[str]:
    found = []
    for path in sorted(root.rglob("*.py")):
        source = path.read_text()
        tree = ast.parse(source)
        for line, text in [*_docstring_paragraphs(tree), *_comment_blocks(source)]:
            if MEASUREMENT.search(text) and NUMBER.search(text) and CITATION not in text.replace("``", ""):
                first = " ".join(text.split())[:90]
                found.append(f"{path.relative_to(root.parent)}:{line}: {first}")
    return found


def test_the_package_quotes_no_uncited_measurement():
    found = uncited_measurements()
    assert found == [], (
        "measured numbers in docstrings/comments without the benchmarks/results file they came "
        "from (cite it, or drop the number):\n" + "\n".join(found)
    )


def test_the_package_check_finds_an_uncited_measurement(tmp_path):
    (tmp_path / "m.py").write_text(
        '"""A module.\n\nMeasured on HalfCheetah-v4: held-out Pearson 0.881."""\n'
        "X = 1\n# took 343 CPU-s\n# (benchmarks/results/regression.json)\nY = 2\n# took 12 s\n"
    )
    found = [f.split(": ", 1)[1] for f in uncited_measurements(tmp_path)]
    assert found == ["Measured on HalfCheetah-v4: held-out Pearson 0.881.", "took 12 s"]


# -- the docs ---------------------------------------------------------------------------

MARKER = re.compile(
    r"(?P<quote>[-−+]?\d[\d,]*(?:\.\d+)?)\s*(?P<unit>%|×|x|s|min)?\)?\**\s*"
    r"<!--\s*results:\s*(?P<file>[^#\s]+)#(?P<key>[^\s]+)\s*-->"
)


def _lookup(data, key: str):
    for part in key.split("."):
        if isinstance(data, list):
            data = data[int(part)]
        else:
            data = data[part]
    return data


def _agrees(quote: str, value: float) -> bool:
    text = quote.replace(",", "").replace("−", "-").lstrip("+")
    decimals = len(text.split(".")[1]) if "." in text else 0
    return round(float(value), decimals) == float(text) or abs(float(value) - float(text)) <= 0.5 * 10 ** -decimals


def quoted_numbers(paths=DOCS) -> List[Tuple[str, str, str, str]]:
    out = []
    for path in paths:
        for m in MARKER.finditer(path.read_text()):
            out.append((path.name, m.group("quote"), m.group("file"), m.group("key")))
    return out


def check_quotes(paths=DOCS, results: Path = RESULTS) -> List[str]:
    problems = []
    for doc, quote, file, key in quoted_numbers(paths):
        target = results / file
        if not target.is_file():
            problems.append(f"{doc}: {quote} cites {file}, which is not in benchmarks/results")
            continue
        try:
            value = _lookup(json.loads(target.read_text()), key)
        except (KeyError, IndexError, ValueError, TypeError):
            problems.append(f"{doc}: {quote} cites {file}#{key}, which has no such key")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            problems.append(f"{doc}: {quote} cites {file}#{key} = {value!r}, not a number")
        elif not _agrees(quote, value):
            problems.append(f"{doc}: quotes {quote} but {file}#{key} is {value!r}")
    return problems


def test_the_docs_quote_numbers_from_the_results():
    assert len(quoted_numbers()) >= 5  # the README's quickstart numbers at least
    problems = check_quotes()
    assert problems == [], "numbers in the docs disagree with benchmarks/results:\n" + "\n".join(problems)


@pytest.mark.parametrize("quote, value, ok", [
    ("0.86", 0.8615, True), ("0.862", 0.8615543, True), ("0.87", 0.8615, False),
    ("1,124", 1123.98, True), ("2,169", 2168.7, True), ("2,160", 2168.7, False), ("−0.08", -0.0812, True),
])
def test_quotes_agree_at_their_precision(quote, value, ok):
    assert _agrees(quote, value) is ok


def test_the_docs_check_finds_a_wrong_a_stale_and_a_missing_quote(tmp_path):
    (tmp_path / "r.json").write_text(json.dumps({"a": {"b": [0.5, 1234.4]}}))
    doc = tmp_path / "d.md"
    doc.write_text(
        "fine 0.50 <!-- results: r.json#a.b.0 --> and 1,234 s <!-- results: r.json#a.b.1 -->\n"
        "wrong 0.6 <!-- results: r.json#a.b.0 -->, stale 3 <!-- results: r.json#a.c -->, "
        "gone 4 <!-- results: q.json#a -->\n"
    )
    problems = check_quotes([doc], tmp_path)
    assert [p.split(": ", 1)[1] for p in problems] == [
        "quotes 0.6 but r.json#a.b.0 is 0.5",
        "3 cites r.json#a.c, which has no such key",
        "4 cites q.json, which is not in benchmarks/results",
    ]


def unmarked_numbers(text: str) -> List[str]:
    """Decimal and thousands-separated numbers in a page's prose (outside code) that carry
    no results marker."""
    prose = re.sub(r"```.*?```", "", text, flags=re.DOTALL)
    prose = re.sub(r"`[^`]*`", "", prose)
    marked = {m.start("quote") for m in MARKER.finditer(prose)}
    out = []
    for m in re.finditer(r"(?<![\d.,])[-−]?(?:\d+\.\d+|\d{1,3}(?:,\d{3})+)(?![\d.,]*\d)", prose):
        if m.start() not in marked:
            out.append(prose[max(0, m.start() - 30):m.end() + 10].replace("\n", " "))
    return out


def test_every_number_on_the_front_door_is_marked():
    """README.md quotes no measured number that the check above cannot see."""
    assert unmarked_numbers((REPO / "README.md").read_text()) == []


def test_unmarked_numbers_are_found():
    text = "Pearson 0.93 here, 0.5 <!-- results: r.json#a --> there, 1,124 s and `0.7` in code\n```\n0.8\n```\n"
    found = unmarked_numbers(text)
    assert len(found) == 2 and "0.93 here" in found[0] and "1,124 s" in found[1]
