"""The elastic forces of the node model (distance + direction terms, and torsion through
:mod:`sway.forces.torsion`): the pair algebra, the force, the energy and the stiffness matrices.

Functions take the :class:`~sway.model.SwayModel` first; the model's methods of the same names
call them. See :mod:`sway.model` for the physics.
"""

from __future__ import annotations

from enum import Enum

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from sway.forces.torsion import (compiled_kernels, torsion_energy, torsion_forces, torsion_into, torsion_scalars,
                                 twist_solve)

__all__ = ["ModelReading", "pair_forces", "pair_energy", "elastic_force", "internal_force", "elastic_energy",
           "stiffness_matrix", "stiffness_blocks", "max_eigenvalue_estimate"]


class ModelReading(str, Enum):
    """Which reading of the paper's force algorithm the model uses."""

    BALANCED = "balanced"  # gradient of a bending energy: reactions on all three nodes (default)
    LITERAL = "literal"  # exactly the paper: direction force on the pulled neighbour only


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _pair_scalars(a, u, a0, c0):
    return _dot(a, u), _dot(a, c0), _dot(a, a0), _dot(u, a0), _dot(u, c0)


def _pair_coefficients(au, ac0, aa0, ua0, uc0, la, lb, alpha, k1, k2, literal):
    """Forces of the two directed triples of each neighbour pair, as coefficients of a basis.

    A pair is ``(a, k, b)``: node ``k`` and two of its neighbours. Direction 1 aligns ``a`` (rest
    direction ``a0``) and pulls ``b`` (rest ``c0``) with stiffness ``k1``; direction 2 aligns ``b`` and
    pulls ``a`` with ``k2``. With Rodrigues' minimal rotation written as two reflections,
    ``R(a0 -> a) v = v - ((a + a0).v)/(1 + a.a0) (a + a0) + 2 (a0.v) a``, the reference of ``b`` is::

        beta1 = (2 alpha - s1) a - s1 a0 + c0,   s1 = (a.c0 + alpha) / (1 + a.a0),  alpha = a0.c0

    and the balanced energy is ``k1/2 |d_b - l_b beta1|^2 = k1 l_b^2 (1 - f1)``, ``f1 = u.beta1``
    (``u`` the current unit direction to ``b``). Its gradient, with ``t1 = (a.u + a0.u)/(1 + a.a0)``::

        grad_u f1 = beta1,   grad_a f1 = (2 alpha - s1) u - t1 c0 + s1 t1 a0
        F_b1 = -dE1/dd_b = k1 l_b [beta1 - (2 - f1) u]
        F_a1 = -dE1/dd_a = k1 l_b^2 / l_a [grad_a f1 - a (a . grad_a f1)]

    and symmetrically for direction 2 (swap a <-> u, a0 <-> c0, l_a <-> l_b). The force on ``k`` is
    ``-(F_a + F_b)``. In the literal reading only the pulls act: ``F_b = k1 l_b (beta1 - u)`` on ``b``
    and ``F_a = k2 l_a (beta2 - a)`` on ``a``; nothing on ``k``, no gradient terms.

    Every input is an array over pairs, real or complex (the complex-step derivative uses it).

    Args:
        au, ac0, aa0, ua0, uc0: the dot products a.u, a.c0, a.a0, u.a0, u.c0 of the current unit
            directions a (k -> a), u (k -> b) and the rest ones a0, c0, each (P,).
        la, lb: current lengths |p_a - p_k|, |p_b - p_k| [m], (P,).
        alpha: a0 . c0, (P,).
        k1, k2: direction stiffness of the two directed triples [N/m], (P,).
        literal: which reading.

    Returns:
        ((A_a, A_u, A_a0, A_c0), (B_a, B_u, B_a0, B_c0)): per-pair coefficients [N], each (P,), with
        ``F_a = A_a a + A_u u + A_a0 a0 + A_c0 c0`` and ``F_b`` likewise.
    """
    two_alpha = 2.0 * alpha
    q1 = 1.0 / (1.0 + aa0)
    s1 = (ac0 + alpha) * q1
    q2 = 1.0 / (1.0 + uc0)
    s2 = (ua0 + alpha) * q2
    k1lb = k1 * lb
    k2la = k2 * la
    if literal:
        # F_a = k2 la (beta2 - a), beta2 = (2 alpha - s2) u - s2 c0 + a0 ; F_b likewise
        fa = (-k2la, k2la * (two_alpha - s2), k2la, -k2la * s2)
        fb = (k1lb * (two_alpha - s1), -k1lb, -k1lb * s1, k1lb)
        return fa, fb
    t1 = (au + ua0) * q1
    t2 = (au + ac0) * q2
    f1 = uc0 + two_alpha * au - s1 * (au + ua0)
    f2 = aa0 + two_alpha * au - s2 * (au + ac0)
    h1 = (two_alpha - s1) * au - t1 * ac0 + s1 * t1 * aa0  # a . grad_a f1
    h2 = (two_alpha - s2) * au - t2 * ua0 + s2 * t2 * uc0  # u . grad_u f2
    g1 = k1lb * lb / la  # k1 l_b^2 / l_a
    g2 = k2la * la / lb  # k2 l_a^2 / l_b
    fa = (-k2la * (2.0 - f2) - g1 * h1,
          k2la * (two_alpha - s2) + g1 * (two_alpha - s1),
          k2la + g1 * s1 * t1,
          -k2la * s2 - g1 * t1)
    fb = (k1lb * (two_alpha - s1) + g2 * (two_alpha - s2),
          -k1lb * (2.0 - f1) - g2 * h2,
          -k1lb * s1 - g2 * t2,
          k1lb + g2 * s2 * t2)
    return fa, fb


