"""``make3d mesh``: textured 3D models from photos or from ``make3d depth`` plane files."""

import os
import sys
import time
from pathlib import Path

import click
from click.core import ParameterSource

from make3d.cli.options import (FEW_SUPERPIXELS, expand_inputs, fail, finite_float, focal_opts,
                                internal_error, json_opt, load_model_or_exit, model_opt, not_nan,
                                overwrite_opt, solver_opt, stage_times, warn)
from make3d.cli.outputs import (Staging, WrittenMeanwhile, check_folder, existing,
                                find_collisions, refuse_replacing, remove_stale, skip_reason)
from make3d.core.mesh import (EDGE_GAP_SCALE, FLAT_GAP_SCALE, OCCLUSION_GAP, OCCLUSION_Y,
                              OCCLUSION_Y_GAP)
from make3d.errors import FormatError, InvalidInputError, Make3DError

FORMATS = ("glb", "gltf", "obj", "ply", "wrl")
_CHOOSE_ANOTHER = "; choose another --out or --format"


def is_planes_file(src):
    """True for ``NAME.planes.npz`` (any ``.npz``): the input is a plane file, not a photo."""
    return str(src).lower().endswith(".npz")


def output_path(src, fmt, *, out_file=None, out_dir=None):
    """Where the model of input ``src`` goes: ``out_file``, else ``NAME.fmt`` in ``out_dir``
    or beside the input."""
    from make3d.io.meshes import planes_stem

    if out_file is not None:
        return Path(out_file)
    src = Path(src)
    stem = planes_stem(src) if is_planes_file(src) else src.stem
    folder = Path(out_dir) if out_dir else src.parent
    return folder / f"{stem}.{fmt}"


def frame_paths(flythrough, stem, frames):
    """The fly-through frames ``STEM_0000.png`` ... of a model named ``STEM``."""
    return [Path(flythrough) / f"{stem}_{i:04d}.png" for i in range(frames)]


def old_frames(flythrough, stem):
    """Fly-through frames of ``stem`` already in the folder ``flythrough``, of any count."""
    import glob

    folder = Path(flythrough)
    if not folder.is_dir():
        return []
    return sorted(folder.glob(f"{glob.escape(stem)}_{'[0-9]' * 4}.png"))


def output_family(out, *, preview=None, flythrough=None, frames=24):
    """Every file make3d names for the model ``out``: the model with all of its companions
    (whether or not this run writes them: a point cloud has none), the preview, the frames."""
    from make3d.io.meshes import output_files

    files = output_files(out)
    if preview is not None:
        files.append(Path(preview))
    if flythrough is not None:
        files += frame_paths(flythrough, Path(out).stem, frames)
    return files


