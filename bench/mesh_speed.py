"""Speed and size of `make3d mesh`: build and write the mesh of a photo from its planes file.

Usage: python bench/mesh_speed.py [PHOTO] [--runs N] [--big PHOTO] [--size WxH] [--json]

Resizes PHOTO (default: examples/outdoor_rocket.jpg) to 640x480 (--size), writes its
NAME.planes.npz and NAME.preview.png with `make3d depth` (library call), then times, on one
core, what `make3d mesh NAME.planes.npz` does per input: read the plane file, find the
texture (here the photo half of the depth preview), build the mesh and write it, for every
format; median of --runs (default 5) after a warm-up.  Goal (issue 4): <= 1 s for the glb.

With --big, the photo is also resized to 12 megapixels (4243x2829) and meshed from the
photo (depth included) in every format, to check the default file sizes (goal: < ~10 MB).
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _one_core():
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    return threadpool_limits(1)


def make_planes(photo, width, height, folder):
    """The 640x480 copy of ``photo`` and its planes file (as `make3d depth` writes it)."""
    import cv2

    from make3d.cli.depth import run_one
    from make3d.io.images import read_image, write_image
    from make3d.io.models import load_model

    img = cv2.resize(read_image(photo).image, (width, height), interpolation=cv2.INTER_AREA)
    src = Path(folder) / "photo.png"
    write_image(src, img)
    (folder / "d").mkdir(exist_ok=True)
    run_one(src, load_model(), out_dir=folder / "d", method="plane", solver="fast",
            focal_px=None, fov_deg=None, overwrite=True)
    return folder / "d" / "photo.planes.npz"


def time_formats(planes_path, runs, out):
    """Median seconds of read + texture + build + write, per format, and the file sizes."""
    import numpy as np

    from make3d.cli.mesh import load_input
    from make3d.core.mesh import build_mesh
    from make3d.io.meshes import write_mesh

    rows = {}
    for fmt in ("glb", "gltf", "obj", "ply", "wrl"):
        stages = []
        for i in range(runs + 1):  # the first run warms up imports and caches
            t0 = time.perf_counter()
            d = load_input(planes_path)         # plane file, texture, the MRF's edges and y
            tex = d["texture"]
            t1 = time.perf_counter()
            # the defaults of `make3d mesh` (gap, y and photo-edge tests, backdrop sky)
            mesh = build_mesh(d["labels"], d["alpha"], d["intrinsics"], sky="backdrop",
                              edges=d["edges"], y=d["y"], min_depth=d["min_depth"],
                              max_depth=d["max_depth"], image=tex)
            t2 = time.perf_counter()
            files = write_mesh(out / f"mesh.{fmt}", mesh, tex)
            t3 = time.perf_counter()
            if i:
                stages.append((t3 - t0, t1 - t0, t2 - t1, t3 - t2))
        med = np.median(np.array(stages), axis=0)
        rows[fmt] = {"total_s": float(med[0]), "read_s": float(med[1]),
                     "build_s": float(med[2]), "write_s": float(med[3]),
                     "mb": sum(f.stat().st_size for f in files) / 1e6,
                     "faces": mesh.n_faces, "vertices": mesh.n_vertices,
                     "grid_step": mesh.step}
    return rows


def big_sizes(photo, out):
    """File sizes of the default outputs for a 12 MP photo (meshed from the photo)."""
    import cv2

    from make3d.cli.mesh import run_one
    from make3d.io.images import read_image, write_image
    from make3d.io.models import load_model

    img = read_image(photo).image
    w, h = 4243, 2829
    if img.shape[0] > img.shape[1]:
        w, h = h, w
    big = out / "big.jpg"
    write_image(big, cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC), quality=92)
    model = load_model()
    rows = {"photo_mb": big.stat().st_size / 1e6, "size": f"{w}x{h}"}
    for fmt in ("glb", "gltf", "obj", "ply", "wrl"):
        t0 = time.perf_counter()
        r = run_one(big, out=out / f"big.{fmt}", model=model, overwrite=True)
        rows[fmt] = {"mb": r["bytes"] / 1e6, "faces": r["faces"],
                     "seconds": time.perf_counter() - t0}
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("photo", nargs="?", default=str(HERE.parent / "examples/outdoor_rocket.jpg"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--big", default=None, help="photo to resize to 12 MP for the size check")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    width, height = (int(v) for v in a.size.lower().split("x"))
    with _one_core(), tempfile.TemporaryDirectory(prefix="make3d-mesh-bench-") as tmp:
        tmp = Path(tmp)
        planes = make_planes(a.photo, width, height, tmp)
        rows = time_formats(planes, a.runs, tmp)
        big = big_sizes(a.big, tmp) if a.big else None
    if a.json:
        print(json.dumps({"size": a.size, "runs": a.runs, "formats": rows, "big": big}))
        return rows
    print(f"make3d mesh from a {a.size} planes file, one core, median of {a.runs} runs "
          f"(goal: glb <= 1 s)")
    print(f"{'format':7} {'total s':>8} {'read s':>7} {'build s':>8} {'write s':>8} "
          f"{'MB':>6} {'faces':>7} {'verts':>7} {'step':>4}")
    for fmt, r in rows.items():
        print(f"{fmt:7} {r['total_s']:8.3f} {r['read_s']:7.3f} {r['build_s']:8.3f} "
              f"{r['write_s']:8.3f} {r['mb']:6.2f} {r['faces']:7d} {r['vertices']:7d} "
              f"{r['grid_step']:4d}")
    if big:
        print(f"\n12 MP photo ({big['size']}, JPEG {big['photo_mb']:.1f} MB), default "
              f"settings, depth + mesh (goal: < ~10 MB)")
        for fmt in ("glb", "gltf", "obj", "ply", "wrl"):
            r = big[fmt]
            print(f"{fmt:7} {r['mb']:6.2f} MB  {r['faces']} faces  {r['seconds']:.2f} s")
    return rows


if __name__ == "__main__":
    from _common import run

    sys.exit(0 if run("mesh_speed", main) else 1)
