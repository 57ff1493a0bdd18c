"""Invalid inputs raise named errors, not raw Python/numpy ones (review findings 1–4).

Every message names the parameter, the value and the allowed range; the command line answers
an invalid argument with one line on stderr and exit code 2.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smampc._lib.validation import check_finite, check_int, check_range
from smampc.adaptive import AdaptiveGpcSettings
from smampc.cli import main
from smampc.gpc import N2_MAX, NU_MAX, Gpc, GpcSettings, gpc_graph
from smampc.gpc.constrained import ConstrainedGpc, SoftOutputBand
from smampc.identification import ArxIdentifier, SafetyNets, TraceBound, batch_arx
from smampc.model import Carima
from smampc.plant import SmaActuator


# ============================================================ 1. non-numeric settings
@pytest.mark.parametrize("bad", ["x", "0.5", None, True, 1 + 2j, [0.5], object()])
def test_check_range_names_parameter_value_and_range_for_non_numbers(bad: object) -> None:
    with pytest.raises(TypeError) as info:
        check_range("du_max", bad, 0.0, lo_open=True, finite=False)
    assert str(info.value) == (
        f"du_max={bad!r} must be a real number in the allowed range (0, inf]"
    )


def test_check_range_keeps_the_numeric_out_of_range_message() -> None:
    with pytest.raises(ValueError) as info:
        check_range("forgetting", 1.5, 0.0, 1.0, lo_open=True)
    assert str(info.value) == "forgetting=1.5 is outside the allowed range (0, 1]"
    with pytest.raises(ValueError) as info:
        check_range("dt", math.nan, 0.0, lo_open=True)
    assert str(info.value) == "dt=nan is not a number; the allowed range is (0, inf]"
    # finite=True (the default) refuses inf at an unbounded end, in the usual format
    with pytest.raises(ValueError) as info:
        check_range("kp", math.inf, 0.0)
    assert str(info.value) == "kp=inf must be finite; the allowed range is [0, inf]"
    # finite=False: inf is inside (0, inf], still not at an open end
    assert check_range("limit", math.inf, 0.0, lo_open=True, finite=False) == math.inf
    with pytest.raises(ValueError, match=r"limit=inf is outside the allowed range \(0, inf\)"):
        check_range("limit", math.inf, 0.0, lo_open=True, hi_open=True, finite=False)
    assert check_range("x", np.float32(0.25), 0.0, 1.0) == 0.25
    assert check_range("x", np.int64(3), 0.0) == 3.0


def test_check_finite_and_check_int_name_the_range() -> None:
    with pytest.raises(TypeError, match=r"^start='x' must be a real number in the allowed range"):
        check_finite("start", "x")
    with pytest.raises(ValueError, match=r"^start=inf must be finite"):
        check_finite("start", math.inf)
    for bad in ("3", None, 3.0, True):
        with pytest.raises(TypeError) as info:
            check_int("n2", bad, 1, 200)
        assert str(info.value) == f"n2={bad!r} must be an integer in the allowed range [1, 200]"
    with pytest.raises(ValueError, match=r"^n2=0 is outside the allowed range \[1, inf\]$"):
        check_int("n2", 0, 1)


@pytest.mark.parametrize(
    ("make", "text"),
    [
        (lambda: TraceBound(t_max="x"),
         "t_max='x' must be a real number in the allowed range (0, inf)"),
        (lambda: TraceBound(t_max=None),
         "t_max=None must be a real number in the allowed range (0, inf)"),
        (lambda: TraceBound(t_min="x"),
         "t_min='x' must be a real number in the allowed range [0, inf]"),
        (lambda: SafetyNets(max_abs_regressor="x"),
         "max_abs_regressor='x' must be a real number in the allowed range (0, inf]"),
        (lambda: SafetyNets(max_abs_target=None),
         "max_abs_target=None must be a real number in the allowed range (0, inf]"),
        (lambda: SafetyNets(dead_zone="x"),
         "dead_zone='x' must be a real number in the allowed range [0, inf]"),
        (lambda: SoftOutputBand(lower="x", upper=1.0),
         "lower='x' must be a real number in the allowed range [-inf, inf]"),
        (lambda: ArxIdentifier(2, 2, dt=0.1, y_range=("a", 1.0)),
         "y_range[0]='a' must be a real number in the allowed range [-inf, inf]"),
        (lambda: AdaptiveGpcSettings(forgetting="x"),
         "forgetting='x' must be a real number in the allowed range (0, 1]"),
        (lambda: AdaptiveGpcSettings(n2="20"),
         "n2='20' must be an integer in the allowed range"),
    ],
)
def test_settings_classes_name_non_numeric_values(make, text: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(TypeError) as info:
        make()
    assert str(info.value).startswith(text)


def test_numeric_settings_still_work_and_keep_their_messages() -> None:
    assert TraceBound(t_min=0.05, t_max=30.0).t_max == 30.0
    with pytest.raises(ValueError, match=r"t_max=5 is outside the allowed range \(5, inf\)"):
        TraceBound(t_min=5.0, t_max=5.0)
    with pytest.raises(ValueError, match=r"t_max=inf is outside the allowed range \(0, inf\)"):
        TraceBound(t_max=math.inf)
    assert SafetyNets(max_abs_regressor=math.inf).max_abs_regressor == math.inf
    with pytest.raises(ValueError, match=r"max_abs_target=0 is outside the allowed range "
                       r"\(0, inf\]"):
        SafetyNets(max_abs_target=0.0)
    with pytest.raises(ValueError, match=r"max_abs_target=nan is not a number"):
        SafetyNets(max_abs_target=math.nan)
    band = SoftOutputBand(lower=-math.inf, upper=6.0)
    assert (band.lower, band.upper) == (-math.inf, 6.0)
    with pytest.raises(ValueError, match="lower=nan is not a number"):
        SoftOutputBand(lower=math.nan, upper=6.0)
    with pytest.raises(ValueError, match=r"y_range=.*must satisfy low < high"):
        ArxIdentifier(2, 2, dt=0.1, y_range=(1.0, 0.0))


# ============================================================ 2. seeds and the command line
@pytest.mark.parametrize(("seed", "kind"), [(-1, ValueError), (1.5, TypeError), ("3", TypeError)])
def test_actuator_seed_is_validated(seed: object, kind: type[Exception]) -> None:
    with pytest.raises(kind, match=rf"seed={seed!r}.*allowed range \[0, inf\]"):
        SmaActuator(seed=seed)  # type: ignore[arg-type]


def test_actuator_accepts_none_and_numpy_integer_seeds() -> None:
    a, b = SmaActuator(seed=np.int64(7)), SmaActuator(seed=7)
    assert a.step(0.3) == b.step(0.3)  # the same noise: bit-identical measurements
    SmaActuator(seed=None)


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["plant", "--seed", "-1"], "smampc plant: seed=-1 is outside the allowed range [0, inf]"),
        (["reproduce", "--seed", "-5"],
         "smampc reproduce: seed=-5 is outside the allowed range [0, inf]"),
        (["robustness", "--n", "1", "--scheduler", "nope"],
         "smampc robustness: scheduler='nope' is not a Dask scheduler address"),
        (["robustness", "--n", "1", "--connect-timeout", "0"],
         "smampc robustness: connect_timeout=0 is outside the allowed range (0, inf]"),
    ],
)
def test_cli_reports_invalid_arguments_in_one_line_with_exit_code_2(
    argv: list[str], text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(text)
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()  # nothing written


def _closed_port() -> int:
    """A local TCP port nobody listens on (bound, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
    return port


def test_cli_unreachable_scheduler_is_one_line_and_exit_code_2(tmp_path: Path) -> None:
    address = f"tcp://127.0.0.1:{_closed_port()}"
    proc = subprocess.run(
        [sys.executable, "-m", "smampc.cli", "robustness", "--n", "1", "--scheduler", address,
         "--connect-timeout", "0.5", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(
        f"smampc robustness: scheduler='{address}': no Dask scheduler answered within 0.5 s"
    ), proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


# ============================================================ 3. uninformative data
def test_batch_arx_on_all_zero_data_says_the_data_are_not_informative() -> None:
    z = np.zeros(60)
    with pytest.raises(ValueError, match=r"batch_arx: the data u, y are not informative for "
                       r"na=2, nb=2, delay=1: .* rank 0 < 4 parameters"):
        batch_arx(z, z, 2, 2, delay=1, dt=0.1)


def test_batch_arx_on_constant_input_or_output_names_the_rank(rng: np.random.Generator) -> None:
    noise = rng.normal(size=60)
    with pytest.raises(ValueError, match=r"not informative.*rank 2 < 4"):
        batch_arx(np.full(60, 0.4), noise, 2, 2, dt=0.1)  # constant input: Δu ≡ 0
    with pytest.raises(ValueError, match=r"not informative.*rank 2 < 4"):
        batch_arx(noise, np.full(60, 3.0), 2, 2, dt=0.1)  # constant output: Δy ≡ 0
    with pytest.raises(ValueError, match=r"not informative: the target Δy .* does not vary"):
        batch_arx(noise, np.full(60, 3.0), 0, 2, dt=0.1)  # full-rank Φ, nothing to fit


# ============================================================ 4. horizon maxima
M = Carima([1.0, -0.8], [0.4, 0.6], delay=1, dt=1.0)


def test_horizon_maxima_are_enforced_with_a_named_error() -> None:
    with pytest.raises(ValueError, match=rf"^n2={N2_MAX + 1} is outside the allowed range "
                       rf"\[1, {N2_MAX}\]"):
        Gpc(M, n1=1, n2=N2_MAX + 1, nu=1, move_weight=0.1)
    with pytest.raises(ValueError, match=rf"^nu={NU_MAX + 1} is outside the allowed range "
                       rf"\[1, {NU_MAX}\]"):
        Gpc(M, n1=1, n2=N2_MAX, nu=NU_MAX + 1, move_weight=0.1)
    with pytest.raises(ValueError, match=rf"n2={N2_MAX + 1} is outside"):
        ConstrainedGpc(M, n1=1, n2=N2_MAX + 1, nu=1, move_weight=0.1)
    with pytest.raises(ValueError, match=rf"nu={NU_MAX + 1} is outside"):
        ConstrainedGpc(M, n1=1, n2=N2_MAX, nu=NU_MAX + 1, move_weight=0.1)
    with pytest.raises(ValueError, match=rf"nu={NU_MAX + 1} is outside"):
        gpc_graph(1, 2, 1, 1, N2_MAX, NU_MAX + 1, 0.1)
    with pytest.raises(ValueError, match="n2=1000 is outside"):
        GpcSettings(1, 2, 1, 1, 1000, 1, 0.1)
    # below the cap, the natural bound nu ≤ n2 − n1 + 1 still reads as before
    with pytest.raises(ValueError, match=r"^nu=6 is outside the allowed range \[1, 5\]$"):
        GpcSettings(1, 2, 1, 1, 5, 6, 0.1)
    # a maximal prediction horizon with a short control horizon builds quickly
    assert Gpc(M, n1=1, n2=N2_MAX, nu=1, move_weight=0.1).G.shape == (N2_MAX, 1)
