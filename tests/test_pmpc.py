"""The physics-model predictive controller: its QP, its law against IPOPT, its safety rules
and a closed loop on the simulated wire."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from smampc.plant import SmaActuator
from smampc.pmpc import PhysicsMpc, PhysicsMpcSettings, box_qp
from smampc.sim import Step, simulate_closed_loop

SMALL = PhysicsMpcSettings(horizon=20, candidate_lengths=(1, 2, 3, 6, 10, 15), compiled=False)


# ---------------------------------------------------------------------------- box QP
def test_box_qp_equals_bvls_on_random_problems(rng):
    for _ in range(100):
        n = int(rng.integers(1, 30))
        m = n + int(rng.integers(0, 15))
        a = rng.normal(size=(m, n))
        b = 3.0 * rng.normal(size=m)
        lo = -rng.uniform(0.0, 1.0, n)
        hi = rng.uniform(0.0, 1.0, n)
        res = box_qp(a.T @ a + 1e-10 * np.eye(n), -a.T @ b, lo, hi)
        ref = lsq_linear(a, b, bounds=(lo, hi), method="bvls", tol=1e-14)
        assert res.converged
        assert np.all(res.d >= lo) and np.all(res.d <= hi)
        c, c_ref = np.sum((a @ res.d - b) ** 2), np.sum((a @ ref.x - b) ** 2)
        assert c <= c_ref + 1e-9 * max(1.0, c_ref)


def test_box_qp_iteration_cap_returns_a_feasible_point(rng):
    n = 20
    a = rng.normal(size=(30, n))
    b = 10.0 * rng.normal(size=30)
    res = box_qp(a.T @ a, -a.T @ b, -0.1 * np.ones(n), 0.1 * np.ones(n), max_iter=2)
    assert not res.converged
    assert np.all(np.abs(res.d) <= 0.1)
    with pytest.raises(ValueError, match="lo ≤ hi"):
        box_qp(np.eye(2), np.zeros(2), np.ones(2), np.zeros(2))


def _graph_qp(graphs, h: np.ndarray, g: np.ndarray, u: np.ndarray,
              damping: float) -> tuple[np.ndarray, int, bool]:
    """The controller's QP loop (qp_init, then qp_iter until done): (d, LDLᵀ count, done)."""
    hd, lo, hi, d, act, scale, done = graphs.qp_init(h, g, u, damping)
    count = 1
    for _ in range(graphs.qp_cap):
        if float(done) > 0.5:
            break
        d, act, done = graphs.qp_iter(hd, g, lo, hi, d, act, scale)
        count += 1
    return np.asarray(d, dtype=float).ravel(), count, float(done) > 0.5


def test_graph_qp_start_fixes_the_clipped_bounds_at_once(held, rng):
    """The QP of the controller's graphs equals the reference active-set solver (the same
    primal method from the projection of 0, one LDLᵀ per iteration) on the Gauss–Newton
    steps of a closed loop; where the equality-constrained step clips k bounds that are the
    solution's, it needs two factorisations (the start fixes all k at once, the next one
    confirms) where the primal method needs k + 1."""
    params, i0 = held

    problems: list[tuple[np.ndarray, ...]] = []

    class Recording(PhysicsMpc):
        def _gauss_newton(self, x0, m0, u, cost, key, ref, shifted):  # type: ignore[no-untyped-def]
            problems.append((x0, m0, u.copy(), self.u_prev, ref.copy()))
            return super()._gauss_newton(x0, m0, u, cost, key, ref, shifted)

    s = SMALL
    n = s.horizon
    ctrl = Recording(i0, settings=s)
    plant = SmaActuator(params, seed=0)
    y = plant.last.measured
    for k in range(24):
        w = np.full(n + 1, 2.5 if k < 4 else (1.5 if k < 14 else 3.5))
        y = plant.step(ctrl.step(y, w))
    graphs = ctrl.graphs
    damping = s.dampings[0]
    assert len(problems) >= 20
    for x0, m0, u, u_prev, ref in problems:
        h, g = (np.asarray(v, dtype=float) for v in graphs.gn_setup(x0, m0, ctrl.theta, u,
                                                                    u_prev, ref))
        d, _, done = _graph_qp(graphs, h, g.ravel(), u, damping)
        ref_qp = box_qp(h + damping * np.diag(np.diag(h) + 1.0), g.ravel(), s.u_min - u,
                        s.u_max - u)
        assert done and ref_qp.converged
        np.testing.assert_allclose(d, ref_qp.d, rtol=0.0, atol=1e-9)
    diff = np.eye(n) - np.eye(n, k=-1)
    for k in (3, 8, 15):
        j = np.eye(n) + 0.02 * np.tril(rng.normal(size=(n, n)))
        h = j.T @ j + s.move_weight * diff.T @ diff
        u = rng.uniform(0.3, 0.5, n)
        target = np.zeros(n)  # a step to u + target: k samples far beyond a bound
        out = rng.choice(n, size=k, replace=False)
        target[out] = rng.choice([-2.0, 2.0], size=k)
        g = -(h + damping * np.diag(np.diag(h) + 1.0)) @ target
        d, count, done = _graph_qp(graphs, h, g, u, damping)
        ref_qp = box_qp(h + damping * np.diag(np.diag(h) + 1.0), g, s.u_min - u, s.u_max - u)
        assert done and ref_qp.converged
        np.testing.assert_allclose(d, ref_qp.d, rtol=0.0, atol=1e-9)
        assert count == 2 and ref_qp.iterations == k + 1, (k, count, ref_qp.iterations)


