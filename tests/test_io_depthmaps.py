"""Tests for make3d.io.depthmaps: depth files, colour maps, previews, plane files, JSON."""

import json
import os

import cv2
import numpy as np
import pytest

import make3d
from make3d.core.camera import CameraIntrinsics
from make3d.errors import FormatError, InvalidInputError
from make3d.io import depthmaps
from make3d.io.depthmaps import (PLANES_FORMAT_VERSION, Planes, colorize_depth, read_depth_npy,
                                 read_depth_png, read_planes, write_depth_npy, write_depth_png,
                                 write_json, write_planes, write_preview)


def _depth():
    d = np.linspace(1.0, 20.0, 12 * 16, dtype=np.float32).reshape(12, 16)
    d[0, 0] = np.nan
    return d


# --------------------------------------------------------------------------- depth files

def test_npy_roundtrip(tmp_path):
    d = _depth()
    write_depth_npy(tmp_path / "d.npy", d.astype(np.float64))
    back = read_depth_npy(tmp_path / "d.npy")
    assert back.dtype == np.float32 and back.shape == d.shape
    np.testing.assert_array_equal(back, d)
    assert np.isnan(back[0, 0])


def test_png_roundtrip_mm(tmp_path):
    d = np.array([[1.234, np.nan, 2.5, 70.0], [0.0001, 65.535, 0.5, 10.0]], np.float32)
    d = np.tile(d, (4, 4))
    write_depth_png(tmp_path / "d.png", d)
    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == d.shape
    assert raw[:2, :4].tolist() == [[1234, 0, 2500, 65535], [1, 65535, 500, 10000]]
    back = read_depth_png(tmp_path / "d.png")
    assert back.dtype == np.float32
    np.testing.assert_allclose(back[0, [0, 2]], [1.234, 2.5], atol=1e-6)
    assert np.isnan(back[0, 1])
    assert back[0, 3] == pytest.approx(65.535)          # clipped
    assert back[1, 0] == pytest.approx(0.001)           # kept valid
    np.testing.assert_allclose(read_depth_png(tmp_path / "d.png", scale=0.01)[0, 2], 25.0)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.inf])
def test_invalid_depth_values(tmp_path, bad):
    d = _depth()
    d[3, 3] = bad
    for writer in (write_depth_npy, write_depth_png):
        with pytest.raises(InvalidInputError, match="NaN for unknown"):
            writer(tmp_path / "d.out", d)
    assert list(tmp_path.iterdir()) == []


def test_depth_shape_checked(tmp_path):
    with pytest.raises(InvalidInputError, match=r"\(H, W\)"):
        write_depth_png(tmp_path / "d.png", np.ones((4, 4, 3)))


def test_read_depth_png_errors(tmp_path):
    with pytest.raises(FormatError, match="no such file"):
        read_depth_png(tmp_path / "none.png")
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(FormatError, match="16-bit"):
        read_depth_png(tmp_path / "rgb.png")
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    with pytest.raises(FormatError, match="junk.png"):
        read_depth_png(tmp_path / "junk.png")
    with pytest.raises(InvalidInputError, match="scale"):
        read_depth_png(tmp_path / "rgb.png", scale=0)


# --------------------------------------------------------------------------- colour maps

def test_colorize_near_is_bright_and_nan_grey():
    d = _depth()
    rgb = colorize_depth(d)
    assert rgb.shape == (12, 16, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].tolist() == [128, 128, 128]
    lum = rgb.astype(int).sum(axis=2).ravel()[1:]
    assert lum[0] > lum[-1]                              # near bright, far dark
    assert np.all(np.diff(lum[::8]) <= 0)                 # monotonic in depth


def test_colorize_limits_clip():
    d = np.array([[0.5, 1.0, 4.0, 100.0]], np.float32)
    rgb = colorize_depth(d, vmin=1.0, vmax=4.0)
    assert rgb[0, 0].tolist() == rgb[0, 1].tolist()      # nearer than vmin: brightest
    assert rgb[0, 2].tolist() == rgb[0, 3].tolist()      # beyond vmax: darkest
    inferno = cv2.applyColorMap(np.array([[0, 255]], np.uint8), cv2.COLORMAP_INFERNO)
    assert rgb[0, 1].tolist() == inferno[0, 1, ::-1].tolist()
    assert rgb[0, 3].tolist() == inferno[0, 0, ::-1].tolist()


def test_colorize_degenerate_inputs():
    flat = np.full((4, 4), 3.0, np.float32)
    assert colorize_depth(flat).shape == (4, 4, 3)
    empty = np.full((4, 4), np.nan, np.float32)
    assert (colorize_depth(empty) == 128).all()
    with pytest.raises(InvalidInputError, match="vmin must be below vmax"):
        colorize_depth(flat, vmin=5.0, vmax=2.0)
    with pytest.raises(InvalidInputError, match="vmin"):
        colorize_depth(flat, vmin=-1.0)
    with pytest.raises(InvalidInputError, match=r"\(H, W\)"):
        colorize_depth(np.ones(5))


