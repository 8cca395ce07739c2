"""Exact propagation of independent damped modal oscillators (the modal integrator's time step;
also used by the FE yardstick :mod:`sway.reference.beam`)."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

__all__ = ["ModalOscillators"]


class ModalOscillators:
    """Exact propagation of independent damped oscillators under a load linear over each step.

    Each modal coordinate obeys ``q'' + 2 zeta omega q' + omega^2 q = f(t)`` with ``f`` varying
    linearly from ``f0`` to ``f1`` over the step (a first-order hold; ``f1 = f0`` gives a
    zero-order hold). The step map is the matrix exponential of the 4x4 augmented system
    ``[q, q', f, f']`` (batched over modes), so it is exact for any damping (under-, critically or
    over-damped) and any step: there is no stability limit.

    Args:
        omega: natural angular frequencies [rad/s], shape (mode_count,), >= 0.
        zeta: damping ratios [unitless], shape (mode_count,) or scalar, >= 0.
    """

    def __init__(self, omega: np.ndarray, zeta: np.ndarray | float) -> None:
        omega = np.asarray(omega, dtype=float).reshape(-1)
        zeta = np.broadcast_to(np.asarray(zeta, dtype=float), omega.shape).copy()
        if np.any(~np.isfinite(omega)) or np.any(omega < 0):
            raise ValueError("ModalOscillators: omega must be finite and >= 0")
        if np.any(~np.isfinite(zeta)) or np.any(zeta < 0):
            raise ValueError("ModalOscillators: zeta must be finite and >= 0")
        self.omega = omega
        self.zeta = zeta
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def propagator(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step map for a step ``dt`` [s].

        Returns:
            ``(a, b0, b1)``: ``a`` shape (mode_count, 2, 2) acting on ``[q, q']``; ``b0`` and ``b1``
            shape (mode_count, 2) acting on the load at the start and at the end of the step.
        """
        dt = float(dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive finite time step in seconds, got {dt!r}")
        hit = self._cache.get(dt)
        if hit is not None:
            return hit
        n = self.omega.size
        z = np.zeros((n, 4, 4))
        z[:, 0, 1] = 1.0
        z[:, 1, 0] = -self.omega**2
        z[:, 1, 1] = -2.0 * self.zeta * self.omega
        z[:, 1, 2] = 1.0
        z[:, 2, 3] = 1.0
        e = scipy.linalg.expm(z * dt) if n else np.zeros((0, 4, 4))
        a = e[:, :2, :2].copy()
        # load f(tau) = f0 + (f1 - f0) tau / dt: the augmented state starts at [f0, (f1 - f0)/dt].
        b_f = e[:, :2, 2]
        b_g = e[:, :2, 3] / dt
        out = (a, b_f - b_g, b_g)
        if len(self._cache) > 16:
            self._cache.clear()
        self._cache[dt] = out
        return out

    def step(
        self, q: np.ndarray, qdot: np.ndarray, load0: np.ndarray, load1: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``(q, q')`` by ``dt`` under a load going linearly from ``load0`` to ``load1``.

        All arrays shape (mode_count,) (or (mode_count, batch) for several at once).
        """
        a, b0, b1 = self.propagator(dt)
        if q.ndim == 2:
            a = a[:, :, :, None]
            b0 = b0[:, :, None]
            b1 = b1[:, :, None]
        q_new = a[:, 0, 0] * q + a[:, 0, 1] * qdot + b0[:, 0] * load0 + b1[:, 0] * load1
        qd_new = a[:, 1, 0] * q + a[:, 1, 1] * qdot + b0[:, 1] * load0 + b1[:, 1] * load1
        return q_new, qd_new
