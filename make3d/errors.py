"""The make3d exception family.

Every error raised on purpose by make3d derives from :class:`Make3DError` and
from the builtin that fits it, so callers can catch either.  The command line
turns a :class:`Make3DError` into one line on stderr and a non-zero exit.
"""


class Make3DError(Exception):
    """Raised for any error that make3d reports to its user."""


class InvalidInputError(Make3DError, ValueError):
    """Raised when an argument or input file has the wrong content or shape."""


class FormatError(Make3DError, OSError):
    """Raised when a file cannot be read or written in the expected format."""


class SolverError(Make3DError, RuntimeError):
    """Raised when an optimisation fails; ``status`` holds the solver's own status."""

    def __init__(self, message, *, status=None):
        super().__init__(message)
        self.status = status


class ModelError(FormatError):
    """Raised when a model file is missing, corrupt or of another format version."""


class DeviceError(Make3DError, OSError):
    """Raised when a serial device does not answer as expected."""


class DependencyNotInstalled(Make3DError, ImportError):
    """Raised when an optional dependency is needed but not installed."""


class KernelsNotBuilt(DependencyNotInstalled):
    """Raised when make3d runs from a source checkout whose compiled kernels are not built."""

    def __init__(self, module, cause=None):
        super().__init__(
            f"make3d's compiled kernels ({module}) are not built in this copy of make3d "
            f"({cause}); run `pip install -e .` in the checkout, or install make3d with "
            f"`pip install .` and run it from outside the checkout")


def import_kernels(name):
    """Import the compiled module ``make3d.core.<name>``, or raise :class:`KernelsNotBuilt`."""
    import importlib

    try:
        return importlib.import_module(f"make3d.core.{name}")
    except ImportError as e:
        raise KernelsNotBuilt(f"make3d.core.{name}", e) from e
