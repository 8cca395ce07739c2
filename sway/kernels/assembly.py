"""Compiled assembly of the Newton matrix ``M + a C + a^2 K`` into a sparsity pattern fixed once.

:class:`JacobianAssembly` lays out, once per model and system ordering, where every entry of the
stiffness ``K = -dF/dx`` (bending pairs, segments and, with torsion, the twist blocks ``K_xt``,
``K_tx``, ``K_tt`` of the zero-mass twist unknowns), of the velocity Jacobian ``C = -d(drag +
damping)/dv`` and of the lumped mass goes in one CSC pattern; the compiled loops
(:mod:`sway.kernels._assembly_numba`, numba imported on first use, cached) then add the values
straight into data arrays of that pattern. :meth:`JacobianAssembly.matrix` combines them for a
scheme coefficient ``a`` in one pass (``data = m + a c + a^2 k``), so a new step size needs no
new assembly.

The same class in the natural ordering (the default: dof ``3 i + c``, then the twist unknowns)
gives ``SwayModel.stiffness_blocks`` (and, condensed, ``stiffness_matrix``) to round-off; the tests
check it (tests/sway/test_kernels_assembly.py). ``IntegratorImplicit`` uses it in its own
leaves-first ordering (no fill-in in the LU).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

__all__ = ["JacobianAssembly", "assembly_available"]


def _kernels():
    from sway.kernels import _assembly_numba

    return _assembly_numba


def assembly_available() -> bool:
    """Whether the compiled assembly can run (numba importable)."""
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover - numba is a base dependency
        return False
    return True


def _model_parts(model: Any) -> dict:
    """The model's constant arrays the assembly reads (the one place that knows where they live)."""
    from sway.forces.drag import drag_parts as _drag_parts
    from sway.model import ModelReading

    tree = model.node_tree
    n = int(model.node_count)
    work = model._derived  # the model's read-only constants (the twist system's index arrays)
    parent = np.asarray(tree.node_parent, dtype=np.int64)
    fixed = np.asarray(model.node_fixed, dtype=bool)
    parts = {
        "n": n,
        "v": int(model.virtual_position.shape[0]),
        "virtual_position": np.asarray(model.virtual_position, dtype=np.float64),
        "pair_node": np.ascontiguousarray(model.pair_node, dtype=np.int64),
        "rest_a": np.ascontiguousarray(model.pair_rest_a, dtype=np.float64),
        "rest_b": np.ascontiguousarray(model.pair_rest_b, dtype=np.float64),
        "k1": np.ascontiguousarray(model.pair_stiffness[:, 0], dtype=np.float64),
        "k2": np.ascontiguousarray(model.pair_stiffness[:, 1], dtype=np.float64),
        "seg_parent": np.ascontiguousarray(parent[1:]),
        "seg_k": np.ascontiguousarray(model.segment_stiffness[1:], dtype=np.float64),
        "seg_l0": np.ascontiguousarray(model.segment_rest_length[1:], dtype=np.float64),
        "fixed": fixed,
        "literal": model.reading is ModelReading.LITERAL,
        "torsion": bool(model.torsion) and model.reading is not ModelReading.LITERAL,
        "mass": np.asarray(model.node_mass, dtype=np.float64),
    }
    a0, c0 = parts["rest_a"], parts["rest_b"]
    parts["alpha"] = np.ascontiguousarray(a0[:, 0] * c0[:, 0] + a0[:, 1] * c0[:, 1] + a0[:, 2] * c0[:, 2])
    half, iso = _drag_parts(tree, model.material)
    parts["drag_half"] = half
    parts["drag_iso"] = iso
    parts["drag_scale"] = np.where(fixed, 0.0, 0.5 * model.material.air_density)
    parts["damping"] = np.ascontiguousarray(np.where(fixed, 0.0, model.node_damping), dtype=np.float64)
    t = int(model.twist_node.shape[0]) if parts["torsion"] else 0
    parts["t"] = t
    if parts["torsion"]:
        parts["twist_k"] = np.ascontiguousarray(work["tw_k"], dtype=np.int64)  # T: none
        parts["twist_b"] = np.ascontiguousarray(work["tw_b"], dtype=np.int64)
        parts["twist_stiffness"] = np.ascontiguousarray(model.pair_twist_stiffness, dtype=np.float64)
        parts["tt_diag"] = np.asarray(work["tw_diag"], dtype=np.float64)  # constant part of K_tt's diagonal
        parts["tt_off"] = np.asarray(work["tw_off"], dtype=np.float64)
        parts["tt_parent"] = np.asarray(work["tw_parent"], dtype=np.int64)
    else:
        p = parts["pair_node"].shape[0]
        parts["twist_k"] = np.zeros(p, dtype=np.int64)
        parts["twist_b"] = np.zeros(p, dtype=np.int64)
        parts["twist_stiffness"] = np.zeros(p)
    return parts


