"""Single-image depth: the Make3D pipeline from a photo to per-pixel metric depth.

``estimate_depth`` runs, on a working copy of the photo:

1. the 17-filter bank (:mod:`make3d.core.filters`);
2. superpixels at 3 scales and 14 boundary segmentations
   (:mod:`make3d.core.superpixels`);
3. 524-d superpixel features and 14-d boundary features
   (:mod:`make3d.core.features`), and long straight lines (:mod:`make3d.core.lines`);
4. the learned model (:class:`make3d.core.model.DepthModel`): predicted range
   ``d_hat`` per point, its confidence ``nu``, and ``y_ij`` per edge;
5. MAP inference in the plane-parameter MRF (:mod:`make3d.core.mrf_plane`):
   one sparse L1 problem over the planes ``alpha`` (K x 3);
6. per-pixel z-depth from the planes (:func:`make3d.core.camera.depth_from_planes`).

``method="point-gaussian"`` and ``"point-laplacian"`` run the point-wise MRF of
§2.4-2.6 instead (:mod:`make3d.core.pointwise`).
"""

import contextlib
from dataclasses import dataclass, field
import logging
import os
import time

import cv2
import numpy as np

from make3d.core._checks import unit_float, warn_if_8bit_in_16
from make3d.core.camera import CameraIntrinsics, depth_from_planes, pixel_rays
from make3d.core.imageops import working_copy
from make3d.core.learning import interpolate_bands, sigmoid, standardise
from make3d.core.model import DEFAULT_SETTINGS, check_model
from make3d.errors import InvalidInputError, ModelError

log = logging.getLogger(__name__)

__all__ = ["METHODS", "TERMS", "SceneData", "DepthResult", "check_intrinsics",
           "analysis_threads", "analyse_image", "build_plane_mrf", "uses_pointwise_blend",
           "check_method", "estimate_depth", "solve_scene", "upsample_labels", "planes_to_depth"]

#: Depth methods, for the CLI's choice.
METHODS = ("plane", "point-gaussian", "point-laplacian")
#: MRF terms of the plane model; the ablation switches them off one by one.
TERMS = ("connect", "coplanar", "colinear")

@dataclass
class SceneData:
    """What the pipeline computes from the photo alone (no model).

    Attributes
    ----------
    image : ndarray of shape (h, w, 3), float32
        The working copy.
    intrinsics : CameraIntrinsics
        Of the working copy.
    segmentations : list of ndarray (h, w) int32
        Fine, medium, coarse superpixels.
    graph : make3d.core.superpixels.SuperpixelGraph
        Of the fine superpixels.
    X : ndarray of shape (K, 524), float32
        Superpixel features.
    E : ndarray of shape (M, 14), float32
        Boundary features of the graph's edges.
    pts_sp, pts_rows, pts_cols : ndarray of shape (N,)
        Data-term sample points.
    centre : ndarray of shape (K,), int
        Index into the points of each superpixel's centre point.
    colinear : tuple of ndarray
        ``(i, j, rows, cols, weight)`` co-linearity terms.
    timings : dict
        Seconds per stage.
    pointwise : make3d.core.pointwise.PointFeatures or None
        Patch features of the point-wise MRF (``analyse_image(pointwise_grid=...)``),
        for the plane MRF's blended data term (:func:`build_plane_mrf`).
    """

    image: np.ndarray
    intrinsics: CameraIntrinsics
    segmentations: list
    graph: object
    X: np.ndarray
    E: np.ndarray
    pts_sp: np.ndarray
    pts_rows: np.ndarray
    pts_cols: np.ndarray
    centre: np.ndarray
    colinear: tuple
    timings: dict = field(default_factory=dict)
    pointwise: object = None

    @property
    def labels(self):
        """Fine superpixel labels (h, w) int32."""
        return self.segmentations[0]

    @property
    def n_superpixels(self):
        return int(self.graph.n)

