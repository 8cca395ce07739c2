"""The forces on the nodes: ``sway.forces`` is the extra-force hook (:mod:`sway.forces.external`),
re-exported here; the model's own terms live beside it.

* :mod:`sway.forces.elastic` -- distance + direction (bend) terms, their energy and stiffness,
* :mod:`sway.forces.torsion` -- the segments' quasi-static twist,
* :mod:`sway.forces.drag` -- the drag law (cross-flow drag + air damping), in one place,
* :mod:`sway.forces.contact` -- branch contact (:class:`BranchContact`, a node force), with its
  detection in :mod:`sway.forces.contact_detect` and numba kernels in :mod:`sway.forces.contact_kernels`,
* :mod:`sway.forces.external` -- the node-force protocol and helpers (``TimeForce``, ``SpringForce``, ...).

Importing this package imports only :mod:`sway.forces.external` (cheap, no numba).
"""

from sway.forces.external import (
    NodeForce,
    SpringForce,
    TimeForce,
    check_forces,
    force_name,
    is_state_dependent,
    total_force,
    total_jacobian,
)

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
