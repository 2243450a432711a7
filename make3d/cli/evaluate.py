"""``make3d eval``: depth errors of a model on a dataset with true depth."""

import contextlib
import sys
import time

import click

from make3d.cli.options import (fail, internal_error, jobs_opt, load_model_or_exit,
                                method_opt, model_opt, solver_opt)
from make3d.workers import process_pool
from make3d.errors import InvalidInputError, Make3DError

_W = {}


def _init(model_path):
    from make3d.io.models import load_model

    _W["model"] = load_model(model_path)


#: How the per-image lines call a dataset's truth (``DepthSample.depth_kind``).
_KIND = {"z": "z-depth", "range": "range"}


def _eval_one(args):
    spec, index, method, solver, max_truth, scale = args
    from make3d.core.depth import estimate_depth
    from make3d.core.metrics import compare_to_truth, summarise
    from make3d.io.datasets import open_dataset

    name = f"{spec}[{index}]"
    try:
        ds = open_dataset(spec)
        name = ds.sample_names[index]        # the name a good sample's line has
        s = ds[index]
        if s.depth is None:
            return {"name": s.name, "skipped": True, "reason": "no true depth"}
        t0 = time.perf_counter()
        res = estimate_depth(s.image, s.intrinsics, _W["model"], method=method, solver=solver)
        sec = time.perf_counter() - t0
        sums = compare_to_truth(res.depth, s.depth, s.depth_kind, s.intrinsics,
                                max_truth=max_truth, scale=scale)
        return {"name": s.name, "truth": s.depth_kind, "sums": sums, "seconds": round(sec, 3),
                **summarise([sums])}
    except Make3DError as exc:
        return {"name": name, "error": f"{spec}[{index}]: {exc}"}
    except MemoryError:
        return {"name": name, "error": f"{spec}[{index}]: out of memory"}
    except Exception as exc:  # noqa: BLE001 - a bug must not stop the other samples
        return {"name": name, "error": internal_error(f"{spec}[{index}]", exc)}


@click.command(short_help="Depth errors of a model on a dataset with true depth.")
@click.argument("dataset")
@model_opt
@click.option("--protocol", type=click.Choice(["c1", "c2", "all"]), default="c2",
              show_default=True,
              help="Make3D protocol: count truth < 70 m (c1), < 80 m (c2), or all.")
@click.option("--scale", type=click.Choice(["none", "median"]), default="none",
              show_default=True,
              help="median: scale each prediction by its median ratio to the truth first "
                   "(the errors of the depth's shape alone, e.g. for a model trained on "
                   "other kinds of scene).")
@method_opt
@solver_opt
@click.option("--max-images", type=click.IntRange(min=1), default=None,
              help="Evaluate at most this many images of DATASET (the first ones; "
                   "default: all).")
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON line per image on stdout (its sample name under "
                   "\"name\"), then one {\"summary\": ...} line of the whole dataset.")
@jobs_opt
def evaluate(dataset, model_path, protocol, scale, method, solver, max_images, as_json, jobs):
    """Evaluate a depth model on DATASET (make3d:DIR, middlebury:DIR, rgbd:DIR, ...).

    Prints rel, log10, RMS (m) and the delta < 1.25^k accuracies, pooled over
    every valid pixel of the dataset, and per image with --json.

    \b
    Example:
      make3d eval rgbd:../shared/data/rgbd --json
    """
    from make3d.core.metrics import PROTOCOLS, summarise
    from make3d.io.datasets import open_dataset
    from make3d.io.depthmaps import json_line

    try:
        ds = open_dataset(dataset)
    except Make3DError as exc:
        fail(str(exc))
        sys.exit(2 if isinstance(exc, InvalidInputError) else 1)  # a bad spec is a usage error
    # fails once, up front: a missing or corrupt model (1), one without --method's MRF (2)
    _W["model"] = load_model_or_exit(model_path, method)
    ctx = click.get_current_context()
    verbosity = ctx.obj.get("verbosity", 0) if ctx.obj else 0
    n = len(ds) if max_images is None else min(len(ds), max_images)
    args = [(dataset, i, method, solver, PROTOCOLS[protocol], scale) for i in range(n)]
    sums, failed, skipped = [], 0, 0
    with contextlib.ExitStack() as stack:  # shuts the worker pool down, even on errors
        if jobs == 1:
            results = map(_eval_one, args)
        else:
            pool = stack.enter_context(process_pool(jobs, initializer=_init,
                                                    initargs=(model_path,)))
            results = pool.map(_eval_one, args)
        for r in results:
            if "error" in r:
                failed += 1
                fail(r["error"])
                if as_json:   # one line per image, as the help says: failed ones too
                    click.echo(json_line(r))
                continue
            if "skipped" in r:
                skipped += 1
                if verbosity >= 0:
                    click.echo(f"{r['name']}: skipped, {r['reason']}", err=True)
                if as_json:
                    click.echo(json_line(r))
                continue
            sums.append(r.pop("sums"))
            if as_json:
                click.echo(json_line(r))
            elif verbosity >= 0:
                kind = _KIND.get(r["truth"], r["truth"])
                click.echo(f"{r['name']}: rel {r['rel']:.3f} log10 {r['log10']:.3f} "
                           f"rms {r['rms']:.2f} m d1 {r['delta1']:.3f} ({kind} truth, "
                           f"{r['seconds']:.1f} s)", err=True)
    total = summarise(sums)
    total.update({"dataset": dataset, "images": len(sums), "skipped": skipped,
                  "failed": failed, "protocol": protocol, "method": method, "scale": scale})
    measured = bool(total.get("n"))
    if as_json:
        click.echo(json_line({"summary": total}))      # counts even when nothing was measured
    elif measured:
        click.echo(f"{'images':>7} {'rel':>6} {'log10':>6} {'rms(m)':>7} {'d<1.25':>7} "
                   f"{'d<1.25^2':>8} {'d<1.25^3':>8}")
        click.echo(f"{len(sums):>7} {total['rel']:>6.3f} {total['log10']:>6.3f} "
                   f"{total['rms']:>7.3f} {total['delta1']:>7.3f} {total['delta2']:>8.3f} "
                   f"{total['delta3']:>8.3f}")
    if not measured:
        # nothing was measured (every sample skipped, failed or without valid truth): a
        # table of nan is no result, so none is printed
        fail(f"no pixel with true depth was evaluated in {dataset} ({len(sums)} images "
             f"with no valid truth pixel, {skipped} skipped, {failed} failed)")
        sys.exit(1)
    if failed:
        sys.exit(1)
