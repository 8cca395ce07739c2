"""``integrator="auto"``: the modal method while the motion stays linear, the full node model after.

"Model no more than a scene needs", per run. :class:`IntegratorAuto` starts with the reduced
modal method (:class:`sway.modal.IntegratorModal`, one exact step per frame) and measures every
step it takes against the modal method's linear range:

* the largest **rotation** of any segment from its rest direction (``rotation_tolerance``, default
  0.15 rad): linear kinematics and the rest-state linearisation of the bending terms are first
  order in it (a segment turned by ``theta`` is stretched by ``theta^2 / 2`` in the linear shape);
* the largest **stretch** ``|l - l0| / l0`` of the linear shape (``stretch_tolerance``, default
  2 %; with the rotation limit, whose ``theta^2 / 2`` is 1.1 %, it is a second guard, e.g. for a
  start state far from rest);
* any **state-dependent extra force** (:mod:`sway.forces`, e.g. a contact) that is non-zero at the
  step's result: the modal method could only lag it by a step;
* a non-finite result.

When a step leaves the range, that step is discarded and the run continues, from the state where
it left (the last accepted one), with the implicit node model (:class:`sway.integrate.
IntegratorImplicit`, taking its own accuracy-limited substeps inside the frame step): same Motion,
same frames. With ``return_to_modal`` (default True) it goes back to the modal method once the
motion has stayed within ``return_fraction`` (0.5) of both tolerances for ``settle_time`` (1 s)
and the state's part outside the kept modes is below ``return_tolerance`` [m] (so the modal
projection does not make the tree jump). Every switch is recorded: :meth:`method_log` (which
:func:`sway.integrate.simulate` stores as ``Motion.settings["methods"]``) lists each stretch of
the run with its method, start and end times and the reason it began.

A model without modes (the literal reading, or no mode below the cutoff) runs implicit from the
start, with the reason recorded.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sway.forces import check_forces, force_name, is_state_dependent, total_force
from sway.integrators.implicit import IntegratorImplicit
from sway.integrators.modal import IntegratorModal
from sway.state import SwayState

__all__ = ["IntegratorAuto"]


class IntegratorAuto:
    """Modal while linear, implicit node model after (see the module docstring).

    Args:
        model: a :class:`sway.model.SwayModel`.
        frame_rate: frames per second [1/s] (the modal cutoff is its Nyquist frequency);
            :func:`sway.integrate.simulate` passes the run's.
        rotation_tolerance: [rad] largest segment rotation from rest the modal method may reach.
        stretch_tolerance: largest segment stretch of the modal method's linear shape.
        return_to_modal: go back to the modal method when the motion has settled.
        settle_time: [s] how long the motion must stay within ``return_fraction`` of the
            tolerances before going back.
        return_fraction: in (0, 1).
        return_tolerance: [m] largest node displacement the modal projection may drop when going
            back (default 1e-3 of the tree's height, at least 1 mm).
        modal_options: keyword options of :class:`sway.modal.IntegratorModal`.
        implicit_options: keyword options of :class:`sway.integrate.IntegratorImplicit`.
        forces: extra node forces (:mod:`sway.forces`), given to both methods.
    """

    name = "auto"
    explicit = False

    def __init__(self, model: Any, *, frame_rate: float | None = None, rotation_tolerance: float = 0.15,
                 stretch_tolerance: float = 0.02, return_to_modal: bool = True, settle_time: float = 1.0,
                 return_fraction: float = 0.5, return_tolerance: float | None = None,
                 modal_options: dict | None = None, implicit_options: dict | None = None, forces: Any = None) -> None:
        for label, value, hi in (("rotation_tolerance", rotation_tolerance, math.pi),
                                 ("stretch_tolerance", stretch_tolerance, math.inf),
                                 ("settle_time", settle_time, math.inf), ("return_fraction", return_fraction, 1.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0.0 < value <= hi):
                raise ValueError(f"IntegratorAuto {label} must be a number in (0, {hi:g}], got {value!r}")
        if frame_rate is not None and not (isinstance(frame_rate, (int, float)) and math.isfinite(frame_rate)
                                           and frame_rate > 0):
            raise ValueError(f"IntegratorAuto frame_rate must be > 0 frames/s, got {frame_rate!r}")
        for label, value in (("modal_options", modal_options), ("implicit_options", implicit_options)):
            if value is not None and not isinstance(value, dict):
                raise TypeError(f"IntegratorAuto {label} must be a dict of options, got {value!r}")
        self.model = model
        self.frame_rate = None if frame_rate is None else float(frame_rate)
        self.rotation_tolerance = float(rotation_tolerance)
        self.stretch_tolerance = float(stretch_tolerance)
        self.return_to_modal = bool(return_to_modal)
        self.settle_time = float(settle_time)
        self.return_fraction = float(return_fraction)
        tree = model.node_tree
        height = float(np.ptp(np.asarray(model.rest_position)[:, 2])) if model.node_count else 0.0
        self.return_tolerance = (max(1e-3, 1e-3 * height) if return_tolerance is None else float(return_tolerance))
        self.modal_options = dict(modal_options or {})
        self.implicit_options = dict(implicit_options or {})
        self.forces: tuple = check_forces(forces, int(model.node_count))
        self._state_forces = tuple(f for f in self.forces if is_state_dependent(f))
        parent = np.asarray(tree.node_parent, dtype=np.int64)
        self._parent = np.ascontiguousarray(parent[1:])
        rest = np.asarray(model.rest_position, dtype=float)
        self._rest_link = rest[1:] - rest[self._parent]
        self._grown = np.asarray(tree.segment_length, dtype=float)[1:]
        self._rest_unit = self._rest_link / self._grown[:, None]
        # cos of the rotation tolerance (compare cosines: no arccos per segment)
        self._cos_tol = math.cos(self.rotation_tolerance)
        self._cos_back = math.cos(self.return_fraction * self.rotation_tolerance)
        self.modal: IntegratorModal | None = None
        self.modal_error: str | None = None
        try:
            opts = dict(self.modal_options)
            if self.frame_rate is not None:
                opts.setdefault("frame_rate", self.frame_rate)
            self.modal = IntegratorModal(model, forces=self.forces, **opts)
        except ValueError as exc:
            self.modal_error = str(exc)
        self.implicit = IntegratorImplicit(model, forces=self.forces, **self.implicit_options)
        self._tmp = SwayState(0.0, rest.copy(), np.zeros_like(rest))
        self.reset(None)

    # -- the family's interface ----------------------------------------------------------------------

    def stable_step(self) -> float:
        """Unbounded: the modal steps are exact, the implicit ones take their own substeps."""
        return math.inf

    def suggested_step(self) -> float:
        """Unbounded: :func:`sway.integrate.simulate` then takes one step per frame."""
        return math.inf

    def set_forces(self, forces: Any) -> None:
        """Replace the extra node forces of both methods."""
        self.forces = check_forces(forces, int(self.model.node_count))
        self._state_forces = tuple(f for f in self.forces if is_state_dependent(f))
        if self.modal is not None:
            self.modal.set_forces(self.forces)
        self.implicit.set_forces(self.forces)

    def reset(self, state: Any) -> None:
        """Start a run: modal (if the model has modes), an empty method log."""
        self.mode = "modal" if self.modal is not None else "implicit"
        self._log: list[dict] = []
        self._calm_since: float | None = None
        self._started = False
        self.switches = 0
        if self.modal is not None:
            self.modal.reset(state)
        self.implicit.reset(state)

    @property
    def split_steps(self) -> int:
        return int(self.implicit.split_steps)

    def to_dict(self) -> dict:
        return {"name": self.name, "frame_rate": self.frame_rate, "rotation_tolerance": self.rotation_tolerance,
                "stretch_tolerance": self.stretch_tolerance, "return_to_modal": self.return_to_modal,
                "settle_time": self.settle_time, "return_fraction": self.return_fraction,
                "return_tolerance": self.return_tolerance,
                "modal": self.modal.to_dict() if self.modal is not None else None,
                "modal_error": self.modal_error, "implicit": self.implicit.to_dict()}

    def method_log(self, end_time: float | None = None) -> list[dict]:
        """The run's methods in order: ``{"method", "start", "end", "reason"}`` (times in s)."""
        out = [dict(e) for e in self._log]
        if out and end_time is not None:
            out[-1]["end"] = float(end_time)
        return out

    # -- measuring the linear range ----------------------------------------------------------------

    def _range(self, position: np.ndarray) -> tuple[float, float, int]:
        """(smallest cos of a segment's rotation from rest, largest stretch, node of the worst rotation)."""
        d = position[1:] - position.take(self._parent, axis=0)
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        cos = np.einsum("ij,ij->i", d, self._rest_unit) / length
        worst = int(np.argmin(cos)) if cos.size else 0
        stretch = float(np.max(np.abs(length - self._grown) / self._grown)) if length.size else 0.0
        return (float(cos[worst]) if cos.size else 1.0), stretch, worst + 1

    def _leaves_range(self, state: Any) -> str | None:
        """Why ``state`` (a modal step's result) is outside the modal range, or None."""
        x = state.position
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(state.velocity))):
            return "the modal step gave non-finite values"
        linear = self.modal.last_linear_position if self.modal is not None else None
        cos, stretch, node = self._range(linear if linear is not None else x)
        if not cos >= self._cos_tol:
            angle = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
            return (f"the segment ending at node {node} turned {angle:.3g} deg from rest (tolerance "
                    f"{math.degrees(self.rotation_tolerance):.3g} deg)")
        if not stretch <= self.stretch_tolerance:
            return (f"the linear shape stretched a segment by {100 * stretch:.3g} % (tolerance "
                    f"{100 * self.stretch_tolerance:.3g} %)")
        for f in self._state_forces:
            value = np.asarray(f.force(float(state.time), x, state.velocity))
            if np.any(value != 0.0):
                return f"the state-dependent force {force_name(f)!r} acts"
        return None

    def _settled(self, state: Any) -> bool:
        cos, stretch, _ = self._range(state.position)
        if not (cos >= self._cos_back and stretch <= self.return_fraction * self.stretch_tolerance):
            return False
        for f in self._state_forces:
            if np.any(np.asarray(f.force(float(state.time), state.position, state.velocity)) != 0.0):
                return False
        return True

    def _begin(self, method: str, time: float, reason: str) -> None:
        if self._log:
            self._log[-1]["end"] = float(time)
            self.switches += 1
        self._log.append({"method": method, "start": float(time), "end": None, "reason": reason})

    # -- the step ----------------------------------------------------------------------------------

    def step(self, state_in: Any, state_out: Any, wind: Any, dt: float) -> None:
        """Advance by ``dt`` [s]: one modal step if its result stays linear, else implicit substeps."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"IntegratorAuto.step dt must be a finite number > 0 s, got {dt!r}")
        t0 = float(state_in.time)
        if not self._started:
            self._started = True
            self._begin(self.mode, t0, "start" if self.mode == "modal"
                        else f"the model has no modal form ({self.modal_error})")
        if self.mode == "modal":
            self.modal.step(state_in, self._tmp, wind, dt)
            why = self._leaves_range(self._tmp)
            if why is None:
                state_out.time = self._tmp.time
                np.copyto(state_out.position, self._tmp.position)
                np.copyto(state_out.velocity, self._tmp.velocity)
                return
            # redo this step with the full model, from the last state within the range
            self.mode = "implicit"
            self._calm_since = None
            self.implicit.reset(state_in)
            self._begin("implicit", t0, f"left the modal range: {why}")
        self._implicit_step(state_in, state_out, wind, dt)
        if self.return_to_modal and self.modal is not None:
            self._maybe_return(state_out)

    def _implicit_step(self, state_in: Any, state_out: Any, wind: Any, dt: float) -> None:
        h = self.implicit.suggested_step()
        n = max(1, int(math.ceil(dt / h - 1e-9))) if math.isfinite(h) and h > 0 else 1
        sub = dt / n
        src = state_in
        for i in range(n):
            self.implicit.step(src, state_out, wind, sub)
            src = state_out
        state_out.time = float(state_in.time) + dt

    def _maybe_return(self, state: Any) -> None:
        t = float(state.time)
        if not self._settled(state):
            self._calm_since = None
            return
        if self._calm_since is None:
            self._calm_since = t
            return
        if t - self._calm_since < self.settle_time - 1e-9:
            return
        # the part of the state outside the kept modes must be small (no visible jump)
        q, qd = self.modal.modal_coordinates(state)
        shape = self.modal._phi.T @ q
        u = (np.asarray(state.position) - self.modal._rest).reshape(-1)
        drop = float(np.max(np.linalg.norm((u - shape).reshape(-1, 3), axis=1)))
        if not drop <= self.return_tolerance:
            return
        self.mode = "modal"
        self.modal.reset(state)
        self._calm_since = None
        self._begin("modal", t, f"settled for {self.settle_time:.3g} s within {100 * self.return_fraction:.3g} % "
                                f"of the tolerances (modal projection drops {1000 * drop:.3g} mm)")


