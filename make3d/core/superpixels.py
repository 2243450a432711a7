"""Superpixels for the plane MRF: Felzenszwalb-Huttenlocher segmentation and the superpixel graph.

Make3D (Saxena et al. 2009, §2.3 and §2.9.2) over-segments a photo into
superpixels with Felzenszwalb and Huttenlocher's graph segmentation [1]_ at
three scales (fine, medium, coarse; :func:`segment_superpixels`), plus 14
coarser "boundary" segmentations, 2 scales x 7 image properties, whose
agreement across a superpixel boundary is a feature of that boundary
(:func:`boundary_segmentations`).  :func:`build_graph` turns a label map into
the adjacency structure of the MRF and :func:`sample_points` picks the pixels
at which the data term is evaluated.

:func:`felzenszwalb` has the semantics of :func:`skimage.segmentation.felzenszwalb`
(8-connected grid, Euclidean distance over channels after per-channel Gaussian
smoothing, a ``min_size`` merge pass, ``scale`` in the units of a 0..255
image) but runs a compiled kernel (:mod:`make3d.core._felzenszwalb`) and
shares the smoothing, the edge weights and the edge sort between all scales of
one image (:func:`felzenszwalb_multi`).  Labels are numbered in raster order
of first appearance.

References
----------
.. [1] P. F. Felzenszwalb and D. P. Huttenlocher, "Efficient graph-based image
   segmentation", International Journal of Computer Vision 59(2), 2004.
"""

from dataclasses import dataclass
import logging
import numbers

import cv2
import numpy as np

from make3d.core._checks import check_image_values, check_shape, warn_if_8bit_in_16
from make3d.errors import InvalidInputError, import_kernels

_fh = import_kernels("_felzenszwalb")

log = logging.getLogger(__name__)

__all__ = [
    "PROPERTY_NAMES",
    "SuperpixelGraph",
    "boundary_properties",
    "boundary_segmentations",
    "build_graph",
    "felzenszwalb",
    "felzenszwalb_multi",
    "relabel",
    "sample_points",
    "segment_superpixels",
]

#: Names of the 7 image properties of :func:`boundary_properties`, in order.
PROPERTY_NAMES = ("luma", "chroma_b", "chroma_r", "rgb", "texture", "edge", "oriented_edge")

#: Mean edge cost below which a boundary property counts as flat (property
#: units; the built-in properties are in [0, 1] intensity units, so this is
#: half a grey level of a 0..255 image).
_FLAT_COST = 0.5 / 255.0

_LUTS = {}


# --------------------------------------------------------------------------- helpers


def _lut(dtype):
    """float32 lookup table ``v -> v / max`` for uint8 and uint16 (exact rounding)."""
    if dtype not in _LUTS:
        top = np.iinfo(dtype).max
        _LUTS[dtype] = (np.arange(top + 1, dtype=np.float64) / top).astype(np.float32)
    return _LUTS[dtype]


def _as_float_hwc(image, name="image"):
    """``image`` as a C-contiguous (H, W, C) float32 array; unsigned ints map to [0, 1].

    Floats are used as they are (cast to float32), booleans become 0/1 and
    unsigned integers are divided by their dtype's maximum, which is what
    ``skimage.util.img_as_float`` does.  The input is never modified.
    """
    arr = np.asarray(image)
    if arr.ndim not in (2, 3):
        raise InvalidInputError(
            f"{name} must have shape (H, W) or (H, W, C), got {arr.shape}; "
            f"pass one image, channels last")
    if arr.shape[0] < 1 or arr.shape[1] < 1 or (arr.ndim == 3 and arr.shape[2] < 1):
        raise InvalidInputError(f"{name} must not be empty, got shape {arr.shape}")
    kind = arr.dtype.kind
    if kind == "b":
        out = arr.astype(np.float32)
    elif kind == "u":
        if arr.dtype.itemsize <= 2:
            out = _lut(arr.dtype.type)[arr]
        else:
            out = (arr.astype(np.float64) / np.iinfo(arr.dtype).max).astype(np.float32)
    elif kind == "f":
        if not np.isfinite(arr).all():
            raise InvalidInputError(
                f"{name} must be finite, got NaN or inf values; "
                f"fill them first, e.g. with np.nan_to_num")
        if arr.dtype.itemsize > 4 and arr.size and np.abs(arr).max() > np.finfo(np.float32).max:
            raise InvalidInputError(
                f"{name} must be within float32 range, got |values| up to {np.abs(arr).max():g}; "
                f"rescale it to [0, 1]")
        out = arr.astype(np.float32)
    else:
        raise InvalidInputError(
            f"{name} must be float, unsigned integer or bool, got dtype {arr.dtype}; "
            f"convert it, e.g. image.astype(np.float32) / 255 for 0..255 values")
    if out.ndim == 2:
        out = out[:, :, None]
    if out.shape[0] * out.shape[1] > _fh.MAX_PIXELS:
        raise InvalidInputError(
            f"{name} has {out.shape[0] * out.shape[1]} pixels, more than the "
            f"{_fh.MAX_PIXELS} supported; resize it first")
    return np.ascontiguousarray(out)


