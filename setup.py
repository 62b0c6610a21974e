"""The compiled fusion core (backend/imulab/fusion/_core.c), built by `pip install` like any
extension; everything else is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "imulab.fusion._core",
            sources=["backend/imulab/fusion/_core.c"],
            define_macros=[("IMULAB_PYMODULE", "1")],
            extra_compile_args=["-O2"],
            libraries=["m"],
        )
    ]
)
