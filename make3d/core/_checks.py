"""Shared argument validators for the public functions of :mod:`make3d.core`."""

import numbers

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


#: Slack on the [0, 1] range of float images, for rounding (a renderer's 1.0000001).
UNIT_RANGE_TOL = 1e-3


def check_image_values(image, name="image"):
    """Check an image's dtype and, for a float image, that it is finite and in [0, 1].

    The one check of pixel values for every public function that takes
    images: they are uint8 (0..255), uint16 (0..65535) or float in [0, 1].
    0..255 floats (an 8-bit image converted with ``astype(float)``), a
    mean-removed image, or an ``astype(int)`` copy of an 8-bit image (which
    a division by its dtype's maximum would turn nearly black) would
    otherwise run on silently and give wrong results.  Values up to
    :data:`UNIT_RANGE_TOL` outside the range are accepted, for rounding.

    Parameters
    ----------
    image : array_like
        Any shape.
    name : str
        The argument's name, for the message.

    Returns
    -------
    ndarray
        ``np.asarray(image)``, unchanged.

    Raises
    ------
    InvalidInputError
        If the dtype is not uint8, uint16 or floating point (signed or wider
        integers, booleans, objects), or a float image has NaN or infinite
        values, or values outside ``[0, 1]`` (beyond the tolerance).

    Examples
    --------
    >>> import numpy as np
    >>> from make3d.core._checks import check_image_values
    >>> check_image_values(np.full((2, 2, 3), 200, np.uint8)).dtype
    dtype('uint8')
    >>> check_image_values(np.full((2, 2, 3), 200.0))
    Traceback (most recent call last):
    ...
    make3d.errors.InvalidInputError: image is a float image with values in [200, 200], but float images must be in [0, 1]; divide 8-bit data by 255 (or pass it as uint8) and rescale other data to [0, 1]
    """
    arr = np.asarray(image)
    if arr.dtype.kind == "u" and arr.dtype.itemsize in (1, 2):
        return arr
    if arr.dtype.kind != "f":
        raise InvalidInputError(
            f"{name} has dtype {arr.dtype}; images are uint8 (0..255), uint16 (0..65535) or "
            f"float in [0, 1]: convert it first (e.g. image.astype(np.uint8) for 0..255 "
            f"values)")
    if arr.size == 0:
        return arr
    lo, hi = float(arr.min()), float(arr.max())
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise InvalidInputError(
            f"{name} contains NaN or infinite values; replace them (e.g. np.nan_to_num) first")
    if lo < -UNIT_RANGE_TOL or hi > 1.0 + UNIT_RANGE_TOL:
        raise InvalidInputError(
            f"{name} is a float image with values in [{lo:.4g}, {hi:.4g}], but float images "
            f"must be in [0, 1]; divide 8-bit data by 255 (or pass it as uint8) and rescale "
            f"other data to [0, 1]")
    return arr


def unit_float(image, name="image"):
    """An image as C-contiguous float32 in [0, 1]: uint8 / uint16 scaled by their maximum.

    Checked first with :func:`check_image_values` (so other dtypes, NaN and
    floats outside [0, 1] are refused).
    """
    arr = check_image_values(image, name)
    if arr.dtype.kind == "u":
        return arr.astype(np.float32) / np.float32(np.iinfo(arr.dtype).max)
    return np.ascontiguousarray(arr, dtype=np.float32)


def to_uint8(image, name="image"):
    """An image as C-contiguous uint8: uint16 and float [0, 1] images scaled, others checked
    as :func:`unit_float` checks them."""
    arr = np.asarray(image)
    if arr.dtype == np.uint8:
        return np.ascontiguousarray(arr)
    return (np.clip(unit_float(arr, name), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def warn_if_8bit_in_16(image, name="image"):
    """Warn when a uint16 image holds only values up to 255: likely 8-bit data.

    uint16 images are scaled by 1/65535, so 8-bit values stored as uint16
    would make a nearly black photo (a truly 16-bit photo that dark is
    rare).  Returns ``np.asarray(image)``.
    """
    import warnings

    arr = np.asarray(image)
    if arr.dtype.kind == "u" and arr.dtype.itemsize == 2 and arr.size \
            and int(arr.max()) <= 255:
        warnings.warn(f"{name} is uint16 but no value exceeds 255: if it is 8-bit data, pass "
                      f"it as uint8 (uint16 images are read as 0..65535)", UserWarning,
                      stacklevel=3)
    return arr


def check_options(fn, options, name, *, exclude=()):
    """Check that the keys of ``options`` are keywords ``fn`` accepts.

    Parameters
    ----------
    fn : callable
        The function the options are passed to.
    options : mapping
        Keyword arguments meant for ``fn``.
    name : str
        How the message calls the options, e.g. ``"matcher_options"``.
    exclude : iterable of str, optional
        Keywords of ``fn`` the caller sets itself, so not allowed in ``options``.

    Returns
    -------
    dict
        ``dict(options)``.

    Raises
    ------
    InvalidInputError
        If ``options`` is not a mapping or has a key that ``fn`` does not take
        (the message lists the accepted ones).

    Examples
    --------
    >>> from make3d.core._checks import check_options
    >>> def f(a, *, b=1, c=2):
    ...     pass
    >>> check_options(f, {"b": 3}, "options", exclude=("a",))
    {'b': 3}
    >>> check_options(f, {"d": 3}, "options", exclude=("a",))
    Traceback (most recent call last):
    ...
    make3d.errors.InvalidInputError: unknown options 'd' for f(); it accepts 'b', 'c'
    """
    import inspect

    try:
        options = dict(options or {})
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a dict of keyword arguments, "
                                f"got {options!r}") from None
    params = inspect.signature(fn).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return options
    accepted = [p.name for p in params
                if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                and p.name not in set(exclude)]
    unknown = [k for k in options if k not in accepted]
    if unknown:
        fname = getattr(fn, "__name__", "the function")
        takes = ", ".join(repr(a) for a in accepted) if accepted else "no options"
        raise InvalidInputError(
            f"unknown {name} {', '.join(repr(str(k)) for k in unknown)} for {fname}(); "
            f"it accepts {takes}")
    return options


def check_number(value, name, *, low=None, low_open=False, integer=False, none_ok=False):
    """``value`` as a float (an int with ``integer``) if it is a finite real number at or
    above ``low`` (above it with ``low_open``); else InvalidInputError naming ``name``.
    None passes through with ``none_ok``.  Booleans and strings are refused."""
    if value is None and none_ok:
        return None
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) \
        and np.isfinite(float(value))
    if ok and integer:
        ok = float(value) == int(value)
    if ok and low is not None:
        ok = float(value) > low if low_open else float(value) >= low
    if not ok:
        kind = "a whole number" if integer else "a finite number"
        bound = "" if low is None else f" {'>' if low_open else '>='} {low:g}"
        raise InvalidInputError(f"{name} must be {kind}{bound}"
                                f"{' or None' if none_ok else ''}, got {value!r}")
    return int(value) if integer else float(value)
