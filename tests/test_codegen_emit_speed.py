"""The shape of the typed C core (smampc.codegen._emit) that its speed rests on, bit for bit.

* Inputs are read where they are used (``arg[i][j]`` inside the expressions), never copied
  into a variable that the compiler would have to keep in a register or spill.
* On x86-64 GNU/Linux with gcc the core is compiled for baseline x86-64 and for AVX
  (``target_clones``): both builds replay the recorded closed loop (bad samples included) to
  the same bits, and each stays under its count of machine instructions per step (callgrind,
  load-independent, per arithmetic operation of the graph; the counts measured before these
  changes were 4,082 for either).
"""

from __future__ import annotations

import importlib.util
import platform
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import casadi as ca
import pytest

from smampc.adaptive import build_step_function
from smampc.codegen import build_host, generate
from smampc.codegen._emit import emit_sx_c
from smampc.codegen._floor import step_floor
from tests.conftest import require_tool
from tests.test_codegen_real import SETTINGS, initial_model, record_trace, write_csv

#: machine instructions per ``smampc_step`` (callgrind, gcc -O2) per arithmetic operation of
#: the step's graph (``smampc.codegen._floor.step_floor(step).n_arithmetic``), so the bounds
#: follow the graph as it grows. Measured with these changes: 3,856 (baseline x86-64) and
#: 3,109 (AVX clone) instructions, before them 4,082 for either; with the cooling learner on by
#: default (2,364 arithmetic operations) 4,006 and 3,261 on the test's trace: 1.69 and 1.38
#: per operation; with the learner opt-in (2,192 operations, the trace from a declared cold
#: boot) 3,867 and 3,109: 1.76 and 1.42 per operation (the wrapper's ≈ 315 fixed instructions
#: weigh more on a smaller graph). The bounds leave ≈ 4 %.
MAX_IR_PER_OP_BASELINE = 1.84
MAX_IR_PER_OP_AVX = 1.48


def test_inputs_are_read_where_used() -> None:
    """No input is copied into a variable: each use reads ``arg[i][j]`` itself."""
    x = ca.SX.sym("x", 2)
    y = ca.SX.sym("y")
    f = ca.Function("f", [x, y], [x[0] * y + x[1], x[0] - y * x[1]])
    src = emit_sx_c(f, "fast")
    assert not re.search(r"\bt\d+ = arg\[\d+\]\[\d+\];", src), src
    for ref in ("arg[0][0]", "arg[0][1]", "arg[1][0]"):
        assert src.count(ref) == 2, (ref, src)
    assert emit_sx_c(f, "fast", attributes="MY_ATTR ").count("MY_ATTR static int fast(") == 1


def _has_avx() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return re.search(r"^flags\s*:.*\bavx\b", flags, re.M) is not None


def _ir_per_step(valgrind: str, replay: Path, csv: Path, n: int) -> float:
    proc = subprocess.run([valgrind, "--tool=callgrind", "--toggle-collect=smampc_step",
                           "--callgrind-out-file=/dev/null", str(replay), str(csv)],
                          capture_output=True, text=True, check=True)
    m = re.search(r"Collected\s*:\s*(\d+)", proc.stderr)
    assert m, proc.stderr
    return int(m.group(1)) / n


@pytest.mark.skipif(platform.machine() != "x86_64" or platform.system() != "Linux"
                    or platform.libc_ver()[0] != "glibc",
                    reason="target clones are built on x86-64 GNU/Linux only")
def test_isa_clones_same_bits_and_fewer_instructions(tmp_path) -> None:
    require_tool("gcc")
    valgrind = require_tool("valgrind")
    step, man = build_step_function(SETTINGS, initial_model())
    gen = generate(step, man, tmp_path / "gen")
    tr = record_trace(n=300)
    csv = write_csv(tmp_path / "trace.csv", tr["y"], tr["w"])
    n = len(tr["y"])
    clones = build_host(gen.out_dir, tmp_path / "clones", compiler="gcc")
    base = build_host(gen.out_dir, tmp_path / "base", compiler="gcc",
                      extra_flags=("-DSMAMPC_NO_TARGET_CLONES",))
    symbols = subprocess.run(["nm", str(clones.shared_library)], capture_output=True,
                             text=True, check=True).stdout
    assert "smampc_core_fast.avx" in symbols
    assert "smampc_core_fast.avx" not in subprocess.run(
        ["nm", str(base.shared_library)], capture_output=True, text=True, check=True).stdout
    out = {}
    for name, b in (("clones", clones), ("base", base)):
        out[name] = subprocess.run([str(b.executables["replay"]), str(csv)],
                                   capture_output=True, text=True, check=True).stdout
    assert out["clones"] == out["base"]  # printed with %.17g: the same doubles
    assert len(out["base"].splitlines()) >= n
    n_ops = step_floor(step).n_arithmetic
    ir_base = _ir_per_step(valgrind, base.executables["replay"], csv, n)
    assert ir_base / n_ops <= MAX_IR_PER_OP_BASELINE, (ir_base, n_ops)
    if _has_avx():
        ir_avx = _ir_per_step(valgrind, clones.executables["replay"], csv, n)
        assert ir_avx / n_ops <= MAX_IR_PER_OP_AVX, (ir_avx, n_ops)


def _machine_module() -> Any:
    """``benchmarks/_machine.py`` (the benchmark's load-independent counts; not a package)."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "_machine.py"
    spec = importlib.util.spec_from_file_location("smampc_bench_machine", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve the module by name
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(platform.machine() != "x86_64", reason="x86-64 machine code")
def test_machine_profile_counts_spills_and_bytes(tmp_path: Path) -> None:
    """The benchmark's static counts on a function that must spill: 12 values live across an
    asm statement that clobbers every vector register and memory (the loads cannot sink below
    it) are each stored to the stack and read back; the code bytes agree with the symbol's
    size (nm)."""
    gcc = require_tool("gcc")
    require_tool("objdump")
    nm = require_tool("nm")
    names = [f"v{i}" for i in range(12)]
    src = tmp_path / "spill.c"
    src.write_text(
        "double spill(const double *a) {\n"
        + "".join(f"  double {v} = a[{2 * i}] * a[{2 * i + 1}];\n" for i, v in enumerate(names))
        + '  __asm__ __volatile__("" ::: '
        + ", ".join(f'"xmm{r}"' for r in range(16)) + ', "memory");\n'
        + "  return " + " + ".join(names) + ";\n}\n")
    obj = tmp_path / "spill.o"
    subprocess.run([gcc, "-O2", "-c", "-o", str(obj), str(src)], check=True)
    (prof,) = _machine_module().static_profile(obj, r"^spill$")
    assert prof.spill_stores >= len(names), prof
    assert prof.reloads + prof.folded >= len(names), prof
    size = subprocess.run([nm, "-S", str(obj)], capture_output=True, text=True,
                          check=True).stdout
    m = re.search(r"^[0-9a-f]+ ([0-9a-f]+) T spill$", size, re.M)
    assert m and prof.n_bytes == int(m.group(1), 16), (prof, size)
