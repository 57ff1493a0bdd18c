"""The current-limited adaptive step in C (``smampc codegen --constrained``) vs Python.

The C variant is the adaptive graph's ``pre`` half, the QP data of
:class:`smampc.gpc.constrained.ConstrainedGpc` rewritten in the absolute currents (a box QP), the
exact active-set solver ``smampc_box_qp`` in C, the fallback chain and the ``post`` half.
It is checked (1) solver alone against an independent exact method (bounded-variable least
squares, scipy's BVLS, on the Cholesky factor) on random box QPs; (2) every step of a recorded
closed loop of ``AdaptiveGpc(law="qp")`` (OSQP) on the SMA wire, with the C state re-synced
to Python's before each step: C ≡ BVLS to rounding, C ≈ OSQP within OSQP's tolerance;
(3) the fallback chain against Python's on forced failures.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from smampc.adaptive import AdaptiveGpc
from smampc.codegen import (
    CONSTRAINED_DIAG_NAMES,
    CompiledController,
    build_constrained_step_function,
    build_host,
    codegen_main,
    generate,
)
from tests.conftest import require_tool
from tests.test_codegen_real import (
    BAD_SAMPLES,
    SETTINGS,
    initial_model,
    reference,
)

N_QP = 400
SETTINGS_QP = dataclasses.replace(SETTINGS, law="qp")
COL = {k: i for i, k in enumerate(CONSTRAINED_DIAG_NAMES)}


def exact_box_qp(H: np.ndarray, g: np.ndarray, lb: float, ub: float) -> np.ndarray:
    """Independent exact solution: min ½vᵀHv + gᵀv = ½‖Rv + R⁻ᵀg‖² + c over the box (BVLS)."""
    R = np.linalg.cholesky(H).T
    sol = lsq_linear(R, -np.linalg.solve(R.T, g), bounds=(lb, ub), method="bvls", tol=1e-15)
    return np.asarray(sol.x)


# ============================================================================ fixtures
@pytest.fixture(scope="session")
def con_step():
    return build_constrained_step_function(SETTINGS, initial_model())


@pytest.fixture(scope="session")
def con_build(tmp_path_factory, con_step):
    require_tool("gcc")
    step, man = con_step
    root = tmp_path_factory.mktemp("con")
    g = generate(step, man, root / "gen")
    b = build_host(g.out_dir, root / "build", compiler="gcc")
    return g, b


@pytest.fixture
def con_ctl(con_build):
    g, b = con_build
    return CompiledController(b.shared_library, g.manifest)


@pytest.fixture(scope="session")
def qp_recorded():
    """Closed loop AdaptiveGpc(law="qp") ↔ SmaActuator (OSQP in Python), bad samples injected;
    per step: (y, w, x before, u, x after, diag)."""
    from smampc.plant import SmaActuator
    from smampc.sim import simulate_closed_loop

    ctrl = AdaptiveGpc(initial_model(), SETTINGS_QP)
    rows: list[tuple] = []

    class Rec:
        horizon = ctrl.horizon

        @property
        def info(self):
            return ctrl.info

        def reset(self):
            ctrl.reset(temperature=25.0)  # the wire starts at ambient, a known temperature
            rows.clear()

        def step(self, y, w):
            y_in = BAD_SAMPLES.get(len(rows), y)
            x_before = ctrl.x.copy()
            u = ctrl.step(y_in, w)
            rows.append((y_in, np.array(w), x_before, u, ctrl.x.copy(),
                         np.array([ctrl.info[k] for k in CONSTRAINED_DIAG_NAMES[:-1]])))
            return u

    simulate_closed_loop(Rec(), SmaActuator(seed=11), reference, n_steps=N_QP)
    return rows


# ============================================================================ the solver alone
def _box_qp_fn(con_build):
    lib = ctypes.CDLL(str(con_build[1].shared_library))
    fn = lib.smampc_box_qp
    dp = ctypes.POINTER(ctypes.c_double)
    ip = ctypes.POINTER(ctypes.c_int)
    fn.argtypes = [ctypes.c_int, dp, dp, dp, dp, ctypes.c_int, dp, dp, ip, ip]
    fn.restype = ctypes.c_int

    def solve(H, g, lb, ub, max_iter=25):
        n = g.size
        arrs = [np.ascontiguousarray(a, dtype=float) for a in (H.T, g, lb, ub)]
        v = np.zeros(n)
        work = np.zeros(n * n + 3 * n)
        iw = np.zeros(2 * n, dtype=np.intc)
        it = ctypes.c_int()
        ptr = [a.ctypes.data_as(dp) for a in arrs]
        st = fn(n, *ptr, max_iter, v.ctypes.data_as(dp), work.ctypes.data_as(dp),
                iw.ctypes.data_as(ip), ctypes.byref(it))
        return st, v, it.value

    return solve


def test_box_qp_equals_bvls_on_random_problems(con_build, rng):
    solve = _box_qp_fn(con_build)
    iters = []
    for _ in range(400):
        n = int(rng.integers(1, 9))
        A = rng.normal(size=(n + 3, n))
        H = A.T @ A + 0.05 * np.eye(n)
        g = rng.normal(scale=3.0, size=n)
        lo, hi = -rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)
        st, v, it = solve(H, g, np.full(n, lo), np.full(n, hi), max_iter=3 * n + 4)
        assert st == 1
        ref = exact_box_qp(H, g, lo, hi)
        np.testing.assert_allclose(v, ref, rtol=0, atol=1e-9)
        assert np.all(v >= lo) and np.all(v <= hi)
        iters.append(it)
    assert max(iters) <= 3 * 8 + 4
    print(f"\n[box QP] iterations on 400 random problems: median {np.median(iters):g}, "
          f"max {max(iters)}")


def test_box_qp_statuses(con_build):
    solve = _box_qp_fn(con_build)
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    g = np.array([-10.0, 10.0])
    st, v, _ = solve(H, g, np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    assert st == 1 and np.allclose(v, exact_box_qp(H, g, 0.0, 1.0))
    st, v, it = solve(H, g, np.zeros(2), np.ones(2), max_iter=1)
    assert st == -2 and it == 1 and np.all((v >= 0) & (v <= 1))  # cap hit: still feasible
    assert solve(H, g, np.array([1.0, 0.0]), np.array([0.0, 1.0]))[0] == -3  # lb > ub
    assert solve(H, g, np.array([np.nan, 0.0]), np.ones(2))[0] == -3
    assert solve(-H, g, np.zeros(2), np.ones(2))[0] == -7  # not positive definite
    assert solve(H, np.array([np.nan, 0.0]), np.zeros(2), np.ones(2))[0] == -7


# ============================================================================ the real trace
def test_c_step_equals_exact_qp_and_osqp_per_step(con_ctl, con_step, qp_recorded):
    """Re-synced per step: C ≡ the exact QP solution; C ≈ Python/OSQP within its tolerance."""
    step, man = con_step
    p0 = np.array(man["p0"])
    lay = AdaptiveGpc(initial_model(), SETTINGS).layout
    up_i = lay["u_prev"].start
    dev_exact, dev_osqp, active, n_solved = [], [], 0, 0
    for y, w, x_before, u_py, x_py, d_py in qp_recorded:
        con_ctl.set_x(x_before)
        u_c = con_ctl.step(y, w)
        d_c = con_ctl.diag
        assert con_ctl.status == 0
        assert math.isfinite(u_c) and SETTINGS.u_min <= u_c <= SETTINGS.u_max
        pre = step.pre(x_before, y, w, p0)
        gate = np.array(pre[1]).ravel()
        if not (gate[0] > 0.5 and gate[1] < 0.5):
            assert d_c[COL["qp_status"]] == 0 and d_py[COL["qp_status"]] == 0
            assert u_c == u_py
            continue
        n_solved += 1
        assert d_c[COL["qp_status"]] == 1 and d_c[COL["qp_fallback"]] == 0
        H = np.array(pre[3]).reshape(SETTINGS.nu, SETTINGS.nu)
        v = exact_box_qp(H, np.array(pre[4]).ravel(), SETTINGS.u_min, SETTINGS.u_max)
        up = float(np.array(pre[0]).ravel()[up_i])
        u_exact = float(np.clip(v[0], SETTINGS.u_min, SETTINGS.u_max))
        if d_c[COL["thermal_trip"]] > 0.5 or d_c[COL["thermal_cap"]] < u_exact:
            assert u_c <= d_c[COL["thermal_cap"]] + 1e-15  # the thermal protection acts here
            continue
        active += bool(np.any((v <= SETTINGS.u_min + 1e-12) | (v >= SETTINGS.u_max - 1e-12)))
        dev_exact.append(abs(u_c - u_exact))
        dev_osqp.append(abs(u_c - u_py))
        assert up == x_before[up_i]
        # the rest of the state and the estimator diagnostics are the graph's: identical
        est = slice(0, lay["y_hist"].start)
        np.testing.assert_array_equal(con_ctl.x[est], x_py[est])
    dev_exact_a, dev_osqp_a = np.array(dev_exact), np.array(dev_osqp)
    print(f"\n[constrained C] {n_solved} QPs, {active} with active current limits; "
          f"|u_C − u_exact| max {dev_exact_a.max():.3g} A; |u_C − u_OSQP| median "
          f"{np.median(dev_osqp_a):.3g}, 99th pct {np.quantile(dev_osqp_a, 0.99):.3g}, "
          f"max {dev_osqp_a.max():.3g} A")
    assert active >= 50  # the limits really are active on this trace
    assert dev_exact_a.max() <= 1e-9
    # OSQP (eps 1e-7, warm-started) agrees to its tolerance; feasibility_tol = 1e-4 A
    assert np.median(dev_osqp_a) <= 1e-6
    assert np.quantile(dev_osqp_a, 0.99) <= 1e-4


def test_capped_solver_falls_back_to_clipped_closed_form(tmp_path, qp_recorded):
    """max_iter = 1: every QP with an active limit fails → fallback 1, the clipped closed-form
    law, i.e. exactly the closed-form adaptive step (Python's AdaptiveGpc, law="closed")."""
    require_tool("gcc")
    step, man = build_constrained_step_function(SETTINGS, initial_model(), max_iter=1)
    g = generate(step, man, tmp_path / "gen")
    b = build_host(g.out_dir, tmp_path / "build", compiler="gcc", replay=False)
    ctl = CompiledController(b.shared_library, g.manifest)
    closed = AdaptiveGpc(initial_model(), SETTINGS)
    fallbacks = []
    for y, w, *_ in qp_recorded:
        # re-synced: the estimator's model check has a knife edge (the nets project the DC
        # gain onto the very bound the check tests), so 1e-16 apart may decide differently
        ctl.set_x(closed.x)
        u_c = ctl.step(y, w)
        u_py = closed.step(y, w)
        assert abs(u_c - u_py) <= 1e-9 * max(1.0, abs(u_py))
        np.testing.assert_allclose(ctl.x, closed.x, rtol=1e-9, atol=1e-12)
        fallbacks.append(ctl.diag[COL["qp_fallback"]])
        if ctl.diag[COL["qp_fallback"]] == 1:
            assert ctl.diag[COL["qp_status"]] == -2
    assert fallbacks.count(1.0) >= 50


def test_fallback_chain_matches_python(con_ctl, qp_recorded):
    """Non-finite QP data (a poisoned output history): previous plan shifted, then zero current
    — the same levels, in the same order, as Python's ConstrainedGpc."""
    py = AdaptiveGpc(initial_model(), SETTINGS_QP)
    py.reset(temperature=25.0)  # as the recording: a wire known to be at ambient
    con_ctl.reset()
    con_ctl.set_temperature(25.0)
    for y, w, *_ in qp_recorded[:150]:
        con_ctl.step(y, w)
        py.step(y, w)
    lay = py.layout
    levels_c, levels_py = [], []
    y, w = qp_recorded[150][0], qp_recorded[150][1]
    for _ in range(SETTINGS.nu + 2):
        # poison the output history before every step: finite, but f and q overflow
        xc = con_ctl.x.astype(float)
        xc[lay["y_hist"]] = 1e308
        _poke_x(con_ctl, xc)  # (a corrupted state: set_x range-checks)
        xp = py.x.copy()
        xp[lay["y_hist"]] = 1e308
        py.x = xp
        py._x_seen = xp.copy()  # the same corruption, unseen by the written-state check
        u_c = con_ctl.step(y, w)
        u_py = py.step(y, w)
        levels_c.append(float(con_ctl.diag[COL["qp_fallback"]]))
        levels_py.append(py.info["qp_fallback"])
        assert math.isfinite(u_c) and SETTINGS.u_min <= u_c <= SETTINGS.u_max
        # the state is huge but finite: the C keeps stepping as Python does (its state check
        # once summed the entries, overflowed, and cut to 0 A). The shifted plans are OSQP's
        # (Python) and the exact QP's (C), equal to ≈ 1e-6 A on this recording
        assert con_ctl.status == 0
        assert abs(u_c - u_py) <= 1e-5
    assert levels_c == levels_py
    assert levels_c == [2.0] * (SETTINGS.nu - 1) + [3.0] * 3


def test_codegen_main_constrained_builds(tmp_path, capsys):
    make = require_tool("make")
    import subprocess

    assert codegen_main(tmp_path / "c", constrained=True) == 0
    assert "wrote" in capsys.readouterr().out
    text = (tmp_path / "c" / "lib" / "smampc.h").read_text()
    assert "#define SMAMPC_CONSTRAINED 1" in text and "#define SMAMPC_NU 7" in text
    proc = subprocess.run([make, "-C", str(tmp_path / "c"), "CC=gcc", "CFLAGS=-O2 -Werror"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with pytest.raises(ValueError, match="du_max"):
        build_constrained_step_function(dataclasses.replace(SETTINGS, du_max=0.05))


def _poke_x(ctl, x) -> None:
    """Write ``x`` straight into the C state's memory, bypassing smampc_set_x's range check:
    a corrupted RAM image (what SMAMPC_E_NONFINITE guards against), which no API write can
    produce since states are range-checked."""
    ptr = ctl._lib.smampc_x(ctl._state_addr)  # the current buffer (test-only access)
    buf = (ctl._real * ctl.manifest.nx).from_address(ptr)
    for i, v in enumerate(np.asarray(x, dtype=float)):
        buf[i] = v
