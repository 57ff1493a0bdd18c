"""Shared pytest fixtures and the optional-tool policy.

Tests that need an optional tool (a cross compiler, an emulator, clang) call
:func:`require_tool`; it skips when the tool is absent, except when the environment variable
``SMAMPC_REQUIRE_ALL=1`` is set (as ``.ci/run`` does), where a missing tool is a failure.
"""

from __future__ import annotations

import os
import shutil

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


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator (each test gets the same stream)."""
    return np.random.default_rng(20261214)