def test_preview_refuses_a_float_photo_outside_unit_range(tmp_path):
    with pytest.raises(InvalidInputError, match="divide 8-bit data by 255"):
        write_preview(tmp_path / "p.png", np.full((12, 16, 3), 128.0), _depth())
    assert not (tmp_path / "p.png").exists()


def test_preview(tmp_path):
    photo = np.zeros((90, 120, 3), np.float32)
    photo[:, :60] = 1.0
    d = _depth()                                          # 12x16, lower resolution
    write_preview(tmp_path / "p.png", photo, d)
    out = cv2.imread(str(tmp_path / "p.png"))[..., ::-1]
    assert out.shape[0] == 90 and out.shape[1] > 240
    np.testing.assert_array_equal(out[:, :120], (photo * 255).astype(np.uint8))
    gap = max(2, 120 // 200)
    depth_panel = out[:, 120 + gap: 240 + gap]
    want = cv2.resize(colorize_depth(d), (120, 90), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(depth_panel, want)
    bar = out[:, 240 + gap:]
    assert (bar == 0).any()                              # some tick text was drawn
    with pytest.raises(InvalidInputError, match=".png"):
        write_preview(tmp_path / "p.jpg", photo, d)


# --------------------------------------------------------------------------- planes

def _planes_args():
    labels = np.array([[0, 0, 1, 1], [2, 2, -1, 1], [2, 2, 1, 1]], np.int64)
    alpha = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.25], [0.0, -0.2, 0.1]])
    intr = CameraIntrinsics.from_fov(4, 3, 60.0)
    extra = {"y_ij": np.array([[0, 1], [1, 2]], np.int32),
             "sample_points": np.random.default_rng(0).random((5, 2)),
             "sky_mask": labels < 0}
    return dict(labels=labels, alpha=alpha, intrinsics=intr, image_shape=(30, 40, 3),
                extra=extra)


def test_planes_roundtrip(tmp_path):
    args = _planes_args()
    write_planes(tmp_path / "p.npz", **args)
    p = read_planes(tmp_path / "p.npz")
    assert isinstance(p, Planes)
    assert p.labels.dtype == np.int32
    np.testing.assert_array_equal(p.labels, args["labels"])
    assert p.alpha.dtype == np.float64
    np.testing.assert_array_equal(p.alpha, args["alpha"])
    assert p.intrinsics == args["intrinsics"]
    assert p.image_shape == (30, 40, 3)
    assert p.meta["format"] == "make3d-planes" and p.meta["version"] == PLANES_FORMAT_VERSION
    assert p.meta["make3d_version"] == make3d.__version__
    assert set(p.extra) == {"y_ij", "sample_points", "sky_mask"}
    for k, v in args["extra"].items():
        np.testing.assert_array_equal(p.extra[k], v)
        assert p.extra[k].dtype == v.dtype
    np.testing.assert_array_equal(p.sky_mask, args["extra"]["sky_mask"])
    with pytest.raises(AttributeError, match="nothing"):
        p.nothing


