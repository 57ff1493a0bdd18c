"""Settings of the safety supervisor: sensor, command, watchdog and fallback limits.

Every class here is a frozen dataclass validated on construction: an invalid value raises
:class:`~smampc.exceptions.SettingsError` (a :class:`ValueError`; :class:`TypeError` for a
wrong type) naming the parameter, the value and the allowed range. Limits are plain numbers, so
the same numbers can be written into the C state. The wire's thermal model
(:class:`~smampc.safety.ThermalModel`) has its own module, :mod:`smampc.safety.thermal`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from smampc._lib.validation import check_finite, check_int, check_range
from smampc.exceptions import SettingsTypeError
from smampc.safety.cooling import DEFAULT_COOLING, CoolingLimits
from smampc.safety.protection import PlausibilityLimits
from smampc.safety.state_ranges import DRIVE_CURRENT_MAX as _DRIVE_CURRENT_MAX
from smampc.safety.thermal import ThermalModel

__all__ = [
    "CommandLimits",
    "FallbackSettings",
    "SensorLimits",
    "SupervisorSettings",
    "WatchdogSettings",
]


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class SensorLimits:
    """Plausibility limits of the position measurement (potentiometer).

    A sample is *rejected* (the caller must skip its estimator update) when it is

    * non-finite (NaN, ±Inf) — a *disconnect*;
    * at or beyond an ADC rail, ``y <= rail_low`` or ``y >= rail_high`` — a *disconnect*;
    * outside the guard band ``[y_min, y_max]``;
    * implausibly fast: ``|y − y_ok| > max_rate · (t − t_ok) + rate_allowance``, with
      ``(t_ok, y_ok)`` the last accepted sample;
    * taken at a non-finite time or not after the previous sample's time;
    * stuck: ``stuck_samples`` consecutive samples within ``stuck_epsilon`` of each other's
      first value while the applied current exceeds ``stuck_current``.

    ``disconnect_limit`` consecutive disconnects, ``reject_limit`` consecutive rejections of
    any kind, or ``window_rejects`` rejections among the last ``window_samples`` samples (an
    intermittent sensor: a NaN on every other sample never makes a run of consecutive
    rejections) latch a FAULT (zero current until :meth:`Supervisor.rearm`). Re-arming needs
    ``rearm_samples`` consecutive accepted samples.

    Parameters
    ----------
    y_min, y_max : float, mm
        Guard band of plausible readings.
    rail_low, rail_high : float, mm
        ADC rails; a reading at or beyond them means a broken wire or wiper. Must satisfy
        ``rail_low <= y_min < y_max <= rail_high``. A rail inside the travel cannot be told
        from a real position; leave it outside and rely on the stuck detector.
    max_rate : float, mm/s
        Largest plausible speed of the wire (heating at 0.85 A covers the 5 mm stroke in
        1–2 s, the simulated rig's specification).
    rate_allowance : float, mm
        Noise and quantisation allowance added to the rate bound.
    stuck_samples : int
        Number of consecutive unchanged samples that count as stuck; 0 disables the check
        (needed for a noise-free simulated sensor at rest).
    stuck_epsilon : float, mm
        "Unchanged" tolerance.
    stuck_current : float, A
        The stuck check only runs while the applied current exceeds this.
    reject_limit : int
        Consecutive rejections of any kind that latch a FAULT.
    disconnect_limit : int
        Consecutive disconnects that latch a FAULT, in ``[1, 3]`` (the fault must be latched
        within 3 samples of a disconnect, the project's reliability targets).
    rearm_samples : int
        Consecutive accepted samples required before :meth:`Supervisor.rearm` succeeds.
    window_samples, window_rejects : int
        The intermittent-sensor rule: ``window_rejects`` rejections among the last
        ``window_samples`` latch a FAULT (defaults 5 of 10: half of one second's samples at
        0.1 s; a single glitch or spike never does). ``window_samples = 0`` disables it;
        ``1 ≤ window_rejects ≤ window_samples``.
    """

    y_min: float = -0.5
    y_max: float = 7.0
    rail_low: float = -1.0
    rail_high: float = 9.9
    max_rate: float = 20.0
    rate_allowance: float = 0.05
    stuck_samples: int = 50
    stuck_epsilon: float = 1e-9
    stuck_current: float = 0.3
    reject_limit: int = 5
    disconnect_limit: int = 2
    rearm_samples: int = 10
    window_samples: int = 10
    window_rejects: int = 5

    def __post_init__(self) -> None:
        y_min = check_finite("y_min", self.y_min)
        y_max = check_range("y_max", self.y_max, y_min, lo_open=True)
        _set(self, "y_min", y_min)
        _set(self, "y_max", y_max)
        _set(self, "rail_low", check_range("rail_low", self.rail_low, hi=y_min))
        _set(self, "rail_high", check_range("rail_high", self.rail_high, lo=y_max))
        _set(self, "max_rate", check_range("max_rate", self.max_rate, 0.0, lo_open=True))
        _set(self, "rate_allowance", check_range("rate_allowance", self.rate_allowance, 0.0))
        _set(self, "stuck_samples", check_int("stuck_samples", self.stuck_samples, 0))
        _set(self, "stuck_epsilon", check_range("stuck_epsilon", self.stuck_epsilon, 0.0))
        _set(self, "stuck_current", check_range("stuck_current", self.stuck_current, 0.0))
        _set(self, "reject_limit", check_int("reject_limit", self.reject_limit, 1))
        _set(self, "disconnect_limit", check_int("disconnect_limit", self.disconnect_limit, 1, 3))
        _set(self, "rearm_samples", check_int("rearm_samples", self.rearm_samples, 1))
        _set(self, "window_samples", check_int("window_samples", self.window_samples, 0))
        if self.window_samples:
            _set(self, "window_rejects",
                 check_int("window_rejects", self.window_rejects, 1, self.window_samples))


@dataclass(frozen=True)
class CommandLimits:
    """Limits on the current sent to the drive.

    Parameters
    ----------
    u_max : float, A
        Largest current (the drive's maximum, 0.85 A for the paper's rig), at most 5 A (the
        drive's range).
    u_min : float, A
        Smallest current a controller may request, in ``[0, u_max)``. Protection (fault,
        thermal trip or derating, watchdog) may still command less, down to 0: the drive can
        only heat, and 0 is its safe state.
    slew : float, A/s
        Largest rate of *increase* of the applied current. Decreases are never rate-limited
        (less current can only cool the wire): safety over smoothness.
    """

    u_max: float = 0.85
    u_min: float = 0.0
    slew: float = 8.5

    def __post_init__(self) -> None:
        # bounded by the drive's range (smampc.safety.state_ranges.DRIVE_CURRENT_MAX, 5 A)
        u_max = check_range("u_max", self.u_max, 0.0, _DRIVE_CURRENT_MAX, lo_open=True)
        _set(self, "u_max", u_max)
        _set(self, "u_min", check_range("u_min", self.u_min, 0.0, u_max, hi_open=True))
        _set(self, "slew", check_range("slew", self.slew, 0.0, lo_open=True))


@dataclass(frozen=True)
class WatchdogSettings:
    """Freshness watchdog for real-time use.

    Parameters
    ----------
    max_age : float, s
        No command older than this is held: :meth:`Supervisor.command_at` returns 0 once the
        last applied command is older. Also the hold time the thermal look-ahead assumes, and
        how long a non-finite request may hold the last valid command. Default 0.35 s
        (3.5 control periods at Ts = 0.1 s).
    """

    max_age: float = 0.35

    def __post_init__(self) -> None:
        _set(self, "max_age", check_range("max_age", self.max_age, 0.0, lo_open=True))


@dataclass(frozen=True)
class FallbackSettings:
    """Hysteresis of the NORMAL ↔ FALLBACK switch (primary controller → fallback, e.g. PID).

    Parameters
    ----------
    failures_to_fallback : int
        Consecutive unhealthy reports of the primary controller that switch to FALLBACK.
    recovery_samples : int
        Consecutive healthy reports needed to return to NORMAL.
    """

    failures_to_fallback: int = 1
    recovery_samples: int = 20

    def __post_init__(self) -> None:
        _set(
            self,
            "failures_to_fallback",
            check_int("failures_to_fallback", self.failures_to_fallback, 1),
        )
        _set(self, "recovery_samples", check_int("recovery_samples", self.recovery_samples, 1))


@dataclass(frozen=True)
class SupervisorSettings:
    """All settings of a :class:`~smampc.safety.Supervisor`.

    Parameters
    ----------
    thermal : ThermalModel
    sensor : SensorLimits
    command : CommandLimits
    watchdog : WatchdogSettings
    fallback : FallbackSettings
    plausibility : PlausibilityLimits
        The plausibility rules of the measurement against the heat put in (shared with the
        adaptive step graph). The default disables their no-variance rule
        (``frozen_time = 0``): here the sensor's stuck check (``SensorLimits.stuck_samples``)
        is that rule; the hot-at-bottom and energy rules are on.
    max_events : int
        Length of the event log (oldest events are dropped first, counted in
        ``counters.events_dropped``), so that memory stays flat in long runs.
    cooling : CoolingLimits or None
        Learn the wire's cooling online (:mod:`smampc.safety.cooling`): the thermal rules
        then use the estimate's worst-case model (the conservative prior until enough
        in-band data; a trusted in-band position bounds the estimate by the band's top)
        instead of ``thermal``. Opt-in: :data:`smampc.safety.DEFAULT_COOLING` (the paper's
        wire) or ``CoolingLimits(...)`` for another wire; default ``None``: ``thermal``
        alone (why it is not the default: :class:`~smampc.adaptive.AdaptiveGpcSettings`'s
        ``cooling``).
    """

    thermal: ThermalModel = field(default_factory=ThermalModel.sma_default)
    sensor: SensorLimits = field(default_factory=SensorLimits)
    command: CommandLimits = field(default_factory=CommandLimits)
    watchdog: WatchdogSettings = field(default_factory=WatchdogSettings)
    fallback: FallbackSettings = field(default_factory=FallbackSettings)
    plausibility: PlausibilityLimits = field(
        default_factory=lambda: PlausibilityLimits(frozen_time=0.0))
    max_events: int = 1000
    cooling: CoolingLimits | None = None

    def __post_init__(self) -> None:
        if self.cooling is not None and not isinstance(self.cooling, CoolingLimits):
            raise SettingsTypeError(f"cooling={self.cooling!r} must be a CoolingLimits or None")
        if (self.cooling is DEFAULT_COOLING and isinstance(self.thermal, ThermalModel)
                and self.thermal != ThermalModel.sma_default()):
            _set(self, "cooling", None)  # another wire's model: the default bounds do not apply
        for name, kind in (
            ("thermal", ThermalModel),
            ("sensor", SensorLimits),
            ("command", CommandLimits),
            ("watchdog", WatchdogSettings),
            ("fallback", FallbackSettings),
            ("plausibility", PlausibilityLimits),
        ):
            if not isinstance(getattr(self, name), kind):
                raise SettingsTypeError(
                    f"{name}={getattr(self, name)!r} must be a {kind.__name__} instance"
                )
        _set(self, "max_events", check_int("max_events", self.max_events, 1))

    @classmethod
    def sma_default(cls) -> SupervisorSettings:
        """Settings for the paper's rig (Flexinol 0.010" LT, 120 mm, 0–0.85 A, Ts = 0.1 s).

        Returns
        -------
        SupervisorSettings
            The defaults of every section.
        """
        return cls()

    @classmethod
    def from_parameters(cls, params: Any, **overrides: Any) -> SupervisorSettings:
        """Settings matched to an ``SmaParameters``-like object (duck-typed).

        The thermal model comes from :meth:`ThermalModel.from_parameters`; ``u_max`` from
        ``params.i_max`` (A) when present. Other sections keep their defaults unless given as
        keyword overrides (``sensor=SensorLimits(...)``, ``watchdog=...``, ...).

        Parameters
        ----------
        params : object
            ``SmaParameters``-like (:meth:`ThermalModel.from_parameters` lists what is read;
            ``i_max`` A, optional).
        **overrides
            Sections to replace (``sensor=``, ``command=``, ``watchdog=``, ``fallback=``,
            ``plausibility=``, ``thermal=``, ``max_events=``).

        Returns
        -------
        SupervisorSettings
        """
        command = CommandLimits()
        if hasattr(params, "i_max"):
            command = CommandLimits(u_max=params.i_max, slew=command.slew)
        values: dict[str, Any] = {
            "thermal": ThermalModel.from_parameters(params),
            "command": command,
        }
        values.update(overrides)
        return cls(**values)
