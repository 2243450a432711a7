"""Triangle meshes for the simulated worlds, with texture coordinates in metres.

pybullet's primitive shapes map a texture once over each face, so a 200 m
lawn would show one blurred blade of grass.  The meshes here carry their own
UVs, in units of ``tile`` metres, so textures repeat at their real scale; the
same triangles serve as an exact collision shape, so ray-casts and renders
see the same surface.

A :class:`Mesh` is plain arrays; :func:`add_body` puts one into a pybullet
client.

TinyRenderer does not clip: a triangle with a vertex behind the camera is
dropped whole.  Surfaces that pass beside or under the camera must therefore
be made of small triangles there: :func:`ground_disc` (rings that grow with
the distance from the camera's foot) and ``max_cell`` of :func:`box` exist
for that.
"""

from dataclasses import dataclass
import functools
import math

import numpy as np

from make3d.errors import InvalidInputError

__all__ = ["Mesh", "box", "quad_grid", "ground_disc", "fast_box", "slab", "transform", "lathe",
           "tube", "rod", "rods", "rotation", "quaternion", "pose_matrix", "convex_hull_2d", "cylinder", "cone", "ellipsoid", "merge", "add_body"]


@dataclass(frozen=True)
class Mesh:
    """Triangles with per-vertex UVs and normals, in the body's frame (metres).

    Attributes
    ----------
    vertices : ndarray of shape (N, 3), float64
    indices : ndarray of shape (M, 3), int64
        Counter-clockwise seen from outside.
    uvs : ndarray of shape (N, 2), float64
    normals : ndarray of shape (N, 3), float64
    """

    vertices: np.ndarray
    indices: np.ndarray
    uvs: np.ndarray
    normals: np.ndarray

    @property
    def n_triangles(self):
        """int: the number M of triangles."""
        return len(self.indices)

    @functools.cached_property
    def _lists(self):
        """The arrays as the Python lists pybullet takes (made once per mesh)."""
        return (self.vertices.tolist(), self.indices.ravel().tolist(), self.uvs.tolist(),
                self.normals.tolist())


def _mesh(v, f, uv, n):
    return Mesh(np.asarray(v, np.float64), np.asarray(f, np.int64).reshape(-1, 3),
                np.asarray(uv, np.float64), np.asarray(n, np.float64))


def merge(meshes):
    """One mesh holding all of ``meshes`` (same body, same texture).

    Parameters
    ----------
    meshes : sequence of Mesh

    Returns
    -------
    Mesh
    """
    offs = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return _mesh(np.vstack([m.vertices for m in meshes]),
                 np.vstack([m.indices + o for m, o in zip(meshes, offs)]),
                 np.vstack([m.uvs for m in meshes]), np.vstack([m.normals for m in meshes]))


@functools.lru_cache(maxsize=32)
def quad_grid(size_x, size_y, *, cells=(1, 1), tile=1.0, z=0.0):
    """A horizontal rectangle centred on the origin, facing +z, split into cells.

    Parameters
    ----------
    size_x, size_y : float
        Extent in metres.
    cells : (int, int)
        Subdivisions along x and y (keeps triangles small near the camera).
    tile : float
        Metres per texture repeat.
    z : float
        Height.

    Returns
    -------
    Mesh
        The same object for the same arguments (cached: treat it as read-only).

    Examples
    --------
    >>> quad_grid(10, 10, cells=(2, 2)).n_triangles
    8
    """
    nx, ny = cells
    xs = np.linspace(-size_x / 2, size_x / 2, nx + 1)
    ys = np.linspace(-size_y / 2, size_y / 2, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1)
    idx = np.arange(X.size).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    f = np.stack([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], 2).reshape(-1, 3)
    return _mesh(v, f, v[:, :2] / tile, np.tile([0.0, 0.0, 1.0], (len(v), 1)))


