"""A plain per-node Python loop of the node model's forces: the test oracle for the vectorised model.

It follows the paper's algorithm literally (for each node k, for each neighbour i: the distance force
to i, then align k's rest arrangement to i's current direction and, for each other neighbour j, the
direction force), one 3-vector at a time, and writes the minimal rotation with Rodrigues' cross
products -- a different algebra from :mod:`sway.model`'s reflection form, so that the two check each
other. It is slow by design; use it on small trees only.

Torsion (a model built with ``torsion=True``, see :mod:`sway.torsion`) is evaluated here by its own
route: the twisted bending and segment-torsion energy of each pair is written with rotation
*matrices* (Rodrigues' form of each minimal rotation, the reference twist read off the composed
matrix ``P_b^T R(beta -> u) P_k`` by its axial vector and trace), the twist angles come from a dense
solve of the twist equations assembled pair by pair, and the forces are the complex-step
derivatives of that energy at those angles -- not the vectorised kernel's quaternions and
hand-derived gradients.
"""

from __future__ import annotations

import cmath
import math

import numpy as np

from sway.model import ModelReading, SwayModel

__all__ = ["ModelLoop", "internal_force_loop"]


def _sub(p, q):
    return (p[0] - q[0], p[1] - q[1], p[2] - q[2])


def _dot(p, q) -> float:
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]


def _cross(p, q):
    return (p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0])


def _comb(*terms):
    """Sum of scalar * vector terms: _comb((s1, v1), (s2, v2), ...)."""
    x = y = z = 0.0
    for s, v in terms:
        x += s * v[0]
        y += s * v[1]
        z += s * v[2]
    return (x, y, z)


def _unit(v):
    length = math.sqrt(_dot(v, v))
    return (v[0] / length, v[1] / length, v[2] / length), length


def _cunit(v):
    length = cmath.sqrt(_dot(v, v))
    return (v[0] / length, v[1] / length, v[2] / length), length


def _rmin_matrix(p, q):
    """Minimal rotation taking unit p onto unit q as a row-major 9-tuple (Rodrigues)."""
    c = _dot(p, q)
    w0, w1, w2 = _cross(p, q)
    k = 1.0 / (1.0 + c)
    return (c + w0 * w0 * k, -w2 + w0 * w1 * k, w1 + w0 * w2 * k,
            w2 + w1 * w0 * k, c + w1 * w1 * k, -w0 + w1 * w2 * k,
            -w1 + w2 * w0 * k, w0 + w2 * w1 * k, c + w2 * w2 * k)


def _matmul(x, y):
    """Product of two row-major 3x3 9-tuples."""
    return (x[0] * y[0] + x[1] * y[3] + x[2] * y[6], x[0] * y[1] + x[1] * y[4] + x[2] * y[7],
            x[0] * y[2] + x[1] * y[5] + x[2] * y[8],
            x[3] * y[0] + x[4] * y[3] + x[5] * y[6], x[3] * y[1] + x[4] * y[4] + x[5] * y[7],
            x[3] * y[2] + x[4] * y[5] + x[5] * y[8],
            x[6] * y[0] + x[7] * y[3] + x[8] * y[6], x[6] * y[1] + x[7] * y[4] + x[8] * y[7],
            x[6] * y[2] + x[7] * y[5] + x[8] * y[8])


def _transpose(x):
    return (x[0], x[3], x[6], x[1], x[4], x[7], x[2], x[5], x[8])


def _torsion_pair(d_a, d_b, a0, c0, k1, kt, phi_k, phi_b, alpha, energy=True):
    """One pair's twist scalars (g1, g2, psi), or its torsion energy at the given twist angles."""
    a, _ = _cunit(d_a)
    u, l_b = _cunit(d_b)
    beta = _rotate_min(a0, a, c0)
    g1 = _dot(u, _cross(beta, a))
    g2 = _dot(u, beta) - _dot(a, beta) * _dot(a, u)
    q = _matmul(_transpose(_rmin_matrix(c0, u)), _matmul(_rmin_matrix(beta, u), _rmin_matrix(a0, a)))
    axial = ((q[7] - q[5]) / 2, (q[2] - q[6]) / 2, (q[3] - q[1]) / 2)
    psi = -cmath.atan(_dot(c0, axial) / ((q[0] + q[4] + q[8] - 1) / 2))
    if not energy:
        return g1.real, g2.real, psi.real
    tau = psi + phi_b + alpha * phi_k
    g2p = g2 if g2.real > 0 else 0.0
    return -k1 * l_b * l_b * (phi_k * g1 - 0.5 * phi_k * phi_k * g2p) + 0.5 * kt * tau * tau


def _rotate_min(a0, a, v):
    """Minimal rotation taking unit a0 onto unit a, applied to v (Rodrigues, cross-product form)."""
    c = _dot(a0, a)
    w = _cross(a0, a)
    return _comb((c, v), (1.0, _cross(w, v)), (_dot(w, v) / (1.0 + c), w))


