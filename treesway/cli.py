"""The ``treesway`` command: grow | simulate | bake | preview | presets | bench | forest.

The flags of the settings are made from ``treesway.config.OPTIONS`` (top-level settings) and from
the classes of the tables (``Material``, ``NodePlacement``, the wind flags of
``treesway.config.WIND_FLAG_OPTIONS``); adding one is a change in ``treesway/config.py`` only (its
docstring says how). Only the chosen subcommand's flags are built, and the heavy packages are
imported when a command runs, so ``treesway --help`` stays fast. Exit codes come from exception
types, in one place (:func:`exit_status`).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Sequence

from treesway import __version__
from treesway.values import (
    BadValueError,
    UnknownNameError,
    UsageError,
    check_folder,
    check_number,
    check_suffix,
    number_rule,
)

if TYPE_CHECKING:  # the settings module (dataclasses, typing) is imported when a command runs, not for --help
    from pathlib import Path

    from treesway.config import BakeSettings, Option

__all__ = ["main", "build_parser", "exit_status", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED",
           "UsageError", "RunFailed"]

EXIT_OK = 0
EXIT_FAILED = 1  # the run failed: a file missing or malformed, the motion diverged, a write failed
EXIT_USAGE = 2  # the command was wrong: a bad flag or value, an unknown name, a bad config key
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT), as shells report it

_EPILOG = (
    "Units are SI (m, s, kg, Pa); angles are in degrees. Exit status: 0 ok, 1 the run failed "
    "(missing or malformed file, diverged motion), 2 usage error (bad flag, value, name or config key), "
    "130 interrupted (Ctrl-C; the outputs are all replaced or none)."
)


class RunFailed(RuntimeError):
    """The run failed (exit status 1); the message is the one line to print."""


_RunFailed = RunFailed  # the earlier private name


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``treesway bake: error: ...``) instead of usage + error."""

    def error(self, message: str):  # noqa: D401  (argparse's signature)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


# --------------------------------------------------------------------------------------------------
# Value types of flags (argparse calls them; their message becomes the one-line error)


def _number(unit: str = "", *, minimum: float | None = None, strict: bool = False, integer: bool = False,
            maximum: float | None = None, label: str | None = None):
    """A flag type: a finite number in range (checked by ``treesway.values.check_number``)."""

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if integer else 'a number'}{f' ({unit})' if unit else ''}") from None
        try:
            return check_number(value, "", unit=unit, minimum=minimum, maximum=maximum, strict=strict,
                                integer=integer)
        except BadValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = label or unit or "number"  # argparse names the type in its messages
    return parse


def _bool_text(text: str) -> bool:
    low = text.strip().lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not true or false")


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


def _metavar(unit: str) -> str:
    return unit.upper() if unit else "X"


# --------------------------------------------------------------------------------------------------
# Flags. Every settings flag's default is SUPPRESS, so the namespace holds only what the user typed:
# defaults < config file < flags. The dest of a table's flag is "table.field".

_S = argparse.SUPPRESS

# flag spelling of each setting, filled as the flags are made: setting name -> flag ("duration" ->
# "--duration", "material.density" -> "--density"), so messages about settings speak flags.
_FLAG_OF: dict[str, str] = {}

_MATERIAL_FLAG = {"gravity": "--gravity-acceleration"}  # "--gravity" would read as on/off


def _default_text(opt: Option) -> str:
    """`` (default 4)`` from BakeSettings, the one source of defaults ('' where the help says it already)."""
    import dataclasses

    from treesway.config import BakeSettings

    if "default" in opt.help or opt.type == "path":
        return ""
    field = next(f for f in dataclasses.fields(BakeSettings) if f.name == opt.name)
    value = field.default
    if value is None or value is dataclasses.MISSING:
        return ""
    return f" (default {value:g})" if isinstance(value, (int, float)) and not isinstance(value, bool) else f" (default {value})"


