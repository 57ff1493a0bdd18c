"""GPC design: model sizes and tuning, validated once (:class:`GpcSettings`)."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smampc._lib.validation import check_int, check_range
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.gpc.prediction import check_t_filter
from smampc.model import Carima, check_structure

__all__ = ["N2_MAX", "NU_MAX", "GpcSettings", "design_keywords"]

#: Largest prediction horizon ``n2`` accepted (see :class:`GpcSettings` for the build times).
N2_MAX = 100
#: Largest control horizon ``nu`` accepted (see :class:`GpcSettings` for the build times).
NU_MAX = 15


def _check_horizon(name: str, value: object, lo: int, hi: int, cap: int) -> int:
    """``check_int(name, value, lo, hi)``; a value above ``cap`` also says why ``cap`` exists."""
    try:
        return check_int(name, value, lo, hi)
    except ValueError as exc:
        if hi == cap and isinstance(value, (int, np.integer)) and value > cap:
            raise SettingsError(
                f"{exc} ({name} is capped at {cap}: the symbolic build time grows roughly "
                "as n2·nu², see GpcSettings)"
            ) from None
        raise


@dataclass(frozen=True)
class GpcSettings:
    """Validated GPC tuning and model sizes (frozen): one GPC design.

    Parameters
    ----------
    na : int
        Number of A coefficients after the leading 1 (≥ 0).
    nb : int
        Number of B coefficients (≥ 1).
    delay : int
        Extra dead time d ≥ 0 (total input delay d + 1 samples).
    n1, n2 : int
        First and last cost rows, ``1 ≤ n1 ≤ n2 ≤ N2_MAX = 100`` (the paper: N1 = 4, N2 = 20).
    nu : int
        Control horizon, ``1 ≤ nu ≤ min(n2 − n1 + 1, NU_MAX = 15)`` (the paper: Nu = 7).
    move_weight : float
        GPC's λ ≥ 0 of eq. 41 (the paper: 0.25). With λ = 0, G must have full column rank,
        which requires at least ``nu ≤ n2 − d``.
    t_filter : tuple of float
        Monic, stable T polynomial in ascending powers of q⁻¹; ``(1.0,)`` (no filter) by default.

    Raises
    ------
    SettingsError
        If a value is outside its range (the message names it), or ``move_weight = 0`` with
        ``nu > n2 − delay``.

    Notes
    -----
    The horizons are capped because the graph is built symbolically (the Householder QR of
    ``[G; √λ I]`` unrolled, then Jacobians): the build time grows roughly as ``n2·nu²``.
    The caps ``N2_MAX = 100`` and ``NU_MAX = 15`` keep every accepted build short
    (n2 = 100 is 10 s of preview at the rig's Ts = 0.1 s, five times the paper's N2); the
    measured build times are in the README.
    """

    na: int
    nb: int
    delay: int
    n1: int
    n2: int
    nu: int
    move_weight: float
    t_filter: tuple[float, ...] = field(default=(1.0,))

    def __post_init__(self) -> None:
        set_ = functools.partial(object.__setattr__, self)
        set_("na", check_int("na", self.na, 0))
        set_("nb", check_int("nb", self.nb, 1))
        set_("delay", check_int("delay", self.delay, 0))
        set_("n1", check_int("n1", self.n1, 1, N2_MAX))
        set_("n2", _check_horizon("n2", self.n2, self.n1, N2_MAX, N2_MAX))
        rows = self.n2 - self.n1 + 1
        set_("nu", _check_horizon("nu", self.nu, 1, min(rows, NU_MAX), NU_MAX))
        set_("move_weight", check_range("move_weight", self.move_weight, 0.0))
        set_("t_filter", check_t_filter(self.t_filter))
        if self.move_weight == 0.0 and self.nu > self.n2 - self.delay:
            raise SettingsError(
                f"move_weight=0 with nu={self.nu} > n2 - delay={self.n2 - self.delay}: the last "
                "columns of G are zero, so GᵀG is singular; use move_weight > 0 or a smaller nu"
            )

    @property
    def rows(self) -> int:
        """Number of cost rows ``n2 − n1 + 1`` (length of w and f)."""
        return self.n2 - self.n1 + 1

    @property
    def nt(self) -> int:
        """Degree of the T polynomial (0 when there is no filter)."""
        return len(self.t_filter) - 1

    @property
    def n_y_past(self) -> int:
        """Values of ``y_past`` needed: ``max(na + 1, nt)``."""
        return max(self.na + 1, self.nt)

    @property
    def n_du_past(self) -> int:
        """Values of ``du_past`` needed: ``max(nb + d − 1, nt)``."""
        return max(self.nb + self.delay - 1, self.nt)

    @property
    def n_f(self) -> int:
        """Number of coefficients of each ``F_j``: ``max(na + 1, nt)``."""
        return max(self.na + 1, self.nt)


def design_keywords(model: Carima, settings: GpcSettings) -> dict[str, Any]:
    """The constructor keywords of a GPC design given as one :class:`GpcSettings`.

    Shared by ``Gpc.from_settings`` and ``ConstrainedGpc.from_settings``.

    Parameters
    ----------
    model : Carima
        The prediction model; its ``(na, nb, delay)`` must be the design's.
    settings : GpcSettings
        The design.

    Returns
    -------
    dict
        ``n1``, ``n2``, ``nu``, ``move_weight`` and ``t_filter``.

    Raises
    ------
    SettingsTypeError
        If ``settings`` is not a :class:`GpcSettings`.
    SettingsError
        If the model's structure differs from the design's.
    """
    if not isinstance(settings, GpcSettings):
        raise SettingsTypeError(f"settings must be a GpcSettings, got {type(settings).__name__}")
    s = settings
    check_structure("model", model, na=s.na, nb=s.nb, delay=s.delay,
                    wanted="the settings ask for")
    return {"n1": s.n1, "n2": s.n2, "nu": s.nu, "move_weight": s.move_weight,
            "t_filter": s.t_filter}
