"""The learned depth model: parameters of the plane MRF (and the point-wise MRF)."""

from dataclasses import dataclass, field

import numpy as np

from make3d.errors import InvalidInputError

#: Defaults of the inference pipeline; a model stores the values it was trained
#: with in ``settings`` and inference uses those.
DEFAULT_SETTINGS = {
    # working copy of the photo: long side <= 640 px (the 1200x900 cap of the
    # original code is allowed with --work-size; 640 is where the speed goal is set)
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
    "min_depth": 0.2,
    "max_depth": 80.0,
}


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
        merged = dict(DEFAULT_SETTINGS)
        merged.update(self.settings or {})
        self.settings = merged

    @property
    def n_features(self):
        """Feature dimension D."""
        return self.feat_mean.shape[0]
