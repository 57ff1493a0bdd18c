"""Fixed-model GPC adapters with a minimal sample protocol, for studies that wrap them.

:class:`GpcController` (the unconstrained law, eq. 41, then a clamp) and
:class:`ConstrainedGpcController` (the current-limited QP of :mod:`smampc.gpc.constrained`) keep
the histories ``y(t), y(t−1), …`` and ``Δu(t−1), …`` themselves, start from zero current, and
apply ``u(t) = u(t−1) + Δu(t)`` (:func:`smampc.gpc.law.apply_increment`). Unlike the sample
protocol of :class:`smampc.gpc.Gpc` they pass the measurement on *unvalidated* and report an
``info["healthy"]`` flag, so that a supervisor wrapped around them
(:func:`smampc.safety.wrap`) decides what to do with a failure — the robustness study
(:mod:`smampc.experiments.robustness`) runs them that way.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from smampc.gpc.constrained import ConstrainedGpc, OsqpSettings
from smampc.gpc.controller import Gpc
from smampc.gpc.law import apply_increment
from smampc.model import Carima

__all__ = ["ConstrainedGpcController", "GpcController"]


class _HistoryLaw:
    """Shared part of the fixed-model GPC adapters: histories and ``u = u(t−1) + Δu``."""

    def __init__(
        self, n_y: int, n_du: int, n1: int, n2: int, u_min: float, u_max: float
    ) -> None:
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
        u = apply_increment(self.u, du)
        if self._n_du:
            self.du_past = np.concatenate([[u - self.u], self.du_past[:-1]])
        self.u = u
        return u

    def track(self, u_applied: float) -> None:
        """Record the command actually applied (bumpless transfer, anti-windup of Δ).

        Parameters
        ----------
        u_applied : float
            The command the plant received (A); a non-finite value is ignored.
        """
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
        ``qp_status`` (OSQP status value), ``qp_fallback`` (:class:`~smampc.gpc.constrained.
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
        """One sample: the QP's increment (or its fallback chain) applied to ``u(t−1)``.

        Parameters
        ----------
        y : float
            Measurement y(t) (mm), passed on unvalidated.
        w_future : array_like, shape (≥ n2 + 1,)
            ``w_future[k] = r(t+k)`` (mm).

        Returns
        -------
        float
            u(t) (A).
        """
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

    Parameters
    ----------
    model : Carima
        Fixed prediction model.
    n1, n2, nu, move_weight : int, int, int, float
        GPC tuning (paper: 4, 20, 7, 0.25).
    u_min, u_max : float, A
        Current limits of the clamp.

    Attributes
    ----------
    info : dict of float
        ``healthy``: 1 when the law's increment was applied, 0 when the command was held.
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
        self.gpc = Gpc(model, n1=n1, n2=n2, nu=nu, move_weight=move_weight)
        s = self.gpc.settings
        super().__init__(s.n_y_past, s.n_du_past, s.n1, s.n2, u_min, u_max)

    def step(self, y: float, w_future: ArrayLike) -> float:
        """One sample: the law's increment applied to ``u(t−1)``, then clamped.

        Parameters
        ----------
        y : float
            Measurement y(t) (mm).
        w_future : array_like, shape (≥ n2 + 1,)
            ``w_future[k] = r(t+k)`` (mm).

        Returns
        -------
        float
            u(t) (A), finite and within ``[u_min, u_max]``.
        """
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
        u = min(max(apply_increment(self.u, du), self.u_min), self.u_max)
        return self._apply(u - self.u)
