"""The plane-parameter MRF of Make3D (Saxena 2009, §2.10): terms, sparse system, MAP solve.

Every superpixel ``k`` lies on the plane ``{q : alpha[k] @ q = 1}`` (camera
frame, metres); the range along a unit ray ``R`` is ``1 / (R @ alpha[k])``.
The MAP estimate minimises a sum of weighted absolute values (thesis Eq. 2.4
and Eqs. 2.6-2.8):

* data terms, one per point ``s`` of superpixel ``i``::

      nu_s * |dhat_s * (R_s @ alpha_i) - 1|          (fractional depth error)

* pair terms, one per point pair::

      y * |dhat * (R_i @ alpha_i - R_j @ alpha_j)|

  which covers connectivity (two boundary points, two rays,
  ``dhat = sqrt(dhat_i * dhat_j)``), co-planarity (the centre point of ``j``,
  ``R_i == R_j``) and co-linearity (a point on a straight line,
  ``R_i == R_j``).

The problem is an L1 regression in ``x = alpha.ravel()`` (``x[3k:3k+3] =
alpha[k]``) and is solved by :func:`make3d.core.l1.solve_weighted_l1`.
"""

from dataclasses import dataclass, fields
import logging

import numpy as np
import scipy.sparse as sp

from make3d.core._arrays import grouped_median
from make3d.core._checks import check_shape
from make3d.core.camera import CameraIntrinsics, pixel_rays
from make3d.core.l1 import solve_weighted_l1
from make3d.errors import InvalidInputError

log = logging.getLogger(__name__)

__all__ = ["PlaneMRF", "PlaneMRFResult", "SOLVERS", "add_data_terms", "add_pairs",
           "build_system", "solve_plane_mrf", "plane_mrf_objective", "initial_alpha",
           "synthetic_plane_problem"]

#: Names of the MAP solvers, for ``click.Choice(SOLVERS)``: ``"fast"`` is the
#: sparse interior-point solver of :mod:`make3d.core.l1`, ``"highs"`` the exact
#: LP in HiGHS (the reference).
SOLVERS = ("fast", "highs")

#: Tolerance on the length of a ray (they must be unit vectors).
_RAY_NORM_TOL = 1e-4


def _as_float(arr, shape, name):
    arr = check_shape(np.array(arr, dtype=np.float64, copy=True), shape, name)
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise InvalidInputError(f"{name} must be finite, got {bad} NaN or infinite values; "
                                f"drop those terms or set their weight to 0 with a finite value")
    return arr


def _as_index(arr, shape, name, n_planes):
    raw = np.asarray(arr)
    if raw.size and not np.issubdtype(raw.dtype, np.integer):
        raise InvalidInputError(f"{name} must be an integer array of plane indices, "
                                f"got dtype {raw.dtype}; convert with .astype(np.int64)")
    idx = check_shape(raw.astype(np.int64, copy=True), shape, name)
    if idx.size and (idx.min() < 0 or idx.max() >= n_planes):
        raise InvalidInputError(f"{name} must index planes 0..{n_planes - 1}, got values in "
                                f"[{idx.min()}, {idx.max()}]; check n_planes or the labels")
    return idx


def _check_rays(rays, name):
    if rays.shape[0]:
        norm = np.linalg.norm(rays, axis=1)
        worst = float(np.max(np.abs(norm - 1.0)))
        if worst > _RAY_NORM_TOL:
            raise InvalidInputError(
                f"{name} must be unit vectors, got norms off by up to {worst:.3g}; "
                f"normalise with r / np.linalg.norm(r, axis=1, keepdims=True)")


def _check_positive(arr, name):
    if arr.size and not np.all(arr > 0):
        raise InvalidInputError(f"{name} must be > 0 (metres), got min {arr.min():.6g}; "
                                f"drop terms without a valid depth prediction")


def _check_weight(arr, name):
    if arr.size and not np.all(arr >= 0):
        raise InvalidInputError(f"{name} must be >= 0, got min {arr.min():.6g}; "
                                f"clip the weights with np.clip(w, 0, None)")


