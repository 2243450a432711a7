"""Portable Float Map (PFM) files: float32 images, as Middlebury ships disparities.

The format is a text header and raw float32 samples::

    PF|Pf          "PF" = 3 channels (RGB), "Pf" = 1 channel
    W H            width and height in pixels
    scale          non-zero; a negative scale means little-endian samples,
                   a positive one big-endian.  Its magnitude is not applied
                   (Middlebury writes -1 or a nominal factor and ignores it).
    <W*H*C float32 samples, rows stored bottom-to-top>

:func:`read_pfm` returns rows top-to-bottom, in native byte order; ``inf``
(Middlebury's "unknown") and NaN are kept as they are.
"""

import re

import numpy as np

from make3d.errors import FormatError, InvalidInputError
from make3d.io.atomic import atomic_write

__all__ = ["read_pfm", "write_pfm"]

# Magic, width, height, scale, then exactly one whitespace byte before the data.
_HEADER = re.compile(rb"\A(P[Ff])\s+(\d+)\s+(\d+)\s+([-+]?[0-9.]+(?:[eE][-+]?\d+)?)\s")
_MAX_HEADER = 256


def read_pfm(path):
    """Read a PFM file.

    Parameters
    ----------
    path : str or Path
        The ``.pfm`` file.

    Returns
    -------
    array : ndarray of shape (H, W) or (H, W, 3), float32
        Samples with row 0 at the top of the image; native byte order.
        ``inf`` and NaN are kept (Middlebury marks unknown disparity with ``inf``).

    Raises
    ------
    FormatError
        If the file cannot be opened, the header is not a PFM header, or the
        file holds fewer samples than the header announces.

    Examples
    --------
    >>> import tempfile, os
    >>> import numpy as np
    >>> from make3d.io.pfm import read_pfm, write_pfm
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     write_pfm(os.path.join(tmp, "d.pfm"), np.array([[1.0, np.inf]], dtype=np.float32))
    ...     read_pfm(os.path.join(tmp, "d.pfm"))
    array([[ 1., inf]], dtype=float32)
    """
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise FormatError(f"cannot read PFM file {path}: {exc.strerror or exc}") from None
    m = _HEADER.match(data[:_MAX_HEADER])
    if m is None:
        head = data[:16]
        raise FormatError(
            f"{path} is not a PFM file: expected a header 'PF' or 'Pf', then width, height "
            f"and a non-zero scale, got {head!r}; check that the file is a PFM and not "
            f"truncated or a PNG/PGM")
    magic, w, h, scale = m.groups()
    width, height = int(w), int(h)
    try:
        scale = float(scale)
    except ValueError:
        scale = 0.0
    if width < 1 or height < 1 or not np.isfinite(scale) or scale == 0.0:
        raise FormatError(
            f"{path}: PFM header must give a positive size and a non-zero scale, got "
            f"width={width}, height={height}, scale={m.group(4).decode(errors='replace')}")
    channels = 3 if magic == b"PF" else 1
    count = width * height * channels
    offset = m.end()
    if len(data) - offset < 4 * count:
        raise FormatError(
            f"{path}: PFM file is truncated: header says {width}x{height}x{channels} float32 "
            f"({4 * count} bytes of samples), found {len(data) - offset} bytes; "
            f"re-download or re-write the file")
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    arr = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    shape = (height, width) if channels == 1 else (height, width, 3)
    arr = arr.reshape(shape)[::-1]
    return np.ascontiguousarray(arr, dtype=np.float32)


def write_pfm(path, array):
    """Write a float image as a little-endian PFM file, atomically.

    Parameters
    ----------
    path : str or Path
        Target file; it is replaced only once the whole file has been written.
    array : array_like of shape (H, W) or (H, W, 3)
        Real values (any float or integer dtype; stored as float32).  Row 0 is
        the top of the image.  ``inf`` and NaN are written as they are.

    Raises
    ------
    InvalidInputError
        If ``array`` is not 2-D or 3-channel 3-D, is empty, or is not real numbers.
    FormatError
        If the folder of ``path`` does not exist or is not writable.
    """
    arr = np.asarray(array)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise InvalidInputError(
            f"PFM holds (H, W) or (H, W, 3) arrays, got shape {arr.shape}; "
            f"pass one channel or an RGB image")
    if arr.size == 0:
        raise InvalidInputError(f"cannot write an empty array to PFM, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
            or arr.dtype == np.bool_):
        raise InvalidInputError(
            f"PFM stores real numbers, got dtype {arr.dtype}; convert to float32 first")
    height, width = arr.shape[:2]
    magic = b"PF" if arr.ndim == 3 else b"Pf"
    header = magic + b"\n" + f"{width} {height}\n-1\n".encode("ascii")
    body = np.ascontiguousarray(arr[::-1], dtype="<f4").tobytes()
    with atomic_write(path, "wb") as fh:
        fh.write(header)
        fh.write(body)
