"""The compiled geometry kernels; everything else about the package is in pyproject.toml.

``optional=True``: without a C compiler the install still succeeds and
ptm_drake.geometry runs on its numpy code (it logs that the kernels are missing;
CI sets PTM_DRAKE_REQUIRE_KERNELS=1 so a missing build fails a test there).
"""

from Cython.Build import cythonize
from setuptools import Extension, setup

kernels = Extension(
    "ptm_drake._geometry_kernels",
    ["ptm_drake/_geometry_kernels.pyx"],
    depends=["ptm_drake/_planner_loops.pxi", "ptm_drake/_postprocess_loops.pxi", "ptm_drake/_occupancy_loops.pxi"],
    # No fused multiply-add: the kernels round exactly as the numpy reference does.
    extra_compile_args=["-O3", "-ffp-contract=off"],
    optional=True,
)

setup(ext_modules=cythonize([kernels], compiler_directives={"language_level": "3"}))
