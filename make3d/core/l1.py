"""Weighted L1 minimisation: ``min_x sum_k w_k |(A x - b)_k|`` with sparse ``A``.

This is the workhorse of Make3D's MAP inference (the plane-parameter MRF,
thesis §2.10.2, and the point-wise Laplacian MRF, §2.6.2); the dense L1
parameter fits of §2.10.1 use IRLS instead
(:func:`make3d.core.learning.l1_regression`).  Two methods solve the same
problem:

``"highs"``
    The exact linear program in HiGHS.  The LP is passed in its dual form
    ``max b'u  s.t.  A'u = 0 (A'u <= 0 with nonneg),  -w <= u <= w``, which is
    the LP dual of ``min w't  s.t.  -t <= A x - b <= t``; its constraint
    matrix is ``A'`` (n rows instead of 2m) and ``x`` is read off the row duals.
    HiGHS's interior point (with crossover) is used: on plane MRFs it was 2-7
    times faster than dual simplex on this form, and 10-40 times faster than
    either on the ``(x, t)`` form.

``"fast"``
    A primal-dual interior-point method (Mehrotra predictor-corrector) on the
    same dual LP.  Its Newton systems are the ``n x n`` normal equations
    ``A' D A``, factorised by a supernodal multifrontal sparse Cholesky
    compiled (Cython): the fill-reducing ordering (SuperLU's minimum degree
    on the graph of ``A'A`` with the unknowns of a plane merged into one node)
    and the symbolic analysis are done once, each iteration assembles the
    matrix straight from the rows of ``A`` into the frontal matrices.  The
    method stops when the duality gap is below ``tol`` times the objective,
    so its objective is within ``tol`` (relative) of the exact optimum.

The optional ``ridge`` is an L1 penalty ``ridge * ||x||_1``: it keeps the
problem an L1 problem (both methods solve exactly the same objective) and
makes the solution unique-ish when columns of ``A`` carry no weight.
"""

from dataclasses import dataclass
import logging
import time

import numpy as np
import scipy.sparse as sp

from make3d.core._checks import check_shape
from make3d.errors import (DependencyNotInstalled, InvalidInputError, SolverError,
                           import_kernels)

_k = import_kernels("_l1_kernels")

log = logging.getLogger(__name__)

__all__ = ["L1Result", "METHODS", "solve_weighted_l1", "l1_objective"]

#: Names of the solvers, for ``click.Choice(METHODS)``.
METHODS = ("fast", "highs", "highs-simplex")

#: Fixed random seed passed to HiGHS (reproducible runs).
HIGHS_SEED = 12345


@dataclass
class L1Result:
    """Solution of a weighted L1 problem.

    Attributes
    ----------
    x : ndarray of shape (n,), float64
        The minimiser.
    objective : float
        ``sum_k w_k |(A x - b)_k| + ridge * ||x||_1`` at ``x``.
    status : str
        ``"optimal"`` on success.
    iterations : int
        Interior-point iterations.
    method : str
        The method that solved it: ``"fast"``, ``"highs"`` or ``"highs-simplex"``.
    seconds : float
        Wall time of the solve.
    """

    x: np.ndarray
    objective: float
    status: str
    iterations: int
    method: str
    seconds: float


def _as_matrix(A):
    if sp.issparse(A):
        A = sp.csr_matrix(A, dtype=np.float64, copy=True)
        if A.ndim != 2:
            raise InvalidInputError(f"A must be a 2-D matrix, got {A.ndim} dimensions")
        A.sum_duplicates()
        A.eliminate_zeros()     # an explicit zero involves no unknown (as in a dense A)
        data = A.data
    else:
        A = np.array(A, dtype=np.float64, copy=True)
        if A.ndim != 2:
            raise InvalidInputError(f"A must have shape (m, n), got {A.shape}")
        data = A
        A = sp.csr_matrix(A)
    if not np.all(np.isfinite(data)):
        raise InvalidInputError("A must be finite, got NaN or infinite entries; "
                                "drop those rows or give them weight 0 with finite values")
    return A


