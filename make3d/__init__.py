"""make3d: metric depth and textured 3D models from ordinary photographs.

A re-creation of the Make3D system (Saxena, Sun and Ng; Saxena's 2009 Stanford
dissertation). See ``README.md`` for the command-line tool and ``make3d.core``
for the library API.
"""

__version__ = "0.1.0"
