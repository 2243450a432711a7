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

__all__ = ["Mesh", "box", "quad_grid", "ground_disc", "cylinder", "cone", "ellipsoid", "merge", "add_body"]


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
    segments : int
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
