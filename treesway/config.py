"""Run settings of a bake (tree, wind, model, integrator, output) and their TOML configuration files."""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
import re
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "ConfigError",
    "DEFAULT_PRESET",
    "DEFAULT_WIND_OPTIONS",
    "BakeSettings",
    "TOP_LEVEL_OPTIONS",
    "SECTIONS",
    "load_config",
    "settings_to_toml",
    "settings_from_mapping",
    "did_you_mean",
    "docstring_attributes",
    "section_fields",
]

# The built-in default tree of `treesway bake` (a preset name from growth.presets).
DEFAULT_PRESET = "broadleaf"
# The default wind's options: a moderate breeze (Beaufort 4 is 5.5-7.9 m/s), turbulent.
DEFAULT_WIND_OPTIONS = {"speed": 7.0}


class ConfigError(ValueError):
    """A problem in a configuration file or option, with its place.

    ``str()`` reads ``"source:line:column: message"`` (line/column left out when unknown).
    """

    def __init__(self, message: str, *, source: str = "<config>", line: int = 0, column: int = 0) -> None:
        self.message = message
        self.source = source
        self.line = line
        self.column = column
        place = source
        if line:
            place += f":{line}"
            if column:
                place += f":{column}"
        super().__init__(f"{place}: {message}")


@dataclass(frozen=True)
class _Option:
    """One top-level setting: its Python type, what it means (with unit), and a check."""

    type: type | tuple
    help: str
    check: typing.Callable[[typing.Any], str | None] | None = None
    nullable: bool = False


def _positive(v) -> str | None:
    return None if (math.isfinite(v) and v > 0) else "must be > 0"


def _nonnegative_int(v) -> str | None:
    return None if v >= 0 else "must be >= 0"


# Top-level keys (TOML spelling = CLI flag spelling, kebab-case; snake_case is accepted too).
TOP_LEVEL_OPTIONS: dict[str, _Option] = {
    "tree": _Option(str, "preset name or path of a .rules file (a path in a config file is relative to that file)"),
    "steps": _Option(int, "derivation steps (default: the rules' own derivation length)", _nonnegative_int, True),
    "seed": _Option(int, "seed of every random choice: stochastic rules and turbulent wind "
                         "(default: the rules' own seed for growth, 0 for wind)", None, True),
    "reading": _Option(str, "node-model reading: balanced (conservative, default) or literal (the paper's, unstable)"),
    "integrator": _Option(str, "time integrator (implicit, verlet, symplectic-euler, modal, ...)"),
    "duration": _Option((int, float), "simulated time [s]", _positive),
    "frame-rate": _Option((int, float), "frames per second of the motion [1/s]", _positive),
    "dt": _Option((int, float), "fixed integration step [s] (default: the integrator picks a stable one)", _positive, True),
    "gravity": _Option(bool, "simulate gravity (the grown shape is the shape at rest under it)"),
    "up-axis": _Option(str, "up axis of the written USD stage: Z (default) or Y"),
    "reduce-tolerance": _Option((int, float), "drop USD time samples that linear interpolation "
                                              "reproduces within this distance [m]", _positive, True),
    "lod-tolerance": _Option((int, float), "level of detail: choose the cheapest node placement and method whose "
                                           "trial motion stays within this distance of a fine reference [m]",
                             _positive, True),
    "lod-camera-distance": _Option((int, float), "level of detail from the camera: its distance [m] "
                                                 "(with lod-pixels)", _positive, True),
    "lod-pixels": _Option((int, float), "level of detail from the camera: tolerated error in pixels of a "
                                        "1080-pixel, 40-degree view (with lod-camera-distance)", _positive, True),
    "output": _Option(str, "USD file to write (.usda, .usdc or .usdz)"),
    "preview": _Option((str, bool), "preview picture to write (.png), or false for none"),
    "gif": _Option((str, bool), "animated GIF of the sway to write, or false for none"),
    "motion": _Option((str, bool), "also write the motion (.npz) that 'treesway preview' reads, or false"),
}

# Tables of a config file: [wind] (kind + the wind's own options), [material], [placement],
# [integrator-options] (keyword options of the chosen integrator, e.g. the modal method's mode-count).
SECTIONS = ("wind", "material", "placement", "integrator-options")


