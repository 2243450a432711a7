"""``make3d train``: learn a depth model from photos with true depth."""

import collections
import contextlib
import shlex
import sys
import time
from pathlib import Path

import click

from make3d.cli.options import fail, internal_error, jobs_opt, warn
from make3d.workers import process_pool
from make3d.errors import InvalidInputError, Make3DError


def _rows_of(args):
    """(training rows, None, False) of a sample; (None, message, failed) if it gives none.

    ``failed`` is False for a sample skipped by design (no true depth), True for one
    that could not be read or used.
    """
    spec, index, settings = args
    from make3d.core.training import collect_scene_data
    from make3d.io.datasets import open_dataset

    try:
        sample = open_dataset(spec)[index]
        if sample.depth is None:
            return None, f"{sample.name}: no true depth, skipped", False
        return collect_scene_data(sample, settings), None, False
    except Make3DError as exc:
        return None, f"{spec}[{index}]: {exc}", True
    except MemoryError:
        return None, f"{spec}[{index}]: out of memory; try smaller photos", True
    except Exception as exc:  # noqa: BLE001 - a bug in one sample must not stop the others
        return None, internal_error(f"{spec}[{index}]", exc), True


def _has_stereo(args):
    """Whether a training sample is a metric stereo pair (a right view and disparity)."""
    spec, index, _ = args
    from make3d.io.datasets import has_stereo_pair, open_dataset

    try:
        s = open_dataset(spec)[index]
    except Make3DError:
        return False
    return s.depth is not None and has_stereo_pair(s)


def _stereo_case(args):
    """Eq. 3.2 terms of a training sample that is a metric stereo pair, else None."""
    spec, index, settings, grid_shape = args
    from make3d.io.datasets import open_dataset, stereo_training_case

    try:
        return stereo_training_case(open_dataset(spec)[index], grid_shape, settings)
    except Make3DError:
        return None


def _pointwise_rows(args):
    """(point-wise training data or None, error message or None) of a sample."""
    spec, index, settings = args
    from make3d.core.training import pointwise_training_data
    from make3d.io.datasets import open_dataset

    try:
        sample = open_dataset(spec)[index]
        if sample.depth is None:
            return None, None
        return pointwise_training_data(sample, settings), None
    except Make3DError as exc:
        return None, f"{spec}[{index}]: {exc}"
    except MemoryError:
        return None, f"{spec}[{index}]: out of memory; try smaller photos"
    except Exception as exc:  # noqa: BLE001 - a bug in one sample must not stop the others
        return None, internal_error(f"{spec}[{index}]", exc)


def _penalty(ctx, param, value):
    """Click callback: a penalty >= 0, or 'auto' (chosen by leave-scene-out CV)."""
    from make3d.core.training import parse_penalty

    try:
        return parse_penalty(value)
    except InvalidInputError as exc:
        raise click.BadParameter(str(exc)) from None


def _command_line(seed, datasets, out_path, pointwise, max_images, exclude_scene,
                  max_points=4000, balance=False, overrides=None, penalties=(1e-3, 1e-2),
                  penalty_folds=4, pointwise_ridge=10.0, pointwise_smoothness=1.0):
    """The ``make3d train`` command that reproduces this run (for the model's metadata).

    Only what changes the model is recorded: ``--out`` by its file name, ``--jobs`` not at
    all, so two models trained alike are the same bytes wherever they are written and with
    however many workers (same seed, same output).
    """
    from make3d.core.model import format_setting

    parts = ["make3d"] + (["--seed", str(seed)] if seed else []) + ["train", *datasets,
                                                                     "--out", Path(out_path).name]
    if not pointwise:
        parts.append("--no-pointwise")
    if max_images is not None:
        parts += ["--max-images", str(max_images)]
    for scene in exclude_scene:
        parts += ["--exclude-scene", scene]
    if max_points != 4000:
        parts += ["--max-points", str(max_points)]
    if balance:
        parts.append("--balance")
    for flag, value, default in zip(("--shared-penalty", "--band-penalty"), penalties,
                                    (1e-3, 1e-2)):
        if value != default:
            parts += [flag, f"{value:g}" if isinstance(value, float) else value]
    for flag, value, default in (("--pointwise-ridge", pointwise_ridge, 10.0),
                                 ("--pointwise-smoothness", pointwise_smoothness, 1.0)):
        if pointwise and value != default:
            parts += [flag, f"{value:g}" if isinstance(value, float) else value]
    if ("auto" in penalties or (pointwise and "auto" in (pointwise_ridge, pointwise_smoothness))) \
            and penalty_folds != 4:
        parts += ["--penalty-folds", str(penalty_folds)]
    for key, value in (overrides or {}).items():
        parts += ["--setting", format_setting(key, value)]
    return " ".join(shlex.quote(str(a)) for a in parts)


