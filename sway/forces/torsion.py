"""Torsion of the balanced node model: one quasi-static twist angle per segment (vectorised kernels).

Every node ``k`` that ends a segment ``parent(k) -> k`` carries a **section frame**
``R_k = Rot(t_k, phi_k) P_k``: the minimal rotation ``P_k = R(t_k0 -> t_k)`` of its segment's
rest tangent onto the current one (what the torsion-free model uses) followed by a **twist**
``phi_k`` about the current tangent. A fixed node (the clamp) has ``R = I``.

Two energies use the twist, both on the balanced model's parent-anchored bending pairs
``(a, k, b)`` (``a`` the parent or the clamp's virtual neighbour, ``b`` a child of ``k``):

* **bending with a twisted joint.** The child's reference direction is ``R_k c0`` instead of
  ``P_k c0 = beta``. To second order in the twist, ``Rot(t, phi) beta = beta + phi v1 - phi^2/2 v2``
  with ``v1 = t_k x beta = beta x a`` and ``v2 = beta - (a.beta) a`` (``a = -t_k``, the unit
  direction k -> parent), so the pair energy ``K l_b^2 (1 - u . R_k c0)`` gains

      E_c = -K l_b^2 (phi_k g1 - phi_k^2/2 g2),   g1 = u . v1,  g2 = u . v2   (g2 clamped at >= 0)

  which is linear in ``d_b = l_b u`` and carries ``a`` through ``beta(a)``. At rest ``g1 = 0`` and
  ``g2 = 1 - alpha^2`` (``alpha = a0 . c0``): a side branch at angle ``theta`` to its parent resists
  a twist of the joint with ``k sin^2 theta`` (``k = K l_b^2``, the pair's rotational stiffness),
  a collinear continuation not at all.
* **torsion of the segment k -> b**: ``E_t = k_t/2 tau^2`` with ``k_t = G J_s / l_s`` (``J_s =
  pi (r_k^4 + r_b^4)/4``, the segment mean of ``pi r^4 / 2``) and the twist strain

      tau = psi + phi_b + alpha phi_k

  ``psi`` is the reference twist: the twist about ``u`` of ``P_b`` relative to ``P_k`` after the
  joint's predicted child direction ``beta`` is carried onto ``u`` by the minimal rotation
  ``T = R(beta -> u)``: ``Q = P_b^T T P_k`` fixes ``c0`` and is the rotation ``Rot(c0, -psi)``
  (computed from unnormalised quaternions ``(1 + p.q, p x q)``). ``alpha phi_k = -(t_k0 . t_b0)
  phi_k`` is the part of the joint's twist about the parent tangent that twists the child (the
  rest is a swing of the child, which the bending pair sees). ``psi`` is exactly 0 for a clamp pair
  and zero to first order on a straight rod.

Both terms are quadratic in the twist angles, so at given positions the twist that minimises the
energy (the branches' torsional inertia is neglected: their torsional modes lie far above any
frame rate) is one linear solve with a tree-structured matrix
``H = sum_pairs K l_b^2 g2 e_k e_k^T + sum_pairs k_t (e_b + alpha e_k)(e_b + alpha e_k)^T``.
The forces are the position gradient at that twist (envelope theorem), and the stiffness is the
static condensation ``K_xx - K_xphi H^-1 K_phix``.

The gradient of ``psi`` (derived from the angular variation of the minimal rotations, checked
against complex-step derivatives in tests/sway/test_torsion.py):

    grad_u psi = (beta x u)/(1 + beta.u) - (c0 x u)/(1 + c0.u)
    grad_a psi = a x v + (a.v)(a0 x a)/(1 + a.a0),   v = beta + (u - (beta.u) beta)/(1 + beta.u)

(unconstrained gradients with respect to the unit vectors; project and divide by the length for
the segment vectors). Every function here accepts complex input (complex-step derivatives).
"""

from __future__ import annotations

import numpy as np

__all__ = ["torsion_scalars", "torsion_forces", "torsion_energy", "reference_twist"]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _qmul(s1, v1, s2, v2):
    """Quaternion product (s1, v1)(s2, v2)."""
    return s1 * s2 - _dot(v1, v2), s1 * v2 + s2 * v1 + _cross(v1, v2)


