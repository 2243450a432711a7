"""Tests for make3d.core.lines: straight-line detection and co-linearity terms."""

import cv2
import numpy as np
import pytest

from make3d.core.lines import colinear_terms, straight_lines
from make3d.errors import InvalidInputError


def _canvas(shape=(240, 320), value=200):
    return np.full(shape, value, np.uint8)


def _close_ends(line, a, b, tol):
    """Whether the line's end points are a and b (either order), within tol pixels."""
    p, q = np.array(line[:2]), np.array(line[2:4])
    a, b = np.array(a, float), np.array(b, float)
    d1 = max(np.hypot(*(p - a)), np.hypot(*(q - b)))
    d2 = max(np.hypot(*(p - b)), np.hypot(*(q - a)))
    return min(d1, d2) <= tol


def test_one_dark_line():
    img = _canvas()
    cv2.line(img, (30, 40), (280, 200), 60, 3, lineType=cv2.LINE_AA)   # (x, y) = (col, row)
    lines = straight_lines(img)
    assert lines.shape == (1, 5) and lines.dtype == np.float64
    assert _close_ends(lines[0], (40, 30), (200, 280), tol=3.0)
    assert 0.9 < lines[0, 4] <= 1.0
    assert lines[0, 1] <= lines[0, 3]                     # left end first


@pytest.mark.parametrize("dtype", ["uint8", "float32", "float64", "uint16"])
def test_rgb_inputs_of_any_dtype(dtype):
    img = _canvas()
    cv2.line(img, (20, 120), (300, 120), 30, 2)
    rgb = np.repeat(img[..., None], 3, axis=2)
    if dtype == "uint16":
        rgb = rgb.astype(np.uint16) * 257
    elif dtype != "uint8":
        rgb = (rgb / 255.0).astype(dtype)
    lines = straight_lines(rgb)
    assert len(lines) == 1
    assert _close_ends(lines[0], (120, 20), (120, 300), tol=3.0)


def test_blank_image_has_no_lines():
    lines = straight_lines(_canvas())
    assert lines.shape == (0, 5)


def test_min_length():
    img = _canvas()
    cv2.line(img, (100, 100), (130, 100), 0, 2)
    # 30 px is longer than the default 5% of the 400-px diagonal (20 px): kept; 50 px: dropped
    assert len(straight_lines(img)) == 1
    assert len(straight_lines(img, min_length_px=50)) == 0
    with pytest.raises(InvalidInputError, match="min_length_px"):
        straight_lines(img, min_length_px=0)


def test_broken_line_is_merged():
    img = _canvas()
    cv2.line(img, (20, 150), (150, 150), 0, 1)
    cv2.line(img, (155, 150), (300, 150), 0, 1)          # 4-px gap
    lines = straight_lines(img)
    assert len(lines) == 1
    assert _close_ends(lines[0], (150, 20), (150, 300), tol=3.0)


def test_confidence_grows_with_length():
    img = _canvas()
    cv2.line(img, (20, 60), (300, 60), 0, 2)
    cv2.line(img, (100, 180), (170, 180), 0, 2)
    lines = straight_lines(img)
    assert len(lines) == 2
    long_, short = lines                                 # sorted by length
    assert np.hypot(*(long_[2:4] - long_[:2])) > np.hypot(*(short[2:4] - short[:2]))
    assert 0 < short[4] < long_[4] <= 1


def test_two_separate_parallel_lines_stay_separate():
    img = _canvas()
    cv2.line(img, (20, 100), (300, 100), 0, 2)
    cv2.line(img, (20, 130), (300, 130), 0, 2)
    assert len(straight_lines(img)) == 2


def test_bad_image():
    with pytest.raises(InvalidInputError, match="grey or"):
        straight_lines(np.zeros((10, 10, 4), np.uint8))
    bad = np.zeros((10, 10), np.float32)
    bad[0, 0] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        straight_lines(bad)
    with pytest.raises(InvalidInputError, match="divide 8-bit data by 255"):
        straight_lines(np.full((10, 10), 128.0))


# ------------------------------------------------------------------ colinear_terms

def _stripes(H=10, widths=(10, 10, 10)):
    return np.repeat(np.repeat(np.arange(len(widths)), widths)[None, :], H, axis=0)


