"""Learning the plane-parameter MRF's parameters (Make3D §2.10.1).

Multi-conditional learning splits the problem into three independent fits:

* ``theta_r`` — the depth regressor, one per image row band ``r``: a weighted
  L1 regression of log range on the 524 superpixel features. The seed's
  objective is the fractional error ``|x'theta / d - 1|``; we fit log range
  instead, ``|x'theta - log d|``, which equals the fractional error to first
  order, keeps every prediction positive, and is exactly an L1 problem too
  (solved by IRLS, :func:`l1_regression`). Rows share a common
  regressor and each band learns an L1-penalised offset from it, which keeps
  eleven 525-parameter fits stable on small training sets.
* ``phi`` — the confidence ``nu`` of each prediction, a logistic model of the
  probability that the prediction is within a factor 1.25 of the truth.
* ``psi`` — the occlusion/fold variable ``y_ij``, a logistic model on the 14
  boundary features. No hand-labelled boundaries exist here, so the labels come
  from true depth: an edge between superpixels is an occlusion when the depths
  on its two sides jump, and a fold when planes fitted to the two superpixels'
  true 3D points differ in orientation (see :func:`boundary_labels`).
"""

from dataclasses import dataclass, field
import logging

import numpy as np

from make3d.core._arrays import grouped_median
from make3d.errors import InvalidInputError

log = logging.getLogger(__name__)

__all__ = ["N_ROW_BANDS", "TrainingSet", "row_band_weights", "band_predict", "interpolate_bands",
           "standardise", "l1_regression", "fit_l1_bands", "fit_logistic", "sigmoid",
           "fit_planes_to_points", "boundary_labels"]

#: Number of image row bands with their own regressor (seed: 11; "5 to 55 gave
#: very similar results").
N_ROW_BANDS = 11


@dataclass
class TrainingSet:
    """Per-point training data pooled over images.

    Attributes
    ----------
    X : ndarray of shape (N, D), float32
        Features of the superpixel that holds each point.
    row_frac : ndarray of shape (N,)
        Point row divided by image height, in [0, 1).
    log_range : ndarray of shape (N,)
        Natural log of the true range at the point, metres.
    image_id : ndarray of shape (N,), int
        Which training image the point came from.
    E : ndarray of shape (M, 14), float32
        Boundary features of superpixel edges.
    y : ndarray of shape (M,), float
        1 where the edge is neither an occlusion nor a fold (from true depth).
    names : list of str, optional
        Names of the training images, ``names[i]`` for ``image_id == i``;
        empty (the default) when not recorded.
    """

    X: np.ndarray
    row_frac: np.ndarray
    log_range: np.ndarray
    image_id: np.ndarray
    E: np.ndarray
    y: np.ndarray
    names: list = field(default_factory=list)


def row_band_weights(row_frac, n_bands=N_ROW_BANDS):
    """Linear interpolation weights between the two nearest row bands.

    Parameters
    ----------
    row_frac : ndarray of shape (N,)
        Row position divided by image height.
    n_bands : int

    Returns
    -------
    lo : ndarray of shape (N,), int
        Lower band index.
    t : ndarray of shape (N,)
        Weight of band ``lo + 1`` (``1 - t`` goes to ``lo``).
    """
    pos = np.clip(np.asarray(row_frac, dtype=np.float64), 0.0, 1.0) * n_bands - 0.5
    pos = np.clip(pos, 0.0, n_bands - 1.0)
    lo = np.minimum(np.floor(pos).astype(np.int64), n_bands - 2) if n_bands > 1 else \
        np.zeros(pos.shape, np.int64)
    t = pos - lo if n_bands > 1 else np.zeros(pos.shape)
    return lo, t


def band_predict(Z, coef, row_frac):
    """Evaluate a row-band linear model ``z . coef_r`` with bands interpolated.

    Parameters
    ----------
    Z : ndarray of shape (N, D+1)
        Standardised features with a leading column of ones.
    coef : ndarray of shape (R, D+1)
    row_frac : ndarray of shape (N,)

    Returns
    -------
    ndarray of shape (N,), float64
    """
    if coef.shape[0] == 1:
        return Z @ coef[0]
    return interpolate_bands(Z @ coef.T, np.arange(len(Z)), row_frac)


def interpolate_bands(scores, index, row_frac):
    """Row-band interpolation of precomputed band scores.

    Parameters
    ----------
    scores : ndarray of shape (K, R)
        ``z_k . coef_r`` for every item ``k`` (e.g. superpixel) and band ``r``.
    index : ndarray of shape (N,), int
        Item of each query point.
    row_frac : ndarray of shape (N,)
        Row of each query point divided by image height.

    Returns
    -------
    ndarray of shape (N,), float64
    """
    R = scores.shape[1]
    if R == 1:
        return scores[index, 0]
    lo, t = row_band_weights(row_frac, R)
    return (1 - t) * scores[index, lo] + t * scores[index, lo + 1]


