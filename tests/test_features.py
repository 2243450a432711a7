"""Tests for make3d.core.features: the 524-d superpixel features and boundary features."""

from types import SimpleNamespace

import numpy as np
import pytest
from skimage.segmentation import felzenszwalb

from make3d.core import features as F
from make3d.core.features import (ENERGY_FLOOR, FEATURE_DIM, SHAPE_NAMES, boundary_features,
                                  feature_names, superpixel_features)
from make3d.core.filters import FILTER_NAMES, filter_bank
from make3d.errors import InvalidInputError

SHAPE0 = 510


def col(name):
    return feature_names().index(name)


def shp(name):
    return SHAPE0 + SHAPE_NAMES.index(name)


def energy(a, k):
    """Feature value of a segment whose |response| is the constant a."""
    return np.log(a ** k + ENERGY_FLOOR ** k) / k


def _segs(seed=20240611, shape=(48, 64)):
    rng = np.random.default_rng(seed)
    img = rng.random(shape + (3,))
    img = np.stack([np.convolve(c.ravel(), np.ones(3) / 3, "same").reshape(shape)
                    for c in np.moveaxis(img, -1, 0)], axis=-1)
    segs = [felzenszwalb(img, scale=s, sigma=0.3, min_size=m).astype(np.int32)
            for s, m in ((1, 5), (20, 30), (200, 120))]
    return img, segs


def test_layout_constants_and_names():
    names = feature_names()
    assert FEATURE_DIM == 524 == len(names) == len(set(names))
    assert names[0] == "fine_self_L3L3_Y_k2"
    assert names[17] == "fine_self_L3L3_Y_k4"
    assert names[34] == "fine_nb1_L3L3_Y_k2"
    assert names[170 + 16] == "medium_self_edge150_Y_k2"
    assert names[509] == "coarse_nb4_edge150_Y_k4"
    assert names[510:] == list(SHAPE_NAMES) and len(SHAPE_NAMES) == 14


def test_shape_finite_dtype():
    img, segs = _segs()
    resp = filter_bank(img)
    X = superpixel_features(resp, segs)
    assert X.shape == (segs[0].max() + 1, 524)
    assert X.dtype == np.float32
    assert np.isfinite(X).all()


@pytest.mark.parametrize("kind", ["felzenszwalb", "voronoi"])
def test_invariant_to_label_numbering(kind):
    img, segs = _segs()
    if kind == "voronoi":
        rng = np.random.default_rng(4711)
        segs = [_voronoi(segs[0].shape, n, rng) for n in (120, 25, 6)]
    resp = filter_bank(img)
    X = superpixel_features(resp, segs)
    rng = np.random.default_rng(777)
    perms = [rng.permutation(s.max() + 1) for s in segs]
    segs_p = [p[s].astype(np.int32) for p, s in zip(perms, segs)]
    Xp = superpixel_features(resp, segs_p)
    np.testing.assert_allclose(Xp[perms[0]], X, rtol=1e-6, atol=1e-6)


def test_constant_responses_known_energies():
    """Each segment has |F| = its own constant: every slot holds log(a^k + c^k)/k."""
    lab = np.repeat(np.repeat(np.arange(3), 4)[None, :], 6, axis=0)     # 3 vertical stripes
    a = np.array([0.5, 2.0, 7.0])
    resp = np.repeat(a[lab][..., None], 17, axis=2).astype(np.float32)
    resp[..., 3] *= -1                                                   # sign is irrelevant
    X = superpixel_features(resp, [lab, lab, lab])
    for s in ("fine", "medium", "coarse"):
        np.testing.assert_allclose(X[:, col(f"{s}_self_E3L3_Y_k2")], energy(a, 2), rtol=1e-6)
        np.testing.assert_allclose(X[:, col(f"{s}_self_L3L3_Y_k4")], energy(a, 4), rtol=1e-6)
    # neighbours: stripe 1 touches 0 and 2 over the same length; the tie goes to the
    # neighbour with the smaller centroid row, then column -> stripe 0 first
    np.testing.assert_allclose(X[1, col("fine_nb1_L3L3_Y_k2")], energy(0.5, 2), rtol=1e-6)
    np.testing.assert_allclose(X[1, col("fine_nb2_L3L3_Y_k2")], energy(7.0, 2), rtol=1e-6)
    # missing neighbours repeat the segment's own values
    np.testing.assert_allclose(X[1, col("fine_nb3_L3L3_Y_k2")], energy(2.0, 2), rtol=1e-6)
    np.testing.assert_allclose(X[0, col("fine_nb2_L3L3_Y_k4")], energy(0.5, 4), rtol=1e-6)
    np.testing.assert_allclose(X[0, col("fine_nb1_L3L3_Y_k4")], energy(2.0, 4), rtol=1e-6)


