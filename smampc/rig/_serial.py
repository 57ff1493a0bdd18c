"""``SerialRig`` (a microcontroller running the rig firmware over a serial link) and
``FirmwareController`` (the generated controller running in the firmware, for HIL).

Both talk the protocol of :mod:`smampc.rig._protocol` through a :class:`Link`: a pyserial port
(a device path, or a pyserial URL such as ``socket://127.0.0.1:4000``) or any object with
``read(n)``, ``write(data)``, a settable ``timeout`` (s) and ``close()``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from smampc._lib.validation import check_range
from smampc.rig import _protocol as P
from smampc.rig._base import Clock, MonotonicClock, RigError, RigSample, RigTimeout

__all__ = ["FirmwareController", "Link", "SerialRig", "open_port"]


def open_port(port: str, *, baudrate: int = 115200, timeout: float = 0.5) -> Any:
    """Open ``port`` with pyserial (``serial.serial_for_url``: paths and URLs).

    Parameters
    ----------
    port : str
        A device path (``/dev/ttyACM0``) or a pyserial URL (``socket://host:port``).
    baudrate : int
        Bits per second.
    timeout : float
        Read timeout, s.

    Returns
    -------
    serial.Serial
        The open port.

    Raises
    ------
    RigError
        pyserial is missing (``pip install smampc[rig]``) or the port cannot be opened.
    """
    try:
        import serial
    except ImportError as exc:  # pragma: no cover - the rig extra is installed in CI
        raise RigError("the serial rig needs pyserial: pip install 'smampc[rig]'") from exc
    try:
        return serial.serial_for_url(port, baudrate=baudrate, timeout=timeout)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise RigError(f"cannot open serial port {port!r}: {exc}") from exc


class Link:
    """Requests and replies over a byte transport: sequence numbers, timeouts, statistics.

    Parameters
    ----------
    transport : object
        ``read(n) -> bytes`` (returns what arrived within ``transport.timeout``),
        ``write(bytes)``, ``timeout`` attribute, ``close()``.
    name : str
        For messages.

    Attributes
    ----------
    stale : int
        Replies dropped because their ack did not match the pending request (late replies to
        an earlier, timed-out request, or reordered ones).
    rtt : list of float
        Round-trip time of every completed request, s.
    """

    def __init__(self, transport: Any, *, name: str = "link") -> None:
        self.t = transport
        self.name = name
        self.parser = P.FrameParser()
        self._seq = 0
        self.stale = 0
        self.requests = 0
        self.rtt: list[float] = []
        self._timeout: float | None = None

    def send(self, type_: int, payload: bytes = b"") -> int:
        """Send a request (no reply awaited).

        Parameters
        ----------
        type_ : int
            Message type (a protocol ``Msg`` code).
        payload : bytes
            The request's payload.

        Returns
        -------
        int
            Its sequence number (0…255).

        Raises
        ------
        RigError
            If the link is closed.
        """
        seq = self._seq
        self._seq = (seq + 1) & 0xFF
        try:
            self.t.write(P.encode_frame(type_, seq, payload))
        except OSError as exc:
            raise RigError(f"{self.name}: the link closed ({exc})") from exc
        self.requests += 1
        return seq

    def request(self, type_: int, payload: bytes, reply: int, timeout: float) -> P.Frame:
        """Send a request and wait for the reply of type ``reply`` that acknowledges it.

        Parameters
        ----------
        type_ : int
            Request message type.
        payload : bytes
            The request's payload.
        reply : int
            The expected reply's message type.
        timeout : float
            s.

        Returns
        -------
        Frame
            The reply (its ``seq`` acknowledges the request).

        Raises
        ------
        RigTimeout
            No matching reply within ``timeout`` s.
        RigError
            The device answered with an ERROR frame.
        """
        t0 = time.perf_counter()
        seq = self.send(type_, payload)
        deadline = t0 + timeout
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                raise RigTimeout(f"{self.name}: no reply to message 0x{type_:02x} (seq {seq}) "
                                 f"within {timeout:g} s")
            data = self._read_some(min(timeout, 0.05))
            for f in self.parser.feed(data) if data else ():
                ack = f.seq
                if f.type == P.Msg.ERROR and ack == seq:
                    code = f.payload[1] if len(f.payload) > 1 else -1
                    raise RigError(f"{self.name}: the device refused message 0x{type_:02x}: "
                                   f"{P.ERROR_CODES.get(code, code)}")
                if f.type == reply and ack == seq:
                    self.rtt.append(time.perf_counter() - t0)
                    return f
                self.stale += 1

    def _read_some(self, wait: float) -> bytes:
        """What arrives within ``wait`` s: the first byte, then whatever is already there."""
        if self._timeout != wait:  # pyserial reconfigures the port on every change
            self.t.timeout = wait
            self._timeout = wait
        try:
            data = bytes(self.t.read(1))
            waiting = getattr(self.t, "in_waiting", 0) if data else 0
            if waiting:
                data += bytes(self.t.read(waiting))
        except OSError as exc:  # pyserial's SerialException is an OSError
            raise RigError(f"{self.name}: the link closed ({exc})") from exc
        return data

    def close(self) -> None:
        """Close the transport."""
        self.t.close()


def _hello(link: Link, timeout: float, role: int, port: str) -> dict[str, Any]:
    try:
        f = link.request(P.Msg.HELLO, b"", P.Msg.HELLO_ACK, timeout)
    except RigTimeout as exc:
        raise RigError(
            f"no smampc rig firmware answered on {port!r} within {timeout:g} s (wrong device, "
            "wrong baud rate, or the firmware is not running)") from exc
    info = P.decode_hello_ack(f.payload)
    if info["version"] != P.PROTOCOL_VERSION:
        raise RigError(f"the device on {port!r} speaks protocol version {info['version']}; "
                       f"this smampc speaks {P.PROTOCOL_VERSION}")
    if info["role"] != role:
        want = {P.ROLE_IO: "I/O", P.ROLE_CONTROLLER: "controller"}[role]
        raise RigError(f"the device on {port!r} runs the {info['name']!r} firmware (role "
                       f"{info['role']}); the {want} firmware is needed here")
    return info


def _bye(link: Link, timeout: float) -> None:
    try:
        link.request(P.Msg.BYE, b"", P.Msg.BYE_ACK, timeout)
    except RigTimeout:
        raise
    except RigError as exc:
        if "link closed" not in str(exc):
            raise


class SerialRig:
    """A microcontroller running the I/O rig firmware (``templates/rig``), as a :class:`Rig`.

    ``read()`` sends READ and returns the MEASUREMENT; ``write(u)`` sends COMMAND (current in
    A, or with ``mode="pwm"`` the duty ``u / i_max``) and checks its acknowledgement. A reply
    missing for ``timeout`` s raises :class:`RigTimeout` after a best-effort 0 A command; the
    firmware's own link watchdog cuts the current when the host falls silent (its timeout is
    in :attr:`info`).

    Parameters
    ----------
    port : str or object
        A pyserial port name or URL, or an open transport.
    baudrate : int
        Bits per second.
    timeout : float
        Reply timeout, s.
    mode : {"current", "pwm"}
        Command the current (A) or the PWM duty ``u / i_max``.
    clock : Clock, optional
        Default :class:`MonotonicClock`.

    Raises
    ------
    RigError
        The port cannot be opened, nothing answers, or the device is not the I/O firmware of
        this protocol version.
    """

    def __init__(self, port: Any, *, baudrate: int = 115200, timeout: float = 0.5,
                 mode: str = "current", clock: Clock | None = None) -> None:
        self.timeout = check_range("timeout", timeout, 0.0, 60.0, lo_open=True)
        if mode not in ("current", "pwm"):
            raise ValueError(f"mode={mode!r} is outside the allowed set {{'current', 'pwm'}}")
        self.mode = mode
        self.port = port if isinstance(port, str) else repr(port)
        transport = open_port(port, baudrate=baudrate, timeout=timeout) if isinstance(
            port, str) else port
        self.link = Link(transport, name=f"serial rig {self.port}")
        try:
            self.info = _hello(self.link, self.timeout, P.ROLE_IO, self.port)
        except RigError:
            self.link.close()
            raise
        self.i_max = float(self.info["i_max"])
        self.clock: Clock = MonotonicClock() if clock is None else clock
        self.cuts = 0
        self._closed = False
        self.last_applied = math.nan

    def start(self) -> None:
        """Check the link (HEARTBEAT) and start at 0 A."""
        self.heartbeat()
        self.write(0.0)

    def heartbeat(self) -> dict[str, Any]:
        """The device's link counters (HEARTBEAT).

        Returns
        -------
        dict
            ``crc_errors``, ``lost`` requests, ``frames``, ``t_us`` (µs, device clock),
            ``ack``, ``flags``.

        Raises
        ------
        RigTimeout
            No reply within the timeout.
        """
        f = self.link.request(P.Msg.HEARTBEAT, b"", P.Msg.HEARTBEAT_ACK, self.timeout)
        return P.decode_heartbeat_ack(f.payload)

    def _measurement(self, f: P.Frame, t: float) -> RigSample:
        m = P.decode_measurement(f.payload)
        self.cuts += int(m["cut"])
        self.last_applied = float(m["applied"])
        return RigSample(time=t, measured=float(m["y"]), adc_code=m["adc"],
                         resistance=float(m["ohm"]), current=float(m["applied"]))

    def _cut_and_raise(self, exc: RigTimeout) -> None:
        try:
            self.link.send(P.Msg.COMMAND, P.encode_command(0.0))
        except RigError:
            pass
        raise exc

    def read(self) -> RigSample:
        """READ → the latest measurement.

        Returns
        -------
        RigSample
            Position (mm), ADC code, resistance (Ω), applied current (A); ``time``: when the
            reply arrived.

        Raises
        ------
        RigTimeout
            No reply within the timeout (a 0 A command is sent first, best effort).
        """
        try:
            f = self.link.request(P.Msg.READ, b"", P.Msg.MEASUREMENT, self.timeout)
        except RigTimeout as exc:
            self._cut_and_raise(exc)
        return self._measurement(f, self.clock.now())

    def write(self, current: float) -> float:
        """COMMAND a current.

        Parameters
        ----------
        current : float
            A; clamped into ``[0, i_max]``, non-finite → 0.

        Returns
        -------
        float
            When it was sent, s on :attr:`clock`.

        Raises
        ------
        RigTimeout
            No acknowledgement within the timeout (a 0 A command is sent, best effort).
        """
        u = float(current)
        u = min(max(u, 0.0), self.i_max) if math.isfinite(u) else 0.0
        if self.mode == "pwm":
            payload = P.encode_command(u / self.i_max, P.MODE_PWM)
        else:
            payload = P.encode_command(u, P.MODE_CURRENT)
        t = self.clock.now()
        try:
            f = self.link.request(P.Msg.COMMAND, payload, P.Msg.MEASUREMENT, self.timeout)
        except RigTimeout as exc:
            self._cut_and_raise(exc)
        self._measurement(f, t)
        return t

    def bye(self) -> None:
        """Ask the firmware to cut the current and stop (host builds exit; a link that
        closes right after the request counts as acknowledged)."""
        _bye(self.link, self.timeout)

    def close(self) -> None:
        """0 A (best effort), then close the port."""
        if self._closed:
            return
        self._closed = True
        try:
            self.link.request(P.Msg.COMMAND, P.encode_command(0.0), P.Msg.MEASUREMENT,
                              self.timeout)
        except (RigError, OSError):
            pass
        self.link.close()

    def describe(self) -> dict[str, Any]:
        """Metadata for the log.

        Returns
        -------
        dict
            ``rig``, the firmware's HELLO information, ``stale_replies``, ``cuts_reported``.
        """
        return {"rig": f"serial:{self.port}", "firmware": self.info,
                "stale_replies": self.link.stale, "cuts_reported": self.cuts}


class FirmwareController:
    """The controller running in the firmware (``-DRIG_WITH_CONTROLLER``), as a controller.

    ``step(y, w)`` sends SAMPLE and returns the CONTROL's command, so the harnesses
    (:func:`smampc.rig.run_realtime`, :func:`smampc.sim.simulate_closed_loop`) close the loop
    through the serial link. The firmware's controller starts from its generated initial
    state when the firmware boots; it cannot be reset over the link, so :meth:`reset` is
    accepted only before the first step.

    Parameters
    ----------
    transport : object
        The link's byte transport (an open pyserial port or ``socket://`` connection).
    timeout : float
        Reply timeout, s, in (0, 600].
    name : str
        For messages.

    Raises
    ------
    RigError
        Nothing answers, or the device is not the controller firmware of this protocol
        version.

    Attributes
    ----------
    compute_us : list of int
        The device's own step time per sample, µs (its clock).
    """

    def __init__(self, transport: Any, *, timeout: float = 10.0, name: str = "firmware") -> None:
        self.timeout = check_range("timeout", timeout, 0.0, 600.0, lo_open=True)
        self.link = Link(transport, name=name)
        self.info_hello = _hello(self.link, self.timeout, P.ROLE_CONTROLLER, name)
        self.nw = int(self.info_hello["nw"])
        self.horizon = max(self.nw - 1, 0)
        self.compute_us: list[int] = []
        self.status: list[int] = []
        self._stepped = False
        self.info: dict[str, float] = {}

    def reset(self) -> None:
        """No-op before the first step (the firmware has just booted)."""
        if self._stepped:
            raise RigError("the firmware's controller can only be reset by restarting it")

    def step(self, y: float, w_future: Any) -> float:
        """One sample on the device.

        Parameters
        ----------
        y : float
            Measurement, mm.
        w_future : array_like, shape (NW,)
            Reference preview, mm.

        Returns
        -------
        float
            The device's command, A.

        Raises
        ------
        ValueError
            If ``w_future`` does not have NW values.
        RigTimeout
            No CONTROL reply within the timeout.
        """
        w = np.asarray(w_future, dtype=float)
        if w.shape != (self.nw,):
            raise ValueError(f"w_future has shape {w.shape}; the firmware needs ({self.nw},)")
        f = self.link.request(P.Msg.SAMPLE, P.encode_sample(y, w), P.Msg.CONTROL, self.timeout)
        c = P.decode_control(f.payload)
        self._stepped = True
        self.compute_us.append(int(c["compute_us"]))
        self.status.append(int(c["status"]))
        self.info = {"fw_status": float(c["status"]), "fw_compute_us": float(c["compute_us"])}
        return float(c["u"])

    def heartbeat(self) -> dict[str, Any]:
        """The device's link counters (HEARTBEAT).

        Returns
        -------
        dict
            ``crc_errors``, ``lost``, ``frames``, ``t_us`` (µs, device clock), ``ack``,
            ``flags``.

        Raises
        ------
        RigTimeout
            No reply within the timeout.
        """
        f = self.link.request(P.Msg.HEARTBEAT, b"", P.Msg.HEARTBEAT_ACK, self.timeout)
        return P.decode_heartbeat_ack(f.payload)

    def bye(self) -> None:
        """Stop the firmware (it cuts the current; QEMU and host builds exit)."""
        _bye(self.link, self.timeout)

    def close(self) -> None:
        """Close the link."""
        self.link.close()
