"""``indoor``: rooms and corridors with doors, windows and furniture.

A room (3-12 m across) with floor, walls and ceiling; often a corridor
leaving it through an open doorway; closed doors and windows set into the
walls (as boxes in wall openings); furniture built from boxes -- tables and
chairs, shelves with books, sofas, beds, cabinets -- against the walls or
free-standing.  The camera stands at eye height inside, level or slightly
tilted, looking at a wall 2-12 m away, as people photograph rooms.

TinyRenderer's single light is directional and casts shadows from outside the
scene, so a ceiling would put every room in shadow: this world never renders
shadows (the ``shadows`` detail flag is ignored).

Labels of a view: ``classes`` (class -> body ids), ``rooms`` (interior
rectangles ``[x0, y0, x1, y1]`` and height, metres), ``doors`` (body,
``state`` "open" / "closed", ``centre`` of the opening, ``width``,
``height``, ``hinge`` point, ``angle`` of the leaf in radians), ``windows``
(body, centre, width, height), ``camera_room`` (index into ``rooms``) and
``wall_distance`` (metres from the camera to the wall it faces, along the
horizontal view direction).
"""

import math

import numpy as np

from make3d.sim import shapes
from make3d.sim.camera import look_at
from make3d.sim.shapes import slab
from make3d.sim.world import SimWorld

__all__ = ["IndoorWorld", "wall_with_openings", "FURNITURE"]

#: Furniture kinds this world builds.
FURNITURE = ("table", "chair", "shelf", "sofa", "bed", "cabinet")

WALL_T = 0.12


def _box_at(half, centre):
    return slab(half, tile=0.5, centre=centre)