def test_graph_qp_start_never_raises_the_objective(rng):
    """The start's jump (the projection of the equality-constrained minimiser) is taken only
    where it lowers ½ dᵀHd + gᵀd: on strongly coupled problems (J of cumulative effects, as
    heat on position) the projection is often worse than the start, and a QP capped after
    its first iteration must still end no worse than the projection of 0."""
    from smampc.estimation import wire_model
    from smampc.pmpc._graphs import pmpc_graphs

    s = SMALL
    n = s.horizon
    graphs = pmpc_graphs(wire_model(n, compile_c=False, reversal_heat_flow=0.05), s)
    diff = np.eye(n) - np.eye(n, k=-1)
    jumped = 0
    for _ in range(40):
        j = np.tril(np.ones((n, n))) * rng.uniform(0.5, 1.5, (n, 1))
        h = j.T @ j + s.move_weight * diff.T @ diff
        u = rng.uniform(s.u_min, s.u_max, n)
        g = j.T @ (5.0 * rng.normal(size=n))
        hd, lo, hi, d1, act, _, _ = (np.asarray(v, dtype=float)
                                     for v in graphs.qp_init(h, g, u, 1e-9))
        d0 = np.clip(0.0, lo.ravel(), hi.ravel())
        d1 = d1.ravel()
        q0, q1 = 0.5 * d0 @ hd @ d0 + g @ d0, 0.5 * d1 @ hd @ d1 + g @ d1
        assert q1 <= q0 + 1e-12 * abs(q0), (q0, q1)
        jumped += int(np.sum(act != 0) > 1)
    assert jumped > 0  # the jump was taken somewhere (more than one bound fixed at once)


def test_rollouts_are_the_models_to_the_bit(held, rng):
    """The candidates' shared-prefix rollouts of the common-subexpression stage give the
    costs of the model's own rollout of every plan, to the bit; the stage has fewer
    operations than the model's step."""
    from smampc.estimation import wire_model
    from smampc.pmpc._graphs import _stage, pmpc_graphs

    s = SMALL
    n = s.horizon
    model = wire_model(n, compile_c=False, reversal_heat_flow=0.05)
    graphs = pmpc_graphs(model, s)
    assert _stage(model).n_instructions() < 0.85 * model.step.n_instructions()
    mem = np.asarray(model.empty_memory())
    theta = np.array([1.0, 0.0, 25.0])
    u_prev = 0.3
    for _ in range(3):
        x0 = np.array([rng.uniform(55.0, 80.0), rng.uniform(0.2, 0.8)])
        ref = rng.uniform(1.0, 4.0, n)
        plans, cost, _ = graphs.candidates(x0, mem, theta, rng.uniform(0.0, 0.85, n), u_prev,
                                           0.35, ref)
        plans = np.asarray(plans, dtype=float)
        cost = np.asarray(cost, dtype=float).ravel()
        for c in range(plans.shape[1]):
            # the same arithmetic as the graph's cost, on the model's rollout, as a graph
            uc = ca.MX.sym("u", n)
            pos, temp = model.rollout(x0, mem, uc.T, theta)
            e = pos.T - ref
            du = uc - ca.vertcat(u_prev, uc[: n - 1])
            over = ca.fmax(temp.T - s.t_ceiling, 0.0)
            j = (ca.sum1(e * e) + s.move_weight * ca.sum1(du * du)
                 + s.ceiling_weight * ca.sum1(over * over))
            assert float(ca.Function("j", [uc], [j])(plans[:, c])) == cost[c], c


