"""Compiled (numba) loops of the fused explicit step: imported lazily by :mod:`sway.kernels.explicit`.

Every function is a plain loop over arrays handed in by the caller (the model's constant arrays and
the integrator's own scratch); nothing here holds state. ``fastmath`` is off so that the sums and
products are the IEEE ones the numpy path does (the tests compare to 1e-12), and
``error_model="numpy"``: a diverging run gets inf and nan (its status says so), not an exception.

Node indices ``>= N`` in the pair arrays name the virtual clamp neighbours (``vpos``). The link
table ``unit``/``length`` (N + V rows) holds the segment ending at node ``c`` in row ``c`` (child
minus parent) and the virtual clamp link ``j`` (its node minus the virtual point) in row ``N + j``;
a pair's directions are ``sign * unit[index]``, exactly as the numpy model's +/- link table.
"""

import numpy as np
from numba import njit

from sway.forces._torsion_numba import pair_at as _torsion_pair_at
from sway.forces._torsion_numba import pair_scalars as _torsion_scalars

_OPT = dict(cache=True, error_model="numpy", fastmath=False, nogil=True)


@njit(**_OPT)
def link_table(x, parent, vpos, vnode, unit, length):  # pragma: no cover - compiled
    """Unit vectors and lengths of every node segment and virtual clamp link (rows as above)."""
    n = x.shape[0]
    for c in range(1, n):
        p = parent[c]
        d0 = x[c, 0] - x[p, 0]
        d1 = x[c, 1] - x[p, 1]
        d2 = x[c, 2] - x[p, 2]
        l = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        length[c] = l
        unit[c, 0] = d0 / l
        unit[c, 1] = d1 / l
        unit[c, 2] = d2 / l
    for j in range(vpos.shape[0]):
        k = vnode[j]
        d0 = x[k, 0] - vpos[j, 0]
        d1 = x[k, 1] - vpos[j, 1]
        d2 = x[k, 2] - vpos[j, 2]
        l = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        length[n + j] = l
        unit[n + j, 0] = d0 / l
        unit[n + j, 1] = d1 / l
        unit[n + j, 2] = d2 / l


@njit(**_OPT)
def _tree_solve(diag, off, parent, rhs, d, out):  # pragma: no cover - compiled
    """H x = rhs, H symmetric with H[j, parent[j]] = off[j] (parent[j] < j), leaves first (in place
    over the scratch ``d`` and ``rhs``)."""
    t = diag.shape[0]
    for j in range(t):
        d[j] = diag[j]
    for j in range(t - 1, -1, -1):
        p = parent[j]
        if p >= 0:
            f = off[j] / d[j]
            d[p] -= f * off[j]
            rhs[p] -= f * rhs[j]
    for j in range(t):
        p = parent[j]
        v = rhs[j]
        if p >= 0:
            v -= off[j] * out[p]
        out[j] = v / d[j]


