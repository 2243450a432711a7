"""``make3d synth``: render simulated photos with exact depth into a dataset folder."""

import sys

import click

from make3d.cli.options import fail, jobs_opt, positive_float, prepare_out_dir
from make3d.errors import Make3DError
from make3d.sim import MAX_COUNT, WORLDS


def _size(ctx, param, value):
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 320x240, got {value!r}") from None
    if w < 16 or h < 16:  # make3d.io.images.MIN_SIDE: smaller photos no command can use
        raise click.BadParameter(f"width and height must be at least 16 pixels (the smallest "
                                 f"photo make3d works on), got {value}")
    return w, h


@click.command(short_help="Render simulated photos with exact depth.")
@click.argument("world", metavar="WORLD", type=click.Choice(sorted(WORLDS)))
@click.option("--count", "-n", type=click.IntRange(min=1, max=MAX_COUNT), required=True,
              help="Number of samples.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Dataset folder (created if missing).")
@click.option("--size", default="320x240", show_default=True, callback=_size,
              help="Image size WIDTHxHEIGHT.")
@click.option("--detail", type=click.IntRange(1, 8), default=8, show_default=True,
              help="Level of graphical detail (seed Fig. 4.5: 1 flat uniform ... 8 texture+shadows).")
@click.option("--stereo", "stereo_m", type=click.FloatRange(0.0, 10.0, min_open=True),
              default=None, callback=positive_float,
              help="Also render a rectified right image BASELINE metres to the right "
                   "(0 < BASELINE <= 10).")
@click.option("--views", type=click.IntRange(0, 99), default=0, show_default=True,
              help="Also render N views around the scene, with their poses.")
@jobs_opt
@click.option("--resume", is_flag=True, help="Finish an interrupted run with the same settings.")
@click.option("--overwrite", is_flag=True,
              help="Replace a dataset already in --out (default: refuse; see --resume).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON line per sample on stdout.")
@click.pass_context
def synth(ctx, world, count, out_dir, size, detail, stereo_m, views, jobs, resume, overwrite,
          as_json):
    """Render COUNT samples of WORLD into a dataset folder.

    WORLD is one of outdoor, indoor, forest, tabletop, dishwasher, door. Each
    sample is NNNNNN.png (RGB), NNNNNN.depth.npy (float32 z-depth in metres,
    NaN where nothing was hit), NNNNNN.depth.png (uint16 mm), NNNNNN.seg.png
    (body id + 1) and NNNNNN.json (K, pose, labels); `make3d train` and
    `make3d eval` read the folder as synth:DIR. The same --seed gives the same
    files, with any --jobs.

    \b
    Examples:
      make3d synth outdoor --count 500 --out data/outdoor
      make3d --seed 7 synth forest --count 200 --detail 3 --out data/forest3
      make3d synth tabletop --count 50 --stereo 0.06 --views 4 --out data/table
    """
    from make3d.cli.progress import Progress
    from make3d.io.depthmaps import json_line
    from make3d.sim.synth import SynthOptions, generate

    seed = ctx.obj.get("seed", 0) if ctx.obj else 0
    verbosity = ctx.obj.get("verbosity", 0) if ctx.obj else 0
    if resume and overwrite:
        raise click.UsageError("--resume and --overwrite exclude each other")
    try:
        options = SynthOptions(world=world, width=size[0], height=size[1], detail=detail,
                               stereo_baseline_m=stereo_m, views=views)
    except Make3DError as exc:   # an option out of range: a usage error (exit 2), as train's
        raise click.UsageError(str(exc)) from None
    prepare_out_dir(out_dir)     # an --out that cannot be written: exit 2, as the others
    try:
        bar = Progress(count, f"synth {world}", enabled=verbosity >= 0)

        def report(done, total, res):
            if res is not None and as_json:
                click.echo(json_line(res))
                sys.stdout.flush()
            if res is not None and "error" in res:
                fail(f"sample {res['index']:06d}: {res['error']}")
            bar.update(done)

        summary = generate(out_dir, count, options, seed=seed, jobs=jobs, resume=resume,
                           overwrite=overwrite, callback=report)
    except Make3DError as exc:
        fail(str(exc))
        sys.exit(1)
    if verbosity >= 0:
        click.echo(f"{summary['folder']}: {summary['rendered']} rendered, {summary['skipped']} "
                   f"kept, {len(summary['failed'])} failed in {summary['seconds']:.1f} s", err=True)
    if summary["failed"]:
        sys.exit(1)
