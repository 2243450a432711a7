"""Tests of make3d.core.l1: weighted L1 minimisation with the fast IPM and with HiGHS."""

import numpy as np
import pytest
import scipy.sparse as sp

from make3d.core import l1
from make3d.core.l1 import METHODS, L1Result, l1_objective, solve_weighted_l1
from make3d.errors import InvalidInputError, SolverError


def _random_sparse_problem(seed, m=400, n=60, density=0.05):
    """A random sparse L1 problem with gross outliers and some zero weights."""
    rng = np.random.default_rng(seed)
    A = sp.random(m, n, density=density, random_state=rng, format="csr")
    A = sp.vstack([A, sp.identity(n, format="csr")], format="csr")   # every column used
    x_true = rng.standard_normal(n)
    b = A @ x_true + 0.01 * rng.standard_normal(A.shape[0])
    bad = rng.random(b.size) < 0.2
    b[bad] += rng.normal(0, 5, bad.sum())
    w = rng.uniform(0.1, 2.0, b.size)
    w[rng.random(b.size) < 0.05] = 0.0
    return A, b, w


@pytest.mark.parametrize("method", METHODS)
def test_line_fit_ignores_gross_outliers(method):
    rng = np.random.default_rng(3)
    t = np.linspace(0, 10, 50)
    y = 2.5 * t - 1.0
    out = rng.choice(50, 10, replace=False)            # 20% gross outliers
    y[out] += rng.uniform(20, 60, 10) * rng.choice([-1, 1], 10)
    A = np.stack([t, np.ones_like(t)], axis=1)
    res = solve_weighted_l1(A, y, method=method)
    np.testing.assert_allclose(res.x, [2.5, -1.0], atol=1e-6)
    assert res.status == "optimal"
    assert res.method == method
    assert res.objective == pytest.approx(l1_objective(A, y, None, res.x))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_matches_highs_on_random_sparse(seed):
    A, b, w = _random_sparse_problem(seed)
    fast = solve_weighted_l1(A, b, w, method="fast")
    exact = solve_weighted_l1(A, b, w, method="highs")
    assert fast.objective == pytest.approx(exact.objective, rel=1e-5)
    assert fast.objective >= exact.objective * (1 - 1e-9)
    assert fast.iterations > 0 and exact.iterations > 0


@pytest.mark.parametrize("method", METHODS)
def test_nonneg_known_answer(method):
    A = np.eye(3)
    b = np.array([1.0, -2.0, 3.0])
    res = solve_weighted_l1(A, b, method=method, nonneg=True)
    np.testing.assert_allclose(res.x, [1.0, 0.0, 3.0], atol=1e-7)
    assert res.objective == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_nonneg_fast_matches_highs(seed):
    A, b, w = _random_sparse_problem(seed, m=300, n=40)
    fast = solve_weighted_l1(A, b, w, nonneg=True)
    exact = solve_weighted_l1(A, b, w, method="highs", nonneg=True)
    assert np.all(fast.x >= 0) and np.all(exact.x >= 0)
    assert fast.objective == pytest.approx(exact.objective, rel=1e-5)
    free = solve_weighted_l1(A, b, w, method="highs")
    assert exact.objective >= free.objective - 1e-9


def test_sparse_and_dense_inputs_agree():
    A, b, w = _random_sparse_problem(5, m=200, n=20)
    r_sparse = solve_weighted_l1(A, b, w)
    r_dense = solve_weighted_l1(A.toarray(), b, w)
    assert r_sparse.objective == pytest.approx(r_dense.objective, rel=1e-9)


def test_inputs_are_not_modified():
    A, b, w = _random_sparse_problem(6, m=100, n=10)
    A0, b0, w0 = A.copy(), b.copy(), w.copy()
    solve_weighted_l1(A, b, w, x0=np.ones(10))
    assert (A != A0).nnz == 0
    np.testing.assert_array_equal(b, b0)
    np.testing.assert_array_equal(w, w0)


@pytest.mark.parametrize("method", METHODS)
def test_unweighted_columns_keep_x0(method):
    # Column 2 only appears in a row of weight 0: it is undetermined.
    A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    b = np.array([1.0, 2.0, 3.0])
    w = np.array([1.0, 1.0, 0.0])
    res = solve_weighted_l1(A, b, w, method=method, x0=np.array([0.0, 0.0, 7.0]))
    np.testing.assert_allclose(res.x, [1.0, 2.0, 7.0], atol=1e-7)
    res = solve_weighted_l1(A, b, w, method=method)
    assert res.x[2] == 0.0