def standardise(X, mean=None, scale=None):
    """Z-score features and prepend a column of ones.

    Parameters
    ----------
    X : array_like of shape (N, D)
        Features.
    mean, scale : ndarray of shape (D,), optional
        Statistics to apply (e.g. a model's).  When ``mean`` is None both are
        computed from ``X`` (a feature's scale is its standard deviation, 1
        where that is below 1e-8) and ``scale`` is ignored.

    Returns
    -------
    Z : ndarray of shape (N, D+1), float64
    mean, scale : ndarray of shape (D,)
    """
    X = np.asarray(X, dtype=np.float64)
    if mean is None:
        mean = X.mean(axis=0)
        scale = X.std(axis=0)
        scale[scale < 1e-8] = 1.0
    Z = np.empty((X.shape[0], X.shape[1] + 1))
    Z[:, 0] = 1.0
    np.subtract(X, mean, out=Z[:, 1:])
    Z[:, 1:] /= scale
    return Z, mean, scale


def l1_regression(A, b, w, *, ridge=None, prior=None, tol=1e-5, max_iter=30):
    """Weighted L1 regression ``min_x sum_k w_k |A_k x - b_k|`` for dense, tall ``A``.

    With ``ridge``, a quadratic pull towards ``prior`` is added:
    ``+ sum_j ridge_j (x_j - prior_j)^2`` (the MAP of ``x`` under Laplacian
    residuals and a Gaussian prior; unlike an L1 penalty it shrinks without
    setting coefficients exactly to the prior).

    Iteratively reweighted least squares on the dense normal equations
    (``n`` is a few hundred, so one ``n x n`` Cholesky per iteration is cheap),
    with the smoothing ``eps`` shrinking geometrically; it converges to the L1
    optimum (Schlossmacher 1973). The sparse solvers of :mod:`make3d.core.l1`
    are built for the MRF's sparse systems; on these dense fits IRLS is far faster.

    Parameters
    ----------
    A : ndarray of shape (m, n)
    b : ndarray of shape (m,)
    w : ndarray of shape (m,)
        Non-negative weights.
    ridge : float or ndarray of shape (n,), optional
        Non-negative weights of the quadratic pull (default none).
    prior : ndarray of shape (n,), optional
        Where it pulls to (default 0).
    tol : float, optional
        Stop once an iteration lowers the objective by less than
        this fraction of it (and the smoothing is below 1e-4).
    max_iter : int, optional
        Most reweighting iterations.

    Returns
    -------
    x : ndarray of shape (n,), float64
    """
    from scipy.linalg import cho_factor, cho_solve, LinAlgError
    from make3d.core._blas import one_blas_thread

    # One BLAS thread: on a busy machine multi-threaded OpenBLAS spins (a 525x525
    # Cholesky took 0.6 s with 2 threads against 2.4 ms with 1), and these
    # matrices are too small for threads to pay off.
    with one_blas_thread():
        return _l1_regression(A, b, w, ridge, prior, tol, max_iter, cho_factor, cho_solve,
                              LinAlgError)


def _l1_regression(A, b, w, ridge, prior, tol, max_iter, cho_factor, cho_solve, LinAlgError):
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    n = A.shape[1]
    lam = np.zeros(n) if ridge is None else np.asarray(ridge, dtype=np.float64)
    x_prior = np.zeros(n) if prior is None else np.asarray(prior, dtype=np.float64)
    if lam.ndim == 0:
        lam = np.full(n, float(lam))
    if lam.shape != (n,) or not (np.all(np.isfinite(lam)) and np.all(lam >= 0)) \
            or x_prior.shape != (n,) or not np.all(np.isfinite(x_prior)):
        raise InvalidInputError(f"ridge must be >= 0 and prior finite, each a number or "
                                f"{n} values (one per column)")
    A32 = A.astype(np.float32)
    jitter = 1e-10 * max(1.0, float(np.mean(w)))
    x = x_prior.copy()
    eps = max(1e-3, float(np.median(np.abs(b))) if len(b) else 1.0)
    prev = np.inf
    for _ in range(max_iter):
        r = A @ x - b
        obj = float(np.sum(w * np.abs(r))) + float(lam @ (x - x_prior) ** 2)
        if prev - obj < tol * max(obj, 1e-12) and eps < 1e-4:
            break
        prev = min(prev, obj)
        q = w / np.maximum(np.abs(r), eps)
        # B'B in float32 (numpy hands X.T @ X to BLAS syrk): the Gram matrix is
        # the whole cost, and IRLS only needs its direction, not full precision
        B = A32 * np.sqrt(q, dtype=np.float32)[:, None]
        M = (B.T @ B).astype(np.float64)
        M.flat[::n + 1] += jitter + 2.0 * lam
        rhs = A.T @ (q * b) + 2.0 * lam * x_prior
        try:
            x = cho_solve(cho_factor(M, check_finite=False), rhs, check_finite=False)
        except LinAlgError:
            x = np.linalg.lstsq(M, rhs, rcond=None)[0]
        eps = max(eps * 0.25, 1e-9)
    return x


