"""Long straight image lines and the co-linearity terms of the plane MRF (seed §2.10, Eq. 2.8).

"Long straight lines in the image plane are more likely to be straight lines in the 3D
model"; the seed gives no detector and says only that the term's confidence "depends on the
length of the line and its curvature" (digest §1.16, point 16).  The choices here:

* **Detector.** OpenCV-contrib's Fast Line Detector (``cv2.ximgproc``, Lee et al. 2014) on
  the 8-bit luma, about 10-30 ms at 640x480.  Its own ``do_merge`` is ~25x slower, so pieces
  are merged here, vectorised over candidate pairs (see :func:`straight_lines`).
* **Confidence** ``(1 - exp(-length / (0.15 D))) * straightness`` with ``D`` the image
  diagonal: 0.28 at the default minimum length ``0.05 D``, 0.63 at ``0.15 D``, 0.86 at
  ``0.3 D``.  ``straightness = exp(-(s / 2 deg)**2)``, where ``s`` is the length-weighted RMS
  angle between the merged pieces and the merged line: a single straight segment has 1, a
  chain of pieces that bends along a curve has less.
* **Co-linearity pairs.** Superpixels met one after the other while walking along a line
  (:func:`colinear_terms`).
"""

import logging
from typing import NamedTuple

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from make3d.core._checks import check_image_values, check_shape
from make3d.errors import InvalidInputError

log = logging.getLogger(__name__)

__all__ = ["ColinearTerms", "straight_lines", "colinear_terms"]

#: Default minimum line length as a fraction of the image diagonal.
MIN_LENGTH_FRAC = 0.05
#: Length (fraction of the diagonal) at which the length factor of the confidence is 1 - 1/e.
LENGTH_SCALE_FRAC = 0.15
_ANGLE_TOL = np.deg2rad(2.0)      # pieces of one line differ by less than this
_DIST_TOL = 2.0                   # px, same-polarity pieces: offset across the line
_GAP_TOL_FRAC = 0.02              # same-polarity pieces: gap along the line / diagonal
_RIDGE_TOL = 8.0                  # px, opposite-polarity pair (the two sides of a thin line)
_RIDGE_OVERLAP = 0.5              # ... must overlap over half the shorter piece
_STRAIGHT_DEG = 2.0


class ColinearTerms(NamedTuple):
    """Co-linearity terms; unpacks as ``(i, j, rows, cols, weight)``.

    Attributes
    ----------
    i, j : ndarray of shape (T,), int64
        The superpixel pair: the term penalises the point of ``j`` leaving the plane of
        ``i`` (Eq. 2.8, ``|R^T alpha_i - R^T alpha_j|`` along the ray ``R`` of the point).
    rows, cols : ndarray of shape (T,), float64
        The point, on the line (pixel ``(rint(rows), rint(cols))`` belongs to ``j``).
    weight : ndarray of shape (T,), float64
        The line's confidence, in [0, 1].
    """

    i: np.ndarray
    j: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    weight: np.ndarray


def _luma_u8(image):
    """(H, W) uint8 luma of an (H, W) grey or (H, W, 3) RGB image (floats in [0, 1])."""
    image = np.asarray(image)
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise InvalidInputError(
            f"image must be (H, W) grey or (H, W, 3) RGB, got shape {image.shape}")
    check_image_values(image, "image")      # uint8, uint16 or float in [0, 1]
    if image.dtype == np.uint8:
        img = np.ascontiguousarray(image)
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    if np.issubdtype(image.dtype, np.floating):
        img = np.ascontiguousarray(check_image_values(image, "image"), dtype=np.float32)
    else:
        img = (image.astype(np.float64) / np.iinfo(image.dtype).max).astype(np.float32)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    img = np.clip(img * 255.0 + 0.5, 0.0, 255.0).astype(np.uint8)
    return np.ascontiguousarray(img)


def _candidate_pairs(phi, tol):
    """Pairs (a, b), a != b, whose undirected angles phi (in [0, pi)) differ by < tol."""
    L = phi.size
    order = np.argsort(phi, kind="stable")
    ps = phi[order]
    ext = np.concatenate([ps, ps + np.pi])
    hi = np.searchsorted(ext, ps + tol, side="left")
    hi = np.minimum(hi, np.arange(L) + L)              # never wrap onto oneself
    cnt = hi - np.arange(L) - 1
    cnt = np.maximum(cnt, 0)
    a = np.repeat(np.arange(L), cnt)
    first = np.repeat(np.cumsum(cnt) - cnt, cnt)
    b = (np.arange(a.size) - first + a + 1) % L
    return order[a], order[b]


