"""The branch contact force: penetrating capsules pushed apart along their closest-point normal.

:class:`BranchContact` is a node force of the :mod:`sway.forces` hook (``force``, ``jacobian``,
``state_dependent``, ``reset``, ``to_dict``), so every integrator honours it; the implicit method
puts its Jacobian into the Newton matrix. :func:`sway.integrate.simulate` adds one by default
(``contact=True``) and tells it the run's step (:meth:`BranchContact.set_step`).

The law, for a pair of capsules ``i, j`` found by :mod:`sway.contact` with depth ``d > 0`` at the
axis parameters ``(s, t)``, normal ``n = (P - Q) / |P - Q|`` (``P`` on ``i``, ``Q`` on ``j``) and
normal separation speed ``v_n = n . (v_P - v_Q)``:

* **normal force** ``f_n = max(0, k e - c v_n)`` on ``P`` along ``+n`` and on ``Q`` along ``-n``,
  shared by each capsule's two end nodes with the weights ``(1 - s, s)`` and ``(1 - t, t)``, where
  ``e = d + skin r_min`` is the depth into a thin **skin** around the wood (``skin`` = 0.05 of the
  thinner radius by default): the force starts just before the surfaces meet, so a contact that
  begins inside a step is caught before the wood interpenetrates (a collision margin, as in game
  physics engines). Measured on broadleaf in a 25 m/s gust (implicit, 1/24 s frames): without the
  skin the deepest crossing was 9.8 % of the thinner radius, with it 4.9 %;
* **stiffness** ``k = stiffness_scale * min(k_i, k_j)`` with ``k_i = 16 EI_i / L_i^3`` the
  branch's own local bending stiffness over the length a contact bends, ``L_i = min(l_i, 4 r_i)``
  (the segment, at most four radii: a point load on a beam deforms it over a few diameters;
  ``EI_i = E pi (r_a^4 + r_b^4) / 8`` as in the model). The penetration under a load ``F`` is
  ``F / k``: for a 6 mm twig (E = 8 GPa) ``k`` is about 9e6 N/m, so even the 50 N a leafy branch
  presses with in a storm sinks it by about 6 um, 0.1 % of its radius. Using the segment length
  alone (``16 EI / l^3``) was measured too soft: on the broadleaf preset in a 25 m/s gust a 6 mm
  twig's 0.5 m segment pushed by its leafy branch sank 2.1 cm (340 % of its radius);
  for the explicit integrators it is capped by the step: every pair's ``k`` is scaled down so that
  each row sum of the mass-scaled contact stiffness ``M^-1/2 (sum_p k_p w_p w_p^T) M^-1/2`` stays
  under ``0.25 / dt^2`` (``w_p`` the pair's node weights; by Gershgorin the contact oscillators'
  ``(omega dt)^2 <= 0.25`` then, also where several pairs share nodes, which keeps the step inside
  the stability limit the model already uses: a single pair gets ``k <= 0.25 m_eff / dt^2`` or
  less, ``m_eff`` its effective mass at the contact points,
  ``1 / m_eff = (1 - s)^2 / m_a + s^2 / m_b + (1 - t)^2 / m_c + t^2 / m_d``, fixed nodes
  contributing nothing);
* **damping** ``c = 2 damping_ratio sqrt(k m_eff)`` (critical at the default ratio 1: a contact
  does not bounce; explicit integrators cap it likewise, row sums under ``0.5 / dt``);
* **Coulomb friction** (option ``friction = mu > 0``): a tangential force ``-min(mu f_n, c |v_t|)``
  along the tangential slip velocity ``v_t`` (viscous below the slip limit, so it is continuous).

Why it cannot add energy: the spring part is the force of the potential ``U = sum k e^2 / 2``
(its work is returned exactly when the pair separates: stored, never created); the rest, ``g =
f_n - k e``, is ``-c v_n`` while approaching (power ``g v_n = -c v_n^2 <= 0``) and
``max(-k e, -c v_n)`` in ``[-c v_n, 0]`` while separating (power ``<= 0`` again); the clamp at
``f_n >= 0`` never pulls the branches together. Friction opposes the slip velocity (power
``<= 0``). So in continuous time contact only stores (``U``) and dissipates. In discrete time the
implicit methods add their own numerical dissipation, and the explicit caps keep the contact
oscillator well resolved; the tests measure the total energy at every step of a contact.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp

from sway.forces.contact_detect import BranchCapsules, CrossingDetector, Crossings

__all__ = ["BranchContact", "DEFAULT_SKIN"]

#: The default skin (fraction of the thinner radius the force reaches outside the surfaces).
DEFAULT_SKIN = 0.05
#: A contact bends a branch over about this many radii (at most its segment): the length in 16 EI / L^3.
CONTACT_LENGTH = 4.0
#: Explicit integrators: the contact oscillator's (omega dt)^2 and damping c dt / m_eff caps.
EXPLICIT_STIFFNESS_CAP = 0.25
EXPLICIT_DAMPING_CAP = 0.5


class BranchContact:
    """Contact between the branches of one model (a :mod:`sway.forces` node force).

    Args:
        model: the SwayModel (its tree, material, node masses, rest shape).
        stiffness_scale: factor on the bending-stiffness law ``16 EI / l^3`` (> 0).
        damping_ratio: of the contact oscillator (>= 0; 1 = critical, the default).
        friction: Coulomb coefficient mu (>= 0; 0 = frictionless, the default).
        skin: the force acts from this fraction of the thinner radius outside the surfaces (>= 0).
        rest_clearance: passed to :class:`sway.contact.BranchCapsules` (pairs this close at rest,
            relative to their radii, never interact); at least half the skin.
        capsules: the capsules to use (default: built from the model's tree and rest shape).

    Attributes:
        capsules: the :class:`~sway.contact.BranchCapsules`.
        step: [s], the step :meth:`set_step` was told (None: not told; no step cap).
        explicit: whether the step caps apply.
        last: the :class:`~sway.contact.Crossings` (wood interpenetrating) of the last evaluation.
        last_active: how many pairs pushed (within the skin) at the last evaluation.
        evaluations: how many detections were run (for benchmarks).
    """

    name = "branch-contact"
    state_dependent = True

    def __init__(self, model: Any, *, stiffness_scale: float = 1.0, damping_ratio: float = 1.0,
                 friction: float = 0.0, skin: float = DEFAULT_SKIN, rest_clearance: float = 0.0,
                 capsules: BranchCapsules | None = None) -> None:
        for label, value, strict in (("stiffness_scale", stiffness_scale, True), ("damping_ratio", damping_ratio, False),
                                     ("friction", friction, False), ("skin", skin, False)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
                    value <= 0 if strict else value < 0):
                raise ValueError(f"BranchContact {label} must be a finite number {'> 0' if strict else '>= 0'}, "
                                 f"got {value!r}")
        tree = getattr(model, "node_tree", None)
        if tree is None or not hasattr(model, "node_mass"):
            raise TypeError(f"BranchContact model must be a SwayModel, got {type(model).__name__}")
        self.model = model
        self.stiffness_scale = float(stiffness_scale)
        self.damping_ratio = float(damping_ratio)
        self.friction = float(friction)
        self.skin = float(skin)
        # pairs within the skin at rest touch at rest: the clearance covers the skin, so the rest
        # shape feels no contact force (skin * r_min <= skin / 2 (r_a + r_b))
        clearance = max(float(rest_clearance), 0.5 * self.skin)
        if capsules is not None and capsules.rest_clearance < clearance:
            raise ValueError(f"BranchContact capsules: their rest_clearance {capsules.rest_clearance!r} must be at "
                             f"least half the skin ({clearance!r}), or the rest shape would feel contact forces")
        self.capsules = capsules if capsules is not None else BranchCapsules(
            tree, rest_position=getattr(model, "rest_position", None), rest_clearance=clearance)
        c = self.capsules
        self._detector = CrossingDetector(c)
        e_mod = float(model.material.youngs_modulus)
        x0 = c.rest_position
        length = np.linalg.norm(x0[c.capsule_end] - x0[c.capsule_start], axis=1)
        ei = e_mod * math.pi * (c.radius_start ** 4 + c.radius_end ** 4) / 8.0
        #: [m], (S,) the length of beam a contact bends: the segment, at most CONTACT_LENGTH radii
        self.capsule_contact_length = np.minimum(length, CONTACT_LENGTH * c.radius_max)
        #: [N/m], (S,) each capsule's own law 16 EI / L^3 (before the scale and any step cap)
        self.capsule_stiffness = 16.0 * ei / self.capsule_contact_length ** 3
        mass = np.asarray(model.node_mass, dtype=np.float64)
        fixed = np.asarray(model.node_fixed, dtype=bool)
        self._inv_mass = np.where(fixed | (mass <= 0), 0.0, 1.0 / np.where(mass > 0, mass, 1.0))
        self.step: float | None = None
        self.explicit = False
        self.last: Crossings | None = None
        self.last_active = 0
        self.evaluations = 0
        self._no_pairs = {"f_n": np.zeros(0), "k": np.zeros(0), "reach": np.zeros(0)}
        self._cache: tuple | None = None

    # -- set-up ----------------------------------------------------------------------------------

    def set_step(self, step: float | None, *, explicit: bool) -> None:
        """Tell the contact the integrator's step [s] and whether it is explicit (caps apply)."""
        if step is not None and not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ValueError(f"BranchContact.set_step step must be a finite number > 0 s or None, got {step!r}")
        self.step = None if step is None else float(step)
        self.explicit = bool(explicit)
        self._cache = None

    def reset(self) -> None:
        self._cache = None
        self.last = None
        self.last_active = 0

    def to_dict(self) -> dict:
        return {"type": "branch-contact", "stiffness_scale": self.stiffness_scale,
                "damping_ratio": self.damping_ratio, "friction": self.friction, "skin": self.skin,
                "rest_clearance": self.capsules.rest_clearance, "step": self.step, "explicit": self.explicit}

    # -- the pairs -------------------------------------------------------------------------------

    def _pairs(self, position: np.ndarray, velocity: np.ndarray):
        """Geometry and law of every penetrating pair at (position, velocity), cached for one state."""
        c = self._cache
        if c is not None and np.array_equal(c[0], position) and np.array_equal(c[1], velocity):
            return c[2]
        found = self._detector.detect(position, margin_relative=0.5 * self.skin)
        self.evaluations += 1
        if found.count == 0:  # nothing near: the common case, no arrays to build
            self.last = found
            self.last_active = 0
            self._cache = (position.copy(), velocity.copy(), self._no_pairs)
            return self._no_pairs
        # the force acts from a thin skin outside the surfaces on (skin * the thinner radius): a
        # contact that starts within a step is caught before the wood itself interpenetrates
        reach = found.depth + self.skin * np.minimum(found.radius_a, found.radius_b)
        found = _subset(found, reach > 0.0)
        reach = reach[reach > 0.0]
        self.last = found.penetrating()
        self.last_active = found.count
        caps = self.capsules
        i, j, s, t = found.capsule_a, found.capsule_b, found.param_a, found.param_b
        nodes = np.stack([caps.capsule_start[i], caps.capsule_end[i], caps.capsule_start[j], caps.capsule_end[j]],
                         axis=1)  # (K, 4)
        weight = np.stack([1.0 - s, s, -(1.0 - t), -t], axis=1)  # (K, 4): P - Q = sum w x
        inv_m = (weight ** 2 * self._inv_mass[nodes]).sum(axis=1)
        active = inv_m > 0  # a pair of fixed capsules cannot move
        if not active.all():
            nodes, weight, inv_m, found = nodes[active], weight[active], inv_m[active], _subset(found, active)
            reach = reach[active]
        x = position
        delta = np.einsum("kn,knc->kc", weight, x[nodes])
        dist = np.sqrt(np.einsum("kc,kc->k", delta, delta))
        normal = np.empty_like(delta)
        ok = dist > 1e-12 * np.maximum(found.radius_a + found.radius_b, 1e-300)
        normal[ok] = delta[ok] / dist[ok, None]
        if not ok.all():  # axes intersect: push along the common perpendicular of the two axes
            bad = ~ok
            d1 = x[nodes[bad, 1]] - x[nodes[bad, 0]]
            d2 = x[nodes[bad, 3]] - x[nodes[bad, 2]]
            perp = np.cross(d1, d2)
            nrm = np.linalg.norm(perp, axis=1)
            fallback = np.where(nrm[:, None] > 0, perp / np.where(nrm > 0, nrm, 1.0)[:, None],
                                _any_perpendicular(d1))
            normal[bad] = fallback
        m_eff = 1.0 / inv_m
        k = self.stiffness_scale * np.minimum(self.capsule_stiffness[found.capsule_a],
                                              self.capsule_stiffness[found.capsule_b])
        damp = 2.0 * self.damping_ratio * np.sqrt(k * m_eff)
        if self.explicit and self.step is not None and k.size:
            k = k * self._explicit_scale(nodes, weight, k, EXPLICIT_STIFFNESS_CAP / self.step ** 2)
            damp = damp * self._explicit_scale(nodes, weight, damp, EXPLICIT_DAMPING_CAP / self.step)
        v_rel = np.einsum("kn,knc->kc", weight, velocity[nodes])
        v_n = np.einsum("kc,kc->k", v_rel, normal)
        spring = k * reach
        f_n = np.maximum(spring - damp * v_n, 0.0)
        pairs = {"found": found, "reach": reach, "nodes": nodes, "weight": weight, "normal": normal, "k": k, "c": damp,
                 "f_n": f_n, "v_rel": v_rel, "v_n": v_n, "damped": spring - damp * v_n > 0.0}
        self._cache = (position.copy(), velocity.copy(), pairs)
        return pairs

    def _explicit_scale(self, nodes: np.ndarray, weight: np.ndarray, coef: np.ndarray, limit: float) -> np.ndarray:
        """Per-pair factors (<= 1) that keep every row of the mass-scaled contact matrix
        ``M^-1/2 (sum_p coef_p w_p w_p^T) M^-1/2`` under ``limit`` (Gershgorin: its eigenvalues then
        are), so pairs that share nodes are capped together, not each alone."""
        inv_sqrt = np.sqrt(self._inv_mass)[nodes]  # (K, 4); 0 for fixed nodes
        aw = np.abs(weight) * inv_sqrt
        row = coef[:, None] * aw * aw.sum(axis=1)[:, None]  # (K, 4): each pair's share of its nodes' rows
        total = np.bincount(nodes.reshape(-1), weights=row.reshape(-1), minlength=self._inv_mass.shape[0])
        ratio = np.where(total > limit, limit / np.where(total > 0, total, 1.0), 1.0)
        return ratio[nodes].min(axis=1)

    # -- the node-force interface ----------------------------------------------------------------

    def force(self, time: float, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Contact force on every node [N], (N, 3)."""
        out = np.zeros((position.shape[0], 3))
        p = self._pairs(position, velocity)
        if p["f_n"].size == 0:
            return out
        pair_force = p["f_n"][:, None] * p["normal"]  # on P, (K, 3)
        if self.friction > 0.0:
            v_t = p["v_rel"] - p["v_n"][:, None] * p["normal"]
            speed = np.sqrt(np.einsum("kc,kc->k", v_t, v_t))
            mag = np.minimum(self.friction * p["f_n"], p["c"] * speed)
            pair_force -= (mag / np.where(speed > 0, speed, 1.0))[:, None] * v_t
        np.add.at(out, p["nodes"].reshape(-1), (p["weight"][:, :, None] * pair_force[:, None, :]).reshape(-1, 3))
        return out

    def jacobian(self, time: float, position: np.ndarray, velocity: np.ndarray):
        """``(dF/dx, dF/dv)`` (3N, 3N) sparse of the contact force, or None without contacts.

        ``dF/dx`` keeps the normal spring ``-k n n^T`` of every pair (the derivative with the
        contact points and the normal held; the terms left out are of relative size ``d / |P - Q|``);
        ``dF/dv`` the normal dashpot ``-c n n^T`` where it acts and, with friction, the viscous
        tangential part ``-c (I - n n^T)`` of pairs below the slip limit.
        """
        p = self._pairs(position, velocity)
        if p["f_n"].size == 0 or not np.any(p["f_n"] > 0):
            return None
        n3 = 3 * position.shape[0]
        on = p["f_n"] > 0
        nn = p["normal"][:, :, None] * p["normal"][:, None, :]  # (K, 3, 3)
        bx = -(p["k"] * on)[:, None, None] * nn
        bv = -(p["c"] * (on & p["damped"]))[:, None, None] * nn
        if self.friction > 0.0:
            v_t = p["v_rel"] - p["v_n"][:, None] * p["normal"]
            speed = np.sqrt(np.einsum("kc,kc->k", v_t, v_t))
            stick = on & (p["c"] * speed < self.friction * p["f_n"])
            bv = bv - (p["c"] * stick)[:, None, None] * (np.eye(3)[None] - nn)
        w = p["weight"]
        ww = w[:, :, None] * w[:, None, :]  # (K, 4, 4)
        nodes = p["nodes"]
        rows = (3 * nodes[:, :, None, None, None] + np.arange(3)[None, None, None, :, None])  # (K,4,1,3,1)
        cols = (3 * nodes[:, None, :, None, None] + np.arange(3)[None, None, None, None, :])  # (K,1,4,1,3)
        rows, cols = np.broadcast_arrays(rows, cols)
        rows = rows.reshape(-1)
        cols = cols.reshape(-1)
        vx = (ww[:, :, :, None, None] * bx[:, None, None, :, :]).reshape(-1)
        vv = (ww[:, :, :, None, None] * bv[:, None, None, :, :]).reshape(-1)
        jx = sp.csr_matrix((vx, (rows, cols)), shape=(n3, n3))
        jv = sp.csr_matrix((vv, (rows, cols)), shape=(n3, n3))
        return jx, jv

    def energy(self, position: np.ndarray) -> float:
        """The contact springs' potential ``sum k (d + skin r_min)^2 / 2`` [J] at ``position``."""
        p = self._pairs(position, np.zeros_like(position)) if self._cache is None or not np.array_equal(
            self._cache[0], position) else self._cache[2]
        return float(0.5 * np.sum(p["k"] * p["reach"] ** 2))


def _subset(found: Crossings, keep: np.ndarray) -> Crossings:
    return Crossings(*(getattr(found, f)[keep] for f in found.__dataclass_fields__))


def _any_perpendicular(d: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each row of d (K, 3) (x if d is zero)."""
    out = np.zeros_like(d)
    axis = np.argmin(np.abs(d), axis=1)
    e = np.eye(3)[axis]
    perp = np.cross(d, e)
    nrm = np.linalg.norm(perp, axis=1)
    out[:] = np.where(nrm[:, None] > 0, perp / np.where(nrm > 0, nrm, 1.0)[:, None], np.array([1.0, 0.0, 0.0]))
    return out
