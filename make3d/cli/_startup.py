"""Start-up of a ``make3d`` command: numpy's developer tools load on first use only.

SciPy 1.17's vendored array-api-compat (``clone_module``) reads every name
in ``dir(numpy)`` when ``scipy.sparse`` is first imported, and numpy 2 lists
its lazily loaded submodules there, so every command imported
``numpy.f2py`` (its Fortran parser compiles many regular expressions and
imports charset_normalizer) and ``numpy.testing``, which nothing in a
command uses: about 55 and 25 ms of the ~0.25 s that numpy, scipy.sparse,
OpenCV and scikit-image take to import (median of 7 fresh processes each, on
this project's 2-core test machine), out of ~1.3 s for ``make3d depth`` of
a 640x480 photo.

:func:`defer_numpy_tools` registers those submodules as lazy modules
(:class:`importlib.util.LazyLoader`): a later ``import numpy.f2py`` or
``numpy.testing.assert_allclose`` still works, and the module runs in full
on its first attribute access.  The ``make3d`` command group does this
before it imports a built-in subcommand (so a program that runs the group
in-process, through click's ``CliRunner`` for instance, gets it too); the
library's functions never change numpy's modules.  Before Python 3.13 a
lazy module's first use is not thread-safe (threads touching it at once
can see a half-loaded module), so there only ``numpy.f2py`` is deferred,
which no library touches at run time; ``numpy.testing`` is deferred from
3.13 on.
"""

import importlib.util
import sys

#: numpy submodules that no command uses, loaded on first use.
DEFERRED = ("numpy.f2py",) + (("numpy.testing",) if sys.version_info >= (3, 13) else ())


def defer_numpy_tools(names=DEFERRED):
    """Register numpy submodules as lazy modules, unless already imported.

    Parameters
    ----------
    names : sequence of str
        Full names of numpy submodules.

    Returns
    -------
    list of str
        The names now registered as lazy modules: none once scipy is
        imported (SciPy 1.17 and later have loaded them then) or once they
        are imported.
    """
    if "scipy" in sys.modules:
        return []
    import numpy

    done = []
    for name in names:
        parent, _, child = name.rpartition(".")
        if name in sys.modules or parent != numpy.__name__:
            continue
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            continue
        if spec is None or spec.loader is None:
            continue
        loader = importlib.util.LazyLoader(spec.loader)
        spec.loader = loader
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        loader.exec_module(module)
        # numpy's module __getattr__ would import it again (and recurse): the attribute
        # is set as a finished import sets it
        setattr(numpy, child, module)
        done.append(name)
    return done
