"""Level of detail per tree of a forest, from the camera: the cheapest class whose predicted error stays under a pixel tolerance.

:func:`plan_lod` runs the single-tree trials of :mod:`treesway.lod` once per species (on a reference
tree: the species' lowest-index tree, in the scene's wind where it stands) and then, per tree,
turns the pixel tolerance into metres where the tree stands and takes the cheapest class whose
predicted error is under it. The classes, cheapest first, and their error bounds (the largest
distance, in pixels, between what the class shows and the tree's own full-detail motion):

- ``prototype``: the tree shows one of a few baked prototypes of its species (another tree's motion,
  with its own seeded time offset): bound = own sway + the prototype's sway (``|a - b| <= |a| + |b|``).
- ``static``: the tree does not move: bound = own sway.
- ``modal``: the reduced modal method on a coarse node placement, with a frequency cutoff (Nyquist of
  the layer's frame rate) and a frame-rate cutoff (every k-th frame; the viewer interpolates): bound =
  the trial's measured error (after interpolation to the scene's frames).
- ``full``: the full node model (implicit integrator at the frame step) on the coarsest placement that
  meets the tolerance, else the reference itself (finest placement, implicit at a small step: the
  error is zero by definition; this is the "full detail" the bound is measured against).

Because a prototype's bound (own + prototype sway) is never below a static tree's (own sway), a
prototype is only allowed where a static tree would be; it is chosen there because it costs no
per-tree work at all. So from near to far: full, modal, static, prototype (docs/forest-lod.md).

Every prediction scales the reference's measured metres to the tree by
``size factor x wind factor x safety``: the size factor is the species' largest size (over a few
grown samples) over the reference's size (sway and its errors grow about linearly with size for
trees of one shape), the wind factor the tree's wind strength over the reference's (the largest
0.5-s mean of ``|u|^2`` at its crown over the bake, against the reference's over its trial: drag
grows with ``|u|^2``), and the safety factor (default 2) covers what those two ratios do not (the
response is dynamic, the trees differ in shape). Metres become pixels by the camera's bound on the
tree's bounding sphere (:meth:`treesway.forest.camera.Camera.pixels_per_metre_bound`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from treesway.values import BadValueError, check_number

__all__ = ["LOD_KINDS", "LodOption", "SpeciesLod", "TreeLod", "option_work", "plan_lod", "species_lod"]

#: The level-of-detail classes, cheapest first.
LOD_KINDS = ("prototype", "static", "modal", "full")
#: Default safety factor on every predicted error (see the module docstring).
DEFAULT_SAFETY = 2.0
#: The reference ("full detail") steps at this fraction of the frame interval (implicit integrator).
DEFAULT_REFERENCE_STEP = 0.25
#: Longest trial [s] (a longer bake's extra wind is in the wind factor: the tree's strongest wind
#: over the whole bake against the reference's over its trial).
DEFAULT_TRIAL_DURATION = 3.0
#: Window of the running mean of |u|^2 that measures a tree's wind strength [s], and the rate it is
#: sampled at [1/s] (4 samples a window: the per-tree part of a plan is mostly this sampling).
WIND_WINDOW = 0.5
WIND_SAMPLE_RATE = 8.0


@dataclass(frozen=True)
class TreeLod:
    """The level of detail of one tree.

    Attributes:
        kind: ``"full"``, ``"modal"``, ``"prototype"`` or ``"static"``.
        settings_overrides: BakeSettings fields (and ``placement`` as a dict of NodePlacement fields)
            for this tree's bake: ``integrator``, ``integrator_options`` (the modal
            ``cutoff_frequency`` [Hz]), ``dt`` [s], ``frame_rate`` [1/s] (the frame-rate cutoff),
            ``placement`` (the node placement: the node budget). For a prototype instance: the
            prototype's bake (at the scene's frame rate). Empty for a static tree.
        prototype: for ``"prototype"``: the prototype's number within its species (0, 1, ...); the
            prototype is grown and baked from the species' lowest-index tree that uses it.
        time_offset: [s] a prototype instance shows the prototype's motion at stage time
            ``t + time_offset`` (a whole number of scene frames, >= 0).
        predicted_error_px: the bound of the class [px], <= ``tolerance_px``.
        distance: [m] from the camera to the centre of the tree's bounding sphere.
        tolerance_px: the pixel tolerance it was planned for.
        node_count: simulated nodes of its own bake (0 for a static tree or a prototype instance).
        node_steps: node count x integrator steps of its own bake (0: none).
        reason: one line saying why.
    """

    kind: str
    settings_overrides: dict = field(default_factory=dict)
    prototype: int | None = None
    time_offset: float = 0.0
    predicted_error_px: float = 0.0
    distance: float = 0.0
    tolerance_px: float = 0.5
    node_count: int = 0
    node_steps: int = 0
    reason: str = ""

    def to_dict(self) -> dict:
        """Plain data (JSON/USD friendly, camelCase keys)."""
        return {"kind": self.kind, "settingsOverrides": _plain(self.settings_overrides), "prototype": self.prototype,
                "timeOffset": float(self.time_offset), "predictedErrorPx": float(self.predicted_error_px),
                "distance": float(self.distance), "tolerancePx": float(self.tolerance_px),
                "nodeCount": int(self.node_count), "nodeSteps": int(self.node_steps), "reason": self.reason}


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclass(frozen=True)
class LodOption:
    """One simulated way to bake a tree of a species, measured in its trial.

    Attributes:
        kind: ``"modal"`` or ``"full"``.
        settings_overrides: as :attr:`TreeLod.settings_overrides`.
        error: the largest distance of any skeleton point from the reference over the trial [m]
            (the reference tree's own; 0 for the reference itself).
        seconds: measured: wall time of a bake of the scene's duration [s] (trial set-up + per-second cost),
            for the record only (timings vary from run to run; a plan must not).
        work: the deterministic cost the classes are ranked by (:func:`option_work`).
        node_count: nodes; steps_per_second: integrator steps per simulated second.
        rate_factor: the frame-rate cutoff k (the layer has every k-th scene frame).
        label: a short description.
    """

    kind: str
    settings_overrides: dict
    error: float
    seconds: float
    node_count: int
    steps_per_second: float
    rate_factor: int
    label: str
    work: float = 0.0


@dataclass(frozen=True, eq=False)
class SpeciesLod:
    """What one species' trials measured (:func:`species_lod`).

    Attributes:
        species: its name; source: its preset or rule file.
        reference_index: the scene index of the reference tree.
        size: [m] the reference tree's size (largest distance of a skeleton point from its root).
        size_factor: the largest sampled size of the species over ``size`` (>= 1).
        sphere_height: [m] height above the root of the bounding sphere's centre; sphere_radius: [m]
            its radius (largest over the samples).
        sway: [m] the reference's largest skeleton-point displacement over the trial.
        wind_strength: the reference's wind strength (largest 0.5-s mean of |u|^2 at its crown over the trial) [m^2/s^2].
        options: the simulated options, cheapest first (the last is the reference: error 0).
        trial_duration: [s]; frame_rate: [1/s] the scene's.
        notes: what the trials said.
    """

    species: str
    source: str
    reference_index: int
    size: float
    size_factor: float
    sphere_height: float
    sphere_radius: float
    sway: float
    wind_strength: float
    options: list[LodOption]
    trial_duration: float
    frame_rate: float
    notes: list[str]


#: Cost of one modal step relative to one implicit step of the same tree, and of the modal set-up
#: (eigen-solve) in implicit steps: measured on the 43-node sapling (tests/forest), modal 0.06-0.1 s and
#: implicit 0.7-0.9 s per simulated second at 24 steps/s, modal set-up 0.7 s (= ~20 implicit steps).
MODAL_STEP_WORK = 0.1
MODAL_SETUP_STEPS = 20.0


def option_work(kind: str, node_count: int, steps: int) -> float:
    """Deterministic cost of a bake [implicit node-steps]: ``nodes x steps`` for the node model,
    ``nodes x (MODAL_STEP_WORK x steps + MODAL_SETUP_STEPS)`` for the modal method.

    Ranking by measured wall time would make the plan (and so the stage and every layer's settings
    hash) depend on timer noise; this model keeps a plan reproducible, and its constants were measured.
    """
    if kind == "modal":
        return float(node_count) * (MODAL_STEP_WORK * steps + MODAL_SETUP_STEPS)
    return float(node_count) * steps


def _interp_frames(disp: np.ndarray, t_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of (F, P, 3) samples at ``t_src`` to times ``t_dst`` (held beyond the ends)."""
    idx = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, len(t_src) - 1)
    nxt = np.minimum(idx + 1, len(t_src) - 1)
    span = np.where(nxt > idx, t_src[nxt] - t_src[idx], 1.0)
    a = np.clip((t_dst - t_src[idx]) / span, 0.0, 1.0)[:, None, None]
    return (1.0 - a) * disp[idx] + a * disp[nxt]


