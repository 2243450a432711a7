"""Build of make3d's compiled kernels (the metadata is in setup.cfg).

The kernels are Cython modules compiled when make3d is installed: a user's
first run starts at full speed (numba, used before, compiled them on first use
for ~16 s and then spent ~0.6 s of every command importing numba and loading
its cache).  ``pip install .`` needs a C compiler; Cython itself comes from
the build requirements in pyproject.toml.
"""

from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

#: Per-module flags for gcc/clang.  The L1 kernels may reassociate and contract
#: floating-point sums (vectorised reductions), keeping NaN and infinity
#: semantics; the segmentation keeps exact float32 arithmetic (it must order
#: edges exactly as scikit-image does).
_FLAGS = {
    # -O2 measured 8-15% faster than -O3 here; no contraction into FMAs, which would
    # make the float32 edge costs (and the order of near-ties) depend on the target
    "make3d.core._felzenszwalb": ["-O2", "-ffp-contract=off"],
    "make3d.core._stereo_kernels": ["-O3", "-ffp-contract=off"],
    "make3d.core._l1_kernels": ["-O3", "-fassociative-math", "-fno-signed-zeros",
                                "-fno-trapping-math", "-freciprocal-math",
                                "-ffp-contract=fast"],
}


class BuildExt(build_ext):
    """Adds the flags above where the compiler understands them (not MSVC)."""

    def build_extensions(self):
        if self.compiler.compiler_type == "unix":
            for ext in self.extensions:
                # -g0: no debug symbols (Python's own CFLAGS ask for them; 4 MB of 4.2)
                ext.extra_compile_args = list(ext.extra_compile_args) + _FLAGS[ext.name] + ["-g0"]
        super().build_extensions()


extensions = [Extension(name, [name.replace(".", "/") + ".pyx"]) for name in _FLAGS]

setup(ext_modules=cythonize(extensions, language_level=3, quiet=True),
      cmdclass={"build_ext": BuildExt})