@dataclass(frozen=True)
class BakeSettings:
    """Everything a bake depends on; one record, so a bake can be repeated from a file.

    Attributes:
        tree: preset name or rule-file path.
        steps: derivation steps (None: the rules' own).
        seed: seed of stochastic rules and turbulence (None: the rules' seed; 0 for wind).
        wind: wind kind (``"gust"``, ``"sine"``, ``"turbulent"``, ``"calm"``).
        wind_options: options of that wind (SI units; angles in degrees as written by the user).
        material: :class:`sway.material.Material` fields that differ from the defaults (SI units).
        placement: ``growth.nodes.NodePlacement`` fields that differ from the defaults [m].
        reading: node-model reading name.
        integrator: integrator name.
        integrator_options: keyword options of that integrator's constructor.
        duration: simulated time [s].
        frame_rate: frames per second [1/s].
        dt: fixed step [s] or None (automatic).
        gravity: gravity on or off.
        up_axis: ``"Z"`` or ``"Y"``.
        reduce_tolerance: time-sample reduction tolerance [m] or None.
        lod_tolerance: [m] or None; choose the level of detail (placement and method) by trials.
        lod_camera_distance: [m] or None; lod_pixels: [px] or None: the tolerance from a camera.
        output: USD path.
        preview: PNG path or None (by default the output's name with ``.png``).
        gif: GIF path or None.
        motion: path of a motion ``.npz`` to write too, or None.
    """

    tree: str = DEFAULT_PRESET
    steps: int | None = None
    seed: int | None = None
    wind: str = "turbulent"
    wind_options: dict = field(default_factory=lambda: dict(DEFAULT_WIND_OPTIONS))
    material: dict = field(default_factory=dict)
    placement: dict = field(default_factory=dict)
    reading: str = "balanced"
    integrator: str = "implicit"
    integrator_options: dict = field(default_factory=dict)
    duration: float = 4.0
    frame_rate: float = 24.0
    dt: float | None = None
    gravity: bool = True
    up_axis: str = "Z"
    reduce_tolerance: float | None = None
    lod_tolerance: float | None = None
    lod_camera_distance: float | None = None
    lod_pixels: float | None = None
    output: str = "tree.usda"
    preview: str | None = "tree.png"
    gif: str | None = None
    motion: str | None = None

    def to_dict(self) -> dict:
        """Plain data (TOML/JSON-friendly; None values left out), in config-file spelling."""
        out: dict = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in ("wind_options",):
                continue
            if value is None and f.name in ("preview", "gif", "motion"):
                value = False  # "no picture" (None elsewhere means "the default", which is left out)
            if value is None:
                continue
            key = f.name.replace("_", "-")
            if f.name == "wind":
                out["wind"] = {"kind": value, **{_kebab(k): v for k, v in sorted(self.wind_options.items())}}
            elif isinstance(value, dict):
                out[key] = {_kebab(k): v for k, v in sorted(value.items())}
            else:
                out[key] = value
        return out

    def replace(self, **changes) -> "BakeSettings":
        return dataclasses.replace(self, **changes)


def _toml_value(value, *, where: str) -> str:
    import json

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where}: {value!r} cannot be written to TOML")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where=where) for v in value) + "]"
    raise TypeError(f"{where}: cannot write {type(value).__name__} {value!r} to TOML")


def settings_to_toml(settings: "BakeSettings", *, header: str = "") -> str:
    """The settings as a TOML config file that ``--config`` reads back to the same settings."""
    data = settings.to_dict()
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    for key, value in data.items():
        if key not in tables:
            lines.append(f"{key} = {_toml_value(value, where=key)}")
    for key, table in tables.items():
        if not table:
            continue
        lines.append("")
        lines.append(f"[{key}]")
        for k, v in table.items():
            lines.append(f"{k} = {_toml_value(v, where=f'{key}.{k}')}")
    return "\n".join(lines) + "\n"


def docstring_attributes(obj) -> dict[str, str]:
    """``name -> description`` from the ``Attributes:`` (or ``Args:``) section of a Google docstring."""
    doc = inspect.getdoc(obj) or ""
    out: dict[str, str] = {}
    inside = False
    current = None
    for line in doc.splitlines():
        stripped = line.strip()
        if stripped in ("Attributes:", "Args:"):
            inside = True
            continue
        if not inside:
            continue
        if stripped and not line.startswith(" ") and stripped.endswith(":"):
            inside = False
            continue
        m = re.match(r"^\s{2,8}(\w+)(?:\s*\([^)]*\))?:\s*(.*)$", line)
        if m and (line.startswith("    ") and not line.startswith("        ")):
            current = m.group(1)
            out[current] = m.group(2).strip()
        elif current and stripped:
            out[current] += " " + stripped
    return out


