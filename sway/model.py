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

  With Rodrigues' minimal rotation ``beta = c c0 + w x c0 + (w.c0)/(1+c) w``, ``c = a0.a``,
  ``w = a0 x a``, the gradient at fixed ``e`` is

      g = a0 (c0.e) + (c0 x e) x a0 + [ (c0 x a0)(w.e) + (e x a0)(w.c0) ]/(1+c)
          - (w.c0)(w.e)/(1+c)^2 a0.

  Every force has its reactions and the net force of each triple is zero (E is translation
  invariant), so momentum is conserved and the rest stiffness is symmetric. (sway.model_loop
  evaluates exactly these cross-product formulas per node; the vectorised kernel below uses the
  equivalent reflection form, see ``_pair_coefficients``.)

Roll and torsion: the minimal rotation fixes the roll about the aligned link to the *rest (clamp)
frame*. Without torsion (``torsion=False``, and the literal reading) the reference therefore behaves
as if branches were torsionally rigid back to the clamped base; with torsion (the balanced default)
every segment carries a quasi-static twist angle with ``G J / l`` (:mod:`sway.torsion`): the joint's
frame is the minimal rotation followed by that twist, a side branch swinging sideways twists its
parent, and the twist is eliminated at each evaluation by a tree-structured linear solve (forces by
the envelope theorem; :meth:`SwayModel.stiffness_matrix` is the static condensation,
:meth:`SwayModel.stiffness_blocks` keeps the twist as unknowns). Either way the roll is anchored at
the clamp, which is what gives a lateral branch on a straight trunk its sideways (azimuthal)
stiffness -- any purely rotation-invariant local energy of point masses leaves that swing free (a
zero mode, see docs/node-model.md) -- and the energy is invariant under rigid rotations only
together with the clamp frame. The model is
built frame-covariantly: a tree built rotated by ``Q`` (with its clamp) feels ``Q F(x)`` at ``Q x``,
so a rotated rest tree feels no force; rotating a built tree away from its clamp is a deformation.

Calibration (Euler-Bernoulli): segment ``s`` has ``EI_s = E pi (r_p^4 + r_n^4)/8`` and
``EA_s = E pi (r_p^2 + r_n^2)/2``. At node ``k`` every neighbour link ``a`` is a rotational spring
``s_a = 2 EI_a / l_a`` (its half segment). The balanced reading keeps parent-anchored pairs only:
one ``(parent, k, child)`` pair per child, the parent (or clamp) link aligning and the child pulled,
with the two half-segment springs in series, ``k = s_p s_c / (s_p + s_c)`` [N m/rad] (``EI / l_mean``
on a rod, ``2 EI / l_1`` at the clamp where ``s_p = inf``), all on that directed triple:
``K = k / l_c^2`` [N/m], so a small bend ``theta`` stores ``k theta^2 / 2`` (why siblings and
child-aligned triples are left out: see ``_build_topology`` and docs/node-model.md). The literal
reading and ``direction_stiffness=`` keep pairs between all neighbours (star-mesh
``k_ab = s_a s_b / sum_n s_n``), shared by both directed triples ``K = k_ab / (2 l_b^2)``. Distance: ``K_dis = EA / l`` (``PHYSICAL``) or capped at
``axial_softening * 16 EI / l^3`` (``SOFTENED``, about the stiffest bending mode of that segment, so an
explicit step is set by bending). Masses are lumped: half of each segment's ``rho A l`` to each end,
plus riders (``rho V``) and leaves (``leaf_mass_per_area * area``). Air damping ``K_air = 2 zeta
omega_1 m`` (mass-proportional, so the first mode gets exactly the damping ratio ``zeta``;
``omega_1`` from subspace inverse iteration on the balanced rest stiffness). Drag is cross-flow:
each segment's wood silhouette ``C_d 2 r_mean l`` (half to each end) is scaled by ``|sin theta|``
between the segment's current tangent and the relative flow; riders and leaves are isotropic
(``node_drag_coefficient_area`` is the broadside total).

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
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from growth.nodes import NodeTree
from sway.material import Material
from sway.state import SwayState
from sway.forces import drag as _drag
from sway.forces import elastic as _elastic
from sway.forces import torsion as _torsion
from sway.forces.drag import drag_parts as _drag_parts  # noqa: F401  (old import path)
from sway.forces.elastic import ModelReading, _dot, pair_energy, pair_forces

__all__ = ["ModelReading", "AxialMode", "SwayModel", "build_model", "SagFreeError", "pair_forces", "pair_energy",
           "free_stiffness_factor", "TwistCondensedFactor"]


class AxialMode(str, Enum):
    """How the distance (axial) stiffness K_dis is set."""

    PHYSICAL = "physical"  # EA / l: explicit steps ~ l / sqrt(E/rho)
    SOFTENED = "softened"  # min(EA/l, axial_softening * 16 EI / l^3): bending-limited steps
    # softened springs plus the length constraint SwayModel.project_lengths, for an integrator to
    # apply after each step when model.axial is INEXTENSIBLE (the model itself cannot enforce it)
    INEXTENSIBLE = "inextensible"


SAG_FREE_STALL_TOLERANCE = 1e-3
"""Largest inverse-statics residual accepted when the iteration stalls, as a share of the largest node weight."""


class SagFreeError(ValueError):
    """The tree cannot carry its own weight near its grown shape (inverse statics did not converge)."""




