"""``make3d stereo``: depth of a rectified stereo pair, improved with monocular cues."""

import os
import sys
import time
from pathlib import Path

import click

from make3d.cli.options import (fail, finite_float, internal_error, json_opt, load_model_or_exit,
                                model_opt, out_option, overwrite_opt, positive_float,
                                prepare_out_dir, solver_opt, stage_times, warn)
from make3d.cli.outputs import (Staging, WrittenMeanwhile, existing, refuse_replacing,
                                remove_stale, skip_reason)
from make3d.errors import Make3DError

#: Below this fraction of matched pixels the fused depth is (nearly) all monocular, and
#: ``make3d stereo`` says so on stderr. The 15 Middlebury 2014Q pairs match 59-91 % with SGBM
#: (PianoL, lit differently in its two views, 59 %; the median pair 86 %), and a pair of
#: one image twice or of two textureless views 0 %: 5 % is an order of magnitude below any
#: real pair yet leaves a pair whose matches cover only a small object unflagged.
MIN_STEREO_FRACTION = 0.05
#: A pair whose views share fewer than make3d.core.stereo.MIN_FEATURE_MATCHES features (so
#: its rectification could not be checked) and whose stereo matched less than this fraction
#: of the pixels gets a warning that the two files may not be one pair. Views of two
#: different scenes, or a mirrored right view, match 12-16 % (of ArtL); the 2014Q pairs
#: 59-91 %, Jadeplant, with only 17 feature matches, 65 %.
UNCHECKED_PAIR_FRACTION = 0.4

#: Outputs per pair, named after the left image.
SUFFIXES = (".depth.npy", ".depth.png", ".preview.png", ".planes.npz", ".disparity.pfm",
            ".confidence.png")


def output_paths(left, out_dir, *, preview=True, planes=True):
    """The output paths of a pair whose left image is ``left`` (beside it or in ``out_dir``)."""
    left = Path(left)
    folder = Path(out_dir) if out_dir else left.parent
    skip = {".preview.png"} if not preview else set()
    if not planes:
        skip.add(".planes.npz")
    return {s: folder / (left.stem + s) for s in SUFFIXES if s not in skip}


def read_calibration(path, width, height, *, grey=False):
    """A :class:`~make3d.core.stereo.StereoCalib` from a Middlebury or KITTI calibration file.

    Middlebury ``calib.txt`` (``cam0=[...]``) and KITTI files (``P2:`` /
    ``P_rect_02:``, or the grey cameras' ``P0:`` / ``P_rect_00:``, preferred
    for a grey pair, ``grey=True``) are told apart by their content.  Errors
    name the file.

    Raises
    ------
    FormatError
        If the file is missing or in neither format.
    InvalidInputError
        If it is inconsistent or for another image size.
    """
    from make3d.core.stereo import StereoCalib
    from make3d.errors import FormatError
    from make3d.io.datasets import read_kitti_calib, read_middlebury_calib

    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise FormatError(f"calibration {path} does not exist; give the pair's calib.txt "
                          f"or --focal-px and --baseline-m") from None
    except OSError as exc:
        raise FormatError(f"cannot read calibration {path}: {exc.strerror or exc}") from None
    from make3d.errors import InvalidInputError

    try:
        if "cam0" in text:
            return StereoCalib.from_middlebury(read_middlebury_calib(path), width, height)
        if any(key in text for key in ("P2:", "P_rect_02:", "P0:", "P_rect_00:")):
            return StereoCalib.from_kitti(read_kitti_calib(path), width, height, grey=grey)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{path}: {exc}") from None
    raise FormatError(f"{path} is neither a Middlebury calib.txt (cam0=..., cam1=..., "
                      f"baseline=..., doffs=...) nor a KITTI calibration (P2:/P3:, "
                      f"P_rect_02:/P_rect_03:, or the grey cameras' P0:/P1:); give the pair's "
                      f"calibration file, or --focal-px and --baseline-m instead of --calib")


def searched_depth_range(res, calib, model):
    """(min, max) z-depth in metres that the searched disparity range spans, within the
    model's depth limits: a plane extrapolated past it is no evidence (``make3d mesh``
    treats what lies beyond as out of range, as it does for single photos)."""
    from make3d.core.model import DEFAULT_SETTINGS

    s = model.settings if model is not None else DEFAULT_SETTINGS
    lo_d = res.stereo.min_disparity + calib.doffs
    hi_d = res.stereo.min_disparity + res.stereo.num_disparities + calib.doffs
    fb = calib.fx * calib.baseline_m
    near = max(float(s["min_depth"]), fb / hi_d if hi_d > 0 else float(s["min_depth"]))
    far = min(float(s["max_depth"]), fb / lo_d if lo_d > 0 else float(s["max_depth"]))
    return near, max(far, near * (1 + 1e-6))