def _add_option(group, opt: Option) -> None:
    flags = [opt.flag_name] + ([opt.short] if opt.short else [])
    _FLAG_OF[opt.name] = opt.flag_name
    help_text = opt.help + _default_text(opt)
    if opt.type is bool:
        group.add_argument(*flags, dest=opt.name, action="store_false", default=_S,
                           help=f"switch it off (default on): {opt.help}")
        return
    kwargs: dict = {"dest": opt.name, "default": _S, "help": help_text}
    if opt.type in (int, float):
        kwargs["type"] = _number(opt.unit, minimum=opt.minimum, maximum=opt.maximum, strict=opt.strict,
                                 integer=opt.type is int, label="integer" if opt.type is int else None)
        kwargs["metavar"] = opt.metavar or _metavar(opt.unit)
    else:
        kwargs["metavar"] = opt.metavar or "NAME"
    if opt.choices:
        kwargs["choices"] = [*opt.choices, *(c.lower() for c in opt.choices)]
    group.add_argument(*flags, **kwargs)
    if opt.type == "path" and opt.name in ("preview",):
        group.add_argument(f"--no-{opt.key}", dest=opt.name, action="store_const", const=False, default=_S,
                           help=f"write no {opt.key} picture")


def _add_options(p: argparse.ArgumentParser, command: str, groups: dict) -> None:
    from treesway.config import OPTIONS

    for opt in OPTIONS:
        if command in opt.commands and opt.group in groups:
            _add_option(groups[opt.group], opt)


def _add_common(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("general")
    g.add_argument("--quiet", "-q", action="store_true", default=_S, help="print nothing but errors (no progress bar)")
    g.add_argument("--debug", action="store_true", default=_S, help="show the Python traceback of an error")


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", "-c", metavar="TOML", default=_S,
                   help="read options from a TOML file (flags given here override it)")


def _add_placement(g) -> None:
    import re

    from growth.nodes import NodePlacement

    from treesway.config import table_flag_specs

    for name, typ, text, unit, _nullable in table_flag_specs(NodePlacement):
        flag = "--" + name.replace("_", "-")
        _FLAG_OF[f"placement.{name}"] = flag
        # "S" and "R" in NodePlacement's texts: the tree's size and its trunk's base radius.
        text = text.replace("Default S / 100", "Default: tree size / 100").replace("default S / 40", "default: tree size / 40")
        text = text.replace("default R / 20", "default: trunk base radius / 20").replace("default S / 10", "default: tree size / 10")
        text = re.sub(r"\bS / (\d+)", r"tree size / \1", text)
        text = re.sub(r"\bR / (\d+)", r"trunk base radius / \1", text)
        if typ is bool:
            g.add_argument(flag, dest=f"placement.{name}", default=_S, type=_bool_text, metavar="BOOL",
                           help=f"node placement: {text}")
        else:
            g.add_argument(flag, dest=f"placement.{name}", default=_S,
                           type=_number(unit, minimum=0.0, integer=typ is int, label="integer" if typ is int else None),
                           metavar="M" if unit == "m" else "N", help=f"node placement: {text}")


def _add_grow(p: argparse.ArgumentParser, command: str) -> None:
    g = p.add_argument_group("growth (tree size: the largest distance of a skeleton point from the root; "
                             "trunk base radius: the radius at the root)")
    _add_options(p, command, {"growth": g})
    _add_placement(g)


