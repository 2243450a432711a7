"""Tests of the point-wise MRF: features, multiscale structure, MAP and learning."""

import cv2
import numpy as np
import pytest

from make3d.core import pointwise as pw
from make3d.core.pointwise import (N_ABSOLUTE, N_RELATIVE, PointFeatures, PointwiseModel,
                                   fit_pointwise, patch_log_depth, pointwise_depth_map,
                                   pointwise_energy, pointwise_features, predict_pointwise)
from make3d.errors import InvalidInputError, ModelError


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------

def make_model(grid, *, s1=0.01, s2=0.01, n_rows=1, kinds=("gaussian", "laplacian")):
    """A model whose prediction is feature 0 and whose variances are constants."""
    kw = {}
    for k in kinds:
        theta = np.zeros((n_rows, N_ABSOLUTE + 1))
        theta[:, 0] = 1.0
        v = np.zeros((n_rows, N_ABSOLUTE + 1))
        v[:, -1] = s1
        u = np.zeros((n_rows, 3, N_RELATIVE + 1))
        u[:, :, -1] = s2
        kw.update({f"theta_{k}": theta, f"v_{k}": v, f"u_{k}": u,
                   f"floor_{k}": np.full(4, 1e-12)})
    return PointwiseModel(grid_shape=grid, n_rows=n_rows, **kw)