def test_mean_not_sum():
    """Two segments of different size but the same texture get the same energies."""
    lab = np.zeros((8, 12), np.int32)
    lab[:, 9:] = 1
    resp = np.full((8, 12, 17), 1.5, np.float32)
    X = superpixel_features(resp, [lab, lab, lab])
    np.testing.assert_allclose(X[0, :34], X[1, :34], rtol=1e-6)


def test_neighbours_ordered_by_shared_boundary():
    # centre block 0 (rows 2..5, cols 2..5) inside; around it segments sharing 4, 3, 2, 1, 0
    lab = np.full((8, 8), 5, np.int32)
    lab[2:6, 2:6] = 0
    lab[1, 2:6] = 1                   # shares 4 pixel pairs with 0 (top)
    lab[2:5, 6] = 2                   # shares 3 (right)
    lab[6, 2:4] = 3                   # shares 2 (bottom)
    lab[5, 1] = 4                     # shares 1 (left)
    a = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    resp = np.repeat(a[lab][..., None], 17, axis=2).astype(np.float32)
    X = superpixel_features(resp, [lab, lab, lab])
    got = [X[0, col(f"fine_{q}_L3L3_Y_k2")] for q in ("nb1", "nb2", "nb3", "nb4")]
    # segment 5 (the frame) shares 4*4 - 4 - 3 - 2 - 1 = 6 pairs: the longest
    np.testing.assert_allclose(got, energy(a[[5, 1, 2, 3]], 2), rtol=1e-6)
    assert X[0, shp("n_neighbours")] == 5


def test_coarse_cover_is_largest_overlap():
    fine = np.zeros((4, 10), np.int32)
    fine[:, 5:] = 1
    coarse = np.zeros((4, 10), np.int32)
    coarse[:, 3:] = 1       # fine 0 = cols 0..4: 3 cols in coarse 0, 2 in coarse 1
    coarse[:, 8:] = 2
    a = np.array([1.0, 3.0, 9.0])
    resp = np.repeat(a[coarse][..., None], 17, axis=2).astype(np.float32)
    X = superpixel_features(resp, [fine, fine, coarse])
    c2 = col("coarse_self_L3L3_Y_k2")
    np.testing.assert_allclose(X[:, c2], energy(a[[0, 1]], 2), rtol=1e-6)
    # coarse 1's neighbours: 0 and 2 (4 pairs each; tie -> smaller centroid column)
    np.testing.assert_allclose(X[1, col("coarse_nb1_L3L3_Y_k2")], energy(1.0, 2), rtol=1e-6)
    np.testing.assert_allclose(X[1, col("coarse_nb2_L3L3_Y_k2")], energy(9.0, 2), rtol=1e-6)


def test_texture_differs_between_regions():
    rng = np.random.default_rng(31337)
    img = np.full((32, 64, 3), 0.5, np.float32)
    img[:, 32:] = rng.random((32, 32, 1)).astype(np.float32)    # textured right half (grey)
    lab = np.zeros((32, 64), np.int32)
    lab[:, 34:] = 1
    lab[:, 30:34] = 2             # a strip over the step, so that 0 is flat under every filter
    X = superpixel_features(filter_bank(img), [lab, lab, np.zeros_like(lab)])
    for f in ("E3E3_Y", "S3S3_Y", "L3E3_Y", "edge030_Y"):
        for k in (2, 4):
            c = col(f"fine_self_{f}_k{k}")
            assert X[0, c] == pytest.approx(np.log(ENERGY_FLOOR), abs=1e-3)   # the floor
            assert X[1, c] > X[0, c] + 4.0, f
    # the flat half: L3L3 of 0.5 is 8 everywhere, chroma is 8 too
    np.testing.assert_allclose(X[0, col("fine_self_L3L3_Y_k2")], energy(8.0, 2), rtol=1e-5)
    np.testing.assert_allclose(X[:, col("fine_self_L3L3_Cb_k4")], energy(8.0, 4), rtol=1e-5)
    # the coarse segment (whole image) is the same for both
    c = col("coarse_self_E3E3_Y_k2")
    assert X[0, c] == X[1, c]