def _check_inputs(A, b, w, x0):
    A = _as_matrix(A)
    m, n = A.shape
    b = check_shape(np.array(b, dtype=np.float64, copy=True), (m,), "b")
    if w is None:
        w = np.ones(m)
    w = check_shape(np.array(w, dtype=np.float64, copy=True), (m,), "w")
    for name, arr in (("b", b), ("w", w)):
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"{name} must be finite, got NaN or infinite values")
    if m and w.min() < 0:
        raise InvalidInputError(f"w must be >= 0, got min {w.min():.6g}; "
                                f"clip the weights with np.clip(w, 0, None)")
    if x0 is not None:
        x0 = check_shape(np.array(x0, dtype=np.float64, copy=True), (n,), "x0")
        if not np.all(np.isfinite(x0)):
            raise InvalidInputError("x0 must be finite, got NaN or infinite values")
    return A, b, w, x0


def l1_objective(A, b, w, x):
    """Weighted L1 residual ``sum_k w_k |(A x - b)_k|``.

    Parameters
    ----------
    A : scipy.sparse matrix or ndarray of shape (m, n)
    b : ndarray of shape (m,)
    w : ndarray of shape (m,) or None
        Weights ``>= 0``; None means all ones.
    x : ndarray of shape (n,)

    Returns
    -------
    float

    Raises
    ------
    InvalidInputError
        On mismatched shapes or a negative weight.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.l1 import l1_objective
    >>> l1_objective(np.eye(2), [1.0, 2.0], [1.0, 3.0], [0.0, 0.0])
    7.0
    """
    if not sp.issparse(A):
        A = np.asarray(A, dtype=np.float64)     # a nested list too
    if len(A.shape) != 2:
        raise InvalidInputError(f"A must have shape (m, n), got {A.shape}")
    m, n = A.shape
    x = check_shape(np.asarray(x, dtype=np.float64), (n,), "x")
    b = check_shape(np.asarray(b, dtype=np.float64), (m,), "b")
    w = np.ones(m) if w is None else check_shape(np.asarray(w, dtype=np.float64), (m,), "w")
    if m and w.min() < 0:
        raise InvalidInputError(f"w must be >= 0, got min {w.min():.6g}")
    return float(w @ np.abs(A @ x - b))


