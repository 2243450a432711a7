"""One BLAS thread while a computation runs, without re-scanning the process each time."""

import threading

_CONTROLLER = None
_LOCK = threading.Lock()


def one_blas_thread():
    """A context manager that limits the BLAS and OpenMP pools to one thread.

    The same as ``threadpoolctl.threadpool_limits(1)``, but the libraries are
    found once per process (``threadpoolctl.ThreadpoolController``): a fresh
    ``threadpool_limits`` reads the process's loaded libraries each time,
    about 1-2 ms, which on a small stereo pair is a sixth of OpenCV SGBM's
    whole time.  scipy's own OpenBLAS is loaded before the first look, so
    both numpy's and scipy's are limited.  A library loaded later (none of
    make3d's is) would not be.

    Returns
    -------
    context manager
        Restores the previous limits on exit; process-wide while it runs.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core._blas import one_blas_thread
    >>> with one_blas_thread():
    ...     x = np.ones((50, 50)) @ np.ones((50, 50))
    >>> float(x[0, 0])
    50.0
    """
    global _CONTROLLER
    if _CONTROLLER is None:
        with _LOCK:
            if _CONTROLLER is None:
                import scipy.linalg  # noqa: F401 - scipy has its own OpenBLAS: load it first
                from threadpoolctl import ThreadpoolController

                _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1)
