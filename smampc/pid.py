"""Discrete PID baseline and its model-based tuning.

The controller is the textbook parallel PID of Åström & Hägglund (*Advanced PID Control*,
2006, ch. 3) in discrete time, with the pieces a real drive needs:

* set-point weighting ``b`` (proportional) and ``c`` (derivative);
* a first-order filtered derivative ``Kd s / (1 + Tf s)``;
* output limits ``[u_min, u_max]`` (the SMA drive can only heat: 0 … 0.85 A);
* back-calculation anti-windup with tracking gain ``Kt``;
* bumpless gain changes (:meth:`Pid.set_gains`) and bumpless transfer (:meth:`Pid.track`);
* guards: ``dt ≤ 0`` or a non-finite setting raises at construction; at run time a non-finite
  measurement or reference holds the last command (never NaN); ``Ki = 0`` is a plain PD with a
  constant bias and nothing is divided by ``Ki``;
* optional **protection** (:class:`smampc.safety.protection.Protection`, the rules every controller
  and the Supervisor share): validation with a latched fault after ``latch_after`` invalid
  samples, the plausibility rules, a thermal estimate advanced by the measured elapsed time,
  the thermal cap and trip, an overrun fault. :meth:`PidDesign.pid` (the rig's baseline)
  enables it by default for a heating-only drive; the bare law (``Pid(...)``) has none unless
  given, so its linear tests stay linear.

Discretisation (sample time ``dt``, ``e = r − y``)::

    P(k)    = Kp (b r(k) − y(k))
    D(k)    = Tf/(Tf + dt) D(k−1) + Kd/(Tf + dt) (e_d(k) − e_d(k−1)),  e_d = c r − y
    v(k)    = P(k) + I(k) + D(k)
    u(k)    = clip(v(k), u_min, u_max)
    I(k+1)  = I(k) + Ki dt e(k) + Kt dt (u(k) − v(k))

i.e. forward Euler for the integral (the integral state used at ``k`` only contains errors up
to ``k − 1``) and backward Euler for the filtered derivative, which is stable for every
``Tf ≥ 0`` (``Tf = 0`` gives the plain backward difference). With ``b = c = 1`` and no
saturation the controller is the linear transfer function (see :func:`pid_transfer_function`)::

    C(z) = Kp + Ki dt z⁻¹ / (1 − z⁻¹) + Kd (1 − z⁻¹) / ((Tf + dt) − Tf z⁻¹)

:func:`design_pid` tunes it from an identified :class:`~smampc.model.Carima` — the same model
the adaptive GPC starts from — so that the baseline is a fair one.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from smampc._lib.validation import check_finite, check_range
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.model import Carima
from smampc.safety.cooling import CoolingEstimator
from smampc.safety.protection import Protection
from smampc.safety.thermal import ThermalModel

__all__ = [
    "Pid",
    "PidDesign",
    "PidSettings",
    "design_pid",
    "pid_transfer_function",
]

FloatArray = NDArray[np.float64]


# ============================================================================ settings
@dataclass(frozen=True)
class PidSettings:
    """Validated settings of a discrete parallel PID (see the module docstring for the law).

    Parameters
    ----------
    kp : float
        Proportional gain ``Kp ≥ 0`` (A/mm for the SMA loop).
    ki : float
        Integral gain ``Ki ≥ 0`` (A/(mm s)). ``Ki = 0`` gives a PD with a constant bias.
    kd : float
        Derivative gain ``Kd ≥ 0`` (A s/mm).
    dt : float
        Sample time in seconds, > 0.
    derivative_filter : float
        Derivative filter time constant ``Tf ≥ 0`` in seconds.
    b, c : float
        Set-point weights of the proportional and derivative parts, in [0, 1].
    u_min, u_max : float
        Output limits (A), ``u_min < u_max``.
    tracking_gain : float
        Back-calculation gain ``Kt`` in 1/s, ``0 ≤ Kt ≤ 1/dt`` (0 disables anti-windup;
        ``Kt dt = 1`` removes the whole excess in one sample).
    """

    kp: float
    ki: float
    kd: float
    dt: float
    derivative_filter: float = 0.0
    b: float = 1.0
    c: float = 1.0
    u_min: float = 0.0
    u_max: float = 0.85
    tracking_gain: float = 0.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "dt", check_range("dt", self.dt, 0.0, lo_open=True))
        s(self, "kp", check_range("kp", self.kp, 0.0))
        s(self, "ki", check_range("ki", self.ki, 0.0))
        s(self, "kd", check_range("kd", self.kd, 0.0))
        s(self, "derivative_filter", check_range("derivative_filter", self.derivative_filter, 0.0))
        s(self, "b", check_range("b", self.b, 0.0, 1.0))
        s(self, "c", check_range("c", self.c, 0.0, 1.0))
        s(self, "u_min", check_finite("u_min", self.u_min))
        s(self, "u_max", check_range("u_max", self.u_max, self.u_min, lo_open=True))
        kt = check_range("tracking_gain", self.tracking_gain, 0.0, 1.0 / self.dt)
        s(self, "tracking_gain", kt)


def default_tracking_gain(kp: float, ki: float, kd: float, dt: float) -> float:
    """Åström–Hägglund's rule for the back-calculation gain ``Kt = 1/Tt``.

    ``Tt = √(Ti Td)`` for a PID and ``Tt = Ti`` for a PI, with ``Ti = Kp/Ki``, ``Td = Kd/Kp``
    (so ``Tt = √(Kd/Ki)`` and ``Kp/Ki`` respectively); the result is capped at ``1/dt``.
    Returns 0 for ``Ki = 0`` (no integrator to wind up) and ``1/dt`` for a pure I controller.
    Nothing is divided by ``Ki`` when it is zero.

    Parameters
    ----------
    kp : float, A/mm
        Proportional gain, ≥ 0.
    ki : float, A/(mm s)
        Integral gain, ≥ 0.
    kd : float, A s/mm
        Derivative gain, ≥ 0.
    dt : float, s
        Sample time, > 0.

    Returns
    -------
    float, 1/s
        ``Kt`` in ``[0, 1/dt]``.
    """
    if ki <= 0.0:
        return 0.0
    if kd > 0.0:
        tt = math.sqrt(kd / ki)
    elif kp > 0.0:
        tt = kp / ki
    else:
        tt = dt
    return min(1.0 / max(tt, dt), 1.0 / dt)


# ============================================================================ controller
class Pid:
    """Discrete parallel PID with filtered derivative, anti-windup and bumpless changes.

    Implements the :class:`smampc.sim.Controller` protocol (``horizon = 0``).

    Parameters
    ----------
    kp, ki, kd : float
        Parallel gains (≥ 0): A/mm, A/(mm s), A s/mm.
    dt : float
        Sample time in seconds, > 0.
    derivative_filter : float, optional
        Derivative filter time constant ``Tf`` in seconds (default 0: plain backward difference).
    derivative_filter_n : float, optional
        Alternative to ``derivative_filter``: ``Tf = Kd / (N Kp)`` (``Td/N``), N > 0; needs
        ``Kp > 0``. Giving both is an error.
    b, c : float, optional
        Set-point weights (proportional, derivative) in [0, 1]; defaults 1 and 1.
    u_min, u_max : float, optional
        Output limits in A (defaults 0 and 0.85, the paper's drive).
    tracking_gain : float, optional
        Back-calculation gain ``Kt`` (1/s); default :func:`default_tracking_gain`.
    protection : Protection, optional
        The shared protection (latch, plausibility, thermal estimate and cap, clamp); its
        ``dt`` must equal ``dt``. ``None`` (default): the bare law.

    Attributes
    ----------
    settings : PidSettings
        The validated settings in force.
    integral : float
        Integral state ``I`` (A), the value that will be used at the next step.
    derivative : float
        Filtered derivative state ``D`` (A).
    u : float
        Last command returned (A).
    info : dict[str, float]
        Diagnostics of the last step: ``p``, ``i``, ``d``, ``v`` (unsaturated output),
        ``saturated`` (1/0) and ``held`` (1 when the input was non-finite and the last command
        was held).

    Examples
    --------
    >>> pid = Pid(0.5, 0.2, 0.0, dt=0.1)
    >>> u = pid.step(0.0, np.array([1.0]))
    >>> round(u, 6)
    0.5
    """

    horizon: int = 0

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float = 0.0,
        *,
        dt: float,
        derivative_filter: float | None = None,
        derivative_filter_n: float | None = None,
        b: float = 1.0,
        c: float = 1.0,
        u_min: float = 0.0,
        u_max: float = 0.85,
        tracking_gain: float | None = None,
        protection: Protection | None = None,
    ) -> None:
        dt_v = check_range("dt", dt, 0.0, lo_open=True)
        if protection is not None and not isinstance(protection, Protection):
            raise SettingsTypeError(f"protection={protection!r} must be a Protection or None")
        if protection is not None and protection.dt != dt_v:
            raise SettingsError(f"protection.dt={protection.dt!r} must equal dt={dt_v!r}")
        self.protection = protection
        tf = _resolve_filter(kp, kd, derivative_filter, derivative_filter_n)
        if tracking_gain is None:
            kp_v = check_range("kp", kp, 0.0)
            ki_v = check_range("ki", ki, 0.0)
            kd_v = check_range("kd", kd, 0.0)
            tracking_gain = default_tracking_gain(kp_v, ki_v, kd_v, dt_v)
        self.settings = PidSettings(
            kp=kp,
            ki=ki,
            kd=kd,
            dt=dt_v,
            derivative_filter=tf,
            b=b,
            c=c,
            u_min=u_min,
            u_max=u_max,
            tracking_gain=tracking_gain,
        )
        self.info: dict[str, float] = {}
        self.reset()

    @classmethod
    def from_settings(cls, settings: PidSettings) -> Pid:
        """Build a controller from a :class:`PidSettings`.

        Parameters
        ----------
        settings : PidSettings

        Returns
        -------
        Pid
            Without protection.
        """
        s = settings
        return cls(
            s.kp,
            s.ki,
            s.kd,
            dt=s.dt,
            derivative_filter=s.derivative_filter,
            b=s.b,
            c=s.c,
            u_min=s.u_min,
            u_max=s.u_max,
            tracking_gain=s.tracking_gain,
        )

    # ------------------------------------------------------------------ state
    def reset(self, u0: float | None = None, *, temperature: float | None = None,
              age: float = 0.0) -> None:
        """Return to rest: integral state ``u0`` (default ``u_min`` clipped at 0), D = 0.

        With protection, ``u0`` is also the command history (the drive has held ``u0``: the
        thermal estimate starts at the model's steady state for it); without ``u0`` the
        estimate starts at the worst case (the trip temperature: current waits for the
        cool-down), unless a measured ``temperature`` (°C, ``age`` s old) is given.

        Parameters
        ----------
        u0 : float, A, optional
            Integral state and last command, in ``[u_min, u_max]``.
        temperature : float, °C, optional
            A measured wire temperature for the protection's estimate.
        age : float, s
            Age of ``temperature``.

        Raises
        ------
        SettingsError
            ``u0`` outside ``[u_min, u_max]``.
        """
        s = self.settings
        if self.protection is not None:
            history = None if (u0 is None or temperature is not None) else (u0, math.inf)
            self.protection.reset(temperature=temperature, age=age, history=history)
        if u0 is None:
            u0 = min(max(0.0, s.u_min), s.u_max)
        u0 = check_range("u0", u0, s.u_min, s.u_max)
        self.integral = u0
        self.derivative = 0.0
        self.u = u0
        self._ed_prev: float | None = None
        self._r_last: float | None = None
        self._y_last: float | None = None
        self._p_last = 0.0
        self._i_used = u0
        self._e_last = 0.0
        self._v_last = u0
        self.info = {"p": 0.0, "i": u0, "d": 0.0, "v": u0, "saturated": 0.0, "held": 0.0}

    # ------------------------------------------------------------------ one sample
    def step(self, y: float, w_future: ArrayLike, dt: float | None = None) -> float:
        """One sample of the law in the module docstring.

        Parameters
        ----------
        y : float
            Measurement y(t) in mm.
        w_future : array_like, shape (≥ 1,)
            Reference; only ``w_future[0] = r(t)`` (mm) is used.
        dt : float, s, optional
            Measured time since the previous sample (protection only: the thermal estimate
            advances by it; beyond the overrun bound it latches a fault). The law itself
            keeps the nominal ``dt``.

        Returns
        -------
        u : float
            Command in A, always finite and within ``[u_min, u_max]``. A non-finite ``y`` or
            ``r`` changes no state and returns the previous command. With protection: a
            rejected sample holds the law's state, a latched fault gives 0 A until
            ``protection.rearm()``, and the command is capped by the thermal rules (the law's
            integrator then tracks the applied command).
        """
        prot = self.protection
        if prot is None:
            return self._law(y, w_future)
        if not prot.check(y, dt):
            self.u = prot.condition(self.u if not prot.fault else 0.0)
            self.info = {**self.info, "held": 1.0, "fault": float(prot.fault),
                         "temperature_estimate": prot.temperature}
            return self.u
        u_law = self._law(y, w_future)
        u = prot.condition(u_law)
        if u != u_law:
            self.track(u)
        self.u = u
        self.info = {**self.info, "fault": float(prot.fault),
                     "temperature_estimate": prot.temperature}
        return u

    def _law(self, y: float, w_future: ArrayLike) -> float:
        s = self.settings
        w = np.asarray(w_future, dtype=float).reshape(-1)
        r = float(w[0]) if w.size else math.nan
        y = float(y)
        if not (math.isfinite(y) and math.isfinite(r)):
            self.info = {**self.info, "held": 1.0}
            return self.u
        # P(k) = Kp (b r − y)
        p = s.kp * (s.b * r - y)
        # D(k) = Tf/(Tf+dt) D(k−1) + Kd/(Tf+dt) (e_d(k) − e_d(k−1)), e_d = c r − y
        ed = s.c * r - y
        if self._ed_prev is None:
            self._ed_prev = ed  # no derivative kick on the first sample
        denom = s.derivative_filter + s.dt
        d = (s.derivative_filter / denom) * self.derivative + (s.kd / denom) * (ed - self._ed_prev)
        v = p + self.integral + d
        if not math.isfinite(v):  # overflow of a state: hold, keep state unchanged
            self.info = {**self.info, "held": 1.0}
            return self.u
        u = min(max(v, s.u_min), s.u_max)
        i_used = self.integral
        # I(k+1) = I(k) + Ki dt e(k) + Kt dt (u(k) − v(k))   (back-calculation)
        integral = self.integral + s.ki * s.dt * (r - y) + s.tracking_gain * s.dt * (u - v)
        if math.isfinite(integral):
            self.integral = integral
        self.derivative = d
        self._ed_prev = ed
        self._r_last, self._y_last, self._p_last = r, y, p
        self._i_used, self._e_last, self._v_last = i_used, r - y, v
        self.u = u
        self.info = {
            "p": p,
            "i": i_used,
            "d": d,
            "v": v,
            "saturated": float(u != v),
            "held": 0.0,
        }
        return u

    # ------------------------------------------------------------------ bumpless
    def set_gains(
        self,
        kp: float | None = None,
        ki: float | None = None,
        kd: float | None = None,
        *,
        b: float | None = None,
        c: float | None = None,
        derivative_filter: float | None = None,
        tracking_gain: float | None = None,
    ) -> None:
        """Change gains without a bump in the output.

        The derivative state is rescaled by ``Kd_new/Kd_old`` (what it would be had the new
        gain always been in force; zero when ``Kd_old = 0``) and the integral state absorbs
        the change of ``P + D`` at the last sample, so ``P + I + D`` evaluated at the last
        ``(r, y)`` is unchanged. Unspecified settings keep their values; the tracking gain is
        recomputed by the default rule unless given. Invalid values raise ``ValueError`` and
        leave the controller untouched.

        Parameters
        ----------
        kp, ki, kd : float, optional
            New gains (A/mm, A/(mm s), A s/mm), ≥ 0.
        b, c : float, optional
            New set-point weights, in [0, 1].
        derivative_filter : float, s, optional
            New ``Tf ≥ 0``.
        tracking_gain : float, 1/s, optional
            New ``Kt`` in ``[0, 1/dt]`` (default: :func:`default_tracking_gain` of the new gains).
        """
        s = self.settings
        new_kp = s.kp if kp is None else kp
        new_ki = s.ki if ki is None else ki
        new_kd = s.kd if kd is None else kd
        if tracking_gain is None:
            tracking_gain = default_tracking_gain(
                check_range("kp", new_kp, 0.0),
                check_range("ki", new_ki, 0.0),
                check_range("kd", new_kd, 0.0),
                s.dt,
            )
        new = replace(
            s,
            kp=new_kp,
            ki=new_ki,
            kd=new_kd,
            b=s.b if b is None else b,
            c=s.c if c is None else c,
            derivative_filter=(
                s.derivative_filter if derivative_filter is None else derivative_filter
            ),
            tracking_gain=tracking_gain,
        )
        d_new = self.derivative * (new.kd / s.kd) if s.kd > 0.0 else 0.0
        if self._r_last is not None and self._y_last is not None:
            p_new = new.kp * (new.b * self._r_last - self._y_last)
            self.integral += (self._p_last - p_new) + (self.derivative - d_new)
            self._p_last = p_new
            self._ed_prev = new.c * self._r_last - self._y_last
        else:
            self.integral += self.derivative - d_new
        self.derivative = d_new
        self.settings = new

    def track(self, u_applied: float, *, instant: bool = False) -> None:
        """Tell the controller which command was really applied at the last step.

        Call it after :meth:`step` when the applied current differed from the returned one
        (a supervisor, the drive's clamp or overheat guard, or another controller in charge).

        * ``instant=False`` (tracking mode, Åström & Hägglund §3.5): the last integral update
          is redone with ``u_applied`` in the back-calculation term,
          ``I(k+1) = I(k) + Ki dt e(k) + Kt dt (u_applied − v(k))``; calling it with the
          command the controller returned changes nothing. Continuous tracking makes the
          unsaturated output follow ``u_applied`` with time constant ``1/Kt``.
        * ``instant=True`` (bumpless transfer at a switch): the integral state is set so that
          the output of the last step, recomputed with the same ``(r, y)``, equals
          ``u_applied``: ``I = u_applied − P − D``.

        ``u_applied`` is clipped to the limits; a non-finite value is ignored.

        Parameters
        ----------
        u_applied : float, A
            The command the drive really applied.
        instant : bool
            Bumpless transfer (True) rather than tracking (False).
        """
        u_a = float(u_applied)
        if not math.isfinite(u_a):
            return
        s = self.settings
        u_a = min(max(u_a, s.u_min), s.u_max)
        if instant:
            integral = u_a - self._p_last - self.derivative
        else:
            integral = (
                self._i_used
                + s.ki * s.dt * self._e_last
                + s.tracking_gain * s.dt * (u_a - self._v_last)
            )
        if math.isfinite(integral):
            self.integral = integral
            self.u = u_a
        if self.protection is not None:  # the estimate integrates what was really applied
            self.protection.u = min(max(u_a, 0.0), self.protection.u_max)


def _resolve_filter(
    kp: float, kd: float, derivative_filter: float | None, derivative_filter_n: float | None
) -> float:
    if derivative_filter is not None and derivative_filter_n is not None:
        raise SettingsError(
            f"derivative_filter={derivative_filter!r} and derivative_filter_n="
            f"{derivative_filter_n!r}: give at most one of them"
        )
    if derivative_filter_n is not None:
        n = check_range("derivative_filter_n", derivative_filter_n, 0.0, lo_open=True)
        kp_v = check_range("kp", kp, 0.0)
        kd_v = check_range("kd", kd, 0.0)
        if kp_v == 0.0:
            raise SettingsError(f"derivative_filter_n={n:g} needs kp > 0 (Tf = Kd/(N Kp)); kp=0")
        return kd_v / (n * kp_v)
    if derivative_filter is None:
        return 0.0
    return check_range("derivative_filter", derivative_filter, 0.0)


# ============================================================================ linear analysis
def _controller_polys(
    kp: float, ki: float, kd: float, tf: float, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Numerator and denominator of C(q⁻¹) (module docstring), ascending powers of q⁻¹.

    Only the parts with a non-zero gain contribute their denominator, so ``Ki = 0`` leaves no
    (uncontrollable) integrator pole and ``Kd = 0`` no filter pole.
    """
    # C = Kp + Ki dt q⁻¹/(1 − q⁻¹) + Kd (1 − q⁻¹)/((Tf + dt) − Tf q⁻¹)
    parts: list[tuple[FloatArray, FloatArray]] = [(np.array([kp]), np.array([1.0]))]
    if ki != 0.0:
        parts.append((np.array([0.0, ki * dt]), np.array([1.0, -1.0])))
    if kd != 0.0:
        parts.append((np.array([kd, -kd]), np.array([tf + dt, -tf])))
    num, den = np.array([0.0]), np.array([1.0])
    for pn, pd in parts:
        num = np.polyadd(np.convolve(num, pd)[::-1], np.convolve(den, pn)[::-1])[::-1]
        den = np.convolve(den, pd)
    n = max(num.size, den.size)
    return np.pad(num, (0, n - num.size)), np.pad(den, (0, n - den.size))


def pid_transfer_function(
    kp: float, ki: float, kd: float = 0.0, *, dt: float, derivative_filter: float = 0.0
) -> Any:
    """The linear PID ``C(z)`` of the module docstring (b = c = 1, no saturation).

    Parameters
    ----------
    kp, ki, kd : float
        Parallel gains (A/mm, A/(mm s), A s/mm).
    dt : float, s
        Sample time, > 0.
    derivative_filter : float, s
        ``Tf ≥ 0``.

    Returns
    -------
    control.TransferFunction
        Discrete, sample time ``dt``.
    """
    import control

    dt = check_range("dt", dt, 0.0, lo_open=True)
    num, den = _controller_polys(kp, ki, kd, derivative_filter, dt)
    num, den = _trim_common(num, den)
    return control.tf(num, den, dt)


def _trim_common(num: FloatArray, den: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Drop trailing (highest q⁻¹ power) zeros common to both, keep equal lengths."""
    n = max(num.size, den.size)
    num = np.pad(num, (0, n - num.size))
    den = np.pad(den, (0, n - den.size))
    while n > 1 and num[n - 1] == 0.0 and den[n - 1] == 0.0:
        n -= 1
    return num[:n], den[:n]


# ============================================================================ design
@dataclass(frozen=True)
class PidDesign:
    """Result of :func:`design_pid`: gains, the reduced model they came from, achieved margins.

    Attributes
    ----------
    kp, ki, kd : float
        Parallel gains (A/mm, A/(mm s), A s/mm).
    derivative_filter : float
        Derivative filter ``Tf`` (s).
    dt : float
        Sample time (s).
    method : str
        ``"simc"`` or ``"ms"``.
    reduction : dict[str, float]
        The low-order reduction used: ``gain`` (mm/A), ``tau1``, ``tau2``, ``theta`` (s);
        ``tau2 = 0`` for first order.
    gain_margin : float
        Gain margin of the discrete loop ``C(z) G(z)`` (factor; inf if none; with several
        phase crossovers python-control's choice, the one closest to 1 in log scale).
    phase_margin_deg : float
        Phase margin in degrees (python-control's convention: with several gain crossovers
        the signed margin of smallest magnitude, so it can be negative at a stable loop;
        :class:`smampc.analysis.LinearAnalysis` lists all of them for GPC).
    ms : float
        Maximum sensitivity ``max |1/(1 + L)|`` (= 1/stability margin).
    crossover_rad_s : float
        Gain-crossover frequency (rad/s).
    model : Carima
        The identified model the design started from.
    """

    kp: float
    ki: float
    kd: float
    derivative_filter: float
    dt: float
    method: str
    reduction: dict[str, float]
    gain_margin: float
    phase_margin_deg: float
    ms: float
    crossover_rad_s: float
    model: Carima = field(repr=False)

    def pid(
        self,
        *,
        u_min: float = 0.0,
        u_max: float = 0.85,
        b: float = 1.0,
        c: float = 1.0,
        tracking_gain: float | None = None,
        protection: Protection | Literal["learned", "nominal", "sma"] | None = "nominal",
    ) -> Pid:
        """A fresh :class:`Pid` with these gains and the given limits.

        ``protection="nominal"`` (default; ``"sma"`` is its former name) gives it the shared
        protection with the fixed default wire's thermal model
        (:meth:`smampc.safety.ThermalModel.sma_default`: nominal cooling at 25 °C) when the
        drive is heating-only (``u_min ≥ 0``); ``"learned"`` the same protection with the
        wire's cooling learned online (:class:`smampc.safety.CoolingEstimator`: the
        conservative model until in-band data prove more; opt-in, see
        :mod:`smampc.safety.cooling` for why it is not the default); a bipolar output
        (``u_min < 0``, not an SMA drive) gets none. ``None``: the bare law; or pass a
        :class:`~smampc.safety.protection.Protection`.

        Parameters
        ----------
        u_min, u_max : float, A
            Output limits.
        b, c : float
            Set-point weights, in [0, 1].
        tracking_gain : float, 1/s, optional
            Default: :func:`default_tracking_gain`.
        protection : Protection, "learned", "nominal", "sma" or None
            See above.

        Returns
        -------
        Pid
        """
        prot: Any = protection
        if isinstance(protection, str) and protection in ("sma", "nominal", "learned"):
            cooling = CoolingEstimator() if protection == "learned" else None
            prot = (
                Protection(ThermalModel.sma_default(), dt=self.dt, u_min=u_min, u_max=u_max,
                           cooling=cooling)
                if u_min >= 0.0 else None
            )
        return Pid(
            self.kp,
            self.ki,
            self.kd,
            dt=self.dt,
            derivative_filter=self.derivative_filter,
            b=b,
            c=c,
            u_min=u_min,
            u_max=u_max,
            tracking_gain=tracking_gain,
            protection=prot,
        )

    def controller_tf(self) -> Any:
        """``C(z)`` as a ``control.TransferFunction``.

        Returns
        -------
        control.TransferFunction
            Discrete, sample time ``dt``.
        """
        return pid_transfer_function(
            self.kp, self.ki, self.kd, dt=self.dt, derivative_filter=self.derivative_filter
        )

    def loop_tf(self) -> Any:
        """The loop transfer function ``L(z) = C(z) G(z)``.

        Returns
        -------
        control.TransferFunction
            Discrete, sample time ``dt``.
        """
        return self.controller_tf() * self.model.to_tf()


def _fit_reduction(model: Carima, order: int) -> dict[str, float]:
    """Least-squares first/second-order-plus-dead-time fit to the model's step response.

    The continuous ``K e^{−θs} / ((τ1 s + 1)(τ2 s + 1))`` is fitted, with ``K`` fixed to the
    model's DC gain, to the samples of the discrete step response (which are exactly the
    continuous response under a zero-order hold at the sample instants).
    """
    k = model.dc_gain
    dt = model.dt
    poles = model.poles
    slow = max((abs(p) for p in poles), default=0.0)
    # horizon: until the slowest pole has decayed to 1e-3 (at least 50 samples, at most 5000)
    n = 50 if slow <= 0.0 else int(min(5000, max(50, 7.0 / max(-math.log(slow), 1e-4))))
    n += model.nk + model.nb
    t = dt * np.arange(n)
    g = model.step_response(n) / k

    def response(x: FloatArray) -> FloatArray:
        tau1, r, theta = x
        tt = np.maximum(t - theta, 0.0)
        if order == 1:
            return np.asarray(1.0 - np.exp(-tt / tau1))
        tau2 = r * tau1
        return np.asarray(
            1.0 - (tau1 * np.exp(-tt / tau1) - tau2 * np.exp(-tt / tau2)) / (tau1 - tau2)
        )

    # initial guess from the area method: τ + θ = ∫(1 − g) dt
    t_ar = max(float(np.sum(1.0 - g) * dt), 2.0 * dt)
    x0 = np.array([0.7 * t_ar, 0.3, max(0.3 * t_ar, 0.5 * dt)])
    lo = np.array([1e-3 * dt, 1e-3, 0.0])
    hi = np.array([1e3 * t_ar, 0.95, t_ar])
    x0 = np.clip(x0, lo + 1e-12, hi - 1e-12)
    sol = optimize.least_squares(lambda x: response(x) - g, x0, bounds=(lo, hi))
    tau1, r, theta = (float(v) for v in sol.x)
    tau2 = r * tau1 if order == 2 else 0.0
    return {"gain": float(k), "tau1": tau1, "tau2": tau2, "theta": theta}


class _Loop:
    """Fast evaluation of the discrete loop for a candidate PID (frequency grid + poles)."""

    def __init__(self, model: Carima, n_freq: int = 600) -> None:
        import control

        self.model = model
        self.dt = model.dt
        nyq = math.pi / model.dt
        self.omega = np.geomspace(1e-4 * nyq, nyq, n_freq)
        resp = control.frequency_response(model.to_tf(), self.omega)
        self.g = np.asarray(resp.complex).reshape(-1)
        self.zinv = np.exp(-1j * self.omega * model.dt)
        num, den = model._num_den()
        self.g_num, self.g_den = num, den

    def ms(self, kp: float, ki: float, kd: float, tf: float) -> float:
        """Maximum sensitivity on the grid; inf if the closed loop is unstable."""
        c_num, c_den = _controller_polys(kp, ki, kd, tf, self.dt)
        # characteristic polynomial A C_den + q⁻ⁿᵏ B C_num (ascending in q⁻¹, i.e. the
        # coefficients of z^n char(z⁻¹) in descending powers of z, as np.roots wants)
        char = np.convolve(self.g_den, c_den) + np.convolve(self.g_num, c_num)
        if char.size > 1 and np.max(np.abs(np.roots(char))) >= 1.0 - 1e-9:
            return math.inf
        c = np.polyval(c_num[::-1], self.zinv) / np.polyval(c_den[::-1], self.zinv)
        s_mag = 1.0 / np.abs(1.0 + c * self.g)
        j = int(np.argmax(s_mag))
        # refine around the grid peak (the grid alone underestimates Ms slightly)
        w = np.linspace(self.omega[max(j - 1, 0)], self.omega[min(j + 1, self.omega.size - 1)], 41)
        zi = np.exp(-1j * w * self.dt)
        g = np.polyval(self.g_num[::-1], zi) / np.polyval(self.g_den[::-1], zi)
        c = np.polyval(c_num[::-1], zi) / np.polyval(c_den[::-1], zi)
        return float(max(s_mag[j], np.max(1.0 / np.abs(1.0 + c * g))))


def _margins(loop_tf: Any) -> tuple[float, float, float, float]:
    import control

    with warnings.catch_warnings():
        # "best" falls back from the polynomial to the frequency-response method on its own
        # when the loop order makes the polynomial route inaccurate; that is what we want.
        # It also evaluates L at its candidate crossings, z = 1 included, where the PI's
        # integrator pole divides by zero (python-control forces numpy to warn there): an
        # infinite gain at ω = 0, which it discards.
        warnings.filterwarnings("ignore", message="stability_margins: Falling back")
        warnings.filterwarnings("ignore", message="(divide by zero|invalid value) encountered",
                                category=RuntimeWarning)
        gm, pm, sm, _wpc, wgc, _wms = control.stability_margins(loop_tf)
    gm = float(gm) if gm is not None else math.inf
    ms = 1.0 / float(sm) if sm and float(sm) > 0 else math.inf
    return gm, float(pm), ms, float(wgc)


def design_pid(
    model: Carima,
    *,
    method: Literal["simc", "ms"] = "simc",
    derivative: bool = False,
    tau_c: float | None = None,
    ms_target: float = 1.5,
    filter_n: float = 10.0,
) -> PidDesign:
    """Tune a :class:`Pid` from an identified CARIMA model.

    The stages: check the model (:func:`_design_dc_gain`), reduce it to a low-order model
    plus dead time (:func:`_fit_reduction`), the gains by the chosen rule
    (:func:`_simc_gains` or :class:`_MsSearch`), the derivative filter, and the margins of the
    discrete loop (:func:`_margins`).

    Parameters
    ----------
    model : Carima
        Identified model ``q⁻⁽¹⁺ᵈ⁾ B / A`` (mm per A), stable with positive DC gain.
    method : {"simc", "ms"}
        ``"simc"``: Skogestad's SIMC rule (J. Process Control 13, 2003) on a least-squares
        first-order-plus-dead-time reduction (PI) or second-order-plus-dead-time reduction
        (PID, ``derivative=True``) of the model's step response, with half a sample added to
        the dead time for the zero-order hold: ``Kc = τ1 / (K (τc + θ))``,
        ``τI = min(τ1, 4 (τc + θ))``, ``τD = τ2``; the series form is converted to parallel
        (``Kp = Kc (1 + τD/τI)``, ``Ki = Kc/τI``, ``Kd = Kc τD``). ``τc`` defaults to ``θ``
        ("tight" control).
        ``"ms"``: the MIGO idea of Åström & Hägglund — maximise the integral gain ``Ki``
        (equivalently, minimise the integrated error after a load step) subject to a
        maximum sensitivity ``Ms ≤ ms_target`` and closed-loop stability, evaluated on the
        discrete loop ``C(z) G(z)``; with ``derivative=True`` the ratio ``Td = Kd/Kp`` is fixed
        to the reduction's ``τ2``.
    derivative : bool
        Include the D part (filter ``Tf = Td / filter_n``).
    tau_c : float, optional
        SIMC closed-loop time constant (s), > 0.
    ms_target : float
        Maximum sensitivity for ``method="ms"``, in [1.1, 3] (1.4–1.6 is the usual range).
    filter_n : float
        Derivative filter ratio ``N`` (> 0).

    Returns
    -------
    PidDesign
        Gains and the achieved margins, computed with ``control.stability_margins`` on the
        discrete loop.

    Raises
    ------
    ValueError
        Unknown method, non-positive or non-finite DC gain, an unstable model, an invalid
        ``tau_c``, ``ms_target`` or ``filter_n``, or (``method="ms"``) no PI(D) with positive
        integral gain meeting ``ms_target``.
    TypeError
        ``model`` is not a :class:`~smampc.model.Carima`.
    """
    if not isinstance(model, Carima):
        raise SettingsTypeError(f"model must be a Carima, got {type(model).__name__}")
    if method not in ("simc", "ms"):
        raise SettingsError(f"method={method!r} is not one of 'simc', 'ms'")
    ms_target = check_range("ms_target", ms_target, 1.1, 3.0)
    filter_n = check_range("filter_n", filter_n, 0.0, lo_open=True)
    k = _design_dc_gain(model)
    dt = model.dt
    red = _fit_reduction(model, 2 if derivative else 1)
    theta = red["theta"] + 0.5 * dt  # + half a sample: the zero-order hold's delay
    td = red["tau2"] if derivative else 0.0
    if method == "simc":
        kp, ki, kd = _simc_gains(k, red["tau1"], theta, td, tau_c)
    else:
        search = _MsSearch(model, k, red["tau1"], td, derivative=derivative,
                           filter_n=filter_n, ms_target=ms_target)
        kp, ki, kd = search.gains()
    tf = kd / (filter_n * kp) if (kd > 0.0 and kp > 0.0) else 0.0
    c_tf = pid_transfer_function(kp, ki, kd, dt=dt, derivative_filter=tf)
    gm, pm, ms, wgc = _margins(c_tf * model.to_tf())
    return PidDesign(
        kp=float(kp),
        ki=float(ki),
        kd=float(kd),
        derivative_filter=float(tf),
        dt=dt,
        method=method,
        reduction={**red, "theta_effective": theta},
        gain_margin=gm,
        phase_margin_deg=pm,
        ms=ms,
        crossover_rad_s=wgc,
        model=model,
    )


def _design_dc_gain(model: Carima) -> float:
    """The model's DC gain (mm/A), after checking that a design can start from it.

    Raises ``ValueError`` for a non-finite or non-positive DC gain, or a pole on or outside
    the unit circle.
    """
    k = model.dc_gain
    if not (math.isfinite(k) and k > 0.0):
        raise SettingsError(f"model.dc_gain={k!r}: a stable model with positive DC gain is needed")
    if model.na and np.max(np.abs(model.poles)) >= 1.0:
        raise SettingsError(
            f"model has a pole at |z|={np.max(np.abs(model.poles)):.6g} >= 1: design needs a "
            "stable model"
        )
    return float(k)


def _simc_gains(
    k: float, tau1: float, theta: float, td: float, tau_c: float | None
) -> tuple[float, float, float]:
    """Skogestad's SIMC rule, series form converted to the parallel ``(Kp, Ki, Kd)``.

    ``Kc = τ1 / (K (τc + θ))``, ``τI = min(τ1, 4 (τc + θ))``, ``Kp = Kc (1 + τD/τI)``,
    ``Ki = Kc/τI``, ``Kd = Kc τD``; ``τc`` defaults to ``θ`` ("tight" control).
    """
    tc = theta if tau_c is None else check_range("tau_c", tau_c, 0.0, lo_open=True)
    tc = max(tc, 1e-9)
    kc = tau1 / (k * (tc + theta))
    ti = min(tau1, 4.0 * (tc + theta))
    return kc * (1.0 + td / ti), kc / ti, kc * td


class _MsSearch:
    """The MIGO search: the largest ``Ki`` with ``Ms ≤ ms_target`` over ``Kp`` (``Kd = Kp Td``).

    Evaluated on the discrete loop (:class:`_Loop`): for each ``Kp`` the largest ``Ki``
    meeting the constraint by bisection (:meth:`max_ki`), the ``Kp`` range bounded by the
    largest P(D) loop that meets it alone, a grid over it and a bounded scalar refinement
    around the grid's best point (:meth:`gains`).
    """

    def __init__(self, model: Carima, k: float, tau1: float, td: float, *, derivative: bool,
                 filter_n: float, ms_target: float) -> None:
        self.loop = _Loop(model)
        self.k, self.tau1, self.td, self.dt = k, tau1, td, model.dt
        self.derivative, self.filter_n, self.ms_target = derivative, filter_n, ms_target

    def ms(self, kp: float, ki: float) -> float:
        """Maximum sensitivity of the loop with ``(Kp, Ki, Kp Td)`` and ``Tf = Td/N``."""
        tf = (kp * self.td) / (self.filter_n * kp) if (self.derivative and kp > 0) else 0.0
        return self.loop.ms(kp, ki, kp * self.td, tf)

    def max_ki(self, kp: float) -> float:
        """Largest Ki with Ms ≤ target at this Kp (bisection; 0 if none)."""
        if self.ms(kp, 0.0) > self.ms_target:
            return 0.0
        hi = 1e-3 / (self.k * max(self.tau1, self.dt))
        while self.ms(kp, hi) <= self.ms_target and hi < 1e12:
            hi *= 2.0
        lo = 0.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if self.ms(kp, mid) <= self.ms_target:
                lo = mid
            else:
                hi = mid
        return lo

    def gains(self) -> tuple[float, float, float]:
        """``(Kp, Ki, Kd)`` maximising ``Ki``; ``ValueError`` if no positive ``Ki`` exists."""
        # the largest Kp for which a P(D) loop alone meets the constraint bounds the search
        kp_hi = 1.0 / self.k
        while self.ms(kp_hi, 0.0) <= self.ms_target and kp_hi < 1e9 / self.k:
            kp_hi *= 2.0
        grid = np.linspace(0.0, kp_hi, 25)
        kis = np.array([self.max_ki(float(v)) for v in grid])
        j = int(np.argmax(kis))
        a, b_ = float(grid[max(j - 1, 0)]), float(grid[min(j + 1, grid.size - 1)])
        res = optimize.minimize_scalar(
            lambda v: -self.max_ki(float(v)),
            bounds=(a, b_),
            method="bounded",
            options={"xatol": 1e-4 * kp_hi},
        )
        kp = float(res.x) if -res.fun >= kis[j] else float(grid[j])
        ki = self.max_ki(kp)
        if ki <= 0.0:
            raise SettingsError(
                f"ms_target={self.ms_target:g}: no PI(D) with positive integral gain meets it"
            )
        return kp, ki, kp * self.td
