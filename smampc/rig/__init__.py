"""Running a controller on a rig in real time (simulated wire, serial link, emulated board).

* :class:`Rig` — the protocol: ``start()``, ``read() -> RigSample`` (measurement and its
  timestamp), ``write(current) -> time``, ``close()``, a :class:`Clock`, ``i_max``;
* :class:`SimulatedRig` — the SMA wire simulator integrated over the time that really
  elapsed (wall clock), or lock-step on a :class:`VirtualClock` for deterministic runs;
* :func:`run_realtime` — the loop on absolute deadlines with overrun accounting, the
  :class:`OverrunPolicy` current cut, Ctrl-C → 0 A first, and timing statistics
  (:class:`RigRun`, ``timing.json``).
"""

from __future__ import annotations

from smampc.rig._base import (
    Clock,
    MonotonicClock,
    Rig,
    RigError,
    RigSample,
    RigTimeout,
    VirtualClock,
)
from smampc.rig._loop import OverrunPolicy, RigRun, run_realtime, timing_stats
from smampc.rig._simulated import SimulatedRig

__all__ = [
    "Clock",
    "MonotonicClock",
    "OverrunPolicy",
    "Rig",
    "RigError",
    "RigRun",
    "RigSample",
    "RigTimeout",
    "SimulatedRig",
    "VirtualClock",
    "run_realtime",
    "timing_stats",
]
