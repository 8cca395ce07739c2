"""The ``treesway`` command: grow | simulate | bake | preview | presets | bench."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import traceback
from pathlib import Path
from typing import Sequence

from treesway import __version__
from treesway.config import (
    DEFAULT_PRESET,
    BakeSettings,
    ConfigError,
    load_config,
    section_fields,
    settings_from_mapping,
)

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE"]

EXIT_OK = 0
EXIT_FAILED = 1  # the run failed: a file missing or malformed, the motion diverged, a write failed
EXIT_USAGE = 2  # the command was wrong: a bad flag or value, an unknown name, a bad config key

_EPILOG = (
    "Units are SI (m, s, kg, Pa); angles are in degrees. Exit status: 0 ok, 1 the run failed "
    "(missing or malformed file, diverged motion), 2 usage error (bad flag, value, name or config key)."
)


class UsageError(ValueError):
    """A wrong command line, config key or name: exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``treesway bake: error: ...``) instead of usage + error."""

    def error(self, message: str):  # noqa: D401  (argparse's signature)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


# --------------------------------------------------------------------------------------------------
# Value types of flags (argparse calls them; their ValueError text becomes the one-line error)


def _number(kind: str, *, positive: bool = False, nonnegative: bool = False, integer: bool = False):
    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'} ({kind})") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number ({kind})")
        if positive and not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0 ({kind}), got {text}")
        if nonnegative and not value >= 0:
            raise argparse.ArgumentTypeError(f"must be >= 0 ({kind}), got {text}")
        return value

    parse.__name__ = kind  # argparse names the type in its messages
    return parse


# --------------------------------------------------------------------------------------------------
# Option groups. Every flag's default is SUPPRESS, so the namespace holds only what the user typed:
# defaults < config file < flags.

_S = argparse.SUPPRESS

# Wind flags: flag -> (wind option, type, help). ``speed`` goes to the kind's own speed field.
_WIND_FLAGS = {
    "--wind-speed": ("speed", _number("m/s", nonnegative=True), "mean wind speed [m/s] (gust: its speed; sine: its mean)"),
    "--wind-direction": ("direction", _number("degrees"), "direction the wind blows toward, azimuth from +X toward +Y [deg]"),
    "--wind-start": ("start", _number("s", nonnegative=True), "time the wind sets in [s]"),
    "--wind-stop": ("stop", _number("s", nonnegative=True), "time the wind begins to stop [s] (default: never)"),
    "--wind-ramp": ("ramp", _number("s", nonnegative=True), "raised-cosine ramp up/down [s]"),
    "--wind-amplitude": ("amplitude", _number("m/s", nonnegative=True), "sine wind: amplitude of the speed [m/s]"),
    "--wind-frequency": ("frequency", _number("Hz", positive=True), "sine wind: frequency of the speed [Hz]"),
    "--wind-intensity": ("intensity", _number("unitless", nonnegative=True), "turbulent wind: intensity sigma/U [unitless]"),
    "--wind-length-scale": ("length_scale", _number("m", positive=True), "turbulent wind: integral length scale [m]"),
}

# Material flags: field -> flag (a field's own name, kebab-case, except gravity).
_MATERIAL_FLAG = {"gravity": "--gravity-acceleration"}


def _material_flag(name: str) -> str:
    return _MATERIAL_FLAG.get(name, "--" + name.replace("_", "-"))


def _placement_flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _plain_type(typ):
    """``float | None`` -> float; ``int`` -> int; anything else unchanged."""
    import types
    import typing

    if typing.get_origin(typ) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return typ


def _key_value(text: str) -> tuple[str, object]:
    """``"mode-count=12"`` -> ``("mode_count", 12)``; the value is read as a TOML value (else text)."""
    import tomllib

    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key.replace("-", "_"), parsed


def _unit_metavar(text: str) -> str:
    """The unit in a help text's brackets as a metavar: ``"... [m/s] ..."`` -> ``"M/S"``; else ``"X"``."""
    import re

    m = re.search(r"\[([^\]]+)\]", text)
    if not m or m.group(1) in ("unitless",):
        return "X"
    return m.group(1).upper()


