"""Stereo matching, uncertainty and stereo + mono fusion (make3d.core.stereo, issue 5)."""

import warnings

import cv2
import numpy as np
import pytest

from make3d.core import stereo as st
from make3d.errors import InvalidInputError


def texture(h, w, seed=2376609660, sigma=1.2):
    """A random RGB texture in [0, 1] with some smoothness (so it matches well)."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 1, (h, w, 3)).astype(np.float32)
    return np.clip(cv2.GaussianBlur(t, (0, 0), sigma), 0, 1)


def shifted_pair(disparity, h=96, w=160, seed=2376609660):
    """Left view and a right view shifted by a known (possibly fractional) disparity."""
    big = texture(h, w + 32, seed)
    cols = np.arange(w, dtype=np.float32)[None, :].repeat(h, 0) + 16
    rows = np.arange(h, dtype=np.float32)[:, None].repeat(w, 1)
    left = big[:, 16:16 + w]
    right = cv2.remap(big, cols + np.float32(disparity), rows, cv2.INTER_LINEAR)
    # right[x] = left[x + d]: a point at left column x is at x - d in the right view
    return left, right


@pytest.fixture(scope="module")
def motorcycle():
    skdata = pytest.importorskip("skimage.data")
    left, right, gt = skdata.stereo_motorcycle()
    gt = np.where(np.isfinite(gt), gt, np.nan).astype(np.float32)
    H, W = gt.shape
    # Middlebury 2014 Motorcycle, quarter size (its calib.txt)
    calib = st.StereoCalib(999.421, 999.421, 294.182, 252.932, 0.193001, W, H, 32.778, 70)
    return left, right, gt, calib


@pytest.mark.parametrize("backend", st.BACKENDS)
@pytest.mark.parametrize("d", [7, 12])
def test_known_integer_disparity(backend, d):
    left, right = shifted_pair(d)
    m = st.match(left, right, backend, 0, 32)
    inner = m.disparity[8:-8, 40:-8]
    assert np.isfinite(inner).mean() > 0.9
    assert np.nanmedian(np.abs(inner - d)) < 0.25
    assert np.nanmean(np.abs(inner - d) > 1) < 0.02


def test_sad_subpixel_refinement():
    left, right = shifted_pair(6.5)
    m = st.match_sad(left, right, 0, 16)
    inner = m.disparity[8:-8, 30:-8]
    err = np.abs(inner - 6.5)
    # integer winner-take-all would be 0.5 px off everywhere
    assert np.nanmedian(err) < 0.2


def test_sad_rejects_textureless_and_ambiguous_pixels():
    left, right = shifted_pair(5, w=200)
    left = left.copy()
    right = right.copy()
    left[:, 100:160] = 0.5   # a flat wall in both views
    right[:, 95:155] = 0.5
    m = st.match_sad(left, right, 0, 16)
    assert np.isnan(m.disparity[10:-10, 115:145]).all()
    assert np.isfinite(m.disparity[10:-10, 30:80]).mean() > 0.9
    assert (m.confidence[~m.valid] == 0).all()
    assert (m.confidence[m.valid] > 0).all() and (m.confidence <= 1).all()


def test_sgbm_padding_matches_the_left_border():
    left, right = shifted_pair(10)
    plain = st.match_sgbm(left, right, 0, 32, pad_left=False)
    padded = st.match_sgbm(left, right, 0, 32)
    assert np.isnan(plain.disparity[:, :32]).all()
    border = padded.disparity[8:-8, 12:32]
    assert np.isfinite(border).mean() > 0.8
    assert np.nanmedian(np.abs(border - 10)) < 0.5


def test_motorcycle_matchers_against_truth(motorcycle):
    left, right, gt, calib = motorcycle
    ok = np.isfinite(gt)
    sgbm = st.match_sgbm(left, right, 0, 80, pad_left=False).disparity
    filled = st.fill_holes(sgbm)
    ours = st.match_sad(left, right, 0, 80).disparity

    def bad2(d):
        v = ok & np.isfinite(d)
        return np.mean(np.abs(d - gt)[v] > 2), 1 - v.sum() / ok.sum()

    b_ours, inv_ours = bad2(ours)
    b_sgbm, inv_sgbm = bad2(sgbm)
    assert b_ours < 0.08 and inv_ours < 0.3           # measured 0.047 / 0.22
    assert b_ours <= 1.2 * b_sgbm                     # within 20 % of SGBM (0.062)
    assert np.isfinite(filled).all()
    assert bad2(filled)[0] < 0.15


def test_fused_beats_filled_sgbm_on_motorcycle(motorcycle):
    from make3d.io.models import load_model

    left, right, gt, calib = motorcycle
    ok = np.isfinite(gt)
    res = st.estimate_stereo_depth(left, right, calib, load_model())
    assert res.depth.dtype == np.float32 and res.depth.shape == gt.shape
    assert np.isfinite(res.depth).all() and (res.depth > 0).all()
    np.testing.assert_allclose(res.depth, calib.depth(res.disparity), rtol=1e-4)
    filled = st.fill_holes(st.match_sgbm(left, right, 0, 80, pad_left=False).disparity)
    fused_bad = np.mean(np.abs(res.disparity - gt)[ok] > 2)
    filled_bad = np.mean(np.abs(filled - gt)[ok] > 2)
    assert fused_bad < filled_bad                     # measured 0.084 vs 0.097
    # stereo is kept where it matched, the MRF fills the rest
    assert (res.source[res.stereo.valid] == 1).all()
    assert np.isin(res.source[~res.stereo.valid], (2, 3)).all()   # fused surface, occlusion
    assert res.labels is not None and res.alpha.shape[0] == res.labels.max() + 1
    assert 0.5 < res.mono_scale < 2.0
    assert ((res.confidence >= 0) & (res.confidence <= 1)).all()
    assert res.rectification["row_offset_px"] < 1
    # the fused surface stays within the searched disparities (a plane extrapolated past
    # them gave -11.8 px here, 37 pixels)
    lo = res.stereo.min_disparity
    assert (res.disparity >= lo).all()
    assert (res.disparity <= lo + res.stereo.num_disparities).all()


def test_pointwise_fusion_is_dense(motorcycle):
    from make3d.io.models import load_model

    left, right, gt, calib = motorcycle
    res = st.estimate_stereo_depth(left, right, calib, load_model(), fusion="point-laplacian")
    assert np.isfinite(res.depth).all()
    ok = np.isfinite(gt)
    assert np.mean(np.abs(res.disparity - gt)[ok] > 2) < 0.2
    assert res.labels is None and res.method == "sgbm+point-laplacian"


def test_uncertainty_grows_with_distance():
    calib = st.StereoCalib.from_focal_baseline(500.0, 0.2, 64, 64)
    g = np.array([50.0, 10.0, 2.0])
    sigma = st.log_depth_sigma(g, calib)
    z = calib.depth(g)
    assert np.all(np.diff(z) > 0) and np.all(np.diff(sigma) > 0)
    np.testing.assert_allclose(sigma, st.SIGMA_G / g, rtol=1e-6)
    # sigma_log z is linear in depth: sigma = sigma_g z / (f B)
    np.testing.assert_allclose(sigma, st.SIGMA_G * z / (500.0 * 0.2), rtol=1e-5)


def test_confidence_lower_far_away():
    near_l, near_r = shifted_pair(20, w=200)
    far_l, far_r = shifted_pair(3, w=200)
    left = np.concatenate([near_l, far_l], axis=0)
    right = np.concatenate([near_r, far_r], axis=0)
    calib = st.StereoCalib.from_focal_baseline(300.0, 0.1, 200, 192)
    res = st.estimate_stereo_depth(left, right, calib, fusion="none", min_disparity=0,
                                   max_disparity=32, check_rectification=False)
    near = res.confidence[10:80, 60:190]
    far = res.confidence[106:180, 60:190]
    assert np.nanmedian(near) > np.nanmedian(far) > 0
    assert np.nanmedian(res.sigma[106:180, 60:190]) > 3 * np.nanmedian(res.sigma[10:80, 60:190])


def test_disparity_depth_round_trip():
    calib = st.StereoCalib.from_focal_baseline(700.0, 0.12, 640, 480, doffs=4.0)
    g = np.array([[0.0, 10.0, -5.0, np.nan, 84.0]], np.float32)
    z = st.disparity_to_depth(g, calib)
    assert np.isnan(z[0, 2]) and np.isnan(z[0, 3]) and np.isfinite(z[0, 0])
    np.testing.assert_allclose(z[0, 1], 700 * 0.12 / 14.0, rtol=1e-6)
    np.testing.assert_allclose(st.depth_to_disparity(z, calib)[0, [0, 1, 4]], g[0, [0, 1, 4]],
                               rtol=1e-5, atol=1e-4)


def test_fill_holes_takes_the_farther_neighbour():
    d = np.array([[5.0, np.nan, np.nan, 2.0], [np.nan, 3.0, np.nan, np.nan],
                  [np.nan] * 4])
    f = st.fill_holes(d)
    np.testing.assert_array_equal(f[0], [5, 2, 2, 2])
    np.testing.assert_array_equal(f[1], [3, 3, 3, 3])
    assert np.isfinite(f).all()


# --------------------------------------------------------------------------- calibration

def _mb_calib(**over):
    c = {"cam0": np.array([[100.0, 0, 50], [0, 100, 40], [0, 0, 1]]),
         "cam1": np.array([[100.0, 0, 60], [0, 100, 40], [0, 0, 1]]),
         "doffs": 10.0, "baseline": 200.0, "width": 101, "height": 81, "ndisp": 40}
    c.update(over)
    return c


def test_middlebury_calibration():
    c = st.StereoCalib.from_middlebury(_mb_calib(), 101, 81)
    assert (c.fx, c.baseline_m, c.doffs, c.ndisp) == (100.0, 0.2, 10.0, 40)
    assert c.intrinsics.width == 101
    np.testing.assert_allclose(c.depth(np.float32(10.0)), 100 * 0.2 / 20.0)


@pytest.mark.parametrize("over, match", [
    ({"cam1": np.array([[90.0, 0, 60], [0, 90, 40], [0, 0, 1]])}, "inconsistent"),
    ({"cam1": np.array([[100.0, 0, 60], [0, 100, 47], [0, 0, 1]])}, "inconsistent"),
    ({"doffs": 3.0}, "doffs"),
    ({"baseline": -5.0}, "baseline"),
    # audit 2026-12-22: an internal error, 'must share the focal length' for a shared
    # negative one, and 'for -718x496 images'
    ({"width": "abc"}, r"calibration's width \(pixels\) must be a whole number >= 1, got 'abc'"),
    ({"width": -101}, r"width \(pixels\) must be a whole number >= 1, got -101"),
    ({"cam0": np.array([[-100.0, 0, 50], [0, -100, 40], [0, 0, 1]]),
      "cam1": np.array([[-100.0, 0, 60], [0, -100, 40], [0, 0, 1]])}, "must be positive"),
    ({"cam0": np.array([[1e400, 0, 50], [0, 1e400, 40], [0, 0, 1]])}, "non-finite"),
])
def test_inconsistent_middlebury_calibration(over, match):
    with pytest.raises(InvalidInputError, match=match):
        st.StereoCalib.from_middlebury(_mb_calib(**over), 101, 81)


@pytest.mark.parametrize("baseline_line, match", [
    ("", "no 'baseline=' line"), ("baseline=0", "baseline must be a positive number")])
def test_calib_file_without_a_usable_baseline(tmp_path, baseline_line, match):
    from make3d.errors import FormatError
    from make3d.io.datasets import read_middlebury_calib

    path = tmp_path / "calib.txt"
    path.write_text("cam0=[100 0 50; 0 100 40; 0 0 1]\ncam1=[100 0 60; 0 100 40; 0 0 1]\n"
                    f"doffs=10\n{baseline_line}\nwidth=101\nheight=81\n")
    with pytest.raises(FormatError, match=match) as err:
        read_middlebury_calib(path)
    assert str(path) in str(err.value)


def test_calibration_for_another_size():
    with pytest.raises(InvalidInputError, match="for 101x81 images but the pair is 200x160"):
        st.StereoCalib.from_middlebury(_mb_calib(), 200, 160)


def test_kitti_calibration():
    P2 = np.array([721.5, 0, 609.6, 44.86, 0, 721.5, 172.9, 0.2164, 0, 0, 1, 0.00274])
    P3 = np.array([721.5, 0, 609.6, -339.5, 0, 721.5, 172.9, 2.2, 0, 0, 1, 0.0027])
    c = st.StereoCalib.from_kitti({"P2": P2, "P3": P3}, 1242, 375)
    np.testing.assert_allclose(c.baseline_m, (44.86 + 339.5) / 721.5)
    assert c.doffs == 0.0
    with pytest.raises(InvalidInputError, match="P2 and P3"):
        st.StereoCalib.from_kitti({"P0": P2}, 1242, 375)
    with pytest.raises(InvalidInputError, match="not to the right"):
        st.StereoCalib.from_kitti({"P2": P3, "P3": P2}, 1242, 375)
    zero = P2.copy()
    zero[[0, 5]] = 0.0                 # f = 0: was a numpy warning, then 'baseline nan m'
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InvalidInputError, match="focal lengths must be positive"):
            st.StereoCalib.from_kitti({"P2": zero, "P3": zero}, 1242, 375)


def test_calib_files_as_editors_save_them(tmp_path):
    """A byte-order mark (Windows Notepad) hid the cam0= line; a matrix of the wrong size
    was shown as a numpy repr over two lines (audit 2026-12-22)."""
    from make3d.errors import FormatError
    from make3d.io.datasets import read_middlebury_calib

    text = ("cam0=[100 0 50; 0 100 40; 0 0 1]\r\ncam1=[100 0 60; 0 100 40; 0 0 1]\r\n"
            "doffs=10\r\nbaseline=200\r\n")
    path = tmp_path / "calib.txt"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert read_middlebury_calib(path)["cam0"][0, 0] == 100.0
    path.write_text(text.replace("[100 0 50; 0 100 40; 0 0 1]", "[100 0; 0 100]", 1))
    with pytest.raises(FormatError, match=r"expected cam0=\[3x3 matrix\], got a 2x2 matrix$"):
        read_middlebury_calib(path)


def test_a_pair_that_is_no_images_is_named():
    calib = st.StereoCalib.from_focal_baseline(500.0, 0.1, 64, 48)
    for bad in (None, np.zeros(5)):
        with pytest.raises(InvalidInputError, match="left must be an .* image array"):
            st.estimate_stereo_depth(bad, np.zeros((48, 64)), calib, fusion="none")


def test_bad_calibration_values():
    with pytest.raises(InvalidInputError, match="baseline_m must be a finite number > 0"):
        st.StereoCalib.from_focal_baseline(100.0, 0.0, 64, 64)
    with pytest.raises(InvalidInputError, match="fx must be a finite number > 0, got nan"):
        st.StereoCalib.from_focal_baseline(float("nan"), 0.1, 64, 64)
    for kw, match in ((dict(width=640.5), "width .* whole number"), (dict(ndisp=-5), "ndisp"),
                      (dict(width="640"), "width"), (dict(doffs=None), "doffs")):
        args = dict(fx=700, fy=700, cx=320, cy=240, baseline_m=0.1, width=640, height=480)
        with pytest.raises(InvalidInputError, match=match):
            st.StereoCalib(**{**args, **kw})
    # numbers from a numpy matrix are welcome, and stored as Python numbers
    K = np.array([[935, 0, 148], [0, 935, 138], [0, 0, 1]])
    c = st.StereoCalib(K[0, 0], K[1, 1], K[0, 2], K[1, 2], 0.16, np.int64(347), 277)
    assert c.fx == 935.0 and type(c.fx) is float and type(c.width) is int


def test_bad_arguments_of_estimate_stereo_depth_are_named(motorcycle):
    from make3d.io.models import load_model

    left, right, _, calib = motorcycle
    model = load_model()
    for kw, match in ((dict(sigma_g=-1.0), "sigma_g"), (dict(sigma_g=float("nan")), "sigma_g"),
                      (dict(keep_px=-1), "keep_px"), (dict(max_disparity=float("nan")),
                                                      "max_disparity"),
                      (dict(min_disparity="5"), "min_disparity"),
                      (dict(fusion_options={"stride": 0}), "stride"),
                      (dict(settings={"work_lng": 92}), "unknown pipeline setting 'work_lng'"),
                      (dict(settings="abc"), "settings must be a dict")):
        with pytest.raises(InvalidInputError, match=match):
            st.estimate_stereo_depth(left, right, calib, model, **kw)


# --------------------------------------------------------------------------- bad input

def test_pairs_of_different_sizes():
    left, right = shifted_pair(5)
    with pytest.raises(InvalidInputError, match="a rectified pair has one size"):
        st.check_pair(left, right[:, :-4])
    calib = st.StereoCalib.from_focal_baseline(100.0, 0.1, 160, 96)
    with pytest.raises(InvalidInputError, match="one size"):
        st.estimate_stereo_depth(left, right[:-2], calib, fusion="none")


def test_calibration_size_must_match_the_pair():
    left, right = shifted_pair(5)
    calib = st.StereoCalib.from_focal_baseline(100.0, 0.1, 320, 96)
    with pytest.raises(InvalidInputError, match="calibration is for 320x96"):
        st.estimate_stereo_depth(left, right, calib, fusion="none")


def test_unrectified_pair_is_detected(motorcycle):
    left, right, _, calib = motorcycle
    L, R = st.check_pair(left, right)
    info = st.check_rectified(L, R)
    assert info["matches"] >= st.MIN_FEATURE_MATCHES and info["row_offset_px"] < 1
    M = np.float32([[1, 0, 0], [0, 1, 9]])
    moved = cv2.warpAffine(right, M, (right.shape[1], right.shape[0]))
    with pytest.raises(InvalidInputError, match=r"not rectified.*(8\.\d|9\.\d) px apart vert"):
        st.estimate_stereo_depth(left, moved, calib, fusion="none")
    M = cv2.getRotationMatrix2D((370.0, 250.0), 6.0, 1.0)
    turned = cv2.warpAffine(right, M, (right.shape[1], right.shape[0]))
    with pytest.raises(InvalidInputError, match="not rectified"):
        st.estimate_stereo_depth(left, turned, calib, fusion="none")


def test_disparity_out_of_range(motorcycle):
    left, right, _, calib = motorcycle
    with pytest.raises(InvalidInputError, match="disparity out of range.*raise the maximum disparity"):
        st.estimate_stereo_depth(left, right, calib, fusion="none", max_disparity=20)
    with pytest.raises(InvalidInputError, match="swapped"):
        st.estimate_stereo_depth(right, left, replace_ndisp(calib), fusion="none")
    with pytest.raises(InvalidInputError, match="leaves no room"):
        st.disparity_range(100, min_disparity=0, max_disparity=120)
    with pytest.raises(InvalidInputError, match="must be above"):
        st.disparity_range(100, min_disparity=30, max_disparity=10)


@pytest.mark.parametrize("fusion", ["plane", "point-laplacian", "none"])
def test_matches_that_all_lie_past_infinity_are_refused(fusion):
    """A doffs of -200 px put every match past infinity: the fused result was the monocular
    depth alone, reported as 'stereo matched 90 %' with exit 0 (audit 2026-12-22)."""
    from dataclasses import replace

    from make3d.io.models import load_model

    left, right = shifted_pair(6.0)
    calib = st.StereoCalib.from_focal_baseline(200.0, 0.1, 160, 96, doffs=-200.0)
    model = None if fusion == "none" else load_model()
    with pytest.raises(InvalidInputError, match=r"no matched pixel has a positive disparity "
                                                r"\+ doffs \(matched \d+\.\.\d+ px, doffs -200"):
        st.estimate_stereo_depth(left, right, calib, model, fusion=fusion)
    ok = st.estimate_stereo_depth(left, right, replace(calib, doffs=0.0), model, fusion=fusion)
    assert np.isfinite(ok.depth).mean() > 0.5


def test_ndisp_of_the_image_width_is_no_bound(motorcycle):
    """ETH3D's calib.txt says ndisp = width: the range then comes from the features."""
    from dataclasses import replace

    left, right, gt, calib = motorcycle
    W = gt.shape[1]
    eth = st.estimate_stereo_depth(left, right, replace(calib, ndisp=W), fusion="none")
    free = st.estimate_stereo_depth(left, right, replace_ndisp(calib), fusion="none")
    np.testing.assert_array_equal(eth.disparity, free.disparity)
    assert np.nanmedian(np.abs(eth.disparity - gt)) < 1.0


