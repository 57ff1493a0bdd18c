"""Safety: sensor validation, command conditioning and the wire's thermal protection.

:mod:`smampc.safety.supervisor`
    :class:`Supervisor` — sits between any controller and the drive.
:mod:`smampc.safety.settings`, :mod:`smampc.safety.types`
    its settings and the records it emits.
:mod:`smampc.safety.protection`
    the protection rules written once (clamp, slew, thermal estimate, plausibility) and used
    by every controller, the Supervisor and the step graph.
:mod:`smampc.safety.cooling`
    online estimate of the wire's cooling, within physical bounds.
:mod:`smampc.safety.state_ranges`
    physical ranges of every state a controller writes or restores.
"""

from __future__ import annotations

from smampc.safety.supervisor import (
    RECORD_SIZE,
    CommandLimits,
    CoolingBounds,
    CoolingEstimator,
    CoolingLimits,
    EventKind,
    FallbackSettings,
    MeasurementCheck,
    Mode,
    PlausibilityLimits,
    Protection,
    Reason,
    Rule,
    SafetyCounters,
    SafetyEvent,
    SensorLimits,
    Supervised,
    Supervisor,
    SupervisorSettings,
    ThermalModel,
    WatchdogSettings,
    cooling_update,
    decode_temperature_record,
    encode_temperature_record,
    start_temperature,
    wrap,
)

__all__ = [
    "RECORD_SIZE", "CommandLimits", "CoolingBounds", "CoolingEstimator", "CoolingLimits",
    "EventKind", "FallbackSettings", "MeasurementCheck", "Mode", "PlausibilityLimits",
    "Protection", "Reason", "Rule", "SafetyCounters", "SafetyEvent", "SensorLimits",
    "Supervised", "Supervisor", "SupervisorSettings", "ThermalModel", "WatchdogSettings",
    "cooling_update", "decode_temperature_record", "encode_temperature_record",
    "start_temperature", "wrap",
]
