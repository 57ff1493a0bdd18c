"""Value types of the safety supervisor: modes, reasons, events, checks and counters.

Integer enums so that the same codes can live in the generated C state.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

__all__ = [
    "EventKind",
    "MeasurementCheck",
    "Mode",
    "Reason",
    "SafetyCounters",
    "SafetyEvent",
]


class Mode(enum.IntEnum):
    """Operating mode (integer codes for the C state)."""

    NORMAL = 0  #: primary controller in charge
    FALLBACK = 1  #: primary reported unhealthy: the fallback controller (e.g. PID) is in charge
    FAULT = 2  #: latched sensor fault: zero current until re-armed


class Reason(enum.IntEnum):
    """Why a measurement was rejected (``OK`` when accepted), in order of precedence."""

    OK = 0
    NON_FINITE = 1  #: NaN or ±Inf (disconnect)
    RAIL = 2  #: at or beyond an ADC rail (disconnect)
    TIME = 3  #: non-finite sample time or not after the previous sample
    GUARD_BAND = 4  #: outside [y_min, y_max]
    RATE = 5  #: implausible change since the last accepted sample
    STUCK = 6  #: unchanged for stuck_samples samples while current flows
    HOT_AT_BOTTOM = 7  #: estimate above t_contracted while y stays near the bottom
    NO_VARIANCE = 8  #: y unchanged for frozen_time s while current flows
    ENERGY = 9  #: y unchanged while the estimate rose by energy_rise K


class EventKind(enum.IntEnum):
    """Kinds of :class:`SafetyEvent` (integer codes for the C state)."""

    SENSOR_REJECT = 0  #: first rejected sample of a run
    FAULT_LATCHED = 1
    REARMED = 2
    REARM_REFUSED = 3
    DERATING = 4  #: thermal estimate entered the derating band
    THERMAL_TRIP = 5
    THERMAL_REENABLE = 6
    WATCHDOG_EXPIRED = 7
    BAD_REQUEST = 8  #: first non-finite command request of a run
    CLOCK = 9  #: first invalid command time of a run
    FALLBACK_ENTERED = 10
    FALLBACK_LEFT = 11


@dataclass(frozen=True)
class SafetyEvent:
    """One entry of the event log.

    Attributes
    ----------
    time : float, s
        Time of the sample that caused it (the last finite time seen for an invalid clock).
    kind : EventKind
    detail : str
        What tripped, with the numbers involved.
    action : str
        What the supervisor did.
    """

    time: float
    kind: EventKind
    detail: str
    action: str


@dataclass(frozen=True)
class MeasurementCheck:
    """Result of :meth:`Supervisor.check_measurement`.

    Attributes
    ----------
    valid : bool
        The sample passed every check; if False the caller must skip its estimator update.
    reason : Reason
        Why it was rejected (``Reason.OK`` when valid).
    fault : bool
        A FAULT is latched (the current is 0 until :meth:`Supervisor.rearm`).
    latched : bool
        The FAULT was latched by this sample.
    """

    valid: bool
    reason: Reason
    fault: bool
    latched: bool

    @property
    def usable(self) -> bool:
        """The sample may drive a controller: valid and no FAULT latched."""
        return self.valid and not self.fault


@dataclass
class SafetyCounters:
    """Counters of everything the supervisor did since the last reset.

    Attributes
    ----------
    measurements, commands : int
        Calls of :meth:`Supervisor.check_measurement` and :meth:`Supervisor.condition`.
    rejected : int
        Rejected samples, and by reason: ``non_finite``, ``rail``, ``time``, ``guard_band``,
        ``rate``, ``stuck``, ``implausible`` (the three plausibility rules together).
    faults, rearms, rearms_refused : int
        FAULT latches and the calls of :meth:`Supervisor.rearm` that left or kept one.
    bad_requests, clipped : int
        Non-finite requests; requests outside ``[u_min, u_max]``.
    slew_limited, derated : int
        Commands reduced by the slew limit, resp. by the thermal cap.
    tripped_samples, fault_samples : int
        Commands while the thermal trip, resp. a FAULT, held the current at 0.
    trips, watchdog_expiries, clock_faults : int
        Thermal trips; expired commands; invalid command times.
    primary_failures, fallbacks : int
        Unhealthy reports of the primary controller; switches to FALLBACK.
    events_dropped : int
        Events that fell out of the bounded event log.
    """

    measurements: int = 0
    rejected: int = 0
    non_finite: int = 0
    rail: int = 0
    time: int = 0
    guard_band: int = 0
    rate: int = 0
    stuck: int = 0
    implausible: int = 0
    faults: int = 0
    rearms: int = 0
    rearms_refused: int = 0
    commands: int = 0
    bad_requests: int = 0
    clipped: int = 0
    slew_limited: int = 0
    derated: int = 0
    tripped_samples: int = 0
    fault_samples: int = 0
    trips: int = 0
    watchdog_expiries: int = 0
    clock_faults: int = 0
    primary_failures: int = 0
    fallbacks: int = 0
    events_dropped: int = 0


_REASON_COUNTER = {
    Reason.NON_FINITE: "non_finite",
    Reason.RAIL: "rail",
    Reason.TIME: "time",
    Reason.GUARD_BAND: "guard_band",
    Reason.RATE: "rate",
    Reason.STUCK: "stuck",
    Reason.HOT_AT_BOTTOM: "implausible",
    Reason.NO_VARIANCE: "implausible",
    Reason.ENERGY: "implausible",
}


def _as_float(value: Any) -> float:
    """``float(value)``, or NaN when the value is not a real scalar."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan
