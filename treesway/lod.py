"""Level of detail from the scene: the cheapest node placement and sway method meeting a tolerance in metres.

:func:`choose_lod` takes a skeleton (or a NodeTree: its skeleton), a material, the frame rate, the
bake's duration and a tolerance (in metres, or a
camera distance and a pixel tolerance, :func:`pixel_tolerance_to_metres`), and tries candidate
node placements from coarse to fine, each with the reduced modal method (Nyquist cutoff of the
frame rate) and the full node model (implicit integrator at the frame step). Each candidate is run
under the scene's wind for a short trial and compared, on every skeleton point
(:func:`point_displacement`), with a reference: the finest placement run by the full node model
at a small step. Among the candidates whose worst-case point error stays within the tolerance,
each method's coarsest placement is taken (cost grows with nodes) and the method with the least
total cost for the bake wins: its measured set-up time (model and integrator; the modal method's
eigen-solve) plus its measured wall time per simulated second times the bake's duration. A short
bake favours the cheap set-up (implicit), a long one the cheap step (modal); :class:`LodChoice` says what was chosen and why,
and lists every candidate. :func:`lod_trials` runs the trials once, :meth:`LodTrials.choose`
then picks for any tolerance.

Twigs that ride rigidly: a twig (sub-branch) of length L and base radius r behaves like a
cantilever with first frequency ``f = 1.8751^2 / (2 pi L^2) * (r / 2) * sqrt(E / rho)``. If that
lies above ``twig_frequency_factor`` times the frame rate's Nyquist frequency, the twig's own sway
cannot be shown at that frame rate, so it need not carry nodes: it rides on its parent. Solving for
L gives the placement's ``twig_length_cutoff`` (:func:`twig_length_cutoff`), passed to every
candidate placement.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from growth.nodes import NodePlacement, NodeTree, place_nodes
from growth.skeleton import TreeSkeleton
from sway.integrate import IntegratorImplicit, simulate
from sway.material import Material
from sway.modal import IntegratorModal
from sway.model import SagFreeError, build_model
from sway.wind import WindTurbulent
from treesway.config import BakeSettings
from treesway.values import BadValueError, check_number

__all__ = [
    "LodCandidate",
    "LodChoice",
    "LodTrials",
    "choose_lod",
    "lod_trials",
    "pixel_tolerance_to_metres",
    "point_displacement",
    "twig_length_cutoff",
    "trajectory_error",
]

_BETA1 = 1.875104069


def pixel_tolerance_to_metres(
    camera_distance: float, pixel_tolerance: float, *, image_height: int = 1080, vertical_fov: float = math.radians(40.0)
) -> float:
    """The world length [m] one ``pixel_tolerance`` covers at ``camera_distance`` [m].

    A pinhole camera with vertical field of view ``vertical_fov`` [rad] and ``image_height`` pixels
    sees ``2 d tan(fov / 2)`` metres over the image height at distance ``d``.
    """
    camera_distance = check_number(camera_distance, "camera_distance", unit="m", minimum=0.0, strict=True)
    pixel_tolerance = check_number(pixel_tolerance, "pixel_tolerance", unit="px", minimum=0.0, strict=True)
    image_height = check_number(image_height, "image_height", unit="px", minimum=1, integer=True)
    vertical_fov = check_number(vertical_fov, "vertical_fov", unit="rad", minimum=0.0, maximum=math.pi, strict=True)
    if vertical_fov >= math.pi:
        raise BadValueError(f"vertical_fov must be < pi rad, got {vertical_fov!r}")
    return 2.0 * camera_distance * math.tan(0.5 * vertical_fov) / image_height * pixel_tolerance


def twig_length_cutoff(
    twig_radius: float, material: Material, frame_rate: float, *, twig_frequency_factor: float = 4.0
) -> float:
    """Twig length [m] below which a twig's first frequency exceeds ``factor * frame_rate / 2``.

    Args:
        twig_radius: a representative twig base radius [m].
        material: E and rho of the wood.
        frame_rate: frames per second [1/s].
        twig_frequency_factor: how far above the Nyquist frequency a twig's own first frequency must
            lie for it to ride rigidly (>= 1).
    """
    twig_radius = check_number(twig_radius, "twig_radius", unit="m", minimum=0.0, strict=True)
    frame_rate = check_number(frame_rate, "frame_rate", unit="1/s", minimum=0.0, strict=True)
    twig_frequency_factor = check_number(twig_frequency_factor, "twig_frequency_factor", minimum=1.0)
    f_limit = twig_frequency_factor * 0.5 * frame_rate
    c = _BETA1**2 / (2.0 * math.pi) * 0.5 * twig_radius * material.wave_speed  # f = c / L^2
    return math.sqrt(c / f_limit)


def _rotate_minimal(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` by the shortest-arc rotations taking unit ``a`` onto unit ``b``; all (..., 3)."""
    c = np.sum(a * b, axis=-1, keepdims=True)
    w = np.cross(a, b)
    # Rodrigues for the minimal rotation: v' = c v + w x v + (w . v) / (1 + c) w
    return c * v + np.cross(w, v) + (np.sum(w * v, axis=-1, keepdims=True) / np.maximum(1.0 + c, 1e-12)) * w


