"""Options and helpers shared by the make3d subcommands.

* ``model_opt`` (--model): depth, eval, train (--init).
* ``method_opt`` (--method), ``solver_opt`` (--solver): depth, eval.
* ``out_opt`` (--out), ``overwrite_opt`` (--overwrite), ``json_opt`` (--json),
  ``jobs_opt`` (--jobs): depth, eval, train.
* ``focal_opts`` (--focal-px, --fov-deg): depth, mesh, stereo.
* ``prepare_out_dir``: depth, stereo.
* ``fail``, ``warn``: one error or warning line on stderr (every command).
"""

import math
import sys

import click

from make3d.errors import Make3DError

model_opt = click.option(
    "--model", "model_path", type=click.Path(exists=True, dir_okay=False), default=None,
    help="Depth model .npz (default: the model shipped with make3d).")
method_opt = click.option(
    "--method", type=click.Choice(["plane", "point-gaussian", "point-laplacian"]),
    default="plane", show_default=True,
    help="Plane-parameter MRF (Make3D; its data term blends in the point-wise Gaussian "
         "MRF's prediction when the model has one: setting pointwise_blend) or the "
         "point-wise Gaussian/Laplacian MRF alone.")
solver_opt = click.option(
    "--solver", type=click.Choice(["fast", "highs"]), default="fast", show_default=True,
    help="MAP solver: a sparse primal-dual interior-point method (fast) or the exact LP in "
         "HiGHS.")
def out_option(beside="each input"):
    """``--out DIR`` (an output folder, created if missing; default beside ``beside``)."""
    return click.option(
        "--out", "out_dir", type=click.Path(file_okay=False), default=None,
        help=f"Output folder (created if missing; default: beside {beside}).")


out_opt = out_option()
overwrite_opt = click.option(
    "--overwrite", is_flag=True,
    help="Replace an input's existing outputs, and remove its old ones this run does not "
         "write (default: skip an input any of whose outputs exists).")
json_opt = click.option(
    "--json", "as_json", is_flag=True, help="Print one JSON line per input on stdout.")
jobs_opt = click.option(
    "--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True,
    help="Worker processes.")


def positive_float(ctx, param, value):
    """Click callback: ``None`` or a finite positive float."""
    if value is not None and not (value > 0 and math.isfinite(value)):
        raise click.BadParameter(f"must be a finite positive number, got {value}")
    return value


def not_nan(ctx, param, value):
    """Click callback: ``None`` or a float that is not NaN (click's ranges let NaN through)."""
    if value is not None and math.isnan(value):
        raise click.BadParameter(f"must be a number, got {value}")
    return value


def finite_float(ctx, param, value):
    """Click callback: ``None`` or a finite float (click's float type takes nan and inf)."""
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"must be a finite number, got {value}")
    return value


def focal_opts(f):
    """--focal-px and --fov-deg (mutually exclusive: giving both is a usage error)."""
    import functools

    @functools.wraps(f)
    def command(*args, **kwargs):
        if kwargs.get("focal_px") is not None and kwargs.get("fov_deg") is not None:
            raise click.UsageError("--focal-px and --fov-deg both set the focal length: "
                                   "give one of them")
        return f(*args, **kwargs)

    command = click.option(
        "--fov-deg", type=click.FloatRange(1.0, 179.0), default=None, callback=finite_float,
        help="Field of view along the photo's long side, in degrees (overrides EXIF; "
             "without either, 60 degrees: make3d.core.camera.DEFAULT_FOV_DEG).")(command)
    command = click.option(
        "--focal-px", type=float, default=None, callback=positive_float,
        help="Focal length in pixels of the photo at full size (overrides EXIF).")(command)
    return command


def prepare_out_dir(out_dir):
    """Check that ``--out`` is writable or can be created (click.BadParameter if not).

    Nothing is created here: the folder is made when the first output is
    written (:class:`make3d.cli.outputs.Staging`), so a run that fails before
    that leaves no empty folder behind.
    """
    from make3d.cli.outputs import check_folder

    if not out_dir:
        return
    problem = check_folder(out_dir)
    if problem:
        raise click.BadParameter(problem, param_hint="--out")


#: Fewer superpixels than this and ``make3d depth`` / ``make3d mesh`` warn that the photo
#: gave the model almost nothing to go on (real 640 x 480 photos give 700-1900:
#: bench/depth_ablation.py; a uniform grey or black photo gives 1).
FEW_SUPERPIXELS = 10


def stage_times(timings):
    """``"stages: filters 0.03 s, superpixels 0.12 s, ..."`` of a result's timings (seconds)."""
    return "stages: " + ", ".join(f"{k} {v:.3f} s" for k, v in timings.items())


def fail(message):
    """Print one line on stderr, no traceback."""
    click.echo(f"make3d: error: {message}", err=True)


def warn(message):
    """Print one warning line on stderr."""
    click.echo(f"make3d: warning: {message}", err=True)


def internal_error(src, exc):
    """The one-line error of an input that hit a bug (an exception make3d did not foresee).

    A batch goes on with its other inputs; the traceback is logged at debug
    level (``make3d -vv``) for the bug report.
    """
    import logging

    logging.getLogger("make3d").debug("%s failed", src, exc_info=exc)
    text = " ".join(str(exc).split())           # one line (OpenCV's messages span several)
    if len(text) > 300:
        text = text[:297] + "..."
    return (f"{src}: internal error ({type(exc).__name__}: {text}); this is a bug, please "
            f"report it with the output of 'make3d -vv'")


def load_model_or_exit(path, method=None, option="--method"):
    """Load a model, or exit with one line on stderr.

    Parameters
    ----------
    path : str or None
        ``--model`` (None: the shipped model).
    method : str, optional
        ``--method``: also check that the model has what it needs
        (:func:`make3d.core.depth.check_method`).
    option : str, optional
        The option the messages name (``make3d stereo``: ``--fusion``).

    Returns
    -------
    DepthModel
        Exits with status 1 if the file is missing or not a valid model, and with
        status 2 (a usage error: no input could succeed) if the model lacks the
        MRF that ``method`` needs.
    """
    from make3d.core.depth import check_method
    from make3d.errors import InvalidInputError
    from make3d.io.models import load_model

    try:
        model = load_model(path)
        if method is not None:
            check_method(model, method, "the shipped model" if path is None else f"model {path}",
                         option=option)
        return model
    except InvalidInputError as exc:
        fail(str(exc))
        sys.exit(2)
    except Make3DError as exc:
        fail(str(exc))
        sys.exit(1)


def _chomp(line):
    """``line`` without its line ending (``\\n`` or ``\\r\\n``), nothing else."""
    if line.endswith("\n"):
        line = line[:-1]
    return line[:-1] if line.endswith("\r") else line


def expand_inputs(inputs):
    """Input paths, with ``-`` replaced by the paths read from stdin (one a line).

    Only the line ending is removed from a line (names may begin or end with
    spaces); blank lines are skipped.
    """
    out = []
    for item in inputs:
        if item == "-":
            # only the line ending goes: a name may begin or end with spaces
            out.extend(_chomp(line) for line in sys.stdin if line.strip())
        else:
            out.append(item)
    return out
