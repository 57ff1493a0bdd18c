"""Tests of smampc.model.Carima against independent constructions."""

from __future__ import annotations

import control
import numpy as np
import pytest

from smampc.model import Carima


def _random_model(rng: np.random.Generator) -> Carima:
    na = int(rng.integers(0, 5))
    nb = int(rng.integers(1, 5))
    d = int(rng.integers(0, 4))
    poles = rng.uniform(-0.9, 0.9, size=na)
    a = np.poly(poles) if na else np.array([1.0])
    b = rng.normal(size=nb)
    return Carima(a, b, delay=d, dt=0.1)


def test_camacho_step_response() -> None:
    m = Carima([1.0, -0.8], [0.4, 0.6], dt=1.0)
    np.testing.assert_allclose(m.step_response(4), [0.0, 0.4, 1.32, 2.056], rtol=1e-12)
    assert m.dc_gain == pytest.approx(5.0, rel=1e-12)
    np.testing.assert_allclose(m.poles, [0.8])
    np.testing.assert_allclose(m.zeros, [-1.5])


def test_simulate_matches_difference_equation(rng: np.random.Generator) -> None:
    for _ in range(20):
        m = _random_model(rng)
        u = rng.normal(size=60)
        e = 0.01 * rng.normal(size=60)
        y = m.simulate(u, noise=e)
        # independent recursion of A Δy(t) = B Δu(t-1-d) + e(t), from rest
        ut = np.concatenate([np.zeros(20), u])
        et = np.concatenate([np.zeros(20), e])
        yt = np.zeros_like(ut)
        du = np.diff(ut, prepend=0.0)
        for t in range(20, ut.size):
            dy = et[t]
            for i in range(1, m.na + 1):
                dy -= m.a[i] * (yt[t - i] - yt[t - i - 1])
            for j in range(m.nb):
                dy += m.b[j] * du[t - m.nk - j]
            yt[t] = yt[t - 1] + dy
        np.testing.assert_allclose(y, yt[20:], rtol=1e-9, atol=1e-9)


def test_tf_roundtrip_and_python_control_response(rng: np.random.Generator) -> None:
    for _ in range(20):
        m = _random_model(rng)
        sys = m.to_tf()
        assert sys.dt == m.dt
        m2 = Carima.from_tf(sys)
        assert m2.delay == m.delay
        np.testing.assert_allclose(m2.a, m.a, atol=1e-12)
        np.testing.assert_allclose(m2.b, np.trim_zeros(m.b, "b"), atol=1e-12)
        resp = control.step_response(sys, T=np.arange(30) * m.dt)
        np.testing.assert_allclose(np.squeeze(resp.y), m.step_response(30), atol=1e-9)
        if abs(np.sum(m.a)) > 1e-3:
            assert control.dcgain(sys) == pytest.approx(m.dc_gain, rel=1e-9)


def test_theta_roundtrip() -> None:
    m = Carima([1.0, -1.5, 0.7], [0.1, 0.05], delay=3, dt=0.1)
    np.testing.assert_array_equal(m.theta, [-1.5, 0.7, 0.1, 0.05])
    assert Carima.from_theta(m.theta, 2, 2, delay=3, dt=0.1) == m


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"a": [2.0, 0.5], "b": [1.0]}, r"a\[0\]"),
        ({"a": [1.0, np.nan], "b": [1.0]}, "finite"),
        ({"a": [1.0], "b": []}, "b needs at least 1"),
        ({"a": [1.0], "b": [1.0], "delay": -1}, "delay=-1"),
        ({"a": [1.0], "b": [1.0], "dt": 0.0}, "dt=0"),
    ],
)
def test_invalid_settings(kwargs: dict, match: str) -> None:
    kwargs.setdefault("dt", 0.1)
    with pytest.raises(ValueError, match=match):
        Carima(**kwargs)


def test_from_theta_wrong_length() -> None:
    with pytest.raises(ValueError, match="na \\+ nb"):
        Carima.from_theta([1.0, 2.0], 2, 2, dt=0.1)


def test_from_tf_rejects_improper() -> None:
    with pytest.raises(ValueError, match="strictly proper"):
        Carima.from_tf(control.tf([1.0, 0.5], [1.0, 0.2], 0.1))
    with pytest.raises(ValueError, match="discrete"):
        Carima.from_tf(control.tf([1.0], [1.0, 1.0]))
