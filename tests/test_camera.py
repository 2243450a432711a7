import numpy as np
import pytest

from make3d.core.camera import (CameraIntrinsics, depth_from_planes, pixel_rays, range_to_z,
                                ray_grid, scale_intrinsics, z_to_range)
from make3d.errors import InvalidInputError


def test_from_fov_90_degrees():
    k = CameraIntrinsics.from_fov(640, 480, 90.0)
    assert k.fx == pytest.approx(320.0)
    assert (k.cx, k.cy) == (319.5, 239.5)
    assert k.hfov_deg == pytest.approx(90.0)


@pytest.mark.parametrize("bad", [dict(fx=0.0), dict(fx=-1.0), dict(width=0), dict(fy=np.inf)])
def test_invalid_intrinsics_rejected(bad):
    args = dict(fx=100.0, fy=100.0, cx=5.0, cy=5.0, width=10, height=10) | bad
    with pytest.raises(InvalidInputError):
        CameraIntrinsics(**args)


def test_rays_are_unit_and_centre_is_optical_axis():
    k = CameraIntrinsics.from_fov(641, 481, 60.0)
    r = pixel_rays(k, [240.0], [320.0])
    np.testing.assert_allclose(r, [[0, 0, 1]], atol=1e-12)
    g = ray_grid(k)
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 1.0)


def test_scale_intrinsics_keeps_image_corners():
    k = CameraIntrinsics.from_fov(640, 480, 60.0)
    s = scale_intrinsics(k, 320, 240)
    # the ray through the corner of the image is the same at both sizes
    a = pixel_rays(k, [-0.5], [-0.5])
    b = pixel_rays(s, [-0.5], [-0.5])
    np.testing.assert_allclose(a, b, atol=1e-12)
    assert s.fx == pytest.approx(k.fx / 2)


def test_range_z_roundtrip_any_resolution():
    k = CameraIntrinsics.from_fov(640, 480, 70.0)
    rng = np.random.default_rng(2376609660)
    z = rng.uniform(1, 50, size=(55, 73)).astype(np.float32)
    r = z_to_range(z, k)
    assert np.all(r >= z)
    np.testing.assert_allclose(range_to_z(r, k), z, rtol=1e-5)


def test_depth_from_planes_ground_plane():
    # camera 1.5 m above a flat ground (y down): plane y = 1.5 -> alpha = (0, 1/1.5, 0)
    k = CameraIntrinsics.from_fov(64, 48, 60.0)
    labels = np.zeros((48, 64), np.int32)
    d = depth_from_planes(labels, np.array([[0.0, 1 / 1.5, 0.0]]), k)
    rows = np.arange(48)
    y = (rows - k.cy) / k.fy
    expect = np.where(y > 0, 1.5 / np.where(y > 0, y, 1), np.nan)
    np.testing.assert_allclose(d[:, 10], expect, rtol=1e-5)
    assert np.isnan(d[:24]).all()  # above the horizon: no ground


def test_depth_from_planes_negative_label_is_nan():
    k = CameraIntrinsics.from_fov(8, 8, 60.0)
    labels = np.full((8, 8), -1, np.int32)
    assert np.isnan(depth_from_planes(labels, np.zeros((0, 3)), k)).all()


def test_intrinsics_refuse_values_that_are_not_pixels():
    with pytest.raises(InvalidInputError, match="principal point must be finite"):
        CameraIntrinsics(80, 80, float("nan"), 35.5, 96, 72)
    with pytest.raises(InvalidInputError, match="fx must be a number of pixels, got '80'"):
        CameraIntrinsics("80", 80, 47.5, 35.5, 96, 72)
    with pytest.raises(InvalidInputError, match="width must be a whole number"):
        CameraIntrinsics(80, 80, 47.5, 35.5, 96.5, 72)
    k = CameraIntrinsics(np.float32(80), 80, 47.5, 35.5, np.int64(96), 72.0)
    assert type(k.fx) is float and type(k.width) is int and k.height == 72


def test_the_constructors_refuse_a_fractional_size_as_the_class_does():
    from make3d.core.camera import CameraIntrinsics
    from make3d.errors import InvalidInputError

    for make in (lambda: CameraIntrinsics.from_focal(640.7, 480, 500),
                 lambda: CameraIntrinsics.from_fov(640.7, 480),
                 lambda: CameraIntrinsics.from_matrix([[500, 0, 320], [0, 500, 240], [0, 0, 1]],
                                                      640.7, 480)):
        with pytest.raises(InvalidInputError, match="width must be a whole number"):
            make()
    assert CameraIntrinsics.from_focal(640.0, 480, 500).width == 640
