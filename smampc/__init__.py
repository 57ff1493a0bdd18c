"""smampc — adaptive predictive control for shape memory alloy (SMA) wire actuators.

The public API, by module (each is importable on its own; names below are also available
directly from ``smampc`` and are imported lazily, on first use):

model
    :class:`Carima` — CARIMA/ARX model, polynomial conventions, python-control conversion.
identification
    :func:`batch_arx`, :class:`RecursiveLeastSquares`, :class:`BiermanRLS`,
    :class:`ArxIdentifier`, :func:`prbs`, :func:`multisine`.
gpc
    :class:`Gpc` — Generalized Predictive Control built symbolically in CasADi.
constrained
    :class:`ConstrainedGpc` — the current-limited GPC solved as a QP with OSQP.
adaptive
    :class:`AdaptiveGpc` — identification + GPC, one sample end to end.
analysis
    GPC as an equivalent linear (RST) controller; margins and sensitivities.
pid
    :class:`Pid`, :func:`design_pid` — the baseline.
plant
    :class:`SmaParameters`, :class:`SmaActuator`, :class:`PlantTrajectory` — the wire.
safety
    :class:`Supervisor` — sensor validation, command conditioning, thermal protection.
sim, metrics
    closed-loop harness, references, :class:`SimResult`, tracking metrics.
experiments, bound
    the paper's suite (:data:`EXPERIMENTS`, :func:`identify_rig`, :func:`run_experiment`) and
    the IPOPT tracking bound (:func:`tracking_bound`).
robustness
    Monte Carlo over perturbed wires with Dask (:func:`run_study`).
codegen
    generated C: :func:`generate`, :class:`CompiledController`.
"""

from __future__ import annotations

import importlib
from typing import Any


def _installed_version() -> str:
    """The version in the installed package's metadata (pyproject's ``version``)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("smampc")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "0+unknown"


__version__: str = _installed_version()

# public name -> submodule that defines it
_PUBLIC: dict[str, str] = {
    "Carima": "model",
    "batch_arx": "identification",
    "ArxFit": "identification",
    "RecursiveLeastSquares": "identification",
    "BiermanRLS": "identification",
    "ArxIdentifier": "identification",
    "prbs": "identification",
    "multisine": "identification",
    "Gpc": "gpc",
    "ConstrainedGpc": "gpc",
    "AdaptiveGpc": "adaptive",
    "Pid": "pid",
    "design_pid": "pid",
    "SmaParameters": "plant",
    "SmaActuator": "plant",
    "PlantTrajectory": "plant",
    "GpcSettings": "gpc",
    "gpc_graph": "gpc",
    "OsqpSettings": "gpc",
    "SoftOutputBand": "gpc",
    "AdaptiveGpcSettings": "adaptive",
    "build_step_function": "adaptive",
    "default_start_model": "adaptive",
    "analyze": "analysis",
    "rst_from_gpc": "analysis",
    "frozen_time_margins": "analysis",
    "PidSettings": "pid",
    "PidDesign": "pid",
    "PlantSample": "plant",
    "casadi_model": "plant",
    "PlantModel": "plant",
    "SafetyNets": "identification",
    "Efra": "identification",
    "TraceBound": "identification",
    "GainProjection": "identification",
    "RlsFlag": "identification",
    "nrmse_fit": "identification",
    "ud_update_function": "identification",
    "Supervisor": "safety",
    "SupervisorSettings": "safety",
    "wrap": "safety",
    "SimResult": "sim",
    "LinearPlant": "sim",
    "Reference": "sim",
    "Step": "sim",
    "Pulse": "sim",
    "Sine": "sim",
    "Staircase": "sim",
    "simulate_closed_loop": "sim",
    "compute_metrics": "metrics",
    "EXPERIMENTS": "experiments",
    "identify_rig": "experiments",
    "make_controller": "experiments",
    "run_experiment": "experiments",
    "tracking_bound": "experiments.bound",
    "RobustnessSettings": "experiments.robustness",
    "run_study": "experiments.robustness",
    "draw_cases": "experiments.robustness",
    "CompiledController": "codegen",
    "generate": "codegen",
    "EVENT_KINDS": "codegen",
}

__all__ = [*sorted(_PUBLIC), "__version__"]

def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'smampc' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"smampc.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
