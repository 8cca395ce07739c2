"""Compiled (numba) kernels of sway.torsion: the same algebra per pair, imported lazily.

``pair`` is :func:`sway.torsion.torsion_forces` and :func:`sway.torsion.torsion_scalars` for one
pair (real or complex input); ``hessian`` takes its complex-step derivatives inside the loop.
Tested equal to the numpy functions to round-off (tests/sway/test_torsion.py). ``error_model="numpy"``:
a diverging run gets inf and nan (and its status says so), not a ZeroDivisionError.
"""

import numpy as np
from numba import njit

@njit(cache=True, inline="always", error_model="numpy")
def dot(p, q):  # pragma: no cover - compiled
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]

@njit(cache=True, inline="always", error_model="numpy")
def cross(p, q):  # pragma: no cover
    return (p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0])

@njit(cache=True, inline="always", error_model="numpy")
def lin(x, p, y, q):  # pragma: no cover
    return (x * p[0] + y * q[0], x * p[1] + y * q[1], x * p[2] + y * q[2])

@njit(cache=True, inline="always", error_model="numpy")
def scale(x, p):  # pragma: no cover
    return (x * p[0], x * p[1], x * p[2])

@njit(cache=True, error_model="numpy")
def pair_at(a, u, la, lb, a0, c0, alpha, k1, kt, pk, pb, psi):  # pragma: no cover
    """``pair`` with the reference twist ``psi`` given (from ``pair_scalars`` of the same a, u:
    the compiled explicit step computes it once for the twist solve and reuses it here)."""
    q1 = 1.0 / (1.0 + dot(a, a0))
    s = (dot(a, c0) + alpha) * q1
    beta = lin(2.0 * alpha - s, a, 1.0, lin(-s, a0, 1.0, c0))
    ba = cross(beta, a)
    au = dot(a, u)
    abeta = dot(a, beta)
    bu = dot(beta, u)
    g1 = dot(u, ba)
    g2 = bu - abeta * au
    pos = g2.real > 0.0
    h = 0.5 * pk * pk if pos else 0.0 * pk
    big_v = lin(pk, ba, -h, lin(1.0, beta, -abeta, a))
    uv = pk * g1 - h * g2
    klb = k1 * lb
    grad_b = scale(-klb, lin(1.0, big_v, uv, u))
    e = lin(pk, cross(a, u), -h, lin(1.0, u, -au, a))
    ea = dot(e, a) + dot(e, a0)
    jte = lin(2.0 * alpha - s, e, -ea * q1, lin(1.0, c0, -s, a0))
    inner = lin(pk, cross(u, beta), h, lin(au, beta, abeta, u))
    grad_a = scale(-klb * lb, lin(1.0, inner, 1.0, jte))
    tau = psi + pb + alpha * pk
    ktau = kt * tau
    inv_t = 1.0 / (1.0 + bu)
    gu = lin(inv_t, cross(beta, u), -1.0 / (1.0 + dot(c0, u)), cross(c0, u))
    vv = lin(1.0, beta, inv_t, lin(1.0, u, -bu, beta))
    ga = lin(1.0, cross(a, vv), dot(a, vv) * q1, cross(a0, a))
    grad_a = lin(1.0, grad_a, ktau, ga)
    gu = lin(1.0, gu, -dot(u, gu), u)
    grad_b = lin(1.0, grad_b, ktau / lb, gu)
    grad_a = scale(1.0 / la, lin(1.0, grad_a, -dot(a, grad_a), a))
    de_k = -k1 * lb * lb * (g1 - (pk if pos else 0.0 * pk) * g2) + ktau * alpha
    return scale(-1.0, grad_a), scale(-1.0, grad_b), de_k, ktau, g1, g2, psi

@njit(cache=True, error_model="numpy")
def pair(a, u, la, lb, a0, c0, alpha, k1, kt, pk, pb):  # pragma: no cover
    return pair_at(a, u, la, lb, a0, c0, alpha, k1, kt, pk, pb, pair_scalars(a, u, a0, c0, alpha)[2])

