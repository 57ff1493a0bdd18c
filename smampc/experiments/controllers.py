"""The controllers of the suite, all designed from one identified rig (:func:`make_controller`).

``gpc``
    :class:`~smampc.adaptive.AdaptiveGpc`, closed-form law (eq. 41), the paper's tuning
    (N1 = 4, N2 = 20, Nu = 7, na = 5, nb = 4, λ = 0.25), RLS forgetting 0.98, command clamped
    into 0 … 0.85 A.
``cgpc``
    the same with ``law="qp"``: the current limits inside the optimisation (OSQP).
``pid``
    :func:`~smampc.pid.design_pid` on the same model, ``method="ms"`` (largest integral gain
    with maximum sensitivity ≤ 1.5 on the identified model), PI form, same limits,
    back-calculation anti-windup.
``pmpc``
    :class:`~smampc.pmpc.PhysicsMpc`: the wire's physics as the predictor (nominal datasheet
    parameters corrected by a grey-box fit of [h_scale, shift, ambient] to a 60-s record of
    heat pulses and free cooling taken on the rig from the hold state,
    :func:`smampc.estimation.fit_lot`), EKF state estimate, 5-s horizon, Gauss–Newton with
    candidate plans, same limits. It does not use the CARIMA model.

No supervisor is used, for any of them: the drive's clamp (0 … 0.85 A) and overheat
guard (120 °C) are the plant's, and the spec limits are checked on the results.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_range
from smampc.adaptive import AdaptiveGpc
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.experiments.identify import IdentifiedRig
from smampc.gpc import ConstrainedGpc, Gpc
from smampc.model import Carima
from smampc.pid import Pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.pmpc._controller import EMBEDDED_TUNING

__all__ = ["AVAILABLE_CONTROLLERS", "CONTROLLERS", "QUICK_PMPC", "StartFromHold", "make_controller",
           "pmpc_fit"]

FloatArray = NDArray[np.float64]

#: Controller names of the suite, in the order of the report's tables.
CONTROLLERS: tuple[str, ...] = ("gpc", "cgpc", "pid", "pmpc")
#: Every controller :func:`make_controller` builds (the suite's: ``pmpc``, the physics-model
#: MPC, carries the wire's reversal memory in its predictor and grey-box fit).
AVAILABLE_CONTROLLERS: tuple[str, ...] = CONTROLLERS


class StartFromHold:
    """A controller that starts bumplessly at the hold current.

    ``reset()`` resets the inner controller and then presets its last command to ``u0``
    (AdaptiveGpc: the applied-command state ``u_prev``; Pid: the integral state via
    ``reset(u0)``), so the first sample continues the hold current instead of stepping from
    0 A. An AdaptiveGpc's thermal estimate starts at its model's steady state for ``u0``
    (the wire has been held there), not at ambient, so its thermal protection does not
    under-estimate the warm wire. Everything else is forwarded (``step``, ``info``,
    ``horizon``, ``track``).

    Parameters
    ----------
    inner : AdaptiveGpc, Gpc, ConstrainedGpc or Pid
        The controller started at the hold.
    u0 : float
        Hold current, A (≥ 0).
    name : str
        Label (``"gpc"``, ``"cgpc"``, ``"pid"``).

    Raises
    ------
    SettingsTypeError
        ``inner`` is none of the above.
    SettingsError
        ``u0`` negative.
    """

    def __init__(self, inner: AdaptiveGpc | Pid | Gpc | ConstrainedGpc, u0: float, *,
                 name: str) -> None:
        if not isinstance(inner, (AdaptiveGpc, Pid, Gpc, ConstrainedGpc)):
            raise SettingsTypeError(f"inner={inner!r} must be an AdaptiveGpc, Gpc, ConstrainedGpc "
                            "or a Pid")
        self.inner = inner
        self.u0 = check_range("u0", u0, 0.0)
        self.name = name
        self.horizon = int(inner.horizon)
        self.reset()

    def reset(self) -> None:
        """Reset the inner controller, then preset its last command to ``u0``."""
        if isinstance(self.inner, AdaptiveGpc):
            self.inner.reset()
            self.inner.x[self.inner.layout["u_prev"]] = self.u0
            # the hold current is the command history: the estimate starts at the worst case
            # advanced over an unlimited hold (the model's steady state for u0)
            self.inner.reset(history=self.start_history)
            self.inner.x[self.inner.layout["u_prev"]] = self.u0
        else:
            self.inner.reset(self.u0)

    @property
    def start_history(self) -> tuple[float, float]:
        """The command history the wire starts from: ``(u0 A, inf s)`` (the hold)."""
        return (self.u0, math.inf)

    def step(self, y: float, w_future: FloatArray) -> float:
        """One sample of the inner controller.

        Parameters
        ----------
        y : float
            Measured position, mm.
        w_future : ndarray, shape (horizon + 1,)
            Reference preview ``w_future[k] = r(t + k·Ts)``, mm.

        Returns
        -------
        float
            The current command, A.
        """
        return float(self.inner.step(y, w_future))

    @property
    def info(self) -> dict[str, float]:
        """The inner controller's diagnostics."""
        return self.inner.info

    @property
    def theta(self) -> FloatArray | None:
        """The inner GPC's θ (the adaptive estimate, or the fixed model's), None for a PID."""
        return None if isinstance(self.inner, Pid) else self.inner.theta

    @property
    def model(self) -> Carima | None:
        """The inner GPC's model, None for a PID."""
        return None if isinstance(self.inner, Pid) else self.inner.model

    def track(self, u_applied: float) -> None:
        """Forward the applied current to the anti-windup (no-op for the adaptive GPC).

        Parameters
        ----------
        u_applied : float
            The current the drive applied, A.
        """
        if not isinstance(self.inner, AdaptiveGpc):
            self.inner.track(u_applied)

    def __repr__(self) -> str:
        return f"StartFromHold({self.name}, u0={self.u0:.5g} A, {self.inner!r})"


