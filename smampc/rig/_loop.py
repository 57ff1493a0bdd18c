"""The real-time loop: absolute deadlines, overrun accounting, safe stop, timing statistics.

One sample ``k`` (nominal time ``t_k = k Ts``, deadline ``d_k = t_start + k Ts`` on the rig's
clock)::

    sleep until d_k               (absolute deadline: no drift; optional bounded spin)
    s = rig.read()                (measurement and its timestamp)
    u = controller.step(y, w)     (w = r(t_k + j Ts), j = 0 … horizon, evaluated ahead)
    u = supervisor(u, y, t)       (optional: smampc.safety.Supervisor, actual times)
    rig.write(u)                  (t_write)
    --- the slack: log, progress, rig.prepare(d_k+1), w for k+1, young GC collection

*What delays a command, and what is done about it* (measured with ``smampc run --rig sim
--controller gpc-c --model start --ts 0.01``, 60 s, on a shared 2-core VM; every sample's
lateness is split into parts by :func:`lateness_parts`, and ``timing.json`` says which part
was the largest on each overrun):

* the wake-up from the sleep: the largest part on 146 of 172 overruns under normal
  scheduling (load 2–4) and on nearly all at load 7–10, where the wake-up latency's p99 is
  ≈ 4 ms. A busy process keeps the core for its time slice; only ``SCHED_FIFO``
  (``realtime_priority``) removes that (wake-up p99 0.15 ms at load 7). A short EEVDF time
  slice (``time_slice``, unprivileged) lowered the wake-up p99 from 2.7 to 1.2 ms at load
  2.5 in a sleep-only probe, but in the loop (30 s runs alternating without and with it,
  load 6–8: 225, 393, 885, 277 overruns) nothing beyond the load's own swings, so it is
  off by default;
* the simulated wire's integration inside ``read`` (≈ 0.75 ms on every sample, two CasADi
  evaluations): now done in the slack (:meth:`SimulatedRig.prepare
  <smampc.rig.SimulatedRig.prepare>`); the write's latency p50 fell from 1.0 to 0.3 ms;
* the work after the write (logging, progress, the next reference preview) delays nothing
  while it fits in the slack; it is timed (``after_write``) and counted when it runs past
  the next deadline (``previous_sample``);
* Python's garbage collector: frozen after set-up and disabled during the run; its young
  generations are collected in the slack (``gc_in_slack``; ≤ 0.1 ms each, 5–7 in 60 s);
* spinning: under ``SCHED_FIFO`` the loop sleeps until 0.5 ms (at most 5 % of Ts) before
  the deadline and polls the clock up to it (``spin``): jitter p99 0.69 ms without it,
  0.004–0.010 ms with it (load 8–11), at ≈ 5 % of a core at Ts = 10 ms (0.5 % at 0.1 s).
  Under normal scheduling it is off: a spinning process is preempted like any other, and
  the spin did not lower the wake-up latency there (sleep-only probe);
* ``SCHED_FIFO`` also locks the process's memory (``mlockall``), so no page fault lands in
  a sample; refused privileges are reported in ``timing.json`` (``scheduling``) and the run
  goes on. What is left are outages of the whole virtual machine (7–11 ms with the process
  not running at all, in 2 of 6 one-minute runs under ``SCHED_FIFO`` at load 7–11;
  ``machine.steal_s`` gives the time the hypervisor took during the run).

*Overrun*: sample ``k`` overruns when its command is written more than ``threshold · Ts``
(default 20 %) after ``d_k``. The deadlines stay on the grid: a late sample does not shift the
next deadline (no drift); when the loop is more than a period late the next sample starts at
once (never skipped, so the controller's sample count and the reference stay aligned) and is
late too.

*Overrun policy* (:class:`OverrunPolicy`), wired to the safety rules: a late command has been
held longer than Ts, i.e. the controller's model of the loop no longer holds and the wire
integrates current it did not plan. ``latch_after`` consecutive overruns (default 3), or one
sample written more than ``max_lateness`` after its deadline (default: the supervisor's
watchdog ``max_age``, else 3.5 Ts — the age after which ``Supervisor.command_at`` would drop
a command), **latch a current cut**: 0 A is written at once and on every later sample of the
run (the controller keeps stepping on the measurements, told the applied 0 A through
``track`` when it has one). Only a new run clears the latch. A single overrun is counted and
logged, and its command is still written: it is the freshest one there is. The supervisor, if
any, sees the actual measurement times, so its thermal estimate integrates the current over
the real (late) intervals.

*Ctrl-C* (``KeyboardInterrupt``) or any exception: 0 A is written first, then the samples
completed so far are returned (``interrupted=True``) — the log stays complete up to the last
written command; other exceptions are re-raised after the cut.
"""

from __future__ import annotations

