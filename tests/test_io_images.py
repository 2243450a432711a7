"""Tests for make3d.io.images: every pixel mode, EXIF orientation and focal length, bad files."""

import io
import math
import os
import struct
import zlib

import cv2
import numpy as np
import pytest
from PIL import Image, ImageFile, ImageOps
from PIL.ExifTags import IFD

from make3d.core.camera import DEFAULT_FOV_DEG, CameraIntrinsics
from make3d.errors import FormatError, InvalidInputError
from make3d.io.images import Photo, fit_size, read_image, resize_image, write_image


def _gradient_rgb(h=20, w=24):
    """uint8 (h, w, 3) with distinct values along rows, columns and channels."""
    r = np.arange(h)[:, None] * 10 % 256
    c = np.arange(w)[None, :] * 7 % 256
    return np.stack([np.broadcast_to(r, (h, w)), np.broadcast_to(c, (h, w)),
                     np.full((h, w), 200)], axis=-1).astype(np.uint8)


def _opened(path):
    """A loaded Pillow image, with the file closed again."""
    with Image.open(path) as im:
        im.load()
        return im


def _check_image(photo, shape):
    assert isinstance(photo, Photo)
    assert photo.image.shape == shape
    assert photo.image.dtype == np.float32
    assert photo.image.flags.c_contiguous
    assert 0.0 <= photo.image.min() and photo.image.max() <= 1.0
    assert (photo.intrinsics.width, photo.intrinsics.height) == (shape[1], shape[0])


# --------------------------------------------------------------------------- modes

def test_rgb_png_exact(tmp_path):
    a = _gradient_rgb()
    Image.fromarray(a).save(tmp_path / "x.png")
    p = read_image(tmp_path / "x.png")
    _check_image(p, (20, 24, 3))
    np.testing.assert_array_equal(p.image, a.astype(np.float32) / np.float32(255))
    assert p.path == str(tmp_path / "x.png")


def test_grey_png(tmp_path):
    g = (np.arange(20 * 24).reshape(20, 24) % 256).astype(np.uint8)
    Image.fromarray(g, "L").save(tmp_path / "g.png")
    p = read_image(tmp_path / "g.png")
    _check_image(p, (20, 24, 3))
    for ch in range(3):
        np.testing.assert_allclose(p.image[..., ch], g / 255.0, atol=1e-7)


def test_one_bit_png(tmp_path):
    b = np.zeros((16, 18), bool)
    b[:, 9:] = True
    Image.fromarray(b).convert("1").save(tmp_path / "b.png")
    p = read_image(tmp_path / "b.png")
    _check_image(p, (16, 18, 3))
    assert p.image[0, 0].tolist() == [0, 0, 0] and p.image[0, 17].tolist() == [1, 1, 1]


def test_rgba_composited_on_white(tmp_path):
    a = np.zeros((16, 20, 4), np.uint8)
    a[..., 0] = 255                       # red
    a[:, :10, 3] = 255                    # left opaque
    a[:, 10:, 3] = 0                      # right transparent -> white
    a[0, 0, 3] = 51                       # 20 % red over white
    Image.fromarray(a, "RGBA").save(tmp_path / "a.png")
    p = read_image(tmp_path / "a.png")
    _check_image(p, (16, 20, 3))
    np.testing.assert_allclose(p.image[5, 5], [1, 0, 0])
    np.testing.assert_allclose(p.image[5, 15], [1, 1, 1])
    np.testing.assert_allclose(p.image[0, 0], [1, 0.8, 0.8], atol=1e-6)


def test_la_png(tmp_path):
    a = np.zeros((16, 20, 2), np.uint8)
    a[..., 0] = 100
    a[..., 1] = 255
    a[:, 10:, 1] = 0
    Image.fromarray(a, "LA").save(tmp_path / "la.png")
    p = read_image(tmp_path / "la.png")
    np.testing.assert_allclose(p.image[0, 0], [100 / 255] * 3, atol=1e-7)
    np.testing.assert_allclose(p.image[0, 15], [1, 1, 1])


def test_palette_with_transparency(tmp_path):
    idx = np.zeros((16, 20), np.uint8)
    idx[:, 10:] = 1
    idx[8:, :] = 2
    im = Image.fromarray(idx, "P")
    im.putpalette([255, 0, 0, 0, 255, 0, 0, 0, 255] + [0] * 759)
    im.save(tmp_path / "p.png", transparency=1)
    p = read_image(tmp_path / "p.png")
    _check_image(p, (16, 20, 3))
    np.testing.assert_allclose(p.image[0, 0], [1, 0, 0])      # red
    np.testing.assert_allclose(p.image[0, 15], [1, 1, 1])     # transparent green -> white
    np.testing.assert_allclose(p.image[12, 0], [0, 0, 1])     # blue