def _check_nonneg(value, name):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a number, got {value!r}") from None
    if not (np.isfinite(value) and value >= 0):
        raise InvalidInputError(f"{name} must be finite and >= 0, got {value}")
    return value


def _check_int(value, name, minimum):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise InvalidInputError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise InvalidInputError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _min_sizes(min_size, n):
    """``min_size`` (one int or one per scale) as an (n,) int64 array."""
    if isinstance(min_size, numbers.Integral) and not isinstance(min_size, (bool, np.bool_)):
        return np.full(n, _check_int(min_size, "min_size", 0), np.int64)
    sizes = list(np.atleast_1d(np.asarray(min_size, dtype=object)))
    if len(sizes) != n:
        raise InvalidInputError(
            f"min_size must be one int or one per scale ({n}), got {len(sizes)} values")
    return np.array([_check_int(m, "min_size", 0) for m in sizes], np.int64)


def _smooth(img, sigma):
    """Per-channel Gaussian of standard deviation ``sigma`` pixels, reflected borders.

    Matches ``scipy.ndimage.gaussian_filter(mode="reflect", truncate=4.0)``,
    which scikit-image's Felzenszwalb uses.
    """
    radius = int(4.0 * sigma + 0.5)
    if sigma <= 0 or radius == 0:
        return img
    ks = 2 * radius + 1
    parts = []
    for c0 in range(0, img.shape[2], 512):  # OpenCV handles at most 512 channels
        part = cv2.GaussianBlur(img[:, :, c0:c0 + 512], (ks, ks), sigmaX=sigma, sigmaY=sigma,
                                borderType=cv2.BORDER_REFLECT)
        parts.append(part.reshape(img.shape[0], img.shape[1], -1))
    out = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=2)
    return np.ascontiguousarray(out, dtype=np.float32)


def _sorted_edges(img, sigma):
    """Smooth, weight and sort the edges of a (H, W, C) float32 image once.

    Returns
    -------
    keys : ndarray of shape (E,), uint64
        Sorted packed edges (see :mod:`make3d.core._felzenszwalb`).
    mean_cost : float
        Mean edge weight, in the image's units.
    """
    keys, mean_cost = _fh.edge_keys(_smooth(img, sigma))
    keys.sort()
    return keys, mean_cost


def _merge(keys, shape, thresholds, min_sizes):
    """Run the merging kernel; returns a list of (H, W) int32 label maps."""
    H, W = shape
    labels, _ = _fh.segment_sorted(keys, H * W, W, np.asarray(thresholds, np.float64),
                                   np.asarray(min_sizes, np.int64))
    return [labels[s].reshape(H, W) for s in range(labels.shape[0])]


# --------------------------------------------------------------------------- segmentation


