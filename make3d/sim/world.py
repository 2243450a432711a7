"""The base of every simulated world: one pybullet client, seeded, Gymnasium-style.

A world follows the Gymnasium ``Env`` conventions (``../shared/STYLE.md``
§4, house rule 19) as far as a world without actions has them:

* ``reset(*, seed=None, options=None) -> (obs, info)`` builds a new scene
  from ``self.np_random`` and renders its main camera; the same seed gives the
  same scene and the same pixels;
* ``render()`` renders the main camera again (``render_mode`` is fixed at
  construction and listed in ``metadata``);
* ``close()`` is idempotent; ``with World() as w:`` closes on exit;
* one ``p.connect(p.DIRECT)`` per instance, ``physicsClientId`` passed on
  every call, no global state.

Subclasses implement the hook :meth:`SimWorld.build_scene` (add bodies,
choose the camera, the light and the labels) and may override
:meth:`SimWorld.finish_view` (sky, haze, exposure) and
:meth:`SimWorld.view_labels` (labels projected into a view).  Robot
environments (a planned ``make3d.robots`` layer, not built yet) would add
``step`` on top.
"""

from dataclasses import dataclass, field
import math
import warnings

import numpy as np

from make3d.core.camera import CameraIntrinsics
from make3d.errors import InvalidInputError
from make3d.sim.camera import connect, import_pybullet, render_camera
from make3d.sim import shapes
from make3d.sim.shapes import add_body
from make3d.sim.textures import N_VARIANTS, TextureBank, pooled_texture

#: A view of :meth:`SimWorld.render_views` whose median depth is under this share of the
#: main view's is taken as blocked (the camera swung into a room's wall: seen on 8 of 18
#: small indoor samples, median 0.16-0.4 m against 2.5-6.5 m) and swung half as far.
MIN_VIEW_DEPTH_RATIO = 0.4

__all__ = ["View", "SimWorld", "DETAIL_LEVELS", "detail_flags", "MAX_PIXELS", "keypoint_visibility"]

#: Largest render (pixels) a world accepts: 4096 x 4096 (TinyRenderer keeps
#: several float buffers of this size; beyond it memory, not quality, grows).
MAX_PIXELS = 4096 * 4096

#: Levels of graphical detail, after the seed's Fig. 4.5 (a)-(h).
DETAIL_LEVELS = {
    1: "uniform objects of one kind and size, flat colours",
    2: "several kinds of object, of uniform size",
    3: "several kinds of varying size",
    4: "more objects (higher density)",
    5: "texture on objects only",
    6: "texture on the ground only",
    7: "texture on objects and ground",
    8: "texture, varied lighting and shadows",
}


def detail_flags(level):
    """What a level of detail switches on (see :data:`DETAIL_LEVELS`).

    Parameters
    ----------
    level : int
        1 .. 8.

    Returns
    -------
    dict
        ``kinds`` (bool: several kinds of object), ``sizes`` (varied sizes),
        ``dense`` (more objects), ``object_texture``, ``ground_texture``,
        ``lighting`` (varied light and exposure), ``shadows``.

    Raises
    ------
    InvalidInputError
        If ``level`` is not one of 1 .. 8.

    Examples
    --------
    >>> detail_flags(6)["ground_texture"], detail_flags(6)["object_texture"]
    (True, False)
    """
    if level not in DETAIL_LEVELS:
        raise InvalidInputError(f"detail must be an integer 1..8, got {level!r}")
    return {
        "kinds": level >= 2,
        "sizes": level >= 3,
        "dense": level >= 4,
        "object_texture": level in (5, 7, 8),
        "ground_texture": level >= 6,
        "lighting": level >= 8,
        "shadows": level >= 8,
    }


