"""The guard against JAX in a forked process: JAX is multithreaded, and a process forked
after JAX started deadlocks in its first JAX call. Such a child (``AsyncVectorEnv``'s
workers with the fork context among them) fails at its first env construction instead."""

from __future__ import annotations

import os

_FORKED_AFTER_JAX = False  # in a forked child: whether JAX had started in the parent
FORK_FIX = (
    "use gymnasium.make_vec(..., vectorization_mode='vector_entry_point') (one batched "
    "JAX step, the fastest), or vectorization_mode='async' with "
    "vector_kwargs={'context': 'spawn'} (or 'forkserver')"
)


class ForkedAfterJaxError(RuntimeError, SystemExit):
    """A RuntimeError that is also a SystemExit carrying its message: a ``multiprocessing``
    worker it ends (``AsyncVectorEnv``'s, which builds its env outside any ``try``) writes
    that one line to stderr instead of a traceback; ``except RuntimeError`` still catches it."""

    def __init__(self, message: str):
        super().__init__(message)
        self.code = message  # SystemExit's: what the exiting process writes


def _mark_fork_child():
    global _FORKED_AFTER_JAX
    from jax._src import xla_bridge

    _FORKED_AFTER_JAX = xla_bridge.backends_are_initialized()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_mark_fork_child)


def refuse_forked_jax():
    """Fail at once where the env would deadlock: in a process forked after JAX started."""
    if _FORKED_AFTER_JAX:
        raise ForkedAfterJaxError(
            f"F1Lap-v0 cannot run in a process forked after JAX started (it would "
            f"deadlock): {FORK_FIX}"
        )
