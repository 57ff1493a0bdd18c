"""The suite's names in one module (kept for ``from smampc.experiments.suite import …``).

The definitions live in :mod:`smampc.experiments.specs` (the experiments),
:mod:`smampc.experiments.identify` (rig identification), :mod:`smampc.experiments.controllers`
(the controllers), :mod:`smampc.experiments.run` (one run) and
:mod:`smampc.experiments.reproduce` (the whole suite); :mod:`smampc.experiments` exports them
all.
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
    "AVAILABLE_CONTROLLERS",
    "CONTROLLERS",
    "EXCITATIONS",
    "EXPERIMENTS",
    "GAIN_STEP_A",
    "QUICK_IDENTIFICATION",
    "ExperimentSpec",
    "IdentificationError",
    "IdentificationSettings",
    "IdentifiedRig",
    "StartFromHold",
    "fit_in_gain_box",
    "identify_rig",
    "in_band_gain",
    "make_controller",
    "pmpc_fit",
    "reproduce_main",
    "run_experiment",
    "settle_current",
]
