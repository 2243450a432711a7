"""Training the depth model from photos with true depth (Make3D §2.10.1).

``collect_scene_data`` turns one photo + truth into per-point and per-edge
training rows; ``train_depth_model`` pools them and fits theta, phi and psi
(:mod:`make3d.core.learning`), and optionally the point-wise MRF.
"""

from dataclasses import dataclass, replace
import logging
import math
import time

import numpy as np

from make3d.core.camera import pixel_rays, z_to_range
from make3d.core.depth import analyse_image
from make3d.core.learning import (N_ROW_BANDS, band_predict, boundary_labels, fit_l1_bands,
                                  fit_logistic, fit_planes_to_points, standardise)
from make3d.core.model import DEFAULT_SETTINGS, DepthModel
from make3d.errors import InvalidInputError

log = logging.getLogger(__name__)

__all__ = ["RELIABLE_FACTOR", "SceneRows", "truth_range", "sample_truth", "collect_scene_data",
           "SHARED_PENALTY_GRID", "BAND_PENALTY_GRID", "parse_penalty", "PenaltySelection",
           "scene_folds", "held_out_predictions", "select_penalties", "train_depth_model",
           "pointwise_training_data", "POINTWISE_RIDGE_GRID", "RidgeSelection",
           "select_pointwise_ridge", "POINTWISE_SMOOTHNESS_GRID", "PointwiseRegularisation",
           "select_pointwise_regularisation"]

#: A prediction within this factor of the truth counts as reliable (for nu).
RELIABLE_FACTOR = 1.25


@dataclass
class SceneRows:
    """Training rows of one photo."""

    name: str
    X: np.ndarray          # (K, D) superpixel features
    pts_sp: np.ndarray     # (N,) superpixel of each point with valid truth
    row_frac: np.ndarray   # (N,)
    log_range: np.ndarray  # (N,)
    E: np.ndarray          # (M, 14) boundary features of labelled edges
    y: np.ndarray          # (M,) 1 = connected/coplanar, 0 = occlusion/fold
    seconds: float


def truth_range(sample, max_range=None):
    """The sample's true depth as range along the ray (float32, NaN unknown).

    Non-positive values, and values beyond ``max_range`` if given, become NaN.
    Where ``sample.meta["sky"]`` (a boolean mask, given by synthetic worlds)
    is set and ``max_range`` is given, the range is ``max_range``: the sky is
    farther than anything, as Make3D's laser reports its 80 m cap there.

    Parameters
    ----------
    sample : object
        With ``name``, ``depth`` ((h, w) metres, or None), ``depth_kind``
        (``"z"`` or ``"range"``), ``intrinsics`` and ``meta`` -- a
        :class:`make3d.io.datasets.DepthSample`.
    max_range : float, optional
        Largest range kept, metres; None keeps every positive value.

    Returns
    -------
    ndarray of shape (h, w), float32
        Range along each pixel's ray, metres; NaN unknown.

    Raises
    ------
    InvalidInputError
        If the sample has no depth, an unknown ``depth_kind``, or (with
        ``max_range``) a sky mask of another shape than its depth.
    """
    if sample.depth is None:
        raise InvalidInputError(f"{sample.name} has no true depth")
    if sample.depth_kind == "range":
        r = np.asarray(sample.depth, dtype=np.float32)
    elif sample.depth_kind == "z":
        r = z_to_range(sample.depth, sample.intrinsics)
    else:
        raise InvalidInputError(f"{sample.name}: unknown depth kind {sample.depth_kind!r}")
    with np.errstate(invalid="ignore"):
        ok = (r > 0) if max_range is None else (r > 0) & (r <= max_range)
    r = np.where(ok, r, np.float32(np.nan))
    sky = (sample.meta or {}).get("sky") if isinstance(sample.meta, dict) else None
    if sky is not None and max_range is not None:
        sky = np.asarray(sky, dtype=bool)
        if sky.shape != r.shape:
            raise InvalidInputError(f"{sample.name}: sky mask {sky.shape} != depth {r.shape}")
        r = np.where(sky, np.float32(max_range), r)
    return r


def sample_truth(truth, rows, cols, work_shape):
    """Nearest truth value at working-copy pixel positions.

    ``truth`` may have any resolution covering the same field of view.

    Parameters
    ----------
    truth : ndarray of shape (th, tw)
        True depth or range, metres, NaN unknown.
    rows, cols : array_like of shape (N,)
        Pixel positions in the working copy (may be fractional).
    work_shape : tuple of int
        ``(h, w)`` of the working copy.

    Returns
    -------
    ndarray of shape (N,)
        The truth cell nearest each position (positions outside the image
        take the border's), of ``truth``'s dtype.
    """
    th, tw = truth.shape
    h, w = work_shape
    tr = np.clip(np.round((np.asarray(rows) + 0.5) * th / h - 0.5).astype(np.int64), 0, th - 1)
    tc = np.clip(np.round((np.asarray(cols) + 0.5) * tw / w - 0.5).astype(np.int64), 0, tw - 1)
    return truth[tr, tc]


