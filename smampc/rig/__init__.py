"""Running a controller on a rig in real time (simulated wire, serial link, emulated board).

* :class:`Rig` — the protocol: ``start()``, ``read() -> RigSample`` (measurement and its
  timestamp), ``write(current) -> time``, ``close()``, a :class:`Clock`, ``i_max``;
* :class:`SimulatedRig` — the SMA wire simulator integrated over the time that really
  elapsed (wall clock), or lock-step on a :class:`VirtualClock` for deterministic runs;
* :func:`run_realtime` — the loop on absolute deadlines with overrun accounting, the
  :class:`OverrunPolicy` current cut, Ctrl-C → 0 A first, and timing statistics
  (:class:`RigRun`, ``timing.json``; :func:`lateness_parts` splits each sample's lateness
  into the parts :data:`LATENESS_PARTS` name);
* :class:`SerialRig` — a microcontroller running the rig firmware (``templates/rig``) over a
  serial port (pyserial), protocol version :data:`PROTOCOL_VERSION` (framing, CRC-16,
  sequence numbers, heartbeat, timeouts that cut the current); :class:`FirmwareController` —
  the generated controller running in that firmware, as a controller;
* :func:`build_host_firmware`, :class:`HostFirmware` (the firmware on this computer over a
  pty, its drive and sensor served by a simulated wire), :func:`build_qemu_firmware`,
  :class:`QemuFirmware` (the Cortex-M4F firmware under QEMU) and :func:`run_hil` (the
  firmware loop against the Python loop).

The commands ``smampc run``, ``smampc identify`` and ``smampc hil`` are built on these:
:func:`run_main`, :func:`identify_log_main`, :func:`identify_rig_main` and :func:`hil_main`
are their entry functions (they return the exit code), :data:`CONTROLLER_CHOICES` and
:data:`REFERENCE_CHOICES` the values ``--controller`` and ``--reference`` name.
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
from smampc.rig._cli import (
    CONTROLLER_CHOICES,
    REFERENCE_CHOICES,
    identify_log_main,
    identify_rig_main,
    run_main,
)
from smampc.rig._firmware import (
    HostFirmware,
    QemuFirmware,
    build_host_firmware,
    build_qemu_firmware,
)
from smampc.rig._hil import HilReport, hil_main, run_hil
from smampc.rig._loop import (
    LATENESS_PARTS,
    OverrunPolicy,
    RigRun,
    lateness_parts,
    run_realtime,
    timing_stats,
)
from smampc.rig._protocol import PROTOCOL_VERSION
from smampc.rig._serial import FirmwareController, Link, SerialRig
from smampc.rig._simulated import SimulatedRig

__all__ = [
    "CONTROLLER_CHOICES",
    "LATENESS_PARTS",
    "PROTOCOL_VERSION",
    "REFERENCE_CHOICES",
    "Clock",
    "FirmwareController",
    "HilReport",
    "HostFirmware",
    "Link",
    "MonotonicClock",
    "OverrunPolicy",
    "QemuFirmware",
    "Rig",
    "RigError",
    "RigRun",
    "RigSample",
    "RigTimeout",
    "SerialRig",
    "SimulatedRig",
    "VirtualClock",
    "build_host_firmware",
    "build_qemu_firmware",
    "hil_main",
    "identify_log_main",
    "identify_rig_main",
    "lateness_parts",
    "run_hil",
    "run_main",
    "run_realtime",
    "timing_stats",
]