def _balanced_coefficients_into(au, ac0, aa0, ua0, uc0, la, lb, alpha, two_alpha, k1, k2, coef, scratch) -> None:
    """The balanced branch of ``_pair_coefficients`` (real input), written in place into ``coef``
    (2, 4, P) with the (12, P) ``scratch`` rows: no temporaries (the hot loop of every explicit step).

    The same algebra, simplified with ``s1 (1 + a.a0) = a.c0 + alpha``: ``a . grad_a f1 = m1 (a.u) +
    t1 (alpha - s1)`` with ``m1 = 2 alpha - s1``, and ``2 - f1 = 2 - u.c0 - 2 alpha (a.u) + s1 (a.u +
    u.a0)`` (likewise for direction 2).
    """
    q1, s1, q2, s2, k1lb, k2la, t1, t2, m1, m2, e1, e2 = scratch
    x = coef[0, 0]  # free until A_a is written (last)
    np.add(aa0, 1.0, out=q1)
    np.reciprocal(q1, out=q1)
    np.add(ac0, alpha, out=s1)
    s1 *= q1
    np.add(uc0, 1.0, out=q2)
    np.reciprocal(q2, out=q2)
    np.add(ua0, alpha, out=s2)
    s2 *= q2
    np.multiply(k1, lb, out=k1lb)
    np.multiply(k2, la, out=k2la)
    # e1 = 2 - f1, t1 = (a.u + u.a0) q1
    np.multiply(two_alpha, au, out=x)
    np.add(au, ua0, out=t1)
    np.multiply(s1, t1, out=e1)
    e1 -= uc0
    e1 -= x
    e1 += 2.0
    t1 *= q1
    np.add(au, ac0, out=t2)
    np.multiply(s2, t2, out=e2)
    e2 -= aa0
    e2 -= x
    e2 += 2.0
    t2 *= q2
    np.subtract(two_alpha, s1, out=m1)
    np.subtract(two_alpha, s2, out=m2)
    # g1 = k1 lb^2 / la, g2 = k2 la^2 / lb (into q1, q2: no longer needed)
    g1, g2 = q1, q2
    np.multiply(k1lb, lb, out=g1)
    g1 /= la
    np.multiply(k2la, la, out=g2)
    g2 /= lb
    a_a, a_u, a_a0, a_c0 = coef[0]
    b_a, b_u, b_a0, b_c0 = coef[1]
    # h1 = m1 au + t1 (alpha - s1) -> b_a0 as scratch, then A_a = -(k2la e2 + g1 h1)
    h = b_a0
    np.subtract(alpha, s1, out=h)
    h *= t1
    h += m1 * au
    h *= g1
    np.multiply(k2la, e2, out=a_a)
    a_a += h
    np.negative(a_a, out=a_a)
    # h2 = m2 au + t2 (alpha - s2); B_u = -(k1lb e1 + g2 h2)
    np.subtract(alpha, s2, out=h)
    h *= t2
    h += m2 * au
    h *= g2
    np.multiply(k1lb, e1, out=b_u)
    b_u += h
    np.negative(b_u, out=b_u)
    np.multiply(k2la, m2, out=a_u)
    a_u += g1 * m1
    np.multiply(k1lb, m1, out=b_a)
    b_a += g2 * m2
    np.multiply(g1, s1, out=a_a0)
    a_a0 *= t1
    a_a0 += k2la
    np.multiply(k2la, s2, out=a_c0)
    a_c0 += g1 * t1
    np.negative(a_c0, out=a_c0)
    np.multiply(k1lb, s1, out=b_a0)
    b_a0 += g2 * t2
    np.negative(b_a0, out=b_a0)
    np.multiply(g2, s2, out=b_c0)
    b_c0 *= t2
    b_c0 += k1lb


