"""Superpixel features (524-d, seed §2.9.1) and boundary features (seed §2.9.2).

:func:`superpixel_features` gives each superpixel of the fine segmentation the Make3D
feature vector ``34 * (4 + 1) * 3 + 14 = 524``; :func:`boundary_features` gives each edge of
the fine superpixel graph the fraction of its boundary pixel pairs that 14 extra
segmentations put in one segment.

Feature layout (``X[:, index]``, see :func:`feature_names` for the names)
-----------------------------------------------------------------------
For scale ``s`` in 0, 1, 2 (fine, medium, coarse segmentation), slot ``q`` in 0..4 (0 = the
segment of scale ``s`` that covers the fine superpixel, i.e. the one with the largest pixel
overlap; 1..4 = that segment's four neighbours at scale ``s`` with the longest shared
boundary, longest first), exponent ``k`` in (2, 4) and filter ``n`` in 0..16
(:data:`make3d.core.filters.FILTER_NAMES`)::

    index = 170 * s + 34 * q + 17 * (k == 4) + n          # 0 .. 509

holds ``log(mean_{p in segment} |F_n(p)|**k + c**k) / k`` with ``c = ENERGY_FLOOR``.  A
segment with fewer than four neighbours repeats its own 34 values in the missing slots.
Indices 510..523 are the 14 shape and location features of the fine superpixel itself, in
the order of :data:`SHAPE_NAMES`:

==================  ==========================================================================
``x_mean``          mean column / (W - 1), in [0, 1] (0 = left)
``y_mean``          mean row / (H - 1), in [0, 1] (0 = top)
``x_p10, x_p90``    10th and 90th percentiles of the column, / (W - 1)
``y_p10, y_p90``    10th and 90th percentiles of the row, / (H - 1)
``area_frac``       pixel count / (H W)
``bbox_width``      bounding-box width / W, in (0, 1]
``bbox_height``     bounding-box height / H, in (0, 1]
``log_aspect``      log(bounding-box height / width)
``eccentricity``    sqrt(1 - l2 / l1) of the second-moment matrix (pixels as unit squares,
                    so a single pixel is round, 0); in [0, 1)
``elong_cos2t``     ``e cos(2 theta)``, ``e sin(2 theta)``: the major-axis orientation theta
``elong_sin2t``     (counter-clockwise from the +column axis, rows pointing up) weighted by
                    the elongation ``e = (l1 - l2) / (l1 + l2)`` in [0, 1).  The weighting
                    keeps them continuous where theta is undefined (round segments give 0, 0)
``n_neighbours``    number of 4-connected neighbouring fine superpixels
==================  ==========================================================================

Choices the seed leaves open (digest §1.16, points 7, 13, 14)
-------------------------------------------------------------
* **Mean, not sum.** ``E(n)`` is the mean of ``|F_n|**k`` over the segment, so that
  superpixels of different sizes are comparable (size enters through ``area_frac``).
* **Compression** ``log(E + c**k) / k``: texture energies span orders of magnitude and
  scale multiplicatively with distance, so a linear model in the log is better posed than in
  the raw energy; dividing by ``k`` makes both exponents the log of an amplitude (an L2 and an
  L4 norm of the response), in the same units.  ``c = 1e-3`` is a floor on the response
  amplitude, a quarter of one 8-bit grey level (a flat patch gives ``log(c)``, not
  ``-inf``).  The ``k = 4`` term is the raw fourth moment, not a normalised kurtosis; the
  regression can form the difference of the two.
* **Scales** are the three segmentations given (fine, medium, coarse), not image pyramids.
"""

import logging

import numpy as np
import scipy.sparse as sp

from make3d.core._checks import check_shape
from make3d.core.filters import FILTER_NAMES
from make3d.errors import InvalidInputError

log = logging.getLogger(__name__)

__all__ = ["FEATURE_DIM", "N_SCALES", "N_NEIGHBOURS", "ENERGY_EXPONENTS", "ENERGY_FLOOR",
           "SHAPE_NAMES", "N_BOUNDARY_SEGMENTATIONS", "feature_names", "superpixel_features",
           "boundary_features"]

