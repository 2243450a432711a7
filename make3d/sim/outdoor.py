"""``outdoor``: streets and parks as people photograph them.

Textured ground (grass, gravel, paving) crossed by a road or path, buildings
of varied size, colour and facade, trees and bushes of several kinds, poles,
walls and a sky; the camera at eye height, level or slightly tilted.  This is
the training world of the depth model (the seed trained on laser-scanned
outdoor photos, which we do not have).
"""

import functools
import math

import numpy as np

from make3d.sim import shapes
from make3d.sim.camera import look_at
from make3d.sim.textures import N_VARIANTS, periodic_noise, pooled_facade, pooled_texture
from make3d.sim.world import SimWorld

__all__ = ["OutdoorWorld", "sky_image", "add_tree"]


@functools.lru_cache(maxsize=N_VARIANTS)
def _cloud_noise(variant, size):
    noise = periodic_noise(np.random.default_rng([7, variant]), size, 5, 2, 0.6)
    noise.setflags(write=False)
    return noise


def sky_image(rng, view, mask=None, horizon=None, zenith=None):
    """Sky colours from the ray elevation, with clouds, where ``mask`` is set.

    Parameters
    ----------
    rng : numpy.random.Generator
    view : make3d.sim.world.View
    mask : ndarray of shape (H, W), bool, optional
        Pixels to colour (default: all).
    horizon, zenith : (3,) float, optional
        Colours in [0, 1] at the horizon and straight up.

    Returns
    -------
    ndarray of shape (N, 3), float32 in [0, 1]
        The colours of the ``N`` pixels of ``mask``, in row-major order.
    """
    K = view.intrinsics
    if mask is None:
        mask = np.ones((K.height, K.width), bool)
    rows, cols = np.nonzero(mask)
    rays = np.stack([(cols - K.cx) / K.fx, (rows - K.cy) / K.fy, np.ones(len(rows))], 1)
    world = rays @ view.world_from_camera[:3, :3].T
    world /= np.linalg.norm(world, axis=1, keepdims=True)
    elev = np.clip(world[:, 2], 0.0, 1.0)[:, None]
    horizon = np.asarray(horizon if horizon is not None else (0.78, 0.84, 0.9), np.float32)
    zenith = np.asarray(zenith if zenith is not None else (0.32, 0.5, 0.82), np.float32)
    t = elev ** 0.6
    sky = (1 - t) * horizon + t * zenith
    cover = rng.uniform(0.0, 0.7)
    if cover > 0.05:
        size = 256
        noise = _cloud_noise(int(rng.integers(N_VARIANTS)), size)
        # project the rays onto a cloud layer: azimuth and 1/elevation as coordinates
        az = np.arctan2(world[:, 1], world[:, 0])
        u = ((az / (2 * np.pi)) * 4 * size).astype(np.int64) % size
        v = (np.clip(1.0 / np.maximum(world[:, 2], 0.02), 0, 60) * 6).astype(np.int64) % size
        c = noise[v, u][:, None]
        c = np.clip((c - (1 - cover)) / max(cover, 1e-3) * 1.6, 0, 1) * np.clip(elev * 8, 0, 1)
        sky = (1 - c) * sky + c * np.float32(rng.uniform(0.85, 0.98))
    return sky.astype(np.float32)