def replace_ndisp(calib):
    from dataclasses import replace
    return replace(calib, ndisp=None)


def test_options_are_checked():
    left, right = shifted_pair(5)
    calib = st.StereoCalib.from_focal_baseline(100.0, 0.1, 160, 96)
    with pytest.raises(InvalidInputError, match="backend"):
        st.estimate_stereo_depth(left, right, calib, backend="census", fusion="none")
    with pytest.raises(InvalidInputError, match="needs a monocular model"):
        st.estimate_stereo_depth(left, right, calib)
    with pytest.raises(InvalidInputError, match="odd"):
        st.match_sad(left, right, 0, 16, window=4)
    with pytest.raises(InvalidInputError, match="multiple of 16"):
        st.match_sgbm(left, right, 0, 20)


def test_unknown_matcher_and_fusion_options_are_named():
    left, right = shifted_pair(5)
    calib = st.StereoCalib.from_focal_baseline(100.0, 0.1, 160, 96)
    kw = dict(max_disparity=16, check_rectification=False)
    with pytest.raises(InvalidInputError, match=r"'bogus' for match_sgbm\(\); it accepts "
                                                r"'block', 'uniqueness'"):
        st.estimate_stereo_depth(left, right, calib, fusion="none", matcher_options={"bogus": 1},
                                 **kw)
    with pytest.raises(InvalidInputError, match="'block' for match_sad"):
        st.match(left, right, "sad", 0, 16, block=5)
    # checked before any work, so a model-free call is enough to reach the check
    with pytest.raises(InvalidInputError, match="'stride'.*fusion='none'"):
        st.estimate_stereo_depth(left, right, calib, fusion="none", fusion_options={"stride": 2},
                                 **kw)
    from make3d.io.models import load_model

    model = load_model()
    with pytest.raises(InvalidInputError, match=r"'bogus' for fuse_plane\(\); it accepts "
                                                r"'stride'"):
        st.estimate_stereo_depth(left, right, calib, model, fusion_options={"bogus": 1}, **kw)
    with pytest.raises(InvalidInputError, match="'solver' for fuse_plane"):  # set by the caller
        st.estimate_stereo_depth(left, right, calib, model, fusion_options={"solver": "x"}, **kw)
    with pytest.raises(InvalidInputError, match="fuse_pointwise.*accepts no options"):
        st.estimate_stereo_depth(left, right, calib, model, fusion="point-laplacian",
                                 fusion_options={"stride": 2}, **kw)


