# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Compiled kernels of :mod:`make3d.core.stereo` (private; that module documents them).

Cython, compiled when make3d is installed; the kernels release the GIL.
"""

from libc.math cimport isfinite, NAN
from libc.stdint cimport int64_t
from libc.stdlib cimport malloc, free


def occlusion_rows(const float[:, ::1] d, float jump, unsigned char[:, ::1] mask,
                   float[:, ::1] background):
    """``occlusion_holes`` in one pass per row (float32 arithmetic, as numpy's).

    Parameters
    ----------
    d : ndarray of shape (H, W), float32
        Disparities, NaN where unmatched.
    jump : float
        Smallest disparity step (px) that makes a hole an occlusion.
    mask : ndarray of shape (H, W), bool (viewed as uint8)
        Set to True on occlusion holes.
    background : ndarray of shape (H, W), float32
        Set to the background disparity on occlusion holes.
    """
    cdef Py_ssize_t H = d.shape[0], W = d.shape[1], i, j
    cdef float rv, lv, v, r
    cdef int64_t ri
    cdef float* right = <float*>malloc(max(W, 1) * sizeof(float))
    cdef int64_t* right_at = <int64_t*>malloc(max(W, 1) * sizeof(int64_t))
    if right == NULL or right_at == NULL:
        free(right)
        free(right_at)
        raise MemoryError()
    with nogil:
        for i in range(H):
            # nearest valid disparity to the right (and its column), filled from the right
            rv = NAN
            ri = W
            for j in range(W - 1, -1, -1):
                if isfinite(d[i, j]):
                    rv = d[i, j]
                    ri = j
                right[j] = rv
                right_at[j] = ri
            lv = NAN
            for j in range(W):
                v = d[i, j]
                if isfinite(v):
                    lv = v
                    continue
                r = right[j]
                if r > lv + jump and <double>(right_at[j] - j) <= <double>(r - lv + <float>1.0):
                    mask[i, j] = 1
                    background[i, j] = lv
    free(right)
    free(right_at)
