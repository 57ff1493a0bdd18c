"""The REAL adaptive step on a Cortex-M4F (arm-none-eabi-gcc, QEMU mps2-an386) vs the host.

The recorded SMA closed-loop trace of :mod:`tests.test_codegen_real` (bad samples included)
is embedded in the QEMU program and replayed on the emulated M4F; the double build must match
the host's double replay to ≤ 1e-9 relative (command and whole state), the float build the
host's float replay. text/data/bss of the controller object are printed for both precisions
and for the current-limited variant.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from smampc.codegen import (
    CompiledController,
    build_constrained_step_function,
    build_cortex_m4,
    build_host,
    generate,
    parse_replay_output,
    run_qemu,
)
from smampc.safety import UNPOWERED
from tests.conftest import require_tool
from tests.test_codegen_real import (
    N_REAL,
    SETTINGS,
    c_replay,
    initial_model,
    real_generated,
    real_step,
    recorded,
    rel_dev,
)

__all__ = ["real_generated", "real_step", "recorded"]  # fixtures used from the host tests


@pytest.fixture(scope="module")
def cross_real(tmp_path_factory, real_generated, recorded):
    require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    require_tool("gcc")
    root = tmp_path_factory.mktemp("cross_real")
    out = {}
    for prec, g in real_generated.items():
        cb = build_cortex_m4(g.out_dir, root / f"arm_{prec}", recorded["y"], recorded["w"],
                             history=UNPOWERED)
        text = run_qemu(cb.elf, timeout=120)
        host = build_host(g.out_dir, root / f"host_{prec}", compiler="gcc", replay=False)
        ctl = CompiledController(host.shared_library, g.manifest)
        out[prec] = {"build": cb, "text": text, "rows": parse_replay_output(text),
                     "host": c_replay(ctl, recorded["y"], recorded["w"])}
    return out


def test_qemu_real_replay_completes(cross_real, recorded):
    nx = recorded["x"].shape[1]
    for prec, run in cross_real.items():
        assert "# done" in run["text"]
        assert f"real_bytes={8 if prec == 'double' else 4}" in run["text"]
        assert run["rows"].shape == (N_REAL, 2 + nx)
        assert np.all(run["rows"][:, 1] == 0)
        state = re.search(r"state_bytes=(\d+)", run["text"])
        assert state is not None
        print(f"\n[cortex-m4f {prec}] sizeof(smampc_state) = {state.group(1)} B (RAM)")


def test_double_on_m4_matches_host_and_python(cross_real, recorded):
    rows = cross_real["double"]["rows"]
    host = cross_real["double"]["host"]
    dev_u = rel_dev(rows[:, 0], host["u"])
    dev_x = rel_dev(rows[:, 2:], host["x"])
    print(f"\n[cortex-m4f double, real step] relative deviation vs host: u {dev_u:.3g}, "
          f"x {dev_x:.3g}; vs Python u {rel_dev(rows[:, 0], recorded['u']):.3g}")
    assert dev_u <= 1e-9 and dev_x <= 1e-9
    assert rel_dev(rows[:, 0], recorded["u"]) <= 1e-9


def test_float_on_m4_matches_host_float(cross_real):
    rows = cross_real["float"]["rows"]
    host = cross_real["float"]["host"]
    dev = float(np.max(np.abs(rows[:, 0] - host["u"])))
    print(f"\n[cortex-m4f float, real step] max |u_M4 − u_host| = {dev:.3g} A")
    # IEEE single on both sides and no FMA contraction under -std=c99
    assert dev <= 1e-6
    np.testing.assert_allclose(rows[:, 2:], host["x"], rtol=1e-5, atol=1e-6)


@pytest.fixture(scope="module")
def cross_constrained(tmp_path_factory, recorded):
    """The current-limited variant cross-compiled (double and float); the double one replays
    the recorded trace under QEMU."""
    require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    require_tool("gcc")
    step, man = build_constrained_step_function(SETTINGS, initial_model())
    root = tmp_path_factory.mktemp("cross_con")
    out = {}
    for prec in ("double", "float"):
        g = generate(step, man, root / f"gen_{prec}", precision=prec)
        n = N_REAL if prec == "double" else 4
        cb = build_cortex_m4(g.out_dir, root / f"arm_{prec}", recorded["y"][:n],
                             recorded["w"][:n], history=UNPOWERED)
        out[prec] = {"gen": g, "build": cb}
    g = out["double"]["gen"]
    out["double"]["text"] = run_qemu(out["double"]["build"].elf, timeout=120)
    out["double"]["rows"] = parse_replay_output(out["double"]["text"])
    host = build_host(g.out_dir, root / "host", compiler="gcc", replay=False)
    out["double"]["host"] = c_replay(CompiledController(host.shared_library, g.manifest),
                                     recorded["y"], recorded["w"])
    return out


def test_constrained_double_on_m4_matches_host(cross_constrained):
    rows = cross_constrained["double"]["rows"]
    host = cross_constrained["double"]["host"]
    assert rows.shape[0] == N_REAL and np.all(rows[:, 1] == 0)
    assert rel_dev(rows[:, 0], host["u"]) <= 1e-9
    assert rel_dev(rows[:, 2:], host["x"]) <= 1e-9
    assert np.any(host["u"] == 0.0) and np.any(host["u"] == SETTINGS.u_max)
    state = re.search(r"state_bytes=(\d+)", cross_constrained["double"]["text"])
    assert state is not None
    print(f"\n[cortex-m4f constrained double] sizeof(smampc_state) = {state.group(1)} B (RAM)")


def test_real_sizes_reported(cross_real, cross_constrained, capsys):
    sizes = {p: r["build"].controller_size for p, r in cross_real.items()}
    for prec, r in cross_constrained.items():
        sizes[f"constrained {prec}"] = r["build"].controller_size
    with capsys.disabled():
        for name, s in sizes.items():
            print(f"\n[cortex-m4f {name}] smampc.o text={s.text} data={s.data} bss={s.bss} "
                  f"(flash {s.flash} B)")
    for s in sizes.values():
        assert s.data == 0 and s.bss == 0  # the controller has no static RAM of its own
        assert 0 < s.text < 256 * 1024
    assert sizes["float"].text < sizes["double"].text
