"""Cameras in pybullet: OpenCV intrinsics and poses in, metric z-depth out.

pybullet renders with OpenGL matrices (camera looking down -z, y up, depth
buffer in [0, 1]).  make3d's convention is the OpenCV camera frame (x right,
y down, z forward), intrinsics ``K`` with the centre of pixel (0, 0) at
(0, 0), and poses ``world_from_camera``.  Everything is converted here, once:

* :func:`view_matrix` -- ``world_from_camera`` to pybullet's view matrix;
* :func:`projection_matrix` -- ``K``, near and far to pybullet's projection,
  including an off-centre principal point;
* :func:`depth_from_buffer` -- the depth buffer to z in metres (NaN where
  nothing was hit, i.e. at the far plane);
* :func:`render_camera` -- one render: RGB, z-depth, segmentation ids.

The renderer is TinyRenderer, pybullet's CPU rasteriser, so rendering needs
no display and no GPU, and gives the same pixels on every machine.
"""

import contextlib
import ctypes
import math
import os
import sys

import numpy as np

from make3d.errors import DependencyNotInstalled, InvalidInputError

__all__ = ["import_pybullet", "connect", "look_at", "view_matrix", "projection_matrix",
           "depth_from_buffer", "render_camera", "GL_FROM_CV"]

#: OpenGL camera frame from the OpenCV camera frame (flip y and z).
GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])

_PYBULLET = None


