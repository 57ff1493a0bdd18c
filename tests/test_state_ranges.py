"""Written state cannot switch a protection off: every field of the adaptive state is checked
against its physical range in Python (:class:`smampc.AdaptiveGpc`) and in the generated C
(``smampc_set_x``, ``smampc_init``, ``smampc_restore_x`` with its CRC-32)."""

from __future__ import annotations

import math
import re
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings, default_start_model
from smampc.safety.state_ranges import StateRangeError, state_ranges

SETTINGS = AdaptiveGpcSettings(cooling=None)  # the fixed nominal model: ambient 25 °C
W = np.full(SETTINGS.n2 + 1, 2.0)


def _running(ctrl: Any, n: int = 120) -> None:
    for k in range(n):
        ctrl.step(1.0 + 0.3 * math.sin(k / 7.0), W)


@pytest.fixture
def ctrl() -> AdaptiveGpc:
    c = AdaptiveGpc(default_start_model(SETTINGS), SETTINGS)
    _running(c)
    return c


@pytest.mark.parametrize("temperature", [-273.0, -1e6, 24.0, 1e4])
def test_python_refuses_an_unphysical_temperature_start(ctrl: AdaptiveGpc,
                                                        temperature: float) -> None:
    """Below ambient (25 °C) or above the hottest the wire can get: refused, naming the value
    and the range; the estimate is unchanged."""
    before = ctrl.temperature_estimate
    with pytest.raises(StateRangeError, match=rf"temperature={re.escape(repr(temperature))} is "
                                              r"outside the "
                                              r"physical range \[25, "):
        ctrl.set_temperature_estimate(temperature)
    assert ctrl.temperature_estimate == before
    ctrl.set_temperature_estimate(90.0)  # a warm wire is a valid start
    assert ctrl.temperature_estimate == 90.0


@pytest.mark.parametrize(("field", "value"), [
    ("t_est", -1e6), ("reject_run", -1.0), ("reject_run", 0.5), ("fault", 0.3),
    ("D", 0.0), ("D", -2.0), ("U", 1e30), ("u_prev", 5.0), ("y_hist", 40.0),
    ("clean_run", -3.0), ("tripped", -1.0), ("theta", 1e200),
])
def test_python_refuses_a_written_state_outside_its_range(ctrl: AdaptiveGpc, field: str,
                                                          value: float) -> None:
    """A state written by hand with one field outside its physical range: the next step
    raises a ValueError naming the field, the value and the range."""
    ctrl.x[ctrl.layout[field]][0] = value
    with pytest.raises(StateRangeError, match=rf"x\['{field}'\].*={re.escape(repr(value))} is "
                                              "outside the physical range"):
        ctrl.step(1.0, W)


def test_every_layout_field_has_a_range() -> None:
    lay = AdaptiveGpc(default_start_model(SETTINGS), SETTINGS).layout
    assert {n for n, _, _ in lay.slices} <= {r.name for r in state_ranges(SETTINGS)}


@pytest.fixture(scope="module")
def compiled(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from smampc.adaptive import build_step_function
    from smampc.codegen import CompiledController, build_host, generate

    base: Path = tmp_path_factory.mktemp("state_ranges")
    step, manifest = build_step_function(SETTINGS, default_start_model(SETTINGS))
    generate(step, manifest, base / "src")
    built = build_host(base / "src", base / "build", replay=False)
    return lambda **kw: CompiledController(built.shared_library, source_dir=base / "src", **kw)


def _works(ctl: Any, n: int = 30) -> bool:
    """n steps: status OK, command finite in [0, u_max], state finite."""
    for k in range(n):
        u = ctl.step(1.0 + 0.3 * math.sin(k / 5.0), W)
        if ctl.status != 0 or not (math.isfinite(u) and 0.0 <= u <= SETTINGS.u_max):
            return False
    return bool(np.all(np.isfinite(ctl.x)))


def test_c_refuses_or_survives_3000_absurd_states(compiled: Any) -> None:
    """3 000 absurd-but-finite states (1–3 entries of a running state, or each entry with
    probability 0.3, replaced by values such
    as ±1e30, −1e6, −273, 1e300, −1, 0.5): each is refused by smampc_set_x (SMAMPC_E_STATE,
    state unchanged) or leaves a controller that steps with status OK and a valid command."""
    from smampc.codegen import ControllerStatusError

    ctl = compiled()
    _running(ctl)
    x_ok = ctl.x.copy()
    rng = np.random.default_rng(2026)
    absurd = np.array([1e30, 1e300, 1e6, 1e12, 1e15, 273.0, 1.0, 0.5, 1e-300, 0.0, 3.0, 200.0])
    refused = dead = 0
    for trial in range(3000):
        x = x_ok.copy()
        # a few entries, or (every other trial) each entry with probability 0.3
        k = int(rng.integers(1, 4)) if trial % 2 == 0 else int(rng.binomial(x.size, 0.3))
        for i in rng.choice(x.size, size=max(k, 1), replace=False):
            x[i] = absurd[rng.integers(absurd.size)] * rng.choice([-1.0, 1.0])
        ctl.set_x(x_ok)
        try:
            ctl.set_x(x)
        except ControllerStatusError as exc:
            assert "SMAMPC_E_STATE" in str(exc)
            np.testing.assert_array_equal(ctl.x, x_ok)  # refused: state unchanged
            refused += 1
            continue
        if not _works(ctl):
            dead += 1
    print(f"\n3000 absurd states: {refused} refused, {3000 - refused - dead} accepted and "
          f"working, {dead} accepted and dead")
    assert dead == 0
    assert refused > 1000


def test_c_init_refuses_an_unphysical_x0(compiled: Any) -> None:
    from smampc.codegen import ControllerStatusError

    ctl = compiled()
    lay = {s.name: s for s in ctl.manifest.x}
    x0 = ctl.manifest.x0.copy()
    x0[lay["t_est"].offset] = -1e30
    with pytest.raises(ControllerStatusError, match="SMAMPC_E_STATE"):
        compiled(x0=x0)


def test_c_state_record_checksum(compiled: Any) -> None:
    """A state record from non-volatile memory is taken only with its CRC-32 (zlib's, over
    NX and sizeof(real) as 4-byte little-endian integers, then the reals); a flipped bit is
    refused with SMAMPC_E_CHECKSUM and the state kept."""
    from smampc.codegen import ControllerStatusError

    ctl = compiled()
    _running(ctl, 60)
    saved = ctl.x.copy()
    crc = ctl.x_crc32(saved)
    header = struct.pack("<II", saved.size, saved.itemsize)
    assert crc == zlib.crc32(header + saved.tobytes())
    _running(ctl, 30)
    later = ctl.x.copy()
    bad = saved.copy()
    bad.view(np.uint64)[3] ^= np.uint64(1 << 40)
    with pytest.raises(ControllerStatusError, match="SMAMPC_E_CHECKSUM"):
        ctl.restore_x(bad, crc)
    np.testing.assert_array_equal(ctl.x, later)
    ctl.restore_x(saved, crc)
    np.testing.assert_array_equal(ctl.x, saved)