def collect_scene_data(sample, settings=None, *, max_range=None, scene=None):
    """Training rows from one photo with true depth.

    Parameters
    ----------
    sample : object
        With ``name``, ``image`` (H, W, 3), ``depth`` (h, w) metres (NaN unknown),
        ``depth_kind`` ("z" or "range") and ``intrinsics`` — a
        :class:`make3d.io.datasets.DepthSample`.
    settings : dict, optional
    max_range : float, optional
        Truth beyond this is treated as unknown (default: the settings' max_depth).
    scene : SceneData, optional
        The photo's :func:`make3d.core.depth.analyse_image`, if already computed.

    Returns
    -------
    SceneRows
    """
    t0 = time.perf_counter()
    s = dict(DEFAULT_SETTINGS)
    s.update(settings or {})
    max_range = s["max_depth"] if max_range is None else max_range
    truth = truth_range(sample, max_range)
    if scene is None:
        scene = analyse_image(sample.image, sample.intrinsics, s)
    h, w = scene.image.shape[:2]
    d = sample_truth(truth, scene.pts_rows, scene.pts_cols, (h, w))
    ok = np.isfinite(d)
    g = scene.graph
    # boundary labels from true depth
    di = sample_truth(truth, g.bnd_pix_i[:, 0], g.bnd_pix_i[:, 1], (h, w))
    dj = sample_truth(truth, g.bnd_pix_j[:, 0], g.bnd_pix_j[:, 1], (h, w))
    rays = pixel_rays(scene.intrinsics, scene.pts_rows[ok], scene.pts_cols[ok])
    alpha = fit_planes_to_points(scene.pts_sp[ok], rays, d[ok], g.n)
    y = boundary_labels(g.edges, g.bnd_edge, di, dj, alpha)
    ky = np.isfinite(y)
    return SceneRows(name=sample.name, X=scene.X, pts_sp=scene.pts_sp[ok],
                     row_frac=scene.pts_rows[ok] / h, log_range=np.log(d[ok]),
                     E=scene.E[ky], y=y[ky], seconds=time.perf_counter() - t0)


def _subsample_points(rows, max_points, rng):
    """Rows with at most ``max_points`` training points each (uniform, seeded)."""
    if max_points is None:
        return rows
    gen = np.random.default_rng(rng)
    out = []
    for r in rows:
        n = len(r.log_range)
        if n <= max_points:
            out.append(r)
            continue
        keep = np.sort(gen.choice(n, max_points, replace=False))
        out.append(replace(r, pts_sp=r.pts_sp[keep], row_frac=r.row_frac[keep],
                           log_range=r.log_range[keep]))
    return out


#: Shared-regressor L1 penalties :func:`select_penalties` tries by default.
SHARED_PENALTY_GRID = (1e-3, 1e-2, 1e-1)
#: Band-offset L1 penalties :func:`select_penalties` tries by default.
BAND_PENALTY_GRID = (1e-2, 1e-1, 1.0)


def parse_penalty(text):
    """A penalty as given on a command line: a number >= 0, or ``"auto"``.

    Parameters
    ----------
    text : str

    Returns
    -------
    float or "auto"

    Raises
    ------
    InvalidInputError
        For anything else.

    Examples
    --------
    >>> from make3d.core.training import parse_penalty
    >>> parse_penalty("1e-2"), parse_penalty("auto")
    (0.01, 'auto')
    """
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (value >= 0 and math.isfinite(value)):
        raise InvalidInputError(f"a penalty must be a finite number >= 0 or 'auto', got "
                                f"{text!r}")
    return value


@dataclass
class PenaltySelection:
    """Result of :func:`select_penalties`.

    Attributes
    ----------
    shared_penalty, band_penalty : float
        The chosen penalties.
    scores : dict
        ``(shared_penalty, band_penalty) -> held-out error`` for every candidate:
        the mean absolute log10 error of the regressor's point predictions on
        the held-out scenes, each held-out image weighing its image weight.
    n_folds : int
        Leave-scene-out folds used.
    """

    shared_penalty: float
    band_penalty: float
    scores: dict
    n_folds: int


def _check_image_weights(rows, image_weights):
    if image_weights is None:
        return np.ones(len(rows))
    image_weights = np.asarray(image_weights, dtype=np.float64)
    if image_weights.shape != (len(rows),) or not (np.isfinite(image_weights).all()
                                                   and (image_weights >= 0).all()):
        raise InvalidInputError(f"image_weights must be {len(rows)} finite weights >= 0, got "
                                f"shape {image_weights.shape}")
    return image_weights


