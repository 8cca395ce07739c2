"""The fused explicit step (symplectic Euler, velocity Verlet) as one compiled call over the model's arrays.

:class:`ExplicitKernel` gathers a :class:`~sway.model.SwayModel`'s constant arrays into the flat
form the loops of :mod:`sway.kernels._explicit_numba` take, and owns the work buffers (so each
integrator that builds one has its own). One call computes the model's own force -- axial springs,
the direction (bending) pairs of either reading, torsion at its energy-minimising twist (the
tree-structured twist solve runs inside the call), gravity and the balance force, cross-flow drag
and air damping -- adds the caller's extra node forces (:mod:`sway.forces`, contact) and updates
velocities and positions, with the follow-the-leader length projection of an inextensible model.
The wind is sampled by the caller (a Python object) and handed in as an (N, 3) array.

The loops do the numpy model's arithmetic in the same order where it matters, and the tests check
them against the per-node loop oracle (:mod:`sway.model_loop`) and the numpy step to 1e-12.
numba is imported on first use (``compiled_available`` says whether it can be).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ExplicitKernel", "KERNELS", "compiled_available", "explicit_kernel_for"]

_MODULE = None


def _compiled():
    """The numba module (imported, and its functions compiled or loaded from cache, on first use)."""
    global _MODULE
    if _MODULE is None:
        from sway.kernels import _explicit_numba

        _MODULE = _explicit_numba
    return _MODULE


def compiled_available() -> bool:
    """Whether numba can be imported (the kernels need it)."""
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover - numba is a base dependency
        return False
    return True


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _i64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


class ExplicitKernel:
    """The compiled explicit step of one model, with its own work buffers.

    Args:
        model: the SwayModel (its arrays are read once here; the model is never written).
    """

    def __init__(self, model) -> None:
        from sway.forces.drag import drag_parts as _drag_parts
        from sway.model import ModelReading

        self.model = model
        tree = model.node_tree
        n = int(model.node_count)
        v = int(model.virtual_position.shape[0])
        self.node_count = n
        parent = _i64(tree.node_parent).copy()
        parent[0] = 0  # never read for the root (loops start at 1); keeps the array index-safe
        fixed = np.ascontiguousarray(model.node_fixed, dtype=np.bool_)
        pair = _i64(model.pair_node)
        # direction k -> m as sign * link row: +segment m (m a child of k), -segment k (m k's parent),
        # -virtual link (m the clamp's virtual neighbour): the numpy model's +/- link table
        parent_ext = np.concatenate([_i64(tree.node_parent), np.full(v, -2, np.int64)])

        def direction(k, m):
            virtual = m >= n
            child = ~virtual & (parent_ext[np.minimum(m, n + v - 1)] == k) & (m > 0)
            index = np.where(virtual, m, np.where(child, m, k))
            sign = np.where(child, 1.0, -1.0)
            return _i64(index), _f64(sign)

        ia, sa = direction(pair[:, 1], pair[:, 0])
        ib, sb = direction(pair[:, 1], pair[:, 2])
        a0 = _f64(model.pair_rest_a)
        c0 = _f64(model.pair_rest_b)
        alpha = a0[:, 0] * c0[:, 0] + a0[:, 1] * c0[:, 1] + a0[:, 2] * c0[:, 2]
        const = model.node_mass[:, None] * model.gravity[None, :] + model.node_balance_force
        const[model.node_fixed] = 0.0
        half, iso = _drag_parts(tree, model.material)
        drag_half = np.zeros(n)
        drag_half[1:] = half
        mass = np.asarray(model.node_mass, dtype=np.float64)
        axial = getattr(model.axial, "value", model.axial)
        self.inextensible = str(axial).lower() == "inextensible"
        # model arrays, in the order the kernels take them
        self._topology = (parent, fixed, _f64(model.virtual_position).reshape(v, 3), _i64(model.virtual_node))
        self._pairs = (pair, ia, sa, ib, sb, a0, c0, _f64(alpha), _f64(model.pair_stiffness[:, 0]),
                       _f64(model.pair_stiffness[:, 1]), model.reading is ModelReading.LITERAL,
                       _f64(model.segment_stiffness), _f64(model.segment_rest_length), _f64(const))
        self._torsion = self._torsion_arrays(model, alpha)
        self._velocity = (_f64(drag_half), _f64(iso), _f64(np.where(model.node_fixed, 0.0, 0.5 * model.material.air_density)),
                          _f64(np.where(model.node_fixed, 0.0, model.node_damping)))
        self._update = (_f64(np.where(model.node_fixed, 0.0, 1.0 / np.where(mass > 0, mass, 1.0))),
                        _f64(~model.node_fixed), self.inextensible, _f64(tree.segment_length))
        # work buffers (this kernel's own)
        t = self._torsion[4].shape[0]
        self._unit = np.zeros((n + v, 3))
        self._length = np.ones(n + v)
        self._tw_g = np.zeros(int(model.pair_node.shape[0]) if model.torsion else 1)  # psi of each pair
        self._tw_work = np.zeros((3, max(t, 1)))
        self._phi = np.zeros(t + 1)
        self._speed2 = np.empty(n)
        self._coef = np.empty(n)
        self._force = np.empty((n, 3))
        self._acc = np.empty((n, 3))
        self._wind = np.empty((n, 3))
        self._no_extra = np.zeros((1, 3))
        self._f_int = (np.empty((n, 3)), np.empty((n, 3)))
        self._x1 = (np.empty((n, 3)), np.empty((n, 3)))
        self._v_half = np.empty((n, 3))
        self._v_pred = np.empty((n, 3))
        self._v_out = np.empty((n, 3))
        self._extra_buffer = np.zeros((n, 3))
        self._verlet_cache = None

    @staticmethod
    def _torsion_arrays(model, alpha):
        """The twist solve's constant part (sway.forces.torsion.twist_solve_constants), or empty arrays."""
        p = int(model.pair_node.shape[0])
        if not model.torsion:
            z = np.zeros(0)
            return (False, np.zeros(p, np.int64), np.zeros(p, np.int64), np.zeros(p), z, z, np.zeros(0, np.int64))
        from sway.forces.torsion import twist_solve_constants

        return (True, *twist_solve_constants(model, alpha))

    # -- helpers -------------------------------------------------------------------------------

    def _wind_array(self, wind_velocity) -> np.ndarray:
        w = np.asarray(wind_velocity, dtype=np.float64)
        if w.flags.c_contiguous and w.shape == (self.node_count, 3):
            return w
        np.copyto(self._wind, np.broadcast_to(w, (self.node_count, 3)))
        return self._wind

    def _extra(self, extra):
        if extra is None:
            return self._no_extra, False
        return _f64(extra), True

    def _internal_args(self):
        return (*self._topology, *self._pairs, *self._torsion)

    def _buffers(self):
        return (self._unit, self._length, self._tw_g, self._tw_work, self._phi)

    # -- the model's forces (for tests and callers that need them) -----------------------------

    def internal_force(self, position: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Elastic + gravity + balance force [N], (N, 3), as :meth:`SwayModel.internal_force`."""
        out = np.empty((self.node_count, 3)) if out is None else out
        _compiled().internal_force(_f64(position), *self._internal_args(), *self._buffers(), out)
        return out

    def total_force(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray,
                    out: np.ndarray | None = None) -> np.ndarray:
        """Internal force + drag + damping [N], (N, 3) (``internal_force + velocity_force``)."""
        k = _compiled()
        out = self.internal_force(position, out)
        k.add_velocity_force(_f64(velocity), self._wind_array(wind_velocity), self._topology[0], self._unit,
                             *self._velocity, self._speed2, self._coef, out)
        return out

    # -- steps ---------------------------------------------------------------------------------

    def symplectic_euler(self, x0, v0, wind_velocity, extra, h: float, x_out, v_out) -> None:
        """One symplectic Euler step from (x0, v0) into (x_out, v_out) (may alias the inputs).

        Args:
            x0, v0: positions [m], velocities [m/s], (N, 3) float64 C-contiguous.
            wind_velocity: air velocity at each node [m/s], (N, 3) (sampled at (t, x0)).
            extra: extra node forces at (t, x0, v0) [N], (N, 3), or None.
            h: the step [s].
        """
        e, has = self._extra(extra)
        _compiled().symplectic_euler_step(
            x0, v0, self._wind_array(wind_velocity), e, has, float(h), *self._internal_args(), *self._velocity,
            *self._update, *self._buffers(), self._speed2, self._coef, self._force, x_out, v_out)

    def verlet_first_half(self, x0, v0, f_int0, wind_velocity, extra, h: float, x1, v_half, v_pred) -> None:
        """Velocity Verlet's first half (see the integrator): x1, v_half, v_pred from (x0, v0) and
        the internal force ``f_int0`` at x0; the wind and ``extra`` at (t0, x0, v0)."""
        e, has = self._extra(extra)
        parent, fixed, vpos, vnode = self._topology
        _compiled().verlet_first_half(x0, v0, f_int0, self._wind_array(wind_velocity), e, has, float(h), parent,
                                      fixed, vpos, vnode, *self._velocity, *self._update, self._unit, self._length,
                                      self._speed2, self._coef, self._acc, x1, v_half, v_pred)

    def verlet_second_half(self, x1, v_pred, v_half, wind_velocity, extra, h: float, f_int1, v_out) -> None:
        """Velocity Verlet's second half: the internal force at x1 into ``f_int1`` and the new
        velocity into ``v_out``; the wind and ``extra`` at (t1, x1, v_pred)."""
        e, has = self._extra(extra)
        _compiled().verlet_second_half(
            x1, v_pred, v_half, self._wind_array(wind_velocity), e, has, float(h), *self._internal_args(),
            *self._velocity, *self._update[:2], *self._buffers(), self._speed2, self._coef, f_int1, self._acc, v_out)

    # -- whole steps on states (what the explicit integrators call) ----------------------------

    def _in(self, a) -> np.ndarray:
        return a if a.dtype == np.float64 and a.flags.c_contiguous else np.ascontiguousarray(a, dtype=np.float64)

    def _extra_forces(self, forces, time: float, x, v):
        """The extra node forces (:mod:`sway.forces`) summed at (time, x, v), or None without any."""
        if not forces:
            return None
        from sway.forces import total_force

        out = self._extra_buffer
        out.fill(0.0)
        return total_force(forces, time, x, v, out=out)

    @staticmethod
    def _writable(a) -> bool:
        return a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable

    def reset(self) -> None:
        """Forget the Verlet step's kept force (call when the state was changed from outside)."""
        self._verlet_cache = None

    def step_symplectic_euler(self, state_in, state_out, wind, h: float, forces=()) -> None:
        """One symplectic Euler step of ``state_in`` into ``state_out`` (may be the same state):
        the wind sampled at (t0, x0), ``forces`` at (t0, x0, v0), then the fused compiled step."""
        t0 = float(state_in.time)
        x0, v0 = self._in(state_in.position), self._in(state_in.velocity)
        w = wind.velocity(t0, x0)
        extra = self._extra_forces(forces, t0, x0, v0)
        xo, vo = state_out.position, state_out.velocity
        if self._writable(xo) and self._writable(vo):
            self.symplectic_euler(x0, v0, w, extra, h, xo, vo)
        else:
            x1, v1 = self._x1[0], self._v_half
            self.symplectic_euler(x0, v0, w, extra, h, x1, v1)
            xo[...] = x1
            vo[...] = v1
        state_out.time = t0 + h

    def step_verlet(self, state_in, state_out, wind, h: float, forces=()) -> None:
        """One velocity Verlet step (as :class:`~sway.integrate.IntegratorVerlet`): the internal
        force at the end of a step and the wind there are kept for the next step's start."""
        t0 = float(state_in.time)
        x0, v0 = self._in(state_in.position), self._in(state_in.velocity)
        c = self._verlet_cache
        if c is not None and abs(c[0] - t0) <= 1e-9 * (1.0 + abs(t0)) and c[2] is wind and np.array_equal(c[1], x0):
            f0, w0, j = c[3], c[4], c[5]
        else:
            j = 0
            f0 = self.internal_force(x0, out=self._f_int[j])
            w0 = wind.velocity(t0, x0)
        i = 1 - j  # ping-pong: the kept x1 / F(x1) of the last step stay intact while this one runs
        x1, f1 = self._x1[i], self._f_int[i]
        self.verlet_first_half(x0, v0, f0, w0, self._extra_forces(forces, t0, x0, v0), h, x1, self._v_half,
                               self._v_pred)
        t1 = t0 + h
        w1 = wind.velocity(t1, x1)
        extra1 = self._extra_forces(forces, t1, x1, self._v_pred)
        vo = state_out.velocity
        target = vo if self._writable(vo) else self._v_out
        self.verlet_second_half(x1, self._v_pred, self._v_half, w1, extra1, h, f1, target)
        if target is not vo:
            vo[...] = target
        state_out.position[...] = x1
        state_out.time = t1
        self._verlet_cache = (t1, x1, wind, f1, w1, i)


KERNELS = ("compiled", "numpy")


def explicit_kernel_for(model, kernel: str | None, owner: str) -> ExplicitKernel | None:
    """The :class:`ExplicitKernel` an explicit integrator steps with, or None for its numpy path.

    Args:
        model: the integrator's model.
        kernel: ``"compiled"`` (the fused numba step), ``"numpy"`` (the vectorised numpy path), or
            None: compiled for a :class:`~sway.model.SwayModel` when numba is importable, else numpy.
        owner: the integrator's class name, for messages.

    Raises:
        ValueError: an unknown ``kernel``, or ``"compiled"`` where it cannot run.
    """
    from sway.model import SwayModel

    if kernel is not None and kernel not in KERNELS:
        raise ValueError(f"{owner} kernel must be one of {list(KERNELS)} or None, got {kernel!r}")
    if kernel == "numpy":
        return None
    usable = isinstance(model, SwayModel) and compiled_available()
    if kernel is None:
        return ExplicitKernel(model) if usable else None
    if not usable:
        raise ValueError(f"{owner} kernel='compiled' needs a SwayModel and numba (got a "
                         f"{type(model).__name__}{'' if compiled_available() else ', numba not importable'})")
    return ExplicitKernel(model)
