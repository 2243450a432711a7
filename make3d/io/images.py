"""Reading photographs (any Pillow mode, EXIF orientation and focal length) and writing images.

:func:`read_image` turns a JPEG, PNG, TIFF or WebP file into the package's
image convention, ``(H, W, 3)`` float32 RGB in [0, 1] indexed ``(row, col)``,
turned upright by its EXIF orientation, together with the pinhole
intrinsics of the upright image and a note of where the focal length came
from.  Every failure is one line naming the file and the fix:
:class:`~make3d.errors.FormatError` when the file cannot be read as an image
(missing, empty, not an image, truncated or corrupt),
:class:`~make3d.errors.InvalidInputError` when it can but its content is
unusable (too small, too large, unsupported pixel mode, bad values).

:func:`fit_size` and :func:`resize_image` make the smaller working copy the
estimator runs on; :func:`write_image` writes PNG or JPEG atomically.
"""

from dataclasses import dataclass
import io
import logging
import math
import os
import stat
from pathlib import Path
import threading
import warnings

import cv2
import numpy as np
from PIL import Image, ImageFile, ImageOps, UnidentifiedImageError
from PIL.ExifTags import IFD

from make3d.core.camera import DEFAULT_FOV_DEG, CameraIntrinsics
from make3d.errors import DependencyNotInstalled, FormatError, InvalidInputError
from make3d.io.atomic import atomic_write

__all__ = ["Photo", "read_image", "fit_size", "resize_image", "write_image",
           "MIN_SIDE", "FOV_LIMITS_DEG"]

log = logging.getLogger(__name__)

#: Smallest accepted image side, in pixels.
MIN_SIDE = 16
#: A focal length from EXIF is believed only if it gives a field of view along
#: the image's long side inside these limits (degrees); otherwise the next
#: source is tried.  10 degrees is a 205 mm full-frame-equivalent lens.
FOV_LIMITS_DEG = (10.0, 150.0)
#: ... and ``FocalLength`` with ``FocalPlaneXResolution`` only if the sensor's long side they
#: imply is inside these limits (mm): a resized photo whose EXIF still gives the camera's pixel
#: pitch implies a sensor too small (a 1/3.2" phone sensor is 4.5 mm, medium format 54 mm).
SENSOR_LIMITS_MM = (2.0, 60.0)
#: A 35 mm-equivalent focal length is relative to the full frame's diagonal (CIPA DC-008):
#: 43.27 mm, for an image of any aspect ratio.
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)
#: --focal-px and --fov-deg must give a field of view along the long side inside these
#: limits (degrees): outside, the command refuses the photo ...
OVERRIDE_FOV_LIMITS_DEG = (1.0, 179.0)

# EXIF tag numbers.
_ORIENTATION = 0x0112
_MAKE, _MODEL = 0x010F, 0x0110
_FOCAL_LENGTH = 0x920A
_FOCAL_35MM = 0xA405
_FP_XRES, _FP_YRES, _FP_UNIT = 0xA20E, 0xA20F, 0xA210
_PIXEL_X, _PIXEL_Y = 0xA002, 0xA003
#: Millimetres per FocalPlaneResolutionUnit (2 = inch is the EXIF default;
#: 4 = mm and 5 = micrometre are written by some cameras).
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}

_MODES_RGB = {"CMYK", "YCbCr", "LAB", "HSV", "RGBX"}
_MODES_16 = {"I;16", "I;16L", "I;16B", "I;16N"}
_bomb_lock = threading.Lock()


@dataclass(frozen=True, eq=False)
class Photo:
    """A photograph read by :func:`read_image`.

    Attributes
    ----------
    path : str
        The file it was read from.
    image : ndarray of shape (H, W, 3), float32
        RGB in [0, 1], upright (EXIF orientation applied).  Transparent
        pixels are composited onto white.
    intrinsics : CameraIntrinsics
        Pinhole intrinsics of the upright ``W`` x ``H`` image: square pixels,
        principal point at the image centre.
    focal_source : str
        Where the focal length came from: ``"--focal-px"``, ``"--fov-deg"``,
        ``"exif:FocalLengthIn35mmFilm"``, ``"exif:FocalPlaneResolution"``
        (FocalLength with the sensor pixel pitch from FocalPlaneXResolution)
        or ``"default-fov"``.  When EXIF values were present but rejected,
        the text goes on after a space, e.g. ``"default-fov (rejected
        exif:FocalLengthIn35mmFilm=0: ...)"``; the first word is always
        one of the names above.
    exif : dict
        The tags used (Orientation, Make, Model, FocalLength,
        FocalLengthIn35mmFilm, FocalPlaneX/YResolution,
        FocalPlaneResolutionUnit, PixelX/YDimension), only those present,
        as plain ``int``, ``float`` and ``str``.
    """

    path: str
    image: np.ndarray
    intrinsics: CameraIntrinsics
    focal_source: str
    exif: dict


