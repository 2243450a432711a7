"""Tests for make3d.io.datasets: each layout is written in miniature into tmp_path."""

import json

import numpy as np
import pytest
import scipy.io
from PIL import Image

from make3d.core.camera import CameraIntrinsics
from make3d.errors import FormatError, InvalidInputError
from make3d.io import datasets as D
from make3d.io.pfm import write_pfm


def _rgb(h, w, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


def _save(path, arr, **kw):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path, **kw)


# ---------------------------------------------------------------------------
# Middlebury 2014
# ---------------------------------------------------------------------------

CALIB = ("cam0=[100 0 2.5; 0 100 1.5; 0 0 1]\n"
         "cam1=[100 0 12.5; 0 100 1.5; 0 0 1]\n"
         "doffs=10\nbaseline=200\nwidth=6\nheight=4\nndisp=40\nisint=0\nvmin=2\nvmax=30\n"
         "dyavg=0.1\ndymax=0.25\n")


def _mb2014_scene(folder, disp=None):
    folder.mkdir(parents=True)
    (folder / "calib.txt").write_text(CALIB)
    _save(folder / "im0.png", _rgb(4, 6, 1))
    _save(folder / "im1.png", _rgb(4, 6, 2))
    if disp is None:
        disp = np.full((4, 6), 10.0, dtype=np.float32)
        disp[0, 0] = np.inf
        disp[1, 1] = 0.0
        disp[2, 2] = 30.0
    write_pfm(folder / "disp0GT.pfm", disp)
    mask = np.full((4, 6), 255, dtype=np.uint8)
    mask[3, :] = 128
    mask[0, 5] = 0
    _save(folder / "mask0nocc.png", mask)
    return folder


