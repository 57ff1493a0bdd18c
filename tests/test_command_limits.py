"""Command limits that hold in every representation: a float C build never returns more than
the double u_max, a floor u_min > 0 is reached at the slew rate, u_max is bounded by the drive's
range, and the estimators reject non-finite samples by default."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smampc.adaptive import (
    AdaptiveGpc,
    AdaptiveGpcSettings,
    build_step_function,
    default_start_model,
)
from smampc.gpc.constrained import ConstrainedGpc
from smampc.identification import BiermanRLS, RecursiveLeastSquares, RlsFlag, SafetyNets
from smampc.safety import CommandLimits


def test_u_min_floor_is_reached_at_the_slew_rate() -> None:
    """u_min = 0.3 A, du_max = 0.02 A: from rest (and after a fault cut the current to 0) the
    command ramps up by at most du_max per sample; it used to jump to u_min at once."""
    s = AdaptiveGpcSettings(u_min=0.3, du_max=0.02)
    ctrl = AdaptiveGpc(default_start_model(s), s)
    w = np.full(s.n2 + 1, 5.0)
    u_prev, rises = 0.0, []
    for k in range(120):
        # a sensor that moves with the current (a constant reading while current flows is
        # what the plausibility rules call a stuck sensor); three NaNs latch a fault (0 A)
        y = math.nan if 40 <= k < 43 else 1.0 + 0.5 * u_prev + 0.002 * math.sin(k)
        if k == 60:
            ctrl.rearm()
        u = ctrl.step(y, w)
        rises.append(u - u_prev)
        u_prev = u
    assert max(rises) <= 0.02 * (1 + 1e-12), max(rises)
    assert ctrl.fault is False and u_prev >= 0.3  # it got back to the floor


@pytest.mark.parametrize("make", [
    lambda: AdaptiveGpcSettings(u_max=1e308),
    lambda: CommandLimits(u_max=1e308),
    lambda: ConstrainedGpc(default_start_model(AdaptiveGpcSettings()), n1=4, n2=20, nu=7,
                           move_weight=0.25, u_max=1e308),
])
def test_u_max_is_bounded_by_the_drive_range(make: Any) -> None:
    with pytest.raises(ValueError, match=r"u_max=1e\+308 is outside the allowed range .*5\]"):
        make()


@pytest.mark.parametrize("cls", [BiermanRLS, RecursiveLeastSquares])
def test_estimators_reject_nonfinite_samples_by_default(cls: type) -> None:
    """A bare estimator (no nets) fed one NaN regressor and one NaN target stays finite and
    identical to one that never saw them; switching the input check off restores the
    unguarded recursion (NaN for good)."""
    rng = np.random.default_rng(4)
    phis = rng.normal(size=(60, 3))
    ys = phis @ np.array([0.5, -0.2, 0.1])
    est, ref = cls(3), cls(3)
    for k, (phi, y) in enumerate(zip(phis, ys, strict=True)):
        if k == 10:
            assert math.isnan(est.update([np.nan, 0.0, 1.0], 0.3))
            assert est.last_flags == RlsFlag.REJECTED
        if k == 20:
            est.update(phi, math.inf)
        est.update(phi, y)
        ref.update(phi, y)
    np.testing.assert_array_equal(est.theta, ref.theta)
    np.testing.assert_allclose(est.theta, [0.5, -0.2, 0.1], atol=1e-3)
    raw = cls(3, safety=SafetyNets(reject_nonfinite_input=False))
    raw.update([np.nan, 0.0, 1.0], 0.3)
    raw.update(phis[0], ys[0])
    assert np.all(np.isnan(raw.theta))


@pytest.fixture(scope="module")
def float_src(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from smampc.codegen import generate

    s = AdaptiveGpcSettings()
    base: Path = tmp_path_factory.mktemp("float_limits")
    step, manifest = build_step_function(s, default_start_model(s))
    generate(step, manifest, base / "src", precision="float")
    return base / "src"


@pytest.fixture(scope="module")
def float_build(float_src: Path) -> Any:
    from smampc.codegen import CompiledController, build_host

    built = build_host(float_src, float_src.parent / "build", replay=False)
    return CompiledController(built.shared_library, source_dir=float_src)


def test_fuzz_harness_compares_in_double_on_the_float_build(float_src: Path,
                                                            tmp_path: Path) -> None:
    """The fuzz harness (examples/fuzz/fuzz_step.c, driven by tests/fuzz_stub_main.c where no
    libFuzzer is available) checks the command against the limits in double: 20 000 inputs on
    the float build, a third changing u_max at run time, pass (they failed at the first
    saturated sample while the float u_max was 0.8500000238)."""
    import subprocess

    from smampc.codegen import find_compiler

    cc = find_compiler()
    exe = tmp_path / "fuzz_stub"
    lib = float_src / "lib"
    subprocess.run([cc, "-std=c99", "-O1", "-I", str(lib),
                    str(float_src / "examples" / "fuzz" / "fuzz_step.c"), str(lib / "smampc.c"),
                    str(Path(__file__).with_name("fuzz_stub_main.c")), "-lm", "-o", str(exe)],
                   check=True, capture_output=True, text=True, timeout=300)
    out = subprocess.run([str(exe), "20000", "7"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "runs=20000" in out.stdout


def test_float_build_saturates_at_or_below_the_double_limit(float_build: Any) -> None:
    """A reference far above reach saturates the float build: the command (as the double API
    returns it) never exceeds u_max = 0.85 A — the float limit is the largest float ≤ 0.85
    (0.84999996), not the nearest (0.8500000238). The same after smampc_set_p."""
    ctl = float_build
    assert float(ctl.p[1]) <= 0.85
    w = np.full(ctl.manifest.nw, 10.0)
    u = [ctl.step(0.5, w) for _ in range(300)]
    assert max(u) <= 0.85 and max(u) >= 0.8499
    p = ctl.p.astype(float)
    p[1] = 0.7
    ctl.set_p(p)
    ctl.reset()  # a cold wire again (the thermal cap had begun to derate)
    u = [ctl.step(0.5, w) for _ in range(100)]
    assert max(u) <= 0.7 and max(u) >= 0.6999
