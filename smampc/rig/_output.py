"""What a rig run leaves behind: CSV and MATLAB logs, ``timing.json``, figures; model files."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc._lib.provenance import to_json_safe as _jsonable
from smampc.model import Carima
from smampc.rig._loop import RigRun
from smampc.sim import _SIGNALS

__all__ = ["MODEL_FORMAT", "load_model_file", "log_columns", "write_model_file", "write_run"]

FloatArray = NDArray[np.float64]

#: Name and version of the model files ``smampc identify`` writes and ``smampc run`` reads.
MODEL_FORMAT = ("smampc-model", 1)


def log_columns(run: RigRun) -> dict[str, FloatArray]:
    """Every per-sample column of a run: signals (unit suffix), timing, diagnostics.

    Parameters
    ----------
    run : RigRun
        A run of :func:`~smampc.rig.run_realtime`.

    Returns
    -------
    dict of str to ndarray
        ``measured_mm``, ``current_A`` …, ``t_<column>_s`` and ``diag_<name>``, in the
        order ``log.csv`` has them.
    """
    r = run.result
    cols: dict[str, FloatArray] = {f"{n}_{u}": np.asarray(getattr(r, n), dtype=float)
                                   for n, u in _SIGNALS}
    cols.update({f"t_{k}_s": v for k, v in run.timing.items()})
    cols.update({f"diag_{k}": v for k, v in r.diagnostics.items()})
    return cols


def write_run(run: RigRun, out: Path, *, metrics: dict[str, float] | None = None,
              figures: bool = True) -> list[Path]:
    """Write ``log.csv``, ``log.mat``, ``timing.json`` (and ``metrics.json``) and the PNGs.

    ``log.mat`` (``scipy.io.savemat``) holds one column vector per CSV column (names with
    characters MATLAB refuses replaced by ``_``) and ``metadata_json``, the run's metadata,
    events and timing statistics as a JSON string.

    Parameters
    ----------
    run : RigRun
        A run of :func:`~smampc.rig.run_realtime`.
    out : Path
        Output directory (created).
    metrics : dict, optional
        Tracking metrics to write as ``metrics.json``.
    figures : bool
        Also ``tracking.png`` and ``timing.png``.

    Returns
    -------
    list of Path
        The files written.
    """
    from scipy.io import savemat

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cols = log_columns(run)
    written = []
    p = out / "log.csv"
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        for row in zip(*cols.values(), strict=True):
            w.writerow([repr(float(x)) for x in row])
    written.append(p)
    meta = {"metadata": run.result.metadata, "events": run.events, "timing": run.stats}
    mat: dict[str, Any] = {k.replace("-", "_"): v.reshape(-1, 1) for k, v in cols.items()}
    mat["metadata_json"] = json.dumps(_jsonable(meta))
    p = out / "log.mat"
    savemat(str(p), mat, do_compression=True)
    written.append(p)
    p = out / "timing.json"
    p.write_text(json.dumps(_jsonable(run.stats), indent=1, allow_nan=False))
    written.append(p)
    if metrics is not None:
        p = out / "metrics.json"
        p.write_text(json.dumps(_jsonable(metrics), indent=1, allow_nan=False))
        written.append(p)
    p = out / "events.json"
    p.write_text(json.dumps(_jsonable(run.events), indent=1, allow_nan=False))
    written.append(p)
    if figures:
        written += _figures(run, out)
    return written


def _hist(ax: Any, data: FloatArray) -> None:
    finite = data[np.isfinite(data)]
    if finite.size:
        ax.hist(finite, bins=50 if np.ptp(finite) > 1e-9 * max(1.0, np.max(np.abs(finite)))
                else 1)


def _figures(run: RigRun, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = run.result
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].plot(r.time, r.reference, "k--", lw=1, label="reference")
    ax[0].plot(r.time, r.measured, lw=1, label="measured")
    ax[0].set_ylabel("position, mm")
    ax[0].legend(loc="best")
    ax[1].plot(r.time, r.command, lw=1, label="controller")
    ax[1].plot(r.time, r.current, lw=1, label="written to the drive")
    ax[1].set_ylabel("current, A")
    ax[1].set_xlabel("time, s")
    ax[1].legend(loc="best")
    fig.tight_layout()
    p1 = out / "tracking.png"
    fig.savefig(p1, dpi=110)
    plt.close(fig)

    t = run.timing
    dt = float(run.stats["ts_s"])
    fig, ax = plt.subplots(1, 3, figsize=(11, 3.4))
    period = np.diff(t["wake"]) * 1e3
    if period.size:
        _hist(ax[0], period)
    ax[0].axvline(dt * 1e3, color="k", lw=0.8)
    ax[0].set_xlabel("period, ms")
    _hist(ax[1], t["compute"] * 1e3)
    ax[1].set_xlabel("compute, ms")
    ax[2].plot(r.time, t["lateness"] * 1e3, lw=0.8)
    ax[2].axhline(run.stats["overruns"]["threshold_s"] * 1e3, color="r", lw=0.8,
                  label="overrun threshold")
    ax[2].set_xlabel("time, s")
    ax[2].set_ylabel("write − deadline, ms")
    ax[2].legend(loc="best")
    fig.tight_layout()
    p2 = out / "timing.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def write_model_file(path: Path, model: Carima, *, hold_current: float, i_max: float,
                     source: str, fit: dict[str, float] | None = None) -> Path:
    """Write a model file (JSON): the CARIMA model, the hold current and where it came from.

    Format ``{"format": "smampc-model", "version": 1, "model": {"a", "b", "delay", "dt"},
    "hold_current": A, "i_max": A, "source": str, "fit": {...}}``.

    Parameters
    ----------
    path : Path
        The file (its directory is created).
    model : Carima
        The model.
    hold_current : float
        A; the current the wire was held at (a run's bumpless start).
    i_max : float
        A; the drive's limit.
    source : str
        Where the model came from (free text).
    fit : dict, optional
        Fit figures (e.g. ``one_step_percent``).

    Returns
    -------
    Path
        ``path``.
    """
    doc = {"format": MODEL_FORMAT[0], "version": MODEL_FORMAT[1],
           "model": {"a": [float(v) for v in model.a], "b": [float(v) for v in model.b],
                     "delay": int(model.delay), "dt": float(model.dt)},
           "hold_current": float(hold_current), "i_max": float(i_max), "source": source,
           "fit": fit or {}}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_jsonable(doc), indent=1, allow_nan=False))
    return path


def load_model_file(path: Path) -> dict[str, Any]:
    """Read a model file (:func:`write_model_file`).

    Parameters
    ----------
    path : Path
        The file.

    Returns
    -------
    dict
        ``{"model": Carima, "hold_current": A, "i_max": A, "source": str, "fit": dict}``.

    Raises
    ------
    OSError
        If the file cannot be read.
    KeyError
        If an entry is missing.
    ValueError
        Not a smampc model file (or not JSON), a version this smampc cannot read, or a
        hold current that is not finite and ≥ 0.
    """
    doc = json.loads(Path(path).read_text())
    if not isinstance(doc, dict) or doc.get("format") != MODEL_FORMAT[0]:
        raise ValueError(f"{path}: not a smampc model file (format {MODEL_FORMAT[0]!r})")
    if doc.get("version") != MODEL_FORMAT[1]:
        raise ValueError(f"{path}: model file version {doc.get('version')!r}; this smampc "
                         f"reads version {MODEL_FORMAT[1]}")
    m = doc["model"]
    hold = float(doc["hold_current"])
    if not math.isfinite(hold) or hold < 0:
        raise ValueError(f"{path}: hold_current={hold!r} must be finite and >= 0")
    return {"model": Carima(m["a"], m["b"], delay=int(m["delay"]), dt=float(m["dt"])),
            "hold_current": hold, "i_max": float(doc["i_max"]),
            "source": str(doc.get("source", "")), "fit": doc.get("fit", {})}