def _pool_points(rows, image_weights):
    """Stack the rows' points: features, row fraction, log range, weights, image index."""
    X = np.vstack([r.X[r.pts_sp] for r in rows])
    row_frac = np.concatenate([r.row_frac for r in rows])
    target = np.concatenate([r.log_range for r in rows])
    # every image weighs the same (or its image weight), however many points it has
    w = np.concatenate([np.full(len(r.log_range), iw / len(r.log_range))
                        for r, iw in zip(rows, image_weights)])
    image = np.repeat(np.arange(len(rows)), [len(r.log_range) for r in rows])
    return X, row_frac, target, w, image


def scene_folds(groups, n_folds):
    """Leave-scene-out fold of each item: round robin over the sorted scene names.

    Parameters
    ----------
    groups : sequence of str
        Scene of each item (photos of one scene always share a fold).
    n_folds : int

    Returns
    -------
    ndarray of shape (len(groups),), int

    Examples
    --------
    >>> from make3d.core.training import scene_folds
    >>> scene_folds(["b", "a", "c", "a"], 2).tolist()
    [1, 0, 0, 0]
    """
    names = sorted(set(groups))
    fold_of = {g: k % n_folds for k, g in enumerate(names)}
    return np.array([fold_of[g] for g in groups], dtype=np.int64)


def _scene_folds(groups, n_folds):
    """:func:`scene_folds` with the fold count clamped to 2..scenes; and that count."""
    n_folds = int(min(max(n_folds, 2), len(set(groups))))
    return scene_folds(groups, n_folds), n_folds


def _cv_splits(groups, n_folds, rng):
    """Leave-scene-out folds as ``[(train indices, test indices, seed), ...]``.

    One seed per fold from ``rng``, so every candidate of a fold sees the same draws.
    """
    fold, n_folds = _scene_folds(groups, n_folds)
    seeds = np.random.default_rng(rng).integers(2**32, size=n_folds)
    return [(np.flatnonzero(fold != f), np.flatnonzero(fold == f), int(seeds[f]))
            for f in range(n_folds)]


def held_out_predictions(X, row_frac, target, weights, point_fold, *, n_bands=N_ROW_BANDS,
                         shared_penalty=1e-3, band_penalty=1e-2, rng=0):
    """Cross-fitted theta predictions: each fold's points predicted by a fit on the others.

    Parameters
    ----------
    X : ndarray of shape (N, D)
        Raw features of each point.
    row_frac, target, weights : ndarray of shape (N,)
        As for :func:`make3d.core.learning.fit_l1_bands`.
    point_fold : ndarray of shape (N,), int
        Fold of each point (by scene, so that no scene is on both sides).
    n_bands : int
    shared_penalty, band_penalty : float
    rng : int or Generator

    Returns
    -------
    ndarray of shape (N,), float64
        Predicted log range of every point by the model that did not see its fold.
    """
    gen = np.random.default_rng(rng)
    pred = np.empty(len(target))
    for f in np.unique(point_fold):
        tr = point_fold != f
        Z, mean, scale = standardise(X[tr])
        theta = fit_l1_bands(Z, target[tr], row_frac[tr], n_bands=n_bands,
                             shared_penalty=shared_penalty, band_penalty=band_penalty,
                             weights=weights[tr] * (tr.sum() / weights[tr].sum()), rng=gen)
        pred[~tr] = band_predict(standardise(X[~tr], mean, scale)[0], theta, row_frac[~tr])
    return pred