def fit_l1_bands(Z, target, row_frac, *, n_bands=N_ROW_BANDS, shared_penalty=1e-3,
                 band_penalty=1e-2, weights=None, max_points=20000, max_band_points=5000,
                 rng=None):
    """Row-band weighted L1 regression (seed Eq. for ``theta_r``, in log range).

    Fits a shared regressor ``theta_0`` on all points, then for each band an
    offset ``delta_r`` with an L1 penalty, on the points whose interpolation
    weight for that band is largest.

    Parameters
    ----------
    Z : ndarray of shape (N, D+1)
        Standardised features with a bias column first.
    target : ndarray of shape (N,)
        Natural log of true range.
    row_frac : ndarray of shape (N,)
    n_bands : int
    shared_penalty, band_penalty : float
        L1 penalties per point (scaled by the number of points used), on
        ``theta_0`` (bias excluded) and on ``delta_r``.
    weights : ndarray of shape (N,), optional
        Per-point weights (``nu`` in the seed); default 1.
    max_points, max_band_points : int
        Subsample (without replacement, ``rng``) to at most this many points
        for the shared fit and for each band's fit, to bound time on big
        training sets.
    rng : {numpy.random.Generator, int, None}, optional
        Source of the subsampling (``np.random.default_rng(rng)``); None:
        fresh entropy, so the fit repeats only when no subsampling happens.

    Returns
    -------
    coef : ndarray of shape (n_bands, D+1), float64
    """
    rng = np.random.default_rng(rng)
    N, D1 = Z.shape
    w = np.ones(N) if weights is None else np.asarray(weights, dtype=np.float64)

    def fit(idx, offset, penalty, penalise_bias, cap):
        if len(idx) > cap:
            idx = np.sort(rng.choice(idx, cap, replace=False))
        A = Z[idx]
        b = target[idx] - (A @ offset if offset is not None else 0.0)
        reg = np.eye(D1)
        if not penalise_bias:
            reg = reg[1:]
        lam = penalty * len(idx)
        A_aug = np.vstack([A, reg])
        b_aug = np.concatenate([b, np.zeros(reg.shape[0])])
        w_aug = np.concatenate([w[idx], np.full(reg.shape[0], lam)])
        return l1_regression(A_aug, b_aug, w_aug)

    theta0 = fit(np.arange(N), None, shared_penalty, False, max_points)
    coef = np.tile(theta0, (n_bands, 1))
    if n_bands > 1:
        lo, t = row_band_weights(row_frac, n_bands)
        nearest = np.where(t > 0.5, lo + 1, lo)
        for r in range(n_bands):
            idx = np.flatnonzero(nearest == r)
            if len(idx) < 50:
                continue
            coef[r] = theta0 + fit(idx, theta0, band_penalty, True, max_band_points)
    return coef


def fit_logistic(Z, y, *, l2=1e-2, sample_weight=None, coef0=None, max_points=40000, rng=0):
    """L2-regularised logistic regression by L-BFGS (maximum conditional likelihood).

    Parameters
    ----------
    Z : ndarray of shape (N, D+1)
        Features with a bias column first (the bias is not penalised).
    y : ndarray of shape (N,)
        Targets in [0, 1] (soft labels allowed).
    l2 : float
        Penalty on the non-bias weights, per point.
    sample_weight : ndarray of shape (N,), optional
        Non-negative per-point weights (normalised to sum 1, so only their
        ratios matter); default all equal.
    coef0 : ndarray of shape (D+1,), optional
        Starting coefficients (e.g. a previous fit); default zeros with the
        bias at the log-odds of ``y``'s mean.
    max_points : int
        Fit on a random subsample (``rng``) of at most this many points.
    rng : {numpy.random.Generator, int, None}, optional
        Source of the subsample (``np.random.default_rng(rng)``); the default
        0 makes the fit repeatable.

    Returns
    -------
    coef : ndarray of shape (D+1,), float64

    Raises
    ------
    InvalidInputError
        If ``Z`` and ``y`` have different numbers of rows.
    """
    Z = np.asarray(Z, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if Z.shape[0] != y.shape[0]:
        raise InvalidInputError(f"Z has {Z.shape[0]} rows but y has {y.shape[0]}")
    sw = np.ones(len(y)) if sample_weight is None else np.asarray(sample_weight, np.float64)
    if len(y) > max_points:
        idx = np.sort(np.random.default_rng(rng).choice(len(y), max_points, replace=False))
        Z, y, sw = Z[idx], y[idx], sw[idx]
    sw = sw / sw.sum()
    mask = np.ones(Z.shape[1])
    mask[0] = 0.0

    def f(c):
        s = Z @ c
        # log(1 + exp(s)) - y s, stable
        loss = np.sum(sw * (np.logaddexp(0.0, s) - y * s)) + 0.5 * l2 * np.sum(mask * c * c)
        p = 0.5 * (1.0 + np.tanh(0.5 * s))
        grad = Z.T @ (sw * (p - y)) + l2 * mask * c
        return loss, grad

    c0 = np.zeros(Z.shape[1]) if coef0 is None else coef0
    if coef0 is None and 0 < y.mean() < 1:
        c0[0] = np.log(y.mean() / (1 - y.mean()))
    from scipy import optimize  # here, not at import: `make3d depth` never fits

    res = optimize.minimize(f, c0, jac=True, method="L-BFGS-B",
                            options={"maxiter": 300})
    return res.x


def sigmoid(s):
    """Numerically stable logistic function.

    Parameters
    ----------
    s : array_like
        Scores, any shape.

    Returns
    -------
    ndarray, float64
        ``1 / (1 + exp(-s))``, of the shape of ``s``.
    """
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(s, dtype=np.float64)))


