"""Test-session set-up: one persistent JAX compilation cache for the whole suite.

Many tests compile the same programs (a lap of the QSS driver, the env step), in this process
and in the ``train.py`` / ``evaluate.py`` subprocesses they start; with the cache each program
compiles once per machine. The folder is ``.pytest_cache/jax`` in the repository, unless
``F1LAP_JAX_CACHE`` names another (or ``off``). The single env's Numba kernels
(:mod:`f1_env.util.jaxpr_numba`) are kept the same way, in ``.pytest_cache/numba`` unless
``F1LAP_NUMBA_CACHE`` names another."""

import gc
import os
from pathlib import Path

import jax
import pytest

from f1_env.util import jax_cache, jaxpr_numba

os.environ.setdefault(
    jax_cache.ENV_VAR, str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax")
)
jax_cache.enable()
os.environ.setdefault(
    jaxpr_numba.CACHE_ENV_VAR,
    str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "numba"),
)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's in-memory caches of compiled programs after each test file. A worker that
    kept every program of the files it ran grew past 8 GB, and such a worker aborted in XLA
    while serialising a program for the persistent cache; a program that a later file needs
    again comes back from the persistent cache."""
    yield
    jax.clear_caches()
    gc.collect()