@functools.lru_cache(maxsize=32)
def ground_disc(radius, *, r0=0.05, growth=1.12, segments=64, tile=1.0, z=0.0):
    """A flat disc around the origin of rings that widen with the distance.

    Triangles near the centre (the camera's foot) are small, so TinyRenderer's
    lack of clipping costs nothing visible; far ones are large, so the disc
    stays cheap.  Facing +z.

    Parameters
    ----------
    radius : float
        Outer radius in metres.
    r0 : float
        Radius of the first ring.
    growth : float
        Ratio of successive ring radii (> 1).
    segments : int
        Triangles around.
    tile : float
        Metres per texture repeat.
    z : float

    Returns
    -------
    Mesh
        Cached per argument set (read-only).

    Examples
    --------
    >>> m = ground_disc(100.0)
    >>> bool(np.abs(m.vertices[:, :2]).max() <= 100.0)
    True
    """
    n = max(1, int(math.ceil(math.log(radius / r0) / math.log(growth))))
    radii = r0 * growth ** np.arange(n + 1)
    radii[-1] = radius
    t = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(t), np.sin(t)], 1)
    xy = np.vstack([[0.0, 0.0], (radii[:, None, None] * ring[None]).reshape(-1, 2)])
    v = np.c_[xy, np.full(len(xy), z)]
    k = np.arange(segments)
    k1 = (k + 1) % segments
    fan = np.stack([np.zeros(segments, int), 1 + k, 1 + k1], 1)
    a = 1 + np.arange(n)[:, None] * segments + k[None]       # ring i
    b = 1 + np.arange(n)[:, None] * segments + k1[None]
    c, d = a + segments, b + segments                        # ring i + 1
    quads = np.stack([np.stack([a, c, d], -1), np.stack([a, d, b], -1)], 2).reshape(-1, 3)
    return _mesh(v, np.vstack([fan, quads]), xy / tile, np.tile([0.0, 0.0, 1.0], (len(v), 1)))


def box(half_extents, *, tile=None, max_cell=None):
    """An axis-aligned box centred on the origin.

    Parameters
    ----------
    half_extents : (float, float, float)
    tile : float, optional
        Metres per texture repeat; None maps the texture once per face
        (facades: the texture holds the windows of one face).
    max_cell : float, optional
        Split faces into cells no larger than this (walls and floors the
        camera stands beside: see the module docstring).

    Returns
    -------
    Mesh
    """
    if max_cell is not None:
        return _box_cells(tuple(float(x) for x in half_extents), tile, float(max_cell))
    h = np.asarray(half_extents, np.float64)
    verts, faces, uvs, normals = [], [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u_ax, v_ax = [a for a in range(3) if a != axis]
            if axis == 2:
                u_ax, v_ax = 0, 1
            else:
                u_ax, v_ax = (1 - axis), 2  # horizontal axis, then up
            corners = []
            for cu, cv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis] = sign * h[axis]
                p[u_ax] = cu * h[u_ax]
                p[v_ax] = cv * h[v_ax]
                corners.append(p)
            corners = np.array(corners)
            # counter-clockwise seen from outside
            e1, e2 = corners[1] - corners[0], corners[2] - corners[0]
            if np.dot(np.cross(e1, e2), n) < 0:
                corners = corners[[0, 3, 2, 1]]
            if tile is None:
                uv = (corners[:, [u_ax, v_ax]] / (2 * h[[u_ax, v_ax]]) + 0.5)
            else:
                uv = corners[:, [u_ax, v_ax]] / tile
            # textures read right-way-up on the outside of vertical faces
            if axis != 2 and np.cross(n, [0, 0, 1])[u_ax] * 1.0 > 0:
                uv[:, 0] = uv[:, 0].max() + uv[:, 0].min() - uv[:, 0]
            base = len(verts) * 4
            verts.append(corners)
            uvs.append(uv)
            normals.append(np.tile(n, (4, 1)))
            faces.append([[base, base + 1, base + 2], [base, base + 2, base + 3]])
    return _mesh(np.vstack(verts), np.vstack(faces), np.vstack(uvs), np.vstack(normals))


