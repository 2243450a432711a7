"""make3d.core.mesh: planes to a textured mesh, occlusions, sky, simplification and accuracy."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from make3d.core.camera import CameraIntrinsics, depth_from_planes
from make3d.core.mesh import (EDGE_STRONG, EDGE_WEAK, OCCLUSION_GAP, OCCLUSION_Y, SceneMesh, build_mesh, edge_contrast,
                              grid_step, mesh_from_planes, occlusion_edges, open_seams,
                              planes_from_depth, point_cloud_from_planes, project_uv,
                              sample_colors, sample_surface, simplify_mesh, spanning_faces,
                              surface_distances, to_y_up)
from make3d.errors import InvalidInputError


def box_scene(W=160, H=120):
    """A box at 3 m in front of a wall at 6 m, on a ground plane 1.5 m below the camera.

    Returns intrinsics, true z-depth, superpixels (10 px blocks split along the
    box outline and the ground line) and an image.
    """
    k = CameraIntrinsics.from_fov(W, H, 60.0)
    r, c = np.mgrid[0:H, 0:W]
    y = (r - k.cy) / k.fy
    with np.errstate(divide="ignore", invalid="ignore"):
        zg = np.where(y > 0, 1.5 / y, np.inf)
    ground = zg < 6.0
    z = np.where(ground, zg, 6.0)
    box = (r > 30) & (r < 80) & (c > 50) & (c < 100)
    z[box] = 3.0
    cls = np.where(box, 2, np.where(ground, 1, 0))
    blocks = (r // 10) * (W // 10 + 1) + c // 10
    lab = np.unique(blocks * 3 + cls, return_inverse=True)[1].reshape(H, W).astype(np.int32)
    img = np.dstack([cls / 2.0, (c % 16) / 16.0, (r % 16) / 16.0]).astype(np.float32)
    return k, z.astype(np.float32), lab, img, box


def boundary_edges(faces):
    """Edges used by exactly one face, as sorted vertex pairs."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    u, n = np.unique(e, axis=0, return_counts=True)
    return u[n == 1]


def n_components(mesh):
    e = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(mesh.n_vertices,) * 2)
    return connected_components(g, directed=False)[0]


def test_grid_step_meets_the_cell_budget():
    for h, w, cells in [(480, 640, 40_000), (427, 640, 40_000), (900, 1200, 40_000),
                        (17, 3000, 100), (5, 5, 1)]:
        s = grid_step(h, w, cells)
        assert np.ceil(h / s) * np.ceil(w / s) <= cells
        if s > 1:  # and it is the smallest such step
            assert np.ceil(h / (s - 1)) * np.ceil(w / (s - 1)) > cells
    with pytest.raises(InvalidInputError, match="max_cells"):
        grid_step(10, 10, 0)


