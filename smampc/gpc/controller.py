"""A fixed-model unconstrained GPC (Clarke, Mohtadi & Tuffs 1987) on the CasADi graph.

:class:`Gpc` evaluates the graph of :func:`smampc.gpc.gpc_graph` for one CARIMA model (paper
eqs. 14–15, with the optional T filter of Clarke & Mohtadi): the Diophantine polynomials
(eqs. 29–31, :mod:`smampc.gpc.diophantine`), G and the free response (eqs. 32–36,
:mod:`smampc.gpc.prediction`), the law (eq. 41, :mod:`smampc.gpc.law`) and the applied command
``u(t) = u(t−1) + Δu(t)`` (:func:`smampc.gpc.law.apply_increment`; the paper's summary has a
minus sign). The history conventions are those of :mod:`smampc.gpc.history`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_range
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.gpc.graph import GpcGraph, build_gpc_graph, gpc_graph
from smampc.gpc.history import SampleHistory, check_history, check_reference, t_filter_history
from smampc.gpc.prediction import check_t_filter
from smampc.gpc.settings import N2_MAX, NU_MAX, GpcSettings, design_keywords
from smampc.model import Carima

# Gpc is defined here; the other names (from smampc.gpc.settings, .graph and .history) stay
# importable from here, as before
__all__ = [
    "N2_MAX",
    "NU_MAX",
    "Gpc",
    "GpcGraph",
    "GpcSettings",
    "gpc_graph",
    "t_filter_history",
]

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------- Gpc
class Gpc:
    """Unconstrained GPC for a fixed CARIMA model (paper eq. 41), evaluated from the CasADi graph.

    Parameters
    ----------
    model : Carima
        The prediction model (sizes na, nb, delay are taken from it).
    n1, n2 : int
        Cost rows ``n1 … n2`` (``1 ≤ n1 ≤ n2 ≤ N2_MAX = 100``; the paper: 4, 20;
        ``n1 = d + 1`` is sensible).
    nu : int
        Control horizon ``1 ≤ nu ≤ min(n2 − n1 + 1, NU_MAX = 15)`` (the paper: 7). The caps
        bound the build time (see :class:`GpcSettings`).
    move_weight : float
        λ ≥ 0 (the paper: 0.25).
    t_filter : array_like, optional
        Monic, stable T polynomial; then ``y_past``/``du_past`` must be the T-filtered
        histories (see :func:`t_filter_history`). Off by default.
    u_min, u_max : float
        Command limits of the sample protocol (:meth:`step`), A, ``u_min < u_max`` (default
        0 … 0.85 A, the rig's drive). The law itself (:meth:`increment`, :meth:`plan`, and
        the linear analysis) is the unconstrained eq. 41.

    Raises
    ------
    SettingsError
        If a setting is out of range (see :class:`GpcSettings`), or the gain is not finite for
        this model (G rank-deficient with ``move_weight = 0``).
    SettingsTypeError
        If ``model`` is not a :class:`~smampc.model.Carima`.

    Attributes
    ----------
    horizon : int
        Reference preview the sample protocol needs beyond t: ``n2`` samples.
    info : dict[str, float]
        Diagnostics of the last :meth:`step` (``du_law``: the law's Δu(t), A;
        ``measurement_ok``: 1, or 0 when a non-finite y was ignored).
    G : ndarray, shape (n2 − n1 + 1, nu)
        Step-response (dynamic) matrix.
    gain : ndarray, shape (n2 − n1 + 1,)
        First row ``K`` of ``(GᵀG + λI)⁻¹Gᵀ``; ``Δu(t) = K (w − f)``.
    E : tuple of ndarray
        ``E_1 … E_n2`` (``E_j`` has j coefficients, ascending powers of q⁻¹).
    F : ndarray, shape (n2, n_f)
        Row ``j − 1`` holds ``F_j``.
    Fy, Fu : ndarray
        Free response as ``f = Fy y_past + Fu du_past``.
    law : casadi.Function
        The symbolic law (see :class:`GpcGraph`); evaluate with ``theta=model.theta``.

    Notes
    -----
    A :class:`Gpc` follows the sample protocol of :func:`smampc.sim.simulate_closed_loop`
    (``reset()``, ``step(y, w_future) -> u``, ``horizon``, ``track(u_applied)``), so a law
    designed for a fixed model can be simulated as it is: :meth:`step` keeps the y and Δu
    histories (T-filtered when ``t_filter`` is set), applies ``u(t) = u(t−1) + Δu(t)`` and
    clips it to ``[u_min, u_max]``; the Δu history records the applied command (anti-windup).

    Examples
    --------
    >>> m = Carima([1.0, -0.8], [0.4, 0.6], dt=1.0)
    >>> c = Gpc(m, n1=1, n2=3, nu=3, move_weight=0.8)
    >>> np.round(c.gain, 4).tolist()
    [0.1334, 0.2859, 0.1471]

    The same law in closed loop on the model itself, following a step to 1 (output units):

    >>> from smampc.sim import LinearPlant, Step, simulate_closed_loop
    >>> c = Gpc(m, n1=1, n2=3, nu=3, move_weight=0.8, u_min=-10.0, u_max=10.0)
    >>> res = simulate_closed_loop(c, LinearPlant(m), Step(1.0, time=1.0), n_steps=30)
    >>> round(float(res.measured[-1]), 6)
    1.0
    """

    def __init__(
        self,
        model: Carima,
        *,
        n1: int,
        n2: int,
        nu: int,
        move_weight: float,
        t_filter: ArrayLike | None = None,
        u_min: float = 0.0,
        u_max: float = 0.85,
    ) -> None:
        if not isinstance(model, Carima):
            raise SettingsTypeError(
                f"model must be a smampc.model.Carima, got {type(model).__name__}")
        u_min = check_range("u_min", u_min)
        u_max = check_range("u_max", u_max, u_min, lo_open=True)
        self.model = model
        self.settings: GpcSettings = GpcSettings(
            model.na, model.nb, model.delay, n1, n2, nu, move_weight, check_t_filter(t_filter))
        self.graph: GpcGraph = build_gpc_graph(self.settings)
        theta = model.theta
        self.G: FloatArray = np.array(self.graph.G(theta), dtype=float)
        Fy, Fu = self.graph.free_matrices(theta)
        self.Fy: FloatArray = np.array(Fy, dtype=float).reshape(self.settings.rows, -1)
        self.Fu: FloatArray = np.array(Fu, dtype=float).reshape(self.settings.rows, -1)
        zero_y = np.zeros(self.settings.n_y_past)
        zero_u = np.zeros(self.settings.n_du_past)
        out = self.graph.law(theta, zero_y, zero_u, np.zeros(self.settings.rows))
        self.gain: FloatArray = np.array(out[3], dtype=float).ravel()
        # plan = P (w − f): the full plan map, from the Jacobian of the same graph
        self._plan_map: FloatArray = np.array(
            self.graph.plan_matrix(theta), dtype=float
        ).reshape(self.settings.nu, self.settings.rows)
        E, F = self.graph.diophantine(theta)
        e = np.array(E, dtype=float).ravel()
        self.E: tuple[FloatArray, ...] = tuple(e[: j + 1].copy() for j in range(self.settings.n2))
        self.F: FloatArray = np.array(F, dtype=float).reshape(self.settings.n2, -1)
        if not (np.all(np.isfinite(self.G)) and np.all(np.isfinite(self.gain))):
            raise SettingsError(
                "the GPC gain is not finite for this model (G rank-deficient with "
                f"move_weight={self.settings.move_weight:g}); use move_weight > 0"
            )
        self._sample = SampleHistory(self.settings, u_min, u_max)
        self.info: dict[str, float] = {}

    @classmethod
    def from_settings(
        cls, model: Carima, settings: GpcSettings, *, u_min: float = 0.0, u_max: float = 0.85
    ) -> Gpc:
        """The GPC of a design given as one :class:`GpcSettings`.

        Parameters
        ----------
        model : Carima
            The prediction model; its ``(na, nb, delay)`` must be the design's.
        settings : GpcSettings
            Horizons, move weight and T filter (its sizes are checked against the model).
        u_min, u_max : float
            Command limits of the sample protocol (A), as for the constructor.

        Returns
        -------
        Gpc

        Raises
        ------
        SettingsError
            If the model's structure differs from the design's.
        """
        return cls(model, **design_keywords(model, settings), u_min=u_min, u_max=u_max)

    @property
    def law(self) -> Any:
        """The symbolic law ``law(theta, y_past, du_past, w) -> (du, plan, f, gain)``."""
        return self.graph.law

    @property
    def theta(self) -> FloatArray:
        """The model's parameter vector (the ``theta`` input of :attr:`law`)."""
        return self.model.theta

    def _histories(self, y_past: ArrayLike, du_past: ArrayLike) -> tuple[FloatArray, FloatArray]:
        s = self.settings
        filt = " filtered by T" if s.nt else ""
        y = check_history("y_past", y_past, s.n_y_past, f"y(t), y(t−1), …{filt}")
        du = check_history("du_past", du_past, s.n_du_past, f"Δu(t−1), Δu(t−2), …{filt}")
        return y, du

    def free_response(self, y_past: ArrayLike, du_past: ArrayLike) -> FloatArray:
        """Free response f (prediction with future Δu = 0) over rows n1 … n2 (eqs. 32–36).

        Parameters
        ----------
        y_past : array_like
            ``y(t), y(t−1), …`` newest first, at least ``na + 1`` values (output units).
        du_past : array_like
            ``Δu(t−1), …`` newest first, at least ``nb + d − 1`` values (input units).

        Returns
        -------
        f : ndarray, shape (n2 − n1 + 1,)
        """
        y, du = self._histories(y_past, du_past)
        return np.asarray(self.Fy @ y + self.Fu @ du, dtype=float)

    def plan(self, y_past: ArrayLike, du_past: ArrayLike, w: ArrayLike) -> FloatArray:
        """The whole unconstrained plan ``Δũ = (GᵀG + λI)⁻¹Gᵀ(w − f)`` (eq. 41).

        Parameters
        ----------
        y_past, du_past : array_like
            Histories, see :meth:`free_response`.
        w : float or array_like, shape (n2 − n1 + 1,)
            Reference over rows ``t+n1 … t+n2`` (a scalar means a constant reference).

        Returns
        -------
        ndarray, shape (nu,)
            ``Δu(t) … Δu(t+nu−1)`` in input units (A).
        """
        f = self.free_response(y_past, du_past)
        rhs = check_reference(w, self.settings.rows) - f
        return np.asarray(self._plan_map @ rhs, dtype=float)

    def increment(self, y_past: ArrayLike, du_past: ArrayLike, w: ArrayLike) -> float:
        """The increment Δu(t) to apply as ``u(t) = u(t−1) + Δu(t)`` (eq. 41, first element).

        Parameters
        ----------
        y_past, du_past : array_like
            Histories, see :meth:`free_response`.
        w : float or array_like, shape (n2 − n1 + 1,)
            Reference over rows ``t+n1 … t+n2`` (a scalar means a constant reference).

        Returns
        -------
        float
            Δu(t) in input units (A).
        """
        f = self.free_response(y_past, du_past)
        return float(self.gain @ (check_reference(w, self.settings.rows) - f))

    # ------------------------------------------------------------------ sample protocol
    @property
    def horizon(self) -> int:
        """Reference preview needed beyond t by :meth:`step`: ``n2`` samples."""
        return self.settings.n2

    @property
    def u_min(self) -> float:
        """Lower command limit of :meth:`step`, A."""
        return self._sample.u_min

    @property
    def u_max(self) -> float:
        """Upper command limit of :meth:`step`, A."""
        return self._sample.u_max

    @property
    def u_prev(self) -> float:
        """The last applied command, A."""
        return self._sample.u_prev

    def reset(self, u0: float | None = None) -> None:
        """Empty histories; the last command is ``u0`` (A, default ``u_min``).

        The first measurement after a reset is taken as the steady state before it (the
        y history is filled with it) and the Δu history is at rest, so a plant settled at
        ``u0`` starts bumplessly.

        Parameters
        ----------
        u0 : float, optional
            Command (A) taken as applied before the first sample, in ``[u_min, u_max]``.
        """
        self._sample.reset(self.u_min if u0 is None else u0)
        self.info = {}

    def step(self, y: float, w_future: ArrayLike) -> float:
        """One sample: measurement ``y`` and preview ``w_future[k] = r(t+k)`` → u(t) (A).

        ``u(t) = clip(u(t−1) + Δu(t), u_min, u_max)`` with Δu(t) from :meth:`increment` on
        the kept histories and ``w_future[n1 : n2 + 1]``. ``w_future`` needs at least
        ``n2 + 1`` values (values beyond are ignored). A non-finite ``y`` changes no state and
        the last command is held.

        Parameters
        ----------
        y : float
            Measurement y(t) (output units, mm).
        w_future : array_like, shape (≥ n2 + 1,)
            ``w_future[k] = r(t+k)`` (output units).

        Returns
        -------
        float
            u(t) (A), within ``[u_min, u_max]``.

        Raises
        ------
        InputError
            If ``w_future`` has fewer than ``n2 + 1`` values.
        """
        w = self._sample.preview(w_future)
        try:
            y_in = float(y)
        except (TypeError, ValueError):
            y_in = math.nan
        if not math.isfinite(y_in):
            self.info = {"du_law": 0.0, "measurement_ok": 0.0}
            return self._sample.u_prev
        y_past = self._sample.candidate(y_in)
        du = self.increment(y_past, self._sample.du_past, w)
        # u(t) = u(t−1) + Δu(t), clipped; a non-finite increment holds the last command
        u = self._sample.command(du) if math.isfinite(du) else self._sample.clip(self.u_prev)
        self._sample.commit(y_past, u)
        self.info = {"du_law": du, "measurement_ok": 1.0}
        return u

    def track(self, u_applied: float) -> None:
        """The plant applied ``u_applied`` instead of the last command: record that.

        Parameters
        ----------
        u_applied : float
            The command actually applied (A), finite.
        """
        self._sample.track(u_applied)

    def __repr__(self) -> str:
        s = self.settings
        return (
            f"Gpc({self.model!r}, n1={s.n1}, n2={s.n2}, nu={s.nu}, "
            f"move_weight={s.move_weight:g}, t_filter={list(s.t_filter)})"
        )
