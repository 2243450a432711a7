"""make3d stereo against OpenCV on real pairs with true disparity (issue 5, seed Table 3.1).

Usage: python bench/stereo.py DATA [--cache DIR] [--folds 4] [--train-data SPEC ...]
                              [--disjoint] [--pointwise-cv] [--max-scenes N] [--no-skimage]
                              [--train-only] [--speed-only] [--fusion-size WxH] [--json]

DATA is a folder of Middlebury scenes (e.g. ../shared/data/stereo with middlebury2014Q/ and
middlebury2001_2003/) or a `make3d synth --stereo B` folder (synth:DIR; exact calibration,
true disparity fx*B/z, non-occluded mask from the right view's depth); scikit-image's bundled
Motorcycle pair is added unless --no-skimage. The seed's Table 3.1 setting (outdoor, up to
80 m, a Bumblebee with an 11.7 cm baseline) is made with e.g.

    make3d --seed 0 synth outdoor --count 120 --size 640x480 --stereo 0.117 --out train
    make3d --seed 100 synth outdoor --count 40 --size 640x480 --stereo 0.117 --out test
    python bench/stereo.py synth:test --train-data synth:train --disjoint --no-skimage

(--disjoint: the test pairs are not in --train-data, so one model is trained on all of it).

Leave-scene-out: the shipped model was trained on these scenes, so the monocular part of every
"mono" and "fused" row comes from a model trained without the test scene. The scenes (of the
training data, --train-data, default DATA and its sibling rgbd/ folder as for the shipped
model, and of the test pairs) are dealt round robin into --folds folds; fold k's model is
trained on every photo with true depth outside fold k (theta's L1 penalties as the shipped
model's recipe chose them, from its metadata; the point-wise ridge and smoothness too, or,
with --pointwise-cv, chosen by each fold on its own training photos as `make3d train
--pointwise-ridge auto --pointwise-smoothness auto` does: the values chosen on the real photos
do not suit another training set) and tested on fold k's pairs. Models are
cached in --cache (default ~/.cache/make3d/bench_stereo): the first run trains them, later
runs load them; the evaluation itself takes about 6 minutes.

Rows per scene (disparity errors on the non-occluded pixels with true disparity where the data
set marks occlusion (2014Q, Tsukuba), on every pixel with true disparity elsewhere; bad-x = % of
the pixels a method gave a value for with |error| > x px; invalid % = pixels it left out;
b2+inv = bad-2 with the invalid pixels counted as bad, i.e. at 100 % density; dense methods
have 0 % invalid):
  opencv-bm             cv2.StereoBM (raw)
  opencv-sgbm           cv2.StereoSGBM (raw)
  opencv-sgbm-filled    cv2.StereoSGBM, holes filled row-wise with the farther neighbour
  ours-sad              make3d SAD matcher (uniqueness, left-right check, sub-pixel), raw
  ours-sgbm             make3d's SGBM backend (the fused model's stereo cue: OpenCV SGBM with
                        the images padded on the left so the left border is matched), raw
  ours-sgbm-filled      the same, holes filled as opencv-sgbm-filled (fusion without mono)
  mono                  monocular plane MRF alone (leave-scene-out model), dense
  fused                 make3d stereo: SGBM backend + mono in the plane MRF (the default)
  fused-sad             the same with the SAD backend
  fused-point           SGBM backend + mono in the point-wise Laplacian MRF (Eq. 3.2)
Depth errors (log10, rel) are on the same pixels, in z-depth (scenes without calibration
get a nominal one; log10/rel of stereo-based rows do not depend on it; mono rows are left
out there). Seconds per megapixel: median of --repeats runs, one after another, same pair;
the fused rows match in a second thread while the monocular analysis runs (parallel=True).
Also printed: bad-2 by region (where OpenCV SGBM left holes at the left border, its other holes,
the pixels it matched), the fused / SGBM time ratio from alternating runs on every pair, and
the same ratio on the Motorcycle pair at quarter and half Middlebury size.

Table 3.1 rows (seed order), point-wise models on the 54 x 72 patch grid, log10 of patch
depths at 100 % density: Baseline (mean training log depth), Stereo (raw SAD stereo, holes
set to the baseline), Stereo (smooth) (Laplacian MRF with the stereo term and constant
smoothing, no mono term), Mono (Gaussian), Mono (Laplacian), Stereo+Mono (Laplacian, Eq. 3.2,
with the stereo term's weight learned per fold on the fold's training pairs, as `make3d
train` does: make3d.core.stereo.fit_stereo_weight).
"""