def _merge_segments(p0, p1, diag):
    """Merge collinear pieces; returns (p0, p1, straightness) of the merged lines."""
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / length[:, None]
    phi = np.mod(np.arctan2(u[:, 0], u[:, 1]), np.pi)
    a, b = _candidate_pairs(phi, _ANGLE_TOL)
    L = p0.shape[0]
    if a.size:
        n_a = np.stack([-u[a, 1], u[a, 0]], axis=1)            # normal of a, (row, col)
        n_b = np.stack([-u[b, 1], u[b, 0]], axis=1)
        perp = np.max(np.abs(np.stack([
            np.sum((p0[b] - p0[a]) * n_a, 1), np.sum((p1[b] - p0[a]) * n_a, 1),
            np.sum((p0[a] - p0[b]) * n_b, 1), np.sum((p1[a] - p0[b]) * n_b, 1)])), axis=0)
        same = np.sum(u[a] * u[b], axis=1) > 0
        ua = u[a]
        ta0 = np.zeros(a.size)
        ta1 = length[a]
        tb = np.stack([np.sum((p0[b] - p0[a]) * ua, 1), np.sum((p1[b] - p0[a]) * ua, 1)])
        tb0, tb1 = tb.min(0), tb.max(0)
        gap = np.maximum(tb0 - ta1, ta0 - tb1)                 # < 0: overlap
        overlap = -gap
        ok_same = same & (perp <= _DIST_TOL) & (gap <= _GAP_TOL_FRAC * diag)
        ok_ridge = (~same & (perp <= _RIDGE_TOL)
                    & (overlap >= _RIDGE_OVERLAP * np.minimum(length[a], length[b])))
        keep = ok_same | ok_ridge
        a, b = a[keep], b[keep]
    graph = coo_matrix((np.ones(a.size), (a, b)), shape=(L, L))
    n_comp, comp = connected_components(graph, directed=False)
    # Orient every piece like the longest piece of its component (polarity-free direction).
    ref = np.zeros(n_comp, dtype=np.int64)
    order = np.lexsort((-length, comp))
    first = np.ones(L, dtype=bool)
    first[1:] = comp[order][1:] != comp[order][:-1]
    ref[comp[order][first]] = order[first]
    sign = np.where(np.sum(u * u[ref[comp]], axis=1) >= 0, 1.0, -1.0)
    wdir = np.zeros((n_comp, 2))
    np.add.at(wdir, comp, u * (sign * length)[:, None])
    wsum = np.bincount(comp, weights=length, minlength=n_comp)
    direc = wdir / np.linalg.norm(wdir, axis=1, keepdims=True)
    mid = 0.5 * (p0 + p1)
    centre = np.zeros((n_comp, 2))
    np.add.at(centre, comp, mid * length[:, None])
    centre /= wsum[:, None]
    dc = direc[comp]
    t = np.stack([np.sum((p0 - centre[comp]) * dc, 1), np.sum((p1 - centre[comp]) * dc, 1)])
    tmin = np.full(n_comp, np.inf)
    tmax = np.full(n_comp, -np.inf)
    np.minimum.at(tmin, comp, t.min(0))
    np.maximum.at(tmax, comp, t.max(0))
    q0 = centre + tmin[:, None] * direc
    q1 = centre + tmax[:, None] * direc
    cosang = np.clip(np.abs(np.sum(u * dc, axis=1)), 0.0, 1.0)
    ang2 = np.bincount(comp, weights=length * np.arccos(cosang) ** 2, minlength=n_comp)
    spread_deg = np.rad2deg(np.sqrt(ang2 / wsum))
    straight = np.exp(-(spread_deg / _STRAIGHT_DEG) ** 2)
    return q0, q1, straight