@pytest.mark.parametrize("step", [1, 2, 3, 7])
def test_one_plane_is_one_connected_sheet_on_its_rays(step):
    """A tilted plane cut into many superpixels: no crack anywhere, vertices on their rays."""
    k = CameraIntrinsics.from_fov(50, 40, 70.0)
    r, c = np.mgrid[0:40, 0:50]
    lab = ((r // 6) * 9 + c // 6).astype(np.int32)
    K = lab.max() + 1
    alpha = np.tile([0.05, 0.1, 0.3], (K, 1))
    m = mesh_from_planes(lab, alpha, k, step=step)
    rows, cols = np.unique(np.r_[np.arange(0, 40, step), 40]), \
        np.unique(np.r_[np.arange(0, 50, step), 50])
    assert m.n_vertices == len(rows) * len(cols)        # every node shared by all sides
    assert m.n_faces == 2 * (len(rows) - 1) * (len(cols) - 1)
    assert n_components(m) == 1
    assert m.stats["open_nodes"] == 0
    # the only open edges are on the image border
    be = boundary_edges(m.faces)
    uv = m.uv[be.ravel()]
    on_border = np.isclose(uv, 0).any(axis=1) | np.isclose(uv, 1).any(axis=1)
    assert on_border.all()
    # every vertex is on its pixel corner's ray and on the plane
    np.testing.assert_allclose(project_uv(m.vertices, k), m.uv, atol=1e-9)
    np.testing.assert_allclose(m.vertices @ alpha[0], 1.0, atol=1e-9)
    assert m.faces.dtype == np.int64 and m.vertices.dtype == np.float64


def test_faces_face_the_camera():
    k, z, lab, img, _ = box_scene()
    lab2, alpha = planes_from_depth(lab, z, k)
    m = mesh_from_planes(lab2, alpha, k, step=2)
    centroid = m.vertices[m.faces].mean(axis=1)
    facing = np.einsum("ij,ij->i", m.face_normals(), -centroid)
    assert (facing > 0).all()
    # and in the +Y-up frame too (a proper rotation keeps the winding)
    v = to_y_up(m.vertices)
    t = v[m.faces]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert (np.einsum("ij,ij->i", n, -t.mean(axis=1)) > 0).all()


def test_occlusion_is_left_open_and_folds_are_joined():
    k, z, lab, img, box = box_scene()
    lab2, alpha = planes_from_depth(lab, z, k)
    np.testing.assert_allclose(depth_from_planes(lab2, alpha, k), z, rtol=1e-5)
    m = mesh_from_planes(lab2, alpha, k, step=2)
    # three pieces: the wall and ground joined along their fold, the box apart
    assert n_components(m) == 2
    assert m.stats["open_nodes"] > 0
    assert not spanning_faces(m, z).any()
    # the same planes with every neighbour joined: rubber sheets around the box
    sheet = mesh_from_planes(lab2, alpha, k, step=2, occlusion_gap=np.inf)
    assert n_components(sheet) == 1
    assert spanning_faces(sheet, z).sum() > 50
    # vertices of the box stay on the box plane (z = 3 m) on both sides
    boxz = m.vertices[np.isclose(m.vertices[:, 2], 3.0), 2]
    assert len(boxz) > 0


def test_open_seams_tell_occlusions_from_cracks():
    k, z, lab, img, box = box_scene()
    lab2, alpha = planes_from_depth(lab, z, k)
    m = mesh_from_planes(lab2, alpha, k, step=2)
    seams, at_occ = open_seams(m, z)
    # the box's outline is open, and every seam is on it: no crack
    assert len(seams) > 10 and at_occ.all()
    # opening every boundary (gap 0) also opens the wall/ground fold: cracks
    cut = mesh_from_planes(lab2, alpha, k, step=2, occlusion_gap=0.0)
    seams0, at0 = open_seams(cut, z)
    assert len(seams0) > len(seams) and (~at0).sum() > 10
    # joining everything leaves no seam at all
    sheet = mesh_from_planes(lab2, alpha, k, step=2, occlusion_gap=np.inf)
    assert len(open_seams(sheet, z)[0]) == 0


def test_occluded_pairs_force_a_boundary_open():
    k = CameraIntrinsics.from_fov(8, 6, 60.0)
    lab = np.zeros((6, 8), np.int32)
    lab[:, 4:] = 1
    same = [[0, 0, 0.5], [0, 0, 0.5]]
    assert mesh_from_planes(lab, same, k, step=2).n_vertices == 20
    m = mesh_from_planes(lab, same, k, step=2, occluded_pairs=[[1, 0]])
    assert m.n_vertices == 24 and m.stats["open_nodes"] == 4


def test_sky_drop_and_backdrop():
    k = CameraIntrinsics.from_fov(40, 30, 60.0)
    lab = np.zeros((30, 40), np.int32)
    lab[:10] = -1                      # no plane: sky
    lab[10:12, :] = 1                  # a plane behind the camera
    alpha = np.array([[0.0, 0.0, 0.25], [0.0, 0.0, -0.5]])
    drop = mesh_from_planes(lab, alpha, k, step=2, sky="drop")
    assert not drop.backdrop.any()
    assert drop.stats["sky_cells"] == 6 * 20
    np.testing.assert_allclose(drop.vertices[:, 2], 4.0)
    back = mesh_from_planes(lab, alpha, k, step=2, sky="backdrop", backdrop_depth=50.0)
    assert back.backdrop.sum() == 2 * 6 * 20
    bv = np.unique(back.faces[back.backdrop])
    sv = np.unique(back.faces[~back.backdrop])
    assert not np.intersect1d(bv, sv).size           # the backdrop shares no vertex
    np.testing.assert_allclose(back.vertices[bv, 2], 50.0)
    np.testing.assert_allclose(project_uv(back.vertices, k), back.uv, atol=1e-9)
    # beyond max_depth is sky too
    far = mesh_from_planes(np.zeros((30, 40), np.int32), [[0, 0, 0.01]], k, max_depth=80.0)
    assert far.n_faces == 0
    # a sky mask
    mask = np.zeros((30, 40), bool)
    mask[:, :20] = True
    masked = mesh_from_planes(np.zeros((30, 40), np.int32), [[0, 0, 0.5]], k, step=2,
                              sky_mask=mask)
    assert masked.n_faces == 2 * 15 * 10


def test_min_depth_clips_along_the_ray():
    k = CameraIntrinsics.from_fov(8, 6, 60.0)
    m = mesh_from_planes(np.zeros((6, 8), np.int32), [[0, 0, 10.0]], k, min_depth=0.2)
    np.testing.assert_allclose(m.vertices[:, 2], 0.2)
    np.testing.assert_allclose(project_uv(m.vertices, k), m.uv, atol=1e-9)


def test_bad_arguments_raise():
    k = CameraIntrinsics.from_fov(8, 6, 60.0)
    lab = np.zeros((6, 8), np.int32)
    with pytest.raises(InvalidInputError, match="intrinsics are for"):
        mesh_from_planes(np.zeros((5, 8), np.int32), [[0, 0, 1]], k)
    with pytest.raises(InvalidInputError, match="sky must be"):
        mesh_from_planes(lab, [[0, 0, 1]], k, sky="cloud")
    with pytest.raises(InvalidInputError, match="finite"):
        mesh_from_planes(lab, [[0, 0, np.nan]], k)
    with pytest.raises(InvalidInputError, match="only 1 planes"):
        mesh_from_planes(lab + 1, [[0, 0, 1]], k)
    with pytest.raises(InvalidInputError, match="step"):
        mesh_from_planes(lab, [[0, 0, 1]], k, step=0)
    with pytest.raises(InvalidInputError, match="integer"):
        mesh_from_planes(lab.astype(float), [[0, 0, 1]], k)
    with pytest.raises(InvalidInputError, match="not both"):
        build_mesh(lab, [[0, 0, 1]], k, max_faces=10, step=2)
    with pytest.raises(InvalidInputError, match="give either max_cells or max_faces"):
        build_mesh(lab, [[0, 0, 1]], k, max_faces=10, max_cells=4, simplify="grid")


def test_build_mesh_names_an_unknown_keyword():
    k, z, lab, img, box = box_scene(40, 30)
    for extra in ({}, {"max_faces": 100}):
        with pytest.raises(InvalidInputError, match=r"unknown keyword arguments 'bogus' for "
                                                    r"mesh_from_planes\(\); it accepts 'step', "
                                                    r"'max_cells'"):
            build_mesh(lab, [[0, 0, 1]], k, bogus=1, **extra)


def test_sample_colors_refuses_floats_outside_unit_range():
    img = np.full((4, 4, 3), 0.5)
    uv = [[0.5, 0.5]]
    assert sample_colors(img * 1.0005, uv).tolist() == [[128, 128, 128]]   # rounding slack
    with pytest.raises(InvalidInputError, match=r"values in \[127.5, 127.5\].*by 255"):
        sample_colors(img * 255, uv)
    with pytest.raises(InvalidInputError, match=r"\[-0.5, -0.5\]"):
        sample_colors(img - 1, uv)


def test_point_cloud_colours_and_sky():
    k, z, lab, img, box = box_scene(80, 60)
    lab2, alpha = planes_from_depth(lab, z, k)
    pc = point_cloud_from_planes(lab2, alpha, k, img)
    assert pc.n_points == 80 * 60 and pc.colors.dtype == np.uint8
    # points are at the true depth and carry their pixel's colour
    np.testing.assert_allclose(pc.points[:, 2], z.ravel(), rtol=1e-5)
    np.testing.assert_array_equal(pc.colors, (img.reshape(-1, 3) * 255 + 0.5).astype(np.uint8))
    lab2[:5] = -1
    assert point_cloud_from_planes(lab2, alpha, k, img).n_points == 80 * 55
    back = point_cloud_from_planes(lab2, alpha, k, img, sky="backdrop", backdrop_depth=9.0)
    assert back.n_points == 80 * 60 and back.backdrop.sum() == 80 * 5
    np.testing.assert_allclose(back.points[back.backdrop, 2], 9.0)
    assert point_cloud_from_planes(lab2, alpha, k, img, step=2).n_points == 40 * 30 - 40 * 2


def test_sample_colors_bilinear_and_any_resolution():
    img = np.zeros((4, 4, 3), np.uint8)
    img[:, 2:] = 200
    uv = np.array([[0.125, 0.5], [0.875, 0.5], [0.5, 0.5]])
    c = sample_colors(img, uv)
    assert c[0].tolist() == [0, 0, 0] and c[1].tolist() == [200, 200, 200]
    assert c[2, 0] == 100
    big = sample_colors(np.ones((3, 70000, 3), np.float32), np.full((70000, 2), 0.5))
    assert big.shape == (70000, 3) and (big == 255).all()


def test_grid_simplification_meets_the_budget():
    k, z, lab, img, box = box_scene()
    lab2, alpha = planes_from_depth(lab, z, k)
    for n in (5000, 1000, 100):
        m = build_mesh(lab2, alpha, k, max_faces=n, simplify="grid")
        assert 0 < m.n_faces <= n and m.stats["simplify"] == "grid"
        assert not spanning_faces(m, z).any()


def test_quadric_simplification_keeps_occlusions_open():
    pytest.importorskip("fast_simplification")
    k, z, lab, img, box = box_scene()
    lab2, alpha = planes_from_depth(lab, z, k)
    lab2[:8] = -1
    full = mesh_from_planes(lab2, alpha, k, step=1, sky="backdrop")
    m = simplify_mesh(full, 3000)
    assert m.n_faces <= 3000 and m.step == 0
    assert m.backdrop.any() and (~m.backdrop).any()
    bv = np.unique(m.faces[m.backdrop])
    assert not np.intersect1d(bv, np.unique(m.faces[~m.backdrop])).size
    np.testing.assert_allclose(m.uv, project_uv(m.vertices, k))
    # planar pieces stay on their planes, and no sheet is stretched over the box outline
    d = surface_distances(sample_surface(m, 5000, rng=1), z, k)
    assert np.median(d) < 0.01
    assert spanning_faces(m, z).sum() == 0
    out = build_mesh(lab2, alpha, k, max_faces=3000, simplify="quadric")
    assert out.n_faces <= 3000 and out.stats["simplify"] == "quadric"


def test_planes_from_depth_recovers_planes():
    k = CameraIntrinsics.from_fov(30, 20, 60.0)
    lab = np.zeros((20, 30), np.int32)
    lab[:, 15:] = 1
    lab[0, 0] = 2                                     # one pixel: too few to fit
    alpha = np.array([[0.02, 0.1, 0.25], [-0.05, 0.0, 0.5], [0, 0, 1.0]])
    z = depth_from_planes(lab, alpha, k)
    out, fit = planes_from_depth(lab, z, k)
    np.testing.assert_allclose(fit[:2], alpha[:2], atol=1e-6)
    assert out[0, 0] == -1 and (out[1:, :15] == 0).all()
    # a depth map at twice the resolution covers the same view
    big = depth_from_planes(np.kron(lab, np.ones((2, 2), np.int32)), alpha,
                            CameraIntrinsics.from_fov(60, 40, 60.0))
    np.testing.assert_allclose(planes_from_depth(lab, big, k)[1][:2], alpha[:2], atol=2e-3)


def test_occlusion_edges_ignore_grazing_planes():
    k, z, lab, img, box = box_scene()
    e = occlusion_edges(z)
    r, c = np.nonzero(e)
    # edges only around the box outline (and the ground meeting the wall is a fold, not an edge)
    ring = np.zeros_like(box)
    ring[29:82, 49:102] = True
    ring[32:79, 52:99] = False
    assert ring[r, c].all() and e.sum() > 100
    ground = np.full((60, 10), np.nan)
    ground[30:] = 1.5 / ((np.arange(30, 60)[:, None] - 29.5) / 50.0)
    assert not occlusion_edges(ground).any()


def test_surface_distances_and_sampling():
    k = CameraIntrinsics.from_fov(40, 30, 60.0)
    z = np.full((30, 40), 2.0)
    pts = sample_surface(mesh_from_planes(np.zeros((30, 40), np.int32), [[0, 0, 1 / 2.2]], k),
                         500, rng=0)
    assert pts.shape == (500, 3)
    d = surface_distances(pts, z, k)
    # point-to-plane: exact over the surface; only points off its edge (the last half
    # pixel at the image border) are measured to the nearest true point instead
    assert np.median(d) == pytest.approx(0.2, abs=1e-9) and d.min() >= 0.2 - 1e-9
    assert np.mean(np.abs(d - 0.2) < 1e-9) > 0.8
    with pytest.raises(InvalidInputError, match="no valid"):
        surface_distances(pts, np.full((30, 40), np.nan), k)
    empty = SceneMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 2)), k,
                      np.zeros(0, bool))
    assert sample_surface(empty, 10).shape == (0, 3)