def test_read_middlebury_calib(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text(CALIB)
    c = D.read_middlebury_calib(p)
    np.testing.assert_array_equal(c["cam0"], [[100, 0, 2.5], [0, 100, 1.5], [0, 0, 1]])
    assert c["cam1"][0, 2] == 12.5 and c["cam0"].dtype == np.float64
    assert (c["doffs"], c["baseline"], c["width"], c["height"], c["ndisp"]) == (10, 200, 6, 4, 40)
    assert (c["vmin"], c["vmax"], c["isint"]) == (2, 30, 0)
    assert c["dymax"] == pytest.approx(0.25)


def test_read_middlebury_calib_odd_spacing(tmp_path):
    # Real files have stray spaces around keys and values.
    p = tmp_path / "calib.txt"
    p.write_text("cam0=[ 5 0 1 ; 0 5 1 ; 0 0 1 ] \ncam1=[5 0 1; 0 5 1; 0 0 1]\n doffs= 1.5 \n"
                 "baseline= 3\n")
    c = D.read_middlebury_calib(p)
    assert c["doffs"] == 1.5 and c["baseline"] == 3 and c["cam0"][0, 0] == 5


@pytest.mark.parametrize("text, match", [
    ("cam0=[1 0 0; 0 1 0; 0 0 1]\ndoffs=0\nbaseline=1\n", "cam1"),
    ("cam0=[1 0 0; 0 1 0; 0 0 1]\ncam1=[1 0 0; 0 1 0; 0 0 1]\nbaseline=1\n", "doffs"),
    ("cam0=[1 0 0; 0 1 0]\ncam1=[1 0 0; 0 1 0; 0 0 1]\ndoffs=0\nbaseline=1\n", "cam0"),
    ("cam0 [1 0 0]\n", "key=value"),
    ("cam0=[1 x 0; 0 1 0; 0 0 1]\n", "matrix"),
])
def test_read_middlebury_calib_errors(tmp_path, text, match):
    p = tmp_path / "calib.txt"
    p.write_text(text)
    with pytest.raises(FormatError, match=match):
        D.read_middlebury_calib(p)


def test_middlebury2014_sample(tmp_path):
    _mb2014_scene(tmp_path / "mb14" / "Adirondack")
    ds = D.Middlebury2014(tmp_path / "mb14")
    assert len(ds) == 1 and ds.name == "mb14"
    s = ds[0]
    assert s.name == "mb14/Adirondack" and s.scene == "middlebury/adirondack"
    assert s.depth_kind == "z" and s.truth == "stereo-gt"
    assert s.image.shape == (4, 6, 3) and s.image.dtype == np.float32
    assert 0 <= s.image.min() and s.image.max() <= 1
    # z = 0.2 m * 100 px / (d + 10) px
    assert s.depth.dtype == np.float32
    assert s.depth[0, 1] == pytest.approx(1.0)
    assert s.depth[2, 2] == pytest.approx(0.5)
    assert np.isnan(s.depth[0, 0]) and np.isnan(s.depth[1, 1])
    assert np.isnan(s.disparity[0, 0]) and s.disparity[2, 2] == 30
    k = s.intrinsics
    assert (k.fx, k.cx, k.cy, k.width, k.height) == (100, 2.5, 1.5, 6, 4)
    assert s.meta["baseline_m"] == pytest.approx(0.2) and s.meta["doffs"] == 10
    assert s.meta["mask_nonocc"].dtype == bool
    assert s.meta["mask_nonocc"].sum() == 4 * 6 - 6 - 1
    assert s.meta["mask_occluded"][3].all()
    assert s.meta["image_right_path"].endswith("im1.png")


def test_middlebury2014_single_scene_folder(tmp_path):
    _mb2014_scene(tmp_path / "set" / "Teddy")
    ds = D.Middlebury2014(tmp_path / "set" / "Teddy")
    assert ds.sample_names == ["set/Teddy"]


def test_middlebury2014_disparity_size_mismatch(tmp_path):
    _mb2014_scene(tmp_path / "s" / "A", disp=np.ones((3, 6), np.float32))
    with pytest.raises(FormatError, match="disp0GT"):
        D.Middlebury2014(tmp_path / "s")[0]


def test_middlebury2014_empty(tmp_path):
    with pytest.raises(FormatError, match="no Middlebury 2014 scene"):
        D.Middlebury2014(tmp_path)


# ---------------------------------------------------------------------------
# Middlebury 2001 / 2003
# ---------------------------------------------------------------------------

def _mb2001(root):
    h, w = 4, 5
    t = root / "Tsukuba"
    _save(t / "imL.png", _rgb(h, w, 3))
    _save(t / "imR.png", _rgb(h, w, 4))
    truedisp = np.full((h, w), 80, np.uint8)  # 80 / 16 = 5 px
    truedisp[0, 0] = 0
    _save(t / "truedisp.pgm", truedisp)
    pal = Image.fromarray(np.array([[1, 0, 1, 1, 1]] * h, np.uint8), "P")
    pal.putpalette([0, 0, 0, 255, 255, 255])
    pal.save(t / "nonocc.png")
    c = root / "Cones"
    _save(c / "imL.png", _rgb(h, w, 5))
    _save(c / "disp2.png", np.full((h, w), 40, np.uint8))  # 40 / 4 = 10 px
    v = root / "Venus"
    _save(v / "im2.ppm", _rgb(h, w, 6))
    _save(v / "im6.ppm", _rgb(h, w, 7))
    _save(v / "disp2.pgm", np.full((h, w), 24, np.uint8))  # 24 / 8 = 3 px
    b = root / "bull"
    _save(b / "im6.ppm", _rgb(h, w, 8))
    _save(b / "disp6.pgm", np.full((h, w), 16, np.uint8))
    m = root / "Map"
    _save(m / "im0.pgm", np.full((h, w), 100, np.uint8))
    _save(m / "disp0.pgm", np.full((h, w), 8, np.uint8))
    return root


def test_middlebury2001_layouts(tmp_path):
    ds = D.Middlebury2001(_mb2001(tmp_path / "mb01"))
    assert ds.sample_names == ["mb01/Cones", "mb01/Map", "mb01/Tsukuba", "mb01/Venus",
                               "mb01/bull"]
    by = {s.name.split("/")[1]: s for s in ds}
    assert by["Tsukuba"].disparity[1, 1] == 5 and np.isnan(by["Tsukuba"].disparity[0, 0])
    assert by["Cones"].disparity[0, 0] == 10
    assert by["Venus"].disparity[0, 0] == 3
    assert by["bull"].disparity[0, 0] == 2
    assert by["Map"].disparity[0, 0] == 1
    np.testing.assert_allclose(by["Map"].image, 100 / 255, rtol=1e-6)  # grey -> RGB
    nonocc = by["Tsukuba"].meta["mask_nonocc"]
    assert nonocc.dtype == bool and not nonocc[:, 1].any() and nonocc[:, 0].all()
    for s in ds:
        assert s.depth is None and s.depth_kind == "z" and s.truth == "stereo-gt"
        assert s.disparity.dtype == np.float32
        assert (s.intrinsics.width, s.intrinsics.height) == (5, 4)
        assert s.meta["intrinsics_source"] == "default-fov"


def test_middlebury2001_with_calibration(tmp_path):
    ds = D.Middlebury2001(_mb2001(tmp_path / "mb01"), focal_px=600.0, baseline_m=0.1)
    s = ds[ds.sample_names.index("mb01/Tsukuba")]
    assert s.depth[1, 1] == pytest.approx(600 * 0.1 / 5)
    assert np.isnan(s.depth[0, 0])
    assert s.intrinsics.fx == 600


def test_middlebury2001_needs_both_focal_and_baseline(tmp_path):
    with pytest.raises(InvalidInputError, match="both"):
        D.Middlebury2001(_mb2001(tmp_path / "mb01"), focal_px=600.0)


def test_middlebury_scene_keys_join_variants_and_years(tmp_path):
    _mb2014_scene(tmp_path / "stereo" / "mb14" / "Teddy")
    _mb2014_scene(tmp_path / "stereo" / "mb14" / "MotorcycleE")
    _mb2014_scene(tmp_path / "stereo" / "mb14" / "Motorcycle")
    t = tmp_path / "stereo" / "mb03" / "Teddy"
    _save(t / "imL.png", _rgb(4, 6))
    _save(t / "disp2.png", np.full((4, 6), 40, np.uint8))
    ds = D.Middlebury(tmp_path / "stereo")
    assert dict(zip(ds.sample_names, ds.scenes)) == {
        "mb03/Teddy": "middlebury/teddy", "mb14/Motorcycle": "middlebury/motorcycle",
        "mb14/MotorcycleE": "middlebury/motorcycle", "mb14/Teddy": "middlebury/teddy"}


# ---------------------------------------------------------------------------
# Make3D
# ---------------------------------------------------------------------------

def _make3d_pair(img_dir, depth_dir, ident, grid_shape=(5, 3), hw=(8, 6), value=None):
    h, w = hw
    _save(img_dir / f"img-{ident}.jpg", _rgb(h, w), quality=95)
    grid = np.zeros(grid_shape + (4,), np.float64)
    r = np.arange(grid_shape[0])[:, None] + 1.0
    c = np.arange(grid_shape[1])[None, :]
    grid[:, :, 3] = r + 0.1 * c if value is None else value
    depth_dir.mkdir(parents=True, exist_ok=True)
    scipy.io.savemat(depth_dir / f"depth_sph_corr-{ident}.mat", {"Position3DGrid": grid})
    return grid


def test_make3d_flat_folder(tmp_path):
    grid = _make3d_pair(tmp_path, tmp_path, "manmade6-p-107t0")
    grid[0, 0, 3] = 0.0
    scipy.io.savemat(tmp_path / "depth_sph_corr-manmade6-p-107t0.mat", {"Position3DGrid": grid})
    ds = D.Make3D(tmp_path)
    s = ds[0]
    assert s.name == f"{tmp_path.name}/manmade6-p-107t0" and s.scene == "make3d/manmade6"
    assert s.depth_kind == "range" and s.truth == "laser"
    assert s.image.shape == (8, 6, 3) and s.depth.shape == (5, 3)
    assert s.depth.dtype == np.float32
    assert np.isnan(s.depth[0, 0])
    assert s.depth[2, 1] == pytest.approx(3.1)
    assert s.meta["grid_transposed"] is False
    assert s.meta["position3dgrid"].shape == (5, 3, 4)
    k = s.intrinsics
    # the Make3D camera: 2403.77 px at 2272 px on the long side, scaled to the 8 px one here
    assert (k.width, k.height) == (6, 8) and k.fx == pytest.approx(2403.77 * 8 / 2272)
    assert s.meta["intrinsics_source"] == "make3d-camera"


def test_make3d_unreadable_depth_files_are_format_errors(tmp_path):
    """A truncated .mat raised scipy's MatReadError (a traceback in make3d train), and one
    without Position3DGrid said 'found []' (audit 2026-12-22)."""
    from make3d.errors import FormatError

    _make3d_pair(tmp_path, tmp_path, "a-p-1t0")
    mat = tmp_path / "depth_sph_corr-a-p-1t0.mat"
    mat.write_bytes(b"garbage")
    with pytest.raises(FormatError, match="cannot read Make3D depth file .*a-p-1t0.mat"):
        D.Make3D(tmp_path)[0]
    scipy.io.savemat(mat, {"Other": np.zeros(3)})
    with pytest.raises(FormatError, match=r"found \['Other'\]"):
        D.Make3D(tmp_path)[0]
    mat.write_bytes(mat.read_bytes()[:100])          # cut inside its 128-byte header
    with pytest.raises(FormatError, match="cannot read Make3D depth file"):
        D.Make3D(tmp_path)[0]


def test_make3d_original_layout_and_80m_cap_kept(tmp_path):
    _make3d_pair(tmp_path / "Train400Img", tmp_path / "Train400Depth", "a-p-1t0", value=81.0)
    _make3d_pair(tmp_path / "Test134", tmp_path / "Gridlaserdata", "b-p-2t0")
    _save(tmp_path / "Test134" / "img-nodepth.jpg", _rgb(8, 6))  # skipped: no .mat
    ds = D.Make3D(tmp_path, name="make3d")
    assert ds.sample_names == ["make3d/a-p-1t0", "make3d/b-p-2t0"]
    assert np.all(ds[0].depth == 81.0)


def test_make3d_grid_orientation(tmp_path):
    # The 55x305 grid stays as stored; a (305, 55) copy is turned back.
    _make3d_pair(tmp_path / "a", tmp_path / "a", "x", grid_shape=(55, 305))
    _make3d_pair(tmp_path / "b", tmp_path / "b", "y", grid_shape=(305, 55))
    ds = D.Make3D(tmp_path)
    a, b = ds[0], ds[1]
    assert a.depth.shape == (55, 305) and not a.meta["grid_transposed"]
    assert b.depth.shape == (55, 305) and b.meta["grid_transposed"]
    assert b.depth[3, 7] == pytest.approx(8 + 0.3)  # stored at [7, 3]
    forced = D.Make3D(tmp_path, transpose=True)[0]
    assert forced.depth.shape == (305, 55)


def test_make3d_given_intrinsics_are_scaled(tmp_path):
    _make3d_pair(tmp_path, tmp_path, "x", hw=(8, 6))
    intr = CameraIntrinsics(24.0, 24.0, 5.5, 7.5, 12, 16)
    s = D.Make3D(tmp_path, intrinsics=intr)[0]
    assert s.intrinsics.fx == pytest.approx(12.0) and s.intrinsics.width == 6
    assert s.meta["intrinsics_source"] == "given"


def test_make3d_exif_orientation_applied(tmp_path):
    img = Image.fromarray(_rgb(6, 8))  # stored landscape 8x6
    exif = Image.Exif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise to display
    img.save(tmp_path / "img-r.jpg", exif=exif)
    scipy.io.savemat(tmp_path / "depth_sph_corr-r.mat", {"Position3DGrid": np.ones((5, 3, 4))})
    s = D.Make3D(tmp_path)[0]
    assert s.image.shape == (8, 6, 3)


def test_make3d_errors(tmp_path):
    with pytest.raises(FormatError, match="no pair"):
        D.Make3D(tmp_path)
    _save(tmp_path / "img-a.jpg", _rgb(4, 4))
    scipy.io.savemat(tmp_path / "depth_sph_corr-a.mat", {"Other": np.ones((2, 2))})
    ds = D.Make3D(tmp_path)
    with pytest.raises(FormatError, match="Position3DGrid"):
        ds[0]
    scipy.io.savemat(tmp_path / "depth_sph_corr-a.mat", {"Position3DGrid": np.ones((5, 3))})
    with pytest.raises(FormatError, match=r"\(rows, cols, 4\)"):
        ds[0]
    (tmp_path / "depth_sph_corr-a.mat").write_bytes(b"garbage" * 30)
    with pytest.raises(FormatError):
        ds[0]
    (tmp_path / "sub").mkdir()
    _save(tmp_path / "sub" / "img-a.jpg", _rgb(4, 4))
    with pytest.raises(FormatError, match="two Make3D files"):
        D.Make3D(tmp_path)


def test_make3d_v73_needs_h5py(tmp_path):
    pytest.importorskip("scipy.io.matlab")
    try:
        import h5py  # noqa: F401
        pytest.skip("h5py is installed")
    except ImportError:
        pass
    _save(tmp_path / "img-a.jpg", _rgb(4, 4))
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5"
    header = header.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02IM"
    (tmp_path / "depth_sph_corr-a.mat").write_bytes(header + b"\0" * 512)
    with pytest.raises(FormatError, match="pip install h5py"):
        D.Make3D(tmp_path)[0]


# ---------------------------------------------------------------------------
# RGB-D
# ---------------------------------------------------------------------------

def _u16(arr):
    return Image.fromarray(np.asarray(arr, np.uint16))


def test_rgbd_redwood_layout(tmp_path):
    root = tmp_path / "redwood"
    for i in range(2):
        _save(root / "color" / f"0000{i}.png", _rgb(4, 6, i))
        d = np.full((4, 6), 1500 + i, np.uint16)
        d[0, 0] = 0
        (root / "depth").mkdir(parents=True, exist_ok=True)
        _u16(d).save(root / "depth" / f"0000{i}.png")
    (root / "camera_primesense.json").write_text(json.dumps(
        {"width": 12, "height": 8, "intrinsic_matrix": [10, 0, 0, 0, 12, 0, 5.5, 3.5, 1]}))
    pose = np.eye(4)
    pose[:3, 3] = [1, 2, 3]
    lines = []
    for i in range(2):
        lines.append(f"{i} {i} {i + 1}")
        lines += [" ".join(map(str, row)) for row in (pose if i == 1 else np.eye(4))]
    (root / "trajectory.log").write_text("\n".join(lines) + "\n")
    ds = D.RGBDFolder(root)
    assert ds.sample_names == ["redwood/00000", "redwood/00001"]
    assert ds.scenes == ["rgbd/redwood"] * 2
    # The scene does not depend on the folder the dataset is opened at.
    assert D.RGBDFolder(tmp_path).scenes == ds.scenes
    s = ds[1]
    assert s.depth_kind == "z" and s.truth == "sensor"
    assert s.depth[1, 1] == pytest.approx(1.501) and np.isnan(s.depth[0, 0])
    k = s.intrinsics  # 12x8 json intrinsics scaled to the 6x4 image
    assert (k.fx, k.fy, k.width, k.height) == (5.0, 6.0, 6, 4)
    assert k.cx == pytest.approx((5.5 + 0.5) / 2 - 0.5)
    np.testing.assert_array_equal(s.meta["world_from_camera"], pose)


def test_rgbd_other_formats(tmp_path):
    root = tmp_path / "other_formats"
    root.mkdir()
    h, w = 480, 640
    _save(root / "TUM_color.png", _rgb(h, w))
    tum = np.zeros((h, w), np.uint16)
    tum[10, 10] = 5000 * 2
    _u16(tum).save(root / "TUM_depth.png")
    _save(root / "SUN_color.jpg", _rgb(h, w))
    v = np.zeros((h, w), np.uint16)
    v[5, 5] = 2345  # millimetres, stored rotated left by 3 bits
    stored = ((v << 3) | (v >> 13)).astype(np.uint16)
    _u16(stored).save(root / "SUN_depth.png")
    _save(root / "NYU_color.ppm", _rgb(h, w))
    raw = np.full((h, w), 2047, np.uint16)
    raw[7, 8] = 900
    raw[7, 9] = 1200  # beyond the formula's pole -> unknown
    (root / "NYU_depth.pgm").write_bytes(f"P5 {w} {h} 65535\n".encode()
                                         + raw.astype("<u2").tobytes())
    ds = D.RGBDFolder(root)
    by = {n.split("/")[-1]: i for i, n in enumerate(ds.sample_names)}
    assert set(by) == {"TUM", "SUN", "NYU"}
    tum_s = ds[by["TUM"]]
    assert tum_s.depth[10, 10] == pytest.approx(2.0) and np.isnan(tum_s.depth[0, 0])
    assert tum_s.intrinsics.fx == 525 and tum_s.intrinsics.cx == 319.5
    sun_s = ds[by["SUN"]]
    assert sun_s.depth[5, 5] == pytest.approx(2.345) and np.isnan(sun_s.depth[0, 0])
    nyu_s = ds[by["NYU"]]
    assert nyu_s.depth[7, 8] == pytest.approx(351.3 / (1092.5 - 900))
    assert np.isnan(nyu_s.depth[7, 9]) and np.isnan(nyu_s.depth[0, 0])
    assert nyu_s.meta["registered"] is False
    assert nyu_s.intrinsics.fx == pytest.approx(518.857901)
    assert len(set(ds.scenes)) == 3


def test_rgbd_nyu_demo(tmp_path):
    root = tmp_path / "nyu_demo"
    h, w = 425, 560
    _save(root / "images.png", _rgb(h, w))
    filled = np.full((h, w), 3000, np.uint16)
    rawd = filled.copy()
    rawd[0, :] = 0
    _u16(filled).save(root / "depth.png")
    _u16(rawd).save(root / "rawdepth.png")
    s = D.RGBDFolder(root)[0]
    assert s.name == "nyu_demo"
    assert np.isnan(s.depth[0]).all() and s.depth[1, 1] == pytest.approx(3.0)
    assert np.isfinite(s.meta["depth_filled"]).all()
    k = s.intrinsics
    assert k.cx == pytest.approx(325.582449 - 40) and k.cy == pytest.approx(253.736166 - 44)


def test_rgbd_empty(tmp_path):
    with pytest.raises(FormatError, match="no RGB-D layout"):
        D.RGBDFolder(tmp_path)


# ---------------------------------------------------------------------------
# KITTI
# ---------------------------------------------------------------------------

# Velodyne (x forward, y left, z up) -> camera (x right, y down, z forward).
VELO_R = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], float)
P2 = np.array([[10, 0, 4, 0], [0, 10, 3, 0], [0, 0, 1, 0]], float)
POINTS = np.array([
    [2.0, 0.0, 0.0, 0.5],    # -> pixel (row 3, col 4), z = 2
    [4.0, 0.0, 0.0, 0.5],    # same pixel, farther: the nearer point wins
    [5.0, -0.5, 0.0, 0.5],   # x_cam = 0.5 -> col 4 + 10 * 0.5 / 5 = 5, z = 5
    [-3.0, 0.0, 0.0, 0.5],   # behind the camera
    [1.0, -5.0, 0.0, 0.5],   # outside the image
], np.float32)


