"""Reference linear Euler-Bernoulli frame finite-element model of a NodeTree (the accuracy yardstick).

Every node segment of the tree (``node_parent[n] -> n``) becomes one or more 3D frame elements
(12 degrees of freedom: 3 translations and 3 rotations at each end) with axial (EA), torsion (GJ)
and bending about two axes (EI) stiffness of a solid circular section of the branch's radius, and a
consistent (or HRZ-lumped) mass matrix. Fixed nodes are clamped (all six degrees of freedom held).

It answers, independently of the node model under test:

- natural frequencies and mode shapes (:meth:`BeamModel.modes`): a dense generalised eigen-solve
  (``scipy.linalg.eigh``) for small models, sparse shift-invert (``scipy.sparse.linalg.eigsh``,
  sigma = 0) for large ones;
- static deflection under node loads (:meth:`BeamModel.static_displacement`);
- the time response to a load (e.g. the wind drag of :mod:`sway`) by modal superposition
  (:meth:`BeamModel.simulate`), each mode advanced *exactly* as a damped oscillator under a load
  varying linearly over each (small) step (:class:`ModalOscillators`).

Where it is not the truth: it is linear (small deflection: no geometric stiffening, no gravity
pre-stress, no large rotations); shear deformation is neglected and so, unless ``rotary_inertia=True``,
is the rotary inertia of bending (Euler-Bernoulli, good for slender branches, length/radius >> 10;
the polar inertia of torsion is always in); a segment's section is that of
its mid-point radius (taper is piecewise constant); branch joints are rigid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from growth.nodes import NodeTree
from sway.material import Material
from sway.integrators.oscillators import ModalOscillators
from sway.motion import Motion, SwayStatus

__all__ = [
    "BeamModel",
    "BeamModes",
    "ModalOscillators",
    "cantilever_frequency",
    "cantilever_tip_deflection",
    "EULER_BERNOULLI_BETA_L",
]

#: beta_n L of a clamped-free Euler-Bernoulli beam, first five modes.
EULER_BERNOULLI_BETA_L = (1.875104069, 4.694091133, 7.854757438, 10.99554073, 14.13716839)

#: Above this many free degrees of freedom the eigen-solve goes sparse (shift-invert).
DENSE_DOF_LIMIT = 1800


def cantilever_frequency(mode: int, *, length: float, radius: float, material: Material) -> float:
    """Euler-Bernoulli natural frequency [Hz] of a uniform clamped-free solid round rod.

    Args:
        mode: 1-based mode number (1..5).
        length: rod length [m].
        radius: rod radius [m].
        material: E and rho are used.
    """
    if not 1 <= int(mode) <= len(EULER_BERNOULLI_BETA_L):
        raise ValueError(f"mode must be 1..{len(EULER_BERNOULLI_BETA_L)}, got {mode!r}")
    area = math.pi * radius**2
    inertia = math.pi * radius**4 / 4.0
    beta_l = EULER_BERNOULLI_BETA_L[int(mode) - 1]
    return beta_l**2 / (2.0 * math.pi * length**2) * math.sqrt(material.youngs_modulus * inertia / (material.density * area))


def cantilever_tip_deflection(load: float, *, length: float, radius: float, material: Material) -> float:
    """Static tip deflection P L^3 / (3 E I) [m] of a uniform round cantilever under a tip load P [N]."""
    inertia = math.pi * radius**4 / 4.0
    return load * length**3 / (3.0 * material.youngs_modulus * inertia)


# -- element matrices ---------------------------------------------------------------------------


def _hermite_stiffness(ei: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Bending stiffness for (v1, theta1, v2, theta2), theta = dv/dx; shape (E, 4, 4)."""
    L = length
    k = np.empty((L.size, 4, 4))
    k[:, 0] = np.stack([12 * np.ones_like(L), 6 * L, -12 * np.ones_like(L), 6 * L], axis=1)
    k[:, 1] = np.stack([6 * L, 4 * L**2, -6 * L, 2 * L**2], axis=1)
    k[:, 2] = -k[:, 0]
    k[:, 3] = np.stack([6 * L, 2 * L**2, -6 * L, 4 * L**2], axis=1)
    return k * (ei / L**3)[:, None, None]


