"""The GPC's named stages on floats, against independent constructions.

The stages of :mod:`smampc.gpc.diophantine`, :mod:`smampc.gpc.prediction` and
:mod:`smampc.gpc.law` are written once for floats and CasADi symbols; ``test_gpc_lean.py``
checks them on symbols, this file on plain floats (the numeric path), plus the composer's
settings-based entry points and the one model-structure check.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from smampc.exceptions import InputError, SettingsError
from smampc.gpc import Gpc, GpcSettings, build_gpc_graph, gpc_graph
from smampc.gpc.diophantine import atilde, diophantine
from smampc.gpc.graph import first_move_function, normal_law
from smampc.gpc.history import SampleHistory, check_history
from smampc.gpc.law import apply_increment, first_move_normal, qp_cost
from smampc.gpc.prediction import free_response_recursive, step_response
from smampc.model import Carima, check_structure
from tests.test_gpc import exact_plan, random_case, simulate_free


def test_diophantine_identity_on_floats(rng: np.random.Generator) -> None:
    """``E_j Ã + q⁻ʲ F_j = 1`` for every j (eqs. 29–31), by polynomial multiplication."""
    for _ in range(20):
        m, _n1, n2, _nu = random_case(rng)
        at = atilde([float(x) for x in m.a[1:]])
        np.testing.assert_allclose(at, np.convolve(m.a, [1.0, -1.0]), atol=1e-15)
        e, F = diophantine(at, [1.0], n2)
        for j in range(1, n2 + 1):
            lhs = np.convolve(e[:j], at)
            shifted = np.concatenate([np.zeros(j), F[j - 1]])
            n = max(lhs.size, shifted.size)
            total = np.pad(lhs, (0, n - lhs.size)) + np.pad(shifted, (0, n - shifted.size))
            want = np.zeros(n)
            want[0] = 1.0
            np.testing.assert_allclose(total, want, atol=1e-9 * max(1.0, np.abs(lhs).max()))


def test_step_response_on_floats_is_the_models(rng: np.random.Generator) -> None:
    for _ in range(20):
        m, _n1, n2, _nu = random_case(rng)
        g = step_response([float(x) for x in m.a[1:]], [float(x) for x in m.b], m.delay, n2)
        ref = m.step_response(n2 + 1)  # g_0 … g_n2 by scipy.signal.lfilter
        np.testing.assert_allclose(g, ref, atol=1e-12 * max(1.0, np.abs(ref).max()))


def test_normal_law_on_floats_matches_exact_and_symbols(rng: np.random.Generator) -> None:
    """:func:`normal_law` on floats ≡ exact rational eq. 41 ≡ the same stages on SX."""
    for _ in range(20):
        m, n1, n2, nu = random_case(rng)
        lam = float(10.0 ** rng.uniform(-1, 0.5))
        s = GpcSettings(m.na, m.nb, m.delay, n1, n2, nu, lam)
        yp = rng.normal(size=m.na + 1)
        dp = rng.normal(size=m.nb + m.delay - 1)
        w = rng.normal(size=s.rows)
        a, b = [float(x) for x in m.a[1:]], [float(x) for x in m.b]
        du = normal_law(a, b, list(yp), list(dp), list(w), s)
        assert isinstance(du, float)
        G = np.asarray(build_gpc_graph(s).G(m.theta))
        f = simulate_free(m, yp, dp, n2)[n1 - 1 :]
        exact = float(exact_plan(G, lam, w - f)[0])
        assert abs(du - exact) <= 1e-10 * max(1.0, abs(exact))
        sym = float(first_move_function(m.na, m.nb, m.delay, n1, n2, nu, lam)(m.theta, yp, dp, w))
        assert abs(du - sym) <= 1e-12 * max(1.0, abs(sym))


def test_free_response_recursive_on_floats(rng: np.random.Generator) -> None:
    m, n1, n2, _nu = random_case(rng)
    yp, dp = rng.normal(size=m.na + 1), rng.normal(size=m.nb + m.delay - 1)
    f = free_response_recursive(list(m.a[1:]), list(m.b), m.delay, n1, n2, yp, dp)
    np.testing.assert_allclose(f, simulate_free(m, yp, dp, n2)[n1 - 1 :], atol=1e-10)


def test_first_move_normal_worked_example() -> None:
    """Camacho & Bordons: the gain row [0.1334, 0.2859, 0.1471] applied to unit vectors."""
    g = [0.0, 0.4, 1.32, 2.056]
    gains = [first_move_normal(g, 1, 3, 3, list(np.eye(3)[r]), 0.8, delay=0) for r in range(3)]
    np.testing.assert_allclose(gains, [0.1334, 0.2859, 0.1471], atol=5e-5)
    with pytest.raises(SettingsError, match="move_weight"):
        first_move_normal(g, 1, 3, 3, [1.0, 1.0, 1.0], 0.0, delay=0)


def test_qp_cost_minimiser_is_the_plan(rng: np.random.Generator) -> None:
    """``−P⁻¹ q`` of eq. 41's QP form equals the Householder plan of the graph."""
    m, n1, n2, nu = random_case(rng)
    s = GpcSettings(m.na, m.nb, m.delay, n1, n2, nu, 0.3)
    gr = build_gpc_graph(s)
    G = ca.DM(gr.G(m.theta))
    yp, dp, w = rng.normal(size=s.n_y_past), rng.normal(size=s.n_du_past), rng.normal(size=s.rows)
    f = ca.DM(gr.free_response(m.theta, yp, dp))
    P, q = qp_cost(ca.SX(G), ca.SX(f), ca.SX(w), s.move_weight)
    Pn, qn = np.array(ca.evalf(P)), np.array(ca.evalf(q)).ravel()
    plan = np.asarray(gr.law(m.theta, yp, dp, w)[1]).ravel()
    np.testing.assert_allclose(np.linalg.solve(Pn, -qn), plan, rtol=1e-9, atol=1e-12)


