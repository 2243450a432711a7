"""Calibrated two-view depth and multi-view consensus (make3d.core.multiview, io.cameras)."""

import json

import numpy as np
import pytest

from make3d.core.multiview import consensus_depth, pair_depth, relative_pose
from make3d.errors import FormatError, InvalidInputError
from make3d.io.cameras import read_strecha_camera


def _pose(yaw_deg=0.0, t=(0.0, 0.0, 0.0)):
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[:3, 3] = t
    return T


def test_relative_pose_maps_points_between_frames():
    a, b = _pose(10, (1, 2, 3)), _pose(-25, (0.5, 2.1, 2.0))
    R, t = relative_pose(a, b)
    x_a = np.array([0.3, -0.2, 4.0])
    world = a[:3, :3] @ x_a + a[:3, 3]
    x_b = np.linalg.inv(b[:3, :3]) @ (world - b[:3, 3])
    np.testing.assert_allclose(R @ x_a + t, x_b, atol=1e-12)


def test_relative_pose_rejects_a_matrix_without_rotation():
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InvalidInputError, match="rotation"):
        relative_pose(np.eye(4), bad)


def test_consensus_keeps_agreeing_depths_only():
    a = np.array([[2.0, 2.0, np.nan, 5.0]])
    b = np.array([[2.02, 3.0, 1.0, 5.0]])
    c = np.array([[1.98, np.nan, np.nan, 5.04]])
    z, n = consensus_depth([a, b, c], agree=0.015, min_count=2)
    assert n.tolist() == [[3, 1, 1, 3]]
    np.testing.assert_allclose(z[0, [0, 3]], [2.0, 5.0133333333], rtol=1e-9)
    assert np.isnan(z[0, 1]) and np.isnan(z[0, 2])
    z1, _ = consensus_depth([a, b, c], agree=0.015, min_count=1)
    assert z1[0, 2] == 1.0


def test_consensus_bad_input():
    with pytest.raises(InvalidInputError):
        consensus_depth([])
    with pytest.raises(InvalidInputError):
        consensus_depth([np.ones((2, 2))], min_count=0)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    pytest.importorskip("pybullet")
    from PIL import Image

    from make3d.sim.synth import SynthOptions, generate

    d = tmp_path_factory.mktemp("mv")
    generate(d, 1, SynthOptions("outdoor", 240, 180, stereo_baseline_m=0.6, views=2), seed=3)
    rec = json.loads((d / "000000.json").read_text())

    def img(name):
        return np.asarray(Image.open(d / name).convert("RGB"))

    view = rec["views"][0]
    return {"K": np.asarray(rec["K"]), "main": img("000000.png"),
            "main_depth": np.load(d / "000000.depth.npy"),
            "main_pose": np.asarray(rec["world_from_camera"]),
            "right": img("000000.right.png"), "right_depth": np.load(d / "000000.right.depth.npy"),
            "right_pose": np.asarray(rec["stereo"]["world_from_right"]),
            "view": img(view["image"]), "view_pose": np.asarray(view["world_from_camera"]),
            "view_K": np.asarray(view["K"])}


def _errors(z, truth):
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.abs(z - truth) / truth
    ok = np.isfinite(r)
    return ok.sum() / np.isfinite(truth).sum(), np.median(r[ok])


def test_pair_depth_of_a_rectified_pair_in_both_directions(rendered):
    k = rendered["K"]
    # reference = left camera: no mirroring
    cover, med = _errors(pair_depth(rendered["main"], k, rendered["main_pose"], rendered["right"],
                                    k, rendered["right_pose"]), rendered["main_depth"])
    assert cover > 0.7 and med < 0.05      # SGBM's ~0.3 px at 10-20 px of disparity
    # reference = right camera: matched mirrored, depth on the right image's own grid
    cover, med = _errors(pair_depth(rendered["right"], k, rendered["right_pose"],
                                    rendered["main"], k, rendered["main_pose"]),
                         rendered["right_depth"])
    assert cover > 0.7 and med < 0.05


def test_pair_depth_of_views_with_rotation(rendered):
    # a view from elsewhere around the scene (metres away, turned): rectified from the poses
    R, t = relative_pose(rendered["main_pose"], rendered["view_pose"])
    assert np.linalg.norm(t) > 1.0 and not np.allclose(R, np.eye(3), atol=1e-3)
    z = pair_depth(rendered["main"], rendered["K"], rendered["main_pose"], rendered["view"],
                   rendered["view_K"], rendered["view_pose"])
    cover, med = _errors(z, rendered["main_depth"])
    assert cover > 0.2 and med < 0.02


def test_pair_depth_bad_input(rendered):
    k, main = rendered["K"], rendered["main"]
    with pytest.raises(InvalidInputError, match="same place"):
        pair_depth(main, k, rendered["main_pose"], rendered["right"], k, rendered["main_pose"])
    with pytest.raises(InvalidInputError, match="differ in size"):
        pair_depth(main, k, rendered["main_pose"], main[:-4], k, rendered["right_pose"])
    with pytest.raises(InvalidInputError, match="intrinsic"):
        pair_depth(main, np.zeros((3, 3)), rendered["main_pose"], rendered["right"], k,
                   rendered["right_pose"])


STRECHA = """2759.48 0 1520.69
0 2764.16 1006.81
0 0 1
0 0 0
0.450927 -0.0945642 -0.887537
-0.892535 -0.0401974 -0.449183
0.00679989 0.994707 -0.102528
-7.28137 -7.57667 0.204446
3072 2048
"""


def test_read_strecha_camera(tmp_path):
    p = tmp_path / "0000.jpg.camera"
    p.write_text(STRECHA)
    K, T, size = read_strecha_camera(p)
    assert size == (3072, 2048) and K[0, 0] == 2759.48 and K[1, 2] == 1006.81
    np.testing.assert_allclose(T[:3, 3], [-7.28137, -7.57667, 0.204446])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-5)
    assert T[3].tolist() == [0, 0, 0, 1]


@pytest.mark.parametrize("text, message", [
    ("1 2 3\n", "not a Strecha camera"),
    (STRECHA.replace("0 0 0\n", "0.1 0 0\n", 1), "distortion"),
    (STRECHA.replace("0.450927", "2.0"), "not a rotation"),
])
def test_read_strecha_camera_bad_files(tmp_path, text, message):
    p = tmp_path / "x.camera"
    p.write_text(text)
    with pytest.raises(FormatError, match=message):
        read_strecha_camera(p)
    with pytest.raises(FormatError, match="cannot read"):
        read_strecha_camera(tmp_path / "missing.camera")
