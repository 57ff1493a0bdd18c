"""``smampc.estimation`` — the wire's state and lot parameters from measurements.

Built on the plant's physics description (:mod:`smampc.plant.physics`, the one right-hand
side for floats and CasADi symbols), never on the simulator's state or parameters.

Public API
----------
ExtendedKalmanFilter, EkfSettings
    EKF on ``x = [T, ξ]`` from the potentiometer, with an innovation gate and divergence
    detection by innovation statistics; start-up from the known hold current.
ekf_functions, EkfFunctions
    The filter's arithmetic as CasADi Functions (for generated C).
fit_lot, LotFit, PoorFitError, identification_current, run_identification, MAX_FIT_RMSE
    Grey-box (output-error) fit of the lot parameters to a purpose-designed record (heat
    pulses and free cooling from the hold state), its residual and uncertainty, and the
    refusal of a poor fit.
WireModel, wire_model, LOT_NAMES, NOMINAL_LOT
    The discrete-time predictor (CasADi functions, compiled to C when a compiler is present)
    with the lot parameters ``θ = [h_scale, shift, T_amb]`` symbolic.
"""

from __future__ import annotations

from smampc.estimation._ekf import (
    EkfFunctions,
    EkfSettings,
    ExtendedKalmanFilter,
    ekf_functions,
)
from smampc.estimation._greybox import (
    MAX_FIT_RMSE,
    LotFit,
    PoorFitError,
    fit_lot,
    identification_current,
    run_identification,
)
from smampc.estimation._model import (
    HYSTERESIS,
    LOT_NAMES,
    NOMINAL_LOT,
    WireModel,
    compiler_available,
    lot_vector,
    wire_model,
)

__all__ = [
    "HYSTERESIS",
    "LOT_NAMES",
    "MAX_FIT_RMSE",
    "NOMINAL_LOT",
    "EkfFunctions",
    "EkfSettings",
    "ExtendedKalmanFilter",
    "LotFit",
    "PoorFitError",
    "WireModel",
    "compiler_available",
    "ekf_functions",
    "fit_lot",
    "identification_current",
    "lot_vector",
    "run_identification",
    "wire_model",
]
