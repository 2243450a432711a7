"""Pinhole cameras: intrinsics, rays, and the conversions between depth kinds.

Conventions (see ``docs/conventions.md``): the OpenCV camera frame (x right,
y down, z forward); the centre of pixel ``(row 0, col 0)`` is at image
coordinate ``(0, 0)``; *depth* means z along the optical axis, *range* means
distance along the ray.  The plane MRF works in range along unit rays
(``range = 1 / (ray @ alpha)``); every conversion to z-depth happens here.
"""

from dataclasses import dataclass, replace
import math
import numbers

import numpy as np

from make3d.errors import InvalidInputError

__all__ = ["DEFAULT_FOV_DEG", "CameraIntrinsics", "scale_intrinsics", "same_aspect", "check_size",
           "pixel_rays", "ray_grid", "range_to_z", "z_to_range", "depth_from_planes"]

#: Field of view (along the long side) assumed when a photo says nothing of its focal
#: length.  60 degrees is a typical phone or compact-camera main lens
#: (26-28 mm equivalent gives 65-69 degrees; 35 mm gives 54 degrees).
DEFAULT_FOV_DEG = 60.0


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (centre of pixel (0, 0) is (0, 0)).
    width, height : int
        Image size in pixels.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self):
        for key in ("fx", "fy", "cx", "cy"):       # numbers, stored as float
            value = getattr(self, key)
            if isinstance(value, (str, bytes, bool)) or not isinstance(value, numbers.Real):
                raise InvalidInputError(f"{key} must be a number of pixels, got {value!r}")
            object.__setattr__(self, key, float(value))
        for key in ("width", "height"):            # whole numbers, stored as int
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                    or not float(value).is_integer():
                raise InvalidInputError(f"{key} must be a whole number of pixels, got "
                                        f"{value!r}")
            object.__setattr__(self, key, int(value))
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.fx)
                and math.isfinite(self.fy)):
            raise InvalidInputError(
                f"focal lengths must be positive and finite, got fx={self.fx}, fy={self.fy}")
        if not (math.isfinite(self.cx) and math.isfinite(self.cy)):
            raise InvalidInputError(
                f"the principal point must be finite, got cx={self.cx}, cy={self.cy}")
        if self.width < 1 or self.height < 1:
            raise InvalidInputError(
                f"image size must be positive, got {self.width}x{self.height}")

    @classmethod
    def from_fov(cls, width, height, fov_deg=DEFAULT_FOV_DEG, *, side="width"):
        """Intrinsics with square pixels, a centred principal point and a field of view.

        Parameters
        ----------
        width, height : int
            Image size in pixels.
        fov_deg : float, optional
            Field of view in degrees, in (0, 180).
        side : {"width", "long"}, optional
            The side ``fov_deg`` spans: the image's width (horizontal field of
            view), or its long side, which is the camera's own field of view
            whichever way it was held (make3d's default for photos without a
            focal length, so a portrait photo gets the focal of its landscape
            twin).

        Returns
        -------
        CameraIntrinsics

        Raises
        ------
        InvalidInputError
            If ``fov_deg`` is not in (0, 180), ``side`` is not ``"width"`` or
            ``"long"``, or the size is not positive.

        Examples
        --------
        >>> from make3d.core.camera import CameraIntrinsics
        >>> k = CameraIntrinsics.from_fov(640, 480, 90.0)
        >>> round(k.fx, 3)
        320.0
        >>> round(CameraIntrinsics.from_fov(480, 640, 90.0, side="long").fx, 3)
        320.0
        """
        if not 0 < fov_deg < 180:
            raise InvalidInputError(f"field of view must be in (0, 180) degrees, got {fov_deg}")
        if side not in ("width", "long"):
            raise InvalidInputError(f"side must be 'width' or 'long', got {side!r}")
        span = width if side == "width" else max(width, height)
        f = 0.5 * span / math.tan(math.radians(fov_deg) / 2)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)  # whole: checked there

    @classmethod
    def from_focal(cls, width, height, focal_px):
        """Intrinsics with square pixels of focal ``focal_px`` and a centred principal point.

        Parameters
        ----------
        width, height : int
            Image size in pixels; the principal point is ``((width - 1) / 2,
            (height - 1) / 2)``.
        focal_px : float
            Focal length in pixels (``fx = fy``).

        Returns
        -------
        CameraIntrinsics

        Raises
        ------
        InvalidInputError
            If the focal length is not positive and finite, or the size is
            not positive.
        """
        return cls(float(focal_px), float(focal_px), (width - 1) / 2.0, (height - 1) / 2.0,
                   width, height)

    @classmethod
    def from_matrix(cls, K, width, height):
        """Intrinsics from a (3, 3) matrix ``K`` (skew must be zero).

        Parameters
        ----------
        K : array_like of shape (3, 3)
            Camera matrix in pixels, OpenCV convention (centre of pixel
            (0, 0) at (0, 0)); ``K[2]`` is not checked.
        width, height : int
            Image size in pixels.

        Returns
        -------
        CameraIntrinsics

        Raises
        ------
        InvalidInputError
            If ``K`` is not (3, 3), has a skew, or gives non-positive or
            non-finite focal lengths, a non-finite principal point or a
            non-positive size.
        """
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise InvalidInputError(f"K must be (3, 3), got {K.shape=}")
        if abs(K[0, 1]) > 1e-9 * abs(K[0, 0]):
            raise InvalidInputError(f"K with skew is not supported, got K[0,1]={K[0, 1]}")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height)

    @property
    def K(self):
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov_deg(self):
        """Horizontal field of view in degrees."""
        return math.degrees(2 * math.atan(0.5 * self.width / self.fx))

    def to_dict(self):
        """JSON-friendly dict of the six fields.

        Returns
        -------
        dict
            ``fx``, ``fy``, ``cx``, ``cy`` (float, pixels) and ``width``,
            ``height`` (int): the constructor's keywords.
        """
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "width": self.width, "height": self.height}


