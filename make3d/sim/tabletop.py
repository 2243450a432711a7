"""``tabletop`` and ``dishwasher``: household objects to grasp, with labelled grasp points.

The seed's grasping chapter (§5.3) trained on computer graphics of the objects
of a household: mugs, martini glasses, books, erasers, pencils, plates and
bowls, with the image location where each can be grasped labelled.  These two
worlds make such scenes:

* :class:`TabletopWorld` -- a table with objects standing on it, not
  touching one another, plus a few of pybullet_data's ``random_urdfs``
  (real meshes of odd shape, for objects the robot has never seen); the
  camera looks down at the table from 0.5-1.2 m, as an arm's camera does.
* :class:`DishwasherWorld` -- a dishwasher rack (a wire grid in a tray) with
  plates upright between the tines and mugs, bowls and glasses upside down
  on the grid; the camera looks down into the rack from 0.5-1.2 m.

Every object is built in its own frame (origin at the bottom centre, z up),
with a visual mesh, a collision shape (boxes that follow hollow objects' walls,
else the convex hull), a mass, and its grasp points and regions.  Objects are
placed resting on their support; there is no physics stepping at reset, so
renders are deterministic, and a grasping robot can simulate from there.

Labels of a view (``view.labels``)
----------------------------------
``objects`` : list of dict, one per object
    ``class``, ``body`` (pybullet id, as in ``view.seg``),
    ``world_from_object`` (4 x 4), ``grasp_points_3d`` ``[[x, y, z], ...]``
    (metres, world), ``grasp_parts`` (the part each point is on: "handle",
    "rim", "stem", "spine", "edge", "top", "middle"), ``grasp_points_2d``
    ``[[col, row], ...]`` (``None`` behind the camera), ``points_visible``
    (inside the image and not occluded: the view's depth at the point's pixel
    agrees with the point's depth, see :func:`keypoint_visibility`),
    ``visible`` (any point visible), ``pixels`` (pixels of the body in
    ``seg``), ``grasp_regions`` (list of ``{"part", "points_3d",
    "polygon_2d"}``: the convex hull, in pixels, of the region's projected
    points; rasterise it and intersect with ``seg == body`` for a mask;
    ``None`` when a point is behind the camera), and ``urdf`` for the
    random meshes.
``classes`` : dict
    Class name -> body ids (background: "floor", "table", "wall", "rack", ...).
``support_z`` : float
    Height of the surface the objects stand on.

Points on thin parts (a handle, a stem, a pencil) lie on the part's axis,
where a gripper closes; the others lie on the surface.
"""

from dataclasses import dataclass, field
import functools
import math
import os
import re

import numpy as np

from make3d.errors import InvalidInputError
from make3d.sim import shapes
from make3d.sim.camera import import_pybullet, look_at
from make3d.sim.textures import N_VARIANTS, pooled_texture
from make3d.sim.shapes import (_apply, _frame_z, lathe, pose_matrix, quaternion, rods, rotation,
                               slab, transform, tube)
from make3d.sim.world import SimWorld, _polygon, _uv_list, keypoint_visibility

__all__ = ["TabletopWorld", "DishwasherWorld", "ObjectModel", "OBJECT_CLASSES", "make_object",
           "random_urdf_path"]

#: Classes of graspable objects, after the seed's training set (§5.3.2).
OBJECT_CLASSES = ("mug", "martini_glass", "book", "eraser", "pencil", "plate", "bowl",
                  "random_urdf")

#: Number of meshes in pybullet_data's random_urdfs folder.
N_RANDOM_URDFS = 1000


# ---------------------------------------------------------------------- objects

@dataclass
class ObjectModel:
    """A graspable object in its own frame (origin at the bottom centre, z up; metres).

    Attributes
    ----------
    cls : str
        One of :data:`OBJECT_CLASSES`.
    mesh : Mesh or None
        Visual mesh (None for a URDF object).
    rgba : tuple of 4 float
    texture : str, optional
        Material name of :data:`make3d.sim.textures.TEXTURES`.
    mass : float
        kg.
    boxes : list of (half_extents, position, quaternion), optional
        Collision boxes in the object frame; None: the mesh's convex hull.
    grasp : list of (part, (3,) point, slack)
        Grasp points; ``slack`` is the part's radius for points on an axis.
    regions : list of (part, (N, 3) points)
        Grasp regions as points whose projected convex hull is the region.
    radius : float
        Footprint radius about the origin (placement without overlap).
    height : float
    com : (3,) float
        Centre of mass in the object frame.
    urdf : str, optional
        A URDF file to load instead of ``mesh``.
    """

    cls: str
    mesh: object
    rgba: tuple = (1.0, 1.0, 1.0, 1.0)
    texture: object = None
    mass: float = 0.1
    boxes: list = None
    grasp: list = field(default_factory=list)
    regions: list = field(default_factory=list)
    radius: float = 0.05
    height: float = 0.1
    com: tuple = (0.0, 0.0, 0.0)
    urdf: str = None


