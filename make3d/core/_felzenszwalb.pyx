# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Compiled kernels for Felzenszwalb-Huttenlocher segmentation and superpixel bookkeeping.

Private module: :mod:`make3d.core.superpixels` owns the public API, the
argument checks and the documentation of the semantics.  The kernels are
Cython, compiled when make3d is installed (no compile on a user's first run),
and release the GIL, so callers may run them from several threads.  Their
arguments must have the dtypes the docstrings give, C-contiguous.

Edge encoding
-------------
The 8-connected grid of an ``H x W`` image has four edge directions per pixel
``p = row * W + col``: right ``(p, p + 1)``, down ``(p, p + W)``, down-right
``(p, p + W + 1)`` and down-left ``(p, p + W - 1)``.  An edge is the int32 code
``p * 4 + direction``.  :func:`edge_keys` packs each edge into one uint64,
``(float32 bits of the cost) << 32 | code``: non-negative float32 values order
like their bit patterns, so ``numpy.sort`` of the packed keys sorts the edges
by cost exactly, ties broken by raster order (deterministic).
"""

import numpy as np

from libc.math cimport sqrtf, NAN, INFINITY
from libc.stdint cimport int32_t, int64_t, uint8_t, uint32_t, uint64_t
from libc.stdlib cimport qsort, malloc, free
from libc.string cimport memcpy

#: Largest pixel count the int32 edge codes can address (4 codes per pixel).
MAX_PIXELS = (2**31 - 1) // 4


cdef inline float _dist(const float[:, :, ::1] img, Py_ssize_t r0, Py_ssize_t c0,
                        Py_ssize_t r1, Py_ssize_t c1, Py_ssize_t n_ch) noexcept nogil:
    cdef float s = 0.0, d
    cdef Py_ssize_t ch
    for ch in range(n_ch):
        d = img[r0, c0, ch] - img[r1, c1, ch]
        s += d * d
    return sqrtf(s)


cdef inline uint64_t _pack(float cost, int64_t code) noexcept nogil:
    cdef uint32_t bits
    memcpy(&bits, &cost, 4)
    return (<uint64_t>bits << 32) | <uint32_t>code


cdef inline int32_t _code(uint64_t key) noexcept nogil:
    return <int32_t><uint32_t>key


cdef inline float _cost(uint64_t key) noexcept nogil:
    cdef uint32_t bits = <uint32_t>(key >> 32)
    cdef float cost
    memcpy(&cost, &bits, 4)
    return cost


def edge_keys(const float[:, :, ::1] img):
    """Packed sort keys of the 8-connected grid edges, weighted by colour distance.

    Parameters
    ----------
    img : ndarray of shape (H, W, C), float32, C-contiguous
        Smoothed image, finite.

    Returns
    -------
    keys : ndarray of shape (E,), uint64
        ``(cost bits) << 32 | code`` per edge in raster order, where cost is
        ``||img[a] - img[b]||_2`` (float32) and ``E = 4HW - 3H - 3W + 2``.
    mean_cost : float
        Mean edge cost (0.0 without edges).
    """
    cdef Py_ssize_t H = img.shape[0], W = img.shape[1], C = img.shape[2]
    cdef Py_ssize_t n_edges = (max(H * (W - 1), 0) + max((H - 1) * W, 0)
                               + 2 * max((H - 1) * (W - 1), 0))
    keys_arr = np.empty(n_edges, np.uint64)
    cdef uint64_t[::1] keys = keys_arr
    cdef double total = 0.0
    cdef float s
    cdef Py_ssize_t r, c, e = 0
    cdef int64_t p4
    with nogil:
        for r in range(H):
            for c in range(W):
                p4 = (r * W + c) * 4
                if c + 1 < W:
                    s = _dist(img, r, c, r, c + 1, C)
                    keys[e] = _pack(s, p4)
                    total += s
                    e += 1
                if r + 1 < H:
                    s = _dist(img, r, c, r + 1, c, C)
                    keys[e] = _pack(s, p4 + 1)
                    total += s
                    e += 1
                    if c + 1 < W:
                        s = _dist(img, r, c, r + 1, c + 1, C)
                        keys[e] = _pack(s, p4 + 2)
                        total += s
                        e += 1
                    if c >= 1:
                        s = _dist(img, r, c, r + 1, c - 1, C)
                        keys[e] = _pack(s, p4 + 3)
                        total += s
                        e += 1
    mean_cost = total / n_edges if n_edges > 0 else 0.0
    return keys_arr, mean_cost


cdef inline int32_t _find(int32_t* parent, int32_t x) noexcept nogil:
    """Root of ``x``; roots hold ``-size``.  Path halving (a one-pass path compression)."""
    cdef int32_t p, gp
    while True:
        p = parent[x]
        if p < 0:
            return x
        gp = parent[p]
        if gp < 0:
            return p
        parent[x] = gp
        x = gp


cdef inline int32_t _link(int32_t* parent, int32_t ra, int32_t rb) noexcept nogil:
    """Join the components of roots ``ra != rb``, union by size; returns the new root."""
    cdef int32_t sa = -parent[ra], sb = -parent[rb], tmp
    if sa < sb:
        tmp = ra
        ra = rb
        rb = tmp
    parent[ra] = -(sa + sb)
    parent[rb] = ra
    return ra


def segment_sorted(const uint64_t[::1] keys, Py_ssize_t n_pix, Py_ssize_t width,
                   const double[::1] thresholds, const int64_t[::1] min_sizes):
    """Felzenszwalb-Huttenlocher merging at several thresholds over one sorted edge list.

    For each scale ``s`` the components start as single pixels.  Edge ``(a, b)``
    of cost ``w``, taken in increasing order, joins the components ``A, B`` of
    its ends when ``w < min(Int(A) + k_s / |A|, Int(B) + k_s / |B|)``, where
    ``Int`` is the largest cost merged into the component so far (the
    per-root threshold is kept in float32, as in scikit-image).  A second pass
    in the same order joins the two sides of any edge while either side has
    fewer than ``min_sizes[s]`` pixels.  Union by size, path halving.

    Parameters
    ----------
    keys : ndarray of shape (E,), uint64
        Output of :func:`edge_keys`, sorted ascending.
    n_pix : int
        ``H * W``.
    width : int
        ``W``.
    thresholds : ndarray of shape (S,), float64
        ``k_s`` in the units of the costs.
    min_sizes : ndarray of shape (S,), int64

    Returns
    -------
    labels : ndarray of shape (S, n_pix), int32
        Labels ``0..K_s-1``, numbered in raster order of first appearance.
    counts : ndarray of shape (S,), int64
        ``K_s``.
    """
    cdef Py_ssize_t n_scales = thresholds.shape[0], n_edges = keys.shape[0]
    if min_sizes.shape[0] != n_scales:
        raise ValueError("min_sizes needs one value per threshold")
    labels_arr = np.empty((n_scales, n_pix), np.int32)
    counts_arr = np.zeros(n_scales, np.int64)
    parent_arr = np.empty(n_pix, np.int32)
    thr_arr = np.empty(n_pix, np.float32)
    small_arr = np.empty(n_pix, np.uint8)
    lab_arr = np.empty(n_pix, np.int32)
    cdef int32_t[:, ::1] labels = labels_arr
    cdef int64_t[::1] counts = counts_arr
    cdef int32_t* parent = NULL
    cdef int32_t[::1] parent_v = parent_arr
    cdef float[::1] thr = thr_arr
    cdef uint8_t[::1] small = small_arr
    cdef int32_t[::1] lab_of = lab_arr
    cdef int32_t offsets[4]
    offsets[0] = <int32_t>1
    offsets[1] = <int32_t>width
    offsets[2] = <int32_t>(width + 1)
    offsets[3] = <int32_t>(width - 1)
    cdef Py_ssize_t s, p, e
    cdef double k
    cdef int64_t m, n_small
    cdef int32_t code, a, b, ra, rb, r, lab, n_lab, sa, sb
    cdef float w
    if n_pix == 0:
        return labels_arr, counts_arr
    # raw pointers in the loops (measured ~8% faster than memoryview indexing)
    parent = &parent_v[0]
    cdef float* th = &thr[0]
    cdef uint8_t* sm = &small[0]
    cdef int32_t* lof = &lab_of[0]
    cdef const uint64_t* kp = &keys[0] if n_edges > 0 else NULL
    cdef int32_t* out
    with nogil:
        for s in range(n_scales):
            k = thresholds[s]
            m = min_sizes[s]
            for p in range(n_pix):
                parent[p] = -1
                th[p] = <float>k
            for e in range(n_edges):
                code = _code(kp[e])
                a = code >> 2
                b = a + offsets[code & 3]
                ra = _find(parent, a)
                rb = _find(parent, b)
                if ra == rb:
                    continue
                w = _cost(kp[e])
                if w < th[ra] and w < th[rb]:
                    ra = _link(parent, ra, rb)
                    th[ra] = <float>(<double>w + k / <double>(-parent[ra]))
            # Post-processing: absorb components with fewer than m pixels, cheapest
            # edge first.  An edge whose two ends start in components of >= m
            # pixels can never qualify (sizes only grow), so it is skipped without
            # a find; the pass stops once no small component is left.
            n_small = 0
            if m > 1:
                for p in range(n_pix):
                    r = _find(parent, <int32_t>p)
                    sm[p] = 1 if -parent[r] < m else 0
                    if r == p and sm[p]:
                        n_small += 1
            e = 0
            while n_small > 0 and e < n_edges:
                code = _code(kp[e])
                e += 1
                a = code >> 2
                b = a + offsets[code & 3]
                if sm[a] == 0 and sm[b] == 0:
                    continue
                ra = _find(parent, a)
                rb = _find(parent, b)
                if ra == rb:
                    continue
                sa = -parent[ra]
                sb = -parent[rb]
                if sa >= m and sb >= m:
                    continue
                if sa < m:
                    n_small -= 1
                if sb < m:
                    n_small -= 1
                if sa + sb < m:
                    n_small += 1
                _link(parent, ra, rb)
            # Number the roots in raster order.
            for p in range(n_pix):
                lof[p] = -1
            n_lab = 0
            out = &labels[s, 0]
            for p in range(n_pix):
                r = _find(parent, <int32_t>p)
                lab = lof[r]
                if lab < 0:
                    lab = n_lab
                    lof[r] = lab
                    n_lab += 1
                out[p] = lab
            counts[s] = n_lab
    return labels_arr, counts_arr


def group_by_label(const int32_t[::1] flat, Py_ssize_t n_labels):
    """Counting sort of pixel indices by label, raster order kept within a label.

    Parameters
    ----------
    flat : ndarray of shape (N,), int32
        Labels ``0..n_labels-1``.
    n_labels : int

    Returns
    -------
    order : ndarray of shape (N,), int64
        Pixel indices; those of label ``k`` are ``order[starts[k]:starts[k + 1]]``.
    starts : ndarray of shape (n_labels + 1,), int64
    """
    cdef Py_ssize_t n = flat.shape[0], i, k
    starts_arr = np.zeros(n_labels + 1, np.int64)
    order_arr = np.empty(n, np.int64)
    pos_arr = np.empty(n_labels, np.int64)
    cdef int64_t[::1] starts = starts_arr, order = order_arr, pos = pos_arr
    with nogil:
        for i in range(n):
            starts[flat[i] + 1] += 1
        for k in range(n_labels):
            starts[k + 1] += starts[k]
        for k in range(n_labels):
            pos[k] = starts[k]
        for i in range(n):
            k = flat[i]
            order[pos[k]] = i
            pos[k] += 1
    return order_arr, starts_arr


def label_stats(const int32_t[:, ::1] lab, Py_ssize_t n_labels):
    """Pixel count and (row, col) sums per label of an (H, W) int32 map.

    Returns
    -------
    areas : ndarray of shape (K,), int64
    centroids : ndarray of shape (K, 2), float64
        Mean (row, col); NaN for unused labels.
    """
    cdef Py_ssize_t H = lab.shape[0], W = lab.shape[1], r, c, k
    areas_arr = np.zeros(n_labels, np.int64)
    sums_arr = np.zeros((n_labels, 2), np.float64)
    cdef int64_t[::1] areas = areas_arr
    cdef double[:, ::1] sums = sums_arr
    with nogil:
        for r in range(H):
            for c in range(W):
                k = lab[r, c]
                areas[k] += 1
                sums[k, 0] += r
                sums[k, 1] += c
        for k in range(n_labels):
            if areas[k] > 0:
                sums[k, 0] /= areas[k]
                sums[k, 1] /= areas[k]
            else:
                sums[k, 0] = NAN
                sums[k, 1] = NAN
    return areas_arr, sums_arr


cdef inline void _put_pair(int64_t[::1] lo, int64_t[::1] hi, int64_t[::1] pix_lo,
                           int64_t[::1] pix_hi, Py_ssize_t q, int64_t a, int64_t b, int64_t pa,
                           int64_t pb) noexcept nogil:
    """Pair ``q``: labels ``a != b`` at pixels ``pa, pb``, the smaller label first."""
    if a < b:
        lo[q] = a; hi[q] = b; pix_lo[q] = pa; pix_hi[q] = pb
    else:
        lo[q] = b; hi[q] = a; pix_lo[q] = pb; pix_hi[q] = pa


def boundary_pairs(const int32_t[:, ::1] lab):
    """Every 4-neighbour pixel pair with different labels, in raster order.

    Returns
    -------
    lo, hi : ndarray of shape (Q,), int64
        The smaller and the larger of the two labels.
    pix_lo, pix_hi : ndarray of shape (Q,), int64
        Flat index ``row * W + col`` of the pixel labelled ``lo`` and ``hi``.
    """
    cdef Py_ssize_t H = lab.shape[0], W = lab.shape[1], r, c, q = 0
    cdef int64_t a, p
    with nogil:
        for r in range(H):
            for c in range(W):
                if c + 1 < W and lab[r, c] != lab[r, c + 1]:
                    q += 1
                if r + 1 < H and lab[r, c] != lab[r + 1, c]:
                    q += 1
    lo_arr = np.empty(q, np.int64)
    hi_arr = np.empty(q, np.int64)
    plo_arr = np.empty(q, np.int64)
    phi_arr = np.empty(q, np.int64)
    cdef int64_t[::1] lo = lo_arr, hi = hi_arr, pix_lo = plo_arr, pix_hi = phi_arr
    q = 0
    with nogil:
        for r in range(H):
            for c in range(W):
                a = lab[r, c]
                p = r * W + c
                # right neighbour, then the one below (raster order of the pairs)
                if c + 1 < W and a != lab[r, c + 1]:
                    _put_pair(lo, hi, pix_lo, pix_hi, q, a, lab[r, c + 1], p, p + 1)
                    q += 1
                if r + 1 < H and a != lab[r + 1, c]:
                    _put_pair(lo, hi, pix_lo, pix_hi, q, a, lab[r + 1, c], p, p + W)
                    q += 1
    return lo_arr, hi_arr, plo_arr, phi_arr


cdef struct _Keyed:
    int64_t key
    int64_t idx


cdef int _cmp_keyed(const void* a, const void* b) noexcept nogil:
    cdef int64_t ka = (<_Keyed*>a).key, kb = (<_Keyed*>b).key
    if ka < kb:
        return -1
    if ka > kb:
        return 1
    ka = (<_Keyed*>a).idx
    kb = (<_Keyed*>b).idx
    return (ka > kb) - (ka < kb)


def pick_boundary_points(const int64_t[::1] order, const int64_t[::1] starts,
                         const int64_t[::1] pix_lo, const int64_t[::1] pix_hi,
                         int64_t width, int64_t height, int64_t max_points):
    """Evenly spaced boundary pairs per edge, ordered along the boundary.

    Parameters
    ----------
    order : ndarray of shape (Q,), int64
        Pair indices grouped by edge (stable within an edge).
    starts : ndarray of shape (E + 1,), int64
        Pairs of edge ``e`` are ``order[starts[e]:starts[e + 1]]``.
    pix_lo, pix_hi : ndarray of shape (Q,), int64
        Flat pixel indices of each pair (see :func:`boundary_pairs`).
    width, height : int
    max_points : int

    Returns
    -------
    bnd_edge : ndarray of shape (P,), int64
    sel : ndarray of shape (P,), int64
        Index of the chosen pair.
    """
    cdef Py_ssize_t n_edges = starts.shape[0] - 1, e, t
    cdef int64_t total = 0, longest = 0, length, take, s0, i, mr, mc
    cdef int64_t rmin, rmax, cmin, cmax
    cdef bint by_row
    for e in range(n_edges):
        length = starts[e + 1] - starts[e]
        total += min(length, max_points)
        longest = max(longest, length)
    bnd_arr = np.empty(total, np.int64)
    sel_arr = np.empty(total, np.int64)
    cdef int64_t[::1] bnd_edge = bnd_arr, sel = sel_arr
    cdef _Keyed* along = <_Keyed*>malloc(max(longest, 1) * sizeof(_Keyed))
    if along == NULL:
        raise MemoryError()
    cdef int64_t out = 0
    try:
        with nogil:
            for e in range(n_edges):
                s0 = starts[e]
                length = starts[e + 1] - s0
                take = min(length, max_points)
                # Midpoints in half-pixels; order along the longer extent of the boundary.
                rmin = cmin = (<int64_t>1) << 62
                rmax = cmax = -1
                for t in range(length):
                    i = order[s0 + t]
                    mr = pix_lo[i] // width + pix_hi[i] // width
                    mc = pix_lo[i] % width + pix_hi[i] % width
                    rmin = min(rmin, mr)
                    rmax = max(rmax, mr)
                    cmin = min(cmin, mc)
                    cmax = max(cmax, mc)
                by_row = (rmax - rmin) >= (cmax - cmin)
                for t in range(length):
                    i = order[s0 + t]
                    mr = pix_lo[i] // width + pix_hi[i] // width
                    mc = pix_lo[i] % width + pix_hi[i] % width
                    along[t].key = mr * (2 * width + 1) + mc if by_row else mc * (2 * height + 1) + mr
                    along[t].idx = t
                # (key, position) pairs: a stable sort, as numpy's mergesort
                qsort(along, length, sizeof(_Keyed), _cmp_keyed)
                for t in range(take):
                    bnd_edge[out] = e
                    sel[out] = order[s0 + along[((2 * t + 1) * length) // (2 * take)].idx]
                    out += 1
    finally:
        free(along)
    return bnd_arr, sel_arr


def pick_sample_points(const int64_t[::1] order, const int64_t[::1] starts, int64_t width,
                       const double[:, ::1] centroids, int64_t n_per):
    """Centre pixel plus evenly strided pixels of every label (see ``sample_points``).

    Parameters
    ----------
    order, starts : ndarray
        Output of :func:`group_by_label`.
    width : int
    centroids : ndarray of shape (K, 2), float64
    n_per : int

    Returns
    -------
    sp : ndarray of shape (N,), int64
    pix : ndarray of shape (N,), int64
        Flat pixel index of each point.
    """
    cdef Py_ssize_t n_labels = starts.shape[0] - 1, k, t
    cdef int64_t total = 0, s0, area, best, p, extra, others, q, out = 0
    cdef double cr, cc, best_d, dr, dc, d
    for k in range(n_labels):
        total += min(starts[k + 1] - starts[k], n_per)
    sp_arr = np.empty(total, np.int64)
    pix_arr = np.empty(total, np.int64)
    cdef int64_t[::1] sp = sp_arr, pix = pix_arr
    with nogil:
        for k in range(n_labels):
            s0 = starts[k]
            area = starts[k + 1] - s0
            cr = centroids[k, 0]
            cc = centroids[k, 1]
            best = 0
            best_d = INFINITY
            for t in range(area):
                p = order[s0 + t]
                dr = <double>(p // width) - cr
                dc = <double>(p % width) - cc
                d = dr * dr + dc * dc
                if d < best_d:
                    best_d = d
                    best = t
            sp[out] = k
            pix[out] = order[s0 + best]
            out += 1
            extra = min(n_per - 1, area - 1)
            others = area - 1
            for t in range(extra):
                q = ((2 * t + 1) * others) // (2 * extra)
                if q >= best:
                    q += 1
                sp[out] = k
                pix[out] = order[s0 + q]
                out += 1
    return sp_arr, pix_arr