@dataclass
class PlaneMRF:
    """The terms of a plane-parameter MRF over ``n_planes`` superpixels.

    All arrays are copied to float64 / int64 and validated on construction.
    Build one with :meth:`empty`, :func:`add_data_terms` and :func:`add_pairs`,
    or pass all arrays at once.

    Parameters
    ----------
    n_planes : int
        Number K of superpixels; the unknowns are ``alpha`` of shape (K, 3).
    data_plane : ndarray of shape (N,), int
        Superpixel of each data point, in ``0..K-1``.
    data_ray : ndarray of shape (N, 3), float
        Unit ray of each data point (camera frame).
    data_dhat : ndarray of shape (N,), float
        Predicted range ``d_hat > 0`` of the point, metres along the ray.
    data_weight : ndarray of shape (N,), float
        Confidence ``nu >= 0`` of the prediction.
    pair_i, pair_j : ndarray of shape (M,), int
        Superpixels linked by each pair term.
    pair_ray_i, pair_ray_j : ndarray of shape (M, 3), float
        Unit rays of the two points (equal for co-planarity and co-linearity).
    pair_dhat : ndarray of shape (M,), float
        Range ``> 0`` (metres) that makes the term fractional.
    pair_weight : ndarray of shape (M,), float
        ``y_ij`` times the term's global weight, ``>= 0``.

    Raises
    ------
    InvalidInputError
        On a wrong shape, a non-finite value, a negative weight, a
        non-positive ``d_hat``, a non-unit ray or a plane index out of range.
    """

    n_planes: int
    data_plane: np.ndarray
    data_ray: np.ndarray
    data_dhat: np.ndarray
    data_weight: np.ndarray
    pair_i: np.ndarray
    pair_j: np.ndarray
    pair_ray_i: np.ndarray
    pair_ray_j: np.ndarray
    pair_dhat: np.ndarray
    pair_weight: np.ndarray

    def __post_init__(self):
        if isinstance(self.n_planes, bool) or not isinstance(self.n_planes, (int, np.integer)) \
                or self.n_planes < 1:
            raise InvalidInputError(f"n_planes must be a positive int, got {self.n_planes!r}")
        self.n_planes = int(self.n_planes)
        K = self.n_planes
        self.data_plane = _as_index(self.data_plane, ("N",), "data_plane", K)
        self.data_ray = _as_float(self.data_ray, ("N", 3), "data_ray")
        self.data_dhat = _as_float(self.data_dhat, ("N",), "data_dhat")
        self.data_weight = _as_float(self.data_weight, ("N",), "data_weight")
        self.pair_i = _as_index(self.pair_i, ("M",), "pair_i", K)
        self.pair_j = _as_index(self.pair_j, ("M",), "pair_j", K)
        self.pair_ray_i = _as_float(self.pair_ray_i, ("M", 3), "pair_ray_i")
        self.pair_ray_j = _as_float(self.pair_ray_j, ("M", 3), "pair_ray_j")
        self.pair_dhat = _as_float(self.pair_dhat, ("M",), "pair_dhat")
        self.pair_weight = _as_float(self.pair_weight, ("M",), "pair_weight")
        N = self.data_plane.shape[0]
        M = self.pair_i.shape[0]
        for name in ("data_ray", "data_dhat", "data_weight"):
            if getattr(self, name).shape[0] != N:
                raise InvalidInputError(
                    f"{name} must have {N} rows like data_plane, got "
                    f"{getattr(self, name).shape[0]}; every data array needs one entry a point")
        for name in ("pair_j", "pair_ray_i", "pair_ray_j", "pair_dhat", "pair_weight"):
            if getattr(self, name).shape[0] != M:
                raise InvalidInputError(
                    f"{name} must have {M} rows like pair_i, got "
                    f"{getattr(self, name).shape[0]}; every pair array needs one entry a term")
        _check_rays(self.data_ray, "data_ray")
        _check_rays(self.pair_ray_i, "pair_ray_i")
        _check_rays(self.pair_ray_j, "pair_ray_j")
        _check_positive(self.data_dhat, "data_dhat")
        _check_positive(self.pair_dhat, "pair_dhat")
        _check_weight(self.data_weight, "data_weight")
        _check_weight(self.pair_weight, "pair_weight")

    @classmethod
    def empty(cls, n_planes):
        """An MRF over ``n_planes`` superpixels with no terms yet.

        Parameters
        ----------
        n_planes : int
            Number K of superpixels (planes), >= 1.

        Returns
        -------
        PlaneMRF
            With ``n_data == n_pairs == 0``; add terms with
            :func:`add_data_terms` and :func:`add_pairs`.

        Raises
        ------
        InvalidInputError
            If ``n_planes`` is not a positive int.

        Examples
        --------
        >>> from make3d.core.mrf_plane import PlaneMRF
        >>> PlaneMRF.empty(4).n_data, PlaneMRF.empty(4).n_pairs
        (0, 0)
        """
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        z3 = np.zeros((0, 3))
        return cls(n_planes, zi, z3, z, z, zi, zi, z3, z3, z, z)

    @property
    def n_data(self):
        """Number N of data terms."""
        return self.data_plane.shape[0]

    @property
    def n_pairs(self):
        """Number M of pair terms."""
        return self.pair_i.shape[0]