def load_input(src, *, model=None, solver="fast", focal_px=None, fov_deg=None, photo=None):
    """Planes and texture of one input: a plane file (no recompute) or a photo (runs depth).

    Returns
    -------
    dict
        ``labels``, ``alpha``, ``intrinsics`` (of the label grid), ``camera``
        (the photo's intrinsics, in its pixels: what the model file describes),
        ``texture`` (the photo), ``texture_source``, ``sky_mask`` (or None), ``edges``
        and ``y`` (the plane MRF's neighbour pairs and their y_ij, or None),
        ``occluded_pairs`` (or None; from an ``occluded`` flag per edge in
        older plane files), ``min_depth``, ``max_depth``.
    """
    import numpy as np

    from make3d.core.camera import scale_intrinsics
    from make3d.core.model import DEFAULT_SETTINGS

    if is_planes_file(src):
        from make3d.io.depthmaps import read_planes
        from make3d.io.meshes import texture_for_planes

        pl = read_planes(src)
        texture, source = texture_for_planes(src, pl, photo)
        occluded = edges = y = None
        if "edges" in pl.extra and "y" in pl.extra:
            edges, y = np.asarray(pl.extra["edges"]), np.asarray(pl.extra["y"])
            if edges.ndim != 2 or edges.shape[1:] != (2,) or y.shape != (len(edges),):
                raise InvalidInputError(f"{src}: its MRF edges {edges.shape} and y {y.shape} "
                                        f"do not match (want (M, 2) and (M,)); re-create the "
                                        f"file with make3d depth")
        if "edges" in pl.extra and "occluded" in pl.extra:
            e, o = np.asarray(pl.extra["edges"]), np.asarray(pl.extra["occluded"], bool)
            if e.ndim == 2 and e.shape[1] == 2 and o.shape == (len(e),):
                occluded = e[o]
        sky = pl.extra.get("sky_mask")
        if sky is not None and (sky.shape != pl.labels.shape or sky.dtype != bool):
            raise InvalidInputError(f"{src}: its sky_mask is {sky.dtype} {sky.shape}, not a "
                                    f"bool mask of the labels' shape {pl.labels.shape}; "
                                    f"re-create the file")
        # the planes' camera is the working copy's; the photo's has the same field of view
        H, W = (int(v) for v in pl.image_shape[:2])
        return {"labels": pl.labels, "alpha": pl.alpha, "intrinsics": pl.intrinsics,
                "camera": scale_intrinsics(pl.intrinsics, W, H), "texture": texture,
                "texture_source": source, "sky_mask": sky,
                "edges": edges, "y": y, "occluded_pairs": occluded,
                "min_depth": float(pl.meta.get("min_depth", DEFAULT_SETTINGS["min_depth"])),
                "max_depth": float(pl.meta.get("max_depth", DEFAULT_SETTINGS["max_depth"]))}
    from make3d.core.depth import estimate_depth
    from make3d.io.images import read_image

    if os.path.isdir(src):
        raise FormatError(f"{src} is a folder; give a photo (JPEG, PNG, TIFF or WebP) or a "
                          f"NAME.planes.npz of make3d depth (e.g. {Path(src) / '*.planes.npz'})")
    name = Path(src).name.lower()
    for suffix, what in ((".depth.png", "depth map"), (".preview.png", "depth preview")):
        if name.endswith(suffix):   # e.g. `make3d mesh d/*` over make3d depth's outputs
            planes = Path(src).with_name(Path(src).name[:-len(suffix)] + ".planes.npz")
            raise FormatError(f"{src} is the {what} make3d depth writes, not a photo; mesh "
                              f"{planes} (no recompute) or the photo itself")
    ph = read_image(src, focal_px=focal_px, fov_deg=fov_deg)
    res = estimate_depth(ph.image, ph.intrinsics, model, solver=solver)
    s = model.settings
    return {"labels": res.labels, "alpha": res.alpha, "intrinsics": res.work_intrinsics,
            "camera": ph.intrinsics, "texture": ph.image, "texture_source": str(src),
            "sky_mask": None,
            "edges": res.edges, "y": res.y, "occluded_pairs": None,
            "min_depth": float(s["min_depth"]), "max_depth": float(s["max_depth"])}


def _no_depth(src, max_depth):
    return InvalidInputError(f"{src} has no valid depth: every superpixel is sky, behind the "
                             f"camera or beyond {max_depth:g} m, so there is nothing to mesh")


