"""The typed C emitter (smampc.codegen._emit) against CasADi's own evaluation, bit for bit.

Every operation the emitter translates, on inputs that include NaN, ±inf, ±0.0 and ties (in
double; the float build of the real step is compared with CasADi's own C in
``tests/test_codegen_real.py``), and the fallback for an operation it does not translate.
"""

from __future__ import annotations

import subprocess

import casadi as ca
import numpy as np
import pytest

from smampc.codegen._emit import UnsupportedOperation, emit_sx_c
from tests.conftest import require_tool

SPECIAL = [0.0, -0.0, 1.5, -2.25, 3.0, np.nan, np.inf, -np.inf, 1e-310, 7.0]


def _function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    a, b, c = x[0], x[1], x[2]
    outs = [
        ca.if_else(a < b, a * c, b - c),  # the fused selection
        ca.if_else(ca.logic_and(a <= b, ca.logic_not(c == a)), a, 0.0),
        ca.logic_or(a != b, c > 0.0) * 2.0 + ca.if_else(c, a, 0.0),
        ca.fabs(a) + ca.sqrt(ca.fabs(b)) - a * a + 2.0 * c - 1.0 / (b + 3.0) - (-c),
        ca.fmin(a, b) + ca.fmax(b, c),
        ca.if_else(c, ca.inf, -ca.inf) + ca.if_else(a, 0.1, np.nan),
    ]
    return ca.Function("f", [x], [ca.vertcat(*outs)])


def test_emitted_c_equals_casadi_bit_for_bit(tmp_path) -> None:
    real = "double"
    require_tool("gcc")
    f = _function()
    src = emit_sx_c(f, "fast")
    rows = [[p, q, r] for p in SPECIAL for q in SPECIAL[:6] for r in SPECIAL[:5]]
    data = ", ".join(repr(float(v)).replace("nan", "NAN").replace("inf", "INFINITY")
                     for row in rows for v in row)
    fmt = "%.17g"
    (tmp_path / "t.c").write_text(
        "#include <math.h>\n#include <stdio.h>\n"
        f"typedef {real} casadi_real;\n{src}\n"
        f"static const double in[] = {{{data}}};\n"
        "int main(void) {\n"
        f"  int k, i; casadi_real x[3], y[{f.nnz_out(0)}];\n"
        "  const casadi_real *arg[1] = {x}; casadi_real *res[1] = {y};\n"
        f"  for (k = 0; k < {len(rows)}; ++k) {{\n"
        "    for (i = 0; i < 3; ++i) x[i] = (casadi_real)in[3 * k + i];\n"
        "    fast(arg, res);\n"
        f"    for (i = 0; i < {f.nnz_out(0)}; ++i) printf(\"{fmt} \", (double)y[i]);\n"
        "    printf(\"\\n\");\n  }\n  return 0;\n}\n"
    )
    exe = tmp_path / "t"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
                    "-o", str(exe), str(tmp_path / "t.c"), "-lm"], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    lines = out.split("\n")
    for k, row in enumerate(rows):
        got = np.array([float(v) for v in lines[k].split()])
        want = np.asarray(f(row), dtype=float).ravel()
        assert np.array_equal(got, want, equal_nan=True), (row, got, want)
        # the sign of a zero too — except fmin/fmax (output 4): C99 leaves the sign of
        # fmin(+0, −0) open and libm and CasADi's virtual machine differ there
        keep = np.arange(got.size) != 4
        assert np.array_equal(np.signbit(got[keep]), np.signbit(want[keep])), (row, got, want)


def test_unsupported_operation_raises() -> None:
    x = ca.SX.sym("x")
    with pytest.raises(UnsupportedOperation):
        emit_sx_c(ca.Function("f", [x], [ca.sin(x)]), "fast")
    with pytest.raises(UnsupportedOperation):
        emit_sx_c(ca.Function("g", [ca.MX.sym("y")], [ca.MX.sym("y") * 0 + 1]), "fast")
