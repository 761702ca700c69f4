"""How JAX runs F1Lap's programs on the CPU: inline, on the calling thread.

JAX's CPU client dispatches each computation asynchronously by default: the call returns at
once and a worker thread runs the program. For one env's step, a program of ~500 tiny
kernels that the caller waits for straight away, the hand-off costs about as much as the
step: ``env.step`` of ``F1Lap-v0`` runs about twice as fast inline
(``jax_cpu_enable_async_dispatch = False``; ``benchmarks/throughput.py`` measures both). The
batched step and the jitted training loops run as fast either way (one large program per
call, each waited for).

The packages that build or step the physics (:mod:`f1_env.physics`, :mod:`f1_env.track`)
call :func:`configure` when first imported. The option is read once, when JAX starts its
CPU backend: in a process whose JAX computations ran before ``f1_env`` was imported it has
no effect. ``F1LAP_CPU_ASYNC_DISPATCH=1`` in the environment keeps JAX's asynchronous
dispatch (for a program of one's own that overlaps host work with CPU computations).
"""

from __future__ import annotations

import os

import jax

ENV_VAR = "F1LAP_CPU_ASYNC_DISPATCH"
_TRUE, _FALSE = ("1", "true", "yes", "on"), ("", "0", "false", "no", "off")


def async_dispatch_requested() -> bool:
    """Whether ``F1LAP_CPU_ASYNC_DISPATCH`` asks to keep JAX's asynchronous CPU dispatch."""
    value = os.environ.get(ENV_VAR, "").strip().lower()
    if value not in _TRUE + _FALSE:
        raise ValueError(
            f"{ENV_VAR} must be one of {', '.join(repr(v) for v in _TRUE + _FALSE[1:])}, "
            f"got {os.environ[ENV_VAR]!r}"
        )
    return value in _TRUE


def configure() -> None:
    """Ask JAX to run CPU computations inline, unless ``F1LAP_CPU_ASYNC_DISPATCH`` is set."""
    if not async_dispatch_requested():
        jax.config.update("jax_cpu_enable_async_dispatch", False)
