"""Compiled kernels of the sway model (numba, cached): plain functions over the model's arrays.

Importing this package imports no numba; the compiled modules load on first use.
"""

from sway.kernels.explicit import KERNELS, ExplicitKernel, compiled_available, explicit_kernel_for

__all__ = ["ExplicitKernel", "KERNELS", "compiled_available", "explicit_kernel_for"]