def run_one(src, *, out, preview=None, flythrough=None, frames=24, point_cloud=False,
            sky="backdrop", max_faces=None, grid_step=None, occlusion_gap=None,
            occlusion_y=None, texture_size=4096, photo=None, overwrite=False, model=None,
            solver="fast", focal_px=None, fov_deg=None, image_edges=True):
    """Model of one input, written to ``out`` (plus preview / fly-through); a summary dict.

    Without ``overwrite`` nothing is done if any of its files (:func:`output_family`) exists
    (a ``"skipped"`` summary naming them), nor if one appears while the model is made
    (another run's: skipped too, none of this run's files is kept); with it, those this run
    does not write are removed once the new files are in place. The new files appear
    together, once all are complete (:class:`make3d.cli.outputs.Staging`). With
    ``point_cloud``, ``max_faces`` caps the points and ``grid_step`` is their spacing, and
    the preview and fly-through show those points. The file's camera is the photo's (size
    and focal length in its pixels), not the working copy's. With
    ``image_edges`` the texture's edges set the occlusion gap per node
    (:func:`make3d.core.mesh.mesh_from_planes`, ``image``).
    """
    import numpy as np

    from make3d.core.mesh import build_mesh, point_cloud_from_planes
    from make3d.io.images import write_image
    from make3d.io.meshes import output_files, write_mesh, write_point_cloud

    t0 = time.perf_counter()
    out = Path(out)
    groups = {"model": output_files(out, point_cloud=point_cloud)}
    if preview is not None:
        groups["preview"] = [Path(preview)]
    if flythrough is not None:
        groups["flythrough"] = frame_paths(flythrough, out.stem, frames)
    family = output_family(out, preview=preview, flythrough=flythrough, frames=frames)
    if flythrough is not None:  # and the frames of a longer fly-through made before
        named = set(family)
        family += [f for f in old_frames(flythrough, out.stem) if f not in named]
    refuse_replacing(family, src, f"the input, {src}", _CHOOSE_ANOTHER)
    writes = {}   # two of this run's files with one name: the later would replace the earlier
    for group, files in groups.items():
        for f in files:
            first = writes.setdefault(os.path.realpath(f), (group, f))
            if first[0] != group:
                what = {"model": "the model", "preview": "the preview",
                        "flythrough": "a fly-through frame"}
                raise InvalidInputError(f"{f} is named both as {what[first[0]]} and as "
                                        f"{what[group]}; give --preview or --flythrough "
                                        f"another name")
    found = existing(family)  # any of them: outputs of two runs must not mix
    if found and not overwrite:
        return {"input": str(src), "skipped": True, "reason": skip_reason(found),
                "existing": [str(f) for f in found]}

    data = load_input(src, model=model, solver=solver, focal_px=focal_px, fov_deg=fov_deg,
                      photo=photo)
    t_load = time.perf_counter() - t0
    timings = {"read" if is_planes_file(src) else "depth": t_load}
    if data["texture_source"] != str(src):   # a plane file's photo, e.g. --photo
        photo_file = data["texture_source"]
        refuse_replacing(family, photo_file, f"the photo that textures it, {photo_file}",
                         _CHOOSE_ANOTHER)
    kw = dict(sky=sky, sky_mask=data["sky_mask"], min_depth=data["min_depth"],
              max_depth=data["max_depth"])
    planes = (data["labels"], data["alpha"], data["intrinsics"])
    summary = {"input": str(src), "texture": data["texture_source"],
               "superpixels": int(data["alpha"].shape[0])}
    mesh = cloud = None
    t = time.perf_counter()
    if point_cloud:
        cap = {} if max_faces is None else {"max_points": max_faces}
        cloud = point_cloud_from_planes(*planes, data["texture"], step=grid_step, **cap, **kw)
        if not (~cloud.backdrop).any():
            every = point_cloud_from_planes(*planes, data["texture"], step=1, **kw)
            if (~every.backdrop).any():   # the scene is there, between the sampled pixels
                raise InvalidInputError(
                    f"{src}: no point sampled every {cloud.step} px falls on the scene "
                    f"(they are sky or beyond range); give a smaller --grid-step or a "
                    f"larger --max-faces")
            raise _no_depth(src, data["max_depth"])
        summary["points"] = cloud.n_points
    else:
        mesh = build_mesh(*planes, max_faces=max_faces, step=grid_step,
                          occlusion_gap=OCCLUSION_GAP if occlusion_gap is None
                          else occlusion_gap,
                          edges=data["edges"], y=data["y"],
                          occlusion_y=OCCLUSION_Y if occlusion_y is None else occlusion_y,
                          occluded_pairs=data["occluded_pairs"],
                          image=data["texture"] if image_edges else None, **kw)
        if not (~mesh.backdrop).any():
            raise _no_depth(src, data["max_depth"])
        summary.update(vertices=mesh.n_vertices, faces=mesh.n_faces,
                       backdrop_faces=int(mesh.backdrop.sum()),
                       grid_step=mesh.step or None,       # null: simplified (--max-faces)
                       open_nodes=mesh.stats.get("open_nodes"),
                       y_open_nodes=mesh.stats.get("y_open_nodes"),
                       edge_open_nodes=mesh.stats.get("edge_open_nodes"),
                       flat_joined_nodes=mesh.stats.get("flat_joined_nodes"),
                       simplify=mesh.stats.get("simplify"))
    timings["build"] = time.perf_counter() - t
    try:
        # model, preview and frames appear together, or none of them
        with Staging(overwrite=overwrite, family=family) as stage:
            t = time.perf_counter()
            if point_cloud:
                write_point_cloud(stage.path(out), cloud, camera=data["camera"])
            else:
                write_mesh(stage.path(out), mesh, data["texture"], texture_size=texture_size,
                           camera=data["camera"])
            timings["write"] = time.perf_counter() - t
            t = time.perf_counter()
            model = cloud if point_cloud else mesh   # the views show what was written
            if preview is not None:
                from make3d.sim.meshview import render_preview

                write_image(stage.path(preview), render_preview(model, data["texture"]))
            if flythrough is not None:
                from make3d.sim.meshview import render_flythrough

                for path, rgb in zip(groups["flythrough"],
                                     render_flythrough(model, data["texture"], frames)):
                    write_image(stage.path(path), rgb)
            if preview is not None or flythrough is not None:
                timings["render"] = time.perf_counter() - t
    except WrittenMeanwhile as exc:  # another run, started alongside, was first
        return {"input": str(src), "skipped": True, "reason": exc.reason,
                "existing": [str(exc.path)]}
    written = groups
    if overwrite:  # e.g. the .mtl and texture of an earlier mesh, now a point cloud
        produced = {f for files in groups.values() for f in files}
        remove_stale(f for f in family if f not in produced)
    outputs = {g: [str(f) for f in files] for g, files in written.items()}
    size = sum(os.path.getsize(f) for f in written.get("model", []))
    summary.update(outputs=outputs, format=out.suffix.lower().lstrip("."),
                   point_cloud=bool(point_cloud), bytes=int(size),
                   load_seconds=round(t_load, 3),
                   timings={k: round(v, 4) for k, v in timings.items()},
                   seconds=round(time.perf_counter() - t0, 3))
    if mesh is not None and "model" in written and not point_cloud:
        summary["depth_m"] = [round(float(np.min(mesh.vertices[:, 2])), 3),
                              round(float(np.max(mesh.vertices[:, 2])), 3)]
    return summary