def add_data_terms(mrf, plane, ray, dhat, weight):
    """A new MRF with data terms appended.

    Parameters
    ----------
    mrf : PlaneMRF
    plane : ndarray of shape (n,), int
        Superpixel of each point.
    ray : ndarray of shape (n, 3), float
        Unit rays.
    dhat : ndarray of shape (n,), float
        Predicted ranges, metres, ``> 0``.
    weight : ndarray of shape (n,) or float
        Confidences ``>= 0`` (a scalar is broadcast).

    Returns
    -------
    PlaneMRF
        ``mrf`` is not changed.

    Raises
    ------
    InvalidInputError
        As :class:`PlaneMRF`.
    """
    plane = np.asarray(plane)
    if np.ndim(weight) == 0 and plane.ndim == 1:
        weight = np.full(plane.shape[0], float(weight))
    new = PlaneMRF(mrf.n_planes, plane, ray, dhat, weight, *([np.zeros(0, np.int64)] * 2),
                   *([np.zeros((0, 3))] * 2), np.zeros(0), np.zeros(0))
    return _concat(mrf, new)


def add_pairs(mrf, i, j, ray_i, ray_j, dhat, weight):
    """A new MRF with pair terms ``weight * |dhat * (ray_i @ a_i - ray_j @ a_j)|`` appended.

    Parameters
    ----------
    mrf : PlaneMRF
    i, j : ndarray of shape (m,), int
        The two superpixels of each term.
    ray_i, ray_j : ndarray of shape (m, 3), float
        Unit rays; pass the same array twice for co-planarity / co-linearity.
    dhat : ndarray of shape (m,), float
        Range ``> 0`` in metres that makes the term fractional (for
        connectivity ``sqrt(dhat_i * dhat_j)``).
    weight : ndarray of shape (m,) or float
        ``y_ij`` times the group's global weight, ``>= 0``.

    Returns
    -------
    PlaneMRF
        ``mrf`` is not changed.

    Raises
    ------
    InvalidInputError
        As :class:`PlaneMRF`.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.mrf_plane import PlaneMRF, add_pairs
    >>> m = PlaneMRF.empty(2)
    >>> r = np.array([[0.0, 0.0, 1.0]])
    >>> add_pairs(m, [0], [1], r, r, [5.0], 1.0).n_pairs
    1
    """
    i = np.asarray(i)
    if np.ndim(weight) == 0 and i.ndim == 1:
        weight = np.full(i.shape[0], float(weight))
    new = PlaneMRF(mrf.n_planes, np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0),
                   np.zeros(0), i, j, ray_i, ray_j, dhat, weight)
    return _concat(mrf, new)


def _concat(a, b):
    kw = {f.name: (a.n_planes if f.name == "n_planes"
                   else np.concatenate([getattr(a, f.name), getattr(b, f.name)]))
          for f in fields(PlaneMRF)}
    return PlaneMRF(**kw)


