"""Extra node forces: the one hook every integrator honours (a push, a rope, a contact, ...).

A *node force* is any object with a method

    force(time, position, velocity) -> (N, 3) array [N]

``time`` [s] is a float, ``position`` [m] and ``velocity`` [m/s] are the (N, 3) node arrays of the
state being evaluated (read them, never write them); the result is the force on every node in
newtons, zero rows where the force does not act. Rows of fixed nodes are ignored. Optional
members refine how integrators use it:

``state_dependent`` (bool attribute, default ``True`` when absent)
    ``False`` promises that ``force`` depends on ``time`` only (a prescribed push). The modal
    integrator projects such forces onto its modes exactly as it does the wind load; the ``auto``
    integrator (:mod:`sway.auto`) may then stay modal. A state-dependent force is evaluated on the
    state as well (lagged by one step in the modal method), and ``auto`` leaves the modal method
    for the full node model as soon as such a force is non-zero (a contact that starts to push).

``jacobian(time, position, velocity) -> (dF_dx, dF_dv)`` (method, optional)
    The derivatives of ``force`` with respect to the flattened positions and velocities
    (``x.reshape(-1)``: x, y, z of node 0, then node 1, ...), each a scipy sparse matrix (or dense
    array) of shape (3N, 3N) or ``None`` for zero; the method may also return ``None`` (no
    coupling). The implicit integrator adds ``-a^2 dF_dx - a dF_dv`` to its Newton matrix
    ``M + a C + a^2 K`` (``a`` its step factor), so a stiff penalty force (a contact spring)
    stays stable at frame-rate steps; without a Jacobian the force still enters the Newton
    residual, i.e. it is treated explicitly inside the implicit step. Note the sign: this is the
    derivative of the *force*, not a stiffness (a spring pulling a node to an anchor with
    stiffness ``k`` returns ``dF_dx = -k I``). The explicit integrators do not use it.

``name`` (str attribute, optional)
    Used in messages and in the run's settings (default: the class name).

``to_dict()`` (method, optional)
    Plain data recorded in ``Motion.settings["forces"]``.

How each integrator uses the forces (``simulate(model, wind, forces=[...])`` or the integrator's
``forces=`` constructor option; the total is the sum of all of them):

* symplectic Euler: ``force(t0, x0, v0)`` added to the force of the step;
* velocity Verlet: ``force(t0, x0, v0)`` in the first half kick, ``force(t1, x1, v_pred)`` in the
  second (``v_pred`` the first-order velocity prediction the drag also sees);
* implicit (BDF2 / backward Euler): ``force(t1, x1, v1)`` inside the Newton residual at the end of
  the step, its ``jacobian`` (at the Newton predictor) in the Newton matrix; the trapezoid adds
  ``force(t0, x0, v0)`` for the start of the step as well;
* modal: the generalised load ``Phi^T f`` of ``force(t0, x, v)`` and ``force(t1, x, v)`` (the
  step's start state, held linear in time over the step) joins the wind load;
* auto: modal while every state-dependent force is zero and the motion stays linear, implicit
  after (see :mod:`sway.auto`).

Forces are evaluated once or twice per step and must be cheap, vectorised and deterministic; they
must return finite values (an integrator that meets a non-finite force reports the run DIVERGED).
A force object may keep state between calls (e.g. a contact's candidate pairs), but must give the
same answer for the same arguments. If it has a ``reset()`` method, :func:`sway.integrate.simulate`
calls it before the first step of each run.

Ready-made forces: :class:`TimeForce` (a prescribed force on some nodes as a function of time: a
push, a tug, a bird landing) and :class:`SpringForce` (a rope or spring from a node to an anchor,
with its Jacobian).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable, Protocol, Sequence, runtime_checkable

import numpy as np
import scipy.sparse as sp

__all__ = [
    "NodeForce",
    "TimeForce",
    "SpringForce",
    "check_forces",
    "force_name",
    "is_state_dependent",
    "total_force",
    "total_jacobian",
]


@runtime_checkable
class NodeForce(Protocol):
    """The interface of an extra node force (see the module docstring for the optional members)."""

    def force(self, time: float, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Force on every node [N], shape (N, 3), at ``time`` [s] for positions [m] and velocities [m/s] (N, 3)."""
        ...


def is_state_dependent(f: Any) -> bool:
    """Whether a node force may depend on positions or velocities (True unless it says otherwise)."""
    return bool(getattr(f, "state_dependent", True))


def force_name(f: Any) -> str:
    """The force's ``name``, or its class name."""
    name = getattr(f, "name", None)
    return str(name) if name else type(f).__name__