# --------------------------------------------------------------------------- the MRF's y_ij

def _two_planes(right_z=2.1):
    """Superpixel 0 (left half) at 2 m, 1 (right half) at ``right_z``, on a 40 x 30 grid."""
    k = CameraIntrinsics.from_fov(40, 30, 60.0)
    lab = np.zeros((30, 40), np.int32)
    lab[:, 20:] = 1
    return k, lab, np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.0 / right_z]])


def test_low_y_opens_a_boundary_the_planes_agree_on_within_the_gap():
    k, lab, alpha = _two_planes(2.1)               # a 5% gap: under occlusion_gap = 0.1
    joined_v = 21 * 16                              # step 2: 21 x 16 grid nodes, all shared
    plain = mesh_from_planes(lab, alpha, k, step=2)
    assert plain.n_vertices == joined_v and plain.stats["open_nodes"] == 0
    low = mesh_from_planes(lab, alpha, k, step=2, edges=[[0, 1]], y=[0.2], occlusion_y=0.5)
    # the 16 nodes on the boundary column get a vertex on each side
    assert low.n_vertices == joined_v + 16
    assert low.stats["open_nodes"] == low.stats["y_open_nodes"] == 16
    assert n_components(low) == 2
    np.testing.assert_allclose(np.unique(np.round(low.vertices[:, 2], 9)), [2.0, 2.1])
    # the pair's order does not matter, and build_mesh passes the MRF through
    rev = build_mesh(lab, alpha, k, step=2, edges=np.array([[1, 0]]), y=np.array([0.2]),
                     occlusion_y=0.5)
    assert rev.n_vertices == joined_v + 16
    # switched off, or a small-gap threshold above the 5% gap: joined again
    assert mesh_from_planes(lab, alpha, k, step=2, edges=[[0, 1]], y=[0.2],
                            occlusion_y=0).n_vertices == joined_v
    assert mesh_from_planes(lab, alpha, k, step=2, edges=[[0, 1]], y=[0.2], occlusion_y=0.5,
                            occlusion_y_gap=0.06).n_vertices == joined_v
    # a large gap opens the boundary whatever y says
    k, lab, far = _two_planes(3.0)
    m = mesh_from_planes(lab, far, k, step=2, edges=[[0, 1]], y=[0.99], occlusion_y=0.5)
    assert m.n_vertices == joined_v + 16 and m.stats["y_open_nodes"] == 0


