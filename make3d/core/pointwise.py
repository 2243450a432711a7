"""The point-wise MRF of Make3D (seed §2.4-2.6): patch features, learning and MAP.

The first Make3D model predicts **natural-log depth** on a regular grid of
rectangular patches with a multiscale MRF, either Gaussian (Eq. 2.1) or
Laplacian (Eq. 2.2).  Everything here works on arrays: the 17 filter responses
of a photo (:func:`make3d.core.filters.filter_bank`) in, a log-depth grid out.
"Depth" is whatever the training truth was (the pipeline trains on range along
the ray); the model does not care.

Choices where the seed is silent (digest open points 4-8, 21)
-------------------------------------------------------------
Grid and scales
    The finest grid has ``grid_shape = (R, C)`` patches covering the whole image
    (default :data:`GRID_SHAPE` = 54 x 72, i.e. 8.9 x 8.9 px patches at
    640 x 480: 3888 patches, under half the seed's 86 x 107 depth maps, which
    keeps the Laplacian MAP near 0.3 s and the Gaussian near 0.05 s).  Scale 2 groups
    3 x 3 patches of scale 1, scale 3 groups 3 x 3 patches of scale 2
    (:data:`GROUP`), so ``R`` and ``C`` must be multiples of 9.  The same grids
    carry the depths of the MRF at each scale.
Multiscale tie
    The hard constraint ``d_i(s+1) = mean of the 5-neighbourhood of scale s``
    (Eq. 2.1) is read with scale ``s+1`` coarser: coarse patch ``I`` is the mean
    of the *centre* patch of its 3 x 3 block and that patch's 4 neighbours (a
    plus shape inside the block).  So ``d(s) = L_s d(1)`` for fixed sparse
    averaging matrices ``L_s`` and the only unknowns are the finest depths.
    (The seed's ``c_2`` in R^{6M} suggests all scales at full resolution; that
    reading would triple the MRF edges for little gain.)
Absolute features (646)
    Per patch and filter ``n``, ``E(n, k) = mean over the patch of |F_n|^k``,
    ``k = 1, 2`` (the seed sums; a mean does not depend on patch size),
    log-compressed as ``x = log(1 + E / eps**k)`` with ``eps`` =
    :data:`FEATURE_EPS` (response units), so ``x >= 0`` (the variance models
    ``v . x`` stay >= 0), ``x = 0`` on a flat patch, and ``x ~ k log(|F| / eps)``
    on a textured one.  The 19 blocks of 34 are, in order: scale 1 self, up,
    down, left, right; the same at scale 2 and scale 3 (the coarse patch that
    holds the patch, and its 4 neighbours); then the 4 column parts (the
    patch's grid column, one patch wide and the full image high, split into 4
    equal vertical parts, top to bottom).  Within a block: the 17 filters with
    ``k = 1``, then the 17 with ``k = 2``.  Neighbours beyond the image border
    repeat the border patch.
Relative features (170 per patch and scale)
    For each filter, the fraction of the patch's pixels whose ``|F_n|`` falls in
    each of 10 bins with the fixed edges :data:`HIST_EDGES`: linear over
    [0, 16] for the intensity average ``L3L3_Y`` (16 is white), linear over
    [4.8, 11.2] around grey (8) for the chroma averages ``L3L3_Cb/Cr``, and
    log-spaced from 0.003 to 3 for the 14 texture and edge filters (which spans
    their 5-95 % range on natural photos).  For the MRF edge between patches
    ``i`` and ``j`` of one scale, ``y_ij = |y_i - y_j|`` (170 values).
Row bands
    ``n_rows`` bands of grid rows (default :data:`N_ROWS` = 9) each have their
    own ``theta_r``, ``v_r`` and ``u_rs``.  An MRF edge belongs to the band of
    the grid row at its centre.
Energies
    Each unordered neighbour pair counts once: the Gaussian energy is
    ``sum_i (d_i - x_i'theta)^2 / (2 s1_i^2) + sum_e (Q d)_e^2 / (2 s2_e^2)``
    and the Laplacian one ``sum_i |d_i - x_i'theta| / l1_i + sum_e |Q d|_e / l2_e``,
    where ``Q`` stacks the 4-neighbour differences of every scale (each scale's
    depths being averages of the finest ones).  The seed's literal double sum
    over ``j in N(i)`` counts each pair twice, which is the same as halving
    every ``s2^2`` or ``l2``.
Learning
    Depths are log depths of patches (:func:`patch_log_depth`); unknown patches
    (NaN) are left out.  ``theta_r`` is fitted on standardised features with a
    penalty ``ridge * ||theta_r - theta_0||^2`` pulling every band towards a
    shared regressor ``theta_0`` (itself penalised towards 0; biases are free),
    with a squared loss for the Gaussian (ridge regression) and an absolute one
    for the Laplacian (L1 regression with the same quadratic pull, by IRLS).
    The ridge is in units of training patches, so it matters on a few images
    and fades on many.  ``theta`` is fitted as a regressor of the data term
    alone (the pairwise term does not depend on it), not through the MRF's
    partition function.  Variance models: Gaussian ``s1^2 = v_r . [x, 1]``
    fitted by NNLS to the squared residuals, ``s2^2 = u_rs . [y_ij, 1]`` to the
    squared true depth differences; Laplacian ``l1 = v_r . [x, 1]`` and
    ``l2 = u_rs . [y_ij, 1]`` fitted by NNLS to the absolute residuals and
    differences: the seed fits them to the *expected* ``|r|``, the ML scale of
    a Laplacian.  (Its text says by LP; an L1 fit estimates the median of
    ``|r|`` instead, and for the heavy-tailed depth differences, most
    neighbours lying on one surface, that is far below the mean: on the 24
    real photos 0.006 against 0.025 at the finest scale, a ratio of 4.1,
    where the data residuals' is about 1.4; the pairwise weights came out
    about 3 times too strong against the data term.)  A constant ``1`` is
    appended to ``x`` and ``y_ij`` so that a constant variance is possible;
    every variance is floored at 1 % of its training mean.  For the Gaussian,
    ``theta`` and ``v`` are refitted ``n_iter`` times, weighting the patches by
    ``1 / s1^2``; the Laplacian is one pass (L1 regression, then the scale
    fits), as in the seed.
Smoothness
    The scale fits treat every patch's data error as independent, but the
    errors of neighbouring patches are strongly correlated, so the MRF as
    fitted can smooth too little.  The model keeps one factor per kind on
    every pairwise weight (``smoothness_<kind>``, 1 = as fitted), chosen with
    the ridge by the held-out error of the MAP itself
    (:func:`make3d.core.training.select_pointwise_regularisation`).  On the
    24 real photos, leave-scene-out at ridge 1e5, the Gaussian's log10 is
    0.1074 at factor 1 and 0.1053 at 8; chosen by inner CV in a nested
    evaluation the gain does not show (0.108 against 0.107).
"""

import collections
from dataclasses import dataclass
import functools
import logging
import math
import os

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg

from make3d.core._checks import check_shape
from make3d.errors import InvalidInputError, ModelError, SolverError

log = logging.getLogger(__name__)

__all__ = ["GRID_SHAPE", "GROUP", "N_SCALES", "N_ROWS", "N_ABSOLUTE", "N_RELATIVE",
           "HIST_EDGES", "FEATURE_EPS", "PointFeatures", "PointwiseModel",
           "pointwise_features", "patch_log_depth", "fit_pointwise", "predict_pointwise",
           "pointwise_energy", "pointwise_depth_map", "held_out_data_term_errors",
           "held_out_map_errors"]

#: Default finest patch grid (rows, cols): 8.9 x 8.9 px patches at 640 x 480.
GRID_SHAPE = (54, 72)
#: Each coarser scale groups GROUP x GROUP patches of the scale below.
GROUP = 3
#: Number of scales (seed: 3).
N_SCALES = 3
#: Default number of image row bands with their own parameters.
N_ROWS = 9
#: Number of filters in the bank.
N_FILTERS = 17
#: Summary statistics per patch: 17 filters x k in {1, 2}.
N_STATS = 2 * N_FILTERS
#: Absolute feature dimension: ((1 + 4) x 3 scales + 4 column parts) x 34.
N_ABSOLUTE = ((1 + 4) * N_SCALES + 4) * N_STATS
#: Histogram bins per filter.
N_BINS = 10
#: Relative (histogram) feature dimension per patch.
N_RELATIVE = N_FILTERS * N_BINS
#: Reference response for the log compression of the summary statistics.
FEATURE_EPS = 0.01
#: Model array format version written by :meth:`PointwiseModel.to_arrays`.
FORMAT_VERSION = 1