def fit_planes_to_points(labels_of_points, rays, ranges, n_planes):
    """Least-squares plane per superpixel from true 3D points (vectorised).

    Solves ``rays @ alpha_k = 1 / range`` in the least-squares sense for each
    superpixel ``k`` with at least 3 points.

    Parameters
    ----------
    labels_of_points : ndarray of shape (N,), int
    rays : ndarray of shape (N, 3)
        Unit rays.
    ranges : ndarray of shape (N,)
        True range along the rays (finite, > 0).
    n_planes : int

    Returns
    -------
    alpha : ndarray of shape (n_planes, 3)
        NaN rows where a superpixel has fewer than 3 points or is degenerate.
    """
    k = np.asarray(labels_of_points)
    R = np.asarray(rays, dtype=np.float64)
    inv = 1.0 / np.asarray(ranges, dtype=np.float64)
    AtA = np.zeros((n_planes, 3, 3))
    Atb = np.zeros((n_planes, 3))
    outer = R[:, :, None] * R[:, None, :]
    np.add.at(AtA, k, outer)
    np.add.at(Atb, k, R * inv[:, None])
    count = np.bincount(k, minlength=n_planes)
    alpha = np.full((n_planes, 3), np.nan)
    ok = count >= 3
    if ok.any():
        det = np.linalg.det(AtA[ok])
        scale = np.einsum("kii->k", AtA[ok]) ** 3
        good = np.abs(det) > 1e-12 * scale
        sub = np.flatnonzero(ok)[good]
        alpha[sub] = np.linalg.solve(AtA[sub], Atb[sub][..., None])[..., 0]
    return alpha


def boundary_labels(edges, bnd_edge, range_i, range_j, alpha_true, *,
                    occlusion_jump=0.15, fold_deg=30.0):
    """Occlusion/fold labels of superpixel edges from true depth.

    Parameters
    ----------
    edges : ndarray of shape (E, 2), int
    bnd_edge : ndarray of shape (P,), int
        Edge of each boundary pixel pair.
    range_i, range_j : ndarray of shape (P,)
        True range at the two pixels of each pair (NaN unknown).
    alpha_true : ndarray of shape (K, 3)
        Planes fitted to true points (NaN unknown), from
        :func:`fit_planes_to_points`.
    occlusion_jump : float
        Fractional depth jump ``|d_i - d_j| / sqrt(d_i d_j)`` (median over the
        edge's pixel pairs) above which the edge is an occlusion.
    fold_deg : float
        Angle between the two planes' normals above which the edge is a fold.

    Returns
    -------
    y : ndarray of shape (E,), float
        1 = connected and coplanar, 0 = occlusion or fold, NaN = unknown.
    """
    E = len(edges)
    with np.errstate(invalid="ignore", divide="ignore"):
        jump = np.abs(range_i - range_j) / np.sqrt(range_i * range_j)
    ok = np.isfinite(jump)
    med = grouped_median(jump[ok], bnd_edge[ok], E)
    y = np.where(np.isfinite(med), (med <= occlusion_jump).astype(float), np.nan)
    ni = alpha_true[edges[:, 0]]
    nj = alpha_true[edges[:, 1]]
    with np.errstate(invalid="ignore", divide="ignore"):
        cosang = np.abs(np.sum(ni * nj, axis=1)) / (
            np.linalg.norm(ni, axis=1) * np.linalg.norm(nj, axis=1))
    fold = cosang < np.cos(np.radians(fold_deg))
    known = np.isfinite(cosang)
    y = np.where(known & fold & (y == 1), 0.0, y)
    return y
