"""Depth error metrics (Make3D §2.12-2.13 and the usual single-image depth metrics)."""

import numpy as np

from make3d.errors import InvalidInputError

__all__ = ["METRIC_NAMES", "depth_errors", "summarise", "resample_to", "PROTOCOLS",
           "compare_to_truth"]

#: Names of the metrics, in report order.
METRIC_NAMES = ("rel", "log10", "rms", "delta1", "delta2", "delta3")


def depth_errors(pred, true, mask=None):
    """Per-pixel error sums of a predicted depth map against the truth.

    Parameters
    ----------
    pred, true : ndarray of shape (H, W)
        Same kind of depth (both z or both range), metres. NaN = unknown.
    mask : ndarray of shape (H, W), bool, optional
        Extra validity mask (e.g. the C1/C2 range limits).

    Returns
    -------
    dict
        ``n`` (valid pixels) and the *sums* ``rel``, ``log10``, ``sq`` and
        ``delta1..3`` counts, so errors can be pooled over images with
        :func:`summarise`.

    Raises
    ------
    InvalidInputError
        If the maps differ in shape, or ``mask`` is not a bool array of it.
    """
    pred = np.asarray(pred, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    if pred.shape != true.shape:
        raise InvalidInputError(f"prediction {pred.shape} and truth {true.shape} differ in shape")
    ok = np.isfinite(pred) & np.isfinite(true) & (pred > 0) & (true > 0)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != pred.shape or mask.dtype != np.bool_:
            raise InvalidInputError(f"mask must be a bool array of the depth maps' shape "
                                    f"{pred.shape}, got {mask.dtype} {mask.shape}")
        ok &= mask
    p, t = pred[ok], true[ok]
    ratio = np.maximum(p / t, t / p)
    return {"n": int(ok.sum()),
            "rel": float(np.sum(np.abs(p - t) / t)),
            "log10": float(np.sum(np.abs(np.log10(p) - np.log10(t)))),
            "sq": float(np.sum((p - t) ** 2)),
            "delta1": float(np.sum(ratio < 1.25)),
            "delta2": float(np.sum(ratio < 1.25 ** 2)),
            "delta3": float(np.sum(ratio < 1.25 ** 3))}


def summarise(sums):
    """Pool error sums over images (every valid pixel of the test set counts once).

    Parameters
    ----------
    sums : list of dict
        From :func:`depth_errors`.

    Returns
    -------
    dict
        ``rel``, ``log10``, ``rms`` (metres), ``delta1..3`` (fractions) and ``n``.
    """
    n = sum(s["n"] for s in sums)
    if n == 0:
        return {k: float("nan") for k in METRIC_NAMES} | {"n": 0}
    tot = {k: sum(s[k] for s in sums) for k in ("rel", "log10", "sq", "delta1", "delta2",
                                                 "delta3")}
    return {"rel": tot["rel"] / n, "log10": tot["log10"] / n, "rms": float(np.sqrt(tot["sq"] / n)),
            "delta1": tot["delta1"] / n, "delta2": tot["delta2"] / n,
            "delta3": tot["delta3"] / n, "n": n}


def resample_to(pred, shape):
    """Sample a dense prediction at the pixel centres of a (coarser) truth grid.

    Both maps are taken to cover the same field of view; the value at each
    truth cell centre is taken by bilinear interpolation.

    Parameters
    ----------
    pred : ndarray of shape (H, W)
        Dense prediction (e.g. z-depth, metres).
    shape : tuple of int
        ``(h, w)`` of the truth grid.

    Returns
    -------
    ndarray of shape (h, w), float32
        ``pred`` as float32 (not copied) when it already has that shape;
        edges replicate outward.
    """
    import cv2

    pred = np.asarray(pred, dtype=np.float32)
    if pred.shape == tuple(shape):
        return pred
    h, w = shape
    H, W = pred.shape
    r = (np.arange(h) + 0.5) * H / h - 0.5
    c = (np.arange(w) + 0.5) * W / w - 0.5
    mr, mc = np.meshgrid(r.astype(np.float32), c.astype(np.float32), indexing="ij")
    return cv2.remap(pred, mc, mr, interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


#: Make3D's evaluation protocols: truth range limit in metres (C1: < 70 m, C2: < 80 m).
PROTOCOLS = {"c1": 70.0, "c2": 80.0, "all": None}


def compare_to_truth(pred_z, truth, truth_kind, intrinsics, *, max_truth=None, scale="none"):
    """Error sums of a z-depth prediction against truth of either kind.

    The prediction is resampled to the truth's grid (Make3D's laser grid is
    55x305) and converted to the truth's kind (range along the ray for
    Make3D's laser data), so range is compared with range.

    Parameters
    ----------
    pred_z : ndarray of shape (H, W)
        Predicted z-depth, metres.
    truth : ndarray of shape (h, w)
        True depth, metres, NaN unknown.
    truth_kind : {"z", "range"}
    intrinsics : CameraIntrinsics
        Of the photo (H, W).
    max_truth : float, optional
        Only truth below this counts (the C1/C2 protocols).
    scale : {"none", "median"}
        ``"median"`` multiplies the prediction by the median of truth /
        prediction over the counted pixels first: the errors of the depth's
        shape alone, without its overall scale (for models trained on another
        kind of scene, e.g. synthetic streets tested on rooms).

    Returns
    -------
    dict
        As :func:`depth_errors`.

    Raises
    ------
    InvalidInputError
        If ``scale`` or ``truth_kind`` is unknown.
    """
    if scale not in ("none", "median"):
        raise InvalidInputError(f"scale must be 'none' or 'median', got {scale!r}")
    from make3d.core.camera import z_to_range

    pred = resample_to(pred_z, truth.shape)
    if truth_kind == "range":
        pred = z_to_range(pred, intrinsics)
    elif truth_kind != "z":
        raise InvalidInputError(f"unknown depth kind {truth_kind!r}; expected 'z' or 'range'")
    mask = None
    if max_truth is not None:
        with np.errstate(invalid="ignore"):
            mask = np.asarray(truth) < max_truth
    if scale == "median":
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.asarray(truth, np.float64) / pred
            ok = np.isfinite(ratio) & (ratio > 0) & (True if mask is None else mask)
        if ok.any():
            pred = pred * np.median(ratio[ok])
    return depth_errors(pred, truth, mask)
