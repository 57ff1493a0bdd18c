"""pytest hooks for the notebooks run by nbmake (``make test``).

``06_deployment`` builds the generated C, so it needs a host C compiler (``cc``/``gcc``/
``clang`` or ``$CC``): without one it is skipped, as the tests in ``tests/`` skip an absent
tool — except under ``SMAMPC_REQUIRE_ALL=1`` (set by ``.ci/run``), where it runs and fails
with the compiler lookup's message. Its Cortex-M4/QEMU part skips itself with a message.
"""

from __future__ import annotations

import os
from typing import Any

import pytest

_NEEDS_C_COMPILER = {"06_deployment.ipynb"}


def _have_c_compiler() -> bool:
    from smampc.codegen._build import find_compiler

    try:
        find_compiler()
    except RuntimeError:
        return False
    return True


def pytest_collection_modifyitems(config: Any, items: list[Any]) -> None:
    if os.environ.get("SMAMPC_REQUIRE_ALL") == "1":
        return
    needs = [it for it in items if os.path.basename(str(it.fspath)) in _NEEDS_C_COMPILER]
    if needs and not _have_c_compiler():
        mark = pytest.mark.skip(reason="no C compiler (cc, gcc, clang or $CC) is installed")
        for it in needs:
            it.add_marker(mark)