@dataclass
class DepthResult:
    """Depth of one photo.

    Attributes
    ----------
    depth : ndarray of shape (H, W), float32
        z-depth in metres at the photo's resolution; NaN = unknown.
    intrinsics : CameraIntrinsics
        Of the photo.
    labels : ndarray of shape (h, w), int32
        Superpixels of the working copy (plane method), else None.
    alpha : ndarray of shape (K, 3), float64
        Plane parameters in the camera frame (range = 1 / (ray . alpha)).
    work_intrinsics : CameraIntrinsics
        Of the working copy that ``labels`` index.
    edges : ndarray of shape (M, 2) and y : ndarray of shape (M,)
        Superpixel adjacency and the model's P(no occlusion/fold).
    method, solver : str
    objective : float
        MAP objective of the plane MRF (NaN for the point-wise models).
    timings : dict
        Seconds per stage.
    pointwise_blend : float
        The weight the point-wise Gaussian MRF had in the plane MRF's data
        term (:func:`build_plane_mrf`): the model's ``pointwise_blend``, or 0
        where it could not take part (no point-wise Gaussian MRF in the
        model, a working copy smaller than its patch grid, point-wise methods).
    """

    depth: np.ndarray
    intrinsics: CameraIntrinsics
    labels: np.ndarray = None
    alpha: np.ndarray = None
    work_intrinsics: CameraIntrinsics = None
    edges: np.ndarray = None
    y: np.ndarray = None
    method: str = "plane"
    solver: str = "fast"
    objective: float = float("nan")
    timings: dict = field(default_factory=dict)
    pointwise_blend: float = 0.0

def check_intrinsics(intrinsics, name="intrinsics"):
    """Raise InvalidInputError unless ``intrinsics`` is a :class:`CameraIntrinsics`."""
    if not isinstance(intrinsics, CameraIntrinsics):
        raise InvalidInputError(
            f"{name} must be a make3d.core.camera.CameraIntrinsics, got "
            f"{type(intrinsics).__name__}; make one with CameraIntrinsics.from_matrix(K, "
            f"width, height) or CameraIntrinsics.from_fov(width, height, fov_deg)")
    return intrinsics


def _check_image(image):
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise InvalidInputError(f"image must be (H, W, 3) RGB, got shape {image.shape}")
    if min(image.shape[:2]) < 16:
        raise InvalidInputError(
            f"image is {image.shape[1]}x{image.shape[0]} pixels; make3d needs at least 16 on a side")
    warn_if_8bit_in_16(image)
    return unit_float(image, "image")

def analysis_threads():
    """Threads one photo's analysis may use: ``MAKE3D_THREADS`` if set, else 2 on a machine
    with more than one core (the boundary segmentations run beside the filters and the fine
    segmentation), else 1.  ``make3d.workers`` sets it to 1 in ``--jobs`` workers, which
    already use every core."""
    text = os.environ.get("MAKE3D_THREADS", "").strip()
    if text:
        try:
            return max(1, int(text))
        except ValueError:
            raise InvalidInputError(f"MAKE3D_THREADS must be a whole number, got "
                                    f"{text!r}") from None
    return 2 if (os.cpu_count() or 1) > 1 else 1


