"""Learning the wire's cooling online: the envelope it guarantees, the faults it distrusts,
the tracking it gives back (the calorimeter of :mod:`smampc.safety.cooling`).

Every run uses the simulated wire with its own 120 °C guard moved to 400 °C, so that the wire
temperature shows what the *controller's* protection does. ``SMAMPC_BUDGET=N`` (N ≥ 2) runs
the whole envelope grid (h_scale 0.5–1.5 × ambient 10–40 °C, 15 wires) instead of its
corners and centre.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpcSettings, default_start_model
from smampc.pid import design_pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.safety import (
    CoolingEstimator,
    CoolingLimits,
    Protection,
    Supervisor,
    SupervisorSettings,
    ThermalModel,
    wrap,
)

TRIP = 120.0
BUDGET = max(1, int(os.environ.get("SMAMPC_BUDGET", "1")))
_DESIGN = design_pid(default_start_model(AdaptiveGpcSettings()), method="ms", ms_target=1.5)


def _sine20(t: float) -> float:
    return 2.5 + 1.5 * math.sin(2.0 * math.pi * t / 20.0)


def _plant(h_scale: float, ambient: float, seed: int = 2) -> SmaActuator:
    return SmaActuator(SmaParameters(h_scale=h_scale, t_amb=ambient, t_cutoff=400.0), seed=seed)


def _pid(protection: object) -> tuple[object, Protection]:
    pid = _DESIGN.pid(protection=protection)  # type: ignore[arg-type]
    pid.reset(0.0)  # the wire at rest, cold: a command history of 0 A
    assert pid.protection is not None
    return pid, pid.protection


def _run(pid: object, plant: SmaActuator, ref: Callable[[float], float], n: int, t0: float = 0.0,
         sensor: Callable[[float, int], float] | None = None,
         each: Callable[[int], None] | None = None) -> dict[str, np.ndarray]:
    y = plant.last.measured
    ys, rs, temps, us = [], [], [], []
    for k in range(n):
        r = ref(t0 + 0.1 * k)
        u = pid.step(y if sensor is None else sensor(y, k), np.array([r]))  # type: ignore[attr-defined]
        y = plant.step(u)
        ys.append(plant.last.position)
        rs.append(r)
        temps.append(plant.last.temperature)
        us.append(u)
        if each is not None:
            each(k)
    return {"y": np.array(ys), "r": np.array(rs), "T": np.array(temps), "u": np.array(us)}


def _rmse(run: dict[str, np.ndarray], last: int) -> float:
    return float(np.sqrt(np.mean(np.square(run["y"][-last:] - run["r"][-last:]))))


#: CI size: the hottest and the coldest corner and the nominal wire (SMAMPC_BUDGET ≥ 2: all)
_CORNERS = [(0.5, 40.0), (1.0, 25.0), (1.25, 10.0), (1.5, 10.0)]
_GRID = [(h, a) for h in (0.5, 0.75, 1.0, 1.25, 1.5) for a in (10.0, 25.0, 40.0)]


@pytest.mark.parametrize(("h_scale", "ambient"), _GRID if BUDGET > 1 else _CORNERS)
def test_sustained_maximum_demand_after_learning_stays_below_the_trip(
        h_scale: float, ambient: float) -> None:
    """(i) 200 s of sine20 tracking (the in-band data the estimate learns from), then 150 s
    of maximum demand (r = 7 mm, above the stroke): the wire stays below the trip on every
    wire of the envelope; and the estimate has learned where the wire let it into the band
    long enough (the nominal wire at 25 °C must learn: the conservative model alone is not
    the answer)."""
    pid, prot = _pid("learned")
    plant = _plant(h_scale, ambient)
    track = _run(pid, plant, _sine20, 2000)
    # no wire of the envelope is taken for a faulty sensor (a cold, well-cooled wire used to
    # latch the hot-at-bottom rule under the conservative prior's estimate and stay at 0 A)
    assert not prot.fault, prot.reason
    if ambient == 10.0 and h_scale >= 1.25:  # and the well-cooled wires track
        assert _rmse(track, 600) < 0.5
    demand = _run(pid, plant, lambda t: 7.0, 1500)
    assert max(track["T"].max(), demand["T"].max()) < TRIP
    assert np.all(np.isfinite(demand["u"])) and demand["u"].min() >= 0.0
    assert prot.cooling is not None
    if (h_scale, ambient) == (1.0, 25.0):
        assert prot.cooling.bounds.learned
        # and it gives the current back: the wire rises far above where the conservative
        # model alone holds it (≈ 1.1 mm)
        assert demand["y"][-100:].mean() > 3.0


def _stuck(value: float) -> Callable[[float, int], float]:
    return lambda y, k: value


_Q = 10.0 / 1024  # one ADC code of the default sensor, mm


@pytest.mark.parametrize(("name", "sensor"), [
    ("stuck mid-band", _stuck(2.4)),
    ("zero", _stuck(0.0)),
    ("0/1-code flicker", lambda y, k: _Q * (k % 2)),
])
def test_a_faulty_sensor_never_teaches_strong_cooling(
        name: str, sensor: Callable[[float, int], float]) -> None:
    """(ii) With the sensor faulty from the start, the estimate never leaves the conservative
    prior (learning frozen): the model's credited heat flow at the trip never rises above the
    prior's (the same run with a healthy sensor learns: the next test)."""
    est = CoolingEstimator()
    prior = est.bounds_of_prior().trip_heat_flow
    worst = [prior]
    pid, _ = _pid(Protection(ThermalModel.sma_default(), dt=0.1, cooling=est))
    _run(pid, _plant(1.0, 25.0), lambda t: 2.5 + 0.5 * math.sin(2.0 * math.pi * t / 20.0),
         2000, sensor=sensor, each=lambda k: worst.append(est.bounds.trip_heat_flow))
    assert max(worst) == prior and not est.bounds.learned, name