def _beta(a, a0, c0, alpha):
    """beta = R(a0 -> a) c0 (reflection form), and s, 1/(1 + a.a0)."""
    q1 = 1.0 / (1.0 + _dot(a, a0))
    s = (_dot(a, c0) + alpha) * q1
    return (2.0 * alpha - s) * a - s * a0 + c0, s, q1


def reference_twist(a, u, a0, c0, beta):
    """psi: the twist about u of P_b = R(c0 -> u) relative to R(beta -> u) P_k, P_k = R(a0 -> a); (P,)."""
    sk, vk = 1.0 + _dot(a0, a), _cross(a0, a)
    st, vt = 1.0 + _dot(beta, u), _cross(beta, u)
    sc, vc = 1.0 + _dot(c0, u), -_cross(c0, u)  # conjugate of R(c0 -> u)
    s, v = _qmul(st, vt, sk, vk)
    s, v = _qmul(sc, vc, s, v)
    return -2.0 * np.arctan(_dot(v, c0) / s)


def torsion_scalars(a, u, a0, c0, alpha):
    """beta, g1 = u.(beta x a), g2 = u.beta - (a.beta)(a.u) (unclamped) and psi of each pair."""
    beta, _, _ = _beta(a, a0, c0, alpha)
    g1 = _dot(u, _cross(beta, a))
    g2 = _dot(u, beta) - _dot(a, beta) * _dot(a, u)
    return beta, g1, g2, reference_twist(a, u, a0, c0, beta)


def _positive(g2):
    return np.where(np.real(g2) > 0.0, g2, 0.0)


def torsion_energy(d_a, d_b, a0, c0, alpha, k1, kt, phi_k, phi_b):
    """The torsion terms' energy of each pair [J], (P,) (coupling + segment torsion)."""
    la = np.sqrt(_dot(d_a, d_a))
    lb = np.sqrt(_dot(d_b, d_b))
    a, u = d_a / la, d_b / lb
    _, g1, g2, psi = torsion_scalars(a, u, a0, c0, alpha)
    tau = psi + phi_b + alpha * phi_k
    return -k1 * lb * lb * (phi_k * g1 - 0.5 * phi_k * phi_k * _positive(g2)) + 0.5 * kt * tau * tau


def torsion_forces(a, u, la, lb, a0, c0, alpha, k1, kt, phi_k, phi_b):
    """Forces of the torsion terms at fixed twist, and the twist gradients of their energy.

    Args:
        a, u: current unit directions k -> a and k -> b, (3, P). la, lb: lengths [m], (P,).
        a0, c0: rest unit directions, (3, P). alpha: a0 . c0, (P,).
        k1: bending stiffness K [N/m] of the pair (a aligns, b pulled), (P,).
        kt: segment torsion stiffness G J / l [N m/rad], (P,).
        phi_k, phi_b: twist angles [rad] of k's section (0 for the clamp) and of b's, (P,).

    Returns:
        (F_a, F_b, dE/dphi_k, dE/dphi_b): forces [N] on a and b, (3, P) each (the force on k is
        ``-(F_a + F_b)``), and [N m] (P,) each.
    """
    beta, s, q1 = _beta(a, a0, c0, alpha)
    ba = _cross(beta, a)
    au, abeta, bu = _dot(a, u), _dot(a, beta), _dot(beta, u)
    g1 = _dot(u, ba)
    g2 = bu - abeta * au
    psi = reference_twist(a, u, a0, c0, beta)
    m2 = np.real(g2) > 0.0
    h = np.where(m2, 0.5 * phi_k * phi_k, 0.0)
    klb = k1 * lb
    # coupling: E_c = -K l_b (d_b . V), V = phi v1 - h v2
    v2 = beta - abeta * a
    big_v = phi_k * ba - h * v2
    uv = phi_k * g1 - h * g2
    grad_b = -klb * (big_v + uv * u)
    e = phi_k * _cross(a, u) - h * (u - au * a)
    jte = (2.0 * alpha - s) * e - (_dot(e, a + a0) * q1) * (c0 - s * a0)
    grad_a = -(klb * lb) * (phi_k * _cross(u, beta) + h * (au * beta + abeta * u) + jte)
    # segment torsion: E_t = kt/2 tau^2
    tau = psi + phi_b + alpha * phi_k
    ktau = kt * tau
    inv_t = 1.0 / (1.0 + bu)
    cu = _dot(c0, u)
    gu = _cross(beta, u) * inv_t - _cross(c0, u) / (1.0 + cu)
    vv = beta + (u - bu * beta) * inv_t
    ga = _cross(a, vv) + (_dot(a, vv) * q1) * _cross(a0, a)
    grad_a = grad_a + ktau * ga
    gu = gu - _dot(u, gu) * u
    grad_b = grad_b + (ktau / lb) * gu
    grad_a = (grad_a - _dot(a, grad_a) * a) / la
    de_k = -k1 * lb * lb * (g1 - np.where(m2, phi_k, 0.0) * g2) + ktau * alpha
    return -grad_a, -grad_b, de_k, ktau