def make_features(d_hat, rng=None):
    """Features whose column 0 is ``d_hat`` (R, C); random histograms."""
    R, C = d_hat.shape
    rng = np.random.default_rng(rng)
    X = np.zeros((R * C, N_ABSOLUTE), np.float32)
    X[:, 0] = d_hat.ravel()
    rel = [rng.random((R * C // 9 ** s, N_RELATIVE)).astype(np.float32) for s in range(3)]
    return PointFeatures(absolute=X, relative=rel, grid_shape=(R, C))


def dense_difference_matrix(R, C):
    """Q built with explicit loops (independent of the vectorised construction)."""
    M = R * C
    # lift[s]: (M_s, M) dense, d(s) = lift[s] @ d(1)
    lifts = [np.eye(M)]
    r, c = R, C
    for _ in range(2):
        prev = lifts[-1]
        rows = []
        for I in range(r // 3):
            for J in range(c // 3):
                ci, cj = 3 * I + 1, 3 * J + 1
                acc = np.zeros(M)
                for di, dj in [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)]:
                    acc += prev[(ci + di) * c + (cj + dj)] / 5.0
                rows.append(acc)
        lifts.append(np.array(rows))
        r, c = r // 3, c // 3
    Q = []
    r, c = R, C
    for s in range(3):
        L = lifts[s]
        for i in range(r):
            for j in range(c - 1):
                Q.append(L[i * c + j] - L[i * c + j + 1])
        for i in range(r - 1):
            for j in range(c):
                Q.append(L[i * c + j] - L[(i + 1) * c + j])
        r, c = r // 3, c // 3
    return np.array(Q)


# ----------------------------------------------------------------------------------------
# features
# ----------------------------------------------------------------------------------------

def test_feature_shapes_and_ranges():
    rng = np.random.default_rng(0)
    resp = rng.normal(size=(100, 130, 17)).astype(np.float32)
    f = pointwise_features(resp, (18, 27))
    assert f.absolute.shape == (18 * 27, 646) and f.absolute.dtype == np.float32
    assert [r.shape for r in f.relative] == [(486, 170), (54, 170), (6, 170)]
    assert all(r.dtype == np.float32 for r in f.relative)
    assert (f.absolute >= 0).all()
    for r in f.relative:
        h = r.reshape(-1, 17, 10)
        assert (h >= 0).all()
        np.testing.assert_allclose(h.sum(axis=2), 1.0, atol=1e-5)
    e = f.edge_features()
    # horizontal + vertical 4-neighbour pairs per scale
    assert [x.shape for x in e] == [(18 * 26 + 17 * 27, 170), (6 * 8 + 5 * 9, 170),
                                    (2 * 2 + 1 * 3, 170)]


def test_constant_responses_give_zero_relative_features():
    resp = np.full((90, 117, 17), 0.7, np.float32)
    resp[..., 3] = -2.0      # |F| is used
    f = pointwise_features(resp, (9, 9))
    for e in f.edge_features():
        assert np.all(e == 0)
    # every patch sees the same absolute features too
    np.testing.assert_allclose(f.absolute, f.absolute[:1].repeat(81, axis=0), rtol=1e-6)
    # and the value is the documented log compression
    k1 = np.log1p(np.abs(resp[0, 0]) / pw.FEATURE_EPS)
    k2 = np.log1p(resp[0, 0] ** 2 / pw.FEATURE_EPS ** 2)
    np.testing.assert_allclose(f.absolute[0, :34], np.concatenate([k1, k2]), rtol=1e-5)


def test_feature_layout_on_integer_patches():
    """Self, neighbour, coarse and column blocks match direct numpy block sums."""
    rng = np.random.default_rng(1)
    R, C, p = 18, 27, 4                          # 4 x 4 px patches
    resp = rng.normal(size=(R * p, C * p, 17)).astype(np.float32)
    f = pointwise_features(resp, (R, C))
    a = np.abs(resp.astype(np.float64))

    def stat(block):
        m1 = block.mean(axis=(0, 1))
        m2 = (block ** 2).mean(axis=(0, 1))
        return np.concatenate([np.log1p(m1 / pw.FEATURE_EPS), np.log1p(m2 / pw.FEATURE_EPS ** 2)])

    X = f.absolute.reshape(R, C, 19, 34)
    i, j = 7, 10
    np.testing.assert_allclose(X[i, j, 0], stat(a[i * p:(i + 1) * p, j * p:(j + 1) * p]),
                               rtol=1e-4)
    np.testing.assert_allclose(X[i, j, 1], X[i - 1, j, 0], rtol=1e-6)     # up
    np.testing.assert_allclose(X[i, j, 2], X[i + 1, j, 0], rtol=1e-6)     # down
    np.testing.assert_allclose(X[i, j, 3], X[i, j - 1, 0], rtol=1e-6)     # left
    np.testing.assert_allclose(X[i, j, 4], X[i, j + 1, 0], rtol=1e-6)     # right
    np.testing.assert_allclose(X[0, j, 1], X[0, j, 0], rtol=1e-6)         # border repeats
    q = 3 * p                                                              # scale 2 patch
    I, J = i // 3, j // 3
    np.testing.assert_allclose(X[i, j, 5], stat(a[I * q:(I + 1) * q, J * q:(J + 1) * q]),
                               rtol=1e-4)
    np.testing.assert_allclose(X[i, j, 6], stat(a[(I - 1) * q:I * q, J * q:(J + 1) * q]),
                               rtol=1e-4)
    q3 = 9 * p
    np.testing.assert_allclose(X[i, j, 10], stat(a[:q3, q3:2 * q3]), rtol=1e-4)
    h = R * p // 4
    for part in range(4):
        np.testing.assert_allclose(X[i, j, 15 + part],
                                   stat(a[part * h:(part + 1) * h, j * p:(j + 1) * p]),
                                   rtol=1e-4)
    # histogram of one patch and filter
    n = 12
    vals = a[i * p:(i + 1) * p, j * p:(j + 1) * p, n].ravel()
    want = np.bincount(np.searchsorted(pw.HIST_EDGES[n], vals, side="left"), minlength=10)
    np.testing.assert_allclose(f.relative[0].reshape(R, C, 17, 10)[i, j, n], want / vals.size,
                               atol=1e-6)


def test_area_mean_matches_cv2_inter_area():
    rng = np.random.default_rng(2)
    a = rng.random((97, 131, 4)).astype(np.float32)
    got = pw._area_mean(a, (18, 27))
    want = cv2.resize(a, (27, 18), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_features_reject_bad_input():
    with pytest.raises(InvalidInputError, match="multiples of 9"):
        pointwise_features(np.zeros((100, 100, 17), np.float32), (40, 53))
    with pytest.raises(InvalidInputError, match="17"):
        pointwise_features(np.zeros((100, 100, 3), np.float32), (9, 9))
    with pytest.raises(InvalidInputError, match="smaller"):
        pointwise_features(np.zeros((8, 100, 17), np.float32), (9, 9))
    bad = np.zeros((90, 90, 17), np.float32)
    bad[3, 3, 3] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        pointwise_features(bad, (9, 9))


def test_patch_log_depth():
    d = np.full((36, 36), np.exp(2.0), np.float32)
    d[:4, :4] = np.nan          # the whole first patch unknown
    d[4:6, 4:8] = 0.0           # half of patch (1, 1) unknown: kept (>= min_valid)
    d[8:12, 8:12] = np.exp(3.0)
    g = patch_log_depth(d, (9, 9))
    assert g.shape == (9, 9) and g.dtype == np.float32
    assert np.isnan(g[0, 0])
    assert g[1, 1] == pytest.approx(2.0)
    assert g[2, 2] == pytest.approx(3.0)
    assert np.isnan(patch_log_depth(d, (9, 9), min_valid=0.6)[1, 1])


# ----------------------------------------------------------------------------------------
# structure and MAP
# ----------------------------------------------------------------------------------------

def test_difference_matrix_matches_loops():
    R, C = 9, 18
    st = pw._structure((R, C), 1)
    np.testing.assert_allclose(st.Q.toarray(), dense_difference_matrix(R, C), atol=1e-12)


def test_gaussian_map_equals_dense_solve():
    rng = np.random.default_rng(3)
    R, C = 9, 18
    f = make_features(rng.normal(size=(R, C)), rng)
    # data-dependent variances: s2 grows with the histogram difference
    model = make_model((R, C), s1=0.02, s2=0.005, n_rows=3)
    model.u_gaussian[:, :, :-1] = 0.001
    model.v_gaussian[:, 1] = 0.1
    f.absolute[:, 1] = rng.random(R * C)
    got = predict_pointwise(model, f, method="gaussian", smoothness=0.7)
    # dense reference
    X = f.absolute.astype(np.float64)
    band = np.repeat(np.arange(R) * 3 // R, C)
    s1 = 0.02 + 0.1 * X[:, 1]
    Q = dense_difference_matrix(R, C)
    st = pw._structure((R, C), 3)
    ey = f.edge_features()
    s2 = np.concatenate([0.005 + 0.001 * e.sum(axis=1) for e in ey])
    assert band.shape == st.patch_band.shape and (band == st.patch_band).all()
    A = np.diag(1 / s1) + Q.T @ np.diag(0.7 / s2) @ Q
    want = np.linalg.solve(A, X[:, 0] / s1)
    np.testing.assert_allclose(got.ravel(), want, rtol=1e-5, atol=1e-5)
    # with an extra data term (the stereo term of Eq. 3.1): its weight joins the diagonal;
    # twice, since the second call reuses the grid's cached Cholesky structure
    t, wt = rng.normal(size=R * C), rng.random(R * C) * 50
    want2 = np.linalg.solve(A + np.diag(wt), X[:, 0] / s1 + wt * t)
    for _ in range(2):
        got2 = predict_pointwise(model, f, method="gaussian", smoothness=0.7,
                                 extra_data=(t, wt))
        np.testing.assert_allclose(got2.ravel(), want2, rtol=1e-5, atol=1e-5)
    # it is the minimum of the documented energy
    e0 = pointwise_energy(model, f, got, method="gaussian", smoothness=0.7)
    for _ in range(3):
        assert pointwise_energy(model, f, got + 1e-2 * rng.normal(size=got.shape),
                                method="gaussian", smoothness=0.7) > e0


def test_gaussian_map_lu_first_then_cached_cholesky(monkeypatch):
    import scipy.sparse.linalg

    from make3d.core import l1

    rng = np.random.default_rng(4)
    R, C = 9, 18
    f = make_features(rng.normal(size=(R, C)), rng)
    model = make_model((R, C), s1=0.02, s2=0.005, n_rows=3)
    pw._forget_caches_in_child()                  # as a fresh process
    lu, chol = [], []
    real_splu, real_factor = scipy.sparse.linalg.splu, l1._NormalCholesky.factor

    def splu(A, *args, **kwargs):                 # the MAP system's LU (the Cholesky's own
        if "options" not in kwargs:               # ordering runs SuperLU in symmetric mode)
            lu.append(1)
        return real_splu(A, *args, **kwargs)

    def factor(self, d, e):
        chol.append(1)
        return real_factor(self, d, e)

    monkeypatch.setattr(scipy.sparse.linalg, "splu", splu)
    monkeypatch.setattr(l1._NormalCholesky, "factor", factor)
    first = predict_pointwise(model, f, method="gaussian")
    assert (len(lu), len(chol)) == (1, 0)         # a grid's first solve: SuperLU
    second = predict_pointwise(model, f, method="gaussian")
    assert (len(lu), len(chol)) == (1, 1)         # then the cached Cholesky
    np.testing.assert_allclose(second, first, rtol=1e-6, atol=1e-6)
    monkeypatch.setattr(l1._NormalCholesky, "factor", lambda self, d, e: 1)  # a zero pivot
    third = predict_pointwise(model, f, method="gaussian")
    assert len(lu) == 2                           # falls back to SuperLU
    np.testing.assert_allclose(third, first, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("method", ["gaussian", "laplacian"])
def test_smoothness_limits(method):
    rng = np.random.default_rng(4)
    R, C = 9, 9
    d_hat = rng.normal(size=(R, C))
    f = make_features(d_hat, rng)
    model = make_model((R, C))
    free = predict_pointwise(model, f, method=method, smoothness=0.0)
    np.testing.assert_allclose(free, d_hat, atol=1e-5)
    flat = predict_pointwise(model, f, method=method, smoothness=1e4)
    assert np.ptp(flat) < 1e-3 * np.ptp(d_hat)
    # the flat level is the mean (Gaussian) or the median (Laplacian) of d_hat
    level = np.mean(d_hat) if method == "gaussian" else np.median(d_hat)
    assert abs(flat.mean() - level) < 1e-3
    assert free.dtype == np.float32 and free.shape == (R, C)


def test_laplacian_highs_and_fast_agree():
    rng = np.random.default_rng(5)
    R, C = 18, 27
    yy, xx = np.mgrid[0:R, 0:C]
    truth = np.where(xx < 12, 1.0, 2.0) + 0.03 * yy
    f = make_features(truth + 0.1 * rng.laplace(size=truth.shape), rng)
    model = make_model((R, C), s1=0.1, s2=0.05)
    model.u_laplacian[:, :, :-1] = 0.002
    objs = {}
    for solver in ("highs", "fast"):
        d = predict_pointwise(model, f, method="laplacian", solver=solver)
        objs[solver] = pointwise_energy(model, f, d, method="laplacian")
    assert objs["fast"] == pytest.approx(objs["highs"], rel=1e-3)
    assert objs["fast"] >= objs["highs"] * (1 - 1e-6)


def test_laplacian_is_robust_to_gross_outliers():
    """A few gross errors in the data term: L1 ignores them, L2 smears them."""
    rng = np.random.default_rng(6)
    R, C = 18, 27
    xx = np.mgrid[0:R, 0:C][1]
    truth = np.where(xx < 13, 1.0, 2.5)
    d_hat = truth + 0.02 * rng.normal(size=truth.shape)
    out = rng.choice(R * C, 8, replace=False)
    d_hat.flat[out] += rng.choice([-3.0, 3.0], size=8)
    f = make_features(d_hat, rng)
    model = make_model((R, C), s1=0.05, s2=0.05)
    lap = predict_pointwise(model, f, method="laplacian", solver="highs")
    err_lap = np.abs(lap - truth)
    best_gauss = min(np.abs(predict_pointwise(model, f, method="gaussian", smoothness=k)
                            - truth).mean() for k in (0.1, 0.3, 1.0, 3.0, 10.0))
    assert err_lap.mean() < 0.5 * best_gauss
    assert err_lap.flat[out].max() < 0.2           # the outliers themselves are repaired


def test_predict_errors():
    f = make_features(np.zeros((9, 9)))
    model = make_model((9, 9), kinds=("gaussian",))
    with pytest.raises(ModelError, match="no laplacian"):
        predict_pointwise(model, f, method="laplacian")
    with pytest.raises(InvalidInputError, match="method"):
        predict_pointwise(model, f, method="cauchy")
    with pytest.raises(InvalidInputError, match="grid"):
        predict_pointwise(make_model((18, 18)), f)
    with pytest.raises(InvalidInputError, match="smoothness"):
        predict_pointwise(model, f, smoothness=-1.0)


# ----------------------------------------------------------------------------------------
# learning
# ----------------------------------------------------------------------------------------

def one_hot_histograms(n, rng, n_varying=2):
    """(n, 170) histograms: every filter in bin 0 except a few with a random bin."""
    h = np.zeros((n, 17, 10), np.float32)
    h[:, :, 0] = 1.0
    for f in range(n_varying):
        h[:, f, 0] = 0.0
        h[np.arange(n), f, rng.integers(0, 10, n)] = 1.0
    return h.reshape(n, N_RELATIVE)


def synthetic_training(n_images, grid, rng, *, noise="normal", scale=0.05, n_active=8):
    """Features with a few informative columns; log depth linear in them, per-band bias."""
    R, C = grid
    M = R * C
    cols = rng.choice(N_ABSOLUTE, n_active, replace=False)
    w = rng.normal(size=n_active)
    band_bias = np.repeat(np.where(np.arange(R) < R // 2, 1.0, 2.0), C)
    feats, depths, clean = [], [], []
    for _ in range(n_images):
        X = np.zeros((M, N_ABSOLUTE), np.float32)
        X[:, cols] = rng.random((M, n_active)) * 3
        d = X[:, cols] @ w + band_bias
        e = rng.normal(size=M) if noise == "normal" else rng.laplace(size=M)
        y = d + scale * e
        y[rng.random(M) < 0.05] = np.nan                       # unknown patches
        rel = [one_hot_histograms(M // 9 ** s, rng) for s in range(3)]
        feats.append(PointFeatures(absolute=X, relative=rel, grid_shape=grid))
        depths.append(y.reshape(R, C))
        clean.append(d)
    return feats, depths, clean


def test_fit_gaussian_recovers_linear_model():
    rng = np.random.default_rng(7)
    grid = (18, 18)
    feats, depths, clean = synthetic_training(8, grid, rng, scale=0.05)
    model = fit_pointwise(feats[:-1], depths[:-1], kind="gaussian", n_rows=2, rng=0)
    assert model.kinds == ("gaussian",)
    f, d = feats[-1], clean[-1]
    free = predict_pointwise(model, f, smoothness=0.0).ravel()
    assert np.sqrt(np.mean((free - d) ** 2)) < 0.02
    # data-term variance ~ noise variance 0.05^2
    s1 = f.absolute.astype(np.float64) @ model.v_gaussian[0, :-1] + model.v_gaussian[0, -1]
    assert np.median(s1) == pytest.approx(0.05 ** 2, rel=0.3)
    assert (model.v_gaussian >= 0).all() and (model.u_gaussian >= 0).all()
    # the MAP (with the learned smoothing) stays close to the truth too
    map_ = predict_pointwise(model, f).ravel()
    assert np.sqrt(np.mean((map_ - d) ** 2)) < 0.2


def test_fit_laplacian_recovers_linear_model_despite_outliers():
    rng = np.random.default_rng(8)
    grid = (18, 18)
    feats, depths, clean = synthetic_training(5, grid, rng, noise="laplace", scale=0.03,
                                              n_active=5)
    plain = [d.copy() for d in depths]
    for d in depths[:-1]:                                     # gross laser errors
        bad = rng.random(d.shape) < 0.03
        d[bad] += 4.0
    model = fit_pointwise(feats[:-1], depths[:-1], kind="both", n_rows=2, rng=0)
    f, d = feats[-1], clean[-1]
    lap = predict_pointwise(model, f, method="laplacian", smoothness=0.0).ravel()
    gau = predict_pointwise(model, f, method="gaussian", smoothness=0.0).ravel()
    err_l = np.median(np.abs(lap - d))
    err_g = np.median(np.abs(gau - d))
    assert err_l < 0.02
    assert err_l < 0.5 * err_g
    assert (model.v_laplacian >= 0).all() and (model.u_laplacian >= 0).all()
    # the scale is the expected |residual| (the ML scale of a Laplacian): 0.03 for
    # Laplace(0.03) noise without the gross errors, and more with them (3 % of 4.0)
    def scale(m):
        v = m.v_laplacian[0]
        return np.median(f.absolute.astype(np.float64) @ v[:-1] + v[-1])

    clean_fit = fit_pointwise(feats[:-1], plain[:-1], kind="laplacian", n_rows=2, rng=0)
    assert scale(clean_fit) == pytest.approx(0.03, rel=0.35)
    assert scale(model) > 2 * scale(clean_fit)


def test_fit_handles_a_single_tiny_image():
    rng = np.random.default_rng(9)
    feats, depths, _ = synthetic_training(1, (9, 9), rng)
    model = fit_pointwise(feats, depths, kind="gaussian", n_rows=9, rng=0)
    out = predict_pointwise(model, feats[0])
    assert np.isfinite(out).all()


def test_fit_rejects_bad_input():
    rng = np.random.default_rng(10)
    feats, depths, _ = synthetic_training(2, (9, 9), rng)
    with pytest.raises(InvalidInputError, match="as many"):
        fit_pointwise(feats, depths[:1])
    with pytest.raises(InvalidInputError, match="kind"):
        fit_pointwise(feats, depths, kind="l3")
    with pytest.raises(InvalidInputError, match="no patch"):
        fit_pointwise(feats, [np.full(81, np.nan)] * 2, kind="gaussian")
    with pytest.raises(InvalidInputError, match="81 values"):
        fit_pointwise(feats, [np.zeros(80)] * 2, kind="gaussian")
    with pytest.raises(InvalidInputError, match="n_rows"):
        fit_pointwise(feats, depths, n_rows=10)


# ----------------------------------------------------------------------------------------
# model arrays and depth maps
# ----------------------------------------------------------------------------------------

def test_model_arrays_round_trip(tmp_path):
    model = make_model((18, 27), n_rows=3, kinds=("laplacian",))
    model.theta_laplacian[:] = np.random.default_rng(11).normal(size=model.theta_laplacian.shape)
    arrays = model.to_arrays()
    assert all(isinstance(v, np.ndarray) for v in arrays.values())
    np.savez(tmp_path / "m.npz", **{f"pointwise/{k}": v for k, v in arrays.items()})
    with np.load(tmp_path / "m.npz", allow_pickle=False) as z:
        back = PointwiseModel.from_arrays({k.split("/", 1)[1]: z[k] for k in z.files})
    assert back.grid_shape == (18, 27) and back.n_rows == 3 and back.kinds == ("laplacian",)
    np.testing.assert_array_equal(back.theta_laplacian, model.theta_laplacian)
    f = make_features(np.ones((18, 27)))
    np.testing.assert_array_equal(predict_pointwise(back, f, method="laplacian", solver="highs"),
                                  predict_pointwise(model, f, method="laplacian",
                                                    solver="highs"))


def test_model_arrays_errors():
    arrays = make_model((9, 9)).to_arrays()
    for key, value, msg in [("format_version", np.array(99), "format"),
                            ("hist_edges", arrays["hist_edges"] * 2, "feature settings"),
                            ("theta_gaussian", np.zeros((2, 647)), "inconsistent")]:
        bad = dict(arrays)
        bad[key] = value
        with pytest.raises(ModelError, match=msg):
            PointwiseModel.from_arrays(bad)
    bad = dict(arrays)
    del bad["n_rows"]
    with pytest.raises(ModelError, match="incomplete"):
        PointwiseModel.from_arrays(bad)


def test_depth_map_upsamples_and_exponentiates():
    g = np.log(np.array([[1.0, 4.0], [1.0, 4.0]], np.float32))
    g = np.kron(g, np.ones((9, 9), np.float32))             # (18, 18)
    d = pointwise_depth_map(g, (36, 40))
    assert d.shape == (36, 40) and d.dtype == np.float32
    assert d[0, 0] == pytest.approx(1.0) and d[-1, -1] == pytest.approx(4.0)
    assert ((d >= 1.0 - 1e-6) & (d <= 4.0 + 1e-5)).all()
    with pytest.raises(InvalidInputError, match="out_shape"):
        pointwise_depth_map(g, (0, 10))



# ----------------------------------------------------------------------------------------
# choosing the ridge by leave-scene-out cross-validation
# ----------------------------------------------------------------------------------------

def test_ridge_per_kind_matches_separate_fits():
    rng = np.random.default_rng(11)
    feats, depths, _ = synthetic_training(3, (9, 9), rng)
    both = fit_pointwise(feats, depths, kind="both", ridge={"gaussian": 1.0, "laplacian": 1e4},
                         rng=0, n_rows=1)
    gau = fit_pointwise(feats, depths, kind="gaussian", ridge=1.0, rng=0, n_rows=1)
    strong = fit_pointwise(feats, depths, kind="gaussian", ridge=1e4, rng=0, n_rows=1)
    np.testing.assert_array_equal(both.theta_gaussian, gau.theta_gaussian)
    assert not np.allclose(gau.theta_gaussian, strong.theta_gaussian)
    with pytest.raises(InvalidInputError, match="no value for laplacian"):
        fit_pointwise(feats, depths, ridge={"gaussian": 1.0})
    with pytest.raises(InvalidInputError, match="ridge must be a number"):
        fit_pointwise(feats, depths, kind="gaussian", ridge=-1.0)


def spurious_training(n_images, grid, rng):
    """Features unrelated to depth; log depth = a per-band constant + noise."""
    R, C = grid
    M = R * C
    band_bias = np.repeat(np.where(np.arange(R) < R // 2, 1.0, 2.0), C)
    feats, depths = [], []
    for _ in range(n_images):
        X = (rng.random((M, N_ABSOLUTE)) * 3).astype(np.float32)
        rel = [one_hot_histograms(M // 9 ** s, rng) for s in range(3)]
        feats.append(PointFeatures(absolute=X, relative=rel, grid_shape=grid))
        depths.append((band_bias + 0.1 * rng.normal(size=M)).reshape(R, C))
    return feats, depths


def test_held_out_errors_prefer_the_ridge_the_data_call_for():
    from make3d.core.pointwise import held_out_data_term_errors

    rng = np.random.default_rng(12)
    grid = (18, 18)
    # informative features: a weak ridge predicts held-out images best
    feats, depths, _ = synthetic_training(5, grid, rng, scale=0.05)
    err = held_out_data_term_errors(feats[:4], depths[:4], feats[4:], depths[4:],
                                    [1.0, 1e6], kind="gaussian", n_rows=2, rng=0)
    assert err.shape == (2, 1)
    assert err[0, 0] < 0.05 < err[1, 0]
    # features that mean nothing: 1300 patches against 646 features over-fit without a ridge
    feats, depths = spurious_training(5, grid, rng)
    for kind in ("gaussian", "laplacian"):
        err = held_out_data_term_errors(feats[:4], depths[:4], feats[4:], depths[4:],
                                        [1.0, 1e6], kind=kind, n_rows=2, rng=0)
        assert err[1, 0] < 0.1 < err[0, 0], kind


def test_select_pointwise_ridge():
    from make3d.core.training import select_pointwise_ridge

    rng = np.random.default_rng(13)
    grid = (18, 18)
    feats, depths, _ = synthetic_training(4, grid, rng, scale=0.05)
    scenes = ["a", "a", "b", "b"]
    calls = []
    sel = select_pointwise_ridge(feats, depths, scenes, grid=(1.0, 1e6), kinds=("gaussian",),
                                 n_folds=3, n_rows=2, n_iter=1,
                                 callback=lambda done, total: calls.append((done, total)))
    assert calls == [(1, 2), (2, 2)]
    assert sel.ridge == {"gaussian": 1.0} and sel.n_folds == 2   # clamped to the scenes
    assert sel.scores["gaussian"][1.0] < sel.scores["gaussian"][1e6]
    sf, sd = spurious_training(4, grid, rng)
    sel = select_pointwise_ridge(sf, sd, scenes, grid=(1.0, 1e6), kinds=("gaussian",),
                                 n_folds=3, n_rows=2, n_iter=1)
    assert sel.ridge == {"gaussian": 1e6}
    # the same seed gives the same choice and scores
    again = select_pointwise_ridge(sf, sd, scenes, grid=(1.0, 1e6), kinds=("gaussian",),
                                   n_folds=3, n_rows=2, n_iter=1)
    assert again.scores == sel.scores
    with pytest.raises(InvalidInputError, match="at least 2 scenes"):
        select_pointwise_ridge(sf, sd, ["a"] * 4)
    with pytest.raises(InvalidInputError, match="groups has"):
        select_pointwise_ridge(sf, sd, ["a", "b"])
    with pytest.raises(InvalidInputError, match="at least one candidate"):
        select_pointwise_ridge(sf, sd, scenes, grid=())


# ----------------------------------------------------------------------------------------
# the smoothness factor, chosen by the held-out error of the MAP
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["gaussian", "laplacian"])
def test_model_smoothness_multiplies_the_pairwise_weights(method):
    grid = (9, 18)
    d_hat = np.random.default_rng(3).normal(size=grid)
    f = make_features(d_hat, rng=3)
    plain = make_model(grid, s1=0.05, s2=0.5)
    tuned = make_model(grid, s1=0.05, s2=0.5)
    setattr(tuned, f"smoothness_{method}", 4.0)
    kw = dict(method=method, solver="highs")
    a = predict_pointwise(tuned, f, **kw)
    np.testing.assert_allclose(a, predict_pointwise(plain, f, smoothness=4.0, **kw), atol=1e-6)
    assert not np.allclose(a, predict_pointwise(plain, f, **kw), atol=1e-3)
    # the caller's factor multiplies the model's: 0 is still the data term alone
    np.testing.assert_allclose(predict_pointwise(tuned, f, smoothness=0.0, **kw), d_hat,
                               atol=1e-5)
    assert pointwise_energy(tuned, f, a, method=method) == pytest.approx(
        pointwise_energy(plain, f, a, method=method, smoothness=4.0))


def test_model_smoothness_round_trip_and_older_models():
    model = make_model((9, 9))
    model.smoothness_gaussian, model.smoothness_laplacian = 16.0, 0.5
    back = PointwiseModel.from_arrays(model.to_arrays())
    assert (back.smoothness_gaussian, back.smoothness_laplacian) == (16.0, 0.5)
    old = {k: v for k, v in model.to_arrays().items() if not k.startswith("smoothness")}
    back = PointwiseModel.from_arrays(old)               # a model from before: factor 1
    assert (back.smoothness_gaussian, back.smoothness_laplacian) == (1.0, 1.0)
    bad = dict(model.to_arrays(), smoothness_gaussian=np.array(-1.0))
    with pytest.raises(ModelError, match="smoothness_gaussian must be"):
        PointwiseModel.from_arrays(bad)
    with pytest.raises(InvalidInputError, match="smoothness_laplacian"):
        make_model((9, 9)).__class__(grid_shape=(9, 9), n_rows=1, smoothness_laplacian=np.nan,
                                     **{k: getattr(model, k) for k in (
                                         "theta_gaussian", "v_gaussian", "u_gaussian",
                                         "floor_gaussian")})


def test_fit_stores_the_smoothness_and_fits_the_same():
    rng = np.random.default_rng(21)
    feats, depths, _ = synthetic_training(3, (9, 9), rng)
    a = fit_pointwise(feats, depths, rng=0, n_rows=1)
    b = fit_pointwise(feats, depths, rng=0, n_rows=1,
                      smoothness={"gaussian": 8.0, "laplacian": 0.5})
    assert (b.smoothness_gaussian, b.smoothness_laplacian) == (8.0, 0.5)
    assert (a.smoothness_gaussian, a.smoothness_laplacian) == (1.0, 1.0)
    for key, value in a.to_arrays().items():
        if not key.startswith("smoothness"):
            np.testing.assert_array_equal(value, b.to_arrays()[key])
    with pytest.raises(InvalidInputError, match="smoothness must be a number"):
        fit_pointwise(feats, depths, rng=0, smoothness=-2.0)


@pytest.mark.parametrize("kind", ["gaussian", "laplacian"])
def test_held_out_map_errors(kind):
    from make3d.core.pointwise import held_out_data_term_errors, held_out_map_errors

    rng = np.random.default_rng(14)
    grid = (18, 18)
    feats, depths = spurious_training(5, grid, rng)
    kw = dict(kind=kind, n_rows=2, n_iter=1, rng=0)
    err = held_out_map_errors(feats[:4], depths[:4], feats[4:], depths[4:], [1.0, 1e6],
                              [0.0, 64.0], **kw)
    assert err.shape == (2, 2, 1)
    # smoothness 0 is the data term alone, fitted on the same samples
    np.testing.assert_allclose(err[:, 0], held_out_data_term_errors(
        feats[:4], depths[:4], feats[4:], depths[4:], [1.0, 1e6], **kw), rtol=1e-5)
    if kind == "gaussian":
        # a weak ridge over-fits features that mean nothing: smoothing its noisy prediction
        # helps (the Laplacian's over-fit data term, with residuals 0, has the least scale
        # and outweighs any smoothness)
        assert err[0, 1, 0] < 0.8 * err[0, 0, 0]
    else:
        # the strong ridge's prediction is the two bands' depths: smoothed into one, it is worse
        assert err[1, 1, 0] > 2 * err[1, 0, 0]
    with pytest.raises(InvalidInputError, match="smoothness must be"):
        held_out_map_errors(feats[:4], depths[:4], feats[4:], depths[4:], [1.0], [-1.0], **kw)


def test_select_pointwise_regularisation():
    from make3d.core.training import select_pointwise_regularisation, select_pointwise_ridge

    rng = np.random.default_rng(15)
    grid = (18, 18)
    feats, depths = spurious_training(4, grid, rng)
    scenes = ["a", "a", "b", "b"]
    opts = dict(n_folds=2, n_rows=2, n_iter=1, ridge_grid=(1.0, 1e6),
                smoothness_grid=(0.5, 8.0, 64.0))
    calls = []
    # by default both kinds choose ridge and smoothness together by the MAP (2 folds each)
    both = select_pointwise_regularisation(feats, depths, scenes,
                                           callback=lambda *a: calls.append(a), **opts)
    assert calls == [(i, 4) for i in range(1, 5)]
    assert not both.ridge_scores and both.n_folds == 2
    for kind, grid_scores in both.map_scores.items():
        assert set(grid_scores) == {1.0, 1e6} and "jointly" in both.methods[kind]
        best = min((v, r, s) for r, row in grid_scores.items() for s, v in row.items())
        assert (both.ridge[kind], both.smoothness[kind]) == best[1:], kind
    calls.clear()
    sel = select_pointwise_regularisation(feats, depths, scenes, joint=("gaussian",),
                                          callback=lambda *a: calls.append(a), **opts)
    # data term for the Laplacian's ridge (2 folds), the MAP for both kinds (2 folds each)
    assert calls == [(i, 6) for i in range(1, 7)]
    assert list(sel.ridge_scores) == ["laplacian"] and sel.n_folds == 2
    assert sel.map_scores["gaussian"] == both.map_scores["gaussian"]    # joint
    assert list(sel.map_scores["laplacian"]) == [sel.ridge["laplacian"]]
    lap = sel.ridge_scores["laplacian"]
    assert sel.ridge["laplacian"] == min(lap, key=lap.get)
    for kind, grid_scores in sel.map_scores.items():
        best = min((v, r, s) for r, row in grid_scores.items() for s, v in row.items())
        assert (sel.ridge[kind], sel.smoothness[kind]) == best[1:], kind
    assert "jointly" in sel.methods["gaussian"] and "data term" in sel.methods["laplacian"]
    # an auto ridge with a given smoothness: the data term's choice, as select_pointwise_ridge
    only_r = select_pointwise_regularisation(feats, depths, scenes, smoothness=2.0, **opts)
    ref = select_pointwise_ridge(feats, depths, scenes, grid=(1.0, 1e6), n_folds=2, n_rows=2,
                                 n_iter=1)
    assert only_r.ridge == ref.ridge and only_r.ridge_scores == ref.scores
    assert only_r.smoothness == {"gaussian": 2.0, "laplacian": 2.0} and not only_r.map_scores
    # a given ridge with an auto smoothness: the MAP at that ridge only
    only_s = select_pointwise_regularisation(feats, depths, scenes, ridge=1.0,
                                             kinds=("gaussian",), **opts)
    assert only_s.ridge == {"gaussian": 1.0} and list(only_s.map_scores["gaussian"]) == [1.0]
    assert only_s.map_scores["gaussian"][1.0] == sel.map_scores["gaussian"][1.0]
    # both given: no fits, returned as given
    given = select_pointwise_regularisation(feats, depths, ["a"] * 4, ridge=3.0, smoothness=4.0,
                                            callback=lambda *a: calls.append(a))
    assert (given.ridge, given.smoothness) == ({"gaussian": 3.0, "laplacian": 3.0},
                                               {"gaussian": 4.0, "laplacian": 4.0})
    assert len(calls) == 6 and given.methods == {"gaussian": "given", "laplacian": "given"}
    with pytest.raises(InvalidInputError, match="at least 2 scenes"):
        select_pointwise_regularisation(feats, depths, ["a"] * 4)
    with pytest.raises(InvalidInputError, match="smoothness must be"):
        select_pointwise_regularisation(feats, depths, scenes, smoothness_grid=(1.0, -1.0))
    with pytest.raises(InvalidInputError, match="at least one value"):
        select_pointwise_regularisation(feats, depths, scenes, ridge_grid=())
