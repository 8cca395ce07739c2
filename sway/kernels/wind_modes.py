"""Compiled (numba, cached) sum of a turbulent wind's Fourier modes at many points.

:meth:`sway.wind.WindTurbulent._sum_modes` calls :func:`sum_modes` when numba is there (imported
lazily, on the first sample of a turbulent wind). It is the same sum as the numpy path, one point
at a time, so no (N, M) phase array is written and read back and no small-inner-dimension BLAS
matrix product is paid for (those, not the cosines, were most of the numpy path's time at 2 000
points and 128 modes). Equal to the numpy path to round-off (tests/sway/test_kernels_assembly.py).
"""

import math

from numba import njit

__all__ = ["sum_modes"]


@njit(cache=True, error_model="numpy")
def sum_modes(position, wavevector, phase0, amplitude, out):  # pragma: no cover - compiled
    """``out[i] = sum_m cos(k_m . x_i + phase0_m) a_m``.

    Args:
        position: [m], (N, 3). wavevector: k_m [rad/m], (M, 3). phase0: [rad], (M,).
        amplitude: a_m [m/s], (M, 3). out: [m/s], (N, 3), written.
    """
    m = wavevector.shape[0]
    for i in range(position.shape[0]):
        x0 = position[i, 0]
        x1 = position[i, 1]
        x2 = position[i, 2]
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for j in range(m):
            c = math.cos(x0 * wavevector[j, 0] + x1 * wavevector[j, 1] + x2 * wavevector[j, 2] + phase0[j])
            s0 += c * amplitude[j, 0]
            s1 += c * amplitude[j, 1]
            s2 += c * amplitude[j, 2]
        out[i, 0] = s0
        out[i, 1] = s1
        out[i, 2] = s2