def felzenszwalb(image, scale=100.0, sigma=0.5, min_size=100):
    """Felzenszwalb-Huttenlocher graph segmentation, as scikit-image defines it.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, C)
        Any number of channels.  Floats are used as they are (a [0, 1] image
        is the intended range), unsigned integers are divided by their dtype's
        maximum, booleans become 0/1.  Not modified.
    scale : float, optional
        The threshold ``k`` of [1]_ in the intensity units of a 0..255 image
        (``k / 255`` is applied to the [0, 1] image, as in scikit-image).
        Larger means fewer, larger segments.  Must be >= 0.
    sigma : float, optional
        Standard deviation in pixels of the Gaussian applied to each channel
        before the edge weights are computed (0 for none).
    min_size : int, optional
        Components smaller than this many pixels are merged into a neighbour
        in a final pass (cheapest edge first).

    Returns
    -------
    labels : ndarray of shape (H, W), int32
        Segment labels ``0..K-1`` in raster order of first appearance.

    Raises
    ------
    InvalidInputError
        For a wrongly shaped, empty, non-finite or signed-integer image, or
        out-of-range parameters.

    Notes
    -----
    Edges join 8-connected neighbours and weigh the Euclidean distance
    between the smoothed colour vectors.  They are processed in increasing
    weight, ties in raster order, so the result is deterministic.  The
    smoothing and the weights are computed in float32 (scikit-image uses
    float64), so near-ties may be ordered differently from scikit-image and
    segment counts can differ slightly.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.superpixels import felzenszwalb
    >>> img = np.zeros((20, 21)); img[:10, 10:] = 0.2; img[10:, :10] = 0.4
    >>> img[10:, 10:] = 0.6
    >>> int(felzenszwalb(img, scale=1.0, sigma=0, min_size=20).max()) + 1
    4
    """
    return felzenszwalb_multi(image, [scale], sigma=sigma, min_size=min_size)[0]


def felzenszwalb_multi(image, scales, sigma=0.5, min_size=100):
    """Felzenszwalb-Huttenlocher segmentation at several scales, sharing one edge sort.

    The smoothing, the edge weights and their sort do not depend on the
    scale, so they are computed once; only the merging pass (about half the
    cost of one :func:`felzenszwalb` call) runs per scale.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, C)
        As for :func:`felzenszwalb`.
    scales : sequence of float
        Thresholds ``k`` in the units of a 0..255 image, each >= 0.
    sigma : float, optional
        Gaussian standard deviation in pixels (0 for none).
    min_size : int or sequence of int, optional
        One minimum component size for all scales, or one per scale.

    Returns
    -------
    labels : list of ndarray of shape (H, W), int32
        One label map per scale, in the order of ``scales``, each ``0..K-1``
        in raster order of first appearance.

    Raises
    ------
    InvalidInputError
        As for :func:`felzenszwalb`, or if ``min_size`` has the wrong length.
    """
    img = _as_float_hwc(image)
    scales = np.atleast_1d(np.asarray(scales, dtype=np.float64))
    if scales.ndim != 1 or scales.size == 0:
        raise InvalidInputError(f"scales must be a non-empty sequence of numbers, got {scales!r}")
    for s in scales:
        _check_nonneg(s, "each scale")
    sigma = _check_nonneg(sigma, "sigma")
    sizes = _min_sizes(min_size, scales.size)
    keys, _ = _sorted_edges(img, sigma)
    return _merge(keys, img.shape[:2], scales / 255.0, sizes)


def segment_superpixels(image, *, scales=(0.8, 1.6, 5.0), k=40.0, sigma=0.5, min_size=30):
    """Make3D's three superpixel levels (fine, medium, coarse) of an RGB photo.

    Runs :func:`felzenszwalb_multi` with thresholds ``k * scales`` on the RGB
    values in 0..255 units, which is the colour space and the threshold ladder
    of the original Make3D code.  RGB rather than a perceptual space such as
    CIELAB: the ``k`` values keep their meaning from the original, no
    conversion is needed, and L* (a cube-root response) stretches the
    differences between dark colours, so sensor and JPEG noise in shadows
    would weigh more there than in the original.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        RGB, float in [0, 1] (or uint8/uint16, scaled to [0, 1]).
    scales : sequence of float, optional
        Multipliers of ``k``, one per level.
    k : float, optional
        Base threshold in 0..255 intensity units.
    sigma : float, optional
        Gaussian standard deviation in pixels.
    min_size : int or sequence of int, optional
        Minimum superpixel size in pixels (one for all levels, or one each).

    Returns
    -------
    labels : list of ndarray of shape (H, W), int32
        One label map per entry of ``scales`` (fine, medium, coarse by
        default), each ``0..K-1``.

    Raises
    ------
    InvalidInputError
        If the image is not (H, W, 3) or is a float image with values outside
        [0, 1] (or NaN), or a parameter is out of range.

    Notes
    -----
    The defaults are tuned for a 640 x 480 working copy: on
    ``skimage.data`` ``rocket()``, ``coffee()`` and ``astronaut()`` resized
    to 640 x 480 they give about 1250-1500 fine, 900-1150 medium and
    400-550 coarse superpixels; a textured outdoor photo gives more.  Make3D
    used ``k=100, min_size=100`` on 1200 x 900 images; at a working size of
    ``H x W`` pixels, ``min_size = 30 * H * W / (640 * 480)`` keeps the
    number of superpixels about the same.
    """
    image = check_image_values(check_shape(image, ("H", "W", 3), "image"), "image")
    warn_if_8bit_in_16(image)           # as estimate_depth warns of it
    k = _check_nonneg(k, "k")
    scales = np.atleast_1d(np.asarray(scales, dtype=np.float64))
    return felzenszwalb_multi(image, k * scales, sigma=sigma, min_size=min_size)


