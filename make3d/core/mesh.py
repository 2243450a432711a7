"""Textured 3D models from the plane MRF: planes -> vertices, faces and texture coordinates.

A plane file (or :class:`~make3d.core.depth.DepthResult`) gives, on the
working copy's pixel grid, a superpixel label per pixel and a plane
``alpha[k]`` per superpixel (``z = 1 / ((x, y, 1) @ alpha)`` with
``x = (col - cx) / fx``, ``y = (row - cy) / fy``).  :func:`mesh_from_planes`
turns that into a triangle mesh:

1. A vertex grid at pixel *corners*, every ``step`` pixels (``step`` adapts
   to the image so the grid has at most ``max_cells`` cells, see
   :func:`grid_step`).  Each grid cell takes the superpixel of its centre
   pixel and becomes two triangles on that superpixel's plane.
2. At a grid node, every superpixel of the (up to four) cells around it
   gives a candidate vertex on its own plane, on the node's ray.  Candidates
   of superpixels that meet there are merged into one shared vertex (no
   cracks between connected neighbours) when their depths agree: the
   relative gap ``|z_i - z_j| / min(z_i, z_j)`` at the node is at most
   ``occlusion_gap`` (default :data:`OCCLUSION_GAP`).  Where the gap is
   larger the boundary is an occlusion and each side keeps its own vertex, so
   no "rubber sheet" is stretched across the depth jump.  The plane MRF's
   own verdict counts too: given its ``edges`` and ``y`` (``y_ij`` = the
   model's probability that the boundary of superpixels ``i``, ``j`` is not
   an occlusion), a boundary with ``y_ij < occlusion_y`` is opened already
   where its gap exceeds the smaller ``occlusion_y_gap`` (default
   :data:`OCCLUSION_Y_GAP`).  Its default :data:`OCCLUSION_Y` (0.4) takes
   only the MRF's surest occlusions, since on synthetic scenes the cracks
   its other calls cost buy fewer spanning faces than a smaller gap does.  In short, the
   node pair of ``i`` and ``j`` stays apart when::

       gap > occlusion_gap  or  (y_ij < occlusion_y  and  gap > occlusion_y_gap)

   or when ``(i, j)`` is one of ``occluded_pairs``.  Given the photo
   (``image``), the gap threshold also follows its edges, since the planes'
   gap alone says little about a true occlusion (on synthetic scenes a node
   pair beside one is as rare, about 1 in 20, at any gap up to 20 %): a node
   on a strong image edge (a grey-level step of at least ``edge_strong``, default
   :data:`EDGE_STRONG`: a quarter of the range, within two pixels) is opened
   already above ``edge_gap_scale`` times ``occlusion_gap`` (0.5: 4.5 %), and
   one with no image edge nearby (a step below ``edge_weak``,
   :data:`EDGE_WEAK`: a texture-less surface, seldom an occlusion) is joined
   up to ``flat_gap_scale`` times it (2.8: 25 %).  The small gap is kept
   because ``y_ij`` also drops at folds, where the planes meet (gap near 0)
   and must stay joined, and because the model's ``y_ij`` alone is a weak
   occlusion detector.  Because the decision is made per node, a boundary
   whose planes meet at one end (a fold) and part at the other is closed
   where they meet and open where they do not.  Cells on superpixels that
   are not neighbours in the MRF's graph (a thin superpixel between them
   fell between the grid's sample points) have no ``y_ij`` and are judged
   by the gap alone.  A merged vertex sits at the mean depth of its
   candidates, still on the node's ray.
3. Cells with no plane (label -1, ``sky_mask``) or whose plane is behind the
   camera or beyond ``max_depth`` at a corner are *sky*: left out
   (``sky="drop"``) or put on a fronto-parallel backdrop at
   ``backdrop_depth`` (``sky="backdrop"``), a sheet of its own that shares no
   vertex with the scene.

Every vertex lies on the ray of the pixel corner it was made for, so the
texture coordinate of a vertex is simply its position in the photo
(:func:`project_uv` recomputes it for moved vertices, e.g. after
:func:`simplify_mesh`), and the model seen from the photo's camera is the
photo.  Faces are wound counter-clockwise as seen from the camera, so their
normals point toward it.

Frames: meshes here are in the OpenCV camera frame of the photo (x right,
y down, z forward, metres).  File formats want +Y up: :func:`to_y_up`
(``diag(1, -1, -1)``, a rotation by 180 degrees about x) gives the glTF
frame in which the camera sits at the origin looking down -Z.
"""

from dataclasses import dataclass, field
import logging
import math

import numpy as np

from make3d.core._checks import check_number, check_options, unit_float
from make3d.core.camera import CameraIntrinsics, check_size, same_aspect
from make3d.errors import DependencyNotInstalled, InvalidInputError

__all__ = ["SKY_MODES", "OCCLUSION_GAP", "OCCLUSION_Y", "OCCLUSION_Y_GAP", "MAX_CELLS",
           "EDGE_STRONG", "EDGE_WEAK", "EDGE_GAP_SCALE", "FLAT_GAP_SCALE", "edge_contrast",
           "SceneMesh", "PointCloud", "grid_step", "mesh_from_planes", "point_cloud_from_planes",
           "project_uv", "sample_colors", "simplify_mesh", "build_mesh", "to_y_up",
           "Y_UP_FROM_CV", "planes_from_depth", "occlusion_edges", "spanning_faces", "open_seams",
           "sample_surface", "depth_points", "TrueSurface", "surface_distances"]

log = logging.getLogger(__name__)

#: What to do with sky and beyond-range cells.
SKY_MODES = ("drop", "backdrop")
#: Relative depth gap at a vertex above which two superpixels are taken as
#: an occlusion (not joined).  The MRF's connectivity term makes connected
#: neighbours meet exactly at their boundary points, so their gap at the
#: grid nodes nearby is a few percent at most; real occlusions in photos are
#: jumps of tens of percent.  9 % rather than 10 %: with the MRF's ``y_ij`` test
#: kept to its surest calls (:data:`OCCLUSION_Y`) it leaves about as many cracks
#: on the 64 synthetic scenes of bench/mesh_accuracy.py and fewer faces spanning
#: a true occlusion (25 against 32 with 10 % and 0.5; on 32 other scenes 17
#: against 21).
OCCLUSION_GAP = 0.09
#: ``y_ij`` (the MRF's probability of "no occlusion") below which a boundary
#: counts as an occlusion for the MRF (the probability's decision boundary is 0.5).
#: The shipped model's ``y_ij`` lie in about [0.4, 0.6]; below 0.5 it flags
#: ~10% of the boundaries, with ~3 times the base rate of true occlusions on
#: synthetic scenes (bench/mesh_accuracy.py; docs/conventions.md).  The
#: default is the lower 0.4 (~1 % of the boundary points with a 3-9 % gap):
#: with a 10 % gap, 0.5 kept 5 faces from spanning a true occlusion on the 64
#: synthetic scenes for 529 more cracks, and none on 32 other scenes for 367
#: more, so those openings are better spent on a smaller :data:`OCCLUSION_GAP`.
#: 0 turns the test off (at a 9 % gap: the same spanning faces, ~50 fewer cracks).
OCCLUSION_Y = 0.4
#: Relative gap at a node above which a boundary the MRF calls an occlusion
#: (``y_ij < OCCLUSION_Y``) is opened: above the gaps of most neighbours the
#: MRF calls connected (90% of them are below 0.03 indoors, 0.01 outdoors),
#: so it opens MRF occlusions whose planes really part, and keeps folds
#: (gap near 0) joined.
OCCLUSION_Y_GAP = 0.03
#: Grey-level step (fraction of the full range, from a Sobel filter of the
#: photo on the label grid) within two pixels of a boundary node at or above
#: which the node is on a strong image edge.  On 64 synthetic scenes the node
#: pairs whose planes part by 3-20 % are beside a true occlusion 13-17 % of the
#: time there, against 4 % overall (bench/mesh_accuracy.py).  Half of it
#: (0.125) opens more true occlusions on those scenes but also the seams of
#: real textured stone (fountain-P11, with the 10 % gap and ``y_ij`` < 0.5 then
#: in force: 178 open seam edges against 65, 95 at 0.25).
EDGE_STRONG = 0.25
#: Step below which a boundary node has no image edge nearby: such node pairs
#: are beside a true occlusion about 1 % of the time.
EDGE_WEAK = 0.0125
#: Factor on ``occlusion_gap`` for nodes on a strong image edge (opened above
#: 4.5 % by default).
EDGE_GAP_SCALE = 0.5
#: Factor on ``occlusion_gap`` for nodes with no image edge (joined up to
#: 25 % by default).
FLAT_GAP_SCALE = 2.8
#: Default cell budget of the vertex grid (two triangles per cell): a
#: 640 x 480 working copy gets a grid step of 3 pixels, about 68k faces
#: (1.5 MB of glTF geometry, 3.5 MB as OBJ text).
MAX_CELLS = 40_000
#: Rotation from the OpenCV camera frame to the +Y-up (glTF) frame.
Y_UP_FROM_CV = np.diag([1.0, -1.0, -1.0])
Y_UP_FROM_CV.flags.writeable = False


