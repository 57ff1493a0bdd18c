"""The event log of the generated C controller (issue 8): a fixed ring buffer in smampc_state.

The log is checked against what Python's :class:`~smampc.adaptive.AdaptiveGpc` reports on the
same closed-loop trace (bad measurements injected): rejections exactly at the samples Python
rejected, one latch per fault, a limited command exactly where Python's ``u_request`` lies
outside ``[u_min, u_max]``; the ring keeps the newest ``SMAMPC_EVENT_LOG_SIZE`` events.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

from smampc.adaptive import build_step_function
from smampc.adaptive.graph import DIAG_NAMES
from smampc.codegen import (
    EVENT_KINDS,
    CompiledController,
    build_constrained_step_function,
    build_host,
    generate,
    reference_step_function,
)
from smampc.safety import UNPOWERED
from tests.conftest import require_tool
from tests.test_codegen_real import SETTINGS, initial_model, record_trace

COL = {k: i for i, k in enumerate(DIAG_NAMES)}
BIG_LOG = 4096  # -DSMAMPC_EVENT_LOG_SIZE for the build that keeps a whole trace's events
#: the fault-latch trace: three NaNs in a row latch (latch_after = 3), plus isolated rejections
LATCH_BAD = {40: 40.0, 90: math.nan, 91: math.inf, 92: math.nan, 150: -3.0}


# ============================================================================ fixtures
@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    step, man = build_step_function(SETTINGS, initial_model())
    return generate(step, man, tmp_path_factory.mktemp("ev_gen"), precision="double")


@pytest.fixture(scope="module")
def builds(tmp_path_factory, gen):
    """Strict (-std=c99 -Wall -Wextra -Werror -pedantic) gcc builds: default log size, a
    large log and a 4-entry log (the size overridden with -D)."""
    require_tool("gcc")
    root = tmp_path_factory.mktemp("ev_build")
    out = {}
    for name, flags in (("default", ()), ("big", (f"-DSMAMPC_EVENT_LOG_SIZE={BIG_LOG}",)),
                        ("tiny", ("-DSMAMPC_EVENT_LOG_SIZE=4",))):
        out[name] = build_host(gen.out_dir, root / name, compiler="gcc", extra_flags=flags,
                               replay=False)
    return out


def controller(builds, gen, name: str) -> CompiledController:
    return CompiledController(builds[name].shared_library, gen.manifest)


@pytest.fixture(scope="module")
def recorded():
    return record_trace()


@pytest.fixture(scope="module")
def latch_recorded():
    return record_trace(n=200, bad=LATCH_BAD)


def replay(ctl: CompiledController, rec: dict[str, np.ndarray]) -> None:
    ctl.reset(history=UNPOWERED)  # the recorded trace's start (record_trace)
    for k in range(len(rec["y"])):
        ctl.step(rec["y"][k], rec["w"][k])
        assert ctl.status == 0


def expected_events(rec: dict[str, np.ndarray]) -> list[tuple[int, str, float]]:
    """The log that Python's per-step diagnostics imply (independent of the C wrapper)."""
    d, y, u = rec["diag"], rec["y"], rec["u"]
    out: list[tuple[int, str, float]] = []
    fault_prev = 0.0
    for k in range(len(y)):
        if d[k, COL["measurement_ok"]] == 0.0:
            out.append((k, "measurement_rejected", float(y[k])))
        f = d[k, COL["fault"]]
        if f == 1.0 and fault_prev == 0.0:
            out.append((k, "fault_latched", float(y[k])))
        fault_prev = f
        if d[k, COL["model_ok"]] == 0.0:
            out.append((k, "model_rejected", float(d[k, COL["dc_gain"]])))
        if u[k] != d[k, COL["u_request"]]:
            out.append((k, "command_limited", float(d[k, COL["u_request"]])))
    return out


def assert_same_events(got: list[tuple[int, str, float]],
                       want: list[tuple[int, str, float]]) -> None:
    assert [(k, kind) for k, kind, _ in got] == [(k, kind) for k, kind, _ in want]
    for (_, _, a), (_, _, b) in zip(got, want, strict=True):
        assert (math.isnan(a) and math.isnan(b)) or a == b or abs(a - b) <= 1e-9 * abs(b)


