"""The user's cache folder for results worth keeping between runs (the modal eigen-solve), verified on load.

A cached result is a set of named numpy arrays stored as one ``.npz`` file named by a key: the
SHA-256 :func:`digest` of *everything the result depends on* (the caller hashes its inputs, a format
version and the solver's version). Nothing in a cache file is trusted:

- the file is read with ``allow_pickle=False`` (no code in the cache), and must carry its own key
  and format version, equal to the ones asked for (a renamed or stale file is refused);
- every floating-point array must be finite, and the caller's ``check`` (expected names, shapes)
  must pass;
- a file that fails any of this is reported with a :class:`CacheWarning` naming the file and the
  reason, removed, and the result is recomputed (and stored again): never a crash, never used.

Writes are atomic (a temporary file beside the target, then a rename: :mod:`growth.atomic`), so two
processes baking at once (a forest on several workers) at worst both compute and one rename wins;
a cache folder that cannot be written only costs the recomputation (a warning, no error).

Where: ``$TREESWAY_CACHE_DIR``, else ``$XDG_CACHE_HOME/treesway``, else ``~/.cache/treesway``.
Off: ``TREESWAY_NO_CACHE=1`` in the environment (or ``cache=False`` where a function takes it).
Size: each kind's folder is held under ``$TREESWAY_CACHE_MAX_MB`` megabytes (default
:data:`DEFAULT_MAX_MB`): after a store, the least recently used files (a hit counts as a use) are
removed until it fits, so a forest of thousands of trees cannot fill the disk.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import os
import warnings
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse

from growth.atomic import atomic_output

__all__ = [
    "CACHE_DIR_ENV",
    "CACHE_MAX_MB_ENV",
    "DEFAULT_MAX_MB",
    "NO_CACHE_ENV",
    "CacheWarning",
    "cache_dir",
    "cache_enabled",
    "cache_max_bytes",
    "clear_cache",
    "digest",
    "load_arrays",
    "store_arrays",
]

#: environment variable naming the cache folder (wins over XDG_CACHE_HOME and ~/.cache)
CACHE_DIR_ENV = "TREESWAY_CACHE_DIR"
#: environment variable switching the cache off ("1", "true", "yes", "on")
NO_CACHE_ENV = "TREESWAY_NO_CACHE"
#: environment variable: the most megabytes one kind's folder may hold (least recently used go first)
CACHE_MAX_MB_ENV = "TREESWAY_CACHE_MAX_MB"
#: default of that bound [MB]
DEFAULT_MAX_MB = 2048.0
#: version of the file layout written by :func:`store_arrays` (part of every file, checked on load)
FILE_FORMAT = 1

_TRUE = {"1", "true", "yes", "on"}
_KEY = "__key__"
_FORMAT = "__format__"


class CacheWarning(UserWarning):
    """A cache file was ignored (unreadable, stale or corrupt) or could not be written."""


def cache_dir() -> Path:
    """The cache folder: ``$TREESWAY_CACHE_DIR``, else ``$XDG_CACHE_HOME/treesway``, else ``~/.cache/treesway``.

    Not created here (:func:`store_arrays` creates it when it first writes). A relative
    ``XDG_CACHE_HOME`` is ignored, as the XDG base-directory specification says.
    """
    own = os.environ.get(CACHE_DIR_ENV, "").strip()
    if own:
        return Path(own).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    if xdg and os.path.isabs(xdg):
        return Path(xdg) / "treesway"
    return Path.home() / ".cache" / "treesway"


def cache_enabled(option: bool | None = None) -> bool:
    """Whether to use the cache: ``option`` when given (True/False), else not ``$TREESWAY_NO_CACHE``."""
    if option is not None:
        if not isinstance(option, (bool, np.bool_)):
            raise TypeError(f"cache must be True, False or None (the environment decides), got {option!r}")
        return bool(option)
    return os.environ.get(NO_CACHE_ENV, "").strip().lower() not in _TRUE


def _feed(h: Any, part: Any) -> None:
    """Hash one part with its type and shape, so that different inputs cannot give the same bytes."""
    if part is None:
        h.update(b"N;")
    elif isinstance(part, (bool, np.bool_)):
        h.update(b"B1;" if part else b"B0;")
    elif isinstance(part, (int, np.integer)):
        h.update(f"I{int(part)};".encode())
    elif isinstance(part, (float, np.floating)):
        h.update(f"F{float(part).hex()};".encode())
    elif isinstance(part, str):
        data = part.encode("utf-8")
        h.update(f"S{len(data)}:".encode())
        h.update(data)
    elif isinstance(part, bytes):
        h.update(f"Y{len(part)}:".encode())
        h.update(part)
    elif isinstance(part, enum.Enum):
        h.update(f"E{type(part).__name__}.{part.name}:".encode())
        _feed(h, part.value)
    elif scipy.sparse.issparse(part):
        m = scipy.sparse.csr_matrix(part, copy=True)
        m.sum_duplicates()
        m.sort_indices()
        h.update(f"P{m.shape[0]}x{m.shape[1]}:".encode())
        for arr in (m.indptr.astype(np.int64), m.indices.astype(np.int64), m.data):
            _feed(h, arr)
    elif isinstance(part, np.ndarray):
        arr = np.ascontiguousarray(part)
        if arr.dtype == object:
            raise TypeError("digest cannot hash object arrays")
        h.update(f"A{arr.dtype.str}{arr.shape}:".encode())
        h.update(memoryview(arr).cast("B"))
    elif isinstance(part, Mapping):
        h.update(f"D{len(part)}:".encode())
        for k in sorted(part, key=str):
            _feed(h, str(k))
            _feed(h, part[k])
    elif isinstance(part, (tuple, list)):
        h.update(f"T{len(part)}:".encode())
        for item in part:
            _feed(h, item)
    elif dataclasses.is_dataclass(part) and not isinstance(part, type):
        h.update(f"C{type(part).__qualname__}:".encode())
        for f in dataclasses.fields(part):
            if not f.name.startswith("_"):
                _feed(h, f.name)
                _feed(h, getattr(part, f.name))
    else:
        raise TypeError(f"digest cannot hash a {type(part).__name__} ({part!r:.60})")


def digest(*parts: Any) -> str:
    """SHA-256 (hex) of ``parts``: arrays (dtype, shape, bytes), sparse matrices (canonical CSR),
    numbers (floats bit-exact), strings, enums, None, and tuples / lists / dicts / dataclasses of them.

    Raises:
        TypeError: a part of a type it cannot hash faithfully (e.g. an object array).
    """
    h = hashlib.sha256()
    _feed(h, parts)
    return h.hexdigest()


def _entry_path(kind: str, key: str, folder: str | os.PathLike | None) -> Path:
    if not kind or not kind.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"cache kind must be a plain name (letters, digits, - and _), got {kind!r}")
    if len(key) != 64 or any(c not in "0123456789abcdef" for c in key):
        raise ValueError(f"cache key must be a 64-digit lower-case hex digest (see digest()), got {key!r}")
    root = Path(folder) if folder is not None else cache_dir()
    return root / kind / f"{key}.npz"


def _problem(data: dict[str, np.ndarray], key: str) -> str | None:
    """Why ``data`` read from a cache file must not be used (None when it may)."""
    if _KEY not in data or _FORMAT not in data:
        return "it carries no key or format version (not a treesway cache file)"
    stored_key = data[_KEY]
    if stored_key.shape != () or stored_key.dtype.kind != "U" or str(stored_key) != key:
        return "its stored key differs from its name (stale or renamed)"
    fmt = data[_FORMAT]
    if fmt.shape != () or fmt.dtype.kind not in "iu" or int(fmt) != FILE_FORMAT:
        return f"its format version is {fmt!r}, expected {FILE_FORMAT}"
    for name, arr in data.items():
        if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
            return f"array {name!r} holds non-finite values"
    return None


def _discard(path: Path, reason: str) -> None:
    warnings.warn(CacheWarning(f"treesway cache: ignoring {str(path)!r}: {reason}; recomputing it"), stacklevel=3)
    try:
        path.unlink()
    except OSError:
        pass  # a later store_arrays replaces it anyway (atomic rename)


def load_arrays(
    kind: str,
    key: str,
    check: Callable[[dict[str, np.ndarray]], str | None] | None = None,
    *,
    folder: str | os.PathLike | None = None,
) -> dict[str, np.ndarray] | None:
    """The arrays stored under ``kind``/``key``, or None (absent, or refused with a :class:`CacheWarning`).

    Args:
        kind: sub-folder naming what is cached (e.g. ``"modes"``).
        key: the :func:`digest` of everything the result depends on.
        check: optional ``check(arrays) -> None | str``: a string is the reason to refuse the file
            (e.g. a missing name or a wrong shape); an exception it raises counts as a refusal too.
        folder: cache folder (default :func:`cache_dir`).

    Returns:
        name -> array (the key and format entries removed), or None.
    """
    path = _entry_path(kind, key, folder)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {name: z[name] for name in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, AttributeError) as exc:
        _discard(path, f"unreadable ({type(exc).__name__}: {str(exc)[:120]})")
        return None
    reason = _problem(data, key)
    if reason is None and check is not None:
        try:
            reason = check({k: v for k, v in data.items() if k not in (_KEY, _FORMAT)})
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            reason = f"its arrays do not fit ({type(exc).__name__}: {exc})"
    if reason is not None:
        _discard(path, reason)
        return None
    try:
        os.utime(path)  # a hit is a use: the eviction keeps the recently used
    except OSError:
        pass
    return {k: v for k, v in data.items() if k not in (_KEY, _FORMAT)}


def cache_max_bytes() -> int:
    """The most bytes one kind's folder may hold: ``$TREESWAY_CACHE_MAX_MB`` megabytes (default 2048)."""
    text = os.environ.get(CACHE_MAX_MB_ENV, "").strip()
    if not text:
        return int(DEFAULT_MAX_MB * 1e6)
    try:
        mb = float(text)
    except ValueError:
        mb = float("nan")
    if not (mb >= 0.0 and np.isfinite(mb)):
        warnings.warn(CacheWarning(f"treesway cache: {CACHE_MAX_MB_ENV} must be a number of megabytes >= 0, "
                                   f"got {text!r}; using {DEFAULT_MAX_MB:g}"), stacklevel=3)
        return int(DEFAULT_MAX_MB * 1e6)
    return int(mb * 1e6)