def test_a_model_that_is_not_a_depth_model_is_refused():
    left, right = shifted_pair(5)
    calib = st.StereoCalib.from_focal_baseline(100.0, 0.1, 160, 96)
    with pytest.raises(InvalidInputError, match="needs a depth model, got a str"):
        st.estimate_stereo_depth(left, right, calib, "model.npz", max_disparity=16,
                                 check_rectification=False)
    m = st.match(left, right, "sgbm", 0, 16)
    for fuse in (st.fuse_plane, st.fuse_pointwise):
        with pytest.raises(InvalidInputError, match=f"{fuse.__name__} needs a depth model"):
            fuse(left, calib, m, None)


def test_float_pair_outside_unit_range_is_refused():
    left, right = shifted_pair(5)
    calib = st.StereoCalib.from_focal_baseline(100.0, 0.1, 160, 96)
    kw = dict(fusion="none", max_disparity=16, check_rectification=False)
    with pytest.raises(InvalidInputError, match=r"left is a float image .*divide 8-bit data "
                                                r"by 255 \(or pass it as uint8\)"):
        st.estimate_stereo_depth(left * 255, right * 255, calib, **kw)
    holed = right.copy()
    holed[3, 4] = np.nan
    with pytest.raises(InvalidInputError, match="right contains NaN"):
        st.check_pair(left, holed)
    # uint8, and floats a rounding error past 1, still work
    as_u8 = (np.rint(left * 255).astype(np.uint8), np.rint(right * 255).astype(np.uint8))
    a = st.estimate_stereo_depth(*as_u8, calib, **kw)
    b = st.estimate_stereo_depth(as_u8[0] / 255 * (1 + 1e-6), as_u8[1] / 255, calib, **kw)
    np.testing.assert_array_equal(a.disparity, b.disparity)


