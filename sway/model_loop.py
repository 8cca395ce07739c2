"""A plain per-node Python loop of the node model's forces: the test oracle for the vectorised model.

It follows the paper's algorithm literally (for each node k, for each neighbour i: the distance force
to i, then align k's rest arrangement to i's current direction and, for each other neighbour j, the
direction force), one 3-vector at a time, and writes the minimal rotation with Rodrigues' cross
products -- a different algebra from :mod:`sway.model`'s reflection form, so that the two check each
other. It is slow by design; use it on small trees only.
"""

from __future__ import annotations

import math

import numpy as np

from sway.model import ModelReading, SwayModel

__all__ = ["internal_force_loop"]


def _unit(v: np.ndarray) -> tuple[np.ndarray, float]:
    length = math.sqrt(float(v @ v))
    return v / length, length


def _rotate_min(a0: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Minimal rotation taking unit a0 onto unit a, applied to v (Rodrigues, cross-product form)."""
    c = float(a0 @ a)
    w = np.cross(a0, a)
    return c * v + np.cross(w, v) + (float(w @ v) / (1.0 + c)) * w


def _rotate_min_gradient(a0: np.ndarray, a: np.ndarray, c0: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Gradient with respect to a (unconstrained) of (R(a0 -> a) c0) . e, e held fixed."""
    c = float(a0 @ a)
    w = np.cross(a0, a)
    wc0 = float(w @ c0)
    we = float(w @ e)
    inv = 1.0 / (1.0 + c)
    return (a0 * float(c0 @ e) + np.cross(np.cross(c0, e), a0)
            + (np.cross(c0, a0) * we + np.cross(e, a0) * wc0) * inv - (wc0 * we * inv * inv) * a0)


def internal_force_loop(model: SwayModel, position: np.ndarray) -> np.ndarray:
    """The model's internal force (elastic + gravity + balance) by a per-node Python loop [N], (N, 3).

    Args:
        model: a built SwayModel (its reading, stiffnesses and stress-free shape are used).
        position: node positions [m], shape (N, 3).
    """
    position = np.asarray(position, dtype=float)
    n = model.node_count
    parent = model.node_tree.node_parent
    literal = model.reading is ModelReading.LITERAL
    # positions of real and virtual nodes, current and stress-free
    cur = {k: position[k] for k in range(n)}
    free0 = {k: model.stress_free_position[k] for k in range(n)}
    for j, owner in enumerate(model.virtual_node):
        cur[n + j] = model.virtual_position[j]
        free0[n + j] = model.virtual_position[j]
    neighbours: dict[int, list[int]] = {k: [] for k in range(n)}
    for j, owner in enumerate(model.virtual_node):
        neighbours[int(owner)].append(n + j)
    for k in range(1, n):
        neighbours[k].insert(0, int(parent[k]))
    for k in range(1, n):
        neighbours[int(parent[k])].append(k)
    stiffness = {}  # (aligning, k, pulled) -> K
    for (a, k, b), (k1, k2) in zip(model.pair_node.tolist(), model.pair_stiffness.tolist()):
        stiffness[(a, k, b)] = k1
        stiffness[(b, k, a)] = k2

    force = {k: np.zeros(3) for k in cur}
    for k in range(n):
        for i in neighbours[k]:
            d_i = cur[i] - cur[k]
            a, l_i = _unit(d_i)
            # distance force on the neighbour (each segment is visited from both ends)
            if i < n:
                seg = i if i > k and parent[i] == k else k
                l0 = model.segment_rest_length[seg]
                force[i] += -model.segment_stiffness[seg] * (l_i - l0) * a
            a0, _ = _unit(free0[i] - free0[k])
            for j in neighbours[k]:
                if j == i:
                    continue
                kdir = stiffness[(i, k, j)]
                c0, _ = _unit(free0[j] - free0[k])
                d_j = cur[j] - cur[k]
                u, l_j = _unit(d_j)
                beta = _rotate_min(a0, a, c0)
                e = d_j - l_j * beta  # = p_j - (p_k + l_j beta): minus the pull toward the target
                if literal:
                    force[j] += -kdir * e
                    continue
                f_j = -kdir * (e - u * float(beta @ e))
                g = _rotate_min_gradient(a0, a, c0, e)
                g = g - a * float(a @ g)
                f_i = (kdir * l_j / l_i) * g
                force[j] += f_j
                force[i] += f_i
                force[k] -= f_i + f_j
    out = np.array([force[k] for k in range(n)])
    out += model.node_mass[:, None] * model.gravity[None, :] + model.node_balance_force
    out[model.node_fixed] = 0.0
    return out
