"""Readers for photos with true depth: Make3D, Middlebury, RGB-D, KITTI and make3d synth.

Every reader is a lazy :class:`Dataset`: it lists its samples when made (no
pixels are read), and reads one :class:`DepthSample` per ``dataset[i]``.
Each sample says what its truth is (``truth``) and whether its depth is
z-depth along the optical axis (``depth_kind="z"``) or range along the ray
(``"range"``); convert with :func:`make3d.core.camera.range_to_z`.  Depth is
float32 metres with NaN for unknown, and may be coarser than the image (it
then covers the same field of view).  Images are (H, W, 3) float32 RGB in
[0, 1], EXIF orientation applied.

Readers and their truth
-----------------------
========================  ==============  ==========  ====================================
reader                    ``depth_kind``  ``truth``   source
========================  ==============  ==========  ====================================
:class:`Make3D`           range           laser       ``Position3DGrid[:, :, 3]``, metres
:class:`Middlebury2014`   z               stereo-gt   ``f * B / (d + doffs)``
:class:`Middlebury2001`   z (or None)     stereo-gt   disparity only, unless calibrated
:class:`RGBDFolder`       z               sensor      Redwood, TUM, SUN RGB-D, NYU v2
:class:`KITTI`            z               laser       Velodyne points projected, sparse
:class:`Synth`            z               synthetic   ``make3d synth`` output
========================  ==============  ==========  ====================================

:func:`open_dataset` takes ``"KIND:DIR"`` or a plain folder whose layout it
detects; :data:`DATASET_KINDS` maps the kind names to the classes.
:func:`split_by_scene` and :func:`leave_scene_out` make train/test splits on
disjoint scenes (``DepthSample.scene`` is equal for views of one physical
scene, e.g. Middlebury 2014 ``Teddy`` and 2003 ``Teddy``).

The make3d synth format (version 1)
-----------------------------------
A folder ``DIR`` written by ``make3d synth`` holds::

    DIR/dataset.json       {"format": "make3d-synth", "version": 1,
                            "world": <str or object>, "count": N, ...}
    DIR/NNNNNN.png         RGB, 8 bits per channel (NNNNNN = 000000 .. N-1)
    DIR/NNNNNN.depth.npy   float32 (H, W) z-depth in metres, NaN = unknown
    DIR/NNNNNN.json        {"K": 3x3 list, "width": W, "height": H,
                            "world_from_camera": 4x4 list, "scene": str,
                            "labels": {...}, ...any other JSON keys}

``K`` follows the package convention (OpenCV frame, centre of pixel (0, 0)
at (0, 0)); ``world_from_camera`` maps camera to world coordinates in metres.
A sample's ``.json`` is written last, so a sample is complete when its
``.json`` exists.

Optional files of a sample, written by ``make3d synth`` (readers that do not
know them ignore them; their names are listed in the sample's JSON under
``"files"``)::

    DIR/NNNNNN.depth.png        uint16 z-depth in millimetres, 0 = unknown, 65535 = 65.535 m or more
    DIR/NNNNNN.seg.png          uint16 body id + 1 per pixel, 0 = nothing hit (sky)
    DIR/NNNNNN.right.png        right image of a rectified stereo pair
    DIR/NNNNNN.right.depth.npy  its z-depth; JSON "stereo": {"baseline_m", ...}; the
                                reader gives the true disparity, ``meta["mask_nonocc"]``,
                                ``image_right_path`` and ``stereo_baseline_m``
    DIR/NNNNNN.viewKK.png       view KK (01, 02, ...) of a multi-view set,
    DIR/NNNNNN.viewKK.depth.npy with JSON "views": [{"world_from_camera", ...}]

When a world has a sky, the JSON says ``"labels": {"background": "sky"}``
and :class:`Synth` gives the sky mask (``seg == 0``) as ``meta["sky"]``:
the sky is infinitely far, so its depth is NaN, and training treats it as
the farthest range (like Make3D's laser cap).  :func:`write_synth_sample` and :func:`write_synth_index`
are the writer; :class:`Synth` is the reader.
"""

import bisect
from dataclasses import dataclass, field
import json
import logging
import math
import operator
import os
from pathlib import Path
import re

import numpy as np

from make3d.core._checks import check_image_values
from make3d.core.camera import CameraIntrinsics, scale_intrinsics
from make3d.errors import FormatError, InvalidInputError
from make3d.io._npy import load_numpy
from make3d.io.atomic import atomic_write
from make3d.io.pfm import read_pfm

log = logging.getLogger(__name__)

__all__ = [
    "DepthSample", "Dataset", "ConcatDataset", "Subset",
    "Make3D", "Middlebury2014", "Middlebury2001", "Middlebury", "RGBDFolder", "KITTI", "Synth",
    "DATASET_KINDS", "open_dataset", "read_middlebury_calib", "read_kitti_calib",
    "write_synth_sample", "write_synth_index", "split_by_scene", "leave_scene_out",
    "SYNTH_FORMAT", "SYNTH_VERSION", "stereo_pair", "has_stereo_pair",
    "stereo_training_case",
]

SYNTH_FORMAT = "make3d-synth"
SYNTH_VERSION = 1

#: Intrinsics of the RGB-D datasets' colour cameras (fx, fy, cx, cy) at 640x480.
#: PrimeSense/Kinect default, also the one TUM RGB-D registered its depth with.
_PRIMESENSE_DEFAULT = (525.0, 525.0, 319.5, 239.5)
#: NYU Depth v2 colour camera (Silberman et al. 2012 toolbox, camera_params.m).
_NYU_RGB = (518.857901, 519.469611, 325.582449, 253.736166)


# ---------------------------------------------------------------------------
# Samples and the dataset containers
# ---------------------------------------------------------------------------

@dataclass
class DepthSample:
    """One photo with its true depth.

    Attributes
    ----------
    name : str
        Unique within a dataset, e.g. ``"middlebury2014Q/Adirondack"``.
    scene : str
        Equal for samples of the same physical scene (for leave-scene-out splits).
    image : ndarray of shape (H, W, 3), float32
        RGB in [0, 1].
    depth : ndarray of shape (h, w), float32, or None
        Metres, NaN = unknown; ``(h, w)`` may be coarser than the image and
        then covers the same field of view.  None when the dataset has no
        metric truth (uncalibrated Middlebury 2001/2003).
    depth_kind : {"z", "range"}
        ``"z"`` along the optical axis, ``"range"`` along the pixel's ray.
    intrinsics : CameraIntrinsics
        Of the image (W x H).
    truth : {"sensor", "laser", "stereo-gt", "synthetic", "pseudo"}
        Where the depth comes from.
    disparity : ndarray of shape (H, W), float32, or None
        Pixels (left image = reference), NaN = unknown; stereo datasets only.
    meta : dict
        Reader-specific extras (paths, calibration, masks as bool arrays).
    """

    name: str
    scene: str
    image: np.ndarray
    depth: np.ndarray | None
    depth_kind: str
    intrinsics: CameraIntrinsics
    truth: str
    disparity: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


@dataclass
class _Entry:
    """What a reader knows about a sample before reading it."""

    name: str
    scene: str
    info: dict


def _check_index(index, n):
    try:
        i = operator.index(index)
    except TypeError:
        raise TypeError(f"dataset indices must be integers, got {type(index).__name__}") from None
    j = i + n if i < 0 else i
    if not 0 <= j < n:
        raise IndexError(f"index {i} is out of range for a dataset of {n} samples")
    return j


class Dataset:
    """A lazy, indexable list of :class:`DepthSample`.

    ``len(ds)``, ``ds[i]`` (reads sample ``i``), ``ds[a:b]`` (a lazy
    :class:`Subset`), ``for s in ds`` and the cheap listings
    ``ds.sample_names`` and ``ds.scenes`` (no pixels read).

    Parameters
    ----------
    name : str
        Short name, used as the prefix of the sample names.
    entries : iterable
        One record per sample, in order, each with ``name`` and ``scene``
        (str) and whatever the subclass's reader needs to load it (the
        readers here pass a private ``_Entry`` with an ``info`` dict).

    Attributes
    ----------
    name : str
        Short name, used as the prefix of the sample names.
    """

    kind = ""

    def __init__(self, name, entries):
        self.name = str(name)
        self._entries = list(entries)

    def __len__(self):
        return len(self._entries)

    def __getitem__(self, index):
        if isinstance(index, slice):          # ds[:10]: the samples, still lazy
            return Subset(self, range(len(self))[index])
        return self._load(self._entries[_check_index(index, len(self))])

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    @property
    def sample_names(self):
        """list of str: the samples' names, in order."""
        return [e.name for e in self._entries]

    @property
    def scenes(self):
        """list of str: each sample's scene, in order."""
        return [e.scene for e in self._entries]

    def __repr__(self):
        return f"{type(self).__name__}(name={self.name!r}, samples={len(self)})"

    def _load(self, entry):  # pragma: no cover - every reader overrides it
        raise NotImplementedError


class ConcatDataset(Dataset):
    """Several datasets read as one (sample names must stay unique).

    Parameters
    ----------
    datasets : sequence of Dataset
    name : str, optional
        Defaults to the parts' names joined with ``+``.

    Raises
    ------
    InvalidInputError
        If two parts have a sample of the same name.
    """

    kind = "concat"

    def __init__(self, datasets, name=None):
        self.datasets = list(datasets)
        self.name = str(name) if name is not None else "+".join(d.name for d in self.datasets)
        self._offsets = np.cumsum([0] + [len(d) for d in self.datasets]).tolist()
        names = self.sample_names
        if len(set(names)) != len(names):
            seen, dup = set(), []
            for n in names:
                if n in seen:
                    dup.append(n)
                seen.add(n)
            raise InvalidInputError(
                f"datasets joined into {self.name!r} share sample names, e.g. {dup[:3]}; "
                f"open the folders separately or rename one of them")

    def __len__(self):
        return self._offsets[-1]

    def __getitem__(self, index):
        if isinstance(index, slice):
            return Subset(self, range(len(self))[index])
        i = _check_index(index, len(self))
        k = bisect.bisect_right(self._offsets, i) - 1
        return self.datasets[k][i - self._offsets[k]]

    @property
    def sample_names(self):
        """list of str: the parts' sample names, in order."""
        return [n for d in self.datasets for n in d.sample_names]

    @property
    def scenes(self):
        """list of str: each sample's scene, in order."""
        return [s for d in self.datasets for s in d.scenes]

    def __repr__(self):
        return f"ConcatDataset(name={self.name!r}, parts={self.datasets!r})"