def _add_simulate(p: argparse.ArgumentParser, command: str) -> None:
    g = p.add_argument_group("simulation")
    from sway.wind import DEFAULT_WIND_SPEED

    from treesway.config import WIND_FLAG_OPTIONS

    g.add_argument("--wind", dest="wind.kind", default=_S, metavar="KIND",
                   help=f"wind: turbulent (default, {DEFAULT_WIND_SPEED:g} m/s), gust, sine or calm")
    _FLAG_OF["wind.kind"] = "--wind"
    for name, (text, unit, minimum, strict) in WIND_FLAG_OPTIONS.items():
        text = text.format(default=DEFAULT_WIND_SPEED)
        flag = "--wind-" + name.replace("_", "-")
        _FLAG_OF[f"wind.{name}"] = flag
        g.add_argument(flag, dest=f"wind.{name}", type=_number(unit, minimum=minimum, strict=strict), default=_S,
                       metavar=_metavar(unit), help=text)
    # simulate has no growth flags: its --seed (the wind's) is listed with the simulation's
    _add_options(p, command, {"simulation": g, **({"growth": g} if command == "simulate" else {})})
    _FLAG_OF["integrator_options"] = "--integrator-option"
    g.add_argument("--integrator-option", dest="integrator_option", action="append", default=_S,
                   metavar="KEY=VALUE", type=_key_value,
                   help="an option of the integrator, e.g. mode-count=12 or cutoff-frequency=6 for modal "
                        "(repeat for more)")
    m = p.add_argument_group("material (SI units; defaults: green wood)")
    from sway.material import Material

    from treesway.config import table_flag_specs

    defaults = Material()
    for name, _typ, text, unit, _nullable in table_flag_specs(Material):
        flag = _MATERIAL_FLAG.get(name, "--" + name.replace("_", "-"))
        _FLAG_OF[f"material.{name}"] = flag
        m.add_argument(flag, dest=f"material.{name}", type=_number(unit, minimum=0.0, label=name), default=_S,
                       metavar=_metavar(unit), help=f"{text.rstrip('.')} (default {getattr(defaults, name):g})")


