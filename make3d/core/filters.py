"""The Make3D filter bank: 17 texture, colour and oriented-edge filters (seed §2.4, Fig. 2.4).

The seed applies 17 filters to a YCbCr image:

* the 9 Laws' 3x3 masks on Y (texture energy: local averaging, edges, spots);
* the first Laws' mask (local average) on Cb and on Cr (haze, low-frequency colour);
* 6 oriented edge detectors on Y, 30 degrees apart (texture gradients).

The thesis shows the kernels only as a figure, so the choices made here are:

* Laws' masks are the outer products of ``L3 = [1, 2, 1]``, ``E3 = [-1, 0, 1]`` and
  ``S3 = [-1, 2, -1]``, unnormalised (so ``L3L3`` of a constant ``v`` is ``16 v``).
  The name ``"AB"`` means ``outer(A, B)``: ``A`` runs down the rows and ``B`` along the
  columns, so ``L3E3`` differentiates along the columns and responds to vertical edges.
* The oriented edge filters are the Nevatia-Babu 5x5 masks (Nevatia and Babu, 1980), divided
  by 100 so their entries lie in [-1, 1] like the Laws' masks.  They are chosen over oriented
  derivative-of-Gaussian kernels because a first derivative of a Gaussian is *steerable*: its
  six orientations are linear combinations of only two kernels, so their responses carry no
  more linear information than two filters.  The Nevatia-Babu masks are step-edge templates
  (each entry is ``100 * (2a - 1)`` with ``a`` the fraction of the pixel on the positive side
  of a line through the centre), six genuinely different filters, and the 5x5 kernels that the
  Make3D figure shows.  Mask ``edgeDDD`` has its positive side in direction ``DDD`` degrees,
  measured counter-clockwise from the +column axis with the row axis pointing *up* (image
  rows grow downwards, so 90 degrees means "bright above").  ``edge000`` therefore responds
  most to a vertical step edge and ``edge090`` to a horizontal one.

Filtering is correlation (``cv2.filter2D``) with reflected borders
(``cv2.BORDER_REFLECT_101``, "gfedcb|abcdefgh"), so a constant image gives exactly zero at the
borders too.  Downstream features use ``|response|``, for which correlation and convolution
agree.
"""

import logging

import cv2
import numpy as np
from skimage.util import img_as_float32

from make3d.core._checks import check_image_values, check_shape
from make3d.errors import InvalidInputError

log = logging.getLogger(__name__)

__all__ = ["FILTER_NAMES", "EDGE_ANGLES_DEG", "filter_bank", "filter_kernels", "rgb_to_ycbcr"]

_L3 = np.array([1.0, 2.0, 1.0])
_E3 = np.array([-1.0, 0.0, 1.0])
_S3 = np.array([-1.0, 2.0, -1.0])
_LAWS_1D = {"L3": _L3, "E3": _E3, "S3": _S3}

#: Orientations of the six edge filters, degrees.
EDGE_ANGLES_DEG = (0, 30, 60, 90, 120, 150)

# Nevatia-Babu 5x5 masks (R. Nevatia and K. R. Babu, "Linear feature extraction and
# description", CVGIP 13, 1980), the classic table; tests check it against the area rule.
_NB_0 = [[-100, -100, 0, 100, 100]] * 5
_NB_30 = [[-100, 32, 100, 100, 100],
          [-100, -78, 92, 100, 100],
          [-100, -100, 0, 100, 100],
          [-100, -100, -92, 78, 100],
          [-100, -100, -100, -32, 100]]
_NB_60 = [[100, 100, 100, 100, 100],
          [-32, 78, 100, 100, 100],
          [-100, -92, 0, 92, 100],
          [-100, -100, -100, -78, 32],
          [-100, -100, -100, -100, -100]]
_NB = {0: np.array(_NB_0, dtype=np.float64),
       30: np.array(_NB_30, dtype=np.float64),
       60: np.array(_NB_60, dtype=np.float64)}
_NB[90] = _NB[0].T[::-1].copy()      # bright above: rotate the 0-degree mask by +90 degrees
_NB[120] = _NB[60][:, ::-1].copy()   # mirror of 60 about the vertical axis
_NB[150] = _NB[30][:, ::-1].copy()   # mirror of 30 about the vertical axis

#: The 17 filter names, in the order of the last axis of :func:`filter_bank`.
FILTER_NAMES = tuple(
    [f"{a}{b}_Y" for a in ("L3", "E3", "S3") for b in ("L3", "E3", "S3")]
    + ["L3L3_Cb", "L3L3_Cr"]
    + [f"edge{t:03d}_Y" for t in EDGE_ANGLES_DEG])

