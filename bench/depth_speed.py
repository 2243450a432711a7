"""Speed of `make3d depth`: median seconds per photo end to end and per stage, and peak memory.

Usage: python bench/depth_speed.py [PHOTO] [--runs N] [--solver fast|highs]

Resizes PHOTO (default: examples/outdoor_rocket.jpg) to 640x480 and 2272x1704 and runs the
plane-MRF pipeline on one core, in a fresh process per size (so peak RSS is that size's own).
Three times per size:
  pipeline   estimate_depth on the decoded photo (per stage too)
  with files what `make3d depth` does per photo in a running process: read the JPEG, the
             pipeline, write depth .npy/.png, preview and planes file (make3d.cli.depth.run_one)
  command    a whole `make3d -q depth PHOTO` process, start-up and imports included (with
             compiled bytecode, as an installed copy has; one untimed run writes it first)
The seed's figures: the original MATLAB code took 1-2 minutes per photo (22 s in its LP); the
seed's own solver 4-5 s for ~2000 superpixels. Goals here: <= 1.5 s end to end at 640x480,
<= 0.5 s MAP solve, <= 1.5 GB peak at 2272x1704.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run_size(photo, width, height, runs, solver):
    """Time the pipeline at one size in this process; returns a dict of medians."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import resource
    import time

    import cv2
    import numpy as np
    from threadpoolctl import threadpool_limits

    from make3d.core.camera import CameraIntrinsics
    from make3d.core.depth import estimate_depth
    from make3d.io.images import read_image
    from make3d.io.models import load_model

    cv2.setNumThreads(1)
    model = load_model()
    img = read_image(photo).image
    img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    k = CameraIntrinsics.from_fov(width, height)
    totals, stages = [], []
    with threadpool_limits(1):
        estimate_depth(img, k, model, solver=solver)  # warm-up (imports, caches)
        for _ in range(runs):
            t0 = time.perf_counter()
            res = estimate_depth(img, k, model, solver=solver)
            totals.append(time.perf_counter() - t0)
            stages.append(res.timings)
    med = {s: float(np.median([t[s] for t in stages])) for s in stages[0]}
    files, command = _with_files(img, width, height, model, runs, solver)
    return {"size": f"{width}x{height}", "runs": runs, "solver": solver,
            "median_s": float(np.median(totals)), "stages_s": med,
            "with_files_s": files, "command_s": command,
            "superpixels": int(res.alpha.shape[0]),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _with_files(img, width, height, model, runs, solver):
    """Median seconds of make3d depth's per-photo work with its files, and of a whole command."""
    import tempfile
    import time

    import numpy as np
    from threadpoolctl import threadpool_limits

    from make3d.cli.depth import run_one
    from make3d.io.images import write_image

    with tempfile.TemporaryDirectory() as tmp:
        photo = Path(tmp) / f"photo{width}.jpg"
        write_image(photo, img)
        kw = dict(out_dir=tmp, method="plane", solver=solver, focal_px=None, fov_deg=None,
                  overwrite=True)
        files = []
        with threadpool_limits(1):
            for _ in range(runs):
                t0 = time.perf_counter()
                run_one(photo, model, **kw)
                files.append(time.perf_counter() - t0)
        # as an installed copy runs (pip writes bytecode at install): compiled modules in a
        # cache of this run's own, written by a first run that is not timed, even where
        # PYTHONDONTWRITEBYTECODE is set (it is on the project's test machine)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env.update(OMP_NUM_THREADS="1", PYTHONPYCACHEPREFIX=str(Path(tmp) / "pycache"))
        command = []
        for k in range(runs + 1):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "make3d", "-q", "depth", str(photo), "--out",
                            tmp, "--overwrite", "--solver", solver], check=True,
                           capture_output=True, env=env)
            if k:
                command.append(time.perf_counter() - t0)
    return float(np.median(files)), float(np.median(command))


def map_2000(runs=5):
    """Median MAP time on the synthetic 2000-superpixel problem, fast vs HiGHS."""
    import time

    import numpy as np
    from threadpoolctl import threadpool_limits

    from make3d.core.mrf_plane import solve_plane_mrf, synthetic_plane_problem

    mrf, _ = synthetic_plane_problem(2000, 10, rng=0)
    with threadpool_limits(1):
        solve_plane_mrf(mrf, solver="fast", tol=1e-3)
        ts = []
        for _ in range(runs):
            t0 = time.perf_counter()
            fast = solve_plane_mrf(mrf, solver="fast", tol=1e-3)
            ts.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        exact = solve_plane_mrf(mrf, solver="highs")
        th = time.perf_counter() - t0
    return {"fast_s": float(np.median(ts)), "highs_s": th,
            "rel_gap": (fast.objective - exact.objective) / exact.objective}


def main(photo=None, runs=5, solver="fast"):
    photo = str(photo or HERE.parent / "examples" / "outdoor_rocket.jpg")
    rows = []
    for w, h in ((640, 480), (2272, 1704)):
        cmd = [sys.executable, __file__, photo, "--runs", str(runs), "--solver", solver,
               "--size", f"{w}x{h}"]
        # stderr passes through: a failing child's one-line reason reaches the user
        out = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True,
                             env=dict(os.environ, OMP_NUM_THREADS="1", MAKE3D_THREADS="1")).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    print(f"{'size':>10} {'pipeline':>9} {'w/ files':>9} {'command':>8} {'peak MB':>8} "
          f"{'K':>5}  stages (median s)")
    for r in rows:
        st = " ".join(f"{k}={v:.3f}" for k, v in r["stages_s"].items())
        print(f"{r['size']:>10} {r['median_s']:>9.3f} {r['with_files_s']:>9.3f} "
              f"{r['command_s']:>8.2f} {r['peak_rss_mb']:>8.0f} {r['superpixels']:>5}  {st}")
    m = map_2000(runs)
    print(f"MAP, synthetic 2000 superpixels x 10 points: fast {m['fast_s']:.3f} s, "
          f"HiGHS {m['highs_s']:.1f} s, objective gap {m['rel_gap']:.1e}")
    print("seed: MATLAB 60-120 s/photo (LP 22 s); seed solver 4-5 s for ~2000 superpixels")
    print("goal: <= 1.5 s at 640x480, MAP <= 0.5 s, <= 1500 MB at 2272x1704")
    return rows


if __name__ == "__main__":
    from _common import at_least, run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("photo", nargs="?")
    ap.add_argument("--runs", type=at_least(1), default=5)
    ap.add_argument("--solver", default="fast", choices=["fast", "highs"])
    ap.add_argument("--size", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.size:
        w, h = map(int, a.size.split("x"))
        print(json.dumps(run("depth_speed", run_size,
                             a.photo or HERE.parent / "examples" / "outdoor_rocket.jpg",
                             w, h, a.runs, a.solver)))
    else:
        run("depth_speed", main, a.photo, a.runs, a.solver)