N_FILTERS = len(FILTER_NAMES)
N_SCALES = 3
N_NEIGHBOURS = 4
ENERGY_EXPONENTS = (2, 4)
#: Response-amplitude floor ``c`` in ``log(E + c**k) / k``.
ENERGY_FLOOR = 1e-3
SHAPE_NAMES = ("x_mean", "y_mean", "x_p10", "x_p90", "y_p10", "y_p90", "area_frac",
               "bbox_width", "bbox_height", "log_aspect", "eccentricity", "elong_cos2t",
               "elong_sin2t", "n_neighbours")
_N_ENERGY = N_FILTERS * len(ENERGY_EXPONENTS)                  # 34
_PER_SCALE = _N_ENERGY * (1 + N_NEIGHBOURS)                    # 170
#: Length of a superpixel feature vector: 34 * (4 + 1) * 3 + 14.
FEATURE_DIM = _PER_SCALE * N_SCALES + len(SHAPE_NAMES)         # 524
#: Number of boundary segmentations in the Make3D pipeline (2 scales x 7 properties).
N_BOUNDARY_SEGMENTATIONS = 14
_SLOT_NAMES = ("self",) + tuple(f"nb{q}" for q in range(1, N_NEIGHBOURS + 1))
_SCALE_NAMES = ("fine", "medium", "coarse")


def feature_names():
    """Names of the 524 superpixel features, in column order of :func:`superpixel_features`.

    Returns
    -------
    names : list of str
        ``"{scale}_{slot}_{filter}_k{k}"`` for the energies (e.g. ``"fine_self_L3E3_Y_k2"``,
        ``"coarse_nb4_edge150_Y_k4"``), then the 14 :data:`SHAPE_NAMES`.

    Examples
    --------
    >>> from make3d.core.features import feature_names
    >>> names = feature_names()
    >>> len(names), names[0], names[170], names[-1]
    (524, 'fine_self_L3L3_Y_k2', 'medium_self_L3L3_Y_k2', 'n_neighbours')
    """
    names = [f"{sc}_{slot}_{f}_k{k}" for sc in _SCALE_NAMES for slot in _SLOT_NAMES
             for k in ENERGY_EXPONENTS for f in FILTER_NAMES]
    return names + list(SHAPE_NAMES)


# ---------------------------------------------------------------------------- helpers

def _check_labels(labels, shape, name):
    """Validate an integer label map of ``shape``; returns (flat int64 labels, K)."""
    labels = np.asarray(labels)
    if labels.shape != tuple(shape):
        raise InvalidInputError(
            f"{name} must have the image shape {tuple(shape)}, got {labels.shape}; "
            f"segment the same image the responses were computed on")
    if not np.issubdtype(labels.dtype, np.integer):
        raise InvalidInputError(
            f"{name} must hold integer superpixel labels 0..K-1, got dtype {labels.dtype}")
    lo, hi = int(labels.min()), int(labels.max())
    if lo < 0:
        raise InvalidInputError(
            f"{name} must hold labels 0..K-1, got a minimum of {lo}; relabel it "
            f"(make3d.core.superpixels.relabel or skimage.segmentation.relabel_sequential)")
    if hi >= labels.size:
        raise InvalidInputError(
            f"{name} must hold labels 0..K-1 with K <= the number of pixels ({labels.size}), "
            f"got a maximum of {hi}; relabel it sequentially "
            f"(make3d.core.superpixels.relabel or skimage.segmentation.relabel_sequential)")
    return labels.reshape(-1).astype(np.int64, copy=False), hi + 1


def _compact(key, weights=None):
    """Renumber the distinct values of the non-negative int array ``key`` as 0..R-1.

    Returns (new ids (same shape as key), the distinct keys in increasing order, their
    total weight or count).  An argsort by sorting ``key`` packed with the position in one
    int64 (np.sort is SIMD-fast; np.argsort and np.unique are several times slower).
    """
    n = key.size
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    bits = max(int(n - 1).bit_length(), 1)
    if int(key.max()) < 2 ** (62 - bits):
        packed = np.sort((key.astype(np.int64) << bits) | np.arange(n, dtype=np.int64))
        srt = packed >> bits
        pos = packed & ((1 << bits) - 1)
        new = np.ones(n, dtype=bool)
        new[1:] = srt[1:] != srt[:-1]
        inv = np.empty(n, dtype=np.int64)
        inv[pos] = np.cumsum(new) - 1
        uniq = srt[new]
    else:
        uniq = _sorted_unique(key)
        inv = np.searchsorted(uniq, key)
    cnt = np.bincount(inv, weights=weights, minlength=uniq.size)
    return inv, uniq, cnt


