"""Pure numerics of make3d: cameras, filters, superpixels, features, MRFs, learning.

Nothing here reads files, prints, or imports click or pybullet.

The main entry points can be imported from here directly (each loads its module
when first used, so ``import make3d.core`` stays cheap)::

    from make3d.core import estimate_depth, estimate_stereo_depth, StereoCalib, build_mesh
"""

import importlib

#: name -> the module that defines it
_ENTRY_POINTS = {
    "CameraIntrinsics": "make3d.core.camera",
    "estimate_depth": "make3d.core.depth",
    "estimate_stereo_depth": "make3d.core.stereo",
    "StereoCalib": "make3d.core.stereo",
    "build_mesh": "make3d.core.mesh",
}

__all__ = sorted(_ENTRY_POINTS)


def __getattr__(name):
    module = _ENTRY_POINTS.get(name)
    if module is None:
        raise AttributeError(f"module 'make3d.core' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_ENTRY_POINTS))