def test_default_rule_takes_only_sure_y_and_opens_above_nine_percent():
    # by default only y_ij below 0.4 opens a 5% gap (0.45 did at the old 0.5)
    k, lab, alpha = _two_planes(2.1)
    assert OCCLUSION_Y == 0.4 and OCCLUSION_GAP == 0.09
    m = mesh_from_planes(lab, alpha, k, step=2, edges=[[0, 1]], y=[0.45])
    assert m.stats["open_nodes"] == m.stats["y_open_nodes"] == 0
    m = mesh_from_planes(lab, alpha, k, step=2, edges=[[0, 1]], y=[0.35])
    assert m.stats["open_nodes"] == m.stats["y_open_nodes"] == 16
    # 8% stays joined, 9.5% opens (the old 10% default joined it)
    assert mesh_from_planes(lab, _two_planes(2.16)[2], k, step=2).stats["open_nodes"] == 0
    assert mesh_from_planes(lab, _two_planes(2.19)[2], k, step=2).stats["open_nodes"] == 16
    assert mesh_from_planes(lab, _two_planes(2.19)[2], k, step=2,
                            occlusion_gap=0.1).stats["open_nodes"] == 0


def test_high_y_keeps_a_boundary_shared():
    k, lab, alpha = _two_planes(2.1)
    for y in (0.5, 0.6, 0.99):                     # not below occlusion_y = 0.5
        m = mesh_from_planes(lab, alpha, k, step=2, edges=[[0, 1]], y=[y], occlusion_y=0.5)
        assert m.n_vertices == 21 * 16 and m.stats["open_nodes"] == 0
        assert n_components(m) == 1
    # a threshold above y opens it
    m = mesh_from_planes(lab, alpha, k, step=2, edges=[[0, 1]], y=[0.6], occlusion_y=0.7)
    assert m.stats["y_open_nodes"] == 16
    # of repeated pairs the lowest y counts
    m = mesh_from_planes(lab, alpha, k, step=2, edges=[[0, 1], [1, 0]], y=[0.9, 0.2],
                         occlusion_y=0.5)
    assert m.stats["y_open_nodes"] == 16


