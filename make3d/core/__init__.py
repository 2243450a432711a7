"""Pure numerics of make3d: cameras, filters, superpixels, features, MRFs, learning.

Nothing here reads files, prints, or imports click or pybullet.
"""
