"""The rig protocol: a measurement with a timestamp, a command, a clock; errors."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from smampc._lib.validation import check_range
from smampc.exceptions import RigError, RigTimeout

__all__ = [
    "Clock",
    "MonotonicClock",
    "Rig",
    "RigError",
    "RigSample",
    "RigTimeout",
    "VirtualClock",
]


@dataclass(frozen=True)
class RigSample:
    """One measurement read from a rig.

    Attributes
    ----------
    time : float
        When it was taken, s, on the rig's :class:`Clock`.
    measured : float
        Position, mm (any float: NaN for a conversion error; the controller validates it).
    adc_code : int or None
        The raw ADC code when the rig reports it.
    resistance : float
        Wire resistance, Ω (NaN when the rig does not measure it).
    current : float
        Current the drive applied over the interval that ended at this sample, A (NaN if not
        reported).
    truth : mapping of str to float
        The simulator's true state (``position`` mm, ``temperature`` °C, ``martensite``,
        ``power`` W) for the log only; empty for a real rig. The loop logs it; it never
        reaches a controller.
    """

    time: float
    measured: float
    adc_code: int | None = None
    resistance: float = math.nan
    current: float = math.nan
    truth: Mapping[str, float] = field(default_factory=dict)


@runtime_checkable
class Clock(Protocol):
    """A monotonic time source the loop schedules on (s)."""

    def now(self) -> float:
        """Current time (monotonic).

        Returns
        -------
        float
            s.
        """
        ...

    def sleep_until(self, t: float) -> None:
        """Return at (or just after) time ``t``; at once if ``t`` has passed.

        Parameters
        ----------
        t : float
            The deadline, s on :meth:`now`'s scale.
        """
        ...


class MonotonicClock:
    """Wall-clock time: ``time.perf_counter`` (CLOCK_MONOTONIC on Linux) and ``time.sleep``.

    :meth:`sleep_until` sleeps for the remaining time to an *absolute* deadline (re-measured
    after every wake-up, so an early wake-up sleeps again). With ``spin`` > 0 it sleeps until
    ``spin`` s before the deadline and then polls the clock up to it: the wake-up latency is
    then absorbed when it is shorter than ``spin``, at the cost of ``spin / Ts`` of a core.

    Parameters
    ----------
    spin : float
        s, in [0, 0.002]; the bounded spin before each deadline (0: none, sleep only).
    """

    name = "monotonic"

    def __init__(self, spin: float = 0.0) -> None:
        self.spin = check_range("spin", spin, 0.0, 0.002)

    def now(self) -> float:
        """``time.perf_counter()``.

        Returns
        -------
        float
            s.
        """
        return time.perf_counter()

    def sleep_until(self, t: float, spin: float | None = None) -> None:
        """Sleep until ``t``.

        Parameters
        ----------
        t : float
            The deadline, s on :meth:`now`'s scale.
        spin : float, optional
            s; the spin before ``t`` for this call (default :attr:`spin`).
        """
        wake = t - (self.spin if spin is None else spin)
        while True:
            remaining = wake - time.perf_counter()
            if remaining <= 0.0:
                break
            time.sleep(remaining)
        while time.perf_counter() < t:  # at most ``spin`` s
            pass


class VirtualClock:
    """Simulated time for lock-step runs: ``sleep_until`` jumps, :meth:`advance` lets a test
    spend time (e.g. an injected slow controller step).

    Parameters
    ----------
    start : float
        Initial time, s.
    """

    name = "virtual"

    def __init__(self, start: float = 0.0) -> None:
        self._t = check_range("start", start)

    def now(self) -> float:
        """The virtual time.

        Returns
        -------
        float
            s.
        """
        return self._t

    def sleep_until(self, t: float) -> None:
        """Jump to ``t`` if it is in the future.

        Parameters
        ----------
        t : float
            The deadline, s.
        """
        if t > self._t:
            self._t = float(t)

    def advance(self, seconds: float) -> None:
        """Spend virtual time (e.g. a slow controller step in a test).

        Parameters
        ----------
        seconds : float
            s, ≥ 0.
        """
        self._t += check_range("seconds", seconds, 0.0)


@runtime_checkable
class Rig(Protocol):
    """What the real-time loop needs from a rig (simulated, serial, …).

    Attributes
    ----------
    clock : Clock
        The time base of :attr:`RigSample.time` and of the loop's deadlines.
    i_max : float
        Largest current the drive accepts, A.

    ``start()`` begins a run (serial: handshake; simulator: the plant starts now);
    ``read()`` returns the latest measurement; ``write(current)`` sets the drive's current
    (A; the rig clamps it into ``[0, i_max]``) and returns the time it was written (s);
    ``close()`` cuts the current and releases the device (idempotent).
    """

    clock: Clock
    i_max: float

    def start(self) -> None:
        """Begin a run (serial: the handshake; simulator: the plant starts now)."""
        ...

    def read(self) -> RigSample:
        """The latest measurement.

        Returns
        -------
        RigSample
            Position (mm) and its timestamp on :attr:`clock`.
        """
        ...

    def write(self, current: float) -> float:
        """Set the drive's current.

        Parameters
        ----------
        current : float
            A; the rig clamps it into ``[0, i_max]``.

        Returns
        -------
        float
            When it was written, s on :attr:`clock`.
        """
        ...

    def close(self) -> None:
        """Cut the current and release the device (idempotent)."""
        ...