def analyse_image(image, intrinsics, settings=None, *, callback=None, threads=None,
                  pointwise_grid=None, lines=True):
    """Compute everything the plane MRF needs from the photo alone.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        RGB: uint8, uint16 (scaled by their maximum) or float in [0, 1].
    intrinsics : CameraIntrinsics
        Of ``image``.
    settings : dict, optional
        Pipeline settings (:data:`make3d.core.model.DEFAULT_SETTINGS`).
    callback : callable, optional
        ``callback(stage_name)`` after each stage.
    threads : int, optional
        Threads to use (default :func:`analysis_threads`); with 2 or more the
        14 boundary segmentations, then the point-wise features, run in a
        second thread (the compiled kernels and numpy release the GIL).  The
        result is the same either way.
    pointwise_grid : (int, int), optional
        Also compute the point-wise MRF's patch features on this (rows, columns)
        grid (``SceneData.pointwise``), from the same filter responses; not for
        a working copy smaller than the grid (``SceneData.pointwise`` is None).
    lines : bool, optional
        Detect long straight lines for the co-linearity term; False leaves
        ``SceneData.colinear`` empty, for an MRF built without that term
        (``build_plane_mrf(..., terms=...)`` without ``"colinear"``).

    Returns
    -------
    SceneData

    Raises
    ------
    InvalidInputError
        If the image is not (H, W, 3), is smaller than 16 pixels on a side,
        or is a float image with values outside [0, 1] (or NaN).
    """
    from make3d.core.features import boundary_features, superpixel_features
    from make3d.core.filters import filter_bank
    from make3d.core.lines import colinear_terms, straight_lines
    from make3d.core.superpixels import (boundary_segmentations, build_graph,
                                         sample_points, segment_superpixels)

    s = dict(DEFAULT_SETTINGS)
    s.update(settings or {})
    check_intrinsics(intrinsics)
    image = _check_image(image)
    timings = {}

    def stage(name, t0):
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0
        if callback is not None:
            callback(name)

    t0 = time.perf_counter()
    work, wk = working_copy(image, intrinsics, s["work_long"], s["work_short"])
    if pointwise_grid is not None:
        from make3d.core.pointwise import pointwise_features

        if work.shape[0] < pointwise_grid[0] or work.shape[1] < pointwise_grid[1]:
            pointwise_grid = None        # smaller than the patch grid: the plane model alone
    with contextlib.ExitStack() as stack:
        pool = pending = pending_pw = None
        if (analysis_threads() if threads is None else int(threads)) > 1:
            from concurrent.futures import ThreadPoolExecutor

            pool = stack.enter_context(ThreadPoolExecutor(1))
            pending = pool.submit(boundary_segmentations, work)
        responses = filter_bank(work)
        if pool is not None and pointwise_grid is not None:  # after the segmentations
            pending_pw = pool.submit(pointwise_features, responses, tuple(pointwise_grid))
        stage("filters", t0)

        t0 = time.perf_counter()
        segs = segment_superpixels(work, scales=tuple(s["sp_scales"]), k=s["sp_k"],
                                   sigma=s["sp_sigma"], min_size=s["sp_min_size"])
        bsegs = boundary_segmentations(work) if pending is None else pending.result()
        graph = build_graph(segs[0], max_points_per_edge=s["boundary_points_per_edge"])
        pts_sp, pts_rows, pts_cols = sample_points(segs[0], s["points_per_superpixel"])
        stage("superpixels", t0)

        t0 = time.perf_counter()
        X = superpixel_features(responses, segs, graphs=[graph, None, None])
        E = boundary_features(graph.edges, graph.bnd_edge, graph.bnd_pix_i, graph.bnd_pix_j,
                              bsegs)
        colin = colinear_terms(segs[0], straight_lines(work) if lines else np.zeros((0, 5)))
        pw = None
        if pending_pw is not None:
            pw = pending_pw.result()
        elif pointwise_grid is not None:
            pw = pointwise_features(responses, tuple(pointwise_grid))
        stage("features", t0)

    # points come grouped by superpixel, each group led by its centre point
    first = np.searchsorted(pts_sp, np.arange(graph.n))
    return SceneData(work, wk, segs, graph, X, E, pts_sp, pts_rows, pts_cols, first,
                     colin, timings, pw)

def _log_range_at(scores, sp, rows, height):
    """Predicted natural-log range of superpixels ``sp`` at image rows ``rows``."""
    return interpolate_bands(scores, sp, np.asarray(rows, float) / height)

