"""Compiled (numba, cached) assembly of the node model's stiffness and velocity Jacobians.

Plain loops over the pairs, the segments and the nodes that add every entry straight into the
data arrays of a sparsity pattern fixed once (the slot arrays say where each entry goes, -1: an
entry on a fixed degree of freedom, left out). :mod:`sway.kernels.assembly` builds the slots and
calls these; it imports this module (and so numba) lazily.

* bending pairs: the derivatives of the analytic pair forces (``sway.model.pair_forces``, both
  readings) by the complex step, one pair at a time (exact to round-off, as
  ``SwayModel.stiffness_blocks``); with torsion the torsion terms' forces at the energy-minimising
  twist join them (``sway.kernels`` reuse ``sway._torsion_numba.pair``), with their twist columns;
* segments: ``K_e = k u u^T + k (1 - l0 / l)(I - u u^T)`` analytically;
* the velocity Jacobian ``C = -d(drag + damping)/dv`` per node analytically (the drag law of
  ``SwayModel.drag_force``: isotropic riders and leaves, each segment's cross-flow silhouette half to
  each end node with that node's own relative flow).

``error_model="numpy"``: a diverging run gets inf and nan (and its status says so), no exception.
"""

import math

import numpy as np
from numba import njit

from sway.forces._torsion_numba import pair as _torsion_pair

__all__ = ["assemble_stiffness", "assemble_velocity_jacobian"]

_H = 1e-30  # the complex step


@njit(cache=True, inline="always", error_model="numpy")
def _bend(da0, da1, da2, db0, db1, db2, a00, a01, a02, c00, c01, c02, alpha, k1, k2, literal):  # pragma: no cover
    """F_a and F_b of one pair (``sway.model.pair_forces`` for one pair; real or complex)."""
    la = np.sqrt(da0 * da0 + da1 * da1 + da2 * da2)
    lb = np.sqrt(db0 * db0 + db1 * db1 + db2 * db2)
    ax, ay, az = da0 / la, da1 / la, da2 / la
    ux, uy, uz = db0 / lb, db1 / lb, db2 / lb
    au = ax * ux + ay * uy + az * uz
    ac0 = ax * c00 + ay * c01 + az * c02
    aa0 = ax * a00 + ay * a01 + az * a02
    ua0 = ux * a00 + uy * a01 + uz * a02
    uc0 = ux * c00 + uy * c01 + uz * c02
    two_alpha = 2.0 * alpha
    q1 = 1.0 / (1.0 + aa0)
    s1 = (ac0 + alpha) * q1
    q2 = 1.0 / (1.0 + uc0)
    s2 = (ua0 + alpha) * q2
    k1lb = k1 * lb
    k2la = k2 * la
    if literal:
        fa0 = -k2la
        fa1 = k2la * (two_alpha - s2)
        fa2 = k2la
        fa3 = -k2la * s2
        fb0 = k1lb * (two_alpha - s1)
        fb1 = -k1lb
        fb2 = -k1lb * s1
        fb3 = k1lb
    else:
        t1 = (au + ua0) * q1
        t2 = (au + ac0) * q2
        f1 = uc0 + two_alpha * au - s1 * (au + ua0)
        f2 = aa0 + two_alpha * au - s2 * (au + ac0)
        h1 = (two_alpha - s1) * au - t1 * ac0 + s1 * t1 * aa0
        h2 = (two_alpha - s2) * au - t2 * ua0 + s2 * t2 * uc0
        g1 = k1lb * lb / la
        g2 = k2la * la / lb
        fa0 = -k2la * (2.0 - f2) - g1 * h1
        fa1 = k2la * (two_alpha - s2) + g1 * (two_alpha - s1)
        fa2 = k2la + g1 * s1 * t1
        fa3 = -k2la * s2 - g1 * t1
        fb0 = k1lb * (two_alpha - s1) + g2 * (two_alpha - s2)
        fb1 = -k1lb * (2.0 - f1) - g2 * h2
        fb2 = -k1lb * s1 - g2 * t2
        fb3 = k1lb + g2 * s2 * t2
    return ((fa0 * ax + fa1 * ux + fa2 * a00 + fa3 * c00,
             fa0 * ay + fa1 * uy + fa2 * a01 + fa3 * c01,
             fa0 * az + fa1 * uz + fa2 * a02 + fa3 * c02),
            (fb0 * ax + fb1 * ux + fb2 * a00 + fb3 * c00,
             fb0 * ay + fb1 * uy + fb2 * a01 + fb3 * c01,
             fb0 * az + fb1 * uz + fb2 * a02 + fb3 * c02))


