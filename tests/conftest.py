"""Shared pytest fixtures and the optional-tool policy.

Tests that need an optional tool (a cross compiler, an emulator, clang) call
:func:`require_tool`; it skips when the tool is absent, except when the environment variable
``SMAMPC_REQUIRE_ALL=1`` is set (as ``.ci/run`` does), where a missing tool is a failure.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

REQUIRE_ALL = os.environ.get("SMAMPC_REQUIRE_ALL", "") == "1"


def require_tool(name: str) -> str:
    """Return the path of executable ``name``, or skip (fail under SMAMPC_REQUIRE_ALL=1)."""
    path = shutil.which(name)
    if path is None:
        msg = f"required tool {name!r} is not installed"
        if REQUIRE_ALL:
            pytest.fail(msg + " (SMAMPC_REQUIRE_ALL=1 turns this skip into a failure)")
        pytest.skip(msg)
    return path


def run_valgrind(exe: Path, csv: Path) -> tuple[int, int]:
    """Run ``exe csv`` under valgrind memcheck; return (error count, total heap allocations).

    Shared by the host-verification tests of the generated C (stand-in and real step).
    """
    vg = require_tool("valgrind")
    proc = subprocess.run([vg, "--tool=memcheck", "--error-exitcode=97", "--leak-check=full",
                           str(exe), str(csv)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    errors = re.search(r"ERROR SUMMARY: (\d+) errors", proc.stderr)
    allocs = re.search(r"total heap usage: ([\d,]+) allocs", proc.stderr)
    assert errors and allocs, proc.stderr
    return int(errors.group(1)), int(allocs.group(1).replace(",", ""))


@pytest.fixture(scope="session")
def held():
    """The nominal wire started at its hold state at 2.5 mm, and the hold current (A)."""
    import dataclasses

    from smampc.experiments import settle_current
    from smampc.plant import SmaParameters

    p = SmaParameters()
    i0, state = settle_current(p, 2.5)
    return dataclasses.replace(p, initial_temperature=float(state[0]),
                               initial_martensite=float(state[1])), i0


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator (each test gets the same stream)."""
    return np.random.default_rng(20261214)


@pytest.fixture(autouse=True, scope="session")
def _compiled_step_cache(tmp_path_factory):
    """AdaptiveGpc's compiled steps (``smampc.codegen._native``) are cached under the session's
    tmp directory, never in the user's cache: tests write only under tmp paths."""
    old = os.environ.get("SMAMPC_CACHE_DIR")
    os.environ["SMAMPC_CACHE_DIR"] = str(tmp_path_factory.mktemp("smampc-cache"))
    yield
    if old is None:
        os.environ.pop("SMAMPC_CACHE_DIR", None)
    else:
        os.environ["SMAMPC_CACHE_DIR"] = old