def _evict(folder: Path, keep: Path, max_bytes: int) -> int:
    """Remove the least recently used ``.npz`` files of ``folder`` (never ``keep``) until it holds at most
    ``max_bytes``; returns how many were removed."""
    entries = []
    for f in folder.glob("*.npz"):
        try:
            st = f.stat()
        except OSError:
            continue
        entries.append((st.st_mtime, f.name, st.st_size, f))
    total = sum(e[2] for e in entries)
    removed = 0
    for _, _, size, f in sorted(entries):
        if total <= max_bytes:
            break
        if f == keep:
            continue
        try:
            f.unlink()
        except OSError:
            continue
        total -= size
        removed += 1
    return removed


def store_arrays(
    kind: str, key: str, arrays: Mapping[str, np.ndarray], *, folder: str | os.PathLike | None = None
) -> Path | None:
    """Store ``arrays`` under ``kind``/``key`` atomically; the path written, or None if it could not be.

    A folder that cannot be created or written is reported with a :class:`CacheWarning` and
    otherwise ignored (the cache only saves time). Non-finite arrays are refused (ValueError):
    a result that is not finite is a failure to report, not a result to keep.
    """
    path = _entry_path(kind, key, folder)
    clean: dict[str, np.ndarray] = {}
    for name, arr in arrays.items():
        if name in (_KEY, _FORMAT) or not name.isidentifier():
            raise ValueError(f"cache array name must be a plain identifier other than {_KEY}/{_FORMAT}, got {name!r}")
        a = np.asarray(arr)
        if a.dtype == object:
            raise TypeError(f"cache array {name!r} is an object array (not stored: no pickles in the cache)")
        if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
            raise ValueError(f"cache array {name!r} holds non-finite values: not stored")
        clean[name] = a
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **{_KEY: np.array(key), _FORMAT: np.array(FILE_FORMAT, dtype=np.int64)}, **clean)
    except OSError as exc:
        warnings.warn(CacheWarning(f"treesway cache: could not write {str(path)!r} ({exc}); continuing without it"),
                      stacklevel=2)
        return None
    _evict(path.parent, path, cache_max_bytes())
    return path


def clear_cache(kind: str | None = None, *, folder: str | os.PathLike | None = None) -> int:
    """Remove the cache files of ``kind`` (every kind when None); returns how many were removed."""
    root = Path(folder) if folder is not None else cache_dir()
    if kind is not None:
        _entry_path(kind, "0" * 64, root)  # validates the kind's name
    kinds = [root / kind] if kind is not None else ([p for p in root.iterdir() if p.is_dir()] if root.is_dir() else [])
    removed = 0
    for sub in kinds:
        if not sub.is_dir():
            continue
        for f in sub.glob("*.npz"):
            try:
                f.unlink()
                removed += 1
            except OSError:
                pass
    return removed
