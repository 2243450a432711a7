"""Why a user's ``.npy`` / ``.npz`` file would not load, in words fit for a user.

``np.load(path, allow_pickle=False)`` answers a file that is not NumPy data at
all with "This file contains pickled (object) data. If you trust the file you
can load it unsafely using the `allow_pickle=` keyword ...", and an object
array with "Object arrays cannot be loaded when allow_pickle=False". Both
invite the user to unpickle a file nobody vouches for, so make3d never passes
them on: :func:`load_error_reason` gives a short reason instead, and
:func:`load_numpy` loads a user's file with one such line on failure.
"""

import zipfile

import numpy as np

from make3d.errors import FormatError

#: First bytes of a ``.npy`` array and of a zip archive (``.npz``).
NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = b"PK"


def _head(path, n=8):
    """The first ``n`` bytes of ``path`` (a path or a seekable binary file), or b""."""
    try:
        if hasattr(path, "read"):
            pos = path.tell()
            path.seek(0)
            head = path.read(n)
            path.seek(pos)
            return head
        with open(path, "rb") as fh:
            return fh.read(n)
    except (OSError, ValueError):
        return b""


def load_error_reason(path, exc):
    """A short, safe reason why ``np.load(path, allow_pickle=False)`` raised ``exc``.

    Parameters
    ----------
    path : str, os.PathLike or binary file
        What was loaded (only its first bytes are read again).
    exc : Exception
        What ``np.load`` (or reading an entry of the ``NpzFile``) raised.

    Returns
    -------
    str
        E.g. ``"not NumPy .npy/.npz data"``, ``"empty or cut short"``; never a hint
        to load the file with pickle.

    Examples
    --------
    >>> from make3d.io._npy import load_error_reason
    >>> load_error_reason("/nonexistent", EOFError("No data left in file"))
    'empty or cut short'
    """
    text = str(exc)
    if "pickle" in text.lower():
        head = _head(path)
        if head.startswith(NPY_MAGIC) or head.startswith(ZIP_MAGIC):
            return "it holds Python objects, not plain numeric arrays"
        return "not NumPy .npy/.npz data" if head else "an empty file"
    if isinstance(exc, EOFError):
        return "empty or cut short"
    if isinstance(exc, zipfile.BadZipFile):
        return "a damaged or cut-short .npz (zip) archive"
    return text


def load_numpy(path, what, fix, *, missing_fix="check the path"):
    """``np.load(path, allow_pickle=False)``, or one :class:`FormatError` line naming the file.

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        What the file should be, e.g. ``"depth array"`` (in "X is not a valid ...").
    fix : str
        What to do about a file that is not that, e.g. "re-run make3d depth".
    missing_fix : str, optional
        What to do about a missing file.

    Returns
    -------
    ndarray or numpy.lib.npyio.NpzFile
        As ``np.load``; the caller checks the contents.

    Raises
    ------
    FormatError
        ``"PATH: no such file; MISSING_FIX"`` or ``"PATH is not a valid WHAT
        (REASON); FIX"``, with :func:`load_error_reason`'s reason.
    """
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file; {missing_fix}") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise FormatError(f"{path} is not a valid {what} ({load_error_reason(path, exc)}); "
                          f"{fix}") from None