class Subset(Dataset):
    """The samples ``indices`` of ``dataset``, in that order (lazy).

    Parameters
    ----------
    dataset : Dataset
    indices : iterable of int
        Positions in ``dataset``; negative ones count from the end, and
        repeats are kept.
    name : str, optional
        Defaults to ``dataset.name``.

    Raises
    ------
    TypeError
        If an index is not an integer.
    IndexError
        If an index is out of range for ``dataset``.
    """

    kind = "subset"

    def __init__(self, dataset, indices, name=None):
        self.dataset = dataset
        n = len(dataset)
        self.indices = [_check_index(i, n) for i in indices]
        self.name = str(name) if name is not None else dataset.name

    def __len__(self):
        return len(self.indices)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return Subset(self.dataset, self.indices[index], name=self.name)
        return self.dataset[self.indices[_check_index(index, len(self))]]

    @property
    def sample_names(self):
        """list of str: the chosen samples' names, in order."""
        names = self.dataset.sample_names
        return [names[i] for i in self.indices]

    @property
    def scenes(self):
        """list of str: each chosen sample's scene, in order."""
        scenes = self.dataset.scenes
        return [scenes[i] for i in self.indices]


# ---------------------------------------------------------------------------
# Small file helpers
# ---------------------------------------------------------------------------

def _read_rgb(path):
    """(H, W, 3) float32 RGB in [0, 1], EXIF orientation applied."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im = ImageOps.exif_transpose(im)
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                g = np.asarray(im, dtype=np.float32) / 65535.0
                return np.repeat(np.clip(g, 0, 1)[:, :, None], 3, axis=2)
            arr = np.asarray(im.convert("RGB"), dtype=np.float32)
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise FormatError(f"cannot read image {path}: {exc}; check that it is a valid "
                          f"PNG/JPEG/PPM file") from None
    return arr / np.float32(255.0)


def _read_gray(path, dtype=np.uint8):
    """A one-channel image as stored (palette images through their palette)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            if im.mode in ("P", "RGB", "RGBA", "LA", "1"):
                im = im.convert("L")
            arr = np.asarray(im)
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise FormatError(f"cannot read image {path}: {exc}; check that it is a valid "
                          f"PNG/PGM file") from None
    if arr.ndim != 2:
        raise FormatError(f"{path}: expected a one-channel image, got shape {arr.shape}")
    if dtype == np.uint16 and arr.dtype != np.uint16:
        if arr.min(initial=0) < 0 or arr.max(initial=0) > 65535:
            raise FormatError(f"{path}: expected 16-bit values, got range "
                              f"{arr.min()}..{arr.max()}")
    return arr.astype(dtype, copy=False)