import ctypes
import errno
import gc
import math
import os
import platform
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_int, check_range
from smampc.rig._base import MonotonicClock, Rig
from smampc.sim import Reference, SimResult

__all__ = ["LATENESS_PARTS", "OverrunPolicy", "RigRun", "lateness_parts", "run_realtime",
           "timing_stats"]

FloatArray = NDArray[np.float64]

#: Per-sample timing columns of :attr:`RigRun.timing` (s on the rig clock, relative to start).
TIMING_COLUMNS = ("deadline", "wake", "read", "write", "compute", "lateness", "read_call",
                  "after_write", "gc", "done")
#: Young-generation objects that trigger a collection in the slack (CPython's threshold0),
#: and the collections of it that include generation 1 (threshold1).
_GC_YOUNG, _GC_OLDER = 700, 10
_MCL_CURRENT, _MCL_FUTURE = 1, 2  # mlockall flags (Linux)
#: The default spin before each deadline under SCHED_FIFO, s (at most 5 % of Ts).
SPIN_FIFO = 5e-4


@dataclass(frozen=True)
class OverrunPolicy:
    """When a late loop cuts the current (see the module docstring).

    Parameters
    ----------
    threshold : float
        A sample overruns when its command is written more than ``threshold · Ts`` after its
        deadline; in (0, 10]. Default 0.2 (20 %).
    latch_after : int
        Consecutive overruns that latch the current cut (≥ 1). Default 3.
    max_lateness : float, optional
        s; one command written later than this after its deadline latches the cut at once.
        Default: the supervisor's watchdog ``max_age``, else ``3.5 Ts``.
    """

    threshold: float = 0.2
    latch_after: int = 3
    max_lateness: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "threshold",
                           check_range("threshold", self.threshold, 0.0, 10.0, lo_open=True))
        object.__setattr__(self, "latch_after", check_int("latch_after", self.latch_after, 1))
        if self.max_lateness is not None:
            object.__setattr__(self, "max_lateness", check_range(
                "max_lateness", self.max_lateness, 0.0, lo_open=True))


@dataclass
class RigRun:
    """A real-time run.

    Attributes
    ----------
    result : SimResult
        The signals on the nominal grid ``t_k = k Ts`` (``command``: the controller's output;
        ``current``: what was written to the drive after the supervisor and the overrun
        latch; ``position``/``temperature``/``martensite``/``power``: the simulator's truth,
        NaN on a real rig) and diagnostics (the controller's ``info``, ``overrun``,
        ``cut``, the rig's ``adc_code``, ``resistance``, ``rig_current``).
    timing : dict of str to ndarray
        Per sample, s: ``deadline``, ``wake``, ``read`` (the measurement's time), ``write``
        and ``done`` (the end of the sample's work after the write), relative to the start;
        ``compute`` (controller + supervisor), ``lateness`` (write − deadline),
        ``read_call`` (the rig's ``read``), ``after_write`` (the work after the write:
        logging, progress, ``rig.prepare``, the next reference preview, garbage collection)
        and ``gc`` (the collection in it).
    stats : dict
        :func:`timing_stats` (what ``timing.json`` holds).
    interrupted : bool
        Stopped by Ctrl-C before the end.
    events : list of dict
        Overrun and latch events (``time``, ``kind``, ``detail``, ``action``), then the
        supervisor's.
    """

    result: SimResult
    timing: dict[str, FloatArray]
    stats: dict[str, Any]
    interrupted: bool = False
    events: list[dict[str, Any]] = field(default_factory=list)


