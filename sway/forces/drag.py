"""The drag law, in one place: cross-flow drag ``0.5 rho_air C_d A(u_rel) |u_rel| u_rel`` and air damping.

:func:`drag_weights` gives the law's coefficients; three evaluators of it live here, each for its
callers' shape of data, held equal to each other by the tests (tests/sway/test_modal.py, to 1e-12):

* :func:`drag_force` / :func:`velocity_force` (+ damping): the model's own, from the segment
  tangents in the caller's workspace (the explicit and implicit integrators);
* :class:`NodeDrag`: one or two winds at one state, batched (the modal integrator);
* :class:`StepVectorDrag`: the same as a few dense products on the modal step's vector (small trees).

Functions take the :class:`~sway.model.SwayModel` first; the model's ``drag_force``,
``velocity_force`` and ``damping_force`` call them. The loop oracle
(:mod:`sway.reference.model_loop`) writes the law out again on purpose: it is the independent check.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from sway.forces.elastic import link_units, workspace

if TYPE_CHECKING:
    from growth.nodes import NodeTree
    from sway.material import Material

__all__ = ["drag_parts", "drag_weights", "drag_force", "velocity_force", "damping_force", "NodeDrag",
           "StepVectorDrag"]


def drag_parts(tree: NodeTree, material: Material) -> tuple[np.ndarray, np.ndarray]:
    """The two parts of the cross-flow drag: per segment ``C_d,wood * 2 r_mean l / 2`` [m^2] (half to
    each end node; scaled by ``|sin theta|`` in the flow), (N - 1,), and per node the isotropic
    ``C_d,wood * rider_area + C_d,leaf * leaf_area`` [m^2], (N,)."""
    from sway.model import _segment_silhouette  # sway.model imports this module

    half = 0.5 * material.wood_drag_coefficient * _segment_silhouette(tree)[1:]
    iso = material.wood_drag_coefficient * tree.node_rider_area + material.leaf_drag_coefficient * tree.node_leaf_area
    return np.ascontiguousarray(half, dtype=np.float64), np.ascontiguousarray(iso, dtype=np.float64)


def drag_weights(model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The law's weights: ``(half, iso, scale)`` = per segment ``C_d,wood r_mean l`` [m^2] (half the
    silhouette, to each end node, times ``|sin theta|`` in the flow), (N - 1,); per node the
    isotropic ``C_d A`` of riders and leaves [m^2], (N,); and ``0.5 rho_air`` [kg/m^3] per node, 0
    on fixed nodes, (N,). Node ``k``'s drag is ``scale_k (iso_k |u_k| + sum over its segments of
    half_s sqrt(|u_k|^2 - (t_s . u_k)^2)) u_k`` with ``u_k = wind - velocity``: every evaluator
    below computes exactly this."""
    half, iso = drag_parts(model.node_tree, model.material)
    scale = np.where(np.asarray(model.node_fixed, dtype=bool), 0.0, 0.5 * model.material.air_density)
    return half, iso, scale


def prepare_drag(model) -> None:
    """Index arrays and constants of the drag + damping force, built once into ``model._derived``."""
    w = model._derived
    n = model.node_count
    parent = model.node_tree.node_parent
    # cross-flow drag: per-segment half silhouettes, isotropic node parts, parent scatter
    w["drag_half"], w["drag_iso"], w["drag_scale"] = drag_weights(model)
    w["drag_parent"] = np.ascontiguousarray(parent[1:], dtype=np.int64)
    w["drag_gather"] = sp.csr_matrix((np.ones(n - 1), (parent[1:], np.arange(n - 1))), shape=(n, n - 1))
    w["drag_parent3"] = np.concatenate([3 * parent[1:] + c for c in range(3)]).astype(np.int64)
    w["damp_free"] = np.repeat(np.where(model.node_fixed, 0.0, model.node_damping)[:, None], 3, axis=1)


