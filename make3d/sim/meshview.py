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
"""

import math
import os
import tempfile

import numpy as np

from make3d.core._checks import check_image_values
from make3d.core.camera import scale_intrinsics
from make3d.core.imageops import fit_size
from make3d.errors import InvalidInputError

__all__ = ["MeshView", "preview_pose", "flythrough_poses", "render_preview",
           "render_flythrough", "PREVIEW_YAW_DEG", "PREVIEW_FORWARD"]

#: Default yaw of the preview viewpoint, degrees (positive: to the right).
PREVIEW_YAW_DEG = 15.0
#: Default forward step of the preview, as a fraction of the median scene depth.
PREVIEW_FORWARD = 0.1
#: pybullet refuses visual shapes of more than 131072 vertices or 174762
#: triangles; meshes are loaded in chunks of this many faces (<= 120000 vertices).
_CHUNK_FACES = 40_000
_NO_LIGHT = {"ambient": 1.0, "diffuse": 0.0, "specular": 0.0}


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

    Returns
    -------
    list of ndarray of shape (4, 4)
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


def render_preview(mesh, texture, *, yaw_deg=PREVIEW_YAW_DEG, forward=PREVIEW_FORWARD,
                   size=800, background=(0, 0, 0)):
    """One view of the model from :func:`preview_pose`.

    Returns
    -------
    ndarray of shape (h, w, 3), uint8
        Longest side ``size``.
    """
    with MeshView(mesh, texture) as view:
        return view.render(preview_pose(mesh, yaw_deg, forward), size=size,
                           background=background)[0]


def render_flythrough(mesh, texture, frames, *, yaw_deg=PREVIEW_YAW_DEG,
                      forward=PREVIEW_FORWARD, size=640, background=(0, 0, 0), callback=None):
    """Frames of :func:`flythrough_poses`, one at a time.

    Yields
    ------
    ndarray of shape (h, w, 3), uint8
    """
    poses = flythrough_poses(mesh, frames, yaw_deg, forward)
    with MeshView(mesh, texture) as view:
        for i, T in enumerate(poses):
            yield view.render(T, size=size, background=background)[0]
            if callback is not None:
                callback(i + 1, len(poses))
