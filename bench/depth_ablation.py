"""The seed's Table 2.1/2.2 ablation on our data, trained and tested on disjoint scenes.

Usage: python bench/depth_ablation.py DATA [DATA...] [--folds 4] [--max-images N] [--json]
                                      [--extra-train synth:DIR ...] [--max-extra N]
                                      [--setting KEY=VALUE ...] [--pointwise-ridge R|auto]
                                      [--pointwise-smoothness S|auto]
                                      [--shared-penalty P|auto] [--band-penalty P|auto]

DATA is anything `make3d eval` takes (e.g. ../shared/data, rgbd:DIR, synth:DIR). Samples are
grouped into folds by scene (leave-scene-out: no scene is in both the training and the test
part of a fold); each fold trains every model on the other folds and tests on its own.
--extra-train adds samples (e.g. make3d synth worlds) to the training part of every fold;
they are never tested on. --extra-weight W gives them, together, W times the weight of the
real training part. --setting KEY=VALUE (repeatable, as `make3d train --setting`) changes a
pipeline setting of make3d.core.model.DEFAULT_SETTINGS for every model, e.g. `--setting sp_k=100
--setting sp_min_size=100 --setting work_long=1200 --setting work_short=900`; the mean number of
superpixels per photo is printed with the table. --shared-penalty / --band-penalty set theta's
L1 penalties (make3d.core.learning.fit_l1_bands) for every model; "auto" makes each fold choose
them by leave-scene-out cross-validation on its own training part only
(make3d.core.training.select_penalties, --penalty-folds inner folds), so the outer test scenes
never take part in the choice (a nested evaluation); the choices are printed per fold.
--pointwise-ridge auto and --pointwise-smoothness auto do the same for the point-wise MRFs'
ridge and smoothness, per kind (make3d.core.training.select_pointwise_regularisation).
--nu-from held-out learns the confidences nu from cross-fitted (inner leave-scene-out)
residuals of theta instead of its residuals on its own training points.

Rows (all errors pooled over every valid test pixel; truth beyond 80 m ignored, as Make3D's C2):
  row prior (no features)   theta with the bias only, per row band; no MRF terms
  row prior + MRF           the same prior through the full plane MRF (the seed's Baseline-2)
  features only             the full regressor, no pairwise terms (seed: "No priors")
  co-planar only            + co-planarity terms
  full PP-MRF               + connectivity, co-planarity and co-linearity
  point-wise Gaussian       the point-wise MRF of §2.5.1 (seed Table 2.1)
  point-wise Laplacian      the point-wise MRF of §2.5.2
  PP-MRF + point-wise       make3d's default: the full PP-MRF whose data term targets the
                            geometric blend of the plane model's and the point-wise Gaussian's
                            range (setting pointwise_blend, 0.5; `--setting pointwise_blend=B`)
"""

import argparse
import json
import sys
import dataclasses
import time

import numpy as np

SEED_ROWS = {  # Table 2.2 (log10, rel) on Make3D's 134 outdoor test photos; Table 2.1 log10
    "row prior (no features)": "Baseline-1 .300/.698",
    "row prior + MRF": "Baseline-2 .334/.516",
    "features only": "No priors .205/.392",
    "co-planar only": "Co-planar .191/.373",
    "full PP-MRF": "PP-MRF .187/.370",
    "point-wise Gaussian": "Gaussian .133 (T2.1)",
    "point-wise Laplacian": "Laplacian .132 (T2.1)",
    # make3d's default: the full PP-MRF with the point-wise Gaussian in its data term
    # (the pointwise_blend setting, make3d.core.depth.build_plane_mrf); not a seed row
    "PP-MRF + point-wise": "(make3d default; not in the seed)",
}