def _box_cells(h, tile, max_cell):
    """A box whose faces are grids of cells of at most ``max_cell`` metres."""
    parts = []
    full = np.asarray(h) * 2
    for axis in range(3):
        ua, va = (0, 1) if axis == 2 else (1 - axis, 2)
        nu = max(1, int(math.ceil(full[ua] / max_cell)))
        nv = max(1, int(math.ceil(full[va] / max_cell)))
        g = quad_grid(full[ua], full[va], cells=(nu, nv), tile=1.0)
        for sign in (-1.0, 1.0):
            v = np.zeros((len(g.vertices), 3))
            v[:, ua], v[:, va], v[:, axis] = g.vertices[:, 0], g.vertices[:, 1], sign * h[axis]
            nrm = np.zeros(3)
            nrm[axis] = sign
            f = g.indices
            e1, e2 = v[f[0, 1]] - v[f[0, 0]], v[f[0, 2]] - v[f[0, 0]]
            if np.dot(np.cross(e1, e2), nrm) < 0:
                f = f[:, [0, 2, 1]]
            if tile is None:
                uv = np.stack([(v[:, ua] + h[ua]) / full[ua], (v[:, va] + h[va]) / full[va]], 1)
            else:
                uv = np.stack([v[:, ua], v[:, va]], 1) / tile
            parts.append(_mesh(v, f, uv, np.tile(nrm, (len(v), 1))))
    return merge(parts)


def cylinder(radius, height, *, segments=12, tile=1.0, caps=True, top_radius=None):
    """A vertical cylinder (or truncated cone) standing on the origin.

    Parameters
    ----------
    radius, height : float
        Metres; ``height`` > 0.
    segments : int
        Divisions around the axis.
    tile : float
        Metres per texture repeat.
    caps : bool
        Close the ends.
    top_radius : float, optional
        Radius at the top (default ``radius``; 0 gives a cone).

    Returns
    -------
    Mesh
    """
    top = radius if top_radius is None else top_radius
    t = np.linspace(0, 2 * np.pi, segments + 1)
    ct, st = np.cos(t), np.sin(t)
    bottom_ring = np.stack([radius * ct, radius * st, np.zeros_like(t)], 1)
    top_ring = np.stack([top * ct, top * st, np.full_like(t, height)], 1)
    v = np.vstack([bottom_ring, top_ring])
    slope = (radius - top) / height
    n = np.stack([ct, st, np.full_like(t, slope)], 1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    arc = t * max(radius, top, 1e-3)
    uv = np.vstack([np.stack([arc, np.zeros_like(t)], 1), np.stack([arc, np.full_like(t, height)], 1)]) / tile
    k = np.arange(segments)
    m = segments + 1
    f = np.vstack([np.stack([k, k + 1, k + 1 + m], 1), np.stack([k, k + 1 + m, k + m], 1)])
    parts = [_mesh(v, f, uv, np.vstack([n, n]))]
    if caps:
        for z, r, sign in ((0.0, radius, -1.0), (height, top, 1.0)):
            if r <= 0:
                continue
            ring = np.stack([r * ct[:-1], r * st[:-1], np.full(segments, z)], 1)
            cv = np.vstack([[0.0, 0.0, z], ring])
            cf = np.stack([np.zeros(segments, int), 1 + k, 1 + (k + 1) % segments], 1)
            if sign < 0:
                cf = cf[:, [0, 2, 1]]
            parts.append(_mesh(cv, cf, cv[:, :2] / tile, np.tile([0, 0, sign], (len(cv), 1))))
    return merge(parts)


def cone(radius, height, *, segments=12, tile=1.0):
    """A vertical cone standing on the origin (a conifer's crown).

    Parameters
    ----------
    radius, height : float
        Base radius and height, metres (``height`` > 0).
    segments : int
        Divisions around the axis.
    tile : float
        Metres per texture repeat.

    Returns
    -------
    Mesh
    """
    return cylinder(radius, height, segments=segments, tile=tile, caps=True, top_radius=0.0)


def ellipsoid(radii, *, rings=8, segments=12, tile=1.0):
    """An ellipsoid centred on the origin (a tree crown, a bush).

    Parameters
    ----------
    radii : (float, float, float)
        Semi-axes along x, y and z, metres.
    rings, segments : int
        Latitude and longitude divisions.
    tile : float
        Metres per texture repeat.

    Returns
    -------
    Mesh
    """
    a = np.asarray(radii, np.float64)
    th = np.linspace(0, np.pi, rings + 1)
    ph = np.linspace(0, 2 * np.pi, segments + 1)
    TH, PH = np.meshgrid(th, ph, indexing="ij")
    unit = np.stack([np.sin(TH) * np.cos(PH), np.sin(TH) * np.sin(PH), np.cos(TH)], -1).reshape(-1, 3)
    v = unit * a
    n = unit / a
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    uv = np.stack([PH.ravel() * a[:2].mean(), TH.ravel() * a[2]], 1) / tile
    idx = np.arange(len(v)).reshape(rings + 1, segments + 1)
    p00, p01, p10, p11 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    f = np.stack([np.stack([p00, p10, p11], -1), np.stack([p00, p11, p01], -1)], 2).reshape(-1, 3)
    return _mesh(v, f, uv, n)


# ---------------------------------------------------------------------- parts and poses
def rotation(axis, angle):
    """A (3, 3) rotation of ``angle`` radians about ``axis`` ("x", "y", "z" or a vector).

    Parameters
    ----------
    axis : {"x", "y", "z"} or array_like of shape (3,)
        Rotation axis; a vector is normalised (it must not be zero).
    angle : float
        Radians, counter-clockwise looking down the axis (right-hand rule).

    Returns
    -------
    ndarray of shape (3, 3), float64
        Entries below 1e-15 in magnitude are set to exactly 0.

    Raises
    ------
    KeyError
        If ``axis`` is a string other than "x", "y" or "z".

    Examples
    --------
    >>> rotation("z", math.pi / 2) @ [1.0, 0.0, 0.0]
    array([0., 1., 0.])
    """
    if isinstance(axis, str):
        axis = {"x": (1.0, 0, 0), "y": (0, 1.0, 0), "z": (0, 0, 1.0)}[axis]
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
    return np.where(np.abs(R) < 1e-15, 0.0, R)


def quaternion(R):
    """The unit quaternion ``(x, y, z, w)`` of a (3, 3) rotation matrix (pybullet's order).

    Parameters
    ----------
    R : array_like of shape (3, 3)
        A rotation matrix (not checked).

    Returns
    -------
    list of float
        ``[x, y, z, w]``, normalised, as pybullet's ``orientation`` takes it.

    Examples
    --------
    >>> [round(q, 6) for q in quaternion(np.eye(3))]
    [0.0, 0.0, 0.0, 1.0]
    """
    R = np.asarray(R, np.float64)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-12))
        q = [0.0] * 4
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
        q[3] = (R[k, j] - R[j, k]) / s
    q = np.asarray(q)
    return (q / np.linalg.norm(q)).tolist()