def scale_intrinsics(intr, width, height):
    """Intrinsics of the same camera after resizing the image to ``width`` x ``height``.

    Pixel centres map as ``u' = (u + 0.5) * s - 0.5`` (the corners of the
    image stay the corners), which is how ``cv2.resize`` samples.

    Parameters
    ----------
    intr : CameraIntrinsics
    width, height : int
        New image size in pixels.

    Returns
    -------
    CameraIntrinsics
    """
    sx = width / intr.width
    sy = height / intr.height
    return replace(intr, fx=intr.fx * sx, fy=intr.fy * sy,
                   cx=(intr.cx + 0.5) * sx - 0.5, cy=(intr.cy + 0.5) * sy - 0.5,
                   width=width, height=height)


def pixel_rays(intr, rows, cols):
    """Unit rays through pixel positions.

    Parameters
    ----------
    intr : CameraIntrinsics
    rows, cols : array_like of shape (N,)
        Pixel coordinates (may be fractional).

    Returns
    -------
    rays : ndarray of shape (N, 3), float64
        Unit vectors in the camera frame.
    """
    rows = np.asarray(rows, dtype=np.float64)
    cols = np.asarray(cols, dtype=np.float64)
    v = np.stack([(cols - intr.cx) / intr.fx, (rows - intr.cy) / intr.fy,
                  np.ones_like(cols)], axis=-1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def ray_grid(intr):
    """Unit rays of every pixel.

    Parameters
    ----------
    intr : CameraIntrinsics
        Gives the image size (H, W) = ``(intr.height, intr.width)``.

    Returns
    -------
    rays : ndarray of shape (H, W, 3), float64
        Unit vectors in the camera frame; ``rays[r, c]`` is pixel
        ``(row r, col c)``'s.
    """
    r, c = np.mgrid[0:intr.height, 0:intr.width]
    return pixel_rays(intr, r.ravel(), c.ravel()).reshape(intr.height, intr.width, 3)


def check_size(intr, shape, what="labels", fix=""):
    """InvalidInputError unless ``intr`` is for an image of ``shape`` ``(H, W)``.

    The message reads ``"{what} are WxH but the intrinsics are for wxh"`` (``is`` for
    ``what="depth"``), then ``"; " + fix`` when ``fix`` is given.
    """
    H, W = shape[:2]
    if (intr.width, intr.height) != (W, H):
        verb = "is" if what == "depth" else "are"
        raise InvalidInputError(f"{what} {verb} {W}x{H} but the intrinsics are for "
                                f"{intr.width}x{intr.height}" + (f"; {fix}" if fix else ""))


def same_aspect(W, H, w, h):
    """Whether a W x H image and a w x h one can be the same photo at two sizes.

    Each side of a resized copy is rounded to whole pixels (a 1000x29 photo's
    working copy is 640x19): some scale must take W, H to w, h within a pixel
    each (and 2 %).

    Examples
    --------
    >>> from make3d.core.camera import same_aspect
    >>> same_aspect(1000, 29, 640, 19), same_aspect(640, 480, 480, 640)
    (True, False)
    """
    return max((w - 1) / W, (h - 1) / H) <= 1.02 * min((w + 1) / W, (h + 1) / H)


def _zfactor(intr, shape):
    """z / range for every pixel of an image of ``shape`` (the ray's z component)."""
    if len(shape) != 2:
        raise InvalidInputError(f"a depth or range map must be (H, W), got shape {shape}")
    if shape != (intr.height, intr.width):
        # a map of any size covers the same field of view (Make3D's 55 x 305 laser grid of
        # a 1704 x 2272 photo, too): its pixels need not be square
        intr = scale_intrinsics(intr, shape[1], shape[0])
    r = np.arange(shape[0], dtype=np.float64)[:, None]
    c = np.arange(shape[1], dtype=np.float64)[None, :]
    x = (c - intr.cx) / intr.fx
    y = (r - intr.cy) / intr.fy
    return 1.0 / np.sqrt(x * x + y * y + 1.0)


def range_to_z(range_m, intr):
    """Convert range along the ray to z-depth, for a map of any resolution.

    Parameters
    ----------
    range_m : ndarray of shape (H, W)
        Distance from the camera centre along each pixel's ray, metres.
        ``(H, W)`` may differ from the intrinsics' size: the map is taken to
        cover the same field of view.
    intr : CameraIntrinsics

    Returns
    -------
    depth : ndarray of shape (H, W), float32
    """
    range_m = np.asarray(range_m)
    return (range_m * _zfactor(intr, range_m.shape)).astype(np.float32)


def z_to_range(depth, intr):
    """Convert z-depth to range along the ray (inverse of :func:`range_to_z`).

    Parameters
    ----------
    depth : ndarray of shape (H, W)
        z-depth, metres; NaN stays NaN.  ``(H, W)`` may differ from the
        intrinsics' size: the map is taken to cover the same field of view.
    intr : CameraIntrinsics

    Returns
    -------
    range_m : ndarray of shape (H, W), float32
        Distance from the camera centre along each pixel's ray, metres.
    """
    depth = np.asarray(depth)
    return (depth / _zfactor(intr, depth.shape)).astype(np.float32)


#: Pixels per block of rows in :func:`depth_from_planes` (float32 temporaries of 1 MB).
_BLOCK_PIXELS = 1 << 18


def depth_from_planes(labels, alpha, intr, *, max_depth=None):
    """Per-pixel z-depth of a piecewise-planar scene.

    Each superpixel ``k`` lies on the plane ``{q : alpha[k] @ q = 1}``; the
    range along unit ray ``R`` is ``1 / (R @ alpha[k])``.

    Parameters
    ----------
    labels : ndarray of shape (H, W), int
        Superpixel index per pixel, ``0..K-1``; negative means no plane.
    alpha : ndarray of shape (K, 3)
        Plane parameters.
    intr : CameraIntrinsics
        Intrinsics of an image of size (H, W).
    max_depth : float, optional
        Depths beyond this (and planes seen edge-on or from behind) become NaN.

    Returns
    -------
    depth : ndarray of shape (H, W), float32
        z-depth in metres, NaN where unknown.

    Raises
    ------
    InvalidInputError
        If ``labels`` is not of the intrinsics' size, or has a label with no
        row in ``alpha``.
    """
    labels = np.asarray(labels)
    alpha = np.asarray(alpha, dtype=np.float64)
    H, W = labels.shape
    check_size(intr, (H, W))
    # z = range * Rz = Rz / (R @ a) = 1 / (v @ a) with v = R / Rz = (x, y, 1).
    x = (np.arange(W, dtype=np.float64) - intr.cx) / intr.fx
    y = (np.arange(H, dtype=np.float64) - intr.cy) / intr.fy
    if len(alpha) == 0:
        return np.full((H, W), np.nan, np.float32)
    if labels.max(initial=-1) >= len(alpha):
        raise InvalidInputError(
            f"labels go up to {labels.max()} but there are only {len(alpha)} planes")
    a0, a1, a2 = (np.ascontiguousarray(alpha[:, k], np.float32) for k in range(3))
    x32 = x.astype(np.float32)
    y32 = y.astype(np.float32)
    z = np.empty((H, W), np.float32)
    # Blocks of rows whose temporaries stay in the cache (a 48-megapixel photo: 2.5x faster
    # than whole-image arrays); per pixel, three gathers of float32 coefficients (~4x faster
    # than alpha[labels] on (H, W, 3) float64).
    step = max(1, _BLOCK_PIXELS // W)
    for r0 in range(0, H, step):
        lab = labels[r0:r0 + step]
        neg = lab < 0
        idx = np.where(neg, 0, lab) if neg.any() else lab
        d = a0.take(idx)
        d *= x32
        d += a1.take(idx) * y32[r0:r0 + step, None]
        d += a2.take(idx)
        with np.errstate(divide="ignore", invalid="ignore"):
            zb = np.divide(np.float32(1.0), d, out=d)
        bad = neg | ~(zb > 0) | ~np.isfinite(zb)
        if max_depth is not None:
            bad |= zb > max_depth
        zb[bad] = np.nan
        z[r0:r0 + step] = zb
    return z
