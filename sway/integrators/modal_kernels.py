"""Compiled kernels of the modal integrator's step for large trees (numba, cached): drag and segment lengths.

Each is a plain loop over the nodes in tree order doing the arithmetic of the numpy code it
replaces (``sway.integrators.modal._NodeDrag`` and the length-keeping rebuild), so its results equal it to
round-off (tests hold them to 1e-12); one pass instead of about twenty array calls, which is what a
step of a 2 000-node tree spends most of its non-BLAS time on. Imported only by the modal
integrator, for trees above 64 nodes (small trees keep their dense numpy paths).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["drag_two_winds", "rebuild_lengths"]


@njit(cache=True, error_model="numpy")
def drag_two_winds(x, v, w0, w1, parent, half, iso, scale, out):  # pragma: no cover - compiled
    """The drag [N] at positions ``x`` and velocities ``v`` (N, 3) in winds ``w0`` and ``w1`` into
    ``out`` (2, N, 3): isotropic part ``iso |u|``, each segment's cross-flow part ``half |u| |sin
    theta|`` at both its ends, times ``scale`` (``0.5 rho_air``, zero on fixed nodes), along ``u = w - v``."""
    n = x.shape[0]
    coef = np.empty((2, n))
    for b in range(2):
        w = w0 if b == 0 else w1
        for i in range(n):
            r0 = w[i, 0] - v[i, 0]
            r1 = w[i, 1] - v[i, 1]
            r2 = w[i, 2] - v[i, 2]
            out[b, i, 0] = r0
            out[b, i, 1] = r1
            out[b, i, 2] = r2
            coef[b, i] = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) * iso[i]
    for s in range(n - 1):
        c = s + 1
        p = parent[s]
        l0 = x[c, 0] - x[p, 0]
        l1 = x[c, 1] - x[p, 1]
        l2 = x[c, 2] - x[p, 2]
        length = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        t0 = l0 / length
        t1 = l1 / length
        t2 = l2 / length
        for b in range(2):
            for e in (c, p):
                r0 = out[b, e, 0]
                r1 = out[b, e, 1]
                r2 = out[b, e, 2]
                tu = r0 * t0 + r1 * t1 + r2 * t2
                c2 = (r0 * r0 + r1 * r1 + r2 * r2) - tu * tu
                if c2 < 0.0:
                    c2 = 0.0
                coef[b, e] += math.sqrt(c2) * half[s]
    for b in range(2):
        for i in range(n):
            k = coef[b, i] * scale[i]
            out[b, i, 0] *= k
            out[b, i, 1] *= k
            out[b, i, 2] *= k


@njit(cache=True, error_model="numpy")
def rebuild_lengths(linear, parent, grown, fixed, out):  # pragma: no cover - compiled
    """``out`` (N, 3) = the shape with the segment directions of ``linear`` and the ``grown`` lengths,
    rebuilt from the root in tree order (parents first); fixed nodes stay where ``linear`` has them."""
    n = linear.shape[0]
    for c in range(3):
        out[0, c] = linear[0, c]
    for k in range(1, n):
        if fixed[k]:
            for c in range(3):
                out[k, c] = linear[k, c]
            continue
        p = parent[k - 1]
        d0 = linear[k, 0] - linear[p, 0]
        d1 = linear[k, 1] - linear[p, 1]
        d2 = linear[k, 2] - linear[p, 2]
        f = grown[k - 1] / math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        out[k, 0] = out[p, 0] + d0 * f
        out[k, 1] = out[p, 1] + d1 * f
        out[k, 2] = out[p, 2] + d2 * f
