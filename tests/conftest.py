"""Test-session set-up: one persistent JAX compilation cache for the whole suite.

Many tests compile the same programs (a lap of the QSS driver, the env step), in this process
and in the ``train.py`` / ``evaluate.py`` subprocesses they start; with the cache each program
compiles once per machine. The folder is ``.pytest_cache/jax`` in the repository, unless
``F1LAP_JAX_CACHE`` names another (or ``off``)."""

import os
from pathlib import Path

from f1_env.util import jax_cache

os.environ.setdefault(
    jax_cache.ENV_VAR, str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax")
)
jax_cache.enable()