def select_penalties(rows, groups, *, shared_grid=SHARED_PENALTY_GRID,
                     band_grid=BAND_PENALTY_GRID, n_folds=4, n_bands=N_ROW_BANDS,
                     max_points=None, image_weights=None, rng=0):
    """Choose theta's L1 penalties by leave-scene-out cross-validation.

    The training rows are split into ``n_folds`` folds by scene (round robin
    over the sorted scene names, as ``bench/depth_ablation.py``); for every pair
    of candidate penalties, the row-band regressor of
    :func:`make3d.core.learning.fit_l1_bands` is fitted on the other folds
    (features standardised on them) and scored on the held-out fold's points.
    The pair with the least held-out error wins; ties go to the larger
    penalties (the simpler model).

    Parameters
    ----------
    rows : list of SceneRows
        From :func:`collect_scene_data`.
    groups : sequence of str
        Scene of each row; rows of one scene are never split between the
        fitting and the scoring part of a fold.
    shared_grid, band_grid : sequence of float
        Candidate ``shared_penalty`` and ``band_penalty`` values; every pair is
        tried.
    n_folds : int
        Folds (at most the number of scenes; at least 2 scenes are needed).
    n_bands : int
    max_points : int, optional
        Points per image, as :func:`train_depth_model`.
    image_weights : sequence of float, optional
        As :func:`train_depth_model`; also the weight of each held-out image in
        the score.
    rng : int or Generator
        Seeds the point subsampling, as :func:`train_depth_model`.

    Returns
    -------
    PenaltySelection

    Raises
    ------
    InvalidInputError
        If ``groups`` does not match ``rows``, fewer than 2 scenes have
        training points, or a grid is empty.

    Notes
    -----
    The score is the regressor's own loss (absolute error of log range, per
    image), not the error after the MRF: it needs no MAP solve, so the whole
    grid costs about ``n_folds * len(shared_grid) * len(band_grid)`` fits of
    theta.
    """
    groups = list(groups)
    if len(groups) != len(rows):
        raise InvalidInputError(f"groups has {len(groups)} entries for {len(rows)} rows")
    shared_grid = [float(v) for v in shared_grid]
    band_grid = [float(v) for v in band_grid]
    if not shared_grid or not band_grid:
        raise InvalidInputError("select_penalties needs at least one candidate of each penalty")
    image_weights = _check_image_weights(rows, image_weights)
    keep = [i for i, r in enumerate(rows) if len(r.log_range)]
    rows = _subsample_points([rows[i] for i in keep], max_points, rng)
    image_weights = image_weights[keep]
    groups = [groups[i] for i in keep]
    if len(set(groups)) < 2:
        raise InvalidInputError(f"choosing penalties by cross-validation needs at least 2 "
                                f"scenes with true depth, got {len(set(groups))}; give the "
                                f"penalties instead")
    img_fold, n_folds = _scene_folds(groups, n_folds)
    X, row_frac, target, w, image = _pool_points(rows, image_weights)
    pt_fold = img_fold[image]
    err_sum = {(a, b): 0.0 for a in shared_grid for b in band_grid}
    # one seed per fold, the same for every candidate: candidates are compared on the
    # same subsampled points (common random numbers), not on different draws
    fold_seeds = np.random.default_rng(rng).integers(2**32, size=n_folds)
    for f in range(n_folds):
        tr = pt_fold != f
        te = ~tr
        Z, mean, scale = standardise(X[tr])
        wt = w[tr] * (tr.sum() / w[tr].sum())
        Zt, _, _ = standardise(X[te], mean, scale)
        te_img = image[te]
        for key in err_sum:
            theta = fit_l1_bands(Z, target[tr], row_frac[tr], n_bands=n_bands,
                                 shared_penalty=key[0], band_penalty=key[1], weights=wt,
                                 rng=int(fold_seeds[f]))
            abs_err = np.abs(band_predict(Zt, theta, row_frac[te]) - target[te])
            # mean error of each held-out image, weighted by its image weight
            per_img = (np.bincount(te_img, abs_err, len(rows))
                       / np.maximum(np.bincount(te_img, minlength=len(rows)), 1))
            err_sum[key] += float(np.sum(per_img * image_weights * (img_fold == f)))
    total = float(image_weights.sum()) * np.log(10)
    scores = {k: v / total for k, v in err_sum.items()}
    # least error; ties (within 1e-12) go to the larger penalties
    best = min(scores, key=lambda k: (round(scores[k], 12), -k[0], -k[1]))
    log.info("penalties by %d-fold leave-scene-out CV: %s", n_folds,
             {f"{a:g}/{b:g}": round(v, 4) for (a, b), v in scores.items()})
    return PenaltySelection(shared_penalty=best[0], band_penalty=best[1], scores=scores,
                            n_folds=n_folds)


