"""The time floor of a CasADi SX Function: its critical path and its issue bound, in cycles.

A straight-line program of ``N`` arithmetic operations cannot run faster than

* its **critical path**: the longest chain of dependent operations, each weighted by its
  latency (the next operation of the chain cannot start before the previous one's result
  exists), and
* its **issue bound**: ``N / width`` cycles on a core that starts at most ``width``
  floating-point operations per cycle (4 here: two multiply/add pipes, two more ports for
  compares, selections, moves),

so ``floor = max(critical path, N / width)`` cycles; divided by the clock frequency it is the
shortest time any compiler could reach on that core. A measured step time divided by this
floor says how much of the step's time is scheduling, register spills, loads and stores,
branch misses and the wrapper — the part that code can win back — independently of the host.

:func:`step_floor` walks the Function's own instruction list (``n_instructions``,
``instruction_id``, ``instruction_input``, ``instruction_output``: the algorithm CasADi's
virtual machine runs and both C emitters translate operation for operation), resolves every
operand to the instruction that last wrote its work slot, and computes the longest
latency-weighted chain with the table :data:`LATENCY` (cycles):

========================================  =======
operation                                 cycles
========================================  =======
divide, reciprocal (``1/x``)              13
multiply, add, subtract, square, ``2x``   3
square root                               20
compare, select (``if_else_zero``),       1
logic (not, and, or), ``fabs``, negate,
``fmin``/``fmax``
copy (``assign``)                         0
input, constant, output                   0 (not counted as arithmetic)
any other operation                       20 (:data:`OTHER_LATENCY`)
========================================  =======

The divide, multiply/add and compare figures are a table for an x86-64 core (the
double-precision ``divsd`` of AMD Zen is 8–13 cycles, ``mulsd``/``addsd`` 3); the benchmark
(``benchmarks/bench_codegen.py``) measures the dependent multiply–add and divide latencies of
the host it runs on and prints them beside the floor, so the table can be checked there.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import casadi as ca

__all__ = ["ISSUE_WIDTH", "LATENCY", "OTHER_LATENCY", "FloorAnalysis", "op_name", "step_floor"]

#: cycles per operation on the dependency chain (see the module docstring)
LATENCY: dict[int, int] = {
    ca.OP_DIV: 13,
    ca.OP_INV: 13,
    ca.OP_MUL: 3,
    ca.OP_ADD: 3,
    ca.OP_SUB: 3,
    ca.OP_SQ: 3,
    ca.OP_TWICE: 3,
    ca.OP_SQRT: 20,
    ca.OP_LT: 1,
    ca.OP_LE: 1,
    ca.OP_EQ: 1,
    ca.OP_NE: 1,
    ca.OP_NOT: 1,
    ca.OP_AND: 1,
    ca.OP_OR: 1,
    ca.OP_IF_ELSE_ZERO: 1,
    ca.OP_FABS: 1,
    ca.OP_NEG: 1,
    ca.OP_FMIN: 1,
    ca.OP_FMAX: 1,
    ca.OP_ASSIGN: 0,
}
#: cycles charged to an operation that :data:`LATENCY` does not list (e.g. ``exp``)
OTHER_LATENCY = 20
#: floating-point operations a core starts per cycle (the issue bound's divisor)
ISSUE_WIDTH = 4
#: instructions that move data in or out and cost nothing on the chain
_NON_ARITHMETIC = frozenset({ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST})

_NAMES = {
    ca.OP_DIV: "div", ca.OP_INV: "inv", ca.OP_MUL: "mul", ca.OP_ADD: "add", ca.OP_SUB: "sub",
    ca.OP_SQ: "sq", ca.OP_TWICE: "twice", ca.OP_SQRT: "sqrt", ca.OP_LT: "lt", ca.OP_LE: "le",
    ca.OP_EQ: "eq", ca.OP_NE: "ne", ca.OP_NOT: "not", ca.OP_AND: "and", ca.OP_OR: "or",
    ca.OP_IF_ELSE_ZERO: "if_else_zero", ca.OP_FABS: "fabs", ca.OP_NEG: "neg",
    ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax", ca.OP_ASSIGN: "assign", ca.OP_INPUT: "input",
    ca.OP_OUTPUT: "output", ca.OP_CONST: "const",
}


def op_name(op: int) -> str:
    """A short name of a CasADi operation code.

    Parameters
    ----------
    op : int
        A CasADi operation code (``casadi.OP_*``).

    Returns
    -------
    str
        Its name in :data:`LATENCY`'s terms (``"div"``, ``"mul"`` …), ``"op<k>"`` for others.
    """
    return _NAMES.get(op, f"op{op}")


@dataclass(frozen=True)
class FloorAnalysis:
    """The floor of one Function (all figures in cycles unless named otherwise).

    Attributes
    ----------
    name : str
        The Function's name.
    n_instructions : int
        Every instruction of the algorithm (inputs, constants and outputs included).
    n_arithmetic : int
        Instructions that compute (all but input, constant and output).
    critical_path : int
        Latency-weighted length of the longest dependency chain, cycles.
    issue_bound : float
        ``n_arithmetic / ISSUE_WIDTH``, cycles.
    path_ops : Counter
        Operation name → how often it occurs on one longest chain (e.g. its divisions).
    op_counts : Counter
        Operation name → how often it occurs in the whole Function.
    path : tuple of int
        The instruction indices of that chain, from its first operation to its output.
    """

    name: str
    n_instructions: int
    n_arithmetic: int
    critical_path: int
    issue_bound: float
    path_ops: Counter[str] = field(default_factory=Counter)
    op_counts: Counter[str] = field(default_factory=Counter)
    path: tuple[int, ...] = ()

    @property
    def floor_cycles(self) -> float:
        """``max(critical_path, issue_bound)``, cycles."""
        return max(float(self.critical_path), self.issue_bound)

    @property
    def bound_by(self) -> str:
        """``"latency"`` if the critical path sets the floor, else ``"issue"``."""
        return "latency" if self.critical_path >= self.issue_bound else "issue"

    def floor_ns(self, ghz: float) -> float:
        """The floor in ns at a given clock.

        Parameters
        ----------
        ghz : float
            Clock frequency, GHz (cycles per ns), > 0.

        Returns
        -------
        float
            :attr:`floor_cycles` / ``ghz``, ns.

        Raises
        ------
        ValueError
            If ``ghz`` is not > 0.
        """
        if not ghz > 0.0:
            raise ValueError(f"ghz={ghz!r} must be > 0")
        return self.floor_cycles / ghz


def step_floor(fn: Any) -> FloorAnalysis:
    """Critical path and issue bound of the SX Function ``fn`` (see the module docstring).

    Parameters
    ----------
    fn : casadi.Function
        An SX Function (``Function.is_a("SXFunction")``), e.g. the adaptive step.

    Returns
    -------
    FloorAnalysis

    Raises
    ------
    TypeError
        If ``fn`` is not a CasADi SX Function.
    """
    if not isinstance(fn, ca.Function) or not fn.is_a("SXFunction"):
        raise TypeError(f"fn must be a casadi SX Function, got {type(fn).__name__}")
    n = fn.n_instructions()
    ops = [fn.instruction_id(k) for k in range(n)]
    slot_writer: dict[int, int] = {}
    finish = [0] * n  # cycle at which instruction k's result exists
    pred = [-1] * n  # the operand that arrives last (the chain's previous link)
    counts: Counter[str] = Counter()
    n_arith = 0
    end, end_k = 0, -1
    for k in range(n):
        op = ops[k]
        counts[op_name(op)] += 1
        if op in (ca.OP_INPUT, ca.OP_CONST):
            slot_writer[fn.instruction_output(k)[0]] = k
            continue
        # an output's instruction_input is (work slot, …); every other operand is a slot
        srcs = fn.instruction_input(k)
        operands = [slot_writer[srcs[0]]] if op == ca.OP_OUTPUT else [slot_writer[s] for s in srcs]
        start, last = 0, -1
        for d in operands:
            if finish[d] >= start:
                start, last = finish[d], d
        pred[k] = last
        if op == ca.OP_OUTPUT:
            finish[k] = start
            if start > end:
                end, end_k = start, k
            continue
        n_arith += 1
        finish[k] = start + LATENCY.get(op, OTHER_LATENCY)
        slot_writer[fn.instruction_output(k)[0]] = k
    path: list[int] = []
    k = end_k
    while k >= 0:
        if ops[k] not in _NON_ARITHMETIC:
            path.append(k)
        k = pred[k]
    path.reverse()
    path_ops: Counter[str] = Counter(op_name(ops[k]) for k in path)
    return FloorAnalysis(
        name=str(fn.name()),
        n_instructions=n,
        n_arithmetic=n_arith,
        critical_path=end,
        issue_bound=n_arith / ISSUE_WIDTH,
        path_ops=path_ops,
        op_counts=counts,
        path=tuple(path),
    )
