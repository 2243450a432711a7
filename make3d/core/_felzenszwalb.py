"""Compiled kernels for Felzenszwalb-Huttenlocher segmentation and superpixel bookkeeping.

Private module: :mod:`make3d.core.superpixels` owns the public API, the
argument checks and the documentation of the semantics.  Every kernel is
``@njit(cache=True, nogil=True)``, so the compile cost is paid once per
install (numba caches the machine code in ``__pycache__`` beside this file, or
in ``NUMBA_CACHE_DIR``) and callers may run kernels from several threads.

Edge encoding
-------------
The 8-connected grid of an ``H x W`` image has four edge directions per pixel
``p = row * W + col``: right ``(p, p + 1)``, down ``(p, p + W)``, down-right
``(p, p + W + 1)`` and down-left ``(p, p + W - 1)``.  An edge is the int32 code
``p * 4 + direction``.  :func:`edge_keys` packs each edge into one uint64,
``(float32 bits of the cost) << 32 | code``: non-negative float32 values order
like their bit patterns, so ``numpy.sort`` of the packed keys sorts the edges
by cost exactly, ties broken by raster order (deterministic), and the sorted
array is read back in the kernels through int32/float32 views (little-endian:
element ``2e`` is the code, ``2e + 1`` the cost).
"""

import sys

import numpy as np
from numba import njit

if sys.byteorder != "little":  # pragma: no cover - every supported platform is little-endian
    raise ImportError("make3d.core._felzenszwalb packs edge keys for little-endian machines only")

#: Largest pixel count the int32 edge codes can address (4 codes per pixel).
MAX_PIXELS = (2**31 - 1) // 4


@njit(cache=True, nogil=True, inline="always")
def _dist(img, r0, c0, r1, c1, n_ch):
    s = np.float32(0.0)
    for ch in range(n_ch):
        d = img[r0, c0, ch] - img[r1, c1, ch]
        s += d * d
    return np.sqrt(s)


@njit(cache=True, nogil=True)
def edge_keys(img):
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
    H, W, C = img.shape
    n_edges = max(H * (W - 1), 0) + max((H - 1) * W, 0) + 2 * max((H - 1) * (W - 1), 0)
    keys = np.empty(n_edges, np.uint64)
    # Little-endian halves of each key: [2e] = code (low), [2e + 1] = cost (high).
    k_code = keys.view(np.int32)
    k_cost = keys.view(np.float32)
    total = 0.0
    e = 0
    for r in range(H):
        for c in range(W):
            p4 = (r * W + c) * 4
            if c + 1 < W:
                s = _dist(img, r, c, r, c + 1, C)
                k_code[2 * e] = p4
                k_cost[2 * e + 1] = s
                total += s
                e += 1
            if r + 1 < H:
                s = _dist(img, r, c, r + 1, c, C)
                k_code[2 * e] = p4 + 1
                k_cost[2 * e + 1] = s
                total += s
                e += 1
                if c + 1 < W:
                    s = _dist(img, r, c, r + 1, c + 1, C)
                    k_code[2 * e] = p4 + 2
                    k_cost[2 * e + 1] = s
                    total += s
                    e += 1
                if c >= 1:
                    s = _dist(img, r, c, r + 1, c - 1, C)
                    k_code[2 * e] = p4 + 3
                    k_cost[2 * e + 1] = s
                    total += s
                    e += 1
    mean_cost = total / n_edges if n_edges > 0 else 0.0
    return keys, mean_cost


@njit(cache=True, nogil=True, inline="always")
def _find(parent, x):
    """Root of ``x``; roots hold ``-size``.  Path halving (a one-pass path compression)."""
    while True:
        p = parent[x]
        if p < 0:
            return x
        gp = parent[p]
        if gp < 0:
            return p
        parent[x] = gp
        x = gp


@njit(cache=True, nogil=True)
def segment_sorted(keys, n_pix, width, thresholds, min_sizes):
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
    n_scales = thresholds.size
    n_edges = keys.size
    codes = keys.view(np.int32)
    costs = keys.view(np.float32)
    offsets = np.array([1, width, width + 1, width - 1], np.int32)
    labels = np.empty((n_scales, n_pix), np.int32)
    counts = np.zeros(n_scales, np.int64)
    parent = np.empty(n_pix, np.int32)
    thr = np.empty(n_pix, np.float32)
    small = np.empty(n_pix, np.uint8)
    for s in range(n_scales):
        k = thresholds[s]
        m = min_sizes[s]
        for p in range(n_pix):
            parent[p] = -1
            thr[p] = k
        for e in range(n_edges):
            code = codes[2 * e]
            a = code >> 2
            b = a + offsets[code & 3]
            ra = _find(parent, a)
            rb = _find(parent, b)
            if ra == rb:
                continue
            w = costs[2 * e + 1]
            if w < thr[ra] and w < thr[rb]:
                sa = -parent[ra]
                sb = -parent[rb]
                if sa < sb:
                    ra, rb = rb, ra
                n = sa + sb
                parent[rb] = ra
                parent[ra] = -n
                thr[ra] = w + k / n
        # Post-processing: absorb components with fewer than m pixels, cheapest
        # edge first.  An edge whose two ends start in components of >= m
        # pixels can never qualify (sizes only grow), so it is skipped without
        # a find; the pass stops once no small component is left.
        n_small = 0
        if m > 1:
            for p in range(n_pix):
                r = _find(parent, p)
                small[p] = 1 if -parent[r] < m else 0
                if r == p and small[p]:
                    n_small += 1
        e = 0
        while n_small > 0 and e < n_edges:
            code = codes[2 * e]
            e += 1
            a = code >> 2
            b = a + offsets[code & 3]
            if small[a] == 0 and small[b] == 0:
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
            if sa < sb:
                ra, rb = rb, ra
            n = sa + sb
            parent[rb] = ra
            parent[ra] = -n
            if n < m:
                n_small += 1
        # Number the roots in raster order; `thr` is reused as root -> label.
        lab_of = thr.view(np.int32)
        for p in range(n_pix):
            lab_of[p] = -1
        n_lab = 0
        row = labels[s]
        for p in range(n_pix):
            r = _find(parent, p)
            lab = lab_of[r]
            if lab < 0:
                lab = n_lab
                lab_of[r] = lab
                n_lab += 1
            row[p] = lab
        counts[s] = n_lab
    return labels, counts


