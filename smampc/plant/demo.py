"""The SMA wire demonstration behind ``smampc plant --out DIR``.

Drives the simulated wire through a slow current triangle (the major loop), a fast one (the
same loop in current is wider: thermal lag) and a programme of partial (minor) loops, writes
four PNGs (the fourth compares return-point memory with the bare Duhem kinetics under a
constant-power dither) and prints the simulator's validation table.
"""

from __future__ import annotations

import pathlib
import sys
import time

import numpy as np
from matplotlib.figure import Figure

from smampc._lib.validation import check_int
from smampc.plant import PlantTrajectory, SmaActuator, SmaParameters
from smampc.plant import validation as V

__all__ = ["plant_demo"]


def _triangle(params: SmaParameters, period: float, peak: float, cycles: int) -> np.ndarray:
    n = round(period / params.dt)
    up = np.linspace(0.0, peak, n // 2, endpoint=False)
    down = np.linspace(peak, 0.0, n - n // 2, endpoint=False)
    return np.tile(np.concatenate([up, down]), cycles)


def _run(params: SmaParameters, current: np.ndarray, seed: int,
         dt: float | None = None) -> PlantTrajectory:
    return SmaActuator(params, seed=seed).simulate(current, dt=dt)


def _say(message: str) -> None:
    print(message, flush=True)


def _memory_figure(params: SmaParameters, out_dir: pathlib.Path) -> None:
    """``return_point_memory.png``: dither from the hold state, memory vs Duhem kinetics."""
    import dataclasses

    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    axs = fig.subplots(2, 1)
    for hyst, color in (("memory", "C0"), ("duhem", "C3")):
        p = dataclasses.replace(params, hysteresis=hyst)
        act, i_hold = V.hold_state_actuator(p)
        hi = i_hold + 0.02
        lo = float(np.sqrt(max(2.0 * i_hold**2 - hi**2, 0.0)))
        tr = act.simulate(np.tile([hi, hi, lo, lo], 100))
        axs[0].plot(tr.time - tr.time[0], tr.position, color=color,
                    label=f'hysteresis="{hyst}"')
        ex = V.return_point_excursion(p)
        axs[1].bar(hyst, ex["return_error"], color=color)
    axs[0].set_xlabel("time since the hold state (s)")
    axs[0].set_ylabel("contraction x (mm)")
    axs[0].set_title("±0.02 A square dither at constant mean power, 0.4 s period")
    axs[0].legend(loc="center right")
    axs[1].set_yscale("log")
    axs[1].axhline(1e-3, color="0.4", ls="--", lw=0.8)
    axs[1].text(0.5, 1.2e-3, "spec 1e-3", ha="center", fontsize=8)
    axs[1].set_ylabel("|ξ on return − ξ at reversal|")
    axs[1].set_title("Return-point error of a minor loop (mid-band → Mf(σ)+2 K → back)")
    fig.savefig(out_dir / "return_point_memory.png", dpi=120)


def plant_demo(out_dir: pathlib.Path, *, seed: int = 0) -> bool:
    """Run the plant demonstration; write PNGs to ``out_dir``; return whether all validations pass.

    Parameters
    ----------
    out_dir : pathlib.Path
        Directory for ``material_loop.png`` (position vs temperature),
        ``position_vs_current.png`` (the paper's Fig. 9 kind), ``time_series.png`` and
        ``return_point_memory.png``; created if missing.
    seed : int, optional
        Sensor-noise seed (≥ 0).

    Returns
    -------
    bool
        True if every validation row passes.

    Raises
    ------
    ValueError, TypeError
        ``seed`` is not an integer ≥ 0 (checked before anything is written).
    """
    seed = check_int("seed", seed, 0)
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    params = SmaParameters()
    tt = params.transformation_temperatures()
    t0 = time.perf_counter()

    _say("[1/4] slow (80 s) and fast (20 s) current triangles, 0 → 0.6 A → 0 ...")
    slow = _run(params, _triangle(params, 80.0, 0.6, 2), seed)
    fast = _run(params, _triangle(params, 20.0, 0.6, 4), seed)
    _say("[2/4] partial (minor) loops ...")
    dt_minor = 0.02
    minor = _run(params, V.minor_loop_current(params, dt_minor), seed, dt=dt_minor)

    _say("[3/4] plots ...")
    _memory_figure(params, out_dir)
    # -- material loop: position vs temperature
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    ax = fig.add_subplot()
    half = len(slow.current) // 2
    ax.plot(slow.temperature[half:], slow.position[half:], color="0.6", lw=2.5,
            label="major loop (80 s triangle)")
    ax.plot(minor.temperature, minor.position, color="C3", lw=1.0, label="minor loops")
    for key, style in (("a_s", ":"), ("a_f", ":"), ("m_s", "--"), ("m_f", "--")):
        ax.axvline(tt[key], color="0.3", ls=style, lw=0.8)
        ax.text(tt[key], 5.35, key.replace("_", "").capitalize() + "(σ)", ha="center",
                fontsize=8)
    ax.set_xlabel("wire temperature T (°C)")
    ax.set_ylabel("contraction x (mm)")
    ax.set_xlim(params.t_amb, 110.0)
    ax.set_ylim(-0.2, 5.6)
    ax.set_title('Material loop: Flexinol 0.010" LT, 120 mm, 8 N')
    ax.legend(loc="center right")
    fig.savefig(out_dir / "material_loop.png", dpi=120)

    # -- position vs current (the paper's Fig. 9 kind), second cycles
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    ax = fig.add_subplot()
    qf = len(fast.current) // 4
    ax.plot(slow.current[half:], slow.measured[half + 1:], color="C0",
            label="80 s triangle (measured)")
    ax.plot(fast.current[qf:2 * qf], fast.measured[qf + 1:2 * qf + 1], color="C1",
            label="20 s triangle (measured)")
    ax.set_xlabel("current I (A)")
    ax.set_ylabel("measured position y (mm)")
    ax.set_title("Input–output hysteresis: wider at the faster rate (thermal lag)")
    ax.legend(loc="upper left")
    fig.savefig(out_dir / "position_vs_current.png", dpi=120)

    # -- time series of the minor-loop programme
    fig = Figure(figsize=(8.0, 7.0), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    t_in = minor.time[:-1]
    axs[0].step(t_in, minor.current, where="post", color="C0")
    axs[0].set_ylabel("current (A)")
    axs[1].plot(minor.time, minor.temperature, color="C3")
    for key in ("a_s", "a_f", "m_s", "m_f"):
        axs[1].axhline(tt[key], color="0.5", ls=":", lw=0.8)
    axs[1].set_ylabel("temperature (°C)")
    axs[2].plot(minor.time, minor.measured, color="C1", lw=0.8, label="measured")
    axs[2].plot(minor.time, minor.position, color="k", lw=1.0, label="true")
    axs[2].set_ylabel("position (mm)")
    axs[2].set_xlabel("time (s)")
    axs[2].legend(loc="upper right")
    axs[0].set_title("Partial loops: current, wire temperature, position")
    fig.savefig(out_dir / "time_series.png", dpi=120)

    _say("[4/4] validations ...")
    rows = V.run_validations(params, progress=lambda name: _say(f"      {name}"))
    _say(V.format_table(rows))
    _say(f"plots written to {out_dir} ({time.perf_counter() - t0:.1f} s)")
    sys.stdout.flush()
    return all(r.passed for r in rows)
