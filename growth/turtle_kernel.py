"""The compiled turtle (numba): the word as symbol codes and a flat parameter array, one pass.

``growth.turtle.interpret`` uses this for every word it can draw; the per-module Python turtle
(``growth.turtle._interpret_python``) is the reference it is tested against. Polygons (``{ . G }``,
the species' leaf clusters) are walked here too: the kernel records each polygon's vertices and
keeps a leaf slot where its ``}`` stands, and :func:`run` turns the outlines into leaves with the
Python turtle's own ``_polygon_leaf`` (so the leaves come out in the same order, with the same
numbers). The word is
walked in chunks with the whole turtle state kept in arrays between calls, so Ctrl-C is handled
between chunks. This module imports numba; growth.turtle imports it only when a word is drawn.
"""

from __future__ import annotations

import math
from itertools import chain, repeat
from operator import itemgetter

import numpy as np
from numba import njit

__all__ = ["CODES", "encode", "run"]

CODES = {"F": 1, "f": 2, "+": 3, "-": 4, "&": 5, "^": 6, "\\": 7, "/": 8, "|": 9, "$": 10, "@v": 10, "[": 11,
         "]": 12, "!": 13, "'": 14, "~": 15, "@Ts": 16, "@Tp": 17, "{": 18, "}": 19, "G": 20, ".": 21}
_SYMBOL = itemgetter(0)
_PARAMS = itemgetter(1)
CHUNK = 1 << 20
# error codes of the kernel -> reason (the Python turtle's wording)
REASONS = {
    1: "the length must be a finite number of metres",
    2: "the angle must be a finite number of degrees",
    3: "the width must be a finite diameter >= 0 m",
    4: "']' without a matching '['",
    5: "the colour index must be finite",
    6: "@Ts(e) needs one elasticity e >= 0",
    7: "@Tp(x,y,z) needs three finite numbers",
    8: "a leaf must be longer than 0 and at most 1e6 m",
    9: "'}' without a matching '{'",
}


def encode(word):
    """(codes int8, parameter offsets int64 (n+1), flat parameters float64) of a word.

    Three C-level passes over the list (``map``/``itemgetter``/``chain``), no per-module Python.
    """
    n = len(word)
    codes = np.fromiter(map(CODES.get, map(_SYMBOL, word), repeat(0)), dtype=np.int8, count=n)
    counts = np.fromiter(map(len, map(_PARAMS, word)), dtype=np.int64, count=n)
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    flat = np.fromiter(chain.from_iterable(map(_PARAMS, word)), dtype=np.float64, count=int(offsets[-1]))
    return codes, offsets, flat


@njit(cache=True)
def bend(alpha, ax, ay, az, f):
    hx, hy, hz, lx, ly, lz = f[3], f[4], f[5], f[6], f[7], f[8]
    c = math.cos(alpha)
    s = math.sin(alpha)
    k = 1.0 - c
    d = ax * hx + ay * hy + az * hz
    nhx = hx * c + (ay * hz - az * hy) * s + ax * d * k
    nhy = hy * c + (az * hx - ax * hz) * s + ay * d * k
    nhz = hz * c + (ax * hy - ay * hx) * s + az * d * k
    d = ax * lx + ay * ly + az * lz
    nlx = lx * c + (ay * lz - az * ly) * s + ax * d * k
    nly = ly * c + (az * lx - ax * lz) * s + ay * d * k
    nlz = lz * c + (ax * ly - ay * lx) * s + az * d * k
    n = math.sqrt(nhx * nhx + nhy * nhy + nhz * nhz)
    hx, hy, hz = nhx / n, nhy / n, nhz / n
    d = nlx * hx + nly * hy + nlz * hz
    lx, ly, lz = nlx - d * hx, nly - d * hy, nlz - d * hz
    n = math.sqrt(lx * lx + ly * ly + lz * lz)
    lx, ly, lz = lx / n, ly / n, lz / n
    f[3], f[4], f[5], f[6], f[7], f[8] = hx, hy, hz, lx, ly, lz
    f[9], f[10], f[11] = hy * lz - hz * ly, hz * lx - hx * lz, hx * ly - hy * lx

@njit(cache=True)
def set_tropism(f, e, tx, ty, tz):
    t_norm = math.sqrt(tx * tx + ty * ty + tz * tz)
    f[14] = e
    if e > 0 and t_norm > 0:
        f[15], f[16], f[17], f[18], f[19] = tx / t_norm, ty / t_norm, tz / t_norm, e * t_norm, 1.0
    else:
        f[15], f[16], f[17], f[18], f[19] = tx, ty, tz, 0.0, 0.0