def check_forces(forces: Iterable[Any] | None, node_count: int | None = None, *, where: str = "forces") -> tuple:
    """The forces as a tuple, each checked to have a callable ``force`` (and ``jacobian`` if present).

    Raises:
        TypeError: ``forces`` is not a sequence of node forces (the message names the bad entry).
    """
    if forces is None:
        return ()
    if isinstance(forces, (str, bytes)) or callable(getattr(forces, "force", None)):
        forces = [forces]  # a single force object
    try:
        items = tuple(forces)
    except TypeError:
        raise TypeError(f"{where} must be a list of node forces (objects with force(time, position, "
                        f"velocity)), got {forces!r}") from None
    for i, f in enumerate(items):
        if not callable(getattr(f, "force", None)):
            raise TypeError(f"{where}[{i}] must be a node force with a method force(time, position, velocity) "
                            f"returning (N, 3) newtons, got {f!r}")
        jac = getattr(f, "jacobian", None)
        if jac is not None and not callable(jac):
            raise TypeError(f"{where}[{i}] ({force_name(f)}): jacobian must be a method, got {jac!r}")
    return items


def _as_force(f: Any, value: Any, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n, 3):
        raise ValueError(f"node force {force_name(f)} returned shape {arr.shape}, expected ({n}, 3) newtons")
    return arr


def total_force(forces: Sequence[Any], time: float, position: np.ndarray, velocity: np.ndarray,
                out: np.ndarray | None = None) -> np.ndarray:
    """Sum of ``f.force(time, position, velocity)`` over ``forces`` [N], (N, 3) (added to ``out`` if given).

    Raises:
        ValueError: a force returned the wrong shape.
    """
    n = position.shape[0]
    if out is None:
        out = np.zeros((n, 3))
    for f in forces:
        out += _as_force(f, f.force(time, position, velocity), n)
    return out


def total_jacobian(forces: Sequence[Any], time: float, position: np.ndarray, velocity: np.ndarray
                   ) -> tuple[sp.csr_matrix | None, sp.csr_matrix | None]:
    """Sums of the forces' ``(dF/dx, dF/dv)`` (3N, 3N) sparse, ``None`` where no force gives one."""
    n3 = 3 * position.shape[0]
    jx = jv = None
    for f in forces:
        jac = getattr(f, "jacobian", None)
        if jac is None:
            continue
        got = jac(time, position, velocity)
        if got is None:
            continue
        try:
            dx, dv = got
        except (TypeError, ValueError):
            raise ValueError(f"node force {force_name(f)}: jacobian must return (dF_dx, dF_dv) or None") from None
        for label, m in (("dF_dx", dx), ("dF_dv", dv)):
            if m is not None and tuple(np.shape(m)) != (n3, n3):
                raise ValueError(f"node force {force_name(f)}: jacobian {label} has shape {np.shape(m)}, "
                                 f"expected ({n3}, {n3})")
        if dx is not None:
            dx = sp.csr_matrix(dx)
            jx = dx if jx is None else jx + dx
        if dv is not None:
            dv = sp.csr_matrix(dv)
            jv = dv if jv is None else jv + dv
    return jx, jv


def _node_index(nodes: Any, node_count: int | None, where: str) -> np.ndarray | None:
    if nodes is None:
        return None
    idx = np.atleast_1d(np.asarray(nodes))
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer) or idx.size == 0:
        raise ValueError(f"{where}: nodes must be one node index or a list of node indices, got {nodes!r}")
    if np.any(idx < 0) or (node_count is not None and np.any(idx >= node_count)):
        raise ValueError(f"{where}: node index out of range 0..{'N-1' if node_count is None else node_count - 1}, "
                         f"got {nodes!r}")
    return idx.astype(np.int64)


