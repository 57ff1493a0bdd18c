"""The rig protocol: framing and CRC (Python and C agree), corrupted, lost, reordered and stale
frames, timeouts that cut the current, clean errors on a missing or wrong device, and the
host-built firmware in the loop over a pty."""

from __future__ import annotations

import math
import os
import pty
import time
import tty

import numpy as np
import pytest

from smampc.rig import Link, RigError, RigTimeout, SerialRig, SimulatedRig, run_realtime
from smampc.rig import _protocol as P
from smampc.sim import Step
from tests.conftest import require_tool

pytest.importorskip("serial")


# ============================================================================ framing (Python)
def test_crc16_ccitt_false_check_value():
    assert P.crc16(b"123456789") == 0x29B1  # the catalogued check value of CRC-16/CCITT-FALSE
    assert P.crc16(b"") == 0xFFFF


def test_frames_round_trip_through_garbage(rng):
    frames = [(P.Msg.COMMAND, k, P.encode_command(0.1 * k)) for k in range(5)]
    stream = b""
    for t, s, p in frames:
        stream += bytes(rng.integers(0, 256, 7, dtype=np.uint8)).replace(b"\xa5", b"\x00")
        stream += P.encode_frame(t, s, p)
    parser = P.FrameParser()
    got = []
    for i in range(0, len(stream), 3):  # arbitrary chunking
        got += parser.feed(stream[i : i + 3])
    assert [(f.type, f.seq, f.payload) for f in got] == frames
    assert parser.crc_errors == 0


