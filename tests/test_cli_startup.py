"""A command's start-up defers numpy's developer tools (make3d.cli._startup)."""

import subprocess
import sys

SCRIPT = r"""
import sys
from make3d.cli.main import cli
cli.get_command(None, "depth")      # what the group does before running a command
import scipy.sparse, scipy.sparse.linalg
from make3d.cli._startup import DEFERRED
inner = {"numpy.f2py": "numpy.f2py.crackfortran", "numpy.testing": "numpy.testing._private.utils"}
loaded = [inner[m] for m in DEFERRED if inner[m] in sys.modules]
import numpy, numpy.testing
numpy.testing.assert_allclose([1.0], [1.0])          # still there, loaded on use
from numpy.testing import assert_array_equal
assert callable(numpy.f2py.get_include)
print(loaded, "numpy.testing._private.utils" in sys.modules)
"""


def test_scipy_import_leaves_f2py_and_testing_for_first_use():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         check=True).stdout.split("\n")[0]
    assert out == "[] True"


def test_no_deferral_once_scipy_is_imported():
    import scipy.sparse  # noqa: F401  (the test process has it)

    from make3d.cli._startup import defer_numpy_tools

    assert defer_numpy_tools() == []