def point_displacement(node_tree: NodeTree, frame_position: np.ndarray) -> np.ndarray:
    """Displacement of every skeleton point [m], shape (frame_count, point_count, 3).

    A point riding on node segment ``parent[n] -> n`` moves rigidly with it: it keeps its offset
    from the parent node, turned by the minimal rotation of the segment's direction (roll about the
    segment is not tracked). Points on the root (``point_node == 0``) do not move.

    Args:
        node_tree: the tree.
        frame_position: node positions [m], shape (frame_count, node_count, 3).
    """
    x = np.asarray(frame_position, dtype=float)
    if x.ndim != 3 or x.shape[1:] != (node_tree.node_count, 3):
        raise ValueError(f"frame_position must have shape (F, {node_tree.node_count}, 3), got {x.shape}")
    sk = node_tree.skeleton
    seg = node_tree.point_node
    on_root = seg == 0
    seg_safe = np.where(on_root, 1, seg)
    par = node_tree.node_parent[seg_safe]
    rest = node_tree.node_position
    d0 = rest[seg_safe] - rest[par]
    d0 /= np.linalg.norm(d0, axis=1, keepdims=True)
    offset = sk.point_position - rest[par]
    d = x[:, seg_safe] - x[:, par]
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    moved = x[:, par] + _rotate_minimal(np.broadcast_to(d0, d.shape), d, np.broadcast_to(offset, d.shape))
    out = moved - sk.point_position[None]
    out[:, on_root] = 0.0
    return out


def trajectory_error(displacement: np.ndarray, reference: np.ndarray) -> tuple[float, float, float]:
    """Compare point trajectories.

    Args:
        displacement, reference: [m], shape (frame_count, point_count, 3).

    Returns:
        ``(rms_error, max_error, rms_amplitude)`` [m]: RMS over frames and points of the distance
        to the reference, its maximum, and the reference's RMS displacement (the sway amplitude).
    """
    if displacement.shape != reference.shape:
        raise ValueError(f"shapes differ: {displacement.shape} vs {reference.shape}")
    dist = np.linalg.norm(displacement - reference, axis=2)
    amp = np.linalg.norm(reference, axis=2)
    return float(np.sqrt(np.mean(dist**2))), float(dist.max()), float(np.sqrt(np.mean(amp**2)))


@dataclass(frozen=True)
class LodCandidate:
    """One tried combination of placement and method.

    Attributes:
        placement: the NodePlacement used.
        node_count: nodes it placed.
        method: ``"modal"`` or ``"implicit"``.
        mode_count: modes kept (modal only, else None).
        max_error: worst distance of any skeleton point from the reference over the trial [m].
        rms_error: RMS of that distance [m].
        wall_per_second: measured wall time per simulated second of the trial run [s/s].
        setup_seconds: wall time to build the model and integrator [s].
        meets: True when ``max_error <= tolerance``.
    """

    placement: NodePlacement
    node_count: int
    method: str
    mode_count: int | None
    max_error: float
    rms_error: float
    wall_per_second: float
    setup_seconds: float
    meets: bool

    def total_seconds(self, duration: float) -> float:
        """Estimated wall time of a bake of ``duration`` simulated seconds [s]: set-up + per-second cost."""
        return self.setup_seconds + self.wall_per_second * duration


