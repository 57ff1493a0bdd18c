"""C code generation for the adaptive controller: generate, build, load, cross-compile.

The pipeline (see ``smampc/codegen/templates/README.md``)::

    step Function + manifest ──generate()──► DIR/lib/ (the library: smampc.h/.c API, the
                                                      cores, the defaults)
                                             DIR/examples/ (replay, firmware, stm32, fuzz, bench)
                                             DIR/Makefile, CMakeLists.txt, README.md
    DIR ──build_host()──► libsmampc.so, replay ──CompiledController──► reset()/step(y, w) in Python
    DIR ──build_cortex_m4()──► ELF for a Cortex-M4F ──run_qemu()──► semihosting output

Public names
------------
:func:`generate`, :class:`GenerationResult`, :class:`Manifest`, :class:`Slice`,
:func:`build_host`, :class:`BuildResult`, :class:`CompileError`, :class:`CompiledController`,
:func:`build_cortex_m4`, :func:`run_qemu`, :class:`CrossBuild`, :func:`codegen_main`,
:func:`build_fuzzer`, :func:`run_fuzzer`, :class:`FuzzResult` (libFuzzer harness),
:func:`reference_step_function` (a small genuine step Function for trying the pipeline),
:func:`find_compiler` (the host C compiler), :func:`templates_dir` (the C templates and
hand-written sources), :func:`library_dir` (the ``lib/`` folder of a generated project),
:func:`memory_report`, :class:`MemoryReport`, :func:`count_cortex_m4`, :class:`StepCount`
(flash, RAM, stack and instructions per step on a Cortex-M4F),
:class:`StepBackend` (the step graph evaluated as a compiled CPython extension, or by CasADi),
:func:`build_constrained_step_function`, :class:`ConstrainedStep` (the current-limited variant:
the adaptive graph's halves and the QP data, the QP solved in C by an exact active-set method).
"""

from __future__ import annotations

from smampc.codegen._build import STRICT_FLAGS, BuildResult, CompileError, build_host, find_compiler
from smampc.codegen._cli import codegen_main
from smampc.codegen._constrained import (
    CONSTRAINED_DIAG_NAMES,
    QP_STATUS,
    ConstrainedStep,
    build_constrained_step_function,
)
from smampc.codegen._cross import (
    CORTEX_M4F_FLAGS,
    CrossBuild,
    SectionSizes,
    build_cortex_m4,
    parse_replay_output,
    run_qemu,
)
from smampc.codegen._fuzz import FUZZ_FLAGS, FuzzResult, build_fuzzer, run_fuzzer
from smampc.codegen._generate import (
    EXAMPLES_DIR,
    LIB_DIR,
    GenerationResult,
    check_step_function,
    generate,
    library_dir,
    templates_dir,
)
from smampc.codegen._load import EVENT_KINDS, CompiledController, ControllerStatusError
from smampc.codegen._manifest import Manifest, Slice
from smampc.codegen._memory import MemoryReport, StepCount, count_cortex_m4, memory_report
from smampc.codegen._native import StepBackend
from smampc.codegen._reference import reference_step_function
from smampc.codegen.adaptive_c import compiled_adaptive_gpc, compiled_initial_state

__all__ = [
    "CONSTRAINED_DIAG_NAMES",
    "CORTEX_M4F_FLAGS",
    "EVENT_KINDS",
    "EXAMPLES_DIR",
    "FUZZ_FLAGS",
    "LIB_DIR",
    "QP_STATUS",
    "STRICT_FLAGS",
    "BuildResult",
    "CompileError",
    "CompiledController",
    "ConstrainedStep",
    "ControllerStatusError",
    "CrossBuild",
    "FuzzResult",
    "GenerationResult",
    "Manifest",
    "MemoryReport",
    "SectionSizes",
    "Slice",
    "StepBackend",
    "StepCount",
    "build_constrained_step_function",
    "build_cortex_m4",
    "build_fuzzer",
    "build_host",
    "check_step_function",
    "codegen_main",
    "compiled_adaptive_gpc",
    "compiled_initial_state",
    "count_cortex_m4",
    "find_compiler",
    "generate",
    "library_dir",
    "memory_report",
    "parse_replay_output",
    "reference_step_function",
    "run_fuzzer",
    "run_qemu",
    "templates_dir",
]
