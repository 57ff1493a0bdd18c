"""Wake-up latency of the real-time loop's sleep, without a controller or a plant.

Sleeps to absolute deadlines every Ts (as :func:`smampc.rig.run_realtime` does, through
:class:`smampc.rig.MonotonicClock`) and measures, per sample, how late the process runs again
(wake − deadline), with the options the loop has: the bounded spin before the deadline, the
``SCHED_FIFO`` priority (with ``mlockall``) and the EEVDF time slice. It also reads the
machine's stolen time (Linux ``/proc/stat``, 10 ms ticks) after every wake-up, so a late
wake-up can be told apart from the virtual machine not running at all.

Prints the load average (start → end), wake-up p50/p99/max, the samples later than the
overrun threshold (20 % of Ts) and how many of them came with a steal tick, and the CPU use
(a fraction of one core). Run, e.g.::

    .venv/bin/python benchmarks/bench_rig_wakeup.py --ts 0.01 --duration 30
    .venv/bin/python benchmarks/bench_rig_wakeup.py --ts 0.01 --duration 30 --spin-ms 0.5 \\
        --priority 50

This is what the loop's choices (spin only under ``SCHED_FIFO``, no time slice by default)
were decided on, together with the per-sample breakdown in ``timing.json``.
"""

from __future__ import annotations

import argparse
import gc
import os
import time

import numpy as np

from smampc.rig import MonotonicClock
from smampc.rig._loop import _enter_realtime, _leave_realtime, _steal


def measure(ts: float, duration: float, *, spin: float, priority: int | None,
            time_slice: float | None) -> dict[str, float | str]:
    """Sleep to ``duration / ts`` absolute deadlines; the wake-up figures (s, fractions).

    Parameters
    ----------
    ts : float
        Period, s.
    duration : float
        s.
    spin : float
        s; the spin before each deadline.
    priority : int or None
        SCHED_FIFO priority (None: normal scheduling).
    time_slice : float or None
        s; the EEVDF time slice under normal scheduling.

    Returns
    -------
    dict
        ``scheduling``, ``load_start``, ``load_end``, ``p50``/``p99``/``max`` (s), ``late``
        (samples later than 0.2 Ts), ``late_with_steal``, ``cpu`` (fraction of a core).
    """
    clock = MonotonicClock(spin)
    n = max(1, round(duration / ts))
    lat = np.empty(n)
    steal = np.empty(n)
    sched = _enter_realtime(priority, time_slice)
    gc.collect()
    gc.disable()
    load0 = os.getloadavg()
    try:
        c0 = time.process_time()
        t0 = clock.now() + ts
        for k in range(n):
            d = t0 + k * ts
            clock.sleep_until(d)
            lat[k] = clock.now() - d
            steal[k] = _steal()
        cpu = (time.process_time() - c0) / (clock.now() - t0)
    finally:
        gc.enable()
        _leave_realtime(sched)
    late = lat > 0.2 * ts
    stolen = np.zeros(n, dtype=bool)
    stolen[1:] = np.diff(steal) > 0
    return {"scheduling": sched["report"], "load_start": load0[0],
            "load_end": os.getloadavg()[0], "p50": float(np.percentile(lat, 50)),
            "p99": float(np.percentile(lat, 99)), "max": float(lat.max()),
            "late": int(np.sum(late)), "late_with_steal": int(np.sum(late & stolen)),
            "cpu": cpu}


def main() -> None:
    """Parse the options, measure, print one line."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ts", type=float, default=0.01, help="period, s")
    ap.add_argument("--duration", type=float, default=30.0, help="s (keep it ≤ 60)")
    ap.add_argument("--spin-ms", type=float, default=0.0, help="spin before each deadline, ms")
    ap.add_argument("--priority", type=int, default=None, help="SCHED_FIFO priority 1-99")
    ap.add_argument("--slice-ms", type=float, default=None,
                    help="EEVDF time slice under normal scheduling, ms")
    a = ap.parse_args()
    r = measure(a.ts, a.duration, spin=1e-3 * a.spin_ms, priority=a.priority,
                time_slice=None if a.slice_ms is None else 1e-3 * a.slice_ms)
    print(f"Ts {1e3 * a.ts:g} ms, spin {a.spin_ms:g} ms, {r['scheduling']}; load "
          f"{r['load_start']:.2f} -> {r['load_end']:.2f}; wake-up p50 "
          f"{1e6 * float(r['p50']):.0f} us, p99 {1e6 * float(r['p99']):.0f} us, max "
          f"{1e3 * float(r['max']):.2f} ms; later than 20 % of Ts: {r['late']} "
          f"({r['late_with_steal']} with a steal tick); CPU {100 * float(r['cpu']):.2f} % "
          "of a core")


if __name__ == "__main__":
    main()