def run_pair(left_path, right_path, model, *, calib_path, focal_px, baseline_m, doffs, out_dir,
             backend, fusion, min_disparity, max_disparity, sigma_g, solver, preview,
             overwrite):
    """Depth of one pair, written beside the left image or into ``out_dir``; a summary dict.

    Without ``overwrite`` nothing is done if any of the six files named after the left image
    exists (a ``"skipped"`` summary naming them), nor if one appears while the depth is
    computed (another run's: skipped too, none of this run's files is kept); with it, those
    this run does not write are removed once the new files are in place. The new files
    appear together, once all are complete (:class:`make3d.cli.outputs.Staging`).

    Raises
    ------
    InvalidInputError
        Also if the depth has no valid pixel (``fusion="none"`` and stereo matched
        none): nothing is written.
    """
    import numpy as np

    from make3d.core.stereo import (LARGE_BASELINE_M, StereoCalib, estimate_stereo_depth,
                                    planes_for_depth)
    from make3d.errors import InvalidInputError
    from make3d.io.depthmaps import (fit_preview, write_depth_npy, write_depth_png, write_planes,
                                     write_preview)
    from make3d.io.images import read_image, write_image
    from make3d.io.pfm import write_pfm

    t0 = time.perf_counter()
    paths = output_paths(left_path, out_dir, preview=preview, planes=fusion == "plane")
    family = output_paths(left_path, out_dir)  # every file named after LEFT, written or not
    for src in (left_path, right_path):
        refuse_replacing(family.values(), src, f"the input {src}",
                         "; rename it or choose another --out")
    found = existing(family.values())  # any of them: outputs of two runs must not mix
    if found and not overwrite:
        return {"input": str(left_path), "left": str(left_path), "right": str(right_path),
                "skipped": True, "reason": skip_reason(found),
                "existing": [str(p) for p in found]}
    left = read_image(left_path)
    right = read_image(right_path)
    H, W = left.image.shape[:2]
    if right.image.shape[:2] != (H, W):
        raise InvalidInputError(
            f"{left_path} is {W}x{H} but {right_path} is {right.image.shape[1]}x"
            f"{right.image.shape[0]} px; give the two views of one rectified pair")
    if calib_path is not None:
        img = left.image                 # (H, W, 3); a grey photo has three equal channels
        grey = bool((img[..., 0] == img[..., 1]).all() and (img[..., 1] == img[..., 2]).all())
        calib = read_calibration(calib_path, W, H, grey=grey)
        if calib.baseline_m > LARGE_BASELINE_M:   # as --baseline-m is warned
            warn(f"{calib_path}: the baseline is {calib.baseline_m:g} m, over "
                 f"{LARGE_BASELINE_M:g} m: is the calibration in other units (KITTI's are "
                 f"pixels times metres, Middlebury's baseline millimetres)?")
    else:
        calib = StereoCalib.from_focal_baseline(focal_px, baseline_m, W, H, doffs=doffs)
    res = estimate_stereo_depth(left.image, right.image, calib, model, backend=backend,
                                fusion=fusion, min_disparity=min_disparity,
                                max_disparity=max_disparity, sigma_g=sigma_g, solver=solver)
    d = res.depth
    valid = np.isfinite(d)
    if not valid.any():  # only without fusion: an all-NaN depth would be a meaningless output
        # (matches that all lie past infinity, d + doffs <= 0, are refused by
        # estimate_stereo_depth with any fusion)
        raise InvalidInputError(
            f"{left_path}: stereo matched no pixel (the two views may be the same image "
            f"or have no texture); nothing written")
    # everything is computed: now write, into a staging folder (all files appear, or none)
    try:
        with Staging(overwrite=overwrite, family=family.values()) as stage:
            for suffix, final in paths.items():
                path = stage.path(final)
                if suffix == ".depth.npy":
                    write_depth_npy(path, d)
                elif suffix == ".depth.png":
                    write_depth_png(path, d)
                elif suffix == ".preview.png":
                    write_preview(path, *fit_preview(left.image, d))
                elif suffix == ".planes.npz":
                    write_planes(path, labels=res.labels, alpha=planes_for_depth(res),
                                 intrinsics=res.work_intrinsics, image_shape=d.shape,
                                 extra={"edges": res.edges, "y": res.y}, source=left_path,
                                 depth_range=searched_depth_range(res, calib, model))
                elif suffix == ".disparity.pfm":
                    write_pfm(path, res.disparity)
                elif suffix == ".confidence.png":
                    write_image(path, np.round(res.confidence * 255).astype(np.uint8))
    except WrittenMeanwhile as exc:  # another run, started alongside, was first
        return {"input": str(left_path), "left": str(left_path), "right": str(right_path),
                "skipped": True, "reason": exc.reason, "existing": [str(exc.path)]}
    if overwrite:  # e.g. the planes of an earlier --fusion plane run: they would not match
        remove_stale(p for s, p in family.items() if s not in paths)
    return {"input": str(left_path), "left": str(left_path), "right": str(right_path),
            "outputs": {k.lstrip("."): str(p) for k, p in paths.items()},
            "width": W, "height": H, "method": res.method, "calibration": calib.to_dict(),
            "disparity_range": [res.stereo.min_disparity,
                                res.stereo.min_disparity + res.stereo.num_disparities],
            "stereo_valid_fraction": round(float(res.stereo.valid.mean()), 4),
            "row_offset_px": res.rectification.get("row_offset_px"),
            "feature_matches": res.rectification.get("matches"),
            "mono_scale": round(res.mono_scale, 4),
            "min_m": float(np.min(d[valid])) if valid.any() else None,
            "median_m": float(np.median(d[valid])) if valid.any() else None,
            "max_m": float(np.max(d[valid])) if valid.any() else None,
            "seconds": round(time.perf_counter() - t0, 3),
            "timings": {k: round(v, 4) for k, v in res.timings.items()}}


