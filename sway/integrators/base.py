"""The integrator family's base: :class:`Integrator` (forces, stable step, inextensible projection) and
the model's largest / first angular frequency."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from sway.forces import check_forces, total_force
from sway.wind import Wind


__all__ = ["Integrator", "max_angular_frequency"]


# -- the model's largest frequency -------------------------------------------------------------------


def _free_dofs(model: Any) -> np.ndarray:
    free = ~np.asarray(model.node_fixed, dtype=bool)
    return np.flatnonzero(np.repeat(free, 3))


def max_angular_frequency(model: Any, position: np.ndarray | None = None, *, axial: bool = True) -> float:
    """Largest natural angular frequency omega_max [rad/s] of the model linearised at ``position``.

    It is ``sqrt(lambda_max)`` of ``M^-1 K`` on the free degrees of freedom, with ``K`` the model's
    stiffness matrix (``model.stiffness_matrix(position)``, (3N, 3N), ``K = -dF/dx``) and ``M`` the
    lumped node masses. A symmetric ``K`` is scaled to ``M^-1/2 K M^-1/2`` and solved by Lanczos
    (``eigsh``); a non-symmetric one (the literal reading) by Arnoldi on ``M^-1 K``, taking the
    largest eigenvalue modulus. Small problems use a dense solve. If the iterative solve fails to
    converge, the Gershgorin bound (an upper bound, so a safe step) is returned.

    Args:
        model: a SwayModel.
        position: [m], (N, 3); linearisation point, default the rest state.
        axial: include the segments' axial springs (False: ``model.stiffness_matrix(..., axial=False)``,
            the bending-limited value of an inextensible model, whose lengths are a constraint).
    """
    kw = {} if axial else {"axial": False}
    free = _free_dofs(model)
    if free.size == 0:
        return 0.0
    if getattr(model, "torsion", False) and free.size > 600:
        return _max_angular_frequency_twist(model, position, free, kw)
    K = sp.csr_matrix(model.stiffness_matrix(**kw) if position is None else model.stiffness_matrix(position, **kw))
    mass = np.repeat(np.asarray(model.node_mass, dtype=np.float64), 3)[free]
    Kf = K[free][:, free]
    scale = sp.diags(1.0 / np.sqrt(mass))
    S = sp.csr_matrix(scale @ Kf @ scale)
    asym = abs(S - S.T).max() if S.nnz else 0.0
    big = abs(S).max() if S.nnz else 0.0
    symmetric = asym <= 1e-8 * max(big, 1e-300)
    if S.shape[0] <= 600:
        dense = S.toarray()
        if symmetric:
            lam = float(np.linalg.eigvalsh(0.5 * (dense + dense.T))[-1])
        else:
            lam = float(np.abs(np.linalg.eigvals(dense)).max())
        return math.sqrt(max(lam, 0.0))
    try:
        if symmetric:
            S = 0.5 * (S + S.T)
            lam = float(spla.eigsh(S, k=1, which="LA", tol=1e-4, maxiter=5000, return_eigenvectors=False)[0])
        else:
            lam = float(np.abs(spla.eigs(S, k=1, which="LM", tol=1e-4, maxiter=5000,
                                         return_eigenvectors=False)).max())
    except (spla.ArpackNoConvergence, spla.ArpackError):
        lam = float(abs(S).sum(axis=1).max())  # Gershgorin: lambda_max <= max absolute row sum
    return math.sqrt(max(lam, 0.0))


def _max_angular_frequency_twist(model: Any, position: np.ndarray | None, free: np.ndarray, kw: dict) -> float:
    """omega_max of a model with torsion: Lanczos on the twist-condensed ``M^-1/2 (K_xx - K_xt K_tt^-1
    K_tx) M^-1/2`` applied as an operator (the condensed matrix is dense on a branched tree)."""
    k_xx, k_xt, k_tt = model.stiffness_blocks(position, **kw)
    scale = sp.diags(1.0 / np.sqrt(np.repeat(np.asarray(model.node_mass, dtype=np.float64), 3)[free]))
    a = sp.csr_matrix(scale @ sp.csr_matrix(k_xx)[free][:, free] @ scale)
    b = sp.csr_matrix(scale @ sp.csr_matrix(k_xt)[free])
    lu = spla.splu(sp.csc_matrix(k_tt))
    op = spla.LinearOperator(a.shape, matvec=lambda v: a @ v - b @ lu.solve(b.T @ np.ravel(v)), dtype=float)
    try:
        lam = float(spla.eigsh(op, k=1, which="LA", tol=1e-4, maxiter=5000, return_eigenvectors=False)[0])
    except (spla.ArpackNoConvergence, spla.ArpackError):
        lam = float(abs(a).sum(axis=1).max())  # Gershgorin of K_xx: condensation only lowers the spectrum
    return math.sqrt(max(lam, 0.0))


def _first_angular_frequency(model: Any) -> float:
    """omega_1 [rad/s]: the model's own estimate (``first_frequency``) or shift-invert Lanczos."""
    w1 = getattr(model, "first_frequency", None)
    if w1 is not None and math.isfinite(w1) and w1 > 0:
        return float(w1)
    free = _free_dofs(model)
    K = sp.csr_matrix(model.stiffness_matrix())[free][:, free]
    M = sp.diags(np.repeat(np.asarray(model.node_mass, dtype=np.float64), 3)[free])
    try:
        lam = float(spla.eigsh(0.5 * (K + K.T), k=1, M=M, sigma=0.0, which="LM", return_eigenvectors=False)[0])
    except Exception:  # a singular or odd stiffness: no accuracy limit rather than a crash
        return 0.0
    return math.sqrt(lam) if lam > 0 else 0.0


