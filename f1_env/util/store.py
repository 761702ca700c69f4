"""What F1Lap computes once and keeps: results of a (car, track, options) that later processes
load instead of computing again.

An entry is keyed by a hash of everything it depends on: the caller's inputs (array bytes,
parameters, options) and :func:`fingerprint`, a hash of F1Lap's own source and the versions
of the numerical libraries, so that an edited model or a new JAX computes afresh instead of
loading a stale result. Entries live in a folder of F1Lap's cache folder
(``$F1LAP_CACHE_DIR``, else ``~/.cache/f1lap``), one file per entry, written under a
temporary name and renamed into place: processes that share the folder see a whole entry or
none, and two that compute the same entry at once both write the same bytes.
``F1LAP_STORE=off`` (or ``0``, ``no``) keeps entries in memory only. A folder that cannot be
written is not an error: the result is still returned, just not kept.

What is kept: the QSS references (:func:`f1_env.reference.qss.speed_profile`), and the env's
compiled programs (:mod:`f1_env.envs.programs`)."""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from f1_env.util import jax_cache
from f1_env.util.atomic import replacing

ENV_VAR = "F1LAP_STORE"
_PACKAGE = Path(__file__).resolve().parents[1]  # f1_env/
_LIBRARIES = ("jax", "jaxlib", "numpy", "numba")
# The optimal-lap solver (it has a cache of its own), the plots, renderer and reports.
_NOT_COMPUTING = ("ocp", "viz", "evaluation")
MAX_BYTES = 256 * 1024**2  # per kind of entry; the least recently used go first


def enabled() -> bool:
    return os.environ.get(ENV_VAR, "").strip().lower() not in jax_cache.OFF


@functools.cache
def fingerprint() -> str:
    """A hash of F1Lap's source (every ``.py`` file of :mod:`f1_env` but the packages that
    compute nothing the store keeps: :data:`_NOT_COMPUTING`) and of the installed
    versions of JAX, jaxlib, NumPy and Numba: what every kept result depends on besides its
    own inputs. Computed once per process (about a millisecond)."""
    h = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*.py")):
        if path.relative_to(_PACKAGE).parts[0] in _NOT_COMPUTING:
            continue
        h.update(str(path.relative_to(_PACKAGE)).encode())
        h.update(path.read_bytes())
    for name in _LIBRARIES:
        try:
            h.update(f"{name} {importlib.metadata.version(name)}".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{name} -".encode())
    return h.hexdigest()


def digest(*parts: Any) -> str:
    """A key for ``parts``: NumPy arrays (and JAX arrays) by dtype, shape and bytes,
    everything else by its ``repr`` (numbers, strings, tuples, frozen dataclasses of those)."""
    h = hashlib.sha256(fingerprint().encode())
    for part in parts:
        _update(h, part)
    return h.hexdigest()[:32]


def _update(h, part) -> None:
    if isinstance(part, (list, tuple)):
        h.update(f"seq{len(part)}(".encode())
        for p in part:
            _update(h, p)
        h.update(b")")
        return
    if hasattr(part, "__array__") and not isinstance(part, (int, float, bool)):
        a = np.ascontiguousarray(np.asarray(part))
        h.update(f"array {a.dtype.str} {a.shape}".encode())
        h.update(a.tobytes())
        return
    h.update(f"{type(part).__name__} {part!r};".encode())


class Store:
    """One kind of kept result (one subfolder), in memory and on disk.

    ``get(key)`` gives the kept value or None; ``put(key, value)`` keeps a value (anything
    that pickles: NumPy arrays, tuples, dataclasses of those). Reading a damaged or foreign
    file gives None (the caller computes the value again and replaces the file)."""

    def __init__(self, name: str):
        self.name = name
        self._memory: dict[str, Any] = {}

    @property
    def folder(self) -> Path | None:
        return jax_cache.cache_root() / self.name if enabled() else None

    def _path(self, key: str) -> Path | None:
        folder = self.folder
        return None if folder is None else folder / f"{key}.pkl"

    def get(self, key: str):
        if key in self._memory:
            return self._memory[key]
        path = self._path(key)
        if path is None:
            return None
        try:
            with open(path, "rb") as f:
                value = pickle.load(f)
            os.utime(path)  # last used now: the eviction keeps what is in use
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError,
                ValueError, TypeError, IndexError):  # fmt: skip
            return None
        self._memory[key] = value
        return value

    def put(self, key: str, value) -> None:
        self._memory[key] = value
        path = self._path(key)
        if path is None:
            return
        try:
            with replacing(path, ".pkl") as tmp, open(tmp, "wb") as f:
                pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
            self._evict(path.parent)
        except OSError:
            pass  # a read-only or full cache folder: the value is still returned

    def _evict(self, folder: Path) -> None:
        """Remove the least recently used entries beyond :data:`MAX_BYTES` (entries of
        an older source or library version are never used again)."""
        entries = []
        for p in folder.glob("*.pkl"):
            try:
                st = p.stat()
            except OSError:  # removed by another process meanwhile
                continue
            entries.append((st.st_mtime, st.st_size, p))
        total = sum(size for _, size, _ in entries)
        for _, size, p in sorted(entries):
            if total <= MAX_BYTES:
                break
            p.unlink(missing_ok=True)
            total -= size

    def clear_memory(self) -> None:
        self._memory.clear()