def _pct(a: FloatArray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.nan


def _summary(a: FloatArray) -> dict[str, float]:
    return {"p50": _pct(a, 50), "p99": _pct(a, 99), "max": float(np.max(a)) if a.size
            else math.nan, "mean": float(np.mean(a)) if a.size else math.nan}


def timing_stats(timing: dict[str, FloatArray], dt: float, overrun: FloatArray,
                 *, threshold: float) -> dict[str, Any]:
    """Period, jitter, compute and overrun figures of a run (s; the ``timing.json`` body).

    ``period`` is the difference of successive wake-ups; ``jitter`` is ``period − Ts``
    (``p99_abs``: the 99th percentile of its magnitude); ``wake_latency`` is wake − deadline;
    ``latency`` is write − deadline (what the overrun rule measures).

    Parameters
    ----------
    timing : dict of str to ndarray
        Per sample, s: at least ``deadline``, ``wake``, ``compute`` and ``lateness``
        (:data:`TIMING_COLUMNS`).
    dt : float
        Sample time Ts, s.
    overrun : array_like of bool, shape (n,)
        Which samples overran.
    threshold : float
        The overrun threshold as a fraction of Ts (:attr:`OverrunPolicy.threshold`).

    Returns
    -------
    dict
        ``ts_s``, ``n_samples``, and p50/p99/max/mean summaries (s) of ``period_s``,
        ``wake_latency_s``, ``compute_s``, ``latency_s``; ``jitter_s`` (``p99_abs``,
        ``max_abs``, ``std``); ``overruns`` (``threshold_s``, ``count``, ``longest_s``,
        ``longest_consecutive``). NaN where there are no samples. With every column of
        :data:`TIMING_COLUMNS`, also ``read_call_s`` and ``after_write_s`` summaries, ``gc``
        (``collections`` in the slack, ``max_s``) and ``overrun_causes``: per part of
        :func:`lateness_parts`, on how many overruns it was the largest
        (``largest_part``) and its median over them (``median_s``).
    """
    wake = timing["wake"]
    period = np.diff(wake)
    jitter = period - dt
    late = timing["lateness"]
    over = np.asarray(overrun, dtype=bool)
    longest_run = 0
    run = 0
    for flag in over:
        run = run + 1 if flag else 0
        longest_run = max(longest_run, run)
    extra: dict[str, Any] = {}
    if all(c in timing for c in TIMING_COLUMNS):
        gc_time = timing["gc"]
        extra = {"read_call_s": _summary(timing["read_call"]),
                 "after_write_s": _summary(timing["after_write"][np.isfinite(
                     timing["after_write"])]),
                 "gc": {"collections": int(np.sum(gc_time > 0)),
                        "max_s": float(np.max(gc_time)) if gc_time.size else 0.0},
                 "overrun_causes": _overrun_causes(timing, over)}
    return extra | {
        "ts_s": dt,
        "n_samples": int(wake.size),
        "period_s": _summary(period),
        "jitter_s": {"p50_abs": _pct(np.abs(jitter), 50), "p99_abs": _pct(np.abs(jitter), 99),
                     "max_abs": float(np.max(np.abs(jitter))) if jitter.size else math.nan,
                     "std": float(np.std(jitter)) if jitter.size else math.nan},
        "wake_latency_s": _summary(wake - timing["deadline"]),
        "compute_s": _summary(timing["compute"]),
        "latency_s": _summary(late),
        "overruns": {"threshold_s": threshold * dt, "count": int(np.sum(over)),
                     "longest_s": float(np.max(late[over])) if np.any(over) else 0.0,
                     "longest_consecutive": int(longest_run)},
    }


#: The parts a sample's lateness (write − deadline) is split into (:func:`lateness_parts`).
LATENESS_PARTS = ("previous_sample", "wake_up", "read", "compute", "other")


def lateness_parts(timing: dict[str, FloatArray]) -> dict[str, FloatArray]:
    """Split each sample's lateness (write − deadline, s) into where it went.

    ``previous_sample``: the previous sample's work after its write (logging, progress, the
    rig's next sample, garbage collection) still running at this deadline; ``wake_up``: the
    rest of wake − deadline (the sleep's wake-up latency: the scheduler, the timer);
    ``read``: the rig's ``read`` (for the simulated wire, its integration when not prepared
    ahead); ``compute``: controller and supervisor; ``other``: the rest (reference preview,
    command conditioning, the write itself). The parts sum to the lateness.

    Parameters
    ----------
    timing : dict of str to ndarray
        Per sample, s: :data:`TIMING_COLUMNS`.

    Returns
    -------
    dict of str to ndarray
        One array (s) per name of :data:`LATENESS_PARTS`.
    """
    deadline, wake = timing["deadline"], timing["wake"]
    wake_latency = wake - deadline
    prev = np.zeros_like(wake_latency)
    if wake.size > 1:
        done_before = np.nan_to_num(timing["done"][:-1], nan=-np.inf)
        prev[1:] = np.clip(done_before - deadline[1:], 0.0, None)
    prev = np.minimum(prev, np.clip(wake_latency, 0.0, None))
    read, compute = timing["read_call"], timing["compute"]
    return {"previous_sample": prev, "wake_up": wake_latency - prev, "read": read,
            "compute": compute,
            "other": timing["lateness"] - wake_latency - read - compute}


def _overrun_causes(timing: dict[str, FloatArray], over: NDArray[np.bool_]
                    ) -> dict[str, Any]:
    """Which part of the lateness (:func:`lateness_parts`) was the largest on each overrun,
    and each part's median (s) over the overruns."""
    parts = lateness_parts(timing)
    names = list(LATENESS_PARTS)
    if not np.any(over):
        return {"largest_part": dict.fromkeys(names, 0), "median_s": dict.fromkeys(names, 0.0)}
    table = np.vstack([parts[nm][over] for nm in names])
    largest = np.argmax(table, axis=0)
    return {"largest_part": {nm: int(np.sum(largest == i)) for i, nm in enumerate(names)},
            "median_s": {nm: float(np.median(table[i])) for i, nm in enumerate(names)}}


def _supervisor_events(source: Any) -> list[dict[str, Any]]:
    out = []
    for ev in getattr(source, "events", None) or []:
        kind = getattr(ev, "kind", "")
        out.append({"time": float(getattr(ev, "time", math.nan)),
                    "kind": getattr(kind, "name", str(kind)),
                    "detail": str(getattr(ev, "detail", "")),
                    "action": str(getattr(ev, "action", ""))})
    return out


#: ``sched_setattr``/``sched_getattr`` system call numbers (Linux), by machine.
_SCHED_ATTR_CALLS = {"x86_64": (314, 315), "aarch64": (274, 275)}
_SCHED_ATTR = struct.Struct("IIQiIQQQII")  # struct sched_attr, SCHED_ATTR_SIZE_VER1 (56 B)


def _sched_attr(set_runtime_ns: int | None = None) -> int:
    """This thread's fair-scheduling time slice (ns, ``sched_attr.sched_runtime``), then set
    to ``set_runtime_ns`` if given (Linux ≥ 6.12: the EEVDF custom slice, no
    privilege needed).

    Raises
    ------
    OSError
        The system has no ``sched_setattr`` or refused it.
    """
    calls = _SCHED_ATTR_CALLS.get(platform.machine())
    if not sys.platform.startswith("linux") or calls is None:
        raise OSError(errno.ENOSYS, "sched_setattr is not available on this system")
    libc = ctypes.CDLL(None, use_errno=True)
    buf = ctypes.create_string_buffer(_SCHED_ATTR.size)
    if libc.syscall(calls[1], 0, buf, _SCHED_ATTR.size, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
    attr = list(_SCHED_ATTR.unpack(buf.raw))
    old = int(attr[5])
    if attr[1] != 0:  # not SCHED_OTHER (the slice applies to fair scheduling only)
        raise OSError(errno.EINVAL, "not under SCHED_OTHER")
    if set_runtime_ns is not None:
        attr[0], attr[2], attr[5] = _SCHED_ATTR.size, 0, int(set_runtime_ns)
        new = ctypes.create_string_buffer(_SCHED_ATTR.pack(*attr), _SCHED_ATTR.size)
        if libc.syscall(calls[0], 0, new, 0) != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err))
    return old


