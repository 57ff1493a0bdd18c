"""Hardware-in-the-loop: the generated controller inside the rig firmware, closed over the
serial protocol around the Python simulated wire, in lock-step; compared with the same loop
run with the controller in Python.

``target="qemu"``: the Cortex-M4F firmware under ``qemu-system-arm -M mps2-an386`` (UART0 on a
local TCP socket); ``target="host"``: the same firmware built for this computer on a pty.
Both loops use :func:`smampc.rig.run_realtime` on a :class:`~smampc.rig.SimulatedRig` with a
:class:`~smampc.rig.VirtualClock` (lock-step: the wire waits for the firmware's answer), the
same wire, seed and reference; the firmware's controller starts from the Python controller's
reset state (generated into the manifest's ``x0``), so with the double build every command
must be identical.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc._lib.provenance import to_json_safe as _jsonable
from smampc.model import Carima
from smampc.rig._base import RigError
from smampc.rig._loop import RigRun, run_realtime
from smampc.rig._simulated import SimulatedRig
from smampc.sim import Reference

__all__ = ["HilReport", "hil_main", "run_hil"]

FloatArray = NDArray[np.float64]


@dataclass
class HilReport:
    """The outcome of :func:`run_hil`.

    Attributes
    ----------
    firmware, python : RigRun
        The loop through the firmware and the same loop with the Python controller.
    summary : dict
        ``max_abs_deviation_A``, ``max_rel_deviation``, ``identical_samples``, ``n``,
        ``frames_lost`` (requests the device missed + stale replies + CRC errors on both
        sides), ``round_trip_s`` (p50/p99/max), ``device_compute_us`` (p50/p99/max, the
        device's clock), ``precision``, ``target``, ``wall_s``.
    """

    firmware: RigRun
    python: RigRun
    summary: dict[str, Any] = field(default_factory=dict)


def _pcts(a: Any) -> dict[str, float]:
    arr = np.asarray(a, dtype=float)
    if arr.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(arr, 50)), "p99": float(np.percentile(arr, 99)),
            "max": float(np.max(arr))}


def run_hil(model: Carima, hold_current: float, params: Any, reference: Reference, *,
            duration: float, build_dir: Path, precision: str = "double", target: str = "qemu",
            seed: int = 0) -> HilReport:
    """Run the firmware loop and the Python loop (see the module docstring).

    Parameters
    ----------
    model : Carima
        The controller's start-up model (its ``dt`` is the loop's Ts).
    hold_current : float
        A; both controllers start bumplessly there (:class:`smampc.experiments.StartFromHold`).
    params : SmaParameters
        The simulated wire (with its initial state).
    reference : Reference
        ``r(t)``, mm.
    duration : float
        s.
    build_dir : Path
        Generated C, builds.
    precision : {"double", "float"}
        The firmware's C floating type.
    target : {"qemu", "host"}
        The Cortex-M4F firmware under QEMU, or the same firmware built for this computer.
    seed : int
        Sensor-noise seed of the wire.

    Returns
    -------
    HilReport
        Both loops' runs and the comparison summary.

    Raises
    ------
    ValueError
        If ``precision`` or ``target`` is outside its set.
    RigError
        If the firmware cannot be started or the link fails.
    CompileError
        If a build fails.
    """
    from smampc.adaptive.controller import AdaptiveGpc, AdaptiveGpcSettings, build_step_function
    from smampc.codegen import generate
    from smampc.experiments import StartFromHold
    from smampc.rig._firmware import (
        HostFirmware,
        QemuFirmware,
        build_host_firmware,
        build_qemu_firmware,
    )
    from smampc.rig._serial import FirmwareController, open_port

    if precision not in ("double", "float"):
        raise ValueError(f"precision={precision!r} is outside the allowed set "
                         "{'double', 'float'}")
    if target not in ("qemu", "host"):
        raise ValueError(f"target={target!r} is outside the allowed set {{'qemu', 'host'}}")
    t0 = time.perf_counter()
    dt = model.dt
    gs = AdaptiveGpcSettings(na=model.na, nb=model.nb, delay=model.delay, dt=dt, u_min=0.0,
                             u_max=float(params.i_max))
    py = StartFromHold(AdaptiveGpc(model, gs), hold_current, name="gpc")
    py.reset()
    step, manifest = build_step_function(gs, model)
    manifest = dict(manifest)
    inner = py.inner
    if not isinstance(inner, AdaptiveGpc):  # pragma: no cover - built just above
        raise TypeError("the HIL controller must be an AdaptiveGpc")
    manifest["x0"] = [float(v) for v in np.asarray(inner.x, dtype=float)]
    gen = generate(step, manifest, Path(build_dir) / f"gen_{precision}", precision=precision)

    def wire() -> SimulatedRig:
        return SimulatedRig(params, seed=seed, lockstep=True, initial_current=hold_current)

    runner: Any
    if target == "qemu":
        elf = build_qemu_firmware(gen.out_dir, Path(build_dir) / f"m4_{precision}", dt=dt)
        runner = QemuFirmware(elf)
        transport = runner.connect()
    else:
        exe = build_host_firmware(Path(build_dir) / f"host_{precision}",
                                  generated=gen.out_dir, link_timeout_ms=60000, dt=dt)
        runner = HostFirmware(exe)
        transport = open_port(runner.port, timeout=0.5)
    fw_out = ""
    try:
        fwc = FirmwareController(transport, timeout=30.0, name=f"{target} firmware")
        fw_run = run_realtime(fwc, wire(), reference, dt=dt, duration=duration)
        hb = fwc.heartbeat()
        link = fwc.link
        fwc.bye()
        fwc.close()
    finally:
        if isinstance(runner, QemuFirmware):
            fw_out = runner.close()
        else:
            runner.close()
    py_run = run_realtime(py, wire(), reference, dt=dt, duration=duration)

    u_fw = fw_run.result.command
    u_py = py_run.result.command
    n = min(u_fw.size, u_py.size)
    dev = np.abs(u_fw[:n] - u_py[:n])
    rel = dev / np.maximum(np.abs(u_py[:n]), 1e-3)
    t_win = reference.window()

    def rmse(run: RigRun) -> float:
        r = run.result
        m = (r.time >= t_win[0]) & (r.time <= t_win[1])
        return float(np.sqrt(np.mean((r.reference[m] - r.measured[m]) ** 2))) if np.any(m) \
            else math.nan

    summary = {
        "rmse_firmware_mm": rmse(fw_run), "rmse_python_mm": rmse(py_run),
        "metric_window_s": [t_win[0], t_win[1]],
        "target": target, "precision": precision, "n": int(n), "ts_s": dt,
        "duration_s": float(duration),
        "max_abs_deviation_A": float(np.max(dev)) if n else math.nan,
        "max_rel_deviation": float(np.max(rel)) if n else math.nan,
        "identical_samples": int(np.sum(u_fw[:n] == u_py[:n])),
        "max_abs_position_deviation_mm": float(np.max(np.abs(
            fw_run.result.position[:n] - py_run.result.position[:n]))) if n else math.nan,
        "frames_lost": int(hb["lost"]) + int(link.stale) + int(hb["crc_errors"])
        + int(link.parser.crc_errors),
        "device_lost_requests": int(hb["lost"]), "device_crc_errors": int(hb["crc_errors"]),
        "host_stale_replies": int(link.stale), "host_crc_errors": int(link.parser.crc_errors),
        "requests": int(link.requests),
        "round_trip_s": _pcts(link.rtt), "device_compute_us": _pcts(fwc.compute_us),
        "device_status_nonzero": int(np.sum(np.asarray(fwc.status) != 0)),
        "firmware": fwc.info_hello, "wall_s": time.perf_counter() - t0,
        "qemu_output": fw_out.strip()[-500:],
    }
    return HilReport(firmware=fw_run, python=py_run, summary=summary)


def _figure(report: HilReport, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = report.firmware.result, report.python.result
    n = min(a.time.size, b.time.size)
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(b.time, b.reference, "k--", lw=1, label="reference")
    ax[0].plot(a.time, a.measured, lw=1, label="measured (firmware loop)")
    ax[0].set_ylabel("mm")
    ax[0].legend(loc="best", fontsize=8)
    ax[1].plot(a.time, a.command, lw=1.5, label="firmware")
    ax[1].plot(b.time, b.command, "--", lw=1, label="Python")
    ax[1].set_ylabel("command, A")
    ax[1].legend(loc="best", fontsize=8)
    ax[2].plot(a.time[:n], a.command[:n] - b.command[:n], lw=1)
    ax[2].set_ylabel("firmware − Python, A")
    ax[2].set_xlabel("time, s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def hil_main(*, duration: float, out: Path, precision: str = "double", target: str = "qemu",
             reference: str = "sine80", seed: int = 0) -> int:
    """``smampc hil``: the generated controller in the firmware against Python, in lock-step.

    Parameters
    ----------
    duration : float
        s, > 0.
    out : Path
        Output directory (``hil.json``, ``hil.png``, both loops' logs).
    precision : {"double", "float"}
        The firmware's C floating type.
    target : {"qemu", "host"}
        The Cortex-M4F firmware under QEMU, or the same firmware built for this computer.
    reference : str
        One of :data:`~smampc.rig.REFERENCE_CHOICES` or a CSV file.
    seed : int
        The simulated wire's seed.

    Returns
    -------
    int
        Exit code: 0 when the double build matches Python exactly (float: unless the loop
        failed) and no frame was lost; 1 otherwise; 2 on bad arguments or a missing tool.
    """
    from smampc.experiments import identify_rig
    from smampc.rig._cli import load_reference
    from smampc.rig._output import write_run

    try:
        ref, _ = load_reference(reference)
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration={duration!r} must be > 0 s")
    except ValueError as exc:
        print(f"smampc hil: {exc}", file=sys.stderr)
        return 2
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    print("identifying the simulated wire ...", file=sys.stderr)
    ir = identify_rig(seed=seed)
    params = dataclasses.replace(ir.initial_params)
    try:
        rep = run_hil(ir.model, ir.hold_current, params, ref, duration=duration,
                      build_dir=out / "build", precision=precision, target=target, seed=seed)
    except (RigError, RuntimeError, ValueError, OSError) as exc:
        print(f"smampc hil: {exc}", file=sys.stderr)
        return 2
    s = rep.summary
    (out / "hil.json").write_text(json.dumps(_jsonable(s), indent=1, allow_nan=False))
    write_run(rep.firmware, out / "firmware_loop", figures=False)
    write_run(rep.python, out / "python_loop", figures=False)
    _figure(rep, out / "hil.png")
    print(f"HIL {target} ({precision}): {s['n']} samples; commands vs Python: max |Δu| "
          f"{s['max_abs_deviation_A']:.3g} A ({s['identical_samples']}/{s['n']} identical); "
          f"frames lost {s['frames_lost']}; round trip p50 {1e3 * s['round_trip_s']['p50']:.2f}"
          f" ms, p99 {1e3 * s['round_trip_s']['p99']:.2f} ms, max "
          f"{1e3 * s['round_trip_s']['max']:.2f} ms; device step p50 "
          f"{s['device_compute_us']['p50']:.0f} µs; RMSE firmware {s['rmse_firmware_mm']:.4f} "
          f"mm, Python {s['rmse_python_mm']:.4f} mm")
    print(f"wrote {out}/hil.json, hil.png, firmware_loop/, python_loop/")
    ok = s["frames_lost"] == 0 and (precision == "float" or s["max_abs_deviation_A"] == 0.0)
    return 0 if ok else 1