def _yaw_matrix(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _move(mesh, R, t):
    return shapes.Mesh(mesh.vertices @ R.T + np.asarray(t, np.float64), mesh.indices, mesh.uvs,
                       mesh.normals @ R.T)


def wall_with_openings(length, height, openings, thickness=WALL_T, *, tile=1.0):
    """A straight wall along x (centred on the origin, thickness along y) with rectangular holes.

    Parameters
    ----------
    length, height : float
        Metres.
    openings : sequence of (centre, width, bottom, top)
        Holes: ``centre`` along the wall from its middle, ``bottom`` and
        ``top`` heights (0 for a door).  They must not overlap.
    thickness : float
    tile : float
        Metres per texture repeat.

    Returns
    -------
    Mesh
        Boxes for the solid parts: between the holes, above them (lintels)
        and below them (sills), their faces split into cells of <= 0.5 m.

    Examples
    --------
    >>> wall = wall_with_openings(4.0, 2.5, [(0.0, 1.0, 0.0, 2.0)])  # two sides + a lintel
    >>> float(wall.vertices[:, 0].max()), float(wall.vertices[:, 2].max())
    (2.0, 2.5)
    """
    pieces = []
    half_t = thickness / 2
    edges = [-length / 2]
    for c, w, b, t in sorted(openings):
        edges += [c - w / 2, c + w / 2]
        if t < height - 1e-6:
            pieces.append(((w / 2, half_t, (height - t) / 2), (c, 0, (t + height) / 2)))
        if b > 1e-6:
            pieces.append(((w / 2, half_t, b / 2), (c, 0, b / 2)))
    edges.append(length / 2)
    for a, b in zip(edges[0::2], edges[1::2]):
        if b - a > 1e-6:
            pieces.append((((b - a) / 2, half_t, height / 2), ((a + b) / 2, 0, height / 2)))
    meshes = []
    for half, centre in pieces:
        meshes.append(slab(half, tile=tile, centre=centre))  # the texture continues along
    return shapes.merge(meshes)


class _Plan:
    """Rectangles taken on the floor plan (axis-aligned), to place things without overlap."""

    def __init__(self):
        self.rects = []

    def free(self, x0, y0, x1, y1, gap=0.05):
        return all(x1 + gap <= a or x0 - gap >= c or y1 + gap <= b or y0 - gap >= d
                   for a, b, c, d in self.rects)

    def take(self, x0, y0, x1, y1):
        self.rects.append((x0, y0, x1, y1))


class IndoorWorld(SimWorld):
    """Rooms and corridors: floor, walls, ceiling, doors, windows and furniture.

    Options: ``corridor`` (bool, force a corridor or none), ``in_corridor``
    (bool, put the camera in the corridor).  Detail flags: ``kinds``
    (several furniture kinds, corridors, windows), ``sizes``, ``dense`` (more
    furniture), ``object_texture`` (wood and fabric on furniture),
    ``ground_texture`` (floor, wall and ceiling materials), ``lighting``.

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

    Examples
    --------
    >>> with IndoorWorld(64, 48) as w:  # doctest: +SKIP
    ...     view, info = w.reset(seed=0)
    """

    name = "indoor"
    CLASSES = ("floor", "ceiling", "wall", "door", "window") + FURNITURE + ("books",)

    def build_scene(self, options):
        rng, fl = self.np_random, self.flags
        self._classes = {c: [] for c in self.CLASSES}
        self._rooms, self._doors, self._windows = [], [], []
        tex = fl["ground_texture"]
        self._otex = fl["object_texture"]
        H = rng.uniform(2.4, 3.2) if fl["sizes"] else 2.7
        Lx = rng.uniform(3.5, 12.0) if fl["sizes"] else 6.0
        Ly = rng.uniform(3.0, 9.0) if fl["sizes"] else 4.5
        x0, y0, x1, y1 = -Lx / 2, -Ly / 2, Lx / 2, Ly / 2
        corridor = options.get("corridor")
        if corridor is None:
            corridor = fl["kinds"] and rng.random() < 0.5
        self._plan = _Plan()
        wall_rgba = (1, 1, 1, 1) if tex else tuple(np.r_[rng.uniform(0.6, 0.92, 3), 1.0])
        floor_kind = ("wood", "tiles", "carpet")[int(rng.integers(3))] if tex else None
        floor_rgba = (1, 1, 1, 1) if tex else tuple(np.r_[rng.uniform(0.3, 0.7, 3), 1.0])
        ceil_rgba = (1, 1, 1, 1) if tex else (0.9, 0.9, 0.88, 1)
        # openings per wall: name -> list of (centre, width, bottom, top)
        openings = {"south": [], "north": [], "west": [], "east": []}
        lengths = {"south": Lx, "north": Lx, "west": Ly, "east": Ly}
        corridor_rect = None
        self._doorway = None
        if corridor:
            cw = rng.uniform(1.4, 2.4)
            cl = rng.uniform(5.0, 14.0)
            xd = rng.uniform(x0 + cw / 2 + 0.2, x1 - cw / 2 - 0.2) if Lx > cw + 0.5 else 0.0
            dw = min(cw - 0.3, rng.uniform(0.9, 1.4))
            dh = min(H - 0.2, rng.uniform(2.0, 2.3))
            openings["north"].append((xd, dw, 0.0, dh))
            corridor_rect = (xd - cw / 2, y1 + WALL_T, xd + cw / 2, y1 + WALL_T + cl)
            self._doorway = (xd, dw, (x0, y0, x1, y1), corridor_rect)
            self._plan.take(xd - dw - 0.1, y1 - dw - 0.2, xd + dw + 0.1, y1)
            self._open_door(xd, y1, dw, dh, leaf=fl["kinds"] and rng.random() < 0.7)
        # closed doors and windows on the room's walls
        n_doors = int(rng.integers(0, 3)) if fl["kinds"] else int(rng.integers(0, 2))
        n_windows = int(rng.integers(0, 4)) if fl["kinds"] else 0
        for kind in ["door"] * n_doors + ["window"] * n_windows:
            wall = ["south", "north", "west", "east"][int(rng.integers(4))]
            L = lengths[wall]
            w = rng.uniform(0.8, 1.0) if kind == "door" else rng.uniform(0.8, 2.0)
            b, t = (0.0, min(H - 0.2, rng.uniform(2.0, 2.15))) if kind == "door" else (
                rng.uniform(0.75, 1.0), min(H - 0.25, rng.uniform(1.9, 2.3)))
            for _try in range(10):
                c = rng.uniform(-L / 2 + w / 2 + 0.25, L / 2 - w / 2 - 0.25)
                if all(abs(c - oc) > (w + ow) / 2 + 0.3 for oc, ow, _, _ in openings[wall]):
                    openings[wall].append((c, w, b, t))
                    self._add_fill(kind, wall, c, w, b, t, (x0, y0, x1, y1))
                    break
        # the room
        self._add_room((x0, y0, x1, y1), H, openings, wall_rgba, floor_kind, floor_rgba, ceil_rgba,
                       tex)
        self._rooms.append({"rect": [x0, y0, x1, y1], "height": H})
        if corridor_rect is not None:
            cx0, cy0, cx1, cy1 = corridor_rect
            # its south end is the room's north wall (with the doorway)
            self._add_room(corridor_rect, H, {"south": None, "north": [], "west": [], "east": []},
                           wall_rgba, floor_kind, floor_rgba, ceil_rgba, tex, skip=("south",))
            self._rooms.append({"rect": [cx0, cy0, cx1, cy1], "height": H})
            # the doorway's floor and head (the wall thickness between room and corridor)
            xd, dw = openings["north"][0][0], openings["north"][0][1]
            self._classes["floor"].append(self.add(
                shapes.box((dw / 2, WALL_T / 2, 0.01)), position=(xd, y1 + WALL_T / 2, -0.01),
                rgba=floor_rgba if not tex else (0.6, 0.5, 0.4, 1)))
        # camera (chosen before furniture so that furniture keeps clear of it)
        in_corridor = options.get("in_corridor")
        if in_corridor is None:
            in_corridor = corridor_rect is not None and rng.random() < 0.3
        if in_corridor and corridor_rect is None:
            in_corridor = False
        self._place_camera(corridor_rect if in_corridor else (x0, y0, x1, y1), rng)
        self._camera_room = 1 if in_corridor else 0
        # furniture
        self._furnish((x0, y0, x1, y1), rng)
        if fl["lighting"]:
            self.light = self.random_light()
            self.light["ambient"] = float(rng.uniform(0.55, 0.8))
            self.exposure = (float(rng.uniform(0.85, 1.25)), float(rng.uniform(0.85, 1.15)))
        else:
            self.light = {"direction": [0.3, -0.4, 0.86], "ambient": 0.65, "diffuse": 0.45,
                          "specular": 0.05, "distance": 100.0}
        self.shadow = False

    # ------------------------------------------------------------------ structure

    def _add_room(self, rect, H, openings, wall_rgba, floor_kind, floor_rgba, ceil_rgba, tex,
                  skip=()):
        x0, y0, x1, y1 = rect
        Lx, Ly = x1 - x0, y1 - y0
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        cells = (max(1, int(Lx / 0.5)), max(1, int(Ly / 0.5)))
        self._classes["floor"].append(self.add(
            shapes.quad_grid(round(Lx, 4), round(Ly, 4), cells=cells, tile=0.8),
            position=(cx, cy, 0), rgba=floor_rgba, texture=floor_kind))
        self._classes["ceiling"].append(self.add(
            slab((Lx / 2 + WALL_T, Ly / 2 + WALL_T, 0.03), tile=1.5),
            position=(cx, cy, H + 0.03), rgba=ceil_rgba, texture="plaster" if tex else None))
        walls = []
        t = WALL_T
        # (name, length, centre, yaw): x-walls run the full width plus the corners
        spec = [("south", Lx + 2 * t, (cx, y0 - t / 2), 0.0), ("north", Lx + 2 * t, (cx, y1 + t / 2), 0.0),
                ("west", Ly, (x0 - t / 2, cy), math.pi / 2), ("east", Ly, (x1 + t / 2, cy), math.pi / 2)]
        for name, L, (wx, wy), yaw in spec:
            if name in skip:
                continue
            ops = openings.get(name) or []
            m = wall_with_openings(L, H, ops, t, tile=1.0)
            walls.append(_move(m, _yaw_matrix(yaw), (wx, wy, 0)))
        self._classes["wall"].append(self.add(shapes.merge(walls), rgba=wall_rgba,
                                              texture="plaster" if tex else None))

    def _wall_frame(self, wall, rect):
        """Origin (middle of the wall's inner face) and axes (along, inward) of a room wall."""
        x0, y0, x1, y1 = rect
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        return {"south": ((cx, y0), (1, 0), (0, 1)), "north": ((cx, y1), (1, 0), (0, -1)),
                "west": ((x0, cy), (0, 1), (1, 0)), "east": ((x1, cy), (0, 1), (-1, 0))}[wall]

    def _add_fill(self, kind, wall, c, w, b, t, rect):
        """A closed door leaf or a window (pane and frame) in an opening of a room wall."""
        rng = self.np_random
        (ox, oy), (ax, ay), (nx, ny) = self._wall_frame(wall, rect)
        along = np.array([ax, ay, 0.0])
        inward = np.array([nx, ny, 0.0])
        centre = np.array([ox, oy, 0.0]) + c * along - inward * WALL_T / 2
        yaw = math.atan2(ay, ax)
        R = _yaw_matrix(yaw)
        if kind == "door":
            leaf_col = (1, 1, 1, 1) if self._otex else tuple(np.r_[rng.uniform(0.3, 0.9, 3), 1.0])
            hinge_side = 1 if rng.random() < 0.5 else -1
            parts = [_box_at((w / 2 - 0.01, 0.022, (t - 0.01) / 2), (0, 0, (t - 0.01) / 2))]
            # a lever handle on both faces, on the latch side
            hx = -hinge_side * (w / 2 - 0.09)
            for sy in (-1, 1):
                parts.append(_box_at((0.02, 0.025, 0.02), (hx, sy * 0.045, 1.0)))
                parts.append(_box_at((0.06, 0.012, 0.01), (hx + hinge_side * 0.05, sy * 0.07, 1.0)))
            body = self.add(_move(shapes.merge(parts), R, centre), rgba=leaf_col,
                            texture="wood" if self._otex else None)
            # Door stops (3 cm strips in the jambs and the head, on both sides of the leaf)
            # and a threshold flush with the floor: they close the leaf's 1 cm clearance,
            # through which the renderer saw out of the room (1-47 NaN pixels per view).
            s, ht = 0.03, WALL_T / 2
            depth = (ht - 0.022) / 2
            stops = [_box_at((w / 2, ht, 0.01), (0, 0, -0.01))]            # threshold
            for sy in (-1, 1):
                y = sy * (0.022 + depth)
                stops += [_box_at((s / 2, depth, t / 2), (sx * (w / 2 - s / 2), y, t / 2))
                          for sx in (-1, 1)]
                stops.append(_box_at((w / 2, depth, s / 2), (0, y, t - s / 2)))
            frame = self.add(_move(shapes.merge(stops), R, centre), rgba=(0.92, 0.92, 0.9, 1))
            self._classes["door"] += [body, frame]
            hinge = centre + along * hinge_side * w / 2
            self._doors.append({"body": int(body), "state": "closed",
                                "centre": (centre + [0, 0, t / 2]).round(4).tolist(), "width": w,
                                "height": t, "hinge": hinge.round(4).tolist(), "angle": 0.0})
            # keep the door's swing free
            p0 = np.array([ox, oy]) + c * np.array([ax, ay])
            q = [p0 + s * (w / 2 + 0.1) * np.array([ax, ay]) + f * 1.1 * np.array([nx, ny])
                 for s in (-1, 1) for f in (0, 1)]
            q = np.array(q)
            self._plan.take(q[:, 0].min(), q[:, 1].min(), q[:, 0].max(), q[:, 1].max())
        else:
            glass = tuple(np.r_[np.clip(np.array([0.7, 0.82, 0.92]) + rng.normal(0, 0.05, 3), 0, 1),
                                1.0])
            hgt = t - b
            pane = _box_at((w / 2, 0.008, hgt / 2), (0, 0, b + hgt / 2))
            f, d = 0.04, 0.05
            frame = [_box_at((w / 2, d, f / 2), (0, 0, b + f / 2)),
                     _box_at((w / 2, d, f / 2), (0, 0, t - f / 2)),
                     _box_at((f / 2, d, hgt / 2), (-w / 2 + f / 2, 0, b + hgt / 2)),
                     _box_at((f / 2, d, hgt / 2), (w / 2 - f / 2, 0, b + hgt / 2)),
                     _box_at((f / 4, d * 0.8, hgt / 2), (0, 0, b + hgt / 2))]
            body = self.add(_move(pane, R, centre), rgba=glass)
            frame_body = self.add(_move(shapes.merge(frame), R, centre),
                                  rgba=(0.92, 0.92, 0.9, 1))
            self._classes["window"] += [body, frame_body]
            self._windows.append({"body": int(body), "frame": int(frame_body),
                                  "centre": (centre + [0, 0, b + hgt / 2]).round(4).tolist(),
                                  "width": w, "height": hgt})

    def _open_door(self, xd, y1, dw, dh, leaf):
        """The doorway to the corridor (in the room's north wall), its leaf swung into the room."""
        rng = self.np_random
        entry = {"body": None, "state": "open", "centre": [round(xd, 4), round(y1 + WALL_T / 2, 4),
                                                           round(dh / 2, 4)],
                 "width": dw, "height": dh, "hinge": None, "angle": None}
        if leaf:
            hs = 1 if rng.random() < 0.5 else -1
            a = rng.uniform(math.radians(70), math.radians(100))
            hinge = np.array([xd + hs * dw / 2, y1 - 0.03, 0.0])
            e = np.array([-hs * math.cos(a), -math.sin(a), 0.0])
            leaf_w = dw - 0.02
            centre = hinge + e * leaf_w / 2
            R = _yaw_matrix(math.atan2(e[1], e[0]))
            col = (1, 1, 1, 1) if self._otex else tuple(np.r_[rng.uniform(0.3, 0.9, 3), 1.0])
            mesh = _box_at((leaf_w / 2, 0.022, (dh - 0.01) / 2), (0, 0, (dh - 0.01) / 2))
            body = self.add(_move(mesh, R, centre), rgba=col, texture="wood" if self._otex else None)
            self._classes["door"].append(body)
            entry.update(body=int(body), hinge=hinge.round(4).tolist(), angle=round(a, 4))
        self._doors.append(entry)

    def _place_camera(self, rect, rng):
        x0, y0, x1, y1 = rect
        m = 0.45
        # candidate spots and headings that face a wall 2-12 m away; half the time the one
        # that sees furthest across the room (more of it in view), else the first
        wide = rng.random() < 0.5
        found, fallback = [], None
        for _ in range(40):
            if rng.random() < 0.75:  # back to a wall, looking into the room
                wall = ("south", "north", "west", "east")[int(rng.integers(4))]
                (ox, oy), (ax, ay), (nx, ny) = self._wall_frame(wall, rect)
                L = (x1 - x0) if wall in ("south", "north") else (y1 - y0)
                s, off = rng.uniform(-0.45, 0.45) * L, rng.uniform(0.5, 1.5)
                cx = float(np.clip(ox + s * ax + off * nx, x0 + m, x1 - m))
                cy = float(np.clip(oy + s * ay + off * ny, y0 + m, y1 - m))
                yaw = math.atan2(ny, nx) + math.radians(rng.uniform(-50, 50))
            else:
                cx, cy = rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m)
                yaw = rng.uniform(-math.pi, math.pi)
            dist = self._sight_distance(rect, cx, cy, yaw)
            if not self._plan.free(cx - 0.35, cy - 0.35, cx + 0.35, cy + 0.35, 0.0):
                continue
            if 2.0 <= dist <= 12.0:
                found.append((cx, cy, yaw, dist))
                if not wide or len(found) == 8:
                    break
            elif fallback is None or abs(dist - 4.0) < abs(fallback[3] - 4.0):
                fallback = (cx, cy, yaw, dist)
        if found:
            best = max(found, key=lambda c: c[3])
        else:
            best = fallback or ((x0 + x1) / 2, (y0 + y1) / 2, 0.0,
                                self._sight_distance(rect, (x0 + x1) / 2, (y0 + y1) / 2, 0.0))
        cx, cy, yaw, dist = best
        h = rng.uniform(1.3, 1.8) if self.flags["sizes"] else 1.55
        pitch = math.radians(rng.uniform(-12, 5))
        roll = math.radians(rng.normal(0, 1.5))
        eye = np.array([cx, cy, h])
        fwd = np.array([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch),
                        math.sin(pitch)])
        T = look_at(eye, eye + fwd)
        c, s = math.cos(roll), math.sin(roll)
        T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        self.world_from_camera = T
        self.intrinsics = self.camera_intrinsics(rng.uniform(50, 70))
        self._wall_distance = float(dist)
        self._plan.take(cx - 0.5, cy - 0.5, cx + 0.5, cy + 0.5)
        # keep the view's first metres free of furniture too
        for step, half in ((0.6, 0.35), (1.2, 0.55), (1.8, 0.75)):
            ax, ay = eye[:2] + step * np.array([math.cos(yaw), math.sin(yaw)])
            self._plan.take(ax - half, ay - half, ax + half, ay + half)

    def _sight_distance(self, rect, cx, cy, yaw):
        """Distance along a level heading to the wall it meets, on through the corridor's doorway."""
        t = self._exit_distance(rect, cx, cy, yaw)
        if self._doorway is None:
            return t
        xd, dw, room, corr = self._doorway
        dx, dy = math.cos(yaw), math.sin(yaw)
        ex, ey = cx + t * dx, cy + t * dy
        if abs(ex - xd) >= dw / 2:
            return t
        s = WALL_T / abs(dy) if abs(dy) > 1e-9 else math.inf
        if rect == room and dy > 0 and abs(ey - room[3]) < 1e-6:
            return t + s + self._exit_distance(corr, ex + s * dx, corr[1], yaw)
        if rect == corr and dy < 0 and abs(ey - corr[1]) < 1e-6:
            return t + s + self._exit_distance(room, ex + s * dx, room[3], yaw)
        return t

    @staticmethod
    def _exit_distance(rect, cx, cy, yaw):
        x0, y0, x1, y1 = rect
        dx, dy = math.cos(yaw), math.sin(yaw)
        ts = []
        if dx > 1e-9:
            ts.append((x1 - cx) / dx)
        elif dx < -1e-9:
            ts.append((x0 - cx) / dx)
        if dy > 1e-9:
            ts.append((y1 - cy) / dy)
        elif dy < -1e-9:
            ts.append((y0 - cy) / dy)
        return min(ts)

    # ------------------------------------------------------------------ furniture

    def _furnish(self, rect, rng):
        fl = self.flags
        x0, y0, x1, y1 = rect
        area = (x1 - x0) * (y1 - y0)
        n = int(rng.integers(2, 5) + area / (8 if fl["dense"] else 16))
        kinds = list(FURNITURE) if fl["kinds"] else ["cabinet"]
        walls = ["south", "north", "west", "east"]
        for _ in range(n):
            kind = kinds[int(rng.integers(len(kinds)))]
            w, d, build = self._furniture(kind, rng)
            free_standing = kind in ("table", "chair") and rng.random() < 0.7
            for _try in range(25):
                if free_standing:
                    yaw = float(rng.integers(4)) * math.pi / 2
                    px, py = rng.uniform(x0 + 0.6, x1 - 0.6), rng.uniform(y0 + 0.6, y1 - 0.6)
                else:
                    wall = walls[int(rng.integers(4))]
                    (ox, oy), (ax, ay), (nx, ny) = self._wall_frame(wall, rect)
                    L = (x1 - x0) if wall in ("south", "north") else (y1 - y0)
                    if L < w + 0.2:
                        continue
                    s = rng.uniform(-L / 2 + w / 2 + 0.05, L / 2 - w / 2 - 0.05)
                    px = ox + s * ax + nx * (d / 2 + 0.02)
                    py = oy + s * ay + ny * (d / 2 + 0.02)
                    yaw = math.atan2(-ny, -nx) - math.pi / 2  # local +y (the back) to the wall
                R = _yaw_matrix(yaw)
                hx, hy = np.abs(R[:2, :2]) @ np.array([w / 2, d / 2])
                box = (px - hx, py - hy, px + hx, py + hy)
                inside = box[0] >= x0 - 1e-6 and box[1] >= y0 - 1e-6 and box[2] <= x1 + 1e-6 \
                    and box[3] <= y1 + 1e-6
                if inside and self._plan.free(*box):
                    self._plan.take(*box)
                    for cls, mesh, rgba, texture in build:
                        self._classes[cls].append(self.add(_move(mesh, R, (px, py, 0)), rgba=rgba,
                                                           texture=texture))
                    break

    def _furniture(self, kind, rng):
        """Footprint (w along local x, d along local y; back at +y) and parts of one piece."""
        sz = self.flags["sizes"]
        otex = self._otex

        def u(a, b, typical):
            return rng.uniform(a, b) if sz else typical

        wood_rgba = (1, 1, 1, 1) if otex else tuple(
            np.r_[np.array([0.55, 0.38, 0.22]) * rng.uniform(0.6, 1.4), 1.0].clip(0, 1))
        wood_tex = "wood" if otex else None
        fabric_rgba = tuple(np.r_[rng.uniform(0.15, 0.8, 3), 1.0])
        fabric_tex = "carpet" if otex else None
        paint = tuple(np.r_[rng.uniform(0.3, 0.95, 3), 1.0])
        if kind == "table":
            w, d, h = u(0.8, 1.8, 1.2), u(0.6, 1.0, 0.8), u(0.72, 0.78, 0.75)
            parts = [_box_at((w / 2, d / 2, 0.02), (0, 0, h - 0.02))]
            parts += [_box_at((0.025, 0.025, (h - 0.04) / 2),
                              (sx * (w / 2 - 0.05), sy * (d / 2 - 0.05), (h - 0.04) / 2))
                      for sx in (-1, 1) for sy in (-1, 1)]
            return w, d, [("table", shapes.merge(parts), wood_rgba, wood_tex)]
        if kind == "chair":
            w, d, hs, hb = u(0.42, 0.5, 0.45), u(0.42, 0.5, 0.45), u(0.43, 0.47, 0.45), u(0.8, 1.0, 0.9)
            parts = [_box_at((w / 2, d / 2, 0.02), (0, 0, hs - 0.02)),
                     _box_at((w / 2, 0.02, (hb - hs) / 2), (0, d / 2 - 0.02, (hb + hs) / 2))]
            parts += [_box_at((0.02, 0.02, (hs - 0.04) / 2),
                              (sx * (w / 2 - 0.03), sy * (d / 2 - 0.03), (hs - 0.04) / 2))
                      for sx in (-1, 1) for sy in (-1, 1)]
            return w, d, [("chair", shapes.merge(parts), wood_rgba, wood_tex)]
        if kind == "shelf":
            w, d, h = u(0.6, 1.5, 1.0), u(0.28, 0.4, 0.33), u(1.2, 2.2, 1.8)
            n = max(2, int(h / 0.38))
            b = 0.02
            parts = [_box_at((b / 2, d / 2, h / 2), (sx * (w / 2 - b / 2), 0, h / 2)) for sx in (-1, 1)]
            parts.append(_box_at((w / 2, 0.006, h / 2), (0, d / 2 - 0.006, h / 2)))
            levels = np.linspace(0.05, h - b / 2, n + 1)
            parts += [_box_at((w / 2 - b, d / 2 - 0.012, b / 2), (0, -0.006, z)) for z in levels]
            books = []
            for z0, z1 in zip(levels[:-1], levels[1:]):
                x = -w / 2 + b + 0.01
                while x < w / 2 - b - 0.05 and rng.random() < 0.93:
                    bw = rng.uniform(0.015, 0.05)
                    bh = min(rng.uniform(0.15, 0.3), z1 - z0 - b - 0.02)
                    bd = rng.uniform(0.15, d - 0.04)
                    if bh > 0.05:
                        books.append(_box_at((bw / 2, bd / 2, bh / 2),
                                             (x + bw / 2, d / 2 - 0.014 - bd / 2, z0 + b / 2 + bh / 2)))
                    x += bw + rng.uniform(0.0, 0.03)
            out = [("shelf", shapes.merge(parts), wood_rgba, wood_tex)]
            if books:
                out.append(("books", shapes.merge(books), tuple(np.r_[rng.uniform(0.1, 0.8, 3), 1.0]),
                            None))
            return w, d, out
        if kind == "sofa":
            w, d = u(1.5, 2.4, 2.0), u(0.8, 1.0, 0.9)
            hseat, hback, arm = u(0.4, 0.46, 0.43), u(0.75, 0.95, 0.85), u(0.12, 0.22, 0.16)
            parts = [_box_at((w / 2 - arm, d / 2 - 0.1, hseat / 2), (0, -0.1, hseat / 2)),
                     _box_at((w / 2, 0.1, hback / 2), (0, d / 2 - 0.1, hback / 2))]
            parts += [_box_at((arm / 2, d / 2, 0.3), (sx * (w / 2 - arm / 2), 0, 0.3)) for sx in (-1, 1)]
            return w, d, [("sofa", shapes.merge(parts), fabric_rgba if not otex else (1, 1, 1, 1),
                           fabric_tex)]
        if kind == "bed":
            w, d = u(0.9, 1.8, 1.4), u(1.95, 2.15, 2.05)
            head = u(0.45, 0.6, 0.5)
            frame = [_box_at((w / 2, d / 2, 0.15), (0, 0, 0.15)),
                     _box_at((w / 2, 0.03, head), (0, d / 2 - 0.03, head))]
            mattress = _box_at((w / 2 - 0.03, d / 2 - 0.08, 0.1), (0, -0.04, 0.4))
            pillow = _box_at((min(0.35, w / 2 - 0.1), 0.2, 0.06), (0, d / 2 - 0.32, 0.55))
            return w, d, [("bed", shapes.merge(frame), wood_rgba, wood_tex),
                          ("bed", mattress, fabric_rgba if not otex else (1, 1, 1, 1), fabric_tex),
                          ("bed", pillow, (0.93, 0.93, 0.9, 1), None)]
        # cabinet: a body with drawer or door fronts and handles
        w, d, h = u(0.5, 1.2, 0.8), u(0.4, 0.6, 0.5), u(0.8, 2.0, 1.0)
        parts = [_box_at((w / 2, d / 2 - 0.01, h / 2), (0, 0.01, h / 2))]
        fronts = []
        n = max(1, int(h / 0.35)) if rng.random() < 0.6 else 1
        cols = 1 if n > 1 else 2
        zs = np.linspace(0.05, h - 0.02, n + 1)
        for za, zb in zip(zs[:-1], zs[1:]):
            for k in range(cols):
                fw = (w - 0.03) / cols
                fx = -w / 2 + 0.015 + fw * (k + 0.5)
                fronts.append(_box_at((fw / 2 - 0.006, 0.01, (zb - za) / 2 - 0.006),
                                      (fx, -d / 2 + 0.005, (za + zb) / 2)))
                hz = (za + zb) / 2 if n > 1 else min(zb - 0.1, 1.0)
                hxp = fx if n > 1 else fx + (fw / 2 - 0.06) * (1 if k == 0 else -1)
                fronts.append(_box_at((0.04 if n > 1 else 0.01, 0.012, 0.01 if n > 1 else 0.05),
                                      (hxp, -d / 2 - 0.012, hz)))
        return w, d, [("cabinet", shapes.merge(parts), paint if not otex else wood_rgba,
                       wood_tex), ("cabinet", shapes.merge(fronts), paint, None)]

    # ------------------------------------------------------------------ labels

    def view_labels(self, view):
        return {"classes": {k: v for k, v in self._classes.items() if v},
                "rooms": [{"rect": [round(float(v), 4) for v in r["rect"]],
                           "height": round(float(r["height"]), 4)} for r in self._rooms],
                "doors": self._doors, "windows": self._windows,
                "camera_room": self._camera_room,
                "wall_distance": round(self._wall_distance, 4),
                "background": None}