@njit(cache=True, error_model="numpy")
def assemble_stiffness(ext, pair_node, rest_a, rest_b, alpha, k1, k2, literal, torsion, twist_k,
                       twist_b, twist_stiffness, phi, seg_parent, seg_k, seg_l0,
                       pair_slot, seg_slot, xt_slot, tx_slot, tt_slot, data):  # pragma: no cover - compiled
    """Add ``K = -dF/dx`` (and, with torsion, ``K_xt = -dF/dphi`` twice, as K_xt and K_tx, and the
    position-dependent part of K_tt's diagonal) into ``data``.

    Args:
        ext: node positions then the virtual clamp neighbours [m], (N + V, 3).
        pair_node: (P, 3) int, (a, k, b). rest_a, rest_b: (P, 3) rest unit directions.
        alpha: (P,) a0 . c0. k1, k2: (P,) direction stiffness [N/m]. literal, torsion: bools.
        twist_k, twist_b: (P,) twist unknowns of k's and b's sections (T: none). twist_stiffness:
            (P,) G J / l [N m/rad]. phi: (T + 1,) the twist angles [rad], phi[T] = 0.
        seg_parent: (S,) parent of node s + 1. seg_k: (S,) K_dis [N/m] (0: axial springs left out).
        seg_l0: (S,) stress-free lengths [m].
        pair_slot: (P, 81) int, entry ((fr * 3 + fc) * 3 + xr) * 3 + xc of roles (a, b, k).
        seg_slot: (S, 36) int, entry ((r * 3 + c) * 2 + r2) * 3 + c2 of roles (child, parent).
        xt_slot, tx_slot: (P, 2, 3, 3) int, [twist slot (k, b), role (a, b, k), comp] of K_xt and K_tx.
        tt_slot: (P,) int, K_tt's diagonal entry of twist_k.
        data: the pattern's data [N/m, N/rad, N m/rad], added to.
    """
    h = _H
    hx = np.empty((2, 3, 2, 3))
    hp = np.empty((2, 3, 2))
    for p in range(pair_node.shape[0]):
        ia = pair_node[p, 0]
        ik = pair_node[p, 1]
        ib = pair_node[p, 2]
        da0 = ext[ia, 0] - ext[ik, 0]
        da1 = ext[ia, 1] - ext[ik, 1]
        da2 = ext[ia, 2] - ext[ik, 2]
        db0 = ext[ib, 0] - ext[ik, 0]
        db1 = ext[ib, 1] - ext[ik, 1]
        db2 = ext[ib, 2] - ext[ik, 2]
        a00, a01, a02 = rest_a[p, 0], rest_a[p, 1], rest_a[p, 2]
        c00, c01, c02 = rest_b[p, 0], rest_b[p, 1], rest_b[p, 2]
        al = alpha[p]
        pk = phi[twist_k[p]] if torsion else 0.0
        pb = phi[twist_b[p]] if torsion else 0.0
        for j in range(6):
            za0 = complex(da0, h if j == 0 else 0.0)
            za1 = complex(da1, h if j == 1 else 0.0)
            za2 = complex(da2, h if j == 2 else 0.0)
            zb0 = complex(db0, h if j == 3 else 0.0)
            zb1 = complex(db1, h if j == 4 else 0.0)
            zb2 = complex(db2, h if j == 5 else 0.0)
            fa, fb = _bend(za0, za1, za2, zb0, zb1, zb2, a00, a01, a02, c00, c01, c02, al, k1[p], k2[p], literal)
            for c in range(3):
                hx[0, c, j // 3, j % 3] = fa[c].imag / h
                hx[1, c, j // 3, j % 3] = fb[c].imag / h
            if torsion:
                la = np.sqrt(za0 * za0 + za1 * za1 + za2 * za2)
                lb = np.sqrt(zb0 * zb0 + zb1 * zb1 + zb2 * zb2)
                r = _torsion_pair((za0 / la, za1 / la, za2 / la), (zb0 / lb, zb1 / lb, zb2 / lb), la, lb,
                                  (a00, a01, a02), (c00, c01, c02), complex(al), complex(k1[p]),
                                  complex(twist_stiffness[p]), complex(pk), complex(pb))
                for c in range(3):
                    hx[0, c, j // 3, j % 3] += r[0][c].imag / h
                    hx[1, c, j // 3, j % 3] += r[1][c].imag / h
        # K = -dF/dx over roles (a, b, k): dF/dx_k = -(dF/dd_a + dF/dd_b); F_k = -(F_a + F_b) (balanced)
        for fr in range(3):
            if fr == 2 and literal:
                continue
            for fc in range(3):
                for xr in range(3):
                    for xc in range(3):
                        if fr < 2:
                            if xr < 2:
                                val = hx[fr, fc, xr, xc]
                            else:
                                val = -(hx[fr, fc, 0, xc] + hx[fr, fc, 1, xc])
                        else:
                            if xr < 2:
                                val = -(hx[0, fc, xr, xc] + hx[1, fc, xr, xc])
                            else:
                                val = (hx[0, fc, 0, xc] + hx[0, fc, 1, xc] + hx[1, fc, 0, xc] + hx[1, fc, 1, xc])
                        slot = pair_slot[p, ((fr * 3 + fc) * 3 + xr) * 3 + xc]
                        if slot >= 0:
                            data[slot] -= val
        if torsion:
            la_r = math.sqrt(da0 * da0 + da1 * da1 + da2 * da2)
            lb_r = math.sqrt(db0 * db0 + db1 * db1 + db2 * db2)
            a_r = (da0 / la_r, da1 / la_r, da2 / la_r)
            u_r = (db0 / lb_r, db1 / lb_r, db2 / lb_r)
            g2 = 0.0
            for s in range(2):
                qk = complex(pk, h) if s == 0 else complex(pk)
                qb = complex(pb, h) if s == 1 else complex(pb)
                r = _torsion_pair((complex(a_r[0]), complex(a_r[1]), complex(a_r[2])),
                                  (complex(u_r[0]), complex(u_r[1]), complex(u_r[2])), complex(la_r),
                                  complex(lb_r), (a00, a01, a02), (c00, c01, c02), complex(al), complex(k1[p]),
                                  complex(twist_stiffness[p]), qk, qb)
                g2 = r[5].real
                for c in range(3):
                    hp[0, c, s] = r[0][c].imag / h
                    hp[1, c, s] = r[1][c].imag / h
            for s in range(2):
                for role in range(3):
                    for c in range(3):
                        if role < 2:
                            val = hp[role, c, s]
                        else:
                            val = -(hp[0, c, s] + hp[1, c, s])
                        slot = xt_slot[p, s, role, c]
                        if slot >= 0:
                            data[slot] -= val
                        slot = tx_slot[p, s, role, c]
                        if slot >= 0:
                            data[slot] -= val
            slot = tt_slot[p]
            if slot >= 0 and g2 > 0.0:
                data[slot] += k1[p] * lb_r * lb_r * g2
    # segments: blocks (child, child) = K_e, (child, parent) = -K_e, ...
    for s in range(seg_parent.shape[0]):
        c = s + 1
        q = seg_parent[s]
        d0 = ext[c, 0] - ext[q, 0]
        d1 = ext[c, 1] - ext[q, 1]
        d2 = ext[c, 2] - ext[q, 2]
        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u = (d0 / length, d1 / length, d2 / length)
        ks = seg_k[s]
        kt = ks * (1.0 - seg_l0[s] / length)
        for i in range(3):
            for j in range(3):
                ke = (ks - kt) * u[i] * u[j] + (kt if i == j else 0.0)
                for r in range(2):
                    for r2 in range(2):
                        slot = seg_slot[s, ((r * 3 + i) * 2 + r2) * 3 + j]
                        if slot >= 0:
                            data[slot] += ke if r == r2 else -ke


@njit(cache=True, error_model="numpy")
def assemble_velocity_jacobian(position, velocity, wind_velocity, seg_parent, drag_half, drag_iso, drag_scale,
                               damping, coef, grad, c_slot, data):  # pragma: no cover - compiled
    """Add ``C = -d(drag + damping)/dv`` [N s/m], per node a 3x3 block, into ``data``.

    The drag on node i is ``F_i = s_i c_i(r_i) r_i`` with ``r_i = w_i - v_i`` and ``c_i = iso_i |r_i|
    + sum_seg half_seg sqrt(|r_i|^2 - (t_seg . r_i)^2)`` over the segments ending at i (and starting
    at i); so ``C_i = s_i (c_i I + r_i grad c_i^T) + K_air,i I`` exactly.

    Args:
        position, velocity, wind_velocity: (N, 3). seg_parent: (S,) parent of node s + 1.
        drag_half: (S,) [m^2]. drag_iso: (N,) [m^2]. drag_scale: (N,) 0.5 rho_air, 0 on fixed nodes.
        damping: (N,) K_air [N s/m], 0 on fixed nodes. coef: (N,), grad: (N, 3) scratch.
        c_slot: (N, 9) int, entry 3 r + c of node i's block. data: added to.
    """
    n = position.shape[0]
    for i in range(n):
        r0 = wind_velocity[i, 0] - velocity[i, 0]
        r1 = wind_velocity[i, 1] - velocity[i, 1]
        r2 = wind_velocity[i, 2] - velocity[i, 2]
        speed = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        coef[i] = drag_iso[i] * speed
        g = drag_iso[i] / speed if speed > 0.0 else 0.0
        grad[i, 0] = g * r0
        grad[i, 1] = g * r1
        grad[i, 2] = g * r2
    for s in range(seg_parent.shape[0]):
        c = s + 1
        q = seg_parent[s]
        d0 = position[c, 0] - position[q, 0]
        d1 = position[c, 1] - position[q, 1]
        d2 = position[c, 2] - position[q, 2]
        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        t0, t1, t2 = d0 / length, d1 / length, d2 / length
        for end in range(2):
            i = c if end == 0 else q
            r0 = wind_velocity[i, 0] - velocity[i, 0]
            r1 = wind_velocity[i, 1] - velocity[i, 1]
            r2 = wind_velocity[i, 2] - velocity[i, 2]
            tu = t0 * r0 + t1 * r1 + t2 * r2
            c2 = r0 * r0 + r1 * r1 + r2 * r2 - tu * tu
            if c2 > 0.0:
                root = math.sqrt(c2)
                coef[i] += drag_half[s] * root
                g = drag_half[s] / root
                grad[i, 0] += g * (r0 - tu * t0)
                grad[i, 1] += g * (r1 - tu * t1)
                grad[i, 2] += g * (r2 - tu * t2)
    for i in range(n):
        sc = drag_scale[i]
        for r in range(3):
            rel = wind_velocity[i, r] - velocity[i, r]
            for c in range(3):
                val = sc * rel * grad[i, c]
                if r == c:
                    val += sc * coef[i] + damping[i]
                slot = c_slot[i, 3 * r + c]
                if slot >= 0:
                    data[slot] += val