def _add_common(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("general")
    g.add_argument("--quiet", "-q", action="store_true", default=_S, help="print nothing but errors (no progress bar)")
    g.add_argument("--debug", action="store_true", default=_S, help="show the Python traceback of an error")


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", "-c", metavar="TOML", default=_S,
                   help="read options from a TOML file (flags given here override it)")


def _add_grow(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("growth")
    g.add_argument("--steps", type=_number("count", nonnegative=True, integer=True), default=_S, metavar="N",
                   help="derivation steps (default: the rules' own derivation length)")
    g.add_argument("--seed", type=_number("integer", integer=True), default=_S, metavar="N",
                   help="seed of every random choice: stochastic rules and the turbulent wind "
                        "(default: the rules' own seed; 0 for the wind)")
    try:
        from growth.nodes import NodePlacement
    except ImportError:  # pragma: no cover - only while growth.nodes lacks its placement options
        return
    for name, (typ, text) in section_fields(NodePlacement).items():
        typ = _plain_type(typ)
        if typ not in (int, float, bool):
            continue
        kind = "m" if "[m]" in text else ("count" if typ is int else "value")
        if typ is bool:
            g.add_argument(_placement_flag(name), dest=f"placement.{name}", default=_S,
                           type=lambda s: s.lower() in ("1", "true", "yes", "on"), metavar="BOOL",
                           help=f"node placement: {text}")
        else:
            g.add_argument(_placement_flag(name), dest=f"placement.{name}", default=_S,
                           type=_number(kind, nonnegative=True, integer=typ is int), metavar="M" if kind == "m" else "N",
                           help=f"node placement: {text}")


def _add_simulate(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("simulation")
    g.add_argument("--wind", default=_S, metavar="KIND",
                   help="wind: turbulent (default, 7 m/s), gust, sine or calm")
    for flag, (_, typ, text) in _WIND_FLAGS.items():
        g.add_argument(flag, dest=f"wind.{_WIND_FLAGS[flag][0]}", type=typ, default=_S, metavar=_unit_metavar(text),
                       help=text)
    g.add_argument("--reading", default=_S, metavar="NAME",
                   help="node-model reading: balanced (default, conservative) or literal (the paper's; unstable)")
    g.add_argument("--integrator", default=_S, metavar="NAME",
                   help="time integrator: implicit (default), verlet, symplectic-euler, modal, ...")
    g.add_argument("--integrator-option", dest="integrator_option", action="append", default=_S,
                   metavar="KEY=VALUE", type=_key_value,
                   help="an option of the integrator, e.g. mode-count=12 or cutoff-frequency=6 for modal "
                        "(repeat for more)")
    g.add_argument("--duration", "-t", type=_number("s", positive=True), default=_S, metavar="S",
                   help="simulated time [s] (default 4)")
    g.add_argument("--frame-rate", type=_number("1/s", positive=True), default=_S, metavar="FPS",
                   help="frames per second [1/s] (default 24)")
    g.add_argument("--dt", type=_number("s", positive=True), default=_S, metavar="S",
                   help="fixed integration step [s] (default: the integrator's stable step)")
    g.add_argument("--no-gravity", dest="gravity", action="store_false", default=_S,
                   help="switch gravity off")
    m = p.add_argument_group("material (SI units; defaults: green wood)")
    from sway.material import Material

    defaults = Material()
    for name, (_, text) in section_fields(Material).items():
        m.add_argument(_material_flag(name), dest=f"material.{name}", type=_number(name, nonnegative=True),
                       default=_S, metavar=_unit_metavar(text), help=f"{text.rstrip('.')} (default {getattr(defaults, name):g})")


def _add_export(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("output")
    g.add_argument("--output", "-o", default=_S, metavar="USD",
                   help="USD file to write: .usda, .usdc or .usdz (default tree.usda)")
    g.add_argument("--preview", default=_S, metavar="PNG",
                   help="preview picture to write (default: the output's name with .png, e.g. tree.png)")
    g.add_argument("--no-preview", dest="preview", action="store_const", const=False, default=_S,
                   help="write no preview picture")
    g.add_argument("--gif", default=_S, metavar="GIF", help="also write an animated GIF of the sway")
    g.add_argument("--motion", default=_S, metavar="NPZ",
                   help="also write the motion (.npz) that 'treesway preview' reads")
    g.add_argument("--save-config", dest="save_config", default=None, metavar="TOML",
                   help="also write every setting of this bake to a TOML file that --config reads back")
    g.add_argument("--up-axis", default=_S, choices=["Z", "Y", "z", "y"], metavar="AXIS",
                   help="up axis of the USD stage: Z (default) or Y (the data is converted)")
    g.add_argument("--reduce-tolerance", type=_number("m", positive=True), default=_S, metavar="M",
                   help="drop USD time samples that interpolation reproduces within this distance [m]")
    d = p.add_argument_group("level of detail (model no more than the scene needs)")
    d.add_argument("--lod-tolerance", type=_number("m", positive=True), default=_S, metavar="M",
                   help="choose the cheapest node placement and method (modal or implicit) whose trial motion "
                        "stays within this distance of a fine reference [m]; prints what it chose and why")
    d.add_argument("--lod-camera-distance", type=_number("m", positive=True), default=_S, metavar="M",
                   help="the tolerance from a camera at this distance [m] (with --lod-pixels)")
    d.add_argument("--lod-pixels", type=_number("px", positive=True), default=_S, metavar="PX",
                   help="tolerated error in pixels of a 1080-pixel, 40-degree view (with --lod-camera-distance)")


def build_parser() -> argparse.ArgumentParser:
    """The command's parser (subcommands grow, simulate, bake, preview, presets, bench)."""
    parser = _Parser(
        prog="treesway",
        description="Grow trees from L-system rules, simulate them swaying in wind, bake the motion to USD.",
        epilog=_EPILOG,
    )
    parser.add_argument("--version", action="version", version=f"treesway {__version__}")
    _add_common(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("grow", help="grow a tree from rules or a preset; write its node tree (.json)",
                       description="Derive the rules, interpret them with the turtle, place the simulation "
                                   "nodes; print the counts and write the node tree as JSON.",
                       epilog=_EPILOG)
    p.add_argument("source", metavar="RULES-OR-PRESET", nargs="?", default=_S,
                   help=f"preset name (see 'treesway presets') or .rules file (default {DEFAULT_PRESET})")
    p.add_argument("--output", "-o", default="tree.json", metavar="JSON", help="node tree file to write (default tree.json)")
    _add_config(p)
    _add_grow(p)
    _add_common(p)

    p = sub.add_parser("simulate", help="simulate a node tree in wind; write the motion (.npz)",
                       description="Build the node model of a tree and simulate it in wind.", epilog=_EPILOG)
    p.add_argument("tree", metavar="TREE-JSON", help="node tree written by 'treesway grow'")
    p.add_argument("--output", "-o", default="motion.npz", metavar="NPZ", help="motion file to write (default motion.npz)")
    _add_config(p)
    _add_simulate(p)
    _add_common(p)

    p = sub.add_parser("bake", help="the whole pipeline: rules -> tree -> motion -> USD + preview",
                       description="Grow, simulate and bake a tree to time-sampled USD, next to a preview picture. "
                                   f"With no arguments: the built-in default tree ({DEFAULT_PRESET}) in a turbulent "
                                   "7 m/s wind, 4 s at 24 fps, to tree.usda and tree.png.",
                       epilog=_EPILOG)
    p.add_argument("source", metavar="RULES-OR-PRESET", nargs="?", default=_S,
                   help=f"preset name or .rules file (default {DEFAULT_PRESET})")
    _add_config(p)
    _add_grow(p)
    _add_simulate(p)
    _add_export(p)
    _add_common(p)

    p = sub.add_parser("preview", help="draw pictures of a motion (.npz) or a baked USD file",
                       description="Draw the tree at several moments side by side and the tip paths from above "
                                   "(.png), or an animated GIF (.gif).", epilog=_EPILOG)
    p.add_argument("input", metavar="MOTION", help="motion.npz from 'treesway simulate', or a baked .usda/.usdc/.usdz")
    p.add_argument("--output", "-o", default="preview.png", metavar="PNG", help="picture to write: .png or .gif (default preview.png)")
    p.add_argument("--gif", default=None, metavar="GIF", help="also write an animated GIF")
    p.add_argument("--moments", type=_number("count", positive=True, integer=True), default=5, metavar="N",
                   help="moments drawn side by side (default 5)")
    p.add_argument("--exaggerate", type=_number("factor", positive=True), default=None, metavar="K",
                   help="magnify the displacements of the side views; 1 = true scale (default: a sway under "
                        "5%% of the tree's height is magnified up to 20 times, and the picture says so)")
    _add_common(p)

    p = sub.add_parser("presets", help="list the built-in presets", description="List the built-in presets.",
                       epilog=_EPILOG)
    _add_common(p)

    p = sub.add_parser("bench", help="chart speed against accuracy and map stability of every method",
                       description="Run every integrator on the same problems; write speed_vs_accuracy.png/.csv, "
                                   "stability_map.png and print a table.", epilog=_EPILOG)
    p.add_argument("--quick", action="store_true", help="small problems only (a minute or less)")
    p.add_argument("--output", "-o", default="bench", metavar="DIR", help="folder for the charts (default ./bench)")
    _add_common(p)
    return parser


# --------------------------------------------------------------------------------------------------
# Settings: defaults < config < flags


def _mapping_from_namespace(ns: argparse.Namespace, keys: set[str]) -> dict:
    """The flags the user typed, as a TOML-like mapping (tables for wind/material/placement)."""
    out: dict = {}
    for name, value in vars(ns).items():
        if "." in name:
            table, key = name.split(".", 1)
            out.setdefault(table, {})[key] = value
        elif name in keys:
            out[name.replace("_", "-")] = value
    if "wind" in vars(ns):
        out.setdefault("wind", {})["kind"] = ns.wind
    if "integrator_option" in vars(ns):
        out["integrator-options"] = dict(ns.integrator_option)
    if "source" in vars(ns):
        out["tree"] = ns.source
    return out


def _section_classes() -> dict:
    from sway.material import Material

    classes = {"material": Material}
    try:
        from growth.nodes import NodePlacement

        classes["placement"] = NodePlacement
    except ImportError:  # pragma: no cover
        pass
    return classes


def _settings(ns: argparse.Namespace, keys: set[str]) -> BakeSettings:
    classes = _section_classes()
    settings = BakeSettings()
    if "config" in vars(ns):
        path = Path(ns.config)
        data, text = load_config(path)
        settings = settings_from_mapping(data, base=settings, source=str(path), text=text,
                                         folder=path.parent, section_classes=classes)
    flags = _mapping_from_namespace(ns, keys)
    try:
        return settings_from_mapping(flags, base=settings, source="command line", section_classes=classes)
    except ConfigError as exc:
        raise UsageError(exc.message) from None


class _Printer:
    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet

    def __call__(self, text: str) -> None:
        if not self.quiet:
            print(text, flush=True)


def _progress(quiet: bool, frame_count: int, *, label: str = "simulating", unit: str = "frames"):
    from treesway.progress import ProgressBar

    return ProgressBar(max(1, frame_count), label=label, unit=unit, enabled=None if not quiet else False)


def _frame_count(settings: BakeSettings) -> int:
    return int(math.floor(settings.duration * settings.frame_rate + 1e-9)) + 1


def _size(path: Path) -> str:
    n = path.stat().st_size
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def _grow_line(g) -> str:
    return (f"grew {g.name}: {g.module_count} modules -> {g.point_count} skeleton points, {g.branch_count} branches, "
            f"{g.leaf_count} leaves -> {g.node_count} nodes ({g.seconds:.2f} s)")


def _motion_line(motion, seconds: float, settings: BakeSettings) -> str:
    s = motion.settings or {}
    integrator = s.get("integrator", settings.integrator)
    if isinstance(integrator, dict):
        integrator = integrator.get("name", settings.integrator)
    return (f"simulated {motion.frame_time[-1]:.2f} s at {motion.frame_rate:g} fps ({motion.frame_count} frames) "
            f"with {integrator} in {settings.wind} wind; largest stretch {motion.max_stretch:.2e} ({seconds:.2f} s)")


# --------------------------------------------------------------------------------------------------
# Subcommands


# Top-level settings each subcommand takes from its flags (tables come through "table.key" dests).
_GROW_KEYS = {"steps", "seed"}
_SIM_KEYS = {"seed", "reading", "integrator", "duration", "frame_rate", "dt", "gravity"}
_BAKE_KEYS = _GROW_KEYS | _SIM_KEYS | {"output", "preview", "gif", "motion", "up_axis", "reduce_tolerance", "lod_tolerance",
                                       "lod_camera_distance", "lod_pixels"}


def _cmd_grow(ns, say) -> int:
    from treesway.pipeline import grow_tree_report

    s = _settings(ns, _GROW_KEYS)
    if Path(ns.output).suffix.lower() != ".json":
        raise UsageError(f"--output must end in .json (a node tree file), got {ns.output!r}")
    g = grow_tree_report(s.tree, placement=s.placement or None, steps=s.steps, seed=s.seed)
    g.tree.save(ns.output)
    say(_grow_line(g))
    say(f"wrote {ns.output} ({_size(Path(ns.output))})")
    return EXIT_OK


def _cmd_simulate(ns, say) -> int:
    from growth.nodes import NodeTree
    from treesway.pipeline import simulate_tree

    s = _settings(ns, _SIM_KEYS)
    if Path(ns.output).suffix.lower() != ".npz":
        raise UsageError(f"--output must end in .npz (a motion file), got {ns.output!r}")
    path = Path(ns.tree)
    if not path.is_file():
        raise FileNotFoundError(f"node tree file not found: {str(path)!r} (write one with 'treesway grow')")
    tree = NodeTree.load(path)
    t0 = time.perf_counter()
    with _progress(ns.quiet, _frame_count(s)) as bar:
        motion = simulate_tree(tree, wind=s.wind, wind_options=s.wind_options, reading=s.reading,
                               integrator=s.integrator, integrator_options=s.integrator_options,
                               duration=s.duration, frame_rate=s.frame_rate, dt=s.dt, seed=s.seed,
                               material=s.material or None, gravity=s.gravity, progress=bar)
    if not motion.ok:
        raise _RunFailed(f"the simulation diverged: {motion.message}; nothing was written")
    motion = dataclasses.replace(motion, settings={**motion.settings, "tree": path.stem})
    motion.save(ns.output)
    say(_motion_line(motion, time.perf_counter() - t0, s))
    say(f"wrote {ns.output} ({_size(Path(ns.output))})")
    return EXIT_OK


def _cmd_bake(ns, say) -> int:
    from treesway.pipeline import bake_settings

    s = _settings(ns, _BAKE_KEYS)
    if ns.save_config:
        from growth.atomic import write_text_atomic
        from treesway.config import settings_to_toml

        saved = s
        if s.tree.endswith(".rules") or "/" in s.tree:  # config paths are relative to the config file
            import os

            saved = s.replace(tree=os.path.relpath(Path(s.tree).resolve(), Path(ns.save_config).resolve().parent))
        write_text_atomic(ns.save_config, settings_to_toml(
            saved, header=f"treesway {__version__} bake settings: treesway bake --config {Path(ns.save_config).name}"))
        say(f"wrote {ns.save_config}")
    with _progress(ns.quiet, _frame_count(s)) as bar, \
            _progress(ns.quiet, _frame_count(s), label="writing USD", unit="samples") as export_bar:
        def simulated(done: int, total: int) -> None:
            bar(done, total)
            if done >= total:
                bar.close()  # end the line before the export bar starts

        result = bake_settings(s, progress=simulated, export_progress=export_bar,
                               lod_progress=None if ns.quiet else (lambda line: print(line, file=sys.stderr)))
    say(_grow_line(result.grow))
    if result.lod is not None:
        say(result.lod.describe())
    if not result.ok:
        if result.motion is None:
            raise _RunFailed(f"{result.message}; nothing was written")
        raise _RunFailed(f"the simulation diverged: {result.message}; nothing was written")
    say(_motion_line(result.motion, result.seconds.get("simulate", 0.0), s))
    written = [f"{p} ({_size(p)})" for p in (result.output, result.preview, result.gif, result.motion_file)
               if p is not None]
    say("wrote " + ", ".join(written))
    return EXIT_OK


def _read_motion(path: Path):
    from sway.motion import Motion

    if not path.is_file():
        raise FileNotFoundError(f"motion file not found: {str(path)!r}")
    if path.suffix.lower() in (".usda", ".usdc", ".usdz", ".usd"):
        try:
            from export.usd import read_motion
        except ImportError:
            raise _RunFailed(
                f"{path}: reading a baked USD file needs export.usd.read_motion, which this build lacks; "
                "preview a motion.npz instead (from 'treesway simulate', or 'treesway bake --motion motion.npz')"
            ) from None
        return read_motion(path)
    if path.suffix.lower() != ".npz":
        raise UsageError(f"{path}: preview reads a motion .npz or a .usda/.usdc/.usdz file, not {path.suffix or 'no suffix'!r}")
    return Motion.load(path)


def _cmd_preview(ns, say) -> int:
    from treesway.preview import render_gif, write_preview

    motion = _read_motion(Path(ns.input))
    out = Path(ns.output)
    if out.suffix.lower() not in (".png", ".gif"):
        raise UsageError(f"--output must end in .png or .gif, got {str(out)!r}")
    opts = {"exaggerate": ns.exaggerate}
    if out.suffix.lower() == ".png":
        opts["moment_count"] = ns.moments
    report = write_preview(motion, out, **opts)
    written = [str(report.path)]
    if ns.gif:
        if Path(ns.gif).suffix.lower() != ".gif":
            raise UsageError(f"--gif must end in .gif, got {ns.gif!r}")
        written.append(str(render_gif(motion, ns.gif, exaggerate=ns.exaggerate).path))
    say(f"largest tip sway {report.max_tip_displacement * 100:.1f} cm; wrote {', '.join(written)}")
    return EXIT_OK


def _cmd_presets(ns, say) -> int:
    from growth.presets import preset_description, preset_names

    names = preset_names()
    width = max((len(n) for n in names), default=0)
    for name in names:
        mark = "  (the default of 'treesway bake')" if name == DEFAULT_PRESET else ""
        print(f"{name:<{width}}  {preset_description(name)}{mark}")
    return EXIT_OK


def _cmd_bench(ns, say) -> int:
    from treesway.bench import run_bench

    def note(line: str) -> None:  # one line per measurement, on stderr (the table goes to stdout)
        if not ns.quiet:
            print(line, file=sys.stderr, flush=True)

    result = run_bench(ns.output, quick=ns.quick, progress=note)
    say(result.table.rstrip())
    say("wrote " + ", ".join(str(p) for p in result.files.values()) + f" ({result.seconds:.1f} s)")
    return EXIT_OK


_COMMANDS = {
    "grow": _cmd_grow,
    "simulate": _cmd_simulate,
    "bake": _cmd_bake,
    "preview": _cmd_preview,
    "presets": _cmd_presets,
    "bench": _cmd_bench,
}


class _RunFailed(RuntimeError):
    """The run failed (exit status 1)."""


def _exit_status(exc: BaseException) -> int:
    """2 for a wrong command (usage, config key, unknown name), 1 for a failed run."""
    from growth.lsystem import RuleError

    if isinstance(exc, (UsageError, ConfigError)):
        return EXIT_USAGE
    if isinstance(exc, (RuleError, FileNotFoundError, OSError, _RunFailed)):
        return EXIT_FAILED
    if isinstance(exc, (ValueError, TypeError)) and str(exc).startswith("unknown "):
        return EXIT_USAGE  # an unknown preset, wind, integrator or reading name
    return EXIT_FAILED


def _message(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, KeyError):
        text = f"missing entry {text}"
    return " ".join(text.split())  # one line


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``treesway`` command; returns the exit status (0 ok, 1 run failed, 2 usage)."""
    parser = build_parser()
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        ns = parser.parse_args(args)
    except SystemExit as exc:  # argparse: --help, --version (0) or a usage error (2)
        return int(exc.code or 0) if isinstance(exc.code, int) else EXIT_USAGE
    for flag in ("quiet", "debug"):
        if flag not in vars(ns):
            setattr(ns, flag, False)
    if ns.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    say = _Printer(ns.quiet)
    try:
        return _COMMANDS[ns.command](ns, say)
    except KeyboardInterrupt:
        print("treesway: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001  (the command's edge: every error becomes one line)
        if ns.debug:
            traceback.print_exc()
        print(f"treesway {ns.command}: error: {_message(exc)}", file=sys.stderr)
        return _exit_status(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
