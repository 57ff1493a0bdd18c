"""The paper's experiments, the tracking bound, the robustness study and their figures.

:mod:`smampc.experiments.suite`
    the experiments (:data:`EXPERIMENTS`), rig identification (:func:`identify_rig`), the
    controllers of the suite (:func:`make_controller`) and one run (:func:`run_experiment`).
:mod:`smampc.experiments.reproduce`
    the whole suite behind ``smampc reproduce``: every experiment × controller, the report.
:mod:`smampc.experiments.bound`, :mod:`smampc.experiments.bound_study`
    the best open-loop current found (IPOPT) and the ``smampc bound`` study.
:mod:`smampc.experiments.robustness`
    Monte Carlo over perturbed wires with Dask (``smampc robustness``).
:mod:`smampc.experiments.plotting`
    the figures.
"""

from __future__ import annotations

from smampc.experiments.suite import (
    AVAILABLE_CONTROLLERS,
    CONTROLLERS,
    EXCITATIONS,
    EXPERIMENTS,
    GAIN_STEP_A,
    QUICK_IDENTIFICATION,
    ExperimentSpec,
    IdentificationError,
    IdentificationSettings,
    IdentifiedRig,
    StartFromHold,
    fit_in_gain_box,
    identify_rig,
    in_band_gain,
    make_controller,
    pmpc_fit,
    reproduce_main,
    run_experiment,
    settle_current,
)

__all__ = [
    "AVAILABLE_CONTROLLERS", "CONTROLLERS", "EXCITATIONS", "EXPERIMENTS", "GAIN_STEP_A",
    "QUICK_IDENTIFICATION", "ExperimentSpec", "IdentificationError", "IdentificationSettings",
    "IdentifiedRig", "StartFromHold", "fit_in_gain_box", "identify_rig", "in_band_gain",
    "make_controller", "pmpc_fit", "reproduce_main", "run_experiment", "settle_current",
]
