"""libFuzzer on the generated REAL adaptive step (clang ``-fsanitize=fuzzer,address,undefined``).

The harness ``templates/fuzz/fuzz_step.c`` feeds sequences of measurements (plausible, raw bit
patterns, NaN/±Inf/±1e308, frozen), reference changes and run-time limit changes, from the
initial or a warmed-up adapted state, and aborts on any invariant failure: command finite and
within ``[u_min, u_max]``, status OK, every state value finite, ``D > 0``. 10⁶ runs must end
with 0 crashes; a deliberately broken library must be caught (negative control).
"""

from __future__ import annotations

import os
import shutil

import pytest

from smampc.adaptive import build_step_function
from smampc.codegen import build_constrained_step_function, build_fuzzer, generate, run_fuzzer
from tests.conftest import require_tool
from tests.test_codegen_real import SETTINGS, initial_model

#: CI budget: issue 8 asks for ≥ 1e6 runs; SMAMPC_FUZZ_RUNS raises it for longer campaigns
FUZZ_RUNS = max(1_000_000, int(os.environ.get("SMAMPC_FUZZ_RUNS", "0") or 0))


@pytest.fixture(scope="module")
def fuzz_gen(tmp_path_factory):
    require_tool("clang")
    step, man = build_step_function(SETTINGS, initial_model())
    return generate(step, man, tmp_path_factory.mktemp("fuzz") / "gen")


def test_fuzz_real_step_1e6_runs(fuzz_gen, tmp_path):
    exe = build_fuzzer(fuzz_gen.out_dir, tmp_path / "build")
    res = run_fuzzer(exe, runs=FUZZ_RUNS, max_len=48, seed=1, timeout=600.0,
                     corpus_dir=tmp_path / "corpus")
    print(f"\n[fuzz] {res.runs} runs in {res.seconds:.1f} s "
          f"({res.runs / res.seconds:.0f}/s), crashed={res.crashed}")
    assert not res.crashed, res.log[-4000:]
    assert res.runs == FUZZ_RUNS
    assert "invariant failed" not in res.log
    assert not list((tmp_path / "build").glob("crash-*"))


def test_fuzz_constrained_step(tmp_path):
    """The current-limited variant (active-set QP, fallbacks) under the same harness, with
    the current limit changed at run time: 2·10⁵ runs, 0 crashes."""
    require_tool("clang")
    step, man = build_constrained_step_function(SETTINGS, initial_model())
    g = generate(step, man, tmp_path / "gen")
    exe = build_fuzzer(g.out_dir, tmp_path / "build")
    res = run_fuzzer(exe, runs=200_000, max_len=48, seed=2, timeout=300.0)
    print(f"\n[fuzz constrained] {res.runs} runs in {res.seconds:.1f} s, crashed={res.crashed}")
    assert not res.crashed, res.log[-4000:]
    assert res.runs == 200_000


def test_fuzz_harness_catches_a_broken_library(fuzz_gen, tmp_path):
    """Negative control: a library whose command overshoots u_max by 1 mA is caught."""
    src = tmp_path / "broken"
    shutil.copytree(fuzz_gen.out_dir, src)
    c = (src / "lib" / "smampc.c").read_text()
    needle = "  s->u = u;\n  return u;\n}"
    assert needle in c
    (src / "lib" / "smampc.c").write_text(c.replace(needle, "  s->u = u;\n  return u + 1e-3;\n}"))
    exe = build_fuzzer(src, tmp_path / "build")
    res = run_fuzzer(exe, runs=20_000, max_len=48, seed=1, timeout=120.0)
    assert res.crashed
    assert "invariant failed" in res.log and "outside [u_min, u_max]" in res.log