def test_every_single_bit_error_is_detected():
    frame = P.encode_frame(P.Msg.SAMPLE, 9, P.encode_sample(2.5, [1.0, 2.0]))
    for bit in range(8 * 2, 8 * len(frame)):  # every bit after the sync bytes
        bad = bytearray(frame)
        bad[bit // 8] ^= 1 << (bit % 8)
        parser = P.FrameParser()
        assert parser.feed(bytes(bad)) == [], f"bit {bit} flipped went undetected"
    # after a corrupted frame the parser resynchronises on the next good one
    parser = P.FrameParser()
    bad = bytearray(frame)
    bad[10] ^= 0x40
    good = P.encode_frame(P.Msg.READ, 10)
    out = parser.feed(bytes(bad) + good)
    assert [(f.type, f.seq) for f in out] == [(P.Msg.READ, 10)]
    assert parser.crc_errors == 1


def test_wrong_version_and_oversize_are_dropped():
    frame = bytearray(P.encode_frame(P.Msg.READ, 1))
    frame[2] = 2  # version 2
    parser = P.FrameParser()
    assert parser.feed(bytes(frame)) == [] and parser.bad_version == 1
    with pytest.raises(ValueError, match="payload has 201 bytes"):
        P.encode_frame(P.Msg.SAMPLE, 0, bytes(201))


class ScriptedDevice:
    """A byte transport whose replies are scripted frames (stale, reordered, lost)."""

    def __init__(self, replies):
        self.replies = list(replies)  # per request: bytes to return
        self.timeout = 0.05
        self.sent = []
        self.pending = b""

    def write(self, data):
        self.sent.append(data)
        if self.replies:
            self.pending += self.replies.pop(0)

    def read(self, n):
        if not self.pending:
            time.sleep(self.timeout)
            return b""
        out, self.pending = self.pending[:n], self.pending[n:]
        return out

    def close(self):
        pass


def _meas(seq, y):
    payload = P.struct.pack("<BBHIddd", seq, P.MF_MM, 0, 0, y, math.nan, 0.0)
    return P.encode_frame(P.Msg.MEASUREMENT, seq, payload)


def test_stale_and_reordered_replies_are_dropped_and_a_lost_reply_times_out():
    # request 0: a stale reply (seq 7) first, then the right one; request 1: no reply (lost);
    # request 2: the late reply to request 1 arrives before its own
    dev = ScriptedDevice([_meas(7, 1.0) + _meas(0, 2.0), b"", _meas(1, 3.0) + _meas(2, 4.0)])
    link = Link(dev)
    f = link.request(P.Msg.READ, b"", P.Msg.MEASUREMENT, 0.5)
    assert P.decode_measurement(f.payload)["y"] == 2.0 and link.stale == 1
    with pytest.raises(RigTimeout, match="seq 1"):
        link.request(P.Msg.READ, b"", P.Msg.MEASUREMENT, 0.2)
    f = link.request(P.Msg.READ, b"", P.Msg.MEASUREMENT, 0.5)
    assert P.decode_measurement(f.payload)["y"] == 4.0 and link.stale == 2


def test_missing_port_and_silent_device_give_clean_errors(tmp_path):
    with pytest.raises(RigError, match="cannot open serial port"):
        SerialRig(str(tmp_path / "no_such_tty"))
    master, slave = pty.openpty()  # a tty with nothing behind it
    try:
        tty.setraw(slave)
        with pytest.raises(RigError, match="no smampc rig firmware answered"):
            SerialRig(os.ttyname(slave), timeout=0.3)
    finally:
        os.close(master)
        os.close(slave)


# ============================================================================ host firmware
@pytest.fixture(scope="module")
def io_firmware(tmp_path_factory):
    require_tool("gcc")
    from smampc.rig import build_host_firmware

    return build_host_firmware(tmp_path_factory.mktemp("rig_fw"), link_timeout_ms=200)


def test_c_and_python_framing_agree(io_firmware):
    from smampc.rig import HostFirmware

    with HostFirmware(io_firmware) as fw:
        rig = SerialRig(fw.port, timeout=2.0)
        try:
            assert rig.info["role"] == P.ROLE_IO and rig.info["version"] == 1
            assert rig.info["timeout_ms"] == 200 and rig.info["name"] == "smampc-io"
            # corrupted, wrong-version and garbage bytes first: counted, nothing answered
            bad = bytearray(P.encode_frame(P.Msg.READ, 200))
            bad[6] ^= 0xFF
            rig.link.t.write(bytes(bad) + b"\x00\xa5\x13garbage")
            hb = rig.heartbeat()
            assert hb["crc_errors"] == 1
            # lost requests: skip 3 sequence numbers
            rig.link._seq = (rig.link._seq + 3) & 0xFF
            assert rig.heartbeat()["lost"] == 3
        finally:
            rig.bye()
            rig.close()


def test_pty_loop_with_the_io_firmware_and_the_simulated_wire(io_firmware):
    from smampc.experiments import StartFromHold  # noqa: F401  (controllers in the CLI test)
    from smampc.rig import HostFirmware
    from tests.test_rig_loop import PController

    wire = SimulatedRig(seed=2, initial_current=0.0)
    with HostFirmware(io_firmware, wire=wire) as fw:
        rig = SerialRig(fw.port, timeout=1.0)
        try:
            run = run_realtime(PController(), rig, Step(final=2.0, time=0.2), dt=0.05,
                               n_steps=30)
        finally:
            rig.bye()
            rig.close()
        drive = np.array(fw.drive_log)
    r = run.result
    assert r.time.size == 30 and np.all(np.isfinite(r.measured))
    # what the firmware applied is what the loop wrote (over the serial link, as f64)
    applied = drive[1:, 1]  # after the firmware's own 0 A at boot
    written = r.current
    assert np.all(np.isin(written[written > 0], applied))
    assert np.all(r.diagnostics["adc_code"] >= 0)
    assert math.isfinite(run.stats["period_s"]["p50"])


def test_silent_link_cuts_the_current_in_the_firmware(io_firmware):
    from smampc.rig import HostFirmware

    wire = SimulatedRig(seed=0)
    with HostFirmware(io_firmware, wire=wire) as fw:
        rig = SerialRig(fw.port, timeout=1.0)
        try:
            rig.start()
            rig.write(0.3)
            assert wire.current == 0.3
            t_cmd = fw.drive_log[-1][0]
            time.sleep(0.6)  # > 200 ms of silence
            assert wire.current == 0.0
            t_cut = fw.drive_log[-1][0]
            assert 0.15 <= t_cut - t_cmd <= 0.5
            s = rig.read()
            assert s.current == 0.0 and rig.cuts == 1  # the cut is reported once
            rig.read()
            assert rig.cuts == 1
        finally:
            rig.bye()
            rig.close()


def test_host_timeout_cuts_and_raises_when_the_firmware_dies(io_firmware):
    from smampc.rig import HostFirmware

    wire = SimulatedRig(seed=0)
    with HostFirmware(io_firmware, wire=wire) as fw:
        rig = SerialRig(fw.port, timeout=0.3)
        rig.start()
        rig.write(0.2)
        fw.proc.kill()
        fw.proc.wait()
        with pytest.raises(RigError):
            rig.read()
        rig.close()


def _hello_ack(seq, role=P.ROLE_IO, version=1):
    payload = P.struct.pack("<BBHIHBBd16sI", version, role, 0, 250, 12, 3, 0, 0.85,
                            b"scripted", 100000)
    return P.encode_frame(P.Msg.HELLO_ACK, seq, payload)


def test_serial_rig_timeout_sends_zero_current_and_raises():
    dev = ScriptedDevice([_hello_ack(0), b""])  # HELLO answered, READ lost
    rig = SerialRig(dev, timeout=0.2)
    assert rig.i_max == 0.85
    with pytest.raises(RigTimeout):
        rig.read()
    last = P.FrameParser().feed(dev.sent[-1])[0]
    assert last.type == P.Msg.COMMAND
    mode, value = P.struct.unpack("<Bd", last.payload)
    assert (mode, value) == (P.MODE_CURRENT, 0.0)


def test_wrong_firmware_or_version_is_refused():
    with pytest.raises(RigError, match="the I/O firmware is needed"):
        SerialRig(ScriptedDevice([_hello_ack(0, role=P.ROLE_CONTROLLER)]), timeout=0.2)
    # a reply frame of another protocol version never parses: the device looks silent
    frame = bytearray(_hello_ack(0))
    frame[2] = 2
    with pytest.raises(RigError, match="no smampc rig firmware answered"):
        SerialRig(ScriptedDevice([bytes(frame)]), timeout=0.2)
