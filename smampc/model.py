"""CARIMA / ARX models in the project's polynomial convention.

Conventions:

* polynomials are numpy arrays in ascending powers of q⁻¹ (scipy.signal style);
* ``A(q⁻¹) = 1 + a1 q⁻¹ + … + a_na q⁻na`` (monic, ``na`` coefficients after the 1);
* ``B(q⁻¹) = b0 + b1 q⁻¹ + … + b_(nb−1) q⁻(nb−1)`` (``nb`` coefficients);
* the model is ``A y(t) = B u(t−1−d) + ξ(t)/Δ`` (paper eqs. 14–15 with C = 1), total input
  delay ``nk = d + 1`` samples;
* ``θ = [a1 … a_na, b0 … b_(nb−1)]``.

:func:`check_structure` is the one test that a model has the sizes a design expects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import InputError, SettingsError

__all__ = ["Carima", "check_structure"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Carima:
    """CARIMA model ``A(q⁻¹) y(t) = B(q⁻¹) u(t−1−d) + ξ(t)/Δ`` (paper eqs. 14–15, C = 1).

    Parameters
    ----------
    a : array_like, shape (na + 1,)
        Full A polynomial, ascending powers of q⁻¹; ``a[0]`` must be exactly 1.
    b : array_like, shape (nb,)
        B coefficients ``b0 … b_(nb−1)``, ascending powers of q⁻¹ (at least one).
    delay : int, optional
        Extra dead time ``d ≥ 0`` in samples; the total input delay is ``d + 1``.
        The paper's N1 = 4 corresponds to ``d = 3``.
    dt : float
        Sample time in seconds, > 0.

    Raises
    ------
    SettingsError
        If ``a[0] != 1``, a coefficient is not finite, ``delay < 0`` or ``dt ≤ 0``.

    Examples
    --------
    >>> m = Carima([1.0, -0.8], [0.4, 0.6], dt=0.1)
    >>> round(m.dc_gain, 6)
    5.0
    """

    a: FloatArray
    b: FloatArray
    delay: int = 0
    dt: float = field(default=1.0, kw_only=True)

    def __init__(self, a: ArrayLike, b: ArrayLike, *, delay: int = 0, dt: float) -> None:
        a_arr = check_array("a", a, min_len=1)
        if a_arr[0] != 1.0:
            raise SettingsError(
                f"a[0]={a_arr[0]!r}: the A polynomial must be monic (a[0] == 1); "
                "divide a and b by a[0]"
            )
        b_arr = check_array("b", b, min_len=1)
        a_arr.setflags(write=False)
        b_arr.setflags(write=False)
        object.__setattr__(self, "a", a_arr)
        object.__setattr__(self, "b", b_arr)
        object.__setattr__(self, "delay", check_int("delay", delay, 0))
        object.__setattr__(self, "dt", check_range("dt", dt, 0.0, lo_open=True))

    # ------------------------------------------------------------------ sizes
    @property
    def na(self) -> int:
        """Number of A coefficients after the leading 1."""
        return int(self.a.shape[0] - 1)

    @property
    def nb(self) -> int:
        """Number of B coefficients."""
        return int(self.b.shape[0])

    @property
    def nk(self) -> int:
        """Total input delay ``d + 1`` in samples."""
        return self.delay + 1

    # ------------------------------------------------------------------ θ
    @property
    def theta(self) -> FloatArray:
        """Parameter vector ``θ = [a1 … a_na, b0 … b_(nb−1)]``, shape (na + nb,)."""
        return np.concatenate([self.a[1:], self.b])

    @classmethod
    def from_theta(
        cls, theta: ArrayLike, na: int, nb: int, *, delay: int = 0, dt: float
    ) -> Carima:
        """Build a model from ``θ = [a1 … a_na, b0 … b_(nb−1)]``.

        Parameters
        ----------
        theta : array_like, shape (na + nb,)
            Parameter vector.
        na : int
            Number of A coefficients after the leading 1 (≥ 0).
        nb : int
            Number of B coefficients (≥ 1).
        delay : int, optional
            Extra dead time d ≥ 0 (samples).
        dt : float
            Sample time (s), > 0.

        Returns
        -------
        Carima

        Raises
        ------
        SettingsError
            If ``len(theta) != na + nb`` or a value is out of range.
        """
        na = check_int("na", na, 0)
        nb = check_int("nb", nb, 1)
        th = check_array("theta", theta)
        if th.shape[0] != na + nb:
            raise SettingsError(
                f"theta has {th.shape[0]} values; na + nb = {na + nb} expected")
        return cls(np.concatenate([[1.0], th[:na]]), th[na:], delay=delay, dt=dt)

    # ------------------------------------------------------------------ responses
    def _num_den(self) -> tuple[FloatArray, FloatArray]:
        """Numerator and denominator in q⁻¹, padded to equal length."""
        num = np.concatenate([np.zeros(self.nk), self.b])
        n = max(num.shape[0], self.a.shape[0])
        return np.pad(num, (0, n - num.shape[0])), np.pad(self.a, (0, n - self.a.shape[0]))

    def simulate(
        self,
        u: ArrayLike,
        *,
        noise: ArrayLike | None = None,
        u0: float = 0.0,
        y0: float | None = None,
    ) -> FloatArray:
        """Simulate ``A y(t) = B u(t−1−d) + ξ(t)/Δ`` from rest.

        Parameters
        ----------
        u : array_like, shape (n,)
            Input sequence u(0) … u(n−1).
        noise : array_like, shape (n,), optional
            White noise ξ(t); it enters integrated, as ``ξ/(AΔ)`` (the CARIMA disturbance).
        u0 : float, optional
            Input before t = 0 (the model is at the steady state of ``u0`` at t < 0).
        y0 : float, optional
            Output offset at that steady state; default ``dc_gain · u0``.

        Returns
        -------
        y : ndarray, shape (n,)
            Output y(0) … y(n−1).
        """
        from scipy import signal  # here: scipy.signal (and scipy.stats) take ≈0.5 s to import

        u_arr = check_array("u", u)
        num, den = self._num_den()
        y = signal.lfilter(num, den, u_arr - u0) + (self.dc_gain * u0 if y0 is None else y0)
        if noise is not None:
            e = check_array("noise", noise)
            if e.shape != u_arr.shape:
                raise InputError(f"noise has shape {e.shape}; u has shape {u_arr.shape}")
            y = y + signal.lfilter([1.0], np.convolve(self.a, [1.0, -1.0]), e)
        return np.asarray(y, dtype=float)

    def step_response(self, n: int) -> FloatArray:
        """Unit-step response samples ``g_0 … g_(n−1)`` (step applied at t = 0).

        ``g_k = 0`` for ``k ≤ d``; for ``d = 0``, ``g_1 = b0``. These are the coefficients of
        the GPC matrix ``G[j − N1, i] = g_(j−i)`` (:mod:`smampc.gpc.prediction`).

        Parameters
        ----------
        n : int
            Number of samples (≥ 0).

        Returns
        -------
        ndarray, shape (n,)
            Output units per input unit.
        """
        n = check_int("n", n, 0)
        return self.simulate(np.ones(n))

    @property
    def dc_gain(self) -> float:
        """Static gain ``B(1)/A(1)`` in output units per input unit (inf if A(1) = 0)."""
        den = float(np.sum(self.a))
        num = float(np.sum(self.b))
        if den == 0.0:
            return float(np.copysign(np.inf, num)) if num != 0.0 else float("nan")
        return num / den

    @property
    def poles(self) -> NDArray[np.complex128]:
        """Roots of ``z^na A(z⁻¹)`` (the model's poles in z)."""
        return np.roots(self.a).astype(complex)

    @property
    def zeros(self) -> NDArray[np.complex128]:
        """Finite roots of ``z^(nb−1) B(z⁻¹)`` (the model's zeros in z)."""
        b = np.trim_zeros(self.b, "f")
        return np.roots(b).astype(complex) if b.size else np.zeros(0, dtype=complex)

    # ------------------------------------------------------------------ python-control
    def to_tf(self) -> Any:
        """The deterministic part ``q⁻⁽¹⁺ᵈ⁾ B / A`` as a discrete ``control.TransferFunction``.

        Returns
        -------
        control.TransferFunction
            In z, with the model's ``dt``.
        """
        import control

        num, den = self._num_den()
        return control.tf(np.trim_zeros(num, "f"), den, self.dt)

    @classmethod
    def from_tf(cls, sys: Any) -> Carima:
        """Build a model from a strictly proper discrete SISO ``control.TransferFunction``.

        The number of leading zeros of the numerator (in q⁻¹) after aligning it with the
        denominator gives the total delay ``d + 1``.

        Parameters
        ----------
        sys : control.TransferFunction or control.StateSpace
            Discrete-time SISO system with a numeric ``dt``.

        Returns
        -------
        Carima

        Raises
        ------
        SettingsError
            If ``sys`` is continuous-time, not SISO, or not strictly proper.
        """
        import control

        if not isinstance(sys, control.TransferFunction):
            sys = control.ss2tf(sys)
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise SettingsError(f"sys must be SISO, got {sys.noutputs}x{sys.ninputs}")
        dt = sys.dt
        if dt is None or dt is True or dt == 0:
            raise SettingsError(
                f"sys.dt={dt!r}: a discrete-time system with a numeric dt is needed")
        num = np.atleast_1d(np.asarray(sys.num[0][0], dtype=float))
        den = np.atleast_1d(np.asarray(sys.den[0][0], dtype=float))
        num = np.trim_zeros(num, "f")
        den = np.trim_zeros(den, "f")
        if num.size == 0:
            raise SettingsError("sys has a zero numerator")
        if num.size >= den.size:
            raise SettingsError("sys must be strictly proper (at least one sample of delay)")
        num = np.pad(num, (den.size - num.size, 0))  # now both in q⁻¹, ascending
        nk = int(np.argmax(num != 0.0))
        a = np.trim_zeros(den / den[0], "b")
        b = np.trim_zeros(num[nk:] / den[0], "b")
        return cls(a, b, delay=nk - 1, dt=float(dt))

    # ------------------------------------------------------------------ misc
    def __repr__(self) -> str:
        return (
            f"Carima(a={np.array2string(self.a, precision=6)}, "
            f"b={np.array2string(self.b, precision=6)}, delay={self.delay}, dt={self.dt:g})"
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Carima):
            return NotImplemented
        return (
            np.array_equal(self.a, other.a)
            and np.array_equal(self.b, other.b)
            and self.delay == other.delay
            and self.dt == other.dt
        )

    __hash__ = None  # type: ignore[assignment]


def check_structure(
    name: str, model: Carima, *, na: int, nb: int, delay: int, wanted: str = "expected"
) -> Carima:
    """Check that ``model`` has the structure ``(na, nb, delay)`` a design asks for.

    Parameters
    ----------
    name : str
        The argument's name (for the message), e.g. ``"initial_model"``.
    model : Carima
        The model to check.
    na, nb, delay : int
        The sizes the design expects (A coefficients after the 1, B coefficients, extra dead
        time in samples).
    wanted : str, optional
        Who expects them, for the message (e.g. ``"the settings ask for"``).

    Returns
    -------
    Carima
        ``model``, unchanged.

    Raises
    ------
    SettingsError
        If ``(model.na, model.nb, model.delay) != (na, nb, delay)``; the message names both.
    """
    got = (model.na, model.nb, model.delay)
    if got != (na, nb, delay):
        raise SettingsError(
            f"{name} has (na, nb, delay)=({got[0]}, {got[1]}, {got[2]}); {wanted} "
            f"({na}, {nb}, {delay})"
        )
    return model
