"""A second C emitter for SX Functions: typed booleans, fused selections, no helper calls.

CasADi's code generator writes every value as ``casadi_real``: a comparison becomes a double
0/1, ``a && b`` tests two doubles, and ``if_else(c, a, b)`` — which SX stores as
``if_else_zero(c, a) + if_else_zero(!c, b)`` — becomes two conditional expressions, a negation
and an addition. Compiled, each of these is a compare-and-branch on a double; the adaptive step
has ≈ 100 selections and ≈ 250 boolean operations, and they made about half of its machine
instructions.

:func:`emit_sx_c` walks the same algorithm (``Function.instruction_*``) and writes

* one C variable per instruction (static single assignment: the compiler allocates registers),
  only for instructions an output depends on;
* comparisons and logic as ``int`` (``&``, ``|``, ``!`` on 0/1 — branch-free);
* the selection idiom as ``(c ? a : b) + 0.0``: the ``+ 0.0`` reproduces SX's ``a + 0`` /
  ``0 + b`` bit for bit (it only turns −0.0 into +0.0, as the sum does);
* ``fabs``/``sqrt``/``fmin``/``fmax`` from ``<math.h>`` (the first two compile inline).

Every operation is the same IEEE operation in the same order as in CasADi's virtual machine
and its generated C, so the result is the same to the bit (tested against both). The emitted
function requires every ``arg``/``res`` pointer to be non-null (the smampc wrapper passes all).
Functions with an operation outside the supported set raise :class:`UnsupportedOperation`, and
the generator falls back to CasADi's own C.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca

from smampc.exceptions import UnsupportedOperation

__all__ = ["UnsupportedOperation", "emit_sx_c"]


_BIN = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_CMP = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!="}
_BOOL_OPS = {*_CMP, ca.OP_NOT, ca.OP_AND, ca.OP_OR}


def _literal(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    text = repr(float(v))
    return f"((casadi_real){text})"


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


def emit_sx_c(fn: Any, name: str) -> str:
    """C99 source of ``static int name(const casadi_real **arg, casadi_real **res)``.

    Parameters
    ----------
    fn : casadi.Function
        An SX Function.
    name : str
        C identifier of the emitted function.

    Returns
    -------
    str
        The function definition (``casadi_real`` must be defined, ``<math.h>`` included).
    """
    if not fn.is_a("SXFunction"):
        raise UnsupportedOperation(f"{fn.name()} is not an SX Function")
    n = fn.n_instructions()
    ops = [fn.instruction_id(k) for k in range(n)]
    ins = [list(fn.instruction_input(k)) for k in range(n)]
    outs = [list(fn.instruction_output(k)) for k in range(n)]
    # dependencies as instruction indices (work slots are reused, so resolve them in order)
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
    # the selection idiom: ADD(IFZ(c, a), IFZ(NOT(c), b)) → (c ? a : b) + 0.0
    select: dict[int, tuple[int, int, int]] = {}
    for k in range(n):
        if ops[k] != ca.OP_ADD:
            continue
        p, q = deps[k]
        if ops[p] == ca.OP_IF_ELSE_ZERO and ops[q] == ca.OP_IF_ELSE_ZERO:
            cp, cq = deps[p][0], deps[q][0]
            if ops[cq] == ca.OP_NOT and deps[cq][0] == cp:
                select[k] = (cp, deps[p][1], deps[q][1])
            elif ops[cp] == ca.OP_NOT and deps[cp][0] == cq:
                select[k] = (cq, deps[q][1], deps[p][1])
    eff = [list(select[k]) if k in select else deps[k] for k in range(n)]
    live = [False] * n
    for k in range(n - 1, -1, -1):
        if ops[k] == ca.OP_OUTPUT:
            live[k] = True
        if live[k]:
            for dep in eff[k]:
                live[dep] = True
    is_bool = [ops[k] in _BOOL_OPS for k in range(n)]

    def val(k: int) -> str:  # as a real
        return f"((casadi_real)t{k})" if is_bool[k] else f"t{k}"

    def cond(k: int) -> str:  # as a 0/1 int
        return f"t{k}" if is_bool[k] else f"(t{k} != 0)"

    decl_r: list[str] = []
    decl_i: list[str] = []
    body: list[str] = []
    for k in _schedule(ops, eff, live):
        op = ops[k]
        d = eff[k]
        if op == ca.OP_OUTPUT:
            o_idx, o_nz = outs[k]
            body.append(f"  res[{o_idx}][{o_nz}] = {val(d[0])};")
            continue
        (decl_i if is_bool[k] else decl_r).append(f"t{k}")
        if op == ca.OP_INPUT:
            expr = f"arg[{ins[k][0]}][{ins[k][1]}]"
        elif op == ca.OP_CONST:
            expr = _literal(float(fn.instruction_constant(k)))
        elif k in select:
            c, a, b = d
            expr = f"({cond(c)} ? {val(a)} : {val(b)}) + (casadi_real)0.0"
        elif op in _BIN:
            expr = f"{val(d[0])} {_BIN[op]} {val(d[1])}"
        elif op in _CMP:
            expr = f"{val(d[0])} {_CMP[op]} {val(d[1])}"
        elif op == ca.OP_NOT:
            expr = f"!{cond(d[0])}"
        elif op == ca.OP_AND:
            expr = f"{cond(d[0])} & {cond(d[1])}"
        elif op == ca.OP_OR:
            expr = f"{cond(d[0])} | {cond(d[1])}"
        elif op == ca.OP_IF_ELSE_ZERO:
            expr = f"{cond(d[0])} ? {val(d[1])} : (casadi_real)0.0"
        elif op == ca.OP_NEG:
            expr = f"-{val(d[0])}"
        elif op == ca.OP_SQ:
            expr = f"{val(d[0])} * {val(d[0])}"
        elif op == ca.OP_TWICE:
            expr = f"(casadi_real)2.0 * {val(d[0])}"
        elif op == ca.OP_INV:
            expr = f"(casadi_real)1.0 / {val(d[0])}"
        elif op == ca.OP_FABS:
            expr = f"fabs({val(d[0])})"
        elif op == ca.OP_SQRT:
            expr = f"sqrt({val(d[0])})"
        elif op == ca.OP_FMIN:
            expr = f"fmin({val(d[0])}, {val(d[1])})"
        elif op == ca.OP_FMAX:
            expr = f"fmax({val(d[0])}, {val(d[1])})"
        elif op == ca.OP_ASSIGN:
            expr = val(d[0])
        else:
            raise UnsupportedOperation(f"operation {op} in {fn.name()} is not translated")
        body.append(f"  t{k} = {expr};")
    lines = [
        f"/* {name}: {fn.name()} as typed, single-assignment C (smampc.codegen._emit). */",
        f"static int {name}(const casadi_real **arg, casadi_real **res) {{",
    ]
    for kind, names in (("casadi_real", decl_r), ("int", decl_i)):
        for i in range(0, len(names), 12):
            lines.append(f"  {kind} {', '.join(names[i : i + 12])};")
    lines += body
    lines += ["  return 0;", "}", ""]
    return "\n".join(lines)
