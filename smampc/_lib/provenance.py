"""Provenance of a run and the one JSON rule for non-finite numbers (private).

:func:`run_metadata` is what every output of the toolbox records about the run that made it
(``metrics.json``, ``report.md``, the per-run JSON of :class:`smampc.sim.SimResult`): a run id,
the UTC time, the versions of smampc and the numerical packages, the git commit of the source
tree when the package runs from a git checkout, the seed and the tuning.

Non-finite numbers in JSON
--------------------------
Strict JSON has no NaN or infinity. The rule, used by every JSON file smampc writes
(:func:`to_json_safe`, read back by :func:`from_json_safe`):

* a non-finite number is written as ``null``; ``null`` alone means NaN ("not available",
  e.g. the overshoot of a sine, the temperature of a linear plant);
* an **infinite** value also gets a sibling entry in the same object, named after its key
  with the suffix ``_nonfinite``: ``"inf"`` or ``"-inf"`` for a number, and for a list
  ``{"inf": [indices], "-inf": [indices]}``.

So ``{"settling_time_s": null, "settling_time_s_nonfinite": "inf"}`` is +∞ and
``{"overshoot_pct": null}`` is NaN. A reader that ignores the ``_nonfinite`` keys sees every
non-finite value as missing, which is what pandas and JavaScript do with ``null``.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import math
import platform
import subprocess
import uuid
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["NONFINITE_SUFFIX", "from_json_safe", "git_commit", "run_metadata", "to_json_safe",
           "versions"]

#: Suffix of the sibling key that names an infinite value (see the module docstring).
NONFINITE_SUFFIX = "_nonfinite"

_VERSION_OF = ("smampc", "numpy", "scipy", "casadi", "osqp", "control", "matplotlib")


def versions() -> dict[str, str]:
    """Versions of smampc, its numerical dependencies and Python (``"not installed"`` if absent)."""
    from importlib import metadata

    out: dict[str, str] = {}
    for name in _VERSION_OF:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            try:
                out[name] = str(getattr(importlib.import_module(name), "__version__", "unknown"))
            except ImportError:
                out[name] = "not installed"
    out["python"] = platform.python_version()
    return out


def git_commit(path: str | Path | None = None) -> dict[str, Any] | None:
    """The git commit of the checkout the smampc package runs from, or None.

    None when smampc is not run from a git checkout (an installed wheel), when git is not
    installed, or when the package's files are not tracked in the enclosing repository.

    Returns
    -------
    dict or None
        ``{"commit": 40 hex digits, "dirty": bool}`` (``dirty``: tracked files differ from
        the commit).
    """
    here = Path(__file__).resolve().parent if path is None else Path(path)

    def git(*args: str) -> str | None:
        try:
            proc = subprocess.run(["git", "-C", str(here), *args], capture_output=True,
                                  text=True, timeout=5, check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        return proc.stdout.strip() if proc.returncode == 0 else None

    if git("ls-files", "--error-unmatch", "__init__.py") is None:
        return None
    commit = git("rev-parse", "HEAD")
    if commit is None:
        return None
    status = git("status", "--porcelain", "--untracked-files=no", "--", ".")
    return {"commit": commit, "dirty": bool(status)}


def _plain(obj: Any) -> Any:
    """Dataclasses and numpy values as plain Python (for the tuning record)."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return _plain(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return repr(obj)


def run_metadata(*, seed: int | None = None, tuning: Any = None,
                 run_id: str | None = None, **extra: Any) -> dict[str, Any]:
    """What a run's outputs record about it.

    Parameters
    ----------
    seed : int, optional
        The run's seed.
    tuning : dataclass, dict or None
        Settings of the controllers (dataclasses are expanded field by field).
    run_id : str, optional
        Default: ``<UTC time>-<8 hex digits>``, unique per call.
    **extra
        Further entries (e.g. ``quick=True``).

    Returns
    -------
    dict
        ``run_id``, ``created_utc`` (ISO 8601), ``versions`` (:func:`versions`), ``git``
        (:func:`git_commit`, or None), ``seed``, ``tuning`` and ``extra``'s entries; JSON-able
        after :func:`to_json_safe`.

    Examples
    --------
    >>> meta = run_metadata(seed=3, tuning={"n2": 20})
    >>> meta["seed"], meta["tuning"], sorted(meta["versions"])[:2]
    (3, {'n2': 20}, ['casadi', 'control'])
    """
    now = _dt.datetime.now(_dt.timezone.utc)
    rid = run_id if run_id is not None else f"{now:%Y%m%dT%H%M%SZ}-{uuid.uuid4().hex[:8]}"
    doc: dict[str, Any] = {
        "run_id": rid,
        "created_utc": now.isoformat(timespec="seconds"),
        "versions": versions(),
        "git": git_commit(),
        "seed": seed,
        "tuning": _plain(tuning),
    }
    doc.update({k: _plain(v) for k, v in extra.items()})
    return doc


