"""The examples in the docstrings run, so the documentation cannot drift from the code.

Every module of the package is imported and its doctests (``>>>`` examples) are run with
NumPy's print options of the docs (``legacy=False``). A module whose import needs an
optional extra that is not installed is skipped, unless ``SMAMPC_REQUIRE_ALL=1`` (CI).
"""

from __future__ import annotations

import doctest
import importlib
import os
import pkgutil

import numpy as np
import pytest

import smampc

MODULES = sorted(
    m.name for m in pkgutil.walk_packages(smampc.__path__, prefix="smampc.")
    if m.name != "smampc.__main__"
)


def _import(name: str) -> object:
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        if os.environ.get("SMAMPC_REQUIRE_ALL") == "1":
            raise
        pytest.skip(f"{name}: {exc}")


@pytest.mark.parametrize("name", ["smampc", *MODULES])
def test_docstring_examples(name: str) -> None:
    module = _import(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(module, name, extraglobs={"np": np}) if t.examples]
    out: list[str] = []
    for t in tests:
        if getattr(t, "filename", None) and not str(t.filename).startswith(
            os.path.dirname(smampc.__file__)
        ):
            continue  # a re-exported object defined elsewhere
        runner.run(t, out=out.append)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, "".join(out)
