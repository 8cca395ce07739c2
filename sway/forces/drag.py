"""The drag law, in one place: cross-flow drag ``0.5 rho_air C_d A(u_rel) |u_rel| u_rel`` and air damping.

Functions take the :class:`~sway.model.SwayModel` first; the model's ``drag_force``,
``velocity_force`` and ``damping_force`` call them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from sway.forces.elastic import link_units

if TYPE_CHECKING:
    from growth.nodes import NodeTree
    from sway.material import Material

__all__ = ["drag_parts", "drag_force", "velocity_force", "damping_force"]


def drag_parts(tree: NodeTree, material: Material) -> tuple[np.ndarray, np.ndarray]:
    """The two parts of the cross-flow drag: per segment ``C_d,wood * 2 r_mean l / 2`` [m^2] (half to
    each end node; scaled by ``|sin theta|`` in the flow), (N - 1,), and per node the isotropic
    ``C_d,wood * rider_area + C_d,leaf * leaf_area`` [m^2], (N,)."""
    from sway.model import _segment_silhouette  # sway.model imports this module

    half = 0.5 * material.wood_drag_coefficient * _segment_silhouette(tree)[1:]
    iso = material.wood_drag_coefficient * tree.node_rider_area + material.leaf_drag_coefficient * tree.node_leaf_area
    return np.ascontiguousarray(half, dtype=np.float64), np.ascontiguousarray(iso, dtype=np.float64)


def prepare_drag(model) -> None:
    """Index arrays and work buffers of the drag + damping force, built once."""
    w = model._work
    n = model.node_count
    parent = model.node_tree.node_parent
    # cross-flow drag: per-segment half silhouettes, isotropic node parts, parent scatter
    w["drag_half"], w["drag_iso"] = drag_parts(model.node_tree, model.material)
    w["drag_parent"] = np.ascontiguousarray(parent[1:], dtype=np.int64)
    w["drag_gather"] = sp.csr_matrix((np.ones(n - 1), (parent[1:], np.arange(n - 1))), shape=(n, n - 1))
    w["drag_scale"] = np.where(model.node_fixed, 0.0, 0.5 * model.material.air_density)
    w["drag_parent3"] = np.concatenate([3 * parent[1:] + c for c in range(3)]).astype(np.int64)
    w["damp_free"] = np.repeat(np.where(model.node_fixed, 0.0, model.node_damping)[:, None], 3, axis=1)
    w["speed2"] = np.empty(n)
    w["dcoef"] = np.empty(n)
    w["dtu"] = np.empty(max(n - 1, 0))
    w["dc2"] = np.empty(max(n - 1, 0))
    w["drel_parent"] = np.empty((3, max(n - 1, 0)))


def drag_force(model, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray) -> np.ndarray:
    """Aerodynamic drag ``0.5 rho_air C_d A(u_rel) |u_rel| u_rel``, ``u_rel = wind - velocity`` [N], (N, 3).

    ``A`` is the area the node presents *across the relative flow*: each node segment (radius
    ``r_mean``, length ``l``, unit tangent ``t`` taken at the **current** ``position``) shows the
    silhouette ``2 r_mean l |sin theta| = 2 r_mean l sqrt(1 - (t . u_hat)^2)`` to a flow along
    ``u_hat``, lumped half to each end node (each end with its own ``u_rel``); riders' areas and
    foliage stay isotropic. So a branch in a flow along its axis feels no wood drag, and across
    it the full ``C_d 2 r l``. With ``|u| sin theta = sqrt(|u|^2 - (t.u)^2)`` no division by the
    speed is needed (no 0/0 in still air). :attr:`node_drag_coefficient_area` is the broadside
    (largest) value. Fixed nodes get zero rows.

    Args:
        position: [m], (N, 3); sets the segment tangents.
        velocity: [m/s], (N, 3).
        wind_velocity: [m/s], (N, 3), the air velocity at each node.
    """
    position = model._check_position(position)
    velocity = model._check_position(velocity, "velocity")
    wind_velocity = model._check_position(wind_velocity, "wind_velocity")
    link_units(model, position)
    return drag_from_links(model, velocity, wind_velocity, None, damping=False)


def velocity_force(model, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray, *,
                   out: np.ndarray | None = None, reuse_links: bool = False) -> np.ndarray:
    """Drag + air damping, ``drag_force(x, v, w) + damping_force(v)`` [N], (N, 3), in one pass.

    Args:
        position, velocity, wind_velocity: as for :meth:`drag_force`, each (N, 3).
        out: optional (N, 3) float64 array for the result (must not alias the inputs).
        reuse_links: take the segment tangents from the last :meth:`internal_force` /
            :meth:`elastic_force` call of this model instead of recomputing them; only valid
            when that call was at this very ``position`` (the explicit integrators do this).
    """
    velocity = model._check_position(velocity, "velocity")
    wind_velocity = model._check_position(wind_velocity, "wind_velocity")
    if not reuse_links:
        link_units(model, model._check_position(position))
    return drag_from_links(model, velocity, wind_velocity, out, damping=True)


def drag_from_links(model, velocity: np.ndarray, wind_velocity: np.ndarray, out: np.ndarray | None, *,
                    damping: bool) -> np.ndarray:
    """Drag (+ damping) from the link units already in the work buffers (see drag_force)."""
    w = model._work
    n = model.node_count
    rel = np.subtract(wind_velocity, velocity, out=out)
    rx, ry, rz = rel[:, 0], rel[:, 1], rel[:, 2]  # strided views (a transposed copy costs more)
    speed2, coef = w["speed2"], w["dcoef"]
    np.multiply(rx, rx, out=speed2)
    speed2 += ry * ry
    speed2 += rz * rz
    np.sqrt(speed2, out=coef)
    coef *= w["drag_iso"]
    if n > 1:
        unit = w["unit"]
        tx, ty, tz = unit[0, :n - 1], unit[1, :n - 1], unit[2, :n - 1]  # segment tangents
        tu, c2 = w["dtu"], w["dc2"]
        # child end: its own relative flow; |u| |sin theta| = sqrt(|u|^2 - (t.u)^2)
        np.multiply(tx, rx[1:], out=tu)
        tu += ty * ry[1:]
        tu += tz * rz[1:]
        np.multiply(tu, tu, out=tu)
        np.subtract(speed2[1:], tu, out=c2)
        np.maximum(c2, 0.0, out=c2)
        np.sqrt(c2, out=c2)
        c2 *= w["drag_half"]
        coef[1:] += c2
        # parent end: the parent's relative flow
        rp = w["drel_parent"]
        rel.reshape(-1).take(w["drag_parent3"], out=rp.reshape(-1))
        np.multiply(tx, rp[0], out=tu)
        tu += ty * rp[1]
        tu += tz * rp[2]
        np.multiply(tu, tu, out=tu)
        speed2.take(w["drag_parent"], out=c2)
        c2 -= tu
        np.maximum(c2, 0.0, out=c2)
        np.sqrt(c2, out=c2)
        c2 *= w["drag_half"]
        coef += w["drag_gather"] @ c2
    coef *= w["drag_scale"]  # 0.5 rho_air, 0 on fixed nodes
    rel *= np.repeat(coef, 3).reshape(n, 3)  # (a (N, 1) broadcast is slower)
    if damping:
        rel -= w["damp_free"] * velocity
    return rel


def damping_force(model, velocity: np.ndarray) -> np.ndarray:
    """Air damping ``-K_air v`` [N], shape (N, 3); zero rows on fixed nodes."""
    velocity = model._check_position(velocity, "velocity")
    out = velocity * (-model.node_damping)[:, None]
    out[model.node_fixed] = 0.0
    return out
