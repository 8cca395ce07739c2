"""Compiled kernels of branch contact: capsule BVH build/refit/self-query and segment closest points.

Imported lazily by :mod:`sway.contact` (never at ``import treesway``): it needs numba. Every kernel
is a plain loop, ``@njit(cache=True)``; :func:`sway.contact.crossings_brute_force` is the numpy
oracle the tests compare them with.

Capsule ``i`` is the node segment from node ``seg_a[i]`` to node ``seg_b[i]``, radius
``(1 - s) rad_a[i] + s rad_b[i]`` at the axis parameter ``s`` in [0, 1]. A pair's depth is
``r_i(s) + r_j(t) - |P_i(s) - Q_j(t)|`` at the axes' closest points ``(s, t)`` (positive: they
interpenetrate).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["closest_parameters", "build_bvh", "refit_bvh", "self_query", "LEAF_SIZE"]

#: Segments per BVH leaf.
LEAF_SIZE = 4

#: Relative threshold under which two segments count as parallel: (a e - b^2) <= PARALLEL * a e.
PARALLEL = 1e-12
#: Squared length (relative to the scene's squared length scale) under which a segment is a point.
DEGENERATE = 1e-24


@njit(cache=True)
def _clamp01(v):
    if v < 0.0:
        return 0.0
    if v > 1.0:
        return 1.0
    return v


@njit(cache=True)
def closest_parameters(p0x, p0y, p0z, p1x, p1y, p1z, q0x, q0y, q0z, q1x, q1y, q1z):
    """Axis parameters (s, t) in [0, 1] of the closest points of segments P0P1 and Q0Q1.

    Ericson's clamped solution (Real-Time Collision Detection, 5.1.9); degenerate (point)
    segments and parallel ones are handled: for parallel overlapping segments the point taken
    is the middle of the overlap (the closest points are not unique there), so the choice is
    well-defined and central for a contact force.
    """
    d1x = p1x - p0x
    d1y = p1y - p0y
    d1z = p1z - p0z
    d2x = q1x - q0x
    d2y = q1y - q0y
    d2z = q1z - q0z
    rx = p0x - q0x
    ry = p0y - q0y
    rz = p0z - q0z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    scale = a + e + rx * rx + ry * ry + rz * rz
    tiny = DEGENERATE * scale
    if a <= tiny and e <= tiny:
        return 0.0, 0.0
    if a <= tiny:
        return 0.0, _clamp01(f / e)
    c = d1x * rx + d1y * ry + d1z * rz
    if e <= tiny:
        return _clamp01(-c / a), 0.0
    b = d1x * d2x + d1y * d2y + d1z * d2z
    denom = a * e - b * b
    if denom > PARALLEL * a * e:
        s = _clamp01((b * f - c * e) / denom)
    else:
        # parallel: Q's ends project to s0, s1 on P's line; take the middle of the overlap
        s0 = -c / a
        s1 = (b - c) / a
        lo = min(s0, s1)
        hi = max(s0, s1)
        lo = max(lo, 0.0)
        hi = min(hi, 1.0)
        if lo <= hi:
            s = 0.5 * (lo + hi)
        else:
            s = _clamp01(0.5 * (s0 + s1))
    t = (b * s + f) / e
    if t < 0.0:
        t = 0.0
        s = _clamp01(-c / a)
    elif t > 1.0:
        t = 1.0
        s = _clamp01((b - c) / a)
    return s, t


@njit(cache=True)
def build_bvh(centroid, leaf_size):
    """Top-down BVH over points (the capsules' centroids), median split on the longest axis.

    Args:
        centroid: (S, 3).
        leaf_size: most segments per leaf.

    Returns:
        order: (S,) segment index at each sorted position (leaves hold contiguous ranges).
        node_lo, node_hi: (B,) range of sorted positions each BVH node covers.
        node_left, node_right: (B,) children (-1 for a leaf). Nodes are in pre-order, so children
            come after their parent (refit walks them backwards).
    """
    s_count = centroid.shape[0]
    order = np.arange(s_count)
    cap = 2 * s_count + 1  # leaves hold at least one segment: at most 2 S - 1 nodes
    node_lo = np.empty(cap, np.int64)
    node_hi = np.empty(cap, np.int64)
    node_left = np.full(cap, -1, np.int64)
    node_right = np.full(cap, -1, np.int64)
    if s_count == 0:
        return order, node_lo[:0], node_hi[:0], node_left[:0], node_right[:0]
    stack = np.empty(128, np.int64)
    count = 1
    node_lo[0] = 0
    node_hi[0] = s_count
    top = 0
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        nd = stack[top]
        lo = node_lo[nd]
        hi = node_hi[nd]
        if hi - lo <= leaf_size:
            continue
        mn0 = np.inf
        mn1 = np.inf
        mn2 = np.inf
        mx0 = -np.inf
        mx1 = -np.inf
        mx2 = -np.inf
        for k in range(lo, hi):
            c = order[k]
            mn0 = min(mn0, centroid[c, 0])
            mx0 = max(mx0, centroid[c, 0])
            mn1 = min(mn1, centroid[c, 1])
            mx1 = max(mx1, centroid[c, 1])
            mn2 = min(mn2, centroid[c, 2])
            mx2 = max(mx2, centroid[c, 2])
        axis = 0
        ext = mx0 - mn0
        if mx1 - mn1 > ext:
            axis = 1
            ext = mx1 - mn1
        if mx2 - mn2 > ext:
            axis = 2
        keys = np.empty(hi - lo)
        for k in range(lo, hi):
            keys[k - lo] = centroid[order[k], axis]
        perm = np.argsort(keys, kind="mergesort")
        seg = order[lo:hi].copy()
        for k in range(hi - lo):
            order[lo + k] = seg[perm[k]]
        mid = (lo + hi) // 2
        left = count
        right = count + 1
        count += 2
        node_lo[left] = lo
        node_hi[left] = mid
        node_lo[right] = mid
        node_hi[right] = hi
        node_left[nd] = left
        node_right[nd] = right
        if top + 2 > stack.shape[0]:
            bigger = np.empty(2 * stack.shape[0], np.int64)
            bigger[:top] = stack[:top]
            stack = bigger
        stack[top] = right
        stack[top + 1] = left
        top += 2
    return order, node_lo[:count], node_hi[:count], node_left[:count], node_right[:count]


@njit(cache=True)
def refit_bvh(position, seg_a, seg_b, inflate, node_lo, node_hi, node_left, node_right, seg_box, node_box):
    """Boxes of every capsule (axis box of its segment grown by ``inflate``) and of every BVH node.

    The capsule arrays are in the BVH's sorted order (row ``k`` is capsule ``order[k]``), so a
    leaf's capsules lie side by side in memory.

    Args:
        position: [m], (N, 3) node positions.
        seg_a, seg_b: (S,) end nodes of each capsule (sorted order).
        inflate: [m], (S,) how much each capsule's box is grown (its largest radius + margin).
        node_lo, node_hi, node_left, node_right: the BVH of :func:`build_bvh`.
        seg_box: out, (S, 6) min xyz, max xyz per capsule (sorted order).
        node_box: out, (B, 6) per BVH node.
    """
    s_count = seg_a.shape[0]
    for i in range(s_count):
        a = seg_a[i]
        b = seg_b[i]
        g = inflate[i]
        for c in range(3):
            pa = position[a, c]
            pb = position[b, c]
            if pa < pb:
                seg_box[i, c] = pa - g
                seg_box[i, c + 3] = pb + g
            else:
                seg_box[i, c] = pb - g
                seg_box[i, c + 3] = pa + g
    for nd in range(node_lo.shape[0] - 1, -1, -1):
        left = node_left[nd]
        if left < 0:
            for c in range(3):
                node_box[nd, c] = np.inf
                node_box[nd, c + 3] = -np.inf
            for i in range(node_lo[nd], node_hi[nd]):
                for c in range(3):
                    if seg_box[i, c] < node_box[nd, c]:
                        node_box[nd, c] = seg_box[i, c]
                    if seg_box[i, c + 3] > node_box[nd, c + 3]:
                        node_box[nd, c + 3] = seg_box[i, c + 3]
        else:
            right = node_right[nd]
            for c in range(3):
                node_box[nd, c] = min(node_box[left, c], node_box[right, c])
                node_box[nd, c + 3] = max(node_box[left, c + 3], node_box[right, c + 3])


@njit(cache=True)
def _excluded(i, j, excl_ptr, excl_idx):
    """True when j is in capsule i's sorted exclusion list."""
    lo = excl_ptr[i]
    hi = excl_ptr[i + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        v = excl_idx[mid]
        if v == j:
            return True
        if v < j:
            lo = mid + 1
        else:
            hi = mid
    return False


@njit(cache=True)
def self_query(position, seg_a, seg_b, rad_a, rad_b, order, node_lo, node_hi, node_left, node_right,
               seg_box, node_box, excl_ptr, excl_idx, margin_abs, margin_rel,
               out_i, out_j, out_s, out_t, out_depth):
    """All capsule pairs whose depth exceeds ``-(margin_abs + margin_rel (r_i + r_j))``.

    ``seg_a, seg_b, rad_a, rad_b, seg_box`` are in the BVH's sorted order (row ``k`` is capsule
    ``order[k]``); exclusions and outputs use capsule indices. Pairs that share a node and pairs in
    the exclusion lists (CSR ``excl_ptr``/``excl_idx`` by capsule index, sorted per row,
    symmetric) are skipped. Each pair is reported once with capsule indices ``i < j``.

    Returns:
        The number of pairs found; only the first ``out_i.shape[0]`` are written (call again
        with larger outputs when the count exceeds it).
    """
    cap = out_i.shape[0]
    found = 0
    n_nodes = node_lo.shape[0]
    if n_nodes == 0:
        return 0
    stack = np.empty(256, np.int64)
    for p in range(order.shape[0]):
        i = order[p]
        b0 = seg_box[p, 0]
        b1 = seg_box[p, 1]
        b2 = seg_box[p, 2]
        b3 = seg_box[p, 3]
        b4 = seg_box[p, 4]
        b5 = seg_box[p, 5]
        ia = seg_a[p]
        ib = seg_b[p]
        top = 1
        stack[0] = 0
        while top > 0:
            top -= 1
            nd = stack[top]
            if node_hi[nd] <= p + 1:
                continue  # every capsule here sits at a sorted position <= p: pair seen from the other side
            if (node_box[nd, 0] > b3 or node_box[nd, 3] < b0 or node_box[nd, 1] > b4 or node_box[nd, 4] < b1
                    or node_box[nd, 2] > b5 or node_box[nd, 5] < b2):
                continue
            left = node_left[nd]
            if left >= 0:
                if top + 2 > stack.shape[0]:
                    bigger = np.empty(2 * stack.shape[0], np.int64)
                    bigger[:top] = stack[:top]
                    stack = bigger
                stack[top] = left
                stack[top + 1] = node_right[nd]
                top += 2
                continue
            for q in range(max(node_lo[nd], p + 1), node_hi[nd]):
                if (seg_box[q, 0] > b3 or seg_box[q, 3] < b0 or seg_box[q, 1] > b4 or seg_box[q, 4] < b1
                        or seg_box[q, 2] > b5 or seg_box[q, 5] < b2):
                    continue
                ja = seg_a[q]
                jb = seg_b[q]
                if ja == ia or ja == ib or jb == ia or jb == ib:
                    continue
                j = order[q]
                if _excluded(i, j, excl_ptr, excl_idx):
                    continue
                # the pair is always evaluated as (lower index, higher index): the same arithmetic
                # as the brute-force oracle, whatever order the BVH visits it in
                if i < j:
                    u = i
                    w = j
                    ua = ia
                    ub = ib
                    wa = ja
                    wb = jb
                    pu = p
                    pw = q
                else:
                    u = j
                    w = i
                    ua = ja
                    ub = jb
                    wa = ia
                    wb = ib
                    pu = q
                    pw = p
                s, t = closest_parameters(position[ua, 0], position[ua, 1], position[ua, 2],
                                          position[ub, 0], position[ub, 1], position[ub, 2],
                                          position[wa, 0], position[wa, 1], position[wa, 2],
                                          position[wb, 0], position[wb, 1], position[wb, 2])
                dx = (position[ua, 0] + s * (position[ub, 0] - position[ua, 0])
                      - (position[wa, 0] + t * (position[wb, 0] - position[wa, 0])))
                dy = (position[ua, 1] + s * (position[ub, 1] - position[ua, 1])
                      - (position[wa, 1] + t * (position[wb, 1] - position[wa, 1])))
                dz = (position[ua, 2] + s * (position[ub, 2] - position[ua, 2])
                      - (position[wa, 2] + t * (position[wb, 2] - position[wa, 2])))
                ru = rad_a[pu] + s * (rad_b[pu] - rad_a[pu])
                rw = rad_a[pw] + t * (rad_b[pw] - rad_a[pw])
                depth = ru + rw - np.sqrt(dx * dx + dy * dy + dz * dz)
                if depth > -(margin_abs + margin_rel * (ru + rw)):
                    if found < cap:
                        out_i[found] = u
                        out_j[found] = w
                        out_s[found] = s
                        out_t[found] = t
                        out_depth[found] = depth
                    found += 1
    return found
