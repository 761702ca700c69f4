"""The single env's compiled programs, kept between processes (:mod:`f1_env.util.store`).

A new process that makes an env it made before traces and compiles nothing: its reset and
XLA step come back as XLA executables (serialized by JAX, loaded in milliseconds), its Numba
step as the program :mod:`f1_env.accel.jaxpr_numba` wrote (whose machine code Numba keeps
beside it). Each is keyed by the env's params (every array's bytes and every static field),
the program's name and arguments, the host's CPU (XLA's code is compiled for it) and F1Lap's
:func:`~f1_env.util.store.fingerprint`. This is F1Lap's own store, so the env needs no JAX
persistent compilation cache and changes no JAX setting to have one."""

from __future__ import annotations

import functools
import hashlib
import platform
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np
from jax._src import config as jax_config  # the cache switch's scoped form
from jax.experimental import serialize_executable

from f1_env.util import store

_KEPT = store.Store("programs")


@functools.cache
def _host() -> str:
    """The CPU that XLA compiles for: its architecture and feature flags."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return platform.machine() + hashlib.sha256(line.encode()).hexdigest()[:16]
    except OSError:
        pass
    return platform.machine() + platform.processor()


def params_key(env_params) -> tuple:
    """What an env's programs depend on in its params: every leaf, and the static fields."""
    leaves, treedef = jax.tree_util.tree_flatten(env_params)
    return (str(treedef), [np.asarray(x) for x in leaves])


def executable(name: str, make_fn: Callable[[], Callable], specs, key) -> Callable:
    """``jax.jit(make_fn())`` compiled for ``specs`` (``jax.ShapeDtypeStruct``), or the
    executable kept under (``name``, ``key``, ``specs``) by an earlier process. ``make_fn``
    is called only when the program must be traced. The executable takes arrays of
    ``specs``' shapes and dtypes (pytrees of them where ``specs`` has pytrees)."""
    k = store.digest("xla", name, jax.__version__, jax.devices()[0].platform, _host(), key,
                     [(s.shape, str(s.dtype)) for s in jax.tree_util.tree_leaves(specs)],
                     str(jax.tree_util.tree_structure(specs)))  # fmt: skip

    def compile_and_keep():
        # Compiled afresh, not fetched from JAX's persistent cache when the application
        # turned it on: XLA:CPU serializes a cache-loaded executable without its kernels.
        with jax_config.enable_compilation_cache(False):
            compiled = jax.jit(make_fn()).lower(*specs).compile()
        try:
            _KEPT.put(k, serialize_executable.serialize(compiled))
        except Exception:  # an executable XLA cannot serialize still runs
            pass
        return compiled

    kept = _KEPT.get(k)
    if kept is not None:
        try:
            return _Loaded(serialize_executable.deserialize_and_load(*kept), compile_and_keep)
        except Exception:  # a file written by another jaxlib build: compile afresh
            pass
    return compile_and_keep()


class _Loaded:
    """A kept executable that is compiled again if its first call fails (a file that loads
    but does not run), then called directly."""

    def __init__(self, fn, recompile):
        self._fn, self._recompile = fn, recompile

    def __call__(self, *args):
        if self._recompile is None:
            return self._fn(*args)
        try:  # waited for: under JAX's asynchronous dispatch a failure shows when it is read
            out = jax.block_until_ready(self._fn(*args))
        except jax.errors.JaxRuntimeError:
            self._fn = self._recompile()
            out = self._fn(*args)
        self._recompile = None
        return out


def numba_program(name: str, make_fn: Callable[[], Callable], args, key):
    """The :class:`f1_env.accel.jaxpr_numba.Program` of ``make_fn()`` traced at ``args``, or
    the one kept under (``name``, ``key``) by an earlier process."""
    from f1_env.accel import jaxpr_numba

    k = store.digest("numba", name, key, [(a.shape, str(a.dtype)) for a in args])
    program = _KEPT.get(k)
    if program is None:
        program = jaxpr_numba.lower(make_fn(), *args)
        _KEPT.put(k, program)
    return program