def _usage(message):
    """A usage error: one line on stderr, exit status 2."""
    fail(message)
    sys.exit(2)


def _check_folder(path, what):
    """Exit 2 (a usage error, as ``make3d depth --out``) with one line if files cannot be
    written in ``path`` (nothing is created)."""
    problem = check_folder(path)
    if problem:
        _usage(f"{problem}; choose another {what} folder")


def _resolve_outputs(paths, out, preview, photo, flythrough, fmt=None):
    """Check --out, --preview, --photo against the inputs, and that their folders are usable.

    ``fmt`` is ``--format`` if given on the command line (else None): a file
    ``--out`` must then have its extension. The folders are not created here
    but when the first output is written.

    Returns ``(out_file, out_dir, preview_dir)``; usage errors exit 2 with one line.
    """
    from make3d.io.meshes import MESH_FORMATS

    out_file = out_dir = preview_dir = None
    if out is not None:
        as_folder = str(out).endswith(("/", os.sep))   # "models.v1/" is a folder
        suffix = "" if as_folder else Path(out).suffix.lower()
        if suffix in MESH_FORMATS and not Path(out).is_dir():
            out_file = Path(out)
            if len(paths) > 1:
                _usage(f"--out {out} names one file but there are {len(paths)} inputs; "
                       f"give a folder")
            if fmt is not None and MESH_FORMATS[suffix] != fmt:
                _usage(f"--out {out} names a {suffix} file but --format is {fmt}; "
                       f"give --out a .{fmt} name, or leave --format out")
        elif as_folder or Path(out).is_dir() or not suffix:
            out_dir = Path(out)
        else:
            _usage(f"unknown mesh format {Path(out).suffix!r} in --out {out}; use one of "
                   f"{', '.join(MESH_FORMATS)} (or a folder)")
    if preview is not None:
        p = Path(preview)
        slash = str(preview).endswith(("/", os.sep))
        if len(paths) > 1 or p.is_dir() or not p.suffix or slash:
            if p.suffix and not slash and not p.is_dir():
                _usage(f"--preview {preview}: with several inputs give a folder")
            preview_dir = p
        elif p.suffix.lower() != ".png":
            _usage(f"--preview {preview}: the preview is a PNG; give a .png file name")
    if photo is not None and len(paths) > 1 and not Path(photo).is_dir():
        _usage("--photo names one file but there are several inputs; give a folder")
    for folder, what in ((out_dir, "output"), (out_file.parent if out_file else None, "output"),
                         (preview_dir, "preview"),
                         (Path(preview).parent if preview and not preview_dir else None,
                          "preview"),
                         (Path(flythrough) if flythrough else None, "fly-through")):
        if folder is not None and str(folder):
            _check_folder(folder, what)
    return out_file, out_dir, preview_dir


@click.command(short_help="Textured 3D models (glb, gltf, obj, ply, wrl) from photos.")
@click.argument("inputs", nargs=-1, required=True, metavar="PHOTO|PLANES... | -")
@click.option("--out", "out", type=click.Path(), default=None,
              help="Output file (.glb .gltf .obj .ply .wrl; one input) or folder "
                   "(created if missing; default: beside each input).")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default="glb", show_default=True,
              help="Format when the output is named after the input (with --out FILE, "
                   "FILE's extension gives it; the two must agree).")