# --------------------------------------------------------------------------- fusion terms

def test_smooth_stereo_grid_fills_holes():
    R, C = 9, 18
    true = np.log(np.linspace(2.0, 4.0, C))[None, :].repeat(R, 0)
    weight = np.full((R, C), 50.0)
    weight[:, 6:12] = 0.0
    target = np.where(weight > 0, true, np.nan)
    out = st.smooth_stereo_grid(target, weight)
    assert np.isfinite(out).all()
    # kept where measured, between the two sides in the hole
    np.testing.assert_allclose(out[:, :6], true[:, :6], atol=1e-3)
    hole = out[:, 6:12]
    assert (hole >= true[0, 5] - 1e-3).all() and (hole <= true[0, 12] + 1e-3).all()


def test_pointwise_extra_data_term():
    from make3d.core.pointwise import PointwiseModel, predict_pointwise, pointwise_features

    rng = np.random.default_rng(7)
    feats = pointwise_features(rng.uniform(0, 1, (90, 90, 17)).astype(np.float32), (9, 9))
    M = 81
    pm = PointwiseModel(grid_shape=(9, 9), n_rows=1,
                        theta_laplacian=np.r_[np.zeros(646), 1.0][None],
                        v_laplacian=np.r_[np.zeros(646), 0.3][None],
                        u_laplacian=np.tile(np.r_[np.zeros(170), 0.5], (1, 3, 1)),
                        floor_laplacian=np.full(4, 1e-3),
                        theta_gaussian=np.r_[np.zeros(646), 1.0][None],
                        v_gaussian=np.r_[np.zeros(646), 0.09][None],
                        u_gaussian=np.tile(np.r_[np.zeros(170), 0.25], (1, 3, 1)),
                        floor_gaussian=np.full(4, 1e-3))
    target = np.full(M, 2.0)
    weight = np.zeros(M)
    weight[:40] = 1e3
    for method in ("laplacian", "gaussian"):
        mono = predict_pointwise(pm, feats, method=method)
        np.testing.assert_allclose(mono, 1.0, atol=1e-3)
        fused = predict_pointwise(pm, feats, method=method, extra_data=(target, weight))
        np.testing.assert_allclose(fused.ravel()[:40], 2.0, atol=2e-2)
        assert fused.ravel()[-9:].mean() < 1.9      # far from the stereo: mono still counts
        same = predict_pointwise(pm, feats, method=method,
                                 extra_data=(np.full(M, np.nan), np.zeros(M)))
        np.testing.assert_allclose(same, mono, atol=1e-5)
    with pytest.raises(InvalidInputError, match="81 values"):
        predict_pointwise(pm, feats, method="laplacian", extra_data=(target[:5], weight[:5]))
    with pytest.raises(InvalidInputError, match="finite where the weight"):
        predict_pointwise(pm, feats, method="laplacian",
                          extra_data=(np.full(M, np.nan), weight))