def build_plane_mrf(scene, model, *, terms=TERMS):
    """The plane MRF of one photo: data term from the model, pair terms from the graph.

    The data term's range at each sample point is the plane model's
    prediction (the seed's PP-MRF) or, when ``scene`` has point-wise features
    and the model a point-wise MRF (:func:`uses_pointwise_blend`), its
    geometric blend with the point-wise Gaussian MRF's prediction, weighted
    by the ``pointwise_blend`` setting.  The pairwise terms keep the plane
    model's ranges.

    Parameters
    ----------
    scene : SceneData
    model : DepthModel
    terms : iterable of str
        Which pairwise terms to include (subset of :data:`TERMS`); the data
        term is always there.

    Returns
    -------
    mrf : make3d.core.mrf_plane.PlaneMRF
    y : ndarray of shape (M,)
        y_ij of the graph's edges.

    Raises
    ------
    InvalidInputError
        If ``model`` is not a :class:`~make3d.core.model.DepthModel` or a
        term is unknown.
    """
    from make3d.core.mrf_plane import PlaneMRF

    s = check_model(model, "build_plane_mrf").settings
    terms = set(terms)
    unknown = terms - set(TERMS)
    if unknown:
        raise InvalidInputError(f"unknown MRF terms {sorted(unknown)}; choose from {TERMS}")
    g = scene.graph
    K = g.n
    h = scene.image.shape[0]
    wk = scene.intrinsics
    Z, _, _ = standardise(scene.X, model.feat_mean, model.feat_scale)
    scores = Z @ model.theta.T  # (K, R): log range of each superpixel in each row band
    lo_d, hi_d = np.log(s["min_depth"]), np.log(s["max_depth"])

    # data term
    logd = np.clip(_log_range_at(scores, scene.pts_sp, scene.pts_rows, h), lo_d, hi_d)
    nu_sp = sigmoid(Z @ model.phi)
    nu = np.maximum(nu_sp[scene.pts_sp], s["nu_floor"])
    # each superpixel's data weight sums to its nu, whatever its number of points
    npts = np.bincount(scene.pts_sp, minlength=K)
    data_w = nu / npts[scene.pts_sp]
    data_ray = pixel_rays(wk, scene.pts_rows, scene.pts_cols)

    # y_ij
    Eb = np.hstack([np.ones((len(scene.E), 1)), scene.E])
    y = sigmoid(Eb @ model.psi) if len(scene.E) else np.zeros(0)

    pi, pj, rli, rlj, pd, pw = [], [], [], [], [], []
    if "connect" in terms and len(g.bnd_edge):
        e = g.bnd_edge
        i, j = g.edges[e, 0], g.edges[e, 1]
        ri, ci = g.bnd_pix_i[:, 0], g.bnd_pix_i[:, 1]
        rj, cj = g.bnd_pix_j[:, 0], g.bnd_pix_j[:, 1]
        li = np.clip(_log_range_at(scores, i, ri, h), lo_d, hi_d)
        lj = np.clip(_log_range_at(scores, j, rj, h), lo_d, hi_d)
        per_edge = np.bincount(e, minlength=len(g.edges))
        pi.append(i); pj.append(j)
        rli.append(pixel_rays(wk, ri, ci)); rlj.append(pixel_rays(wk, rj, cj))
        pd.append(np.exp(0.5 * (li + lj)))
        pw.append(s["w_connect"] * y[e] / per_edge[e])
    if "coplanar" in terms and len(g.edges):
        for a, b in ((0, 1), (1, 0)):
            i, j = g.edges[:, a], g.edges[:, b]
            c = scene.centre[j]
            ray = pixel_rays(wk, scene.pts_rows[c], scene.pts_cols[c])
            pi.append(i); pj.append(j); rli.append(ray); rlj.append(ray)
            pd.append(np.exp(logd[c]))
            pw.append(s["w_coplanar"] * y)
    if "colinear" in terms and len(scene.colinear[0]):
        i, j, rr, cc, wt = scene.colinear
        ray = pixel_rays(wk, rr, cc)
        lj = np.clip(_log_range_at(scores, j, rr, h), lo_d, hi_d)
        pi.append(i); pj.append(j); rli.append(ray); rlj.append(ray)
        pd.append(np.exp(lj)); pw.append(s["w_colinear"] * np.asarray(wt, float))

    if pi:
        cat = np.concatenate
        pairs = dict(pair_i=cat(pi).astype(np.int64), pair_j=cat(pj).astype(np.int64),
                     pair_ray_i=np.vstack(rli), pair_ray_j=np.vstack(rlj),
                     pair_dhat=cat(pd), pair_weight=cat(pw))
    else:
        pairs = dict(pair_i=np.zeros(0, np.int64), pair_j=np.zeros(0, np.int64),
                     pair_ray_i=np.zeros((0, 3)), pair_ray_j=np.zeros((0, 3)),
                     pair_dhat=np.ones(0), pair_weight=np.zeros(0))
    blended = _blend_pointwise(logd, scene, model, lo_d, hi_d)
    mrf = PlaneMRF(n_planes=K, data_plane=scene.pts_sp.astype(np.int64), data_ray=data_ray,
                   data_dhat=np.exp(blended), data_weight=data_w, **pairs)
    return mrf, y