@click.option("--photo", type=click.Path(exists=True), default=None,
              help="Photo (or folder of photos NAME.jpg) to texture plane files with "
                   "(default: the photo the plane file names, else NAME.jpg beside it, "
                   "else its depth preview).")
@click.option("--sky", type=click.Choice(["drop", "backdrop"]), default="backdrop",
              show_default=True,
              help="Regions with no plane or beyond range (past the model's 80 m, or behind "
                   "the camera; a plane file's sky_mask): leave out, or put on a far "
                   "backdrop. The shipped model, trained indoors, has no sky detector: it "
                   "puts sky on near planes like any other region.")
@click.option("--max-faces", type=click.IntRange(min=2), default=None,
              help="At most this many triangles, at least 2 (quadric decimation if "
                   "fast-simplification is installed and it neither folds the model over nor "
                   "uncovers the photo's borders, "
                   "else a coarser grid: 2 faces are one textured quad; a budget whose grid "
                   "sees only sky is refused, naming the one needed); with --point-cloud, "
                   "points.")
@click.option("--grid-step", type=click.IntRange(min=1), default=None,
              help="Vertex spacing in working-copy pixels (default: adapted to the size).")
@click.option("--occlusion-gap", type=click.FloatRange(min=0.0), default=OCCLUSION_GAP,
              show_default=True, callback=not_nan,
              help="Relative depth gap above which neighbours are left apart as an occlusion.")
@click.option("--occlusion-y", type=click.FloatRange(0.0, 1.0), default=OCCLUSION_Y,
              show_default=True, callback=finite_float,
              help=f"Also leave apart neighbours whose MRF y (P(no occlusion)) is below "
                   f"this and whose gap is over {OCCLUSION_Y_GAP:g}; 0 turns this test off.")
@click.option("--image-edges/--no-image-edges", default=True, show_default=True,
              help=f"Let the photo's edges set the gap per boundary point: "
                   f"{EDGE_GAP_SCALE:g} x --occlusion-gap on a strong edge, "
                   f"{FLAT_GAP_SCALE:g} x where the photo has none.")
@click.option("--point-cloud", is_flag=True, help="Write a coloured point cloud instead.")
@click.option("--texture-size", type=click.IntRange(min=16), default=4096, show_default=True,
              help="Longest side of the texture, pixels.")
@click.option("--preview", type=click.Path(), default=None,
              help="Render the model from a new viewpoint (15 degrees aside, a step forward) "
                   "to this PNG (a folder for several inputs: NAME.view.png).")
@click.option("--flythrough", type=click.Path(file_okay=False), default=None,
              help="Render a looping fly-through into this folder (NAME_0000.png, ...).")
@click.option("--frames", type=click.IntRange(min=1, max=10000), default=24,
              show_default=True, help="Frames of the fly-through.")
