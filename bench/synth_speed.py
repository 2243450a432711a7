"""Throughput of make3d synth on one core (issue 3: >= 10 renders/s at 320x240, >= 3/s at 640x480).

Usage: python bench/synth_speed.py [--world outdoor] [--detail 8] [--n 30] [--repeats 3] [--json]

For each size, three figures (median over repeats of the per-sample time):
  render     one more render of a scene already built (camera moved)
  sample     a new scene from a new seed, built and rendered (world.reset)
  written    a whole make3d synth sample: new scene, render, and every file written
"""

import argparse
import json
import os
import tempfile
import time

import numpy as np


def main(world="outdoor", n=30, repeats=3, sizes=((320, 240), (640, 480)), as_json=False,
         detail=8):
    from threadpoolctl import threadpool_limits

    from make3d.sim import make_world
    from make3d.sim.synth import SynthOptions, generate

    rows = []
    with threadpool_limits(1):
        for W, H in sizes:
            per = {"render": [], "sample": [], "written": []}
            with make_world(world, width=W, height=H, detail=detail) as w:
                w.reset(seed=0)  # warm caches (texture pools, code paths)
                for rep in range(repeats):
                    t = time.perf_counter()
                    for s in range(n):
                        w.reset(seed=1000 * rep + s)
                    per["sample"].append((time.perf_counter() - t) / n)
                    T = w.world_from_camera.copy()
                    t = time.perf_counter()
                    for s in range(n):
                        M = T.copy()
                        M[:3, 3] += 0.05 * s * T[:3, 2]
                        w.render(M)
                    per["render"].append((time.perf_counter() - t) / n)
            for rep in range(repeats):
                with tempfile.TemporaryDirectory() as d:
                    t = time.perf_counter()
                    generate(os.path.join(d, "x"), n, SynthOptions(world, W, H, detail=detail),
                             seed=rep)
                    per["written"].append((time.perf_counter() - t) / n)
            row = {"world": world, "size": f"{W}x{H}", "detail": detail}
            for k, v in per.items():
                row[f"{k}_s"] = float(np.median(v))
                row[f"{k}_per_s"] = 1.0 / float(np.median(v))
            rows.append(row)
    if as_json:
        print(json.dumps(rows))
    else:
        goal = {"320x240": 10, "640x480": 3}
        print(f"{'world':<8} {'detail':>6} {'size':>8} {'render/s':>9} {'sample/s':>9} "
              f"{'written/s':>10}  goal")
        for r in rows:
            print(f"{r['world']:<8} {r['detail']:>6} {r['size']:>8} {r['render_per_s']:>9.1f} "
                  f"{r['sample_per_s']:>9.1f} {r['written_per_s']:>10.1f}  >= {goal.get(r['size'], '-')}/s")
    return rows


if __name__ == "__main__":
    from _common import at_least, run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="outdoor")
    ap.add_argument("--n", type=at_least(1), default=30)
    ap.add_argument("--repeats", type=at_least(1), default=3)
    ap.add_argument("--detail", type=int, default=8)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    run("synth_speed", main, a.world, a.n, a.repeats, as_json=a.json, detail=a.detail)