# ---------------------------------------------------------------------------- the law
def _ipopt_reference(ctrl: PhysicsMpc, x0: np.ndarray, ref: np.ndarray,
                     starts: list[np.ndarray]) -> tuple[ca.Function, float]:
    """The same horizon problem written independently as one CasADi expression, and the best
    cost IPOPT (limited-memory Hessian) reaches from ``starts`` (each start's own cost
    included: IPOPT on a piecewise-smooth problem need not end below its start).

    The reversal memory is advanced symbolically as in the predictor (its decisions are
    piecewise constant in u: IPOPT sees the branch the trajectory is on)."""
    s = ctrl.settings
    n = s.horizon
    u = ca.SX.sym("u", n)
    x = ca.SX(x0)
    mem = ca.SX(ctrl.ekf.memory)
    cost = 0
    for j in range(n):
        x, mem = ctrl.model.step(x, mem, u[j], ctrl.theta)
        pos, _ = ctrl.model.output(x, ctrl.theta)
        prev = ctrl.u_prev if j == 0 else u[j - 1]
        cost += ((pos - ref[j]) ** 2 + s.move_weight * (u[j] - prev) ** 2
                 + s.ceiling_weight * ca.fmax(x[0] - s.t_ceiling, 0.0) ** 2)
    f = ca.Function("f", [u], [cost])
    solver = ca.nlpsol("ref", "ipopt", {"x": u, "f": cost},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-12,
                        "ipopt.max_iter": 200,
                        "ipopt.hessian_approximation": "limited-memory"})
    best = math.inf
    for start in starts:
        sol = solver(x0=start, lbx=s.u_min, ubx=s.u_max)
        u_opt = np.clip(np.asarray(sol["x"]).ravel(), s.u_min, s.u_max)
        best = min(best, float(f(start)), float(f(u_opt)))
    return f, best


@pytest.mark.parametrize("target", [2.8, 1.5])
def test_law_against_ipopt_on_the_same_horizon_problem(held, target):
    """A step up (heating branch) and a step down inside the dead band: Gauss–Newton with
    the box QP, run to convergence, reaches the best of IPOPT's solutions of the same
    problem (from the law's plan, 0 A, the hold current and 0.85 A) within 10 %, and the
    law's cost is that problem's cost of its plan."""
    params, i0 = held
    settings = dataclasses.replace(SMALL, horizon=10, candidate_lengths=(1, 2, 3, 6),
                                   gn_iterations=15)
    ctrl = PhysicsMpc(i0, settings=settings)
    ctrl.step(SmaActuator(params, seed=0).last.measured, np.full(11, 2.5))
    ref = np.r_[np.full(2, 2.5), np.full(8, target)]
    x0 = ctrl.ekf.x.copy()
    plan, cost, _ = ctrl._optimise(ref)
    n = settings.horizon
    f, best = _ipopt_reference(ctrl, x0, ref, [plan, np.zeros(n), np.full(n, i0),
                                               np.full(n, 0.85)])
    assert float(f(plan)) == pytest.approx(cost, rel=1e-9, abs=1e-12)
    assert cost <= 1.1 * best + 2e-5, (cost, best)
    assert np.all(plan >= 0.0) and np.all(plan <= 0.85)