@dataclass(frozen=True)
class LodChoice:
    """What :func:`choose_lod` chose and why.

    Attributes:
        candidate: the winning LodCandidate (None when none met the tolerance).
        node_tree: the NodeTree of the winning placement (None when none met it).
        integrator: ``"modal"`` or ``"implicit"``; integrator_options: options for ``simulate``.
        tolerance: [m]; frame_rate: [1/s]; twig_length_cutoff: [m] used for every placement.
        duration: the bake's simulated time [s] the costs were totalled for.
        fallbacks: the other methods' best candidates meeting the tolerance, cheapest first: what a
            bake runs instead when the chosen method diverges later than the trial could see.
        reference_node_count: nodes of the reference run.
        sway_amplitude: RMS point displacement of the reference [m] (how much there is to see).
        candidates: every candidate tried, cheapest first.
        reasons: lines saying why.
    """

    candidate: LodCandidate | None
    node_tree: NodeTree | None
    integrator: str | None
    integrator_options: dict
    tolerance: float
    frame_rate: float
    twig_length_cutoff: float
    reference_node_count: int
    sway_amplitude: float
    candidates: list[LodCandidate] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    duration: float = BakeSettings.duration
    fallbacks: list[LodCandidate] = field(default_factory=list)

    def fallback(self, candidate: LodCandidate, skeleton: TreeSkeleton | None = None) -> tuple[NodeTree, str, dict]:
        """(node tree, integrator, options) of a fallback candidate (its nodes placed on the chosen tree's skeleton)."""
        sk = skeleton if skeleton is not None else self.node_tree.skeleton
        options = {"frame_rate": float(self.frame_rate)} if candidate.method == "modal" else {}
        return place_nodes(sk, candidate.placement), candidate.method, options

    @property
    def ok(self) -> bool:
        return self.candidate is not None

    def describe(self) -> str:
        """The choice and the candidate table, as text."""
        lines = list(self.reasons)
        lines.append(f"{'nodes':>6} {'method':>8} {'modes':>5} {'max err [m]':>12} {'wall/s':>9} {'setup s':>8} "
                     f"{f'total s ({self.duration:g} s)':>16}  ok")
        for c in self.candidates:
            lines.append(
                f"{c.node_count:6d} {c.method:>8} {c.mode_count if c.mode_count is not None else '-':>5} "
                f"{c.max_error:12.3g} {c.wall_per_second:9.3g} {c.setup_seconds:8.3g} "
                f"{c.total_seconds(self.duration):16.3g}  {'yes' if c.meets else 'no'}"
            )
        return "\n".join(lines)


def _cost_bucket(seconds: float) -> int:
    """Measured cost quantised to steps of 25 % (ties are broken by node count)."""
    return int(math.floor(math.log(max(seconds, 1e-12)) / math.log(1.25)))


def _run(model: Any, integrator: Any, wind: Any, duration: float, frame_rate: float, dt: float | None):
    motion = simulate(model, wind, integrator=integrator, duration=duration, frame_rate=frame_rate, dt=dt)
    return motion, float(motion.settings.get("wall_time", math.nan))


