"""Compiled kernels of the sway model (numba, cached): plain functions over the model's arrays.

Importing this package imports no numba; the compiled modules load on first use.
"""

from sway.kernels.explicit import ExplicitKernel, compiled_available

__all__ = ["ExplicitKernel", "compiled_available"]
