"""Only the optional C epilogue lives here; everything else is in pyproject.toml.

``optional=True``: where no C compiler is found the build goes on without it, and
gltfbake.kernel uses its numpy path (the same output bytes, about a fifth slower)."""
from setuptools import Extension, setup

setup(ext_modules=[Extension("gltfbake.skin._interleave", ["gltfbake/skin/_interleave.c"],
                             depends=["gltfbake/skin/_ryu.h"], optional=True,
                             extra_compile_args=["-O3", "-ffp-contract=off", "-fno-math-errno"])])