def _fmt(a):
    return " ".join(f"{v:.6e}" for v in np.ravel(a))


def _kitti_raw(root):
    date = root / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    _save(drive / "image_02" / "data" / "0000000000.png", _rgb(6, 8))
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    POINTS.tofile(drive / "velodyne_points" / "data" / "0000000000.bin")
    (date / "calib_velo_to_cam.txt").write_text(
        f"calib_time: 15-Mar-2012 11:37:16\nR: {_fmt(VELO_R)}\nT: {_fmt(np.zeros(3))}\n"
        f"delta_f: 0 0\ndelta_c: 0 0\n")
    (date / "calib_cam_to_cam.txt").write_text(
        f"calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n"
        f"R_rect_00: {_fmt(np.eye(3))}\nP_rect_00: {_fmt(P2)}\nP_rect_02: {_fmt(P2)}\n")
    return drive


def _check_kitti_depth(s):
    assert s.depth.shape == (6, 8) and s.depth.dtype == np.float32
    assert s.depth[3, 4] == pytest.approx(2.0)
    assert s.depth[3, 5] == pytest.approx(5.0)
    assert np.isfinite(s.depth).sum() == 2
    assert s.depth_kind == "z" and s.truth == "laser"
    k = s.intrinsics
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (10, 10, 4, 3, 8, 6)