@dataclass(eq=False)
class SceneMesh:
    """A triangle mesh of a photo, in the photo's camera frame.

    Attributes
    ----------
    vertices : ndarray of shape (N, 3), float64
        Metres, OpenCV camera frame (x right, y down, z forward).
    faces : ndarray of shape (M, 3), int64
        Counter-clockwise seen from the camera (normals toward it).
    uv : ndarray of shape (N, 2), float64
        Texture coordinates in [0, 1]: ``u`` left to right, ``v`` bottom to
        top of the photo (the OpenGL / trimesh convention).
    intrinsics : CameraIntrinsics
        Camera of the label grid the mesh was made on (any resolution of the
        photo works for texturing: UVs are relative).
    backdrop : ndarray of shape (M,), bool
        Faces on the sky backdrop.
    step : int
        Grid step in label pixels (0 if the mesh was simplified).
    stats : dict
        Counts from the construction: cells, joined and open boundary node
        pairs, and the open ones opened by the MRF's ``y`` alone.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    intrinsics: CameraIntrinsics
    backdrop: np.ndarray
    step: int = 0
    stats: dict = field(default_factory=dict)

    @property
    def n_vertices(self):
        return int(len(self.vertices))

    @property
    def n_faces(self):
        return int(len(self.faces))

    def face_normals(self):
        """Unit normals (M, 3) of the faces, from their winding."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.where(norm > 0, norm, 1.0)


@dataclass(eq=False)
class PointCloud:
    """Coloured points of a photo, in the photo's camera frame.

    Attributes
    ----------
    points : ndarray of shape (N, 3), float64
        Metres, OpenCV camera frame.
    colors : ndarray of shape (N, 3), uint8
        RGB.
    intrinsics : CameraIntrinsics
        Of the label grid.
    backdrop : ndarray of shape (N,), bool
        Points on the sky backdrop.
    step : int
        Sampling step in label pixels.
    """

    points: np.ndarray
    colors: np.ndarray
    intrinsics: CameraIntrinsics
    backdrop: np.ndarray
    step: int = 1

    @property
    def n_points(self):
        return int(len(self.points))


def to_y_up(points):
    """Points from the OpenCV camera frame to the +Y-up frame of glTF.

    Parameters
    ----------
    points : array_like of shape (N, 3)

    Returns
    -------
    ndarray of shape (N, 3), float64
        ``(x, -y, -z)``: x right, y up, the camera looking down -z.

    Examples
    --------
    >>> from make3d.core.mesh import to_y_up
    >>> to_y_up([[1.0, 2.0, 3.0]]).tolist()
    [[1.0, -2.0, -3.0]]
    """
    return np.asarray(points, dtype=np.float64) @ Y_UP_FROM_CV.T


def grid_step(height, width, max_cells=MAX_CELLS):
    """Smallest grid step (pixels) whose grid on ``height`` x ``width`` has <= ``max_cells`` cells.

    Examples
    --------
    >>> from make3d.core.mesh import grid_step
    >>> grid_step(480, 640, 40_000)
    3
    >>> grid_step(480, 640, 10**6)
    1
    """
    if height < 1 or width < 1:
        raise InvalidInputError(f"grid size must be positive, got {width}x{height}")
    if not max_cells >= 1:
        raise InvalidInputError(f"max_cells must be at least 1, got {max_cells}")
    s = max(1, int(math.floor(math.sqrt(height * width / max_cells))))
    while math.ceil(height / s) * math.ceil(width / s) > max_cells:
        s += 1
    return s


def _check_planes(labels, alpha, intrinsics):
    lab = np.asarray(labels)
    if lab.ndim != 2 or not np.issubdtype(lab.dtype, np.integer):
        raise InvalidInputError(f"labels must be an (h, w) integer array, got shape "
                                f"{lab.shape} and dtype {lab.dtype}")
    a = np.asarray(alpha, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InvalidInputError(f"alpha must be (K, 3), got {a.shape=}")
    if not np.isfinite(a).all():
        raise InvalidInputError("alpha must be finite; give planes with no estimate the "
                                "label -1 instead")
    if lab.size and int(lab.max()) >= len(a):
        raise InvalidInputError(f"labels go up to {int(lab.max())} but there are only "
                                f"{len(a)} planes")
    if not isinstance(intrinsics, CameraIntrinsics):
        raise InvalidInputError(f"intrinsics must be a CameraIntrinsics, got "
                                f"{type(intrinsics).__name__}")
    check_size(intrinsics, lab.shape, fix="pass the intrinsics of the label grid (the "
                                         "working copy)")
    return lab, a


def _check_sky(sky, sky_mask, shape, min_depth, max_depth, backdrop_depth):
    if sky not in SKY_MODES:
        raise InvalidInputError(f"sky must be one of {SKY_MODES}, got {sky!r}")
    if not (0 <= min_depth < max_depth and math.isfinite(max_depth)):
        raise InvalidInputError(f"need 0 <= min_depth < max_depth < inf, got "
                                f"min_depth={min_depth}, max_depth={max_depth}")
    if backdrop_depth is None:
        backdrop_depth = max_depth
    if not (backdrop_depth > 0 and math.isfinite(backdrop_depth)):
        raise InvalidInputError(f"backdrop_depth must be positive metres, got {backdrop_depth}")
    if sky_mask is not None:
        sky_mask = np.asarray(sky_mask)
        if sky_mask.shape != shape or sky_mask.dtype != np.bool_:
            raise InvalidInputError(f"sky_mask must be a bool array of the labels' shape "
                                    f"{shape}, got {sky_mask.dtype} {sky_mask.shape}")
    return sky_mask, float(backdrop_depth)


def edge_contrast(image, shape):
    """Image edge strength around each pixel corner: the largest grey-level step nearby.

    The photo is resized to the label grid (area averaging), turned to grey
    (the mean of R, G and B), and its Sobel gradient magnitude divided by 4,
    so a clean step from grey level ``a`` to ``b`` gives ``|b - a|`` (a
    fraction of the full range).  Entry ``(i, j)`` is the largest of these
    over the 4 x 4 pixels around pixel corner ``(i, j)`` (rows ``i - 2 ..
    i + 1``, columns ``j - 2 .. j + 1``, as far as they are in the image),
    i.e. within two pixels of the grid node there.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        The photo, float in [0, 1], uint8 or uint16, with the label grid's field of
        view.
    shape : tuple of int
        ``(h, w)`` of the label grid.

    Returns
    -------
    ndarray of shape (h, w), float32
        Corner ``(i, j)`` for ``i < h``, ``j < w``; a mesh's last grid row and
        column (corners ``h`` and ``w``) take row ``h - 1`` and column
        ``w - 1``.

    Raises
    ------
    InvalidInputError
        If ``image`` is not (H, W, 3), a float image out of [0, 1], or of
        another aspect ratio than the grid.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.mesh import edge_contrast
    >>> img = np.zeros((6, 8, 3), np.float32); img[:, 4:] = 0.5   # a step at column 4
    >>> edge_contrast(img, (6, 8))[0].round(3).tolist()     # corners 2..6: within 2 px
    [0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.0]
    """
    import cv2

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InvalidInputError(f"image must be (H, W, 3) RGB, got {img.shape=}")
    if img.dtype != np.uint8:
        img = unit_float(img)
    h, w = int(shape[0]), int(shape[1])
    if not same_aspect(img.shape[1], img.shape[0], w, h):
        raise InvalidInputError(f"the image is {img.shape[1]}x{img.shape[0]}, another aspect "
                                f"ratio than the {w}x{h} label grid: give the photo the planes "
                                f"are of (a transposed or cropped one would be stretched)")
    if img.shape[:2] != (h, w):     # resized first: a 12 MP photo costs no more than its copy
        img = cv2.resize(np.ascontiguousarray(img), (w, h), interpolation=cv2.INTER_AREA)
    grey = img.mean(axis=2, dtype=np.float32) / (255.0 if img.dtype == np.uint8 else 1.0)
    g = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0, borderType=cv2.BORDER_REPLICATE),
                 cv2.Sobel(grey, cv2.CV_32F, 0, 1, borderType=cv2.BORDER_REPLICATE)) / 4.0
    # max over rows i-2..i+1, columns j-2..j+1 (pixels outside the image ignored)
    return cv2.dilate(g, np.ones((4, 4), np.uint8), anchor=(2, 2),
                      borderType=cv2.BORDER_CONSTANT, borderValue=0.0)


