"""Online and batch identification of CARIMA/ARX models (paper section 2).

Public API
----------
RecursiveLeastSquares
    Classic forgetting-factor RLS (paper eqs. 13a–c).
BiermanRLS
    The same estimator in UD-factorised form (Bierman 1977).
SafetyNets, Efra, GainProjection, RlsFlag, RlsCounters
    Safety nets and their bookkeeping; :meth:`SafetyNets.sma_default` for the SMA wire.
efra_fixed_point, project_gain
    EFRA's rest covariance ``p*``; the DC-gain projection.
bierman_update, udu_factor, udu_compose
    UD building blocks.
ArxIdentifier, IdentifierCounters
    Sample-by-sample CARIMA identification (regressor of eq. 15).
batch_arx, ArxFit, arx_regression, simulate_arx, nrmse_fit
    Batch least squares, free-run validation and the NRMSE fit.
prbs, multisine
    Excitation in current within [0, I_max].
"""

from smampc.identification._batch import (
    ArxFit,
    arx_regression,
    batch_arx,
    nrmse_fit,
    simulate_arx,
)
from smampc.identification._excitation import multisine, prbs
from smampc.identification._identifier import ArxIdentifier, IdentifierCounters
from smampc.identification._nets import (
    Efra,
    GainProjection,
    RlsCounters,
    RlsFlag,
    SafetyNets,
    efra_fixed_point,
    project_gain,
)
from smampc.identification._rls import BiermanRLS, RecursiveLeastSquares
from smampc.identification._ud import bierman_update, udu_compose, udu_factor

__all__ = [
    "ArxFit",
    "ArxIdentifier",
    "BiermanRLS",
    "Efra",
    "GainProjection",
    "IdentifierCounters",
    "RecursiveLeastSquares",
    "RlsCounters",
    "RlsFlag",
    "SafetyNets",
    "arx_regression",
    "batch_arx",
    "bierman_update",
    "efra_fixed_point",
    "multisine",
    "nrmse_fit",
    "prbs",
    "project_gain",
    "simulate_arx",
    "udu_compose",
    "udu_factor",
]