def test_palette_gif_without_transparency(tmp_path):
    idx = np.zeros((16, 20), np.uint8)
    idx[:, 10:] = 1
    im = Image.fromarray(idx, "P")
    im.putpalette([10, 20, 30, 200, 100, 50] + [0] * 762)
    im.save(tmp_path / "p.gif")
    p = read_image(tmp_path / "p.gif")
    np.testing.assert_allclose(p.image[0, 15] * 255, [200, 100, 50], atol=1e-4)


def test_16bit_grey_png_keeps_16_bits(tmp_path):
    g = (np.arange(16 * 20).reshape(16, 20) * 201 + 3).astype(np.uint16)
    Image.fromarray(g).save(tmp_path / "g16.png")          # mode I;16
    assert _opened(tmp_path / "g16.png").mode.startswith("I;16")
    p = read_image(tmp_path / "g16.png")
    _check_image(p, (16, 20, 3))
    np.testing.assert_allclose(p.image[..., 1], g / 65535.0, atol=1e-7)


@pytest.mark.parametrize("ext", [".png", ".tif"])
def test_16bit_rgb_keeps_16_bits(tmp_path, ext):
    rng = np.random.default_rng(1)
    a = rng.integers(0, 65536, size=(16, 20, 3), dtype=np.uint16)
    assert cv2.imwrite(str(tmp_path / f"c{ext}"), a[..., ::-1])
    p = read_image(tmp_path / f"c{ext}")
    _check_image(p, (16, 20, 3))
    np.testing.assert_allclose(p.image, a / 65535.0, atol=1e-7)   # not cut to 8 bits


def test_16bit_rgba_png(tmp_path):
    a = np.zeros((16, 20, 4), np.uint16)
    a[..., 2] = 65535                       # blue
    a[..., 3] = 65535
    a[:, 10:, 3] = 0
    a[0, 0, :3] = [1000, 2000, 3000]
    assert cv2.imwrite(str(tmp_path / "c.png"), a[..., [2, 1, 0, 3]])
    p = read_image(tmp_path / "c.png")
    np.testing.assert_allclose(p.image[0, 0], np.array([1000, 2000, 3000]) / 65535, atol=1e-7)
    np.testing.assert_allclose(p.image[5, 15], [1, 1, 1])


def _png_with_exif(arr16_bgr, orientation):
    """A 16-bit PNG (OpenCV) with an eXIf chunk holding ``orientation``."""
    ok, buf = cv2.imencode(".png", arr16_bgr)
    data = buf.tobytes()
    ex = Image.Exif()
    ex[0x0112] = orientation
    payload = ex.tobytes()[6:] if ex.tobytes().startswith(b"Exif\x00\x00") else ex.tobytes()
    chunk = (struct.pack(">I", len(payload)) + b"eXIf" + payload
             + struct.pack(">I", zlib.crc32(b"eXIf" + payload)))
    end_ihdr = 8 + 8 + 13 + 4
    return data[:end_ihdr] + chunk + data[end_ihdr:]


@pytest.mark.parametrize("orientation", [3, 6])
def test_16bit_png_orientation(tmp_path, orientation):
    rng = np.random.default_rng(2)
    a = rng.integers(0, 65536, size=(16, 20, 3), dtype=np.uint16)
    (tmp_path / "o.png").write_bytes(_png_with_exif(a[..., ::-1], orientation))
    assert _opened(tmp_path / "o.png").getexif().get(0x0112) == orientation
    p = read_image(tmp_path / "o.png")
    want = {3: a[::-1, ::-1], 6: np.rot90(a, -1)}[orientation]
    np.testing.assert_allclose(p.image, want / 65535.0, atol=1e-7)
    assert p.exif["Orientation"] == orientation


