"""Benchmark: mutation score of the test suite (planted one-line defects, one at a time).

Run: ``python benchmarks/bench_mutation.py [--modules growth/lsystem_expr.py,sway/integrators/modal.py]
[--max-mutants 60] [--seed 0] [--timeout S] [--jobs 1] [--json out.json] [--survivors-of out.json]
[--list [--diff]]``

Each mutant is one small change of the kind developers really write, made on the syntax tree of
one module (``ast``; no new dependency):

- ``binop``: ``+`` <-> ``-``, ``*`` <-> ``/``, ``//`` -> ``/``, ``**`` -> ``*``, ``%`` -> ``//``,
  ``&`` <-> ``|``, ``<<`` <-> ``>>`` (also in ``+=`` and friends: ``augassign``);
- ``compare``: the boundary ``<`` <-> ``<=``, ``>`` <-> ``>=``, and ``==`` <-> ``!=``,
  ``is`` <-> ``is not``, ``in`` <-> ``not in``; ``compare-negate``: ``<`` -> ``>=`` and so on;
- ``boolop``: ``and`` <-> ``or``; ``negate-cond``: ``if c`` / ``while c`` / ``a if c else b`` ->
  ``not c``; ``drop-not``: ``not c`` -> ``c``; ``drop-minus``: ``-x`` -> ``x``;
- ``const``: an integer ``n`` -> ``n + 1`` and ``n - 1``, a float ``x`` -> ``x + 1``,
  ``True`` <-> ``False``; ``slice``: ``a[i:j]`` -> ``a[i + 1:j]`` and ``a[i:j - 1]`` (bounds that
  are not literals; literal bounds are ``const`` mutants);
- ``swap-args``: the two positional arguments of a two-argument call exchanged (not of calls
  whose arguments commute: ``min``, ``np.maximum``, ``np.add``, ...); ``min-max``:
  ``min`` <-> ``max`` (also ``np.minimum`` <-> ``np.maximum``);
- ``return-none``: ``return x`` -> ``return None``; ``del-call``: a call statement dropped
  (``pass``); ``loop-ctl``: ``break`` <-> ``continue``.

Docstrings, annotations, f-strings (messages) and ``__all__`` are not mutated. The module source
of a mutant is the mutated tree unparsed (``ast.unparse`` round-trips every module of the project
exactly), so each mutant is valid Python and differs from the original; ones that would not
compile or change nothing are left out.

The runner copies the project to a temporary folder once (the worktree is never touched), checks
that each module's tests pass there unmutated, then for each sampled mutant writes the mutated
module into the copy, runs that module's tests (``MODULE_TESTS``, else the test files that name
the module) with ``pytest -x`` under a per-mutant timeout, and restores the module. A mutant is
*killed* when the tests fail (or error, or time out) and *survives* when they pass. It prints the
score per module, the total, and every surviving mutant as ``file:line operator: before -> after``.
Sampling is deterministic for a given ``--seed``: the candidates of each module are shuffled by a
generator seeded from the seed and the module path and taken in that order.

A survivor is either a gap in the tests or an *equivalent* mutant (no behaviour changes, e.g.
``x < 0`` -> ``x <= 0`` where ``x == 0`` gives the same result both ways); deciding which needs a
person. This is a benchmark, not part of CI: a run takes minutes.
"""

from __future__ import annotations

import argparse
import ast
import copy
import difflib
import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("growth", "sway", "export")

