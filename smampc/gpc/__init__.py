"""Generalized Predictive Control: the paper's predictor and law, and the current-limited QP.

The paper's steps, each in one module (every function works on floats and on CasADi symbols):

:mod:`smampc.gpc.diophantine`
    ``E_j``, ``F_j`` of ``1 = E_j Ã + q⁻ʲ F_j`` (eqs. 29–31, corrected).
:mod:`smampc.gpc.prediction`
    the step response and the matrix ``G``, the free response f (eqs. 32–36), the T filter.
:mod:`smampc.gpc.law`
    eq. 41 — its solvers side by side (Householder QR, normal equations, the QP form) — and
    the applied command ``u(t) = u(t−1) + Δu(t)`` (erratum of the paper's summary).
:mod:`smampc.gpc.graph`
    the stages composed into CasADi Functions of θ (:func:`gpc_graph`, :func:`build_gpc_graph`).
:mod:`smampc.gpc.settings`, :mod:`smampc.gpc.history`
    :class:`GpcSettings` — one GPC design; the newest-first histories and the sample state.
:mod:`smampc.gpc.controller`
    :class:`Gpc` — a fixed-model GPC on that graph.
:mod:`smampc.gpc.constrained`
    :class:`ConstrainedGpc` — the cost of eq. 41 under current limits, solved by OSQP.
:mod:`smampc.gpc.fixed`
    minimal-protocol adapters of both, for supervised studies.

Importing :mod:`smampc.gpc` does not load the identification package.
"""

from __future__ import annotations

from smampc.gpc.constrained import (
    ConstrainedGpc,
    Fallback,
    OsqpSettings,
    SoftOutputBand,
    SolveInfo,
)
from smampc.gpc.controller import Gpc
from smampc.gpc.graph import GpcGraph, build_gpc_graph, gpc_graph
from smampc.gpc.history import t_filter_history
from smampc.gpc.settings import N2_MAX, NU_MAX, GpcSettings

__all__ = ["N2_MAX", "NU_MAX", "ConstrainedGpc", "Fallback", "Gpc", "GpcGraph", "GpcSettings",
           "OsqpSettings", "SoftOutputBand", "SolveInfo", "build_gpc_graph", "gpc_graph",
           "t_filter_history"]