def _placement_dict(placement) -> dict:
    """Every field (None too: an override replaces the scene's whole placement, as the trial ran it)."""
    return dict(dataclasses.asdict(placement))


def _tree_size(skeleton) -> tuple[float, float, float]:
    """(size, sphere centre height, sphere radius) [m] of a skeleton (root at the origin)."""
    p = skeleton.point_position - skeleton.point_position[0]
    size = float(np.linalg.norm(p, axis=1).max())
    zc = 0.5 * float(p[:, 2].min() + p[:, 2].max())
    radius = float(np.linalg.norm(p - np.array([0.0, 0.0, zc]), axis=1).max())
    return size, zc, radius


def _wind_strength(wind, points: np.ndarray, frame_rate: float, durations: Sequence[float]) -> np.ndarray:
    """Largest running mean (window WIND_WINDOW) of |u|^2 at each point (n, 3), for each duration; (len(durations), n).

    Sampled at ``min(frame_rate, WIND_SAMPLE_RATE)``.
    """
    frame_rate = min(float(frame_rate), WIND_SAMPLE_RATE)
    t_end = max(durations)
    times = np.arange(int(math.floor(t_end * frame_rate + 1e-9)) + 1) / frame_rate
    u2 = np.empty((times.size, points.shape[0]))
    for j, t in enumerate(times):
        u = np.asarray(wind.velocity(float(t), points))
        u2[j] = np.einsum("ij,ij->i", u, u)
    w = max(1, int(round(WIND_WINDOW * frame_rate)))
    c = np.concatenate([np.zeros((1, u2.shape[1])), np.cumsum(u2, axis=0)])
    out = []
    for d in durations:
        m = int(math.floor(d * frame_rate + 1e-9)) + 1
        k = min(w, m)
        means = (c[k:m + 1] - c[: m + 1 - k]) / k
        out.append(means.max(axis=0))
    return np.array(out)


