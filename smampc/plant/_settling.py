"""The constant current that settles the wire at a position (the hold state of the experiments)."""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_int, check_range
from smampc.exceptions import SettingsError
from smampc.plant._actuator import SmaActuator
from smampc.plant._parameters import SmaParameters

__all__ = ["settle_current"]


def settle_current(
    params: SmaParameters, position: float, *, settle_time: float = 50.0, iterations: int = 15
) -> tuple[float, NDArray[np.float64]]:
    """The constant current that settles the wire at ``position`` from its reset state.

    Bisection on ``[0, i_max]`` of the true (noise-free) contraction after ``settle_time`` at
    a constant current, starting from ``params``' reset state (ambient, martensite: the
    heating branch). The contraction is non-decreasing in the current on that path. The
    bisection of a given ``(params, position, settle_time, iterations)`` is computed once per
    process (cached).

    Parameters
    ----------
    params : SmaParameters
        The rig.
    position : float
        Target contraction, mm, in (0, 10].
    settle_time : float
        Time at the constant current, s, in (0, 3600].
    iterations : int
        Bisection steps, 1 … 60 (15: ≈ 3e-5 A, ≈ 3 µm on the heating branch).

    Returns
    -------
    current : float
        The settling current, A.
    state : ndarray, shape (2,)
        ``[T (°C), ξ]`` after ``settle_time`` at that current.

    Raises
    ------
    SettingsError
        If an argument is outside its range, or ``position`` cannot be reached within
        ``[0, i_max]`` (the message gives the contraction ``i_max`` settles at).
    """
    position = check_range("position", position, 0.0, 10.0, lo_open=True)
    iterations = check_int("iterations", iterations, 1, 60)
    n = max(1, round(check_range("settle_time", settle_time, 0.0, 3600.0, lo_open=True)
                     / params.dt))
    current = _bisect_settling_current(params, position, n, iterations)
    tr = SmaActuator(params, seed=0).simulate(np.full(n, current))
    return current, np.array([tr.temperature[-1], tr.martensite[-1]])


@functools.lru_cache(maxsize=32)
def _bisect_settling_current(params: SmaParameters, position: float, n: int,
                             iterations: int) -> float:
    """Bisection of the current whose ``n``-sample settled contraction is ``position`` (A)."""
    plant = SmaActuator(params, seed=0)

    def settled_position(current: float) -> float:
        plant.reset()
        return float(plant.simulate(np.full(n, current)).position[-1])

    lo, hi = 0.0, params.i_max
    x_hi = settled_position(hi)
    if x_hi < position:
        raise SettingsError(
            f"position={position:g} mm is outside the reachable range: {params.i_max:g} A "
            f"settles the wire at {x_hi:.3g} mm"
        )
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if settled_position(mid) < position:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
