"""The adaptive GPC as a generated C library, loaded with ctypes and started from a model.

:func:`compiled_adaptive_gpc` generates the adaptive controller's step (closed-form law,
eq. 41, or the current-limited variant) once per process and settings, builds it for the host,
and returns a :class:`~smampc.codegen.CompiledController` whose state starts from a given
start-up model (:func:`compiled_initial_state`) and hold current — the C counterpart of
``AdaptiveGpc(model, settings)`` started bumplessly at that current.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_range
from smampc.adaptive import AdaptiveGpcSettings, build_step_function, model_check
from smampc.adaptive.controller import start_model
from smampc.codegen._build import build_host
from smampc.codegen._constrained import build_constrained_step_function
from smampc.codegen._generate import generate
from smampc.codegen._load import CompiledController
from smampc.codegen._manifest import Manifest
from smampc.exceptions import SettingsError
from smampc.model import Carima
from smampc.safety import start_temperature

__all__ = ["compiled_adaptive_gpc", "compiled_initial_state"]

FloatArray = NDArray[np.float64]


def compiled_initial_state(manifest: Manifest, model: Carima,
                           initial_covariance: float) -> FloatArray:
    """The C controller's initial state for a start-up model (θ, D = P0 diagonal, θ_law).

    Parameters
    ----------
    manifest : Manifest
        Manifest of the generated library (its ``x`` slices and initial state ``x0``).
    model : Carima
        Start-up model; its sizes must match the manifest's ``theta``.
    initial_covariance : float
        Scale of the initial RLS covariance ``P(0) = initial_covariance·I`` (eq. 13's
        start; ``AdaptiveGpcSettings.p0``): the UD factorisation's ``D`` starts at
        ``initial_covariance`` in every entry (``U`` as in the manifest's ``x0``).

    Returns
    -------
    ndarray, shape (NX,)
        Equal to ``AdaptiveGpc(model, settings).x`` for the same settings.

    Raises
    ------
    SettingsError
        ``model``'s number of parameters is not the manifest's.
    """
    # the generated initial state (empty histories, thermal estimate at ambient, …) with the
    # start-up model's θ and covariance written over it
    x = np.array(manifest.x0, dtype=float)
    th = model.theta
    d0 = np.full(th.shape, initial_covariance)
    for name, value in (("theta", th), ("D", d0), ("theta_law", th)):
        sl = manifest.slice_of("x", name)
        if x[sl].shape != value.shape:
            raise SettingsError(f"model has {th.shape[0]} parameters; the manifest's {name} "
                                f"has {x[sl].shape[0]}")
        x[sl] = value
    return x


#: built libraries of this process: settings ``repr`` → (sources, shared library, manifest)
_LIB_CACHE: dict[str, tuple[Path, Path, Manifest]] = {}


def compiled_adaptive_gpc(
    model: Carima,
    settings: AdaptiveGpcSettings | None = None,
    *,
    constrained: bool = False,
    work_dir: str | os.PathLike[str] | None = None,
    u0: float = 0.0,
    restart: bool = False,
) -> CompiledController:
    """The adaptive GPC as generated C, loaded with ctypes, started from ``model``.

    The library is generated and built once per process, settings and variant,
    into ``work_dir`` (default: a new temporary directory); later calls only load it and set
    the initial state, so every call returns an independent controller whose trajectory
    depends only on ``model``, ``settings`` and ``u0`` (not on what ran before in the process).

    Parameters
    ----------
    model : Carima
        Start-up model (must pass :func:`smampc.adaptive.model_check`).
    settings : AdaptiveGpcSettings, optional
        Tuning (paper defaults). ``law`` is ignored: ``constrained`` chooses the variant.
    constrained : bool
        False: the closed-form law (eq. 41, :func:`smampc.adaptive.build_step_function`).
        True: the current-limited variant
        (:func:`smampc.codegen.build_constrained_step_function`: the same QP as
        ``AdaptiveGpc(law="qp")``, solved exactly in C by a box active-set method instead of
        OSQP); ``settings.du_max`` must be infinite.
    work_dir : path, optional
        Where to generate and build.
    u0 : float, A
        Start at this applied current (``u_prev``, and the thermal estimate at its steady state
        for ``u0``; a bumpless start from a hold current).
    restart : bool
        Start as after a power cycle: ``u_prev`` = ``u0`` but the thermal estimate left where
        the generated library initialises it (its ``x0``), whatever the wire's history.

    Returns
    -------
    CompiledController
        ``reset()``/``step(y, w_future)``, ``horizon = n2``.

    Raises
    ------
    SettingsError
        ``model`` fails the model check, or ``u0`` is outside ``[u_min, u_max]``.
    smampc.exceptions.CompileError
        The generated library does not build.
    """
    s = AdaptiveGpcSettings() if settings is None else settings
    s = dataclasses.replace(s, law="qp" if constrained else "closed")
    ok, reason = model_check(model, s)
    if not ok:
        raise SettingsError(f"model fails the model check: {reason}")
    key = repr(s)
    if key not in _LIB_CACHE:
        base = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix="smampc-robust-"))
        step: Any
        if constrained:
            step, manifest = build_constrained_step_function(s)
        else:
            step, manifest = build_step_function(s)
        src = base / ("src_qp" if constrained else "src")
        generate(step, manifest, src)
        built = build_host(src, base / ("build_qp" if constrained else "build"), replay=False)
        template = CompiledController(built.shared_library, source_dir=src)
        _LIB_CACHE[key] = (src, built.shared_library, template.manifest)
    src, lib, man = _LIB_CACHE[key]
    x0 = compiled_initial_state(man, model, s.p0)
    x0[man.slice_of("x", "u_prev")] = check_range("u0", u0, s.u_min, s.u_max)
    # the wire has been held at u0 (a command history): the thermal estimate starts at the
    # worst case advanced over that hold, its steady state for u0 (as
    # smampc.experiments.StartFromHold does for the Python controller)
    if s.thermal is not None and not restart:
        th = start_model(s)  # s.thermal, or the learned cooling's conservative prior
        t0 = start_temperature(th, history=(u0, math.inf))
        x0[man.slice_of("x", "t_est")] = t0
        x0[man.slice_of("x", "tripped")] = float(t0 >= th.t_trip)
        x0[man.slice_of("x", "frozen_t0")] = t0
        x0[man.slice_of("x", "t_excess")] = 0.0  # a known history: no assumed excess
    return CompiledController(lib, man, x0=x0)
