"""True-camera multi-view depth for photo sets that ship cameras but no depth (outdoor truth).

Usage: python bench/mvs_truth.py FOLDER --out DIR [--scale 0.25] [--neighbours 2]
                                 [--agree 0.01] [--min-pairs 2]
       make3d eval synth:DIR --protocol c2          # the shipped model on it
       python bench/depth_ablation.py ../shared/data synth:DIR --no-pointwise

FOLDER is a Strecha et al. (2008) set, e.g. ../shared/data/multiview/fountain-P11: images/NNNN.jpg
and gt_dense_cameras/NNNN.jpg.camera (K; distortion; R, the camera-to-world rotation; the
camera centre C; width and height; P = K [R^T | -R^T C]). None of ../shared/data has outdoor
photos with true depth, but this one has true cameras, and with true cameras two-view stereo
is exact geometry. Each view i is paired with its neighbours i±1..i±N and each pair gives a
depth map on view i's own pixel grid (``make3d.core.multiview.pair_depth``: rectified with
``cv2.stereoRectify`` from the true relative pose, matched with make3d's SGBM backend, search
range from matched features). A pixel keeps a depth only where at least --min-pairs pairs agree
within --agree (relative) with their median; the kept value is the mean of those that agree
(``make3d.core.multiview.consensus_depth``). Occlusions, sky, repeated texture and anything one
pair gets wrong thus stay unknown (NaN), as laser dropouts do in Make3D's data.

The result is written as a make3d synth-format folder (NNNNNN.png, NNNNNN.depth.npy z-depth in
metres, NNNNNN.json with K and the pose; one scene, so leave-scene-out never splits it), which
`make3d eval` and the benches read as synth:DIR. The images are the photos shrunk by --scale
(INTER_AREA); the shipped model works on a 640 px copy anyway.

Prints one line per view: pairs used, fraction of pixels with truth, depth range, and the
pairs' median disagreement (the truth's own precision).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def load_view(folder, name, scale):
    """(RGB uint8 image, CameraIntrinsics, world_from_camera) of one view, shrunk by ``scale``."""
    import cv2

    from make3d.core.camera import CameraIntrinsics, scale_intrinsics
    from make3d.io.cameras import read_strecha_camera

    K, pose, (W, H) = read_strecha_camera(folder / "gt_dense_cameras" / f"{name}.camera")
    bgr = cv2.imread(str(folder / "images" / name), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SystemExit(f"mvs_truth: cannot read {folder / 'images' / name}")
    if bgr.shape[:2] != (H, W):
        raise SystemExit(f"mvs_truth: {name} is {bgr.shape[1]}x{bgr.shape[0]}, its camera "
                         f"says {W}x{H}")
    w, h = round(W * scale), round(H * scale)
    if (w, h) != (W, H):
        bgr = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA)
    intr = scale_intrinsics(CameraIntrinsics.from_matrix(K, W, H), w, h)
    return bgr[..., ::-1].copy(), intr, pose


def main(folder, out, scale=0.25, neighbours=2, agree=0.01, min_pairs=2):
    from make3d.core.multiview import consensus_depth, pair_depth
    from make3d.io.datasets import write_synth_index, write_synth_sample

    folder = Path(folder)
    names = sorted(p.name[:-len(".camera")] for p in (folder / "gt_dense_cameras").glob("*.camera"))
    if len(names) < 2:
        sys.exit(f"mvs_truth: {folder}: need at least 2 views in gt_dense_cameras/, "
                 f"found {len(names)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    views = [load_view(folder, n, scale) for n in names]
    summary = []
    for i, name in enumerate(names):
        depths, spread = [], []
        partners = [j for k in range(1, neighbours + 1) for j in (i - k, i + k)
                    if 0 <= j < len(views)]
        for j in partners:
            (img_i, k_i, pose_i), (img_j, k_j, pose_j) = views[i], views[j]
            depths.append(pair_depth(img_i, k_i.K, pose_i, img_j, k_j.K, pose_j))
        z, _ = consensus_depth(depths, agree=agree, min_count=min_pairs)
        for zz in depths:
            with np.errstate(invalid="ignore", divide="ignore"):
                r = np.abs(zz - z) / z
            spread.append(r[np.isfinite(r)])
        spread = np.concatenate(spread) if spread else np.zeros(0)
        img, intr, pose = views[i]
        h, w = img.shape[:2]
        write_synth_sample(out, i, img, z.astype(np.float32), intr,
                           meta={"scene": f"{folder.name}", "world_from_camera": pose,
                                 "source": f"{folder.name}/images/{name}",
                                 "truth": "two-view SGBM from true cameras, "
                                          f"{len(partners)} pairs, >= {min_pairs} agreeing "
                                          f"within {agree:g}"})
        fin = np.isfinite(z)
        row = {"view": name, "pairs": len(partners), "valid": float(fin.mean()),
               "z_min": float(np.nanmin(z)) if fin.any() else None,
               "z_median": float(np.nanmedian(z)) if fin.any() else None,
               "z_max": float(np.nanmax(z)) if fin.any() else None,
               "disagreement_median": float(np.median(spread)) if spread.size else None}
        summary.append(row)
        print(f"{name}: {len(partners)} pairs, truth on {100 * row['valid']:.0f}% of "
              f"{w}x{h}, z {row['z_min']:.2f}..{row['z_median']:.2f}..{row['z_max']:.2f} m, "
              f"pairs' median disagreement {100 * row['disagreement_median']:.2f}%", flush=True)
    write_synth_index(out, world={"name": f"{folder.name} (true-camera multi-view depth)",
                                  "scale": scale, "neighbours": neighbours, "agree": agree,
                                  "min_pairs": min_pairs}, count=len(names))
    print(f"wrote {out} ({len(names)} views, {time.perf_counter() - t0:.0f} s)",
          file=sys.stderr)
    return summary


if __name__ == "__main__":
    from _common import run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--out", required=True)
    ap.add_argument("--scale", type=float, default=0.25)
    ap.add_argument("--neighbours", type=int, default=2,
                    help="pair each view with views i±1 .. i±N")
    ap.add_argument("--agree", type=float, default=0.01)
    ap.add_argument("--min-pairs", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    res = run("mvs_truth", main, a.folder, a.out, a.scale, a.neighbours, a.agree, a.min_pairs)
    if a.json:
        print(json.dumps(res))
