"""Write files atomically: a temporary file beside the target, then a rename."""

import contextlib
import os
import stat
import tempfile
from pathlib import Path

from make3d.errors import FormatError


def _default_mode():
    """File mode a plain ``open()`` would give: 0o666 less the umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask & (stat.S_IRWXU | stat.S_IRWXG | stat.S_IRWXO)


@contextlib.contextmanager
def atomic_write(path, mode="wb"):
    """Open a temporary file that replaces ``path`` only if the block succeeds.

    Parameters
    ----------
    path : str or Path
        Final file name. Its folder must exist and be writable.
    mode : {"wb", "w"}
        Binary or text.

    Yields
    ------
    file object
        Write to it; on normal exit it is flushed, synced and renamed to ``path``.
        On an exception the temporary file is removed and ``path`` is untouched.

    Raises
    ------
    FormatError
        If the folder does not exist or is not writable.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=folder)
    except OSError as exc:
        raise FormatError(f"cannot write {path}: {exc.strerror or exc}; "
                          f"check that the folder exists and is writable") from None
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _default_mode())  # mkstemp makes 0o600 files
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _raise_as_write_error(exc, path)
        raise


def atomic_path(path):
    """Context manager giving a temporary *path* (for libraries that want a file name).

    The temporary name keeps the suffix of ``path`` so format sniffing by
    extension still works. On success it is renamed to ``path``.
    """
    return _AtomicPath(Path(path))


class _AtomicPath:
    def __init__(self, path):
        self.path = path

    def __enter__(self):
        folder = self.path.parent if str(self.path.parent) else Path(".")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=self.path.suffix,
                                       dir=folder)
        except OSError as exc:
            raise FormatError(f"cannot write {self.path}: {exc.strerror or exc}; "
                              f"check that the folder exists and is writable") from None
        os.close(fd)
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                os.chmod(self.tmp, _default_mode())
                os.replace(self.tmp, self.path)
            except OSError as e:
                with contextlib.suppress(OSError):
                    os.unlink(self.tmp)
                _raise_as_write_error(e, self.path)
            return False
        with contextlib.suppress(OSError):
            os.unlink(self.tmp)
        _raise_as_write_error(exc, self.path)
        return False


def _raise_as_write_error(exc, path):
    """Re-raise an operating-system failure while writing ``path`` (a full disk, a quota,
    an I/O error, a short write) as a :class:`FormatError` that names ``path``; anything
    else is left to propagate as it is."""
    if isinstance(exc, OSError) and not isinstance(exc, FormatError):
        # numpy's tofile (np.save) says only "N requested and M written", with no errno
        reason = exc.strerror or (f"{exc}" if exc.errno else f"{exc} (is the disk full?)")
        raise FormatError(f"cannot write {path}: {reason}") from exc