def test_low_y_keeps_a_fold_joined_and_unknown_pairs_go_by_the_gap():
    k, lab, _ = _two_planes()
    # the right plane is tilted and meets the left one (z = 2 m) on the boundary corners
    xb = (20 - 0.5 - k.cx) / k.fx
    fold = np.array([[0.0, 0.0, 0.5], [0.8, 0.0, 0.5 - 0.8 * xb]])
    z_right = 1.0 / (fold[1, 0] * ((np.arange(41) - 0.5 - k.cx) / k.fx) + fold[1, 2])
    assert z_right[40] / z_right[20] < 0.9           # really a fold, not one plane
    m = mesh_from_planes(lab, fold, k, step=2, edges=[[0, 1]], y=[0.1], occlusion_y=0.5)
    assert m.n_vertices == 21 * 16 and m.stats["open_nodes"] == 0
    # a pair the MRF did not list (here only 0-2 is listed) is judged by the gap alone
    k, lab, alpha = _two_planes(2.1)
    lab3 = lab.copy()
    lab3[:2, :2] = 2
    alpha3 = np.vstack([alpha, [[0.0, 0.0, 0.5]]])
    m = mesh_from_planes(lab3, alpha3, k, step=2, edges=[[0, 2]], y=[0.1], occlusion_y=0.5)
    assert m.stats["open_nodes"] == 0


