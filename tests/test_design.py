"""Design once, deploy that design: the TOML design file, and C ≡ Python from one file."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from smampc.adaptive import AdaptiveGpcSettings
from smampc.codegen import CompiledController, build_host
from smampc.codegen._cli import codegen_main
from smampc.design import Design, DesignError, load_design, loads_design, save_design
from smampc.identification import SafetyNets
from smampc.model import Carima
from tests.conftest import require_tool


def _design() -> Design:
    settings = AdaptiveGpcSettings(n2=15, nu=4, move_weight=0.6, u_max=0.7, du_max=4.0,
                                   forgetting=0.97,
                                   nets=SafetyNets.sma_default(5, covariance="trace"))
    model = Carima([1.0, -0.95, 0.1, 0.0, 0.0, 0.0], [0.2, 0.3, 0.0, 0.0], delay=3, dt=0.1)
    return Design(settings, model)


def test_round_trip_is_exact(tmp_path: Path) -> None:
    d = _design()
    path = save_design(d, tmp_path / "design.toml")
    back = load_design(path)
    assert back.controller == d.controller
    assert back.model is not None and d.model is not None
    np.testing.assert_array_equal(back.model.a, d.model.a)
    np.testing.assert_array_equal(back.model.b, d.model.b)
    assert back.to_toml() == d.to_toml()
    assert "du_max = 4.0" in path.read_text()
    # infinities and None survive: the defaults have du_max = inf and thermal = None
    default = loads_design(Design().to_toml())
    assert math.isinf(default.controller.du_max) and default.controller == AdaptiveGpcSettings()


def test_partial_file_takes_defaults() -> None:
    d = loads_design("[controller]\nn2 = 12\nnu = 3\n")
    assert d.controller == dataclasses.replace(AdaptiveGpcSettings(), n2=12, nu=3)
    assert d.model is None and d.start_model.na == 5


@pytest.mark.parametrize(("text", "match"), [
    ("[controller]\nn3 = 4\n", r"unknown key\(s\) \['n3'\]"),
    ("[control]\n", r"unknown table"),
    ("[controller]\nnu = 40\n", r"nu=40 is outside the allowed range"),
    ("[controller]\nn2 = \n", r"not valid TOML"),
    ("[model]\na = [1.0]\n", r"\[model\] needs 'b'"),
    ("[controller]\nna = 'none'\n", r"controller.na cannot be 'none'"),
    ("[model]\na = [1.0, -0.9]\nb = [0.1]\n", r"model has \(na, nb, delay\)"),
])
def test_bad_files_name_the_key(text: str, match: str) -> None:
    with pytest.raises(DesignError, match=match):
        loads_design(text, source="d.toml")


def test_missing_file_is_a_design_error(tmp_path: Path) -> None:
    with pytest.raises(DesignError, match="cannot be read"):
        load_design(tmp_path / "nope.toml")


def test_codegen_from_the_file_equals_the_python_controller(tmp_path: Path) -> None:
    """The C generated from a design file and Design.make_controller() agree to the bit."""
    require_tool("gcc")
    d = _design()
    path = save_design(d, tmp_path / "design.toml")
    assert codegen_main(tmp_path / "gen", config=path) == 0
    build = build_host(tmp_path / "gen", tmp_path / "build", compiler="gcc", replay=False)
    c = CompiledController(build.shared_library, source_dir=tmp_path / "gen")
    py = load_design(path).make_controller()
    rng = np.random.default_rng(11)
    nw = py.horizon + 1
    levels = np.repeat(rng.uniform(1.0, 4.0, 8), 40)
    pos, diffs = 0.5, []
    for k in range(300):
        w = levels[k:k + nw] if k + nw <= levels.size else np.full(nw, levels[-1])
        y = pos + rng.normal(0.0, 0.005)
        u_py = py.step(y, w)
        u_c = c.step(y, w)
        diffs.append(u_py - u_c)
        pos = 0.95 * pos + 0.4 * u_py
    assert np.all(np.array(diffs) == 0.0)
    # the file's tuning reached the C: its horizon (n2 = 15) and current limit (0.7 A)
    assert c.manifest.nw == py.horizon + 1 == 16
    assert 0.7 in c.manifest.p0.tolist()


def test_codegen_config_refuses_constrained(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = save_design(Design(), tmp_path / "d.toml")
    assert codegen_main(tmp_path / "gen", config=path, constrained=True) == 2
    assert "--config" in capsys.readouterr().err


# ---------------------------------------------------------------- --config for the experiments
def test_reproduce_and_robustness_take_the_design(tmp_path: Path, monkeypatch) -> None:
    """``--config`` reaches the suite and the study: the rig's dt and current limit, the
    identified orders and the GPC's settings are the design's (identification run once)."""
    from smampc import cli
    from smampc.experiments import QUICK_IDENTIFICATION
    from smampc.experiments import reproduce as rep
    from smampc.experiments import robustness as rob
    from smampc.experiments.identify import identify_rig

    d = _design()
    path = save_design(d, tmp_path / "design.toml")
    params, ident, gs = load_design(path).experiment_inputs(QUICK_IDENTIFICATION)
    assert (params.dt, params.i_max) == (0.1, 0.7)
    assert (ident.na, ident.nb, ident.delay) == (5, 4, 3) and gs == d.controller
    assert ident.n_samples == QUICK_IDENTIFICATION.n_samples
    rig = identify_rig(params, settings=ident, gpc_settings=gs)
    assert rig.gpc_settings == d.controller  # what the experiments' GPC runs with
    seen: dict[str, object] = {}

    def fake_suite(**kw):
        seen.update(kw)
        raise rep.IdentificationError("stop here")

    monkeypatch.setattr(rep, "run_suite", fake_suite)
    assert cli.main(["reproduce", "--quick", "--out", str(tmp_path / "r"),
                     "--config", str(path)]) == 1
    assert seen["gpc_settings"] == d.controller and seen["params"] == params
    assert seen["identification"] == ident
    study: dict[str, object] = {}

    def fake_study(settings, **kw):
        study["settings"] = settings
        raise rob.SchedulerUnavailableError("stop here")

    monkeypatch.setattr(rob, "run_study", fake_study)
    assert cli.main(["robustness", "--n", "1", "--out", str(tmp_path / "s"),
                     "--config", str(path)]) == 2
    st = study["settings"]
    assert st.gpc_settings == d.controller  # type: ignore[attr-defined]
    case = rob.draw_cases(st)[0]  # type: ignore[arg-type]
    assert (case.params.dt, case.params.i_max) == (0.1, 0.7)
    assert all((i.na, i.nb, i.delay) == (5, 4, 3)
               for i in st.identification)  # type: ignore[attr-defined]
