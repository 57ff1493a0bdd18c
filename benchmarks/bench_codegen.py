"""Benchmark the generated C of the real adaptive step against the peers a user would pick.

Run: ``.venv/bin/python benchmarks/bench_codegen.py [--quick]`` (``make bench``). Every row is
measured in this run on the same recorded closed-loop trace (AdaptiveGpc ↔ simulated SMA wire,
paper tuning: na = 5, nb = 4, d = 3, N1 = 4, N2 = 20, Nu = 7, λ = 0.25).

Calibrated: the run is pinned to one core and first prints the host, its load and the
calibration (``benchmarks/_calibrate.py``: dependent multiply–add, divide and sqrt latencies),
then the floor of every generated step — ``max(critical path, arithmetic instructions / 4)``
table cycles from the CasADi instruction list of the graph as it stands
(:mod:`smampc.codegen._floor`), in ns on this host. Every timing row gives its median, min,
p99 and max and its ratio to the floor of the step it computes (``× floor``); the ratio, not
the nanoseconds, is what compares across hosts and loads.

Rows
----
* C (``templates/bench_main.c``, ``RUNS`` runs of ``REPEATS`` repeats of the 2 000-sample trace;
  every step timed alone with the cycle counter: the median over the runs of each run's median,
  the largest p99 and max; "min" is the smallest mean per step of a tight loop over the whole
  trace (no timer between steps). Single-step medians are what a preemption cannot move (a
  preempted step is one outlier), where a loop's mean is not; the spread of the run medians is
  printed, so whether two runs agree within 5 % is visible; the bench program also times a
  dependent multiply–add pair between its repeats, and every C row is given a second ratio,
  against its floor at the clock of its own run): unconstrained double/float, -O2,
  -O3 -march=native and -O3 -march=native -ffp-contract=fast (never -ffast-math); the
  previous default step (EFRA + Householder law) as a named baseline; the current-limited
  step (active-set QP in C);
* the parts of the unconstrained step, each generated and timed alone (where the time goes):
  ``pre`` (validation, UD RLS with nets, model check), the default law (difference equations,
  normal equations) and the Diophantine + Householder law;
* ctypes ``CompiledController.step`` from Python (call overhead = it − the C loop);
* the Python bindings of the same step: the compiled extension module of
  :mod:`smampc.codegen._native` called directly, CasADi's own ``casadi.external`` of the
  CasADi-generated C, and the CasADi virtual machine (``graph.step``);
* ``AdaptiveGpc.step`` in Python (closed form with the compiled backend and with the CasADi
  fallback; QP with OSQP);
* a straightforward numpy implementation of the same step (Bierman UD RLS, Schur–Cohn check,
  Diophantine recursion, G, ``numpy.linalg.solve``; without the estimator's safety nets);
* OSQP from Python on the same QP (setup once, ``update(Px, q)`` + ``solve`` per step), and
  OSQP's own C timers (update + solve) for the same calls;
* do-mpc's linear MPC on the same model and horizon (skipped if do-mpc is not installed).

After the table, where the unconstrained -O2 step's machine instructions go, load-independent
(``benchmarks/_machine.py``, where valgrind and objdump exist): instructions per step by
function (callgrind), per table cycle at the median, and each function's code bytes, stack
frame, spill stores and reloads.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from _calibrate import calibrate, floor_line, floor_ns, floors, header, load, pin_to_one_core
from _machine import machine_lines

from smampc.adaptive import (
    AdaptiveGpc,
    AdaptiveGpcSettings,
    build_step_function,
    default_start_model,
)
from smampc.adaptive.graph import schur_cohn_reflections
from smampc.codegen import (
    CompiledController,
    build_constrained_step_function,
    build_host,
    generate,
)
from smampc.codegen._build import STRICT_FLAGS
from smampc.codegen._generate import templates_dir
from smampc.codegen._native import StepBackend, compile_step
from smampc.gpc.constrained import ConstrainedGpc
from smampc.identification import SafetyNets
from smampc.model import Carima
from smampc.plant import SmaActuator
from smampc.sim import simulate_closed_loop

S = AdaptiveGpcSettings()


def initial_model(s: AdaptiveGpcSettings = S) -> Carima:
    """The default start-up model: pole 0.98, DC gain 10 mm/A."""
    return default_start_model(s)


def reference(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    return np.where(t < 15.0, np.where(t < 7.5, 2.0, 4.0),
                    3.0 + 1.2 * np.sin(2.0 * np.pi * (t - 15.0) / 20.0))


def record(n: int) -> dict[str, np.ndarray]:
    """(y, w, x before) of a closed loop AdaptiveGpc ↔ SmaActuator."""
    ctrl = AdaptiveGpc(initial_model(), S)
    ys, ws, xs = [], [], []

    class Rec:
        horizon = ctrl.horizon

        def reset(self) -> None:
            ctrl.reset()

        def step(self, y: float, w: np.ndarray) -> float:
            ys.append(y)
            ws.append(np.array(w))
            xs.append(ctrl.x.copy())
            return ctrl.step(y, w)

    simulate_closed_loop(Rec(), SmaActuator(seed=11), reference, n_steps=n)
    return {"y": np.array(ys), "w": np.array(ws), "x": np.array(xs)}


#: C timings: runs of the bench program × repeats of the trace in each run
RUNS, REPEATS = 5, 60

Stats = tuple[float, float, float, float]  # median, min, p99, max (ns)


def per_call_ns(fn: Callable[[int], Any], n: int, repeats: int) -> Stats:
    """(median, min, p99, max) of the single-call times of ``fn(0 … n−1)``, ``repeats``
    passes, ns (perf_counter_ns around each call; its own ≈ 0.1 µs included)."""
    times = []
    clock = time.perf_counter_ns
    for _ in range(repeats):
        for k in range(n):
            t0 = clock()
            fn(k)
            times.append(clock() - t0)
    a = np.array(times, dtype=float)
    return (float(np.median(a)), float(a.min()), float(np.percentile(a, 99)), float(a.max()))


#: spread of the run medians of each C row, (max − min) / median
SPREADS: dict[str, float] = {}
#: per run of each C row: (step median, tight-loop min, multiply–add pair median measured in
#: the bench program between its repeats), ns
IN_RUN: dict[str, list[tuple[float, float, float]]] = {}


def c_loop(gen_dir: Path, build: Path, csv: Path, *, opt: str, extra: tuple[str, ...] = (),
           runs: int = RUNS, repeats: int = REPEATS) -> tuple[Stats, Path]:
    b = build_host(gen_dir, build, opt=opt, extra_flags=extra, replay=False,
                   extra_programs={"bench": [templates_dir() / "bench_main.c"]})
    # separate runs of the program (this shared VM has bursts that can double one run): the
    # median of their medians, the min of their minima, the max of their p99 and max
    meds, lows, p99s, maxs, pair_med = [], [], [], [], []
    for _ in range(runs):
        out = subprocess.run([str(b.executables["bench"]), str(csv), str(repeats)],
                             capture_output=True, text=True, check=True).stdout
        kv = dict(item.split("=") for item in out.split())
        meds.append(float(kv["step_median_ns"]))
        lows.append(float(kv["min_ns"]))
        p99s.append(float(kv["step_p99_ns"]))
        maxs.append(float(kv["step_max_ns"]))
        pair_med.append(float(kv["madd_median_ns"]))
    med = statistics.median(meds)
    SPREADS[str(build.name)] = (max(meds) - min(meds)) / med
    IN_RUN[str(build.name)] = list(zip(meds, lows, pair_med, strict=True))
    return (med, min(lows), max(p99s), max(maxs)), b.shared_library


_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "part.h"
@DATA@
static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}
int main(void) {
  static casadi_real w[@SZW@ + 1], res_buf[@NRES@ + 1];
  static casadi_int iw[@SZIW@ + 1];
  const casadi_real *arg[@SZARG@ + 1];
  casadi_real *res[@SZRES@ + 1];
  static double t[101];
  volatile double sink = 0;
  int r, k, i;
  @ARGS@
  for (i = 0; i < @SZRES@; ++i) res[i] = res_buf;
  for (r = 0; r < 101; ++r) {
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < 2000; ++k) { part(arg, res, iw, w, 0); sink += res_buf[0]; }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    t[r] = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / 2000.0;
  }
  qsort(t, 101, sizeof t[0], cmp);
  printf("median_ns=%.2f min_ns=%.2f p99_ns=%.2f max_ns=%.2f sink=%g\n", t[50], t[0], t[99],
         t[100], (double)sink);
  return 0;
}
"""


