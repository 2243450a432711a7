"""Tests of make3d.core.mrf_plane: the plane-parameter MRF, its system and its MAP solve."""

import numpy as np
import pytest

from make3d.core.l1 import l1_objective
from make3d.core.mrf_plane import (SOLVERS, PlaneMRF, PlaneMRFResult, add_data_terms, add_pairs,
                                   build_system, initial_alpha, plane_mrf_objective,
                                   solve_plane_mrf, synthetic_plane_problem)
from make3d.errors import InvalidInputError


def _rays(n, rng, spread=0.5):
    v = np.column_stack([rng.uniform(-spread, spread, (n, 2)), np.ones(n)])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _exact_points(alpha, n, rng):
    """n unit rays and their exact ranges on the plane alpha."""
    rays = _rays(n, rng)
    return rays, 1.0 / (rays @ alpha)


@pytest.mark.parametrize("solver", SOLVERS)
def test_one_plane_exact_data_is_recovered(solver):
    rng = np.random.default_rng(0)
    alpha = np.array([0.02, -0.05, 0.1])                  # a tilted plane ~10 m away
    rays, d = _exact_points(alpha, 12, rng)
    mrf = add_data_terms(PlaneMRF.empty(1), np.zeros(12, int), rays, d, rng.uniform(0.5, 1, 12))
    res = solve_plane_mrf(mrf, solver=solver)
    assert isinstance(res, PlaneMRFResult)
    np.testing.assert_allclose(res.alpha, alpha[None], rtol=1e-6, atol=1e-9)
    assert res.objective == pytest.approx(0.0, abs=1e-6)
    assert res.alpha.dtype == np.float64 and res.solver == solver


