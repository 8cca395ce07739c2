"""Velocity Verlet, second order, one internal-force evaluation per step."""

from __future__ import annotations

from typing import Any

import numpy as np

from sway.wind import Wind
from sway.integrators.base import Integrator
from sway.kernels.explicit import explicit_kernel_for


__all__ = ["IntegratorVerlet"]


class IntegratorVerlet(Integrator):
    """Velocity Verlet, second order, one internal-force evaluation per step.

    ``v_half = v0 + dt/2 a0``; ``x1 = x0 + dt v_half``; ``a1 = a(x1, v0 + dt a0)`` (the velocity
    forces see a first-order prediction of ``v1``, which keeps the method second order with damping
    and drag); ``v1 = v_half + dt/2 a1``. The elastic force and wind at ``x1`` are kept for the next
    step. Explicit, stable for ``dt < 2 / omega_max`` (undamped).

    Args:
        model, safety, forces: as for :class:`~sway.integrators.base.Integrator`.
        kernel: ``"compiled"`` (the fused numba step of :mod:`sway.kernels`: two calls per step, the
            wind and extra forces at x1 sampled in between), ``"numpy"`` (the vectorised numpy path;
            equal to round-off), or None (default): compiled for a SwayModel when numba is importable.
    """

    name = "verlet"

    def __init__(self, model: Any, *, safety: float = 0.8, forces: Any = None, kernel: str | None = None) -> None:
        super().__init__(model, safety=safety, forces=forces)
        self._kernel = explicit_kernel_for(model, kernel, type(self).__name__)
        #: which path steps: "compiled" or "numpy"
        self.kernel = "numpy" if self._kernel is None else "compiled"
        self._cache: tuple | None = None  # (time, position copy, wind, internal force, wind velocity)
        self._serial: int | None = None  # model.link_serial right after our last internal_force

    def reset(self, state: Any) -> None:
        self._cache = None
        self._serial = None
        if self._kernel is not None:
            self._kernel.reset()

    def to_dict(self) -> dict:
        return {**super().to_dict(), "kernel": self.kernel}

    def _start_forces(self, t: float, x0: np.ndarray, wind: Wind) -> tuple[np.ndarray, np.ndarray]:
        c = self._cache
        if c is not None and abs(c[0] - t) <= 1e-9 * (1.0 + abs(t)) and c[2] is wind and np.array_equal(c[1], x0):
            return c[3], c[4]
        f = self.model.internal_force(x0)
        self._serial = getattr(self.model, "link_serial", None)
        return f, wind.velocity(t, x0)

    def step(self, state_in: Any, state_out: Any, wind: Wind, dt: float) -> None:
        h = self._check_step(state_in, state_out, dt)
        if self._kernel is not None:
            self._kernel.step_verlet(state_in, state_out, wind, h, self.forces)
            return
        t0 = float(state_in.time)
        x0, v0 = state_in.position, state_in.velocity
        f_int0, w0 = self._start_forces(t0, x0, wind)
        reuse = self._serial is not None and getattr(self.model, "link_serial", None) == self._serial
        a0 = f_int0 + self._velocity_force(x0, v0, w0, reuse_links=reuse)
        a0 = self._add_forces(a0, t0, x0, v0) * self._inv_mass
        v_pred = (v0 + h * a0) * self._free
        v_half = (v0 + (0.5 * h) * a0) * self._free
        x1 = x0 + h * v_half
        if self.inextensible:
            self._project(x1, x0, v_half, h)
            v_pred = 2.0 * v_half - v0 * self._free  # v0 + h a0 along the constrained path
        t1 = t0 + h
        f_int1 = self.model.internal_force(x1)
        self._serial = getattr(self.model, "link_serial", None)  # the model's links are at x1 now
        w1 = wind.velocity(t1, x1)
        a1 = f_int1 + self._velocity_force(x1, v_pred, w1, reuse_links=True)
        a1 = self._add_forces(a1, t1, x1, v_pred) * self._inv_mass
        np.multiply(a1, 0.5 * h, out=a1)
        np.add(v_half, a1, out=state_out.velocity)
        state_out.velocity *= self._free
        state_out.position[...] = x1
        state_out.time = t1
        self._cache = (t1, x1, wind, f_int1, w1)