#: module -> the test files run against its mutants (most telling first: pytest stops at the first
#: failure). Modules not listed use the test files that name them (see ``tests_for``).
MODULE_TESTS: dict[str, list[str]] = {
    "growth/lsystem_expr.py": [
        "tests/growth/test_lsystem_expr.py",
        "tests/growth/test_defects_regression.py",
        "tests/growth/test_mutation_kills.py",
        "tests/growth/test_lsystem.py",
        "tests/growth/test_lsystem_errors.py",
    ],
    "growth/lsystem.py": [
        "tests/growth/test_lsystem.py",
        "tests/growth/test_lsystem_errors.py",
        "tests/growth/test_defects_regression.py",
        "tests/growth/test_presets_abop.py",
    ],
    "growth/turtle.py": [
        "tests/growth/test_turtle.py",
        "tests/growth/test_defects_regression.py",
        "tests/growth/test_presets_abop.py",
    ],
    "growth/nodes.py": ["tests/growth/test_nodes_placement.py", "tests/growth/test_nodetree_basics.py"],
    "export/usd.py": [
        "tests/export/test_usd.py",
        "tests/export/test_defects_regression.py",
        "tests/export/test_mutation_kills.py",
    ],
    "export/skinning.py": ["tests/export/test_skinning.py", "tests/export/test_usd.py"],
    "export/tube.py": ["tests/export/test_mesh.py", "tests/export/test_usd.py"],
    "export/mesh.py": ["tests/export/test_mesh.py"],
    "sway/integrators/modal.py": [
        "tests/sway/test_modal.py",
        "tests/sway/test_defects_regression.py",
        "tests/sway/test_mutation_kills.py",
    ],
    "sway/model.py": [
        "tests/sway/test_model.py",
        "tests/sway/test_defects_regression.py",
        "tests/sway/test_branch_convergence.py",
        "tests/sway/test_calibration.py",
    ],
    "sway/forces/elastic.py": [
        "tests/sway/test_model.py",
        "tests/sway/test_defects_regression.py",
        "tests/sway/test_branch_convergence.py",
        "tests/sway/test_calibration.py",
    ],
    "sway/forces/drag.py": ["tests/sway/test_model.py", "tests/sway/test_wind.py"],
    "sway/integrators/base.py": ["tests/sway/test_integrate.py", "tests/sway/test_paper_examples.py"],
    "sway/integrators/symplectic.py": ["tests/sway/test_integrate.py", "tests/sway/test_paper_examples.py"],
    "sway/integrators/verlet.py": ["tests/sway/test_integrate.py", "tests/sway/test_paper_examples.py"],
    "sway/integrators/implicit.py": ["tests/sway/test_integrate.py", "tests/sway/test_paper_examples.py"],
    "sway/simulate.py": ["tests/sway/test_integrate.py", "tests/sway/test_paper_examples.py"],
    "sway/reference/beam.py": ["tests/sway/test_beam.py"],
    "sway/wind.py": ["tests/sway/test_wind.py"],
}

_COPY_IGNORE = shutil.ignore_patterns(
    ".git", "__pycache__", "*.pyc", ".pytest_cache", "*.usda", "*.usdc", "*.usdz", "*.npz", "*.glb",
    "venv", ".venv", "out", "*.egg-info", ".numba_cache",
)


# -- mutation generation ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Mutant:
    """One planted change: where, which operator, and the code before and after."""

    path: str  # module path relative to the project root, e.g. "growth/lsystem_expr.py"
    node: int  # index of the mutated node in the walk order of the module's tree
    operator: str
    variant: int  # which change of that operator at that node
    line: int
    column: int
    before: str
    after: str

    def describe(self) -> str:
        return f"{self.path}:{self.line} {self.operator}: {self.before} -> {self.after}"


_BINOP_SWAP = {
    ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.FloorDiv: ast.Div,
    ast.Pow: ast.Mult, ast.Mod: ast.FloorDiv, ast.BitAnd: ast.BitOr, ast.BitOr: ast.BitAnd,
    ast.LShift: ast.RShift, ast.RShift: ast.LShift,
}
_CMP_BOUNDARY = {
    ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq,
    ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In,
}
_CMP_NEGATE = {ast.Lt: ast.GtE, ast.LtE: ast.Gt, ast.Gt: ast.LtE, ast.GtE: ast.Lt}
#: calls whose two arguments commute: swapping them is an equivalent mutant, never made
_COMMUTATIVE = {"min", "max", "minimum", "maximum", "fmin", "fmax", "hypot", "add", "multiply", "logical_and",
                "logical_or", "union1d", "intersect1d", "isclose", "allclose", "array_equal", "gcd", "lcm"}