def of_kind(events: list[tuple[int, str, float]], kind: str) -> list[tuple[int, float]]:
    return [(k, v) for k, kd, v in events if kd == kind]


# ============================================================================ tests
def test_log_matches_python_diagnostics_on_bad_sample_trace(builds, gen, recorded):
    ctl = controller(builds, gen, "big")
    assert ctl.event_log_size == BIG_LOG
    replay(ctl, recorded)
    ev = ctl.events()
    assert ctl.event_count == len(ev) < BIG_LOG
    # the rejected samples, at their indices, with the value received
    y = recorded["y"]
    rejected = of_kind(ev, "measurement_rejected")
    bad = [k for k in range(len(y)) if not (math.isfinite(y[k])
                                            and SETTINGS.y_min <= y[k] <= SETTINGS.y_max)]
    assert [k for k, _ in rejected] == bad and len(bad) == 7
    for k, v in rejected:
        assert v == y[k] or (math.isnan(v) and math.isnan(y[k]))
    # limited commands exactly where Python's applied command is not its request (the drive's
    # range, and the thermal trip of the worst-case start and the thermal cap)
    ureq = recorded["diag"][:, COL["u_request"]]
    outside = np.flatnonzero(recorded["u"] != ureq)
    limited = of_kind(ev, "command_limited")
    assert [k for k, _ in limited] == outside.tolist() and len(outside) > 20
    np.testing.assert_allclose([v for _, v in limited], ureq[outside], rtol=1e-9)
    assert not of_kind(ev, "fault_latched") and not of_kind(ev, "nonfinite")
    assert_same_events(ev, expected_events(recorded))


def test_default_ring_keeps_the_newest_32(builds, gen, recorded):
    big, small = controller(builds, gen, "big"), controller(builds, gen, "default")
    replay(big, recorded)
    replay(small, recorded)
    assert small.event_log_size == 32
    assert small.event_count == big.event_count > 32
    assert_same_events(small.events(), big.events()[-32:])


def test_fault_latched_once_then_rearm(builds, gen, latch_recorded):
    rec = latch_recorded
    assert np.any(rec["diag"][:, COL["fault"]] == 1.0)
    ctl = controller(builds, gen, "big")
    replay(ctl, rec)
    ev = ctl.events()
    assert [k for k, _ in of_kind(ev, "measurement_rejected")] == [40, 90, 91, 92, 150]
    latched = of_kind(ev, "fault_latched")
    assert len(latched) == 1 and latched[0][0] == 92 and math.isnan(latched[0][1])
    # latched: zero current although the law asks for more → limited from 92 on
    lim = [k for k, _ in of_kind(ev, "command_limited")]
    assert all(k in lim for k in range(92, 200) if rec["diag"][k, COL["u_request"]] != 0.0)
    assert_same_events(ev, expected_events(rec))
    # re-arm: one cleared event carrying the next sample's index, then the fault flag is 0
    n = ctl.event_count
    ctl.rearm()
    assert ctl.event_count == n + 1 and ctl.events()[-1] == (200, "fault_cleared", 0.0)
    ctl.rearm()  # nothing latched any more: no second event
    assert ctl.event_count == n + 1
    ctl.step(2.0, rec["w"][-1])
    assert ctl.diag[COL["fault"]] == 0.0 and not of_kind(ctl.events()[n + 1:], "fault_latched")


def test_fault_cleared_through_set_x_is_logged_at_next_step(builds, gen, latch_recorded):
    ctl = controller(builds, gen, "big")
    replay(ctl, latch_recorded)
    lay = {s.name: s for s in gen.manifest.x}
    x = ctl.x.astype(float)
    x[lay["fault"].offset] = 0.0
    x[lay["reject_run"].offset] = 0.0
    ctl.set_x(x)
    n = ctl.event_count
    ctl.step(2.0, latch_recorded["w"][-1])
    assert (200, "fault_cleared", 0.0) in ctl.events()[n:]