def test_16bit_tiff_orientation(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    rng = np.random.default_rng(3)
    a = rng.integers(0, 65536, size=(16, 20, 3), dtype=np.uint16)
    tifffile.imwrite(tmp_path / "o.tif", a, photometric="rgb",
                     extratags=[(274, "H", 1, 6, True)])
    p = read_image(tmp_path / "o.tif")
    np.testing.assert_allclose(p.image, np.rot90(a, -1) / 65535.0, atol=1e-7)
    assert p.image.shape == (20, 16, 3)


def test_float_rgb_tiff_via_tifffile(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    a = np.linspace(0, 1, 16 * 20 * 3, dtype=np.float32).reshape(16, 20, 3)
    tifffile.imwrite(tmp_path / "f.tif", a, photometric="rgb")
    p = read_image(tmp_path / "f.tif")
    np.testing.assert_allclose(p.image, a, atol=1e-7)


def test_five_channel_tiff_rejected(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    tifffile.imwrite(tmp_path / "m.tif", np.zeros((16, 16, 5), np.uint8),
                     photometric="minisblack", planarconfig="contig")
    with pytest.raises(InvalidInputError, match="m.tif"):
        read_image(tmp_path / "m.tif")


def test_cmyk_jpeg(tmp_path):
    a = np.zeros((16, 24, 4), np.uint8)
    a[:, :12, 0] = 255                     # cyan
    a[:, 12:, 3] = 255                     # black
    Image.fromarray(a, "CMYK").save(tmp_path / "k.jpg", quality=100)
    assert _opened(tmp_path / "k.jpg").mode == "CMYK"
    p = read_image(tmp_path / "k.jpg")
    _check_image(p, (16, 24, 3))
    np.testing.assert_allclose(p.image[8, 3], [0, 1, 1], atol=0.03)
    np.testing.assert_allclose(p.image[8, 20], [0, 0, 0], atol=0.03)


def test_webp_lossless(tmp_path):
    a = _gradient_rgb()
    Image.fromarray(a).save(tmp_path / "w.webp", lossless=True)
    p = read_image(tmp_path / "w.webp")
    np.testing.assert_array_equal(np.rint(p.image * 255).astype(np.uint8), a)


@pytest.mark.parametrize("kind", ["rgb", "L", "I;16", "F", "I"])
def test_tiff_modes(tmp_path, kind):
    g = (np.arange(16 * 20).reshape(16, 20) * 3).astype(np.uint16)
    if kind == "rgb":
        a = _gradient_rgb(16, 20)
        Image.fromarray(a).save(tmp_path / "t.tif")
        want = a / 255.0
    elif kind == "L":
        Image.fromarray((g % 256).astype(np.uint8)).save(tmp_path / "t.tif")
        want = np.repeat(((g % 256) / 255.0)[..., None], 3, axis=2)
    elif kind == "I;16":
        Image.fromarray(g).save(tmp_path / "t.tif")
        want = np.repeat((g / 65535.0)[..., None], 3, axis=2)
    elif kind == "F":
        f = (g / g.max()).astype(np.float32)
        Image.fromarray(f, "F").save(tmp_path / "t.tif")
        want = np.repeat(f[..., None], 3, axis=2)
    else:
        Image.fromarray(g.astype(np.int32), "I").save(tmp_path / "t.tif")
        want = np.repeat((g / 65535.0)[..., None], 3, axis=2)
    assert _opened(tmp_path / "t.tif").mode == {"rgb": "RGB"}.get(kind, kind)
    p = read_image(tmp_path / "t.tif")
    _check_image(p, (16, 20, 3))
    np.testing.assert_allclose(p.image, want, atol=1e-6)


@pytest.mark.parametrize("mode", ["1", "L", "LA", "La", "P", "PA", "RGB", "RGBA", "RGBa",
                                  "RGBX", "CMYK", "YCbCr", "LAB", "HSV", "I", "I;16", "I;16B",
                                  "I;16L", "F"])
def test_every_pillow_mode_converts(mode):
    # Every mode Pillow 13 can create converts; in-memory, since not all can be saved.
    from make3d.io.images import _to_float_rgb
    out = _to_float_rgb("x.tif", Image.new(mode, (17, 16)), "pil")
    assert out.shape == (16, 17, 3) and out.dtype == np.float32
    assert 0.0 <= out.min() and out.max() <= 1.0


def test_int32_out_of_range_rejected(tmp_path):
    Image.fromarray(np.full((16, 16), -5, np.int32), "I").save(tmp_path / "n.tif")
    with pytest.raises(InvalidInputError, match=r"n\.tif.*0\.\.65535"):
        read_image(tmp_path / "n.tif")


def test_float_out_of_range_warns_and_clips(tmp_path):
    Image.fromarray(np.full((16, 16), 3.0, np.float32), "F").save(tmp_path / "f.tif")
    with pytest.warns(UserWarning, match="clipped"):
        p = read_image(tmp_path / "f.tif")
    assert p.image.max() == 1.0


def test_float_nan_rejected(tmp_path):
    f = np.zeros((16, 16), np.float32)
    f[3, 3] = np.nan
    Image.fromarray(f, "F").save(tmp_path / "f.tif")
    with pytest.raises(InvalidInputError, match="NaN"):
        read_image(tmp_path / "f.tif")


# --------------------------------------------------------------------------- orientation

_QUAD = {"TL": (255, 0, 0), "TR": (0, 255, 0), "BL": (0, 0, 255), "BR": (255, 255, 255)}
#: The stored quadrant that ends up at the top-left after each EXIF orientation.
_AT_ORIGIN = {1: "TL", 2: "TR", 3: "BR", 4: "BL", 5: "TL", 6: "BL", 7: "BR", 8: "TR"}


def _quadrants(h=32, w=48):
    a = np.zeros((h, w, 3), np.uint8)
    a[: h // 2, : w // 2] = _QUAD["TL"]
    a[: h // 2, w // 2:] = _QUAD["TR"]
    a[h // 2:, : w // 2] = _QUAD["BL"]
    a[h // 2:, w // 2:] = _QUAD["BR"]
    return a


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation(tmp_path, orientation):
    a = _quadrants()
    ex = Image.Exif()
    ex[0x0112] = orientation
    ex.get_ifd(IFD.Exif)[0xA405] = 26      # FocalLengthIn35mmFilm
    f = tmp_path / f"o{orientation}.jpg"
    Image.fromarray(a).save(f, exif=ex, quality=95)
    p = read_image(f)
    swapped = orientation >= 5
    shape = (48, 32, 3) if swapped else (32, 48, 3)
    _check_image(p, shape)
    np.testing.assert_allclose(p.image[1, 1] * 255, _QUAD[_AT_ORIGIN[orientation]], atol=8)
    with Image.open(f) as im:                          # agrees with Pillow's exif_transpose
        ref = np.asarray(ImageOps.exif_transpose(im), dtype=np.float32) / 255
    np.testing.assert_allclose(p.image, ref, atol=1e-6)
    k = p.intrinsics
    assert (k.width, k.height) == (shape[1], shape[0])
    assert k.cx == (shape[1] - 1) / 2 and k.cy == (shape[0] - 1) / 2
    assert k.fx == k.fy == pytest.approx(26 / 36 * 48)   # long side, either orientation
    assert p.exif["Orientation"] == orientation


def test_png_exif_orientation_8bit(tmp_path):
    a = _quadrants()
    ex = Image.Exif()
    ex[0x0112] = 8
    Image.fromarray(a).save(tmp_path / "o.png", exif=ex)
    p = read_image(tmp_path / "o.png")
    np.testing.assert_array_equal(p.image * 255, np.rot90(a, 1))


# --------------------------------------------------------------------------- focal length

def _jpeg_with_exif(path, w, h, tags, orientation=None):
    ex = Image.Exif()
    if orientation:
        ex[0x0112] = orientation
    sub = ex.get_ifd(IFD.Exif)
    for k, v in tags.items():
        sub[k] = v
    Image.new("RGB", (w, h), (90, 120, 150)).save(path, exif=ex, quality=80)


def test_focal_35mm_on_4000x3000(tmp_path):
    _jpeg_with_exif(tmp_path / "f.jpg", 4000, 3000, {0xA405: 26})
    p = read_image(tmp_path / "f.jpg")
    assert p.focal_source == "exif:FocalLengthIn35mmFilm"
    # the equivalent is by the diagonal (CIPA DC-008): 43.27 mm of full frame over the
    # 5000 px diagonal, 4 % longer than 36 mm over the long side on a 4:3 photo (a 4.2 mm
    # lens on a 5.6 mm wide 4032 px sensor, 26 mm equivalent, has 3024 px; 36 mm: 2912)
    assert p.intrinsics.fx == pytest.approx(26 / math.hypot(36, 24) * 5000)
    assert p.intrinsics.fy == p.intrinsics.fx
    assert p.exif == {"FocalLengthIn35mmFilm": 26.0}


def test_focal_35mm_portrait(tmp_path):
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, {0xA405: 26}, orientation=6)
    p = read_image(tmp_path / "f.jpg")
    assert p.image.shape == (400, 300, 3)
    assert p.intrinsics.fx == pytest.approx(26 / math.hypot(36, 24) * 500)


def test_focal_from_focal_plane_resolution(tmp_path):
    # A 1/2.55" phone sensor 6.17 mm wide (here of 400 pixels), 4.25 mm lens; unit 2 = inch.
    xres = 400 / (6.17 / 25.4)
    tags = {0x920A: 4.25, 0xA20E: xres, 0xA20F: xres, 0xA210: 2}
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, tags)
    p = read_image(tmp_path / "f.jpg")
    assert p.focal_source == "exif:FocalPlaneResolution"
    assert p.intrinsics.fx == pytest.approx(4.25 * 400 / 6.17, rel=1e-4)
    assert p.exif["FocalLength"] == pytest.approx(4.25)
    assert p.exif["FocalPlaneResolutionUnit"] == 2


def test_focal_plane_resolution_rescaled_for_resized_file(tmp_path):
    xres = 4000 / 6.17                                   # per mm (unit 4)
    tags = {0x920A: 4.25, 0xA20E: xres, 0xA210: 4, 0xA002: 4000, 0xA003: 3000}
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, tags)  # resized 10x since
    p = read_image(tmp_path / "f.jpg")
    assert p.intrinsics.fx == pytest.approx(4.25 * 400 / 6.17, rel=1e-4)


def test_35mm_preferred_over_focal_plane(tmp_path):
    tags = {0xA405: 28, 0x920A: 4.25, 0xA20E: 4000 / 6.17, 0xA210: 4}
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, tags)
    p = read_image(tmp_path / "f.jpg")
    assert p.focal_source == "exif:FocalLengthIn35mmFilm"
    assert p.intrinsics.fx == pytest.approx(28 / math.hypot(36, 24) * 500)


@pytest.mark.parametrize("f35", [0, 1, 2000])
def test_nonsense_35mm_falls_back_to_default(tmp_path, f35):
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, {0xA405: f35})
    p = read_image(tmp_path / "f.jpg")
    assert p.focal_source.split(" ")[0] == "default-fov"
    assert "rejected exif:FocalLengthIn35mmFilm" in p.focal_source
    assert p.intrinsics.hfov_deg == pytest.approx(DEFAULT_FOV_DEG)


def test_nonsense_35mm_falls_back_to_focal_plane(tmp_path):
    tags = {0xA405: 0, 0x920A: 4.25, 0xA20E: 400 / 6.17, 0xA210: 4}
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, tags)
    p = read_image(tmp_path / "f.jpg")
    assert p.focal_source.startswith("exif:FocalPlaneResolution (rejected ")
    assert p.intrinsics.fx == pytest.approx(4.25 * 400 / 6.17, rel=1e-4)


def test_zero_focal_plane_resolution_rejected(tmp_path):
    tags = {0x920A: 4.25, 0xA20E: 0.0, 0xA210: 2}
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, tags)
    p = read_image(tmp_path / "f.jpg")
    assert p.focal_source.startswith("default-fov (rejected exif:FocalPlaneResolution")