def uses_pointwise_blend(model):
    """Whether the plane MRF of ``model`` blends in its point-wise Gaussian MRF.

    True when the model has a point-wise Gaussian MRF and its
    ``pointwise_blend`` setting is above 0; :func:`analyse_image` must then
    be given the point-wise grid (``pointwise_grid``), as
    :func:`estimate_depth` does.  A model whose point-wise MRF is Laplacian
    only gets the plane model alone.
    """
    return _blend_model(model) is not None


def _blend_model(model):
    """The point-wise MRF the plane MRF of ``model`` blends in, or None."""
    if not model.pointwise or not model.settings.get("pointwise_blend", 0.0) > 0:
        return None
    from make3d.core.pointwise import PointwiseModel

    pm = PointwiseModel.from_arrays(model.pointwise)
    return pm if "gaussian" in pm.kinds else None


def _blend_pointwise(logd, scene, model, lo_d, hi_d):
    """The data term's log range at the sample points, with the point-wise prediction.

    ``(1 - b) * logd + b * log(point-wise range)`` with ``b`` the model's
    ``pointwise_blend``, where the scene has point-wise features and the model
    a point-wise MRF; ``logd`` itself otherwise.
    """
    pm = None if scene.pointwise is None else _blend_model(model)
    if pm is None:
        return logd
    from make3d.core.pointwise import pointwise_depth_map, predict_pointwise

    b = float(model.settings["pointwise_blend"])
    h, w = scene.image.shape[:2]
    rng = pointwise_depth_map(predict_pointwise(pm, scene.pointwise, method="gaussian"), (h, w))
    with np.errstate(invalid="ignore", divide="ignore"):
        at = rng[np.asarray(scene.pts_rows, np.int64), np.asarray(scene.pts_cols, np.int64)]
        lpw = np.clip(np.log(at), lo_d, hi_d)
    return np.where(np.isfinite(lpw), (1.0 - b) * logd + b * lpw, logd)


def check_method(model, method, name="the model", *, option="--method"):
    """Check that ``model`` has the parts that ``method`` needs, before any photo.

    Parameters
    ----------
    model : DepthModel
    method : {"plane", "point-gaussian", "point-laplacian"}
    name : str, optional
        How messages call the model, e.g. ``"model m.npz"``.
    option : str, optional
        How messages call the choice of method, e.g. ``"--fusion"`` for
        ``make3d stereo``.

    Raises
    ------
    InvalidInputError
        If ``model`` is not a :class:`~make3d.core.model.DepthModel`, or
        ``method`` is unknown, or is point-wise and the model has no point-wise
        MRF or not that kind of one (the message says which methods it has).
    ModelError
        If the model's point-wise arrays are corrupt.
    """
    check_model(model, "check_method")
    if method not in METHODS:
        raise InvalidInputError(f"unknown method {method!r}; choose from {METHODS}")
    if method == "plane":
        return
    kind = method.split("-", 1)[1]
    if model.pointwise is None:
        raise InvalidInputError(
            f"{name} has no point-wise MRF, so {option} {method} cannot run; use "
            f"{option} plane, or a model trained without --no-pointwise")
    from make3d.core.pointwise import PointwiseModel

    try:
        kinds = PointwiseModel.from_arrays(model.pointwise).kinds
    except ModelError as exc:
        raise ModelError(f"{name}: {exc}") from None
    if kind not in kinds:
        have = ", ".join(["plane"] + [f"point-{k}" for k in kinds])
        raise InvalidInputError(f"{name} has no point-wise {kind} MRF, so {option} "
                                f"{method} cannot run; it has {option} {have}")


