"""The physics-model MPC (:class:`smampc.pmpc.PhysicsMpc`) as generated, malloc-free C.

:func:`generate_pmpc` writes one C unit from the CasADi Functions the Python step evaluates
(:mod:`smampc.pmpc._graphs` and :func:`smampc.estimation.ekf_functions`):

``pmpc_core.c``
    CasADi's C of every Function (the estimator, the model linearisations and rollouts, the
    candidates, the Gauss–Newton normal equations, the active-set QP iteration, the
    backtracking trial and the conditioning).
``pmpc.c``, ``pmpc.h``
    The step around them (hand-written, ``templates/pmpc/``): it only compares and copies,
    in the order :meth:`PhysicsMpc.step` does, so the C command equals the Python command
    to the bit in double on the host.
``pmpc_config.h``
    The tuning it was generated for: sizes, limits, the lot parameters θ, the hold current.
``pmpc_replay.c``
    A trace replay (``y w0 … wN`` per line on stdin → the command, ``%.17g``).
``Makefile``, ``CMakeLists.txt``
    Build the static library (``libpmpc.a``), the shared one (``make shared``; CMake target
    ``pmpc_shared``) and the replay program, with FMA contraction off.

Supported tunings: any :class:`~smampc.pmpc.PhysicsMpcSettings` (no move blocking is
needed: the horizon sets the arrays, O(N²) of RAM in ``pmpc_state``, and the QP's work,
O(N³) per iteration, not the code size — the rollouts are loops). :data:`EMBEDDED_SETTINGS`
is the tuning for a Cortex-M4F (see there).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from smampc.codegen._build import STRICT_FLAGS, find_compiler
from smampc.codegen._build import _run as _run_host
from smampc.codegen._cross import _c_double
from smampc.codegen._generate import templates_dir
from smampc.estimation import EkfSettings, ekf_functions, lot_vector, wire_model
from smampc.pmpc._controller import EMBEDDED_TUNING
from smampc.pmpc._graphs import ALPHAS, PmpcGraphs, core_source, pmpc_graphs

__all__ = [
    "EMBEDDED_SETTINGS",
    "PmpcBuild",
    "PmpcCrossBuild",
    "PmpcQemuRun",
    "build_pmpc_cortex_m4",
    "build_pmpc_host",
    "generate_pmpc",
    "pmpc_codegen_main",
    "pmpc_functions",
    "run_pmpc_qemu",
]

#: The embedded (Cortex-M4F) tuning: horizon 40 samples (4 s, longer than the ≈ 3 s of
#: passive cooling a cut to 0 A needs), 2 RK4 steps per sample in the predictor and the EKF
#: (50 ms; the default 5), one Gauss–Newton start with one iteration and one damping (1e-3),
#: at most 4 active-set iterations per QP from the primal start (``qp_init`` and up to three
#: calls of ``qp_iter``), and eight "0 A / I_max for m samples" candidates (m ∈ {2, 6, 15,
#: 30}; the default eighteen). Measured (``benchmarks/bench_pmpc.py --cortex-m4``: float
#: build, ``arm-none-eabi-gcc -O2``, QEMU mps2-an386 with ``-icount shift=0``, a 60-sample
#: closed-loop sine20 trace): 5.15 M instructions per step median, 5.97 M max (the budget:
#: 8.4 M cycles = half of 0.1 s at 168 MHz; instructions, not cycles), ``pmpc.o`` 179,873 B
#: of flash, ``pmpc_state`` 77,924 B of RAM. The same tuning in double (software floating
#: point on the M4F) was measured at N = 30 only: ≈ 20× the instructions of float (227 M vs
#: 11.1 M per step) and 354 kB of flash. Tracking against the default tuning (seed 0, quick
#: suite, RMSE mm, embedded / default): pulse 0.236 / 0.125, step 0.0101 / 0.0354, sine20
#: 0.171 / 0.0527, sine80 0.0068 / 0.0083.
#: (The same dict as :data:`smampc.pmpc.EMBEDDED_TUNING`; ``smampc reproduce --quick`` runs
#: the physics MPC with it.)
EMBEDDED_SETTINGS: dict[str, Any] = EMBEDDED_TUNING

_FILES = ("pmpc.c", "pmpc.h", "pmpc_replay.c", "Makefile", "CMakeLists.txt")
_CORE = "pmpc_core"


def pmpc_functions(settings: Any) -> tuple[PmpcGraphs, Any]:
    """The controller's and the estimator's CasADi Functions for ``settings`` (symbolic).

    Parameters
    ----------
    settings : PhysicsMpcSettings

    Returns
    -------
    graphs : PmpcGraphs
    ekf : EkfFunctions
    """
    s = settings
    model = wire_model(s.horizon, dt=s.dt, n_substeps=s.n_substeps, compile_c=False,
                       hysteresis=s.hysteresis, memory_depth=s.memory_depth,
                       reversal_heat_flow=s.reversal_heat_flow)
    ekf_s = s.ekf if s.ekf is not None else EkfSettings()
    return pmpc_graphs(model, s), ekf_functions(model, ekf_s)


def _all_functions(graphs: PmpcGraphs, ekf: Any) -> list[ca.Function]:
    return [ekf.start, ekf.predict, ekf.update, ekf.nis_mean, *graphs.functions()]


def _config_header(s: Any, graphs: PmpcGraphs, ekf: Any, theta: np.ndarray,
                   hold_current: float, precision: str, fns: list[ca.Function]) -> str:
    nm = int(ekf.predict.size1_in(2))
    ekf_s = s.ekf if s.ekf is not None else EkfSettings()
    empty = np.asarray(wire_model(s.horizon, dt=s.dt, n_substeps=s.n_substeps,
                                  compile_c=False,
                                  hysteresis=s.hysteresis, memory_depth=s.memory_depth,
                                  reversal_heat_flow=s.reversal_heat_flow).empty_memory())
    n = graphs.n
    tmp = max(2 + nm + 4 + 2 + 4 + 4, 2 * n)
    names = {"EKF_START": ekf.start, "EKF_PREDICT": ekf.predict, "EKF_UPDATE": ekf.update,
             "EKF_NIS_MEAN": ekf.nis_mean, "CANDIDATES": graphs.candidates,
             "GN_SETUP": graphs.gn_setup, "QP_INIT": graphs.qp_init,
             "QP_ITER": graphs.qp_iter, "TRIAL": graphs.trial,
             "CONDITION": graphs.condition, "HOLD": graphs.hold}
    lines = [
        "/* pmpc_config.h -- the tuning of this generated controller (smampc.codegen.pmpc_c). */",
        "#ifndef PMPC_CONFIG_H", "#define PMPC_CONFIG_H", "",
        f"#define PMPC_REAL {precision}",
        f"#define PMPC_FLOAT {1 if precision == 'float' else 0}",
        f"#define PMPC_N {n}", f"#define PMPC_K {graphs.n_candidates}",
        f"#define PMPC_NA {len(ALPHAS)}",
        f"#define PMPC_NM {nm}", f"#define PMPC_W {ekf_s.window}",
        f"#define PMPC_QP_CAP {graphs.qp_cap}", f"#define PMPC_N_STARTS {s.n_starts}",
        f"#define PMPC_GN_ITERATIONS {s.gn_iterations}",
        f"#define PMPC_NDAMP {len(s.dampings)}",
        "#define PMPC_DAMPINGS {" + ", ".join(_c_double(v) for v in s.dampings) + "}",
        "#define PMPC_THETA {" + ", ".join(_c_double(v) for v in theta) + "}",
        "#define PMPC_EMPTY_MEMORY {" + ", ".join(_c_double(v) for v in empty) + "}",
        f"#define PMPC_HOLD_CURRENT {_c_double(hold_current)}",
        f"#define PMPC_U_MAX {_c_double(s.u_max)}",
        f"#define PMPC_Y_MIN {_c_double(s.y_min)}", f"#define PMPC_Y_MAX {_c_double(s.y_max)}",
        f"#define PMPC_LATCH_AFTER {s.latch_after}",
        f"#define PMPC_GATE_LIMIT {ekf_s.gate_limit}",
        f"#define PMPC_NIS_LIMIT {_c_double(ekf_s.nis_limit)}",
        f"#define PMPC_TMP {tmp}",
        f"#define PMPC_SZ_ARG {max(int(f.sz_arg()) for f in fns)}",
        f"#define PMPC_SZ_RES {max(int(f.sz_res()) for f in fns)}",
        f"#define PMPC_SZ_IW {max(1, max(int(f.sz_iw()) for f in fns))}",
        f"#define PMPC_SZ_W {max(1, max(int(f.sz_w()) for f in fns))}",
    ]
    lines += [f"#define PMPC_FN_{k} {f.name()}" for k, f in names.items()]
    lines += ["", "#endif /* PMPC_CONFIG_H */", ""]
    return "\n".join(lines)


def generate_pmpc(out_dir: str | os.PathLike[str], settings: Any = None, *,
                  theta: Any = (1.0, 0.0, 25.0), hold_current: float = 0.0,
                  precision: str = "double") -> list[Path]:
    """Write the C controller for ``settings`` into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Created if missing; the files listed in the module docstring are (over)written.
    settings : PhysicsMpcSettings, optional
        The tuning (default: the default settings).
    theta : array_like, shape (3,)
        Lot parameters ``[h_scale, shift (K), T_amb (°C)]`` (a grey-box fit's).
    hold_current : float
        The current the wire is held at when the controller starts, A.
    precision : {"double", "float"}
        The C floating type (double: bit-identical to Python on the host).

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ValueError
        Invalid precision, θ or hold current.
    """
    from smampc._lib.validation import check_range
    from smampc.pmpc import PhysicsMpcSettings

    s = PhysicsMpcSettings() if settings is None else settings
    if not isinstance(s, PhysicsMpcSettings):
        raise TypeError(f"settings must be PhysicsMpcSettings, got {type(s).__name__}")
    if precision not in ("double", "float"):
        raise ValueError(f"precision={precision!r} is not one of ('double', 'float')")
    th = lot_vector(theta)
    i0 = check_range("hold_current", hold_current, s.u_min, s.u_max)
    graphs, ekf = pmpc_functions(s)
    fns = _all_functions(graphs, ekf)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tdir = templates_dir() / "pmpc"
    contents = {
        f"{_CORE}.c": core_source(fns, precision),
        "pmpc_config.h": _config_header(s, graphs, ekf, th, i0, precision, fns),
        **{name: (tdir / name).read_text() for name in _FILES},
    }
    written = []
    for name, text in contents.items():
        path = out / name
        path.write_text(text)
        written.append(path)
    return written


@dataclasses.dataclass(frozen=True)
class PmpcBuild:
    """A host build of :func:`generate_pmpc`'s output.

    Attributes
    ----------
    replay : Path
        The trace-replay program.
    flags : tuple of str
    """

    replay: Path
    flags: tuple[str, ...]


def build_pmpc_host(source_dir: str | os.PathLike[str], build_dir: str | os.PathLike[str], *,
                    opt: str = "-O2", extra_flags: tuple[str, ...] = (),
                    compiler: str | None = None) -> PmpcBuild:
    """Compile the replay program with the strict flags (:data:`STRICT_FLAGS`).

    Parameters
    ----------
    source_dir : path
        A directory written by :func:`generate_pmpc`.
    build_dir : path
        Where the program goes (created).
    opt : str
        Optimisation flag.
    extra_flags : tuple of str
        E.g. ``("-fsanitize=address,undefined",)``.
    compiler : str, optional
        Default :func:`smampc.codegen.find_compiler`.

    Returns
    -------
    PmpcBuild

    Raises
    ------
    CompileError
        If compiling fails (a warning is an error).
    """
    src = Path(source_dir).resolve()
    out = Path(build_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cc = find_compiler(compiler)
    flags = (*STRICT_FLAGS, opt, *extra_flags)
    exe = out / "pmpc_replay"
    _run_host([cc, *flags, f"-I{src}", "-o", str(exe), str(src / "pmpc_replay.c"),
               str(src / "pmpc.c"), "-lm"])
    return PmpcBuild(exe, tuple(flags))


@dataclasses.dataclass(frozen=True)
class PmpcCrossBuild:
    """A Cortex-M4F build of :func:`generate_pmpc`'s output (QEMU test program).

    Attributes
    ----------
    elf : Path
        The QEMU program (:file:`templates/pmpc/qemu_main.c` with the trace).
    controller_size : SectionSizes
        ``pmpc.o`` alone: what the controller adds to a firmware image (flash = text +
        data, static RAM = data + bss; its state is the caller's ``pmpc_state``).
    elf_size : SectionSizes
        The whole test program (newlib's printf and the trace included).
    """

    elf: Path
    controller_size: Any
    elf_size: Any


def _trace_header(y: np.ndarray, w: np.ndarray) -> str:
    rows = ",\n".join("  {" + ", ".join(_c_double(v) for v in row) + "}" for row in w)
    ys = ",\n".join("  " + _c_double(v) for v in y)
    return (
        "/* trace_data.h -- recorded trace for qemu_main.c; generated by smampc. */\n"
        "#include <math.h>\n"
        f"#define PMPC_TRACE_N {y.shape[0]}\n"
        f"static const double pmpc_trace_y[{y.shape[0]}] = {{\n{ys}\n}};\n"
        f"static const double pmpc_trace_w[{y.shape[0]}][{w.shape[1]}] = {{\n{rows}\n}};\n"
    )


def build_pmpc_cortex_m4(source_dir: str | os.PathLike[str], build_dir: str | os.PathLike[str],
                         trace_y: Any, trace_w: Any, *, opt: str = "-O2") -> PmpcCrossBuild:
    """Cross-compile the controller and its QEMU trace replay for a Cortex-M4F.

    The flags and the start-up code are the adaptive controller's
    (:data:`smampc.codegen.CORTEX_M4F_FLAGS`, ``templates/cortex_m4/startup.c`` and
    ``mps2_an386.ld``): hard-float ABI with the single-precision FPU, so a ``float``
    generation runs on the FPU and a ``double`` one in software floating point.

    Parameters
    ----------
    source_dir : path
        A directory written by :func:`generate_pmpc`.
    build_dir : path
        Output directory (created).
    trace_y : array_like, shape (n,)
        Measurements, mm (NaN/Inf allowed).
    trace_w : array_like, shape (n, N + 1)
        Reference previews, mm.
    opt : str
        Optimisation flag.

    Returns
    -------
    PmpcCrossBuild

    Raises
    ------
    RuntimeError
        If ``arm-none-eabi-gcc`` is missing.
    CompileError
        If a compile or link fails.
    """
    from smampc.codegen._cross import CORTEX_M4F_FLAGS, _run, _tool, section_sizes

    src = Path(source_dir).resolve()
    out = Path(build_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    y = np.asarray(trace_y, dtype=float).ravel()
    w = np.asarray(trace_w, dtype=float)
    if w.ndim != 2 or w.shape[0] != y.shape[0]:
        raise ValueError(f"trace_w has shape {w.shape}; ({y.shape[0]}, N + 1) expected")
    (out / "trace_data.h").write_text(_trace_header(y, w))
    cc = _tool("arm-none-eabi-gcc")
    tdir = templates_dir()
    base = [cc, *CORTEX_M4F_FLAGS, opt, "-ffunction-sections", "-fdata-sections"]
    obj = out / "pmpc.o"
    _run([*base, *STRICT_FLAGS, f"-I{src}", "-c", str(src / "pmpc.c"), "-o", str(obj)])
    elf = out / "pmpc_qemu.elf"
    _run([*base, "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{src}", f"-I{out}",
          "--specs=rdimon.specs", f"-T{tdir / 'cortex_m4' / 'mps2_an386.ld'}",
          "-Wl,--gc-sections", str(tdir / "cortex_m4" / "startup.c"),
          str(tdir / "pmpc" / "qemu_main.c"), str(obj), "-lm", "-o", str(elf)])
    return PmpcCrossBuild(elf, section_sizes(obj), section_sizes(elf))


@dataclasses.dataclass(frozen=True)
class PmpcQemuRun:
    """What :func:`run_pmpc_qemu` measured.

    Attributes
    ----------
    u : ndarray
        The command of every step, A.
    instructions : ndarray
        Instructions executed by every ``pmpc_step`` (SysTick ticks × the calibrated
        instructions per tick, module :file:`qemu_main.c`).
    per_tick : float
        Instructions per SysTick tick (calibration).
    state_bytes : int
        ``sizeof(pmpc_state)``.
    text : str
        The program's output.
    """

    u: np.ndarray
    instructions: np.ndarray
    per_tick: float
    state_bytes: int
    text: str


def run_pmpc_qemu(elf: str | os.PathLike[str], *, timeout: float = 300.0) -> PmpcQemuRun:
    """Run the QEMU program of :func:`build_pmpc_cortex_m4` with ``-icount shift=0``.

    Parameters
    ----------
    elf : path
    timeout : float
        s.

    Returns
    -------
    PmpcQemuRun

    Raises
    ------
    RuntimeError
        If QEMU is missing, fails or times out, or the output is incomplete.
    """
    import re
    import subprocess

    from smampc.codegen._cross import _tool

    cmd = [_tool("qemu-system-arm"), "-M", "mps2-an386", "-nographic", "-monitor", "none",
           "-icount", "shift=0", "-semihosting-config", "enable=on,target=native",
           "-kernel", str(elf)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              check=False, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"QEMU did not finish within {timeout:g} s") from exc
    text = proc.stdout
    if proc.returncode != 0 or "# done" not in text:
        raise RuntimeError(f"QEMU exited with {proc.returncode}:\n{text}\n{proc.stderr}")
    cal = re.search(r"# calibration ticks=(\d+) instructions=(\d+)", text)
    st = re.search(r"state_bytes=(\d+)", text)
    if cal is None or st is None or int(cal.group(1)) == 0:
        raise RuntimeError(f"the QEMU output has no calibration:\n{text}")
    per_tick = int(cal.group(2)) / int(cal.group(1))
    rows = np.array([[float(v) for v in line.split(",")] for line in text.splitlines()
                     if line.strip() and not line.startswith("#")], dtype=float)
    return PmpcQemuRun(rows[:, 0], rows[:, 1] * per_tick, per_tick, int(st.group(1)), text)


def pmpc_codegen_main(out_dir: str | os.PathLike[str], *, precision: str = "double",
                      horizon: int | None = None, embedded: bool = False,
                      theta: Any = (1.0, 0.0, 25.0), hold_current: float = 0.0) -> int:
    """``smampc codegen --controller pmpc``: write the C controller into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output directory.
    precision : {"double", "float"}
        C floating type.
    horizon : int, optional
        N (default the settings' 50, or the embedded tuning's 30).
    embedded : bool
        Start from :data:`EMBEDDED_SETTINGS`.
    theta : sequence of 3 float
        Lot parameters of the predictor.
    hold_current : float
        Start current, A.

    Returns
    -------
    int
        0 on success, 2 on invalid arguments (the message on stderr).
    """
    import sys

    from smampc.pmpc import PhysicsMpcSettings

    try:
        kw: dict[str, Any] = dict(EMBEDDED_SETTINGS) if embedded else {}
        if horizon is not None:
            kw["horizon"] = horizon
            base = kw.get("candidate_lengths", PhysicsMpcSettings.candidate_lengths)
            kw["candidate_lengths"] = tuple(m for m in base if m < horizon) or (1,)
        s = PhysicsMpcSettings(**kw)
        files = generate_pmpc(out_dir, s, theta=theta, hold_current=hold_current,
                              precision=precision)
    except (TypeError, ValueError, OSError) as exc:
        print(f"smampc codegen: {exc}", file=sys.stderr)
        return 2
    print(f"smampc codegen: {Path(out_dir)} (pmpc, N = {s.horizon}, {precision}): wrote "
          f"{len(files)} files")
    print(f"build with: cc -std=c99 -O2 -I{Path(out_dir)} {Path(out_dir) / 'pmpc_replay.c'} "
          f"{Path(out_dir) / 'pmpc.c'} -lm")
    return 0