def time_part(fn: Any, inputs: list[np.ndarray], root: Path, name: str) -> Stats:
    """A CasADi Function generated alone and timed in a C loop (-O2) on fixed inputs."""
    f = ca.Function("part", fn.sx_in(), fn.call(fn.sx_in()))
    cg = ca.CodeGenerator("part.c", {"with_header": True, "casadi_int": "int"})
    cg.add(f)
    d = root / name
    d.mkdir()
    cg.generate(str(d) + "/")
    data, args = [], []
    for i, v in enumerate(inputs):
        vals = ", ".join(repr(float(x)) for x in np.atleast_1d(v)) or "0"
        data.append(f"static const casadi_real in{i}[] = {{{vals}}};")
        args.append(f"arg[{i}] = in{i};")
    src = (_DRIVER.replace("@DATA@", "\n".join(data)).replace("@ARGS@", " ".join(args))
           .replace("@SZW@", str(f.sz_w())).replace("@SZIW@", str(f.sz_iw()))
           .replace("@SZARG@", str(f.sz_arg())).replace("@SZRES@", str(f.sz_res()))
           .replace("@NRES@", str(max(f.nnz_out(i) for i in range(f.n_out())))))
    (d / "driver.c").write_text(src)
    exe = d / "drv"
    subprocess.run(["gcc", "-std=c99", "-O2", "-w", f"-I{d}", str(d / "driver.c"),
                    str(d / "part.c"), "-lm", "-o", str(exe)], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    kv = dict(item.split("=") for item in out.split())
    return (float(kv["median_ns"]), float(kv["min_ns"]), float(kv["p99_ns"]),
            float(kv["max_ns"]))


# ---------------------------------------------------------------- a straightforward numpy step
class NumpyAdaptiveGpc:
    """The same sample in plain numpy: validate, Bierman UD RLS (eq. 13 on increments, eq. 15),
    Schur–Cohn/DC-gain model check, Diophantine recursion, G and f, eq. 41 by ``solve``, clamp.
    No estimator safety nets (dead zone, projection, bounded covariance)."""

    def __init__(self, model: Carima, s: AdaptiveGpcSettings) -> None:
        self.s = s
        n = s.na + s.nb
        self.theta = model.theta.copy()
        self.theta_law = self.theta.copy()
        self.U = np.eye(n)
        self.D = np.full(n, s.p0)
        self.y_hist = np.zeros(s.na + 1)
        self.du_hist = np.zeros(s.nb + s.delay)
        self.u_prev = 0.0
        self.primed = False

    def _ud(self, phi: np.ndarray, dy: float) -> None:
        lam, U, D = self.s.forgetting, self.U, self.D
        n = phi.size
        e = dy - phi @ self.theta
        f = U.T @ phi
        g = D * f
        alpha = lam
        k = np.zeros(n)
        for j in range(n):
            a_prev = alpha
            alpha = alpha + f[j] * g[j]
            D[j] = D[j] * a_prev / (alpha * lam)
            pj = -f[j] / a_prev
            col = U[:j, j].copy()
            U[:j, j] = col + pj * k[:j]
            k[:j] = k[:j] + g[j] * col
            k[j] = g[j]
        self.theta = self.theta + k / alpha * e

    def _law(self, theta: np.ndarray, y_past: np.ndarray, w: np.ndarray) -> float:
        s = self.s
        a = np.r_[1.0, theta[: s.na]]
        b = theta[s.na :]
        at = np.convolve(a, [1.0, -1.0])
        F = np.zeros((s.n2 + 1, s.na + 1))
        E = np.zeros((s.n2 + 1, s.n2))
        F[1] = -at[1:]
        E[1, 0] = 1.0
        for j in range(1, s.n2):
            f0 = F[j, 0]
            E[j + 1] = E[j]
            E[j + 1, j] = f0
            F[j + 1, :-1] = F[j, 1:] - f0 * at[1:-1]
            F[j + 1, -1] = -f0 * at[-1]
        rows = range(s.n1, s.n2 + 1)
        nk = s.delay + 1
        G = np.zeros((len(rows), s.nu))
        fr = np.zeros(len(rows))
        du_past = self.du_hist
        for r, j in enumerate(rows):
            eb = np.convolve(E[j, :j], b)
            for i in range(eb.size):
                lag = j - nk - i  # Δu(t + lag)
                if lag >= 0:
                    if lag < s.nu:
                        G[r, lag] += eb[i]
                elif -lag - 1 < du_past.size:
                    fr[r] += eb[i] * du_past[-lag - 1]
            fr[r] += F[j] @ y_past
        H = G.T @ G + s.move_weight * np.eye(s.nu)
        return float(np.linalg.solve(H, G.T @ (w - fr))[0])

    def step(self, y: float, w_future: np.ndarray) -> float:
        s = self.s
        valid = np.isfinite(y) and s.y_min <= y <= s.y_max
        if valid and not self.primed:
            self.y_hist[:] = y
            self.primed = True
        y_used = y if valid else self.y_hist[0]
        if valid:
            phi = np.r_[-(self.y_hist[:-1] - self.y_hist[1:]),
                        self.du_hist[s.delay : s.delay + s.nb]]
            self._ud(phi, y_used - self.y_hist[0])
            ks = schur_cohn_reflections(list(self.theta[: s.na]))
            a_sum = 1.0 + self.theta[: s.na].sum()
            dc = s.gain_sign * self.theta[s.na :].sum() / max(a_sum, 1e-3)
            if (np.all(np.isfinite(self.theta)) and max(abs(k) for k in ks) <= s.max_reflection
                    and s.dc_gain_min <= dc <= s.dc_gain_max):
                self.theta_law = self.theta.copy()
        du = self._law(self.theta_law, np.r_[y_used, self.y_hist[: s.na]],
                       w_future[s.n1 : s.n2 + 1]) if valid else 0.0
        u = float(np.clip(self.u_prev + du, s.u_min, s.u_max))
        self.du_hist = np.r_[u - self.u_prev, self.du_hist[:-1]]
        if self.primed:
            self.y_hist = np.r_[y_used, self.y_hist[:-1]]
        self.u_prev = u
        return u


# ---------------------------------------------------------------- do-mpc (optional)
def arx_state_space(model: Carima) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shift-register state space of ``A y = B u(t − nk)``: x = [y(t) … y(t−na+1),
    u(t−1) … u(t−m)], ``x⁺ = A x + B u``, ``y = C x``."""
    na, nb, nk = model.na, model.nb, model.nk
    m = max(nk + nb - 2, 0)
    n = na + m
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    A[0, :na] = -model.a[1:]
    for i in range(nb):  # b_i u(t + 1 − nk − i) = b_i u(t − L)
        lag = nk - 1 + i
        if lag == 0:
            B[0, 0] += model.b[i]
        else:
            A[0, na + lag - 1] += model.b[i]
    for i in range(1, na):
        A[i, i - 1] = 1.0
    if m:
        B[na, 0] = 1.0
        for i in range(1, m):
            A[na + i, na + i - 1] = 1.0
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return A, B, C


def do_mpc_row(model: Carima, s: AdaptiveGpcSettings, n_calls: int
               ) -> tuple[float, float] | None:
    """do-mpc's MPC (IPOPT) on the same ARX model and horizon, or None without do-mpc."""
    with warnings.catch_warnings():
        # do-mpc warns at import about its optional extras, and its setup() calls numpy on
        # CasADi values (CasADi ≥ 3.8's FutureWarning): noise in this table, not ours to fix
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", FutureWarning)
        return _do_mpc_row(model, s, n_calls)


def _do_mpc_row(model: Carima, s: AdaptiveGpcSettings, n_calls: int
                ) -> Stats | None:
    try:
        import do_mpc
    except ImportError:
        return None
    A, B, C = arx_state_space(model)
    nx = A.shape[0]
    m = do_mpc.model.Model("discrete")
    x = m.set_variable("_x", "x", (nx, 1))
    u = m.set_variable("_u", "u", (1, 1))
    r = m.set_variable("_tvp", "r")
    m.set_rhs("x", ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u))
    m.setup()
    mpc = do_mpc.controller.MPC(m)
    mpc.settings.n_horizon = s.n2
    mpc.settings.t_step = s.dt
    mpc.settings.store_full_solution = False
    mpc.settings.supress_ipopt_output()
    err = ca.mtimes(ca.DM(C), x) - r
    mpc.set_objective(mterm=err**2, lterm=err**2)
    mpc.set_rterm(u=s.move_weight)
    mpc.bounds["lower", "_u", "u"] = s.u_min
    mpc.bounds["upper", "_u", "u"] = s.u_max
    tvp = mpc.get_tvp_template()

    def tvp_fun(t_now: float) -> Any:
        tvp["_tvp", :, "r"] = 3.0
        return tvp

    mpc.set_tvp_fun(tvp_fun)
    mpc.setup()
    mpc.x0 = np.zeros((nx, 1))
    mpc.set_initial_guess()
    state = {"x": np.zeros((nx, 1))}

    def call(k: int) -> None:
        uu = mpc.make_step(state["x"])
        state["x"] = A @ state["x"] + B @ np.asarray(uu).reshape(1, 1)

    return per_call_ns(call, n_calls, 1)


