"""The smampc rig protocol, version 1 (the host side of ``templates/rig/rig_protocol.h``).

Frame (multi-byte fields little-endian)::

    0xA5 0x5A | version | type | seq | len | payload[len] | crc16 (LE)

``crc16`` is CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF, no reflection, no
final XOR; ``crc16(b"123456789") == 0x29B1``) over version, type, seq, len and the payload;
``len ≤ 200``. Each request carries the host's sequence number (+1 per request, mod 256);
every reply carries the number of the request it answers in its own ``seq`` field (and
MEASUREMENT, CONTROL, HEARTBEAT_ACK, BYE_ACK and ERROR repeat it as their first payload
byte), so a stale or reordered reply is recognised and dropped; the device counts the gaps
in the request sequence (lost frames).

Messages (requests → replies):

=============  ====  ======================================================================
HELLO          0x01  → HELLO_ACK 0x81: version u8, role u8 (1 I/O, 2 controller), nw u16,
                     link timeout ms u32, ADC bits u16, modes u8 (bit 0 current, bit 1 PWM),
                     pad u8, i_max f64 (A), name char[16], Ts µs u32
COMMAND        0x02  mode u8 (0 current A, 1 PWM duty 0…1), value f64 → MEASUREMENT
READ           0x05  → MEASUREMENT 0x82: ack u8, flags u8 (ADC, mm, resistance valid; link
                     cut; clamped), ADC code u16, device time µs u32, y mm f64, R Ω f64,
                     applied current A f64
SAMPLE         0x03  y mm f64, n u8, w[n] f64 → CONTROL 0x83: ack u8, status u8, device time
                     µs u32, compute µs u32, u A f64, cut u8 (controller firmware)
HEARTBEAT      0x04  → HEARTBEAT_ACK 0x84: ack u8, flags u8, device time µs u32, CRC errors
                     u32, lost requests u32, frames received u32
BYE            0x06  → BYE_ACK 0x86 (ack); the device cuts the current and stops
(any)                → ERROR 0x7F: ack u8, code u8 (2 version, 3 type, 4 length, 5 value)
=============  ====  ======================================================================
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

__all__ = [
    "MAX_PAYLOAD",
    "PROTOCOL_VERSION",
    "Frame",
    "FrameParser",
    "Msg",
    "crc16",
    "decode_control",
    "decode_heartbeat_ack",
    "decode_hello_ack",
    "decode_measurement",
    "encode_command",
    "encode_frame",
    "encode_sample",
]

PROTOCOL_VERSION = 1
SYNC = b"\xa5\x5a"
MAX_PAYLOAD = 200
HEADER = 6


class Msg:
    """Message type codes."""

    HELLO = 0x01
    COMMAND = 0x02
    SAMPLE = 0x03
    HEARTBEAT = 0x04
    READ = 0x05
    BYE = 0x06
    HELLO_ACK = 0x81
    MEASUREMENT = 0x82
    CONTROL = 0x83
    HEARTBEAT_ACK = 0x84
    BYE_ACK = 0x86
    ERROR = 0x7F


#: MEASUREMENT flag bits.
MF_ADC, MF_MM, MF_RESISTANCE, MF_CUT, MF_CLAMPED = 0x01, 0x02, 0x04, 0x08, 0x10
MODE_CURRENT, MODE_PWM = 0, 1
ROLE_IO, ROLE_CONTROLLER = 1, 2
ERROR_CODES = {2: "protocol version", 3: "unknown message type", 4: "payload length",
               5: "value out of range"}


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data``.

    Parameters
    ----------
    data : bytes
        The bytes covered (a frame's version, type, seq, length and payload).

    Returns
    -------
    int
        The checksum, 0…0xFFFF.
    """
    crc = 0xFFFF
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


@dataclass(frozen=True)
class Frame:
    """A decoded frame: ``type``, ``seq`` and ``payload``."""

    type: int
    seq: int
    payload: bytes