_AVERAGE_FILTERS = (0,)       # L3L3 on Y: [0, 16]
_CHROMA_FILTERS = (9, 10)     # L3L3 on Cb, Cr: centred at 8 (grey)


def _default_hist_edges():
    edges = np.tile(np.geomspace(0.003, 3.0, N_BINS - 1), (N_FILTERS, 1))
    edges[list(_AVERAGE_FILTERS)] = 1.6 * np.arange(1, N_BINS)
    edges[list(_CHROMA_FILTERS)] = 8.0 + 0.8 * np.arange(-4, 5)
    edges = edges.astype(np.float32)
    edges.flags.writeable = False
    return edges


#: (17, 9) float32 inner bin edges of the 10-bin histograms of |F_n|, one row per
#: filter (in :data:`make3d.core.filters.FILTER_NAMES` order); bin 0 is
#: ``[0, e_0]``, bin 9 is ``(e_8, inf)``.
HIST_EDGES = _default_hist_edges()

_VAR_FLOOR_FRACTION = 0.01
_MIN_GROUP_SAMPLES = 50


# ----------------------------------------------------------------------------------------
# grids, area averaging and the multiscale MRF structure
# ----------------------------------------------------------------------------------------

def _check_grid(grid_shape):
    try:
        R, C = (int(v) for v in grid_shape)
    except (TypeError, ValueError):
        raise InvalidInputError(
            f"grid_shape must be a pair (rows, cols), got {grid_shape!r}") from None
    step = GROUP ** (N_SCALES - 1)
    if R < step or C < step or R % step or C % step:
        raise InvalidInputError(
            f"grid_shape must be positive multiples of {step} (3 scales, 3 x 3 grouping), "
            f"got {grid_shape!r}; use e.g. {GRID_SHAPE}")
    return R, C


