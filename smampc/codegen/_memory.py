"""What the generated controller costs on a Cortex-M4F: flash, RAM, stack, instructions per step.

:func:`memory_report` cross-compiles the library (``lib/``) with ``arm-none-eabi-gcc`` for the
Cortex-M4F (:data:`~smampc.codegen.CORTEX_M4F_FLAGS`) and measures

* **flash and static RAM** of the controller object (``arm-none-eabi-size``: text + data,
  data + bss) and the size of ``smampc_state`` (the one object a firmware keeps, measured as
  the ``.bss`` of an object that defines one);
* **stack, static**: GCC's ``-fstack-usage`` frame of every function and, from the call graph
  of ``-fcallgraph-info=su``, the deepest chain of frames below ``smampc_step`` — routines
  outside the object (libgcc's soft-float helpers, libm) are listed, not counted;
* optionally, by running ``templates/cortex_m4/qemu_count.c`` on ``qemu-system-arm -M
  mps2-an386 -icount shift=0`` over a trace (:func:`count_cortex_m4`): **instructions per step**
  (QEMU's instruction-counting clock read through SysTick, calibrated in the same run by a loop
  of known length; resolution one SysTick tick = 40 instructions) and **stack, measured** (the
  deepest word a step wrote in a painted stack, every library routine included).

Instructions are not cycles: the estimate at a clock frequency assumes one cycle per
instruction (:data:`CPI_LOW`, the Cortex-M4's single-cycle ALU/FPU instructions from
zero-wait-state memory: the lower bound) to :data:`CPI_HIGH` (loads at 2 cycles, taken
branches at 2–4, ``vdiv``/``vsqrt`` at 14, flash wait states past the ART accelerator: a
generous bound). The report states both.

:meth:`MemoryReport.write` puts ``memory.json`` and ``memory.md`` into a directory.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from smampc._lib.validation import check_array, check_range
from smampc.codegen._build import STRICT_FLAGS, CompileError
from smampc.codegen._cross import (
    CORTEX_M4F_FLAGS,
    _tool,
    _trace_header,
    section_sizes,
)
from smampc.codegen._generate import library_dir, templates_dir

__all__ = [
    "CLOCK_HZ",
    "CPI_HIGH",
    "CPI_LOW",
    "MemoryReport",
    "StepCount",
    "count_cortex_m4",
    "memory_report",
    "model_loop_trace",
    "stack_usage",
]

#: the clock the cycle estimate is given at, Hz (an STM32F4 at its maximum)
CLOCK_HZ = 168e6
#: cycles per instruction: the lower bound (single-cycle instructions, no wait states)
CPI_LOW = 1.0
#: cycles per instruction: a generous upper bound (loads, branches, divides, flash waits)
CPI_HIGH = 2.0
_ENTRY = "smampc_step"


def _run(cmd: list[str], timeout: float | None = None) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=timeout)
    if proc.returncode != 0:
        raise CompileError(cmd, proc.stderr + proc.stdout)
    return proc.stdout


def stack_usage(su_file: str | os.PathLike[str], ci_file: str | os.PathLike[str],
                entry: str = _ENTRY) -> dict[str, Any]:
    """The static stack figures of GCC's ``-fstack-usage`` and ``-fcallgraph-info=su`` output.

    Parameters
    ----------
    su_file : path
        The ``.su`` file (``file:line:col:function<TAB>bytes<TAB>kind`` per function).
    ci_file : path
        The ``.ci`` call graph (VCG format) of the same compile.
    entry : str
        The function whose deepest chain is wanted.

    Returns
    -------
    dict
        ``frames`` (function → frame bytes, largest first), ``kinds`` (function →
        ``static``/``dynamic``/``dynamic,bounded``), ``worst_bytes`` (the deepest chain's sum of
        frames from ``entry``), ``worst_path`` (that chain) and ``external`` (the routines
        called on the way that are not in the object: their stack is not counted).

    Raises
    ------
    ValueError
        If ``entry`` is not in the call graph, or the graph has a cycle through it (the
        bound would be unbounded).
    """
    frames: dict[str, int] = {}
    kinds: dict[str, str] = {}
    for line in Path(su_file).read_text().splitlines():
        parts = line.split("\t")
        if len(parts) == 3:
            name = parts[0].rsplit(":", 1)[-1]
            frames[name] = int(parts[1])
            kinds[name] = parts[2]
    text = Path(ci_file).read_text()
    own: dict[str, int] = {}
    for m in re.finditer(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
        title, label = m.group(1), m.group(2)
        size = re.search(r"\\n(\d+) bytes", label)
        if size is not None:
            own[title] = int(size.group(1))
    edges: dict[str, list[str]] = {}
    for m in re.finditer(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
        edges.setdefault(m.group(1), []).append(m.group(2))
    start = next((t for t in own if t.rsplit(":", 1)[-1] == entry), None)
    if start is None:
        raise ValueError(f"{entry!r} is not in the call graph {ci_file}")
    external: set[str] = set()
    best: dict[str, tuple[int, list[str]]] = {}

    def deepest(node: str, on_path: frozenset[str]) -> tuple[int, list[str]]:
        if node in on_path:
            raise ValueError(f"recursion through {node!r}: the stack is not bounded statically")
        if node in best:
            return best[node]
        if node not in own:
            external.add(node)
            return 0, []
        below = [deepest(c, on_path | {node}) for c in sorted(set(edges.get(node, ())))]
        depth, path = max(below, default=(0, []), key=lambda b: b[0])
        best[node] = (own[node] + depth, [node.rsplit(":", 1)[-1], *path])
        return best[node]

    worst, path = deepest(start, frozenset())
    return {"frames": dict(sorted(frames.items(), key=lambda kv: -kv[1])), "kinds": kinds,
            "worst_bytes": worst, "worst_path": path, "external": sorted(external)}


@dataclass(frozen=True)
class StepCount:
    """Instructions per step and the measured stack peak of a Cortex-M4F run under QEMU.

    Attributes
    ----------
    instructions : ndarray, shape (n,)
        Instructions of every step of the trace (multiples of :attr:`insns_per_tick`).
    insns_per_tick : float
        Instructions per SysTick tick, calibrated in the run (40 for QEMU's 25 MHz SysTick
        and ``-icount shift=0``).
    stack_peak_bytes : int
        The deepest stack any step reached below ``main``'s stack pointer, bytes (painting).
    """

    instructions: np.ndarray
    insns_per_tick: float
    stack_peak_bytes: int

    def summary(self, clock_hz: float = CLOCK_HZ) -> dict[str, float]:
        """Median, minimum, maximum and mean instructions per step, and the time per step they
        imply at ``clock_hz`` for :data:`CPI_LOW` and :data:`CPI_HIGH`.

        Parameters
        ----------
        clock_hz : float
            Hz, > 0.

        Returns
        -------
        dict of str to float
            ``median``, ``min``, ``max``, ``mean`` (instructions), ``resolution``
            (instructions per tick), ``us_median_cpi1``, ``us_max_cpi1``, ``us_median_cpi2``,
            ``us_max_cpi2`` (µs per step) and ``clock_hz``.
        """
        clock_hz = check_range("clock_hz", clock_hz, 0.0, lo_open=True)
        n = self.instructions
        med, mx = float(np.median(n)), float(n.max())
        return {"median": med, "min": float(n.min()), "max": mx, "mean": float(n.mean()),
                "resolution": self.insns_per_tick, "clock_hz": clock_hz,
                "us_median_cpi1": med * CPI_LOW / clock_hz * 1e6,
                "us_max_cpi1": mx * CPI_LOW / clock_hz * 1e6,
                "us_median_cpi2": med * CPI_HIGH / clock_hz * 1e6,
                "us_max_cpi2": mx * CPI_HIGH / clock_hz * 1e6}


def _m4_object(src: Path, out: Path, name: str, opt: str, extra: list[str]) -> Path:
    obj = out / f"{name}.o"
    _run([_tool("arm-none-eabi-gcc"), *CORTEX_M4F_FLAGS, opt, "-ffunction-sections",
          "-fdata-sections", *STRICT_FLAGS, *extra, "-c", str(src), "-o", str(obj)])
    return obj


def count_cortex_m4(
    source_dir: str | os.PathLike[str],
    build_dir: str | os.PathLike[str],
    trace_y: ArrayLike,
    trace_w: ArrayLike,
    *,
    opt: str = "-O2",
    timeout: float = 300.0,
    history: tuple[float, float] | None = None,
) -> StepCount:
    """Instructions per step and the stack peak of the controller on a Cortex-M4F under QEMU.

    Parameters
    ----------
    source_dir : path
        A directory written by :func:`~smampc.codegen.generate`.
    build_dir : path
        Output directory (created): ``trace_data.h``, ``smampc_count.elf``.
    trace_y : array_like, shape (n,)
        Measurements (mm), 1 ≤ n ≤ 4096 (the per-step counts are kept in the target's RAM).
    trace_w : array_like, shape (n, NW)
        Reference previews (mm).
    opt : str
        Optimisation flag.
    timeout : float
        s, > 0, for the QEMU run.
    history : (current A, duration s), optional
        The command history before the trace (``smampc_set_history`` after
        ``smampc_init``); default: the worst-case start.

    Returns
    -------
    StepCount
        The counts of every step, the calibration and the stack peak.

    Raises
    ------
    ValueError
        If the trace is empty, longer than 4096 or its shapes disagree.
    RuntimeError
        If the toolchain or QEMU is missing, QEMU fails, or its output is incomplete.
    CompileError
        If a compile fails.
    """
    lib = library_dir(source_dir)
    out = Path(build_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    y = check_array("trace_y", trace_y, finite=False)
    w = check_array("trace_w", trace_w, ndim=2)
    if not 1 <= y.shape[0] <= 4096 or w.shape[0] != y.shape[0]:
        raise ValueError(f"trace_y has {y.shape[0]} values and trace_w {w.shape[0]} rows; "
                         "the same number, 1 to 4096, is needed")
    timeout = check_range("timeout", timeout, 0.0, lo_open=True)
    (out / "trace_data.h").write_text(_trace_header(y, w, history))
    m4 = templates_dir() / "cortex_m4"
    obj = _m4_object(lib / "smampc.c", out, "smampc", opt, [])
    elf = out / "smampc_count.elf"
    _run([_tool("arm-none-eabi-gcc"), *CORTEX_M4F_FLAGS, opt, "-ffunction-sections",
          "-fdata-sections", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{lib}", f"-I{out}",
          "--specs=rdimon.specs", f"-T{m4 / 'mps2_an386.ld'}", "-Wl,--gc-sections",
          str(m4 / "startup.c"), str(m4 / "qemu_count.c"), str(obj), "-lm", "-o", str(elf)])
    cmd = [_tool("qemu-system-arm"), "-M", "mps2-an386", "-icount", "shift=0", "-nographic",
           "-monitor", "none", "-semihosting-config", "enable=on,target=native",
           "-kernel", str(elf)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"QEMU did not finish within {timeout:g} s") from exc
    return _parse_count(proc.stdout, proc.returncode, y.shape[0])


def _parse_count(text: str, returncode: int, n: int) -> StepCount:
    cal = re.search(r"# count ticks_per_400000_insns=(\d+) empty_ticks=(\d+)", text)
    stack = re.search(r"# stack peak_bytes=(\d+) painted_bytes=(\d+)", text)
    steps = [int(v) for v in re.findall(r"^# step \d+ (\d+)$", text, flags=re.M)]
    if returncode != 0 or cal is None or stack is None or len(steps) != n:
        raise RuntimeError(f"the QEMU count run failed (exit {returncode}):\n{text[-2000:]}")
    ticks = int(cal.group(1))
    if ticks <= 0:
        raise RuntimeError("SysTick did not count: QEMU must run with -icount")
    per_tick = 400000.0 / ticks
    empty = int(cal.group(2))
    peak, painted = int(stack.group(1)), int(stack.group(2))
    if peak >= painted:
        raise RuntimeError(f"the step used all {painted} painted stack bytes: enlarge PAINT_WORDS")
    counts = (np.array(steps, dtype=float) - empty) * per_tick
    return StepCount(counts, per_tick, peak)


@dataclass(frozen=True)
class MemoryReport:
    """Flash, RAM and stack of the controller on a Cortex-M4F (and instructions, if counted).

    Attributes
    ----------
    precision : str
        The build's floating type.
    opt : str
        The optimisation flag of the measurement.
    flash_bytes : int
        text + data of the controller object.
    static_ram_bytes : int
        data + bss of the controller object (0: it has no mutable global).
    state_bytes : int
        ``sizeof(smampc_state)``, the controller's RAM a firmware keeps.
    stack_static_bytes : int
        The deepest chain of ``-fstack-usage`` frames below ``smampc_step`` (routines outside
        the object not counted: see ``stack["external"]``).
    stack : dict
        :func:`stack_usage`'s result.
    count : dict, optional
        :meth:`StepCount.summary` plus ``stack_measured_bytes`` and ``steps``, when counted.
    """

    precision: str
    opt: str
    flash_bytes: int
    static_ram_bytes: int
    state_bytes: int
    stack_static_bytes: int
    stack: dict[str, Any] = field(default_factory=dict)
    count: dict[str, float] | None = None

    def to_json(self) -> str:
        """The report as JSON text (sorted keys)."""
        return json.dumps({"target": "cortex-m4f", "flags": list(CORTEX_M4F_FLAGS),
                           **asdict(self)}, indent=1, sort_keys=True) + "\n"

    def to_markdown(self) -> str:
        """The report as a Markdown table, with the method in a few lines."""
        rows = [
            ("flash (text + data of the controller object)", f"{self.flash_bytes:,} B"),
            ("static RAM (data + bss of the object)", f"{self.static_ram_bytes:,} B"),
            ("`smampc_state` (the RAM the firmware keeps)", f"{self.state_bytes:,} B"),
            ("stack, static (-fstack-usage call graph below smampc_step)",
             f"{self.stack_static_bytes:,} B"),
        ]
        c = self.count
        if c is not None:
            rows += [
                ("stack, measured (painted, QEMU)", f"{int(c['stack_measured_bytes']):,} B"),
                (f"instructions per step (median / max of {int(c['steps'])})",
                 f"{c['median']:,.0f} / {c['max']:,.0f} (± {c['resolution']:.0f})"),
                (f"time per step at {c['clock_hz'] / 1e6:g} MHz, CPI {CPI_LOW:g} (median / max)",
                 f"{c['us_median_cpi1']:.1f} / {c['us_max_cpi1']:.1f} µs"),
                (f"time per step at {c['clock_hz'] / 1e6:g} MHz, CPI {CPI_HIGH:g} (median / max)",
                 f"{c['us_median_cpi2']:.1f} / {c['us_max_cpi2']:.1f} µs"),
            ]
        lines = [f"# smampc on a Cortex-M4F ({self.precision} build, {self.opt})", "",
                 "| what | value |", "|---|---:|", *(f"| {a} | {b} |" for a, b in rows), "",
                 "Compiled with `arm-none-eabi-gcc " + " ".join(CORTEX_M4F_FLAGS)
                 + f" {self.opt} -fstack-usage -fcallgraph-info=su`; sizes by "
                 "`arm-none-eabi-size`. Deepest static chain: "
                 + " → ".join(f"`{f}`" for f in self.stack.get("worst_path", [])) + "."]
        ext = self.stack.get("external", [])
        if ext:
            lines.append("Not counted in the static figure (outside the object): "
                         + ", ".join(f"`{e}`" for e in ext) + ".")
        if c is not None:
            lines.append(
                "Instructions: `qemu-system-arm -M mps2-an386 -icount shift=0` (one virtual ns "
                "per instruction) read through SysTick, calibrated by a loop of known length; "
                f"one tick = {c['resolution']:.0f} instructions. Cycles are not measured: the "
                f"times assume {CPI_LOW:g} cycle per instruction (lower bound) and {CPI_HIGH:g} "
                "(loads, branches, divides, flash wait states).")
        return "\n".join(lines) + "\n"

    def write(self, directory: str | os.PathLike[str]) -> tuple[Path, Path]:
        """Write ``memory.json`` and ``memory.md`` into ``directory`` (created).

        Parameters
        ----------
        directory : path
            Where to write.

        Returns
        -------
        tuple of Path
            The JSON and the Markdown file.
        """
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        (d / "memory.json").write_text(self.to_json())
        (d / "memory.md").write_text(self.to_markdown())
        return d / "memory.json", d / "memory.md"


def memory_report(
    source_dir: str | os.PathLike[str],
    build_dir: str | os.PathLike[str],
    *,
    opt: str = "-O2",
    trace: tuple[ArrayLike, ArrayLike] | None = None,
    timeout: float = 300.0,
    history: tuple[float, float] | None = None,
) -> MemoryReport:
    """Measure flash, RAM and stack of the generated controller for a Cortex-M4F.

    Parameters
    ----------
    source_dir : path
        A directory written by :func:`~smampc.codegen.generate`.
    build_dir : path
        Where the objects, ``.su`` and ``.ci`` files go (created).
    opt : str
        Optimisation flag.
    trace : (trace_y, trace_w), optional
        Also count instructions per step and measure the stack under QEMU on this trace
        (:func:`count_cortex_m4`).
    timeout : float
        s, for the QEMU run.
    history : (current A, duration s), optional
        The trace's start (:func:`count_cortex_m4`); default: the worst-case start.

    Returns
    -------
    MemoryReport
        The figures; :meth:`MemoryReport.write` stores them.

    Raises
    ------
    RuntimeError
        If ``arm-none-eabi-gcc`` (or, with ``trace``, QEMU) is missing.
    CompileError
        If a compile fails.
    """
    lib = library_dir(source_dir)
    out = Path(build_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    manifest: Mapping[str, Any] = {}
    for cand in (lib.parent / "smampc_manifest.json", lib / "smampc_manifest.json"):
        if cand.is_file():
            manifest = json.loads(cand.read_text())
            break
    obj = _m4_object(lib / "smampc.c", out, "smampc", opt,
                     ["-fstack-usage", "-fcallgraph-info=su"])
    sizes = section_sizes(obj)
    stack = stack_usage(out / "smampc.su", out / "smampc.ci")
    probe = out / "state_probe.c"
    probe.write_text('#include "smampc.h"\nsmampc_state smampc_probe_state;\n')
    state = section_sizes(_m4_object(probe, out, "state_probe", opt, [f"-I{lib}"])).bss
    count: dict[str, float] | None = None
    if trace is not None:
        sc = count_cortex_m4(source_dir, out / "count", trace[0], trace[1], opt=opt,
                             timeout=timeout, history=history)
        count = {**sc.summary(), "stack_measured_bytes": float(sc.stack_peak_bytes),
                 "steps": float(sc.instructions.size)}
    return MemoryReport(str(manifest.get("precision", "double")), opt, sizes.flash, sizes.ram,
                        state, int(stack["worst_bytes"]), stack, count)


def model_loop_trace(controller: Any, model: Any, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """A closed-loop trace of ``controller`` against ``model`` (no simulator): for counting.

    The plant is the CARIMA model itself without noise, ``A y(t) = B u(t−1−d)`` (the
    controller's own start-up model: a stand-in, so a path through the estimator, the law and
    the limits is exercised); the reference steps from 2 to 4 mm at a third of the run and then
    follows a sine of 3 ± 1 mm.

    Parameters
    ----------
    controller : AdaptiveGpc
        A fresh controller (it is stepped ``n`` times).
    model : Carima
        The plant model (ascending powers of q⁻¹).
    n : int
        Samples, 1 … 4096.

    Returns
    -------
    trace_y : ndarray, shape (n,)
        Measurements the controller saw, mm.
    trace_w : ndarray, shape (n, horizon + 1)
        Reference previews it was given, mm.
    """
    from smampc._lib.validation import check_int

    n = check_int("n", n, 1, 4096)
    nw = int(controller.horizon) + 1
    k = np.arange(n + nw)
    r = np.where(k < n // 3, 2.0, 4.0)
    r = np.where(k < 2 * n // 3, r, 3.0 + np.sin(2 * np.pi * (k - 2 * n // 3) / 100.0))
    a, b, d = np.asarray(model.a, float), np.asarray(model.b, float), int(model.delay)
    y_hist = np.zeros(n + len(a))
    u_hist = np.zeros(n + len(b) + d + 1)
    ys, ws = np.zeros(n), np.zeros((n, nw))
    off_y, off_u = len(a), len(b) + d + 1
    for t in range(n):
        yt = -float(np.dot(a[1:], y_hist[off_y + t - 1 - np.arange(len(a) - 1)]))
        yt += float(np.dot(b, u_hist[off_u + t - 1 - d - np.arange(len(b))]))
        y_hist[off_y + t] = yt
        ys[t], ws[t] = yt, r[t:t + nw]
        u_hist[off_u + t] = controller.step(yt, ws[t])
    return ys, ws
