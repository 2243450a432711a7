"""``make3d depth``: metric depth maps from single photos."""

import contextlib
import sys
import time
from pathlib import Path

import click

from make3d.cli.options import (FEW_SUPERPIXELS, expand_inputs, focal_opts, internal_error,
                                jobs_opt, json_opt, load_model_or_exit, method_opt, model_opt,
                                out_opt, overwrite_opt, prepare_out_dir, solver_opt,
                                stage_times)
from make3d.cli.outputs import (Staging, WrittenMeanwhile, existing, find_collisions,
                                remove_stale, skip_reason)
from make3d.errors import Make3DError

SUFFIXES = (".depth.npy", ".depth.png", ".preview.png", ".planes.npz")


def output_paths(src, out_dir):
    """The four output paths of input ``src`` (its family, whatever this run writes)."""
    src = Path(src)
    folder = Path(out_dir) if out_dir else src.parent
    return {s: folder / (src.stem + s) for s in SUFFIXES}



def run_one(src, model, *, out_dir, method, solver, focal_px, fov_deg, overwrite, preview=True):
    """Depth of one photo, written next to it or into ``out_dir``; returns a summary dict.

    Without ``overwrite`` nothing is done if any of its four outputs (:func:`output_paths`)
    exists (a ``"skipped"`` summary naming them), nor if one appears while the depth is
    computed (another run's: skipped too, none of this run's files is kept); with it, those
    this run does not write are removed once the new files are in place. The new files
    appear together, once all are complete (:class:`make3d.cli.outputs.Staging`).
    """
    import numpy as np

    from make3d.core.depth import estimate_depth
    from make3d.io.depthmaps import (fit_preview, write_depth_npy, write_depth_png, write_planes,
                                     write_preview)
    from make3d.io.images import read_image

    t0 = time.perf_counter()
    paths = output_paths(src, out_dir)
    found = existing(paths.values())  # any of them: outputs of two runs must not mix
    if found and not overwrite:
        return {"input": str(src), "skipped": True, "reason": skip_reason(found),
                "existing": [str(p) for p in found]}
    wanted = [s for s in SUFFIXES if (preview or s != ".preview.png")
              and (method == "plane" or s != ".planes.npz")]
    photo = read_image(src, focal_px=focal_px, fov_deg=fov_deg)
    res = estimate_depth(photo.image, photo.intrinsics, model, method=method, solver=solver)
    d = res.depth
    try:
        with Staging(overwrite=overwrite, family=paths.values()) as stage:  # all, or none
            write_depth_npy(stage.path(paths[".depth.npy"]), d)
            write_depth_png(stage.path(paths[".depth.png"]), d)
            if preview:
                write_preview(stage.path(paths[".preview.png"]), *fit_preview(photo.image, d))
            if method == "plane":
                write_planes(stage.path(paths[".planes.npz"]), labels=res.labels,
                             alpha=res.alpha, intrinsics=res.work_intrinsics,
                             image_shape=d.shape, extra={"edges": res.edges, "y": res.y},
                             source=src, depth_range=(model.settings["min_depth"],
                                                      model.settings["max_depth"]))
    except WrittenMeanwhile as exc:  # another run, started alongside, was first
        return {"input": str(src), "skipped": True, "reason": exc.reason,
                "existing": [str(exc.path)]}
    out = {s.lstrip("."): str(paths[s]) for s in wanted}
    if overwrite:  # the old run's files this one did not write
        remove_stale(paths[s] for s in SUFFIXES if s not in wanted)
    valid = np.isfinite(d)
    return {"input": str(src), "outputs": out, "width": int(d.shape[1]),
            "height": int(d.shape[0]), "focal_px": round(photo.intrinsics.fx, 3),
            "focal_source": photo.focal_source, "method": method, "solver": solver,
            "min_m": float(np.min(d[valid])) if valid.any() else None,
            "median_m": float(np.median(d[valid])) if valid.any() else None,
            "max_m": float(np.max(d[valid])) if valid.any() else None,
            "superpixels": int(res.alpha.shape[0]) if res.alpha is not None else None,
            "pointwise_blend": res.pointwise_blend,
            "seconds": round(time.perf_counter() - t0, 3),
            "timings": {k: round(v, 4) for k, v in res.timings.items()}}


_WORKER = {}


def _init_worker(model_path):
    from make3d.io.models import load_model

    _WORKER["model"] = load_model(model_path)


def _work(args):
    src, kw = args
    try:
        return run_one(src, _WORKER["model"], **kw)
    except Make3DError as exc:  # named by its photo, as in a batch it must be
        msg = str(exc)
        return {"input": str(src), "error": msg if str(src) in msg else f"{src}: {msg}"}
    except MemoryError:
        return {"input": str(src), "error": f"{src}: out of memory; try a smaller photo"}
    except Exception as exc:  # noqa: BLE001 - a bug must not stop the batch's other photos
        return {"input": str(src), "error": internal_error(src, exc)}