@model_opt
@solver_opt
@focal_opts
@overwrite_opt
@json_opt
@click.pass_context
def mesh(ctx, inputs, out, fmt, photo, sky, max_faces, grid_step, occlusion_gap, occlusion_y,
         image_edges, point_cloud, texture_size, preview, flythrough, frames, model_path, solver,
         focal_px, fov_deg, overwrite, as_json):
    """Build a textured 3D model of each PHOTO, or of each PLANES file from `make3d depth`.

    Plane files (NAME.planes.npz) are meshed without recomputing depth; their
    texture is the photo (--photo, else the photo the plane file names, else
    NAME.jpg beside it, else the photo half of NAME.preview.png). Models are
    in metres, +Y up, with the photo's camera at the origin looking down -Z
    (a camera node in glTF, a Viewpoint in VRML: the photo's size and focal
    length, in its pixels). .obj and .wrl keep their texture beside them as
    NAME_obj_texture.jpg and NAME_wrl_texture.jpg. --max-faces is at least 2
    (a crude but valid textured model). With --point-cloud, --preview and
    --flythrough render the points. `-` reads input paths from stdin.

    \b
    Examples:
      make3d mesh photo.jpg --out scene.glb --preview view.png
      make3d depth *.jpg --out d/ && make3d mesh d/*.planes.npz --out models/
      make3d mesh d/photo.planes.npz --format wrl --flythrough fly/ --frames 36
    """
    from make3d.io.depthmaps import json_line

    paths = expand_inputs(inputs)
    if not paths:
        _usage("no inputs given")
    if max_faces is not None and grid_step is not None:
        _usage("give --max-faces or --grid-step, not both")
    fmt_given = ctx.get_parameter_source("fmt") not in (None, ParameterSource.DEFAULT)
    out_file, out_dir, preview_dir = _resolve_outputs(paths, out, preview, photo, flythrough,
                                                      fmt if fmt_given else None)
    planes = [is_planes_file(p) for p in paths]
    solver_given = ctx.get_parameter_source("solver") not in (None, ParameterSource.DEFAULT)
    given = [f for f, v in (("--focal-px", focal_px), ("--fov-deg", fov_deg),
                            ("--model", model_path), ("--solver", solver if solver_given
                                                      else None))
             if v is not None]
    if given and any(planes):   # a plane file carries its own camera and planes
        warn(f"{', '.join(given)} {'applies' if len(given) == 1 else 'apply'} to photos only; "
             f"plane files keep the camera and planes make3d depth gave them")
    if photo is not None and not all(planes):
        warn("--photo textures plane files only; a photo is its own texture")
    if preview is not None or flythrough is not None:
        # before any model is built: without pybullet every input would fail at the end
        from make3d.errors import DependencyNotInstalled
        from make3d.sim.camera import import_pybullet

        try:
            import_pybullet()
        except DependencyNotInstalled as exc:
            fail(f"--preview and --flythrough render with pybullet: {exc}")
            sys.exit(1)
    model = None
    if not all(planes):
        model = load_model_or_exit(model_path)
    verbosity = ctx.obj.get("verbosity", 0) if ctx.obj else 0

    def targets(src):
        target = output_path(src, fmt, out_file=out_file, out_dir=out_dir)
        view = (preview_dir / f"{target.stem}.view.png") if preview_dir else preview
        return target, view

    # a/x.planes.npz and b/x.planes.npz into one folder (or previews, fly-throughs) would clash
    clashes = find_collisions(paths, lambda src: output_family(
        targets(src)[0], preview=targets(src)[1], flythrough=flythrough, frames=frames))
    failed = 0
    for k, src in enumerate(paths, 1):
        prefix = f"[{k}/{len(paths)}] " if len(paths) > 1 else ""
        target, view = targets(src)
        try:
            if k - 1 in clashes:
                r = {"input": str(src), **clashes[k - 1]}
            else:
                r = run_one(src, out=target, preview=view, flythrough=flythrough, frames=frames,
                            point_cloud=point_cloud, sky=sky, max_faces=max_faces,
                            grid_step=grid_step, occlusion_gap=occlusion_gap,
                            occlusion_y=occlusion_y, texture_size=texture_size, photo=photo,
                            overwrite=overwrite, model=model, solver=solver,
                            focal_px=focal_px, fov_deg=fov_deg, image_edges=image_edges)
        except Make3DError as exc:
            msg = str(exc)
            r = {"input": str(src), "error": msg if str(src) in msg else f"{src}: {msg}"}
        except MemoryError:
            r = {"input": str(src),
                 "error": f"{src}: out of memory; try --max-faces or a smaller photo"}
        except Exception as exc:  # noqa: BLE001 - a bug must not stop the batch's other photos
            r = {"input": str(src), "error": internal_error(src, exc)}
        if "error" in r:
            failed += 1
            fail(f"{prefix}{r['error']}")          # [k/N] as the other lines of a batch
        elif r.get("skipped"):
            if verbosity >= 0:
                click.echo(f"{prefix}{src}: skipped, {r['reason']}", err=True)
        elif verbosity >= 0:
            what = (f"{r['points']} points" if "points" in r
                    else f"{r.get('faces', 0)} faces, {r.get('vertices', 0)} vertices")
            where = ", ".join(f for fs in r["outputs"].values() for f in fs[:1])
            click.echo(f"{prefix}{src}: {what} -> {where} ({r['bytes'] / 1e6:.1f} MB), "
                       f"{r['seconds']:.2f} s", err=True)
            if verbosity >= 1:
                click.echo(f"{prefix}{src}: {stage_times(r['timings'])}", err=True)
            if r["superpixels"] < FEW_SUPERPIXELS:   # as make3d depth says of such a photo
                warn(f"{src}: only {r['superpixels']} superpixel"
                     f"{'s' if r['superpixels'] != 1 else ''} (a featureless or tiny photo): "
                     f"its depth is little more than a guess")
        if as_json:
            click.echo(json_line(r))
            sys.stdout.flush()
    if failed:
        sys.exit(1)
