"""Depth from photos with known cameras: calibrated two-view stereo and multi-view consensus.

With true (or well estimated) cameras, two overlapping photos give depth by
exact geometry.  :func:`pair_depth` rectifies a pair from its relative pose
(``cv2.stereoRectify``), matches it with make3d's stereo backends
(:func:`make3d.core.stereo.match`, search range from matched features as
``make3d stereo`` does) and turns the disparity back into z-depth on the
reference photo's own pixel grid.  :func:`consensus_depth` keeps, per pixel,
only depths that several pairs agree on, so occlusions, sky and repeated
texture that one pair gets wrong stay unknown.

Frames follow ``docs/conventions.md``: OpenCV camera frames (x right, y
down, z forward), ``world_from_camera`` (4, 4) maps camera to world
coordinates, ``K`` is the 3x3 intrinsic matrix with pixel centres at
integer coordinates.
"""

from dataclasses import dataclass
import logging

import numpy as np

from make3d.errors import InvalidInputError

__all__ = ["relative_pose", "RectifiedPair", "rectify_pair", "pair_depth", "consensus_depth"]

log = logging.getLogger(__name__)


def _pose(T, name):
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InvalidInputError(f"{name} must be a finite (4, 4) matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise InvalidInputError(f"{name} has no rotation in its upper-left 3x3 block")
    return T


def _K(K, name):
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InvalidInputError(f"{name} must be a 3x3 intrinsic matrix with positive focal "
                                f"lengths, got {K.tolist() if K.size <= 9 else K.shape}")
    return K


def relative_pose(world_from_a, world_from_b):
    """Rotation and translation from camera a's frame to camera b's.

    Parameters
    ----------
    world_from_a, world_from_b : array_like of shape (4, 4)

    Returns
    -------
    R : ndarray of shape (3, 3)
    t : ndarray of shape (3,)
        ``x_b = R @ x_a + t`` for a point's coordinates in the two frames.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.multiview import relative_pose

    Camera b 0.5 m to the right of a, same orientation: a point sits 0.5 m
    further left in b's frame.

    >>> b = np.eye(4); b[0, 3] = 0.5
    >>> R, t = relative_pose(np.eye(4), b)
    >>> t.tolist()
    [-0.5, 0.0, 0.0]
    """
    a = _pose(world_from_a, "world_from_a")
    b = _pose(world_from_b, "world_from_b")
    b_from_a = np.linalg.inv(b) @ a
    return b_from_a[:3, :3], b_from_a[:3, 3]


@dataclass(eq=False)
class RectifiedPair:
    """A pair rectified for matching, reference view on the left.

    Attributes
    ----------
    left, right : ndarray of shape (h, w, ...)
        Rectified images; ``left`` is the reference view (mirrored when the
        reference camera is the right one of the pair, see ``mirrored``).
    rotation : ndarray of shape (3, 3)
        Reference camera frame -> rectified reference frame.
    focal_px, cx, cy : float
        Intrinsics of the rectified reference view (before mirroring).
    baseline_m : float
    mirrored : bool
        Both images were flipped left-right so the reference is the left view.
    """

    left: np.ndarray
    right: np.ndarray
    rotation: np.ndarray
    focal_px: float
    cx: float
    cy: float
    baseline_m: float
    mirrored: bool


def rectify_pair(image_a, K_a, image_b, K_b, R, t):
    """Rectify a calibrated pair (no lens distortion) with ``cv2.stereoRectify``.

    Parameters
    ----------
    image_a, image_b : ndarray of shape (h, w) or (h, w, 3)
        The reference photo and the other one, same size.
    K_a, K_b : array_like of shape (3, 3)
    R, t : ndarray
        From :func:`relative_pose` (``x_b = R x_a + t``).

    Returns
    -------
    RectifiedPair
        Images of the input size; every input pixel stays inside
        (``alpha=1``).

    Raises
    ------
    InvalidInputError
        For images of different sizes, bad intrinsics or a zero baseline.
    """
    import cv2

    a, b = np.asarray(image_a), np.asarray(image_b)
    if a.shape[:2] != b.shape[:2]:
        raise InvalidInputError(f"the photos differ in size: {a.shape[1]}x{a.shape[0]} and "
                                f"{b.shape[1]}x{b.shape[0]}")
    K1, K2 = _K(K_a, "K_a"), _K(K_b, "K_b")
    t = np.asarray(t, dtype=np.float64).reshape(3)
    baseline = float(np.linalg.norm(t))
    if not baseline > 1e-9:
        raise InvalidInputError("the two cameras are at the same place: no baseline, no depth")
    h, w = a.shape[:2]
    zero = np.zeros(5)
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(K1, zero, K2, zero, (w, h),
                                                np.asarray(R, dtype=np.float64), t.reshape(3, 1),
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=1)
    maps = [cv2.initUndistortRectifyMap(K, zero, Rr, P, (w, h), cv2.CV_32FC1)
            for K, Rr, P in ((K1, R1, P1), (K2, R2, P2))]
    left = cv2.remap(a, *maps[0], cv2.INTER_LINEAR)
    right = cv2.remap(b, *maps[1], cv2.INTER_LINEAR)
    # OpenCV puts camera b to the right of a when P2's x translation is negative; otherwise a
    # is the right view, and mirroring both images makes it the left one
    mirrored = bool(P2[0, 3] > 0)
    if mirrored:
        left, right = left[:, ::-1].copy(), right[:, ::-1].copy()
    return RectifiedPair(left, right, R1, float(P1[0, 0]), float(P1[0, 2]), float(P1[1, 2]),
                         baseline, mirrored)


def pair_depth(image_a, K_a, world_from_a, image_b, K_b, world_from_b, *, backend="sgbm",
               min_disparity=None, max_disparity=None):
    """z-depth of photo a's pixels from the calibrated pair (a, b).

    Parameters
    ----------
    image_a, image_b : ndarray of shape (h, w, 3) or (h, w)
        RGB (any dtype :func:`make3d.core.stereo.to_gray` takes) or grey.
    K_a, K_b : array_like of shape (3, 3)
    world_from_a, world_from_b : array_like of shape (4, 4)
        Camera poses (camera -> world), metres.
    backend : {"sgbm", "sad"}
        Matcher (:data:`make3d.core.stereo.BACKENDS`).
    min_disparity, max_disparity : float, optional
        Search range in rectified pixels; default from matched features
        (:func:`make3d.core.stereo.disparity_range`).

    Returns
    -------
    ndarray of shape (h, w), float64
        z along photo a's optical axis, metres; NaN where the pair gives no
        match (outside the overlap, occluded, rejected by the matcher).

    Raises
    ------
    InvalidInputError
        For bad inputs, or a search range that does not fit the images.

    Notes
    -----
    Each pixel of a is taken along its ray into the rectified frame, given the
    disparity of the rectified pixel it lands on (nearest), and the point at
    that rectified depth is expressed back in a's frame.  No splatting, so no
    holes from resampling.
    """
    from make3d.core.stereo import disparity_range, feature_disparities, match, to_gray

    R, t = relative_pose(world_from_a, world_from_b)
    rp = rectify_pair(image_a, K_a, image_b, K_b, R, t)
    h, w = rp.left.shape[:2]
    dx, _ = feature_disparities(to_gray(rp.left), to_gray(rp.right))
    lo, num = disparity_range(w, dx, min_disparity=min_disparity, max_disparity=max_disparity)
    disp = match(rp.left, rp.right, backend, lo, num).disparity
    if rp.mirrored:
        disp = disp[:, ::-1]
    K1 = _K(K_a, "K_a")
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(K1).T
    rr = rays @ rp.rotation.T                              # rays in the rectified frame
    with np.errstate(divide="ignore", invalid="ignore"):
        ur = np.rint(rp.focal_px * rr[:, 0] / rr[:, 2] + rp.cx)
        vr = np.rint(rp.focal_px * rr[:, 1] / rr[:, 2] + rp.cy)
    ok = (rr[:, 2] > 0) & (ur >= 0) & (ur < w) & (vr >= 0) & (vr < h)
    d = np.full(len(rr), np.nan)
    d[ok] = disp[vr[ok].astype(np.int64), ur[ok].astype(np.int64)]
    with np.errstate(divide="ignore", invalid="ignore"):
        z_rect = np.where(d > 0, rp.focal_px * rp.baseline_m / d, np.nan)
        points = rr * (z_rect / rr[:, 2])[:, None]          # rectified frame
        z = (points @ rp.rotation)[:, 2]                    # back in a's frame (R1^T)
    return z.reshape(h, w)


def consensus_depth(depths, *, agree=0.01, min_count=2):
    """Per-pixel consensus of several depth maps of one photo.

    Parameters
    ----------
    depths : sequence of ndarray of shape (h, w)
        z-depth maps, NaN unknown (e.g. :func:`pair_depth` of several pairs).
    agree : float
        Relative distance to the maps' median within which a map agrees.
    min_count : int
        Agreeing maps a pixel needs to keep a depth.

    Returns
    -------
    depth : ndarray of shape (h, w)
        Mean of the agreeing maps; NaN where fewer than ``min_count`` agree.
    count : ndarray of shape (h, w), int
        Number of agreeing maps.

    Raises
    ------
    InvalidInputError
        If ``depths`` is empty, the maps are not 2-D, ``agree`` is negative or
        ``min_count`` is not a whole number >= 1.  (Maps of different sizes
        make ``numpy.stack`` raise ``ValueError``.)

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.multiview import consensus_depth
    >>> a = np.array([[2.0, 2.0]]); b = np.array([[2.01, 3.0]])
    >>> z, n = consensus_depth([a, b], agree=0.01, min_count=2)
    >>> z.round(3).tolist(), n.tolist()
    ([[2.005, nan]], [[2, 1]])
    """
    if not len(depths):
        raise InvalidInputError("consensus_depth needs at least one depth map")
    z = np.stack([np.asarray(d, dtype=np.float64) for d in depths])
    if z.ndim != 3:
        raise InvalidInputError(f"depth maps must be (h, w) of one size, got {z.shape[1:]}")
    if not (agree >= 0 and int(min_count) == min_count and min_count >= 1):
        raise InvalidInputError(f"need agree >= 0 and a whole min_count >= 1, got {agree}, "
                                f"{min_count}")
    z = np.where(z > 0, z, np.nan)
    finite = np.isfinite(z)
    srt = np.sort(z, axis=0)                               # NaN last
    n = finite.sum(axis=0)
    # lower median of the finite values (no all-NaN warnings)
    med = np.take_along_axis(srt, np.maximum((n - 1) // 2, 0)[None], axis=0)[0]
    with np.errstate(invalid="ignore"):
        close = finite & (np.abs(z - med) <= agree * med)
    count = close.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(close, z, 0.0).sum(axis=0) / count
    return np.where(count >= min_count, mean, np.nan), count
