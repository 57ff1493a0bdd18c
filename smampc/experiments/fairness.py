"""The fairness check of ``smampc reproduce``: what makes its PID baseline fair.

:func:`fairness_check` measures the suite's PID gains on the PI anchor experiment of the
simulated rig's specification (:func:`pi_anchor_rmse`) and, on full runs, the PI an earlier
staircase identification gave.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from smampc.experiments.controllers import StartFromHold
from smampc.experiments.identify import IdentifiedRig, identify_rig
from smampc.experiments.run import run_experiment
from smampc.metrics import compute_metrics
from smampc.pid import Pid
from smampc.plant import SmaActuator
from smampc.sim import Sine, simulate_closed_loop

if TYPE_CHECKING:
    from smampc.experiments.reproduce import Suite

__all__ = ["ANCHOR_AMPLITUDE", "ANCHOR_DT", "ANCHOR_RMSE", "fairness_check", "pi_anchor_rmse"]

#: The PI anchor of the simulated rig's specification: Ts = 50 ms, ±2 mm sine about 2.5 mm.
ANCHOR_DT = 0.05
ANCHOR_AMPLITUDE = 2.0
#: sma-plant.md's anchor RMSE (mm) per period (s).
ANCHOR_RMSE = {80.0: 0.025, 20.0: 0.36}


def pi_anchor_rmse(rig: IdentifiedRig, kp: float, ki: float, period: float, *,
                   dt: float = ANCHOR_DT, amplitude: float = ANCHOR_AMPLITUDE,
                   seed: int = 0) -> float:
    """RMSE (mm) of a PI on sma-plant.md's anchor experiment, from the common initial state.

    The sine ``2.5 ± amplitude`` mm of the given period (s), two periods (metrics after the
    first), on the rig sampled at ``dt`` (s; the anchor's 50 ms), PI gains ``kp`` (A/mm) and
    ``ki`` (A/(mm s)) — continuous-time parallel gains, so they carry over between sample
    times — with the rig's limits and back-calculation anti-windup, started at the hold
    current.

    Parameters
    ----------
    rig : IdentifiedRig
        The wire (its common initial state) and hold current.
    kp, ki : float
        PI gains, A/mm and A/(mm s).
    period : float
        Sine period, s.
    dt : float
        Sample time, s.
    amplitude : float
        Sine amplitude, mm.
    seed : int
        Sensor-noise seed.

    Returns
    -------
    float
        RMSE of the measured position over the second period, mm.
    """
    p = dataclasses.replace(rig.initial_params, dt=dt)
    pid = Pid(kp, ki, 0.0, dt=dt, u_min=0.0, u_max=p.i_max)
    ctrl = StartFromHold(pid, rig.hold_current, name="pid")
    ref = Sine(period=period, amplitude=amplitude, offset=rig.settings.hold_position)
    res = simulate_closed_loop(ctrl, SmaActuator(p, seed=seed), ref, duration=2.0 * period)
    return float(compute_metrics(res, window=ref.window())["rmse_mm"])


def fairness_check(suite: Suite, *, quick: bool = False) -> dict[str, Any]:
    """Measure what makes the PID baseline fair (the report's "Fairness" section).

    * ``anchor``: the suite's PID gains on sma-plant.md's PI anchor (50 ms, ±2 mm sines of
      80 s and 20 s) against its quoted RMSE;
    * ``staircase`` (full runs only): the earlier staircase identification's model DC gain,
      its Ms-designed PI and that PI's RMSE on ``step`` and ``sine80`` — the crippled
      baseline this identification replaced.

    Parameters
    ----------
    suite : Suite
        The suite (its rig, PID design and seed).
    quick : bool
        Skip the staircase comparison (an identification and two runs).

    Returns
    -------
    dict
        ``anchor[period] = {rmse_mm, quoted_mm}`` and, on full runs, ``staircase``
        (DC gain mm/A, Kp, Ki, Ms, margins, RMSE per experiment mm).
    """
    rig = suite.rig
    d = rig.pid_design
    out: dict[str, Any] = {"anchor": {}}
    for period, quoted in ANCHOR_RMSE.items():
        out["anchor"][f"{period:g}"] = {
            "rmse_mm": pi_anchor_rmse(rig, d.kp, d.ki, period, seed=suite.seed),
            "quoted_mm": quoted,
        }
    if not quick:
        st = dataclasses.replace(rig.settings, excitation="staircase", low_position=0.7,
                                 high_position=4.3, clock=30)
        rig_st = identify_rig(rig.params, seed=suite.seed, settings=st,
                              gpc_settings=rig.gpc_settings)
        ds = rig_st.pid_design
        with_st = dataclasses.replace(rig, pid_design=ds)
        runs = {e: run_experiment(e, "pid", rig.params, seed=suite.seed, rig=with_st)[1]
                ["rmse_mm"] for e in ("step", "sine80")}
        out["staircase"] = {"dc_gain": float(rig_st.model.dc_gain), "kp": ds.kp, "ki": ds.ki,
                            "ms": ds.ms, "gain_margin": ds.gain_margin,
                            "phase_margin_deg": ds.phase_margin_deg, "rmse_mm": runs}
    return out