def pose_matrix(R=None, t=(0.0, 0.0, 0.0)):
    """The rigid (4, 4) transform of rotation ``R`` and translation ``t``.

    Parameters
    ----------
    R : array_like of shape (3, 3), optional
        Rotation; None: the identity.
    t : array_like of shape (3,), optional
        Translation, metres.

    Returns
    -------
    ndarray of shape (4, 4), float64
        ``[[R, t], [0, 0, 0, 1]]``.

    Examples
    --------
    >>> from make3d.sim.shapes import pose_matrix
    >>> pose_matrix(t=(1.0, 2.0, 3.0))[:3, 3].tolist()
    [1.0, 2.0, 3.0]
    """
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return T


@functools.lru_cache(maxsize=1)
def _unit_box():
    m = box((1.0, 1.0, 1.0), tile=1.0)
    axis = np.argmax(np.abs(m.normals), 1)
    # the texture axes of each face, as in shapes.box: (x, y) on top and bottom, else
    # (the other horizontal axis, z)
    ax = np.stack([np.where(axis == 2, 0, 1 - np.minimum(axis, 1)), np.where(axis == 2, 1, 2)], 1)
    sign = np.rint(m.uvs / np.take_along_axis(m.vertices, ax, 1))  # +-1: mirrored faces
    return m, ax, sign