def test_no_exif_default_fov(tmp_path):
    Image.new("RGB", (64, 48)).save(tmp_path / "n.png")
    p = read_image(tmp_path / "n.png")
    assert p.focal_source == "default-fov"
    assert p.intrinsics == CameraIntrinsics.from_fov(64, 48, DEFAULT_FOV_DEG)
    assert p.exif == {}


def test_overrides(tmp_path):
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, {0xA405: 26})
    p = read_image(tmp_path / "f.jpg", focal_px=500.0, fov_deg=90.0)
    assert p.focal_source == "--focal-px" and p.intrinsics.fx == 500.0
    p = read_image(tmp_path / "f.jpg", fov_deg=90.0)
    assert p.focal_source == "--fov-deg" and p.intrinsics.fx == pytest.approx(200.0)
    with pytest.raises(InvalidInputError, match="focal_px"):
        read_image(tmp_path / "f.jpg", focal_px=-3)
    with pytest.raises(InvalidInputError, match="fov_deg"):
        read_image(tmp_path / "f.jpg", fov_deg=180)


def test_overrides_out_of_photo_range(tmp_path):
    Image.new("RGB", (640, 16)).save(tmp_path / "s.png")
    with pytest.raises(InvalidInputError, match=r"--focal-px 1e-09 .* 180.00 deg .* 1\.\.179"):
        read_image(tmp_path / "s.png", focal_px=1e-9)
    with pytest.raises(InvalidInputError, match=r"--focal-px 100000 .* 0.37 deg"):
        read_image(tmp_path / "s.png", focal_px=1e5)
    p = read_image(tmp_path / "s.png", fov_deg=170)        # allowed, but said to be unusual
    assert p.focal_source == "--fov-deg (a field of view of 170.0 deg, unusual for a photo)"
    assert p.intrinsics.fx == pytest.approx(320 / math.tan(math.radians(85)))