@dataclass(frozen=True, eq=False)
class LodTrials:
    """The reference run and every candidate's trial, from which :meth:`choose` picks for a tolerance.

    Attributes:
        frame_rate: [1/s]; twig_length_cutoff: [m] used by every candidate placement.
        reference_tree: the reference NodeTree; reference_displacement: its skeleton-point
            displacements [m], shape (frame_count, point_count, 3).
        sway_amplitude: RMS point displacement of the reference [m].
        candidates: every candidate that ran (tolerance not yet applied: ``meets`` is False).
        skeleton: the skeleton (to re-place the winner's nodes).
        notes: lines describing the set-up.
    """

    frame_rate: float
    twig_length_cutoff: float
    reference_tree: NodeTree
    reference_displacement: np.ndarray
    sway_amplitude: float
    candidates: list[LodCandidate]
    skeleton: TreeSkeleton
    notes: list[str]

    def choose(self, tolerance: float, *, duration: float = BakeSettings.duration) -> LodChoice:
        """The cheapest candidate for a bake of ``duration`` [s] whose worst point error is within ``tolerance`` [m].

        Within one method the cost grows with the node count, so each method's candidate is its
        coarsest placement that meets the tolerance; between methods the total cost of the bake
        decides: measured set-up time + measured wall time per simulated second x ``duration``
        (in 25 % steps, ties to fewer nodes: timer noise must not pick a finer tree).
        """
        tolerance = check_number(tolerance, "tolerance", unit="m", minimum=0.0, strict=True)
        duration = check_number(duration, "duration", unit="s", minimum=0.0, strict=True)
        cands = [dataclasses.replace(c, meets=c.max_error <= tolerance) for c in self.candidates]
        cands.sort(key=lambda c: (c.method, c.node_count))
        reasons = [f"tolerance {tolerance:.3g} m at {self.frame_rate:g} frames/s (modal cutoff = Nyquist "
                   f"{0.5 * self.frame_rate:g} Hz)", *self.notes]
        per_method: dict[str, LodCandidate] = {}
        for c in cands:
            if c.meets and c.method not in per_method:
                per_method[c.method] = c
        if not per_method:
            best = min(cands, key=lambda c: c.max_error) if cands else None
            reasons.append(
                "no candidate met the tolerance"
                + (f" (best: {best.node_count} nodes, {best.method}, max error {best.max_error:.3g} m); "
                   f"use finer segment lengths or a looser tolerance" if best else "")
            )
            return LodChoice(None, None, None, {}, float(tolerance), self.frame_rate, self.twig_length_cutoff,
                             self.reference_tree.node_count, self.sway_amplitude, cands, reasons, duration)
        win = min(per_method.values(), key=lambda c: (_cost_bucket(c.total_seconds(duration)), c.node_count,
                                                     c.total_seconds(duration)))
        for method, c in sorted(per_method.items()):
            reasons.append(f"{method}: coarsest placement meeting it has {c.node_count} nodes "
                           f"(max error {c.max_error:.3g} m; set-up {c.setup_seconds:.3g} s + "
                           f"{c.wall_per_second:.3g} s per simulated s x {duration:g} s = "
                           f"{c.total_seconds(duration):.3g} s)")
        coarser = [c for c in cands if c.method == win.method and c.node_count < win.node_count]
        reasons.append(
            f"chosen: {win.node_count} nodes (max_segment_length {win.placement.max_segment_length:.3g} m), "
            f"{win.method}" + (f" with {win.mode_count} modes" if win.mode_count is not None else " at the frame step")
            + f": max error {win.max_error:.3g} m <= {tolerance:.3g} m, the least total cost for a {duration:g} s bake"
            + (f"; {len(coarser)} coarser placement(s) miss the tolerance" if coarser else "")
        )
        tree = place_nodes(self.skeleton, win.placement)
        options = {"frame_rate": float(self.frame_rate)} if win.method == "modal" else {}
        fallbacks = sorted((c for c in per_method.values() if c is not win),
                           key=lambda c: (_cost_bucket(c.total_seconds(duration)), c.node_count))
        return LodChoice(win, tree, win.method, options, float(tolerance), self.frame_rate, self.twig_length_cutoff,
                         self.reference_tree.node_count, self.sway_amplitude, cands, reasons, duration, fallbacks)


