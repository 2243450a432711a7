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


def _scene_rows(rng, n_scenes, informative, K=40, D=60, n_pts=400):
    """Synthetic training rows: K superpixels of random features per scene."""
    from make3d.core.training import SceneRows

    w_true = np.zeros(D)
    w_true[:3] = [0.4, -0.3, 0.2]
    rows = []
    for s in range(n_scenes):
        X = rng.normal(size=(K, D)).astype(np.float32)
        sp = rng.integers(0, K, size=n_pts)
        rf = rng.uniform(size=n_pts)
        # log range: a row trend, a scene offset, noise; plus the features if informative
        t = 1.0 + 0.5 * rf + rng.normal(0, 0.3) + rng.normal(0, 0.05, size=n_pts)
        if informative:
            t = t + X[sp] @ w_true
        rows.append(SceneRows(name=f"s{s}", X=X, pts_sp=sp, row_frac=rf, log_range=t,
                              E=np.zeros((0, 14)), y=np.zeros(0), seconds=0.0))
    return rows


@pytest.mark.parametrize("informative", [False, True])
def test_select_penalties_by_leave_scene_out_cv(informative):
    from make3d.core.training import select_penalties

    rng = np.random.default_rng(90417)
    rows = _scene_rows(rng, 8, informative)
    groups = [f"scene{k // 2}" for k in range(8)]  # two photos per scene
    sel = select_penalties(rows, groups, shared_grid=(1e-4, 1e-2, 1.0), band_grid=(1.0,),
                           n_folds=4, n_bands=3)
    assert set(sel.scores) == {(1e-4, 1.0), (1e-2, 1.0), (1.0, 1.0)} and sel.n_folds == 4
    # pure-noise features: the penalty that zeroes them; informative ones: a light penalty
    if informative:
        assert sel.shared_penalty < 1.0 and sel.scores[(1.0, 1.0)] > 1.3 * min(sel.scores.values())
    else:
        assert sel.shared_penalty == 1.0
    assert sel.scores[(sel.shared_penalty, 1.0)] == min(sel.scores.values())


def test_select_penalties_needs_two_scenes():
    from make3d.core.training import select_penalties
    from make3d.errors import InvalidInputError

    rows = _scene_rows(np.random.default_rng(3), 2, False)
    with pytest.raises(InvalidInputError, match="at least 2 scenes"):
        select_penalties(rows, ["a", "a"])
    with pytest.raises(InvalidInputError, match="groups has 1 entries"):
        select_penalties(rows, ["a"])


def test_train_with_auto_penalty_records_the_choice():
    from make3d.core.training import train_depth_model
    from make3d.errors import InvalidInputError

    rows = _scene_rows(np.random.default_rng(11), 4, False)
    groups = ["a", "b", "c", "d"]
    model = train_depth_model(rows, shared_penalty="auto", band_penalty=1.0, groups=groups,
                              n_bands=3, penalty_folds=2)
    fit = model.meta["fit"]
    assert fit["band_penalty"] == 1.0 and fit["shared_penalty"] in (1e-3, 1e-2, 1e-1)
    assert len(fit["penalty_selection"]["scores"]) == 3
    assert f"penalties {fit['shared_penalty']}/1.0" in model.meta["method"]["theta"]
    with pytest.raises(InvalidInputError, match="needs the scene of each row"):
        train_depth_model(rows, shared_penalty="auto")
    with pytest.raises(InvalidInputError, match="a number or 'auto'"):
        train_depth_model(rows, band_penalty="best", groups=groups)


def test_held_out_predictions_never_see_their_own_fold():
    from make3d.core.training import held_out_predictions

    rng = np.random.default_rng(2024)
    N = 600
    X = rng.normal(size=(N, 4))
    fold = np.repeat([0, 1, 2], N // 3)
    t = X[:, 0] + np.array([0.0, 0.0, 3.0])[fold]  # fold 2 sits 3 higher: unseen offset
    pred = held_out_predictions(X, rng.uniform(size=N), t, np.ones(N), fold, n_bands=1,
                                shared_penalty=1e-6)
    err = np.abs(pred - t)
    assert np.median(err[fold == 2]) > 2.0  # fit on folds 0 and 1 cannot know the offset
    assert np.median(err[fold == 0]) > 0.5  # ... and fold 0 is predicted from 1 and 2


def test_train_nu_from_held_out_is_less_confident():
    from make3d.core.learning import sigmoid, standardise
    from make3d.core.training import train_depth_model
    from make3d.errors import InvalidInputError

    rows = _scene_rows(np.random.default_rng(5), 6, False)
    groups = ["a", "b", "c", "d", "e", "f"]
    nus = {}
    for how in ("train", "held-out"):
        m = train_depth_model(rows, n_bands=3, shared_penalty=1e-4, groups=groups, nu_from=how,
                              penalty_folds=3)
        Z, _, _ = standardise(np.vstack([r.X for r in rows]), m.feat_mean, m.feat_scale)
        nus[how] = float(np.mean(sigmoid(Z @ m.phi)))
    # noise features over-fit the training points; unseen scenes are predicted worse
    assert nus["held-out"] < nus["train"]
    with pytest.raises(InvalidInputError, match="needs the scene of each row"):
        train_depth_model(rows, nu_from="held-out")
    with pytest.raises(InvalidInputError, match="'train' or 'held-out'"):
        train_depth_model(rows, nu_from="cv", groups=groups)


def test_l1_regression_with_a_quadratic_pull():
    from make3d.core.learning import l1_regression
    from make3d.errors import InvalidInputError

    rng = np.random.default_rng(5)
    A = np.hstack([rng.normal(size=(300, 3)), np.ones((300, 1))])
    x_true = np.array([1.0, -2.0, 0.5, 3.0])
    b = A @ x_true + rng.laplace(scale=0.05, size=300)
    b[:20] += 10.0                                            # gross outliers
    free = l1_regression(A, b, np.ones(300))
    np.testing.assert_allclose(free, x_true, atol=0.05)
    np.testing.assert_allclose(l1_regression(A, b, np.ones(300), ridge=0.0), free)
    # 4 equal targets 0 and a pull of 1 towards 5: min 4|x| + (x - 5)^2 is at x = 3
    x = l1_regression(np.ones((4, 1)), np.zeros(4), np.ones(4), ridge=1.0, prior=[5.0])
    assert x[0] == pytest.approx(3.0, abs=0.02)
    # a strong pull on the slopes only keeps them at the prior and fits the bias freely
    prior = np.array([0.0, 0.0, 0.0, 0.0])
    held = l1_regression(A, b, np.ones(300), ridge=[1e9, 1e9, 1e9, 0.0], prior=prior)
    np.testing.assert_allclose(held[:3], 0.0, atol=1e-5)
    assert held[3] == pytest.approx(np.median(b - A[:, :3] @ held[:3]), abs=0.2)
    for bad in (-1.0, [1.0, 2.0], np.nan):
        with pytest.raises(InvalidInputError, match="ridge"):
            l1_regression(A, b, np.ones(300), ridge=bad)
    with pytest.raises(InvalidInputError, match="prior"):
        l1_regression(A, b, np.ones(300), ridge=1.0, prior=[1.0, 2.0])