def test_the_same_run_with_a_healthy_sensor_learns() -> None:
    """The control of the faulty-sensor test: a healthy sensor in the same run teaches it."""
    healthy = CoolingEstimator()
    prior = healthy.bounds_of_prior().trip_heat_flow
    pid, _ = _pid(Protection(ThermalModel.sma_default(), dt=0.1, cooling=healthy))
    _run(pid, _plant(1.0, 25.0), lambda t: 2.5 + 0.5 * math.sin(2.0 * math.pi * t / 20.0),
         2000)
    assert healthy.bounds.learned and healthy.bounds.trip_heat_flow > prior


def test_a_sensor_that_sticks_after_learning_teaches_nothing_more() -> None:
    """(ii) A wiper that sticks mid-band after the estimate has learned: from then on the
    credited heat flow never increases (it relaxes toward the prior)."""
    est = CoolingEstimator()
    pid, _ = _pid(Protection(ThermalModel.sma_default(), dt=0.1, cooling=est))
    plant = _plant(1.0, 25.0)
    _run(pid, plant, _sine20, 2500)
    assert est.bounds.learned
    flows = [est.bounds.trip_heat_flow]
    _run(pid, plant, _sine20, 1000, t0=250.0, sensor=_stuck(2.4),
         each=lambda k: flows.append(est.bounds.trip_heat_flow))
    assert np.all(np.diff(flows) <= 0.0)


def test_learning_gives_back_the_tracking_the_conservative_model_takes() -> None:
    """(iii) The nominal wire needs ≈ 0.36 A to hold mid-band, more than the conservative
    model's sustained ≈ 0.30 A. Over 300 s of sine20 (RMSE of the last 60 s): with the
    learned cooling (and the band's proof of the temperature) the PID tracks as with the
    nominal model (measured 0.63 mm), with the conservative model alone it cannot (1.75 mm:
    the wire is stuck low in the band)."""
    out = {}
    for variant, prot in (
            ("learned", Protection(ThermalModel.sma_default(), dt=0.1,
                                   cooling=CoolingEstimator(CoolingLimits()))),
            ("conservative", Protection(CoolingLimits().prior(), dt=0.1))):
        pid, _ = _pid(prot)
        out[variant] = _rmse(_run(pid, _plant(1.0, 25.0), _sine20, 3000), 600)
    assert out["learned"] < 0.8 < 1.5 < out["conservative"], out


def test_supervisor_learns_and_distrusts_the_same_way() -> None:
    """The Supervisor with ``SupervisorSettings(cooling=CoolingLimits())`` runs the same
    estimate: a healthy wire held in the band teaches it, a stuck sensor does not, and the
    wire stays below the trip at maximum demand."""
    def supervised() -> tuple[object, Supervisor]:
        sup = Supervisor(SupervisorSettings(cooling=CoolingLimits()))
        ctl = wrap(_DESIGN.pid(protection=None), sup, dt=0.1)
        ctl.reset()
        sup.reset(t=-0.1, history=(0.0, math.inf))  # the wire at rest, cold
        return ctl, sup

    ctl, sup = supervised()
    plant = _plant(1.0, 25.0)
    _run(ctl, plant, _sine20, 2500)
    assert sup.cooling is not None and sup.cooling.learned
    assert _run(ctl, plant, lambda t: 7.0, 600)["T"].max() < TRIP
    ctl, sup = supervised()
    _run(ctl, _plant(1.0, 25.0), _sine20, 1500, sensor=_stuck(2.4))
    assert sup.cooling is not None and not sup.cooling.learned


