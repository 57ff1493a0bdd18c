"""A second C emitter for SX Functions: typed booleans, fused selections, no helper calls.

CasADi's code generator writes every value as ``casadi_real``: a comparison becomes a double
0/1, ``a && b`` tests two doubles, and ``if_else(c, a, b)`` — which SX stores as
``if_else_zero(c, a) + if_else_zero(!c, b)`` — becomes two conditional expressions, a negation
and an addition. Compiled, each of these is a compare-and-branch on a double, and the adaptive
step has many selections and boolean operations.

:func:`emit_sx_c` walks the same algorithm (``Function.instruction_*``) and writes

* one C variable per instruction (static single assignment: the compiler allocates registers),
  only for instructions an output depends on;
* an input read where it is used (``arg[i][j]`` in every expression that reads it) instead of
  into a variable: an input already lives in memory, so the compiler may fold the read into the
  arithmetic instruction (a memory operand) instead of keeping the value in a register or
  spilling a copy of it to the stack. On the adaptive step (89 state entries, most read several
  times far apart) this removed ≈ 230 of ≈ 4 100 machine instructions per step, most of them
  spill stores and reloads (gcc -O2, x86-64), and ≈ 10 % of the time;
* comparisons and logic as ``int`` (``&``, ``|``, ``!`` on 0/1 — branch-free);
* the selection idiom as ``(c ? a : b) + 0.0``: the ``+ 0.0`` reproduces SX's ``a + 0`` /
  ``0 + b`` bit for bit (it only turns −0.0 into +0.0, as the sum does);
* ``fabs``/``sqrt``/``fmin``/``fmax`` from ``<math.h>`` (the first two compile inline).

Every operation is the same IEEE operation in the same order as in CasADi's virtual machine
and its generated C, so the result is the same to the bit (tested against both). The emitted
function requires every ``arg``/``res`` pointer to be non-null (the smampc wrapper passes all)
and the outputs not to overlap the inputs (an input is read again after outputs were written;
the wrapper's and the extension module's buffers are distinct, and the module checks it).
Functions with an operation outside the supported set raise :class:`UnsupportedOperation`, and
the generator falls back to CasADi's own C.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca

from smampc.exceptions import UnsupportedOperation

__all__ = ["UnsupportedOperation", "emit_sx_c"]


_BIN = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_CMP = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!="}
_BOOL_OPS = {*_CMP, ca.OP_NOT, ca.OP_AND, ca.OP_OR}

#: CasADi operation code → C expression of its operands: ``{v0}``/``{v1}`` an operand as a
#: ``casadi_real``, ``{c0}``/``{c1}`` as a 0/1 ``int`` (filled by :func:`_expression`). A
#: table, so it is the one place to read which IEEE operation each instruction becomes.
_TEMPLATES: dict[int, str] = {
    **{op: "{v0} " + sym + " {v1}" for op, sym in _BIN.items()},
    **{op: "{v0} " + sym + " {v1}" for op, sym in _CMP.items()},
    ca.OP_NOT: "!{c0}",
    ca.OP_AND: "{c0} & {c1}",
    ca.OP_OR: "{c0} | {c1}",
    ca.OP_IF_ELSE_ZERO: "{c0} ? {v1} : (casadi_real)0.0",
    ca.OP_NEG: "-{v0}",
    ca.OP_SQ: "{v0} * {v0}",
    ca.OP_TWICE: "(casadi_real)2.0 * {v0}",
    ca.OP_INV: "(casadi_real)1.0 / {v0}",
    ca.OP_FABS: "fabs({v0})",
    ca.OP_SQRT: "sqrt({v0})",
    ca.OP_FMIN: "fmin({v0}, {v1})",
    ca.OP_FMAX: "fmax({v0}, {v1})",
    ca.OP_ASSIGN: "{v0}",
}
#: the fused selection ``(c ? a : b) + 0.0`` (operands: condition, then-value, else-value)
_SELECT_TEMPLATE = "({c0} ? {v1} : {v2}) + (casadi_real)0.0"
#: declarations per line in the emitted function
_NAMES_PER_LINE = 12


def _literal(v: float) -> str:
    """A constant as C: ``NAN``/``INFINITY`` by name, else Python's shortest round-trip repr
    (the same double), cast to ``casadi_real``."""
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    text = repr(float(v))
    return f"((casadi_real){text})"


@dataclass(frozen=True)
class _Algorithm:
    """An SX Function's instruction list, with each operand resolved to the instruction that
    computed it.

    Attributes
    ----------
    ops : list of int
        CasADi operation code of instruction ``k``.
    ins, outs : list of list of int
        ``Function.instruction_input``/``instruction_output`` of ``k`` (work slots; for an
        input ``[argument, nonzero]``, for an output ``[result, nonzero]``).
    deps : list of list of int
        The instructions whose values ``k`` reads, in operand order.
    """

    ops: list[int]
    ins: list[list[int]]
    outs: list[list[int]]
    deps: list[list[int]]


def _read_algorithm(fn: Any) -> _Algorithm:
    """The instructions of ``fn`` with their operands as instruction indices.

    CasADi's virtual machine reuses work slots, so an operand's slot is resolved to the last
    instruction that wrote it before ``k`` (reading the list in order).
    """
    n = fn.n_instructions()
    ops = [fn.instruction_id(k) for k in range(n)]
    ins = [list(fn.instruction_input(k)) for k in range(n)]
    outs = [list(fn.instruction_output(k)) for k in range(n)]
    slot: dict[int, int] = {}
    deps: list[list[int]] = [[] for _ in range(n)]
    for k in range(n):
        op = ops[k]
        if op == ca.OP_INPUT or op == ca.OP_CONST:
            pass
        elif op == ca.OP_OUTPUT:
            deps[k] = [slot[ins[k][0]]]
        else:
            deps[k] = [slot[i] for i in ins[k]]
        if op != ca.OP_OUTPUT:
            slot[outs[k][0]] = k
    return _Algorithm(ops, ins, outs, deps)


def _fuse_selections(alg: _Algorithm) -> dict[int, tuple[int, int, int]]:
    """The selections: ``ADD(IFZ(c, a), IFZ(NOT(c), b))`` at ``k`` → ``{k: (c, a, b)}``.

    SX stores ``if_else(c, a, b)`` as that sum; it is emitted as ``(c ? a : b) + 0.0``.
    """
    ops, deps = alg.ops, alg.deps
    select: dict[int, tuple[int, int, int]] = {}
    for k in range(len(ops)):
        if ops[k] != ca.OP_ADD:
            continue
        p, q = deps[k]
        if ops[p] == ca.OP_IF_ELSE_ZERO and ops[q] == ca.OP_IF_ELSE_ZERO:
            cp, cq = deps[p][0], deps[q][0]
            if ops[cq] == ca.OP_NOT and deps[cq][0] == cp:
                select[k] = (cp, deps[p][1], deps[q][1])
            elif ops[cp] == ca.OP_NOT and deps[cp][0] == cq:
                select[k] = (cq, deps[q][1], deps[p][1])
    return select


def _live(ops: list[int], operands: list[list[int]]) -> list[bool]:
    """Which instructions an output depends on (through the fused operands), backwards."""
    n = len(ops)
    live = [False] * n
    for k in range(n - 1, -1, -1):
        if ops[k] == ca.OP_OUTPUT:
            live[k] = True
        if live[k]:
            for dep in operands[k]:
                live[dep] = True
    return live


def _schedule(ops: list[int], deps: list[list[int]], live: list[bool]) -> list[int]:
    """A topological order of the live instructions that keeps few values alive.

    Greedy list scheduling: among the instructions whose operands are computed, take the one
    that changes the number of live values the least (it produces one, it frees each operand
    it uses for the last time), oldest first on ties; an output is written as soon as its value
    exists. The order of the arithmetic on each value is unchanged — only independent
    instructions are interleaved differently — so the results are the same to the bit.
    """
    n = len(ops)
    users: list[list[int]] = [[] for _ in range(n)]
    n_deps = [0] * n
    for k in range(n):
        if not live[k]:
            continue
        for d in set(deps[k]):
            users[d].append(k)
        n_deps[k] = len(set(deps[k]))
    left = [len(users[k]) for k in range(n)]
    ready = [k for k in range(n) if live[k] and n_deps[k] == 0]
    order: list[int] = []
    while ready:
        best, best_key = -1, (0, 0)
        for k in ready:
            if ops[k] == ca.OP_OUTPUT:
                key = (-10, k)
            else:
                frees = sum(1 for d in set(deps[k]) if left[d] == 1)
                key = ((1 if users[k] else 0) - frees, k)
            if best < 0 or key < best_key:
                best, best_key = k, key
        ready.remove(best)
        order.append(best)
        for d in set(deps[best]):
            left[d] -= 1
        for u in users[best]:
            n_deps[u] -= 1
            if n_deps[u] == 0:
                ready.append(u)
    return order


def _as_real(k: int, is_bool: list[bool], ref: dict[int, str]) -> str:
    """The value of instruction ``k`` as a ``casadi_real`` operand: its variable, or for an
    input the memory it is read from (``ref``)."""
    if k in ref:
        return ref[k]
    return f"((casadi_real)t{k})" if is_bool[k] else f"t{k}"


def _as_int(k: int, is_bool: list[bool], ref: dict[int, str]) -> str:
    """The value of instruction ``k`` as a 0/1 ``int`` operand (a condition)."""
    if k in ref:
        return f"({ref[k]} != 0)"
    return f"t{k}" if is_bool[k] else f"(t{k} != 0)"


def _input_refs(alg: _Algorithm) -> dict[int, str]:
    """Instruction index → ``arg[i][j]`` for every input instruction (read where used)."""
    return {k: f"arg[{alg.ins[k][0]}][{alg.ins[k][1]}]" for k, op in enumerate(alg.ops)
            if op == ca.OP_INPUT}


def _expression(fn: Any, k: int, alg: _Algorithm, operands: list[int], fused: bool,
                is_bool: list[bool], ref: dict[int, str]) -> str:
    """The C expression instruction ``k`` assigns: a constant, or a template of
    :data:`_TEMPLATES` (:data:`_SELECT_TEMPLATE` for a fused selection) filled with its
    operands (inputs as the memory they are read from, ``ref``)."""
    op = alg.ops[k]
    if op == ca.OP_CONST:
        return _literal(float(fn.instruction_constant(k)))
    template = _SELECT_TEMPLATE if fused else _TEMPLATES.get(op)
    if template is None:
        raise UnsupportedOperation(f"operation {op} in {fn.name()} is not translated")
    fill: dict[str, str] = {}
    for i, d in enumerate(operands):
        fill[f"v{i}"] = _as_real(d, is_bool, ref)
        fill[f"c{i}"] = _as_int(d, is_bool, ref)
    return template.format(**fill)


def _declarations(kind: str, names: list[str]) -> list[str]:
    """``kind t3, t7, …;`` lines, :data:`_NAMES_PER_LINE` names a line."""
    return [f"  {kind} {', '.join(names[i : i + _NAMES_PER_LINE])};"
            for i in range(0, len(names), _NAMES_PER_LINE)]


def emit_sx_c(fn: Any, name: str, attributes: str = "") -> str:
    """C99 source of ``static int name(const casadi_real **arg, casadi_real **res)``.

    The stages: read the instruction list (:func:`_read_algorithm`), fuse the selections
    (:func:`_fuse_selections`), keep the instructions an output depends on (:func:`_live`),
    order them (:func:`_schedule`), and write one assignment per instruction
    (:func:`_expression`; inputs are read where used, :func:`_input_refs`), the declarations
    first. ``res`` must not overlap the inputs.

    Parameters
    ----------
    fn : casadi.Function
        An SX Function.
    name : str
        C identifier of the emitted function.
    attributes : str, optional
        Text written before ``static`` in the definition (e.g. a macro that expands to
        function attributes); empty by default.

    Returns
    -------
    str
        The function definition (``casadi_real`` must be defined, ``<math.h>`` included).

    Raises
    ------
    UnsupportedOperation
        If ``fn`` is not an SX Function, or an instruction an output depends on has an
        operation outside :data:`_TEMPLATES`.
    """
    if not fn.is_a("SXFunction"):
        raise UnsupportedOperation(f"{fn.name()} is not an SX Function")
    alg = _read_algorithm(fn)
    n = len(alg.ops)
    select = _fuse_selections(alg)
    operands = [list(select[k]) if k in select else alg.deps[k] for k in range(n)]
    live = _live(alg.ops, operands)
    is_bool = [alg.ops[k] in _BOOL_OPS for k in range(n)]
    decl_r: list[str] = []
    decl_i: list[str] = []
    body: list[str] = []
    ref = _input_refs(alg)
    for k in _schedule(alg.ops, operands, live):
        if k in ref:  # an input: read where it is used
            continue
        if alg.ops[k] == ca.OP_OUTPUT:
            o_idx, o_nz = alg.outs[k]
            body.append(f"  res[{o_idx}][{o_nz}] = {_as_real(operands[k][0], is_bool, ref)};")
            continue
        (decl_i if is_bool[k] else decl_r).append(f"t{k}")
        expr = _expression(fn, k, alg, operands[k], k in select, is_bool, ref)
        body.append(f"  t{k} = {expr};")
    lines = [
        f"/* {name}: {fn.name()} as typed, single-assignment C (smampc.codegen._emit). */",
        f"{attributes}static int {name}(const casadi_real **arg, casadi_real **res) {{",
        *_declarations("casadi_real", decl_r),
        *_declarations("int", decl_i),
        *body,
        "  return 0;",
        "}",
        "",
    ]
    return "\n".join(lines)
