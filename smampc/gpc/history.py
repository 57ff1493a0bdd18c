"""The GPC's inputs besides θ: the newest-first histories and the reference over the cost rows.

History conventions (all newest first): ``y_past = [y(t), y(t−1), …]`` with at least
``na + 1`` values and ``du_past = [Δu(t−1), Δu(t−2), …]`` with at least ``nb + d − 1``
values (none when ``nb + d = 1``); extra values are ignored. With a T filter of degree nt the
histories are of the *filtered* signals ``y_f = y/T`` and ``Δu_f = Δu/T`` and need
``max(na + 1, nt)`` and ``max(nb + d − 1, nt)`` values.

* :func:`check_history`, :func:`check_reference` — validate what a caller passes to a law;
* :func:`t_filter_history` — the filtered histories from raw records, in one go;
* :class:`SampleHistory` — the same histories kept sample by sample, for the ``reset()`` /
  ``step()`` protocol of :class:`smampc.gpc.Gpc` and :class:`smampc.gpc.ConstrainedGpc`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import InputError, SettingsTypeError
from smampc.gpc.law import apply_increment
from smampc.gpc.prediction import check_t_filter
from smampc.gpc.settings import GpcSettings

__all__ = ["SampleHistory", "check_history", "check_reference", "t_filter_history"]

FloatArray = NDArray[np.float64]


def check_history(
    name: str, value: ArrayLike, need: int, what: str, *, finite: bool = True
) -> FloatArray:
    """Validate a newest-first history and keep its first ``need`` values.

    Parameters
    ----------
    name : str
        The argument's name (for the message).
    value : array_like, shape (n,)
        The history, newest first.
    need : int
        Values needed (``GpcSettings.n_y_past`` or ``n_du_past``).
    what : str
        What the values are (for the message), e.g. ``"y(t), y(t−1), …"``.
    finite : bool, optional
        Refuse non-finite values (default True).

    Returns
    -------
    ndarray, shape (need,)

    Raises
    ------
    InputError
        If fewer than ``need`` values are given (or a value is not finite, with ``finite``).
    """
    arr = check_array(name, value, finite=finite)
    if arr.shape[0] < need:
        raise InputError(
            f"{name} has {arr.shape[0]} values; at least {need} are needed ({what}, newest first)"
        )
    return arr[:need]


def check_reference(w: ArrayLike, rows: int, *, finite: bool = True) -> FloatArray:
    """The reference over the cost rows ``t+n1 … t+n2``: a scalar (constant) or ``rows`` values.

    Parameters
    ----------
    w : float or array_like, shape (rows,)
        Reference (output units); a scalar means a constant reference.
    rows : int
        Number of cost rows ``n2 − n1 + 1``.
    finite : bool, optional
        Refuse non-finite values (default True).

    Returns
    -------
    ndarray, shape (rows,)

    Raises
    ------
    SettingsTypeError
        If ``w`` is not numeric.
    InputError
        If ``w`` has the wrong length (or a non-finite value, with ``finite``).
    """
    try:
        arr = np.asarray(w, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SettingsTypeError(
            f"w must be a real number or array-like of them, got {w!r}") from exc
    if arr.ndim == 0:
        arr = np.full(rows, float(arr))
    arr = check_array("w", arr, finite=finite)
    if arr.shape[0] != rows:
        raise InputError(
            f"w has {arr.shape[0]} values; a scalar or exactly n2 - n1 + 1 = {rows} values "
            "(the reference at t+n1 … t+n2) are expected"
        )
    return arr


def t_filter_history(
    t_filter: ArrayLike, y: ArrayLike, du: ArrayLike, *, n_y: int, n_du: int
) -> tuple[FloatArray, FloatArray]:
    """T-filtered histories for a :class:`~smampc.gpc.Gpc` with ``t_filter`` set, from raw records.

    Filters ``y_f = y/T`` and ``Δu_f = Δu/T`` (the inputs of the T-filtered predictor,
    :func:`smampc.gpc.prediction.free_response_expr`). The filter on y starts at the steady
    state of the first sample (``y_f = y(0)/T(1)`` before the record); the filter on Δu starts
    from rest (``Δu = 0`` before the record).

    Parameters
    ----------
    t_filter : array_like
        Monic, stable T polynomial.
    y : array_like, shape (t + 1,)
        ``y(0) … y(t)``, oldest first (output units, e.g. mm).
    du : array_like, shape (t,)
        ``Δu(0) … Δu(t−1)``, oldest first (input units, e.g. A).
    n_y, n_du : int
        Number of values to return (``GpcSettings.n_y_past``, ``n_du_past``); missing
        history before the record is filled with the initial state.

    Returns
    -------
    y_past, du_past : ndarray
        Newest first: ``y_f(t), y_f(t−1), …`` and ``Δu_f(t−1), Δu_f(t−2), …``.
    """
    from scipy import signal

    t = np.asarray(check_t_filter(t_filter))
    y_arr = check_array("y", y, min_len=1)
    du_arr = check_array("du", du)
    n_y = check_int("n_y", n_y, 0)
    n_du = check_int("n_du", n_du, 0)
    y0 = float(y_arr[0]) / float(np.sum(t))
    # the filter's state at rest with the input held at y(0): its output is then y0
    zi = signal.lfilter_zi([1.0], t) * float(y_arr[0]) if t.size > 1 else np.zeros(0)
    yf = signal.lfilter([1.0], t, y_arr, zi=zi)[0] if t.size > 1 else y_arr.copy()
    duf = signal.lfilter([1.0], t, du_arr) if du_arr.size else du_arr
    y_hist = np.concatenate([yf[::-1], np.full(max(0, n_y - yf.size), y0)])[:n_y]
    du_hist = np.concatenate([np.asarray(duf)[::-1], np.zeros(max(0, n_du - duf.size))])[:n_du]
    return np.asarray(y_hist, dtype=float), np.asarray(du_hist, dtype=float)


class SampleHistory:
    """The state of the sample protocol (``reset``/``step``) of a fixed-model GPC.

    Keeps ``y_past`` and ``du_past`` (T-filtered when a T filter is set: ``y_f(t) = y(t) −
    Σ t_i y_f(t−i)``, the same recursion :func:`t_filter_history` computes in one go) and the
    last applied command ``u_prev``. Before the first sample the y history is the steady state
    of the first measurement (``y_f = y(0)/T(1)``) and the Δu history is at rest.

    Parameters
    ----------
    settings : GpcSettings
        The design (history lengths, cost rows, T filter).
    u_min, u_max : float
        Command limits (A) of :meth:`clip`.

    Attributes
    ----------
    y_past : ndarray or None
        ``y(t−1), …`` newest first (None before the first sample).
    du_past : ndarray
        ``Δu(t−1), …`` newest first (A).
    u_prev : float
        The last applied command (A).
    """

    def __init__(self, settings: GpcSettings, u_min: float, u_max: float) -> None:
        self.settings = settings
        self.u_min = u_min
        self.u_max = u_max
        self._t = np.asarray(settings.t_filter[1:], dtype=float)
        self.reset(u_min)

    def reset(self, u0: float) -> None:
        """Empty histories; the last command is ``u0``.

        Parameters
        ----------
        u0 : float
            Command (A) taken as applied before the first sample, in ``[u_min, u_max]``.
        """
        self.u_prev = check_range("u0", u0, self.u_min, self.u_max)
        self.y_past: FloatArray | None = None
        self.du_past: FloatArray = np.zeros(self.settings.n_du_past)

    def preview(self, w_future: ArrayLike) -> FloatArray:
        """The reference over the cost rows ``t+n1 … t+n2`` from a preview.

        Parameters
        ----------
        w_future : array_like, shape (≥ n2 + 1,)
            ``w_future[k] = r(t+k)`` (output units).

        Returns
        -------
        ndarray, shape (n2 − n1 + 1,)

        Raises
        ------
        InputError
            If fewer than ``n2 + 1`` values are given.
        """
        s = self.settings
        w = np.asarray(w_future, dtype=float).ravel()
        if w.shape[0] < s.n2 + 1:
            raise InputError(
                f"w_future has {w.shape[0]} values; {s.n2 + 1} are needed (r(t) … r(t+{s.n2}))"
            )
        return w[s.n1 : s.n2 + 1]

    def candidate(self, y: float) -> FloatArray:
        """``y_past`` with the new measurement (not yet committed).

        Parameters
        ----------
        y : float
            The measurement y(t) (output units), finite.

        Returns
        -------
        ndarray, shape (n_y_past,)
            ``y(t), y(t−1), …`` (filtered by T if set).
        """
        nt = self._t.size
        if self.y_past is None:
            y0 = y / (1.0 + float(np.sum(self._t)))
            hist = np.full(self.settings.n_y_past, y0)
        else:
            hist = self.y_past
        y_new = y - float(self._t @ hist[:nt]) if nt else y
        return np.concatenate([[y_new], hist[:-1]])

    def command(self, du: float) -> float:
        """The command for the law's increment: ``clip(u(t−1) + Δu(t), u_min, u_max)``.

        Parameters
        ----------
        du : float
            The law's ``Δu(t)`` (A), finite.

        Returns
        -------
        float
            ``u(t)`` (A).
        """
        return self.clip(apply_increment(self.u_prev, du))

    def clip(self, u: float) -> float:
        """``u`` clipped to ``[u_min, u_max]``.

        Parameters
        ----------
        u : float
            Command (A).

        Returns
        -------
        float
        """
        return min(max(u, self.u_min), self.u_max)

    def commit(self, y_past: FloatArray, u: float) -> None:
        """Accept the sample: the new ``y_past`` and the applied command.

        Parameters
        ----------
        y_past : ndarray
            From :meth:`candidate`.
        u : float
            The command applied at t (A); ``Δu(t) = u − u_prev`` enters the Δu history.
        """
        du = u - self.u_prev
        nt = self._t.size
        if self.du_past.size:
            du_new = du - float(self._t @ self.du_past[:nt]) if nt else du
            self.du_past = np.concatenate([[du_new], self.du_past[:-1]])
        self.y_past = y_past
        self.u_prev = u

    def track(self, u_applied: float) -> None:
        """The plant applied ``u_applied`` instead of the last command: correct Δu(t−1).

        Parameters
        ----------
        u_applied : float
            The command actually applied (A), finite.
        """
        u = check_range("u_applied", u_applied)
        delta = u - self.u_prev
        if self.du_past.size:  # the filter is linear with a leading 1: Δu_f(t−1) moves by δ
            self.du_past = self.du_past.copy()
            self.du_past[0] += delta
        self.u_prev = u