# -- integrators -------------------------------------------------------------------------------------


def _check_model(model: Any) -> None:
    needed = ("node_count", "node_mass", "node_fixed", "internal_force", "drag_force", "stiffness_matrix")
    missing = [n for n in needed if not hasattr(model, n)]
    if missing:
        raise TypeError(f"integrator model must be a SwayModel (lacks {', '.join(missing)}), got {type(model).__name__}")


class Integrator:
    """Base of the integrator family: ``Integrator(model, *, options)``, ``step``, ``stable_step``.

    The total force on the nodes is ``model.internal_force(x) + model.damping_force(v) +
    model.drag_force(x, v, wind.velocity(t, x))``; fixed nodes never move (their inverse mass is 0
    and their velocity is held at 0).

    Inextensible models (``model.axial`` is ``"inextensible"``): every method ends each step by
    projecting the new positions onto the grown segment lengths (``model.project_lengths``, follow
    the leader) and replacing the new velocity by the one that reaches the projected positions
    (symplectic Euler: ``v1 = (P(x1) - x0) / dt``; Verlet: the half-step velocity, likewise; implicit:
    ``v1 = (P(x1) - X) / a`` of its scheme ``x1 = X + a v1``). The (softened) axial springs still act,
    but the projection removes the stretch they would allow, and :meth:`stable_step` leaves them out
    of ``omega_max`` (the step is bending-limited). The projection is first order in the constraint
    (no velocity projection, as in SHAKE); Verlet's final velocity may keep a small axial part,
    which the next step's projection removes.

    Extra node forces (:mod:`sway.forces`: a push, a rope, a contact) given as ``forces=`` (or by
    :func:`simulate`'s ``forces``) are added to the total force by every method; the implicit one
    also adds their Jacobians to its Newton matrix.

    Args:
        model: the SwayModel to advance.
        safety: factor (0, 1] applied to the explicit stability limit ``2 / omega_max`` by
            :meth:`stable_step`.
        forces: extra node forces (objects with ``force(time, position, velocity) -> (N, 3)``, see
            :mod:`sway.forces`), or None.
    """

    name: str = ""
    #: True for methods with a step limit (explicit); False for unconditionally stable ones.
    explicit: bool = True

    def __init__(self, model: Any, *, safety: float = 0.8, forces: Any = None) -> None:
        _check_model(model)
        if isinstance(safety, bool) or not isinstance(safety, (int, float)) or not (0.0 < safety <= 1.0):
            raise ValueError(f"{type(self).__name__} safety must be in (0, 1], got {safety!r}")
        self.model = model
        self.safety = float(safety)
        n = int(model.node_count)
        self._node_count = n
        fixed = np.asarray(model.node_fixed, dtype=bool)
        mass = np.asarray(model.node_mass, dtype=np.float64)
        if mass.shape != (n,) or np.any(mass[~fixed] <= 0) or not np.all(np.isfinite(mass)):
            raise ValueError("model.node_mass must be finite and > 0 on every moving node")
        # full (N, 3) arrays, not (N, 1): numpy broadcasting over a length-3 inner axis is ~5x slower
        self._free = np.repeat((~fixed).astype(np.float64)[:, None], 3, axis=1)  # 1 moving, 0 fixed
        self._inv_mass = np.repeat(np.where(fixed, 0.0, 1.0 / np.where(mass > 0, mass, 1.0))[:, None], 3, axis=1)
        self._mass3 = np.repeat(mass, 3)
        self._omega_max: float | None = None
        self._has_damping = hasattr(model, "damping_force")
        self._node_damping = np.asarray(getattr(model, "node_damping", np.zeros(n)), dtype=np.float64)
        axial = getattr(model, "axial", None)
        #: True when the model's axial mode is "inextensible": every step ends with
        #: ``model.project_lengths`` and a velocity consistent with the projected positions.
        self.inextensible = (str(getattr(axial, "value", axial)).lower() == "inextensible"
                             and callable(getattr(model, "project_lengths", None)))
        #: extra node forces (:mod:`sway.forces`), summed into every force evaluation
        self.forces: tuple = check_forces(forces, n)

    def set_forces(self, forces: Any) -> None:
        """Replace the extra node forces (:mod:`sway.forces`) this integrator adds."""
        self.forces = check_forces(forces, self._node_count)

    def _add_forces(self, out: np.ndarray, time: float, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """``out += `` the extra node forces at (time, position, velocity) (nothing without forces)."""
        if self.forces:
            total_force(self.forces, time, position, velocity, out=out)
        return out

    # -- forces ----------------------------------------------------------------------------------

    def _velocity_force(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray, *,
                        reuse_links: bool = False) -> np.ndarray:
        """Damping + drag [N], (N, 3). ``reuse_links``: the model's last force evaluation was at
        ``position`` (a SwayModel then skips recomputing the segment tangents)."""
        fused = getattr(self.model, "velocity_force", None)
        if fused is not None:
            return fused(position, velocity, wind_velocity, reuse_links=reuse_links)
        f = self.model.drag_force(position, velocity, wind_velocity)
        if self._has_damping:
            f = f + self.model.damping_force(velocity)
        else:
            f = f - self._node_damping[:, None] * velocity
        return f

    def _force(self, time: float, position: np.ndarray, velocity: np.ndarray, wind: Wind) -> np.ndarray:
        """Total force [N], (N, 3), with the wind sampled at (time, position)."""
        w = wind.velocity(time, position)
        f = self.model.internal_force(position)
        f += self._velocity_force(position, velocity, w, reuse_links=True)
        return self._add_forces(f, time, position, velocity)

    # -- interface -------------------------------------------------------------------------------

    def omega_max(self) -> float:
        """Largest natural angular frequency of the model at rest [rad/s] (cached). For an
        inextensible model the axial springs are left out: the lengths are held by the projection,
        so the step is bending-limited."""
        if self._omega_max is None:
            self._omega_max = max_angular_frequency(self.model, axial=not self.inextensible)
        return self._omega_max

    def _project(self, x_new: np.ndarray, x_base: np.ndarray, velocity: np.ndarray, scale: float) -> None:
        """Inextensible mode: project ``x_new`` onto the grown segment lengths (in place) and set
        ``velocity = (x_new - x_base) / scale`` so that the velocity moves the nodes to where the
        constraint put them (``x_base`` must not alias ``x_new``)."""
        self.model.project_lengths(x_new, out=x_new)
        np.subtract(x_new, x_base, out=velocity)
        velocity *= 1.0 / scale
        velocity *= self._free

    def stable_step(self) -> float:
        """Largest step [s] this method can take on the model: ``safety * 2 / omega_max`` for the
        explicit methods (their linear stability limit), ``inf`` for the implicit one."""
        if not self.explicit:
            return math.inf
        w = self.omega_max()
        return math.inf if w == 0.0 else self.safety * 2.0 / w

    def suggested_step(self) -> float:
        """The step [s] :func:`simulate` takes when not told one (before fitting it to the frames):
        the stable step for the explicit methods."""
        return self.stable_step()

    def reset(self, state: Any) -> None:
        """Forget any history (called by :func:`simulate` before the first step)."""

    def step(self, state_in: Any, state_out: Any, wind: Wind, dt: float) -> None:  # pragma: no cover
        """Advance ``state_in`` by ``dt`` [s] under ``wind``, writing into ``state_out`` (may be the same)."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        """The integrator's name and options, as plain data (recorded in Motion.settings)."""
        return {"name": self.name, "safety": self.safety}

    def _check_step(self, state_in: Any, state_out: Any, dt: float) -> float:
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) or not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"{type(self).__name__}.step dt must be a finite number > 0 s, got {dt!r}")
        shape = (self._node_count, 3)
        for label, s in (("state_in", state_in), ("state_out", state_out)):
            if np.shape(s.position) != shape or np.shape(s.velocity) != shape:
                raise ValueError(f"{type(self).__name__}.step {label} must hold ({shape[0]}, 3) arrays")
        return float(dt)
