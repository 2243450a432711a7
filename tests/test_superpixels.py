"""Tests of make3d.core.superpixels: FH segmentation, boundary segmentations, graph, samples."""

import numpy as np
import pytest
from skimage import data
from skimage.segmentation import felzenszwalb as sk_felzenszwalb
from skimage.transform import resize

from make3d.core.superpixels import (
    PROPERTY_NAMES,
    SuperpixelGraph,
    boundary_properties,
    boundary_segmentations,
    build_graph,
    felzenszwalb,
    felzenszwalb_multi,
    relabel,
    sample_points,
    segment_superpixels,
)
from make3d.errors import InvalidInputError


def four_regions():
    """scikit-image's 20x21 grey test image: four flat regions."""
    img = np.zeros((20, 21))
    img[:10, 10:] = 0.2
    img[10:, :10] = 0.4
    img[10:, 10:] = 0.6
    return img


def photo(name, shape):
    """A shipped scikit-image photo resized to ``shape``, float64 RGB in [0, 1]."""
    return resize(getattr(data, name)(), shape, anti_aliasing=True)


def n_segments(labels):
    return len(np.unique(labels))


def assert_sequential(labels):
    assert labels.dtype == np.int32
    k = int(labels.max()) + 1
    assert labels.min() == 0
    assert np.array_equal(np.unique(labels), np.arange(k))


# --------------------------------------------------------------------------- felzenszwalb


@pytest.mark.parametrize("kwargs", [dict(scale=1.0, sigma=0, min_size=20), dict(sigma=0), {}])
def test_four_regions_give_four_segments(kwargs):
    img = four_regions()
    seg = felzenszwalb(img, **kwargs)
    assert seg.shape == img.shape
    assert_sequential(seg)
    assert n_segments(seg) == 4
    for value in (0.0, 0.2, 0.4, 0.6):
        assert n_segments(seg[img == value]) == 1


def test_colour_regions_labelled_in_raster_order():
    img = np.zeros((20, 21, 3))
    img[:10, :10, 0] = 1
    img[10:, :10, 1] = 1
    img[10:, 10:, 2] = 1
    seg = felzenszwalb(img, scale=1.0, sigma=0, min_size=20)
    assert (seg[:10, :10] == 0).all()
    assert (seg[:10, 10:] == 1).all()
    assert (seg[10:, :10] == 2).all()
    assert (seg[10:, 10:] == 3).all()


@pytest.mark.parametrize("block", [1, 4])
def test_checkerboard_joins_diagonal_blocks(block):
    # 8-connectivity: same-colour squares touch at their corners, so the
    # board is two segments, one per colour.
    rows, cols = np.indices((6 * block, 7 * block)) // block
    img = ((rows + cols) % 2).astype(np.float64)
    seg = felzenszwalb(img, scale=1.0, sigma=0, min_size=1)
    assert n_segments(seg) == 2
    assert n_segments(seg[img == 0]) == 1 and n_segments(seg[img == 1]) == 1


def test_deterministic():
    img = np.random.default_rng(3).random((40, 50, 3))
    a = felzenszwalb(img, scale=50, sigma=0.8, min_size=10)
    b = felzenszwalb(img.copy(), scale=50, sigma=0.8, min_size=10)
    assert np.array_equal(a, b)


def test_input_not_modified():
    img = np.random.default_rng(4).random((30, 30, 3))
    before = img.copy()
    felzenszwalb(img, scale=50)
    assert np.array_equal(img, before)


def test_dtypes_give_the_same_labels():
    u8 = (np.random.default_rng(5).random((40, 45, 3)) * 255).astype(np.uint8)
    ref = felzenszwalb(u8, scale=60, sigma=0.5, min_size=15)
    assert n_segments(ref) > 3
    for img in (u8.astype(np.float32) / np.float32(255), u8 / 255.0,
                u8.astype(np.uint16) * np.uint16(257)):
        assert np.array_equal(felzenszwalb(img, scale=60, sigma=0.5, min_size=15), ref), img.dtype


