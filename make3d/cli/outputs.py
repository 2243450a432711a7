"""The output files of the commands: skip, collide, stage, move into place, clean up.

The rules, shared by ``make3d depth``, ``make3d mesh`` and ``make3d stereo``:

* Every input has a *family*: the files make3d names for it (for ``depth``,
  ``NAME.depth.npy``, ``NAME.depth.png``, ``NAME.preview.png`` and
  ``NAME.planes.npz``), whether or not this run writes all of them.
* Without ``--overwrite`` an input any of whose family already exists is
  skipped (one stderr line naming an existing file; a skip is not a failure),
  so no existing file is ever replaced.
* Outputs are written into a hidden staging folder beside their destination
  and moved into place together once every one is complete
  (:class:`Staging`), so a failure leaves nothing, and the output folders are
  created only then.
* Without ``--overwrite`` the move into place never replaces a file either:
  if another run wrote one of the family meanwhile (after the skip check),
  none of this run's set is left in place and the input is skipped
  (:class:`WrittenMeanwhile`).
* With ``--overwrite`` the set replaces the old files as one: if any of them
  cannot be replaced (an immutable file, say), every old one stays as it was.
  The family files this run does not write are removed after the new ones
  are in place (:func:`remove_stale`), so outputs of two runs never mix.
* Inputs of one batch whose outputs would share a path: the first keeps it,
  each later one fails (:func:`find_collisions`).
"""

import contextlib
import errno
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path

from make3d.errors import FormatError, Make3DError
from make3d.workers import pid_alive

__all__ = ["check_folder", "existing", "skip_reason", "find_collisions", "remove_stale",
           "refuse_replacing", "Staging", "WrittenMeanwhile", "STAGING_PREFIX",
           "sweep_stale_staging"]