def lod_trials(
    skeleton: TreeSkeleton,
    material: Material = Material(),
    *,
    frame_rate: float = BakeSettings.frame_rate,
    wind: Any = None,
    trial_duration: float = 3.0,
    segment_lengths: tuple[float, ...] | None = None,
    reference_segment_length: float | None = None,
    reference_dt: float | None = None,
    gravity: bool = BakeSettings.gravity,
    twig_frequency_factor: float = 4.0,
    methods: tuple[str, ...] = ("modal", "implicit"),
    progress: Callable[[str], None] | None = None,
) -> LodTrials:
    """Run the reference and every candidate (placement x method) for a short trial.

    Args: see :func:`choose_lod`.
    """
    skeleton = _skeleton_of(skeleton)
    frame_rate = check_number(frame_rate, "frame_rate", unit="1/s", minimum=0.0, strict=True)
    trial_duration = check_number(trial_duration, "trial_duration", unit="s", minimum=0.0, strict=True)
    bad = [m for m in methods if m not in ("modal", "implicit")]
    if bad or not methods:
        raise ValueError(f"methods must be a non-empty subset of ('modal', 'implicit'), got {methods!r}")
    say = progress or (lambda line: None)
    if wind is None:
        wind = WindTurbulent(seed=0)  # the default wind (sway.wind.DEFAULT_WIND_SPEED), as bake()'s
    size = float(np.linalg.norm(skeleton.point_position - skeleton.point_position[0], axis=1).max())
    if segment_lengths is None:
        segment_lengths = (size / 4.0, size / 8.0, size / 16.0)
    segment_lengths = tuple(sorted((float(s) for s in segment_lengths), reverse=True))
    for s in segment_lengths:
        check_number(s, "segment_lengths", unit="m", minimum=0.0, strict=True)
    if reference_segment_length is None:
        reference_segment_length = 0.5 * segment_lengths[-1]
    frame_dt = 1.0 / frame_rate
    if reference_dt is None:
        reference_dt = 0.1 * frame_dt

    # Twigs whose own sway is far above what the frames can show ride on their parents.
    tip_radius = float(np.percentile(skeleton.point_radius[skeleton.point_radius > 0], 5))
    twig_cut = twig_length_cutoff(tip_radius, material, frame_rate, twig_frequency_factor=twig_frequency_factor)
    notes = [
        f"twigs shorter than {twig_cut:.3g} m (radius {tip_radius:.3g} m: own first frequency above "
        f"{twig_frequency_factor:g} x Nyquist) ride rigidly on their parents",
    ]

    ref_tree = place_nodes(skeleton, NodePlacement(
        max_segment_length=reference_segment_length, max_chord_deviation=reference_segment_length / 10.0,
        twig_length_cutoff=min(twig_cut, size / 40.0)))
    ref_model = build_model(ref_tree, material, gravity=gravity)
    say(f"reference: {ref_tree.node_count} nodes, implicit at dt = {reference_dt:.3g} s")
    ref_motion, _ = _run(ref_model, "implicit", wind, trial_duration, frame_rate, reference_dt)
    if not ref_motion.ok:
        raise RuntimeError(f"the LOD reference run failed: {ref_motion.message}")
    ref_disp = point_displacement(ref_tree, ref_motion.frame_position)
    amplitude = trajectory_error(ref_disp, ref_disp)[2]
    notes.append(
        f"reference: {ref_tree.node_count} nodes, implicit integrator at dt = {reference_dt:.3g} s over "
        f"{trial_duration:g} s; RMS sway of the skeleton points {amplitude:.3g} m"
    )

    candidates: list[LodCandidate] = []
    for seg_len in segment_lengths:
        pl = NodePlacement(max_segment_length=seg_len, max_chord_deviation=seg_len / 10.0, twig_length_cutoff=twig_cut)
        tree = place_nodes(skeleton, pl)
        t0 = time.perf_counter()
        try:
            model = build_model(tree, material, gravity=gravity)
        except SagFreeError as exc:  # a placement too coarse to carry the tree's weight: not a candidate
            say(f"  {tree.node_count} nodes: no model ({exc})")
            notes.append(f"{tree.node_count} nodes (max_segment_length {seg_len:.3g} m): no model, the placement "
                         f"cannot carry the tree's weight")
            continue
        model_seconds = time.perf_counter() - t0
        for method in methods:
            t0 = time.perf_counter()
            if method == "modal":
                try:
                    integ = IntegratorModal(model, frame_rate=frame_rate)
                except ValueError as exc:
                    say(f"  {tree.node_count} nodes, modal: not possible ({exc})")
                    continue
                dt = None
                modes = integ.modes.mode_count
            else:
                integ = IntegratorImplicit(model)
                dt = frame_dt
                modes = None
            setup = model_seconds + time.perf_counter() - t0
            motion, wall = _run(model, integ, wind, trial_duration, frame_rate, dt)
            if not motion.ok:
                say(f"  {tree.node_count} nodes, {method}: diverged")
                continue
            rms, worst, _ = trajectory_error(point_displacement(tree, motion.frame_position), ref_disp)
            cand = LodCandidate(pl, tree.node_count, method, modes, worst, rms, wall / trial_duration, setup, False)
            candidates.append(cand)
            say(f"  {tree.node_count} nodes, {method}: max error {worst:.3g} m, {cand.wall_per_second:.3g} s per s")
    return LodTrials(float(frame_rate), twig_cut, ref_tree, ref_disp, amplitude, candidates, skeleton, notes)


