"""Robustness study: many perturbed wires × experiments × controllers, in parallel (issue 8.3).

``smampc robustness --n N --out DIR`` (:func:`robustness_main`) draws ``N`` perturbed rigs —
:meth:`smampc.plant.SmaParameters.lot_variation` (transformation temperatures ±5 K, convection
``h_scale`` 0.5–1.5, load ±10 %, ambient 10–40 °C) plus a random sensor noise and an injected
sensor fault — identifies each one like a user would (PRBS, batch ARX, SIMC PID), and runs a
representative subset of the paper's experiments with each controller behind the safety
:class:`~smampc.safety.Supervisor`. The runs are spread over a Dask cluster (a
``distributed.LocalCluster`` by default, or an existing scheduler), with a tqdm progress bar;
DIR receives ``report.md``, ``results.json`` and PNG distributions of the RMSE per controller.

Experiments (a subset of the paper's section 4, so that n = 1000 takes minutes)
-------------------------------------------------------------------------------
``step``
    0 → 3 mm step at t = 1 s, 30 s (Figs. 5–6); RMSE over t ≥ 8 s (after the rise).
``sine20``
    20 s period sine 2.5 ± 1.5 mm, two periods (Fig. 7); RMSE over the second period.

The 80 s sine and the pulse are left out: they test the same tracking at lower speed (the 20 s
sine is the harder one) and would triple the cost.

Controllers (all behind a :class:`~smampc.safety.Supervisor` built from the *nominal* wire)
------------------------------------------------------------------------------------------
``gpc``
    Adaptive GPC, closed-form law (eq. 41), as the generated C library
    (:class:`~smampc.codegen.CompiledController`, same graph as :class:`~smampc.AdaptiveGpc`),
    PID fallback.
``cgpc``
    Adaptive GPC with the current-limited QP (:class:`~smampc.AdaptiveGpc`, ``law="qp"``),
    PID fallback.
``pid``
    The SIMC PID of the identified model.

Injected sensor faults (one per wire, uniformly): ``none``; ``glitch`` (one NaN sample);
``spike`` (one sample +4 mm); ``disconnect`` (NaN from 80 % of the run to its end: the fault must
latch and the current be 0 within 3 samples; the RMSE window ends at the disconnect).

Safety checks per run (all must be 0): non-finite commands; commands outside ``[0, I_max]``;
slew violations of the Supervisor's rule ``u_k ≤ u_(k−1) + slew · dt``; wire temperature at or
above the trip (the plant's 120 °C cut-off) or a plant overheat-guard trip; a disconnect not
answered by zero current within 3 samples.

Tracking spec (stated here, reported as a share of runs): RMSE ≤ 0.25 mm on ``step`` (t ≥ 8 s)
and ≤ 0.35 mm on ``sine20`` (second period), for runs without a disconnect before the window
ends (a disconnect truncates the window).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._validation import check_int, check_range
from smampc.constrained import ConstrainedGpc, OsqpSettings
from smampc.model import Carima

__all__ = [
    "CONTROLLERS",
    "EXPERIMENTS",
    "FAULTS",
    "ConstrainedGpcController",
    "GpcController",
    "RobustnessSettings",
    "RunResult",
    "Spec",
    "WireCase",
    "compiled_initial_state",
    "draw_cases",
    "robustness_main",
    "run_case",
    "run_study",
    "summarize",
    "write_report",
]

FloatArray = NDArray[np.float64]

#: controllers of the study
CONTROLLERS = ("gpc", "cgpc", "pid")
#: experiments of the study (name → (reference kind, duration s, metric window start s))
EXPERIMENTS: dict[str, tuple[str, float, float]] = {
    "step": ("step", 30.0, 8.0),
    "sine20": ("sine", 40.0, 20.0),
}
#: injected sensor faults
FAULTS = ("none", "glitch", "spike", "disconnect")


# ====================================================================== controller adapters
class _HistoryLaw:
    """Shared part of the fixed-model GPC adapters: histories and ``u = u(t−1) + Δu``."""

    def __init__(self, n_y: int, n_du: int, n1: int, n2: int, u_min: float, u_max: float):
        self._n_y, self._n_du = n_y, n_du
        self.n1, self.n2 = n1, n2
        self.u_min, self.u_max = u_min, u_max
        self.horizon = n2
        self.info: dict[str, float] = {}
        self.reset()

    def reset(self) -> None:
        """Empty histories (filled with the first sample), zero current."""
        self.y_past = np.zeros(self._n_y)
        self.du_past = np.zeros(self._n_du)
        self.u = 0.0
        self._primed = False
        self.info = {}

    def _push_y(self, y: float) -> None:
        if not self._primed:
            self.y_past[:] = y
            self._primed = True
        else:
            self.y_past = np.concatenate([[y], self.y_past[:-1]])

    def _apply(self, du: float) -> float:
        u = self.u + du
        if self._n_du:
            self.du_past = np.concatenate([[u - self.u], self.du_past[:-1]])
        self.u = u
        return u

    def track(self, u_applied: float) -> None:
        """Record the command actually applied (bumpless transfer, anti-windup of Δ)."""
        if math.isfinite(u_applied):
            if self._n_du:
                self.du_past[0] += u_applied - self.u
            self.u = float(u_applied)


class ConstrainedGpcController(_HistoryLaw):
    """:class:`~smampc.ConstrainedGpc` with the sample protocol ``reset()``/``step(y, w)``.

    A small adapter: it keeps the histories ``y(t), y(t−1), …`` and ``Δu(t−1), …`` and applies
    ``u(t) = u(t−1) + Δu(t)``. Measurements are passed to the QP *unvalidated* (NaN
    included), so the QP's own failure policy is what keeps the command safe; the adapter
    adds nothing that could hide a failure.

    Parameters
    ----------
    model : Carima
        Fixed prediction model.
    n1, n2, nu, move_weight : int, int, int, float
        GPC tuning (paper: 4, 20, 7, 0.25).
    u_min, u_max : float, A
        Current limits.
    du_max : float, A, optional
        Slew limit per sample.
    solver : OsqpSettings, optional

    Attributes
    ----------
    info : dict of float
        ``qp_status`` (OSQP status value), ``qp_fallback`` (:class:`~smampc.constrained.
        Fallback` code) and ``healthy`` (1 when the QP solution was applied), for
        :func:`smampc.safety.wrap`'s fallback switch.
    """

    def __init__(
        self,
        model: Carima,
        *,
        n1: int = 4,
        n2: int = 20,
        nu: int = 7,
        move_weight: float = 0.25,
        u_min: float = 0.0,
        u_max: float = 0.85,
        du_max: float | None = None,
        solver: OsqpSettings | None = None,
    ) -> None:
        self.qp = ConstrainedGpc(
            model, n1=n1, n2=n2, nu=nu, move_weight=move_weight, u_min=u_min, u_max=u_max,
            du_max=du_max, solver=solver,
        )
        s = self.qp.settings
        super().__init__(s.n_y_past, s.n_du_past, s.n1, s.n2, self.qp.u_min, self.qp.u_max)

    def reset(self) -> None:
        """Empty histories, zero current, and a cold-started QP."""
        super().reset()
        if hasattr(self, "qp"):
            self.qp.reset()

    def step(self, y: float, w_future: ArrayLike) -> float:
        """One sample: measurement ``y`` (mm), preview ``w_future[k] = r(t+k)`` → u(t) (A)."""
        w = np.asarray(w_future, dtype=float).ravel()[self.n1 : self.n2 + 1]
        self._push_y(float(y))
        du = self.qp.increment(self.y_past, self.du_past, w, u_prev=self.u)
        info = self.qp.last_info
        fb = float(info.fallback) if info is not None else 0.0
        self.info = {
            "qp_status": float(info.status_val) if info is not None else 0.0,
            "qp_fallback": fb,
            "healthy": float(fb == 0.0),
        }
        return self._apply(du)


class GpcController(_HistoryLaw):
    """:class:`~smampc.Gpc` (unconstrained, eq. 41) with the sample protocol, then a clamp.

    ``u(t) = clip(u(t−1) + Δu(t), u_min, u_max)``; a non-finite measurement or increment holds
    the last command and reports ``info["healthy"] = 0``.
    """

    def __init__(
        self,
        model: Carima,
        *,
        n1: int = 4,
        n2: int = 20,
        nu: int = 7,
        move_weight: float = 0.25,
        u_min: float = 0.0,
        u_max: float = 0.85,
    ) -> None:
        from smampc.gpc import Gpc

        self.gpc = Gpc(model, n1=n1, n2=n2, nu=nu, move_weight=move_weight)
        s = self.gpc.settings
        super().__init__(s.n_y_past, s.n_du_past, s.n1, s.n2, u_min, u_max)

    def step(self, y: float, w_future: ArrayLike) -> float:
        """One sample → u(t) (A), finite and within ``[u_min, u_max]``."""
        w = np.asarray(w_future, dtype=float).ravel()[self.n1 : self.n2 + 1]
        yf = float(y)
        du = math.nan
        if math.isfinite(yf) and np.all(np.isfinite(w)):
            self._push_y(yf)
            du = float(self.gpc.gain @ (w - self.gpc.Fy @ self.y_past - self.gpc.Fu @ self.du_past))
        if not math.isfinite(du):
            self.info = {"healthy": 0.0}
            return self._apply(0.0)
        self.info = {"healthy": 1.0}
        u = min(max(self.u + du, self.u_min), self.u_max)
        return self._apply(u - self.u)


# ====================================================================== compiled adaptive GPC
def compiled_initial_state(manifest: Any, model: Carima, p0: float) -> FloatArray:
    """The C controller's initial state for a start-up model (θ, D = p0·1, θ_law).

    Parameters
    ----------
    manifest : smampc.codegen.Manifest
        Manifest of the generated library (its ``x`` slices).
    model : Carima
        Start-up model; its sizes must match the manifest's ``theta``.
    p0 : float
        Initial covariance scale ``P0 = p0·I`` (``AdaptiveGpcSettings.p0``).

    Returns
    -------
    ndarray, shape (NX,)
        Equal to ``AdaptiveGpc(model, settings).x`` for the same settings.
    """
    x = np.zeros(manifest.nx)
    th = model.theta
    for name, value in (("theta", th), ("D", np.full(th.shape, p0)), ("theta_law", th)):
        sl = manifest.slice_of("x", name)
        if x[sl].shape != value.shape:
            raise ValueError(f"model has {th.shape[0]} parameters; the manifest's {name} has "
                             f"{x[sl].shape[0]}")
        x[sl] = value
    return x


_LIB_CACHE: dict[str, tuple[Path, Path, Any]] = {}


def compiled_adaptive_gpc(
    model: Carima, settings: Any = None, *, work_dir: str | os.PathLike[str] | None = None
) -> Any:
    """The adaptive GPC as generated C, loaded with ctypes, started from ``model``.

    The library is generated and built once per process and settings (≈ 2 s), into
    ``work_dir`` (default: a new temporary directory); later calls only load it.

    Parameters
    ----------
    model : Carima
        Start-up model (must pass :func:`smampc.adaptive.model_check`).
    settings : AdaptiveGpcSettings, optional
        Tuning (paper defaults).
    work_dir : path, optional
        Where to generate and build.

    Returns
    -------
    smampc.codegen.CompiledController
        ``reset()``/``step(y, w_future)``, ``horizon = n2``.
    """
    from smampc.adaptive import AdaptiveGpcSettings, build_step_function, model_check
    from smampc.codegen import CompiledController, build_host, generate

    s = AdaptiveGpcSettings() if settings is None else settings
    ok, reason = model_check(model, s)
    if not ok:
        raise ValueError(f"model fails the model check: {reason}")
    key = repr(s)
    if key not in _LIB_CACHE:
        base = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix="smampc-robust-"))
        step, manifest = build_step_function(s)
        src = base / "src"
        generate(step, manifest, src)
        built = build_host(src, base / "build", replay=False)
        template = CompiledController(built.shared_library, source_dir=src)
        _LIB_CACHE[key] = (src, built.shared_library, template.manifest)
    src, lib, man = _LIB_CACHE[key]
    return CompiledController(lib, man, x0=compiled_initial_state(man, model, s.p0))