def _rewrite_meta(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta.update(changes)
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez_compressed(dst, **arrays)


def test_planes_other_version_rejected(tmp_path):
    write_planes(tmp_path / "p.npz", **_planes_args())
    _rewrite_meta(tmp_path / "p.npz", tmp_path / "v999.npz", version=999)
    with pytest.raises(FormatError, match=r"v999\.npz is make3d-planes version 999.*reads "
                                          r"make3d-planes version 1.*upgrade"):
        read_planes(tmp_path / "v999.npz")
    _rewrite_meta(tmp_path / "p.npz", tmp_path / "other.npz", format="something-else")
    with pytest.raises(FormatError, match="not a make3d-planes file"):
        read_planes(tmp_path / "other.npz")


def test_planes_not_a_planes_file(tmp_path):
    np.savez(tmp_path / "plain.npz", a=np.zeros(3))
    with pytest.raises(FormatError, match="no 'meta' entry"):
        read_planes(tmp_path / "plain.npz")
    np.save(tmp_path / "one.npy", np.zeros(3))
    with pytest.raises(FormatError, match="single .npy array"):
        read_planes(tmp_path / "one.npy")
    (tmp_path / "junk.npz").write_bytes(b"\x00junk" * 10)
    with pytest.raises(FormatError, match="junk.npz"):
        read_planes(tmp_path / "junk.npz")
    with pytest.raises(FormatError, match="no such file"):
        read_planes(tmp_path / "missing.npz")


def test_planes_pickled_object_not_loaded(tmp_path):
    np.savez(tmp_path / "obj.npz", meta=np.array([{"a": 1}], dtype=object))
    with pytest.raises(FormatError, match="obj.npz"):
        read_planes(tmp_path / "obj.npz")


def test_write_planes_checks(tmp_path):
    args = _planes_args()
    with pytest.raises(InvalidInputError, match=r"-1\.\.2"):
        write_planes(tmp_path / "p.npz", **{**args, "labels": args["labels"] + 5})
    with pytest.raises(InvalidInputError, match=r"\(K, 3\)"):
        write_planes(tmp_path / "p.npz", **{**args, "alpha": np.zeros((3, 2))})
    with pytest.raises(InvalidInputError, match="identifiers"):
        write_planes(tmp_path / "p.npz", **{**args, "extra": {"labels": np.zeros(2)}})
    with pytest.raises(InvalidInputError, match="object array"):
        write_planes(tmp_path / "p.npz", **{**args, "extra": {"x": np.array([None, 1])}})
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- JSON

def test_write_json(tmp_path):
    obj = {"median": np.float32(2.5), "n": np.int64(3), "bad": float("nan"),
           "arr": np.arange(3), "k": CameraIntrinsics.from_fov(4, 3, 90.0),
           "path": tmp_path / "x", "nested": [(1, 2), {"inf": np.inf}]}
    write_json(tmp_path / "s.json", obj)
    back = json.loads((tmp_path / "s.json").read_text(encoding="utf-8"))
    assert back["median"] == 2.5 and back["n"] == 3 and back["bad"] is None
    assert back["arr"] == [0, 1, 2] and back["k"]["fx"] == pytest.approx(2.0)
    assert back["path"] == str(tmp_path / "x")
    assert back["nested"] == [[1, 2], {"inf": None}]
    with pytest.raises(InvalidInputError, match="set"):
        write_json(tmp_path / "t.json", {"x": {1, 2}})


# --------------------------------------------------------------------------- atomicity

@pytest.mark.parametrize("writer", ["npy", "png", "preview", "planes", "json"])
def test_failure_mid_write_leaves_no_file(tmp_path, monkeypatch, writer):
    d = _depth()
    suffix = {"npy": "npy", "planes": "npz", "json": "json"}.get(writer, "png")
    target = tmp_path / f"out.{suffix}"
    calls = {
        "npy": lambda: write_depth_npy(target, d),
        "png": lambda: write_depth_png(target, d),
        "preview": lambda: write_preview(target, np.zeros((12, 16, 3)), d),
        "planes": lambda: write_planes(target, **_planes_args()),
        "json": lambda: write_json(target, {"a": 1}),
    }
    calls[writer]()                                  # first a good file
    good = target.read_bytes()

    def boom(fd):
        raise OSError("disk full")
    monkeypatch.setattr("make3d.io.atomic.os.fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        calls[writer]()
    assert target.read_bytes() == good               # the old file is untouched
    assert [p.name for p in tmp_path.iterdir()] == [target.name]   # no temporary left
    target.unlink()
    with pytest.raises(OSError, match="disk full"):
        calls[writer]()
    assert list(tmp_path.iterdir()) == []


def test_planes_failure_while_compressing(tmp_path, monkeypatch):
    def half_then_fail(fh, **arrays):
        fh.write(b"PK\x03\x04 partial")
        raise MemoryError("out of memory")
    monkeypatch.setattr(depthmaps.np, "savez_compressed", half_then_fail)
    with pytest.raises(MemoryError):
        write_planes(tmp_path / "p.npz", **_planes_args())
    assert list(tmp_path.iterdir()) == []


def test_write_planes_refuses_what_make3d_mesh_would_refuse(tmp_path):
    from make3d.core.camera import CameraIntrinsics
    from make3d.errors import InvalidInputError
    from make3d.io.depthmaps import write_planes

    labels, alpha = np.zeros((4, 6), np.int32), np.array([[0.0, 0.0, 0.5]])
    photo = CameraIntrinsics.from_fov(12, 8, 60)      # the photo's camera, not the grid's
    with pytest.raises(InvalidInputError, match="labels are 6x4 but the intrinsics are for 12x8"):
        write_planes(tmp_path / "p.npz", labels=labels, alpha=alpha, intrinsics=photo,
                     image_shape=(8, 12, 3))
    grid = CameraIntrinsics.from_fov(6, 4, 60)
    with pytest.raises(InvalidInputError, match="image_shape"):
        write_planes(tmp_path / "p.npz", labels=labels, alpha=alpha, intrinsics=grid,
                     image_shape=(-5,))
    assert not (tmp_path / "p.npz").exists()


def test_json_line_of_a_file_name_that_is_not_utf8_stays_utf8():
    """`make3d depth $'bad\\xffname.jpg' --json` put a raw 0xFF byte on stdout, which no JSON
    reader takes (audit 2026-12-22); other names keep their characters as they are."""
    import json

    from make3d.io.depthmaps import json_line

    name = os.fsdecode(b"bad\xffname.jpg")          # how Python holds such a name
    line = json_line({"input": name})
    assert json.loads(line.encode("utf-8"))["input"] == name
    assert json_line({"input": "café.jpg"}) == '{"input": "café.jpg"}'
