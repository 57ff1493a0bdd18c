"""The compiled backend of AdaptiveGpc (``smampc.codegen._native``) against CasADi, to the bit.

A closed loop of AdaptiveGpc on the CasADi backend against the simulated SMA wire, with bad
samples injected (``tests/test_codegen_real.py``'s trace), is replayed by an AdaptiveGpc on the
compiled backend: command, whole state and diagnostics must have the same bits at every step.
Also: the automatic switch in the middle of a run, the cache (in ``tmp_path``; keyed by the
graph), the fallback without a compiler, and the checks of the extension's arguments.
"""

from __future__ import annotations

import dataclasses
import subprocess
from typing import Any

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings
from smampc.codegen import _native
from smampc.codegen._native import StepBackend, cache_dir, compile_step, native_available
from smampc.safety import UNPOWERED
from tests.conftest import REQUIRE_ALL
from tests.test_codegen_real import SETTINGS, initial_model, record_trace


@pytest.fixture(autouse=True, scope="module")
def _needs_native():
    """Skip without a C compiler or Python.h (fail under SMAMPC_REQUIRE_ALL=1, as CI runs)."""
    if not native_available():
        msg = "no C compiler or no Python.h for this interpreter (python3-dev)"
        if REQUIRE_ALL:
            pytest.fail(msg + " (SMAMPC_REQUIRE_ALL=1 turns this skip into a failure)")
        pytest.skip(msg)


