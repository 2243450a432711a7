"""Small vectorised array helpers shared across core."""

import numpy as np


def grouped_median(values, groups, n_groups):
    """Median of ``values`` within each group, without a Python loop over groups.

    Parameters
    ----------
    values : ndarray of shape (N,)
    groups : ndarray of shape (N,), int
        Group index of each value, in ``0..n_groups-1``.
    n_groups : int

    Returns
    -------
    median : ndarray of shape (n_groups,), float64
        NaN for empty groups; even counts average the two middle values.

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core._arrays import grouped_median
    >>> grouped_median(np.array([3.0, 1.0, 2.0, 10.0]), np.array([0, 0, 0, 2]), 3)
    array([ 2., nan, 10.])
    """
    values = np.asarray(values, dtype=np.float64)
    groups = np.asarray(groups, dtype=np.int64)
    out = np.full(n_groups, np.nan)
    if values.size == 0:
        return out
    order = np.lexsort((values, groups))
    g, v = groups[order], values[order]
    counts = np.bincount(g, minlength=n_groups)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    has = counts > 0
    lo = starts[has] + (counts[has] - 1) // 2
    hi = starts[has] + counts[has] // 2
    out[has] = 0.5 * (v[lo] + v[hi])
    return out
