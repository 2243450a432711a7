"""Rendered depth against pybullet ray-casts, and the camera conventions (issue 3)."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from make3d.core.camera import CameraIntrinsics, pixel_rays  # noqa: E402
from make3d.errors import InvalidInputError  # noqa: E402
from make3d.sim.camera import (connect, depth_from_buffer, import_pybullet, look_at,  # noqa: E402
                               projection_matrix, render_camera, view_matrix)
from make3d.sim.outdoor import OutdoorWorld  # noqa: E402


def _ray_cast_z(client, K, T, rows, cols, far):
    """z-depth of the first hit along each pixel's ray, NaN if none."""
    p = import_pybullet()
    rays = pixel_rays(K, rows, cols)  # unit, camera frame
    dirs = rays @ T[:3, :3].T
    o = T[:3, 3]
    ends = o + dirs * far
    res = p.rayTestBatch([o.tolist()] * len(dirs), ends.tolist(), physicsClientId=client)
    hit = np.array([r[0] for r in res])
    frac = np.array([r[2] for r in res])
    z = frac * far * rays[:, 2]
    z[hit < 0] = np.nan
    return z, hit


def _interior(seg):
    """Pixels whose 3x3 neighbourhood is one body (ray and raster agree away from edges)."""
    pad = np.pad(seg, 1, mode="edge")
    same = np.ones(seg.shape, bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            same &= pad[1 + dr:1 + dr + seg.shape[0], 1 + dc:1 + dc + seg.shape[1]] == seg
    return same


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_outdoor_depth_matches_ray_casts(seed):
    # issue 3: rendered depth agrees with ray-casts to <= 1 mm + 0.1 % of range
    with OutdoorWorld(120, 90, collision=True, detail=7) as w:
        view, _ = w.reset(seed=seed)
        K, T = view.intrinsics, view.world_from_camera
        rr, cc = np.mgrid[0:K.height, 0:K.width]
        z, hit = _ray_cast_z(w.client, K, T, rr.ravel(), cc.ravel(), w.far)
        z, hit = z.reshape(rr.shape), hit.reshape(rr.shape)
        ok = _interior(view.seg) & (view.seg >= 0)
        assert ok.mean() > 0.5
        assert (hit[ok] == view.seg[ok]).mean() > 0.999
        same = ok & (hit == view.seg)
        err = np.abs(view.depth[same] - z[same])
        assert np.all(err <= 1e-3 + 1e-3 * z[same]), err.max()
        # where nothing is rendered (sky), the rays hit nothing either
        sky = _interior(view.seg) & (view.seg < 0)
        assert np.isnan(view.depth[sky]).all()
        assert (hit[sky] < 0).mean() > 0.999


def test_off_centre_principal_point_and_tilt():
    p = import_pybullet()
    c = connect()
    try:
        from make3d.sim import shapes
        shapes.add_body(c, shapes.ground_disc(100.0), collision=True)
        K = CameraIntrinsics(70.0, 75.0, 35.3, 20.7, 80, 60)
        T = look_at([0.3, -0.2, 1.7], [4.0, 1.5, 0.0], up=(0.2, 0.0, 1.0))
        rgb, depth, seg = render_camera(c, K, T, 0.05, 100.0)
        rr, cc = np.mgrid[0:60, 0:80]
        z, hit = _ray_cast_z(c, K, T, rr.ravel(), cc.ravel(), 100.0)
        z = z.reshape(rr.shape)
        m = np.isfinite(z) & np.isfinite(depth)
        assert m.mean() > 0.5
        np.testing.assert_allclose(depth[m], z[m], rtol=1e-3, atol=1e-3)
        assert rgb.shape == (60, 80, 3) and rgb.dtype == np.uint8 and seg.dtype == np.int32
    finally:
        p.disconnect(physicsClientId=c)


def test_look_at_frame():
    T = look_at([0, 0, 1.5], [10, 0, 1.5])
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # x right
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # y down
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)   # z forward
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    with pytest.raises(InvalidInputError, match="parallel"):
        look_at([0, 0, 0], [0, 0, 5])
    with pytest.raises(InvalidInputError, match="target"):
        look_at([1, 1, 1], [1, 1, 1])


def test_matrices_and_depth_buffer():
    K = CameraIntrinsics.from_fov(64, 48, 60)
    P = np.array(projection_matrix(K, 0.1, 50.0)).reshape(4, 4).T
    # a point on the optical axis at z maps to the NDC depth whose buffer value inverts to z
    for z in (0.2, 1.0, 7.5, 49.0):
        clip = P @ np.array([0.0, 0.0, -z, 1.0])
        d = 0.5 * (clip[2] / clip[3]) + 0.5
        assert np.isclose(depth_from_buffer([[d]], 0.1, 50.0)[0, 0], z, rtol=1e-6)
    V = np.array(view_matrix(np.eye(4))).reshape(4, 4).T
    np.testing.assert_allclose(V, np.diag([1.0, -1.0, -1.0, 1.0]))
    with pytest.raises(InvalidInputError, match="near"):
        projection_matrix(K, 1.0, 0.5)
    with pytest.raises(InvalidInputError, match=r"\(4, 4\)"):
        view_matrix(np.eye(3))


def test_import_is_quiet(capfd):
    import_pybullet()
    connect()
    out, err = capfd.readouterr()
    assert out == "" and "pybullet build time" not in err