def solve_weighted_l1(A, b, w=None, *, method="fast", x0=None, tol=1e-6, max_iter=200,
                      nonneg=False, ridge=0.0):
    """Minimise ``sum_k w_k |(A x - b)_k| + ridge * ||x||_1`` (optionally with ``x >= 0``).

    Parameters
    ----------
    A : scipy.sparse matrix or ndarray of shape (m, n)
        Design matrix (float; converted to CSR float64, not modified).
    b : ndarray of shape (m,)
        Targets.
    w : ndarray of shape (m,), optional
        Weights ``>= 0`` (default all 1).  Rows of weight 0 are ignored.
    method : {"fast", "highs", "highs-simplex"}
        ``"fast"``: sparse interior point; ``"highs"``: exact LP in HiGHS
        (interior point with crossover, for large sparse problems such as the
        MRFs); ``"highs-simplex"``: the same LP with HiGHS's dual simplex,
        several times faster on small dense regressions (a few thousand rows
        of a few hundred dense columns: measured 2.3 s against 14.5 s on
        5000 x 647 nonnegative fits) and much slower on the MRFs.
    x0 : ndarray of shape (n,), optional
        Initial guess (``"fast"`` starts its dual from it).  Unknowns that no
        weighted row involves keep ``x0`` (0 without it) with both methods.
    tol : float
        ``"fast"`` stops when ``objective - dual bound <= tol * objective``.
    max_iter : int
        Limit on interior-point iterations (``"fast"`` and ``"highs"``;
        ``"highs-simplex"`` has HiGHS's own simplex limit).
    nonneg : bool
        Constrain ``x >= 0``.
    ridge : float
        Weight ``>= 0`` of an L1 penalty ``ridge * ||x||_1`` (an extra row
        ``x_j = 0`` of weight ``ridge`` per unknown); use a tiny value such as
        ``1e-9 * w.sum() / n`` to pick a small solution when ``A`` is rank
        deficient.

    Returns
    -------
    L1Result

    Raises
    ------
    InvalidInputError
        On wrong shapes, non-finite values, negative weights, or bad options.
    SolverError
        If the solver does not reach an optimum (``.status`` has the reason,
        HiGHS's model status string for ``"highs"``).
    DependencyNotInstalled
        If ``method="highs"`` and highspy is missing.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core.l1 import solve_weighted_l1

    A robust line fit: the gross outlier at x = 3 is ignored.

    >>> t = np.arange(5.0)
    >>> A = np.stack([t, np.ones(5)], axis=1)
    >>> y = 2 * t + 1
    >>> y[3] = 40.0
    >>> res = solve_weighted_l1(A, y)
    >>> np.round(res.x, 4)
    array([2., 1.])
    """
    start = time.perf_counter()
    if method not in METHODS:
        raise InvalidInputError(f"method must be one of {METHODS}, got {method!r}")
    from make3d.core._checks import check_number

    tol = check_number(tol, "tol", low=0, low_open=True)
    max_iter = check_number(max_iter, "max_iter", low=1, integer=True)
    ridge = check_number(ridge, "ridge", low=0)
    A, b, w, x0 = _check_inputs(A, b, w, x0)
    m, n = A.shape
    if ridge > 0 and n:
        A = sp.vstack([A, sp.identity(n, format="csr")], format="csr")
        b = np.concatenate([b, np.zeros(n)])
        w = np.concatenate([w, np.full(n, float(ridge))])

    # Rows of weight 0 do not matter; all-zero rows are a constant.
    row_nnz = np.diff(A.indptr)
    keep = (w > 0) & (row_nnz > 0)
    const = float(w[~keep] @ np.abs(b[~keep]))
    Ak, br, wr = A[keep], b[keep], w[keep]
    Ar = Ak
    used = np.zeros(n, dtype=bool)
    used[Ak.indices] = True
    x = np.zeros(n) if x0 is None else x0.copy()
    if nonneg:
        x = np.maximum(x, 0.0)
    if used.any():
        Ar = Ar[:, used]
        x0r = x[used]
        if method in ("highs", "highs-simplex"):
            xr, iters = _solve_highs(Ar, br, wr, nonneg=nonneg, max_iter=int(max_iter),
                                     simplex=method == "highs-simplex")
        else:
            xr, iters = _solve_ipm(Ar, br, wr, x0r, nonneg=nonneg, tol=float(tol),
                                   max_iter=int(max_iter))
        x[used] = xr
    else:
        iters = 0
    objective = float(wr @ np.abs(Ak @ x - br)) + const if keep.any() else const
    return L1Result(x=x, objective=objective, status="optimal", iterations=int(iters),
                    method=method, seconds=time.perf_counter() - start)


# ----------------------------------------------------------------------------- HiGHS

def _new_highs():
    try:
        import highspy
    except ImportError:
        raise DependencyNotInstalled(
            'method="highs" needs highspy; install it with pip install highspy') from None
    # The Python wrapper's constructor prints a banner on stdout through its
    # logging callbacks; the core class does not, and has all we need.
    core = getattr(getattr(highspy, "_core", None), "_Highs", None)
    h = core() if core is not None else highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("log_to_console", False)
    return highspy, h


