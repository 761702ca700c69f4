"""The car: parameters, tyres, powertrain, and the bicycle model with its integrator.

Pure ``jax.numpy`` functions of (state, control, params). This layer imports nothing else from
:mod:`f1_env` but :mod:`f1_env.util`; the track reaches it as an argument (an object with
``curvature(s_m)``). Importing it asks JAX to run CPU computations inline
(:mod:`f1_env.util.jax_runtime`).
"""

from f1_env.util import jax_runtime

jax_runtime.configure()