def read_image(path, *, focal_px=None, fov_deg=None, max_pixels=200_000_000):
    """Read a photograph as upright float RGB with its camera intrinsics.

    Pillow decodes JPEG, PNG, TIFF and WebP (and the other formats it
    knows; only the first frame of a multi-frame file is used).  Pixel
    modes: ``1``, ``L``, ``P`` are expanded to grey/RGB; ``LA``, ``PA``,
    ``RGBA`` and palettes with transparency are composited onto white;
    ``CMYK``, ``YCbCr``, ``LAB``, ``HSV`` are converted with Pillow's
    conversion (no ICC colour management); 16-bit files (``I;16``, 48- and
    64-bit RGB(A) PNG and TIFF, which Pillow itself would cut to 8 bits) are
    decoded at full depth and scaled by 1/65535; ``I`` (32-bit integer)
    must hold values in 0..65535 and is scaled by 1/65535; ``F`` (float) is
    taken as intensity in [0, 1] and clipped to it.  TIFFs Pillow cannot
    open (e.g. float RGB) are read with ``tifffile`` if it is installed.
    Truncated files are refused; this relies on
    ``PIL.ImageFile.LOAD_TRUNCATED_IMAGES`` staying False (make3d never sets
    it, and logs a warning if other code has).

    The focal length, in order of preference: ``focal_px``; ``fov_deg``;
    EXIF ``FocalLengthIn35mmFilm`` (``f_px = f35 / 43.27 mm * diagonal``,
    the full frame's diagonal along the image's, as CIPA DC-008 defines the
    equivalent; for a 3:2 photo the same as 36 mm along the long side); EXIF
    ``FocalLength`` with the pixel pitch from ``FocalPlaneXResolution`` and
    ``FocalPlaneResolutionUnit`` (corrected by ``PixelXDimension`` when the
    file was resized); else ``DEFAULT_FOV_DEG`` along the long side (the
    camera's field of view, whichever way it was held).  The 35 mm value
    comes first: cameras write it for the image they store, while the focal
    plane resolution often describes the sensor of another image mode or of
    the file before it was resized.  EXIF values that are missing, zero,
    negative, give a field of view along the long side outside
    :data:`FOV_LIMITS_DEG` or a sensor outside :data:`SENSOR_LIMITS_MM` are
    skipped, and ``focal_source`` says so (also when ``FocalLength`` is
    there without anything to convert it to pixels).  An override giving a
    field of view outside :data:`OVERRIDE_FOV_LIMITS_DEG` is refused, and one
    outside :data:`FOV_LIMITS_DEG` is noted in ``focal_source``.

    Parameters
    ----------
    path : str or os.PathLike
        Image file.
    focal_px : float, optional
        Focal length in pixels of the upright image at full resolution;
        overrides everything else.
    fov_deg : float, optional
        Field of view along the upright image's long side, in degrees, in
        :data:`OVERRIDE_FOV_LIMITS_DEG`.
    max_pixels : int, optional
        Images with more pixels than this are refused before decoding.

    Returns
    -------
    Photo
        ``image`` is ``(H, W, 3)`` float32 in [0, 1]; ``intrinsics`` are for
        that ``W`` x ``H``.

    Raises
    ------
    FormatError
        If the file is missing, unreadable, empty, not an image, truncated
        or corrupt.
    InvalidInputError
        If the image is smaller than 16 pixels on a side, has more than
        ``max_pixels`` pixels, has an unsupported pixel mode or unusable
        values, or if ``focal_px`` / ``fov_deg`` / ``max_pixels`` are invalid.
    DependencyNotInstalled
        If the file is a TIFF only ``tifffile`` can read and it is missing.

    Examples
    --------
    >>> from make3d.io.images import read_image
    >>> photo = read_image("street.jpg")                    # doctest: +SKIP
    >>> photo.image.shape, photo.focal_source               # doctest: +SKIP
    ((3000, 4000, 3), 'exif:FocalLengthIn35mmFilm')
    """
    from make3d.core._checks import check_number

    focal_px = check_number(focal_px, "focal_px (pixels)", low=0, low_open=True, none_ok=True)
    fov_deg = check_number(fov_deg, "fov_deg", low=0, low_open=True, none_ok=True)
    if fov_deg is not None and not fov_deg < 180:
        raise InvalidInputError(f"fov_deg must be in (0, 180) degrees, got {fov_deg}")
    max_pixels = check_number(max_pixels, "max_pixels", low=MIN_SIDE * MIN_SIDE, integer=True)
    path = os.fsdecode(path)      # str, bytes or a path object
    if ImageFile.LOAD_TRUNCATED_IMAGES:
        log.warning("PIL.ImageFile.LOAD_TRUNCATED_IMAGES is set by some other code: truncated "
                    "images are no longer detected")
    _refuse_non_images(path)
    data = _read_bytes(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pixels, kind, exif, stored_size = _decode(path, data, max_pixels)
    for w in caught:
        log.debug("%s: decoder warning: %s", path, w.message)
    image = _to_float_rgb(path, pixels, kind)
    height, width = image.shape[:2]
    intr, source = _choose_focal(width, height, stored_size, exif, focal_px, fov_deg)
    log.debug("%s: %dx%d, f=%.1f px from %s", path, width, height, intr.fx, source)
    return Photo(path=path, image=image, intrinsics=intr, focal_source=source, exif=exif)


# --------------------------------------------------------------------------- decoding

_TIFF_MAGIC = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


def _refuse_non_images(path):
    """Refuse a file that is no image from its header, before reading all of it (a 4 GB
    video took 14 s and 4 GB of memory to be refused; /dev/zero never ended).  Files that
    cannot be opened are left to :func:`_read_bytes` to report."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    if stat.S_ISFIFO(mode):   # a pipe (<(cat x.jpg), /dev/stdin): read once, as it comes
        return
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) or stat.S_ISSOCK(mode):
        raise FormatError(f"{path} is a device, not an image file; give the path of a JPEG, "
                          f"PNG, TIFF or WebP file")
    try:
        fh = open(path, "rb")
    except OSError:
        return
    with fh:
        try:
            head = fh.read(32)
            if not head or head[:4] in _TIFF_MAGIC:   # empty: said later; TIFF: tifffile's
                return
            fh.seek(0)
            with warnings.catch_warnings():           # Pillow's bomb warning: max_pixels
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)   # decides
                Image.open(fh).close()                  # reads the header only
        except UnidentifiedImageError:
            _not_an_image(path, head)
        except Exception:  # noqa: BLE001 - an image Pillow objects to: decoding says why
            return


def _not_an_image(path, head):
    """Raise the FormatError of a file that is no image make3d reads (``head``: its first
    bytes)."""
    if head[4:8] == b"ftyp":
        brand = head[8:12].decode("ascii", "replace")
        raise FormatError(f"{path} is an ISO media file ({brand!r}, e.g. HEIC/AVIF), which "
                          f"make3d cannot read; convert it to JPEG or PNG first")
    raise FormatError(f"{path} is not an image make3d can read (expected JPEG, PNG, TIFF or "
                      f"WebP); check the file, or convert it to one of these")


def _read_bytes(path):
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file; check the path") from None
    except IsADirectoryError:
        raise FormatError(f"{path} is a folder, not an image file; give the path of "
                          f"a JPEG, PNG, TIFF or WebP file") from None
    except OSError as exc:
        raise FormatError(f"cannot read {path}: {exc.strerror or exc}; check that the file "
                          f"exists and is readable") from None
    if not data:
        raise FormatError(f"{path} is empty (0 bytes); re-export or re-copy the image")
    return data


class _LiftedBombLimit:
    """Switch off Pillow's own decompression-bomb limit (we apply ``max_pixels``)."""

    def __enter__(self):
        _bomb_lock.acquire()
        self.saved = Image.MAX_IMAGE_PIXELS
        Image.MAX_IMAGE_PIXELS = None

    def __exit__(self, *exc):
        Image.MAX_IMAGE_PIXELS = self.saved
        _bomb_lock.release()
        return False


def _pillow_objects(size):
    """Whether Pillow's own bomb check (which max_pixels replaces) would object to ``size``."""
    limit = Image.MAX_IMAGE_PIXELS
    return limit is not None and size[0] * size[1] > limit


def _open(path, data, max_pixels):
    """Open the header with Pillow; size checks happen before any decoding."""
    try:
        try:
            im = Image.open(io.BytesIO(data))
        except Image.DecompressionBombError:
            # Pillow refuses before telling us the size; read the header only.
            with _LiftedBombLimit():
                im = Image.open(io.BytesIO(data))
    except UnidentifiedImageError:
        return None
    except (OSError, SyntaxError, ValueError, EOFError, IndexError, TypeError) as exc:
        raise FormatError(f"{path}: cannot read the image header ({exc}); the file is "
                          f"corrupt: re-export or re-download it") from None
    _check_size(path, im.size, max_pixels)
    return im


def _check_size(path, size, max_pixels):
    w, h = size
    if w * h > max_pixels:
        raise InvalidInputError(
            f"{path} is {w}x{h} = {w * h} pixels, more than max_pixels={max_pixels}; "
            f"downscale the image first (in Python, read_image(..., max_pixels=N) reads it if "
            f"you trust the file)")
    if min(w, h) < MIN_SIDE:
        raise InvalidInputError(
            f"{path} is {w}x{h} pixels; make3d needs at least {MIN_SIDE} pixels on each "
            f"side: use a larger photo")


def _decode(path, data, max_pixels):
    """Decode to (pixels, kind, exif, stored_size).

    ``kind`` is ``"pil"`` (an upright PIL image) or ``"rgb"`` / ``"bgr"``
    (an upright ndarray with that channel order).  ``exif`` is the summary
    of :func:`_exif_summary`.  ``stored_size`` is the (width, height) of the
    pixels as stored, before orientation.
    """
    im = _open(path, data, max_pixels)
    if im is None:
        return _decode_other(path, data, max_pixels)
    # Before getexif(), which for a PNG loads the image and clears the tile list.
    deep = im.mode in ("RGB", "RGBA", "LA", "RGBX") and ";16" in _rawmode(im)
    try:
        if im.format == "TIFF":  # Pillow applies, then deletes, a TIFF's orientation in load()
            orientation, exif = _read_exif(path, im)
        if _pillow_objects(im.size):
            with _LiftedBombLimit():
                im.load()
        else:
            im.load()  # full decode: truncation and corruption show up here
        if im.format != "TIFF":
            orientation, exif = _read_exif(path, im)
        upright = ImageOps.exif_transpose(im)
    except Image.DecompressionBombError as exc:  # a later frame or tile
        raise InvalidInputError(f"{path}: {exc}; downscale the image first") from None
    except (OSError, SyntaxError, ValueError, EOFError, IndexError, TypeError,
            MemoryError) as exc:
        raise FormatError(f"{path}: cannot decode the image ({exc}); the file is truncated "
                          f"or corrupt: re-export or re-download it") from None
    w, h = upright.size
    stored_size = (h, w) if orientation in (5, 6, 7, 8) else (w, h)
    if deep:
        arr = _decode_deep(path, data, np.asarray(upright), orientation)
        if arr is not None:
            return arr, "bgr", exif, stored_size
    return upright, "pil", exif, stored_size


def _read_exif(path, im):
    """(orientation, summary) of an opened image; a broken EXIF block is ignored."""
    try:
        exif_obj = im.getexif()
        o = _num(exif_obj.get(_ORIENTATION))
        return (int(o) if o is not None and o == int(o) else 1), _exif_summary(exif_obj)
    except (OSError, SyntaxError, EOFError, MemoryError):
        raise  # the pixel data itself is broken: report it as such
    except Exception as exc:  # noqa: BLE001 - a broken EXIF block must not stop the photo
        log.warning("%s: ignoring unreadable EXIF (%s)", path, exc)
        return 1, {}


def _rawmode(im):
    try:
        args = im.tile[0].args
    except (IndexError, AttributeError):
        return ""
    if isinstance(args, tuple):
        args = args[0] if args else ""
    return args if isinstance(args, str) else ""


def _orient(arr, orientation):
    """Apply EXIF ``orientation`` (1..8) to an (H, W, ...) array, like ``exif_transpose``."""
    if orientation == 2:
        return arr[:, ::-1]
    if orientation == 3:
        return arr[::-1, ::-1]
    if orientation == 4:
        return arr[::-1]
    if orientation == 5:
        return np.swapaxes(arr, 0, 1)
    if orientation == 6:
        return np.swapaxes(arr, 0, 1)[:, ::-1]
    if orientation == 7:
        return np.swapaxes(arr, 0, 1)[::-1, ::-1]
    if orientation == 8:
        return np.swapaxes(arr, 0, 1)[::-1]
    return arr


def _decode_deep(path, data, ref8, orientation):
    """Full-depth decode of a 16-bit-per-channel RGB(A)/LA file with OpenCV.

    Pillow cuts these to 8 bits; OpenCV keeps 16.  Whether OpenCV applied the
    orientation itself differs between formats (it does for TIFF, not for
    PNG), so the result is matched against Pillow's upright 8-bit decode
    ``ref8``.
    """
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.dtype != np.uint16:
        log.warning("%s: could not decode at 16 bits; using 8 bits", path)
        return None
    if arr.ndim == 2:
        arr = arr[..., None]
    step = max(1, ref8.shape[0] // 64)  # 64 full rows are plenty to tell them apart
    ref = _colour3(ref8[::step])
    for cand in (arr, _orient(arr, orientation)):
        if cand.shape[:2] != ref8.shape[:2]:
            continue
        rgb8 = _colour3(_cv_channels_to_rgb(cand[::step] >> 8))
        if int(np.abs(rgb8 - ref).max(initial=0)) <= 1:
            return np.ascontiguousarray(cand)
    log.warning("%s: 16-bit decode disagrees with Pillow's; using 8 bits", path)
    return None


def _cv_channels_to_rgb(arr):
    """(H, W, C) OpenCV channel order (grey, grey+alpha, BGR, BGRA) to RGB order."""
    c = arr.shape[2]
    if c == 3:
        return arr[..., ::-1]
    if c == 4:
        return arr[..., [2, 1, 0, 3]]
    return arr


def _colour3(arr):
    """(H, W, 3) int32 colour channels of an (H, W[, C]) array, alpha dropped."""
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = arr[..., None]
    arr = arr[..., :1] if arr.shape[2] in (1, 2) else arr[..., :3]
    return np.broadcast_to(arr, arr.shape[:2] + (3,)).astype(np.int32)


def _decode_other(path, data, max_pixels):
    head = data[:32]
    if head[:4] in _TIFF_MAGIC:
        return _decode_tifffile(path, data, max_pixels)
    _not_an_image(path, head)


def _decode_tifffile(path, data, max_pixels):
    try:
        import tifffile
    except ImportError:
        raise DependencyNotInstalled(
            f"{path} is a TIFF that Pillow cannot read; pip install tifffile, or convert "
            f"it to a 16-bit TIFF or PNG") from None
    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tif:
            page = tif.pages[0]
            shape = page.shape
            axes = page.axes
            if axes not in ("YX", "YXS", "SYX"):
                raise InvalidInputError(f"{path}: TIFF with axes {axes!r} is not supported; "
                                        f"expected a single greyscale or RGB(A) image")
            h, w = (shape[1], shape[2]) if axes == "SYX" else (shape[0], shape[1])
            _check_size(path, (w, h), max_pixels)
            arr = page.asarray()
            tag = page.tags.get(274)
            orientation = int(tag.value) if tag is not None else 1
    except (InvalidInputError, FormatError):
        raise
    except Exception as exc:  # noqa: BLE001 - tifffile raises many kinds
        raise FormatError(f"{path}: cannot decode the TIFF ({exc}); the file is truncated "
                          f"or corrupt: re-export it") from None
    if axes == "SYX":
        arr = np.moveaxis(arr, 0, -1)
    exif = {"Orientation": orientation} if tag is not None else {}
    return np.ascontiguousarray(_orient(arr, orientation)), "rgb", exif, (w, h)


# --------------------------------------------------------------------------- conversion

def _to_float_rgb(path, pixels, kind):
    """Pixels of any supported mode to (H, W, 3) float32 in [0, 1]."""
    if kind == "pil":
        im = pixels
        mode = im.mode
        if mode == "1":
            im = im.convert("L")
        elif mode in ("P", "PA"):
            im = im.convert("RGBA" if mode == "PA" or im.has_transparency_data else "RGB")
        elif mode == "La":
            im = im.convert("LA")
        elif mode == "RGBa":
            im = im.convert("RGBA")
        elif mode in ("L", "RGB") and "transparency" in im.info:
            im = im.convert("RGBA")  # a PNG tRNS colour key
        elif mode in _MODES_RGB:
            im = im.convert("RGB")
        elif mode not in ("L", "LA", "RGB", "RGBA", "I", "F") and mode not in _MODES_16:
            raise InvalidInputError(f"{path} has pixel mode {mode!r}, which make3d cannot "
                                    f"convert; save it as 8- or 16-bit RGB or greyscale")
        arr = np.asarray(im)
        channels_rgb = True
    else:
        arr = pixels
        channels_rgb = kind == "rgb"
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3 or arr.shape[2] not in (1, 2, 3, 4):
        raise InvalidInputError(f"{path} has pixel array shape {arr.shape}; expected a "
                                f"greyscale or RGB(A) image")
    if not channels_rgb:
        arr = _cv_channels_to_rgb(arr)
        if arr.ndim == 2:
            arr = arr[..., None]
    val = _scale(path, np.ascontiguousarray(arr))  # strided views make numpy 10x slower
    c = val.shape[2]
    if c in (2, 4):
        alpha = val[..., -1:]
        val = val[..., :-1] * alpha + (1.0 - alpha)
    if val.shape[2] == 1:
        val = np.repeat(val, 3, axis=2)
    return np.ascontiguousarray(val, dtype=np.float32)


def _scale(path, arr):
    """Integer or float samples to float32 in [0, 1]."""
    dt = arr.dtype
    if dt == np.bool_:
        return arr.astype(np.float32)
    if dt == np.uint8:
        return np.true_divide(arr, np.float32(255), dtype=np.float32)
    if dt == np.uint16 or dt == np.dtype(">u2"):
        colour = arr[..., :-1] if arr.ndim == 3 and arr.shape[2] in (2, 4) else arr  # not alpha
        if colour.size and int(colour.max()) <= 255:   # as make3d.core's uint16 inputs are told
            log.warning("%s is a 16-bit image but no value exceeds 255: 8-bit data saved as "
                        "16 bits reads as nearly black (values are 0..65535); re-save it as "
                        "an 8-bit image", path)
        return np.true_divide(arr, np.float32(65535), dtype=np.float32)
    if np.issubdtype(dt, np.integer):
        lo, hi = int(arr.min()), int(arr.max())
        if lo < 0 or hi > 65535:
            raise InvalidInputError(
                f"{path} holds {dt.itemsize * 8}-bit integers from {lo} to {hi}; make3d reads "
                f"integer images as 0..65535: convert it to an 8- or 16-bit image")
        return np.true_divide(arr, np.float32(65535), dtype=np.float32)
    if np.issubdtype(dt, np.floating):
        if not np.isfinite(arr).all():
            raise InvalidInputError(f"{path} is a floating-point image with NaN or infinite "
                                    f"values; replace them, or save as an 8- or 16-bit image")
        lo, hi = float(arr.min()), float(arr.max())
        if lo < -1e-3 or hi > 1.001:
            warnings.warn(f"{path} is a floating-point image with values from {lo:g} to "
                          f"{hi:g}; they are clipped to [0, 1]: rescale the image if that "
                          f"is wrong", UserWarning, stacklevel=4)
        return np.clip(arr, 0.0, 1.0).astype(np.float32)
    raise InvalidInputError(f"{path} has samples of type {dt}, which make3d cannot read; "
                            f"save it as an 8- or 16-bit image")


# --------------------------------------------------------------------------- focal length

def _num(value):
    """A positive finite float from an EXIF value, else None."""
    if isinstance(value, (tuple, list)):
        value = value[0] if len(value) == 1 else None
    try:
        v = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return v if math.isfinite(v) else None


def _text(value):
    if isinstance(value, bytes):
        value = value.decode("latin-1", "replace")
    if not isinstance(value, str):
        return None
    return value.replace("\x00", "").strip() or None


def _exif_summary(exif):
    """The tags read_image uses, as JSON-friendly values."""
    tags = {}
    try:
        tags.update(exif.items())
        tags.update(exif.get_ifd(IFD.Exif).items())
    except Exception as exc:  # noqa: BLE001 - broken EXIF sub-IFD
        log.debug("unreadable EXIF sub-IFD: %s", exc)
    out = {}
    for tag, name in ((_MAKE, "Make"), (_MODEL, "Model")):
        if (t := _text(tags.get(tag))) is not None:
            out[name] = t
    for tag, name in ((_ORIENTATION, "Orientation"), (_FP_UNIT, "FocalPlaneResolutionUnit"),
                      (_PIXEL_X, "PixelXDimension"), (_PIXEL_Y, "PixelYDimension")):
        v = _num(tags.get(tag))
        if v is not None and v == int(v):
            out[name] = int(v)
    for tag, name in ((_FOCAL_LENGTH, "FocalLength"), (_FOCAL_35MM, "FocalLengthIn35mmFilm"),
                      (_FP_XRES, "FocalPlaneXResolution"), (_FP_YRES, "FocalPlaneYResolution")):
        v = _num(tags.get(tag))
        if v is not None:
            out[name] = v
    return out


def _fov_long_deg(f_px, width, height):
    return math.degrees(2 * math.atan(0.5 * max(width, height) / f_px))


def _override(width, height, focal_px, fov_deg):
    """(intrinsics, source) of --focal-px / --fov-deg, checked against the photo's size."""
    if focal_px is not None:
        name, what = "--focal-px", f"{focal_px:g}"
        fov = _fov_long_deg(focal_px, width, height) if focal_px > 0 else float("nan")
    else:
        name, what, fov = "--fov-deg", f"{fov_deg:g}", fov_deg
    lo, hi = OVERRIDE_FOV_LIMITS_DEG
    if not lo <= fov <= hi:
        raise InvalidInputError(
            f"{name} {what} gives a {width}x{height} photo a field of view of {fov:.2f} deg "
            f"along its long side; it must be within {lo:g}..{hi:g} (photos have "
            f"{FOV_LIMITS_DEG[0]:g}..{FOV_LIMITS_DEG[1]:g})")
    f = 0.5 * max(width, height) / math.tan(math.radians(fov) / 2) if focal_px is None \
        else focal_px
    intr = CameraIntrinsics.from_focal(width, height, f)
    if not FOV_LIMITS_DEG[0] <= fov <= FOV_LIMITS_DEG[1]:
        name += f" (a field of view of {fov:.1f} deg, unusual for a photo)"
    return intr, name


def _choose_focal(width, height, stored_size, exif, focal_px, fov_deg):
    """(intrinsics, source) for the upright width x height image."""
    if focal_px is not None or fov_deg is not None:
        return _override(width, height, focal_px, fov_deg)
    rejected = []

    def plausible(name, f, what):
        if isinstance(f, str):          # a reason it cannot be used
            rejected.append(f"{name}={what}: {f}")
            return False
        if f is None or not f > 0:
            rejected.append(f"{name}={what}: not positive")
            return False
        fov = _fov_long_deg(f, width, height)
        if not FOV_LIMITS_DEG[0] <= fov <= FOV_LIMITS_DEG[1]:
            rejected.append(f"{name}={what}: field of view {fov:.1f} deg outside "
                            f"{FOV_LIMITS_DEG[0]:g}..{FOV_LIMITS_DEG[1]:g}")
            return False
        return True

    candidates = []
    f35 = exif.get("FocalLengthIn35mmFilm")
    if f35 is not None:
        f = f35 / FULL_FRAME_DIAGONAL_MM * math.hypot(width, height) if f35 > 0 else None
        candidates.append(("exif:FocalLengthIn35mmFilm", f, f"{f35:g}"))
    fmm = exif.get("FocalLength")
    if fmm is not None:
        f, what = _focal_from_plane(fmm, exif, stored_size)
        if f is not None or what is not None:
            candidates.append(("exif:FocalPlaneResolution", f, what))
    for name, f, what in candidates:
        if plausible(name, f, what):
            intr = CameraIntrinsics.from_focal(width, height, f)
            return intr, _with_rejected(name, rejected)
    if fmm is not None and exif.get("FocalPlaneXResolution") is None:
        rejected.append(f"exif:FocalLength={fmm:g} mm: no usable FocalLengthIn35mmFilm or "
                        f"FocalPlaneXResolution to convert it to pixels")
    intr = CameraIntrinsics.from_fov(width, height, DEFAULT_FOV_DEG, side="long")
    return intr, _with_rejected("default-fov", rejected)


def _with_rejected(name, rejected):
    if not rejected:
        return name
    return f"{name} (rejected " + "; ".join(rejected) + ")"


def _focal_from_plane(fmm, exif, stored_size):
    """(f_px, what) from FocalLength (mm) and FocalPlaneXResolution.

    ``f_px`` is None where a value is not positive, a reason string where the
    values cannot be used, and ``(None, None)`` means no sensor information
    (not a candidate at all).
    """
    xres = exif.get("FocalPlaneXResolution")
    if xres is None:
        return None, None  # no sensor information: not a candidate at all
    unit = exif.get("FocalPlaneResolutionUnit", 2)
    what = f"{fmm:g} mm at {xres:g} px/unit {unit}"
    if unit not in _UNIT_MM:
        return f"unknown FocalPlaneResolutionUnit {unit} (2 inch, 3 cm, 4 mm, 5 um)", what
    if not fmm > 0 or not xres > 0:
        return None, what
    px_per_mm = xres / _UNIT_MM[unit]
    f = fmm * px_per_mm
    # FocalPlaneXResolution refers to the image the camera wrote; if the file
    # was resized since, PixelX/YDimension (when they agree in aspect) tell by how much.
    px, py = exif.get("PixelXDimension"), exif.get("PixelYDimension")
    w, h = stored_size
    written = max(w, h)          # the long side of the image the resolution refers to
    if px and py:
        for a, b in ((px, py), (py, px)):
            if abs(w / a - h / b) <= 0.01 * (w / a):
                f *= w / a
                written = max(a, b)
                break
    sensor = written / px_per_mm
    lo, hi = SENSOR_LIMITS_MM
    if not lo <= sensor <= hi:
        return (f"a {sensor:.2f} mm sensor (long side) outside {lo:g}..{hi:g} mm; the photo "
                f"may have been resized since"), what
    return f, what


# resizing lives in core (the pipeline uses it); re-exported here for io users
from make3d.core.imageops import fit_size, resize_image  # noqa: E402,F401

# --------------------------------------------------------------------------- writing

def write_image(path, image, *, quality=95):
    """Write an RGB or greyscale image as PNG or JPEG (by extension), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        ``.png``, ``.jpg`` or ``.jpeg`` (any case).
    image : ndarray of shape (H, W) or (H, W, 3)
        float in [0, 1] (rounded to 8 bits; up to :data:`WRITE_SLACK` beyond
        it is clipped), bool (0 or 255), uint8, or uint16 (PNG only, written
        at 16 bits).  RGB order.
    quality : int, optional
        JPEG quality, 1..100.

    Raises
    ------
    InvalidInputError
        If the extension, shape or dtype is not one of the above, or a float
        image has NaN or values further outside [0, 1].
    FormatError
        If the file cannot be written.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.io.images import write_image
    >>> write_image("out.png", np.zeros((16, 16, 3), np.float32))   # doctest: +SKIP
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".png", ".jpg", ".jpeg"):
        raise InvalidInputError(f"cannot write {path}: expected a .png, .jpg or .jpeg file "
                                f"name, got {path.suffix!r}")
    from make3d.core._checks import check_number

    quality = check_number(quality, "quality (JPEG, 1..100)", low=1, integer=True)
    if quality > 100:
        raise InvalidInputError(f"quality (JPEG) must be 1..100, got {quality}")
    arr = _image_for_writing(image, allow16=ext == ".png")
    if arr.ndim == 3:
        arr = np.ascontiguousarray(arr[..., ::-1])
    if 0 in arr.shape[:2]:
        raise InvalidInputError(f"cannot write {path}: the image is empty ({arr.shape})")
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if ext != ".png" else []
    ok, buf = cv2.imencode(".png" if ext == ".png" else ".jpg", arr, params)
    if not ok:
        raise FormatError(f"cannot encode {path}")
    with atomic_write(path) as fh:
        fh.write(buf.tobytes())


#: How far outside [0, 1] a float image :func:`write_image` writes may go (then clipped):
#: a cubic resize of a photo overshoots by up to ~0.1.
WRITE_SLACK = 0.15


def _image_for_writing(image, allow16):
    arr = np.asarray(image)
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise InvalidInputError(f"image must be (H, W) or (H, W, 3), got {arr.shape=}")
    if arr.dtype == np.uint8:
        return arr
    if arr.dtype == np.uint16:
        if not allow16:
            raise InvalidInputError("JPEG holds 8 bits; write 16-bit images as .png, or "
                                    "pass floats in [0, 1]")
        return arr
    if arr.dtype == np.bool_:
        return arr.astype(np.uint8) * np.uint8(255)
    if np.issubdtype(arr.dtype, np.floating):
        # NaN, or 0..255 floats, would be written as black or white without a word; the
        # small overshoot of a cubic resize is clipped
        a = arr.astype(np.float32)
        lo, hi = (float(a.min()), float(a.max())) if a.size else (0.0, 0.0)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise InvalidInputError("image contains NaN or infinite values; replace them "
                                    "(e.g. np.nan_to_num) first")
        if lo < -WRITE_SLACK or hi > 1.0 + WRITE_SLACK:
            raise InvalidInputError(
                f"image is a float image with values in [{lo:.4g}, {hi:.4g}], but float "
                f"images must be in [0, 1]; divide 8-bit data by 255 (or pass it as uint8) "
                f"and rescale other data to [0, 1]")
        return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    raise InvalidInputError(f"image must be float in [0, 1], uint8 or uint16, got "
                            f"{arr.dtype=}")