def _crown_points(position: np.ndarray, height: float) -> np.ndarray:
    """Points on the tree's axis where its wind strength is measured: (2 n, 3) for positions (n, 3)."""
    a = position + np.array([0.0, 0.0, height])
    b = position + np.array([0.0, 0.0, 1.6 * height])
    return np.concatenate([a, b])


def species_lod(
    species: str,
    source: str,
    reference,
    samples: Sequence,
    wind,
    *,
    duration: float,
    frame_rate: float,
    settings=None,
    trial_duration: float | None = None,
    segment_lengths: tuple[float, ...] | None = None,
    reference_segment_length: float | None = None,
    reference_dt: float | None = None,
    rate_factors: tuple[int, ...] = (2, 3, 4),
    progress: Callable[[str], None] | None = None,
) -> SpeciesLod:
    """Run a species' trials once: the reference tree under the scene's wind where it stands.

    Args:
        species, source: the species' name and its preset or rule file.
        reference: the reference tree's placement (``.index .growth_seed .position .yaw``).
        samples: placements of a few more trees of the species whose size is measured (size factor).
        wind: the scene's wind (:func:`treesway.forest.wind.scene_wind`).
        duration, frame_rate: the scene's bake [s], [1/s].
        settings: the scene's BakeSettings (steps, material, placement, gravity); default BakeSettings().
        trial_duration: [s] (default: ``duration``, at most :data:`DEFAULT_TRIAL_DURATION`).
        segment_lengths, reference_segment_length: as ``treesway.lod.lod_trials`` (default: size / 4, 8, 16
            and half the finest).
        reference_dt: the reference's step [s] (default: :data:`DEFAULT_REFERENCE_STEP` of the frame interval).
        rate_factors: frame-rate cutoffs k tried with the modal method (the layer keeps every k-th frame).
        progress: called with one line per stage.
    """
    from sway.integrate import simulate
    from sway.modal import IntegratorModal
    from sway.model import build_model
    from treesway.config import BakeSettings
    from treesway.forest.wind import tree_wind
    from treesway.lod import lod_trials, point_displacement
    from treesway.pipeline import grow_tree_report, make_material, tree_material

    say = progress or (lambda line: None)
    settings = settings if settings is not None else BakeSettings()
    trial_duration = min(duration, DEFAULT_TRIAL_DURATION if trial_duration is None else float(trial_duration))
    grow = grow_tree_report(source, placement=settings.placement, steps=settings.steps, seed=int(reference.growth_seed))
    material = tree_material(grow.material, make_material(settings.material))
    skeleton = grow.tree.skeleton
    size, zc, radius = _tree_size(skeleton)
    sizes, centres, radii = [size], [zc], [radius]
    for s in samples:
        if int(s.growth_seed) == int(reference.growth_seed):
            continue
        g = grow_tree_report(source, placement=settings.placement, steps=settings.steps, seed=int(s.growth_seed))
        a, b, c = _tree_size(g.tree.skeleton)
        sizes.append(a)
        centres.append(b)
        radii.append(c)
    size_factor = max(sizes) / size
    zc_all = float(np.mean(centres))
    radius_all = max(r + abs(c - zc_all) for r, c in zip(radii, centres))
    ref_pos = np.asarray(reference.position, dtype=np.float64)
    ref_wind = tree_wind(wind, ref_pos, yaw=float(reference.yaw))
    if segment_lengths is None:
        segment_lengths = (size / 4.0, size / 8.0, size / 16.0)
    segment_lengths = tuple(sorted((float(s) for s in segment_lengths), reverse=True))
    if reference_segment_length is None:
        reference_segment_length = 0.5 * segment_lengths[-1]
    frame_dt = 1.0 / frame_rate
    if reference_dt is None:
        reference_dt = DEFAULT_REFERENCE_STEP * frame_dt
    say(f"{species}: trials on tree {reference.index} ({grow.tree.node_count} nodes, size {size:.3g} m) "
        f"for {trial_duration:g} s")
    t0 = time.perf_counter()
    trials = lod_trials(skeleton, material, frame_rate=frame_rate, wind=ref_wind, trial_duration=trial_duration,
                        segment_lengths=segment_lengths, reference_segment_length=reference_segment_length,
                        reference_dt=reference_dt, gravity=settings.gravity, progress=say)
    trial_seconds = time.perf_counter() - t0
    sway = float(np.linalg.norm(trials.reference_displacement, axis=2).max())
    options: list[LodOption] = []
    # the reference's own cost, by difference (lod_trials times each candidate, not the reference)
    spent = sum(c.setup_seconds + c.wall_per_second * trial_duration for c in trials.candidates)
    ref_seconds = max(trial_seconds - spent, 0.0) / trial_duration * duration
    for c in trials.candidates:
        pl = _placement_dict(c.placement)
        if c.method == "modal":
            ov = {"integrator": "modal", "integrator_options": {"cutoff_frequency": 0.5 * frame_rate},
                  "dt": None, "frame_rate": float(frame_rate), "placement": pl}
            steps = frame_rate
            label = f"modal, {c.mode_count} modes <= {0.5 * frame_rate:g} Hz, {c.node_count} nodes, every frame"
            kind = "modal"
        else:
            ov = {"integrator": "implicit", "integrator_options": {}, "dt": frame_dt, "frame_rate": float(frame_rate),
                  "placement": pl}
            steps = frame_rate
            label = f"implicit at the frame step, {c.node_count} nodes"
            kind = "full"
        n_steps = int(math.ceil(steps * duration - 1e-9))
        options.append(LodOption(kind, ov, float(c.max_error), c.total_seconds(duration), c.node_count, steps, 1,
                                 label, option_work(kind, c.node_count, n_steps)))
    # The frame-rate cutoff: the modal method on every k-th frame (cutoff at that rate's Nyquist);
    # its error is measured after linear interpolation back to the scene's frames.
    ref_times = np.arange(trials.reference_displacement.shape[0]) / frame_rate
    modal_placements = {}
    for c in trials.candidates:
        if c.method == "modal":
            modal_placements.setdefault(c.node_count, c.placement)
    for k in rate_factors:
        k = int(k)
        if k < 2:
            continue
        rate = frame_rate / k
        for nodes, pl in sorted(modal_placements.items()):
            from growth.nodes import place_nodes

            tree = place_nodes(skeleton, pl)
            t1 = time.perf_counter()
            model = build_model(tree, material, gravity=settings.gravity)
            try:
                integ = IntegratorModal(model, frame_rate=rate)
            except ValueError as exc:
                say(f"  {nodes} nodes, modal at {rate:g} frames/s: not possible ({exc})")
                continue
            setup = time.perf_counter() - t1
            t1 = time.perf_counter()
            motion = simulate(model, ref_wind, integrator=integ, duration=trial_duration, frame_rate=rate)
            wall = time.perf_counter() - t1
            if not motion.ok:
                say(f"  {nodes} nodes, modal at {rate:g} frames/s: diverged")
                continue
            disp = point_displacement(tree, motion.frame_position)
            shown = _interp_frames(disp, np.asarray(motion.frame_time), ref_times)
            err = float(np.linalg.norm(shown - trials.reference_displacement, axis=2).max())
            ov = {"integrator": "modal", "integrator_options": {"cutoff_frequency": 0.5 * rate},
                  "dt": None, "frame_rate": float(rate), "placement": _placement_dict(pl)}
            seconds = setup + wall / trial_duration * duration
            options.append(LodOption("modal", ov, err, seconds, nodes, rate, k,
                                     f"modal, {integ.modes.mode_count} modes <= {0.5 * rate:g} Hz, {nodes} nodes, "
                                     f"every {k} frames",
                                     option_work("modal", nodes, int(math.ceil(rate * duration - 1e-9)))))
            say(f"  {nodes} nodes, modal at {rate:g} frames/s: max error {err:.3g} m (interpolated)")
    ref_nodes = trials.reference_tree.node_count
    from growth.nodes import NodePlacement

    ref_pl = _placement_dict(NodePlacement(
        max_segment_length=float(reference_segment_length), max_chord_deviation=float(reference_segment_length) / 10.0,
        twig_length_cutoff=float(min(trials.twig_length_cutoff, size / 40.0))))
    options.sort(key=lambda o: (o.work, o.node_count, o.rate_factor))
    # two segment lengths can place the same nodes: keep one option per (kind, nodes, frame-rate cutoff)
    seen: set = set()
    options = [o for o in options if (o.kind, o.node_count, o.rate_factor) not in seen
               and not seen.add((o.kind, o.node_count, o.rate_factor))]
    options.append(LodOption("full", {"integrator": "implicit", "integrator_options": {}, "dt": float(reference_dt),
                                      "frame_rate": float(frame_rate), "placement": ref_pl},
                             0.0, ref_seconds, ref_nodes, 1.0 / reference_dt, 1,
                             f"the reference: implicit at dt = {reference_dt:.3g} s, {ref_nodes} nodes",
                             option_work("full", ref_nodes, int(math.ceil(duration / reference_dt - 1e-9)))))
    w_ref = float(_wind_strength(ref_wind, _crown_points(np.zeros((1, 3)), zc), frame_rate,
                                 [trial_duration]).reshape(2).max())
    notes = list(trials.notes) + [f"largest point sway of the reference {sway:.3g} m; size factor {size_factor:.3g} "
                                  f"over {len(sizes)} sample(s)"]
    return SpeciesLod(species, str(source), int(reference.index), size, float(size_factor), zc_all, radius_all, sway,
                      w_ref, options, float(trial_duration), float(frame_rate), notes)


