"""The node model of Kono, Sato & Chiba built from real wood: masses, rest state, forces and stiffness.

The model is a tree of mass points (the NodeTree's nodes). Two kinds of restoring term act:

* **distance** (stretch) terms, one per node segment ``p -> n``: energy ``K_dis/2 (l - l0)^2``, i.e.
  the paper's ``M_dis = K_dis d r`` applied to both ends (the paper visits each segment from both
  ends, so the pair of forces is equal and opposite in both readings);
* **direction** (bend) terms, one per *directed triple* ``(a, k, b)``: ``k`` a node, ``a`` and ``b``
  two of its neighbours (parent, children, or the clamp's virtual neighbour). The rest arrangement
  of ``k``'s neighbours is turned by the minimal (shortest-arc) rotation ``R`` that takes the rest
  direction ``a0`` of ``a`` onto its current direction ``a``; the image ``beta = R c0`` of ``b``'s rest
  direction ``c0`` is where ``b`` ought to be: ``target = p_k + l_b beta`` with ``l_b = |p_b - p_k|``.
  Each unordered pair ``{a, b}`` gives both directed triples (``a`` aligns / ``b`` is pulled, and the
  reverse), exactly as the paper's loop does.

Readings (:class:`ModelReading`):

* ``LITERAL``: the paper's algorithm. The direction force ``K (target - p_b)`` goes to ``b`` only.
  It has no reaction, is not the gradient of anything, and its rest Jacobian is asymmetric and
  indefinite: a clamped straight rod buckles from a nudge (see docs/node-model.md).
* ``BALANCED`` (default): each directed triple is the energy

      E = K/2 |e|^2,   e = d_b - l_b beta(a),   d_b = p_b - p_k,  l_b = |d_b|,  a = d_a / |d_a|

  and the forces are its negative gradient with respect to *all three* nodes:

      F_b = -dE/dd_b = -K (e - u_b (beta . e))                       (u_b = d_b / l_b)
      F_a = -dE/dd_a = K l_b / l_a (I - a a^T) g,   g = grad_a (beta(a) . e) at fixed e
      F_k = -(F_a + F_b)                                             (E depends on d_a, d_b only)

  With Rodrigues' minimal rotation ``beta = c a0.. : beta = c c0 + w x c0 + (w.c0)/(1+c) w``,
  ``c = a0.a``, ``w = a0 x a``, the gradient at fixed ``e`` is

      g = a0 (c0.e) + (c0 x e) x a0 + [ (c0 x a0)(w.e) + (e x a0)(w.c0) ]/(1+c)
          - (w.c0)(w.e)/(1+c)^2 a0.

  Every force has its reactions and the net force of each triple is zero (E is translation
  invariant), so momentum is conserved and the rest stiffness is symmetric.

Roll: the minimal rotation fixes the roll about the aligned link to the *rest (clamp) frame*: the
reference behaves as if branches were torsionally rigid back to the clamped base. This is what gives a
lateral branch on a straight trunk its sideways (azimuthal) stiffness -- any purely rotation-invariant
local energy of point masses leaves that swing free (a zero mode, see docs/node-model.md). The price:
the energy is invariant under rigid rotations only together with the clamp frame. The model is
built frame-covariantly: a tree built rotated by ``Q`` (with its clamp) feels ``Q F(x)`` at ``Q x``,
so a rotated rest tree feels no force; rotating a built tree away from its clamp is a deformation.

Calibration (Euler-Bernoulli): segment ``s`` has ``EI_s = E pi (r_p^4 + r_n^4)/8`` and
``EA_s = E pi (r_p^2 + r_n^2)/2``. At node ``k`` every neighbour link ``a`` is a rotational spring
``s_a = 2 EI_a / l_a`` (its half segment) to the rigid joint; eliminating the joint's rotation
(star-mesh transform) gives the pair stiffness ``k_ab = s_a s_b / sum_n s_n`` [N m/rad]; for a rod
this is ``EI / l_mean``, and at the clamp (virtual neighbour with ``s = inf``) ``2 EI / l_1``. The two
directed triples of a pair share it: ``K_ab->b = k_ab / (2 l_b^2)`` [N/m], so that a small bend
``theta`` stores ``k_ab theta^2 / 2``. Distance: ``K_dis = EA / l`` (``PHYSICAL``) or capped at
``axial_softening * 16 EI / l^3`` (``SOFTENED``, about the stiffest bending mode of that segment, so an
explicit step is set by bending). Masses are lumped: half of each segment's ``rho A l`` to each end,
plus riders (``rho V``) and leaves (``leaf_mass_per_area * area``). Air damping ``K_air = 2 zeta
omega_1 m`` (mass-proportional, so the first mode gets exactly the damping ratio ``zeta``;
``omega_1`` from inverse iteration on the balanced rest stiffness).

Gravity (sag-free): the grown shape is the shape at rest *under gravity*. build_model solves for the
stress-free shape ``x*`` (the rest lengths and directions stored in the model) with
``F_elastic(x_grown; x*) + m g = 0`` by a few Newton steps with the rest stiffness (inverse statics);
the round-off residual left is stored as a constant ``node_balance_force`` (reported; tiny), so the
grown shape is an exact equilibrium and gravity still acts on every deflection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from growth.nodes import NodeTree
from sway.material import Material
from sway.state import SwayState

__all__ = ["ModelReading", "AxialMode", "SwayModel", "build_model", "SagFreeError"]


class ModelReading(str, Enum):
    """Which reading of the paper's force algorithm the model uses."""

    BALANCED = "balanced"  # gradient of a bending energy: reactions on all three nodes (default)
    LITERAL = "literal"  # exactly the paper: direction force on the pulled neighbour only