def section_fields(cls) -> dict[str, tuple[type, str]]:
    """Options of a dataclass or class: ``name -> (type, help)``, from its fields or ``__init__``."""
    helps = docstring_attributes(cls)
    out: dict[str, tuple[type, str]] = {}
    if dataclasses.is_dataclass(cls):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.init and not f.name.startswith("_"):
                out[f.name] = (hints.get(f.name, object), helps.get(f.name, ""))
        return out
    init = cls.__init__
    helps = {**docstring_attributes(init), **helps}
    try:
        hints = typing.get_type_hints(init)
    except Exception:  # noqa: BLE001  (an unresolvable annotation only costs us the type check)
        hints = {}
    for name, p in inspect.signature(init).parameters.items():
        if name == "self" or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        out[name] = (hints.get(name, object), helps.get(name, ""))
    return out


def did_you_mean(word: str, choices) -> str:
    """``" (did you mean 'duration'?)"`` for a near miss among ``choices``, else ``""``."""
    import difflib

    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.75)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _kebab(key: str) -> str:
    return key.replace("_", "-")


def _snake(key: str) -> str:
    return key.replace("-", "_")


def _key_place(text: str | None, table: str | None, key: str) -> tuple[int, int]:
    """(line, column) of ``key`` inside ``[table]`` (or the top level) of TOML text; (0, 0) if not found."""
    if not text:
        return 0, 0
    current = None
    spellings = {key, _kebab(key), _snake(key)}
    pattern = re.compile(r"^(\s*)(\"?)([A-Za-z0-9_\-]+)\2\s*=")
    for number, line in enumerate(text.splitlines(), start=1):
        header = re.match(r"^\s*\[\s*([A-Za-z0-9_\-.]+)\s*\]", line)
        if header:
            current = header.group(1)
            if table is None or _snake(current) != _snake(table):
                if key in spellings and current in spellings and table is None:
                    return number, line.index(current) + 1
            continue
        m = pattern.match(line)
        if m and m.group(3) in spellings:
            if (table is None and current is None) or (table is not None and current is not None and _snake(current) == _snake(table)):
                return number, len(m.group(1)) + 1
    return 0, 0


