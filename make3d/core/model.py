"""The learned depth model: parameters of the plane MRF (and the point-wise MRF)."""

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from make3d.errors import InvalidInputError

__all__ = ["DEFAULT_SETTINGS", "MIN_WORK_SIDE", "check_settings", "parse_settings",
           "format_setting", "DepthModel", "check_model"]

#: Defaults of the inference pipeline; a model stores the values it was trained
#: with in ``settings`` and inference uses those.
DEFAULT_SETTINGS = {
    # working copy of the photo: at most 640x480 px, where the speed goal is set (the
    # original code's ~1200x900 cap: `make3d train --setting work_long=1200 --setting
    # work_short=900`; see make3d/models/README.md, "Superpixel settings")
    "work_long": 640,
    "work_short": 480,
    # superpixels (Felzenszwalb-Huttenlocher, as the original code)
    "sp_scales": [0.8, 1.6, 5.0],
    "sp_k": 40.0,
    "sp_sigma": 0.5,
    "sp_min_size": 30,
    # MRF
    "points_per_superpixel": 10,
    "boundary_points_per_edge": 6,
    "w_connect": 1.0,     # connectivity, per edge (spread over its point pairs)
    "w_coplanar": 0.5,    # co-planarity, per edge and side
    "w_colinear": 0.5,    # co-linearity, per term, times the line's confidence
    "nu_floor": 0.05,     # smallest data-term confidence
    # the plane MRF's data term targets the geometric mean of the plane model's and the
    # point-wise Gaussian MRF's predicted range, weighted (1 - b) : b; 0 = the plane model
    # alone (the seed's PP-MRF), 1 = the point-wise prediction alone; used when the model
    # has a point-wise MRF (make3d/models/README.md, "The plane MRF with the point-wise
    # prediction")
    "pointwise_blend": 0.5,
    "min_depth": 0.2,
    "max_depth": 80.0,
}


#: Smallest working-copy side a setting may ask for (make3d.io.images.MIN_SIDE: photos
#: smaller than this are refused, and the superpixel and feature stages need the room).
MIN_WORK_SIDE = 16
#: Largest ``sp_sigma`` (pixels of the working copy): the superpixels' Gaussian smoothing
#: (the original 0.5) at 20 px already blurs a 640 px copy to a few blobs, and from about
#: 1e6 OpenCV cannot make the kernel at all.
MAX_SP_SIGMA = 20.0


def check_settings(settings):
    """Check a full set of pipeline settings (a model's, or the defaults with overrides).

    Each known key must hold a value of its default's kind (three positive
    numbers for ``sp_scales``, a whole number >= 1 for the integer ones, a
    finite number >= 0 for the others), and together they must make sense
    (working sides of at least :data:`MIN_WORK_SIDE`, ``work_short <=
    work_long``, ``0 < min_depth < max_depth``, ``pointwise_blend`` in 0..1,
    ``sp_sigma`` at most :data:`MAX_SP_SIGMA`).
    Unknown keys are left alone (settings a later version no longer has).

    Returns
    -------
    dict
        The settings with the defaults filled in and every known value as the
        pipeline uses it: Python ``int`` for the integer settings (a whole
        number stored as ``30.0``, or a numpy integer, becomes ``30``),
        ``float`` for the others, a list of ``float`` for ``sp_scales``.

    Raises
    ------
    InvalidInputError
        Naming the first setting that is wrong.
    """
    merged = {**DEFAULT_SETTINGS, **settings}
    for key, default in DEFAULT_SETTINGS.items():
        v = merged[key]
        if isinstance(default, list):
            ok = (isinstance(v, (list, tuple, np.ndarray)) and np.ndim(v) == 1
                  and len(v) == len(default) and all(_is_number(x) and x > 0 for x in v))
            what = f"{len(default)} positive numbers"
            value = [float(x) for x in v] if ok else None
        elif isinstance(default, int):
            ok = _is_number(v) and float(v) == int(v) and v >= 1
            what = "a whole number >= 1"
            value = int(v) if ok else None
        else:
            ok = _is_number(v) and v >= 0
            what = "a finite number >= 0"
            value = float(v) if ok else None
        if not ok:
            raise InvalidInputError(f"setting {key} must be {what}, got {v!r}")
        merged[key] = value
    for key in ("work_long", "work_short"):
        if merged[key] < MIN_WORK_SIDE:  # the pipeline's smallest working copy
            raise InvalidInputError(f"setting {key} must be at least {MIN_WORK_SIDE} pixels, "
                                    f"got {merged[key]}")
    if merged["work_short"] > merged["work_long"]:
        raise InvalidInputError(f"settings need work_short <= work_long, got "
                                f"{merged['work_short']} and {merged['work_long']}")
    if merged["sp_sigma"] > MAX_SP_SIGMA:
        raise InvalidInputError(f"setting sp_sigma must be at most {MAX_SP_SIGMA:g} pixels, "
                                f"got {merged['sp_sigma']:g}")
    if not 0 <= merged["pointwise_blend"] <= 1:
        raise InvalidInputError(f"setting pointwise_blend must be within 0..1, got "
                                f"{merged['pointwise_blend']:g}")
    lo, hi = merged["min_depth"], merged["max_depth"]
    if not 0 < lo < hi:
        raise InvalidInputError(f"settings need 0 < min_depth < max_depth, got min_depth={lo:g}"
                                f" and max_depth={hi:g}")
    return merged


