"""Train depth models on synthetic worlds only, test them on real photos (issue 3, seed Table 4.3).

Usage:
  python bench/synth_transfer.py --train synth:DIR [synth:DIR ...] --test DATA [DATA ...]
                                 [--max-train N] [--json]

Each --train folder (e.g. one make3d synth run per level of --detail) trains two models on
its samples alone: the full regressor and the row prior (the bias of each row band, no
features: the baseline). Both are tested on every photo of --test (e.g. ../shared/data),
through the full plane MRF and without it, and scored twice:
  metric     depth as predicted (the synthetic world's metric scale carried to real photos)
  median     each prediction scaled by the median of truth / prediction first (the shape of
             the depth alone; the test photos are rooms and desks, the worlds streets)
Errors pool every valid test pixel with truth < 80 m (Make3D's C2).
"""

import argparse
import json
import sys
import time

import numpy as np


def _rows_of(spec, settings, max_train):
    from make3d.core.training import collect_scene_data
    from make3d.io.datasets import open_dataset

    ds = open_dataset(spec)
    n = len(ds) if max_train is None else min(len(ds), max_train)
    rows = []
    t0 = time.perf_counter()
    for i in range(n):
        sample = ds[i]
        if sample.depth is None:  # e.g. a Middlebury scene without true disparity
            continue
        rows.append(collect_scene_data(sample, settings, max_range=settings["max_depth"]))
        print(f"\r  {spec}: features {i + 1}/{n}", end="", file=sys.stderr)
    print(f" ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return rows


def main(train_specs, test_specs, max_train=None, as_json=False, seed=0, max_points=2000):
    from threadpoolctl import threadpool_limits

    from make3d.core.depth import TERMS, analyse_image, planes_to_depth, solve_scene
    from make3d.core.metrics import compare_to_truth, summarise
    from make3d.core.model import DEFAULT_SETTINGS
    from make3d.core.training import train_depth_model
    from make3d.io.datasets import open_dataset

    settings = dict(DEFAULT_SETTINGS)
    tests = []
    for spec in test_specs:
        ds = open_dataset(spec)
        tests.extend(s for s in ds if s.depth is not None)
    print(f"{len(tests)} test photos with true depth", file=sys.stderr)
    with threadpool_limits(1):
        scenes = [analyse_image(s.image, s.intrinsics, settings) for s in tests]
        results = []
        for spec in train_specs:
            rows = _rows_of(spec, settings, max_train)
            full = train_depth_model(rows, settings=settings, rng=seed, max_points=max_points)
            prior_rows = [type(r)(**{**r.__dict__, "X": np.zeros_like(r.X)}) for r in rows]
            prior = train_depth_model(prior_rows, settings=settings, rng=seed,
                                      max_points=max_points)
            runs = {"row prior": (prior, ()), "row prior + MRF": (prior, TERMS),
                    "features only": (full, ()), "full PP-MRF": (full, TERMS)}
            sums = {(name, sc): [] for name in runs for sc in ("none", "median")}
            for s, scene in zip(tests, scenes):
                for name, (model, terms) in runs.items():
                    res, _ = solve_scene(scene, model, terms=terms)
                    d = planes_to_depth(scene.labels, res.alpha, scene.intrinsics, s.intrinsics,
                                        model.settings)
                    for sc in ("none", "median"):
                        sums[(name, sc)].append(compare_to_truth(
                            d, s.depth, s.depth_kind, s.intrinsics, max_truth=80.0, scale=sc))
            for name in runs:
                row = {"train": spec, "n_train": len(rows), "method": name}
                for sc, tag in (("none", "metric"), ("median", "median")):
                    t = summarise(sums[(name, sc)])
                    row.update({f"{tag}_log10": t["log10"], f"{tag}_rel": t["rel"],
                                f"{tag}_delta1": t["delta1"]})
                results.append(row)
                if not as_json:
                    print(f"{spec:<34} {len(rows):>4} {name:<16} metric {row['metric_log10']:.3f}/"
                          f"{row['metric_rel']:.3f}  median {row['median_log10']:.3f}/"
                          f"{row['median_rel']:.3f}", file=sys.stderr)
    if as_json:
        print(json.dumps({"test": test_specs, "n_test": len(tests), "rows": results}))
    else:
        print(f"\ntested on {len(tests)} real photos ({', '.join(test_specs)}); log10 / rel")
        print(f"{'trained on':<34} {'n':>4} {'method':<16} {'metric':>13} {'median-scaled':>15}")
        for r in results:
            print(f"{r['train']:<34} {r['n_train']:>4} {r['method']:<16} "
                  f"{r['metric_log10']:.3f}/{r['metric_rel']:.3f}   "
                  f"{r['median_log10']:.3f}/{r['median_rel']:.3f}")
    return results


if __name__ == "__main__":
    from _common import run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", nargs="+", required=True)
    ap.add_argument("--test", nargs="+", required=True)
    ap.add_argument("--max-train", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    run("synth_transfer", main, a.train, a.test, a.max_train, a.json)