class TimeForce:
    """A prescribed force on some nodes as a function of time only (a push, a tug, a landing bird).

    Args:
        function: ``function(time) -> array`` [N]: shape (3,) (the same force on every listed node),
            (len(nodes), 3), or (N, 3) when ``nodes`` is None.
        nodes: node index or indices the force acts on (None: ``function`` gives all N rows).
        name: shown in messages.

    Example: a 5 N push along +x on node 12 for t in [1, 1.5] s::

        TimeForce(lambda t: (5.0 if 1.0 <= t <= 1.5 else 0.0) * np.array([1.0, 0, 0]), nodes=12)
    """

    state_dependent = False

    def __init__(self, function: Callable[[float], Any], nodes: Any = None, *, name: str = "time-force") -> None:
        if not callable(function):
            raise TypeError(f"TimeForce function must be callable(time) -> force [N], got {function!r}")
        self.function = function
        self.nodes = _node_index(nodes, None, "TimeForce")
        self.name = name

    def force(self, time: float, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        n = position.shape[0]
        value = np.asarray(self.function(float(time)), dtype=np.float64)
        if self.nodes is None:
            if value.shape != (n, 3):
                raise ValueError(f"TimeForce {self.name}: function returned shape {value.shape}, expected ({n}, 3)")
            return value
        if np.any(self.nodes >= n):
            raise ValueError(f"TimeForce {self.name}: node index {int(self.nodes.max())} out of range for {n} nodes")
        out = np.zeros((n, 3))
        if value.shape == (3,) or value.shape == (self.nodes.size, 3):
            np.add.at(out, self.nodes, np.broadcast_to(value, (self.nodes.size, 3)))
            return out
        raise ValueError(f"TimeForce {self.name}: function returned shape {value.shape}, expected (3,) or "
                         f"({self.nodes.size}, 3)")

    def to_dict(self) -> dict:
        return {"type": "time-force", "name": self.name,
                "nodes": None if self.nodes is None else self.nodes.tolist()}


class SpringForce:
    """A rope or spring from a node to an anchor point: ``F = -k (|d| - l0) d / |d|``, ``d = x - anchor``.

    With ``tension_only`` (a rope) it pulls only while stretched (``|d| > l0``) and is slack
    otherwise. Gives its exact Jacobian, so the implicit integrator treats it implicitly.

    Args:
        node: the node index it is tied to.
        anchor: the anchor [m], (3,), or ``anchor(time) -> (3,)`` (a rope being pulled).
        stiffness: k [N/m], > 0.
        rest_length: l0 [m], >= 0 (0: a zero-length spring, ``F = -k d``).
        tension_only: slack when shorter than ``rest_length`` (a rope).
        damping: c [N s/m] >= 0 along the rope (dashpot on the node's velocity along d).
        name: shown in messages.
    """

    state_dependent = True

    def __init__(self, node: int, anchor: Any, stiffness: float, *, rest_length: float = 0.0,
                 tension_only: bool = False, damping: float = 0.0, name: str = "spring") -> None:
        if isinstance(node, bool) or not isinstance(node, (int, np.integer)) or node < 0:
            raise ValueError(f"SpringForce node must be a node index >= 0, got {node!r}")
        for label, value, lo in (("stiffness", stiffness, 0.0), ("rest_length", rest_length, None),
                                 ("damping", damping, None)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0 \
                    or (lo is not None and value <= lo):
                raise ValueError(f"SpringForce {label} must be a finite number {'> 0' if lo is not None else '>= 0'}, "
                                 f"got {value!r}")
        if not callable(anchor):
            a = np.asarray(anchor, dtype=np.float64)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f"SpringForce anchor must be a point (3,) [m] or a function of time, got {anchor!r}")
            anchor_point = a
            self._anchor = lambda t: anchor_point
        else:
            self._anchor = anchor
        self.node = int(node)
        self.stiffness = float(stiffness)
        self.rest_length = float(rest_length)
        self.tension_only = bool(tension_only)
        self.damping = float(damping)
        self.name = name

    def _geometry(self, time: float, position: np.ndarray):
        if self.node >= position.shape[0]:
            raise ValueError(f"SpringForce {self.name}: node {self.node} out of range for {position.shape[0]} nodes")
        d = position[self.node] - np.asarray(self._anchor(float(time)), dtype=np.float64)
        length = float(np.linalg.norm(d))
        return d, length

    def _active(self, length: float) -> bool:
        return not (self.tension_only and length <= self.rest_length)

    def force(self, time: float, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        out = np.zeros_like(position, dtype=np.float64)
        d, length = self._geometry(time, position)
        if not self._active(length) or length == 0.0:
            return out  # slack, or at the anchor (a zero-length spring's force -k d is 0 there)
        u = d / length
        f = -self.stiffness * (length - self.rest_length) * u
        if self.damping:
            f -= self.damping * float(u @ velocity[self.node]) * u
        out[self.node] = f
        return out

    def jacobian(self, time: float, position: np.ndarray, velocity: np.ndarray):
        d, length = self._geometry(time, position)
        n3 = 3 * position.shape[0]
        if not self._active(length):
            return None
        if length == 0.0:
            if self.rest_length > 0.0:
                return None  # direction undefined at the anchor
            block_x = -self.stiffness * np.eye(3)
            block_v = None
        else:
            u = d / length
            uu = np.outer(u, u)
            # d/dx [-k (l - l0) u] = -k [u u^T + (1 - l0/l)(I - u u^T)]
            block_x = -self.stiffness * (uu + (1.0 - self.rest_length / length) * (np.eye(3) - uu))
            block_v = -self.damping * uu if self.damping else None
            if self.damping:
                # d/dx of the dashpot's direction, -c [(u.v) (I - uu)/l + u v^T (I - uu)/l]
                v = velocity[self.node]
                p = (np.eye(3) - uu) / length
                block_x = block_x - self.damping * (float(u @ v) * p + np.outer(u, v) @ p)
        rows = 3 * self.node + np.repeat(np.arange(3), 3)
        cols = 3 * self.node + np.tile(np.arange(3), 3)
        jx = sp.csr_matrix((block_x.reshape(-1), (rows, cols)), shape=(n3, n3))
        jv = None if block_v is None else sp.csr_matrix((block_v.reshape(-1), (rows, cols)), shape=(n3, n3))
        return jx, jv

    def to_dict(self) -> dict:
        return {"type": "spring", "name": self.name, "node": self.node, "stiffness": self.stiffness,
                "rest_length": self.rest_length, "tension_only": self.tension_only, "damping": self.damping}
