"""The written interfaces of sway: what an integrator may ask of a model, and what
:func:`sway.simulate.simulate` may ask of an integrator (``typing.Protocol``s, checked by type
checkers; ``isinstance`` works too, for the members' presence).

The split follows MuJoCo's ``mjModel`` / ``mjData``: a :class:`ForceModel` (the built
:class:`~sway.model.SwayModel`) is constant data plus pure functions of a state; every caller that
evaluates it owns a :class:`Workspace` (``model.new_workspace()``) holding the scratch of its
evaluations -- the segment vectors of the last force evaluation, the twist angles, the drag
buffers. Two integrators on one model never share scratch, so they cannot disturb each other (see
tests/sway/test_scratch_ownership.py). A call without ``work=`` makes a private temporary one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp

    from sway.state import SwayState
    from sway.wind import Wind

__all__ = ["Workspace", "ForceModel", "IntegratorLike", "FORCE_MODEL_MEMBERS"]


@runtime_checkable
class Workspace(Protocol):
    """One caller's scratch for a model's force evaluations (``model.new_workspace()``)."""

    #: bumped at every recomputation of the segment vectors (each force evaluation)
    link_serial: int


@runtime_checkable
class ForceModel(Protocol):
    """The model's force / stiffness surface, as the integrators and the static solver use it.

    Arrays are read-only, ``N = node_count``; positions and velocities are (N, 3) [m], [m/s].
    """

    node_count: int
    node_mass: np.ndarray  # [kg], (N,)
    node_fixed: np.ndarray  # bool, (N,)
    node_damping: np.ndarray  # K_air [N s/m], (N,)
    rest_position: np.ndarray  # [m], (N, 3)
    first_frequency: float  # omega_1 [rad/s]
    torsion: bool
    reading: Any  # sway.model.ModelReading
    axial: Any  # sway.model.AxialMode
    node_tree: Any  # growth.nodes.NodeTree
    twist_node: np.ndarray  # (T,) int
    gravity: np.ndarray  # [m/s^2], (3,)
    material: Any  # sway.material.Material

    def new_workspace(self) -> Workspace: ...

    def internal_force(self, position: np.ndarray, out: np.ndarray | None = None, *,
                       work: Workspace | None = None) -> np.ndarray: ...

    def velocity_force(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray, *,
                       out: np.ndarray | None = None, reuse_links: bool = False,
                       work: Workspace | None = None) -> np.ndarray: ...

    def drag_force(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray, *,
                   work: Workspace | None = None) -> np.ndarray: ...

    def damping_force(self, velocity: np.ndarray) -> np.ndarray: ...

    def stiffness_matrix(self, position: np.ndarray | None = None, *, reading: Any = None, axial: bool = True,
                         work: Workspace | None = None) -> sp.csr_matrix: ...

    def stiffness_blocks(self, position: np.ndarray | None = None, *, reading: Any = None, axial: bool = True,
                         work: Workspace | None = None) -> tuple: ...

    def project_lengths(self, position: np.ndarray, out: np.ndarray | None = None) -> np.ndarray: ...

    def max_stretch(self, position: np.ndarray) -> float: ...

    def elastic_energy(self, position: np.ndarray, *, work: Workspace | None = None) -> float: ...


@runtime_checkable
class IntegratorLike(Protocol):
    """An integrator as :func:`sway.simulate.simulate` drives it: built as ``cls(model, **options)``
    (registered by name in :mod:`sway.registry`), it advances a state by ``dt`` into another."""

    def step(self, state_in: SwayState, state_out: SwayState, wind: Wind, dt: float) -> None: ...

    def stable_step(self) -> float: ...

    def reset(self, state: SwayState) -> None: ...


#: the members an integrator needs of its model (named in the error when an object lacks some)
FORCE_MODEL_MEMBERS = ("node_count", "node_mass", "node_fixed", "node_damping", "rest_position", "first_frequency",
                       "torsion", "reading", "axial", "node_tree", "twist_node", "new_workspace", "internal_force",
                       "velocity_force", "drag_force", "damping_force", "stiffness_matrix", "stiffness_blocks",
                       "project_lengths", "gravity", "material", "max_stretch", "elastic_energy")