_MIN_MAX = {"min": "max", "max": "min", "minimum": "maximum", "maximum": "minimum", "fmin": "fmax", "fmax": "fmin"}


def _is_docstring(parent: ast.AST, field: str, index: int, node: ast.AST) -> bool:
    return (
        field == "body" and index == 0
        and isinstance(parent, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)
    )


def _is_dunder_all(node: ast.AST) -> bool:
    return isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets)


def walk(tree: ast.AST) -> list[tuple[ast.AST, ast.AST | None, str | None, int | None]]:
    """Every mutable node with its parent slot, depth first in field order (deterministic).

    Docstrings, annotations, f-strings and ``__all__`` are left out with everything inside them.
    """
    out: list = []

    def visit(node, parent, field, index):
        out.append((node, parent, field, index))
        for name, value in ast.iter_fields(node):
            if name in ("annotation", "returns", "type_comment"):
                continue
            items = value if isinstance(value, list) else [value]
            for i, item in enumerate(items):
                if not isinstance(item, ast.AST) or isinstance(item, ast.JoinedStr):
                    continue
                if isinstance(value, list) and (_is_docstring(node, name, i, item) or _is_dunder_all(item)):
                    continue
                visit(item, node, name, i if isinstance(value, list) else None)

    visit(tree, None, None, None)
    return out


def _set_slot(parent: ast.AST, field: str, index: int | None, new: ast.AST) -> None:
    if index is None:
        setattr(parent, field, new)
    else:
        getattr(parent, field)[index] = new


def _number(value) -> ast.AST:
    return ast.Constant(value) if value >= 0 else ast.UnaryOp(ast.USub(), ast.Constant(-value))


def _call_name(node: ast.Call) -> str | None:
    return node.func.id if isinstance(node.func, ast.Name) else node.func.attr if isinstance(node.func, ast.Attribute) else None


def _candidates(node: ast.AST, parent: ast.AST | None) -> list[tuple[str, int]]:
    """(operator, variant) pairs that apply to ``node``."""
    out = []
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOP_SWAP:
        out.append(("binop", 0))
    elif isinstance(node, ast.AugAssign) and type(node.op) in _BINOP_SWAP:
        out.append(("augassign", 0))
        out.append(("del-stmt", 0))
    elif isinstance(node, ast.Compare):
        for i, op in enumerate(node.ops):
            if type(op) in _CMP_BOUNDARY:
                out.append(("compare", i))
            if type(op) in _CMP_NEGATE:
                out.append(("compare-negate", i))
    elif isinstance(node, ast.BoolOp):
        out.append(("boolop", 0))
    elif isinstance(node, ast.UnaryOp):
        if isinstance(node.op, ast.USub):
            out.append(("drop-minus", 0))
        elif isinstance(node.op, ast.Not):
            out.append(("drop-not", 0))
    if isinstance(node, (ast.If, ast.While, ast.IfExp)) and not (
        isinstance(node.test, ast.UnaryOp) and isinstance(node.test.op, ast.Not)
    ):
        out.append(("negate-cond", 0))
    if isinstance(node, ast.Constant) and type(node.value) in (bool, int, float):
        if isinstance(node.value, bool):
            out.append(("const", 0))
        elif isinstance(node.value, int):
            out.extend([("const", 0), ("const", 1)])
        else:
            out.append(("const", 0))
    if isinstance(node, ast.Slice):
        if node.lower is not None and not isinstance(node.lower, ast.Constant):
            out.append(("slice", 0))
        if node.upper is not None and not isinstance(node.upper, ast.Constant):
            out.append(("slice", 1))
    if isinstance(node, ast.Call):
        positional = [a for a in node.args if not isinstance(a, ast.Starred)]
        name = _call_name(node)
        if len(node.args) == 2 and len(positional) == 2 and ast.dump(node.args[0]) != ast.dump(node.args[1]):
            out.append(("swap-args", 0))
        if name in _MIN_MAX:
            out.append(("min-max", 0))
    if isinstance(node, ast.Return) and node.value is not None and not (
        isinstance(node.value, ast.Constant) and node.value.value is None
    ):
        out.append(("return-none", 0))
    if isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
        out.append(("del-stmt", 0))
    if isinstance(node, (ast.Break, ast.Continue)):
        out.append(("loop-ctl", 0))
    return out


