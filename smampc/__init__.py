"""smampc — adaptive predictive control for shape memory alloy (SMA) wire actuators.

An implementation of "Predictive control for shape memory alloy actuators" and beyond. The
names a user needs are importable from ``smampc`` directly (lazily, on first use); everything
else lives in its package.

Models and identification (:mod:`smampc.model`, :mod:`smampc.identification`)
    :class:`Carima`, :func:`batch_arx`, :class:`RecursiveLeastSquares`, :class:`BiermanRLS`,
    :class:`ArxIdentifier`, :func:`prbs`, :func:`multisine`
Controllers (:mod:`smampc.gpc`, :mod:`smampc.adaptive`, :mod:`smampc.pid`, :mod:`smampc.pmpc`)
    :class:`Gpc`, :class:`GpcSettings`, :class:`ConstrainedGpc`, :class:`OsqpSettings`,
    :class:`AdaptiveGpc`, :class:`AdaptiveGpcSettings`, :class:`Pid`, :class:`PidSettings`,
    :func:`design_pid`, :class:`PhysicsMpc`, :class:`PhysicsMpcSettings`
Analysis (:mod:`smampc.analysis`)
    :func:`analyze`, :func:`rst_from_gpc`, :func:`frozen_time_margins`
Safety (:mod:`smampc.safety`)
    :class:`Supervisor`, :class:`SupervisorSettings`
The wire and the closed loop (:mod:`smampc.plant`, :mod:`smampc.sim`, :mod:`smampc.metrics`)
    :class:`SmaParameters`, :class:`SmaActuator`, :class:`PlantTrajectory`,
    :class:`LinearPlant`, :func:`simulate_closed_loop`, :class:`SimResult`, :class:`Step`,
    :class:`Pulse`, :class:`Sine`, :class:`Staircase`, :func:`compute_metrics`
Experiments (:mod:`smampc.experiments`)
    :data:`EXPERIMENTS`, :func:`identify_rig`, :func:`run_experiment`,
    :func:`tracking_bound`, :class:`RobustnessSettings`, :func:`run_study`
Generated C (:mod:`smampc.codegen`) and the rig (:mod:`smampc.rig`)
    :class:`CompiledController`, :class:`SimulatedRig`, :class:`SerialRig`
Errors (:mod:`smampc.exceptions`)
    :class:`SmampcError`, :class:`SettingsError`, :class:`InputError`,
    :class:`ControllerStatusError`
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
    # models and identification
    "Carima": "model",
    "batch_arx": "identification",
    "RecursiveLeastSquares": "identification",
    "BiermanRLS": "identification",
    "ArxIdentifier": "identification",
    "prbs": "identification",
    "multisine": "identification",
    # controllers
    "Gpc": "gpc",
    "GpcSettings": "gpc",
    "ConstrainedGpc": "gpc",
    "OsqpSettings": "gpc",
    "AdaptiveGpc": "adaptive",
    "AdaptiveGpcSettings": "adaptive",
    "Pid": "pid",
    "PidSettings": "pid",
    "design_pid": "pid",
    "PhysicsMpc": "pmpc",
    "PhysicsMpcSettings": "pmpc",
    # analysis
    "analyze": "analysis",
    "rst_from_gpc": "analysis",
    "frozen_time_margins": "analysis",
    # safety
    "Supervisor": "safety",
    "SupervisorSettings": "safety",
    # the wire and the closed loop
    "SmaParameters": "plant",
    "SmaActuator": "plant",
    "PlantTrajectory": "plant",
    "LinearPlant": "sim",
    "simulate_closed_loop": "sim",
    "SimResult": "sim",
    "Step": "sim",
    "Pulse": "sim",
    "Sine": "sim",
    "Staircase": "sim",
    "compute_metrics": "metrics",
    # experiments
    "EXPERIMENTS": "experiments",
    "identify_rig": "experiments",
    "run_experiment": "experiments",
    "tracking_bound": "experiments.bound",
    "RobustnessSettings": "experiments.robustness",
    "run_study": "experiments.robustness",
    # generated C and the rig
    "CompiledController": "codegen",
    "SimulatedRig": "rig",
    "SerialRig": "rig",
    # errors
    "SmampcError": "exceptions",
    "SettingsError": "exceptions",
    "InputError": "exceptions",
    "ControllerStatusError": "exceptions",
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
