"""``smampc reproduce --quick`` runs the physics MPC with its quick tuning; the full suite and
the other callers keep the defaults."""

from __future__ import annotations

import types

from smampc.experiments import controllers
from smampc.plant import SmaParameters


def test_quick_pmpc_tuning_only_in_quick_mode(monkeypatch) -> None:
    import smampc.pmpc

    made = []

    def fake_mpc(u0, theta, settings):
        made.append(settings)
        return settings

    monkeypatch.setattr(controllers, "pmpc_fit", lambda rig, i_max=None:
                        types.SimpleNamespace(theta=None))
    monkeypatch.setattr(smampc.pmpc, "PhysicsMpc", fake_mpc)
    rig = types.SimpleNamespace(params=SmaParameters(), hold_current=0.3)
    full = controllers.make_controller("pmpc", rig)  # type: ignore[arg-type]
    quick = controllers.make_controller("pmpc", rig, quick=True)  # type: ignore[arg-type]
    default = smampc.pmpc.PhysicsMpcSettings()
    assert (full.gn_iterations, full.n_starts) == (default.gn_iterations, default.n_starts)
    assert (quick.gn_iterations, quick.n_starts) == (1, 1)
    for k, v in smampc.pmpc.EMBEDDED_TUNING.items():
        assert getattr(quick, k) == v, k
    assert full.horizon == default.horizon and quick.u_max == full.u_max


def test_reproduce_quick_asks_for_the_quick_pmpc(tmp_path, monkeypatch) -> None:
    """The CLI's --quick passes quick_pmpc; run_suite(quick=True) alone (the goldens) not."""
    import inspect

    import pytest

    import smampc.experiments.reproduce as rep

    seen: dict[str, object] = {}

    class Stop(Exception):
        pass

    def capture(**kwargs: object) -> None:
        seen.update(kwargs)
        raise Stop

    monkeypatch.setattr(rep, "run_suite", capture)
    with pytest.raises(Stop):
        rep.reproduce_main(tmp_path, quick=True)
    assert seen["quick_pmpc"] is True
    with pytest.raises(Stop):
        rep.reproduce_main(tmp_path, quick=False)
    assert seen["quick_pmpc"] is False
    monkeypatch.undo()
    assert inspect.signature(rep.run_suite).parameters["quick_pmpc"].default is False
