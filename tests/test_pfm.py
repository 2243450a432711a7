"""Tests for make3d.io.pfm (tiny files in tmp_path)."""

import numpy as np
import pytest

from make3d.errors import FormatError, InvalidInputError
from make3d.io.pfm import read_pfm, write_pfm


@pytest.mark.parametrize("shape", [(3, 4), (2, 5, 3)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int16])
def test_round_trip(tmp_path, shape, dtype):
    rng = np.random.default_rng(0)
    a = (rng.normal(size=shape) * 10).astype(dtype)
    p = tmp_path / "a.pfm"
    write_pfm(p, a)
    b = read_pfm(p)
    assert b.dtype == np.float32 and b.shape == shape
    np.testing.assert_array_equal(b, a.astype(np.float32))


def test_inf_and_nan_are_kept(tmp_path):
    a = np.array([[1.5, np.inf], [np.nan, -2.0]], dtype=np.float32)
    write_pfm(tmp_path / "a.pfm", a)
    b = read_pfm(tmp_path / "a.pfm")
    np.testing.assert_array_equal(b, a)  # NaN == NaN for assert_array_equal


def _raw_pfm(path, magic, w, h, scale, rows_bottom_up, dtype):
    body = np.asarray(rows_bottom_up, dtype=dtype).tobytes()
    path.write_bytes(magic + f"\n{w} {h}\n{scale}\n".encode() + body)


def test_rows_stored_bottom_up_little_endian(tmp_path):
    # The file stores the bottom row first: [[4, 5, 6], [1, 2, 3]] -> top row 1 2 3.
    p = tmp_path / "le.pfm"
    _raw_pfm(p, b"Pf", 3, 2, "-1.0", [[4, 5, 6], [1, 2, 3]], "<f4")
    np.testing.assert_array_equal(read_pfm(p), [[1, 2, 3], [4, 5, 6]])


def test_positive_scale_means_big_endian_and_is_not_applied(tmp_path):
    p = tmp_path / "be.pfm"
    _raw_pfm(p, b"Pf", 2, 1, "0.003922", [[7.25, -1.0]], ">f4")
    b = read_pfm(p)
    assert b.dtype == np.float32 and b.dtype.isnative
    np.testing.assert_array_equal(b, [[7.25, -1.0]])


def test_colour_pfm_bottom_up(tmp_path):
    p = tmp_path / "c.pfm"
    bottom = [[[1, 2, 3], [4, 5, 6]]]
    top = [[[7, 8, 9], [10, 11, 12]]]
    _raw_pfm(p, b"PF", 2, 2, "-1", [bottom[0], top[0]], "<f4")
    b = read_pfm(p)
    assert b.shape == (2, 2, 3)
    np.testing.assert_array_equal(b[0], top[0])
    np.testing.assert_array_equal(b[1], bottom[0])


def test_header_whitespace_variants(tmp_path):
    p = tmp_path / "ws.pfm"
    body = np.array([1.0, 2.0], dtype="<f4").tobytes()
    p.write_bytes(b"Pf\n2\n1\n-1.000000\n" + body)
    np.testing.assert_array_equal(read_pfm(p), [[1.0, 2.0]])


def test_truncated_file(tmp_path):
    p = tmp_path / "t.pfm"
    p.write_bytes(b"Pf\n4 4\n-1\n" + np.zeros(5, "<f4").tobytes())
    with pytest.raises(FormatError, match="truncated"):
        read_pfm(p)


@pytest.mark.parametrize("head", [b"P6\n2 2\n255\n", b"Pf\n2\n", b"", b"Pf\n0 2\n-1\n",
                                  b"Pf\n2 2\n0\n"])
def test_bad_header(tmp_path, head):
    p = tmp_path / "bad.pfm"
    p.write_bytes(head + b"\0" * 64)
    with pytest.raises(FormatError, match="PFM"):
        read_pfm(p)


def test_missing_file(tmp_path):
    with pytest.raises(FormatError, match="cannot read"):
        read_pfm(tmp_path / "nope.pfm")


@pytest.mark.parametrize("bad", [np.zeros((2, 2, 2)), np.zeros(5), np.zeros((0, 3)),
                                 np.zeros((2, 2), dtype=complex)])
def test_write_rejects_bad_arrays(tmp_path, bad):
    with pytest.raises(InvalidInputError):
        write_pfm(tmp_path / "x.pfm", bad)
    assert list(tmp_path.iterdir()) == []


def test_write_is_atomic_and_checks_folder(tmp_path):
    p = tmp_path / "a.pfm"
    write_pfm(p, np.ones((2, 2)))
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a.pfm"]
    with pytest.raises(FormatError, match="cannot write"):
        write_pfm(tmp_path / "missing" / "a.pfm", np.ones((2, 2)))
