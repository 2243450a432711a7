"""Shared argument validators for the public functions of :mod:`make3d.core`."""

import numpy as np

from make3d.errors import InvalidInputError


def check_shape(arr, shape, name):
    """Check that ``arr`` has ``shape``, where strings name free dimensions.

    Parameters
    ----------
    arr : array_like
        The array to check.
    shape : tuple of (int or str)
        Expected shape. An ``int`` must match exactly; a ``str`` (``"H"``)
        matches any length, and the same name must match the same length.
    name : str
        The argument's name, for the message.

    Raises
    ------
    InvalidInputError
        If the number of dimensions or any fixed length differs.
    """
    arr = np.asarray(arr)
    if arr.ndim != len(shape):
        raise InvalidInputError(
            f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    seen = {}
    for got, want in zip(arr.shape, shape):
        if isinstance(want, str):
            if seen.setdefault(want, got) != got:
                raise InvalidInputError(
                    f"{name} must have shape {tuple(shape)}, got {arr.shape}")
        elif got != want:
            raise InvalidInputError(
                f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    return arr
