"""Stereo depth improved with monocular cues (seed Chapter 3.2).

A rectified pair (left image = reference) gives disparity ``g`` in pixels and
z-depth ``z = f * B / (g + doffs)`` (``docs/conventions.md``).  This module has
three parts, all on arrays:

Matching (§3.2.1)
    :func:`match_sad` is the seed's matcher: a sum-of-absolute-differences cost
    over a square window for every disparity of the search range (a cost
    volume built one disparity at a time with OpenCV box filters: no loop
    over pixels), winner-take-all, rejection of pixels with little texture and
    of matches that are not clearly better than every other disparity of the
    search (the uniqueness ratio), a left-right consistency check, and
    sub-pixel refinement.  :func:`match_sgbm` runs OpenCV's semi-global
    matcher with the same interface.  :data:`BACKENDS` names both.
Uncertainty (§3.2.2)
    Disparity errors have a standard deviation ``sigma_g`` (0.2 px, the
    seed's figure, :data:`SIGMA_G`), so the log depth has
    ``sigma = sigma_g / (g + doffs)`` (delta rule on ``log z = log(fB) -
    log(g + doffs)``): far points, with small disparities, are uncertain.
Fusion (§3.2.3)
    The stereo depth enters the monocular MRFs as one more L1 data term with
    weight ``1 / lambda_stereo``.  In the plane-parameter MRF
    (:func:`fuse_plane`) it is ``w |z_s R.alpha - 1|`` per stereo point, the
    same fractional form as the monocular term; in the point-wise Laplacian
    MRF (:func:`fuse_pointwise`, Eq. 3.2) it is ``|d_i - d_i,stereo| /
    lambda_i,stereo`` per patch.  Monocular cues fill what stereo cannot
    match (textureless areas, the left border, occlusions) and take over at
    range where ``sigma`` grows.

Choices where the seed is silent (digest, Chapter 3 open points 1-3)
--------------------------------------------------------------------
* ``lambda_stereo`` from ``sigma``: a Laplacian of standard deviation
  ``sigma`` has scale ``sigma / sqrt(2)``; per plane-MRF point the weight is
  ``MONO_LAMBDA / lambda_stereo`` divided by the number of stereo points of the
  superpixel (one superpixel's stereo points are not independent
  measurements), so a well-matched superpixel outweighs its monocular term by
  ``MONO_LAMBDA / lambda_stereo`` (about 100 at 50 px disparity).
* Missing stereo: no stereo term (weight 0), as the text implies.
* Window 7 px, uniqueness ratio 0.1 (the best cost must be 10 % below every
  disparity but its neighbours), texture threshold, left-right tolerance 1 px.
* Scale: the monocular model's metric scale is that of its training data;
  before fusion it is aligned to the stereo depth by the median log ratio
  over the matched pixels, so mono fills holes at the stereo's scale (this
  also makes fusion work with a nominal calibration).
* Output at full resolution: a pixel keeps its stereo disparity where it has
  one (optionally only within ``keep_px`` of the fused surface); an unmatched
  pixel that geometry explains as occluded (just left of a nearer surface,
  :func:`occlusion_holes`) takes the background's disparity; every other
  pixel takes the fused MRF surface, so mono fills textureless areas, the
  left border and what stereo rejected.  The fused surface's disparities are
  clipped to the searched range (from the calibration's ``ndisp``, the matched
  features or the caller): a small superpixel's plane extrapolated past it
  (seen on Middlebury Motorcycle: -30 px, 80 m, in a scene of 2-6 m) is no
  evidence of anything outside the range the pair was searched over.
* OpenCV's SGBM leaves the first ``num_disparities`` columns empty; the
  ``sgbm`` backend pads both images on the left so the left border is
  matched where its match lies inside the right image.
* The monocular part runs on a small working copy: stereo carries the
  detail.  320 x 240 (:data:`FUSION_SETTINGS`) for the point-wise fusion;
  for the plane fusion at most that, and 120/450 of the pair's long side for
  pairs up to 450 px (:func:`fusion_settings`), so that small pairs are not
  slowed by the copy's fixed costs.
"""

from dataclasses import dataclass, field, replace
import logging
import math
import numbers
import time

import cv2
import numpy as np

from make3d.core._checks import (check_image_values, check_number, check_options, unit_float,
                                 warn_if_8bit_in_16)
from make3d.core.camera import (CameraIntrinsics, depth_from_planes, pixel_rays, range_to_z,
                               z_to_range)
from make3d.core.model import check_model
from make3d.errors import InvalidInputError, import_kernels

_sk = import_kernels("_stereo_kernels")

log = logging.getLogger(__name__)

__all__ = ["SIGMA_G", "MONO_LAMBDA", "FUSION_SETTINGS", "FUSION_LONG_SIDES", "FUSION_TERMS",
           "fusion_settings", "BACKENDS", "FUSIONS", "StereoCalib",
           "StereoMatch", "StereoResult", "to_gray", "check_pair", "check_rectified",
           "feature_disparities", "row_offset_model", "disparity_range", "calib_search_limits",
           "match_sad", "match_sgbm", "opencv_sgbm", "match", "fill_holes", "occlusion_holes",
           "disparity_to_depth", "depth_to_disparity",
           "log_depth_sigma", "stereo_grid_terms", "smooth_stereo_grid", "fuse_plane",
           "fuse_pointwise_grid", "fuse_pointwise", "estimate_stereo_depth",
           "STEREO_WEIGHT_GRID", "STEREO_WEIGHT_MAX_PAIRS", "FusionCase", "fusion_case",
           "fit_stereo_weight"]

#: Standard deviation of the disparity, pixels (seed §3.2.2: "0.2 pixels").
SIGMA_G = 0.2
#: Laplacian scale assumed for the monocular log-depth term (about the
#: leave-scene-out error of the shipped model, |log z| ~ 0.28): the unit in
#: which the stereo weights are expressed relative to the monocular ones.
MONO_LAMBDA = 0.3
#: Matching backends.
BACKENDS = ("sgbm", "sad")
#: Fusion methods: the plane MRF (default), the point-wise Laplacian MRF, or none.
FUSIONS = ("plane", "point-laplacian", "none")
#: Pipeline settings of the monocular part of a fusion: a 320 x 240 working copy
#: (stereo carries the detail; on Middlebury this is as accurate as 640 x 480
#: and twice as fast).  The plane fusion shrinks it further for small pairs
#: (:func:`fusion_settings`); the point-wise fusion always uses it (its stereo
#: weight is learned on it).
FUSION_SETTINGS = {"work_long": 320, "work_short": 240}
#: The plane fusion's monocular working copy (:func:`fusion_settings`): its long side
#: for pairs of these long sides, (pair px, copy px), linear in between and constant
#: beyond, and never below :data:`FUSION_MIN_LONG_SIDE`.
FUSION_LONG_SIDES = ((0, 0), (450, 120), (650, 320))
#: The smallest long side of the plane fusion's monocular working copy, pixels.
FUSION_MIN_LONG_SIDE = 64
#: The plane fusion's MRF terms: no co-linearity term (make3d.core.depth.TERMS has it), so
#: no line detection either; the stereo points carry the straight edges.  Measured on the 25
#: pairs of bench/stereo.py with the shipped model (2026-12-20): fused bad-2 10.41 % against
#: 10.39 % with the term, every pair within 0.3 points (0.1 on the 2001/2003 pairs), and
#: 2-3 ms less on the smallest ones (of about 35).
FUSION_TERMS = ("connect", "coplanar")
#: Reference fractional error of the confidence map: confidence = 1 / (1 + sigma / this).
CONFIDENCE_SIGMA = 0.05

#: Smallest plausible stereo baseline (metres): a Middlebury calib.txt's baseline is in
#: millimetres, and one under 1 mm is a value in metres written there.
MIN_BASELINE_M = 1e-3
#: Largest baseline (metres) ``--baseline-m`` takes without a warning (a value in
#: millimetres by mistake would be 1000 times too large).
LARGE_BASELINE_M = 10.0

#: Rectification check: a pair is rejected when its row offset (:func:`check_rectified`:
#: the 95th percentile over the matched features of an affine row offset a + b x + c y
#: fitted to them) is larger than this (pixels) ...
MAX_ROW_OFFSET_PX = 2.0
#: A smaller offset from this on is worth a warning (``make3d stereo`` gives one): on
#: scikit-image's Motorcycle pair at half size, the right view moved down by 0.5, 1 and
#: 1.5 px raised make3d's SGBM bad-2 from 6.4 % to 6.7, 8.1 and 11.9 % and its unmatched
#: pixels from 7.9 % to 8.1, 10.1 and 15.1 %.  The 21 pairs of bench/stereo.py with enough
#: matches measure 0.05-0.72 px as they are (Playtable, imperfectly rectified, 0.72),
#: 0.69-1.98 px with the right view 1 px down; turned by 0.5 degree, 12 of the 13 pairs over
#: 650 px wide are refused (Vintage reads 1.89 px), by 1 degree all but Map and Cones
#: (2026-12-22).
WARN_ROW_OFFSET_PX = 0.75
#: ... on at least this many matches (fewer: the check cannot tell and passes).
MIN_FEATURE_MATCHES = 20
#: ORB features the check looks for on a pair whose long side is 480 px or more; a smaller
#: pair gets as many per pixel (at least half as many), so it is checked about twice as fast
#: (ranges as before on all 25 pairs of bench/stereo.py; Map 336 -> 171 matches).
CHECK_FEATURES = 800


# --------------------------------------------------------------------------- calibration