def bits(a: Any) -> np.ndarray:
    """The IEEE bit patterns of a float64 array (−0.0 ≠ 0.0, NaN payloads compared)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


@pytest.fixture(scope="module")
def trace() -> dict[str, np.ndarray]:
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SMAMPC_BACKEND", "casadi")
        return record_trace()


@pytest.fixture(autouse=True)
def _fresh(tmp_path, monkeypatch):
    """Every test: its own cache under tmp_path, nothing loaded or counted yet."""
    monkeypatch.setenv("SMAMPC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(_native, "_LOADED", {})
    monkeypatch.setattr(_native, "_STEPS_SEEN", {})


def replay(ctrl: AdaptiveGpc, tr: dict[str, np.ndarray]) -> tuple[list[str], dict[str, Any]]:
    ctrl.reset(history=UNPOWERED)  # the recorded trace's start (record_trace)
    names, us, xs, ds = [], [], [], []
    for y, w in zip(tr["y"], tr["w"], strict=True):
        us.append(ctrl.step(float(y), w))
        names.append(ctrl.backend)
        xs.append(ctrl.x.copy())
        ds.append(np.array(list(ctrl.info.values())))
    return names, {"u": np.array(us), "x": np.array(xs), "diag": np.array(ds)}


def assert_same_bits(got: dict[str, Any], tr: dict[str, np.ndarray]) -> None:
    for key in ("u", "x", "diag"):
        assert got[key].shape == tr[key].shape, key
        diff = np.argwhere(bits(got[key]) != bits(tr[key]))
        assert diff.size == 0, f"{key} differs first at {diff[0]}"


def test_trace_is_demanding(trace):
    # rejections, a latch-free run of bad samples, RLS updates and clamping all occur
    assert np.isnan(trace["y"]).sum() >= 3
    assert 0.0 < np.mean(trace["diag"][:, 4]) < 1.0  # rls_updated: some steps, not all
    assert trace["u"].max() > 0.0


def test_compiled_backend_equals_casadi_to_the_bit(trace, monkeypatch):
    monkeypatch.setenv("SMAMPC_BACKEND", "compiled")
    ctrl = AdaptiveGpc(initial_model(), SETTINGS)
    names, got = replay(ctrl, trace)
    assert set(names) == {"compiled"}
    assert_same_bits(got, trace)


def test_auto_mode_switches_in_the_middle_of_a_run_without_a_trace(trace, monkeypatch):
    monkeypatch.delenv("SMAMPC_BACKEND", raising=False)
    monkeypatch.setattr(_native, "COMPILE_AFTER_STEPS", 150)
    ctrl = AdaptiveGpc(initial_model(), SETTINGS)
    names, got = replay(ctrl, trace)
    assert names[:149] == ["casadi"] * 149 and set(names[149:]) == {"compiled"}
    assert_same_bits(got, trace)
    # the next controller with the same graph finds the module in the cache: compiled at once
    monkeypatch.setattr(_native, "_LOADED", {})
    again = AdaptiveGpc(initial_model(), SETTINGS)
    again.step(float(trace["y"][0]), trace["w"][0])
    assert again.backend == "compiled"


def test_cache_is_keyed_by_the_graph_and_reused(tmp_path, monkeypatch):
    graph = AdaptiveGpc(initial_model(), SETTINGS).graph
    first = compile_step(graph.step)
    assert first is not None
    assert first.path.parent == tmp_path / "cache" / "compiled-steps"
    # a fresh process (nothing loaded) loads the cached module without calling the compiler
    monkeypatch.setattr(_native, "_LOADED", {})
    calls: list[Any] = []
    real_run = subprocess.run

    def spy(cmd, *a, **k):
        calls.append(cmd)
        return real_run(cmd, *a, **k)

    monkeypatch.setattr(_native.subprocess, "run", spy)
    second = compile_step(graph.step)
    assert second is not None and second.path == first.path
    assert not [c for c in calls if "-shared" in c or "-bundle" in c]
    # a changed graph is another module
    other = AdaptiveGpc(initial_model(), dataclasses.replace(SETTINGS, move_weight=0.5)).graph
    third = compile_step(other.step)
    assert third is not None and third.path != first.path and third.digest != first.digest


def test_cache_directory_is_the_users(tmp_path, monkeypatch):
    monkeypatch.delenv("SMAMPC_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    if _native.sys.platform not in ("darwin", "win32"):
        assert cache_dir() == tmp_path / "xdg" / "smampc" / "compiled-steps"
    monkeypatch.setenv("SMAMPC_CACHE_DIR", str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine" / "compiled-steps"


def test_fallback_without_a_compiler(trace, tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.delenv("SMAMPC_BACKEND", raising=False)
    monkeypatch.setattr(_native, "COMPILE_AFTER_STEPS", 1)
    assert not native_available()
    ctrl = AdaptiveGpc(initial_model(), SETTINGS)
    short = {k: v[:40] for k, v in trace.items()}
    names, got = replay(ctrl, short)
    assert set(names) == {"casadi"}
    assert_same_bits(got, short)
    with pytest.raises(RuntimeError, match="compiler"):
        StepBackend(ctrl.graph.step, mode="compiled")


def test_arguments_are_checked(trace):
    ctrl = AdaptiveGpc(initial_model(), SETTINGS)
    step = compile_step(ctrl.graph.step)
    assert step is not None
    x, w, p = ctrl.x, trace["w"][0][: ctrl.graph.n_w], SETTINGS.limits
    u, xn, dg = step(x, 2.0, w, p)
    ref = ctrl.graph.step(x, 2.0, w, p)
    assert bits([u]) == bits([float(ref[0])])
    assert np.array_equal(bits(xn), bits(np.asarray(ref[1]).ravel()))
    assert np.array_equal(bits(dg), bits(np.asarray(ref[2]).ravel()))
    # other dtypes and containers are converted, to the same bits
    u32, *_ = step(list(x), 2.0, tuple(w), p.astype(np.float32).astype(np.float64))
    assert u32 == u
    with pytest.raises(ValueError, match="input 0 must be"):
        step(x[:-1], 2.0, w, p)
    with pytest.raises(ValueError, match="input 2 must be"):
        step(x, 2.0, np.append(w, 0.0), p)
    with pytest.raises(ValueError, match="input 3 must be"):
        step(x, 2.0, w, p[:2])
    with pytest.raises((TypeError, ValueError)):
        step(x, "two", w, p)
    with pytest.raises(ValueError, match="mode"):
        StepBackend(ctrl.graph.step, mode="fast")
    with pytest.raises(TypeError, match="SX Function"):
        compile_step("step")


def test_settings_other_than_the_paper_tuning(monkeypatch):
    # a small model, a slew limit: the compiled and the CasADi backend agree step by step
    s = AdaptiveGpcSettings(na=1, nb=1, delay=0, n1=1, n2=10, nu=3, dc_gain_max=10, du_max=0.05)
    from smampc.model import Carima

    m = Carima([1.0, -0.9], [0.05], delay=0, dt=0.1)
    monkeypatch.setenv("SMAMPC_BACKEND", "casadi")
    a = AdaptiveGpc(m, s)
    monkeypatch.setenv("SMAMPC_BACKEND", "compiled")
    b = AdaptiveGpc(m, s)
    rng = np.random.default_rng(0)
    for k in range(200):
        y = float(rng.uniform(-1.0, 12.0)) if k % 17 else float("nan")
        w = np.full(11, 2.0 + np.sin(0.05 * k))
        assert bits([a.step(y, w)]) == bits([b.step(y, w)])
        assert np.array_equal(bits(a.x), bits(b.x))
    assert b.backend == "compiled"


def test_qp_law_halves_compiled_equal_casadi(monkeypatch):
    # law="qp": the halves around OSQP (pre, post, post_thermal) compiled, same bits
    s = dataclasses.replace(SETTINGS, law="qp")
    monkeypatch.setenv("SMAMPC_BACKEND", "casadi")
    a = AdaptiveGpc(initial_model(s), s)
    monkeypatch.setenv("SMAMPC_BACKEND", "compiled")
    b = AdaptiveGpc(initial_model(s), s)
    assert (a.backend, b.backend) == ("casadi", "compiled")
    ref = np.where(np.arange(120) < 60, 2.0, 4.0)
    y = 0.0
    for k in range(120):
        w = np.full(SETTINGS.n2 + 1, ref[k])
        y_in = float("nan") if k == 70 else y
        ua, ub = a.step(y_in, w), b.step(y_in, w)
        assert bits([ua]) == bits([ub]), k
        assert np.array_equal(bits(a.x), bits(b.x)), k
        assert np.array_equal(bits(list(a.info.values())), bits(list(b.info.values()))), k
        y = 0.9 * y + 2.0 * ua  # a crude first-order wire, the same for both
    # a multi-output Function alone: the outputs in CasADi's order and sizes
    pre = compile_step(a.graph.pre)
    outs = pre(a.x, 2.5, s.limits)
    want = a.graph.pre(a.x, 2.5, s.limits)
    assert len(outs) == len(want) == 11
    for o, r in zip(outs, want, strict=True):
        assert np.array_equal(bits(o), bits(np.asarray(r, dtype=float).ravel()))