@njit(cache=True, error_model="numpy")
def pair_scalars(a, u, a0, c0, alpha):  # pragma: no cover - compiled
    """g1, g2 and psi of one pair (the part of ``pair`` the twist solve needs)."""
    q1 = 1.0 / (1.0 + dot(a, a0))
    s = (dot(a, c0) + alpha) * q1
    beta = lin(2.0 * alpha - s, a, 1.0, lin(-s, a0, 1.0, c0))
    au = dot(a, u)
    bu = dot(beta, u)
    g1 = dot(u, cross(beta, a))
    g2 = bu - dot(a, beta) * au
    sk = 1.0 + dot(a0, a)
    vk = cross(a0, a)
    st = 1.0 + bu
    vt = cross(beta, u)
    sc = 1.0 + dot(c0, u)
    vc = scale(-1.0, cross(c0, u))
    s1 = st * sk - dot(vt, vk)
    v1 = lin(st, vk, sk, vt)
    v1 = lin(1.0, v1, 1.0, cross(vt, vk))
    s2 = sc * s1 - dot(vc, v1)
    v2 = lin(sc, v1, s1, vc)
    v2 = lin(1.0, v2, 1.0, cross(vc, v1))
    return g1, g2, -2.0 * np.arctan(dot(v2, c0) / s2)


@njit(cache=True, error_model="numpy")
def scalars(A, U, A0, C0, alpha, g1, g2, psi):  # pragma: no cover
    for p in range(A.shape[1]):
        r = pair_scalars((A[0, p], A[1, p], A[2, p]), (U[0, p], U[1, p], U[2, p]),
                         (A0[0, p], A0[1, p], A0[2, p]), (C0[0, p], C0[1, p], C0[2, p]), alpha[p])
        g1[p] = r[0]
        g2[p] = r[1]
        psi[p] = r[2]


@njit(cache=True, error_model="numpy")
def forces(A, U, la, lb, A0, C0, alpha, k1, kt, pk, pb, FA, FB):  # pragma: no cover
    for p in range(A.shape[1]):
        r = pair((A[0, p], A[1, p], A[2, p]), (U[0, p], U[1, p], U[2, p]), la[p], lb[p],
                 (A0[0, p], A0[1, p], A0[2, p]), (C0[0, p], C0[1, p], C0[2, p]), alpha[p], k1[p], kt[p],
                 pk[p], pb[p])
        for c in range(3):
            FA[c, p] += r[0][c]
            FB[c, p] += r[1][c]

@njit(cache=True, error_model="numpy")
def hessian(DA, DB, A0, C0, alpha, k1, kt, pk, pb, HX, HP):  # pragma: no cover
    """HX[r, c, xr, xc, p] = d F_r,c / d (d_a, d_b)_xr,xc; HP[r, c, slot, p] = d F_r,c / d phi."""
    h = 1e-30
    for p in range(DA.shape[1]):
        a0 = (A0[0, p], A0[1, p], A0[2, p])
        c0 = (C0[0, p], C0[1, p], C0[2, p])
        for j in range(8):
            da = [complex(DA[0, p]), complex(DA[1, p]), complex(DA[2, p])]
            db = [complex(DB[0, p]), complex(DB[1, p]), complex(DB[2, p])]
            qk = complex(pk[p])
            qb = complex(pb[p])
            if j < 3:
                da[j] += 1j * h
            elif j < 6:
                db[j - 3] += 1j * h
            elif j == 6:
                qk += 1j * h
            else:
                qb += 1j * h
            la = np.sqrt(da[0] * da[0] + da[1] * da[1] + da[2] * da[2])
            lb = np.sqrt(db[0] * db[0] + db[1] * db[1] + db[2] * db[2])
            a = (da[0] / la, da[1] / la, da[2] / la)
            u = (db[0] / lb, db[1] / lb, db[2] / lb)
            r = pair(a, u, la, lb, a0, c0, complex(alpha[p]), complex(k1[p]), complex(kt[p]), qk, qb)
            for c in range(3):
                if j < 6:
                    HX[0, c, j // 3, j % 3, p] = r[0][c].imag / h
                    HX[1, c, j // 3, j % 3, p] = r[1][c].imag / h
                else:
                    HP[0, c, j - 6, p] = r[0][c].imag / h
                    HP[1, c, j - 6, p] = r[1][c].imag / h



@njit(cache=True, error_model="numpy")
def tree_solve(diag, off, parent, rhs, out):  # pragma: no cover - compiled
    """H x = rhs for a symmetric tree-structured H (see sway.torsion.tree_solve)."""
    n = diag.shape[0]
    d = diag.copy()
    r = rhs.copy()
    for j in range(n - 1, -1, -1):
        p = parent[j]
        if p >= 0:
            f = off[j] / d[j]
            d[p] -= f * off[j]
            r[p] -= f * r[j]
    for j in range(n):
        p = parent[j]
        x = r[j]
        if p >= 0:
            x -= off[j] * out[p]
        out[j] = x / d[j]