#: The physics MPC's tuning under ``smampc reproduce --quick`` (``run_suite(quick_pmpc=True)``;
#: the full suite, ``run_suite(quick=True)`` alone — the goldens — and the robustness study keep
#: the defaults): the embedded tuning (:data:`smampc.pmpc.EMBEDDED_TUNING` — horizon 40, 2 RK4
#: steps per sample, one Gauss–Newton start and iteration, 4 QP iterations, eight candidates),
#: so ``--quick`` shows what the microcontroller's tuning tracks. Measured (seed 0, quick
#: runs, RMSE mm, this tuning / the former quick tuning, one Gauss–Newton iteration from one
#: start at the default horizon): pulse 0.135 / 0.130, step 0.024 / 0.021, sine20 0.152 /
#: 0.084, sine80 0.0076 / 0.0088; the four runs took 15 s instead of 68 s (one loaded machine).
QUICK_PMPC: dict[str, Any] = dict(EMBEDDED_TUNING)


def make_controller(name: str, rig: IdentifiedRig, params: SmaParameters | None = None, *,
                    quick: bool = False) -> Any:
    """A fresh controller ``"gpc"``, ``"cgpc"``, ``"pid"`` or ``"pmpc"`` built from ``rig``.

    ``gpc``, ``cgpc`` and ``pid`` come from ``rig``'s model (a :class:`StartFromHold`);
    ``pmpc`` is a :class:`~smampc.pmpc.PhysicsMpc` on the lot parameters fitted to its own
    identification record (:func:`pmpc_fit`, taken once per rig), started at the hold current.

    Parameters
    ----------
    name : {"gpc", "cgpc", "pid", "pmpc"}
        The controller (module docstring).
    rig : IdentifiedRig
        The identification it is designed from.
    params : SmaParameters, optional
        For the current limit ``i_max`` (default ``rig.params``).
    quick : bool
        ``pmpc`` with :data:`QUICK_PMPC` (``smampc reproduce --quick``); the others unchanged.

    Returns
    -------
    StartFromHold or PhysicsMpc
        A controller with ``reset()``/``step(y, w_future)``, started at the hold current.

    Raises
    ------
    SettingsError
        Unknown name.
    """
    p = rig.params if params is None else params
    if name == "gpc":
        gs = dataclasses.replace(rig.gpc_settings, law="closed", u_max=p.i_max)
        return StartFromHold(AdaptiveGpc(rig.model, gs), rig.hold_current, name=name)
    if name == "cgpc":
        gs = dataclasses.replace(rig.gpc_settings, law="qp", u_max=p.i_max)
        return StartFromHold(AdaptiveGpc(rig.model, gs), rig.hold_current, name=name)
    if name == "pid":
        pid = rig.pid_design.pid(u_min=0.0, u_max=p.i_max)
        return StartFromHold(pid, rig.hold_current, name=name)
    if name == "pmpc":
        from smampc.pmpc import PhysicsMpc, PhysicsMpcSettings

        fit = pmpc_fit(rig, i_max=p.i_max)
        return PhysicsMpc(rig.hold_current, fit.theta,
                          PhysicsMpcSettings(u_max=p.i_max, dt=p.dt,
                                             **(QUICK_PMPC if quick else {})))
    raise SettingsError(f"name={name!r} is not one of {AVAILABLE_CONTROLLERS}")