def test_candidates_escape_the_dead_band(held):
    """Gauss–Newton from 'hold' alone has no gradient in the dead band; the candidates find
    the 0 A cut that a step down needs."""
    params, i0 = held
    full = PhysicsMpcSettings(compiled=False)  # N = 50: 5 s, longer than the cooling delay
    ctrl = PhysicsMpc(i0, settings=full)
    ctrl_nc = PhysicsMpc(i0, settings=dataclasses.replace(full, candidate_lengths=(),
                                                          n_starts=1))
    plant = SmaActuator(params, seed=0)
    w = np.full(full.horizon + 1, 2.5)
    y = plant.last.measured
    for c in (ctrl, ctrl_nc):
        c.step(y, w)
    ref = np.full(full.horizon, 1.5)
    plan, cost, _ = ctrl._optimise(ref)
    plan_nc, cost_nc, _ = ctrl_nc._optimise(ref)
    assert plan[0] < 0.05  # cuts the current
    assert plan_nc[0] > 0.1, plan_nc[:5]  # Gauss–Newton from hold alone does not
    # most of the horizon's cost is the cooling delay no plan avoids (≈ 3 s at 1 mm off);
    # the cut still saves more than 1 mm² (1 mm of error over one sample)
    assert cost_nc - cost > 1.0, (cost, cost_nc)


# ---------------------------------------------------------------------------- safety
def test_nonfinite_and_absurd_inputs_give_finite_in_range_commands(held):
    _, i0 = held
    ctrl = PhysicsMpc(i0, settings=SMALL)
    w = np.full(SMALL.horizon + 1, 3.0)
    bad_w = w.copy()
    bad_w[5] = math.inf
    bad_w[7] = math.nan
    u = ctrl.step(2.5, bad_w)
    assert math.isfinite(u) and 0.0 <= u <= 0.85
    for y in (math.nan, 2.5, math.inf, 2.5, -math.inf, 2.5, None, 2.5, "x", 2.5, 1e9, 2.5):
        u = ctrl.step(y, w)  # type: ignore[arg-type]
        assert math.isfinite(u) and 0.0 <= u <= 0.85
    assert not ctrl.fault
    with pytest.raises(ValueError, match="w_future"):
        ctrl.step(2.5, w[:5])


def test_latch_after_consecutive_invalid_samples_and_rearm(held):
    _, i0 = held
    ctrl = PhysicsMpc(i0, settings=SMALL)
    w = np.full(SMALL.horizon + 1, 2.5)
    ctrl.step(2.5, w)
    assert ctrl.step(math.nan, w) == pytest.approx(ctrl.u_prev)  # holds
    ctrl.step(math.nan, w)
    assert ctrl.step(math.nan, w) == 0.0
    assert ctrl.fault and ctrl.info["fault"] == 1.0
    assert ctrl.step(2.5, w) == 0.0  # stays latched on valid data
    ctrl.rearm()
    assert ctrl.step(2.5, np.full(SMALL.horizon + 1, 4.0)) > 0.0  # heats again


def test_thermal_protection_acts_on_the_estimated_temperature(held):
    _, i0 = held
    ctrl = PhysicsMpc(i0, settings=SMALL)
    w = np.full(SMALL.horizon + 1, 6.0)  # asks for full contraction: heat
    ctrl.step(2.5, w)
    ctrl.ekf.x[0] = 121.0  # the estimate says the wire is past the trip
    assert ctrl.step(2.5, w) == 0.0
    assert ctrl.info["thermal_trip"] == 1.0
    ctrl.ekf.x[0] = 112.0  # cooling, still above the re-enable temperature: stays off
    assert ctrl.step(2.5, w) == 0.0
    ctrl.ekf.x[0] = 80.0
    assert ctrl.step(2.5, w) > 0.0


def test_slew_limit(held):
    _, i0 = held
    ctrl = PhysicsMpc(i0, settings=dataclasses.replace(SMALL, du_max=0.01))
    w = np.full(SMALL.horizon + 1, 4.5)
    u_prev = i0
    for _ in range(5):
        u = ctrl.step(2.5, w)
        assert abs(u - u_prev) <= 0.01 + 1e-12
        u_prev = u


def test_settings_are_validated():
    with pytest.raises(ValueError, match="horizon"):
        PhysicsMpcSettings(horizon=1)
    with pytest.raises(ValueError, match="candidate_lengths"):
        PhysicsMpcSettings(horizon=10, candidate_lengths=(3, 12))
    with pytest.raises(ValueError, match="move_weight"):
        PhysicsMpcSettings(move_weight=0.0)
    with pytest.raises(ValueError, match="hold_current"):
        PhysicsMpc(2.0, settings=SMALL)
    with pytest.raises(ValueError, match="reversal_heat_flow"):
        PhysicsMpcSettings(reversal_heat_flow=-0.1)
    with pytest.raises(ValueError, match="hysteresis"):
        PhysicsMpcSettings(hysteresis="preisach")
    with pytest.raises(TypeError, match="qp_jump='yes'"):
        PhysicsMpcSettings(qp_jump="yes")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- closed loop