def pair_forces(d_a, d_b, a0, c0, alpha, k1, k2, literal: bool):
    """Forces on ``a`` and ``b`` of each neighbour pair from the relative positions (vectorised).

    See ``_pair_coefficients`` for the derivation. Works for complex input (complex step).

    Args:
        d_a: ``p_a - p_k`` [m], shape (3, P). d_b: ``p_b - p_k`` [m], (3, P).
        a0, c0: rest unit directions k -> a and k -> b, (3, P).
        alpha: ``a0 . c0``, (P,). k1, k2: stiffness [N/m], (P,).
        literal: which reading.

    Returns:
        (F_a, F_b) [N], each (3, P). The force on k is ``-(F_a + F_b)`` (balanced) or 0 (literal).
    """
    la = np.sqrt(_dot(d_a, d_a))
    lb = np.sqrt(_dot(d_b, d_b))
    a = d_a / la
    u = d_b / lb
    fa, fb = _pair_coefficients(*_pair_scalars(a, u, a0, c0), la, lb, alpha, k1, k2, literal)
    f_a = fa[0] * a + fa[1] * u + fa[2] * a0 + fa[3] * c0
    f_b = fb[0] * a + fb[1] * u + fb[2] * a0 + fb[3] * c0
    return f_a, f_b


def pair_energy(d_a, d_b, a0, c0, alpha, k1, k2):
    """Balanced energy of each pair (both directed triples) [J], shape (P,)."""
    la = np.sqrt(_dot(d_a, d_a))
    lb = np.sqrt(_dot(d_b, d_b))
    a = d_a / la
    u = d_b / lb
    au, ac0, aa0, ua0, uc0 = _pair_scalars(a, u, a0, c0)
    s1 = (ac0 + alpha) / (1.0 + aa0)
    s2 = (ua0 + alpha) / (1.0 + uc0)
    f1 = uc0 + 2.0 * alpha * au - s1 * (au + ua0)
    f2 = aa0 + 2.0 * alpha * au - s2 * (au + ac0)
    return k1 * lb * lb * (1.0 - f1) + k2 * la * la * (1.0 - f2)


# -- the model's force ------------------------------------------------------------------------------