def test_parallel_and_serial_fusion_agree():
    from make3d.io.models import load_model

    left, right = shifted_pair(9, h=120, w=176)
    calib = st.StereoCalib.from_focal_baseline(200.0, 0.1, 176, 120)
    model = load_model()
    a = st.estimate_stereo_depth(left, right, calib, model, max_disparity=32, parallel=True)
    b = st.estimate_stereo_depth(left, right, calib, model, max_disparity=32, parallel=False)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.confidence, b.confidence)
    assert np.median(np.abs(a.disparity[:, 40:] - 9)) < 0.25
    # both ends of the range given: the rectification check runs in the matching thread
    c = st.estimate_stereo_depth(left, right, calib, model, min_disparity=0, max_disparity=32,
                                 parallel=True)
    d = st.estimate_stereo_depth(left, right, calib, model, min_disparity=0, max_disparity=32,
                                 parallel=False)
    for k in ("depth", "disparity", "confidence", "sigma", "source", "alpha"):
        np.testing.assert_array_equal(getattr(c, k), getattr(d, k))
    assert c.rectification == d.rectification


def test_fusion_working_copy_follows_the_pair_size():
    from make3d.io.models import load_model

    # long side 120 / 450 of the pair's up to 450 px pairs (at least 64), 320 from 650 px
    # on, linear between; 4:3 always
    assert st.fusion_settings(2000, 1500) == st.FUSION_SETTINGS
    assert st.fusion_settings(650, 480) == st.FUSION_SETTINGS
    assert st.fusion_settings(100, 80) == {"work_long": 64, "work_short": 48}
    assert st.fusion_settings(300, 225) == {"work_long": 80, "work_short": 60}
    assert st.fusion_settings(450, 375) == {"work_long": 120, "work_short": 90}
    assert st.fusion_settings(550, 400) == {"work_long": 220, "work_short": 165}
    assert st.fusion_settings(375, 450) == st.fusion_settings(450, 375)
    left, right = shifted_pair(9, h=270, w=360)
    calib = st.StereoCalib.from_focal_baseline(300.0, 0.1, 360, 270)
    res = st.estimate_stereo_depth(left, right, calib, load_model(), min_disparity=0,
                                   max_disparity=32)
    # the plane fusion's superpixels live on a 96 x 72 copy (a small pair)
    assert res.labels.shape == (72, 96)
    assert res.work_intrinsics.width == 96
    # an explicit setting still wins
    res = st.estimate_stereo_depth(left, right, calib, load_model(), min_disparity=0,
                                   max_disparity=32, settings=st.FUSION_SETTINGS)
    assert res.labels.shape == (240, 320)