def test_shape_features_known_answers():
    H, W = 11, 21
    lab = np.zeros((H, W), np.int32)
    lab[2:5, 0:10] = 1               # horizontal bar 3 x 10 at the top left
    for r in range(6, 11):           # diagonal going down-right
        lab[r, 10 + r - 6] = 2
    resp = np.ones((H, W, 17), np.float32)
    X = superpixel_features(resp, [lab, lab, lab]).astype(np.float64)
    bar = X[1, SHAPE0:]
    g = dict(zip(SHAPE_NAMES, bar))
    assert g["x_mean"] == pytest.approx(4.5 / 20)
    assert g["y_mean"] == pytest.approx(3 / 10)
    assert g["x_p10"] == pytest.approx(0.0)          # 10% of 30 px: the first column
    assert g["x_p90"] == pytest.approx(8 / 20)       # 27th of 30 px sorted: column 8
    assert g["y_p10"] == pytest.approx(2 / 10)
    assert g["y_p90"] == pytest.approx(4 / 10)
    assert g["area_frac"] == pytest.approx(30 / (H * W))
    assert g["bbox_width"] == pytest.approx(10 / W)
    assert g["bbox_height"] == pytest.approx(3 / H)
    assert g["log_aspect"] == pytest.approx(np.log(3 / 10))
    vx, vy = (100 - 1) / 12 + 1 / 12, (9 - 1) / 12 + 1 / 12
    assert g["eccentricity"] == pytest.approx(np.sqrt(1 - vy / vx), rel=1e-5)
    assert g["elong_cos2t"] == pytest.approx((vx - vy) / (vx + vy), rel=1e-5)
    assert g["elong_sin2t"] == pytest.approx(0.0, abs=1e-6)
    assert g["n_neighbours"] == 1
    diag = dict(zip(SHAPE_NAMES, X[2, SHAPE0:]))
    # down-right in image = -45 degrees with rows up: cos(2t) = 0, sin(2t) < 0
    assert diag["elong_cos2t"] == pytest.approx(0.0, abs=1e-6)
    assert diag["elong_sin2t"] < -0.8
    assert diag["eccentricity"] > 0.9
    assert np.all((X[:, SHAPE0:SHAPE0 + 9] >= 0) & (X[:, SHAPE0:SHAPE0 + 9] <= 1))


def test_graphs_argument_matches_own_adjacency():
    img, segs = _segs(seed=4242, shape=(32, 40))
    resp = filter_bank(img)
    graphs = []
    for s in segs:
        e, ln = F._adjacency(s, s.max() + 1)
        graphs.append(SimpleNamespace(edges=e.astype(np.int32), edge_length=ln))
    np.testing.assert_array_equal(superpixel_features(resp, segs, graphs=graphs),
                                  superpixel_features(resp, segs))
    np.testing.assert_array_equal(
        superpixel_features(resp, segs, graphs=[graphs[0], None, None]),
        superpixel_features(resp, segs))
    with pytest.raises(InvalidInputError, match="edge_length"):
        superpixel_features(resp, segs, graphs=[object(), None, None])


def test_absent_label_gets_floor_and_zero_shape():
    lab = np.zeros((4, 6), np.int32)
    lab[:, 3:] = 2                  # label 1 is absent
    X = superpixel_features(np.ones((4, 6, 17), np.float32), [lab, lab, lab])
    assert X.shape == (3, 524) and np.isfinite(X).all()
    np.testing.assert_allclose(X[1, :SHAPE0], np.log(ENERGY_FLOOR), rtol=1e-6)
    np.testing.assert_array_equal(X[1, SHAPE0:], 0)
    with pytest.raises(InvalidInputError, match="maximum of 99"):
        superpixel_features(np.ones((4, 6, 17), np.float32), [lab * 0 + 99, lab, lab])


def test_single_segment_and_thin_images():
    for shape in ((1, 7), (7, 1), (1, 1)):
        lab = np.zeros(shape, np.int32)
        X = superpixel_features(np.ones(shape + (17,), np.float32), [lab, lab, lab])
        assert X.shape == (1, 524) and np.isfinite(X).all()


