"""Command-line ergonomics and documented numbers: ``python -m smampc``, ``--help`` texts,
the supervisor's sample-period check and the plant convection figures quoted by ThermalModel."""

from __future__ import annotations

import argparse
import math
import subprocess
import sys

import numpy as np
import pytest

from smampc.cli import build_parser, main
from smampc.plant import SmaParameters
from smampc.plant.physics import FLOAT_OPS, air_convection_coefficient, radiation_coefficient
from smampc.safety import (
    Supervised,
    Supervisor,
    SupervisorSettings,
    ThermalModel,
    WatchdogSettings,
    wrap,
)

SUBCOMMANDS = ("plant", "reproduce", "bound", "codegen", "robustness", "run", "identify", "hil")


# ================================================================== python -m smampc
def _python_m_smampc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "smampc", *args], capture_output=True,
                          text=True, timeout=60, check=False)


def test_python_m_smampc_help_lists_subcommands() -> None:
    proc = _python_m_smampc("--help")
    assert proc.returncode == 0, proc.stderr
    for name in SUBCOMMANDS:
        assert name in proc.stdout


def test_python_m_smampc_reports_invalid_arguments_like_the_script() -> None:
    proc = _python_m_smampc("codegen")
    assert proc.returncode == 2
    assert "--out" in proc.stderr


# ======================================================================= --help texts
@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_subcommand_help_shows_defaults(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "default" in out
    # a one-line description under the usage, not just the option list
    assert out.split("\n\n")[1].strip().endswith(".")


def test_every_subcommand_and_option_is_documented() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    assert set(helps) == set(SUBCOMMANDS)
    for name, p in sub.choices.items():
        assert helps[name] and p.description, name
        for action in p._actions:
            assert action.help, f"{name} {action.option_strings} has no help text"


def test_robustness_help_mentions_synchronous_and_timeout(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from smampc.experiments.robustness import CONNECT_TIMEOUT

    with pytest.raises(SystemExit):
        main(["robustness", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert '"synchronous"' in out
    assert "master seed" in out
    assert f"({CONNECT_TIMEOUT:g} s)" in out


def test_codegen_help_documents_precision(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["codegen", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "C floating type of the generated code (default: double)" in out
    assert "(default: None)" not in out  # --out is required, it has no default


# ================================================================ supervisor and dt
class _Hold:
    """A controller that always requests the same current."""

    horizon = 1

    def reset(self) -> None:
        pass

    def step(self, y: float, w_future: np.ndarray) -> float:
        return 0.3


@pytest.mark.parametrize("dt", [0.1, 0.35])
def test_wrap_accepts_dt_up_to_max_age(dt: float) -> None:
    sup = Supervisor()
    assert sup.settings.watchdog.max_age == 0.35
    wrapped = wrap(_Hold(), sup, dt=dt)
    assert wrapped.dt == dt
    u = wrapped.step(2.0, np.zeros(1))
    assert math.isfinite(u) and 0.0 <= u <= 0.3


def test_wrap_refuses_dt_longer_than_max_age() -> None:
    with pytest.raises(ValueError, match=r"dt=1 s.*max_age=0\.35 s.*allowed range is \(0, 0\.35\]"):
        wrap(_Hold(), Supervisor(), dt=1.0)
    with pytest.raises(ValueError, match="max_age"):
        Supervised(_Hold(), Supervisor(), dt=1.0)


def test_longer_max_age_admits_longer_dt() -> None:
    sup = Supervisor(SupervisorSettings(watchdog=WatchdogSettings(max_age=2.0)))
    assert wrap(_Hold(), sup, dt=1.0).dt == 1.0


# ================================================ plant convection quoted by ThermalModel
def _plant_h(temperature: float, t_amb: float = 25.0) -> float:
    p = SmaParameters().physics_values()
    p["t_amb"] = t_amb
    h_conv = air_convection_coefficient(FLOAT_OPS, p, temperature)
    return float(p["h_scale"] * h_conv + radiation_coefficient(FLOAT_OPS, p, temperature))


@pytest.mark.parametrize(
    ("temperature", "t_amb", "h_doc"),
    [(30.0, 25.0, 51.1), (60.0, 25.0, 60.3), (80.0, 25.0, 63.7), (120.0, 25.0, 69.1),
     (60.0, 40.0, 58.7)],
)
def test_thermal_docstring_quotes_the_plant_h(temperature: float, t_amb: float,
                                              h_doc: float) -> None:
    h = _plant_h(temperature, t_amb)
    assert h == pytest.approx(h_doc, abs=0.05)
    assert f"{h_doc:.1f}" in (ThermalModel.__doc__ or "")


def test_plant_h_crosses_the_model_h_where_documented() -> None:
    params = SmaParameters()
    model = ThermalModel.from_parameters(params)
    h_model = model.conductance / (math.pi * params.diameter)
    assert h_model == pytest.approx(60.0)
    # documented crossing: ≈ 58.4 °C at ambient 25 °C, ≈ 65.4 °C at ambient 40 °C
    for t_amb, cross in ((25.0, 58.4), (40.0, 65.4)):
        below = np.linspace(t_amb + 0.5, cross - 0.1, 50)
        above = np.linspace(cross + 0.1, 120.0, 50)
        assert all(_plant_h(t, t_amb) < h_model for t in below)
        assert all(_plant_h(t, t_amb) > h_model for t in above)