@dataclass
class View:
    """One rendered camera view with its exact ground truth.

    Attributes
    ----------
    rgb : ndarray of shape (H, W, 3), uint8
    depth : ndarray of shape (H, W), float32
        z-depth in metres; NaN where nothing was hit (sky, background).
    seg : ndarray of shape (H, W), int32
        pybullet body id per pixel, -1 where nothing was hit.
    intrinsics : CameraIntrinsics
    world_from_camera : ndarray of shape (4, 4), float64
    labels : dict
        World-specific labels in this view (JSON-serialisable).
    """

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray
    intrinsics: CameraIntrinsics
    world_from_camera: np.ndarray
    labels: dict = field(default_factory=dict)


def _check_size(width, height):
    for name, v in (("width", width), ("height", height)):
        if int(v) != v or v < 8:
            raise InvalidInputError(f"render {name} must be an integer >= 8, got {v!r}")
    if width * height > MAX_PIXELS:
        raise InvalidInputError(
            f"render size {width}x{height} is too large (at most {MAX_PIXELS} pixels, "
            f"e.g. 4096x4096); render smaller")
    return int(width), int(height)


class SimWorld:
    """Base class of the procedurally generated pybullet worlds.

    Parameters
    ----------
    width, height : int
        Render size in pixels.
    detail : int
        Level of graphical detail 1..8 (:data:`DETAIL_LEVELS`).
    render_mode : {"rgbd"}
        ``render()`` returns a :class:`View` (RGB, depth, segmentation).
    collision : bool
        Give static bodies exact collision shapes (ray-casts, robots).
        Rendering does not need them.
    near, far : float
        Clipping distances in metres.
    texture_folder : str, optional
        Folder for the texture files uploaded to pybullet.  By default a
        private temporary folder, removed by :meth:`close`; a given folder
        is the caller's to remove (so a process pool whose workers may be
        terminated without ``close`` leaves nothing behind).

    Raises
    ------
    InvalidInputError
        If ``render_mode`` is not in ``metadata["render_modes"]``, the size
        is not whole numbers >= 8 pixels (or too many pixels), or ``detail``
        is not 1..8.
    DependencyNotInstalled
        If pybullet is not installed.
    """

    metadata = {"render_modes": ["rgbd"]}
    #: World name as used by ``make3d synth``.
    name = "world"

    def __init__(self, width=320, height=240, *, detail=8, render_mode="rgbd", collision=False,
                 near=0.05, far=200.0, texture_folder=None):
        if render_mode not in self.metadata["render_modes"]:
            raise InvalidInputError(f"render_mode must be one of {self.metadata['render_modes']}, "
                                    f"got {render_mode!r}")
        self.width, self.height = _check_size(width, height)
        self.flags = detail_flags(detail)
        self.detail = detail
        self.render_mode = render_mode
        self.collision = bool(collision)
        self.near, self.far = float(near), float(far)
        self.client = connect()
        self.textures = TextureBank(self.client, texture_folder)
        self.np_random = np.random.default_rng()
        self.np_random_seed = None
        self.world_from_camera = np.eye(4)
        self.intrinsics = CameraIntrinsics.from_fov(self.width, self.height)
        self.light = None
        self.shadow = False
        self.exposure = (1.0, 1.0)
        self.labels = {}
        self._built = False
        self._closed = False

    # ------------------------------------------------------------------ lifecycle

    def reset(self, *, seed=None, options=None):
        """Build a new scene and render its main camera.

        Parameters
        ----------
        seed : int, optional
            Seeds ``self.np_random`` (PCG64 from a SeedSequence, as
            Gymnasium); without it the generator goes on from its state.
        options : dict, optional
            World-specific options.

        Returns
        -------
        obs : View
        info : dict
            ``seed``, ``world``, ``detail``, ``n_bodies`` and ``labels``.

        Raises
        ------
        InvalidInputError
            If ``seed`` is not a non-negative integer or the world is closed
            (and as the world's :meth:`build_scene`).
        """
        self._check_open()
        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
                raise InvalidInputError(f"seed must be a non-negative integer, got {seed!r}")
            self.np_random = np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed))))
            self.np_random_seed = int(seed)
        p = import_pybullet()
        p.resetSimulation(physicsClientId=self.client)
        self.textures.forget()
        self.labels = {}
        self.light, self.shadow, self.exposure = None, False, (1.0, 1.0)
        self.build_scene(dict(options or {}))
        self._built = True
        obs = self.render()
        info = {"seed": self.np_random_seed, "world": self.name, "detail": self.detail,
                "n_bodies": p.getNumBodies(physicsClientId=self.client), "labels": obs.labels}
        return obs, info

    def close(self):
        """Disconnect the pybullet client (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            p = import_pybullet()
            p.disconnect(physicsClientId=self.client)
        except Exception:  # pragma: no cover - already disconnected
            pass
        self.textures.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __del__(self):  # pragma: no cover - best effort at interpreter exit
        try:
            self.close()
        except Exception:
            pass

    def _check_open(self):
        if self._closed:
            raise InvalidInputError(f"this {type(self).__name__} is closed; make a new one")

    # ------------------------------------------------------------------ hooks

    def build_scene(self, options):
        """Add the scene's bodies and set the main camera (override).

        Draw every random number from ``self.np_random``.  Set
        ``self.world_from_camera``, ``self.intrinsics`` (of the render size),
        and optionally ``self.light``, ``self.shadow``, ``self.exposure``
        ``(gain, gamma)`` and ``self.labels``.

        Parameters
        ----------
        options : dict
            The ``options`` given to :meth:`reset` (a copy; may be empty).

        Raises
        ------
        NotImplementedError
            In this base class.
        """
        raise NotImplementedError

    def finish_view(self, view):
        """Post-process a raw render in place (sky, haze, exposure). Override as needed.

        The default applies :meth:`apply_exposure`.

        Parameters
        ----------
        view : View
            Its ``rgb`` (and possibly ``depth``) are changed in place.
        """
        self.apply_exposure(view)

    def view_labels(self, view):
        """Labels of the world as seen in ``view`` (override). JSON-serialisable dict.

        Parameters
        ----------
        view : View
            A finished render.

        Returns
        -------
        dict
            Stored as ``view.labels``; empty in this base class.
        """
        return {}

    # ------------------------------------------------------------------ helpers for subclasses

    def add(self, mesh, *, position=(0, 0, 0), yaw=0.0, rgba=(1, 1, 1, 1), texture=None,
            collision=None, mass=0.0):
        """Add a mesh body (see :func:`make3d.sim.shapes.add_body`); returns its id.

        Parameters
        ----------
        mesh : make3d.sim.shapes.Mesh
            In the body's frame, metres.
        position : (3,) float
            Of the body's origin in the world, metres.
        yaw : float
            Rotation about the world's z axis, radians.
        rgba : (4,) float
            Colour (multiplies the texture).
        texture : str, ndarray or int, optional
            A material name of :data:`make3d.sim.textures.TEXTURES` (a
            pooled variant is drawn from ``self.np_random``), an
            ``(S, S, 3)`` uint8 image (uploaded once) or a pybullet texture
            id; None: untextured.
        collision : bool, optional
            Give the body a collision shape; None: the world's ``collision``.
        mass : float
            kg; 0 makes a static body.

        Returns
        -------
        int
            The pybullet body id.
        """
        p = import_pybullet()
        if isinstance(texture, str):
            texture = pooled_texture(texture, int(self.np_random.integers(N_VARIANTS)))
        if isinstance(texture, np.ndarray):
            texture = self.textures.upload(texture)
        orn = p.getQuaternionFromEuler([0.0, 0.0, float(yaw)])
        return add_body(self.client, mesh, position=position, orientation=orn, rgba=rgba,
                        texture=texture,
                        collision=self.collision if collision is None else collision, mass=mass)

    def apply_exposure(self, view):
        """Apply ``self.exposure = (gain, gamma)`` to ``view.rgb`` in place.

        Parameters
        ----------
        view : View
            ``rgb`` becomes ``255 * clip(gain * rgb / 255, 0, 1) ** gamma``
            (unchanged when both are 1).
        """
        gain, gamma = self.exposure
        if gain == 1.0 and gamma == 1.0:
            return
        x = view.rgb.astype(np.float32) / 255.0
        x = np.clip(gain * x, 0.0, 1.0) ** gamma
        view.rgb[...] = np.rint(x * 255.0).astype(np.uint8)

    def random_light(self):
        """A random sun: direction from above, warm or cool colour, ambient level.

        Draws from ``self.np_random``.

        Returns
        -------
        dict
            ``direction`` (unit (3,) list, 25-75 degrees above the horizon),
            ``color``, ``ambient``, ``diffuse``, ``specular`` and
            ``distance``: the ``light`` of
            :func:`make3d.sim.camera.render_camera`.
        """
        rng = self.np_random
        az, el = rng.uniform(0, 2 * math.pi), rng.uniform(math.radians(25), math.radians(75))
        return {"direction": [math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)],
                "color": (np.clip(1.0 + rng.normal(0, 0.06, 3), 0.8, 1.1)).tolist(),
                "ambient": float(rng.uniform(0.45, 0.7)), "diffuse": float(rng.uniform(0.4, 0.65)),
                "specular": 0.05, "distance": 100.0}

    # ------------------------------------------------------------------ rendering

    def render(self, world_from_camera=None, intrinsics=None):
        """Render a view (the main camera by default) with its ground truth.

        Parameters
        ----------
        world_from_camera : array_like of shape (4, 4), optional
            Camera pose, OpenCV frame, metres; None: the main camera's.
        intrinsics : CameraIntrinsics, optional
            None: the main camera's (``self.intrinsics``).

        Returns
        -------
        View
            Finished (:meth:`finish_view`) and labelled (:meth:`view_labels`).

        Raises
        ------
        InvalidInputError
            If the world is closed or not yet :meth:`reset`, or the pose is
            not (4, 4).
        """
        self._check_open()
        if not self._built:
            raise InvalidInputError("call reset() before render()")
        T = self.world_from_camera if world_from_camera is None else np.asarray(world_from_camera,
                                                                                 np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidInputError(f"world_from_camera must be a finite (4, 4) pose, got "
                                    f"shape {T.shape}" + ("" if T.shape != (4, 4) else
                                                          " with NaN or infinite entries"))
        K = self.intrinsics if intrinsics is None else intrinsics
        if not isinstance(K, CameraIntrinsics):
            raise InvalidInputError(f"intrinsics must be a make3d.core.camera.CameraIntrinsics, "
                                    f"got {type(K).__name__}")
        rgb, depth, seg = render_camera(self.client, K, T, self.near, self.far,
                                        light=self.light, shadow=self.shadow)
        view = View(rgb, depth, seg, K, T.copy())
        self.finish_view(view)
        view.labels = self.view_labels(view)
        return view

    def render_stereo(self, baseline_m):
        """A rectified stereo pair: the main camera and one ``baseline_m`` to its right.

        Parameters
        ----------
        baseline_m : float
            Positive baseline in metres along the camera's x axis.

        Returns
        -------
        left, right : View
            Same intrinsics and orientation; disparity = fx * B / z.

        Raises
        ------
        InvalidInputError
            As :meth:`stereo_pose` and :meth:`render`.
        """
        right = self.stereo_pose(baseline_m)          # checked before anything is rendered
        return self.render(), self.render(right)

    def stereo_pose(self, baseline_m):
        """``world_from_camera`` of the right camera of a rectified pair (:meth:`render_stereo`).

        Parameters
        ----------
        baseline_m : float
            Distance to the right of the main camera, along its x axis, metres.

        Returns
        -------
        ndarray of shape (4, 4), float64
            The main camera's pose moved ``baseline_m`` along its x axis.

        Raises
        ------
        InvalidInputError
            If ``baseline_m`` is not positive and finite.
        """
        from make3d.core._checks import check_number

        baseline_m = check_number(baseline_m, "stereo baseline (metres)", low=0, low_open=True)
        right_pose = self.world_from_camera.copy()
        right_pose[:3, 3] += baseline_m * self.world_from_camera[:3, 0]
        return right_pose

    def view_poses(self, n, depth=None):
        """Poses of ``n`` views around the scene (override for a world-specific path).

        The default moves the camera along an arc of +-20 degrees around the
        point it looks at (at the median scene depth), keeping it level: the
        ``n`` angles are ``n + 1`` evenly spaced ones without the one nearest
        0, so no view repeats the main one.  ``depth`` is the main view's
        depth if already rendered (else it is).  :meth:`render_views` swings a
        view that turns out blocked less far.

        Parameters
        ----------
        n : int
            Number of views.
        depth : ndarray of shape (H, W), optional
            The main view's z-depth, metres (NaN unknown); None renders it.

        Returns
        -------
        list of ndarray of shape (4, 4), float64
            ``world_from_camera`` of each view.
        """
        return [pose for pose, _ in self._view_arc(n, depth)]

    def _view_arc(self, n, depth):
        """``(pose, (target, angle))`` of the views of :meth:`view_poses`."""
        T = self.world_from_camera
        if depth is None:
            depth = self.render().depth
        d = float(np.nanmedian(depth)) if np.isfinite(depth).any() else 5.0
        target = T[:3, 3] + d * T[:3, 2]
        angles = np.linspace(-math.radians(20), math.radians(20), n + 1)
        angles = np.delete(angles, np.argmin(np.abs(angles)))
        return [(self._arc_pose(target, a), (target, a)) for a in angles]

    def _arc_pose(self, target, angle):
        """The main camera turned by ``angle`` (radians) about the vertical through ``target``."""
        c, s = math.cos(angle), math.sin(angle)
        M = np.eye(4)
        M[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1.0]]
        M[:3, 3] = target - M[:3, :3] @ target
        return M @ self.world_from_camera

    def render_views(self, n, depth=None):
        """``n`` views around the scene with their poses (multi-view sets).

        ``depth``: the main view's depth, if already rendered (saves a render).
        A view on :meth:`view_poses`' arc whose camera ended up in or against
        something (a room's wall: its median depth under
        :data:`MIN_VIEW_DEPTH_RATIO` of the main view's) is rendered again
        swung half as far, up to four times; the pose returned is the one
        rendered.  A world that overrides :meth:`view_poses` gets its poses
        rendered as given.

        Parameters
        ----------
        n : int
            Number of views, >= 1.
        depth : ndarray of shape (H, W), optional
            The main view's z-depth, metres; None renders it.

        Returns
        -------
        list of View
            ``n`` views, each with its ``world_from_camera``.

        Raises
        ------
        InvalidInputError
            If ``n`` is not a positive integer (and as :meth:`render`).
        """
        if int(n) != n or n < 1:
            raise InvalidInputError(f"views must be a positive integer, got {n!r}")
        if depth is None:
            depth = self.render().depth
        if type(self).view_poses is not SimWorld.view_poses:  # a world's own path, as given
            return [self.render(T) for T in self.view_poses(int(n), depth)]
        ref = float(np.nanmedian(depth)) if np.isfinite(depth).any() else None
        views = []
        for pose, (target, angle) in self._view_arc(int(n), depth):
            view = self.render(pose)
            for _ in range(4):
                fin = np.isfinite(view.depth)
                if ref is None or (fin.any() and
                                   np.median(view.depth[fin]) >= MIN_VIEW_DEPTH_RATIO * ref):
                    break
                angle *= 0.5
                view = self.render(self._arc_pose(target, angle))
            views.append(view)
        return views

    def project(self, points, view):
        """Pixel coordinates and depth of world points in a view.

        Parameters
        ----------
        points : array_like of shape (N, 3)
        view : View

        Returns
        -------
        uv : ndarray of shape (N, 2)
            ``(col, row)`` in the package convention.
        z : ndarray of shape (N,)
            Depth along the optical axis (negative: behind the camera).
        """
        P = np.atleast_2d(np.asarray(points, np.float64))
        cam = (np.linalg.inv(view.world_from_camera) @ np.c_[P, np.ones(len(P))].T)[:3].T
        K = view.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K.fx * cam[:, 0] / cam[:, 2] + K.cx
            v = K.fy * cam[:, 1] / cam[:, 2] + K.cy
        return np.stack([u, v], 1), cam[:, 2]

    def camera_intrinsics(self, fov_deg):
        """Centred intrinsics of the render size with a horizontal field of view.

        Parameters
        ----------
        fov_deg : float
            Horizontal field of view, degrees, in (0, 180).

        Returns
        -------
        CameraIntrinsics
            Of ``self.width`` x ``self.height``, square pixels.

        Raises
        ------
        InvalidInputError
            If ``fov_deg`` is not in (0, 180).
        """
        return CameraIntrinsics.from_fov(self.width, self.height, fov_deg)


# ---------------------------------------------------------------------- labels in a view

def keypoint_visibility(world, view, points, slack=0.0, *, tol=0.003, pixels=1.0):
    """Project world points into a view and tell which are seen.

    A point is visible when it projects inside the image in front of the
    camera and the surface the view sees at its pixel is the point's: the
    view's depth ``d`` there and the point's depth ``z`` satisfy
    ``-(tol + slack + g) <= d - z <= tol + g``, where ``g`` is ``pixels``
    times the local depth change per pixel (one-sided differences, so a
    depth edge next to the pixel does not count) and ``slack`` lets a
    point on the axis of a thin part (a handle, a stem) sit behind the
    part's front surface.  Parts much thinner than a pixel can pass as
    visible without being drawn; render at 160 x 120 or more for such labels.

    Parameters
    ----------
    world : SimWorld
    view : View
    points : array_like of shape (N, 3)
        World coordinates, metres.
    slack : float or array_like of shape (N,)
        How far (metres) the seen surface may lie in front of each point.
    tol : float
        Depth tolerance, metres.
    pixels : float
        How many pixels' worth of local depth change is also tolerated.

    Returns
    -------
    uv : ndarray of shape (N, 2)
        ``(col, row)``; NaN behind the camera.
    z : ndarray of shape (N,)
    visible : ndarray of shape (N,), bool
    """
    P = np.atleast_2d(np.asarray(points, np.float64))
    uv, z = world.project(P, view)
    uv = np.where((z > 1e-9)[:, None], uv, np.nan)
    H, W = view.depth.shape
    with np.errstate(invalid="ignore"):
        col, row = np.rint(uv[:, 0]), np.rint(uv[:, 1])
        inside = (z > world.near) & (col >= 0) & (col <= W - 1) & (row >= 0) & (row <= H - 1)
    c = np.where(inside, col, 0).astype(np.int64)
    r = np.where(inside, row, 0).astype(np.int64)
    D = view.depth.astype(np.float64)
    d = D[r, c]

    def step(dr, dc):
        return np.abs(D[np.clip(r + dr, 0, H - 1), np.clip(c + dc, 0, W - 1)] - d)

    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN neighbours
        g = (np.nan_to_num(np.nanmin(np.stack([step(0, 1), step(0, -1)]), 0))
             + np.nan_to_num(np.nanmin(np.stack([step(1, 0), step(-1, 0)]), 0)))
        diff = d - z
        visible = (inside & np.isfinite(d) & (diff <= tol + pixels * g)
                   & (diff >= -(tol + np.asarray(slack, np.float64) + pixels * g)))
    return uv, z, visible


def _uv_list(uv):
    return [None if not np.isfinite(q).all() else [float(q[0]), float(q[1])] for q in uv]


def _polygon(world, view, points):
    uv, z = world.project(points, view)
    if not (z > world.near).all():
        return None
    return shapes.convex_hull_2d(uv).round(2).tolist()
