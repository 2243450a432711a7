"""Tests for make3d.core.filters: YCbCr conversion and the 17-filter bank."""

import numpy as np
import pytest

from make3d.core.filters import (EDGE_ANGLES_DEG, FILTER_NAMES, filter_bank, filter_kernels,
                                 rgb_to_ycbcr)
from make3d.errors import InvalidInputError

EDGE = slice(11, 17)


def _idx(name):
    return FILTER_NAMES.index(name)


def _area_step(shape, theta_deg, lo=0.2, hi=0.8, ss=8):
    """Grey image of a straight step through the centre, positive side in direction theta
    (counter-clockwise from +col, rows pointing up), antialiased by supersampling."""
    H, W = shape
    th = np.deg2rad(theta_deg)
    o = (np.arange(ss) + 0.5) / ss - 0.5
    r = np.arange(H)[:, None, None, None] + o[None, None, :, None]
    c = np.arange(W)[None, :, None, None] + o[None, None, None, :]
    x, y = c - (W - 1) / 2, -(r - (H - 1) / 2)
    frac = ((x * np.cos(th) + y * np.sin(th)) > 0).mean(axis=(2, 3))
    g = lo + (hi - lo) * frac
    return np.repeat(g[..., None], 3, axis=2).astype(np.float32)


def test_names_and_kernels():
    assert len(FILTER_NAMES) == 17 and len(set(FILTER_NAMES)) == 17
    ks = filter_kernels()
    assert [c for _, c in ks] == [0] * 9 + [1, 2] + [0] * 6
    # Laws' masks: outer products; L3L3 sums to 16, the others to 0.
    assert ks[0][0].sum() == 16
    for k, _ in ks[1:9] + ks[11:]:
        assert abs(float(k.sum())) < 1e-6


def test_ycbcr_grey_and_primaries():
    grey = np.full((3, 4, 3), 0.3, np.float32)
    ycc = rgb_to_ycbcr(grey)
    assert ycc.dtype == np.float32 and ycc.shape == (3, 4, 3)
    np.testing.assert_allclose(ycc[..., 0], 0.3, atol=1e-6)
    np.testing.assert_allclose(ycc[..., 1:], 0.5, atol=1e-6)
    red = np.zeros((1, 1, 3), np.float32)
    red[..., 0] = 1
    np.testing.assert_allclose(rgb_to_ycbcr(red)[0, 0], [0.299, 0.5 - 0.168736, 1.0],
                               atol=1e-6)
    blue = np.zeros((1, 1, 3), np.float32)
    blue[..., 2] = 1
    np.testing.assert_allclose(rgb_to_ycbcr(blue)[0, 0], [0.114, 1.0, 0.5 - 0.081312],
                               atol=1e-6)


def test_ycbcr_uint8_matches_float():
    rng = np.random.default_rng(1234)
    img8 = rng.integers(0, 256, size=(5, 6, 3), dtype=np.uint8)
    np.testing.assert_allclose(rgb_to_ycbcr(img8), rgb_to_ycbcr(img8 / 255.0), atol=1e-6)