def _grid_lines(n, step):
    """Corner positions 0, step, 2 step, ..., n (the last cell may be thinner)."""
    return np.unique(np.r_[np.arange(0, n, step), n]).astype(np.int64)


def mesh_from_planes(labels, alpha, intrinsics, *, step=None, max_cells=MAX_CELLS,
                     occlusion_gap=OCCLUSION_GAP, sky="drop", sky_mask=None,
                     min_depth=0.0, max_depth=80.0, backdrop_depth=None,
                     edges=None, y=None, occlusion_y=OCCLUSION_Y,
                     occlusion_y_gap=OCCLUSION_Y_GAP, occluded_pairs=None, image=None,
                     edge_strong=EDGE_STRONG, edge_weak=EDGE_WEAK,
                     edge_gap_scale=EDGE_GAP_SCALE, flat_gap_scale=FLAT_GAP_SCALE):
    """Triangle mesh of a piecewise-planar depth model (see the module notes).

    Parameters
    ----------
    labels : ndarray of shape (h, w), int
        Superpixel per pixel, ``0..K-1``; -1 = no plane (sky).
    alpha : ndarray of shape (K, 3)
        Plane parameters in the camera frame, 1/metres
        (``range = 1 / (ray @ alpha)`` along unit rays).
    intrinsics : CameraIntrinsics
        Of the ``w`` x ``h`` label grid.
    step : int, optional
        Grid step in pixels; default :func:`grid_step` of ``max_cells``.
    max_cells : int, optional
        Cell budget for the default step.
    occlusion_gap : float, optional
        Largest relative depth gap at a vertex at which two superpixels are
        joined; ``inf`` turns the gap test off (with ``occlusion_y=0`` too,
        every neighbour is joined), 0 joins only exactly equal depths.
    sky : {"drop", "backdrop"}
        Leave sky / beyond-range cells out, or put them on a backdrop.
    sky_mask : ndarray of shape (h, w), bool, optional
        Pixels that are sky whatever their plane says.
    min_depth, max_depth : float, optional
        z-depths (metres) are clipped up to ``min_depth``; a cell with a
        corner beyond ``max_depth`` (or behind the camera) is sky.
    backdrop_depth : float, optional
        z of the backdrop, metres (default ``max_depth``).
    edges : array_like of shape (M, 2), int, optional
        Neighbouring superpixel pairs of the plane MRF
        (:attr:`~make3d.core.depth.DepthResult.edges`, or the ``edges``
        array of a plane file).
    y : array_like of shape (M,), float, optional
        The MRF's ``y_ij`` of ``edges``: the model's probability that the
        boundary is *not* an occlusion (or fold), in [0, 1].  Give both
        ``edges`` and ``y`` or neither.
    occlusion_y : float, optional
        A boundary whose ``y_ij`` is below this is an occlusion for the MRF:
        it is opened at every node where its relative gap exceeds
        ``occlusion_y_gap`` (default :data:`OCCLUSION_Y`; 0 turns the test
        off, 0.5 is the probability's decision boundary).  Pairs of cells whose superpixels are not in ``edges`` are
        judged by the gap alone.
    occlusion_y_gap : float, optional
        The smaller gap that opens an MRF occlusion (default
        :data:`OCCLUSION_Y_GAP`); 0 opens it wherever the depths differ.
    occluded_pairs : array_like of shape (P, 2), int, optional
        Superpixel pairs never to join, whatever their gap (occlusion
        boundaries known from elsewhere).
    image : ndarray of shape (H, W, 3), optional
        The photo (any resolution with the labels' field of view; float in
        [0, 1] or uint8).  Its edges (:func:`edge_contrast`) set the gap
        threshold per node: ``edge_gap_scale * occlusion_gap`` on a strong
        edge, ``flat_gap_scale * occlusion_gap`` where there is none, else
        ``occlusion_gap``.  None: ``occlusion_gap`` everywhere.
    edge_strong, edge_weak : float, optional
        Grey-level steps (fractions of the full range) at or above which a
        node is on a strong edge, and below which it has none (defaults
        :data:`EDGE_STRONG`, :data:`EDGE_WEAK`).
    edge_gap_scale, flat_gap_scale : float, optional
        The factors on ``occlusion_gap`` (defaults :data:`EDGE_GAP_SCALE`,
        :data:`FLAT_GAP_SCALE`); 1 and 1 turn the image test off.

    Returns
    -------
    SceneMesh
        ``stats`` counts the boundary nodes joined and open, of the open
        ones those opened by the MRF's ``y`` alone (``y_open_nodes``), and
        the nodes whose threshold the image's edges lowered (``edge_open_nodes``,
        open there but within ``occlusion_gap``) or raised
        (``flat_joined_nodes``, joined there though beyond it).

    Raises
    ------
    InvalidInputError
        For wrong shapes or values of the arguments.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import mesh_from_planes

    Two superpixels on one plane at z = 2 m share their boundary vertices:

    >>> k = CameraIntrinsics.from_fov(8, 6, 60.0)
    >>> lab = np.zeros((6, 8), np.int32); lab[:, 4:] = 1
    >>> m = mesh_from_planes(lab, [[0, 0, 0.5], [0, 0, 0.5]], k, step=2)
    >>> m.n_vertices, m.n_faces, float(m.vertices[:, 2].max())
    (20, 24, 2.0)

    Put the right one at 4 m: the boundary opens (4 more vertices, one per
    boundary node):

    >>> mesh_from_planes(lab, [[0, 0, 0.5], [0, 0, 0.25]], k, step=2).n_vertices
    24

    At 2 m and 2.1 m (a 5% gap) they are joined, unless the MRF says their
    boundary is an occlusion:

    >>> near = [[0, 0, 0.5], [0, 0, 1 / 2.1]]
    >>> mesh_from_planes(lab, near, k, step=2).n_vertices
    20
    >>> m = mesh_from_planes(lab, near, k, step=2, edges=[[0, 1]], y=[0.2])
    >>> m.n_vertices, m.stats["y_open_nodes"]
    (24, 4)
    """
    lab, alpha = _check_planes(labels, alpha, intrinsics)
    h, w = lab.shape
    sky_mask, bz = _check_sky(sky, sky_mask, (h, w), min_depth, max_depth, backdrop_depth)
    if not occlusion_gap >= 0:
        raise InvalidInputError(f"occlusion_gap must be >= 0, got {occlusion_gap}")
    if not occlusion_y_gap >= 0:
        raise InvalidInputError(f"occlusion_y_gap must be >= 0, got {occlusion_y_gap}")
    if not 0 <= occlusion_y <= 1:
        raise InvalidInputError(f"occlusion_y must be in [0, 1], got {occlusion_y}")
    if not (0 <= edge_gap_scale <= 1 <= flat_gap_scale and math.isfinite(flat_gap_scale)):
        raise InvalidInputError(f"need 0 <= edge_gap_scale <= 1 <= flat_gap_scale < inf, got "
                                f"{edge_gap_scale} and {flat_gap_scale}")
    if not 0 <= edge_weak <= edge_strong:
        raise InvalidInputError(f"need 0 <= edge_weak <= edge_strong, got {edge_weak} and "
                                f"{edge_strong}")
    ykey, yval = _edge_y(edges, y, len(alpha))
    if occluded_pairs is not None:
        occluded_pairs = _check_pairs(occluded_pairs, len(alpha))
    s = grid_step(h, w, max_cells) if step is None else \
        check_number(step, "step (pixels)", low=1, integer=True)
    K = len(alpha)
    k = intrinsics

    rows, cols = _grid_lines(h, s), _grid_lines(w, s)
    nr, nc = len(rows), len(cols)
    # pixel corner (row i, col j) is image point (j - 0.5, i - 0.5)
    xn = (cols - 0.5 - k.cx) / k.fx
    yn = (rows - 0.5 - k.cy) / k.fy
    mid_r = (rows[:-1] + rows[1:] - 1) // 2
    mid_c = (cols[:-1] + cols[1:] - 1) // 2
    cell_lab = lab[mid_r[:, None], mid_c[None, :]].ravel().astype(np.int64)
    nrc, ncc = nr - 1, nc - 1
    tl = (np.arange(nrc)[:, None] * nc + np.arange(ncc)[None, :]).ravel()
    corners = np.stack([tl, tl + 1, tl + nc + 1, tl + nc], axis=1)  # TL TR BR BL
    cr, cc = corners // nc, corners % nc

    if K:
        a = alpha[np.clip(cell_lab, 0, None)]
        denom = (a[:, 0:1] * xn[cc] + a[:, 1:2] * yn[cr] + a[:, 2:3])
        with np.errstate(divide="ignore", invalid="ignore"):
            z = 1.0 / denom
        ok = np.isfinite(z) & (z > 0) & (z <= max_depth)
    else:
        z = np.full(corners.shape, np.nan)
        ok = np.zeros(corners.shape, bool)
    is_sky = cell_lab < 0
    if sky_mask is not None:
        is_sky |= sky_mask[mid_r[:, None], mid_c[None, :]].ravel()
    scene = ~is_sky & ok.all(axis=1)
    z = np.maximum(z, min_depth)

    verts, uvs, faces, backdrop = [], [], [], []
    stats = {"cells": int(len(cell_lab)), "scene_cells": int(scene.sum()),
             "sky_cells": int((~scene).sum()), "joined_nodes": 0, "open_nodes": 0,
             "y_open_nodes": 0, "edge_open_nodes": 0, "flat_joined_nodes": 0}
    contrast = None
    if image is not None:
        contrast = edge_contrast(image, (h, w))[np.clip(rows, 0, h - 1)[:, None],
                                                np.clip(cols, 0, w - 1)[None, :]].ravel()
    uv_u = cols / w
    uv_v = 1.0 - rows / h

    if scene.any():
        sc = np.flatnonzero(scene)
        sl = cell_lab[sc]
        node = corners[sc]                                        # (S, 4)
        key = node * K + sl[:, None]
        ukey, first, cand = np.unique(key.ravel(), return_index=True, return_inverse=True)
        cand = cand.reshape(node.shape)
        cz = z[sc].ravel()[first]
        cnode = ukey // K
        clab = ukey % K
        # neighbouring scene cells with different superpixels: shared corners
        grid = np.full(nrc * ncc, -1, np.int64)
        grid[sc] = np.arange(len(sc))
        grid = grid.reshape(nrc, ncc)
        pa, pb = [], []
        # (slice of A, slice of B, [(corner of A, corner of B), ...])
        for da, db, shared in (
                ((slice(None), slice(None, -1)), (slice(None), slice(1, None)),
                 [(1, 0), (2, 3)]),                                 # right neighbour
                ((slice(None, -1), slice(None)), (slice(1, None), slice(None)),
                 [(3, 0), (2, 1)]),                                 # lower neighbour
                ((slice(None, -1), slice(None, -1)), (slice(1, None), slice(1, None)),
                 [(2, 0)]),                                         # lower right
                ((slice(None, -1), slice(1, None)), (slice(1, None), slice(None, -1)),
                 [(3, 1)])):                                        # lower left
            A = grid[da].ravel()
            B = grid[db].ravel()
            m = (A >= 0) & (B >= 0)
            A, B = A[m], B[m]
            m = sl[A] != sl[B]
            A, B = A[m], B[m]
            for ca, cb in shared:
                pa.append(cand[A, ca])
                pb.append(cand[B, cb])
        pa = np.concatenate(pa) if pa else np.zeros(0, np.int64)
        pb = np.concatenate(pb) if pb else np.zeros(0, np.int64)
        # each node pair appears once per cell pair sharing it: dedupe
        if len(pa):
            pair = np.unique(np.stack([np.minimum(pa, pb), np.maximum(pa, pb)], 1), axis=0)
            pa, pb = pair[:, 0], pair[:, 1]
        za, zb = cz[pa], cz[pb]
        gap = np.abs(za - zb) / np.minimum(za, zb)
        join = gap <= occlusion_gap
        by_gap = join
        if contrast is not None and len(pa) and math.isfinite(occlusion_gap):
            c = contrast[cnode[pa]]
            scale = np.where(c >= edge_strong, edge_gap_scale,
                             np.where(c < edge_weak, flat_gap_scale, 1.0))
            join = gap <= scale * occlusion_gap
            stats["edge_open_nodes"] = int((by_gap & ~join).sum())
        la, lb = clab[pa], clab[pb]
        pkey = np.minimum(la, lb) * K + np.maximum(la, lb)
        if occluded_pairs is not None and len(pa):
            op = occluded_pairs
            okey = np.minimum(op[:, 0], op[:, 1]) * K + np.maximum(op[:, 0], op[:, 1])
            join &= ~np.isin(pkey, okey)
        y_open = np.zeros(len(pa), bool)
        if len(ykey) and len(pa) and occlusion_y > 0:
            at = np.minimum(np.searchsorted(ykey, pkey), len(ykey) - 1)
            mrf_occluded = (ykey[at] == pkey) & (yval[at] < occlusion_y)
            y_open = join & mrf_occluded & (gap > occlusion_y_gap)
            join &= ~y_open
        stats["joined_nodes"] = int(join.sum())
        stats["open_nodes"] = int((~join).sum())
        stats["y_open_nodes"] = int(y_open.sum())
        stats["flat_joined_nodes"] = int((join & ~by_gap).sum())
        comp = _components(len(ukey), pa[join], pb[join])
        nv = int(comp.max()) + 1
        cnt = np.bincount(comp, minlength=nv)
        vz = np.bincount(comp, weights=cz, minlength=nv) / cnt
        vnode = np.zeros(nv, np.int64)
        vnode[comp] = cnode
        vr, vc = vnode // nc, vnode % nc
        verts.append(np.stack([xn[vc] * vz, yn[vr] * vz, vz], axis=1))
        uvs.append(np.stack([uv_u[vc], uv_v[vr]], axis=1))
        f = comp[cand]
        faces.append(_quads_to_triangles(f))
        backdrop.append(np.zeros(2 * len(f), bool))

    if sky == "backdrop" and (~scene).any():
        bc = np.flatnonzero(~scene)
        node = corners[bc]
        unode, inv = np.unique(node.ravel(), return_inverse=True)
        vr, vc = unode // nc, unode % nc
        offset = sum(len(v) for v in verts)
        verts.append(np.stack([xn[vc] * bz, yn[vr] * bz, np.full(len(unode), bz)], axis=1))
        uvs.append(np.stack([uv_u[vc], uv_v[vr]], axis=1))
        faces.append(_quads_to_triangles(inv.reshape(node.shape) + offset))
        backdrop.append(np.ones(2 * len(bc), bool))

    if not verts:
        return SceneMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 2)),
                         intrinsics, np.zeros(0, bool), s, stats)
    return SceneMesh(np.concatenate(verts), np.concatenate(faces).astype(np.int64),
                     np.concatenate(uvs), intrinsics, np.concatenate(backdrop), s, stats)


