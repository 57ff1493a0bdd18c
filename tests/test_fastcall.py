"""BufferedFunction: the same results as calling the CasADi Function, to the bit."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from smampc._lib.fastcall import BufferedFunction, buffered_fields


def _function() -> ca.Function:
    a = ca.MX.sym("A", 3, 4)
    v = ca.MX.sym("v", 4)
    s = ca.MX.sym("s")
    y = ca.mtimes(a, v) * s
    # a sparse output (diagonal) and a scalar one
    d = ca.diag(ca.vertcat(y[0], y[2]))
    return ca.Function("f", [a, v, s], [y, d, ca.sumsqr(y), a.T], ["A", "v", "s"],
                       ["y", "d", "n", "At"])


def test_same_results_as_the_function_to_the_bit() -> None:
    f = _function()
    b = BufferedFunction(f)
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.normal(size=(3, 4)) * 10.0 ** rng.integers(-5, 5)
        v = rng.normal(size=4)
        s = float(rng.normal())
        want = [np.asarray(r, dtype=float) for r in f(a, v, s)]
        got = b(a, v, s)
        assert len(got) == 4
        for w, g in zip(want, got, strict=True):
            g = np.asarray(g, dtype=float).reshape(w.shape)
            assert np.array_equal(w.view(np.uint64), g.view(np.uint64))
    assert isinstance(got[2], float)
    assert got[0].shape == (3, 1) and got[1].shape == (2, 2) and got[3].shape == (4, 3)


def test_results_are_copies_and_scalars_broadcast() -> None:
    f = _function()
    b = BufferedFunction(f)
    first = b(np.ones((3, 4)), np.ones(4), 1.0)[0]
    b(np.ones((3, 4)), np.ones(4), 2.0)
    assert np.all(first == 4.0)
    # a scalar for a matrix input is repeated (as CasADi does)
    want = np.asarray(f(2.0, np.ones(4), 1.0)[0])
    assert np.array_equal(b(2.0, np.ones(4), 1.0)[0], want)


def test_bad_arguments_are_named() -> None:
    b = BufferedFunction(_function())
    with pytest.raises(ValueError, match=r"'v'.*5 entries; expected 4"):
        b(np.ones((3, 4)), np.ones(5), 1.0)
    with pytest.raises(TypeError, match="takes 3 arguments, 2 given"):
        b(np.ones((3, 4)), np.ones(4))


def test_sparse_inputs_are_refused() -> None:
    x = ca.MX.sym("x", ca.Sparsity.diag(3))
    with pytest.raises(ValueError, match="input 'x' of 'g' is sparse"):
        BufferedFunction(ca.Function("g", [x], [ca.sum1(ca.sum2(x))], ["x"], ["s"]))


def test_buffered_fields_wraps_only_functions() -> None:
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Pair:
        f: ca.Function
        n: int

    p = buffered_fields(Pair(_function(), 7))
    assert isinstance(p.f, BufferedFunction) and p.n == 7
