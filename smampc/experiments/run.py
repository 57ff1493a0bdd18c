"""One run of the suite: an experiment with a controller from the common initial state."""

from __future__ import annotations

from smampc._lib.validation import check_int
from smampc.exceptions import SettingsError
from smampc.experiments.controllers import make_controller
from smampc.experiments.identify import IdentifiedRig, _at_state, identify_rig
from smampc.experiments.specs import EXPERIMENTS
from smampc.metrics import compute_metrics
from smampc.plant import SmaActuator, SmaParameters
from smampc.sim import SimResult, simulate_closed_loop

__all__ = ["run_experiment"]


def run_experiment(
    experiment: str,
    controller_name: str,
    params: SmaParameters | None = None,
    *,
    seed: int = 0,
    rig: IdentifiedRig | None = None,
    quick: bool = False,
    progress: bool = False,
    quick_pmpc: bool = False,
) -> tuple[SimResult, dict[str, float]]:
    """Run one experiment with one controller from the common initial state.

    Parameters
    ----------
    experiment : str
        Key of :data:`EXPERIMENTS`.
    controller_name : {"gpc", "cgpc", "pid", "pmpc"}
    params : SmaParameters, optional
        The rig (default ``rig.params`` or ``SmaParameters()``).
    seed : int
        Sensor-noise seed of the run (the identification, if run here, uses it too).
    rig : IdentifiedRig, optional
        Reuse an identification (default: :func:`identify_rig` on ``params``).
    quick : bool
        Shortened run.
    progress : bool
        Progress bar on stderr.
    quick_pmpc : bool
        ``pmpc`` with its quick tuning
        (:data:`~smampc.experiments.controllers.QUICK_PMPC`, ``smampc reproduce --quick``).

    Returns
    -------
    result : SimResult
        With metadata ``experiment``, ``controller_name``, ``seed``, ``hold_current``.
    metrics : dict[str, float]
        :func:`smampc.metrics.compute_metrics` over the experiment's window.
    """
    if experiment not in EXPERIMENTS:
        raise SettingsError(f"experiment={experiment!r} is not one of {tuple(EXPERIMENTS)}")
    spec = EXPERIMENTS[experiment]
    seed = check_int("seed", seed, 0)
    if rig is None:
        rig = identify_rig(params, seed=seed)
    p = rig.params if params is None else params
    ctrl = make_controller(controller_name, rig, p, quick=quick_pmpc)
    plant = SmaActuator(_at_state(p, rig.initial_state), seed=seed)
    result = simulate_closed_loop(
        ctrl, plant, spec.reference, duration=spec.run_duration(quick), progress=progress,
        experiment=experiment, controller_name=controller_name, seed=seed,
        hold_current=rig.hold_current, quick=quick,
    )
    return result, compute_metrics(result, window=spec.window)
