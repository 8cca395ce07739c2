"""The forest scene file (TOML): species mix, tree count or density on an area, ground, camera, wind, timing.

An example (docs/forest.md has every key)::

    name = "park"
    seed = 7
    count = 20                     # or: density = 0.02  [trees / m^2]
    area = [40.0, 30.0]            # [m] x and y extent, centred on `center`
    duration = 2.0                 # [s]
    frame-rate = 24.0              # [1/s]
    pixel-tolerance = 0.5          # [px] the level of detail's bound on the projected motion error
    prototype-count = 3            # baked prototypes per species for the distant trees

    [[species]]
    tree = "quaking_aspen"         # a preset name, or a .rules / species file relative to this file
    weight = 3.0

    [ground]                       # flat (height = 0 m), or a height map:
    kind = "heightmap"
    image = "hills.png"            # grey image: black = height-range[0], white = height-range[1]
    size = [120.0, 120.0]          # [m] the image's extent, centred on the origin (row 0 is +y)
    height-range = [0.0, 8.0]      # [m]

    [camera]
    position = [0.0, -45.0, 6.0]   # [m]
    target = [0.0, 0.0, 3.0]       # [m]
    vertical-fov = 40.0            # [deg]
    width = 1920                   # [px]
    height = 1080                  # [px]

    [wind]                         # the wind of a bake (treesway bake's [wind] table)
    kind = "turbulent"
    speed = 7.0

    [bake]                         # other settings of every tree's bake (treesway bake's config keys)
    integrator = "auto"

Errors name the file, the line and column of the key, and the key (like ``treesway bake --config``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from treesway.config import BakeSettings, ConfigError, WindSettings, did_you_mean

__all__ = ["Scene", "SpeciesEntry", "Ground", "CameraSettings", "load_scene", "scene_from_mapping",
           "SCENE_KEYS", "BAKE_KEYS_OWNED_BY_SCENE"]

# Top-level keys of a scene file, and its tables.
SCENE_KEYS = ("name", "seed", "count", "density", "area", "center", "duration", "frame-rate", "pixel-tolerance",
              "prototype-count")
SCENE_TABLES = ("species", "ground", "camera", "wind", "bake")
# BakeSettings fields the scene sets itself (not allowed in [bake]).
BAKE_KEYS_OWNED_BY_SCENE = ("tree", "seed", "wind", "duration", "frame-rate", "output", "preview", "gif", "motion",
                            "lod-tolerance", "lod-camera-distance", "lod-pixels", "up-axis")
# The most trees a scene may ask for (each is a task and a layer file).
MAX_TREE_COUNT = 1_000_000


@dataclass(frozen=True)
class SpeciesEntry:
    """One species of the mix.

    Attributes:
        source: preset name or rule/species file path (resolved against the scene file's folder).
        weight: relative share of the trees (> 0).
        name: label of the species (default: the preset name or the file's stem).
        spacing: [m] least distance to a neighbour of the same species (None: from the grown tree's
            crown diameter, see :func:`treesway.forest.placement.species_spacing`).
    """

    source: str
    weight: float = 1.0
    name: str = ""
    spacing: float | None = None


@dataclass(frozen=True)
class Ground:
    """The ground the trees stand on.

    Attributes:
        kind: ``"flat"`` or ``"heightmap"``.
        height: [m] height of flat ground.
        image: path of the height-map image (grey; any Pillow format), for ``"heightmap"``.
        size: [m] (x, y) extent of the image, centred on the origin; image row 0 is the +y edge.
        height_range: [m] heights of black and of white.
    """

    kind: str = "flat"
    height: float = 0.0
    image: str | None = None
    size: tuple[float, float] = (100.0, 100.0)
    height_range: tuple[float, float] = (0.0, 10.0)


@dataclass(frozen=True)
class CameraSettings:
    """The scene camera as written (the vertical field of view in degrees, as in the file).

    Attributes:
        position: [m] camera position.
        target: [m] point looked at.
        vertical_fov: [deg] vertical field of view, in (0, 180).
        width: [px] image width; height: [px] image height.
    """

    position: tuple[float, float, float] = (0.0, -50.0, 5.0)
    target: tuple[float, float, float] = (0.0, 0.0, 3.0)
    vertical_fov: float = 40.0
    width: int = 1920
    height: int = 1080

    def build(self):
        """The :class:`treesway.forest.camera.Camera` (the field of view in radians)."""
        from treesway.forest.camera import Camera

        return Camera(self.position, self.target, math.radians(self.vertical_fov), self.width, self.height)


@dataclass(frozen=True)
class Scene:
    """A forest scene (SI units; degrees only in the file).

    Attributes:
        species: the species mix (:class:`SpeciesEntry`, at least one).
        count: number of trees (given, or density times the area, rounded).
        area: [m] (x, y) extent of the planted rectangle, centred on ``center``.
        center: [m] (x, y) centre of the area.
        seed: seed of every random choice of the scene (placement, growth seeds, yaw).
        ground: the :class:`Ground`.
        camera: the :class:`CameraSettings`.
        wind: the one wind of the scene (:class:`treesway.config.WindSettings`).
        duration: [s] simulated time; frame_rate: [1/s] frames per second of the stage.
        pixel_tolerance: [px] the level of detail's bound on the projected motion error (default 0.5).
        prototype_count: prototypes baked per species for the trees that reuse one.
        bake: the settings of every tree's bake (:class:`treesway.config.BakeSettings`; tree, seed,
            wind, duration, frame rate and outputs are set per tree).
        name: the scene's name; source: the file it was read from ("" when built in Python).
        density: [1/m^2] the density it was given by, or None (given as a count).
    """

    species: tuple[SpeciesEntry, ...]
    count: int
    area: tuple[float, float] = (50.0, 50.0)
    center: tuple[float, float] = (0.0, 0.0)
    seed: int = 0
    ground: Ground = field(default_factory=Ground)
    camera: CameraSettings = field(default_factory=CameraSettings)
    wind: WindSettings = field(default_factory=WindSettings)
    duration: float = 4.0
    frame_rate: float = 24.0
    pixel_tolerance: float = 0.5
    prototype_count: int = 3
    bake: BakeSettings = field(default_factory=lambda: BakeSettings(preview=None))
    name: str = ""
    source: str = ""
    density: float | None = None

    def __post_init__(self) -> None:
        if not self.species:
            raise ValueError("Scene.species must name at least one species")
        if isinstance(self.count, bool) or not isinstance(self.count, int) or not 1 <= self.count <= MAX_TREE_COUNT:
            raise ValueError(f"Scene.count must be an integer in [1, {MAX_TREE_COUNT:,}], got {self.count!r}")

    def to_dict(self) -> dict:
        """Plain data (JSON/TOML-friendly) in the file's spelling: what the stage records in its metadata."""
        def plain(v):
            return list(v) if isinstance(v, tuple) else v

        ground = {k.replace("_", "-"): plain(v) for k, v in dataclasses.asdict(self.ground).items() if v is not None}
        if self.ground.kind == "flat":
            ground = {"kind": "flat", "height": self.ground.height}
        camera = {k.replace("_", "-"): plain(v) for k, v in dataclasses.asdict(self.camera).items()}
        bake = {k: v for k, v in self.bake.to_dict().items()
                if k not in BAKE_KEYS_OWNED_BY_SCENE and v not in ({}, None)}
        out = {
            "name": self.name, "seed": self.seed, "count": self.count, "area": list(self.area),
            "center": list(self.center), "duration": self.duration, "frame-rate": self.frame_rate,
            "pixel-tolerance": self.pixel_tolerance, "prototype-count": self.prototype_count,
            "species": [{"tree": s.source, "weight": s.weight, "name": s.name,
                         **({"spacing": s.spacing} if s.spacing is not None else {})} for s in self.species],
            "ground": ground, "camera": camera,
            "wind": {"kind": self.wind.kind, **{k.replace("_", "-"): plain(v) for k, v in sorted(self.wind.options.items())}},
            "bake": bake,
        }
        if self.density is not None:
            out["density"] = self.density
        return out


# --------------------------------------------------------------------------------------------------
# Places of keys in the text (file:line:column)


_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_\-.\"]+)\s*\]\]?")
_KEY = re.compile(r"^\s*(\"?)([A-Za-z0-9_\-]+)\1\s*=")


