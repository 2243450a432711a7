"""The single-image pipeline (make3d.core.depth) and training (make3d.core.training).

Small images only (160x120 to 192x144). The training test renders a piecewise-planar
scene (a ground plane and a fronto-parallel wall) whose z-depth is known exactly.
"""

import contextlib

import numpy as np
import pytest

from conftest import synthetic_photo
from make3d.core.camera import CameraIntrinsics
from make3d.core.depth import (TERMS, analyse_image, build_plane_mrf, check_method,
                               estimate_depth, solve_scene)
from make3d.core.metrics import depth_errors, summarise
from make3d.core.mrf_plane import plane_mrf_objective
from make3d.errors import InvalidInputError
from make3d.io.datasets import DepthSample
from make3d.io.models import load_model

W, H = 192, 144


def one_blas_thread():
    """Limit BLAS to one thread where threadpoolctl is installed.

    On a loaded 2-core machine multi-threaded OpenBLAS spins: a 525x525 Cholesky
    takes ~0.6 s with 2 threads and ~3 ms with 1, which makes training 30x slower.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is optional
        return contextlib.nullcontext()
    import scipy.linalg  # noqa: F401 - scipy has its own OpenBLAS: load it first

    return threadpool_limits(1)


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def photo():
    return synthetic_photo(W, H), CameraIntrinsics.from_fov(W, H, 60.0)


@pytest.fixture(scope="module")
def scene(photo, model):
    image, intr = photo
    return analyse_image(image, intr, model.settings)


def render_planar_scene(width, height, cam_height, wall_z, seed, fov_deg=60.0):
    """A textured ground plane ``cam_height`` m below the camera and a wall at z = ``wall_z``.

    Returns
    -------
    image : ndarray (height, width, 3) float32 in [0, 1]
    depth : ndarray (height, width) float32, true z-depth in metres
    intrinsics : CameraIntrinsics
    """
    rng = np.random.default_rng(seed)
    k = CameraIntrinsics.from_fov(width, height, fov_deg)
    xn = np.broadcast_to((np.arange(width) - k.cx) / k.fx, (height, width))
    yn = np.broadcast_to(((np.arange(height) - k.cy) / k.fy)[:, None], (height, width))
    # ground y = cam_height (y down): z = cam_height / yn below the horizon
    zg = np.where(yn > 1e-9, cam_height / np.maximum(yn, 1e-9), np.inf)
    ground = zg < wall_z
    z = np.where(ground, zg, wall_z)
    X, Y = xn * z, yn * z
    noise = rng.uniform(-1, 1, (height, width))
    checker = (np.floor(X / 0.5) + np.floor(z / 0.5)) % 2           # 0.5 m tiles on the ground
    tone = 0.35 + 0.1 * checker + 0.05 * noise
    grass = np.stack([0.6 * tone, tone, 0.3 * tone], -1)
    bricks = ((np.floor(Y / 0.25) % 2) * 0.5 + np.floor(X / 0.5)) % 2  # 0.5 x 0.25 m bricks
    wt = 0.5 + 0.15 * bricks + 0.03 * noise
    wall = np.stack([wt, 0.55 * wt, 0.45 * wt], -1)
    image = np.where(ground[..., None], grass, wall)
    return np.clip(image, 0, 1).astype(np.float32), z.astype(np.float32), k


# --------------------------------------------------------------------------- shipped model

def test_estimate_depth_with_shipped_model(photo, model):
    image, intr = photo
    res = estimate_depth(image, intr, model)
    d = res.depth
    assert d.shape == (H, W) and d.dtype == np.float32
    assert np.isfinite(d).all()
    lo, hi = model.settings["min_depth"], model.settings["max_depth"]
    assert d.min() >= lo and d.max() <= hi and d.min() > 0
    # the result's parts agree with each other
    assert res.intrinsics == intr and res.method == "plane" and res.solver == "fast"
    assert res.labels.dtype == np.int32
    assert res.labels.shape == (res.work_intrinsics.height, res.work_intrinsics.width)
    assert res.alpha.shape == (res.labels.max() + 1, 3)
    assert res.labels.min() == 0
    assert res.edges.ndim == 2 and res.edges.shape[1] == 2
    assert res.y.shape == (len(res.edges),) and np.all((res.y >= 0) & (res.y <= 1))
    assert np.isfinite(res.objective) and res.objective >= 0
    for stage in ("filters", "superpixels", "features", "map"):
        assert res.timings[stage] >= 0


def test_working_copy_of_a_large_photo(model):
    """A photo above the working size is analysed small and answered at full size."""
    s = dict(model.settings, work_long=128, work_short=96)
    small = type(model)(model.feat_mean, model.feat_scale, model.theta, model.phi, model.psi,
                        settings=s)
    res = estimate_depth(synthetic_photo(W, H), CameraIntrinsics.from_fov(W, H), small)
    assert res.depth.shape == (H, W)
    assert res.labels.shape == (96, 128)
    assert (res.work_intrinsics.width, res.work_intrinsics.height) == (128, 96)
    assert res.alpha.shape[0] == res.labels.max() + 1


def test_fast_and_highs_solvers_agree(scene, model):
    fast, _ = solve_scene(scene, model, solver="fast")
    exact, _ = solve_scene(scene, model, solver="highs")
    assert fast.status == "optimal" and exact.status == "optimal"
    assert fast.objective == pytest.approx(exact.objective, rel=1e-3)
    # both objectives are of the same MRF
    mrf, _ = build_plane_mrf(scene, model)
    assert plane_mrf_objective(mrf, fast.alpha) == pytest.approx(fast.objective, rel=1e-9)
    assert plane_mrf_objective(mrf, exact.alpha) == pytest.approx(exact.objective, rel=1e-9)


def test_one_or_two_threads_give_the_same_analysis(photo, model, monkeypatch):
    from make3d.core.depth import analysis_threads

    image, intr = photo
    one = analyse_image(image, intr, model.settings, threads=1)
    two = analyse_image(image, intr, model.settings, threads=2)
    for a, b in zip(one.segmentations, two.segmentations):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(one.X, two.X)
    np.testing.assert_array_equal(one.E, two.E)
    monkeypatch.setenv("MAKE3D_THREADS", "1")
    assert analysis_threads() == 1
    monkeypatch.setenv("MAKE3D_THREADS", "many")
    with pytest.raises(InvalidInputError, match="MAKE3D_THREADS"):
        analysis_threads()


def test_pointwise_blend_in_the_plane_data_term(photo, model):
    import dataclasses

    from make3d.core.pointwise import (PointwiseModel, pointwise_depth_map,
                                       predict_pointwise)

    image, intr = photo
    grid = PointwiseModel.from_arrays(model.pointwise).grid_shape
    two = analyse_image(image, intr, model.settings, pointwise_grid=grid, threads=2)
    one = analyse_image(image, intr, model.settings, pointwise_grid=grid, threads=1)
    np.testing.assert_array_equal(one.pointwise.absolute, two.pointwise.absolute)
    sc = two
    h, w = sc.image.shape[:2]
    rng = pointwise_depth_map(predict_pointwise(PointwiseModel.from_arrays(model.pointwise),
                                                sc.pointwise, method="gaussian"), (h, w))
    lpw = np.log(rng[sc.pts_rows.astype(int), sc.pts_cols.astype(int)])

    def data_log(b):
        m = dataclasses.replace(model, settings=dict(model.settings, pointwise_blend=b))
        return np.log(build_plane_mrf(sc, m)[0].data_dhat)

    plane = np.log(build_plane_mrf(dataclasses.replace(sc, pointwise=None), model)[0].data_dhat)
    np.testing.assert_allclose(data_log(0.0), plane)
    np.testing.assert_allclose(data_log(1.0), lpw, rtol=1e-6)
    np.testing.assert_allclose(data_log(0.5), 0.5 * (plane + lpw), rtol=1e-6)
    assert np.abs(plane - lpw).max() > 0.05        # the two models do differ here
    # the pair terms keep the plane model's ranges
    np.testing.assert_array_equal(build_plane_mrf(sc, model)[0].pair_dhat,
                                  build_plane_mrf(dataclasses.replace(sc, pointwise=None),
                                                  model)[0].pair_dhat)
    # estimate_depth blends by the model's setting (0.5 by default), and 0 is the seed's PP-MRF
    assert model.settings["pointwise_blend"] == 0.5
    pure = dataclasses.replace(model, settings=dict(model.settings, pointwise_blend=0.0))
    a, b = estimate_depth(image, intr, model), estimate_depth(image, intr, pure)
    assert not np.array_equal(a.depth, b.depth)
    res, _ = solve_scene(dataclasses.replace(sc, pointwise=None), model)
    np.testing.assert_allclose(b.alpha, res.alpha, rtol=1e-9, atol=1e-12)


def test_pointwise_blend_setting_is_checked(model):
    import dataclasses

    from make3d.core.model import parse_settings

    assert parse_settings(["pointwise_blend=0.25"]) == {"pointwise_blend": 0.25}
    with pytest.raises(InvalidInputError, match="pointwise_blend must be within 0..1"):
        parse_settings(["pointwise_blend=1.5"])
    # a model's own settings are checked when it is made (so when a file is loaded)
    for bad, match in ((1.5, "within 0..1"), ("0.5", "finite number"), (float("nan"), "finite")):
        with pytest.raises(InvalidInputError, match=f"pointwise_blend must be .*{match}"):
            dataclasses.replace(model, settings=dict(model.settings, pointwise_blend=bad))
    with pytest.raises(InvalidInputError, match="sp_scales must be 3 positive numbers"):
        dataclasses.replace(model, settings=dict(model.settings, sp_scales=[1.0, 2.0]))


def test_blend_needs_a_gaussian_pointwise_mrf_and_a_photo_the_grid_fits(photo, model):
    import dataclasses

    from make3d.core.depth import uses_pointwise_blend
    from make3d.core.pointwise import PointwiseModel

    image, intr = photo
    assert uses_pointwise_blend(model)
    assert estimate_depth(image, intr, model).pointwise_blend == 0.5
    arrays = {k: v for k, v in model.pointwise.items() if not k.endswith("_gaussian")}
    assert PointwiseModel.from_arrays(arrays).kinds == ("laplacian",)
    lap = dataclasses.replace(model, pointwise=arrays)
    assert not uses_pointwise_blend(lap)
    res = estimate_depth(image, intr, lap)            # the plane model alone, no error
    assert res.pointwise_blend == 0.0
    small = synthetic_photo(71, 54)                   # narrower than the 72 x 54 patch grid
    assert estimate_depth(small, CameraIntrinsics.from_fov(71, 54), model).pointwise_blend == 0


def test_two_runs_give_identical_depth(photo, model):
    image, intr = photo
    a = estimate_depth(image, intr, model)
    b = estimate_depth(image.copy(), intr, model)
    assert a.depth.tobytes() == b.depth.tobytes()
    assert a.alpha.tobytes() == b.alpha.tobytes()


def test_terms_ablation(scene, model):
    full, _ = solve_scene(scene, model, terms=TERMS)
    data_only, _ = solve_scene(scene, model, terms=())
    assert not np.allclose(full.alpha, data_only.alpha, rtol=1e-3, atol=1e-6)
    mrf0, _ = build_plane_mrf(scene, model, terms=())
    assert mrf0.n_pairs == 0 and mrf0.n_data == len(scene.pts_sp)
    tol = 1e-3 * data_only.objective  # the solvers' certified relative accuracy
    e_data = plane_mrf_objective(mrf0, data_only.alpha)
    e_full = plane_mrf_objective(mrf0, full.alpha)
    assert e_data <= e_full + tol
    assert e_full > e_data + tol  # the pair terms pulled the planes away from their data
    # with no pair terms each superpixel follows its own data only: per superpixel,
    # its plane fits its points at least as well as the full MRF's plane does
    K = mrf0.n_planes

    def per_plane(alpha):
        rd = np.einsum("ij,ij->i", mrf0.data_ray, alpha[mrf0.data_plane])
        r = mrf0.data_weight * np.abs(mrf0.data_dhat * rd - 1.0)
        return np.bincount(mrf0.data_plane, weights=r, minlength=K)

    assert np.all(per_plane(data_only.alpha) <= per_plane(full.alpha) + tol)


def test_pair_terms_individually(scene, model):
    sizes = {t: build_plane_mrf(scene, model, terms=(t,))[0].n_pairs for t in TERMS}
    full = build_plane_mrf(scene, model)[0].n_pairs
    assert sizes["connect"] > 0 and sizes["coplanar"] == 2 * len(scene.graph.edges)
    assert sum(sizes.values()) == full


def test_planes_to_depth_known_planes():
    from make3d.core.depth import planes_to_depth

    work = CameraIntrinsics.from_fov(48, 36, 60.0)
    full = CameraIntrinsics.from_fov(96, 72, 60.0)
    labels = np.zeros((36, 48), np.int32)
    labels[:, 24:] = 1
    labels[30:, :] = 2
    alpha = np.array([[0.0, 0.0, 1 / 5.0],     # wall at z = 5 m
                      [0.0, 0.0, -1 / 5.0],    # a plane behind the camera
                      [0.0, 0.0, 1 / 0.05]])   # nearer than min_depth
    s = {"min_depth": 0.2, "max_depth": 80.0}
    d = planes_to_depth(labels, alpha, work, full, s)
    assert d.shape == (72, 96) and d.dtype == np.float32 and np.isfinite(d).all()
    np.testing.assert_allclose(d[:60, :48], 5.0, rtol=1e-6)
    assert np.all(d[:60, 48:] == 80.0) and np.all(d[60:] == np.float32(0.2))


# --------------------------------------------------------------------------- bad inputs

def test_bad_inputs_raise_invalid_input(model):
    intr = CameraIntrinsics.from_fov(W, H)
    grey = synthetic_photo(W, H).mean(axis=2)
    with pytest.raises(InvalidInputError, match="RGB"):
        estimate_depth(grey, intr, model)
    with pytest.raises(InvalidInputError, match="16"):
        estimate_depth(np.zeros((10, 10, 3), np.float32), CameraIntrinsics.from_fov(10, 10),
                       model)
    with pytest.raises(InvalidInputError, match="intrinsics"):
        estimate_depth(synthetic_photo(W, H), CameraIntrinsics.from_fov(W + 2, H), model)
    with pytest.raises(InvalidInputError, match="method"):
        estimate_depth(synthetic_photo(W, H), intr, model, method="magic")
    with pytest.raises(InvalidInputError, match="terms"):
        estimate_depth(synthetic_photo(W, H), intr, model, terms=("connect", "gravity"))


@pytest.mark.parametrize("dtype", [np.int64, np.int16, np.uint32, bool])
def test_images_of_other_dtypes_are_refused_not_misread(model, dtype):
    # an astype(int) copy of an 8-bit photo, divided by int64's maximum, was a black photo
    # whose depth came out 10 times too far, silently
    u8 = (synthetic_photo(W, H) * 255).astype(np.uint8)
    with pytest.raises(InvalidInputError, match=f"dtype {np.dtype(dtype)}.*uint8 .*uint16"):
        estimate_depth(u8.astype(dtype), CameraIntrinsics.from_fov(W, H), model)


def test_8bit_values_in_a_uint16_image_are_warned_about(model):
    u8 = (synthetic_photo(W, H) * 255).astype(np.uint8)
    with pytest.warns(UserWarning, match="uint16 but no value exceeds 255"):
        estimate_depth(u8.astype(np.uint16), CameraIntrinsics.from_fov(W, H), model)


@pytest.mark.parametrize("scale, shift", [(255.0, 0.0), (1.0, -0.5)])
def test_float_image_outside_unit_range_is_refused(model, scale, shift):
    """A 0..255 float (or mean-removed) photo used to give a wrong depth silently."""
    img = np.random.default_rng(0).uniform(0, 1, (48, 64, 3)) * scale + shift
    k = CameraIntrinsics.from_fov(64, 48, 60.0)
    for run in (lambda: estimate_depth(img, k, model), lambda: analyse_image(img, k)):
        with pytest.raises(InvalidInputError, match=r"image is a float image with values in "
                                                    r".*must be in \[0, 1\]; divide 8-bit data "
                                                    r"by 255 \(or pass it as uint8\)"):
            run()
    nan = np.full((48, 64, 3), 0.5)
    nan[3, 3, 0] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        estimate_depth(nan, k, model)


def test_missing_model_is_one_clear_error(scene):
    k = CameraIntrinsics.from_fov(W, H)
    with pytest.raises(InvalidInputError, match=r"estimate_depth needs a depth model, got None; "
                                                r"pass make3d.io.models.load_model\(\)"):
        estimate_depth(synthetic_photo(W, H), k, None)
    with pytest.raises(InvalidInputError, match="build_plane_mrf needs a depth model"):
        build_plane_mrf(scene, None)
    with pytest.raises(InvalidInputError, match="got a str"):
        solve_scene(scene, "default.npz")
    with pytest.raises(InvalidInputError, match="check_method needs a depth model"):
        check_method(None, "point-laplacian")


def test_check_method_names_the_option(model):
    from dataclasses import replace

    bare = replace(model, pointwise=None)
    with pytest.raises(InvalidInputError, match="so --method point-laplacian cannot run; "
                                                "use --method plane"):
        check_method(bare, "point-laplacian")
    with pytest.raises(InvalidInputError, match="so --fusion point-laplacian cannot run; "
                                                "use --fusion plane"):
        check_method(bare, "point-laplacian", "model m.npz", option="--fusion")
    check_method(model, "plane", option="--fusion")


def test_unknown_term_in_build_plane_mrf(scene, model):
    with pytest.raises(InvalidInputError, match="gravity"):
        build_plane_mrf(scene, model, terms=("gravity",))


def test_integer_image_is_scaled(photo, model):
    image, intr = photo
    as_u8 = np.rint(image * 255).astype(np.uint8)
    a = estimate_depth(as_u8, intr, model)
    b = estimate_depth(as_u8.astype(np.float32) / 255, intr, model)
    np.testing.assert_array_equal(a.depth, b.depth)


@pytest.mark.parametrize("method", ["point-gaussian", "point-laplacian"])
def test_pointwise_methods(photo, model, method):
    image, intr = photo
    if model.pointwise is None:
        with pytest.raises(InvalidInputError, match="point-wise"):
            estimate_depth(image, intr, model, method=method)
        return
    res = estimate_depth(image, intr, model, method=method)
    d = res.depth
    assert d.shape == (H, W) and d.dtype == np.float32 and np.isfinite(d).all()
    assert d.min() >= model.settings["min_depth"] and d.max() <= model.settings["max_depth"]
    assert res.method == method and res.alpha is None and res.labels is None


# --------------------------------------------------------------------------- training

@pytest.mark.slow
def test_trained_model_beats_constant_depth_on_planar_scenes():
    from make3d.core.training import collect_scene_data, train_depth_model

    tw, th = 160, 120
    train = [(1.5, 12.0), (1.7, 20.0), (1.3, 8.0)]
    samples = []
    for i, (cam_h, wall_z) in enumerate(train):
        img, z, k = render_planar_scene(tw, th, cam_h, wall_z, seed=i)
        samples.append(DepthSample(f"planar/{i}", f"planar{i}", img, z, "z", k, "synthetic"))
    with one_blas_thread():
        rows = [collect_scene_data(s) for s in samples]
        assert all(len(r.log_range) > 100 and len(r.y) == len(r.E) for r in rows)
        trained = train_depth_model(rows, meta={"training_data": [s.name for s in samples]})
    assert trained.meta["training_data"] == [s.name for s in samples]
    assert trained.meta["fit"]["train_images"] == 3
    # held-out rendering of the same kind
    img, z, k = render_planar_scene(tw, th, 1.55, 14.0, seed=9)
    res = estimate_depth(img, k, trained)
    median = float(np.median(np.concatenate([s.depth.ravel() for s in samples])))
    model_err = summarise([depth_errors(res.depth, z)])
    const_err = summarise([depth_errors(np.full_like(z, median), z)])
    assert model_err["n"] == z.size
    assert model_err["log10"] < 0.5 * const_err["log10"], (model_err, const_err)
    assert model_err["delta1"] > const_err["delta1"]


def test_wrong_kinds_of_arguments_are_refused_before_any_work(model):
    img = synthetic_photo(W, H)
    intr = CameraIntrinsics.from_fov(W, H)
    with pytest.raises(InvalidInputError, match="intrinsics must be a make3d.core.camera."
                                                "CameraIntrinsics, got ndarray.*from_matrix"):
        estimate_depth(img, intr.K, model)
    with pytest.raises(InvalidInputError, match="solver must be one of"):
        estimate_depth(img, intr, model, solver="bogus", method="point-gaussian")
    with pytest.raises(InvalidInputError, match="callback must be callable"):
        estimate_depth(img, intr, model, callback="progress")