def test_kitti_raw(tmp_path):
    _kitti_raw(tmp_path / "kitti")
    ds = D.KITTI(tmp_path / "kitti")
    assert ds.sample_names == ["kitti/2011_09_26/2011_09_26_drive_0001_sync/0000000000"]
    assert ds.scenes == ["kitti/2011_09_26_drive_0001"]
    s = ds[0]
    _check_kitti_depth(s)
    assert s.meta["points"] == 5 and s.meta["points_in_image"] == 3


def test_kitti_object_layout(tmp_path):
    root = tmp_path / "training"
    _save(root / "image_2" / "000007.png", _rgb(6, 8))
    (root / "velodyne").mkdir()
    POINTS.tofile(root / "velodyne" / "000007.bin")
    (root / "calib").mkdir()
    tr = np.c_[VELO_R, np.zeros(3)]
    (root / "calib" / "000007.txt").write_text(
        f"P0: {_fmt(P2)}\nP1: {_fmt(P2)}\nP2: {_fmt(P2)}\nP3: {_fmt(P2)}\n"
        f"R0_rect: {_fmt(np.eye(3))}\nTr_velo_to_cam: {_fmt(tr)}\n"
        f"Tr_imu_to_velo: {_fmt(tr)}\n\n")
    s = D.KITTI(root)[0]
    assert s.name == "training/000007"
    _check_kitti_depth(s)


