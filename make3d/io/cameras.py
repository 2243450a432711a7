"""Camera files of multi-view photo sets.

:func:`read_strecha_camera` reads the ``NAME.camera`` files of Strecha et
al.'s (2008) sets (fountain-P11, Herz-Jesu-P8, ...): the intrinsic matrix,
a distortion line, the camera-to-world rotation ``R``, the camera centre
``C`` and the image size; the projection is ``P = K [R^T | -R^T C]``.
"""

from pathlib import Path

import numpy as np

from make3d.errors import FormatError

__all__ = ["read_strecha_camera"]


def read_strecha_camera(path):
    """Intrinsics and pose of a Strecha ``.camera`` file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    K : ndarray of shape (3, 3)
    world_from_camera : ndarray of shape (4, 4)
        ``[[R, C], [0, 1]]``: camera (OpenCV frame) -> world, metres.
    size : (int, int)
        Image width and height in pixels.

    Raises
    ------
    FormatError
        If the file cannot be read or is not in this format, or the
        distortion is not zero (make3d's calibrated matching assumes none).
    """
    path = Path(path)
    try:
        rows = [line.split() for line in path.read_text(encoding="utf-8").splitlines()
                if line.strip()]
        K = np.array(rows[0:3], dtype=np.float64)
        dist = np.array(rows[3], dtype=np.float64)
        R = np.array(rows[4:7], dtype=np.float64)
        C = np.array(rows[7], dtype=np.float64)
        width, height = (int(v) for v in rows[8])
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: cannot read camera file ({exc})") from None
    except (ValueError, IndexError):
        raise FormatError(f"{path}: not a Strecha camera file (expected K, distortion, R, C "
                          f"and 'width height' on 9 lines of numbers)") from None
    if K.shape != (3, 3) or R.shape != (3, 3) or C.shape != (3,):
        raise FormatError(f"{path}: not a Strecha camera file (K, R or C has the wrong size)")
    if not (np.isfinite(K).all() and np.isfinite(R).all() and np.isfinite(C).all()):
        raise FormatError(f"{path}: camera file holds non-finite numbers")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise FormatError(f"{path}: R is not a rotation")
    if np.any(dist != 0):
        raise FormatError(f"{path}: lens distortion {dist.tolist()} is not supported "
                          f"(undistort the photos first)")
    if width < 1 or height < 1:
        raise FormatError(f"{path}: image size {width}x{height}")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, C
    return K, T, (width, height)
