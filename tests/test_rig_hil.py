"""Hardware in the loop over the rig protocol: the generated controller inside the firmware
(host build on a pty, Cortex-M4F under QEMU) against the simulated wire in lock-step, compared
with the same loop run with the Python controller."""

from __future__ import annotations

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpcSettings, default_start_model
from smampc.plant import SmaParameters
from smampc.sim import Sine
from tests.conftest import require_tool

pytest.importorskip("serial")

REF = Sine(period=20.0, amplitude=1.0, offset=2.0)


def _hil(tmp_path, target, precision, duration):
    from smampc.rig import run_hil

    model = default_start_model(AdaptiveGpcSettings())
    return run_hil(model, 0.3, SmaParameters(), REF, duration=duration,
                   build_dir=tmp_path, precision=precision, target=target, seed=1)


def test_host_firmware_controller_equals_python_over_the_pty(tmp_path):
    require_tool("gcc")
    rep = _hil(tmp_path, "host", "double", 8.0)
    s = rep.summary
    assert s["n"] == 80 and s["frames_lost"] == 0
    assert s["max_abs_deviation_A"] == 0.0 and s["identical_samples"] == 80
    np.testing.assert_array_equal(rep.firmware.result.position, rep.python.result.position)
    assert np.any(rep.python.result.command > 0.0)  # the loop did something
    assert s["device_status_nonzero"] == 0


def test_qemu_cortex_m4_double_equals_python_and_float_is_close(tmp_path):
    require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    rep = _hil(tmp_path, "qemu", "double", 4.0)
    s = rep.summary
    print(f"\n[HIL qemu double] {s['n']} samples, max |du| {s['max_abs_deviation_A']}, "
          f"lost {s['frames_lost']}, RTT p50 {1e3 * s['round_trip_s']['p50']:.1f} ms, "
          f"device step p50 {s['device_compute_us']['p50']:.0f} us")
    assert s["n"] == 40 and s["frames_lost"] == 0
    assert s["max_abs_deviation_A"] == 0.0
    assert s["firmware"]["name"] == "smampc-ctrl"
    rep_f = _hil(tmp_path, "qemu", "float", 4.0)
    sf = rep_f.summary
    print(f"[HIL qemu float] max |du| vs Python double {sf['max_abs_deviation_A']:.3g} A")
    assert sf["frames_lost"] == 0
    assert 0.0 < sf["max_abs_deviation_A"] < 0.05
    u = rep_f.firmware.result.command
    assert np.all(np.isfinite(u)) and np.all((u >= 0.0) & (u <= 0.8500001))
