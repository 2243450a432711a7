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
from make3d.io.atomic import atomic_write

MODEL_FORMAT = "make3d-depth-model"
MODEL_VERSION = 1
_ARRAYS = ("feat_mean", "feat_scale", "theta", "phi", "psi")


def default_model_path():
    """Path of the model shipped inside the package."""
    return Path(str(resources.files("make3d") / "models" / "default.npz"))


def save_model(path, model):
    """Write ``model`` to ``path`` (.npz), atomically.

    Parameters
    ----------
    path : str or Path
    model : DepthModel
    """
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

    Returns
    -------
    DepthModel

    Raises
    ------
    ModelError
        If the file is missing, not a make3d model, of another version, or corrupt.
    """
    path = default_model_path() if path is None else Path(path)
    fix = "retrain it with `make3d train` or omit --model to use the shipped one"
    if not path.is_file():
        raise ModelError(f"model {path} does not exist; {fix}")
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise ModelError(f"model {path} is not a readable .npz ({exc}); {fix}") from None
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
    pointwise = {k.split("/", 1)[1]: v for k, v in data.items() if k.startswith("pointwise/")}
    settings = meta.pop("settings", {})
    for k in ("format", "version", "make3d"):
        meta.pop(k, None)
    try:
        return DepthModel(**{k: data[k].astype(np.float64) for k in _ARRAYS},
                          settings=settings, pointwise=pointwise or None, meta=meta)
    except InvalidInputError as exc:
        raise ModelError(f"model {path}: {exc}; {fix}") from None