def test_closed_loop_step_and_return(held):
    """A step up and back down: tracked on both branches, current inside the box."""
    params, i0 = held
    ctrl = PhysicsMpc(i0, settings=dataclasses.replace(SMALL, horizon=30,
                                                       candidate_lengths=(3, 6, 10, 20)))
    plant = SmaActuator(params, seed=2)
    ref = Step(final=3.5, time=1.0, initial=2.5)
    res = simulate_closed_loop(ctrl, plant, ref, duration=12.0)
    sel = res.time >= 5.0
    err = res.reference[sel] - res.position[sel]
    assert np.sqrt(np.mean(err**2)) < 0.03
    assert np.all(np.isfinite(res.current))
    assert res.current.min() >= 0.0 and res.current.max() <= 0.85 + 1e-9


def test_pmpc_is_selectable_in_the_suite_and_the_study():
    from smampc import experiments
    from smampc.cli import build_parser
    from smampc.experiments import robustness

    assert "pmpc" in experiments.AVAILABLE_CONTROLLERS
    assert "pmpc" in experiments.CONTROLLERS  # in the default suite (smampc reproduce)
    assert robustness.RobustnessSettings(n=1, controllers=("pmpc",)).controllers == ("pmpc",)
    assert "pmpc" not in robustness.CONTROLLERS  # on request only (cost per sample)
    args = build_parser().parse_args(["robustness", "--controllers", "pid,pmpc"])
    assert args.controllers == "pid,pmpc"
    with pytest.raises(ValueError, match="controllers="):
        robustness.RobustnessSettings(n=1, controllers=("mpc",))


def _costs_moved_by_one_ulp(fn, rng):
    """``fn`` with every cost the ranking reads moved by ±1 ulp at random: what a libm that
    rounds exp/pow differently (newlib on the Cortex-M4 against glibc) can do to them."""

    def move(v):
        v = np.asarray(v, dtype=float)
        return np.nextafter(v, np.where(rng.random(v.shape) < 0.5, -np.inf, np.inf))

    def candidates(*args):
        plans, cost, rank0 = fn.candidates(*args)
        return plans, move(cost), float(move(rank0))

    def trial(*args):
        trials, cost, key = fn.trial(*args)
        return trials, move(cost), move(key)

    return dataclasses.replace(fn, candidates=candidates, trial=trial)


def test_a_one_ulp_change_of_the_costs_cannot_make_a_command_unsafe(held):
    """Costs 1 ulp apart may rank the candidates differently, and then the plans differ, but
    every command still passes slew, clamp and the thermal cap (applied after the choice):
    finite, in [0, u_max], at most the cap, 0 when tripped. The wire is driven between the
    stroke's ends (candidates near ties) and its estimate forced hot every 20 samples so the
    cap binds."""
    params, i0 = held
    s = dataclasses.replace(SMALL, n_substeps=2)
    moved, plain = PhysicsMpc(i0, settings=s), PhysicsMpc(i0, settings=s)
    moved._fn = _costs_moved_by_one_ulp(moved._fn, np.random.default_rng(11))
    plant = SmaActuator(params, seed=4)
    y = plant.step(i0)
    differ = capped = 0
    for k in range(160):
        level = 4.6 if (k // 30) % 2 == 0 else 0.6
        w = np.full(s.horizon + 1, level)
        if k % 20 == 10:
            for c in (moved, plain):
                c.step(y, w)  # started, then forced hot
                c.ekf.x[0] = 108.0 + (k % 40) / 4.0
        u, u_plain = moved.step(y, w), plain.step(y, w)
        for c, v in ((moved, u), (plain, u_plain)):
            assert math.isfinite(v) and 0.0 <= v <= s.u_max
            assert v <= c.info["thermal_cap"] + 1e-15
            if c.info["thermal_trip"]:
                assert v == 0.0
        capped += moved.info["thermal_cap"] < s.u_max
        differ += u != u_plain
        y = plant.step(u)
    assert capped >= 8  # the cap did bind
    assert differ > 0  # the perturbation did change choices (else this test tests nothing)