class JacobianAssembly:
    """The Newton matrix pattern of one model in one system ordering, and its compiled assembly.

    Args:
        model: a SwayModel.
        dof_index: (3N,) int: the system row/column of each position dof (-1: not in the system,
            e.g. a fixed node's); default ``3 i + c``, fixed nodes' dofs left out.
        twist_index: (T,) int: the system row/column of each twist unknown (torsion only); default
            ``3 N + t``.
        size: the system's size; default ``3 N + T``.
        axial: include the segments' axial springs (as ``SwayModel.stiffness_matrix``).

    Attributes:
        indices, indptr: the CSC pattern (size x size), sorted, no duplicates.
        mass_data: the lumped masses in the pattern's data (0 elsewhere).
    """

    def __init__(self, model: Any, *, dof_index: np.ndarray | None = None, twist_index: np.ndarray | None = None,
                 size: int | None = None, axial: bool = True) -> None:
        parts = _model_parts(model)
        self.model = model
        self._parts = parts
        n, v, t = parts["n"], parts["v"], parts["t"]
        fixed = parts["fixed"]
        if dof_index is None:
            dof_index = np.where(np.repeat(fixed, 3), -1, np.arange(3 * n))
        dof_index = np.asarray(dof_index, dtype=np.int64)
        if twist_index is None:
            twist_index = 3 * n + np.arange(t)
        twist_index = np.asarray(twist_index, dtype=np.int64)
        self.size = int(3 * n + t if size is None else size)
        self.axial = bool(axial)
        # system index of every dof of the extended nodes (virtual clamp neighbours: none), and of
        # every twist slot (T: none)
        ext_index = np.concatenate([dof_index, np.full(3 * v, -1, dtype=np.int64)])
        tw_index = np.concatenate([twist_index, [-1]]).astype(np.int64)
        comp = np.arange(3)
        pair = parts["pair_node"]
        p = pair.shape[0]
        node = pair[:, [0, 2, 1]]  # roles a, b, k
        dof = 3 * node[:, :, None] + comp[None, None, :]  # (P, role, comp)
        sys_dof = ext_index[dof]
        pr = np.broadcast_to(sys_dof[:, :, :, None, None], (p, 3, 3, 3, 3)).reshape(p, 81)
        pc = np.broadcast_to(sys_dof[:, None, None, :, :], (p, 3, 3, 3, 3)).reshape(p, 81)
        seg_child = np.arange(1, n)
        snode = np.stack([seg_child, parts["seg_parent"]], axis=1)  # roles child, parent
        s_dof = ext_index[3 * snode[:, :, None] + comp[None, None, :]]  # (S, role, comp)
        s = snode.shape[0]
        sr = np.broadcast_to(s_dof[:, :, :, None, None], (s, 2, 3, 2, 3)).reshape(s, 36)
        sc = np.broadcast_to(s_dof[:, None, None, :, :], (s, 2, 3, 2, 3)).reshape(s, 36)
        nd = dof_index.reshape(n, 3)
        cr = np.broadcast_to(nd[:, :, None], (n, 3, 3)).reshape(n, 9)
        cc = np.broadcast_to(nd[:, None, :], (n, 3, 3)).reshape(n, 9)
        groups = [(pr, pc), (sr, sc), (cr, cc), (dof_index, dof_index)]
        if parts["torsion"]:
            col = tw_index[np.stack([parts["twist_k"], parts["twist_b"]], axis=1)]  # (P, slot)
            xr = np.broadcast_to(sys_dof[:, None, :, :], (p, 2, 3, 3))
            xc = np.broadcast_to(col[:, :, None, None], (p, 2, 3, 3))
            xr, xc = np.where(xc >= 0, xr, -1), np.where(xr >= 0, xc, -1)
            tk = tw_index[parts["twist_k"]]
            tt_par = parts["tt_parent"]
            j = np.flatnonzero(tt_par >= 0)
            tt_r = np.concatenate([twist_index, twist_index[j], twist_index[tt_par[j]]])
            tt_c = np.concatenate([twist_index, twist_index[tt_par[j]], twist_index[j]])
            groups += [(xr, xc), (xc, xr), (tk, tk), (tt_r, tt_c)]
        rows = np.concatenate([np.ravel(r) for r, _ in groups])
        cols = np.concatenate([np.ravel(c) for _, c in groups])
        ok = (rows >= 0) & (cols >= 0)
        key = cols[ok] * self.size + rows[ok]  # column-major: sorted keys are CSC order
        uniq, inverse = np.unique(key, return_inverse=True)
        slot = np.full(rows.size, -1, dtype=np.int64)
        slot[ok] = inverse.reshape(-1)
        self.nnz = int(uniq.size)
        self.indices = (uniq % self.size).astype(np.int32)
        self.indptr = np.searchsorted(uniq // self.size, np.arange(self.size + 1)).astype(np.int32)
        bounds = np.cumsum([0] + [np.size(r) for r, _ in groups])
        take = [slot[bounds[i]:bounds[i + 1]] for i in range(len(groups))]
        self._pair_slot = np.ascontiguousarray(take[0].reshape(p, 81))
        self._seg_slot = np.ascontiguousarray(take[1].reshape(s, 36))
        self._c_slot = np.ascontiguousarray(take[2].reshape(n, 9))
        mass_slot = take[3]
        self.mass_data = np.zeros(self.nnz)
        mass3 = np.repeat(parts["mass"], 3)
        self.mass_data[mass_slot[mass_slot >= 0]] = mass3[mass_slot >= 0]
        self._k_const = np.zeros(self.nnz)
        if parts["torsion"]:
            self._xt_slot = np.ascontiguousarray(take[4].reshape(p, 2, 3, 3))
            self._tx_slot = np.ascontiguousarray(take[5].reshape(p, 2, 3, 3))
            self._tt_slot = np.ascontiguousarray(take[6])
            tt = take[7]
            off = parts["tt_off"][j]
            values = np.concatenate([parts["tt_diag"], off, off])
            self._k_const[tt[tt >= 0]] += values[tt >= 0]
        else:
            self._xt_slot = np.full((p, 2, 3, 3), -1, dtype=np.int64)
            self._tx_slot = self._xt_slot
            self._tt_slot = np.full(p, -1, dtype=np.int64)
        self._ext = np.empty((n + v, 3))
        self._ext[n:] = parts["virtual_position"]
        self._seg_k = parts["seg_k"] if self.axial else np.zeros_like(parts["seg_k"])
        self._coef = np.empty(n)
        self._grad = np.empty((n, 3))
        self._phi = np.zeros(t + 1)

    # -- assembly --------------------------------------------------------------------------------

    def twist(self, position: np.ndarray) -> np.ndarray:
        """The energy-minimising twist angles [rad] at ``position``, (T + 1,) with a 0 last (torsion)."""
        if self._parts["torsion"]:
            self._phi[:-1] = self.model.twist_angle(position)[self.model.twist_node]
        return self._phi

    def stiffness_data(self, position: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``K`` (with the twist blocks) at ``position`` [m] (N, 3) in the pattern's data, (nnz,)."""
        parts = self._parts
        n = parts["n"]
        if out is None:
            data = self._k_const.copy()
        else:
            np.copyto(out, self._k_const)
            data = out
        self._ext[:n] = position
        phi = self.twist(position)
        _kernels().assemble_stiffness(
            self._ext, parts["pair_node"], parts["rest_a"], parts["rest_b"], parts["alpha"], parts["k1"],
            parts["k2"], parts["literal"], parts["torsion"], parts["twist_k"], parts["twist_b"],
            parts["twist_stiffness"], phi, parts["seg_parent"], self._seg_k, parts["seg_l0"],
            self._pair_slot, self._seg_slot, self._xt_slot, self._tx_slot, self._tt_slot, data)
        return data

    def velocity_data(self, position: np.ndarray, velocity: np.ndarray, wind_velocity: np.ndarray,
                      out: np.ndarray | None = None) -> np.ndarray:
        """``C = -d(drag + damping)/dv`` [N s/m] at (x, v, wind) (each (N, 3)) in the pattern's data."""
        parts = self._parts
        if out is None:
            out = np.zeros(self.nnz)
        else:
            out[:] = 0.0
        _kernels().assemble_velocity_jacobian(
            np.ascontiguousarray(position, dtype=np.float64), np.ascontiguousarray(velocity, dtype=np.float64),
            np.ascontiguousarray(np.broadcast_to(wind_velocity, np.shape(position)), dtype=np.float64),
            parts["seg_parent"], parts["drag_half"], parts["drag_iso"], parts["drag_scale"], parts["damping"],
            self._coef, self._grad, self._c_slot, out)
        return out

    def matrix(self, data: np.ndarray) -> sp.csc_matrix:
        """The CSC matrix of the pattern with ``data`` (not copied)."""
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.size, self.size))

    def newton_data(self, a: float, k_data: np.ndarray, c_data: np.ndarray, out: np.ndarray | None = None
                    ) -> np.ndarray:
        """``M + a C + a^2 K`` (twist blocks ``a^2 K_xt`` ...) in the pattern's data, one pass."""
        out = np.multiply(k_data, a * a, out=out)
        out += a * c_data
        out += self.mass_data
        return out
