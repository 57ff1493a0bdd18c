"""``smampc.pmpc`` — physics-model predictive control of the SMA wire.

Public API
----------
PhysicsMpc, PhysicsMpcSettings
    The controller (``reset()``, ``step(y, w_future) -> u``, ``horizon``, ``info``) and its
    frozen, validated settings.
EMBEDDED_TUNING
    The microcontroller tuning (keyword arguments of :class:`PhysicsMpcSettings`).
box_qp, BoxQpResult
    The dense box-constrained QP (primal active set) in numpy: the reference of the
    method each Gauss–Newton step runs as CasADi Functions (``smampc.pmpc._graphs``).
"""

from __future__ import annotations

from smampc.pmpc._boxqp import BoxQpResult, box_qp
from smampc.pmpc._controller import EMBEDDED_TUNING, PhysicsMpc, PhysicsMpcSettings

__all__ = ["EMBEDDED_TUNING", "BoxQpResult", "PhysicsMpc", "PhysicsMpcSettings", "box_qp"]
