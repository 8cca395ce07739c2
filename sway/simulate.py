""":func:`simulate`: run an integrator over frames, with wind, external forces, contact and checks."""

from __future__ import annotations

import dataclasses
import math
import time as _time
from typing import Any, Callable

import numpy as np

from sway.forces import check_forces, force_name
from sway.motion import Motion, SwayStatus
from sway.wind import Wind
from sway.integrators.base import Integrator, _check_model
from sway.integrators.implicit import ImplicitMethod
from sway.registry import integrator_class


__all__ = ["simulate"]




def _finite_number(name: str, value: Any, *, positive: bool = False, allow_zero: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"simulate {name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"simulate {name} must be finite, got {value!r}")
    if v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"simulate {name} must be {'> 0' if not allow_zero else '>= 0'}, got {value!r}")
    return v


def _plain(value: Any) -> Any:
    """JSON-friendly copy: enums to values, inf/nan to None, arrays/tuples to lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if hasattr(value, "value") and hasattr(type(value), "__members__"):
        return value.value
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (str, int, bool)) or value is None:
        return value
    if dataclasses.is_dataclass(value):
        return _plain(dataclasses.asdict(value))
    return str(value)


def _model_settings(model: Any) -> dict:
    out = {}
    for key in ("reading", "axial", "gravity", "axial_softening", "inextensible"):
        if hasattr(model, key):
            out[key] = _plain(getattr(model, key))
    out["node_count"] = int(model.node_count)
    return out


def _new_state(time: float, position: np.ndarray, velocity: np.ndarray) -> Any:
    from sway.state import SwayState

    return SwayState(time=float(time), position=np.array(position, dtype=np.float64),
                     velocity=np.array(velocity, dtype=np.float64))


def _segment_stretch(model: Any, position: np.ndarray) -> np.ndarray:
    """|l - l0| / l0 of the segment ending at each node (0 for the root), (N,)."""
    tree = model.node_tree
    parent = tree.node_parent
    rest = np.asarray(tree.segment_length)
    out = np.zeros(tree.node_count)
    seg = position[1:] - position[parent[1:]]
    out[1:] = np.abs(np.linalg.norm(seg, axis=1) - rest[1:]) / rest[1:]
    return out


def _stretch_function(model: Any) -> Callable[[np.ndarray], float]:
    """The per-frame stretch check ``x -> max |l - l0| / l0``: ``model.max_stretch`` itself, except
    for a :class:`sway.model.SwayModel`, whose formula is evaluated here with its constant parts
    (parent index, grown segment lengths) taken once per run instead of once per frame."""
    from sway.model import SwayModel  # sway.model does not import this module: no cycle

    method = getattr(type(model), "max_stretch", None)
    if method is None:
        return lambda x: float(_segment_stretch(model, x).max())
    if method is not SwayModel.max_stretch:
        return lambda x: float(model.max_stretch(x))
    parent = np.ascontiguousarray(model.node_tree.node_parent[1:], dtype=np.int64)
    l0 = np.array(model.node_tree.segment_length[1:], dtype=np.float64)

    def stretch(x: np.ndarray) -> float:
        d = x[1:] - x.take(parent, axis=0)
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        return float(np.max(np.abs(length - l0) / l0)) if l0.size else 0.0

    return stretch


def _takes_frame_rate(cls: type) -> bool:
    import inspect

    try:
        return "frame_rate" in inspect.signature(cls).parameters
    except (TypeError, ValueError):
        return False


def simulate(
    model: Any,
    wind: Wind,
    *,
    integrator: str | type | Integrator = "auto",
    integrator_options: dict | None = None,
    duration: float,
    frame_rate: float = 24.0,
    dt: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    start_state: Any = None,
    stretch_limit: float = 0.5,
    max_stretch: float = 0.05,
    speed_limit: float | None = None,
    wind_sampling: str = "step",
    forces: Any = None,
    crossing_report: bool = True,
    contact: Any = True,
) -> Motion:
    """Simulate ``model`` in ``wind`` for ``duration`` seconds and return its Motion.

    Frames are recorded at exactly ``start + i / frame_rate`` for ``i = 0 .. floor(duration *
    frame_rate)``. Each frame interval is split into an integer number of equal substeps: with
    ``dt=None`` the step is ``min(frame interval, integrator.stable_step())`` rounded down so an
    integer number fits a frame; with a given ``dt`` the step is the largest that is ``<= dt`` and
    fits a frame an integer number of times.

    The run stops, and a Motion with status DIVERGED is returned (never raised), when after any
    substep a velocity is not finite or a node moves faster than ``speed_limit`` (runaway energy),
    or at a frame a position is not finite or a segment is stretched by more than ``stretch_limit``.
    A run whose largest segment stretch passes ``max_stretch`` (default 5 %, far above what any
    integrator's default gives in ordinary wind) stops likewise with status STRETCHED: the bones
    would visibly lengthen. Such a Motion keeps only the finite frames before the failure, with
    ``fail_time``, ``fail_node`` and a message saying when, where and what to try. Every Motion
    carries the run's largest stretch (``max_stretch``) and, in ``settings["methods"]``, which
    method ran when (``auto`` switches; see :mod:`sway.auto`).

    Args:
        model: the SwayModel.
        wind: a wind (``sway.wind``).
        integrator: a registered name (``"auto"``, the default: the modal method while the motion
            stays linear, the implicit node model after; ``"implicit"``, ``"modal"``,
            ``"symplectic-euler"``, ``"verlet"``, ...), an integrator class, or a built integrator
            for this model. A name or class whose constructor takes ``frame_rate`` (modal, auto)
            gets this run's unless ``integrator_options`` give one.
        integrator_options: keyword options of the integrator's constructor (name or class only).
        duration: simulated time [s], >= 0.
        frame_rate: frames per second [1/s], > 0.
        dt: the step [s] (> 0), or None for automatic substepping.
        progress: optional ``progress(frames_done, frames_total)`` called after every frame.
        start_state: a SwayState to start from (default ``model.rest_state()``).
        stretch_limit: relative segment stretch |l - l0| / l0 taken as divergence (> 0; at least
            ``max_stretch``).
        max_stretch: largest relative segment stretch a usable run may reach (> 0, default 0.05);
            beyond it the run stops with status STRETCHED (``float("inf")``: never).
        speed_limit: largest node speed tolerated [m/s]; default ``max(100, 20 * wind.max_speed())``.
        wind_sampling: ``"step"`` (default) evaluates the wind at every substep where the nodes
            are; ``"frame"`` evaluates it at each frame's start and end times at the positions of
            the frame's start and interpolates linearly in time in between (much cheaper for
            :class:`~sway.wind.WindTurbulent` with many substeps; drops wind content above the
            frames' Nyquist frequency).
        forces: extra node forces for this run (:mod:`sway.forces`: objects with
            ``force(time, position, velocity) -> (N, 3)`` [N], optionally ``jacobian`` and
            ``state_dependent``), e.g. :class:`sway.forces.TimeForce` (a push) or
            :class:`sway.forces.SpringForce` (a rope). They are handed to the integrator
            (``integrator.set_forces``); a built integrator that already has forces cannot take
            more here. Each force's ``reset()``, if any, is called before the first step.
        crossing_report: detect branch crossings at every frame (:mod:`sway.contact`) and record
            them on the Motion (``frame_crossing_count`` ...); False leaves those fields None.
        contact: branch contact (:class:`sway.contact_force.BranchContact`, a node force added to
            ``forces``): True (default) builds one with default options, a dict gives its options
            (``stiffness_scale``, ``damping_ratio``, ``friction``, ``skin``, ``rest_clearance``), a built
            BranchContact is used as it is, False switches contact off. It is told the run's step.
            The modal integrator gets no contact force (its state forces lag a step: a stiff contact
            would be unstable); it reports the crossings only (``integrator="auto"`` switches to the
            full model when contacts push).

    Returns:
        The Motion; ``settings`` records the model reading, integrator, step, wind and material.

    Raises:
        ValueError / TypeError: bad arguments (named in the message).
    """
    _check_model(model)
    if not isinstance(wind, Wind) and not callable(getattr(wind, "velocity", None)):
        raise TypeError(f"simulate wind must be a wind with velocity(time, position), got {wind!r}")
    duration = _finite_number("duration", duration)
    frame_rate = _finite_number("frame_rate", frame_rate, allow_zero=False)
    if dt is not None:
        dt = _finite_number("dt", dt, allow_zero=False)
    stretch_limit = _finite_number("stretch_limit", stretch_limit, allow_zero=False)
    if isinstance(max_stretch, bool) or not isinstance(max_stretch, (int, float, np.integer, np.floating)) \
            or not max_stretch > 0:
        raise ValueError(f"simulate max_stretch must be a number > 0 (or inf), got {max_stretch!r}")
    max_stretch_limit = float(max_stretch)
    stretch_limit = max(stretch_limit, max_stretch_limit) if math.isfinite(max_stretch_limit) else math.inf
    if speed_limit is None:
        speed_limit = max(100.0, 20.0 * float(getattr(wind, "max_speed", lambda: 0.0)()))
    speed_limit = _finite_number("speed_limit", speed_limit, allow_zero=False)
    if wind_sampling not in ("step", "frame"):
        raise ValueError(f"simulate wind_sampling must be 'step' or 'frame', got {wind_sampling!r}")
    if progress is not None and not callable(progress):
        raise TypeError(f"simulate progress must be callable(frames_done, frames_total), got {progress!r}")
    if not isinstance(crossing_report, (bool, np.bool_)):
        raise TypeError(f"simulate crossing_report must be a bool, got {crossing_report!r}")

    # the integrator
    if isinstance(integrator, (str, type)):
        cls = integrator_class(integrator) if isinstance(integrator, str) else integrator
        options = dict(integrator_options or {})
        if "frame_rate" not in options and _takes_frame_rate(cls):
            options["frame_rate"] = frame_rate
        integ = cls(model, **options)
    elif callable(getattr(integrator, "step", None)):
        if integrator_options:
            raise ValueError("simulate integrator_options apply to an integrator name or class, not a built integrator")
        if getattr(integrator, "model", model) is not model:
            raise ValueError("simulate integrator was built for another model")
        integ = integrator
    else:
        raise TypeError(f"simulate integrator must be a name, an integrator class or an integrator, got {integrator!r}")
    integ_name = getattr(integ, "name", type(integ).__name__)
    extra = check_forces(forces, int(model.node_count), where="simulate forces")
    if extra:
        if getattr(integ, "forces", ()):
            raise ValueError("simulate forces: the integrator already has forces; give them in one place")
        if not callable(getattr(integ, "set_forces", None)):
            raise TypeError(f"simulate forces: integrator {integ_name!r} takes no extra node forces (no set_forces)")
        integ.set_forces(extra)
    contact_force, contact_note = _contact_force(model, integ, contact)
    if contact_force is not None:
        integ.set_forces(tuple(getattr(integ, "forces", ()) or ()) + (contact_force,))
    run_forces = tuple(getattr(integ, "forces", ()) or ())
    for f in run_forces:
        if callable(getattr(f, "reset", None)):
            f.reset()

    # the start state
    n = int(model.node_count)
    if start_state is None:
        start_state = model.rest_state()
    pos0 = np.asarray(start_state.position, dtype=np.float64)
    vel0 = np.asarray(start_state.velocity, dtype=np.float64)
    if pos0.shape != (n, 3) or vel0.shape != (n, 3):
        raise ValueError(f"simulate start_state must hold ({n}, 3) position and velocity, got {pos0.shape}, {vel0.shape}")
    if not (np.all(np.isfinite(pos0)) and np.all(np.isfinite(vel0))):
        raise ValueError("simulate start_state holds non-finite values")
    t_start = float(start_state.time)
    state_a = _new_state(t_start, pos0, vel0)
    state_b = _new_state(t_start, pos0, vel0)

    # the step
    frame_interval = 1.0 / frame_rate
    frame_total = int(math.floor(duration * frame_rate + 1e-9)) + 1
    stable = float(integ.stable_step()) if dt is None else math.nan
    suggested = float(integ.suggested_step()) if dt is None and hasattr(integ, "suggested_step") else stable
    target = dt if dt is not None else min(frame_interval, stable, suggested)
    if not target > 0:
        raise ValueError(f"simulate: the integrator's stable step is {target!r} s; give dt explicitly")
    substeps = max(1, int(math.ceil(frame_interval / target - 1e-9)))
    h = frame_interval / substeps
    _tell_contact_step(run_forces, integ, h)

    settings = {
        "model": _model_settings(model),
        "integrator": _plain(integ.to_dict() if hasattr(integ, "to_dict") else {"name": integ_name}),
        "dt": h,
        "substeps_per_frame": substeps,
        "stable_step": _plain(stable) if dt is None else None,
        "suggested_step": _plain(suggested) if dt is None else None,
        "frame_rate": frame_rate,
        "duration": duration,
        "wind": _plain(wind.to_dict()) if hasattr(wind, "to_dict") else str(wind),
        "wind_description": wind.describe() if hasattr(wind, "describe") else str(wind),
        "material": _plain(getattr(model, "material", None)),
        "wind_sampling": wind_sampling,
        "contact": contact_note,
        "max_stretch_limit": max_stretch_limit if math.isfinite(max_stretch_limit) else None,
    }
    if run_forces:
        settings["forces"] = [_plain(f.to_dict()) if callable(getattr(f, "to_dict", None)) else {"name": force_name(f)}
                              for f in run_forces]

    if hasattr(integ, "reset"):
        integ.reset(state_a)
    frames = np.empty((frame_total, n, 3))
    frames[0] = pos0
    stretch_of = _stretch_function(model)
    max_stretch = float(model.max_stretch(pos0)) if hasattr(model, "max_stretch") else 0.0
    report = _crossing_report(model, frame_total, getattr(contact_force, "capsules", None)) if crossing_report else None
    if report is not None:
        report.record(0, t_start, pos0)
    if progress is not None:
        progress(1, frame_total)
    failure: tuple[float, int, int, str] | None = None
    done = 1
    started = _time.perf_counter()
    step_wind = wind
    # a diverging run overflows before the checks below catch it: those are reported in the status,
    # not as numpy warnings
    with np.errstate(over="ignore", invalid="ignore"):
        for f in range(1, frame_total):
            if wind_sampling == "frame":
                step_wind = _WindFrameSampled(wind, t_start + (f - 1) / frame_rate, t_start + f / frame_rate,
                                              state_a.position)
            for s in range(substeps):
                integ.step(state_a, state_b, step_wind, h)
                state_a, state_b = state_b, state_a
                v = state_a.velocity
                vmax = max(float(v.max()), -float(v.min()))
                if not vmax <= speed_limit:  # also catches NaN
                    speed = np.linalg.norm(v, axis=1)
                    bad = ~np.isfinite(speed)
                    node = int(np.flatnonzero(bad)[0]) if bad.any() else int(np.argmax(speed))
                    what = (f"its velocity is not finite" if bad.any()
                            else f"it moves at {speed[node]:.3g} m/s (speed limit {speed_limit:.3g} m/s)")
                    failure = (float(state_a.time), f, node, what)
                    break
            if failure is not None:
                break
            state_a.time = t_start + f / frame_rate  # keep frame times exact
            x = state_a.position
            if not np.all(np.isfinite(x)):
                node = int(np.flatnonzero(~np.isfinite(x).all(axis=1))[0])
                failure = (float(state_a.time), f, node, "its position is not finite")
                break
            stretch = stretch_of(x)
            if not stretch <= stretch_limit:
                seg = _segment_stretch(model, x)
                node = int(np.argmax(seg))
                failure = (float(state_a.time), f, node,
                           f"the segment ending at it is stretched by {100 * seg[node]:.3g} % (limit {100 * stretch_limit:.3g} %)")
                break
            if not stretch <= max_stretch_limit:
                seg = _segment_stretch(model, x)
                node = int(np.argmax(seg))
                failure = (float(state_a.time), f, node, f"STRETCHED {100 * seg[node]:.3g}")
                max_stretch = max(max_stretch, stretch)
                break
            max_stretch = max(max_stretch, stretch)
            frames[f] = x
            if report is not None:
                report.record(f, state_a.time, x)
            done = f + 1
            if progress is not None:
                progress(done, frame_total)
    settings["wall_time"] = _time.perf_counter() - started
    t_end = float(state_a.time) if failure is None else failure[0]
    log = getattr(integ, "method_log", None)
    settings["methods"] = (_plain(log(t_end)) if callable(log)
                           else [{"method": integ_name, "start": t_start, "end": t_end, "reason": "chosen"}])
    if hasattr(integ, "split_steps"):
        settings["split_steps"] = int(integ.split_steps)

    frame_time = t_start + np.arange(done) / frame_rate
    crossing = report.fields(done) if report is not None else {}
    if failure is None:
        return Motion(node_tree=model.node_tree, frame_time=frame_time, frame_position=frames[:done],
                      frame_rate=frame_rate, status=SwayStatus.OK, max_stretch=max_stretch, settings=settings,
                      **crossing)
    fail_time, fail_frame, fail_node, what = failure
    if what.startswith("STRETCHED"):
        pct = what.split()[1]
        message = (f"simulation stopped at t = {fail_time:.6g} s (frame {fail_frame}): the segment ending at node "
                   f"{fail_node} is stretched by {pct} %, above the run's max_stretch of "
                   f"{100 * max_stretch_limit:.3g} % (its bones would visibly lengthen). Try: "
                   f"{_advice(model, integ, h, True, stretched_only=True)}; or allow it with a larger max_stretch "
                   f"(CLI: --max-stretch).")
        status = SwayStatus.STRETCHED
    else:
        message = (f"simulation diverged at t = {fail_time:.6g} s (while computing frame {fail_frame}) at node "
                   f"{fail_node}: {what}. Try: {_advice(model, integ, h, 'stretched' in what)}")
        status = SwayStatus.DIVERGED
    return Motion(node_tree=model.node_tree, frame_time=frame_time, frame_position=frames[:done],
                  frame_rate=frame_rate, status=status, message=message, fail_time=fail_time,
                  fail_node=fail_node, max_stretch=max_stretch, settings=settings, **crossing)


def _contact_force(model: Any, integ: Any, contact: Any) -> tuple[Any, str]:
    """The BranchContact ``simulate`` adds for ``contact`` (None for none) and a note for the settings."""
    if contact is False or contact is None:
        return None, "off"
    from growth.nodes import NodeTree
    from sway.forces.contact import BranchContact

    if not isinstance(getattr(model, "node_tree", None), NodeTree):
        return None, "off (the model has no NodeTree)"

    if any(isinstance(f, BranchContact) for f in (getattr(integ, "forces", ()) or ())):
        return None, "on (given in forces)"
    if isinstance(contact, BranchContact):
        if contact.model is not model:
            raise ValueError("simulate contact: the BranchContact was built for another model")
        built = contact
    elif contact is True or isinstance(contact, dict):
        from sway.integrators.modal import IntegratorModal

        if isinstance(integ, IntegratorModal):
            return None, "off (modal integrator: crossings reported only; integrator='auto' switches to the full model)"
        options = dict(contact) if isinstance(contact, dict) else {}
        try:
            built = BranchContact(model, **options)
        except TypeError as exc:
            raise ValueError(f"simulate contact: {exc}") from None
    else:
        raise TypeError(f"simulate contact must be True, False, a dict of BranchContact options or a BranchContact, "
                        f"got {contact!r}")
    if not callable(getattr(integ, "set_forces", None)):
        raise TypeError(f"simulate contact: integrator {getattr(integ, 'name', type(integ).__name__)!r} takes no "
                        "extra node forces (no set_forces); pass contact=False")
    return built, "on"


def _tell_contact_step(forces: tuple, integ: Any, h: float) -> None:
    """Give every BranchContact of the run the step and whether the method is explicit."""
    from sway.forces.contact import BranchContact

    for f in forces:
        if isinstance(f, BranchContact):
            f.set_step(h, explicit=bool(getattr(integ, "explicit", True)))


def _crossing_report(model: Any, frame_total: int, capsules: Any = None) -> Any:
    """The per-frame branch-crossing report of a run (``sway.contact``; on the contact's capsules
    when given), None for a model without a NodeTree."""
    tree = getattr(model, "node_tree", None)
    from growth.nodes import NodeTree

    if not isinstance(tree, NodeTree):
        return None
    from sway.forces.contact_detect import BranchCapsules, CrossingReport

    if capsules is None:  # the pairs left out are those a default contact leaves out (within its skin at rest)
        from sway.forces.contact import DEFAULT_SKIN

        capsules = BranchCapsules(tree, rest_position=getattr(model, "rest_position", None),
                                  rest_clearance=0.5 * DEFAULT_SKIN)
    return CrossingReport(capsules, frame_total)


class _WindFrameSampled(Wind):
    """A wind sampled at one frame's two ends (at fixed points) and interpolated linearly in time."""

    name = "frame-sampled"

    def __init__(self, wind: Wind, t0: float, t1: float, position: np.ndarray) -> None:
        self._t0 = t0
        self._span = t1 - t0
        x = np.array(position, dtype=np.float64)
        self._w0 = np.array(wind.velocity(t0, x), dtype=np.float64)
        self._dw = np.array(wind.velocity(t1, x), dtype=np.float64) - self._w0

    def velocity(self, time: float, position: np.ndarray) -> np.ndarray:
        s = min(max((float(time) - self._t0) / self._span, 0.0), 1.0)
        return self._w0 + s * self._dw


def _advice(model: Any, integ: Any, h: float, stretched: bool, *, stretched_only: bool = False) -> str:
    tips = []
    name = getattr(integ, "name", "")
    if name == "modal":
        tips.append("the full node model (integrator='implicit'), or integrator='auto', which leaves the modal "
                    "method for it where the motion leaves the modal method's linear range")
    elif getattr(integ, "explicit", True):
        try:
            limit = float(integ.stable_step())
            tips.append(f"a smaller step dt (this run used {h:.3g} s; the estimated stable step is {limit:.3g} s)")
        except Exception:  # the estimate is advice only; never let it hide the failure
            tips.append(f"a smaller step dt (this run used {h:.3g} s)")
        tips.append("the implicit integrator (integrator='implicit')")
    elif isinstance(getattr(integ, "method", None), ImplicitMethod) or name == "auto":
        tips.append(f"a smaller step dt (this run used {h:.3g} s) or the more strongly damped backward "
                    f"Euler scheme (integrator_options={{'method': 'backward-euler'}}"
                    f"{' in implicit_options' if name == 'auto' else ''})")
    else:
        tips.append(f"a smaller step dt (this run used {h:.3g} s) or the implicit integrator (integrator='implicit')")
    reading = getattr(model, "reading", None)
    if reading is not None and str(getattr(reading, "value", reading)).lower() == "literal":
        tips.append("the balanced model reading (reading='balanced'; the literal reading is unstable at rest)")
    axial = str(getattr(getattr(model, "axial", None), "value", getattr(model, "axial", None))).lower()
    if axial == "physical" and getattr(integ, "explicit", False) and not stretched_only:
        tips.append("the softened axial stiffness (build_model(axial='softened')), whose explicit step is set by "
                    "bending (its segments stretch)")
    if stretched and axial in ("softened", "inextensible"):
        tips.append("the physical axial stiffness (build_model(axial='physical'), the default), which keeps lengths")
    if stretched:
        tips.append("a stiffer material or a gentler wind (segments stretched)")
    return "; ".join(tips) + ("" if stretched_only else ".")
