"""Safety: sensor validation, command conditioning and the wire's thermal protection.

:mod:`smampc.safety.supervisor`
    :class:`Supervisor` — sits between any controller and the drive.
:mod:`smampc.safety.supervised`
    :func:`wrap` / :class:`Supervised` — a controller (and a fallback) behind a Supervisor.
:mod:`smampc.safety.settings`, :mod:`smampc.safety.types`
    its settings and the records it emits.
:mod:`smampc.safety.thermal`
    :class:`ThermalModel` — the wire's lumped heat balance the temperature estimate follows.
:mod:`smampc.safety.protection`
    the protection rules written once (clamp, slew, thermal estimate, plausibility) and used
    by every controller, the Supervisor and the step graph.
:mod:`smampc.safety.cooling`
    online estimate of the wire's cooling, within physical bounds.
:mod:`smampc.safety.state_ranges`
    physical ranges of every state a controller writes or restores.
"""

from __future__ import annotations

from smampc.safety.cooling import (
    DEFAULT_COOLING,
    CoolingBounds,
    CoolingEstimator,
    CoolingLimits,
    band_clamp,
    cooling_model,
    cooling_update,
    restart_hold,
)
from smampc.safety.protection import (
    RECORD_SIZE,
    UNPOWERED,
    PlausibilityLimits,
    Protection,
    Rule,
    decode_temperature_record,
    encode_temperature_record,
    start_excess,
    start_temperature,
)
from smampc.safety.settings import (
    CommandLimits,
    FallbackSettings,
    SensorLimits,
    SupervisorSettings,
    WatchdogSettings,
)
from smampc.safety.supervised import Supervised, wrap
from smampc.safety.supervisor import Supervisor
from smampc.safety.thermal import ThermalModel
from smampc.safety.types import (
    EventKind,
    MeasurementCheck,
    Mode,
    Reason,
    SafetyCounters,
    SafetyEvent,
)

__all__ = [
    "DEFAULT_COOLING",
    "RECORD_SIZE",
    "UNPOWERED",
    "CommandLimits",
    "CoolingBounds",
    "CoolingEstimator",
    "CoolingLimits",
    "EventKind",
    "FallbackSettings",
    "MeasurementCheck",
    "Mode",
    "PlausibilityLimits",
    "Protection",
    "Reason",
    "Rule",
    "SafetyCounters",
    "SafetyEvent",
    "SensorLimits",
    "Supervised",
    "Supervisor",
    "SupervisorSettings",
    "ThermalModel",
    "WatchdogSettings",
    "band_clamp",
    "cooling_model",
    "cooling_update",
    "decode_temperature_record",
    "encode_temperature_record",
    "restart_hold",
    "start_excess",
    "start_temperature",
    "wrap",
]
