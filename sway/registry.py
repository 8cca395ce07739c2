"""The one registry of integrators: name -> class, built here and nowhere else.

The built-in methods are listed below as ``"module:Class"`` and imported on first use, so importing
this module (or :mod:`sway`) has no side effects and pulls in no integrator's code; no integrator
module registers itself. :func:`register_integrator` adds user classes. ``INTEGRATORS`` is the
registry itself (a mutable mapping: ``INTEGRATORS["modal"]`` loads and returns the class).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, MutableMapping

__all__ = ["INTEGRATORS", "BUILTIN_INTEGRATORS", "integrator_class", "integrator_names", "register_integrator"]

#: the built-in integrators: name -> "module:Class" (loaded lazily)
BUILTIN_INTEGRATORS: dict[str, str] = {
    "symplectic-euler": "sway.integrators.symplectic:IntegratorSymplecticEuler",
    "verlet": "sway.integrators.verlet:IntegratorVerlet",
    "implicit": "sway.integrators.implicit:IntegratorImplicit",
    "modal": "sway.integrators.modal:IntegratorModal",
    "auto": "sway.integrators.auto:IntegratorAuto",
}


class IntegratorRegistry(MutableMapping):
    """name -> integrator class; entries given as ``"module:Class"`` strings are imported on access."""

    def __init__(self, entries: dict[str, str | type]) -> None:
        self._entries: dict[str, str | type] = dict(entries)

    def __getitem__(self, name: str) -> type:
        entry = self._entries[name]
        if isinstance(entry, str):
            module, _, attr = entry.partition(":")
            entry = getattr(importlib.import_module(module), attr)
            self._entries[name] = entry
        return entry

    def __setitem__(self, name: str, cls: type) -> None:
        self._entries[name] = cls

    def __delitem__(self, name: str) -> None:
        del self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __repr__(self) -> str:
        return f"IntegratorRegistry({sorted(self._entries)})"


INTEGRATORS = IntegratorRegistry(BUILTIN_INTEGRATORS)


def integrator_names() -> list[str]:
    """The valid integrator names, sorted (imports nothing)."""
    return sorted(INTEGRATORS)


def integrator_class(name: str) -> type:
    """The integrator class registered as ``name``.

    Raises:
        ValueError: unknown name (the message lists the valid ones).
    """
    if not isinstance(name, str) or name not in INTEGRATORS:
        raise ValueError(f"unknown integrator {name!r}; valid integrators: {', '.join(integrator_names())}")
    return INTEGRATORS[name]


def register_integrator(name: str, cls: type, *, replace: bool = False) -> None:
    """Make ``cls`` available as ``name`` (the built-in methods are listed in ``BUILTIN_INTEGRATORS``).

    ``cls`` must follow the family's shape: ``cls(model, **options)`` with ``step(state_in,
    state_out, wind, dt)`` and ``stable_step()``; an optional ``reset(state)`` is called by
    :func:`simulate` before the first step.

    Raises:
        ValueError: a bad name, or a name already taken by another class (unless ``replace``).
        TypeError: ``cls`` is not a class with ``step`` and ``stable_step``.
    """
    if not isinstance(name, str) or not name or name != name.strip().lower() or " " in name:
        raise ValueError(f"integrator name must be a non-empty lower-case word (kebab-case), got {name!r}")
    if not isinstance(cls, type) or not callable(getattr(cls, "step", None)) or not callable(getattr(cls, "stable_step", None)):
        raise TypeError(f"register_integrator({name!r}): {cls!r} is not a class with step() and stable_step()")
    if name in INTEGRATORS and INTEGRATORS[name] is not cls and not replace:
        raise ValueError(f"integrator name {name!r} is already registered to {INTEGRATORS[name].__name__}")
    INTEGRATORS[name] = cls