@njit(**_OPT)
def internal_force(x, parent, fixed, vpos, vnode, pair_node, ia, sa, ib, sb, a0, c0, alpha, k1, k2, literal,
                   seg_k, seg_l0, const,
                   torsion, tw_k, tw_b, tw_kt, tw_diag, tw_off, tw_parent,
                   unit, length, tw_g, tw_work, phi, force):  # pragma: no cover - compiled
    """Elastic (distance + direction, torsion at its energy-minimising twist) + gravity + balance
    force [N] into ``force`` (N, 3); zero rows on fixed nodes. Leaves the link table at ``x``."""
    n = x.shape[0]
    link_table(x, parent, vpos, vnode, unit, length)
    for k in range(n):
        force[k, 0] = 0.0
        force[k, 1] = 0.0
        force[k, 2] = 0.0
    # axial springs: F_child = K_dis (l0 - l) unit, the reaction on the parent
    for c in range(1, n):
        p = parent[c]
        s = (seg_l0[c] - length[c]) * seg_k[c]
        for q in range(3):
            f = s * unit[c, q]
            force[c, q] += f
            force[p, q] -= f
    npair = pair_node.shape[0]
    if torsion:
        # the twist angles minimising the energy at x: a tree-structured solve (see sway.torsion)
        t = tw_diag.shape[0]
        diag = tw_work[0, :t]
        rhs = tw_work[1, :t]
        dscr = tw_work[2, :t]
        for j in range(t):
            diag[j] = tw_diag[j]
            rhs[j] = 0.0
        for p in range(npair):
            xa = ia[p]
            xb = ib[p]
            a = (sa[p] * unit[xa, 0], sa[p] * unit[xa, 1], sa[p] * unit[xa, 2])
            u = (sb[p] * unit[xb, 0], sb[p] * unit[xb, 1], sb[p] * unit[xb, 2])
            g1, g2, psi = _torsion_scalars(a, u, (a0[p, 0], a0[p, 1], a0[p, 2]), (c0[p, 0], c0[p, 1], c0[p, 2]),
                                           alpha[p])
            tw_g[p] = psi  # kept for the forces below (the same a, u: the same psi)
            lb = length[xb]
            klb2 = k1[p] * lb * lb
            tk = tw_k[p]
            tb = tw_b[p]
            if tk < t:
                diag[tk] += klb2 * max(g2, 0.0)
                rhs[tk] += klb2 * g1 - psi * (tw_kt[p] * alpha[p])
            if tb < t:
                rhs[tb] -= psi * tw_kt[p]
        _tree_solve(diag, tw_off, tw_parent, rhs, dscr, phi)
        phi[t] = 0.0
    for p in range(npair):
        xa = ia[p]
        xb = ib[p]
        ax, ay, az = sa[p] * unit[xa, 0], sa[p] * unit[xa, 1], sa[p] * unit[xa, 2]
        ux, uy, uz = sb[p] * unit[xb, 0], sb[p] * unit[xb, 1], sb[p] * unit[xb, 2]
        a0x, a0y, a0z = a0[p, 0], a0[p, 1], a0[p, 2]
        c0x, c0y, c0z = c0[p, 0], c0[p, 1], c0[p, 2]
        la = length[xa]
        lb = length[xb]
        au = ax * ux + ay * uy + az * uz
        aa0 = ax * a0x + ay * a0y + az * a0z
        ac0 = ax * c0x + ay * c0y + az * c0z
        ua0 = ux * a0x + uy * a0y + uz * a0z
        uc0 = ux * c0x + uy * c0y + uz * c0z
        al = alpha[p]
        two_alpha = 2.0 * al
        q1 = 1.0 / (1.0 + aa0)
        s1 = (ac0 + al) * q1
        q2 = 1.0 / (1.0 + uc0)
        s2 = (ua0 + al) * q2
        k1lb = k1[p] * lb
        k2la = k2[p] * la
        if literal:
            # F_a = k2 la (beta2 - a), F_b = k1 lb (beta1 - u): the pulls only (sway.model._pair_coefficients)
            fa_a = -k2la
            fa_u = k2la * (two_alpha - s2)
            fa_a0 = k2la
            fa_c0 = -k2la * s2
            fb_a = k1lb * (two_alpha - s1)
            fb_u = -k1lb
            fb_a0 = -k1lb * s1
            fb_c0 = k1lb
        else:
            t1 = (au + ua0) * q1
            t2 = (au + ac0) * q2
            e1 = 2.0 - uc0 - two_alpha * au + s1 * (au + ua0)  # 2 - f1
            e2 = 2.0 - aa0 - two_alpha * au + s2 * (au + ac0)  # 2 - f2
            m1 = two_alpha - s1
            m2 = two_alpha - s2
            h1 = m1 * au + t1 * (al - s1)  # a . grad_a f1
            h2 = m2 * au + t2 * (al - s2)  # u . grad_u f2
            g1 = k1lb * lb / la
            g2 = k2la * la / lb
            fa_a = -(k2la * e2 + g1 * h1)
            fa_u = k2la * m2 + g1 * m1
            fa_a0 = k2la + g1 * s1 * t1
            fa_c0 = -(k2la * s2 + g1 * t1)
            fb_a = k1lb * m1 + g2 * m2
            fb_u = -(k1lb * e1 + g2 * h2)
            fb_a0 = -(k1lb * s1 + g2 * t2)
            fb_c0 = k1lb + g2 * s2 * t2
        fax = fa_a * ax + fa_u * ux + fa_a0 * a0x + fa_c0 * c0x
        fay = fa_a * ay + fa_u * uy + fa_a0 * a0y + fa_c0 * c0y
        faz = fa_a * az + fa_u * uz + fa_a0 * a0z + fa_c0 * c0z
        fbx = fb_a * ax + fb_u * ux + fb_a0 * a0x + fb_c0 * c0x
        fby = fb_a * ay + fb_u * uy + fb_a0 * a0y + fb_c0 * c0y
        fbz = fb_a * az + fb_u * uz + fb_a0 * a0z + fb_c0 * c0z
        na = pair_node[p, 0]
        nk = pair_node[p, 1]
        nb = pair_node[p, 2]
        if na < n:
            force[na, 0] += fax
            force[na, 1] += fay
            force[na, 2] += faz
        if nb < n:
            force[nb, 0] += fbx
            force[nb, 1] += fby
            force[nb, 2] += fbz
        if not literal:
            force[nk, 0] -= fax + fbx
            force[nk, 1] -= fay + fby
            force[nk, 2] -= faz + fbz
    if torsion:
        # the torsion terms' forces at that twist (a loop of their own: one large loop body with both
        # laws compiles to slower code than the two)
        for p in range(npair):
            xa = ia[p]
            xb = ib[p]
            a = (sa[p] * unit[xa, 0], sa[p] * unit[xa, 1], sa[p] * unit[xa, 2])
            u = (sb[p] * unit[xb, 0], sb[p] * unit[xb, 1], sb[p] * unit[xb, 2])
            r = _torsion_pair_at(a, u, length[xa], length[xb], (a0[p, 0], a0[p, 1], a0[p, 2]),
                                 (c0[p, 0], c0[p, 1], c0[p, 2]), alpha[p], k1[p], tw_kt[p], phi[tw_k[p]],
                                 phi[tw_b[p]], tw_g[p])
            fa = r[0]
            fb = r[1]
            na = pair_node[p, 0]
            nk = pair_node[p, 1]
            nb = pair_node[p, 2]
            for q in range(3):
                if na < n:
                    force[na, q] += fa[q]
                if nb < n:
                    force[nb, q] += fb[q]
                force[nk, q] -= fa[q] + fb[q]
    for k in range(n):
        if fixed[k]:
            force[k, 0] = 0.0
            force[k, 1] = 0.0
            force[k, 2] = 0.0
        else:
            force[k, 0] += const[k, 0]
            force[k, 1] += const[k, 1]
            force[k, 2] += const[k, 2]