# BT.601 full-range ("JPEG") RGB -> YCbCr on [0, 1]; the chroma rows sum to 0, so grey maps
# to Cb = Cr = 0.5 exactly.
_YCBCR = np.array([[0.299, 0.587, 0.114, 0.0],
                   [-0.168736, -0.331264, 0.5, 0.5],
                   [0.5, -0.418688, -0.081312, 0.5]], dtype=np.float64)


def filter_kernels():
    """The 17 correlation kernels and the channel each is applied to.

    Returns
    -------
    kernels : list of (ndarray, int)
        ``(kernel, channel)`` pairs in :data:`FILTER_NAMES` order; ``kernel`` is float32 of
        shape (3, 3) or (5, 5) and ``channel`` indexes the YCbCr image (0 = Y, 1 = Cb,
        2 = Cr).
    """
    out = []
    for a in ("L3", "E3", "S3"):
        for b in ("L3", "E3", "S3"):
            out.append((np.outer(_LAWS_1D[a], _LAWS_1D[b]).astype(np.float32), 0))
    lave = np.outer(_L3, _L3).astype(np.float32)
    out += [(lave, 1), (lave.copy(), 2)]
    out += [((_NB[t] / 100.0).astype(np.float32), 0) for t in EDGE_ANGLES_DEG]
    return out


def _as_rgb_float(image, name="image"):
    """Validate an (H, W, 3) image and convert it to float32 in [0, 1] (uint8 is scaled)."""
    image = np.asarray(image)
    check_shape(image, ("H", "W", 3), name)
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise InvalidInputError(f"{name} must be non-empty, got shape {image.shape}")
    check_image_values(image, name)        # uint8, uint16 or float in [0, 1]
    return img_as_float32(image)


def rgb_to_ycbcr(image):
    """Convert RGB to YCbCr (ITU-R BT.601, full range) on the unit scale.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        RGB image; floats are taken to be in [0, 1], integers are scaled by their dtype's
        maximum (uint8 by 255).

    Returns
    -------
    ycbcr : ndarray of shape (H, W, 3), float32
        ``Y = 0.299 R + 0.587 G + 0.114 B`` in [0, 1]; ``Cb`` and ``Cr`` centred at 0.5
        (grey gives exactly 0.5), in [0, 1] for RGB in [0, 1].

    Raises
    ------
    InvalidInputError
        If the shape is not (H, W, 3), the dtype is not numeric, or a float image has
        NaNs or values outside [0, 1].

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.filters import rgb_to_ycbcr
    >>> ycc = rgb_to_ycbcr(np.full((2, 2, 3), 0.25, np.float32))
    >>> [round(float(v), 4) for v in ycc[0, 0]]
    [0.25, 0.5, 0.5]
    """
    img = _as_rgb_float(image)
    return cv2.transform(img, _YCBCR.astype(np.float32))


def filter_bank(image):
    """Responses of the 17 Make3D filters at every pixel.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        RGB image: uint8, uint16 (scaled by their maximum) or float in [0, 1].

    Returns
    -------
    responses : ndarray of shape (H, W, 17), float32, C-contiguous
        ``responses[..., n]`` is filter :data:`FILTER_NAMES` ``[n]`` correlated with its
        YCbCr channel (see the module docstring for the kernels, units and orientation
        convention).  Units are those of Y, Cb, Cr (unit scale) times the kernel gains:
        a constant grey ``v`` gives ``L3L3_Y = 16 v``, ``L3L3_Cb = L3L3_Cr = 8`` and 0 for
        every other filter.

    Raises
    ------
    InvalidInputError
        As for :func:`rgb_to_ycbcr`.

    Notes
    -----
    Takes about 11 ms for a 640x480 image (17 cv2.filter2D calls and one cv2.merge).

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.filters import filter_bank
    >>> r = filter_bank(np.full((8, 8, 3), 0.5, np.float32))
    >>> r.shape, float(r[4, 4, 0]), float(abs(r[..., 1:9]).max())
    ((8, 8, 17), 8.0, 0.0)
    """
    ycc = rgb_to_ycbcr(image)
    chans = cv2.split(ycc)
    outs = [cv2.filter2D(chans[c], cv2.CV_32F, k, borderType=cv2.BORDER_REFLECT_101)
            for k, c in filter_kernels()]
    # cv2.merge interleaves the 17 planes (3x faster than np.stack); the reshape restores
    # the shape where cv2 drops unit dimensions
    out = cv2.merge(outs).reshape(ycc.shape[0], ycc.shape[1], len(outs))
    return np.ascontiguousarray(out)