def test_default_and_fov_deg_span_the_long_side(tmp_path):
    # a portrait photo gets the focal of its landscape twin, not a 60 deg field across its width
    Image.new("RGB", (300, 400)).save(tmp_path / "p.png")
    Image.new("RGB", (400, 300)).save(tmp_path / "l.png")
    portrait, landscape = read_image(tmp_path / "p.png"), read_image(tmp_path / "l.png")
    assert portrait.intrinsics.fx == pytest.approx(landscape.intrinsics.fx)
    assert landscape.intrinsics.fx == pytest.approx(200 / math.tan(math.radians(30)))
    assert read_image(tmp_path / "p.png", fov_deg=90).intrinsics.fx == pytest.approx(200)


def test_focal_plane_of_a_resized_photo_is_rejected(tmp_path):
    # the EXIF describes a 4000 px wide 6.17 mm sensor, but the file is 400 px wide and says
    # nothing of the resize: the implied 0.62 mm sensor is not believed
    tags = {0x920A: 4.25, 0xA20E: 4000 / 6.17, 0xA210: 4}
    _jpeg_with_exif(tmp_path / "f.jpg", 400, 300, tags)
    p = read_image(tmp_path / "f.jpg")
    assert p.focal_source.startswith("default-fov (rejected exif:FocalPlaneResolution")
    assert "0.62 mm sensor" in p.focal_source and "resized" in p.focal_source


def test_unusable_focal_length_is_named(tmp_path):
    _jpeg_with_exif(tmp_path / "a.jpg", 400, 300, {0x920A: 4.2})
    p = read_image(tmp_path / "a.jpg")
    assert p.focal_source == ("default-fov (rejected exif:FocalLength=4.2 mm: no usable "
                              "FocalLengthIn35mmFilm or FocalPlaneXResolution to convert it "
                              "to pixels)")
    _jpeg_with_exif(tmp_path / "z.jpg", 400, 300, {0x920A: 4.2, 0xA405: 0})   # 35 mm value 0
    p = read_image(tmp_path / "z.jpg")
    assert "FocalLengthIn35mmFilm=0: not positive" in p.focal_source
    assert "FocalLength=4.2 mm: no usable" in p.focal_source
    _jpeg_with_exif(tmp_path / "u.jpg", 400, 300, {0x920A: 4.2, 0xA20E: 97.0, 0xA210: 7})
    p = read_image(tmp_path / "u.jpg")
    assert "unknown FocalPlaneResolutionUnit 7" in p.focal_source
    assert "not positive" not in p.focal_source