def test_any_number_of_channels():
    rng = np.random.default_rng(6)
    grey = rng.random((25, 30))
    seg2 = felzenszwalb(grey, scale=30, sigma=0.5, min_size=5)
    seg3 = felzenszwalb(grey[:, :, None], scale=30, sigma=0.5, min_size=5)
    assert np.array_equal(seg2, seg3)
    # Repeating a channel c times scales every distance by sqrt(c).
    seg6 = felzenszwalb(np.repeat(grey[:, :, None], 6, axis=2), scale=30 * np.sqrt(6),
                        sigma=0.5, min_size=5)
    assert n_segments(seg6) == pytest.approx(n_segments(seg2), rel=0.05)


@pytest.mark.parametrize("shape", [(1, 1), (1, 17), (13, 1), (2, 2)])
def test_tiny_images(shape):
    img = np.random.default_rng(7).random(shape)
    seg = felzenszwalb(img, scale=10, sigma=0.5, min_size=1)
    assert seg.shape == shape
    assert_sequential(seg)


@pytest.mark.parametrize("name, scale, sigma, min_size", [
    ("astronaut", 100, 0.5, 50),
    ("coffee", 30, 0.8, 20),
    ("rocket", 300, 0.5, 100),
    ("chelsea", 50, 0.5, 10),
])
def test_segment_count_agrees_with_skimage(name, scale, sigma, min_size):
    img = photo(name, (120, 160))
    ours = n_segments(felzenszwalb(img, scale=scale, sigma=sigma, min_size=min_size))
    ref = n_segments(sk_felzenszwalb(img, scale=scale, sigma=sigma, min_size=min_size))
    assert ours == pytest.approx(ref, rel=0.04)


def test_multi_equals_single_scale_calls():
    img = photo("astronaut", (90, 100))
    scales = [20.0, 80.0, 300.0]
    sizes = [5, 20, 40]
    multi = felzenszwalb_multi(img, scales, sigma=0.5, min_size=sizes)
    assert len(multi) == 3
    for seg, s, m in zip(multi, scales, sizes):
        assert np.array_equal(seg, felzenszwalb(img, scale=s, sigma=0.5, min_size=m))
    counts = [n_segments(s) for s in multi]
    assert counts[0] > counts[1] > counts[2]


def test_min_size_is_enforced():
    img = np.random.default_rng(8).random((50, 60, 3))
    seg = felzenszwalb(img, scale=5, sigma=0.5, min_size=40)
    assert np.bincount(seg.ravel()).min() >= 40