import argparse
import hashlib
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

SEED_T31 = {"Baseline": ".341", "Stereo": ".138", "Stereo (smooth)": ".088",
            "Mono (Gaussian)": ".093", "Mono (Laplacian)": ".090", "Stereo+Mono": ".074"}


def log(msg):
    print(msg, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- fold models

#: Training points per photo of the plane model, as the shipped recipe (`make3d train
#: --max-points`); without a cap 120 synthetic photos need over 20 GB.
MAX_POINTS = 4000


def scene_folds(scenes, n_folds):
    """Fold of each scene name: round robin over the sorted names (as bench/depth_ablation)."""
    names = sorted(set(scenes))
    return {s: k % n_folds for k, s in enumerate(names)}


def default_train_specs(data):
    data = Path(data)
    specs = [str(data)]
    if (data.parent / "rgbd").is_dir():
        specs.append(str(data.parent / "rgbd"))
    return specs


def fold_models(train_specs, n_folds, cache, seed=0, pointwise_cv=False):
    """One DepthModel (plane + point-wise) per fold, trained without that fold's scenes.

    ``n_folds=1`` trains one model on all the training data (for test pairs that are not
    part of it, see ``--disjoint``).

    Returns
    -------
    models : list of DepthModel
    fold_of : dict scene -> fold
    """
    from make3d.core.model import DEFAULT_SETTINGS
    from make3d.io.datasets import open_dataset
    from make3d.io.models import load_model, save_model

    settings = dict(DEFAULT_SETTINGS)
    # theta's L1 penalties as the shipped model's recipe chose them (--band-penalty auto
    # picked 1 on ../shared/data); the fold models are that recipe without the fold
    shipped = load_model().meta
    fit = shipped.get("fit", {})
    penalties = {"shared_penalty": float(fit.get("shared_penalty", 1e-3)),
                 "band_penalty": float(fit.get("band_penalty", 1e-2))}
    # and the point-wise ridge and smoothness it chose (--pointwise-ridge/-smoothness auto)
    ridge = shipped.get("pointwise_ridge", 10.0)
    smoothness = shipped.get("pointwise_smoothness", 1.0)
    entries = []  # (spec, index, name, scene)
    for spec in train_specs:
        ds = open_dataset(spec)
        for i, (name, scene) in enumerate(zip(ds.sample_names, ds.scenes)):
            entries.append((spec, i, name, scene))
    fold_of = scene_folds([e[3] for e in entries], n_folds)
    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    key_parts = [sorted(e[2] for e in entries), n_folds, seed, settings, MAX_POINTS,
                 # the point-wise Laplacian's fit changed on 2026-12-22 (least-squares
                 # scales, a quadratic ridge): older caches hold the former fit
                 "pointwise-fit-2"]
    if penalties != {"shared_penalty": 1e-3, "band_penalty": 1e-2}:  # older caches stay valid
        key_parts.append(penalties)
    if ridge != 10.0:
        key_parts.append({"pointwise_ridge": ridge})
    if pointwise_cv:
        key_parts.append("pointwise_cv")
    elif smoothness != 1.0:
        key_parts.append({"pointwise_smoothness": smoothness})
    key = hashlib.sha1(json.dumps(key_parts, sort_keys=True).encode()).hexdigest()[:10]
    paths = [cache / f"fold{k}of{n_folds}_{key}.npz" for k in range(n_folds)]
    if all(p.is_file() for p in paths):
        return [load_model(p) for p in paths], fold_of

    from make3d.core.depth import analyse_image
    from make3d.core.pointwise import fit_pointwise
    from make3d.core.training import (collect_scene_data, pointwise_training_data,
                                      train_depth_model)

    t0 = time.perf_counter()
    rows, pw, scenes, names = [], [], [], []
    for spec, i, name, scene in entries:
        s = open_dataset(spec)[i]
        if s.depth is None:
            continue
        sc = analyse_image(s.image, s.intrinsics, settings)
        rows.append(collect_scene_data(s, settings, scene=sc))
        pw.append(pointwise_training_data(s, settings))
        scenes.append(scene)
        names.append(name)
    log(f"training features of {len(rows)} photos: {time.perf_counter() - t0:.0f} s")
    models = []
    for k, path in enumerate(paths):
        if path.is_file():
            models.append(load_model(path))
            continue
        t1 = time.perf_counter()
        train = [j for j, sc in enumerate(scenes) if n_folds == 1 or fold_of[sc] != k]
        model = train_depth_model([rows[j] for j in train], settings=settings, rng=seed,
                                  max_points=MAX_POINTS, **penalties,
                                  meta={"training_data": {"images": [names[j] for j in train]},
                                        "command": f"bench/stereo.py fold {k} of {n_folds}"})
        fold_ridge, fold_smooth = ridge, smoothness
        if pointwise_cv:  # chosen on this fold's training photos only
            from make3d.core.training import select_pointwise_regularisation
            sel = select_pointwise_regularisation(
                [pw[j][0] for j in train], [pw[j][1] for j in train],
                [scenes[j] for j in train], rng=seed)
            fold_ridge, fold_smooth = sel.ridge, sel.smoothness
            model.meta["pointwise_ridge"], model.meta["pointwise_smoothness"] = \
                fold_ridge, fold_smooth
            log(f"fold {k + 1}/{n_folds}: point-wise ridge {fold_ridge}, smoothness "
                f"{fold_smooth} by CV")
        pm = fit_pointwise([pw[j][0] for j in train], [pw[j][1] for j in train], rng=seed,
                           ridge=fold_ridge, smoothness=fold_smooth)
        model.pointwise = pm.to_arrays()
        save_model(path, model)
        models.append(model)
        log(f"fold {k + 1}/{n_folds}: trained on {len(train)} photos in "
            f"{time.perf_counter() - t1:.0f} s -> {path}")
    return models, fold_of


def fold_stereo_weights(train_specs, fold_of, models, n_folds):
    """Learn each fold model's stereo weight (Eq. 3.2) on its own training pairs.

    As ``make3d train`` does (``fit_stereo_weight``), on the training photos that are
    metric stereo pairs and outside the fold (all of them with one fold). Sets
    ``model.pointwise["stereo_weight"]``; returns one dict per fold (factor, pairs, errors).
    """
    from make3d.core.pointwise import PointwiseModel
    from make3d.core.stereo import STEREO_WEIGHT_MAX_PAIRS, fit_stereo_weight, spread_subset
    from make3d.io.datasets import open_dataset, stereo_training_case

    t0 = time.perf_counter()
    grid = PointwiseModel.from_arrays(models[0].pointwise).grid_shape
    cases = {}   # (spec, index) -> FusionCase or None, built when first needed
    samples = [(spec, i, scene) for spec in train_specs
               for i, scene in enumerate(open_dataset(spec).scenes)]

    def case(spec, i, scene):
        if (spec, i) not in cases:
            cases[spec, i] = stereo_training_case(open_dataset(spec)[i], grid,
                                                  models[0].settings)
        return cases[spec, i]

    out = []
    for k, model in enumerate(models):
        # as make3d train: at most STEREO_WEIGHT_MAX_PAIRS evenly spaced training pairs
        mine = [c for sp, i, sc in samples if n_folds == 1 or fold_of[sc] != k
                if (c := case(sp, i, sc)) is not None]
        mine = [mine[j] for j in spread_subset(len(mine), STEREO_WEIGHT_MAX_PAIRS)]
        pm = PointwiseModel.from_arrays(model.pointwise)
        if not mine:
            out.append({"factor": pm.stereo_weight, "pairs": 0})
            continue
        f, errors = fit_stereo_weight(mine, pm)
        model.pointwise = dict(model.pointwise, stereo_weight=np.array(f))
        out.append({"factor": f, "pairs": len(mine), "errors": errors})
    log(f"stereo weights {[o['factor'] for o in out]} learned on the folds' training pairs "
        f"({time.perf_counter() - t0:.0f} s)")
    return out


def main_train_only(a):
    t0 = time.perf_counter()
    specs = a.train_data or default_train_specs(a.data)
    fold_models(specs, 1 if a.disjoint else a.folds, a.cache, a.seed, a.pointwise_cv)
    log(f"fold models ready in {time.perf_counter() - t0:.0f} s")


def fold_baselines(train_specs, fold_of, n_folds):
    """Mean natural-log training range of each fold (the seed's "Baseline")."""
    from make3d.core.training import truth_range
    from make3d.io.datasets import open_dataset

    sums = np.zeros(n_folds)
    counts = np.zeros(n_folds)
    for spec in train_specs:
        ds = open_dataset(spec)
        for i, scene in enumerate(ds.scenes):
            s = ds[i]
            if s.depth is None:
                continue
            r = truth_range(s, 80.0)
            v = float(np.nanmean(np.log(r)))
            for k in range(n_folds):
                if n_folds == 1 or fold_of[scene] != k:
                    sums[k] += v
                    counts[k] += 1
    return sums / np.maximum(counts, 1)


# --------------------------------------------------------------------------- test pairs

#: Calibration of scikit-image's Motorcycle pair (Middlebury 2014 Motorcycle, quarter size,
#: from the scene's calib.txt; scikit-image crops it to 500 rows).
SKIMAGE_MOTORCYCLE = dict(fx=999.421, fy=999.421, cx=294.182, cy=252.932, baseline_m=0.193001,
                          doffs=32.778, ndisp=70)
#: Nominal calibration of the uncalibrated 2001/2003 scenes: the default field of view and a
#: 0.1 m baseline (disparity errors and the log10/rel of stereo-based rows do not depend on it).
NOMINAL_BASELINE_M = 0.1


def test_pairs(data, use_skimage=True, max_scenes=None):
    """(name, scene, left, right, true disparity, eval mask, calib, calibrated)."""
    from PIL import Image

    from make3d.core.stereo import StereoCalib
    from make3d.io.datasets import open_dataset, stereo_pair

    ds = open_dataset(data)
    out = []
    for i in range(len(ds)):
        s = ds[i]
        rp = s.meta.get("image_right_path")
        if rp is None:
            log(f"{s.name}: no right view in the folder, skipped")
            continue
        left = np.asarray(Image.open(s.meta["image_path"]).convert("RGB"))
        right = np.asarray(Image.open(rp).convert("RGB"))
        H, W = left.shape[:2]
        gt = s.disparity
        mask = np.isfinite(gt) & (gt > 0)
        if "mask_nonocc" in s.meta:
            mask &= s.meta["mask_nonocc"]
        metric = stereo_pair(s)          # Middlebury 2014 calib.txt, make3d synth --stereo
        if metric is not None:
            calib, calibrated = metric[2], True
        else:
            f = s.intrinsics.fx
            calib, calibrated = StereoCalib.from_focal_baseline(f, NOMINAL_BASELINE_M, W, H), False
        out.append((s.name, s.scene, left, right, gt, mask, calib, calibrated))
    if use_skimage:
        import skimage.data

        left, right, gt = skimage.data.stereo_motorcycle()
        gt = np.where(np.isfinite(gt), gt, np.nan).astype(np.float32)
        H, W = gt.shape
        calib = StereoCalib(width=W, height=H, **SKIMAGE_MOTORCYCLE)
        out.append(("skimage/motorcycle", "middlebury/motorcycle", left, right, gt,
                    np.isfinite(gt), calib, True))
    if max_scenes:
        out = out[:max_scenes]
    return out


# --------------------------------------------------------------------------- metrics

def disparity_errors(pred, gt, mask, calib, calibrated):
    """bad-1/bad-2 (% of valid masked pixels), invalid %, log10 and rel of z-depth."""
    valid = mask & np.isfinite(pred)
    n = int(mask.sum())
    e = np.abs(pred - gt)[valid]
    out = {"invalid": 100.0 * (1 - valid.sum() / max(n, 1)),
           "bad1": 100.0 * float(np.mean(e > 1)) if e.size else float("nan"),
           "bad2": 100.0 * float(np.mean(e > 2)) if e.size else float("nan"),
           # invalid pixels counted as bad: the figure at 100 % density
           "bad2_all": 100.0 * (float(np.sum(e > 2)) + n - valid.sum()) / max(n, 1)}
    zp = calib.depth(pred)[valid]
    zt = calib.depth(gt)[valid]
    ok = np.isfinite(zp) & np.isfinite(zt) & (zp > 0) & (zt > 0)
    out["log10"] = float(np.mean(np.abs(np.log10(zp[ok] / zt[ok])))) if ok.any() else float("nan")
    out["rel"] = float(np.mean(np.abs(zp[ok] - zt[ok]) / zt[ok])) if ok.any() else float("nan")
    return out


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


def opencv_bm(left, right, lo, num):
    import cv2

    from make3d.core.stereo import to_gray

    L = np.clip(to_gray(left), 0, 255).astype(np.uint8)
    R = np.clip(to_gray(right), 0, 255).astype(np.uint8)
    bm = cv2.StereoBM_create(numDisparities=num, blockSize=15)
    bm.setMinDisparity(lo)
    raw = bm.compute(L, R)
    d = raw.astype(np.float32) / 16.0
    d[raw < lo * 16] = np.nan
    return d


def opencv_sgbm_raw(left, right, lo, num):
    """Plain cv2.StereoSGBM (make3d's settings, no padding, no extra rejection)."""
    from make3d.core.stereo import opencv_sgbm, to_gray

    L = np.clip(to_gray(left), 0, 255).astype(np.uint8)
    R = np.clip(to_gray(right), 0, 255).astype(np.uint8)
    raw = opencv_sgbm(lo, num).compute(L, R)
    d = raw.astype(np.float32) / 16.0
    d[raw < lo * 16] = np.nan
    return d


ROWS = ("opencv-bm", "opencv-sgbm", "opencv-sgbm-filled", "ours-sad", "ours-sgbm",
        "ours-sgbm-filled", "mono", "fused", "fused-sad", "fused-point")
T31 = tuple(SEED_T31)


def evaluate_pair(pair, model, baseline_log, repeats):
    """Every row of the main table and of Table 3.1 on one pair."""
    from make3d.core.camera import z_to_range
    from make3d.core.depth import estimate_depth
    from make3d.core.filters import filter_bank
    from make3d.core.imageops import working_copy
    from make3d.core.pointwise import (PointwiseModel, patch_log_depth, pointwise_features,
                                       predict_pointwise)
    from make3d.core.stereo import (check_pair, check_rectified, disparity_range,
                                    estimate_stereo_depth, fill_holes, fuse_pointwise_grid,
                                    smooth_stereo_grid, stereo_grid_terms)

    name, scene, left, right, gt, mask, calib, calibrated = pair
    H, W = gt.shape
    mp = H * W / 1e6
    L, R = check_pair(left, right)
    dx = check_rectified(L, R)["dx"]
    mx = calib.ndisp
    lo, num = disparity_range(W, dx, min_disparity=0 if mx else None, max_disparity=mx)
    rng_kw = dict(min_disparity=lo, max_disparity=lo + num)
    leftf = left.astype(np.float32) / 255.0
    rows, secs = {}, {}
    d, secs["opencv-bm"] = timed(lambda: opencv_bm(left, right, lo, num), repeats)
    rows["opencv-bm"] = d
    d, secs["opencv-sgbm"] = timed(lambda: opencv_sgbm_raw(left, right, lo, num), repeats)
    rows["opencv-sgbm"] = d
    rows["opencv-sgbm-filled"], t = timed(lambda: fill_holes(d), repeats)
    secs["opencv-sgbm-filled"] = secs["opencv-sgbm"] + t
    res_sad, secs["ours-sad"] = timed(lambda: estimate_stereo_depth(
        left, right, calib, backend="sad", fusion="none", **rng_kw), repeats)
    rows["ours-sad"] = res_sad.disparity
    r, secs["ours-sgbm"] = timed(lambda: estimate_stereo_depth(
        left, right, calib, backend="sgbm", fusion="none", **rng_kw), repeats)
    rows["ours-sgbm"] = r.disparity
    rows["ours-sgbm-filled"], t = timed(lambda: fill_holes(r.disparity), repeats)
    secs["ours-sgbm-filled"] = secs["ours-sgbm"] + t
    mono, secs["mono"] = timed(lambda: estimate_depth(leftf, calib.intrinsics, model), repeats)
    rows["mono"] = calib.disparity(mono.depth) if calibrated else None
    for row, kw in (("fused", dict(backend="sgbm", fusion="plane")),
                    ("fused-sad", dict(backend="sad", fusion="plane")),
                    ("fused-point", dict(backend="sgbm", fusion="point-laplacian"))):
        r, secs[row] = timed(lambda: estimate_stereo_depth(left, right, calib, model, **kw,
                                                           **rng_kw), repeats)
        rows[row] = r.disparity
    # the SGBM / fused speed ratio, measured side by side (alternating runs)
    ratio = []
    for _ in range(repeats):
        _, ts = timed(lambda: opencv_sgbm_raw(left, right, lo, num), 1)
        _, tf = timed(lambda: estimate_stereo_depth(left, right, calib, model, **rng_kw), 1)
        ratio.append(tf / ts)
    result = {"name": name, "calibrated": calibrated, "size": [W, H],
              "range": [lo, lo + num], "fused_over_sgbm_time": statistics.median(ratio),
              "rows": {}}
    for row in ROWS:
        if rows[row] is None:
            continue
        m = disparity_errors(rows[row], gt, mask, calib, calibrated)
        if not calibrated and row == "mono":
            m["log10"] = m["rel"] = float("nan")
        m["s_per_mp"] = secs[row] / mp
        result["rows"][row] = m

    # where the gain is: pixels OpenCV SGBM left empty (its left border and the rest), and
    # the pixels it matched
    holes = ~np.isfinite(rows["opencv-sgbm"])
    border = np.zeros_like(holes)
    border[:, :lo + num] = True
    regions = {"sgbm-border": holes & border, "sgbm-holes": holes & ~border,
               "sgbm-matched": ~holes}
    result["regions"] = {}
    for reg, rm in regions.items():
        m = mask & rm
        result["regions"][reg] = {"share": 100.0 * m.sum() / max(mask.sum(), 1)}
        for row in ("opencv-sgbm-filled", "fused"):
            e = np.abs(rows[row] - gt)[m]
            result["regions"][reg][row] = 100.0 * float(np.mean(e > 2)) if e.size else None

    # Table 3.1: point-wise models on the patch grid (calibrated pairs only)
    if calibrated:
        pm = PointwiseModel.from_arrays(model.pointwise)
        intr = calib.intrinsics
        truth = z_to_range(np.where(mask, calib.depth(gt), np.nan), intr)
        t_grid = patch_log_depth(truth, pm.grid_shape, min_valid=0.5).astype(np.float64)
        tm = np.isfinite(t_grid)
        s = model.settings
        work, _ = working_copy(leftf, intr, s["work_long"], s["work_short"])
        feats = pointwise_features(filter_bank(work), pm.grid_shape)
        target, weight = stereo_grid_terms(res_sad.stereo, calib, pm.grid_shape)
        grids = {"Baseline": np.full(pm.grid_shape, baseline_log),
                 "Stereo": np.where(weight > 0, target, baseline_log),
                 "Stereo (smooth)": smooth_stereo_grid(target, weight),
                 "Mono (Gaussian)": predict_pointwise(pm, feats, method="gaussian"),
                 "Mono (Laplacian)": predict_pointwise(pm, feats, method="laplacian"),
                 "Stereo+Mono": fuse_pointwise_grid(pm, feats, target, weight)[0]}
        result["table31"] = {k: float(np.mean(np.abs(g[tm] - t_grid[tm])) / np.log(10))
                             for k, g in grids.items()}
    return result


def mean_rows(results, row, keys=("bad1", "bad2", "invalid", "bad2_all", "log10", "rel",
                                   "s_per_mp")):
    out = {}
    for k in keys:
        v = [r["rows"][row][k] for r in results if row in r["rows"]
             and np.isfinite(r["rows"][row][k])]
        out[k] = float(np.mean(v)) if v else float("nan")
        out[f"n_{k}"] = len(v)
    return out


def speed_by_size(model, repeats, factors=(1, 2)):
    """OpenCV SGBM and fused times on the Motorcycle pair at quarter and half Middlebury size."""
    import cv2
    import skimage.data

    from make3d.core.stereo import StereoCalib, estimate_stereo_depth

    left, right, _ = skimage.data.stereo_motorcycle()
    out = []
    for f in factors:
        L = cv2.resize(left, None, fx=f, fy=f, interpolation=cv2.INTER_CUBIC) if f != 1 else left
        R = cv2.resize(right, None, fx=f, fy=f, interpolation=cv2.INTER_CUBIC) if f != 1 else right
        H, W = L.shape[:2]
        c = SKIMAGE_MOTORCYCLE
        calib = StereoCalib(c["fx"] * f, c["fy"] * f, c["cx"] * f, c["cy"] * f, c["baseline_m"],
                            W, H, c["doffs"] * f, c["ndisp"] * f)
        num = int(16 * np.ceil(c["ndisp"] * f / 16))
        estimate_stereo_depth(L, R, calib, model)       # warm-up
        ts, tf = [], []
        for _ in range(max(repeats, 3)):
            ts.append(timed(lambda: opencv_sgbm_raw(L, R, 0, num), 1)[1])
            tf.append(timed(lambda: estimate_stereo_depth(L, R, calib, model), 1)[1])
        out.append({"size": f"{W}x{H}", "disparities": num, "sgbm_s": statistics.median(ts),
                    "fused_s": statistics.median(tf),
                    "ratio": statistics.median(tf) / statistics.median(ts)})
    return out


def print_report(results, folds, speed=None, weights=None):
    def f(x, w=6, p=1):
        return f"{'n/a':>{w}}" if not np.isfinite(x) else f"{x:>{w}.{p}f}"

    head = (f"{'method':<20} {'bad-1':>6} {'bad-2':>6} {'inval%':>6} {'b2+inv':>6} "
            f"{'log10':>7} {'rel':>6} {'s/MP':>6}")
    for r in results:
        print(f"\n[{r['name']}] {r['size'][0]}x{r['size'][1]}, disparity {r['range'][0]}.."
              f"{r['range'][1]}{'' if r['calibrated'] else ', nominal calibration'}; "
              f"fused/SGBM time {r['fused_over_sgbm_time']:.1f}x")
        print(head)
        for row, m in r["rows"].items():
            print(f"{row:<20} {f(m['bad1'])} {f(m['bad2'])} {f(m['invalid'])} "
                  f"{f(m['bad2_all'])} {f(m['log10'], 7, 4)} {f(m['rel'], 6, 3)} "
                  f"{f(m['s_per_mp'], 6, 2)}")
    print(f"\n[average over {len(results)} pairs; log10/rel of mono over calibrated pairs "
          f"only; leave-scene-out, {folds} folds]")
    print(head)
    for row in ROWS:
        m = mean_rows(results, row)
        print(f"{row:<20} {f(m['bad1'])} {f(m['bad2'])} {f(m['invalid'])} "
              f"{f(m['bad2_all'])} {f(m['log10'], 7, 4)} {f(m['rel'], 6, 3)} "
              f"{f(m['s_per_mp'], 6, 2)}")
    cal = [r for r in results if "table31" in r]
    print(f"\n[seed Table 3.1 on {len(cal)} calibrated pairs: log10 of patch depth, "
          f"100% density]")
    print(f"{'algorithm':<18} {'ours':>7}   seed (All)")
    for k in T31:
        v = np.mean([r["table31"][k] for r in cal]) if cal else float("nan")
        print(f"{k:<18} {f(v, 7, 5)}   {SEED_T31[k]}")
    if weights:
        print("Stereo+Mono's stereo weight, learned per fold on its training pairs "
              "(fit_stereo_weight): " + ", ".join(f"{w['factor']:g} ({w['pairs']} pairs)"
                                                  for w in weights))
    print("\n[bad-2 by region (% of the region's pixels), average over pairs: where OpenCV "
          "SGBM left holes at the left border, other holes, and the pixels it matched]")
    print(f"{'region':<14} {'share%':>6} {'sgbm-filled':>11} {'fused':>6}")
    for reg in ("sgbm-border", "sgbm-holes", "sgbm-matched"):
        vals = [r["regions"][reg] for r in results if r["regions"][reg]["fused"] is not None]
        print(f"{reg:<14} {f(np.mean([v['share'] for v in vals]))} "
              f"{f(np.mean([v['opencv-sgbm-filled'] for v in vals]), 11)} "
              f"{f(np.mean([v['fused'] for v in vals]))}")
    ratios = [r["fused_over_sgbm_time"] for r in results]
    print(f"\nfused / OpenCV SGBM time, same pair, alternating runs: median "
          f"{statistics.median(ratios):.1f}x (range {min(ratios):.1f}-{max(ratios):.1f}x)")
    if speed:
        print("\n[speed by image size: scikit-image's Motorcycle, and the same pair resized "
              "(medians, alternating runs)]")
        print(f"{'size':<10} {'disp':>5} {'sgbm s':>7} {'fused s':>8} {'ratio':>6}")
        for row in speed:
            print(f"{row['size']:<10} {row['disparities']:>5} {row['sgbm_s']:>7.3f} "
                  f"{row['fused_s']:>8.3f} {row['ratio']:>5.1f}x")


def main_speed_only(a):
    """Fused / OpenCV SGBM time on every pair, alternating runs, with the shipped model.

    The timing part of the full report without the fold models (the weights of a model do
    not change its speed): ``--repeats`` alternations per pair, their median ratio.
    """
    from make3d.core.stereo import (check_pair, check_rectified, disparity_range,
                                    estimate_stereo_depth)
    from make3d.io.models import load_model

    model = load_model()
    rows = []
    for name, _, left, right, gt, _, calib, _ in test_pairs(a.data, not a.no_skimage,
                                                             a.max_scenes):
        W = gt.shape[1]
        L, R = check_pair(left, right)
        mx = calib.ndisp
        lo, num = disparity_range(W, check_rectified(L, R)["dx"],
                                  min_disparity=0 if mx else None, max_disparity=mx)
        kw = dict(min_disparity=lo, max_disparity=lo + num)
        estimate_stereo_depth(left, right, calib, model, **kw)           # warm-up
        ts, tf = [], []
        for _ in range(a.repeats):
            ts.append(timed(lambda: opencv_sgbm_raw(left, right, lo, num), 1)[1])
            tf.append(timed(lambda: estimate_stereo_depth(left, right, calib, model, **kw),
                            1)[1])
        ratio = statistics.median(f / s for f, s in zip(tf, ts))
        rows.append((name, W, gt.shape[0], statistics.median(ts), statistics.median(tf), ratio))
        print(f"{name:32s} {W:4d}x{gt.shape[0]:<4d} SGBM {1e3 * rows[-1][3]:6.1f} ms  fused "
              f"{1e3 * rows[-1][4]:6.1f} ms  {ratio:4.2f}x", flush=True)
    over = [r[0] for r in rows if r[5] > 3]
    print(f"fused / SGBM, median over {len(rows)} pairs: "
          f"{statistics.median(r[5] for r in rows):.2f}x; above 3x: {len(over)}"
          + (f" ({', '.join(over)})" if over else ""))


def main(a):
    t0 = time.perf_counter()
    specs = a.train_data or default_train_specs(a.data)
    if a.disjoint:
        if not a.train_data:
            sys.exit("--disjoint needs --train-data: the training data the test pairs are "
                     "not part of")
        a.folds = 1
    models, fold_of = fold_models(specs, a.folds, a.cache, a.seed, a.pointwise_cv)
    baselines = fold_baselines(specs, fold_of, a.folds)
    weights = fold_stereo_weights(specs, fold_of, models, a.folds)
    pairs = test_pairs(a.data, not a.no_skimage, a.max_scenes)
    log(f"{len(pairs)} test pairs; fold models ready ({time.perf_counter() - t0:.0f} s)")
    results = []
    for k, pair in enumerate(pairs):
        fold = 0 if a.disjoint else fold_of.get(pair[1], 0)
        t1 = time.perf_counter()
        results.append(evaluate_pair(pair, models[fold], baselines[fold], a.repeats))
        log(f"  [{k + 1}/{len(pairs)}] {pair[0]} (fold {fold}): "
            f"{time.perf_counter() - t1:.0f} s")
    speed = speed_by_size(models[0], a.repeats) if not a.no_skimage else None
    if a.json:
        print(json.dumps({"data": a.data, "folds": a.folds, "pairs": results, "speed": speed,
                          "stereo_weights": weights,
                          "average": {row: mean_rows(results, row) for row in ROWS}}))
    else:
        print_report(results, a.folds, speed, weights)
    log(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    from _common import at_least, run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--cache", default=str(Path.home() / ".cache" / "make3d" / "bench_stereo"))
    ap.add_argument("--folds", type=at_least(2), default=4)
    ap.add_argument("--train-data", action="append", default=None,
                    help="training dataset (repeatable; default DATA and its sibling rgbd/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3, help="timing runs per method (median)")
    ap.add_argument("--max-scenes", type=int, default=None)
    ap.add_argument("--no-skimage", action="store_true")
    ap.add_argument("--train-only", action="store_true")
    ap.add_argument("--speed-only", action="store_true",
                    help="only the fused / SGBM time ratio per pair (alternating runs, "
                         "--repeats of them), with the shipped model: no fold models")
    ap.add_argument("--disjoint", action="store_true",
                    help="the test pairs are not in --train-data (e.g. make3d synth folders "
                         "of other seeds): one model trained on all of it, no folds")
    ap.add_argument("--pointwise-cv", action="store_true",
                    help="each fold model chooses its point-wise ridge and smoothness by "
                         "inner leave-scene-out CV on its own training photos (instead of the "
                         "shipped model's values)")
    ap.add_argument("--fusion-size", default=None, metavar="WxH",
                    help="one fixed working copy for the plane fusion's monocular part "
                         "(default: make3d.core.stereo.fusion_settings of the pair's size, "
                         "at most 320x240); the point-wise fusion keeps FUSION_SETTINGS")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.fusion_size:
        from make3d.core import stereo as st

        try:
            w, h = (int(v) for v in a.fusion_size.lower().split("x"))
        except ValueError:
            sys.exit(f"--fusion-size: expected WxH, e.g. 160x120, got {a.fusion_size!r}")
        fixed = {"work_long": max(w, h), "work_short": min(w, h)}
        st.fusion_settings = lambda width, height: dict(fixed)  # the plane fusion's only
    run("stereo", main_train_only if a.train_only else main_speed_only if a.speed_only
        else main, a)