def _apply(node: ast.AST, parent, field, index, operator: str, variant: int) -> tuple[ast.AST, ast.AST]:
    """Apply one mutation in place on a fresh tree; return (focus before, focus after) for the report."""
    before = copy.deepcopy(node)
    if operator in ("binop", "augassign"):
        node.op = _BINOP_SWAP[type(node.op)]()
        return before, node
    if operator in ("compare", "compare-negate"):
        table = _CMP_BOUNDARY if operator == "compare" else _CMP_NEGATE
        node.ops[variant] = table[type(node.ops[variant])]()
        return before, node
    if operator == "boolop":
        node.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        return before, node
    if operator in ("drop-minus", "drop-not"):
        _set_slot(parent, field, index, node.operand)
        return before, node.operand
    if operator == "negate-cond":
        test_before = copy.deepcopy(node.test)
        node.test = ast.UnaryOp(ast.Not(), node.test)
        return test_before, node.test
    if operator == "const":
        v = node.value
        if isinstance(v, bool):
            new = ast.Constant(not v)
        elif isinstance(v, int):
            new = _number(v + 1 if variant == 0 else v - 1)
        else:
            new = _number(v + 1.0)
        _set_slot(parent, field, index, new)
        return before, new
    if operator == "slice":
        if variant == 0:
            node.lower = ast.BinOp(node.lower, ast.Add(), ast.Constant(1))
        else:
            node.upper = ast.BinOp(node.upper, ast.Sub(), ast.Constant(1))
        return before, node
    if operator == "swap-args":
        node.args = [node.args[1], node.args[0]]
        return before, node
    if operator == "min-max":
        if isinstance(node.func, ast.Name):
            node.func.id = _MIN_MAX[node.func.id]
        else:
            node.func.attr = _MIN_MAX[node.func.attr]
        return before, node
    if operator == "return-none":
        node.value = ast.Constant(None)
        return before, node
    if operator == "del-stmt":
        new = ast.Pass()
        _set_slot(parent, field, index, new)
        return before, new
    if operator == "loop-ctl":
        new = ast.Continue() if isinstance(node, ast.Break) else ast.Break()
        _set_slot(parent, field, index, new)
        return before, new
    raise ValueError(f"unknown mutation operator {operator!r}")


