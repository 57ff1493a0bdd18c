"""The physics-model MPC in generated C: bit-identical (double) to ``PhysicsMpc.step`` on
recorded closed-loop traces and on hostile inputs, strict flags, sanitizers, and the
embedded (float) tuning on a Cortex-M4F under QEMU."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from smampc.codegen.pmpc_c import (
    EMBEDDED_SETTINGS,
    build_pmpc_cortex_m4,
    build_pmpc_host,
    generate_pmpc,
    run_pmpc_qemu,
)
from smampc.plant import SmaActuator, SmaParameters
from smampc.pmpc import PhysicsMpc, PhysicsMpcSettings
from tests.conftest import require_tool

#: a short horizon keeps the pure-VM Python runs of the traces within the test budget; the C
#: and the Python step are the same code paths for every horizon
SMALL = PhysicsMpcSettings(horizon=20, candidate_lengths=(1, 2, 3, 6, 10, 15), n_substeps=2,
                           compiled=False)
THETA = (0.93, 1.5, 26.0)  # a fit-like lot, not the nominal one
N_CLOSED = 150


def _sine20(k: int, n: int) -> np.ndarray:
    t = (k + np.arange(n + 1)) * 0.1
    return 2.5 + 1.5 * np.sin(2.0 * np.pi * t / 20.0)


def _step(k: int, n: int) -> np.ndarray:
    t = (k + np.arange(n + 1)) * 0.1
    return np.where(t >= 2.0, 4.0, 2.5)


def _closed_loop(ctrl: PhysicsMpc, params: SmaParameters, i0: float, ref, n_steps: int,
                 seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    plant = SmaActuator(params, seed=seed)
    y = plant.step(i0)
    ys, ws, us = [], [], []
    for k in range(n_steps):
        w = ref(k, ctrl.horizon)
        u = ctrl.step(y, w)
        ys.append(y)
        ws.append(w)
        us.append(u)
        y = plant.step(u)
    return np.array(ys), np.array(ws), np.array(us)


def _hostile(ctrl: PhysicsMpc, i0: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """NaN, ±inf, out-of-band and stuck readings, non-finite preview values, a latch and a
    re-arm-free run to its end (the controller holds, then latches 0 A)."""
    n = ctrl.horizon
    ys: list[float] = []
    ws: list[np.ndarray] = []
    for k in range(90):
        y = 2.5 + 0.01 * rng.normal()
        w = _sine20(k, n)
        if k in (5, 6):
            y = math.nan
        elif k == 9:
            y = math.inf
        elif k == 12:
            y = -math.inf
        elif k in (15, 40):
            y = 25.0  # out of band
        elif 20 <= k < 35:
            y = 2.4321  # stuck sensor
        elif k in (45, 46, 47, 48):
            y = math.nan  # latches the fault
        elif 60 <= k < 70:
            y = 9.9 if k % 2 else 0.1  # plausible but wildly jumping (gated, diverged)
        if k in (8, 30):
            w = w.copy()
            w[3:7] = math.nan
            w[-1] = math.inf
        ys.append(y)
        ws.append(w)
    us = [ctrl.step(y, w) for y, w in zip(ys, ws, strict=True)]
    return np.array(ys), np.array(ws), np.array(us)


def _replay(exe, ys: np.ndarray, ws: np.ndarray) -> np.ndarray:
    lines = [" ".join(repr(float(v)) for v in (y, *w)) for y, w in zip(ys, ws, strict=True)]
    proc = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                          text=True, check=True, timeout=120)
    assert proc.stdout.rstrip().endswith("# done"), proc.stdout[-500:] + proc.stderr
    return np.array([float(v) for v in proc.stdout.splitlines() if not v.startswith("#")])


@pytest.fixture(scope="module")
def traces(held):
    """Recorded Python runs: a sine20 and a step in closed loop, and the hostile trace."""
    params, i0 = held
    out = {}
    for name, ref, seed in (("sine20", _sine20, 0), ("step", _step, 1)):
        out[name] = _closed_loop(PhysicsMpc(i0, THETA, SMALL), params, i0, ref, N_CLOSED,
                                 seed)
    out["hostile"] = _hostile(PhysicsMpc(i0, THETA, SMALL), i0, np.random.default_rng(7))
    return out


@pytest.fixture(scope="module")
def c_build(tmp_path_factory, held):
    require_tool("gcc")
    _, i0 = held
    root = tmp_path_factory.mktemp("pmpc_c")
    generate_pmpc(root / "gen", SMALL, theta=THETA, hold_current=i0)
    # -O0: the build is for equality (any optimisation level gives the same numbers: no
    # fast-math, no contraction on x86-64); the strict flags make every warning an error
    plain = build_pmpc_host(root / "gen", root / "plain", opt="-O0", compiler="gcc")
    san = build_pmpc_host(root / "gen", root / "san", opt="-O0", compiler="gcc",
                          extra_flags=("-fsanitize=address,undefined",
                                       "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"))
    return {"plain": plain, "san": san, "dir": root / "gen"}


def test_c_equals_python_on_closed_loop_traces(traces, c_build):
    for name in ("sine20", "step"):
        ys, ws, us = traces[name]
        uc = _replay(c_build["plain"].replay, ys, ws)
        assert uc.shape == us.shape
        diff = np.flatnonzero(uc != us)
        assert diff.size == 0, (f"{name}: C and Python differ from sample {diff[0]}: "
                                f"{uc[diff[0]]!r} vs {us[diff[0]]!r}")
        # the run is a real closed loop: the controller moves the current
        assert np.ptp(us) > 0.1


def test_c_equals_python_on_hostile_inputs_under_sanitizers(traces, c_build):
    ys, ws, us = traces["hostile"]
    for build in ("plain", "san"):
        uc = _replay(c_build[build].replay, ys, ws)
        diff = np.flatnonzero(uc != us)
        assert diff.size == 0, (f"{build}: differs from sample {diff[0]}: "
                                f"{uc[diff[0]]!r} vs {us[diff[0]]!r}")
    # the latched fault (samples 45–48 invalid) holds 0 A to the end
    assert np.all(us[47:] == 0.0)


def test_commands_finite_and_in_range(traces):
    for _ys, _ws, us in traces.values():
        assert np.all(np.isfinite(us))
        assert np.all((us >= 0.0) & (us <= SMALL.u_max))


def test_generation_is_strict_c_and_malloc_free(c_build):
    src = (c_build["dir"] / "pmpc.c").read_text() + (c_build["dir"] / "pmpc_core.c").read_text()
    for word in ("malloc(", "calloc(", "realloc(", "free("):
        assert word not in src
    assert "-Werror" in c_build["plain"].flags and "-pedantic" in c_build["plain"].flags


def test_cli_codegen_pmpc(tmp_path, capsys):
    from smampc.cli import main

    out = tmp_path / "c"
    assert main(["codegen", "--controller", "pmpc", "--out", str(out), "--horizon", "12",
                 "--hold-current", "0.3"]) == 0
    assert "pmpc, N = 12" in capsys.readouterr().out
    assert main(["codegen", "--controller", "pmpc", "--out", str(out), "--horizon", "1"]) == 2
    assert "horizon" in capsys.readouterr().err
    for name in ("pmpc.c", "pmpc.h", "pmpc_core.c", "pmpc_config.h", "pmpc_replay.c"):
        assert (out / name).is_file()
    assert "#define PMPC_N 12" in (out / "pmpc_config.h").read_text()


def test_embedded_float_build_on_cortex_m4(tmp_path, held, traces):
    require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    _, i0 = held
    s = PhysicsMpcSettings(**EMBEDDED_SETTINGS)
    generate_pmpc(tmp_path / "gen", s, theta=THETA, hold_current=i0, precision="float")
    ys = traces["sine20"][0]
    n = s.horizon
    w = np.array([_sine20(k, n) for k in range(12)])
    cb = build_pmpc_cortex_m4(tmp_path / "gen", tmp_path / "arm", ys[:4], w[:4], opt="-O1")
    assert cb.controller_size.flash <= 256 * 1024
    run = run_pmpc_qemu(cb.elf, timeout=240)
    assert run.u.shape == (4,)
    assert np.all(np.isfinite(run.u)) and np.all((run.u >= 0.0) & (run.u <= s.u_max))
    assert np.all(run.instructions > 0)


def test_the_makefile_and_cmake_build_the_same_controller(tmp_path, traces, c_build):
    """The generated Makefile and CMakeLists.txt build a replay that gives the strict build's
    commands to the bit (and the libraries a project links)."""
    require_tool("make")
    require_tool("cmake")
    import shutil

    ys, ws, us = traces["sine20"]
    src = tmp_path / "src"
    shutil.copytree(c_build["dir"], src)
    # -O0: quick to build; the numbers do not depend on the level (no contraction, no
    # fast-math)
    subprocess.run(["make", "-C", str(src), "all", "shared", "CC=gcc", "CFLAGS=-O0"],
                   check=True, capture_output=True, timeout=600)
    assert (src / "libpmpc.a").is_file() and (src / "libpmpc.so").is_file()
    np.testing.assert_array_equal(_replay(src / "pmpc_replay", ys, ws), us)
    build = tmp_path / "build"
    subprocess.run(["cmake", "-S", str(c_build["dir"]), "-B", str(build),
                    "-DCMAKE_C_COMPILER=gcc", "-DCMAKE_BUILD_TYPE=Debug"], check=True,
                   capture_output=True, timeout=300)
    subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True,
                   timeout=600)
    assert (build / "libpmpc.a").is_file() and (build / "libpmpc.so").is_file()
    np.testing.assert_array_equal(_replay(build / "pmpc_replay", ys, ws), us)