def straight_lines(image, *, min_length_px=None):
    """Long straight lines of an image.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) or (H, W)
        RGB or grey image: uint8, uint16 (scaled by their maximum) or float in [0, 1].
    min_length_px : float, optional
        Shortest line kept, in pixels (after merging).  Default: 5% of the image diagonal.

    Returns
    -------
    lines : ndarray of shape (L, 5), float64
        Rows ``(r0, c0, r1, c1, confidence)``: end points in pixel coordinates (row, col;
        the centre of pixel (0, 0) is (0, 0)) with ``c0 <= c1`` (``r0 < r1`` when
        vertical), and the confidence in [0, 1] (module docstring).  Sorted by decreasing
        length.

    Raises
    ------
    InvalidInputError
        If the image has another shape or dtype, NaNs or (float) values outside
        [0, 1], or ``min_length_px <= 0``.

    Notes
    -----
    The Fast Line Detector finds pieces down to a quarter of ``min_length_px``; pieces are
    merged when their directions differ by less than 2 degrees and either they have the
    same edge polarity, lie within 2 px of each other's line and leave a gap of less than
    2% of the diagonal, or they have opposite polarity, lie within 8 px and overlap over
    half the shorter one (the two sides of a thin dark or bright line become one line, on
    its middle).  The merged line spans the pieces' extreme projections.

    Examples
    --------
    >>> import numpy as np, cv2
    >>> from make3d.core.lines import straight_lines
    >>> img = np.full((120, 160), 200, np.uint8)
    >>> _ = cv2.line(img, (10, 60), (150, 60), 40, 3)
    >>> lines = straight_lines(img)
    >>> len(lines), bool(np.allclose(lines[0, :4], [60, 10, 60, 150], atol=1.5))
    (1, True)
    """
    img = _luma_u8(image)
    H, W = img.shape
    diag = float(np.hypot(H, W))
    if min_length_px is None:
        min_length_px = MIN_LENGTH_FRAC * diag
    if not (np.isfinite(min_length_px) and min_length_px > 0):
        raise InvalidInputError(
            f"min_length_px must be a positive number of pixels, got {min_length_px}")
    piece_min = max(4.0, 0.25 * float(min_length_px))
    fld = cv2.ximgproc.createFastLineDetector(int(np.ceil(piece_min)), 1.414, 50.0, 50.0, 3,
                                              False)
    raw = fld.detect(img)
    if raw is None or len(raw) == 0:
        return np.zeros((0, 5))
    raw = raw.reshape(-1, 4).astype(np.float64)               # (x0, y0, x1, y1) = (col, row)
    p0 = raw[:, [1, 0]]
    p1 = raw[:, [3, 2]]
    good = np.hypot(*(p1 - p0).T) > 0
    p0, p1 = p0[good], p1[good]
    if not p0.size:
        return np.zeros((0, 5))
    q0, q1, straight = _merge_segments(p0, p1, diag)
    length = np.hypot(*(q1 - q0).T)
    keep = length >= min_length_px
    q0, q1, straight, length = q0[keep], q1[keep], straight[keep], length[keep]
    # canonical end-point order: left end first (top end first if vertical)
    swap = (q1[:, 1] < q0[:, 1]) | ((q1[:, 1] == q0[:, 1]) & (q1[:, 0] < q0[:, 0]))
    q0[swap], q1[swap] = q1[swap].copy(), q0[swap].copy()
    conf = (1.0 - np.exp(-length / (LENGTH_SCALE_FRAC * diag))) * straight
    out = np.column_stack([q0, q1, np.clip(conf, 0.0, 1.0)])
    out = out[np.argsort(-length, kind="stable")]
    log.debug("straight_lines: %d pieces -> %d lines >= %.1f px", len(raw), len(out),
              min_length_px)
    return out


