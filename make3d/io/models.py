"""Depth model files: ``.npz`` arrays plus one JSON metadata entry.

Layout: ``meta.json`` (uint8 bytes of a JSON object with ``format``,
``version``, ``settings``, training data and metrics), ``feat_mean``,
``feat_scale``, ``theta``, ``phi``, ``psi``, and ``pointwise/<name>`` arrays
when the model has a point-wise MRF. Loaded with ``allow_pickle=False``.
"""

import io as _io
import json
from importlib import resources
from pathlib import Path
import zipfile

import numpy as np

from make3d import __version__
from make3d.core.model import DepthModel
from make3d.errors import InvalidInputError, ModelError
from make3d.io._npy import load_error_reason
from make3d.io.atomic import atomic_write

__all__ = ["MODEL_FORMAT", "MODEL_VERSION", "default_model_path", "save_model", "load_model"]

MODEL_FORMAT = "make3d-depth-model"
MODEL_VERSION = 1
_ARRAYS = ("feat_mean", "feat_scale", "theta", "phi", "psi")


def _array_problem(data):
    """What is wrong with a model file's main arrays, or None if they are usable.

    Parameters
    ----------
    data : dict of str to ndarray
        The file's entries; holds every name of ``_ARRAYS``.

    Returns
    -------
    str or None
        E.g. ``"theta has 5775 NaN or infinite values"``: the first problem found.
    """
    from make3d.core.features import N_BOUNDARY_SEGMENTATIONS  # psi: one weight per segmentation

    for name in _ARRAYS:
        a = data[name]
        if a.dtype.kind not in "biuf":
            return f"{name} has dtype {a.dtype}, not numbers"
    want_ndim = {"feat_mean": 1, "feat_scale": 1, "theta": 2, "phi": 1, "psi": 1}
    for name, ndim in want_ndim.items():
        if data[name].ndim != ndim or data[name].size == 0:
            return f"{name} has shape {data[name].shape}, expected a non-empty {ndim}-d array"
    D = data["feat_mean"].shape[0]
    want = {"feat_scale": (D,), "theta": (data["theta"].shape[0], D + 1), "phi": (D + 1,),
            "psi": (N_BOUNDARY_SEGMENTATIONS + 1,)}
    for name, shape in want.items():
        if data[name].shape != shape:
            return (f"{name} has shape {data[name].shape}, expected {shape} (for "
                    f"{D} features)")
    for name in _ARRAYS:
        bad = int(np.count_nonzero(~np.isfinite(data[name])))
        if bad:
            return f"{name} has {bad} NaN or infinite values"
    bad = int(np.count_nonzero(data["feat_scale"] <= 0))
    if bad:
        return f"feat_scale has {bad} values <= 0 (feature scales must be positive)"
    return None


def default_model_path():
    """Path of the model shipped inside the package.

    Returns
    -------
    Path
        ``make3d/models/default.npz`` in the installed package.
    """
    return Path(str(resources.files("make3d") / "models" / "default.npz"))


def save_model(path, model):
    """Write ``model`` to ``path`` (.npz), atomically.

    Parameters
    ----------
    path : str or Path
    model : DepthModel

    Raises
    ------
    InvalidInputError
        If ``model`` is not a :class:`~make3d.core.model.DepthModel`.
    FormatError
        If the file cannot be written (nothing is left behind).
    """
    from make3d.core.model import check_model

    check_model(model, "save_model")
    meta = {"format": MODEL_FORMAT, "version": MODEL_VERSION, "make3d": __version__,
            "settings": model.settings, **model.meta}
    arrays = {name: np.asarray(getattr(model, name)) for name in _ARRAYS}
    for k, v in (model.pointwise or {}).items():
        arrays[f"pointwise/{k}"] = np.asarray(v)
    arrays["meta.json"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)
    buf = _io.BytesIO()
    np.savez_compressed(buf, **arrays)
    with atomic_write(path) as fh:
        fh.write(buf.getvalue())


def load_model(path=None):
    """Read a depth model; ``None`` gives the shipped default.

    Parameters
    ----------
    path : str or Path, optional
        A model .npz as :func:`save_model` writes; None:
        :func:`default_model_path`.

    Returns
    -------
    DepthModel

    Raises
    ------
    ModelError
        If the file is missing or is a folder, is not a make3d model, is of
        another version, or is corrupt.
    """
    path = default_model_path() if path is None else Path(path)
    fix = "retrain it with `make3d train` or omit --model to use the shipped one"
    if path.is_dir():
        raise ModelError(f"model {path} is a folder, not a model file; give the path of a "
                         f"model .npz file (as `make3d train` writes), or omit --model to "
                         f"use the shipped one")
    if not path.is_file():
        raise ModelError(f"model {path} does not exist; {fix}")
    try:
        with open(path, "rb") as fh:
            z = np.load(fh, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):     # a .npy array
                raise ModelError(f"model {path} is a single NumPy array (.npy), not a make3d "
                                 f"model .npz; {fix}")
            with z:
                data = {k: z[k] for k in z.files}
    except ModelError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise ModelError(f"model {path} is not a valid make3d model "
                         f"({load_error_reason(path, exc)}); {fix}") from None
    if "meta.json" not in data:
        raise ModelError(f"model {path} has no meta.json entry: not a make3d model; {fix}")
    try:
        meta = json.loads(bytes(data.pop("meta.json")).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"model {path} has corrupt metadata ({exc}); {fix}") from None
    if meta.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path} is a {meta.get('format')!r} file, not a {MODEL_FORMAT}; {fix}")
    if meta.get("version") != MODEL_VERSION:
        raise ModelError(f"model {path} has format version {meta.get('version')}; this make3d "
                         f"reads version {MODEL_VERSION}; {fix}")
    missing = [k for k in _ARRAYS if k not in data]
    if missing:
        raise ModelError(f"model {path} lacks arrays {missing}; {fix}")
    problem = _array_problem(data)
    if problem:
        raise ModelError(f"model {path} is corrupt: {problem}; {fix}")
    pointwise = {k.split("/", 1)[1]: v for k, v in data.items() if k.startswith("pointwise/")}
    settings = meta.pop("settings", {})
    for k in ("format", "version", "make3d"):
        meta.pop(k, None)
    try:
        model = DepthModel(**{k: data[k].astype(np.float64) for k in _ARRAYS},
                           settings=settings, pointwise=pointwise or None, meta=meta)
    except InvalidInputError as exc:
        raise ModelError(f"model {path}: {exc}; {fix}") from None
    if pointwise:  # every method may use it (the plane MRF blends in its prediction)
        from make3d.core.pointwise import PointwiseModel

        try:
            PointwiseModel.from_arrays(pointwise)
        except ModelError as exc:  # its message says how to fix it
            raise ModelError(f"model {path}: {exc}") from None
    return model