def load_config(path: str | os.PathLike) -> tuple[dict, str]:
    """Read a TOML configuration file.

    Returns:
        ``(mapping, text)``: the parsed tables and the file's text (for error places).

    Raises:
        FileNotFoundError: the file does not exist (message names it).
        ConfigError: the file is not valid TOML (file, line and column).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"config file not found: {str(p)!r}")
    text = p.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        line, col = (int(m.group(1)), int(m.group(2))) if m else (0, 0)
        if not m and "(at end of document)" in msg:
            line = max(1, len(text.splitlines()))
        msg = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", msg)
        raise ConfigError(f"not valid TOML: {msg}", source=str(p), line=line, column=col) from None
    return data, text


def _check_type(value, expected, *, name: str, source: str, place: tuple[int, int], nullable: bool = False):
    """Check a plain TOML value against a Python type (int is accepted where float is)."""
    if value is None and nullable:
        return None
    ok_types: tuple
    if expected in (float, "float"):
        ok_types = (int, float)
    elif isinstance(expected, tuple):
        ok_types = expected
    elif expected is object or expected is typing.Any:
        return value
    else:
        origin = typing.get_origin(expected)
        if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
            args = [a for a in typing.get_args(expected) if a is not type(None)]
            if len(typing.get_args(expected)) > len(args) and value is None:
                return None
            for a in args:
                try:
                    return _check_type(value, a, name=name, source=source, place=place)
                except ConfigError:
                    continue
            raise ConfigError(
                f"{name} = {value!r} has the wrong type (expected {expected})",
                source=source, line=place[0], column=place[1],
            )
        if origin is tuple:
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"{name} = {value!r} must be a list", source=source, line=place[0], column=place[1])
            return tuple(value)
        if isinstance(expected, type) and issubclass(expected, str) and isinstance(value, str):
            return value
        ok_types = (expected,) if isinstance(expected, type) else (object,)
    if isinstance(value, bool) and bool not in ok_types:
        raise ConfigError(f"{name} = {value!r} must be a number, not true/false",
                          source=source, line=place[0], column=place[1])
    if not isinstance(value, ok_types):
        names = "/".join(t.__name__ for t in ok_types)
        raise ConfigError(f"{name} = {value!r} has the wrong type (expected {names})",
                          source=source, line=place[0], column=place[1])
    if isinstance(value, int) and float in ok_types and not isinstance(value, bool):
        return float(value)
    return value


def settings_from_mapping(
    data: dict,
    *,
    base: BakeSettings | None = None,
    source: str = "<config>",
    text: str | None = None,
    folder: str | os.PathLike | None = None,
    section_classes: dict[str, type] | None = None,
) -> BakeSettings:
    """Settings from a TOML-like mapping, on top of ``base``.

    Args:
        data: top-level keys of :data:`TOP_LEVEL_OPTIONS` and the tables of :data:`SECTIONS`.
        base: settings the mapping overrides (default: :class:`BakeSettings` defaults).
        source: name used in error messages (the config file).
        text: the file's text, so errors name the key's line and column.
        folder: rule-file paths are resolved relative to this folder (the config file's).
        section_classes: class checked for each table's keys (``"material"`` -> Material,
            ``"placement"`` -> NodePlacement); a table without a class is taken as it is.

    Raises:
        ConfigError: an unknown key (named, with the valid ones), a value of the wrong type or out of
            range.
    """
    base = BakeSettings() if base is None else base
    classes = section_classes or {}
    changes: dict = {}
    for raw_key, value in data.items():
        key = _kebab(raw_key)
        if key in SECTIONS:
            if not isinstance(value, dict):
                place = _key_place(text, None, raw_key)
                raise ConfigError(f"[{key}] must be a table", source=source, line=place[0], column=place[1])
            changes.update(_section(key, value, base, classes.get(key), source=source, text=text))
            continue
        if key not in TOP_LEVEL_OPTIONS:
            place = _key_place(text, None, raw_key)
            valid = ", ".join(sorted([*TOP_LEVEL_OPTIONS, *(f"[{s}]" for s in SECTIONS)]))
            hint = did_you_mean(key, [*TOP_LEVEL_OPTIONS, *SECTIONS])
            raise ConfigError(f"unknown key {raw_key!r}{hint}; valid keys: {valid}", source=source,
                              line=place[0], column=place[1])
        opt = TOP_LEVEL_OPTIONS[key]
        place = _key_place(text, None, raw_key)
        value = _check_type(value, opt.type, name=key, source=source, place=place, nullable=opt.nullable)
        if value is not None and opt.check is not None and not isinstance(value, (str, bool)):
            problem = opt.check(value)
            if problem:
                raise ConfigError(f"{key} = {value!r} {problem}", source=source, line=place[0], column=place[1])
        if key in ("preview", "gif", "motion"):
            if value is True:
                raise ConfigError(f"{key} = true: give a file name, or false for none",
                                  source=source, line=place[0], column=place[1])
            value = value or None
        if key == "tree" and folder is not None and _looks_like_path(value):
            if not Path(value).is_absolute():
                value = os.path.normpath(Path(folder) / value)
        changes[_snake(key)] = value
    # The preview sits beside the USD file unless it was named: `-o poplar.usdc` gives poplar.png.
    if "output" in changes and "preview" not in changes and base.preview == _beside(base.output):
        changes["preview"] = _beside(changes["output"])
    return dataclasses.replace(base, **changes)


def _beside(output: str) -> str:
    """The default preview of a USD path: the same name with ``.png``."""
    return str(Path(output).with_suffix(".png"))


def _looks_like_path(text: str) -> bool:
    return text.endswith(".rules") or "/" in text or os.sep in text


def _section(key: str, table: dict, base: BakeSettings, cls, *, source: str, text: str | None) -> dict:
    if key == "wind":
        table = dict(table)
        kind = table.pop("kind", None)
        out: dict = {}
        if kind is not None:
            if not isinstance(kind, str):
                place = _key_place(text, "wind", "kind")
                raise ConfigError(f"wind.kind = {kind!r} must be a name", source=source, line=place[0], column=place[1])
            out["wind"] = kind
        options = {} if kind is not None and kind != base.wind else dict(base.wind_options)
        for k, v in table.items():
            options[_snake(k)] = v
        out["wind_options"] = options
        return out
    fields_ = section_fields(cls) if cls is not None else None
    merged = dict(getattr(base, _snake(key)))
    for raw, v in table.items():
        name = _snake(raw)
        place = _key_place(text, key, raw)
        if fields_ is not None:
            if name not in fields_:
                valid = ", ".join(_kebab(n) for n in fields_)
                hint = did_you_mean(_kebab(name), [_kebab(n) for n in fields_])
                raise ConfigError(f"unknown key {raw!r} in [{key}]{hint}; valid keys: {valid}",
                                  source=source, line=place[0], column=place[1])
            v = _check_type(v, fields_[name][0], name=f"{key}.{_kebab(name)}", source=source, place=place)
        merged[name] = v
    return {_snake(key): merged}
