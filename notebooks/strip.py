"""Strip outputs and execution counts from Jupyter notebooks (run before committing).

Usage::

    python notebooks/strip.py                 # strip every notebooks/*.ipynb in place
    python notebooks/strip.py a.ipynb b.ipynb # strip the given files
    python notebooks/strip.py --check         # list unclean notebooks, exit 1 if any

A clean notebook has no cell outputs, ``execution_count`` null in every code cell, no
per-cell execution metadata (``execution``, ``collapsed``, ``scrolled``) and no notebook-level
``widgets`` state. The file is written as nbformat writes it (JSON, one-space indent, keys
sorted, trailing newline), so stripping twice gives identical bytes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["clean_problems", "main", "strip_file", "strip_notebook"]

_CELL_META_DROP = ("execution", "collapsed", "scrolled", "ExecuteTime")
_NB_META_DROP = ("widgets",)


def strip_notebook(nb: dict[str, Any]) -> dict[str, Any]:
    """Return ``nb`` (a notebook as parsed JSON) with outputs and execution state removed.

    The argument is modified in place and returned.
    """
    for cell in nb.get("cells", []):
        meta = cell.get("metadata", {})
        for key in _CELL_META_DROP:
            meta.pop(key, None)
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
    for key in _NB_META_DROP:
        nb.get("metadata", {}).pop(key, None)
    return nb


def clean_problems(nb: dict[str, Any]) -> list[str]:
    """What makes ``nb`` unclean, one message per problem (empty list: clean)."""
    problems = []
    for i, cell in enumerate(nb.get("cells", [])):
        if cell.get("cell_type") == "code":
            if cell.get("outputs"):
                problems.append(f"cell {i}: {len(cell['outputs'])} outputs")
            if cell.get("execution_count") is not None:
                problems.append(f"cell {i}: execution_count={cell['execution_count']}")
        for key in _CELL_META_DROP:
            if key in cell.get("metadata", {}):
                problems.append(f"cell {i}: metadata[{key!r}]")
    for key in _NB_META_DROP:
        if key in nb.get("metadata", {}):
            problems.append(f"notebook metadata[{key!r}]")
    return problems


def _dumps(nb: dict[str, Any]) -> str:
    return json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n"


def strip_file(path: str | Path) -> bool:
    """Strip ``path`` in place; return True if the file changed."""
    path = Path(path)
    before = path.read_text(encoding="utf-8")
    after = _dumps(strip_notebook(json.loads(before)))
    if after != before:
        path.write_text(after, encoding="utf-8")
        return True
    return False


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (see the module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path,
                        help="notebooks (default: every *.ipynb next to this script)")
    parser.add_argument("--check", action="store_true",
                        help="only report unclean notebooks; exit status 1 if any")
    args = parser.parse_args(argv)
    files = args.files or sorted(Path(__file__).resolve().parent.glob("*.ipynb"))
    bad = 0
    for f in files:
        if args.check:
            problems = clean_problems(json.loads(Path(f).read_text(encoding="utf-8")))
            if problems:
                bad += 1
                print(f"{f}: " + "; ".join(problems))
        elif strip_file(f):
            print(f"stripped {f}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