def _place(text: str | None, table: str | None, key: str | None, nth: int = 0) -> tuple[int, int]:
    """(line, column) of ``key`` in ``[table]`` (the ``nth`` ``[[table]]``; top level for None), or of the
    table's header when ``key`` is None; (0, 0) when not found."""
    if not text:
        return 0, 0
    current, seen = None, -1

    def spell(s: str) -> str:
        return s.replace("_", "-").strip('"')

    for number, line in enumerate(text.splitlines(), start=1):
        h = _HEADER.match(line)
        if h:
            current = spell(h.group(2))
            if table is not None and current == spell(table):
                seen += 1
                if key is None and seen == nth:
                    return number, line.index(h.group(1)) + 1
            continue
        if key is None:
            continue
        m = _KEY.match(line)
        if not m or spell(m.group(2)) != spell(key):
            continue
        if table is None and current is None:
            return number, line.index(m.group(2)) + 1
        if table is not None and current == spell(table) and seen == nth:
            return number, line.index(m.group(2)) + 1
    return 0, 0


class _Reader:
    """Checks values of one scene file and raises ConfigErrors at their place."""

    def __init__(self, source: str, text: str | None) -> None:
        self.source = source
        self.text = text

    def fail(self, message: str, table: str | None = None, key: str | None = None, nth: int = 0) -> ConfigError:
        line, column = _place(self.text, table, key, nth)
        if not line and table is not None:
            line, column = _place(self.text, table, None, nth)
        return ConfigError(message, source=self.source, line=line, column=column)

    def label(self, table: str | None, key: str, nth: int | None = None) -> str:
        if table is None:
            return key
        return f"[[{table}]] #{nth + 1} {key}" if nth is not None else f"[{table}] {key}"

    def number(self, value, table, key, *, minimum=None, strict=False, maximum=None, integer=False, nth=None,
               unit=""):
        name = self.label(table, key, nth)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
            kind = "an integer" if integer else "a number"
            raise self.fail(f"{name} = {value!r} must be {kind}{f' [{unit}]' if unit else ''}", table, key, nth or 0)
        v = int(value) if integer else float(value)
        if not math.isfinite(v):
            raise self.fail(f"{name} = {value!r} must be finite", table, key, nth or 0)
        if minimum is not None and (v <= minimum if strict else v < minimum):
            raise self.fail(f"{name} = {value!r} must be {'>' if strict else '>='} {minimum:g}"
                            f"{f' {unit}' if unit else ''}", table, key, nth or 0)
        if maximum is not None and v > maximum:
            raise self.fail(f"{name} = {value!r} must be <= {maximum:g}{f' {unit}' if unit else ''}", table, key,
                            nth or 0)
        return v

    def vector(self, value, table, key, size: int, *, minimum=None, strict=False, unit="m", nth=None):
        name = self.label(table, key, nth)
        if not isinstance(value, list) or len(value) != size:
            raise self.fail(f"{name} = {value!r} must be a list of {size} numbers [{unit}]", table, key, nth or 0)
        return tuple(self.number(v, table, key, minimum=minimum, strict=strict, nth=nth, unit=unit) for v in value)

    def text_value(self, value, table, key, nth=None) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(f"{self.label(table, key, nth)} = {value!r} must be a text", table, key, nth or 0)
        return value

    def unknown(self, keys, valid, table=None, nth=None) -> None:
        for k in keys:
            if k not in valid:
                where = "" if table is None else (f" in [[{table}]] #{nth + 1}" if nth is not None else f" in [{table}]")
                raise self.fail(f"unknown key {k!r}{where}{did_you_mean(k, valid)}; valid keys: {', '.join(valid)}",
                                table, k, nth or 0)