def fast_box(half_extents, *, tile=1.0, centre=(0.0, 0.0, 0.0)):
    """:func:`box` with metric UVs, scaled from a cached unit box (fast).

    Parameters
    ----------
    half_extents : (float, float, float)
    tile : float
        Metres per texture repeat.
    centre : (float, float, float)
        Where the box's centre goes.  The UVs are those of the moved
        vertices, so boxes side by side continue one another's texture.

    Returns
    -------
    Mesh

    Examples
    --------
    >>> a, b = fast_box((0.3, 0.2, 0.1), tile=0.5), box((0.3, 0.2, 0.1), tile=0.5)
    >>> bool(np.allclose(a.vertices, b.vertices) and np.allclose(a.uvs, b.uvs))
    True
    """
    m, ax, sign = _unit_box()
    v = m.vertices * np.asarray(half_extents, np.float64) + np.asarray(centre, np.float64)
    return Mesh(v, m.indices, sign * np.take_along_axis(v, ax, 1) / tile, m.normals)


def slab(half_extents, *, tile=1.0, centre=(0.0, 0.0, 0.0), cell=0.5):
    """A box whose faces are split into cells of at most ``cell`` metres (walls, floors).

    TinyRenderer maps textures affinely within a triangle, so a large face
    seen at a slant shows its texture kinked along the diagonal; small
    triangles keep the error below a pixel or so.  UVs are metric and
    continuous as in :func:`fast_box`, which this equals for boxes no larger
    than ``cell``.

    Parameters
    ----------
    half_extents : (float, float, float)
    tile : float
        Metres per texture repeat.
    centre : (float, float, float)
    cell : float
        Largest cell edge in metres.

    Returns
    -------
    Mesh

    Examples
    --------
    >>> slab((2.0, 0.05, 1.0), cell=0.5).n_triangles  # 2 x (8x4 + 1x4 + 8x1) cells, 2 each
    176
    """
    h = np.asarray(half_extents, np.float64)
    if (2 * h <= cell + 1e-9).all():
        return fast_box(h, tile=tile, centre=centre)
    m, ax, sign = _unit_box()
    c = np.asarray(centre, np.float64)
    verts, faces, uvs, normals = [], [], [], []
    base = 0
    for k in range(6):
        q = m.vertices[4 * k:4 * k + 4] * h + c
        eu, ev = q[1] - q[0], q[3] - q[0]
        nu = max(1, int(math.ceil(np.linalg.norm(eu) / cell - 1e-9)))
        nv = max(1, int(math.ceil(np.linalg.norm(ev) / cell - 1e-9)))
        S, T = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
        P = q[0] + S.reshape(-1, 1) * eu + T.reshape(-1, 1) * ev
        idx = np.arange(P.shape[0]).reshape(nu + 1, nv + 1) + base
        a, b, cc, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
        faces.append(np.stack([np.stack([a, b, cc], -1), np.stack([a, cc, d], -1)], 2).reshape(-1, 3))
        verts.append(P)
        uvs.append(sign[4 * k] * P[:, ax[4 * k]] / tile)
        normals.append(np.tile(m.normals[4 * k], (len(P), 1)))
        base += len(P)
    return Mesh(np.vstack(verts), np.vstack(faces).astype(np.int64), np.vstack(uvs),
                       np.vstack(normals))


def transform(mesh, matrix):
    """``mesh`` moved by a rigid (4, 4) ``matrix`` (vertices and normals).

    Parameters
    ----------
    mesh : make3d.sim.Mesh
    matrix : array_like of shape (4, 4)

    Returns
    -------
    Mesh
    """
    T = np.asarray(matrix, np.float64)
    R, t = T[:3, :3], T[:3, 3]
    return Mesh(mesh.vertices @ R.T + t, mesh.indices.copy(), mesh.uvs.copy(),
                       mesh.normals @ R.T)


def _apply(T, points):
    P = np.atleast_2d(np.asarray(points, np.float64))
    return P @ T[:3, :3].T + T[:3, 3]