def add_tree(world, x, y, kind, height, width, *, bark=None, leaves=None, colours=None):
    """Add a tree (trunk and crown); returns the body ids.

    Parameters
    ----------
    world : SimWorld
    x, y : float
        Position on the ground (metres).
    kind : {"round", "conifer", "tall", "bush", "poplar"}
    height, width : float
        Overall height and crown width in metres.
    bark, leaves : ndarray (S, S, 3) uint8, optional
        Textures; flat colours when None.
    colours : ((4,), (4,)), optional
        Trunk and crown RGBA.

    Returns
    -------
    list of int
        pybullet body ids: the crown only for a bush, else trunk and crown.
    """
    trunk_rgba, crown_rgba = colours or ((0.42, 0.3, 0.2, 1), (0.2, 0.45, 0.15, 1))
    if bark is not None:
        trunk_rgba = (1, 1, 1, 1)
    if leaves is not None:
        crown_rgba = (1, 1, 1, 1)
    ids = []
    if kind == "bush":
        m = shapes.ellipsoid((width / 2, width / 2 * 0.9, height / 2), rings=6, segments=10, tile=0.8)
        ids.append(world.add(m, position=(x, y, height / 2 * 0.9), rgba=crown_rgba, texture=leaves))
        return ids
    trunk_r = max(0.05, 0.07 * width)
    if kind == "conifer":
        trunk_h = 0.25 * height
        crown = shapes.cone(width / 2, height - trunk_h * 0.8, segments=12, tile=1.0)
        crown_z = trunk_h * 0.8
    elif kind == "poplar":
        trunk_h = 0.2 * height
        crown = shapes.ellipsoid((width / 2, width / 2, (height - trunk_h) / 2), rings=8,
                                 segments=12, tile=1.0)
        crown_z = trunk_h + (height - trunk_h) / 2
    elif kind == "tall":  # bare trunk: a pole-like tree with a small crown
        trunk_h = 0.7 * height
        crown = shapes.ellipsoid((width / 2, width / 2, 0.3 * height / 2 + 0.3), rings=6,
                                 segments=10, tile=1.0)
        crown_z = trunk_h + 0.15 * height
        trunk_r *= 1.3
    else:  # round
        trunk_h = 0.4 * height
        crown = shapes.ellipsoid((width / 2, width / 2, (height - trunk_h) / 2 * 1.1), rings=8,
                                 segments=12, tile=1.0)
        crown_z = trunk_h + (height - trunk_h) / 2
    trunk = shapes.cylinder(trunk_r, trunk_h + 0.3, segments=8, tile=0.5, caps=False)
    ids.append(world.add(trunk, position=(x, y, 0), rgba=trunk_rgba, texture=bark))
    ids.append(world.add(crown, position=(x, y, crown_z), rgba=crown_rgba, texture=leaves))
    return ids