def train_depth_model(rows, *, settings=None, n_bands=N_ROW_BANDS, shared_penalty=1e-3,
                      band_penalty=1e-2, rng=0, meta=None, max_points=None, image_weights=None,
                      groups=None, penalty_folds=4, nu_from="train"):
    """Fit theta_r, phi and psi on pooled training rows.

    Parameters
    ----------
    rows : list of SceneRows
        From :func:`collect_scene_data`.
    settings : dict, optional
        Stored in the model (the pipeline settings the rows were made with).
    n_bands : int
        Row bands of theta (seed: 11).
    shared_penalty, band_penalty : float or "auto"
        L1 penalties of :func:`make3d.core.learning.fit_l1_bands`.  ``"auto"``
        chooses it (from :data:`SHARED_PENALTY_GRID` or
        :data:`BAND_PENALTY_GRID`; the other penalty fixed, or both grids if
        both are ``"auto"``) by :func:`select_penalties` on these rows,
        leave-scene-out over ``groups``; the choice and its scores go into the
        model's ``meta["fit"]["penalty_selection"]``.
    rng : int or Generator
    meta : dict, optional
        Extra metadata (training data names, command).
    max_points : int, optional
        Use at most this many points of each image (drawn uniformly with
        ``rng``).  Memory grows as points x 524 features: about 4 kB a point,
        so a few hundred photos need a cap (``make3d train`` uses 4000).
    image_weights : sequence of float, optional
        Weight of each row's image in the fit (default: all 1; each image
        weighs the same however many points it has).  ``make3d train
        --balance`` gives each dataset the same total weight.
    groups : sequence of str, optional
        Scene of each row; needed when a penalty is ``"auto"``.
    penalty_folds : int
        Cross-validation folds of an ``"auto"`` penalty (and of ``nu_from="held-out"``).
    nu_from : {"train", "held-out"}
        Residuals the confidence ``nu`` (phi) learns from: theta's own fit on
        the training points (the seed's way), or cross-fitted predictions
        (:func:`held_out_predictions`, folds by ``groups``), so that ``nu``
        says how reliable a prediction is on a scene theta has not seen.

    Returns
    -------
    DepthModel

    Raises
    ------
    InvalidInputError
        If ``image_weights`` or ``groups`` does not have one entry per row
        (weights finite and >= 0), ``nu_from`` is unknown, a penalty is
        neither a finite number >= 0 nor ``"auto"``, ``groups`` is missing
        for an ``"auto"`` penalty or ``nu_from="held-out"`` (which also need
        at least 2 scenes with true depth), or no row has a point with true
        depth.
    """
    image_weights = _check_image_weights(rows, image_weights)
    if groups is not None and len(groups) != len(rows):
        raise InvalidInputError(f"groups has {len(groups)} entries for {len(rows)} rows")
    if nu_from not in ("train", "held-out"):
        raise InvalidInputError(f"nu_from must be 'train' or 'held-out', got {nu_from!r}")
    if nu_from == "held-out" and groups is None:
        raise InvalidInputError("nu_from='held-out' needs the scene of each row (groups)")
    for name, value in (("shared_penalty", shared_penalty), ("band_penalty", band_penalty)):
        if not isinstance(value, str) and not (value >= 0 and math.isfinite(value)):
            raise InvalidInputError(f"{name} must be a finite number >= 0 or 'auto', got "
                                    f"{value!r}")
    selection = None
    if isinstance(shared_penalty, str) or isinstance(band_penalty, str):
        for name, value in (("shared_penalty", shared_penalty), ("band_penalty", band_penalty)):
            if isinstance(value, str) and value != "auto":
                raise InvalidInputError(f"{name} must be a number or 'auto', got {value!r}")
        if groups is None:
            raise InvalidInputError("an 'auto' penalty needs the scene of each row (groups)")
        selection = select_penalties(
            rows, groups, n_folds=penalty_folds, n_bands=n_bands, max_points=max_points,
            image_weights=image_weights, rng=rng,
            shared_grid=SHARED_PENALTY_GRID if shared_penalty == "auto" else [shared_penalty],
            band_grid=BAND_PENALTY_GRID if band_penalty == "auto" else [band_penalty])
        shared_penalty, band_penalty = selection.shared_penalty, selection.band_penalty
    keep = [i for i, r in enumerate(rows) if len(r.log_range)]
    rows = _subsample_points([rows[i] for i in keep], max_points, rng)
    image_weights = image_weights[keep]
    if not rows:
        raise InvalidInputError("no training point has true depth; check the dataset")
    X, row_frac, target, w, image = _pool_points(rows, image_weights)
    w *= len(target) / w.sum()
    Z, mean, scale = standardise(X)
    theta = fit_l1_bands(Z, target, row_frac, n_bands=n_bands, shared_penalty=shared_penalty,
                         band_penalty=band_penalty, weights=w, rng=rng)
    pred = band_predict(Z, theta, row_frac)
    nu_pred = pred
    if nu_from == "held-out":
        img_fold, nu_folds = _scene_folds([groups[i] for i in keep], penalty_folds)
        if nu_folds < 2 or len(set(groups[i] for i in keep)) < 2:
            raise InvalidInputError("nu_from='held-out' needs at least 2 scenes with true depth")
        nu_pred = held_out_predictions(X, row_frac, target, w, img_fold[image], n_bands=n_bands,
                                       shared_penalty=shared_penalty,
                                       band_penalty=band_penalty, rng=rng)
    reliable = (np.abs(nu_pred - target) < np.log(RELIABLE_FACTOR)).astype(float)
    phi = fit_logistic(Z, reliable, l2=1e-1, sample_weight=w)
    E = np.vstack([r.E for r in rows]) if any(len(r.E) for r in rows) else np.zeros((0, 14))
    y = np.concatenate([r.y for r in rows]) if len(E) else np.zeros(0)
    if len(y) and 0 < y.mean() < 1:
        psi = fit_logistic(np.hstack([np.ones((len(E), 1)), E]), y, l2=1e-2)
    else:
        psi = np.zeros(E.shape[1] + 1)
        psi[0] = 2.0
    fit = {
        "train_points": int(len(target)),
        "max_points_per_image": max_points,
        "train_images": len(rows),
        "train_log10_mae": float(np.mean(np.abs(pred - target)) / np.log(10)),
        "train_reliable_fraction": float(reliable.mean()),
        "train_edges": int(len(y)),
        "train_edge_connected_fraction": float(y.mean()) if len(y) else None,
        "shared_penalty": float(shared_penalty),
        "band_penalty": float(band_penalty),
    }
    if selection is not None:
        fit["penalty_selection"] = {
            "method": f"{selection.n_folds}-fold leave-scene-out CV of theta's held-out mean "
                      "|log10| error (make3d.core.training.select_penalties)",
            "scores": {f"{a:g}/{b:g}": round(v, 5) for (a, b), v in selection.scores.items()}}
    m = dict(meta or {})
    m.setdefault("method", {
        "theta": "row-band weighted L1 regression of log range (shared + L1-penalised "
                 f"band offsets, {n_bands} bands, penalties {shared_penalty}/{band_penalty})",
        "phi": f"logistic: P(|log d_hat - log d| < log {RELIABLE_FACTOR})"
               + (", d_hat cross-fitted by scene" if nu_from == "held-out" else ""),
        "psi": "logistic on 14 boundary features; labels from true depth "
               "(occlusion: median fractional jump > 0.15; fold: plane normals > 30 deg)",
    })
    m["fit"] = fit
    return DepthModel(feat_mean=mean, feat_scale=scale, theta=theta, phi=phi, psi=psi,
                      settings=dict(settings or DEFAULT_SETTINGS), meta=m)