@contextlib.contextmanager
def _quiet_c_output():
    """Send C-level prints on fds 1 and 2 to /dev/null for the duration.

    pybullet prints a build banner and loader warnings straight to the file
    descriptors; stdout carries data only and stderr progress only.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError):  # pragma: no cover - closed/replaced stream
            pass
    saved = []
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:  # pragma: no cover - fd not open
                continue
        with open(os.devnull, "wb") as null:
            for fd, _ in saved:
                os.dup2(null.fileno(), fd)
        yield
    finally:
        _flush_c_stdio()
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)


def _flush_c_stdio():
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no C library handle
        pass


def import_pybullet():
    """Import pybullet without the banner it prints on import.

    Returns
    -------
    module
        The ``pybullet`` module.

    Raises
    ------
    DependencyNotInstalled
        If pybullet is not installed.
    """
    global _PYBULLET
    if _PYBULLET is None:
        try:
            with _quiet_c_output():
                import pybullet
        except ImportError as exc:
            raise DependencyNotInstalled(
                'pybullet is not installed; run: pip install pybullet (make3d\'s "sim" extra: '
                '`pip install ".[sim]"` in a make3d checkout)') from exc
        _PYBULLET = pybullet
    return _PYBULLET


def connect():
    """A new pybullet physics client in DIRECT mode (no window).

    Returns
    -------
    int
        The ``physicsClientId`` to pass to every pybullet call.

    Raises
    ------
    DependencyNotInstalled
        If pybullet is not installed (or cannot start a client).
    """
    p = import_pybullet()
    with _quiet_c_output():
        client = p.connect(p.DIRECT)
    if client < 0:  # pragma: no cover - DIRECT always connects
        raise DependencyNotInstalled("pybullet could not start a DIRECT physics client")
    return client


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """``world_from_camera`` of a camera at ``eye`` looking at ``target``.

    Parameters
    ----------
    eye, target : array_like of shape (3,)
        Metres, world frame.
    up : array_like of shape (3,)
        World direction that appears up in the image.

    Returns
    -------
    ndarray of shape (4, 4), float64
        Columns are the camera's x (right), y (down) and z (forward) axes and
        its centre, in world coordinates.

    Raises
    ------
    InvalidInputError
        If ``target`` equals ``eye``, or the view direction is parallel to
        ``up``.

    Examples
    --------
    >>> T = look_at([0, 0, 1], [5, 0, 1])
    >>> T[:3, 2].round(3).tolist(), T[:3, 1].round(3).tolist()
    ([1.0, 0.0, 0.0], [0.0, 0.0, -1.0])
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    if not np.linalg.norm(z) > 0:
        raise InvalidInputError(f"look_at needs target != eye, got eye={eye.tolist()}")
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if not np.linalg.norm(x) > 1e-9:
        raise InvalidInputError("look_at: the view direction is parallel to up; pick another up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def view_matrix(world_from_camera):
    """pybullet's view matrix (16 floats, column-major) of an OpenCV camera pose.

    Parameters
    ----------
    world_from_camera : array_like of shape (4, 4)
        Camera pose, OpenCV frame (x right, y down, z forward), metres.

    Returns
    -------
    list of float
        16 floats: OpenGL's ``gl_from_world``, column-major.

    Raises
    ------
    InvalidInputError
        If ``world_from_camera`` is not (4, 4).
    """
    T = np.asarray(world_from_camera, dtype=np.float64)
    if T.shape != (4, 4):
        raise InvalidInputError(f"world_from_camera must be (4, 4), got {T.shape}")
    gl_from_world = GL_FROM_CV @ np.linalg.inv(T)
    return gl_from_world.T.ravel().tolist()


def projection_matrix(intrinsics, near, far):
    """pybullet's projection matrix (16 floats, column-major) of pinhole intrinsics.

    Row 0 of the rendered image is the top row; pixel ``(r, c)`` sees the ray
    through image point ``(c, r)`` of ``K``.

    Parameters
    ----------
    intrinsics : CameraIntrinsics
    near, far : float
        Clipping distances in metres, ``0 < near < far``.

    Returns
    -------
    list of float
        16 floats, column-major.

    Raises
    ------
    InvalidInputError
        Unless ``0 < near < far < inf``.
    """
    if not 0 < near < far or not math.isfinite(far):
        raise InvalidInputError(f"need 0 < near < far < inf, got near={near}, far={far}")
    W, H = intrinsics.width, intrinsics.height
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * intrinsics.fx / W
    # TinyRenderer samples pixel (r, c) at window point (c, r + 1) of the
    # viewport (measured against ray-casts: tests/test_sim_camera.py), so the
    # principal point is shifted to put pixel centres on the rays of K.
    P[0, 2] = 1.0 - 2.0 * intrinsics.cx / W
    P[1, 1] = 2.0 * intrinsics.fy / H
    P[1, 2] = 2.0 * (intrinsics.cy + 1.0) / H - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.T.ravel().tolist()


def depth_from_buffer(buffer, near, far):
    """Metric z-depth from pybullet's depth buffer.

    Parameters
    ----------
    buffer : array_like of shape (H, W)
        Values in [0, 1] as returned by ``getCameraImage``.
    near, far : float
        The clipping distances of the projection.

    Returns
    -------
    ndarray of shape (H, W), float32
        z in metres; NaN where nothing was hit (buffer at the far plane).

    Examples
    --------
    >>> depth_from_buffer([[0.0, 1.0]], 0.1, 100.0).tolist()
    [[0.10000000149011612, nan]]
    """
    d = np.asarray(buffer, dtype=np.float64)
    z = far * near / (far - (far - near) * d)
    z[d >= 1.0 - 1e-7] = np.nan
    return z.astype(np.float32)


def render_camera(client, intrinsics, world_from_camera, near=0.05, far=200.0, *,
                  light=None, shadow=False):
    """Render RGB, z-depth and segmentation ids off-screen with TinyRenderer.

    Parameters
    ----------
    client : int
        pybullet ``physicsClientId``.
    intrinsics : CameraIntrinsics
    world_from_camera : array_like of shape (4, 4)
    near, far : float
        Clipping distances in metres; nothing beyond ``far`` is seen.
    light : dict, optional
        ``direction`` (3,), ``color`` (3,), ``ambient``, ``diffuse``,
        ``specular`` coefficients and ``distance`` for TinyRenderer's single
        light; missing keys keep pybullet's defaults.
    shadow : bool
        Cast shadows (slower).

    Returns
    -------
    rgb : ndarray of shape (H, W, 3), uint8
    depth : ndarray of shape (H, W), float32
        z-depth in metres, NaN where nothing was hit.
    seg : ndarray of shape (H, W), int32
        pybullet body id per pixel, -1 where nothing was hit.

    Raises
    ------
    InvalidInputError
        If ``world_from_camera`` is not (4, 4) or not ``0 < near < far < inf``.
    DependencyNotInstalled
        If pybullet is not installed.
    """
    p = import_pybullet()
    kw = {}
    if light:
        if "direction" in light:
            kw["lightDirection"] = [float(v) for v in light["direction"]]
        if "color" in light:
            kw["lightColor"] = [float(v) for v in light["color"]]
        for key, name in (("ambient", "lightAmbientCoeff"), ("diffuse", "lightDiffuseCoeff"),
                          ("specular", "lightSpecularCoeff"), ("distance", "lightDistance")):
            if key in light:
                kw[name] = float(light[key])
    W, H = intrinsics.width, intrinsics.height
    _, _, rgba, buf, seg = p.getCameraImage(
        W, H, viewMatrix=view_matrix(world_from_camera),
        projectionMatrix=projection_matrix(intrinsics, near, far),
        renderer=p.ER_TINY_RENDERER, shadow=int(bool(shadow)),
        physicsClientId=client, **kw)
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(H, W, 4)
    depth = depth_from_buffer(np.asarray(buf, dtype=np.float64).reshape(H, W), near, far)
    seg = np.asarray(seg, dtype=np.int32).reshape(H, W)
    return rgba[..., :3].copy(), depth, seg