@njit(cache=True)
def walk(codes, offsets, flat, start, stop, f, st, fstack, istack, settings, up_y,
         pos, parent, pwidth, pcolor, pbranch, porder, pword, lpoint, lpos, lnrm, lax, llen,
         lpoly, pstack, vpoly, vkind, vpos):
    # polygons: st[8] open polygons (pstack: id, attach point), st[9] polygons begun, st[10] vertices
    # recorded (vpoly: polygon id, vkind: 0 a move vertex, 1 a '.' vertex, vpos: where)
    step, ca0, sa0, width_inc, color_inc, leaf_size, per_step, leaf_factor = (
        settings[0], settings[1], settings[2], settings[3], settings[4], settings[5], settings[6], settings[7])
    deg = math.pi / 180.0
    inf = math.inf
    for i in range(start, stop):
        code = codes[i]
        if code == 0:
            continue
        o = offsets[i]
        np_ = offsets[i + 1] - o
        if code == 1 or code == 2:
            ln = flat[o] if np_ > 0 else step
            if not (-inf < ln < inf):
                return 1, i
            if st[8] > 0:  # inside a polygon: move, and the point is a vertex of its outline
                f[0] += f[3] * ln
                f[1] += f[4] * ln
                f[2] += f[5] * ln
                v = st[10]
                vpoly[v] = pstack[st[8] - 1, 0]
                vkind[v] = 0
                vpos[v, 0], vpos[v, 1], vpos[v, 2] = f[0], f[1], f[2]
                st[10] = v + 1
                continue
            if ln == 0.0:
                continue
            if f[19] != 0.0 and per_step != 0.0:
                f[0] += f[3] * ln
                f[1] += f[4] * ln
                f[2] += f[5] * ln
                tx, ty, tz = f[15], f[16], f[17]
                cx = f[4] * tz - f[5] * ty
                cy = f[5] * tx - f[3] * tz
                cz = f[3] * ty - f[4] * tx
                sn = math.sqrt(cx * cx + cy * cy + cz * cz)
                if sn > 1e-12:
                    bend(f[18] * sn, cx / sn, cy / sn, cz / sn, f)
            elif f[19] != 0.0:
                for half in range(2):
                    tx, ty, tz = f[15], f[16], f[17]
                    hx, hy, hz = f[3], f[4], f[5]
                    cx = hy * tz - hz * ty
                    cy = hz * tx - hx * tz
                    cz = hx * ty - hy * tx
                    sn = math.sqrt(cx * cx + cy * cy + cz * cz)
                    if sn > 1e-12:
                        theta = math.atan2(sn, hx * tx + hy * ty + hz * tz)
                        alpha = theta - 2.0 * math.atan(math.tan(0.5 * theta) * math.exp(-0.5 * f[18] * abs(ln)))
                        bend(alpha, cx / sn, cy / sn, cz / sn, f)
                    if half == 0:
                        f[0] += f[3] * ln
                        f[1] += f[4] * ln
                        f[2] += f[5] * ln
            else:
                f[0] += f[3] * ln
                f[1] += f[4] * ln
                f[2] += f[5] * ln
            if st[4] != 0:  # pending: a new branch starts here
                st[1] = st[3]
                st[3] += 1
                st[2] += 1
                st[4] = 0
            k = st[6]
            pos[k, 0] = f[0]
            pos[k, 1] = f[1]
            pos[k, 2] = f[2]
            parent[k] = st[0]
            pwidth[k] = f[12]
            pcolor[k] = f[13]
            pbranch[k] = st[1]
            porder[k] = st[2]
            pword[k] = i
            st[0] = k
            st[6] = k + 1
        elif code <= 8:
            if np_ > 0:
                a = flat[o] * deg
                if not (-inf < a < inf):
                    return 2, i
                c = math.cos(a)
                s = math.sin(a)
            else:
                c = ca0
                s = sa0
            hx, hy, hz, lx, ly, lz, ux, uy, uz = f[3], f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11]
            if code == 3:
                f[3], f[4], f[5] = hx * c + lx * s, hy * c + ly * s, hz * c + lz * s
                f[6], f[7], f[8] = lx * c - hx * s, ly * c - hy * s, lz * c - hz * s
            elif code == 4:
                f[3], f[4], f[5] = hx * c - lx * s, hy * c - ly * s, hz * c - lz * s
                f[6], f[7], f[8] = lx * c + hx * s, ly * c + hy * s, lz * c + hz * s
            elif code == 5:
                f[3], f[4], f[5] = hx * c - ux * s, hy * c - uy * s, hz * c - uz * s
                f[9], f[10], f[11] = ux * c + hx * s, uy * c + hy * s, uz * c + hz * s
            elif code == 6:
                f[3], f[4], f[5] = hx * c + ux * s, hy * c + uy * s, hz * c + uz * s
                f[9], f[10], f[11] = ux * c - hx * s, uy * c - hy * s, uz * c - hz * s
            elif code == 7:
                f[6], f[7], f[8] = lx * c + ux * s, ly * c + uy * s, lz * c + uz * s
                f[9], f[10], f[11] = ux * c - lx * s, uy * c - ly * s, uz * c - lz * s
            else:
                f[6], f[7], f[8] = lx * c - ux * s, ly * c - uy * s, lz * c - uz * s
                f[9], f[10], f[11] = ux * c + lx * s, uy * c + ly * s, uz * c + lz * s
        elif code == 9:
            for j in range(3, 9):
                f[j] = -f[j]
        elif code == 10:
            cx, cy = -f[4], f[3]
            n = math.sqrt(cx * cx + cy * cy)
            if n > 1e-12:
                f[6], f[7], f[8] = cx / n, cy / n, 0.0
                hx, hy, hz, lx, ly, lz = f[3], f[4], f[5], f[6], f[7], f[8]
                f[9], f[10], f[11] = hy * lz - hz * ly, hz * lx - hx * lz, hx * ly - hy * lx
        elif code == 11:
            t = st[5]
            for j in range(20):
                fstack[t, j] = f[j]
            istack[t, 0] = st[0]
            istack[t, 1] = st[1]
            istack[t, 2] = st[2]
            istack[t, 3] = st[4]
            st[5] = t + 1
            st[4] = 1
        elif code == 12:
            if st[5] == 0:
                return 4, i
            t = st[5] - 1
            for j in range(20):
                f[j] = fstack[t, j]
            st[0] = istack[t, 0]
            st[1] = istack[t, 1]
            st[2] = istack[t, 2]
            st[4] = istack[t, 3]
            st[5] = t
        elif code == 13:
            if np_ > 0:
                w = flat[o]
                if not (w >= 0 and w < inf):
                    return 3, i
                f[12] = w
            else:
                f[12] = max(0.0, f[12] - width_inc)
        elif code == 14:
            if np_ > 0:
                cval = flat[o]
                if not (-inf < cval < inf):
                    return 5, i
                f[13] = cval
            else:
                f[13] += color_inc
        elif code == 15:
            s_len = flat[o] if np_ > 0 else leaf_size
            if not (0 < s_len <= 1e6):
                return 8, i
            half = 0.5 * s_len
            k = st[7]
            lpoint[k] = st[0]
            lpos[k, 0] = f[0] + f[3] * half
            lpos[k, 1] = f[1] + f[4] * half
            lpos[k, 2] = f[2] + f[5] * half
            lnrm[k, 0], lnrm[k, 1], lnrm[k, 2] = f[9], f[10], f[11]
            lax[k, 0], lax[k, 1], lax[k, 2] = f[3], f[4], f[5]
            llen[k] = s_len
            lpoly[k] = -1
            st[7] = k + 1
        elif code == 18:  # '{': a polygon begins where the turtle stands (its first move vertex)
            t = st[8]
            pstack[t, 0] = st[9]
            pstack[t, 1] = st[0]
            v = st[10]
            vpoly[v] = st[9]
            vkind[v] = 0
            vpos[v, 0], vpos[v, 1], vpos[v, 2] = f[0], f[1], f[2]
            st[10] = v + 1
            st[8] = t + 1
            st[9] += 1
        elif code == 19:  # '}': the polygon's leaf slot (filled, or dropped, by run())
            if st[8] == 0:
                return 9, i
            t = st[8] - 1
            k = st[7]
            lpoint[k] = pstack[t, 1]
            lpoly[k] = pstack[t, 0]
            llen[k] = 0.0
            for j in range(3):
                lpos[k, j] = 0.0
                lnrm[k, j] = 0.0
                lax[k, j] = 0.0
            st[7] = k + 1
            st[8] = t
        elif code == 20:  # 'G': inside a polygon, move without drawing (outside: nothing)
            if st[8] > 0:
                ln = flat[o] if np_ > 0 else step
                if not (-inf < ln < inf):
                    return 1, i
                f[0] += f[3] * ln
                f[1] += f[4] * ln
                f[2] += f[5] * ln
        elif code == 21:  # '.': inside a polygon, a vertex of its outline
            if st[8] > 0:
                v = st[10]
                vpoly[v] = pstack[st[8] - 1, 0]
                vkind[v] = 1
                vpos[v, 0], vpos[v, 1], vpos[v, 2] = f[0], f[1], f[2]
                st[10] = v + 1
        elif code == 16:
            if np_ != 1 or not (flat[o] >= 0 and flat[o] < inf):
                return 6, i
            set_tropism(f, flat[o], f[15], f[16], f[17])
        elif code == 17:
            if np_ != 3:
                return 7, i
            x, y, z = flat[o], flat[o + 1], flat[o + 2]
            if not (-inf < x < inf and -inf < y < inf and -inf < z < inf):
                return 7, i
            if up_y:
                y, z = -z, y
            set_tropism(f, f[14], x, y, z)
    return 0, stop