@pytest.mark.parametrize("method", METHODS)
def test_rank_deficient_is_solved(method):
    # Two identical columns: any split of the sum is optimal.
    rng = np.random.default_rng(0)
    a = rng.standard_normal(30)
    A = np.stack([a, a, rng.standard_normal(30)], axis=1)
    b = A @ np.array([1.0, 1.0, -1.0])
    res = solve_weighted_l1(A, b, method=method)
    assert res.objective == pytest.approx(0.0, abs=1e-6)
    assert res.x[0] + res.x[1] == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_ridge_is_an_l1_penalty(method):
    # min |x - 1| + 2 |x|: the penalty wins, x = 0, objective 1.
    res = solve_weighted_l1(np.ones((1, 1)), [1.0], method=method, ridge=2.0)
    assert res.x[0] == pytest.approx(0.0, abs=1e-6)
    assert res.objective == pytest.approx(1.0, abs=1e-6)
    # A tiny ridge does not change a well-posed fit.
    res = solve_weighted_l1(np.ones((3, 1)), [1.0, 1.0, 5.0], method=method, ridge=1e-9)
    assert res.x[0] == pytest.approx(1.0, abs=1e-6)


def test_all_weights_zero():
    res = solve_weighted_l1(np.ones((2, 2)), [1.0, 2.0], [0.0, 0.0], x0=[3.0, 4.0])
    np.testing.assert_array_equal(res.x, [3.0, 4.0])
    assert res.objective == 0.0 and res.iterations == 0


def test_exact_fit_objective_zero():
    rng = np.random.default_rng(1)
    A = sp.random(200, 30, density=0.1, random_state=rng, format="csr") + sp.vstack(
        [sp.identity(30), sp.csr_matrix((170, 30))])
    x = rng.standard_normal(30)
    res = solve_weighted_l1(A, A @ x)
    np.testing.assert_allclose(res.x, x, atol=1e-6)
    assert res.objective < 1e-6


def test_fast_raises_when_max_iter_exhausted():
    A, b, w = _random_sparse_problem(0)
    with pytest.raises(SolverError, match="did not converge in 2 iterations") as info:
        solve_weighted_l1(A, b, w, max_iter=2)
    assert info.value.status == "iteration limit"


def test_highs_raises_with_its_status():
    A, b, w = _random_sparse_problem(0)
    with pytest.raises(SolverError, match="HiGHS did not find the optimum") as info:
        solve_weighted_l1(A, b, w, method="highs", max_iter=1)
    assert info.value.status == "Iteration limit reached"


def test_tolerance_controls_the_gap():
    A, b, w = _random_sparse_problem(4)
    exact = solve_weighted_l1(A, b, w, method="highs").objective
    loose = solve_weighted_l1(A, b, w, tol=1e-2)
    tight = solve_weighted_l1(A, b, w, tol=1e-8)
    assert exact <= loose.objective <= exact * (1 + 1e-2)
    assert tight.objective == pytest.approx(exact, rel=1e-7)
    assert loose.iterations < tight.iterations


def test_result_fields():
    res = solve_weighted_l1(np.eye(2), [1.0, 2.0])
    assert isinstance(res, L1Result)
    assert res.x.dtype == np.float64 and res.x.shape == (2,)
    assert isinstance(res.objective, float) and res.seconds >= 0


def test_l1_objective():
    A = sp.csr_matrix(np.array([[1.0, 2.0], [0.0, 1.0]]))
    assert l1_objective(A, [1.0, 1.0], [2.0, 3.0], [1.0, 1.0]) == pytest.approx(2 * 2 + 0)
    assert l1_objective(A, [0.0, 0.0], None, [1.0, -1.0]) == pytest.approx(2.0)
    with pytest.raises(InvalidInputError, match="x must have shape"):
        l1_objective(A, [0.0, 0.0], None, [1.0])


