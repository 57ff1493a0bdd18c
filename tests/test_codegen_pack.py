"""The embedded pack: the generated folder as a library and examples, CMake's two libraries,
the STM32 HAL example on a Cortex-M4F, and the memory / instruction-count report.

* ``lib/`` compiles as a set (every ``.c`` file on its own, as an IDE does): no file needs
  libFuzzer, none defines ``main``, the objects link with one definition of each symbol, for
  either core (``-DSMAMPC_NO_FAST_CORE``), on the host and with arm-none-eabi-gcc;
* CMake builds ``libsmampc.a`` and ``libsmampc.so`` from two targets (both present, each of
  its kind), and a cross-compiling CMake build makes the static library alone;
* ``examples/stm32/smampc_app.c`` compiles with arm-none-eabi-gcc ``-Werror`` against the
  library and the HAL's declarations, and its timer → ADC → step → PWM loop runs on QEMU;
* :func:`smampc.codegen.memory_report` measures flash, RAM, stack and instructions per step.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings, default_start_model
from smampc.codegen import (
    CORTEX_M4F_FLAGS,
    STRICT_FLAGS,
    generate,
    memory_report,
    run_qemu,
    templates_dir,
)
from smampc.codegen._memory import model_loop_trace
from tests.conftest import require_tool
from tests.test_codegen_real import real_step

__all__ = ["real_step"]

SHIM = Path(__file__).with_name("stm32_shim")


@pytest.fixture(scope="module")
def pack(tmp_path_factory, real_step):
    step, man = real_step
    root = tmp_path_factory.mktemp("pack")
    return {p: generate(step, man, root / p, precision=p) for p in ("double", "float")}


def _defined(nm: str, objs: list[Path]) -> list[str]:
    out = subprocess.run([nm, "--defined-only", "-g", *map(str, objs)], capture_output=True,
                         text=True, check=True).stdout
    return [ln.split()[-1] for ln in out.splitlines() if len(ln.split()) == 3]


def test_layout_library_and_examples(pack):
    g = pack["double"]
    rel = {str(p.relative_to(g.out_dir)) for p in g.files}
    assert {"lib/smampc.c", "lib/smampc.h", "lib/smampc_core.c", "lib/smampc_core_fast.c",
            "lib/smampc_defaults.h", "Makefile", "CMakeLists.txt", "README.md",
            "smampc_manifest.json"} <= rel
    examples = {r.split("/")[1] for r in rel if r.startswith("examples/")}
    assert examples == {"replay", "firmware", "stm32", "fuzz", "bench"}
    lib_c = sorted((g.out_dir / "lib").glob("*.c"))
    assert all("LLVMFuzzerTestOneInput" not in p.read_text() for p in lib_c)
    assert not list(g.out_dir.glob("*.c"))  # nothing to compile outside lib/ and examples/


@pytest.mark.parametrize("cc_name", ["gcc", "arm-none-eabi-gcc"])
def test_every_file_of_lib_compiles_and_links_as_a_set(pack, tmp_path, cc_name):
    """As an IDE builds the folder: each .c alone, strict; one definition of every symbol."""
    cc = require_tool(cc_name)
    arm = cc_name.startswith("arm")
    nm = require_tool("arm-none-eabi-nm" if arm else "nm")
    target = list(CORTEX_M4F_FLAGS) if arm else []
    prec = "float" if arm else "double"  # the precision each target would ship
    g = pack[prec]
    for variant, defs in (("fast", []), ("casadi", ["-DSMAMPC_NO_FAST_CORE"])):
        objs = []
        for src in sorted(g.lib_dir.glob("*.c")):
            obj = tmp_path / f"{prec}_{variant}_{src.stem}.o"
            subprocess.run([cc, *target, *STRICT_FLAGS, "-O2", *defs, "-c", str(src), "-o",
                            str(obj)], check=True, capture_output=True, text=True)
            objs.append(obj)
        syms = _defined(nm, objs)
        assert "main" not in syms
        assert syms.count("smampc_step") == 1
        assert len(syms) == len(set(syms)), sorted(s for s in syms if syms.count(s) > 1)
        if not arm:  # linked with an example's main: no missing, no duplicate symbol
            exe = tmp_path / f"replay_{prec}_{variant}"
            subprocess.run([cc, "-std=c99", f"-I{g.lib_dir}", "-o", str(exe),
                            str(g.out_dir / "examples" / "replay" / "replay.c"),
                            *map(str, objs), "-lm"], check=True, capture_output=True,
                           text=True)


def test_cmake_builds_static_and_shared_without_clobbering(pack, tmp_path):
    cmake = require_tool("cmake")
    require_tool("gcc")
    src = pack["double"].out_dir
    b = tmp_path / "host"
    for cmd in ([cmake, "-S", str(src), "-B", str(b), "-DCMAKE_C_COMPILER=gcc"],
                [cmake, "--build", str(b)]):
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    static, shared = (b / "libsmampc.a").read_bytes(), (b / "libsmampc.so").read_bytes()
    assert static.startswith(b"!<arch>\n")  # an ar archive
    assert shared[:4] == b"\x7fELF" and shared[16] == 3  # ELF, e_type ET_DYN
    assert (b / "replay").is_file() and (b / "firmware_host").is_file()


def test_cmake_cross_build_makes_the_static_library_only(pack, tmp_path):
    cmake = require_tool("cmake")
    arm = require_tool("arm-none-eabi-gcc")
    src, b = pack["float"].out_dir, tmp_path / "arm"
    flags = " ".join(CORTEX_M4F_FLAGS)
    for cmd in ([cmake, "-S", str(src), "-B", str(b), "-DCMAKE_SYSTEM_NAME=Generic",
                 f"-DCMAKE_C_COMPILER={arm}", "-DCMAKE_TRY_COMPILE_TARGET_TYPE=STATIC_LIBRARY",
                 f"-DCMAKE_C_FLAGS={flags}"],
                [cmake, "--build", str(b)]):
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "SHARED" not in proc.stdout + proc.stderr  # no shared target demoted to static
    libs = sorted(p.name for p in b.rglob("libsmampc*"))
    assert libs == ["libsmampc.a"]
    objdump = subprocess.run([require_tool("arm-none-eabi-objdump"), "-f", str(b / libs[0])],
                             capture_output=True, text=True, check=True).stdout
    assert "elf32-littlearm" in objdump


def test_stm32_hal_example_compiles_and_runs_on_cortex_m4(pack, tmp_path):
    """smampc_app.c (-Werror, Cortex-M4F) against lib/ and the HAL's declarations; on QEMU the
    timer interrupt reads the ADC, steps and writes the PWM compare; a failed conversion is
    rejected; the wire settles at the reference."""
    cc = require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    g = pack["float"]
    ex = g.out_dir / "examples" / "stm32"
    m4 = templates_dir() / "cortex_m4"
    elf = tmp_path / "stm32_app.elf"
    base = [cc, *CORTEX_M4F_FLAGS, "-O2", *STRICT_FLAGS, f"-I{g.lib_dir}", f"-I{SHIM}",
            f"-I{ex}"]
    subprocess.run([*base, "-c", str(ex / "smampc_app.c"), "-o", str(tmp_path / "app.o")],
                   check=True, capture_output=True, text=True)
    proc = subprocess.run([*base, "--specs=rdimon.specs", f"-T{m4 / 'mps2_an386.ld'}",
                           str(m4 / "startup.c"), str(SHIM / "board_sim.c"),
                           str(tmp_path / "app.o"), *map(str, sorted(g.lib_dir.glob("*.c"))),
                           "-lm", "-o", str(elf)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = run_qemu(elf, timeout=120)
    assert text.rstrip().endswith("# done"), text[-500:]
    rows = np.array([[float(v) for v in ln.split(",")] for ln in text.splitlines()
                     if ln and not ln.startswith("#")])
    tick, y, ccr, samples, overruns, amps = rows.T
    assert np.array_equal(samples, tick + 1) and np.all(overruns == 0)
    u_max = float(json.loads((g.out_dir / "smampc_manifest.json").read_text())["p0"][1])
    assert np.all(np.isfinite(amps)) and np.all((amps >= 0) & (amps <= u_max))
    np.testing.assert_array_equal(ccr, np.floor(amps * 1000.0 + 0.5))  # A → compare value
    assert abs(y[-20:].mean() - 3.0) < 0.05 and np.ptp(y[-20:]) < 0.05


def test_memory_report_on_cortex_m4(pack, tmp_path):
    """``smampc codegen --memory`` on the float build, memory_report on the double build."""
    require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    from smampc.cli import main

    out = tmp_path / "float"
    assert main(["codegen", "--out", str(out), "--precision", "float", "--memory"]) == 0
    f = json.loads((out / "memory.json").read_text())
    assert "instructions per step" in (out / "memory.md").read_text()
    settings = AdaptiveGpcSettings()
    model = default_start_model(settings)
    y, w = model_loop_trace(AdaptiveGpc(model, settings), model, n=40)
    r = memory_report(pack["double"].out_dir, tmp_path / "double", trace=(y, w))
    js, _ = r.write(tmp_path / "double_out")
    d = json.loads(js.read_text())
    for prec, doc in (("float", f), ("double", d)):
        assert doc["precision"] == prec and doc["static_ram_bytes"] == 0
        assert doc["flash_bytes"] > 5000
        stack = doc["stack"]
        assert stack["worst_path"][0] == "smampc_step"
        assert doc["stack_static_bytes"] == sum(stack["frames"][fn]
                                                for fn in stack["worst_path"])
        c = doc["count"]
        assert c["resolution"] == 40.0  # QEMU's 25 MHz SysTick at 1 ns per instruction
        # the painted peak holds the static chain plus the library routines (tens of bytes)
        assert doc["stack_static_bytes"] <= c["stack_measured_bytes"]
        assert c["stack_measured_bytes"] <= doc["stack_static_bytes"] + 512
    assert 2_000 < f["count"]["median"] < 50_000
    # the M4F's FPU is single precision: the double build runs in software floating point
    assert d["count"]["median"] > 5 * f["count"]["median"]
    assert d["state_bytes"] > f["state_bytes"]


def test_memory_report_counts_the_current_limited_build(tmp_path):
    """``codegen --constrained --memory``: the current-limited float build's instruction count
    too (its QP solver is in the step), on the trace of its Python twin."""
    require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    from smampc.cli import main

    qp = tmp_path / "qp"
    assert main(["codegen", "--out", str(qp), "--precision", "float", "--memory",
                 "--constrained"]) == 0
    q = json.loads((qp / "memory.json").read_text())
    assert "instructions per step" in (qp / "memory.md").read_text()
    assert q["precision"] == "float" and q["stack"]["worst_path"][0] == "smampc_step"
    # the active-set QP costs instructions on top of the closed form's ≈ 7,400 per step
    assert 10_000 < q["count"]["median"] <= q["count"]["max"] < 500_000


def test_regenerating_an_old_layout_removes_its_files(tmp_path):
    """A folder generated with the flat layout (smampc.c next to the Makefile) loses the flat
    files codegen wrote, once regenerated; a flat file the user edited stays."""
    import hashlib

    from smampc.codegen import reference_step_function

    step, man = reference_step_function()
    out = tmp_path / "c"
    generate(step, man, out)
    stamp = json.loads((out / ".smampc_stamp.json").read_text())
    for name, text in (("smampc.c", "/* old */\n"), ("replay.c", "/* old, edited */\n")):
        (out / name).write_text(text)
        stamp["files"][name] = hashlib.sha256(b"/* old */\n").hexdigest()
    stamp["digest"] = "old"
    (out / ".smampc_stamp.json").write_text(json.dumps(stamp))
    generate(step, man, out)
    assert not (out / "smampc.c").exists()  # written by codegen, unchanged: removed
    assert (out / "replay.c").read_text() == "/* old, edited */\n"  # edited: kept
    assert (out / "lib" / "smampc.c").is_file()
