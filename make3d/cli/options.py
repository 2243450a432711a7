"""Options and helpers shared by the make3d subcommands.

* ``model_opt`` (--model): depth, eval, train (--init).
* ``method_opt`` (--method), ``solver_opt`` (--solver): depth, eval.
* ``out_opt`` (--out), ``overwrite_opt`` (--overwrite), ``json_opt`` (--json),
  ``jobs_opt`` (--jobs): depth, eval, train.
* ``focal_opts`` (--focal-px, --fov-deg): depth, mesh, stereo.
* ``prepare_out_dir``: depth, stereo.
"""

import sys

import click

from make3d.errors import Make3DError

model_opt = click.option(
    "--model", "model_path", type=click.Path(dir_okay=False), default=None,
    help="Depth model .npz (default: the model shipped with make3d).")
method_opt = click.option(
    "--method", type=click.Choice(["plane", "point-gaussian", "point-laplacian"]),
    default="plane", show_default=True,
    help="Plane-parameter MRF (Make3D) or the point-wise Gaussian/Laplacian MRF.")
solver_opt = click.option(
    "--solver", type=click.Choice(["fast", "highs"]), default="fast", show_default=True,
    help="MAP solver: sparse IRLS (fast) or the exact LP in HiGHS.")
out_opt = click.option(
    "--out", "out_dir", type=click.Path(file_okay=False), default=None,
    help="Output folder (created if missing; default: beside each input).")
overwrite_opt = click.option(
    "--overwrite", is_flag=True, help="Replace existing outputs (default: keep them).")
json_opt = click.option(
    "--json", "as_json", is_flag=True, help="Print one JSON line per input on stdout.")
jobs_opt = click.option(
    "--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True,
    help="Worker processes.")


def positive_float(ctx, param, value):
    """Click callback: ``None`` or a finite positive float."""
    if value is not None and not value > 0:
        raise click.BadParameter(f"must be positive, got {value}")
    return value


def focal_opts(f):
    """--focal-px and --fov-deg (mutually exclusive)."""
    f = click.option("--fov-deg", type=click.FloatRange(1.0, 179.0), default=None,
                     help="Horizontal field of view in degrees (overrides EXIF).")(f)
    f = click.option("--focal-px", type=float, default=None, callback=positive_float,
                     help="Focal length in pixels (overrides EXIF and --fov-deg).")(f)
    return f


def prepare_out_dir(out_dir):
    """Create ``--out`` if missing and check it is writable (click.BadParameter if not)."""
    import os

    if not out_dir:
        return
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise click.BadParameter(f"cannot create {out_dir}: {exc.strerror}",
                                 param_hint="--out") from None
    if not os.access(out_dir, os.W_OK):
        raise click.BadParameter(f"{out_dir} is not writable", param_hint="--out")


def fail(message):
    """Print one line on stderr, no traceback."""
    click.echo(f"make3d: error: {message}", err=True)


def load_model_or_exit(path):
    """Load a model or exit with status 1 and one line on stderr."""
    from make3d.io.models import load_model

    try:
        return load_model(path)
    except Make3DError as exc:
        fail(str(exc))
        sys.exit(1)


def expand_inputs(inputs):
    """Input paths, with ``-`` replaced by the paths read from stdin (one a line)."""
    out = []
    for item in inputs:
        if item == "-":
            out.extend(line.strip() for line in sys.stdin if line.strip())
        else:
            out.append(item)
    return out