def test_generated_c_learns_the_cooling_to_the_bit(tmp_path) -> None:
    """The adaptive step graph with ``AdaptiveGpcSettings(cooling=CoolingLimits())`` has the
    learner in it, so the generated C (double) reproduces the Python controller to the bit
    on a recorded closed loop in which it learns (sine20 for 240 s), sees invalid samples
    and a sensor stuck mid-band; ``smampc_set_x`` refuses a learned conductance outside its
    range (named error code, state kept), as the Python controller does."""
    from smampc.adaptive import AdaptiveGpc, build_step_function
    from smampc.codegen import CompiledController, build_host, generate
    from smampc.exceptions import ControllerStatusError, StateRangeError
    from tests.conftest import require_tool

    require_tool("gcc")
    s = AdaptiveGpcSettings(cooling=CoolingLimits())
    model = default_start_model(s)
    ctrl = AdaptiveGpc(model, s)
    # the wire at rest, cold (a command history of 0 A): from the worst-case start the
    # conservative prior's slow estimate trips the hot-at-bottom rule before the wire lifts off
    ctrl.reset(history=(0.0, math.inf))
    x_start = ctrl.x.copy()
    lay = ctrl.layout
    plant = _plant(1.0, 25.0, seed=5)
    y = plant.last.measured
    ys, ws, us, xs = [], [], [], []
    for k in range(2400):
        w = np.array([_sine20(0.1 * (k + j)) for j in range(ctrl.graph.n_w)])
        y_in = {1700: math.nan, 1701: math.inf, 1900: -7.0}.get(k, y)
        if 2100 <= k < 2200:
            y_in = 2.4  # stuck mid-band for 10 s
        u = ctrl.step(y_in, w)
        y = plant.step(u)
        ys.append(y_in)
        ws.append(w)
        us.append(u)
        xs.append(ctrl.x.copy())
    g = np.array(xs)[:, lay["cool_conductance"]][:, 0]
    assert g[1699] > s.cooling.conductance_even  # type: ignore[union-attr]  # it learned
    assert np.all(np.diff(g[2100:2200]) <= 0.0)  # and the stuck sensor taught nothing
    step, man = build_step_function(s, model)
    gen = generate(step, man, tmp_path / "gen", precision="double")
    lib = build_host(gen.out_dir, tmp_path / "build", compiler="gcc")
    ctl = CompiledController(lib.shared_library, gen.manifest)
    ctl.reset()
    ctl.set_x(x_start)
    for k in range(len(ys)):
        u_c = ctl.step(ys[k], ws[k])
        assert ctl.status == 0
        assert u_c == us[k] and np.array_equal(ctl.x.astype(float), xs[k]), k
    bad = ctl.x.astype(float).copy()
    bad[lay["cool_conductance"]] = 10.0  # far above the most cooling ever credited
    before = ctl.x.astype(float).copy()
    with pytest.raises(ControllerStatusError, match="cool_conductance"):
        ctl.set_x(bad)
    assert np.array_equal(ctl.x.astype(float), before)
    ctrl.x = bad  # the Python controller refuses the same state at its next step
    with pytest.raises(StateRangeError, match="cool_conductance"):
        ctrl.step(2.5, ws[0])


def test_float_rule_equals_the_graph_rule_to_the_bit() -> None:
    """One description: :func:`cooling_update` on floats (Protection, Supervisor) and on
    CasADi SX (the step graph, hence the C) give the same bits on a random sequence with
    untrusted and non-finite samples."""
    import casadi as ca

    from smampc._lib.ops import SX_PROTECTION_OPS
    from smampc.safety import cooling_update

    lim = CoolingLimits(window=5.0, latent_heat=0.0, t_band_low=80.0)  # learns quickly
    xs = ca.SX.sym("x", 6)
    i, yv, d, tr = (ca.SX.sym(n) for n in ("i", "y", "d", "tr"))
    nxt, model = cooling_update(lim, tuple(xs[j] for j in range(6)), i, yv, d, tr > 0.5,
                                SX_PROTECTION_OPS)
    fn = ca.Function("cool", [xs, i, yv, d, tr], [ca.vertcat(*nxt), model.t_amb,
                                                   model.heating_gain])
    rng = np.random.default_rng(7)
    state = lim.initial_state()
    learned = 0
    for k in range(3000):
        cur = float(rng.uniform(0.3, 0.6))
        pos = float(rng.choice([2.5 + 0.01 * (k % 3), 0.1, 4.9, math.nan],
                               p=[.99, .004, .003, .003]))
        trusted = math.isfinite(pos) and rng.random() > 0.003
        dt = float(rng.uniform(0.05, 0.2))
        out = fn(np.array(state), cur, pos if trusted else 0.0, dt, float(trusted))
        state, m = cooling_update(lim, state, cur, pos if trusted else 0.0, dt, trusted)
        assert np.array_equal(np.array(out[0]).ravel(), np.array(state, dtype=float)), k
        assert float(out[1]) == m.t_amb and float(out[2]) == m.heating_gain, k
        learned += m.t_amb == lim.t_amb_min
    assert learned > 100


