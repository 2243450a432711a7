"""``forest``: the small car's world (seed §4.3.3, Fig. 4.5).

Trees placed uniformly at random, their width and height drawn uniformly
between a minimum and a maximum, on textured ground; the camera is the car's,
low and level.  ``detail`` 1..8 follows Fig. 4.5 (a)-(h): uniform two-colour
trees; several kinds of uniform size; varying size and kind; higher density;
texture on trees only; on the ground only; on both; texture and shadows.

The label is the car's: for each of 16 vertical image stripes, the distance
to the nearest obstacle seen in it (metres, horizontal, from the camera),
``None`` where the stripe sees no obstacle within ``max_range_m``.
"""

import math

import numpy as np

from make3d.core.camera import ray_grid
from make3d.sim import shapes
from make3d.sim.camera import look_at
from make3d.sim.outdoor import add_tree, sky_image
from make3d.sim.textures import N_VARIANTS, pooled_texture
from make3d.sim.world import SimWorld

__all__ = ["ForestWorld", "stripe_distances", "N_STRIPES"]

#: Image stripes of the car's steering (seed §4.3.1).
N_STRIPES = 16


def stripe_distances(view, obstacle_ids, n_stripes=N_STRIPES, max_range_m=None):
    """Distance to the nearest obstacle in each vertical stripe of a view.

    Parameters
    ----------
    view : make3d.sim.world.View
    obstacle_ids : sequence of int
        Body ids that count as obstacles.
    n_stripes : int
    max_range_m : float, optional
        Obstacles farther than this are not counted.

    Returns
    -------
    list of float or None
        Horizontal distance (metres, in the camera's x-z plane) of the
        nearest obstacle pixel per stripe, left to right; ``None`` if none.
    """
    W = view.intrinsics.width
    obstacle = np.isin(view.seg, np.asarray(list(obstacle_ids), dtype=np.int32))
    rays = ray_grid(view.intrinsics)
    with np.errstate(invalid="ignore"):
        z = view.depth
        x = rays[..., 0] / rays[..., 2] * z
        dist = np.hypot(x, z)
    dist = np.where(obstacle & np.isfinite(dist), dist, np.inf)
    if max_range_m is not None:
        dist[dist > max_range_m] = np.inf
    edges = np.linspace(0, W, n_stripes + 1).round().astype(int)
    col_min = dist.min(axis=0)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        m = float(col_min[a:b].min()) if b > a else math.inf
        out.append(m if math.isfinite(m) else None)
    return out


class ForestWorld(SimWorld):
    """Trees at uniformly random places on open ground, seen from a small car.

    Parameters
    ----------
    width, height : int
        Render size in pixels.
    camera_height_m : float
        The car's camera above the ground, metres.
    max_range_m : float
        Trees are placed up to this distance (metres); stripe labels count
        obstacles up to it.
    **kw
        Passed to :class:`make3d.sim.world.SimWorld`: ``detail``,
        ``render_mode``, ``collision``, ``near``, ``far``,
        ``texture_folder``.  ``detail`` (int, 1..8, default 8) is the level
        of Fig. 4.5 (a)-(h); it is not a parameter of this class's own
        signature.

    Raises
    ------
    InvalidInputError, DependencyNotInstalled
        As :class:`make3d.sim.world.SimWorld`.
    """

    name = "forest"
    #: Minimum and maximum tree height and width (metres).
    TREE_HEIGHT = (2.0, 12.0)
    TREE_WIDTH = (0.6, 5.0)

    def __init__(self, width=320, height=240, *, camera_height_m=0.3, max_range_m=40.0, **kw):
        super().__init__(width, height, **kw)
        self.camera_height_m = float(camera_height_m)
        self.max_range_m = float(max_range_m)

    def build_scene(self, options):
        rng, fl = self.np_random, self.flags
        self.intrinsics = self.camera_intrinsics(float(options.get("fov_deg", 60.0)))
        yaw = rng.uniform(-math.pi, math.pi)
        eye = np.array([0.0, 0.0, self.camera_height_m])
        fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        self.world_from_camera = look_at(eye, eye + fwd)
        tex = fl["ground_texture"]
        ground = shapes.ground_disc(200.0, tile=1.6)
        self._ground = self.add(ground, rgba=(1, 1, 1, 1) if tex else (0.45, 0.4, 0.3, 1),
                                texture=rng.choice(["grass", "gravel"]) if tex else None)
        # uniform random positions over a disc around the car (density per 100 m^2)
        density = 1.2 if fl["dense"] else 0.5
        R = self.max_range_m
        n = int(rng.poisson(density * math.pi * R * R / 100.0))
        r = R * np.sqrt(rng.random(n))
        a = rng.uniform(-math.pi, math.pi, n)
        xs, ys = r * np.cos(a), r * np.sin(a)
        kinds = ["round", "conifer", "poplar", "tall", "bush"] if fl["kinds"] else ["round"]
        otex = fl["object_texture"]
        bark = pooled_texture("bark", int(rng.integers(N_VARIANTS))) if otex else None
        leaves = pooled_texture("foliage", int(rng.integers(N_VARIANTS))) if otex else None
        self._trees = []
        trees = []
        for x, y in zip(xs, ys):
            if fl["sizes"]:
                h, w = rng.uniform(*self.TREE_HEIGHT), rng.uniform(*self.TREE_WIDTH)
            else:
                h, w = 6.0, 2.5
            if math.hypot(x, y) < w / 2 + 1.0:  # the car is not inside a tree
                continue
            kind = kinds[int(rng.integers(len(kinds)))]
            if not fl["kinds"]:
                colours = ((0.35, 0.25, 0.15, 1), (0.15, 0.45, 0.12, 1))  # two-colour trees
            else:
                colours = ((0.42, 0.3, 0.2, 1),
                           tuple(np.r_[np.array([0.2, 0.45, 0.15]) * rng.uniform(0.6, 1.3), 1.0]))
            ids = add_tree(self, float(x), float(y), kind, h, w, bark=bark, leaves=leaves,
                           colours=colours)
            self._trees.extend(ids)
            trees.append({"position": [float(x), float(y)], "kind": kind, "height": float(h),
                          "width": float(w), "bodies": ids})
        self.labels = {"trees": trees}
        self.light = self.random_light() if fl["lighting"] else {
            "direction": [0.4, 0.3, 0.87], "ambient": 0.6, "diffuse": 0.5, "specular": 0.05,
            "distance": 100.0}
        self.shadow = fl["shadows"]
        self._sky_seed = int(rng.integers(1 << 31))

    def finish_view(self, view):
        sky = view.seg < 0
        if sky.any():
            s = sky_image(np.random.default_rng(self._sky_seed), view, sky)
            view.rgb[sky] = np.rint(s * 255.0).astype(np.uint8)
        self.apply_exposure(view)

    def view_labels(self, view):
        return {"stripes": stripe_distances(view, self._trees, max_range_m=self.max_range_m),
                "n_stripes": N_STRIPES, "max_range_m": self.max_range_m,
                "n_trees": len(self.labels["trees"]), "background": "sky",
                "classes": {"ground": [self._ground], "tree": list(self._trees)}}
