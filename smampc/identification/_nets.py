"""Safety nets for recursive least squares: settings, flags, counters and the gain projection.

The nets follow the project's reliability targets ("RLS covariance windup", "bad samples",
"identified model unusable"). Each one is switchable; :meth:`SafetyNets.sma_default` switches
them all on with values chosen for the simulated SMA wire (mm, A, Ts = 0.1 s).

Bounded covariance: EFRA, or a trace bound where time is short
-------------------------------------------------------------
Two nets bound the covariance. **EFRA**, the *exponential forgetting and resetting algorithm*
of Salgado, Goodwin & Middleton (Int. J. Control 48(2), 1988)::

    K(t)   = α P φ / (1 + φᵀ P φ)
    θ(t+1) = θ + K (y − φᵀθ)
    P(t+1) = P/λ − α P φ φᵀ P / (1 + φᵀ P φ) + β I − δ P²

is the default of :meth:`SafetyNets.sma_default` because

* it bounds *every* eigenvalue of P from both sides (``σ_min ≈ β/(α − η)``,
  ``σ_max ≈ η/δ + β/η`` with ``η = (1 − λ)/λ``): the upper bound stops windup at rest, the lower
  bound stops the estimator falling asleep — a trace bound only fixes the sum, so under
  one-directional excitation the trace can migrate into the unexcited directions;
* it has an exact closed-form fixed point when φ ≡ 0: ``p⁺ = p/λ + β − δ p²`` converges to
  ``p* = [(1/λ − 1) + √((1/λ − 1)² + 4βδ)] / (2δ)`` (λ = 0.95, β = δ = 0.005: p* = 10.6205),
  a test oracle;
* it is a smooth update with no data-dependent rescaling branch.

Its price: the ``1 +`` in the gain assumes unit noise variance, so ``β``, ``δ`` carry the data
scale, and the extra terms break the rank-one structure, so the UD estimator re-factorises
``P`` after each step (``O(n³)``, a large share of the adaptive sample's operations).

**TraceBound** keeps ``tr P`` in ``[t_min, t_max]`` by rescaling D (``O(n²)``), optionally
with EFRA's normalised gain (``alpha``) and its rank-one step but without ``βI − δP²``. It is
what the adaptive controller uses by default (``AdaptiveGpcSettings``), whose sample must fit
a 250 ns budget in C: the upper bound caps every eigenvalue (``σ_max ≤ tr P``), the floor only
the sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntFlag
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc._lib.ops import FloatScalarOps, tree_sum
from smampc._lib.validation import check_int, check_range
from smampc.exceptions import SettingsError, SettingsTypeError

__all__ = [
    "Efra",
    "GainProjection",
    "RlsCounters",
    "RlsFlag",
    "SafetyNets",
    "TraceBound",
    "efra_fixed_point",
    "project_gain",
    "project_xz",
]


class RlsFlag(IntFlag):
    """Bit flags describing what one ``update`` did (``last_flags``; symbolic ``flags``).

    ``NONE`` (0) means a normal update. The numeric values are part of the interface: the
    CasADi function returns their sum as a float.

    Attributes
    ----------
    NONE, REJECTED, FROZEN, DEAD_ZONE, PROJECTED, UNSTABLE : int
        0, 1, 2, 4, 8, 16 (see each member).
    """

    NONE = 0
    #: sample rejected (non-finite or out of range): state untouched
    REJECTED = 1
    #: ‖φ‖ below ``min_regressor_norm``: state untouched
    FROZEN = 2
    #: ``|e|`` below ``dead_zone``: state untouched
    DEAD_ZONE = 4
    #: the proposed θ was projected onto the gain box (also set when the update is then
    #: discarded as UNSTABLE: PROJECTED | UNSTABLE)
    PROJECTED = 8
    #: the computed update was non-finite (or lost positive definiteness): state untouched
    UNSTABLE = 16


@dataclass(frozen=True)
class Efra:
    """EFRA settings (Salgado, Goodwin & Middleton 1988), see the module docstring.

    Parameters
    ----------
    alpha : float
        Gain scaling α ∈ (0, 1]; SGM recommend 0.1 … 0.5.
    beta : float
        Resetting term β ≥ 0 (adds β I every step; sets the lower eigenvalue bound).
    delta : float
        Forgetting term δ > 0 (subtracts δ P²; sets the upper eigenvalue bound).
    """

    alpha: float = 0.5
    beta: float = 0.005
    delta: float = 0.005

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", check_range("alpha", self.alpha, 0.0, 1.0, lo_open=True))
        object.__setattr__(self, "beta", check_range("beta", self.beta, 0.0))
        object.__setattr__(self, "delta", check_range("delta", self.delta, 0.0, lo_open=True))

    def p0_limit(self, forgetting: float) -> float:
        """Largest initial covariance eigenvalue EFRA keeps positive definite, ``(1/λ − α)/δ``.

        Along an excited direction of P with eigenvalue p, one EFRA step gives
        ``≈ p/λ − α p + β − δ p²`` (large φᵀPφ), negative for ``p > (1/λ − α)/δ`` (β aside):
        the re-factorised P is then indefinite. ``BiermanRLS`` rejects such an update
        (``D ≤ 0``: it stays frozen at θ0), the classic estimator as well (Cholesky); so P0
        must start below this limit — ≈ 520 for the SMA defaults (λ = 0.98, α = 0.5,
        δ = 1e-3). EFRA's own invariant range (:meth:`bounds`) is much narrower; a P0 above
        ``σ_max`` but below this limit is pulled down into it.

        Parameters
        ----------
        forgetting : float
            λ ∈ (0, 1].

        Returns
        -------
        float
            ``(1/λ − α)/δ``.
        """
        lam = check_range("forgetting", forgetting, 0.0, 1.0, lo_open=True)
        return (1.0 / lam - self.alpha) / self.delta

    def check_p0(self, p0_top: float, forgetting: float, *, what: str) -> None:
        """Raise unless ``p0_top`` (P0's largest eigenvalue) is below :meth:`p0_limit`.

        Parameters
        ----------
        p0_top : float
            Largest eigenvalue of the initial covariance.
        forgetting : float
            λ ∈ (0, 1].
        what : str
            Names the value in the message (``"p0=10.0"``, …).

        Raises
        ------
        SettingsError
            ``p0_top`` is not below the limit.
        """
        limit = self.p0_limit(forgetting)
        if not p0_top < limit:
            raise SettingsError(
                f"{what} must be < {limit:.6g} = (1/forgetting − alpha)/delta with EFRA "
                f"(forgetting={forgetting!r}, alpha={self.alpha!r}, delta={self.delta!r}): "
                "above it the first update makes P indefinite and the estimator would reject "
                "every update"
            )

    def bounds(self, forgetting: float) -> tuple[float, float]:
        """Approximate eigenvalue bounds ``(σ_min, σ_max)`` of P (SGM 1988).

        ``σ_min = β/(α − η)`` (``inf`` if α ≤ η) and ``σ_max = η/δ + β/η`` with
        ``η = (1 − λ)/λ`` (``σ_max = inf`` for λ = 1).

        Parameters
        ----------
        forgetting : float
            λ ∈ (0, 1].

        Returns
        -------
        (float, float)
            ``(σ_min, σ_max)``.
        """
        lam = check_range("forgetting", forgetting, 0.0, 1.0, lo_open=True)
        eta = (1.0 - lam) / lam
        s_min = self.beta / (self.alpha - eta) if self.alpha > eta else math.inf
        s_max = eta / self.delta + self.beta / eta if eta > 0.0 else math.inf
        return s_min, s_max


@dataclass(frozen=True)
class TraceBound:
    """Bounded covariance by rescaling: keep ``trace P`` in ``[t_min, t_max]``.

    After each accepted update (forgetting included) the covariance is scaled,
    ``P ← P · clip(tr P, t_min, t_max) / tr P``. In UD form only ``D`` is scaled, and
    ``tr P = Σ_j d_j (1 + Σ_(i<j) u_ij²)`` costs ``O(n²)``, so the whole update stays
    ``O(n²)`` (EFRA re-factorises in ``O(n³)``). The upper bound caps every eigenvalue
    (``σ_max ≤ tr P ≤ t_max``) and so stops windup; the lower bound keeps the estimator alert
    in the sum of its directions, not in each one (the weakness EFRA does not have, see the
    module docstring). The rescaling acts on the covariance used from the *next* sample on;
    the gain of the current update is the plain forgetting-factor gain (eq. 13b), or with
    ``alpha`` set EFRA's normalised gain ``α Pφ/(1 + φᵀPφ)`` with its rank-one step.

    Parameters
    ----------
    t_min : float
        Floor on ``trace P`` (≥ 0; 0 = no floor).
    t_max : float
        Ceiling on ``trace P`` (> t_min).
    alpha : float or None
        ``None``: the plain forgetting-factor gain of eq. 13b. A value α ∈ (0, 1]: EFRA's
        normalised gain ``K = α P φ / (1 + φᵀ P φ)`` and its rank-one covariance step
        ``P/λ − α PφφᵀP/(1 + φᵀPφ)`` — EFRA without its ``+ βI − δP²`` terms, whose bounding
        role the trace rescaling takes over (``O(n²)`` instead of ``O(n³)``).
    """

    t_min: float = 0.0
    t_max: float = 180.0
    alpha: float | None = None

    def __post_init__(self) -> None:
        if self.alpha is not None:
            object.__setattr__(
                self, "alpha", check_range("alpha", self.alpha, 0.0, 1.0, lo_open=True)
            )
        lo = check_range("t_min", self.t_min, 0.0)
        t_max = check_range("t_max", self.t_max, lo, lo_open=True, hi_open=True, finite=False)
        object.__setattr__(self, "t_min", lo)
        object.__setattr__(self, "t_max", t_max)

    def scale(self, trace: float) -> float:
        """The factor ``clip(trace, t_min, t_max) / trace`` applied to P.

        Parameters
        ----------
        trace : float
            ``tr P`` (finite, > 0).

        Returns
        -------
        float
            The scale factor.
        """
        return min(max(trace, self.t_min), self.t_max) / trace


def efra_fixed_point(forgetting: float, beta: float, delta: float) -> float:
    """Closed-form fixed point of ``p⁺ = p/λ + β − δ p²`` (EFRA with φ ≡ 0).

    ``p* = [(1/λ − 1) + √((1/λ − 1)² + 4βδ)] / (2δ)``.

    Parameters
    ----------
    forgetting : float
        λ ∈ (0, 1].
    beta, delta : float
        EFRA's β ≥ 0 and δ > 0.

    Returns
    -------
    float
        ``p*``.

    Examples
    --------
    >>> round(efra_fixed_point(0.95, 0.005, 0.005), 4)
    10.6205
    """
    lam = check_range("forgetting", forgetting, 0.0, 1.0, lo_open=True)
    b = check_range("beta", beta, 0.0)
    d = check_range("delta", delta, 0.0, lo_open=True)
    eta = 1.0 / lam - 1.0
    return (eta + math.sqrt(eta * eta + 4.0 * b * d)) / (2.0 * d)


@dataclass(frozen=True)
class GainProjection:
    """Keep the DC gain's sign and magnitude in a box by projecting θ.

    With ``θ = [a1 … a_na, b0 … b_(nb−1)]``, ``x = A(1) = 1 + Σa`` and ``z = sign · B(1)``,
    the admissible set is the convex polygon

    ``x ≥ a_sum_min``,  ``z ≥ dc_gain_min · x``,  ``z ≤ dc_gain_max · x``,

    i.e. ``dc_gain_min ≤ sign · B(1)/A(1) ≤ dc_gain_max`` with ``A(1)`` bounded away from 0
    (an unstable real pole at z > 1 makes ``A(1) < 0``). It only involves ``Σa`` and ``Σb``,
    so the Euclidean projection of θ moves all a's by the same amount and all b's by the same
    amount; it is computed exactly in the (x, z) plane with the metric
    ``Δx²/na + Δz²/nb``.

    Parameters
    ----------
    na : int
        Number of A coefficients at the head of θ (≥ 1).
    sign : {+1, −1}
        Required sign of the DC gain.
    dc_gain_min, dc_gain_max : float
        Box for ``|DC gain|`` in output units per input unit, ``0 < min < max``.
    a_sum_min : float
        Floor on ``A(1)``, > 0.
    """

    na: int
    sign: int = 1
    dc_gain_min: float = 0.1
    dc_gain_max: float = 1000.0
    a_sum_min: float = 1e-3

    def __post_init__(self) -> None:
        object.__setattr__(self, "na", check_int("na", self.na, 1))
        sign = check_int("sign", self.sign, -1, 1)
        if sign == 0:
            raise SettingsError("sign=0 is outside the allowed set {-1, +1}")
        object.__setattr__(self, "sign", sign)
        lo = check_range("dc_gain_min", self.dc_gain_min, 0.0, lo_open=True)
        hi = check_range("dc_gain_max", self.dc_gain_max, lo, lo_open=True)
        object.__setattr__(self, "dc_gain_min", lo)
        object.__setattr__(self, "dc_gain_max", hi)
        object.__setattr__(
            self, "a_sum_min", check_range("a_sum_min", self.a_sum_min, 0.0, lo_open=True)
        )

    def constants(
        self, nb: int
    ) -> list[tuple[float, float, float, float, tuple[float, float]]]:
        """Per edge ``(nx, nz, h, c, (wx·nx, wz·nz))`` with ``c = 1/(nx² wx + nz² wz)``.

        ``wx = na``, ``wz = nb`` (the metric ``Δx²/na + Δz²/nb``); the projection onto the
        edge's line is ``p − (wx nx, wz nz)·r`` with ``r = (nᵀp − h)·c``, at distance² ``r²/c``.

        Parameters
        ----------
        nb : int
            Number of B coefficients.

        Returns
        -------
        list of tuple
            One ``(nx, nz, h, c, (wx·nx, wz·nz))`` per edge of :meth:`edges`.
        """
        wx, wz = float(self.na), float(nb)
        return [
            (nx, nz, h, 1.0 / (nx * nx * wx + nz * nz * wz), (wx * nx, wz * nz))
            for nx, nz, h in self.edges()
        ]

    def vertices(self) -> list[tuple[float, float]]:
        """The polygon's two vertices (on ``x = a_sum_min``).

        Returns
        -------
        list of (float, float)
            ``[(x0, g_min x0), (x0, g_max x0)]``.
        """
        x0 = self.a_sum_min
        return [(x0, self.dc_gain_min * x0), (x0, self.dc_gain_max * x0)]

    def edges(self) -> list[tuple[float, float, float]]:
        """The three half-planes ``nx·x + nz·z ≥ h`` as ``(nx, nz, h)``.

        Returns
        -------
        list of (float, float, float)
            ``x ≥ a_sum_min``, ``z ≥ g_min x``, ``z ≤ g_max x``.
        """
        return [
            (1.0, 0.0, self.a_sum_min),
            (-self.dc_gain_min, 1.0, 0.0),
            (self.dc_gain_max, -1.0, 0.0),
        ]


def project_gain(
    theta: NDArray[np.floating], proj: GainProjection
) -> tuple[NDArray[np.floating], bool]:
    """Euclidean projection of θ onto the set of :class:`GainProjection`.

    Parameters
    ----------
    theta : ndarray, shape (n,)
        Parameter vector; ``proj.na < n``.
    proj : GainProjection
        The box.

    Returns
    -------
    theta_p : ndarray, shape (n,)
        Projected θ (the input itself, unchanged, if it was admissible).
    projected : bool
        Whether θ was outside the set.

    Notes
    -----
    The set only involves ``x = A(1)`` and ``z = sign·B(1)``, so the projection of θ (all a's
    move by the same amount, all b's by the same amount) is the projection of ``(x, z)`` in
    the metric ``Δx²/na + Δz²/nb`` onto the wedge ``x ≥ x0``, ``g_min x ≤ z ≤ g_max x``
    (:func:`project_xz`). The symbolic update in :mod:`smampc.identification.symbolic` calls
    the same function with CasADi's selections.
    """
    na = proj.na
    nb = theta.shape[0] - na
    s = float(proj.sign)
    x = 1.0 + tree_sum([float(t) for t in theta[:na]])
    z = s * tree_sum([float(t) for t in theta[na:]])
    (bx, bz), inside = project_xz(x, z, proj, nb, _FLOAT_OPS)
    if inside:
        return theta, False
    out = np.array(theta, copy=True)
    out[:na] += (bx - x) * (1.0 / na)
    out[na:] += s * (bz - z) * (1.0 / nb)
    return out, True


#: the float ops of :func:`project_xz` (the float twin of :class:`smampc._lib.ops.SxOps`)
_FLOAT_OPS = FloatScalarOps()


def project_xz(x: Any, z: Any, proj: GainProjection, nb: int, ops: Any) -> tuple[Any, Any]:
    """Project ``(x, z)`` onto the wedge of :class:`GainProjection` (metric ``Δx²/na + Δz²/nb``).

    The wedge has three edges — the segment on ``x = x0`` between the vertices
    ``V1 = (x0, g_min x0)``, ``V2 = (x0, g_max x0)``, and the rays ``z = g_min x``,
    ``z = g_max x`` (x ≥ x0). For a closed convex polygon, if the point violates an edge and
    its foot on that edge's line lies on the edge, the foot is the projection; otherwise the
    projection is the nearer vertex. So: inside → the point; else the first qualifying foot
    (bottom ray, top ray, segment); else the nearer vertex. Every test has the relative
    tolerance 1e-12 (a point within it counts as inside). Written once for floats and for
    CasADi SX (``ops`` supplies selection and logic), so the numeric and the symbolic
    projection are the same computation.

    Parameters
    ----------
    x : float or casadi.SX
        ``A(1) = 1 + Σa``.
    z : float or casadi.SX
        ``sign · B(1)``.
    proj : GainProjection
        The wedge.
    nb : int
        Number of B coefficients (the metric's weight).
    ops : FloatScalarOps or SxOps
        Selection and logic (:mod:`smampc._lib.ops`).

    Returns
    -------
    (bx, bz) : tuple
        The projected point (``(x, z)`` itself when inside).
    inside : bool or casadi.SX
        Whether the point satisfied all three half-planes.
    """
    tol = 1e-12
    consts = proj.constants(nb)
    slack = tol * (1.0 + ops.fabs(x) + ops.fabs(z))
    viol = [nx * x + nz * z < h - (tol * abs(h) + slack) for nx, nz, h, _, _ in consts]
    inside = ops.land(ops.lnot(viol[0]), ops.land(ops.lnot(viol[1]), ops.lnot(viol[2])))
    feet = []
    for nx, nz, h, c, wn in consts:
        r = (nx * x + nz * z - h) * c
        feet.append((x - wn[0] * r, z - wn[1] * r))
    x0 = proj.a_sum_min
    lo, hi = proj.dc_gain_min * x0, proj.dc_gain_max * x0
    (sx, sz), (bx1, bz1), (tx, tz) = feet  # segment x = x0, bottom ray, top ray

    def ge(a: Any, b: float) -> Any:
        return a >= b - tol * (1.0 + abs(b) + ops.fabs(a))

    def le(a: Any, b: float) -> Any:
        return a <= b + tol * (1.0 + abs(b) + ops.fabs(a))

    on_bottom = ops.land(viol[1], ge(bx1, x0))
    on_top = ops.land(viol[2], ge(tx, x0))
    on_seg = ops.land(viol[0], ops.land(ge(sz, lo), le(sz, hi)))
    # both vertices lie on x = x0: the nearer one is decided by z against their midpoint
    near1 = z <= 0.5 * (lo + hi)
    vx, vz = x0, ops.sel(near1, lo, hi)
    # innermost first: vertex ← segment ← top ← bottom ← inside
    px = ops.sel(on_seg, sx, vx)
    pz = ops.sel(on_seg, sz, vz)
    px, pz = ops.sel(on_top, tx, px), ops.sel(on_top, tz, pz)
    px, pz = ops.sel(on_bottom, bx1, px), ops.sel(on_bottom, bz1, pz)
    px, pz = ops.sel(inside, x, px), ops.sel(inside, z, pz)
    return (px, pz), inside


@dataclass(frozen=True)
class SafetyNets:
    """All safety nets of the recursive estimators, each switchable.

    ``SafetyNets()`` switches every net off (the paper's plain RLS, eqs. 13a–c).

    Parameters
    ----------
    efra : Efra or None
        Bounded covariance by EFRA (module docstring); ``None`` = plain forgetting.
    trace_bound : TraceBound or None
        Bounded covariance by rescaling the trace (``O(n²)``; exclusive with ``efra``).
    dead_zone : float
        No update while ``|e| < dead_zone`` (target units; 0 = off). Use ≈ 2–3 σ of the
        target's noise.
    min_regressor_norm : float
        Freeze (no update) while ``‖φ‖₂ < min_regressor_norm`` (0 = off).
    projection : GainProjection or None
        Keep the DC gain's sign and magnitude in a box (``None`` = off).
    reject_nonfinite : bool
        Reject samples with a non-finite φ or y, and updates whose result is non-finite
        (or, UD, lost ``D > 0``); the estimator state stays bit-identical.
    reject_nonfinite_input : bool
        Reject samples with a non-finite φ or y (flag ``REJECTED``, state bit-identical) even
        when ``reject_nonfinite`` is off — on by default, also in ``SafetyNets()``: one NaN
        would otherwise make θ and P NaN for good. On finite data it changes nothing (the
        paper's plain RLS); switch it off only to study the unguarded recursion.
    max_abs_regressor : float
        Reject samples with ``max|φᵢ| > max_abs_regressor`` (``inf`` = off).
    max_abs_target : float
        Reject samples with ``|y| > max_abs_target`` (``inf`` = off).
    """

    efra: Efra | None = None
    trace_bound: TraceBound | None = None
    dead_zone: float = 0.0
    min_regressor_norm: float = 0.0
    projection: GainProjection | None = None
    reject_nonfinite: bool = False
    max_abs_regressor: float = field(default=math.inf)
    max_abs_target: float = field(default=math.inf)
    reject_nonfinite_input: bool = True

    def __post_init__(self) -> None:
        if self.efra is not None and not isinstance(self.efra, Efra):
            raise SettingsTypeError(f"efra={self.efra!r} must be an Efra or None")
        if self.trace_bound is not None and not isinstance(self.trace_bound, TraceBound):
            raise SettingsTypeError(
                f"trace_bound={self.trace_bound!r} must be a TraceBound or None")
        if self.efra is not None and self.trace_bound is not None:
            raise SettingsError(
                "efra and trace_bound are both set; choose one bounded-covariance net"
            )
        if self.projection is not None and not isinstance(self.projection, GainProjection):
            raise SettingsTypeError(
                f"projection={self.projection!r} must be a GainProjection or None")
        object.__setattr__(self, "dead_zone", check_range("dead_zone", self.dead_zone, 0.0))
        object.__setattr__(
            self,
            "min_regressor_norm",
            check_range("min_regressor_norm", self.min_regressor_norm, 0.0),
        )
        for name in ("reject_nonfinite", "reject_nonfinite_input"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise SettingsTypeError(f"{name}={getattr(self, name)!r} must be a bool")
            object.__setattr__(self, name, bool(getattr(self, name)))
        for name in ("max_abs_regressor", "max_abs_target"):
            v = check_range(name, getattr(self, name), 0.0, lo_open=True, finite=False)
            object.__setattr__(self, name, v)  # (0, inf]: inf = off

    @property
    def rejects_nonfinite_samples(self) -> bool:
        """Whether a sample with a non-finite φ or y is rejected."""
        return self.reject_nonfinite or self.reject_nonfinite_input

    @property
    def checks_samples(self) -> bool:
        """Whether incoming samples are validated."""
        return (
            self.rejects_nonfinite_samples
            or math.isfinite(self.max_abs_regressor)
            or math.isfinite(self.max_abs_target)
        )

    @classmethod
    def sma_default(
        cls,
        na: int = 5,
        *,
        sign: int = 1,
        dc_gain_min: float = 0.5,
        dc_gain_max: float = 500.0,
        covariance: str = "efra",
    ) -> SafetyNets:
        """All nets on, tuned for the simulated SMA wire (y in mm, u in A, Ts = 0.1 s).

        * bounded covariance, ``covariance="efra"``: EFRA α = 0.5, β = 1e-3, δ = 1e-3: at
          rest, with λ = 0.98, P settles at ``p* ≈ 20`` instead of growing by 1/λ per step;
          ``covariance="trace"``: :class:`TraceBound` with EFRA's normalised gain (α = 0.5)
          and ``tr P`` in [0.05, 30] — ``O(n²)`` instead of ``O(n³)``, the adaptive
          controller's default (:mod:`smampc.adaptive.controller`); the ceiling 30 was
          chosen on the wire's closed loop against other ceilings, EFRA and the plain gain
          (the comparison is in the README);
        * dead zone 0.015 mm ≈ 2–3 σ of the increment noise of a 5 µm, 10-bit potentiometer
          (Δy carries two samples' noise plus ≈ 10 µm quantisation);
        * freeze below ‖φ‖ = 1e-4 (no information in the sample);
        * DC gain sign ``sign`` with ``|gain|`` in [``dc_gain_min``, ``dc_gain_max``] mm/A;
        * reject non-finite samples and regressor/target entries beyond 10 (mm or A per
          sample: the stroke is ≈ 5 mm and the current ≤ 0.85 A).

        Parameters
        ----------
        na : int
            Number of A coefficients (the projection needs it).
        sign : {+1, −1}
            Sign of mm per A (+1: the measured contraction grows with current).
        dc_gain_min, dc_gain_max : float
            ``|DC gain|`` box in mm/A.
        covariance : {"efra", "trace"}
            Which bounded-covariance net.

        Returns
        -------
        SafetyNets
        """
        if covariance not in ("efra", "trace"):
            raise SettingsError(
                f"covariance={covariance!r} is outside the allowed set {{'efra', 'trace'}}"
            )
        return cls(
            efra=Efra(alpha=0.5, beta=1e-3, delta=1e-3) if covariance == "efra" else None,
            trace_bound=(
                TraceBound(t_min=0.05, t_max=30.0, alpha=0.5) if covariance == "trace" else None
            ),
            dead_zone=0.015,
            min_regressor_norm=1e-4,
            projection=GainProjection(
                na=na, sign=sign, dc_gain_min=dc_gain_min, dc_gain_max=dc_gain_max
            ),
            reject_nonfinite=True,
            max_abs_regressor=10.0,
            max_abs_target=10.0,
        )


@dataclass
class RlsCounters:
    """How many updates each net acted on (mutable, owned by an estimator).

    Attributes
    ----------
    updates : int
        Calls to ``update``.
    applied : int
        Updates that changed the state.
    rejected, frozen, dead_zone, projected, unstable : int
        Counts of the matching :class:`RlsFlag` (``projected`` includes proposals that were
        then discarded as unstable; ``applied`` counts only committed updates).
    """

    updates: int = 0
    applied: int = 0
    rejected: int = 0
    frozen: int = 0
    dead_zone: int = 0
    projected: int = 0
    unstable: int = 0

    def record(self, flags: RlsFlag) -> None:
        """Count one update with the given flags.

        Parameters
        ----------
        flags : RlsFlag
            What the update did.
        """
        self.updates += 1
        if flags & RlsFlag.REJECTED:
            self.rejected += 1
        if flags & RlsFlag.FROZEN:
            self.frozen += 1
        if flags & RlsFlag.DEAD_ZONE:
            self.dead_zone += 1
        if flags & RlsFlag.PROJECTED:
            self.projected += 1
        if flags & RlsFlag.UNSTABLE:
            self.unstable += 1
        if not flags & (RlsFlag.REJECTED | RlsFlag.FROZEN | RlsFlag.DEAD_ZONE | RlsFlag.UNSTABLE):
            self.applied += 1

    def reset(self) -> None:
        """Zero all counters."""
        for name in self.__dataclass_fields__:
            setattr(self, name, 0)
