"""Generated C controller on the host: strict compilers, equivalence, safety, determinism.

The step Function is :func:`smampc.codegen.reference_step_function` (a genuine scalar RLS +
model-inverse law with validation, clamp, slew and a latched fault); every compiled result is
compared with the same CasADi Function evaluated in Python.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from smampc.codegen import (
    STRICT_FLAGS,
    CompiledController,
    CompileError,
    build_host,
    codegen_main,
    generate,
    parse_replay_output,
    reference_step_function,
)
from smampc.codegen._cli import resolve_step_function
from tests.conftest import require_tool, run_valgrind

NW = 5
N_TRACE = 300


# ============================================================================ fixtures
@pytest.fixture(scope="session")
def step_and_manifest():
    return reference_step_function(nw=NW)


@pytest.fixture(scope="session")
def generated(tmp_path_factory, step_and_manifest):
    """Generated directories for both precisions."""
    step, man = step_and_manifest
    root = tmp_path_factory.mktemp("gen")
    return {p: generate(step, man, root / p, precision=p) for p in ("double", "float")}


@pytest.fixture(scope="session")
def gcc_builds(tmp_path_factory, generated):
    require_tool("gcc")
    root = tmp_path_factory.mktemp("gcc")
    return {p: build_host(g.out_dir, root / p, compiler="gcc") for p, g in generated.items()}


def _trace(seed: int, n: int, *, bad: bool) -> tuple[np.ndarray, np.ndarray]:
    """A recorded-style trace: y from a first-order wire-like response, w piecewise constant."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(1.0, 6.0, size=n // 40 + 2)
    r = np.repeat(levels, 40)[: n + NW]
    w = np.stack([r[k : k + NW] for k in range(n)])
    y = np.empty(n)
    pos, u = 0.0, 0.0
    for k in range(n):
        pos = 0.9 * pos + 1.5 * u + rng.normal(0.0, 0.02)
        y[k] = pos
        u = float(np.clip(u + 0.05 * (w[k, 0] - pos), 0.0, 0.85))
    if bad:
        idx = rng.choice(np.arange(20, n), size=12, replace=False)
        y[idx[:4]] = np.nan
        y[idx[4:6]] = np.inf
        y[idx[6:8]] = -np.inf
        y[idx[8:10]] = 50.0  # above y_max
        y[idx[10:]] = -5.0  # below y_min
    return y, w


def _python_run(step, man, y, w):
    """The step Function evaluated by CasADi in Python: (u, x, diag) per step."""
    x = np.array(man["x0"], dtype=float)
    p = np.array(man["p0"], dtype=float)
    us, xs, ds = [], [], []
    for k in range(len(y)):
        u, x_next, d = step(x, y[k], w[k], p)
        x = np.array(x_next, dtype=float).ravel()
        us.append(float(u))
        xs.append(x)
        ds.append(np.array(d, dtype=float).ravel())
    return np.array(us), np.array(xs), np.array(ds)


def _c_run(ctl: CompiledController, y, w):
    ctl.reset()
    us, xs, ds = [], [], []
    for k in range(len(y)):
        us.append(ctl.step(y[k], w[k]))
        xs.append(ctl.x.astype(float))
        ds.append(ctl.diag.astype(float))
    return np.array(us), np.array(xs), np.array(ds)


def _csv(path: Path, y, w) -> Path:
    with path.open("w") as f:
        f.write("# y, w_1..w_NW\n")
        for k in range(len(y)):
            f.write(",".join(repr(float(v)) for v in [y[k], *w[k]]) + "\n")
    return path