def test_exif_is_json_friendly(tmp_path):
    import json
    ex = Image.Exif()
    ex[0x010F] = "ACME\x00"
    ex[0x0110] = "Cam 1"
    ex.get_ifd(IFD.Exif)[0x920A] = 4.2
    Image.new("RGB", (32, 32)).save(tmp_path / "e.jpg", exif=ex)
    p = read_image(tmp_path / "e.jpg")
    assert p.exif == {"Make": "ACME", "Model": "Cam 1", "FocalLength": 4.2}
    json.dumps(p.exif)


# --------------------------------------------------------------------------- bad input

def _png_header_only(w, h):
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00" * 16)) + chunk(b"IEND", b""))


def test_missing_file(tmp_path):
    with pytest.raises(FormatError, match=r"nope\.jpg: no such file"):
        read_image(tmp_path / "nope.jpg")


def test_folder(tmp_path):
    with pytest.raises(FormatError, match="folder"):
        read_image(tmp_path)


def test_empty_file(tmp_path):
    (tmp_path / "e.jpg").write_bytes(b"")
    with pytest.raises(FormatError, match=r"e\.jpg is empty"):
        read_image(tmp_path / "e.jpg")


def test_random_bytes(tmp_path):
    (tmp_path / "r.jpg").write_bytes(np.random.default_rng(0).bytes(3000))
    with pytest.raises(FormatError, match=r"r\.jpg is not an image"):
        read_image(tmp_path / "r.jpg")


def test_heic_named(tmp_path):
    (tmp_path / "h.heic").write_bytes(b"\x00\x00\x00\x18ftypheic" + b"\x00" * 100)
    with pytest.raises(FormatError, match=r"h\.heic.*HEIC"):
        read_image(tmp_path / "h.heic")


@pytest.mark.parametrize("fmt", ["JPEG", "PNG", "WEBP"])
def test_truncated(tmp_path, fmt):
    buf = io.BytesIO()
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 256, (64, 80, 3), dtype=np.uint8)).save(buf, fmt)
    data = buf.getvalue()
    (tmp_path / "t.img").write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match=r"t\.img.*(truncated|corrupt)"):
        read_image(tmp_path / "t.img")
    assert ImageFile.LOAD_TRUNCATED_IMAGES is False


def test_truncated_16bit_png(tmp_path):
    a = np.random.default_rng(0).integers(0, 65536, (64, 80, 3), dtype=np.uint16)
    data = cv2.imencode(".png", a)[1].tobytes()
    (tmp_path / "t.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="truncated"):
        read_image(tmp_path / "t.png")


def test_too_small(tmp_path):
    Image.new("RGB", (1, 1)).save(tmp_path / "s.png")
    with pytest.raises(InvalidInputError, match=r"s\.png is 1x1.*at least 16"):
        read_image(tmp_path / "s.png")
    Image.new("RGB", (200, 15)).save(tmp_path / "s2.png")
    with pytest.raises(InvalidInputError, match="at least 16"):
        read_image(tmp_path / "s2.png")


def test_huge_header_refused_before_decoding(tmp_path):
    (tmp_path / "big.png").write_bytes(_png_header_only(30000, 30000))
    with pytest.raises(InvalidInputError, match=r"big\.png is 30000x30000.*max_pixels"):
        read_image(tmp_path / "big.png")


def test_bomb_warning_range_does_not_escape(tmp_path):
    # 100 MP lies between Pillow's warning (89 MP) and error (179 MP) limits.
    (tmp_path / "big.png").write_bytes(_png_header_only(10000, 10000))
    with pytest.raises(InvalidInputError, match="10000x10000"):
        read_image(tmp_path / "big.png", max_pixels=50_000_000)
    assert Image.MAX_IMAGE_PIXELS == 89_478_485        # Pillow's own limit restored


@pytest.mark.parametrize("size", [(40, 40), (64, 48)])
def test_max_pixels_replaces_pillows_limit(tmp_path, monkeypatch, size):
    # With Pillow's limit at 1000 pixels, 1600 warns and 3072 raises inside Pillow;
    # read_image applies max_pixels instead, and neither escapes.
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)
    a = np.random.default_rng(0).integers(0, 256, size[::-1] + (3,), dtype=np.uint8)
    Image.fromarray(a).save(tmp_path / "m.png")
    p = read_image(tmp_path / "m.png")
    np.testing.assert_array_equal(np.rint(p.image * 255).astype(np.uint8), a)
    assert Image.MAX_IMAGE_PIXELS == 1000
    with pytest.raises(InvalidInputError, match="max_pixels=1500"):
        read_image(tmp_path / "m.png", max_pixels=1500)