@pytest.mark.parametrize("kwargs, match", [
    (dict(A=np.ones(3), b=np.ones(3)), "A must have shape"),
    (dict(A=np.ones((3, 2)), b=np.ones(4)), "b must have shape"),
    (dict(A=np.ones((3, 2)), b=np.ones(3), w=np.ones(2)), "w must have shape"),
    (dict(A=np.ones((3, 2)), b=np.ones(3), w=-np.ones(3)), "w must be >= 0"),
    (dict(A=np.ones((3, 2)), b=np.array([1.0, np.nan, 1.0])), "b must be finite"),
    (dict(A=np.full((3, 2), np.inf), b=np.ones(3)), "A must be finite"),
    (dict(A=np.ones((3, 2)), b=np.ones(3), x0=np.ones(3)), "x0 must have shape"),
    (dict(A=np.ones((3, 2)), b=np.ones(3), method="simplex"), "method must be one of"),
    (dict(A=np.ones((3, 2)), b=np.ones(3), tol=0.0), "tol must be a finite number > 0"),
    (dict(A=np.ones((3, 2)), b=np.ones(3), tol="a"), "tol must be a finite number"),
    (dict(A=np.ones((3, 2)), b=np.ones(3), max_iter=0), "max_iter must be a whole number >= 1"),
    (dict(A=np.ones((3, 2)), b=np.ones(3), ridge=-1.0), "ridge must be"),
])
def test_bad_inputs_raise(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        solve_weighted_l1(**kwargs)


def test_cholesky_solves_normal_equations():
    # The sparse Cholesky against scipy, including a zero pivot (empty column
    # weight) that must give a zero component instead of failing.
    rng = np.random.default_rng(2)
    A = sp.random(300, 40, density=0.08, random_state=rng, format="csr")
    A = sp.vstack([A, sp.identity(40, format="csr")], format="csr")
    chol = l1._NormalCholesky(A)
    A = A[chol.row_order]                               # the row order d refers to
    d = rng.uniform(0.01, 10.0, A.shape[0])
    e = rng.uniform(0.0, 1.0, 40)
    chol.factor(d, e)
    r = rng.standard_normal(40)
    N = (A.T @ sp.diags(d) @ A + sp.diags(e)).toarray()
    np.testing.assert_allclose(N @ chol.solve(r), r, atol=1e-9)
    d0 = d.copy()
    d0[A.getcol(7).nonzero()[0]] = 0.0                  # column 7 loses all weight
    e0 = e.copy()
    e0[7] = 0.0
    assert chol.factor(d0, e0) == 1
    y = chol.solve(r)
    assert y[7] == pytest.approx(0.0, abs=1e-30)
    keep = np.arange(40) != 7
    N0 = (A.T @ sp.diags(d0) @ A + sp.diags(e0)).toarray()
    np.testing.assert_allclose((N0 @ y)[keep], r[keep], atol=1e-9)


def test_fill_reducing_order_keeps_planes_together_and_cuts_fill(monkeypatch):
    # a plane MRF (3 unknowns per superpixel, same rows) with two empty columns appended:
    # the order is a permutation, each plane's columns stay adjacent, and the Cholesky
    # fills in less than in the natural order (there, and on a grid)
    from make3d.core.mrf_plane import build_system, synthetic_plane_problem

    mrf, _ = synthetic_plane_problem(300, 5, rng=4)
    M = build_system(mrf)[0]
    A = sp.hstack([M, sp.csr_matrix((M.shape[0], 2))], format="csr")
    n = A.shape[1]
    C = sp.csc_matrix(A)
    C.sort_indices()
    perm = l1._fill_reducing_order(C)
    assert np.array_equal(np.sort(perm), np.arange(n))
    plane = perm[perm < n - 2] // 3
    starts = np.flatnonzero(np.r_[True, plane[1:] != plane[:-1]])
    assert len(starts) == 300 and np.all(np.diff(np.r_[starts, len(plane)]) == 3)
    # and a grid's smoothness operator, every column its own pattern (the point-wise MRF)
    idx = np.arange(30 * 40).reshape(30, 40)
    a = np.r_[idx[:, :-1].ravel(), idx[:-1, :].ravel()]
    b = np.r_[idx[:, 1:].ravel(), idx[1:, :].ravel()]
    D = sp.csr_matrix((np.r_[np.ones(a.size), -np.ones(a.size)],
                       (np.r_[np.arange(a.size), np.arange(a.size)], np.r_[a, b])))
    G = sp.vstack([sp.identity(1200, format="csr"), D], format="csr")
    ours = [l1._NormalCholesky(M).nnz_l for M in (A, G)]
    monkeypatch.setattr(l1, "_fill_reducing_order", lambda C: np.arange(C.shape[1]))
    natural = [l1._NormalCholesky(M).nnz_l for M in (A, G)]
    assert ours[0] < 0.7 * natural[0] and ours[1] < 0.5 * natural[1]


@pytest.mark.parametrize("nonneg", [False, True])
def test_simplex_matches_interior_point_on_dense_regression(nonneg):
    # the point-wise model's scale fits: tall, dense, a few hundred columns
    rng = np.random.default_rng(3)
    A = rng.random((600, 40))
    b = A @ np.abs(rng.normal(size=40)) + rng.laplace(scale=0.1, size=600)
    w = rng.random(600) + 0.5
    ipm = solve_weighted_l1(A, b, w, method="highs", nonneg=nonneg)
    spx = solve_weighted_l1(A, b, w, method="highs-simplex", nonneg=nonneg)
    assert spx.method == "highs-simplex" and spx.iterations > 0
    assert spx.objective == pytest.approx(ipm.objective, rel=1e-9)
    if nonneg:
        assert (spx.x >= 0).all()


@pytest.mark.parametrize("method", ["fast", "highs"])
def test_an_unknown_with_only_explicit_zeros_keeps_x0(method):
    # a sparse column that holds only stored zeros involves no row, as in a dense A
    rng = np.random.default_rng(5)
    A = rng.normal(size=(60, 5))
    b = A @ np.arange(5.0) + 0.1 * rng.laplace(size=60)
    Ae = sp.csr_matrix(np.c_[A, np.ones(60)])
    Ae.data[Ae.indices == 5] = 0.0
    res = solve_weighted_l1(Ae, b, x0=np.arange(6.0), method=method)
    assert res.x[5] == 5.0
    np.testing.assert_allclose(res.x[:5], np.arange(5.0), atol=0.1)
