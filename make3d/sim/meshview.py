"""Off-screen views of a photo's 3D model: a preview from a new viewpoint and fly-throughs.

The mesh (:class:`make3d.core.mesh.SceneMesh`, OpenCV camera frame of the
photo) is loaded into a pybullet DIRECT client as textured visual shapes in
that frame, and rendered with TinyRenderer (pybullet's CPU rasteriser, no
display or GPU needed) through :func:`make3d.sim.camera.render_camera`.
Lighting is switched off (ambient 1, no diffuse or specular), so a surface
shows the photo's own colour; seen from the photo's camera the render is the
photo.  Pixels where nothing is hit (disoccluded space behind foreground
objects, dropped sky) get ``background``.

Viewpoints orbit a pivot on the optical axis at the scene's median depth
(:func:`preview_pose`): a yaw of 15 degrees to the side and a step forward of
10% of the median depth by default, so that near objects visibly move
against far ones.

A point cloud (:class:`make3d.core.mesh.PointCloud`) is rendered as what it
is, points: each becomes a small square facing the photo's camera
(:func:`splat_mesh`), :data:`SPLAT_SCALE` times its sampling step wide in
the photo, in the point's own colour (from a texture of one pixel per
point), so the render shows the points written, not a surface.
"""

import math
import os
import tempfile

import numpy as np

from make3d.core._checks import check_image_values
from make3d.core.camera import scale_intrinsics
from make3d.core.imageops import fit_size
from make3d.core.mesh import PointCloud, SceneMesh, _quads_to_triangles
from make3d.errors import InvalidInputError

__all__ = ["MeshView", "preview_pose", "flythrough_poses", "render_preview",
           "render_flythrough", "splat_mesh", "PREVIEW_YAW_DEG", "PREVIEW_FORWARD",
           "SPLAT_SCALE", "MAX_SPLATS"]

#: Default yaw of the preview viewpoint, degrees (positive: to the right).
PREVIEW_YAW_DEG = 15.0
#: Default forward step of the preview, as a fraction of the median scene depth.
PREVIEW_FORWARD = 0.1
#: pybullet refuses visual shapes of more than 131072 vertices or 174762
#: triangles; meshes are loaded in chunks of this many faces (<= 120000 vertices).
_CHUNK_FACES = 40_000
_NO_LIGHT = {"ambient": 1.0, "diffuse": 0.0, "specular": 0.0}
#: Side of a point's square in a render, in sampling steps of the cloud (above 1, so
#: neighbouring points still touch when seen from a little aside).
SPLAT_SCALE = 1.5
#: Most points drawn (two triangles each, about the faces of a default mesh, so a preview
#: takes as long); a denser cloud is drawn as every k-th point of its grid, k times larger.
MAX_SPLATS = 40_000


