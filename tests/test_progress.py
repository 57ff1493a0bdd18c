"""Progress of the long stages (identification, each bound) and the quick configuration."""

from __future__ import annotations

import dataclasses

import pytest

from smampc.experiments import QUICK_IDENTIFICATION, IdentificationSettings, identify_rig
from smampc.experiments.bound import BoundSettings, tracking_bound
from smampc.plant import SmaParameters
from smampc.sim import Sine


def test_the_bound_reports_every_ipopt_iteration() -> None:
    seen: list[tuple[int, float]] = []
    ref = Sine(period=10.0, amplitude=1.0, offset=2.5)
    b = tracking_bound(ref, SmaParameters(), duration=5.0, window=(0.0, 5.0),
                       settings=BoundSettings(block=10, max_iter=4),
                       progress=lambda k, f: seen.append((k, f)))
    assert [k for k, _ in seen] == list(range(len(seen)))
    assert 2 <= len(seen) <= b.iterations + 1
    assert all(f >= 0.0 for _, f in seen)


def test_the_identification_reports_its_stages() -> None:
    msgs: list[str] = []
    rig = identify_rig(None, seed=0, settings=QUICK_IDENTIFICATION, progress=msgs.append)
    text = "\n".join(msgs)
    assert all(m.startswith("[identification]") for m in msgs)
    for stage in ("hold current", "pulses record of 800 samples", "PID designed"):
        assert stage in text, text
    assert f"{rig.hold_current:.4f} A" in text


def test_quick_identification_and_bound_are_shorter() -> None:
    from smampc.experiments.reproduce import FAST_BOUND, FAST_STARTS, QUICK_BOUND, QUICK_STARTS

    full = IdentificationSettings()
    assert QUICK_IDENTIFICATION.settle_time < full.settle_time
    assert QUICK_IDENTIFICATION.n_samples < full.n_samples
    assert QUICK_IDENTIFICATION.validation_samples < full.validation_samples
    assert dataclasses.replace(QUICK_IDENTIFICATION, settle_time=full.settle_time,
                               n_samples=full.n_samples,
                               validation_samples=full.validation_samples) == full
    assert set(QUICK_BOUND) == set(FAST_BOUND)
    for name, q in QUICK_BOUND.items():  # fewer iterations, no finer blocks, fewer starts
        assert q.max_iter < FAST_BOUND[name].max_iter
        assert q.block >= FAST_BOUND[name].block
    assert len(QUICK_STARTS) < len(FAST_STARTS)


def test_reproduce_quick_uses_the_quick_configuration(tmp_path, monkeypatch) -> None:
    import smampc.experiments.reproduce as suite_mod
    from smampc.experiments import reproduce_main

    seen: dict[str, object] = {}

    class Stop(Exception):
        pass

    def capture(**kwargs: object) -> None:
        seen.update(kwargs)
        raise Stop

    monkeypatch.setattr(suite_mod, "run_suite", capture)
    with pytest.raises(Stop):
        reproduce_main(tmp_path, quick=True)
    assert seen["identification"] == QUICK_IDENTIFICATION and seen["quick_bound"] is True
    assert callable(seen["progress"])
    with pytest.raises(Stop):
        reproduce_main(tmp_path, quick=False)
    assert seen["identification"] is None and seen["quick_bound"] is False
    assert not (tmp_path / "metrics.json").exists()
