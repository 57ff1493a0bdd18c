"""``smampc.estimation.compiled``: the disk cache of compiled functions, and a compiler that
outlives its timeout killed with everything it started."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import pytest

from smampc._lib.cache import run_compiler
from smampc.estimation._model import compiled, compiler_available


def _function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("smampc_cache_probe", [x], [ca.sin(x[0]) * x[1] + ca.sqrt(x[2])])


def test_a_compiled_function_is_cached_and_loaded_again(tmp_path, monkeypatch):
    if not compiler_available():
        from tests.conftest import require_tool

        require_tool("gcc")
    monkeypatch.setenv("SMAMPC_CACHE_DIR", str(tmp_path))
    fn = _function()
    first = compiled(fn)
    assert not first.is_a("SXFunction")  # the compiled library, not the virtual machine
    libs = sorted((tmp_path / "pmpc-functions").glob("smampc_cache_probe-*.so"))
    assert len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    second = compiled(fn)  # from the cache: the file is not rewritten
    assert libs[0].stat().st_mtime_ns == stamp
    arg = [0.3, -1.7, 2.0]
    assert float(first(arg)) == float(second(arg)) == pytest.approx(float(fn(arg)), rel=1e-15)
    # a damaged file is compiled again — in another process (this one keeps the library it
    # loaded; the damage is written as a new file, so the loaded one stays mapped)
    damaged = tmp_path / "damaged"
    damaged.write_bytes(b"not a shared library")
    os.replace(damaged, libs[0])
    code = ("from tests.test_compiled_functions import _function; "
            "from smampc.estimation._model import compiled; "
            "print(repr(float(compiled(_function())([0.3, -1.7, 2.0]))))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False, timeout=120, cwd=Path(__file__).parents[1],
                          env={**os.environ, "SMAMPC_CACHE_DIR": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout) == float(first(arg))
    assert libs[0].stat().st_size > 1000


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX process groups")
def test_a_timed_out_compile_leaves_no_process_behind(tmp_path):
    pid_file = tmp_path / "child.pid"
    # a "driver" that starts a long-running child (as cc starts cc1) and waits for it
    script = f"sleep 60 & echo $! > {pid_file}; wait"
    t0 = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired):
        run_compiler(["sh", "-c", script], timeout=1.0)
    assert time.monotonic() - t0 < 30
    child = int(pid_file.read_text())
    for _ in range(50):  # the kill is asynchronous: give the kernel a moment
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        try:
            with open(f"/proc/{child}/stat") as fh:  # a zombie waiting for init is gone too
                if fh.read().split()[2] == "Z":
                    break
        except FileNotFoundError:
            break
        time.sleep(0.1)
    else:
        os.kill(child, 9)
        pytest.fail("the compiler's child survived the timeout")


def test_a_failing_compile_raises_with_its_output():
    with pytest.raises(subprocess.CalledProcessError) as info:
        run_compiler(["sh", "-c", "echo broken >&2; exit 3"], timeout=30.0)
    assert info.value.returncode == 3 and b"broken" in info.value.stderr
