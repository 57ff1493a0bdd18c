"""A small but complete step Function used to exercise the code-generation pipeline.

It has the contract's signature and every kind of operation the real adaptive step uses
(measurement validation with NaN rejection, a recursive-least-squares update with a safety
net, a model check with a fallback, a predictive law, ``u = u_prev + Δu``, clamp and slew
limiting, a latched fault), on a first-order ARX model so that it stays readable:

* model ``y(t) = −a y(t−1) + b u(t−1)``, ``θ = [a, b]``, regressor ``φ = [−y(t−1), u(t−1)]``;
* RLS with forgetting λ (paper eq. 22 with one output):
  ``ε = y − φᵀθ``, ``K = Pφ / (λ + φᵀPφ)``, ``θ⁺ = θ + Kε``, ``P⁺ = (P − K φᵀP) / λ``,
  and P rescaled to keep ``trace P ≤ p_max`` (bounded covariance);
* one-step predictive law: the command ``u*`` that makes the model's next output equal the
  preview mean, ``u* = (w̄ + a y) / b``, relaxed as ``Δu = k (u* − u_prev)``; when
  ``|b| < b_min`` (model unusable) a proportional fallback ``Δu = k_fb (w₁ − y)``;
* ``u = clamp(u_prev + clamp(Δu, ±slew), 0, i_max)``;
* a measurement outside ``[y_min, y_max]`` (NaN included) changes no estimator state; three
  consecutive rejections latch a fault that commands 0 A until re-initialisation.

It is not the paper's controller (that is built in :mod:`smampc.adaptive`); it is a genuine
function, so the generated C has real branches, divisions and a square root to get right.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = ["REFERENCE_NW", "reference_step_function"]

REFERENCE_NW = 5
_X = [("theta", 2), ("P", 3), ("y_prev", 1), ("u_prev", 1), ("n_reject", 1), ("fault", 1)]
_P = [("forgetting", 1), ("i_max", 1), ("slew", 1), ("gain", 1), ("y_min", 1), ("y_max", 1),
      ("b_min", 1), ("p_max", 1), ("fallback_gain", 1)]
_D = [("valid", 1), ("model_ok", 1), ("fault", 1), ("prediction_error", 1), ("du", 1),
      ("trace_P", 1)]


def _layout(entries: list[tuple[str, int]]) -> list[dict[str, Any]]:
    out, off = [], 0
    for name, size in entries:
        out.append({"name": name, "offset": off, "size": size})
        off += size
    return out


def reference_step_function(*, nw: int = REFERENCE_NW) -> tuple[Any, dict[str, Any]]:
    """Build the stand-in step Function and its manifest dict.

    Parameters
    ----------
    nw : int
        Length of the reference preview ``w`` (≥ 1).

    Returns
    -------
    step : casadi.Function
        ``smampc_step(x[9], y, w[nw], p[9]) -> (u, x_next[9], diag[6])`` (SX).
    manifest : dict
        The contract's manifest (slices, ``NW``, ``x0``, ``p0``).
    """
    if not isinstance(nw, int) or nw < 1:
        raise ValueError(f"nw={nw!r} is outside the allowed range [1, inf)")
    x = ca.SX.sym("x", 9)
    y = ca.SX.sym("y")
    w = ca.SX.sym("w", nw)
    p = ca.SX.sym("p", 9)
    a, b = x[0], x[1]
    p11, p12, p22 = x[2], x[3], x[4]
    y_prev, u_prev, n_rej, fault = x[5], x[6], x[7], x[8]
    lam, i_max, slew, gain, y_min, y_max, b_min, p_max, k_fb = (p[i] for i in range(9))

    # measurement validation: comparisons with NaN are false, so NaN is rejected
    valid = ca.logic_and(y >= y_min, y <= y_max)

    # RLS update, φ = [−y_prev, u_prev]
    f1, f2 = -y_prev, u_prev
    e = y - (f1 * a + f2 * b)
    pf1 = p11 * f1 + p12 * f2
    pf2 = p12 * f1 + p22 * f2
    den = lam + f1 * pf1 + f2 * pf2
    k1, k2 = pf1 / den, pf2 / den
    a_new, b_new = a + k1 * e, b + k2 * e
    q11 = (p11 - k1 * pf1) / lam
    q12 = (p12 - k1 * pf2) / lam
    q22 = (p22 - k2 * pf2) / lam
    tr = q11 + q22
    scale = ca.if_else(tr > p_max, p_max / tr, 1.0)
    q11, q12, q22 = q11 * scale, q12 * scale, q22 * scale

    # keep the estimator state on rejection (bit-identical)
    a1 = ca.if_else(valid, a_new, a)
    b1 = ca.if_else(valid, b_new, b)
    n1, n2, n3 = (ca.if_else(valid, q, old) for q, old in ((q11, p11), (q12, p12), (q22, p22)))
    n_rej1 = ca.if_else(valid, 0.0, n_rej + 1.0)
    fault1 = ca.if_else(ca.logic_or(fault > 0.5, n_rej1 >= 3.0), 1.0, 0.0)

    # law: one-step model inverse toward the preview mean; fallback when |b| is too small
    w_mean = ca.sum1(w) / nw
    model_ok = ca.fabs(b1) >= b_min
    b_safe = ca.if_else(model_ok, b1, 1.0)
    u_star = (w_mean + a1 * y) / b_safe
    du_law = gain * (u_star - u_prev)
    du_fb = k_fb * (w[0] - y)
    du = ca.if_else(model_ok, du_law, du_fb)
    du = ca.if_else(valid, du, 0.0)
    du = ca.fmin(ca.fmax(du, -slew), slew)
    u = ca.fmin(ca.fmax(u_prev + du, 0.0), i_max)
    u = ca.if_else(fault1 > 0.5, 0.0, u)

    y_keep = ca.if_else(valid, y, y_prev)
    x_next = ca.vertcat(a1, b1, n1, n2, n3, y_keep, u, n_rej1, fault1)
    diag = ca.vertcat(valid, model_ok, fault1, ca.if_else(valid, e, 0.0), du, n1 + n3)
    step = ca.Function("smampc_step", [x, y, w, p], [u, x_next, diag],
                       ["x", "y", "w", "p"], ["u", "x_next", "diag"])
    x0 = np.array([-0.5, 0.5, 100.0, 0.0, 100.0, 0.0, 0.0, 0.0, 0.0])
    p0 = np.array([0.98, 0.85, 0.05, 0.5, -1.0, 12.0, 1e-3, 1e4, 0.02])
    manifest = {
        "x": _layout(_X),
        "p": _layout(_P),
        "diag": _layout(_D),
        "NW": nw,
        "x0": x0.tolist(),
        "p0": p0.tolist(),
        "precision": "double",
        "smampc_version": "reference",
    }
    return step, manifest