def pointwise_training_data(sample, settings=None):
    """Point-wise MRF training data of one photo: patch features and patch log range.

    Parameters
    ----------
    sample : object
        As for :func:`collect_scene_data`.
    settings : dict, optional

    Returns
    -------
    features : make3d.core.pointwise.PointFeatures
    log_range : ndarray of shape (R, C), float32
        Natural log of the true range per patch, NaN where unknown.
    """
    from make3d.core.filters import filter_bank
    from make3d.core.imageops import working_copy
    from make3d.core.pointwise import patch_log_depth, pointwise_features

    s = dict(DEFAULT_SETTINGS)
    s.update(settings or {})
    work, _ = working_copy(sample.image, sample.intrinsics, s["work_long"], s["work_short"])
    feats = pointwise_features(filter_bank(work))
    truth = truth_range(sample, s["max_depth"])
    return feats, patch_log_depth(truth, feats.grid_shape)


#: Ridge strengths of the point-wise data term that :func:`select_pointwise_ridge` tries.
POINTWISE_RIDGE_GRID = (10.0, 100.0, 1000.0, 1e4, 1e5)


@dataclass
class RidgeSelection:
    """Result of :func:`select_pointwise_ridge`.

    Attributes
    ----------
    ridge : dict
        ``kind -> chosen ridge`` (``"gaussian"``, ``"laplacian"``), for
        :func:`make3d.core.pointwise.fit_pointwise`.
    scores : dict
        ``kind -> {ridge: held-out error}``: mean absolute log10 error of the
        data term's prediction on the held-out images' known patches, each
        image weighing the same.
    n_folds : int
    """

    ridge: dict
    scores: dict
    n_folds: int


def select_pointwise_ridge(features_list, log_depth_list, groups, *,
                           grid=None, kinds=("gaussian", "laplacian"),
                           n_folds=4, rng=0, callback=None, **fit_options):
    """Choose the point-wise MRF's ridge by leave-scene-out cross-validation.

    As :func:`select_penalties` for theta of the plane model: the images are
    split into ``n_folds`` folds by scene (:func:`scene_folds`), each
    candidate's data term is fitted on the other folds and scored on the
    held-out fold
    (:func:`make3d.core.pointwise.held_out_data_term_errors`).  The least
    error wins; ties go to the larger ridge (the simpler model).

    Parameters
    ----------
    features_list, log_depth_list : list
        As for :func:`make3d.core.pointwise.fit_pointwise`.
    groups : sequence of str
        Scene of each image.
    grid : sequence of float, optional
        Candidate ridges (default :data:`POINTWISE_RIDGE_GRID`).
    kinds : sequence of {"gaussian", "laplacian"}
    n_folds : int
        Folds (clamped to the number of scenes; at least 2 scenes are needed).
    rng : int
        Seeds each fold's sampling, the same for every candidate.
    callback : callable, optional
        Called as ``callback(done, total)`` after each (kind, fold) fit, for
        a progress bar.
    **fit_options
        ``n_rows``, ``n_iter``, ``max_samples`` of ``fit_pointwise``.

    Returns
    -------
    RidgeSelection

    Raises
    ------
    InvalidInputError
        If ``groups`` does not match, fewer than 2 scenes are given, or the
        grid is empty.

    Notes
    -----
    The score is the data term's own loss, not the error after the MRF's MAP
    (which would need the smoothness fits and a MAP solve per image and
    candidate); ``bench/depth_ablation.py --pointwise-ridge auto`` measures
    the MAP that results, choosing on each outer fold's training scenes.
    """
    from make3d.core.pointwise import held_out_data_term_errors

    groups = list(groups)
    if len(groups) != len(features_list) or len(groups) != len(log_depth_list):
        raise InvalidInputError(f"groups has {len(groups)} entries for {len(features_list)} "
                                f"images")
    grid = [float(v) for v in (POINTWISE_RIDGE_GRID if grid is None else grid)]
    if not grid:
        raise InvalidInputError("select_pointwise_ridge needs at least one candidate ridge")
    if len(set(groups)) < 2:
        raise InvalidInputError(f"choosing the ridge by cross-validation needs at least 2 "
                                f"scenes, got {len(set(groups))}; give the ridge instead")
    splits = _cv_splits(groups, n_folds, rng)
    n_folds = len(splits)
    scores = {}
    done = 0
    for kind in kinds:
        err = np.full((len(grid), len(groups)), np.nan)
        for tr, te, seed in splits:
            err[:, te] = held_out_data_term_errors(
                [features_list[i] for i in tr], [log_depth_list[i] for i in tr],
                [features_list[i] for i in te], [log_depth_list[i] for i in te], grid,
                kind=kind, rng=seed, **fit_options)
            done += 1
            if callback is not None:
                callback(done, len(kinds) * n_folds)
        scores[kind] = {r: float(np.nanmean(e) / np.log(10)) for r, e in zip(grid, err)}
    ridge = {k: min(sc, key=lambda r: (round(sc[r], 12), -r)) for k, sc in scores.items()}
    log.info("point-wise ridge by %d-fold leave-scene-out CV: %s", n_folds,
             {k: {f"{r:g}": round(v, 4) for r, v in sc.items()} for k, sc in scores.items()})
    return RidgeSelection(ridge=ridge, scores=scores, n_folds=n_folds)