@njit(cache=True)
def radii(parent, drawn, pipe, a, tip):
    n = parent.shape[0]
    r = drawn.copy()
    if pipe:
        acc = np.zeros(n)
        tip_a = tip ** a
        for i in range(n - 1, 0, -1):
            v = acc[i] if acc[i] > 0.0 else tip_a
            acc[i] = v
            acc[parent[i]] += v
        if acc[0] == 0.0:
            acc[0] = tip_a
        for i in range(n):
            r[i] = acc[i] ** (1.0 / a)
        return r
    if n > 1:
        best = -1.0
        for i in range(1, n):
            if parent[i] == 0 and r[i] > best:
                best = r[i]
        if best >= 0.0:
            r[0] = best
    for i in range(1, n):
        if r[i] > r[parent[i]]:
            r[i] = r[parent[i]]
    return r




def run(word, settings, start_frame):
    """Interpret ``word`` with the compiled turtle.

    Returns:
        (point arrays dict, leaf arrays dict) or ``(None, (error code, word index))``. The leaf
        dict has ``area`` only where polygons made leaves (then per leaf; else the caller's
        ``~`` formula holds for all).
    """
    codes, offsets, flat = encode(word)
    n = codes.shape[0]
    n_moves = int(np.count_nonzero((codes == 1) | (codes == 2)))
    n_points = n_moves + 1
    n_open = int(np.count_nonzero(codes == 18))
    n_leaves = int(np.count_nonzero(codes == 15)) + int(np.count_nonzero(codes == 19))
    n_vertices = n_moves + n_open + int(np.count_nonzero(codes == 21)) if n_open else 0
    depth = int(np.count_nonzero(codes == 11)) + 1
    hx, hy, hz, lx, ly, lz = start_frame
    f = np.zeros(20)
    f[3:9] = (hx, hy, hz, lx, ly, lz)
    f[9:12] = (hy * lz - hz * ly, hz * lx - hx * lz, hx * ly - hy * lx)
    f[12] = float(settings.width)
    tx, ty, tz = (float(c) for c in settings.tropism)
    set_tropism(f, float(settings.elasticity), tx, ty, tz)
    st = np.zeros(11, dtype=np.int64)
    st[3] = 1  # next branch id
    st[6] = 1  # the root is point 0
    fstack = np.empty((depth, 20))
    istack = np.empty((depth, 4), dtype=np.int64)
    width = float(settings.width)
    width_inc = 0.1 * width if settings.width_increment is None else float(settings.width_increment)
    from growth.leafshape import leaf_fill
    from growth.skeleton import TropismMode

    sett = np.array([float(settings.step), math.cos(settings.angle), math.sin(settings.angle), width_inc,
                     float(settings.color_increment), float(settings.leaf_size),
                     1.0 if settings.tropism_mode == TropismMode.PER_STEP else 0.0,
                     0.5 * leaf_fill(settings.leaf_shape)])
    pos = np.zeros((n_points, 3))
    parent = np.empty(n_points, dtype=np.int64)
    pwidth = np.empty(n_points)
    pcolor = np.empty(n_points)
    pbranch = np.empty(n_points, dtype=np.int64)
    porder = np.empty(n_points, dtype=np.int64)
    pword = np.empty(n_points, dtype=np.int64)
    parent[0], pwidth[0], pcolor[0], pbranch[0], porder[0], pword[0] = -1, width, 0.0, 0, 0, -1
    lpoint = np.empty(n_leaves, dtype=np.int64)
    lpos = np.empty((n_leaves, 3))
    lnrm = np.empty((n_leaves, 3))
    lax = np.empty((n_leaves, 3))
    llen = np.empty(n_leaves)
    lpoly = np.empty(n_leaves, dtype=np.int64)
    pstack = np.empty((n_open, 2), dtype=np.int64)
    vpoly = np.empty(n_vertices, dtype=np.int64)
    vkind = np.empty(n_vertices, dtype=np.int8)
    vpos = np.empty((n_vertices, 3))
    up_y = settings.up_axis == "y"
    for start in range(0, n, CHUNK):
        err, index = walk(codes, offsets, flat, start, min(n, start + CHUNK), f, st, fstack, istack, sett, up_y,
                          pos, parent, pwidth, pcolor, pbranch, porder, pword, lpoint, lpos, lnrm, lax, llen,
                          lpoly, pstack, vpoly, vkind, vpos)
        if err:
            return None, (int(err), int(index))
    if st[5] != 0:
        return None, (-1, int(st[5]))
    k = int(st[6])
    points = {"position": pos[:k], "parent": parent[:k], "width": pwidth[:k], "color": pcolor[:k],
              "branch": pbranch[:k], "order": porder[:k], "word": pword[:k]}
    from growth.skeleton import WidthMode

    points["radius"] = radii(parent[:k], 0.5 * pwidth[:k], settings.width_mode == WidthMode.PIPE,
                             float(settings.pipe_exponent), float(settings.tip_radius))
    m = int(st[7])
    leaves = {"point": lpoint[:m], "position": lpos[:m], "normal": lnrm[:m], "axis": lax[:m], "length": llen[:m]}
    if n_open:
        leaves = _polygon_leaves(leaves, lpoly[:m], vpoly[: st[10]], vkind[: st[10]], vpos[: st[10]], settings)
    return points, leaves


