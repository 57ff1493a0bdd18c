"""The paper's experiments, the tracking bound, the robustness study and their figures.

:mod:`smampc.experiments.specs`
    the experiments (:data:`EXPERIMENTS`, :class:`ExperimentSpec`) against the paper's figures.
:mod:`smampc.experiments.identify`
    rig identification (:func:`identify_rig`, :class:`IdentifiedRig`): the one model every
    controller of the suite is designed from.
:mod:`smampc.experiments.controllers`
    the controllers of the suite (:func:`make_controller`, :class:`StartFromHold`).
:mod:`smampc.experiments.run`
    one run (:func:`run_experiment`).
:mod:`smampc.experiments.reproduce`
    the whole suite behind ``smampc reproduce`` (:func:`reproduce_main`): every experiment ×
    controller, the bounds, the report.
:mod:`smampc.experiments.bound`, :mod:`smampc.experiments.bound_study`
    the best open-loop current found (IPOPT) and the ``smampc bound`` study.
:mod:`smampc.experiments.robustness`
    Monte Carlo over perturbed wires with Dask (``smampc robustness``).
:mod:`smampc.experiments.plotting`
    the figures and the report's text.

Dependencies point one way: ``specs`` ← ``identify`` ← ``controllers`` ← ``run`` ←
``reproduce`` → ``plotting`` (which imports none of them at run time).
"""

from __future__ import annotations

from smampc.exceptions import IdentificationError
from smampc.experiments.controllers import (
    AVAILABLE_CONTROLLERS,
    CONTROLLERS,
    StartFromHold,
    make_controller,
    pmpc_fit,
)
from smampc.experiments.identify import (
    EXCITATIONS,
    GAIN_STEP_A,
    QUICK_IDENTIFICATION,
    IdentificationSettings,
    IdentifiedRig,
    fit_in_gain_box,
    identify_rig,
    in_band_gain,
)
from smampc.experiments.reproduce import reproduce_main
from smampc.experiments.run import run_experiment
from smampc.experiments.specs import EXPERIMENTS, ExperimentSpec
from smampc.plant import settle_current

__all__ = [
    "AVAILABLE_CONTROLLERS", "CONTROLLERS", "EXCITATIONS", "EXPERIMENTS", "GAIN_STEP_A",
    "QUICK_IDENTIFICATION", "ExperimentSpec", "IdentificationError", "IdentificationSettings",
    "IdentifiedRig", "StartFromHold", "fit_in_gain_box", "identify_rig", "in_band_gain",
    "make_controller", "pmpc_fit", "reproduce_main", "run_experiment", "settle_current",
]
