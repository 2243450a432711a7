import numpy as np
import pytest

from make3d.core.model import DepthModel
from make3d.errors import ModelError
from make3d.io.models import load_model, save_model


def _model(D=6):
    rng = np.random.default_rng(3)
    return DepthModel(feat_mean=rng.normal(size=D), feat_scale=np.ones(D),
                      theta=rng.normal(size=(11, D + 1)), phi=rng.normal(size=D + 1),
                      psi=rng.normal(size=15), meta={"note": "test"},
                      pointwise={"theta": np.ones((3, 4))})


def test_roundtrip(tmp_path):
    m = _model()
    save_model(tmp_path / "m.npz", m)
    r = load_model(tmp_path / "m.npz")
    np.testing.assert_array_equal(r.theta, m.theta)
    np.testing.assert_array_equal(r.pointwise["theta"], np.ones((3, 4)))
    assert r.meta["note"] == "test"
    assert r.settings == m.settings


@pytest.mark.parametrize("content", [b"", b"not a zip file at all", b"PK\x03\x04garbage"])
def test_corrupt_model_is_one_clear_error(tmp_path, content):
    p = tmp_path / "bad.npz"
    p.write_bytes(content)
    with pytest.raises(ModelError, match="bad.npz"):
        load_model(p)


def test_missing_and_foreign_models(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        load_model(tmp_path / "nope.npz")
    np.savez(tmp_path / "other.npz", a=np.ones(3))
    with pytest.raises(ModelError, match="meta.json"):
        load_model(tmp_path / "other.npz")


def test_other_version_rejected(tmp_path):
    import json
    m = _model()
    save_model(tmp_path / "m.npz", m)
    with np.load(tmp_path / "m.npz") as z:
        d = {k: z[k] for k in z.files}
    meta = json.loads(bytes(d["meta.json"]))
    meta["version"] = 99
    d["meta.json"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(tmp_path / "v99.npz", **d)
    with pytest.raises(ModelError, match="version 99"):
        load_model(tmp_path / "v99.npz")


def test_shipped_model_loads():
    m = load_model()
    assert m.theta.shape[1] == m.n_features + 1