def test_input_errors():
    resp = np.ones((4, 5, 17), np.float32)
    lab = np.zeros((4, 5), np.int32)
    with pytest.raises(InvalidInputError, match="3 label maps"):
        superpixel_features(resp, [lab, lab])
    with pytest.raises(InvalidInputError, match="image shape"):
        superpixel_features(resp, [lab, lab, np.zeros((5, 4), np.int32)])
    with pytest.raises(InvalidInputError, match="minimum of -1"):
        superpixel_features(resp, [lab - 1, lab, lab])
    with pytest.raises(InvalidInputError, match="integer"):
        superpixel_features(resp, [lab.astype(float), lab, lab])
    with pytest.raises(InvalidInputError, match="responses must have shape"):
        superpixel_features(resp[..., :16], [lab, lab, lab])
    bad = resp.copy()
    bad[0, 0, 3] = np.inf
    with pytest.raises(InvalidInputError, match="infinite"):
        superpixel_features(bad, [lab, lab, lab])


# ----------------------------------------------------------------- boundary features

def _three_regions():
    """Regions 0 | 1 side by side on top, 2 across the bottom (4 x 6)."""
    lab = np.zeros((4, 6), np.int32)
    lab[:2, 3:] = 1
    lab[2:, :] = 2
    edges = np.array([[0, 1], [0, 2], [1, 2], [0, 0]])     # the last edge has no pairs
    pi, pj, be = [], [], []
    for r in range(2):                                     # 0 | 1: vertical boundary
        pi.append((r, 2)); pj.append((r, 3)); be.append(0)
    for c in range(3):                                     # 0 / 2
        pi.append((1, c)); pj.append((2, c)); be.append(1)
    for c in range(3, 6):                                  # 1 / 2
        pi.append((1, c)); pj.append((2, c)); be.append(2)
    return lab, edges, np.array(be), np.array(pi), np.array(pj)


def test_boundary_features_hand_made_graph():
    lab, edges, be, pi, pj = _three_regions()
    same_everywhere = np.zeros_like(lab)
    split = np.zeros_like(lab)
    split[:, 5:] = 1          # cuts the 1/2 boundary at column 5 only: no cut across it
    split[2:, 4:] = 1         # now (1,4)/(2,4) differ, (1,3)/(2,3) same, (1,5)/(2,5) same
    eps = boundary_features(edges, be, pi, pj, [lab, same_everywhere, split])
    assert eps.shape == (4, 3) and eps.dtype == np.float32
    np.testing.assert_allclose(eps[:3, 0], 0.0)          # the superpixels themselves
    np.testing.assert_allclose(eps[:3, 1], 1.0)          # a single segment: no boundary
    np.testing.assert_allclose(eps[:3, 2], [1.0, 1.0, 2 / 3])
    np.testing.assert_allclose(eps[3], 0.5)              # no pairs: no evidence


def test_boundary_features_fourteen_segmentations():
    lab, edges, be, pi, pj = _three_regions()
    segs = [lab if m % 2 else np.zeros_like(lab) for m in range(14)]
    eps = boundary_features(edges[:3], be, pi, pj, segs)
    assert eps.shape == (3, 14)
    np.testing.assert_allclose(eps[:, ::2], 1.0)
    np.testing.assert_allclose(eps[:, 1::2], 0.0)


def test_boundary_features_errors():
    lab, edges, be, pi, pj = _three_regions()
    with pytest.raises(InvalidInputError, match="bnd_edge must index"):
        boundary_features(edges[:2], be, pi, pj, [lab])
    far = pj.copy()
    far[0, 1] = 6
    with pytest.raises(InvalidInputError, match="inside the 4x6 image"):
        boundary_features(edges, be, pi, far, [lab])
    with pytest.raises(InvalidInputError, match="boundary_segs\\[1\\] has shape"):
        boundary_features(edges, be, pi, pj, [lab, lab[:3]])
    with pytest.raises(InvalidInputError, match="bnd_pix_j must have shape"):
        boundary_features(edges, be, pi, pj[:-1], [lab])