def test_max_pixels_small(tmp_path):
    Image.new("RGB", (64, 48)).save(tmp_path / "m.png")
    with pytest.raises(InvalidInputError, match="max_pixels=1000"):
        read_image(tmp_path / "m.png", max_pixels=1000)


# --------------------------------------------------------------------------- resizing, writing

@pytest.mark.parametrize("size,want", [((4000, 3000), (1200, 900)), ((3000, 4000), (900, 1200)),
                                       ((640, 480), (640, 480)), ((5000, 1000), (1200, 240)),
                                       ((1000, 5000), (240, 1200)), ((1300, 1300), (900, 900)),
                                       ((4001, 3001), (1200, 900))])
def test_fit_size(size, want):
    assert fit_size(*size, 1200, 900) == want
    w, h = fit_size(*size, 1200, 900)
    assert max(w, h) <= 1200 and min(w, h) <= 900


def test_resize_image():
    img = np.zeros((30, 40, 3), np.float32)
    img[:, 20:] = 1.0
    k = CameraIntrinsics.from_fov(40, 30, 60.0)
    small, k2 = resize_image(img, k, 20, 15)
    assert small.shape == (15, 20, 3) and small.dtype == np.float32
    np.testing.assert_allclose(small[:, :10], 0) and np.testing.assert_allclose(small[:, 10:], 1)
    assert k2.fx == pytest.approx(k.fx / 2) and k2.cx == pytest.approx(9.5)
    assert k2.hfov_deg == pytest.approx(60.0)
    grey, _ = resize_image(img[..., :1], k, 20, 15)
    assert grey.shape == (15, 20, 1)
    with pytest.raises(InvalidInputError, match="intrinsics"):
        resize_image(img[:20], k, 20, 15)


def test_write_image_roundtrip(tmp_path):
    a = _gradient_rgb()
    write_image(tmp_path / "o.png", a.astype(np.float32) / 255)
    np.testing.assert_array_equal(np.asarray(_opened(tmp_path / "o.png")), a)
    write_image(tmp_path / "o.jpg", a)
    assert np.abs(np.asarray(_opened(tmp_path / "o.jpg"), dtype=int) - a).max() < 16
    g16 = (np.arange(16 * 16).reshape(16, 16) * 250).astype(np.uint16)
    write_image(tmp_path / "g.png", g16)
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "g.png"), cv2.IMREAD_UNCHANGED),
                                  g16)
    with pytest.raises(InvalidInputError, match=".bmp"):
        write_image(tmp_path / "o.bmp", a)
    with pytest.raises(InvalidInputError, match="JPEG"):
        write_image(tmp_path / "g.jpg", g16)
    # 0..255 floats or NaN would be written white or black without a word
    with pytest.raises(InvalidInputError, match=r"values in \[0, 200\].*divide 8-bit data"):
        write_image(tmp_path / "f.png", a.astype(np.float32))
    with pytest.raises(InvalidInputError, match="NaN"):
        write_image(tmp_path / "n.png", np.full((16, 16), np.nan, np.float32))
    assert not (tmp_path / "f.png").exists() and not (tmp_path / "n.png").exists()
    # the overshoot of a cubic resize is clipped, not refused
    big = cv2.resize(a.astype(np.float32) / 255, None, fx=3, fy=3,
                     interpolation=cv2.INTER_CUBIC)
    big[0, 0] = [-0.08, 1.08, 0.5]
    write_image(tmp_path / "c.png", big)
    assert np.asarray(_opened(tmp_path / "c.png"))[0, 0].tolist() == [0, 255, 128]