def _skeleton_of(tree) -> TreeSkeleton:
    if isinstance(tree, NodeTree):
        return tree.skeleton
    if not isinstance(tree, TreeSkeleton):
        raise TypeError(f"skeleton must be a growth.skeleton.TreeSkeleton or a growth.nodes.NodeTree, got "
                        f"{type(tree).__name__}")
    return tree


def choose_lod(
    skeleton: TreeSkeleton | NodeTree,
    material: Material = Material(),
    *,
    frame_rate: float = BakeSettings.frame_rate,
    duration: float = BakeSettings.duration,
    tolerance: float | None = None,
    camera_distance: float | None = None,
    pixel_tolerance: float | None = None,
    wind: Any = None,
    trial_duration: float = 3.0,
    segment_lengths: tuple[float, ...] | None = None,
    reference_segment_length: float | None = None,
    reference_dt: float | None = None,
    gravity: bool = BakeSettings.gravity,
    twig_frequency_factor: float = 4.0,
    methods: tuple[str, ...] = ("modal", "implicit"),
    progress: Callable[[str], None] | None = None,
) -> LodChoice:
    """Choose the cheapest node placement and sway method whose trial error is within tolerance.

    Args:
        skeleton: the tree's fine skeleton, or a NodeTree (its skeleton is used: the placement is
            what is chosen).
        material: wood and air.
        frame_rate: frames per second of the scene [1/s]; sets the modal cutoff (Nyquist) and the
            twig cutoff.
        duration: the bake's simulated time [s] (default: ``BakeSettings.duration``, 4 s): the
            choice is the least total cost, set-up + per-second cost x duration.
        tolerance: largest acceptable distance of any skeleton point from the reference motion [m].
        camera_distance, pixel_tolerance: alternatively, the tolerance from the camera: metres
            covered by ``pixel_tolerance`` pixels at that distance (1080-pixel, 40-degree view).
        wind: the scene's wind (default: the default wind of bake() and the command line: turbulent,
            7 m/s mean (``sway.wind.DEFAULT_WIND_SPEED``), intensity 0.2, seed 0).
        trial_duration: simulated seconds of each trial run [s] (at most ``duration``). A trial
            shorter than the bake cannot see a run that diverges later: the bake then reports it.
        segment_lengths: candidate ``max_segment_length`` values [m] (default: tree size / (4, 8, 16)).
        reference_segment_length: the reference placement's ``max_segment_length`` [m] (default:
            half the finest candidate's).
        reference_dt: step of the reference run [s] (default: a tenth of the frame interval).
        gravity: model gravity (sag-free).
        twig_frequency_factor: see :func:`twig_length_cutoff`.
        methods: which methods to try (``"modal"``, ``"implicit"``).
        progress: optional callable receiving one line per stage.

    Returns:
        LodChoice (``ok`` False, with reasons, when no candidate met the tolerance).
    """
    if tolerance is None:
        if camera_distance is None or pixel_tolerance is None:
            raise ValueError("give tolerance [m], or both camera_distance [m] and pixel_tolerance [px]")
        tolerance = pixel_tolerance_to_metres(camera_distance, pixel_tolerance)
    tolerance = check_number(tolerance, "tolerance", unit="m", minimum=0.0, strict=True)
    duration = check_number(duration, "duration", unit="s", minimum=0.0, strict=True)
    trial_duration = min(check_number(trial_duration, "trial_duration", unit="s", minimum=0.0, strict=True), duration)
    trials = lod_trials(
        skeleton, material, frame_rate=frame_rate, wind=wind, trial_duration=trial_duration,
        segment_lengths=segment_lengths, reference_segment_length=reference_segment_length,
        reference_dt=reference_dt, gravity=gravity, twig_frequency_factor=twig_frequency_factor,
        methods=methods, progress=progress)
    return trials.choose(tolerance, duration=duration)