class AxialMode(str, Enum):
    """How the distance (axial) stiffness K_dis is set."""

    PHYSICAL = "physical"  # EA / l: explicit steps ~ l / sqrt(E/rho)
    SOFTENED = "softened"  # min(EA/l, axial_softening * 16 EI / l^3): bending-limited steps


class SagFreeError(ValueError):
    """The tree cannot carry its own weight near its grown shape (inverse statics did not converge)."""


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


def direction_kernel(d_a, d_b, a0, c0, k, literal: bool):
    """Forces of directed triples (vectorised; works for real and complex input).

    Args:
        d_a: ``p_a - p_k`` [m], shape (3, T) (the aligning neighbour).
        d_b: ``p_b - p_k`` [m], shape (3, T) (the pulled neighbour).
        a0: rest unit direction k -> a, shape (3, T).
        c0: rest unit direction k -> b, shape (3, T).
        k: direction stiffness K [N/m], shape (T,).
        literal: paper's reading (force on b only) or balanced (gradient on a, k, b).

    Returns:
        (F_a, F_b) [N], each shape (3, T); the force on k is ``-(F_a + F_b)`` in the balanced
        reading and zero in the literal one (there ``F_a`` is zero).
    """
    la = np.sqrt(_dot(d_a, d_a))
    a = d_a / la
    lb = np.sqrt(_dot(d_b, d_b))
    c = _dot(a0, a)
    w = _cross(a0, a)
    wc0 = _dot(w, c0)
    inv = 1.0 / (1.0 + c)
    beta = c * c0 + _cross(w, c0) + (wc0 * inv) * w
    e = d_b - lb * beta
    if literal:
        return np.zeros_like(e), -k * e
    u = d_b / lb
    f_b = -k * (e - u * _dot(beta, e))
    we = _dot(w, e)
    g = (a0 * _dot(c0, e) + _cross(_cross(c0, e), a0)
         + (_cross(c0, a0) * we + _cross(e, a0) * wc0) * inv - (wc0 * we * inv * inv) * a0)
    g = g - a * _dot(a, g)
    f_a = (k * lb / la) * g
    return f_a, f_b


def direction_energy(d_a, d_b, a0, c0, k):
    """Energy K/2 |e|^2 of each directed triple [J], shape (T,) (for tests of the gradient)."""
    la = np.sqrt(_dot(d_a, d_a))
    a = d_a / la
    lb = np.sqrt(_dot(d_b, d_b))
    c = _dot(a0, a)
    w = _cross(a0, a)
    beta = c * c0 + _cross(w, c0) + (_dot(w, c0) / (1.0 + c)) * w
    e = d_b - lb * beta
    return 0.5 * k * _dot(e, e)


