"""The one-call pipeline: rules or preset -> NodeTree -> Motion in wind -> USD file and preview."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from growth.nodes import NodeTree
from sway.material import Material
from sway.motion import Motion
from treesway import __version__
from treesway.config import DEFAULT_PRESET, MAX_FRAME_COUNT, BakeSettings, ConfigError, WindSettings, section_fields
from treesway.values import UnknownNameError, check_folder, check_number, check_suffix

__all__ = [
    "DEFAULT_PRESET",
    "BakeResult",
    "GrowReport",
    "load_lsystem",
    "grow_tree",
    "grow_tree_report",
    "make_wind",
    "make_material",
    "make_placement",
    "simulate_tree",
    "simulate_settings",
    "bake",
    "bake_settings",
    "choose_level_of_detail",
    "check_frame_count",
    "settings_from_options",
    "usd_metadata",
]

# A seed for the wind when the user gave none: a bake must be repeatable without one.
DEFAULT_WIND_SEED = 0

# Speed option of each wind kind (the CLI's --wind-speed goes to this field).
WIND_SPEED_FIELD = {"gust": "speed", "sine": "mean", "turbulent": "mean_speed"}


@dataclass(frozen=True)
class GrowReport:
    """A grown tree and the counts of each stage.

    Attributes:
        tree: the NodeTree.
        module_count: modules in the derived word (after the homomorphism).
        point_count: skeleton points.
        branch_count: branches (axes) of the skeleton.
        leaf_count: leaves.
        node_count: simulation nodes.
        name: the rules' name.
        seconds: wall time of the growth [s].
        material: ``Material`` fields the preset asks for (a species' green wood; {} for rules).
        bark: mesh hints of a species (``lobes``, ``lobe_depth``, ``flare``; {} for rules).
    """

    tree: NodeTree
    module_count: int
    point_count: int
    branch_count: int
    leaf_count: int
    node_count: int
    name: str
    seconds: float
    material: dict = field(default_factory=dict)
    bark: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        return (f"GrowReport({self.name!r}: {self.module_count} modules -> {self.point_count} points, "
                f"{self.branch_count} branches, {self.leaf_count} leaves -> {self.node_count} nodes; "
                f"{self.seconds:.2f} s)")


@dataclass(frozen=True)
class BakeResult:
    """What a bake made.

    Attributes:
        ok: True when the motion finished and the files were written.
        message: why not, when ``ok`` is False (the motion's message).
        settings: the settings it ran with.
        grow: the growth report (tree and counts).
        motion: the simulated Motion (DIVERGED when ``ok`` is False; None when no level of detail met
            the tolerance).
        output: path of the USD file written (None when not ok).
        preview: path of the preview PNG written (None when not asked or not ok).
        gif: path of the GIF written (None when not asked or not ok).
        motion_file: path of the motion .npz written (None when not asked or not ok).
        usd_report: what ``export.usd.write_usd`` reported.
        seconds: wall time of each stage [s]: ``grow``, ``simulate``, ``export``, ``preview`` (and
            ``lod`` when a level of detail was chosen).
        lod: the ``treesway.lod.LodChoice`` when the settings asked for one, else None.
    """

    ok: bool
    message: str
    settings: BakeSettings
    grow: GrowReport
    motion: Motion
    output: Path | None = None
    preview: Path | None = None
    gif: Path | None = None
    motion_file: Path | None = None
    usd_report: Any = None
    seconds: dict = field(default_factory=dict)
    lod: Any = None

    def __repr__(self) -> str:
        what = f"wrote {self.output}" if self.ok else f"failed: {self.message[:80]}"
        return f"BakeResult(ok={self.ok}, {self.grow!r}, {self.motion!r}, {what})"


def load_lsystem(source: str | os.PathLike):
    """Rules from a preset name or a ``.rules`` file path.

    Raises:
        FileNotFoundError: a path that does not exist.
        ValueError: an unknown preset (the message lists the presets); ``RuleError`` for bad rules.
    """
    from growth.lsystem import load_rules
    from growth.presets import load_preset, preset_names

    if isinstance(source, os.PathLike):
        return load_rules(source)
    if not isinstance(source, str) or not source:
        raise TypeError(f"source must be a preset name or a rule-file path, got {source!r}")
    p = Path(source)
    if p.suffix in (".rules", ".lpy", ".l") or "/" in source or os.sep in source or p.is_file():
        if not p.is_file():
            raise FileNotFoundError(f"rule file not found: {source!r}")
        return load_rules(p)
    if source not in preset_names():
        raise UnknownNameError("preset", source, preset_names(), extra=" (or give the path of a .rules file)")
    return load_preset(source)


def make_placement(placement: Any = None):
    """A ``growth.nodes.NodePlacement`` from None, an instance, or a dict of its fields [m]."""
    from growth.nodes import NodePlacement

    if placement is None:
        return NodePlacement()
    if isinstance(placement, NodePlacement):
        return placement
    if isinstance(placement, dict):
        valid = section_fields(NodePlacement)
        bad = [k for k in placement if k not in valid]
        if bad:
            raise ConfigError(f"unknown placement option {bad[0]!r}; valid: {', '.join(valid)}", source="placement")
        try:
            return NodePlacement(**placement)
        except (TypeError, ValueError) as exc:  # a bad value in a config table: a usage error
            raise ConfigError(str(exc), source="placement") from None
    raise TypeError(f"placement must be a NodePlacement, a dict or None, got {type(placement).__name__}")


def make_material(material: Any = None) -> Material:
    """A :class:`Material` from None, an instance, or a dict of its fields (SI units)."""
    if material is None:
        return Material()
    if isinstance(material, Material):
        return material
    if isinstance(material, dict):
        valid = [f.name for f in dataclasses.fields(Material)]
        bad = [k for k in material if k not in valid]
        if bad:
            raise ConfigError(f"unknown material option {bad[0]!r}; valid: {', '.join(valid)}", source="material")
        try:
            return Material(**material)
        except (TypeError, ValueError) as exc:
            raise ConfigError(str(exc), source="material") from None
    raise TypeError(f"material must be a Material, a dict or None, got {type(material).__name__}")


def grow_tree_report(
    source: str | os.PathLike = DEFAULT_PRESET,
    *,
    placement: Any = None,
    steps: int | None = None,
    seed: int | None = None,
) -> GrowReport:
    """Grow a tree and report the counts of each stage (see :func:`grow_tree`)."""
    from growth.nodes import place_nodes
    from growth.species import grow_preset, is_species_source

    t0 = time.perf_counter()
    grown = grow_preset(source if is_species_source(source) else load_lsystem(source), steps=steps, seed=seed)
    skeleton = grown.skeleton
    tree = place_nodes(skeleton, make_placement(placement))
    return GrowReport(
        tree=tree,
        module_count=len(grown.word),
        point_count=skeleton.point_count,
        branch_count=int(skeleton.point_branch.max()) + 1 if skeleton.point_count else 0,
        leaf_count=skeleton.leaf_count,
        node_count=tree.node_count,
        name=grown.name or str(source),
        seconds=time.perf_counter() - t0,
        material=grown.material,
        bark=dict(grown.bark),
    )


def grow_tree(
    source: str | os.PathLike = DEFAULT_PRESET,
    *,
    placement: Any = None,
    steps: int | None = None,
    seed: int | None = None,
) -> NodeTree:
    """Grow the simulation tree of a preset or rule file.

    Derive the word, apply the homomorphism, interpret it with the rules' turtle settings, and
    place the simulation nodes.

    Args:
        source: preset name (``treesway presets`` lists them) or path of a ``.rules`` file.
        placement: ``growth.nodes.NodePlacement``, or a dict of its fields [m], or None (defaults).
        steps: derivation steps (None: the rules' derivation length).
        seed: seed of stochastic rules (None: the rules' own seed).

    Raises:
        FileNotFoundError, ValueError (unknown preset), growth.lsystem.RuleError (bad rules, with
        file, line and column).
    """
    return grow_tree_report(source, placement=placement, steps=steps, seed=seed).tree


def make_wind(kind: str = "turbulent", options: dict | None = None, *, seed: int | None = None):
    """Build a wind from its name and options as written at the edge (CLI, TOML).

    ``direction`` may be a horizontal azimuth in degrees (from +X toward +Y) or a 3-vector;
    ``speed`` is accepted for every kind (it names the kind's own speed field). A turbulent wind
    takes ``seed`` (default :data:`DEFAULT_WIND_SEED`), so it is always reproducible.

    Raises:
        ValueError: unknown kind (listing the valid ones) or bad value; ConfigError: unknown option.
    """
    from sway.wind import WIND_TYPES, wind_from_name, wind_names

    if kind not in WIND_TYPES:
        raise UnknownNameError("wind", kind, wind_names())
    opts = {k.replace("-", "_"): v for k, v in (options or {}).items()}
    if "speed" in opts and kind in WIND_SPEED_FIELD and WIND_SPEED_FIELD[kind] != "speed":
        opts[WIND_SPEED_FIELD[kind]] = opts.pop("speed")
    if "direction" in opts and isinstance(opts["direction"], (int, float)) and not isinstance(opts["direction"], bool):
        a = math.radians(float(opts["direction"]))
        opts["direction"] = (math.cos(a), math.sin(a), 0.0)
    valid = section_fields(WIND_TYPES[kind])
    if kind == "turbulent":
        opts.setdefault("seed", DEFAULT_WIND_SEED if seed is None else int(seed))
    bad = [k for k in opts if k not in valid]
    if bad:
        hint = ", ".join(k for k in valid if k != "rng") or "none"
        raise ConfigError(f"wind {kind!r} takes no option {bad[0]!r} (valid: {hint})", source="wind")
    try:
        return wind_from_name(kind, **opts)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc), source="wind") from None


def simulate_tree(
    tree: NodeTree,
    *,
    wind: Any = "turbulent",
    wind_options: dict | None = None,
    reading: str = BakeSettings.reading,
    integrator: str = BakeSettings.integrator,
    integrator_options: dict | None = None,
    duration: float = BakeSettings.duration,
    frame_rate: float = BakeSettings.frame_rate,
    dt: float | None = None,
    seed: int | None = None,
    material: Any = None,
    gravity: bool = BakeSettings.gravity,
    progress: Callable | None = None,
    contact: bool = True,
    max_stretch: float | None = None,
) -> Motion:
    """Simulate a tree swaying in wind.

    The defaults are those of :class:`treesway.config.BakeSettings` (the command line's and
    :func:`bake`'s): a turbulent wind of 7 m/s mean speed (``sway.wind.DEFAULT_WIND_SPEED``),
    intensity 0.2, seed 0; 4 s at 24 frames/s.

    Args:
        tree: the NodeTree (from :func:`grow_tree` or ``NodeTree.load``).
        wind: a wind object, a :class:`treesway.config.WindSettings`, or a wind name (``"gust"``,
            ``"sine"``, ``"turbulent"``, ``"calm"``).
        wind_options: options of a named wind (see :func:`make_wind`).
        reading: node-model reading, ``"balanced"`` (default) or ``"literal"``.
        integrator: integrator name (``sway.integrate.INTEGRATORS``).
        integrator_options: keyword options of the integrator (e.g. ``{"mode_count": 20}`` for
            ``"modal"``); an integrator that takes ``frame_rate`` gets this run's unless given.
        duration: simulated time [s], > 0.
        frame_rate: frames per second [1/s], > 0.
        dt: fixed step [s], or None for the integrator's stable step.
        seed: seed of the turbulent wind (default 0).
        material: :class:`Material`, a dict of its fields, or None (green wood).
        gravity: gravity on or off.
        progress: called as ``progress(frames_done, frame_count)`` while it runs.
        contact: branch contact on or off (``sway.integrate.simulate``'s ``contact``).
        max_stretch: largest segment stretch the run may reach (None: ``sway.integrate.simulate``'s
            default, 0.05); beyond it the Motion's status is STRETCHED.

    Returns:
        The Motion; never raises on divergence (its status says DIVERGED with a message).
        ``Motion.max_stretch`` is the largest relative segment stretch of the run: below about 1e-3
        the motion is as inextensible as wood is (a stretch above 1e-2 means the step or the model is
        too soft for this wind; the divergence check fails a run well before that).

    Raises:
        treesway.values.BadValueError: a value out of range (named, with its unit);
        treesway.values.UnknownNameError: an unknown wind, reading or integrator (the valid ones listed).
    """
    from sway.integrate import simulate
    from sway.model import ModelReading, build_model

    if not isinstance(tree, NodeTree):
        raise TypeError(f"tree must be a growth.nodes.NodeTree, got {type(tree).__name__}")
    duration = check_number(duration, "duration", unit="s", minimum=0.0, strict=True)
    frame_rate = check_number(frame_rate, "frame_rate", unit="1/s", minimum=0.0, strict=True)
    dt = check_number(dt, "dt", unit="s", minimum=0.0, strict=True, none_ok=True)
    check_frame_count(duration, frame_rate, node_count=tree.node_count)
    try:
        model_reading = ModelReading(reading)
    except ValueError:
        raise UnknownNameError("model reading", reading, [m.value for m in ModelReading], plural="readings") from None
    if isinstance(wind, WindSettings):
        wind = wind.build(seed)
    elif isinstance(wind, str):
        wind = make_wind(wind, wind_options, seed=seed)
    options = _integrator_options(integrator, integrator_options, frame_rate=float(frame_rate))
    model = build_model(tree, make_material(material), reading=model_reading, gravity=bool(gravity))
    extra = {} if max_stretch is None else {"max_stretch": check_number(max_stretch, "max_stretch", minimum=0.0,
                                                                         strict=True)}
    return simulate(model, wind, integrator=integrator, integrator_options=options or None,
                    duration=float(duration), frame_rate=float(frame_rate), dt=dt, progress=progress,
                    contact=bool(contact), **extra)


# Bytes one frame of one node takes in a Motion (3 float64 positions).
_FRAME_NODE_BYTES = 3 * 8
# The most memory the frames of one run may take: more is refused before the run starts.
MAX_MOTION_BYTES = 16 * 1024**3


def check_frame_count(duration: float, frame_rate: float, *, node_count: int | None = None,
                      names: tuple[str, str] = ("duration", "frame_rate")) -> int:
    """The frame count of a run, or :class:`treesway.values.BadValueError` saying the limit.

    A motion keeps every frame of every node: at most ``treesway.config.MAX_FRAME_COUNT`` frames, and
    (with ``node_count``) at most :data:`MAX_MOTION_BYTES` of frames.
    """
    from treesway.values import BadValueError

    d, r = names
    frames = int(math.floor(duration * frame_rate + 1e-9)) + 1
    if frames > MAX_FRAME_COUNT:
        raise BadValueError(f"{d} = {duration:g} s at {r} = {frame_rate:g} is {frames:.3g} frames; the limit is "
                            f"{MAX_FRAME_COUNT:,} frames ({MAX_FRAME_COUNT / frame_rate:.4g} s at this frame rate): "
                            f"give a shorter {d} or a lower {r}")
    if node_count is not None and frames * node_count * _FRAME_NODE_BYTES > MAX_MOTION_BYTES:
        most = MAX_MOTION_BYTES // (node_count * _FRAME_NODE_BYTES)
        raise BadValueError(f"{d} = {duration:g} s at {r} = {frame_rate:g} is {frames:,} frames of {node_count} nodes "
                            f"({frames * node_count * _FRAME_NODE_BYTES / 1024**3:.3g} GiB); the limit is "
                            f"{MAX_MOTION_BYTES / 1024**3:g} GiB of frames ({most:,} frames, "
                            f"{(most - 1) / frame_rate:.4g} s at this frame rate): give a shorter {d}, a lower {r} "
                            f"or fewer nodes")
    return frames


def tree_material(hints: dict, material: Material) -> Material:
    """The tree's own material (a species' green wood: ``GrowReport.material``) under the fields of
    ``material`` that differ from the defaults (what the user set)."""
    from treesway.config import changed_fields

    return Material(**{**hints, **changed_fields(material)})


def simulate_settings(tree: NodeTree, settings: BakeSettings, *, integrator: str | None = None,
                      integrator_options: dict | None = None, progress: Callable | None = None) -> Motion:
    """:func:`simulate_tree` with the simulation part of ``settings`` (integrator overridable, e.g. by the LOD)."""
    return simulate_tree(
        tree,
        wind=settings.wind,
        reading=settings.reading,
        integrator=settings.integrator if integrator is None else integrator,
        integrator_options=settings.integrator_options if integrator_options is None else integrator_options,
        duration=settings.duration,
        frame_rate=settings.frame_rate,
        dt=settings.dt,
        seed=settings.seed,
        material=settings.material,
        gravity=settings.gravity,
        progress=progress,
        contact=settings.contact,
        max_stretch=settings.max_stretch,
    )


def integrator_option_names(name: str) -> list[str]:
    """The keyword options integrator ``name`` takes (Python names); UnknownNameError for an unknown name."""
    from sway.integrate import integrator_class, integrator_names

    try:
        cls = integrator_class(name)
    except (KeyError, ValueError):
        raise UnknownNameError("integrator", name, integrator_names()) from None
    return [k for k in section_fields(cls) if k != "model"]


def _integrator_options(name: str, options: dict | None, *, frame_rate: float) -> dict:
    """Check an integrator's options against its constructor; give it the frame rate if it takes one."""
    from sway.integrate import integrator_class, integrator_names

    try:
        cls = integrator_class(name)
    except (KeyError, ValueError):
        raise UnknownNameError("integrator", name, integrator_names()) from None
    opts = {k.replace("-", "_"): v for k, v in (options or {}).items()}
    valid = {k: v for k, v in section_fields(cls).items() if k != "model"}
    bad = [k for k in opts if k not in valid]
    if bad:
        raise ConfigError(f"integrator {name!r} takes no option {bad[0]!r} "
                          f"(valid: {', '.join(valid) or 'none'})", source="integrator_options")
    if "frame_rate" in valid and "frame_rate" not in opts:
        opts["frame_rate"] = frame_rate
    return opts


def usd_metadata(settings: BakeSettings, grow: GrowReport | None = None, motion: Motion | None = None) -> dict:
    """Layer metadata of a baked file: the toolkit version, every setting, and what the run resolved.

    ``treeswaySettings`` is the bake's settings in config-file form (a TOML file with these keys
    repeats the bake); ``treeswayRun`` is what the simulation resolved (model, integrator, step,
    wind with its seed, material). Wall times are left out so the same settings give the same file.
    """
    meta: dict = {
        "treeswayVersion": __version__,
        "treeswaySettings": settings.to_dict(),
    }
    if grow is not None:
        meta["treeswayTree"] = {"name": grow.name, "nodeCount": grow.node_count, "pointCount": grow.point_count,
                                "moduleCount": grow.module_count}
    if motion is not None:
        meta["treeswayRun"] = {k: v for k, v in (motion.settings or {}).items()
                               if k not in ("wall_time", "tree", "wind_kind")}
    return meta


# The outputs of a bake: setting -> (OUTPUT_SUFFIXES kind, what it is in messages).
_OUTPUTS = {"output": ("bake", "output"), "preview": ("preview", "preview"), "gif": ("gif", "gif"),
            "motion": ("motion", "motion")}


def _check_outputs(settings: BakeSettings) -> None:
    """Fail before the (long) run when a file could not be written afterwards (suffix, folder)."""
    for name, (kind, what) in _OUTPUTS.items():
        path = getattr(settings, name)
        if path:
            check_suffix(path, kind, name=what)
    for name, (kind, what) in _OUTPUTS.items():
        path = getattr(settings, name)
        if path:
            check_folder(path, name=what)


def _wants_lod(settings: BakeSettings) -> bool:
    camera = (settings.lod_camera_distance, settings.lod_pixels)
    if (camera[0] is None) != (camera[1] is None):
        raise ConfigError("give both lod-camera-distance [m] and lod-pixels [px], or neither", source="settings")
    if settings.lod_tolerance is not None and camera[0] is not None:
        raise ConfigError("give lod-tolerance [m] or lod-camera-distance + lod-pixels, not both", source="settings")
    return settings.lod_tolerance is not None or camera[0] is not None


def choose_level_of_detail(settings: BakeSettings, grow: GrowReport, *, progress: Callable | None = None):
    """Choose node placement and method for the bake's frame rate, wind, duration and tolerance (``treesway.lod``)."""
    from treesway.lod import choose_lod

    wind = settings.wind.build(settings.seed)
    return choose_lod(grow.tree, settings.material, frame_rate=settings.frame_rate, duration=settings.duration,
                      tolerance=settings.lod_tolerance, camera_distance=settings.lod_camera_distance,
                      pixel_tolerance=settings.lod_pixels, wind=wind, gravity=settings.gravity, progress=progress)


def bake_settings(settings: BakeSettings, *, progress: Callable | None = None,
                  export_progress: Callable | None = None, lod_progress: Callable | None = None) -> BakeResult:
    """Run the whole pipeline for one :class:`BakeSettings`: grow, simulate, write USD and pictures.

    Nothing is written when the motion diverged: the result says ``ok=False`` with the message.
    The outputs are one transaction (``treesway.transaction.OutputSet``): an error or Ctrl-C while
    they are written leaves every earlier file as it was.

    Args:
        settings: what to bake.
        progress: called as ``progress(frames_done, frame_count)`` while simulating.
        export_progress: called as ``export_progress(samples_done, sample_count)`` while the USD
            time samples are written.
        lod_progress: called with one line of text per level-of-detail trial.
    """
    from export.usd import UpAxis, write_usd
    from treesway.transaction import OutputSet

    if not isinstance(settings, BakeSettings):
        raise TypeError(f"settings must be a treesway.config.BakeSettings, got {type(settings).__name__}")
    _check_outputs(settings)
    check_frame_count(settings.duration, settings.frame_rate)
    lod_wanted = _wants_lod(settings)
    try:
        up_axis = UpAxis(settings.up_axis.upper()) if isinstance(settings.up_axis, str) else UpAxis(settings.up_axis)
    except ValueError:
        raise UnknownNameError("up axis", settings.up_axis, [a.value for a in UpAxis], plural="up axes") from None
    seconds: dict = {}
    grow = grow_tree_report(settings.tree, placement=settings.placement, steps=settings.steps, seed=settings.seed)
    seconds["grow"] = grow.seconds
    settings = dataclasses.replace(settings, material=tree_material(grow.material, settings.material))
    lod = None
    tree, integrator, integrator_options = grow.tree, settings.integrator, settings.integrator_options
    if lod_wanted:
        t0 = time.perf_counter()
        lod = choose_level_of_detail(settings, grow, progress=lod_progress)
        seconds["lod"] = time.perf_counter() - t0
        if not lod.ok:
            why = "; ".join(lod.reasons) or "no candidate met the tolerance"
            return BakeResult(ok=False, message=f"no level of detail meets the tolerance: {why}", settings=settings,
                              grow=grow, motion=None, seconds=seconds, lod=lod)
        tree, integrator, integrator_options = lod.node_tree, lod.integrator, dict(lod.integrator_options)
        grow = dataclasses.replace(grow, tree=tree, node_count=tree.node_count)
    t0 = time.perf_counter()
    motion = simulate_settings(tree, settings, integrator=integrator, integrator_options=integrator_options,
                               progress=progress)
    if not motion.ok and lod is not None:
        # The trial was shorter than the bake: a run can diverge after it. Take the next method that met
        # the tolerance (cheapest first), and say so.
        for alt in lod.fallbacks:
            note = (f"{integrator} at {tree.node_count} nodes diverged at t = {motion.fail_time:.3g} s (after the "
                    f"trial); falling back to {alt.method} at {alt.node_count} nodes")
            if lod_progress is not None:
                lod_progress(note)
            lod.reasons.append(note)
            tree, integrator, integrator_options = lod.fallback(alt, grow.tree.skeleton)
            grow = dataclasses.replace(grow, tree=tree, node_count=tree.node_count)
            motion = simulate_settings(tree, settings, integrator=integrator, integrator_options=integrator_options,
                                       progress=progress)
            if motion.ok:
                break
    seconds["simulate"] = time.perf_counter() - t0
    if not motion.ok:
        return BakeResult(ok=False, message=motion.message or "the simulation diverged", settings=settings,
                          grow=grow, motion=motion, seconds=seconds, lod=lod)
    from export.usd import written_settings

    # The motion's settings in the one shape a file keeps (the same after read_motion), naming the tree.
    motion = dataclasses.replace(motion, settings={**written_settings(motion.settings), "tree": grow.name})
    metadata = usd_metadata(settings, grow, motion)
    if lod is not None:
        metadata["treeswayLod"] = {"nodeCount": tree.node_count, "integrator": integrator,
                                   "tolerance": float(lod.tolerance), "reasons": list(lod.reasons)}
    with OutputSet() as outputs:
        t0 = time.perf_counter()
        report = _write_output(settings, motion, outputs, up_axis, metadata, export_progress, bark=grow.bark)
        seconds["export"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        if settings.preview:
            from treesway.preview import render_preview

            render_preview(motion, outputs.stage(settings.preview))
        if settings.gif:
            from treesway.preview import render_gif

            render_gif(motion, outputs.stage(settings.gif))
        seconds["preview"] = time.perf_counter() - t0
        if settings.motion:
            motion.save(outputs.stage(settings.motion))
        outputs.commit()
    path_or_none = (lambda p: Path(p) if p else None)
    return BakeResult(ok=True, message="", settings=settings, grow=grow, motion=motion,
                      output=Path(settings.output), preview=path_or_none(settings.preview),
                      gif=path_or_none(settings.gif), motion_file=path_or_none(settings.motion),
                      usd_report=report, seconds=seconds, lod=lod)


def _write_output(settings: BakeSettings, motion: Motion, outputs, up_axis, metadata: dict, export_progress, *,
                  bark: dict | None = None):
    """Write the bake's main file by its suffix (USD, animated glTF, or the static mesh at rest), staged
    in ``outputs`` with the folder of textures beside it (USD, OBJ).

    A species' bark hints give the trunk its cross-section lobes; its flare is already in the grown
    radii (growth.weberpenn), so the mesh adds none.
    """
    from export.tube import MeshStyle

    bark = bark or {}
    style = MeshStyle(sides=settings.mesh_sides, lobes=int(bark.get("lobes", 0) or 0),
                      lobe_depth=float(bark.get("lobe_depth", 0.0) or 0.0))
    target = Path(settings.output)
    suffix = target.suffix.lower()
    staged = outputs.stage(target)
    if suffix == ".glb":
        from export.gltf import write_gltf

        report = write_gltf(staged, motion, style=style, leaves=settings.leaves, generator=f"treesway {__version__}")
    elif suffix in (".obj", ".ply"):
        from export.mesh import obj_folder_name, write_mesh

        folder = obj_folder_name(target)
        write_mesh(staged, motion.node_tree, style=style, leaves=settings.leaves, texture_folder=folder,
                   texture_path=outputs.stage_folder(target.parent / folder) if suffix == ".obj" else None)
        return None
    else:
        from export.usd import texture_folder_name, write_usd

        folder = texture_folder_name(target)
        report = write_usd(staged, motion, up_axis=up_axis, reduce_tolerance=settings.reduce_tolerance,
                           metadata=metadata, progress=export_progress, style=style, leaves=settings.leaves,
                           texture_folder=folder,
                           texture_path=None if suffix == ".usdz" else outputs.stage_folder(target.parent / folder))
    return dataclasses.replace(report, path=target)


def settings_from_options(source: str | os.PathLike = DEFAULT_PRESET, output: str | os.PathLike = "tree.usda", *,
                          preview: str | os.PathLike | bool | None = True, gif: str | os.PathLike | None = None,
                          **options: Any) -> BakeSettings:
    """The :class:`BakeSettings` of a :func:`bake` call (Python values: dicts for the tables are taken too)."""
    valid = {f.name for f in dataclasses.fields(BakeSettings)} | {"wind_options"}
    bad = sorted(set(options) - valid)
    if bad:
        raise TypeError(f"bake() got unknown option {bad[0]!r}; valid: "
                        f"{', '.join(sorted(valid - {'tree', 'output', 'preview', 'gif'}))}")
    if preview is True:
        preview = Path(output).with_suffix(".png")
    wind = options.pop("wind", None)
    wind_options = options.pop("wind_options", None)
    if isinstance(wind, WindSettings):
        if wind_options is not None:
            raise TypeError("give wind as a WindSettings or as a name with wind_options, not both")
    elif wind is None and wind_options is None:
        wind = WindSettings()
    elif wind is None or isinstance(wind, str):
        wind = WindSettings(kind=wind or "turbulent", options=dict(wind_options or {}))
    else:
        raise TypeError(f"bake() takes wind as a name or a treesway.config.WindSettings, got {type(wind).__name__}")
    if "material" in options:
        options["material"] = make_material(options["material"])
    if "placement" in options:
        options["placement"] = make_placement(options["placement"])
    settings = BakeSettings(
        tree=str(source),
        output=str(output),
        preview=None if preview in (None, False) else str(preview),
        gif=None if gif is None else str(gif),
        wind=wind,
        **options,
    )
    from treesway.config import TOP_LEVEL_OPTIONS

    for opt in TOP_LEVEL_OPTIONS.values():  # the same checks as the config file's, in Python names
        if opt.type in (int, float) or opt.type is bool:
            opt.check(getattr(settings, opt.name), name=opt.name)
    return settings


def bake(
    source: str | os.PathLike = DEFAULT_PRESET,
    output: str | os.PathLike = "tree.usda",
    *,
    preview: str | os.PathLike | bool | None = True,
    gif: str | os.PathLike | None = None,
    progress: Callable | None = None,
    export_progress: Callable | None = None,
    **options: Any,
) -> BakeResult:
    """Grow, simulate and bake a tree to USD (and a preview picture) in one call.

    The defaults are :class:`treesway.config.BakeSettings`'s, the same as the command line's: a
    turbulent wind of 7 m/s (intensity 0.2, seed 0), 4 s at 24 frames/s, green wood.

    Args:
        source: preset name or ``.rules`` path (default: the built-in default tree).
        output: USD file (``.usda``, ``.usdc``, ``.usdz``).
        preview: preview PNG; True (default) = beside ``output`` with ``.png``; None or False = none.
        gif: animated GIF, or None.
        progress: called as ``progress(frames_done, frame_count)`` while simulating.
        export_progress: called as ``export_progress(samples_done, sample_count)`` while writing USD.
        **options: any other :class:`treesway.config.BakeSettings` field (``duration``,
            ``frame_rate``, ``wind`` (a name or a ``WindSettings``) with ``wind_options``, ``material``
            (a ``Material`` or a dict), ``placement`` (a ``NodePlacement`` or a dict), ``seed``, ...).

    Returns:
        A :class:`BakeResult` (``ok`` False with a message when the motion diverged: then nothing is
        written).
    """
    settings = settings_from_options(source, output, preview=preview, gif=gif, **options)
    return bake_settings(settings, progress=progress, export_progress=export_progress)
