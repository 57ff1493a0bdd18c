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
    assert quick.horizon == full.horizon and quick.u_max == full.u_max