def _solve_highs(A, b, w, *, nonneg, max_iter, simplex=False):
    highspy, h = _new_highs()
    m, n = A.shape
    h.setOptionValue("threads", 1)
    h.setOptionValue("random_seed", HIGHS_SEED)
    if simplex:
        h.setOptionValue("solver", "simplex")
    else:
        h.setOptionValue("solver", "ipm")
        h.setOptionValue("run_crossover", "on")
        h.setOptionValue("ipm_iteration_limit", int(max_iter))
    E = sp.csc_matrix(A.T)                      # (n, m): one column per L1 term
    E.sort_indices()
    inf = highspy.kHighsInf
    lp = highspy.HighsLp()
    lp.num_col_ = m
    lp.num_row_ = n
    lp.col_cost_ = -b
    lp.col_lower_ = -w
    lp.col_upper_ = w
    lp.row_lower_ = np.full(n, -inf) if nonneg else np.zeros(n)
    lp.row_upper_ = np.zeros(n)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.num_col_ = m
    lp.a_matrix_.num_row_ = n
    lp.a_matrix_.start_ = E.indptr.astype(np.int32)
    lp.a_matrix_.index_ = E.indices.astype(np.int32)
    lp.a_matrix_.value_ = E.data
    h.passModel(lp)
    h.run()
    status = h.getModelStatus()
    text = h.modelStatusToString(status)
    if status != highspy.HighsModelStatus.kOptimal:
        raise SolverError(f"HiGHS did not find the optimum: {text}; raise max_iter "
                          f"(now {max_iter}) or check the problem's scaling", status=text)
    x = -np.asarray(h.getSolution().row_dual, dtype=np.float64)
    if nonneg:
        x = np.maximum(x, 0.0)
    info = h.getInfo()
    return x, int(info.simplex_iteration_count if simplex else info.ipm_iteration_count)


# ----------------------------------------------------------------------------- sparse Cholesky
#
# A supernodal multifrontal Cholesky of ``A' diag(d) A + diag(e)`` for a fixed
# sparsity pattern: the fill-reducing ordering and the symbolic analysis are
# done once per solve; every interior-point iteration only runs `chol_numeric`
# (which assembles the normal matrix straight from the rows of A) and
# `chol_solve` (compiled, in :mod:`make3d.core._l1_kernels`).  Pivots that vanish (rank-deficient A, or unknowns pushed to a
# bound) are replaced by a huge value, which sets that component of the solution
# to zero: the usual treatment of dependent rows in interior-point methods.

#: Amalgamate small supernodes (fewer, larger dense fronts).
_RELAX = True
#: Largest nonzero count (and dimension) the kernels' int32 index arrays address.
_MAX_INDEX = 2**31 - 1


def _index32(a):
    """An index array of ``A`` (scipy's indptr/indices) as C-contiguous int32."""
    a = np.asarray(a)
    if a.dtype != np.int32:
        if a.size and int(a.max()) > _MAX_INDEX:
            raise InvalidInputError(f"the problem has more than {_MAX_INDEX} nonzeros or "
                                    f"unknowns; the fast solver addresses at most that many")
        a = a.astype(np.int32)
    return np.ascontiguousarray(a)


def _indices32(M):
    """(indptr, indices, data) of a CSR/CSC matrix, index arrays int32, data float64."""
    return _index32(M.indptr), _index32(M.indices), np.ascontiguousarray(M.data, np.float64)