# --------------------------------------------------------------------------------------------------
# Reading


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene file (TOML).

    Raises:
        FileNotFoundError: the file (or a rule file or height map it names) does not exist.
        treesway.config.ConfigError: bad TOML, an unknown key, a value of the wrong type or out of
            range, with the file, line and column and the key.
    """
    from treesway.config import load_config

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"scene file not found: {str(p)!r}")
    data, text = load_config(p)
    return scene_from_mapping(data, source=str(p), text=text, folder=p.parent)


def scene_from_mapping(data: dict, *, source: str = "<scene>", text: str | None = None,
                       folder: str | os.PathLike | None = None) -> Scene:
    """A :class:`Scene` from the parsed TOML of a scene file (``text`` gives the errors their places)."""
    r = _Reader(source, text)
    folder = Path(folder) if folder is not None else Path(".")
    keys = {k.replace("_", "-"): v for k, v in data.items()}
    r.unknown(keys, [*SCENE_KEYS, *SCENE_TABLES])
    for table in ("ground", "camera", "wind", "bake"):
        if table in keys and not isinstance(keys[table], dict):
            raise r.fail(f"{table} must be a table ([{table}])", None, table)
    kw: dict[str, Any] = {}
    if "name" in keys:
        kw["name"] = r.text_value(keys["name"], None, "name")
    if "seed" in keys:
        kw["seed"] = int(r.number(keys["seed"], None, "seed", minimum=0, integer=True))
    area = r.vector(keys["area"], None, "area", 2, minimum=0.0, strict=True) if "area" in keys else Scene.area
    kw["area"] = area
    if "center" in keys:
        kw["center"] = r.vector(keys["center"], None, "center", 2)
    if "count" in keys and "density" in keys:
        raise r.fail("give count or density, not both", None, "density")
    if "count" in keys:
        kw["count"] = int(r.number(keys["count"], None, "count", minimum=1, maximum=MAX_TREE_COUNT, integer=True))
    elif "density" in keys:
        density = r.number(keys["density"], None, "density", minimum=0.0, strict=True, unit="1/m^2")
        count = int(round(density * area[0] * area[1]))
        if count < 1:
            raise r.fail(f"density = {density:g} per m^2 on {area[0]:g} x {area[1]:g} m is no tree: give a higher "
                         "density or a larger area", None, "density")
        if count > MAX_TREE_COUNT:
            raise r.fail(f"density = {density:g} per m^2 on {area[0]:g} x {area[1]:g} m is {count:,} trees; the limit "
                         f"is {MAX_TREE_COUNT:,}", None, "density")
        kw["count"], kw["density"] = count, density
    else:
        raise r.fail("the scene needs count = N (trees) or density = D (trees per m^2, on the area)")
    if "duration" in keys:
        kw["duration"] = r.number(keys["duration"], None, "duration", minimum=0.0, strict=True, unit="s")
    if "frame-rate" in keys:
        kw["frame_rate"] = r.number(keys["frame-rate"], None, "frame-rate", minimum=0.0, strict=True, unit="1/s")
    if "pixel-tolerance" in keys:
        kw["pixel_tolerance"] = r.number(keys["pixel-tolerance"], None, "pixel-tolerance", minimum=0.0, strict=True,
                                         unit="px")
    if "prototype-count" in keys:
        kw["prototype_count"] = int(r.number(keys["prototype-count"], None, "prototype-count", minimum=1,
                                             integer=True))
    kw["species"] = _species(r, keys.get("species"), folder)
    kw["ground"] = _ground(r, keys.get("ground", {}), folder)
    kw["camera"] = _camera(r, keys.get("camera", {}))
    if "wind" in keys:
        kw["wind"] = _settings_table(r, "wind", {"wind": keys["wind"]}).wind
    kw["bake"] = _bake(r, keys.get("bake", {}), folder)
    duration, frame_rate = kw.get("duration", Scene.duration), kw.get("frame_rate", Scene.frame_rate)
    try:
        from treesway.pipeline import check_frame_count

        check_frame_count(duration, frame_rate)
    except ValueError as exc:
        raise r.fail(str(exc), None, "duration" if "duration" in keys else "frame-rate") from None
    scene = Scene(source=source, **kw)
    _check_ground_covers(r, scene, keys)
    return scene


def _species(r: _Reader, value, folder: Path) -> tuple[SpeciesEntry, ...]:
    from growth.presets import preset_names

    if value is None:
        raise r.fail("the scene needs at least one [[species]] table (tree = a preset name or a rule file)")
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value) or not value:
        raise r.fail("species must be an array of tables ([[species]] with tree = ...)", None, "species")
    out = []
    valid = ("tree", "weight", "name", "spacing")
    for i, table in enumerate(value):
        t = {k.replace("_", "-"): v for k, v in table.items()}
        r.unknown(t, valid, "species", i)
        if "tree" not in t:
            raise r.fail(f"[[species]] #{i + 1} needs tree = a preset name or a rule file", "species", None, i)
        tree = r.text_value(t["tree"], "species", "tree", i)
        looks_like_path = "/" in tree or os.sep in tree or Path(tree).suffix != ""
        if looks_like_path:
            p = Path(tree)
            if not p.is_absolute():
                p = folder / p
            if not p.is_file():
                raise r.fail(f"[[species]] #{i + 1} tree = {tree!r}: file not found ({p})", "species", "tree", i)
            source = os.path.abspath(p)  # workers may run in another folder
            name = Path(tree).stem
        else:
            if tree not in preset_names():
                from treesway.values import UnknownNameError

                raise r.fail(f"[[species]] #{i + 1} tree: {UnknownNameError('preset', tree, preset_names())} (or "
                             "give the path of a .rules file)", "species", "tree", i)
            source, name = tree, tree
        weight = r.number(t.get("weight", 1.0), "species", "weight", minimum=0.0, strict=True, nth=i)
        if "name" in t:
            name = r.text_value(t["name"], "species", "name", i)
        spacing = None
        if "spacing" in t:
            spacing = r.number(t["spacing"], "species", "spacing", minimum=0.0, strict=True, nth=i, unit="m")
        out.append(SpeciesEntry(source=source, weight=weight, name=name, spacing=spacing))
    names = [s.name for s in out]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise r.fail(f"[[species]] #{i + 1}: the name {n!r} is used twice (give each species its own name = ...)",
                         "species", "name" if "name" in value[i] else "tree", i)
    return tuple(out)


def _ground(r: _Reader, t: dict, folder: Path) -> Ground:
    t = {k.replace("_", "-"): v for k, v in t.items()}
    r.unknown(t, ("kind", "height", "image", "size", "height-range"), "ground")
    kind = t.get("kind", "flat")
    if kind not in ("flat", "heightmap"):
        raise r.fail(f"[ground] kind = {kind!r}: valid kinds: flat, heightmap", "ground", "kind")
    if kind == "flat":
        extra = [k for k in ("image", "size", "height-range") if k in t]
        if extra:
            raise r.fail(f"[ground] {extra[0]} is for kind = \"heightmap\" (this ground is flat)", "ground", extra[0])
        return Ground(kind="flat", height=r.number(t.get("height", 0.0), "ground", "height", unit="m"))
    if "height" in t:
        raise r.fail("[ground] height is for flat ground; a height map gives height-range = [low, high]", "ground",
                     "height")
    if "image" not in t:
        raise r.fail("[ground] kind = \"heightmap\" needs image = a grey picture of the heights", "ground", "kind")
    image = Path(r.text_value(t["image"], "ground", "image"))
    if not image.is_absolute():
        image = folder / image
    if not image.is_file():
        raise r.fail(f"[ground] image = {t['image']!r}: file not found ({image})", "ground", "image")
    try:
        from PIL import Image

        with Image.open(image) as im:
            im.verify()
    except Exception as exc:  # noqa: BLE001  (Pillow raises many kinds for a bad picture)
        raise r.fail(f"[ground] image = {t['image']!r}: not a readable picture ({exc})", "ground", "image") from None
    size = r.vector(t["size"], "ground", "size", 2, minimum=0.0, strict=True) if "size" in t else Ground.size
    rng = r.vector(t["height-range"], "ground", "height-range", 2) if "height-range" in t else Ground.height_range
    if rng[1] < rng[0]:
        raise r.fail(f"[ground] height-range = {list(rng)}: the first (black) must not be above the second (white)",
                     "ground", "height-range")
    return Ground(kind="heightmap", image=os.path.abspath(image), size=size, height_range=rng)


def _camera(r: _Reader, t: dict) -> CameraSettings:
    t = {k.replace("_", "-"): v for k, v in t.items()}
    r.unknown(t, ("position", "target", "vertical-fov", "width", "height"), "camera")
    kw: dict = {}
    if "position" in t:
        kw["position"] = r.vector(t["position"], "camera", "position", 3)
    if "target" in t:
        kw["target"] = r.vector(t["target"], "camera", "target", 3)
    if "vertical-fov" in t:
        kw["vertical_fov"] = r.number(t["vertical-fov"], "camera", "vertical-fov", minimum=0.0, strict=True,
                                      maximum=179.0, unit="deg")
    for k in ("width", "height"):
        if k in t:
            kw[k] = int(r.number(t[k], "camera", k, minimum=1, integer=True, unit="px"))
    cam = CameraSettings(**kw)
    if math.dist(cam.position, cam.target) < 1e-9:
        raise r.fail("[camera] target is the camera's position: give a point to look at", "camera",
                     "target" if "target" in t else "position")
    return cam


def _settings_table(r: _Reader, table: str, mapping: dict) -> BakeSettings:
    """BakeSettings from ``mapping`` through the bake's own checks; errors placed in this file."""
    from treesway.config import settings_from_mapping

    try:
        return settings_from_mapping(mapping, base=BakeSettings(preview=None), source=r.source)
    except ConfigError as exc:
        message = exc.message
        unknown = re.search(r"takes no option '([\w-]+)'", message)
        if unknown:  # the bake's message starts with the key it checked last; name the unknown one
            key = next((k for k in mapping.get(table, {}) if k.replace("-", "_") == unknown.group(1).replace("-", "_")),
                       unknown.group(1))
            message = message[message.index("wind "):] if "wind " in message else message
        else:
            key = _key_named(message, mapping.get(table, mapping) if table == "wind" else mapping)
        if table == "bake" and not message.startswith("[bake]"):
            message = f"[bake] {message}"
        raise r.fail(message, table, key) from None


