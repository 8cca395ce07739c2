"""The paper's semi-implicit (symplectic) Euler step."""

from __future__ import annotations

from typing import Any

import numpy as np

from sway.wind import Wind
from sway.integrators.base import Integrator
from sway.kernels.explicit import explicit_kernel_for


__all__ = ["IntegratorSymplecticEuler"]


class IntegratorSymplecticEuler(Integrator):
    """The paper's semi-implicit (symplectic) Euler: ``v += dt a(x, v)``, then ``x += dt v``.

    First order; explicit, stable for ``dt < 2 / omega_max`` (undamped).

    Args:
        model, safety, forces: as for :class:`~sway.integrators.base.Integrator`.
        kernel: ``"compiled"`` (the fused numba step of :mod:`sway.kernels`: one call per step),
            ``"numpy"`` (the vectorised numpy path; equal to round-off), or None (default): compiled
            for a SwayModel when numba is importable.
    """

    name = "symplectic-euler"

    def __init__(self, model: Any, *, safety: float = 0.8, forces: Any = None, kernel: str | None = None) -> None:
        super().__init__(model, safety=safety, forces=forces)
        self._kernel = explicit_kernel_for(model, kernel, type(self).__name__)
        #: which path steps: "compiled" or "numpy"
        self.kernel = "numpy" if self._kernel is None else "compiled"

    def to_dict(self) -> dict:
        return {**super().to_dict(), "kernel": self.kernel}

    def step(self, state_in: Any, state_out: Any, wind: Wind, dt: float) -> None:
        h = self._check_step(state_in, state_out, dt)
        if self._kernel is not None:
            self._kernel.step_symplectic_euler(state_in, state_out, wind, h, self.forces)
            return
        x0, v0 = state_in.position, state_in.velocity
        f = self._force(float(state_in.time), x0, v0, wind)
        if self.inextensible and state_out.position is x0:
            x0 = x0.copy()  # the projection's velocity needs the start positions
        f *= self._inv_mass
        f *= h
        np.add(v0, f, out=state_out.velocity)
        state_out.velocity *= self._free
        np.multiply(state_out.velocity, h, out=f)
        np.add(x0, f, out=state_out.position)
        if self.inextensible:
            self._project(state_out.position, x0, state_out.velocity, h)
        state_out.time = float(state_in.time) + h