def _wall_boxes(profile_r, profile_z, thickness, n=12):
    """Collision boxes following a revolved wall polyline (inside of the solid)."""
    boxes = []
    for (r0, z0), (r1, z1) in zip(zip(profile_r[:-1], profile_z[:-1]),
                                  zip(profile_r[1:], profile_z[1:])):
        dr, dz = r1 - r0, z1 - z0
        L = math.hypot(dr, dz)
        if L < 1e-9:
            continue
        rm, zm = (r0 + r1) / 2, (z0 + z1) / 2
        nr, nz = dz / L, -dr / L  # outward normal in (r, z)
        half_w = max(rm, 1e-3) * math.tan(math.pi / n) * 1.08
        for k in range(n):
            phi = 2 * math.pi * k / n
            c, s = math.cos(phi), math.sin(phi)
            zaxis = np.array([dr * c, dr * s, dz]) / L
            xaxis = np.array([nr * c, nr * s, nz])
            yaxis = np.cross(zaxis, xaxis)
            centre = np.array([rm * c, rm * s, zm]) - xaxis * thickness / 2
            R = np.stack([xaxis, yaxis, zaxis], 1)
            boxes.append(((thickness / 2, half_w, L / 2), centre.tolist(), quaternion(R)))
    return boxes


def _segment_boxes(path, half_thickness):
    boxes = []
    for a, b in zip(path[:-1], path[1:]):
        L = float(np.linalg.norm(b - a))
        R = _frame_z((b - a) / L)
        boxes.append(((half_thickness, half_thickness, L / 2), ((a + b) / 2).tolist(), quaternion(R)))
    return boxes


def _rim_sectors(r_in, r_out, z, n=8, span=0.8):
    out = []
    for k in range(n):
        a0 = 2 * math.pi * (k + 0.5 * (1 - span)) / n
        a1 = 2 * math.pi * (k + 1 - 0.5 * (1 - span)) / n
        pts = [(rr * math.cos(a), rr * math.sin(a), z) for a in (a0, (a0 + a1) / 2, a1)
               for rr in (r_in, r_out)]
        out.append(("rim", np.array(pts)))
    return out