def _read_pnm_u16_le(path):
    """A 16-bit binary PGM whose samples are little-endian (NYU raw Kinect dumps)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise FormatError(f"cannot read {path}: {exc.strerror or exc}") from None
    m = re.match(rb"\AP5\s+(\d+)\s+(\d+)\s+(\d+)\s", data)
    if m is None:
        raise FormatError(f"{path}: expected a binary PGM header 'P5 W H MAXVAL', "
                          f"got {data[:16]!r}")
    w, h, maxval = (int(g) for g in m.groups())
    if maxval < 256:
        raise FormatError(f"{path}: expected a 16-bit PGM (maxval > 255), got maxval {maxval}")
    need = 2 * w * h
    if len(data) - m.end() < need:
        raise FormatError(f"{path}: truncated PGM: need {need} bytes of samples for "
                          f"{w}x{h}, found {len(data) - m.end()}")
    return np.frombuffer(data, dtype="<u2", count=w * h, offset=m.end()).reshape(h, w)


def _fit_intrinsics(intr, width, height):
    if (intr.width, intr.height) == (width, height):
        return intr
    return scale_intrinsics(intr, width, height)


def _subdirs(folder):
    try:
        return sorted(p for p in Path(folder).iterdir()
                      if p.is_dir() and not p.name.startswith("."))
    except OSError:
        return []


def _walk(root, max_depth):
    """Folders under ``root`` (itself included) down to ``max_depth`` levels, sorted."""
    root = Path(root)
    out = [root]
    frontier = [root]
    for _ in range(max_depth):
        nxt = []
        for d in frontier:
            nxt.extend(_subdirs(d))
        out.extend(nxt)
        frontier = nxt
    return out


def _require_dir(root, kind):
    root = Path(root)
    if not root.is_dir():
        raise FormatError(f"{kind} dataset folder {root} does not exist or is not a folder; "
                          f"check the path")
    return root


def _middlebury_scene(name):
    """Scene key of a Middlebury folder: variants (E exposure, L lighting, P perfect
    calibration) and the 2003/2014 copies of one scene share a key."""
    return "middlebury/" + re.sub(r"(?<=[a-z])[ELP]$", "", name).lower()


# ---------------------------------------------------------------------------
# Make3D
# ---------------------------------------------------------------------------

#: Laser grids (rows = elevation, columns = azimuth) of the two Make3D sets;
#: a grid stored as the transpose of one of these is turned back.
_MAKE3D_GRIDS = {(55, 305), (86, 107)}
#: Focal length (pixels) of the Make3D photos, 2272 x 1704 as taken: the original Make3D
#: code's default camera (``Default.fx = 2407.33``, ``Default.fy = 2400.21``, principal point
#: near the centre), the mean of the two; photos of another size scale it by their long side.
MAKE3D_FOCAL_PX = 2403.77
MAKE3D_LONG_SIDE_PX = 2272


def _load_position3dgrid(path):
    """The (h, w, 4) ``Position3DGrid`` of a Make3D .mat file (v5 or v7.3)."""
    import scipy.io

    try:
        mat = scipy.io.loadmat(path, variable_names=["Position3DGrid"])
    except NotImplementedError:
        # MATLAB v7.3 files are HDF5.
        try:
            import h5py
        except ImportError:
            raise FormatError(
                f"{path} is a MATLAB v7.3 (HDF5) file; reading it needs h5py: "
                f"pip install h5py") from None
        try:
            with h5py.File(path, "r") as fh:
                # HDF5 stores MATLAB's column-major array with its axes reversed.
                grid = np.asarray(fh["Position3DGrid"]).T
        except (KeyError, OSError) as exc:
            raise FormatError(f"{path}: no readable 'Position3DGrid' in the v7.3 file "
                              f"({exc})") from None
    except (ValueError, OSError, TypeError, EOFError, IndexError,   # (IndexError: a file
            scipy.io.matlab.MatReadError) as exc:                     # cut in its header)
        raise FormatError(f"cannot read Make3D depth file {path}: {exc}; expected a MATLAB "
                          f".mat file with 'Position3DGrid'") from None
    else:
        if "Position3DGrid" not in mat:   # (loadmat read only that name: list them all)
            keys = sorted(name for name, _, _ in scipy.io.whosmat(path))
            raise FormatError(f"{path}: expected the variable 'Position3DGrid', found {keys}; "
                              f"is this a Make3D depth_sph_corr file?")
        grid = mat["Position3DGrid"]
    grid = np.asarray(grid)
    if grid.ndim != 3 or grid.shape[2] < 4 or not np.issubdtype(grid.dtype, np.number):
        raise FormatError(f"{path}: Position3DGrid must be (rows, cols, 4) numbers, got "
                          f"{grid.shape} {grid.dtype}")
    return grid.astype(np.float32)


class Make3D(Dataset):
    """Make3D laser data: ``img-ID.jpg`` with ``depth_sph_corr-ID.mat``.

    Truth is **range along the ray** in metres (``depth_kind="range"``,
    ``truth="laser"``): channel 4 (index 3) of the ``Position3DGrid`` array of
    the .mat file.  Values at the laser's cap (about 80-81 m: sky, no return)
    are kept as they are; mask them by your evaluation protocol.  Values
    <= 0 or not finite become NaN.  The full grid (channels Y, X, projective
    Z, range) is in ``meta["position3dgrid"]``.

    Pairs are found by ID anywhere below ``root``, so a flat folder and the
    original layouts (``Train400Img``/``Train400Depth``, ``Test134``/
    ``Gridlaserdata``) all work.  Images without a depth file are skipped.

    Grid orientation: the 55 x 305 grid (86 x 107 for the first data set) is
    *not* transposed to follow the portrait photo (1704 wide x 2272 tall).
    Its rows run top to bottom in elevation and its columns left to right in
    azimuth, and it covers the photo's field of view with non-square cells:
    Saxena's code calls the 55 axis ``VertYNuDepth`` and pairs the image
    size ``[2272 1704]`` with the depth size ``[55 305]``, and the standard
    evaluation (Godard et al. 2017) crops the image's top and bottom together
    with the grid's rows (55 -> 21 for a 2:1 band).  Only a
    grid stored the other way round ((305, 55) or (107, 86)) is transposed
    back; ``meta["grid_transposed"]`` records it.  Pass ``transpose=True`` or
    ``False`` to decide yourself.

    Intrinsics: Make3D photos carry no reliable EXIF, so unless ``intrinsics``
    is given each image gets the camera of the original Make3D code
    (:data:`MAKE3D_FOCAL_PX` for its 2272 x 1704 photos, a 50.6 degree field
    of view along the long side, scaled to the image's size; centred
    principal point), noted in ``meta["intrinsics_source"]`` as
    ``"make3d-camera"``.

    Scenes: the part of the ID before ``-p-`` (``manmade6`` of
    ``manmade6-p-107t0``), which names the place a series of photos was
    taken, so nearby shots of one place stay on one side of a split.

    Parameters
    ----------
    root : str or Path
        Folder searched recursively.
    intrinsics : CameraIntrinsics, optional
        Camera of the photos (scaled to each image's size if it differs).
    transpose : bool or None, optional
        None (default) transposes only grids stored as (305, 55) or (107, 86).
    name : str, optional
        Dataset name (default: the folder's name).

    Raises
    ------
    FormatError
        If ``root`` is not a folder, holds no image/depth pair, or two files
        share an ID.
    """

    kind = "make3d"

    def __init__(self, root, *, intrinsics=None, transpose=None, name=None):
        root = _require_dir(root, "Make3D")
        self.root = root
        self.intrinsics = intrinsics
        self.transpose = transpose
        images = self._by_id(root, "img-", (".jpg", ".jpeg", ".png"))
        depths = self._by_id(root, "depth_sph_corr-", (".mat",))
        ids = sorted(set(images) & set(depths))
        if not ids:
            raise FormatError(
                f"{root}: found {len(images)} Make3D images (img-ID.jpg) and {len(depths)} "
                f"depth files (depth_sph_corr-ID.mat) but no pair with the same ID; "
                f"extract both the image and the depth archive below this folder")
        if len(ids) < len(images):
            log.info("%s: %d Make3D images have no depth file and are skipped",
                     root, len(images) - len(ids))
        name = name or root.name
        entries = [_Entry(f"{name}/{i}", "make3d/" + i.split("-p-")[0],
                          {"image": images[i], "depth": depths[i], "id": i}) for i in ids]
        super().__init__(name, entries)

    @staticmethod
    def _by_id(root, prefix, suffixes):
        found = {}
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames.sort()
            for fn in sorted(filenames):
                low = fn.lower()
                if low.startswith(prefix) and low.endswith(suffixes):
                    i = fn[len(prefix):fn.rindex(".")]
                    path = Path(dirpath) / fn
                    if i in found:
                        raise FormatError(
                            f"two Make3D files have the ID {i!r}: {found[i]} and {path}; "
                            f"point the reader at one copy of the data")
                    found[i] = path
        return found

    @classmethod
    def _matches(cls, folder):
        """Image and depth files in ``folder`` or its direct subfolders."""
        has_img = has_mat = False
        for d in _walk(folder, 1):
            for p in _listdir(d):
                low = p.lower()
                has_img |= low.startswith("img-") and low.endswith((".jpg", ".jpeg", ".png"))
                has_mat |= low.startswith("depth_sph_corr-") and low.endswith(".mat")
            if has_img and has_mat:
                return True
        return False

    def _load(self, entry):
        image = _read_rgb(entry.info["image"])
        H, W = image.shape[:2]
        grid = _load_position3dgrid(entry.info["depth"])
        transpose = self.transpose
        if transpose is None:
            transpose = grid.shape[:2][::-1] in _MAKE3D_GRIDS
        if transpose:
            grid = np.ascontiguousarray(grid.transpose(1, 0, 2))
        rng_m = grid[:, :, 3].copy()
        rng_m[~(np.isfinite(rng_m) & (rng_m > 0))] = np.nan
        if self.intrinsics is not None:
            intr, source = _fit_intrinsics(self.intrinsics, W, H), "given"
        else:
            f = MAKE3D_FOCAL_PX * max(W, H) / MAKE3D_LONG_SIDE_PX
            intr, source = CameraIntrinsics.from_focal(W, H, f), "make3d-camera"
        meta = {"image_path": str(entry.info["image"]), "depth_path": str(entry.info["depth"]),
                "id": entry.info["id"], "position3dgrid": grid, "grid_transposed": bool(transpose),
                "intrinsics_source": source}
        return DepthSample(entry.name, entry.scene, image, rng_m.astype(np.float32), "range",
                           intr, "laser", None, meta)


def _listdir(folder):
    try:
        return sorted(os.listdir(folder))
    except OSError:
        return []


# ---------------------------------------------------------------------------
# Middlebury
# ---------------------------------------------------------------------------

def _parse_calib_value(text):
    text = text.strip()
    if text.startswith("["):
        rows = [r.split() for r in text.strip("[]").split(";")]
        return np.array([[float(v) for v in r] for r in rows if r], dtype=np.float64)
    if re.fullmatch(r"[-+]?\d+", text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        return text


def read_middlebury_calib(path):
    """Read a Middlebury (2005-2014, also ETH3D) ``calib.txt``.

    Parameters
    ----------
    path : str or Path
        The ``calib.txt`` file: lines ``key=value``, matrices as
        ``[a b c; d e f; g h i]``.

    Returns
    -------
    calib : dict
        ``cam0``, ``cam1``: (3, 3) float64 camera matrices in pixels;
        ``doffs``: float, x-difference of the principal points (pixels);
        ``baseline``: float, millimetres; and as present ``width``,
        ``height``, ``ndisp``, ``isint``, ``vmin``, ``vmax`` (int when
        written as integers) and ``dyavg``, ``dymax`` (float).  Other keys
        are kept as parsed (int, float or str).

    Raises
    ------
    FormatError
        If the file cannot be read, a line is not ``key=value``, or
        ``cam0``/``cam1`` (3x3), ``doffs`` or ``baseline`` is missing.

    Examples
    --------
    >>> from pathlib import Path
    >>> import tempfile
    >>> from make3d.io.datasets import read_middlebury_calib
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = Path(tmp) / "calib.txt"
    ...     _ = p.write_text("cam0=[100 0 50; 0 100 40; 0 0 1]\\n"
    ...                      "cam1=[100 0 60; 0 100 40; 0 0 1]\\ndoffs=10\\nbaseline=200.5\\n")
    ...     c = read_middlebury_calib(p)
    >>> c["cam0"][0, 0], c["doffs"], c["baseline"]
    (np.float64(100.0), 10.0, 200.5)
    """
    try:
        # utf-8-sig: a calib.txt saved by Windows Notepad starts with a byte-order mark
        text = Path(path).read_text(encoding="utf-8-sig", errors="replace")
    except OSError as exc:
        raise FormatError(f"cannot read Middlebury calibration {path}: "
                          f"{exc.strerror or exc}") from None
    calib = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition("=")
        if not sep or not key.strip():
            raise FormatError(f"{path}, line {n}: expected 'key=value', got {line!r}")
        try:
            calib[key.strip()] = _parse_calib_value(value)
        except ValueError:
            raise FormatError(f"{path}, line {n}: cannot parse the matrix {value.strip()!r}; "
                              f"expected '[a b c; d e f; g h i]'") from None
    for key in ("cam0", "cam1"):
        if key not in calib:
            raise FormatError(f"{path}: no '{key}=' line; a Middlebury calib.txt gives cam0, "
                              f"cam1, doffs and baseline (mm)")
        value = calib.get(key)
        if not (isinstance(value, np.ndarray) and value.shape == (3, 3)):
            got = (f"a {value.shape[0]}x{value.shape[1]} matrix"
                   if isinstance(value, np.ndarray) and value.ndim == 2 else repr(value))
            raise FormatError(f"{path}: expected {key}=[3x3 matrix], got {got}")
    for key in ("doffs", "baseline"):
        if key not in calib:
            raise FormatError(f"{path}: no '{key}=' line; a Middlebury calib.txt gives cam0, "
                              f"cam1, doffs and baseline (mm)")
        if not isinstance(calib.get(key), (int, float)):
            raise FormatError(f"{path}: expected a number for {key}, got {calib.get(key)!r}")
    if not calib["baseline"] > 0 or not np.isfinite(calib["baseline"]):
        raise FormatError(f"{path}: baseline must be a positive number of millimetres, got "
                          f"{calib['baseline']}")
    for key in ("doffs", "baseline", "dyavg", "dymax"):
        if isinstance(calib.get(key), int):
            calib[key] = float(calib[key])
    return calib


def _disparity_to_depth(disp, focal_px, baseline_m, doffs):
    """z = f * B / (d + doffs) metres; unknown or d <= 0 -> NaN (float32)."""
    d = np.asarray(disp, dtype=np.float64)
    ok = np.isfinite(d) & (d > 0) & (d + doffs > 0)
    depth = np.full(d.shape, np.nan, dtype=np.float64)
    depth[ok] = focal_px * baseline_m / (d[ok] + doffs)
    return depth.astype(np.float32)


class Middlebury2014(Dataset):
    """Middlebury 2014-style stereo scenes (``calib.txt``, ``im0.png``, ``disp0GT.pfm``).

    Truth is **z-depth** in metres (``truth="stereo-gt"``), from the left
    view's true disparity: ``z = baseline_mm * f / (d + doffs) / 1000`` with
    ``f = cam0[0, 0]``; unknown (``inf``) or non-positive disparity -> NaN.
    ``disparity`` is the ground truth in pixels (NaN unknown).  ``meta`` has
    ``calib`` (:func:`read_middlebury_calib`), ``baseline_m``, ``doffs``,
    ``image_right_path`` and, when ``mask0nocc.png`` exists,
    ``mask_nonocc`` / ``mask_occluded`` (bool; 255 / 128 in the file).
    Intrinsics are ``cam0``.

    Parameters
    ----------
    root : str or Path
        A folder of scene folders (e.g. ``middlebury2014Q``) or one scene folder.
    name : str, optional
        Dataset name (default: the folder's name, or the parent's for one scene).

    Raises
    ------
    FormatError
        If no scene folder is found.
    """

    kind = "middlebury2014"
    _NEED = ("calib.txt", "im0.png", "disp0GT.pfm")

    def __init__(self, root, *, name=None):
        root = _require_dir(root, "Middlebury 2014")
        scenes = self._scene_dirs(root)
        if not scenes:
            raise FormatError(f"{root}: no Middlebury 2014 scene (a folder with "
                              f"{', '.join(self._NEED)}) here or one level below")
        if name is None:
            name = root.parent.name if scenes == [root] else root.name
        self.root = root
        super().__init__(name, [_Entry(f"{name}/{d.name}", _middlebury_scene(d.name),
                                       {"dir": d}) for d in scenes])

    @classmethod
    def _is_scene(cls, d):
        return all((d / f).is_file() for f in cls._NEED)

    @classmethod
    def _scene_dirs(cls, root):
        root = Path(root)
        if cls._is_scene(root):
            return [root]
        return [d for d in _subdirs(root) if cls._is_scene(d)]

    @classmethod
    def _matches(cls, folder):
        return bool(cls._scene_dirs(folder))

    def _load(self, entry):
        d = entry.info["dir"]
        calib = read_middlebury_calib(d / "calib.txt")
        image = _read_rgb(d / "im0.png")
        H, W = image.shape[:2]
        disp = read_pfm(d / "disp0GT.pfm")
        if disp.ndim != 2 or disp.shape != (H, W):
            raise FormatError(f"{d / 'disp0GT.pfm'}: expected one channel of {W}x{H} to match "
                              f"im0.png, got shape {disp.shape}")
        disp = disp.copy()
        disp[~np.isfinite(disp)] = np.nan
        K = calib["cam0"]
        cw, ch = int(calib.get("width", W)), int(calib.get("height", H))
        intr = _fit_intrinsics(CameraIntrinsics.from_matrix(K, cw, ch), W, H)
        baseline_m = float(calib["baseline"]) / 1000.0
        doffs = float(calib["doffs"])
        depth = _disparity_to_depth(disp, K[0, 0], baseline_m, doffs)
        meta = {"calib": calib, "baseline_m": baseline_m, "doffs": doffs,
                "image_path": str(d / "im0.png"), "scene_dir": str(d)}
        if (d / "im1.png").is_file():
            meta["image_right_path"] = str(d / "im1.png")
        if (d / "mask0nocc.png").is_file():
            m = _read_gray(d / "mask0nocc.png")
            meta["mask_nonocc"] = m == 255
            meta["mask_occluded"] = m == 128
        return DepthSample(entry.name, entry.scene, image, depth, "z", intr, "stereo-gt",
                           disp, meta)


# (reference image, other image, disparity file, divisor) per 2001/2003 layout.
_MB2001_LAYOUTS = (
    ("imL.png", "imR.png", "truedisp.pgm", 16.0),   # Tsukuba
    ("im2.ppm", "im6.ppm", "disp2.pgm", 8.0),       # Venus, barn1/2, poster, sawtooth
    ("im6.ppm", "im2.ppm", "disp6.pgm", 8.0),       # bull (no im2.ppm)
    ("im0.pgm", "im1.pgm", "disp0.pgm", 8.0),       # Map
    ("imL.png", "imR.png", "disp2.png", 4.0),       # Cones, Teddy (2003)
)


class Middlebury2001(Dataset):
    """Middlebury 2001/2003 stereo scenes: true disparity, no metric calibration.

    Layouts per scene folder (0 = unknown disparity): Tsukuba ``imL.png`` +
    ``truedisp.pgm`` / 16 (masks ``all``/``disc``/``nonocc.png`` go to
    ``meta["mask_all"]`` etc. as bool); Venus, barn1, barn2, poster, sawtooth
    ``im2.ppm`` + ``disp2.pgm`` / 8; bull ``im6.ppm`` + ``disp6.pgm`` / 8 (no
    ``im2.ppm``; the reference is then the right view); Map ``im0.pgm`` +
    ``disp0.pgm`` / 8 (grey, replicated to RGB); Cones, Teddy ``imL.png`` +
    ``disp2.png`` / 4.

    ``disparity`` (pixels, NaN unknown) is always given.  Depth is **z-depth**
    in metres (``truth="stereo-gt"``) only when ``focal_px`` and
    ``baseline_m`` are given: ``z = focal_px * baseline_m / (d + doffs)``;
    otherwise ``depth`` is None.  No calibration ships with these scenes and
    none is assumed here.  Intrinsics: ``from_focal(W, H, focal_px)`` if
    given, else the default field of view (``meta["intrinsics_source"]``).

    Parameters
    ----------
    root : str or Path
        A folder of scene folders (e.g. ``middlebury2001_2003``) or one scene.
    focal_px, baseline_m : float, optional
        Focal length (pixels, at the stored resolution) and baseline (metres).
    doffs : float, optional
        Disparity offset in pixels (0 for these rectified, uncropped pairs).
    name : str, optional

    Raises
    ------
    FormatError
        If no scene folder is found.
    InvalidInputError
        If only one of ``focal_px`` and ``baseline_m`` is given, or one is not positive.
    """

    kind = "middlebury2001"

    def __init__(self, root, *, focal_px=None, baseline_m=None, doffs=0.0, name=None):
        root = _require_dir(root, "Middlebury 2001/2003")
        if (focal_px is None) != (baseline_m is None):
            raise InvalidInputError(
                f"give both focal_px and baseline_m for metric depth, or neither; got "
                f"focal_px={focal_px}, baseline_m={baseline_m}")
        if focal_px is not None and not (focal_px > 0 and baseline_m > 0):
            raise InvalidInputError(f"focal_px and baseline_m must be positive, got "
                                    f"{focal_px}, {baseline_m}")
        self.focal_px, self.baseline_m, self.doffs = focal_px, baseline_m, float(doffs)
        scenes = self._scene_dirs(root)
        if not scenes:
            raise FormatError(f"{root}: no Middlebury 2001/2003 scene (e.g. imL.png + "
                              f"truedisp.pgm, im2.ppm + disp2.pgm, imL.png + disp2.png) here "
                              f"or one level below")
        if name is None:
            name = root.parent.name if scenes[0][0] == root else root.name
        self.root = root
        super().__init__(name, [_Entry(f"{name}/{d.name}", _middlebury_scene(d.name),
                                       {"dir": d, "layout": lay}) for d, lay in scenes])

    @staticmethod
    def _layout(d):
        for lay in _MB2001_LAYOUTS:
            if (d / lay[0]).is_file() and (d / lay[2]).is_file():
                return lay
        return None

    @classmethod
    def _scene_dirs(cls, root):
        root = Path(root)
        if Middlebury2014._is_scene(root):
            return []
        lay = cls._layout(root)
        if lay is not None:
            return [(root, lay)]
        out = []
        for d in _subdirs(root):
            if not Middlebury2014._is_scene(d) and (lay := cls._layout(d)) is not None:
                out.append((d, lay))
        return out

    @classmethod
    def _matches(cls, folder):
        return bool(cls._scene_dirs(folder))

    def _load(self, entry):
        d, (ref, right, disp_name, divisor) = entry.info["dir"], entry.info["layout"]
        image = _read_rgb(d / ref)
        H, W = image.shape[:2]
        raw = _read_gray(d / disp_name, np.uint16)
        if raw.shape != (H, W):
            raise FormatError(f"{d / disp_name}: expected {W}x{H} to match {ref}, got "
                              f"{raw.shape[1]}x{raw.shape[0]}")
        disp = raw.astype(np.float32) / np.float32(divisor)
        disp[raw == 0] = np.nan
        meta = {"image_path": str(d / ref), "disparity_path": str(d / disp_name),
                "disparity_scale": divisor, "scene_dir": str(d)}
        if (d / right).is_file():
            meta["image_right_path"] = str(d / right)
        for mask in ("all", "disc", "nonocc"):
            if (d / f"{mask}.png").is_file():
                meta[f"mask_{mask}"] = _read_gray(d / f"{mask}.png") == 255
        if self.focal_px is not None:
            intr = CameraIntrinsics.from_focal(W, H, self.focal_px)
            depth = _disparity_to_depth(disp, self.focal_px, self.baseline_m, self.doffs)
            meta.update(intrinsics_source="given", baseline_m=self.baseline_m, doffs=self.doffs)
        else:
            intr, depth = CameraIntrinsics.from_fov(W, H, side="long"), None
            meta["intrinsics_source"] = "default-fov"
        return DepthSample(entry.name, entry.scene, image, depth, "z", intr, "stereo-gt",
                           disp, meta)


class Middlebury(ConcatDataset):
    """Every Middlebury 2014 and 2001/2003 scene in ``root`` or its subfolders.

    ``root`` may be a folder of scenes of either style, or a folder of such
    folders (``/path/stereo`` with ``middlebury2014Q/`` and
    ``middlebury2001_2003/``).  Truth: see :class:`Middlebury2014` (z-depth,
    metres) and :class:`Middlebury2001` (disparity; depth only if calibrated).

    Parameters
    ----------
    root : str or Path
    focal_px, baseline_m : float, optional
        Passed to :class:`Middlebury2001`.
    name : str, optional

    Raises
    ------
    FormatError
        If no scene is found.
    """

    kind = "middlebury"

    def __init__(self, root, *, focal_px=None, baseline_m=None, name=None):
        root = _require_dir(root, "Middlebury")
        parts = []
        for folder in [root] + _subdirs(root):
            if folder != root and (Middlebury2014._is_scene(folder)
                                   or Middlebury2001._layout(folder) is not None):
                continue  # a scene of root, already read with root
            if Middlebury2014._matches(folder):
                parts.append(Middlebury2014(folder))
            if Middlebury2001._matches(folder):
                parts.append(Middlebury2001(folder, focal_px=focal_px, baseline_m=baseline_m))
        if not parts:
            raise FormatError(f"{root}: no Middlebury 2014 or 2001/2003 scene here or in its "
                              f"subfolders")
        super().__init__(parts, name=name or root.name)

    @classmethod
    def _matches(cls, folder):
        return Middlebury2014._matches(folder) or Middlebury2001._matches(folder)


# ---------------------------------------------------------------------------
# RGB-D
# ---------------------------------------------------------------------------

_COLOR_EXT = (".jpg", ".jpeg", ".png", ".ppm")


def _read_open3d_intrinsics(path):
    """Open3D PinholeCameraIntrinsic JSON (``intrinsic_matrix`` column-major)."""
    try:
        obj = json.loads(Path(path).read_text(encoding="utf-8"))
        m = np.asarray(obj["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T
        return CameraIntrinsics.from_matrix(m, int(obj["width"]), int(obj["height"]))
    except (OSError, ValueError, KeyError, TypeError, InvalidInputError) as exc:
        raise FormatError(f"{path}: expected Open3D camera intrinsics JSON with width, height "
                          f"and a 9-element intrinsic_matrix, got an error: {exc}") from None


def _read_trajectory_log(path):
    """Redwood/Open3D ``trajectory.log``: {frame index: (4, 4) world_from_camera}."""
    try:
        lines = [ln.split() for ln in Path(path).read_text().splitlines() if ln.strip()]
        poses = {}
        for k in range(0, len(lines) - 4, 5):
            poses[int(lines[k][0])] = np.array(lines[k + 1:k + 5], dtype=np.float64)
        return poses
    except (OSError, ValueError) as exc:
        log.info("ignoring unreadable trajectory %s: %s", path, exc)
        return {}


class RGBDFolder(Dataset):
    """Single RGB-D frames with sensor depth (``truth="sensor"``, **z-depth**, metres).

    Layouts recognised in ``root`` and in its subfolders (two levels down):

    - Redwood / Open3D test data: ``color/NNNNN.jpg|png`` + ``depth/NNNNN.png``
      (uint16 mm, 0 unknown).  Intrinsics from an Open3D intrinsics JSON in
      the folder (``camera_primesense.json``), else fx = fy = 525, cx = 319.5,
      cy = 239.5.  One scene per folder (``rgbd/FOLDER``, whatever folder
      the dataset was opened at); ``trajectory.log`` poses, when
      present, go to ``meta["world_from_camera"]``.
    - ``TUM_color.*`` + ``TUM_depth.png``: value / 5000 m; intrinsics
      525 / 525 / 319.5 / 239.5 (TUM's registration default).
    - ``SUN_color.*`` + ``SUN_depth.png``: ``(v >> 3) | (v << 13)`` as
      uint16, / 1000 m; intrinsics 525 / 525 / 319.5 / 239.5 (SUN RGB-D's
      per-frame ``intrinsics.txt`` is not in this layout).
    - ``NYU_color.ppm`` + ``NYU_depth.pgm``: raw Kinect values, little-endian
      despite the PGM header; ``depth = 351.3 / (1092.5 - raw)`` m, raw 2047
      (or a non-positive result) unknown; NYU v2 colour intrinsics.  The raw
      frame is the depth camera's own view, *not registered* to the colour
      image (``meta["registered"]`` is False): its pixels do not line up
      exactly with the colour pixels; use it for smoke tests, not scoring.
    - NYU v2 demo crop: ``images.png`` + ``rawdepth.png`` (uint16 mm, 0 =
      hole) as the depth, the in-filled ``depth.png`` in
      ``meta["depth_filled"]``; fx = 518.858, fy = 519.470,
      cx = 325.582 - 40, cy = 253.736 - 44.

    Intrinsics are scaled to the colour image if its size differs.

    Parameters
    ----------
    root : str or Path
    name : str, optional

    Raises
    ------
    FormatError
        If no layout is found.
    """

    kind = "rgbd"

    def __init__(self, root, *, name=None):
        root = _require_dir(root, "RGB-D")
        name = name or root.name
        entries = []
        for folder in _walk(root, 2):
            rel = folder.relative_to(root).as_posix()
            prefix = name if rel == "." else f"{name}/{rel}"
            entries.extend(self._find(folder, prefix))
        if not entries:
            raise FormatError(
                f"{root}: no RGB-D layout found (color/ + depth/ folders; TUM_/SUN_/NYU_ "
                f"color+depth files; images.png + depth.png) here or two levels below")
        self.root = root
        super().__init__(name, entries)

    @staticmethod
    def _find(folder, prefix):
        files = _listdir(folder)
        out = []
        color_dir, depth_dir = folder / "color", folder / "depth"
        if color_dir.is_dir() and depth_dir.is_dir():
            colors = {Path(f).stem: color_dir / f for f in _listdir(color_dir)
                      if f.lower().endswith(_COLOR_EXT)}
            depths = {Path(f).stem: depth_dir / f for f in _listdir(depth_dir)
                      if f.lower().endswith(".png")}
            intr_json = None
            for f in files:
                if f.lower().endswith(".json") and (folder / f).is_file():
                    try:
                        if "intrinsic_matrix" in json.loads((folder / f).read_text()):
                            intr_json = folder / f
                            break
                    except (OSError, ValueError):
                        continue
            traj = folder / "trajectory.log" if "trajectory.log" in files else None
            for stem in sorted(set(colors) & set(depths)):
                out.append(_Entry(f"{prefix}/{stem}", f"rgbd/{folder.name}",
                                  {"layout": "redwood", "color": colors[stem],
                                   "depth": depths[stem], "intrinsics": intr_json,
                                   "trajectory": traj, "frame": stem}))
        lower = {f.lower(): f for f in files}
        for tag in ("tum", "sun", "nyu"):
            color = next((lower[f] for f in sorted(lower)
                          if f.startswith(f"{tag}_color.") and f.endswith(_COLOR_EXT)), None)
            depth = lower.get(f"{tag}_depth.pgm" if tag == "nyu" else f"{tag}_depth.png")
            if color and depth:
                out.append(_Entry(f"{prefix}/{tag.upper()}", f"rgbd/{folder.name}/{tag.upper()}",
                                  {"layout": tag, "color": folder / color,
                                   "depth": folder / depth}))
        if "images.png" in files and ("rawdepth.png" in files or "depth.png" in files):
            out.append(_Entry(prefix, f"rgbd/{folder.name}",
                              {"layout": "nyu_demo", "color": folder / "images.png",
                               "raw": folder / "rawdepth.png" if "rawdepth.png" in files else None,
                               "filled": folder / "depth.png" if "depth.png" in files else None}))
        return out

    @classmethod
    def _matches(cls, folder):
        """A layout in ``folder`` itself."""
        return bool(cls._find(Path(folder), "x"))

    def _load(self, entry):
        info = entry.info
        layout = info["layout"]
        image = _read_rgb(info["color"])
        H, W = image.shape[:2]
        meta = {"layout": layout, "image_path": str(info["color"]), "registered": True}
        if layout == "redwood":
            raw = _read_gray(info["depth"], np.uint16)
            depth = _u16_to_m(raw, 1000.0)
            if info["intrinsics"] is not None:
                intr = _read_open3d_intrinsics(info["intrinsics"])
                meta["intrinsics_source"] = str(info["intrinsics"])
            else:
                intr = CameraIntrinsics(*_PRIMESENSE_DEFAULT, 640, 480)
                meta["intrinsics_source"] = "primesense-default"
            if info["trajectory"] is not None and info["frame"].isdigit():
                pose = _read_trajectory_log(info["trajectory"]).get(int(info["frame"]))
                if pose is not None:
                    meta["world_from_camera"] = pose
            meta["depth_path"] = str(info["depth"])
        elif layout == "tum":
            depth = _u16_to_m(_read_gray(info["depth"], np.uint16), 5000.0)
            intr = CameraIntrinsics(*_PRIMESENSE_DEFAULT, 640, 480)
            meta["depth_path"] = str(info["depth"])
        elif layout == "sun":
            v = _read_gray(info["depth"], np.uint16)
            v = ((v >> 3) | (v << 13)).astype(np.uint16)
            depth = _u16_to_m(v, 1000.0)
            intr = CameraIntrinsics(*_PRIMESENSE_DEFAULT, 640, 480)
            meta["depth_path"] = str(info["depth"])
        elif layout == "nyu":
            raw = _read_pnm_u16_le(info["depth"]).astype(np.float64)
            with np.errstate(divide="ignore"):
                depth = 351.3 / (1092.5 - raw)
            depth[(raw >= 2047) | ~(depth > 0) | ~np.isfinite(depth)] = np.nan
            depth = depth.astype(np.float32)
            intr = CameraIntrinsics(*_NYU_RGB, 640, 480)
            meta.update(depth_path=str(info["depth"]), registered=False)
        else:  # nyu_demo
            fx, fy, cx, cy = _NYU_RGB
            intr = CameraIntrinsics(fx, fy, cx - 40.0, cy - 44.0, 560, 425)
            filled = None
            if info["filled"] is not None:
                filled = _u16_to_m(_read_gray(info["filled"], np.uint16), 1000.0)
                meta["depth_filled"] = filled
            if info["raw"] is not None:
                depth = _u16_to_m(_read_gray(info["raw"], np.uint16), 1000.0)
                meta["depth_path"] = str(info["raw"])
            else:
                depth = filled
                meta["depth_path"] = str(info["filled"])
        intr = _fit_intrinsics(intr, W, H)
        return DepthSample(entry.name, entry.scene, image, depth, "z", intr, "sensor", None,
                           meta)


def _u16_to_m(raw, per_metre):
    """uint16 depth image -> float32 metres, 0 -> NaN."""
    depth = raw.astype(np.float32) / np.float32(per_metre)
    depth[raw == 0] = np.nan
    return depth


# ---------------------------------------------------------------------------
# KITTI
# ---------------------------------------------------------------------------

def read_kitti_calib(path):
    """A KITTI calibration text file as {key: float64 array} (non-numeric lines skipped).

    Parameters
    ----------
    path : str or Path
        A ``KEY: v1 v2 ...`` text file (``calib_cam_to_cam.txt``, an object
        or odometry ``calib/*.txt``).

    Returns
    -------
    dict of str to ndarray of shape (n,), float64
        The numbers of each line, flat (a projection ``P2`` has 12, row-major
        (3, 4)); lines without a colon or with a non-number are left out.

    Raises
    ------
    FormatError
        If the file cannot be read.
    """
    out = {}
    try:
        text = Path(path).read_text(encoding="utf-8-sig", errors="replace")
    except OSError as exc:
        raise FormatError(f"cannot read KITTI calibration {path}: {exc.strerror or exc}") from None
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            continue
        try:
            out[key.strip()] = np.array([float(v) for v in value.split()], dtype=np.float64)
        except ValueError:
            continue
    return out


def _need(calib, key, size, path):
    v = calib.get(key)
    if v is None or v.size != size:
        raise FormatError(f"{path}: expected {key} with {size} numbers, got "
                          f"{None if v is None else v.size}; is this a KITTI calibration file?")
    return v


def _rt4(R, t):
    m = np.eye(4)
    m[:3, :3] = np.asarray(R).reshape(3, 3)
    m[:3, 3] = np.asarray(t).reshape(3)
    return m


def _project_sparse_depth(points, P, cam_from_velo, width, height):
    """Nearest-point z-depth image (float32, NaN empty) of Velodyne points."""
    X = np.c_[points[:, :3].astype(np.float64), np.ones(len(points))]
    cam = X @ cam_from_velo.T
    uvw = cam @ P.T
    z = uvw[:, 2]
    ok = np.isfinite(z) & (z > 0)
    u = uvw[ok, 0] / z[ok]
    v = uvw[ok, 1] / z[ok]
    z = z[ok]
    # Pixel centres at integer coordinates (Bouguet/KITTI convention): round.
    inb = (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)
    c = np.clip(np.rint(u[inb]).astype(np.int64), 0, width - 1)
    r = np.clip(np.rint(v[inb]).astype(np.int64), 0, height - 1)
    z = z[inb]
    flat = r * width + c
    order = np.lexsort((z, flat))
    flat, z = flat[order], z[order]
    first = np.ones(len(flat), dtype=bool)
    first[1:] = flat[1:] != flat[:-1]
    depth = np.full(width * height, np.nan, dtype=np.float32)
    depth[flat[first]] = z[first]
    return depth.reshape(height, width), int(inb.sum())


class KITTI(Dataset):
    """KITTI colour frames with Velodyne depth (``truth="laser"``, **z-depth**, metres).

    The point cloud of each frame is projected into the colour camera: a
    sparse depth map at image resolution, where each pixel takes the nearest
    point (smallest z) rounded to it and pixels without a point are NaN.  z is
    along the optical axis of the rectified camera (``R_rect`` applied).

    Layouts:

    - raw: ``DRIVE/image_02/data/*.png`` + ``DRIVE/velodyne_points/data/*.bin``,
      with ``calib_cam_to_cam.txt`` (``R_rect_00``, ``P_rect_02``) and
      ``calib_velo_to_cam.txt`` (``R``, ``T``) in ``DRIVE`` or up to two
      folders above (the date folder).  Scene = the drive.
    - object detection: ``image_2/NNNNNN.png`` + ``velodyne/NNNNNN.bin`` +
      ``calib/NNNNNN.txt`` (``P2``, ``R0_rect``, ``Tr_velo_to_cam``).
      Scene = the frame (the drive of a frame is not in this layout).

    Intrinsics are ``P[:, :3]`` of the rectified camera.  ``.bin`` files are
    float32 (x, y, z, reflectance) rows.

    Parameters
    ----------
    root : str or Path
        Searched up to three levels down.
    camera : {2, 3}, optional
        Left (2, default) or right (3) colour camera.
    name : str, optional

    Raises
    ------
    FormatError
        If no layout is found, or a calibration file is missing or malformed.
    """

    kind = "kitti"

    def __init__(self, root, *, camera=2, name=None):
        root = _require_dir(root, "KITTI")
        if camera not in (2, 3):
            raise InvalidInputError(f"camera must be 2 or 3 (the colour cameras), got {camera}")
        self.root, self.camera = root, camera
        name = name or root.name
        entries = []
        for d in _walk(root, 3):
            entries.extend(self._find(d, camera, name, root))
        if not entries:
            raise FormatError(
                f"{root}: no KITTI layout found (image_0{camera}/data + velodyne_points/data, "
                f"or image_{camera} + velodyne + calib) here or three levels below")
        super().__init__(name, entries)

    @staticmethod
    def _find(d, camera, name, root):
        out = []
        img_dir = d / f"image_0{camera}" / "data"
        velo_dir = d / "velodyne_points" / "data"
        if img_dir.is_dir() and velo_dir.is_dir():
            drive = re.sub(r"_(sync|extract)$", "", d.name)
            rel = d.relative_to(root).as_posix()
            prefix = name if rel == "." else f"{name}/{rel}"
            for f in _listdir(img_dir):
                stem = Path(f).stem
                if f.lower().endswith(".png") and (velo_dir / f"{stem}.bin").is_file():
                    out.append(_Entry(f"{prefix}/{stem}", f"kitti/{drive}",
                                      {"layout": "raw", "image": img_dir / f,
                                       "velo": velo_dir / f"{stem}.bin", "drive": d}))
        img_dir, velo_dir, calib_dir = d / f"image_{camera}", d / "velodyne", d / "calib"
        if img_dir.is_dir() and velo_dir.is_dir() and calib_dir.is_dir():
            rel = d.relative_to(root).as_posix()
            prefix = name if rel == "." else f"{name}/{rel}"
            for f in _listdir(img_dir):
                stem = Path(f).stem
                if (f.lower().endswith(".png") and (velo_dir / f"{stem}.bin").is_file()
                        and (calib_dir / f"{stem}.txt").is_file()):
                    out.append(_Entry(f"{prefix}/{stem}", f"kitti-object/{prefix}/{stem}",
                                      {"layout": "object", "image": img_dir / f,
                                       "velo": velo_dir / f"{stem}.bin",
                                       "calib": calib_dir / f"{stem}.txt"}))
        return out

    @classmethod
    def _matches(cls, folder):
        """A drive or object-detection folder, or a folder of drives (a date folder)."""
        return any(cls._find(d, 2, "x", Path(folder)) for d in _walk(folder, 1))

    def _calib(self, entry):
        info = entry.info
        cam = self.camera
        if info["layout"] == "object":
            path = info["calib"]
            c = read_kitti_calib(path)
            P = _need(c, f"P{cam}", 12, path).reshape(3, 4)
            R = _rt4(_need(c, "R0_rect", 9, path), np.zeros(3))
            Tr = np.vstack([_need(c, "Tr_velo_to_cam", 12, path).reshape(3, 4), [0, 0, 0, 1]])
            return P, R @ Tr, None
        drive = info["drive"]
        found = {}
        for folder in (drive, drive.parent, drive.parent.parent):
            for fn in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
                if fn not in found and (folder / fn).is_file():
                    found[fn] = folder / fn
        if len(found) < 2:
            raise FormatError(f"{drive}: KITTI raw data needs calib_cam_to_cam.txt and "
                              f"calib_velo_to_cam.txt in the drive folder or up to two folders "
                              f"above; found {sorted(found)}; extract the calibration archive")
        cc = read_kitti_calib(found["calib_cam_to_cam.txt"])
        vc = read_kitti_calib(found["calib_velo_to_cam.txt"])
        P = _need(cc, f"P_rect_0{cam}", 12, found["calib_cam_to_cam.txt"]).reshape(3, 4)
        R = _rt4(_need(cc, "R_rect_00", 9, found["calib_cam_to_cam.txt"]), np.zeros(3))
        Tr = _rt4(_need(vc, "R", 9, found["calib_velo_to_cam.txt"]),
                  _need(vc, "T", 3, found["calib_velo_to_cam.txt"]))
        return P, R @ Tr, found

    def _load(self, entry):
        info = entry.info
        image = _read_rgb(info["image"])
        H, W = image.shape[:2]
        P, cam_from_velo, found = self._calib(entry)
        try:
            raw = np.fromfile(info["velo"], dtype="<f4")
        except OSError as exc:
            raise FormatError(f"cannot read {info['velo']}: {exc.strerror or exc}") from None
        if raw.size % 4:
            raise FormatError(f"{info['velo']}: expected float32 (x, y, z, reflectance) rows, "
                              f"got {raw.size} floats (not a multiple of 4); file truncated?")
        points = raw.reshape(-1, 4)
        depth, n_in = _project_sparse_depth(points, P, cam_from_velo, W, H)
        intr = CameraIntrinsics.from_matrix(P[:, :3], W, H)
        meta = {"layout": info["layout"], "image_path": str(info["image"]),
                "velodyne_path": str(info["velo"]), "points": len(points),
                "points_in_image": n_in, "P": P, "rect_from_velo": cam_from_velo}
        return DepthSample(entry.name, entry.scene, image, depth, "z", intr, "laser", None, meta)


# ---------------------------------------------------------------------------
# make3d synth
# ---------------------------------------------------------------------------

def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        raise InvalidInputError(f"synth metadata must be finite JSON numbers, got {obj}")
    return obj


def _json_text(obj):
    try:
        return json.dumps(_jsonable(obj), indent=1, sort_keys=True, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"synth metadata must be JSON-serialisable: {exc}") from None


def _write_json(path, obj):
    text = _json_text(obj)
    with atomic_write(path, "w") as fh:
        fh.write(text)


def write_synth_index(folder, *, world, count, **extra):
    """Write ``folder/dataset.json`` of a make3d synth dataset (see the module docstring).

    Parameters
    ----------
    folder : str or Path
        Existing folder.
    world : str or dict
        The world's name or description (JSON-serialisable).
    count : int
        Number of samples ``000000 .. count-1``.
    **extra
        More JSON-serialisable keys (e.g. ``seed``, ``make3d`` version).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    InvalidInputError
        If ``count`` is negative or the metadata is not JSON.
    FormatError
        If the folder is missing or not writable.
    """
    if int(count) != count or count < 0:
        raise InvalidInputError(f"count must be a non-negative integer, got {count!r}")
    path = Path(folder) / "dataset.json"
    _write_json(path, {**extra, "format": SYNTH_FORMAT, "version": SYNTH_VERSION,
                       "world": world, "count": int(count)})
    return path


def _write_png(path, arr):
    """An (H, W, 3) uint8 RGB or (H, W) uint16 PNG, atomically.

    OpenCV's encoder at compression 1 is five times faster than Pillow's
    default, and the files are about 15 % larger.
    """
    import cv2

    img = arr[..., ::-1] if arr.ndim == 3 else arr  # OpenCV wants BGR
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:  # pragma: no cover - cv2 encodes any uint8/uint16 array
        raise FormatError(f"cannot encode {path}")
    with atomic_write(path) as fh:
        fh.write(buf.tobytes())


def _write_extra(path, arr):
    """An optional sample file by its suffix: 8-bit RGB or 16-bit PNG, or .npy."""
    arr = np.asarray(arr)
    name = path.name
    if name.endswith(".npy"):
        with atomic_write(path) as fh:
            np.save(fh, arr.astype(np.float32) if arr.dtype.kind == "f" else arr, allow_pickle=False)
    elif name.endswith(".png") and ((arr.ndim == 3 and arr.shape[2] == 3 and arr.dtype == np.uint8)
                                    or (arr.ndim == 2 and arr.dtype == np.uint16)):
        _write_png(path, arr)
    else:
        raise InvalidInputError(f"extra file {name}: need .npy, an (H, W, 3) uint8 or an (H, W) "
                                f"uint16 .png, got {arr.shape} {arr.dtype}")


def write_synth_sample(folder, index, image, depth, intrinsics, meta=None, extras=None):
    """Write one sample of a make3d synth dataset (PNG, depth .npy, extras, then JSON).

    Parameters
    ----------
    folder : str or Path
        Existing folder.
    index : int
        Sample number, 0 .. 999999 (file names ``NNNNNN.*``).
    image : ndarray of shape (H, W, 3)
        RGB, float in [0, 1] or uint8; stored as 8-bit PNG.
    depth : ndarray of shape (H, W)
        z-depth in metres, NaN unknown; stored as float32.
    intrinsics : CameraIntrinsics
        Of the image (W x H).
    meta : dict, optional
        ``scene`` (str, default ``"synth/NNNNNN"``), ``world_from_camera``
        ((4, 4), default identity), ``labels`` (dict, default empty), and any
        other JSON-serialisable keys.
    extras : dict, optional
        Optional files, ``{"depth.png": uint16 array, "right.png": uint8 RGB,
        "right.depth.npy": float array, ...}``: the key is the file name after
        ``NNNNNN.``; the format follows from it (see the module docstring).
        Their names go into the JSON under ``"files"``.

    Returns
    -------
    dict
        Paths written: ``image``, ``depth``, ``json`` and one per extra.

    Raises
    ------
    InvalidInputError
        On a wrong shape or dtype, an image out of [0, 1], intrinsics of
        another size, or metadata that is not JSON.
    FormatError
        If the folder is missing or not writable.
    """

    meta = dict(meta or {})
    try:
        index = operator.index(index)
    except TypeError:
        raise InvalidInputError(f"index must be an integer, got {index!r}") from None
    if not 0 <= index <= 999999:
        raise InvalidInputError(f"index must be in 0..999999, got {index}")
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InvalidInputError(f"image must be (H, W, 3) RGB, got shape {img.shape}")
    if img.dtype == np.uint8:
        img8 = img
    elif np.issubdtype(img.dtype, np.floating):
        img = np.clip(check_image_values(img, "image"), 0.0, 1.0)
        img8 = np.rint(img * 255.0).astype(np.uint8)
    else:
        raise InvalidInputError(f"image must be uint8 or float in [0, 1], got {img.dtype}")
    H, W = img.shape[:2]
    dep = np.asarray(depth)
    if dep.shape != (H, W) or not np.issubdtype(dep.dtype, np.floating):
        raise InvalidInputError(f"depth must be float (H, W) = {(H, W)} like the image, got "
                                f"{dep.shape} {dep.dtype}")
    if (intrinsics.width, intrinsics.height) != (W, H):
        raise InvalidInputError(
            f"intrinsics are for {intrinsics.width}x{intrinsics.height} but the image is "
            f"{W}x{H}; pass scale_intrinsics(intr, {W}, {H})")
    pose = np.asarray(meta.pop("world_from_camera", np.eye(4)), dtype=np.float64)
    if pose.shape != (4, 4):
        raise InvalidInputError(f"world_from_camera must be (4, 4), got {pose.shape}")
    extras = dict(extras or {})
    for key in extras:
        if not re.fullmatch(r"[a-z0-9]+(\.[a-z0-9]+)*\.(png|npy)", key) or key in ("png", "json",
                                                                                "depth.npy"):
            raise InvalidInputError(f"extra file name {key!r} must look like 'right.png' or "
                                    f"'view01.depth.npy'")
    record = {**meta, "K": intrinsics.K, "width": W, "height": H, "world_from_camera": pose,
              "scene": str(meta.get("scene", f"synth/{index:06d}")),
              "labels": meta.get("labels", {})}
    folder = Path(folder)
    stem = f"{index:06d}"
    if extras:
        record["files"] = sorted(f"{stem}.{k}" for k in extras)
    paths = {"image": folder / f"{stem}.png", "depth": folder / f"{stem}.depth.npy",
             "json": folder / f"{stem}.json"}
    record_text = _json_text(record)  # fail before writing anything
    _write_png(paths["image"], img8)
    with atomic_write(paths["depth"]) as fh:
        np.save(fh, dep.astype(np.float32), allow_pickle=False)
    for key, arr in sorted(extras.items()):
        paths[key] = folder / f"{stem}.{key}"
        _write_extra(paths[key], arr)
    with atomic_write(paths["json"], "w") as fh:  # last: marks the sample complete
        fh.write(record_text)
    return paths


def complete_synth_samples(names):
    """Stems (``"000012"``) of the whole samples of a synth folder, given its file ``names``:
    the JSON, which :func:`write_synth_sample` writes last, with the photo and depth it
    describes.

    Examples
    --------
    >>> sorted(complete_synth_samples(["000000.json", "000000.png", "000000.depth.npy",
    ...                                "000001.json", "000001.png"]))
    ['000000']
    """
    names = set(names)
    return {m.group(1) for m in (re.fullmatch(r"(\d{6})\.json", f) for f in names)
            if m and {f"{m.group(1)}.png", f"{m.group(1)}.depth.npy"} <= names}


class Synth(Dataset):
    """A make3d synth folder (format in the module docstring).

    Truth is **z-depth** in metres (``truth="synthetic"``), NaN unknown, at
    image resolution.  ``meta`` has ``world_from_camera`` ((4, 4) float64),
    ``labels`` (dict), ``world`` (from ``dataset.json``) and any other keys
    of the sample's JSON.

    Parameters
    ----------
    root : str or Path
    name : str, optional

    Raises
    ------
    FormatError
        If ``dataset.json`` is missing, of another format or a newer version,
        or the samples found do not match its ``count``.
    """

    kind = "synth"

    def __init__(self, root, *, name=None):
        root = _require_dir(root, "synth")
        self.root = root
        index_path = root / "dataset.json"
        try:
            header = json.loads(index_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FormatError(f"{root} has no dataset.json, so it is not a make3d synth "
                              f"dataset; give a folder written by make3d synth (or another "
                              f"dataset kind, e.g. middlebury: or rgbd:)") from None
        except (OSError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise FormatError(f"{index_path}: cannot read it ({why}); is this a folder "
                              f"written by make3d synth?") from None
        if not isinstance(header, dict) or header.get("format") != SYNTH_FORMAT:
            raise FormatError(f"{index_path}: expected format {SYNTH_FORMAT!r}, got "
                              f"{header.get('format') if isinstance(header, dict) else header!r}")
        version = header.get("version")
        if version != SYNTH_VERSION:
            raise FormatError(f"{index_path}: synth format version {version!r}, this make3d "
                              f"reads version {SYNTH_VERSION}; upgrade make3d or re-run synth")
        self.header = header
        names = _listdir(root)
        stems = sorted(Path(f).stem for f in names if re.fullmatch(r"\d{6}\.json", f))
        whole = complete_synth_samples(names)
        count = header.get("count")
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            raise FormatError(f"{index_path}: count {count!r} is not a number of samples; "
                              f"re-run make3d synth")
        if count != len(stems):
            state = ("is incomplete (an interrupted run?): finish it with make3d synth "
                     "--resume" if len(stems) < count else "holds samples it does not list")
            raise FormatError(f"{index_path} says count={count} but {len(stems)} samples "
                              f"were found; the dataset {state}")
        name = name or root.name
        entries = []
        for s in stems:
            # a damaged sample fails alone, when it is read (the others are still used)
            info = {"stem": s}
            scene = f"synth/{s}"
            if s not in whole:
                info["error"] = (f"{root / s}: the sample has a .json but no .png or "
                                 f".depth.npy; make3d synth --resume renders it again")
            else:
                try:
                    scene = str(json.loads((root / f"{s}.json").read_text(encoding="utf-8"))
                                .get("scene", scene))
                except (OSError, ValueError, AttributeError) as exc:
                    info["error"] = (f"{root / (s + '.json')}: unreadable sample JSON ({exc}); "
                                     f"remove the sample's files and run make3d synth "
                                     f"--resume")
            entries.append(_Entry(f"{name}/{s}", scene, info))
        super().__init__(name, entries)

    @classmethod
    def _matches(cls, folder):
        try:
            return json.loads((Path(folder) / "dataset.json").read_text()).get(
                "format") == SYNTH_FORMAT
        except (OSError, ValueError, AttributeError):
            return False

    def _load(self, entry):
        if "error" in entry.info:
            raise FormatError(entry.info["error"])
        s = entry.info["stem"]
        root = self.root
        jpath = root / f"{s}.json"
        try:
            rec = json.loads(jpath.read_text(encoding="utf-8"))
            K = np.asarray(rec["K"], dtype=np.float64)
            intr = CameraIntrinsics.from_matrix(K, int(rec["width"]), int(rec["height"]))
            pose = np.asarray(rec.get("world_from_camera", np.eye(4)), dtype=np.float64)
        except (OSError, ValueError, KeyError, TypeError, InvalidInputError) as exc:
            raise FormatError(f"{jpath}: expected K (3x3), width, height and "
                              f"world_from_camera (4x4): {exc}") from None
        image = _read_rgb(root / f"{s}.png")
        depth = _load_synth_depth(root / f"{s}.depth.npy")
        H, W = image.shape[:2]
        if depth.shape != (H, W) or (intr.width, intr.height) != (W, H):
            raise FormatError(f"{root}/{s}: image {W}x{H}, depth {depth.shape} and intrinsics "
                              f"{intr.width}x{intr.height} must agree; re-run make3d synth")
        meta = {k: v for k, v in rec.items() if k not in ("K", "width", "height")}
        meta.update(world_from_camera=pose, labels=rec.get("labels", {}),
                    world=self.header.get("world"), image_path=str(root / f"{s}.png"))
        labels = meta["labels"] if isinstance(meta["labels"], dict) else {}
        seg_path = root / f"{s}.seg.png"
        if labels.get("background") == "sky" and seg_path.is_file():
            seg = _read_gray(seg_path, np.uint16)
            if seg.shape != (H, W):
                raise FormatError(f"{seg_path}: {seg.shape[::-1]} but the image is {W}x{H}")
            meta["sky"] = seg == 0
        disparity = None
        stereo = rec.get("stereo")
        right_path = root / f"{s}.right.png"
        if isinstance(stereo, dict) and right_path.is_file():
            disparity, meta["mask_nonocc"] = _synth_disparity(
                depth, root / f"{s}.right.depth.npy", intr.fx, stereo.get("baseline_m"))
            meta.update(image_right_path=str(right_path),
                        stereo_baseline_m=float(stereo["baseline_m"]))
        return DepthSample(entry.name, entry.scene, image, depth.astype(np.float32), "z", intr,
                           "synthetic", disparity, meta)


def _load_synth_depth(path):
    """A synth sample's ``NNNNNN[.right].depth.npy``: a 2-D array of numbers.

    Raises
    ------
    FormatError
        One line naming the file, if it is missing, not NumPy data (never with
        numpy's hint to unpickle it) or not a 2-D numeric array.
    """
    fix = "re-run the `make3d synth` command that made this folder"
    depth = load_numpy(path, "depth array", fix, missing_fix=fix)
    if not isinstance(depth, np.ndarray):  # an .npz archive under a .npy name
        depth.close()
        raise FormatError(f"{path} is not a valid depth array (an .npz archive, not one "
                          f".npy array); {fix}")
    if depth.ndim != 2 or depth.dtype.kind not in "biuf":
        raise FormatError(f"{path} is not a valid depth array ({depth.dtype} of shape "
                          f"{depth.shape}, not a 2-D array of numbers); {fix}")
    return depth


def _synth_disparity(depth, right_depth_path, fx, baseline_m):
    """True disparity of a synthetic rectified pair and its non-occluded mask.

    ``d = fx * baseline_m / z`` (the right camera has the same K, so there
    is no disparity offset).  A left pixel is non-occluded when the right
    view sees the same surface there: the right view's own disparity,
    interpolated at ``col - d``, agrees within 1 px (Middlebury's
    ``mask0nocc`` in spirit).
    """
    try:
        b = float(baseline_m)
    except (ValueError, TypeError) as exc:
        raise FormatError(f"{right_depth_path}: the stereo baseline {baseline_m!r} of a "
                          f"stereo sample is not a number ({exc}); re-run make3d synth") from None
    zr = _load_synth_depth(right_depth_path)
    if not b > 0 or zr.shape != depth.shape:
        raise FormatError(f"{right_depth_path}: baseline {baseline_m!r} m and depth "
                          f"{zr.shape} do not fit the left view {depth.shape}")
    with np.errstate(divide="ignore", invalid="ignore"):
        d = (fx * b / depth).astype(np.float32)
        dr = fx * b / zr.astype(np.float64)
    H, W = depth.shape
    xr = np.arange(W)[None, :] - np.nan_to_num(d, nan=-1e9)
    inside = (xr >= 0) & (xr <= W - 1)
    x0 = np.clip(np.floor(xr), 0, W - 2).astype(np.int64)
    t = np.clip(xr - x0, 0.0, 1.0)
    rows = np.arange(H)[:, None]
    with np.errstate(invalid="ignore"):
        at = (1 - t) * dr[rows, x0] + t * dr[rows, x0 + 1]
        nonocc = inside & np.isfinite(d) & (np.abs(at - d) <= 1.0)
    return d, nonocc


def has_stereo_pair(sample):
    """Whether :func:`stereo_pair` gives a pair for this sample (without reading it).

    Parameters
    ----------
    sample : DepthSample

    Returns
    -------
    bool
        True when the sample has a right view's path, a disparity and a
        calibration (``meta["calib"]`` or ``meta["stereo_baseline_m"]``).
    """
    return (sample.meta.get("image_right_path") is not None and sample.disparity is not None
            and ("calib" in sample.meta or "stereo_baseline_m" in sample.meta))


def stereo_pair(sample):
    """The rectified pair of a sample that has one, with its metric calibration.

    Middlebury 2014 scenes (``calib.txt``) and ``make3d synth --stereo``
    samples have one; other samples (and Middlebury 2001/2003, which have no
    metric calibration) give None.

    Parameters
    ----------
    sample : DepthSample

    Returns
    -------
    tuple (left, right, calib) or None
        ``left`` is ``sample.image`` and ``right`` the other view, (H, W, 3)
        float32 RGB in [0, 1]; ``calib`` a
        :class:`make3d.core.stereo.StereoCalib` of the left view with
        ``ndisp`` set (Middlebury's, or the true disparity's maximum plus 10 %
        rounded up to 16 for synthetic pairs).

    Raises
    ------
    FormatError
        If the right image cannot be read or its size differs.
    """
    from make3d.core.stereo import StereoCalib

    if not has_stereo_pair(sample):
        return None
    rp = sample.meta["image_right_path"]
    left = sample.image
    H, W = left.shape[:2]
    if "calib" in sample.meta:
        calib = StereoCalib.from_middlebury(sample.meta["calib"], W, H)
    else:
        k = sample.intrinsics
        top = np.nanmax(sample.disparity) if np.isfinite(sample.disparity).any() else 16.0
        calib = StereoCalib(k.fx, k.fy, k.cx, k.cy, float(sample.meta["stereo_baseline_m"]),
                            W, H, 0.0, int(16 * math.ceil(1.1 * float(top) / 16)))
    right = _read_rgb(rp)
    if right.shape != left.shape:
        raise FormatError(f"{rp}: the right view is {right.shape[1]}x{right.shape[0]}, the "
                          f"left {W}x{H}")
    return left, right, calib


def stereo_training_case(sample, grid_shape, settings):
    """The terms of Eq. 3.2 of a sample that is a metric stereo pair with true depth.

    :func:`stereo_pair` and the true z-depth through
    :func:`make3d.core.stereo.fusion_case`: what ``make3d train`` learns the
    stereo weight from.

    Parameters
    ----------
    sample : DepthSample
    grid_shape : tuple of int
        The point-wise model's patch grid.
    settings : dict
        Model settings.

    Returns
    -------
    make3d.core.stereo.FusionCase or None
        None if the sample has no pair or no true depth.
    """
    from make3d.core.camera import range_to_z
    from make3d.core.stereo import fusion_case

    pair = stereo_pair(sample) if sample.depth is not None else None
    if pair is None:
        return None
    z = sample.depth if sample.depth_kind == "z" else range_to_z(sample.depth,
                                                                  sample.intrinsics)
    return fusion_case(*pair, z, grid_shape, settings=settings)


# ---------------------------------------------------------------------------
# Opening and splitting
# ---------------------------------------------------------------------------

#: Dataset kind -> reader class, for ``open_dataset("KIND:DIR")`` and the CLI.
DATASET_KINDS = {
    "make3d": Make3D,
    "middlebury": Middlebury,
    "middlebury2014": Middlebury2014,
    "middlebury2001": Middlebury2001,
    "rgbd": RGBDFolder,
    "kitti": KITTI,
    "synth": Synth,
}

# Layouts tried on plain folders, in order; each ``_matches`` says whether a
# folder is that dataset's root (otherwise the subfolders are tried).
_DETECT = ("synth", "middlebury2014", "middlebury2001", "kitti", "make3d", "rgbd")
_DETECT_DEPTH = 3


def _detect(folder, depth):
    found = [DATASET_KINDS[k](folder) for k in _DETECT if DATASET_KINDS[k]._matches(folder)]
    if len(found) == 1:
        return found[0]
    if found:
        return ConcatDataset(found, name=folder.name)
    if depth <= 0:
        return None
    parts = [ds for d in _subdirs(folder) if (ds := _detect(d, depth - 1)) is not None]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else ConcatDataset(parts, name=folder.name)


def open_dataset(spec):
    """Open a dataset from ``"KIND:DIR"`` or a folder whose layout is detected.

    Parameters
    ----------
    spec : str or Path
        ``"make3d:DIR"``, ``"middlebury:DIR"``, ``"middlebury2014:DIR"``,
        ``"middlebury2001:DIR"``, ``"rgbd:DIR"``, ``"kitti:DIR"``,
        ``"synth:DIR"``, or a plain ``DIR``.  A plain folder is matched
        against the layouts (synth, Middlebury 2014 and 2001/2003, KITTI,
        Make3D, RGB-D); a folder of several datasets (e.g. one with
        ``middlebury2014Q/`` and ``middlebury2001_2003/``) gives a
        :class:`ConcatDataset` (subfolders are searched three levels down).

    Returns
    -------
    Dataset

    Raises
    ------
    FormatError
        If the folder does not exist, or no layout is recognised (the message
        names the folder and the layouts tried), or the named kind's reader
        finds nothing.
    InvalidInputError
        If ``KIND`` is not one of :data:`DATASET_KINDS`, or no folder is named.
    """
    text = os.fspath(spec)
    kind, sep, rest = text.partition(":")
    if not (rest if sep and len(kind) > 1 else text).strip():   # "" would be the current folder
        raise InvalidInputError(f"dataset {text!r} names no folder; give KIND:DIR or a "
                                f"folder, e.g. synth:data/outdoor")
    if sep and len(kind) > 1 and not Path(text).exists():
        if kind not in DATASET_KINDS:
            raise InvalidInputError(f"unknown dataset kind {kind!r} in {text!r}; expected one "
                                    f"of {', '.join(DATASET_KINDS)} (or a plain folder)")
        return DATASET_KINDS[kind](Path(rest))
    folder = Path(text)
    if not folder.is_dir():
        raise FormatError(f"dataset folder {folder} does not exist or is not a folder; "
                          f"check the path")
    ds = _detect(folder, _DETECT_DEPTH)
    if ds is None:
        raise FormatError(
            f"{folder}: no dataset layout recognised (tried {', '.join(_DETECT)}, "
            f"{_DETECT_DEPTH} levels "
            f"down); see make3d.io.datasets for the layouts, or pass KIND:DIR to use one reader")
    return ds


def split_by_scene(dataset, test_fraction=0.25, *, rng=None):
    """Split a dataset into train and test parts with no scene in both.

    Whole scenes (``DepthSample.scene``) are drawn at random into the test
    part until it holds at least ``test_fraction`` of the samples; at least
    one scene goes to each part.

    Parameters
    ----------
    dataset : Dataset
    test_fraction : float, optional
        In (0, 1).
    rng : int or numpy.random.Generator, optional

    Returns
    -------
    train, test : Subset
        Indices in ascending order.

    Raises
    ------
    InvalidInputError
        If ``test_fraction`` is not in (0, 1) or the dataset has fewer than two scenes.
    """
    if not 0 < test_fraction < 1:
        raise InvalidInputError(f"test_fraction must be in (0, 1), got {test_fraction}")
    scenes = np.asarray(dataset.scenes, dtype=object)
    unique, inverse, counts = np.unique(scenes.astype(str), return_inverse=True,
                                        return_counts=True)
    if len(unique) < 2:
        raise InvalidInputError(f"{dataset.name} has {len(unique)} scene(s); a split on "
                                f"disjoint scenes needs at least two")
    rng = np.random.default_rng(rng)
    order = rng.permutation(len(unique))
    need = test_fraction * len(scenes)
    cum = np.cumsum(counts[order])
    n_test = int(np.searchsorted(cum, need) + 1)
    n_test = min(max(n_test, 1), len(unique) - 1)
    is_test = np.zeros(len(unique), dtype=bool)
    is_test[order[:n_test]] = True
    test_mask = is_test[inverse]
    return (Subset(dataset, np.flatnonzero(~test_mask).tolist(), name=f"{dataset.name}:train"),
            Subset(dataset, np.flatnonzero(test_mask).tolist(), name=f"{dataset.name}:test"))


def leave_scene_out(dataset):
    """Leave-one-scene-out folds.

    Parameters
    ----------
    dataset : Dataset

    Returns
    -------
    iterator of (scene, train, test)
        One fold per scene, sorted by scene: ``test`` (a :class:`Subset`)
        holds the samples of ``scene``, ``train`` all others.

    Raises
    ------
    InvalidInputError
        If the dataset has fewer than two scenes.
    """
    scenes = np.asarray([str(s) for s in dataset.scenes], dtype=object)
    unique = sorted(set(scenes.tolist()))
    if len(unique) < 2:
        raise InvalidInputError(f"{dataset.name} has {len(unique)} scene(s); leave-scene-out "
                                f"needs at least two")

    def folds():
        for s in unique:
            m = scenes == s
            yield (s, Subset(dataset, np.flatnonzero(~m).tolist(), name=f"{dataset.name}:-{s}"),
                   Subset(dataset, np.flatnonzero(m).tolist(), name=f"{dataset.name}:{s}"))

    return folds()