@dataclass(frozen=True)
class StereoCalib:
    """Calibration of a rectified pair: left camera, baseline and disparity offset.

    Parameters
    ----------
    fx, fy, cx, cy : float
        Left (reference) camera, pixels; centre of pixel (0, 0) at (0, 0).
    baseline_m : float
        Distance between the camera centres, metres (> 0).
    width, height : int
        Image size the calibration is for.
    doffs : float, optional
        ``cx_right - cx_left`` in pixels (Middlebury's ``doffs``): ``z = f B /
        (g + doffs)``.
    ndisp : int, optional
        Upper bound of the disparity the data set guarantees (Middlebury).

    Raises
    ------
    InvalidInputError
        If a focal length or the baseline is not positive and finite.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.stereo import StereoCalib
    >>> c = StereoCalib.from_focal_baseline(700.0, 0.12, 640, 480)
    >>> round(float(c.depth(np.float32(42.0))), 3)
    2.0
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float
    width: int
    height: int
    doffs: float = 0.0
    ndisp: int = None

    def __post_init__(self):
        # every field a plain Python number (numpy scalars, e.g. from a matrix, welcome)
        fields = {name: check_number(getattr(self, name), f"calibration {name}", low=0,
                                     low_open=True) for name in ("fx", "fy", "baseline_m")}
        fields.update({name: check_number(getattr(self, name), f"calibration {name}")
                       for name in ("cx", "cy", "doffs")})
        fields.update({name: check_number(getattr(self, name), f"calibration {name} (pixels)",
                                          low=1, integer=True) for name in ("width", "height")})
        fields["ndisp"] = check_number(self.ndisp, "calibration ndisp", low=0, integer=True,
                                       none_ok=True)
        for name, v in fields.items():
            object.__setattr__(self, name, v)
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            raise InvalidInputError(
                f"the calibration's principal point ({float(self.cx):g}, {float(self.cy):g}) "
                f"lies outside the {self.width}x{self.height} image: it is for another image "
                f"size; use the calibration of this resolution")

    @classmethod
    def from_focal_baseline(cls, focal_px, baseline_m, width, height, *, doffs=0.0):
        """Square pixels, principal point at the image centre.

        Parameters
        ----------
        focal_px : float
            Focal length in pixels (``fx = fy``).
        baseline_m : float
            Distance between the camera centres, metres (> 0).
        width, height : int
            Image size, pixels; the principal point is ``((width - 1) / 2,
            (height - 1) / 2)``.
        doffs : float, optional
            Disparity offset ``cx_right - cx_left``, pixels.

        Returns
        -------
        StereoCalib

        Raises
        ------
        InvalidInputError
            If the focal length or the baseline is not positive and finite,
            or the size is not positive.
        """
        return cls(float(focal_px), float(focal_px), (width - 1) / 2.0, (height - 1) / 2.0,
                   float(baseline_m), int(width), int(height), float(doffs))

    @classmethod
    def from_middlebury(cls, calib, width=None, height=None):
        """From :func:`make3d.io.datasets.read_middlebury_calib` output.

        ``cam0`` and ``cam1`` must agree on the focal lengths and ``cy`` (a
        rectified pair) and ``cam1[0, 2] - cam0[0, 2]`` on ``doffs``.

        Parameters
        ----------
        calib : dict
            ``cam0``, ``cam1`` (3x3), ``doffs`` (pixels), ``baseline``
            (millimetres), optionally ``width``, ``height``, ``ndisp``.
        width, height : int, optional
            The images' size; if the calibration names another size it is
            an error (calibrations are per resolution).  None: the
            calibration's ``width``/``height``, else ``2 * c + 1`` of cam0's
            principal point.

        Returns
        -------
        StereoCalib
            Of cam0 (the left view); ``ndisp`` from the file when positive,
            else None.

        Raises
        ------
        InvalidInputError
            If the two cameras disagree, the baseline is not positive, or the
            size differs from the images'.
        """
        if (width is None) != (height is None):
            raise InvalidInputError(f"give both width and height of the pair, or neither; "
                                    f"got width={width!r}, height={height!r}")
        if width is not None:
            width = check_number(width, "width (pixels)", low=1, integer=True)
            height = check_number(height, "height (pixels)", low=1, integer=True)
        K0 = np.asarray(calib["cam0"], float)
        K1 = np.asarray(calib["cam1"], float)
        doffs = float(calib["doffs"])
        if not np.isfinite(K0).all() or not np.isfinite(K1).all() or not math.isfinite(doffs):
            raise InvalidInputError(f"the calibration has non-finite numbers: cam0 "
                                    f"{K0.tolist()}, cam1 {K1.tolist()}, doffs {doffs}")
        if not (K0[0, 0] > 0 and K0[1, 1] > 0 and K1[0, 0] > 0 and K1[1, 1] > 0):
            raise InvalidInputError(
                f"the calibration's focal lengths must be positive pixels, got cam0 "
                f"{K0[0, 0]:g}/{K0[1, 1]:g}, cam1 {K1[0, 0]:g}/{K1[1, 1]:g}; check the calib.txt")
        size = []
        for key, given, centre in (("width", width, K0[0, 2]), ("height", height, K0[1, 2])):
            if key in calib:
                size.append(check_number(calib[key], f"the calibration's {key} (pixels)",
                                         low=1, integer=True))
            else:
                size.append(given if given is not None else round(2 * centre + 1))
        W, H = (int(v) for v in size)
        if width is not None and (W, H) != (int(width), int(height)):
            raise InvalidInputError(
                f"the calibration is for {W}x{H} images but the pair is {width}x{height}; "
                f"use the calib.txt of this resolution (Middlebury ships one per size)")
        tol = 1e-3 * K0[0, 0]
        if abs(K0[0, 0] - K1[0, 0]) > tol or abs(K0[1, 1] - K1[1, 1]) > tol \
                or abs(K0[1, 2] - K1[1, 2]) > 0.5:
            raise InvalidInputError(
                f"inconsistent calibration: cam0 and cam1 must share the focal length and cy "
                f"of a rectified pair, got f={K0[0, 0]:g}/{K1[0, 0]:g}, "
                f"cy={K0[1, 2]:g}/{K1[1, 2]:g}; check the calib.txt")
        if abs((K1[0, 2] - K0[0, 2]) - doffs) > 0.5:
            raise InvalidInputError(
                f"inconsistent calibration: doffs={doffs:g} but cam1 cx - cam0 cx = "
                f"{K1[0, 2] - K0[0, 2]:g}; check the calib.txt")
        baseline = float(calib["baseline"]) / 1000.0
        if not baseline > 0:
            raise InvalidInputError(f"calibration baseline must be positive millimetres, got "
                                    f"{calib['baseline']!r}")
        if baseline < MIN_BASELINE_M:
            raise InvalidInputError(
                f"calibration baseline={float(calib['baseline']):g} is in millimetres, and "
                f"{float(calib['baseline']):g} mm is no stereo rig's baseline; give it in "
                f"millimetres (a value in metres would be 1000 times smaller)")
        nd = calib.get("ndisp")
        return cls(K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2], baseline, W, H, doffs,
                   int(nd) if isinstance(nd, (int, float)) and nd > 0 else None)

    @classmethod
    def from_kitti(cls, calib, width, height, *, grey=False):
        """From :func:`make3d.io.datasets.read_kitti_calib` output.

        Uses the rectified projections of the colour cameras, ``P2``/``P3``
        (object and odometry calibration files) or ``P_rect_02``/``P_rect_03``
        (``calib_cam_to_cam.txt``), or of the grey cameras, ``P0``/``P1`` or
        ``P_rect_00``/``P_rect_01`` (preferred for a grey pair, ``grey=True``,
        and used when the colour ones are missing): ``f = P2[0, 0]``,
        ``B = (P2[0, 3] - P3[0, 3]) / f``.  A rectified size given for the
        cameras (``S_rect_02`` ...) must be the pair's.

        Parameters
        ----------
        calib : dict
            Calibration entries by name (``"P2"`` ...), each a sequence of
            numbers; a projection has 12 (a (3, 4) matrix, row-major).
        width, height : int
            The pair's image size, pixels.
        grey : bool, optional
            Prefer the grey cameras' projections (a grey pair).

        Returns
        -------
        StereoCalib
            Of the left camera of the chosen pair, with ``doffs`` the
            difference of the two principal points' ``cx``.

        Raises
        ------
        InvalidInputError
            If no pair of projections is present, they disagree, or the
            calibration is for another image size.
        """
        colour = (("P2", "P3", "02"), ("P_rect_02", "P_rect_03", "02"))
        mono = (("P0", "P1", "00"), ("P_rect_00", "P_rect_01", "00"))
        for a, b, cam in (mono + colour) if grey else (colour + mono):
            if a in calib and b in calib:
                break
        else:
            raise InvalidInputError(
                f"KITTI calibration needs P2 and P3 (or P_rect_02/P_rect_03, or the grey "
                f"cameras' P0/P1, P_rect_00/P_rect_01), got keys {sorted(calib)}; pass "
                f"calib_cam_to_cam.txt or an object/odometry calib file")
        size = calib.get(f"S_rect_{cam}")
        if size is not None:
            sw, sh = (int(round(float(v))) for v in np.asarray(size, float).reshape(-1)[:2])
            if (sw, sh) != (int(width), int(height)):
                raise InvalidInputError(
                    f"the calibration is for {sw}x{sh} images (S_rect_{cam}) but the pair is "
                    f"{width}x{height}; use the calibration of this resolution")
        P2 = np.asarray(calib[a], float).reshape(-1)
        P3 = np.asarray(calib[b], float).reshape(-1)
        if P2.size != 12 or P3.size != 12:
            raise InvalidInputError(f"KITTI {a}/{b} must have 12 numbers, got "
                                    f"{P2.size}/{P3.size}")
        P2, P3 = P2.reshape(3, 4), P3.reshape(3, 4)
        if not (np.isfinite(P2).all() and np.isfinite(P3).all()):
            raise InvalidInputError(f"KITTI {a}/{b} hold non-finite numbers")
        f = P2[0, 0]
        if not (f > 0 and P2[1, 1] > 0 and P3[0, 0] > 0):
            raise InvalidInputError(
                f"KITTI {a}/{b}: focal lengths must be positive pixels, got "
                f"{a}[0,0]={f:g}, {a}[1,1]={P2[1, 1]:g}, {b}[0,0]={P3[0, 0]:g}")
        if abs(P3[0, 0] - f) > 1e-3 * f or abs(P3[1, 2] - P2[1, 2]) > 0.5:
            raise InvalidInputError(
                f"inconsistent calibration: {a} and {b} must share the focal length and cy of "
                f"a rectified pair, got f={f:g}/{P3[0, 0]:g}")
        baseline = (P2[0, 3] - P3[0, 3]) / f
        if not baseline > 0:
            raise InvalidInputError(
                f"inconsistent calibration: {b} is not to the right of {a} (baseline "
                f"{baseline:g} m); swap the images or the projections")
        return cls(f, P2[1, 1], P2[0, 2], P2[1, 2], float(baseline), int(width), int(height),
                   float(P3[0, 2] - P2[0, 2]))

    @property
    def intrinsics(self):
        """:class:`CameraIntrinsics` of the left image."""
        return CameraIntrinsics(float(self.fx), float(self.fy), float(self.cx),
                                float(self.cy), int(self.width), int(self.height))

    def depth(self, disparity):
        """z-depth (metres, float32) of a disparity map; ``g + doffs <= 0`` or NaN -> NaN.

        Parameters
        ----------
        disparity : array_like
            Disparity, pixels, any shape.

        Returns
        -------
        ndarray, float32
            Of the shape of ``disparity``; see :func:`disparity_to_depth`.
        """
        return disparity_to_depth(disparity, self)

    def disparity(self, depth):
        """Disparity (pixels, float32) of a z-depth map; NaN stays NaN.

        Parameters
        ----------
        depth : array_like
            z-depth, metres, any shape.

        Returns
        -------
        ndarray, float32
            Of the shape of ``depth``; see :func:`depth_to_disparity`.
        """
        return depth_to_disparity(depth, self)

    def to_dict(self):
        """The calibration as a JSON-ready dict.

        Returns
        -------
        dict
            ``fx``, ``fy``, ``cx``, ``cy``, ``baseline_m``, ``doffs`` (float),
            ``width``, ``height`` (int) and ``ndisp`` (int or None): the
            constructor's keywords, so ``StereoCalib(**c.to_dict())`` is ``c``.
        """
        return {"fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx),
                "cy": float(self.cy), "baseline_m": float(self.baseline_m),
                "width": int(self.width), "height": int(self.height),
                "doffs": float(self.doffs), "ndisp": self.ndisp}


def disparity_to_depth(disparity, calib):
    """``z = fx * B / (g + doffs)`` in metres, float32; invalid (NaN, ``g + doffs <= 0``) -> NaN.

    Parameters
    ----------
    disparity : array_like
        Disparity ``g``, pixels, any shape; NaN = unknown.
    calib : StereoCalib
        Gives ``fx``, ``baseline_m`` and ``doffs``.

    Returns
    -------
    ndarray, float32
        z-depth, metres, of the shape of ``disparity``.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.stereo import StereoCalib, disparity_to_depth
    >>> c = StereoCalib.from_focal_baseline(100.0, 0.5, 8, 8)
    >>> disparity_to_depth(np.array([[10.0, 0.0, np.nan]]), c)
    array([[ 5., nan, nan]], dtype=float32)
    """
    g = np.asarray(disparity, dtype=np.float32) + np.float32(calib.doffs)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.float32(calib.fx * calib.baseline_m) / g
    return np.where(g > 0, z, np.float32(np.nan)).astype(np.float32)


def depth_to_disparity(depth, calib):
    """Inverse of :func:`disparity_to_depth`: ``g = fx * B / z - doffs`` (float32).

    Parameters
    ----------
    depth : array_like
        z-depth, metres, any shape; NaN or ``z <= 0`` = unknown.
    calib : StereoCalib
        Gives ``fx``, ``baseline_m`` and ``doffs``.

    Returns
    -------
    ndarray, float32
        Disparity, pixels, of the shape of ``depth``; NaN where the depth is
        unknown.
    """
    z = np.asarray(depth, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(z > 0, calib.fx * calib.baseline_m / np.where(z > 0, z, 1.0), np.nan)
    return (g - calib.doffs).astype(np.float32)


def log_depth_sigma(disparity, calib, sigma_g=SIGMA_G):
    """Standard deviation of ``log z`` from a disparity error ``sigma_g`` (seed §3.2.2).

    ``sigma = sigma_g / (g + doffs)``: it grows linearly with depth.

    Parameters
    ----------
    disparity : array_like
        Disparity ``g``, pixels, any shape; NaN = unknown.
    calib : StereoCalib
        Gives ``doffs``.
    sigma_g : float, optional
        Standard deviation of the disparity, pixels (default :data:`SIGMA_G`).

    Returns
    -------
    sigma : ndarray, float32
        NaN where the disparity is invalid.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.stereo import StereoCalib, log_depth_sigma
    >>> c = StereoCalib.from_focal_baseline(100.0, 0.5, 8, 8)
    >>> log_depth_sigma(np.array([20.0, 2.0]), c).round(3)
    array([0.01, 0.1 ], dtype=float32)
    """
    g = np.asarray(disparity, dtype=np.float32) + np.float32(calib.doffs)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.float32(sigma_g) / g
    return np.where(g > 0, s, np.float32(np.nan)).astype(np.float32)


# --------------------------------------------------------------------------- input checks

def to_gray(image, name="image"):
    """(H, W) float32 grey levels in [0, 255] of an RGB or grey image.

    uint8 and uint16 images are scaled by their dtype's maximum, floats must
    be in [0, 1] (:func:`make3d.core._checks.check_image_values`); an RGBA
    image's alpha is ignored.

    Parameters
    ----------
    image : ndarray of shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4)
    name : str, optional
        How messages call the image.

    Returns
    -------
    ndarray of shape (H, W), float32

    Raises
    ------
    InvalidInputError
        If the array is not (H, W) or (H, W, 3), is smaller than 16 px a side,
        is not uint8, uint16 or float, or is a float image with values
        outside [0, 1] (or NaN).
    """
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise InvalidInputError(f"{name} must be (H, W) grey or (H, W, 3) RGB, got {a.shape}")
    if min(a.shape[:2]) < 16:
        raise InvalidInputError(f"{name} is {a.shape[1]}x{a.shape[0]} px; stereo needs at "
                                f"least 16 on a side")
    check_image_values(a, name)
    if a.dtype.kind == "u":
        a = a.astype(np.float32) * np.float32(255.0 / np.iinfo(a.dtype).max)
    else:
        a = a.astype(np.float32) * np.float32(255.0)
    if a.ndim == 3:
        a = a[:, :, :3] @ np.array([0.299, 0.587, 0.114], np.float32)
    return np.ascontiguousarray(a, dtype=np.float32)


def check_pair(left, right):
    """Grey copies of a stereo pair of one size.

    Warns (``warnings.warn``) when a uint16 image holds only 8-bit values.

    Parameters
    ----------
    left, right : ndarray of shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4)
        The two views, of one size (see :func:`to_gray`; each is scaled by its
        own dtype, so a uint8 view and a float one can make a pair).

    Returns
    -------
    left_gray, right_gray : ndarray of shape (H, W), float32 in [0, 255]

    Raises
    ------
    InvalidInputError
        If the images differ in size, or are not images (see :func:`to_gray`;
        float images must be in [0, 1]).
    """
    L = np.asarray(left)
    R = np.asarray(right)
    for a, name in ((L, "left"), (R, "right")):
        if a.ndim not in (2, 3) or a.dtype == object:   # e.g. None: not an image at all
            raise InvalidInputError(f"{name} must be an (H, W) or (H, W, C) image array, got "
                                    f"{type(left if name == 'left' else right).__name__} of "
                                    f"shape {a.shape}")
    if L.shape[:2] != R.shape[:2]:
        raise InvalidInputError(
            f"left is {L.shape[1] if L.ndim > 1 else '?'}x{L.shape[0]} but right is "
            f"{R.shape[1] if R.ndim > 1 else '?'}x{R.shape[0]} px; a rectified pair has one "
            f"size: give the two views of one rectified pair")
    return to_gray(L, "left"), to_gray(R, "right")


def feature_disparities(left_gray, right_gray, *, n_features=800, max_side=480,
                        positions=False):
    """Horizontal and vertical offsets of ORB features matched between the views.

    Matches are mutual nearest neighbours in Hamming distance that also pass
    Lowe's ratio test (0.8).  Features are found on copies shrunk to at most
    ``max_side`` pixels; each match is then refined at full resolution by
    tracking the left feature's patch (21 x 21) into the right view from the
    matched position (Lucas-Kanade, ``cv2.calcOpticalFlowPyrLK``), since ORB's
    positions are whole pixels of the shrunk copy or of a coarser pyramid level
    (steps of 1.5 px and more at full size, too coarse to see a 1 px
    misalignment).  A match whose tracking fails or moves further than ORB's
    position can be off (2 px, or 2.5 px divided by the shrink factor) keeps
    ORB's position.

    Parameters
    ----------
    left_gray, right_gray : ndarray of shape (H, W), float
        Grey levels in [0, 255] (:func:`check_pair`'s output).
    n_features : int, optional
        Most ORB features found in each view.
    max_side : int, optional
        Longest side, pixels, of the copies features are found on.
    positions : bool, optional
        Also return where the matches are in the left view.

    Returns
    -------
    dx : ndarray of shape (n,), float64
        ``x_left - x_right`` of each match: its disparity.
    dy : ndarray of shape (n,), float64
        ``y_right - y_left``: 0 on a rectified pair.
    xy : ndarray of shape (n, 2), float64
        ``(x, y)`` of each match in the left view (full-size pixels); only with
        ``positions=True``.

    All are empty when fewer than two features are found in a view or
    nothing matches.
    """
    orb = cv2.ORB_create(nfeatures=n_features)
    to8 = full = [np.clip(g, 0, 255).astype(np.uint8) for g in (left_gray, right_gray)]
    H, W = to8[0].shape
    f = min(1.0, max_side / max(H, W))
    if f < 1.0:
        size = (max(1, round(W * f)), max(1, round(H * f)))
        to8 = [cv2.resize(g, size, interpolation=cv2.INTER_AREA) for g in to8]
    k1, d1 = orb.detectAndCompute(to8[0], None)
    k2, d2 = orb.detectAndCompute(to8[1], None)
    none = (np.zeros(0), np.zeros(0)) + ((np.zeros((0, 2)),) if positions else ())
    if d1 is None or d2 is None or len(k1) < 2 or len(k2) < 2:
        return none
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    fwd = bf.knnMatch(d1, d2, k=2)
    back = {m[0].queryIdx: m[0].trainIdx for m in bf.knnMatch(d2, d1, k=1) if m}
    p1, p2 = [], []
    for m in fwd:
        if len(m) < 2:
            continue
        a, b = m
        if a.distance < 0.8 * b.distance and back.get(a.trainIdx) == a.queryIdx:
            p1.append(k1[a.queryIdx].pt)
            p2.append(k2[a.trainIdx].pt)
    if not p1:
        return none
    p1, p2 = np.array(p1) / f, np.array(p2) / f
    q, ok, _ = cv2.calcOpticalFlowPyrLK(
        full[0], full[1], p1.astype(np.float32).reshape(-1, 1, 2),
        p2.astype(np.float32).reshape(-1, 1, 2), winSize=(21, 21), maxLevel=0,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 0.01))
    q = q.reshape(-1, 2).astype(np.float64)
    # ORB's positions on the copy shrunk by f are off by up to ~1.5 / f px at full size
    limit = max(2.0, 2.5 / f)
    good = (ok.ravel() == 1) & np.isfinite(q).all(axis=1) & (np.abs(q - p2).max(axis=1) < limit)
    p2 = np.where(good[:, None], q, p2)
    out = (p1[:, 0] - p2[:, 0], p2[:, 1] - p1[:, 1])
    return out + (p1,) if positions else out


def check_rectified(left_gray, right_gray, *, max_row_offset=MAX_ROW_OFFSET_PX,
                    min_inliers=0.25):
    """Detect an unrectified pair: matched features must lie on the same rows.

    A rectified pair has ``dy = 0`` everywhere; a vertical shift, a rotation
    or a scale between the views gives row offsets that vary over the image
    as ``dy = a + b x + c y``.  That affine model is fitted robustly to the
    vertical offsets of matched ORB features (:func:`row_offset_model`:
    wrong matches scatter, right ones follow the model within 1 px), and the
    pair's row offset is the 95th percentile of ``|a + b x + c y|`` over the
    matches that follow it: how far apart the rows of the two views are where
    the features are.  (A test of one offset for all features let views
    rotated by 2-3 degrees pass, their rows 3-15 px apart at the sides.)
    :data:`CHECK_FEATURES` features are looked for, fewer on a pair smaller
    than 480 px.

    Parameters
    ----------
    left_gray, right_gray : ndarray of shape (H, W)
    max_row_offset : float
        Largest row offset (pixels).
    min_inliers : float
        Fraction of the matches the model must hold.

    Returns
    -------
    dict
        ``matches`` (int), ``row_offset_px`` (the row offset above, or None
        with too few matches), ``row_model`` (``(a, b, c)``, x and y in
        pixels from the image centre, or None), ``dx`` (the disparities of
        the matches on one row, for :func:`disparity_range`).

    Raises
    ------
    InvalidInputError
        With at least :data:`MIN_FEATURE_MATCHES` matches: if the row offset
        is above ``max_row_offset``, or the model holds fewer than
        ``min_inliers`` of the matches (the views are warped or not a pair).
    """
    share = min(1.0, max((max(np.shape(left_gray)) / 480) ** 2, 0.5))
    dx, dy, xy = feature_disparities(left_gray, right_gray,
                                     n_features=int(round(CHECK_FEATURES * share)),
                                     positions=True)
    n = dx.size
    info = {"matches": int(n), "row_offset_px": None, "row_model": None,
            "dx": dx[np.abs(dy) <= 1.5]}
    if n < MIN_FEATURE_MATCHES:
        log.info("only %d feature matches: cannot check the rectification", n)
        return info
    H, W = np.shape(left_gray)[:2]
    centred = xy - np.array([(W - 1) / 2, (H - 1) / 2])
    coef, inl = row_offset_model(centred, dy)
    frac = float(inl.mean())
    if frac < min_inliers:
        raise InvalidInputError(
            f"the pair is not rectified: matched features do not lie on common rows (at most "
            f"{100 * frac:.0f}% of {n} follow one row alignment); rectify it first "
            f"(cv2.stereoRectify) or check that the images are one pair")
    fitted = np.abs(coef[0] + centred[inl] @ coef[1:])
    off = float(np.percentile(fitted, 95))
    info["row_offset_px"] = round(off, 3)
    info["row_model"] = tuple(round(float(v), 6) for v in coef)
    if off > max_row_offset:
        raise InvalidInputError(
            f"the pair is not rectified: matched features are {off:.1f} px apart "
            f"vertically (95th percentile of {int(inl.sum())}, by a row offset "
            f"a + b x + c y fitted to them), expected under {max_row_offset:g}; rectify it "
            f"first (cv2.stereoRectify) or check that the images are one pair")
    info["dx"] = dx[inl & (np.abs(dy) <= 1.5)]
    return info


def row_offset_model(xy, dy, *, tol=1.0, trials=300, rng=0):
    """Robust fit of ``dy = a + b x + c y`` to feature matches (RANSAC, then least squares).

    Parameters
    ----------
    xy : ndarray of shape (n, 2)
        Positions of the matches (pixels; best centred on the image).
    dy : ndarray of shape (n,)
        Their vertical offsets.
    tol : float, optional
        Largest ``|residual|`` (pixels) of a match that follows the model.
    trials : int, optional
        Random triples of matches tried.
    rng : int or numpy Generator, optional
        Seed of the triples: the same input gives the same model.

    Returns
    -------
    coef : ndarray of shape (3,)
        ``(a, b, c)``.
    inliers : ndarray of shape (n,), bool
        The matches within ``tol`` of the model.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.stereo import row_offset_model
    >>> xy = np.random.default_rng(1).uniform(-300, 300, (50, 2))
    >>> coef, inl = row_offset_model(xy, 0.5 + 0.01 * xy[:, 0])
    >>> (np.round(coef, 4) + 0.0).tolist(), bool(inl.all())
    ([0.5, 0.01, 0.0], True)
    """
    xy = np.asarray(xy, float)
    dy = np.asarray(dy, float)
    n = len(dy)
    X = np.column_stack([np.ones(n), xy])
    gen = np.random.default_rng(rng)
    # (a triple that repeats a match is singular, and dropped with the degenerate ones)
    picks = gen.integers(0, n, (trials, 3)) if n >= 3 else None
    best = np.zeros(3)
    if picks is not None:
        A = X[picks]                                        # (trials, 3, 3)
        ok = np.abs(np.linalg.det(A)) > 1e-9 * np.abs(A).max() ** 3
        if ok.any():
            cand = np.linalg.solve(A[ok], dy[picks[ok]][..., None])[..., 0]   # (k, 3)
            counts = (np.abs(cand @ X.T - dy) <= tol).sum(axis=1)
            best = cand[np.argmax(counts)]
    inl = np.abs(X @ best - dy) <= tol
    for _ in range(2):  # refine on the inliers
        if inl.sum() < 3:
            break
        best = np.linalg.lstsq(X[inl], dy[inl], rcond=None)[0]
        inl = np.abs(X @ best - dy) <= tol
    return best, inl


def disparity_range(width, dx=None, *, min_disparity=None, max_disparity=None):
    """The search range ``(min_disparity, num_disparities)`` of a pair.

    Given limits are checked against the matched features' disparities
    ``dx``: if more than 5 % of them fall outside the range by over 2 px the
    range is wrong.  Without limits, the range covers the features'
    disparities (1st-99th percentile) with a margin.  ``num_disparities`` is
    a multiple of 16 (OpenCV's requirement).

    Parameters
    ----------
    width : int
        Image width.
    dx : ndarray, optional
        Feature disparities (:func:`check_rectified`'s ``dx``).
    min_disparity, max_disparity : float, optional

    Returns
    -------
    (int, int)

    Raises
    ------
    InvalidInputError
        If the limits are not ordered or leave no room in the image, or the
        features show disparities out of range (the message says which way
        and suggests swapped images for negative ones).

    Examples
    --------
    >>> from make3d.core.stereo import disparity_range
    >>> disparity_range(640, min_disparity=0, max_disparity=60)
    (0, 64)
    """
    dx = np.zeros(0) if dx is None else np.asarray(dx, float)
    enough = dx.size >= MIN_FEATURE_MATCHES
    # swapped views first: a caller (or a calibration) that asked for no negative
    # disparities gets told so, rather than to search below 0
    if enough and (min_disparity is None or min_disparity >= 0) and np.mean(dx < -2) > 0.5:
        raise InvalidInputError(
            f"the left and right images look swapped: most matched features have negative "
            f"disparity (median {np.median(dx):.1f} px); give the left view first")
    lo = (0 if not enough else min(0, int(math.floor(np.percentile(dx, 1))) - 4)) \
        if min_disparity is None else int(math.floor(min_disparity))
    if lo <= -width:
        raise InvalidInputError(
            f"min disparity {lo} px is beyond the {width} px wide image (below -{width}): no "
            f"pixel could match; give a larger --min-disparity")
    room = 16 * ((width - 9 - lo) // 16)    # the widest search that fits (multiple of 16)
    if room < 16:
        raise InvalidInputError(
            f"a {width} px wide pair is too narrow to match from disparity {lo}: the search "
            f"spans at least 16 px (OpenCV's unit) and needs {lo + 25} px of width")
    if max_disparity is None:
        hi = 64 if not enough else int(math.ceil(1.15 * np.percentile(dx, 99))) + 8
        hi = min(max(hi, lo + 16), lo + room)  # a default range shrinks to fit the image
    else:
        hi = int(math.ceil(max_disparity))
    if hi <= lo:
        raise InvalidInputError(f"max disparity ({hi}) must be above min disparity ({lo})")
    num = int(16 * math.ceil((hi - lo) / 16))
    if lo + num >= width - 8:
        raise InvalidInputError(
            f"disparity out of range: searching {lo}..{lo + num} px leaves no room in a "
            f"{width} px wide image; give a maximum disparity of at most {lo + room} "
            f"(--max-disparity)")
    if enough and (min_disparity is not None or max_disparity is not None):
        out = (dx > hi + 2) | (dx < lo - 2)
        if np.mean(out) > 0.05:
            side = "above" if np.sum(dx > hi + 2) >= np.sum(dx < lo - 2) else "below"
            fix = ("raise the maximum disparity (--max-disparity)" if side == "above"
                   else "lower the minimum disparity (or check that left and right are not "
                        "swapped)")
            raise InvalidInputError(
                f"disparity out of range: {100 * np.mean(out):.0f}% of matched features lie "
                f"{side} the search range {lo}..{hi} px (features span "
                f"{np.percentile(dx, 1):.0f}..{np.percentile(dx, 99):.0f} px); {fix}")
    return lo, num


def calib_search_limits(calib, width, min_disparity=None, max_disparity=None):
    """The disparity limits a pair's calibration gives, where the caller gave none.

    Middlebury's ``ndisp`` is a real bound on the scene's disparities: it
    becomes ``max_disparity`` (and 0 the minimum).  ETH3D writes the same
    format with ``ndisp`` = the image width, which bounds nothing and leaves
    no room to match: such a value (one whose search would not fit in the
    image, see :func:`disparity_range`) is ignored and the range comes from
    the matched features instead.

    Parameters
    ----------
    calib : StereoCalib
    width : int
        Image width.
    min_disparity, max_disparity : float or None
        The caller's limits (kept when given).

    Returns
    -------
    (min_disparity, max_disparity) : float or None each

    Examples
    --------
    >>> from dataclasses import replace
    >>> from make3d.core.stereo import StereoCalib, calib_search_limits
    >>> c = StereoCalib.from_focal_baseline(500.0, 0.1, 640, 480)
    >>> calib_search_limits(replace(c, ndisp=100), 640)
    (0, 100.0)
    >>> calib_search_limits(replace(c, ndisp=640), 640)      # ETH3D: ndisp = width
    (None, None)
    """
    if max_disparity is None and calib.ndisp:
        lo = 0 if min_disparity is None else int(math.floor(min_disparity))
        if lo + 16 * math.ceil((calib.ndisp - lo) / 16) < width - 8:
            return (0 if min_disparity is None else min_disparity), float(calib.ndisp)
        log.info("the calibration's ndisp=%g does not fit a %d px wide image (ETH3D writes "
                 "the width); taking the disparity range from matched features", calib.ndisp,
                 width)
    return min_disparity, max_disparity


# --------------------------------------------------------------------------- matching

@dataclass
class StereoMatch:
    """Disparity of the left image from a matcher.

    Attributes
    ----------
    disparity : ndarray of shape (H, W), float32
        Pixels; NaN where no match was accepted.
    confidence : ndarray of shape (H, W), float32
        In [0, 1]: the uniqueness margin ``1 - c_best / c_second`` (SAD), 1 for
        accepted SGBM matches; 0 where invalid.
    backend : str
    min_disparity, num_disparities : int
        The search range.
    seconds : float
    """

    disparity: np.ndarray
    confidence: np.ndarray
    backend: str
    min_disparity: int
    num_disparities: int
    seconds: float = 0.0

    @property
    def valid(self):
        """bool (H, W): pixels with a disparity."""
        return np.isfinite(self.disparity)


def _shift_right(img, d, fill):
    """``out[:, x] = img[:, x - d]`` (fill where ``x - d`` is outside)."""
    out = np.empty_like(img)
    W = img.shape[1]
    if d >= 0:
        out[:, :d] = fill
        out[:, d:] = img[:, :W - d]
    else:
        out[:, W + d:] = fill
        out[:, :W + d] = img[:, -d:]
    return out


def _sad_channels(gray):
    """Matching channels: local-mean-removed intensity and the horizontal gradient."""
    mean = cv2.boxFilter(gray, cv2.CV_32F, (7, 7), borderType=cv2.BORDER_REFLECT)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REFLECT) * 0.25
    return [np.clip(gray - mean, -40, 40), np.clip(gx, -40, 40)]


def match_sad(left, right, min_disparity=0, num_disparities=64, *, window=7,
              uniqueness=0.1, texture=1.0, lr_tolerance=1.0, speckle_size=100,
              speckle_range=2.0):
    """The seed's SAD matcher: window SAD, uniqueness and texture rejection, sub-pixel.

    Parameters
    ----------
    left, right : ndarray of shape (H, W) or (H, W, 3)
        A rectified pair (any dtype; see :func:`to_gray`).
    min_disparity, num_disparities : int
        Search ``g = min_disparity .. min_disparity + num_disparities - 1``.
    window : int
        Odd side of the SAD window, pixels.
    uniqueness : float
        A match is kept when its cost is below ``(1 - uniqueness)`` times the
        lowest cost at any disparity more than 1 px away.
    texture : float
        Minimum mean absolute horizontal gradient over the window (grey
        levels per pixel, 0-255 scale); flatter pixels are rejected.
    lr_tolerance : float or None
        Reject pixels whose right-to-left match is more than this many pixels
        away (None: no check).
    speckle_size, speckle_range : int, float
        Remove connected blobs of under ``speckle_size`` pixels whose
        disparity differs from their surroundings by more than
        ``speckle_range`` (``cv2.filterSpeckles``; 0 turns it off).

    Returns
    -------
    StereoMatch

    Raises
    ------
    InvalidInputError
        On images of different sizes or a bad option.

    Examples
    --------
    >>> import cv2
    >>> import numpy as np
    >>> from make3d.core.stereo import match_sad
    >>> rng = np.random.default_rng(0)
    >>> tex = cv2.GaussianBlur(rng.uniform(0, 1, (40, 80)).astype(np.float32), (0, 0), 1)
    >>> m = match_sad(tex[:, :64], tex[:, 5:69], 0, 16)   # right(x) = left(x + 5)
    >>> round(float(np.nanmedian(m.disparity[:, 20:])), 2)
    5.0
    """
    t0 = time.perf_counter()
    L, R = check_pair(left, right)
    window = check_number(window, "window", low=3, integer=True)
    if window % 2 == 0:
        raise InvalidInputError(f"window must be odd and >= 3, got {window}")
    num_disparities = check_number(num_disparities, "num_disparities", low=2, integer=True)
    min_disparity = check_number(min_disparity, "min_disparity", integer=True)
    if min_disparity + num_disparities >= L.shape[1]:
        raise InvalidInputError(f"disparities {min_disparity}..{min_disparity + num_disparities}"
                                f" px leave no room in a {L.shape[1]} px wide pair; search less")
    uniqueness = check_number(uniqueness, "uniqueness", low=0)
    if not 0 <= uniqueness < 1:
        raise InvalidInputError(f"uniqueness must be in [0, 1), got {uniqueness}")
    H, W = L.shape
    D = int(num_disparities)
    d0 = int(min_disparity)
    cl, cr = _sad_channels(L), _sad_channels(R)
    big = np.float32(1e6)
    half = window // 2
    vol = np.empty((D, H, W), np.float32)
    cost = np.empty((H, W), np.float32)
    tmp = np.empty((H, W), np.float32)
    # right view's winner from the same costs, C_R(x, d) = C_L(x + d, d), kept as a running min
    min_r = np.full((H, W), big, np.float32)
    arg_r = np.zeros((H, W), np.int32)
    for k in range(D):  # one vectorised image operation per disparity, no pixel loop
        d = d0 + k
        a0, a1 = (d, W) if d >= 0 else (0, W + d)       # left columns with a right partner
        cost[:] = 0
        for a, b in zip(cl, cr):
            cv2.absdiff(a[:, a0:a1], b[:, a0 - d:a1 - d], dst=tmp[:, a0:a1])
            cost[:, a0:a1] += tmp[:, a0:a1]
        cv2.boxFilter(cost, cv2.CV_32F, (window, window), dst=vol[k], normalize=True,
                      borderType=cv2.BORDER_REFLECT)
        # the window must lie inside both images
        vol[k, :, :min(W, max(0, a0 + half))] = big
        vol[k, :, max(0, a1 - half):] = big
        if lr_tolerance is not None:
            src = vol[k, :, a0:a1]
            dst = min_r[:, a0 - d:a1 - d]
            better = src < dst
            dst[better] = src[better]
            arg_r[:, a0 - d:a1 - d][better] = k
    best = np.argmin(vol, axis=0)
    bi = best[None]
    c1 = np.take_along_axis(vol, bi, 0)[0]
    # sub-pixel: equiangular (V-shaped) fit, suited to SAD costs
    km = np.clip(best - 1, 0, D - 1)[None]
    kp = np.clip(best + 1, 0, D - 1)[None]
    cm = np.take_along_axis(vol, km, 0)[0]
    cp = np.take_along_axis(vol, kp, 0)[0]
    # second best: the lowest cost more than 1 px from the winner
    for kk in (km, bi, kp):
        np.put_along_axis(vol, kk, big, 0)
    c2 = vol.min(axis=0)
    del vol
    valid = (c1 < big) & (c2 > c1 * (1.0 + 1e-6))
    valid &= c1 <= (1.0 - uniqueness) * c2
    # texture
    tex = cv2.boxFilter(np.abs(cl[1]), cv2.CV_32F, (window, window),
                        borderType=cv2.BORDER_REFLECT)
    valid &= tex >= texture
    inner = (best > 0) & (best < D - 1) & (cm < big) & (cp < big)
    denom = 2.0 * np.maximum(cm - c1, cp - c1)
    with np.errstate(invalid="ignore", divide="ignore"):
        off = np.where(inner & (denom > 0), (cm - cp) / np.where(denom > 0, denom, 1.0), 0.0)
    disp = (d0 + best + np.clip(off, -0.5, 0.5)).astype(np.float32)
    valid &= inner
    if lr_tolerance is not None:
        best_r = (d0 + arg_r).astype(np.float32)
        best_r[min_r >= big] = np.nan
        cols = np.arange(W)[None, :] - np.rint(disp).astype(np.int64)
        inside = (cols >= 0) & (cols < W)
        back = np.take_along_axis(best_r, np.clip(cols, 0, W - 1), 1)
        with np.errstate(invalid="ignore"):
            valid &= inside & (np.abs(back - disp) <= lr_tolerance + 0.5)
    disp[~valid] = np.nan
    if speckle_size:
        disp = _filter_speckles(disp, d0, speckle_size, speckle_range)
    conf = np.zeros((H, W), np.float32)
    ok = np.isfinite(disp)
    conf[ok] = np.clip(1.0 - c1[ok] / np.maximum(c2[ok], 1e-6), 0.0, 1.0)
    return StereoMatch(disp, conf, "sad", d0, D, time.perf_counter() - t0)


def _filter_speckles(disp, d0, size, rng_px):
    """cv2.filterSpeckles on a float map with NaN (in 1/16 px fixed point)."""
    bad = np.int16((d0 - 1) * 16)
    fixed = np.where(np.isfinite(disp), np.rint(disp * 16), bad).astype(np.int16)
    cv2.filterSpeckles(fixed, bad, int(size), int(round(rng_px * 16)))
    out = disp.copy()
    out[fixed == bad] = np.nan
    return out


def match_sgbm(left, right, min_disparity=0, num_disparities=64, *, block=5,
               uniqueness=10, mode="sgbm", pad_left=True):
    """OpenCV's semi-global block matcher (``cv2.StereoSGBM``) with a NaN-marked output.

    Parameters
    ----------
    left, right : ndarray of shape (H, W) or (H, W, 3)
    min_disparity, num_disparities : int
        ``num_disparities`` must be a multiple of 16.
    block : int
        Odd block size.
    uniqueness : int
        OpenCV's uniqueness ratio (percent).
    mode : {"sgbm", "hh", "3way"}
        OpenCV's 5-direction, full 8-direction, or 3-way mode.
    pad_left : bool
        OpenCV gives no disparity to the first ``min_disparity +
        num_disparities`` columns; with padding (default) both images get
        that many extra columns on the left (edge replicated) so the left
        border is matched too, at the disparities that stay inside the right
        image.  False: plain OpenCV.

    Returns
    -------
    StereoMatch
        Confidence 1 where SGBM gave a disparity; a disparity within 1 px of
        either end of the search range counts as no match.

    Raises
    ------
    InvalidInputError
        On images of different sizes or a bad option.
    """
    t0 = time.perf_counter()
    L, R = check_pair(left, right)
    num_disparities = check_number(num_disparities, "num_disparities", low=16, integer=True)
    if num_disparities % 16:
        raise InvalidInputError(f"num_disparities must be a positive multiple of 16 for SGBM, "
                                f"got {num_disparities}")
    min_disparity = check_number(min_disparity, "min_disparity", integer=True)
    block = check_number(block, "block", low=1, integer=True)
    if block % 2 == 0:
        raise InvalidInputError(f"block must be an odd number of pixels, got {block}")
    uniqueness = check_number(uniqueness, "uniqueness (percent)", low=0, integer=True)
    modes = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "hh": cv2.STEREO_SGBM_MODE_HH,
             "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY}
    if mode not in modes:
        raise InvalidInputError(f"mode must be one of {sorted(modes)}, got {mode!r}")
    sgbm = opencv_sgbm(int(min_disparity), int(num_disparities), block, uniqueness, modes[mode])
    L8, R8 = (np.clip(a, 0, 255).astype(np.uint8) for a in (L, R))
    pad = max(0, int(min_disparity) + int(num_disparities)) if pad_left else 0
    if pad:
        L8, R8 = (cv2.copyMakeBorder(a, 0, 0, pad, 0, cv2.BORDER_REPLICATE) for a in (L8, R8))
    raw = sgbm.compute(L8, R8)[:, pad:]
    disp = raw.astype(np.float32) / 16.0
    if pad:  # a match in the replicated strip is no match
        cols = np.arange(disp.shape[1], dtype=np.float32)[None, :]
        raw = np.where(cols - disp < -0.5, np.int16(-32768), raw)
    # no match, or a winner at the ends of the search range (as the SAD matcher rejects)
    disp[(raw < (min_disparity + 1) * 16) | (raw > (min_disparity + num_disparities - 2) * 16)] \
        = np.nan
    conf = np.isfinite(disp).astype(np.float32)
    return StereoMatch(disp, conf, "sgbm", int(min_disparity), int(num_disparities),
                       time.perf_counter() - t0)


def opencv_sgbm(min_disparity, num_disparities, block=5, uniqueness=10,
                mode=cv2.STEREO_SGBM_MODE_SGBM):
    """The ``cv2.StereoSGBM`` object make3d uses (OpenCV's documented settings for grey input).

    ``P1 = 8 * block**2``, ``P2 = 32 * block**2``, ``disp12MaxDiff = 1``,
    ``speckleWindowSize = 100``, ``speckleRange = 2``.

    Parameters
    ----------
    min_disparity, num_disparities : int
        Search range, pixels; ``num_disparities`` a positive multiple of 16
        (OpenCV checks it when matching).
    block : int, optional
        Odd block size, pixels.
    uniqueness : int, optional
        OpenCV's uniqueness ratio (percent).
    mode : int, optional
        An OpenCV ``cv2.STEREO_SGBM_MODE_*`` constant.

    Returns
    -------
    cv2.StereoSGBM
        Its ``compute`` gives disparities times 16 (int16).
    """
    return cv2.StereoSGBM_create(minDisparity=min_disparity, numDisparities=num_disparities,
                                 blockSize=block, P1=8 * block * block, P2=32 * block * block,
                                 disp12MaxDiff=1, uniquenessRatio=uniqueness,
                                 speckleWindowSize=100, speckleRange=2, preFilterCap=63,
                                 mode=mode)


_MATCHERS = {"sad": match_sad, "sgbm": match_sgbm}
#: Arguments of the matchers that :func:`match` sets itself.
_MATCH_ARGS = ("left", "right", "min_disparity", "num_disparities")


def match(left, right, backend="sgbm", min_disparity=0, num_disparities=64, **options):
    """Disparity of the left image with ``backend`` (:data:`BACKENDS`).

    Parameters
    ----------
    left, right : ndarray of shape (H, W) or (H, W, 3)
        A rectified pair (see :func:`to_gray`).
    backend : {"sgbm", "sad"}, optional
        :func:`match_sgbm` or :func:`match_sad`.
    min_disparity, num_disparities : int, optional
        Search range, pixels (a multiple of 16 for ``"sgbm"``).
    **options
        Keyword options of the backend's function.

    Returns
    -------
    StereoMatch
        The backend's result.

    Raises
    ------
    InvalidInputError
        For an unknown backend or an option the backend's function does not
        take, and as the backend's function.
    """
    if backend not in _MATCHERS:
        raise InvalidInputError(f"unknown stereo backend {backend!r}; choose from {BACKENDS}")
    options = check_options(_MATCHERS[backend], options, f"{backend} matcher options",
                            exclude=_MATCH_ARGS)
    return _MATCHERS[backend](left, right, min_disparity, num_disparities, **options)


def fill_holes(disparity):
    """Fill invalid disparities row by row with the farther of the nearest valid neighbours.

    The usual background fill of a stereo benchmark's "hole-filled" entries:
    each unknown pixel takes the smaller (farther) of the nearest valid
    disparities to its left and right on its row; rows with no valid pixel
    take the image's median.

    Parameters
    ----------
    disparity : ndarray of shape (H, W)
        NaN = unknown.

    Returns
    -------
    ndarray of shape (H, W), float32
        No NaN (unless the whole map is NaN).

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.stereo import fill_holes
    >>> fill_holes(np.array([[np.nan, 4.0, np.nan, np.nan, 2.0, np.nan]]))
    array([[4., 4., 2., 2., 2., 2.]], dtype=float32)
    """
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise InvalidInputError(f"disparity must be an (H, W) map, got shape {d.shape}")
    H, W = d.shape
    ok = np.isfinite(d)
    if not ok.any():
        return d.copy()
    cols = np.broadcast_to(np.arange(W), (H, W))
    left_idx = np.maximum.accumulate(np.where(ok, cols, -1), axis=1)
    right_idx = np.minimum.accumulate(np.where(ok, cols, W)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(H)[:, None]
    lv = np.where(left_idx >= 0, d[rows, np.clip(left_idx, 0, W - 1)], np.inf)
    rv = np.where(right_idx < W, d[rows, np.clip(right_idx, 0, W - 1)], np.inf)
    fill = np.minimum(lv, rv)
    fill[~np.isfinite(fill)] = np.median(d[ok])
    return np.where(ok, d, fill).astype(np.float32)


# --------------------------------------------------------------------------- fusion

@dataclass
class StereoResult:
    """Depth of a rectified pair.

    Attributes
    ----------
    depth : ndarray of shape (H, W), float32
        z-depth of the left image, metres; NaN = unknown (only with
        ``fusion="none"``: the fused maps are dense).
    disparity : ndarray of shape (H, W), float32
        The disparity of ``depth`` (pixels, NaN = unknown).
    confidence : ndarray of shape (H, W), float32
        ``1 / (1 + sigma / CONFIDENCE_SIGMA)`` in [0, 1], 0 where unknown.
    sigma : ndarray of shape (H, W), float32
        Expected fractional depth error per pixel: ``sigma_g / (g + doffs)``
        over the match confidence where stereo is kept, the fitted surface's
        spread (or :data:`MONO_LAMBDA` where no stereo reached) elsewhere.
    source : ndarray of shape (H, W), uint8
        0 unknown, 1 stereo, 2 fused surface (mono and neighbouring stereo),
        3 occlusion (the background next to it, :func:`occlusion_holes`).
    stereo : StereoMatch
        The matcher's raw output.
    calib : StereoCalib
    intrinsics : CameraIntrinsics
        Of the left image.
    labels, alpha, work_intrinsics, edges, y
        The plane MRF's superpixels and planes (``fusion="plane"``), else None;
        as :class:`make3d.core.depth.DepthResult`.
    method : str
        ``"BACKEND+FUSION"``, e.g. ``"sgbm+plane"``.
    mono_scale : float
        Factor applied to the monocular depths to match the stereo (1 if none).
    rectification : dict
        :func:`check_rectified`'s findings (without the feature list).
    timings : dict
        Seconds per stage.
    """

    depth: np.ndarray
    disparity: np.ndarray
    confidence: np.ndarray
    sigma: np.ndarray
    source: np.ndarray
    stereo: StereoMatch
    calib: StereoCalib
    intrinsics: CameraIntrinsics
    labels: np.ndarray = None
    alpha: np.ndarray = None
    work_intrinsics: CameraIntrinsics = None
    edges: np.ndarray = None
    y: np.ndarray = None
    method: str = ""
    mono_scale: float = 1.0
    rectification: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def _confidence(sigma):
    with np.errstate(invalid="ignore"):
        c = 1.0 / (1.0 + sigma / CONFIDENCE_SIGMA)
    return np.where(np.isfinite(c), c, 0.0).astype(np.float32)


def _resize_nearest(a, w, h):
    if a.shape == (h, w):
        return a
    return cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST)


def occlusion_holes(disparity, jump=3.0):
    """Unmatched pixels explained by occlusion, and the background disparity they take.

    In the left view, the pixels hidden from the right camera lie just left of
    a foreground edge: on a row, where the next match to the right is nearer
    (larger disparity, by more than ``jump`` px) than the last match to the
    left, the ``d_right - d_left`` pixels before the edge are occluded (the
    width of the occluded band is the disparity jump).  They belong to the
    background, i.e. the left neighbour.

    Parameters
    ----------
    disparity : ndarray of shape (H, W)
        Disparity, pixels; NaN = unmatched.
    jump : float, optional
        Smallest disparity step, pixels, that counts as an occluding edge.

    Returns
    -------
    mask : ndarray of shape (H, W), bool
    background : ndarray of shape (H, W), float32
        The left neighbour's disparity (NaN outside ``mask``).

    Raises
    ------
    InvalidInputError
        If ``disparity`` is not 2-D.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.stereo import occlusion_holes
    >>> d = np.array([[2.0] + [np.nan] * 6 + [6.0]])
    >>> m, bg = occlusion_holes(d)
    >>> m.astype(int).tolist(), float(bg[0, 2])
    ([[0, 0, 1, 1, 1, 1, 1, 0]], 2.0)
    """
    d = np.ascontiguousarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise InvalidInputError(f"disparity must be an (H, W) array, got shape {d.shape}")
    mask = np.zeros(d.shape, bool)
    background = np.full(d.shape, np.nan, np.float32)
    _sk.occlusion_rows(d, float(jump), mask.view(np.uint8), background)
    return mask, background


def _merge(stereo_disp, stereo_sigma, fused_disp, fused_sigma, keep_px, occlusion=True):
    """Per pixel: stereo where it has a match (within ``keep_px`` of the fused surface),
    the background where the hole is an occlusion, the fused surface elsewhere."""
    keep = np.isfinite(stereo_disp)
    if keep_px is not None:
        with np.errstate(invalid="ignore"):
            keep &= np.abs(stereo_disp - fused_disp) <= keep_px
    occ, bg = occlusion_holes(np.where(keep, stereo_disp, np.nan))
    if not occlusion:
        occ[:] = False
    disp = np.where(keep, stereo_disp, np.where(occ, bg, fused_disp)).astype(np.float32)
    sigma = np.where(keep, stereo_sigma, fused_sigma).astype(np.float32)
    source = np.where(keep, 1, np.where(occ, 3, np.where(np.isfinite(fused_disp), 2, 0)))
    return disp, sigma, source.astype(np.uint8)


def _merge_holes(stereo_disp, stereo_sigma, full_labels, alpha, sp_sigma, calib, settings,
                 occlusion=True, disparity_range=None):
    """:func:`_merge` (``keep_px=None``) of the plane MRF's surface, and the depth.

    Every stereo match is kept, so the planes' depth and disparity are computed
    only where they are used (the holes that are not occlusions, and the
    pixels whose merged disparity has no depth), with the arithmetic of
    :func:`make3d.core.depth.planes_to_depth` and :func:`depth_to_disparity`:
    the result is the same as evaluating them on the whole image.
    ``disparity_range`` ``(lo, hi)`` clips the planes' disparities (see
    :func:`fuse_plane`).

    Returns
    -------
    disparity, sigma : ndarray of shape (H, W), float32
    source : ndarray of shape (H, W), uint8
    depth : ndarray of shape (H, W), float32
    """
    disp = np.asarray(stereo_disp).astype(np.float32)
    H, W = disp.shape
    keep = np.isfinite(disp)
    occ, bg = occlusion_holes(disp)
    if not occlusion:
        occ[:] = False
    hole = np.flatnonzero(~keep)
    occ_h = occ.ravel()[hole]
    lab = full_labels.ravel()
    fill = hole[~occ_h]
    g_fill = depth_to_disparity(_plane_depth_at(fill, lab, alpha, calib, settings), calib)
    if disparity_range is not None:
        g_fill = np.clip(g_fill, *disparity_range)
    flat = disp.reshape(-1)
    flat[hole[occ_h]] = bg.ravel()[hole[occ_h]]
    flat[fill] = g_fill
    sigma = np.asarray(stereo_sigma).astype(np.float32)
    sigma.reshape(-1)[hole] = sp_sigma[lab[hole]].astype(np.float32)
    source = keep.astype(np.uint8)
    src = source.reshape(-1)
    src[hole[occ_h]] = 3
    src[fill] = np.where(np.isfinite(g_fill), 2, 0)
    depth = disparity_to_depth(disp, calib)
    bad = np.flatnonzero(~np.isfinite(depth))
    if bad.size:  # disparity + doffs <= 0 (past infinity): the plane's depth, and its disparity
        z_bad = _plane_depth_at(bad, lab, alpha, calib, settings)
        depth.reshape(-1)[bad] = z_bad
        flat[bad] = depth_to_disparity(z_bad, calib)     # the PFM matches the depth map
        sigma.reshape(-1)[bad] = sp_sigma[lab[bad]].astype(np.float32)
        src[bad] = np.where(np.isfinite(z_bad), 2, 0)
    return disp, sigma, source, depth


def _plane_depth_at(index, labels, alpha, calib, settings):
    """``planes_to_depth(...).ravel()[index]`` for the flat pixel indices ``index``
    of the full-resolution ``labels`` (the same float32 arithmetic, on those pixels only)."""
    H, W = calib.height, calib.width
    rows, cols = np.divmod(index, W)
    lab = labels[index]
    a = np.asarray(alpha, dtype=np.float64).astype(np.float32)
    x32 = ((np.arange(W, dtype=np.float64) - calib.cx) / calib.fx).astype(np.float32)
    y32 = ((np.arange(H, dtype=np.float64) - calib.cy) / calib.fy).astype(np.float32)
    li = np.clip(lab, 0, None)
    denom = a[:, 0][li] * x32[cols]
    denom += a[:, 1][li] * y32[rows]
    denom += a[:, 2][li]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(1.0) / denom
    z[(lab < 0) | ~(z > 0) | ~np.isfinite(z)] = np.nan
    bad = ~np.isfinite(z)
    z = np.clip(z, settings["min_depth"], settings["max_depth"])
    z[bad] = settings["max_depth"]
    return z.astype(np.float32)


def _stereo_sigma(match_, calib, sigma_g):
    """Fractional depth error of each stereo pixel (NaN where no match)."""
    s = log_depth_sigma(match_.disparity, calib, sigma_g)
    return (s / np.maximum(match_.confidence, 0.1)).astype(np.float32)


def _robust_planes(sp_, rays, z, w, K, iters=5, min_points=6):
    """Per superpixel, ``argmin sum w |z R.alpha - 1|`` by IRLS (batched 3 x 3 solves).

    Returns the planes (K, 3) and which superpixels had ``min_points`` points
    and a well-conditioned fit.
    """
    A = z[:, None] * rays                              # rows of z R
    n = np.bincount(sp_, minlength=K)
    alpha = np.zeros((K, 3))
    ww = w.copy()
    ok = n >= min_points
    for _ in range(iters):
        outer = (ww[:, None, None] * A[:, :, None] * A[:, None, :]).reshape(-1, 9)
        M = np.stack([np.bincount(sp_, outer[:, k], minlength=K) for k in range(9)],
                     axis=1).reshape(K, 3, 3)
        b = np.stack([np.bincount(sp_, ww * A[:, k], minlength=K) for k in range(3)], axis=1)
        tr = np.trace(M, axis1=1, axis2=2)
        M = M + (1e-9 * tr + 1e-300)[:, None, None] * np.eye(3)
        cond_ok = np.linalg.cond(M) < 1e10
        sol = np.zeros((K, 3))
        good = ok & cond_ok
        if good.any():
            sol[good] = np.linalg.solve(M[good], b[good][:, :, None])[:, :, 0]
        alpha = sol
        r = np.abs(np.einsum("ij,ij->i", A, alpha[sp_]) - 1.0)
        ww = w / np.maximum(r, 1e-3)
    return alpha, good


def fusion_settings(width, height):
    """Working copy of the plane fusion's monocular part for a ``width`` x ``height`` pair.

    The monocular analysis runs on a copy whose long side is 120 / 450 of the
    pair's for pairs up to 450 px on their long side (at least
    :data:`FUSION_MIN_LONG_SIDE`), 320 (:data:`FUSION_SETTINGS`) from 650 px
    on, and linear in between (:data:`FUSION_LONG_SIDES`): stereo carries the
    detail, and on small pairs the copy's fixed costs would otherwise dwarf the
    matcher's.  Measured with ``bench/stereo.py`` (2026-12-18, leave-scene-out,
    against the copies of 0.45 times the pair's size, 160-320 px, used before):
    on the 2001/2003 Middlebury pairs and the small 2014 ones (284-450 px
    wide) a 120 x 90 copy is as accurate (fused bad-2 over those 11 pairs
    5.1 % against 5.2 %, each within 0.6 points; log10 0.0162 both); on the
    2014 quarter-size pairs (659-741 px) the full 320 x 240 copy for all is a
    little better than 0.45 times their size (bad-2 14.55 % against 14.62 %,
    log10 0.0110 against 0.0113), and 120 x 90 worse (15.0 %).  Over all 25
    pairs: bad-2 10.39 % against 10.48 %.

    Below 450 px the copy shrinks with the pair since 2026-12-22 (it was 120 px
    for all of them): on the smallest pair, Map (284 x 216, 48 disparities,
    OpenCV's SGBM 8 ms), the 120 x 90 copy made the fusion 3.8-4.2 times
    SGBM's time and the 76 x 57 one 2.6 times.  It costs a little accuracy
    there (``bench/stereo.py``: fused bad-2 on Map 1.17 % against 1.04 %,
    log10 0.0252 against 0.0242; over the 11 pairs up to 450 px 5.12 %
    against 5.06 %; over all 25 10.42 % against 10.39 %, log10 0.01327
    against 0.01326).  A fixed 100 x 75 copy for all of them costs more
    (5.28 %: the 450 px pairs lose up to 1.2 points), and twice as many
    stereo points on the small copies (stride 2) won back only 0.02 points.

    Parameters
    ----------
    width, height : int
        Size of the pair, pixels.

    Returns
    -------
    dict
        ``work_long`` and ``work_short`` (pipeline settings, pixels).

    Examples
    --------
    >>> from make3d.core.stereo import fusion_settings
    >>> fusion_settings(741, 497), fusion_settings(550, 400), fusion_settings(450, 375)
    ({'work_long': 320, 'work_short': 240}, {'work_long': 220, 'work_short': 165}, \
{'work_long': 120, 'work_short': 90})
    >>> fusion_settings(284, 216)
    {'work_long': 76, 'work_short': 57}
    """
    top = FUSION_SETTINGS["work_long"]
    pair, copy = zip(*FUSION_LONG_SIDES)
    long_side = int(min(top, max(FUSION_MIN_LONG_SIDE,
                                 round(np.interp(max(width, height), pair, copy)))))
    short = FUSION_SETTINGS["work_short"] * long_side / top
    return {"work_long": long_side, "work_short": int(round(short))}


#: :func:`planes_for_depth` keeps the fused MRF's plane of a superpixel whose median relative
#: departure from the depth map over its pixels is at most this (on synthetic pairs with
#: truth those planes lie closer to the true surface than refitted ones, with fewer cracks).
KEEP_PLANE_TOL = 0.05


def _fusion_pipeline_settings(model, copy, settings):
    """The pipeline settings of a fusion's monocular part: the model's, then the fusion's
    working ``copy`` (``work_long`` / ``work_short``), then the caller's ``settings``
    (a dict of known settings, checked; None for none)."""
    from make3d.core.model import DEFAULT_SETTINGS, check_settings

    if settings is None:
        settings = {}
    if not isinstance(settings, dict):
        raise InvalidInputError(f"settings must be a dict of pipeline settings, got "
                                f"{type(settings).__name__}")
    unknown = sorted(str(k) for k in settings if k not in DEFAULT_SETTINGS)
    if unknown:
        raise InvalidInputError(f"unknown pipeline setting{'s' if len(unknown) > 1 else ''} "
                                f"{', '.join(map(repr, unknown))}; known: "
                                f"{', '.join(DEFAULT_SETTINGS)}")
    return check_settings({**model.settings, **copy, **settings})


def planes_for_depth(res):
    """Plane parameters of a fused stereo result that agree with its depth map.

    The fused plane MRF's own planes (``res.alpha``) can be steep where a
    superpixel straddles a depth jump (the stereo points of both sides pull
    on one plane: tens of metres at one end), while ``res.depth`` keeps the
    stereo per pixel there.  A superpixel keeps the MRF's plane where that
    plane follows the depth map (median ``|1 - z_plane / z|`` over its pixels
    at most :data:`KEEP_PLANE_TOL`); the others' planes are refitted to the
    depth map by least relative absolute error
    (:func:`make3d.core.mesh.planes_from_depth` with ``robust``), so they take
    the side most of their pixels are on; one whose refitted plane leaves its
    own pixels' depths by more than 3 times (a sliver's wild tilt) gets a
    fronto-parallel plane at its median depth, and one with fewer than 3
    valid depths keeps the MRF's plane.  ``make3d stereo`` writes these to its
    planes file, so ``make3d mesh`` of it follows the depth map.  (Refitting
    every plane instead put the mesh further from the true surface on
    synthetic pairs with truth, with more cracks.)

    Parameters
    ----------
    res : StereoResult
        With planes (``fusion="plane"``).

    Returns
    -------
    alpha : ndarray of shape (K, 3), float64
        For ``res.labels`` on ``res.work_intrinsics``.

    Raises
    ------
    InvalidInputError
        If ``res`` has no planes (``labels`` or ``alpha`` is None).
    """
    from make3d.core._arrays import grouped_median
    from make3d.core.mesh import planes_from_depth

    if res.labels is None or res.alpha is None:
        raise InvalidInputError("this stereo result has no planes (fusion='plane' makes them)")
    lab, alpha = planes_from_depth(res.labels, res.depth, res.work_intrinsics, robust=True)
    fit = np.zeros(len(res.alpha), bool)
    fit[np.unique(lab[lab >= 0])] = True                  # unfit superpixels are -1
    refit = np.where(fit[:, None], alpha, res.alpha)
    # the MRF's plane where it already follows the depth map: its median |1 - z_plane / z|
    # over the superpixel's pixels within KEEP_PLANE_TOL
    labels = np.asarray(res.labels)
    h, w = labels.shape
    d = np.asarray(res.depth, np.float32)
    if d.shape != (h, w):
        d = cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST)
    z_plane = depth_from_planes(labels, res.alpha, res.work_intrinsics)   # NaN: edge-on, behind
    ok = (labels >= 0) & np.isfinite(d) & (d > 0)
    dev = np.abs(1.0 - z_plane[ok] / d[ok])
    dev[~np.isfinite(dev)] = np.inf
    med = grouped_median(dev, labels[ok].astype(np.int64), len(res.alpha))
    keep = np.nan_to_num(med, nan=np.inf) <= KEEP_PLANE_TOL
    return np.where(keep[:, None], res.alpha, refit)


def fuse_plane(image, calib, match_, model, *, sigma_g=SIGMA_G, keep_px=None, stride=3,
               max_points=None, aggregate=False, mono_weight=1.0, occlusion_fill=True,
               solver="fast", tol=1e-3, settings=None, scene=None, mono_mrf=None,
               callback=None):
    """Stereo + mono in the plane-parameter MRF: stereo as extra fractional data terms.

    Every ``stride``-th working-copy pixel with a stereo match adds
    ``w |z_s R.alpha - 1|`` to the superpixel's data term (``z_s`` its stereo
    range, ``w = MONO_LAMBDA / lambda`` shared among the superpixel's stereo
    points, ``lambda = sigma / sqrt(2)``, ``sigma`` as
    :func:`log_depth_sigma` over the match confidence).  With ``aggregate``
    the points of a superpixel with at least 6 of them are first summarised
    by their robust plane (IRLS for the same weighted L1 cost) and enter at
    the superpixel's own sample points with the same total weight: a problem
    about 10 times smaller (MAP ~40 % faster), slightly less accurate in the
    holes (bench/stereo.py: bad-2 there 41.3 % against 40.3 %).  The
    monocular depths are first scaled to the stereo (median ratio over the
    matched points).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        Left image, RGB.
    calib : StereoCalib
        Of ``image``.
    match_ : StereoMatch
        Disparity of ``image`` (:func:`match`).
    model : DepthModel
    sigma_g : float
        Disparity standard deviation, pixels.
    keep_px : float or None
        Per pixel, a stereo disparity is kept if it is within this of the
        fused planes; None (default) keeps every stereo match.
    stride : int
        Sampling step of the stereo points on the working copy.  3 is as
        accurate as 2 on Middlebury 2014Q (bad-2 within 0.3 points on five
        scenes) and makes the MAP solve about a third faster.
    max_points : int or None
        At most this many stereo points per superpixel (None: all).
    aggregate : bool
        Summarise well-matched superpixels' stereo points by a robust plane.
    mono_weight : float
        Factor on the monocular data term.
    occlusion_fill : bool
        Give unmatched pixels explained by occlusion the background's
        disparity (:func:`occlusion_holes`) instead of the fused surface.
    tol : float
        Relative duality-gap tolerance of the MAP solve.
    solver : {"fast", "highs"}
    settings : dict, optional
        Overrides of the pipeline settings (checked), over ``model.settings``
        with :func:`fusion_settings` of the image's size.
    scene : make3d.core.depth.SceneData, optional
        ``analyse_image(image, calib.intrinsics, settings, lines=False)`` if
        already computed (e.g. in parallel with the matching).
    mono_mrf : tuple, optional
        ``build_plane_mrf(scene, model, terms=FUSION_TERMS)`` of that scene if
        already computed (:data:`FUSION_TERMS`: no co-linearity term).
    callback : callable, optional
        ``callback(stage_name)``.

    Returns
    -------
    StereoResult

    Raises
    ------
    InvalidInputError
        If ``model`` is not a :class:`~make3d.core.model.DepthModel`, or
        (without ``scene``) the image is not (H, W, 3) uint8, uint16 or float
        in [0, 1].
    SolverError
        If the MAP solve fails.
    """
    from make3d.core.depth import (analyse_image, build_plane_mrf, planes_to_depth,
                                   upsample_labels)
    from make3d.core.mrf_plane import PlaneMRF, solve_plane_mrf

    stride = check_number(stride, "stride", low=1, integer=True)
    max_points = check_number(max_points, "max_points", low=1, integer=True, none_ok=True)
    mono_weight = check_number(mono_weight, "mono_weight", low=0)
    tol = check_number(tol, "tol", low=0, low_open=True)
    intr = calib.intrinsics
    s = _fusion_pipeline_settings(check_model(model, "fuse_plane"),
                                  fusion_settings(image.shape[1], image.shape[0]), settings)
    if scene is None:
        scene = analyse_image(image, intr, s, callback=callback, lines=False)
    timings = dict(scene.timings)
    t0 = time.perf_counter()
    wk = scene.intrinsics
    h, w = scene.image.shape[:2]
    labels = scene.labels
    disp_w = _resize_nearest(match_.disparity, w, h)
    stereo_sigma = _stereo_sigma(match_, calib, sigma_g)
    sig_w = _resize_nearest(stereo_sigma, w, h)
    rng_w = z_to_range(disparity_to_depth(disp_w, calib), wk)
    rr, cc = np.mgrid[0:h:stride, 0:w:stride]
    rr, cc = rr.ravel(), cc.ravel()
    ok = np.isfinite(rng_w[rr, cc]) & (rng_w[rr, cc] >= s["min_depth"]) \
        & (rng_w[rr, cc] <= s["max_depth"])
    rr, cc = rr[ok], cc[ok]
    sp_ = labels[rr, cc].astype(np.int64)
    if max_points and len(sp_):
        # at most max_points per superpixel, spread over it (a fixed pseudo-random pick)
        order = np.lexsort((np.random.default_rng(0).permutation(len(sp_)), sp_))
        first = np.searchsorted(sp_[order], sp_[order], side="left")
        keep = np.sort(order[np.arange(len(order)) - first < max_points])
        rr, cc, sp_ = rr[keep], cc[keep], sp_[keep]
    z_s = rng_w[rr, cc].astype(np.float64)
    lam = sig_w[rr, cc].astype(np.float64) / math.sqrt(2.0)
    K = scene.n_superpixels
    n_sp = np.bincount(sp_, minlength=K)
    weight = MONO_LAMBDA / np.maximum(lam, 1e-4) / np.maximum(n_sp[sp_], 1)

    if aggregate and len(sp_):
        # one robust plane per well-matched superpixel from all its stereo points, entered
        # at the superpixel's own sample points (a 10x smaller MAP problem)
        rays = pixel_rays(wk, rr, cc)
        alpha_s, good = _robust_planes(sp_, rays, z_s, weight, K)
        ps = np.asarray(scene.pts_sp, np.int64)
        pr = pixel_rays(wk, scene.pts_rows, scene.pts_cols)
        with np.errstate(divide="ignore"):
            z_fit = 1.0 / np.einsum("ij,ij->i", pr, alpha_s[ps])
        use = good[ps] & np.isfinite(z_fit) & (z_fit >= s["min_depth"]) \
            & (z_fit <= s["max_depth"])
        tot = np.bincount(sp_, weight, minlength=K)
        n_use = np.bincount(ps[use], minlength=K)
        raw = ~good[sp_]
        agg = (ps[use], pr[use], z_fit[use], tot[ps[use]] / np.maximum(n_use[ps[use]], 1))
        pts = (np.concatenate([agg[0], sp_[raw]]), np.vstack([agg[1], rays[raw]]),
               np.concatenate([agg[2], z_s[raw]]), np.concatenate([agg[3], weight[raw]]))
    else:
        pts = (sp_, pixel_rays(wk, rr, cc), z_s, weight)

    mrf, y = build_plane_mrf(scene, model, terms=FUSION_TERMS) if mono_mrf is None \
        else mono_mrf
    # the monocular scale, aligned to the stereo's on the matched sample points
    at = rng_w[np.asarray(scene.pts_rows, np.int64), np.asarray(scene.pts_cols, np.int64)]
    m = np.isfinite(at) & (at > 0)
    scale = 1.0
    data_dhat, pair_dhat, data_weight = mrf.data_dhat, mrf.pair_dhat, mrf.data_weight
    if m.sum() >= 20:
        scale = float(np.exp(np.median(np.log(at[m] / mrf.data_dhat[m]))))
        data_dhat, pair_dhat = data_dhat * scale, pair_dhat * scale
    if mono_weight != 1.0:
        data_weight = data_weight * mono_weight
    # one PlaneMRF (one validation pass) with the stereo points appended to the data terms
    mrf = PlaneMRF(mrf.n_planes, np.concatenate([mrf.data_plane, pts[0]]),
                   np.vstack([mrf.data_ray, pts[1]]), np.concatenate([data_dhat, pts[2]]),
                   np.concatenate([data_weight, pts[3]]), mrf.pair_i, mrf.pair_j,
                   mrf.pair_ray_i, mrf.pair_ray_j, pair_dhat, mrf.pair_weight)
    timings["mrf_build"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = solve_plane_mrf(mrf, solver=solver, tol=tol)
    timings["map"] = time.perf_counter() - t0
    if callback is not None:
        callback("map")
    t0 = time.perf_counter()
    # spread of each superpixel's stereo about its plane: the fused surface's error there
    plane_rng = 1.0 / np.maximum(np.einsum("ij,ij->i", pixel_rays(wk, rr, cc),
                                           res.alpha[sp_]), 1e-9)
    n1 = np.maximum(n_sp, 1)
    resid = np.bincount(sp_, np.abs(np.log(z_s / plane_rng)), minlength=K) / n1
    mean_sig = np.bincount(sp_, lam * math.sqrt(2.0), minlength=K) / n1
    sp_sigma = np.where(n_sp >= 3, np.maximum(resid, mean_sig), MONO_LAMBDA)
    full_labels = upsample_labels(labels, intr.width, intr.height)
    # the fused surface stays within the searched disparities (the range the calibration,
    # the features or the caller give the scene): a plane extrapolated past it is not
    # evidence of anything nearer or farther
    g_range = (np.float32(match_.min_disparity),
               np.float32(match_.min_disparity + match_.num_disparities))
    if keep_px is None and len(res.alpha):
        # every stereo match is kept: the planes are needed only in the holes
        disp, sigma, source, depth = _merge_holes(match_.disparity, stereo_sigma, full_labels,
                                                  res.alpha, sp_sigma, calib, s,
                                                  occlusion_fill, g_range)
    else:
        z_plane = planes_to_depth(labels, res.alpha, wk, intr, s)
        g_plane = np.clip(depth_to_disparity(z_plane, calib), *g_range)
        fused_sigma = sp_sigma[full_labels].astype(np.float32)
        disp, sigma, source = _merge(match_.disparity, stereo_sigma, g_plane, fused_sigma,
                                     keep_px, occlusion_fill)
        depth = disparity_to_depth(disp, calib)
        bad = ~np.isfinite(depth)
        if bad.any():  # planes past infinity in disparity: keep the plane depth
            depth[bad] = z_plane[bad]
    timings["merge"] = time.perf_counter() - t0
    return StereoResult(depth=depth, disparity=disp, confidence=_confidence(sigma),
                        sigma=sigma, source=source, stereo=match_, calib=calib,
                        intrinsics=intr, labels=labels, alpha=res.alpha, work_intrinsics=wk,
                        edges=scene.graph.edges, y=y, method=f"{match_.backend}+plane",
                        mono_scale=scale, timings=timings)


def stereo_grid_terms(match_, calib, grid_shape, *, sigma_g=SIGMA_G, min_valid=0.25):
    """The stereo data term of the point-wise MRF (Eq. 3.2) on a patch grid.

    Parameters
    ----------
    match_ : StereoMatch
    calib : StereoCalib
    grid_shape : tuple of int
        (R, C) patches covering the image.
    sigma_g : float
    min_valid : float
        Patches with a smaller fraction of matched pixels get no stereo term.

    Returns
    -------
    target : ndarray of shape (R, C), float64
        Natural log of the stereo range per patch (NaN where no term).
    weight : ndarray of shape (R, C), float64
        ``1 / lambda_stereo = sqrt(2) / sigma`` times the matched fraction; 0
        where no term.
    """
    from make3d.core.pointwise import patch_log_depth

    R, C = (int(v) for v in grid_shape)
    intr = calib.intrinsics
    rng_m = z_to_range(disparity_to_depth(match_.disparity, calib), intr)
    target = patch_log_depth(rng_m, (R, C), min_valid=min_valid).astype(np.float64)
    sig = _stereo_sigma(match_, calib, sigma_g)
    ok = np.isfinite(sig)
    frac = cv2.resize(ok.astype(np.float32), (C, R), interpolation=cv2.INTER_AREA)
    ssum = cv2.resize(np.where(ok, sig, 0).astype(np.float32), (C, R),
                      interpolation=cv2.INTER_AREA)
    with np.errstate(invalid="ignore", divide="ignore"):
        sig_p = ssum / frac
        weight = np.where(np.isfinite(target) & (frac > 0),
                          frac * math.sqrt(2.0) / np.maximum(sig_p, 1e-4), 0.0)
    return target, weight.astype(np.float64)


def _grid_differences(R, C):
    """(E, R*C) sparse 4-neighbour differences of a grid."""
    import scipy.sparse as sparse

    idx = np.arange(R * C).reshape(R, C)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    E = a.size
    return sparse.csr_matrix((np.r_[np.ones(E), -np.ones(E)],
                              (np.r_[np.arange(E), np.arange(E)], np.r_[a, b])),
                             shape=(E, R * C))


def smooth_stereo_grid(target, weight, *, smoothness=10.0, solver="fast"):
    """"Stereo (smooth)" of Table 3.1: the Laplacian MRF with the stereo term and no mono term.

    ``min sum_i w_i |d_i - t_i| + smoothness * sum_(i,j) |d_i - d_j|`` over the
    4-neighbour grid: interpolation and region filling of the stereo log depth
    with a constant (image-independent) smoothing weight.

    Parameters
    ----------
    target, weight : ndarray of shape (R, C)
        From :func:`stereo_grid_terms`.
    smoothness : float
        The constant ``1 / lambda_2``.
    solver : {"fast", "highs"}

    Returns
    -------
    ndarray of shape (R, C), float32
        Natural log depth; NaN everywhere if no patch has stereo.
    """
    import scipy.sparse as sparse

    from make3d.core.l1 import solve_weighted_l1

    t = np.asarray(target, float)
    w = np.asarray(weight, float)
    R, C = t.shape
    has = w > 0
    if not has.any():
        return np.full((R, C), np.nan, np.float32)
    ek = np.flatnonzero(has.ravel())
    Q = _grid_differences(R, C)
    A = sparse.vstack([sparse.identity(R * C, format="csr")[ek], Q]).tocsr()
    b = np.r_[t.ravel()[ek], np.zeros(Q.shape[0])]
    ww = np.r_[w.ravel()[ek], np.full(Q.shape[0], float(smoothness))]
    x0 = np.full(R * C, float(np.median(t[has])))
    res = solve_weighted_l1(A, b, ww, method=solver, x0=x0)
    return res.x.reshape(R, C).astype(np.float32)


def fuse_pointwise_grid(pointwise_model, features, target, weight, *, solver="fast",
                        stereo_weight=None):
    """MAP log depth of Eq. 3.2: the point-wise Laplacian MRF plus the stereo term.

    The monocular prediction is first shifted (in log depth) by the median
    difference to the stereo target over the patches that have one.  The
    stereo term's weights are multiplied by the model's learned
    ``stereo_weight`` (:func:`fit_stereo_weight`).

    Parameters
    ----------
    pointwise_model : make3d.core.pointwise.PointwiseModel
    features : make3d.core.pointwise.PointFeatures
    target, weight : ndarray of shape (R, C)
        From :func:`stereo_grid_terms` (log range and ``1 / lambda``).
    solver : {"fast", "highs"}
    stereo_weight : float, optional
        Overrides ``pointwise_model.stereo_weight``.

    Returns
    -------
    log_depth : ndarray of shape (R, C), float32
    offset : float
        The log-depth shift applied to the monocular term.
    """
    from make3d.core.pointwise import predict_pointwise

    has = np.asarray(weight) > 0
    offset = 0.0
    if has.sum() >= 5:
        d_hat = predict_pointwise(pointwise_model, features, method="laplacian", solver=solver,
                                  smoothness=0.0)
        offset = float(np.median(target[has] - d_hat[has]))
    f = pointwise_model.stereo_weight if stereo_weight is None else float(stereo_weight)
    lr = predict_pointwise(pointwise_model, features, method="laplacian", solver=solver,
                           extra_data=(np.where(has, target - offset, 0.0), f * weight))
    return (lr + offset).astype(np.float32), offset


#: Factors on the stereo term of the point-wise fusion that :func:`fit_stereo_weight` tries.
STEREO_WEIGHT_GRID = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0)
#: Training pairs :func:`fit_stereo_weight` needs at most (callers pick evenly spaced ones:
#: one scalar is learned, and each pair costs a MAP solve per factor, ~0.3 s each).
STEREO_WEIGHT_MAX_PAIRS = 40


def spread_subset(n, k):
    """Indices of at most ``k`` of ``n`` items, evenly spaced, in order (all if ``n <= k``).

    Parameters
    ----------
    n : int
        Number of items.
    k : int
        Most indices to pick.

    Returns
    -------
    list of int
        Sorted and distinct; when ``n > k >= 2`` they include ``0`` and
        ``n - 1`` (rounding may merge some, giving fewer than ``k``).

    Examples
    --------
    >>> from make3d.core.stereo import spread_subset
    >>> spread_subset(10, 3)
    [0, 4, 9]
    """
    if n <= k:
        return list(range(n))
    return sorted({int(i) for i in np.linspace(0, n - 1, k).round()})


@dataclass
class FusionCase:
    """One stereo training pair on the point-wise model's patch grid (:func:`fusion_case`).

    Attributes
    ----------
    features : make3d.core.pointwise.PointFeatures
    target, weight : ndarray of shape (R, C)
        The stereo term (:func:`stereo_grid_terms`).
    truth : ndarray of shape (R, C)
        True natural-log range per patch, NaN unknown.
    """

    features: object
    target: np.ndarray
    weight: np.ndarray
    truth: np.ndarray


def fusion_case(left, right, calib, true_depth, grid_shape, *, settings, backend="sad",
                sigma_g=SIGMA_G, min_disparity=None, max_disparity=None):
    """The terms of Eq. 3.2 for one rectified training pair with true z-depth.

    Parameters
    ----------
    left, right : ndarray of shape (H, W, 3)
        The pair, RGB (uint8 or float in [0, 1]).
    calib : StereoCalib
    true_depth : ndarray of shape (H, W)
        True z-depth of the left view, metres, NaN unknown.
    grid_shape : tuple of int
        The point-wise model's patch grid.
    settings : dict
        Model settings (working-copy size of the monocular features).
    backend : {"sad", "sgbm"}
        The stereo matcher (the seed's SAD by default, as in Table 3.1).
    sigma_g : float
    min_disparity, max_disparity : int, optional
        Search range (default from the calibration / the images).

    Returns
    -------
    FusionCase
    """
    from make3d.core.filters import filter_bank
    from make3d.core.imageops import working_copy
    from make3d.core.pointwise import patch_log_depth, pointwise_features

    L, R = check_pair(left, right)
    H, W = L.shape
    min_disparity, max_disparity = calib_search_limits(calib, W, min_disparity, max_disparity)
    lo, num = disparity_range(W, check_rectified(L, R)["dx"], min_disparity=min_disparity,
                              max_disparity=max_disparity)
    m = match(left, right, backend, lo, num)
    intr = calib.intrinsics
    target, weight = stereo_grid_terms(m, calib, grid_shape, sigma_g=sigma_g)
    image = _as_rgb(left)
    work, _ = working_copy(image, intr, settings["work_long"], settings["work_short"])
    feats = pointwise_features(filter_bank(work), grid_shape)
    truth = patch_log_depth(z_to_range(np.asarray(true_depth, np.float64), intr), grid_shape,
                            min_valid=0.5).astype(np.float64)
    return FusionCase(feats, target, weight, truth)


def fit_stereo_weight(cases, pointwise_model, *, grid=STEREO_WEIGHT_GRID, solver="fast"):
    """Learn the factor on the stereo term of Eq. 3.2 from training pairs.

    The seed derives the stereo term's weight from ``sigma_g ~ 0.2 px``
    alone and notes (fn. 4) that it could be learned instead.  Per pixel that
    figure holds (measured: 0.18 px on make3d synth pairs, 0.26 px on
    Middlebury with the SAD matcher), but a patch's stereo log depth averages
    many pixels, and the learned monocular smoothness terms are strong, so
    the weight that balances stereo against the monocular MRF is an
    empirical question.  This picks, from ``grid``, the factor whose fused
    MAP has the smallest mean absolute log error on the cases' known
    patches (within 0.1 % of the smallest: the smaller factor, since the L1
    MAP stops changing once stereo wins every patch).

    Parameters
    ----------
    cases : sequence of FusionCase
        Training pairs (:func:`fusion_case`), never test pairs.
    pointwise_model : make3d.core.pointwise.PointwiseModel
        With its Laplacian part.
    grid : sequence of float
        Factors to try (> 0).
    solver : {"fast", "highs"}

    Returns
    -------
    factor : float
    errors : dict of float to float
        Mean absolute log10 error of each factor, pooled over the cases'
        patches with truth.

    Raises
    ------
    InvalidInputError
        If no case has a patch with both truth and stereo.
    """
    grid = sorted(float(g) for g in grid)
    if not grid or grid[0] <= 0:
        raise InvalidInputError(f"stereo weight factors must be positive, got {grid}")
    sums = dict.fromkeys(grid, 0.0)
    n = 0
    for c in cases:
        known = np.isfinite(c.truth)
        if not (known & (c.weight > 0)).any():
            continue
        n += int(known.sum())
        for g in grid:
            fused, _ = fuse_pointwise_grid(pointwise_model, c.features, c.target, c.weight,
                                           solver=solver, stereo_weight=g)
            sums[g] += float(np.abs(fused[known] - c.truth[known]).sum())
    if n == 0:
        raise InvalidInputError("no training pair has patches with both true depth and "
                                "stereo matches: cannot learn the stereo weight")
    errors = {g: sums[g] / n / math.log(10) for g in grid}
    low = min(errors.values())
    best = min(g for g in grid if errors[g] <= low * (1 + 1e-3))
    return best, errors


def fuse_pointwise(image, calib, match_, model, *, sigma_g=SIGMA_G, keep_px=None,
                   solver="fast", settings=None, callback=None):
    """Stereo + mono in the point-wise Laplacian MRF (Eq. 3.2), then per-pixel stereo.

    Parameters
    ----------
    image, calib, match_, model, sigma_g, keep_px, solver, settings, callback
        As :func:`fuse_plane`; the model needs its point-wise part.

    Returns
    -------
    StereoResult

    Raises
    ------
    InvalidInputError
        If ``model`` is not a :class:`~make3d.core.model.DepthModel` or has
        no point-wise MRF.
    """
    from make3d.core.filters import filter_bank
    from make3d.core.imageops import working_copy
    from make3d.core.pointwise import PointwiseModel, pointwise_depth_map, pointwise_features

    if check_model(model, "fuse_pointwise").pointwise is None:
        raise InvalidInputError("this model has no point-wise MRF; train one with "
                                "`make3d train` or use --fusion plane")
    pm = PointwiseModel.from_arrays(model.pointwise)
    intr = calib.intrinsics
    s = _fusion_pipeline_settings(model, FUSION_SETTINGS, settings)
    timings = {}
    t0 = time.perf_counter()
    work, _ = working_copy(np.asarray(image, np.float32), intr, s["work_long"], s["work_short"])
    feats = pointwise_features(filter_bank(work), pm.grid_shape)
    timings["features"] = time.perf_counter() - t0
    if callback is not None:
        callback("features")
    t0 = time.perf_counter()
    target, weight = stereo_grid_terms(match_, calib, pm.grid_shape, sigma_g=sigma_g)
    has = weight > 0
    lr, offset = fuse_pointwise_grid(pm, feats, target, weight, solver=solver)
    timings["map"] = time.perf_counter() - t0
    if callback is not None:
        callback("map")
    t0 = time.perf_counter()
    z_f = np.clip(range_to_z(pointwise_depth_map(lr, (intr.height, intr.width)), intr),
                  s["min_depth"], s["max_depth"])
    g_f = depth_to_disparity(z_f, calib)
    # a patch held by stereo is as good as its stereo term (sigma = sqrt(2) / weight)
    with np.errstate(divide="ignore"):
        sig_grid = np.where(has, math.sqrt(2.0) / np.where(has, weight, 1.0), MONO_LAMBDA)
    fused_sigma = cv2.resize(sig_grid.astype(np.float32), (intr.width, intr.height),
                             interpolation=cv2.INTER_LINEAR)
    disp, sigma, source = _merge(match_.disparity, _stereo_sigma(match_, calib, sigma_g),
                                 g_f, fused_sigma, keep_px)
    depth = disparity_to_depth(disp, calib)
    bad = ~np.isfinite(depth)
    depth[bad] = z_f[bad]
    timings["merge"] = time.perf_counter() - t0
    return StereoResult(depth=depth, disparity=disp, confidence=_confidence(sigma),
                        sigma=sigma, source=source, stereo=match_, calib=calib,
                        intrinsics=intr, method=f"{match_.backend}+point-laplacian",
                        mono_scale=float(np.exp(offset)), timings=timings)


#: Arguments of :func:`fuse_plane` / :func:`fuse_pointwise` that
#: :func:`estimate_stereo_depth` sets itself (not allowed in ``fusion_options``).
_FUSE_ARGS = ("image", "calib", "match_", "model", "sigma_g", "keep_px", "solver", "settings",
              "scene", "mono_mrf", "callback")


def estimate_stereo_depth(left, right, calib, model=None, *, backend="sgbm", fusion="plane",
                          min_disparity=None, max_disparity=None, sigma_g=SIGMA_G,
                          keep_px=None, check_rectification=True, solver="fast",
                          settings=None, matcher_options=None, fusion_options=None,
                          parallel=True, callback=None):
    """Depth of a rectified stereo pair, improved with monocular cues (seed §3.2).

    Parameters
    ----------
    left, right : ndarray of shape (H, W, 3), (H, W) or (H, W, 1)
        The rectified pair, RGB or grey (uint8, uint16 or float in [0, 1]);
        ``left`` is the reference view.
    calib : StereoCalib
        Of the pair (:meth:`StereoCalib.from_middlebury`,
        :meth:`StereoCalib.from_kitti`, :meth:`StereoCalib.from_focal_baseline`).
    model : DepthModel, optional
        The monocular model (``make3d.io.models.load_model()``); needed
        unless ``fusion="none"``.
    backend : {"sgbm", "sad"}
        OpenCV's semi-global matcher, or the seed's SAD matcher.
    fusion : {"plane", "point-laplacian", "none"}
        Stereo + mono in the plane-parameter MRF (default), in the point-wise
        Laplacian MRF (Eq. 3.2), or stereo alone (NaN where unmatched).
    min_disparity, max_disparity : float, optional
        Search range in pixels; default: from ``calib.ndisp`` if set and
        smaller than the image (:func:`calib_search_limits`), else from
        matched image features.
    sigma_g : float
        Disparity standard deviation in pixels (seed: 0.2).
    keep_px : float or None
        A pixel keeps its stereo disparity if within this of the fused
        surface; None (default): every stereo match is kept.
    check_rectification : bool
        Match ORB features first and refuse an unrectified pair (and check
        the disparity range against them).
    solver : {"fast", "highs"}
    settings : dict, optional
        Overrides of the pipeline settings (known keys of
        :data:`make3d.core.model.DEFAULT_SETTINGS`, checked), applied over the
        model's settings with the monocular part on a small working copy
        (stereo carries the detail): :func:`fusion_settings` of the pair's
        size with the plane fusion (at most 320 x 240, less for pairs under
        650 px), :data:`FUSION_SETTINGS` (320 x 240) with the point-wise one.
        So ``{"sp_k": 60}`` keeps that copy; ``work_long`` / ``work_short``
        replace it.
    matcher_options : dict, optional
        Extra keywords of :func:`match_sad` / :func:`match_sgbm`.
    fusion_options : dict, optional
        Extra keywords of :func:`fuse_plane` (``stride``, ``max_points``,
        ``aggregate``, ``mono_weight``, ``occlusion_fill``, ``tol``).
    parallel : bool
        With the plane fusion, match in a second thread while the monocular
        analysis runs (both release the GIL), and, when the calibration or
        the caller gives both ends of the search range, check the
        rectification in that thread after the matching, while the fusion
        runs; the result is the same.
    callback : callable, optional
        ``callback(stage_name)`` after each stage, as it ends; with the plane
        fusion and both ends of the search range known, ``"checks"`` comes
        last (the check runs beside the fusion).

    Returns
    -------
    StereoResult

    Raises
    ------
    InvalidInputError
        If the images differ in size or are float images with values
        outside [0, 1], the calibration is for another size, the pair is not
        rectified, the disparity range is wrong, an option (or a key of
        ``matcher_options`` / ``fusion_options``) is unknown, or a fusion
        needs a model and none is given.
    SolverError
        If the MRF solve fails.

    Notes
    -----
    The call runs with one BLAS thread (``threadpoolctl``,
    process-wide while it runs): the matching thread has the other core, and
    the model's small matrix products gain nothing from threads.

    Examples
    --------
    >>> import cv2
    >>> import numpy as np
    >>> from make3d.core.stereo import StereoCalib, estimate_stereo_depth
    >>> rng = np.random.default_rng(1)
    >>> tex = cv2.GaussianBlur(rng.uniform(0, 1, (64, 112, 3)).astype(np.float32), (0, 0), 1)
    >>> calib = StereoCalib.from_focal_baseline(100.0, 0.1, 96, 64)
    >>> res = estimate_stereo_depth(tex[:, :96], tex[:, 8:104], calib, fusion="none",
    ...                             max_disparity=16, check_rectification=False)
    >>> round(float(np.nanmedian(res.depth)), 3)   # 100 * 0.1 / 8
    1.25
    """
    if backend not in BACKENDS:
        raise InvalidInputError(f"unknown stereo backend {backend!r}; choose from {BACKENDS}")
    if callback is not None and not callable(callback):
        raise InvalidInputError(f"callback must be callable (callback(stage_name)), got "
                                f"{type(callback).__name__}")
    if not isinstance(calib, StereoCalib):
        raise InvalidInputError(
            f"calib must be a make3d.core.stereo.StereoCalib, got {type(calib).__name__}; make "
            f"one with StereoCalib.from_middlebury, .from_kitti or .from_focal_baseline")
    if fusion not in FUSIONS:
        raise InvalidInputError(f"unknown fusion {fusion!r}; choose from {FUSIONS}")
    sigma_g = check_number(sigma_g, "sigma_g (disparity noise, px)", low=0, low_open=True)
    keep_px = check_number(keep_px, "keep_px", low=0, none_ok=True)
    min_disparity = check_number(min_disparity, "min_disparity", none_ok=True)
    max_disparity = check_number(max_disparity, "max_disparity", none_ok=True)
    if fusion != "none" and model is None:
        raise InvalidInputError(f"fusion {fusion!r} needs a monocular model; pass "
                                f"make3d.io.models.load_model() or use fusion='none'")
    if fusion != "none":
        check_model(model, "estimate_stereo_depth")
    matcher_options = check_options(_MATCHERS[backend], matcher_options, "matcher_options",
                                    exclude=_MATCH_ARGS)
    if fusion == "none":
        if fusion_options:
            raise InvalidInputError(
                f"unknown fusion_options {', '.join(repr(str(k)) for k in fusion_options)} "
                f"for fusion='none', which takes no options; drop them or choose a fusion")
        fusion_options = {}
    else:
        fuse = fuse_plane if fusion == "plane" else fuse_pointwise
        fusion_options = check_options(fuse, fusion_options, "fusion_options",
                                       exclude=_FUSE_ARGS)
    warn_if_8bit_in_16(left, "left")      # once here; check_pair runs more than once
    warn_if_8bit_in_16(right, "right")
    from make3d.core._blas import one_blas_thread

    # One BLAS thread (as make3d.core.learning's fits): the matching thread has the other
    # core, and the matrices are small; with 2 threads OpenBLAS wakes and spins a helper
    # thread, which on a busy machine made a 12k-term dot product take 8 ms (10 us alone).
    with one_blas_thread():
        return _stereo_depth(left, right, calib, model, backend, fusion, min_disparity,
                             max_disparity, sigma_g, keep_px, check_rectification, solver,
                             settings, matcher_options, fusion_options, parallel, callback)


def _stereo_depth(left, right, calib, model, backend, fusion, min_disparity, max_disparity,
                  sigma_g, keep_px, check_rectification, solver, settings, matcher_options,
                  fusion_options, parallel, callback):
    """The body of :func:`estimate_stereo_depth` (arguments checked)."""
    timings = {}
    t0 = time.perf_counter()
    L, R = check_pair(left, right)
    H, W = L.shape
    if (calib.width, calib.height) != (W, H):
        raise InvalidInputError(
            f"the calibration is for {calib.width}x{calib.height} images but the pair is "
            f"{W}x{H}; use the calibration of this resolution")
    info = {"matches": 0, "row_offset_px": None}
    dx = None
    min_disparity, max_disparity = calib_search_limits(calib, W, min_disparity, max_disparity)
    overlap = fusion == "plane" and parallel
    # with both limits known the search range does not depend on the features: the
    # rectification check (ORB features) then runs in the matching thread after the
    # match, beside the fusion
    defer = check_rectification and overlap and min_disparity is not None \
        and max_disparity is not None
    if check_rectification and not defer:
        found = check_rectified(L, R)
        dx = found.pop("dx")
        info = found
    lo, num = disparity_range(W, dx, min_disparity=min_disparity, max_disparity=max_disparity)
    timings["checks"] = time.perf_counter() - t0
    if callback is not None and not defer:
        callback("checks")
    t0 = time.perf_counter()
    image = _as_rgb(left)
    scene = mono_mrf = checks = None
    if overlap:
        # the matcher (OpenCV, or numpy) and the superpixels (compiled, nogil) release the
        # GIL: match in a second thread while the monocular analysis runs (then the check
        # there, while the fusion runs here)
        from concurrent.futures import ThreadPoolExecutor

        from make3d.core.depth import analyse_image, build_plane_mrf

        s = _fusion_pipeline_settings(model, fusion_settings(W, H), settings)
        checks = None
        with ThreadPoolExecutor(1) as pool:
            job = pool.submit(match, left, right, backend, lo, num, **matcher_options)
            if defer:   # after the matching (one worker), beside the fusion
                checks = pool.submit(_timed, check_rectified, L, R)
            # one thread: the matcher already runs in the other
            scene = analyse_image(image, calib.intrinsics, s, callback=callback, threads=1,
                                  lines=False)
            mono_mrf = build_plane_mrf(scene, model, terms=FUSION_TERMS)
            if checks is None:
                m = job.result()
            else:
                # the other thread checks once it has matched, while the fusion runs
                # here; this thread waits for the match rather than taking the check:
                # the fusion takes about as long as the check or longer, so the fusion
                # would only start later (measured on Map, 284x216: 39 -> 31 ms)
                try:
                    m = job.result()
                except Exception:
                    # the matcher may fail on the very pair it refuses: the check's error
                    # comes first (the other thread runs it after the failed match)
                    checks.result()
                    raise
                if callback is not None:
                    callback("matching")
                t1 = time.perf_counter()
                try:
                    fused = fuse_plane(image, calib, m, model, sigma_g=sigma_g,
                                       keep_px=keep_px, solver=solver, settings=settings,
                                       scene=scene, mono_mrf=mono_mrf, callback=callback,
                                       **fusion_options)
                except Exception as exc:  # the check's error comes first
                    fused = exc
                found, check_seconds = checks.result()
                dx = found.pop("dx")
                info = found
                # the features must agree with the range (raises as before if not)
                disparity_range(W, dx, min_disparity=min_disparity,
                                max_disparity=max_disparity)
                if isinstance(fused, Exception):
                    raise fused
                timings["checks"] += check_seconds
                if callback is not None:
                    callback("checks")
        timings["matching"] = m.seconds
        # (without the fusion, when it ran alongside the check)
        timings["matching+analysis"] = (time.perf_counter() if checks is None else t1) - t0
    else:
        m = match(left, right, backend, lo, num, **matcher_options)
        timings["matching"] = time.perf_counter() - t0
    if callback is not None and checks is None:   # (else reported once it was there)
        callback("matching")
    matched = m.valid
    if matched.any() and not (m.disparity[matched] + calib.doffs > 0).any():
        # every match lies past infinity: the fusion would give the monocular depth alone,
        # and call it stereo
        g = m.disparity[matched]
        raise InvalidInputError(
            f"no matched pixel has a positive disparity + doffs (matched {g.min():.0f}.."
            f"{g.max():.0f} px, doffs {calib.doffs:g} px), so stereo gives no depth; check "
            f"the calibration's doffs (and --min-disparity)")
    if fusion == "none":
        sigma = _stereo_sigma(m, calib, sigma_g)
        res = StereoResult(depth=disparity_to_depth(m.disparity, calib),
                           disparity=m.disparity.copy(), confidence=_confidence(sigma),
                           sigma=sigma, source=np.isfinite(m.disparity).astype(np.uint8),
                           stereo=m, calib=calib, intrinsics=calib.intrinsics,
                           method=f"{backend}+none")
    elif fusion == "plane":
        if overlap and checks is not None:
            res = fused       # fused above, while the other thread checked
        else:
            res = fuse_plane(image, calib, m, model, sigma_g=sigma_g, keep_px=keep_px,
                             solver=solver, settings=settings, scene=scene,
                             mono_mrf=mono_mrf, callback=callback, **fusion_options)
        if scene is not None:  # its stages ran alongside the matching
            for k in scene.timings:
                res.timings.pop(k, None)
    else:
        res = fuse_pointwise(image, calib, m, model, sigma_g=sigma_g, keep_px=keep_px,
                             solver=solver, settings=settings, callback=callback,
                             **fusion_options)
    res.rectification = info
    res.timings = {**timings, **res.timings}
    return res


def _timed(fn, *args):
    """``(fn(*args), seconds it took)``."""
    t0 = time.perf_counter()
    return fn(*args), time.perf_counter() - t0


def _as_rgb(image):
    """(H, W, 3) float32 RGB in [0, 1] (grey images, (H, W) or (H, W, 1), replicated;
    RGBA's alpha dropped), as :func:`to_gray` accepts them."""
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    return unit_float(a[:, :, :3])