def _hermite_mass(mass_per_length: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Consistent bending mass for (v1, theta1, v2, theta2); shape (E, 4, 4)."""
    L = length
    one = np.ones_like(L)
    m = np.empty((L.size, 4, 4))
    m[:, 0] = np.stack([156 * one, 22 * L, 54 * one, -13 * L], axis=1)
    m[:, 1] = np.stack([22 * L, 4 * L**2, 13 * L, -3 * L**2], axis=1)
    m[:, 2] = np.stack([54 * one, 13 * L, 156 * one, -22 * L], axis=1)
    m[:, 3] = np.stack([-13 * L, -3 * L**2, -22 * L, 4 * L**2], axis=1)
    return m * (mass_per_length * L / 420.0)[:, None, None]


# Local DOF order per end: ux uy uz rx ry rz. Bending in the local x-y plane uses (uy, rz) with
# rz = dv/dx; in the x-z plane (uz, ry) with ry = -dw/dx, hence the sign flips.
_XY = np.array([1, 5, 7, 11])
_XZ = np.array([2, 4, 8, 10])
_XZ_SIGN = np.array([1.0, -1.0, 1.0, -1.0])


def _rotary_mass(rho_i: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Consistent rotary inertia of bending (Rayleigh beam) for (v1, theta1, v2, theta2); (E, 4, 4)."""
    L = length
    one = np.ones_like(L)
    m = np.empty((L.size, 4, 4))
    m[:, 0] = np.stack([36 * one, 3 * L, -36 * one, 3 * L], axis=1)
    m[:, 1] = np.stack([3 * L, 4 * L**2, -3 * L, -(L**2)], axis=1)
    m[:, 2] = -m[:, 0]
    m[:, 3] = np.stack([3 * L, -(L**2), -3 * L, 4 * L**2], axis=1)
    return m * (rho_i / (30.0 * L))[:, None, None]


def _local_matrices(
    length: np.ndarray, radius: np.ndarray, material: Material, rotary_inertia: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Local 12x12 stiffness and consistent mass of solid round frame elements; shapes (E, 12, 12).

    The mass has the translations' and the torsion's (polar inertia ``rho J``) consistent terms and,
    with ``rotary_inertia``, the rotary inertia of bending ``rho I`` (Rayleigh beam)."""
    e, g, rho = material.youngs_modulus, material.shear_modulus, material.density
    area = np.pi * radius**2
    inertia = np.pi * radius**4 / 4.0
    polar = 2.0 * inertia
    n = length.size
    k = np.zeros((n, 12, 12))
    m = np.zeros((n, 12, 12))
    pair = np.array([[1.0, -1.0], [-1.0, 1.0]])
    pair_mass = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0
    for i, a in enumerate((0, 6)):
        for j, b in enumerate((0, 6)):
            k[:, a, b] = pair[i, j] * e * area / length  # axial
            k[:, a + 3, b + 3] = pair[i, j] * g * polar / length  # torsion
            m[:, a, b] = pair_mass[i, j] * rho * area * length
            m[:, a + 3, b + 3] = pair_mass[i, j] * rho * polar * length
    kb = _hermite_stiffness(e * inertia, length)
    mb = _hermite_mass(rho * area, length)
    if rotary_inertia:
        mb = mb + _rotary_mass(rho * inertia, length)
    k[:, _XY[:, None], _XY[None, :]] = kb
    m[:, _XY[:, None], _XY[None, :]] = mb
    s = _XZ_SIGN[:, None] * _XZ_SIGN[None, :]
    k[:, _XZ[:, None], _XZ[None, :]] = kb * s
    m[:, _XZ[:, None], _XZ[None, :]] = mb * s
    return k, m


def _rotation(axis: np.ndarray) -> np.ndarray:
    """Rows = local x (along the element), y, z in world coordinates; shape (E, 3, 3)."""
    x = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    ref = np.tile(np.array([0.0, 0.0, 1.0]), (x.shape[0], 1))
    near_z = np.abs(x[:, 2]) > 0.9
    ref[near_z] = np.array([1.0, 0.0, 0.0])
    y = np.cross(ref, x)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=1)


@dataclass(frozen=True, eq=False)
class BeamModes:
    """Natural modes of a :class:`BeamModel`, lowest first.

    Attributes:
        frequency: [Hz], shape (mode_count,).
        omega: [rad/s], shape (mode_count,).
        shape: mass-normalised mode shapes over the free degrees of freedom, shape
            (free_dof_count, mode_count): ``shape.T @ M @ shape = I``.
        node_shape: translational part at the tree's nodes [m per unit modal coordinate], shape
            (mode_count, node_count, 3); zero at fixed nodes.
    """

    frequency: np.ndarray
    omega: np.ndarray
    shape: np.ndarray
    node_shape: np.ndarray

    @property
    def mode_count(self) -> int:
        return int(self.frequency.shape[0])


class BeamModel:
    """Linear 3D frame finite-element model of a NodeTree, clamped at its fixed nodes.

    Args:
        node_tree: the tree (its node segments become the elements).
        material: E, G (from Poisson's ratio), rho; leaf mass per area for lumped foliage mass.
        subdivisions: elements per node segment (>= 1); the extra finite-element nodes lie evenly
            along each segment. More subdivisions converge the reference independently of the node
            placement under test.
        mass: ``"consistent"`` (accurate) or ``"lumped"`` (HRZ diagonal lumping).
        include_riders: add the wood of rider twigs and the leaves lumped on each node as point
            masses at that node (as the node model does).
        rotary_inertia: add the rotary inertia of bending ``rho I`` to the consistent mass (a
            Rayleigh beam; default False: Euler-Bernoulli, which the closed-form cantilever values
            are). The polar (torsional) inertia ``rho J`` is always in.

    Attributes:
        node_tree, material, subdivisions, mass_kind.
        fe_node_count: tree nodes first (same indices), then the interior subdivision nodes.
        fe_node_position: [m], shape (fe_node_count, 3).
        element_node: shape (element_count, 2), int; the two finite-element nodes of each element.
        element_radius: [m], shape (element_count,).
        free_dof: indices of the free degrees of freedom in ``6 * fe_node_count``.
        stiffness: sparse (free_dof_count, free_dof_count) [N/m, N, N m] stiffness matrix.
        mass: sparse (free_dof_count, free_dof_count) [kg, kg m, kg m^2] mass matrix.
    """

    def __init__(
        self,
        node_tree: NodeTree,
        material: Material = Material(),
        *,
        subdivisions: int = 1,
        mass: str = "consistent",
        include_riders: bool = True,
        rotary_inertia: bool = False,
    ) -> None:
        if not isinstance(node_tree, NodeTree):
            raise TypeError(f"node_tree must be a growth.nodes.NodeTree, got {type(node_tree).__name__}")
        if not isinstance(material, Material):
            raise TypeError(f"material must be a sway.material.Material, got {type(material).__name__}")
        if isinstance(subdivisions, bool) or int(subdivisions) != subdivisions or subdivisions < 1:
            raise ValueError(f"subdivisions must be an integer >= 1, got {subdivisions!r}")
        if mass not in ("consistent", "lumped"):
            raise ValueError(f"mass must be 'consistent' or 'lumped', got {mass!r}")
        self.node_tree = node_tree
        self.material = material
        self.subdivisions = int(subdivisions)
        self.mass_kind = mass
        self.rotary_inertia = bool(rotary_inertia)
        self._build(include_riders)
        self._modes: BeamModes | None = None
        self._factor = None

    # -- assembly --------------------------------------------------------------------------------

    def _build(self, include_riders: bool) -> None:
        tree = self.node_tree
        n = tree.node_count
        s = self.subdivisions
        parent = tree.node_parent
        child = np.arange(1, n)
        par = parent[1:]
        p0 = tree.node_position[par]
        p1 = tree.node_position[child]
        r1 = tree.node_radius[child]
        # A lateral's first segment starts at a node of its parent branch, whose radius is the
        # parent's: use the child's radius at both ends there.
        branch = tree.skeleton.point_branch[tree.node_point]
        same_branch = branch[par] == branch[child]
        r0 = np.where(same_branch, tree.node_radius[par], r1)

        seg_count = n - 1
        # FE nodes: tree nodes, then (s - 1) interior nodes per segment, segment-major.
        frac = np.arange(1, s) / s
        interior = p0[:, None, :] + frac[None, :, None] * (p1 - p0)[:, None, :]
        self.fe_node_position = np.concatenate([tree.node_position, interior.reshape(-1, 3)])
        self.fe_node_count = int(self.fe_node_position.shape[0])
        interior_index = n + np.arange(seg_count * (s - 1)).reshape(seg_count, s - 1)
        chain = np.concatenate([par[:, None], interior_index, child[:, None]], axis=1)  # (seg, s+1)
        element_node = np.stack([chain[:, :-1], chain[:, 1:]], axis=-1).reshape(-1, 2)
        mid = (np.arange(s) + 0.5) / s
        element_radius = (r0[:, None] + mid[None, :] * (r1 - r0)[:, None]).reshape(-1)
        self.element_node = element_node
        self.element_radius = element_radius

        axis = self.fe_node_position[element_node[:, 1]] - self.fe_node_position[element_node[:, 0]]
        length = np.linalg.norm(axis, axis=1)
        k_local, m_local = _local_matrices(length, element_radius, self.material, self.rotary_inertia)
        if self.mass_kind == "lumped":
            m_local = _hrz_lump(m_local)
        rot = _rotation(axis)
        t = np.zeros((length.size, 12, 12))
        for b in range(4):
            t[:, 3 * b : 3 * b + 3, 3 * b : 3 * b + 3] = rot
        k_global = np.einsum("eji,ejk,ekl->eil", t, k_local, t)
        m_global = np.einsum("eji,ejk,ekl->eil", t, m_local, t)

        dof = (6 * element_node[:, :, None] + np.arange(6)[None, None, :]).reshape(-1, 12)
        rows = np.broadcast_to(dof[:, :, None], k_global.shape).reshape(-1)
        cols = np.broadcast_to(dof[:, None, :], k_global.shape).reshape(-1)
        total = 6 * self.fe_node_count
        k_full = scipy.sparse.coo_matrix((k_global.reshape(-1), (rows, cols)), shape=(total, total)).tocsr()
        m_full = scipy.sparse.coo_matrix((m_global.reshape(-1), (rows, cols)), shape=(total, total)).tocsr()

        point_mass = np.zeros(self.fe_node_count)
        if include_riders:
            point_mass[:n] = (
                tree.node_rider_volume * self.material.density
                + tree.node_leaf_area * self.material.leaf_mass_per_area
            )
        lumped = np.zeros(total)
        for c in range(3):
            lumped[c::6] = point_mass
        m_full = m_full + scipy.sparse.diags(lumped)

        fixed = np.zeros(self.fe_node_count, dtype=bool)
        fixed[:n] = tree.node_fixed
        dof_fixed = np.repeat(fixed, 6)
        self.free_dof = np.flatnonzero(~dof_fixed)
        self.stiffness = k_full[self.free_dof][:, self.free_dof].tocsc()
        self.mass = m_full[self.free_dof][:, self.free_dof].tocsc()
        # Map: free DOF vector -> translations of tree nodes, as index arrays.
        full_index = -np.ones(total, dtype=np.int64)
        full_index[self.free_dof] = np.arange(self.free_dof.size)
        trans = full_index[(6 * np.arange(n)[:, None] + np.arange(3)[None, :])]  # (n, 3), -1 if fixed
        self._node_dof = trans
        self._total_mass = float(m_global[:, [0, 6], :][:, :, [0, 6]].sum() + point_mass.sum())

    @property
    def free_dof_count(self) -> int:
        return int(self.free_dof.size)

    @property
    def element_count(self) -> int:
        return int(self.element_node.shape[0])

    def node_vector(self, free_vector: np.ndarray) -> np.ndarray:
        """Translations at the tree's nodes from free-DOF vectors.

        Args:
            free_vector: shape (free_dof_count,) or (free_dof_count, k).

        Returns:
            shape (node_count, 3) or (k, node_count, 3); zero at fixed nodes.
        """
        idx = self._node_dof
        v = np.asarray(free_vector)
        if v.ndim == 1:
            out = np.where(idx >= 0, v[np.maximum(idx, 0)], 0.0)
            return out
        out = np.where(idx[None] >= 0, np.moveaxis(v[np.maximum(idx, 0)], -1, 0), 0.0)
        return out

    def load_vector(self, node_force: np.ndarray) -> np.ndarray:
        """Free-DOF load vector from forces at the tree's nodes [N], shape (node_count, 3)."""
        f = np.asarray(node_force, dtype=float)
        if f.shape != (self.node_tree.node_count, 3):
            raise ValueError(f"node_force must have shape ({self.node_tree.node_count}, 3), got {f.shape}")
        out = np.zeros(self.free_dof_count)
        idx = self._node_dof
        keep = idx >= 0
        np.add.at(out, idx[keep], f[keep])
        return out

    # -- analyses --------------------------------------------------------------------------------

    def modes(self, count: int | None = None, *, max_frequency: float | None = None) -> BeamModes:
        """The lowest natural modes.

        Args:
            count: number of modes (default: all for a dense solve, else 20).
            max_frequency: [Hz]; keep only modes at or below it (the solve grows ``count`` until it
                passes this frequency, for sparse solves).

        Returns:
            BeamModes, lowest frequency first.
        """
        ndof = self.free_dof_count
        if count is not None and (isinstance(count, bool) or int(count) != count or count < 1):
            raise ValueError(f"count must be an integer >= 1, got {count!r}")
        if max_frequency is not None and not (max_frequency > 0):
            raise ValueError(f"max_frequency must be > 0 Hz, got {max_frequency!r}")
        if ndof <= DENSE_DOF_LIMIT:
            hi = ndof - 1 if count is None else min(int(count), ndof) - 1
            w2, vec = scipy.linalg.eigh(self.stiffness.toarray(), self.mass.toarray(), subset_by_index=(0, hi))
        else:
            k = 20 if count is None else min(int(count), ndof - 2)
            while True:
                w2, vec = scipy.sparse.linalg.eigsh(self.stiffness, k=k, M=self.mass, sigma=0.0, which="LM")
                order = np.argsort(w2)
                w2, vec = w2[order], vec[:, order]
                top = math.sqrt(max(w2[-1], 0.0)) / (2 * math.pi)
                if max_frequency is None or top > max_frequency or k >= ndof - 2:
                    break
                k = min(2 * k, ndof - 2)
        omega = np.sqrt(np.maximum(w2, 0.0))
        freq = omega / (2 * math.pi)
        if max_frequency is not None:
            keep = freq <= max_frequency
            omega, freq, vec = omega[keep], freq[keep], vec[:, keep]
        # eigh / eigsh return M-orthonormal vectors already; renormalise for safety.
        norm = np.sqrt(np.einsum("ik,ik->k", vec, self.mass @ vec))
        vec = vec / norm
        return BeamModes(frequency=freq, omega=omega, shape=vec, node_shape=self.node_vector(vec))

    def natural_frequencies(self, count: int = 3) -> np.ndarray:
        """The ``count`` lowest natural frequencies [Hz], shape (count,)."""
        return self.modes(count).frequency

    def static_displacement(self, node_force: np.ndarray) -> np.ndarray:
        """Static translations [m], shape (node_count, 3), under forces [N] at the tree's nodes."""
        if self._factor is None:
            self._factor = scipy.sparse.linalg.splu(self.stiffness)
        u = self._factor.solve(self.load_vector(node_force))
        return self.node_vector(u)

    def simulate(
        self,
        load: Callable[[float, np.ndarray, np.ndarray], np.ndarray],
        *,
        duration: float,
        frame_rate: float = 24.0,
        dt: float | None = None,
        damping_ratio: float = 0.0,
        mass_damping: float = 0.0,
        max_frequency: float | None = None,
        mode_count: int | None = None,
    ) -> Motion:
        """Linear time response by modal superposition, starting at rest.

        Each mode is advanced exactly (:class:`ModalOscillators`) under the generalised load, which
        is evaluated at every step from the reconstructed node positions and velocities
        (``load(time, node_position, node_velocity) -> node_force``), held linear in time over the
        step with the *state* lagged one step (the wind's time variation is taken at the end of the
        step, the motion's feedback, e.g. aerodynamic damping, at the start). Converge it by
        halving ``dt``.

        Args:
            load: callable returning forces [N], shape (node_count, 3), at the tree's nodes.
            duration: simulated time [s].
            frame_rate: frames per second of the returned Motion [1/s].
            dt: step [s] (default: 1/40 of the lowest mode's period, at most 1/frame_rate).
            damping_ratio: modal damping ratio applied to every mode [unitless].
            mass_damping: mass-proportional damping alpha, C = alpha M [1/s] (what a node damping
                K_air = alpha m gives); adds alpha / (2 omega) to each mode's ratio.
            max_frequency: keep modes up to this frequency [Hz] (default: all of a dense solve, or
                the lowest 20 of a sparse one, see :meth:`modes`).
            mode_count: keep at most this many modes.

        Returns:
            Motion with ``frame_count = round(duration * frame_rate) + 1`` frames from t = 0.
        """
        if not (duration > 0 and math.isfinite(duration)):
            raise ValueError(f"duration must be > 0 s, got {duration!r}")
        if not (frame_rate > 0 and math.isfinite(frame_rate)):
            raise ValueError(f"frame_rate must be > 0 frames/s, got {frame_rate!r}")
        if damping_ratio < 0 or mass_damping < 0:
            raise ValueError("damping_ratio and mass_damping must be >= 0")
        modes = self.modes(mode_count, max_frequency=max_frequency)
        frame_dt = 1.0 / frame_rate
        if dt is None:
            # The oscillators are exact at any step; the step only samples the load (and lags the
            # motion's feedback into it), so resolve the lowest mode's period 40 times.
            dt = min(frame_dt, 1.0 / (40.0 * max(modes.frequency.min(), 1e-9)))
        if not (dt > 0):
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        substeps = max(1, int(math.ceil(frame_dt / dt - 1e-9)))
        h = frame_dt / substeps
        zeta = damping_ratio + mass_damping / (2.0 * np.maximum(modes.omega, 1e-12))
        osc = ModalOscillators(modes.omega, zeta)
        n = self.node_tree.node_count
        phi = modes.node_shape.reshape(modes.mode_count, 3 * n)  # (k, 3n)
        rest = self.node_tree.node_position
        frame_count = int(round(duration * frame_rate)) + 1
        frames = np.empty((frame_count, n, 3))
        frames[0] = rest
        q = np.zeros(modes.mode_count)
        qd = np.zeros(modes.mode_count)
        t = 0.0

        def generalised(force: np.ndarray) -> np.ndarray:
            return phi @ np.asarray(force, dtype=float).reshape(-1)

        for f in range(1, frame_count):
            for _ in range(substeps):
                x = rest + (q @ phi).reshape(n, 3)
                v = (qd @ phi).reshape(n, 3)
                f0 = generalised(load(t, x, v))
                f1 = generalised(load(t + h, x, v))
                q, qd = osc.step(q, qd, f0, f1, h)
                t += h
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
                return Motion(
                    node_tree=self.node_tree,
                    frame_time=np.arange(f) * frame_dt,
                    frame_position=frames[:f],
                    frame_rate=frame_rate,
                    status=SwayStatus.DIVERGED,
                    message=f"beam reference: non-finite modal state at t = {t:.4g} s; the load returned non-finite values",
                    fail_time=t,
                    fail_node=None,
                    settings={"method": "beam-fe"},
                )
            frames[f] = rest + (q @ phi).reshape(n, 3)
        return Motion(
            node_tree=self.node_tree,
            frame_time=np.arange(frame_count) * frame_dt,
            frame_position=frames,
            frame_rate=frame_rate,
            settings={
                "method": "beam-fe",
                "subdivisions": self.subdivisions,
                "mass": self.mass_kind,
                "mode_count": modes.mode_count,
                "dt": h,
            },
        )


def _hrz_lump(m: np.ndarray) -> np.ndarray:
    """HRZ diagonal lumping: keep the consistent diagonal, scaled so each direction keeps its mass."""
    out = np.zeros_like(m)
    d = np.diagonal(m, axis1=1, axis2=2).copy()  # (E, 12)
    # Translations: total element mass per direction = sum of that direction's consistent block.
    for c in range(3):
        idx = [c, 6 + c]
        total = m[:, idx][:, :, idx].sum(axis=(1, 2))
        diag_sum = d[:, idx].sum(axis=1)
        d[:, idx] *= (total / diag_sum)[:, None]
    # Rotations: torsion (3, 9) sums the same way; bending rotations take the scale of the
    # translation they bend with (rz with uy, ry with uz), as HRZ prescribes.
    idx = [3, 9]
    total = m[:, idx][:, :, idx].sum(axis=(1, 2))
    d[:, idx] *= (total / d[:, idx].sum(axis=1))[:, None]
    for rot, trans in (([5, 11], [1, 7]), ([4, 10], [2, 8])):
        scale = m[:, trans][:, :, trans].sum(axis=(1, 2)) / np.diagonal(m, axis1=1, axis2=2)[:, trans].sum(axis=1)
        d[:, rot] *= scale[:, None]
    i = np.arange(12)
    out[:, i, i] = d
    return out
