"""``door``: a wall with a hinged door and a turnable handle, or an elevator button panel.

The robot that opens doors (the seed's §6.6) needs the visual keypoints of
its Table 6.5: for a door handle its location, axis of rotation, length and
type (left-turn, right-turn lever, or knob); for an elevator button its
location and the normal of the surface.  This world renders such scenes with
exact keypoints:

* ``kind="door"`` -- a wall with one door (sometimes a pair) in a frame.
  Each door is a pybullet multibody: a fixed base on the hinge line, the
  leaf on revolute joint 0 (vertical axis) and the handle as a child link on
  revolute joint 1 (axis along the door's outward normal), with joint limits,
  so a robot can turn the handle and swing the door.  Handle types follow
  the seed: a right-turn lever (``"lever-right"``) has its axis at its left
  end and points right, and turns clockwise seen from the front; a
  ``"lever-left"`` is its mirror image; a ``"knob"`` turns either way.
  Levers point towards the hinge, as fitted doors' do.
* ``kind="elevator"`` -- a wall with closed elevator doors and a button
  panel: a call panel (one or two buttons, "up" above "down", vertically
  aligned as the seed's context rule says) or a cabin panel of numbered
  floor buttons.  Each button is its own body, its label printed on it.

The camera stands 0.8-2.5 m in front of the door or panel at a robot's
height, within +-30 degrees of straight on (the seed tested at -30..+30).

Labels of a view
----------------
``kind`` : "door" or "elevator".
``handles`` (doors) : list of dict
    ``body``, ``door_joint`` (0), ``handle_joint`` (1), ``type``,
    ``hinge_side`` ("left"/"right" seen from the front), ``opens``
    ("push"/"pull"), ``door_open_sign`` (the sign of joint-0 angles that
    open the door), ``door_limits``, ``handle_limits``, ``turn_sign`` (+1:
    turn positively about ``axis`` to unlatch, -1: negatively, 0: either),
    ``turn_angle`` (radians), ``length`` (metres), ``axis`` (unit vector,
    world, out of the door), ``door_angle`` and ``handle_angle`` (joints 0
    and 1 as they are at the render: labels follow a robot's moves), and keypoints
    ``handle_3d`` (where to grasp: the lever's middle or the knob's centre),
    ``axis_3d`` (the rotation axis at the handle's front), ``end_3d`` (the
    lever's free end; the knob's front for knobs), each with ``_2d``
    (``[col, row]``, None behind the camera) and ``_visible`` (see
    :func:`make3d.sim.world.keypoint_visibility`), and ``polygon_2d``
    (the convex hull of the handle's projected outline, for a mask with
    ``seg == body``).
``buttons`` (elevator) : list of dict
    ``body``, ``label`` ("up", "down", "1", ..., "open", "close"),
    ``centre_3d`` (the middle of its face), ``centre_2d``, ``visible``,
    ``normal`` (unit, world), ``radius`` (metres) and ``radius_px`` (its
    radius in the image, pixels).
``panel`` (elevator) : dict
    ``body``, ``type`` ("call"/"floors"), ``centre_3d``, ``normal``.
``classes`` : class name -> body ids.
"""

import functools
import math

import numpy as np

from make3d.errors import InvalidInputError
from make3d.sim import shapes
from make3d.sim.camera import import_pybullet, look_at
from make3d.sim.shapes import convex_hull_2d, fast_box, pose_matrix, rotation, slab, transform
from make3d.sim.world import SimWorld, keypoint_visibility

__all__ = ["DoorWorld", "HANDLE_TYPES", "handle_mesh", "button_texture"]

#: Door handle types (seed Table 6.5: left-turn, right-turn lever; knob).
HANDLE_TYPES = ("lever-left", "lever-right", "knob")

WALL_T = 0.15
LEAF_T = 0.04

_METALS = [(0.78, 0.78, 0.8), (0.8, 0.66, 0.32), (0.15, 0.15, 0.16), (0.6, 0.6, 0.62)]


