"""Online and batch identification of CARIMA/ARX models (paper section 2).

Public API
----------
RecursiveLeastSquares
    Classic forgetting-factor RLS (paper eqs. 13a–c).
BiermanRLS
    The same estimator in UD-factorised form (Bierman 1977).
SafetyNets, Efra, TraceBound, GainProjection, RlsFlag, RlsCounters
    Safety nets and their bookkeeping; :meth:`SafetyNets.sma_default` for the SMA wire.
efra_fixed_point, project_gain
    EFRA's rest covariance ``p*``; the DC-gain projection.
bierman_update, udu_factor, udu_compose
    UD building blocks.
ud_trace, ud_trace_columns, ud_weighted_trace
    The covariance trace ``tr(U D Uᵀ)`` from the factors (floats and CasADi symbols).
P0_MAX
    Largest admissible initial covariance entry.
ArxIdentifier, IdentifierCounters
    Sample-by-sample CARIMA identification (regressor of eq. 15).
batch_arx, ArxFit, arx_regression, simulate_arx, predict_arx, nrmse_fit
    Batch least squares, free-run validation and the NRMSE fit.
prbs, multisine
    Excitation in current within [0, I_max].
ud_update_function, ud_run, ud_soak, jit_function, pack_u, unpack_u, UdChunk, SoakSummary
    The same UD update as a CasADi ``Function`` (for composition and C generation), and
    helpers to run it over long records (imported lazily: CasADi loads on first use).
"""

from typing import TYPE_CHECKING, Any

from smampc.identification._batch import (
    ArxFit,
    HorizonFit,
    arx_regression,
    batch_arx,
    horizon_fit,
    nrmse_fit,
    predict_arx,
    simulate_arx,
)
from smampc.identification._excitation import heat_cool_pulses, multisine, prbs
from smampc.identification._identifier import ArxIdentifier, IdentifierCounters
from smampc.identification._nets import (
    Efra,
    GainProjection,
    RlsCounters,
    RlsFlag,
    SafetyNets,
    TraceBound,
    efra_fixed_point,
    project_gain,
)
from smampc.identification._rls import P0_MAX, BiermanRLS, RecursiveLeastSquares
from smampc.identification._ud import (
    bierman_update,
    ud_trace,
    ud_trace_columns,
    ud_weighted_trace,
    udu_compose,
    udu_factor,
)

if TYPE_CHECKING:  # (imported lazily at run time, see __getattr__)
    from smampc.identification.symbolic import (
        SoakSummary,
        UdChunk,
        jit_function,
        pack_u,
        ud_run,
        ud_soak,
        ud_update_function,
        unpack_u,
    )

_SYMBOLIC = (
    "SoakSummary",
    "UdChunk",
    "jit_function",
    "pack_u",
    "ud_run",
    "ud_soak",
    "ud_update_function",
    "unpack_u",
)


def __getattr__(name: str) -> Any:
    """Import the CasADi-based names on first use (keeps ``import smampc`` light)."""
    if name in _SYMBOLIC:
        from smampc.identification import symbolic

        return getattr(symbolic, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "P0_MAX",
    "ArxFit",
    "ArxIdentifier",
    "BiermanRLS",
    "Efra",
    "GainProjection",
    "HorizonFit",
    "IdentifierCounters",
    "RecursiveLeastSquares",
    "RlsCounters",
    "RlsFlag",
    "SafetyNets",
    "SoakSummary",
    "TraceBound",
    "UdChunk",
    "arx_regression",
    "batch_arx",
    "bierman_update",
    "efra_fixed_point",
    "heat_cool_pulses",
    "horizon_fit",
    "jit_function",
    "multisine",
    "nrmse_fit",
    "pack_u",
    "prbs",
    "predict_arx",
    "project_gain",
    "simulate_arx",
    "ud_run",
    "ud_soak",
    "ud_trace",
    "ud_trace_columns",
    "ud_update_function",
    "ud_weighted_trace",
    "udu_compose",
    "udu_factor",
    "unpack_u",
]