def test_apply_increment_is_a_plus_on_floats_symbols_and_in_the_step() -> None:
    """The erratum: ``u(t) = u(t−1) + Δu(t)`` (the paper's summary has a minus)."""
    assert apply_increment(0.3, 0.05) == 0.3 + 0.05
    u, du = ca.SX.sym("u"), ca.SX.sym("du")
    fn = ca.Function("f", [u, du], [apply_increment(u, du)])
    assert float(fn(0.3, -0.1)) == 0.3 - 0.1
    m = Carima([1.0, -0.8], [0.4, 0.6], dt=1.0)
    c = Gpc(m, n1=1, n2=3, nu=3, move_weight=0.8, u_min=-10.0, u_max=10.0)
    c.reset(0.5)
    u1 = c.step(0.0, np.full(4, 1.0))
    assert u1 == 0.5 + c.info["du_law"]
    assert c.info["du_law"] > 0.0  # the output is below the reference: more input


def test_build_gpc_graph_is_gpc_graph() -> None:
    s = GpcSettings(2, 2, 1, 2, 10, 3, 0.25)
    assert build_gpc_graph(s) is gpc_graph(2, 2, 1, 2, 10, 3, 0.25)
    assert Gpc(Carima([1.0, 0.2, -0.1], [0.3, 0.1], delay=1, dt=0.1), n1=2, n2=10, nu=3,
               move_weight=0.25).graph is build_gpc_graph(s)


def test_check_structure() -> None:
    m = Carima([1.0, -0.9], [0.1, 0.05], delay=2, dt=0.1)
    assert check_structure("model", m, na=1, nb=2, delay=2) is m
    with pytest.raises(SettingsError, match=r"initial_model has \(na, nb, delay\)=\(1, 2, 2\); "
                                            r"the settings ask for \(1, 2, 3\)"):
        check_structure("initial_model", m, na=1, nb=2, delay=3, wanted="the settings ask for")


def test_history_errors_are_input_errors() -> None:
    with pytest.raises(InputError, match="at least 3"):
        check_history("y_past", [1.0, 2.0], 3, "y(t), y(t−1), …")
    h = SampleHistory(GpcSettings(1, 2, 0, 1, 3, 2, 0.5), 0.0, 1.0)
    with pytest.raises(InputError, match="w_future has 2 values"):
        h.preview([0.0, 1.0])
    assert h.command(2.0) == 1.0 and h.command(-0.5) == 0.0


def test_from_settings_is_the_keyword_design() -> None:
    from smampc.gpc import ConstrainedGpc

    m = Carima([1.0, -0.8], [0.4, 0.6], dt=1.0)
    s = GpcSettings(1, 2, 0, 1, 3, 3, 0.8)
    a, b = Gpc.from_settings(m, s), Gpc(m, n1=1, n2=3, nu=3, move_weight=0.8)
    assert a.settings == b.settings and a.graph is b.graph
    np.testing.assert_array_equal(a.gain, b.gain)
    c = ConstrainedGpc.from_settings(m, s, u_max=2.0)
    assert c.settings == s and c.u_max == 2.0
    with pytest.raises(SettingsError, match=r"the settings ask for \(1, 2, 1\)"):
        Gpc.from_settings(m, GpcSettings(1, 2, 1, 2, 4, 2, 0.8))
