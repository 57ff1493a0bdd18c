"""The committed design notebooks are clean (no outputs) and use only the public API (issue 7).

The notebooks themselves are executed by nbmake (``pytest --nbmake notebooks``); this file only
checks what is committed, and the stripping tool ``notebooks/strip.py``.
"""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
EXPECTED = (
    "01_sma_rig",
    "02_identification",
    "03_gpc_design",
    "04_paper_reproduction",
    "05_current_limits",
    "06_deployment",
    "07_physics_mpc",
)
PRIVATE_IMPORT = re.compile(r"(from\s+smampc(\.\w+)*\._\w+|import\s+smampc(\.\w+)*\._\w+"
                            r"|from\s+smampc(\.\w+)*\s+import\s+[^\n]*\b_\w+)")


def _strip_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("nb_strip", NOTEBOOKS / "strip.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _load(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text(encoding="utf-8"))


def _paths() -> list[Path]:
    return sorted(NOTEBOOKS.glob("*.ipynb"))


def test_every_issue_notebook_is_present() -> None:
    names = {p.stem for p in _paths()}
    assert set(EXPECTED) <= names, f"missing: {sorted(set(EXPECTED) - names)}"


@pytest.mark.parametrize("path", _paths(), ids=lambda p: p.stem)
def test_committed_notebook_has_no_outputs(path: Path) -> None:
    nb = _load(path)
    problems = _strip_module().clean_problems(nb)
    assert problems == [], f"{path.name}: {problems}; run python notebooks/strip.py"
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [] and cell["execution_count"] is None


@pytest.mark.parametrize("path", _paths(), ids=lambda p: p.stem)
def test_notebook_structure_and_public_api(path: Path) -> None:
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    cells = nb.cells
    assert cells[0].cell_type == "markdown", "opens with what it shows"
    assert cells[-1].cell_type == "markdown", "closes with conclusions"
    code = "\n".join(c.source for c in cells if c.cell_type == "code")
    assert "assert " in code, "the key numbers are asserted"
    assert not PRIVATE_IMPORT.search(code), PRIVATE_IMPORT.search(code)
    # notebooks must not write into the repository: outputs go to temporary directories
    assert "savefig(" not in code or "tempfile" in code


def test_strip_removes_outputs_and_is_idempotent(tmp_path: Path) -> None:
    strip = _strip_module()
    dirty = {
        "cells": [
            {"cell_type": "markdown", "metadata": {}, "source": "# t"},
            {"cell_type": "code", "execution_count": 3, "metadata": {"scrolled": True,
             "execution": {"iopub.status.busy": "x"}}, "source": "1 + 1",
             "outputs": [{"output_type": "execute_result", "execution_count": 3,
                          "data": {"text/plain": "2"}, "metadata": {}}]},
        ],
        "metadata": {"widgets": {"state": {}}},
        "nbformat": 4,
        "nbformat_minor": 5,
    }
    path = tmp_path / "dirty.ipynb"
    path.write_text(json.dumps(dirty), encoding="utf-8")
    assert len(strip.clean_problems(_load(path))) == 5
    assert strip.main(["--check", str(path)]) == 1
    assert strip.strip_file(path) is True
    clean = _load(path)
    assert strip.clean_problems(clean) == []
    assert clean["cells"][1]["outputs"] == [] and clean["cells"][1]["execution_count"] is None
    assert clean["cells"][1]["source"] == "1 + 1"
    first = path.read_bytes()
    assert strip.strip_file(path) is False
    assert path.read_bytes() == first
    assert strip.main(["--check", str(path)]) == 0