# ---------------------------------------------------------------------------- JSON rule
def _number(x: float) -> tuple[float | None, str | None]:
    """``(value or None, "inf" / "-inf" / None)``."""
    if math.isfinite(x):
        return x, None
    if math.isnan(x):
        return None, None
    return None, "inf" if x > 0 else "-inf"


def _is_number(v: Any) -> bool:
    return isinstance(v, (float, np.floating)) and not isinstance(v, bool)


def to_json_safe(obj: Any) -> Any:
    """``obj`` as strict-JSON-able Python, non-finite numbers by the module's rule.

    Dicts, lists, tuples, numpy arrays and scalars, bools, ints, strings and None are
    converted; anything else becomes its ``repr``.

    Examples
    --------
    >>> to_json_safe({"a": float("inf"), "b": float("nan"), "w": [0.0, float("-inf")]})
    {'a': None, 'a_nonfinite': 'inf', 'b': None, 'w': [0.0, None], 'w_nonfinite': {'-inf': [1]}}
    """
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k, v in obj.items():
            key = str(k)
            if _is_number(v):
                val, tag = _number(float(v))
                out[key] = val
                if tag is not None:
                    out[key + NONFINITE_SUFFIX] = tag
            elif isinstance(v, (list, tuple, np.ndarray)):
                out[key], where = _list(v)
                if where:
                    out[key + NONFINITE_SUFFIX] = where
            else:
                out[key] = to_json_safe(v)
        return out
    if isinstance(obj, (list, tuple, np.ndarray)):
        return _list(obj)[0]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if _is_number(obj):
        return _number(float(obj))[0]
    if obj is None or isinstance(obj, str):
        return obj
    return repr(obj)


def _list(seq: Any) -> tuple[list[Any], dict[str, list[int]]]:
    items = seq.tolist() if isinstance(seq, np.ndarray) else list(seq)
    out: list[Any] = []
    where: dict[str, list[int]] = {}
    for i, v in enumerate(items):
        if _is_number(v):
            val, tag = _number(float(v))
            out.append(val)
            if tag is not None:
                where.setdefault(tag, []).append(i)
        else:
            out.append(to_json_safe(v))
    return out, where


def from_json_safe(obj: Any) -> Any:
    """Undo :func:`to_json_safe`: restore ±inf from the ``_nonfinite`` siblings.

    ``null`` stays None inside dicts of mixed content; a number field or list element whose
    sibling names an infinity becomes ``±inf``. (Arrays are decoded by their readers:
    ``None`` → NaN.) The form ``{"nonfinite": "inf"}`` of earlier files is read too.
    """
    if isinstance(obj, dict):
        if set(obj) == {"nonfinite"}:  # earlier files
            return float(obj["nonfinite"])
        out: dict[str, Any] = {}
        for k, v in obj.items():
            if k.endswith(NONFINITE_SUFFIX) and k[: -len(NONFINITE_SUFFIX)] in obj:
                continue
            tag = obj.get(k + NONFINITE_SUFFIX)
            if tag is not None and v is None and isinstance(tag, str):
                out[k] = float(tag)
            elif isinstance(tag, dict) and isinstance(v, list):
                vals = [from_json_safe(x) for x in v]
                for name, idx in tag.items():
                    for i in idx:
                        vals[i] = float(name)
                out[k] = vals
            else:
                out[k] = from_json_safe(v)
        return out
    if isinstance(obj, list):
        return [from_json_safe(v) for v in obj]
    return obj
