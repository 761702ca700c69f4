"""How JAX runs the single env's programs on the CPU: inline, on the calling thread.

JAX's CPU client dispatches each computation asynchronously by default: the call returns at
once and a worker thread runs the program. For one env's step, a program of ~500 tiny
kernels that the caller waits for straight away, the hand-off costs about as much as the
step: ``env.step`` of ``F1Lap-v0`` with ``step_backend="xla"`` runs about twice as fast
inline (``jax_cpu_enable_async_dispatch = False``; ``benchmarks/throughput.py`` measures
both). The batched step and the jitted training loops run as fast either way (one large
program per call, each waited for).

The option is a process-wide flag that JAX reads once, when it starts its CPU backend (JAX
offers no per-call scope for it), so importing :mod:`f1_env` leaves it alone: constructing
an ``F1LapEnv`` calls :func:`run_inline`, the one place F1Lap sets it. It then takes effect
if no JAX computation ran before in the process (else JAX's dispatch stays as it started and
the option is left as it is). ``F1LAP_CPU_ASYNC_DISPATCH=1`` in the environment keeps JAX's
asynchronous dispatch (for a program of one's own that overlaps host work with CPU
computations); a program of one's own can call :func:`run_inline` itself.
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


def run_inline() -> None:
    """Have JAX run CPU computations inline (``jax_cpu_enable_async_dispatch = False``) unless
    ``F1LAP_CPU_ASYNC_DISPATCH`` asks not to or JAX's backend has started already (the option
    would change nothing then)."""
    from jax._src import xla_bridge  # JAX has no public test for a started backend

    if not async_dispatch_requested() and not xla_bridge.backends_are_initialized():
        jax.config.update("jax_cpu_enable_async_dispatch", False)