def handle_mesh(kind, length, rose_r=0.03):
    """A door handle in its link frame: rose at the origin, sticking out along -y.

    Parameters
    ----------
    kind : {"lever-left", "lever-right", "knob"}
    length : float
        Lever length from the axis to its free end (metres); for a knob
        its diameter.
    rose_r : float
        Radius of the round plate on the door (metres).

    Returns
    -------
    mesh : Mesh
    boxes : list of (half_extents, position, quaternion)
        Collision boxes in the same frame.
    points : dict
        ``grasp``, ``axis``, ``end`` (3,) points and ``outline`` (N, 3).

    Raises
    ------
    InvalidInputError
        If ``kind`` is not one of :data:`HANDLE_TYPES`.

    Examples
    --------
    >>> m, boxes, pts = handle_mesh("lever-right", 0.12)
    >>> bool(pts["end"][0] > pts["axis"][0])  # a right-turn lever points right (+x)
    True
    """
    if kind not in HANDLE_TYPES:
        raise InvalidInputError(f"handle type must be one of {HANDLE_TYPES}, got {kind!r}")
    out = rotation("x", math.pi / 2)  # local z -> -y (out of the door)
    rose = transform(shapes.cylinder(rose_r, 0.01, segments=16, tile=0.05), pose_matrix(out))
    parts, boxes = [rose], [((rose_r * 0.8, 0.005, rose_r * 0.8), [0, -0.005, 0], [0, 0, 0, 1])]
    if kind == "knob":
        kr = length / 2
        depth = 0.04
        parts.append(transform(shapes.cylinder(0.01, depth, segments=10, tile=0.05),
                               pose_matrix(out, (0, -0.01, 0))))
        front = -(0.01 + depth + kr * 0.7)  # the knob's centre
        parts.append(transform(shapes.ellipsoid((kr, kr * 0.8, kr), rings=8, segments=14,
                                                tile=0.05), pose_matrix(t=(0, front, 0))))
        boxes += [((0.01, depth / 2, 0.01), [0, -(0.01 + depth / 2), 0], [0, 0, 0, 1]),
                  ((kr * 0.8, kr * 0.65, kr * 0.8), [0, front, 0], [0, 0, 0, 1])]
        points = {"grasp": np.array([0.0, front, 0.0]), "axis": np.array([0.0, front - 0.8 * kr, 0.0]),
                  "end": np.array([0.0, front - 0.8 * kr, 0.0])}
        a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        points["outline"] = np.stack([kr * np.cos(a), np.full(12, front), kr * np.sin(a)], 1)
        points["slack"] = kr
        return shapes.merge(parts), boxes, points
    sx = 1.0 if kind == "lever-right" else -1.0
    reach = 0.055
    parts.append(transform(shapes.cylinder(0.009, reach - 0.01, segments=10, tile=0.05),
                           pose_matrix(out, (0, -0.01, 0))))
    bar_h, bar_t = 0.009, 0.007
    parts.append(fast_box((length / 2 + 0.01, bar_t, bar_h), tile=0.05,
                          centre=(sx * (length / 2 - 0.005), -reach, 0.0)))
    boxes += [((0.009, (reach - 0.01) / 2, 0.009), [0, -(0.01 + reach) / 2 - 0.005, 0], [0, 0, 0, 1]),
              ((length / 2 + 0.01, bar_t, bar_h), [sx * (length / 2 - 0.005), -reach, 0],
               [0, 0, 0, 1])]
    points = {"grasp": np.array([sx * 0.6 * length, -reach, 0.0]),
              "axis": np.array([0.0, -reach - bar_t, 0.0]),
              "end": np.array([sx * length, -reach - bar_t, 0.0]),
              "outline": np.array([[x, -reach - bar_t, z] for x in (-0.01 * sx, sx * (length + 0.005))
                                   for z in (-bar_h, bar_h)] +
                                  [[rose_r * math.cos(t), -0.01, rose_r * math.sin(t)]
                                   for t in np.linspace(0, 2 * np.pi, 8, endpoint=False)]),
              "slack": bar_t + 0.002}
    return shapes.merge(parts), boxes, points