#: Species trials already run in this process, by everything they depend on (they are deterministic:
#: measured errors, not timings, decide a plan), so planning a scene again costs no trials.
_TRIALS_MEMO: dict[str, SpeciesLod] = {}


def _trials_key(name: str, source: str, members: Sequence, wind, args: dict) -> str:
    import json

    settings = args.get("settings")
    record = {
        "species": name, "source": source,
        "trees": [[int(t.growth_seed), [float(v) for v in np.asarray(t.position, dtype=float).reshape(3)], float(t.yaw)]
                  for t in members],
        "wind": wind.to_dict(),
        "settings": settings.to_dict() if settings is not None else None,
        **{k: v for k, v in args.items() if k != "settings"},
    }
    p = Path(source)
    if p.is_file():
        record["mtime"] = p.stat().st_mtime_ns
    return json.dumps(record, sort_keys=True, default=str)


def _ratio(a: np.ndarray, b: float) -> np.ndarray:
    """``a / b``; where ``b`` is 0 (a calm reference): 1 where ``a`` is 0 too, else infinite."""
    if b > 0:
        return a / b
    return np.where(a > 0, np.inf, 1.0)


def _steps(option: LodOption, duration: float) -> int:
    return int(math.ceil(option.steps_per_second * duration - 1e-9))