# --------------------------------------------------------------------------- boundary segmentations


def _box(img, size):
    return cv2.blur(img, (size, size), borderType=cv2.BORDER_REFLECT)


def _hwc(a):
    return a.reshape(a.shape[0], a.shape[1], -1)


def boundary_properties(image):
    """The 7 image properties whose segmentations give Make3D's boundary features.

    Make3D (§2.9.2) segments each image "for 7 different properties based on
    textures, color, and edges" without naming them; these are the 7 used
    here, all computed from the image alone, in [0, 1] intensity units:

    0. ``luma`` (H, W, 1): ``Y = 0.299 R + 0.587 G + 0.114 B`` (ITU-R BT.601).
    1. ``chroma_b`` (H, W, 1): ``Cb = 0.5 + 0.564 (B - Y)``.
    2. ``chroma_r`` (H, W, 1): ``Cr = 0.5 + 0.713 (R - Y)``.
    3. ``rgb`` (H, W, 3): the colour itself.
    4. ``texture`` (H, W, 8): Laws' texture energy: ``|Y * M|`` for the eight
       3x3 masks ``M = a b^T`` with ``a, b`` in ``L3 = [1, 2, 1] / 4``,
       ``E3 = [-1, 0, 1] / 2``, ``S3 = [-1, 2, -1] / 4`` except ``L3 L3^T``
       (the local average), each averaged over a 5x5 box.
    5. ``edge`` (H, W, 1): gradient magnitude of ``Y`` (3x3 Sobel, divided by
       8 so it is in intensity per pixel).
    6. ``oriented_edge`` (H, W, 6): oriented-edge energy,
       ``|cos(t) Gx + sin(t) Gy|`` for ``t = 0, 30, ..., 150`` degrees,
       averaged over a 5x5 box.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        RGB, float in [0, 1] (or unsigned integers, scaled to [0, 1]).

    Returns
    -------
    properties : list of 7 ndarray of shape (H, W, C), float32
        In the order of :data:`PROPERTY_NAMES`.

    Raises
    ------
    InvalidInputError
        If the image is not (H, W, 3), or is a float image with values
        outside [0, 1] (or NaN).
    """
    check_image_values(check_shape(image, ("H", "W", 3), "image"), "image")
    rgb = _as_float_hwc(image)
    r, g, b = rgb[:, :, 0], rgb[:, :, 1], rgb[:, :, 2]
    y = np.float32(0.299) * r + np.float32(0.587) * g + np.float32(0.114) * b
    cb = np.float32(0.5) + np.float32(0.564) * (b - y)
    cr = np.float32(0.5) + np.float32(0.713) * (r - y)
    l3 = np.array([1, 2, 1], np.float32) / 4
    e3 = np.array([-1, 0, 1], np.float32) / 2
    s3 = np.array([-1, 2, -1], np.float32) / 4
    texture = np.empty(y.shape + (8,), np.float32)
    masks = [(a, b) for a in (l3, e3, s3) for b in (l3, e3, s3)][1:]   # all but L3 L3^T
    for i, (a, bb) in enumerate(masks):
        resp = cv2.sepFilter2D(y, cv2.CV_32F, bb, a, borderType=cv2.BORDER_REFLECT)
        np.abs(resp, out=texture[:, :, i])
    texture = _box(texture, 5)
    gx = cv2.Sobel(y, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REFLECT) / 8
    gy = cv2.Sobel(y, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REFLECT) / 8
    edge = np.sqrt(gx * gx + gy * gy)
    angles = np.deg2rad(np.arange(0, 180, 30, dtype=np.float64))
    oriented = np.abs(gx[:, :, None] * np.cos(angles).astype(np.float32)
                      + gy[:, :, None] * np.sin(angles).astype(np.float32))
    oriented = _box(oriented, 5)
    props = [y, cb, cr, rgb, texture, edge, oriented]
    return [np.ascontiguousarray(_hwc(p), dtype=np.float32) for p in props]