@dataclass(frozen=True, eq=False)
class SwayModel:
    """A tree's constant simulation model (MuJoCo's ``mjModel``): build it with :func:`build_model`.

    All arrays are read-only. ``N`` is ``node_count``; ``V`` the virtual clamp neighbours (one per
    fixed node that has no fixed parent), held at ``virtual_position``; node indices ``>= N`` in the
    triple arrays name them.

    Attributes:
        node_tree: the tree the model was built from.
        material: the material constants used.
        reading: :class:`ModelReading`.
        axial: :class:`AxialMode`.
        rest_position: [m], (N, 3); the grown shape (an equilibrium, under gravity if on).
        stress_free_position: [m], (N, 3); the unloaded shape whose lengths/directions are stored.
        node_mass: [kg], (N,).
        node_fixed: (N,), bool.
        node_damping: K_air [N s/m], (N,).
        node_drag_area: projected wood area + one-sided leaf area [m^2], (N,).
        node_drag_coefficient_area: sum of C_d * A of wood and leaves [m^2], (N,); what drag uses.
        node_balance_force: [N], (N, 3); constant residual force that makes the rest exact.
        gravity: [m/s^2], (3,); zero when gravity is off.
        segment_stiffness: K_dis [N/m], (N,); of the segment ending at each node (0 for the root).
        segment_rest_length: [m], (N,); stress-free length (0 for the root).
        triple_node: (T, 3) int; directed triples (a, k, b): ``a`` aligns, ``b`` is pulled.
        triple_stiffness: K [N/m], (T,).
        triple_rest_a: (T, 3); rest unit direction k -> a (stress-free shape).
        triple_rest_b: (T, 3); rest unit direction k -> b.
        virtual_position: [m], (V, 3).
        first_frequency: estimated first natural frequency omega_1 [rad/s] (balanced rest
            stiffness, free DOFs).
    """

    node_tree: NodeTree
    material: Material
    reading: ModelReading
    axial: AxialMode
    rest_position: np.ndarray
    stress_free_position: np.ndarray
    node_mass: np.ndarray
    node_fixed: np.ndarray
    node_damping: np.ndarray
    node_drag_area: np.ndarray
    node_drag_coefficient_area: np.ndarray
    node_balance_force: np.ndarray
    gravity: np.ndarray
    segment_stiffness: np.ndarray
    segment_rest_length: np.ndarray
    triple_node: np.ndarray
    triple_stiffness: np.ndarray
    triple_rest_a: np.ndarray
    triple_rest_b: np.ndarray
    virtual_position: np.ndarray
    first_frequency: float
    _work: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for name in ("rest_position", "stress_free_position", "node_mass", "node_fixed", "node_damping",
                     "node_drag_area", "node_drag_coefficient_area", "node_balance_force", "gravity",
                     "segment_stiffness", "segment_rest_length", "triple_node", "triple_stiffness",
                     "triple_rest_a", "triple_rest_b", "virtual_position"):
            arr = np.array(getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        self._prepare()

    # -- structure -----------------------------------------------------------------------------

    @property
    def node_count(self) -> int:
        return int(self.rest_position.shape[0])

    @property
    def triple_count(self) -> int:
        return int(self.triple_node.shape[0])

    @property
    def mass_matrix_diagonal(self) -> np.ndarray:
        """Lumped mass per degree of freedom [kg], shape (3N,) (x, y, z of node 0, then node 1, ...)."""
        return np.repeat(self.node_mass, 3)

    @property
    def free_dof(self) -> np.ndarray:
        """Indices of the degrees of freedom of free (not fixed) nodes, shape (3 * free_count,)."""
        free = np.flatnonzero(~self.node_fixed)
        return (3 * free[:, None] + np.arange(3)[None, :]).reshape(-1)

    def rest_state(self) -> SwayState:
        """The grown shape at rest, time 0."""
        return SwayState(0.0, self.rest_position.copy(), np.zeros_like(self.rest_position))

    def _prepare(self) -> None:
        """Index arrays and work buffers built once (the model's arrays stay read-only)."""
        n = self.node_count
        v = self.virtual_position.shape[0]
        t = self.triple_count
        tri = self.triple_node
        seg_child = np.arange(1, n)
        seg_parent = self.node_tree.node_parent[1:]
        literal = self.reading is ModelReading.LITERAL
        # scatter matrix: columns [F_a of triples | F_b of triples | F of segments on child]
        rows, cols, vals = [], [], []
        ta = np.arange(t)
        if not literal:
            rows += [tri[:, 0], tri[:, 1]]
            cols += [ta, ta]
            vals += [np.ones(t), -np.ones(t)]
            rows += [tri[:, 2], tri[:, 1]]
            cols += [t + ta, t + ta]
            vals += [np.ones(t), -np.ones(t)]
        else:
            rows += [tri[:, 2]]
            cols += [t + ta]
            vals += [np.ones(t)]
        rows += [seg_child, seg_parent]
        cols += [2 * t + seg_child - 1, 2 * t + seg_child - 1]
        vals += [np.ones(n - 1), -np.ones(n - 1)]
        rows = np.concatenate(rows)
        cols = np.concatenate(cols)
        vals = np.concatenate(vals)
        keep = rows < n
        keep &= ~np.concatenate([self.node_fixed, np.ones(v, bool)])[rows]
        scatter = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n, 2 * t + n - 1))
        scatter.sum_duplicates()
        w = self._work
        w["scatter"] = scatter
        w["tri_a"] = tri[:, 0].copy()
        w["tri_k"] = tri[:, 1].copy()
        w["tri_b"] = tri[:, 2].copy()
        w["a0"] = np.ascontiguousarray(self.triple_rest_a.T)
        w["c0"] = np.ascontiguousarray(self.triple_rest_b.T)
        w["seg_child"] = seg_child
        w["seg_parent"] = seg_parent
        w["ext"] = np.empty((3, n + v))
        w["ext"][:, n:] = self.virtual_position.T
        w["col"] = np.empty((3, 2 * t + n - 1))
        w["const"] = (self.node_mass[:, None] * self.gravity[None, :] + self.node_balance_force)
        w["const"][self.node_fixed] = 0.0

    # -- forces --------------------------------------------------------------------------------

    def _check_position(self, position: np.ndarray, name: str = "position") -> np.ndarray:
        position = np.asarray(position, dtype=np.float64)
        if position.shape != (self.node_count, 3):
            raise ValueError(f"{name} must have shape ({self.node_count}, 3), got {position.shape}")
        return position

    def elastic_force(self, position: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
        """Distance + direction forces only (no gravity, no balance force) [N], shape (N, 3)."""
        position = self._check_position(position)
        w = self._work
        n = self.node_count
        t = self.triple_count
        ext = w["ext"]
        ext[:, :n] = position.T
        pk = ext[:, w["tri_k"]]
        d_a = ext[:, w["tri_a"]] - pk
        d_b = ext[:, w["tri_b"]] - pk
        f_a, f_b = direction_kernel(d_a, d_b, w["a0"], w["c0"], self.triple_stiffness,
                                    self.reading is ModelReading.LITERAL)
        col = w["col"]
        col[:, :t] = f_a
        col[:, t:2 * t] = f_b
        d = ext[:, w["seg_child"]] - ext[:, w["seg_parent"]]
        length = np.sqrt(_dot(d, d))
        col[:, 2 * t:] = d * (-self.segment_stiffness[1:] * (length - self.segment_rest_length[1:]) / length)
        if out is None:
            out = np.empty((n, 3))
        scatter = w["scatter"]
        for c in range(3):
            out[:, c] = scatter @ col[c]
        return out

    def internal_force(self, position: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Elastic forces + gravity + balance force [N], shape (N, 3); zero rows on fixed nodes.

        Args:
            position: node positions [m], shape (N, 3).
            out: optional (N, 3) float64 array to write into (avoids an allocation).
        """
        out = self.elastic_force(position, out=out)
        out += self._work["const"]
        return out

    def drag_force(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray) -> np.ndarray:
        """Aerodynamic drag ``0.5 rho_air sum(C_d A) |u_rel| u_rel``, ``u_rel = wind - velocity`` [N], (N, 3).

        ``position`` is accepted for interface symmetry (the drag area does not depend on it).
        Fixed nodes get zero rows.
        """
        velocity = self._check_position(velocity, "velocity")
        wind_velocity = self._check_position(wind_velocity, "wind_velocity")
        rel = wind_velocity - velocity
        speed = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        coef = 0.5 * self.material.air_density * self.node_drag_coefficient_area * speed
        coef[self.node_fixed] = 0.0
        return rel * coef[:, None]

    def damping_force(self, velocity: np.ndarray) -> np.ndarray:
        """Air damping ``-K_air v`` [N], shape (N, 3); zero rows on fixed nodes."""
        velocity = self._check_position(velocity, "velocity")
        out = velocity * (-self.node_damping)[:, None]
        out[self.node_fixed] = 0.0
        return out

    def max_stretch(self, position: np.ndarray) -> float:
        """Largest relative stretch ``|l - l0| / l0`` of any node segment (l0 from the grown shape)."""
        position = self._check_position(position)
        d = position[1:] - position[self.node_tree.node_parent[1:]]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        l0 = self.node_tree.segment_length[1:]
        return float(np.max(np.abs(length - l0) / l0))

    def total_energy_elastic(self, position: np.ndarray) -> float:
        """Elastic energy [J] (balanced reading's potential; for the literal reading it is only the
        energy the balanced terms would store)."""
        position = self._check_position(position)
        w = self._work
        n = self.node_count
        ext = np.empty((3, n + self.virtual_position.shape[0]))
        ext[:, :n] = position.T
        ext[:, n:] = self.virtual_position.T
        pk = ext[:, w["tri_k"]]
        e_dir = direction_energy(ext[:, w["tri_a"]] - pk, ext[:, w["tri_b"]] - pk, w["a0"], w["c0"],
                                 self.triple_stiffness).sum()
        d = ext[:, w["seg_child"]] - ext[:, w["seg_parent"]]
        length = np.sqrt(_dot(d, d))
        e_dis = 0.5 * np.sum(self.segment_stiffness[1:] * (length - self.segment_rest_length[1:]) ** 2)
        return float(e_dir + e_dis)

    # -- stiffness -----------------------------------------------------------------------------

    def stiffness_matrix(self, position: np.ndarray | None = None, *, reading: ModelReading | None = None) -> sp.csr_matrix:
        """Tangent stiffness ``K = -d(internal_force)/dx`` [N/m], sparse (3N, 3N), CSR.

        Exact to round-off: segment terms analytically, direction terms by the complex-step
        derivative of the (analytic) triple kernel. Rows *and* columns of fixed nodes' degrees of
        freedom are zero (fixed nodes never move). Symmetric for the balanced reading.

        Args:
            position: where to linearise [m], (N, 3); the rest shape if None.
            reading: linearise another reading's forces (default: the model's own).
        """
        position = self.rest_position if position is None else self._check_position(position)
        reading = self.reading if reading is None else ModelReading(reading)
        literal = reading is ModelReading.LITERAL
        w = self._work
        n = self.node_count
        v = self.virtual_position.shape[0]
        ext = np.empty((3, n + v))
        ext[:, :n] = position.T
        ext[:, n:] = self.virtual_position.T
        ia, ik, ib = w["tri_a"], w["tri_k"], w["tri_b"]
        pk = ext[:, ik]
        d_a = ext[:, ia] - pk
        d_b = ext[:, ib] - pk
        t = self.triple_count
        h = 1e-30
        # dF[role_force][role_x] : (3 force comp, 3 x comp, T)
        blocks = {}
        for which, base in (("a", d_a), ("b", d_b)):
            for comp in range(3):
                da = d_a.astype(complex)
                db = d_b.astype(complex)
                (da if which == "a" else db)[comp] += 1j * h
                f_a, f_b = direction_kernel(da, db, w["a0"], w["c0"], self.triple_stiffness, literal)
                blocks[("a", which, comp)] = f_a.imag / h
                blocks[("b", which, comp)] = f_b.imag / h
        rows, cols, vals = [], [], []
        node_of = {"a": ia, "b": ib, "k": ik}
        for fr in ("a", "b", "k"):
            for xr in ("a", "b", "k"):
                for cx in range(3):
                    if xr == "k":
                        if fr == "k":
                            dfx = (blocks[("a", "a", cx)] + blocks[("b", "a", cx)]
                                   + blocks[("a", "b", cx)] + blocks[("b", "b", cx)])
                        else:
                            dfx = -(blocks[(fr, "a", cx)] + blocks[(fr, "b", cx)])
                    else:
                        if fr == "k":
                            dfx = -(blocks[("a", xr, cx)] + blocks[("b", xr, cx)])
                        else:
                            dfx = blocks[(fr, xr, cx)]
                    if literal and fr != "b":
                        continue
                    for cf in range(3):
                        rows.append(3 * node_of[fr] + cf)
                        cols.append(3 * node_of[xr] + cx)
                        vals.append(-dfx[cf])
        # segments: K_e = k u u^T + k (1 - l0/l)(I - u u^T) on (child, parent) blocks
        d = ext[:, w["seg_child"]] - ext[:, w["seg_parent"]]
        length = np.sqrt(_dot(d, d))
        u = d / length
        ks = self.segment_stiffness[1:]
        kt = ks * (1.0 - self.segment_rest_length[1:] / length)
        for cf in range(3):
            for cx in range(3):
                blk = (ks - kt) * u[cf] * u[cx] + (kt if cf == cx else 0.0)
                for rf, rx, sign in ((w["seg_child"], w["seg_child"], 1.0), (w["seg_parent"], w["seg_parent"], 1.0),
                                     (w["seg_child"], w["seg_parent"], -1.0), (w["seg_parent"], w["seg_child"], -1.0)):
                    rows.append(3 * rf + cf)
                    cols.append(3 * rx + cx)
                    vals.append(sign * blk)
        rows = np.concatenate(rows)
        cols = np.concatenate(cols)
        vals = np.concatenate(vals)
        fixed_dof = np.concatenate([np.repeat(self.node_fixed, 3), np.ones(3 * v, bool)])
        keep = ~fixed_dof[rows] & ~fixed_dof[cols]
        k = sp.coo_matrix((vals[keep], (rows[keep], cols[keep])), shape=(3 * n, 3 * n)).tocsr()
        k.sum_duplicates()
        return k

    def max_eigenvalue_estimate(self, *, iterations: int = 60, rng: np.random.Generator | int | None = 0) -> float:
        """Largest |eigenvalue| of M^-1 K at rest (omega_max^2 [1/s^2]) by power iteration, +5 % margin."""
        k = self.stiffness_matrix()
        minv = 1.0 / self.mass_matrix_diagonal
        gen = np.random.default_rng(rng)
        x = gen.standard_normal(3 * self.node_count)
        x[np.repeat(self.node_fixed, 3)] = 0.0
        lam = 0.0
        for _ in range(iterations):
            y = minv * (k @ x)
            nrm = np.linalg.norm(y)
            if nrm == 0.0:
                return 0.0
            lam = nrm / np.linalg.norm(x)
            x = y / nrm
        return 1.05 * lam


# -- construction ----------------------------------------------------------------------------------


def _pair_stiffness(link_spring: list[float]) -> dict[tuple[int, int], float]:
    """Star-mesh transform of rotational springs ``s_n`` to a rigid joint: ``k_ab = s_a s_b / sum s``.

    An infinite spring (the clamp) gives ``k = s_other`` to it and nothing between the others.
    """
    inf = [i for i, s in enumerate(link_spring) if math.isinf(s)]
    out = {}
    m = len(link_spring)
    if inf:
        for a in range(m):
            for b in range(a + 1, m):
                if a in inf and b in inf:
                    continue
                if a in inf or b in inf:
                    out[(a, b)] = link_spring[b] if a in inf else link_spring[a]
        return out
    total = sum(link_spring)
    for a in range(m):
        for b in range(a + 1, m):
            out[(a, b)] = link_spring[a] * link_spring[b] / total
    return out


def _build_topology(tree: NodeTree, material: Material, axial: AxialMode, axial_softening: float,
                    direction_stiffness: float | None):
    """Neighbour lists, virtual clamp neighbours, pair stiffnesses and segment data."""
    n = tree.node_count
    parent = tree.node_parent
    pos = tree.node_position
    r = tree.node_radius
    e_mod = material.youngs_modulus
    seg_len = tree.segment_length
    seg_ei = np.zeros(n)
    seg_ea = np.zeros(n)
    seg_ei[1:] = e_mod * math.pi * (r[1:] ** 4 + r[parent[1:]] ** 4) / 8.0
    seg_ea[1:] = e_mod * math.pi * (r[1:] ** 2 + r[parent[1:]] ** 2) / 2.0
    children = [[] for _ in range(n)]
    for c in range(1, n):
        children[parent[c]].append(c)
    virtual = []  # (fixed node, position)
    virtual_index = {}
    for k in range(n):
        if tree.node_fixed[k] and (parent[k] < 0 or not tree.node_fixed[parent[k]]):
            if parent[k] >= 0:
                continue  # a fixed node below a moving one keeps its parent link as frame
            ch = children[k]
            if not ch:
                continue
            down = tree.root_direction if k == 0 else None
            if down is None:
                continue
            length = float(np.mean(seg_len[ch]))
            virtual_index[k] = n + len(virtual)
            virtual.append(pos[k] - length * np.asarray(down))
    tri = []
    tri_k = []
    for k in range(n):
        nbrs = []
        springs = []
        if parent[k] >= 0:
            nbrs.append(int(parent[k]))
            springs.append(2.0 * seg_ei[k] / seg_len[k])
        elif k in virtual_index:
            nbrs.append(virtual_index[k])
            springs.append(math.inf)
        for c in children[k]:
            nbrs.append(c)
            springs.append(2.0 * seg_ei[c] / seg_len[c])
        if len(nbrs) < 2:
            continue
        pairs = _pair_stiffness(springs)
        for (ia, ib), kab in pairs.items():
            a, b = nbrs[ia], nbrs[ib]
            tri.append((a, k, b, kab))
            tri.append((b, k, a, kab))
    triple_node = np.array([(a, k, b) for a, k, b, _ in tri], dtype=np.int64).reshape(-1, 3)
    pair_k = np.array([x[3] for x in tri], dtype=float)
    virtual_position = np.array(virtual, dtype=float).reshape(-1, 3)
    ext_pos = np.vstack([pos, virtual_position])
    lb = np.linalg.norm(ext_pos[triple_node[:, 2]] - ext_pos[triple_node[:, 1]], axis=1)
    if direction_stiffness is None:
        triple_k = pair_k / (2.0 * lb ** 2)
    else:
        triple_k = np.full(len(tri), float(direction_stiffness))
    seg_k = np.zeros(n)
    seg_k[1:] = seg_ea[1:] / seg_len[1:]
    if axial is AxialMode.SOFTENED:
        seg_k[1:] = np.minimum(seg_k[1:], axial_softening * 16.0 * seg_ei[1:] / seg_len[1:] ** 3)
    return triple_node, triple_k, seg_k, virtual_position, seg_len


def _lumped(tree: NodeTree, material: Material):
    n = tree.node_count
    parent = tree.node_parent
    r = tree.node_radius
    seg_len = tree.segment_length
    area = np.zeros(n)
    area[1:] = math.pi * (r[1:] ** 2 + r[parent[1:]] ** 2) / 2.0
    seg_mass = material.density * area * seg_len
    mass = 0.5 * seg_mass.copy()
    mass += np.bincount(parent[1:], weights=0.5 * seg_mass[1:], minlength=n)
    mass += material.density * tree.node_rider_volume + material.leaf_mass_per_area * tree.node_leaf_area
    proj = np.zeros(n)
    proj[1:] = (r[1:] + r[parent[1:]]) * seg_len[1:]  # 2 r_mean l
    wood = 0.5 * proj + np.bincount(parent[1:], weights=0.5 * proj[1:], minlength=n) + tree.node_rider_area
    drag_area = wood + tree.node_leaf_area
    cda = material.wood_drag_coefficient * wood + material.leaf_drag_coefficient * tree.node_leaf_area
    return mass, drag_area, cda


def _rest_directions(triple_node, ext_pos):
    d_a = ext_pos[triple_node[:, 0]] - ext_pos[triple_node[:, 1]]
    d_b = ext_pos[triple_node[:, 2]] - ext_pos[triple_node[:, 1]]
    # normalise exactly as the kernel does (same operation order) so the rest is exact
    da = np.ascontiguousarray(d_a.T)
    db = np.ascontiguousarray(d_b.T)
    a0 = da / np.sqrt(_dot(da, da))
    c0 = db / np.sqrt(_dot(db, db))
    return a0.T.copy(), c0.T.copy()


def _segment_lengths(tree: NodeTree, position: np.ndarray) -> np.ndarray:
    out = np.zeros(tree.node_count)
    d = (position[1:] - position[tree.node_parent[1:]]).T
    out[1:] = np.sqrt(_dot(d, d))
    return out


def build_model(
    node_tree: NodeTree,
    material: Material = Material(),
    *,
    reading: ModelReading | str = ModelReading.BALANCED,
    axial: AxialMode | str = AxialMode.SOFTENED,
    axial_softening: float = 1.0,
    gravity: bool = True,
    sag_free: bool = True,
    direction_stiffness: float | None = None,
    air_damping: float | None = None,
) -> SwayModel:
    """Build the constant :class:`SwayModel` of a NodeTree from material properties.

    Args:
        node_tree: the simulation nodes (parents first, root fixed and clamped).
        material: wood, foliage and air properties (SI).
        reading: ``"balanced"`` (default) or ``"literal"`` (the paper's algorithm as written).
        axial: ``"softened"`` (default) or ``"physical"`` distance stiffness.
        axial_softening: factor of the softened cap ``16 EI / l^3`` (> 0).
        gravity: apply gravity ``(0, 0, -material.gravity)``.
        sag_free: with gravity, make the grown shape the equilibrium (inverse statics); if False
            the grown shape is stress-free and the tree sags from it.
        direction_stiffness: override every triple's K [N/m] with one constant (the paper's
            ``K_dir``, e.g. 10 or 20), instead of the EI calibration.
        air_damping: override ``K_air`` [N s/m] with one constant, instead of ``2 zeta omega_1 m``.

    Raises:
        TypeError: ``node_tree`` is not a NodeTree or ``material`` not a Material.
        ValueError: a bad option (named in the message).
        SagFreeError: the tree cannot carry its own weight near its grown shape.
    """
    if not isinstance(node_tree, NodeTree):
        raise TypeError(f"build_model: node_tree must be a growth.nodes.NodeTree, got {type(node_tree).__name__}")
    if not isinstance(material, Material):
        raise TypeError(f"build_model: material must be a sway.material.Material, got {type(material).__name__}")
    try:
        reading = ModelReading(reading)
    except ValueError:
        raise ValueError(f"build_model: reading must be one of {[m.value for m in ModelReading]}, got {reading!r}") from None
    try:
        axial = AxialMode(axial)
    except ValueError:
        raise ValueError(f"build_model: axial must be one of {[m.value for m in AxialMode]}, got {axial!r}") from None
    if not (isinstance(axial_softening, (int, float)) and math.isfinite(axial_softening) and axial_softening > 0):
        raise ValueError(f"build_model: axial_softening must be a finite number > 0, got {axial_softening!r}")
    for name, val in (("gravity", gravity), ("sag_free", sag_free)):
        if not isinstance(val, (bool, np.bool_)):
            raise TypeError(f"build_model: {name} must be a bool, got {val!r}")
    for name, val in (("direction_stiffness", direction_stiffness), ("air_damping", air_damping)):
        if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
            raise ValueError(f"build_model: {name} must be None or a finite number >= 0, got {val!r}")
    if direction_stiffness is not None and direction_stiffness <= 0:
        raise ValueError(f"build_model: direction_stiffness must be > 0, got {direction_stiffness!r}")

    n = node_tree.node_count
    triple_node, triple_k, seg_k, virtual_position, seg_len0 = _build_topology(
        node_tree, material, axial, float(axial_softening), direction_stiffness)
    mass, drag_area, cda = _lumped(node_tree, material)
    g_vec = np.array([0.0, 0.0, -material.gravity]) if gravity else np.zeros(3)
    x0 = node_tree.node_position.copy()

    def make(x_star: np.ndarray, balance: np.ndarray, damping: np.ndarray, omega1: float, rd: ModelReading):
        ext = np.vstack([x_star, virtual_position])
        ra, rb = _rest_directions(triple_node, ext)
        return SwayModel(
            node_tree=node_tree, material=material, reading=rd, axial=axial,
            rest_position=x0, stress_free_position=x_star, node_mass=mass,
            node_fixed=node_tree.node_fixed.copy(), node_damping=damping, node_drag_area=drag_area,
            node_drag_coefficient_area=cda, node_balance_force=balance, gravity=g_vec,
            segment_stiffness=seg_k, segment_rest_length=_segment_lengths(node_tree, x_star),
            triple_node=triple_node, triple_stiffness=triple_k, triple_rest_a=ra, triple_rest_b=rb,
            virtual_position=virtual_position, first_frequency=omega1,
        )

    zeros = np.zeros((n, 3))
    model = make(x0, zeros, np.zeros(n), 0.0, reading)
    free = model.free_dof
    # first frequency from the balanced rest stiffness (the literal one is indefinite)
    k_bal = model.stiffness_matrix(reading=ModelReading.BALANCED)[free][:, free].tocsc()
    m_free = model.mass_matrix_diagonal[free]
    omega1 = _first_frequency(k_bal, m_free)
    if air_damping is None:
        damping = 2.0 * material.damping_ratio * omega1 * mass
    else:
        damping = np.full(n, float(air_damping))

    x_star = x0.copy()
    if gravity and sag_free:
        weight = (mass[:, None] * g_vec[None, :])
        weight[node_tree.node_fixed] = 0.0
        scale = float(np.abs(weight).max()) or 1.0
        k_own = model.stiffness_matrix()[free][:, free].tocsc()
        lu = spla.splu(k_own)
        ok = False
        previous = math.inf
        for _ in range(40):
            trial = make(x_star, zeros, damping, omega1, reading)
            resid = trial.internal_force(x0)
            rmax = float(np.abs(resid).max())
            if not np.isfinite(rmax):
                break
            # converged, or stalled at round-off of the elastic forces (the balance force takes
            # the remaining residual, which must be negligible against the weight)
            if rmax <= 1e-12 * scale or (rmax > 0.5 * previous and rmax <= 1e-7 * scale):
                ok = True
                break
            previous = rmax
            # F(x0; x*) ~ -K (x0 - x*): dF/dx* ~ +K, so x* <- x* - K^-1 r
            step = lu.solve(resid.reshape(-1)[free])
            flat = x_star.reshape(-1)
            flat[free] -= step
        if not ok:
            raise SagFreeError(
                f"build_model: the tree cannot carry its own weight near its grown shape (inverse statics "
                f"did not converge, residual {rmax:.3g} N); use stiffer wood (material.youngs_modulus), "
                f"thicker branches, or gravity=False / sag_free=False"
            )
    trial = make(x_star, zeros, damping, omega1, reading)
    balance = -trial.internal_force(x0)
    balance[node_tree.node_fixed] = 0.0
    return make(x_star, balance, damping, omega1, reading)


def _first_frequency(k_free: sp.csc_matrix, m_free: np.ndarray) -> float:
    """Lowest omega [rad/s] of K x = omega^2 M x by inverse iteration (K positive definite)."""
    if k_free.shape[0] == 0:
        return 0.0
    try:
        lu = spla.splu(k_free)
    except RuntimeError:
        return 0.0
    x = np.ones(k_free.shape[0])
    lam = 0.0
    for _ in range(60):
        y = lu.solve(m_free * x)
        lam_new = float(x @ (m_free * x)) / float(x @ (m_free * y))
        x = y / np.sqrt(y @ (m_free * y))
        if abs(lam_new - lam) <= 1e-10 * abs(lam_new):
            lam = lam_new
            break
        lam = lam_new
    return math.sqrt(max(lam, 0.0))
