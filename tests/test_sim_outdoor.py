"""The outdoor and forest worlds and the world base (issue 3)."""

import json

import numpy as np
import pytest

pytest.importorskip("pybullet")

from make3d.core.camera import CameraIntrinsics  # noqa: E402
from make3d.errors import InvalidInputError  # noqa: E402
from make3d.sim import WORLDS, make_world, world_class  # noqa: E402
from make3d.sim.forest import ForestWorld, stripe_distances  # noqa: E402
from make3d.sim.world import DETAIL_LEVELS, View, detail_flags  # noqa: E402


@pytest.mark.parametrize("name", ["outdoor", "forest"])
def test_same_seed_same_pixels_other_seed_other_pixels(name):
    with make_world(name, width=64, height=48) as a, make_world(name, width=64, height=48) as b:
        va, ia = a.reset(seed=5)
        a.reset(seed=6)            # a used world gives the same as a fresh one
        va2, _ = a.reset(seed=5)
        vb, ib = b.reset(seed=5)
        for v in (va2, vb):
            assert v.rgb.tobytes() == va.rgb.tobytes()
            assert v.depth.tobytes() == va.depth.tobytes()
            assert v.seg.tobytes() == va.seg.tobytes()
        assert ia["labels"] == ib["labels"]
        vc, _ = b.reset(seed=7)
        assert vc.rgb.tobytes() != va.rgb.tobytes()


@pytest.mark.parametrize("name", ["outdoor", "forest"])
def test_views_are_consistent(name):
    with make_world(name, width=64, height=48) as w:
        v, info = w.reset(seed=1)
        assert v.rgb.shape == (48, 64, 3) and v.rgb.dtype == np.uint8
        assert v.depth.dtype == np.float32 and v.seg.dtype == np.int32
        hit = v.seg >= 0
        assert np.isfinite(v.depth[hit]).all() and (v.depth[hit] > 0).all()
        assert np.isnan(v.depth[~hit]).all()
        json.dumps(info["labels"], allow_nan=False)
        assert info["world"] == name and info["n_bodies"] > 1
        # sky is above the horizon: the top row sees more sky than the bottom row
        assert (v.seg[0] < 0).mean() >= (v.seg[-1] < 0).mean()


def test_outdoor_classes_cover_the_segmentation():
    with make_world("outdoor", width=96, height=72) as w:
        v, _ = w.reset(seed=3)
        ids = {i for ids in v.labels["classes"].values() for i in ids}
        seen = set(np.unique(v.seg[v.seg >= 0]).tolist())
        assert seen <= ids
        assert v.labels["background"] == "sky"
        assert np.isclose(v.labels["sky_fraction"], (v.seg < 0).mean())


def test_stereo_pair_is_rectified():
    with make_world("outdoor", width=96, height=72) as w:
        w.reset(seed=2)
        left, right = w.render_stereo(0.2)
        np.testing.assert_allclose(right.world_from_camera[:3, :3], left.world_from_camera[:3, :3])
        shift = np.linalg.inv(left.world_from_camera) @ right.world_from_camera
        np.testing.assert_allclose(shift[:3, 3], [0.2, 0.0, 0.0], atol=1e-12)
        # a pixel of the left view reprojects into the right view on the same row
        r, c = 60, 48
        z = left.depth[r, c]
        K = left.intrinsics
        assert np.isfinite(z)
        uv, _ = w.project([(left.world_from_camera @ [(c - K.cx) / K.fx * z,
                                                      (r - K.cy) / K.fy * z, z, 1.0])[:3]], right)
        assert abs(uv[0, 1] - r) < 1e-5
        assert np.isclose(c - uv[0, 0], K.fx * 0.2 / z, rtol=1e-5)
        with pytest.raises(InvalidInputError, match="baseline"):
            w.render_stereo(-1.0)


def test_views_around_the_scene():
    with make_world("outdoor", width=48, height=36) as w:
        w.reset(seed=4)
        views = w.render_views(3)
        assert len(views) == 3
        c = [v.world_from_camera[:3, 3] for v in views]
        assert not np.allclose(c[0], c[2])
        # every view is a new viewpoint: none repeats the main camera
        for v in views:
            assert not np.allclose(v.world_from_camera, w.world_from_camera, atol=1e-6)


def test_forest_detail_levels():
    assert set(DETAIL_LEVELS) == set(range(1, 9))
    f1, f8 = detail_flags(1), detail_flags(8)
    assert not any(f1.values()) and all(f8.values())
    with pytest.raises(InvalidInputError, match="1..8"):
        detail_flags(9)
    counts = {}
    for d in (1, 4):
        with ForestWorld(48, 36, detail=d) as w:
            counts[d] = np.mean([w.reset(seed=s)[1]["labels"]["n_trees"] for s in range(4)])
    assert counts[4] > 1.5 * counts[1]  # level 4 raises the density


def test_stripe_distances_known_answer():
    K = CameraIntrinsics(50.0, 50.0, 31.5, 23.5, 64, 48)
    seg = np.full((48, 64), -1, np.int32)
    depth = np.full((48, 64), np.nan, np.float32)
    seg[:, 8:12], depth[:, 8:12] = 3, 5.0      # stripe 2 (cols 8..11): an obstacle 5 m ahead
    seg[10:20, 40:44], depth[10:20, 40:44] = 1, 9.0   # stripe 10: ground, not an obstacle
    v = View(np.zeros((48, 64, 3), np.uint8), depth, seg, K, np.eye(4))
    out = stripe_distances(v, [3])
    assert len(out) == 16 and out[10] is None and out[0] is None
    x = (11 - K.cx) / K.fx * 5.0  # nearest pixel of the stripe: col 11
    assert np.isclose(out[2], np.hypot(x, 5.0))
    assert stripe_distances(v, [3], max_range_m=4.0)[2] is None


def test_forest_stripes_see_the_trees():
    with ForestWorld(96, 72, detail=4) as w:
        v, info = w.reset(seed=0)
        s = info["labels"]["stripes"]
        assert len(s) == 16
        assert any(d is not None for d in s)
        assert all(d is None or 0 < d <= w.max_range_m for d in s)


def test_registry_and_lifecycle():
    assert world_class("outdoor").name == "outdoor"
    with pytest.raises(InvalidInputError, match="unknown world 'moon'"):
        make_world("moon")
    w = make_world("outdoor", width=32, height=24)
    with pytest.raises(InvalidInputError, match="reset"):
        w.render()
    w.close()
    w.close()  # idempotent
    with pytest.raises(InvalidInputError, match="closed"):
        w.reset(seed=0)
    with pytest.raises(InvalidInputError, match="too large"):
        make_world("outdoor", width=100000, height=100000)
    with pytest.raises(InvalidInputError, match="seed"):
        with make_world("outdoor", width=32, height=24) as w2:
            w2.reset(seed=-1)
    assert "outdoor" in WORLDS
