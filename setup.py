"""Build of the optional compiled kernel (beadflow.model._kernel); everything else is in pyproject.toml.

The extension is optional: without a C compiler the install still succeeds and the solver runs its
numpy path (beadflow.model.kernel.available() says which). ``-ffp-contract=off`` keeps the compiler
from fusing multiply-adds, so the kernel's elementwise arithmetic rounds as numpy's does.
"""
import sys

from setuptools import Extension, setup

args = [] if sys.platform == "win32" else ["-O2", "-ffp-contract=off"]

setup(
    ext_modules=[
        Extension("beadflow.model._kernel", ["src/beadflow/model/_kernel.c"], extra_compile_args=args, optional=True),
    ],
)