@click.command(short_help="Metric depth maps from single photos.")
@click.argument("inputs", nargs=-1, required=True, metavar="PHOTO... | -")
@out_opt
@model_opt
@method_opt
@solver_opt
@focal_opts
@click.option("--no-preview", is_flag=True, help="Do not write NAME.preview.png.")
@overwrite_opt
@json_opt
@jobs_opt
@click.pass_context
def depth(ctx, inputs, out_dir, model_path, method, solver, focal_px, fov_deg, no_preview,
          overwrite, as_json, jobs):
    """Estimate metric depth of each PHOTO (JPEG, PNG, TIFF, WebP).

    Writes NAME.depth.npy (float32 metres, z along the optical axis, NaN =
    unknown), NAME.depth.png (uint16 millimetres), NAME.preview.png (the photo
    beside its colour-mapped depth) and NAME.planes.npz (superpixels and plane
    parameters, for `make3d mesh`). `-` reads photo paths from stdin.

    \b
    Examples:
      make3d depth examples/outdoor_rocket.jpg --out out/
      ls *.jpg | make3d depth - --out out/ --json --jobs 2
    """
    paths = expand_inputs(inputs)
    if not paths:
        raise click.UsageError("no input photos given")
    prepare_out_dir(out_dir)
    model = load_model_or_exit(model_path, method)  # also fails fast, once, before workers start
    kw = dict(out_dir=out_dir, method=method, solver=solver, focal_px=focal_px,
              fov_deg=fov_deg, overwrite=overwrite, preview=not no_preview)
    verbosity = ctx.obj.get("verbosity", 0) if ctx.obj else 0
    # two inputs named alike (a/x.jpg, b/x.jpg, or x.jpg and x.png) would write the same files
    clashes = find_collisions(paths, lambda p: output_paths(p, out_dir).values())
    todo = [(p, kw) for i, p in enumerate(paths) if i not in clashes]

    def in_order(done):  # the results of ``todo`` with the clashes put back in their places
        for i, p in enumerate(paths):
            yield {"input": str(p), **clashes[i]} if i in clashes else next(done)

    def results():
        if jobs == 1:
            _WORKER["model"] = model
            yield from in_order(map(_work, todo))
        else:
            from make3d.workers import process_pool

            with process_pool(jobs, initializer=_init_worker, initargs=(model_path,)) as ex:
                yield from in_order(ex.map(_work, todo))

    from make3d.cli.progress import Progress
    from make3d.io.depthmaps import json_line

    bar = Progress(len(paths), "depth", enabled=len(paths) > 1 and verbosity >= 0)
    lines = verbosity > 0 or not bar.tty  # on a terminal the bar replaces the per-photo lines
    failed = 0

    def report(k, r):
        prefix = f"[{k}/{len(paths)}] " if len(paths) > 1 and not bar.tty else ""
        if "error" in r:
            bar.write(f"make3d: error: {prefix}{r['error']}")   # [k/N] as the other lines
        elif r.get("skipped"):
            if verbosity >= 0:  # even on a terminal: the user asked for outputs not written
                bar.write(f"{prefix}{r['input']}: skipped, {r['reason']}")
        else:
            if verbosity >= 0 and lines:
                bar.write(f"{prefix}{r['input']}: depth {r['min_m']:.2f}-{r['max_m']:.2f} m "
                          f"(median {r['median_m']:.2f}), focal {r['focal_px']:.1f} px from "
                          f"{r['focal_source']}, {r['seconds']:.2f} s")
            if verbosity > 0 and r.get("timings"):   # -v: where the time went
                bar.write(f"{prefix}{r['input']}: {stage_times(r['timings'])}")
            n_sp = r.get("superpixels")
            if verbosity >= 0 and n_sp is not None and n_sp < FEW_SUPERPIXELS:
                bar.write(f"make3d: warning: {r['input']}: only {n_sp} superpixel"
                          f"{'s' if n_sp != 1 else ''} (a featureless or tiny photo): its "
                          f"depth is little more than a guess")
        if bar.tty:
            bar.update(k)
        if as_json:
            click.echo(json_line(r))
            sys.stdout.flush()

    # closed on the way out of an interrupt or error, so the worker pool inside stops at once
    # (not when the traceback that holds the generator is freed)
    with contextlib.closing(results()) as done:
        for k, r in enumerate(done, 1):
            failed += "error" in r
            report(k, r)
    if failed:
        sys.exit(1)
