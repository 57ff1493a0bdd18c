"""The experiments of the suite (paper section 4, Figs. 3–9) and their common start.

Common initial state
--------------------
Every run starts from the same wire state: settled (100 s) at the *hold current* that keeps the
wire at ``hold_position`` = :data:`HOLD_POSITION` = 2.5 mm on the heating branch, reached from
ambient (martensite). The state ``(T, ξ)`` is put into the plant's
``initial_temperature``/``initial_martensite``, so ``reset()`` returns to it. The controllers
start bumplessly at the hold current (:class:`~smampc.experiments.StartFromHold`).

Experiments (:data:`EXPERIMENTS`) against the paper's figures
-------------------------------------------------------------
The paper gives no amplitudes; its wire strokes ≈ 5 mm. All references live inside the band
where this wire has gain in both directions (≈ 0.4 … 4.6 mm) and start at the hold position:

``pulse`` (Figs. 3–4)
    2.5 mm → 4.0 mm at t = 2 s for 15 s, back to 2.5 mm (a heating and a cooling move; the
    control signal is plotted as in Fig. 4); 40 s; metrics from t = 2 s.
``step`` (Figs. 5–6)
    2.5 mm → 4.0 mm at t = 2 s; 30 s; metrics from the step time.
``sine20`` (Fig. 7)
    2.5 ± 1.5 mm, period 20 s, three periods; metrics after the first period.
``sine80`` (Figs. 8–9)
    2.5 ± 1.5 mm, period 80 s, two periods (the input–output plot of Fig. 9 is the second
    cycle); metrics after the first period.

±1.5 mm (1.0 … 4.0 mm) rather than ±2 mm keeps the bottom of the sine above the slow end of
the cooling branch (near Mf the wire cools at a few K/s only), where no controller has
authority. ``quick=True`` shortens every run (for tests).
"""

from __future__ import annotations

from dataclasses import dataclass

from smampc._lib.validation import check_range
from smampc.exceptions import SettingsTypeError
from smampc.sim import Pulse, Reference, Sine, Step

__all__ = ["EXPERIMENTS", "HOLD_POSITION", "ExperimentSpec"]


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment of the suite.

    Attributes
    ----------
    name : str
        Key in :data:`EXPERIMENTS`.
    reference : Reference
        ``r(t)`` in mm (:mod:`smampc.sim`).
    duration : float
        Run length, s.
    quick_duration : float
        Run length with ``quick=True``, s.
    figure : str
        The paper's figure(s) it mirrors.
    description : str
        One line for the report.
    """

    name: str
    reference: Reference
    duration: float
    quick_duration: float
    figure: str
    description: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration",
                           check_range("duration", self.duration, 0.0, 1e5, lo_open=True))
        object.__setattr__(self, "quick_duration",
                           check_range("quick_duration", self.quick_duration, 0.0,
                                       self.duration, lo_open=True))
        if not isinstance(self.reference, Reference):
            raise SettingsTypeError(f"reference={self.reference!r} must be a smampc.sim.Reference")

    @property
    def window(self) -> tuple[float, float]:
        """Metric window ``(t0, t1)``, s (the reference's: sines after the first period)."""
        return self.reference.window()

    def run_duration(self, quick: bool) -> float:
        """Duration of a run.

        Parameters
        ----------
        quick : bool
            The shortened run.

        Returns
        -------
        float
            ``quick_duration`` if ``quick`` else ``duration``, s.
        """
        return self.quick_duration if quick else self.duration

    @property
    def is_sine(self) -> bool:
        """Whether the experiment has a tracking bound (the sines)."""
        return isinstance(self.reference, Sine)


#: Hold position (mm) every experiment starts from (see the module docstring).
HOLD_POSITION = 2.5

EXPERIMENTS: dict[str, ExperimentSpec] = {
    "pulse": ExperimentSpec(
        "pulse", Pulse(amplitude=1.5, start=2.0, width=15.0, base=HOLD_POSITION), 40.0, 25.0,
        "Figs. 3-4", "pulse 2.5 -> 4.0 -> 2.5 mm (15 s wide)",
    ),
    "step": ExperimentSpec(
        "step", Step(final=4.0, time=2.0, initial=HOLD_POSITION), 30.0, 15.0,
        "Figs. 5-6", "step 2.5 -> 4.0 mm at t = 2 s",
    ),
    "sine20": ExperimentSpec(
        "sine20", Sine(period=20.0, amplitude=1.5, offset=HOLD_POSITION), 60.0, 40.0,
        "Fig. 7", "sine 2.5 +/- 1.5 mm, period 20 s",
    ),
    "sine80": ExperimentSpec(
        "sine80", Sine(period=80.0, amplitude=1.5, offset=HOLD_POSITION), 160.0, 100.0,
        "Figs. 8-9", "sine 2.5 +/- 1.5 mm, period 80 s",
    ),
}

