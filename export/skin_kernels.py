"""Compiled (numba) bounds of skinned geometry: ``export.usd``'s extents without posing every point.

Imported lazily by :mod:`export.usd` when it bounds a mesh. The arithmetic is
:func:`export.skinning.skin_points`' own, operation for operation (no fused multiply-adds: numba
does not contract without ``fastmath``), so the boxes are the numpy path's to the last bit
(``tests/export/test_skin_kernels.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["skinned_box"]


@njit(cache=True)
def _skinned_box(point, joint_index, joint_weight, node_rest, frames, delta, pad, out):
    frame_count = frames.shape[0]
    point_count = point.shape[0]
    influences = joint_index.shape[1]
    for f in range(frame_count):
        lo0 = np.inf
        lo1 = np.inf
        lo2 = np.inf
        hi0 = -np.inf
        hi1 = -np.inf
        hi2 = -np.inf
        for v in range(point_count):
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for c in range(influences):
                j = joint_index[v, c]
                w = joint_weight[v, c]
                vx = point[v, 0] - node_rest[j, 0]
                vy = point[v, 1] - node_rest[j, 1]
                vz = point[v, 2] - node_rest[j, 2]
                x = delta[f, j, 0]
                y = delta[f, j, 1]
                z = delta[f, j, 2]
                qw = delta[f, j, 3]
                tx = 2.0 * (y * vz - z * vy)
                ty = 2.0 * (z * vx - x * vz)
                tz = 2.0 * (x * vy - y * vx)
                s0 = s0 + w * (frames[f, j, 0] + (vx + qw * tx + (y * tz - z * ty)))
                s1 = s1 + w * (frames[f, j, 1] + (vy + qw * ty + (z * tx - x * tz)))
                s2 = s2 + w * (frames[f, j, 2] + (vz + qw * tz + (x * ty - y * tx)))
            g = pad[v]
            lo0 = min(lo0, s0 - g)
            lo1 = min(lo1, s1 - g)
            lo2 = min(lo2, s2 - g)
            hi0 = max(hi0, s0 + g)
            hi1 = max(hi1, s1 + g)
            hi2 = max(hi2, s2 + g)
        out[f, 0, 0] = lo0
        out[f, 0, 1] = lo1
        out[f, 0, 2] = lo2
        out[f, 1, 0] = hi0
        out[f, 1, 1] = hi1
        out[f, 1, 2] = hi2


def skinned_box(point: np.ndarray, joint_index: np.ndarray, joint_weight: np.ndarray, node_rest: np.ndarray,
                frames: np.ndarray, delta: np.ndarray, pad: np.ndarray | None = None) -> np.ndarray:
    """Bounding box of linear-blend skinned points (each grown by ``pad`` [m]) at every frame, shape (F, 2, 3).

    Args as :func:`export.skinning.skin_points` (``node_position`` = ``frames``, (F, n, 3); ``joint_delta`` =
    ``delta``, (F, n, 4)); ``pad``: [m], shape (v,), or None. Needs finite input (the numpy path's
    min/max would carry a NaN through; this one would drop it).
    """
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    point = f64(point)
    pad = np.zeros(point.shape[0]) if pad is None else f64(np.broadcast_to(pad, (point.shape[0],)))
    out = np.empty((frames.shape[0], 2, 3))
    _skinned_box(point, np.ascontiguousarray(joint_index, dtype=np.int64), f64(joint_weight), f64(node_rest),
                 f64(frames), f64(delta), pad, out)
    return out