def _enter_realtime(priority: int | None, time_slice: float | None) -> dict[str, Any]:
    """Switch this process to SCHED_FIFO at ``priority`` (and lock its memory) if asked and
    allowed; otherwise, under normal scheduling, request a ``time_slice`` (s) if given."""
    if priority is None:
        report = "normal (SCHED_OTHER)"
        if time_slice is None:
            return {"report": report, "restore": None}
        ns = round(1e9 * check_range("time_slice", time_slice, 1e-4, 0.1))
        try:
            old = _sched_attr(ns)
        except OSError as exc:
            return {"report": f"{report}; time slice not set ({exc.strerror})",
                    "restore": None}
        return {"report": f"{report}, time slice {ns / 1e6:g} ms", "restore": None,
                "slice": old}
    prio = check_int("realtime_priority", priority, 1, 99)
    if not hasattr(os, "sched_setscheduler"):
        return {"report": "normal: SCHED_FIFO is not available on this system", "restore": None}
    try:
        old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except OSError as exc:
        return {"report": f"normal: SCHED_FIFO refused ({exc.strerror}; it needs root or "
                          "CAP_SYS_NICE, e.g. a non-zero 'ulimit -r')", "restore": None}
    report = f"SCHED_FIFO priority {prio}"
    locked = False
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            locked = True
            report += ", memory locked"
        else:
            report += f", memory not locked (mlockall: {os.strerror(ctypes.get_errno())})"
    return {"report": report, "restore": old_policy, "locked": locked}


def _leave_realtime(sched: dict[str, Any]) -> None:
    if sched.get("locked"):
        ctypes.CDLL(None).munlockall()
    old = sched.get("restore")
    if old is not None:
        try:
            os.sched_setscheduler(0, old[0], old[1])
        except OSError:  # pragma: no cover - restoring a lower priority is always allowed
            pass
    if sched.get("slice") is not None:
        try:
            _sched_attr(0)  # 0: the kernel's default slice again
        except OSError:  # pragma: no cover - restoring the slice it had is always allowed
            pass


def _sample_count(dt: float, duration: float | None, n_steps: int | None) -> int:
    """The run's length in samples from exactly one of ``duration`` (s) and ``n_steps``."""
    if (duration is None) == (n_steps is None):
        raise ValueError(f"duration={duration!r}, n_steps={n_steps!r}: give exactly one")
    if n_steps is None:
        return max(1, round(check_range("duration", duration, 0.0, lo_open=True) / dt))
    return check_int("n_steps", n_steps, 1)