def _check_pairs(pairs, n_planes, name="occluded_pairs", shape="a (P, 2)"):
    """``pairs`` as a checked (N, 2) int64 array of superpixel indices < ``n_planes``
    (``shape`` names the expected shape in the error)."""
    p = np.asarray(pairs)
    if p.size == 0:
        return np.zeros((0, 2), np.int64)
    if p.ndim != 2 or p.shape[1] != 2 or not np.issubdtype(p.dtype, np.integer):
        raise InvalidInputError(f"{name} must be {shape} integer array of superpixel pairs, "
                                f"got {p.dtype} {p.shape}")
    if p.min() < 0 or p.max() >= n_planes:
        raise InvalidInputError(f"{name} name superpixels {int(p.min())}.."
                                f"{int(p.max())} but there are {n_planes} planes")
    return p.astype(np.int64)


def _edge_y(edges, y, n_planes):
    """Sorted pair keys ``min * K + max`` of the MRF's edges and their y (lowest per pair)."""
    if edges is None and y is None:
        return np.zeros(0, np.int64), np.zeros(0)
    if edges is None or y is None:
        raise InvalidInputError("give the MRF's edges and y together, or neither")
    e = np.asarray(edges)
    yv = np.asarray(y, dtype=np.float64)
    if e.size == 0 and yv.size == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    e = _check_pairs(e, n_planes, "edges", "an (M, 2)")
    if yv.shape != (len(e),):
        raise InvalidInputError(f"y must have one value per edge, shape ({len(e)},), got "
                                f"{yv.shape}")
    if not (np.isfinite(yv).all() and (yv >= 0).all() and (yv <= 1).all()):
        raise InvalidInputError("y must be probabilities in [0, 1]")
    key = np.minimum(e[:, 0], e[:, 1]) * n_planes + np.maximum(e[:, 0], e[:, 1])
    order = np.lexsort((yv, key))
    key, yv = key[order], yv[order]
    first = np.r_[True, key[1:] != key[:-1]]
    return key[first], yv[first]


def _quads_to_triangles(q):
    """(n, 4) corner indices TL TR BR BL -> (2n, 3) triangles, counter-clockwise from the camera.

    In the OpenCV frame (y down) the camera sees TL, BL, BR counter-clockwise.
    """
    tri = np.empty((2 * len(q), 3), np.int64)
    tri[0::2] = q[:, [0, 3, 2]]
    tri[1::2] = q[:, [0, 2, 1]]
    return tri