def _resize_area(img, h, w):
    """INTER_AREA resize of (H, W, C) float32 to (h, w, C), channel-count safe."""
    if img.shape[:2] == (h, w):
        return img
    parts = [_hwc(cv2.resize(img[:, :, c0:c0 + 4], (w, h), interpolation=cv2.INTER_AREA))
             for c0 in range(0, img.shape[2], 4)]
    return np.ascontiguousarray(np.concatenate(parts, axis=2) if len(parts) > 1 else parts[0])


def _upsample_nearest(labels, H, W):
    """Nearest-neighbour upsampling of a label map; every label keeps at least one pixel."""
    h, w = labels.shape
    if (h, w) == (H, W):
        return labels
    rows = np.minimum(((np.arange(H) + 0.5) * (h / H)).astype(np.intp), h - 1)
    cols = np.minimum(((np.arange(W) + 0.5) * (w / W)).astype(np.intp), w - 1)
    return labels.take(cols, axis=1).take(rows, axis=0)


def boundary_segmentations(image, properties=None, *, scales=(4.0, 16.0), downsample=2,
                           sigma=0.5, min_size=100):
    """Make3D's 14 boundary segmentations: 7 image properties x 2 scales.

    Each property image is segmented with Felzenszwalb-Huttenlocher at two
    scales.  To make one pair of scales fit properties of any units and
    contrast, the thresholds are ``scale * mean_edge_cost``, where
    ``mean_edge_cost`` is the mean 8-neighbour distance of that smoothed
    property image (floored at ``0.5 / 255`` so that a flat property gives
    one segment rather than segmented noise).  The work runs at
    ``1 / downsample`` of the resolution (INTER_AREA), and the labels are
    upsampled back with nearest neighbour.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        RGB, float in [0, 1] (or unsigned integers, scaled to [0, 1]).
    properties : sequence of ndarray of shape (H, W) or (H, W, C), optional
        Property images to segment instead of :func:`boundary_properties`
        (which is computed at the reduced resolution when this is None).
        Any units (the thresholds follow each property's mean edge cost), but
        the flat-property floor of ``0.5 / 255`` assumes 1 is a strong contrast.
    scales : sequence of float, optional
        Thresholds in units of the mean edge cost.  The defaults give about
        300-500 and 130-220 segments per property on ``skimage.data``
        ``rocket()``, ``coffee()`` and ``astronaut()`` at 640 x 480: coarser
        than the fine superpixels, as boundary features need.
    downsample : float, optional
        Resolution reduction factor, >= 1 (1 for full resolution).
    sigma : float, optional
        Gaussian standard deviation in pixels of the reduced image.
    min_size : int, optional
        Minimum segment size in full-resolution pixels (divided by
        ``downsample ** 2`` for the reduced image).

    Returns
    -------
    labels : list of ndarray of shape (H, W), int32
        ``len(properties) * len(scales)`` label maps (14 by default), property
        major: ``labels[p * len(scales) + s]`` is property ``p`` at scale
        ``s``.  Each is ``0..K-1``.

    Raises
    ------
    InvalidInputError
        For a wrongly shaped image or property, a float image with values
        outside [0, 1] (or NaN), or out-of-range parameters.
    """
    check_image_values(check_shape(image, ("H", "W", 3), "image"), "image")
    H, W = np.shape(image)[:2]
    try:
        downsample = float(downsample)
    except (TypeError, ValueError):
        raise InvalidInputError(f"downsample must be a number >= 1, got {downsample!r}") from None
    if not (np.isfinite(downsample) and downsample >= 1):
        raise InvalidInputError(f"downsample must be a number >= 1, got {downsample}")
    scales = np.atleast_1d(np.asarray(scales, dtype=np.float64))
    if scales.ndim != 1 or scales.size == 0:
        raise InvalidInputError(f"scales must be a non-empty sequence of numbers, got {scales!r}")
    for s in scales:
        _check_nonneg(s, "each scale")
    sigma = _check_nonneg(sigma, "sigma")
    min_size = _check_int(min_size, "min_size", 0)
    h = max(1, int(round(H / downsample)))
    w = max(1, int(round(W / downsample)))
    small_min = int(round(min_size * (h * w) / (H * W)))
    if properties is None:
        props = boundary_properties(_resize_area(_as_float_hwc(image), h, w))
    else:
        props = []
        for i, p in enumerate(properties):
            arr = _as_float_hwc(p, name=f"properties[{i}]")
            if arr.shape[:2] != (H, W):
                raise InvalidInputError(
                    f"properties[{i}] must be {H}x{W} like the image, got {arr.shape[:2]}")
            props.append(_resize_area(arr, h, w))
    out = []
    for prop in props:
        keys, mean_cost = _sorted_edges(prop, sigma)
        thresholds = scales * max(mean_cost, _FLAT_COST)
        for lab in _merge(keys, (h, w), thresholds, np.full(scales.size, small_min)):
            out.append(_upsample_nearest(lab, H, W))
    return out