class OutdoorWorld(SimWorld):
    """Streets and parks: ground, road, buildings, trees, bushes, poles, walls, sky.

    Parameters
    ----------
    width, height, detail, render_mode, collision, near, far, texture_folder
        As :class:`make3d.sim.world.SimWorld`, whose constructor this class
        uses (render size in pixels, detail 1..8, clipping distances in
        metres, ...).

    Raises
    ------
    InvalidInputError, DependencyNotInstalled
        As :class:`make3d.sim.world.SimWorld`.

    Examples
    --------
    >>> with OutdoorWorld(64, 48) as w:  # doctest: +SKIP
    ...     view, info = w.reset(seed=0)
    """

    name = "outdoor"
    #: Body classes in ``labels["classes"]``.
    CLASSES = ("ground", "road", "building", "tree", "bush", "pole", "wall")

    def build_scene(self, options):
        rng, fl = self.np_random, self.flags
        self._classes = {c: [] for c in self.CLASSES}
        # camera: eye height, level or slightly tilted, looking along +x after a random yaw
        yaw = rng.uniform(-math.pi, math.pi)
        cam_h = rng.uniform(1.35, 1.8)
        pitch = math.radians(rng.uniform(-9, 5))
        roll = math.radians(rng.normal(0, 1.5))
        fov = rng.uniform(50, 70)
        self.intrinsics = self.camera_intrinsics(fov)
        fwd = np.array([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch),
                        math.sin(pitch)])
        self._yaw = yaw
        eye = np.array([0.0, 0.0, cam_h])
        T = look_at(eye, eye + fwd)
        c, s = math.cos(roll), math.sin(roll)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        T[:3, :3] = T[:3, :3] @ Rz
        self.world_from_camera = T

        def local(dx, dy):  # camera-heading frame (x forward, y left) to world
            cy, sy = math.cos(yaw), math.sin(yaw)
            return (cy * dx - sy * dy, sy * dx + cy * dy)

        tex = fl["ground_texture"]
        ground_kind = rng.choice(["grass", "grass", "gravel", "paving"])
        ground_col = {"grass": (0.3, 0.5, 0.2, 1), "gravel": (0.55, 0.52, 0.48, 1),
                      "paving": (0.6, 0.58, 0.55, 1)}[ground_kind]
        g = shapes.ground_disc(250.0, tile=float(rng.choice([1.25, 1.6, 2.0, 2.5])))
        self._classes["ground"].append(self.add(
            g, rgba=(1, 1, 1, 1) if tex else ground_col,
            texture=ground_kind if tex else None))
        # a road or path, crossing the view or running along it
        if rng.random() < 0.75:
            road_kind = rng.choice(["asphalt", "asphalt", "paving", "gravel"])
            w_road = rng.uniform(2.5, 9.0) if road_kind == "asphalt" else rng.uniform(1.5, 4)
            along = rng.random() < 0.5
            offset = rng.uniform(-6, 6) if along else rng.uniform(4, 25)
            road = shapes.quad_grid(400 if along else w_road, w_road if along else 400,
                                    cells=(400, 1) if along else (1, 400),
                                    tile=float(rng.choice([1.5, 2.0, 3.0])),
                                    z=0.02)
            dx, dy = (0.0, offset) if along else (offset, 0.0)
            px, py = local(dx, dy)
            col = (0.3, 0.3, 0.32, 1) if road_kind == "asphalt" else (0.6, 0.57, 0.52, 1)
            self._classes["road"].append(self.add(
                road, position=(px, py, 0), yaw=yaw, rgba=(1, 1, 1, 1) if tex else col,
                texture=road_kind if tex else None))
        placed = []  # (x_forward, y_left, radius) in the heading frame

        def free(dx, dy, r):
            if math.hypot(dx, dy) < r + 2.5:  # keep the camera out of everything
                return False
            return all(math.hypot(dx - a, dy - b) > r + q for a, b, q in placed)

        def spot(r, dmin, dmax, spread_deg, tries=30):
            for _ in range(tries):
                d = rng.uniform(dmin, dmax)
                a = math.radians(rng.uniform(-spread_deg, spread_deg))
                dx, dy = d * math.cos(a), d * math.sin(a)
                if free(dx, dy, r):
                    placed.append((dx, dy, r))
                    return local(dx, dy)
            return None

        otex = fl["object_texture"]
        # buildings
        n_build = int(rng.integers(0, 7)) if fl["kinds"] else int(rng.integers(0, 3))
        for _ in range(n_build):
            w = rng.uniform(6, 30) if fl["sizes"] else 14.0
            d = rng.uniform(6, 18) if fl["sizes"] else 10.0
            h = rng.uniform(4, 28) if fl["sizes"] else 10.0
            xy = spot(0.5 * math.hypot(w, d), 10, 90, 70)
            if xy is None:
                continue
            byaw = yaw + rng.choice([0.0, math.pi / 2]) + rng.normal(0, 0.25)
            if otex:
                img = pooled_facade(max(1, int(h / 3.2)), max(1, int(w / 3.5)),
                                    int(rng.integers(N_VARIANTS)))
                rgba = (1, 1, 1, 1)
            else:
                img = None
                rgba = tuple(np.r_[rng.uniform(0.4, 0.85, 3), 1.0]) if fl["kinds"] else (0.7, 0.65, 0.6, 1)
            m = shapes.box((w / 2, d / 2, h / 2), tile=None)
            self._classes["building"].append(
                self.add(m, position=(xy[0], xy[1], h / 2), yaw=byaw, rgba=rgba, texture=img))
        # trees and bushes
        kinds = ["round", "conifer", "poplar", "tall", "bush"] if fl["kinds"] else ["round"]
        n_tree = int(rng.integers(4, 25)) if fl["dense"] else int(rng.integers(2, 10))
        bark = pooled_texture("bark", int(rng.integers(N_VARIANTS))) if otex else None
        leaves = ([pooled_texture("foliage", int(v)) for v in rng.integers(N_VARIANTS, size=2)]
                  if otex else [None])
        for _ in range(n_tree):
            kind = kinds[int(rng.integers(len(kinds)))]
            if kind == "bush":
                h, wd = (rng.uniform(0.5, 2.0), rng.uniform(0.8, 3.0)) if fl["sizes"] else (1.2, 1.6)
            else:
                h, wd = (rng.uniform(3, 16), rng.uniform(1.5, 7)) if fl["sizes"] else (8.0, 4.0)
            xy = spot(wd / 2, 3.5, 70, 60)
            if xy is None:
                continue
            crown = (tuple(np.r_[np.array([0.2, 0.45, 0.15]) * rng.uniform(0.6, 1.3), 1.0])
                     if fl["kinds"] else (0.2, 0.45, 0.15, 1))
            ids = add_tree(self, xy[0], xy[1], kind, h, wd, bark=bark,
                           leaves=leaves[int(rng.integers(len(leaves)))],
                           colours=((0.42, 0.3, 0.2, 1), crown))
            self._classes["bush" if kind == "bush" else "tree"].extend(ids)
        # poles and walls
        if fl["kinds"]:
            for _ in range(int(rng.integers(0, 6))):
                h = rng.uniform(3, 9)
                xy = spot(0.3, 4, 40, 50)
                if xy is not None:
                    col = tuple(np.r_[rng.uniform(0.2, 0.6, 3), 1.0])
                    self._classes["pole"].append(self.add(
                        shapes.cylinder(rng.uniform(0.06, 0.15), h, segments=8), position=(*xy, 0),
                        rgba=col))
            for _ in range(int(rng.integers(0, 3))):
                L, h = rng.uniform(4, 25), rng.uniform(0.6, 2.5)
                xy = spot(L / 2, 5, 40, 50)
                if xy is not None:
                    img = rng.choice(["brick", "plaster"]) if otex else None
                    self._classes["wall"].append(self.add(
                        shapes.box((L / 2, 0.15, h / 2), tile=1.2), position=(xy[0], xy[1], h / 2),
                        yaw=yaw + rng.uniform(-math.pi, math.pi),
                        rgba=(1, 1, 1, 1) if img is not None else (0.65, 0.55, 0.5, 1), texture=img))
        if fl["lighting"]:
            self.light = self.random_light()
            self.exposure = (float(rng.uniform(0.85, 1.2)), float(rng.uniform(0.85, 1.15)))
        else:
            self.light = {"direction": [0.4, 0.3, 0.87], "ambient": 0.6, "diffuse": 0.5,
                          "specular": 0.05, "distance": 100.0}
        self.shadow = fl["shadows"]
        self._sky_seed = int(rng.integers(1 << 31))
        self._sky_colours = (np.clip(np.array([0.78, 0.84, 0.9]) + rng.normal(0, 0.04, 3), 0, 1),
                             np.clip(np.array([0.32, 0.5, 0.82]) + rng.normal(0, 0.06, 3), 0, 1))

    def finish_view(self, view):
        sky = view.seg < 0
        if sky.any():
            s = sky_image(np.random.default_rng(self._sky_seed), view, sky, *self._sky_colours)
            view.rgb[sky] = np.rint(s * 255.0).astype(np.uint8)
        self.apply_exposure(view)

    def view_labels(self, view):
        return {"sky_fraction": float((view.seg < 0).mean()),
                "classes": {k: v for k, v in self._classes.items() if v},
                "background": "sky"}