# ============================================================================ manifest / API
def test_manifest_rejects_bad_slices(step_and_manifest, tmp_path):
    step, man = step_and_manifest
    overlap = dict(man, x=[{"name": "a", "offset": 0, "size": 3},
                           {"name": "b", "offset": 2, "size": 2}])
    with pytest.raises(ValueError, match="overlaps"):
        generate(step, overlap, tmp_path / "a")
    outside = dict(man, p=[{"name": "gain", "offset": 8, "size": 2}])
    with pytest.raises(ValueError, match=r"gain.*outside the allowed range \[0, 9\)"):
        generate(step, outside, tmp_path / "b")
    bad_name = dict(man, diag=[{"name": "2bad", "offset": 0, "size": 1}])
    with pytest.raises(ValueError, match="name='2bad'"):
        generate(step, bad_name, tmp_path / "c")
    with pytest.raises(ValueError, match="x0 has 3 values; NX = 9"):
        generate(step, dict(man, x0=[0.0, 0.0, 0.0]), tmp_path / "d")
    with pytest.raises(ValueError, match="NW=4 in the manifest"):
        generate(step, dict(man, NW=4), tmp_path / "e")
    with pytest.raises(ValueError, match="precision='half'"):
        generate(step, man, tmp_path / "f", precision="half")
    assert not any(tmp_path.iterdir())


def test_step_contract_checked(tmp_path):
    import casadi as ca

    x = ca.SX.sym("x", 2)
    y = ca.SX.sym("y")
    f = ca.Function("f", [x, y], [y, x], ["x", "y"], ["u", "x_next"])
    with pytest.raises(ValueError, match="contract"):
        generate(f, {"NW": 0}, tmp_path)
    with pytest.raises(TypeError, match=r"casadi\.Function"):
        generate(lambda v: v, {"NW": 0}, tmp_path)


def test_header_has_slices_and_fast_math_guard(generated):
    text = generated["double"].header.read_text()
    assert "#define SMAMPC_X_THETA_OFFSET 0" in text
    assert "#define SMAMPC_X_THETA_SIZE 2" in text
    assert "#define SMAMPC_P_I_MAX_OFFSET 1" in text
    assert "#define SMAMPC_DIAG_VALID_OFFSET 0" in text
    assert "#error" in text and "__FINITE_MATH_ONLY__" in text
    assert re.search(r"#define SMAMPC_NX 9\b", text)
    assert "malloc" not in generated["double"].source.read_text()


# ============================================================================ compilers
def test_gcc_strict_build(gcc_builds):
    b = gcc_builds["double"]
    for flag in STRICT_FLAGS:
        assert flag in b.flags
    assert b.shared_library.is_file() and b.executables["replay"].is_file()