# --------------------------------------------------------------------------- labels and graph


def relabel(labels):
    """Relabel an integer label map to sequential ``0..K-1``.

    Parameters
    ----------
    labels : ndarray of int, any shape
        Any integer labels (negative allowed).

    Returns
    -------
    labels : ndarray of the same shape, int32
        Label values replaced by their rank among the distinct values, so
        the order of the original values is kept.

    Raises
    ------
    InvalidInputError
        If ``labels`` does not have an integer dtype.
    """
    arr = np.asarray(labels)
    if arr.dtype.kind not in "iu":
        raise InvalidInputError(f"labels must be integers, got dtype {arr.dtype}")
    if arr.size == 0:
        return np.zeros(arr.shape, np.int32)
    lo = int(arr.min())
    span = int(arr.max()) - lo + 1
    if span <= 4 * arr.size + 1024:
        shifted = (arr - lo).astype(np.intp)
        used = np.zeros(span, bool)
        used[shifted.ravel()] = True
        rank = (np.cumsum(used) - 1).astype(np.int32)
        return rank[shifted]
    _, inverse = np.unique(arr.ravel(), return_inverse=True)
    return inverse.astype(np.int32).reshape(arr.shape)


def _check_labels(labels):
    """Validate a sequential label map.

    Returns
    -------
    lab : ndarray of shape (H, W), int32 (a copy)
    n : int
    areas : ndarray of shape (n,), int64
    centroids : ndarray of shape (n, 2), float64
    """
    arr = np.asarray(labels)
    if arr.ndim != 2 or arr.size == 0:
        raise InvalidInputError(f"labels must be a non-empty (H, W) array, got shape {arr.shape}")
    if arr.dtype.kind not in "iu":
        raise InvalidInputError(f"labels must be integers, got dtype {arr.dtype}")
    lo, hi = int(arr.min()), int(arr.max())
    if lo < 0 or hi >= arr.size:
        raise InvalidInputError(
            f"labels must be 0..K-1, got values in [{lo}, {hi}]; pass relabel(labels)")
    lab = np.array(arr, dtype=np.int32, order="C")
    areas, centroids = _fh.label_stats(lab, hi + 1)
    missing = np.flatnonzero(areas == 0)
    if missing.size:
        raise InvalidInputError(
            f"labels must use every value 0..K-1, got {missing.size} unused, e.g. "
            f"{missing[:5].tolist()}; pass relabel(labels)")
    return lab, hi + 1, areas, centroids


@dataclass
class SuperpixelGraph:
    """Adjacency structure of a superpixel label map (4-connected).

    Attributes
    ----------
    labels : ndarray of shape (H, W), int32
        Superpixel labels ``0..K-1``.
    n : int
        ``K``, the number of superpixels.
    areas : ndarray of shape (K,), int64
        Pixels per superpixel.
    centroids : ndarray of shape (K, 2), float64
        Mean (row, col) of each superpixel, pixels.
    edges : ndarray of shape (E, 2), int32
        Pairs ``(i, j)``, ``i < j``, of superpixels sharing at least one
        4-neighbour pixel pair; sorted by ``(i, j)``.
    edge_length : ndarray of shape (E,), int64
        Number of 4-neighbour pixel pairs across each boundary.
    bnd_edge : ndarray of shape (P,), int64
        Index into ``edges`` of each boundary sample, grouped by edge.
    bnd_pix_i : ndarray of shape (P, 2), int64
        (row, col) of the boundary sample's pixel inside superpixel ``i``.
    bnd_pix_j : ndarray of shape (P, 2), int64
        (row, col) of the 4-adjacent pixel inside superpixel ``j``.
    """

    labels: np.ndarray
    n: int
    areas: np.ndarray
    centroids: np.ndarray
    edges: np.ndarray
    edge_length: np.ndarray
    bnd_edge: np.ndarray
    bnd_pix_i: np.ndarray
    bnd_pix_j: np.ndarray


