"""Report functions longer than a limit and the cyclomatic complexity over a limit.

``python tools/check_size.py [--max-lines 100] [--max-complexity 20] [paths …]`` prints every
function (or method) whose body is longer than ``--max-lines`` lines (the docstring excluded:
numpydoc sections are documentation, not code to read through) or whose McCabe complexity
(counted as ruff's C901 counts it) exceeds ``--max-complexity``, and exits 1 if there is any that
is not listed in ``ALLOWED`` with its reason.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

#: qualified name -> why it stays long or branchy (generated or table-driven code)
ALLOWED: dict[str, str] = {
    "smampc/estimation/_model.py:wire_model": (
        "builds the CasADi wire model (state, lot parameters, RK4 substeps, memory, outputs) "
        "as one sequence of symbolic definitions; a split into named builders is pending"),
    "smampc/pmpc/_graphs.py:pmpc_graphs": (
        "builds the physics MPC's seven CasADi Functions (candidates, normal equations, QP "
        "init and iteration, trial, conditioning, hold) from one set of shared symbols; a "
        "split into one builder per Function is pending"),
}


def _complexity(node: ast.AST) -> int:
    score = 1
    for sub in ast.walk(node):
        if sub is not node and isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                ast.Lambda)):
            continue
        if isinstance(sub, (ast.If, ast.For, ast.While, ast.AsyncFor, ast.IfExp,
                            ast.ExceptHandler, ast.With, ast.AsyncWith, ast.Assert)):
            score += 1 if not isinstance(sub, (ast.With, ast.AsyncWith)) else 0
        elif isinstance(sub, ast.BoolOp):
            score += len(sub.values) - 1
        elif isinstance(sub, ast.comprehension):
            score += 1 + len(sub.ifs)
        elif isinstance(sub, ast.match_case):
            score += 1
    return score


def _body_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    body = fn.body
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None),
                                                            ast.Constant):
        body = body[1:]
    if not body:
        return 0
    return (body[-1].end_lineno or body[-1].lineno) - body[0].lineno + 1


def check(paths: list[Path], max_lines: int, max_cc: int) -> list[str]:
    out: list[str] = []
    for path in paths:
        tree = ast.parse(path.read_text(), filename=str(path))
        stack: list[tuple[ast.AST, str]] = [(tree, "")]
        while stack:
            node, prefix = stack.pop()
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.ClassDef):
                    stack.append((child, f"{prefix}{child.name}."))
                elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    name = f"{path.as_posix()}:{prefix}{child.name}"
                    n, cc = _body_lines(child), _complexity(child)
                    if (n > max_lines or cc > max_cc) and name not in ALLOWED:
                        out.append(f"{name}:{child.lineno}: {n} lines, complexity {cc}")
                    stack.append((child, f"{prefix}{child.name}."))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", default=["smampc"])
    ap.add_argument("--max-lines", type=int, default=100)
    ap.add_argument("--max-complexity", type=int, default=20)
    a = ap.parse_args(argv)
    files = sorted(f for p in a.paths for f in (Path(p).rglob("*.py") if Path(p).is_dir()
                                                 else [Path(p)]))
    bad = check(files, a.max_lines, a.max_complexity)
    print("\n".join(bad) if bad else "every function within the limits")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
