"""Accuracy of `make3d mesh` on synthetic scenes with exact depth (a `make3d synth` folder).

Usage: python bench/mesh_accuracy.py [synth:]SYNTH_DIR [--max-images N] [--model MODEL] [--json]

For every sample: depth (the plane MRF with the model) -> mesh with the defaults of
`make3d mesh` (boundaries open where the planes' gap exceeds OCCLUSION_GAP -- half that on a
strong edge of the photo, 2.5 times it where the photo has no edge -- or where the MRF's
y_ij < OCCLUSION_Y and the gap exceeds OCCLUSION_Y_GAP), then against the true z-depth:

* ``mesh m`` -- median distance (metres) from 5000 points on the mesh, spread evenly over
  the photo (by texture area, as the pixels of a depth map are), to
  the true surface (point-to-plane on the true depth map, see
  ``make3d.core.mesh.surface_distances``); ``depth m`` -- the same for 5000 pixels of the
  depth map itself (the depth model's own error, which the mesh should match);
  ``rel`` -- the mesh's median distance over the depth of the point.
* ``x1.0 scaled`` -- the mesh's median distance after scaling it by median(true / estimated
  depth) (the depth model's overall scale error removed).
* ``span`` -- faces stretched across a true occlusion boundary
  (``make3d.core.mesh.spanning_faces``); ``span@gap`` -- the same with the gap test alone
  (the MRF's y_ij and the photo's edges ignored); ``span@join`` -- with every neighbour
  joined (no occlusion handling), to show what is avoided; ``spanning_no_image`` and
  ``cracks_no_image`` (JSON and totals) -- the default mesh without the photo's edges.
  ``open`` -- boundary node pairs left open (``y open``:
  of them, opened by the MRF's y_ij alone).
* ``seams`` -- open boundary edges of the mesh (``make3d.core.mesh.open_seams``);
  ``cracks`` -- of them, those where the true surface is continuous (no true occlusion
  within a grid step): what opening boundaries costs, against ``span``.
* ``oracle m`` / ``oracle span`` -- mesh of planes fitted to the true depth on the same
  superpixels: the error of the mesh construction alone.

Prints one row per sample and the median over samples.
"""

import argparse
import json
import sys

N_SAMPLES = 5000


def evaluate_sample(sample, model, *, rng=0):
    """Figures of one DepthSample (z-depth truth)."""
    import numpy as np

    from make3d.core.camera import range_to_z, scale_intrinsics
    from make3d.core.depth import estimate_depth
    from make3d.core.mesh import (OCCLUSION_GAP, OCCLUSION_Y, TrueSurface, build_mesh,
                                  depth_points, open_seams, planes_from_depth,
                                  sample_surface, spanning_faces)

    truth = np.asarray(sample.depth, dtype=np.float32)
    if sample.depth_kind == "range":
        truth = range_to_z(truth, sample.intrinsics)
    th, tw = truth.shape
    tk = sample.intrinsics if (tw, th) == (sample.intrinsics.width, sample.intrinsics.height) \
        else scale_intrinsics(sample.intrinsics, tw, th)
    res = estimate_depth(sample.image, sample.intrinsics, model)
    s = model.settings
    kw = dict(sky="drop", min_depth=s["min_depth"], max_depth=s["max_depth"])
    planes = (res.labels, res.alpha, res.work_intrinsics)
    # the rule of `make3d mesh` with its defaults
    mesh = build_mesh(*planes, occlusion_gap=OCCLUSION_GAP, edges=res.edges, y=res.y,
                      occlusion_y=OCCLUSION_Y, image=sample.image, **kw)
    no_image = build_mesh(*planes, occlusion_gap=OCCLUSION_GAP, edges=res.edges, y=res.y,
                          occlusion_y=OCCLUSION_Y, **kw)
    gap_only = build_mesh(*planes, occlusion_gap=OCCLUSION_GAP, **kw)
    joined = build_mesh(*planes, occlusion_gap=np.inf, **kw)

    surface = TrueSurface(truth, tk)
    pts = sample_surface(mesh, N_SAMPLES, rng=rng, weight="image")
    d_mesh = surface.distances(pts)
    # the depth map's own points, at random pixels with truth
    dk = sample.intrinsics
    dp = depth_points(res.depth, dk)
    sel = np.random.default_rng(rng).choice(len(dp), size=min(N_SAMPLES, len(dp)),
                                            replace=False)
    d_depth = surface.distances(dp[sel])
    valid = np.isfinite(truth) & (truth > 0)
    est = planes_to_depth_on(truth.shape, res)
    scale = float(np.median(truth[valid] / est[valid]))
    d_scaled = surface.distances(pts * scale)

    seams, at_occlusion = open_seams(mesh, truth)
    _, at_occlusion_ni = open_seams(no_image, truth)
    lab_o, alpha_o = planes_from_depth(res.labels, truth, res.work_intrinsics)
    oracle = build_mesh(lab_o, alpha_o, res.work_intrinsics, **kw)
    d_oracle = surface.distances(sample_surface(oracle, N_SAMPLES, rng=rng, weight="image"))
    return {"name": sample.name, "faces": mesh.n_faces, "grid_step": mesh.step,
            "mesh_median_m": float(np.median(d_mesh)),
            "mesh_rel": float(np.median(d_mesh / pts[:, 2])),
            "depth_median_m": float(np.median(d_depth)),
            "scale": scale, "mesh_scaled_median_m": float(np.median(d_scaled)),
            "spanning": int(spanning_faces(mesh, truth).sum()),
            "seams": int(len(seams)), "cracks": int((~at_occlusion).sum()),
            "spanning_gap_only": int(spanning_faces(gap_only, truth).sum()),
            "spanning_no_image": int(spanning_faces(no_image, truth).sum()),
            "cracks_no_image": int((~at_occlusion_ni).sum()),
            "open_nodes": int(mesh.stats["open_nodes"]),
            "y_open_nodes": int(mesh.stats["y_open_nodes"]),
            "spanning_joined": int(spanning_faces(joined, truth).sum()),
            "oracle_median_m": float(np.median(d_oracle)),
            "oracle_spanning": int(spanning_faces(oracle, truth).sum()),
            "true_median_m": float(np.median(truth[valid]))}