def test_fused_path_still_refuses_bad_pairs(motorcycle):
    """The rectification and range checks that run in the matching thread still refuse."""
    from make3d.io.models import load_model

    left, right, _, calib = motorcycle
    model = load_model()
    moved = cv2.warpAffine(right, np.float32([[1, 0, 0], [0, 1, 9]]),
                           (right.shape[1], right.shape[0]))
    with pytest.raises(InvalidInputError, match=r"not rectified.*px apart vert"):
        st.estimate_stereo_depth(left, moved, calib, model)       # ndisp: range known
    with pytest.raises(InvalidInputError, match="disparity out of range.*raise the maximum"):
        st.estimate_stereo_depth(left, right, calib, model, min_disparity=0, max_disparity=20)


def test_the_check_error_comes_before_a_fusion_error(motorcycle, monkeypatch):
    """The fusion runs while the other thread checks: the check's verdict still wins."""
    from make3d.errors import SolverError
    from make3d.io.models import load_model

    left, right, _, calib = motorcycle
    moved = cv2.warpAffine(right, np.float32([[1, 0, 0], [0, 1, 9]]),
                           (right.shape[1], right.shape[0]))

    def broken(*args, **kwargs):
        raise SolverError("solver broke", status="numerical failure")

    monkeypatch.setattr(st, "fuse_plane", broken)
    with pytest.raises(InvalidInputError, match="not rectified"):
        st.estimate_stereo_depth(left, moved, calib, load_model())
    with pytest.raises(SolverError, match="solver broke"):      # a good pair: its own error
        st.estimate_stereo_depth(left, right, calib, load_model())


def _occlusion_holes_reference(disparity, jump=3.0):
    """occlusion_holes as numpy row scans (the implementation before the compiled kernel)."""
    d = np.asarray(disparity, dtype=np.float32)
    H, W = d.shape
    ok = np.isfinite(d)
    cols = np.broadcast_to(np.arange(W), (H, W))
    li = np.maximum.accumulate(np.where(ok, cols, -1), axis=1)
    ri = np.minimum.accumulate(np.where(ok, cols, W)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(H)[:, None]
    lv = np.where(li >= 0, d[rows, np.clip(li, 0, W - 1)], np.nan)
    rv = np.where(ri < W, d[rows, np.clip(ri, 0, W - 1)], np.nan)
    with np.errstate(invalid="ignore"):
        mask = ~ok & (rv > lv + jump) & (ri - cols <= rv - lv + 1)
    return mask, np.where(mask, lv, np.nan).astype(np.float32)


def test_occlusion_holes_match_the_row_scans():
    rng = np.random.default_rng(1729)
    for trial in range(60):
        H, W = (int(v) for v in rng.integers(1, 40, 2))
        d = rng.uniform(-5, 40, (H, W)).astype(np.float32)
        d[rng.random((H, W)) < rng.uniform(0, 0.9)] = np.nan
        if trial % 10 == 0:
            d[:] = np.nan
        jump = float(rng.choice([3.0, 0.5, 2.7]))
        mask, bg = st.occlusion_holes(d, jump)
        ref_mask, ref_bg = _occlusion_holes_reference(d, jump)
        np.testing.assert_array_equal(mask, ref_mask)
        np.testing.assert_array_equal(bg, ref_bg)


def test_occlusion_holes_rejects_other_shapes():
    for d in (np.ones(5), np.ones((1, 2, 3))):
        with pytest.raises(InvalidInputError, match=r"\(H, W\)"):
            st.occlusion_holes(d)


def test_merge_in_the_holes_equals_the_whole_image_merge():
    """fuse_plane evaluates the planes only in the holes: the same maps as on every pixel."""
    from make3d.core.camera import CameraIntrinsics
    from make3d.core.depth import planes_to_depth

    rng = np.random.default_rng(4)
    H, W, K = 37, 53, 9
    calib = st.StereoCalib(60.0, 61.0, 25.3, 17.9, 0.2, W, H, doffs=0.0)
    intr = calib.intrinsics
    work = CameraIntrinsics(30.0, 30.5, 12.4, 8.7, 26, 18)
    labels = rng.integers(0, K, (18, 26)).astype(np.int32)
    alpha = np.c_[rng.normal(0, 0.05, (K, 2)), rng.uniform(0.02, 0.5, K)]
    alpha[0] = [0.0, 0.0, -0.1]               # a plane behind the camera
    disp = rng.uniform(-3, 30, (H, W)).astype(np.float32)   # some with g + doffs <= 0
    disp[rng.random((H, W)) < 0.3] = np.nan
    sig = np.where(np.isfinite(disp), 0.01, np.nan).astype(np.float32)
    sp_sigma = rng.uniform(0.01, 0.3, K)
    s = {"min_depth": 0.2, "max_depth": 80.0}
    full = cv2.resize(labels, (W, H), interpolation=cv2.INTER_NEAREST)
    for occlusion in (True, False):
        z_plane = planes_to_depth(labels, alpha, work, intr, s)
        g_plane = st.depth_to_disparity(z_plane, calib)
        ref = st._merge(disp, sig, g_plane, sp_sigma[full].astype(np.float32), None, occlusion)
        ref_depth = st.disparity_to_depth(ref[0], calib)
        bad = ~np.isfinite(ref_depth)
        assert bad.any()
        # past infinity (g + doffs <= 0): the plane's depth, with its disparity and sigma,
        # so that the disparity map (the PFM) and the depth agree
        ref_depth[bad] = z_plane[bad]
        ref_disp, ref_sigma, ref_src = (x.copy() for x in ref)
        ref_disp[bad] = st.depth_to_disparity(z_plane[bad], calib)
        ref_sigma[bad] = sp_sigma[full][bad]
        ref_src[bad] = np.where(np.isfinite(z_plane[bad]), 2, 0)
        np.testing.assert_allclose(st.disparity_to_depth(ref_disp[bad], calib), z_plane[bad],
                                   rtol=1e-5)
        got = st._merge_holes(disp, sig, full, alpha, sp_sigma, calib, s, occlusion)
        for a, b in zip(got, (ref_disp, ref_sigma, ref_src, ref_depth)):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)