@pytest.mark.parametrize("value", [0.0, 0.37, 1.0])
def test_constant_image(value):
    r = filter_bank(np.full((9, 11, 3), value, np.float32))
    assert r.shape == (9, 11, 17) and r.dtype == np.float32 and r.flags.c_contiguous
    np.testing.assert_allclose(r[..., _idx("L3L3_Y")], 16 * value, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(r[..., _idx("L3L3_Cb")], 8.0, atol=1e-5)
    np.testing.assert_allclose(r[..., _idx("L3L3_Cr")], 8.0, atol=1e-5)
    others = [n for n in range(17) if n not in (0, 9, 10)]
    np.testing.assert_allclose(r[..., others], 0.0, atol=1e-5)   # borders too (reflect)


def test_impulse_gives_the_kernel():
    # correlation of a unit impulse gives the kernel rotated by 180 degrees
    img = np.zeros((9, 9, 3), np.float32)
    img[4, 4] = 1.0
    r = filter_bank(img)
    for n, (k, c) in enumerate(filter_kernels()):
        if c != 0:
            continue
        h = k.shape[0] // 2
        got = r[4 - h:4 + h + 1, 4 - h:4 + h + 1, n]
        np.testing.assert_allclose(got, k[::-1, ::-1], atol=1e-6, err_msg=FILTER_NAMES[n])


def test_vertical_step_edge():
    """A vertical step edge: edge000 (positive side = +col) responds most, and positive."""
    img = np.full((15, 16, 3), 0.2, np.float32)
    img[:, 8:] = 0.8
    r = filter_bank(img)
    at_edge = np.abs(r[7, 7:9, EDGE]).max(axis=0)
    assert np.argmax(at_edge) == EDGE_ANGLES_DEG.index(0)
    assert r[7, 7, _idx("edge000_Y")] > 0
    assert abs(r[7, 7, _idx("edge090_Y")]) < 1e-5
    # Laws: derivative along columns responds, derivative along rows does not
    assert r[7, 7, _idx("L3E3_Y")] == pytest.approx(4 * 0.6, rel=1e-5)
    assert abs(r[7, 7, _idx("E3L3_Y")]) < 1e-5


def test_horizontal_step_edge():
    img = np.full((16, 15, 3), 0.2, np.float32)
    img[:8] = 0.8            # bright above
    r = filter_bank(img)
    assert np.argmax(np.abs(r[7, 7, EDGE])) == EDGE_ANGLES_DEG.index(90)
    assert r[7, 7, _idx("edge090_Y")] > 0


@pytest.mark.parametrize("theta", EDGE_ANGLES_DEG)
def test_oriented_steps_pick_their_filter(theta):
    img = _area_step((21, 21), theta)
    r = filter_bank(img)[10, 10, EDGE]
    assert np.argmax(r) == EDGE_ANGLES_DEG.index(theta)
    assert r.max() > 0


def test_edge_masks_follow_the_area_rule():
    """Each Nevatia-Babu entry is 2a - 1, a = pixel fraction on the positive side."""
    ss = 64
    o = (np.arange(ss) + 0.5) / ss - 0.5
    for (k, _), theta in zip(filter_kernels()[11:], EDGE_ANGLES_DEG):
        th = np.deg2rad(theta)
        r = np.arange(5)[:, None, None, None] + o[None, None, :, None]
        c = np.arange(5)[None, :, None, None] + o[None, None, None, :]
        s = (c - 2) * np.cos(th) + (2 - r) * np.sin(th)
        expect = (s > 0).mean(axis=(2, 3)) - (s < 0).mean(axis=(2, 3))
        np.testing.assert_allclose(k, expect, atol=0.02, err_msg=f"edge{theta:03d}")


def test_uint8_matches_float():
    rng = np.random.default_rng(98765)
    img8 = rng.integers(0, 256, size=(12, 10, 3), dtype=np.uint8)
    np.testing.assert_allclose(filter_bank(img8), filter_bank(img8.astype(np.float32) / 255),
                               atol=1e-5)


def test_input_not_modified():
    img = np.random.default_rng(5).random((6, 7, 3)).astype(np.float32)
    before = img.copy()
    filter_bank(img)
    np.testing.assert_array_equal(img, before)


@pytest.mark.parametrize("shape", [(5, 5), (5, 5, 4), (5, 5, 1)])
def test_bad_shape(shape):
    with pytest.raises(InvalidInputError, match=r"image must have shape \('H', 'W', 3\)"):
        filter_bank(np.zeros(shape, np.float32))


def test_nan_and_dtype_rejected():
    img = np.zeros((4, 4, 3), np.float32)
    img[1, 1, 1] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        filter_bank(img)
    with pytest.raises(InvalidInputError, match="dtype bool"):
        rgb_to_ycbcr(np.zeros((4, 4, 3), bool))


@pytest.mark.parametrize("scale, shift", [(255.0, 0.0), (1.0, -0.5)])
def test_float_image_outside_unit_range_rejected(scale, shift):
    img = np.random.default_rng(5).random((6, 7, 3)) * scale + shift
    with pytest.raises(InvalidInputError, match=r"must be in \[0, 1\]; divide 8-bit data by 255"):
        filter_bank(img)
    with pytest.raises(InvalidInputError, match="divide 8-bit data by 255"):
        rgb_to_ycbcr(img)


def test_rounding_past_one_is_accepted():
    img = np.ones((4, 4, 3), np.float32) * np.float32(1.0000001)
    np.testing.assert_allclose(rgb_to_ycbcr(img)[..., 0], 1.0, atol=1e-6)