def _max_lateness(policy: OverrunPolicy, supervisor: Any, dt: float) -> float:
    """The lateness (s) past which one late command latches the cut: the policy's, else the
    supervisor's watchdog ``max_age``, else ``3.5 Ts``."""
    if policy.max_lateness is not None:
        return policy.max_lateness
    wd = getattr(getattr(getattr(supervisor, "settings", None), "watchdog", None),
                 "max_age", None)
    return float(wd) if wd is not None else 3.5 * dt


def _reset(controller: Any, supervisor: Any) -> None:
    """Reset the controller, and the supervisor when it has a ``reset``."""
    controller.reset()
    sup_reset = getattr(supervisor, "reset", None)
    if callable(sup_reset):
        sup_reset()


def _allowed(u: float, i_max: float, latched: bool) -> float:
    """What the drive may be given: a non-finite command → 0 A, then clamped to
    ``[0, i_max]``; 0 A while the overrun cut is latched."""
    if not math.isfinite(u):
        u = 0.0
    u = min(max(u, 0.0), i_max)
    return 0.0 if latched else u


@dataclass
class _OverrunLatch:
    """The overrun policy's state over a run (see the module docstring).

    Attributes
    ----------
    policy : OverrunPolicy
    threshold : float
        s; a command written later than this after its deadline is an overrun.
    max_late : float
        s; one command this late latches the cut at once.
    consecutive : int
        Overruns in a row up to the last sample.
    latched : bool
        The current cut is latched (until the end of the run).
    events : list of dict
        ``OVERRUN`` and ``OVERRUN_LATCHED`` events.
    """

    policy: OverrunPolicy
    threshold: float
    max_late: float
    consecutive: int = 0
    latched: bool = False
    events: list[dict[str, Any]] = field(default_factory=list)

    def judge(self, t: float, late: float) -> tuple[bool, bool]:
        """Account a command written ``late`` s after its deadline (nominal time ``t``, s).

        Returns
        -------
        is_over : bool
            The sample overran.
        cut_now : bool
            This sample latched the cut (the caller writes 0 A at once).
        """
        is_over = late > self.threshold
        self.consecutive = self.consecutive + 1 if is_over else 0
        if is_over:
            self.events.append({"time": t, "kind": "OVERRUN",
                                "detail": f"command written {1e3 * late:.2f} ms after the "
                                          f"deadline (limit {1e3 * self.threshold:.2f} ms)",
                                "action": "command written; counted"})
        cut_now = (not self.latched and is_over
                   and (self.consecutive >= self.policy.latch_after or late > self.max_late))
        if cut_now:
            self.latched = True
            self.events.append({
                "time": t, "kind": "OVERRUN_LATCHED",
                "detail": f"{self.consecutive} consecutive overrun(s), last {1e3 * late:.2f} ms "
                          f"late (latch after {self.policy.latch_after} or > "
                          f"{1e3 * self.max_late:.1f} ms)",
                "action": "current cut to 0 A for the rest of the run"})
        return is_over, cut_now


class _RunLog:
    """The per-sample log of a run: signals, diagnostics, timing (relative to ``t_start``)
    and the running squared tracking error."""

    def __init__(self, n: int, reference: FloatArray) -> None:
        self.n = n
        self.reference = reference
        self.cols = {c: np.full(n, np.nan) for c in ("measured", "command", "current",
                                                       "position", "temperature",
                                                       "martensite", "power")}
        self.diag: dict[str, FloatArray] = {c: np.full(n, np.nan) for c in (
            "overrun", "cut", "adc_code", "resistance", "rig_current")}
        self.tim = {c: np.full(n, np.nan) for c in TIMING_COLUMNS}
        self.n_done = 0
        self.sq_err = 0.0

    def record(self, k: int, s: Any, u_ctrl: float, u: float, *, is_over: bool,
               latched: bool, info: Any, times: tuple[float, ...]) -> None:
        """Log sample ``k``: measurement ``s``, the controller's command ``u_ctrl`` and the
        current written ``u`` (A), the overrun flags, the controller's ``info``, and
        ``times`` (s) in the order of :data:`TIMING_COLUMNS`."""
        y = float(s.measured)
        self.cols["measured"][k] = y
        self.cols["command"][k] = u_ctrl
        self.cols["current"][k] = u
        for key in ("position", "temperature", "martensite", "power"):
            self.cols[key][k] = float(s.truth.get(key, math.nan))
        diag = self.diag
        diag["overrun"][k] = float(is_over)
        diag["cut"][k] = float(latched)
        diag["adc_code"][k] = math.nan if s.adc_code is None else float(s.adc_code)
        diag["resistance"][k] = s.resistance
        diag["rig_current"][k] = s.current
        if info:
            for key, val in info.items():
                arr = diag.get(key)
                if arr is None:
                    arr = diag[key] = np.full(self.n, np.nan)
                arr[k] = float(val)
        for col, value in zip(TIMING_COLUMNS, times, strict=True):
            self.tim[col][k] = value
        self.n_done = k + 1
        e = self.reference[k] - y
        if math.isfinite(e):
            self.sq_err += e * e

    def progress(self, k: int, elapsed: float, compute: float) -> dict[str, float]:
        """The ``progress`` callback's figures after sample ``k``."""
        wake = self.tim["wake"]
        return {"elapsed": elapsed, "k": float(k), "n": float(self.n),
                "rmse": math.sqrt(self.sq_err / self.n_done),
                "period": (wake[k] - wake[k - 1]) if k else math.nan,
                "compute": compute, "overruns": float(np.nansum(self.diag["overrun"]))}