def lathe(profile_r, profile_z, segments=16, *, tile=0.1, smooth_deg=50.0):
    """A surface of revolution about the z axis (bowls, plates, glasses, mugs).

    Parameters
    ----------
    profile_r, profile_z : array_like of shape (P,)
        The profile polyline in the (r, z) half-plane, metres.  Traverse it
        so that the solid lies to its left (e.g. out along the bottom, up
        the outside, down the inside back to the axis): the outward normal
        of a segment ``(dr, dz)`` is ``(dz, -dr)``.  A closed solid starts
        and ends on the axis (``r = 0``).
    segments : int
        Divisions around the axis.
    tile : float
        Metres per texture repeat.
    smooth_deg : float
        Adjacent profile segments meeting at less than this angle share a
        smooth normal; sharper corners stay creased.

    Returns
    -------
    Mesh

    Raises
    ------
    InvalidInputError
        If the profiles are not 1-d of one length >= 2, a radius is negative,
        or no segment of the profile has a positive length.

    Examples
    --------
    >>> cup = lathe([0, 0.04, 0.04, 0.035, 0.035, 0], [0, 0, 0.1, 0.1, 0.005, 0.005], 8)
    >>> cup.n_triangles
    80
    """
    r = np.asarray(profile_r, np.float64)
    z = np.asarray(profile_z, np.float64)
    if r.shape != z.shape or r.ndim != 1 or len(r) < 2 or (r < 0).any():
        raise InvalidInputError(f"lathe needs two equal 1-d profiles of >= 2 radii >= 0, got "
                                f"{r.shape} and {z.shape}")
    d = np.diff(np.stack([r, z], 1), axis=0)
    length = np.linalg.norm(d, axis=1)
    keep = length > 1e-12
    if not keep.any():
        raise InvalidInputError("lathe profile has no segment of positive length")
    starts, d, length = np.stack([r, z], 1)[:-1][keep], d[keep], length[keep]
    ends = starts + d
    n = np.stack([d[:, 1], -d[:, 0]], 1) / length[:, None]  # (S, 2) outward (nr, nz)
    S = len(d)
    cos_smooth = math.cos(math.radians(smooth_deg))
    n_start, n_end = n.copy(), n.copy()
    if S > 1:
        dots = np.sum(n[1:] * n[:-1], 1)
        joint = dots > cos_smooth
        avg = n[1:] + n[:-1]
        avg /= np.maximum(np.linalg.norm(avg, axis=1, keepdims=True), 1e-12)
        n_start[1:][joint] = avg[joint]
        n_end[:-1][joint] = avg[joint]
    arc = np.concatenate([[0.0], np.cumsum(length)])
    t = np.linspace(0.0, 2 * np.pi, segments + 1)
    ct, st = np.cos(t), np.sin(t)
    rmax = max(float(r.max()), 1e-3)

    def ring(pts, nrm, v):  # (S, 2) -> (S, M, 3) positions, normals, uvs
        pos = np.stack([pts[:, :1] * ct, pts[:, :1] * st, np.repeat(pts[:, 1:], len(t), 1)], -1)
        nn = np.stack([nrm[:, :1] * ct, nrm[:, :1] * st, np.repeat(nrm[:, 1:], len(t), 1)], -1)
        uv = np.stack([np.broadcast_to(t * rmax, pos.shape[:2]),
                       np.broadcast_to(v[:, None], pos.shape[:2])], -1) / tile
        return pos, nn, uv

    pa, na, ua = ring(starts, n_start, arc[:-1])
    pb, nb, ub = ring(ends, n_end, arc[1:])
    M = segments + 1
    V = np.concatenate([pa, pb], 1).reshape(-1, 3)  # per segment: ring A then ring B
    N = np.concatenate([na, nb], 1).reshape(-1, 3)
    UV = np.concatenate([ua, ub], 1).reshape(-1, 2)
    base = (np.arange(S) * 2 * M)[:, None]
    k = np.arange(segments)[None, :]
    a0, a1, b0, b1 = base + k, base + k + 1, base + M + k, base + M + k + 1
    f = np.concatenate([np.stack([a0, a1, b0], -1), np.stack([a1, b1, b0], -1)], 1).reshape(-1, 3)
    return Mesh(V, f.astype(np.int64), UV, N)


