"""The implicit integrators (backward Euler, trapezoid, BDF2) with a sparse Newton solve."""

from __future__ import annotations

import math
from enum import Enum
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from sway.forces import total_jacobian
from sway.wind import Wind
from sway.integrators.base import Integrator, _first_angular_frequency, _free_dofs
from sway.interfaces import ForceModel


__all__ = ["IntegratorImplicit", "ImplicitMethod"]


def _compiled_assembly_fits(model: Any) -> bool:
    """Whether the compiled assembly (:mod:`sway.kernels.assembly`) can stand in for the model's
    own stiffness: numba is there and the model is a SwayModel whose stiffness is the class's."""
    from sway.kernels.assembly import assembly_available
    from sway.model import SwayModel

    return (assembly_available() and isinstance(model, SwayModel)
            and type(model).stiffness_blocks is SwayModel.stiffness_blocks)


class ImplicitMethod(str, Enum):
    """The implicit schemes offered by :class:`IntegratorImplicit`."""

    BACKWARD_EULER = "backward-euler"
    TRAPEZOID = "trapezoid"
    BDF2 = "bdf2"


class IntegratorImplicit(Integrator):
    """An implicit integrator, stable at any step, with a sparse Newton solve.

    Every scheme is written as ``x1 = X + a v1`` and ``M (v1 - V) = a f(x1, v1) + G``:

    - ``"backward-euler"``: ``X = x0, V = v0, a = dt, G = 0`` (first order, L-stable; strong
      numerical damping of fast modes, and of slow ones at large steps);
    - ``"trapezoid"`` (Newmark average acceleration): ``X = x0 + dt/2 v0, V = v0, a = dt/2,
      G = dt/2 f(x0, v0)`` (second order, no numerical damping, A-stable for linear problems);
    - ``"bdf2"`` (the default): ``X = (4 x0 - x_-1) / 3, V = (4 v0 - v_-1) / 3, a = 2 dt / 3,
      G = 0`` (second order, L-stable: fast stiff modes such as the axial ones are damped while the
      slow sway modes keep their energy far better than with backward Euler). The first step, and
      any step whose input is not the previous output, uses backward Euler.

    Newton's method solves for ``v1``, starting from the predictor ``v1 = v0`` (``x1 = X + a v0``),
    with ``J = M + a C + a^2 K`` (``K`` the model's stiffness matrix ``-dF/dx``, ``C =
    -d(damping + drag)/dv`` as per-node 3x3 blocks: analytic in the compiled assembly, central
    differences of the model's damping and drag forces with ``compiled=False``), both evaluated
    *at the predictor*. Linearising at the predictor rather than at
    ``x0`` (Baraff and Witkin's linearly implicit step) matters: a branch swinging through an angle
    ``theta`` per step moves its nodes along tangents, which the linearisation at ``x0`` sees as a
    stretch of order ``K_dis l theta^2`` of the stiff axial springs, a large spurious force that
    damps the swing (we measured a peak tip deflection halved on the soft paper rod at 24 steps/s);
    at the predictor the first Newton update already removes almost all of it. Further iterations
    reuse the factorisation (a chord method) until the update is below ``newton_tolerance``. The
    wind acts at the end of the step (at its middle for the trapezoid), sampled once per step at
    ``x0`` (all three schemes take it so; a split step samples it again for each half).

    ``J`` is assembled by compiled code (:mod:`sway.kernels.assembly`: the stiffness, its twist
    blocks and the analytic ``C`` added straight into the data of a sparsity pattern fixed once),
    and by default (``reuse_factorization``) its factorisation is kept across steps while it still
    converges (modified Newton): a step of the same size first iterates with the last
    factorisation from its own predictor, ``v1 += J_old^-1 (-r(v1))``, until the residual is
    ``reuse_tolerance`` of the predictor's; if an iteration reduces it by less than
    ``reuse_contraction`` (the old ``J`` has gone stale), or the step size changed, the step starts
    over as above with ``J`` evaluated and factored at its predictor (and after failed tries the
    next one waits 1, 3, 7, ... up to 31 steps). The reused steps are thus
    solved more tightly than the single fresh Newton step, and the trajectories agree with the
    refactor-every-step run (``reuse_factorization=False``) well inside the truncation error.

    Args:
        model: the SwayModel.
        method: ``"bdf2"`` (default), ``"trapezoid"`` or ``"backward-euler"``.
        newton_iterations: most Newton iterations per step (>= 1; default 1: a single Newton step
            from the predictor). Its own error is second order in the step's velocity change and
            stays far below the truncation error in our tests (BDF2 and the trapezoid measure
            second order with it). Further iterations are chord steps with the same factorisation,
            and an iteration that raises the residual is discarded; beware that on the soft paper
            rod at frame-rate steps, chord iterations wandered onto a folded solution (a segment
            stretched ninefold) where the single step did not, hence the default.
        newton_tolerance: stop iterating once the velocity update is below this [m/s] (max norm).
        jacobian_update: re-evaluate the stiffness and damping Jacobians (at the step's predictor)
            and refactor every this many steps (>= 1, default every step); between updates the old
            factorisation is reused. A new step size forces a new factorisation.
        steps_per_period: accuracy, not stability: :meth:`suggested_step` (what :func:`simulate`
            uses when not given ``dt``) is the first natural period over this (> 0). At 20 steps
            per period BDF2's numerical damping ratio of that mode is about 0.6 % (backward Euler's
            about 15 %), small against the physical 5 %.
        safety: unused by this method (kept for the common constructor shape).
        max_step_splits: a step whose Newton update does not reduce the residual of its predictor
            by ``accept_ratio`` is redone as two half steps, recursively, at most this many times
            (>= 0; 8: down to 1/256 of the step). This is what carries the physical (stiff) axial
            springs through an abrupt gust at frame-rate steps: a twig that would swing far in
            one step makes the linearisation see a spurious stretch (measured: broadleaf in a
            25 m/s gust at 1/24 s, one Newton step stretched a segment 228 %).
        accept_ratio: in (0, 1], default 0.5 (see ``max_step_splits``).
        max_step_rotation: [rad] a step in which any segment turns by more than this is split
            likewise (default 0.1; None: no limit). A swing too large for one linearised step is
            where the scheme leaves its accuracy, and with physical (stiff) axial springs it shows
            up as a stretch: on poplar in a 25 m/s gust at 1/24 s steps twigs whip at up to
            27 m/s (a 2.6 ms-step reference agrees, with 0.007 % stretch), and without this limit
            the run stretched segments by 7.5 %; with it 0.42 % (160 split steps in 4 s, broadleaf
            171, conifer 141; the default turbulent wind splits 0-1 steps on these presets).
        max_step_stretch: a step in which any segment's stretch ``|l - l0| / l0`` grows by more
            than this is split likewise (default None: no limit; measured to split far more
            often than the rotation limit for the same effect).
        forces: extra node forces (:mod:`sway.forces`): ``force(t1, x1, v1)`` joins the Newton
            residual (the trapezoid also takes ``force(t0, x0, v0)``), and a force's
            ``jacobian(t, x, v) -> (dF/dx, dF/dv)`` at the Newton predictor joins the Newton matrix
            as ``-a^2 dF/dx - a dF/dv`` (refreshed with the stiffness, see ``jacobian_update``).
        reuse_factorization: keep the factorisation across steps while the iterations with it
            converge (default True; see above). False: evaluate and factor ``J`` at every step's
            predictor (the method as it was; ``jacobian_update`` > 1 also turns the adaptive reuse off).
        reuse_tolerance: a reused factorisation's iterations stop once the residual is this share
            of the predictor's (in (0, 1), default 1e-3), or below the acceptance floor.
        reuse_contraction: an iteration with a reused factorisation must reduce the residual at
            least by this factor (in (0, 1), default 0.3), else ``J`` is renewed.
        reuse_iterations: most iterations with a reused factorisation per step (>= 1, default 6).
        compiled: assemble ``J`` with the compiled kernels (default None: when numba is there and
            the model is a :class:`~sway.model.SwayModel`); False: the numpy assembly (the
            model's ``stiffness_blocks`` and central differences of its drag).
    """

    name = "implicit"
    explicit = False

    def __init__(self, model: ForceModel, *, method: str | ImplicitMethod = ImplicitMethod.BDF2, newton_iterations: int = 1,
                 newton_tolerance: float = 1e-9, jacobian_update: int = 1, steps_per_period: float = 20.0,
                 safety: float = 0.8, forces: Any = None, max_step_splits: int = 8,
                 accept_ratio: float = 0.5, max_step_rotation: float | None = 0.1,
                 max_step_stretch: float | None = None, reuse_factorization: bool = True,
                 reuse_tolerance: float = 1e-3, reuse_contraction: float = 0.3, reuse_iterations: int = 6,
                 compiled: bool | None = None) -> None:
        super().__init__(model, safety=safety, forces=forces)
        if isinstance(steps_per_period, bool) or not isinstance(steps_per_period, (int, float)) or not (
                steps_per_period > 0 and math.isfinite(steps_per_period)):
            raise ValueError(f"IntegratorImplicit steps_per_period must be a finite number > 0, got {steps_per_period!r}")
        self.steps_per_period = float(steps_per_period)
        try:
            method = ImplicitMethod(method)
        except ValueError:
            valid = ", ".join(m.value for m in ImplicitMethod)
            raise ValueError(f"IntegratorImplicit method must be one of {valid}, got {method!r}") from None
        for label, value in (("newton_iterations", newton_iterations), ("jacobian_update", jacobian_update)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"IntegratorImplicit {label} must be an integer >= 1, got {value!r}")
        if not (isinstance(newton_tolerance, (int, float)) and newton_tolerance >= 0):
            raise ValueError(f"IntegratorImplicit newton_tolerance must be >= 0, got {newton_tolerance!r}")
        self.method = method
        self.newton_iterations = int(newton_iterations)
        self.newton_tolerance = float(newton_tolerance)
        self.jacobian_update = int(jacobian_update)
        n = self._node_count
        free_dofs = _free_dofs(model)
        # leaves-first order of the free dofs: reverse node order, xyz kept together
        order = free_dofs[np.argsort(-(free_dofs // 3) * 3 + free_dofs % 3, kind="stable")]
        self._dof_order = order  # position in the system -> global dof
        self._dof_slot = np.full(3 * n, -1, dtype=np.int64)  # global dof -> position in the system
        self._dof_slot[order] = np.arange(order.size)
        self._steps_since_update = 0
        self._K: sp.csr_matrix | None = None
        self._C_blocks: np.ndarray | None = None
        self._force_jacobian: tuple = (None, None)  # extra forces' (dF/dx, dF/dv) at the last update
        self._lu: dict[float, Any] = {}
        self._history: tuple | None = None  # (time, dt, x_prev, v_prev, x_out copy)
        self.factorizations = 0  # how many times the matrix was factored (for benchmarks)
        self.last_newton_iterations = 0
        mass = np.asarray(model.node_mass, dtype=np.float64)
        self._inv_sqrt_mass = np.where(mass > 0, 1.0 / np.sqrt(np.where(mass > 0, mass, 1.0)), 0.0)[:, None]
        self.unconverged_steps = 0  # steps that used all newton_iterations without meeting the tolerance
        if isinstance(max_step_splits, bool) or not isinstance(max_step_splits, (int, np.integer)) or max_step_splits < 0:
            raise ValueError(f"IntegratorImplicit max_step_splits must be an integer >= 0, got {max_step_splits!r}")
        if isinstance(accept_ratio, bool) or not isinstance(accept_ratio, (int, float)) or not (0.0 < accept_ratio <= 1.0):
            raise ValueError(f"IntegratorImplicit accept_ratio must be in (0, 1], got {accept_ratio!r}")
        self.max_step_splits = int(max_step_splits)
        self.accept_ratio = float(accept_ratio)
        #: how many steps were split in two because Newton's update was not accepted
        self.split_steps = 0
        self._retry = False
        if max_step_rotation is not None and (isinstance(max_step_rotation, bool) or not isinstance(
                max_step_rotation, (int, float)) or not (0.0 < max_step_rotation <= math.pi)):
            raise ValueError(f"IntegratorImplicit max_step_rotation must be None or an angle in (0, pi] rad, "
                             f"got {max_step_rotation!r}")
        self.max_step_rotation = None if max_step_rotation is None else float(max_step_rotation)
        # squared chord |u1 - u0|^2 = (2 sin(theta / 2))^2 of the largest rotation accepted
        self._chord_limit = None if max_step_rotation is None else (2.0 * math.sin(0.5 * max_step_rotation)) ** 2
        tree = model.node_tree
        parent = np.asarray(tree.node_parent, dtype=np.int64)
        self._seg_parent = np.ascontiguousarray(parent[1:]) if parent.size > 1 else np.zeros(0, dtype=np.int64)
        if max_step_stretch is not None and (isinstance(max_step_stretch, bool) or not isinstance(
                max_step_stretch, (int, float)) or not (max_step_stretch > 0 and math.isfinite(max_step_stretch))):
            raise ValueError(f"IntegratorImplicit max_step_stretch must be None or a number > 0, got {max_step_stretch!r}")
        self.max_step_stretch = None if max_step_stretch is None else float(max_step_stretch)
        self._seg_length = (np.ascontiguousarray(np.asarray(tree.segment_length, dtype=np.float64)[1:])
                            if self._seg_parent.size else np.zeros(0))
        # the residual's scale for the acceptance floor: a gravity impulse per unit a, mass-weighted
        self._residual_scale = 9.81 * math.sqrt(float(np.sum(mass[~np.asarray(model.node_fixed, dtype=bool)])) or 1.0)
        if not isinstance(reuse_factorization, (bool, np.bool_)):
            raise TypeError(f"IntegratorImplicit reuse_factorization must be a bool, got {reuse_factorization!r}")
        for label, value in (("reuse_tolerance", reuse_tolerance), ("reuse_contraction", reuse_contraction)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0.0 < value < 1.0):
                raise ValueError(f"IntegratorImplicit {label} must be in (0, 1), got {value!r}")
        if isinstance(reuse_iterations, bool) or not isinstance(reuse_iterations, (int, np.integer)) or reuse_iterations < 1:
            raise ValueError(f"IntegratorImplicit reuse_iterations must be an integer >= 1, got {reuse_iterations!r}")
        if compiled is not None and not isinstance(compiled, (bool, np.bool_)):
            raise TypeError(f"IntegratorImplicit compiled must be None or a bool, got {compiled!r}")
        self.reuse_factorization = bool(reuse_factorization)
        self.reuse_tolerance = float(reuse_tolerance)
        self.reuse_contraction = float(reuse_contraction)
        self.reuse_iterations = int(reuse_iterations)
        self.compiled = _compiled_assembly_fits(model) if compiled is None else bool(compiled)
        if self.compiled and not _compiled_assembly_fits(model):
            raise ValueError("IntegratorImplicit compiled=True needs numba and a SwayModel")
        self._assembly = None  # the compiled JacobianAssembly in this integrator's system ordering (built lazily)
        self._k_data: np.ndarray | None = None
        self._c_data: np.ndarray | None = None
        #: steps solved with a reused factorisation, and the iterations they took (for benchmarks)
        self.reused_steps = 0
        self.reuse_iteration_count = 0
        self._reuse_backoff = 0  # steps to skip after the next failed reuse (doubles while they fail)
        self._reuse_wait = 0  # steps left before the next try

    def suggested_step(self) -> float:
        """The first natural period over ``steps_per_period`` [s] (an accuracy limit; any step is stable)."""
        w1 = _first_angular_frequency(self.model)
        return math.inf if w1 <= 0 else 2.0 * math.pi / w1 / self.steps_per_period

    def reset(self, state: Any) -> None:
        self._history = None
        self._retry = False
        self._K = None
        self._k_data = None
        self._lu = {}
        self._steps_since_update = 0
        self._reuse_backoff = 0
        self._reuse_wait = 0

    def to_dict(self) -> dict:
        return {"name": self.name, "method": self.method.value, "newton_iterations": self.newton_iterations,
                "newton_tolerance": self.newton_tolerance, "jacobian_update": self.jacobian_update,
                "steps_per_period": self.steps_per_period, "max_step_splits": self.max_step_splits,
                "accept_ratio": self.accept_ratio, "max_step_rotation": self.max_step_rotation,
                "max_step_stretch": self.max_step_stretch, "reuse_factorization": self.reuse_factorization,
                "reuse_tolerance": self.reuse_tolerance, "reuse_contraction": self.reuse_contraction,
                "reuse_iterations": self.reuse_iterations}

    # -- Jacobians -------------------------------------------------------------------------------

    def _velocity_jacobian(self, x: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """C = -d(damping + drag)/dv as per-node 3x3 blocks [N s/m], (N, 3, 3), by central differences."""
        n = self._node_count
        blocks = np.empty((n, 3, 3))
        scale = 1e-6 * (1.0 + np.abs(np.asarray(w) - v).max())
        for c in range(3):
            vp = v.copy()
            vp[:, c] += scale
            vm = v.copy()
            vm[:, c] -= scale
            blocks[:, :, c] = -(self._velocity_force(x, vp, w) - self._velocity_force(x, vm, w)) / (2.0 * scale)
        return blocks

    def _update_jacobian(self, x: np.ndarray, v: np.ndarray, w: np.ndarray, t: float | None = None) -> None:
        self._force_jacobian = (total_jacobian(self.forces, float(t), x, v) if self.forces and t is not None
                                else (None, None))
        if self.compiled:
            asm = self._system_assembly()
            self._k_data = asm.stiffness_data(x, out=self._k_data)
            self._c_data = asm.velocity_data(x, v, w, out=self._c_data)
            self._K = True  # the Jacobians are in _k_data / _c_data
            self._lu = {}
            self._steps_since_update = 0
            return
        self._twist = None
        if self.model.torsion:
            # the twist stays a zero-mass unknown of the Newton system (the condensed K is dense)
            K, k_xt, k_tt = self.model.stiffness_blocks(x, work=self._work)
            self._twist = (sp.csr_matrix(k_xt)[self._dof_order], sp.csc_matrix(k_tt))
        else:
            K = self.model.stiffness_matrix(x, work=self._work)
        K = K if getattr(K, "format", None) == "csr" else sp.csr_matrix(K)
        if not K.has_sorted_indices:
            K = K.sorted_indices()
        self._K = K
        self._C_blocks = self._velocity_jacobian(x, v, w)
        self._lu = {}
        self._steps_since_update = 0

    def _pattern(self, K: sp.csr_matrix) -> tuple:
        """Map of K's, C's and M's entries into the CSC data of ``A = M + a C + a^2 K`` on the free
        dofs (leaves first), built once per sparsity pattern of K (the model's is constant)."""
        cached = getattr(self, "_pattern_cache", None)
        if (cached is not None and cached[0].shape == K.indptr.shape and np.array_equal(cached[0], K.indptr)
                and np.array_equal(cached[1], K.indices)):
            return cached
        n = self._node_count
        k_rows = np.repeat(np.arange(K.shape[0]), np.diff(K.indptr))
        node = np.arange(n)
        br = (3 * node[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2).reshape(-1)
        bc = (3 * node[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1).reshape(-1)
        rows = np.concatenate([k_rows, br, np.arange(3 * n)])
        cols = np.concatenate([K.indices, bc, np.arange(3 * n)])
        r = self._dof_slot[rows]
        c = self._dof_slot[cols]
        keep = np.flatnonzero((r >= 0) & (c >= 0))
        size = self._dof_order.size
        key = c[keep].astype(np.int64) * size + r[keep]  # column-major: sorted keys are CSC order
        uniq, inverse = np.unique(key, return_inverse=True)
        indices = (uniq % size).astype(np.int32)
        indptr = np.searchsorted(uniq // size, np.arange(size + 1)).astype(np.int32)
        cached = (K.indptr.copy(), K.indices.copy(), keep, inverse.reshape(-1), indices, indptr, uniq.size)
        self._pattern_cache = cached
        return cached

    def _factor(self, a: float) -> Any:
        lu = self._lu.get(a)
        if lu is not None:
            return lu
        if self.compiled:
            return self._factor_compiled(a)
        K = self._K
        _, _, keep, inverse, indices, indptr, nnz = self._pattern(K)
        values = np.concatenate([(a * a) * K.data, a * self._C_blocks.reshape(-1), self._mass3])[keep]
        data = np.bincount(inverse, weights=values, minlength=nnz)
        size = self._dof_order.size
        A = sp.csc_matrix((data, indices, indptr), shape=(size, size))
        jx, jv = self._force_jacobian
        if jx is not None or jv is not None:
            # the extra forces' Jacobians: A -= a^2 dF/dx + a dF/dv on the free dofs (system order)
            extra = sp.csr_matrix((3 * self._node_count, 3 * self._node_count))
            if jx is not None:
                extra = extra + (a * a) * jx
            if jv is not None:
                extra = extra + a * jv
            order = self._dof_order
            A = (A - sp.csr_matrix(extra)[order][:, order]).tocsc()
        if getattr(self, "_twist", None) is not None:
            A = self._bordered(A, a)
        lu = spla.splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.1, options={"SymmetricMode": True})
        self._lu[a] = lu
        self.factorizations += 1
        return lu

    def _bordered(self, A: sp.csc_matrix, a: float) -> sp.csc_matrix:
        """``[[A, a^2 K_xt], [a^2 K_tx, a^2 K_tt]]`` (the twist as zero-mass unknowns: its
        solution with a zero twist right-hand side is the condensed step), with each twist unknown
        ordered right after its node's dofs, leaves first (no fill-in beyond the tree's pattern)."""
        k_xt, k_tt = self._twist
        size = A.shape[0]
        t = k_tt.shape[0]
        if getattr(self, "_twist_perm", None) is None or self._twist_perm.size != size + t:
            node = self._dof_order // 3
            first = {}
            for i, nd in enumerate(node.tolist()):
                first.setdefault(nd, i)
            rank_x = np.array([first[nd] for nd in node.tolist()], dtype=np.int64)
            tnode = np.asarray(self.model.twist_node, dtype=np.int64)
            rank_t = np.array([first.get(int(nd), -1) for nd in tnode], dtype=np.int64)
            key_major = np.concatenate([rank_x, rank_t])
            key_minor = np.concatenate([self._dof_order % 3, np.full(t, 3)])
            self._twist_perm = np.lexsort((key_minor, key_major))
        a2 = a * a
        perm = self._twist_perm
        key = (A.nnz, k_xt.nnz, k_tt.nnz, hash(A.indices.tobytes()), hash(A.indptr.tobytes()))
        cached = getattr(self, "_twist_map", None)
        if cached is None or cached[0] != key:
            # where every source entry lands in the permuted bordered matrix (its pattern is fixed):
            # assemble once with the entries' labels as values, then gather by label on each call
            k_xt_c = k_xt.tocsc()
            lab = np.arange(1, A.nnz + 2 * k_xt.nnz + k_tt.nnz + 1, dtype=float)
            n1, n2 = A.nnz, A.nnz + k_xt.nnz
            la = sp.csc_matrix((lab[:n1], A.indices, A.indptr), shape=A.shape)
            lx = sp.csc_matrix((lab[n1:n2], k_xt_c.indices, k_xt_c.indptr), shape=k_xt.shape)
            lxt = sp.csc_matrix((lab[n2:n2 + k_xt.nnz], k_xt_c.indices, k_xt_c.indptr), shape=k_xt.shape).T
            lt = sp.csc_matrix((lab[n2 + k_xt.nnz:], k_tt.indices, k_tt.indptr), shape=k_tt.shape)
            big = sp.bmat([[la, lx], [lxt, lt]], format="csc")[perm][:, perm].tocsc()
            big.sort_indices()
            self._twist_map = cached = (key, big.indices.copy(), big.indptr.copy(),
                                        big.data.astype(np.int64) - 1, big.shape)
        _, indices, indptr, source, shape = cached
        k_xt_data = k_xt.tocsc().data
        values = np.concatenate([A.data, a2 * k_xt_data, a2 * k_xt_data, a2 * k_tt.data])
        return sp.csc_matrix((values[source], indices, indptr), shape=shape)

    def _system_assembly(self) -> Any:
        """The compiled assembly in this integrator's ordering: the free dofs leaves first, each twist
        unknown (torsion) right after its node's dofs (no fill-in in the LU), built once."""
        if self._assembly is not None:
            return self._assembly
        from sway.kernels.assembly import JacobianAssembly

        size = self._dof_order.size
        dof_index = self._dof_slot.copy()
        twist_index = None
        total = size
        if getattr(self.model, "torsion", False):
            node = self._dof_order // 3
            first: dict = {}
            for i, nd in enumerate(node.tolist()):
                first.setdefault(nd, i)
            rank_x = np.array([first[nd] for nd in node.tolist()], dtype=np.int64)
            tnode = np.asarray(self.model.twist_node, dtype=np.int64)
            rank_t = np.array([first.get(int(nd), -1) for nd in tnode], dtype=np.int64)
            perm = np.lexsort((np.concatenate([self._dof_order % 3, np.full(tnode.size, 3)]),
                               np.concatenate([rank_x, rank_t])))
            inverse = np.empty_like(perm)
            inverse[perm] = np.arange(perm.size)
            free = dof_index >= 0
            dof_index[free] = inverse[dof_index[free]]
            twist_index = inverse[size + np.arange(tnode.size)]
            total = size + tnode.size
        self._assembly = JacobianAssembly(self.model, dof_index=dof_index, twist_index=twist_index, size=total)
        self._sys_dof = np.flatnonzero(dof_index >= 0)  # the free global dofs
        self._sys_index = dof_index[self._sys_dof]  # and their place in the system
        return self._assembly

    def _factor_compiled(self, a: float) -> Any:
        """Factor ``M + a C + a^2 K`` (with the twist blocks) from the compiled assembly's data."""
        asm = self._system_assembly()
        A = asm.matrix(asm.newton_data(a, self._k_data, self._c_data))
        jx, jv = self._force_jacobian
        if jx is not None or jv is not None:
            # the extra forces' Jacobians: A -= a^2 dF/dx + a dF/dv on the free dofs (system order)
            extra = sp.csr_matrix((3 * self._node_count, 3 * self._node_count))
            if jx is not None:
                extra = extra + (a * a) * jx
            if jv is not None:
                extra = extra + a * jv
            coo = sp.coo_matrix(extra)
            index = np.full(3 * self._node_count, -1, dtype=np.int64)
            index[self._sys_dof] = self._sys_index
            r, c = index[coo.row], index[coo.col]
            keep = (r >= 0) & (c >= 0)
            A = (A - sp.csc_matrix((coo.data[keep], (r[keep], c[keep])), shape=A.shape)).tocsc()
        lu = spla.splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.1, options={"SymmetricMode": True})
        self._lu[a] = lu
        self.factorizations += 1
        return lu

    def _solve(self, lu: Any, rhs: np.ndarray) -> np.ndarray:
        """Solve for the free dofs; rhs and result are (N, 3), zero on fixed nodes."""
        if self.compiled:
            b = np.zeros(self._assembly.size)
            b[self._sys_index] = rhs.reshape(-1)[self._sys_dof]
            sol = lu.solve(b)
            out = np.zeros(3 * self._node_count)
            out[self._sys_dof] = sol[self._sys_index]
            return out.reshape(-1, 3)
        b = rhs.reshape(-1)[self._dof_order]
        out = np.zeros(3 * self._node_count)
        if getattr(self, "_twist", None) is not None:
            perm = self._twist_perm
            full = np.zeros(perm.size)
            full[:b.size] = b
            sol = np.empty(perm.size)
            sol[perm] = lu.solve(full[perm])
            b_sol = sol[:b.size]
        else:
            b_sol = lu.solve(b)
        out[self._dof_order] = b_sol
        return out.reshape(-1, 3)

    # -- the step --------------------------------------------------------------------------------

    def step(self, state_in: Any, state_out: Any, wind: Wind, dt: float) -> None:
        h = self._check_step(state_in, state_out, dt)
        t0 = float(state_in.time)
        x0 = np.array(state_in.position, dtype=np.float64)
        v0 = np.array(state_in.velocity, dtype=np.float64) * self._free
        x1, v1 = self._advance(t0, x0, v0, h, wind, 0)
        state_out.position[...] = x1
        state_out.velocity[...] = v1
        state_out.time = t0 + h

    def _advance(self, t0: float, x0: np.ndarray, v0: np.ndarray, h: float, wind: Wind, depth: int
                 ) -> tuple[np.ndarray, np.ndarray]:
        """One step of ``h``, or two halves (recursively) where Newton's step is not accepted."""
        x1, v1, accepted = self._attempt(t0, x0, v0, h, wind, final=depth >= self.max_step_splits)
        if accepted:
            return x1, v1
        self.split_steps += 1
        xm, vm = self._advance(t0, x0, v0, 0.5 * h, wind, depth + 1)
        return self._advance(t0 + 0.5 * h, xm, vm, 0.5 * h, wind, depth + 1)

    def _rotation_ok(self, x0: np.ndarray, x1: np.ndarray) -> bool:
        """Whether no segment turns by more than ``max_step_rotation`` nor stretches by more than
        ``max_step_stretch`` (of its grown length) from ``x0`` to ``x1``."""
        if (self._chord_limit is None and self.max_step_stretch is None) or self._seg_parent.size == 0:
            return True
        d0 = x0[1:] - x0.take(self._seg_parent, axis=0)
        d1 = x1[1:] - x1.take(self._seg_parent, axis=0)
        l0 = np.sqrt(np.einsum("ij,ij->i", d0, d0))
        l1 = np.sqrt(np.einsum("ij,ij->i", d1, d1))
        if self.max_step_stretch is not None:
            grown = self._seg_length
            if not np.max((np.abs(l1 - grown) - np.abs(l0 - grown)) / grown) <= self.max_step_stretch:
                return False  # also for NaN
        if self._chord_limit is None:
            return True
        d0 /= l0[:, None]
        d1 /= l1[:, None]
        d1 -= d0
        chord2 = float(np.einsum("ij,ij->i", d1, d1).max())
        return chord2 <= self._chord_limit  # also False for NaN

    def _attempt(self, t0: float, x0: np.ndarray, v0: np.ndarray, h: float, wind: Wind, *, final: bool
                 ) -> tuple[np.ndarray, np.ndarray, bool]:
        """Try one step; returns (x1, v1, accepted). A step is not accepted (and leaves no history)
        when Newton's update did not at least halve the residual of the predictor (the
        linearisation was outside its range: e.g. a twig swinging far in one step, which the stiff
        axial springs see as a stretch), unless ``final``."""
        method = self.method
        hist = self._history
        use_bdf2 = (method is ImplicitMethod.BDF2 and hist is not None and abs(hist[0] - t0) <= 1e-9 * (1.0 + abs(t0))
                    and abs(hist[1] - h) <= 1e-12 * h and np.array_equal(hist[4], x0))
        w = None
        if method is ImplicitMethod.TRAPEZOID:
            a = 0.5 * h
            X = x0 + a * v0
            V = v0
            w = wind.velocity(t0 + 0.5 * h, x0)  # midpoint forcing for both ends (second order)
            G = a * self._add_forces(self.model.internal_force(x0, work=self._work) + self._velocity_force(x0, v0, w),
                                     t0, x0, v0)
        elif use_bdf2:
            a = 2.0 * h / 3.0
            X = (4.0 * x0 - hist[2]) / 3.0
            V = (4.0 * v0 - hist[3]) / 3.0
            G = None
        else:  # backward Euler (also BDF2's start-up step)
            a = h
            X = x0
            V = v0
            G = None
        if w is None:
            w = wind.velocity(t0 + h, x0)
        mass = self._mass3.reshape(-1, 3)

        def residual(v: np.ndarray) -> tuple[np.ndarray, float]:
            x = X + a * v
            f = self.model.internal_force(x, work=self._work) + self._velocity_force(x, v, w)
            r = mass * (v - V) - a * self._add_forces(f, t0 + h, x, v)
            if G is not None:
                r -= G
            r *= self._free
            return r, float(np.linalg.norm(r * self._inv_sqrt_mass))

        # Newton on v1 from the predictor v1 = v0, i.e. x1 = X + a v0: linearising there (not at x0)
        # keeps the stiff axial springs of a swinging branch from seeing a spurious stretch.
        v1 = v0.copy()
        floor = 1e-9 * a * self._residual_scale
        first = None
        if (self.reuse_factorization and self.jacobian_update == 1 and not self._retry and self._K is not None
                and a in self._lu):
            if self._reuse_wait > 0:
                self._reuse_wait -= 1
            else:
                # modified Newton: iterate with the last factorisation while it converges fast enough
                first = residual(v1)
                reused = self._reuse(first, residual, v1, a, floor)
                if reused is not None and self._rotation_ok(x0, X + a * reused):
                    self.reused_steps += 1
                    self._reuse_backoff = 0
                    return self._finish(t0, h, x0, v0, X, a, reused, method)
                # a failed try costs an iteration: after failures wait 1, 3, 7, ... 31 steps before the next
                self._reuse_backoff = min(2 * self._reuse_backoff + 1, 31)
                self._reuse_wait = self._reuse_backoff
        refresh = self._K is None or self._steps_since_update >= self.jacobian_update or self._retry
        if first is not None:
            refresh = True  # the old factorisation went stale: renew it at the predictor
        converged = False
        best = None  # (residual norm, v1) of the best iterate: extra iterations never make it worse
        it = 0
        norm0 = norm = math.inf
        for it in range(self.newton_iterations + 1):
            x1 = X + a * v1
            if it == 0 and first is not None:
                res, norm = first
            else:
                res, norm = residual(v1)
            if it == 0:
                norm0 = norm
            if it >= 2 and not norm < best[0]:
                v1 = best[1]  # the update made things worse (or NaN): keep the best iterate
                norm = best[0]
                break
            if it == self.newton_iterations or converged:
                break
            if it >= 1:
                best = (norm, v1.copy())
            if refresh:
                self._update_jacobian(x1, v1, w, t0 + h)
                refresh = False  # later iterations reuse the factorisation (a chord step)
            delta = self._solve(self._factor(a), -res)
            v1 = v1 + delta
            converged = bool(np.abs(delta).max() <= self.newton_tolerance)
        self.last_newton_iterations = it
        accepted = final or ((norm <= self.accept_ratio * norm0 or norm <= floor)
                             and self._rotation_ok(x0, X + a * v1))
        if not accepted:
            self._retry = True  # the halves relinearise at their own predictors
            return x0, v0, False
        if not converged and self.newton_iterations > 1:
            self.unconverged_steps += 1
        return self._finish(t0, h, x0, v0, X, a, v1, method)

    def _reuse(self, first: tuple, residual: Any, v1: np.ndarray, a: float, floor: float) -> np.ndarray | None:
        """Iterate ``v1 += J_old^-1 (-r(v1))`` from the predictor with the kept factorisation; the
        converged ``v1``, or None when an iteration reduced the residual by less than
        ``reuse_contraction`` (or not at all, or to NaN) or ``reuse_iterations`` did not suffice."""
        lu = self._lu[a]
        res, norm = first
        target = max(self.reuse_tolerance * norm, floor)
        if norm <= floor:
            return v1
        for _ in range(self.reuse_iterations):
            v_new = v1 + self._solve(lu, -res)
            self.reuse_iteration_count += 1
            res_new, norm_new = residual(v_new)
            if not norm_new <= self.reuse_contraction * norm:  # also NaN
                return None
            v1, res, norm = v_new, res_new, norm_new
            if norm <= target:
                self.last_newton_iterations = 1
                return v1
        return None

    def _finish(self, t0: float, h: float, x0: np.ndarray, v0: np.ndarray, X: np.ndarray, a: float,
                v1: np.ndarray, method: ImplicitMethod) -> tuple[np.ndarray, np.ndarray, bool]:
        """An accepted step: the new positions (projected when inextensible), the BDF2 history."""
        self._retry = False
        x1 = X + a * v1
        if self.inextensible:
            self._project(x1, X, v1, a)  # keeps x1 = X + a v1 of the scheme
        self._steps_since_update += 1
        if method is ImplicitMethod.BDF2:
            self._history = (t0 + h, h, x0, v0, x1.copy())
        return x1, v1, True

# -- registry ----------------------------------------------------------------------------------------

#: name -> integrator class; the one place text names of integrators are resolved.