def _polygon_leaves(leaves: dict, lpoly: np.ndarray, vpoly: np.ndarray, vkind: np.ndarray, vpos: np.ndarray,
                    settings) -> dict:
    """Fill the polygons' leaf slots as the Python turtle does at each ``}`` (or drop a degenerate one)."""
    from growth.leafshape import leaf_fill
    from growth.turtle import _polygon_leaf

    slots = np.flatnonzero(lpoly >= 0)
    order = np.argsort(vpoly, kind="stable")  # each polygon's vertices, in the order they were recorded
    starts = np.searchsorted(vpoly[order], np.arange(int(lpoly.max()) + 2 if slots.size else 1))
    fill = leaf_fill(settings.leaf_shape)
    area = 0.5 * fill * leaves["length"] * leaves["length"]
    keep = np.ones(lpoly.shape[0], dtype=bool)
    for k in slots:
        pid = int(lpoly[k])
        idx = order[starts[pid]:starts[pid + 1]]
        kinds = vkind[idx]
        dots = [tuple(v) for v in vpos[idx[kinds == 1]].tolist()]
        moves = [tuple(v) for v in vpos[idx[kinds == 0]].tolist()]
        leaf = _polygon_leaf(dots if len(dots) >= 3 else moves)
        if leaf is None:
            keep[k] = False
            continue
        area[k] = leaf[0]
        leaves["normal"][k] = leaf[1]
        leaves["position"][k] = leaf[2]
        if leaf[3] is None:  # no petiole direction: any in-plane axis, ellipse proportions
            nx, ny, nz = leaf[1]
            ref = (0.0, 0.0, 1.0) if abs(nz) < 0.9 else (1.0, 0.0, 0.0)
            ax = np.cross(leaf[1], np.cross(ref, leaf[1]))
            leaves["axis"][k] = ax / np.linalg.norm(ax)
            leaves["length"][k] = math.sqrt(2.0 * leaf[0] / fill)
        else:
            leaves["axis"][k] = leaf[3]
            leaves["length"][k] = leaf[4]
    out = {name: value[keep] for name, value in leaves.items()}
    out["area"] = area[keep]
    return out
