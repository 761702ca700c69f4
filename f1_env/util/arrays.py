"""Arrays onto the device without running a program: ``jnp.asarray(x, dtype)`` compiles a
small conversion program per shape and dtype (about 50 ms each), which a new process pays
for every array it builds; converting on the host and copying gives the same values."""

from __future__ import annotations

import jax
import numpy as np


def default_float() -> np.dtype:
    """JAX's default float dtype (float32, or float64 with ``jax_enable_x64``)."""
    return np.dtype(jax.dtypes.canonicalize_dtype(np.float64))


def device_array(x, dtype=None) -> jax.Array:
    """``x`` as a JAX array of ``dtype`` (default: :func:`default_float`), converted by NumPy
    (round to nearest, as XLA's conversion); a traced ``x`` is converted by JAX."""
    dtype = default_float() if dtype is None else dtype
    if isinstance(x, jax.core.Tracer):
        return jax.numpy.asarray(x, dtype)
    return jax.device_put(np.asarray(x, dtype))
