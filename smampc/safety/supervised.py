"""A controller behind a :class:`~smampc.safety.Supervisor`, with the same protocol.

:func:`wrap` (:class:`Supervised`) puts any controller (``reset()``, ``step(y, w_future) ->
u``, ``horizon``) and an optional fallback behind a supervisor: rejected samples never reach
the controllers, the fallback takes over in FALLBACK mode, and every command is conditioned.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from smampc._lib.validation import check_range
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.safety.supervisor import Supervisor
from smampc.safety.types import MeasurementCheck, Mode, _as_float

__all__ = ["Supervised", "wrap"]


# ------------------------------------------------------------------------ wrap
def _healthy_from_info(controller: Any) -> tuple[bool, str]:
    info = getattr(controller, "info", None)
    if isinstance(info, Mapping) and "healthy" in info:
        ok = bool(info["healthy"])
        return ok, "" if ok else str(info.get("reason", "controller reports unhealthy"))
    return True, ""


class Supervised:
    """A controller behind a :class:`Supervisor`, with the same ``reset``/``step`` protocol.

    Every step: validate ``y``; with a usable sample, step the primary controller and the
    fallback (if any; stepped every sample so that its state stays warm), report the primary's
    health (a finite command, a step without ``ArithmeticError``/``ValueError``, and
    ``info["healthy"]`` when the controller's ``info`` mapping has that key), and take the
    fallback's command while the mode is FALLBACK; with a rejected sample or a latched FAULT,
    call no controller and hold the last command. The request is then conditioned, and the
    applied command is passed to every controller that has a ``track(u)`` method (bumpless
    transfer both ways). A latched FAULT stays until ``supervisor.rearm()`` is called.

    Parameters
    ----------
    controller : object
        Primary controller: ``reset()``, ``step(y, w_future) -> float``, ``horizon``.
    supervisor : Supervisor
    dt : float, s
        Sample period, in ``(0, max_age]`` with ``max_age`` the supervisor's
        ``settings.watchdog.max_age`` (0.35 s by default); step k is taken at ``t = k · dt``
        and the supervisor is reset with the drive at zero current since ``t = −dt``.
    fallback : object, optional
        Controller used in FALLBACK mode (e.g. a PID with ``track``).

    Raises
    ------
    ValueError
        ``dt`` is not in ``(0, max_age]``. A period longer than ``max_age`` holds every command
        longer than the thermal look-ahead (:meth:`ThermalModel.max_current` over ``max_age``)
        covers, and than the freshness watchdog allows. Both ``dt`` and the supervisor's
        settings are known here, so the mismatch is refused at construction rather than
        warned about at the first step.
    """

    def __init__(
        self,
        controller: Any,
        supervisor: Supervisor,
        *,
        dt: float,
        fallback: Any | None = None,
    ) -> None:
        for name, obj in (("controller", controller), ("fallback", fallback)):
            if obj is not None and not (
                callable(getattr(obj, "step", None)) and callable(getattr(obj, "reset", None))
            ):
                raise SettingsTypeError(
                    f"{name}={obj!r} needs reset() and step(y, w_future) methods")
        if not isinstance(supervisor, Supervisor):
            raise SettingsTypeError(f"supervisor={supervisor!r} must be a Supervisor instance")
        self.controller = controller
        self.fallback = fallback
        self.supervisor = supervisor
        max_age = supervisor.settings.watchdog.max_age
        self.dt = check_range("dt", dt, 0.0, lo_open=True)
        if self.dt > max_age:
            raise SettingsError(
                f"dt={self.dt:g} s exceeds the supervisor's watchdog max_age={max_age:g} s "
                f"(the thermal look-ahead would not cover a held command); the allowed range "
                f"is (0, {max_age:g}]"
            )
        self._k = 0
        self._last_check: MeasurementCheck | None = None
        self._last_request = 0.0
        self.reset()

    @property
    def horizon(self) -> int:
        """Reference preview the primary controller needs (its ``horizon``)."""
        return int(getattr(self.controller, "horizon", 1))

    @property
    def info(self) -> dict[str, float]:
        """Diagnostics of the last step, all floats (the harness logs every key).

        The primary controller's own ``info`` keys, plus ``safety_mode`` (:class:`Mode` code),
        ``safety_valid``, ``safety_reason`` (:class:`Reason` code), ``safety_request`` (A),
        ``safety_command`` (A), ``safety_temperature`` (°C), ``safety_tripped``,
        ``safety_rejected`` and ``safety_faults`` (counts since reset).
        """
        inner = getattr(self.controller, "info", None)
        out: dict[str, float] = {}
        if isinstance(inner, Mapping):
            out.update({str(k): _as_float(v) for k, v in inner.items()})
        sup = self.supervisor
        chk = self._last_check
        counters = sup.counters
        out.update(
            safety_mode=float(sup.mode),
            safety_valid=math.nan if chk is None else float(chk.valid),
            safety_reason=math.nan if chk is None else float(chk.reason),
            safety_request=self._last_request,
            safety_command=sup.last_command,
            safety_temperature=sup.temperature,
            safety_tripped=float(sup.tripped),
            safety_rejected=float(counters.rejected),
            safety_faults=float(counters.faults),
        )
        return out

    def reset(self) -> None:
        """Reset the controllers and the supervisor (zero current since ``t = −dt``)."""
        self.controller.reset()
        if self.fallback is not None:
            self.fallback.reset()
        # the controller's known start (e.g. StartFromHold's hold current) is a command
        # history; without one the supervisor starts from the worst case
        history = getattr(self.controller, "start_history", None)
        self.supervisor.reset(t=-self.dt, history=history)
        self._k = 0
        self._last_check = None
        self._last_request = 0.0

    def _step_inner(self, ctrl: Any, y: float, w_future: Any) -> tuple[float, str]:
        try:
            u = _as_float(ctrl.step(y, w_future))
        except (ArithmeticError, ValueError) as exc:  # numerical failure: reported, not hidden
            return math.nan, f"{type(exc).__name__}: {exc}"
        return u, "" if math.isfinite(u) else f"non-finite command {u!r}"

    def step(self, y: float, w_future: Any) -> float:
        """One sample: validate ``y``, step the controller(s), condition the command (A).

        Parameters
        ----------
        y : float, mm
            The measurement at ``t = k · dt`` (any value: the supervisor validates it).
        w_future : array_like, mm
            The reference preview ``r(t + j dt)``, ``j = 0 … horizon``.

        Returns
        -------
        float, A
            The conditioned command, finite and in ``[0, u_max]``.
        """
        sup = self.supervisor
        t = self._k * self.dt
        self._k += 1
        check = sup.check_measurement(y, t)
        self._last_check = check
        if check.usable:
            u_primary, why = self._step_inner(self.controller, y, w_future)
            ok, why_info = _healthy_from_info(self.controller)
            ok = ok and not why
            mode = sup.report_primary_health(ok, why or why_info, t=t)
            request = u_primary
            if self.fallback is not None:  # stepped every sample, so its state stays warm
                u_fallback, _ = self._step_inner(self.fallback, y, w_future)
                if mode is Mode.FALLBACK:
                    request = u_fallback
        else:
            request = sup.last_command
        self._last_request = request
        u = sup.condition(request, t)
        for ctrl in (self.controller, self.fallback):
            track = getattr(ctrl, "track", None)
            if callable(track):
                track(u)
        return u


def wrap(controller: Any, supervisor: Supervisor, *, dt: float, fallback: Any = None) -> Supervised:
    """Put ``controller`` (and an optional ``fallback``) behind ``supervisor``.

    See :class:`Supervised`; ``dt`` must be in ``(0, supervisor.settings.watchdog.max_age]``
    (``ValueError`` otherwise).

    Parameters
    ----------
    controller : object
        Primary controller: ``reset()``, ``step(y, w_future) -> float``, ``horizon``.
    supervisor : Supervisor
    dt : float, s
        Sample period, in ``(0, max_age]``.
    fallback : object, optional
        Controller used in FALLBACK mode (e.g. a PID with ``track``).

    Returns
    -------
    Supervised
    """
    return Supervised(controller, supervisor, dt=dt, fallback=fallback)
