"""Worker processes for ``--jobs N`` and what a signal does to a run.

Ctrl-C (SIGINT) and SIGTERM stop a run the same way: the main process raises
:class:`Interrupted` (a ``KeyboardInterrupt``), so every ``with`` block on
the way out cleans up (staging folders, half-written files), the pool's
pending inputs are cancelled and its workers stopped at once, and the command
ends with one line on stderr and exit status 130 (SIGINT) or 143 (SIGTERM).
Workers ignore SIGINT (the terminal sends it to the whole process group: only
the main process acts on it), leave through their with-blocks when the pool
stops them (SIGTERM), and end themselves if the main process dies without
stopping them (SIGKILL), instead of running on as orphans; what a killed
process leaves is swept by the next run (:func:`make3d.cli.outputs.sweep_stale_staging`).
"""

import contextlib
import os
import signal
import threading

__all__ = ["Interrupted", "install_signal_handlers", "process_pool", "worker_guard"]


class Interrupted(KeyboardInterrupt):
    """Raised in the main process by SIGTERM (as KeyboardInterrupt is by SIGINT)."""

    def __init__(self, signum=signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_code(self):
        """128 + the signal number, the shell's convention (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


@contextlib.contextmanager
def install_signal_handlers():
    """For the block, in the main process: SIGTERM raises :class:`Interrupted`, as SIGINT
    raises KeyboardInterrupt; the handler before is put back afterwards (a program that
    calls the command line in-process keeps its own).  Elsewhere than in the main thread
    nothing is changed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_interrupted)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def pid_alive(pid):
    """Whether process ``pid`` runs (someone else's counts as running: leave its files be)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:                       # e.g. someone else's process: leave its files alone
        return True
    return True


def _watch_parent(parent):
    """End this worker once its parent is gone (re-parented: getppid changes): through
    SIGTERM's clean exit first, at once if that has not worked within 10 s."""
    import time

    while os.getppid() == parent:
        time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(10.0)
    os._exit(1)


def _exit_cleanly(signum, frame):
    # the worker is leaving now: a second SIGTERM (the terminal's to the process group, then
    # the pool's own) must not cut its clean-up short, e.g. at the start of a staging folder's
    # removal, before the signals are held there
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise SystemExit(128 + signum)     # unwinds the with-blocks (staging folders), silently


def worker_guard():
    """Call first in a worker process: ignore SIGINT; on SIGTERM (the pool being stopped)
    leave through the with-blocks, so what the worker was writing is cleaned up; analyse
    photos in one thread (``MAKE3D_THREADS``); and end with the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_cleanly)
    os.environ["MAKE3D_THREADS"] = "1"   # the pool already uses the cores: one thread each
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()


def _guarded(initializer, initargs):
    worker_guard()
    if initializer is not None:
        initializer(*initargs)


class _Pool:
    """The part of an executor the commands use: ``map`` (lazy, in input order)."""

    def __init__(self, pool):
        self._pool = pool

    def map(self, fn, iterable):
        """``fn`` of each item, in order, as the workers finish them."""
        return self._pool.imap(fn, iterable, chunksize=1)


@contextlib.contextmanager
def process_pool(jobs, initializer=None, initargs=()):
    """``jobs`` guarded worker processes (:func:`worker_guard`); ``.map(fn, items)`` on them.

    On leaving the block by an exception (Ctrl-C, SIGTERM, an error) the
    workers are terminated at once and nothing more is started, instead of
    finishing everything already handed out; otherwise they are joined.
    """
    import multiprocessing

    pool = multiprocessing.Pool(jobs, initializer=_guarded,
                                initargs=(initializer, tuple(initargs)))
    try:
        yield _Pool(pool)
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    else:
        pool.close()
        pool.join()
