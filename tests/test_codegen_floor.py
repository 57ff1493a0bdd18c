"""The floor analysis of SX Functions (``smampc.codegen._floor``): critical path, issue bound.

Checked against hand-counted expressions, against an independent recursion over the SX
expression tree (``op``/``dep``, not the instruction list and its reused work slots), and for
internal consistency on the real adaptive step.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pytest

from smampc.adaptive import build_step_function
from smampc.codegen._floor import ISSUE_WIDTH, LATENCY, OTHER_LATENCY, op_name, step_floor


def _fn(ins: list[Any], outs: list[Any]) -> Any:
    return ca.Function("f", ins, outs, {"cse": True})


def test_hand_counted_chain():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    fa = step_floor(_fn([x, y], [(x * y + x) / y]))  # mul 3 → add 3 → div 13
    assert fa.critical_path == 19
    assert fa.n_arithmetic == 3
    assert fa.issue_bound == pytest.approx(3 / ISSUE_WIDTH)
    assert fa.floor_cycles == 19 and fa.bound_by == "latency"
    assert op_name(ca.OP_DIV) == "div" and op_name(10_000) == "op10000"
    assert dict(fa.path_ops) == {"mul": 1, "add": 1, "div": 1}
    assert fa.floor_ns(2.0) == pytest.approx(9.5)
    with pytest.raises(ValueError, match="ghz"):
        fa.floor_ns(0.0)


def test_selection_and_compare_latencies():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    # if_else(x < y, x, y) = if_else_zero(c, x) + if_else_zero(!c, y): lt 1, not 1, ifz 1, add 3
    fa = step_floor(_fn([x, y], [ca.if_else(x < y, x, y)]))
    assert fa.critical_path == 6
    assert dict(fa.path_ops) == {"lt": 1, "not": 1, "if_else_zero": 1, "add": 1}


def test_issue_bound_sets_the_floor_of_wide_programs():
    v = ca.SX.sym("v", 40)
    fa = step_floor(_fn([v], [v * 3.0]))  # 40 independent multiplications
    assert fa.critical_path == 3
    assert fa.n_arithmetic == 40
    assert fa.floor_cycles == pytest.approx(40 / ISSUE_WIDTH)
    assert fa.bound_by == "issue"


def test_unlisted_operation_costs_the_stated_default():
    x = ca.SX.sym("x")
    fa = step_floor(_fn([x], [ca.exp(x) * 2.0]))
    assert fa.critical_path == OTHER_LATENCY + LATENCY[ca.OP_MUL]


def _tree_path(e: Any, memo: dict[int, int]) -> int:
    """Longest latency-weighted chain ending in SX scalar ``e`` (recursion over the tree)."""
    h = e.element_hash()
    if h in memo:
        return memo[h]
    if e.is_symbolic() or e.is_constant():
        memo[h] = 0
        return 0
    deps = [_tree_path(e.dep(i), memo) for i in range(e.n_dep())]
    memo[h] = max(deps, default=0) + LATENCY.get(e.op(), OTHER_LATENCY)
    return memo[h]


def test_matches_an_independent_tree_recursion_on_random_programs():
    rng = np.random.default_rng(3)
    for trial in range(20):
        v = ca.SX.sym("v", 6)
        pool = [v[i] for i in range(6)]
        for _ in range(60):  # random DAG: reuse of values makes CasADi reuse work slots
            a, b = (pool[int(i)] for i in rng.integers(len(pool), size=2))
            kind = int(rng.integers(5))
            pool.append([a + b, a * b, a - b, a / (b * b + 1.0), ca.if_else(a < b, a, b)][kind])
        outs = [pool[-1], pool[-7], pool[-20]]
        fa = step_floor(_fn([v], [ca.vertcat(*outs)]))
        memo: dict[int, int] = {}
        want = max(_tree_path(o, memo) for o in outs)
        assert fa.critical_path == want, trial


def test_real_step_is_consistent():
    step, _ = build_step_function()
    fa = step_floor(step)
    n_io = sum(fa.op_counts[k] for k in ("input", "output", "const"))
    assert fa.n_instructions == step.n_instructions()
    assert fa.n_arithmetic == fa.n_instructions - n_io
    # the reported chain is a chain of that length: its latencies add up to the path
    ops = [step.instruction_id(k) for k in fa.path]
    assert sum(LATENCY.get(o, OTHER_LATENCY) for o in ops) == fa.critical_path
    assert sum(fa.path_ops.values()) == len(fa.path)
    assert list(fa.path) == sorted(fa.path)
    assert fa.floor_cycles >= fa.n_arithmetic / ISSUE_WIDTH
    assert fa.path_ops["div"] >= 1  # the pivots of the law and the estimator's divisions


def test_refuses_what_is_not_an_sx_function():
    x = ca.MX.sym("x")
    with pytest.raises(TypeError, match="SX Function"):
        step_floor(ca.Function("m", [x], [x * 2]))
    with pytest.raises(TypeError, match="SX Function"):
        step_floor("step")