def prepare_elastic(model) -> None:
    """Index arrays and work buffers of the elastic force, built once (the model's arrays stay read-only)."""
    n = model.node_count
    v = model.virtual_position.shape[0]
    p = model.pair_count
    parent = model.node_tree.node_parent
    literal = model.reading is ModelReading.LITERAL
    # links: node segments (parent -> child), then virtual clamp links (virtual -> root)
    link_child = np.concatenate([np.arange(1, n), model.virtual_node.astype(np.int64)])
    link_parent = np.concatenate([parent[1:], n + np.arange(v)])
    s = link_child.shape[0]
    parent_ext = np.concatenate([parent, np.full(v, -2)])

    def direction_index(k: np.ndarray, m: np.ndarray) -> np.ndarray:
        """Index into the +/- link unit table of the direction k -> m (vectorised).

        Link ``c - 1`` is ``parent(c) -> c``; link ``n - 1 + j`` is virtual ``j`` -> its node."""
        is_virtual = m >= n
        is_child = ~is_virtual & (parent_ext[np.minimum(m, n + v - 1)] == k) & (m > 0)
        return np.where(is_virtual, s + (n - 1) + (m - n), np.where(is_child, m - 1, s + k - 1))

    pair = model.pair_node
    ia = direction_index(pair[:, 1], pair[:, 0]).astype(np.int64)
    ib = direction_index(pair[:, 1], pair[:, 2]).astype(np.int64)
    # scatter matrix: columns [F_a of pairs | F_b of pairs | (balanced: F_a + F_b of pairs, to k
    # with -1: three entries per pair instead of four) | F of segments on child]
    rows, cols, vals = [], [], []
    pa = np.arange(p)
    rows += [pair[:, 0], pair[:, 2]]
    cols += [pa, p + pa]
    vals += [np.ones(p), np.ones(p)]
    blocks = 2 if literal else 3
    if not literal:
        rows += [pair[:, 1]]
        cols += [2 * p + pa]
        vals += [-np.ones(p)]
    seg = np.arange(n - 1)
    rows += [seg + 1, parent[1:]]
    cols += [blocks * p + seg, blocks * p + seg]
    vals += [np.ones(n - 1), -np.ones(n - 1)]
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    vals = np.concatenate(vals)
    keep = rows < n
    keep[keep] &= ~model.node_fixed[rows[keep]]
    scatter = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n, blocks * p + n - 1))
    scatter.sum_duplicates()
    w = model._work
    w["scatter"] = scatter
    # one matvec for the three components: block diagonal over (x | y | z) of the columns
    # rows reordered node-major (3 node + c), so the product is the (N, 3) force array itmodel
    block = sp.block_diag([scatter] * 3, format="csr")
    node_major = (np.arange(3)[None, :] * n + np.arange(n)[:, None]).reshape(-1)
    w["scatter3"] = block[node_major].tocsr()
    # node-major (N + V, 3) extended positions: flat index 3 node + c (no transposed copy)
    w["lc3"] = np.concatenate([3 * link_child + c for c in range(3)])
    w["lp3"] = np.concatenate([3 * link_parent + c for c in range(3)])
    w["iab3"] = np.concatenate([ia + c * 2 * s for c in range(3)] + [ib + c * 2 * s for c in range(3)])
    w["link_child"] = link_child
    w["link_parent"] = link_parent
    w["ia"] = ia
    w["ib"] = ib
    w["la_index"] = ia % s
    w["lb_index"] = ib % s
    w["a0"] = np.ascontiguousarray(model.pair_rest_a.T)
    w["c0"] = np.ascontiguousarray(model.pair_rest_b.T)
    w["alpha"] = _dot(w["a0"], w["c0"])
    w["two_alpha"] = 2.0 * w["alpha"]
    w["la"] = np.empty(p)
    w["lb"] = np.empty(p)
    w["pair_scratch"] = np.empty((12, p))
    w["k1"] = np.ascontiguousarray(model.pair_stiffness[:, 0])
    w["k2"] = np.ascontiguousarray(model.pair_stiffness[:, 1])
    w["seg_k"] = np.ascontiguousarray(model.segment_stiffness[1:])
    w["seg_l0"] = np.ascontiguousarray(model.segment_rest_length[1:])
    ext = np.empty((n + v, 3))
    ext[n:] = model.virtual_position
    w["ext"] = ext
    w["lc_buf"] = np.empty(3 * s)
    w["link"] = np.empty((3, s))
    w["unit"] = np.empty((3, 2 * s))
    w["length"] = np.empty(s)
    basis = np.empty((4, 3, p))
    basis[2] = w["a0"]
    basis[3] = w["c0"]
    w["basis"] = basis
    w["coef"] = np.empty((2, 4, p))
    w["gram"] = np.empty((5, p))  # a.u, a.a0, a.c0 | u.a0, u.c0
    w["col"] = np.empty((3, blocks * p + n - 1))
    w["pair_blocks"] = blocks
    # (2, 3, P) view of the pair columns: [r, c] -> col[c, r P : (r + 1) P]
    w["col_pairs"] = w["col"][:, : 2 * p].reshape(3, 2, p).transpose(1, 0, 2)
    w["tmp"] = np.empty(max(p, n - 1))
    const = model.node_mass[:, None] * model.gravity[None, :] + model.node_balance_force
    const[model.node_fixed] = 0.0
    w["const"] = const


def link_units(model, position: np.ndarray) -> None:
    """Fill the work buffers: link vectors, lengths and the +/- unit table (few numpy calls: the
    per-component index arrays are concatenated so that one ``take`` gathers all three)."""
    w = model._work
    n = model.node_count
    w["link_serial"] = w.get("link_serial", 0) + 1
    ext, link, unit, length = w["ext"], w["link"], w["unit"], w["length"]
    ext[:n] = position
    flat = ext.reshape(-1)
    buf = w["lc_buf"]
    flat.take(w["lp3"], out=buf)
    flat.take(w["lc3"], out=link.reshape(-1))
    link.reshape(-1).__isub__(buf)
    np.multiply(link[0], link[0], out=length)
    length += link[1] * link[1]
    length += link[2] * link[2]
    np.sqrt(length, out=length)
    s = length.shape[0]
    np.divide(link, length, out=unit[:, :s])
    np.negative(unit[:, :s], out=unit[:, s:])