@pytest.mark.parametrize("image, kwargs, match", [
    (np.zeros((4, 4, 3, 2)), {}, "shape"),
    (np.full((4, 4), np.nan), {}, "finite"),
    (np.zeros((4, 4), np.int16), {}, "dtype"),
    (np.zeros((0, 4)), {}, "empty"),
    (np.full((4, 4), 1e300), {}, "float32 range"),
    (np.zeros((4, 4)), dict(scale=-1.0), "scale"),
    (np.zeros((4, 4)), dict(sigma=np.inf), "sigma"),
    (np.zeros((4, 4)), dict(min_size=2.5), "min_size"),
])
def test_invalid_input(image, kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        felzenszwalb(image, **kwargs)


def test_make3d_levels_refuse_floats_outside_unit_range():
    img = np.random.default_rng(8).random((30, 40, 3)) * 255   # felzenszwalb itself takes any floats
    felzenszwalb(img, scale=5)
    for fn in (segment_superpixels, boundary_properties, boundary_segmentations):
        with pytest.raises(InvalidInputError, match="divide 8-bit data by 255"):
            fn(img)


def test_multi_min_size_length_checked():
    with pytest.raises(InvalidInputError, match="one per scale"):
        felzenszwalb_multi(np.zeros((5, 5)), [1.0, 2.0], min_size=[1, 2, 3])


# --------------------------------------------------------------------------- Make3D levels


def test_segment_superpixels_levels():
    img = photo("astronaut", (120, 160))
    levels = segment_superpixels(img, min_size=5)
    assert len(levels) == 3
    counts = [n_segments(s) for s in levels]
    assert counts[0] > counts[1] > counts[2] > 10
    for seg in levels:
        assert seg.shape == (120, 160)
        assert_sequential(seg)


def test_segment_superpixels_defaults_at_640x480():
    # The defaults are tuned for a 640x480 working copy: about 1000-2500 fine superpixels.
    levels = segment_superpixels(photo("astronaut", (480, 640)))
    counts = [n_segments(s) for s in levels]
    assert 1000 <= counts[0] <= 2500
    assert counts[0] > counts[1] > counts[2]


def test_segment_superpixels_wants_rgb():
    with pytest.raises(InvalidInputError, match="image"):
        segment_superpixels(np.zeros((10, 10)))


def test_boundary_properties():
    img = photo("coffee", (40, 50))
    props = boundary_properties(img)
    assert len(props) == len(PROPERTY_NAMES) == 7
    channels = [p.shape[2] for p in props]
    assert channels == [1, 1, 1, 3, 8, 1, 6]
    for p in props:
        assert p.shape[:2] == (40, 50) and p.dtype == np.float32
        assert np.isfinite(p).all()
    # Grey image: chroma is flat at 0.5.
    grey = np.repeat(img.mean(axis=2, keepdims=True), 3, axis=2)
    gp = boundary_properties(grey)
    assert np.allclose(gp[1], 0.5, atol=1e-5) and np.allclose(gp[2], 0.5, atol=1e-5)


def test_boundary_segmentations():
    img = photo("astronaut", (61, 80))
    segs = boundary_segmentations(img, min_size=8)
    assert len(segs) == 14
    for seg in segs:
        assert seg.shape == (61, 80)
        assert_sequential(seg)
    # Second scale coarser than the first, for every property.
    for p in range(7):
        assert n_segments(segs[2 * p]) >= n_segments(segs[2 * p + 1])


def test_boundary_segmentations_flat_property_is_one_segment():
    img = photo("coffee", (40, 40))
    grey = np.repeat(img.mean(axis=2, keepdims=True), 3, axis=2)
    segs = boundary_segmentations(grey, scales=(4.0,), downsample=1, min_size=4)
    assert n_segments(segs[1]) == 1 and n_segments(segs[2]) == 1   # Cb, Cr


def test_boundary_segmentations_custom_properties_and_units():
    # Thresholds are relative to the mean edge cost, so a property's units do not matter.
    img = np.zeros((30, 40, 3))
    prop = np.zeros((30, 40))
    prop[:, 20:] = 1.0
    prop += np.random.default_rng(9).random((30, 40)) * 0.05
    a = boundary_segmentations(img, [prop], scales=(2.0, 8.0), downsample=1, min_size=10)
    b = boundary_segmentations(img, [prop * 1000.0], scales=(2.0, 8.0), downsample=1,
                               min_size=10)
    assert len(a) == 2
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    # The step is a boundary at both scales.
    assert not np.intersect1d(a[1][:, :20], a[1][:, 20:]).size


def test_boundary_segmentations_upsampling():
    img = photo("coffee", (41, 57))
    segs = boundary_segmentations(img, downsample=2.5, min_size=4)
    for seg in segs:
        assert seg.shape == (41, 57)
        assert_sequential(seg)


def test_boundary_segmentations_bad_property_shape():
    with pytest.raises(InvalidInputError, match="properties"):
        boundary_segmentations(np.zeros((10, 10, 3)), [np.zeros((5, 5))])
    with pytest.raises(InvalidInputError, match="downsample"):
        boundary_segmentations(np.zeros((10, 10, 3)), downsample=0.5)


# --------------------------------------------------------------------------- graph


def three_regions():
    return np.array([[0, 0, 1, 1, 1, 1],
                     [0, 0, 1, 1, 1, 1],
                     [0, 0, 2, 2, 2, 2],
                     [0, 0, 2, 2, 2, 2]])


def test_graph_three_regions():
    g = build_graph(three_regions())
    assert isinstance(g, SuperpixelGraph)
    assert g.n == 3
    assert g.labels.dtype == np.int32
    assert g.areas.dtype == np.int64 and g.areas.tolist() == [8, 8, 8]
    assert np.allclose(g.centroids, [[1.5, 0.5], [0.5, 3.5], [2.5, 3.5]])
    assert g.edges.dtype == np.int32 and g.edges.tolist() == [[0, 1], [0, 2], [1, 2]]
    assert g.edge_length.dtype == np.int64 and g.edge_length.tolist() == [2, 2, 4]
    assert g.bnd_edge.tolist() == [0, 0, 1, 1, 2, 2, 2, 2]
    pairs = {(tuple(a), tuple(b)) for a, b in zip(g.bnd_pix_i.tolist(), g.bnd_pix_j.tolist())}
    assert pairs == {((0, 1), (0, 2)), ((1, 1), (1, 2)), ((2, 1), (2, 2)), ((3, 1), (3, 2)),
                     ((1, 2), (2, 2)), ((1, 3), (2, 3)), ((1, 4), (2, 4)), ((1, 5), (2, 5))}


def test_graph_points_spread_along_boundary():
    g = build_graph(three_regions(), max_points_per_edge=2)
    assert g.bnd_edge.tolist() == [0, 0, 1, 1, 2, 2]
    # Edge (1, 2) runs along columns 2..5: ranks 1 and 3 of 4.
    assert g.bnd_pix_i[g.bnd_edge == 2].tolist() == [[1, 3], [1, 5]]
    assert g.bnd_pix_j[g.bnd_edge == 2].tolist() == [[2, 3], [2, 5]]
    # Edge (0, 1) runs along rows 0..1 (vertical boundary).
    assert g.bnd_pix_i[g.bnd_edge == 0].tolist() == [[0, 1], [1, 1]]


def test_graph_on_a_segmentation():
    labels = felzenszwalb(np.random.default_rng(10).random((40, 50, 3)), scale=200,
                          sigma=0.8, min_size=30)
    g = build_graph(labels, max_points_per_edge=3)
    H, W = labels.shape
    # Brute-force adjacency and boundary lengths.
    a = np.concatenate([labels[:, :-1].ravel(), labels[:-1, :].ravel()])
    b = np.concatenate([labels[:, 1:].ravel(), labels[1:, :].ravel()])
    cut = a != b
    lo, hi = np.minimum(a[cut], b[cut]), np.maximum(a[cut], b[cut])
    pairs, counts = np.unique(np.stack([lo, hi], 1), axis=0, return_counts=True)
    assert np.array_equal(g.edges, pairs)
    assert np.array_equal(g.edge_length, counts)
    assert np.array_equal(g.areas, np.bincount(labels.ravel()))
    rows, cols = np.indices(labels.shape)
    assert np.allclose(g.centroids[:, 0], np.bincount(labels.ravel(), rows.ravel()) / g.areas)
    # Boundary samples: 4-adjacent, on the right sides, at most 3 per edge, distinct.
    assert np.array_equal(np.bincount(g.bnd_edge, minlength=len(g.edges)),
                          np.minimum(g.edge_length, 3))
    assert (np.abs(g.bnd_pix_i - g.bnd_pix_j).sum(axis=1) == 1).all()
    i_lab = labels[g.bnd_pix_i[:, 0], g.bnd_pix_i[:, 1]]
    j_lab = labels[g.bnd_pix_j[:, 0], g.bnd_pix_j[:, 1]]
    assert np.array_equal(i_lab, g.edges[g.bnd_edge, 0])
    assert np.array_equal(j_lab, g.edges[g.bnd_edge, 1])
    flat = np.concatenate([g.bnd_pix_i, g.bnd_pix_j], axis=1)
    assert len(np.unique(flat, axis=0)) == len(flat)
    assert (0 <= g.bnd_pix_i).all() and (g.bnd_pix_i < [H, W]).all()


def test_graph_single_superpixel():
    g = build_graph(np.zeros((5, 4), np.int64))
    assert g.n == 1 and g.edges.shape == (0, 2) and g.bnd_pix_i.shape == (0, 2)
    assert g.edge_length.shape == (0,) and g.bnd_edge.shape == (0,)


def test_huge_point_counts_mean_all_points():
    lab = np.zeros((4, 4), np.int64)
    lab[:, 2:] = 1
    assert build_graph(lab, max_points_per_edge=2**63).bnd_edge.size == 4     # every pair
    assert sample_points(lab, 2**63)[0].size == 16                           # every pixel


def test_graph_rejects_gaps():
    with pytest.raises(InvalidInputError, match="relabel"):
        build_graph(np.array([[0, 2], [2, 0]]))
    with pytest.raises(InvalidInputError, match="relabel"):
        build_graph(np.array([[-1, 0], [0, 0]]))


def test_relabel():
    labels = np.array([[7, 7, -3], [100, 7, -3]])
    out = relabel(labels)
    assert out.dtype == np.int32
    assert out.tolist() == [[1, 1, 0], [2, 1, 0]]
    sparse = np.array([5, 10**12, 5])
    assert relabel(sparse).tolist() == [0, 1, 0]


# --------------------------------------------------------------------------- sample points


@pytest.mark.parametrize("n", [1, 4, 10])
def test_sample_points(n):
    labels = felzenszwalb(np.random.default_rng(11).random((30, 40, 3)), scale=300,
                          sigma=0.8, min_size=3)
    K = int(labels.max()) + 1
    areas = np.bincount(labels.ravel())
    sp, rows, cols = sample_points(labels, n)
    assert sp.dtype == np.int64 and rows.dtype == np.float64 and cols.dtype == np.float64
    assert (np.diff(sp) >= 0).all()
    assert np.array_equal(np.bincount(sp, minlength=K), np.minimum(areas, n))
    r, c = rows.astype(int), cols.astype(int)
    assert np.array_equal(labels[r, c], sp)                      # inside its superpixel
    assert len(np.unique(r * 40 + c)) == len(sp)                 # no pixel twice
    # The first point of each superpixel is its pixel nearest the centroid.
    centre = np.searchsorted(sp, np.arange(K))
    g = build_graph(labels)
    d_centre = (rows[centre] - g.centroids[:, 0]) ** 2 + (cols[centre] - g.centroids[:, 1]) ** 2
    pr, pc = np.indices(labels.shape)
    d_all = (pr - g.centroids[labels, 0]) ** 2 + (pc - g.centroids[labels, 1]) ** 2
    best = np.full(K, np.inf)
    np.minimum.at(best, labels.ravel(), d_all.ravel())
    assert np.allclose(d_centre, best)


def test_sample_points_deterministic_and_spread():
    labels = np.zeros((20, 10), np.int32)
    sp, rows, cols = sample_points(labels, 5)
    assert sp.tolist() == [0] * 5
    assert (rows[0], cols[0]) in {(9.0, 4.0), (9.0, 5.0), (10.0, 4.0), (10.0, 5.0)}
    assert rows[1:].min() < 5 and rows[1:].max() > 14                # top to bottom
    again = sample_points(labels, 5)
    assert all(np.array_equal(x, y) for x, y in zip((sp, rows, cols), again))


def test_sample_points_one_pixel_superpixels():
    labels = np.arange(12).reshape(3, 4)
    sp, rows, cols = sample_points(labels, 10)
    assert sp.tolist() == list(range(12))
    assert np.array_equal(rows * 4 + cols, np.arange(12))