def test_kitti_errors(tmp_path):
    drive = _kitti_raw(tmp_path / "kitti")
    (drive / "velodyne_points" / "data" / "0000000000.bin").write_bytes(b"\0" * 20)
    with pytest.raises(FormatError, match="multiple of 4"):
        D.KITTI(tmp_path / "kitti")[0]
    (drive.parent / "calib_velo_to_cam.txt").unlink()
    with pytest.raises(FormatError, match="calib_velo_to_cam"):
        D.KITTI(tmp_path / "kitti")[0]
    with pytest.raises(FormatError, match="no KITTI layout"):
        D.KITTI(tmp_path / "kitti" / "2011_09_26" / "2011_09_26_drive_0001_sync" / "image_02")


# ---------------------------------------------------------------------------
# synth
# ---------------------------------------------------------------------------

def _synth(root, n=3):
    root.mkdir()
    intr = CameraIntrinsics(5.0, 5.0, 2.5, 1.5, 6, 4)
    for i in range(n):
        img = np.random.default_rng(i).random((4, 6, 3)).astype(np.float32)
        depth = np.full((4, 6), 2.0 + i, np.float32)
        depth[0, 0] = np.nan
        pose = np.eye(4)
        pose[0, 3] = i
        D.write_synth_sample(root, i, img, depth, intr,
                             {"scene": f"outdoor-{i // 2}", "world_from_camera": pose,
                              "labels": {"grasp": [[1, 2]]}, "seed": 7})
    D.write_synth_index(root, world="outdoor", count=n, seed=7)
    return intr