def estimate_depth(image, intrinsics, model, *, method="plane", solver="fast", terms=TERMS,
                   callback=None):
    """Metric depth of one photo.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        RGB photo: uint8, uint16 (scaled by their maximum) or float in [0, 1].
    intrinsics : CameraIntrinsics
        Of ``image`` (see :func:`make3d.io.images.read_image` for EXIF focal lengths).
    model : DepthModel
        From :func:`make3d.io.models.load_model` (``load_model()`` gives the shipped one).
    method : {"plane", "point-gaussian", "point-laplacian"}
        The plane-parameter MRF (§2.10) or the point-wise MRF (§2.4-2.6).  The
        plane MRF's data term blends in the point-wise Gaussian MRF's
        prediction when the model has one (the ``pointwise_blend`` setting,
        :func:`build_plane_mrf`; ``DepthResult.pointwise_blend`` says the
        weight it had).
    solver : {"fast", "highs"}
        MAP solver: :mod:`make3d.core.l1`'s sparse interior-point method
        (default) or the exact LP in HiGHS.
    terms : iterable of str
        Pairwise terms of the plane MRF (:data:`TERMS`); empty = the data term
        alone (with the point-wise blend, if the model has one).
    callback : callable, optional
        ``callback(stage_name)`` after each stage, for progress reports.

    Returns
    -------
    DepthResult

    Raises
    ------
    InvalidInputError
        If the image is not (H, W, 3) or smaller than 16 pixels on a side, is
        not uint8, uint16 or float, or is a float image with values outside
        [0, 1] (or NaN); if ``intrinsics`` is not a
        :class:`~make3d.core.camera.CameraIntrinsics` of the image's size, if
        ``model`` is not a :class:`~make3d.core.model.DepthModel`, the method
        or solver is unknown, or the method needs parts the model lacks.
    SolverError
        If the MAP solve fails (with the solver's status).

    Warns
    -----
    UserWarning
        For a uint16 image with no value above 255 (likely 8-bit data).

    Notes
    -----
    Runs with one BLAS thread (``threadpoolctl``,
    process-wide while it runs); use processes (``make3d depth --jobs``) to
    use more cores.
    """
    if method not in METHODS:
        raise InvalidInputError(f"unknown method {method!r}; choose from {METHODS}")
    from make3d.core.mrf_plane import SOLVERS

    if solver not in SOLVERS:     # before the analysis, not after it
        raise InvalidInputError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if callback is not None and not callable(callback):
        raise InvalidInputError(f"callback must be callable (callback(stage_name)), got "
                                f"{type(callback).__name__}")
    check_model(model, "estimate_depth")
    check_intrinsics(intrinsics)
    image = _check_image(image)
    H, W = image.shape[:2]
    if (intrinsics.width, intrinsics.height) != (W, H):
        raise InvalidInputError(
            f"intrinsics are for {intrinsics.width}x{intrinsics.height} but the image is {W}x{H}")
    if method == "plane" and (isinstance(terms, str) or not set(terms) <= set(TERMS)):
        raise InvalidInputError(f"terms must be a subset of {TERMS}, got {terms!r}")
    from make3d.core._blas import one_blas_thread

    # One BLAS thread (as make3d.core.stereo and the model fits): the products are small, and
    # a second OpenBLAS thread spinning for work slows them on a busy machine (0.53 against
    # 0.65 s per 640x480 photo, 2026-12-18); with --jobs the processes have the cores.
    with one_blas_thread():
        if method != "plane":
            return _estimate_pointwise(image, intrinsics, model, method, solver, callback)
        return _estimate_plane(image, intrinsics, model, solver, terms, callback)


def _estimate_plane(image, intrinsics, model, solver, terms, callback):
    """The plane-MRF path of :func:`estimate_depth` (arguments checked)."""
    pm = _blend_model(model)
    scene = analyse_image(image, intrinsics, model.settings, callback=callback,
                          pointwise_grid=None if pm is None else pm.grid_shape)
    res, y = solve_scene(scene, model, terms=terms, solver=solver)
    if callback is not None:
        callback("map")
    t0 = time.perf_counter()
    depth = planes_to_depth(scene.labels, res.alpha, scene.intrinsics, intrinsics,
                            model.settings)
    scene.timings["depth"] = time.perf_counter() - t0
    blend = float(model.settings["pointwise_blend"]) if scene.pointwise is not None else 0.0
    return DepthResult(depth=depth, intrinsics=intrinsics, labels=scene.labels,
                       alpha=res.alpha, work_intrinsics=scene.intrinsics,
                       edges=scene.graph.edges, y=y, method="plane", solver=solver,
                       objective=float(res.objective), timings=scene.timings,
                       pointwise_blend=blend)