@njit(**_OPT)
def add_velocity_force(v, wind, parent, unit, drag_half, drag_iso, drag_scale, damping, speed2, coef, force):
    # pragma: no cover - compiled
    """``force +=`` cross-flow drag + air damping (sway.model.SwayModel.velocity_force) with the
    segment tangents of the link table; ``damping`` is 0 on fixed nodes, ``drag_scale`` too."""
    n = v.shape[0]
    for k in range(n):
        r0 = wind[k, 0] - v[k, 0]
        r1 = wind[k, 1] - v[k, 1]
        r2 = wind[k, 2] - v[k, 2]
        s2 = r0 * r0 + r1 * r1 + r2 * r2
        speed2[k] = s2
        coef[k] = np.sqrt(s2) * drag_iso[k]
    # each segment's half silhouette at both ends, |u| |sin theta| = sqrt(|u|^2 - (t.u)^2)
    for c in range(1, n):
        p = parent[c]
        tx, ty, tz = unit[c, 0], unit[c, 1], unit[c, 2]
        tu = tx * (wind[c, 0] - v[c, 0]) + ty * (wind[c, 1] - v[c, 1]) + tz * (wind[c, 2] - v[c, 2])
        coef[c] += np.sqrt(max(speed2[c] - tu * tu, 0.0)) * drag_half[c]
        tu = tx * (wind[p, 0] - v[p, 0]) + ty * (wind[p, 1] - v[p, 1]) + tz * (wind[p, 2] - v[p, 2])
        coef[p] += np.sqrt(max(speed2[p] - tu * tu, 0.0)) * drag_half[c]
    for k in range(n):
        ck = coef[k] * drag_scale[k]
        dk = damping[k]
        for q in range(3):
            force[k, q] += (wind[k, q] - v[k, q]) * ck - dk * v[k, q]


