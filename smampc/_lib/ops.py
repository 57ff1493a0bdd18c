"""Scalar operations shared by the float and CasADi-symbol formulations.

Every function here takes Python floats or CasADi ``SX`` scalars, so one description of an
equation serves the numeric path and the graph that becomes C. The order of every reduction
is fixed (:func:`tree_reduce`, :func:`sequential_sum`): the generated C and the Python step
agree to the bit only because both sum in the same order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import casadi as ca

__all__ = [
    "FLOAT_PROTECTION_OPS",
    "SX_PROTECTION_OPS",
    "FloatProtectionOps",
    "FloatScalarOps",
    "SxOps",
    "SxProtectionOps",
    "all_of",
    "chain_sum",
    "dot",
    "finite",
    "gate",
    "is_structural_zero",
    "recip",
    "sequential_sum",
    "smax",
    "smin",
    "tree_reduce",
    "tree_sum",
]


def finite(x: Any) -> Any:
    """1 where x is finite (NaN and ±inf give 0)."""
    return ca.fabs(x) < ca.inf


def all_of(xs: list[Any]) -> Any:
    """Logical AND of a list as a balanced tree (depth log₂ n, not n)."""
    return tree_reduce(ca.logic_and, list(xs), 1)


def tree_reduce(op: Any, xs: list[Any], empty: Any) -> Any:
    """Reduce ``xs`` with the binary ``op`` as a balanced tree (short dependency chains)."""
    if not xs:
        return empty
    while len(xs) > 1:
        nxt = [op(xs[i], xs[i + 1]) for i in range(0, len(xs) - 1, 2)]
        if len(xs) % 2:
            nxt.append(xs[-1])
        xs = nxt
    return xs[0]


def sequential_sum(xs: list[Any]) -> Any:
    out: Any = 0.0
    for x in xs:
        out = out + x
    return out


def dot(a: list[Any], b: list[Any]) -> Any:
    out: Any = 0.0
    for x, y in zip(a, b, strict=True):
        out = out + x * y
    return out


def gate(apply: Any, new: Any, old: Any) -> Any:
    """``new`` where ``apply``, else ``old`` — as ``old ± if_else_zero(apply, δ)`` when ``new``
    is the node ``old ± δ`` (Bierman's U entries): one conditional instead of a selection's
    two and an addition, and the same numbers (``old ± δ`` resp. ``old ± 0``; only a −0.0 in
    ``old`` can come out with the other sign, which compares equal)."""
    if isinstance(new, ca.SX) and isinstance(old, ca.SX):
        # if_else(c, δ, 0) is one if_else_zero node in SX
        if new.is_op(ca.OP_ADD):
            for i_old, i_delta in ((0, 1), (1, 0)):
                if ca.is_equal(new.dep(i_old), old):
                    return old + ca.if_else(apply, new.dep(i_delta), 0.0)
        if new.is_op(ca.OP_SUB) and ca.is_equal(new.dep(0), old):  # old − δ (CasADi's form)
            return old - ca.if_else(apply, new.dep(1), 0.0)
    return ca.if_else(apply, new, old)


def smax(a: Any, b: Any) -> Any:
    """``max(a, b)`` as a selection (``a`` if ``a > b`` else ``b``).

    Generated C calls libm for ``fmax``/``fmin`` (no inline expansion without finite-math),
    and every call makes the compiler spill all floating-point registers; a selection compiles
    to a compare and a blend. For a NaN in ``a`` it gives ``b``, as ``fmax``; ``b`` must not be
    NaN (every use passes a bound or a constant there).
    """
    return ca.if_else(a > b, a, b)


def smin(a: Any, b: Any) -> Any:
    """``min(a, b)`` as a selection; NaN in ``a`` gives ``b`` (see :func:`smax`)."""
    return ca.if_else(a < b, a, b)


def recip(y: Any) -> Any:
    """``1/y`` as a node that CasADi keeps as a reciprocal.

    CasADi rewrites ``x * (1/y)`` as ``x / y``, so a reciprocal shared by many products would
    become as many divisions (each ≈ 4 cycles of the divider's throughput and ≈ 14 of
    latency). ``0.5 · (2/y)`` is the same number to the last bit (scaling by a power of two
    commutes with rounding, barring over- and underflow) and stays one division.
    """
    if isinstance(y, (int, float)):
        return 1.0 / y
    return 0.5 * (2.0 / y)


# ---------------------------------------------------------------- the protection rules' ops
class FloatProtectionOps:
    """The operations of :mod:`smampc.safety.protection`'s rules on Python floats.

    The rules (thermal advance, current cap, trip latch, elapsed time, plausibility) take an
    *ops* object for everything beyond ``+ − × /`` and comparisons; this is the float one
    (the step graph passes its CasADi twin, ``SxProtectionOps``, whose ``fmin``/``fmax``
    are the selections :func:`smin`/:func:`smax`). ``fmin(a, b)`` / ``fmax(a, b)`` are
    selections ``a if a < b else b`` (``a if a > b else b``): a NaN in ``a`` gives ``b``, as
    the step graph's selections do (``b`` is always a bound or a constant).
    """

    @staticmethod
    def fmin(a: Any, b: Any) -> Any:
        """``a`` if ``a < b`` else ``b`` (NaN in ``a`` gives ``b``)."""
        return a if a < b else b

    @staticmethod
    def fmax(a: Any, b: Any) -> Any:
        """``a`` if ``a > b`` else ``b`` (NaN in ``a`` gives ``b``)."""
        return a if a > b else b

    @staticmethod
    def where(c: Any, a: Any, b: Any) -> Any:
        """``a`` where ``c`` else ``b``."""
        return a if c else b

    @staticmethod
    def and_(a: Any, b: Any) -> Any:
        """Logical and."""
        return bool(a) and bool(b)

    @staticmethod
    def or_(a: Any, b: Any) -> Any:
        """Logical or."""
        return bool(a) or bool(b)

    @staticmethod
    def not_(a: Any) -> Any:
        """Logical not."""
        return not a

    @staticmethod
    def sqrt(a: Any) -> Any:
        """Square root (``math.sqrt``)."""
        return math.sqrt(a)

    @staticmethod
    def fabs(a: Any) -> Any:
        """Absolute value."""
        return abs(a)

    @staticmethod
    def flag(c: Any) -> Any:
        """A condition as 0.0 / 1.0."""
        return 1.0 if c else 0.0


#: the float protection ops (module singleton)
FLOAT_PROTECTION_OPS = FloatProtectionOps()


class SxOps:
    """Scalar operations of :func:`~smampc.identification._nets.project_xz` on CasADi SX."""

    sel = staticmethod(ca.if_else)
    land = staticmethod(ca.logic_and)
    lnot = staticmethod(ca.logic_not)
    fabs = staticmethod(ca.fabs)


def tree_sum(xs: Any) -> Any:
    """``Σ xs`` as a balanced tree (:func:`tree_reduce` with ``+``; 0.0 for no terms).

    The one pairwise order of every sum that the step graph and its float twins must share
    (e.g. ``A(1) = 1 + Σa``, ``φᵀφ``): for floats, pass Python floats (or float64 scalars).

    Parameters
    ----------
    xs : iterable of float or casadi.SX
        The terms, summed pairwise in their order: ``((x0 + x1) + (x2 + x3)) + …``.

    Returns
    -------
    float or casadi.SX
        The sum.
    """
    return tree_reduce(_add, list(xs), 0.0)


def _add(a: Any, b: Any) -> Any:
    return a + b


class FloatScalarOps:
    """The operations of :class:`SxOps` on Python floats (its float twin).

    Used by the float DC-gain projection, so that the numeric and the symbolic projection
    are one computation (``sel`` is a selection, ``land``/``lnot`` are Python logic).
    """

    @staticmethod
    def sel(c: Any, a: Any, b: Any) -> Any:
        """``a`` where ``c`` else ``b``."""
        return a if c else b

    @staticmethod
    def land(a: Any, b: Any) -> Any:
        """Logical and."""
        return bool(a) and bool(b)

    @staticmethod
    def lnot(a: Any) -> Any:
        """Logical not."""
        return not a

    @staticmethod
    def fabs(a: Any) -> Any:
        """``|a|``."""
        return abs(a)


class SxProtectionOps:
    """The operations of :mod:`smampc.safety.protection`'s rules on CasADi SX.

    The symbolic twin of :class:`smampc.safety.protection.FloatOps`: ``fmin``/``fmax`` are
    the selections :func:`smin`/:func:`smax` (a compare and a blend in C, not a libm call),
    ``where`` is ``if_else``, the logic is CasADi's, ``flag`` leaves a condition as it is.
    """

    fmin = staticmethod(smin)
    fmax = staticmethod(smax)
    where = staticmethod(ca.if_else)
    and_ = staticmethod(ca.logic_and)
    or_ = staticmethod(ca.logic_or)
    not_ = staticmethod(ca.logic_not)
    sqrt = staticmethod(ca.sqrt)
    fabs = staticmethod(ca.fabs)

    @staticmethod
    def flag(c: Any) -> Any:
        """A condition as a number (an SX comparison already is 0/1)."""
        return c


#: the SX protection ops (module singleton)
SX_PROTECTION_OPS = SxProtectionOps()


def chain_sum(terms: Sequence[Any]) -> Any:
    """``t_0 + t_1 + … + t_(n−1)``, left to right, without a leading ``0 +`` (0.0 when empty).

    For the GPC predictor and law (:mod:`smampc.gpc`): the first term is the start of the
    chain, so a sum of CasADi symbols has exactly ``n − 1`` additions and a sum of floats the
    same rounding as Python's left-to-right ``+``.
    """
    if not terms:
        return 0.0
    acc = terms[0]
    for t in terms[1:]:
        acc = acc + t
    return acc


def is_structural_zero(x: Any) -> bool:
    """True for a Python ``float`` equal to 0 — a term known to vanish, which makes no node.

    CasADi symbols are never structural zeros here, even when their value is 0.
    """
    return isinstance(x, float) and x == 0.0