def drag_buffers(model, w: dict) -> None:
    """The scratch of the drag + damping force, into a workspace ``w``."""
    n = model.node_count
    w["speed2"] = np.empty(n)
    w["dcoef"] = np.empty(n)
    w["dtu"] = np.empty(max(n - 1, 0))
    w["dc2"] = np.empty(max(n - 1, 0))
    w["drel_parent"] = np.empty((3, max(n - 1, 0)))


def drag_force(model, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray, *,
               work: dict | None = None) -> np.ndarray:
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
        work: the caller's workspace (``model.new_workspace()``); None: a private temporary one.
    """
    position = model._check_position(position)
    velocity = model._check_position(velocity, "velocity")
    wind_velocity = model._check_position(wind_velocity, "wind_velocity")
    w = workspace(model, work)
    link_units(model, position, w)
    return drag_from_links(model, velocity, wind_velocity, None, w, damping=False)


def velocity_force(model, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray, *,
                   out: np.ndarray | None = None, reuse_links: bool = False,
                   work: dict | None = None) -> np.ndarray:
    """Drag + air damping, ``drag_force(x, v, w) + damping_force(v)`` [N], (N, 3), in one pass.

    Args:
        position, velocity, wind_velocity: as for :meth:`drag_force`, each (N, 3).
        out: optional (N, 3) float64 array for the result (must not alias the inputs).
        reuse_links: take the segment tangents from the last :meth:`internal_force` /
            :meth:`elastic_force` call *with the same workspace* instead of recomputing them; only
            valid when that call was at this very ``position`` (the explicit integrators do this).
        work: the caller's workspace (``model.new_workspace()``); None: a private temporary one
            (then ``reuse_links`` is refused: a fresh workspace holds no links).
    """
    velocity = model._check_position(velocity, "velocity")
    wind_velocity = model._check_position(wind_velocity, "wind_velocity")
    if work is None and reuse_links:
        raise ValueError("velocity_force(reuse_links=True) needs work=, the workspace of the internal_force "
                         "call whose segment vectors it reuses")
    w = workspace(model, work)
    if not reuse_links:
        link_units(model, model._check_position(position), w)
    return drag_from_links(model, velocity, wind_velocity, out, w, damping=True)


def drag_from_links(model, velocity: np.ndarray, wind_velocity: np.ndarray, out: np.ndarray | None, w: dict, *,
                    damping: bool) -> np.ndarray:
    """Drag (+ damping) from the link units already in the workspace ``w`` (see drag_force)."""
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


class NodeDrag:
    """``model.drag_force`` for one or two winds at one state, without argument checks (hot path).

    The same arithmetic as :meth:`sway.model.SwayModel.drag_force` (cross-flow area from the
    current segment tangents, half of each segment's silhouette to each end node, isotropic rider
    and leaf parts, zero on fixed nodes), computed once for the tangents and batched over the
    winds; each segment's child-end and parent-end shares are gathered and scattered together.
    Equal to the model to round-off (tests hold it to 1e-12).
    """

    def __init__(self, model: Any) -> None:
        n = int(model.node_count)
        self.n = n
        half, iso, scale = drag_weights(model)
        self.half = half
        self.iso = iso
        self.scale = scale
        parent = np.ascontiguousarray(np.asarray(model.node_tree.node_parent)[1:], dtype=np.int64)
        self.parent = parent
        seg = np.arange(n - 1)
        # both ends of every segment: child end (node s + 1) first, then parent end
        self.ends = np.concatenate([seg + 1, parent])
        scatter = sp.csr_matrix((np.ones(2 * (n - 1)), (self.ends, np.arange(2 * (n - 1)))),
                                shape=(n, 2 * (n - 1)))
        small = n <= 64
        self.scatter_dense = scatter.toarray().T.copy() if small else None  # (2 (N - 1), N)
        self.scatter = scatter
        self.diff = None
        if small:  # dense (N - 1, N) only for small trees: 32 MB and 0.15 s of set-up at 2 000 nodes
            diff = np.zeros((n - 1, n))  # link = x[child] - x[parent], exact as a product with +-1
            diff[seg, seg + 1] = 1.0
            diff[seg, parent] -= 1.0
            self.diff = diff
        self.rel = np.empty((2, n, 3))
        self.out = np.empty((2, n, 3))
        # large trees: the two-wind drag (every step in wind) as one compiled pass
        self.kernel = None
        if not small:
            from sway.integrators.modal_kernels import drag_two_winds

            self.kernel = drag_two_winds
            self.fixed_scale = np.ascontiguousarray(self.scale, dtype=np.float64)

    def __call__(self, x: np.ndarray, v: np.ndarray, w0: np.ndarray | None, w1: np.ndarray | None = None) -> np.ndarray:
        """Drag [N] at positions ``x`` and velocities ``v`` (N, 3) in wind ``w0`` (and ``w1``).

        Returns (N, 3) for one wind (``w0`` None means still air), (2, N, 3) for two; the result
        is a work buffer, valid until the next call.
        """
        if w1 is not None and self.kernel is not None:
            self.kernel(x, v, w0, w1, self.parent, self.half, self.iso, self.fixed_scale, self.out)
            return self.out
        if w1 is None:
            rel = self.rel[:1]
            if w0 is None:
                np.negative(v, out=rel[0])
            else:
                np.subtract(w0, v, out=rel[0])
        else:
            rel = self.rel
            np.subtract(w0, v, out=rel[0])
            np.subtract(w1, v, out=rel[1])
        speed2 = np.einsum("bnc,bnc->bn", rel, rel)
        coef = np.sqrt(speed2)
        coef *= self.iso
        if self.n > 1:
            link = self.diff @ x if self.diff is not None else x[1:] - x.take(self.parent, axis=0)
            length = np.sqrt(np.einsum("ij,ij->i", link, link))
            unit = link / length[:, None]
            b = rel.shape[0]
            m = unit.shape[0]
            # |u| |sin theta| = sqrt(|u|^2 - (t.u)^2) at both ends of every segment
            tu = np.einsum("bsnc,nc->bsn", rel.take(self.ends, axis=1).reshape(b, 2, m, 3), unit)
            c2 = speed2.take(self.ends, axis=1).reshape(b, 2, m)
            c2 -= tu * tu
            np.maximum(c2, 0.0, out=c2)
            np.sqrt(c2, out=c2)
            c2 *= self.half
            c2 = c2.reshape(b, 2 * m)
            if self.scatter_dense is not None:
                coef += c2 @ self.scatter_dense
            else:
                coef += (self.scatter @ c2.T).T
        coef *= self.scale
        out = self.out[: rel.shape[0]]
        np.multiply(rel, coef[:, :, None], out=out)
        return out[0] if w1 is None else out


class StepVectorDrag:
    """The drag of :class:`NodeDrag` for small trees, as a few dense products on the step's vector.

    The step works on one vector ``y = [u, v, e, w_1 .. w_b, f_1 .. f_b]`` (displacements,
    velocities, the 3 x 3 identity ``e`` that carries constants, the winds at the nodes, then the
    drags to fill in), all (N, 3) blocks. Two products of its first blocks give, row by row,
    ``[l; l; u_end; u_node]`` and ``[l; l_rep; u_end; u_node]`` (segment links ``l = diff (rest +
    u)``, the relative flow ``u = w - v`` at both ends of every segment and at every node), so one
    elementwise product and a sum give ``|l|^2``, ``l . u_end``, ``|u_end|^2`` and ``|u_node|^2``;
    the cross-flow terms ``|u|^2 - (l.u)^2 / |l|^2`` are formed in place and a last product with
    the drag weights (isotropic part, half silhouettes scattered to both end nodes, ``0.5 rho_air``,
    zero on fixed nodes) gives every node's drag coefficient. Equal to
    :meth:`sway.model.SwayModel.drag_force` to round-off (winds ``b`` = 0 means still air).
    """

    def __init__(self, model: Any, winds: int) -> None:
        n = int(model.node_count)
        m = n - 1
        b = max(winds, 1)  # flows (still air is one flow, -v)
        self.n, self.m, self.b = n, m, b
        half, iso, scale = drag_weights(model)
        parent = np.asarray(model.node_tree.node_parent)[1:].astype(np.int64)
        rest = np.asarray(model.rest_position, dtype=float)
        seg = np.arange(m)
        ends = np.concatenate([seg + 1, parent])  # child end, then parent end, of every segment
        rows = 4 * b * m + b * n + m  # [l | l . u_end (2bm) | u_end^2 (2bm) | u_node^2 (bn)] after products
        src = 2 * n + 3 + winds * n  # blocks u, v, e, w_j (rows of 3)
        self.src_rows = src
        ri, ci, vi = [], [], []  # COO entries of the stacked gathers [g1; g2]

        def put(r, c, val):
            ri.append(np.asarray(r, dtype=np.int64).reshape(-1))
            ci.append(np.asarray(c, dtype=np.int64).reshape(-1))
            vi.append(np.broadcast_to(np.asarray(val, dtype=float), np.shape(r)).reshape(-1))

        link_rest = rest[1:] - rest[parent]  # (m, 3), carried by the identity block e

        def put_link(r0):  # l = (u_child - u_parent) + rest link
            put(r0 + seg, seg + 1, 1.0)
            put(r0 + seg, parent, -1.0)
            for c in range(3):
                put(r0 + seg, np.full(m, 2 * n + c), link_rest[:, c])

        def put_flow(r0, j, nodes):  # u = w_j - v
            k = nodes.size
            put(r0 + np.arange(k), n + nodes, -1.0)
            if winds:
                put(r0 + np.arange(k), 2 * n + 3 + j * n + nodes, 1.0)

        put_link(0)
        put_link(rows)
        for j in range(b):
            put_link(rows + m + 2 * j * m)  # l_rep against u_end, both ends
            put_link(rows + m + 2 * j * m + m)
            put_flow(m + 2 * j * m, j, ends)
            put_flow(m + 2 * b * m + 2 * j * m, j, ends)
            put_flow(rows + m + 2 * b * m + 2 * j * m, j, ends)
            put_flow(m + 4 * b * m + j * n, j, np.arange(n))
            put_flow(rows + m + 4 * b * m + j * n, j, np.arange(n))
        g12 = sp.csr_matrix((np.concatenate(vi), (np.concatenate(ri), np.concatenate(ci))),
                                      shape=(2 * rows, src))
        wr, wc, wv = [], [], []  # sqrt terms -> drag coefficient per node (transposed: node rows)
        for j in range(b):
            wr += [j * n + ends, j * n + np.arange(n)]
            wc += [2 * j * m + np.arange(2 * m), 2 * b * m + j * n + np.arange(n)]
            wv += [np.concatenate([half, half]) * scale[ends], iso * scale]
        weights_t = sp.csr_matrix((np.concatenate(wv), (np.concatenate(wr), np.concatenate(wc))),
                                            shape=(b * n, 2 * b * m + b * n))
        self.dense = n <= 64  # small: dense products have less overhead than sparse ones
        self.g12 = g12.toarray() if self.dense else g12
        self.weights = weights_t.T.toarray() if self.dense else weights_t
        self.rows = rows
        self.ones = np.ones(3)
        self.lu = slice(m, m + 2 * b * m)
        self.lu_shape = (2 * b, m)
        self.se_stop = m + 4 * b * m
        self.node_rows = slice(m + 4 * b * m, rows)

    def __call__(self, src: np.ndarray, out: np.ndarray) -> None:
        """Drag [N] into ``out`` (b N, 3) from the step vector's first blocks ``src`` (rows of 3)."""
        m = self.m
        r12 = np.dot(self.g12, src) if self.dense else self.g12 @ src
        r1 = r12[:self.rows]
        q = np.dot(r1 * r12[self.rows:], self.ones)
        if m:
            lu = q[self.lu].reshape(self.lu_shape)
            lu *= lu
            lu /= q[:m]
            z = q[self.se_stop - 2 * self.b * m:]
            z[:lu.size] -= lu.reshape(-1)
            np.maximum(z, 0.0, out=z)
        else:
            z = q
        np.sqrt(z, out=z)
        coef = np.dot(z, self.weights) if self.dense else self.weights @ z
        np.multiply(r1[self.node_rows], coef[:, None], out=out)