def test_synth_round_trip(tmp_path):
    intr = _synth(tmp_path / "syn")
    ds = D.Synth(tmp_path / "syn")
    assert ds.sample_names == ["syn/000000", "syn/000001", "syn/000002"]
    assert ds.scenes == ["outdoor-0", "outdoor-0", "outdoor-1"]
    s = ds[1]
    img = np.random.default_rng(1).random((4, 6, 3)).astype(np.float32)
    np.testing.assert_allclose(s.image, img, atol=0.5 / 255 + 1e-6)
    assert s.depth.dtype == np.float32 and s.depth[1, 1] == 3.0 and np.isnan(s.depth[0, 0])
    assert s.intrinsics == intr
    assert s.depth_kind == "z" and s.truth == "synthetic"
    assert s.meta["world_from_camera"][0, 3] == 1.0
    assert s.meta["labels"] == {"grasp": [[1, 2]]} and s.meta["seed"] == 7
    assert s.meta["world"] == "outdoor"
    header = json.loads((tmp_path / "syn" / "dataset.json").read_text())
    assert header == {"format": "make3d-synth", "version": 1, "world": "outdoor", "count": 3,
                      "seed": 7}
    rec = json.loads((tmp_path / "syn" / "000002.json").read_text())
    assert set(rec) >= {"K", "width", "height", "world_from_camera", "scene", "labels"}
    assert sorted(p.name for p in (tmp_path / "syn").iterdir() if p.name.startswith(".")) == []