def _components(n, a, b):
    """Connected-component id (0..C-1, in order of first appearance) of n nodes joined by (a, b)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(a) == 0:
        return np.arange(n, dtype=np.int64)
    g = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n)).tocsr()
    _, comp = connected_components(g, directed=False)
    # renumber in order of first appearance so vertex order follows the grid
    _, first, inv = np.unique(comp, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))
    return order[inv].astype(np.int64)


def point_cloud_from_planes(labels, alpha, intrinsics, image, *, step=None,
                            max_points=400_000, sky="drop", sky_mask=None, min_depth=0.0,
                            max_depth=80.0, backdrop_depth=None):
    """Coloured 3D points at pixel centres of a piecewise-planar depth model.

    Parameters
    ----------
    labels, alpha, intrinsics
        As in :func:`mesh_from_planes`.
    image : ndarray of shape (H, W, 3)
        The photo (any resolution with the labels' field of view), float in
        [0, 1] or uint8.
    step : int, optional
        Take every ``step``-th pixel; default: all pixels if there are at
        most ``max_points``, else the smallest step that fits.
    sky, sky_mask, min_depth, max_depth, backdrop_depth
        As in :func:`mesh_from_planes`.

    Returns
    -------
    PointCloud

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import point_cloud_from_planes
    >>> k = CameraIntrinsics.from_fov(4, 3, 60.0)
    >>> pc = point_cloud_from_planes(np.zeros((3, 4), np.int32), [[0, 0, 0.5]], k,
    ...                              np.ones((3, 4, 3)))
    >>> pc.n_points, pc.points[:, 2].tolist()[:2], pc.colors[0].tolist()
    (12, [2.0, 2.0], [255, 255, 255])
    """
    lab, alpha = _check_planes(labels, alpha, intrinsics)
    h, w = lab.shape
    sky_mask, bz = _check_sky(sky, sky_mask, (h, w), min_depth, max_depth, backdrop_depth)
    s = grid_step(h, w, max_points) if step is None else \
        check_number(step, "step (pixels)", low=1, integer=True)
    k = intrinsics
    r = np.arange(s // 2, h, s)
    c = np.arange(s // 2, w, s)
    R, C = np.meshgrid(r, c, indexing="ij")
    R, C = R.ravel(), C.ravel()
    L = lab[R, C].astype(np.int64)
    x = (C - k.cx) / k.fx
    y = (R - k.cy) / k.fy
    if len(alpha):
        a = alpha[np.clip(L, 0, None)]
        with np.errstate(divide="ignore", invalid="ignore"):
            z = 1.0 / (a[:, 0] * x + a[:, 1] * y + a[:, 2])
        ok = np.isfinite(z) & (z > 0) & (z <= max_depth) & (L >= 0)
    else:
        z = np.full(len(L), np.nan)
        ok = np.zeros(len(L), bool)
    if sky_mask is not None:
        ok &= ~sky_mask[R, C]
    z = np.where(ok, np.maximum(z, min_depth), bz)
    keep = ok | (sky == "backdrop")
    pts = np.stack([x * z, y * z, z], axis=1)[keep]
    uv = np.stack([(C + 0.5) / w, 1.0 - (R + 0.5) / h], axis=1)[keep]
    return PointCloud(pts, sample_colors(image, uv), intrinsics, ~ok[keep], s)


def project_uv(vertices, intrinsics):
    """Texture coordinates of camera-frame points: where the photo's camera sees them.

    Parameters
    ----------
    vertices : ndarray of shape (N, 3)
        OpenCV camera frame, z > 0.
    intrinsics : CameraIntrinsics
        Of a ``w`` x ``h`` image covering the photo's field of view.

    Returns
    -------
    uv : ndarray of shape (N, 2), float64
        ``u = (col + 0.5) / w``, ``v = 1 - (row + 0.5) / h``.

    Examples
    --------
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import project_uv
    >>> k = CameraIntrinsics.from_fov(4, 2, 90.0)
    >>> project_uv([[0.0, 0.0, 1.0]], k).tolist()
    [[0.5, 0.5]]
    """
    v = np.asarray(vertices, dtype=np.float64)
    k = intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        col = k.fx * v[:, 0] / v[:, 2] + k.cx
        row = k.fy * v[:, 1] / v[:, 2] + k.cy
    return np.stack([(col + 0.5) / k.width, 1.0 - (row + 0.5) / k.height], axis=1)


def sample_colors(image, uv):
    """RGB of the photo at texture coordinates (bilinear).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        float in [0, 1], uint8 or uint16.
    uv : ndarray of shape (N, 2)
        As in :class:`SceneMesh` (v up).

    Returns
    -------
    ndarray of shape (N, 3), uint8

    Raises
    ------
    InvalidInputError
        If the image is not (H, W, 3), or is a float image with values
        outside [0, 1] (or NaN).
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InvalidInputError(f"image must be (H, W, 3) RGB, got {img.shape=}")
    if img.dtype != np.uint8:
        img = (np.clip(unit_float(img), 0, 1) * 255 + 0.5).astype(np.uint8)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    H, W = img.shape[:2]
    if len(uv) == 0:
        return np.zeros((0, 3), np.uint8)
    x = np.clip(uv[:, 0] * W - 0.5, 0, W - 1)
    y = np.clip((1.0 - uv[:, 1]) * H - 0.5, 0, H - 1)
    x0 = np.minimum(x.astype(np.int64), max(W - 2, 0))
    y0 = np.minimum(y.astype(np.int64), max(H - 2, 0))
    x1, y1 = np.minimum(x0 + 1, W - 1), np.minimum(y0 + 1, H - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return np.clip(top * (1 - fy) + bottom * fy + 0.5, 0, 255).astype(np.uint8)


def _fast_simplification():
    try:
        import fast_simplification
    except ImportError:
        return None
    return fast_simplification


def simplify_mesh(mesh, max_faces, *, max_fold=0.02, max_loss=0.02):
    """Quadric edge-collapse decimation to at most ``max_faces`` faces, UVs re-projected.

    Scene and backdrop are decimated separately, in proportion to their face
    counts, so they stay apart.  Decimation only collapses edges, so open
    (occlusion) boundaries stay open; vertices move, and their texture
    coordinates are recomputed by projection into the photo
    (:func:`project_uv`), which is exact for any point of the model.

    Seen from the photo's camera a mesh of a photo has no fold: every face is
    wound toward the camera.  Decimation to very few faces can fold it over
    (with 2 faces, one lying on top of the other, wound away, and half the
    photo left out); a result whose faces wound away (or edge-on) cover more
    than ``max_fold`` of its area in the photo is refused.  So is one that
    no longer covers the photo as the mesh did: at a few dozen faces,
    decimation eats in from the borders (10 faces kept two thirds of a
    photo), where a coarser grid keeps all of it.

    Parameters
    ----------
    mesh : SceneMesh
    max_faces : int
    max_fold : float, optional
        Largest share of the photo-space area (in the texture's ``uv``) of
        faces not wound toward the camera.
    max_loss : float, optional
        Largest share of the mesh's photo-space area that the result may
        leave uncovered (the area of its faces wound toward the camera
        against the mesh's).

    Returns
    -------
    SceneMesh
        With ``step = 0``.

    Raises
    ------
    DependencyNotInstalled
        If ``fast-simplification`` is not installed.
    InvalidInputError
        If ``max_faces`` is below 2, or decimation cannot reach it, or it
        folds the mesh over by more than ``max_fold``, or leaves more than
        ``max_loss`` of the photo uncovered.
    """
    fs = _fast_simplification()
    if fs is None:
        raise DependencyNotInstalled("quadric decimation needs fast-simplification; run: "
                                     "pip install fast-simplification (or use "
                                     "simplify='grid')")
    max_faces = check_number(max_faces, "max_faces", low=2, integer=True)
    if mesh.n_faces <= max_faces:
        return mesh
    verts, faces, back = [], [], []
    offset = 0
    for flag in (False, True):
        sel = mesh.backdrop == flag
        if not sel.any():
            continue
        f = mesh.faces[sel]
        used, inv = np.unique(f.ravel(), return_inverse=True)
        v = mesh.vertices[used]
        f = inv.reshape(-1, 3)
        target = max(1, int(max_faces * len(f) / mesh.n_faces))
        for _ in range(3):  # the library may stop a few faces above the target
            if len(f) <= target:
                break
            v, f = fs.simplify(v.astype(np.float64), f.astype(np.int64), target_count=target)
            v, f = _drop_unused(np.asarray(v, np.float64), np.asarray(f, np.int64))
        if len(f) > target:
            raise InvalidInputError(f"quadric decimation stopped at {len(f)} faces above the "
                                    f"budget of {target}; use simplify='grid'")
        verts.append(np.asarray(v, np.float64))
        faces.append(np.asarray(f, np.int64) + offset)
        back.append(np.full(len(f), flag))
        offset += len(v)
    V = np.concatenate(verts)
    F = np.concatenate(faces)
    uv = project_uv(V, mesh.intrinsics)
    area = _uv_area(uv[F])
    folded = ~(area > 0) | (V[F][:, :, 2] <= 0).any(axis=1)
    total = np.abs(area).sum()
    if not (total > 0) or np.abs(area[folded]).sum() > max_fold * total:
        raise InvalidInputError(f"quadric decimation to {max_faces} faces folds the mesh over "
                                f"({int(folded.sum())} of {len(F)} faces wound away from the "
                                f"camera); use simplify='grid' or more faces")
    before = np.abs(_uv_area(mesh.uv[mesh.faces])).sum()
    kept = area[~folded].sum() / before
    if kept < 1.0 - max_loss:
        raise InvalidInputError(f"quadric decimation to {max_faces} faces covers only "
                                f"{100 * kept:.0f} % of the photo the mesh covered; use "
                                f"simplify='grid' or more faces")
    stats = dict(mesh.stats, simplified_from=mesh.n_faces)
    return SceneMesh(V, F, uv, mesh.intrinsics, np.concatenate(back), 0, stats)


def _uv_area(t):
    """Signed areas of triangles ``t`` (F, 3, 2) in texture space (v up): > 0 when
    wound toward the camera."""
    return 0.5 * ((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                  - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))


def _drop_unused(v, f):
    """Vertices referenced by faces only, faces renumbered."""
    used, inv = np.unique(f.ravel(), return_inverse=True)
    return v[used], inv.reshape(f.shape).astype(np.int64)


def build_mesh(labels, alpha, intrinsics, *, max_faces=None, simplify="auto", **kwargs):
    """:func:`mesh_from_planes` with a face budget.

    Parameters
    ----------
    labels, alpha, intrinsics
        As in :func:`mesh_from_planes`.
    max_faces : int, optional
        At most this many faces, at least 2 (one quad).  The result is never
        folded over (:func:`simplify_mesh`); so few faces that the coarse
        grid sees only sky are refused, naming the budget needed.
    simplify : {"auto", "quadric", "grid"}
        How to meet ``max_faces``: quadric decimation of the default grid
        (:func:`simplify_mesh`, needs ``fast-simplification``), or a coarser
        grid; ``"auto"`` takes quadric decimation when it is installed and
        it succeeds (it cannot always go as low as a tiny budget, nor
        without folding the mesh over), else the grid.
    **kwargs
        Passed to :func:`mesh_from_planes` (``occlusion_gap``, the MRF's
        ``edges`` and ``y``, ``occlusion_y``, ...; ``step`` and ``max_cells``
        are not allowed with ``max_faces``).

    Returns
    -------
    SceneMesh

    Raises
    ------
    InvalidInputError
        If ``simplify`` or ``max_faces`` is bad (below 2, or so few faces
        that the grid sees only sky), a keyword is not one of
        :func:`mesh_from_planes`, ``step`` or ``max_cells`` comes with
        ``max_faces``, and as :func:`mesh_from_planes`.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import build_mesh
    >>> k = CameraIntrinsics.from_fov(64, 48, 60.0)
    >>> m = build_mesh(np.zeros((48, 64), np.int32), [[0, 0, 0.5]], k, max_faces=500,
    ...                simplify="grid")
    >>> m.n_faces <= 500
    True
    """
    if simplify not in ("auto", "quadric", "grid"):
        raise InvalidInputError(f"simplify must be 'auto', 'quadric' or 'grid', got "
                                f"{simplify!r}")
    kwargs = check_options(mesh_from_planes, kwargs, "keyword arguments",
                           exclude=("labels", "alpha", "intrinsics"))
    if max_faces is None:
        return mesh_from_planes(labels, alpha, intrinsics, **kwargs)
    max_faces = check_number(max_faces, "max_faces", low=2, integer=True)
    for key in ("step", "max_cells"):
        if kwargs.get(key) is not None:
            raise InvalidInputError(f"give either {key} or max_faces, not both")
        kwargs.pop(key, None)
    auto = simplify == "auto"
    if auto:
        simplify = "quadric" if _fast_simplification() is not None else "grid"
    if simplify == "quadric":
        m = mesh_from_planes(labels, alpha, intrinsics, **kwargs)
        try:
            out = simplify_mesh(m, max_faces)
        except InvalidInputError:
            if not auto:
                raise
            log.info("quadric decimation missed %d faces; using a coarser grid", max_faces)
        else:
            out.stats["simplify"] = "quadric"
            return out
    # a coarser grid: two faces per cell at most
    cells = max(1, max_faces // 2)
    m = mesh_from_planes(labels, alpha, intrinsics, max_cells=cells, **kwargs)
    m.stats["simplify"] = "grid"
    if (~m.backdrop).any():
        return m
    # every cell of so coarse a grid is sky (its centre pixel is): the first finer grid
    # that sees the scene says how many faces are needed
    while cells < MAX_CELLS:
        cells = min(2 * cells, MAX_CELLS)
        if (~mesh_from_planes(labels, alpha, intrinsics, max_cells=cells,
                              **kwargs).backdrop).any():
            n = m.stats["cells"]
            raise InvalidInputError(f"{max_faces} faces are too few for this model: a grid of "
                                    f"{n} cell{'s' if n != 1 else ''} sees only sky or no "
                                    f"plane there; allow at least {2 * cells} faces "
                                    f"(--max-faces)")
    return m  # no depth anywhere, at any resolution: the caller says so


# --------------------------------------------------------------------------- planes from depth

def planes_from_depth(labels, depth, intrinsics, *, min_pixels=3, robust=False):
    """Least-squares (or robust) plane of each superpixel through a depth map.

    Planes satisfy ``1 / z = (x, y, 1) @ alpha`` (inverse depth is linear in
    the image on a plane), so the fit is one 3 x 3 linear system per
    superpixel, solved for all at once.  With ``robust`` the fit minimises
    the sum of relative errors ``|1 - z_plane / z|`` instead (10 rounds of
    iteratively reweighted least squares): a superpixel that straddles a
    depth jump takes the plane of most of its pixels rather than a steep
    plane between the two sides; and one whose plane then leaves its own
    pixels' depths by more than 3 times (a sliver's wild tilt), or passes
    behind the camera, gets a fronto-parallel plane at its median depth.

    Parameters
    ----------
    labels : ndarray of shape (h, w), int
        Superpixels ``0..K-1`` (-1 = none).
    depth : ndarray of shape (H, W)
        z-depth in metres, NaN unknown; any resolution with the labels'
        field of view (it is resampled to the labels' grid, nearest).
    intrinsics : CameraIntrinsics
        Of the label grid.
    min_pixels : int
        Superpixels with fewer valid depths get label -1.
    robust : bool
        Fit by least relative absolute error (see above) instead of least
        squares.

    Returns
    -------
    labels : ndarray of shape (h, w), int32
        Input labels with unfit superpixels set to -1.
    alpha : ndarray of shape (K, 3), float64
        Planes (zeros for unfit superpixels).

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import planes_from_depth
    >>> k = CameraIntrinsics.from_fov(8, 6, 60.0)
    >>> lab, a = planes_from_depth(np.zeros((6, 8), np.int32), np.full((6, 8), 4.0), k)
    >>> np.round(a, 6).tolist()
    [[0.0, 0.0, 0.25]]
    """
    import cv2

    lab = np.asarray(labels)
    if lab.ndim != 2 or not np.issubdtype(lab.dtype, np.integer):
        raise InvalidInputError(f"labels must be an (h, w) integer array, got {lab.shape}")
    h, w = lab.shape
    check_size(intrinsics, (h, w))
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise InvalidInputError(f"depth must be (H, W), got {d.shape=}")
    if d.shape != (h, w):
        d = cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST)
    K = int(lab.max(initial=-1)) + 1
    k = intrinsics
    x = ((np.arange(w) - k.cx) / k.fx)[None, :].repeat(h, 0)
    y = ((np.arange(h) - k.cy) / k.fy)[:, None].repeat(w, 1)
    ok = (lab >= 0) & np.isfinite(d) & (d > 0)
    L, X, Y = lab[ok].astype(np.int64), x[ok], y[ok]
    t = 1.0 / d[ok].astype(np.float64)
    V = np.stack([X, Y, np.ones_like(X)], axis=1)
    n = np.bincount(L, minlength=K)
    good = n >= min_pixels

    def solve(wt):
        A = np.zeros((K, 3, 3))
        b = np.zeros((K, 3))
        for i in range(3):
            b[:, i] = np.bincount(L, weights=wt * V[:, i] * t, minlength=K)
            for j in range(i, 3):
                A[:, i, j] = A[:, j, i] = np.bincount(L, weights=wt * V[:, i] * V[:, j],
                                                      minlength=K)
        # a tiny ridge keeps superpixels on one image line solvable (their tilt is unknown)
        A[good] += 1e-9 * np.eye(3) * A[good][:, 2:3, 2:3]
        a = np.zeros((K, 3))
        if good.any():
            a[good] = np.linalg.solve(A[good], b[good][..., None])[..., 0]
        return a

    alpha = solve(np.ones_like(t))
    for _ in range(10 if robust else 0):
        # |1 - z_plane / z| = |t - V @ alpha| / t: weights of least squares that minimise it
        rel = np.abs(t - np.einsum("ij,ij->i", V, alpha[L])) / t
        alpha = solve(1.0 / (t * t * np.maximum(rel, 1e-3)))
    if robust and good.any():
        # a plane fitted to a sliver (a few pixels on one line) can tilt wildly: where it
        # leaves its own pixels' depths by more than 3 times, or passes behind the camera,
        # the superpixel gets a fronto-parallel plane at its median depth instead
        from make3d.core._arrays import grouped_median

        inv = np.einsum("ij,ij->i", V, alpha[L])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(inv > 0, t / inv, np.inf)          # z_plane / z
        worst = np.zeros(K)
        np.maximum.at(worst, L, np.maximum(ratio, 1.0 / np.maximum(ratio, 1e-12)))
        wild = good & (worst > 3.0)
        alpha[wild] = 0.0
        alpha[wild, 2] = 1.0 / grouped_median(1.0 / t, L, K)[wild]
    out = lab.astype(np.int32, copy=True)
    bad = np.zeros(K + 1, bool)
    bad[:K] = ~good
    out[bad[np.where(lab >= 0, lab, K)] & (lab >= 0)] = -1
    return out, alpha


# --------------------------------------------------------------------------- accuracy

def occlusion_edges(depth, *, jump=0.1, contrast=4.0):
    """Pixels beside a true depth discontinuity (an occlusion boundary).

    Between neighbouring pixels ``p``, ``q`` there is an occlusion when the
    relative depth jump ``|z_p - z_q| / min(z_p, z_q)`` exceeds ``jump`` and
    the step in inverse depth is more than ``contrast`` times the steps on
    either side of it: inverse depth is linear across a plane, so a surface
    seen at a grazing angle (large but steady steps) is not an occlusion.

    Parameters
    ----------
    depth : ndarray of shape (H, W)
        z-depth, metres, NaN unknown.
    jump, contrast : float

    Returns
    -------
    ndarray of shape (H, W), bool
        True on both sides of every occlusion edge.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.mesh import occlusion_edges
    >>> d = np.full((3, 6), 2.0); d[:, 3:] = 4.0
    >>> occlusion_edges(d)[0].tolist()
    [False, False, True, True, False, False]
    """
    z = np.asarray(depth, dtype=np.float64)
    if z.ndim != 2:
        raise InvalidInputError(f"depth must be (H, W), got {z.shape=}")
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / z
    out = np.zeros(z.shape, bool)
    for axis in (0, 1):
        zz = np.moveaxis(z, axis, -1)
        ii = np.moveaxis(inv, axis, -1)
        step = np.abs(np.diff(ii, axis=-1))                       # (..., n-1)
        before = np.pad(step[..., :-1], [(0, 0)] * (step.ndim - 1) + [(1, 0)])
        after = np.pad(step[..., 1:], [(0, 0)] * (step.ndim - 1) + [(0, 1)])
        side = np.fmax(np.nan_to_num(before), np.nan_to_num(after))
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.abs(np.diff(zz, axis=-1)) / np.fmin(zz[..., 1:], zz[..., :-1])
            edge = (rel > jump) & (step > contrast * side)
        o = np.moveaxis(out, axis, -1)
        o[..., :-1] |= edge
        o[..., 1:] |= edge
    return out


#: Barycentric sample points inside a triangle (vertices pulled 10% inward,
#: edge points, centre) for footprint tests.
_BARY = np.array([[0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8],
                  [0.45, 0.45, 0.1], [0.1, 0.45, 0.45], [0.45, 0.1, 0.45],
                  [1 / 3, 1 / 3, 1 / 3], [0.6, 0.2, 0.2], [0.2, 0.6, 0.2], [0.2, 0.2, 0.6]])


def spanning_faces(mesh, depth, *, jump=0.1, contrast=4.0):
    """Faces stretched across an occlusion boundary of the true scene ("rubber sheets").

    The footprint of a face is sampled at points inside it and at the four
    pixels around each of its vertices (a vertex at a pixel corner touches
    all four).  A face spans a true occlusion when its footprint touches
    pixels beside a true depth discontinuity (:func:`occlusion_edges`) with a
    true relative depth range ``r = (far - near) / near > jump`` over the
    footprint, and the face itself reaches across a good part of that range:
    the relative spread of its vertex depths is at least ``r / 4`` (a vertex
    shared by both sides at their mean depth gives ``r / 2`` on the near side
    and ``r / (2 + r)`` on the far side).  A face lying on one side of the
    boundary, whose footprint touches the other side only through the grid's
    resolution, has little spread and is not counted; neither are backdrop
    faces.  The test is scale-free, so a depth model with a wrong overall
    scale is judged the same.

    Parameters
    ----------
    mesh : SceneMesh
    depth : ndarray of shape (H, W)
        True z-depth, metres, NaN unknown, covering the mesh's field of view.
    jump, contrast : float
        As in :func:`occlusion_edges`.

    Returns
    -------
    ndarray of shape (M,), bool
    """
    z = np.asarray(depth, dtype=np.float64)
    if z.ndim != 2:
        raise InvalidInputError(f"depth must be (H, W), got {z.shape=}")
    H, W = z.shape
    edges = occlusion_edges(z, jump=jump, contrast=contrast)
    f = mesh.faces
    uv = mesh.uv[f]                                              # (M, 3, 2)
    s = np.einsum("kj,mjc->mkc", _BARY, uv)                      # (M, S, 2)
    col = s[..., 0] * W - 0.5
    row = (1.0 - s[..., 1]) * H - 0.5
    col_i, row_i = np.rint(col), np.rint(row)
    vc, vr = uv[..., 0] * W - 0.5, (1.0 - uv[..., 1]) * H - 0.5   # (M, 3)
    around = [(np.floor(vr + dr), np.floor(vc + dc)) for dr in (0, 1) for dc in (0, 1)]
    row_i = np.concatenate([row_i] + [a[0] for a in around], axis=1)
    col_i = np.concatenate([col_i] + [a[1] for a in around], axis=1)
    row_i = np.clip(row_i, 0, H - 1).astype(np.int64)
    col_i = np.clip(col_i, 0, W - 1).astype(np.int64)
    zt = z[row_i, col_i]
    fin = np.isfinite(zt) & (zt > 0)
    near = np.where(fin, zt, np.inf).min(axis=1)
    far = np.where(fin, zt, -np.inf).max(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r_true = (far - near) / near
        vz = mesh.vertices[f, 2]
        r_mesh = (vz.max(axis=1) - vz.min(axis=1)) / vz.min(axis=1)
    crosses = (edges[row_i, col_i] & fin).any(axis=1) & (r_true > jump)
    return crosses & (r_mesh >= 0.25 * r_true) & ~mesh.backdrop


def open_seams(mesh, depth, *, jump=0.1, contrast=4.0, tolerance=None):
    """Open boundaries of the mesh, and whether the true scene has an occlusion there.

    A *seam* is a mesh edge used by one face whose image segment is also
    the edge of another face (two sides of a boundary the mesh left open):
    the image border and the outline of dropped sky are not seams.  A seam is
    at a true occlusion when a pixel beside a true depth discontinuity
    (:func:`occlusion_edges`) lies within ``tolerance`` pixels of its ends or
    middle; the others are *cracks*, openings in a surface that is continuous
    in the true scene (the cost of opening boundaries, against the rubber
    sheets of :func:`spanning_faces`).

    Parameters
    ----------
    mesh : SceneMesh
    depth : ndarray of shape (H, W)
        True z-depth, metres, NaN unknown, covering the mesh's field of view.
    jump, contrast : float
        As in :func:`occlusion_edges`.
    tolerance : float, optional
        Pixels of the depth map; default the mesh's grid step in those pixels
        (at least 1), since seams lie on the vertex grid.

    Returns
    -------
    seams : ndarray of shape (S, 2), int64
        Vertex pairs, one edge per seam (of its two coinciding edges, the first).
    at_occlusion : ndarray of shape (S,), bool

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import mesh_from_planes, open_seams
    >>> k = CameraIntrinsics.from_fov(8, 6, 60.0)
    >>> lab = np.zeros((6, 8), np.int32); lab[:, 4:] = 1
    >>> z = np.full((6, 8), 2.0); z[:, 4:] = 4.0
    >>> m = mesh_from_planes(lab, [[0, 0, 0.5], [0, 0, 0.25]], k, step=2)
    >>> seams, at_occ = open_seams(m, z)
    >>> len(seams), bool(at_occ.all())
    (3, True)
    """
    z = np.asarray(depth, dtype=np.float64)
    if z.ndim != 2:
        raise InvalidInputError(f"depth must be (H, W), got {z.shape=}")
    H, W = z.shape
    f = mesh.faces
    if not len(f):
        return np.zeros((0, 2), np.int64), np.zeros(0, bool)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    ue, count = np.unique(e, axis=0, return_counts=True)
    border = ue[count == 1]
    # an edge's image segment, as integer keys of its two end points (UVs are exact
    # multiples of 1/w, 1/h: the vertices sit on pixel corners)
    ends = np.rint(mesh.uv[border] * [W, H]).astype(np.int64)            # (B, 2, 2)
    key = ends[..., 0] * (H + 1) + ends[..., 1]                          # (B, 2)
    key = np.sort(key, axis=1)
    _, first, inv, n_same = np.unique(key, axis=0, return_index=True, return_inverse=True,
                                      return_counts=True)
    inv = inv.ravel()
    seam = (n_same[inv] >= 2) & (np.arange(len(border)) == first[inv])
    seams = border[seam]
    if tolerance is None:
        step = mesh.step if mesh.step else 1
        tolerance = max(1.0, step * W / max(mesh.intrinsics.width, 1))
    r = int(math.ceil(tolerance))
    occ = occlusion_edges(z, jump=jump, contrast=contrast).astype(np.uint8)
    if r > 0:
        import cv2

        occ = cv2.dilate(occ, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    uv = mesh.uv[seams]                                                  # (S, 2, 2)
    pts = np.concatenate([uv, uv.mean(axis=1, keepdims=True)], axis=1)   # ends and middle
    at = np.zeros(len(seams), bool)
    # the four pixels around each point (points lie on pixel corners)
    for dr in (0, 1):
        for dc in (0, 1):
            col = np.clip(np.floor(pts[..., 0] * W - 0.5 + dc), 0, W - 1).astype(np.int64)
            row = np.clip(np.floor((1.0 - pts[..., 1]) * H - 0.5 + dr), 0, H - 1).astype(
                np.int64)
            at |= occ[row, col].astype(bool).any(axis=1)
    return seams.astype(np.int64), at


def sample_surface(mesh, n, *, rng=None, backdrop=False, weight="area"):
    """``n`` random points on the mesh's faces.

    Parameters
    ----------
    mesh : SceneMesh
    n : int
    rng : int or numpy.random.Generator, optional
    backdrop : bool
        Include backdrop faces.
    weight : {"area", "image"}
        Spread the points uniformly over the surface (far surfaces, large
        in metres, get most), or uniformly over the photo (by the faces'
        area in texture space), like the pixels of a depth map.

    Returns
    -------
    ndarray of shape (n, 3), float64
        Camera frame, metres (empty if the mesh has no faces to sample).
    """
    rng = np.random.default_rng(rng)
    f = mesh.faces if backdrop else mesh.faces[~mesh.backdrop]
    if not len(f) or n < 1:
        return np.zeros((0, 3))
    if weight not in ("area", "image"):
        raise InvalidInputError(f"weight must be 'area' or 'image', got {weight!r}")
    v = mesh.vertices[f]
    if weight == "area":
        area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    else:
        t = mesh.uv[f]
        e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    if not area.sum() > 0:
        return np.zeros((0, 3))
    idx = rng.choice(len(f), size=int(n), p=area / area.sum())
    a, b = rng.random((2, int(n)))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = v[idx]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def depth_points(depth, intrinsics, *, step=1):
    """3D points (camera frame) of the valid pixels of a z-depth map.

    Parameters
    ----------
    depth : ndarray of shape (H, W)
        Metres, NaN unknown.
    intrinsics : CameraIntrinsics
        Of the map (W x H).
    step : int
        Take every ``step``-th pixel in both directions.

    Returns
    -------
    ndarray of shape (N, 3), float64
    """
    z = np.asarray(depth, dtype=np.float64)
    H, W = z.shape
    check_size(intrinsics, (H, W), "depth")
    r, c = np.mgrid[0:H:step, 0:W:step]
    zz = z[r, c]
    ok = np.isfinite(zz) & (zz > 0)
    r, c, zz = r[ok], c[ok], zz[ok]
    k = intrinsics
    return np.stack([(c - k.cx) / k.fx * zz, (r - k.cy) / k.fy * zz, zz], axis=1)


class TrueSurface:
    """The surface of a true depth map, for point-to-surface distances.

    The surface is the point set of the valid pixels of ``depth``
    (:func:`depth_points`) with a normal at each (from its neighbours).  A
    point's distance is to the tangent plane of its nearest true point when
    it lies over that point's pixel footprint (point-to-plane: exact on
    planes, not limited by the pixel spacing), else -- beside occlusion
    edges or off the side of the surface -- to the point itself.

    Parameters
    ----------
    depth : ndarray of shape (H, W)
        True z-depth, metres, NaN unknown.
    intrinsics : CameraIntrinsics
        Of ``depth``.
    jump, contrast : float
        Occlusion edges (:func:`occlusion_edges`), where no normal is used.

    Raises
    ------
    InvalidInputError
        If the sizes disagree or no pixel is valid.
    """

    def __init__(self, depth, intrinsics, *, jump=0.1, contrast=4.0):
        from scipy.spatial import cKDTree

        z = np.asarray(depth, dtype=np.float64)
        if z.ndim != 2:
            raise InvalidInputError(f"depth must be (H, W), got {z.shape=}")
        H, W = z.shape
        check_size(intrinsics, (H, W), "depth")
        k = intrinsics
        r, c = np.mgrid[0:H, 0:W]
        ok = np.isfinite(z) & (z > 0)
        if not ok.any():
            raise InvalidInputError("the true depth map has no valid pixel")
        zz = np.where(ok, z, np.nan)
        P = np.stack([(c - k.cx) / k.fx * zz, (r - k.cy) / k.fy * zz, zz], axis=-1)
        du = np.gradient(P, axis=1) if W > 1 else np.zeros_like(P)
        dv = np.gradient(P, axis=0) if H > 1 else np.zeros_like(P)
        n = np.cross(du, dv)
        with np.errstate(invalid="ignore", divide="ignore"):
            n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        has_n = np.isfinite(n).all(axis=-1) & ~occlusion_edges(z, jump=jump, contrast=contrast)
        flat = np.flatnonzero(ok.ravel())
        self.points = P.reshape(-1, 3)[flat]
        self.normals = np.nan_to_num(n.reshape(-1, 3)[flat])
        self.has_normal = has_n.ravel()[flat]
        # pixel footprint on the surface (long on surfaces seen at a grazing angle)
        foot = np.fmax(np.linalg.norm(du, axis=-1), np.linalg.norm(dv, axis=-1))
        foot = np.where(np.isfinite(foot) & has_n, foot, zz / min(k.fx, k.fy))
        self.spacing = foot.ravel()[flat]
        self._tree = cKDTree(self.points)

    def distances(self, points):
        """Distances (metres) of ``points`` (N, 3), camera frame, to the surface.

        A k-d tree query costs more the farther the point is from the surface
        (about 0.1 ms at 2 m from a 640 x 480 map): a few thousand points
        give a median to about 2%.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not len(pts):
            return np.zeros(0)
        d_pp, i = self._tree.query(pts, workers=1)
        q = self.points[i]
        d_pl = np.abs(np.einsum("ij,ij->i", self.normals[i], pts - q))
        lateral = np.sqrt(np.maximum(d_pp ** 2 - d_pl ** 2, 0.0))
        use_plane = self.has_normal[i] & (lateral <= self.spacing[i])
        return np.where(use_plane, d_pl, d_pp)


def surface_distances(points, depth, intrinsics, *, jump=0.1, contrast=4.0):
    """Distance (metres) of each point to the surface of a true depth map (:class:`TrueSurface`).

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Camera frame, metres.
    depth : ndarray of shape (H, W)
        True z-depth, NaN unknown.
    intrinsics : CameraIntrinsics
        Of ``depth``.
    jump, contrast : float
        Occlusion edges (:func:`occlusion_edges`), where no normal is used.

    Returns
    -------
    ndarray of shape (N,), float64

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import surface_distances
    >>> k = CameraIntrinsics.from_fov(40, 30, 60.0)
    >>> surface_distances([[0.1, 0.05, 2.5], [0.0, 0.0, 2.0]], np.full((30, 40), 2.0), k)
    array([0.5, 0. ])
    """
    return TrueSurface(depth, intrinsics, jump=jump, contrast=contrast).distances(points)