_PMPC_FITS: weakref.WeakKeyDictionary[IdentifiedRig, Any] = weakref.WeakKeyDictionary()


def pmpc_fit(rig: IdentifiedRig, *, i_max: float | None = None) -> Any:
    """The grey-box fit of the physics MPC for ``rig`` (run once per rig, then cached).

    The identification record (:func:`smampc.estimation.run_identification`: heat pulses and
    free cooling, 60 s) is taken on the rig's wire from the common initial state, with the
    rig's noise seed; only its (current, measurement) pairs reach the fit. A fit worse than
    :data:`smampc.estimation.MAX_FIT_RMSE` raises :class:`smampc.estimation.PoorFitError`.

    Parameters
    ----------
    rig : IdentifiedRig
        The identified rig (its wire, noise seed and hold current).
    i_max : float, optional
        The drive's maximum current for the record, A (default the rig's).

    Returns
    -------
    LotFit
        The accepted fit.

    Raises
    ------
    PoorFitError
        If the fit is not usable.
    """
    if rig in _PMPC_FITS:
        return _PMPC_FITS[rig]
    i_top = rig.params.i_max if i_max is None else i_max
    fit = lot_fit_at_hold(rig.initial_params, rig.hold_current, seed=rig.seed, i_max=i_top,
                          dt=rig.params.dt)
    _PMPC_FITS[rig] = fit
    return fit


def lot_fit_at_hold(initial_params: SmaParameters, hold_current: float, *, seed: int,
                    i_max: float, dt: float) -> Any:
    """:func:`pmpc_fit` from the parts of the rig it uses (before the rig is complete).

    Parameters
    ----------
    initial_params : SmaParameters
        The wire at the common initial state (``IdentifiedRig.initial_params``).
    hold_current : float
        A.
    seed : int
        The rig's sensor-noise seed.
    i_max : float
        The drive's maximum current for the record, A.
    dt : float
        Sample time, s.

    Returns
    -------
    LotFit
        The accepted fit (:func:`pmpc_fit` of a rig with these parts).
    """
    from smampc.estimation import fit_lot, run_identification

    plant = SmaActuator(initial_params, seed=seed)
    u, y = run_identification(plant.step, hold_current, i_max=i_max, dt=dt)
    return fit_lot(u, y, hold_current, dt=dt).require()


def remember_pmpc_fit(rig: IdentifiedRig, fit: Any) -> None:
    """Make ``fit`` (:func:`lot_fit_at_hold` of ``rig``'s parts, computed elsewhere, e.g.
    in another process) the cached :func:`pmpc_fit` of ``rig``."""
    _PMPC_FITS[rig] = fit