def penalty_arg(text):
    """A penalty on the command line: a number >= 0 or 'auto'."""
    from make3d.core.training import parse_penalty
    from make3d.errors import InvalidInputError

    try:
        return parse_penalty(text)
    except InvalidInputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(specs, n_folds=4, max_images=None, as_json=False, pointwise=True, seed=0,
         shared_penalty=1e-3, band_penalty=1e-2, extra_train=(), max_extra=None, max_points=4000,
         extra_weight=None, overrides=None, penalty_folds=4, nu_from="train",
         pointwise_ridge=10.0, pointwise_smoothness=1.0):
    from make3d.core.depth import TERMS, analyse_image, planes_to_depth, solve_scene
    from make3d.core.metrics import compare_to_truth, summarise
    from make3d.core.model import DEFAULT_SETTINGS, format_setting
    from make3d.core.training import (collect_scene_data, pointwise_training_data,
                                      scene_folds, train_depth_model)
    from make3d.io.datasets import open_dataset

    settings = {**DEFAULT_SETTINGS, **(overrides or {})}
    samples = []
    for spec in specs:
        ds = open_dataset(spec)
        n = len(ds) if max_images is None else min(len(ds), max_images)
        for i in range(n):
            s = ds[i]
            if s.depth is not None:
                samples.append(s)
    if len(set(s.scene for s in samples)) < n_folds:
        sys.exit(f"need at least {n_folds} scenes with true depth, got "
                 f"{len(set(s.scene for s in samples))}")
    print(f"{len(samples)} photos with true depth, {len(set(s.scene for s in samples))} scenes, "
          f"{n_folds} leave-scene-out folds", file=sys.stderr)
    t0 = time.perf_counter()
    scenes, rows, pw = [], [], []
    for k, s in enumerate(samples):
        sc = analyse_image(s.image, s.intrinsics, settings)
        scenes.append(sc)
        rows.append(collect_scene_data(s, settings, scene=sc))
        if pointwise:
            pw.append(pointwise_training_data(s, settings))
        print(f"\r  features {k + 1}/{len(samples)}", end="", file=sys.stderr)
    print(f" ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    n_sp = [int(sc.graph.n) for sc in scenes]
    extra_rows, extra_pw = [], []
    for spec in extra_train:
        ds = open_dataset(spec)
        n = len(ds) if max_extra is None else min(len(ds), max_extra)
        for i in range(n):
            s = ds[i]
            extra_rows.append(collect_scene_data(s, settings))
            if pointwise:
                extra_pw.append(pointwise_training_data(s, settings))
            print(f"\r  extra training {spec} {i + 1}/{n}", end="", file=sys.stderr)
        print(file=sys.stderr)

    fold = scene_folds([s.scene for s in samples], n_folds)
    methods = list(SEED_ROWS) if pointwise else list(SEED_ROWS)[:5]
    sums = {m: [] for m in methods}
    group_of = {}  # test-sum index -> data set (first part of the sample name)
    chosen = []  # per fold: the penalties of the full model and the prior
    test_order = []  # sample index of each test-sum entry
    extra_groups = [f"extra:{r.name}" for r in extra_rows]
    for f in range(n_folds):
        train = [i for i in range(len(samples)) if fold[i] != f]
        test = [i for i in range(len(samples)) if fold[i] == f]
        pen = dict(shared_penalty=shared_penalty, band_penalty=band_penalty, max_points=max_points,
                   groups=[samples[i].scene for i in train] + extra_groups,
                   penalty_folds=penalty_folds, nu_from=nu_from)
        train_rows = [rows[i] for i in train] + extra_rows
        if extra_weight is not None and extra_rows:  # the extra set's weight, relative to real
            pen["image_weights"] = ([1.0] * len(train)
                                    + [extra_weight * len(train) / len(extra_rows)]
                                    * len(extra_rows))
        full = train_depth_model(train_rows, settings=settings, rng=seed, **pen)
        prior_rows = [type(r)(**{**r.__dict__, "X": np.zeros_like(r.X)}) for r in train_rows]
        # the prior has no features: only its band penalty matters
        prior = train_depth_model(prior_rows, settings=settings, rng=seed,
                                  **{**pen, "shared_penalty": 1e-3 if shared_penalty == "auto"
                                     else shared_penalty})
        chosen.append({name: {k: m.meta["fit"].get(k) for k in ("shared_penalty", "band_penalty",
                                                                "penalty_selection")}
                       for name, m in (("full", full), ("prior", prior))})
        pm = None
        if pointwise:
            from make3d.core.pointwise import fit_pointwise
            pw_train = [pw[i] for i in train] + extra_pw
            ridge, smooth = pointwise_ridge, pointwise_smoothness
            if "auto" in (ridge, smooth):  # chosen on this fold's training scenes only (nested)
                from make3d.core.training import select_pointwise_regularisation
                sel = select_pointwise_regularisation(
                    [a for a, _ in pw_train], [b for _, b in pw_train],
                    [samples[i].scene for i in train] + extra_groups, ridge=ridge,
                    smoothness=smooth, n_folds=penalty_folds, rng=seed)
                ridge, smooth = sel.ridge, sel.smoothness
                chosen[-1]["pointwise_ridge"] = {
                    "ridge": sel.ridge, "smoothness": sel.smoothness,
                    "scores": {k: {f"{r:g}": round(v, 5) for r, v in sc.items()}
                               for k, sc in sel.ridge_scores.items()},
                    "map_scores": {k: {f"{r:g}": {f"{s:g}": round(v, 5) for s, v in row.items()}
                                       for r, row in grid.items()}
                                   for k, grid in sel.map_scores.items()}}
            pm = fit_pointwise([a for a, _ in pw_train], [b for _, b in pw_train], rng=seed,
                               ridge=ridge, smoothness=smooth)
        for i in test:
            test_order.append(i)
            s, sc = samples[i], scenes[i]
            group_of[len(sums[methods[0]])] = s.name.split("/")[0]
            runs = {"row prior (no features)": (prior, ()), "row prior + MRF": (prior, TERMS),
                    "features only": (full, ()), "co-planar only": (full, ("coplanar",)),
                    "full PP-MRF": (full, TERMS)}
            for name, (model, terms) in runs.items():
                res, _ = solve_scene(sc, model, terms=terms)
                d = planes_to_depth(sc.labels, res.alpha, sc.intrinsics, s.intrinsics,
                                    model.settings)
                sums[name].append(compare_to_truth(d, s.depth, s.depth_kind, s.intrinsics,
                                                   max_truth=80.0))
            if pm is not None:
                from make3d.core.camera import range_to_z
                from make3d.core.pointwise import pointwise_depth_map, predict_pointwise
                for kind in ("gaussian", "laplacian"):
                    lr = predict_pointwise(pm, pw[i][0], method=kind)
                    rng_m = pointwise_depth_map(lr, (s.intrinsics.height, s.intrinsics.width))
                    d = np.clip(range_to_z(rng_m, s.intrinsics), settings["min_depth"],
                                settings["max_depth"])
                    sums[f"point-wise {kind.capitalize()}"].append(
                        compare_to_truth(d, s.depth, s.depth_kind, s.intrinsics,
                                         max_truth=80.0))
                # the plane MRF with the point-wise prediction blended into its data term:
                # the scene's point-wise features are the ones just used (same working copy)
                blend = dataclasses.replace(full, pointwise=pm.to_arrays())
                res, _ = solve_scene(dataclasses.replace(sc, pointwise=pw[i][0]), blend)
                d = planes_to_depth(sc.labels, res.alpha, sc.intrinsics, s.intrinsics,
                                    blend.settings)
                sums["PP-MRF + point-wise"].append(
                    compare_to_truth(d, s.depth, s.depth_kind, s.intrinsics, max_truth=80.0))
        print(f"  fold {f + 1}/{n_folds}: trained on {len(train)}, tested on {len(test)}; "
              f"penalties shared/band: full {chosen[-1]['full']['shared_penalty']:g}/"
              f"{chosen[-1]['full']['band_penalty']:g}, prior "
              f"{chosen[-1]['prior']['band_penalty']:g}"
              + (f"; point-wise ridge {chosen[-1]['pointwise_ridge']['ridge']}, smoothness "
                 f"{chosen[-1]['pointwise_ridge']['smoothness']}"
                 if "pointwise_ridge" in chosen[-1] else ""), file=sys.stderr)
    table = {m: summarise(sums[m]) for m in methods}
    groups = sorted(set(group_of.values()))
    per_set = {g: {m: summarise([x for k, x in enumerate(sums[m]) if group_of[k] == g])
                   for m in methods} for g in groups}
    if as_json:
        print(json.dumps({"data": specs, "extra_train": list(extra_train),
                          "n_extra": len(extra_rows), "folds": n_folds, "photos": len(samples),
                          "settings": dict(overrides or {}),
                          "shared_penalty": shared_penalty, "band_penalty": band_penalty,
                          "penalties_per_fold": chosen, "nu_from": nu_from,
                          "per_photo": {samples[i].name: {m: summarise([sums[m][k]])["log10"]
                                                          for m in methods}
                                        for k, i in enumerate(test_order)},
                          "superpixels_mean": float(np.mean(n_sp)),
                          "superpixels_range": [min(n_sp), max(n_sp)],
                          "rows": table, "per_dataset": per_set}))
    else:
        changed = " ".join(format_setting(k, v) for k, v in (overrides or {}).items())
        print(f"settings: {changed or 'defaults'}; superpixels per photo: mean "
              f"{np.mean(n_sp):.0f}, range {min(n_sp)}-{max(n_sp)}")
        for title, tab in [("all", table)] + [(g, per_set[g]) for g in groups]:
            print(f"\n[{title}]")
            print(f"{'method':<26} {'log10':>6} {'rel':>6} {'rms m':>6} {'d<1.25':>7}   "
                  f"seed (Make3D outdoor, log10/rel)")
            for m in methods:
                t = tab[m]
                print(f"{m:<26} {t['log10']:>6.3f} {t['rel']:>6.3f} {t['rms']:>6.2f} "
                      f"{t['delta1']:>7.3f}   {SEED_ROWS[m]}")
    return table


if __name__ == "__main__":
    from _common import at_least, run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="+")
    ap.add_argument("--folds", type=at_least(2), default=4)
    ap.add_argument("--max-images", type=int, default=None)
    ap.add_argument("--no-pointwise", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--extra-train", nargs="+", default=(),
                    help="more training data for every fold (never tested on), e.g. synth:DIR")
    ap.add_argument("--max-extra", type=int, default=None)
    ap.add_argument("--extra-weight", type=float, default=None,
                    help="total weight of the extra training data relative to the real part "
                         "(1: as much; default: every image weighs the same)")
    ap.add_argument("--max-points", type=int, default=4000,
                    help="training points per image (as make3d train)")
    ap.add_argument("--shared-penalty", type=penalty_arg, default=1e-3,
                    help="L1 penalty of the shared regressor (see make3d.core.learning), or "
                         "'auto': chosen per fold by inner leave-scene-out CV")
    ap.add_argument("--band-penalty", type=penalty_arg, default=1e-2,
                    help="L1 penalty of the row-band offsets, or 'auto'")
    ap.add_argument("--penalty-folds", type=int, default=4,
                    help="inner cross-validation folds of an 'auto' penalty")
    ap.add_argument("--nu-from", choices=["train", "held-out"], default="train",
                    help="residuals nu learns from: theta's own training fit, or cross-fitted "
                         "by scene (make3d.core.training.train_depth_model)")
    ap.add_argument("--pointwise-ridge", type=penalty_arg, default=10.0,
                    help="pull of each row band's point-wise regressor toward the shared one "
                         "(make3d.core.pointwise.fit_pointwise ridge), or 'auto': chosen per "
                         "fold and kind by inner leave-scene-out CV "
                         "(make3d.core.training.select_pointwise_regularisation)")
    ap.add_argument("--pointwise-smoothness", type=penalty_arg, default=1.0,
                    help="factor on the point-wise MRFs' pairwise weights, or 'auto': chosen "
                         "per fold and kind by the inner CV's held-out MAP error")
    ap.add_argument("--setting", action="append", default=[], metavar="KEY=VALUE",
                    help="pipeline setting (repeatable), e.g. sp_k=100; see "
                         "make3d.core.model.DEFAULT_SETTINGS")
    a = ap.parse_args()
    from make3d.core.model import parse_settings
    from make3d.errors import InvalidInputError

    try:
        overrides = parse_settings(a.setting)
    except InvalidInputError as exc:
        print(f"depth_ablation: error: --setting: {exc}", file=sys.stderr)
        sys.exit(2)
    run("depth_ablation", main, a.data, a.folds, a.max_images, a.json, not a.no_pointwise,
         shared_penalty=a.shared_penalty, band_penalty=a.band_penalty,
         extra_train=a.extra_train, max_extra=a.max_extra, max_points=a.max_points,
         extra_weight=a.extra_weight, overrides=overrides, penalty_folds=a.penalty_folds,
         nu_from=a.nu_from, pointwise_ridge=a.pointwise_ridge,
         pointwise_smoothness=a.pointwise_smoothness)
