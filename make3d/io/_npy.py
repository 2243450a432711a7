"""Why a user's ``.npy`` / ``.npz`` file would not load, in words fit for a user.

``np.load(path, allow_pickle=False)`` answers a file that is not NumPy data at
all with "This file contains pickled (object) data. If you trust the file you
can load it unsafely using the `allow_pickle=` keyword ...", and an object
array with "Object arrays cannot be loaded when allow_pickle=False". Both
invite the user to unpickle a file nobody vouches for, so make3d never passes
them on: :func:`load_error_reason` gives a short reason instead.
"""

import zipfile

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