def _add_export(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("output")
    _add_options(p, "bake", {"output": g})
    g.add_argument("--save-config", dest="save_config", default=None, metavar="TOML",
                   help="also write every setting of this bake to a TOML file that --config reads back")
    d = p.add_argument_group("level of detail (model no more than the scene needs)")
    _add_options(p, "bake", {"level of detail": d})


# The subcommands: name -> (help, description). Their flags are added by _fill only for the command run.
_COMMAND_HELP = {
    "grow": ("grow a tree from rules or a preset; write its node tree (.json)",
             "Derive the rules, interpret them with the turtle, place the simulation nodes; print the counts "
             "and write the node tree as JSON."),
    "simulate": ("simulate a node tree in wind; write the motion (.npz)",
                 "Build the node model of a tree and simulate it in wind."),
    "bake": ("the whole pipeline: rules -> tree -> motion -> USD + preview",
             "Grow, simulate and bake a tree to time-sampled USD, next to a preview picture. With no arguments: "
             "the built-in default tree ({preset}) in a turbulent {speed:g} m/s wind, {duration:g} s at "
             "{frame_rate:g} fps, to {output} and {preview}."),
    "preview": ("draw pictures of a motion (.npz) or a baked USD file",
                "Draw the tree at several moments side by side and the tip paths from above (.png), or an animated "
                "GIF (.gif)."),
    "presets": ("list the built-in presets", "List the built-in presets."),
    "bench": ("chart speed against accuracy and map stability of every method",
              "Run every integrator on the same problems; write speed_vs_accuracy.png/.csv, stability_map.png and "
              "print a table."),
    "forest": ("bake a forest scene (TOML) to a USD stage of one layer per tree, on Dask",
               "Place the scene's trees, choose each one's level of detail from the camera, bake every simulated tree "
               "to its own layer in <output stem>_trees/ (one task per tree on Dask: a local cluster unless "
               "--scheduler names one) and write the stage that payloads them. A re-run bakes only the layers "
               "whose settings changed or that are missing; a tree that fails is retried, then reported, and the "
               "stage holds the rest. The scene file: docs/forest.md."),
}


def _default_wind_speed() -> float:
    from sway.wind import DEFAULT_WIND_SPEED

    return DEFAULT_WIND_SPEED


def _fill(name: str, p: argparse.ArgumentParser) -> None:
    """Add the arguments of subcommand ``name`` (imports what its flags are made from)."""
    from treesway.config import DEFAULT_PRESET, BakeSettings

    d = BakeSettings
    p.description = _COMMAND_HELP[name][1].format(
        preset=DEFAULT_PRESET, speed=_default_wind_speed() if name == "bake" else 0.0, duration=d.duration,
        frame_rate=d.frame_rate, output=d.output, preview=d.preview)
    if name == "grow":
        p.add_argument("source", metavar="RULES-OR-PRESET", nargs="?", default=_S,
                       help=f"preset name (see 'treesway presets') or .rules file (default {DEFAULT_PRESET})")
        p.add_argument("--output", "-o", default="tree.json", metavar="JSON",
                       help="node tree file to write (default tree.json)")
        _add_config(p)
        _add_grow(p, "grow")
    elif name == "simulate":
        p.add_argument("tree", metavar="TREE-JSON", help="node tree written by 'treesway grow'")
        p.add_argument("--output", "-o", default="motion.npz", metavar="NPZ",
                       help="motion file to write (default motion.npz)")
        _add_config(p)
        _add_simulate(p, "simulate")
    elif name == "bake":
        p.add_argument("source", metavar="RULES-OR-PRESET", nargs="?", default=_S,
                       help=f"preset name or .rules file (default {DEFAULT_PRESET})")
        _add_config(p)
        _add_grow(p, "bake")
        _add_simulate(p, "bake")
        _add_export(p)
    elif name == "preview":
        p.add_argument("input", metavar="MOTION",
                       help="motion.npz from 'treesway simulate', or a baked .usda/.usdc/.usdz")
        p.add_argument("--output", "-o", default="preview.png", metavar="PNG",
                       help="picture to write: .png or .gif (default preview.png)")
        p.add_argument("--gif", default=None, metavar="GIF", help="also write an animated GIF")
        p.add_argument("--moments", type=_number(minimum=1, integer=True, label="count"), default=5, metavar="N",
                       help="moments drawn side by side (default 5)")
        p.add_argument("--exaggerate", type=_number(minimum=0.0, strict=True, label="factor"), default=None,
                       metavar="K",
                       help="magnify the displacements of the side views; 1 = true scale (default: a sway under "
                            "5%% of the tree's height is magnified up to 20 times, and the picture says so)")
    elif name == "bench":
        p.add_argument("--quick", action="store_true", help="small problems only (a minute or less)")
        p.add_argument("--output", "-o", default="bench", metavar="DIR", help="folder for the charts (default ./bench)")
    elif name == "forest":
        from treesway.forest.command import add_forest_arguments

        add_forest_arguments(p, _number)
    _add_common(p)


def build_parser(command: str | None = None, *, all_commands: bool = True) -> argparse.ArgumentParser:
    """The command's parser (subcommands grow, simulate, bake, preview, presets, bench).

    Args:
        command: fill in only this subcommand's flags (the others keep their one-line help); None with
            ``all_commands`` fills every one.
        all_commands: with ``command=None``: False builds the subcommand list only (``treesway --help``).
    """
    parser = _Parser(
        prog="treesway",
        description="Grow trees from L-system rules, simulate them swaying in wind, bake the motion to USD.",
        epilog=_EPILOG,
    )
    parser.add_argument("--version", action="version", version=f"treesway {__version__}")
    _add_common(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (short, _description) in _COMMAND_HELP.items():
        p = sub.add_parser(name, help=short, epilog=_EPILOG)
        if (command is None and all_commands) or name == command:
            _fill(name, p)
    return parser


# --------------------------------------------------------------------------------------------------
# Settings: defaults < config < flags


def _mapping_from_namespace(ns: argparse.Namespace) -> dict:
    """The settings flags the user typed, as a TOML-like mapping (tables for wind/material/placement)."""
    from treesway.config import TOP_LEVEL_OPTIONS

    known = {o.name for o in TOP_LEVEL_OPTIONS.values() if ns.command in o.commands}
    out: dict = {}
    for name, value in vars(ns).items():
        if "." in name:
            table, key = name.split(".", 1)
            out.setdefault(table, {})[key] = value
        elif name in known:
            out[name.replace("_", "-")] = value
    if "integrator_option" in vars(ns):
        out["integrator-options"] = dict(ns.integrator_option)
    if "source" in vars(ns):
        out["tree"] = ns.source
    return out


def _settings(ns: argparse.Namespace) -> BakeSettings:
    from pathlib import Path

    from treesway.config import BakeSettings, ConfigError, load_config, settings_from_mapping

    settings = BakeSettings()
    if "config" in vars(ns):
        path = Path(ns.config)
        data, text = load_config(path)
        settings = settings_from_mapping(data, source=str(path), text=text, folder=path.parent, base=settings)
    flags = _mapping_from_namespace(ns)
    try:
        return settings_from_mapping(flags, base=settings, source="command line", names=_FLAG_OF)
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


def crossing_summary(motion) -> str:
    """The branch-crossing line of a run (``sway.contact.crossing_summary``)."""
    from sway.contact import crossing_summary as summary

    return summary(motion)


def _motion_line(motion, seconds: float, settings: BakeSettings) -> str:
    s = motion.settings or {}
    integrator = s.get("integrator", settings.integrator)
    if isinstance(integrator, dict):
        integrator = integrator.get("name", settings.integrator)
    from sway.motion import ACCEPTABLE_STRETCH

    note = ""
    if motion.max_stretch > ACCEPTABLE_STRETCH:  # say which stretch is acceptable, and what to try
        note = (f" (above {ACCEPTABLE_STRETCH:g}, more than wood stretches: try a smaller --dt, --integrator implicit "
                "or a stiffer --youngs-modulus)")
    return (f"simulated {motion.frame_time[-1]:.2f} s at {motion.frame_rate:g} fps ({motion.frame_count} frames) "
            f"with {integrator} in {settings.wind.kind} wind; largest stretch {motion.max_stretch:.2e}{note} "
            f"({seconds:.2f} s)")


def speak_flags(text: str) -> str:
    """A Python-facing hint in the command line's words: ``dt`` -> ``--dt``, ``integrator='x'`` -> ``--integrator x``.

    The simulation's messages are written for Python callers; the command line shows the flags the
    user can type instead.
    """
    import re

    def option(m) -> str:
        inner = m.group(1)
        pairs = re.findall(r"'([\w-]+)':\s*'?([\w.+-]+)'?", inner)
        return " ".join(f"--integrator-option {k.replace('_', '-')}={v}" for k, v in pairs)

    text = re.sub(r"integrator_options=\{([^}]*)\}", option, text)
    text = re.sub(r"\b(integrator|reading)='([\w-]+)'", lambda m: f"--{m.group(1)} {m.group(2)}", text)
    text = re.sub(r"\baxial='([\w-]+)'", r"--integrator-option axial=\1", text)
    text = re.sub(r"\bstep dt\b", "step --dt", text)
    text = re.sub(r"\bdt=", "--dt ", text)
    text = re.sub(r"\bframe_rate\b", "--frame-rate", text)
    text = re.sub(r"\bmode_count\b", "mode-count", text)
    return text


# --------------------------------------------------------------------------------------------------
# Subcommands


def _cmd_grow(ns, say) -> int:
    from pathlib import Path

    from growth.atomic import write_text_atomic  # noqa: F401  (NodeTree.save writes atomically)
    from treesway.pipeline import grow_tree_report

    s = _settings(ns)
    check_suffix(ns.output, "tree", name="--output")
    check_folder(ns.output, name="--output")
    g = grow_tree_report(s.tree, placement=s.placement, steps=s.steps, seed=s.seed)
    g.tree.save(ns.output)
    say(_grow_line(g))
    say(f"wrote {ns.output} ({_size(Path(ns.output))})")
    return EXIT_OK


def _cmd_simulate(ns, say) -> int:
    from pathlib import Path

    import dataclasses
    import time

    from growth.nodes import NodeTree
    from treesway.pipeline import simulate_settings

    s = _settings(ns)
    check_suffix(ns.output, "motion", name="--output")
    check_folder(ns.output, name="--output")
    path = Path(ns.tree)
    if not path.is_file():
        raise FileNotFoundError(f"node tree file not found: {str(path)!r} (write one with 'treesway grow')")
    tree = NodeTree.load(path)
    t0 = time.perf_counter()
    with _progress(ns.quiet, s.frame_count) as bar:
        motion = simulate_settings(tree, s, progress=bar)
    if not motion.ok:
        what = "was stopped" if motion.status.value == "stretched" else "diverged"
        raise RunFailed(f"the simulation {what}: {speak_flags(motion.message)}; nothing was written")
    motion = dataclasses.replace(motion, settings={**motion.settings, "tree": path.stem})
    motion.save(ns.output)
    say(_motion_line(motion, time.perf_counter() - t0, s))
    say(crossing_summary(motion))
    say(f"wrote {ns.output} ({_size(Path(ns.output))})")
    return EXIT_OK


def _cmd_bake(ns, say) -> int:
    from pathlib import Path

    from treesway.pipeline import bake_settings

    s = _settings(ns)
    if ns.save_config:
        import os

        from growth.atomic import write_text_atomic
        from treesway.config import settings_to_toml

        saved = s
        if s.tree.endswith(".rules") or "/" in s.tree:  # config paths are relative to the config file
            saved = s.replace(tree=os.path.relpath(Path(s.tree).resolve(), Path(ns.save_config).resolve().parent))
        check_folder(ns.save_config, name="--save-config")
        write_text_atomic(ns.save_config, settings_to_toml(
            saved, header=f"treesway {__version__} bake settings: treesway bake --config {Path(ns.save_config).name}"))
        say(f"wrote {ns.save_config}")
    with _progress(ns.quiet, s.frame_count) as bar, \
            _progress(ns.quiet, s.frame_count, label="writing USD", unit="samples") as export_bar:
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
            raise RunFailed(f"{speak_flags(result.message)}; nothing was written")
        what = "was stopped" if result.motion.status.value == "stretched" else "diverged"
        raise RunFailed(f"the simulation {what}: {speak_flags(result.message)}; nothing was written")
    say(_motion_line(result.motion, result.seconds.get("simulate", 0.0), s))
    say(crossing_summary(result.motion))
    written = [f"{p} ({_size(p)})" for p in (result.output, result.preview, result.gif, result.motion_file)
               if p is not None]
    say("wrote " + ", ".join(written))
    return EXIT_OK


def _read_motion(path: Path):
    from sway.motion import Motion
    from treesway.values import OUTPUT_SUFFIXES

    if not path.is_file():
        raise FileNotFoundError(f"motion file not found: {str(path)!r}")
    if path.suffix.lower() in (*OUTPUT_SUFFIXES["usd"], ".usd"):
        from export.usd import read_motion

        return read_motion(path)
    if path.suffix.lower() not in OUTPUT_SUFFIXES["motion"]:
        raise UsageError(f"{path}: preview reads a motion .npz or a .usda/.usdc/.usdz file, not "
                         f"{path.suffix or 'no suffix'!r}")
    return Motion.load(path)


def _cmd_preview(ns, say) -> int:
    from pathlib import Path

    out = check_suffix(ns.output, "picture", name="--output")
    check_folder(out, name="--output")
    if ns.gif:
        check_suffix(ns.gif, "gif", name="--gif")
        check_folder(ns.gif, name="--gif")
    import treesway.preview as preview
    from treesway.transaction import OutputSet

    motion = _read_motion(Path(ns.input))
    opts = {"exaggerate": ns.exaggerate}
    if out.suffix.lower() == ".png":
        opts["moment_count"] = ns.moments
    with OutputSet() as outputs:  # the picture and the GIF: both replaced, or neither
        if out.suffix.lower() == ".gif":
            report = preview.render_gif(motion, outputs.stage(out), exaggerate=ns.exaggerate)
        else:
            report = preview.render_preview(motion, outputs.stage(out), **opts)
        if ns.gif:
            preview.render_gif(motion, outputs.stage(ns.gif), exaggerate=ns.exaggerate)
        outputs.commit()
    written = [str(out)] + ([str(ns.gif)] if ns.gif else [])
    say(f"largest tip sway {report.max_tip_displacement * 100:.1f} cm; wrote {', '.join(written)}")
    return EXIT_OK


def _cmd_presets(ns, say) -> int:
    from growth.presets import preset_description, preset_names
    from treesway.config import DEFAULT_PRESET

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


def _cmd_forest(ns, say) -> int:
    from treesway.forest.command import run_forest

    return run_forest(ns, say, progress=_progress, failed=RunFailed)


_COMMANDS = {
    "grow": _cmd_grow,
    "simulate": _cmd_simulate,
    "bake": _cmd_bake,
    "preview": _cmd_preview,
    "presets": _cmd_presets,
    "bench": _cmd_bench,
    "forest": _cmd_forest,
}


# --------------------------------------------------------------------------------------------------
# Errors -> exit status and one line (the one place)

# Exception types of a wrong request (exit 2); everything else is a failed run (exit 1).
_USAGE_ERRORS: tuple[type[BaseException], ...] = (UsageError,)  # ConfigError, UnknownNameError, BadValueError


def exit_status(exc: BaseException) -> int:
    """2 for a wrong request (:class:`treesway.values.UsageError` and its kinds), 130 for Ctrl-C, else 1."""
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(exc, _USAGE_ERRORS):
        return EXIT_USAGE
    return EXIT_FAILED


_exit_status = exit_status  # the earlier private name


def _message(exc: BaseException) -> str:
    import errno

    if (isinstance(exc, OSError) and exc.errno == errno.ENOSPC) or "No space left on device" in str(exc)[:100_000]:
        # (a library may report it as thousands of repeated lines, or name its own temporary file)
        return "no space left on the device; free some space or write elsewhere (no output was replaced)"
    if isinstance(exc, MemoryError):
        return "out of memory: give a shorter --duration, a lower --frame-rate or fewer nodes (--node-budget)"
    text = str(exc) or type(exc).__name__
    if isinstance(exc, KeyError):
        text = f"missing entry {text}"
    text = " ".join(text.split())  # one line
    if len(text) > 600:  # a library's repeated errors: the first part says it
        text = text[:600].rstrip() + " ..."
    return text


def _command_of(args: list[str]) -> str | None:
    """The subcommand named on the command line (the first word that is one), or None."""
    for a in args:
        if a in _COMMANDS:
            return a
        if not a.startswith("-"):
            return None
    return None


# Thread counts of the BLAS / OpenMP libraries numpy and scipy load (read once, when they load).
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_blas() -> bool:
    """Have the BLAS run on one thread in this process unless the user chose (``BLAS_THREAD_VARIABLES``).

    A tree's dense algebra is small (hundreds to a few thousand unknowns: the modal eigen-solve, the
    inverse statics), where BLAS threads gain little and on a busy machine cost a great deal: OpenBLAS's
    waiting threads made a 606 x 606 generalised ``eigh`` (the default bake's) 7.6 s on two threads
    against 0.35 s on one, under a load of 11 on this 2-core machine. One thread also makes a bake's bytes
    independent of the machine's core count (the BLAS's sums are split by thread). Only possible before
    numpy is imported (the command line's case); returns whether it was set.
    """
    import os

    if "numpy" in sys.modules:
        return False
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    return True


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``treesway`` command; returns the exit status (0 ok, 1 run failed, 2 usage, 130 interrupted).

    The BLAS runs single-threaded unless ``OPENBLAS_NUM_THREADS`` (or ``OMP_NUM_THREADS``,
    ``MKL_NUM_THREADS``) is set (:func:`single_threaded_blas`).
    """
    single_threaded_blas()
    args = list(sys.argv[1:] if argv is None else argv)
    command = _command_of(args)
    parser = build_parser(command, all_commands=False)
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
        print(f"treesway {ns.command}: interrupted; no output was replaced", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001  (the command's edge: every error becomes one line)
        if ns.debug:
            import traceback

            traceback.print_exc()
        print(f"treesway {ns.command}: error: {_message(exc)}", file=sys.stderr)
        return exit_status(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
