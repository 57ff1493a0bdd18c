"""``smampc.plant`` — the physically grounded SMA wire simulator.

The rig of the simulated rig's specification: a Dynalloy Flexinol 0.010" LT wire, 120 mm long, under
an 8 N dead weight, driven by a 0 … 0.85 A current source with an overheat guard, read by a
10-bit potentiometer. Imports numpy, scipy and casadi only — never a controller.

Public API
----------
SmaParameters
    Frozen, validated parameters (defaults with sources; ``flexinol(diameter_inch)`` presets,
    ``lot_variation(seed)``, derived numbers for a safety layer).
SmaActuator
    ``reset()``, ``step(current, dt=None) -> measured mm``, ``simulate(current, dt=None) ->
    PlantTrajectory``, ``last`` (:class:`PlantSample`), ``guard_trips``, ``clamp_count``,
    ``time``.
PlantSample, PlantTrajectory
    One step's diagnostics; a whole zero-order-hold run.
casadi_model, PlantModel
    Smooth one-interval dynamics as CasADi functions (for IPOPT).
settle_current
    The constant current that settles the wire at a position from its reset state.
validation
    Module measuring the seven validation targets of the spec (``run_validations``).
"""

from __future__ import annotations

from smampc.plant._actuator import PlantSample, PlantTrajectory, SmaActuator
from smampc.plant._integrator import PlantModel, casadi_model
from smampc.plant._parameters import FLEXINOL_OHM_PER_M, SmaParameters
from smampc.plant._settling import settle_current

__all__ = [
    "FLEXINOL_OHM_PER_M",
    "PlantModel",
    "PlantSample",
    "PlantTrajectory",
    "SmaActuator",
    "SmaParameters",
    "casadi_model",
    "settle_current",
]
