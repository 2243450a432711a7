"""The example programs in examples/ run and give sensible results (smoke tests)."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_run_depth(photo_path, tmp_path):
    result = _load("run_depth").main(photo_path, tmp_path)
    stem = Path(photo_path).stem
    assert (tmp_path / f"{stem}.depth.npy").is_file() and (tmp_path / f"{stem}.preview.png").is_file()
    assert np.isfinite(result.depth).mean() > 0.9


def test_synth_train(tmp_path):
    pytest.importorskip("pybullet")
    r = _load("synth_train").main(tmp_path, count=8, size=(96, 72))
    assert Path(r["model"]).is_file()
    for key in ("metric", "median"):
        assert np.isfinite(r[key]["log10"]) and r[key]["n"] > 0
    # trained on the same world, a model is far better than a tenfold depth error
    assert r["median"]["log10"] < 0.5