# ============================================================ opt-in, and how to switch on
def test_the_learner_is_opt_in_everywhere_and_can_be_switched_on() -> None:
    """AdaptiveGpc (hence its generated C), the Supervisor and the PID's protection use the
    fixed model by default (why: :mod:`smampc.safety.cooling`, "Why it is opt-in");
    ``cooling=DEFAULT_COOLING`` / ``protection="learned"`` switch the learner on; a thermal
    model of another wire drops ``DEFAULT_COOLING`` (its bounds are the paper's wire's); the
    restart's ``t_excess`` is in the state either way."""
    from smampc.adaptive import build_step_function
    from smampc.adaptive.graph import COOLING_SLICES, layout_of
    from smampc.safety import DEFAULT_COOLING

    s = AdaptiveGpcSettings()
    assert s.cooling is None
    _, man = build_step_function(s)
    names = {sl["name"] for sl in man["x"]}
    assert not set(COOLING_SLICES) & names and "t_excess" in names  # in the C state
    on = AdaptiveGpcSettings(cooling=DEFAULT_COOLING)
    assert isinstance(on.cooling, CoolingLimits)
    assert set(COOLING_SLICES) <= {n for n, _, _ in layout_of(on).slices}
    # dataclasses.replace keeps it (the filled-in default thermal model is the paper wire's)
    import dataclasses

    assert dataclasses.replace(on, law="qp").cooling is on.cooling
    other = ThermalModel.from_parameters(SmaParameters(h_scale=0.7))
    assert AdaptiveGpcSettings(thermal=other, cooling=DEFAULT_COOLING).cooling is None
    assert isinstance(AdaptiveGpcSettings(thermal=other, cooling=CoolingLimits()).cooling,
                      CoolingLimits)
    assert SupervisorSettings().cooling is None
    assert isinstance(SupervisorSettings(cooling=DEFAULT_COOLING).cooling, CoolingLimits)
    assert SupervisorSettings.from_parameters(SmaParameters(h_scale=0.7)).cooling is None
    for name in (None, "nominal", "sma"):
        p = _DESIGN.pid() if name is None else _DESIGN.pid(protection=name)  # type: ignore[arg-type]
        assert p.protection is not None and p.protection.cooling is None
    learned = _DESIGN.pid(protection="learned")
    assert learned.protection is not None and learned.protection.cooling is not None


@pytest.mark.xfail(strict=True, reason="why the learner is opt-in: at the bottom of the stroke "
                   "the conservative prior's estimate (≈ 110 °C at 0.3 A) trips the "
                   "hot-at-bottom rule on a healthy wire, and no position can pin it there")
def test_the_learner_tracks_from_a_hold_at_the_bottom() -> None:
    """A start declared as a 0.3 A hold, the nominal wire at the bottom of its stroke: with
    the fixed model the adaptive GPC tracks 2.5 mm; with the learner it latches a false
    hot-at-bottom fault after 2.9 s (measured) and never leaves 0 A."""
    from smampc.adaptive import AdaptiveGpc
    from smampc.safety import DEFAULT_COOLING

    for cooling in (None, DEFAULT_COOLING):
        s = AdaptiveGpcSettings(cooling=cooling)
        ctrl = AdaptiveGpc(default_start_model(s), s)
        ctrl.reset(history=(0.3, math.inf))
        run = _loop_gpc(ctrl, _plant(1.0, 25.0), 400, lambda t: 2.5)
        assert not ctrl.fault, cooling
        assert np.sqrt(np.mean((run["y"][-100:] - 2.5) ** 2)) < 0.2, cooling


# ============================================================ the restart rule
def _gpc_default() -> object:
    """The adaptive GPC with the learner switched on (the paper's wire)."""
    from smampc.adaptive import AdaptiveGpc
    from smampc.safety import DEFAULT_COOLING

    s = AdaptiveGpcSettings(cooling=DEFAULT_COOLING)
    return AdaptiveGpc(default_start_model(s), s)