class _Loop:
    """One run's sample, in the order of the module docstring: sleep to the deadline, read,
    step the controller (and the supervisor), condition the command, write, judge the
    lateness (:class:`_OverrunLatch`), tell the controller the applied current; then, in the
    slack before the next deadline: log, report progress, let the rig prepare the next sample
    (``rig.prepare``, when it has one), evaluate the next reference preview, and collect
    garbage (``gc_in_slack``)."""

    def __init__(self, controller: Any, rig: Rig, reference: Any, supervisor: Any, *,
                 dt: float, t_nom: FloatArray, horizon: int, latch: _OverrunLatch,
                 log: _RunLog, gc_in_slack: bool,
                 progress: Callable[[dict[str, float]], None] | None,
                 progress_interval: float, spin: float) -> None:
        self.controller, self.rig, self.reference = controller, rig, reference
        self.supervisor, self.dt, self.t_nom = supervisor, dt, t_nom
        self.latch, self.log = latch, log
        self.offsets = dt * np.arange(horizon + 1)
        self.tracker = getattr(controller, "track", None)
        self.prepare = getattr(rig, "prepare", None)
        self.gc_in_slack = gc_in_slack
        self.clock = rig.clock
        self.i_max = float(rig.i_max)
        self.w_next: FloatArray | None = None
        self.progress, self.progress_interval = progress, progress_interval
        # the bounded spin needs a clock that advances by itself
        self.spin = spin if isinstance(self.clock, MonotonicClock) else 0.0
        self.next_report = progress_interval

    def _preview(self, k: int) -> FloatArray:
        return np.asarray(self.reference(self.t_nom[k] + self.offsets), dtype=float)

    def sample(self, k: int, t_start: float) -> None:
        """Run sample ``k`` of a run started at ``t_start`` (rig clock, s) and log it."""
        now = self.clock.now
        deadline = t_start + k * self.dt
        if self.spin > 0.0:
            cast(MonotonicClock, self.clock).sleep_until(deadline, spin=self.spin)
        else:
            self.clock.sleep_until(deadline)
        t_wake = now()
        s = self.rig.read()
        t_read = now()
        y = float(s.measured)
        w = self.w_next if self.w_next is not None else self._preview(k)
        c0 = time.perf_counter()
        u_ctrl = float(self.controller.step(y, w))
        u = u_ctrl
        if self.supervisor is not None:
            u = float(self.supervisor(u_ctrl, y, float(s.time - t_start)))
        compute = time.perf_counter() - c0
        # what the latch and the drive allow; the lateness is judged at the write
        u = _allowed(u, self.i_max, self.latch.latched)
        t_write = self.rig.write(u)
        late = t_write - deadline
        is_over, cut_now = self.latch.judge(float(self.t_nom[k]), late)
        if cut_now:
            self.rig.write(0.0)
            u = 0.0
        if self.tracker is not None and abs(u - u_ctrl) > 1e-9 * max(1.0, abs(u_ctrl)):
            self.tracker(u)
        # ---- the slack: nothing below delays this sample's command
        log = self.log
        log.record(k, s, u_ctrl, u, is_over=is_over, latched=self.latch.latched,
                   info=getattr(self.controller, "info", None),
                   times=(deadline - t_start, t_wake - t_start, s.time - t_start,
                          t_write - t_start, compute, late, t_read - t_wake, math.nan,
                          0.0, math.nan))
        if self.progress is not None and t_wake - t_start >= self.next_report:
            self.next_report += self.progress_interval
            self.progress(log.progress(k, t_wake - t_start, compute))
        log.tim["gc"][k] = self._slack(k, t_start)
        t_done = now()
        log.tim["after_write"][k] = t_done - t_write
        log.tim["done"][k] = t_done - t_start

    def _slack(self, k: int, t_start: float) -> float:
        """The work after sample ``k``'s write: the rig's next sample, the next reference
        preview, a young-generation collection; return the collection's time (s)."""
        t_gc = 0.0
        if k + 1 < self.t_nom.size:
            if self.prepare is not None:
                self.prepare(t_start + (k + 1) * self.dt)
            self.w_next = self._preview(k + 1)
        if self.gc_in_slack:
            count = gc.get_count()
            if count[0] >= _GC_YOUNG:
                g0 = time.perf_counter()
                gc.collect(1 if count[1] >= _GC_OLDER else 0)
                t_gc = time.perf_counter() - g0
        return t_gc