def test_bad_edges_and_y_raise():
    k, lab, alpha = _two_planes()
    for kw, msg in [(dict(edges=[[0, 1]]), "together"),
                    (dict(y=[0.2]), "together"),
                    (dict(edges=[[0, 1]], y=[0.2, 0.3]), "one value per edge"),
                    (dict(edges=[[0, 1, 2]], y=[0.2]), r"\(M, 2\) integer"),
                    (dict(edges=[[0.0, 1.0]], y=[0.2]), "integer"),
                    (dict(edges=[[0, 2]], y=[0.2]), "there are 2 planes"),
                    (dict(edges=[[0, 1]], y=[1.5]), r"\[0, 1\]"),
                    (dict(edges=[[0, 1]], y=[np.nan]), r"\[0, 1\]"),
                    (dict(occlusion_y=1.5), "occlusion_y must"),
                    (dict(occlusion_y_gap=-0.1), "occlusion_y_gap")]:
        with pytest.raises(InvalidInputError, match=msg):
            mesh_from_planes(lab, alpha, k, step=2, **kw)
    # empty edges are fine (a photo of one superpixel)
    m = mesh_from_planes(lab, alpha, k, step=2, edges=np.zeros((0, 2), np.int32), y=[])
    assert m.stats["open_nodes"] == 0


# --------------------------------------------------------------------------- the photo's edges

def _step_image(step, H=30, W=40, col=20):
    """Grey 0.2 left of column ``col``, ``0.2 + step`` from it on (float RGB)."""
    img = np.full((H, W, 3), 0.2, np.float32)
    img[:, col:] += step
    return img


def test_edge_contrast_is_the_grey_step_within_two_pixels():
    c = edge_contrast(_step_image(0.5), (30, 40))
    assert c.shape == (30, 40) and c.dtype == np.float32
    # the step lies on pixel corner 20: corners 18..22 are within two pixels of it
    np.testing.assert_allclose(c[:, 18:23], 0.5, rtol=1e-6)
    assert (c[:, :18] == 0).all() and (c[:, 23:] == 0).all()
    # uint8 photos, and photos at another resolution of the same view, give the same
    u8 = (_step_image(0.5) * 255 + 0.5).astype(np.uint8)
    np.testing.assert_allclose(edge_contrast(u8, (30, 40)), c, atol=2 / 255)
    big = np.repeat(np.repeat(_step_image(0.5), 2, axis=0), 2, axis=1)
    np.testing.assert_allclose(edge_contrast(big, (30, 40)), c, atol=1e-6)
    # the grey level is the mean of R, G and B
    red = np.zeros((30, 40, 3), np.float32)
    red[:, 20:, 0] = 0.9
    np.testing.assert_allclose(edge_contrast(red, (30, 40))[:, 20], 0.3, rtol=1e-6)
    with pytest.raises(InvalidInputError, match="RGB"):
        edge_contrast(np.zeros((30, 40)), (30, 40))
    with pytest.raises(InvalidInputError, match=r"\[0, 1\]"):
        edge_contrast(_step_image(0.5) * 255, (30, 40))