def _narrow(key, n_keys):
    """``key`` as int32 when all keys fit (np.sort is several times faster on int32)."""
    return key.astype(np.int32) if n_keys < 2 ** 31 else key


def _sorted_unique(key):
    """Distinct values of an int array in increasing order (np.sort is SIMD-fast)."""
    srt = np.sort(key)
    keep = np.ones(srt.size, dtype=bool)
    keep[1:] = srt[1:] != srt[:-1]
    return srt[keep]


def _adjacency(lab2d, K):
    """4-connected adjacency of a label map: (edges (E, 2) int64 with i < j, lengths (E,))."""
    left, right, up, down = lab2d[:, :-1], lab2d[:, 1:], lab2d[:-1, :], lab2d[1:, :]
    mh, mv = left != right, up != down
    a = np.concatenate([left[mh], up[mv]]).astype(np.int64)
    b = np.concatenate([right[mh], down[mv]]).astype(np.int64)
    key = np.minimum(a, b) * K + np.maximum(a, b)
    key = np.sort(_narrow(key, K * K))
    if key.size == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
    first = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
    keys = key[first]
    cnt = np.diff(np.append(first, key.size))
    keys = keys.astype(np.int64)
    return np.stack([keys // K, keys % K], axis=1), cnt.astype(np.int64)


def _graph_adjacency(graph, K, s):
    """Edges and boundary lengths from a SuperpixelGraph-like object (edges, edge_length)."""
    try:
        edges = np.asarray(graph.edges, dtype=np.int64).reshape(-1, 2)
        length = np.asarray(graph.edge_length, dtype=np.int64).reshape(-1)
    except AttributeError:
        raise InvalidInputError(
            f"graphs[{s}] must have 'edges' (E, 2) and 'edge_length' (E,) like "
            f"make3d.core.superpixels.SuperpixelGraph, got {type(graph).__name__}") from None
    if length.shape[0] != edges.shape[0]:
        raise InvalidInputError(
            f"graphs[{s}] has {edges.shape[0]} edges but {length.shape[0]} edge lengths")
    if edges.size and (edges.min() < 0 or edges.max() >= K):
        raise InvalidInputError(
            f"graphs[{s}] has edge labels outside 0..{K - 1}; build it from segmentations[{s}]")
    return edges, length


def _regions(labs, Ks, W):
    """Intersections of the segmentations ("regions"), numbered 0..R-1, and their moments.

    The work is done on runs: maximal stretches of one image row over which no label
    changes (a few per superpixel and row), so only run heads are sorted and searched.

    Returns
    -------
    jreg : (N,) int64
        Region of each pixel (raster order).
    reg_lab : list of (R,) int64
        Label of each region at each scale.
    mom : (R, 6) float64
        Exact sums over each region of 1, row, col, row**2, col**2, row*col.
    """
    N = labs[0].size
    change = np.zeros(N, dtype=bool)
    change[::W] = True                                   # runs never wrap onto the next row
    for lab in labs:
        change[1:] |= lab[1:] != lab[:-1]
    head = np.flatnonzero(change)
    n = np.diff(np.append(head, N)).astype(np.float64)
    run_id, keys, _ = _compact(labs[0][head])            # regions so far: fine labels
    reg_lab = [keys]
    for s in range(1, len(labs)):
        run_id, keys, _ = _compact(run_id * Ks[s] + labs[s][head])
        prev = keys // Ks[s]
        reg_lab = [v[prev] for v in reg_lab] + [keys % Ks[s]]
    Rn = reg_lab[0].size
    r = (head // W).astype(np.float64)
    c0 = (head % W).astype(np.float64)
    c1 = c0 + n - 1.0
    sc = n * (c0 + c1) / 2.0
    scc = (c1 * (c1 + 1) * (2 * c1 + 1) - (c0 - 1) * c0 * (2 * c0 - 1)) / 6.0
    per_run = (n, n * r, sc, n * r * r, scc, r * sc)
    mom = np.stack([np.bincount(run_id, weights=w, minlength=Rn) for w in per_run], axis=1)
    return np.repeat(run_id, n.astype(np.int64)), reg_lab, mom


def _top_neighbours(edges, length, K, area, cen_r, cen_c):
    """The ``N_NEIGHBOURS`` neighbours of each segment with the longest shared boundary.

    Ties are broken by label-free keys (larger area, then smaller centroid row, column), so
    the result does not depend on the numbering.  Missing slots hold the segment itself.
    Returns (nbr (K, 4) int64, degree (K,) int64).
    """
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    ln = np.concatenate([length, length])
    order = np.lexsort((cen_c[dst], cen_r[dst], -area[dst], -ln, src))
    src, dst = src[order], dst[order]
    degree = np.bincount(src, minlength=K)
    start = np.concatenate([[0], np.cumsum(degree)[:-1]])
    rank = np.arange(src.size) - start[src]
    keep = rank < N_NEIGHBOURS
    nbr = np.repeat(np.arange(K, dtype=np.int64)[:, None], N_NEIGHBOURS, axis=1)
    nbr[src[keep], rank[keep]] = dst[keep]
    return nbr, degree


def _best_cover(fine, coarse, overlap, K0, area, cen_r, cen_c):
    """For each fine label, the coarse label of largest overlap (label-free tie-breaks)."""
    order = np.lexsort((cen_c[coarse], cen_r[coarse], -area[coarse], -overlap, fine))
    fine, coarse = fine[order], coarse[order]
    first = np.ones(fine.size, dtype=bool)
    first[1:] = fine[1:] != fine[:-1]
    cover = np.zeros(K0, dtype=np.int64)
    cover[fine[first]] = coarse[first]
    return cover


def _sum_by(index, values, K):
    """Row sums of ``values`` (R, C) grouped by ``index`` (R,) into (K, C)."""
    return np.stack([np.bincount(index, weights=v, minlength=K) for v in values.T], axis=1)


def _quantiles(lab0, coord, size, K0, n):
    """10th and 90th percentile, min and max of a pixel coordinate per label, exact.

    Sorting ``label * size + coord`` groups the pixels by label with the coordinate sorted
    inside each group, so quantiles are read off by index.  A quantile ``p`` is the
    smallest coordinate with at least ``p n`` of the segment's pixels at or below it.
    """
    x = (np.sort(_narrow(lab0 * size + coord, K0 * size)) % size).astype(np.float64)
    ni = n.astype(np.int64)
    start = np.concatenate([[0], np.cumsum(ni)[:-1]])
    last = np.maximum(start + ni - 1, 0)
    out = []
    for p in (0.1, 0.9):
        k = np.maximum(np.ceil(p * n - 1e-9).astype(np.int64) - 1, 0)
        out.append(x[np.minimum(start + k, last)])
    return out[0], out[1], x[np.minimum(start, last)], x[last]


def _shape_features(lab0, K0, H, W, degree, mom):
    """The 14 shape/location features of each fine superpixel, (K0, 14) float64.

    ``mom`` (K0, 6) holds the sums of 1, row, col, row**2, col**2, row*col per label.
    """
    N = H * W
    out = np.zeros((K0, len(SHAPE_NAMES)))
    n = mom[:, 0]
    ok = n > 0
    nn = np.where(ok, n, 1.0)
    my, mx = mom[:, 1] / nn, mom[:, 2] / nn
    cols = np.tile(np.arange(W, dtype=np.int64), H)
    rows = np.repeat(np.arange(H, dtype=np.int64), W)
    x10, x90, x0, x1 = _quantiles(lab0, cols, W, K0, n)
    y10, y90, y0, y1 = _quantiles(lab0, rows, H, K0, n)
    # pixels as unit squares (+1/12) so that one-pixel-wide segments have finite moments
    vy = np.maximum(mom[:, 3] / nn - my * my, 0.0) + 1.0 / 12.0
    vx = np.maximum(mom[:, 4] / nn - mx * mx, 0.0) + 1.0 / 12.0
    # Orientation in the y-up frame: y = -row, so cov(x, y) = -cov(col, row).
    cxy_up = -(mom[:, 5] / nn - mx * my)
    tr = vx + vy
    root = np.sqrt(0.25 * (vx - vy) ** 2 + cxy_up ** 2)
    l1, l2 = 0.5 * tr + root, np.maximum(0.5 * tr - root, 0.0)
    bw, bh = x1 - x0 + 1.0, y1 - y0 + 1.0
    den_w, den_h = max(W - 1, 1), max(H - 1, 1)
    out[:, 0] = mx / den_w
    out[:, 1] = my / den_h
    out[:, 2], out[:, 3] = x10 / den_w, x90 / den_w
    out[:, 4], out[:, 5] = y10 / den_h, y90 / den_h
    out[:, 6] = n / N
    out[:, 7], out[:, 8] = bw / W, bh / H
    out[:, 9] = np.log(bh / bw)
    out[:, 10] = np.sqrt(np.clip(1.0 - l2 / l1, 0.0, 1.0))
    out[:, 11] = (vx - vy) / tr
    out[:, 12] = 2.0 * cxy_up / tr
    out[:, 13] = degree
    out[~ok] = 0.0
    return out


# ---------------------------------------------------------------------------- public API

def superpixel_features(responses, segmentations, *, graphs=None):
    """The 524-d Make3D feature vector of every fine superpixel.

    Parameters
    ----------
    responses : ndarray of shape (H, W, 17), float
        Filter responses from :func:`make3d.core.filters.filter_bank`.
    segmentations : sequence of 3 ndarrays of shape (H, W), int
        Fine, medium and coarse superpixel label maps, labels ``0..K_s-1``.  The rows of
        the result are the fine superpixels ``0..K-1`` of ``segmentations[0]``
        (``K = max + 1``; a label absent from the map gets floor energies ``log(c)`` at
        every scale and zero shape features).
    graphs : sequence of 3 SuperpixelGraph-like or None, optional
        Precomputed adjacency of each segmentation: anything with ``edges`` ((E, 2) int,
        4-connected neighbours) and ``edge_length`` ((E,) number of 4-neighbour pixel pairs
        across the boundary), e.g. ``make3d.core.superpixels.SuperpixelGraph``.  Entries
        that are None (or ``graphs=None``) are computed here.

    Returns
    -------
    X : ndarray of shape (K, 524), float32
        Features, laid out as the module docstring describes (see also
        :func:`feature_names`); all finite.

    Raises
    ------
    InvalidInputError
        If the shapes disagree, labels are negative or not integers, responses are not
        finite, or a graph does not fit its segmentation.

    Notes
    -----
    Per-segment sums go through the intersection of the three segmentations (each pixel
    is touched once, by one sparse product), found on row runs of constant labels.  At
    640x480 with ~1400 / 1000 / 500 superpixels: about 50 ms, 40 ms with ``graphs``.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.features import superpixel_features
    >>> resp = np.ones((4, 6, 17), np.float32)
    >>> seg = np.repeat([[0, 0, 0, 1, 1, 1]], 4, axis=0)
    >>> X = superpixel_features(resp, [seg, seg, np.zeros_like(seg)])
    >>> X.shape, round(float(X[0, 0]), 6)
    ((2, 524), 0.0)
    """
    resp = np.asarray(responses)
    check_shape(resp, ("H", "W", N_FILTERS), "responses")
    if not np.issubdtype(resp.dtype, np.floating):
        raise InvalidInputError(
            f"responses must be float (from filter_bank), got dtype {resp.dtype}")
    H, W = resp.shape[:2]
    if H < 1 or W < 1:
        raise InvalidInputError(f"responses must be non-empty, got shape {resp.shape}")
    if isinstance(segmentations, np.ndarray) and segmentations.ndim == 3:
        segmentations = list(segmentations)
    if not isinstance(segmentations, (list, tuple)) or len(segmentations) != N_SCALES:
        got = len(segmentations) if isinstance(segmentations, (list, tuple)) else \
            type(segmentations).__name__
        raise InvalidInputError(
            f"segmentations must be a list of {N_SCALES} label maps (fine, medium, coarse), "
            f"got {got}")
    if graphs is None:
        graphs = [None] * N_SCALES
    elif len(graphs) != N_SCALES:
        raise InvalidInputError(
            f"graphs must hold {N_SCALES} entries (one per segmentation, or None), "
            f"got {len(graphs)}")
    labs, Ks = [], []
    for s, seg in enumerate(segmentations):
        lab, K = _check_labels(seg, (H, W), f"segmentations[{s}]")
        labs.append(lab)
        Ks.append(K)
    N = H * W
    R = np.ascontiguousarray(resp.reshape(N, N_FILTERS), dtype=np.float32)

    K0 = Ks[0]
    jreg, reg_lab, mom = _regions(labs, Ks, W)
    Rn = reg_lab[0].size
    reg_n = mom[:, 0]

    # Per-region sums of |F|^2, |F|^4 (one sparse product each) and of the pixel coordinates.
    A = sp.csc_matrix((np.ones(N, np.float32), jreg, np.arange(N + 1)), shape=(Rn, N))
    f = np.square(R)
    s2 = A @ f
    np.square(f, out=f)
    s4 = A @ f
    del f
    reg_sum = np.hstack([s2, s4]).astype(np.float64)          # (Rn, 34)
    if not np.isfinite(reg_sum).all():
        raise InvalidInputError("responses contain NaN or infinite (or > 1e9) values; "
                                "compute them with filter_bank on a finite image")
    reg_r, reg_c = mom[:, 1], mom[:, 2]

    kexp = np.repeat(np.asarray(ENERGY_EXPONENTS, dtype=np.float64), N_FILTERS)
    floor = ENERGY_FLOOR ** kexp
    X = np.empty((K0, FEATURE_DIM), dtype=np.float32)
    degree0 = None
    for s in range(N_SCALES):
        K = Ks[s]
        lab_r = reg_lab[s]
        M = sp.csr_matrix((np.ones(Rn), (lab_r, np.arange(Rn))), shape=(K, Rn))
        area = np.bincount(lab_r, weights=reg_n, minlength=K)
        safe = np.where(area > 0, area, 1.0)
        energy = np.log((M @ reg_sum) / safe[:, None] + floor) / kexp   # (K, 34)
        cen_r = np.bincount(lab_r, weights=reg_r, minlength=K) / safe
        cen_c = np.bincount(lab_r, weights=reg_c, minlength=K) / safe
        if graphs[s] is None:
            edges, length = _adjacency(np.asarray(segmentations[s]), K)
        else:
            edges, length = _graph_adjacency(graphs[s], K, s)
        nbr, degree = _top_neighbours(edges, length, K, area, cen_r, cen_c)
        if s == 0:
            cover = np.arange(K0)
            degree0 = degree
            absent = area == 0
        else:
            # overlap of (fine, scale-s) label pairs, aggregated from the regions
            _, pkeys, pcount = _compact(reg_lab[0] * K + lab_r, weights=reg_n)
            cover = _best_cover(pkeys // K, pkeys % K, pcount, K0, area, cen_r, cen_c)
        slots = np.concatenate([cover[:, None], nbr[cover]], axis=1)      # (K0, 5)
        X[:, s * _PER_SCALE:(s + 1) * _PER_SCALE] = energy[slots].reshape(K0, _PER_SCALE)
        X[absent, s * _PER_SCALE:(s + 1) * _PER_SCALE] = np.tile(np.log(floor) / kexp,
                                                                 1 + N_NEIGHBOURS)
    X[:, N_SCALES * _PER_SCALE:] = _shape_features(labs[0], K0, H, W, degree0,
                                                     _sum_by(reg_lab[0], mom, K0))
    return X


def boundary_features(edges, bnd_edge, bnd_pix_i, bnd_pix_j, boundary_segs):
    """Agreement of the boundary segmentations across each edge of the superpixel graph.

    Parameters
    ----------
    edges : ndarray of shape (E, 2), int
        Edges ``(i, j)`` of the fine superpixel graph (only ``E`` is used).
    bnd_edge : ndarray of shape (P,), int
        Edge index ``0..E-1`` of each boundary pixel pair.
    bnd_pix_i, bnd_pix_j : ndarray of shape (P, 2), int
        ``(row, col)`` of the pair's pixel on the ``i`` side and on the ``j`` side.
    boundary_segs : sequence of M ndarrays of shape (H, W), int
        The boundary segmentations (14 in Make3D: 2 scales x 7 properties).

    Returns
    -------
    eps : ndarray of shape (E, M), float32
        ``eps[e, m]`` is the fraction of edge ``e``'s pixel pairs whose two pixels carry the
        same label in ``boundary_segs[m]``: 1 means segmentation ``m`` sees no boundary
        there, 0 a boundary along the whole sampled edge.  An edge with no pixel pairs gets
        0.5 (no evidence).

    Raises
    ------
    InvalidInputError
        If shapes disagree, an edge index or pixel lies out of range, or a segmentation has
        another size than the others.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.features import boundary_features
    >>> seg = np.array([[0, 0, 1, 1]] * 2)
    >>> eps = boundary_features(np.array([[0, 1]]), np.array([0, 0]),
    ...                         np.array([[0, 1], [1, 0]]), np.array([[0, 2], [1, 1]]),
    ...                         [seg, np.zeros_like(seg)])
    >>> eps.tolist()
    [[0.5, 1.0]]
    """
    edges = np.asarray(edges)
    check_shape(edges, ("E", 2), "edges")
    E = edges.shape[0]
    bnd_edge = np.asarray(bnd_edge)
    check_shape(bnd_edge, ("P",), "bnd_edge")
    P = bnd_edge.shape[0]
    pi = check_shape(np.asarray(bnd_pix_i), (P, 2), "bnd_pix_i")
    pj = check_shape(np.asarray(bnd_pix_j), (P, 2), "bnd_pix_j")
    for name, arr in (("bnd_edge", bnd_edge), ("bnd_pix_i", pi), ("bnd_pix_j", pj),
                      ("edges", edges)):
        if arr.size and not np.issubdtype(arr.dtype, np.integer):
            raise InvalidInputError(f"{name} must be integer, got dtype {arr.dtype}")
    if P and (bnd_edge.min() < 0 or bnd_edge.max() >= E):
        raise InvalidInputError(
            f"bnd_edge must index edges 0..{E - 1}, got values in "
            f"[{bnd_edge.min()}, {bnd_edge.max()}]; pass the arrays of one SuperpixelGraph")
    segs = list(boundary_segs)
    if not segs:
        return np.zeros((E, 0), dtype=np.float32)
    shape = np.shape(segs[0])
    if len(shape) != 2:
        raise InvalidInputError(f"boundary_segs[0] must be (H, W), got shape {shape}")
    for m, seg in enumerate(segs):
        if np.shape(seg) != shape:
            raise InvalidInputError(
                f"boundary_segs[{m}] has shape {np.shape(seg)}, expected {shape} like "
                f"boundary_segs[0]; all segmentations must be at full image resolution")
    H, W = shape
    for name, pix in (("bnd_pix_i", pi), ("bnd_pix_j", pj)):
        if P and (pix[:, 0].min() < 0 or pix[:, 0].max() >= H
                  or pix[:, 1].min() < 0 or pix[:, 1].max() >= W):
            raise InvalidInputError(
                f"{name} must hold (row, col) inside the {H}x{W} image, got rows "
                f"[{pix[:, 0].min()}, {pix[:, 0].max()}] and cols "
                f"[{pix[:, 1].min()}, {pix[:, 1].max()}]")
    fi = pi[:, 0].astype(np.int64) * W + pi[:, 1]
    fj = pj[:, 0].astype(np.int64) * W + pj[:, 1]
    same = np.empty((P, len(segs)))
    for m, seg in enumerate(segs):
        flat = np.asarray(seg).reshape(-1)
        same[:, m] = flat[fi] == flat[fj]
    count = np.bincount(bnd_edge, minlength=E).astype(np.float64)
    M_ = sp.csr_matrix((np.ones(P), (bnd_edge, np.arange(P))), shape=(E, P))
    agree = M_ @ same
    out = np.full((E, len(segs)), 0.5)
    has = count > 0
    out[has] = agree[has] / count[has, None]
    return out.astype(np.float32)
