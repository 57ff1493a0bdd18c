"""Load-independent figures of a built step: where its machine instructions go.

The timings of ``bench_codegen.py`` move with the host's load and clock; these counts do not:

* :func:`callgrind_per_step` — machine instructions executed per step (valgrind's callgrind,
  collecting inside ``smampc_step`` only), in total and per function (the core's ISA clone, the
  wrapper's ``step_run`` with its finiteness check of the next state, copies and events);
* :func:`static_profile` — per function of the binary (objdump): code bytes, instructions, the
  stack frame, spill stores (a vector register stored to the stack), reloads (loaded from the
  stack into a register) and stack operands folded into arithmetic.

Both need the tools (valgrind, objdump) and return ``None`` without them, so the benchmark still
runs where they are missing. x86-64 only for the static counts (AT&T syntax of GNU objdump).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

__all__ = ["FunctionProfile", "callgrind_per_step", "machine_lines", "static_profile"]


def callgrind_per_step(program: Path, args: list[str], n_steps: int,
                       entry: str = "smampc_step") -> dict[str, float] | None:
    """Machine instructions per step executed inside ``entry`` (callgrind's Ir), by function.

    Parameters
    ----------
    program : Path
        An executable that calls ``entry`` ``n_steps`` times (the generated ``replay``).
    args : list of str
        Its arguments (the trace).
    n_steps : int
        Calls of ``entry`` in the run.
    entry : str, optional
        The function whose calls (and everything below them) are counted.

    Returns
    -------
    dict or None
        ``{"total": Ir per step, <function>: Ir per step, …}``, functions of at least 1 % of the
        total; ``None`` when valgrind or callgrind_annotate is missing or the run fails.
    """
    valgrind, annotate = shutil.which("valgrind"), shutil.which("callgrind_annotate")
    if valgrind is None or annotate is None:
        return None
    with tempfile.TemporaryDirectory(prefix="smampc_cg_") as tmp:
        out = Path(tmp) / "callgrind.out"
        run = subprocess.run([valgrind, "--tool=callgrind", f"--toggle-collect={entry}",
                              f"--callgrind-out-file={out}", str(program), *args],
                             capture_output=True, text=True, check=False)
        if run.returncode != 0 or not out.exists():
            return None
        text = subprocess.run([annotate, str(out)], capture_output=True, text=True,
                              check=False).stdout
    m = re.search(r"^\s*([\d,]+)\s+\(100\.0+%\)\s+PROGRAM TOTALS", text, re.M)
    if m is None:
        return None
    total = int(m.group(1).replace(",", ""))
    result = {"total": total / n_steps}
    for line in text.splitlines():
        f = re.match(r"^\s*([\d,]+)\s+\(\s*([\d.]+)%\)\s+\S*?:(\S+)", line)
        if f and "PROGRAM TOTALS" not in line and float(f.group(2)) >= 1.0:
            result[f.group(3)] = int(f.group(1).replace(",", "")) / n_steps
    return result


@dataclass(frozen=True)
class FunctionProfile:
    """Static counts of one function of a binary (x86-64).

    Attributes
    ----------
    name : str
        Symbol name.
    n_bytes, n_instructions : int
        Code size and instructions of its body.
    frame_bytes : int
        The stack frame it reserves (``sub $N, %rsp``; 0 without one).
    spill_stores : int
        Vector registers stored to the stack (``movsd``/``vmovsd``/``movapd``/… ``%xmm → (%rsp)``).
    reloads : int
        Loads from the stack into a vector register (a move: not folded into arithmetic).
    folded : int
        Other instructions with a stack memory operand (reloads folded into arithmetic).
    """

    name: str
    n_bytes: int
    n_instructions: int
    frame_bytes: int
    spill_stores: int
    reloads: int
    folded: int


_MOVES = re.compile(r"^v?mov(sd|ss|apd|aps|upd|ups|q|dqa|dqu)$")


def static_profile(binary: Path, pattern: str) -> list[FunctionProfile] | None:
    """Static counts of every function of ``binary`` whose name matches ``pattern`` (a
    regular expression, searched), from ``objdump -d``; ``None`` without objdump."""
    objdump = shutil.which("objdump")
    if objdump is None:
        return None
    text = subprocess.run([objdump, "-d", "-w", str(binary)],
                          capture_output=True, text=True, check=False).stdout
    profiles: list[FunctionProfile] = []
    for block in re.split(r"\n(?=[0-9a-f]+ <)", text):
        head = re.match(r"([0-9a-f]+) <([^>]+)>:", block)
        if head is None or not re.search(pattern, head.group(2)):
            continue
        n_bytes = 0
        ins: list[str] = []
        for line in block.splitlines()[1:]:  # "addr:<TAB>raw bytes<TAB>instruction" (-w)
            cols = line.split("\t")
            if len(cols) >= 3 and re.match(r"\s*[0-9a-f]+:$", cols[0]):
                n_bytes += len(cols[1].split())
                ins.append(cols[2].split("#")[0].strip())
        if not ins:
            continue
        frame = stores = reloads = folded = 0
        for i in ins:
            parts = i.split(None, 1)
            op, operands = parts[0], (parts[1] if len(parts) > 1 else "")
            f = re.match(r"\$0x([0-9a-f]+),%rsp$", operands)
            if op == "sub" and f and frame == 0:
                frame = int(f.group(1), 16)
            if "(%rsp)" not in operands:
                continue
            ops = [o.strip() for o in re.split(r",(?![^(]*\))", operands)]
            if _MOVES.match(op) and ops[-1].endswith("(%rsp)") and ops[0].startswith("%xmm"):
                stores += 1
            elif _MOVES.match(op) and ops[0].endswith("(%rsp)") and ops[-1].startswith("%xmm"):
                reloads += 1
            elif ops[-1].startswith("%xmm"):
                folded += 1
        profiles.append(FunctionProfile(head.group(2), n_bytes, len(ins), frame, stores,
                                        reloads, folded))
    return profiles


def machine_lines(replay: Path, csv: Path, n_steps: int, median_ns: float,
                  cycle_ns: float, n_arithmetic: int) -> list[str]:
    """The benchmark's lines for one build: instructions per step by function, the
    instructions per table cycle at ``median_ns``, the ratio to the floor split into its two
    factors, and the static counts of the functions that run (empty where the tools are
    missing).

    With the issue bound as the floor (``n_arithmetic / 4`` table cycles: the graph's
    arithmetic instructions at four a cycle), ``median / floor = (machine instructions /
    n_arithmetic) × (4 / machine instructions per table cycle)``: how many machine
    instructions the compiled step spends per operation of the graph, times how far from four a
    cycle they run."""
    lines: list[str] = []
    ir = callgrind_per_step(replay, [str(csv)], n_steps)
    if ir is not None:
        parts = ", ".join(f"{name} {v:,.0f}" for name, v in ir.items() if name != "total")
        ipc = ir["total"] / (median_ns / cycle_ns)
        lines.append(f"  {ir['total']:,.0f} machine instructions per step (callgrind): {parts}; "
                     f"{ipc:.2f} per table cycle at the median ({median_ns:.0f} ns)")
        lines.append(f"  against the issue bound: {ir['total'] / n_arithmetic:.2f} machine "
                     f"instructions per arithmetic operation of the graph ({n_arithmetic:,}) × "
                     f"4 / {ipc:.2f} per cycle = {ir['total'] / n_arithmetic * 4 / ipc:.2f} × "
                     f"(arithmetic / 4)")
    names = [n for n in (ir or {}) if n != "total"] or ["smampc_core_fast", "step_run"]
    profile = static_profile(replay, "^(" + "|".join(re.escape(n) for n in names) + ")$")
    for p in profile or []:
        lines.append(f"  {p.name}: {p.n_bytes:,} bytes, {p.n_instructions:,} instructions "
                     f"(static), stack frame {p.frame_bytes} B, {p.spill_stores} spill stores, "
                     f"{p.reloads} reloads, {p.folded} stack operands folded into arithmetic")
    return lines