def test_clang_strict_build_matches_gcc(tmp_path, generated, gcc_builds, rng):
    require_tool("clang")
    b = build_host(generated["double"].out_dir, tmp_path, compiler="clang")
    y, w = _trace(3, 120, bad=True)
    u_clang, x_clang, _ = _c_run(CompiledController(b.shared_library,
                                                    generated["double"].manifest), y, w)
    u_gcc, x_gcc, _ = _c_run(CompiledController(gcc_builds["double"].shared_library,
                                                generated["double"].manifest), y, w)
    np.testing.assert_allclose(u_clang, u_gcc, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(x_clang, x_gcc, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("flag", ["-ffast-math", "-ffinite-math-only"])
def test_refuses_finite_math(tmp_path, generated, flag):
    require_tool("gcc")
    with pytest.raises(CompileError, match="finite-math") as info:
        build_host(generated["double"].out_dir, tmp_path, compiler="gcc", extra_flags=[flag])
    assert "#error" in info.value.stderr


def test_library_has_no_writable_globals(tmp_path, generated):
    """No mutable static data: nm lists no data/bss/common symbols in the object."""
    cc = require_tool("gcc")
    nm = require_tool("nm")
    obj = tmp_path / "smampc.o"
    subprocess.run([cc, *STRICT_FLAGS, "-O2", "-c", str(generated["double"].source), "-o",
                    str(obj)], check=True)
    syms = subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout
    writable = [ln for ln in syms.splitlines() if re.search(r"\s[BbDdCcGgSs]\s", ln)]
    assert writable == []
    assert re.search(r"\sT smampc_step$", syms, re.M)


# ============================================================================ equivalence
@pytest.mark.parametrize("bad", [False, True], ids=["clean", "with_bad_samples"])
def test_c_equals_casadi_function(gcc_builds, generated, step_and_manifest, bad):
    step, man = step_and_manifest
    y, w = _trace(11 + bad, N_TRACE, bad=bad)
    u_py, x_py, d_py = _python_run(step, man, y, w)
    ctl = CompiledController(gcc_builds["double"].shared_library, generated["double"].manifest)
    u_c, x_c, d_c = _c_run(ctl, y, w)
    assert ctl.status == 0
    # the trace exercises the estimator, the law and the limits
    assert np.ptp(x_py[:, 0]) > 0.05 and np.ptp(u_py) > 0.3
    assert np.any(u_py == 0.0) or np.any(d_py[:, 4] == 0.05)
    np.testing.assert_allclose(u_c, u_py, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x_c, x_py, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d_c, d_py, rtol=1e-12, atol=1e-12)


def test_replay_program_equals_ctypes(gcc_builds, generated, tmp_path):
    y, w = _trace(5, 150, bad=True)
    csv = _csv(tmp_path / "trace.csv", y, w)
    proc = subprocess.run([str(gcc_builds["double"].executables["replay"]), str(csv)],
                          capture_output=True, text=True, check=True)
    rows = parse_replay_output(proc.stdout)
    ctl = CompiledController(gcc_builds["double"].shared_library, generated["double"].manifest)
    u_c, x_c, d_c = _c_run(ctl, y, w)
    assert rows.shape == (150, 2 + 9 + 6)
    np.testing.assert_array_equal(rows[:, 0], u_c)  # %.17g round-trips exactly
    np.testing.assert_array_equal(rows[:, 2:11], x_c)
    np.testing.assert_array_equal(rows[:, 11:], d_c)
    assert np.all(rows[:, 1] == 0)


def test_replay_rejects_malformed_line(gcc_builds, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("1.0,2.0,3.0\n")
    proc = subprocess.run([str(gcc_builds["double"].executables["replay"]), str(bad)],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2 and "line 1" in proc.stderr


# ============================================================================ safety in C
def test_nan_measurement_detected_by_binary(gcc_builds, generated):
    m = generated["double"].manifest
    ctl = CompiledController(gcc_builds["double"].shared_library, m)
    y, w = _trace(7, 60, bad=False)
    for k in range(60):
        ctl.step(y[k], w[k])
    x_before = ctl.x
    est = np.r_[0:5, 5]  # theta, P, y_prev
    for j, bad in enumerate([math.nan, math.inf, -math.inf]):
        u = ctl.step(bad, w[0])
        assert math.isfinite(u)
        assert ctl.get("diag", "valid")[0] == 0.0
        np.testing.assert_array_equal(ctl.x[est], x_before[est])  # bit-identical estimator
        assert ctl.get("x", "n_reject")[0] == j + 1
    assert ctl.get("x", "fault")[0] == 1.0  # latched after three rejections
    assert ctl.step(y[10], w[10]) == 0.0 and ctl.step(y[11], w[11]) == 0.0
    ctl.reset()
    assert ctl.get("x", "fault")[0] == 0.0


def test_nonfinite_core_output_never_commits(gcc_builds, generated, step_and_manifest):
    step, _ = step_and_manifest
    m = generated["double"].manifest
    ctl = CompiledController(gcc_builds["double"].shared_library, m)
    x = m.x0.copy()
    x[2] = x[4] = 1e308  # a covariance on the edge of overflow
    x[5] = 1e200
    _, x_next, _ = step(x, 1.0, np.full(NW, 2.0), m.p0)
    assert not np.all(np.isfinite(np.array(x_next)))  # the premise: the core overflows
    _poke_x(ctl, x)  # set_x refuses it (outside the physical ranges)
    assert ctl.step(1.0, np.full(NW, 2.0)) == 0.0
    assert ctl.status == 3  # SMAMPC_E_NONFINITE
    np.testing.assert_array_equal(ctl.x, x)
    with pytest.raises(ValueError, match="finite"):
        ctl.set_x(np.full(9, np.nan))


def test_invalid_config_rejected(gcc_builds, generated):
    from smampc.codegen import ControllerStatusError

    m = generated["double"].manifest
    with pytest.raises(ValueError, match="p has 2 values"):
        CompiledController(gcc_builds["double"].shared_library, m, p=[1.0, 2.0])
    ctl = CompiledController(gcc_builds["double"].shared_library, m, p=m.p0 * 1.0)
    ctl._p = np.full(m.np_, np.inf)  # bypass Python validation: C must still refuse
    with pytest.raises(ControllerStatusError, match="SMAMPC_E_CONFIG"):
        ctl.reset()
    np.testing.assert_array_equal(ctl.p, m.p0)  # fell back to the defaults


# ============================================================================ determinism
def test_generation_deterministic_and_skipped(step_and_manifest, tmp_path):
    step, man = step_and_manifest
    a = generate(step, man, tmp_path / "a")
    b = generate(*reference_step_function(nw=NW), tmp_path / "b")  # rebuilt graph
    assert not a.skipped and not b.skipped
    names = sorted(p.relative_to(a.out_dir) for p in a.files)
    assert names == sorted(p.relative_to(b.out_dir) for p in b.files)
    for n in [*names, Path(".smampc_stamp.json")]:
        assert (a.out_dir / n).read_bytes() == (b.out_dir / n).read_bytes(), n
    mtimes = {p: p.stat().st_mtime_ns for p in a.files}
    again = generate(step, man, tmp_path / "a")
    assert again.skipped and again.digest == a.digest
    assert {p: p.stat().st_mtime_ns for p in a.files} == mtimes
    # a changed manifest regenerates; only the files that changed are rewritten
    changed = generate(step, dict(man, p0=[*man["p0"][:-1], 0.03]), tmp_path / "a")
    assert not changed.skipped and changed.digest != a.digest
    assert "0.03" in (tmp_path / "a" / "lib" / "smampc_defaults.h").read_text()
    assert (tmp_path / "a" / "lib" / "smampc_core.c").stat().st_mtime_ns == mtimes[
        tmp_path / "a" / "lib" / "smampc_core.c"]
    # a hand-edited output file is restored
    (tmp_path / "a" / "lib" / "smampc.c").write_text("broken")
    fixed = generate(step, dict(man, p0=[*man["p0"][:-1], 0.03]), tmp_path / "a")
    assert not fixed.skipped
    assert (tmp_path / "a" / "lib" / "smampc.c").read_bytes() == b.source.read_bytes()
    # a different function (same manifest) regenerates
    other, _ = reference_step_function(nw=NW)
    assert generate(other, man, tmp_path / "a").skipped is False


# ============================================================================ sanitizers, valgrind
@pytest.fixture(scope="session")
def bad_trace_csv(tmp_path_factory):
    y, w = _trace(21, 200, bad=True)
    return _csv(tmp_path_factory.mktemp("csv") / "trace.csv", y, w)


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_sanitizers_clean(generated, gcc_builds, bad_trace_csv, tmp_path, compiler):
    require_tool(compiler)
    san = ["-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
           "-fno-omit-frame-pointer"]
    b = build_host(generated["double"].out_dir, tmp_path, compiler=compiler, opt="-O1",
                   extra_flags=san)
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:exitcode=99",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1:exitcode=98", "PATH": "/usr/bin"}
    proc = subprocess.run([str(b.executables["replay"]), str(bad_trace_csv)],
                          capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    plain = subprocess.run([str(gcc_builds["double"].executables["replay"]),
                            str(bad_trace_csv)], capture_output=True, text=True, check=True)
    np.testing.assert_allclose(parse_replay_output(proc.stdout),
                               parse_replay_output(plain.stdout), rtol=1e-12, atol=1e-14)




def test_valgrind_clean_and_no_heap_in_step(gcc_builds, bad_trace_csv, tmp_path):
    exe = gcc_builds["double"].executables["replay"]
    lines = bad_trace_csv.read_text().splitlines()
    one = tmp_path / "one.csv"
    one.write_text("\n".join(lines[:2]) + "\n")  # header + one sample (stdio buffers in use)
    err_full, allocs_full = run_valgrind(exe, bad_trace_csv)
    err_one, allocs_one = run_valgrind(exe, one)
    assert err_full == 0 and err_one == 0
    # 200 steps allocate exactly as much as one: the step path allocates nothing
    assert allocs_full == allocs_one


# ============================================================================ float build
def test_float_build_close_to_double(gcc_builds, generated):
    y, w = _trace(13, N_TRACE, bad=True)
    cd = CompiledController(gcc_builds["double"].shared_library, generated["double"].manifest)
    cf = CompiledController(gcc_builds["float"].shared_library, generated["float"].manifest)
    assert cf.dtype == np.float32 and cf.x.dtype == np.float32
    u_d, x_d, _ = _c_run(cd, y, w)
    u_f, x_f, _ = _c_run(cf, y, w)
    # single precision over 300 adaptive steps: the command stays within 1e-4 A (0.01 % of
    # I_max = 0.85 A) and the estimate within 1e-3 relative
    assert np.max(np.abs(u_f - u_d)) <= 1e-4
    np.testing.assert_allclose(x_f[:, :2], x_d[:, :2], rtol=1e-3, atol=1e-4)
    assert np.max(np.abs(u_f - u_d)) > 0.0  # it really is a different precision


# ============================================================================ the user's build
def test_make_builds_static_shared_and_replay(generated, gcc_builds, bad_trace_csv, tmp_path):
    make = require_tool("make")
    src = tmp_path / "proj"
    shutil.copytree(generated["double"].out_dir, src)
    proc = subprocess.run([make, "-C", str(src), "CC=gcc", "CFLAGS=-O2 -Werror"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name in ("libsmampc.a", "libsmampc.so", "replay"):
        assert (src / name).is_file()
    out = subprocess.run([str(src / "replay"), str(bad_trace_csv)], capture_output=True,
                         text=True, check=True).stdout
    ref = subprocess.run([str(gcc_builds["double"].executables["replay"]), str(bad_trace_csv)],
                         capture_output=True, text=True, check=True).stdout
    assert out == ref
    ctl = CompiledController(src / "libsmampc.so")  # manifest found next to the library
    assert ctl.manifest.nx == 9


def test_cmake_builds(generated, tmp_path):
    cmake = require_tool("cmake")
    src = tmp_path / "proj"
    shutil.copytree(generated["float"].out_dir, src)
    cfg = subprocess.run([cmake, "-S", str(src), "-B", str(src / "build"),
                          "-DCMAKE_C_FLAGS=-Werror"], capture_output=True, text=True, check=False)
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    bld = subprocess.run([cmake, "--build", str(src / "build")], capture_output=True, text=True,
                         check=False)
    assert bld.returncode == 0, bld.stdout + bld.stderr
    assert (src / "build" / "libsmampc.a").is_file()
    assert (src / "build" / "libsmampc.so").is_file()
    assert (src / "build" / "replay").is_file()


def test_firmware_example_runs_on_host_hal(generated, tmp_path):
    src = generated["double"].out_dir
    b = build_host(src, tmp_path, compiler="gcc", replay=False,
                   extra_flags=["-DHAL_TICKS=400"],
                   extra_programs={"firmware": [
                       src / "examples" / "firmware" / "firmware_example.c",
                       src / "examples" / "firmware" / "hal_host.c"]})
    proc = subprocess.run([str(b.executables["firmware"])], capture_output=True, text=True,
                          check=True)
    log = np.array([[float(v) for v in ln.split(",")] for ln in proc.stdout.split()])
    assert log.shape == (400, 3)
    u = log[:, 2]
    assert np.all(np.isfinite(u)) and u.min() >= 0.0 and u.max() <= 0.85
    assert np.max(np.abs(np.diff(u))) <= 0.05 + 1e-12  # slew limit
    # it tracks: late in each 100-sample plateau (before the preview sees the next level)
    # the wire is at the reference
    tick = np.arange(1, 401)
    r = np.where((tick // 100) % 2 == 1, 4.0, 2.0)
    plateau = (tick % 100 >= 60) & (tick % 100 <= 90)
    assert np.max(np.abs(log[plateau, 1] - r[plateau])) < 0.2


# ============================================================================ closed loop
def test_closed_loop_same_as_python(gcc_builds, generated, step_and_manifest):
    from smampc.model import Carima
    from smampc.sim import LinearPlant, simulate_closed_loop, staircase_reference

    step, man = step_and_manifest

    class PythonStep:
        """The step Function called from Python, as a harness controller."""

        horizon = NW - 1

        def reset(self) -> None:
            self.x = np.array(man["x0"])

        def step(self, y: float, w_future: np.ndarray) -> float:
            u, x_next, _ = step(self.x, y, w_future, man["p0"])
            self.x = np.array(x_next).ravel()
            return float(u)

    plant = LinearPlant(Carima([1.0, -0.9], [1.5], dt=0.1), noise_std=0.01, seed=3)
    ref = staircase_reference([2.0, 5.0, 3.0], dwell=8.0, start=1.0)
    ctl = CompiledController(gcc_builds["double"].shared_library, generated["double"].manifest)
    res_c = simulate_closed_loop(ctl, plant, ref, n_steps=300)
    res_py = simulate_closed_loop(PythonStep(), plant, ref, n_steps=300)
    np.testing.assert_allclose(res_c.command, res_py.command, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res_c.measured, res_py.measured, rtol=1e-12, atol=1e-12)
    rmse_c = float(np.sqrt(np.mean(res_c.error[100:] ** 2)))
    rmse_py = float(np.sqrt(np.mean(res_py.error[100:] ** 2)))
    assert rmse_c == pytest.approx(rmse_py, rel=1e-9)
    assert "valid" in res_c.diagnostics and np.all(res_c.diagnostics["valid"] == 1.0)


# ============================================================================ CLI entry
def test_codegen_main_with_explicit_step(step_and_manifest, tmp_path, capsys):
    step, man = step_and_manifest
    assert codegen_main(tmp_path / "o", step=step, manifest=man, precision="float") == 0
    assert "wrote" in capsys.readouterr().out
    assert codegen_main(tmp_path / "o", step=step, manifest=man, precision="float") == 0
    assert "skipped" in capsys.readouterr().out
    data = json.loads((tmp_path / "o" / "smampc_manifest.json").read_text())
    assert data["precision"] == "float" and data["NX"] == 9
    assert codegen_main(tmp_path / "o", step=step, manifest=man, precision="half") == 2


def test_codegen_main_without_adaptive_step(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "smampc.adaptive", types.ModuleType("smampc.adaptive"))
    with pytest.raises(RuntimeError, match="build_step_function"):
        resolve_step_function()
    assert codegen_main(tmp_path / "o") == 2
    assert "build_step_function" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _poke_x(ctl, x) -> None:
    """Write ``x`` straight into the C state's memory, bypassing smampc_set_x's range check:
    a corrupted RAM image (what SMAMPC_E_NONFINITE guards against), which no API write can
    produce since states are range-checked."""
    ptr = ctl._lib.smampc_x(ctl._state_addr)  # the current buffer (test-only access)
    buf = (ctl._real * ctl.manifest.nx).from_address(ptr)
    for i, v in enumerate(np.asarray(x, dtype=float)):
        buf[i] = v
