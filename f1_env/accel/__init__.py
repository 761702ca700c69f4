"""The performance backends: the env's JAX step compiled or shaped for a CPU runtime.

The model (:mod:`f1_env.physics`, :mod:`f1_env.track`, :mod:`f1_env.reference`) is written
once, in JAX, with no backend in mind; the env (:mod:`f1_env.envs`) builds its programs from
it through these:

* :mod:`.jaxpr_numba` (and its scalar operations, :mod:`.numba_ops`): a small JAX program's
  jaxpr compiled to one Numba function, :func:`compile_numba` (the single env's default
  step); it raises :class:`Unsupported`, naming the primitive, for what it cannot write;
* :mod:`.xla_kernels`: :func:`few_kernels`, a scalar program's divides, square roots and
  loop carry rewritten so that XLA's CPU compiler fuses it into fewer kernels (the single
  env's XLA step);
* :mod:`.fusion`: :func:`computed_once` and :data:`ONE`, values a batched program computes
  once (the batched env's step: the ROS2 stages the model names).

Every rewrite keeps the program's arithmetic (the tests check each against XLA's program as
traced). This package imports only :mod:`f1_env.util` (and JAX, NumPy, Numba); the compiler
knows the jaxpr primitives of the JAX versions ``pyproject.toml`` allows.
"""

from f1_env.accel.fusion import ONE, computed_once
from f1_env.accel.jaxpr_numba import Unsupported, compile_numba
from f1_env.accel.xla_kernels import few_kernels

__all__ = ["ONE", "Unsupported", "compile_numba", "computed_once", "few_kernels"]