def test_write_image_failure_leaves_no_file(tmp_path, monkeypatch):
    import errno

    from make3d.errors import FormatError

    def boom(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr("make3d.io.atomic.os.fsync", boom)
    # a full disk is the user's to fix, so it is a FormatError naming the file (the command
    # line's one line), not a bare OSError (which it reports as a bug)
    with pytest.raises(FormatError, match=r"cannot write .*o\.png: No space left on device"):
        write_image(tmp_path / "o.png", np.zeros((16, 16, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []

    def short(fd):   # np.save's tofile on a full disk: no errno, only the byte counts
        raise OSError("340067 requested and 51168 written")
    monkeypatch.setattr("make3d.io.atomic.os.fsync", short)
    with pytest.raises(FormatError, match=r"o\.png: 340067 requested .* \(is the disk full\?\)"):
        write_image(tmp_path / "o.png", np.zeros((16, 16, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_reports_a_failed_rename_as_a_format_error(tmp_path, monkeypatch):
    import errno

    from make3d.errors import FormatError
    from make3d.io.atomic import atomic_path

    def boom(src, dst):
        raise OSError(errno.EIO, "Input/output error")
    monkeypatch.setattr("make3d.io.atomic.os.replace", boom)
    with pytest.raises(FormatError, match=r"cannot write .*m\.glb: Input/output error"):
        with atomic_path(tmp_path / "m.glb") as tmp:
            tmp.write_bytes(b"x")
    assert list(tmp_path.iterdir()) == []
    # an error of the caller's own code passes through unchanged
    with pytest.raises(KeyError):
        with atomic_path(tmp_path / "m.glb"):
            raise KeyError("k")
    assert list(tmp_path.iterdir()) == []


def test_roundtrip_through_read_image(tmp_path):
    a = _gradient_rgb(32, 40)
    write_image(tmp_path / "o.png", a)
    p = read_image(tmp_path / "o.png", fov_deg=math.degrees(2 * math.atan(1.0)))
    assert p.intrinsics.fx == pytest.approx(20.0)
    np.testing.assert_array_equal(np.rint(p.image * 255).astype(np.uint8), a)


@pytest.mark.parametrize("quality", ["hi", 0, 1000, 2.5])
def test_a_bad_jpeg_quality_is_one_clear_error(tmp_path, quality):
    from make3d.io.images import write_image

    with pytest.raises(InvalidInputError, match="quality"):
        write_image(tmp_path / "o.jpg", np.zeros((8, 8, 3), np.uint8), quality=quality)
    assert not (tmp_path / "o.jpg").exists()


def test_a_file_that_is_no_image_is_refused_from_its_header(tmp_path, monkeypatch):
    """A 4 GB video was read whole (14 s, 4 GB) before 'not an image'; /dev/zero never
    ended (audit 2026-12-22). The header decides, and the file is not read in full."""
    import make3d.io.images as images
    from make3d.errors import FormatError

    def whole(path):
        raise AssertionError("read in full")
    monkeypatch.setattr(images, "_read_bytes", whole)
    video = tmp_path / "clip.mp4"
    video.write_bytes(b"\x00\x00\x00\x18ftypisom" + bytes(1000))
    with pytest.raises(FormatError, match="ISO media file"):
        read_image(video)
    junk = tmp_path / "zeros.jpg"
    junk.write_bytes(bytes(100_000))
    with pytest.raises(FormatError, match="not an image make3d can read"):
        read_image(junk)
    if os.path.exists("/dev/zero"):
        with pytest.raises(FormatError, match="not an image"):
            read_image("/dev/zero")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes here")
def test_a_photo_from_a_pipe_is_read_whole(tmp_path):
    """`make3d depth <(cat x.png)`: the header check must not eat the start of a stream
    that cannot be rewound (the reviewer's find, 2026-12-22)."""
    import threading

    a = _gradient_rgb(24, 32)
    write_image(tmp_path / "x.png", a)
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    data = (tmp_path / "x.png").read_bytes()
    got = {}

    def write():
        try:
            fifo.write_bytes(data)
        except BrokenPipeError:    # a reader that closed the pipe early
            pass

    def read():
        try:
            got["photo"] = read_image(fifo)
        except Exception as exc:  # noqa: BLE001 - reported below
            got["error"] = exc
    # daemon threads with a timeout: a reader that opens the pipe twice would wait forever
    threads = [threading.Thread(target=f, daemon=True) for f in (read, write)]
    for t in threads:
        t.start()
    threads[0].join(20)
    assert "photo" in got, got.get("error", "read_image did not return")
    np.testing.assert_array_equal(np.rint(got["photo"].image * 255).astype(np.uint8), a)


def test_no_pillow_bomb_warning_below_max_pixels(tmp_path, monkeypatch):
    """Photos of 89-179 MP (Pillow's warning band) printed Pillow's DecompressionBombWarning
    from the header check; max_pixels decides."""
    import warnings

    write_image(tmp_path / "b.png", _gradient_rgb(40, 40))
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)     # 1600 px: in the warning band
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert read_image(tmp_path / "b.png").image.shape == (40, 40, 3)
    assert not [w for w in caught if issubclass(w.category, Image.DecompressionBombWarning)]


def test_8bit_values_in_a_16bit_file_are_warned(tmp_path, caplog):
    """`cv2.imwrite('x.png', img8.astype(np.uint16))` makes a nearly black photo that
    make3d depth and stereo read without a word (audit 2026-12-22)."""
    import logging

    img = (np.arange(48 * 64).reshape(48, 64) % 256).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "x.png"), img)
    with caplog.at_level(logging.WARNING, logger="make3d"):
        p = read_image(tmp_path / "x.png")
    assert p.image.max() <= 255 / 65535 + 1e-6
    assert any("no value exceeds 255" in r.getMessage() for r in caplog.records)
    caplog.clear()
    cv2.imwrite(str(tmp_path / "y.png"), img * 257)          # a real 16-bit photo: silent
    with caplog.at_level(logging.WARNING, logger="make3d"):
        read_image(tmp_path / "y.png")
    assert not caplog.records
    # an opaque alpha channel (65535) must not hide it
    rgba = np.dstack([img, img, img, np.full_like(img, 65535)])
    cv2.imwrite(str(tmp_path / "z.png"), rgba)
    with caplog.at_level(logging.WARNING, logger="make3d"):
        read_image(tmp_path / "z.png")
    assert any("no value exceeds 255" in r.getMessage() for r in caplog.records)