@njit(cache=True, nogil=True)
def group_by_label(flat, n_labels):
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
    n = flat.size
    starts = np.zeros(n_labels + 1, np.int64)
    for i in range(n):
        starts[flat[i] + 1] += 1
    for k in range(n_labels):
        starts[k + 1] += starts[k]
    pos = starts[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        k = flat[i]
        order[pos[k]] = i
        pos[k] += 1
    return order, starts


@njit(cache=True, nogil=True)
def label_stats(lab, n_labels):
    """Pixel count and (row, col) sums per label of an (H, W) int32 map.

    Returns
    -------
    areas : ndarray of shape (K,), int64
    centroids : ndarray of shape (K, 2), float64
        Mean (row, col); NaN for unused labels.
    """
    H, W = lab.shape
    areas = np.zeros(n_labels, np.int64)
    sums = np.zeros((n_labels, 2), np.float64)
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
            sums[k, 0] = np.nan
            sums[k, 1] = np.nan
    return areas, sums


@njit(cache=True, nogil=True)
def boundary_pairs(lab):
    """Every 4-neighbour pixel pair with different labels, in raster order.

    Returns
    -------
    lo, hi : ndarray of shape (Q,), int64
        The smaller and the larger of the two labels.
    pix_lo, pix_hi : ndarray of shape (Q,), int64
        Flat index ``row * W + col`` of the pixel labelled ``lo`` and ``hi``.
    """
    H, W = lab.shape
    q = 0
    for r in range(H):
        for c in range(W):
            if c + 1 < W and lab[r, c] != lab[r, c + 1]:
                q += 1
            if r + 1 < H and lab[r, c] != lab[r + 1, c]:
                q += 1
    lo = np.empty(q, np.int64)
    hi = np.empty(q, np.int64)
    pix_lo = np.empty(q, np.int64)
    pix_hi = np.empty(q, np.int64)
    q = 0
    for r in range(H):
        for c in range(W):
            a = lab[r, c]
            p = r * W + c
            for d in range(2):
                if d == 0:
                    if c + 1 >= W:
                        continue
                    b = lab[r, c + 1]
                    pb = p + 1
                else:
                    if r + 1 >= H:
                        continue
                    b = lab[r + 1, c]
                    pb = p + W
                if a == b:
                    continue
                if a < b:
                    lo[q] = a
                    hi[q] = b
                    pix_lo[q] = p
                    pix_hi[q] = pb
                else:
                    lo[q] = b
                    hi[q] = a
                    pix_lo[q] = pb
                    pix_hi[q] = p
                q += 1
    return lo, hi, pix_lo, pix_hi


@njit(cache=True, nogil=True)
def pick_boundary_points(order, starts, pix_lo, pix_hi, width, height, max_points):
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
    n_edges = starts.size - 1
    total = 0
    for e in range(n_edges):
        total += min(starts[e + 1] - starts[e], max_points)
    bnd_edge = np.empty(total, np.int64)
    sel = np.empty(total, np.int64)
    out = 0
    for e in range(n_edges):
        s0 = starts[e]
        length = starts[e + 1] - s0
        take = min(length, max_points)
        # Midpoints in half-pixels; order along the longer extent of the boundary.
        rmin = cmin = 1 << 62
        rmax = cmax = -1
        for t in range(length):
            i = order[s0 + t]
            mr = pix_lo[i] // width + pix_hi[i] // width
            mc = pix_lo[i] % width + pix_hi[i] % width
            rmin = min(rmin, mr)
            rmax = max(rmax, mr)
            cmin = min(cmin, mc)
            cmax = max(cmax, mc)
        along = np.empty(length, np.int64)
        by_row = (rmax - rmin) >= (cmax - cmin)
        for t in range(length):
            i = order[s0 + t]
            mr = pix_lo[i] // width + pix_hi[i] // width
            mc = pix_lo[i] % width + pix_hi[i] % width
            along[t] = mr * (2 * width + 1) + mc if by_row else mc * (2 * height + 1) + mr
        rank = np.argsort(along, kind="mergesort")
        for t in range(take):
            bnd_edge[out] = e
            sel[out] = order[s0 + rank[((2 * t + 1) * length) // (2 * take)]]
            out += 1
    return bnd_edge, sel


@njit(cache=True, nogil=True)
def pick_sample_points(order, starts, width, centroids, n_per):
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
    n_labels = starts.size - 1
    total = 0
    for k in range(n_labels):
        total += min(starts[k + 1] - starts[k], n_per)
    sp = np.empty(total, np.int64)
    pix = np.empty(total, np.int64)
    out = 0
    for k in range(n_labels):
        s0 = starts[k]
        area = starts[k + 1] - s0
        cr = centroids[k, 0]
        cc = centroids[k, 1]
        best = 0
        best_d = np.inf
        for t in range(area):
            p = order[s0 + t]
            dr = p // width - cr
            dc = p % width - cc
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
    return sp, pix