def build_system(mrf):
    """The L1 system ``sum_k w_k |(A x - b)_k|`` of an MRF, with ``x = alpha.ravel()``.

    Parameters
    ----------
    mrf : PlaneMRF

    Returns
    -------
    A : scipy.sparse.csr_matrix of shape (N + M, 3K), float64
        Data rows first (``dhat * ray`` in the columns of the point's plane),
        then pair rows (``dhat * ray_i`` at plane i, ``-dhat * ray_j`` at plane j;
        summed if ``i == j``).
    b : ndarray of shape (N + M,), float64
        1 for data rows, 0 for pair rows.
    w : ndarray of shape (N + M,), float64
        ``data_weight`` then ``pair_weight``.

    Examples
    --------
    >>> from make3d.core.mrf_plane import PlaneMRF, add_data_terms, build_system
    >>> m = add_data_terms(PlaneMRF.empty(1), [0], [[0.0, 0.0, 1.0]], [2.0], [1.0])
    >>> A, b, w = build_system(m)
    >>> A.toarray(), b, w
    (array([[0., 0., 2.]]), array([1.]), array([1.]))
    """
    K, N, M = mrf.n_planes, mrf.n_data, mrf.n_pairs
    c3 = np.arange(3)
    rows = np.concatenate([np.repeat(np.arange(N), 3), np.repeat(np.arange(N, N + M), 6)])
    cols = np.concatenate([
        (3 * mrf.data_plane[:, None] + c3).ravel(),
        np.concatenate([3 * mrf.pair_i[:, None] + c3, 3 * mrf.pair_j[:, None] + c3],
                       axis=1).ravel()])
    vals = np.concatenate([
        (mrf.data_dhat[:, None] * mrf.data_ray).ravel(),
        np.concatenate([mrf.pair_dhat[:, None] * mrf.pair_ray_i,
                        -mrf.pair_dhat[:, None] * mrf.pair_ray_j], axis=1).ravel()])
    A = sp.csr_matrix((vals, (rows, cols)), shape=(N + M, 3 * K))
    A.sum_duplicates()
    b = np.concatenate([np.ones(N), np.zeros(M)])
    w = np.concatenate([mrf.data_weight, mrf.pair_weight])
    return A, b, w


def plane_mrf_objective(mrf, alpha):
    """The MRF energy (sum of the weighted absolute terms) at ``alpha``.

    Parameters
    ----------
    mrf : PlaneMRF
    alpha : ndarray of shape (K, 3)
        Plane parameters, 1/metres.

    Returns
    -------
    float

    Raises
    ------
    InvalidInputError
        If ``alpha`` is not (K, 3).
    """
    alpha = check_shape(np.asarray(alpha, dtype=np.float64), (mrf.n_planes, 3), "alpha")
    rd = np.einsum("ij,ij->i", mrf.data_ray, alpha[mrf.data_plane])
    rp = (np.einsum("ij,ij->i", mrf.pair_ray_i, alpha[mrf.pair_i])
          - np.einsum("ij,ij->i", mrf.pair_ray_j, alpha[mrf.pair_j]))
    return float(mrf.data_weight @ np.abs(mrf.data_dhat * rd - 1.0)
                 + mrf.pair_weight @ np.abs(mrf.pair_dhat * rp))


def initial_alpha(mrf):
    """Fronto-parallel planes at the median z of each superpixel's data points.

    A plane ``z = Z`` has ``alpha = (0, 0, 1/Z)``; ``Z`` is the median of
    ``dhat * ray_z`` over the superpixel's points.  Superpixels without data
    (or whose points all look backwards) take the median over all points, or
    10 m if there are none.

    Parameters
    ----------
    mrf : PlaneMRF

    Returns
    -------
    alpha : ndarray of shape (K, 3), float64
    """
    K = mrf.n_planes
    z = mrf.data_dhat * mrf.data_ray[:, 2]
    ok = z > 0
    plane, z = mrf.data_plane[ok], z[ok]
    default = float(np.median(z)) if z.size else 10.0
    zmed = grouped_median(z, plane, K)
    zmed[np.isnan(zmed)] = default
    alpha = np.zeros((K, 3))
    alpha[:, 2] = 1.0 / zmed
    return alpha


@dataclass
class PlaneMRFResult:
    """MAP plane parameters and how the solve went.

    Attributes
    ----------
    alpha : ndarray of shape (K, 3), float64
        Plane parameters, 1/metres (``range = 1 / (ray @ alpha[k])``).
    objective : float
        MRF energy at ``alpha``.
    status : str
        Solver status (``"optimal"`` on success).
    iterations : int
        Solver iterations (interior-point or simplex).
    seconds : float
        Wall time of the solve, excluding building the system.
    solver : str
        ``"fast"`` or ``"highs"``.
    """

    alpha: np.ndarray
    objective: float
    status: str
    iterations: int
    seconds: float
    solver: str


