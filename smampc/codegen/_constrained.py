"""The current-limited adaptive step for C: the graph's two halves and the QP data as CasADi.

Python's current-limited variant (``AdaptiveGpc`` with ``law="qp"``) runs, every sample,
``graph.pre`` → OSQP on :class:`smampc.gpc.constrained.ConstrainedGpc`'s QP → ``graph.post``.
The C variant keeps the same two halves and the same QP data and replaces OSQP by an exact
dense solver written in C (``smampc_box_qp`` in ``templates/smampc.c``):

* **pre** ``smampc_core_pre(x, y, w, p) -> (x_mid, gate, y_used, H, g, du_cf, diag)`` is
  ``graph.pre`` followed by the QP data of ``ConstrainedGpc.qp_matrices`` /
  ``qp_vectors`` on the checked model θ_law, and the closed-form GPC increment ``du_cf``
  (``ConstrainedGpc.graph.law``, the first fallback);
* **post** ``smampc_core_post(x_mid, du, gate, y_used, p) -> (u, x_next)`` is ``graph.post``.

Change of variables. The QP in the increments Δũ (eq. 41's cost, ``½ Δũᵀ P Δũ + qᵀ Δũ`` with
``P = 2(GᵀG + λI)``, ``q = 2Gᵀ(f − w)``) has the current limits as a lower-triangular system
``u_min ≤ u(t−1) + Σ_(k≤i) Δu(t+k) ≤ u_max``. In the absolute currents ``v_i = u(t+i)``,
``Δũ = M v − u(t−1) e₁`` with M bidiagonal (1 on the diagonal, −1 below), so the QP becomes

``min ½ vᵀ H v + gᵀ v``  s.t.  ``u_min ≤ v ≤ u_max``,  ``H = Mᵀ P M``,  ``g = Mᵀ (q − P e₁ u(t−1))``

— a box-constrained strictly convex QP (H ≻ 0 because λ > 0 and M is invertible). For
``nu = 7`` a primal active-set method solves it exactly in a handful of 7 × 7 Cholesky
factorisations (no tolerances beyond rounding, a fixed iteration cap), which is why it is
used instead of OSQP's embedded code generation: OSQP would have to refactor its KKT matrix
every sample (the Hessian changes with the model) and return an ε-accurate iterate after tens of
ADMM iterations. The bounds are taken from the run-time parameters ``p`` (``u_min``,
``u_max``). A slew limit inside the QP is not supported (``du_max`` must be infinite in the
settings); the post stage still applies a run-time ``du_max`` to the command.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from smampc._lib.validation import check_int
from smampc.adaptive.graph import DIAG_NAMES, P_NAMES

__all__ = [
    "CONSTRAINED_DIAG_NAMES",
    "QP_STATUS",
    "ConstrainedStep",
    "build_constrained_step_function",
]

#: diagnostics of the C current-limited step: the graph's, then the QP's
CONSTRAINED_DIAG_NAMES = (*DIAG_NAMES, "qp_status", "qp_fallback", "qp_iterations")
#: ``qp_status`` values of the C solver (chosen to coincide with OSQP's status values)
QP_STATUS = {
    0: "not solved (data rejected, or no solve this sample)",
    1: "solved",
    -2: "maximum iterations reached",
    -3: "infeasible bounds (u_min > u_max or NaN)",
    -7: "Hessian not positive definite",
}
_PRE_IN = ["x", "y", "w", "p"]
_PRE_OUT = ["x_mid", "gate", "y_used", "H", "g", "du_cf", "diag"]
_POST_IN = ["x_mid", "du", "gate", "y_used", "p"]
_POST_OUT = ["u", "x_next"]


@dataclass(frozen=True, eq=False)
class ConstrainedStep:
    """The current-limited step's CasADi halves, for :func:`smampc.codegen.generate`.

    Attributes
    ----------
    pre : casadi.Function
        ``(x[NX], y, w[NW], p[NP]) -> (x_mid[NX], gate[2], y_used, H[nu²], g[nu], du_cf,
        diag[10])`` (H column-major; it is symmetric).
    post : casadi.Function
        ``(x_mid[NX], du, gate[2], y_used, p[NP]) -> (u, x_next[NX])``.
    nu : int
        Number of QP variables (the control horizon).
    max_iter : int
        Iteration cap of the C active-set solver (one Cholesky per iteration).
    """

    pre: Any
    post: Any
    nu: int
    max_iter: int

    def __post_init__(self) -> None:
        for fn, ins, outs in ((self.pre, _PRE_IN, _PRE_OUT), (self.post, _POST_IN, _POST_OUT)):
            if not isinstance(fn, ca.Function):
                raise TypeError(f"pre/post must be casadi.Function, got {type(fn).__name__}")
            if fn.name_in() != ins or fn.name_out() != outs:
                raise ValueError(
                    f"{fn.name()} has inputs {fn.name_in()} and outputs {fn.name_out()}; "
                    f"expected {ins} -> {outs}"
                )
            for i in range(fn.n_in()):
                if not fn.sparsity_in(i).is_dense() or fn.size2_in(i) != 1:
                    raise ValueError(f"{fn.name()} input {fn.name_in(i)} must be a dense column")
            for i in range(fn.n_out()):
                if not fn.sparsity_out(i).is_dense() or fn.size2_out(i) != 1:
                    raise ValueError(
                        f"{fn.name()} output {fn.name_out(i)} must be a dense column"
                    )
        check_int("nu", self.nu, 1)
        check_int("max_iter", self.max_iter, 1)
        nx = self.pre.nnz_in(0)
        sizes = {"x_mid": nx, "gate": 2, "y_used": 1, "H": self.nu**2, "g": self.nu,
                 "du_cf": 1, "diag": len(DIAG_NAMES)}
        for name, n in sizes.items():
            got = self.pre.nnz_out(_PRE_OUT.index(name))
            if got != n:
                raise ValueError(f"pre output {name!r} has {got} values; {n} expected")
        if self.post.nnz_in(0) != nx or self.post.nnz_out(1) != nx:
            raise ValueError("post's x_mid/x_next must have the size of pre's x")
        if self.post.nnz_in(4) != self.pre.nnz_in(3):
            raise ValueError("pre and post must take the same parameter vector p")

    def sizes(self) -> tuple[int, int, int, int]:
        """The sizes of the C step.

        Returns
        -------
        tuple of int
            ``(NX, NW, NP, ND)``: state, preview, parameter and diagnostic lengths (ND
            includes the three QP diagnostics).
        """
        return (self.pre.nnz_in(0), self.pre.nnz_in(2), self.pre.nnz_in(3),
                len(CONSTRAINED_DIAG_NAMES))

    def serialize(self) -> str:
        """Both Functions' serializations and the solver facts (for the generation digest).

        Returns
        -------
        str
            ``pre``'s and ``post``'s CasADi serializations and ``nu``/``max_iter``, one a line.
        """
        return "\n".join([self.pre.serialize(), self.post.serialize(),
                          f"nu={self.nu} max_iter={self.max_iter}"])


def _dense_from_upper(px: Any, rows: np.ndarray, cols: np.ndarray, n: int) -> Any:
    """The symmetric n × n SX matrix whose upper-triangle nonzeros are ``px`` (CSC order)."""
    entries: dict[tuple[int, int], Any] = {}
    for k, (i, j) in enumerate(zip(rows.tolist(), cols.tolist(), strict=True)):
        entries[(i, j)] = px[k]
        entries[(j, i)] = px[k]
    return ca.vertcat(*[ca.horzcat(*[entries.get((i, j), ca.SX(0.0)) for j in range(n)])
                        for i in range(n)])


def build_constrained_step_function(
    settings: Any = None,
    initial_model: Any = None,
    *,
    max_iter: int | None = None,
) -> tuple[ConstrainedStep, dict[str, Any]]:
    """The current-limited adaptive step (pre/post halves + QP data) and its manifest.

    Parameters
    ----------
    settings : smampc.adaptive.AdaptiveGpcSettings, optional
        Tuning (paper defaults); ``du_max`` must be infinite (no slew limit in the QP).
    initial_model : smampc.model.Carima, optional
        Start-up model (default as :func:`smampc.adaptive.build_step_function`).
    max_iter : int, optional
        Active-set iteration cap (default ``3 nu + 4``; each iteration is one Cholesky
        factorisation of at most ``nu × nu``).

    Returns
    -------
    step : ConstrainedStep
    manifest : dict
        As :func:`smampc.adaptive.build_step_function`'s, with the diagnostics of
        :data:`CONSTRAINED_DIAG_NAMES` and ``"constrained": true``.

    Raises
    ------
    ValueError
        If ``settings.du_max`` is finite, or the model fails the check.
    """
    from smampc.adaptive.controller import AdaptiveGpc, AdaptiveGpcSettings, build_step_function
    from smampc.gpc.constrained import ConstrainedGpc

    s = AdaptiveGpcSettings() if settings is None else settings
    if not math.isinf(s.du_max):
        raise ValueError(
            f"du_max={s.du_max!r}: the C current-limited variant has no slew limit inside the "
            "QP; the allowed value is inf (a run-time du_max still limits the command)"
        )
    nu = s.nu
    iters = 3 * nu + 4 if max_iter is None else check_int("max_iter", max_iter, 1)
    _, manifest = build_step_function(dataclasses.replace(s, law="closed"), initial_model)
    model = AdaptiveGpc(_start_model(s, initial_model), dataclasses.replace(s, law="closed"))
    graph = model.graph
    lay = graph.layout
    cg = ConstrainedGpc.from_settings(model.initial_model, s.gpc, u_min=s.u_min,
                                      u_max=s.u_max, du_max=None, solver=s.osqp)
    nx = lay.size
    x = ca.SX.sym("x", nx)
    y = ca.SX.sym("y")
    w = ca.SX.sym("w", graph.n_w)
    p = ca.SX.sym("p", len(P_NAMES))
    (x_mid, th_law, y_past, du_past, gate, y_used, e, flags, model_ok, dc,
     kmax) = graph.pre(x, y, p)
    u_prev = x_mid[lay["u_prev"].start]
    w_rows = w[s.n1 : s.n2 + 1]
    px, _ax = cg.qp_matrices(th_law)
    q, _l, _u = cg.qp_vectors(th_law, y_past, du_past, w_rows, u_prev)
    p_pat, _ = cg.qp_pattern()
    p_coo = p_pat.tocoo()
    order = np.lexsort((p_coo.row, p_coo.col))  # CSC order: by column, then row
    P = _dense_from_upper(px, p_coo.row[order], p_coo.col[order], nu)
    M = ca.DM(np.eye(nu) - np.eye(nu, k=-1))
    H = ca.mtimes([M.T, P, M])
    g = ca.mtimes(M.T, q - P[:, 0] * u_prev)
    du_cf = cg.graph.law(th_law, y_past, du_past, w_rows)[0]
    zero = ca.SX(0.0)
    # du_law, u_request and rls_updated are filled in by the C wrapper once Δu is known
    # the thermal estimate, cap and trip depend on the state only (not on Δu)
    thermal = graph.post_thermal(x_mid, zero, gate, y_used, p)
    diag = ca.vertcat(zero, zero, e, flags, zero, model_ok, gate[0], gate[1], dc, kmax, thermal)
    pre = ca.Function(
        "smampc_pre_qp", [x, y, w, p],
        [x_mid, gate, y_used, ca.reshape(H, nu * nu, 1), g, du_cf, diag],
        _PRE_IN, _PRE_OUT, {"cse": True},
    )
    post = graph.post
    step = ConstrainedStep(pre=pre, post=post, nu=nu, max_iter=iters)
    manifest = dict(manifest)
    manifest["diag"] = [{"name": n, "offset": i, "size": 1}
                        for i, n in enumerate(CONSTRAINED_DIAG_NAMES)]
    manifest["constrained"] = True
    manifest["qp"] = {"nu": nu, "max_iter": iters, "solver": "primal active-set (box)"}
    return step, manifest


def _start_model(s: Any, initial_model: Any) -> Any:
    """The start-up model of :func:`smampc.adaptive.build_step_function`'s default."""
    if initial_model is not None:
        return initial_model
    from smampc.adaptive.controller import default_start_model

    return default_start_model(s)