def _rotate_min_gradient(a0, a, c0, e):
    """Gradient with respect to a (unconstrained) of (R(a0 -> a) c0) . e, e held fixed."""
    c = _dot(a0, a)
    w = _cross(a0, a)
    wc0 = _dot(w, c0)
    we = _dot(w, e)
    inv = 1.0 / (1.0 + c)
    return _comb((_dot(c0, e), a0), (1.0, _cross(_cross(c0, e), a0)), (we * inv, _cross(c0, a0)),
                 (wc0 * inv, _cross(e, a0)), (-wc0 * we * inv * inv, a0))


class ModelLoop:
    """Per-node loop evaluation of one model's internal force (set-up once, then call)."""

    def __init__(self, model: SwayModel) -> None:
        self.model = model
        n = model.node_count
        parent = model.node_tree.node_parent
        self.literal = model.reading is ModelReading.LITERAL
        self.virtual = {n + j: tuple(model.virtual_position[j].tolist()) for j in range(len(model.virtual_node))}
        neighbours: dict[int, list[int]] = {k: [] for k in range(n)}
        for j, owner in enumerate(model.virtual_node):
            neighbours[int(owner)].append(n + j)
        for k in range(1, n):
            neighbours[k].insert(0, int(parent[k]))
        for k in range(1, n):
            neighbours[int(parent[k])].append(k)
        self.neighbours = neighbours
        self.stiffness = {}  # (aligning, k, pulled) -> K
        for (a, k, b), (k1, k2) in zip(model.pair_node.tolist(), model.pair_stiffness.tolist()):
            self.stiffness[(a, k, b)] = k1
            self.stiffness[(b, k, a)] = k2
        free0 = {k: tuple(row) for k, row in enumerate(model.stress_free_position.tolist())}
        free0.update(self.virtual)
        self.rest_unit = {(k, i): _unit(_sub(free0[i], free0[k]))[0] for k in range(n) for i in neighbours[k]}
        self.segment = {}  # (k, i) -> (K_dis, l0) of the segment joining them
        for c in range(1, n):
            kd, l0 = float(model.segment_stiffness[c]), float(model.segment_rest_length[c])
            self.segment[(c, int(parent[c]))] = self.segment[(int(parent[c]), c)] = (kd, l0)
        self.const = model.node_mass[:, None] * model.gravity[None, :] + model.node_balance_force
        self.torsion = bool(getattr(model, "torsion", False))
        if self.torsion:
            self.twist_count = int(model.twist_node.shape[0])
            self.pairs = [(int(a), int(k), int(b), float(k1), float(kt), int(tk), int(tb))
                          for (a, k, b), (k1, _), kt, (tk, tb) in zip(model.pair_node.tolist(),
                                                                     model.pair_stiffness.tolist(),
                                                                     model.pair_twist_stiffness.tolist(),
                                                                     model.pair_twist.tolist())]

    def _torsion_force(self, cur, add) -> None:
        """Add the torsion terms' forces (complex-step gradient of the energy at the solved twist)."""
        t = self.twist_count
        h_mat = np.zeros((t, t))
        rhs = np.zeros(t)
        data = []
        for a, k, b, k1, kt, tk, tb in self.pairs:
            d_a = _sub(cur[a], cur[k])
            d_b = _sub(cur[b], cur[k])
            a0 = self.rest_unit[(k, a)]
            c0 = self.rest_unit[(k, b)]
            alpha = _dot(a0, c0)
            g1, g2, psi = _torsion_pair(d_a, d_b, a0, c0, k1, kt, 0.0, 0.0, alpha, energy=False)
            klb2 = k1 * _dot(d_b, d_b)
            # dE/dphi = 0: (K l^2 g2+ + kt alpha^2) phi_k + kt alpha phi_b = K l^2 g1 - kt alpha psi, ...
            if tk >= 0:
                h_mat[tk, tk] += klb2 * max(g2, 0.0) + kt * alpha * alpha
                rhs[tk] += klb2 * g1 - kt * alpha * psi
            if tb >= 0:
                h_mat[tb, tb] += kt
                rhs[tb] -= kt * psi
                if tk >= 0:
                    h_mat[tk, tb] += kt * alpha
                    h_mat[tb, tk] += kt * alpha
            data.append((a, k, b, d_a, d_b, a0, c0, alpha))
        phi = np.linalg.solve(h_mat, rhs) if t else np.zeros(0)
        h = 1e-30
        for (a, k, b, d_a, d_b, a0, c0, alpha), (_, _, _, k1, kt, tk, tb) in zip(data, self.pairs):
            pk = float(phi[tk]) if tk >= 0 else 0.0
            pb = float(phi[tb]) if tb >= 0 else 0.0
            grad = []
            for which in range(2):
                g = []
                for c in range(3):
                    da = [complex(x) for x in d_a]
                    db = [complex(x) for x in d_b]
                    (da, db)[which][c] += 1j * h
                    g.append(_torsion_pair(da, db, a0, c0, k1, kt, pk, pb, alpha).imag / h)
                grad.append(g)
            add(a, grad[0], -1.0)
            add(b, grad[1], -1.0)
            add(k, grad[0])
            add(k, grad[1])

    def internal_force(self, position: np.ndarray) -> np.ndarray:
        """Internal force (elastic + gravity + balance) [N], (N, 3), zero rows on fixed nodes."""
        model = self.model
        n = model.node_count
        cur = {k: tuple(row) for k, row in enumerate(np.asarray(position, dtype=float).tolist())}
        cur.update(self.virtual)
        force = {k: [0.0, 0.0, 0.0] for k in cur}

        def add(k, v, s=1.0):
            f = force[k]
            f[0] += s * v[0]
            f[1] += s * v[1]
            f[2] += s * v[2]

        for k in range(n):
            nbrs = self.neighbours[k]
            for i in nbrs:
                a, l_i = _unit(_sub(cur[i], cur[k]))
                # distance force on the neighbour (each segment is visited from both ends)
                if i < n:
                    kd, l0 = self.segment[(k, i)]
                    add(i, a, -kd * (l_i - l0))
                a0 = self.rest_unit[(k, i)]
                for j in nbrs:
                    if j == i:
                        continue
                    kdir = self.stiffness.get((i, k, j), 0.0)
                    if kdir == 0.0:
                        continue  # no directed triple (parent-anchored pairs: a child never aligns)
                    c0 = self.rest_unit[(k, j)]
                    d_j = _sub(cur[j], cur[k])
                    u, l_j = _unit(d_j)
                    beta = _rotate_min(a0, a, c0)
                    e = _comb((1.0, d_j), (-l_j, beta))  # p_j - (p_k + l_j beta)
                    if self.literal:
                        add(j, e, -kdir)  # pulled toward the target, no reaction
                        continue
                    f_j = _comb((-kdir, e), (kdir * _dot(beta, e), u))
                    g = _rotate_min_gradient(a0, a, c0, e)
                    g = _comb((1.0, g), (-_dot(a, g), a))
                    s = kdir * l_j / l_i
                    add(j, f_j)
                    add(i, g, s)
                    add(k, f_j, -1.0)
                    add(k, g, -s)
        if self.torsion:
            self._torsion_force(cur, add)
        out = np.array([force[k] for k in range(n)])
        out += self.const
        out[model.node_fixed] = 0.0
        return out


    def drag_force(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray) -> np.ndarray:
        """Cross-flow drag per node, one segment end at a time [N], (N, 3) (see SwayModel.drag_force).

        Node k's coefficient is ``C_d,wood (rider area) + C_d,leaf (leaf area)`` times ``|u|`` plus,
        for every segment touching k, ``C_d,wood r_mean l |u| |sin theta|`` (half the segment's
        silhouette ``2 r_mean l``), with ``theta`` the angle between the segment's current tangent
        and k's relative flow ``u``; the force is ``0.5 rho_air coefficient u``.
        """
        model = self.model
        tree = model.node_tree
        mat = model.material
        n = model.node_count
        parent = tree.node_parent
        pos = np.asarray(position, dtype=float).tolist()
        rel = (np.asarray(wind_velocity, dtype=float) - np.asarray(velocity, dtype=float)).tolist()
        radius = tree.node_radius
        branch = tree.skeleton.point_branch[tree.node_point]
        out = np.zeros((n, 3))
        for k in range(n):
            if model.node_fixed[k]:
                continue
            u = rel[k]
            speed = math.sqrt(_dot(u, u))
            coef = (mat.wood_drag_coefficient * tree.node_rider_area[k]
                    + mat.leaf_drag_coefficient * tree.node_leaf_area[k]) * speed
            segments = ([k] if k > 0 else []) + [c for c in self.neighbours[k] if c < n and parent[c] == k]
            for c in segments:
                p = int(parent[c])
                # a segment starting a new branch uses the lateral's own radius at both ends
                r_base = radius[c] if branch[c] != branch[p] else radius[p]
                half_area = 0.5 * (radius[c] + r_base) * tree.segment_length[c]  # half of 2 r_mean l
                t, _ = _unit(_sub(pos[c], pos[p]))
                along = _dot(t, u)
                sin_speed = math.sqrt(max(speed * speed - along * along, 0.0))  # |u| |sin theta|
                coef += mat.wood_drag_coefficient * half_area * sin_speed
            out[k] = 0.5 * mat.air_density * coef * np.asarray(u)
        return out


def internal_force_loop(model: SwayModel, position: np.ndarray) -> np.ndarray:
    """The model's internal force by the per-node loop [N], (N, 3) (sets up a :class:`ModelLoop`)."""
    return ModelLoop(model).internal_force(position)
