"""Static equilibrium of a node model under a load: Newton's method with a line search.

:func:`static_equilibrium` solves ``internal_force(x) + load(x) = 0`` for the positions ``x`` of
the free nodes (gravity and the sag-free balance are part of ``internal_force``, so ``load=None``
gives the rest shape back). Each Newton step solves ``(K - dL/dx) dx = F`` with the model's exact
tangent stiffness ``K`` (:meth:`sway.model.SwayModel.stiffness_matrix`) and the load's Jacobian if
it has one, then a backtracking line search halves the step until the residual norm falls
(Armijo condition on ``|F|^2 / 2``). Where the line search cannot make progress from the current
load, the load is applied in increments (continuation: the fraction goes up again after every
converged increment), which carries large deflections (an elastica) that a single Newton solve
from the unloaded shape would not reach.

Like the time integrators it reports rather than raises: the result has a ``status`` (``ok`` or
``not-converged``) and a ``message`` saying how far it got and what to try; ``raise_for_status``
raises :class:`StaticDivergedError` for a failed solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from sway.forces import check_forces, total_force, total_jacobian
from sway.interfaces import ForceModel

__all__ = ["StaticStatus", "StaticResult", "StaticDivergedError", "static_equilibrium"]


class StaticStatus(str, Enum):
    """Outcome of a static solve."""

    OK = "ok"
    NOT_CONVERGED = "not-converged"


class StaticDivergedError(RuntimeError):
    """Raised by :meth:`StaticResult.raise_for_status` for a solve that did not converge."""


@dataclass(frozen=True, eq=False)
class StaticResult:
    """The equilibrium found (or the best state reached).

    Attributes:
        status: :class:`StaticStatus`.
        message: what happened (empty when ok).
        position: [m], (N, 3); the equilibrium (or the last state reached).
        iterations: Newton iterations taken, all load increments together.
        residual: [N] largest remaining force on a free node (``|internal + load|``, max norm).
        load_fraction: fraction of the load carried by ``position`` (1 when ok).
        max_stretch: largest segment stretch ``|l - l0| / l0`` at ``position``.
        increments: load increments used (1: the whole load at once).
    """

    status: StaticStatus
    message: str
    position: np.ndarray
    iterations: int
    residual: float
    load_fraction: float
    max_stretch: float
    increments: int = 1
    history: list = field(default_factory=list, repr=False)

    @property
    def ok(self) -> bool:
        return self.status is StaticStatus.OK

    def raise_for_status(self) -> "StaticResult":
        if not self.ok:
            raise StaticDivergedError(self.message)
        return self

    def displacement(self, model: ForceModel) -> np.ndarray:
        """``position - model.rest_position`` [m], (N, 3)."""
        return self.position - np.asarray(model.rest_position)


class _Load:
    """The load as one callable: constant array and/or node forces, scaled by a fraction."""

    def __init__(self, load: Any, n: int, time: float) -> None:
        self.const = None
        self.forces: tuple = ()
        self.time = float(time)
        if load is None:
            return
        if isinstance(load, np.ndarray) or (isinstance(load, (list, tuple)) and load and
                                            not callable(getattr(load[0], "force", None))):
            arr = np.asarray(load, dtype=np.float64)
            if arr.shape != (n, 3) or not np.all(np.isfinite(arr)):
                raise ValueError(f"static_equilibrium load must be a finite ({n}, 3) array of forces [N], "
                                 f"a node force, or a list of node forces; got shape {arr.shape}")
            self.const = arr
            return
        self.forces = check_forces(load, n, where="static_equilibrium load")

    @property
    def state_forces(self) -> bool:
        return any(getattr(f, "state_dependent", True) for f in self.forces)

    def force(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros_like(x) if self.const is None else self.const.copy()
        if self.forces:
            total_force(self.forces, self.time, x, np.zeros_like(x), out=out)
        return out

    def jacobian(self, x: np.ndarray):
        if not self.forces:
            return None
        jx, _ = total_jacobian(self.forces, self.time, x, np.zeros_like(x))
        return jx

    def scale(self) -> float:
        if self.const is not None:
            return float(np.abs(self.const).max())
        return 0.0


def static_equilibrium(
    model: ForceModel,
    load: Any = None,
    *,
    start: np.ndarray | None = None,
    time: float = 0.0,
    tolerance: float = 1e-9,
    max_iterations: int = 500,
    max_increments: int = 256,
    increment_iterations: int = 15,
) -> StaticResult:
    """The positions where the model's internal forces balance ``load``.

    Args:
        model: a :class:`sway.model.SwayModel` (any reading; the balanced one has a potential, so its
            equilibria are energy minima or saddles).
        load: extra forces [N]: an (N, 3) array (dead loads, e.g. a tip load), a node force of
            :mod:`sway.forces` (e.g. :class:`sway.forces.SpringForce`, evaluated at ``time`` with
            zero velocity; its ``jacobian`` joins the Newton matrix), a list of node forces, or
            None (the rest shape, under gravity if the model has it).
        start: [m], (N, 3) starting positions (default ``model.rest_position``).
        time: [s] time at which node forces are evaluated.
        tolerance: converged when the largest residual force on a free node is below
            ``tolerance`` times the force scale (the largest load or node weight, at least 1 N),
            or when a Newton update moves no node by more than 1e-11 of the tree's extent (the
            residual is then round-off of the stiff axial springs, ~1e-8 N on a 1 cm rod).
        max_iterations: Newton iterations in all (>= 1).
        max_increments: most load increments the continuation may use (>= 1).
        increment_iterations: Newton iterations one increment may take before it is halved.

    Returns:
        :class:`StaticResult` (never raises for a failed solve: see its ``status``/``message``).

    Raises:
        ValueError / TypeError: bad arguments (named in the message).
    """
    n = int(model.node_count)
    for label, value, lo in (("tolerance", tolerance, 0.0),):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > lo):
            raise ValueError(f"static_equilibrium {label} must be a finite number > 0, got {value!r}")
    for label, value in (("max_iterations", max_iterations), ("max_increments", max_increments),
                         ("increment_iterations", increment_iterations)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"static_equilibrium {label} must be an integer >= 1, got {value!r}")
    loads = _Load(load, n, time)
    x = np.array(model.rest_position if start is None else start, dtype=np.float64)
    if x.shape != (n, 3) or not np.all(np.isfinite(x)):
        raise ValueError(f"static_equilibrium start must be a finite ({n}, 3) array of positions [m]")
    free = np.asarray(model.free_dof)
    fixed_nodes = np.asarray(model.node_fixed, dtype=bool)
    weight = np.abs(np.asarray(model.node_mass) * np.linalg.norm(np.asarray(model.gravity)))
    scale = max(1.0, loads.scale(), float(weight[~fixed_nodes].max()) if (~fixed_nodes).any() else 0.0)
    if loads.forces:
        scale = max(scale, float(np.abs(loads.force(x)).max()))
    goal = tolerance * scale
    work = model.new_workspace()  # this solve's own scratch

    def residual(pos: np.ndarray, fraction: float) -> np.ndarray:
        with np.errstate(all="ignore"):
            f = model.internal_force(pos, work=work) + fraction * loads.force(pos)
        return f.reshape(-1)[free]

    iterations = 0
    fraction_done = 0.0  # load fraction carried by x
    step = 1.0  # the next increment of the fraction
    increments = 0
    history = []
    r_norm = float(np.abs(residual(x, 0.0)).max()) if free.size else 0.0
    failure = ""
    while fraction_done < 1.0 and iterations < max_iterations:
        target = min(1.0, fraction_done + step)
        x_try = x.copy()
        ok, its, r_norm_try, why = _newton(model, loads, x_try, target, residual, free, goal,
                                           min(max_iterations - iterations, increment_iterations), work)
        iterations += its
        if ok:
            x = x_try
            fraction_done = target
            r_norm = r_norm_try
            increments += 1
            history.append((target, its))
            step = min(2.0 * step, 1.0)  # a converged increment: try a bigger one next
            continue
        failure = why
        step *= 0.5
        if increments + math.ceil((1.0 - fraction_done) / step) > max_increments:
            break
    stretch = float(model.max_stretch(x))
    if fraction_done >= 1.0:
        return StaticResult(StaticStatus.OK, "", x, iterations, r_norm, 1.0, stretch, increments, history)
    message = (f"static_equilibrium did not converge: carried {100 * fraction_done:.3g} % of the load after "
               f"{iterations} Newton iterations in {increments} increments (last failure: {failure}). Try: "
               f"more iterations (max_iterations) or increments (max_increments), a better start, a smaller "
               f"load, or stiffer wood; a load beyond the structure's limit (buckling, a folding branch) has no "
               f"nearby equilibrium")
    return StaticResult(StaticStatus.NOT_CONVERGED, message, x, iterations, r_norm, fraction_done, stretch,
                        increments, history)


def _potential(model: ForceModel, free: np.ndarray, work: Any):
    """``Pi(x) = E_elastic(x) - (m g + balance) . x - f_load(x_base) . (x - x_base)`` on the free dofs
    (the load's work linearised at the step's base, exact for dead loads), or None without a potential."""
    if getattr(model.reading, "value", model.reading) != "balanced":
        return None
    const = (np.asarray(model.node_mass)[:, None] * np.asarray(model.gravity)[None, :]
             + np.asarray(model.node_balance_force)).reshape(-1)[free]

    def pi(x: np.ndarray, x_base: np.ndarray, f_load: np.ndarray) -> float:
        with np.errstate(all="ignore"):
            xf = x.reshape(-1)[free]
            return float(model.elastic_energy(x, work=work) - const @ xf - f_load @ (xf - x_base.reshape(-1)[free]))

    return pi


def _newton(model: ForceModel, loads: _Load, x: np.ndarray, fraction: float, residual, free: np.ndarray, goal: float,
            budget: int, work: Any) -> tuple[bool, int, float, str]:
    """Newton with a backtracking line search at one load fraction, in place on ``x``."""
    potential = _potential(model, free, work)
    flat = x.reshape(-1)
    step_floor = 1e-11 * (1.0 + float(np.abs(x).max()))
    r = residual(x, fraction)
    norm2 = float(r @ r)
    for it in range(1, budget + 1):
        if not np.all(np.isfinite(r)):
            return False, it - 1, math.inf, "non-finite forces"
        if float(np.abs(r).max()) <= goal:
            return True, it - 1, float(np.abs(r).max()), ""
        k = sp.csr_matrix(model.stiffness_matrix(x, work=work))
        jl = loads.jacobian(x)
        if jl is not None:
            k = k - fraction * sp.csr_matrix(jl)
        a = k[free][:, free].tocsc()
        try:
            with np.errstate(all="ignore"):
                dx = spla.splu(a).solve(r)
        except RuntimeError:
            return False, it, math.sqrt(norm2), "singular tangent stiffness"
        if not np.all(np.isfinite(dx)):
            return False, it, math.sqrt(norm2), "non-finite Newton step"
        if float(np.abs(dx).max()) <= step_floor:
            # the residual is round-off of the (stiff) forces: no position change can reduce it
            return True, it, float(np.abs(r).max()), ""
        # line search (Armijo). Merit: the potential energy where the model has one and the
        # Newton direction descends it (a stiff axial spring makes the residual norm a poor merit:
        # the full step that a second Newton step brings to round-off first raises |r| 100-fold),
        # else |r|^2 / 2 (whose slope along the Newton direction is -|r|^2)
        alpha = 1.0
        base = flat[free].copy()
        x_base = x.copy()
        slope = float(r @ dx)  # -dPi/dalpha at 0 (r = -grad Pi)
        energy = potential is not None and slope > 0 and not loads.state_forces
        if energy:
            f_base = fraction * loads.force(x_base).reshape(-1)[free]
            pi0 = potential(x_base, x_base, f_base)
        accepted = False
        for _ in range(12):
            flat[free] = base + alpha * dx
            r_new = residual(x, fraction)
            n2 = float(r_new @ r_new)
            # either merit may accept (the energy's round-off, ~1e-12 J, hides the last steps)
            good = np.isfinite(n2) and n2 <= (1.0 - 1e-4 * alpha) * norm2
            if energy and not good and np.isfinite(n2):
                pi = potential(x, x_base, f_base)
                good = bool(np.isfinite(pi) and pi <= pi0 - 1e-4 * alpha * slope)
            if good:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            flat[free] = base
            return False, it, math.sqrt(norm2), "the line search found no decrease"
        if alpha < 0.05 and it >= 3:
            return False, it, math.sqrt(n2), "Newton is far from converging (tiny line-search steps)"
        r, norm2 = r_new, n2
    ok = float(np.abs(r).max()) <= goal
    return ok, budget, float(np.abs(r).max()), "" if ok else "iteration budget spent"
