"""Results directories written so that an interrupted run cannot look complete.

A run writes everything into a staging directory inside the output directory
(``OUT/.partial-<run id>/``); only when every file is written does :func:`publish` move the
results into place: first the old ``metrics.json`` is removed, then every other entry is
replaced (each an atomic rename on one file system), and ``metrics.json`` — the completion
marker, carrying the run id — comes last. So at any moment ``OUT`` holds either the previous
complete run (an interruption while computing or writing), or no ``metrics.json`` at all (an
interruption while publishing), never a ``metrics.json`` beside another run's files.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Iterator
from datetime import datetime, timezone
from pathlib import Path

__all__ = ["COMPLETION_MARKER", "new_run_id", "publish", "staging", "utc_now"]

#: the file written last; its presence (with the run's id) marks a complete run
COMPLETION_MARKER = "metrics.json"
_PARTIAL = ".partial-"


def new_run_id() -> str:
    """A unique run id: UTC time to the second and 8 random hex digits."""
    return f"{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}-{uuid.uuid4().hex[:8]}"


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


@contextlib.contextmanager
def staging(out: Path, run_id: str) -> Iterator[Path]:
    """A staging directory ``out/.partial-<run_id>``, published on success, removed on failure.

    Yields
    ------
    Path
        Where the run writes its results.
    """
    out.mkdir(parents=True, exist_ok=True)
    stage = out / f"{_PARTIAL}{run_id}"
    stage.mkdir()
    try:
        yield stage
        publish(stage, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def publish(stage: Path, out: Path) -> None:
    """Move every entry of ``stage`` into ``out``, the completion marker last.

    Entries of ``out`` that the run did not produce are left alone (another command's
    results in a subdirectory, for instance).
    """
    with contextlib.suppress(FileNotFoundError):
        (out / COMPLETION_MARKER).unlink()
    entries = sorted(stage.iterdir(), key=lambda p: p.name == COMPLETION_MARKER)
    for src in entries:
        dst = out / src.name
        if dst.is_dir() and not dst.is_symlink():
            old = out / f"{_PARTIAL}old-{src.name}-{uuid.uuid4().hex[:8]}"
            os.replace(dst, old)
            os.replace(src, dst)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(src, dst)