@click.command(short_help="Train a depth model on photos with true depth.")
@click.argument("datasets", nargs=-1, required=True, metavar="DATASET...")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), required=True,
              help="Model file to write (.npz; a missing folder is created).")
@click.option("--pointwise/--no-pointwise", default=True, show_default=True,
              help="Also train the point-wise Gaussian and Laplacian MRFs.")
@click.option("--max-images", type=click.IntRange(min=1), default=None,
              help="Use at most this many images of each DATASET given (the first ones; a "
                   "folder of several datasets counts as one).")
@click.option("--exclude-scene", multiple=True,
              help="Leave out samples of this scene (repeatable), e.g. for leave-scene-out "
                   "tests: an exact scene name (e.g. middlebury/teddy) or a sample's last name "
                   "part (e.g. 000001).")
@click.option("--max-points", type=click.IntRange(min=100), default=4000, show_default=True,
              help="Training points drawn per image (memory: about 4 kB a point).")
@click.option("--balance", is_flag=True,
              help="Give each DATASET the same total weight, however many of its images "
                   "have depth.")
@click.option("--shared-penalty", default="1e-3", metavar="NUMBER|auto", show_default=True,
              callback=_penalty,
              help="L1 penalty of theta's shared regressor, or 'auto': chosen by "
                   "leave-scene-out cross-validation on the training data "
                   "(make3d.core.training.select_penalties).")
@click.option("--band-penalty", default="1e-2", metavar="NUMBER|auto", show_default=True,
              callback=_penalty,
              help="L1 penalty of theta's row-band offsets, or 'auto' (the shipped "
                   "model's recipe; it picked 1 on ../shared/data).")
@click.option("--pointwise-ridge", default="10", metavar="NUMBER|auto", show_default=True,
              callback=_penalty,
              help="Ridge of the point-wise MRFs' data term (pull of each row band's "
                   "regressor toward the shared one), or 'auto': chosen for each of the "
                   "Gaussian and the Laplacian by leave-scene-out cross-validation "
                   "(make3d.core.training.select_pointwise_regularisation; the shipped "
                   "model's recipe).")
@click.option("--pointwise-smoothness", default="1", metavar="NUMBER|auto", show_default=True,
              callback=_penalty,
              help="Factor on the point-wise MRFs' pairwise weights, or 'auto': chosen by the "
                   "held-out error of the MAP, for each kind together with an 'auto' ridge "
                   "(make3d.core.training.select_pointwise_regularisation; the shipped "
                   "model's recipe).")
@click.option("--penalty-folds", type=click.IntRange(min=2), default=4, show_default=True,
              help="Cross-validation folds (by scene) of an 'auto' penalty, ridge or smoothness.")
@click.option("--setting", "setting_items", multiple=True, metavar="KEY=VALUE",
              help="Change a pipeline setting (repeatable), e.g. sp_k=100; the model keeps it "
                   "and `make3d depth` uses it. Keys: make3d.core.model.DEFAULT_SETTINGS.")