@pytest.mark.parametrize("solver", SOLVERS)
def test_strong_coplanarity_gives_the_same_plane(solver):
    rng = np.random.default_rng(1)
    alpha = np.array([0.0, 0.05, 0.1])
    rays0, d0 = _exact_points(alpha, 10, rng)
    # Superpixel 1 has two noisy points only (under-determined on its own) ...
    rays1, d1 = _exact_points(alpha, 2, rng)
    d1 = d1 * np.array([1.3, 0.8])
    mrf = add_data_terms(PlaneMRF.empty(2), np.r_[np.zeros(10, int), np.ones(2, int)],
                         np.vstack([rays0, rays1]), np.r_[d0, d1], 1.0)
    # ... but strong co-planarity terms at three of its points tie it to superpixel 0.
    rays_c, d_c = _exact_points(alpha, 3, rng)
    mrf = add_pairs(mrf, [0, 0, 0], [1, 1, 1], rays_c, rays_c, d_c, 100.0)
    res = solve_plane_mrf(mrf, solver=solver)
    np.testing.assert_allclose(res.alpha[1], res.alpha[0], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(res.alpha[0], alpha, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("solver", SOLVERS)
def test_pair_weight_zero_decouples(solver):
    rng = np.random.default_rng(2)
    a0 = np.array([0.0, 0.0, 0.1])
    a1 = np.array([0.05, 0.0, 0.1])
    r0, d0 = _exact_points(a0, 8, rng)
    r1, d1 = _exact_points(a1, 8, rng)
    mrf = add_data_terms(PlaneMRF.empty(2), np.repeat([0, 1], 8), np.vstack([r0, r1]),
                         np.r_[d0, d1], 1.0)
    rays_c, d_c = _exact_points(a0, 6, rng)
    coupled = add_pairs(mrf, np.zeros(6, int), np.ones(6, int), rays_c, rays_c, d_c, 1e-3)
    decoupled = add_pairs(mrf, np.zeros(6, int), np.ones(6, int), rays_c, rays_c, d_c, 0.0)
    res = solve_plane_mrf(decoupled, solver=solver)
    np.testing.assert_allclose(res.alpha, np.stack([a0, a1]), rtol=1e-6, atol=1e-9)
    assert res.objective == pytest.approx(0.0, abs=1e-6)
    # With a (weak) weight the pair term costs something at the same planes.
    assert plane_mrf_objective(coupled, np.stack([a0, a1])) > 1e-4


@pytest.mark.parametrize("seed, K", [(0, 200), (1, 300), (2, 150)])
def test_fast_matches_highs_on_synthetic_scenes(seed, K):
    mrf, _ = synthetic_plane_problem(K, 8, rng=seed)
    fast = solve_plane_mrf(mrf)
    exact = solve_plane_mrf(mrf, solver="highs")
    assert fast.objective == pytest.approx(exact.objective, rel=1e-3)
    assert fast.objective >= exact.objective * (1 - 1e-9)
    assert fast.status == exact.status == "optimal"
    loose = solve_plane_mrf(mrf, tol=1e-3)
    assert loose.objective <= exact.objective * (1 + 1e-3)


def test_map_planes_are_close_to_the_truth():
    mrf, true_alpha = synthetic_plane_problem(300, 10, rng=4)
    res = solve_plane_mrf(mrf)
    assert res.objective <= plane_mrf_objective(mrf, true_alpha)
    # Range at each data point, MAP vs truth: the MRF removes most of the noise.
    d_map = 1.0 / np.einsum("ij,ij->i", mrf.data_ray, res.alpha[mrf.data_plane])
    d_true = 1.0 / np.einsum("ij,ij->i", mrf.data_ray, true_alpha[mrf.data_plane])
    rel = np.abs(d_map / d_true - 1.0)
    raw = np.abs(mrf.data_dhat / d_true - 1.0)
    assert np.median(rel) < 0.05
    assert np.median(rel) < 0.5 * np.median(raw)


def test_build_system_layout():
    ray_a = np.array([[0.0, 0.0, 1.0]])
    ray_b = np.array([[0.6, 0.0, 0.8]])
    mrf = add_data_terms(PlaneMRF.empty(3), [2], ray_b, [4.0], [0.5])
    mrf = add_pairs(mrf, [0], [2], ray_a, ray_b, [2.0], 3.0)
    A, b, w = build_system(mrf)
    assert A.shape == (2, 9) and A.format == "csr"
    np.testing.assert_allclose(A.toarray()[0], [0, 0, 0, 0, 0, 0, 2.4, 0, 3.2])
    np.testing.assert_allclose(A.toarray()[1], [0, 0, 2.0, 0, 0, 0, -1.2, 0, -1.6])
    np.testing.assert_array_equal(b, [1.0, 0.0])
    np.testing.assert_array_equal(w, [0.5, 3.0])


def test_self_pair_entries_are_summed():
    r1 = np.array([[0.0, 0.0, 1.0]])
    r2 = np.array([[0.0, 0.6, 0.8]])
    mrf = add_pairs(PlaneMRF.empty(1), [0], [0], r1, r2, [1.0], 1.0)
    A, _, _ = build_system(mrf)
    np.testing.assert_allclose(A.toarray(), [[0.0, -0.6, 0.2]])


def test_objective_matches_the_system():
    mrf, alpha = synthetic_plane_problem(60, 4, rng=7)
    A, b, w = build_system(mrf)
    x = alpha.ravel() * 1.1
    assert plane_mrf_objective(mrf, x.reshape(-1, 3)) == pytest.approx(
        l1_objective(A, b, w, x), rel=1e-12)


def test_initial_alpha_is_fronto_parallel_at_the_median_depth():
    rays = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    mrf = add_data_terms(PlaneMRF.empty(3), [0, 0, 0, 1], rays, [2.0, 4.0, 9.0, 5.0], 1.0)
    a = initial_alpha(mrf)
    np.testing.assert_allclose(a[0], [0, 0, 1 / 4.0])
    np.testing.assert_allclose(a[1], [0, 0, 1 / 4.0])     # z = 5 * 0.8
    np.testing.assert_allclose(a[2], [0, 0, 1 / 4.0])     # no data: median of all z = 4


def test_x0_is_used_and_checked():
    mrf, alpha = synthetic_plane_problem(40, 5, rng=8)
    res = solve_plane_mrf(mrf, x0=alpha)
    assert np.isfinite(res.objective)
    with pytest.raises(InvalidInputError, match="x0 must have shape"):
        solve_plane_mrf(mrf, x0=alpha[:-1])


def test_synthetic_problem_is_reproducible_and_realistic():
    m1, a1 = synthetic_plane_problem(2000, 10, rng=0)
    m2, a2 = synthetic_plane_problem(2000, 10, rng=0)
    np.testing.assert_array_equal(m1.data_dhat, m2.data_dhat)
    np.testing.assert_array_equal(a1, a2)
    assert m1.n_planes == 2000 and m1.n_data == 20000
    # About 6000 neighbour pairs, each with 6 connectivity terms and a co-planarity term.
    assert 38000 < m1.n_pairs < 44000
    assert len(np.unique(a1, axis=0)) == 4                 # ground, facade, two walls
    assert np.all(m1.data_weight > 0) and np.all(m1.pair_weight >= 0)


def test_unknown_solver_raises():
    with pytest.raises(InvalidInputError, match="solver must be one of"):
        solve_plane_mrf(PlaneMRF.empty(1), solver="lp")


def _valid_kwargs():
    return dict(n_planes=2, data_plane=[0, 1], data_ray=[[0, 0, 1.0], [0, 0, 1.0]],
                data_dhat=[3.0, 4.0], data_weight=[1.0, 1.0], pair_i=[0], pair_j=[1],
                pair_ray_i=[[0, 0, 1.0]], pair_ray_j=[[0, 0, 1.0]], pair_dhat=[3.5],
                pair_weight=[0.5])


@pytest.mark.parametrize("change, match", [
    (dict(n_planes=0), "n_planes must be a positive int"),
    (dict(data_plane=[0, 2]), r"data_plane must index planes 0\.\.1"),
    (dict(data_plane=[0.0, 1.0]), "data_plane must be an integer array"),
    (dict(data_ray=[[0, 0, 1.0]]), "data_ray must have 2 rows"),
    (dict(data_ray=[[0, 0, 1.0, 0], [0, 0, 1.0, 0]]), r"data_ray must have shape \('N', 3\)"),
    (dict(data_ray=[[0, 0, 2.0], [0, 0, 1.0]]), "data_ray must be unit vectors"),
    (dict(data_dhat=[3.0, 0.0]), "data_dhat must be > 0"),
    (dict(data_dhat=[3.0, np.nan]), "data_dhat must be finite"),
    (dict(data_weight=[1.0, -1.0]), "data_weight must be >= 0"),
    (dict(pair_j=[1, 0]), "pair_j must have 1 rows"),
    (dict(pair_i=[[0]]), r"pair_i must have shape \('M',\)"),
    (dict(pair_dhat=[-1.0]), "pair_dhat must be > 0"),
    (dict(pair_weight=[np.inf]), "pair_weight must be finite"),
    (dict(pair_ray_j=[[1.0, 1.0, 1.0]]), "pair_ray_j must be unit vectors"),
])
def test_bad_terms_raise(change, match):
    kwargs = _valid_kwargs()
    kwargs.update(change)
    with pytest.raises(InvalidInputError, match=match):
        PlaneMRF(**kwargs)


def test_valid_terms_and_builders():
    mrf = PlaneMRF(**_valid_kwargs())
    assert mrf.n_data == 2 and mrf.n_pairs == 1
    assert mrf.data_plane.dtype == np.int64 and mrf.data_ray.dtype == np.float64
    more = add_pairs(mrf, [1], [0], [[0, 0, 1.0]], [[0, 0, 1.0]], [2.0], 0.25)
    assert more.n_pairs == 2 and mrf.n_pairs == 1          # the original is unchanged
    np.testing.assert_array_equal(more.pair_weight, [0.5, 0.25])
    with pytest.raises(InvalidInputError, match="pair_i must index planes"):
        add_pairs(mrf, [5], [0], [[0, 0, 1.0]], [[0, 0, 1.0]], [2.0], 1.0)
