"""Low-overhead evaluation of CasADi Functions from Python.

Calling a ``casadi.Function`` from Python converts every argument and result through SWIG
(``DM`` objects, type checks): measured ≈ 90 µs per call for a function of seven scalars and
≈ 200–500 µs for one of a few 50 × 50 matrices, whatever the function computes. A controller
that calls a dozen small Functions per sample spends more time there than in the arithmetic.
:class:`BufferedFunction` evaluates the same Function through ``Function.buffer()``: the
arguments are copied into preallocated NumPy arrays that CasADi reads in place, the results
written into arrays it writes in place (≈ 1 µs of overhead plus the copies). The Function and
its operations are the same, so the results are the same to the bit.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar, cast

import casadi as ca
import numpy as np

__all__ = ["BufferedFunction", "buffered_fields"]

T = TypeVar("T")


class BufferedFunction:
    """A CasADi Function called through preallocated buffers.

    Called like the Function (positional arguments, one per input); returns a ``float`` for a
    1 × 1 result and a 2-D ``ndarray`` (rows × columns, a fresh copy) otherwise, a tuple when
    the Function has several outputs. Sparse results are returned dense (structural zeros as
    0.0, as ``np.asarray(DM)`` gives them).

    Parameters
    ----------
    function : casadi.Function
        Every input must be dense.

    Raises
    ------
    ValueError
        If an input of ``function`` is sparse, or at a call, if an argument has neither the
        input's number of entries nor one entry (a scalar is repeated, as CasADi does).

    Notes
    -----
    One instance is not re-entrant: give each object that calls it from its own thread its
    own instance (they are cheap).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        buffer, self._eval = function.buffer()
        # Any: CasADi's stub declares a size argument that the binding does not accept
        self._buffer: Any = cast(Any, buffer)
        self._in: list[np.ndarray] = []
        for i in range(function.n_in()):
            sp = function.sparsity_in(i)
            if not sp.is_dense():
                raise ValueError(f"input {function.name_in(i)!r} of {function.name()!r} is "
                                 f"sparse ({sp.nnz()} of {sp.numel()} entries); only dense "
                                 "inputs are supported")
            a = np.zeros(sp.nnz())
            self._buffer.set_arg(i, a.data)
            self._in.append(a)
        self._out: list[np.ndarray] = []
        self._layout: list[tuple[int, int, Any]] = []
        for i in range(function.n_out()):
            sp = function.sparsity_out(i)
            a = np.zeros(sp.nnz())
            self._buffer.set_res(i, a.data)
            self._out.append(a)
            where = None if sp.is_dense() else (np.asarray(sp.row()), np.asarray(sp.get_col()))
            self._layout.append((sp.size1(), sp.size2(), where))
        self._single = function.n_out() == 1
        self._scalar = [a.size == 1 for a in self._in]

    def __reduce__(self) -> tuple[Any, ...]:
        return (BufferedFunction, (self.function,))

    def __repr__(self) -> str:
        return f"BufferedFunction({self.function!r})"

    def _result(self, i: int) -> Any:
        rows, cols, where = self._layout[i]
        a = self._out[i]
        if where is None:
            if rows * cols == 1:
                return float(a[0])
            return a.reshape(rows, cols, order="F").copy()
        dense = np.zeros((rows, cols))
        dense[where[0], where[1]] = a
        if rows * cols == 1:
            return float(dense[0, 0])
        return dense

    def __call__(self, *args: Any) -> Any:
        if len(args) != len(self._in):
            raise TypeError(f"{self.function.name()} takes {len(self._in)} arguments, "
                            f"{len(args)} given")
        for i, buf in enumerate(self._in):
            value = args[i]
            if type(value) is float and self._scalar[i]:
                buf[0] = value
                continue
            v = np.asarray(value, dtype=float)
            if v.ndim > 1:
                v = v.reshape(-1, order="F")
            try:
                np.copyto(buf, v)
            except ValueError:
                raise ValueError(f"argument {self.function.name_in(i)!r} of "
                                 f"{self.function.name()!r} has {v.size} entries; expected "
                                 f"{buf.size}") from None
        self._eval()
        if self._single:
            return self._result(0)
        return tuple([self._result(i) for i in range(len(self._out))])


def buffered_fields(obj: T) -> T:
    """A copy of the dataclass ``obj`` with every ``casadi.Function`` field wrapped in a new
    :class:`BufferedFunction` (the other fields shared).

    Parameters
    ----------
    obj : dataclass instance

    Returns
    -------
    same type as ``obj``
    """
    assert dataclasses.is_dataclass(obj) and not isinstance(obj, type)
    new = {f.name: BufferedFunction(getattr(obj, f.name)) for f in dataclasses.fields(obj)
           if isinstance(getattr(obj, f.name), ca.Function)}
    return dataclasses.replace(obj, **new)
