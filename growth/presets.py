"""The shipped rule files (growth/presets/*.rules), looked up by name."""

from __future__ import annotations

from pathlib import Path

from growth.lsystem import LSystem, load_rules

__all__ = ["PRESET_DIR", "load_preset", "preset_description", "preset_names", "preset_path"]

PRESET_DIR = Path(__file__).resolve().parent / "presets"


def preset_names() -> list[str]:
    """Names of the shipped presets (the ``*.rules`` files in ``growth/presets/``), sorted."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.rules") if p.is_file())


def preset_path(name: str) -> Path:
    """Path of the rule file of preset ``name``.

    Raises:
        ValueError: unknown name (the message lists the valid ones).
    """
    if not isinstance(name, str):
        raise TypeError(f"preset name must be a str, got {type(name).__name__}")
    names = preset_names()
    if name not in names:
        raise ValueError(f"unknown preset {name!r}; valid presets: {', '.join(names)}")
    return PRESET_DIR / f"{name}.rules"


def load_preset(name: str) -> LSystem:
    """Parse preset ``name`` into an LSystem (``ValueError`` for an unknown name)."""
    return load_rules(preset_path(name))


def preset_description(name: str) -> str:
    """The one-line ``description:`` of preset ``name``."""
    return load_preset(name).description