@click.option("--overwrite", is_flag=True, help="Replace an existing model file.")
@jobs_opt
@click.pass_context
def train(ctx, datasets, out_path, pointwise, max_images, exclude_scene, max_points, balance,
          shared_penalty, band_penalty, pointwise_ridge, pointwise_smoothness, penalty_folds,
          setting_items, overwrite, jobs):
    """Train a depth model on each DATASET (e.g. rgbd:DIR, middlebury:DIR, synth:DIR).

    Progress goes to stderr; at the end one JSON line on stdout sums up the
    model (its path, seconds, and the fit summary of its metadata).

    \b
    Example:
      make3d train middlebury:../shared/data/stereo/middlebury2014Q \\
                   rgbd:../shared/data/rgbd --out model.npz
      make3d train ../shared/data --out model.npz --setting sp_k=100 \\
                   --setting work_long=1200 --setting work_short=900
    """
    import os

    from make3d.cli.outputs import check_folder
    from make3d.cli.progress import Progress
    from make3d.core.model import DEFAULT_SETTINGS, parse_settings
    from make3d.core.training import train_depth_model
    from make3d.io.datasets import open_dataset
    from make3d.io.depthmaps import json_line
    from make3d.io.models import save_model

    try:
        overrides = parse_settings(setting_items)
    except Make3DError as exc:  # a usage error: one line, exit status 2
        fail(f"--setting: {exc}")
        sys.exit(2)
    if not str(out_path).lower().endswith(".npz"):
        raise click.UsageError(f"--out {out_path}: a model is an .npz file; give a name "
                               f"ending in .npz")
    if os.path.exists(out_path) and not overwrite:
        raise click.UsageError(f"{out_path} exists; use --overwrite to replace it")
    # before any feature extraction; a missing folder is created only when the model is
    # written, as the other commands do (make3d.cli.outputs), so a failed run leaves none
    problem = check_folder(os.path.dirname(out_path))
    if problem:   # a usage error, as an unwritable --out of the other commands
        fail(f"cannot write {out_path}: {problem}")
        sys.exit(2)
    if not pointwise and overrides.get("pointwise_blend"):
        warn("--setting pointwise_blend does nothing with --no-pointwise: the model has no "
             "point-wise MRF to blend into the plane MRF")
    settings = {**DEFAULT_SETTINGS, **overrides}
    seed = ctx.obj.get("seed", 0) if ctx.obj else 0
    jobs_list, names, skipped, scene_of, failed, matched = [], [], [], {}, set(), set()
    for spec in sorted({d for d in datasets if datasets.count(d) > 1}):
        warn(f"{spec} is given {datasets.count(spec)} times: its photos count that many times")
    for spec in datasets:
        try:
            ds = open_dataset(spec)
        except Make3DError as exc:
            fail(str(exc))
            sys.exit(2 if isinstance(exc, InvalidInputError) else 1)  # a bad spec: usage
        n = len(ds) if max_images is None else min(len(ds), max_images)
        for i, (name, scene) in enumerate(zip(ds.sample_names[:n], ds.scenes[:n])):
            # a scene is excluded by its scene name or by its sample's last name part
            if scene in exclude_scene or name.split("/")[-1] in exclude_scene:
                skipped.append(f"{name}: excluded (scene {scene})")
                matched.update({scene, name.split("/")[-1]} & set(exclude_scene))
            else:
                jobs_list.append((spec, i, settings))
                scene_of[(spec, i)] = f"{spec}:{scene}"
    for scene in exclude_scene:
        if scene not in matched:  # a typo would silently spoil a leave-scene-out test
            warn(f"--exclude-scene {scene} matched no sample (scene names are exact and "
                 f"case-sensitive, e.g. middlebury/teddy; or a sample's last name part)")
    t0 = time.perf_counter()
    rows, kept = [], []
    stack = contextlib.ExitStack()
    mapper = map if jobs == 1 else stack.enter_context(process_pool(jobs)).map
    verbosity = ctx.obj.get("verbosity", 0) if ctx.obj else 0
    bar = Progress(len(jobs_list), "features of photos", enabled=verbosity >= 0)
    with stack:
        for k, (job, (r, msg, bad)) in enumerate(zip(jobs_list, mapper(_rows_of, jobs_list)), 1):
            bar.update(k)
            if bad:
                failed.add(job[:2])
                skipped.append(f"error: {msg}")
            elif r is None:
                skipped.append(msg)
            else:
                rows.append(r)
                names.append(r.name)
                kept.append(job)
    for msg in skipped:   # errors always; skips and progress lines not with -q
        if msg.startswith("error: ") or verbosity >= 0:
            click.echo(f"make3d: {msg}", err=True)
    if not jobs_list and exclude_scene:
        fail("--exclude-scene excluded every sample; nothing is left to train on")
        sys.exit(1)
    n_points = sum(len(r.log_range) if max_points is None else min(len(r.log_range), max_points)
                   for r in rows)
    if verbosity >= 0:
        click.echo(f"fitting on {len(rows)} photo{'s' if len(rows) != 1 else ''}, {n_points} "
                   f"points", err=True)
    n_scenes = len({scene_of[(spec, i)] for spec, i, _ in kept})
    cv = [o for o, v in (("--shared-penalty", shared_penalty), ("--band-penalty", band_penalty),
                         ("--pointwise-ridge", pointwise_ridge if pointwise else None),
                         ("--pointwise-smoothness", pointwise_smoothness if pointwise else None))
          if v == "auto"]
    if cv and 2 <= n_scenes < penalty_folds:
        warn(f"only {n_scenes} scenes: the cross-validation of {', '.join(cv)} uses "
             f"{n_scenes} folds, not --penalty-folds {penalty_folds}")
    meta = {"training_data": {"datasets": list(datasets), "images": names},
            "command": _command_line(seed, datasets, out_path, pointwise, max_images,
                                     exclude_scene, max_points, balance, overrides,
                                     (shared_penalty, band_penalty), penalty_folds,
                                     pointwise_ridge, pointwise_smoothness)}
    weights = None
    if balance:  # each dataset the same total weight, in units of images
        # counted over the photos that have true depth: a dataset whose samples all lack it
        # takes no share
        has = [len(r.log_range) > 0 for r in rows]
        counts = collections.Counter(job[0] for job, h in zip(kept, has) if h)
        n_has = sum(has)
        weights = [n_has / (len(counts) * counts[spec]) if h else 0.0
                   for (spec, _, _), h in zip(kept, has)]
        meta["balance"] = {spec: round(n_has / (len(counts) * n), 6)
                           for spec, n in counts.items()}
    try:
        model = train_depth_model(rows, settings=settings, rng=seed, meta=meta,
                                  max_points=max_points, image_weights=weights,
                                  shared_penalty=shared_penalty, band_penalty=band_penalty,
                                  groups=[scene_of[(spec, i)] for spec, i, _ in kept],
                                  penalty_folds=penalty_folds)
    except Make3DError as exc:
        fail(str(exc))
        sys.exit(1)
    if pointwise:
        from make3d.core.pointwise import fit_pointwise
        from make3d.core.stereo import STEREO_WEIGHT_MAX_PAIRS, fit_stereo_weight, spread_subset

        # the same photos as the plane model: not the excluded or skipped ones
        with contextlib.ExitStack() as stack:
            mapper = map if jobs == 1 else stack.enter_context(process_pool(jobs)).map
            pw = []
            for (p, msg), (spec, i, _) in zip(mapper(_pointwise_rows, kept), kept):
                if msg is not None:
                    failed.add((spec, i))
                    fail(msg)
                elif p is not None:
                    pw.append((p, scene_of[(spec, i)]))
        feats = [p[0] for p, _ in pw]
        logd = [p[1] for p, _ in pw]
        try:
            ridge, smooth = pointwise_ridge, pointwise_smoothness
            if "auto" in (ridge, smooth):
                from make3d.core.training import select_pointwise_regularisation

                with click.progressbar(length=1, label="point-wise ridge/smoothness (CV)",
                                       file=sys.stderr) as bar:
                    def progress(done, total):
                        bar.length = total
                        bar.update(1)

                    sel = select_pointwise_regularisation(
                        feats, logd, [g for _, g in pw], ridge=ridge, smoothness=smooth,
                        n_folds=penalty_folds, rng=seed, callback=progress)
                ridge, smooth = sel.ridge, sel.smoothness
                model.meta["pointwise_selection"] = {
                    "method": {k: f"{sel.n_folds}-fold leave-scene-out CV, {how} (mean |log10| "
                                  "error on held-out patches; "
                                  "make3d.core.training.select_pointwise_regularisation)"
                               for k, how in sel.methods.items()},
                    "ridge_scores": {k: {f"{r:g}": round(v, 5) for r, v in sc.items()}
                                     for k, sc in sel.ridge_scores.items()},
                    "map_scores": {k: {f"{r:g}": {f"{m:g}": round(v, 5) for m, v in row.items()}
                                       for r, row in sc.items()}
                                   for k, sc in sel.map_scores.items()}}
            pm = fit_pointwise(feats, logd, rng=seed, ridge=ridge, smoothness=smooth)
        except Make3DError as exc:
            fail(str(exc))
            sys.exit(1)
        model.meta["pointwise_ridge"] = {k: float(ridge[k] if isinstance(ridge, dict) else ridge)
                                         for k in pm.kinds}
        model.meta["pointwise_smoothness"] = {k: getattr(pm, f"smoothness_{k}") for k in pm.kinds}
        # the stereo term's weight in the fused model (Eq. 3.2), on the training pairs
        with contextlib.ExitStack() as stack:
            mapper = map if jobs == 1 else stack.enter_context(process_pool(jobs)).map
            pairs = [j for j, has in zip(kept, mapper(_has_stereo, kept)) if has]
            pairs = [pairs[i] for i in spread_subset(len(pairs), STEREO_WEIGHT_MAX_PAIRS)]
            cases = [c for c in mapper(_stereo_case, [(*j, pm.grid_shape) for j in pairs])
                     if c is not None]
        if cases:
            pm.stereo_weight, errors = fit_stereo_weight(cases, pm)
            model.meta["stereo_weight"] = {
                "factor": pm.stereo_weight, "pairs": len(cases),
                "method": "fit_stereo_weight: the factor on the stereo term of Eq. 3.2 with "
                          "the least mean |log10| error of the fused MAP on the training pairs",
                "log10_by_factor": {str(g): round(e, 5) for g, e in errors.items()}}
            if verbosity >= 0:
                click.echo(f"stereo weight {pm.stereo_weight:g} learned on {len(cases)} "
                           f"stereo pairs", err=True)
        model.pointwise = pm.to_arrays()
    try:
        os.makedirs(os.path.dirname(out_path) or ".", exist_ok=True)
    except OSError as exc:
        fail(f"cannot write {out_path}: {exc.strerror or exc}")
        sys.exit(1)
    try:
        save_model(out_path, model)
    except Make3DError as exc:
        fail(str(exc))
        sys.exit(1)
    click.echo(json_line({"model": out_path, "seconds": round(time.perf_counter() - t0, 1),
                          **model.meta["fit"]}))
    if failed:  # the model is written, but some of the data could not be used: as eval, 1
        fail(f"{len(failed)} of {len(jobs_list)} samples unreadable (see above); {out_path} "
             f"was trained on the readable ones")
        sys.exit(1)