@click.command(short_help="Depth of a rectified stereo pair, improved with monocular cues.")
@click.argument("left", type=click.Path(dir_okay=False))
@click.argument("right", type=click.Path(dir_okay=False))
@click.option("--calib", "calib_path", type=click.Path(dir_okay=False), default=None,
              help="Calibration file: Middlebury calib.txt or KITTI (P2/P3, P_rect_02/03; "
                   "the grey cameras' P0/P1 for a grey pair).")
@click.option("--focal-px", type=float, default=None, callback=positive_float,
              help="Focal length in pixels (instead of --calib; with --baseline-m).")
@click.option("--baseline-m", type=float, default=None, callback=positive_float,
              help="Baseline in metres (instead of --calib; with --focal-px).")
@click.option("--doffs", type=float, default=0.0, show_default=True, callback=finite_float,
              help="Disparity offset cx_right - cx_left in pixels (with --focal-px).")
@out_option("LEFT")
@model_opt
@click.option("--backend", type=click.Choice(["sgbm", "sad"]), default="sgbm",
              show_default=True,
              help="Matcher: OpenCV's semi-global matcher or the seed's SAD matcher.")
@click.option("--fusion", type=click.Choice(["plane", "point-laplacian", "none"]),
              default="plane", show_default=True,
              help="Stereo + mono in the plane MRF, in the point-wise Laplacian MRF, or "
                   "stereo alone.")
@click.option("--min-disparity", type=float, default=None, callback=finite_float,
              help="Smallest disparity searched, pixels (default: from features).")
@click.option("--max-disparity", type=float, default=None, callback=finite_float,
              help="Largest disparity searched, pixels (default: calib ndisp, else from "
                   "features).")
@click.option("--sigma-g", type=float, default=0.2, show_default=True,
              callback=positive_float, help="Disparity standard deviation, pixels.")