def test_three_stripes_crossed_by_a_line():
    labels = _stripes()
    lines = np.array([[5.0, 0.0, 5.0, 29.0, 0.7]])
    t = colinear_terms(labels, lines)
    assert list(zip(t.i.tolist(), t.j.tolist())) == [(0, 1), (1, 0), (1, 2), (2, 1)]
    np.testing.assert_allclose(t.weight, 0.7)
    assert t.i.dtype == np.int64 and t.rows.dtype == np.float64
    # every point lies in j, on the line, next to the i/j boundary (col 9.5 or 19.5)
    np.testing.assert_array_equal(labels[np.rint(t.rows).astype(int),
                                         np.rint(t.cols).astype(int)], t.j)
    np.testing.assert_allclose(t.rows, 5.0)
    bound = np.where(np.minimum(t.i, t.j) == 0, 9.5, 19.5)
    assert np.all(np.abs(t.cols - bound) <= 2.0)


def test_oblique_line_and_step():
    labels = _stripes(H=30)
    t = colinear_terms(labels, np.array([[0.0, 0.0, 29.0, 29.0, 1.0]]), step_px=0.5)
    assert set(zip(t.i.tolist(), t.j.tolist())) == {(0, 1), (1, 0), (1, 2), (2, 1)}
    assert np.all(np.abs(t.rows - t.cols) < 1e-9)         # on the diagonal
    np.testing.assert_array_equal(labels[np.rint(t.rows).astype(int),
                                         np.rint(t.cols).astype(int)], t.j)


def test_duplicates_keep_max_weight():
    labels = _stripes()
    lines = np.array([[2.0, 0.0, 2.0, 29.0, 0.3],
                      [7.0, 29.0, 7.0, 0.0, 0.9],          # the other direction, stronger
                      [4.0, 0.0, 4.0, 15.0, 0.5]])         # only crosses 0 | 1
    t = colinear_terms(labels, lines)
    assert len(t.i) == 4
    np.testing.assert_allclose(t.weight, 0.9)
    np.testing.assert_allclose(t.rows, 7.0)


def test_line_along_a_boundary_and_side_offset():
    labels = np.zeros((20, 40), np.int64)
    labels[10:] = 1
    labels[:, 30:] += 2                                   # 0 / 1 left, 2 / 3 right
    # an image edge along the 0|1 boundary: walking on it zig-zags from 0 into 1
    line = np.array([[9.0, 0.0, 10.0, 39.0, 1.0]])
    on = colinear_terms(labels, line)
    assert (0, 1) in set(zip(on.i.tolist(), on.j.tolist()))
    side = colinear_terms(labels, line, side_offset_px=2.0)
    assert set(zip(side.i.tolist(), side.j.tolist())) == {(0, 2), (2, 0), (1, 3), (3, 1)}
    np.testing.assert_array_equal(labels[np.rint(side.rows).astype(int),
                                         np.rint(side.cols).astype(int)], side.j)


def test_no_terms():
    labels = _stripes()
    t = colinear_terms(labels, np.zeros((0, 5)))
    assert len(t.i) == 0 and t.i.dtype == np.int64
    t = colinear_terms(labels, np.array([[5.0, 1.0, 5.0, 8.0, 1.0]]))   # inside stripe 0
    assert len(t.i) == 0
    t = colinear_terms(labels, np.array([[50.0, 0.0, 50.0, 29.0, 1.0]]))  # outside the image
    assert len(t.i) == 0


def test_lines_from_the_detector():
    img = _canvas((120, 160))
    cv2.line(img, (10, 60), (150, 60), 40, 3)
    labels = np.repeat(np.repeat(np.arange(4), 40)[None, :], 120, axis=0)
    t = colinear_terms(labels, straight_lines(img))
    assert set(zip(t.i.tolist(), t.j.tolist())) == {(0, 1), (1, 0), (1, 2), (2, 1),
                                                    (2, 3), (3, 2)}


def test_colinear_errors():
    labels = _stripes()
    with pytest.raises(InvalidInputError, match="lines must have shape"):
        colinear_terms(labels, np.zeros((2, 4)))
    with pytest.raises(InvalidInputError, match="step_px"):
        colinear_terms(labels, np.zeros((1, 5)), step_px=0)
    with pytest.raises(InvalidInputError, match="integer label map"):
        colinear_terms(labels.astype(float), np.zeros((1, 5)))
    with pytest.raises(InvalidInputError, match="NaN"):
        colinear_terms(labels, np.full((1, 5), np.nan))
    with pytest.raises(InvalidInputError, match="minimum of -1"):
        colinear_terms(labels - 1, np.zeros((1, 5)))
