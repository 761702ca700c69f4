"""Test-session set-up: one persistent JAX compilation cache for the whole suite.

Many tests compile the same programs (a lap of the QSS driver, the env step), in this process
and in the ``train.py`` / ``evaluate.py`` subprocesses they start; with the cache each program
compiles once per machine, and a fresh clone on the same machine finds them too. The folder
is ``tests/jax`` in F1Lap's cache folder (``$F1LAP_CACHE_DIR``, else ``~/.cache/f1lap``),
apart from the command-line tools' ``jax`` so that the suite's programs do not push theirs
out, unless ``F1LAP_JAX_CACHE`` names another (or ``off``). The single env's Numba kernels
(:mod:`f1_env.accel.jaxpr_numba`) are kept the same way, in ``tests/numba`` unless
``F1LAP_NUMBA_CACHE`` names another."""

import gc
import os

import jax
import pytest

from f1_env.accel import jaxpr_numba
from f1_env.util import jax_cache

os.environ.setdefault(jax_cache.ENV_VAR, str(jax_cache.cache_root() / "tests" / "jax"))
jax_cache.enable()
os.environ.setdefault(jaxpr_numba.CACHE_ENV_VAR, str(jax_cache.cache_root() / "tests" / "numba"))


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's in-memory caches of compiled programs after each test file. A worker that
    kept every program of the files it ran grew past 8 GB, and such a worker aborted in XLA
    while serialising a program for the persistent cache; a program that a later file needs
    again comes back from the persistent cache."""
    yield
    jax.clear_caches()
    gc.collect()