def _reference_features(resp, segs):
    """Plain-loop reference of the 524 features (slow; small images only)."""
    H, W = segs[0].shape
    rows, cols = np.mgrid[0:H, 0:W]
    K0 = segs[0].max() + 1
    kexp = np.repeat([2.0, 4.0], 17)
    X = np.zeros((K0, 524))
    for s, seg in enumerate(segs):
        K = seg.max() + 1
        en = np.zeros((K, 34))
        area, cen = np.zeros(K), np.zeros((K, 2))
        for k in range(K):
            m = seg == k
            a = np.abs(resp[m]).astype(np.float64)
            en[k] = np.log(np.concatenate([(a ** 2).mean(0), (a ** 4).mean(0)])
                           + ENERGY_FLOOR ** kexp) / kexp
            area[k], cen[k] = m.sum(), (rows[m].mean(), cols[m].mean())
        blen = {}
        for p, q in ((seg[:, :-1], seg[:, 1:]), (seg[:-1], seg[1:])):
            for u, v in zip(p[p != q], q[p != q]):
                for x, y in ((u, v), (v, u)):
                    blen[(x, y)] = blen.get((x, y), 0) + 1
        for i in range(K0):
            mi = segs[0] == i
            if s == 0:
                c = i
            else:
                cand = np.unique(seg[mi])
                c = max(cand, key=lambda k: ((seg[mi] == k).sum(), area[k], -cen[k, 0],
                                             -cen[k, 1]))
            nb = sorted([y for (x, y) in blen if x == c],
                        key=lambda y: (-blen[(c, y)], -area[y], cen[y, 0], cen[y, 1]))[:4]
            nb += [c] * (4 - len(nb))
            X[i, 170 * s:170 * (s + 1)] = en[[c] + nb].ravel()
    for i in range(K0):
        m = segs[0] == i
        r, c = rows[m].astype(float), cols[m].astype(float)
        vx, vy = c.var() + 1 / 12, r.var() + 1 / 12
        cxy = -np.mean((c - c.mean()) * (r - r.mean()))
        ev = np.linalg.eigvalsh([[vx, cxy], [cxy, vy]])
        bw, bh = c.max() - c.min() + 1, r.max() - r.min() + 1
        pc = np.percentile(c, [10, 90], method="inverted_cdf")
        pr = np.percentile(r, [10, 90], method="inverted_cdf")
        nbrs = {y for (x, y) in _blen(segs[0]) if x == i}
        X[i, 510:] = [c.mean() / (W - 1), r.mean() / (H - 1), pc[0] / (W - 1), pc[1] / (W - 1),
                      pr[0] / (H - 1), pr[1] / (H - 1), m.sum() / (H * W), bw / W, bh / H,
                      np.log(bh / bw), np.sqrt(1 - ev[0] / ev[1]), (vx - vy) / (vx + vy),
                      2 * cxy / (vx + vy), len(nbrs)]
    return X


def _blen(seg):
    out = {}
    for p, q in ((seg[:, :-1], seg[:, 1:]), (seg[:-1], seg[1:])):
        for u, v in zip(p[p != q], q[p != q]):
            out[(u, v)] = out.get((u, v), 0) + 1
            out[(v, u)] = out.get((v, u), 0) + 1
    return out


def _voronoi(shape, n, rng):
    """Label map of the nearest of n random seeds (segments in no particular order)."""
    seeds = rng.random((n, 2)) * shape
    r, c = np.mgrid[0:shape[0], 0:shape[1]]
    d = (r[..., None] - seeds[:, 0]) ** 2 + (c[..., None] - seeds[:, 1]) ** 2
    lab = np.argmin(d, axis=-1)
    return np.unique(lab, return_inverse=True)[1].reshape(shape).astype(np.int32)


@pytest.mark.parametrize("nested", [False, True])
def test_matches_plain_loop_reference(nested):
    rng = np.random.default_rng(8086)
    if nested:
        _, segs = _segs(seed=8086, shape=(24, 30))
    else:  # three independent segmentations: coarse segments cut across fine ones
        segs = [_voronoi((24, 30), n, rng) for n in (40, 9, 3)]
    resp = rng.normal(size=(24, 30, 17)).astype(np.float32)
    X = superpixel_features(resp, segs)
    ref = _reference_features(resp, segs)
    np.testing.assert_allclose(X, ref, rtol=2e-5, atol=2e-5)
