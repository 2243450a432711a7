"""Depth outputs: metric depth maps (.npy, 16-bit PNG), previews, plane files and JSON.

Depth follows ``docs/conventions.md``: ``(H, W)`` float32 z-depth in metres,
NaN where unknown.  Every writer goes through :mod:`make3d.io.atomic`, so a
failure part-way leaves no file behind.

The plane file (``.npz``, :func:`write_planes` / :func:`read_planes`) keeps
what is needed to rebuild a piecewise-planar model: the superpixel labels,
the plane parameters ``alpha`` (``range = 1 / (ray @ alpha)``), the
intrinsics, and any extra arrays, with a JSON ``meta`` entry naming the
format ``"make3d-planes"`` and its version :data:`PLANES_FORMAT_VERSION`.
"""

from dataclasses import dataclass, field
import json
import logging
import math
import os
from pathlib import Path
import re
import zipfile

import cv2
import numpy as np

import make3d
from make3d.core._checks import to_uint8
from make3d.core.camera import CameraIntrinsics, check_size
from make3d.errors import FormatError, InvalidInputError
from make3d.io._npy import load_error_reason, load_numpy
from make3d.io.atomic import atomic_write
from make3d.io.images import write_image

__all__ = ["write_depth_npy", "read_depth_npy", "write_depth_png", "read_depth_png",
           "colorize_depth", "fit_preview", "write_preview", "PLANES_FORMAT",
           "PLANES_FORMAT_VERSION", "Planes", "write_planes", "read_planes", "write_json",
           "json_line"]

log = logging.getLogger(__name__)

#: Format name stored in a plane file's metadata.
PLANES_FORMAT = "make3d-planes"
#: Version of the plane file this make3d writes and reads.
PLANES_FORMAT_VERSION = 1
#: Grey (RGB uint8) for unknown depth in colour-mapped images.
NAN_GREY = 128
_RESERVED = ("labels", "alpha", "meta")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


# --------------------------------------------------------------------------- depth maps

def _check_depth(depth, name="depth"):
    """(H, W) float32 copy of ``depth``; finite values must be positive."""
    arr = np.asarray(depth)
    if arr.ndim != 2 or not (np.issubdtype(arr.dtype, np.floating)
                             or np.issubdtype(arr.dtype, np.integer)):
        raise InvalidInputError(f"{name} must be an (H, W) array of metres, got "
                                f"shape {arr.shape} and dtype {arr.dtype}")
    with np.errstate(over="ignore"):
        big = np.isfinite(arr) & (np.abs(arr) > np.finfo(np.float32).max)
        arr = arr.astype(np.float32, copy=True)
    if big.any():
        raise InvalidInputError(f"{name} has {int(big.sum())} pixels beyond float32's range "
                                f"(over 3.4e38 m); set them to NaN")
    bad = np.isinf(arr) | (arr <= 0)
    if bad.any():
        raise InvalidInputError(
            f"{name} must be positive metres with NaN for unknown, got {int(bad.sum())} "
            f"pixels that are zero, negative or infinite; set them to NaN")
    return arr


def write_depth_npy(path, depth):
    """Write a depth map as a float32 ``.npy`` file (metres, NaN unknown), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written as given (no ``.npy`` is appended).
    depth : ndarray of shape (H, W)
        z-depth in metres, NaN where unknown.  Stored as float32.

    Raises
    ------
    InvalidInputError
        If ``depth`` is not (H, W) or has zero, negative or infinite values.
    FormatError
        If the file cannot be written.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.io.depthmaps import write_depth_npy
    >>> write_depth_npy("depth.npy", np.full((4, 5), 2.5))          # doctest: +SKIP
    """
    arr = _check_depth(depth)
    with atomic_write(path) as fh:
        np.save(fh, arr, allow_pickle=False)


def read_depth_npy(path):
    """Read a depth map written by :func:`write_depth_npy`.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.npy`` file.

    Returns
    -------
    depth : ndarray of shape (H, W), float32
        Metres, NaN unknown.

    Raises
    ------
    FormatError
        If the file is missing or not an (H, W) floating-point ``.npy`` array.
    """
    arr = load_numpy(path, ".npy depth map", "re-run the command that made it (make3d depth "
                     "writes NAME.depth.npy)")
    if not isinstance(arr, np.ndarray) or arr.ndim != 2 or arr.dtype.kind != "f":
        raise FormatError(f"{path} is not an (H, W) float depth map; write it with "
                          f"write_depth_npy")
    return arr.astype(np.float32, copy=False)