def _steal() -> float:
    """CPU time the hypervisor took from this virtual machine so far, all CPUs (s; Linux
    ``/proc/stat``; NaN elsewhere)."""
    try:
        with open("/proc/stat") as fh:
            fields = fh.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return math.nan


def _usage(rig: Rig) -> tuple[float, float, tuple[float, ...], float]:
    """Process CPU time (s), the simulated wire's own CPU time (s), the load averages and the
    machine's stolen time (s)."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return time.process_time(), float(getattr(rig, "sim_cpu_s", 0.0)), load, _steal()


def _run_stats(log: _RunLog, *, dt: float, latch: _OverrunLatch, usage0: tuple[Any, ...],
               usage1: tuple[Any, ...], wall: float, interrupted: bool, sched: dict[str, Any],
               clock: Any) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    """The completed samples' timing columns and ``timing.json``: :func:`timing_stats`, the
    latch and policy, CPU use, scheduling, clock, machine and the tracking RMSE (mm)."""
    m = log.n_done
    tim = {c: v[:m] for c, v in log.tim.items()}
    over = log.diag["overrun"][:m].astype(bool)
    policy = latch.policy
    stats = timing_stats(tim, dt, over, threshold=policy.threshold)
    stats["overruns"]["latched"] = bool(latch.latched)
    stats["overruns"]["policy"] = {"threshold": policy.threshold,
                                   "latch_after": policy.latch_after,
                                   "max_lateness_s": latch.max_late}
    cpu = usage1[0] - usage0[0]
    sim_cpu = usage1[1] - usage0[1]
    stats["cpu"] = {
        "process_s": cpu, "simulator_s": sim_cpu, "wall_s": wall,
        "process_fraction": cpu / wall if wall > 0 else math.nan,
        "loop_fraction": (cpu - sim_cpu) / wall if wall > 0 else math.nan,
        "note": "fractions of one core; loop = process minus the simulated wire's integration",
    }
    stats["interrupted"] = interrupted
    stats["scheduling"] = sched["report"]
    stats["spin_s"] = sched.get("spin_s", 0.0)
    stats["clock"] = getattr(clock, "name", type(clock).__name__)
    stats["machine"] = {"cpus": os.cpu_count(), "loadavg_start": list(usage0[2]),
                        "loadavg_end": list(usage1[2]), "steal_s": usage1[3] - usage0[3],
                        "python": sys.version.split()[0]}
    stats["rmse_mm"] = math.sqrt(log.sq_err / m) if m else math.nan
    return tim, stats


def _sim_result(log: _RunLog, t_nom: FloatArray, *, controller: Any, rig: Rig,
                reference: Any, dt: float, horizon: int, i_max: float, wall: float,
                interrupted: bool, metadata: dict[str, Any]) -> SimResult:
    """The completed samples as a :class:`~smampc.sim.SimResult` on the nominal grid."""
    m = log.n_done
    is_ref = isinstance(reference, Reference)
    return SimResult(
        time=t_nom[:m], reference=log.reference[:m],
        **{c: v[:m] for c, v in log.cols.items()},
        diagnostics={c: v[:m] for c, v in log.diag.items()},
        metadata={"dt": dt, "n_steps": m, "n_planned": log.n,
                  "controller": type(controller).__name__,
                  "controller_horizon": horizon, "plant": type(rig).__name__,
                  "reference": reference.to_dict() if is_ref
                  else {"type": getattr(reference, "__name__", type(reference).__name__)},
                  "metric_window": list(reference.window()) if is_ref else [0.0, math.inf],
                  "i_max": i_max, "interrupted": interrupted, "wall_time_s": wall,
                  **(rig.describe() if hasattr(rig, "describe") else {}), **metadata},
        events=[],
    )


def run_realtime(
    controller: Any,
    rig: Rig,
    reference: Reference | Callable[[FloatArray], FloatArray],
    *,
    dt: float,
    duration: float | None = None,
    n_steps: int | None = None,
    supervisor: Any = None,
    overrun: OverrunPolicy | None = None,
    reset: bool = True,
    progress: Callable[[dict[str, float]], None] | None = None,
    progress_interval: float = 1.0,
    realtime_priority: int | None = None,
    time_slice: float | None = None,
    spin: float | None = None,
    gc_in_slack: bool = True,
    **metadata: Any,
) -> RigRun:
    """Run ``controller`` on ``rig`` in real time at ``dt`` (see the module docstring).

    Parameters
    ----------
    controller : Controller
        ``reset()``, ``step(y, w_future) -> u`` (A), ``horizon``; optional ``info`` and
        ``track(u_applied)``.
    rig : Rig
        Started here (``rig.start()``); not closed (the caller owns it), but left at 0 A.
    reference : Reference or callable
        ``r(t)`` in mm on the nominal grid.
    dt : float
        Sample time Ts, s.
    duration, n_steps : optional
        Give exactly one: s (``n = round(duration/dt)``) or samples.
    supervisor : callable, optional
        ``supervisor(u, y, t) -> u`` (e.g. :class:`smampc.safety.Supervisor`; reset with the
        controller), called with the measurement's time relative to the start.
    overrun : OverrunPolicy, optional
    reset : bool
        Reset the controller (and supervisor) first.
    progress : callable, optional
        Called about every ``progress_interval`` s of run time with ``elapsed`` (s), ``k``,
        ``rmse`` (mm, so far), ``period`` and ``compute`` (s, last sample), ``overruns``.
    realtime_priority : int, optional
        Run the loop under ``SCHED_FIFO`` at this priority (1–99; Linux, needs root or
        CAP_SYS_NICE) with its memory locked (``mlockall``), and restore both after; if
        refused, the run goes on at the normal priority and ``timing.json`` says why.
    time_slice : float, optional
        s, in [1e-4, 0.1]; under normal scheduling, the time slice asked of the kernel for
        the loop (Linux ≥ 6.12: ``sched_setattr``'s EEVDF custom slice, unprivileged; a
        short slice lets the waking loop preempt a busy process sooner), then the kernel's
        default again.
        None: the kernel's default. Ignored under ``realtime_priority``.
    spin : float, optional
        s, in [0, 0.002]; on a wall clock (:class:`MonotonicClock`), sleep until ``spin``
        before each deadline and poll the clock up to it (absorbs wake-up latency shorter
        than ``spin``; costs ``spin / Ts`` of a core). None: ``min(0.5 ms, 0.05 Ts)`` when
        ``SCHED_FIFO`` was granted, else 0 (under normal scheduling a spin only spends the
        time slice the wake-up needs).
    gc_in_slack : bool
        Python's garbage collector: collected and frozen before the run (``gc.freeze``),
        disabled during it, and its young generations collected in the slack after a
        sample's command is written (when ≥ 700 objects are pending); re-enabled after.
        False: left as it is (its automatic collections may then land inside a sample).
    **metadata
        Added to ``result.metadata``.

    Returns
    -------
    RigRun
    """
    dt = check_range("dt", dt, 0.0, 3600.0, lo_open=True)
    n = _sample_count(dt, duration, n_steps)
    policy = OverrunPolicy() if overrun is None else overrun
    latch = _OverrunLatch(policy, policy.threshold * dt, _max_lateness(policy, supervisor, dt))
    horizon = check_int("controller.horizon", getattr(controller, "horizon", 0), 0)
    if reset:
        _reset(controller, supervisor)
    t_nom: FloatArray = dt * np.arange(n, dtype=float)
    log = _RunLog(n, np.asarray(reference(t_nom), dtype=float))
    loop = _Loop(controller, rig, reference, supervisor, dt=dt, t_nom=t_nom, horizon=horizon,
                 latch=latch, log=log, gc_in_slack=gc_in_slack, progress=progress,
                 progress_interval=progress_interval, spin=0.0)
    clock = rig.clock
    interrupted = False
    usage0 = _usage(rig)

    sched = _enter_realtime(realtime_priority, time_slice)
    if spin is None:
        spin = min(SPIN_FIFO, 0.05 * dt) if sched["restore"] is not None else 0.0
    spin = check_range("spin", spin, 0.0, 0.002)
    loop.spin = spin if isinstance(clock, MonotonicClock) else 0.0
    sched["spin_s"] = loop.spin
    gc_was_enabled = gc.isenabled()
    if gc_in_slack:
        gc.collect()
        gc.freeze()  # what set-up left is never traversed again
        gc.disable()
    try:
        rig.start()
        t_start = clock.now()
        try:
            for k in range(n):
                loop.sample(k, t_start)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            rig.write(0.0)  # the current is cut first, whatever happened
    finally:
        if gc_in_slack:
            gc.unfreeze()
            if gc_was_enabled:
                gc.enable()
        _leave_realtime(sched)
    wall = clock.now() - t_start
    tim, stats = _run_stats(log, dt=dt, latch=latch, usage0=usage0, usage1=_usage(rig),
                            wall=wall, interrupted=interrupted, sched=sched, clock=clock)
    result = _sim_result(log, t_nom, controller=controller, rig=rig, reference=reference,
                         dt=dt, horizon=horizon, i_max=loop.i_max, wall=wall,
                         interrupted=interrupted, metadata=metadata)
    source = supervisor if supervisor is not None else getattr(controller, "supervisor", None)
    all_events = latch.events + _supervisor_events(source)
    result.events = all_events
    return RigRun(result=result, timing=tim, stats=stats, interrupted=interrupted,
                  events=all_events)