def external_step(step: Any, root: Path) -> Any:
    """CasADi's own binding of compiled code: the step generated by CasADi, built as a shared
    library and loaded with ``casadi.external``."""
    d = root / "external"
    d.mkdir()
    cg = ca.CodeGenerator("ext.c", {"with_header": False})
    cg.add(step)
    cg.generate(str(d) + os.sep)
    so = d / "ext.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-fPIC", "-shared", "-w", str(d / "ext.c"),
                    "-lm", "-o", str(so)], check=True)
    return ca.external(step.name(), str(so))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer Python calls (CI smoke)")
    args = ap.parse_args()
    pinned = pin_to_one_core()
    cal = calibrate()
    print(header(cal, pinned))
    n = 2000
    n_py = 200 if args.quick else 1000
    tr = record(n)
    y, w, xs = tr["y"], tr["w"], tr["x"]
    step, man = build_step_function(S, initial_model())
    cstep, cman = build_constrained_step_function(S, initial_model())
    # the previous default, same trace: EFRA (O(n³) re-factorisation) + Householder law
    s_old = dataclasses.replace(
        S,
        nets=SafetyNets.sma_default(S.na, dc_gain_min=S.dc_gain_min * 1.01,
                                    dc_gain_max=S.dc_gain_max / 1.01, covariance="efra"),
        law_solver="householder",
    )
    old_step, old_man = build_step_function(s_old, initial_model(s_old))
    graph = AdaptiveGpc(initial_model(), S).graph
    from smampc.gpc import gpc_graph
    from smampc.gpc.graph import first_move_function

    lean = first_move_function(S.na, S.nb, S.delay, S.n1, S.n2, S.nu, S.move_weight)
    law_qr = gpc_graph(S.na, S.nb, S.delay, S.n1, S.n2, S.nu, S.move_weight).law
    fl = floors({"step": step, "old": old_step, "pre": graph.pre, "law": lean,
                 "law_qr": law_qr, "con_pre": cstep.pre, "con_post": cstep.post})
    print("floors of the generated steps (the graphs as they stand):")
    for key, label in (("step", "unconstrained step"), ("old", "EFRA + Householder step"),
                       ("pre", "part: pre"), ("law", "part: law (normal eqs.)"),
                       ("law_qr", "part: law (Householder)"),
                       ("con_pre", "current-limited: pre (before QP)"),
                       ("con_post", "current-limited: post (after QP)")):
        print(floor_line(label, fl[key], cal))
    # the current-limited step's floor: pre and post in sequence (the QP solver is not a graph)
    con_cycles = max(fl["con_pre"].critical_path + fl["con_post"].critical_path,
                     (fl["con_pre"].n_arithmetic + fl["con_post"].n_arithmetic) / 4)
    floor_of = {"step": floor_ns(fl["step"], cal), "old": floor_ns(fl["old"], cal),
                "pre": floor_ns(fl["pre"], cal), "law": floor_ns(fl["law"], cal),
                "law_qr": floor_ns(fl["law_qr"], cal), "con": con_cycles * cal.cycle_ns}
    print(f"  current-limited pre + post in sequence (QP excluded): floor {con_cycles:.0f} cy "
          f"= {floor_of['con']:.1f} ns")
    rows: list[tuple[str, Stats, str]] = []
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="smampc_bench_") as tmp:
        root = Path(tmp)
        csv = root / "trace.csv"
        csv.write_text("".join(",".join(repr(float(v)) for v in [y[k], *w[k]]) + "\n"
                               for k in range(n)))
        gd = generate(step, man, root / "gen_double")
        gf = generate(step, man, root / "gen_float", precision="float")
        gc = generate(cstep, cman, root / "gen_con")
        ns, lib = c_loop(gd.out_dir, root / "b_d", csv, opt="-O2")
        # the same -O2 build with the replay program, for the load-independent counts
        machine = machine_lines(
            build_host(gd.out_dir, root / "b_prof", opt="-O2").executables["replay"], csv, n,
            ns[0], cal.cycle_ns, fl["step"].n_arithmetic)
        rows.append(("C loop: unconstrained step, double, gcc -O2", ns, "step"))
        rows.append(("C loop: unconstrained step, double, -O3 -march=native",
                     c_loop(gd.out_dir, root / "b_d3", csv, opt="-O3",
                            extra=("-march=native",))[0], "step"))
        rows.append(("C loop: unconstrained step, double, -O3 -march=native -ffp-contract=fast",
                     c_loop(gd.out_dir, root / "b_d3f", csv, opt="-O3",
                            extra=("-march=native", "-ffp-contract=fast"))[0], "step"))
        rows.append(("C loop: unconstrained step, float, gcc -O2",
                     c_loop(gf.out_dir, root / "b_f", csv, opt="-O2")[0], "step"))
        go = generate(old_step, old_man, root / "gen_old")
        rows.append(("C loop: EFRA + Householder step (previous default), double, -O2",
                     c_loop(go.out_dir, root / "b_o", csv, opt="-O2")[0], "old"))
        ns_con, lib_con = c_loop(gc.out_dir, root / "b_c", csv, opt="-O2")
        rows.append(("C loop: current-limited step (active-set QP), -O2", ns_con, "con"))
        # where the time goes: the halves generated and timed alone
        p0 = np.array(man["p0"])
        k_mid = n // 2
        rows.append(("  part: pre (validate, UD RLS + nets, check), C",
                     time_part(graph.pre, [xs[k_mid], np.array([y[k_mid]]), p0], root, "pre"),
                     "pre"))
        pre = graph.pre(xs[k_mid], y[k_mid], p0)
        law_in = [np.array(pre[1]).ravel(), np.array(pre[2]).ravel(),
                  np.array(pre[3]).ravel(), w[k_mid][S.n1 : S.n2 + 1]]
        rows.append(("  part: GPC law (difference eqs., normal eqs.: the default), C",
                     time_part(lean, law_in, root, "law"), "law"))
        rows.append(("  part: GPC law (Diophantine, G, f, Householder QR), C",
                     time_part(law_qr, law_in, root, "law_qr"), "law_qr"))
        ctl = CompiledController(lib, gd.manifest)
        rows.append(("ctypes CompiledController.step from Python",
                     per_call_ns(lambda k: ctl.step(y[k], w[k]), n, 3), "step"))
        ctl_c = CompiledController(lib_con, gc.manifest)
        rows.append(("ctypes CompiledController.step, current-limited",
                     per_call_ns(lambda k: ctl_c.step(y[k], w[k]), n, 3), "con"))
        # the Python bindings of the same step Function, on the recorded states
        x_in = [np.ascontiguousarray(v) for v in xs]
        w_in = [np.ascontiguousarray(v[: graph.n_w]) for v in w]
        p_in = np.array(man["p0"])
        native = compile_step(step, cache=root / "native")
        assert native is not None
        rows.append(("compiled extension (smampc.codegen._native), one step call",
                     per_call_ns(lambda k: native(x_in[k], y[k], w_in[k], p_in), n, 3), "step"))
        ext = external_step(step, root)
        rows.append(("casadi.external of CasADi's generated C, one call",
                     per_call_ns(lambda k: ext(x_in[k], y[k], w_in[k], p_in), n_py, 1), "step"))
        rows.append(("CasADi virtual machine (graph.step), one call",
                     per_call_ns(lambda k: step(x_in[k], y[k], w_in[k], p_in), n_py, 1), "step"))
        os.environ["SMAMPC_CACHE_DIR"] = str(root / "native")
        py_c = AdaptiveGpc(initial_model(), S)
        py_c._step_fn = StepBackend(py_c.graph.step, mode="compiled")
        rows.append(("AdaptiveGpc.step (Python, closed form, compiled backend)",
                     per_call_ns(lambda k: py_c.step(y[k], w[k]), n, 3), "step"))
    py = AdaptiveGpc(initial_model(), S)
    py._step_fn = StepBackend(py.graph.step, mode="casadi")
    rows.append(("AdaptiveGpc.step (Python, closed form, CasADi backend)",
                 per_call_ns(lambda k: py.step(y[k], w[k]), n_py, 1), "step"))
    pyq = AdaptiveGpc(initial_model(), dataclasses.replace(S, law="qp"))
    rows.append(("AdaptiveGpc.step (Python, QP with OSQP)",
                 per_call_ns(lambda k: pyq.step(y[k], w[k]), n_py, 1), "con"))
    npc = NumpyAdaptiveGpc(initial_model(), S)
    rows.append(("straightforward numpy step", per_call_ns(lambda k: npc.step(y[k], w[k]),
                                                            n_py, 1), "step"))
    # OSQP from Python on the same QP: model update (Px) + vectors (q) + solve every step
    cg = ConstrainedGpc(initial_model(), n1=S.n1, n2=S.n2, nu=S.nu,
                        move_weight=S.move_weight, u_min=S.u_min, u_max=S.u_max)
    qp_in = []
    for k in range(n_py):
        out = graph.pre(xs[k], y[k], p0)
        qp_in.append((np.array(out[1]).ravel(), np.array(out[2]).ravel(),
                       np.array(out[3]).ravel(), w[k][S.n1 : S.n2 + 1],
                       float(np.array(out[0]).ravel()[graph.layout["u_prev"].start])))
    data = [tuple(np.array(v).ravel() for v in cg.qp_data(*a)) for a in qp_in]
    solver = cg._solver
    c_times: list[float] = []

    def osqp_call(k: int) -> None:
        px, q, _ax, lo, hi = data[k]
        solver.update(Px=px, q=q, l=lo, u=hi)
        res = solver.solve(raise_error=False)
        c_times.append(res.info.update_time + res.info.solve_time)

    rows.append(("OSQP from Python on the same QP (update + solve)",
                 per_call_ns(osqp_call, n_py, 1), "con"))
    ct_ = 1e9 * np.array(c_times)
    rows.append(("  OSQP's own C timers (update + solve)",
                 (float(np.median(ct_)), float(ct_.min()), float(np.percentile(ct_, 99)),
                  float(ct_.max())), "con"))
    dm = do_mpc_row(initial_model(), S, 20 if args.quick else 100)
    if dm is None:
        notes.append("do-mpc: skipped (not installed; pip install 'smampc[bench]')")
    else:
        rows.append(("do-mpc MPC make_step (IPOPT), same ARX model/horizon", dm, "con"))

    print(f"trace: {n} samples of AdaptiveGpc ↔ SmaActuator; paper tuning "
          f"(na={S.na}, nb={S.nb}, d={S.delay}, N1={S.n1}, N2={S.n2}, Nu={S.nu}); "
          f"load average now {load()}")
    print(f"C rows: {RUNS} runs × {REPEATS} repeats × {n} steps; median, p99, max of single steps "
          "(rdtsc), min = fastest tight-loop mean over the trace; Python rows: single calls "
          "(perf_counter_ns), min = fastest call")
    wn = max(len(name) for name, _, _ in rows)
    print(f"{'implementation':{wn}s} {'median ns':>11s} {'min ns':>10s} {'p99 ns':>11s} "
          f"{'max ns':>12s} {'floor ns':>9s} {'× floor':>8s} {'min×floor':>9s}")
    for name, (med, low, p99, mx), fkey in rows:
        f = floor_of[fkey]
        print(f"{name:{wn}s} {med:11.1f} {low:10.1f} {p99:11.1f} {mx:12.1f} {f:9.1f} "
              f"{med / f:8.2f} {low / f:9.2f}")
    # the C rows against the clock they ran at: the pair timed inside the bench program between
    # its repeats (the header's calibration is the fastest of 101 runs at another moment; a
    # shared host's clock and contention change between the two, by up to ≈ 20 % here)
    print("C rows against the floor at the clock of their own run (multiply–add pair timed in "
          "the bench program between repeats, table cycle = its median / 6; each run's ratio, "
          "the median and the smallest over the runs):")
    own: dict[str, float] = {}
    for (name, _stats, fkey), per_run in zip(rows, IN_RUN.values(), strict=False):
        cycles = floor_of[fkey] / cal.cycle_ns
        r_med = statistics.median(m / (cycles * p / 6.0) for m, _lo, p in per_run)
        r_min = min(lo / (cycles * p / 6.0) for _m, lo, p in per_run)
        pairs = [p for _m, _lo, p in per_run]
        own.setdefault(fkey, r_med)
        print(f"  {name:{wn - 2}s} pair {min(pairs):.3f}–{max(pairs):.3f} ns: median "
              f"{r_med:.2f} × floor, min {r_min:.2f} × floor")
    spread = ", ".join(f"{k} {100 * v:.1f} %" for k, v in SPREADS.items())
    print(f"spread of the {RUNS} run medians per C row, (max − min)/median: {spread}")
    base = rows[0][1]
    ratio = base[0] / floor_of["step"]
    ratio_run = own["step"]
    print(f"unconstrained C step at -O2: median {base[0]:.0f} ns = {ratio:.2f} × floor "
          f"({'met' if ratio <= 2.0 else 'not met'}: target ≤ 2 × floor), min "
          f"{base[1] / floor_of['step']:.2f} × floor, p99 {base[2]:.0f} ns, max {base[3]:.0f} ns; "
          f"against the clock of its own run {ratio_run:.2f} × floor "
          f"({'met' if ratio_run <= 2.0 else 'not met'})")
    if machine:
        print("where the time goes, unconstrained C step at -O2 (load-independent counts):")
        print("\n".join(machine))
    py_med = dict((r[0], r[1]) for r in rows)[
        "AdaptiveGpc.step (Python, closed form, compiled backend)"][0]
    print(f"AdaptiveGpc.step with the compiled backend: median {py_med / 1e3:.1f} µs "
          f"({'met' if py_med <= 20e3 else 'not met'}: target ≤ 20 µs)")
    for note in notes:
        print(note)
    print("flags: " + " ".join(STRICT_FLAGS) + " (no -ffast-math anywhere); "
          f"load average at the end {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