@njit(**_OPT)
def project_lengths(x, parent, fixed, grown_length):  # pragma: no cover - compiled
    """Follow-the-leader projection onto the grown segment lengths, parents first, in place."""
    for c in range(1, x.shape[0]):
        if fixed[c]:
            continue
        p = parent[c]
        d0 = x[c, 0] - x[p, 0]
        d1 = x[c, 1] - x[p, 1]
        d2 = x[c, 2] - x[p, 2]
        s = grown_length[c] / np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        x[c, 0] = x[p, 0] + d0 * s
        x[c, 1] = x[p, 1] + d1 * s
        x[c, 2] = x[p, 2] + d2 * s


@njit(**_OPT)
def symplectic_euler_update(x0, v0, force, inv_mass, free, h, inextensible, parent, fixed, grown_length,
                            x_out, v_out):  # pragma: no cover - compiled
    """``v1 = v0 + h F / m`` (free nodes), ``x1 = x0 + h v1``; inextensible: project x1 onto the grown
    lengths and set ``v1 = (x1 - x0) / h``. ``x_out``/``v_out`` may be ``x0``/``v0``."""
    n = x0.shape[0]
    inv_h = 1.0 / h
    for k in range(n):
        for q in range(3):
            vk = (v0[k, q] + force[k, q] * inv_mass[k] * h) * free[k]
            xk = x0[k, q]
            force[k, q] = xk  # keep x0 (the projection's velocity needs it)
            x_out[k, q] = xk + vk * h
            v_out[k, q] = vk
    if inextensible:
        project_lengths(x_out, parent, fixed, grown_length)
        for k in range(n):
            for q in range(3):
                v_out[k, q] = (x_out[k, q] - force[k, q]) * inv_h * free[k]


@njit(**_OPT)
def symplectic_euler_step(x0, v0, wind, extra, has_extra, h, parent, fixed, vpos, vnode, pair_node, ia, sa, ib, sb,
                          a0, c0, alpha, k1, k2, literal, seg_k, seg_l0, const,
                          torsion, tw_k, tw_b, tw_kt, tw_diag, tw_off, tw_parent,
                          drag_half, drag_iso, drag_scale, damping, inv_mass, free, inextensible, grown_length,
                          unit, length, tw_g, tw_work, phi, speed2, coef, force, x_out, v_out):
    # pragma: no cover - compiled
    """One symplectic Euler step, fused: the model's force at (x0, v0) (+ ``extra`` when
    ``has_extra``), then the update (see ``symplectic_euler_update``)."""
    internal_force(x0, parent, fixed, vpos, vnode, pair_node, ia, sa, ib, sb, a0, c0, alpha, k1, k2, literal,
                   seg_k, seg_l0, const, torsion, tw_k, tw_b, tw_kt, tw_diag, tw_off, tw_parent,
                   unit, length, tw_g, tw_work, phi, force)
    add_velocity_force(v0, wind, parent, unit, drag_half, drag_iso, drag_scale, damping, speed2, coef, force)
    if has_extra:
        for k in range(x0.shape[0]):
            for q in range(3):
                force[k, q] += extra[k, q]
    symplectic_euler_update(x0, v0, force, inv_mass, free, h, inextensible, parent, fixed, grown_length,
                            x_out, v_out)