#: Factors on the point-wise MRFs' pairwise weights that
#: :func:`select_pointwise_regularisation` tries (powers of 2 around 1).
POINTWISE_SMOOTHNESS_GRID = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)


@dataclass
class PointwiseRegularisation:
    """Result of :func:`select_pointwise_regularisation`.

    Attributes
    ----------
    ridge, smoothness : dict
        ``kind -> value`` for :func:`make3d.core.pointwise.fit_pointwise`.
    ridge_scores : dict
        ``kind -> {ridge: held-out error of the data term}`` for the kinds
        whose ridge was chosen by the data term alone (mean absolute log10
        error on the held-out images' known patches).
    map_scores : dict
        ``kind -> {ridge: {smoothness: held-out error of the MAP}}`` for the
        kinds whose smoothness was chosen (same units).
    methods : dict
        ``kind -> how its ridge and smoothness were chosen`` (for metadata).
    n_folds : int
    """

    ridge: dict
    smoothness: dict
    ridge_scores: dict
    map_scores: dict
    methods: dict
    n_folds: int


def select_pointwise_regularisation(features_list, log_depth_list, groups, *, ridge="auto",
                                    smoothness="auto", ridge_grid=None, smoothness_grid=None,
                                    joint=("gaussian", "laplacian"),
                                    kinds=("gaussian", "laplacian"),
                                    n_folds=4, rng=0, callback=None, **fit_options):
    """Choose the point-wise MRFs' ridge and smoothness by leave-scene-out CV.

    The smoothness is a factor on every pairwise weight: the data term's
    scales are fitted on training residuals, as if neighbouring patches'
    errors were independent, which they are not, so the MRF as fitted can
    smooth too little (the Gaussian on the 24 real photos, leave-scene-out:
    log10 0.1104 at ridge 1e4 and factor 1, 0.1031 at 16).  It is chosen by
    the held-out error of the MAP itself
    (:func:`make3d.core.pointwise.held_out_map_errors`).

    * ``ridge="auto"``, ``smoothness="auto"``: the kinds in ``joint`` choose
      both together over ``ridge_grid`` x ``smoothness_grid`` (a strong ridge
      and a strong smoothness do partly the same work); the others choose the
      ridge by the data term's held-out error (:func:`select_pointwise_ridge`)
      and then the smoothness at that ridge.  Both kinds are joint by
      default: what is used is the MAP, and the Laplacian's scale fits are
      least squares as the Gaussian's are, so its joint grid of 5 ridges x 10
      factors costs about 100 s per fold on the 24 real photos (18 training and
      6 test photos; the Gaussian's 44 s), its IRLS theta fits and L1 MAP
      solves.
    * ``ridge="auto"``, fixed smoothness: the ridge by the data term.
    * fixed ridge, ``smoothness="auto"``: the smoothness at that ridge.
    * both fixed: returned as given (no fits).

    The least error wins; ties go to the larger ridge, then to the
    smoothness nearest 1.

    Parameters
    ----------
    features_list, log_depth_list : list
        As for :func:`make3d.core.pointwise.fit_pointwise`.
    groups : sequence of str
        Scene of each image.
    ridge, smoothness : "auto", float or dict
        ``"auto"``, one number, or one per kind.
    ridge_grid : sequence of float, optional
        Candidate ridges (default :data:`POINTWISE_RIDGE_GRID`).
    smoothness_grid : sequence of float, optional
        Candidate factors (default :data:`POINTWISE_SMOOTHNESS_GRID`).
    joint : sequence of str
        Kinds whose ridge and smoothness are chosen together.
    kinds : sequence of {"gaussian", "laplacian"}
    n_folds : int
        Folds (clamped to the number of scenes; at least 2 scenes are needed
        for anything "auto").
    rng : int
        Seeds each fold's sampling, the same for every candidate.
    callback : callable, optional
        ``callback(done, total)`` after each (kind, fold) fit, for a progress bar.
    **fit_options
        ``n_rows``, ``n_iter``, ``max_samples`` of ``fit_pointwise``.

    Returns
    -------
    PointwiseRegularisation

    Raises
    ------
    InvalidInputError
        If a value is out of range, ``groups`` does not match, a grid is
        empty, or fewer than 2 scenes are given for a choice.
    """
    from make3d.core.pointwise import _ridges, held_out_map_errors

    kinds = tuple(kinds)
    groups = list(groups)
    auto_r, auto_s = _is_auto(ridge), _is_auto(smoothness)
    fixed_r = None if auto_r else _ridges(ridge, kinds)
    fixed_s = None if auto_s else _ridges(smoothness, kinds, "smoothness")
    r_grid = [float(v) for v in (POINTWISE_RIDGE_GRID if ridge_grid is None else ridge_grid)]
    s_grid = [float(v) for v in (POINTWISE_SMOOTHNESS_GRID if smoothness_grid is None
                                 else smoothness_grid)]
    if not r_grid or not s_grid:
        raise InvalidInputError("the ridge and smoothness grids need at least one value each")
    for name, values in (("ridge", r_grid), ("smoothness", s_grid)):
        for v in values:                                          # each >= 0 and finite
            _ridges(v, kinds[:1] or ("gaussian",), name)
    joint_kinds = [k for k in kinds if auto_r and auto_s and k in joint]
    by_data = [k for k in kinds if auto_r and k not in joint_kinds]
    by_map = [k for k in kinds if auto_s]
    methods = {}
    out = PointwiseRegularisation(ridge=dict(fixed_r or {}), smoothness=dict(fixed_s or {}),
                                  ridge_scores={}, map_scores={}, methods=methods,
                                  n_folds=int(n_folds))
    if not by_data and not by_map:
        methods.update(dict.fromkeys(kinds, "given"))
        return out
    if len(groups) != len(features_list) or len(groups) != len(log_depth_list):
        raise InvalidInputError(f"groups has {len(groups)} entries for {len(features_list)} "
                                f"images")
    if len(set(groups)) < 2:
        raise InvalidInputError(f"choosing the point-wise ridge or smoothness by "
                                f"cross-validation needs at least 2 scenes, got "
                                f"{len(set(groups))}; give them instead")
    splits = _cv_splits(groups, n_folds, rng)
    out.n_folds = len(splits)
    total = (len(by_data) + len(by_map)) * len(splits)
    progress = [0]

    def step(*_):
        progress[0] += 1
        if callback is not None:
            callback(progress[0], total)

    if by_data:
        sel = select_pointwise_ridge(features_list, log_depth_list, groups, grid=r_grid,
                                     kinds=by_data, n_folds=n_folds, rng=rng, callback=step,
                                     **fit_options)
        out.ridge.update(sel.ridge)
        out.ridge_scores.update(sel.scores)
    for kind in by_map:
        cands = r_grid if kind in joint_kinds else [out.ridge[kind]]
        err = np.full((len(cands), len(s_grid), len(groups)), np.nan)
        for tr, te, seed in splits:
            err[:, :, te] = held_out_map_errors(
                [features_list[i] for i in tr], [log_depth_list[i] for i in tr],
                [features_list[i] for i in te], [log_depth_list[i] for i in te], cands, s_grid,
                kind=kind, rng=seed, **fit_options)
            step()
        score = np.nanmean(err, axis=2) / np.log(10)
        out.map_scores[kind] = {r: {s: float(score[i, j]) for j, s in enumerate(s_grid)}
                                for i, r in enumerate(cands)}
        best = min(((i, j) for i in range(len(cands)) for j in range(len(s_grid))),
                   key=lambda ij: (round(float(score[ij]), 12), -cands[ij[0]],
                                   abs(math.log(s_grid[ij[1]])) if s_grid[ij[1]] > 0
                                   else math.inf))
        out.ridge[kind], out.smoothness[kind] = cands[best[0]], s_grid[best[1]]
    for k in kinds:
        how_r = ("jointly with the smoothness, by the MAP's held-out error" if k in joint_kinds
                 else "by the data term's held-out error" if k in by_data else "given")
        how_s = ("jointly with the ridge" if k in joint_kinds
                 else "by the MAP's held-out error at that ridge" if k in by_map else "given")
        methods[k] = f"ridge {how_r}; smoothness {how_s}"
    log.info("point-wise regularisation by %d-fold leave-scene-out CV: ridge %s, smoothness %s",
             n_folds, out.ridge, out.smoothness)
    return out


def _is_auto(value):
    return isinstance(value, str) and value == "auto"