@functools.lru_cache(maxsize=64)
def button_texture(label, size=64, colour=(0.85, 0.85, 0.82), ink=(0.1, 0.1, 0.1)):
    """The face of a button with its label printed on it (read-only uint8 image).

    Parameters
    ----------
    label : str
        "up" and "down" draw arrows, "open"/"close" draw paired triangles,
        anything else is printed as text.
    size : int
    colour, ink : (3,) float
        Face and print colours in [0, 1].

    Returns
    -------
    ndarray of shape (size, size, 3), uint8
    """
    from PIL import Image, ImageDraw, ImageFont

    img = Image.new("RGB", (size, size), tuple(int(255 * c) for c in colour))
    d = ImageDraw.Draw(img)
    ink8 = tuple(int(255 * c) for c in ink)
    s = size
    if label in ("up", "down"):
        tip, base = (0.25 * s, 0.7 * s) if label == "up" else (0.75 * s, 0.3 * s)
        d.polygon([(s / 2, tip), (0.27 * s, base), (0.73 * s, base)], fill=ink8)
    elif label in ("open", "close"):
        for sx in (-1, 1):
            out = (sx > 0) == (label == "open")
            xa, xb = (0.5 + sx * 0.08) * s, (0.5 + sx * 0.38) * s
            pts = [(xb, 0.5 * s), (xa, 0.3 * s), (xa, 0.7 * s)] if out else \
                [(xa, 0.5 * s), (xb, 0.3 * s), (xb, 0.7 * s)]
            d.polygon(pts, fill=ink8)
    else:
        font = ImageFont.load_default(size=int(0.55 * s))
        x0, y0, x1, y1 = d.textbbox((0, 0), label, font=font)
        d.text(((s - (x1 - x0)) / 2 - x0, (s - (y1 - y0)) / 2 - y0), label, fill=ink8, font=font)
    arr = np.asarray(img, dtype=np.uint8).copy()
    arr.setflags(write=False)
    return arr


def _button_mesh(radius, depth, segments=16):
    """A round button standing out of a wall along -y; its face is UV-mapped once (0..1)."""
    side = shapes.cylinder(radius, depth, segments=segments, caps=False, tile=0.05)
    t = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(t), radius * np.sin(t), np.full(segments, depth)], 1)
    v = np.vstack([[0.0, 0.0, depth], ring])
    k = np.arange(segments)
    f = np.stack([np.zeros(segments, np.int64), 1 + k, 1 + (k + 1) % segments], 1)
    uv = 0.5 + v[:, :2] / (2 * radius)
    face = shapes.Mesh(v, f, uv, np.tile([0.0, 0.0, 1.0], (len(v), 1)))
    return transform(shapes.merge([side, face]), pose_matrix(rotation("x", math.pi / 2)))