def test_synth_count_and_version_checked(tmp_path):
    _synth(tmp_path / "syn")
    (tmp_path / "syn" / "000002.json").unlink()
    with pytest.raises(FormatError, match="count=3"):
        D.Synth(tmp_path / "syn")
    D.write_synth_index(tmp_path / "syn", world="w", count=2)
    hdr = json.loads((tmp_path / "syn" / "dataset.json").read_text())
    hdr["version"] = 2
    (tmp_path / "syn" / "dataset.json").write_text(json.dumps(hdr))
    with pytest.raises(FormatError, match="version"):
        D.Synth(tmp_path / "syn")
    with pytest.raises(FormatError, match="dataset.json"):
        D.Synth(tmp_path)


@pytest.mark.parametrize("kw, match", [
    ({"image": np.zeros((4, 6))}, "RGB"),
    ({"image": np.full((4, 6, 3), 2.0)}, r"\[0, 1\]"),
    ({"depth": np.zeros((3, 6), np.float32)}, "depth"),
    ({"intrinsics": CameraIntrinsics(5.0, 5.0, 2.5, 1.5, 12, 8)}, "scale_intrinsics"),
    ({"meta": {"world_from_camera": np.eye(3)}}, "4, 4"),
    ({"meta": {"labels": {"x": object()}}}, "JSON"),
    ({"index": -1}, "0..999999"),
])
def test_write_synth_sample_rejects(tmp_path, kw, match):
    args = {"index": 0, "image": np.zeros((4, 6, 3), np.uint8),
            "depth": np.ones((4, 6), np.float32),
            "intrinsics": CameraIntrinsics(5.0, 5.0, 2.5, 1.5, 6, 4), "meta": {}}
    args.update(kw)
    with pytest.raises(InvalidInputError, match=match):
        D.write_synth_sample(tmp_path, **args)
    assert list(tmp_path.iterdir()) == []


def test_write_synth_sample_takes_a_render_rounded_past_one(tmp_path):
    img = np.full((4, 6, 3), 1.0000001, np.float32)
    D.write_synth_sample(tmp_path, 0, img, np.ones((4, 6), np.float32),
                         CameraIntrinsics(5.0, 5.0, 2.5, 1.5, 6, 4), {})
    D.write_synth_index(tmp_path, world="w", count=1)
    assert (D.Synth(tmp_path)[0].image == 1.0).all()


# ---------------------------------------------------------------------------
# open_dataset, containers, splits
# ---------------------------------------------------------------------------

def test_open_dataset_kinds_and_detection(tmp_path):
    _mb2014_scene(tmp_path / "all" / "stereo" / "mb14" / "Adirondack")
    _mb2001(tmp_path / "all" / "stereo" / "mb01")
    _synth(tmp_path / "all" / "syn")
    _kitti_raw(tmp_path / "all" / "kitti")
    _make3d_pair(tmp_path / "all" / "m3d" / "Test134", tmp_path / "all" / "m3d" / "Grid", "q")
    assert type(D.open_dataset(f"middlebury2014:{tmp_path / 'all/stereo/mb14'}")) is \
        D.Middlebury2014
    assert type(D.open_dataset(f"synth:{tmp_path / 'all/syn'}")) is D.Synth
    assert type(D.open_dataset(tmp_path / "all" / "syn")) is D.Synth
    assert type(D.open_dataset(str(tmp_path / "all" / "m3d"))) is D.Make3D
    assert type(D.open_dataset(str(tmp_path / "all" / "kitti"))) is D.KITTI
    mb = D.open_dataset(f"middlebury:{tmp_path / 'all' / 'stereo'}")
    assert len(mb) == 6
    stereo = D.open_dataset(tmp_path / "all" / "stereo")
    assert isinstance(stereo, D.ConcatDataset) and stereo.name == "stereo" and len(stereo) == 6
    everything = D.open_dataset(tmp_path / "all")
    assert len(everything) == 6 + 3 + 1 + 1
    assert len(set(everything.sample_names)) == len(everything)
    assert set(D.DATASET_KINDS) >= {"make3d", "middlebury", "rgbd", "kitti", "synth"}


def test_open_dataset_errors(tmp_path):
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    with pytest.raises(FormatError, match=r"empty: no dataset layout.*tried synth"):
        D.open_dataset(tmp_path / "empty")
    with pytest.raises(FormatError, match="does not exist"):
        D.open_dataset(tmp_path / "missing")
    with pytest.raises(InvalidInputError, match="unknown dataset kind 'nyu'"):
        D.open_dataset(f"nyu:{tmp_path}")
    with pytest.raises(FormatError, match="no Middlebury"):
        D.open_dataset(f"middlebury:{tmp_path / 'empty'}")