def _scale_shapes(grid_shape):
    R, C = grid_shape
    return [(R // GROUP ** s, C // GROUP ** s) for s in range(N_SCALES)]


@functools.lru_cache(maxsize=16)
def _area_matrix(n_in, n_out):
    """(n_out, n_in) sparse float32 matrix of exact box averages (as cv2.INTER_AREA)."""
    size = n_in / n_out
    lo = np.arange(n_out) * size
    hi = lo + size
    first = np.floor(lo).astype(np.int64)
    last = np.minimum(np.ceil(hi - 1e-9).astype(np.int64), n_in)
    counts = last - first
    rows = np.repeat(np.arange(n_out), counts)
    starts = np.cumsum(counts) - counts
    cols = np.repeat(first, counts) + np.arange(counts.sum()) - np.repeat(starts, counts)
    overlap = (np.minimum(cols + 1, np.repeat(hi, counts))
               - np.maximum(cols, np.repeat(lo, counts)))
    keep = overlap > 0
    return sp.csr_matrix(((overlap[keep] / size).astype(np.float32),
                          (rows[keep], cols[keep])), shape=(n_out, n_in))


def _area_mean(a, out_shape):
    """Box-average an (H, W, K) array onto an (h, w, K) grid (any ratio)."""
    H, W, K = a.shape
    h, w = out_shape
    t = _area_matrix(H, h) @ a.reshape(H, W * K)                  # (h, W*K)
    t = t.reshape(h, W, K).transpose(1, 0, 2).reshape(W, h * K)
    t = _area_matrix(W, w) @ t                                     # (w, h*K)
    return np.ascontiguousarray(t.reshape(w, h, K).transpose(1, 0, 2))


def _block_mean(a, g=GROUP):
    r, c = a.shape[:2]
    return a.reshape(r // g, g, c // g, g, *a.shape[2:]).mean(axis=(1, 3))


def _grid_edges(r, c):
    """4-neighbour pairs of an r x c grid: (a, b) flat indices, horizontal first."""
    idx = np.arange(r * c).reshape(r, c)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    # grid row of the edge centre (in units of this grid's rows)
    row = np.concatenate([np.repeat(np.arange(r, dtype=np.float64), c - 1),
                          np.repeat(np.arange(r - 1, dtype=np.float64) + 0.5, c)])
    return a, b, row


def _tie_matrix(r, c):
    """(r/3 * c/3, r * c) matrix: coarse patch = mean of the plus of its block centre."""
    rr, cc = np.meshgrid(np.arange(r // GROUP), np.arange(c // GROUP), indexing="ij")
    cr, ccol = GROUP * rr + 1, GROUP * cc + 1
    dr = np.array([0, -1, 1, 0, 0])
    dc = np.array([0, 0, 0, -1, 1])
    fine = ((cr.ravel()[:, None] + dr) * c + (ccol.ravel()[:, None] + dc)).ravel()
    coarse = np.repeat(np.arange(rr.size), 5)
    return sp.csr_matrix((np.full(fine.size, 0.2), (coarse, fine)), shape=(rr.size, r * c))


@dataclass(frozen=True)
class _Structure:
    Q: sp.csr_matrix          # (E, M) differences of all scales in terms of d(1)
    lifts: tuple              # L_s (M_s, M): d(s) = L_s d(1)
    edge_a: tuple             # per scale (E_s,) indices into that scale's grid
    edge_b: tuple
    edge_band: tuple          # per scale (E_s,) row band of each edge
    patch_band: np.ndarray    # (M,) row band of each finest patch


@functools.lru_cache(maxsize=16)
def _structure(grid_shape, n_rows):
    shapes = _scale_shapes(grid_shape)
    R, C = grid_shape
    M = R * C
    lifts = [sp.identity(M, format="csr")]
    for s in range(1, N_SCALES):
        lifts.append((_tie_matrix(*shapes[s - 1]) @ lifts[-1]).tocsr())
    Qs, ea, eb, eband = [], [], [], []
    for s, (r, c) in enumerate(shapes):
        a, b, row = _grid_edges(r, c)
        E = a.size
        D = sp.csr_matrix((np.concatenate([np.ones(E), -np.ones(E)]),
                           (np.tile(np.arange(E), 2), np.concatenate([a, b]))),
                          shape=(E, r * c))
        Qs.append(D @ lifts[s])
        f = GROUP ** s
        fine_row = f * row + (f - 1) / 2.0
        band = np.minimum((fine_row * n_rows / R).astype(np.int64), n_rows - 1)
        for arr in (a, b, band):
            arr.flags.writeable = False
        ea.append(a)
        eb.append(b)
        eband.append(band)
    patch_band = np.repeat(np.arange(R) * n_rows // R, C)
    patch_band.flags.writeable = False
    return _Structure(sp.vstack(Qs).tocsr(), tuple(lifts), tuple(ea), tuple(eb),
                      tuple(eband), patch_band)


@functools.lru_cache(maxsize=16)
def _gaussian_cholesky(grid_shape, n_rows):
    """The symbolic Cholesky of the Gaussian MAP system on a grid, and a lock for its buffers.

    ``diag(c1) + Q' diag(c2) Q`` has the sparsity of the grid's ``Q`` whatever the
    image, so the ordering and the supernodes (``make3d.core.l1``'s multifrontal
    Cholesky) are found once, in about 40 ms on the 54 x 72 grid; each image then
    pays only the numeric factorisation and solve (about 12 ms with the terms,
    against 27 ms for SuperLU).  :func:`predict_pointwise` builds it on a grid's
    second solve in a process, so a one-photo command keeps the SuperLU cost.
    """
    import threading

    from make3d.core.l1 import _NormalCholesky

    return _NormalCholesky(_structure(grid_shape, n_rows).Q), threading.Lock()


#: Gaussian MAP solves per grid in this process (the Cholesky structure is built on the second).
_GAUSSIAN_SOLVES = collections.Counter()


def _forget_caches_in_child():
    # a forked child may have copied a lock held by another thread: start afresh
    _gaussian_cholesky.cache_clear()
    _GAUSSIAN_SOLVES.clear()


os.register_at_fork(after_in_child=_forget_caches_in_child)


# ----------------------------------------------------------------------------------------
# features
# ----------------------------------------------------------------------------------------

@dataclass
class PointFeatures:
    """Point-wise MRF features of one image.

    Attributes
    ----------
    absolute : ndarray of shape (M, 646), float32
        Absolute depth features ``x_i`` of the M = R * C finest patches, row-major
        (see the module docstring for the layout). All >= 0.
    relative : list of 3 ndarray of shape (M_s, 170), float32
        Per-patch 10-bin histograms of the 17 ``|F_n|`` at scales 1, 2, 3 (grids
        of R x C, R/3 x C/3, R/9 x C/9 patches), filter-major; each group of 10
        sums to 1.
    grid_shape : tuple of int
        (R, C) of the finest grid.
    """

    absolute: np.ndarray
    relative: list
    grid_shape: tuple

    def edge_features(self):
        """Relative features ``y_ij = |y_i - y_j|`` of every MRF edge.

        Returns
        -------
        list of 3 ndarray of shape (E_s, 170), float32
            One per scale; edges in the order of the MRF's difference matrix
            (horizontal pairs row by row, then vertical pairs).
        """
        st = _structure(tuple(self.grid_shape), 1)
        return [np.abs(y[a] - y[b]) for y, a, b in zip(self.relative, st.edge_a, st.edge_b)]


def pointwise_features(responses, grid_shape=GRID_SHAPE):
    """Absolute (646-d) and relative (histogram) features on a multiscale patch grid.

    Parameters
    ----------
    responses : ndarray of shape (H, W, 17)
        Filter responses of an image (:func:`make3d.core.filters.filter_bank`);
        only ``|responses|`` is used. H >= R and W >= C.
    grid_shape : tuple of int, optional
        (R, C) patches of the finest grid, multiples of 9. The patches tile the
        whole image (fractional pixels are shared by exact area weights).

    Returns
    -------
    PointFeatures

    Raises
    ------
    InvalidInputError
        If ``responses`` is not (H, W, 17), has NaN/inf, is smaller than the grid,
        or ``grid_shape`` is not made of multiples of 9.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.pointwise import pointwise_features
    >>> f = pointwise_features(np.zeros((90, 90, 17), np.float32), (9, 9))
    >>> f.absolute.shape, [r.shape for r in f.relative]
    ((81, 646), [(81, 170), (9, 170), (1, 170)])
    """
    responses = check_shape(responses, ("H", "W", N_FILTERS), "responses")
    R, C = _check_grid(grid_shape)
    H, W = responses.shape[:2]
    if H < R or W < C:
        raise InvalidInputError(
            f"responses of {W}x{H} px are smaller than the {C}x{R} patch grid of the "
            f"point-wise model: it needs an image of at least {C}x{R} px (the plane MRF, "
            f"make3d's default, takes smaller ones; in the library, a smaller grid_shape)")
    a = np.abs(np.asarray(responses, dtype=np.float32))
    if not np.isfinite(a).all():
        raise InvalidInputError("responses contain NaN or infinite values; "
                                "compute them from a finite image")
    shapes = _scale_shapes((R, C))

    # summary statistics: patch means of |F|^k, k = 1, 2, then coarser scales by 3x3 blocks
    powers = np.concatenate([a, a * a], axis=2)                             # (H, W, 34)
    stats = [_area_mean(powers, (R, C))]                                     # (R, C, 34)
    for _ in range(1, N_SCALES):
        stats.append(_block_mean(stats[-1]))
    column = _area_mean(powers, (4, C))                                      # (4, C, 34)
    del powers

    kexp = np.repeat(np.array([1.0, 2.0], dtype=np.float32), N_FILTERS)

    def compress(e):
        return np.log1p(e / FEATURE_EPS ** kexp)

    blocks = []
    for s, e in enumerate(stats):
        x = compress(e)
        p = np.pad(x, ((1, 1), (1, 1), (0, 0)), mode="edge")
        nb = np.concatenate([x, p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]], axis=2)
        f = GROUP ** s
        blocks.append(np.repeat(np.repeat(nb, f, axis=0), f, axis=1))
    col = compress(column).transpose(1, 0, 2).reshape(1, C, 4 * N_STATS)
    blocks.append(np.broadcast_to(col, (R, C, 4 * N_STATS)))
    absolute = np.concatenate(blocks, axis=2).reshape(R * C, N_ABSOLUTE).astype(np.float32)

    # histograms: fraction of pixels above each edge, one filter at a time (17 passes)
    above = np.empty((R, C, N_FILTERS, N_BINS - 1), dtype=np.float32)
    for n in range(N_FILTERS):
        an = np.ascontiguousarray(a[:, :, n])
        planes = np.stack([an > e for e in HIST_EDGES[n]], axis=2).astype(np.float32)
        above[:, :, n] = _area_mean(planes, (R, C))
    hist = np.empty((R, C, N_FILTERS, N_BINS), dtype=np.float32)
    hist[..., 0] = 1.0 - above[..., 0]
    hist[..., 1:-1] = above[..., :-1] - above[..., 1:]
    hist[..., -1] = above[..., -1]
    np.clip(hist, 0.0, 1.0, out=hist)
    relative = [hist.reshape(R * C, N_RELATIVE)]
    h = hist
    for s in range(1, N_SCALES):
        h = _block_mean(h)
        relative.append(h.reshape(shapes[s][0] * shapes[s][1], N_RELATIVE).astype(np.float32))
    return PointFeatures(absolute=absolute, relative=relative, grid_shape=(R, C))


def patch_log_depth(depth, grid_shape=GRID_SHAPE, *, min_valid=0.5):
    """Natural log of depth per patch: the mean of ``log(depth)`` over the patch.

    Parameters
    ----------
    depth : ndarray of shape (H, W)
        Metres; NaN, inf or <= 0 mean unknown. Any resolution covering the image.
    grid_shape : tuple of int, optional
        (R, C) patches.
    min_valid : float, optional
        A patch with less than this fraction of valid pixels is NaN.

    Returns
    -------
    log_depth : ndarray of shape (R, C), float32
        Natural log of metres; NaN where unknown.

    Raises
    ------
    InvalidInputError
        If ``depth`` is not 2-D or smaller than the grid.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.pointwise import patch_log_depth
    >>> round(float(patch_log_depth(np.full((18, 18), np.e), (9, 9))[0, 0]), 6)
    1.0
    """
    depth = check_shape(depth, ("H", "W"), "depth")
    R, C = int(grid_shape[0]), int(grid_shape[1])
    if depth.shape[0] < R or depth.shape[1] < C:
        raise InvalidInputError(
            f"depth of {depth.shape[1]}x{depth.shape[0]} is smaller than the {C}x{R} grid; "
            f"use a smaller grid_shape")
    d = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    logd = np.log(np.where(valid, d, 1.0))
    stack = np.stack([np.where(valid, logd, 0.0), valid], axis=2).astype(np.float32)
    m = _area_mean(stack, (R, C))
    frac = m[..., 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = m[..., 0] / frac
    out[~(frac >= min_valid) | (frac <= 0)] = np.nan
    return out.astype(np.float32)


# ----------------------------------------------------------------------------------------
# model
# ----------------------------------------------------------------------------------------

_KINDS = ("gaussian", "laplacian")


@dataclass
class PointwiseModel:
    """Parameters of the point-wise Gaussian and/or Laplacian MRF.

    ``theta`` maps the raw 646 absolute features (plus a trailing bias) to
    natural-log depth; the variance models map ``[x, 1]`` (647) and
    ``[y_ij, 1]`` (171) to ``s1^2`` / ``s2^2`` (Gaussian) or ``l1`` / ``l2``
    (Laplacian), floored at ``floor_*``. A kind that was not fitted has ``None``.

    Attributes
    ----------
    grid_shape : tuple of int
        (R, C) finest patch grid the model was trained on.
    n_rows : int
        Number of row bands.
    theta_gaussian, theta_laplacian : ndarray of shape (n_rows, 647), float64
        Regressors per band, bias last.
    v_gaussian, v_laplacian : ndarray of shape (n_rows, 647), float64, >= 0
        Data-term variance (scale) models.
    u_gaussian, u_laplacian : ndarray of shape (n_rows, 3, 171), float64, >= 0
        Pairwise variance (scale) models per band and scale, bias last.
    floor_gaussian, floor_laplacian : ndarray of shape (4,), float64
        Floors of the data term and of the pairwise terms at scales 1-3.
    stereo_weight : float
        Factor on the stereo term when the Laplacian model is fused with
        stereo (Eq. 3.2, :func:`make3d.core.stereo.fuse_pointwise_grid`):
        learned on stereo training pairs by
        :func:`make3d.core.stereo.fit_stereo_weight`; 1 (the term as the
        seed's sigma_g gives it) for a model trained without stereo pairs.
    smoothness_gaussian, smoothness_laplacian : float
        Factor on every pairwise weight of that kind's MRF (>= 0): 1 is the
        MRF as its scale fits give it; chosen by held-out MAP error
        (:func:`make3d.core.training.select_pointwise_regularisation`),
        because the data term's scales, fitted on training residuals, do not
        know that neighbouring patches' errors are correlated.  1 in models
        from before it was learned.
    """

    grid_shape: tuple
    n_rows: int
    theta_gaussian: np.ndarray = None
    v_gaussian: np.ndarray = None
    u_gaussian: np.ndarray = None
    floor_gaussian: np.ndarray = None
    theta_laplacian: np.ndarray = None
    v_laplacian: np.ndarray = None
    u_laplacian: np.ndarray = None
    floor_laplacian: np.ndarray = None
    stereo_weight: float = 1.0
    smoothness_gaussian: float = 1.0
    smoothness_laplacian: float = 1.0

    def __post_init__(self):
        self.grid_shape = _check_grid(self.grid_shape)
        self.stereo_weight = float(self.stereo_weight)
        if not (math.isfinite(self.stereo_weight) and self.stereo_weight > 0):
            raise InvalidInputError(f"stereo_weight must be a positive number, got "
                                    f"{self.stereo_weight}")
        for kind in _KINDS:
            v = float(getattr(self, f"smoothness_{kind}"))
            if not (math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"smoothness_{kind} must be a number >= 0, got {v}")
            setattr(self, f"smoothness_{kind}", v)
        self.n_rows = int(self.n_rows)
        if not 1 <= self.n_rows <= self.grid_shape[0]:
            raise InvalidInputError(
                f"n_rows must be in [1, {self.grid_shape[0]}] (the grid rows), got {self.n_rows}")
        shapes = {"theta": (self.n_rows, N_ABSOLUTE + 1), "v": (self.n_rows, N_ABSOLUTE + 1),
                  "u": (self.n_rows, N_SCALES, N_RELATIVE + 1), "floor": (N_SCALES + 1,)}
        for kind in _KINDS:
            arrays = [getattr(self, f"{p}_{kind}") for p in shapes]
            if all(x is None for x in arrays):
                continue
            for p, want in shapes.items():
                x = getattr(self, f"{p}_{kind}")
                if x is None or np.shape(x) != want:
                    raise InvalidInputError(
                        f"{p}_{kind} must have shape {want}, got "
                        f"{None if x is None else np.shape(x)}; give all four {kind} arrays")
                x = np.asarray(x, dtype=np.float64)
                if not np.isfinite(x).all():
                    raise InvalidInputError(f"{p}_{kind} contains NaN or infinite values")
                setattr(self, f"{p}_{kind}", x)
        if not self.kinds:
            raise InvalidInputError("a PointwiseModel needs the gaussian or laplacian arrays")

    @property
    def kinds(self):
        """Tuple of the fitted kinds, among ``("gaussian", "laplacian")``."""
        return tuple(k for k in _KINDS if getattr(self, f"theta_{k}") is not None)

    def to_arrays(self):
        """All parameters as a flat dict of ndarrays (for an ``.npz``).

        Returns
        -------
        dict of str to ndarray
            Keys ``format_version``, ``grid_shape``, ``n_rows``, ``hist_edges``,
            ``feature_eps``, ``stereo_weight`` and
            ``{theta,v,u,floor,smoothness}_{gaussian,laplacian}`` for the fitted kinds.
        """
        out = {"format_version": np.array(FORMAT_VERSION, dtype=np.int64),
               "grid_shape": np.array(self.grid_shape, dtype=np.int64),
               "n_rows": np.array(self.n_rows, dtype=np.int64),
               "hist_edges": np.array(HIST_EDGES),
               "feature_eps": np.array(FEATURE_EPS, dtype=np.float64),
               "stereo_weight": np.array(self.stereo_weight, dtype=np.float64)}
        for kind in self.kinds:
            for p in ("theta", "v", "u", "floor"):
                out[f"{p}_{kind}"] = np.array(getattr(self, f"{p}_{kind}"))
            out[f"smoothness_{kind}"] = np.array(getattr(self, f"smoothness_{kind}"),
                                                 dtype=np.float64)
        return out

    @classmethod
    def from_arrays(cls, d):
        """Rebuild a model from :meth:`to_arrays` output.

        Parameters
        ----------
        d : mapping of str to array_like

        Returns
        -------
        PointwiseModel

        Raises
        ------
        ModelError
            If keys are missing, the format version differs, the features were
            defined differently (histogram edges, eps), or shapes do not fit.
        """
        try:
            version = int(np.asarray(d["format_version"]))
            grid = tuple(int(v) for v in np.asarray(d["grid_shape"]))
            n_rows = int(np.asarray(d["n_rows"]))
            edges = np.asarray(d["hist_edges"])
            eps = float(np.asarray(d["feature_eps"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"point-wise model arrays are incomplete or corrupt ({exc!r}); "
                             f"retrain with `make3d train`") from None
        if version != FORMAT_VERSION:
            raise ModelError(f"point-wise model format {version}, expected {FORMAT_VERSION}; "
                             f"retrain with `make3d train`")
        if edges.shape != HIST_EDGES.shape or not np.allclose(edges, HIST_EDGES) \
                or not np.isclose(eps, FEATURE_EPS):
            raise ModelError("the point-wise model was trained with other feature settings "
                             "(histogram edges or eps); retrain with `make3d train`")
        kw = {}
        # absent in models from before they were learned: the defaults (1)
        for key in ("stereo_weight",) + tuple(f"smoothness_{k}" for k in _KINDS):
            if key in d:
                try:
                    kw[key] = float(np.asarray(d[key]))
                except (TypeError, ValueError) as exc:
                    raise ModelError(f"point-wise model {key} is corrupt ({exc!r}); "
                                     f"retrain with `make3d train`") from None
        for kind in _KINDS:
            for p in ("theta", "v", "u", "floor"):
                key = f"{p}_{kind}"
                if key in d:
                    kw[key] = np.asarray(d[key], dtype=np.float64)
        try:
            return cls(grid_shape=grid, n_rows=n_rows, **kw)
        except InvalidInputError as exc:
            raise ModelError(f"point-wise model arrays are inconsistent: {exc}; "
                             f"retrain with `make3d train`") from None


# ----------------------------------------------------------------------------------------
# learning
# ----------------------------------------------------------------------------------------

class _NNLS:
    """Repeated ``argmin ||A x - b||, x >= 0`` with one ``A`` and many ``b``.

    When ``A`` is tall, the problem is reduced once to the (n x n) triangular
    factor of ``A'A`` (same minimiser), which makes each solve cheap.
    """

    def __init__(self, A):
        import scipy.linalg  # fitting only: not imported for a prediction (0.1-0.2 s)

        N, n = A.shape
        self.A, self.L = A, None
        if N > 2 * n:
            G = A.T @ A
            G[np.diag_indices(n)] += 1e-10 * (np.trace(G) / n + 1e-300)
            try:
                self.L = scipy.linalg.cholesky(G, lower=True)
            except np.linalg.LinAlgError:
                self.L = None

    def __call__(self, b):
        import scipy.linalg
        import scipy.optimize

        A = self.A
        if self.L is not None:
            A, b = self.L.T, scipy.linalg.solve_triangular(self.L, self.A.T @ b, lower=True)
        x, _ = scipy.optimize.nnls(A, b, maxiter=50 * A.shape[1])
        return x


def _l1(A, b, w=None, **kw):
    from make3d.core.l1 import solve_weighted_l1

    res = solve_weighted_l1(A, b, w, **kw)
    if not np.all(np.isfinite(res.x)):
        raise SolverError(f"L1 solver ({res.method}) returned a non-finite solution, "
                          f"status {res.status!r}", status=res.status)
    return res


def _ridge_solve(Z, y, w, lam, prior):
    """argmin sum w (Z t + b - y)^2 + lam ||t - prior||^2 over (t, b); returns [t, b].

    Primal (D x D) normal equations when N >= D, else the dual (N x N) form
    ``t = prior + Z' a / lam`` with ``(Z Z' / lam + W^-1) a = y - Z prior - b``.
    """
    import scipy.linalg

    N, D = Z.shape
    lam = max(lam, 1e-9 * N)
    if N >= D:
        A = np.hstack([Z, np.ones((N, 1))])
        G = (A * w[:, None]).T @ A
        G[np.arange(D), np.arange(D)] += lam
        G[D, D] += 1e-9 * max(G[D, D], 1.0)
        g = A.T @ (w * y)
        g[:D] += lam * prior
        return scipy.linalg.solve(G, g, assume_a="pos")
    K = Z @ Z.T / lam
    K[np.diag_indices(N)] += 1.0 / w
    cho = scipy.linalg.cho_factor(K)
    r = y - Z @ prior
    k_r = scipy.linalg.cho_solve(cho, r)
    k_1 = scipy.linalg.cho_solve(cho, np.ones(N))
    b = k_r.sum() / k_1.sum()
    alpha = k_r - b * k_1
    return np.concatenate([prior + Z.T @ alpha / lam, [b]])


def _fit_theta(Z, y, w, band, n_rows, ridge, loss, global_idx):
    """theta_0 on the samples ``global_idx``, then theta_r pulled towards theta_0 per band.

    Z standardised (N, D); returns (n_rows, D + 1) with bias last.  Both losses
    take the same quadratic pull ``ridge ||t - prior||^2`` (the Laplacian's is
    the MAP of theta under Laplacian residuals and a Gaussian prior: an L1
    pull set most coefficients exactly to the prior at the strengths that
    suit the Gaussian, and held out its MAP was worse).
    """
    N, D = Z.shape
    w = w / w.mean()

    def solve(idx, prior, lam):
        Zi, yi, wi = Z[idx], y[idx], w[idx]
        if loss == "l2":
            return _ridge_solve(Zi, yi, wi, lam, prior)
        # dense L1 regression (a few hundred columns): IRLS on the normal equations is
        # much faster here than the sparse LP solvers built for the MRF
        from make3d.core.learning import l1_regression

        A = np.hstack([Zi, np.ones((len(idx), 1))])
        return l1_regression(A, yi, wi, ridge=np.append(np.full(D, lam), 0.0),
                             prior=np.append(prior, 0.0))

    theta0 = solve(global_idx, np.zeros(D), ridge)
    theta = np.tile(theta0, (n_rows, 1))
    for r in range(n_rows):
        idx = np.flatnonzero(band == r)
        if idx.size:
            theta[r] = solve(idx, theta0[:D], ridge)
    return theta


class _ScaleFitter:
    """Nonnegative least-squares fits ``target ~ [F, 1] . v`` per group, pooled where a
    group is thin: the expected squared residual (Gaussian variances) or the expected
    absolute residual (Laplacian scales).  Factorisations are kept between calls.
    """

    def __init__(self, F, group, n_groups):
        self.F = F
        self.idx = [np.flatnonzero(group == g) for g in range(n_groups)]
        self.cache = {}

    def _design(self, idx):
        return np.hstack([self.F[idx].astype(np.float64), np.ones((idx.size, 1))])

    def _fit(self, key, idx, target):
        if key not in self.cache:
            self.cache[key] = _NNLS(self._design(idx))
        return self.cache[key](target[idx])

    def __call__(self, target):
        out = np.zeros((len(self.idx), self.F.shape[1] + 1))
        if target.size == 0:
            return out
        pooled = None
        for g, idx in enumerate(self.idx):
            if idx.size >= _MIN_GROUP_SAMPLES:
                out[g] = self._fit(g, idx, target)
            else:
                if pooled is None:
                    pooled = self._fit("all", np.arange(target.size), target)
                out[g] = pooled
        return out


def _band_dot(F, coef, band):
    """``F[i] . coef[band[i], :-1] + coef[band[i], -1]`` for every row, float64."""
    out = np.empty(F.shape[0])
    for r in np.unique(band):                       # a loop over row bands only
        m = band == r
        out[m] = F[m] @ coef[r, :-1] + coef[r, -1]
    return out


def _subsample(groups, n_groups, cap, rng):
    """Indices keeping at most ``cap`` random members of each group, sorted."""
    keep = []
    for g in range(n_groups):
        idx = np.flatnonzero(groups == g)
        if idx.size > cap:
            idx = rng.choice(idx, cap, replace=False)
        keep.append(idx)
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, np.int64)


def _training_depths(features_list, log_depth_list, grid):
    """The log-depth maps as flat float64 arrays, checked against the features' grid."""
    R, C = grid
    M = R * C
    depths = []
    for i, (f, d) in enumerate(zip(features_list, log_depth_list)):
        if tuple(f.grid_shape) != grid:
            raise InvalidInputError(
                f"all features must be on the {grid} grid, image {i} is on {f.grid_shape}")
        check_shape(f.absolute, (M, N_ABSOLUTE), f"features_list[{i}].absolute")
        d = np.asarray(d, dtype=np.float64)
        if d.size != M:
            raise InvalidInputError(
                f"log_depth_list[{i}] must have {M} values (grid {R}x{C}), got shape {d.shape}")
        depths.append(d.reshape(M))
    return depths


def _ridges(ridge, kinds, name="ridge"):
    """``{kind: ridge}`` from a number or a dict, checked (``name`` for messages)."""
    if isinstance(ridge, dict):
        missing = [k for k in kinds if k not in ridge]
        if missing:
            raise InvalidInputError(f"{name} has no value for {', '.join(missing)}")
        out = {k: ridge[k] for k in kinds}
    else:
        out = {k: ridge for k in kinds}
    for k, r in out.items():
        try:
            r = float(r)
        except (TypeError, ValueError):
            r = -1.0
        if not (np.isfinite(r) and r >= 0):
            raise InvalidInputError(f"{name} must be a number >= 0, got {out[k]!r} ({k})")
        out[k] = r
    return out


def _data_samples(features_list, depths, st, n_rows, max_samples, rng):
    """Data-term samples: features, log depth and row band of known patches, capped per band."""
    M = depths[0].size
    img_id = np.concatenate([np.full(M, i) for i in range(len(depths))])
    patch = np.tile(np.arange(M), len(depths))
    y_all = np.concatenate(depths)
    ok = np.isfinite(y_all)
    if not ok.any():
        raise InvalidInputError("no patch has a known depth; check the training depth maps")
    img_id, patch, y_all = img_id[ok], patch[ok], y_all[ok]
    sel = _subsample(st.patch_band[patch], n_rows, max_samples, rng)
    img_id, patch, y = img_id[sel], patch[sel], y_all[sel]
    X = np.empty((sel.size, N_ABSOLUTE), dtype=np.float32)
    for i in np.unique(img_id):
        m = img_id == i
        X[m] = features_list[i].absolute[patch[m]]
    return X, y, st.patch_band[patch]


def _standardiser(X):
    mean = X.mean(axis=0, dtype=np.float64)
    scale = X.std(axis=0, dtype=np.float64)
    scale[scale < 1e-6] = 1.0
    return mean, scale


def _pairwise_samples(features_list, depths, st, n_rows, max_samples, rng):
    """True |log-depth differences| of MRF edges at every scale, with their features.

    Edges touching an unknown patch are left out; at most ``max_samples``
    random edges per (band, scale).  Returns ``(diffs, feats, groups)`` with
    ``groups = band * N_SCALES + scale``.
    """
    diffs, feats, groups = [], [], []
    for f, d in zip(features_list, depths):
        known = np.isfinite(d)
        d0 = np.where(known, d, 0.0)
        edge_y = f.edge_features()
        for s in range(N_SCALES):
            ds = st.lifts[s] @ d0
            bad = (st.lifts[s] @ (~known).astype(np.float64)) > 0
            a, b = st.edge_a[s], st.edge_b[s]
            m = ~(bad[a] | bad[b])
            diffs.append(np.abs(ds[a] - ds[b])[m])
            feats.append(edge_y[s][m])
            groups.append(st.edge_band[s][m] * N_SCALES + s)
    diffs = np.concatenate(diffs)
    groups = np.concatenate(groups)
    sel = _subsample(groups, n_rows * N_SCALES, max_samples, rng)
    return diffs[sel], np.concatenate(feats)[sel].astype(np.float64), groups[sel]


def _fit_pairwise_scales(pairs, n_rows, kind):
    """u (n_rows, N_SCALES, N_RELATIVE + 1) and the pairwise floors of one kind.

    The expected squared (Gaussian) or absolute (Laplacian) difference: the
    Laplacian's scale is the mean of ``|d_i - d_j|``, as the seed states, so it
    is a least-squares fit too; an L1 (LP) fit would give their median, which
    for these heavy-tailed differences (most neighbours lie on one surface) is
    up to 4 times smaller (module notes).
    """
    diffs, feats, groups = pairs
    power = 2 if kind == "gaussian" else 1
    edge_scale = groups % N_SCALES
    u = np.zeros((n_rows, N_SCALES, N_RELATIVE + 1))
    floors = []
    for s in range(N_SCALES):
        ms = edge_scale == s
        t = diffs[ms] ** power
        u[:, s] = _ScaleFitter(feats[ms], groups[ms] // N_SCALES, n_rows)(t)
        floors.append(_VAR_FLOOR_FRACTION * max(t.mean(), 1e-12) if t.size else 1e-12)
        if not t.size:
            u[:, s, -1] = 1.0
    return u, floors


def _raw_theta(theta, mean, scale):
    """Regressors on standardised features -> on the raw features (bias last)."""
    w = theta[:, :-1] / scale
    return np.hstack([w, (theta[:, -1] - w @ mean)[:, None]])


def _fit_data_term(X, Z, y, band, n_rows, ridge, kind, n_iter, max_samples, rng,
                   scales=True):
    """theta (on standardised features) and the data-term scales v of one kind.

    The Gaussian alternates ``n_iter`` rounds of (theta, variance) fits, each
    weighting the samples by ``1 / s1^2`` of the previous round; the Laplacian
    is fitted in one pass (seed §2.5: two rounds weighted by ``1 / s1`` were
    worse on the 24 real photos, leave-scene-out MAP log10 0.1063 against
    0.1039 at each one's best ridge and smoothness).  ``scales=False`` skips the last
    round's scale fit (returns ``None, None`` for v and its floor).
    """
    loss = "l2" if kind == "gaussian" else "l1"
    power = 2 if kind == "gaussian" else 1
    w = np.ones(y.size)
    v_fitter = _ScaleFitter(X, band, n_rows)   # E r^2 or E |r|: least squares both
    # least squares is cheap on every sample; an L1 fit of 647 dense columns is not
    global_idx = (np.arange(y.size) if loss == "l2" or y.size <= max_samples
                  else np.sort(rng.choice(y.size, max_samples, replace=False)))
    rounds = n_iter if kind == "gaussian" else 1
    v = floor1 = None
    for it in range(rounds):
        theta = _fit_theta(Z, y, w, band, n_rows, ridge, loss, global_idx)
        if not scales and it == rounds - 1:
            break
        res = y - _band_dot(Z, theta, band)
        target = np.abs(res) ** power
        v = v_fitter(target)
        floor1 = _VAR_FLOOR_FRACTION * max(target.mean(), 1e-12)
        var = np.maximum(_band_dot(X, v, band), floor1)
        w = 1.0 / var
        log.debug("%s fit round %d: mean |residual|^%d = %.4g", kind, it, power, target.mean())
    return theta, v, floor1


def fit_pointwise(features_list, log_depth_list, *, kind="both", n_rows=N_ROWS, ridge=10.0,
                  n_iter=2, max_samples=5000, smoothness=1.0, rng=None):
    """Learn the point-wise MRF from images with known log depth (seed §2.5).

    Parameters
    ----------
    features_list : list of PointFeatures
        One per training image, all on the same grid.
    log_depth_list : list of ndarray of shape (M,) or (R, C)
        Natural log of the true depth per finest patch (:func:`patch_log_depth`);
        NaN marks unknown patches, which are left out (and so are the MRF edges
        whose coarse depths they enter).
    kind : {"both", "gaussian", "laplacian"}
        Which model(s) to fit.
    n_rows : int, optional
        Row bands with their own parameters, 1 <= n_rows <= R.
    ridge : float or dict, optional
        Strength of the quadratic penalty pulling each band's regressor towards
        the shared one (and the shared one towards 0), in units of training
        patches, on standardised features, for both kinds; a dict gives one per
        kind (``{"gaussian": 1000, "laplacian": 100}``). Raise it for few
        training scenes: :func:`make3d.core.training.select_pointwise_regularisation`
        chooses it with the smoothness by cross-validation.
    n_iter : int, optional
        Rounds of (theta, data-term variance) fits of the Gaussian, each
        weighting the patches by ``1 / s1^2`` of the previous round (the seed
        needs 2-3). The Laplacian is fitted in one pass, as in the seed.
    max_samples : int, optional
        At most this many random patches per band (and edges per band and
        scale, and patches in the shared L1 regressor's fit) enter each fit,
        to bound time and memory on big training sets.
    smoothness : float or dict, optional
        The model's factor on its pairwise weights (``smoothness_<kind>`` of
        the result), one number or one per kind as for ``ridge``; it does
        not change the fits. :func:`make3d.core.training.select_pointwise_regularisation`
        chooses it by held-out MAP error.
    rng : int or numpy.random.Generator, optional
        For the subsampling.

    Returns
    -------
    PointwiseModel

    Raises
    ------
    InvalidInputError
        If the lists are empty or of different lengths, grids differ, a depth
        array has the wrong size, no patch has a known depth, or an option is
        out of range.
    """
    if kind not in ("both",) + _KINDS:
        raise InvalidInputError(f"kind must be 'both', 'gaussian' or 'laplacian', got {kind!r}")
    kinds = _KINDS if kind == "both" else (kind,)
    features_list = list(features_list)
    log_depth_list = list(log_depth_list)
    if not features_list or len(features_list) != len(log_depth_list):
        raise InvalidInputError(
            f"need as many log-depth maps as feature sets (at least one), got "
            f"{len(features_list)} feature sets and {len(log_depth_list)} depth maps")
    grid = _check_grid(features_list[0].grid_shape)
    R, C = grid
    M = R * C
    if not 1 <= int(n_rows) <= R:
        raise InvalidInputError(f"n_rows must be in [1, {R}] (the grid rows), got {n_rows}")
    n_rows = int(n_rows)
    ridges = _ridges(ridge, kinds)
    smooth = _ridges(smoothness, kinds, "smoothness")
    if n_iter < 1 or max_samples < 1:
        raise InvalidInputError(f"need n_iter >= 1 and max_samples >= 1, got n_iter={n_iter}, "
                                f"max_samples={max_samples}")
    rng = np.random.default_rng(rng)
    st = _structure(grid, n_rows)

    depths = _training_depths(features_list, log_depth_list, grid)

    # --- data-term samples: (image, patch) pairs with known depth, capped per band
    X, y, band = _data_samples(features_list, depths, st, n_rows, max_samples, rng)
    mean, scale = _standardiser(X)
    Z = (X - mean) / scale

    # --- pairwise samples: true depth differences at every scale, capped per (band, scale)
    pairs = _pairwise_samples(features_list, depths, st, n_rows, max_samples, rng)

    out = {}
    for k in kinds:
        theta, v, floor1 = _fit_data_term(X, Z, y, band, n_rows, ridges[k], k, n_iter,
                                          max_samples, rng)
        u, floors = _fit_pairwise_scales(pairs, n_rows, k)
        out[f"theta_{k}"] = _raw_theta(theta, mean, scale)
        out[f"v_{k}"] = v
        out[f"u_{k}"] = u
        out[f"floor_{k}"] = np.array([floor1, *floors])
        out[f"smoothness_{k}"] = smooth[k]
    return PointwiseModel(grid_shape=grid, n_rows=n_rows, **out)


def held_out_data_term_errors(train_features, train_log_depth, test_features, test_log_depth,
                              ridges, *, kind="laplacian", n_rows=N_ROWS, n_iter=2,
                              max_samples=5000, rng=None):
    """Held-out error of the point-wise data term for several ridge strengths.

    Fits theta as :func:`fit_pointwise` does (same samples, standardisation
    and, for the Gaussian, the same reweighting rounds) on the training
    images, once per ridge on the same samples, and scores the prediction
    ``x_i . theta_r`` on every known patch of the test images.

    Parameters
    ----------
    train_features, train_log_depth : list
        As ``features_list`` and ``log_depth_list`` of :func:`fit_pointwise`.
    test_features, test_log_depth : list
        Held-out images, same grid.
    ridges : sequence of float
    kind : {"gaussian", "laplacian"}
    n_rows, n_iter, max_samples, rng
        As for :func:`fit_pointwise`.

    Returns
    -------
    ndarray of shape (len(ridges), len(test_features)), float64
        Mean absolute error of natural log depth over each test image's known
        patches (NaN for an image with none).
    """
    h = _HeldOut(train_features, train_log_depth, test_features, test_log_depth, kind,
                 n_rows, max_samples, rng)
    ridge_list = [_ridges(r, (kind,))[kind] for r in ridges]
    out = np.full((len(ridge_list), len(h.tests)), np.nan)
    for k, ridge in enumerate(ridge_list):
        theta, _, _ = h.fit(ridge, n_iter, scales=False)
        for j, (f, d) in enumerate(zip(test_features, h.tests)):
            known = np.isfinite(d)
            if known.any():
                Zt = (f.absolute[known] - h.mean) / h.scale
                out[k, j] = np.mean(np.abs(_band_dot(Zt, theta, h.st.patch_band[known])
                                           - d[known]))
    return out


class _HeldOut:
    """The training samples of a held-out evaluation, drawn as :func:`fit_pointwise` does."""

    def __init__(self, train_features, train_log_depth, test_features, test_log_depth, kind,
                 n_rows, max_samples, rng):
        if kind not in _KINDS:
            raise InvalidInputError(f"kind must be 'gaussian' or 'laplacian', got {kind!r}")
        if not train_features or len(train_features) != len(train_log_depth) \
                or len(test_features) != len(test_log_depth):
            raise InvalidInputError("need training images, and as many depth maps as feature "
                                    "sets")
        self.kind, self.n_rows, self.max_samples = kind, int(n_rows), max_samples
        self.grid = _check_grid(train_features[0].grid_shape)
        self.st = _structure(self.grid, self.n_rows)
        self.depths = _training_depths(train_features, train_log_depth, self.grid)
        self.seed = np.random.default_rng(rng).integers(2**32)
        self.sample_rng = np.random.default_rng(self.seed)
        self.X, self.y, self.band = _data_samples(train_features, self.depths, self.st,
                                                  self.n_rows, max_samples, self.sample_rng)
        self.mean, self.scale = _standardiser(self.X)
        self.Z = (self.X - self.mean) / self.scale
        self.tests = _training_depths(test_features, test_log_depth, self.grid)

    def fit(self, ridge, n_iter, scales=True):
        """theta, v and floor1 of the data term at ``ridge`` (the same draws for every ridge)."""
        return _fit_data_term(self.X, self.Z, self.y, self.band, self.n_rows, ridge, self.kind,
                              n_iter, self.max_samples,
                              np.random.default_rng(self.seed + 1), scales=scales)


def held_out_map_errors(train_features, train_log_depth, test_features, test_log_depth,
                        ridges, smoothness, *, kind="gaussian", n_rows=N_ROWS, n_iter=2,
                        max_samples=5000, map_solver="fast",
                        rng=None):
    """Held-out error of the point-wise MAP for several ridges and smoothness factors.

    Fits the model of one kind as :func:`fit_pointwise` does on the training
    images, once per ridge (the same samples for every ridge; the pairwise
    scales, which do not depend on the ridge, once), and scores the MAP
    (:func:`predict_pointwise` with each smoothness factor) on every known
    patch of the test images.

    Parameters
    ----------
    train_features, train_log_depth : list
        As ``features_list`` and ``log_depth_list`` of :func:`fit_pointwise`.
    test_features, test_log_depth : list
        Held-out images, same grid.
    ridges : sequence of float
    smoothness : sequence of float
        Factors on the pairwise weights (0: the data term alone).
    kind : {"gaussian", "laplacian"}
    n_rows, n_iter, max_samples, rng
        As for :func:`fit_pointwise`.
    map_solver : {"fast", "highs"}
        The Laplacian MAP's solver.

    Returns
    -------
    ndarray of shape (len(ridges), len(smoothness), len(test_features)), float64
        Mean absolute error of natural log depth over each test image's known
        patches (NaN for an image with none).

    Raises
    ------
    InvalidInputError
        As :func:`held_out_data_term_errors`, or for a negative smoothness.
    SolverError
        If a fit or a MAP solve fails.
    """
    h = _HeldOut(train_features, train_log_depth, test_features, test_log_depth, kind,
                 n_rows, max_samples, rng)
    ridge_list = [_ridges(r, (kind,))[kind] for r in ridges]
    smooth_list = [_ridges(v, (kind,), "smoothness")[kind] for v in smoothness]
    u, floors = _fit_pairwise_scales(
        _pairwise_samples(train_features, h.depths, h.st, h.n_rows, max_samples, h.sample_rng),
        h.n_rows, kind)
    out = np.full((len(ridge_list), len(smooth_list), len(h.tests)), np.nan)
    for k, ridge in enumerate(ridge_list):
        theta, v, floor1 = h.fit(ridge, n_iter)
        model = PointwiseModel(grid_shape=h.grid, n_rows=h.n_rows, **{
            f"theta_{kind}": _raw_theta(theta, h.mean, h.scale), f"v_{kind}": v,
            f"u_{kind}": u, f"floor_{kind}": np.array([floor1, *floors])})
        for j, (f, d) in enumerate(zip(test_features, h.tests)):
            known = np.isfinite(d)
            if not known.any():
                continue
            for i, sm in enumerate(smooth_list):
                pred = predict_pointwise(model, f, method=kind, smoothness=sm,
                                         solver=map_solver).reshape(-1)
                out[k, i, j] = np.mean(np.abs(pred[known] - d[known]))
    return out


# ----------------------------------------------------------------------------------------
# MAP inference
# ----------------------------------------------------------------------------------------

def _terms(model, features, method, smoothness):
    """Naive estimate, data weights c1 (M,), difference matrix Q (E, M), pair weights c2."""
    if method not in _KINDS:
        raise InvalidInputError(f"method must be 'gaussian' or 'laplacian', got {method!r}")
    if method not in model.kinds:
        raise ModelError(f"this point-wise model has no {method} MRF (it has "
                         f"{', '.join(model.kinds)}); retrain it with kind='both'")
    if tuple(features.grid_shape) != model.grid_shape:
        raise InvalidInputError(
            f"features are on a {features.grid_shape} grid but the model wants "
            f"{model.grid_shape}; compute them with pointwise_features(responses, "
            f"model.grid_shape)")
    if not smoothness >= 0:
        raise InvalidInputError(f"smoothness must be >= 0, got {smoothness}")
    R, C = model.grid_shape
    M = R * C
    X = check_shape(features.absolute, (M, N_ABSOLUTE), "features.absolute")
    X = np.asarray(X, dtype=np.float64)
    st = _structure(model.grid_shape, model.n_rows)
    theta = getattr(model, f"theta_{method}")
    v = getattr(model, f"v_{method}")
    u = getattr(model, f"u_{method}")
    floor = getattr(model, f"floor_{method}")
    band = st.patch_band
    d_hat = _band_dot(X, theta, band)
    s1 = np.maximum(_band_dot(X, v, band), floor[0])
    factor = smoothness * getattr(model, f"smoothness_{method}")
    c2 = []
    for s, ys in enumerate(features.edge_features()):
        s2 = np.maximum(_band_dot(ys, u[:, s], st.edge_band[s]), floor[s + 1])
        c2.append(factor / s2)
    return d_hat, 1.0 / s1, st.Q, np.concatenate(c2)


def predict_pointwise(model, features, *, method="gaussian", solver="fast", smoothness=1.0,
                      extra_data=None):
    """MAP log depth of the point-wise MRF (seed §2.6).

    Gaussian: the closed form ``d = (S1^-1 + Q' S2^-1 Q)^-1 S1^-1 X theta``, one
    sparse Cholesky solve of the symmetric system (its structure cached per
    grid).  Laplacian: the LP
    ``min c1'|d - X theta| + c2'|Q d|`` by
    :func:`make3d.core.l1.solve_weighted_l1`.

    Parameters
    ----------
    model : PointwiseModel
    features : PointFeatures
        Of the image, on ``model.grid_shape``.
    method : {"gaussian", "laplacian"}
    solver : {"fast", "highs"}
        L1 method for the Laplacian MAP ("highs" is the exact LP); ignored for
        the Gaussian.
    smoothness : float, optional
        Multiplies every pairwise weight, on top of the model's own factor
        (``model.smoothness_<method>``): 1 = the model as trained, 0 = no
        MRF (the per-patch prediction ``X theta``).
    extra_data : tuple of two ndarray of shape (R, C) or (M,), optional
        ``(target, weight)``: one more data term per finest patch, on the same
        log depth, ``weight * |d - target|`` (Laplacian) or
        ``weight * (d - target)^2 / 2`` (Gaussian), e.g. the stereo term of
        Eq. 3.1/3.2.  ``weight >= 0``; where it is 0 the target is ignored (may
        be NaN).  None (default): the monocular MRF alone.

    Returns
    -------
    log_depth : ndarray of shape (R, C), float32
        Natural log of depth in metres (of the kind the model was trained on).

    Raises
    ------
    InvalidInputError
        If the features do not fit the model or an option is unknown.
    ModelError
        If the model has no parameters for ``method``.
    SolverError
        If the solver fails.
    """
    d_hat, c1, Q, c2 = _terms(model, features, method, smoothness)
    M = d_hat.size
    e_t, e_w = _extra_term(extra_data, M)
    if method == "gaussian":
        # symmetric positive definite (c1 > 0): from a grid's second solve on, a Cholesky
        # on its cached structure; the first, and any that is not positive definite in
        # floating point, by SuperLU
        rhs = c1 * d_hat + e_w * e_t
        key = (tuple(model.grid_shape), model.n_rows)
        _GAUSSIAN_SOLVES[key] += 1
        d = None
        if _GAUSSIAN_SOLVES[key] > 1:
            chol, lock = _gaussian_cholesky(*key)
            with lock:  # the factor's buffers are shared by the calls on this grid
                zero = chol.factor(np.ascontiguousarray(c2[chol.row_order], np.float64),
                                   np.asarray(c1 + e_w, np.float64))
                d = chol.solve(rhs) if zero == 0 else None
        if d is None:
            A = (sp.diags(c1 + e_w) + Q.T @ sp.diags(c2) @ Q).tocsc()
            try:
                d = scipy.sparse.linalg.splu(A, permc_spec="MMD_AT_PLUS_A").solve(rhs)
            except RuntimeError as exc:
                raise SolverError(f"the Gaussian MAP system could not be solved: "
                                  f"{exc}") from None
    else:
        if solver not in ("fast", "highs"):
            raise InvalidInputError(f"solver must be 'fast' or 'highs', got {solver!r}")
        keep = c2 > 0
        ek = np.flatnonzero(e_w > 0)
        if not keep.any() and not ek.size:
            # no pairwise and no extra term: the data term alone, minimised by d_hat
            return d_hat.reshape(model.grid_shape).astype(np.float32)
        A = sp.vstack([sp.identity(M, format="csr"), Q[keep],
                       sp.identity(M, format="csr")[ek]]).tocsr()
        b = np.concatenate([d_hat, np.zeros(int(keep.sum())), e_t[ek]])
        w = np.concatenate([c1, c2[keep], e_w[ek]])
        d = _l1(A, b, w, method=solver, x0=d_hat).x
    if not np.all(np.isfinite(d)):
        raise SolverError(f"the {method} MAP gave non-finite depths")
    return d.reshape(model.grid_shape).astype(np.float32)


def _extra_term(extra_data, M):
    """(target, weight) of an optional extra data term, as (M,) float64 (zeros if None)."""
    if extra_data is None:
        return np.zeros(M), np.zeros(M)
    try:
        t, w = extra_data
    except (TypeError, ValueError):
        raise InvalidInputError("extra_data must be a pair (target, weight)") from None
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    w = np.asarray(w, dtype=np.float64).reshape(-1)
    if t.size != M or w.size != M:
        raise InvalidInputError(f"extra_data target and weight need {M} values (one per "
                                f"finest patch), got {t.size} and {w.size}")
    if not (np.all(np.isfinite(w)) and np.all(w >= 0)):
        raise InvalidInputError("extra_data weights must be finite and >= 0")
    if not np.all(np.isfinite(t[w > 0])):
        raise InvalidInputError("extra_data targets must be finite where the weight is > 0")
    return np.where(w > 0, t, 0.0), w


def pointwise_energy(model, features, log_depth, *, method="gaussian", smoothness=1.0):
    """Energy (negative log-probability up to a constant) of a log-depth grid.

    Gaussian: ``sum c1 (d - X theta)^2 / 2 + sum c2 (Q d)^2 / 2``; Laplacian:
    ``sum c1 |d - X theta| + sum c2 |Q d|`` (``c = 1 / variance`` or ``1 / scale``).

    Parameters
    ----------
    model : PointwiseModel
    features : PointFeatures
    log_depth : ndarray of shape (R, C) or (M,)
        Natural log depth.
    method : {"gaussian", "laplacian"}
    smoothness : float, optional
        As for :func:`predict_pointwise`.

    Returns
    -------
    float

    Raises
    ------
    InvalidInputError, ModelError
        As :func:`predict_pointwise`.
    """
    d_hat, c1, Q, c2 = _terms(model, features, method, smoothness)
    d = np.asarray(log_depth, dtype=np.float64)
    if d.size != d_hat.size:
        raise InvalidInputError(f"log_depth must have {d_hat.size} values, got {d.shape}")
    d = d.reshape(-1)
    r, q = d - d_hat, Q @ d
    if method == "gaussian":
        return float(0.5 * (c1 @ (r * r) + c2 @ (q * q)))
    return float(c1 @ np.abs(r) + c2 @ np.abs(q))


def pointwise_depth_map(log_depth_grid, out_shape):
    """Per-pixel depth from a patch grid of log depth: bilinear upsampling, then exp.

    Parameters
    ----------
    log_depth_grid : ndarray of shape (R, C)
        Natural log depth (metres) per patch; NaN stays NaN locally.
    out_shape : tuple of int
        (H, W) of the output; patch centres map to pixel positions as
        ``cv2.resize`` samples (image corners stay corners).

    Returns
    -------
    depth : ndarray of shape (H, W), float32
        Metres.

    Raises
    ------
    InvalidInputError
        If the grid is not 2-D or ``out_shape`` is not two positive ints.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.pointwise import pointwise_depth_map
    >>> pointwise_depth_map(np.zeros((9, 9), np.float32), (4, 6)).shape
    (4, 6)
    """
    import cv2

    g = check_shape(log_depth_grid, ("R", "C"), "log_depth_grid")
    try:
        H, W = (int(v) for v in out_shape)
    except (TypeError, ValueError):
        raise InvalidInputError(f"out_shape must be (H, W), got {out_shape!r}") from None
    if H < 1 or W < 1:
        raise InvalidInputError(f"out_shape must be positive, got {out_shape!r}")
    up = cv2.resize(np.asarray(g, dtype=np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
    with np.errstate(over="ignore"):
        return np.exp(up).astype(np.float32)