def encode_frame(type_: int, seq: int, payload: bytes = b"") -> bytes:
    """The bytes of one frame.

    Parameters
    ----------
    type_ : int
        Message type (:class:`Msg`), 0…255.
    seq : int
        Sequence number, 0…255.
    payload : bytes
        At most :data:`MAX_PAYLOAD` bytes.

    Returns
    -------
    bytes
        Sync bytes, header, payload and CRC-16.

    Raises
    ------
    ValueError
        Payload longer than 200 bytes, or type/seq outside 0…255.
    """
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload has {len(payload)} bytes; at most {MAX_PAYLOAD} allowed")
    if not (0 <= type_ <= 255 and 0 <= seq <= 255):
        raise ValueError(f"type={type_}, seq={seq}: both must be in 0…255")
    body = bytes((PROTOCOL_VERSION, type_, seq, len(payload))) + payload
    return SYNC + body + struct.pack("<H", crc16(body))


class FrameParser:
    """Byte-stream → frames; resynchronises on the sync bytes after garbage or a bad CRC.

    Attributes
    ----------
    crc_errors, bad_version, oversize : int
        Frames dropped for each reason.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.bad_version = 0
        self.oversize = 0

    def feed(self, data: bytes) -> list[Frame]:
        """Append received bytes; return the complete valid frames among them, in order.

        Parameters
        ----------
        data : bytes
            Bytes as they arrived (any split of the stream).

        Returns
        -------
        list of Frame
            The frames completed by ``data`` (a partial frame waits for more bytes).
        """
        self._buf += data
        out: list[Frame] = []
        buf = self._buf
        while True:
            i = buf.find(SYNC)
            if i < 0:
                # keep a trailing first sync byte; drop the rest
                del buf[: len(buf) - 1 if buf.endswith(SYNC[:1]) else len(buf)]
                break
            del buf[:i]
            if len(buf) < HEADER:
                break
            if buf[2] != PROTOCOL_VERSION:
                self.bad_version += 1
                del buf[:2]
                continue
            n = buf[5]
            if n > MAX_PAYLOAD:
                self.oversize += 1
                del buf[:2]
                continue
            if len(buf) < HEADER + n + 2:
                break
            body = bytes(buf[2 : HEADER + n])
            (got,) = struct.unpack_from("<H", buf, HEADER + n)
            if crc16(body) != got:
                self.crc_errors += 1
                del buf[:2]  # resynchronise after the bad frame's sync bytes
                continue
            out.append(Frame(buf[3], buf[4], bytes(buf[HEADER : HEADER + n])))
            del buf[: HEADER + n + 2]
        return out


def encode_command(value: float, mode: int = MODE_CURRENT) -> bytes:
    """COMMAND payload: mode and value (A or duty).

    Parameters
    ----------
    value : float
        A (current mode) or the PWM duty, 0…1.
    mode : int
        :data:`MODE_CURRENT` or :data:`MODE_PWM`.

    Returns
    -------
    bytes
        The payload.

    Raises
    ------
    ValueError
        If ``mode`` is neither.
    """
    if mode not in (MODE_CURRENT, MODE_PWM):
        raise ValueError(f"mode={mode!r} must be 0 (current) or 1 (PWM duty)")
    return struct.pack("<Bd", mode, float(value))


def encode_sample(y: float, w: Any) -> bytes:
    """SAMPLE payload: measurement (mm) and the reference preview (mm).

    Parameters
    ----------
    y : float
        Measurement, mm.
    w : iterable of float
        Reference preview, mm.

    Returns
    -------
    bytes
        The payload.

    Raises
    ------
    ValueError
        If the preview does not fit into one frame.
    """
    ws = [float(v) for v in w]
    if len(ws) > (MAX_PAYLOAD - 9) // 8:
        raise ValueError(f"preview of {len(ws)} values; at most {(MAX_PAYLOAD - 9) // 8}")
    return struct.pack(f"<dB{len(ws)}d", float(y), len(ws), *ws)


def decode_hello_ack(p: bytes) -> dict[str, Any]:
    """HELLO_ACK payload → dict.

    Parameters
    ----------
    p : bytes
        The payload of a HELLO_ACK frame (40 bytes).

    Returns
    -------
    dict
        ``version``, ``role``, ``nw``, ``timeout_ms``, ``adc_bits``, ``modes``, ``i_max``
        (A), ``name``, ``dt_us`` (µs).

    Raises
    ------
    ValueError
        If ``p`` is not 40 bytes long.
    """
    if len(p) != 40:
        raise ValueError(f"HELLO_ACK payload has {len(p)} bytes; 40 expected")
    ver, role, nw, timeout_ms, adc_bits, modes, _, i_max, name, dt_us = struct.unpack(
        "<BBHIHBBd16sI", p)
    return {"version": ver, "role": role, "nw": nw, "timeout_ms": timeout_ms,
            "adc_bits": adc_bits, "modes": modes, "i_max": i_max,
            "name": name.split(b"\0", 1)[0].decode("ascii", "replace"), "dt_us": dt_us}


def decode_measurement(p: bytes) -> dict[str, Any]:
    """MEASUREMENT payload → dict.

    Parameters
    ----------
    p : bytes
        The payload of a MEASUREMENT frame (32 bytes).

    Returns
    -------
    dict
        ``ack``, ``flags``, ``adc``, ``t_us`` (µs), ``y`` (mm), ``ohm`` (Ω), ``applied``
        (A), ``cut``, ``clamped``; fields whose flag is clear are NaN/None.

    Raises
    ------
    ValueError
        If ``p`` is not 32 bytes long.
    """
    if len(p) != 32:
        raise ValueError(f"MEASUREMENT payload has {len(p)} bytes; 32 expected")
    ack, flags, adc, t_us, y, ohm, applied = struct.unpack("<BBHIddd", p)
    return {"ack": ack, "flags": flags, "adc": adc if flags & MF_ADC else None, "t_us": t_us,
            "y": y if flags & MF_MM else math.nan,
            "ohm": ohm if flags & MF_RESISTANCE else math.nan, "applied": applied,
            "cut": bool(flags & MF_CUT), "clamped": bool(flags & MF_CLAMPED)}


def decode_control(p: bytes) -> dict[str, Any]:
    """CONTROL payload → dict.

    Parameters
    ----------
    p : bytes
        The payload of a CONTROL frame (19 bytes).

    Returns
    -------
    dict
        ``ack``, ``status``, ``t_us`` and ``compute_us`` (µs), ``u`` (A), ``cut``.

    Raises
    ------
    ValueError
        If ``p`` is not 19 bytes long.
    """
    if len(p) != 19:
        raise ValueError(f"CONTROL payload has {len(p)} bytes; 19 expected")
    ack, status, t_us, compute_us, u, cut = struct.unpack("<BBIIdB", p)
    return {"ack": ack, "status": status, "t_us": t_us, "compute_us": compute_us, "u": u,
            "cut": bool(cut)}


def decode_heartbeat_ack(p: bytes) -> dict[str, Any]:
    """HEARTBEAT_ACK payload → dict.

    Parameters
    ----------
    p : bytes
        The payload of a HEARTBEAT_ACK frame (18 bytes).

    Returns
    -------
    dict
        ``ack``, ``flags``, ``t_us`` (µs), ``crc_errors``, ``lost``, ``frames``.

    Raises
    ------
    ValueError
        If ``p`` is not 18 bytes long.
    """
    if len(p) != 18:
        raise ValueError(f"HEARTBEAT_ACK payload has {len(p)} bytes; 18 expected")
    ack, flags, t_us, crc_errors, lost, frames = struct.unpack("<BBIIII", p)
    return {"ack": ack, "flags": flags, "t_us": t_us, "crc_errors": crc_errors, "lost": lost,
            "frames": frames}
