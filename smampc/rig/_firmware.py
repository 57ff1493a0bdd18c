"""Build and run the rig firmware (``templates/rig``): on the host over a pty, and on QEMU's
Cortex-M4F (mps2-an386) with its UART on a TCP socket.

* :func:`build_host_firmware` — the I/O firmware, or with ``generated=DIR`` the firmware
  running the generated controller, compiled with the system C compiler;
* :class:`HostFirmware` — runs it on a new pty (``--pty``) and serves its drive and sensor
  from a :class:`~smampc.rig.SimulatedRig` over stdin/stdout (the "board");
* :func:`build_qemu_firmware` and :class:`QemuFirmware` — the controller firmware for the
  emulated Cortex-M4F; UART0 becomes a TCP server that :class:`~smampc.rig.FirmwareController`
  connects to with pyserial's ``socket://`` URL.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from smampc.codegen import STRICT_FLAGS, CompileError, find_compiler, library_dir, templates_dir
from smampc.rig._base import RigError

__all__ = [
    "HostFirmware",
    "QemuFirmware",
    "build_host_firmware",
    "build_qemu_firmware",
    "rig_sources_dir",
]


def rig_sources_dir() -> Path:
    """``templates/rig`` (located like the code generator's templates: ``SMAMPC_CODEGEN_DIR``).

    Returns
    -------
    Path
        The directory of the rig firmware's C sources.

    Raises
    ------
    RuntimeError
        If the sources are not there.
    """
    path = templates_dir() / "rig"
    if not (path / "rig_firmware.c").is_file():
        raise RuntimeError(f"the rig firmware sources were not found in {path}")
    return path


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CompileError(cmd, proc.stderr + proc.stdout)


def _defines(link_timeout_ms: int, dt: float | None) -> list[str]:
    out = [f"-DRIG_LINK_TIMEOUT_MS={int(link_timeout_ms)}u"]
    if dt is not None:
        out.append(f"-DRIG_DT_US={round(dt * 1e6)}u")
    return out


def build_host_firmware(build_dir: str | os.PathLike[str], *, generated: Any = None,
                        link_timeout_ms: int = 250, dt: float | None = None,
                        compiler: str | None = None) -> Path:
    """Compile the rig firmware for this computer (strict C99, ``-O2``).

    Parameters
    ----------
    build_dir : path
        Output directory.
    generated : path, optional
        A directory written by :func:`smampc.codegen.generate`: link its controller
        (``-DRIG_WITH_CONTROLLER``); default the I/O-only firmware.
    link_timeout_ms : int
        The firmware's link watchdog, ms.
    dt : float, optional
        Sample time reported in HELLO_ACK, s.

    Returns
    -------
    Path
        The executable (``rig_firmware_host [SERIAL_DEVICE | --pty]``).
    """
    src = rig_sources_dir()
    out = Path(build_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cc = find_compiler(compiler)
    exe = out / ("rig_firmware_ctrl" if generated is not None else "rig_firmware_io")
    files = [str(src / "rig_firmware.c"), str(src / "rig_protocol.c"),
             str(src / "rig_hal_posix.c")]
    flags = [*STRICT_FLAGS, "-O2", f"-I{src}", *_defines(link_timeout_ms, dt)]
    if generated is not None:
        gen = library_dir(generated)
        flags += ["-DRIG_WITH_CONTROLLER", f"-I{gen}"]
        files.append(str(gen / "smampc.c"))
    _run([cc, *flags, *files, "-lm", "-o", str(exe)])
    return exe


class HostFirmware:
    """The host-built firmware on a new pty, its drive and sensor served by ``wire``.

    Use as a context manager; :attr:`port` is the pty's path (open it with pyserial, e.g.
    ``SerialRig(fw.port)`` or ``smampc run --rig serial:PORT``).

    Parameters
    ----------
    exe : path
        From :func:`build_host_firmware`.
    wire : SimulatedRig, optional
        The board's wire (started here); None: the drive is recorded, the sensor reads NaN.

    Attributes
    ----------
    drive_log : list of (float, float)
        ``(time on the wire's clock, current applied)`` for every drive call of the firmware
        (including the watchdog's cut).
    """

    def __init__(self, exe: str | os.PathLike[str], *, wire: Any = None,
                 start_timeout: float = 10.0) -> None:
        self.wire = wire
        self.drive_log: list[tuple[float, float]] = []
        self._lock = threading.Lock()
        if wire is not None:
            wire.start()
        self.proc = subprocess.Popen(
            [str(exe), "--pty"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, bufsize=1)
        assert self.proc.stderr is not None
        line = self.proc.stderr.readline()
        if not line.startswith("PTY "):
            self.proc.kill()
            raise RigError(f"the host firmware did not start: {line!r}")
        self.port = line.split(None, 1)[1].strip()
        self._bridge = threading.Thread(target=self._serve, daemon=True)
        self._bridge.start()

    def _serve(self) -> None:
        try:
            self._bridge_lines()
        except ValueError:  # stdout closed by close() while the bridge still read
            return

    def _bridge_lines(self) -> None:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            parts = line.split()
            if not parts:
                continue
            try:
                if parts[0] == "D":
                    mode, value = int(parts[1]), float(parts[2])
                    with self._lock:
                        if self.wire is None:
                            applied = value
                        else:
                            current = value * self.wire.i_max if mode == 1 else value
                            t = self.wire.write(current)
                            applied = self.wire.current
                            self.drive_log.append((t, applied))
                    self.proc.stdin.write(f"A {applied!r}\n")
                elif parts[0] == "S":
                    with self._lock:
                        if self.wire is None:
                            reply = "M 0 nan nan nan\n"
                        else:
                            s = self.wire.read()
                            code = 0 if s.adc_code is None else int(s.adc_code)
                            reply = (f"M {code} {s.measured!r} {s.resistance!r} "
                                     f"{self.wire.current!r}\n")
                    self.proc.stdin.write(reply)
                self.proc.stdin.flush()
            except (BrokenPipeError, ValueError, OSError):
                return

    def __enter__(self) -> HostFirmware:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Stop the firmware process (its own id) and the bridge."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._bridge.join(timeout=2)  # the process is gone: its stdout ends the bridge's loop
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass


# ============================================================================ QEMU
CORTEX_M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise RuntimeError(f"{name} is not installed (Debian: apt-get install gcc-arm-none-eabi "
                           "libnewlib-arm-none-eabi qemu-system-arm)")
    return path


def build_qemu_firmware(generated: str | os.PathLike[str], build_dir: str | os.PathLike[str],
                        *, link_timeout_ms: int = 60000, dt: float | None = None) -> Path:
    """The controller firmware for QEMU's mps2-an386 (Cortex-M4F, hard-float ABI, ``-O2``).

    Start-up and linker script: ``codegen/cortex_m4``; UART and clock: ``rig_hal_mps2.c``.
    The link watchdog defaults to 60 s here: the emulated board has no wire to protect, and
    a loaded host may pause QEMU.

    Parameters
    ----------
    generated : path
        A directory written by :func:`smampc.codegen.generate`.
    build_dir : path
        Output directory (created).
    link_timeout_ms : int
        The firmware's link watchdog, ms: silence this long cuts the current.
    dt : float, optional
        s; the firmware's sample time (default: the one built into its sources).

    Returns
    -------
    Path
        The ELF.

    Raises
    ------
    RuntimeError
        If ``arm-none-eabi-gcc`` is missing.
    CompileError
        If the build fails.
    """
    src = rig_sources_dir()
    m4 = templates_dir() / "cortex_m4"
    gen = library_dir(generated)
    out = Path(build_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cc = _tool("arm-none-eabi-gcc")
    elf = out / "rig_firmware_m4.elf"
    _run([cc, *CORTEX_M4F, "-O2", "-ffunction-sections", "-fdata-sections", *STRICT_FLAGS,
          f"-I{src}", f"-I{gen}", "-DRIG_WITH_CONTROLLER", *_defines(link_timeout_ms, dt),
          "--specs=rdimon.specs", f"-T{m4 / 'mps2_an386.ld'}", "-Wl,--gc-sections",
          str(m4 / "startup.c"), str(src / "rig_firmware.c"), str(src / "rig_protocol.c"),
          str(src / "rig_hal_mps2.c"), str(gen / "smampc.c"), "-lm", "-o", str(elf)])
    return elf


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class QemuFirmware:
    """``qemu-system-arm -M mps2-an386`` running ``elf``, UART0 as a TCP server on localhost.

    :attr:`url` (``socket://127.0.0.1:PORT``) opens with pyserial once :meth:`connect` has
    seen QEMU listening. A context manager; :meth:`close` ends QEMU (its own process).

    Parameters
    ----------
    elf : path
        A firmware ELF for the board (:func:`build_qemu_firmware`).

    Raises
    ------
    RuntimeError
        If ``qemu-system-arm`` is missing.
    """

    def __init__(self, elf: str | os.PathLike[str]) -> None:
        self.port = _free_port()
        self.url = f"socket://127.0.0.1:{self.port}"
        cmd = [_tool("qemu-system-arm"), "-M", "mps2-an386", "-nographic", "-monitor", "none",
               "-semihosting-config", "enable=on,target=native",
               "-serial", f"tcp:127.0.0.1:{self.port},server=on,wait=off,nodelay=on",
               "-kernel", str(elf)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)

    def connect(self, *, timeout: float = 20.0) -> Any:
        """A pyserial transport on the UART (retried until QEMU listens).

        Parameters
        ----------
        timeout : float
            s to wait for QEMU's UART.

        Returns
        -------
        serial.Serial
            The open ``socket://`` transport.

        Raises
        ------
        RigError
            If QEMU exits or its UART does not open in time.
        """
        from smampc.rig._serial import open_port

        t_end = time.monotonic() + timeout
        last: Exception | None = None
        while time.monotonic() < t_end:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read() if self.proc.stderr else ""
                raise RigError(f"QEMU exited with {self.proc.returncode}: {err}")
            try:
                return open_port(self.url, timeout=0.5)
            except RigError as exc:
                last = exc
                time.sleep(0.1)
        raise RigError(f"QEMU's UART did not open within {timeout:g} s: {last}")

    def __enter__(self) -> QemuFirmware:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self, *, timeout: float = 10.0) -> str:
        """Wait for QEMU to exit (after BYE) or end it.

        Parameters
        ----------
        timeout : float
            s to wait before ending QEMU.

        Returns
        -------
        str
            QEMU's stdout (the firmware's semihosting output).
        """
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        return out or ""

    @property
    def returncode(self) -> float:
        """QEMU's exit code (NaN while running)."""
        rc = self.proc.poll()
        return math.nan if rc is None else float(rc)