def _short(node: ast.AST, limit: int = 90) -> str:
    text = " ".join(ast.unparse(node).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def candidate_sites(source: str, path: str = "<module>") -> list[tuple[int, str, int]]:
    """Every (node index, operator, variant) mutation site of a module, in walk order."""
    tree = ast.parse(source, filename=path)
    sites = []
    for i, (node, parent, _field, _index) in enumerate(walk(tree)):
        for operator, variant in _candidates(node, parent):
            sites.append((i, operator, variant))
    return sites


def make_mutant(source: str, path: str, site: tuple[int, str, int], original_dump: str | None = None):
    """The mutant for one site as ``(Mutant, mutated source)``, or None if it would not compile or
    changes nothing."""
    index, operator, variant = site
    tree = ast.parse(source, filename=path)
    original_dump = original_dump or ast.dump(tree)
    node, parent, field, slot = walk(tree)[index]
    if operator == "swap-args" and _call_name(node) in _COMMUTATIVE:
        return None  # equivalent by construction (kept as a site so the sample of the others stays put)
    line, column = getattr(node, "lineno", 0), getattr(node, "col_offset", 0)
    before, after = _apply(node, parent, field, slot, operator, variant)
    ast.fix_missing_locations(tree)
    try:
        mutated = ast.unparse(tree)
        compile(mutated, path, "exec")
    except (SyntaxError, ValueError, RecursionError):
        return None
    if ast.dump(ast.parse(mutated)) == original_dump:
        return None
    return Mutant(path, index, operator, variant, line, column, _short(before), _short(after)), mutated


def generate_mutants(source: str, path: str = "<module>", *, max_mutants: int | None = None,
                     seed: int = 0) -> list[tuple[Mutant, str]]:
    """Valid, distinct mutants of one module: all, or a deterministic sample of ``max_mutants``.

    Returns:
        ``(Mutant, mutated source)`` pairs sorted by line.
    """
    sites = candidate_sites(source, path)
    order = list(range(len(sites)))
    if max_mutants is not None:
        random.Random(f"{seed}:{path}").shuffle(order)
    original_dump = ast.dump(ast.parse(source, filename=path))
    out = []
    for k in order:
        made = make_mutant(source, path, sites[k], original_dump)
        if made is not None:
            out.append(made)
            if max_mutants is not None and len(out) >= max_mutants:
                break
    out.sort(key=lambda m: (m[0].line, m[0].column, m[0].node, m[0].operator, m[0].variant))
    return out


# -- running ----------------------------------------------------------------------------------------


@dataclass
class MutantResult:
    mutant: Mutant
    outcome: str  # "killed", "survived", "timeout", "error"
    seconds: float
    detail: str = ""


def tests_for(module: str, root: Path = ROOT) -> list[str]:
    """The test files run against a module's mutants (``MODULE_TESTS``, else the files naming it)."""
    if module in MODULE_TESTS:
        return [t for t in MODULE_TESTS[module] if (root / t).is_file()]
    dotted = module[:-3].replace("/", ".")
    package, name = dotted.rsplit(".", 1)
    found = []
    for test in sorted((root / "tests").rglob("test_*.py")):
        text = test.read_text(encoding="utf-8")
        if dotted in text or f"from {package} import {name}" in text:
            found.append(str(test.relative_to(root)))
    return found


def _run_tests(copy_root: Path, tests: list[str], timeout: float) -> tuple[str, float, str]:
    env = dict(os.environ)
    env.update(
        PYTHONPATH=str(copy_root), PYTHONDONTWRITEBYTECODE="1", MPLBACKEND="Agg",
        NUMBA_CACHE_DIR=str(copy_root / ".numba_cache"),
    )
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=", *tests]
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=copy_root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # our own child's process group only
        proc.communicate()
        return "timeout", time.perf_counter() - start, f"over {timeout:.0f} s"
    seconds = time.perf_counter() - start
    text = out.decode("utf-8", "replace").strip().splitlines()
    last = text[-1] if text else ""
    if proc.returncode == 0:
        return "survived", seconds, last
    if proc.returncode in (1, 2):  # tests failed / collection or import error: caught
        failed = next((ln for ln in text if ln.startswith(("FAILED", "ERROR"))), last)
        return "killed", seconds, failed
    return "error", seconds, f"pytest exit {proc.returncode}: {last}"


def _write(path: Path, text: str, stamp: int) -> None:
    path.write_text(text, encoding="utf-8")
    # a fresh modification time for every version, so no bytecode or numba cache of another
    # version of the module can be taken for this one
    os.utime(path, ns=(stamp, stamp))


def run_module(module: str, copy_root: Path, *, max_mutants: int | None, seed: int, timeout: float | None,
               stamp: list[int], earlier: dict | None = None, log=print) -> tuple[list[MutantResult], str]:
    """Mutants of one module against its tests in the copy; returns results and a note.

    ``earlier``: mutant description -> outcome of an earlier run of the same module source; the
    mutants it saw killed keep that outcome and are not run again (tests only added since).
    """
    tests = tests_for(module, copy_root)
    if not tests:
        return [], "no test files found"
    target = copy_root / module
    original = target.read_text(encoding="utf-8")
    outcome, base_seconds, detail = _run_tests(copy_root, tests, timeout or 600.0)
    if outcome != "survived":
        return [], f"its tests do not pass unmutated ({outcome}: {detail})"
    limit = timeout if timeout is not None else max(30.0, 5.0 * base_seconds)
    mutants = generate_mutants(original, module, max_mutants=max_mutants, seed=seed)
    log(f"{module}: {len(mutants)} mutants, tests {' '.join(tests)} ({base_seconds:.1f} s unmutated, "
        f"timeout {limit:.0f} s)")
    results = []
    try:
        for k, (mutant, source) in enumerate(mutants, 1):
            before = (earlier or {}).get(mutant.describe())
            if before not in (None, "survived"):
                results.append(MutantResult(mutant, before, 0.0, "killed in the earlier run"))
                log(f"  [{k}/{len(mutants)}] {before:8s}   --   (earlier run) {mutant.describe()}")
                continue
            stamp[0] += 1_000_000_000
            _write(target, source, stamp[0])
            outcome, seconds, detail = _run_tests(copy_root, tests, limit)
            results.append(MutantResult(mutant, outcome, seconds, detail))
            log(f"  [{k}/{len(mutants)}] {outcome:8s} {seconds:5.1f} s  {mutant.describe()}")
    finally:
        stamp[0] += 1_000_000_000
        _write(target, original, stamp[0])
    return results, ""


def score(results: list[MutantResult]) -> float:
    """Killed (failed, errored or timed out) over all mutants, in percent."""
    if not results:
        return float("nan")
    return 100.0 * sum(r.outcome != "survived" for r in results) / len(results)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def default_modules(root: Path = ROOT) -> list[str]:
    return [str(p.relative_to(root)) for pkg in PACKAGES for p in sorted((root / pkg).glob("*.py"))
            if p.name != "__init__.py"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--modules", default=None,
                        help="comma-separated module paths (default: every module of growth/, sway/, export/)")
    parser.add_argument("--max-mutants", type=int, default=None, help="sample at most N mutants per module")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampling (default 0)")
    parser.add_argument("--timeout", type=float, default=None,
                        help="seconds per mutant (default: 5 x the unmutated test time, at least 30 s)")
    parser.add_argument("--jobs", type=int, default=1, help="modules run side by side, each in its own copy")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    parser.add_argument("--survivors-of", default=None, metavar="JSON",
                        help="rerun only the mutants that survived in this earlier --json run (same seed "
                             "and sample; the others keep their outcome): for a quick score after adding tests")
    parser.add_argument("--list", action="store_true", help="only list the sampled mutants, run nothing")
    parser.add_argument("--diff", action="store_true", help="with --list: show each mutant's changed lines")
    args = parser.parse_args(argv)
    if args.max_mutants is not None and args.max_mutants < 1:
        parser.error(f"--max-mutants must be >= 1, got {args.max_mutants}")
    if args.timeout is not None and not args.timeout > 0:
        parser.error(f"--timeout must be > 0 s, got {args.timeout}")
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    modules = [m.strip() for m in args.modules.split(",") if m.strip()] if args.modules else default_modules()
    for m in modules:
        if not (ROOT / m).is_file() or not m.endswith(".py"):
            parser.error(f"--modules: no module {m!r} under {ROOT}")

    if args.list:
        for m in modules:
            mutants = generate_mutants((ROOT / m).read_text(encoding="utf-8"), m, max_mutants=args.max_mutants,
                                       seed=args.seed)
            print(f"{m}: {len(mutants)} mutants; tests: {' '.join(tests_for(m)) or '(none)'}")
            plain = ast.unparse(ast.parse((ROOT / m).read_text(encoding="utf-8"))).splitlines() if args.diff else []
            for mutant, source in mutants:
                print(f"  {mutant.describe()}")
                if args.diff:
                    for line in difflib.unified_diff(plain, source.splitlines(), lineterm="", n=0):
                        if not line.startswith(("---", "+++", "@@")):
                            print(f"      {line}")
        return 0

    earlier: dict[str, dict] = {}
    if args.survivors_of:
        old = json.loads(Path(args.survivors_of).read_text(encoding="utf-8"))
        if old.get("seed") != args.seed or old.get("max_mutants") != args.max_mutants:
            parser.error(f"--survivors-of {args.survivors_of}: it ran with seed {old.get('seed')} and max mutants "
                         f"{old.get('max_mutants')}; run with the same --seed and --max-mutants")
        for m, entry in old.get("modules", {}).items():
            sha = entry.get("source_sha256")
            if sha is not None and sha != _sha256(ROOT / m):
                print(f"note: {m} changed since {args.survivors_of}; all its mutants run again")
                continue
            earlier[m] = {Mutant(**{k: r[k] for k in Mutant.__dataclass_fields__}).describe(): r["outcome"]
                          for r in entry.get("results", [])}
    started = time.perf_counter()
    results: dict[str, list[MutantResult]] = {}
    notes: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="treesway-mutation-") as tmp:
        def one(job: int, chunk: list[str]):
            copy_root = Path(tmp) / f"tree{job}"
            shutil.copytree(ROOT, copy_root, ignore=_COPY_IGNORE)
            stamp = [time.time_ns()]
            for m in chunk:
                results[m], notes[m] = run_module(m, copy_root, max_mutants=args.max_mutants, seed=args.seed,
                                                  timeout=args.timeout, stamp=stamp, earlier=earlier.get(m))

        chunks = [modules[j :: args.jobs] for j in range(min(args.jobs, len(modules)))]
        if len(chunks) == 1:
            one(0, chunks[0])
        else:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(len(chunks)) as pool:
                for f in [pool.submit(one, j, c) for j, c in enumerate(chunks)]:
                    f.result()

    print()
    print(f"{'module':32s} {'mutants':>7s} {'killed':>6s} {'timeout':>7s} {'error':>5s} {'survived':>8s} {'score':>7s}")
    every = []
    for m in modules:
        r = results.get(m, [])
        every += r
        if notes.get(m):
            print(f"{m:32s}  skipped: {notes[m]}")
            continue
        count = {o: sum(x.outcome == o for x in r) for o in ("killed", "timeout", "error", "survived")}
        print(f"{m:32s} {len(r):7d} {count['killed']:6d} {count['timeout']:7d} {count['error']:5d} "
              f"{count['survived']:8d} {score(r):6.1f}%")
    survived = [x for x in every if x.outcome == "survived"]
    print(f"{'total':32s} {len(every):7d} {'':6s} {'':7s} {'':5s} {len(survived):8d} {score(every):6.1f}%")
    print(f"({time.perf_counter() - started:.0f} s, seed {args.seed}, max mutants {args.max_mutants})")
    if survived:
        print("\nsurviving mutants:")
        for x in survived:
            print(f"  {x.mutant.describe()}")
    if args.json:
        data = {
            "seed": args.seed,
            "max_mutants": args.max_mutants,
            "modules": {m: {"score": score(results.get(m, [])), "note": notes.get(m, ""),
                            "source_sha256": _sha256(ROOT / m),
                            "results": [dict(asdict(x.mutant), outcome=x.outcome, seconds=round(x.seconds, 2),
                                             detail=x.detail) for x in results.get(m, [])]}
                        for m in modules},
            "total_score": score(every),
        }
        Path(args.json).write_text(json.dumps(data, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