def splat_mesh(cloud, *, scale=SPLAT_SCALE, max_splats=MAX_SPLATS):
    """A point cloud as a mesh of small squares, one per point, and their colours as a texture.

    Point ``i`` at depth ``z`` becomes a square in the plane of constant
    ``z`` (facing the photo's camera), centred on it, ``scale * step``
    pixels of the cloud's camera wide (``scale * step * z / fx`` metres),
    textured with pixel ``i`` of a ``T`` x ``T`` texture holding the point's
    colour (``T = ceil(sqrt(N))``).  A cloud of more than ``max_splats``
    points is thinned to every ``k``-th point of its sampling grid in each
    direction (``k = ceil(sqrt(N / max_splats))``), each drawn ``k`` times
    as wide over the ``k`` x ``k`` block it stands for.

    Parameters
    ----------
    cloud : PointCloud
    scale : float, optional
    max_splats : int, optional

    Returns
    -------
    mesh : SceneMesh
        ``4 N`` vertices and ``2 N`` faces (``backdrop`` from the points').
    texture : ndarray of shape (T, T, 3), uint8

    Raises
    ------
    InvalidInputError
        If ``cloud`` is not a non-empty PointCloud or ``scale`` is not positive.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import point_cloud_from_planes
    >>> from make3d.sim.meshview import splat_mesh
    >>> k = CameraIntrinsics.from_fov(4, 3, 60.0)
    >>> pc = point_cloud_from_planes(np.zeros((3, 4), np.int32), [[0, 0, 0.5]], k,
    ...                              np.ones((3, 4, 3)))
    >>> mesh, tex = splat_mesh(pc)
    >>> mesh.n_vertices, mesh.n_faces, tex.shape
    (48, 24, (4, 4, 3))
    """
    if not isinstance(cloud, PointCloud):
        raise InvalidInputError(f"cloud must be a PointCloud, got {type(cloud).__name__}")
    if cloud.n_points == 0:
        raise InvalidInputError("the point cloud is empty: nothing to render")
    if not scale > 0:
        raise InvalidInputError(f"scale must be positive, got {scale}")
    k = cloud.intrinsics
    step = max(int(cloud.step), 1)
    pts = np.asarray(cloud.points, np.float64)
    colors = np.asarray(cloud.colors, np.uint8)
    backdrop = np.asarray(cloud.backdrop, bool)
    n = len(pts)
    thin = max(1, math.ceil(math.sqrt(n / max(int(max_splats), 1))))
    if thin > 1:    # grid position of each point (it lies on its pixel's ray)
        with np.errstate(divide="ignore", invalid="ignore"):
            col = np.rint((k.fx * pts[:, 0] / pts[:, 2] + k.cx - step // 2) / step)
            row = np.rint((k.fy * pts[:, 1] / pts[:, 2] + k.cy - step // 2) / step)
        keep = (np.nan_to_num(col) % thin == 0) & (np.nan_to_num(row) % thin == 0)
        pts, colors, backdrop = pts[keep], colors[keep], backdrop[keep]
        n = len(pts)
    z = pts[:, 2]
    half = 0.5 * float(scale) * step * thin * z
    shift = 0.5 * (thin - 1) * step * z     # to the centre of the block
    dx, dy = half / k.fx, half / k.fy
    # corners TL TR BR BL in the image (x right, y down)
    sx = np.array([-1.0, 1.0, 1.0, -1.0])
    sy = np.array([-1.0, -1.0, 1.0, 1.0])
    v = np.repeat(pts[:, None, :], 4, axis=1)
    v[:, :, 0] += (shift / k.fx)[:, None] + dx[:, None] * sx
    v[:, :, 1] += (shift / k.fy)[:, None] + dy[:, None] * sy
    side = max(1, math.ceil(math.sqrt(n)))
    tex = np.zeros((side * side, 3), np.uint8)
    tex[:n] = colors
    i = np.arange(n)
    uv = np.stack([(i % side + 0.5) / side, 1.0 - (i // side + 0.5) / side], axis=1)
    faces = _quads_to_triangles(np.arange(4 * n, dtype=np.int64).reshape(n, 4))
    mesh = SceneMesh(v.reshape(-1, 3), faces, np.repeat(uv, 4, axis=0), k,
                     np.repeat(backdrop, 2), 0, {"splats": n, "thin": thin})
    return mesh, tex.reshape(side, side, 3)


def _viewable(model, texture):
    """(mesh, texture, texture_size) to render ``model``: a SceneMesh, or a PointCloud's splats."""
    if isinstance(model, PointCloud):
        mesh, tex = splat_mesh(model)
        return mesh, tex, max(2048, tex.shape[0])   # one pixel per point: never resized
    if texture is None:
        raise InvalidInputError("a mesh needs its texture (the photo) to be rendered")
    return model, texture, 2048


def _scene_depth(mesh):
    """Median and extremes of the z of the mesh's non-backdrop vertices (metres)."""
    if mesh.n_faces == 0:
        raise InvalidInputError("the mesh has no faces: nothing to render")
    faces = mesh.faces[~mesh.backdrop] if (~mesh.backdrop).any() else mesh.faces
    z = mesh.vertices[np.unique(faces.ravel()), 2]
    z = z[np.isfinite(z) & (z > 0)]
    if not len(z):
        raise InvalidInputError("the mesh lies behind the camera: nothing to render")
    zall = mesh.vertices[:, 2]
    return float(np.median(z)), float(np.min(zall[zall > 0])), float(np.max(zall))


def _orbit(pivot_z, yaw_deg, forward_m):
    """world_from_camera: yaw about the vertical (y) axis through (0, 0, pivot_z), then forward."""
    a = math.radians(yaw_deg)
    R = np.array([[math.cos(a), 0.0, math.sin(a)],
                  [0.0, 1.0, 0.0],
                  [-math.sin(a), 0.0, math.cos(a)]])
    pivot = np.array([0.0, 0.0, pivot_z])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = pivot - R @ pivot + R @ np.array([0.0, 0.0, forward_m])
    return T


def preview_pose(mesh, yaw_deg=PREVIEW_YAW_DEG, forward=PREVIEW_FORWARD):
    """A new viewpoint of the model: orbited ``yaw_deg`` about the median depth, stepped forward.

    Parameters
    ----------
    mesh : SceneMesh
    yaw_deg : float
        Positive moves the camera to the right (it turns left, toward the pivot).
    forward : float
        Step along the new viewing direction, as a fraction of the median
        scene depth.

    Returns
    -------
    ndarray of shape (4, 4), float64
        ``world_from_camera`` in the photo's camera frame (OpenCV convention).
    """
    zmed, _, _ = _scene_depth(mesh)
    # orbiting to the right means rotating the camera by -yaw about y (y points down)
    return _orbit(zmed, -float(yaw_deg), float(forward) * zmed)


def flythrough_poses(mesh, frames, yaw_deg=PREVIEW_YAW_DEG, forward=PREVIEW_FORWARD):
    """Poses of a looping fly-through: swing left and right by ``yaw_deg`` while stepping forward.

    Frame ``i`` of ``n`` (``t = i / n``) has yaw ``yaw_deg * sin(2 pi t)`` and
    forward step ``forward * (1 - cos(2 pi t)) / 2`` of the median depth, so
    the sequence starts at the photo's viewpoint and loops smoothly.

    Parameters
    ----------
    mesh : SceneMesh
        Gives the median depth (of its non-backdrop vertices).
    frames : int
        Number of frames n, >= 1.
    yaw_deg : float
        Largest swing, degrees (as :func:`preview_pose`).
    forward : float
        Largest forward step, as a fraction of the median scene depth.

    Returns
    -------
    list of ndarray of shape (4, 4), float64
        ``world_from_camera`` of each frame in the photo's camera frame
        (OpenCV convention); frame 0 is ``np.eye(4)``.

    Raises
    ------
    InvalidInputError
        If ``frames < 1``, or the mesh has no faces or lies behind the camera.
    """
    frames = int(frames)
    if frames < 1:
        raise InvalidInputError(f"frames must be at least 1, got {frames}")
    zmed, _, _ = _scene_depth(mesh)
    t = np.arange(frames) / frames
    return [_orbit(zmed, -yaw_deg * math.sin(2 * math.pi * ti),
                   forward * zmed * (1 - math.cos(2 * math.pi * ti)) / 2) for ti in t]


class MeshView:
    """A textured mesh loaded into its own pybullet client, ready to render.

    Parameters
    ----------
    mesh : SceneMesh
    texture : ndarray of shape (H, W, 3)
        The photo, float in [0, 1] or uint8.
    texture_size : int, optional
        Longest side of the texture handed to the renderer.

    Use it as a context manager (``with MeshView(mesh, photo) as view:
    rgb, depth = view.render(preview_pose(mesh))``) or call :meth:`close`.
    """

    def __init__(self, mesh, texture, *, texture_size=2048):
        import cv2

        from make3d.io.images import write_image
        from make3d.sim.camera import connect, import_pybullet

        self._p = import_pybullet()
        self.mesh = mesh
        self.zmed, self.zmin, self.zmax = _scene_depth(mesh)
        img = np.asarray(texture)
        if img.ndim != 3 or img.shape[2] != 3:
            raise InvalidInputError(f"texture must be an (H, W, 3) RGB image, got {img.shape}")
        if img.dtype != np.uint8:
            img = check_image_values(img, "texture").astype(np.float32)
            img = (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)
        H, W = img.shape[:2]
        w, h = fit_size(W, H, texture_size, texture_size)
        if (w, h) != (W, H):
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        self.client = connect()
        p = self._p
        try:
            with tempfile.TemporaryDirectory(prefix="make3d-view-") as tmp:
                path = os.path.join(tmp, "texture.png")
                write_image(path, img)
                tex = p.loadTexture(path, physicsClientId=self.client)
            for i in range(0, mesh.n_faces, _CHUNK_FACES):
                f = mesh.faces[i:i + _CHUNK_FACES]
                used, inv = np.unique(f.ravel(), return_inverse=True)
                shape = p.createVisualShape(
                    p.GEOM_MESH, vertices=mesh.vertices[used].tolist(),
                    indices=inv.astype(int).tolist(), uvs=mesh.uv[used].tolist(),
                    physicsClientId=self.client)
                body = p.createMultiBody(baseVisualShapeIndex=shape,
                                         physicsClientId=self.client)
                p.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1],
                                    physicsClientId=self.client)
        except BaseException:
            self.close()
            raise

    def render(self, world_from_camera, intrinsics=None, *, size=800, background=(0, 0, 0)):
        """Render the model from a camera pose.

        Parameters
        ----------
        world_from_camera : array_like of shape (4, 4)
            In the photo's camera frame (OpenCV convention); ``np.eye(4)`` is
            the photo's own viewpoint.
        intrinsics : CameraIntrinsics, optional
            Default: the mesh's camera scaled so its longest side is ``size``.
        size : int
            Longest side of the default image, pixels.
        background : tuple of 3 int
            RGB where nothing is hit.

        Returns
        -------
        rgb : ndarray of shape (H, W, 3), uint8
        depth : ndarray of shape (H, W), float32
            z-depth from the new camera, metres; NaN where nothing is hit.
        """
        from make3d.sim.camera import render_camera

        if intrinsics is None:
            k = self.mesh.intrinsics
            w, h = fit_size(k.width, k.height, size, size) if max(k.width, k.height) > size \
                else _enlarge(k.width, k.height, size)
            intrinsics = scale_intrinsics(k, w, h)
        near = max(1e-3, 0.2 * self.zmin)
        far = 4.0 * self.zmax + self.zmed
        rgb, depth, seg = render_camera(self.client, intrinsics, world_from_camera, near, far,
                                        light=_NO_LIGHT)
        rgb[seg < 0] = np.asarray(background, np.uint8)
        return rgb, depth

    def close(self):
        """Disconnect the pybullet client (idempotent)."""
        client = getattr(self, "client", None)
        if client is not None:
            try:
                self._p.disconnect(physicsClientId=client)
            except self._p.error:  # pragma: no cover - already gone
                pass
            self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _enlarge(width, height, size):
    s = size / max(width, height)
    return max(1, round(width * s)), max(1, round(height * s))


def render_preview(mesh, texture=None, *, yaw_deg=PREVIEW_YAW_DEG, forward=PREVIEW_FORWARD,
                   size=800, background=(0, 0, 0)):
    """One view of the model from :func:`preview_pose`.

    Parameters
    ----------
    mesh : SceneMesh or PointCloud
        A point cloud is rendered as its points (:func:`splat_mesh`).
    texture : ndarray of shape (H, W, 3), optional
        The photo; needed for a mesh, not used for a point cloud.
    yaw_deg, forward : float
        The viewpoint, as :func:`preview_pose`: degrees of orbit (positive:
        to the right) and a step forward as a fraction of the median depth.
    size : int
        Longest side of the image, pixels.
    background : tuple of 3 int
        RGB (0-255) where nothing is hit.

    Returns
    -------
    ndarray of shape (h, w, 3), uint8
        Longest side ``size``.

    Raises
    ------
    InvalidInputError
        If a mesh comes without its texture, the texture is not an (H, W, 3)
        image, or there is nothing to render (no faces, an empty point cloud,
        everything behind the camera).
    DependencyNotInstalled
        If pybullet is not installed.
    """
    mesh, texture, tsize = _viewable(mesh, texture)
    with MeshView(mesh, texture, texture_size=tsize) as view:
        return view.render(preview_pose(mesh, yaw_deg, forward), size=size,
                           background=background)[0]


def render_flythrough(mesh, texture, frames, *, yaw_deg=PREVIEW_YAW_DEG,
                      forward=PREVIEW_FORWARD, size=640, background=(0, 0, 0), callback=None):
    """Frames of :func:`flythrough_poses`, one at a time.

    ``mesh`` and ``texture`` are as in :func:`render_preview` (a point cloud
    is rendered as its points).

    Parameters
    ----------
    mesh : SceneMesh or PointCloud
    texture : ndarray of shape (H, W, 3) or None
        The photo; needed for a mesh, not used for a point cloud.
    frames : int
        Number of frames, >= 1 (:func:`flythrough_poses`).
    yaw_deg, forward : float
        Largest swing (degrees) and forward step (fraction of the median
        depth), as :func:`flythrough_poses`.
    size : int
        Longest side of each frame, pixels.
    background : tuple of 3 int
        RGB (0-255) where nothing is hit.
    callback : callable, optional
        Called as ``callback(done, total)`` after each frame is yielded.

    Yields
    ------
    ndarray of shape (h, w, 3), uint8
        One frame, longest side ``size``.

    Raises
    ------
    InvalidInputError, DependencyNotInstalled
        As :func:`render_preview` and :func:`flythrough_poses`, or for a
        ``callback`` that is not callable (raised when the first frame is
        asked for: this is a generator).
    """
    if callback is not None and not callable(callback):
        raise InvalidInputError(f"callback must be callable (callback(done, total)), got "
                                f"{type(callback).__name__}")
    mesh, texture, tsize = _viewable(mesh, texture)
    poses = flythrough_poses(mesh, frames, yaw_deg, forward)
    with MeshView(mesh, texture, texture_size=tsize) as view:
        for i, T in enumerate(poses):
            yield view.render(T, size=size, background=background)[0]
            if callback is not None:
                callback(i + 1, len(poses))
