"""Render datasets of simulated photos with exact ground truth (``make3d synth``).

Sample ``i`` of a run with seed ``S`` is the world reset with
:func:`sample_seed` ``(S, i)``: it depends on nothing else, so a run split
over processes (``jobs``), resumed after an interruption (``resume``) or
made one sample at a time gives byte-identical files.  The folder format is
that of :mod:`make3d.io.datasets` (``synth:DIR``).
"""

from dataclasses import dataclass
import json
import logging
import os
from pathlib import Path
import re
import shutil
import tempfile
import time

import numpy as np

import make3d
from make3d.errors import FormatError, InvalidInputError
from make3d.io.datasets import (SYNTH_FORMAT, SYNTH_VERSION, complete_synth_samples,
                                 write_synth_index, write_synth_sample)
from make3d.sim import MAX_COUNT, WORLDS, make_world
from make3d.sim.world import DETAIL_LEVELS, MAX_PIXELS

log = logging.getLogger(__name__)

__all__ = ["SynthOptions", "sample_seed", "render_sample", "write_sample", "generate",
           "MAX_COUNT"]



@dataclass(frozen=True)
class SynthOptions:
    """What to render for every sample of a run.

    Attributes
    ----------
    world : str
        A key of :data:`make3d.sim.WORLDS`.
    width, height : int
        Image size in pixels.
    detail : int
        Level of graphical detail, 1..8.
    stereo_baseline_m : float or None
        Also render the right image of a rectified pair this far to the right.
    views : int
        Also render this many views around the scene (0: none).
    """

    world: str = "outdoor"
    width: int = 320
    height: int = 240
    detail: int = 8
    stereo_baseline_m: float = None
    views: int = 0

    def __post_init__(self):
        if self.world not in WORLDS:
            raise InvalidInputError(f"unknown world {self.world!r}; choose one of "
                                    f"{', '.join(sorted(WORLDS))}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 8:
                raise InvalidInputError(f"{name} must be an integer >= 8 pixels, got {v!r}")
        if self.width * self.height > MAX_PIXELS:
            raise InvalidInputError(
                f"size {self.width}x{self.height} is too large for memory (at most "
                f"{MAX_PIXELS} pixels, e.g. 4096x4096)")
        if self.detail not in DETAIL_LEVELS:
            raise InvalidInputError(f"detail must be 1..8, got {self.detail!r}")
        b = self.stereo_baseline_m
        if b is not None and not (np.isfinite(b) and 0 < b <= 10):
            raise InvalidInputError(f"stereo baseline must be in (0, 10] metres, got {b!r}")
        if not isinstance(self.views, (int, np.integer)) or not 0 <= self.views <= 99:
            raise InvalidInputError(f"views must be an integer 0..99, got {self.views!r}")

    def to_json(self):
        """The options as a JSON-ready dict.

        Returns
        -------
        dict
            ``world``, ``width``, ``height``, ``detail``,
            ``stereo_baseline_m`` (metres or None) and ``views``.
        """
        return {"world": self.world, "width": int(self.width), "height": int(self.height),
                "detail": int(self.detail), "stereo_baseline_m": self.stereo_baseline_m,
                "views": int(self.views)}


def sample_seed(seed, index):
    """The world seed of sample ``index`` of a run seeded with ``seed``.

    Parameters
    ----------
    seed : int
        The run's seed (``make3d synth --seed``), >= 0.
    index : int
        Sample number, >= 0.

    Returns
    -------
    int
        A 64-bit seed from ``numpy.random.SeedSequence(seed,
        spawn_key=(index,))``: it depends only on ``(seed, index)``.

    Examples
    --------
    >>> sample_seed(0, 1) == sample_seed(0, 1) != sample_seed(0, 2)
    True
    """
    state = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(index),)).generate_state(2)
    return int(state[0]) << 32 | int(state[1])


