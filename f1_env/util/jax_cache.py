"""A persistent JAX compilation cache for the command-line tools.

A script that compiles one QSS-driver lap of ``seed_sector`` took 23 s the first time and
3.6 s with the program in JAX's persistent cache, so ``train.py``, ``evaluate.py`` and the
``agents`` tools call :func:`enable` before they compile anything (``evaluate.py --policy qss
--policy ppo --episodes 2 --no-video --no-optimal``: 41 s the first time, 30 s after).
The library itself never turns the cache on (it is the application's choice).

The folder is ``jax/`` in F1Lap's cache folder (``$F1LAP_CACHE_DIR``, else
``~/.cache/f1lap``, where the optimal laps are cached too), or ``F1LAP_JAX_CACHE`` if set;
``F1LAP_JAX_CACHE=off`` turns the cache off. A folder set with JAX's own
``JAX_COMPILATION_CACHE_DIR`` is left as it is. The cache keeps at most
:data:`MAX_SIZE_BYTES`, least recently used entries going first.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "F1LAP_JAX_CACHE"
OFF = ("0", "off", "no", "false", "none")
MAX_SIZE_BYTES = 2 * 1024**3
MIN_COMPILE_S = 0.5  # programs that compile faster than this are not worth a file


def cache_root() -> Path:
    """F1Lap's cache folder: ``$F1LAP_CACHE_DIR``, else ``~/.cache/f1lap`` (the JAX programs,
    the optimal laps and the Numba kernels each keep a folder in it)."""
    root = os.environ.get("F1LAP_CACHE_DIR")
    return Path(root).expanduser() if root else Path.home() / ".cache" / "f1lap"


def default_folder() -> Path:
    return cache_root() / "jax"


def enable() -> Path | None:
    """Turn JAX's persistent compilation cache on; returns its folder, or ``None`` when it is
    off (``F1LAP_JAX_CACHE=off``) or its folder cannot be created (then nothing changes)."""
    value = os.environ.get(ENV_VAR, "").strip()
    if value.lower() in OFF:
        return None
    import jax

    own = jax.config.jax_compilation_cache_dir
    if own:
        return Path(own)
    folder = Path(value).expanduser() if value else default_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    jax.config.update("jax_compilation_cache_max_size", MAX_SIZE_BYTES)
    _give_access_times(folder)
    return folder


def _give_access_times(folder: Path) -> None:
    """An access time for every entry that has none. With a size limit JAX writes one beside
    each entry (``<key>-atime``, under a file lock) and reads them all before it evicts; an
    entry written by a process without the limit (``JAX_COMPILATION_CACHE_DIR`` alone) has
    none, and every later write to the folder then fails with a warning."""
    import time

    stamp = time.time_ns().to_bytes(8, "little")
    try:
        for entry in folder.glob("*-cache"):
            atime = entry.with_name(entry.name[: -len("-cache")] + "-atime")
            if not atime.exists():
                atime.write_bytes(stamp)
    except OSError:  # a folder another process is changing: its next enable() sees it
        pass
