"""Figures and logs people use: the plot API, θ in the logs, exports, provenance, JSON rule."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from smampc._lib.provenance import from_json_safe, git_commit, run_metadata, to_json_safe
from smampc.gpc import Gpc
from smampc.model import Carima
from smampc.pid import Pid
from smampc.sim import LinearPlant, SimResult, Step, simulate_closed_loop

MODEL = Carima([1.0, -1.5, 0.56], [0.2, 0.1], delay=1, dt=0.1)


@pytest.fixture(scope="module")
def gpc_run() -> SimResult:
    ctrl = Gpc(MODEL, n1=2, n2=12, nu=4, move_weight=0.5, u_min=0.0, u_max=5.0)
    return simulate_closed_loop(ctrl, LinearPlant(MODEL, i_max=5.0, noise_std=0.01, seed=1),
                                Step(1.0, time=1.0), duration=8.0, experiment="step")


# ---------------------------------------------------------------------------- θ in the logs
def test_theta_is_logged_with_names_and_in_the_csv(gpc_run: SimResult, tmp_path: Path) -> None:
    names, theta = gpc_run.theta()
    assert names == ["a1", "a2", "b0", "b1"]
    assert theta.shape == (gpc_run.time.size, 4)
    np.testing.assert_array_equal(theta, np.tile(MODEL.theta, (gpc_run.time.size, 1)))
    gpc_run.to_csv(tmp_path / "r.csv")
    with (tmp_path / "r.csv").open() as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for n in names:
        assert f"diag_theta_{n}" in header
    col = header.index("diag_theta_a1")
    assert float(rows[1][col]) == MODEL.theta[0]


def test_pid_logs_no_theta() -> None:
    res = simulate_closed_loop(Pid(1.0, 1.0, dt=0.1), LinearPlant(MODEL), Step(1.0),
                               duration=1.0)
    assert res.theta()[0] == []
    assert not any(k.startswith("theta_") for k in res.diagnostics)


# ---------------------------------------------------------------------------- JSON rule
def test_json_rule_round_trips_and_is_strict() -> None:
    doc = {"a": math.inf, "b": math.nan, "c": -math.inf, "d": 1.5, "e": None, "n": 3,
           "w": [0.0, math.inf, math.nan, -math.inf], "deep": {"x": [{"y": math.inf}]}}
    safe = to_json_safe(doc)
    text = json.dumps(safe, allow_nan=False)  # strict JSON
    assert "Infinity" not in text and "NaN" not in text
    assert safe["a"] is None and safe["a_nonfinite"] == "inf"
    assert safe["b"] is None and "b_nonfinite" not in safe
    assert safe["w_nonfinite"] == {"inf": [1], "-inf": [3]}
    back = from_json_safe(json.loads(text))
    assert back["a"] == math.inf and back["c"] == -math.inf and back["d"] == 1.5
    assert back["b"] is None and back["e"] is None and back["n"] == 3
    assert back["w"][1] == math.inf and back["w"][3] == -math.inf and back["w"][2] is None
    assert back["deep"]["x"][0]["y"] == math.inf
    assert set(back) == set(doc)


def test_simresult_json_uses_the_rule(gpc_run: SimResult, tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    gpc_run.to_json(path)
    raw = json.loads(path.read_text())
    assert "nonfinite" not in raw["metadata"]["metric_window"][1:]  # no {"nonfinite": ...}
    assert raw["metadata"]["metric_window"] == [1.0, None]
    assert raw["metadata"]["metric_window_nonfinite"] == {"inf": [1]}
    assert raw["signals"]["temperature"][0] is None  # NaN: null alone
    back = SimResult.from_json(path)
    assert back.metadata["metric_window"] == [1.0, math.inf]
    assert np.isnan(back.temperature).all()
    np.testing.assert_array_equal(back.theta()[1], gpc_run.theta()[1])


# ---------------------------------------------------------------------------- exports
def test_to_mat_round_trip(gpc_run: SimResult, tmp_path: Path) -> None:
    from scipy.io import loadmat

    gpc_run.to_mat(tmp_path / "r.mat")
    m = loadmat(tmp_path / "r.mat")
    np.testing.assert_array_equal(m["measured_mm"].ravel(), gpc_run.measured)
    np.testing.assert_array_equal(m["theta"], gpc_run.theta()[1])
    names = [str(np.ravel(x)[0]) for x in np.ravel(m["theta_names"])]  # a cell array
    assert names == ["a1", "a2", "b0", "b1"]
    meta = from_json_safe(json.loads(str(m["metadata_json"][0])))
    assert meta["experiment"] == "step" and meta["metric_window"][1] == math.inf


def test_to_pandas(gpc_run: SimResult) -> None:
    pd = pytest.importorskip("pandas")
    df = gpc_run.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert df.index.name == "time_s" and len(df) == gpc_run.time.size
    np.testing.assert_array_equal(df["current_A"].to_numpy(), gpc_run.current)
    np.testing.assert_array_equal(df["diag_theta_b0"].to_numpy(), gpc_run.theta()[1][:, 2])
    assert df.attrs["metadata"]["experiment"] == "step"


def test_to_hdf5(gpc_run: SimResult, tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    gpc_run.to_hdf5(tmp_path / "r.h5")
    with h5py.File(tmp_path / "r.h5", "r") as fh:
        np.testing.assert_array_equal(fh["measured_mm"][()], gpc_run.measured)
        assert fh["measured_mm"].attrs["unit"] == "mm"
        np.testing.assert_array_equal(fh["diag_theta_a2"][()], gpc_run.theta()[1][:, 1])
        meta = from_json_safe(json.loads(fh.attrs["metadata"]))
    assert meta["metric_window"] == [1.0, math.inf]


def test_optional_extra_message(gpc_run: SimResult, monkeypatch: pytest.MonkeyPatch,
                                tmp_path: Path) -> None:
    import sys

    for mod in ("pandas", "h5py"):
        monkeypatch.setitem(sys.modules, mod, None)  # import raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'smampc\[data\]'") as info:
        gpc_run.to_pandas()
    assert "\n" not in str(info.value)
    with pytest.raises(ImportError, match=r"h5py is needed"):
        gpc_run.to_hdf5(tmp_path / "unused.h5")
    assert not (tmp_path / "unused.h5").exists()


# ---------------------------------------------------------------------------- provenance
def test_run_metadata() -> None:
    a = run_metadata(seed=7, tuning={"n2": 20, "x": np.float64(0.5)}, quick=True)
    b = run_metadata(seed=7)
    assert a["run_id"] != b["run_id"]
    assert a["seed"] == 7 and a["quick"] is True and a["tuning"] == {"n2": 20, "x": 0.5}
    for pkg in ("smampc", "numpy", "casadi", "osqp", "python"):
        assert a["versions"][pkg] not in ("", "unknown")
    assert a["versions"]["numpy"] == np.__version__
    json.dumps(to_json_safe(a), allow_nan=False)


def test_git_commit_outside_a_checkout(tmp_path: Path) -> None:
    assert git_commit(tmp_path) is None
    here = git_commit()
    if here is not None:  # running from a checkout: a full hash
        assert len(here["commit"]) == 40 and isinstance(here["dirty"], bool)


# ---------------------------------------------------------------------------- plot API
def test_plot_result_panels_and_window(gpc_run: SimResult) -> None:
    fig = gpc_run.plot()
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels[:3] == ["position (mm)", "error r − y (mm)", "current (A)"]
    assert labels[3:] == ["θ: a1", "θ: a2", "θ: b0", "θ: b1"]  # one parameter per panel
    # the metric window [1 s, end) is shaded in every panel
    for ax in fig.axes:
        spans = [p for p in ax.patches if p.get_facecolor()[:3] == pytest.approx((0.9,) * 3)]
        assert len(spans) == 1
        x0 = float(np.asarray(spans[0].get_xy(), dtype=float).ravel()[0])
        assert x0 == pytest.approx(1.0)
    assert "preview 1.2 s" in fig._suptitle.get_text()
    with pytest.raises(ValueError, match="signals="):
        gpc_run.plot(signals=["nope"])


def test_plot_comparison_currents_one_per_panel_and_bound_clipped(gpc_run: SimResult) -> None:
    from smampc.experiments.plotting import plot_comparison

    pid = simulate_closed_loop(Pid(1.0, 1.0, dt=0.1), LinearPlant(MODEL, i_max=5.0),
                               Step(1.0, time=1.0), duration=8.0)
    fig = plot_comparison({"gpc": gpc_run, "pid": pid}, bound=pid, i_max=5.0)
    axes = fig.axes
    assert len(axes) == 4  # tracking, error, one current panel per controller
    assert [len(ax.lines) for ax in axes[2:]] == [2, 2]  # its current + the drive limit
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert any("GPC" in t and "preview 1.2 s" in t for t in labels)
    assert any("PID" in t and "no preview" in t for t in labels)
    bound_line = next(ln for ln in axes[0].lines if "open-loop current" in str(ln.get_label()))
    assert float(np.min(bound_line.get_xdata())) >= 1.0  # only inside the metric window
    # legends sit outside the axes: anchored right of the plotting area
    for ax in axes:
        leg = ax.get_legend()
        assert leg is not None and leg._bbox_to_anchor is not None