def build_graph(labels, *, max_points_per_edge=6):
    """Superpixel adjacency, boundary lengths and boundary sample pairs.

    Parameters
    ----------
    labels : ndarray of shape (H, W), int
        Labels ``0..K-1``, every value used (see :func:`relabel`).
    max_points_per_edge : int, optional
        At most this many boundary pixel pairs are kept per edge, >= 1.

    Returns
    -------
    SuperpixelGraph

    Notes
    -----
    The boundary pairs of an edge are ordered along the boundary's longer
    extent (by row if the boundary spans more rows than columns, else by
    column, the other coordinate breaking ties), and ``m = min(length,
    max_points_per_edge)`` are taken at the evenly spaced ranks
    ``floor((t + 1/2) * length / m)``, ``t = 0..m-1``, so the result is
    deterministic and spread along the boundary.
    """
    lab, K, areas, centroids = _check_labels(labels)
    # more than 2**62 points per edge means all of them (and fits the kernel's int64)
    maxp = min(_check_int(max_points_per_edge, "max_points_per_edge", 1), 2**62)
    H, W = lab.shape
    lo, hi, pix_lo, pix_hi = _fh.boundary_pairs(lab)
    key = lo * K + hi
    Q = key.size
    if Q and K * K * Q < 2**62:
        # Edge key and pair index in one int64: a plain sort is then stable.
        packed = np.sort(key * Q + np.arange(Q, dtype=np.int64))
        order = packed % Q
        sorted_key = packed // Q
    else:
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
    first = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]]) if key.size else \
        np.zeros(0, np.int64)
    starts = np.r_[first, key.size].astype(np.int64)
    uniq = sorted_key[first]
    edges = np.stack([uniq // K, uniq % K], axis=1).astype(np.int32)
    bnd_edge, sel = _fh.pick_boundary_points(order, starts, pix_lo, pix_hi, W, H, maxp)
    pi, pj = pix_lo[sel], pix_hi[sel]
    return SuperpixelGraph(labels=lab, n=K, areas=areas, centroids=centroids, edges=edges,
                           edge_length=np.diff(starts), bnd_edge=bnd_edge,
                           bnd_pix_i=np.stack([pi // W, pi % W], axis=1),
                           bnd_pix_j=np.stack([pj // W, pj % W], axis=1))


def sample_points(labels, n_per_superpixel=10):
    """Deterministic sample pixels of every superpixel, the centre pixel first.

    For each superpixel ``k`` (in order ``0..K-1``) the output holds first
    the pixel of ``k`` nearest its centroid (ties: first in raster order),
    then ``min(n_per_superpixel, area) - 1`` more of its pixels, evenly
    strided through its other pixels in raster order (so they spread from its
    top to its bottom row).

    Parameters
    ----------
    labels : ndarray of shape (H, W), int
        Labels ``0..K-1``, every value used (see :func:`relabel`).
    n_per_superpixel : int, optional
        Points per superpixel, >= 1 (fewer for superpixels with fewer pixels).

    Returns
    -------
    sp : ndarray of shape (N,), int64
        Superpixel of each point, non-decreasing.  The centre point of
        superpixel ``k`` is at index ``np.searchsorted(sp, k)``, i.e.
        ``centre = np.searchsorted(sp, np.arange(K))``.
    rows, cols : ndarray of shape (N,), float64
        Pixel coordinates (integer-valued; the pixel's centre).
    """
    lab, K, _, centroids = _check_labels(labels)
    n = min(_check_int(n_per_superpixel, "n_per_superpixel", 1), 2**62)   # (see build_graph)
    W = lab.shape[1]
    order, starts = _fh.group_by_label(lab.ravel(), K)
    sp, pix = _fh.pick_sample_points(order, starts, W, centroids, n)
    return sp, (pix // W).astype(np.float64), (pix % W).astype(np.float64)
