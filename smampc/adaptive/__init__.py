"""Adaptive GPC: identification and the predictive law, one sample end to end (paper Fig. 2).

:mod:`smampc.adaptive.controller`
    :class:`AdaptiveGpc` and :class:`AdaptiveGpcSettings` — the controller users run.
:mod:`smampc.adaptive.graph`
    the one CasADi graph of a sample, in named stages (validate, estimator update, model
    check, law, protection); the generated C comes from it.
"""

from __future__ import annotations

from smampc.adaptive.controller import (
    AdaptiveGpc,
    AdaptiveGpcSettings,
    build_step_function,
    default_start_model,
    model_check,
)

__all__ = ["AdaptiveGpc", "AdaptiveGpcSettings", "build_step_function", "default_start_model",
           "model_check"]
