"""The generated controller on a Cortex-M4F (arm-none-eabi-gcc, QEMU mps2-an386) vs the host."""

from __future__ import annotations

import numpy as np
import pytest

from smampc.codegen import (
    CompiledController,
    build_cortex_m4,
    build_host,
    generate,
    parse_replay_output,
    reference_step_function,
    run_qemu,
)
from tests.conftest import require_tool
from tests.test_codegen import NW, _c_run, _trace

N = 200


@pytest.fixture(scope="module")
def cross_runs(tmp_path_factory):
    require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    require_tool("gcc")
    step, man = reference_step_function(nw=NW)
    y, w = _trace(17, N, bad=True)
    root = tmp_path_factory.mktemp("cross")
    out = {}
    for prec in ("double", "float"):
        g = generate(step, man, root / f"gen_{prec}", precision=prec)
        cb = build_cortex_m4(g.out_dir, root / f"arm_{prec}", y, w)
        text = run_qemu(cb.elf, timeout=90)
        host = build_host(g.out_dir, root / f"host_{prec}", compiler="gcc", replay=False)
        ctl = CompiledController(host.shared_library, g.manifest)
        out[prec] = {"build": cb, "text": text, "rows": parse_replay_output(text),
                     "host": _c_run(ctl, y, w)}
    return out


def test_qemu_run_completes(cross_runs):
    for prec, run in cross_runs.items():
        assert "# done" in run["text"]
        real = 8 if prec == "double" else 4
        assert f"real_bytes={real}" in run["text"]
        assert run["rows"].shape == (N, 2 + 9)
        assert np.all(run["rows"][:, 1] == 0)  # every step SMAMPC_OK


def test_double_on_m4_matches_host(cross_runs):
    rows = cross_runs["double"]["rows"]
    u_host, x_host, _ = cross_runs["double"]["host"]
    scale_u = np.maximum(np.abs(u_host), 1e-3)
    assert np.max(np.abs(rows[:, 0] - u_host) / scale_u) <= 1e-9
    scale_x = np.maximum(np.abs(x_host), 1e-3)
    assert np.max(np.abs(rows[:, 2:] - x_host) / scale_x) <= 1e-9


def test_float_on_m4_close_to_host_float_and_double(cross_runs):
    rows = cross_runs["float"]["rows"]
    u_f, x_f, _ = cross_runs["float"]["host"]
    u_d, _, _ = cross_runs["double"]["host"]
    # IEEE single on both sides, no contraction under -std=c99: the same to a few ulps
    np.testing.assert_allclose(rows[:, 0], u_f, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(rows[:, 2:4], x_f[:, :2], rtol=1e-4, atol=1e-5)
    assert np.max(np.abs(rows[:, 0] - u_d)) <= 1e-4


def test_sizes_reported(cross_runs, capsys):
    sizes = {p: r["build"].controller_size for p, r in cross_runs.items()}
    for prec, s in sizes.items():
        assert s.data == 0 and s.bss == 0  # no static RAM in the controller
        assert 0 < s.text < 64 * 1024
        e = cross_runs[prec]["build"].elf_size
        with capsys.disabled():
            print(f"\n[cortex-m4f {prec}] smampc.o text={s.text} data={s.data} bss={s.bss}; "
                  f"test ELF text={e.text} data={e.data} bss={e.bss}")
    assert sizes["float"].text < sizes["double"].text  # soft-double costs flash