def solve_plane_mrf(mrf, *, solver="fast", x0=None, tol=1e-6):
    """MAP plane parameters of a plane-parameter MRF.

    Parameters
    ----------
    mrf : PlaneMRF
    solver : {"fast", "highs"}
        ``"fast"``: sparse primal-dual interior point (:mod:`make3d.core.l1`);
        ``"highs"``: the exact LP in HiGHS.
    x0 : ndarray of shape (K, 3), optional
        Initial guess; default :func:`initial_alpha`.  Only ``"fast"`` uses it.
    tol : float
        Relative optimality tolerance (duality gap / objective for ``"fast"``).

    Returns
    -------
    PlaneMRFResult

    Raises
    ------
    InvalidInputError
        On an unknown solver or a wrong ``x0`` shape.
    SolverError
        If the solver fails.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.mrf_plane import PlaneMRF, add_data_terms, solve_plane_mrf
    >>> r = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8]])
    >>> m = add_data_terms(PlaneMRF.empty(1), [0, 0, 0], r, [4.0, 5.0, 5.0], 1.0)
    >>> res = solve_plane_mrf(m)
    >>> np.round(res.alpha, 6)
    array([[0.  , 0.  , 0.25]])
    """
    if solver not in SOLVERS:
        raise InvalidInputError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if x0 is None:
        x0 = initial_alpha(mrf)
    x0 = check_shape(np.asarray(x0, dtype=np.float64), (mrf.n_planes, 3), "x0")
    A, b, w = build_system(mrf)
    res = solve_weighted_l1(A, b, w, method=solver, x0=x0.ravel(), tol=tol)
    alpha = res.x.reshape(mrf.n_planes, 3)
    return PlaneMRFResult(alpha=alpha, objective=plane_mrf_objective(mrf, alpha),
                          status=res.status, iterations=res.iterations, seconds=res.seconds,
                          solver=solver)


def _scene_planes():
    """Planes (4, 3) of the synthetic street: ground, back wall, left and right walls."""
    th = np.deg2rad(8.0)
    return np.array([[0.0, 1.0 / 1.5, 0.0],          # ground 1.5 m below the camera (y down)
                     [0.0, 0.0, 1.0 / 30.0],         # facade 30 m ahead
                     [-1.0 / 5.0, 0.0, 0.0],         # left wall 5 m to the left
                     [np.cos(th) / 6.0, 0.0, -np.sin(th) / 6.0]])  # right wall, 8 deg off