def tube(path, radius, segments=8, *, tile=0.05):
    """A tube of constant radius along a planar polyline (a mug's handle); open ends.

    Parameters
    ----------
    path : array_like of shape (N, 3)
        Centre line, metres; N >= 2, all points in one plane.
    radius : float
    segments : int
        Divisions around the tube.
    tile : float
        Metres per texture repeat.

    Returns
    -------
    Mesh

    Raises
    ------
    InvalidInputError
        If ``path`` is not (N, 3) with N >= 2.

    Examples
    --------
    >>> tube([[0, 0, 0], [0.1, 0, 0], [0.1, 0, 0.1]], 0.01, 6).n_triangles
    24
    """
    P = np.asarray(path, np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
        raise InvalidInputError(f"tube path must be (N >= 2, 3), got {P.shape}")
    T = np.gradient(P, axis=0)
    T /= np.maximum(np.linalg.norm(T, axis=1, keepdims=True), 1e-12)
    centred = P - P.mean(0)
    _, sv, vt = np.linalg.svd(np.vstack([centred, T]), full_matrices=True)
    ref = vt[-1]  # the normal of the path's plane
    U = np.cross(T, ref)
    U /= np.maximum(np.linalg.norm(U, axis=1, keepdims=True), 1e-12)
    W = np.cross(T, U)
    a = np.linspace(0, 2 * np.pi, segments + 1)
    off = np.cos(a)[None, :, None] * U[:, None, :] + np.sin(a)[None, :, None] * W[:, None, :]
    V = (P[:, None, :] + radius * off).reshape(-1, 3)
    Nrm = off.reshape(-1, 3)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    UV = np.stack(np.broadcast_arrays(s[:, None], (a * radius)[None, :]), -1).reshape(-1, 2) / tile
    M = segments + 1
    i = np.arange(len(P) - 1)[:, None] * M
    k = np.arange(segments)[None, :]
    p00, p01, p10, p11 = i + k, i + k + 1, i + M + k, i + M + k + 1
    # counter-clockwise seen from outside
    f = np.concatenate([np.stack([p00, p01, p10], -1), np.stack([p01, p11, p10], -1)], 1)
    return Mesh(V, f.reshape(-1, 3).astype(np.int64), UV, Nrm)


def rod(p0, p1, radius, segments=6, *, caps=False):
    """A thin cylinder from ``p0`` to ``p1`` (wires, tines, legs).

    Parameters
    ----------
    p0, p1 : array_like of shape (3,)
        Ends of the rod, metres.
    radius : float
        Metres.
    segments : int
        Divisions around the rod.
    caps : bool
        Close the ends.

    Returns
    -------
    Mesh

    Raises
    ------
    InvalidInputError
        If ``p0`` equals ``p1``.
    """
    p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    axis = p1 - p0
    L = float(np.linalg.norm(axis))
    if not L > 0:
        raise InvalidInputError(f"rod needs p0 != p1, got {p0.tolist()}")
    m = cylinder(radius, L, segments=segments, tile=0.05, caps=caps)
    return transform(m, pose_matrix(_frame_z(axis / L), p0))


def rods(p0, p1, radius, segments=6, *, max_len=0.06, tile=0.05):
    """Many thin open cylinders in one mesh (wire racks), each cut into short pieces.

    TinyRenderer rasterises a triangle by scanning its bounding box, so a
    long thin wire seen across the image costs as much as a large face;
    cutting it into pieces of at most ``max_len`` keeps the cost to the
    pixels the wire covers.

    Parameters
    ----------
    p0, p1 : array_like of shape (R, 3)
        Ends of each rod, metres.
    radius : float
    segments : int
        Divisions around each rod.
    max_len : float
        Longest piece (metres); all rods get the piece count of the longest.
    tile : float
        Metres per texture repeat.

    Returns
    -------
    Mesh

    Raises
    ------
    InvalidInputError
        If the ends are not (R, 3) arrays of one shape, or a rod has
        ``p0 == p1``.

    Examples
    --------
    >>> rods([[0, 0, 0], [0, 1, 0]], [[0.1, 0, 0], [0.1, 1, 0]], 0.002, 4, max_len=0.05).n_triangles
    32
    """
    A = np.atleast_2d(np.asarray(p0, np.float64))
    B = np.atleast_2d(np.asarray(p1, np.float64))
    axis = B - A
    L = np.linalg.norm(axis, axis=1)
    if A.shape != B.shape or A.shape[1] != 3 or not (L > 0).all():
        raise InvalidInputError(f"rods need (R, 3) ends with p0 != p1, got {A.shape}, {B.shape}")
    z = axis / L[:, None]
    helper = np.where((np.abs(z[:, 0]) < 0.9)[:, None], [[1.0, 0, 0]], [[0, 1.0, 0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    n = max(1, int(math.ceil(L.max() / max_len)))
    t = np.linspace(0.0, 1.0, n + 1)
    a = np.linspace(0.0, 2 * np.pi, segments + 1)
    ring = np.cos(a)[None, :, None] * x[:, None, :] + np.sin(a)[None, :, None] * y[:, None, :]
    # (R, n+1, segments+1, 3)
    V = A[:, None, None, :] + t[None, :, None, None] * axis[:, None, None, :] \
        + radius * ring[:, None, :, :]
    N = np.broadcast_to(ring[:, None, :, :], V.shape)
    U = np.broadcast_to((t[None, :, None] * L[:, None, None]), V.shape[:3])
    W = np.broadcast_to((a * radius)[None, None, :], V.shape[:3])
    M = segments + 1
    i = np.arange(n)[:, None] * M
    k = np.arange(segments)[None, :]
    # ring i along the rod, counter-clockwise about +z: (i, k) (i, k+1) (i+1, k+1) faces out
    q00, q01, q10, q11 = i + k, i + k + 1, i + M + k, i + M + k + 1
    f = np.concatenate([np.stack([q00, q01, q11], -1), np.stack([q00, q11, q10], -1)], 1)
    f = f.reshape(1, -1, 3) + (np.arange(len(A)) * (n + 1) * M)[:, None, None]
    return Mesh(V.reshape(-1, 3), f.reshape(-1, 3).astype(np.int64),
                       np.stack([U, W], -1).reshape(-1, 2) / tile, N.reshape(-1, 3).copy())


def _frame_z(zdir):
    """A rotation whose third column is ``zdir`` (unit)."""
    z = np.asarray(zdir, np.float64)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], 1)


def convex_hull_2d(points):
    """Convex hull of 2-D points, counter-clockwise in (col, row) (monotone chain).

    Parameters
    ----------
    points : array_like of shape (N, 2)

    Returns
    -------
    ndarray of shape (M, 2)

    Examples
    --------
    >>> convex_hull_2d([[0, 0], [2, 0], [1, 1], [2, 2], [0, 2]]).tolist()
    [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
    """
    P = np.unique(np.asarray(points, np.float64).reshape(-1, 2), axis=0)
    if len(P) < 3:
        return P

    def half(pts):
        out = []
        for q in pts:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(P), half(P[::-1])
    return np.array(lower[:-1] + upper[:-1])


def add_body(client, mesh, *, position=(0, 0, 0), orientation=(0, 0, 0, 1), rgba=(1, 1, 1, 1),
             texture=None, collision=False, mass=0.0):
    """Put a mesh into a pybullet client as one body.

    Parameters
    ----------
    client : int
        pybullet ``physicsClientId``.
    mesh : Mesh
    position : (3,) float
    orientation : (4,) float
        Quaternion (x, y, z, w).
    rgba : (4,) float
        Colour (multiplies the texture).
    texture : int, optional
        A pybullet texture id (see :class:`make3d.sim.textures.TextureBank`).
    collision : bool
        Also give the body a collision shape: the same triangles (static
        bodies) or their convex hull (``mass > 0``).
    mass : float

    Returns
    -------
    int
        The body id.
    """
    from make3d.sim.camera import import_pybullet

    p = import_pybullet()
    verts, idx, uvs, normals = mesh._lists
    vs = p.createVisualShape(p.GEOM_MESH, vertices=verts, indices=idx, uvs=uvs,
                             normals=normals, rgbaColor=list(rgba),
                             physicsClientId=client)
    cs = -1
    if collision:
        kw = {"indices": idx, "flags": p.GEOM_FORCE_CONCAVE_TRIMESH} if mass == 0 else {}
        cs = p.createCollisionShape(p.GEOM_MESH, vertices=verts, physicsClientId=client, **kw)
    body = p.createMultiBody(mass, cs, vs, basePosition=list(position),
                             baseOrientation=list(orientation), physicsClientId=client)
    if texture is not None:
        p.changeVisualShape(body, -1, textureUniqueId=int(texture), physicsClientId=client)
    return body
