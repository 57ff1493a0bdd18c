"""The plant demonstration (``smampc plant --out DIR``) end to end, written under tmp_path."""

from __future__ import annotations

import pathlib

import matplotlib.image as mpimg
import numpy as np
import pytest

from smampc.plant.demo import plant_demo


def test_plant_demo_writes_plots_and_passes(tmp_path: pathlib.Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "plant"
    assert plant_demo(out, seed=3) is True
    text = capsys.readouterr().out
    assert "FAIL" not in text and "40/40 passed" in text
    for name in ("material_loop.png", "position_vs_current.png", "time_series.png",
                 "return_point_memory.png"):
        img = mpimg.imread(out / name)
        assert img.shape[0] >= 500 and img.shape[1] >= 700
        # a drawn plot, not a blank canvas: many distinct colours
        assert np.unique(img.reshape(-1, img.shape[-1]), axis=0).shape[0] > 50