def _box_corners(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    g = np.array(np.meshgrid(*[[0, 1]] * 3, indexing="ij")).reshape(3, -1).T
    return lo + g * (hi - lo)


def _pick(rng, options):
    return options[int(rng.integers(len(options)))]


def _colour(rng, palette):
    c = np.asarray(_pick(rng, palette), np.float64)
    return tuple(np.r_[np.clip(c + rng.uniform(-0.05, 0.05, 3), 0, 1), 1.0].tolist())


_GLAZE = [(0.92, 0.92, 0.9), (0.85, 0.2, 0.15), (0.15, 0.3, 0.7), (0.2, 0.55, 0.3),
          (0.95, 0.8, 0.3), (0.3, 0.3, 0.32), (0.6, 0.75, 0.85)]


def make_mug(rng, sizes=True):
    """A mug: a revolved cup and a C-shaped handle on its +x side."""
    r = rng.uniform(0.035, 0.048) if sizes else 0.04
    h = rng.uniform(0.08, 0.115) if sizes else 0.095
    t = 0.005
    pr, pz = [0, r, r, r - t, r - t, 0], [0, 0, h, h, t, t]
    body = lathe(pr, pz, 20, tile=0.05)
    reach = rng.uniform(0.025, 0.035) if sizes else 0.03
    tr = rng.uniform(0.005, 0.007) if sizes else 0.006
    zc, R = 0.52 * h, 0.28 * h
    phi = np.linspace(-math.pi / 2, math.pi / 2, 11)
    path = np.stack([r - 0.5 * t + reach * np.cos(phi), np.zeros_like(phi), zc + R * np.sin(phi)], 1)
    handle = tube(path, tr, 8)
    grasp = [("handle", np.array([r - 0.5 * t + reach * math.cos(a), 0.0, zc + R * math.sin(a)]), tr)
             for a in np.radians([-35.0, 0.0, 35.0])]
    grasp += [("rim", np.array([r * math.cos(a), r * math.sin(a), h - 0.006]), t)
              for a in (math.pi / 2, -math.pi / 2)]
    ring = np.array([[0, 0, tr], [0, 0, -tr], [0, tr, 0], [0, -tr, 0], [tr, 0, 0]])
    handle_pts = (path[1:-1:2, None, :] + ring[None]).reshape(-1, 3)
    regions = [("handle", handle_pts)] + _rim_sectors(r - t, r, h, 8)
    boxes = (_wall_boxes([r, r], [0, h], t, 12) + [((0.7 * r, 0.7 * r, t / 2), [0, 0, t / 2],
                                                     [0, 0, 0, 1])]
             + _segment_boxes(path[::2], tr))
    return ObjectModel("mug", shapes.merge([body, handle]), _colour(rng, _GLAZE), mass=0.3,
                       boxes=boxes, grasp=grasp, regions=regions, radius=r + reach + tr,
                       height=h, com=(0.0, 0.0, 0.4 * h))


def make_martini_glass(rng, sizes=True):
    """A martini glass: a base disc, a thin stem and an inverted cone (one revolved solid)."""
    R = rng.uniform(0.05, 0.065) if sizes else 0.058
    hc = rng.uniform(0.06, 0.08) if sizes else 0.07
    hs = rng.uniform(0.07, 0.1) if sizes else 0.085
    rb = rng.uniform(0.03, 0.04) if sizes else 0.035
    rs = rng.uniform(0.0035, 0.0045) if sizes else 0.004
    pr = [0, rb, rb, rs, rs, R, R - 0.0025, 0]
    pz = [0, 0, 0.004, 0.012, hs, hs + hc, hs + hc, hs + 0.004]
    mesh = lathe(pr, pz, 20, tile=0.05)
    grasp = [("stem", np.array([0.0, 0.0, f * hs]), rs + 0.002) for f in (0.45, 0.7)]
    a = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    stem_pts = np.concatenate([np.stack([rs * np.cos(a), rs * np.sin(a), np.full(8, zz)], 1)
                               for zz in (0.015, hs - 0.005)])
    boxes = ([((0.7 * rb, 0.7 * rb, 0.002), [0, 0, 0.002], [0, 0, 0, 1]),
              ((rs, rs, hs / 2), [0, 0, hs / 2], [0, 0, 0, 1])]
             + _wall_boxes([rs, R], [hs, hs + hc], 0.003, 12))
    tint = np.clip(np.array([0.78, 0.88, 0.92]) + rng.uniform(-0.05, 0.05, 3), 0, 1)
    # TinyRenderer draws rgba opaque; the alpha is for renderers that blend
    return ObjectModel("martini_glass", mesh, (*tint.tolist(), 0.45), mass=0.15, boxes=boxes,
                       grasp=grasp, regions=[("stem", stem_pts)], radius=max(R, rb),
                       height=hs + hc, com=(0.0, 0.0, 0.45 * (hs + hc)))


_COVERS = [(0.6, 0.1, 0.1), (0.1, 0.2, 0.5), (0.15, 0.4, 0.2), (0.85, 0.75, 0.5), (0.2, 0.2, 0.2),
           (0.9, 0.5, 0.1), (0.5, 0.3, 0.6)]


def make_book(rng, sizes=True, texture=False):
    """A book lying flat, its spine the +x face."""
    w = rng.uniform(0.12, 0.2) if sizes else 0.15
    L = rng.uniform(0.18, 0.28) if sizes else 0.22
    th = rng.uniform(0.015, 0.05) if sizes else 0.03
    mesh = transform(shapes.box((w / 2, L / 2, th / 2), tile=0.2), pose_matrix(t=(0, 0, th / 2)))
    grasp = [("spine", np.array([w / 2, y, th / 2]), 0.0) for y in (-L / 4, 0.0, L / 4)]
    spine = _box_corners((w / 2, -L / 2, 0.0), (w / 2, L / 2, th))
    col = _colour(rng, _COVERS)
    return ObjectModel("book", mesh, (1, 1, 1, 1) if texture else col,
                       texture="carpet" if texture else None, mass=0.4,
                       grasp=grasp, regions=[("spine", spine)], radius=math.hypot(w, L) / 2,
                       height=th, com=(0.0, 0.0, th / 2))


def make_eraser(rng, sizes=True):
    """A rubber eraser: a small box, grasped at the middle of its top."""
    a = rng.uniform(0.04, 0.06) if sizes else 0.05
    b = rng.uniform(0.018, 0.025) if sizes else 0.02
    c = rng.uniform(0.008, 0.012) if sizes else 0.01
    mesh = transform(shapes.box((a / 2, b / 2, c / 2), tile=0.05), pose_matrix(t=(0, 0, c / 2)))
    col = _colour(rng, [(0.95, 0.6, 0.65), (0.95, 0.95, 0.92), (0.3, 0.45, 0.8), (0.4, 0.75, 0.4)])
    return ObjectModel("eraser", mesh, col, mass=0.02,
                       grasp=[("top", np.array([0.0, 0.0, c]), 0.0)],
                       regions=[("top", _box_corners((-a / 2, -b / 2, c), (a / 2, b / 2, c)))],
                       radius=math.hypot(a, b) / 2, height=c, com=(0.0, 0.0, c / 2))


def make_pencil(rng, sizes=True):
    """A hexagonal pencil lying along x with a sharpened tip, grasped in the middle."""
    L = rng.uniform(0.14, 0.19) if sizes else 0.17
    rad = 0.0037
    shaft = shapes.cylinder(rad, 0.92 * L, segments=6, tile=0.02)
    tip = transform(shapes.cylinder(rad, 0.08 * L, segments=6, tile=0.02, top_radius=0.0),
                    pose_matrix(t=(0, 0, 0.92 * L)))
    m = shapes.merge([shaft, tip])
    m = transform(m, pose_matrix(rotation("y", math.pi / 2) @ rotation("z", math.pi / 6),
                           (-L / 2, 0.0, 0.0)))
    zmin = float(m.vertices[:, 2].min())
    m = transform(m, pose_matrix(t=(0, 0, -zmin)))
    zc = -zmin
    grasp = [("middle", np.array([x, 0.0, zc]), rad) for x in (-L / 6, 0.0, L / 6)]
    region = _box_corners((-L / 6, -rad, zc - rad), (L / 6, rad, zc + rad))
    col = _colour(rng, [(0.95, 0.8, 0.1), (0.8, 0.15, 0.1), (0.15, 0.4, 0.2), (0.15, 0.25, 0.6)])
    return ObjectModel("pencil", m, col, mass=0.006, grasp=grasp, regions=[("middle", region)],
                       radius=L / 2, height=2 * zc, com=(0.0, 0.0, zc))


def make_plate(rng, sizes=True):
    """A plate: a revolved dish with a foot ring, grasped at its edge."""
    r = rng.uniform(0.1, 0.13) if sizes else 0.115
    top = 0.021
    pr = [0, 0.52 * r, 0.55 * r, 0.6 * r, r, r, r - 0.006, 0.6 * r, 0]
    pz = [0.003, 0.003, 0, 0, 0.018, top, top, 0.007, 0.007]
    mesh = lathe(pr, pz, 24, tile=0.1)
    grasp = [("edge", np.array([(r - 0.003) * math.cos(a), (r - 0.003) * math.sin(a), top]), 0.004)
             for a in np.arange(4) * math.pi / 2]
    return ObjectModel("plate", mesh, _colour(rng, _GLAZE[:5]), mass=0.5, grasp=grasp,
                       regions=[(p, q) for p, q in _rim_sectors(r - 0.008, r, top, 8)],
                       radius=r, height=top, com=(0.0, 0.0, 0.008))


def make_bowl(rng, sizes=True, texture=False):
    """A bowl: a revolved curved wall on a foot ring, grasped at its rim."""
    r = rng.uniform(0.06, 0.095) if sizes else 0.08
    h = rng.uniform(0.045, 0.075) if sizes else 0.06
    t, rf, zf = 0.005, 0.45 * r, 0.008
    s = np.linspace(0, 1, 7)
    ro = rf + (r - rf) * np.sin(s * np.pi / 2)
    zo = zf + (h - zf) * (1 - np.cos(s * np.pi / 2))
    ri = (rf - t) + (r - rf) * np.sin(s * np.pi / 2)
    zi = zf + t + (h - zf - t) * (1 - np.cos(s * np.pi / 2))
    # foot ring, outer wall up to the rim, inner wall down (ri[-1], zi[-1] is the rim's
    # inner corner), then in to the axis
    pr = np.concatenate([[0, rf - 0.005, rf - 0.004, rf], ro, ri[::-1], [0]])
    pz = np.concatenate([[0.004, 0.004, 0, 0], zo, zi[::-1], [zi[0]]])
    mesh = lathe(pr, pz, 20, tile=0.08)
    zg = h - 0.006
    rg = float(np.interp(zg, zo, ro))
    grasp = [("rim", np.array([rg * math.cos(a), rg * math.sin(a), zg]), t + 0.002)
             for a in np.arange(4) * math.pi / 2 + math.pi / 4]
    sel = [0, 2, 4, 6]
    boxes = (_wall_boxes(ro[sel], zo[sel], t, 12)
             + [((0.65 * rf, 0.65 * rf, 0.004), [0, 0, 0.004], [0, 0, 0, 1])])
    col = (1, 1, 1, 1) if texture else _colour(rng, _GLAZE)
    return ObjectModel("bowl", mesh, col, texture="wood" if texture else None, mass=0.3,
                       boxes=boxes, grasp=grasp, regions=_rim_sectors(r - t, r, h, 8),
                       radius=r, height=h, com=(0.0, 0.0, 0.4 * h))


def random_urdf_path(index):
    """Path of ``random_urdfs/NNN/NNN.urdf`` in pybullet_data (0 <= index < 1000).

    Parameters
    ----------
    index : int
        Which model; taken modulo :data:`N_RANDOM_URDFS` (1000).

    Returns
    -------
    str
        The URDF's path (not checked to exist).

    Raises
    ------
    ImportError
        If ``pybullet_data`` (installed with pybullet) is missing.
    """
    import pybullet_data

    name = f"{int(index) % N_RANDOM_URDFS:03d}"
    return os.path.join(pybullet_data.getDataPath(), "random_urdfs", name, f"{name}.urdf")


@functools.lru_cache(maxsize=64)
def _urdf_vertices(path):
    """Vertices (N, 3) of a random_urdf's mesh in its link frame, scaled (read-only)."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    mesh_file = re.search(r'<mesh filename="([^"]+)"(?: scale="([^"]+)")?', text)
    scale = np.array([float(v) for v in (mesh_file.group(2) or "1 1 1").split()])
    obj = os.path.join(os.path.dirname(path), mesh_file.group(1))
    with open(obj, encoding="utf-8") as fh:
        rows = [line.split()[1:4] for line in fh if line.startswith("v ")]
    v = np.asarray(rows, np.float64) * scale
    v.setflags(write=False)
    return v


def make_random_urdf(rng, index=None):
    """One of pybullet_data's random_urdfs, resting on its lowest point, grasped at its top."""
    index = int(rng.integers(N_RANDOM_URDFS)) if index is None else int(index)
    path = random_urdf_path(index)
    v = _urdf_vertices(path)
    lift = -float(v[:, 2].min())
    v = v + [0.0, 0.0, lift]
    centre = v[:, :2].mean(0)
    score = v[:, 2] - 0.5 * np.linalg.norm(v[:, :2] - centre, axis=1)
    top = v[int(np.argmax(score))]
    zmax = float(v[:, 2].max())
    region = v[v[:, 2] >= zmax - 0.01]
    return ObjectModel("random_urdf", None, mass=0.1, grasp=[("top", top.copy(), 0.003)],
                       regions=[("top", region)],
                       radius=float(np.linalg.norm(v[:, :2], axis=1).max()), height=zmax,
                       com=(0.0, 0.0, lift), urdf=path)


_MAKERS = {"mug": make_mug, "martini_glass": make_martini_glass, "book": make_book,
           "eraser": make_eraser, "pencil": make_pencil, "plate": make_plate, "bowl": make_bowl,
           "random_urdf": make_random_urdf}


def make_object(cls, rng, *, sizes=True, texture=False):
    """An :class:`ObjectModel` of class ``cls`` drawn from ``rng``.

    Parameters
    ----------
    cls : str
        One of :data:`OBJECT_CLASSES`.
    rng : numpy.random.Generator
    sizes : bool
        Random sizes (else each class's typical size).
    texture : bool
        Textured materials where the class has one (book cloth, wooden bowl).

    Returns
    -------
    ObjectModel

    Raises
    ------
    InvalidInputError
        If ``cls`` is not one of :data:`OBJECT_CLASSES`.

    Examples
    --------
    >>> m = make_object("mug", np.random.default_rng(0))
    >>> m.cls, [g[0] for g in m.grasp]
    ('mug', ['handle', 'handle', 'handle', 'rim', 'rim'])
    """
    if cls not in _MAKERS:
        raise InvalidInputError(f"unknown object class {cls!r}; choose one of "
                                f"{', '.join(OBJECT_CLASSES)}")
    if cls == "random_urdf":
        return make_random_urdf(rng)
    if cls in ("book", "bowl"):
        return _MAKERS[cls](rng, sizes, texture and rng.random() < 0.6)
    return _MAKERS[cls](rng, sizes)


# ---------------------------------------------------------------------- the worlds

class _GraspWorld(SimWorld):
    """Common machinery: objects with collision, mass and grasp labels."""

    def build_scene(self, options):  # pragma: no cover - abstract
        raise NotImplementedError

    def _start(self):
        self._classes = {}
        self._objects = []

    def _tag(self, cls, body):
        self._classes.setdefault(cls, []).append(int(body))
        return body

    def _texture_id(self, texture):
        if isinstance(texture, str):
            texture = pooled_texture(texture, int(self.np_random.integers(N_VARIANTS)))
        if isinstance(texture, np.ndarray):
            texture = self.textures.upload(texture)
        return texture

    def add_object(self, model, world_from_object):
        """Put an :class:`ObjectModel` into the world at a pose; returns the body id.

        The body is dynamic (its ``mass``) with a collision shape, so a
        robot can grasp it; it is placed at rest and not simulated here.
        """
        p = import_pybullet()
        c = self.client
        T = np.asarray(world_from_object, np.float64)
        quat = quaternion(T[:3, :3])
        if model.urdf is not None:
            body = p.loadURDF(model.urdf, basePosition=T[:3, 3].tolist(), baseOrientation=quat,
                              physicsClientId=c)
            if self.flags["kinds"]:
                col = np.r_[self.np_random.uniform(0.15, 0.95, 3), 1.0].tolist()
                p.changeVisualShape(body, -1, rgbaColor=col, physicsClientId=c)
        else:
            verts, idx, uvs, normals = model.mesh._lists
            vs = p.createVisualShape(p.GEOM_MESH, vertices=verts, indices=idx, uvs=uvs,
                                     normals=normals, rgbaColor=list(model.rgba),
                                     physicsClientId=c)
            if model.boxes:
                n = len(model.boxes)
                cs = p.createCollisionShapeArray(
                    [p.GEOM_BOX] * n, halfExtents=[list(b[0]) for b in model.boxes],
                    collisionFramePositions=[list(b[1]) for b in model.boxes],
                    collisionFrameOrientations=[list(b[2]) for b in model.boxes],
                    physicsClientId=c)
            else:
                cs = p.createCollisionShape(p.GEOM_MESH, vertices=verts, physicsClientId=c)
            body = p.createMultiBody(model.mass, cs, vs, basePosition=T[:3, 3].tolist(),
                                     baseOrientation=quat,
                                     baseInertialFramePosition=list(model.com),
                                     physicsClientId=c)
            tex = self._texture_id(model.texture)
            if tex is not None:
                p.changeVisualShape(body, -1, textureUniqueId=int(tex), physicsClientId=c)
        self._tag(model.cls, body)
        self._objects.append({
            "class": model.cls, "body": int(body), "T": T,
            "points": _apply(T, [g[1] for g in model.grasp]),
            "parts": [g[0] for g in model.grasp],
            "slack": np.array([g[2] for g in model.grasp], np.float64),
            "regions": [(part, _apply(T, pts)) for part, pts in model.regions],
            "urdf": (os.path.relpath(model.urdf, os.path.dirname(os.path.dirname(
                os.path.dirname(model.urdf)))) if model.urdf else None)})
        return body

    def _light(self):
        rng = self.np_random
        if self.flags["lighting"]:
            self.light = self.random_light()
            self.exposure = (float(rng.uniform(0.85, 1.2)), float(rng.uniform(0.85, 1.15)))
        else:
            self.light = {"direction": [0.3, 0.2, 0.93], "ambient": 0.6, "diffuse": 0.5,
                          "specular": 0.05, "distance": 100.0}
        self.shadow = self.flags["shadows"]

    def _arm_camera(self, target, dist, elev_deg, azimuth):
        rng = self.np_random
        e = math.radians(elev_deg)
        eye = np.asarray(target, np.float64) + dist * np.array(
            [math.cos(e) * math.cos(azimuth), math.cos(e) * math.sin(azimuth), math.sin(e)])
        T = look_at(eye, target)
        roll = math.radians(rng.normal(0, 3))
        c, s = math.cos(roll), math.sin(roll)
        T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        self.world_from_camera = T
        self.intrinsics = self.camera_intrinsics(rng.uniform(45, 65))

    def _object_classes(self, options, default):
        classes = options.get("classes", default if self.flags["kinds"] else ("mug",))
        bad = [c for c in classes if c not in OBJECT_CLASSES]
        if bad or not classes:
            raise InvalidInputError(f"classes must be a non-empty list of {', '.join(OBJECT_CLASSES)}"
                                    f", got {list(classes)!r}")
        return list(classes)

    def view_labels(self, view):
        objects = []
        counts = np.bincount(view.seg[view.seg >= 0].ravel()) if (view.seg >= 0).any() else []
        for o in self._objects:
            uv, _, vis = keypoint_visibility(self, view, o["points"], o["slack"])
            body = o["body"]
            entry = {
                "class": o["class"], "body": body,
                "world_from_object": o["T"].round(6).tolist(),
                "grasp_points_3d": o["points"].round(6).tolist(),
                "grasp_parts": list(o["parts"]),
                "grasp_points_2d": _uv_list(uv),
                "points_visible": vis.tolist(),
                "visible": bool(vis.any()),
                "pixels": int(counts[body]) if body < len(counts) else 0,
                "grasp_regions": [{"part": part, "points_3d": pts.round(5).tolist(),
                                   "polygon_2d": _polygon(self, view, pts)}
                                  for part, pts in o["regions"]],
            }
            if o["urdf"]:
                entry["urdf"] = o["urdf"]
            objects.append(entry)
        return {"objects": objects, "classes": {k: v for k, v in self._classes.items() if v},
                "support_z": float(self._support_z)}


def _free(placed, x, y, r, gap):
    return all(math.hypot(x - a, y - b) > r + q + gap for a, b, q in placed)


class TabletopWorld(_GraspWorld):
    """A table with household objects on it, seen from an arm's camera.

    Options (``reset(options=...)``): ``n_objects`` (int), ``classes``
    (list of :data:`OBJECT_CLASSES` to draw from).  Detail flags: ``kinds``
    (all classes, else mugs only), ``sizes``, ``dense`` (more objects),
    ``object_texture`` (cloth books, wooden bowls), ``ground_texture``
    (wooden table, textured floor and wall), ``lighting``, ``shadows``.

    Parameters
    ----------
    width, height, detail, render_mode, collision, near, far, texture_folder
        As :class:`make3d.sim.world.SimWorld`, whose constructor this class
        uses (render size in pixels, detail 1..8, clipping distances in
        metres, ...).

    Raises
    ------
    InvalidInputError
        As :class:`make3d.sim.world.SimWorld`; and from :meth:`reset`, if
        ``n_objects`` is not an integer >= 0 or ``classes`` is not a
        non-empty list of :data:`OBJECT_CLASSES`.
    DependencyNotInstalled
        If pybullet is not installed.

    Examples
    --------
    >>> with TabletopWorld(64, 48) as w:  # doctest: +SKIP
    ...     view, info = w.reset(seed=0)
    ...     view.labels["objects"][0]["grasp_points_2d"]
    """

    name = "tabletop"
    CLASSES = ("floor", "wall", "table") + OBJECT_CLASSES
    #: Relative frequency of each object class.
    WEIGHTS = {"mug": 2.0, "martini_glass": 1.0, "book": 1.5, "eraser": 1.0, "pencil": 1.0,
               "plate": 1.0, "bowl": 1.5, "random_urdf": 2.0}

    def build_scene(self, options):
        rng, fl = self.np_random, self.flags
        self._start()
        tex = fl["ground_texture"]
        # floor
        floor_kind = _pick(rng, ["tiles", "wood", "carpet"])
        floor_col = {"tiles": (0.8, 0.8, 0.78, 1), "wood": (0.6, 0.45, 0.3, 1),
                     "carpet": (0.45, 0.4, 0.45, 1)}[floor_kind]
        self._tag("floor", self.add(shapes.quad_grid(12, 12, cells=(24, 24), tile=float(
            rng.uniform(0.4, 1.0))), rgba=(1, 1, 1, 1) if tex else floor_col,
            texture=floor_kind if tex else None))
        # table: top and four legs, one body
        top_z = rng.uniform(0.7, 0.78)
        hx = rng.uniform(0.45, 0.75) if fl["sizes"] else 0.6
        hy = rng.uniform(0.3, 0.48) if fl["sizes"] else 0.4
        th, leg = 0.03, 0.025
        parts = [slab((hx, hy, th / 2), tile=0.3, centre=(0, 0, top_z - th / 2), cell=0.3)]
        for sx in (-1, 1):
            for sy in (-1, 1):
                parts.append(transform(shapes.box((leg, leg, (top_z - th) / 2), tile=0.6),
                                       pose_matrix(t=(sx * (hx - 0.06), sy * (hy - 0.06),
                                                (top_z - th) / 2))))
        wood = tuple(np.r_[np.array([0.55, 0.38, 0.22]) * rng.uniform(0.7, 1.3), 1.0].clip(0, 1))
        self._tag("table", self.add(shapes.merge(parts), rgba=(1, 1, 1, 1) if tex else wood,
                                    texture="wood" if tex else None))
        self._support_z = top_z
        # camera: an arm's camera above the table, looking down at it
        az = rng.uniform(-math.pi, math.pi)
        target = np.array([rng.uniform(-0.3, 0.3) * hx, rng.uniform(-0.3, 0.3) * hy, top_z])
        self._arm_camera(target, rng.uniform(0.5, 1.2), rng.uniform(40, 80), az)
        # a wall behind the table, on the far side from the camera
        u = -np.array([math.cos(az), math.sin(az)])
        reach = hx * abs(u[0]) + hy * abs(u[1]) + rng.uniform(0.2, 1.2)
        wall_h = rng.uniform(1.6, 2.6)
        wall_col = tuple(np.r_[rng.uniform(0.6, 0.9, 3), 1.0])
        self._tag("wall", self.add(slab((3.0, 0.05, wall_h / 2), tile=1.0),
                                   position=(reach * u[0], reach * u[1], wall_h / 2),
                                   yaw=az + math.pi / 2, rgba=(1, 1, 1, 1) if tex else wall_col,
                                   texture="plaster" if tex else None))
        # objects, resting on the table without touching each other
        classes = self._object_classes(options, OBJECT_CLASSES)
        w = np.array([self.WEIGHTS[c] for c in classes])
        n = options.get("n_objects")
        if n is None:
            n = int(rng.integers(5, 11)) if fl["dense"] else int(rng.integers(3, 7))
        if int(n) != n or n < 0:
            raise InvalidInputError(f"n_objects must be an integer >= 0, got {n!r}")
        placed = []
        for _ in range(int(n)):
            cls = classes[int(rng.choice(len(classes), p=w / w.sum()))]
            model = make_object(cls, rng, sizes=fl["sizes"], texture=fl["object_texture"])
            for _try in range(40):
                x = rng.uniform(-hx + model.radius + 0.02, hx - model.radius - 0.02)
                y = rng.uniform(-hy + model.radius + 0.02, hy - model.radius - 0.02)
                if _free(placed, x, y, model.radius, 0.01):
                    break
            else:
                continue
            placed.append((x, y, model.radius))
            yaw = rng.uniform(-math.pi, math.pi)
            self.add_object(model, pose_matrix(rotation("z", yaw), (x, y, top_z)))
        self._light()


class DishwasherWorld(_GraspWorld):
    """A dishwasher rack pulled out over its open door, with dishes to unload.

    The rack is a tray of thin wires: a floor grid, walls and rows of tines.
    Its front half holds plates upright between tine rows (their faces
    normal to x); its back half holds mugs, bowls and martini glasses upside
    down on the grid.  The camera looks down into the rack from 0.5-1.2 m.

    Options: ``n_plates``, ``n_cups`` (ints).  Besides the objects, the
    labels hold ``rack``: its body, the middle of its front top rail
    (``front_3d``/``front_2d``/``front_visible``, where to pull) and the
    directions to pull it out or push it in (seed Table 6.5).

    Parameters
    ----------
    width, height, detail, render_mode, collision, near, far, texture_folder
        As :class:`make3d.sim.world.SimWorld`, whose constructor this class
        uses (render size in pixels, detail 1..8, clipping distances in
        metres, ...).

    Raises
    ------
    InvalidInputError
        As :class:`make3d.sim.world.SimWorld`.
    DependencyNotInstalled
        If pybullet is not installed.
    """

    name = "dishwasher"
    CLASSES = ("floor", "cabinet", "tub", "door", "rack", "plate", "mug", "bowl", "martini_glass")

    def build_scene(self, options):
        rng, fl = self.np_random, self.flags
        self._start()
        tex = fl["ground_texture"]
        steel = (0.72, 0.73, 0.75, 1)
        self._tag("floor", self.add(shapes.quad_grid(10, 10, cells=(20, 20), tile=0.6),
                                    rgba=(1, 1, 1, 1) if tex else (0.75, 0.72, 0.68, 1),
                                    texture="tiles" if tex else None))
        # the tub (x > 0 is inside the machine) under a counter top, with cabinets beside it
        W, D, Hc = 0.6, 0.6, 0.88
        tub = [transform(shapes.box((D / 2, 0.01, Hc / 2 - 0.05)), pose_matrix(t=(D / 2, sy * W / 2,
                                                                                   Hc / 2)))
               for sy in (-1, 1)]
        tub.append(transform(shapes.box((0.01, W / 2, Hc / 2 - 0.05)), pose_matrix(t=(D, 0, Hc / 2))))
        tub.append(transform(shapes.box((D / 2, W / 2, 0.01)), pose_matrix(t=(D / 2, 0, 0.08))))
        self._tag("tub", self.add(shapes.merge(tub), rgba=steel))
        counter_col = tuple(np.r_[rng.uniform(0.3, 0.9, 3), 1.0])
        cab = [slab((D / 2 + 0.02, 1.2, 0.02), tile=0.6, centre=(D / 2 - 0.02, 0, Hc + 0.02))]
        for sy in (-1, 1):
            cab.append(slab((D / 2, 0.3, Hc / 2), tile=0.6, centre=(D / 2, sy * (W / 2 + 0.31),
                                                                     Hc / 2)))
        self._tag("cabinet", self.add(shapes.merge(cab), rgba=(1, 1, 1, 1) if tex else counter_col,
                                      texture="wood" if tex else None))
        # the open door, lying flat in front of the tub
        door_z = 0.12
        self._tag("door", self.add(shapes.box((D / 2 - 0.02, W / 2 - 0.01, 0.025)),
                                   position=(-D / 2 + 0.01, 0, door_z), rgba=steel))
        # the rack, pulled out over the door
        Lx = rng.uniform(0.5, 0.56) if fl["sizes"] else 0.53
        Ly = rng.uniform(0.48, 0.54) if fl["sizes"] else 0.52
        wall_h = rng.uniform(0.1, 0.16) if fl["sizes"] else 0.13
        x0 = -D / 2 + 0.01  # rack centre
        z0 = door_z + 0.025 + 0.04  # wire floor height (on wheels)
        wr = 0.0025
        rack_col = _colour(rng, [(0.9, 0.9, 0.92), (0.35, 0.38, 0.45), (0.75, 0.77, 0.8)])
        self._support_z = z0 + wr
        wires = self._rack_rods(Lx, Ly, wall_h, wr)
        # plates: front half (x < x0), upright in the slots between tine rows
        pitch = 0.055
        rows = np.arange(-Lx / 2 + 0.02, -0.01, pitch)
        tine_h = rng.uniform(0.07, 0.1)
        tines = [(xr, y) for xr in rows for y in np.arange(-Ly / 2 + 0.03, Ly / 2 - 0.02, 0.045)]
        wires.append(rods([(x, y, 0) for x, y in tines], [(x, y, tine_h) for x, y in tines],
                          wr * 0.9, 5))
        self._tag("rack", self.add(transform(shapes.merge(wires), pose_matrix(t=(x0, 0, z0))),
                                   rgba=rack_col))
        slots = (rows[:-1] + rows[1:]) / 2
        wire_x = np.linspace(-Lx / 2, Lx / 2, int(Lx / 0.04) + 1)  # as in _rack_rods
        n_plates = options.get("n_plates")
        if n_plates is None:
            n_plates = int(rng.integers(1, len(slots) + 1))
        chosen = np.sort(rng.permutation(len(slots))[:min(int(n_plates), len(slots))])
        for k in chosen:
            model = make_plate(rng, fl["sizes"])
            r = model.radius
            y = rng.uniform(-1, 1) * max(Ly / 2 - r - 0.01, 0.0)
            tilt = rng.uniform(-0.12, 0.12)
            # the lathe axis (z) turns to -x, leaning by `tilt`; the rim rests on the wire floor
            R = rotation("y", tilt) @ rotation("y", -math.pi / 2)
            centre_from_origin = R @ np.array([0, 0, model.height / 2])
            # on the cross wires (top at z0), or on a lengthwise wire if one runs under the rim
            on_wire = (np.abs(wire_x - slots[k]) < model.height / 2 + wr).any()
            pos = (np.array([x0 + slots[k], y, z0 + (wr if on_wire else 0.0) + r * math.cos(tilt)])
                   - centre_from_origin)
            self.add_object(model, pose_matrix(R, pos))
        # cups, bowls and glasses upside down on the back half
        cup_classes = (["mug", "bowl", "martini_glass"] if fl["kinds"] else ["mug"])
        n_cups = options.get("n_cups")
        if n_cups is None:
            n_cups = int(rng.integers(1, 6))
        placed = []
        for _ in range(int(n_cups)):
            cls = _pick(rng, cup_classes)
            model = make_object(cls, rng, sizes=fl["sizes"], texture=fl["object_texture"])
            for _try in range(40):
                x = rng.uniform(0.02 + model.radius, Lx / 2 - model.radius - 0.01)
                y = rng.uniform(-Ly / 2 + model.radius + 0.01, Ly / 2 - model.radius - 0.01)
                if _free(placed, x, y, model.radius, 0.008):
                    break
            else:
                continue
            placed.append((x, y, model.radius))
            R = rotation("z", rng.uniform(-math.pi, math.pi)) @ rotation("x", math.pi)
            self.add_object(model, pose_matrix(R, (x0 + x, y, z0 + wr + model.height)))
        # the tray's keypoint (seed Table 6.5): the middle of its front top rail, pulled out
        self._rack = {"body": self._classes["rack"][0],
                      "front_3d": np.array([x0 - Lx / 2, 0.0, z0 + wall_h]),
                      "slack": wr * 1.3, "pull_direction": [-1.0, 0.0, 0.0],
                      "push_direction": [1.0, 0.0, 0.0]}
        # the camera looks down into the rack from the front
        az = math.pi + rng.uniform(-0.6, 0.6)
        target = np.array([x0 + rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), z0 + 0.05])
        self._arm_camera(target, rng.uniform(0.5, 1.2), rng.uniform(50, 85), az)
        self._light()

    def view_labels(self, view):
        out = super().view_labels(view)
        r = self._rack
        uv, _, vis = keypoint_visibility(self, view, r["front_3d"][None], r["slack"])
        out["rack"] = {"body": int(r["body"]), "front_3d": r["front_3d"].round(6).tolist(),
                       "front_2d": _uv_list(uv)[0], "front_visible": bool(vis[0]),
                       "pull_direction": r["pull_direction"],
                       "push_direction": r["push_direction"]}
        return out

    @staticmethod
    def _rack_rods(Lx, Ly, wall_h, wr):
        """Wire floor grid, perimeter uprights and rails of a rack centred on the origin."""
        floor0, floor1 = [], []
        for x in np.linspace(-Lx / 2, Lx / 2, int(Lx / 0.04) + 1):
            floor0.append((x, -Ly / 2, 0)), floor1.append((x, Ly / 2, 0))
        for y in np.linspace(-Ly / 2, Ly / 2, int(Ly / 0.06) + 1):
            floor0.append((-Lx / 2, y, -wr)), floor1.append((Lx / 2, y, -wr))
        rail0, rail1, up0, up1 = [], [], [], []
        corners = [(-Lx / 2, -Ly / 2), (Lx / 2, -Ly / 2), (Lx / 2, Ly / 2), (-Lx / 2, Ly / 2)]
        for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1]):
            for z in (0.0, wall_h / 2, wall_h):
                rail0.append((ax, ay, z)), rail1.append((bx, by, z))
            n = max(2, int(math.hypot(bx - ax, by - ay) / 0.05))
            for f in np.linspace(0, 1, n, endpoint=False):
                px, py = ax + f * (bx - ax), ay + f * (by - ay)
                up0.append((px, py, 0)), up1.append((px, py, wall_h))
        return [rods(floor0, floor1, wr, 5), rods(rail0, rail1, wr * 1.3, 6),
                rods(up0, up1, wr, 5)]
