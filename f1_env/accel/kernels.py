"""The machine code of :mod:`f1_env.accel.jaxpr_numba`'s programs: compiled by Numba, kept
on disk between processes, and built in another process when the caller would rather not
wait.

A program's source is written to a file in the kernel folder (:func:`cache_folder`) and
Numba keeps the machine code it compiles beside it; a ``.built`` mark beside them says the
code is there, so a later process loads it (about a second, most of it Numba starting)
instead of compiling (20-40 s for an env's step). :func:`build_elsewhere` compiles in a
background process at low priority, one process per program on the machine (a lock file
beside the source: a second env, or another process, waits for the same build), so that an
env can step with XLA meanwhile (``step_backend="auto"``)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import time
import types as types_mod
from collections.abc import Callable
from pathlib import Path

from f1_env.util import jax_cache
from f1_env.util.atomic import replacing

CACHE_ENV_VAR = "F1LAP_NUMBA_CACHE"
STALE_LOCK_S = 900.0  # a build lock older than this is a build that died


def cache_folder() -> Path | None:
    """Where compiled kernels are kept between processes: ``numba/`` in F1Lap's cache folder
    (``$F1LAP_CACHE_DIR``, else ``~/.cache/f1lap``), or ``$F1LAP_NUMBA_CACHE``;
    ``F1LAP_NUMBA_CACHE=off`` keeps them in memory only."""
    value = os.environ.get(CACHE_ENV_VAR, "").strip()
    if value.lower() in jax_cache.OFF:
        return None
    if value:
        return Path(value).expanduser()
    return jax_cache.cache_root() / "numba"


_KERNELS: dict[str, Callable] = {}


def _name(program) -> str:
    return f"f1lap_kernel_{program.key}"


def _write_source(program, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{_name(program)}.py"
    if not path.exists() or path.read_text() != program.source:
        with replacing(path, ".py") as tmp:
            tmp.write_text(program.source)
    return path


def _load(program, folder: Path | None):
    """The module holding ``program``'s source: a file in ``folder`` (so that Numba caches
    its machine code beside it), else built in memory."""
    name = _name(program)
    if folder is not None:
        try:
            path = _write_source(program, folder)
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module  # Numba's cache finds the kernel's globals by name
            spec.loader.exec_module(module)
            return module, True
        except OSError:
            pass
    module = types_mod.ModuleType(name)
    exec(compile(program.source, f"<{name}>", "exec"), module.__dict__)
    return module, False


def _signature(n_args: int, n_tables: int):
    from numba import types

    ro = types.Array(types.float32, 1, "C", readonly=True)
    ro_int = types.Array(types.int32, 1, "C", readonly=True)
    ins = [ro] * (n_args + 1) + [ro_int] + [ro] * n_tables
    return types.Array(types.float32, 1, "C")(*ins)


def kernel_of(program) -> Callable:
    """The compiled kernel of ``program``: ``kernel(*args, P, Q, *tables) -> out``; compiled
    once per source, kept in memory and (see :func:`cache_folder`) on disk."""
    if program.key in _KERNELS:
        return _KERNELS[program.key]
    from numba import njit

    folder = cache_folder()
    module, on_disk = _load(program, folder)
    sig = _signature(program.n_args, len(program.tables))
    kernel = njit(sig, error_model="numpy", nogil=True, cache=on_disk)(module.kernel)
    if on_disk:
        _mark(folder / f"{_name(program)}.built")
    _KERNELS[program.key] = kernel
    return kernel


def compiled(program) -> Callable:
    """``program`` (a :class:`f1_env.accel.jaxpr_numba.Program`) as a function of its
    arguments alone (its constants bound)."""
    kernel = kernel_of(program)
    consts = program.constants

    def call(*xs):
        return kernel(*xs, *consts)

    call.kernel, call.consts = kernel, consts
    return call


def _mark(path: Path) -> None:
    try:
        with replacing(path) as tmp:
            tmp.write_text("")
    except OSError:
        pass


def is_built(program) -> bool:
    """Whether ``program``'s machine code is in memory or in the kernel folder (loading it
    takes about a second, not a compile)."""
    folder = cache_folder()
    if program.key in _KERNELS:
        return True
    return folder is not None and (folder / f"{_name(program)}.built").exists()


_BUILDS: dict[str, Callable[[], bool | None]] = {}


def build_elsewhere(program) -> Callable[[], bool | None] | None:
    """Start compiling ``program``'s kernel into the kernel folder in a background process
    (or join the build another env or process started). Returns ``poll()``: None while it
    builds, True once the machine code is there (then :func:`compiled` loads it), False if
    the build failed. None when there is no kernel folder to build into."""
    if program.key in _BUILDS:
        return _BUILDS[program.key]
    folder = cache_folder()
    if folder is None:
        return None
    try:
        path = _write_source(program, folder)
    except OSError:
        return None
    built, lock = path.with_suffix(".built"), path.with_suffix(".lock")
    proc = None
    if _take(lock):
        proc = subprocess.Popen(
            [sys.executable, "-c", _BUILD, str(path), str(program.n_args),
             str(len(program.tables)), str(lock)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            start_new_session=True,  # a Ctrl-C for the env's process leaves the build be
        )  # fmt: skip

    def poll() -> bool | None:
        if built.exists():
            return True
        if proc is not None:
            code = proc.poll()
            if code is None:
                return None
            return built.exists() if code == 0 else False
        return None if lock.exists() else built.exists()

    _BUILDS[program.key] = poll
    return poll


def _take(lock: Path) -> bool:
    """Take the build lock (False when another build holds it and is not stale)."""
    for _ in range(2):
        try:
            os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            return True
        except FileExistsError:
            try:
                if time.time() - lock.stat().st_mtime < STALE_LOCK_S:
                    return False
                lock.unlink(missing_ok=True)
            except OSError:
                return False
        except OSError:
            return False
    return False


def build_file(path: str, n_args: int, n_tables: int) -> None:
    """Compile the kernel of the program source at ``path`` into Numba's cache beside it
    and mark it built (the background build's work)."""
    from numba import njit

    name = Path(path).stem
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    sig = _signature(n_args, n_tables)
    njit(sig, error_model="numpy", nogil=True, cache=True)(module.kernel)
    _mark(Path(path).with_suffix(".built"))


_BUILD = """
import os, sys
from pathlib import Path
try:
    os.nice(10)
except OSError:
    pass
from f1_env.accel import kernels
try:
    kernels.build_file(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
finally:
    Path(sys.argv[4]).unlink(missing_ok=True)
"""