def _is_number(v):
    """A finite real number (Python or numpy), not a bool."""
    return (isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
            and math.isfinite(v))


def _setting_value(key, text):
    """``text`` as the type of ``DEFAULT_SETTINGS[key]`` (InvalidInputError if it is not)."""
    default = DEFAULT_SETTINGS[key]
    if isinstance(default, list):
        try:
            value = [float(v) for v in text.split(",")]
        except ValueError:
            value = None
        n = len(default)  # the pipeline needs as many (sp_scales: 3 segmentation scales)
        if not value or not all(math.isfinite(v) and v > 0 for v in value) or len(value) != n:
            example = ",".join(f"{v:g}" for v in default)
            raise InvalidInputError(f"setting {key} takes {n} positive numbers separated by "
                                    f"commas, such as {example}, got {text!r}")
        return value
    if isinstance(default, int):
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < 1:
            raise InvalidInputError(f"setting {key} takes a whole number >= 1, got {text!r}")
        return value
    try:
        value = float(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value) or value < 0:
        raise InvalidInputError(f"setting {key} takes a finite number >= 0, got {text!r}")
    return value


def parse_settings(items):
    """Pipeline settings from ``KEY=VALUE`` strings, checked against :data:`DEFAULT_SETTINGS`.

    Parameters
    ----------
    items : iterable of str
        ``KEY=VALUE`` pairs such as ``"sp_k=100"``; a list setting (``sp_scales``) takes
        numbers separated by commas. A key given twice keeps its last value.

    Returns
    -------
    dict
        The overrides only, in the order first given, each of its default's type (int,
        float or list of float).

    Raises
    ------
    InvalidInputError
        For a pair without ``=``, an unknown key, or a value of the wrong type or range.
    """
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key:
            raise InvalidInputError(f"expected KEY=VALUE such as sp_k=100, got {item!r}")
        if key not in DEFAULT_SETTINGS:
            raise InvalidInputError(f"unknown setting {key!r}; known: "
                                    f"{', '.join(sorted(DEFAULT_SETTINGS))}")
        out[key] = _setting_value(key, text)
    check_settings({**DEFAULT_SETTINGS, **out})
    return out


def format_setting(key, value):
    """``KEY=VALUE`` text that :func:`parse_settings` reads back to ``value``."""
    def num(v):  # short where that is exact: 100, not 100.0
        return f"{v:g}" if isinstance(v, float) and float(f"{v:g}") == v else repr(v)

    if isinstance(value, (list, tuple)):
        return f"{key}={','.join(num(v) for v in value)}"
    return f"{key}={num(value)}"


@dataclass
class DepthModel:
    """Parameters of the plane-parameter MRF and, optionally, the point-wise MRF.

    Attributes
    ----------
    feat_mean, feat_scale : ndarray of shape (D,)
        Feature standardisation.
    theta : ndarray of shape (R, D+1)
        Row-band regressors of natural-log range (bias first).
    phi : ndarray of shape (D+1,)
        Logistic model of P(prediction within a factor 1.25 of the truth).
    psi : ndarray of shape (B+1,)
        Logistic model of y_ij = P(no occlusion or fold) on B boundary features.
    settings : dict
        Pipeline settings (see :data:`DEFAULT_SETTINGS`).
    pointwise : dict of ndarray or None
        Arrays of a :class:`make3d.core.pointwise.PointwiseModel`.
    meta : dict
        Training data, method, metrics: JSON-friendly.
    """

    feat_mean: np.ndarray
    feat_scale: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    psi: np.ndarray
    settings: dict = field(default_factory=lambda: dict(DEFAULT_SETTINGS))
    pointwise: dict = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        D = self.feat_mean.shape[0]
        if self.feat_scale.shape != (D,) or self.theta.ndim != 2 or \
                self.theta.shape[1] != D + 1 or self.phi.shape != (D + 1,):
            raise InvalidInputError(
                f"inconsistent model arrays: feat_mean {self.feat_mean.shape}, "
                f"feat_scale {self.feat_scale.shape}, theta {self.theta.shape}, "
                f"phi {self.phi.shape}")
        self.settings = check_settings(dict(self.settings or {}))

    @property
    def n_features(self):
        """Feature dimension D."""
        return self.feat_mean.shape[0]


def check_model(model, caller):
    """Check that ``model`` is a :class:`DepthModel`, before it is used.

    Parameters
    ----------
    model : object
        What the caller was given as its model.
    caller : str
        The function that needs it, for the message (``"estimate_depth"``).

    Returns
    -------
    DepthModel
        ``model``.

    Raises
    ------
    InvalidInputError
        If ``model`` is None or not a :class:`DepthModel`.

    Examples
    --------
    >>> from make3d.core.model import check_model
    >>> check_model(None, "estimate_depth")
    Traceback (most recent call last):
    ...
    make3d.errors.InvalidInputError: estimate_depth needs a depth model, got None; pass make3d.io.models.load_model() (the shipped one) or load_model(path) of a trained one
    """
    if not isinstance(model, DepthModel):
        got = "None" if model is None else f"a {type(model).__name__}"
        raise InvalidInputError(
            f"{caller} needs a depth model, got {got}; pass make3d.io.models.load_model() "
            f"(the shipped one) or load_model(path) of a trained one")
    return model