@solver_opt
@click.option("--no-preview", is_flag=True, help="Do not write NAME.preview.png.")
@overwrite_opt
@json_opt
@click.pass_context
def stereo(ctx, left, right, calib_path, focal_px, baseline_m, doffs, out_dir, model_path,
           backend, fusion, min_disparity, max_disparity, sigma_g, solver, no_preview,
           overwrite, as_json):
    """Metric depth of the rectified pair LEFT RIGHT (LEFT is the reference view).

    Writes, named after LEFT: NAME.depth.npy (float32 metres, z along the
    optical axis), NAME.depth.png (uint16 mm), NAME.preview.png,
    NAME.planes.npz (with --fusion plane, for `make3d mesh`),
    NAME.disparity.pfm (pixels) and NAME.confidence.png (0-255).

    \b
    Examples:
      make3d stereo im0.png im1.png --calib calib.txt --out out/
      make3d stereo left.png right.png --focal-px 721.5 --baseline-m 0.54 --json
    """
    from make3d.io.depthmaps import json_line

    if calib_path is not None and (focal_px is not None or baseline_m is not None):
        raise click.UsageError("give either --calib or --focal-px with --baseline-m, not both")
    if calib_path is not None and \
            ctx.get_parameter_source("doffs") is not click.core.ParameterSource.DEFAULT:
        raise click.UsageError("--doffs goes with --focal-px and --baseline-m; with --calib "
                               "the calibration file gives it (Middlebury's doffs=)")
    if calib_path is None and (focal_px is None or baseline_m is None):
        raise click.UsageError("calibration missing: give --calib calib.txt, or both "
                               "--focal-px and --baseline-m")
    if min_disparity is not None and max_disparity is not None \
            and not max_disparity > min_disparity:
        raise click.UsageError(f"--max-disparity ({max_disparity:g}) must be above "
                               f"--min-disparity ({min_disparity:g})")
    for p in (left, right):
        if not os.path.isfile(p):
            fail(f"{p}: no such file; check the path")
            sys.exit(1)
    if calib_path is not None and not os.path.isfile(calib_path):
        # checked first: even a pair whose outputs exist (and would be skipped)
        fail(f"calibration {calib_path} does not exist; give the pair's calib.txt "
             f"(Middlebury or KITTI)")
        sys.exit(2)      # a usage error, as a missing --model
    from make3d.core.stereo import LARGE_BASELINE_M, MIN_FEATURE_MATCHES, WARN_ROW_OFFSET_PX

    if baseline_m is not None and baseline_m > LARGE_BASELINE_M:
        warn(f"--baseline-m {baseline_m:g} is over {LARGE_BASELINE_M:g} m; it takes metres "
             f"(if {baseline_m:g} is in millimetres, give --baseline-m "
             f"{baseline_m / 1000:g})")
    prepare_out_dir(out_dir)
    model = load_model_or_exit(
        model_path, "point-laplacian" if fusion == "point-laplacian" else None,
        option="--fusion") if fusion != "none" else None
    verbosity = ctx.obj.get("verbosity", 0) if ctx.obj else 0
    try:
        r = run_pair(left, right, model, calib_path=calib_path, focal_px=focal_px,
                     baseline_m=baseline_m, doffs=doffs, out_dir=out_dir, backend=backend,
                     fusion=fusion, min_disparity=min_disparity, max_disparity=max_disparity,
                     sigma_g=sigma_g, solver=solver, preview=not no_preview,
                     overwrite=overwrite)
    except Exception as exc:  # noqa: BLE001 - one line, never a traceback
        if isinstance(exc, Make3DError):
            message = str(exc)
            if not any(str(p) in message for p in (left, right, calib_path) if p):
                message = f"{left}, {right}: {message}"   # name the pair, as depth does
        elif isinstance(exc, MemoryError):
            message = (f"{left}, {right}: out of memory; try smaller images or a smaller "
                       f"--max-disparity")
        else:
            message = internal_error(left, exc)
        fail(message)
        if as_json:
            click.echo(json_line({"input": str(left), "left": str(left), "right": str(right),
                                  "error": message}))
        sys.exit(1)
    if r.get("skipped"):
        if verbosity >= 0:
            click.echo(f"{left}: skipped, {r['reason']}", err=True)
    elif verbosity >= 0:
        depth_range = ("no valid depth" if r["median_m"] is None else
                       f"depth {r['min_m']:.2f}-{r['max_m']:.2f} m (median "
                       f"{r['median_m']:.2f})")
        click.echo(f"{left}: {depth_range}, {r['method']}, stereo matched "
                   f"{100 * r['stereo_valid_fraction']:.0f}% of pixels, {r['seconds']:.2f} s",
                   err=True)
    if verbosity > 0 and not r.get("skipped") and r.get("timings"):   # -v: where the time went
        click.echo(f"{left}: {stage_times(r['timings'])}", err=True)
    offset = None if r.get("skipped") else r.get("row_offset_px")
    if offset is not None and offset >= WARN_ROW_OFFSET_PX and verbosity >= 0:
        warn(f"{left}: matched features are {offset:.1f} px apart vertically; the pair is "
             f"rectified only roughly, and from about 1 px on fewer pixels match and more are "
             f"wrong (rectify it more precisely, cv2.stereoRectify)")
    if not r.get("skipped") and r.get("feature_matches") is not None \
            and r["feature_matches"] < MIN_FEATURE_MATCHES \
            and MIN_STEREO_FRACTION <= r["stereo_valid_fraction"] < UNCHECKED_PAIR_FRACTION \
            and verbosity >= 0:     # (below MIN_STEREO_FRACTION the next warning says it)
        warn(f"{left}, {right}: only {r['feature_matches']} features match between the views "
             f"and stereo matched {100 * r['stereo_valid_fraction']:.0f}% of the pixels: "
             f"they may not be the two views of one rectified pair; check the two files")
    if (not r.get("skipped") and r["stereo_valid_fraction"] < MIN_STEREO_FRACTION
            and verbosity >= 0):
        what = ("mostly unknown (NaN)" if r["method"].endswith("+none")
                else "(nearly) monocular")
        warn(f"{left}: stereo matched only {100 * r['stereo_valid_fraction']:.1f}% of the "
             f"pixels (the same image twice, or views without texture?), so the depth is "
             f"{what}")
    if as_json:
        click.echo(json_line(r))
