"""Resizing photos together with their intrinsics (the working copy of the pipeline)."""

import math

import cv2
import numpy as np

from make3d.core.camera import CameraIntrinsics, scale_intrinsics  # noqa: F401 (doctests)
# a working copy keeps at least this many pixels on its short side (or all of them, on a
# smaller photo): the segmentation, filters and line detector need a few rows
from make3d.core.model import MIN_WORK_SIDE
from make3d.errors import InvalidInputError

__all__ = ["fit_size", "resize_image", "working_copy"]


def fit_size(width, height, max_long, max_short, *, min_short=1):
    """Size that fits ``max_long`` x ``max_short`` in either orientation, keeping aspect.

    Never enlarges.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    max_long, max_short : int
        Limits for the long and the short side, pixels.
    min_short : int, optional
        The short side is never made shorter than this (nor than it is): a
        very elongated image keeps ``min_short`` pixels across, and its long
        side then exceeds ``max_long``.

    Returns
    -------
    (w, h) : tuple of int
        ``max(w, h) <= max_long``, ``min(w, h) <= max_short``, both >= 1,
        except where ``min_short`` takes precedence.

    Raises
    ------
    InvalidInputError
        If any size or limit is not positive.

    Examples
    --------
    >>> from make3d.core.imageops import fit_size
    >>> fit_size(4000, 3000, 1200, 900)
    (1200, 900)
    >>> fit_size(3000, 4000, 1200, 900)
    (900, 1200)
    >>> fit_size(640, 480, 1200, 900)
    (640, 480)
    >>> fit_size(3000, 20, 640, 480, min_short=16)
    (2400, 16)
    """
    if width < 1 or height < 1 or max_long < 1 or max_short < 1:
        raise InvalidInputError(f"sizes must be positive, got {width}x{height} to fit in "
                                f"{max_long}x{max_short}")
    s = min(1.0, max_long / max(width, height), max_short / min(width, height))
    w = min(int(width), max(1, int(math.floor(width * s + 0.5))))
    h = min(int(height), max(1, int(math.floor(height * s + 0.5))))
    if max(w, h) > max_long or min(w, h) > max_short:  # rounding up past a limit
        w = max(1, int(width * s))
        h = max(1, int(height * s))
    keep = min(int(min_short), int(width), int(height))
    if min(w, h) < keep:                  # an elongated image keeps min_short across
        f = keep / min(width, height)
        w, h = max(1, round(width * f)), max(1, round(height * f))
    return w, h


def resize_image(image, intrinsics, width, height):
    """Resize an image and its intrinsics to ``width`` x ``height``.

    Shrinking uses ``cv2.INTER_AREA``; enlarging uses ``cv2.INTER_LINEAR``.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, C)
        Any dtype OpenCV resizes (float32, uint8, uint16); NaN-free for area
        averaging.
    intrinsics : CameraIntrinsics
        Intrinsics of the ``W`` x ``H`` image.
    width, height : int
        New size in pixels.

    Returns
    -------
    image_small : ndarray of shape (height, width) or (height, width, C)
        Same dtype as ``image``.
    intrinsics_small : CameraIntrinsics
        From :func:`make3d.core.camera.scale_intrinsics`.

    Raises
    ------
    InvalidInputError
        If the image does not match the intrinsics or the size is not positive.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.imageops import resize_image
    >>> img = np.zeros((30, 40, 3), np.float32)
    >>> k = CameraIntrinsics.from_fov(40, 30, 60.0)
    >>> small, k2 = resize_image(img, k, 20, 15)
    >>> small.shape, k2.width
    ((15, 20, 3), 20)
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or image.shape[:2] != (intrinsics.height, intrinsics.width):
        raise InvalidInputError(
            f"image must be (H, W[, C]) with H, W = {intrinsics.height}, {intrinsics.width} "
            f"from the intrinsics, got {image.shape=}")
    width, height = int(width), int(height)
    if width < 1 or height < 1:
        raise InvalidInputError(f"new size must be positive, got {width}x{height}")
    if (width, height) == (intrinsics.width, intrinsics.height):
        return image.copy(), intrinsics
    shrink = width <= intrinsics.width and height <= intrinsics.height
    out = cv2.resize(image, (width, height),
                     interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    if image.ndim == 3 and out.ndim == 2:  # OpenCV drops a single channel
        out = out[..., None]
    return out, scale_intrinsics(intrinsics, width, height)


def working_copy(image, intrinsics, max_long, max_short):
    """Downscale a photo (and its intrinsics) to fit ``max_long`` x ``max_short``.

    A very elongated photo (a strip over 40:1 for 640 x 480) would come out
    thinner than :data:`make3d.core.model.MIN_WORK_SIDE`: it keeps that many
    pixels on its short side instead, and its long side exceeds ``max_long``
    (up to 1200:1 the copy has no more pixels than ``max_long x max_short``).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), float
        RGB in [0, 1], of the intrinsics' size.
    intrinsics : CameraIntrinsics
        Of ``image``.
    max_long, max_short : int
        Limits for the long and the short side, pixels (see :func:`fit_size`).

    Returns
    -------
    image : ndarray of shape (h, w, 3), float32
        The photo itself (as C-contiguous float32, not copied if it already
        is) when it fits, else a resized copy.
    intrinsics : CameraIntrinsics
        Of the returned image (:func:`make3d.core.camera.scale_intrinsics`).

    Raises
    ------
    InvalidInputError
        If a limit is not positive, or (when resizing) the image is not of
        the intrinsics' size.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.imageops import working_copy
    >>> strip = np.zeros((20, 3000, 3), np.float32)
    >>> work, k = working_copy(strip, CameraIntrinsics.from_fov(3000, 20), 640, 480)
    >>> work.shape, k.width
    ((16, 2400, 3), 2400)
    """
    H, W = image.shape[:2]
    w, h = fit_size(W, H, max_long, max_short, min_short=MIN_WORK_SIDE)
    image = np.ascontiguousarray(image, dtype=np.float32)
    if (w, h) == (W, H):
        return image, intrinsics
    return resize_image(image, intrinsics, w, h)
