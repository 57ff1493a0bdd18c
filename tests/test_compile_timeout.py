"""A compiler that outlives its timeout is killed with everything it started."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from smampc.estimation._model import _run_compiler


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX process groups")
def test_a_timed_out_compile_leaves_no_process_behind(tmp_path):
    pid_file = tmp_path / "child.pid"
    # a "driver" that starts a long-running child (as cc starts cc1) and waits for it
    script = f"sleep 60 & echo $! > {pid_file}; wait"
    t0 = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired):
        _run_compiler(["sh", "-c", script], timeout=1.0)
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
        _run_compiler(["sh", "-c", "echo broken >&2; exit 3"], timeout=30.0)
    assert info.value.returncode == 3 and b"broken" in info.value.stderr
