"""Generalized Predictive Control: the paper's predictor and law, and the current-limited QP.

The paper's steps, each in one module:

:mod:`smampc.gpc.graph`
    the CasADi graph of one GPC sample: Diophantine recursion (eqs. 29–31), step-response
    matrix ``G``, free response (eqs. 32–36), the law (eq. 41) and the increment
    ``u = u_prev + Δu``; every function works on floats and on CasADi symbols.
:mod:`smampc.gpc.controller`
    :class:`Gpc` — a fixed-model GPC on that graph; :class:`GpcSettings` — the horizons.
:mod:`smampc.gpc.constrained`
    :class:`ConstrainedGpc` — the cost of eq. 41 under current limits, solved by OSQP.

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
from smampc.gpc.controller import (
    N2_MAX,
    NU_MAX,
    Gpc,
    GpcGraph,
    GpcSettings,
    gpc_graph,
    t_filter_history,
)

__all__ = ["N2_MAX", "NU_MAX", "ConstrainedGpc", "Fallback", "Gpc", "GpcGraph", "GpcSettings",
           "OsqpSettings", "SoftOutputBand", "SolveInfo", "gpc_graph", "t_filter_history"]
