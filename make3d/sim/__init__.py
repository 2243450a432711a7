"""Simulated worlds rendered off-screen with pybullet, with exact ground truth.

Each world is generated from a seed (same seed, same world, same pixels) and
follows the Gymnasium conventions of :mod:`make3d.sim.world`.  Worlds are
registered here by name with a string entry point, so importing
``make3d.sim`` stays cheap and pybullet (``pip install pybullet``, the ``sim`` extra) is
imported only when a world is made.

>>> sorted(WORLDS)
['dishwasher', 'door', 'forest', 'indoor', 'outdoor', 'tabletop']
"""

import importlib

from make3d.errors import InvalidInputError

__all__ = ["WORLDS", "MAX_COUNT", "world_class", "make_world"]

#: World name -> "module:Class".
#: Most samples in one synth folder (file names are NNNNNN).
MAX_COUNT = 1_000_000

WORLDS = {
    "outdoor": "make3d.sim.outdoor:OutdoorWorld",
    "indoor": "make3d.sim.indoor:IndoorWorld",
    "forest": "make3d.sim.forest:ForestWorld",
    "tabletop": "make3d.sim.tabletop:TabletopWorld",
    "dishwasher": "make3d.sim.tabletop:DishwasherWorld",
    "door": "make3d.sim.door:DoorWorld",
}


def world_class(name):
    """The class of a registered world.

    Parameters
    ----------
    name : str
        A key of :data:`WORLDS` (``make3d synth``'s world names).

    Returns
    -------
    type
        The :class:`make3d.sim.world.SimWorld` subclass (its module is
        imported on first use).

    Raises
    ------
    InvalidInputError
        If ``name`` is not in :data:`WORLDS`.
    """
    target = WORLDS.get(name)
    if target is None:
        raise InvalidInputError(f"unknown world {name!r}; choose one of {', '.join(sorted(WORLDS))}")
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)


def make_world(name, **kwargs):
    """Make a registered world, e.g. ``make_world("outdoor", width=320, height=240)``.

    Parameters
    ----------
    name : str
        A key of :data:`WORLDS`.
    **kwargs
        Passed to the world's constructor (see :class:`make3d.sim.world.SimWorld`).

    Returns
    -------
    SimWorld
    """
    return world_class(name)(**kwargs)