def _constant_pointwise_model(log_depth=1.0):
    from make3d.core.pointwise import PointwiseModel

    return PointwiseModel(grid_shape=(9, 9), n_rows=1,
                          theta_laplacian=np.r_[np.zeros(646), log_depth][None],
                          v_laplacian=np.r_[np.zeros(646), 0.3][None],
                          u_laplacian=np.tile(np.r_[np.zeros(170), 0.5], (1, 3, 1)),
                          floor_laplacian=np.full(4, 1e-3))


def test_fit_stereo_weight_trusts_stereo_when_it_is_right():
    from make3d.core.pointwise import pointwise_features

    rng = np.random.default_rng(3)
    pm = _constant_pointwise_model()
    feats = pointwise_features(rng.uniform(0, 1, (90, 90, 17)).astype(np.float32), (9, 9))
    truth = np.log(np.linspace(2.0, 6.0, 9))[None, :].repeat(9, 0)
    weight = np.full((9, 9), 0.5)
    weight[:, 3] = 0.0                            # a column stereo missed
    # stereo right, mono flat: the more weight on stereo, the better
    good = st.FusionCase(feats, np.where(weight > 0, truth, np.nan), weight, truth)
    f, errors = st.fit_stereo_weight([good], pm)
    assert f >= 8 and errors[f] < 0.3 * errors[0.5]
    # stereo noisy, mono right (after its shift to the stereo's median): little weight
    flat = np.full((9, 9), 1.2)
    noisy = flat + rng.laplace(0.0, 0.3, (9, 9))
    bad = st.FusionCase(feats, noisy, np.full((9, 9), 0.5), flat)
    f2, errors2 = st.fit_stereo_weight([bad], pm)
    assert f2 <= 1.0 and errors2[f2] < errors2[64.0]
    # the factor is the model's unless overridden
    pm.stereo_weight = f
    a, _ = st.fuse_pointwise_grid(pm, feats, good.target, weight)
    b, _ = st.fuse_pointwise_grid(pm, feats, good.target, weight, stereo_weight=f)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(InvalidInputError, match="no training pair"):
        st.fit_stereo_weight([st.FusionCase(feats, truth, np.zeros((9, 9)), truth)], pm)


def test_stereo_weight_is_saved_with_the_pointwise_model():
    from make3d.core.pointwise import PointwiseModel

    pm = _constant_pointwise_model()
    pm.stereo_weight = 16.0
    arrays = pm.to_arrays()
    assert PointwiseModel.from_arrays(arrays).stereo_weight == 16.0
    del arrays["stereo_weight"]                   # a model from before it was learned
    assert PointwiseModel.from_arrays(arrays).stereo_weight == 1.0
    with pytest.raises(InvalidInputError, match="stereo_weight"):
        _constant_pointwise_model().__class__(grid_shape=(9, 9), n_rows=1, stereo_weight=-1,
                                              theta_laplacian=pm.theta_laplacian,
                                              v_laplacian=pm.v_laplacian,
                                              u_laplacian=pm.u_laplacian,
                                              floor_laplacian=pm.floor_laplacian)


def test_pair_formats_each_scaled_by_their_own_range():
    rng = np.random.default_rng(0)
    left = (rng.uniform(0, 1, (40, 60, 3)) * 255).astype(np.uint8)
    a, b = st.check_pair(left, left.astype(np.uint16) * 257)     # the same grey levels
    np.testing.assert_allclose(a, b, atol=1e-3)
    a, b = st.check_pair(left.astype(np.float32) / 255, left.astype(np.float64) / 255)
    np.testing.assert_allclose(a, b, atol=1e-3)
    with pytest.raises(InvalidInputError, match="dtype int64"):
        st.check_pair(left.astype(np.int64), left.astype(np.int64))