def _key_named(message: str, table: dict) -> str | None:
    for k in sorted(table, key=len, reverse=True):
        if re.search(rf"\b{re.escape(k)}\b", message) or re.search(rf"\b{re.escape(k.replace('-', '_'))}\b", message):
            return k
    return None


def _bake(r: _Reader, t: dict, folder: Path) -> BakeSettings:
    owned = [k for k in t if k.replace("_", "-") in BAKE_KEYS_OWNED_BY_SCENE]
    if owned:
        k = owned[0]
        top = k.replace("_", "-") if k.replace("_", "-") in SCENE_KEYS else None
        hint = (f" (the scene's {top} is the top-level key)" if top else
                " (the scene's wind is the [wind] table)" if k == "wind" else
                " (a forest stage and its layers are Z-up)" if k.replace("_", "-") == "up-axis" else
                " (the camera chooses each tree's level of detail)" if k.startswith("lod") else
                " (the scene sets it per tree)")
        raise r.fail(f"[bake] {k} cannot be set here{hint}", "bake", k)
    settings = BakeSettings(preview=None)
    for k, v in t.items():  # one key at a time, so an error names its key and place
        if isinstance(v, dict):
            try:
                from treesway.config import settings_from_mapping

                settings = settings_from_mapping({k: v}, base=settings, source=r.source)
            except ConfigError as exc:
                sub = _key_named(exc.message, v)
                line, column = _place(r.text, f"bake.{k}", sub) if sub else (0, 0)
                if not line:
                    line, column = _place(r.text, "bake", k)
                raise ConfigError(f"[bake.{k}] {exc.message}", source=r.source, line=line, column=column) from None
            continue
        try:
            from treesway.config import settings_from_mapping

            settings = settings_from_mapping({k: v}, base=settings, source=r.source)
        except ConfigError as exc:
            raise r.fail(f"[bake] {exc.message}", "bake", k) from None
    return settings


def _check_ground_covers(r: _Reader, scene: Scene, keys: dict) -> None:
    """A height map must cover the planted area (a tree off the map has no ground)."""
    g = scene.ground
    if g.kind != "heightmap":
        return
    half = (g.size[0] / 2.0, g.size[1] / 2.0)
    lo = (scene.center[0] - scene.area[0] / 2.0, scene.center[1] - scene.area[1] / 2.0)
    hi = (scene.center[0] + scene.area[0] / 2.0, scene.center[1] + scene.area[1] / 2.0)
    if lo[0] < -half[0] - 1e-9 or lo[1] < -half[1] - 1e-9 or hi[0] > half[0] + 1e-9 or hi[1] > half[1] + 1e-9:
        raise r.fail(f"the area {scene.area[0]:g} x {scene.area[1]:g} m around ({scene.center[0]:g}, "
                     f"{scene.center[1]:g}) reaches beyond the height map's {g.size[0]:g} x {g.size[1]:g} m "
                     "(centred on the origin): give a smaller area or a larger [ground] size",
                     None if "area" in keys else "ground", "area" if "area" in keys else "size")