def planes_to_depth_on(shape, res):
    """The estimated depth at the truth's resolution (nearest)."""
    import cv2

    d = res.depth
    if d.shape != shape:
        d = cv2.resize(d, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("synth_dir")
    ap.add_argument("--max-images", type=int, default=None)
    ap.add_argument("--model", default=None, help="depth model .npz (default: shipped)")
    ap.add_argument("--json", action="store_true", help="one JSON line per sample")
    a = ap.parse_args(argv)

    import numpy as np

    from make3d.io.datasets import open_dataset
    from make3d.io.models import load_model

    ds = open_dataset(a.synth_dir)  # a synth folder, or synth:DIR
    model = load_model(a.model)
    n = len(ds) if a.max_images is None else min(len(ds), a.max_images)
    rows = []
    if not a.json:
        print(f"make3d mesh vs exact depth: {ds.name}, {n} samples")
        print(f"{'sample':28} {'true m':>7} {'mesh m':>7} {'rel':>6} {'depth m':>8} "
              f"{'scale':>6} {'scaled m':>8} {'open':>6} {'y open':>6} {'span':>5} "
              f"{'span@gap':>8} {'span@join':>9} {'seams':>6} {'cracks':>6} {'oracle m':>8} "
              f"{'o.span':>6}")
    for i in range(n):
        r = evaluate_sample(ds[i], model)
        rows.append(r)
        if a.json:
            print(json.dumps(r))
        else:
            print(f"{r['name'][-28:]:28} {r['true_median_m']:7.2f} {r['mesh_median_m']:7.3f} "
                  f"{r['mesh_rel']:6.3f} {r['depth_median_m']:8.3f} {r['scale']:6.2f} "
                  f"{r['mesh_scaled_median_m']:8.3f} {r['open_nodes']:6d} "
                  f"{r['y_open_nodes']:6d} {r['spanning']:5d} {r['spanning_gap_only']:8d} "
                  f"{r['spanning_joined']:9d} {r['seams']:6d} {r['cracks']:6d} "
                  f"{r['oracle_median_m']:8.4f} {r['oracle_spanning']:6d}")
    if rows and not a.json:
        med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]
               if isinstance(rows[0][k], (int, float))}
        tot = {k: int(sum(r[k] for r in rows))
               for k in ("spanning", "spanning_gap_only", "spanning_joined", "oracle_spanning",
                         "open_nodes", "y_open_nodes", "faces", "seams", "cracks",
                         "spanning_no_image", "cracks_no_image")}
        print(f"{'median (open, span: total)':28} {med['true_median_m']:7.2f} "
              f"{med['mesh_median_m']:7.3f} {med['mesh_rel']:6.3f} {med['depth_median_m']:8.3f} "
              f"{med['scale']:6.2f} {med['mesh_scaled_median_m']:8.3f} {tot['open_nodes']:6d} "
              f"{tot['y_open_nodes']:6d} {tot['spanning']:5d} {tot['spanning_gap_only']:8d} "
              f"{tot['spanning_joined']:9d} {tot['seams']:6d} {tot['cracks']:6d} "
              f"{med['oracle_median_m']:8.4f} {tot['oracle_spanning']:6d}")
        print(f"{tot['faces']} faces in all; {tot['spanning']} span a true occlusion "
              f"({tot['spanning_gap_only']} with the gap test alone, "
              f"{tot['spanning_no_image']} without the photo's edges); {tot['seams']} open "
              f"seam edges, {tot['cracks']} of them on a continuous true surface "
              f"({tot['cracks_no_image']} without the photo's edges)")
    return rows


if __name__ == "__main__":
    from _common import run

    sys.exit(0 if run("mesh_accuracy", main) else 1)