def solve_scene(scene, model, *, terms=TERMS, solver="fast"):
    """MAP plane parameters of an analysed photo.

    Parameters
    ----------
    scene : SceneData
        From :func:`analyse_image` (reusable across models and term sets).
    model : DepthModel
    terms : iterable of str
        Pairwise terms (:data:`TERMS`); empty = features only.
    solver : {"fast", "highs"}

    Returns
    -------
    result : make3d.core.mrf_plane.PlaneMRFResult
    y : ndarray of shape (M,)
        The model's y_ij per graph edge.
    """
    from make3d.core.mrf_plane import solve_plane_mrf

    t0 = time.perf_counter()
    mrf, y = build_plane_mrf(scene, model, terms=terms)
    scene.timings["mrf_build"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # tol 1e-3: the duality-gap bound certifies the objective within 0.1% of the optimum
    res = solve_plane_mrf(mrf, solver=solver, tol=1e-3)
    scene.timings["map"] = time.perf_counter() - t0
    return res, y

def upsample_labels(labels, width, height):
    """Nearest-neighbour resize of a label map to ``width`` x ``height``."""
    if labels.shape == (height, width):
        return labels
    return cv2.resize(labels.astype(np.int32), (width, height), interpolation=cv2.INTER_NEAREST)

def planes_to_depth(labels, alpha, work_intrinsics, intrinsics, settings=None):
    """Per-pixel z-depth at the photo's resolution from the working copy's planes.

    Depths are clipped to the model's ``[min_depth, max_depth]``; pixels whose
    plane is seen edge-on or from behind get ``max_depth`` instead of a wild
    value (see Notes), so the result has no NaN.

    Parameters
    ----------
    labels : ndarray of shape (h, w), int
        Superpixels of the working copy, ``0..K-1``.
    alpha : ndarray of shape (K, 3)
        Plane parameters, 1/metres.
    work_intrinsics : CameraIntrinsics
        Of the working copy (unused: planes are metric, so the photo's own
        intrinsics give its depth; kept for the call signature).
    intrinsics : CameraIntrinsics
        Of the photo (W x H).
    settings : dict, optional
        ``min_depth`` and ``max_depth`` in metres.

    Returns
    -------
    depth : ndarray of shape (H, W), float32
        z-depth in metres.

    Notes
    -----
    A plane parameter describes a whole plane; near its horizon a plane's depth
    goes to infinity. Clipping to the model's range (Make3D's laser cap was
    80 m) keeps those pixels at the far limit, as Make3D did.
    """
    s = dict(DEFAULT_SETTINGS)
    s.update(settings or {})
    full = upsample_labels(labels, intrinsics.width, intrinsics.height)
    depth = depth_from_planes(full, alpha, intrinsics)
    bad = ~np.isfinite(depth)
    depth = np.clip(depth, s["min_depth"], s["max_depth"])
    depth[bad] = s["max_depth"]
    return depth.astype(np.float32)

def _estimate_pointwise(image, intrinsics, model, method, solver, callback):
    from make3d.core.filters import filter_bank
    from make3d.core.pointwise import (PointwiseModel, pointwise_depth_map,
                                       pointwise_features, predict_pointwise)

    if model.pointwise is None:
        raise InvalidInputError(
            "this model has no point-wise MRF; train one with `make3d train` "
            "or use --method plane")
    pm = PointwiseModel.from_arrays(model.pointwise)
    s = model.settings
    timings = {}
    t0 = time.perf_counter()
    work, wk = working_copy(image, intrinsics, s["work_long"], s["work_short"])
    feats = pointwise_features(filter_bank(work), pm.grid_shape)
    timings["features"] = time.perf_counter() - t0
    if callback is not None:
        callback("features")
    t0 = time.perf_counter()
    kind = method.split("-", 1)[1]
    log_range = predict_pointwise(pm, feats, method=kind, solver=solver)
    timings["map"] = time.perf_counter() - t0
    rng = pointwise_depth_map(log_range, (intrinsics.height, intrinsics.width))
    from make3d.core.camera import range_to_z
    depth = np.clip(range_to_z(rng, intrinsics), s["min_depth"], s["max_depth"])
    return DepthResult(depth=depth.astype(np.float32), intrinsics=intrinsics, method=method,
                       solver=solver, timings=timings)