def test_a_strong_image_edge_opens_a_small_gap():
    k, lab, alpha = _two_planes(2.14)               # a 7% gap: joined by the gap alone
    joined_v = 21 * 16
    assert mesh_from_planes(lab, alpha, k, step=2).n_vertices == joined_v
    m = mesh_from_planes(lab, alpha, k, step=2, image=_step_image(0.5))
    # above 0.5 x occlusion_gap on a strong edge: the 16 boundary nodes open
    assert m.n_vertices == joined_v + 16
    assert m.stats["open_nodes"] == m.stats["edge_open_nodes"] == 16
    assert n_components(m) == 2
    # a medium edge (between EDGE_WEAK and EDGE_STRONG) keeps the plain gap test
    mid = 0.5 * (EDGE_WEAK + EDGE_STRONG)
    m = mesh_from_planes(lab, alpha, k, step=2, image=_step_image(mid))
    assert m.n_vertices == joined_v and m.stats["edge_open_nodes"] == 0
    # a 3% gap stays joined on a strong edge, and so does a fold (gap 0)
    k, lab, alpha = _two_planes(2.06)
    assert mesh_from_planes(lab, alpha, k, step=2,
                            image=_step_image(0.5)).n_vertices == joined_v
    # the scale is a factor on occlusion_gap: with the gap test off all stays joined
    k, lab, alpha = _two_planes(2.14)
    for kw in (dict(occlusion_gap=np.inf), dict(edge_gap_scale=1.0)):
        m = mesh_from_planes(lab, alpha, k, step=2, image=_step_image(0.5), **kw)
        assert m.n_vertices == joined_v and m.stats["open_nodes"] == 0


def test_no_image_edge_joins_a_larger_gap():
    k, lab, alpha = _two_planes(2.4)                # a 20% gap: open by the gap alone
    joined_v = 21 * 16
    assert mesh_from_planes(lab, alpha, k, step=2).n_vertices == joined_v + 16
    flat = np.full((30, 40, 3), 0.5, np.float32)
    m = mesh_from_planes(lab, alpha, k, step=2, image=flat)
    # within 2.5 x occlusion_gap where the photo shows no edge: joined
    assert m.n_vertices == joined_v and m.stats["flat_joined_nodes"] == 16
    assert n_components(m) == 1
    # a strong edge keeps it open; so does the MRF's y, and a pair known to be occluded
    assert mesh_from_planes(lab, alpha, k, step=2,
                            image=_step_image(0.5)).n_vertices == joined_v + 16
    m = mesh_from_planes(lab, alpha, k, step=2, image=flat, edges=[[0, 1]], y=[0.2])
    assert m.n_vertices == joined_v + 16 and m.stats["y_open_nodes"] == 16
    assert m.stats["flat_joined_nodes"] == 0
    m = mesh_from_planes(lab, alpha, k, step=2, image=flat, occluded_pairs=[[0, 1]])
    assert m.n_vertices == joined_v + 16
    # beyond 2.5 x occlusion_gap it opens on any photo; build_mesh passes the image through
    k, lab, alpha = _two_planes(2.6)
    assert build_mesh(lab, alpha, k, step=2, image=flat).n_vertices == joined_v + 16
    for kw, msg in [(dict(edge_gap_scale=1.5), "edge_gap_scale"),
                    (dict(flat_gap_scale=0.5), "flat_gap_scale"),
                    (dict(flat_gap_scale=np.inf), "flat_gap_scale"),
                    (dict(edge_weak=0.5, edge_strong=0.1), "edge_weak")]:
        with pytest.raises(InvalidInputError, match=msg):
            mesh_from_planes(lab, alpha, k, step=2, image=flat, **kw)


def test_image_edges_open_a_rubber_sheet_the_gap_misses():
    """The depth model puts the box 8% before the wall, the truth 15%: only the edge opens it."""
    k, z, lab, img, box = box_scene()
    z_est = z.copy()
    z_est[box] = 6.0 / 1.08
    z[box] = 6.0 / 1.15
    lab2, alpha = planes_from_depth(lab, z_est, k)
    plain = mesh_from_planes(lab2, alpha, k, step=2)
    assert spanning_faces(plain, z).sum() > 20
    m = mesh_from_planes(lab2, alpha, k, step=2, image=img)
    assert not spanning_faces(m, z).any()
    assert m.stats["edge_open_nodes"] > 0
    seams, at_occ = open_seams(m, z)
    assert len(seams) > 10 and at_occ.all()         # the box outline, and no crack


class _FoldingSimplifier:
    """A stand-in for fast_simplification that folds a sheet over, as the real one does at
    two or three faces on some photos: two triangles on one half of the photo, one of them
    wound away from the camera, the other half of the photo left out."""

    @staticmethod
    def simplify(v, f, target_count):
        corners = [np.argmin(v[:, 0] + v[:, 1]), np.argmax(v[:, 0] - v[:, 1]),
                   np.argmax(v[:, 0] + v[:, 1])]            # TL, TR, BR of the sheet
        return v[corners], np.array([[0, 2, 1], [0, 1, 2]])


def _photo_area(mesh):
    t = mesh.uv[mesh.faces]
    return 0.5 * ((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                  - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))