# -- the twist solve: a symmetric tree-structured system ---------------------------------------------


def compiled_kernels():
    """The module :mod:`sway.forces._torsion_numba` (numba kernels), or None where numba is not installed."""
    global _COMPILED
    if _COMPILED is None:
        try:
            from sway.forces import _torsion_numba
        except ImportError:  # pragma: no cover - numba is in the project's environment
            _COMPILED = False
        else:
            _COMPILED = _torsion_numba
    return _COMPILED or None


_COMPILED = None


def tree_solve(diag: np.ndarray, off: np.ndarray, parent: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``H x = rhs`` for a symmetric matrix whose only off-diagonal entries are
    ``H[j, parent[j]] = off[j]`` with ``parent[j] < j`` (``-1``: none), by elimination leaves first
    (no fill-in, O(n)).

    Args:
        diag: H's diagonal, (n,). off: (n,). parent: (n,) int64. rhs: (n,).

    Returns:
        x, (n,).
    """
    out = np.empty_like(rhs)
    kernels = compiled_kernels()
    if kernels is not None:
        kernels.tree_solve(diag, off, parent, rhs, out)
        return out
    import scipy.sparse as sp  # pragma: no cover - without numba
    import scipy.sparse.linalg as spla  # pragma: no cover

    n = diag.size  # pragma: no cover
    j = np.flatnonzero(parent >= 0)  # pragma: no cover
    h = sp.csc_matrix((np.concatenate([diag, off[j], off[j]]),  # pragma: no cover
                       (np.concatenate([np.arange(n), j, parent[j]]), np.concatenate([np.arange(n), parent[j], j]))),
                      shape=(n, n))
    return spla.spsolve(h, rhs)  # pragma: no cover


# -- the model's twist (quasi-static, eliminated at each evaluation) -------------------------------


def twist_solve_constants(model, alpha: np.ndarray) -> tuple:
    """The twist solve's constant part from the model's public arrays.

    Returns ``(tk, tb, kt, diag, off, parent)``: each pair's kept and base twist unknown (the last
    pairs' missing one mapped to ``t``, one past the end), the pair twist stiffness, H's diagonal and
    off-diagonal (the twist unknown's coupling to its parent's) and the parent of each twist unknown (-1 at
    the root). H is a tree: unknowns must follow their parent's.
    """
    t = model.twist_node.shape[0]
    tk = np.asarray(model.pair_twist[:, 0], dtype=np.int64)
    tb = np.asarray(model.pair_twist[:, 1], dtype=np.int64)
    tk_ext = np.where(tk < 0, t, tk).astype(np.int64)
    tb_ext = np.where(tb < 0, t, tb).astype(np.int64)
    kt = np.ascontiguousarray(model.pair_twist_stiffness, dtype=np.float64)
    diag = (np.bincount(tb_ext, weights=kt, minlength=t + 1)
            + np.bincount(tk_ext, weights=kt * alpha * alpha, minlength=t + 1))[:t]
    off = np.zeros(t)
    par = np.full(t, -1, dtype=np.int64)
    has = tb >= 0
    off[tb[has]] = (kt * alpha)[has]
    par[tb[has]] = tk[has]
    if np.any(par >= np.arange(t)):
        raise ValueError("SwayModel: twist unknowns must follow their parent's (nodes parents first)")
    return tk_ext, tb_ext, kt, np.ascontiguousarray(diag, dtype=np.float64), off, par


def prepare_twist(model) -> None:
    """Index arrays of the twist solve, into ``model._derived``: H's constant part, its tree structure."""
    w = model._derived
    alpha = w["alpha"]
    w["tw_k"], w["tw_b"], w["tw_kt"], w["tw_diag"], w["tw_off"], w["tw_parent"] = twist_solve_constants(model, alpha)
    w["tw_kt_alpha"] = w["tw_kt"] * alpha


def twist_buffers(model, w: dict) -> None:
    """The scratch of the twist solve, into a workspace ``w``."""
    t = model.twist_node.shape[0]
    p = model.pair_count
    w["tw_phi"] = np.zeros(t + 1)  # the last twist solve, with a 0 slot for "none"
    w["tw_g"] = np.empty((3, p))  # g1, g2, psi
    w["tw_pk"] = np.empty(p)
    w["tw_pb"] = np.empty(p)


def twist_solve(model, g1, g2, psi, lb, w: dict) -> np.ndarray:
    """The twist angles [rad] minimising the energy at given pair scalars, (T + 1,) (last: 0), in the
    workspace ``w`` (the result is its buffer: copy it to keep it)."""
    t = model.twist_node.shape[0]
    tk, tb = w["tw_k"], w["tw_b"]
    klb2 = w["k1"] * lb * lb
    diag = w["tw_diag"] + np.bincount(tk, weights=klb2 * np.maximum(g2, 0.0), minlength=t + 1)[:t]
    psi_kt = psi * w["tw_kt"]
    rhs = (np.bincount(tk, weights=klb2 * g1 - psi * w["tw_kt_alpha"], minlength=t + 1)
           - np.bincount(tb, weights=psi_kt, minlength=t + 1))[:t]
    phi = w["tw_phi"]
    phi[:t] = tree_solve(diag, w["tw_off"], w["tw_parent"], rhs)
    phi[t] = 0.0
    return phi


def torsion_into(model, a, u, la, lb, col_pairs, w: dict) -> None:
    """Add the torsion terms' forces on a and b at the energy-minimising twist to ``col_pairs``."""
    kernels = compiled_kernels()
    if kernels is None:  # pragma: no cover - numba is in the project's environment
        _, g1, g2, psi = torsion_scalars(a, u, w["a0"], w["c0"], w["alpha"])
        phi = twist_solve(model, g1, g2, psi, lb, w)
        f_a, f_b, _, _ = torsion_forces(a, u, la, lb, w["a0"], w["c0"], w["alpha"], w["k1"], w["tw_kt"],
                                        phi[w["tw_k"]], phi[w["tw_b"]])
        col_pairs[0] += f_a
        col_pairs[1] += f_b
        return
    g1, g2, psi = w["tw_g"]
    kernels.scalars(a, u, w["a0"], w["c0"], w["alpha"], g1, g2, psi)
    phi = twist_solve(model, g1, g2, psi, lb, w)
    pk = phi.take(w["tw_k"], out=w["tw_pk"])
    pb = phi.take(w["tw_b"], out=w["tw_pb"])
    kernels.forces(a, u, la, lb, w["a0"], w["c0"], w["alpha"], w["k1"], w["tw_kt"], pk, pb,
                   col_pairs[0], col_pairs[1])


def twist_angle(model, position: np.ndarray, *, work: dict | None = None) -> np.ndarray:
    """The sections' twist angles [rad] that minimise the energy at ``position``, (N,).

    Node ``k``'s entry is the twist of its section frame about its segment's tangent, beyond the
    minimal rotation from the rest tangent (0 for the root, fixed nodes, and without torsion).
    """
    from sway.forces.elastic import pair_relative  # elastic imports this module

    position = model._check_position(position)
    out = np.zeros(model.node_count)
    if not model.torsion:
        return out
    d_a, d_b, _ = pair_relative(model, position)
    w = model.new_workspace() if work is None else work
    la = np.sqrt(_dot(d_a, d_a))
    lb = np.sqrt(_dot(d_b, d_b))
    _, g1, g2, psi = torsion_scalars(d_a / la, d_b / lb, w["a0"], w["c0"], w["alpha"])
    phi = twist_solve(model, g1, g2, psi, lb, w)
    out[model.twist_node] = phi[:-1]
    return out