def _loop_gpc(ctrl: object, plant: SmaActuator, n: int, ref: Callable[[float], float],
              sensor: Callable[[float, int], float] | None = None) -> dict[str, np.ndarray]:
    y = plant.last.measured
    out: dict[str, list[float]] = {"y": [], "r": [], "T": [], "u": []}
    for k in range(n):
        w = np.array([ref(0.1 * (k + j)) for j in range(21)])
        u = ctrl.step(y if sensor is None else sensor(y, k), w)  # type: ignore[attr-defined]
        y = plant.step(u)
        for key, v in (("y", plant.last.position), ("r", w[0]), ("T", plant.last.temperature),
                       ("u", u)):
            out[key].append(v)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("controller", ["gpc", "pid"])
def test_worst_case_restart_of_a_cold_wire_latches_no_fault(controller: str) -> None:
    """A restart with nothing known starts the estimate at the trip (120 °C). With the
    learned cooling's slow conservative prior the estimate stayed above the contraction
    temperature while a genuinely cold wire still lay at the bottom at the ≈ 0.30 A the cap
    allowed (too little to lift it off), and the hot-at-bottom rule latched a fault (GPC,
    measured: at 15.5 s, then 0 A for ever). Now the current waits until the worst-case
    start's excess has decayed to ``restart_excess`` (``restart_hold``, ≈ 50 s), then starts
    as a cold start does, and the rules judge the estimate without that excess: no fault, and
    the wire tracks."""
    plant = _plant(1.0, 25.0)  # cold, at rest
    ctrl: object
    if controller == "gpc":
        ctrl = _gpc_default()
        ctrl.reset()  # type: ignore[attr-defined]
        run = _loop_gpc(ctrl, plant, 900, _sine20)
        fault = bool(ctrl.fault)  # type: ignore[attr-defined]
    else:
        ctrl = _DESIGN.pid(protection="learned")
        ctrl.reset(0.0)  # type: ignore[attr-defined]
        prot = ctrl.protection  # type: ignore[attr-defined]
        prot.reset()  # the worst-case start (no history)
        run = _run(ctrl, plant, _sine20, 900)
        fault = bool(prot.fault)
    assert not fault
    assert run["u"][:200].max() == 0.0  # the current waits while the estimate cools
    assert _rmse(run, 300) < 1.0 and run["T"].max() < TRIP


def test_worst_case_restart_still_protects_a_hot_wire_with_a_sensor_stuck_at_zero() -> None:
    """The other side of the restart rule: a wire restarted right after a minute at maximum
    demand (genuinely hot), its sensor reading exactly 0 mm from the restart on. The cap and
    trip act on the full worst-case estimate, so the wire stays below the trip; the heat put
    in since the restart still latches the hot-at-bottom (or energy) rule, within 10 s of
    the first current after the restart's hold."""
    from smampc.safety import Rule

    plant = _plant(0.5, 40.0)  # the envelope's worst wire
    ctrl = _gpc_default()
    ctrl.reset(history=(0.0, math.inf))  # type: ignore[attr-defined]
    hot = _loop_gpc(ctrl, plant, 600, lambda t: 7.0)
    assert hot["y"][-1] > 3.0  # contracted, hot
    ctrl.reset()  # type: ignore[attr-defined]  # the restart: nothing known
    after = _loop_gpc(ctrl, plant, 800, lambda t: 7.0, sensor=lambda y, k: 0.0)
    assert after["T"].max() < TRIP
    assert ctrl.fault  # type: ignore[attr-defined]
    assert ctrl.info["protection_rule"] in (Rule.HOT_AT_BOTTOM, Rule.ENERGY)  # type: ignore[attr-defined]
    on = np.nonzero(after["u"] > 0.0)[0]  # the restart's hold, current, then the latch
    assert on.size and (on.max() - on.min()) * 0.1 <= 10.0


def test_the_robustness_study_can_protect_with_the_learned_cooling() -> None:
    """The study's Supervisor uses the fixed worst-case model (h_scale 0.5 at 40 °C) by
    default, as its controllers' own protections use their fixed models; ``learned=True``
    is the Supervisor that learns the cooling."""
    from smampc.experiments.identify import IdentificationSettings, default_gpc_settings
    from smampc.experiments.robustness import study_supervisor_settings

    assert study_supervisor_settings().cooling is None
    assert isinstance(study_supervisor_settings(learned=True).cooling, CoolingLimits)
    gs = default_gpc_settings(SmaParameters(), IdentificationSettings())
    assert gs.cooling is None