def elastic_force(model, position: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
    """Distance + direction forces only (no gravity, no balance force) [N], shape (N, 3)."""
    position = model._check_position(position)
    w = model._work
    n = model.node_count
    p = model.pair_count
    link_units(model, position)
    unit, length, col = w["unit"], w["length"], w["col"]
    basis = w["basis"]  # (4, 3, P): a, u, a0, c0
    unit.reshape(-1).take(w["iab3"], out=basis[:2].reshape(-1))  # a and u in one gather
    la = length.take(w["la_index"], out=w["la"])
    lb = length.take(w["lb_index"], out=w["lb"])
    gram = w["gram"]  # (5, P): the five dot products the coefficients need (two einsums)
    np.einsum("cp,jcp->jp", basis[0], basis[1:], out=gram[:3])
    np.einsum("cp,jcp->jp", basis[1], basis[2:], out=gram[3:])
    au, aa0, ac0, ua0, uc0 = gram
    coef = w["coef"]  # (2, 4, P)
    if model.reading is ModelReading.LITERAL:
        fa, fb = _pair_coefficients(au, ac0, aa0, ua0, uc0, la, lb,
                                    w["alpha"], w["k1"], w["k2"], True)
        coef[0] = fa
        coef[1] = fb
    else:
        _balanced_coefficients_into(au, ac0, aa0, ua0, uc0, la, lb,
                                    w["alpha"], w["two_alpha"], w["k1"], w["k2"], coef, w["pair_scratch"])
    # F_a, F_b = coefficients . basis, written straight into the scatter columns
    np.einsum("rjp,jcp->rcp", coef, basis, out=w["col_pairs"])
    if model.torsion:
        torsion_into(model, basis[0], basis[1], la, lb, w["col_pairs"])
    blocks = w["pair_blocks"]
    if blocks == 3:  # the pivot's reaction -(F_a + F_b), scattered with -1
        np.add(col[:, :p], col[:, p:2 * p], out=col[:, 2 * p:3 * p])
    # segments: F_child = -K_dis (l - l0) unit
    s_real = n - 1
    tmp = w["tmp"][:s_real]
    np.subtract(w["seg_l0"], length[:s_real], out=tmp)
    tmp *= w["seg_k"]
    np.multiply(tmp, unit[:, :s_real], out=col[:, blocks * p:])
    force = (w["scatter3"] @ col.reshape(-1)).reshape(n, 3)
    if out is None:
        return force
    np.copyto(out, force)
    return out


def internal_force(model, position: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Elastic forces + gravity + balance force [N], shape (N, 3); zero rows on fixed nodes.

    Args:
        position: node positions [m], shape (N, 3).
        out: optional (N, 3) float64 array to write into (avoids an allocation).
    """
    out = elastic_force(model, position, out=out)
    out += model._work["const"]
    return out


def pair_relative(model, position: np.ndarray, dtype=np.float64):
    """``p_a - p_k`` and ``p_b - p_k`` of every pair, (3, P) each (a fresh copy)."""
    n = model.node_count
    ext = np.empty((3, n + model.virtual_position.shape[0]), dtype=dtype)
    ext[:, :n] = position.T
    ext[:, n:] = model.virtual_position.T
    pair = model.pair_node
    pk = ext[:, pair[:, 1]]
    return ext[:, pair[:, 0]] - pk, ext[:, pair[:, 2]] - pk, ext


def elastic_energy(model, position: np.ndarray) -> float:
    """Elastic energy of the balanced terms [J] (the potential of the balanced reading)."""
    position = model._check_position(position)
    w = model._work
    d_a, d_b, ext = pair_relative(model, position)
    e_dir = pair_energy(d_a, d_b, w["a0"], w["c0"], w["alpha"], w["k1"], w["k2"]).sum()
    if model.torsion:
        la = np.sqrt(_dot(d_a, d_a))
        lb = np.sqrt(_dot(d_b, d_b))
        _, g1, g2, psi = torsion_scalars(d_a / la, d_b / lb, w["a0"], w["c0"], w["alpha"])
        phi = twist_solve(model, g1, g2, psi, lb)
        e_dir += torsion_energy(d_a, d_b, w["a0"], w["c0"], w["alpha"], w["k1"], w["tw_kt"],
                                phi[w["tw_k"]], phi[w["tw_b"]]).sum()
    d = ext[:, 1:model.node_count] - ext[:, model.node_tree.node_parent[1:]]
    length = np.sqrt(_dot(d, d))
    e_dis = 0.5 * np.sum(w["seg_k"] * (length - w["seg_l0"]) ** 2)
    return float(e_dir + e_dis)


def stiffness_pattern(model):
    """Row/column of every stiffness entry the assembly produces, and its place in the CSR."""
    w = model._work
    if "k_pattern" in w:
        return w["k_pattern"]
    n = model.node_count
    v = model.virtual_position.shape[0]
    pair = model.pair_node
    # pair entries, indexed (pair, force role a/b/k, force comp, x role a/b/k, x comp)
    node = pair[:, [0, 2, 1]]  # roles a, b, k
    comp = np.arange(3)
    rows = (3 * node[:, :, None, None, None] + comp[None, None, :, None, None])
    cols = (3 * node[:, None, None, :, None] + comp[None, None, None, None, :])
    rows, cols = np.broadcast_arrays(rows, cols)
    # entry order of the values stiffness_matrix builds: (role, comp, role, comp, pair), pair last
    rows = np.moveaxis(rows, 0, -1)
    cols = np.moveaxis(cols, 0, -1)
    seg_c = np.arange(1, n)
    seg_p = model.node_tree.node_parent[1:]
    snode = np.stack([seg_c, seg_p], axis=1)
    srows = 3 * snode[:, :, None, None, None] + comp[None, None, :, None, None]
    scols = 3 * snode[:, None, None, :, None] + comp[None, None, None, None, :]
    srows, scols = np.broadcast_arrays(srows, scols)
    srows = np.moveaxis(srows, 0, -1)
    scols = np.moveaxis(scols, 0, -1)
    rows = np.concatenate([rows.reshape(-1), srows.reshape(-1)])
    cols = np.concatenate([cols.reshape(-1), scols.reshape(-1)])
    fixed_dof = np.concatenate([np.repeat(model.node_fixed, 3), np.ones(3 * v, bool)])
    keep = ~fixed_dof[rows] & ~fixed_dof[cols]
    key = rows[keep] * (3 * n) + cols[keep]
    uniq, inverse = np.unique(key, return_inverse=True)
    indptr = np.searchsorted(uniq // (3 * n), np.arange(3 * n + 1))
    # every entry's bin in the CSR data; entries on fixed dofs go to a spare last bin
    bins = np.full(keep.size, uniq.size, dtype=np.int64)
    bins[keep] = inverse.reshape(-1)
    split = 81 * pair.shape[0]
    pattern = (bins[:split], bins[split:], uniq.size, indptr, (uniq % (3 * n)).astype(np.int64))
    w["k_pattern"] = pattern
    return pattern


def stiffness_matrix(model, position: np.ndarray | None = None, *, reading: ModelReading | None = None,
                     axial: bool = True) -> sp.csr_matrix:
    """Tangent stiffness ``K = -d(internal_force)/dx`` [N/m], sparse (3N, 3N), CSR.

    Exact to round-off: segment terms analytically, direction terms by the complex-step
    derivative of the analytic pair forces (no step-size error). Rows *and* columns of fixed
    nodes' degrees of freedom are zero (fixed nodes never move). Symmetric for the balanced
    reading; the sparsity pattern is the same at every position. With torsion it is the
    condensation ``K_xx - K_xt K_tt^-1 K_tx`` of :meth:`stiffness_blocks` (the derivative of
    the force at the energy-minimising twist), which is dense on a branched tree: large
    solvers should keep the twist as unknowns instead (see :func:`free_stiffness_factor`).

    Args:
        position: where to linearise [m], (N, 3); the rest shape if None.
        reading: linearise another reading's forces (default: the model's own).
        axial: include the segments' distance (axial) springs; False leaves them out, e.g. for
            the bending-limited stable step of an inextensible model (lengths are a constraint).
    """
    k_xx, k_xt, k_tt = stiffness_blocks(model, position, reading=reading, axial=axial)
    if k_xt is None or k_xt.nnz == 0:
        return k_xx
    # static condensation of the twist: K = K_xx - K_xt K_tt^-1 K_tx, on the rows K_xt touches
    rows = np.flatnonzero(np.diff(k_xt.indptr))
    kr = k_xt[rows]
    y = spla.splu(k_tt.tocsc()).solve(np.ascontiguousarray(kr.T.toarray()))
    corr = kr @ y
    corr = 0.5 * (corr + corr.T)
    n3 = 3 * model.node_count
    c = sp.csr_matrix((corr.reshape(-1), (np.repeat(rows, rows.size), np.tile(rows, rows.size))), shape=(n3, n3))
    return (k_xx - c).tocsr()


def stiffness_blocks(model, position: np.ndarray | None = None, *, reading: ModelReading | None = None,
                     axial: bool = True):
    """The stiffness with the twist angles kept as unknowns: ``(K_xx, K_xt, K_tt)``.

    The energy's Hessian over positions ``x`` (3N) and the twist angles ``t`` (T, see
    :attr:`twist_node`) at ``position`` and its energy-minimising twist: ``K_xx`` (3N, 3N) CSR,
    ``K_xt`` (3N, T) CSR [N/rad], ``K_tt`` (T, T) CSC [N m/rad] (tree-structured, positive
    definite). :meth:`stiffness_matrix` is the condensation ``K_xx - K_xt K_tt^-1 K_xt^T``; a
    solver that keeps the twist as zero-mass unknowns solves ``[[A, K_xt], [K_xt^T, K_tt]]``
    instead (sparse). Without torsion (or for the literal reading) ``K_xt`` and ``K_tt`` are None.
    """
    position = model.rest_position if position is None else model._check_position(position)
    reading = model.reading if reading is None else ModelReading(reading)
    literal = reading is ModelReading.LITERAL
    torsion = model.torsion and not literal
    w = model._work
    n = model.node_count
    d_a, d_b, ext = pair_relative(model, position)
    h = 1e-30
    if torsion:
        la_r = np.sqrt(_dot(d_a, d_a))
        lb_r = np.sqrt(_dot(d_b, d_b))
        a_r, u_r = d_a / la_r, d_b / lb_r
        _, g1, g2, psi = torsion_scalars(a_r, u_r, w["a0"], w["c0"], w["alpha"])
        phi = twist_solve(model, g1, g2, psi, lb_r).copy()
        phi_k, phi_b = phi[w["tw_k"]], phi[w["tw_b"]]
        kernels = compiled_kernels()
        if kernels is not None:
            hx = np.zeros((2, 3, 2, 3, model.pair_count))
            hp = np.zeros((2, 3, 2, model.pair_count))
            kernels.hessian(np.ascontiguousarray(d_a), np.ascontiguousarray(d_b), w["a0"], w["c0"], w["alpha"],
                            w["k1"], w["tw_kt"], phi_k, phi_b, hx, hp)
    # full[fr, fc, xr, xc, p]: d F_fr,fc / d x_xr,xc of pair p, roles (a, b, k); first filled with
    # the derivatives with respect to d_a = p_a - p_k and d_b = p_b - p_k (xr = a, b)
    full = np.empty((3, 3, 3, 3, model.pair_count))
    for xr in range(2):
        for cx in range(3):
            da = d_a.astype(complex)
            db = d_b.astype(complex)
            (da, db)[xr][cx] += 1j * h
            f_a, f_b = pair_forces(da, db, w["a0"], w["c0"], w["alpha"], w["k1"], w["k2"], literal)
            if torsion and kernels is None:
                la_c = np.sqrt(_dot(da, da))
                lb_c = np.sqrt(_dot(db, db))
                t_a, t_b, _, _ = torsion_forces(da / la_c, db / lb_c, la_c, lb_c, w["a0"], w["c0"], w["alpha"],
                                                w["k1"], w["tw_kt"], phi_k, phi_b)
                f_a = f_a + t_a
                f_b = f_b + t_b
            np.divide(f_a.imag, h, out=full[0, :, xr, cx])
            np.divide(f_b.imag, h, out=full[1, :, xr, cx])
    if torsion and kernels is not None:
        full[:2, :, :2] += hx
    # roles a, b, k: dF/dx_k = -(dF/dd_a + dF/dd_b); F_k = -(F_a + F_b) (balanced only)
    np.add(full[:2, :, 0], full[:2, :, 1], out=full[:2, :, 2])
    np.negative(full[:2, :, 2], out=full[:2, :, 2])
    if literal:
        full[2] = 0.0
    else:
        np.add(full[0], full[1], out=full[2])
        np.negative(full[2], out=full[2])
    vals = full.reshape(-1)  # pattern order (role, comp, role, comp, pair); sign applied below
    # segments: K_e = k u u^T + k (1 - l0/l)(I - u u^T); blocks (c,c)=K_e, (c,p)=-K_e, ...
    d = ext[:, 1:n] - ext[:, model.node_tree.node_parent[1:]]
    length = np.sqrt(_dot(d, d))
    unit = d / length
    ks = w["seg_k"] if axial else np.zeros_like(w["seg_k"])
    kt = ks * (1.0 - w["seg_l0"] / length)
    ke = (ks - kt)[None, None, :] * unit[:, None, :] * unit[None, :, :] + kt[None, None, :] * np.eye(3)[:, :, None]
    sign = np.array([[1.0, -1.0], [-1.0, 1.0]])
    seg = sign[:, None, :, None, None] * ke[None, :, None, :, :]  # (2, 3, 2, 3, S)
    pair_bin, seg_bin, nnz, indptr, indices = stiffness_pattern(model)
    data = np.bincount(pair_bin, weights=vals, minlength=nnz + 1)
    np.negative(data, out=data)  # K = -dF/dx
    data += np.bincount(seg_bin, weights=seg.reshape(-1), minlength=nnz + 1)
    data = data[:nnz]
    k_xx = sp.csr_matrix((data, indices, indptr), shape=(3 * n, 3 * n))
    if not torsion:
        return k_xx, None, None
    t = model.twist_node.shape[0]
    # K_xt = -dF/dphi: complex step in each pair's two twist angles, roles (a, b, k)
    vals_all = []
    for slot in range(2):
        if kernels is not None:
            da_ = hp[0, :, slot]
            db_ = hp[1, :, slot]
        else:
            pk = phi_k.astype(complex)
            pb = phi_b.astype(complex)
            if slot == 0:
                pk += 1j * h
            else:
                pb += 1j * h
            t_a, t_b, _, _ = torsion_forces(a_r, u_r, la_r, lb_r, w["a0"], w["c0"], w["alpha"], w["k1"],
                                            w["tw_kt"], pk, pb)
            da_ = t_a.imag / h
            db_ = t_b.imag / h
        for val in (da_, db_, -(da_ + db_)):  # roles a, b, k
            vals_all.append(-val)
    k_xt_bins, k_xt_nnz, k_xt_indices, k_xt_indptr, k_tt_parts = twist_pattern(model)
    data = np.bincount(k_xt_bins, weights=np.stack(vals_all).reshape(-1), minlength=k_xt_nnz + 1)[:k_xt_nnz]
    k_xt = sp.csr_matrix((data, k_xt_indices, k_xt_indptr), shape=(3 * n, t))
    klb2 = w["k1"] * lb_r * lb_r
    diag = w["tw_diag"] + np.bincount(w["tw_k"], weights=klb2 * np.maximum(g2, 0.0), minlength=t + 1)[:t]
    tt_bins, tt_indices, tt_indptr = k_tt_parts
    off = w["tw_off"][w["tw_parent"] >= 0]
    k_tt = sp.csc_matrix((np.concatenate([diag, off, off])[tt_bins], tt_indices, tt_indptr), shape=(t, t))
    return k_xx, k_xt, k_tt


def twist_pattern(model):
    """Cached CSR pattern of K_xt (entries in (slot, role, comp, pair) order) and CSC of K_tt."""
    w = model._work
    if "tw_pattern" in w:
        return w["tw_pattern"]
    n = model.node_count
    t = model.twist_node.shape[0]
    p = model.pair_count
    node = model.pair_node[:, [0, 2, 1]]
    fixed_ext = np.concatenate([model.node_fixed, np.ones(model.virtual_position.shape[0], bool)])
    rows, cols, keep = [], [], []
    for col in (w["tw_k"], w["tw_b"]):
        for role in range(3):
            nd = node[:, role]
            ok = (col < t) & ~fixed_ext[nd]
            for c in range(3):
                rows.append(np.where(ok, 3 * nd + c, 0))
                cols.append(np.where(ok, col, 0))
                keep.append(ok)
    rows, cols, keep = np.concatenate(rows), np.concatenate(cols), np.concatenate(keep)
    key = rows[keep] * t + cols[keep]
    uniq, inverse = np.unique(key, return_inverse=True)
    bins = np.full(rows.size, uniq.size, dtype=np.int64)
    bins[keep] = inverse.reshape(-1)
    indptr = np.searchsorted(uniq // t, np.arange(3 * n + 1)) if t else np.zeros(3 * n + 1, dtype=np.int64)
    j = np.flatnonzero(w["tw_parent"] >= 0)
    par = w["tw_parent"][j]
    tr = np.concatenate([np.arange(t), j, par])
    tc = np.concatenate([np.arange(t), par, j])
    order = np.lexsort((tr, tc))  # column-major: CSC order (no duplicates: a tree)
    tt_indptr = np.searchsorted(tc[order], np.arange(t + 1))
    pattern = (bins, uniq.size, (uniq % t).astype(np.int64) if t else uniq, indptr,
               (order, tr[order].astype(np.int64), tt_indptr))
    w["tw_pattern"] = pattern
    return pattern


def max_eigenvalue_estimate(model, *, iterations: int = 60, rng: np.random.Generator | int | None = 0) -> float:
    """Largest |eigenvalue| of M^-1 K at rest (omega_max^2 [1/s^2]) by power iteration, +5 % margin."""
    k = stiffness_matrix(model)
    minv = 1.0 / model.mass_matrix_diagonal
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    x = gen.standard_normal(3 * model.node_count)
    x[np.repeat(model.node_fixed, 3)] = 0.0
    lam = 0.0
    for _ in range(iterations):
        y = minv * (k @ x)
        nrm = np.linalg.norm(y)
        if nrm == 0.0:
            return 0.0
        lam = nrm / np.linalg.norm(x)
        x = y / nrm
    return 1.05 * lam