def test_dataset_protocol(tmp_path):
    _synth(tmp_path / "syn")
    ds = D.open_dataset(tmp_path / "syn")
    assert len(ds) == 3 and [s.name for s in ds] == ds.sample_names
    assert ds[-1].name == "syn/000002" and ds[np.int64(0)].name == "syn/000000"
    with pytest.raises(IndexError):
        ds[3]
    with pytest.raises(TypeError):
        ds["0"]
    _synth(tmp_path / "syn2", n=2)
    both = D.ConcatDataset([ds, D.open_dataset(tmp_path / "syn2")], name="c")
    assert len(both) == 5 and both[3].name == "syn2/000000" and both[-1].name == "syn2/000001"
    assert both.scenes[3:] == ["outdoor-0", "outdoor-0"]
    with pytest.raises(InvalidInputError, match="share sample names"):
        D.ConcatDataset([ds, D.Subset(ds, [2], name="other")])
    # slices are lazy subsets, of every kind of dataset
    part = ds[1:]
    assert isinstance(part, D.Subset) and part.sample_names == ["syn/000001", "syn/000002"]
    assert part[::-1][0].name == "syn/000002" and both[-2:].sample_names == both.sample_names[3:]


def _scene_dataset(tmp_path, scenes):
    root = tmp_path / "syn"
    root.mkdir()
    intr = CameraIntrinsics(5.0, 5.0, 1.5, 1.5, 4, 4)
    for i, sc in enumerate(scenes):
        D.write_synth_sample(root, i, np.zeros((4, 4, 3)), np.ones((4, 4), np.float32), intr,
                             {"scene": sc})
    D.write_synth_index(root, world="w", count=len(scenes))
    return D.Synth(root)


def test_split_by_scene(tmp_path):
    scenes = ["a"] * 4 + ["b"] * 2 + ["c"] * 2 + ["d"] * 1 + ["e"] * 3
    ds = _scene_dataset(tmp_path, scenes)
    train, test = D.split_by_scene(ds, 0.25, rng=3)
    assert not set(train.scenes) & set(test.scenes)
    assert sorted(train.indices + test.indices) == list(range(len(scenes)))
    assert len(test) >= 3 and len(set(train.scenes)) >= 1
    again = D.split_by_scene(ds, 0.25, rng=3)
    assert again[1].indices == test.indices
    _, test_big = D.split_by_scene(ds, 0.99, rng=0)
    assert 0 < len(set(test_big.scenes)) <= 4  # one scene always stays in train
    with pytest.raises(InvalidInputError, match="test_fraction"):
        D.split_by_scene(ds, 1.0)


def test_split_needs_two_scenes(tmp_path):
    ds = _scene_dataset(tmp_path, ["a", "a"])
    with pytest.raises(InvalidInputError, match="at least two"):
        D.split_by_scene(ds, 0.5)
    with pytest.raises(InvalidInputError, match="at least two"):
        D.leave_scene_out(ds)


def test_leave_scene_out(tmp_path):
    ds = _scene_dataset(tmp_path, ["x", "y", "x", "z"])
    folds = list(D.leave_scene_out(ds))
    assert [f[0] for f in folds] == ["x", "y", "z"]
    scene, train, test = folds[0]
    assert test.indices == [0, 2] and train.indices == [1, 3]
    assert test[1].scene == "x"


def _save_npz_as(path):
    """An .npz archive written under the name ``path`` (e.g. a .npy name)."""
    np.savez(path.with_suffix(".tmp.npz"), a=np.ones(3))
    path.with_suffix(".tmp.npz").replace(path)


@pytest.mark.parametrize("write, words", [
    (lambda p: p.write_bytes(b"junk junk\n"), "not NumPy .npy/.npz data"),
    (lambda p: p.write_bytes(b""), "empty"),
    (lambda p: np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True),
     "Python objects"),
    (_save_npz_as, "an .npz archive"),
    (lambda p: np.save(p, np.ones(3)), r"shape \(3,\)"),
])
def test_synth_junk_depth_is_one_line_naming_the_file(tmp_path, write, words):
    _synth(tmp_path / "syn")
    bad = tmp_path / "syn" / "000001.depth.npy"
    write(bad)
    ds = D.Synth(tmp_path / "syn")
    with pytest.raises(FormatError, match=f"000001.depth.npy is not a valid depth array.*{words}") \
            as info:
        ds[1]
    msg = str(info.value)
    assert "pickle" not in msg and "make3d synth" in msg and "\n" not in msg
    assert ds[0].depth.shape == (4, 6)  # the other samples still read


@pytest.mark.parametrize("spec", ["", "  ", "synth:", "rgbd: "])
def test_a_dataset_spec_without_a_folder_is_refused(spec):
    """`make3d eval ""` scanned the current folder (audit 2026-12-22)."""
    with pytest.raises(InvalidInputError, match="names no folder"):
        D.open_dataset(spec)
