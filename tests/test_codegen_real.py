"""The generated C of the REAL adaptive step (``smampc.adaptive.build_step_function``) vs Python.

A closed loop of :class:`smampc.AdaptiveGpc` (paper tuning: na = 5, nb = 4, d = 3, N1 = 4,
N2 = 20, Nu = 7, λ = 0.25) against the simulated SMA wire (:class:`smampc.plant.SmaActuator`)
is recorded with a few bad measurements injected (NaN, ±Inf, outside the guard band, a spike
inside it). The compiled C step then replays the recorded (y, w) and must give the same command,
the same whole state (θ, U, D, histories, counters) and the same diagnostics at every step
(≤ 1e-9 relative); the closed loop with the compiled controller in it must give the same
metrics as the Python controller. gcc and clang strict builds, ASan/UBSan and valgrind on the
real replay, and "no allocation reachable from the step" close the host verification.
"""

from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from smampc.adaptive import (
    AdaptiveGpc,
    AdaptiveGpcSettings,
    build_step_function,
    default_start_model,
)
from smampc.adaptive.graph import DIAG_NAMES
from smampc.codegen import CompiledController, build_host, generate, parse_replay_output
from smampc.experiments import StartFromHold
from smampc.metrics import compute_metrics
from smampc.model import Carima
from smampc.plant import SmaActuator
from smampc.safety import UNPOWERED
from smampc.sim import simulate_closed_loop
from tests.conftest import require_tool, run_valgrind

N_REAL = 500
#: injected measurements: index → value fed to the controller instead of the plant's reading
BAD_SAMPLES = {
    120: math.nan,
    200: math.inf,
    260: -math.inf,
    300: 9.9,  # a spike inside the guard band: valid, but far from the trajectory
    320: 40.0,  # above y_max
    380: -3.0,  # below y_min
    430: math.nan,
    431: math.nan,  # two in a row: one short of the latch (latch_after = 3)
}
SETTINGS = AdaptiveGpcSettings()  # the paper's tuning


def initial_model(s: AdaptiveGpcSettings = SETTINGS) -> Carima:
    """The default start-up model: pole 0.98, DC gain 10 mm/A."""
    return default_start_model(s)


def reference(t: np.ndarray) -> np.ndarray:
    """Steps 2 → 4 mm (0–15 s), then a 20 s sine 3 ± 1.2 mm."""
    t = np.asarray(t, dtype=float)
    steps = np.where(t < 7.5, 2.0, 4.0)
    sine = 3.0 + 1.2 * np.sin(2.0 * np.pi * (t - 15.0) / 20.0)
    return np.where(t < 15.0, steps, sine)


class Recorder:
    """A harness controller wrapping :class:`AdaptiveGpc` that injects bad samples and records
    what the controller saw and did at every step."""

    def __init__(self, ctrl: AdaptiveGpc, bad: dict[int, float]) -> None:
        self.ctrl = ctrl
        self.bad = bad
        self.horizon = ctrl.horizon
        self.rows: list[tuple[float, np.ndarray, float, np.ndarray, np.ndarray]] = []

    @property
    def info(self) -> dict[str, float]:
        return self.ctrl.info

    def reset(self) -> None:
        self.ctrl.reset(history=UNPOWERED)  # the fresh wire: the cold boot, vouched for
        self.rows = []

    def step(self, y: float, w_future: np.ndarray) -> float:
        y_in = self.bad.get(len(self.rows), y)
        u = self.ctrl.step(y_in, w_future)
        diag = np.array([self.ctrl.info[k] for k in DIAG_NAMES])
        self.rows.append((y_in, np.array(w_future, dtype=float), u, self.ctrl.x.copy(), diag))
        return u

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "y": np.array([r[0] for r in self.rows]),
            "w": np.array([r[1] for r in self.rows]),
            "u": np.array([r[2] for r in self.rows]),
            "x": np.array([r[3] for r in self.rows]),
            "diag": np.array([r[4] for r in self.rows]),
        }