@dataclass(frozen=True, eq=False)
class SwayModel:
    """A tree's constant simulation model (MuJoCo's ``mjModel``): build it with :func:`build_model`.

    All arrays are read-only. ``N`` is ``node_count``; ``V`` the virtual clamp neighbours (one per
    fixed root with children), held at ``virtual_position``; node indices ``>= N`` in
    ``pair_node`` name them. Work buffers make force evaluation allocation-light, so one model must
    not be evaluated from several threads at once.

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
        node_drag_coefficient_area: sum of C_d * A of wood (broadside) and leaves [m^2], (N,); the
            largest value; :meth:`drag_force` scales each segment's wood part by ``|sin theta|`` to
            the flow.
        node_balance_force: [N], (N, 3); constant round-off residual that makes the rest exact.
        gravity: [m/s^2], (3,); zero when gravity is off.
        segment_stiffness: K_dis [N/m], (N,); of the segment ending at each node (0 for the root).
        segment_rest_length: [m], (N,); stress-free length (0 for the root).
        pair_node: (P, 3) int; neighbour pairs (a, k, b) at node k.
        pair_stiffness: (P, 2) [N/m]; K of "a aligns, b is pulled" and of "b aligns, a is pulled".
        pair_rest_a: (P, 3); rest unit direction k -> a (stress-free shape).
        pair_rest_b: (P, 3); rest unit direction k -> b.
        virtual_position: [m], (V, 3).
        virtual_node: (V,) int; the fixed node each virtual clamp neighbour belongs to.
        first_frequency: estimated first natural angular frequency omega_1 [rad/s] of the balanced
            rest stiffness on the free DOFs, *gravity-loaded*: with gravity and the sag-free start
            it includes the geometric (pre-stress, P-delta) stiffness of the loaded grown shape,
            so a standing tree's f1 is lower than unloaded and a hanging branch's higher. K_air
            is sized with it.
        first_frequency_unloaded: the same without the gravity load (the stress-free stiffness
            at the grown shape) [rad/s]; equal to ``first_frequency`` without gravity/sag-free.
        gravity_stable: False when the gravity-loaded stiffness is not positive definite (the
            tree is past buckling under its own weight: a slow lean grows); ``first_frequency`` is
            then the unloaded one, and ``first_frequency_loaded`` is ``-sqrt(-lambda)`` of the
            offending eigenvalue (its growth rate [1/s]).
        first_frequency_loaded: the gravity-loaded value as computed (signed, see above) [rad/s].
        node_point_mass: [kg], (N,); the point masses given to :func:`build_model` (fruit, snow,
            a bird), already included in ``node_mass``.
        torsion: whether the segments twist (quasi-static twist angles, see :mod:`sway.torsion`);
            False: the joints' roll follows the minimal rotation of the parent link (torsion-free).
        pair_twist_stiffness: (P,) [N m/rad]; ``G J / l`` of the segment k -> b of each pair (0
            without torsion).
        pair_twist: (P, 2) int; twist unknown of k's section and of b's (-1: none, the clamp or a
            fixed node).
        twist_node: (T,) int; the node whose section each twist unknown turns (increasing).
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
    pair_node: np.ndarray
    pair_stiffness: np.ndarray
    pair_rest_a: np.ndarray
    pair_rest_b: np.ndarray
    virtual_position: np.ndarray
    virtual_node: np.ndarray
    first_frequency: float
    torsion: bool = False
    pair_twist_stiffness: np.ndarray | None = None
    pair_twist: np.ndarray | None = None
    twist_node: np.ndarray | None = None
    _work: dict = field(default_factory=dict, repr=False)
    first_frequency_unloaded: float = math.nan
    node_point_mass: np.ndarray | None = None
    gravity_stable: bool = True
    first_frequency_loaded: float = math.nan

    def __post_init__(self) -> None:
        for name in ("rest_position", "stress_free_position", "node_mass", "node_fixed", "node_damping",
                     "node_drag_area", "node_drag_coefficient_area", "node_balance_force", "gravity",
                     "segment_stiffness", "segment_rest_length", "pair_node", "pair_stiffness",
                     "pair_rest_a", "pair_rest_b", "virtual_position", "virtual_node"):
            arr = np.array(getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        p = self.pair_node.shape[0]
        for name, default in (("pair_twist_stiffness", np.zeros(p)), ("pair_twist", np.full((p, 2), -1, np.int64)),
                              ("twist_node", np.zeros(0, np.int64))):
            value = getattr(self, name)
            arr = np.array(default if value is None else value)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        point = np.zeros(self.node_count) if self.node_point_mass is None else np.array(self.node_point_mass, dtype=float)
        point.setflags(write=False)
        object.__setattr__(self, "node_point_mass", point)
        if math.isnan(self.first_frequency_unloaded):
            object.__setattr__(self, "first_frequency_unloaded", float(self.first_frequency))
        if math.isnan(self.first_frequency_loaded):
            object.__setattr__(self, "first_frequency_loaded", float(self.first_frequency))
        self._prepare()

    # -- structure -----------------------------------------------------------------------------

    @property
    def node_count(self) -> int:
        return int(self.rest_position.shape[0])

    @property
    def pair_count(self) -> int:
        return int(self.pair_node.shape[0])

    @property
    def triple_node(self) -> np.ndarray:
        """Directed triples (a, k, b), ``a`` aligns and ``b`` is pulled, shape (2P, 3): pair p gives
        rows 2p (a, k, b) and 2p + 1 (b, k, a)."""
        p = self.pair_node
        out = np.empty((2 * p.shape[0], 3), dtype=np.int64)
        out[0::2] = p
        out[1::2] = p[:, ::-1]
        return out

    @property
    def triple_stiffness(self) -> np.ndarray:
        """K [N/m] of each directed triple, shape (2P,), in :attr:`triple_node` order."""
        return self.pair_stiffness.reshape(-1).copy()

    @property
    def mass_matrix_diagonal(self) -> np.ndarray:
        """Lumped mass per degree of freedom [kg], shape (3N,) (x, y, z of node 0, then node 1, ...)."""
        return np.repeat(self.node_mass, 3)

    @property
    def free_dof(self) -> np.ndarray:
        """Indices of the degrees of freedom of free (not fixed) nodes, shape (3 * free_count,)."""
        free = np.flatnonzero(~self.node_fixed)
        return (3 * free[:, None] + np.arange(3)[None, :]).reshape(-1)

    @property
    def link_serial(self) -> int:
        """A counter bumped whenever the work buffers' segment vectors are recomputed (every force
        evaluation): a caller that noted it right after ``internal_force(x)`` may pass
        ``reuse_links=True`` to :meth:`velocity_force` at ``x`` while it is unchanged."""
        return int(self._work.get("link_serial", 0))

    def rest_state(self) -> SwayState:
        """The grown shape at rest, time 0."""
        return SwayState(0.0, self.rest_position.copy(), np.zeros_like(self.rest_position))

    def _prepare(self) -> None:
        """Index arrays and work buffers built once (the model's arrays stay read-only)."""
        _elastic.prepare_elastic(self)
        _drag.prepare_drag(self)
        if self.torsion:
            _torsion.prepare_twist(self)

    def _prepare_torsion(self) -> None:
        return _torsion.prepare_twist(self)

    def _twist_solve(self, g1, g2, psi, lb) -> np.ndarray:
        return _torsion.twist_solve(self, g1, g2, psi, lb)

    def _torsion_into(self, a, u, la, lb, col_pairs) -> None:
        return _torsion.torsion_into(self, a, u, la, lb, col_pairs)

    def twist_angle(self, position: np.ndarray) -> np.ndarray:
        """The sections' twist angles [rad] that minimise the energy at ``position``, (N,).

        Delegates to :func:`sway.forces.torsion.twist_angle`.
        """
        return _torsion.twist_angle(self, position)

    def _link_units(self, position: np.ndarray) -> None:
        return _elastic.link_units(self, position)

    # -- forces --------------------------------------------------------------------------------

    def _check_position(self, position: np.ndarray, name: str = "position") -> np.ndarray:
        position = np.asarray(position, dtype=np.float64)
        if position.shape != (self.node_count, 3):
            raise ValueError(f"{name} must have shape ({self.node_count}, 3), got {position.shape}")
        return position

    def elastic_force(self, position: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
        """Distance + direction forces only (no gravity, no balance force) [N], shape (N, 3).

        Delegates to :func:`sway.forces.elastic.elastic_force`.
        """
        return _elastic.elastic_force(self, position, out=out)

    def internal_force(self, position: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Elastic forces + gravity + balance force [N], shape (N, 3); zero rows on fixed nodes.

        Delegates to :func:`sway.forces.elastic.internal_force`.
        """
        return _elastic.internal_force(self, position, out)

    def drag_force(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray) -> np.ndarray:
        """Aerodynamic drag ``0.5 rho_air C_d A(u_rel) |u_rel| u_rel``, ``u_rel = wind - velocity`` [N], (N, 3).

        Delegates to :func:`sway.forces.drag.drag_force`.
        """
        return _drag.drag_force(self, position, velocity, wind_velocity)

    def velocity_force(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray, *,
                       out: np.ndarray | None = None, reuse_links: bool = False) -> np.ndarray:
        """Drag + air damping, ``drag_force(x, v, w) + damping_force(v)`` [N], (N, 3), in one pass.

        Delegates to :func:`sway.forces.drag.velocity_force`.
        """
        return _drag.velocity_force(self, position, velocity, wind_velocity, out=out, reuse_links=reuse_links)

    def _velocity_force(self, velocity: np.ndarray, wind_velocity: np.ndarray, out: np.ndarray | None, *,
                        damping: bool) -> np.ndarray:
        return _drag.drag_from_links(self, velocity, wind_velocity, out, damping=damping)

    def damping_force(self, velocity: np.ndarray) -> np.ndarray:
        """Air damping ``-K_air v`` [N], shape (N, 3); zero rows on fixed nodes.

        Delegates to :func:`sway.forces.drag.damping_force`.
        """
        return _drag.damping_force(self, velocity)

    def project_lengths(self, position: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Positions with every node segment at its grown length (the inextensible constraint).

        Follow-the-leader projection, parents first and vectorised over each depth level:
        ``p_n <- p_parent + l0_n (p_n - p_parent) / |p_n - p_parent|`` with the parent already
        projected; fixed nodes stay where they are. An integrator that wants inextensible branches
        calls it after each step (and corrects velocities as it sees fit); at the rest shape it
        changes nothing but round-off.

        Args:
            position: [m], (N, 3).
            out: optional (N, 3) array for the result (may be ``position`` itself).

        Returns:
            The projected positions [m], (N, 3).
        """
        position = self._check_position(position)
        w = self._work
        if "levels" not in w:
            parent = self.node_tree.node_parent
            depth = np.zeros(self.node_count, dtype=np.int64)
            for k in range(1, self.node_count):
                depth[k] = depth[parent[k]] + 1
            levels = []
            for d in range(1, int(depth.max()) + 1):
                idx = np.flatnonzero((depth == d) & ~self.node_fixed)
                if idx.size:
                    levels.append((idx, parent[idx], self.node_tree.segment_length[idx][:, None]))
            w["levels"] = levels
        if out is None:
            out = position.copy()
        elif out is not position:
            np.copyto(out, position)
        for idx, par, l0 in w["levels"]:
            base = out[par]
            d = out[idx] - base
            out[idx] = base + d * (l0 / np.sqrt(np.einsum("ij,ij->i", d, d))[:, None])
        return out

    def max_stretch(self, position: np.ndarray) -> float:
        """Largest relative stretch ``|l - l0| / l0`` of any node segment (l0 from the grown shape)."""
        position = self._check_position(position)
        d = position[1:] - position[self.node_tree.node_parent[1:]]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        l0 = self.node_tree.segment_length[1:]
        return float(np.max(np.abs(length - l0) / l0))

    def _pair_relative(self, position: np.ndarray, dtype=np.float64):
        return _elastic.pair_relative(self, position, dtype)

    def elastic_energy(self, position: np.ndarray) -> float:
        """Elastic energy of the balanced terms [J] (the potential of the balanced reading).

        Delegates to :func:`sway.forces.elastic.elastic_energy`.
        """
        return _elastic.elastic_energy(self, position)

    # -- stiffness -----------------------------------------------------------------------------

    def _stiffness_pattern(self):
        return _elastic.stiffness_pattern(self)

    def stiffness_matrix(self, position: np.ndarray | None = None, *, reading: ModelReading | None = None,
                         axial: bool = True) -> sp.csr_matrix:
        """Tangent stiffness ``K = -d(internal_force)/dx`` [N/m], sparse (3N, 3N), CSR.

        Delegates to :func:`sway.forces.elastic.stiffness_matrix`.
        """
        return _elastic.stiffness_matrix(self, position, reading=reading, axial=axial)

    def stiffness_blocks(self, position: np.ndarray | None = None, *, reading: ModelReading | None = None,
                         axial: bool = True):
        """The stiffness with the twist angles kept as unknowns: ``(K_xx, K_xt, K_tt)``.

        Delegates to :func:`sway.forces.elastic.stiffness_blocks`.
        """
        return _elastic.stiffness_blocks(self, position, reading=reading, axial=axial)

    def _twist_pattern(self):
        return _elastic.twist_pattern(self)

    def max_eigenvalue_estimate(self, *, iterations: int = 60, rng: np.random.Generator | int | None = 0) -> float:
        """Largest |eigenvalue| of M^-1 K at rest (omega_max^2 [1/s^2]) by power iteration, +5 % margin.

        Delegates to :func:`sway.forces.elastic.max_eigenvalue_estimate`.
        """
        return _elastic.max_eigenvalue_estimate(self, iterations=iterations, rng=rng)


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


def _parent_pair_stiffness(s_parent: float, s_child: float) -> float:
    """Parent-anchored pair stiffness [N m/rad]: the two half-segment springs in series,
    ``s_p s_c / (s_p + s_c)`` (``s_c`` at the clamp, ``s_p = inf``); ``EI / l_mean`` on a rod."""
    if math.isinf(s_parent):
        return s_child
    return s_parent * s_child / (s_parent + s_child)


def _build_topology(tree: NodeTree, material: Material, axial: AxialMode, axial_softening: float,
                    direction_stiffness: float | None, parent_anchored: bool = True):
    """Neighbour lists, virtual clamp neighbours, pair stiffnesses and segment data.

    ``parent_anchored`` (balanced reading): only (parent, k, child) pairs, the parent link aligning.
    A triple whose aligning link is a child (or a sibling) estimates the joint's rotation by the
    minimal rotation of a link that cannot sense rotation about its own axis: a rigid rotation of
    the joint about that axis (e.g. the trunk bending about the line of a lateral branch) then
    strains the pair, with a stiffness ~ EI / l that grows without bound as nodes get closer (the
    model stiffened with node count: broadleaf f1 +41 % over the FE beam at 2 000 nodes). False:
    the star-mesh pairs between all neighbours, both directed triples (the literal reading).
    """
    n = tree.node_count
    parent = tree.node_parent
    pos = tree.node_position
    r = tree.node_radius
    e_mod = material.youngs_modulus
    seg_len = tree.segment_length
    seg_ei = np.zeros(n)
    seg_ea = np.zeros(n)
    r_base = _segment_base_radius(tree)
    seg_ei[1:] = e_mod * math.pi * (r[1:] ** 4 + r_base[1:] ** 4) / 8.0
    seg_ea[1:] = e_mod * math.pi * (r[1:] ** 2 + r_base[1:] ** 2) / 2.0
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
    pairs_out = []  # (a, k, b, k_ab)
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
        if parent_anchored and (parent[k] >= 0 or k in virtual_index):
            # one pair per child, anchored on the parent link (or clamp), which aligns; the child is
            # pulled. Siblings get no pair of their own (see _parent_pair_stiffness).
            for ib in range(1, len(nbrs)):
                pairs_out.append((nbrs[0], k, nbrs[ib], _parent_pair_stiffness(springs[0], springs[ib])))
            continue
        for (ia, ib), kab in _pair_stiffness(springs).items():
            pairs_out.append((nbrs[ia], k, nbrs[ib], kab))
    pair_node = np.array([x[:3] for x in pairs_out], dtype=np.int64).reshape(-1, 3)
    pair_k = np.array([x[3] for x in pairs_out], dtype=float)
    virtual_position = np.array(virtual, dtype=float).reshape(-1, 3)
    virtual_node = np.array(sorted(virtual_index, key=virtual_index.get), dtype=np.int64)
    ext_pos = np.vstack([pos, virtual_position])
    la = np.linalg.norm(ext_pos[pair_node[:, 0]] - ext_pos[pair_node[:, 1]], axis=1)
    lb = np.linalg.norm(ext_pos[pair_node[:, 2]] - ext_pos[pair_node[:, 1]], axis=1)
    if direction_stiffness is None and parent_anchored:
        # the whole k_ab on the one directed triple "parent aligns, child pulled": K l_b^2 theta^2 / 2
        # with K = k_ab / l_b^2; the reverse triple (child aligns) gets 0
        pair_stiffness = np.stack([pair_k / lb ** 2, np.zeros_like(pair_k)], axis=1)
    elif direction_stiffness is None:
        # k_ab theta^2 / 2 shared by the two directed triples: K l^2 theta^2 / 2 each half
        pair_stiffness = np.stack([pair_k / (2.0 * lb ** 2), pair_k / (2.0 * la ** 2)], axis=1)
    else:
        pair_stiffness = np.full((len(pairs_out), 2), float(direction_stiffness))
    seg_k = np.zeros(n)
    seg_k[1:] = seg_ea[1:] / seg_len[1:]
    if axial in (AxialMode.SOFTENED, AxialMode.INEXTENSIBLE):
        seg_k[1:] = np.minimum(seg_k[1:], axial_softening * 16.0 * seg_ei[1:] / seg_len[1:] ** 3)
    return pair_node, pair_stiffness.reshape(-1, 2), seg_k, virtual_position, virtual_node


def _segment_base_radius(tree: NodeTree) -> np.ndarray:
    """Radius [m] at the base (parent end) of the segment ending at each node, (N,); 0 for the root.

    Along a branch it is the parent node's radius (segment averages follow the taper). Where a
    segment starts a new branch (the skeleton's branch id changes), the parent node sits on the
    thicker mother branch, so the lateral's own radius is used at both ends: otherwise a twig's first
    segment would get half the trunk's EI and stiffen the joint like a strut.
    """
    parent = tree.node_parent
    r = tree.node_radius
    branch = tree.skeleton.point_branch[tree.node_point]
    out = np.zeros(tree.node_count)
    starts = branch[1:] != branch[parent[1:]]
    # a one-segment lateral ending in a radius-0 tip (a cone) takes the mother's radius at its base
    own = np.where(r[1:] > 0, r[1:], r[parent[1:]])
    out[1:] = np.where(starts, own, r[parent[1:]])
    return out


def _lumped(tree: NodeTree, material: Material):
    n = tree.node_count
    parent = tree.node_parent
    r = tree.node_radius
    seg_len = tree.segment_length
    area = np.zeros(n)
    r_base = _segment_base_radius(tree)
    area[1:] = math.pi * (r[1:] ** 2 + r_base[1:] ** 2) / 2.0
    seg_mass = material.density * area * seg_len
    mass = 0.5 * seg_mass.copy()
    mass += np.bincount(parent[1:], weights=0.5 * seg_mass[1:], minlength=n)
    mass += material.density * tree.node_rider_volume + material.leaf_mass_per_area * tree.node_leaf_area
    proj = _segment_silhouette(tree)
    wood = 0.5 * proj + np.bincount(parent[1:], weights=0.5 * proj[1:], minlength=n) + tree.node_rider_area
    drag_area = wood + tree.node_leaf_area
    cda = material.wood_drag_coefficient * wood + material.leaf_drag_coefficient * tree.node_leaf_area
    return mass, drag_area, cda


def _segment_silhouette(tree: NodeTree) -> np.ndarray:
    """Broadside silhouette ``2 r_mean l`` [m^2] of the segment ending at each node, (N,); 0 for the root."""
    r = tree.node_radius
    out = np.zeros(tree.node_count)
    out[1:] = (r[1:] + _segment_base_radius(tree)[1:]) * tree.segment_length[1:]
    return out




def _rest_directions(model_like: "SwayModel", x_star: np.ndarray):
    """Rest unit directions of every pair from the stress-free shape, computed by the very code the
    force uses (the link unit table), so that at rest the current and rest directions agree bitwise."""
    _elastic.link_units(model_like, x_star)
    w = model_like._work
    unit = w["unit"]
    return unit[:, w["ia"]].T.copy(), unit[:, w["ib"]].T.copy()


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
    axial: AxialMode | str = AxialMode.PHYSICAL,
    axial_softening: float = 1.0,
    gravity: bool = True,
    sag_free: bool = True,
    direction_stiffness: float | None = None,
    air_damping: float | None = None,
    torsion: bool | None = None,
    point_mass: Any = None,
) -> SwayModel:
    """Build the constant :class:`SwayModel` of a NodeTree from material properties.

    Args:
        node_tree: the simulation nodes (parents first, root fixed and clamped).
        material: wood, foliage and air properties (SI).
        reading: ``"balanced"`` (default) or ``"literal"`` (the paper's algorithm as written).
        axial: ``"physical"`` (EA / l, the default: bones keep their length, measured 0.008-0.1 %
            stretch in the default wind on the big presets; the implicit and modal methods cost
            the same as with softer springs, the explicit ones take 2-4.5x more, smaller steps),
            ``"softened"`` (capped at ``axial_softening * 16 EI / l^3``: a bending-limited explicit
            step, but bones stretch: conifer 31 %, poplar 7 % in the default wind) or
            ``"inextensible"`` (softened springs plus :meth:`SwayModel.project_lengths` as a
            constraint the integrator applies).
        axial_softening: factor of the softened cap ``16 EI / l^3`` (> 0).
        gravity: apply gravity ``(0, 0, -material.gravity)``.
        sag_free: with gravity, make the grown shape the equilibrium (inverse statics); if False
            the grown shape is stress-free and the tree sags from it.
        direction_stiffness: override every triple's K [N/m] with one constant (the paper's
            ``K_dir``, e.g. 10 or 20), instead of the EI calibration.
        air_damping: override ``K_air`` [N s/m] with one constant, instead of ``2 zeta omega_1 m``.
        torsion: give the segments a quasi-static twist with ``G J / l`` (``G`` from
            ``material.poisson_ratio``), so that a side branch swinging sideways twists its parent
            (see :mod:`sway.torsion`). Default (None): on for the balanced reading with the EI
            calibration; the literal reading and ``direction_stiffness=`` have none (True raises).
        point_mass: extra point masses [kg] at nodes (fruit, snow, a bird): a dict ``{node: kg}``
            or an (N,) array; added to the lumped masses before the sag-free solve and the first
            frequency (so they load the tree and set its damping), with no drag area of their
            own. Recorded as :attr:`SwayModel.node_point_mass`.

    Raises:
        TypeError: ``node_tree`` is not a NodeTree or ``material`` not a Material.
        ValueError: a bad option (named in the message), or a tree the model cannot be built for
            (singular stiffness, non-finite result; the message says what to change). Numerical
            failures never escape as bare numpy / scipy errors.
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
    if torsion is not None and not isinstance(torsion, (bool, np.bool_)):
        raise TypeError(f"build_model: torsion must be None or a bool, got {torsion!r}")
    torsion_possible = reading is ModelReading.BALANCED and direction_stiffness is None
    if torsion and not torsion_possible:
        raise ValueError("build_model: torsion=True needs the balanced reading with the EI calibration "
                         "(not reading='literal' or direction_stiffness=)")
    torsion = torsion_possible if torsion is None else bool(torsion)
    extra_mass = _point_masses(point_mass, node_tree)
    _check_tree_numbers(node_tree)
    try:
        with np.errstate(all="ignore"):  # failures show as non-finite values, reported below
            return _build(node_tree, material, reading, axial, float(axial_softening), bool(gravity), bool(sag_free),
                          direction_stiffness, air_damping, extra_mass, torsion)
    except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError, OverflowError, RuntimeError) as exc:
        raise ValueError(
            f"build_model: the model of this tree could not be built ({type(exc).__name__}: {exc}); check for "
            f"extreme ratios of masses or stiffnesses (tiny nodes carrying a heavy point mass, near-zero radii "
            f"along a branch)") from None


def _point_masses(point_mass: Any, tree: NodeTree) -> np.ndarray:
    """The point masses [kg] as an (N,) array, checked (dict {node: kg} or (N,) array)."""
    n = tree.node_count
    out = np.zeros(n)
    if point_mass is None:
        return out
    if isinstance(point_mass, dict):
        for node, kg in point_mass.items():
            if isinstance(node, bool) or not isinstance(node, (int, np.integer)) or not (0 <= node < n):
                raise ValueError(f"build_model: point_mass node must be an index 0..{n - 1}, got {node!r}")
            if isinstance(kg, bool) or not isinstance(kg, (int, float, np.integer, np.floating)) \
                    or not (math.isfinite(kg) and kg >= 0):
                raise ValueError(f"build_model: point_mass at node {node} must be a finite mass >= 0 kg, got {kg!r}")
            out[int(node)] += float(kg)
    else:
        try:
            arr = np.asarray(point_mass, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"build_model: point_mass must be a dict {{node: kg}} or an ({n},) array, "
                             f"got {point_mass!r}") from None
        if arr.shape != (n,):
            raise ValueError(f"build_model: point_mass array must have shape ({n},), got {arr.shape}")
        bad = np.flatnonzero(~(np.isfinite(arr) & (arr >= 0)))
        if bad.size:
            raise ValueError(f"build_model: point_mass at node {int(bad[0])} must be a finite mass >= 0 kg, "
                             f"got {arr[bad[0]]!r}")
        out[:] = arr
    fixed = np.flatnonzero(tree.node_fixed & (out > 0))
    if fixed.size:
        raise ValueError(f"build_model: point_mass at node {int(fixed[0])}, which is fixed (it would never move); "
                         f"put it on a moving node")
    return out


def _check_tree_numbers(tree: NodeTree) -> None:
    """Finite, physical numbers in the tree (clear errors instead of NaN models)."""
    for name in ("node_radius", "node_rider_volume", "node_rider_area", "node_leaf_area"):
        arr = np.asarray(getattr(tree, name), dtype=float)
        bad = np.flatnonzero(~(np.isfinite(arr) & (arr >= 0)))
        if bad.size:
            raise ValueError(f"build_model: node_tree.{name} at node {int(bad[0])} must be finite and >= 0, "
                             f"got {arr[bad[0]]!r}")
    r = np.asarray(tree.node_radius, dtype=float)
    base = _segment_base_radius(tree)
    flat = np.flatnonzero((r[1:] == 0) & (base[1:] == 0)) + 1
    if flat.size:
        raise ValueError(f"build_model: the segment ending at node {int(flat[0])} has radius 0 at both ends "
                         f"(no bending stiffness); only a tip may have radius 0")


def _build(node_tree: NodeTree, material: Material, reading: ModelReading, axial: AxialMode, axial_softening: float,
           gravity: bool, sag_free: bool, direction_stiffness: float | None, air_damping: float | None,
           extra_mass: np.ndarray, torsion: bool = False) -> SwayModel:
    """build_model after its argument checks."""
    n = node_tree.node_count
    pair_node, pair_stiffness, seg_k, virtual_position, virtual_node = _build_topology(
        node_tree, material, axial, float(axial_softening), direction_stiffness,
        parent_anchored=reading is ModelReading.BALANCED and direction_stiffness is None)
    mass, drag_area, cda = _lumped(node_tree, material)
    mass = mass + extra_mass
    twist = _twist_topology(node_tree, material, pair_node) if torsion else {}
    g_vec = np.array([0.0, 0.0, -material.gravity]) if gravity else np.zeros(3)
    x0 = node_tree.node_position.copy()
    # the link topology the rest directions are measured with is the same for every model built here
    # (only x* and the scalars change): one helper model serves them all (it was one more per model,
    # 15 more on the default bake's inverse statics)
    direction_helper: list = []

    def make(x_star: np.ndarray, balance: np.ndarray, damping: np.ndarray, omega1: float, rd: ModelReading,
             omega1_unloaded: float = math.nan, stable: bool = True, signed: float = math.nan):
        fields = dict(
            node_tree=node_tree, material=material, reading=rd, axial=axial,
            rest_position=x0, stress_free_position=x_star, node_mass=mass,
            node_fixed=node_tree.node_fixed.copy(), node_damping=damping, node_drag_area=drag_area,
            node_drag_coefficient_area=cda, node_balance_force=balance, gravity=g_vec,
            segment_stiffness=seg_k, segment_rest_length=_segment_lengths(node_tree, x_star),
            pair_node=pair_node, pair_stiffness=pair_stiffness,
            pair_rest_a=np.zeros((pair_node.shape[0], 3)), pair_rest_b=np.zeros((pair_node.shape[0], 3)),
            virtual_position=virtual_position, virtual_node=virtual_node, first_frequency=omega1,
            first_frequency_unloaded=omega1_unloaded, node_point_mass=extra_mass, gravity_stable=stable,
            first_frequency_loaded=signed,
            torsion=torsion, **twist,
        )
        if not direction_helper:
            direction_helper.append(SwayModel(**fields))
        ra, rb = _rest_directions(direction_helper[0], x_star)
        fields.update(pair_rest_a=ra, pair_rest_b=rb)
        return SwayModel(**fields)

    zeros = np.zeros((n, 3))
    model = make(x0, zeros, np.zeros(n), 0.0, reading)
    free = model.free_dof
    # first frequency from the balanced rest stiffness (the literal one is indefinite)
    m_free = model.mass_matrix_diagonal[free]
    try:
        k_bal, lu_bal = free_stiffness_factor(model, reading=ModelReading.BALANCED)
    except RuntimeError:
        raise ValueError("build_model: the tree's rest stiffness is singular (a free node without "
                         "bending support?)") from None
    omega1 = _first_frequency(k_bal, m_free, lu_bal)
    if air_damping is None:
        damping = 2.0 * material.damping_ratio * omega1 * mass
    else:
        damping = np.full(n, float(air_damping))

    x_star = x0.copy()
    if gravity and sag_free:
        weight = (mass[:, None] * g_vec[None, :])
        weight[node_tree.node_fixed] = 0.0
        scale = float(np.abs(weight).max()) or 1.0
        lu = lu_bal if reading is ModelReading.BALANCED else free_stiffness_factor(model)[1]
        ok = False
        previous = math.inf
        # physical (stiff) axial springs make this fixed-Jacobian iteration slower on coarse, heavy
        # trees (conifer at 1.5 m segments: residual 2.7 N after 40 iterations, converging), hence 150
        best_x, best_r = x_star.copy(), math.inf
        for _ in range(150):
            trial = make(x_star, zeros, damping, omega1, reading)
            with np.errstate(all="ignore"):  # a failing solve shows as non-finite, reported below
                resid = trial.internal_force(x0)
            rmax = float(np.abs(resid).max())
            if not np.isfinite(rmax):
                break
            # converged, or stalled at round-off of the elastic forces (the balance force takes
            # the remaining residual, which must be negligible against the weight). On small, stiff
            # trees that round-off (~1e-16 of forces ~EI/l^2) reaches ~1e-6 of a light node's weight.
            if rmax <= 1e-12 * scale or (rmax > 0.5 * previous and rmax <= 1e-5 * scale):
                ok = True
                break
            previous = rmax
            if rmax < best_r:
                best_x, best_r = x_star.copy(), rmax
            # F(x0; x*) ~ -K (x0 - x*): dF/dx* ~ +K, so x* <- x* - K^-1 r
            step = lu.solve(resid.reshape(-1)[free])
            flat = x_star.reshape(-1)
            flat[free] -= step
            if not np.all(np.isfinite(flat)):
                rmax = math.inf
                break
        if not ok and best_r <= SAG_FREE_STALL_TOLERANCE * scale:
            # the fixed-rest-stiffness iteration can end in a small limit cycle on heavy hanging
            # branches (weeping_willow 0.07 N of a 2.6 kN largest node weight, honda_2_6b 0.10 N of 0.4 kN): take
            # its best point; the balance force holds the rest (at most 1e-3 of the largest weight)
            x_star, rmax, ok = best_x, best_r, True
        if not ok:
            raise SagFreeError(
                f"build_model: the tree cannot carry its own weight near its grown shape (inverse statics "
                f"did not converge, residual {rmax:.3g} N); use stiffer wood (material.youngs_modulus), "
                f"thicker branches, or gravity=False / sag_free=False"
            )
    omega1_unloaded = omega1
    gravity_stable = True
    omega_loaded = omega1
    if gravity and sag_free:
        # the gravity-loaded (geometric) stiffness of the sag-free state: the stress-free shape x*
        # pre-strains every spring at the grown shape, which is what gravity's P-delta acts through
        loaded = make(x_star, zeros, damping, omega1, reading)
        try:
            k_loaded, lu_loaded = free_stiffness_factor(loaded, reading=ModelReading.BALANCED)
            omega_loaded = _first_frequency(k_loaded, m_free, lu_loaded, signed=True)
        except RuntimeError:  # singular: exactly at the buckling load
            omega_loaded = 0.0
        gravity_stable = omega_loaded > 0
        # a tree past buckling under its own weight (measured: abop_1_24d, lowest loaded eigenvalue
        # -0.015 s^-2, an 8 s growth time) still gets the unloaded f1 for its damping
        omega1 = omega_loaded if gravity_stable else omega1_unloaded
        if air_damping is None:
            damping = 2.0 * material.damping_ratio * omega1 * mass
    trial = make(x_star, zeros, damping, omega1, reading, omega1_unloaded, gravity_stable, omega_loaded)
    # the round-off residual at the grown shape; without sag-free it is the elastic part only, so
    # gravity then pulls the tree down from its (stress-free) grown shape
    balance = -(trial.internal_force(x0) if sag_free else trial.elastic_force(x0))
    balance[node_tree.node_fixed] = 0.0
    if not (np.all(np.isfinite(balance)) and np.all(np.isfinite(x_star)) and math.isfinite(omega1)):
        raise ValueError("build_model: the model came out non-finite (extreme masses or stiffnesses); check the "
                         "tree's radii and point masses")
    return make(x_star, balance, damping, omega1, reading, omega1_unloaded, gravity_stable, omega_loaded)


def _twist_topology(tree: NodeTree, material: Material, pair_node: np.ndarray) -> dict:
    """Twist unknowns and segment torsion stiffness of the parent-anchored pairs (a, k, b).

    Every free node ``b`` pulled by a pair gets a twist unknown (its section's twist); the pair's
    aligner section is ``k``'s (none at the clamp, the root, or a fixed node). The segment k -> b
    twists with ``G J / l``, ``J = pi (r_k^4 + r_b^4) / 4`` (the segment mean of ``pi r^4 / 2``, with
    the lateral's own radius at a branch's first segment, as for EI).
    """
    n = tree.node_count
    b = pair_node[:, 2]
    k = pair_node[:, 1]
    real_b = b < n
    has = np.zeros(n, dtype=bool)
    has[b[real_b]] = True
    has &= ~tree.node_fixed
    has[0] = False
    twist_node = np.flatnonzero(has)
    index = np.full(n + 1, -1, dtype=np.int64)
    index[twist_node] = np.arange(twist_node.size)
    bb = np.where(real_b, b, n)
    pair_twist = np.stack([index[np.minimum(k, n)], index[bb]], axis=1)
    r = tree.node_radius
    r_base = _segment_base_radius(tree)
    kt = np.zeros(pair_node.shape[0])
    bi = b[real_b]
    kt[real_b] = material.shear_modulus * math.pi * (r[bi] ** 4 + r_base[bi] ** 4) / 4.0 / tree.segment_length[bi]
    return dict(pair_twist_stiffness=kt, pair_twist=pair_twist, twist_node=twist_node)


class TwistCondensedFactor:
    """Solves with the twist-condensed free stiffness ``K_c = K_xx - K_xt K_tt^-1 K_tx`` without
    forming it (it is dense on a branched tree): one sparse LU of the bordered matrix
    ``[[K_xx, K_xt], [K_tx, K_tt]]``, whose solution with a zero twist right-hand side is ``K_c^-1 b``.

    Args:
        k_xx: (n, n) free-DOF position block; k_xt: (n, T); k_tt: (T, T) (see SwayModel.stiffness_blocks).
    """

    def __init__(self, k_xx: sp.spmatrix, k_xt: sp.spmatrix, k_tt: sp.spmatrix) -> None:
        self.size = int(k_xx.shape[0])
        self.twist_count = int(k_tt.shape[0])
        self.shape = (self.size, self.size)
        aug = sp.bmat([[k_xx, k_xt], [k_xt.T, k_tt]], format="csc")
        self.lu = _factor(aug)
        lu_tt = spla.splu(sp.csc_matrix(k_tt))

        def apply(y):
            y = np.asarray(y, dtype=float)
            z = k_xt.T @ y
            return k_xx @ y - k_xt @ lu_tt.solve(z if z.ndim == 1 else np.ascontiguousarray(z))

        #: the condensed matrix as an operator (``@`` on vectors and blocks of vectors)
        self.operator = spla.LinearOperator(self.shape, matvec=apply, matmat=apply, dtype=float)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``K_c^-1 b`` for ``b`` of shape (n,) or (n, k)."""
        b = np.asarray(b, dtype=float)
        rhs = np.zeros((self.size + self.twist_count,) + b.shape[1:])
        rhs[:self.size] = b
        return self.lu.solve(rhs)[:self.size]


def free_stiffness_factor(model: "SwayModel", position: np.ndarray | None = None, *,
                          reading: ModelReading | None = None):
    """The free-DOF stiffness at ``position`` and a factorisation with ``.solve(b)`` of it.

    Returns ``(k, lu)``: without torsion ``k`` is the (n, n) CSC matrix and ``lu`` its sparse LU;
    with torsion ``k`` is the condensed stiffness as a ``LinearOperator`` (``k @ y``; the matrix is
    dense on a branched tree) and ``lu`` a :class:`TwistCondensedFactor`, which solves with it.

    Raises:
        RuntimeError: the matrix is singular (from SuperLU).
    """
    free = model.free_dof
    k_xx, k_xt, k_tt = model.stiffness_blocks(position, reading=reading)
    k = k_xx[free][:, free].tocsc()
    if k_xt is None:
        return k, _factor(k)
    lu = TwistCondensedFactor(k, k_xt[free].tocsc(), k_tt)
    return lu.operator, lu


def _factor(k_free: sp.csc_matrix):
    """Sparse LU of a free-DOF stiffness with a fill-reducing ordering suited to trees."""
    return spla.splu(k_free, permc_spec="MMD_AT_PLUS_A")


def _first_frequency(k_free: sp.csc_matrix, m_free: np.ndarray, lu=None, *, signed: bool = False) -> float:
    """Lowest omega [rad/s] of K x = omega^2 M x: subspace (block inverse) iteration on 6 vectors
    with a Rayleigh-Ritz step (trees have nearly equal x/y bending pairs, which slow a single vector).

    The block is M-orthonormalised every iteration (QR of M^1/2 Y), so a heavy point mass that
    makes the vectors nearly parallel cannot make the Ritz problem singular. ``signed``: return
    ``-sqrt(-lambda)`` for a negative eigenvalue nearest zero (an unstable stiffness) instead of 0."""
    size = k_free.shape[0]
    if size == 0:
        return 0.0
    if lu is None:
        try:
            lu = _factor(k_free)
        except RuntimeError:
            return 0.0
    block = min(6, size)
    gen = np.random.default_rng(0)
    x = np.ones((size, block))
    x[:, 1:] = gen.standard_normal((size, block - 1))
    lam = 0.0
    sqrt_m = np.sqrt(m_free)[:, None]
    for _ in range(40):
        y = lu.solve(m_free[:, None] * x)
        if not np.all(np.isfinite(y)):
            raise ValueError("build_model: the rest stiffness could not be solved (non-finite result)")
        # M-orthonormal basis of span(y) (QR of M^1/2 Y), then Rayleigh-Ritz: (Q^T K Q) c = mu c
        q, _ = np.linalg.qr(sqrt_m * y)
        y = q / sqrt_m
        ky = y.T @ (k_free @ y)
        ky = 0.5 * (ky + ky.T)
        mu, vec = np.linalg.eigh(ky)
        if signed:  # the eigenvalue nearest zero (what inverse iteration converges to)
            order = np.argsort(np.abs(mu))
            mu, vec = mu[order], vec[:, order]
        x = y @ vec
        if abs(mu[0] - lam) <= 1e-9 * abs(mu[0]):  # omega_1 to ~5e-10: far below what damping needs
            lam = mu[0]
            break
        lam = mu[0]
    lam = float(lam)
    if signed and lam < 0:
        return -math.sqrt(-lam)
    return math.sqrt(max(lam, 0.0))


def _sym_eig(a: np.ndarray, b: np.ndarray):
    """Generalised symmetric eigenproblem a c = mu b c (small dense), ascending."""
    return scipy.linalg.eigh(a, b)
