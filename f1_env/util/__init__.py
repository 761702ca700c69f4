"""Small helpers with no physics: atomic file writes (:mod:`.atomic`), progress bars
(:mod:`.progress`), the command-line tools' compilation cache (:mod:`.jax_cache`), the single
env's JAX CPU dispatch (:mod:`.jax_runtime`). Any layer may import them; they import nothing
from :mod:`f1_env`. The performance backends are in :mod:`f1_env.accel`.
"""