def colinear_terms(labels, lines, *, step_px=2.0, side_offset_px=0.0):
    """Co-linearity terms between superpixels met one after another along straight lines.

    Each line is sampled every ``step_px`` or less.  Where consecutive samples fall in
    different superpixels ``a`` then ``b``, two terms are made: ``(i=a, j=b)`` at the first
    sample in ``b`` and ``(i=b, j=a)`` at the last sample in ``a``, both weighted by the
    line's confidence.  For each ordered pair ``(i, j)`` only the term of largest weight
    is kept (ties keep the first in line order).

    Parameters
    ----------
    labels : ndarray of shape (H, W), int
        Fine superpixel labels ``0..K-1``.
    lines : ndarray of shape (L, 5)
        ``(r0, c0, r1, c1, confidence)`` rows as from :func:`straight_lines`; samples
        outside the image are ignored.
    step_px : float, optional
        Largest distance between samples along a line, pixels (> 0).
    side_offset_px : float, optional
        If > 0, walk two tracks parallel to each line at this distance on either side
        instead of the line itself.  Lines found by the detector are image edges, which
        often run along superpixel boundaries; on-line sampling then zig-zags across the
        edge and links the superpixels on its two sides (which may be an occlusion),
        whereas each side track stays on one side.  0 (default) walks the line itself.

    Returns
    -------
    ColinearTerms
        ``(i, j, rows, cols, weight)``, each of shape (T,): int64 superpixel pairs, float64
        point coordinates (pixel ``(rint(rows), rint(cols))`` lies in ``j``) and float64
        weights in [0, 1].  Sorted by ``(i, j)``.

    Raises
    ------
    InvalidInputError
        For a bad label map, lines of another shape or non-finite values, or
        ``step_px <= 0``.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.lines import colinear_terms
    >>> labels = np.repeat(np.arange(3), 10)[None, :].repeat(5, axis=0)   # 3 stripes
    >>> t = colinear_terms(labels, np.array([[2.0, 0.0, 2.0, 29.0, 0.8]]))
    >>> t.i.tolist(), t.j.tolist()
    ([0, 1, 1, 2], [1, 0, 2, 1])
    """
    labels = np.asarray(labels)
    check_shape(labels, ("H", "W"), "labels")
    if not np.issubdtype(labels.dtype, np.integer) or labels.size == 0:
        raise InvalidInputError(
            f"labels must be a non-empty integer label map, got dtype {labels.dtype} "
            f"and shape {labels.shape}")
    if labels.min() < 0:
        raise InvalidInputError(
            f"labels must be superpixel labels 0..K-1, got a minimum of {labels.min()}")
    lines = np.asarray(lines, dtype=np.float64)
    if lines.ndim == 2 and lines.shape[0] == 0:
        lines = lines.reshape(0, 5)
    check_shape(lines, ("L", 5), "lines")
    if not np.isfinite(lines).all():
        raise InvalidInputError("lines contain NaN or infinite values")
    if not (np.isfinite(step_px) and step_px > 0):
        raise InvalidInputError(f"step_px must be a positive number of pixels, got {step_px}")
    if not (np.isfinite(side_offset_px) and side_offset_px >= 0):
        raise InvalidInputError(f"side_offset_px must be >= 0 pixels, got {side_offset_px}")
    H, W = labels.shape
    empty = ColinearTerms(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0),
                          np.zeros(0), np.zeros(0))
    if lines.shape[0] == 0:
        return empty
    p0, p1, conf = lines[:, 0:2], lines[:, 2:4], lines[:, 4]
    if side_offset_px > 0:
        d = p1 - p0
        ln = np.hypot(d[:, 0], d[:, 1])
        nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.where(ln > 0, ln, 1.0)[:, None]
        off = side_offset_px * nrm
        p0 = np.concatenate([p0 + off, p0 - off])
        p1 = np.concatenate([p1 + off, p1 - off])
        conf = np.concatenate([conf, conf])
    length = np.hypot(*(p1 - p0).T)
    n = np.maximum(np.ceil(length / step_px).astype(np.int64) + 1, 2)
    line_id = np.repeat(np.arange(n.size), n)
    k = np.arange(line_id.size) - np.repeat(np.cumsum(n) - n, n)
    frac = k / (n - 1)[line_id]
    rows = p0[line_id, 0] + frac * (p1 - p0)[line_id, 0]
    cols = p0[line_id, 1] + frac * (p1 - p0)[line_id, 1]
    ri, ci = np.rint(rows), np.rint(cols)
    inside = (ri >= 0) & (ri < H) & (ci >= 0) & (ci < W)
    rows, cols, line_id = rows[inside], cols[inside], line_id[inside]
    lab = labels[ri[inside].astype(np.int64), ci[inside].astype(np.int64)].astype(np.int64)
    trans = np.flatnonzero((line_id[1:] == line_id[:-1]) & (lab[1:] != lab[:-1]))
    if trans.size == 0:
        return empty
    a, b = lab[trans], lab[trans + 1]
    w = conf[line_id[trans]]
    ti = np.concatenate([a, b])
    tj = np.concatenate([b, a])
    tr = np.concatenate([rows[trans + 1], rows[trans]])
    tc = np.concatenate([cols[trans + 1], cols[trans]])
    tw = np.concatenate([w, w])
    order = np.lexsort((-tw, tj, ti))                     # by (i, j), then weight desc
    ti, tj, tr, tc, tw = ti[order], tj[order], tr[order], tc[order], tw[order]
    first = np.ones(ti.size, dtype=bool)
    first[1:] = (ti[1:] != ti[:-1]) | (tj[1:] != tj[:-1])
    return ColinearTerms(ti[first], tj[first], tr[first], tc[first], np.clip(tw[first], 0, 1))