def _fill_reducing_order(C):
    """Column order of ``A`` (given as CSC ``C``, sorted) for a Cholesky of ``A' D A``.

    Columns with the same row pattern (the three unknowns of a plane) are
    merged into one node, the node graph is ordered by SuperLU's minimum
    degree on ``B + B'`` and expanded back.  Patterns are told apart by a
    64-bit hash; were two different ones to collide, their node would take the
    first column's pattern: a worse order, never a wrong factorisation.
    """
    import scipy.sparse.linalg as spl
    n = C.shape[1]
    nnz = np.diff(C.indptr)
    key = (C.indices.astype(np.uint64) + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
    key ^= key >> np.uint64(31)
    h = np.zeros(n, dtype=np.uint64)
    nonempty = nnz > 0
    if C.indices.size:
        h[nonempty] = np.add.reduceat(key, C.indptr[:-1][nonempty])
    h ^= nnz.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
    _, first, group = np.unique(h, return_index=True, return_inverse=True)
    group = group.ravel()
    # The node graph: nodes meet where their columns share a row.  One column stands
    # for its node (the first; the others have its pattern), as a 0/1 matrix; nodes
    # are numbered as np.unique sorts the hashes.
    Ac = C[:, first]
    Ac = sp.csc_matrix((np.ones(Ac.nnz), Ac.indices, Ac.indptr), shape=Ac.shape)
    B = Ac.T @ Ac                              # CSR of a symmetric matrix: also its CSC
    B = sp.csc_matrix((B.data, B.indices, B.indptr), shape=B.shape)
    B.sort_indices()
    # diagonally dominant values (SuperLU's ordering uses only the pattern): -1 off
    # the diagonal, the column's count on it; an empty node gets a diagonal of its own
    count = np.diff(B.indptr)
    col = np.repeat(np.arange(B.shape[1]), count)
    B.data = np.where(B.indices == col, count[col].astype(np.float64), -1.0)
    if (count == 0).any():
        B = (B + sp.diags((count == 0).astype(np.float64))).tocsc()
    lu = spl.splu(B, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                  options=dict(SymmetricMode=True))
    rank = np.asarray(lu.perm_c)              # new position of each node
    return np.lexsort((np.arange(n), rank[group]))


class _NormalCholesky:
    """Factorise and solve ``(A' diag(d) A + diag(e)) y = r`` for a fixed ``A`` (CSR).

    ``d`` is indexed by the rows of ``A[row_order]``: callers put their rows in
    that order (it makes the assembly cache friendly).  With ``keep_rows`` that
    reordered matrix is kept as ``ordered_A``, for a caller that needs it too.
    """

    def __init__(self, A, *, keep_rows=False):
        m, n = A.shape
        self.n = n
        C = sp.csc_matrix(A)
        C.sort_indices()
        perm = _fill_reducing_order(C)
        inv = np.empty(n, np.int64)
        inv[perm] = np.arange(n)
        parent = _k.etree(n, _index32(A.indptr), _index32(A.indices), _index32(C.indptr),
                          _index32(C.indices), inv, np.ascontiguousarray(perm, np.int64))
        post = _k.postorder(parent)
        # Relabel the tree for the postordered columns (same fill, and the
        # update matrices of the multifrontal method then form a stack).
        inv_post = np.empty(n, np.int64)
        inv_post[post] = np.arange(n)
        old_parent = parent[post]
        parent = np.where(old_parent >= 0, inv_post[np.maximum(old_parent, 0)], -1)
        perm = perm[post]
        # Rows in the order of their last eliminated column (measured ~7% faster
        # assembly than the caller's order, ~50% faster than the first column).
        inv[perm] = np.arange(n)
        cols = np.append(inv[A.indices], -1)            # sentinel: reduceat of empty rows
        last = np.maximum.reduceat(cols, A.indptr[:-1])
        last[np.diff(A.indptr) == 0] = n
        self.row_order = np.argsort(last, kind="stable")
        rows = A[self.row_order]
        #: ``A[row_order]`` (CSR) with ``keep_rows``, else None
        self.ordered_A = rows if keep_rows else None
        ap, at = self._permuted(rows, perm)
        lp, li = _k.col_structure(n, *ap[:2], *at, parent)
        (self.sn_start, self.rp, self.rows, self.relpos, self.loff, self.chp, self.ch,
         stack_max, front_max) = _k.supernodes(n, parent, lp, li, _RELAX)
        self.perm = perm
        self.ap, self.at = ap, at
        self.lx = np.zeros(self.loff[-1])
        self.stack = np.zeros(stack_max)
        self.front = np.zeros(front_max * front_max)
        self.rel = np.zeros(n, np.int64)
        self.nnz_l = int(lp[-1])

    @staticmethod
    def _permuted(A, perm):
        """Rows of ``A[:, perm]`` (sorted) and its columns, with each column
        entry's position in the rows (index arrays in scipy's dtype)."""
        n = A.shape[1]
        inv = np.empty(n, A.indices.dtype)
        inv[perm] = np.arange(n, dtype=A.indices.dtype)
        Ap = sp.csr_matrix((A.data.copy(), inv[A.indices], A.indptr.copy()), shape=A.shape)
        Ap.sort_indices()
        pos = sp.csr_matrix((np.arange(Ap.nnz, dtype=Ap.indices.dtype), Ap.indices, Ap.indptr),
                            shape=A.shape)
        pos_t = pos.T.tocsr()
        pos_t.sort_indices()
        ap = _indices32(Ap)
        at = (_index32(pos_t.indptr), _index32(pos_t.indices), _index32(pos_t.data))
        return ap, at

    def factor(self, d, e):
        """Factorise for row weights ``d`` (m,) and diagonal ``e`` (n,); returns #zero pivots."""
        return _k.chol_numeric(self.sn_start, self.rp, self.rows, self.relpos, self.loff,
                             self.chp, self.ch,
                             *self.ap, *self.at, d, np.ascontiguousarray(e[self.perm], np.float64), self.lx, self.stack,
                             self.front, self.rel)

    def solve(self, r):
        y = np.asarray(r, np.float64)[self.perm]
        _k.chol_solve(self.sn_start, self.rp, self.rows, self.loff, self.lx, y)
        out = np.empty_like(y)
        out[self.perm] = y
        return out


# ----------------------------------------------------------------------------- interior point
#
# The LP solved is the dual of the L1 problem with the dual variable shifted
# into a box, v = u + w:
#
#     min -b'v   s.t.   A'v (+ g) = A'w,   0 <= v <= 2w   (, g >= 0 if nonneg)
#
# with slacks su = 2w - v, reduced costs z, zeta >= 0 (for v >= 0, v <= 2w),
# zg >= 0 (for g), and multipliers y of the equality rows; x = -y.  The dual
# feasibility row reads  A y + z - zeta = -b,  i.e.  z - zeta = A x - b.  The
# kernels (``ipm_*`` in :mod:`make3d.core._l1_kernels`) fuse the length-m vector
# work of one iteration into single passes over the rows of A.

#: Fraction of the distance to the boundary that an interior-point step takes.
_STEP_FRACTION = 0.995


def _step_to_bound(x, dx):
    """Largest a in (0, 1] with x + a * dx >= 0 (x > 0), for short vectors."""
    neg = dx < 0
    if not neg.any():
        return 1.0
    return min(1.0, float(np.min(-x[neg] / dx[neg])))


def _solve_ipm(A, b, w, x0, *, nonneg, tol, max_iter):
    """Primal-dual interior point for ``min w'|Ax - b|`` (optionally ``x >= 0``).

    Every iteration factorises the normal matrix ``A' D A (+ diag(g / zg))``
    once and takes a Mehrotra predictor-corrector step (Gondzio's extra
    centrality correctors were tried: they saved iterations but not time).
    Returns ``(x, iterations)``.

    Newton system, with complementarity right sides r1 (for v z), r2 (for
    su zeta) and r3 (for g zg)::

        A'dv + dg = rp,   A dy + dz - dzeta = rd,   dy + dzg = rdg,
        z dv + v dz = r1,   -zeta dv + su dzeta = r2,   zg dg + g dzg = r3.
    """
    m, n = A.shape
    chol = _NormalCholesky(A, keep_rows=True)
    A = chol.ordered_A
    b = b[chol.row_order]
    w = w[chol.row_order]
    A.sort_indices()
    At = sp.csr_matrix(A.T)
    At.sort_indices()
    ap = _indices32(A)
    at = _indices32(At)
    f = At @ w
    p0 = float(w @ np.abs(b))                      # objective at x = 0
    x = x0.copy()
    r = A @ x - b
    # A centred start: u = 0 in the middle of its box (primal feasible), and
    # z - zeta = A x0 - b exactly (dual feasible), both kept away from zero.
    delta = max(float(np.mean(np.abs(r))), 1e-12 * (1.0 + float(np.abs(b).max())))
    v = w.copy()
    su = w.copy()
    z = np.maximum(r, 0.0) + delta
    zeta = np.maximum(-r, 0.0) + delta
    y = -x
    if nonneg:
        g = 1e-2 * (np.abs(At) @ w) + 1e-12
        zg = np.maximum(x, 0.0) + 1e-2 * max(1.0, float(np.abs(x).max(initial=0.0)))
    else:
        g = zg = np.zeros(0)
    ncomp = 2 * m + g.size
    e = np.zeros(n)
    floor = 1e-3 * p0
    rd, d, h, dh, r1, r2, iv, isu = (np.empty(m) for _ in range(8))
    rp, rhs = np.empty(n), np.empty(n)
    bufs = [(np.empty(m), np.empty(m), np.empty(m)) for _ in range(2)]
    zero_g = np.zeros(0)
    gap = primal = np.inf

    def direction(r3, out):
        """Newton direction for the complementarity right sides r1, r2 (buffers), r3."""
        _k.ipm_rhs(*at, r1, r2, iv, isu, d, rd, rp, h, dh, rhs)
        if nonneg:
            hg = r3 / g - rdg
            dy = chol.solve(rhs - dg * hg)
        else:
            dy = chol.solve(rhs)
        a_p, a_d = _k.ipm_back(*ap, dy, h, d, r1, r2, v, su, iv, isu, z, zeta, *out)
        if nonneg:
            dgg = dg * (dy + hg)
            dzg = (r3 - zg * dgg) / g
            a_p = min(a_p, _step_to_bound(g, dgg))
            a_d = min(a_d, _step_to_bound(zg, dzg))
        else:
            dgg = dzg = zero_g
        return [dy, dgg, dzg], a_p, a_d

    for it in range(max_iter + 1):
        x = np.maximum(-y, 0.0) if nonneg else -y
        primal, dual, comp = _k.ipm_residuals(*ap, *at, b, w, f, y, x, v, su, z, zeta, g,
                                            rd, rp, d, iv, isu)
        gap = primal - dual
        if not np.isfinite(gap):
            raise SolverError("the interior-point method broke down (non-finite iterates); "
                              'try method="highs"', status="numerical failure")
        if gap <= tol * max(primal, floor):
            return x, it
        if it == max_iter:
            break
        mu = (comp + g @ zg) / ncomp
        rdg = -y - zg if nonneg else zero_g
        dg = g / zg if nonneg else zero_g
        if nonneg:
            e = dg
        chol.factor(d, e)
        # Predictor (affine scaling).
        np.multiply(v, z, out=r1)
        np.negative(r1, out=r1)
        np.multiply(su, zeta, out=r2)
        np.negative(r2, out=r2)
        aff, main = bufs
        small, a_p, a_d = direction(-g * zg, aff)
        dy, dgg, dzg = small
        mu_aff = (_k.ipm_products(v, su, z, zeta, *aff, a_p, a_d)
                  + float((g + a_p * dgg) @ (zg + a_d * dzg))) / ncomp
        sigma = min(1.0, (mu_aff / mu) ** 3)
        target = sigma * mu
        # Mehrotra's corrector.
        _k.ipm_corrector_rhs(v, su, z, zeta, *aff, target, r1, r2)
        r3 = target - g * zg - dgg * dzg
        small, a_p, a_d = direction(r3, main)
        a_p *= _STEP_FRACTION
        a_d *= _STEP_FRACTION
        _k.ipm_update(a_p, a_d, v, su, z, zeta, *main)
        y = y + a_d * small[0]
        if nonneg:
            g = g + a_p * small[1]
            zg = zg + a_d * small[2]
        log.debug("ipm %d: primal %.9g gap %.3g mu %.3g steps %.3f %.3f",
                  it, primal, gap, mu, a_p, a_d)
    raise SolverError(f"the interior-point method did not converge in {max_iter} iterations "
                      f"(relative gap {gap / max(primal, floor, 1e-300):.3g} > tol {tol:g}); "
                      f"raise max_iter or tol", status="iteration limit")