def write_depth_png(path, depth):
    """Write a depth map as a 16-bit greyscale PNG in millimetres, atomically.

    Depth is rounded to whole millimetres.  Unknown depth (NaN) is stored as
    0; depths beyond 65.535 m are clipped to 65535 (65.535 m), and depths
    below 0.5 mm are stored as 1 so they stay valid.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (PNG whatever the extension).
    depth : ndarray of shape (H, W)
        z-depth in metres, NaN where unknown.

    Raises
    ------
    InvalidInputError
        If ``depth`` is not (H, W) or has zero, negative or infinite values.
    FormatError
        If the file cannot be written.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.io.depthmaps import read_depth_png, write_depth_png
    >>> write_depth_png("depth.png", np.full((4, 5), 2.5))          # doctest: +SKIP
    >>> read_depth_png("depth.png")[0, 0]                           # doctest: +SKIP
    2.5
    """
    arr = _check_depth(depth)
    mm = np.empty(arr.shape, np.uint16)
    # blocks of rows, in float64 (exact millimetres), without whole-image temporaries
    step = max(1, (1 << 17) // max(arr.shape[1], 1))
    for r0 in range(0, arr.shape[0], step):
        v = arr[r0:r0 + step].astype(np.float64)
        v *= 1000.0
        np.rint(v, out=v)
        np.clip(v, 1, 65535, out=v)          # NaN stays NaN ...
        v[np.isnan(v)] = 0                   # ... and is stored as 0
        mm[r0:r0 + step] = v
    clipped = int(np.count_nonzero(arr > 65.535))
    if clipped:
        log.info("%s: %d depths beyond 65.535 m clipped to 65.535 m", path, clipped)
    ok, buf = cv2.imencode(".png", mm)
    if not ok:  # pragma: no cover - OpenCV always encodes uint16 PNG
        raise FormatError(f"cannot encode {path} as PNG")
    with atomic_write(path) as fh:
        fh.write(buf.tobytes())


def read_depth_png(path, scale=0.001):
    """Read a 16-bit depth PNG as metres.

    Parameters
    ----------
    path : str or os.PathLike
        A single-channel 16-bit PNG (as written by :func:`write_depth_png`).
    scale : float, optional
        Metres per stored unit (0.001: millimetres).

    Returns
    -------
    depth : ndarray of shape (H, W), float32
        Metres; stored 0 becomes NaN.

    Raises
    ------
    FormatError
        If the file is missing, unreadable or not a single-channel 16-bit image.
    InvalidInputError
        If ``scale`` is not positive.
    """
    if not (math.isfinite(scale) and scale > 0):
        raise InvalidInputError(f"scale must be positive metres per unit, got {scale}")
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file; check the path") from None
    except OSError as exc:
        raise FormatError(f"cannot read {path}: {exc.strerror or exc}") from None
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if arr is None:
        raise FormatError(f"{path} is not a readable PNG depth map; write it with "
                          f"write_depth_png")
    if arr.ndim != 2 or arr.dtype != np.uint16:
        shape = "x".join(map(str, arr.shape))
        raise FormatError(f"{path} is a {shape} {arr.dtype} image; a depth PNG must be "
                          f"single-channel 16-bit (write it with write_depth_png)")
    depth = (arr.astype(np.float64) * scale).astype(np.float32)
    depth[arr == 0] = np.nan
    return depth


# --------------------------------------------------------------------------- colour maps

def _limits(depth, vmin, vmax):
    """(vmin, vmax) in metres: given, or the 2nd and 98th percentiles of valid depth."""
    for name, v in (("vmin", vmin), ("vmax", vmax)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InvalidInputError(f"{name} must be positive metres, got {v}")
    if vmin is not None and vmax is not None and not vmin < vmax:
        raise InvalidInputError(f"vmin must be below vmax, got vmin={vmin}, vmax={vmax}")
    if vmin is None or vmax is None:
        v = depth[np.isfinite(depth) & (depth > 0)]
        if v.size > 1_000_000:  # percentiles of a strided sample are as good and 10x faster
            v = v[:: v.size // 1_000_000]
        if v.size:
            lo, hi = (float(x) for x in np.percentile(v, [2.0, 98.0]))
        else:
            lo, hi = 1.0, 10.0
        vmin = lo if vmin is None else vmin
        vmax = hi if vmax is None else vmax
        if not vmax > vmin:  # a flat map, or a given limit on the wrong side
            if vmin == lo:
                vmin = vmax / 1.1
            else:
                vmax = vmin * 1.1
    return float(vmin), float(vmax)


def _level(depth, vmin, vmax):
    """Colour-map level in [0, 1] per depth, linear in inverse depth; 1 is near."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (np.float32(1.0) / depth - np.float32(1.0 / vmax)) / np.float32(1.0 / vmin
                                                                            - 1.0 / vmax)
    return np.clip(t, 0.0, 1.0)


def _apply_map(level, valid):
    u8 = np.zeros(level.shape, np.uint8)
    u8[valid] = (level[valid] * 255.0 + 0.5).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_INFERNO)[..., ::-1]
    rgb = np.ascontiguousarray(rgb)
    rgb[~valid] = NAN_GREY
    return rgb


def colorize_depth(depth, *, vmin=None, vmax=None):
    """Colour-map a depth map: inferno over inverse depth, near bright, unknown grey.

    Parameters
    ----------
    depth : ndarray of shape (H, W)
        Metres; NaN (and non-positive values) are unknown.
    vmin, vmax : float, optional
        Depths in metres drawn brightest and darkest.  Default: the 2nd and
        98th percentiles of the valid depths; depths beyond are clipped.

    Returns
    -------
    rgb : ndarray of shape (H, W, 3), uint8
        RGB; unknown depth is grey (128, 128, 128).

    Raises
    ------
    InvalidInputError
        If ``depth`` is not (H, W) or the limits are not positive with
        ``vmin < vmax``.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.io.depthmaps import colorize_depth
    >>> d = np.array([[1.0, 2.0], [4.0, np.nan]])
    >>> rgb = colorize_depth(d, vmin=1.0, vmax=4.0)
    >>> rgb.shape, rgb.dtype, rgb[1, 1].tolist()
    ((2, 2, 3), dtype('uint8'), [128, 128, 128])
    >>> int(rgb[0, 0].sum()) > int(rgb[1, 0].sum())     # near is brighter
    True
    """
    d = np.asarray(depth)
    if d.ndim != 2:
        raise InvalidInputError(f"depth must be (H, W), got {d.shape=}")
    d = d.astype(np.float32)
    vmin, vmax = _limits(d, vmin, vmax)
    valid = np.isfinite(d) & (d > 0)
    return _apply_map(_level(d, vmin, vmax), valid)


def _to_u8_rgb(image):
    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise InvalidInputError(f"image must be (H, W, 3) RGB, got {arr.shape=}")
    return to_uint8(arr, "image")


def _nice_ticks(vmin, vmax):
    """1-2-5 values (metres) strictly inside (vmin, vmax)."""
    lo = math.floor(math.log10(vmin)) - 1
    hi = math.ceil(math.log10(vmax)) + 1
    vals = [m * 10.0 ** e for e in range(lo, hi + 1) for m in (1, 2, 5)]
    return [v for v in vals if vmin < v < vmax]


def _colour_bar(height, vmin, vmax):
    """A white panel with a vertical colour bar (far at the top) and metre labels."""
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = float(np.clip(height / 700.0, 0.35, 2.0))
    thick = max(1, int(round(scale * 1.5)))
    (tw, th), base = cv2.getTextSize("00.0 m", font, scale, thick)
    bar_w = max(8, int(round(height / 40)))
    margin = max(4, th)
    panel_w = margin + bar_w + margin // 2 + tw + margin
    panel = np.full((height, panel_w, 3), 255, np.uint8)
    top, bottom = margin, height - margin
    if bottom - top < 8:
        return panel
    rows = np.linspace(vmax, vmin, bottom - top)  # metres, far at the top
    level = _level(rows.astype(np.float32), vmin, vmax)
    strip = _apply_map(level[:, None], np.ones((rows.size, 1), bool))
    panel[top:bottom, margin:margin + bar_w] = strip
    x_text = margin + bar_w + margin // 2

    def row_of(v):
        return top + float(_level(np.float32(v), vmin, vmax) * (bottom - top - 1))

    labels = [(vmax, f"{vmax:.3g} m"), (vmin, f"{vmin:.3g} m")]
    taken = [row_of(vmax), row_of(vmin)]
    for v in _nice_ticks(vmin, vmax):
        r = row_of(v)
        if all(abs(r - t) >= 1.6 * (th + base) for t in taken):
            labels.append((v, f"{v:g} m"))
            taken.append(r)
    for v, text in labels:
        r = int(round(row_of(v)))
        cv2.line(panel, (margin + bar_w, r), (x_text - 1, r), (0, 0, 0), thick)
        y = int(np.clip(r + th // 2, th, height - base - 1))
        cv2.putText(panel, text, (x_text, y), font, scale, (0, 0, 0), thick, cv2.LINE_AA)
    return panel


def fit_preview(image, depth, max_long=1200, max_short=900):
    """The photo and its depth shrunk to at most ``max_long`` x ``max_short`` for a preview.

    The preview shows them side by side, so it is twice as wide.  The depth
    is resized by nearest neighbour (no new depths at edges).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
    depth : ndarray of shape (H, W)
    max_long, max_short : int

    Returns
    -------
    image, depth : ndarray
        Unchanged if already small enough.
    """
    from make3d.core.imageops import fit_size
    from make3d.core.model import MIN_WORK_SIDE

    H, W = depth.shape
    # a strip photo keeps 16 rows, so the preview can still be read back as a photo
    w, h = fit_size(W, H, max_long, max_short, min_short=MIN_WORK_SIDE)
    if (w, h) == (W, H):
        return image, depth
    return (cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA),
            cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST))


def write_preview(path, image, depth, *, vmin=None, vmax=None):
    """Write the photo and its colour-mapped depth side by side, with a colour bar, as PNG.

    The depth map is colour-mapped as in :func:`colorize_depth` and resized
    to the photo; the colour bar on the right is labelled in metres.  The
    output is a little over twice the photo's width: pass the working copy
    (about 1200 x 900) rather than a 12 MP original to keep it quick.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.png`` file.
    image : ndarray of shape (H, W, 3)
        The photo, RGB: uint8, uint16 or float in [0, 1].
    depth : ndarray of shape (h, w)
        Metres, NaN unknown; any resolution with the photo's field of view.
    vmin, vmax : float, optional
        Colour-map limits in metres, as in :func:`colorize_depth`.

    Raises
    ------
    InvalidInputError
        For wrong shapes, dtypes or limits, a float photo with values outside
        [0, 1], or a path not ending in ``.png``.
    FormatError
        If the file cannot be written.
    """
    if Path(path).suffix.lower() != ".png":
        raise InvalidInputError(f"the preview is a PNG: give a .png file name, got {path}")
    photo = _to_u8_rgb(image)
    d = np.asarray(depth)
    if d.ndim != 2:
        raise InvalidInputError(f"depth must be (h, w), got {d.shape=}")
    d = d.astype(np.float32)
    vmin, vmax = _limits(d, vmin, vmax)
    valid = np.isfinite(d) & (d > 0)
    colour = _apply_map(_level(d, vmin, vmax), valid)
    H, W = photo.shape[:2]
    if colour.shape[:2] != (H, W):
        shrink = colour.shape[0] >= H and colour.shape[1] >= W
        colour = cv2.resize(colour, (W, H),
                            interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    gap = np.full((H, max(2, W // 200), 3), 255, np.uint8)
    out = np.concatenate([photo, gap, colour, _colour_bar(H, vmin, vmax)], axis=1)
    write_image(path, out)


# --------------------------------------------------------------------------- planes

@dataclass(frozen=True, eq=False)
class Planes:
    """A piecewise-planar depth model read by :func:`read_planes`.

    Attributes
    ----------
    labels : ndarray of shape (H, W), int32
        Superpixel (plane) index per pixel, ``0..K-1``; -1 means no plane.
    alpha : ndarray of shape (K, 3), float64
        Plane parameters, ``range = 1 / (ray @ alpha[k])`` along unit rays.
    intrinsics : CameraIntrinsics
    image_shape : tuple of int
        Shape of the photo the model was made from.
    meta : dict
        The JSON metadata (format, version, make3d_version, intrinsics, ...).
    extra : dict of str to ndarray
        Every other array in the file; also readable as attributes
        (``planes.sky_mask``).
    """

    labels: np.ndarray
    alpha: np.ndarray
    intrinsics: CameraIntrinsics
    image_shape: tuple
    meta: dict
    extra: dict = field(default_factory=dict)

    def __getattr__(self, name):
        if name.startswith("__") or name == "extra":
            raise AttributeError(name)
        try:
            return self.extra[name]
        except KeyError:
            raise AttributeError(f"Planes has no field or extra array {name!r}") from None


def write_planes(path, *, labels, alpha, intrinsics, image_shape, extra=None, source=None,
                 depth_range=None):
    """Write a piecewise-planar model to a compressed ``.npz``, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written as given (no ``.npz`` is appended).
    labels : ndarray of shape (H, W), integer
        Plane index per pixel, ``-1..K-1``; stored as int32.
    alpha : ndarray of shape (K, 3)
        Finite plane parameters; stored as float64.
    intrinsics : CameraIntrinsics
        Camera of the label grid (``width`` x ``height`` = the labels' W x H:
        a :class:`~make3d.core.depth.DepthResult`'s ``work_intrinsics``).
    image_shape : tuple of int
        Shape of the photo, e.g. ``(H, W, 3)``: two or three positive sizes,
        of the labels' aspect ratio.
    extra : dict of str to array_like, optional
        More arrays (edges ``y_ij``, sample points, sky mask, ...), stored
        as they come under their names, which must be identifiers other
        than ``labels``, ``alpha`` and ``meta``.  Object arrays are refused
        (the file is read without pickle).
    source : str or Path, optional
        The photo the planes were estimated from, stored as ``meta["source"]``
        (absolute), so ``make3d mesh`` finds its texture without a recompute.
    depth_range : (float, float), optional
        ``(min_depth, max_depth)`` metres the planes are valid in, stored as
        ``meta["min_depth"]`` and ``meta["max_depth"]``: ``make3d mesh``
        treats planes beyond them as out of range (sky).  Without it, readers
        assume the model defaults.

    Raises
    ------
    InvalidInputError
        For wrong shapes, dtypes, label values or extra names.
    FormatError
        If the file cannot be written.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.io.depthmaps import read_planes, write_planes
    >>> k = CameraIntrinsics.from_fov(4, 3, 60.0)
    >>> write_planes("p.npz", labels=np.zeros((3, 4), np.int32),
    ...              alpha=np.array([[0.0, 0.0, 0.5]]), intrinsics=k,
    ...              image_shape=(3, 4, 3))                          # doctest: +SKIP
    >>> read_planes("p.npz").alpha                                   # doctest: +SKIP
    array([[0. , 0. , 0.5]])
    """
    lab = np.asarray(labels)
    if lab.ndim != 2 or not np.issubdtype(lab.dtype, np.integer):
        raise InvalidInputError(f"labels must be an (H, W) integer array, got shape "
                                f"{lab.shape} and dtype {lab.dtype}")
    a = np.asarray(alpha)
    if a.ndim != 2 or a.shape[1] != 3 or not np.issubdtype(a.dtype, np.number):
        raise InvalidInputError(f"alpha must be (K, 3), got {a.shape=}")
    a = a.astype(np.float64, copy=True)
    if not np.isfinite(a).all():
        raise InvalidInputError("alpha must be finite; planes with no estimate need a "
                                "label of -1 instead")
    K = a.shape[0]
    if lab.size and (int(lab.min()) < -1 or int(lab.max()) >= K):
        raise InvalidInputError(f"labels must lie in -1..{K - 1} for {K} planes, got "
                                f"{int(lab.min())}..{int(lab.max())}")
    if not isinstance(intrinsics, CameraIntrinsics):
        raise InvalidInputError(f"intrinsics must be a CameraIntrinsics, got "
                                f"{type(intrinsics).__name__}")
    check_size(intrinsics, lab.shape, fix="pass the intrinsics of the label grid "
                                         "(DepthResult.work_intrinsics)")
    try:
        shape = [int(s) for s in image_shape]
    except (TypeError, ValueError):
        raise InvalidInputError(f"image_shape must be a tuple of ints, got "
                                f"{image_shape!r}") from None
    if len(shape) not in (2, 3) or min(shape) < 1:
        raise InvalidInputError(f"image_shape must be (H, W) or (H, W, C) of positive sizes, "
                                f"got {tuple(image_shape)!r}")
    arrays = {}
    for name, value in (extra or {}).items():
        if not isinstance(name, str) or not _NAME.match(name) or name in _RESERVED:
            raise InvalidInputError(f"extra array names must be identifiers other than "
                                    f"{', '.join(_RESERVED)}, got {name!r}")
        arr = np.asarray(value)
        if arr.dtype.hasobject:
            raise InvalidInputError(f"extra[{name!r}] is an object array; plane files hold "
                                    f"numeric, bool or string arrays only")
        arrays[name] = arr
    meta = {"format": PLANES_FORMAT, "version": PLANES_FORMAT_VERSION,
            "make3d_version": make3d.__version__, "intrinsics": intrinsics.to_dict(),
            "image_shape": shape, "labels_shape": list(lab.shape), "num_planes": K,
            "extra": sorted(arrays)}
    if source is not None:
        meta["source"] = os.path.abspath(os.fspath(source))
    if depth_range is not None:
        try:
            near, far = (float(v) for v in depth_range)
        except (TypeError, ValueError):
            raise InvalidInputError(f"depth_range must be (min, max) metres, got "
                                    f"{depth_range!r}") from None
        if not (0 <= near < far < math.inf):
            raise InvalidInputError(f"depth_range must have 0 <= min < max < inf, got "
                                    f"({near}, {far})")
        meta["min_depth"], meta["max_depth"] = near, far
    with atomic_write(path) as fh:
        np.savez_compressed(fh, labels=lab.astype(np.int32), alpha=a,
                            meta=np.array(json.dumps(meta)), **arrays)


def read_planes(path):
    """Read a plane file written by :func:`write_planes`.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Planes

    Raises
    ------
    FormatError
        If the file is missing, not a plane file, or of another format
        version (the message says which version it is and which this make3d
        reads).
    """
    reads = f"this make3d ({make3d.__version__}) reads {PLANES_FORMAT} version " \
            f"{PLANES_FORMAT_VERSION}"
    remake = "make it with `make3d depth` or `make3d stereo`"
    z = load_numpy(path, f"{PLANES_FORMAT} file", remake)
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise FormatError(f"{path} is a single .npy array, not a {PLANES_FORMAT} .npz "
                          f"file; {remake}")
    try:
        with z:
            files = set(z.files)
            if "meta" not in files:
                raise FormatError(f"{path} is not a {PLANES_FORMAT} file (no 'meta' entry); "
                                  f"{remake}")
            meta = json.loads(str(z["meta"]))
            _check_planes_meta(path, meta, reads)
            missing = {"labels", "alpha"} - files
            if missing:
                raise FormatError(f"{path} lacks {', '.join(sorted(missing))}; the file is "
                                  f"damaged: re-create it")
            labels = z["labels"]
            alpha = z["alpha"]
            extra = {k: z[k] for k in sorted(files - set(_RESERVED))}
    except FormatError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise FormatError(f"{path} is not a valid {PLANES_FORMAT} file "
                          f"({load_error_reason(path, exc)}); {remake}") from None
    try:
        intr = CameraIntrinsics(**meta["intrinsics"])
        image_shape = tuple(int(s) for s in meta["image_shape"])
        if len(image_shape) < 2 or min(image_shape[:2]) < 1:
            raise ValueError(f"image_shape {list(image_shape)} is not a photo's size")
        for key in ("min_depth", "max_depth"):   # optional; make3d mesh reads them
            if key in meta and not (isinstance(meta[key], (int, float))
                                    and not isinstance(meta[key], bool)
                                    and math.isfinite(meta[key]) and meta[key] >= 0):
                raise ValueError(f"{key} {meta[key]!r} is not a depth in metres")
        if float(meta.get("min_depth", 0.0)) >= float(meta.get("max_depth", math.inf)):
            raise ValueError(f"min_depth {meta.get('min_depth', 0.0)} is not below "
                             f"max_depth {meta.get('max_depth')}")
    except (KeyError, TypeError, ValueError, InvalidInputError) as exc:
        raise FormatError(f"{path} has damaged metadata ({exc}); re-create it") from None
    return Planes(labels=labels, alpha=alpha, intrinsics=intr, image_shape=image_shape,
                  meta=meta, extra=extra)


def _check_planes_meta(path, meta, reads):
    if not isinstance(meta, dict) or meta.get("format") != PLANES_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise FormatError(f"{path} is not a {PLANES_FORMAT} file (format {got!r}); {reads}")
    version = meta.get("version")
    if version != PLANES_FORMAT_VERSION:
        fix = ("upgrade make3d" if isinstance(version, int) and version > PLANES_FORMAT_VERSION
               else "re-create the file with this make3d")
        raise FormatError(f"{path} is {PLANES_FORMAT} version {version!r}; {reads}: {fix}")


# --------------------------------------------------------------------------- JSON

def _jsonable(obj):
    """Plain JSON types from numpy scalars/arrays, paths and objects with to_dict()."""
    if obj is None or isinstance(obj, (bool, str, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if isinstance(k, np.generic):
                k = k.item()
            if not isinstance(k, (str, int, float, bool)):
                raise InvalidInputError(f"JSON keys must be strings or numbers, got {k!r}")
            out[k] = _jsonable(v)
        return out
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if callable(getattr(obj, "to_dict", None)):
        return _jsonable(obj.to_dict())
    raise InvalidInputError(f"cannot write a {type(obj).__name__} to JSON; convert it to "
                            f"dicts, lists, numbers and strings first")


def json_line(obj):
    """``obj`` as one line of strict JSON (for ``--json`` output on stdout).

    The same conversions as :func:`write_json`: numpy values become numbers
    and lists, and NaN or infinite floats become ``null`` (``NaN`` is not JSON).

    Parameters
    ----------
    obj : dict, list or other JSON-able value

    Returns
    -------
    str
        Without a trailing newline.

    Raises
    ------
    InvalidInputError
        If ``obj`` holds something that has no JSON form.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.io.depthmaps import json_line
    >>> json_line({"rel": float("nan"), "n": np.int64(3)})
    '{"rel": null, "n": 3}'
    """
    line = json.dumps(_jsonable(obj), allow_nan=False, ensure_ascii=False)
    try:
        line.encode("utf-8")
    except UnicodeEncodeError:
        # a file name that is not UTF-8 (its bytes kept as lone surrogates by Python) would
        # put bytes that are not UTF-8 on stdout: escape it instead, still valid JSON
        line = json.dumps(_jsonable(obj), allow_nan=False, ensure_ascii=True)
    return line


def write_json(path, obj, *, indent=2):
    """Write ``obj`` as UTF-8 JSON, atomically.

    numpy scalars and arrays become numbers and lists, paths become strings,
    objects with a ``to_dict()`` method (e.g. ``CameraIntrinsics``) become
    dicts, and NaN or infinite floats become ``null``.

    Parameters
    ----------
    path : str or os.PathLike
    obj : dict, list or other JSON-able value
    indent : int, optional

    Raises
    ------
    InvalidInputError
        If ``obj`` holds something that has no JSON form.
    FormatError
        If the file cannot be written.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.io.depthmaps import write_json
    >>> write_json("summary.json", {"median_depth_m": np.float32(3.5)})  # doctest: +SKIP
    """
    text = json.dumps(_jsonable(obj), indent=indent, allow_nan=False, ensure_ascii=False)
    with atomic_write(path) as fh:
        fh.write((text + "\n").encode("utf-8"))