def synthetic_plane_problem(K, points_per_plane, rng=None, *, noise=0.15, outliers=0.1,
                            boundary_pairs=6, connect_weight=0.5, coplanar_weight=1.0):
    """A piecewise-planar street scene as a plane MRF, with its true planes.

    A 640x480 camera (fx = fy = 500) looks down a street: ground, a facade
    30 m ahead, a wall on each side.  Superpixels are the cells of a brick
    grid (odd rows shifted by half a cell), so each has about six neighbours;
    a cell lies on the plane visible at its centre.

    * Data terms: ``points_per_plane`` random pixels per cell with
      ``dhat = d * exp(noise * N(0, 1))``, of which a fraction ``outliers`` is
      further multiplied by ``exp(U(-1.5, 1.5))``; confidences ``nu`` in
      [0.1, 1], lower on average for the outliers.
    * Connectivity: ``boundary_pairs`` point pairs straddling each shared
      edge, ``dhat = sqrt(dhat_i dhat_j)`` from noisy predictions.
    * Co-planarity: one term per neighbour pair at the centre of ``j``.
    * ``y_ij``: about 0.85 for cells on the same plane, 0.1 across planes,
      with 5% of the edges wrong, as a learned boundary classifier would give.

    Parameters
    ----------
    K : int
        Number of superpixels (>= 1).
    points_per_plane : int
        Data points per superpixel (>= 1).
    rng : int or numpy.random.Generator, optional
    noise, outliers : float
        Log-normal noise sigma and outlier fraction of the predictions.
    boundary_pairs : int
        Connectivity point pairs per neighbour pair.
    connect_weight, coplanar_weight : float
        Global weights of the connectivity and co-planarity groups.

    Returns
    -------
    mrf : PlaneMRF
    true_alpha : ndarray of shape (K, 3), float64

    Raises
    ------
    InvalidInputError
        If ``K`` or ``points_per_plane`` is below 1.

    Examples
    --------
    >>> from make3d.core.mrf_plane import synthetic_plane_problem
    >>> mrf, alpha = synthetic_plane_problem(50, 5, rng=0)
    >>> mrf.n_planes, mrf.n_data, alpha.shape
    (50, 250, (50, 3))
    """
    if int(K) < 1 or int(points_per_plane) < 1:
        raise InvalidInputError(f"K and points_per_plane must be >= 1, got {K}, "
                                f"{points_per_plane}")
    K, ppp, nb = int(K), int(points_per_plane), int(boundary_pairs)
    rng = np.random.default_rng(rng)
    intr = CameraIntrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)
    gc = max(1, int(round(np.sqrt(K * 4.0 / 3.0))))
    gr = -(-K // gc)
    cw, ch = intr.width / (gc + 0.5), intr.height / gr
    k = np.arange(K)
    r, c = k // gc, k % gc
    x0 = (c + 0.5 * (r % 2)) * cw - 0.5          # left edge of the cell, pixels
    y0 = r * ch - 0.5                              # top edge
    planes = _scene_planes()

    def true_range(rays, pl):
        return 1.0 / np.einsum("ij,ij->i", rays, alpha[pl])

    def predict(d, outl):
        dh = d * np.exp(noise * rng.standard_normal(d.size))
        if outl:
            bad = rng.random(d.size) < outliers
            dh[bad] *= np.exp(rng.uniform(-1.5, 1.5, int(bad.sum())))
            return dh, bad
        return dh

    centre = pixel_rays(intr, y0 + ch / 2, x0 + cw / 2)
    with np.errstate(divide="ignore"):
        dots = centre @ planes.T
        ranges = np.where(dots > 1e-9, 1.0 / np.where(dots > 1e-9, dots, 1.0), np.inf)
    plane_id = np.argmin(ranges, axis=1)
    alpha = planes[plane_id]

    # Data terms.
    pl = np.repeat(k, ppp)
    ray = pixel_rays(intr, y0[pl] + rng.uniform(0, ch, pl.size),
                     x0[pl] + rng.uniform(0, cw, pl.size))
    dhat, bad = predict(true_range(ray, pl), True)
    nu = np.clip(rng.normal(0.7, 0.15, pl.size) - 0.3 * bad, 0.1, 1.0)
    mrf = add_data_terms(PlaneMRF.empty(K), pl, ray, dhat, nu)

    # Neighbours on the brick grid: right neighbour, and the two cells below.
    right = k[(c + 1 < gc) & (k + 1 < K)]
    pi_h, pj_h = right, right + 1
    below_a = k + gc - (r % 2 == 0)               # below-left (even rows) / below (odd)
    below_b = below_a + 1
    okA = (below_a < K) & (r + 1 < gr) & ((r % 2 == 1) | (c > 0))
    okB = (below_b < K) & (r + 1 < gr) & ((r % 2 == 0) | (c + 1 < gc))
    pi_v = np.concatenate([k[okA], k[okB]])
    pj_v = np.concatenate([below_a[okA], below_b[okB]])
    t = (np.arange(nb) + 0.5) / nb
    # Horizontal neighbours share a vertical edge at x0[j]; vertical ones share
    # a horizontal edge at y0[j] over the overlap of their x ranges.
    xe = x0[pj_h][:, None] + np.zeros(nb)
    ye = y0[pj_h][:, None] + t * ch
    lo = np.maximum(x0[pi_v], x0[pj_v])
    hi = np.minimum(x0[pi_v], x0[pj_v]) + cw
    xv = lo[:, None] + t * (hi - lo)[:, None]
    yv = y0[pj_v][:, None] + np.zeros(nb)
    pi = np.concatenate([pi_h, pi_v])
    pj = np.concatenate([pj_h, pj_v])
    bi = np.repeat(pi, nb)
    bj = np.repeat(pj, nb)
    n_h = pi_h.size * nb
    xs = np.concatenate([xe.ravel(), xv.ravel()])
    ys = np.concatenate([ye.ravel(), yv.ravel()])
    ray_i = pixel_rays(intr, ys - 0.5 * (np.arange(xs.size) >= n_h),
                       xs - 0.5 * (np.arange(xs.size) < n_h))
    ray_j = pixel_rays(intr, ys + 0.5 * (np.arange(xs.size) >= n_h),
                       xs + 0.5 * (np.arange(xs.size) < n_h))
    same = plane_id[pi] == plane_id[pj]
    flip = rng.random(pi.size) < 0.05
    y = np.where(same ^ flip, rng.uniform(0.7, 1.0, pi.size), rng.uniform(0.0, 0.2, pi.size))
    dh_c = np.sqrt(predict(true_range(ray_i, bi), False) * predict(true_range(ray_j, bj), False))
    mrf = add_pairs(mrf, bi, bj, ray_i, ray_j, dh_c, connect_weight * np.repeat(y, nb))
    cj = centre[pj]
    mrf = add_pairs(mrf, pi, pj, cj, cj, predict(true_range(cj, pj), False),
                    coplanar_weight * y)
    return mrf, alpha