class DoorWorld(SimWorld):
    """A wall with a hinged door and a turnable handle, or an elevator button panel.

    Options: ``kind`` ("door" or "elevator", random otherwise), ``handle``
    (one of :data:`HANDLE_TYPES`; a lever sets the hinge side, as levers
    point towards the hinge; a pair of doors has mirror-image levers),
    ``double`` (bool: a pair of doors),
    ``panel`` ("call" or "floors"), ``ajar`` (bool: the door stands a
    little open).  Detail flags: ``object_texture`` (wooden leaves),
    ``ground_texture`` (floor and wall materials), ``kinds`` (varied colours
    and handle metals, double doors), ``sizes``, ``lighting``.  Shadows are
    never rendered: TinyRenderer's shadow map speckles walls lit at a slant.

    Parameters
    ----------
    width, height, detail, render_mode, collision, near, far, texture_folder
        As :class:`make3d.sim.world.SimWorld`, whose constructor this class
        uses (render size in pixels, detail 1..8, clipping distances in
        metres, ...).

    Raises
    ------
    InvalidInputError
        As :class:`make3d.sim.world.SimWorld`; and from :meth:`reset`, for an
        unknown ``kind``, ``handle`` or ``panel`` option.
    DependencyNotInstalled
        If pybullet is not installed.

    Examples
    --------
    >>> with DoorWorld(64, 48) as w:  # doctest: +SKIP
    ...     view, info = w.reset(seed=0, options={"kind": "door", "handle": "knob"})
    ...     view.labels["handles"][0]["type"]
    'knob'
    """

    name = "door"
    CLASSES = ("floor", "wall", "back_wall", "frame", "door", "elevator_door", "panel", "button")

    def build_scene(self, options):
        rng, fl = self.np_random, self.flags
        kind = options.get("kind")
        if kind is None:
            kind = "door" if rng.random() < 0.6 else "elevator"
        if kind not in ("door", "elevator"):
            raise InvalidInputError(f"door world kind must be 'door' or 'elevator', got {kind!r}")
        self._kind = kind
        self._classes = {c: [] for c in self.CLASSES}
        self._handles, self._buttons, self._panel = [], [], None
        tex = fl["ground_texture"]
        # floor, the wall at y = 0 (its front face at y = -WALL_T / 2, the camera at y < 0) and a
        # wall far behind it, seen through an open door
        floor_kind = ("tiles", "wood", "carpet")[int(rng.integers(3))]
        self._classes["floor"].append(self.add(
            shapes.quad_grid(20, 20, cells=(40, 40), tile=float(rng.uniform(0.5, 1.0))),
            rgba=(1, 1, 1, 1) if tex else tuple(np.r_[rng.uniform(0.35, 0.7, 3), 1.0]),
            texture=floor_kind if tex else None))
        Hw = rng.uniform(2.6, 3.2) if fl["sizes"] else 2.8
        Ww = rng.uniform(4.0, 8.0) if fl["sizes"] else 6.0
        wall_tex = ("plaster", "plaster", "brick")[int(rng.integers(3))] if tex else None
        wall_rgba = (1, 1, 1, 1) if tex else tuple(np.r_[rng.uniform(0.55, 0.92, 3), 1.0])
        back = rng.uniform(2.5, 5.0)
        self._classes["back_wall"].append(self.add(slab((Ww / 2, 0.1, Hw / 2), tile=1.0),
                                                   position=(0, back, Hw / 2), rgba=wall_rgba,
                                                   texture=wall_tex))
        if kind == "door":
            target = self._build_doors(options, Ww, Hw, wall_tex, wall_rgba)
        else:
            target = self._build_elevator(options, Ww, Hw, wall_tex, wall_rgba)
        # camera: in front, at a robot's height, within +-30 degrees of straight on
        d = rng.uniform(0.8, 2.5)
        ang = math.radians(rng.uniform(-30, 30))
        eye = np.array([target[0] - d * math.sin(ang), -WALL_T / 2 - d * math.cos(ang),
                        rng.uniform(0.9, 1.6)])
        look = np.asarray(target, np.float64) + rng.normal(0, 0.08, 3) * [1, 0, 1]
        T = look_at(eye, look)
        roll = math.radians(rng.normal(0, 1.5))
        c, s = math.cos(roll), math.sin(roll)
        T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        self.world_from_camera = T
        self.intrinsics = self.camera_intrinsics(rng.uniform(50, 70))
        # light from the camera's side of the wall
        if fl["lighting"]:
            az, el = rng.uniform(-2.4, -0.7), rng.uniform(math.radians(25), math.radians(65))
            self.light = {"direction": [math.cos(az) * math.cos(el), math.sin(az) * math.cos(el),
                                        math.sin(el)],
                          "color": np.clip(1.0 + rng.normal(0, 0.05, 3), 0.85, 1.1).tolist(),
                          "ambient": float(rng.uniform(0.45, 0.7)),
                          "diffuse": float(rng.uniform(0.35, 0.6)), "specular": 0.1,
                          "distance": 100.0}
            self.exposure = (float(rng.uniform(0.85, 1.2)), float(rng.uniform(0.85, 1.15)))
        else:
            self.light = {"direction": [0.3, -0.6, 0.75], "ambient": 0.6, "diffuse": 0.45,
                          "specular": 0.1, "distance": 100.0}
        # TinyRenderer's shadow map speckles lit vertical walls ("shadow acne"), so no shadows
        self.shadow = False
        self._background = np.clip(np.array([0.85, 0.85, 0.83]) + rng.normal(0, 0.04, 3), 0, 1)

    # ------------------------------------------------------------------ walls

    def _wall(self, openings, Ww, Hw, wall_tex, wall_rgba):
        from make3d.sim.indoor import wall_with_openings

        m = wall_with_openings(Ww, Hw, openings, WALL_T, tile=1.0)
        self._classes["wall"].append(self.add(m, rgba=wall_rgba, texture=wall_tex))

    def _frame(self, xc, w, h, rgba, texture=None, depth=0.02, width=0.06):
        """Jambs and head around an opening, standing ``depth`` proud of the wall's front."""
        y = -WALL_T / 2 - depth / 2 + 0.005  # from 1 cm inside the wall to `depth` in front
        hd = (depth + 0.01) / 2
        parts = [slab((width / 2, hd, h / 2 + width / 2), tile=0.5,
                          centre=(xc + sx * (w / 2 + width / 2), y, (h + width) / 2))
                 for sx in (-1, 1)]
        parts.append(slab((w / 2 + width, hd, width / 2), tile=0.5,
                              centre=(xc, y, h + width / 2)))
        body = self.add(shapes.merge(parts), rgba=rgba, texture=texture)
        self._classes["frame"].append(body)
        return body

    # ------------------------------------------------------------------ doors

    def _build_doors(self, options, Ww, Hw, wall_tex, wall_rgba):
        rng, fl = self.np_random, self.flags
        double = options.get("double")
        if double is None:
            double = fl["kinds"] and rng.random() < 0.2
        leaf_w = rng.uniform(0.8, 1.0) if fl["sizes"] else 0.9
        h = rng.uniform(2.0, 2.2) if fl["sizes"] else 2.05
        h = min(h, Hw - 0.2)
        w = 2 * leaf_w if double else leaf_w
        xc = rng.uniform(-Ww / 2 + w / 2 + 0.5, Ww / 2 - w / 2 - 0.5)
        self._wall([(xc, w, 0.0, h)], Ww, Hw, wall_tex, wall_rgba)
        frame_rgba = tuple(np.r_[rng.uniform(0.3, 0.95, 3), 1.0]) if fl["kinds"] else (0.9, 0.9, 0.88, 1)
        self._frame(xc, w, h, frame_rgba)
        handle_type = options.get("handle")
        if handle_type is not None and handle_type not in HANDLE_TYPES:
            raise InvalidInputError(f"handle must be one of {HANDLE_TYPES}, got {handle_type!r}")
        leaf_rgba = (1, 1, 1, 1) if fl["object_texture"] else tuple(
            np.r_[rng.uniform(0.25, 0.95, 3), 1.0])
        leaf_tex = "wood" if fl["object_texture"] else None
        metal = np.asarray(_METALS[int(rng.integers(len(_METALS)))] if fl["kinds"] else _METALS[0])
        opens = "push" if rng.random() < 0.5 else "pull"
        knob = handle_type == "knob" or (handle_type is None and rng.random() < 0.3)
        ajar = options.get("ajar")
        if ajar is None:
            ajar = rng.random() < 0.2
        if double:
            sides = ["left", "right"]
        elif handle_type in ("lever-left", "lever-right"):  # levers point towards the hinge
            sides = [handle_type.split("-")[1]]
        else:
            sides = ["left" if rng.random() < 0.5 else "right"]
        handle_h = rng.uniform(0.9, 1.1)
        for side in sides:
            x_hinge = (xc - w / 2 if side == "left" else xc + w / 2)
            if double:
                x_hinge = xc - leaf_w if side == "left" else xc + leaf_w
            # levers point towards the hinge: a door hinged on the left has a left-pointing lever
            htype = "knob" if knob else f"lever-{side}"
            self._add_door(x_hinge, side, leaf_w, h, opens, htype, handle_h, leaf_rgba, leaf_tex,
                           tuple(np.r_[metal, 1.0]), ajar)
        return np.array([self._handles[0]["handle_3d"][0], -WALL_T / 2, handle_h])

    def _add_door(self, x_hinge, side, leaf_w, h, opens, htype, handle_h, leaf_rgba, leaf_tex,
                  metal_rgba, ajar):
        """One door multibody: fixed base at the hinge, leaf (joint 0), handle (joint 1)."""
        p = import_pybullet()
        c, rng = self.client, self.np_random
        sx = 1.0 if side == "left" else -1.0  # the leaf extends from the hinge along sx * x
        y_hinge = LEAF_T / 2 if opens == "push" else -LEAF_T / 2
        # leaf in the link frame (origin on the hinge line, at the floor)
        lw = leaf_w - 0.006
        leaf_centre = np.array([sx * (lw / 2 + 0.003), -y_hinge, h / 2 - 0.003])
        leaf_half = (lw / 2, LEAF_T / 2, h / 2 - 0.006)
        leaf = slab(leaf_half, tile=0.6, centre=leaf_centre)
        leaf_vs = self._visual(leaf, leaf_rgba)
        leaf_cs = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(leaf_half),
                                         collisionFramePosition=leaf_centre.tolist(),
                                         physicsClientId=c)
        length = (rng.uniform(0.1, 0.15) if htype != "knob" else rng.uniform(0.05, 0.065))
        if not self.flags["sizes"]:
            length = 0.12 if htype != "knob" else 0.058
        hmesh, hboxes, hpts = handle_mesh(htype, length)
        # the handle's joint: on the latch side, on the leaf's front face
        rose = np.array([sx * (leaf_w - 0.075), -y_hinge - LEAF_T / 2, handle_h])
        handle_vs = self._visual(hmesh, metal_rgba)
        handle_cs = p.createCollisionShapeArray(
            [p.GEOM_BOX] * len(hboxes), halfExtents=[list(b[0]) for b in hboxes],
            collisionFramePositions=[list(b[1]) for b in hboxes],
            collisionFrameOrientations=[list(b[2]) for b in hboxes], physicsClientId=c)
        body = p.createMultiBody(
            0.0, -1, -1, basePosition=[x_hinge, y_hinge, 0.0],
            linkMasses=[float(rng.uniform(15, 30)), 0.3],
            linkCollisionShapeIndices=[leaf_cs, handle_cs],
            linkVisualShapeIndices=[leaf_vs, handle_vs],
            linkPositions=[[0, 0, 0], rose.tolist()], linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[leaf_centre.tolist(), [0, -0.03, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 1], linkJointTypes=[p.JOINT_REVOLUTE] * 2,
            linkJointAxis=[[0, 0, 1], [0, -1, 0]], physicsClientId=c)
        if leaf_tex is not None:
            tid = self.textures.upload(self._pooled(leaf_tex))
            p.changeVisualShape(body, 0, textureUniqueId=int(tid), physicsClientId=c)
        # a positive joint-0 angle turns the leaf's free end towards +y (away from the camera)
        # when hinged on the left
        open_sign = (1 if side == "left" else -1) * (1 if opens == "push" else -1)
        door_limits = sorted([0.0, open_sign * 1.9])
        turn_sign = {"lever-left": 1, "lever-right": -1, "knob": 0}[htype]
        turn_angle = 0.7 if htype != "knob" else 1.2
        handle_limits = [-turn_angle, turn_angle] if turn_sign == 0 else sorted([0.0, turn_sign *
                                                                                 turn_angle])
        p.changeDynamics(body, 0, jointLowerLimit=door_limits[0], jointUpperLimit=door_limits[1],
                         jointDamping=1.0, physicsClientId=c)
        p.changeDynamics(body, 1, jointLowerLimit=handle_limits[0],
                         jointUpperLimit=handle_limits[1], jointDamping=0.05, physicsClientId=c)
        angle = open_sign * rng.uniform(0.08, 0.5) if ajar else 0.0
        if angle:
            p.resetJointState(body, 0, angle, physicsClientId=c)
        self._classes["door"].append(body)
        self._handles.append({
            "body": int(body), "door_joint": 0, "handle_joint": 1, "type": htype,
            "hinge_side": side, "opens": opens, "door_open_sign": open_sign,
            "door_limits": door_limits, "handle_limits": handle_limits, "turn_sign": turn_sign,
            "turn_angle": turn_angle, "length": round(float(length), 4),
            "door_angle": round(float(angle), 6), "leaf_width": round(float(leaf_w), 4),
            "height": round(float(h), 4), "_points": hpts})
        self._handles[-1].update(self._handle_pose(self._handles[-1]))

    def _handle_pose(self, handle):
        """World keypoints of a handle from its link's current pose (forward kinematics)."""
        p = import_pybullet()
        state = p.getLinkState(handle["body"], 1, computeForwardKinematics=True,
                               physicsClientId=self.client)
        pos, orn = np.array(state[4]), state[5]
        R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        pts = handle["_points"]
        world = {k: R @ pts[k] + pos for k in ("grasp", "axis", "end")}
        return {"handle_3d": world["grasp"].round(6).tolist(),
                "axis_3d": world["axis"].round(6).tolist(),
                "end_3d": world["end"].round(6).tolist(),
                "axis": (R @ np.array([0.0, -1.0, 0.0])).round(6).tolist(),
                "_outline": pts["outline"] @ R.T + pos, "_slack": pts["slack"]}

    def handle_keypoints(self, index=0):
        """Keypoints of handle ``index`` where its joints are now (after a robot moved them).

        Parameters
        ----------
        index : int, optional
            Which handle (a pair of doors has two).

        Returns
        -------
        dict
            ``handle_3d``, ``axis_3d``, ``end_3d`` (metres, world) and ``axis``
            (unit vector out of the door), as in the labels.

        Raises
        ------
        InvalidInputError
            If the world has no such handle (an elevator, or ``index`` out of range).
        """
        self._check_open()
        if not 0 <= index < len(self._handles):
            raise InvalidInputError(f"handle index must be in [0, {len(self._handles)}), got "
                                    f"{index!r} (kind={self._kind!r})")
        pose = self._handle_pose(self._handles[index])
        return {k: v for k, v in pose.items() if not k.startswith("_")}

    def _visual(self, mesh, rgba):
        p = import_pybullet()
        verts, idx, uvs, normals = mesh._lists
        return p.createVisualShape(p.GEOM_MESH, vertices=verts, indices=idx, uvs=uvs,
                                   normals=normals, rgbaColor=list(rgba),
                                   physicsClientId=self.client)

    def _pooled(self, name):
        from make3d.sim.textures import N_VARIANTS, pooled_texture

        return pooled_texture(name, int(self.np_random.integers(N_VARIANTS)))

    # ------------------------------------------------------------------ elevator

    def _build_elevator(self, options, Ww, Hw, wall_tex, wall_rgba):
        rng, fl = self.np_random, self.flags
        panel_type = options.get("panel")
        if panel_type is None:
            panel_type = "call" if rng.random() < 0.6 else "floors"
        if panel_type not in ("call", "floors"):
            raise InvalidInputError(f"panel must be 'call' or 'floors', got {panel_type!r}")
        steel = (0.7, 0.71, 0.73, 1)
        w = rng.uniform(0.9, 1.2) if fl["sizes"] else 1.0
        h = min(Hw - 0.25, rng.uniform(2.05, 2.2) if fl["sizes"] else 2.1)
        xc = rng.uniform(-Ww / 2 + w / 2 + 0.8, Ww / 2 - w / 2 - 0.8)
        self._wall([(xc, w, 0.0, h)], Ww, Hw, wall_tex, wall_rgba)
        self._frame(xc, w, h, steel, width=rng.uniform(0.05, 0.12))
        for sx in (-1, 1):  # two sliding leaves, closed, meeting in the middle
            self._classes["elevator_door"].append(self.add(
                slab((w / 4 - 0.004, 0.015, h / 2), tile=0.5),
                position=(xc + sx * w / 4, -0.02, h / 2), rgba=(0.78, 0.79, 0.8, 1)))
        side = 1 if rng.random() < 0.5 else -1
        if panel_type == "call":
            labels = [["up"], ["down"], ["up", "down"]][int(rng.integers(3))]
            r = rng.uniform(0.012, 0.02)
            pw, ph = rng.uniform(0.08, 0.13), rng.uniform(0.16, 0.26)
            grid = [(0.0, (0.5 - i) * 3.2 * r if len(labels) == 2 else 0.0) for i in range(len(labels))]
            pz = rng.uniform(1.0, 1.2)
        else:
            n = int(rng.integers(4, 13))
            labels = [str(k) for k in range(1, n + 1)] + (["open", "close"] if rng.random() < 0.7
                                                        else [])
            cols = 2 if len(labels) <= 10 else 3
            rows = -(-len(labels) // cols)
            r = rng.uniform(0.011, 0.016)
            pitch = 3.0 * r
            pw, ph = cols * pitch + 0.04, rows * pitch + 0.06
            grid = [((k % cols - (cols - 1) / 2) * pitch, ((rows - 1) / 2 - k // cols) * pitch)
                    for k in range(len(labels))]
            pz = rng.uniform(1.05, 1.3)
        px = xc + side * (w / 2 + rng.uniform(0.15, 0.35) + pw / 2)
        plate_t = 0.008
        face_y = -WALL_T / 2 - plate_t
        panel_rgba = ((0.75, 0.76, 0.78, 1) if not fl["kinds"] else
                      tuple(np.r_[(0.75, 0.76, 0.78) if rng.random() < 0.6 else rng.uniform(0.1, 0.9, 3), 1.0]))
        panel = self.add(fast_box((pw / 2, plate_t / 2, ph / 2), tile=0.3),
                         position=(px, -WALL_T / 2 - plate_t / 2, pz), rgba=panel_rgba)
        self._classes["panel"].append(panel)
        self._panel = {"body": int(panel), "type": panel_type,
                       "centre_3d": [round(px, 6), round(face_y, 6), round(pz, 6)],
                       "normal": [0.0, -1.0, 0.0]}
        depth = rng.uniform(0.006, 0.012)
        face = tuple(np.clip(np.array([0.88, 0.88, 0.85]) + rng.normal(0, 0.03, 3), 0, 1))
        ink = (0.1, 0.1, 0.1) if rng.random() < 0.7 else (0.8, 0.2, 0.1)
        mesh = _button_mesh(r, depth)
        for label, (dx, dz) in zip(labels, grid):
            body = self.add(mesh, position=(px + dx, face_y, pz + dz),
                            texture=button_texture(label, 64, face, ink))
            self._classes["button"].append(body)
            self._buttons.append({"body": int(body), "label": label,
                                  "centre_3d": [round(px + dx, 6), round(face_y - depth, 6),
                                                round(pz + dz, 6)],
                                  "normal": [0.0, -1.0, 0.0], "radius": round(float(r), 5)})
        return np.array([px, face_y, pz])

    # ------------------------------------------------------------------ views

    def finish_view(self, view):
        bg = view.seg < 0
        if bg.any():
            view.rgb[bg] = np.rint(self._background * 255).astype(np.uint8)
        self.apply_exposure(view)

    def view_labels(self, view):
        out = {"kind": self._kind, "classes": {k: v for k, v in self._classes.items() if v}}
        if self._kind == "door":
            handles = []
            p = import_pybullet()
            for hnd in self._handles:
                pose = self._handle_pose(hnd)  # where the joints are now
                entry = {k: v for k, v in hnd.items() if not k.startswith("_")}
                entry.update({k: v for k, v in pose.items() if not k.startswith("_")})
                for name, joint in (("door_angle", 0), ("handle_angle", 1)):
                    entry[name] = round(float(p.getJointState(hnd["body"], joint,
                                                              physicsClientId=self.client)[0]), 6)
                pts = np.array([entry["handle_3d"], entry["axis_3d"], entry["end_3d"]])
                uv, _, vis = keypoint_visibility(self, view, pts, hnd["_slack"])
                for name, q, v in zip(("handle", "axis", "end"), uv, vis):
                    entry[f"{name}_2d"] = None if not np.isfinite(q).all() else q.round(3).tolist()
                    entry[f"{name}_visible"] = bool(v)
                ouv, oz = self.project(pose["_outline"], view)
                entry["polygon_2d"] = (convex_hull_2d(ouv).round(2).tolist()
                                       if (oz > self.near).all() else None)
                handles.append(entry)
            out["handles"] = handles
        else:
            pts = np.array([b["centre_3d"] for b in self._buttons])
            uv, z, vis = keypoint_visibility(self, view, pts, 0.0)
            K = view.intrinsics
            out["buttons"] = [dict(b, centre_2d=None if not np.isfinite(q).all()
                                   else q.round(3).tolist(), visible=bool(v),
                                   radius_px=round(float(K.fx * b["radius"] / zz), 3) if zz > 0
                                   else None)
                              for b, q, zz, v in zip(self._buttons, uv, z, vis)]
            out["panel"] = self._panel
        return out
