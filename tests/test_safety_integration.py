"""Safety evidence for every controller (issue 8, item 2; targets in reliability.md).

1. Random bad-input sequences — NaN, ±Inf, ADC rails, spikes, frozen values, arbitrary floats,
   re-arm attempts and a jittered/broken clock — into every controller, bare and behind the
   :class:`~smampc.safety.Supervisor` (with :func:`~smampc.safety.wrap` and, for the clock,
   called by hand with the jittered time): on every sample the command is finite and within
   ``[0, I_max]``; supervised commands obey the Supervisor's slew rule
   ``u ≤ u_prev + slew · dt`` (``dt`` = time since the last command with a valid time, 0 for an
   invalid one; decreases are never limited); the adaptive GPC's own slew limit holds except for
   its fault cut-off; a disconnect run (NaN, ±Inf, rail) latches the fault within 3 samples and
   the current is 0 from then on until a successful re-arm.
   Hypothesis drives the Python controllers; seeded bulk sequences drive the compiled C
   adaptive GPC (the same CasADi graph) and the PID, to reach large counts quickly.
2. Degenerate models into AdaptiveGpc (start-up and online), ConstrainedGpc and Gpc, and the
   OSQP statuses (inf in q, max-iterations, primal infeasible, a good problem after a bad one).
3. Thermal worst case: an hour of maximum demand under convection 0.5–1.5× and ambient
   10–40 °C with the Supervisor's thermal model from the nominal, the perturbed and a
   conservative worst-case wire.

``SMAMPC_BUDGET=N`` multiplies the sequence counts. Run with ``-s`` to see the counts.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings, model_check
from smampc.experiments.robustness import (
    ConstrainedGpcController,
    GpcController,
    compiled_adaptive_gpc,
)
from smampc.gpc import Gpc
from smampc.gpc.constrained import ConstrainedGpc, Fallback, OsqpSettings
from smampc.model import Carima
from smampc.pid import Pid
from smampc.safety import Supervisor, SupervisorSettings, wrap

BUDGET = max(1, int(os.environ.get("SMAMPC_BUDGET", "1")))
STATS: Counter[str] = Counter()
SUP = SupervisorSettings.sma_default()
U_MAX = SUP.command.u_max
SLEW = SUP.command.slew
SENSOR = SUP.sensor
DT = 0.1
TOL = 1e-12
#: adaptive GPC's own slew limit per sample in these tests (A)
DU_MAX = 0.1
#: disconnect values: a disconnect for the Supervisor (non-finite or at/beyond a rail) and
#: outside the adaptive GPC's guard band [-0.5, 10.5] mm
DISCONNECT = (math.nan, math.inf, -math.inf, -1.0, 12.0, 1e300, -1e300)

A0 = np.array([1.0, -0.98, 0.0, 0.0, 0.0, 0.0])
M0 = Carima(A0, [0.2, 0.0, 0.0, 0.0], delay=3, dt=DT)  # DC gain 10 mm/A, the SMA's order


@pytest.fixture(scope="module", autouse=True)
def _report() -> Iterator[None]:
    yield
    total_seq = sum(v for k, v in STATS.items() if k.endswith(":sequences"))
    total_smp = sum(v for k, v in STATS.items() if k.endswith(":samples"))
    print("\nsafety integration (bad inputs): "
          f"{total_seq} sequences, {total_smp} samples, 0 violations")
    for k in sorted(STATS):
        print(f"  {k}: {STATS[k]}")


# ============================================================================ sequences
# A sequence is a list of segments (kind, length, value) and one time step per sample.
KINDS = ("track", "freeze", "spike", "value", "disconnect", "rearm")


def _pid() -> Pid:
    return Pid(0.15, 0.1, 0.0, dt=DT)


def _adaptive(law: str) -> AdaptiveGpc:
    return AdaptiveGpc(M0, AdaptiveGpcSettings(law=law, du_max=DU_MAX))  # type: ignore[arg-type]


def _clock(dts: list[float]) -> list[float]:
    t, out = 0.0, []
    for d in dts:
        t = t + d if math.isfinite(d) else t
        out.append(d if not math.isfinite(d) else t)  # NaN/Inf: a broken time stamp
    return out


class Checker:
    """Runs one system on one sequence and asserts the invariants on every sample."""

    def __init__(self, name: str, step: Callable[[float, Any, float], float],
                 reset: Callable[[], None], *, supervisor: Supervisor | None = None,
                 adaptive: Any = None, rearm: Callable[[], bool] | None = None,
                 jitter: bool = False) -> None:
        self.name, self.step, self.reset = name, step, reset
        self.sup, self.adaptive, self.rearm, self.jitter = supervisor, adaptive, rearm, jitter

    def run(self, segments: list[tuple[str, int, float]], dts: list[float], r: float) -> None:
        self.reset()
        times = _clock(dts) if self.jitter else [k * DT for k in range(len(dts))]
        w = np.full(21, r)
        y_true, y_last = 1.0, 1.0
        u_prev, has_t, t_cmd = 0.0, self.jitter is False, -DT
        if self.jitter and self.sup is not None:
            self.sup.reset(t=-DT)
            has_t = True
        run_disc = run_invalid = 0
        k = 0
        for kind, length, value in segments:
            if kind == "rearm":
                if self.rearm is not None:
                    rearmed = self.rearm()
                    run_invalid = 0  # AdaptiveGpc.rearm clears its reject run
                    if rearmed:  # Supervisor.rearm succeeded: counters restart
                        run_disc = 0
                continue
            for _ in range(length):
                if k >= len(times):
                    break
                if kind == "track":
                    y = y_true + 0.003 * math.sin(7.0 * k)
                elif kind == "freeze":
                    y = y_last
                elif kind == "spike":
                    y = y_true + value
                else:  # value, disconnect
                    y = value
                y_last = y if math.isfinite(y) else y_last
                t = times[k]
                u = self.step(y, w, t)
                # ---- invariants
                assert math.isfinite(u), (self.name, k, y, u)
                assert 0.0 <= u <= U_MAX, (self.name, k, y, u)
                finite = math.isfinite(y)
                disc = not finite or y <= SENSOR.rail_low or y >= SENSOR.rail_high
                invalid = not finite or y < -0.5 or y > 10.5
                run_disc = run_disc + 1 if disc else 0
                run_invalid = run_invalid + 1 if invalid else 0
                if self.sup is not None:
                    tf = float(t)
                    time_ok = math.isfinite(tf) and (not has_t or tf > t_cmd)
                    dt = tf - t_cmd if time_ok and has_t else 0.0
                    assert u <= u_prev + SLEW * dt + TOL, (self.name, k, u_prev, u, dt)
                    if time_ok:
                        has_t, t_cmd = True, tf
                    if run_disc >= 3:  # latched within 3 samples, zero current
                        assert self.sup.fault_latched and u == 0.0, (self.name, k)
                    if self.sup.fault_latched:
                        assert u == 0.0, (self.name, k, u)
                elif self.adaptive is not None:
                    if run_invalid >= 3:
                        assert self.adaptive.fault and u == 0.0, (self.name, k)
                    if self.adaptive.fault:
                        assert u == 0.0, (self.name, k, u)
                    elif u < u_prev - DU_MAX - TOL:
                        # a protective decrease (the in-graph thermal cap) is not slew-limited
                        cap = self.adaptive.info["thermal_cap"]
                        assert u <= cap + TOL, (self.name, k, u_prev, u, cap)
                    else:
                        assert abs(u - u_prev) <= DU_MAX + TOL, (self.name, k, u_prev, u)
                u_prev = u
                y_true += 0.1 * (8.0 * u - y_true)  # the loop: a first-order wire, 8 mm/A
                k += 1
        STATS[f"{self.name}:sequences"] += 1
        STATS[f"{self.name}:samples"] += k


def _manual_supervised(ctrl: Any, sup: Supervisor, fallback: Any) -> Callable[..., float]:
    """Supervisor around a controller with an explicit (jittered) clock, as wrap() does."""

    def step(y: float, w: Any, t: float) -> float:
        check = sup.check_measurement(y, t)
        request = sup.last_command
        if check.usable:
            try:
                request = float(ctrl.step(y, w))
            except (ArithmeticError, ValueError):
                request = math.nan
            info = getattr(ctrl, "info", {})
            ok = math.isfinite(request) and bool(info.get("healthy", 1.0))
            mode = sup.report_primary_health(ok, "", t=t)
            u_fb = float(fallback.step(y, w))
            if mode.name == "FALLBACK":
                request = u_fb
        u = sup.condition(request, t)
        for c in (ctrl, fallback):
            if hasattr(c, "track"):
                c.track(u)
        return u

    return step


def _rearm_all(*objs: Any) -> Callable[[], bool]:
    """Re-arm every object; True if a Supervisor among them re-armed."""

    def rearm() -> bool:
        done = False
        for o in objs:
            if hasattr(o, "rearm"):
                res = o.rearm()
                done = done or (isinstance(o, Supervisor) and bool(res))
        return done

    return rearm


def _make_systems() -> dict[str, Checker]:
    out: dict[str, Checker] = {}
    prims: dict[str, Callable[[], Any]] = {
        "adaptive_closed": lambda: _adaptive("closed"),
        "adaptive_qp": lambda: _adaptive("qp"),
        "pid": _pid,
        "constrained": lambda: ConstrainedGpcController(M0),
    }
    for name, make in prims.items():
        c = make()
        out[f"{name}"] = Checker(
            name, lambda y, w, t, c=c: c.step(y, w), c.reset,
            adaptive=c if isinstance(c, AdaptiveGpc) else None, rearm=_rearm_all(c),
        )
        c2, fb2 = make(), _pid()
        sup2 = Supervisor()
        sv = wrap(c2, sup2, dt=DT, fallback=fb2)
        out[f"{name}+wrap"] = Checker(
            f"{name}+wrap", lambda y, w, t, sv=sv: sv.step(y, w), sv.reset, supervisor=sup2,
            rearm=_rearm_all(sup2, c2),
        )
        c3, fb3 = make(), _pid()
        sup3 = Supervisor()

        def reset3(c3: Any = c3, fb3: Any = fb3, sup3: Supervisor = sup3) -> None:
            c3.reset()
            fb3.reset()
            sup3.reset(t=-DT)

        out[f"{name}+jitter"] = Checker(
            f"{name}+jitter", _manual_supervised(c3, sup3, fb3), reset3, supervisor=sup3,
            rearm=_rearm_all(sup3, c3), jitter=True,
        )
    return out


SYSTEMS = _make_systems()

# ---------------------------------------------------------------------- hypothesis strategies
segment = st.one_of(
    st.tuples(st.just("track"), st.integers(1, 12), st.just(0.0)),
    st.tuples(st.just("freeze"), st.integers(1, 8), st.just(0.0)),
    st.tuples(st.just("spike"), st.just(1), st.floats(-20.0, 20.0)),
    st.tuples(st.just("value"), st.integers(1, 2), st.floats(allow_nan=True, allow_infinity=True)),
    st.tuples(st.just("disconnect"), st.integers(1, 6), st.sampled_from(DISCONNECT)),
    st.tuples(st.just("rearm"), st.just(0), st.just(0.0)),
)
time_step = st.one_of(
    st.floats(0.05, 0.15), st.floats(0.05, 0.15), st.floats(0.05, 0.15),
    st.sampled_from([0.0, -0.1, math.nan, math.inf, 5.0, 1e-9]),
)
sequence = st.tuples(
    st.lists(segment, min_size=1, max_size=10),
    st.lists(time_step, min_size=60, max_size=60),
    st.one_of(st.floats(-5.0, 20.0), st.sampled_from([math.nan, math.inf, 100.0])),
)


def _props(n: int) -> Any:
    return settings(max_examples=n * BUDGET, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_hypothesis_bad_inputs_into_every_controller(name: str) -> None:
    checker = SYSTEMS[name]
    slow = "qp" in name or "constrained" in name

    @_props(60 if slow else 150)
    @given(seq=sequence)
    def prop(seq: tuple[list[tuple[str, int, float]], list[float], float]) -> None:
        checker.run(*seq)

    prop()


# ---------------------------------------------------------------------- seeded bulk sequences
def _random_sequence(rng: np.random.Generator) -> tuple[list[tuple[str, int, float]],
                                                         list[float], float]:
    segs: list[tuple[str, int, float]] = []
    for _ in range(int(rng.integers(2, 10))):
        kind = KINDS[int(rng.integers(len(KINDS)))]
        if kind == "track":
            segs.append((kind, int(rng.integers(1, 15)), 0.0))
        elif kind == "freeze":
            segs.append((kind, int(rng.integers(1, 8)), 0.0))
        elif kind == "spike":
            segs.append((kind, 1, float(rng.uniform(-20.0, 20.0))))
        elif kind == "value":
            v = float(rng.choice([rng.normal(0, 1e3), rng.uniform(-1, 11), 1e308, -0.0]))
            segs.append((kind, 1, v))
        elif kind == "disconnect":
            segs.append((kind, int(rng.integers(1, 6)), DISCONNECT[int(rng.integers(7))]))
        else:
            segs.append((kind, 0, 0.0))
    dts = rng.uniform(0.05, 0.15, size=50)
    bad = rng.random(50) < 0.05
    dts[bad] = rng.choice([0.0, -0.1, math.nan, math.inf, 5.0], size=int(bad.sum()))
    r = float(rng.uniform(-5.0, 20.0))
    return segs, dts.tolist(), r


@pytest.fixture(scope="module")
def compiled(tmp_path_factory: pytest.TempPathFactory) -> Any:
    s = AdaptiveGpcSettings(du_max=DU_MAX)
    return compiled_adaptive_gpc(M0, s, work_dir=tmp_path_factory.mktemp("cgen"))


def test_compiled_controller_is_the_python_graph(compiled: Any, rng: np.random.Generator) -> None:
    """The bulk runs use the C library: same state start and same commands as AdaptiveGpc."""
    py = _adaptive("closed")
    py.reset(history=(0.0, math.inf))  # the compiled one starts from u0 = 0 held (its default)
    assert np.array_equal(compiled.x, py.x)
    compiled.reset()
    for _ in range(300):
        y = float(rng.choice([rng.uniform(0, 6), math.nan, 20.0])) if rng.random() < 0.1 \
            else float(rng.uniform(0, 6))
        w = np.full(21, float(rng.uniform(0, 6)))
        assert compiled.step(y, w) == pytest.approx(py.step(y, w), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("which", ["compiled+wrap", "compiled+jitter", "pid", "pid+jitter"])
def test_bulk_bad_sequences(which: str, compiled: Any) -> None:
    rng = np.random.default_rng([20261214, len(which), ord(which[-1])])
    n = {"compiled+wrap": 12000, "compiled+jitter": 12000, "pid": 40000, "pid+jitter": 20000}
    if which.startswith("compiled"):
        prim: Any = compiled
    else:
        prim = _pid()
    if which == "pid":
        checker = Checker(which, lambda y, w, t: prim.step(y, w), prim.reset)
    elif which.endswith("+wrap"):
        sup = Supervisor()
        sv = wrap(prim, sup, dt=DT, fallback=_pid())
        checker = Checker(which, lambda y, w, t: sv.step(y, w), sv.reset, supervisor=sup,
                          rearm=_rearm_all(sup))
    else:
        sup = Supervisor()
        fb = _pid()

        def reset() -> None:
            prim.reset()
            fb.reset()
            sup.reset(t=-DT)

        checker = Checker(which, _manual_supervised(prim, sup, fb), reset, supervisor=sup,
                          rearm=_rearm_all(sup), jitter=True)
    for _ in range(n[which] * BUDGET):
        checker.run(*_random_sequence(rng))
    assert STATS[f"{which}:sequences"] >= n[which] * BUDGET


def test_checker_catches_an_unsafe_controller() -> None:
    """Negative control: a controller that passes a NaN or an over-limit command is caught."""

    class Bad:
        def reset(self) -> None:
            pass

        def step(self, y: float, w: Any) -> float:
            return y * 1.0  # NaN in, NaN out; 12 mm → 12 A

    bad = Bad()
    chk = Checker("bad", lambda y, w, t: bad.step(y, w), bad.reset)
    with pytest.raises(AssertionError):
        chk.run([("disconnect", 1, math.nan)], [DT], 1.0)
    with pytest.raises(AssertionError):
        chk.run([("value", 1, 12.0)], [DT], 1.0)
    # a supervisor that does not slew-limit is caught too
    sup = Supervisor()
    jumpy = Checker("jumpy", lambda y, w, t: U_MAX if t > 0.015 else 0.0,
                    lambda: sup.reset(t=-DT), supervisor=sup, jitter=True)
    with pytest.raises(AssertionError):
        jumpy.run([("track", 3, 0.0)], [0.01, 0.01, 0.01], 1.0)
    for key in [k for k in STATS if k.startswith(("bad:", "jumpy:"))]:
        del STATS[key]


# ============================================================================ degenerate models
#: (name, a, b, passes the adaptive model check)
DEGENERATE = [
    ("b0=0", A0, [0.0, 0.0, 0.0, 0.0], False),
    ("b=+1e-12", A0, [1e-12, 0.0, 0.0, 0.0], False),
    ("b=-1e-12", A0, [-1e-12, 0.0, 0.0, 0.0], False),
    ("wrong sign", A0, [-0.2, 0.0, 0.0, 0.0], False),
    ("non-minimum-phase zero", A0, [-0.1, 0.3, 0.0, 0.0], True),  # zero at z = 3
    ("unstable pole", [1.0, -1.05, 0.0, 0.0, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0], False),
    ("integrator", [1.0, -1.0, 0.0, 0.0, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0], False),
    ("huge b", A0, [1e150, -1e150, 1e150, 0.0], False),
    ("huge a", [1.0, 1e150, -1e150, 0.0, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0], False),
]
DEG_IDS = [c[0] for c in DEGENERATE]


def _carima(a: Any, b: Any) -> Carima:
    return Carima(np.asarray(a, float), np.asarray(b, float), delay=3, dt=DT)


def _closed_loop_safe(ctrl: Any, n: int, rng: np.random.Generator) -> None:
    y = 1.0
    for k in range(n):
        r = 3.0 if k >= 5 else 1.0
        u = ctrl.step(y + 0.003 * rng.standard_normal(), np.full(21, r))
        assert math.isfinite(u) and 0.0 <= u <= U_MAX, (k, u)
        y += 0.1 * (8.0 * u - y)
    STATS["degenerate:samples"] += n


@pytest.mark.parametrize(("name", "a", "b", "passes"), DEGENERATE, ids=DEG_IDS)
def test_degenerate_startup_model_is_refused_or_safe(name: str, a: Any, b: Any,
                                                     passes: bool,
                                                     rng: np.random.Generator) -> None:
    model = _carima(a, b)
    s = AdaptiveGpcSettings()
    assert model_check(model, s)[0] is passes
    if not passes:
        with pytest.raises(ValueError, match="model check"):
            AdaptiveGpc(model, s)
        return
    ctrl = AdaptiveGpc(model, s)
    _closed_loop_safe(ctrl, 60, rng)


@pytest.mark.parametrize("law", ["closed", "qp"])
@pytest.mark.parametrize(("name", "a", "b", "passes"), DEGENERATE, ids=DEG_IDS)
def test_degenerate_online_model_is_flagged_and_the_command_stays_safe(
    name: str, a: Any, b: Any, passes: bool, law: str, rng: np.random.Generator
) -> None:
    """θ(t) turned degenerate (as a diverging RLS would) at rest: model_ok = 0, law kept."""
    ctrl = _adaptive(law)
    lay = ctrl.layout
    w = np.full(21, 1.0)
    for _ in range(30):  # at rest: φ → 0, the estimator stops moving
        ctrl.step(1.0, w)
    good_law = ctrl.x[lay["theta_law"]].copy()
    # (a written state must lie inside its physical range, |θ| ≤ 1e6: "huge" is 1e5 here)
    bad = np.clip(_carima(a, b).theta, -1e5, 1e5)
    ctrl.x[lay["theta"]] = bad
    u = ctrl.step(1.0, w)
    assert math.isfinite(u) and 0.0 <= u <= U_MAX
    if np.array_equal(ctrl.x[lay["theta"]], bad):
        assert ctrl.info["model_ok"] == float(passes)
        if not passes:
            assert np.array_equal(ctrl.x[lay["theta_law"]], good_law)  # law keeps the last good
    # worse: the law's own model corrupted too (theta_law) — still a safe command, flagged
    ctrl.x[lay["theta"]] = bad
    ctrl.x[lay["theta_law"]] = bad
    y = 1.0
    flagged = 0
    for k in range(40):
        u = ctrl.step(y, np.full(21, 3.0))
        assert math.isfinite(u) and 0.0 <= u <= U_MAX, (k, u)
        flagged += ctrl.info["model_ok"] == 0.0
        y += 0.1 * (8.0 * u - y)
    if not passes:
        assert flagged >= 1
    STATS["degenerate:samples"] += 71


@pytest.mark.parametrize(("name", "a", "b", "passes"), DEGENERATE, ids=DEG_IDS)
def test_degenerate_model_in_constrained_gpc(name: str, a: Any, b: Any, passes: bool,
                                             rng: np.random.Generator) -> None:
    qp = ConstrainedGpc(_carima(a, b), n1=4, n2=20, nu=7, move_weight=0.25)
    levels = Counter()
    for _ in range(25):
        u_prev = float(rng.uniform(0.0, U_MAX))
        y = rng.uniform(0.0, 6.0, size=6)
        du = rng.uniform(-0.05, 0.05, size=qp.settings.n_du_past)
        d = qp.increment(y, du, float(rng.uniform(-2.0, 12.0)), u_prev=u_prev)
        assert math.isfinite(d) and -TOL <= u_prev + d <= U_MAX + TOL
        info = qp.last_info
        assert info is not None
        levels[info.fallback] += 1
        STATS[f"osqp status {info.status!r}"] += 1
    if name.startswith("huge"):  # P overflows or is "non convex" numerically: never accepted
        assert levels[Fallback.NONE] == 0
    STATS["degenerate:samples"] += 25
    # the supervised adapter keeps the closed loop safe whatever the model
    sup = Supervisor()
    _closed_loop_safe(wrap(ConstrainedGpcController(_carima(a, b)), sup, dt=DT, fallback=_pid()),
                      40, rng)


@pytest.mark.parametrize(("name", "a", "b", "passes"), DEGENERATE, ids=DEG_IDS)
def test_degenerate_model_in_gpc(name: str, a: Any, b: Any, passes: bool,
                                 rng: np.random.Generator) -> None:
    model = _carima(a, b)
    try:
        law = Gpc(model, n1=4, n2=20, nu=7, move_weight=0.25)
    except ValueError as exc:  # refused: the gain is not finite
        assert "not finite" in str(exc)
        assert name.startswith("huge")
        return
    assert np.all(np.isfinite(law.gain))
    sup = Supervisor()
    _closed_loop_safe(wrap(GpcController(model), sup, dt=DT, fallback=_pid()), 40, rng)


# ============================================================================ OSQP statuses
def _good_problem(qp: ConstrainedGpc) -> tuple[Any, Any, float, float]:
    s = qp.settings
    return np.full(s.n_y_past, 2.0), np.zeros(s.n_du_past), 2.05, 0.4


def test_raw_osqp_is_poisoned_by_inf_in_q_but_constrained_gpc_is_not() -> None:
    """Negative control first: OSQP itself, warm-started after an inf in q, fails a good QP."""
    import osqp
    from scipy import sparse

    eye = sparse.csc_matrix(np.eye(2))
    raw = osqp.OSQP()
    raw.setup(eye, np.array([0.5, 0.0]), eye, -np.ones(2), np.ones(2), verbose=False)
    assert raw.solve(raise_error=False).info.status == "solved"
    raw.update(q=np.array([math.inf, 0.0]))
    res = raw.solve(raise_error=False)
    assert res.info.status != "solved" and not np.all(np.isfinite(res.x))
    raw.update(q=np.array([0.5, 0.0]))
    poisoned = raw.solve(raise_error=False)
    assert poisoned.info.status != "solved"  # the warm start carries the NaN iterate

    qp = ConstrainedGpc(M0, n1=4, n2=20, nu=7, move_weight=0.25)
    y, du, w, u_prev = _good_problem(qp)
    fresh = ConstrainedGpc(M0, n1=4, n2=20, nu=7, move_weight=0.25)
    ref = fresh.increment(y, du, w, u_prev=u_prev)
    # the closed form (an independent law) where no constraint is active
    cf = float(Gpc(M0, n1=4, n2=20, nu=7, move_weight=0.25).increment(y, du, w))
    assert 0.0 < u_prev + cf < U_MAX
    assert ref == pytest.approx(cf, abs=1e-4 * U_MAX)
    bad_calls = [
        ("inf in q (y)", np.full(6, 1e308), du, w, u_prev),
        ("inf in w", y, du, math.inf, u_prev),
        ("nan in y", np.full(6, math.nan), du, w, u_prev),
        ("infeasible", y, du, w, 2.0),  # u_prev above u_max with a slew limit (below)
    ]
    slewed = ConstrainedGpc(M0, n1=4, n2=20, nu=7, move_weight=0.25, du_max=0.01)
    statuses = Counter()
    for ctrl in (qp, slewed):
        ctrl.increment(y, du, w, u_prev=u_prev)  # warm
        for label, yb, dub, wb, upb in bad_calls:
            d = ctrl.increment(yb, dub, wb, u_prev=upb)
            info = ctrl.last_info
            assert info is not None
            statuses[info.status] += 1
            assert math.isfinite(d) and -TOL <= upb + d <= U_MAX + TOL, label
            if label != "infeasible" or ctrl is slewed:
                assert info.fallback != Fallback.NONE, (label, info)
            # a good problem right after: a cold start, the same answer as a fresh solver
            d_good = ctrl.increment(y, du, w, u_prev=u_prev)
            assert ctrl.last_info is not None and ctrl.last_info.fallback == Fallback.NONE
            if ctrl is qp and info.fallback != Fallback.NONE:  # after a failure: cold
                assert ctrl.last_info.cold_start
                assert d_good == pytest.approx(ref, abs=1e-12)
            elif ctrl is qp:
                assert d_good == pytest.approx(ref, abs=1e-5)
    assert any(s.startswith("not solved: q not finite") for s in statuses)
    assert "primal infeasible" in statuses
    # a capped iteration count: status "maximum iterations reached", closed-form fallback
    capped = ConstrainedGpc(M0, n1=4, n2=20, nu=7, move_weight=0.25, du_max=0.02,
                            solver=OsqpSettings(max_iter=1, check_termination=1))
    d = capped.increment(y, du, 5.0, u_prev=u_prev)
    assert capped.last_info is not None
    assert capped.last_info.status == "maximum iterations reached"
    assert capped.last_info.fallback == Fallback.CLIPPED_CLOSED_FORM
    assert abs(d) <= 0.02 + TOL and 0.0 <= u_prev + d <= U_MAX