def test_quadric_decimation_that_folds_the_mesh_over_is_refused(monkeypatch):
    """--max-faces 2 gave two faces lying on each other, one wound away, half the photo
    missing (mesh-fix defect 2): such a result is refused, and build_mesh falls back to
    the grid, one quad over the whole photo."""
    import make3d.core.mesh as core

    monkeypatch.setattr(core, "_fast_simplification", lambda: _FoldingSimplifier)
    k = CameraIntrinsics.from_fov(32, 24, 60.0)
    lab = np.zeros((24, 32), np.int32)
    full = mesh_from_planes(lab, [[0.0, 0.02, 0.5]], k, step=4)
    assert (_photo_area(full) > 0).all()                   # a photo's mesh has no fold
    with pytest.raises(InvalidInputError, match="folds the mesh over"):
        simplify_mesh(full, 2)
    for n in (2, 3):
        m = build_mesh(lab, [[0.0, 0.02, 0.5]], k, max_faces=n)
        assert m.n_faces == 2 and m.stats["simplify"] == "grid"
        area = _photo_area(m)
        assert (area > 0).all() and area.sum() == pytest.approx(1.0)   # the whole photo
    with pytest.raises(InvalidInputError, match="folds"):
        build_mesh(lab, [[0.0, 0.02, 0.5]], k, max_faces=2, simplify="quadric")


def test_quadric_decimation_that_uncovers_the_photo_is_refused():
    """At tiny budgets decimation eats in from the borders (--max-faces 3 kept 31 % of a
    photo, 10 faces 66 %): that is refused, and build_mesh takes the coarse grid, which
    keeps the whole photo."""
    pytest.importorskip("fast_simplification")
    k = CameraIntrinsics.from_fov(96, 64, 60.0)
    lab = (np.arange(64)[:, None] // 8 * 12 + np.arange(96)[None] // 8).astype(np.int32)
    alpha = np.tile([0.0, 0.02, 0.5], (96, 1)) + np.random.default_rng(0).normal(0, 0.003,
                                                                                (96, 3))
    full = mesh_from_planes(lab, alpha, k, step=2, occlusion_gap=np.inf)
    assert _photo_area(full).sum() == pytest.approx(1.0)
    loose = simplify_mesh(full, 10, max_loss=1.0)
    assert loose.n_faces <= 10 and _photo_area(loose).sum() < 0.9    # what it did
    with pytest.raises(InvalidInputError, match="covers only"):
        simplify_mesh(full, 10)
    for n in (3, 10, 100):
        m = build_mesh(lab, alpha, k, max_faces=n, occlusion_gap=np.inf)
        assert m.n_faces <= n and m.stats["simplify"] == "grid"
        assert _photo_area(m).sum() == pytest.approx(1.0)
    big = build_mesh(lab, alpha, k, max_faces=1500, occlusion_gap=np.inf)
    assert big.stats["simplify"] == "quadric" and _photo_area(big).sum() > 0.98


def test_uint16_photos_are_read_as_such_by_the_mesh():
    """A 16-bit photo gives the colours and edge contrast of its 8-bit twin (not 255s)."""
    from make3d.core.mesh import edge_contrast, sample_colors

    rng = np.random.default_rng(3)
    u8 = (rng.uniform(0, 1, (24, 32, 3)) * 255).astype(np.uint8)
    u16 = u8.astype(np.uint16) * 257
    uv = rng.uniform(0.05, 0.95, (50, 2))
    np.testing.assert_array_equal(sample_colors(u16, uv), sample_colors(u8, uv))
    np.testing.assert_allclose(edge_contrast(u16, (24, 32)), edge_contrast(u8, (24, 32)),
                               atol=1e-5)


@pytest.mark.parametrize("kw, match", [
    (dict(max_faces="abc"), "max_faces must be a whole number >= 2"),
    (dict(max_faces=2.9), "max_faces must be a whole number"),
    (dict(step=2.5), r"step \(pixels\) must be a whole number"),
    (dict(occluded_pairs=[0, 1, 2]), r"occluded_pairs must be a \(P, 2\) integer array"),
    (dict(occluded_pairs=[[0, 99]]), "occluded_pairs name superpixels 0..99 but there are 2"),
    (dict(image=np.zeros((64, 48, 3), np.float32)), "another aspect ratio"),   # transposed
])
def test_bad_mesh_arguments_are_one_clear_error(kw, match):
    from make3d.core.camera import CameraIntrinsics
    from make3d.core.mesh import build_mesh

    k = CameraIntrinsics.from_fov(64, 48, 60)
    lab = np.zeros((48, 64), np.int32)
    lab[:, 32:] = 1
    with pytest.raises(InvalidInputError, match=match):
        build_mesh(lab, [[0, 0, 0.5], [0, 0, 0.25]], k, **kw)