def test_ring_wraparound_and_accessor_bounds(builds, gen, recorded):
    tiny, big = controller(builds, gen, "tiny"), controller(builds, gen, "big")
    assert tiny.event_log_size == 4
    w = recorded["w"][0]
    for ctl in (tiny, big):
        ctl.reset()
        for k in range(21):  # every other sample above y_max: 10 isolated rejections
            ctl.step(40.0 + k if k % 2 else 2.0, w)
    full = big.events()
    assert of_kind(full, "measurement_rejected") == [(k, 40.0 + k) for k in range(1, 21, 2)]
    assert tiny.event_count == big.event_count == len(full) >= 10
    assert tiny.events() == full[-4:]  # the newest four, oldest first
    # the C accessor: index 3 is the newest, index 4 is out of range
    out = tiny._event_t()
    lib, st = tiny._lib, tiny._state_addr
    assert lib.smampc_event_get(st, 3, ctypes.byref(out)) == 0
    assert (out.step, EVENT_KINDS[out.kind], out.value) == full[-1]
    assert lib.smampc_event_get(st, 4, ctypes.byref(out)) == 5  # SMAMPC_E_RANGE
    assert lib.smampc_event_get(None, 0, ctypes.byref(out)) == 1  # SMAMPC_E_NULL
    assert lib.smampc_event_count(None) == 0
    tiny.reset()  # smampc_init clears the log
    assert tiny.event_count == 0 and tiny.events() == []


def test_nonfinite_core_output_is_logged_stand_in_step(tmp_path):
    """The stand-in step of test_codegen.py (other diagnostic names; the fault flag only in x):
    the guarded wrapper still compiles strictly, logs the latch from x, and logs the
    SMAMPC_E_NONFINITE path when the covariance overflows (state not committed)."""
    require_tool("gcc")
    nw = 4
    step, man = reference_step_function(nw=nw)
    g = generate(step, man, tmp_path / "gen")
    b = build_host(g.out_dir, tmp_path / "build", compiler="gcc", replay=False)
    ctl = CompiledController(b.shared_library, g.manifest)
    w = np.full(nw, 2.0)
    for _ in range(3):
        ctl.step(math.nan, w)
    assert ctl.get("x", "fault")[0] == 1.0
    assert ctl.events() == [(2, "fault_latched", pytest.approx(math.nan, nan_ok=True))]
    ctl.reset()
    x = g.manifest.x0.copy()
    x[2] = x[4] = 1e308  # a covariance on the edge of overflow (as in test_codegen.py)
    x[5] = 1e200
    _poke_x(ctl, x)  # set_x refuses it (outside the physical ranges)
    assert ctl.step(1.0, w) == 0.0 and ctl.status == 3  # SMAMPC_E_NONFINITE
    assert ctl.events() == [(0, "nonfinite", 0.0)]


def test_constrained_qp_fallback_logged(tmp_path, recorded):
    """max_iter = 1: every QP with an active limit hits the cap → fallback level 1 each time."""
    require_tool("gcc")
    step, man = build_constrained_step_function(SETTINGS, initial_model(), max_iter=1)
    g = generate(step, man, tmp_path / "gen")
    b = build_host(g.out_dir, tmp_path / "build", compiler="gcc", replay=False,
                   extra_flags=(f"-DSMAMPC_EVENT_LOG_SIZE={BIG_LOG}",))
    ctl = CompiledController(b.shared_library, g.manifest)
    col = {s.name: s.offset for s in g.manifest.diag}
    levels = []
    for k in range(len(recorded["y"])):
        ctl.step(recorded["y"][k], recorded["w"][k])
        levels.append(float(ctl.diag[col["qp_fallback"]]))
    fb = of_kind(ctl.events(), "qp_fallback")
    want = [(k, lv) for k, lv in enumerate(levels) if lv > 0]
    assert fb == want and len(want) >= 20


def _poke_x(ctl, x) -> None:
    """Write ``x`` straight into the C state's memory, bypassing smampc_set_x's range check:
    a corrupted RAM image (what SMAMPC_E_NONFINITE guards against), which no API write can
    produce since states are range-checked."""
    ptr = ctl._lib.smampc_x(ctl._state_addr)  # the current buffer (test-only access)
    buf = (ctl._real * ctl.manifest.nx).from_address(ptr)
    for i, v in enumerate(np.asarray(x, dtype=float)):
        buf[i] = v
