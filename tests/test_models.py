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
                      pointwise=dict(load_model().pointwise))    # a complete point-wise MRF


def test_roundtrip(tmp_path):
    m = _model()
    save_model(tmp_path / "m.npz", m)
    r = load_model(tmp_path / "m.npz")
    np.testing.assert_array_equal(r.theta, m.theta)
    for k, v in m.pointwise.items():
        np.testing.assert_array_equal(r.pointwise[k], v)
    assert r.meta["note"] == "test"
    assert r.settings == m.settings


def test_inconsistent_pointwise_arrays_are_refused_at_load(tmp_path):
    # the plane method blends in the point-wise prediction: a broken point-wise part must be
    # one error when the model loads, not one per photo
    m = _model()
    del m.pointwise["u_gaussian"]
    save_model(tmp_path / "m.npz", m)
    with pytest.raises(ModelError, match=r"m\.npz: point-wise model arrays .*u_gaussian"):
        load_model(tmp_path / "m.npz")


def test_settings_are_normalised_when_a_model_is_made():
    # whole numbers stored as floats (or numpy scalars) become the ints the pipeline needs
    m = _model()
    m2 = DepthModel(m.feat_mean, m.feat_scale, m.theta, m.phi, m.psi,
                    settings={"sp_min_size": 30.0, "points_per_superpixel": np.int64(10),
                              "sp_k": np.float32(40), "sp_scales": np.array([0.8, 1.6, 5.0])})
    assert m2.settings["sp_min_size"] == 30 and type(m2.settings["sp_min_size"]) is int
    assert type(m2.settings["points_per_superpixel"]) is int
    assert type(m2.settings["sp_k"]) is float and m2.settings["sp_scales"] == [0.8, 1.6, 5.0]
    with pytest.raises(Exception, match="sp_min_size must be a whole number"):
        DepthModel(m.feat_mean, m.feat_scale, m.theta, m.phi, m.psi,
                   settings={"sp_min_size": 30.5})


@pytest.mark.parametrize("content", [b"", b"not a zip file at all", b"PK\x03\x04garbage"])
def test_corrupt_model_is_one_clear_error(tmp_path, content):
    p = tmp_path / "bad.npz"
    p.write_bytes(content)
    with pytest.raises(ModelError, match="bad.npz"):
        load_model(p)


def test_missing_and_foreign_models(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        load_model(tmp_path / "nope.npz")
    np.save(tmp_path / "array.npy", np.zeros(3))
    with pytest.raises(ModelError, match=r"single NumPy array \(\.npy\), not a make3d model"):
        load_model(tmp_path / "array.npy")
    with pytest.raises(ModelError, match="is a folder, not a model file"):
        load_model(tmp_path)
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


@pytest.mark.parametrize("content", [b"junk junk\n", b"\x80\x04K\x01."])
def test_junk_model_error_gives_no_unpickling_hint(tmp_path, content):
    p = tmp_path / "junk.npz"
    p.write_bytes(content)
    with pytest.raises(ModelError, match="junk.npz is not a valid make3d model") as info:
        load_model(p)
    assert "pickle" not in str(info.value) and "make3d train" in str(info.value)


def test_model_with_object_arrays_is_refused_without_unpickling_hint(tmp_path):
    p = tmp_path / "objects.npz"
    np.savez(p, theta=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ModelError, match="objects.npz.*Python objects") as info:
        load_model(p)
    assert "allow_pickle" not in str(info.value)


def _resave(tmp_path, **changes):
    """The shipped model's arrays with ``changes``, saved as tmp_path/bad.npz."""
    m = load_model()
    for name, value in changes.items():
        setattr(m, name, value)
    save_model(tmp_path / "bad.npz", m)
    return tmp_path / "bad.npz"


@pytest.mark.parametrize("change, words", [
    (lambda m: {"theta": np.full_like(m.theta, np.nan)}, "theta has 5775 NaN"),
    (lambda m: {"phi": np.where(np.arange(m.phi.size) == 3, np.inf, m.phi)}, "phi has 1 NaN"),
    (lambda m: {"feat_scale": np.zeros_like(m.feat_scale)}, "feat_scale has 524 values <= 0"),
    (lambda m: {"psi": m.psi[:-1]}, r"psi has shape \(14,\), expected \(15,\)"),
    (lambda m: {"feat_mean": m.feat_mean[None]}, "feat_mean has shape"),
    (lambda m: {"theta": np.zeros((11, 3))}, r"theta has shape \(11, 3\), expected \(11, 525\)"),
])
def test_corrupt_model_arrays_are_named_at_load_time(tmp_path, change, words):
    p = _resave(tmp_path, **change(load_model()))
    with pytest.raises(ModelError, match=f"model .*bad.npz is corrupt: {words}"):
        load_model(p)


def test_shipped_model_arrays_pass_the_load_checks(tmp_path):
    """The shipped model, and one re-saved by this make3d, load unchanged."""
    m = load_model()
    assert np.isfinite(m.theta).all() and (m.feat_scale > 0).all()
    r = load_model(_resave(tmp_path))
    np.testing.assert_array_equal(r.feat_scale, m.feat_scale)