def render_sample(world, seed, options):
    """Reset ``world`` with ``seed`` and render what ``options`` ask for.

    Parameters
    ----------
    world : make3d.sim.world.SimWorld
    seed : int
    options : SynthOptions

    Returns
    -------
    main : View
    extras : dict
        Views by file key: ``"right"`` and ``"view01"`` ...
    info : dict
        From ``world.reset``.
    """
    main, info = world.reset(seed=seed)
    extras = {}
    if options.stereo_baseline_m:
        extras["right"] = world.render(world.stereo_pose(options.stereo_baseline_m))
    if options.views:
        for k, v in enumerate(world.render_views(options.views, main.depth), 1):
            extras[f"view{k:02d}"] = v
    return main, extras, info


def _depth_mm(depth):
    mm = np.rint(np.nan_to_num(depth, nan=0.0) * 1000.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def _seg_u16(seg):
    return np.clip(seg.astype(np.int64) + 1, 0, 65535).astype(np.uint16)


def write_sample(folder, index, main, extras, info, options, seed):
    """Write one rendered sample into a synth folder (JSON last).

    Besides the image, depth and JSON it writes ``NNNNNN.depth.png``
    (millimetres, uint16, 0 unknown), ``NNNNNN.seg.png`` (body id + 1,
    uint16) and, when present, the right view and extra views.

    Parameters
    ----------
    folder : str or Path
        Existing folder.
    index : int
        Sample number, 0 .. 999999 (file names ``NNNNNN.*``).
    main, extras, info
        As :func:`render_sample` returns them.
    options : SynthOptions
        Gives the world, detail and stereo baseline recorded in the JSON.
    seed : int
        The world seed (:func:`sample_seed`), stored as a string.

    Returns
    -------
    dict
        ``index``, ``json`` (the JSON file's path, str), ``median_depth_m``
        (metres, None if nothing was hit) and ``sky_fraction`` (of pixels
        that hit nothing).

    Raises
    ------
    InvalidInputError, FormatError
        As :func:`make3d.io.datasets.write_synth_sample`.
    """
    files = {"depth.png": _depth_mm(main.depth), "seg.png": _seg_u16(main.seg)}
    meta = {"scene": f"{options.world}/{index:06d}", "world_from_camera": main.world_from_camera,
            "labels": main.labels, "world": options.world, "detail": options.detail,
            "seed": str(seed), "n_bodies": info.get("n_bodies")}
    if "right" in extras:
        r = extras["right"]
        files["right.png"], files["right.depth.npy"] = r.rgb, r.depth
        files["right.seg.png"] = _seg_u16(r.seg)
        meta["stereo"] = {"baseline_m": float(options.stereo_baseline_m),
                          "world_from_right": r.world_from_camera,
                          "right": f"{index:06d}.right.png",
                          "disparity": "fx * baseline_m / z (pixels)"}
    views = []
    for key in sorted(k for k in extras if k.startswith("view")):
        v = extras[key]
        files[f"{key}.png"], files[f"{key}.depth.npy"] = v.rgb, v.depth
        views.append({"image": f"{index:06d}.{key}.png", "depth": f"{index:06d}.{key}.depth.npy",
                      "world_from_camera": v.world_from_camera, "K": v.intrinsics.K,
                      "labels": v.labels})
    if views:
        meta["views"] = views
    paths = write_synth_sample(folder, index, main.rgb, main.depth, main.intrinsics, meta, files)
    finite = main.depth[np.isfinite(main.depth)]
    return {"index": index, "json": str(paths["json"]),
            "median_depth_m": float(np.median(finite)) if finite.size else None,
            "sky_fraction": float((main.seg < 0).mean())}


_WORKER = {}


def _init_worker(options, texture_root=None):
    folder = None if texture_root is None else tempfile.mkdtemp(dir=texture_root)
    _WORKER["world"] = make_world(options.world, width=options.width, height=options.height,
                                  detail=options.detail, texture_folder=folder)
    _WORKER["options"] = options


def _init_pool_worker(options, texture_root):
    """A pool worker: Ctrl-C is the main process's to handle, and it ends with its parent."""
    from make3d.workers import worker_guard

    worker_guard()
    _init_worker(options, texture_root)


def _work(job):
    folder, index, seed = job
    world, options = _WORKER["world"], _WORKER["options"]
    t0 = time.perf_counter()
    try:
        s = sample_seed(seed, index)
        main, extras, info = render_sample(world, s, options)
        out = write_sample(folder, index, main, extras, info, options, s)
    except (InvalidInputError, FormatError) as exc:
        return {"index": index, "error": str(exc)}
    out["seconds"] = time.perf_counter() - t0
    return out


#: Prefix of the temporary texture folders of a run's worker pool (then the run's process id).
TEXTURE_PREFIX = "make3d-tex-"


def _sweep_stale_textures():
    """Remove texture folders left in the temporary folder by runs that were killed (SIGKILL
    leaves no chance to remove them; their process is gone)."""
    from make3d.workers import pid_alive

    root = tempfile.gettempdir()
    try:
        names = os.listdir(root)
    except OSError:
        return
    for name in names:
        pid = name[len(TEXTURE_PREFIX):].split("-", 1)[0]
        if name.startswith(TEXTURE_PREFIX) and pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(os.path.join(root, name), ignore_errors=True)


def _header(options, count, seed):
    return {"world": options.world, "count": int(count), "seed": int(seed),
            "options": options.to_json(), "make3d": make3d.__version__,
            "truth": "synthetic: pybullet TinyRenderer depth buffer, exact z-depth"}


def _existing(folder):
    return {int(stem) for stem in complete_synth_samples(os.listdir(folder))}


def _remove_partials(folder):
    """What an interrupted run left: temporary files (atomic writes that never finished)
    and the files of incomplete samples (no JSON, which is written last, or a JSON whose
    photo or depth is gone), which ``--resume`` then renders again."""
    names = os.listdir(folder)
    complete = complete_synth_samples(names)
    for name in names:
        m = re.match(r"(\d{6})\.", name)
        if (name.startswith(".") and name.endswith(".part")) or (m and m.group(1) not in complete):
            try:
                os.remove(os.path.join(folder, name))
            except OSError:  # pragma: no cover - raced away
                pass


def _remove_samples(folder):
    """Remove every sample file of ``folder`` (``--overwrite``), the JSON files first: a file
    that cannot be removed stops it with one FormatError, leaving whole samples (a sample whose
    JSON is gone is incomplete, and is swept as such)."""
    names = sorted((n for n in os.listdir(folder) if re.match(r"\d{6}\.", n)),
                   key=lambda n: (not n.endswith(".json"), n))
    for name in names:
        try:
            os.remove(folder / name)
        except FileNotFoundError:   # pragma: no cover - raced away
            pass
        except OSError as exc:
            _remove_partials(folder)
            raise FormatError(f"cannot replace the dataset in {folder}: {folder / name}: "
                              f"{exc.strerror or exc}; remove it by hand or choose another "
                              f"--out") from None


def generate(folder, count, options=None, *, seed=0, jobs=1, resume=False, overwrite=False,
             callback=None):
    """Render ``count`` samples of a world into a synth folder.

    Parameters
    ----------
    folder : str or Path
        Created if missing.  Must be empty of samples unless ``resume`` (go on
        with the same settings) or ``overwrite`` (start again).
    count : int
        Number of samples, 0 .. :data:`MAX_COUNT`.
    options : SynthOptions, optional
    seed : int
        Run seed; sample ``i`` depends only on ``(seed, i)``.
    jobs : int
        Worker processes.
    resume : bool
        Keep complete samples already there and render the rest.  The
        folder's settings must match.
    overwrite : bool
        Replace samples already there.
    callback : callable, optional
        ``callback(done, total, result)`` after each sample.

    Returns
    -------
    dict
        ``folder``, ``count``, ``rendered``, ``skipped``, ``failed`` (list of
        ``{"index", "error"}``), ``seconds``.

    Raises
    ------
    InvalidInputError
        On a bad count, seed, jobs or callback, or a resume with other settings.
    FormatError
        If the folder cannot be made or written, or holds samples and neither
        ``resume`` nor ``overwrite`` is given.
    DependencyNotInstalled
        Without pybullet (checked before anything is written).
    """
    options = options or SynthOptions()
    if not isinstance(count, (int, np.integer)) or not 0 <= count <= MAX_COUNT:
        raise InvalidInputError(f"count must be an integer 0..{MAX_COUNT}, got {count!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInputError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise InvalidInputError(f"jobs must be a positive integer, got {jobs!r}")
    if callback is not None and not callable(callback):
        raise InvalidInputError(f"callback must be callable (callback(done, total, result)), "
                                f"got {type(callback).__name__}")
    from make3d.sim.camera import import_pybullet

    import_pybullet()            # before the folder and its index exist: nothing left behind
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormatError(f"cannot make folder {folder}: {exc.strerror or exc}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise FormatError(f"folder {folder} is not writable; choose another --out")
    header = _header(options, count, seed)
    have = _existing(folder)
    index_path = folder / "dataset.json"
    if have or index_path.exists():
        if resume:
            try:
                old = json.loads(index_path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                raise FormatError(f"{folder} has samples but no readable dataset.json; "
                                  f"cannot resume: use --overwrite to start again") from None
            if old.get("format") != SYNTH_FORMAT or old.get("version") != SYNTH_VERSION:
                raise FormatError(f"{index_path} is not a make3d synth version {SYNTH_VERSION} "
                                  f"folder; cannot resume")
            for key in ("world", "seed", "options"):
                if old.get(key) != header[key]:
                    raise InvalidInputError(
                        f"cannot resume {folder}: it was made with {key}={old.get(key)!r}, "
                        f"this run has {key}={header[key]!r}; use the same settings or --overwrite")
        elif overwrite:
            _remove_samples(folder)
            have = set()
        else:
            raise FormatError(f"{folder} already holds a dataset ({len(have)} samples); "
                              f"use --resume to finish it or --overwrite to start again")
    _remove_partials(folder)
    extra_samples = sorted(i for i in have if i >= count)
    if extra_samples:
        raise InvalidInputError(f"{folder} holds samples up to {max(have):06d} but count is "
                                f"{count}; use a larger --count or another folder")
    # the index first, with the target count: an interrupted folder reads as incomplete
    write_synth_index(folder, **header)
    todo = [i for i in range(count) if i not in have]
    t0 = time.perf_counter()
    done = len(have)
    jobs_list = [(str(folder), i, int(seed)) for i in todo]
    if callback and done:
        callback(done, count, None)
    try:
        failed = _render_all(folder, count, options, jobs, todo, jobs_list, done, callback)
    except BaseException:
        # Ctrl-C, SIGTERM, an error: the workers are stopped by now; what they were
        # writing goes, so the folder keeps only whole samples (--resume renders the rest)
        _remove_partials(folder)
        raise
    return {"folder": str(folder), "count": int(count), "rendered": len(todo) - len(failed),
            "skipped": len(have), "failed": failed, "seconds": time.perf_counter() - t0}


def _render_all(folder, count, options, jobs, todo, jobs_list, done, callback):
    """Render ``jobs_list`` (in ``jobs`` processes); the failed samples' results."""
    failed = []
    if jobs == 1 or len(todo) < 2:
        _init_worker(options)
        try:
            results = map(_work, jobs_list)
            for res in results:
                done += 1
                if "error" in res:
                    failed.append(res)
                if callback:
                    callback(done, count, res)
        finally:
            _WORKER.pop("world").close()
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # pybullet clients do not survive fork
        # the pool terminates its workers without World.close: their texture files go into
        # one folder of ours, removed however the run ends
        _sweep_stale_textures()
        with tempfile.TemporaryDirectory(prefix=f"{TEXTURE_PREFIX}{os.getpid()}-") \
                as texture_root, \
                ctx.Pool(min(jobs, len(todo)), initializer=_init_pool_worker,
                         initargs=(options, texture_root)) as pool:
            for res in pool.imap_unordered(_work, jobs_list, chunksize=4):
                done += 1
                if "error" in res:
                    failed.append(res)
                if callback:
                    callback(done, count, res)
            # all done: let the workers leave by themselves (the with-block's terminate()
            # would SIGTERM them, which at times printed a traceback at their exit)
            pool.close()
            pool.join()
    return failed
