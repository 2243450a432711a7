import numpy as np
import pytest

from make3d.core.camera import CameraIntrinsics, z_to_range
from make3d.core.metrics import compare_to_truth, depth_errors, resample_to, summarise
from make3d.errors import InvalidInputError


def test_perfect_prediction_has_zero_error():
    t = np.full((10, 12), 5.0)
    s = summarise([depth_errors(t, t)])
    assert s["rel"] == 0 and s["log10"] == 0 and s["rms"] == 0 and s["delta1"] == 1


def test_known_errors():
    t = np.array([[1.0, 10.0, np.nan]])
    p = np.array([[2.0, 10.0, 3.0]])
    s = summarise([depth_errors(p, t)])
    assert s["n"] == 2
    assert s["rel"] == pytest.approx(0.5)
    assert s["log10"] == pytest.approx(np.log10(2) / 2)
    assert s["rms"] == pytest.approx(np.sqrt(0.5))
    assert s["delta1"] == pytest.approx(0.5)
    assert s["delta2"] == pytest.approx(0.5)  # 2 > 1.5625
    assert s["delta3"] == pytest.approx(0.5)  # 2 > 1.25**3 = 1.953


def test_pooling_weights_pixels_not_images():
    a = depth_errors(np.full((1, 1), 2.0), np.full((1, 1), 1.0))
    b = depth_errors(np.full((1, 3), 1.0), np.full((1, 3), 1.0))
    assert summarise([a, b])["rel"] == pytest.approx(0.25)


def test_compare_range_with_range_and_c1_mask():
    k = CameraIntrinsics.from_fov(305, 55, 60.0)
    z = np.full((55, 305), 10.0, np.float32)
    z[:, :10] = 75.0
    truth = z_to_range(z, k)
    full = np.repeat(np.repeat(z, 2, 0), 2, 1)
    kf = CameraIntrinsics.from_fov(610, 110, 60.0)
    s = summarise([compare_to_truth(full, truth, "range", kf, max_truth=70.0)])
    assert s["rel"] < 1e-3
    assert s["n"] == 55 * 295


def test_resample_identity_and_shape():
    p = np.arange(20, dtype=np.float32).reshape(4, 5)
    assert resample_to(p, (4, 5)) is not None
    np.testing.assert_array_equal(resample_to(p, (4, 5)), p)
    assert resample_to(p, (2, 3)).shape == (2, 3)


def test_median_scaling_removes_a_global_scale():
    # issue 3: transfer from synthetic streets to rooms is judged with and without scale
    from make3d.core.camera import CameraIntrinsics
    rng = np.random.default_rng(0)
    truth = rng.uniform(1.0, 9.0, (30, 40))
    k = CameraIntrinsics.from_fov(40, 30, 60)
    wrong_scale = 3.0 * truth
    plain = summarise([compare_to_truth(wrong_scale, truth, "z", k)])
    scaled = summarise([compare_to_truth(wrong_scale, truth, "z", k, scale="median")])
    assert plain["rel"] > 1.9 and scaled["rel"] < 1e-6
    noisy = truth * np.exp(rng.normal(0, 0.1, truth.shape))
    a = summarise([compare_to_truth(noisy, truth, "z", k)])
    b = summarise([compare_to_truth(noisy, truth, "z", k, scale="median")])
    assert abs(a["log10"] - b["log10"]) < 0.01  # already at scale: median scaling changes little
    with pytest.raises(InvalidInputError, match="scale"):
        compare_to_truth(noisy, truth, "z", k, scale="mean")


def test_depth_errors_mask_must_be_a_bool_map_of_the_same_shape():
    d = np.ones((4, 5))
    for bad in (np.ones((4, 5), int), np.ones((5, 4), bool)):
        with pytest.raises(InvalidInputError, match="mask must be a bool array"):
            depth_errors(d, d, bad)
    assert depth_errors(d, d, np.ones((4, 5), bool))["n"] == 20