class WrittenMeanwhile(Make3DError, FileExistsError):
    """Raised when an output appeared while the run computed it (another run wrote it).

    ``path`` is that file and ``reason`` the skip reason to report; the
    input counts as skipped, not failed.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.reason = (f"{self.path} was written meanwhile by another run (use --overwrite "
                       f"to replace it)")
        super().__init__(f"{self.path}: {self.reason}")


def check_folder(folder):
    """Why files cannot be written in ``folder`` (which may not exist yet), or None.

    Nothing is created: the nearest existing folder on the way must be a
    writable folder, and a temporary file is made and removed there (``os.access``
    says yes to root everywhere, and some file systems refuse files anyway).

    Parameters
    ----------
    folder : str or os.PathLike

    Returns
    -------
    str or None
        A reason such as ``"cannot create a/b: a is a file"``, or None if fine.
    """
    folder = Path(folder) if str(folder) else Path(".")
    probe = folder
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        return (f"cannot create {folder}: a file of that name is in the way" if probe == folder
                else f"cannot create {folder}: {probe} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        return (f"{folder} is not writable" if probe == folder
                else f"cannot create {folder}: {probe} is not writable")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".make3d-probe-", dir=probe)
    except OSError as exc:
        return f"cannot write in {probe}: {exc.strerror or exc}"
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(tmp)
    return None


def existing(paths):
    """The paths of ``paths`` that exist as files (or links), in order; folders are no outputs
    (writing there fails with a clear message instead)."""
    return [Path(p) for p in paths if os.path.lexists(p) and not
            (os.path.isdir(p) and not os.path.islink(p))]


def skip_reason(found):
    """The reason of a skip, naming the first existing file of ``found`` (a non-empty list)."""
    first = found[0]
    what = f"{first} exists" if len(found) == 1 else f"{len(found)} outputs exist, e.g. {first}"
    return f"{what} (use --overwrite to replace {'it' if len(found) == 1 else 'them'})"


def _key(path):
    return os.path.normcase(os.path.realpath(path))


def refuse_replacing(outputs, path, what, fix):
    """InvalidInputError if one of ``outputs`` is the file ``path`` (``what`` it is: "the
    input", ...), the message ending with ``fix``."""
    from make3d.errors import InvalidInputError

    real = _key(path)
    for f in outputs:
        if _key(f) == real:
            raise InvalidInputError(f"output {f} would replace {what}{fix}")


def find_collisions(inputs, outputs_of):
    """Inputs of one batch that cannot be done because their outputs clash.

    Parameters
    ----------
    inputs : list of str
        The batch, in order.
    outputs_of : callable
        ``outputs_of(src)`` gives every output path of input ``src`` (its family).

    Returns
    -------
    dict
        Input index -> ``{"error": message}`` for an input whose output path is
        also an output of an earlier input (the first keeps it) or another
        input of the batch, and ``{"skipped": True, "reason": ...}`` for an input
        given a second time with the same outputs (a link of another name to an
        earlier input's file has outputs of its own name, and is done).
        Inputs not in the dict are fine.
    """
    sources = {}
    for i, src in enumerate(inputs):
        sources.setdefault(_key(src), i)
    owner = {}
    done = {}    # (input file, its outputs) -> index of the first input that has them
    bad = {}
    for i, src in enumerate(inputs):
        try:
            outs = [(o, _key(o)) for o in outputs_of(src)]
        except Make3DError:  # the input's own run reports it
            outs = None
        twin = (_key(src), None if outs is None else frozenset(k for _, k in outs))
        first = done.setdefault(twin, i)
        if first != i:
            bad[i] = {"skipped": True,
                      "reason": f"given twice (done once, as input {first + 1} of the batch)"}
            continue
        if outs is None:
            continue
        for o, k in outs:
            j = sources.get(k)
            if j is not None and k != _key(src):
                bad[i] = {"error": f"{src}: its output {o} would replace the input "
                                   f"{inputs[j]} of this batch; give --out another folder "
                                   f"or rename one"}
                break
            if k in owner:
                bad[i] = {"error": f"{src}: its output {o} is also the output of "
                                   f"{inputs[owner[k]]}, earlier in this batch; give them "
                                   f"separate output folders (--out, one run each) or "
                                   f"rename one"}
                break
        else:
            for o, k in outs:
                owner.setdefault(k, i)
    return bad


def remove_stale(paths):
    """Remove the files of ``paths`` that exist (old outputs this run did not write).

    Returns
    -------
    list of Path
        The files removed.

    Raises
    ------
    FormatError
        If one cannot be removed.
    """
    removed = []
    for p in existing(paths):
        try:
            p.unlink()
        except FileNotFoundError:
            continue
        except OSError as exc:
            raise FormatError(f"cannot remove the old output {p}: {exc.strerror or exc}; "
                              f"remove it by hand") from None
        removed.append(p)
    return removed


#: Name prefix of the hidden staging folders (then the writing process's id).
STAGING_PREFIX = ".make3d-"
#: Folder inside a staging folder that holds the files an ``--overwrite`` set replaces
#: until the set is in place (no output is named so: outputs are files).
_REPLACED = ".replaced"


#: Folders this process has swept already (once per folder is enough: a batch of many
#: photos into one folder would list it again for every photo).
_SWEPT = set()


def sweep_stale_staging(folder):
    """Remove staging folders in ``folder`` left by runs that were killed (their process is gone).

    A run stopped by SIGKILL, or by a power cut, cannot remove its hidden
    ``.make3d-PID-*.tmp`` folder; the next run writing into the same folder does.
    Folders of live processes, and anything not named so, are left alone.
    """
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if not (name.startswith(STAGING_PREFIX) and name.endswith(".tmp")):
            continue
        pid = name[len(STAGING_PREFIX):].split("-", 1)[0]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(os.path.join(folder, name), ignore_errors=True)


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT and SIGTERM until the block ends (where the platform can): making or
    removing a staging folder is not cut in half, which would leave it behind."""
    block = getattr(signal, "pthread_sigmask", None)
    if block is None or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = block(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        block(signal.SIG_SETMASK, old)    # a signal that came meanwhile is handled now


@contextlib.contextmanager
def _folder_lock(folder):
    """An exclusive advisory lock on ``folder`` (POSIX flock on the folder itself: no lock
    file is left behind); a no-op where that is not available."""
    try:
        import fcntl
        fd = os.open(folder, os.O_RDONLY)
    except (ImportError, OSError):
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)                      # releases the lock


class Staging:
    """Write a set of outputs under temporary names and move them into place together.

    ``path(final)`` gives the name to write ``final`` to: the same file name
    in a hidden staging folder inside ``final``'s folder (which is created
    now, if missing). When the ``with`` block ends normally every file in
    the staging folders (companions a writer added too, e.g. ``.mtl``) is
    moved into place, the files asked for last; on an exception nothing is.
    The staging folders are removed either way.

    Parameters
    ----------
    overwrite : bool, default False
        Replace files in the way (``--overwrite``), all of them or, if one
        cannot be replaced, none (the others are put back). Without it no file is ever
        replaced: each is moved in with a no-clobber hard link (an exclusive
        create and copy where the file system has no hard links), and if a
        destination, or a path of ``family``, exists by then (another run wrote
        it after the caller's skip check), the files of the set already in
        place are taken away again and :class:`WrittenMeanwhile` is raised.
    family : iterable of path-like, optional
        Further paths that must not exist at the move (without ``overwrite``):
        the input's outputs this run does not write.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     with Staging() as stage:
    ...         _ = Path(stage.path(f"{tmp}/out/a.txt")).write_text("a")
    ...     sorted(os.listdir(f"{tmp}/out")), stage.written[0].name
    (['a.txt'], 'a.txt')
    """

    def __init__(self, *, overwrite=False, family=()):
        self._dirs = {}
        self._made = []          # folders this set created (removed again if left empty)
        self._asked = []
        self._overwrite = bool(overwrite)
        self._family = [Path(p) for p in family]
        self.written = []

    def path(self, final):
        """The temporary path to write ``final`` to (FormatError if its folder is unusable)."""
        final = Path(final)
        folder = final.parent if str(final.parent) else Path(".")
        tmp = self._dirs.get(folder)
        if tmp is None:
            try:
                missing = []
                parent = folder
                while not parent.exists() and parent != parent.parent:
                    missing.append(parent)
                    parent = parent.parent
                with _signals_deferred():        # made and recorded, or neither
                    os.makedirs(folder, exist_ok=True)
                    self._made += missing        # deepest first
                    if _key(folder) not in _SWEPT:
                        _SWEPT.add(_key(folder))
                        sweep_stale_staging(folder)
                    tmp = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-",
                                                suffix=".tmp", dir=folder))
                    self._dirs[folder] = tmp
            except OSError as exc:
                raise FormatError(f"cannot write {final}: {exc.strerror or exc}; check that "
                                  f"the folder exists and is writable") from None
        self._asked.append(folder / final.name)
        return tmp / final.name

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        committed = False
        try:
            if exc_type is None:
                with _signals_deferred():        # the set goes into place whole
                    self._commit()
                committed = True
        finally:
            with _signals_deferred():
                for tmp in self._dirs.values():
                    shutil.rmtree(tmp, ignore_errors=True)
                if not committed:    # a failed or interrupted set leaves no empty --out behind
                    for folder in self._made:
                        with contextlib.suppress(OSError):
                            os.rmdir(folder)
        if isinstance(exc, FormatError) and type(exc).__init__ is FormatError.__init__:
            message = self._final_names(str(exc))
            if message != str(exc):   # a writer failed (a full disk): name the output
                raise type(exc)(message) from None
        return False

    def _final_names(self, message):
        """``message`` with each staging path replaced by the output it stands for."""
        for folder, tmp in self._dirs.items():
            final = "" if str(folder) == "." else f"{folder}{os.sep}"
            message = message.replace(f"{tmp}{os.sep}", final)
        return message

    def _commit(self):
        rank = {p: i for i, p in enumerate(self._asked)}
        moves = [(tmp / name, folder / name) for folder, tmp in self._dirs.items()
                 for name in sorted(os.listdir(tmp))]
        moves.sort(key=lambda m: (m[1] in rank, rank.get(m[1], -1)))
        for _, dst in moves:
            if dst.is_dir() and not dst.is_symlink():
                raise FormatError(f"cannot write {dst}: a folder of that name is in the way")
        if not self._overwrite:
            self._commit_no_clobber(moves)
            return
        # Replace as one set: first every file in the way is moved aside into the staging
        # folder (a file that cannot be replaced, e.g. immutable, fails here, before any
        # is), then the new ones go in; on a failure the new ones are taken away and the
        # old ones put back, so the family never holds files of two runs.
        aside, placed = [], []
        dst = None
        try:
            # one set at a time per folder: two --overwrite runs must not interleave
            with contextlib.ExitStack() as locks:
                for folder in sorted(self._dirs):
                    locks.enter_context(_folder_lock(folder))
                for k, (_, dst) in enumerate(moves):
                    if os.path.lexists(dst):
                        keep = self._dirs[dst.parent] / _REPLACED
                        keep.mkdir(exist_ok=True)
                        os.rename(dst, keep / f"{k}-{dst.name}")
                        aside.append((dst, keep / f"{k}-{dst.name}"))
                for src, dst in moves:
                    os.replace(src, dst)
                    placed.append(dst)
        except OSError as exc:
            for p in placed:
                with contextlib.suppress(OSError):
                    p.unlink()
            for p, old in reversed(aside):
                with contextlib.suppress(OSError):
                    os.replace(old, p)
            raise FormatError(f"cannot write {dst}: {exc.strerror or exc}") from None
        self.written = [dst for _, dst in moves]

    def _commit_no_clobber(self, moves):
        """Move ``moves`` (src, dst) into place without replacing any file; all or none."""
        targets = {dst for _, dst in moves}
        for p in existing(p for p in self._family if p not in targets):
            raise WrittenMeanwhile(p)
        done = []  # (src, dst, linked): the files of this set now in place
        try:
            for src, dst in moves:
                done.append((src, dst, _place_no_clobber(src, dst)))
        except FileExistsError as exc:
            _take_back(done)
            raise WrittenMeanwhile(exc.filename or dst) from None
        except OSError as exc:  # (named by its destination: exc.filename is the staged file)
            _take_back(done)
            raise FormatError(f"cannot write {dst}: {exc.strerror or exc}") from None
        for src, _, _ in done:  # the staging folder goes anyway; the links keep the data
            with contextlib.suppress(OSError):
                os.unlink(src)
        self.written = [dst for _, dst in moves]


#: errno values of ``os.link`` that mean "no hard links here", not "cannot write here".
_NO_LINKS = {getattr(errno, n) for n in ("EPERM", "EOPNOTSUPP", "ENOTSUP", "EMLINK", "ENOSYS",
                                          "EXDEV") if hasattr(errno, n)}


def _place_no_clobber(src, dst):
    """Put the file ``src`` at ``dst`` unless ``dst`` exists (FileExistsError, naming it).

    A hard link, which the file system refuses atomically if ``dst`` exists;
    where it has no hard links, an exclusive create of ``dst`` and a copy.

    Returns
    -------
    bool
        True if ``dst`` is a hard link to ``src``, False if a copy.
    """
    try:
        os.link(src, dst)
        return True
    except FileExistsError:
        raise FileExistsError(errno.EEXIST, "file exists", str(dst)) from None
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise
    try:
        out = open(dst, "xb")  # O_EXCL: also refuses an existing dst (or a link there)
    except FileExistsError:
        raise FileExistsError(errno.EEXIST, "file exists", str(dst)) from None
    try:
        with out, open(src, "rb") as inp:
            shutil.copyfileobj(inp, out, 1 << 20)
        shutil.copystat(src, dst)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(dst)
        raise
    return False


def _take_back(done):
    """Remove the files :func:`_place_no_clobber` put in place (a hard link only while it is
    still this run's file)."""
    for src, dst, linked in reversed(done):
        with contextlib.suppress(OSError):
            if not linked or os.path.samefile(src, dst):
                os.unlink(dst)