def plan_lod(
    trees: Sequence,
    camera,
    *,
    tolerance_px: float = 0.5,
    duration: float,
    frame_rate: float,
    wind=None,
    wind_settings=None,
    settings=None,
    prototype_count: int = 3,
    seed: int | None = 0,
    safety: float = DEFAULT_SAFETY,
    trial_duration: float | None = None,
    segment_lengths: tuple[float, ...] | None = None,
    reference_segment_length: float | None = None,
    reference_dt: float | None = None,
    rate_factors: tuple[int, ...] = (2, 3, 4),
    size_samples: int = 3,
    species: dict | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[TreeLod]:
    """The level of detail of every tree (module docstring): one :class:`TreeLod` per tree, in order.

    Args:
        trees: placements with ``.index .species .growth_seed .position .yaw`` (and ``.source``,
            the preset or rule file; default: the species name).
        camera: the scene's :class:`treesway.forest.camera.Camera`.
        tolerance_px: largest projected motion error [px] (> 0).
        duration, frame_rate: the scene's bake [s], [1/s].
        wind: the scene's wind (a ``sway.wind.Wind`` or a ``treesway.config.WindSettings``);
            ``wind_settings`` is the same given by that name (the forest bake passes it so); default
            the default wind. Each tree's wind is :func:`treesway.forest.wind.tree_wind` of it.
        settings: the scene's BakeSettings (steps, material, placement, gravity).
        prototype_count: prototypes per species (0: none).
        seed: seed of the prototype choice and the time offsets.
        safety: factor on every predicted error (>= 1).
        trial_duration, segment_lengths, reference_segment_length, reference_dt, rate_factors: the
            species trials (:func:`species_lod`).
        size_samples: trees per species grown to measure the size factor (the reference included).
        species: a dict to reuse (and fill) species trials by name (``SpeciesLod``).
        progress: called with one line per stage.
    """
    from treesway.forest.wind import scene_wind, tree_wind

    tolerance_px = check_number(tolerance_px, "tolerance_px", unit="px", minimum=0.0, strict=True)
    duration = check_number(duration, "duration", unit="s", minimum=0.0, strict=True)
    frame_rate = check_number(frame_rate, "frame_rate", unit="1/s", minimum=0.0, strict=True)
    safety = check_number(safety, "safety", minimum=1.0)
    prototype_count = check_number(prototype_count, "prototype_count", minimum=0, integer=True)
    size_samples = check_number(size_samples, "size_samples", minimum=1, integer=True)
    if wind is not None and wind_settings is not None:
        raise BadValueError("give the scene's wind as wind or as wind_settings, not both")
    scene = scene_wind(wind if wind is not None else wind_settings)
    trees = list(trees)
    if not trees:
        return []
    say = progress or (lambda line: None)
    by_species: dict[str, list] = {}
    for t in trees:
        by_species.setdefault(str(t.species), []).append(t)
    frame_count = int(math.floor(duration * frame_rate + 1e-9)) + 1
    rng = np.random.default_rng(seed)
    out: dict[int, TreeLod] = {}

    for name in sorted(by_species):
        members = sorted(by_species[name], key=lambda t: int(t.index))
        source = str(getattr(members[0], "source", "") or name)
        args = dict(duration=duration, frame_rate=frame_rate, settings=settings, trial_duration=trial_duration,
                    segment_lengths=segment_lengths, reference_segment_length=reference_segment_length,
                    reference_dt=reference_dt, rate_factors=rate_factors)
        key = _trials_key(name, source, members[:size_samples], scene, args)
        if species is not None and name in species:
            sp = species[name]
        elif key in _TRIALS_MEMO:
            sp = _TRIALS_MEMO[key]
        else:
            try:
                sp = species_lod(name, source, members[0], members[1:size_samples], scene, progress=say, **args)
            except (RuntimeError, ValueError) as exc:
                raise RuntimeError(f"level of detail of species {name!r} ({source}): its trials on tree "
                                   f"{members[0].index} failed: {exc}") from exc
            _TRIALS_MEMO[key] = sp
            while len(_TRIALS_MEMO) > 32:
                _TRIALS_MEMO.pop(next(iter(_TRIALS_MEMO)))
        if species is not None:
            species[name] = sp
        pos = np.array([np.asarray(t.position, dtype=np.float64).reshape(3) for t in members])
        centre = pos + np.array([0.0, 0.0, sp.sphere_height])
        radius = np.full(len(members), sp.sphere_radius)
        # wind strength over the bake, and over twice it (a prototype runs longer: its instances' offsets)
        w = _wind_strength(scene, _crown_points(pos, sp.sphere_height), frame_rate, [duration, 2.0 * duration])
        n = len(members)
        w_bake = _ratio(np.maximum(w[0, :n], w[0, n:]), sp.wind_strength)
        w_long = _ratio(np.maximum(w[1, :n], w[1, n:]), sp.wind_strength)
        scale = sp.size_factor * w_bake * safety
        visible = camera.sphere_in_view(centre, radius + sp.sway * scale)
        ppm = camera.pixels_per_metre_bound(centre, radius)
        dist = camera.distance(centre)
        tol_m = tolerance_px / ppm
        sway_m = sp.sway * scale
        static_ok = visible & (sway_m <= tol_m)
        # prototypes: baked from the lowest-index trees that may be static and whose bound with
        # their own (longer, yaw-free) prototype run holds
        proto_option = next(o for o in sp.options if o.rate_factor == 1)
        proto_sway = (sp.sway + proto_option.error) * sp.size_factor * w_long * safety
        sources: list[int] = []
        if prototype_count and int(static_ok.sum()) > prototype_count:
            for i in np.flatnonzero(static_ok):
                if (sway_m[i] + proto_sway[i]) * ppm[i] <= tolerance_px:
                    sources.append(int(i))
                    if len(sources) == prototype_count:
                        break
        for i, t in enumerate(members):
            d = float(dist[i])
            if not visible[i]:
                out[int(t.index)] = TreeLod("static", {}, None, 0.0, 0.0, d, tolerance_px, 0, 0,
                                            "out of view: nothing of it reaches the image")
                continue
            if static_ok[i] and sources:
                # a source is its group's first member (the tree its prototype is grown from)
                allowed = [sources.index(i)] if i in sources else [
                    g for g, s in enumerate(sources) if s < i and (sway_m[i] + proto_sway[s]) * ppm[i] <= tolerance_px]
                if allowed:
                    g = int(allowed[int(rng.integers(len(allowed)))])
                    s = sources[g]
                    offset = int(rng.integers(frame_count)) / frame_rate
                    err = float((sway_m[i] + proto_sway[s]) * ppm[i])
                    out[int(t.index)] = TreeLod(
                        "prototype", dict(proto_option.settings_overrides), g, offset, err, d, tolerance_px, 0, 0,
                        f"prototype {g} of {name} (from tree {members[s].index}): own sway {sway_m[i] * ppm[i]:.3g} px "
                        f"+ the prototype's {proto_sway[s] * ppm[i]:.3g} px <= {tolerance_px:g} px")
                    continue
            if static_ok[i]:
                out[int(t.index)] = TreeLod("static", {}, None, 0.0, float(sway_m[i] * ppm[i]), d, tolerance_px, 0, 0,
                                            f"static: own sway {sway_m[i] * ppm[i]:.3g} px <= {tolerance_px:g} px")
                continue
            chosen = sp.options[-1]  # the reference (error 0 by definition) when nothing cheaper meets
            for o in sp.options[:-1]:  # cheapest first
                if o.error * scale[i] <= tol_m[i]:
                    chosen = o
                    break
            err = 0.0 if chosen is sp.options[-1] else float(chosen.error * scale[i] * ppm[i])
            out[int(t.index)] = TreeLod(
                chosen.kind, dict(chosen.settings_overrides), None, 0.0, err, d, tolerance_px, chosen.node_count,
                chosen.node_count * _steps(chosen, duration),
                f"{chosen.label}: predicted {err:.3g} px <= {tolerance_px:g} px (own sway would be "
                f"{sway_m[i] * ppm[i]:.3g} px)")
        # a prototype shown by its own tree alone costs a bake: that tree is better static (its bound holds)
        groups: dict[int, int] = {}
        for t in members:
            if out[int(t.index)].kind == "prototype":
                groups[out[int(t.index)].prototype] = groups.get(out[int(t.index)].prototype, 0) + 1
        for i, t in enumerate(members):
            lod = out[int(t.index)]
            if lod.kind == "prototype" and groups[lod.prototype] < 2:
                out[int(t.index)] = TreeLod("static", {}, None, 0.0, float(sway_m[i] * ppm[i]), lod.distance,
                                            tolerance_px, 0, 0, f"static: own sway {sway_m[i] * ppm[i]:.3g} px <= "
                                            f"{tolerance_px:g} px (its prototype would have shown only itself)")
        counts = {k: sum(1 for t in members if out[int(t.index)].kind == k) for k in LOD_KINDS}
        say(f"{name}: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    return [out[int(t.index)] for t in trees]
