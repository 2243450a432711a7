import numpy as np
import pytest

from make3d.core.learning import (band_predict, boundary_labels, fit_l1_bands, fit_logistic,
                                  fit_planes_to_points, row_band_weights, sigmoid, standardise)


def test_row_band_weights_interpolate_between_centres():
    lo, t = row_band_weights(np.array([0.0, 0.5, 1.0, 1.5 / 11]), 11)
    assert lo[0] == 0 and t[0] == 0
    assert lo[1] == 5 and t[1] == pytest.approx(0.0)
    assert lo[2] == 9 and t[2] == pytest.approx(1.0)
    assert lo[3] == 1 and t[3] == pytest.approx(0.0)


def test_l1_bands_recover_row_dependent_model_despite_outliers():
    rng = np.random.default_rng(77231)
    N, D = 4000, 5
    X = rng.normal(size=(N, D))
    rf = rng.uniform(size=N)
    true_w = np.array([0.5, -0.3, 0.2, 0.0, 0.1])
    y = 2.0 + X @ true_w + 1.0 * rf  # depth grows towards the bottom rows
    y[rng.uniform(size=N) < 0.15] += rng.normal(0, 5, size=(N,))[:1]  # gross outliers
    Z, _, _ = standardise(X)
    Zr = np.hstack([Z, rf[:, None]])  # give the bands nothing row-specific to learn from
    coef = fit_l1_bands(Z, y, rf, n_bands=5, shared_penalty=1e-5, band_penalty=1e-5)
    pred = band_predict(Z, coef, rf)
    inl = np.abs(y - (2.0 + X @ true_w + rf)) < 1e-9
    assert np.median(np.abs(pred[inl] - y[inl])) < 0.1
    assert Zr.shape[1] == D + 2


def test_logistic_separates():
    rng = np.random.default_rng(5)
    x = rng.normal(size=2000)
    y = (x + 0.3 * rng.normal(size=2000) > 0).astype(float)
    Z = np.stack([np.ones_like(x), x], axis=1)
    c = fit_logistic(Z, y, l2=1e-4)
    acc = np.mean((sigmoid(Z @ c) > 0.5) == (y > 0.5))
    assert acc > 0.85 and c[1] > 1


def test_fit_planes_exact():
    rng = np.random.default_rng(1)
    alpha = np.array([[0.0, 0.5, 0.1], [0.02, 0.0, 0.2]])
    rays = rng.normal(size=(200, 3))
    rays[:, 2] = np.abs(rays[:, 2]) + 2
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    k = rng.integers(0, 2, size=200)
    ranges = 1.0 / np.sum(rays * alpha[k], axis=1)
    got = fit_planes_to_points(k, rays, ranges, 3)
    np.testing.assert_allclose(got[:2], alpha, atol=1e-9)
    assert np.isnan(got[2]).all()


def test_boundary_labels_occlusion_and_fold():
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    bnd_edge = np.array([0, 0, 1, 1, 2, 2])
    ri = np.array([2.0, 2.0, 2.0, 2.0, 2.0, 2.0])
    rj = np.array([2.05, 2.0, 6.0, 6.0, 2.0, 2.0])
    alpha = np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0.5], [0.5, 0, 0]], float)
    y = boundary_labels(edges, bnd_edge, ri, rj, alpha)
    np.testing.assert_array_equal(y, [1.0, 0.0, 0.0])  # connected, occlusion, fold