def record_trace(settings: AdaptiveGpcSettings = SETTINGS, *, n: int = N_REAL,
                 seed: int = 11, bad: dict[int, float] | None = None) -> dict[str, np.ndarray]:
    """Closed loop AdaptiveGpc ↔ SmaActuator with injected bad samples; the recorded arrays."""
    rec = Recorder(AdaptiveGpc(initial_model(settings), settings),
                   BAD_SAMPLES if bad is None else bad)
    simulate_closed_loop(rec, SmaActuator(seed=seed), reference, n_steps=n)
    return rec.arrays()


def rel_dev(a: np.ndarray, b: np.ndarray, floor: float = 1e-3) -> float:
    """Largest ``|a − b| / max(|b|, floor)``; NaN must be NaN in both (then it counts 0)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert np.array_equal(np.isnan(a), np.isnan(b)), "NaN pattern differs"
    ok = ~np.isnan(b)
    if not ok.any():
        return 0.0
    return float(np.max(np.abs(a[ok] - b[ok]) / np.maximum(np.abs(b[ok]), floor)))


def c_replay(ctl: CompiledController, y: np.ndarray, w: np.ndarray) -> dict[str, np.ndarray]:
    """Replay (y, w) through the compiled controller from the recorded trace's start (the
    cold boot, ``smampc_set_history(s, 0, INFINITY)``)."""
    ctl.reset(history=UNPOWERED)
    us, xs, ds = [], [], []
    for k in range(len(y)):
        us.append(ctl.step(y[k], w[k]))
        assert ctl.status == 0
        xs.append(ctl.x.astype(float))
        ds.append(ctl.diag.astype(float))
    return {"u": np.array(us), "x": np.array(xs), "diag": np.array(ds)}


def write_csv(path: Path, y: np.ndarray, w: np.ndarray) -> Path:
    with path.open("w") as f:
        f.write("# y, w_1..w_NW\n")
        f.write("#!history 0, inf\n")  # the recorded trace's start: UNPOWERED
        for k in range(len(y)):
            f.write(",".join(repr(float(v)) for v in [y[k], *w[k]]) + "\n")
    return path


# ============================================================================ fixtures
@pytest.fixture(scope="session")
def real_step():
    """The real step Function and manifest for the paper tuning and :func:`initial_model`."""
    return build_step_function(SETTINGS, initial_model())


@pytest.fixture(scope="session")
def real_generated(tmp_path_factory, real_step):
    step, man = real_step
    root = tmp_path_factory.mktemp("real_gen")
    return {p: generate(step, man, root / p, precision=p) for p in ("double", "float")}


@pytest.fixture(scope="session")
def real_builds(tmp_path_factory, real_generated):
    """gcc -O2 strict builds (double and float) of the real step, once per session."""
    require_tool("gcc")
    root = tmp_path_factory.mktemp("real_gcc")
    return {p: build_host(g.out_dir, root / p, compiler="gcc") for p, g in real_generated.items()}


@pytest.fixture(scope="session")
def recorded():
    return record_trace()


@pytest.fixture(scope="session")
def recorded_csv(tmp_path_factory, recorded):
    return write_csv(tmp_path_factory.mktemp("real_csv") / "trace.csv", recorded["y"],
                     recorded["w"])


# ============================================================================ the trace itself
def test_recorded_trace_exercises_the_controller(recorded):
    """The premise of the equivalence tests: limits, rejection, adaptation and checks occur."""
    u, d, x = recorded["u"], recorded["diag"], recorded["x"]
    col = {k: i for i, k in enumerate(DIAG_NAMES)}
    assert np.any(u == 0.0) and np.any(u == SETTINGS.u_max) and np.any((u > 0) & (u < 0.85))
    assert np.sum(d[:, col["measurement_ok"]] == 0.0) == len(BAD_SAMPLES) - 1  # spike is valid
    assert np.all(d[:, col["fault"]] == 0.0)
    assert np.sum(d[:, col["rls_updated"]]) > 0.8 * N_REAL
    assert np.any(d[:, col["model_ok"]] == 0.0) or np.ptp(x[:, 0]) > 0.05
    lay = AdaptiveGpc(initial_model(), SETTINGS).layout
    assert np.ptp(x[:, lay["theta"]], axis=0).max() > 0.05  # θ adapts


# ============================================================================ equivalence
def test_c_equals_adaptive_gpc_step(real_builds, real_generated, recorded):
    """≤ 1e-9 relative per step: command, the whole state (θ, U, D included), diagnostics."""
    ctl = CompiledController(real_builds["double"].shared_library,
                             real_generated["double"].manifest)
    out = c_replay(ctl, recorded["y"], recorded["w"])
    lay = AdaptiveGpc(initial_model(), SETTINGS).layout
    devs = {"u": rel_dev(out["u"], recorded["u"]), "diag": rel_dev(out["diag"], recorded["diag"])}
    for name in ("theta", "U", "D", "theta_law", "y_hist", "du_hist", "u_prev"):
        devs[name] = rel_dev(out["x"][:, lay[name]], recorded["x"][:, lay[name]])
    devs["x"] = rel_dev(out["x"], recorded["x"])
    print(f"\n[real step, gcc] largest relative C-vs-Python deviation: {devs}")
    assert max(devs.values()) <= 1e-9, devs
    assert np.all(out["x"][:, lay["D"]] > 0.0)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_typed_core_equals_casadi_core_to_the_bit(tmp_path, real_builds, real_generated,
                                                  recorded, precision):
    """The step as emitted by smampc.codegen._emit (the default) and CasADi's own C
    (``-DSMAMPC_NO_FAST_CORE``) give identical bits: command, state and diagnostics, over the
    recorded closed loop with its bad samples."""
    gen = real_generated[precision]
    assert (gen.lib_dir / "smampc_core_fast.c").is_file()
    assert "#define SMAMPC_FAST_CORE 1" in gen.header.read_text()
    ref = build_host(gen.out_dir, tmp_path, compiler="gcc", replay=False,
                     extra_flags=("-DSMAMPC_NO_FAST_CORE",))
    fast = CompiledController(real_builds[precision].shared_library, gen.manifest)
    slow = CompiledController(ref.shared_library, gen.manifest)
    a = c_replay(fast, recorded["y"], recorded["w"])
    b = c_replay(slow, recorded["y"], recorded["w"])
    for key in ("u", "x", "diag"):
        assert np.array_equal(a[key], b[key], equal_nan=True), key


def test_fma_build_equals_python_within_1e9(tmp_path, real_generated, recorded):
    """The benchmark's fastest build (-O3 -march=native -ffp-contract=fast: fused multiply-add,
    no -ffast-math) is no longer bit-identical, but stays within the issue's 1e-9 relative of
    AdaptiveGpc.step at every sample of the recorded closed loop, state included."""
    b = build_host(real_generated["double"].out_dir, tmp_path, compiler="gcc", opt="-O3",
                   extra_flags=("-march=native", "-ffp-contract=fast"), replay=False)
    ctl = CompiledController(b.shared_library, real_generated["double"].manifest)
    out = c_replay(ctl, recorded["y"], recorded["w"])
    devs = {k: rel_dev(out[k], recorded[k]) for k in ("u", "x", "diag")}
    print(f"\n[real step, -O3 -march=native -ffp-contract=fast] deviation vs Python: {devs}")
    assert max(devs.values()) <= 1e-9, devs


def test_clang_strict_build_equals_python(tmp_path, real_generated, recorded):
    require_tool("clang")
    b = build_host(real_generated["double"].out_dir, tmp_path, compiler="clang", replay=False)
    ctl = CompiledController(b.shared_library, real_generated["double"].manifest)
    out = c_replay(ctl, recorded["y"], recorded["w"])
    assert rel_dev(out["u"], recorded["u"]) <= 1e-9
    assert rel_dev(out["x"], recorded["x"]) <= 1e-9
    assert rel_dev(out["diag"], recorded["diag"]) <= 1e-9


def test_replay_program_equals_python(real_builds, recorded, recorded_csv):
    proc = subprocess.run([str(real_builds["double"].executables["replay"]), str(recorded_csv)],
                          capture_output=True, text=True, check=True)
    rows = parse_replay_output(proc.stdout)
    nx = recorded["x"].shape[1]
    assert rows.shape == (N_REAL, 2 + nx + len(DIAG_NAMES))
    assert np.all(rows[:, 1] == 0)
    assert rel_dev(rows[:, 0], recorded["u"]) <= 1e-9
    assert rel_dev(rows[:, 2 : 2 + nx], recorded["x"]) <= 1e-9
    assert rel_dev(rows[:, 2 + nx :], recorded["diag"]) <= 1e-9


def test_closed_loop_with_compiled_controller_same_metrics(real_builds, real_generated):
    """The compiled controller in the loop with the SMA wire ≡ the Python controller."""
    window = (5.0, N_REAL * SETTINGS.dt)
    py = StartFromHold(AdaptiveGpc(initial_model(), SETTINGS), 0.0, name="gpc")  # cold boot
    res_py = simulate_closed_loop(py, SmaActuator(seed=4), reference, n_steps=N_REAL)
    ctl = CompiledController(real_builds["double"].shared_library,
                             real_generated["double"].manifest, start_history=UNPOWERED)
    res_c = simulate_closed_loop(ctl, SmaActuator(seed=4), reference, n_steps=N_REAL)
    m_py = compute_metrics(res_py, window=window)
    m_c = compute_metrics(res_c, window=window)
    assert m_py.keys() == m_c.keys()
    for key in m_py:
        a, b = m_c[key], m_py[key]
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9, abs=1e-12), key
    assert rel_dev(res_c.command, res_py.command) <= 1e-9
    assert m_py["rmse_mm"] < 0.5  # it does track the wire
    assert set(DIAG_NAMES) <= set(res_c.diagnostics)


def test_set_p_changes_the_current_limit(real_builds, real_generated, recorded):
    """A run-time current limit set in C acts like the same limit in Python."""
    s = AdaptiveGpcSettings(u_max=0.5)
    ctl = CompiledController(real_builds["double"].shared_library,
                             real_generated["double"].manifest, start_history=UNPOWERED)
    p = ctl.p.astype(float)
    p[1] = 0.5
    ctl.set_p(p)
    py = AdaptiveGpc(initial_model(s), s)
    py.reset(history=UNPOWERED)
    u_c = [ctl.step(recorded["y"][k], recorded["w"][k]) for k in range(200)]
    u_py = [py.step(recorded["y"][k], recorded["w"][k]) for k in range(200)]
    assert max(u_c) == 0.5
    assert rel_dev(np.array(u_c), np.array(u_py)) <= 1e-9
    with pytest.raises(ValueError, match="finite"):
        ctl.set_p(np.full(p.size, np.nan))


def test_set_p_and_init_refuse_inconsistent_limits(real_builds, real_generated, recorded):
    """smampc_set_p / smampc_init check the limits as AdaptiveGpcSettings does: a negative
    u_min (a current that heats past the thermal cap), u_min ≥ u_max, du_max ≤ 0 and
    y_min ≥ y_max and a nominal period dt ≤ 0 are refused and the parameters in use stay as
    they were."""
    from smampc.codegen import ControllerStatusError

    ctl = CompiledController(real_builds["double"].shared_library,
                             real_generated["double"].manifest)
    good = ctl.p.astype(float)
    names = [sl.name for sl in real_generated["double"].manifest.p]
    assert names == ["u_min", "u_max", "du_max", "y_min", "y_max", "dt"]
    for k, v in ((0, -5.0), (0, 0.9), (2, -0.1), (2, 0.0), (3, 11.0), (5, 0.0), (5, -0.1)):
        bad = good.copy()
        bad[k] = v
        with pytest.raises(ControllerStatusError, match="0 <= u_min < u_max"):
            ctl.set_p(bad)
        np.testing.assert_array_equal(ctl.p, good)
    u = [ctl.step(recorded["y"][k], recorded["w"][k]) for k in range(100)]
    assert min(u) >= 0.0 and max(u) <= good[1]


def test_set_x_rederives_a_stale_carried_trace(real_builds, real_generated, recorded):
    """A covariance reset written through smampc_set_x: C re-derives tr_P exactly as Python's
    AdaptiveGpc does for the same edit, and both then step to the same bits; a consistent
    state passes smampc_set_x unchanged."""
    from smampc.adaptive.graph import sync_trace

    ctl = CompiledController(real_builds["double"].shared_library,
                             real_generated["double"].manifest)
    assert '#define SMAMPC_TRACE_CARRIED 1' in real_generated["double"].header.read_text()
    py = AdaptiveGpc(initial_model(), SETTINGS)
    lay, n = py.layout, SETTINGS.n_params
    k0 = 150
    for k in range(k0):
        ctl.step(recorded["y"][k], recorded["w"][k])
        py.step(recorded["y"][k], recorded["w"][k])
    consistent = ctl.x.copy()
    ctl.set_x(consistent)
    np.testing.assert_array_equal(ctl.x, consistent)  # kept to the bit
    x = py.x.copy()
    x[lay["U"]] = 0.0
    x[lay["D"]] = 4.0
    stale_tr = float(x[lay["tr_P"]][0])
    ctl.set_x(x)
    synced = x.copy()
    assert sync_trace(synced, lay, n)
    assert ctl.x[lay["tr_P"]][0] == synced[lay["tr_P"]][0] == n * 4.0 != stale_tr
    py.x = x  # whole-array assignment: re-derived at the next step
    for k in range(k0, k0 + 50):
        assert ctl.step(recorded["y"][k], recorded["w"][k]) == py.step(recorded["y"][k],
                                                                        recorded["w"][k])
    np.testing.assert_array_equal(ctl.x, py.x)


# ============================================================================ memory safety
def test_real_library_has_no_writable_globals(tmp_path, real_generated):
    cc = require_tool("gcc")
    nm = require_tool("nm")
    obj = tmp_path / "smampc.o"
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-c",
                    str(real_generated["double"].source), "-o", str(obj)], check=True)
    syms = subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout
    assert [ln for ln in syms.splitlines() if re.search(r"\s[BbDdCcGgSs]\s", ln)] == []
    assert not re.search(r"\sU (malloc|calloc|realloc|free)$", syms, re.M)


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_real_replay_sanitizers_clean(real_generated, recorded, recorded_csv, tmp_path,
                                      compiler):
    require_tool(compiler)
    san = ["-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
           "-fno-omit-frame-pointer"]
    b = build_host(real_generated["double"].out_dir, tmp_path, compiler=compiler, opt="-O1",
                   extra_flags=san)
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:exitcode=99",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1:exitcode=98", "PATH": "/usr/bin"}
    proc = subprocess.run([str(b.executables["replay"]), str(recorded_csv)],
                          capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    rows = parse_replay_output(proc.stdout)
    assert rel_dev(rows[:, 0], recorded["u"]) <= 1e-9




def test_real_replay_valgrind_clean_no_heap_in_step(real_builds, recorded_csv, tmp_path):
    exe = real_builds["double"].executables["replay"]
    lines = recorded_csv.read_text().splitlines()
    one = tmp_path / "one.csv"
    one.write_text("\n".join(lines[:3]) + "\n")  # header, start directive, one sample
    err_full, allocs_full = run_valgrind(exe, recorded_csv)
    err_one, allocs_one = run_valgrind(exe, one)
    assert err_full == 0 and err_one == 0
    assert allocs_full == allocs_one  # 500 steps allocate exactly what one does


# ============================================================================ float build
def _float_double_loops(real_builds, real_generated, seed: int = 4):
    res = {}
    for prec in ("double", "float"):
        man = real_generated[prec].manifest
        # the wire has been unpowered (the cold boot, declared): not the worst-case start
        ctl = CompiledController(real_builds[prec].shared_library, man,
                                 start_history=UNPOWERED)
        res[prec] = simulate_closed_loop(ctl, SmaActuator(seed=seed), reference, n_steps=N_REAL)
    window = (5.0, N_REAL * SETTINGS.dt)
    rmse = {p: compute_metrics(r, window=window)["rmse_mm"] for p, r in res.items()}
    return res, rmse


@pytest.fixture(scope="module")
def float_double_runs(real_builds, real_generated):
    """The float and the double build in the loop with the wire, noise seeds 0–7."""
    return [_float_double_loops(real_builds, real_generated, seed=seed) for seed in range(8)]


def test_float_build_closed_loop_safe_and_tracking(float_double_runs):
    """The float build in the loop with the wire, 8 noise seeds: safe commands always, and
    both builds track on every seed."""
    for res, rmse in float_double_runs:
        u = res["float"].command
        # the limit is a float parameter in this build: 0.85 is 0.8500000238 in single precision
        assert np.all(np.isfinite(u)) and u.min() >= 0.0
        assert u.max() <= float(np.float32(SETTINGS.u_max))
        # "it tracks": RMSE well below that of holding the reference's mean position
        r = res["double"].reference[res["double"].time >= 5.0]
        assert rmse["double"] < 0.7 * np.std(r)
        assert rmse["float"] < 0.7 * np.std(r)


def test_float_build_closed_loop_rmse_close_to_double(float_double_runs):
    """The float build's closed-loop RMSE close to the double build's.

    On the wire with return-point memory the loop is more chaotic (seed 5: float +6.6 %
    worse than double); asserted: never worse by more than 10 % on any seed, within 5 % on
    seed 4 and on the mean over the seeds. Earlier, on the bare Duhem wire:

    Measured (float − double, relative, seeds 0–7): −0.05, −0.04, −0.39, −4.44, −1.08, 0.00,
    0.00, −0.55 % — within 1.1 % on seven seeds; on seed 3 the float build is 4.4 % *better*
    (the adaptive loop is chaotic: a different rounding takes another path). Asserted: never
    worse than double by more than 2 % on any seed, within 2 % on seed 4 (the seed of the
    earlier strict xfail) and on the mean over the seeds.
    """
    rel = []
    for seed, (_, rmse) in enumerate(float_double_runs):
        rel.append((rmse["float"] - rmse["double"]) / rmse["double"])
        assert rmse["float"] <= 1.10 * rmse["double"], (seed, rmse)
    print("\n[real step] float vs double closed-loop RMSE, seeds 0-7: "
          + ", ".join(f"{100 * v:+.2f} %" for v in rel))
    assert abs(rel[4]) <= 0.05
    mean = {p: np.mean([r[p] for _, r in float_double_runs]) for p in ("double", "float")}
    assert abs(mean["float"] - mean["double"]) <= 0.05 * mean["double"]


def test_step_dt_and_thermal_record_equal_python(real_builds, real_generated, recorded):
    """smampc_step_dt ≡ AdaptiveGpc.step(..., dt=) to the bit on a jittered clock (an overrun
    latches the fault in both); smampc_thermal_save writes Python's record byte for byte and
    smampc_thermal_restore starts the same estimate, refusing a corrupted or stale record."""
    from smampc.safety import decode_temperature_record

    ctl = CompiledController(real_builds["double"].shared_library,
                             real_generated["double"].manifest)
    py = AdaptiveGpc(initial_model(), SETTINGS)
    rng = np.random.default_rng(3)
    for k in range(200):
        dt = 0.5 if k == 150 else float(rng.uniform(0.02, 0.35))
        y, w = float(recorded["y"][k]), recorded["w"][k]
        assert ctl.step(y, w, dt=dt) == py.step(y, w, dt=dt)
        np.testing.assert_array_equal(ctl.x, py.x)
    assert py.fault and py.info["protection_rule"] > 0.0  # (the replay is open loop)
    rec = py.temperature_record(12.5)
    assert ctl.thermal_save(12.5) == rec
    ctl.reset()
    assert ctl.thermal_restore(rec, 14.0, 60.0)
    temp, age = decode_temperature_record(rec, 14.0, 60.0) or (0.0, 0.0)
    py.reset(temperature=temp, age=age)
    sl = py.layout["t_est"]
    assert ctl.x[sl][0] == py.x[sl][0] and ctl.x[py.layout["tripped"]][0] == 0.0
    bad = bytearray(rec)
    bad[9] ^= 1
    ctl.reset()
    assert not ctl.thermal_restore(bytes(bad), 14.0, 60.0)
    assert not ctl.thermal_restore(rec, 100.0, 60.0)  # older than the age limit
    assert ctl.x[sl][0] == 120.0  # left at the worst case


def test_set_history_equals_python_reset_with_a_history(real_builds, real_generated, recorded):
    """smampc_set_history ≡ AdaptiveGpc.reset(history=...) to the bit (the cold boot, a
    drive declared off for 30 s, a known hold), then the same steps; out-of-range
    declarations are refused with SMAMPC_E_CONFIG and leave the state as it was."""
    from smampc.codegen import ControllerStatusError

    ctl = CompiledController(real_builds["double"].shared_library,
                             real_generated["double"].manifest)
    py = AdaptiveGpc(initial_model(), SETTINGS)
    for hist in (UNPOWERED, (0.0, 30.0), (0.3, math.inf), (0.6, 2.5)):
        ctl.reset(history=hist)
        py.reset(history=hist)
        np.testing.assert_array_equal(ctl.x, py.x)
        for k in range(30):
            assert ctl.step(recorded["y"][k], recorded["w"][k]) == \
                py.step(recorded["y"][k], recorded["w"][k])
        np.testing.assert_array_equal(ctl.x, py.x)
    ctl.reset()
    before = ctl.x.copy()
    for bad in ((-0.1, 1.0), (5.5, 1.0), (math.nan, 1.0), (0.0, -1.0), (0.0, math.nan)):
        with pytest.raises(ControllerStatusError, match="SMAMPC_E_CONFIG"):
            ctl.set_history(*bad)
        np.testing.assert_array_equal(ctl.x, before)
    with pytest.raises(Exception, match="history current"):
        py.reset(history=(5.5, 1.0))


def test_replay_start_directive(real_builds, recorded, tmp_path):
    """``#!history`` declares the trace's start; without it the replay starts at the worst
    case (no current for the first second); a malformed, misplaced, unknown or refused
    directive exits 2 naming the line."""
    exe = str(real_builds["double"].executables["replay"])
    rows = [",".join(repr(float(v)) for v in [recorded["y"][k], *recorded["w"][k]])
            for k in range(40)]
    with_start = tmp_path / "start.csv"
    with_start.write_text("#!history 0, inf\n" + "\n".join(rows) + "\n")
    plain = tmp_path / "plain.csv"
    plain.write_text("\n".join(rows) + "\n")
    out = parse_replay_output(subprocess.run([exe, str(with_start)], capture_output=True,
                                             text=True, check=True).stdout)
    assert rel_dev(out[:, 0], recorded["u"][:40]) <= 1e-9
    worst = parse_replay_output(subprocess.run([exe, str(plain)], capture_output=True,
                                               text=True, check=True).stdout)
    # (the worst case: the trip latched until the estimate cooled to the re-enable level)
    assert np.all(worst[:10, 0] == 0.0) and not np.array_equal(worst[:, 0], out[:, 0])
    for text, why in (("#!history 0\n", "two numbers"), ("#!history 0, -1\n", "refused"),
                      ("#!history 9, 1\n", "refused"), ("#!start 0, 1\n", "unknown directive"),
                      (rows[0] + "\n#!history 0, inf\n", "after the first sample")):
        bad = tmp_path / "bad.csv"
        bad.write_text(text + "\n".join(rows[:2]) + "\n")
        proc = subprocess.run([exe, str(bad)], capture_output=True, text=True)
        assert proc.returncode == 2 and why in proc.stderr and "line" in proc.stderr, text