def test_a_8bit_uint16_pair_is_warned_about_once():
    import warnings

    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 1, (64, 112, 3)).astype(np.float32), (0, 0), 1)
    u16 = np.rint(tex * 255).astype(np.uint16)
    calib = st.StereoCalib.from_focal_baseline(100.0, 0.1, 96, 64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        st.estimate_stereo_depth(u16[:, :96], u16[:, 8:104], calib, fusion="none",
                                 max_disparity=16, check_rectification=False)
    msgs = [str(w.message) for w in caught if "no value exceeds 255" in str(w.message)]
    assert len(msgs) == 2 and msgs[0].startswith("left") and msgs[1].startswith("right")


def test_a_1px_misalignment_is_measured_on_a_large_pair():
    # features are found on a copy shrunk to 480 px; the full-size tracking must still see
    # the pixel (at 2 px of ORB's position it was discarded: this pair read 0.08 px)
    import skimage.data

    left, right, _ = skimage.data.stereo_motorcycle()
    left, right = (cv2.resize(v, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
                   for v in (left, right))
    moved = cv2.warpAffine(right, np.float32([[1, 0, 0], [0, 1, 1]]),
                           (right.shape[1], right.shape[0]), borderMode=cv2.BORDER_REFLECT)
    info = st.check_rectified(*st.check_pair(left, moved))
    assert left.shape[1] == 1482 and info["matches"] >= st.MIN_FEATURE_MATCHES
    assert 0.75 <= info["row_offset_px"] < 1.25
    assert st.check_rectified(*st.check_pair(left, right))["row_offset_px"] < 0.5


def test_a_turned_view_is_unrectified_though_its_centre_rows_agree(motorcycle):
    """Views turned by 1-3 degrees passed the former check (one offset for all features,
    the rows at the centre agree) with bad-2 of 81 % (audit 2026-12-22); the row offset
    a + b x + c y sees that the rows part towards the sides."""
    left, right, _, calib = motorcycle
    H, W = right.shape[:2]
    for angle in (1.0, 3.0):
        turned = cv2.warpAffine(right, cv2.getRotationMatrix2D((W / 2, H / 2), angle, 1.0),
                                (W, H), borderMode=cv2.BORDER_REFLECT)
        with pytest.raises(InvalidInputError, match=r"not rectified.*px apart vertically"):
            st.check_rectified(*st.check_pair(left, turned))
    info = st.check_rectified(*st.check_pair(left, right))
    a, b, c = info["row_model"]
    assert info["row_offset_px"] < 0.5 and abs(b) * W / 2 < 0.5 and abs(c) * H / 2 < 0.5


def test_row_offset_model_ignores_wrong_matches():
    rng = np.random.default_rng(4)
    xy = rng.uniform(-350, 350, (300, 2))
    dy = 0.3 - 0.012 * xy[:, 0] + 0.002 * xy[:, 1] + rng.normal(0, 0.1, 300)
    wrong = rng.random(300) < 0.3
    dy[wrong] = rng.uniform(-40, 40, wrong.sum())
    coef, inl = st.row_offset_model(xy, dy)
    assert (np.abs(coef - [0.3, -0.012, 0.002]) < [0.05, 3e-4, 3e-4]).all(), coef
    assert (inl[~wrong].mean() > 0.95) and inl[wrong].mean() < 0.1
    again, _ = st.row_offset_model(xy, dy)
    np.testing.assert_array_equal(coef, again)                 # same input, same model


def test_planes_for_depth_keeps_the_mrfs_planes_that_follow_the_depth_map():
    from types import SimpleNamespace

    from make3d.core.camera import CameraIntrinsics

    k = CameraIntrinsics.from_fov(60, 40, 60.0)
    labels = np.zeros((40, 60), np.int32)
    labels[:, 30:] = 1
    x = (np.arange(60) - k.cx) / k.fx
    inv = 0.25 + 0.05 * x[None, :].repeat(40, 0)          # a slanted plane, 1/z linear
    depth = (1.0 / inv).astype(np.float32)
    depth[:, 30:] = 4.0                                     # and a wall at 4 m
    alpha = np.array([[0.05 * 1.02, 0.0, 0.25 * 1.02],      # 2 % off: follows the depth map
                      [0.0, 0.0, 0.025]])                   # 40 m: far off, refitted
    res = SimpleNamespace(labels=labels, alpha=alpha, depth=depth, work_intrinsics=k)
    out = st.planes_for_depth(res)
    assert np.array_equal(out[0], alpha[0])
    np.testing.assert_allclose(out[1], [0.0, 0.0, 0.25], atol=1e-6)
    # beyond KEEP_PLANE_TOL the plane is refitted too
    res.alpha = np.array([[0.05 * 1.2, 0.0, 0.25 * 1.2], [0.0, 0.0, 0.25]])
    out = st.planes_for_depth(res)
    np.testing.assert_allclose(out[0], [0.05, 0.0, 0.25], atol=1e-6)


@pytest.mark.parametrize("fn, kw, match", [
    ("match_sad", dict(num_disparities=1000), "leave no room"),
    ("match_sad", dict(window=7.5), "window must be a whole number"),
    ("match_sgbm", dict(block=2.5), "block must be a whole number"),
    ("match_sgbm", dict(block=4), "block must be an odd number"),
    ("match_sgbm", dict(uniqueness=0.1), "uniqueness"),
])
def test_bad_matcher_options_are_one_clear_error(fn, kw, match):
    tex = np.random.default_rng(0).uniform(0, 1, (40, 96, 3)).astype(np.float32)
    args = dict(min_disparity=0, num_disparities=16)
    with pytest.raises(InvalidInputError, match=match):
        getattr(st, fn)(tex, tex, **{**args, **kw})


@pytest.mark.parametrize("fusion", ["plane", "point-laplacian"])
def test_grey_pairs_of_one_channel_are_welcome(fusion):
    from make3d.io.models import load_model

    rng = np.random.default_rng(3)
    tex = cv2.GaussianBlur(rng.uniform(0, 1, (96, 160)).astype(np.float32), (0, 0), 1.5)
    calib = st.StereoCalib.from_focal_baseline(150.0, 0.1, 128, 96)
    left, right = tex[:, :128, None], tex[:, 8:136, None]          # (H, W, 1), disparity 8
    res = st.estimate_stereo_depth(left, right, calib, load_model(), fusion=fusion,
                                   max_disparity=32, check_rectification=False)
    assert res.depth.shape == (96, 128)
    assert np.nanmedian(res.disparity) == pytest.approx(8, abs=0.5)


def test_the_entry_points_import_from_make3d_core():
    import make3d.core
    from make3d.core import build_mesh, estimate_depth, estimate_stereo_depth, StereoCalib

    assert estimate_stereo_depth is st.estimate_stereo_depth and StereoCalib is st.StereoCalib
    assert estimate_depth.__module__ == "make3d.core.depth"
    assert build_mesh.__module__ == "make3d.core.mesh"
    assert set(make3d.core.__all__) <= set(dir(make3d.core))
    with pytest.raises(AttributeError, match="no attribute 'nosuch'"):
        make3d.core.nosuch