@njit(**_OPT)
def verlet_first_half(x0, v0, f_int0, wind, extra, has_extra, h, parent, fixed, vpos, vnode,
                      drag_half, drag_iso, drag_scale, damping, inv_mass, free, inextensible, grown_length,
                      unit, length, speed2, coef, acc, x1, v_half, v_pred):  # pragma: no cover - compiled
    """Velocity Verlet's first half: ``a0 = (F_int(x0) + F_vel(x0, v0) [+ extra]) / m``,
    ``v_pred = v0 + h a0``, ``v_half = v0 + h/2 a0``, ``x1 = x0 + h v_half`` (free nodes);
    inextensible: project x1, ``v_half = (x1 - x0) / h``, ``v_pred = 2 v_half - v0``."""
    n = x0.shape[0]
    link_table(x0, parent, vpos, vnode, unit, length)
    for k in range(n):
        for q in range(3):
            acc[k, q] = f_int0[k, q]
    add_velocity_force(v0, wind, parent, unit, drag_half, drag_iso, drag_scale, damping, speed2, coef, acc)
    half = 0.5 * h
    for k in range(n):
        for q in range(3):
            a = acc[k, q]
            if has_extra:
                a += extra[k, q]
            a *= inv_mass[k]
            v_pred[k, q] = (v0[k, q] + h * a) * free[k]
            vh = (v0[k, q] + half * a) * free[k]
            v_half[k, q] = vh
            x1[k, q] = x0[k, q] + h * vh
    if inextensible:
        project_lengths(x1, parent, fixed, grown_length)
        inv_h = 1.0 / h
        for k in range(n):
            for q in range(3):
                vh = (x1[k, q] - x0[k, q]) * inv_h * free[k]
                v_half[k, q] = vh
                v_pred[k, q] = 2.0 * vh - v0[k, q] * free[k]


@njit(**_OPT)
def verlet_second_half(x1, v_pred, v_half, wind, extra, has_extra, h, parent, fixed, vpos, vnode, pair_node,
                       ia, sa, ib, sb, a0, c0, alpha, k1, k2, literal, seg_k, seg_l0, const,
                       torsion, tw_k, tw_b, tw_kt, tw_diag, tw_off, tw_parent,
                       drag_half, drag_iso, drag_scale, damping, inv_mass, free,
                       unit, length, tw_g, tw_work, phi, speed2, coef, f_int1, acc, v_out):
    # pragma: no cover - compiled
    """Velocity Verlet's second half: ``F_int(x1)`` into ``f_int1`` (kept for the next step), then
    ``v1 = v_half + h/2 (F_int(x1) + F_vel(x1, v_pred) [+ extra]) / m`` (free nodes)."""
    n = x1.shape[0]
    internal_force(x1, parent, fixed, vpos, vnode, pair_node, ia, sa, ib, sb, a0, c0, alpha, k1, k2, literal,
                   seg_k, seg_l0, const, torsion, tw_k, tw_b, tw_kt, tw_diag, tw_off, tw_parent,
                   unit, length, tw_g, tw_work, phi, f_int1)
    for k in range(n):
        for q in range(3):
            acc[k, q] = f_int1[k, q]
    add_velocity_force(v_pred, wind, parent, unit, drag_half, drag_iso, drag_scale, damping, speed2, coef, acc)
    half = 0.5 * h
    for k in range(n):
        for q in range(3):
            a = acc[k, q]
            if has_extra:
                a += extra[k, q]
            a *= inv_mass[k]
            v_out[k, q] = (v_half[k, q] + a * half) * free[k]
